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
