"""`agent.pt`: what a finished run learned, small, and safe to load from anyone; and how the resume checkpoint is read.

It holds the online networks' weights (not the targets, which only training reads) and what is needed to rebuild the
agent (algorithm, resolved config, the env's spaces) and to act as it did (its extra state: DBDDPG's confidence EMA,
Multi-TD3's current head), but no replay buffer, optimiser state or generators. Every value is a tensor, a number, a
string, a list or a dict, so `torch.load(path, weights_only=True)` reads it: a shared agent file cannot run code.

The resume checkpoint (`checkpoint.pt`) is written so that it loads the same way (its replay buffer is stored as
tensors) and carries what it belongs to: its format and the run's config and seed. `read_checkpoint` is the one check
of it, for a resume and for `python -m harness evaluate` alike.

Either file is a torch zip: its CRCs are checked before it is loaded (torch does not check them, so a changed byte
would load silently), and a failure to read it is one line naming the file, with no torch warning printed around it.
"""

from __future__ import annotations

import errno
import os
import re
import warnings
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

import algorithms
from algorithms.config import ConfigError

from . import rundir
from .io import atomic_write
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


def _reason(e: BaseException) -> str:
    """One line of why torch could not load a file: its error's first sentence (for a weights-only refusal, the sentence
    that names the object only code could rebuild), without terminal colours."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(e)).strip()
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    line = next((ln.split("WeightsUnpickler error:", 1)[1].strip() for ln in lines if "WeightsUnpickler error:" in ln),
                lines[0] if lines else "")
    return f"{type(e).__name__}: {line.split('. ')[0][:120]}" if line else type(e).__name__


def check_crcs(path: Path, what: str, way_out: str) -> None:
    """Every entry of the torch zip at `path` against its CRC; a missing, cut, non-zip or changed file is one line."""
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no {what} here; {way_out}") from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError) as e:
        raise ConfigError(f"{path}: not a readable {what} ({type(e).__name__}: {str(e)[:100]}); {way_out}") from None
    if bad is not None:
        raise ConfigError(f"{path}: corrupted (entry {bad} fails its CRC check: the file changed after it was written); {way_out}")


def load_weights_only(path: Path, what: str, way_out: str, map_location="cpu") -> dict:
    """`torch.load(weights_only=True)`, with any failure as one line naming the file and the way out. Torch's warnings
    while it reads (a TorchScript archive, say) are held back: after a refusal the line says it all; after a load that
    worked they are shown."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            state = torch.load(path, map_location=map_location, weights_only=True)
        except FileNotFoundError:
            raise ConfigError(f"{path}: no {what} here; {way_out}") from None
        except Exception as e:  # truncated, garbage, or a pickle that needs code to load
            raise ConfigError(f"{path}: not a readable {what} ({_reason(e)}); {way_out}") from None
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if not isinstance(state, dict):
        raise ConfigError(f"{path}: not {_article(what)} (holds a {type(state).__name__}); {way_out}")
    return state


def _article(what: str) -> str:
    return f"{'an' if what[:1] in 'aeiou' else 'a'} {what}"


FIRST_SHOWN = ("algo.name", "seed", "env.id")  # what tells two runs apart at a glance, shown before any other key


def config_differences(theirs: Mapping, mine: Mapping, mine_is: str = "this run", limit: int = 4) -> str:
    """`key=theirs (this run: mine)` for the keys where two comparable configs differ (`algo.key` inside a group), the
    algorithm, seed and env first, at most `limit` of them; empty when they agree."""
    shown = {}
    for key in sorted(set(theirs) | set(mine)):
        a, b = theirs.get(key), mine.get(key)
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            shown |= {f"{key}.{k}": f"{key}.{k}={a.get(k)!r} ({mine_is}: {b.get(k)!r})" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)}
        elif a != b:
            shown[key] = f"{key}={a!r} ({mine_is}: {b!r})"
    order = sorted(shown, key=lambda k: FIRST_SHOWN.index(k) if k in FIRST_SHOWN else len(FIRST_SHOWN))
    more = f" and {len(order) - limit} more" if len(order) > limit else ""
    return ", ".join(shown[k] for k in order[:limit]) + more


