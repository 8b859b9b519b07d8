"""harness/report/stats.py: rliable's definitions (Agarwal et al. 2021), checked by hand computations.

`nox -s crosscheck` compares the same functions with rliable 1.2.0 itself; these tests need neither rliable nor its pins.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import scipy.stats

from harness.report import exact_tests, stats
from harness.report.stats import (
    aggregate_iqm,
    aggregate_mean,
    aggregate_median,
    aggregate_metrics,
    aggregate_optimality_gap,
    average_score_distribution,
    fisher_verdict,
    gain_difference_ci,
    holm,
    iqm,
    kaplan_meier,
    km_median,
    normalize_scores,
    pairwise_probability_of_improvement,
    performance_profile,
    probability_of_improvement,
    probability_of_improvement_ci,
    rank_test,
    rank_test_tasks,
    score_distribution,
    smallest_decisive_count,
    stratified_bootstrap,
    stratified_rank_test,
    wilson_interval,
)


def hand_iqm(values) -> float:
    """Sort, drop floor(n/4) from each end, average the rest."""
    x = sorted(float(v) for v in np.asarray(values).reshape(-1))
    k = len(x) // 4
    kept = x[k:len(x) - k]
    return sum(kept) / len(kept)


def pairs_poi(x, y) -> float:
    """P(X > Y) by an explicit double loop over all pairs of runs, per task, a tie counting 1/2; averaged over tasks."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    per_task = []
    for t in range(x.shape[1]):
        wins = 0.0
        for a in x[:, t]:
            for b in y[:, t]:
                wins += 1.0 if a > b else 0.5 if a == b else 0.0
        per_task.append(wins / (x.shape[0] * y.shape[0]))
    return sum(per_task) / len(per_task)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 21, 30, 101])
def test_iqm_is_the_25_percent_trimmed_mean_for_any_n(n):
    x = np.random.default_rng(n).normal(size=n) ** 3  # skewed, so a wrong trim shows
    assert iqm(x) == pytest.approx(hand_iqm(x), rel=1e-12, abs=1e-15)
    assert iqm(x) == pytest.approx(scipy.stats.trim_mean(x, 0.25), rel=1e-12, abs=1e-15)


def test_iqm_hand_examples_with_n_not_divisible_by_4():
    assert iqm([1, 2, 3, 4, 100]) == 3.0  # n=5: drop one each end, mean of 2, 3, 4
    assert iqm([1000, 1, 2, 3, 4, 5, 6]) == 4.0  # n=7: drop 1 and 1000
    assert iqm([-50, 1, 2, 3, 4, 5, 6, 7, 8, 9, 90]) == 5.0  # n=11: drop two each end, mean of 2..8
    assert iqm([1, 2, 3, 100]) == 2.5 and iqm([5]) == 5.0 and np.isnan(iqm([]))


def test_aggregate_iqm_pools_all_runs_and_tasks():
    x = np.array([[0.0, 10.0, 20.0], [1.0, 11.0, 21.0], [2.0, 12.0, 22.0], [3.0, 13.0, 23.0], [50.0, 14.0, 100.0]])  # 5 runs x 3 tasks
    assert aggregate_iqm(x) == pytest.approx(hand_iqm(x), rel=1e-12) == pytest.approx(126 / 9)  # 3, 10..14, 20..22
    assert aggregate_iqm(x) == pytest.approx(scipy.stats.trim_mean(x, 0.25, axis=None), rel=1e-12)
    assert aggregate_iqm(x) != pytest.approx(np.mean([hand_iqm(x[:, t]) for t in range(3)]))  # not a mean of per-task IQMs


