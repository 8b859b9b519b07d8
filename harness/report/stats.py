"""Interval estimates over trials, as in Agarwal et al. 2021 ("Deep RL at the edge of the statistical precipice").

The definitions are those of the `rliable` package (1.2.0: `rliable.metrics`, `rliable.library`), re-implemented here with
numpy and scipy only (rliable 1.2.0 does not import with pandas 3); `nox -s crosscheck` compares this module with rliable itself.
This module and the two it re-exports from (`exact_tests`, `counts`) import nothing but numpy, scipy, the standard
library and each other, so that the cross-check can load them from their files (a bare package over harness/report).

Data. A *score matrix* of one algorithm is an array `[runs, tasks]`: entry (r, t) is the final score of run (seed) r on task t,
normally a *normalised* score (see `normalize_scores`: 0 = a low reference such as the random policy, 1 = a high reference).
Every task of one algorithm has the same number of runs; different algorithms may have different numbers of runs.
A *score dict* maps an algorithm's name to its score matrix (all over the same tasks, in the same column order).

Point estimates (one algorithm, score matrix x with R runs and T tasks):
- IQM, interquartile mean: pool all R*T scores, sort them, drop the lowest k and the highest k with k = floor(0.25 * R*T), and
  take the mean of what is left. This is `scipy.stats.trim_mean(x, 0.25, axis=None)` (rliable's `aggregate_iqm`), for any
  R*T, also when R*T is not divisible by 4 (then slightly more than half of the scores are kept, never a fractional weight).
- Mean: the mean over tasks of each task's mean over runs (`aggregate_mean`).
- Median: the median over tasks of each task's mean over runs (`aggregate_median`; with an even number of tasks the mean of
  the two middle task means).
- Optimality gap at gamma (default 1): gamma minus the mean over all R*T scores of min(score, gamma), i.e. how far the runs
  fall short of gamma on average, scores above gamma counting as gamma (`aggregate_optimality_gap`). Lower is better.
- Probability of improvement P(X > Y) of algorithm X over algorithm Y (`probability_of_improvement`): on each task t, the
  fraction of the m*n pairs (a run i of X, a run j of Y) in which X's score is higher, a tie counting as 1/2; this equals the
  Mann-Whitney U statistic of X's runs against Y's runs divided by m*n (computed with `scipy.stats.mannwhitneyu`); then the
  average of these per-task fractions over tasks. (As in rliable, a task on which X's and Y's run vectors are identical counts
  0.5, which is also what the pair count gives.) P(X > Y) + P(Y > X) = 1 always, ties included.
- Performance profile (score distribution, `create_performance_profile` with `use_score_distribution=True`): for each
  threshold tau of a grid, the fraction of all R*T scores that are strictly greater than tau. It is 1 below the smallest score
  and 0 at or above the largest. The *average* score distribution (`use_score_distribution=False`) is instead the fraction of
  tasks whose mean score over runs is strictly greater than tau.

Interval estimates: the stratified bootstrap (rliable's `get_interval_estimates` with `StratifiedBootstrap`). One bootstrap
sample of a score matrix keeps its shape [R, T] and, for each task t independently, draws R runs with replacement from that
task's own R runs (column t of a sample only ever holds scores of task t; runs are never mixed across tasks, and tasks are
not resampled). The statistic is computed on each of `reps` samples. For P(X > Y) X's and Y's matrices are resampled
independently of each other, each stratified by task as above (rliable's `StratifiedIndependentBootstrap`). The interval at
level 1 - a (default 95%) is, by default, the *percentile* interval: the a/2 and 1 - a/2 quantiles of the `reps` bootstrap
values (numpy's default linear interpolation, as `arch`'s `conf_int(method='percentile')` computes them). `method='basic'`
gives 2 * point - (those quantiles, swapped), also as arch does. All four aggregate metrics of one algorithm are computed on the
same bootstrap samples, as rliable's examples do with one function returning the four numbers.

Randomness: a seeded `numpy.random.Generator`. With an integer `seed`, each algorithm (or pair, for P(X > Y)) gets its own
generator `default_rng([seed, crc32(name)])`, so its interval does not depend on which other algorithms are in the dict or
in what order; pass a `Generator` instead to draw everything from it in dict order. The intervals are Monte-Carlo estimates:
they agree with rliable's (which draws from numpy's global RandomState) to within Monte-Carlo error, not digit for digit.

The older helpers `iqm` (the IQM of any array, flattened) and `bootstrap_ci` (plain percentile bootstrap of a mean over
trials, no tasks) are kept for the per-variant tables.

Exact tests (`exact_tests`, re-exported here): a percentile-bootstrap CI of P(X > Y) that excludes 0.5 is not a test at
level 5%, so claims are decided by exact permutation tests of the rank statistic (`rank_test`, `stratified_rank_test`, and
here `rank_test_tasks` on [runs, tasks] matrices, one stratum per task), with `holm` over a family of them and P(X > Y)
as the effect size. Counts of seeds and first-success times (`counts`, re-exported here): `wilson_interval`,
`fisher_one_sided` / `fisher_verdict`, `smallest_decisive_count`, `kaplan_meier` / `km_median`. And `gain_difference_ci`,
the bootstrap interval of a difference of IQM gains (`gain_difference_samples`, its values; `bootstrap_asl`, their p).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.stats

from .counts import bound_text, difference_interval, fisher_one_sided, fisher_verdict, kaplan_meier, km_median, ruled_out, smallest_decisive_count, wilson_interval
from .exact_tests import ALPHA, holm, rank_test, stratified_rank_test

__all__ = [
    "METRICS", "Interval", "Profile", "iqm", "bootstrap_ci", "normalize_scores", "aggregate_iqm", "aggregate_mean",
    "aggregate_median", "aggregate_optimality_gap", "probability_of_improvement", "score_distribution",
    "average_score_distribution", "stratified_bootstrap", "aggregate_metrics", "probability_of_improvement_ci",
    "pairwise_probability_of_improvement", "performance_profile", "tau_grid", "ALPHA", "rank_test", "stratified_rank_test",
    "rank_test_tasks", "holm", "wilson_interval", "bound_text", "difference_interval", "ruled_out", "fisher_one_sided",
    "fisher_verdict", "smallest_decisive_count", "kaplan_meier", "km_median", "gain_difference_ci", "gain_difference_samples", "percentile_interval", "bootstrap_asl",
]

METRICS = ("iqm", "mean", "median", "optimality_gap")
_CHUNK_ELEMENTS = 4_000_000  # bootstrap samples are drawn and reduced in chunks of about this many scores


def iqm(values) -> float:
    """Interquartile mean of all values (any shape, flattened): `scipy.stats.trim_mean(values, 0.25, axis=None)`, which is
    rliable's `aggregate_iqm` on a [runs, tasks] matrix, for any n (n not divisible by 4 included): sort the n values, drop
    floor(n / 4) from each end, average the rest. nan for no values."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return float("nan")
    return float(scipy.stats.trim_mean(x, 0.25, axis=None))


