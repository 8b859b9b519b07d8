"""Compose and check a run's configuration (Hydra config groups), before any work starts.

Every check raises `ConfigError` with one line naming the key, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import difflib
import re
from pathlib import Path

from hydra import compose, initialize_config_module
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

import algorithms
from algorithms.config import ConfigError, from_mapping, positive, spec

CONF_DIR = Path(__file__).parent / "conf"
GROUPS = ("algo", "env", "budget")


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Run-level keys of `conf/config.yaml` and the rules they obey."""

    seed: int = spec("a whole number in [0, 2^32)", lambda v: 0 <= v < 2**32)
    run_dir: str = spec("a path")
    total_steps: int = positive("a whole number >= 1")
    start_steps: int = spec("a whole number >= 0", lambda v: v >= 0)
    eval_every: int = positive("a whole number >= 1")
    eval_episodes: int = positive("a whole number >= 1")
    checkpoint_every: int = spec("a whole number >= 0 (0 = off)", lambda v: v >= 0)
    log_every: int = positive("a whole number >= 1")
    device: str = spec("cpu, cuda, cuda:<index> or auto", lambda v: re.fullmatch(r"cpu|auto|cuda(:\d+)?", v) is not None)
    precision: str = spec("fp32 or bf16", lambda v: v in ("fp32", "bf16"))
    threads: int = positive("a whole number >= 1")
    progress: bool = spec("true or false")
    logger: str = spec("none, or tensorboard once installed (pip install -e '.[tensorboard]')",
                       lambda v: v == "none" or v == "tensorboard" and __import__("importlib.util").util.find_spec(v) is not None)


def group_options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def check_budget(budget: str) -> None:
    """`--budget` of reproduce and sweeps: one line naming the known budgets."""
    if budget not in group_options("budget"):
        raise ConfigError(f"--budget={budget!r}: unknown budget; known are {', '.join(group_options('budget'))}")


def env_alias_for(value: str) -> list[str]:
    """`env=<alias>` picks conf/env/<alias>.yaml; `env=<gym id>` picks the file with that id, else `gym`."""
    if value in group_options("env"):
        return [f"env={value}"]
    for name in group_options("env"):
        if OmegaConf.load(CONF_DIR / "env" / f"{name}.yaml").get("env", {}).get("id") == value:
            return [f"env={name}"]
    return ["env=gym", f"env.id={value}"]


def _split(overrides: list[str]) -> tuple[list[str], list[str]]:
    groups, values = [], []
    for o in overrides:
        if "=" not in o:
            raise ConfigError(f"{o!r}: expected key=value (e.g. algo=multi_td3, algo.beta=1e-6)")
        key, value = o.split("=", 1)
        if key.lstrip("+~") in GROUPS:
            if key == "env":
                groups += env_alias_for(value)
            elif value not in group_options(key):
                raise ConfigError(f"{key}={value!r}: unknown {key}; known are {', '.join(group_options(key))}")
            else:
                groups.append(o)
        else:
            values.append(o)
    return groups, values


def _compose(overrides: list[str]) -> DictConfig:
    try:
        with initialize_config_module("harness.conf", version_base="1.3"):
            return compose("config", overrides=overrides)
    except (HydraException, OmegaConfBaseException) as e:
        raise ConfigError(str(e).strip().splitlines()[0]) from None


def _check_keys(base: DictConfig, values: list[str]) -> None:
    """A misspelt key is an error that names the nearest real key (Hydra's own message is a paragraph)."""
    for o in values:
        key = o.split("=", 1)[0]
        if key.startswith(("+", "~")):
            continue
        parent, _, leaf = key.rpartition(".")
        node = OmegaConf.select(base, parent) if parent else base
        if not isinstance(node, DictConfig) or leaf not in node:
            known = sorted(node.keys()) if isinstance(node, DictConfig) else []
            close = difflib.get_close_matches(leaf, known, n=1)
            hint = f"did you mean {parent + '.' if parent else ''}{close[0]}? " if close else ""
            raise ConfigError(f"{key}: unknown key; {hint}allowed here are {', '.join(map(str, known))}")


def load(overrides: list[str]) -> DictConfig:
    """Compose `conf/config.yaml` with command-line overrides and check every value. No side effects."""
    groups, values = _split(overrides)
    _check_keys(_compose(groups), values)
    cfg = _compose(groups + values)
    validate(cfg)
    return cfg


def validate(cfg: DictConfig) -> None:
    """All checks that need no work: run keys, the algorithm's schema, the env id."""
    try:
        container = OmegaConf.to_container(cfg, resolve=True)
    except OmegaConfBaseException as e:
        raise ConfigError(str(e).strip().splitlines()[0]) from None
    run = {k: v for k, v in container.items() if k not in ("algo", "env", "budget")}
    if run.get("run_dir") is None:
        run["run_dir"] = ""
    from_mapping(RunConfig, run, prefix="", exclude=())
    from .outside import OUTSIDE_ALGOS, check_config  # lazy: harness.outside imports harness.train, which imports this module

    name = container["algo"]["name"]
    if name in OUTSIDE_ALGOS:
        check_config(container["algo"])
    else:
        algorithms.make_config(name, container["algo"])
    from .envs import check_env_id, check_env_spaces

    check_env_id(container["env"]["id"])
    check_env_spaces(container["env"]["id"])


def to_container(cfg: DictConfig) -> dict:
    return OmegaConf.to_container(cfg, resolve=True)