def test_mean_median_and_optimality_gap_by_hand():
    x = np.array([[0.2, 1.0, 1.4, 0.0], [0.4, 0.6, 1.6, 0.2]])  # 2 runs x 4 tasks; task means 0.3, 0.8, 1.5, 0.1
    assert aggregate_mean(x) == pytest.approx((0.3 + 0.8 + 1.5 + 0.1) / 4)
    assert aggregate_median(x) == pytest.approx((0.3 + 0.8) / 2)  # even number of tasks: mean of the middle two task means
    assert np.median(x) == pytest.approx(0.5)  # (not the median of all scores)
    odd = np.array([[0.35, 0.0, 1.0], [0.35, 0.6, 1.0], [0.2, 0.6, 1.0]])  # task means 0.3, 0.4, 1; all scores' median 0.6
    assert aggregate_median(odd) == pytest.approx(0.4)
    # scores above gamma count as gamma: 1 - mean(0.2, 1, 1, 0, 0.4, 0.6, 1, 0.2)
    assert aggregate_optimality_gap(x) == pytest.approx(1 - (0.2 + 1 + 1 + 0 + 0.4 + 0.6 + 1 + 0.2) / 8)
    assert aggregate_optimality_gap(x, gamma=2.0) == pytest.approx(2 - x.mean())


def test_probability_of_improvement_hand_example_with_ties():
    # one task: X = {2, 3}, Y = {1, 2, 4}: 2 beats 1, ties 2 (1/2), loses to 4; 3 beats 1 and 2 -> (1.5 + 2) / 6
    assert probability_of_improvement([[2], [3]], [[1], [2], [4]]) == pytest.approx(3.5 / 6)


def test_probability_of_improvement_equals_the_double_loop_over_pairs_with_ties():
    rng = np.random.default_rng(3)
    x = rng.integers(0, 4, (7, 3)).astype(float)  # few distinct values: many ties, within X, within Y and between them
    y = rng.integers(0, 4, (5, 3)).astype(float)
    assert (x[:, :, None] == y.T[None]).any()  # the data does have ties across X and Y
    assert probability_of_improvement(x, y) == pytest.approx(pairs_poi(x, y), rel=1e-12)
    assert probability_of_improvement(y, x) == pytest.approx(pairs_poi(y, x), rel=1e-12)
    assert probability_of_improvement(x, x) == 0.5


def test_probability_of_improvement_is_complementary():
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(6, 3)), rng.normal(0.3, 1.0, size=(9, 3))  # continuous: no ties
    assert len(np.unique(np.concatenate([x.ravel(), y.ravel()]))) == x.size + y.size
    p = probability_of_improvement(x, y)
    assert 0 < p < 1 and p != pytest.approx(0.5)
    assert p + probability_of_improvement(y, x) == pytest.approx(1.0, abs=1e-12)
    xt, yt = np.round(x), np.round(y)  # with ties it still holds (a tie counts 1/2 each way)
    assert probability_of_improvement(xt, yt) + probability_of_improvement(yt, xt) == pytest.approx(1.0, abs=1e-12)


def test_intervals_contain_the_point_estimate_and_narrow_with_more_runs():
    rng = np.random.default_rng(5)
    level = np.array([0.2, 0.6, 1.0])
    few, many = rng.normal(level, 0.3, (5, 3)), rng.normal(level, 0.3, (80, 3))
    res = aggregate_metrics({"few": few, "many": many}, reps=2000, seed=1)
    for m in stats.METRICS:
        for name in ("few", "many"):
            iv = res[name][m]
            assert iv.low < iv.point < iv.high, (m, name, iv)
        w_few, w_many = res["few"][m].high - res["few"][m].low, res["many"][m].high - res["many"][m].low
        assert w_many < 0.6 * w_few, (m, w_few, w_many)  # 16x the runs: about 1/4 the width
    other = rng.normal(level + 0.2, 0.3, (5, 3))
    narrow = probability_of_improvement_ci(rng.normal(level + 0.2, 0.3, (80, 3)), many, reps=2000)
    wide = probability_of_improvement_ci(other, few, reps=2000)
    for iv in (narrow, wide):
        assert iv.low < iv.point < iv.high
    assert narrow.high - narrow.low < 0.6 * (wide.high - wide.low)


