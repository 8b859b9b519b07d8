"""The env loop: termination vs truncation as stored, warm-up, one update per step, evaluation cadence."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from harness import config as harness_config
from harness.train import Trial


class Countdown(gym.Env):
    """Terminates at step 5 in even episodes; odd episodes run into the TimeLimit (8 steps) and are truncated."""

    observation_space = gym.spaces.Box(-10, 10, (2,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self):
        self.episode, self.t = -1, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode, self.t = self.episode + 1, 0
        return self._obs(), {}

    def _obs(self):
        return np.array([self.t, self.episode % 2], np.float32)

    def step(self, action):
        self.t += 1
        return self._obs(), 1.0, self.episode % 2 == 0 and self.t == 5, False, {}


if "HarnessTest/Countdown-v0" not in gym.registry:
    gym.register("HarnessTest/Countdown-v0", entry_point=Countdown, max_episode_steps=8)


def test_buffer_stores_terminated_not_truncated_and_updates_after_warmup(tmp_path):
    cfg = harness_config.to_container(harness_config.load([
        "algo=td3", "env=HarnessTest/Countdown-v0", "total_steps=40", "start_steps=10", "eval_every=20",
        "eval_episodes=1", "checkpoint_every=0", "log_every=5", "progress=false", f"run_dir={tmp_path}",
        "algo.hidden=[8,8]", "algo.batch_size=4", "algo.buffer_size=100"]))
    trial = Trial(cfg, tmp_path, progress=False)
    trial.run()
    arrays = trial.agent.buffer._arrays
    obs, nxt, term = arrays["obs"][:40], arrays["next_obs"][:40], arrays["terminated"][:40]
    even = nxt[:, 1] == 0
    # terminated exactly on the even episodes' 5th step; the odd episodes' 8th step (time limit) is not terminal
    np.testing.assert_array_equal(term, (even & (nxt[:, 0] == 5)).astype(np.float32))
    assert ((~even) & (nxt[:, 0] == 8)).any() and term[(~even) & (nxt[:, 0] == 8)].sum() == 0
    assert (obs[1:, 0][term[:-1] == 1] == 0).all()  # the loop resets after a termination
    assert trial.agent.updates == 40 - 10  # one update per env step after the warm-up
    assert [row["step"] for row in trial.evaluations] == [0, 20, 40]


def test_trial_flushes_denormals_to_zero():
    """Denormals make x86 updates up to 10x slower late in training; every trial process flushes them."""
    torch.set_flush_denormal(False)
    assert (torch.tensor([1e-39]) * 1.0).item() != 0.0
    cfg = harness_config.to_container(harness_config.load(["env=pendulum", "budget=smoke", "algo.hidden=[8,8]", "algo.buffer_size=100",
                                                                  "algo.batch_size=8"]))  # a batch fits the buffer
    try:
        with Trial(cfg, Path("/tmp/unused-run-dir"), progress=False):
            assert (torch.tensor([1e-39]) * 1.0).item() == 0.0
    finally:
        torch.set_flush_denormal(False)
