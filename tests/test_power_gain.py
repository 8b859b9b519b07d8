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

from harness.report import evidence, power_gain, stats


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
    if n > 5:
        assert power_gain.power_at(sides, shift, n - 1, **kw) < 0.8 or power_gain.power_at(sides, shift, (n + 4) // 2, **kw) < 0.8
    assert power_gain.runs_needed(mats, 0.0, min_runs=5, max_runs=16, **kw) is None  # no effect: never 80%
    assert power_gain.runs_needed(mats, 10 * d, min_runs=5, max_runs=40, **kw) == 5  # a huge effect: the fewest allowed
    line = power_gain.runs_needed_line(mats, d, (d - 0.05, d + 0.05), min_runs=5, max_runs=16, **kw)
    assert "runs of each of the four variants" in line and "more than 16" in line
    with pytest.raises(ValueError, match="four finite"):
        power_gain.model_sides([mats[0], mats[1], mats[2], np.array([[np.inf], [0.1]])])
