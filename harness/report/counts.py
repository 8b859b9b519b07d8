"""Counts of runs: how many runs of a variant reach a goal (solve DeepSea, reach MountainCar's flag), and when. The one
owner of these statistics in the harness: the explore and the DeepSea (scaling) reports both use them, and `stats` and
`survival` re-export them; no report keeps a copy.

- `wilson_interval(k, n)`: the Wilson score interval of a proportion (`scipy.stats.binomtest(k, n).proportion_ci(method="wilson")`).
- `difference_interval(k_a, n_a, k_b, n_b)`: Newcombe's hybrid score interval (his method 10) of the difference of two
  proportions p_a - p_b, built from the two Wilson intervals; `bound_text` words an undecided verdict with it ("rules out").
- `fisher_one_sided` / `fisher_verdict`: one-sided Fisher exact tests of "A succeeds more often than B" (`scipy.stats.fisher_exact`),
  at `exact_tests.ALPHA`; `smallest_decisive_count`: the fewest successes that could beat none at all.
- `kaplan_meier` / `km_median`: times to the event with right-censored runs (`scipy.stats.ecdf` on `scipy.stats.CensoredData`).

Like `stats`, this module imports nothing but numpy, scipy, the standard library and `exact_tests` (the cross-check loads
them from their files).
"""

from __future__ import annotations

import numpy as np
import scipy.stats

from .exact_tests import ALPHA

__all__ = ["bound_text", "difference_interval", "ruled_out", "survival_data", "fisher_one_sided", "fisher_verdict", "kaplan_meier", "km_median",
           "smallest_decisive_count", "wilson_interval"]


