"""`harness.episodes`: the one evaluation episode loop (seeds, endings, the step callback a video draws from)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from harness.episodes import EVAL_STREAM, TRAIN_STREAM, Episode, episode_seed, evaluate, evaluate_episodes, play, run_episodes


class Steps(gym.Env):
    """Reward 1 per step; terminates after 3 + (reset seed % 4) steps, so under the 5-step time limit some episodes reach
    the limit first (truncated), one ends on it exactly (both: counted as terminated), the rest terminate."""

    observation_space = gym.spaces.Box(-100, 100, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.limit = 0, 3 + int(seed) % 4
        return np.array([self.t], np.float32), {}

    def step(self, action):
        self.t += 1
        return np.array([self.t], np.float32), 1.0, self.t == self.limit, False, {}


if "HarnessTest/Steps-v0" not in gym.registry:
    gym.register("HarnessTest/Steps-v0", entry_point=Steps, max_episode_steps=5)


class Still:
    def act(self, obs, explore=False):
        assert explore is False  # evaluations act greedily
        return np.zeros(1, np.float32)


def _seed_with_limit(limit: int) -> int:
    return next(s for s in range(100) if 3 + s % 4 == limit)


def test_an_episode_ends_by_termination_the_time_limit_or_max_steps():
    env = gym.make("HarnessTest/Steps-v0")
    calls = []
    assert play(env, Still(), _seed_with_limit(4), on_step=lambda *c: calls.append(c)) == Episode(4.0, 4, _seed_with_limit(4), True)
    assert calls == [(0, 0.0, False), (1, 1.0, False), (2, 2.0, False), (3, 3.0, False), (4, 4.0, True)]  # the reset, then each step
    assert play(env, Still(), _seed_with_limit(6)) == Episode(5.0, 5, _seed_with_limit(6), False)  # the time limit: truncated
    assert play(env, Still(), _seed_with_limit(5)).terminated  # terminated and truncated on one step: terminated
    assert play(env, Still(), _seed_with_limit(6), max_steps=2) == Episode(2.0, 2, _seed_with_limit(6), False)


def test_evaluation_episodes_are_reset_from_their_own_stream_on_a_fresh_env():
    episodes = run_episodes(Still(), "HarnessTest/Steps-v0", seed=7, episodes=6)
    assert [e.seed for e in episodes] == [episode_seed(7, k, EVAL_STREAM) for k in range(6)]
    assert episode_seed(7, 0, EVAL_STREAM) != episode_seed(7, 0, TRAIN_STREAM) != episode_seed(8, 0, EVAL_STREAM)
    assert [e.steps for e in episodes] == [min(5, 3 + e.seed % 4) for e in episodes]
    returns, terminated = evaluate_episodes(Still(), "HarnessTest/Steps-v0", 7, 6)
    assert returns == [e.ret for e in episodes] and terminated == [e.terminated for e in episodes]
    assert evaluate(Still(), "HarnessTest/Steps-v0", 7, 6) == (float(np.mean(returns)), float(np.std(returns)))