def bootstrap_ci(values, level: float = 0.95, resamples: int = 2000, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean over trials; a single trial has no interval (nan, nan)."""
    x = np.asarray(values, dtype=float)
    if len(x) < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (resamples, len(x)))].mean(1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


@dataclass(frozen=True)
class Interval:
    """A point estimate and its bootstrap confidence interval [low, high]."""

    point: float
    low: float
    high: float


@dataclass(frozen=True)
class Profile:
    """A performance profile ready to plot: `values[i]` (band `low[i]`..`high[i]`) is the profile at threshold `taus[i]`."""

    taus: np.ndarray
    values: np.ndarray
    low: np.ndarray
    high: np.ndarray


# --- input checks and normalisation ---------------------------------------------------------------------------------------

def _matrix(scores, name: str = "scores") -> np.ndarray:
    """A [runs, tasks] float matrix (a 1-D array is one task); at least one run and one task, all finite."""
    x = np.asarray(scores, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"{name}: expected a [runs, tasks] matrix with at least one run and one task, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"{name}: scores must be finite (a missing run has no place in a [runs, tasks] matrix)")
    return x


def _score_dict(score_dict: Mapping) -> dict:
    if not isinstance(score_dict, Mapping) or not score_dict:
        raise ValueError("expected a non-empty dict {algorithm: [runs, tasks] score matrix}")
    out = {k: _matrix(v, f"scores of {k!r}") for k, v in score_dict.items()}
    tasks = {v.shape[1] for v in out.values()}
    if len(tasks) != 1:
        raise ValueError(f"all algorithms must have the same tasks (columns); got {sorted(tasks)} columns")
    return out


def normalize_scores(scores, low, high):
    """Per-task normalisation (score - low[t]) / (high[t] - low[t]), so that `low` maps to 0 and `high` to 1.

    `scores`: an array whose last axis is the task (e.g. [runs, tasks]), or a dict {algorithm: such an array} (each is
    normalised; a new dict is returned). `low`, `high`: one number per task (or one number for all tasks), e.g. the return of
    the random / step-0 policy and a reference return. No clipping: a score below `low` is negative, above `high` is over 1.
    Raises ValueError where high == low for a task (nothing to scale by) or a bound is not finite.
    """
    if isinstance(scores, Mapping):
        return {k: normalize_scores(v, low, high) for k, v in scores.items()}
    x = np.asarray(scores, dtype=float)
    lo, hi = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    if x.ndim == 0:
        raise ValueError("scores: an array whose last axis is the task")
    if lo.ndim > 1 or hi.ndim > 1 or any(b.ndim == 1 and b.shape[0] != x.shape[-1] for b in (lo, hi)):
        raise ValueError(f"low and high: one number per task ({x.shape[-1]} tasks) or a single number")
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise ValueError("low and high must be finite")
    span = hi - lo
    if np.any(span == 0):
        raise ValueError(f"high == low for task(s) {np.flatnonzero(np.broadcast_to(span, x.shape[-1:]) == 0).tolist()}: nothing to scale by")
    return (x - lo) / span


# --- statistics, batched: each takes samples [B, runs, tasks] and returns [B] (or [B, K]) -----------------------------------

def _iqm_b(s: np.ndarray) -> np.ndarray:
    return scipy.stats.trim_mean(s.reshape(s.shape[0], -1), 0.25, axis=1)


def _mean_b(s: np.ndarray) -> np.ndarray:
    return s.mean(axis=1).mean(axis=1)


def _median_b(s: np.ndarray) -> np.ndarray:
    return np.median(s.mean(axis=1), axis=1)


def _optimality_gap_b(s: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    return gamma - np.minimum(s, gamma).reshape(s.shape[0], -1).mean(axis=1)


def _aggregates_b(s: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """[B, 4]: IQM, mean, median, optimality gap (the order of METRICS)."""
    return np.stack([_iqm_b(s), _mean_b(s), _median_b(s), _optimality_gap_b(s, gamma)], axis=1)


def _poi_b(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) for each of B pairs of samples x [B, m, T], y [B, n, T]."""
    m, n = x.shape[1], y.shape[1]
    # U of x against y (scipy >= 1.7 returns x's U whatever `alternative` is); the p-value is not used, so the cheap method.
    u = scipy.stats.mannwhitneyu(x, y, alternative="greater", axis=1, method="asymptotic").statistic
    p = np.asarray(u, dtype=float) / (m * n)
    if m == n:  # rliable: identical run vectors on a task count 0.5 (which U / (m n) also gives)
        p = np.where(np.all(x == y, axis=1), 0.5, p)
    return p.mean(axis=1)


def _score_distribution_b(s: np.ndarray, taus: np.ndarray) -> np.ndarray:
    flat = s.reshape(s.shape[0], -1)
    return (flat[:, :, None] > taus[None, None, :]).mean(axis=1)


def _average_score_distribution_b(s: np.ndarray, taus: np.ndarray) -> np.ndarray:
    return (s.mean(axis=1)[:, :, None] > taus[None, None, :]).mean(axis=1)


# --- point estimates (rliable.metrics) ------------------------------------------------------------------------------------

def aggregate_iqm(scores) -> float:
    """IQM over all runs and tasks of a [runs, tasks] matrix: `scipy.stats.trim_mean(scores, 0.25, axis=None)`."""
    return iqm(_matrix(scores))


def aggregate_mean(scores) -> float:
    """Mean over tasks of the per-task mean over runs."""
    return float(_mean_b(_matrix(scores)[None])[0])


def aggregate_median(scores) -> float:
    """Median over tasks of the per-task mean over runs."""
    return float(_median_b(_matrix(scores)[None])[0])


def aggregate_optimality_gap(scores, gamma: float = 1.0) -> float:
    """gamma - mean over all runs and tasks of min(score, gamma)."""
    return float(_optimality_gap_b(_matrix(scores)[None], gamma)[0])


def probability_of_improvement(scores_x, scores_y) -> float:
    """P(X > Y): per task, Mann-Whitney U of X's runs against Y's / (m n) (pairs with X higher, ties 1/2), averaged over tasks."""
    x, y = _matrix(scores_x, "scores_x"), _matrix(scores_y, "scores_y")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"X has {x.shape[1]} tasks, Y has {y.shape[1]}")
    return float(_poi_b(x[None], y[None])[0])


