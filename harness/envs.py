"""Gymnasium environments: the PyBullet set (`*BulletEnv-v0`), the MuJoCo `-v5` set, any registered id."""

from __future__ import annotations

import contextlib
import difflib
import functools
import importlib
import os
import re
import sys

import gymnasium as gym
import numpy as np

from algorithms.config import ConfigError


@contextlib.contextmanager
def quiet_stdout(fds: tuple[int, ...] = (1,)):
    """PyBullet's C code prints to fd 1 ("argv[0]=") and, at import, to fd 2 ("pybullet build time"); keep the
    terminal, the logs and the one-line errors clean."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "w") as devnull:
            for fd in fds:
                os.dup2(devnull.fileno(), fd)
            yield
    finally:
        for stream in (sys.stdout, sys.stderr):  # what Python buffered inside goes to /dev/null too; a stream closed or
            with contextlib.suppress(ValueError, OSError):  # replaced meanwhile must not keep the fds pointing there
                stream.flush()
        for fd, copy in zip(fds, saved):
            os.dup2(copy, fd)
            os.close(copy)


def _register_bullet() -> None:
    if "HalfCheetahBulletEnv-v0" not in gym.registry:
        with quiet_stdout((1, 2)):
            import pybullet  # noqa: F401  (prints its build time to fd 2 on import; gym.make would import it later)
            import pybullet_envs_gymnasium  # noqa: F401  (registers the *BulletEnv-v0 ids)


def check_env_id(env_id: str, aliases: tuple[str, ...] = ("halfcheetah", "ant", "walker2d", "hopper", "pendulum")) -> None:
    """Fail before any work when `env_id` is not a registered Gymnasium id (`module:Id` imports `module` first)."""
    if ":" in env_id:
        module, _, bare = env_id.partition(":")
        try:
            importlib.import_module(module)
        except ImportError as e:
            raise ConfigError(f"env={env_id!r}: cannot import module {module!r} ({e})") from None
        env_id = bare
    if "Bullet" in env_id:
        _register_bullet()
    if env_id not in gym.registry:
        _register_bullet()
        close = difflib.get_close_matches(env_id, list(gym.registry), n=3)
        hint = (f"; did you mean {', '.join(close)}?" if close
                else f"; use an alias (env={' | '.join(aliases)}), a registered Gymnasium id, or module:Id for an env "
                     "that a module of yours registers on import")
        raise ConfigError(f"env={env_id!r}: not a registered Gymnasium id{hint}")


@functools.cache
def check_env_spaces(env_id: str) -> tuple[int, int]:
    """Fail before any work when `env_id` is not continuous control: every algorithm here needs flat, bounded Box spaces.
    Returns (observation size, action size)."""
    env = make_env(env_id)
    try:
        obs, act = env.observation_space, env.action_space
    finally:
        env.close()
    if not isinstance(act, gym.spaces.Box) or len(act.shape) != 1:
        raise ConfigError(f"env={env_id!r}: its action space is {act}; allowed are envs with a flat Box action space (continuous control)")
    if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))):
        raise ConfigError(f"env={env_id!r}: its action bounds are not finite ({act}); allowed are bounded Box action spaces")
    if not isinstance(obs, gym.spaces.Box) or len(obs.shape) != 1:
        raise ConfigError(f"env={env_id!r}: its observation space is {obs}; allowed are envs with a flat Box observation space")
    return int(obs.shape[0]), int(act.shape[0])


def _install_hint(message: str) -> str:
    """What to install, from a Gymnasium `DependencyNotInstalled` message (its last `pip install ...` command)."""
    commands = re.findall(r"`(pip install [^`]+)`", message)
    return commands[-1] if commands else "the package it names"


def make_env(env_id: str) -> gym.Env:
    """A fresh environment (with Gymnasium's TimeLimit, so truncation is reported apart from termination)."""
    check_env_id(env_id)
    env_id = env_id.rpartition(":")[2] if ":" in env_id else env_id
    env = None
    try:
        with quiet_stdout():  # PyBullet connects (and prints) at the first reset; results use explicitly seeded resets only
            env = gym.make(env_id)
            env.reset(seed=0)
    except gym.error.DependencyNotInstalled as e:  # e.g. BipedalWalker-v3 without Box2D
        _close_quietly(env)
        reason = str(e).strip().splitlines()[0].split(",")[0] if str(e).strip() else "a dependency is missing"
        raise ConfigError(f"env={env_id!r}: {reason}; install it: {_install_hint(str(e))}") from None
    except BaseException:
        _close_quietly(env)  # a reset that fails: what it opened (a PyBullet physics client) is closed now, not by the collector
        raise
    return env


def _close_quietly(env: gym.Env | None) -> None:
    if env is not None:
        with contextlib.suppress(Exception):
            env.close()
