"""Exact tests of the rank statistic, no bootstrap (rliable has none of these); `harness.report.stats` re-exports them.

A percentile-bootstrap CI of P(X > Y) that excludes 0.5 is not a test at level 5%: at 5 v 5 runs it decides whenever
U <= 4 or U >= 21 of 25 pairs, which identical distributions give 9.5% of the time. So claims are decided by exact
permutation tests of the rank statistic, and P(X > Y) stays as the effect size (`stats`).
- `rank_test(x, y)`: Mann-Whitney U of x against y (pairs with x higher, a tie 1/2) and its exact two-sided p-value under
  random relabelling of the pooled runs. Without ties, `scipy.stats.mannwhitneyu(method="exact")`. With ties scipy's exact
  path is not corrected for them, so the p-value is `scipy.stats.permutation_test` over every one of the C(m+n, m)
  relabellings (n_resamples=inf); past `EXACT_ENUMERATION_LIMIT` relabellings, the same exact distribution by counting.
- `stratified_rank_test([(x_1, y_1), ...])`: the sum of per-stratum (per-env) U, with runs relabelled within each stratum
  only. Its exact null distribution is the convolution of the per-stratum ones, each counted exactly (integers, no floating
  point) by a dynamic programme over the tie groups of the pooled values; no sampling. With one stratum it is `rank_test`.
- Two-sided means: p = P(|T - E[T]| >= |t - E[T]|) under the null, T the statistic, t its observed value, E[T] = sum m n / 2.
  Where the null distribution is symmetric (no ties, or m = n in every stratum) this is scipy's 2 min(P(T <= t), P(T >= t)).
- `holm(pvalues)`: Holm-Bonferroni step-down adjusted p-values over a family of tests.

Like `stats`, this module imports nothing but numpy, scipy and the standard library (the cross-check loads it from its file).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from functools import lru_cache

import numpy as np
import scipy.stats

__all__ = ["ALPHA", "EXACT_ENUMERATION_LIMIT", "holm", "rank_test", "stratified_rank_test"]

ALPHA = 0.05
EXACT_ENUMERATION_LIMIT = 200_000  # with ties, rank_test has scipy enumerate up to this many relabellings (10 v 10: 184,756,
                                   # about 4 s), then counts them (`stratified_rank_test`, the same exact distribution)


def _sample(values, name: str) -> np.ndarray:
    """A 1-D float array of at least one finite value (one env's runs of one algorithm)."""
    a = np.asarray(values, dtype=float)
    if a.ndim != 1 or a.size < 1:
        raise ValueError(f"{name}: expected a 1-D array of at least one run's score, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: scores must be finite")
    return a


def _twice_u(x: np.ndarray, y: np.ndarray) -> int:
    """2 U of x against y, an integer: twice the pairs (x_i, y_j) with x_i > y_j, plus the tied pairs."""
    return int(2 * np.count_nonzero(x[:, None] > y[None, :]) + np.count_nonzero(x[:, None] == y[None, :]))


def _u_batched(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    """U of x against y along the last axis, for scipy's vectorised permutation_test (x [..., m], y [..., n])."""
    x, y = np.moveaxis(x, axis, -1), np.moveaxis(y, axis, -1)
    gt = (x[..., :, None] > y[..., None, :]).sum(axis=(-2, -1))
    eq = (x[..., :, None] == y[..., None, :]).sum(axis=(-2, -1))
    return gt + 0.5 * eq


@lru_cache(maxsize=512)
def _null_twice_u(m: int, tie_sizes: tuple[int, ...]) -> tuple[tuple[int, int], ...]:
    """The exact null distribution of 2 U for m runs labelled x among pooled values whose tie groups, in increasing order of
    value, have `tie_sizes` members: ((2u, number of the C(N, m) labellings giving it), ...), in increasing 2u.

    2 U = 2 R - m (m + 1), R the sum of x's mid-ranks. Going through the tie groups in order, a labelling puts j of a group's s
    values in x (C(s, j) ways), each adding the group's mid-rank; the programme counts, for every (runs labelled so far, twice
    their rank sum), the ways to get there. Python integers: the counts are exact, whatever their size."""
    n_total = sum(tie_sizes)
    states: dict[tuple[int, int], int] = {(0, 0): 1}
    start = 0  # values in the groups before this one
    for size in tie_sizes:
        twice_midrank = 2 * start + size + 1  # the group holds ranks start + 1 .. start + size
        left_after = n_total - start - size
        nxt: dict[tuple[int, int], int] = defaultdict(int)
        for (k, r2), ways in states.items():
            for j in range(max(0, m - k - left_after), min(size, m - k) + 1):  # only states that can still reach m
                nxt[(k + j, r2 + j * twice_midrank)] += ways * math.comb(size, j)
        states, start = nxt, start + size
    base = m * (m + 1)
    return tuple(sorted((r2 - base, ways) for (k, r2), ways in states.items() if k == m))


def _stratum_null(x: np.ndarray, y: np.ndarray) -> tuple[tuple[int, int], ...]:
    _, sizes = np.unique(np.concatenate([x, y]), return_counts=True)
    return _null_twice_u(x.size, tuple(int(s) for s in sizes))


def _two_sided_p(null: Mapping[int, int], observed2: int, centre2: int) -> float:
    """P(|T - E| >= |t - E|) from exact counts of 2T (all in units of 1/2, so every comparison is between integers)."""
    dev = abs(observed2 - centre2)
    extreme = sum(w for t2, w in null.items() if abs(t2 - centre2) >= dev)
    return extreme / sum(null.values())  # int / int: correctly rounded


def rank_test(x, y) -> tuple[float, float]:
    """(U, p): the Mann-Whitney U of x's runs against y's (pairs with x higher, a tie counting 1/2; P(X > Y) = U / (m n)) and
    its exact two-sided p-value, P(|U' - m n / 2| >= |U - m n / 2|) over all C(m + n, m) relabellings of the pooled runs.

    No ties: `scipy.stats.mannwhitneyu(x, y, alternative="two-sided", method="exact")`. With ties scipy's exact method uses
    the no-ties distribution (its documentation: not corrected for ties), so the p-value is instead
    `scipy.stats.permutation_test` on |U - m n / 2| with every relabelling enumerated (n_resamples=inf, exact); beyond
    EXACT_ENUMERATION_LIMIT relabellings the same distribution is counted (`stratified_rank_test` on one stratum)."""
    x, y = _sample(x, "x"), _sample(y, "y")
    u = _twice_u(x, y) / 2
    if np.unique(np.concatenate([x, y])).size == x.size + y.size:
        res = scipy.stats.mannwhitneyu(x, y, alternative="two-sided", method="exact")
        return float(res.statistic), float(res.pvalue)
    if math.comb(x.size + y.size, x.size) > EXACT_ENUMERATION_LIMIT or min(x.size, y.size) < 2:  # scipy's permutation_test
        return stratified_rank_test([(x, y)])                                                     # wants 2 runs a side
    centre = x.size * y.size / 2
    res = scipy.stats.permutation_test((x, y), lambda a, b, axis: np.abs(_u_batched(a, b, axis) - centre),
                                       permutation_type="independent", vectorized=True, n_resamples=np.inf, alternative="greater")
    return u, float(res.pvalue)


def stratified_rank_test(groups: Sequence[tuple]) -> tuple[float, float]:
    """(U_sum, p) over strata [(x_1, y_1), (x_2, y_2), ...] (one per env): U_sum = sum of the per-stratum U of x against y;
    p its exact two-sided p-value when runs are relabelled within each stratum only (never across envs), i.e.
    P(|U'_sum - E| >= |U_sum - E|), E = sum m_k n_k / 2. The null distribution is exact: the convolution of the per-stratum
    exact distributions (`_null_twice_u`, ties included), no sampling. One stratum: the p-value of `rank_test`."""
    groups = list(groups)
    if not groups:
        raise ValueError("groups: at least one (x, y) stratum")
    total: dict[int, int] = {0: 1}
    observed2 = centre2 = 0
    for i, (x, y) in enumerate(groups):
        x, y = _sample(x, f"x of stratum {i}"), _sample(y, f"y of stratum {i}")
        observed2 += _twice_u(x, y)
        centre2 += x.size * y.size  # E[2 U] = m n
        nxt: dict[int, int] = defaultdict(int)
        for a, wa in total.items():
            for b, wb in _stratum_null(x, y):
                nxt[a + b] += wa * wb
        total = nxt
    return observed2 / 2, _two_sided_p(total, observed2, centre2)


def holm(pvalues: Mapping[str, float]) -> dict[str, float]:
    """Holm-Bonferroni adjusted p-values, in the input's key order: with the k p-values sorted p_(1) <= ... <= p_(k), the
    adjusted p_(i) is max over j <= i of min(1, (k - j + 1) p_(j)) (monotone in i, at most 1). Rejecting the tests whose
    adjusted p <= alpha is Holm's step-down procedure, which keeps the family-wise error rate at alpha."""
    keys = list(pvalues)
    p = [float(pvalues[k]) for k in keys]
    if any(not 0.0 <= v <= 1.0 for v in p):  # NaN fails this too
        raise ValueError(f"p-values must be in [0, 1], got {dict(zip(keys, p))}")
    adjusted, running = {}, 0.0
    for rank, i in enumerate(sorted(range(len(p)), key=lambda i: p[i])):
        running = max(running, min(1.0, (len(p) - rank) * p[i]))
        adjusted[keys[i]] = running
    return {k: adjusted[k] for k in keys}

