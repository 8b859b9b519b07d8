"""What it would take: how many runs a side the exact rank test needs to decide a claim, if the effect is the one observed.

A claim left undecided at 5 v 5 runs is either a small effect or a large one seen through too few runs; a reader with a
cluster wants to know which, and what to run. `runs_needed` answers by simulation of the very test the reports decide by
(`stats.rank_test` on one env, `stats.stratified_rank_test` over several), never by a normal approximation:

1. The effect. Each side's scores on each env are modelled by a smoothed bootstrap: a new run's score is one of that side's
   observed scores plus Gaussian noise of Silverman's bandwidth (0.9 min(sd, IQR / 1.34) n^(-1/5)), so new runs resemble the
   old ones without being copies of them (copies would tie, and ties are not what more seeds give). X's model is then shifted
   by delta pooled standard deviations of that env, delta chosen so that the model's P(X > Y), averaged over envs, is the
   target: the observed P(X > Y), or either end of its bootstrap interval. For Gaussian kernels that P is in closed form,
   mean over pairs (i, j) of Phi((x_i + delta s - y_j) / sqrt(h_x^2 + h_y^2)), so delta is found by bisection, not sampled.
2. The test. For n runs a side, `sims` data sets are drawn from the model; on each, U per env (no ties: the scores are
   continuous) and its sum over envs; the claim is decided when the exact two-sided p of that sum is <= alpha, its null
   distribution counted exactly: the Mann-Whitney distribution of U for (n, n) (the recurrence N(u; m, n) = N(u - n; m - 1, n)
   + N(u; m, n - 1)), convolved over envs. Power(n) is the fraction of data sets decided, either way, before Holm.
3. The answer: the fewest n a side (searched upward: 2, 3, ..., then by bisection between doublings) with power >= 0.8,
   or None past `max_runs`. The same seeded draws serve every n (common random numbers), so power is smooth in n. With
   `sims` = 2000 the Monte-Carlo error of a power near 0.8 is about 0.009.

Pure functions of numpy arrays; numpy, scipy and the standard library only.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import scipy.special
import scipy.stats

__all__ = ["POWER", "MAX_RUNS", "SIMS", "mwu_null", "decision_distance", "silverman_bandwidth", "shift_for", "power_at", "runs_needed",
           "runs_needed_line", "first_enough"]

POWER = 0.8
MAX_RUNS = 100  # runs a side past which the answer is "more than this": few labs train more seeds of one variant
SIMS = 2000


@lru_cache(maxsize=64)
def mwu_null(m: int, n: int) -> np.ndarray:
    """P(U = u), u = 0 .. m n, for m runs against n with no ties, under random labelling: the counts N(u; m, n) by the
    recurrence above (each count a sum of two smaller ones: stable in floating point), divided by C(m + n, m)."""
    if m < 1 or n < 1:
        raise ValueError(f"m={m}, n={n}: need at least one run a side")
    # rows[i] = N(.; i, j) for the current j; N(.; i, 0) = [1], N(.; 0, j) = [1]
    rows = [np.ones(1) for _ in range(m + 1)]
    for j in range(1, n + 1):
        new = [np.ones(1)]
        for i in range(1, m + 1):
            out = np.zeros(i * j + 1)
            out[: rows[i].size] += rows[i]  # the largest value is y's: N(u; i, j - 1)
            out[j:j + new[i - 1].size] += new[i - 1]  # it is x's: U gains the j values of y below it, N(u - j; i - 1, j)
            new.append(out)
        rows = new
    counts = rows[m]
    return counts / counts.sum()


def decision_distance(n: int, tasks: int, alpha: float) -> float | None:
    """The smallest |U_sum - E| at which the exact two-sided p of a sum of `tasks` independent (n, n) U's is <= alpha (None
    if no outcome gets there): the test decides exactly when the observed sum is at least this far from E = tasks n^2 / 2."""
    from scipy.signal import fftconvolve  # here, not at the top: scipy.signal's import is 1.3 s of every command's start

    dist = mwu_null(n, n)
    total = dist
    for _ in range(tasks - 1):
        total = np.clip(fftconvolve(total, dist), 0.0, None)
    dev = np.abs(np.arange(total.size) - tasks * n * n / 2)
    ds, inverse = np.unique(dev, return_inverse=True)  # the distinct distances from E, increasing
    tail = np.bincount(inverse, weights=total)[::-1].cumsum()[::-1]  # tail[k] = P(|T - E| >= ds[k])
    ok = np.nonzero(tail <= alpha * (1 + 1e-12))[0]  # a suffix: the tail only shrinks as the distance grows
    return float(ds[ok[0]]) if ok.size else None


def silverman_bandwidth(a: np.ndarray, spread: float) -> float:
    """The smoothed bootstrap's kernel width for scores `a`: 0.9 min(sd, IQR / 1.34) n^(-1/5), or a kernel far narrower than
    `spread` when every score is equal."""
    sd = a.std(ddof=1) if a.size > 1 else 0.0
    iqr = np.subtract(*np.percentile(a, [75, 25])) / 1.34
    h = 0.9 * min(v for v in (sd, iqr) if v > 0) * a.size ** -0.2 if max(sd, iqr) > 0 else 0.0
    return h if h > 0 else 1e-3 * spread  # all scores equal: a kernel far narrower than the other side's spread


def _env_models(x: np.ndarray, y: np.ndarray) -> list[tuple]:
    """Per env (column): (x scores, y scores, h_x, h_y, pooled sd)."""
    models = []
    for t in range(x.shape[1]):
        xs, ys = x[:, t], y[:, t]
        pooled = np.concatenate([xs, ys])
        spread = float(pooled.std(ddof=1)) if pooled.size > 1 and pooled.std() > 0 else 1.0
        models.append((xs, ys, silverman_bandwidth(xs, spread), silverman_bandwidth(ys, spread), spread))
    return models


def _model_p(models: list[tuple], delta: float) -> float:
    """P(X > Y) of the shifted smoothed-bootstrap model, averaged over envs (closed form)."""
    return float(np.mean([scipy.special.ndtr((xs[:, None] + delta * s - ys[None, :]) / math.hypot(hx, hy)).mean()
                          for xs, ys, hx, hy, s in models]))


def shift_for(models: list[tuple], target: float) -> float:
    """delta (in pooled standard deviations) that gives the model P(X > Y) = target (clipped to [0.001, 0.999])."""
    target = min(max(float(target), 0.001), 0.999)
    lo, hi = -1.0, 1.0
    while _model_p(models, lo) > target:
        lo *= 2
    while _model_p(models, hi) < target:
        hi *= 2
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _model_p(models, mid) < target else (lo, mid)
    return (lo + hi) / 2


def _draws(models: list[tuple], n: int, sims: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per env, `sims` unshifted data sets of n runs a side, [sims, n] each: the same draws for every n' <= n (prefixes)."""
    rng = np.random.default_rng([seed, n])
    out = []
    for xs, ys, hx, hy, _ in models:
        out.append((rng.choice(xs, (sims, n)) + hx * rng.standard_normal((sims, n)),
                    rng.choice(ys, (sims, n)) + hy * rng.standard_normal((sims, n))))
    return out


