"""meta.json as a trial writes it: the one owner of its schema on the writing side (`harness.rundir` reads and checks it).

A trial writes meta.json three times at most:
  - `write_running` when it starts: status `running`, the run's seed, algo and env, provenance (commit, versions,
    machine, threads), this process's pid and host, and `attempts`: the earlier attempts it continues, then its own
    (`attempt_record`: commit, start, host, pid, command, the sitting that launched it, the Slurm job id);
  - `write_finished` once its files are written: status `finished`, wall time, steps, episodes, `diverged`, the time it
    finished, what the trial adds (`finished_fields`: a success env's successes), its attempt completed, the
    `manifest` of every file a reader reads, and the `seal` over all of it (`rundir.sealed`);
  - `write_ended` when something ends it first: `interrupted` (Ctrl-C, SIGTERM, a full disk: resumable), `stopped` (the
    evaluation callback asked), else `failed`, with the error and the step it got to. On a full disk it is written in
    place; if even that fails it keeps `running` with this pid, which readers take for interrupted once the process has
    ended (`harness.status.effective_status`).
The status words are `harness.status`'s.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shlex
import sys
from datetime import datetime, timezone
from pathlib import Path

from . import provenance, rundir
from .io import atomic_write_json, json_text
from .rundir import CONFIG, EVALUATIONS, META, METRICS
from .status import FAILED, FINISHED, INTERRUPTED, PREEMPTED, RUNNING, STOPPED, host_name
from .trials import TrialStopped

NO_ROOM = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)  # a full disk, a full quota, the file-size limit: resumable once freed


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def slurm_job_id(environ=os.environ) -> str | None:
    """This process's Slurm job: `ARRAY_TASK` for an array task (as squeue and submitit name it), else the job id; None
    off Slurm."""
    array, task = environ.get("SLURM_ARRAY_JOB_ID"), environ.get("SLURM_ARRAY_TASK_ID")
    if array and task:
        return f"{array}_{task}"
    return environ.get("SLURM_JOB_ID") or None


def attempt_record(commit: str | None, started: str, launched: dict | None = None) -> dict:
    """This process's entry of meta.json's `attempts`, as it starts: commit, start, host, pid, the command that launched the
    trial and the sitting it belongs to (`launched`: a `reproduce` or sweep passes its own command line and its
    reproduce.json entry's `sitting` id; a `train` alone records its own command line and no sitting), the Slurm job id (null
    off Slurm). `_end_attempt` completes it."""
    launched = launched or {}
    command = launched.get("command") or shlex.join(["python", *sys.argv])
    return {"commit": commit, "started": started, "from_step": None, "host": host_name(), "pid": os.getpid(), "command": command,
            "sitting": launched.get("sitting"), "slurm_job_id": slurm_job_id()}


def write_running(cfg: dict, run_dir: Path, earlier: list[dict], device: str, launched: dict | None = None) -> dict:
    """meta.json `running`, this process's attempt after the `earlier` ones; returns the meta."""
    commit, started = provenance.git_commit(), now()
    attempt = attempt_record(commit, started, launched)
    meta = {"status": RUNNING, "seed": cfg["seed"], "algo": cfg["algo"]["name"], "env": cfg["env"]["id"],
            "commit": commit, "versions": provenance.versions(), "machine": provenance.machine(device),
            "threads": cfg["threads"], "flush_denormal": True, "started": started,
            "pid": os.getpid(), "host": host_name(), "attempts": [*earlier, attempt]}
    atomic_write_json(run_dir / META, meta)
    return meta


def write_finished(run_dir: Path, meta: dict, trial, own_files: list[str]) -> None:
    """meta.json `finished`, with the manifest of config, evaluations, metrics and the trial's `own_files`, sealed."""
    finished = {"status": FINISHED, "wall_time_s": round(trial.wall, 3), "steps": trial.step, "episodes": trial.episode,
                "diverged": trial.diverged, "finished": now(), **trial.finished_fields()}
    _end_attempt(meta["attempts"], trial, FINISHED, finished["finished"])
    finished["manifest"] = rundir.manifest_of(run_dir, [CONFIG, EVALUATIONS, METRICS, *own_files])  # what a reader checks
    atomic_write_json(run_dir / META, rundir.sealed({**meta, **finished}))


def write_ended(run_dir: Path, meta: dict, trial, e: BaseException) -> None:
    """meta.json for a run that `e` ended before it finished (`trial`: None if it ended before its trial was built)."""
    meta.update(status=ended_status(e), error=f"{type(e).__name__}: {e}", failed_at_step=trial.step if trial else 0)
    _end_attempt(meta["attempts"], trial, attempt_status(e, meta["status"]), now())
    _write_anyway(run_dir / META, meta)


def ended_status(e: BaseException) -> str:
    """The status of a run that `e` ended: Ctrl-C, SIGTERM and no room to write (NO_ROOM) leave it resumable
    (`interrupted`), a callback's stop is `stopped`, anything else `failed`."""
    if isinstance(e, KeyboardInterrupt) or (isinstance(e, OSError) and e.errno in NO_ROOM):
        return INTERRUPTED
    return STOPPED if isinstance(e, TrialStopped) else FAILED


def attempt_status(e: BaseException, status: str) -> str:
    """The status of this process's attempt: `preempted` where Slurm's signal said so (`harness.backends.Requeued` with
    `preempted`: USR2 well before the job's time limit), else the run's (`ended_status`). The run itself is `interrupted`
    either way, and resumes."""
    return PREEMPTED if getattr(e, "preempted", False) else status


def _end_attempt(attempts: list[dict], trial, status: str, ended: str) -> None:
    """Complete this process's entry of meta.json's `attempts`: how it ended, the step it began at and the step it reached.
    A process killed without a word (SIGKILL) leaves its entry without them: unknown, and reported so."""
    attempts[-1].update(ended=ended, status=status, from_step=trial.start_step if trial is not None else None,
                        to_step=trial.step if trial is not None else None)


def _write_anyway(path: Path, meta: dict) -> None:
    """meta.json, atomically if the disk allows; on a full disk in place (the old file's blocks are freed as it is
    truncated, so a file of about its size fits)."""
    try:
        atomic_write_json(path, meta)
        return
    except OSError as e:
        if e.errno not in NO_ROOM:
            raise
    with contextlib.suppress(OSError):
        with open(path, "w") as f:
            f.write(json_text(meta))
