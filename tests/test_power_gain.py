"""What it would take for a difference of gains (harness/report/power_gain.py) and the bootstrap p beside its interval.

Checked against slow loops written from the definitions: the simulated power against a loop over the reports' own
`stats.gain_difference_ci` (different random numbers, so within Monte-Carlo error), the p against a count over samples,
the model's shift against the IQM's translation, and the search against its own power curve.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import scipy.optimize
import scipy.special
import scipy.stats

from harness.report import evidence, power_gain, stats
from harness.report.power import first_enough


def four(rng, means=(0.6, 0.5, 0.5, 0.5), sd=0.05, runs=5):
    return [m + sd * rng.standard_normal((runs, 1)) for m in means]


def test_bootstrap_p_is_twice_the_smaller_tail_and_the_interval_decides_with_it():
    rng = np.random.default_rng(1)
    for boot in (rng.normal(0.1, 0.05, 999), rng.normal(-0.02, 0.05, 1000), np.zeros(10), np.array([0.0, 1.0, 2.0])):
        below = sum(1 for b in boot if b <= 0) / len(boot)
        above = sum(1 for b in boot if b >= 0) / len(boot)
        assert stats.bootstrap_asl(boot) == pytest.approx(min(1.0, 2 * min(below, above)))
    with pytest.raises(ValueError):
        stats.bootstrap_asl(np.array([0.1, np.nan]))
    mats = four(np.random.default_rng(2), means=(0.62, 0.5, 0.5, 0.5), sd=0.04)
    point, boot = stats.gain_difference_samples(*mats, reps=4000, seed=0)
    iv = stats.gain_difference_ci(*mats, reps=4000, seed=0)
    assert iv == stats.percentile_interval(point, boot)
    assert (iv.low > 0) == (stats.bootstrap_asl(boot) < 0.05)


def test_the_report_tuple_carries_the_same_samples_p():
    rng = np.random.default_rng(3)
    rows = [{"env": "e", "variant": v, "seed": s, "norm": float(rng.normal(mu, 0.2))}
            for v, mu in (("A", 0.5), ("A0", 0.1), ("B", 0.4), ("B0", 0.1)) for s in range(5)]
    norm = pd.DataFrame(rows)
    g = evidence.gain_difference(norm, "A", "A0", "B", "B0", ["e"], reps=3000)
    mats = evidence.gain_matrices(norm, "A", "A0", "B", "B0", ["e"])
    point, boot = stats.gain_difference_samples(*mats, reps=3000, seed=0)
    assert g.point == point and g.pvalue == stats.bootstrap_asl(boot)
    assert evidence.gain_matrices(norm[norm.seed < 4], "A", "A0", "B", "B0", ["e"]) is None  # 4 runs: below MIN_RUNS


def test_the_models_difference_moves_by_exactly_the_shift():
    mats = four(np.random.default_rng(4))
    sides = power_gain.model_sides(mats)
    d = power_gain.model_difference(sides)
    observed = stats.gain_difference_ci(*mats).point
    assert abs(d - observed) < 0.03  # the smoothed model's own d is near the data's
    shifted = power_gain.model_sides([mats[0] + 0.25, *mats[1:]])
    assert power_gain.model_difference(shifted) == pytest.approx(d + 0.25, abs=1e-9)


def test_power_is_the_fraction_a_loop_over_the_reports_interval_decides():
    """power_at's vectorised test against the report's own function on data sets drawn from the same model."""
    mats = four(np.random.default_rng(5), means=(0.65, 0.5, 0.5, 0.5), sd=0.05)  # power near 0.5 at n = 6
    sides = power_gain.model_sides(mats)
    n, sims, reps = 6, 150, 400
    fast = power_gain.power_at(sides, 0.0, n, sims=sims, reps=reps, seed=0)
    rng = np.random.default_rng(99)
    decided = 0
    for _ in range(sims):
        data = [np.stack([rng.choice(xs, n) + h * rng.standard_normal(n) for xs, h in side], axis=-1) for side in sides]
        iv = stats.gain_difference_ci(*data, reps=reps, seed=int(rng.integers(1 << 31)))
        decided += iv.low > 0 or iv.high < 0
    slow = decided / sims
    se = math.sqrt(max(fast * (1 - fast), 0.05) / sims)
    assert 0.1 < slow < 0.95  # a power in the middle, where a wrong rule would show
    assert abs(fast - slow) < 4 * math.sqrt(2) * se


def test_runs_needed_is_the_first_size_with_enough_power_and_none_without_an_effect():
    mats = four(np.random.default_rng(6), means=(0.58, 0.5, 0.5, 0.5), sd=0.05)
    sides = power_gain.model_sides(mats)
    kw = dict(sims=120, reps=300, seed=0)
    d = stats.gain_difference_ci(*mats).point
    n = power_gain.runs_needed(mats, d, min_runs=5, max_runs=40, **kw)
    assert n is not None and 5 <= n <= 40
    shift = d - power_gain.model_difference(sides, 0)
    assert power_gain.power_at(sides, shift, n, **kw) >= 0.8
    assert power_gain.runs_needed(mats, 0.0, min_runs=5, max_runs=16, **kw) is None  # no effect: never 80%
    assert power_gain.runs_needed(mats, 10 * d, min_runs=5, max_runs=40, **kw) == 5  # a huge effect: the fewest allowed
    line = power_gain.runs_needed_line(mats, d, (d - 0.05, d + 0.05), min_runs=5, max_runs=16, **kw)
    assert "runs of each of the four variants" in line and "more than 16" in line
    with pytest.raises(ValueError, match="four finite"):
        power_gain.model_sides([mats[0], mats[1], mats[2], np.array([[np.inf], [0.1]])])


def test_the_search_finds_the_first_size_that_is_enough():
    for start in (2, 5):
        for k in range(start, 103):
            assert first_enough(lambda n, k=k: n >= k, start, 100) == (k if k <= 100 else None)


def test_the_p_and_the_interval_agree_up_to_one_sample():
    """p < 0.05 implies the 95% percentile interval excludes 0; an interval excluding 0 implies p <= 0.05 + 2 / B."""
    rng = np.random.default_rng(11)
    for _ in range(3000):
        b = int(rng.integers(200, 3000))
        boot = rng.normal(rng.normal(0, 0.05), 0.025, b).round(int(rng.integers(2, 6)))  # rounding: ties and exact zeros
        iv = stats.percentile_interval(0.0, boot)
        p = stats.bootstrap_asl(boot)
        decided = iv.low > 0 or iv.high < 0
        assert (not p < 0.05) or decided
        assert (not decided) or p <= 0.05 + 2 / b


# Several tasks, distinct means per side (from a review: the one-task tests above could not see a wrong column, runs
# resampled jointly over tasks, or a model of task 0 only).
MEANS = np.array([[0.9, 0.3, 0.1], [0.2, 0.6, 0.4], [0.6, 0.1, 0.8], [0.1, 0.5, 0.3]])  # X, X0, Y, Y0 per task


def test_decided_replays_the_reports_interval_on_several_tasks():
    """_decided against stats.percentile_interval of d from the same index draws, rebuilt with the report's own
    stratified indexing (x[idx, arange(tasks)]) and _iqm_b: catches a flipped sign, a wrong column, runs resampled jointly."""
    rng = np.random.default_rng(0)
    sims, n, T, reps = 8, 5, 3, 200
    data = [MEANS[k] + (0.05 + 0.1 * k) * rng.standard_normal((sims, n, T)) for k in range(4)]
    fast = power_gain._decided(data, reps, np.random.default_rng(42))
    replay = np.random.default_rng(42)
    idx = [replay.integers(0, n, size=(sims, reps, n, T)) for _ in range(4)]  # one chunk: the same draws in the same order
    ref = []
    for s in range(sims):
        iqm = [stats._iqm_b(data[k][s][idx[k][s], np.arange(T)]) for k in range(4)]
        iv = stats.percentile_interval(0.0, (iqm[0] - iqm[1]) - (iqm[2] - iqm[3]))
        ref.append(iv.low > 0 or iv.high < 0)
    assert 0 < sum(ref) < sims  # mixed outcomes, so an error would show
    assert fast.tolist() == ref


def _mixture_iqm(side):
    """Exact IQM of the equal-task-weight mixture of Gaussians N(x_i, h_t^2): 2 * integral of x dF over [q25, q75]."""
    mu = np.concatenate([xs for xs, _ in side])
    h = np.concatenate([np.full(xs.size, hh) for xs, hh in side])
    w = np.concatenate([np.full(xs.size, 1.0 / (xs.size * len(side))) for xs, _ in side])
    cdf = lambda x: float(np.sum(w * scipy.special.ndtr((x - mu) / h)))
    lo, hi = mu.min() - 10 * h.max(), mu.max() + 10 * h.max()
    a, b = (scipy.optimize.brentq(lambda x, q=q: cdf(x) - q, lo, hi, xtol=1e-13) for q in (0.25, 0.75))
    za, zb = (a - mu) / h, (b - mu) / h
    pdf = scipy.stats.norm.pdf
    return 2 * float(np.sum(w * (mu * (scipy.special.ndtr(zb) - scipy.special.ndtr(za)) - h * (pdf(zb) - pdf(za)))))


def test_model_difference_is_the_mixtures_population_d_on_several_tasks():
    rng = np.random.default_rng(1)
    mats = [MEANS[k] + (0.05 + 0.05 * k) * rng.standard_normal((5, 3)) for k in range(4)]
    sides = power_gain.model_sides(mats)
    iq = [_mixture_iqm(s) for s in sides]
    exact = (iq[0] - iq[1]) - (iq[2] - iq[3])
    assert abs(power_gain.model_difference(sides) - exact) < 5e-3


def test_at_a_target_of_zero_the_test_decides_about_5_percent():
    """The shift, end to end: the model shifted to d = 0 is decided at about the test's nominal level (not at the power of
    the unshifted d, which is near 1 here)."""
    rng = np.random.default_rng(2)
    mats = [MEANS[k] + 0.05 * rng.standard_normal((5, 3)) for k in range(4)]
    sides = power_gain.model_sides(mats)
    assert power_gain.power_at(sides, 0.0, 10, sims=100, reps=200) > 0.9  # unshifted: |d| ~ 0.3 over sd 0.05
    shift = 0.0 - power_gain.model_difference(sides)
    assert power_gain.power_at(sides, shift, 10, sims=400, reps=300, seed=3) < 0.12