def read_checkpoint(path: Path, identity: Mapping, map_location="cpu") -> dict:
    """The resume state in `path` as a resume reads it: CRCs checked (`rundir.verify_checkpoint`), loaded weights-only, of
    this harness's format and of the run whose comparable config is `identity`. Any failure is one line naming the file
    and the way out."""
    path = Path(path)
    way_out = f"delete it to restart this run from step 0 (rm {path})"
    rundir.verify_checkpoint(path)
    state = load_weights_only(path, "checkpoint", way_out, map_location)
    if state.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"{path}: checkpoint format {state.get('format')!r}, this harness resumes format {CHECKPOINT_FORMAT}; {way_out}")
    theirs = state.get("identity") or {}
    if theirs != dict(identity):
        raise ConfigError(f"{path}: a checkpoint of another run ({config_differences(theirs, identity) or 'other settings'}); {way_out}")
    return state


class _WholeWrites:
    """The file `torch.save` writes to. torch's zip writer swallows an OSError of a write (a full disk) and fails later
    with its own RuntimeError ("unexpected pos ..."), and it ignores a short count: here a short write is finished, a
    write that makes no progress is a full disk, and the first OSError is kept so that `atomic_torch_save` raises it."""

    def __init__(self, f):
        self.f, self.error = f, None

    def write(self, data) -> int:
        view, done = memoryview(data).cast("B"), 0
        try:
            while done < len(view):
                n = self.f.write(view[done:])
                if not n:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                done += n
        except OSError as e:
            self.error = self.error or e
            raise
        return done

    def __getattr__(self, name):
        return getattr(self.f, name)


def atomic_torch_save(path: Path, obj) -> None:
    """`torch.save(obj)` to `path`, atomically. Through a file object, not the path: torch then names the archive's folder
    `archive` rather than after the temporary's random name, and a full disk is the OSError (ENOSPC) of the write that
    failed, which a path (or torch's own error after a failed write) turns into an opaque RuntimeError."""

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            sink = _WholeWrites(f)
            try:
                torch.save(obj, sink)
            except Exception:
                if sink.error is not None:
                    raise sink.error from None
                raise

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
    """Rebuild the agent of `agent.pt`; returns (agent, the run's config). A file that is not a whole agent file of this
    harness's format (CRCs, kind, format, algorithm, contents) is refused in one line."""
    import gymnasium as gym

    path = Path(path)
    way_out = "it is written when a run finishes (python -m harness train ...)"
    check_crcs(path, "agent file", way_out)
    state = load_weights_only(path, "agent file", way_out, device)
    if state.get("kind") != "agent":
        raise ConfigError(f"{path}: not an agent file (kind={state.get('kind')!r}); {AGENT} is written when a run finishes")
    if state.get("format") != AGENT_FORMAT:
        raise ConfigError(f"{path}: agent format {state.get('format')!r}; this harness reads format {AGENT_FORMAT} (a newer harness wrote it?)")
    name = state.get("algorithm")
    if name not in algorithms.REGISTRY:
        raise ConfigError(f"{path}: algorithm {name!r} is not one this harness knows ({', '.join(sorted(algorithms.REGISTRY))})")
    try:
        cfg = state["config"]
        spaces = [gym.spaces.Box(s["low"].numpy(), s["high"].numpy(), dtype=np.float32) for s in (state["observation_space"], state["action_space"])]
        agent = algorithms.make(name, *spaces, cfg["algo"], int(cfg["seed"]), device, cfg.get("precision", "fp32"))
        for k, net in agent.networks().items():  # targets are not kept: they only matter to training, and a copy keeps them consistent
            net.load_state_dict(state["networks"][k.removesuffix("_target")])
        agent.load_extra_state(state["extra"])
    except ConfigError:
        raise
    except Exception as e:  # a readable file with the wrong contents: missing keys, tensors of the wrong shape
        raise ConfigError(f"{path}: not a usable agent file ({_reason(e)}); {AGENT} is written when a run finishes") from None
    return agent, cfg
