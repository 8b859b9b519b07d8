"""One call in a fresh process. joblib runs `n_jobs=1` in the calling process, but a trial or a timing must
not share its process with the caller or with the work before it (torch settings, allocator state, caches)."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor


def _limit_threads(threads: int) -> None:
    """Caps for OpenMP/MKL pools created later in the child; the callee's torch.set_num_threads still decides torch's."""
    for key in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[key] = str(threads)


def in_fresh_process(fn, *args, threads: int = 1):
    """`fn(*args)` in a newly spawned process that exits afterwards; `fn` must be importable (module level)."""
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                             initializer=_limit_threads, initargs=(threads,)) as pool:
        return pool.submit(fn, *args).result()


_watching = False
_current_run_dir: list = [None]  # the run dir of the trial this worker trains now (`exit_with_parent` watches it)
PARENT_GONE_GRACE_S = 30.0  # at most this long for an orphaned worker's trial to record itself interrupted


def exit_with_parent(launcher_pid: int | None = None, run_dir=None, poll_s: float = 1.0, grace_s: float = PARENT_GONE_GRACE_S) -> None:
    """In a worker: end at once when the process that started it dies (SIGKILL leaves no chance to tell us).

    Without this a killed `reproduce` leaves its trial workers training on, then idle, forever. The worker sends itself
    SIGTERM, so a trial in it ends as on SIGTERM (`harness.trials.sigterm_interrupts`: meta.json says `interrupted`, not
    `running`), and exits as soon as `run_dir`'s meta.json no longer says this process is training it (`grace_s` at
    most). The trial loses only the steps since its last checkpoint (every file is written atomically), and the next run
    of the same command resumes it. Polls the parent pid from a daemon thread, started once per worker (each call names
    the trial's run dir). Does nothing in the launching process itself (`launcher_pid`), which may outlive its shell on
    purpose (nohup)."""
    global _watching
    if os.getpid() == launcher_pid:
        return
    _current_run_dir[0] = run_dir
    if _watching:
        return
    import signal
    import threading
    import time

    parent = os.getppid()

    def still_recording() -> bool:
        from .rundir import read_meta
        from .status import RUNNING

        try:
            meta = read_meta(_current_run_dir[0]) if _current_run_dir[0] is not None else None
        except Exception:  # an unreadable meta.json: nothing more to wait for
            return False
        return bool(meta) and meta.get("status") == RUNNING and meta.get("pid") == os.getpid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os.kill(os.getpid(), signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        while time.monotonic() < deadline and still_recording():
            time.sleep(0.1)
        os._exit(70)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
    _watching = True


TRIALS_RECORD_S = 60.0  # how long a launcher told SIGTERM waits for its trials to record themselves interrupted


def _live_trial_pids(run_dirs) -> dict:
    """{run dir: pid} of every run that a live process of this host (not this one) trains now, from their meta.json."""
    from .rundir import read_meta
    from .status import RUNNING, effective_status, host_name

    live = {}
    for run_dir in run_dirs:
        try:
            meta = read_meta(run_dir)
        except Exception:  # an unreadable meta.json (its reader's one-line error): no live trial to tell there
            continue
        if (meta and effective_status(meta) == RUNNING and meta.get("host") == host_name()
                and meta.get("pid") not in (None, os.getpid())):
            live[run_dir] = int(meta["pid"])
    return live


@contextlib.contextmanager
def sigterm_reaches_trials(run_dirs, wait_s: float = TRIALS_RECORD_S):
    """While inside (main thread only): SIGTERM to this launcher is passed on to every trial process it runs on this host
    (by the pid in their meta.json), and this process waits up to `wait_s` for each to record itself `interrupted` before
    the handler it replaced runs (Ctrl-C's way: `harness.trials.sigterm_interrupts`). Without it joblib's teardown kills
    the workers without a word, and their meta.json says `running` for a dead run. A second SIGTERM is ignored meanwhile."""
    import signal
    import threading
    import time

    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGTERM) == signal.SIG_IGN:
        yield
        return
    previous = signal.getsignal(signal.SIGTERM)

    def handler(signum, frame):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signalled: set[int] = set()
        deadline, quiet_since = time.monotonic() + wait_s, None
        while time.monotonic() < deadline:  # until no trial has trained for a second: one that a worker began meanwhile is told too
            live = set(_live_trial_pids(run_dirs).values())
            for pid in live - signalled:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(pid, signal.SIGTERM)
                signalled.add(pid)
            quiet_since = None if live else quiet_since or time.monotonic()
            if quiet_since is not None and time.monotonic() - quiet_since >= 1.0:
                break
            time.sleep(0.1)
        if callable(previous):
            previous(signum, frame)
            return
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the default: end as SIGTERM ends a process
        os.kill(os.getpid(), signal.SIGTERM)

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
