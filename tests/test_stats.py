"""harness/report/stats.py: rliable's definitions (Agarwal et al. 2021), checked by hand computations.

`nox -s crosscheck` compares the same functions with rliable 1.2.0 itself; these tests need neither rliable nor its pins.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from harness.report import stats
from harness.report.stats import (
    aggregate_iqm,
    aggregate_mean,
    aggregate_median,
    aggregate_metrics,
    aggregate_optimality_gap,
    average_score_distribution,
    iqm,
    normalize_scores,
    pairwise_probability_of_improvement,
    performance_profile,
    probability_of_improvement,
    probability_of_improvement_ci,
    score_distribution,
    stratified_bootstrap,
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
