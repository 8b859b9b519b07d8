"""What it would take for a difference of gains: how many runs a side its bootstrap-interval test needs to decide it.

The companion of `power` (the exact rank test's runs needed) for a claim of the form "X's gain over X0 exceeds Y's over
Y0", d = (IQM(X) - IQM(X0)) - (IQM(Y) - IQM(Y0)), which the reports decide by the 95% percentile interval of d from a
stratified bootstrap (`stats.gain_difference_ci`: supported above 0, contradicted below). `runs_needed` answers by
simulating that very test, never by a normal approximation:

1. The effect. Each of the four sides' scores on each task is modelled by a smoothed bootstrap, as in `power`: a new run's
   score is one of that side's observed scores plus Gaussian noise of Silverman's bandwidth. The model's own d is the
   population IQM difference of these mixtures (IQMs over runs and tasks, tasks weighted equally), computed from
   `POPULATION` draws a side. X's model is then shifted by the constant that makes the model's d the target: the observed d,
   or either end of its interval (an IQM moves by exactly the shift of every value).
2. The test. For n runs of every side, `sims` data sets are drawn from the model; on each, `reps` stratified bootstrap
   samples of d and their 95% percentile interval; the data set is decided (either way) when the interval excludes 0.
   Power(n) is the fraction decided. The reports' verdict uses GAIN_REPS = 10,000 samples; this uses `reps` (default 1,000)
   per simulated data set, whose extra Monte-Carlo noise in the interval's ends is small beside the data's.
3. The answer: the fewest n a side, from `min_runs` (the fewest a report decides with) up (doubling, then bisection) with power >= 0.8, or None past `max_runs`. Draws are
   seeded by (seed, n), so an answer is reproducible; with `sims` = 500 the Monte-Carlo error of a power near 0.8 is
   about 0.018.

Pure functions of numpy arrays.
"""

from __future__ import annotations

import numpy as np
import scipy.stats

from .power import MAX_RUNS, POWER, first_enough, silverman_bandwidth

__all__ = ["SIMS", "REPS", "POPULATION", "model_sides", "model_difference", "power_at", "runs_needed", "runs_needed_line"]

SIMS = 500
REPS = 1000
POPULATION = 200_000  # draws a side (per task) for the model's own d: its Monte-Carlo error is ~1e-3 of a side's spread
_CHUNK = 4_000_000  # bootstrap scores reduced at a time


def _matrix(m) -> np.ndarray:
    x = np.asarray(m, dtype=float)
    return x[:, None] if x.ndim == 1 else x


def _checked(mats) -> list[np.ndarray]:
    mats = [_matrix(m) for m in mats]
    ok = len(mats) == 4 and len({m.shape[1] for m in mats}) == 1 and min(m.shape[0] for m in mats) >= 2
    if not ok or not all(np.isfinite(m).all() for m in mats):
        raise ValueError(f"scores: need four finite [runs, tasks] matrices over the same tasks, at least 2 runs each, got "
                         f"{[m.shape for m in mats]}")
    return mats


def model_sides(mats) -> list[list[tuple[np.ndarray, float]]]:
    """Per side, per task: (observed scores, bandwidth). The bandwidth's fallback spread is that task's pooled sd."""
    mats = _checked(mats)
    spreads = []
    for t in range(mats[0].shape[1]):
        pooled = np.concatenate([m[:, t] for m in mats])
        spreads.append(float(pooled.std(ddof=1)) if pooled.std() > 0 else 1.0)
    return [[(m[:, t], silverman_bandwidth(m[:, t], spread)) for t, spread in enumerate(spreads)] for m in mats]