def score_distribution(scores, taus) -> np.ndarray:
    """For each tau, the fraction of all runs x tasks scores strictly greater than tau (rliable's `score_distributions`)."""
    return _score_distribution_b(_matrix(scores)[None], _taus(taus))[0]


def average_score_distribution(scores, taus) -> np.ndarray:
    """For each tau, the fraction of tasks whose mean over runs is strictly greater than tau (`average_score_distributions`)."""
    return _average_score_distribution_b(_matrix(scores)[None], _taus(taus))[0]


def _taus(taus) -> np.ndarray:
    t = np.asarray(taus, dtype=float).reshape(-1)
    if t.size == 0 or not np.isfinite(t).all():
        raise ValueError("taus: a non-empty list of finite thresholds")
    return t


# --- the stratified bootstrap ---------------------------------------------------------------------------------------------

def _chunks(reps: int, per_sample: int) -> Iterator[int]:
    size = max(1, _CHUNK_ELEMENTS // max(1, per_sample))
    for start in range(0, reps, size):
        yield min(size, reps - start)


def stratified_bootstrap(scores, reps: int, rng: np.random.Generator) -> np.ndarray:
    """`reps` stratified bootstrap samples of a [runs, tasks] matrix, as an array [reps, runs, tasks]: sample b's entry (r, t)
    is scores[idx[b, r, t], t] with idx drawn uniformly from 0..runs-1, i.e. runs are redrawn with replacement within each
    task, independently per task, and never taken from another task (rliable's `StratifiedBootstrap`, task_bootstrap=False)."""
    x = _matrix(scores)
    idx = rng.integers(0, x.shape[0], size=(int(reps), *x.shape))
    return x[idx, np.arange(x.shape[1])]


def _check_ci_args(reps: int, level: float, method: str) -> None:
    if int(reps) < 1:
        raise ValueError("reps must be at least 1")
    if not 0 < level < 1:
        raise ValueError("level must be in (0, 1)")
    if method not in ("percentile", "basic"):
        raise ValueError(f"method must be 'percentile' or 'basic', not {method!r}")


def _interval(point: np.ndarray, boot: np.ndarray, level: float, method: str) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) per column of boot [reps, K], as arch's conf_int(method=...) with tail='two'."""
    alpha = (1.0 - level) / 2
    lo, hi = np.percentile(boot, [100 * alpha, 100 * (1 - alpha)], axis=0)
    if method == "basic":
        lo, hi = 2 * point - hi, 2 * point - lo
    return lo, hi


