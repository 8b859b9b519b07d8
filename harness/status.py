"""One status vocabulary for a run, and how a reader tells a live run from a dead one.

Every command says a run's status in these words and no others: meta.json, the planner (`harness.runner.status_of`,
`reproduce --dry-run`), the records the reports read (`harness.records`), the reports' trial tables, `evaluate` and the
sweep report.

Written into meta.json by the process that trains the run (`harness.train`):
  running      a process trains it (or did, and was killed without a word: `effective_status` reads that as interrupted)
  finished     it reached its last step, or its env's solved rule stopped it, and sealed its files
  failed       an error ended it; the error is in meta.json
  interrupted  Ctrl-C, SIGTERM or a full disk ended it; it resumes from its checkpoint
  stopped      the evaluation callback asked it to stop (an Optuna pruner)

Written into one attempt of meta.json's `attempts` only (the run itself is `interrupted`, and resumes):
  preempted    Slurm signalled the job well before its time limit (a preemption; submitit's rule) and requeued it

Read from the disk, never written:
  missing      no meta.json: the run has not started
  unreadable   meta.json does not parse
  unknown      meta.json parses but holds no status
  stale        the run directory holds a run of another config (the planner refuses to touch it)
  altered      says finished, but a file or a field differs from its seal (`harness.rundir.verify_manifest`)
  not counted  says finished, but its files fail another check (cut, short of the last step, another config)
  resumable    not finished, and a checkpoint is there to resume from

A report counts `finished` only. The planner trains again what is `missing`, `resumable`, `interrupted`, `failed`,
`stopped`, `unknown`, `altered` or `not counted`, waits for nothing and never overwrites `stale`.
"""

from __future__ import annotations

import os
import platform
import socket
import time
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path

RUNNING, FINISHED, FAILED, INTERRUPTED, STOPPED = "running", "finished", "failed", "interrupted", "stopped"
PREEMPTED = "preempted"  # an attempt's status only
MISSING, UNREADABLE, UNKNOWN, STALE, ALTERED, NOT_COUNTED, RESUMABLE = (
    "missing", "unreadable", "unknown", "stale", "altered", "not counted", "resumable")

WRITTEN = (RUNNING, FINISHED, FAILED, INTERRUPTED, STOPPED)  # the words meta.json holds
READ = (MISSING, UNREADABLE, UNKNOWN, STALE, ALTERED, NOT_COUNTED, RESUMABLE)  # the words only a reader says
SAYS_FINISHED_NOT_COUNTED = (NOT_COUNTED, ALTERED)  # a report lists these under "Runs not counted"


def host_name() -> str:
    return socket.gethostname() or platform.node()


def _boot_time() -> float | None:
    try:
        for line in Path("/proc/stat").read_text().splitlines():
            if line.startswith("btime "):
                return float(line.split()[1])
    except (OSError, ValueError):
        pass
    return None


def _proc_stat_fields(pid: int) -> list[str] | None:
    """/proc/<pid>/stat's fields after the command name (which may hold spaces): [state, ppid, ...]; None where unreadable."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def _process_start(pid: int) -> float | None:
    """Start time (epoch seconds) of a live process, from /proc; None where /proc cannot tell."""
    boot, fields = _boot_time(), _proc_stat_fields(pid)
    try:
        ticks = int(fields[19])  # field 22 of /proc/<pid>/stat
    except (TypeError, ValueError, IndexError):
        return None
    return None if boot is None else boot + ticks / os.sysconf("SC_CLK_TCK")


def pid_alive(pid, started: str | None = None) -> bool:
    """Whether process `pid` lives on this host. A zombie (exited, not yet reaped because its parent was killed) is dead,
    though its pid answers. With `started` (an ISO time the process wrote), a live pid that began after it is another
    process that reuses the number, so the recorded process is dead."""
    try:
        pid = int(pid)
    except (TypeError, ValueError):
        return False
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # someone else's process: alive
    except OSError:
        return False
    fields = _proc_stat_fields(pid)
    if fields and fields[0] == "Z":
        return False
    if started:
        try:
            began = datetime.fromisoformat(started).timestamp()
        except (TypeError, ValueError):
            return True
        start = _process_start(pid)
        if start is not None and start > began + 2.0:  # the process writes `started` after it starts; 2 s of clock slack
            return False
    return True


LOCK_FILE = ".lock"  # harness.rundir.LOCK: the writer's lock, whose modification time is its lease
LEASE_BEAT_S = 30.0  # how often a trial's process renews its lease (`harness.run_claim.run_lock`)
LEASE_S = 300.0  # a lease not renewed for this long is lost: its holder is dead, or its host (a lost node)


def lease_age_s(run_dir: Path | str) -> float | None:
    """Seconds since the run's lock was last renewed by its holder (the lock file's modification time, which the holder
    touches every LEASE_BEAT_S); None where there is no lock file."""
    try:
        return time.time() - (Path(run_dir) / LOCK_FILE).stat().st_mtime
    except OSError:
        return None


def effective_status(meta: Mapping | None, run_dir: Path | str | None = None) -> str:
    """meta.json's status, read honestly: `running` whose process is dead on this host is `interrupted` (killed without a
    word). A run recorded on another host is checked by its lease (with `run_dir`): a lock not renewed for LEASE_S means
    its process or its node is gone, so `interrupted`; without `run_dir` it cannot be checked from here and keeps
    `running`. No meta.json: `missing`; one without a status: `unknown`."""
    if meta is None:
        return MISSING
    status = str(meta.get("status", UNKNOWN))
    if status != RUNNING:
        return status
    host = meta.get("host")
    if host is not None and host != host_name():
        age = lease_age_s(run_dir) if run_dir is not None else None
        return INTERRUPTED if run_dir is not None and (age is None or age > LEASE_S) else status
    if "pid" in meta and not pid_alive(meta["pid"], meta.get("started")):
        return INTERRUPTED
    return status
