"""Shared helpers: real algorithm configs (from the shipped YAML files), shrunk for speed."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import algorithms
from harness import config as harness_config


def algo_config(name: str, **overrides) -> dict:
    """The shipped `conf/algo/<name>.yaml`, with small networks unless overridden."""
    cfg = harness_config.to_container(harness_config.load([f"algo={name}", "env=Pendulum-v1"]))["algo"]
    cfg.update(hidden=[16, 16], batch_size=8, buffer_size=1000)
    cfg.update(overrides)
    return cfg


def box(dim: int, low: float = -1.0, high: float = 1.0) -> gym.spaces.Box:
    return gym.spaces.Box(low, high, (dim,), np.float32)


OBS_DIM, ACT_DIM = 5, 3


def make_agent(name: str, seed: int = 0, action_high: float = 2.0, **overrides) -> algorithms.Agent:
    return algorithms.make(name, box(OBS_DIM, -10, 10), box(ACT_DIM, -action_high, action_high), algo_config(name, **overrides), seed)


def fill(agent: algorithms.Agent, n: int = 64, seed: int = 0, terminal_every: int = 7) -> None:
    """Random transitions, every `terminal_every`-th one terminal."""
    rng = np.random.default_rng(seed)
    low, high = agent._low_np, agent._high_np
    for i in range(n):
        agent.store(rng.normal(size=agent.obs_dim), rng.uniform(low, high), float(rng.normal()),
                    rng.normal(size=agent.obs_dim), i % terminal_every == 0)


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)
