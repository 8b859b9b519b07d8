"""The study's storage, which every worker or job of a sweep shares: SQLite on this machine, an Optuna journal file on a
shared filesystem (Slurm), or any RDB server.

- Which one (`default_url`, `check_choice`). Where every trial runs on this machine (loky, a local Dask cluster), SQLite
  at `<studies>/<study>.db`. Where trials run on other hosts (`--backend slurm`, Dask at `--scheduler`), SQLite is
  refused: its locks are `fcntl()` locks, broken on many NFS mounts, so two hosts can both write and corrupt the file
  (SQLite's FAQ). With --backend slurm the default is Optuna's `JournalStorage` on `<studies>/<study>.journal`
  (`journal:///PATH`): an append-only log of operations, written under a lock file made with `link()`, which NFS
  makes atomic (`JournalFileSymlinkLock`), and replayed by every reader; it needs no server, and the jobs' only shared
  resource is the filesystem their runs already use. An RDB URL (`postgresql://...`, `mysql://...`) is the other way,
  for a site that runs one; it is what a study of many hundreds of concurrent jobs should use.
- Heartbeats belong to worker processes (loky, Dask), which run trial after trial: a worker that dies leaves a trial whose
  heartbeat stops, and the next worker fails and retries it. A Slurm job is one trial under a number fixed before it
  starts; a requeued job continues that same trial, so its trial must not be failed while it waits in the queue. Its
  storage has no heartbeat (a journal has none; an RDB URL is opened without one), and Slurm's queue, not a heartbeat,
  says when a job is gone. A journal storage with worker processes is refused for the same reason: a killed worker's
  trial would stay running for ever.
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
import json
import os
import threading
import warnings
from datetime import datetime, timezone
from pathlib import Path

from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

from algorithms.config import ConfigError
from harness.status import host_name, pid_alive

WORKER_ATTR = "worker"  # a trial's user attribute: {"host", "pid", "started"} of the process that runs it (and its Slurm job)
SQLITE = "sqlite:///"
JOURNAL = "journal:///"  # journal:///PATH, as sqlite:///PATH: a relative PATH, or an absolute one (journal:////abs/x.journal)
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


def make_storage(url: str, heartbeat: int | None) -> LivenessCheckedStorage:
    """The RDB storage at `url`, heartbeats every `heartbeat` s, a trial stale after twice that (and retried up to 3 times);
    `heartbeat` None: no heartbeat (one job per trial, `open_storage`)."""
    import optuna
    import sqlalchemy

    sqlite = url.startswith("sqlite")
    engine = {"connect_args": {"timeout": 60, "isolation_level": None}} if sqlite else {}  # None: we begin transactions ourselves
    if url.startswith(SQLITE):
        Path(url[len(SQLITE):]).parent.mkdir(parents=True, exist_ok=True)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    warnings.filterwarnings("ignore", category=FutureWarning, module="optuna")
    warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used with Study.optimize")  # we beat ourselves
    beats = {} if heartbeat is None else {"heartbeat_interval": heartbeat, "grace_period": 2 * heartbeat,
                                          "heartbeat_stale_trial_callback": RetryHeartbeatStaleTrialCallback(max_retry=3)}
    try:
        storage = LivenessCheckedStorage(url, engine_kwargs=engine, **beats)
    except Exception as e:  # unreachable server, missing driver, bad path: one line, nothing created
        raise ConfigError(f"--storage={url!r}: cannot open it ({_one_line(e)})") from None
    if sqlite:
        sqlalchemy.event.listen(storage.engine, "begin", lambda conn: conn.exec_driver_sql("BEGIN IMMEDIATE"))
    return storage


def journal_storage(url: str):
    """Optuna's JournalStorage on the file of a `journal:///PATH` URL (made, with its folders, where missing). Its lock is
    Optuna's default, `JournalFileSymlinkLock`: a `link()` that NFS makes atomic from v2 on; a lock left by a killed writer
    is broken after 30 s."""
    import optuna
    from optuna.storages import JournalStorage

    try:
        from optuna.storages.journal import JournalFileBackend
    except ImportError:  # optuna < 4.0
        from optuna.storages import JournalFileStorage as JournalFileBackend
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    path = journal_path(url)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(str(path)))
    except Exception as e:  # unreadable, not a journal: one line
        raise ConfigError(f"--storage={url!r}: cannot open it ({_one_line(e)})") from None


def open_storage(url: str, heartbeat: int | None):
    """The storage of `url`: a journal file (`journal:///PATH`, no heartbeat) or an RDB (`make_storage`)."""
    return journal_storage(url) if is_journal(url) else make_storage(url, heartbeat)


# --- which storage, for which backend --------------------------------------------------------------------------------
def is_journal(url: str) -> bool:
    return url.startswith(JOURNAL)


def journal_path(url: str) -> Path:
    return Path(url[len(JOURNAL):])


def storage_file(url: str) -> Path | None:
    """The file of a SQLite or journal URL; None for a server's."""
    if url.startswith(SQLITE):
        return Path(url[len(SQLITE):])
    return journal_path(url) if is_journal(url) else None