def _draw(side: list[tuple[np.ndarray, float]], size: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Draws of `size` per task from one side's model, stacked on a last (task) axis."""
    return np.stack([rng.choice(xs, size) + h * rng.standard_normal(size) for xs, h in side], axis=-1)


def _iqm_last(a: np.ndarray) -> np.ndarray:
    """IQM over the last two axes (runs, tasks) together."""
    return scipy.stats.trim_mean(a.reshape(*a.shape[:-2], -1), 0.25, axis=-1)


def model_difference(sides, seed: int = 0) -> float:
    """The model's own d: the population IQMs of the four mixtures (tasks weighted equally), X's first."""
    rng = np.random.default_rng([seed, 0])
    iqms = [float(_iqm_last(_draw(side, (POPULATION,), rng)[None])[0]) for side in sides]
    return (iqms[0] - iqms[1]) - (iqms[2] - iqms[3])


def _decided(data: list[np.ndarray], reps: int, rng: np.random.Generator) -> np.ndarray:
    """data: four [sims, n, tasks] arrays. Per data set: does the 95% percentile interval of d exclude 0?"""
    sims, n, tasks = data[0].shape
    out = np.empty(sims, dtype=bool)
    step = max(1, _CHUNK // (reps * n * tasks))
    cols = np.arange(tasks)
    for s0 in range(0, sims, step):
        d = 0.0
        for k, side in enumerate(data):
            chunk = side[s0:s0 + step]  # [c, n, tasks]
            idx = rng.integers(0, n, size=(chunk.shape[0], reps, n, tasks))
            boot = chunk[np.arange(chunk.shape[0])[:, None, None, None], idx, cols]  # [c, reps, n, tasks]
            d = d + (1 if k in (0, 3) else -1) * _iqm_last(boot)
        lo, hi = np.quantile(d, [0.025, 0.975], axis=1)
        out[s0:s0 + step] = (lo > 0) | (hi < 0)
    return out


def power_at(sides, shift: float, n: int, *, sims: int = SIMS, reps: int = REPS, seed: int = 0) -> float:
    """The fraction of `sims` data sets of n runs a side (X's model shifted by `shift`) whose interval test decides."""
    rng = np.random.default_rng([seed, n])
    data = [_draw(side, (sims, n), rng) + (shift if k == 0 else 0.0) for k, side in enumerate(sides)]
    return float(np.mean(_decided(data, reps, rng)))


def _runs_needed(sides, model_d: float, target: float, *, power: float, sims: int, reps: int, min_runs: int,
                 max_runs: int, seed: int) -> int | None:
    shift = float(target) - model_d

    def enough(n: int) -> bool:
        return power_at(sides, shift, n, sims=sims, reps=reps, seed=seed) >= power

    return first_enough(enough, max(2, min_runs), max_runs)  # the reports do not decide below min_runs


def runs_needed(mats, target: float, *, power: float = POWER, sims: int = SIMS, reps: int = REPS, min_runs: int = 2,
                max_runs: int = MAX_RUNS, seed: int = 0) -> int | None:
    """The fewest runs a side, at least `min_runs` (the fewest the reports decide with), with which the interval test
    decides the difference of gains with probability >= `power` when the true d is `target`; None past `max_runs`.
    `mats`: the four [runs, tasks] score matrices, X, X0, Y, Y0."""
    sides = model_sides(mats)
    return _runs_needed(sides, model_difference(sides, seed), target, power=power, sims=sims, reps=reps,
                        min_runs=min_runs, max_runs=max_runs, seed=seed)


def runs_needed_line(mats, observed: float, ci: tuple[float, float], *, sims: int = SIMS, reps: int = REPS,
                     min_runs: int = 2, max_runs: int = MAX_RUNS, seed: int = 0) -> str:
    """One report line: the runs a side the interval test needs (80% power) at the observed d and at its interval's ends
    (the model and its own d built once; a target repeated is simulated once)."""
    sides = model_sides(mats)
    model_d = model_difference(sides, seed)
    answers: dict[float, str] = {}

    def one(d: float) -> str:
        if d not in answers:
            n = _runs_needed(sides, model_d, d, power=POWER, sims=sims, reps=reps, min_runs=min_runs, max_runs=max_runs,
                             seed=seed)
            answers[d] = f"more than {max_runs}" if n is None else f"{n}"
        return answers[d]

    lo, hi = ci
    return (f"what it would take: {one(observed)} runs of each of the four variants to decide at {POWER:.0%} power if the "
            f"difference of gains is the observed {observed:+.3f}; {one(lo)} at its interval's low end {lo:+.3f}, {one(hi)} at "
            f"its high end {hi:+.3f} (simulated: the same 95% bootstrap-interval test, {reps:,} samples each, on {sims:,} "
            f"smoothed-bootstrap data sets per size, harness/report/power_gain.py)")
