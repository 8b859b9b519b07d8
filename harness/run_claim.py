"""Claiming a run directory for a trial: the folder is checked, then locked, then cleared of what a killed writer left.

In that order, so that a folder refused (a file, a foreign folder, another config's run, a run file that cannot be
read) is left exactly as it was, without a `.lock`. The lock makes one writer per run directory: a second command on
the same run waits for the first (an orphaned worker, say), and says for which pid. Under the lock no other process
writes the run's files, so the temporaries of its atomic writes (`.NAME.<random>.tmp`) that are there were left by a
process killed mid-write, and are removed.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import threading
from collections.abc import Mapping
from pathlib import Path

from algorithms.config import ConfigError

from . import rundir
from .rundir import AGENT, CHECKPOINT, CONFIG, EVALUATIONS, LOCK, META, METRICS, PROGRESS, VISITS, comparable_config
from .status import LEASE_BEAT_S, host_name

RUN_MARKERS = (CONFIG, META, CHECKPOINT, LOCK)  # a folder holding one of these is a run directory (perhaps one cut short)
RUN_FILES = (CONFIG, META, CHECKPOINT, AGENT, EVALUATIONS, METRICS, PROGRESS, VISITS)  # what a trial writes atomically


def check_run_dir(run_dir: Path) -> None:
    """Refuse, before anything is created, a run_dir that cannot be one: a file, a symlink to nothing (on the way to it), or a
    folder with files that no run wrote (training there would mix a run's files into someone else's)."""
    run_dir = Path(run_dir)
    for p in (run_dir, *run_dir.parents):
        if p.is_symlink() and not p.exists():
            raise ConfigError(f"run_dir={str(run_dir)!r}: {p} is a dangling symlink (to {os.readlink(p)!r}); remove it or point it at a "
                              "folder")
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"run_dir={str(run_dir)!r}: is a file, not a folder; choose another run_dir")
    if run_dir.is_dir():
        _refuse_foreign_files(run_dir)


def _refuse_foreign_files(run_dir: Path) -> None:
    try:
        entries = sorted(p.name for p in run_dir.iterdir())
    except OSError as e:
        raise ConfigError(f"run_dir={str(run_dir)!r}: cannot read there ({e.strerror}); choose another run_dir") from None
    if entries and not any(name in entries for name in RUN_MARKERS):
        shown = ", ".join(entries[:3]) + (f" and {len(entries) - 3} more" if len(entries) > 3 else "")
        raise ConfigError(f"run_dir={str(run_dir)!r}: holds files that are not a run's ({shown}); a run_dir is a new or empty folder "
                          "or one a run wrote; choose another run_dir")


def held_run(cfg: Mapping, run_dir: Path) -> tuple[dict | None, dict | None]:
    """(config.yaml, meta.json) of the run that `run_dir` holds for `cfg`, (None, None) where it holds none yet. Refused in one
    line: another config's run, a run file that cannot be read, a meta.json without its config.yaml (a run writes its
    config first, so that is no run of this harness). Checked before the lock is taken, and again under it."""
    old = rundir.read_config(run_dir)
    if old is None:
        if (Path(run_dir) / META).exists():
            raise ConfigError(f"run_dir={str(run_dir)!r}: holds a {META} but no {CONFIG}, so no run this harness can continue; "
                              f"choose another run_dir, or {rundir.fresh_start_hint(run_dir)}")
        return None, None
    if comparable_config(old) != comparable_config(cfg):
        raise ConfigError(f"run_dir={str(run_dir)!r}: holds a run with a different config; choose another run_dir or delete it")
    return old, rundir.read_meta(run_dir)


def _holder() -> str:
    """Who holds a run's lock, as its lock file says it: host, pid and Slurm job (read by whoever waits for it)."""
    from .run_meta import slurm_job_id

    job = slurm_job_id()
    return f"host {host_name()} pid {os.getpid()}" + (f" (Slurm job {job})" if job else "")


def _renew(path: Path, stop: threading.Event) -> None:
    """Renew the lease (the lock file's modification time) every LEASE_BEAT_S until `stop`: a reader on another host takes
    a lease older than LEASE_S for a lost holder (`harness.status.effective_status`)."""
    while not stop.wait(LEASE_BEAT_S):
        with contextlib.suppress(OSError):
            os.utime(path)


@contextlib.contextmanager
def run_lock(run_dir: Path):
    """The run dir's lock, held while inside (the folder is made first); says once, naming its holder (host, pid, Slurm
    job), when it has to wait for it. Its lease is renewed while it is held, so that a node lost with it is seen, from
    any host, within LEASE_S. The lock file stays: it marks the folder as a run's."""
    run_dir = Path(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        lock = open(run_dir / LOCK, "a+")
    except OSError as e:
        raise ConfigError(f"run_dir={str(run_dir)!r}: cannot write there ({e.strerror}); choose another run_dir") from None
    with lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            holder = lock.read().strip() or "unknown"
            holder = holder if not holder.isdigit() else f"pid {holder}"
            print(f"waiting for {run_dir}: {holder} is training it (its lock is freed when it ends)", file=sys.stderr, flush=True)
            fcntl.flock(lock, fcntl.LOCK_EX)
        lock.seek(0)
        lock.truncate()
        lock.write(f"{_holder()}\n")
        lock.flush()
        os.utime(run_dir / LOCK)
        stop = threading.Event()
        beat = threading.Thread(target=_renew, args=(run_dir / LOCK, stop), name="run-lease", daemon=True)
        beat.start()
        try:
            yield
        finally:
            stop.set()
            beat.join()


def remove_leftover_temporaries(run_dir: Path) -> list[Path]:
    """Remove the temporaries of the run's own atomic writes (`harness.io.atomic_write`'s `.NAME.<random>.tmp`, for each file
    a trial writes) that a process killed mid-write left; call it under the run's lock. Any other file is left alone.
    Returns what was removed."""
    leftovers = [tmp for name in RUN_FILES for tmp in Path(run_dir).glob(f".{name}.*.tmp") if tmp.is_file()]
    for tmp in leftovers:
        tmp.unlink(missing_ok=True)
    return leftovers