def test_interval_is_the_percentile_interval_of_the_stratified_bootstrap():
    x = np.random.default_rng(6).normal(size=(6, 2))
    got = aggregate_metrics({"a": x}, reps=3000, seed=np.random.default_rng(11))["a"]["mean"]
    means = stratified_bootstrap(x, 3000, np.random.default_rng(11)).mean(axis=(1, 2))
    assert (got.low, got.high) == pytest.approx(tuple(np.percentile(means, [2.5, 97.5])), abs=1e-12)
    lo90, hi90 = np.percentile(means, [5, 95])
    got90 = aggregate_metrics({"a": x}, reps=3000, seed=np.random.default_rng(11), level=0.9)["a"]["mean"]
    assert (got90.low, got90.high) == pytest.approx((lo90, hi90), abs=1e-12)
    basic = aggregate_metrics({"a": x}, reps=3000, seed=np.random.default_rng(11), method="basic")["a"]["mean"]
    assert (basic.low, basic.high) == pytest.approx((2 * got.point - got.high, 2 * got.point - got.low), abs=1e-12)


def test_bootstrap_samples_never_mix_runs_across_tasks():
    runs, tasks = 6, 4
    x = 1000.0 * np.arange(tasks)[None, :] + np.arange(runs)[:, None]  # entry (r, t) = 1000 t + r: the task is readable
    s = stratified_bootstrap(x, 500, np.random.default_rng(0))
    assert s.shape == (500, runs, tasks)
    assert np.array_equal(s // 1000, np.broadcast_to(np.arange(tasks), s.shape))  # column t holds only task t's runs
    run_of = s % 1000
    assert set(np.unique(run_of)) == set(range(runs))  # every run is drawn ...
    assert any(len(np.unique(sample[:, 0])) < runs for sample in run_of)  # ... with replacement
    assert not np.array_equal(run_of[:, :, 0], run_of[:, :, 1])  # tasks are resampled independently of each other


def test_stratified_intervals_collapse_when_each_task_is_constant():
    """Every run of a task has the same score, tasks differ: stratified samples all equal the data, so every interval is a
    point; a bootstrap that mixed runs across tasks would give wide intervals."""
    x = np.tile([0.0, 0.5, 2.0], (7, 1))
    y = np.tile([0.1, 0.4, 3.0], (5, 1))
    res = aggregate_metrics({"x": x}, reps=500, seed=0)["x"]
    for m in stats.METRICS:
        assert res[m].low == pytest.approx(res[m].point, abs=1e-12) and res[m].high == pytest.approx(res[m].point, abs=1e-12), m
    poi = probability_of_improvement_ci(x, y, reps=500, seed=0)
    assert poi.point == pytest.approx(1 / 3) and poi.low == pytest.approx(1 / 3) and poi.high == pytest.approx(1 / 3)  # 0, 1, 0
    prof = performance_profile({"x": x}, [0.25, 1.0], reps=500)["x"]
    assert np.allclose(prof.low, prof.values) and np.allclose(prof.high, prof.values)


def test_same_seed_same_intervals_and_another_seed_other_intervals():
    rng = np.random.default_rng(7)
    d = {"a": rng.normal(size=(5, 3)), "b": rng.normal(size=(8, 3))}
    one, two, other = (aggregate_metrics(d, reps=500, seed=s) for s in (3, 3, 4))
    assert one == two and one != other
    p1, p2 = (pairwise_probability_of_improvement(d, reps=500, seed=3) for _ in range(2))
    assert p1 == p2 and list(p1) == [("a", "b")]
    f1, f2 = (performance_profile(d, [0.0, 0.5], reps=500, seed=3)["b"] for _ in range(2))
    assert np.array_equal(f1.low, f2.low) and np.array_equal(f1.high, f2.high)
    # with an integer seed an algorithm's interval does not depend on the other entries of the dict
    assert aggregate_metrics({"b": d["b"]}, reps=500, seed=3)["b"] == one["b"]


def test_performance_profile_is_one_below_the_minimum_and_zero_above_the_maximum():
    x = np.random.default_rng(8).normal(size=(6, 3))
    lo, hi = x.min(), x.max()
    taus = [lo - 1.0, lo - 1e-9, lo, np.median(x), hi, hi + 1.0]
    p = performance_profile({"x": x}, taus, reps=500)["x"]
    assert np.array_equal(p.taus, taus)
    assert p.values[0] == 1 and p.values[1] == 1 and p.low[0] == 1 and p.high[0] == 1
    assert p.values[2] == pytest.approx(17 / 18)  # strictly greater: the minimum itself is not above tau = min
    assert p.values[3] == pytest.approx(0.5)
    assert p.values[4] == 0 and p.values[5] == 0 and p.low[5] == 0 and p.high[5] == 0
    assert np.all(p.low <= p.values) and np.all(p.values <= p.high)
    assert np.array_equal(score_distribution(x, taus), p.values)


def test_average_score_distribution_counts_tasks_by_their_mean():
    x = np.array([[0.0, 1.0, 2.0], [1.0, 1.0, 4.0]])  # task means 0.5, 1, 3
    assert average_score_distribution(x, [0.4, 0.5, 1.0, 2.9, 3.0]).tolist() == pytest.approx([1, 2 / 3, 1 / 3, 1 / 3, 0])
    p = performance_profile({"x": x}, [0.4, 1.0], use_score_distribution=False, reps=200)["x"]
    assert p.values.tolist() == pytest.approx([1, 1 / 3])


def test_normalize_scores_per_task():
    raw = np.array([[10.0, -100.0], [20.0, 0.0], [0.0, 100.0]])
    low, high = [0.0, -100.0], [20.0, 100.0]  # e.g. the step-0 return and a reference return, per task
    assert normalize_scores(raw, low, high).tolist() == [[0.5, 0.0], [1.0, 0.5], [0.0, 1.0]]
    d = normalize_scores({"a": raw, "b": raw[:1]}, low, high)
    assert d["b"].tolist() == [[0.5, 0.0]] and d["a"].shape == raw.shape
    assert normalize_scores(raw, [0.0, 0.0], [10.0, 10.0])[2, 1] == 10.0  # not clipped
    with pytest.raises(ValueError, match="high == low"):
        normalize_scores(raw, [0.0, 5.0], [1.0, 5.0])
    with pytest.raises(ValueError, match="per task"):
        normalize_scores(raw, [0.0, 0.0, 0.0], [1.0, 1.0, 1.0])


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="finite"):
        aggregate_metrics({"a": np.array([[0.0, np.nan]])})
    with pytest.raises(ValueError, match="same tasks"):
        aggregate_metrics({"a": np.zeros((3, 2)), "b": np.zeros((3, 3))})
    with pytest.raises(ValueError, match="tasks"):
        probability_of_improvement(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="method"):
        aggregate_metrics({"a": np.zeros((3, 2))}, method="bca")


