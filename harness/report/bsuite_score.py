"""bsuite's own DeepSea score, computed by bsuite's own analysis code, beside the harness's "solved".

bsuite (Osband et al. 2019) scores DeepSea with `bsuite.experiments.deep_sea.analysis.score`: per depth N, a run is solved
at the first episode e at which `total_bad_episodes / e < 0.9` (more than a tenth of its episodes so far found the
treasure), within bsuite's 10,000 episodes; the score counts the depth only if that episode is below 2^N + 100 (the run
beat dithering, which needs about 2^N episodes). Here:

- the DataFrame bsuite reads is built from the run's own record (meta.json's `success_episodes`: every training episode
  that found the treasure), one row per episode: `episode`, `total_bad_episodes` (episodes so far that did not find it),
  `size` (the depth). bsuite's csv logger is not used: it rewrites its file on every write and refuses an existing one
  (no resume), its counters restart when the harness rebuilds the env at a checkpoint, and it logs only at log-spaced
  episodes, which would blur the solve episode near the 2^N + 100 cut-off. bsuite's score reads no other column; the
  per-episode return (bsuite's `total_return`) is not recorded by the harness and is left out, not made up;
- `score()` groups by size, so it is called once per run: 1.0 if bsuite counts that run as solved in time, else 0.0; the
  report's "bsuite score" at a depth is the fraction of runs that bsuite counts so (the mean of those per-run scores);
- bsuite 0.3.6's `find_solution` calls `pandas.Series.append`, removed in pandas 2. Its code runs unchanged under the
  smallest shim: `Series.append` as `pandas.concat`, installed only for the duration of that one call (`_series_append`).

How it differs from the harness's "solved": bsuite counts from the first episode (the warm-up's random luck included, where
an experiment's `env.solved.after_warmup` does not) and asks for the solve before 2^N + 100 episodes; the harness asks
only for the solve within the run's budget. A run the harness stopped once solved has fewer than its budget's episodes
on record; it was solved by then, and bsuite's rule (checked at every episode from the first) solves it no later.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence

import numpy as np
import pandas as pd

__all__ = ["beats_dithering", "bsuite_frame"]


def bsuite_frame(success_episodes: Sequence[int], episodes: int, size: int) -> pd.DataFrame:
    """The per-episode frame bsuite's DeepSea analysis reads, for one run of `episodes` episodes at depth `size`."""
    found = np.zeros(int(episodes), dtype=np.int64)
    hits = np.asarray(list(success_episodes), dtype=np.int64)
    if hits.size and (hits.min() < 1 or hits.max() > episodes):
        raise ValueError(f"success episodes must lie in 1..{episodes}")
    found[hits - 1] = 1
    episode = np.arange(1, int(episodes) + 1)
    return pd.DataFrame({"episode": episode, "total_bad_episodes": episode - np.cumsum(found), "size": int(size)})


@contextlib.contextmanager
def _series_append() -> Iterator[None]:
    """bsuite 0.3.6 under pandas >= 2: `Series.append(other)` as `pd.concat([self, other])`, for one call only."""
    if hasattr(pd.Series, "append"):  # an old pandas: bsuite runs as it is
        yield
        return
    pd.Series.append = lambda self, other: pd.concat([self, other])
    try:
        yield
    finally:
        del pd.Series.append


def beats_dithering(success_episodes: Sequence[int], episodes: int, size: int) -> bool:
    """Whether bsuite's own `deep_sea.analysis.score` counts this run (at depth `size`) as solved before 2^size + 100."""
    from bsuite.experiments.deep_sea import analysis

    with _series_append():
        return bool(analysis.score(bsuite_frame(success_episodes, episodes, size)) == 1.0)