def _bootstrap(stat: Callable[..., np.ndarray], arrays: Sequence[np.ndarray], reps: int, rng: np.random.Generator,
               temp_per_score: int = 8) -> np.ndarray:
    """stat over `reps` samples, each array resampled independently (stratified by task, in the order given): [reps, K].
    Drawn in chunks; `temp_per_score`: the statistic's temporaries, in elements per score, to size the chunks."""
    per_sample = sum(a.size for a in arrays) * max(1, temp_per_score)
    out = []
    for b in _chunks(int(reps), per_sample):
        r = np.asarray(stat(*(stratified_bootstrap(a, b, rng) for a in arrays)), dtype=float)
        out.append(r.reshape(r.shape[0], -1))
    return np.concatenate(out, axis=0)


def _rng_for(seed, name: str) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng([int(seed), zlib.crc32(name.encode())])


def aggregate_metrics(score_dict: Mapping, *, reps: int = 2000, level: float = 0.95, seed: int | np.random.Generator = 0,
                      gamma: float = 1.0, method: str = "percentile") -> dict[str, dict[str, Interval]]:
    """{algorithm: {"iqm" | "mean" | "median" | "optimality_gap": Interval}} with stratified-bootstrap CIs (`reps` samples,
    all four metrics on the same samples; percentile interval at `level` by default). `gamma`: the optimality-gap threshold."""
    _check_ci_args(reps, level, method)
    out = {}
    for name, x in _score_dict(score_dict).items():
        stat = lambda s: _aggregates_b(s, gamma)
        point = stat(x[None])[0]
        point[0] = aggregate_iqm(x)  # trim_mean over axis=None itself (the batched one is the same numbers, row by row)
        lo, hi = _interval(point, _bootstrap(stat, [x], reps, _rng_for(seed, str(name))), level, method)
        out[name] = {m: Interval(float(point[i]), float(lo[i]), float(hi[i])) for i, m in enumerate(METRICS)}
    return out