# --- exact rank tests -----------------------------------------------------------------------------------------------------

def brute_force_p(groups) -> tuple[float, float]:
    """(U_sum, two-sided p) by listing every relabelling within every stratum (itertools), U counted pair by pair (a tie 1/2)
    and p = the fraction of relabellings with |U_sum - E| >= |observed - E|: the definition, with nothing shared with stats.py."""
    def u(x, y):
        return sum(1.0 if a > b else 0.5 if a == b else 0.0 for a in x for b in y)

    per_stratum = []
    for x, y in groups:
        pooled, m = list(x) + list(y), len(x)
        us = []
        for chosen in itertools.combinations(range(len(pooled)), m):
            rest = [pooled[i] for i in range(len(pooled)) if i not in chosen]
            us.append(u([pooled[i] for i in chosen], rest))
        per_stratum.append(us)
    observed = sum(u(x, y) for x, y in groups)
    centre = sum(len(x) * len(y) / 2 for x, y in groups)
    total = extreme = 0
    for combo in itertools.product(*per_stratum):
        total += 1
        extreme += abs(sum(combo) - centre) >= abs(observed - centre) - 1e-9
    return observed, extreme / total


@pytest.mark.parametrize("m,n", [(1, 1), (2, 3), (3, 3), (4, 6), (5, 5), (7, 2), (8, 8), (10, 10)])
def test_rank_test_without_ties_is_scipys_exact_mann_whitney_and_the_counting_one(m, n):
    rng = np.random.default_rng(100 * m + n)
    for shift in (0.0, 0.7, -1.5):
        x, y = rng.normal(shift, 1.0, m), rng.normal(0.0, 1.0, n)
        ref = scipy.stats.mannwhitneyu(x, y, alternative="two-sided", method="exact")
        u, p = rank_test(x, y)
        assert (u, p) == (ref.statistic, ref.pvalue)
        u1, p1 = stratified_rank_test([(x, y)])  # the counted distribution, one stratum
        assert u1 == u and p1 == pytest.approx(p, rel=1e-12)
        assert u == pytest.approx(m * n * probability_of_improvement(x, y))
        if m + n <= 10:
            assert (u1, p1) == pytest.approx(brute_force_p([(x, y)]), rel=1e-12)


