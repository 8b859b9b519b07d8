"""`<out>/reproduce.json`: every training command of an output folder, recorded when it starts and when it ends (and, in
the same form, `<studies>/<study>.json`: every launch of a sweep's study, `sweeps.__main__`).

Each entry: the target and command line, its parallel jobs, `started` and `finished` (UTC), its wall time, `status`
(running, finished, interrupted, or detached: a Slurm client that stopped following its jobs), its pid and host, its
`sitting` id (host:pid:started:k, k numbering this process's sittings; recorded in the `attempts` of every run it
launches, so a report credits a command with exactly the attempts that name it), and what it made: `trials_trained` with their ids (`trials`: the trials whose
run this command's own processes trained, by the pid each run's meta.json records, so a command that found a trial
trained by another counts nothing for it) and `profiles_made`. One writer at a time (a lock on the folder), so two commands
in one folder each keep their own entry.
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import json
import math
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from .config import ConfigError
from .io import atomic_write_json
from .status import RUNNING, host_name

FILE = "reproduce.json"
DETACHED = "detached"  # an entry's status: a Slurm client stopped following its jobs, which ran on (`harness.backends.Detached`)
_SITTINGS = itertools.count()  # this process's sittings, numbered: the last part of each one's id
HEARTBEAT_S = 30.0  # how often a running command's entry updates its wall time (a SIGKILL loses at most this)


def command_history(previous: dict) -> list[dict]:
    """The training commands recorded in a `reproduce.json` so far (oldest first). A file written before the history
    existed holds one command, flat: it becomes the first entry."""
    if "history" in previous:
        return list(previous["history"])
    if "wall_time_s" in previous and "command" in previous:
        words = previous["command"].split()
        target = words[words.index("reproduce") + 1] if "reproduce" in words[:-1] else "?"
        return [{"target": target, "command": previous["command"], "wall_time_s": round(float(previous["wall_time_s"]), 1),
                 "jobs": previous.get("jobs"), "finished": None, "trials_trained": None}]
    return []


def _refuse(path: Path, what: str) -> ConfigError:
    way_out = f"move it aside (mv {path} {path}.broken) and rerun: a new history starts there, the runs are kept"
    return ConfigError(f"{path}: {what}; {way_out}")


def read_run_info(path: Path) -> dict:
    """`<out>/reproduce.json`, checked before any work: a broken one is one line naming the file and the way out."""
    try:
        text = path.read_text()
    except (FileNotFoundError, NotADirectoryError):
        return {}
    except (OSError, UnicodeDecodeError) as e:
        raise _refuse(path, f"unreadable ({getattr(e, 'strerror', None) or type(e).__name__})") from None
    try:
        info = json.loads(text)
    except json.JSONDecodeError as e:
        raise _refuse(path, f"not valid JSON ({e.msg} at line {e.lineno}, column {e.colno}: cut or edited?)") from None
    history = info.get("history", []) if isinstance(info, dict) else None
    if not isinstance(history, list) or not all(isinstance(h, dict) and isinstance(h.get("command"), str) for h in history):
        raise _refuse(path, "not a reproduce.json (expected an object whose history is a list of commands)")
    if "history" not in info and "command" in info and not isinstance(info.get("wall_time_s"), (int, float)):
        raise _refuse(path, "not a reproduce.json (its command has no wall_time_s number)")
    _check_wall_times(path, history, info)
    return info


def _check_wall_times(path: Path, history: list[dict], info: dict) -> None:
    """Every recorded wall time is a finite number of seconds >= 0; else one line naming the entry."""
    for i, h in enumerate([*history, info]):
        wall = h.get("wall_time_s")
        if wall is not None and (isinstance(wall, bool) or not isinstance(wall, (int, float)) or not math.isfinite(wall) or wall < 0):
            where = f"history[{i}]" if i < len(history) else "its last command"
            raise _refuse(path, f"{where}.wall_time_s={wall!r}: a wall time is a finite number of seconds >= 0 (edited?)")


@contextlib.contextmanager
def locked(out: Path) -> Iterator[None]:
    """One writer of reproduce.json (and of the reports that quote it) at a time in an output folder."""
    fd = os.open(out, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


class Sitting:
    """This command's entry in `<out>/reproduce.json`: written when training starts (`running`, with its pid), its wall
    time kept current every HEARTBEAT_S, then `finished` or `interrupted` (Ctrl-C, SIGTERM) with its wall time, so every
    sitting is listed even when it did not end well (a SIGKILL leaves it `running` with a dead pid)."""

    def __init__(self, out: Path, target: str, command: str, jobs: int, file: str = FILE, extra: dict | None = None):
        self.path, self.out, self.t0 = out / file, out, time.perf_counter()
        started = _now()
        sitting = f"{host_name()}:{os.getpid()}:{started}:{next(_SITTINGS)}"  # two in one second of one process differ
        self.entry = {"target": target, "command": command, "wall_time_s": 0.0, "jobs": jobs, "finished": None, "trials_trained": None,
                      "status": RUNNING, "pid": os.getpid(), "host": host_name(), "started": started, "sitting": sitting,
                      **(extra or {})}
        self._stop = threading.Event()
        self._update()
        self._beat = threading.Thread(target=self._heartbeat, name="reproduce-json-heartbeat", daemon=True)
        self._beat.start()

    @property
    def id(self) -> str:
        """This entry's `sitting` id (host:pid:started:k), which every attempt this command launches records."""
        return self.entry["sitting"]

    def _mine(self, history: list[dict]) -> int | None:
        return next((i for i, h in enumerate(history) if h.get("sitting") == self.entry["sitting"]), None)

    def _update(self, top: dict | None = None) -> list[dict]:
        with locked(self.out):
            info = read_run_info(self.path)
            history = command_history(info)
            mine = self._mine(history)
            self.entry["wall_time_s"] = round(time.perf_counter() - self.t0, 1)
            if mine is None:
                history.append(dict(self.entry))
            else:
                history[mine] = dict(self.entry)
            atomic_write_json(self.path, {**{k: v for k, v in info.items() if k != "history"}, **(top or {}), "history": history})
            return history

    def _heartbeat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            try:
                self._update()
            except (OSError, ConfigError):  # a full disk or a file broken meanwhile: the end of the command says so
                pass

    def end(self, status: str, trained: list[str], profiles_made: int, top: dict | None = None) -> list[dict]:
        """Record how the command ended and what it trained (`trained`: the trial ids its own processes trained)."""
        return self.close(status, {"trials_trained": len(trained), "trials": sorted(trained), "profiles_made": profiles_made}, top)

    def close(self, status: str, fields: dict, top: dict | None = None) -> list[dict]:
        """Record how the command ended (`status`, the time) and what it made (`fields`); stop the heartbeat."""
        self._stop.set()
        self._beat.join()
        self.entry.update(status=status, finished=_now(), **fields)
        return self._update(top)
