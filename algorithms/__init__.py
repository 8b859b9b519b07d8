"""DDPG, TD3, DBDDPG and Multi-TD3 behind one interface. Knows nothing of the harness.

    agent = algorithms.make("multi_td3", env.observation_space, env.action_space, config, seed)

An algorithm of your own, outside this package: a module that subclasses `Agent` (or one of ours), implements every
member the interface declares (`algorithms.interface` lists them; docs/extending.md#the-agent-interface), and calls
`algorithms.register(MyAgent)` at import, named in the environment variable ALGORITHMS_PLUGINS (several: separated
by commas). `register` refuses a class that lacks a member, and `make` an agent whose `__init__` left one unset, each in
one line naming it. Every process imports those modules when it first builds the registry, so worker processes, which
inherit the environment, know the algorithm too.

`import algorithms` alone does not import torch: the algorithm classes, `Agent` and `REGISTRY` are loaded on first
use (a module `__getattr__`, PEP 562), so code that only reads configs, errors or notes (a report) stays torch-free.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from .config import ConfigError, from_mapping
from .notes import RECONSTRUCTION_NOTE

if TYPE_CHECKING:
    from .base import Agent

__all__ = ["PLUGINS", "REGISTRY", "RECONSTRUCTION_NOTE", "Agent", "ConfigError", "adds_exploration_noise", "make", "make_config", "get",
           "register"]

# The names that need torch, and the submodule each lives in; imported when first asked for.
_LAZY = {"Agent": ".base", "DDPG": ".ddpg", "TD3": ".td3", "DBDDPG": ".dbddpg", "MultiTD3": ".multi_td3"}
_ALGORITHMS = ("DDPG", "TD3", "DBDDPG", "MultiTD3")
# Their `name`s, and that each is a deterministic policy with Gaussian exploration noise: known here without torch (a
# report reads it), and checked against the classes when the registry is built.
_SHIPPED_NOISY = ("ddpg", "td3", "dbddpg", "multi_td3")
PLUGINS = "ALGORITHMS_PLUGINS"  # modules of your own to import when the registry is built (each calls `register`)


def _registry() -> dict[str, type[Agent]]:
    """Every algorithm class by its `name`; built (and torch imported) on the first call."""
    registry = globals().get("REGISTRY")
    if registry is None:
        from .interface import check_class

        registry = {cls.name: cls for cls in (__getattr__(n) for n in _ALGORITHMS)}
        for cls in registry.values():  # the shipped four meet the interface they declare, as a plugin must
            check_class(cls)
        if sorted(registry) != sorted(_SHIPPED_NOISY) or not all(c.adds_exploration_noise() for c in registry.values()):
            raise RuntimeError(f"algorithms._SHIPPED_NOISY={_SHIPPED_NOISY} does not describe the shipped classes")
        globals()["REGISTRY"] = registry
        for module in filter(None, (m.strip() for m in os.environ.get(PLUGINS, "").split(","))):
            try:
                importlib.import_module(module)
            except ConfigError:  # its own register() refused it, in one line
                globals().pop("REGISTRY", None)
                raise
            except Exception as e:  # not found, or its code raised at import: SyntaxError, NameError, anything
                globals().pop("REGISTRY", None)  # the next use fails the same way, never with the plugin silently left out
                raise ConfigError(_plugin_error(module, e)) from None
    return registry


def _plugin_error(module: str, e: Exception) -> str:
    """One line for a module of ALGORITHMS_PLUGINS that did not import: the module, where it broke and why, what to do."""
    import traceback

    head = f"{PLUGINS}={os.environ.get(PLUGINS, '')!r}: "
    if isinstance(e, ImportError) and e.name is not None and (module == e.name or module.startswith(e.name + ".")):
        return f"{head}cannot import {module!r} ({e}); put it on PYTHONPATH"
    if isinstance(e, SyntaxError):
        where = f"{e.filename}, line {e.lineno}"
    else:
        frames = traceback.extract_tb(e.__traceback__)
        where = f"{frames[-1].filename}, line {frames[-1].lineno}" if frames else module
    reason = str(e).strip().splitlines()[0][:160] if str(e).strip() else ""
    return (f"{head}importing {module!r} raised {type(e).__name__}" + (f" ({reason})" if reason else "")
            + f" at {where}; allowed is a module that imports cleanly and calls algorithms.register (docs/extending.md)")


def register(cls: type[Agent]) -> type[Agent]:
    """Add an algorithm class (an `Agent` subclass with its own `name` and `Config`) to the registry; returns it, so it
    can decorate the class. A class that lacks a member of the Agent interface (`algorithms.interface.check_class`), and
    a name that another class already holds, are refused in one line."""
    from .interface import check_class

    registry = _registry()
    check_class(cls)
    if registry.get(cls.name, cls) is not cls:
        raise ConfigError(f"algorithms.register: {cls.__qualname__} is named {cls.name!r}, which {registry[cls.name].__qualname__} holds")
    registry[cls.name] = cls
    return cls


def __getattr__(name: str):
    if name == "REGISTRY":
        return _registry()
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | {"REGISTRY"})


def adds_exploration_noise(name: str) -> bool:
    """Whether algorithm `name` adds Gaussian noise to its training action (`Agent.adds_exploration_noise`); for a shipped
    one without importing torch."""
    return True if name in _SHIPPED_NOISY else get(name).adds_exploration_noise()


def get(name: str) -> type[Agent]:
    """The algorithm class registered under `name`; an unknown name lists the known ones."""
    registry = _registry()
    if name not in registry:
        plugins = os.environ.get(PLUGINS, "")
        where = (f"{PLUGINS}={plugins!r} did not register it" if plugins
                 else f"an algorithm of your own is registered by a module named in {PLUGINS} (docs/extending.md)")
        raise ConfigError(f"algo={name!r}: unknown algorithm; known are {', '.join(sorted(registry))} ({where})")
    return registry[name]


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
    from .interface import check_agent

    check_agent(agent)  # what __init__ must leave (an actor, the core's buffer ...), before any training
    return agent
