"""Counts of seeds and first-success times: how many seeds of a variant reach a goal, and when; `harness.report.stats`
re-exports them.

- `wilson_interval(k, n)`: the Wilson score interval of a proportion (`scipy.stats.binomtest(k, n).proportion_ci(method="wilson")`).
- `fisher_one_sided` / `fisher_verdict`: one-sided Fisher exact tests of "A succeeds more often than B" (`scipy.stats.fisher_exact`),
  at `exact_tests.ALPHA`; `smallest_decisive_count`: the fewest successes that could beat none at all.
- `kaplan_meier` / `km_median`: first-success times with right-censored seeds (`scipy.stats.ecdf` on `scipy.stats.CensoredData`).

Like `stats`, this module imports nothing but numpy, scipy, the standard library and `exact_tests` (the cross-check loads
them from their files).
"""

from __future__ import annotations

import numpy as np
import scipy.stats

from .exact_tests import ALPHA

__all__ = ["fisher_one_sided", "fisher_verdict", "kaplan_meier", "km_median", "smallest_decisive_count", "wilson_interval"]


def wilson_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n (`scipy.stats.binomtest(k, n).proportion_ci(method="wilson")`: exactly 0
    at k = 0 and 1 at k = n); (nan, nan) for n = 0."""
    if n <= 0:
        return float("nan"), float("nan")
    if not 0 <= k <= n:
        raise ValueError(f"k={k} successes of n={n}: need 0 <= k <= n")
    ci = scipy.stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=level, method="wilson")
    return float(ci.low), float(ci.high)


def fisher_one_sided(k_a: int, n_a: int, k_b: int, n_b: int) -> tuple[float, float]:
    """(p of "A succeeds more often than B", p of the reverse): one-sided Fisher exact tests (`scipy.stats.fisher_exact`) on
    the 2x2 table [[k_a, n_a - k_a], [k_b, n_b - k_b]]; (nan, nan) when either has no trials."""
    if n_a == 0 or n_b == 0:
        return float("nan"), float("nan")
    table = [[k_a, n_a - k_a], [k_b, n_b - k_b]]
    return (float(scipy.stats.fisher_exact(table, alternative="greater").pvalue),
            float(scipy.stats.fisher_exact(table, alternative="less").pvalue))


def fisher_verdict(k_a: int, n_a: int, k_b: int, n_b: int, alpha: float = ALPHA) -> tuple[str, float, float]:
    """(verdict, p_more, p_less) of "A succeeds more often than B": supported when p_more < alpha, contradicted when
    p_less < alpha, else undecided (also when either has no trials)."""
    p_more, p_less = fisher_one_sided(k_a, n_a, k_b, n_b)
    verdict = "supported" if p_more < alpha else "contradicted" if p_less < alpha else "undecided"
    return verdict, p_more, p_less


def smallest_decisive_count(n_a: int, n_b: int, alpha: float = ALPHA) -> int | None:
    """The fewest successes of n_a trials that beat 0 of n_b at one-sided Fisher p < alpha (None if even n_a of n_a do not):
    how large a difference this many seeds can detect at all."""
    return next((k for k in range(1, n_a + 1) if fisher_one_sided(k, n_a, 0, n_b)[0] < alpha), None)


def kaplan_meier(times, observed) -> tuple[np.ndarray, np.ndarray]:
    """(event times, 1 - Kaplan-Meier survival at each): the estimated fraction of seeds that have had the event (reached
    the goal) by each distinct event time. `observed[i]` False: seed i is right-censored at times[i] (no event up to its last
    step; at risk at that step). `scipy.stats.ecdf` on `scipy.stats.CensoredData`, keeping only the event times (scipy's
    survival function also lists the censoring times, where it does not move). No events: two empty arrays."""
    t, obs = np.asarray(times, dtype=float).reshape(-1), np.asarray(observed, dtype=bool).reshape(-1)
    if t.shape != obs.shape:
        raise ValueError(f"times ({t.size}) and observed ({obs.size}) must have one entry per seed")
    if not obs.any():
        return np.array([]), np.array([])
    sf = scipy.stats.ecdf(scipy.stats.CensoredData(uncensored=t[obs], right=t[~obs])).sf
    keep = np.isin(sf.quantiles, t[obs])
    return np.asarray(sf.quantiles[keep], dtype=float), 1.0 - np.asarray(sf.probabilities[keep], dtype=float)


def km_median(times, observed, tol: float = 1e-9) -> float | None:
    """The first event time by which the Kaplan-Meier estimate says half the seeds have had the event; None if it never
    does. `tol`: a product such as (1 - 2/10)(1 - 2/8)(1 - 1/6), exactly 0.5, comes out of floating point as 0.4999..."""
    steps, reached = kaplan_meier(times, observed)
    hit = np.nonzero(reached >= 0.5 - tol)[0]
    return float(steps[hit[0]]) if hit.size else None

