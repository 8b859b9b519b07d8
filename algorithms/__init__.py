"""DDPG, TD3, DBDDPG and Multi-TD3 behind one interface. Knows nothing of the harness.

    agent = algorithms.make("multi_td3", env.observation_space, env.action_space, config, seed)
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .base import Agent
from .config import ConfigError, from_mapping
from .dbddpg import DBDDPG, RECONSTRUCTION_NOTE
from .ddpg import DDPG
from .multi_td3 import MultiTD3
from .td3 import TD3

REGISTRY: dict[str, type[Agent]] = {cls.name: cls for cls in (DDPG, TD3, DBDDPG, MultiTD3)}

__all__ = ["REGISTRY", "RECONSTRUCTION_NOTE", "Agent", "ConfigError", "make", "make_config", "get"]


def get(name: str) -> type[Agent]:
    """The algorithm class registered under `name`; an unknown name lists the known ones."""
    if name not in REGISTRY:
        raise ConfigError(f"algo={name!r}: unknown algorithm; known are {', '.join(sorted(REGISTRY))}")
    return REGISTRY[name]


def make_config(name: str, config: Mapping[str, Any] | Any):
    """Check a mapping of hyperparameters against algorithm `name`'s schema; returns its typed config."""
    cls = get(name)
    return config if isinstance(config, cls.Config) else from_mapping(cls.Config, config)


PRECISIONS = ("fp32", "bf16")


def make(name: str, observation_space, action_space, config: Mapping[str, Any] | Any, seed: int, device: str = "cpu",
         precision: str = "fp32") -> Agent:
    """Build algorithm `name` for Gymnasium Box spaces from its config mapping and the trial's seed.
    `precision="bf16"` runs the networks under bfloat16 autocast (see `Agent.autocast`)."""
    if precision not in PRECISIONS:
        raise ConfigError(f"precision={precision!r}: allowed are {', '.join(PRECISIONS)}")
    cls, typed = get(name), make_config(name, config)
    if len(observation_space.shape) != 1 or len(action_space.shape) != 1:
        raise ConfigError(f"env: need flat Box observation and action spaces, got {observation_space} and {action_space}")
    if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
        raise ConfigError(f"env: action bounds must be finite, got {action_space}")
    agent = cls(observation_space.shape[0], action_space.shape[0], action_space.low, action_space.high, typed, int(seed), device)
    agent.precision = precision
    return agent
