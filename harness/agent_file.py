"""`agent.pt`: what a finished run learned, small, and safe to load from anyone.

It holds the online networks' weights (not the targets, which only training reads) and what is needed to rebuild the agent (algorithm, resolved config, the
env's spaces) and to act as it did (its extra state: DBDDPG's confidence EMA, Multi-TD3's current head), but
no replay buffer, optimiser state or generators. Every value is a tensor, a number, a string, a list or a
dict, so `torch.load(path, weights_only=True)` reads it: a shared agent file cannot run code.

The resume checkpoint (`checkpoint.pt`) is written so that it loads the same way (its replay buffer is
stored as tensors) and carries what it belongs to: its format and the run's config and seed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

import algorithms
from algorithms.config import ConfigError

from .rundir import AGENT

AGENT_FORMAT = 1
CHECKPOINT_FORMAT = 2  # 1: before checkpoints carried their identity and loaded weights-only


def tensors_for_weights_only(tree):
    """numpy arrays -> tensors, everywhere in a nested dict/list (what `weights_only=True` can read back)."""
    if isinstance(tree, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(tree))
    if isinstance(tree, dict):
        return {k: tensors_for_weights_only(v) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return type(tree)(tensors_for_weights_only(v) for v in tree)
    return tree


def load_weights_only(path: Path, what: str, way_out: str, map_location="cpu") -> dict:
    """`torch.load(weights_only=True)`, with any failure as one line naming the file and the way out."""
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no {what} here; {way_out}") from None
    except Exception as e:  # truncated, garbage, or a pickle that needs code to load
        reason = str(e).strip().splitlines()[0][:120] if str(e).strip() else type(e).__name__
        raise ConfigError(f"{path}: not a readable {what} ({type(e).__name__}: {reason}); {way_out}") from None
    if not isinstance(state, dict):
        raise ConfigError(f"{path}: not a {what} (holds a {type(state).__name__}); {way_out}")
    return state


def atomic_torch_save(path: Path, obj) -> None:
    """`torch.save(obj)` to `path`, atomically. Through a file object, not the path: torch then names the archive's folder
    `archive` rather than after the temporary's random name, and a full disk is an OSError (ENOSPC), which a path turns into
    an opaque RuntimeError."""
    from .io import atomic_write

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            torch.save(obj, f)

    atomic_write(Path(path), write)


def _space(space) -> dict:
    return {"low": torch.as_tensor(np.asarray(space.low, np.float32)), "high": torch.as_tensor(np.asarray(space.high, np.float32))}


def save_agent(path: Path, agent: algorithms.Agent, cfg: dict, observation_space, action_space) -> None:
    state = {"format": AGENT_FORMAT, "kind": "agent", "algorithm": agent.name, "config": cfg,
             "observation_space": _space(observation_space), "action_space": _space(action_space),
             "networks": {k: v.state_dict() for k, v in agent.networks().items() if not k.endswith("_target")},
             "extra": tensors_for_weights_only(agent.extra_state())}
    atomic_torch_save(path, state)


def load_agent(path: Path, device: str = "cpu") -> tuple[algorithms.Agent, dict]:
    """Rebuild the agent of `agent.pt`; returns (agent, the run's config). Refuses other formats in one line."""
    import gymnasium as gym

    path = Path(path)
    state = load_weights_only(path, "agent file", "it is written when a run finishes (python -m harness train ...)", device)
    if state.get("kind") != "agent":
        raise ConfigError(f"{path}: not an agent file (kind={state.get('kind')!r}); {AGENT} is written when a run finishes")
    if state.get("format") != AGENT_FORMAT:
        raise ConfigError(f"{path}: agent format {state.get('format')!r}; this harness reads format {AGENT_FORMAT} (a newer harness wrote it?)")
    name = state.get("algorithm")
    if name not in algorithms.REGISTRY:
        raise ConfigError(f"{path}: algorithm {name!r} is not one this harness knows ({', '.join(sorted(algorithms.REGISTRY))})")
    cfg = state["config"]
    spaces = [gym.spaces.Box(s["low"].numpy(), s["high"].numpy(), dtype=np.float32) for s in (state["observation_space"], state["action_space"])]
    agent = algorithms.make(name, *spaces, cfg["algo"], int(cfg["seed"]), device, cfg.get("precision", "fp32"))
    nets = agent.networks()
    for k, net in nets.items():  # targets are not kept: they only matter to training, and a copy keeps them consistent
        net.load_state_dict(state["networks"][k.removesuffix("_target")])
    agent.load_extra_state(state["extra"])
    return agent, cfg
