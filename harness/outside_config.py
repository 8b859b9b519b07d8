"""What validation needs to know of the outside references (Stable-Baselines3's TD3): their names and config schema.

Apart from `harness.outside` (which runs them, and imports torch, gymnasium and the train loop) so that `harness.config`
can check an `algo=sb3_td3` config without importing the loop that imports `harness.config`: no import cycle.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from algorithms.config import ConfigError, from_mapping, positive, spec
from algorithms.td3 import TD3Config

from .outside_names import OUTSIDE_ALGOS  # noqa: F401 (re-exported: harness.outside and config read it here)

MODEL_FILE = "sb3_model.zip"

@dataclasses.dataclass(frozen=True)
class SB3TD3Config(TD3Config):
    """Our TD3's keys and rules (`TD3Config`), plus SB3's rollout settings."""

    train_freq: int = spec("1 (one env step per rollout: the harness updates once per step and evaluates at exact steps)",
                           lambda v: v == 1, "env steps per SB3 rollout")
    gradient_steps: int = positive("a whole number >= 1", "updates per SB3 rollout (1 = ours)")


SCHEMAS = {"sb3_td3": SB3TD3Config}


def typed_config(algo: Mapping[str, Any]) -> SB3TD3Config:
    name = algo.get("name")
    if name not in OUTSIDE_ALGOS:
        raise ConfigError(f"algo.name={name!r}: not an outside reference; known are {', '.join(OUTSIDE_ALGOS)}")
    return from_mapping(SCHEMAS[name], algo)


def check_config(algo: Mapping[str, Any]) -> None:
    """Check the `algo` group of an outside reference; a violation raises `ConfigError` in one line."""
    typed_config(algo)