def test_rank_test_hand_values():
    # 5 v 5, every x above every y: U = 25, and only the two most extreme of C(10, 5) = 252 relabellings are as extreme
    assert rank_test([6, 7, 8, 9, 10], [1, 2, 3, 4, 5]) == (25.0, pytest.approx(2 / 252))
    # at 5 v 5 the relabellings give U = 0, 1, 2, ... in 1, 1, 2, 3, 5, 7, 9, 11, 14 ways (partitions of U into at most 5
    # parts of at most 5); U = 17 (1 + 2 + 4 + 5 + 5 pairs won) is as far from 12.5 as U = 8: p = 2 (1 + ... + 14) / 252
    u, p = rank_test([2, 4, 7, 9, 10], [1, 3, 5, 6, 8])
    assert u == 17 and p == pytest.approx(2 * 53 / 252)
    # U = 21, the old bootstrap rule's edge at 5 v 5: p = 2 (1 + 1 + 2 + 3 + 5) / 252 = 0.095, not below 0.05
    assert rank_test([4, 6, 7, 9, 10], [1, 2, 3, 5, 8]) == (21.0, pytest.approx(24 / 252))
    assert rank_test([1, 2], [3, 4])[1] == pytest.approx(2 / 6)  # 2 v 2 can never reach 0.05


@pytest.mark.parametrize("seed", range(6))
def test_rank_test_with_ties_enumerates_every_relabelling(seed):
    rng = np.random.default_rng(seed)
    m, n = int(rng.integers(2, 6)), int(rng.integers(2, 6))
    x, y = rng.integers(0, 3, m).astype(float), rng.integers(0, 4, n).astype(float)
    assert len(np.unique(np.concatenate([x, y]))) < m + n  # ties
    u, p = rank_test(x, y)
    assert (u, p) == pytest.approx(brute_force_p([(x, y)]), rel=1e-12)
    assert stratified_rank_test([(x, y)]) == pytest.approx((u, p), rel=1e-12)


def test_with_ties_scipys_exact_method_would_be_wrong():
    """scipy's method="exact" uses the no-ties distribution (its documentation says so); rank_test does not."""
    # three 0s and five 1s pooled; a relabelling giving x j of the 0s (C(3, j) C(5, 4 - j) ways: 5, 30, 30, 5) has
    # U = 14, 10, 6, 2 for j = 0..3, E = 8: the observed U = 2 (j = 3) and U = 14 (j = 0) are the extremes, p = 10/70
    x, y = [0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0, 1.0]
    u, p = rank_test(x, y)
    assert u == 2.0 and p == pytest.approx(brute_force_p([(x, y)])[1]) == pytest.approx(10 / 70)
    assert scipy.stats.mannwhitneyu(x, y, alternative="two-sided", method="exact").pvalue != pytest.approx(p)