def wilson_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n (`scipy.stats.binomtest(k, n).proportion_ci(method="wilson")`: exactly 0
    at k = 0 and 1 at k = n); (nan, nan) for n = 0."""
    if n <= 0:
        return float("nan"), float("nan")
    if not 0 <= k <= n:
        raise ValueError(f"k={k} successes of n={n}: need 0 <= k <= n")
    ci = scipy.stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=level, method="wilson")
    return float(ci.low), float(ci.high)


def difference_interval(k_a: int, n_a: int, k_b: int, n_b: int, level: float = 0.95) -> tuple[float, float, float]:
    """(p_a - p_b, low, high): Newcombe's hybrid score interval for a difference of two independent proportions (R. G.
    Newcombe, "Interval estimation for the difference between independent proportions", Statistics in Medicine 17, 1998,
    method 10). With the Wilson intervals (l_a, u_a) of p_a = k_a / n_a and (l_b, u_b) of p_b:
        low  = d - sqrt((p_a - l_a)^2 + (u_b - p_b)^2),   high = d + sqrt((u_a - p_a)^2 + (p_b - l_b)^2).
    It stays inside [-1, 1], is defined at 0 of n and n of n, and its coverage is close to nominal at small n (Newcombe's
    evaluation), where the simple Wald interval is far off. (nan, nan, nan) when either side has no runs."""
    if n_a <= 0 or n_b <= 0:
        return float("nan"), float("nan"), float("nan")
    pa, pb = k_a / n_a, k_b / n_b
    la, ua = wilson_interval(k_a, n_a, level)
    lb, ub = wilson_interval(k_b, n_b, level)
    d = pa - pb
    return d, d - float(np.hypot(pa - la, ub - pb)), d + float(np.hypot(ua - pa, pb - lb))


def bound_text(k_a: int, n_a: int, k_b: int, n_b: int, p_more: float, p_less: float, alpha: float = ALPHA) -> str:
    """What an undecided solve-rate comparison still tells: 'rules out a difference of solve rates (a - b) below L or above
    H (Newcombe's 95% score interval, d = ...)', and where that interval excludes 0 although neither one-sided exact test
    is below `alpha` (or the reverse), that the two disagree."""
    d, low, high = difference_interval(k_a, n_a, k_b, n_b)
    if not np.isfinite(d):
        return "no bound: a side has no runs"
    text = (f"{ruled_out('a difference of solve rates (a - b)', low, high, -1.0, 1.0, '+.2f')} (observed {d:+.2f}; "
            f"Newcombe's hybrid score 95% interval [{low:+.2f}, {high:+.2f}])")
    excludes = low > 0 or high < 0
    if excludes != (min(p_more, p_less) < alpha):
        text += (f"; at this n the interval and the exact test disagree (the interval {'excludes' if excludes else 'includes'} 0, "
                 f"the one-sided Fisher p is {min(p_more, p_less):.3g}): the exact test decides")
    return text


def ruled_out(effect: str, low: float, high: float, lowest: float, highest: float, form: str = ".2f") -> str:
    """'rules out EFFECT below L or above H': the values outside a 95% interval [low, high], leaving out a side where the
    interval reaches the end of the effect's range [lowest, highest] (nothing lies beyond it to rule out)."""
    sides = [f"below {low:{form}}" if low > lowest + 5e-3 else "", f"above {high:{form}}" if high < highest - 5e-3 else ""]
    sides = [x for x in sides if x]
    return f"rules out {effect} {' or '.join(sides)}" if sides else f"rules out no value of {effect} (its interval spans the whole range)"


def fisher_one_sided(k_a: int, n_a: int, k_b: int, n_b: int) -> float:
    """One-sided p of Fisher's exact test that A's proportion of successes is greater than B's: given the total number of
    successes, the hypergeometric probability that A holds at least `k_a` of them (`scipy.stats.fisher_exact`, "greater",
    on [[k_a, n_a - k_a], [k_b, n_b - k_b]]). The reverse test is `fisher_one_sided(k_b, n_b, k_a, n_a)`. nan when either
    has no trials."""
    if n_a == 0 or n_b == 0:
        return float("nan")
    if not (0 <= k_a <= n_a and 0 <= k_b <= n_b):
        raise ValueError(f"{k_a} of {n_a}, {k_b} of {n_b}: counts must be within 0..n")
    table = [[k_a, n_a - k_a], [k_b, n_b - k_b]]
    return float(scipy.stats.fisher_exact(table, alternative="greater").pvalue)


def fisher_verdict(k_a: int, n_a: int, k_b: int, n_b: int, alpha: float = ALPHA) -> tuple[str, float, float]:
    """(verdict, p_more, p_less) of "A succeeds more often than B": supported when p_more < alpha, contradicted when
    p_less < alpha, else undecided (also when either has no trials)."""
    p_more, p_less = fisher_one_sided(k_a, n_a, k_b, n_b), fisher_one_sided(k_b, n_b, k_a, n_a)
    verdict = "supported" if p_more < alpha else "contradicted" if p_less < alpha else "undecided"
    return verdict, p_more, p_less


def smallest_decisive_count(n_a: int, n_b: int, alpha: float = ALPHA) -> int | None:
    """The fewest successes of n_a trials that beat 0 of n_b at one-sided Fisher p < alpha (None if even n_a of n_a do not):
    how large a difference this many seeds can detect at all."""
    return next((k for k in range(1, n_a + 1) if fisher_one_sided(k, n_a, 0, n_b) < alpha), None)


def survival_data(times, events) -> tuple[np.ndarray, np.ndarray]:
    """(times, events) checked: one flag per time, booleans (or 0/1), times finite and >= 0."""
    t = np.asarray(times, dtype=float).reshape(-1)
    e = np.asarray(events).reshape(-1)
    if t.shape != e.shape:
        raise ValueError(f"{t.size} times but {e.size} event flags")
    if e.dtype != bool and not np.isin(e, (0, 1)).all():
        raise ValueError("events must be booleans: True = the event at that time, False = censored at that time")
    if not np.all(np.isfinite(t)) or np.any(t < 0):
        raise ValueError("times must be finite and >= 0")
    return t, e.astype(bool)


def kaplan_meier(times, events) -> tuple[np.ndarray, np.ndarray]:
    """The Kaplan-Meier estimate of S(t) = P(no event yet after t) (not yet solved, not yet at the goal), as a
    right-continuous step function: arrays (t, s) with t = [0, t_1, ..., t_m] (the distinct event times) and s = [1,
    S(t_1), ..., S(t_m)]; S(x) = s[k] for t[k] <= x < t[k+1]. `events[i]` False: run i is right-censored at times[i] (no
    event up to then; at risk at that time). `scipy.stats.ecdf` on `scipy.stats.CensoredData`, keeping only the event
    times (scipy's survival function also lists the censoring times, where it does not move). 1 - s is the fraction of
    runs that have had the event. No events: ([0], [1])."""
    t, e = survival_data(times, events)
    if not e.any():
        return np.array([0.0]), np.array([1.0])
    sf = scipy.stats.ecdf(scipy.stats.CensoredData(uncensored=t[e], right=t[~e])).sf
    keep = np.isin(sf.quantiles, t[e])
    return (np.concatenate([[0.0], np.asarray(sf.quantiles[keep], dtype=float)]),
            np.concatenate([[1.0], np.asarray(sf.probabilities[keep], dtype=float)]))


def km_median(times, events, tol: float = 1e-9) -> float | None:
    """The first event time by which the Kaplan-Meier estimate says half the runs have had the event (S <= 0.5); None if
    it never does. `tol`: a product such as (1 - 2/10)(1 - 2/8)(1 - 1/6), exactly 0.5, comes out of floating point as
    0.5000...1."""
    t, s = kaplan_meier(times, events)
    hit = np.nonzero(s[1:] <= 0.5 + tol)[0]
    return float(t[1:][hit[0]]) if hit.size else None
