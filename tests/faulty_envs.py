"""Envs that fail on purpose, importable by worker processes (`env=tests.faulty_envs:<Id>`)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class Faulty(gym.Env):
    """A 1-D drift env; from step `fail_at` on it returns a NaN reward (mode 'nan') or raises (mode 'raise')."""

    observation_space = gym.spaces.Box(-10, 10, (3,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, mode: str = "nan", fail_at: int = 150):
        self.mode, self.fail_at, self.total, self.t = mode, fail_at, 0, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.normal(size=3).astype(np.float32), {}

    def step(self, action):
        self.t += 1
        self.total += 1
        reward = -float(np.square(action).sum())
        if self.total >= self.fail_at:
            if self.mode == "raise":
                raise RuntimeError(f"injected failure at step {self.total}")
            reward = float("nan")
        return self.np_random.normal(size=3).astype(np.float32), reward, False, self.t >= 50, {}


for _id, _mode in (("NaNReward-v0", "nan"), ("Raises-v0", "raise")):
    if _id not in gym.registry:
        gym.register(_id, entry_point=Faulty, kwargs={"mode": _mode})