def probability_of_improvement_ci(scores_x, scores_y, *, reps: int = 2000, level: float = 0.95,
                                  seed: int | np.random.Generator = 0, method: str = "percentile") -> Interval:
    """P(X > Y) with its stratified bootstrap CI: X's and Y's runs are resampled independently of each other, each within
    each task (rliable's `StratifiedIndependentBootstrap`); X and Y may have different numbers of runs."""
    _check_ci_args(reps, level, method)
    x, y = _matrix(scores_x, "scores_x"), _matrix(scores_y, "scores_y")
    point = np.array([probability_of_improvement(x, y)])
    lo, hi = _interval(point, _bootstrap(_poi_b, [x, y], reps, _rng_for(seed, "P(X>Y)")), level, method)
    return Interval(float(point[0]), float(lo[0]), float(hi[0]))


def pairwise_probability_of_improvement(score_dict: Mapping, pairs: Sequence[tuple] | None = None, *, reps: int = 2000,
                                        level: float = 0.95, seed: int | np.random.Generator = 0,
                                        method: str = "percentile") -> dict[tuple, Interval]:
    """{(X, Y): Interval of P(X > Y)} for the given pairs of keys (default: every unordered pair once, in dict order, X first).
    With an integer seed each pair draws from its own generator (seeded by seed and the pair's names)."""
    d = _score_dict(score_dict)
    keys = list(d)
    pairs = [(a, b) for i, a in enumerate(keys) for b in keys[i + 1:]] if pairs is None else list(pairs)
    out = {}
    for a, b in pairs:
        rng = _rng_for(seed, f"{a}\x00{b}")
        out[(a, b)] = probability_of_improvement_ci(d[a], d[b], reps=reps, level=level, seed=rng, method=method)
    return out


def tau_grid(score_dict: Mapping, num: int = 101) -> np.ndarray:
    """`num` evenly spaced thresholds from the lowest to the highest score in the dict (a default x-axis for profiles)."""
    allv = np.concatenate([m.reshape(-1) for m in _score_dict(score_dict).values()])
    return np.linspace(allv.min(), allv.max(), int(num))


def performance_profile(score_dict: Mapping, taus=None, *, use_score_distribution: bool = True, reps: int = 2000,
                        level: float = 0.95, seed: int | np.random.Generator = 0, method: str = "percentile") -> dict[str, Profile]:
    """{algorithm: Profile(taus, values, low, high)}: the score distribution (fraction of runs x tasks with score > tau; or,
    with use_score_distribution=False, the fraction of tasks whose mean score > tau) at each tau, with pointwise stratified
    bootstrap CI bands (rliable's `create_performance_profile`). taus=None: `tau_grid(score_dict)`. Plot e.g.
    `ax.plot(p.taus, p.values); ax.fill_between(p.taus, p.low, p.high, alpha=0.2)`."""
    _check_ci_args(reps, level, method)
    d = _score_dict(score_dict)
    t = tau_grid(d) if taus is None else _taus(taus)
    fn = _score_distribution_b if use_score_distribution else _average_score_distribution_b
    stat = lambda s: fn(s, t)
    out = {}
    for name, x in d.items():
        point = stat(x[None])[0]
        boot = _bootstrap(stat, [x], reps, _rng_for(seed, str(name)), temp_per_score=max(8, t.size))
        lo, hi = _interval(point, boot, level, method)
        out[name] = Profile(t.copy(), point, lo, hi)
    return out


# --- exact tests on score matrices (the tests themselves: exact_tests) -------------------------------------------------------