def default_url(studies: Path, study_name: str, across_hosts: bool) -> str:
    """SQLite beside the studies where every trial runs on this machine; a journal file there where they run on other hosts
    (the studies folder is on the filesystem the jobs share: their runs are written there too)."""
    if across_hosts:
        return f"{JOURNAL}{Path(studies) / (study_name + '.journal')}"
    return f"{SQLITE}{Path(studies) / (study_name + '.db')}"


def check_choice(url: str | None, backend: str, across_hosts: bool, workers_reused: bool, report_only: bool) -> None:
    """Before any file: SQLite is refused where trials run on other hosts, a journal where worker processes run trial after
    trial (they need heartbeats), any other scheme that is neither an RDB URL nor one of these."""
    if url is None:
        return
    if url.startswith("journal:") and not is_journal(url):
        raise ConfigError(f"--storage={url!r}: a journal storage is written journal:///PATH (journal:///studies/x.journal, or "
                          "journal:////abs/path/x.journal)")
    if report_only:  # nothing runs: any storage can be read
        return
    if url.startswith("sqlite") and across_hosts:
        raise ConfigError(f"--storage={url!r}: SQLite is unsafe with --backend {backend}: its jobs run on other hosts, and SQLite's "
                          "file locks are broken on many shared (NFS) filesystems; leave --storage out for a journal file beside the "
                          "study (journal:///<studies>/<study>.journal), or give an RDB URL (postgresql://user@host/db)")
    if is_journal(url) and workers_reused:
        raise ConfigError(f"--storage={url!r}: a journal storage has no heartbeats, and --backend {backend}'s workers need them "
                          "(a killed worker's trial is retried when its heartbeat stops); use SQLite (the default) or an RDB URL, or "
                          "--backend slurm, whose jobs the queue follows")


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


def _check_journal_file(url: str, path: Path) -> None:
    """An existing journal file must read as one: empty, or JSON lines of Optuna's operations."""
    try:
        with open(path, "rb") as f:
            head = f.readline(1 << 16)
    except OSError as e:
        raise ConfigError(f"--storage={url!r}: cannot read {str(path)!r} ({e.strerror})") from None
    try:
        ok = not head.strip() or "op_code" in json.loads(head)
    except (ValueError, TypeError):
        ok = False
    if not ok:
        raise ConfigError(f"--storage={url!r}: {str(path)!r} is not an Optuna journal; choose another --storage, or move the file "
                          "aside if it is yours")


def check_storage_reachable(url: str, must_exist: bool = False) -> None:
    """Before anything is created (folders, BUDGET stamps): a SQLite or journal path must be a folder we can write in and,
    where the file exists, a database or journal; any other URL must connect. `must_exist` (--report-only): the file must
    be there (opening a missing one would create an empty study)."""
    path = storage_file(url)
    if path is None:
        return _check_connects(url)
    if path.is_dir():
        raise ConfigError(f"--storage={url!r}: {str(path)!r} is a folder, not a {'journal' if is_journal(url) else 'database'} file; "
                          f"name a {'.journal' if is_journal(url) else '.db'} file")
    if path.exists():
        return (_check_journal_file if is_journal(url) else _check_sqlite_file)(url, path)
    if must_exist:
        raise ConfigError(f"--storage={url!r}: no study {'journal' if is_journal(url) else 'database'} at {str(path)!r}; run the sweep "
                          "first (without --report-only), or name its --storage or --studies (and --backend)")
    _check_creatable(url, path)
