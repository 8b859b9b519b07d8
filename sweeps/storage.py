"""The study's storage: an Optuna RDB storage that many workers share safely, on one machine or many.

- Claiming a trial is atomic on SQLite too. Optuna moves a queued trial to RUNNING with a `SELECT ... FOR UPDATE` and an
  `UPDATE`; SQLite ignores `FOR UPDATE`, and Python's sqlite3 opens its transaction only at the `UPDATE`, so two workers
  could both read WAITING and both run the same trial (the second one's result then cannot be told: "Cannot tell a
  COMPLETE trial"). Every SQLite transaction here begins with `BEGIN IMMEDIATE`, which takes the write lock before the
  read, so the second worker reads RUNNING and moves on.
- A live trial is never failed as stale. Optuna fails a RUNNING trial whose heartbeat is older than the grace period; on a
  busy machine a heartbeat can be late while its worker still computes. Each trial records its worker (host, pid, start);
  a trial whose worker still runs on this host is not stale, however late its heartbeat. A worker on another host can
  only be judged by its heartbeat; if it was failed while alive, its late result is closed cleanly (`study.run_next_trial`).
"""

from __future__ import annotations

import contextlib
import os
import threading
import warnings
from datetime import datetime, timezone
from pathlib import Path

from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

from algorithms.config import ConfigError
from harness.status import host_name, pid_alive

WORKER_ATTR = "worker"  # a trial's user attribute: {"host", "pid", "started"} of the process that runs it
SQLITE = "sqlite:///"
SQLITE_MAGIC = b"SQLite format 3\x00"  # the first 16 bytes of every SQLite database file


# --- who runs a trial ----------------------------------------------------------------------------------------------
def this_worker() -> dict:
    return {"host": host_name(), "pid": os.getpid(), "started": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def worker_alive(worker: dict | None) -> bool:
    """Whether the process recorded as a trial's worker is seen running on this host (never True for another host's)."""
    if not isinstance(worker, dict) or worker.get("host") != host_name():
        return False
    return pid_alive(worker.get("pid"), worker.get("started"))  # a zombie (exited, unreaped) is dead


class LivenessCheckedStorage(RDBStorage):
    """Optuna's RDB storage, whose stale trials are those with a late heartbeat and no live worker on this host."""

    def _get_stale_trial_ids(self, study_id: int) -> list[int]:
        late = super()._get_stale_trial_ids(study_id)
        return [tid for tid in late if not worker_alive(self.get_trial(tid).user_attrs.get(WORKER_ATTR))]


class Heartbeat:
    """Records a trial's heartbeat on entry, then every `interval` seconds from a thread, until the block ends. A beat that
    fails (the database busy past its timeout) is skipped; the next one tries again."""

    def __init__(self, storage: RDBStorage, study_name: str, number: int, interval: float):
        self.storage, self.interval = storage, interval
        self.trial_id = storage.get_trial_id_from_study_id_trial_number(storage.get_study_id_from_name(study_name), number)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._beat, name=f"heartbeat-{number}", daemon=True)

    def _record(self) -> None:
        with contextlib.suppress(Exception):
            self.storage.record_heartbeat(self.trial_id)

    def _beat(self) -> None:
        while not self.stop.wait(self.interval):
            self._record()

    def __enter__(self) -> Heartbeat:
        self._record()  # the first beat before the work starts, not whenever the thread is first scheduled
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join()


# --- opening it ----------------------------------------------------------------------------------------------------
def _one_line(e: Exception) -> str:
    reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    return f"{type(e).__name__}: {reason[:160]}"


def make_storage(url: str, heartbeat: int) -> LivenessCheckedStorage:
    """The storage at `url`, heartbeats every `heartbeat` s, a trial stale after twice that (and retried up to 3 times)."""
    import optuna
    import sqlalchemy

    sqlite = url.startswith("sqlite")
    engine = {"connect_args": {"timeout": 60, "isolation_level": None}} if sqlite else {}  # None: we begin transactions ourselves
    if url.startswith(SQLITE):
        Path(url[len(SQLITE):]).parent.mkdir(parents=True, exist_ok=True)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    warnings.filterwarnings("ignore", category=FutureWarning, module="optuna")
    warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used with Study.optimize")  # we beat ourselves
    try:
        storage = LivenessCheckedStorage(url, engine_kwargs=engine, heartbeat_interval=heartbeat, grace_period=2 * heartbeat,
                                         heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=3))
    except Exception as e:  # unreachable server, missing driver, bad path: one line, nothing created
        raise ConfigError(f"--storage={url!r}: cannot open it ({_one_line(e)})") from None
    if sqlite:
        sqlalchemy.event.listen(storage.engine, "begin", lambda conn: conn.exec_driver_sql("BEGIN IMMEDIATE"))
    return storage


def _check_sqlite_file(url: str, path: Path) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(len(SQLITE_MAGIC))
    except OSError as e:
        raise ConfigError(f"--storage={url!r}: cannot read {str(path)!r} ({e.strerror})") from None
    if head and head != SQLITE_MAGIC:
        raise ConfigError(f"--storage={url!r}: {str(path)!r} is not an SQLite database; choose another --storage, or move the "
                          "file aside if it is yours")


def _check_creatable(url: str, path: Path) -> None:
    """Create the missing folders to learn whether they can be, then remove them again: nothing is left."""
    missing = [p for p in (path.parent, *path.parent.parents) if not p.exists()]
    try:
        for folder in reversed(missing):
            folder.mkdir()
    except OSError as e:
        raise ConfigError(f"--storage={url!r}: cannot create its folder {str(path.parent)!r} ({e.strerror})") from None
    finally:
        for folder in missing:
            with contextlib.suppress(OSError):
                folder.rmdir()
    if not os.access(path.parent if path.parent.exists() else next(p for p in path.parents if p.exists()), os.W_OK):
        raise ConfigError(f"--storage={url!r}: no write access to {str(path.parent)!r}")


def _check_connects(url: str) -> None:
    try:
        import sqlalchemy

        engine = sqlalchemy.create_engine(url)
        with engine.connect():
            pass
        engine.dispose()
    except Exception as e:
        raise ConfigError(f"--storage={url!r}: cannot connect ({_one_line(e)})") from None


def check_storage_reachable(url: str, must_exist: bool = False) -> None:
    """Before anything is created (folders, BUDGET stamps): a SQLite path must be a folder we can write in and, where the
    file exists, an SQLite database; any other URL must connect. `must_exist` (--report-only): the SQLite file must be
    there (opening a missing one would create an empty study database)."""
    if not url.startswith(SQLITE):
        return _check_connects(url)
    path = Path(url[len(SQLITE):])
    if path.is_dir():
        raise ConfigError(f"--storage={url!r}: {str(path)!r} is a folder, not a database file; name a .db file")
    if path.exists():
        return _check_sqlite_file(url, path)
    if must_exist:
        raise ConfigError(f"--storage={url!r}: no study database at {str(path)!r}; run the sweep first (without --report-only), "
                          "or name its --storage or --studies")
    _check_creatable(url, path)