def rank_test_tasks(scores_x, scores_y) -> tuple[float, float]:
    """(U or U_sum, p) for [runs, tasks] matrices (as `probability_of_improvement` takes): on one task `rank_test`, on several
    `stratified_rank_test` with one stratum per task. With the same runs on every task, U_sum / (m n T) is P(X > Y), so
    U_sum > m n T / 2 exactly when P(X > Y) > 0.5."""
    x, y = _matrix(scores_x, "scores_x"), _matrix(scores_y, "scores_y")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"X has {x.shape[1]} tasks, Y has {y.shape[1]}")
    if x.shape[1] == 1:
        return rank_test(x[:, 0], y[:, 0])
    return stratified_rank_test([(x[:, t], y[:, t]) for t in range(x.shape[1])])


# --- a difference of gains ----------------------------------------------------------------------------------------------

def gain_difference_samples(scores_x, scores_x_base, scores_y, scores_y_base, *, reps: int = 2000,
                            seed: int | np.random.Generator = 0) -> tuple[float, np.ndarray]:
    """(IQM(x) - IQM(x_base)) - (IQM(y) - IQM(y_base)), IQMs over runs and tasks of [runs, tasks] matrices, and `reps`
    bootstrap values of it: each sample redraws each of the four matrices independently (stratified by task). The draws:
    `default_rng(seed)` (an integer seed) and, sample after sample, one `stratified_bootstrap` of each matrix in the order
    given, so a seed always gives the same samples whatever `reps` other calls use (the first k of k' > k are the same)."""
    if int(reps) < 1:
        raise ValueError("reps must be at least 1")
    mats = [_matrix(m, name) for m, name in zip((scores_x, scores_x_base, scores_y, scores_y_base), ("x", "x_base", "y", "y_base"))]
    if len({m.shape[1] for m in mats}) != 1:
        raise ValueError(f"all four matrices must have the same tasks, got {[m.shape[1] for m in mats]} columns")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(int(seed))
    samples = [np.empty((int(reps), *m.shape)) for m in mats]
    for b in range(int(reps)):
        for m, out in zip(mats, samples):
            out[b] = stratified_bootstrap(m, 1, rng)[0]
    a, b_, c, d = (_iqm_b(s) for s in samples)
    point = (aggregate_iqm(mats[0]) - aggregate_iqm(mats[1])) - (aggregate_iqm(mats[2]) - aggregate_iqm(mats[3]))
    return float(point), (a - b_) - (c - d)


def percentile_interval(point: float, boot: np.ndarray, level: float = 0.95) -> Interval:
    """The percentile interval of bootstrap values `boot` around `point` (numpy's default linear interpolation)."""
    tail = round((1.0 - level) / 2, 12)  # 0.025 exactly at level 0.95 (1 - 0.95 is 0.050000000000000044 in floating point)
    lo, hi = np.quantile(boot, [tail, 1.0 - tail])
    return Interval(float(point), float(lo), float(hi))


def bootstrap_asl(boot: np.ndarray, null: float = 0.0) -> float:
    """The two-sided achieved significance level of a percentile-bootstrap test of `null` (Efron & Tibshirani 1993,
    ch. 15-16: the level at which the percentile interval just reaches the null): twice the smaller share of bootstrap
    values on either side of it (ties count on both), at most 1. p < 0.05 exactly when the 95% interval excludes the null,
    up to one sample. Not an exact p: the bootstrap's own approximation, and its Monte-Carlo error, stay in it."""
    boot = np.asarray(boot, dtype=float)
    if boot.size == 0 or not np.isfinite(boot).all():
        raise ValueError("bootstrap values: need a non-empty, finite array")
    return float(min(1.0, 2.0 * min(np.mean(boot <= null), np.mean(boot >= null))))


def gain_difference_ci(scores_x, scores_x_base, scores_y, scores_y_base, *, reps: int = 2000, level: float = 0.95,
                       seed: int | np.random.Generator = 0) -> Interval:
    """(IQM(x) - IQM(x_base)) - (IQM(y) - IQM(y_base)) with the percentile interval of `reps` bootstrap values
    (`gain_difference_samples`, the same seed rule)."""
    _check_ci_args(reps, level, "percentile")
    point, boot = gain_difference_samples(scores_x, scores_x_base, scores_y, scores_y_base, reps=reps, seed=seed)
    return percentile_interval(point, boot, level)