def test_rank_test_past_the_enumeration_limit_counts_the_same_distribution(monkeypatch):
    x, y = [0.0, 1.0, 1.0, 2.0, 3.0], [1.0, 2.0, 2.0, 4.0, 5.0, 5.0, 6.0]
    enumerated = rank_test(x, y)
    monkeypatch.setattr(exact_tests, "EXACT_ENUMERATION_LIMIT", 10)  # where rank_test reads it
    assert rank_test(x, y) == pytest.approx(enumerated, rel=1e-12)
    assert enumerated == pytest.approx(brute_force_p([(x, y)]), rel=1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_stratified_rank_test_equals_brute_force_over_two_strata(seed):
    rng = np.random.default_rng(50 + seed)
    ties = seed % 2 == 1
    draw = (lambda k: rng.integers(0, 3, k).astype(float)) if ties else (lambda k: rng.normal(size=k))
    groups = [(draw(int(rng.integers(1, 4))) + 0.5, draw(int(rng.integers(1, 4)))) for _ in range(2)]
    assert stratified_rank_test(groups) == pytest.approx(brute_force_p(groups), rel=1e-12)


def test_stratified_rank_test_hand_example_and_permutes_within_strata_only():
    # two strata of 2 v 2 with x above y in both: each stratum's U is 0, 1, 2, 2, 3, 4 over its 6 relabellings, so U_sum = 8
    # and only (0, 0) and (4, 4) of the 36 are as far from E = 4: p = 2/36
    groups = [([3.0, 4.0], [1.0, 2.0]), ([30.0, 40.0], [10.0, 20.0])]
    assert stratified_rank_test(groups) == (8.0, pytest.approx(2 / 36))
    # pooled as one stratum the same 8 runs give another p (relabelling across strata): the strata are kept apart
    pooled = rank_test([3.0, 4.0, 30.0, 40.0], [1.0, 2.0, 10.0, 20.0])
    assert pooled[1] != pytest.approx(2 / 36)


def test_rank_test_tasks_picks_one_env_or_strata_and_its_sign_is_that_of_p_minus_half():
    rng = np.random.default_rng(9)
    x, y = rng.normal(0.5, 1.0, (5, 2)), rng.normal(0.0, 1.0, (5, 2))
    assert rank_test_tasks(x[:, :1], y[:, :1]) == rank_test(x[:, 0], y[:, 0])
    assert rank_test_tasks(x, y) == stratified_rank_test([(x[:, 0], y[:, 0]), (x[:, 1], y[:, 1])])
    for _ in range(50):
        a, b = rng.normal(size=(5, 2)), rng.normal(size=(6, 2))
        u_sum = rank_test_tasks(a, b)[0]
        assert np.sign(u_sum - 5 * 6 * 2 / 2) == np.sign(probability_of_improvement(a, b) - 0.5)
    with pytest.raises(ValueError, match="tasks"):
        rank_test_tasks(np.zeros((3, 2)), np.zeros((3, 1)))


def test_rank_tests_refuse_bad_input():
    with pytest.raises(ValueError, match="1-D"):
        rank_test([], [1.0])
    with pytest.raises(ValueError, match="1-D"):
        rank_test(np.zeros((2, 2)), [1.0])
    with pytest.raises(ValueError, match="finite"):
        stratified_rank_test([([1.0, np.nan], [2.0])])
    with pytest.raises(ValueError, match="stratum"):
        stratified_rank_test([])


def holm_by_definition(p: dict) -> dict:
    keys = sorted(p, key=lambda k: p[k])
    k = len(keys)
    return {key: max(min(1.0, (k - j) * p[keys[j]]) for j in range(i + 1)) for i, key in enumerate(keys)}


def test_holm_hand_example():
    # sorted 0.01, 0.03, 0.04, 0.5: 4 x 0.01 = 0.04; 3 x 0.03 = 0.09; 2 x 0.04 = 0.08, raised to 0.09 (monotone); 1 x 0.5
    got = holm({"a": 0.01, "b": 0.04, "c": 0.03, "d": 0.5})
    assert list(got) == ["a", "b", "c", "d"]
    assert got == pytest.approx({"a": 0.04, "b": 0.09, "c": 0.09, "d": 0.5})
    assert holm({"x": 0.3, "y": 0.6}) == {"x": 0.6, "y": 0.6} and holm({"only": 0.04}) == {"only": 0.04} and holm({}) == {}
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        holm({"a": float("nan")})


def test_holm_is_its_definition_and_the_step_down_procedure():
    rng = np.random.default_rng(12)
    for _ in range(200):
        k = int(rng.integers(1, 9))
        p = {f"t{i}": float(v) for i, v in enumerate(rng.uniform(0, 0.3, k) ** rng.uniform(0.5, 3))}
        got = holm(p)
        assert got == pytest.approx(holm_by_definition(p), rel=1e-12)
        assert all(p[key] <= got[key] <= 1.0 for key in p)
        for alpha in (0.01, 0.05, 0.1):  # Holm: reject p_(i) while p_(i) <= alpha / (k - i + 1), stop at the first that is not
            rejected = set()
            for i, key in enumerate(sorted(p, key=lambda q: p[q])):
                if p[key] > alpha / (k - i):
                    break
                rejected.add(key)
            assert rejected == {key for key, v in got.items() if v <= alpha}


# --- counts of seeds and first-success times: scipy against the report's former hand-written versions -----------------------
# The three functions below are harness/report/explore.py's own, as they were before stats.py took them over (frozen here so
# that the comparison still means something once the report calls stats.py).

def explore_wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    if n <= 0:
        return float("nan"), float("nan")
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


def explore_kaplan_meier(times, observed):
    times, observed = np.asarray(times, float), np.asarray(observed, bool)
    steps, reached, survival = [], [], 1.0
    for t in np.unique(times[observed]):
        at_risk = int((times >= t).sum())
        events = int(((times == t) & observed).sum())
        survival *= 1.0 - events / at_risk
        steps.append(float(t))
        reached.append(1.0 - survival)
    return np.array(steps), np.array(reached)


def explore_km_median(times, observed):
    steps, reached = explore_kaplan_meier(times, observed)
    hit = np.nonzero(reached >= 0.5 - 1e-9)[0]
    return float(steps[hit[0]]) if len(hit) else None


def test_wilson_interval_is_the_hand_written_one_for_every_count_up_to_40():
    for n in range(1, 41):
        for k in range(n + 1):
            assert wilson_interval(k, n) == pytest.approx(explore_wilson_interval(k, n), rel=1e-12, abs=1e-15), (k, n)
        assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0
    assert all(np.isnan(wilson_interval(0, 0)))
    lo, hi = wilson_interval(3, 10)
    assert (round(lo, 4), round(hi, 4)) == (0.1078, 0.6032)  # Newcombe (1998), 3 of 10
    with pytest.raises(ValueError, match="0 <= k <= n"):
        wilson_interval(11, 10)


def test_fisher_verdict_and_smallest_decisive_count_by_hand_and_by_table():
    assert fisher_verdict(5, 5, 0, 5)[0] == "supported" and fisher_verdict(5, 5, 0, 5)[1] == pytest.approx(1 / 252)
    assert fisher_verdict(0, 5, 5, 5)[0] == "contradicted" and fisher_verdict(3, 5, 1, 5)[0] == "undecided"
    assert fisher_verdict(2, 0, 1, 5)[0] == "undecided" and all(np.isnan(fisher_verdict(2, 0, 1, 5)[1:]))
    assert smallest_decisive_count(5, 5) == 4 and smallest_decisive_count(2, 2) is None  # 4 v 0 of 5: p = 0.024; 3: 0.083
    for n_a in range(1, 7):
        for n_b in range(1, 7):
            for k_a in range(n_a + 1):
                for k_b in range(n_b + 1):
                    # one-sided Fisher, "A more often": P(at least k_a of the k_a + k_b successes fall to A), hypergeometric
                    more = scipy.stats.hypergeom(n_a + n_b, k_a + k_b, n_a).sf(k_a - 1)
                    less = scipy.stats.hypergeom(n_a + n_b, k_a + k_b, n_a).cdf(k_a)
                    _, p_more, p_less = fisher_verdict(k_a, n_a, k_b, n_b)
                    assert (p_more, p_less) == pytest.approx((more, less), rel=1e-9)
            first = next((k for k in range(1, n_a + 1) if scipy.stats.hypergeom(n_a + n_b, k, n_a).sf(k - 1) < 0.05), None)
            assert smallest_decisive_count(n_a, n_b) == first


def test_kaplan_meier_is_the_hand_written_one_on_random_seeds_with_ties_and_censoring():
    rng = np.random.default_rng(21)
    medians = set()
    for _ in range(400):
        n = int(rng.integers(1, 12))
        times = rng.integers(1, 6, n).astype(float) * 100  # few distinct steps: ties among events and with censoring
        observed = rng.random(n) < rng.uniform(0.2, 1.0)
        times[~observed] = np.where(rng.random((~observed).sum()) < 0.5, 500.0, times[~observed])  # censored at the end or earlier
        steps, surviving = kaplan_meier(times, observed)  # the step function: [0, t_1, ...] and [1, S(t_1), ...]
        ref_steps, ref_reached = explore_kaplan_meier(times, observed)
        assert steps[0] == 0 and surviving[0] == 1 and np.array_equal(steps[1:], ref_steps)
        assert 1 - surviving[1:] == pytest.approx(ref_reached, rel=1e-12, abs=1e-15)
        assert km_median(times, observed) == explore_km_median(times, observed)
        medians.add(km_median(times, observed))
    assert None in medians and len(medians) > 3  # both outcomes are exercised


def test_kaplan_meier_hand_values_and_the_median_at_exactly_one_half():
    steps, surviving = kaplan_meier([100, 200, 200, 300], [True, True, False, False])
    assert steps.tolist() == [0, 100, 200] and 1 - surviving == pytest.approx([0, 0.25, 0.5])  # 1 - (3/4)(2/3); none at 300
    # 1 - (8/10)(6/8)(5/6) = 0.5 exactly, 0.4999... in floating point: half the seeds have reached the goal by step 3
    times, observed = [1, 1, 2, 2, 3, 100, 100, 100, 100, 100], [True] * 5 + [False] * 5
    assert km_median(times, observed) == 3 == explore_km_median(times, observed)
    assert km_median([100, 300, 300], [True, False, False]) is None
    assert [a.tolist() for a in kaplan_meier([100, 300], [False, False])] == [[0.0], [1.0]] and km_median([100], [False]) is None
    with pytest.raises(ValueError, match="2 times but 1 event flags"):
        kaplan_meier([1, 2], [True])


def evidence_gain_difference_before(mats, reps):
    """harness/report/evidence.py's gain_difference as it was (one Python-level bootstrap sample at a time), frozen here."""
    rng = np.random.default_rng(0)

    def stat(ms):
        a, b, c, d = (aggregate_iqm(m) for m in ms)
        return (a - b) - (c - d)

    boot = [stat([stratified_bootstrap(m, 1, rng)[0] for m in mats]) for _ in range(reps)]
    lo, hi = np.quantile(boot, [0.025, 0.975])
    return float(stat(mats)), float(lo), float(hi)


def test_gain_difference_ci_is_the_former_evidence_computation_number_for_number():
    rng = np.random.default_rng(31)
    for case in range(4):
        tasks = 1 + case % 2
        mats = [rng.normal(rng.uniform(-1, 1), 1.0, (int(rng.integers(5, 11)), tasks)) for _ in range(4)]
        reps = 2000 if case == 0 else 200
        iv = gain_difference_ci(*mats, reps=reps)
        assert (iv.point, iv.low, iv.high) == evidence_gain_difference_before(mats, reps)
        assert iv.low < iv.point < iv.high
    assert gain_difference_ci(*mats, reps=300, seed=1) != gain_difference_ci(*mats, reps=300, seed=0)
    with pytest.raises(ValueError, match="same tasks"):
        gain_difference_ci(np.zeros((5, 1)), np.zeros((5, 2)), np.zeros((5, 1)), np.zeros((5, 1)))