def power_at(models: list[tuple], delta: float, n: int, *, alpha: float, draws: list[tuple]) -> float:
    """The fraction of the first n columns of `draws` (X shifted by delta) that the exact test decides at alpha."""
    d = decision_distance(n, len(models), alpha)
    if d is None:
        return 0.0
    u_sum = 0
    for (_, _, _, _, s), (dx, dy) in zip(models, draws):
        a, b = dx[:, :n] + delta * s, dy[:, :n]
        u_sum = u_sum + (a[:, :, None] > b[:, None, :]).sum(axis=(1, 2))
    return float(np.mean(np.abs(u_sum - len(models) * n * n / 2) >= d - 1e-9))


def runs_needed(scores_x, scores_y, target: float | None = None, *, power: float = POWER, alpha: float = 0.05,
                sims: int = SIMS, max_runs: int = MAX_RUNS, seed: int = 0) -> int | None:
    """The fewest runs a side with which the exact rank test decides "X against Y" with probability >= `power`, when the
    true effect is P(X > Y) = `target` (default: the observed one), per the module's docstring; None past `max_runs`.
    `scores_x`, `scores_y`: [runs, envs] score matrices (or 1-D: one env)."""
    x, y = np.asarray(scores_x, float), np.asarray(scores_y, float)
    x, y = (x[:, None] if x.ndim == 1 else x), (y[:, None] if y.ndim == 1 else y)
    if x.shape[1] != y.shape[1] or min(x.shape[0], y.shape[0]) < 1 or not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError(f"scores: need finite [runs, envs] matrices over the same envs, got {x.shape} and {y.shape}")
    models = _env_models(x, y)
    if target is None:
        target = float(np.mean([(xs[:, None] > ys[None, :]).mean() + 0.5 * (xs[:, None] == ys[None, :]).mean() for xs, ys, *_ in models]))
    delta = shift_for(models, target)
    draws = _draws(models, max_runs, sims, seed)

    def enough(n: int) -> bool:
        return power_at(models, delta, n, alpha=alpha, draws=draws) >= power

    return first_enough(enough, 2, max_runs)  # 1 a side never decides


def first_enough(enough, start: int, max_runs: int) -> int | None:
    """The fewest n in [start, max_runs] with enough(n), taken to be monotone: start, then doubling, then bisection between
    the last size that was not enough and the first that was; None when max_runs is not enough."""
    lo, hi = start - 1, start  # lo: taken as not enough, hi: the candidate
    while not enough(hi):
        lo, hi = hi, min(hi * 2, max_runs)
        if lo == max_runs:
            return None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if enough(mid) else (mid, hi)
    return hi


def runs_needed_line(scores_x, scores_y, observed: float, ci: tuple[float, float], *, names: tuple[str, str] = ("X", "Y"),
                     alpha: float = 0.05, sims: int = SIMS, max_runs: int = MAX_RUNS, seed: int = 0) -> str:
    """One report line: the runs a side the exact test needs (80% power) at the observed P(X > Y) and at its interval's ends."""
    def one(p: float) -> str:
        n = runs_needed(scores_x, scores_y, p, alpha=alpha, sims=sims, max_runs=max_runs, seed=seed)
        return f"more than {max_runs}" if n is None else f"{n}"

    lo, hi = ci
    return (f"what it would take: {one(observed)} runs a side to decide at {POWER:.0%} power (alpha {alpha:g}, before Holm) if "
            f"P({names[0]} > {names[1]}) is the observed {observed:.2f}; {one(lo)} at its interval's low end {lo:.2f}, {one(hi)} at its high end "
            f"{hi:.2f} (simulated: the same exact rank test on {sims:,} smoothed-bootstrap data sets per size, harness/report/power.py)")
