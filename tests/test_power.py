"""`harness.report.power`: the runs a side the exact rank test needs, checked against the tests the reports decide by
(`stats.rank_test`, `stats.stratified_rank_test`, scipy's exact Mann-Whitney) and against Noether's sample-size formula."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats

from harness.report import power, stats


@pytest.mark.parametrize("m,n", [(1, 1), (3, 5), (5, 5), (7, 4)])
def test_the_null_distribution_is_scipys_exact_mann_whitney(m, n):
    dist = power.mwu_null(m, n)
    assert dist.size == m * n + 1 and math.isclose(dist.sum(), 1.0) and np.allclose(dist, dist[::-1])  # symmetric
    rng = np.random.default_rng(0)
    for _ in range(20):
        x, y = rng.normal(size=m), rng.normal(size=n)
        u = int((x[:, None] > y[None, :]).sum())
        mine = min(1.0, 2 * min(dist[: u + 1].sum(), dist[u:].sum()))
        assert math.isclose(mine, scipy.stats.mannwhitneyu(x, y, alternative="two-sided", method="exact").pvalue, rel_tol=1e-9)


@pytest.mark.parametrize("n,tasks", [(4, 1), (5, 1), (4, 2), (3, 3)])
def test_the_decision_rule_is_the_reports_exact_test(n, tasks):
    """decided (|U_sum - E| >= decision_distance) exactly when stratified_rank_test's p <= 0.05, on random continuous data."""
    d = power.decision_distance(n, tasks, 0.05)
    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(300):
        shift = rng.normal(scale=1.5)
        groups = [(rng.normal(size=n) + shift, rng.normal(size=n)) for _ in range(tasks)]
        u_sum, p = stats.stratified_rank_test(groups)
        decided = d is not None and abs(u_sum - tasks * n * n / 2) >= d - 1e-9
        assert decided == (p <= 0.05), (u_sum, p, d)
        seen.add(decided)
    assert seen == {True, False}  # both sides of the rule were exercised


def test_power_is_the_fraction_a_loop_over_rank_test_decides():
    """The vectorised power equals a slow loop calling stats.rank_test on every simulated data set (the same draws)."""
    x, y = np.array([0.52, 0.46, 0.45, 0.44, 0.42]), np.array([0.54, 0.43, 0.46, 0.47, 0.50])
    models = power._env_models(x[:, None], y[:, None])
    delta = power.shift_for(models, 0.25)
    assert math.isclose(power._model_p(models, delta), 0.25, abs_tol=1e-9)
    draws = power._draws(models, 12, 200, seed=3)
    for n in (4, 7, 12):
        loop = np.mean([stats.rank_test(dx[i, :n] + delta * models[0][4], dy[i, :n])[1] <= 0.05 for dx, dy in draws for i in range(200)])
        assert power.power_at(models, delta, n, alpha=0.05, draws=draws) == pytest.approx(loop, abs=1e-12)


def test_runs_needed_agrees_with_noethers_formula():
    """Noether (1987): n per side = (z_{a/2} + z_b)^2 / (6 (P - 1/2)^2) for the two-sided rank test, a large-sample formula;
    the exact simulation must land near it for moderate effects, and never needs fewer than 4 a side (4 v 4 is the fewest at
    which the exact test can reach p <= 0.05)."""
    rng = np.random.default_rng(5)
    x, y = rng.normal(size=8), rng.normal(size=8)
    z = scipy.stats.norm.ppf(0.975) + scipy.stats.norm.ppf(0.8)
    for p in (0.25, 0.3, 0.7):
        noether = z * z / (6 * (p - 0.5) ** 2)
        assert abs(power.runs_needed(x, y, p, sims=1000) - noether) <= 0.2 * noether + 2, p
    assert power.runs_needed(x, y, 0.0, sims=500) == 4
    assert power.runs_needed(x, y, 0.5, sims=500, max_runs=40) is None  # no effect: power stays near alpha


def test_the_report_line_names_each_effect_and_refuses_bad_scores():
    x, y = np.array([0.52, 0.46, 0.45, 0.44, 0.42]), np.array([0.54, 0.43, 0.46, 0.47, 0.50])
    line = power.runs_needed_line(x, y, 0.28, (0.0, 0.64), sims=500, max_runs=30)
    assert line.startswith("what it would take: ") and "observed 0.28" in line and "low end 0.00" in line and "more than 30" in line
    with pytest.raises(ValueError, match="finite"):
        power.runs_needed([1.0, float("nan")], [0.0, 1.0])
