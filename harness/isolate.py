"""One call in a fresh process. joblib runs `n_jobs=1` in the calling process, but a trial or a timing must
not share its process with the caller or with the work before it (torch settings, allocator state, caches)."""

from __future__ import annotations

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


def exit_with_parent(launcher_pid: int | None = None, poll_s: float = 1.0) -> None:
    """In a worker: exit at once when the process that started it dies (SIGKILL leaves no chance to tell us).

    Without this a killed `reproduce` leaves its trial workers training on, then idle, forever. The trial
    loses only the steps since its last checkpoint (every file is written atomically), and the next run of the
    same command resumes it. Polls the parent pid from a daemon thread; idempotent. Does nothing in the launching
    process itself (`launcher_pid`), which may outlive its shell on purpose (nohup)."""
    global _watching
    if _watching or os.getpid() == launcher_pid:
        return
    import threading
    import time

    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(70)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
    _watching = True
