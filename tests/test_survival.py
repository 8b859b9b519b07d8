"""harness.report.survival against slow code written straight from each definition, brute force, scipy or simulation."""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
import scipy.optimize
import scipy.stats

from harness.report import stats, survival

# ---- slow references, each written directly from its definition ---------------------------------------------------------


def slow_solve_episode(successes, budget, fraction, after=0):
    """Walk the episodes one by one, in exact rational arithmetic (the fraction as the decimal it was written as); the
    episodes 1..after are counted but not checked."""
    hits, found, limit = set(successes), 0, Fraction(str(fraction))
    for e in range(1, budget + 1):
        found += e in hits
        if e > after and Fraction(found, e) > limit:
            return e
    return None


def slow_risk_set(times, events, group, tj):
    """At event time tj: runs at risk (time >= tj), those of a, runs solved at tj, those of a."""
    at_risk = [i for i, t in enumerate(times) if t >= tj]
    solved = [i for i in at_risk if times[i] == tj and events[i]]
    return len(at_risk), sum(group[i] for i in at_risk), len(solved), sum(group[i] for i in solved)


def slow_logrank(times, events, group):
    """(O_a - E_a, hypergeometric variance), risk set by risk set, with Python loops."""
    stat = var = 0.0
    for tj in sorted({t for t, e in zip(times, events) if e}):
        n, n_a, d, d_a = slow_risk_set(times, events, group, tj)
        stat += d_a - n_a * d / n
        var += n_a * (n - n_a) * d * (n - d) / (n * n * (n - 1)) if n > 1 else 0.0
    return stat, var


def random_runs(rng, n, budget=30, solve_rate=0.6):
    """n runs: solved at a random episode (many ties) or censored, at the budget or (sometimes) earlier."""
    times = rng.integers(1, budget + 1, n).astype(float)
    events = rng.random(n) < solve_rate
    times[~events & (rng.random(n) < 0.7)] = budget
    return times, events


# ---- 1, 2: one run ---------------------------------------------------------------------------------------------------------


def test_solve_episode_matches_an_episode_by_episode_walk():
    rng = np.random.default_rng(1)
    for trial in range(400):
        budget = int(rng.integers(1, 120))
        rate = rng.choice([0.02, 0.08, 0.12, 0.3, 0.7])
        successes = list(np.nonzero(rng.random(budget + 20) < rate)[0] + 1)
        fraction = float(rng.choice([0.0, 0.1, 0.25, 0.5]))
        assert survival.solve_episode(successes, budget, fraction) == slow_solve_episode(successes, budget, fraction), (trial, successes)


def test_solve_episode_ties_with_the_fraction_do_not_solve():
    # the rule is strict: one success in 10 episodes is exactly a tenth, not more
    for successes, budget in [([10], 50), ([10, 20, 30], 30), ([1], 1), ([9], 9), ([5, 10, 20, 40], 40), ([], 10)]:
        assert survival.solve_episode(successes, budget) == slow_solve_episode(successes, budget, 0.1), successes


def test_solve_episode_at_a_budget_of_100000_agrees_with_the_walk():
    rng = np.random.default_rng(2)
    budget = 100_000
    successes = list(np.nonzero(rng.random(budget) < 0.095)[0] + 1)
    got = survival.solve_episode(successes, budget)
    assert got == slow_solve_episode(successes, budget, 0.1)


def test_solve_episode_rejects_unsorted_or_zero_based_input():
    for bad in ([3, 2], [0, 4], [2, 2]):
        with pytest.raises(ValueError):
            survival.solve_episode(bad, 10)


def test_first_success_episode():
    assert survival.first_success_episode([]) is None
    rng = np.random.default_rng(3)
    for _ in range(50):
        successes = sorted(set(rng.integers(1, 1000, rng.integers(1, 20)).tolist()))
        assert survival.first_success_episode(successes) == min(successes)


# ---- 3: Kaplan-Meier ----------------------------------------------------------------------------------------------------


def test_kaplan_meier_matches_scipy_ecdf():
    rng = np.random.default_rng(4)
    for _ in range(60):
        times, events = random_runs(rng, int(rng.integers(2, 25)))
        if not events.any():
            continue
        t, s = stats.kaplan_meier(times, events)
        assert t[0] == 0 and s[0] == 1 and np.all(np.diff(t) > 0)
        assert set(t[1:]) == set(times[events])
        sf = scipy.stats.ecdf(scipy.stats.CensoredData(uncensored=times[events], right=times[~events])).sf
        np.testing.assert_allclose(s, sf.evaluate(t), rtol=0, atol=1e-12)
        between = np.concatenate([t[:-1] + 0.5, [t[-1] + 0.5]])  # the step function holds its value until the next event
        np.testing.assert_allclose(s, sf.evaluate(between), rtol=0, atol=1e-12)


def test_kaplan_meier_with_no_solved_run_stays_at_one():
    t, s = stats.kaplan_meier([50, 50, 50], [False, False, False])
    assert t.tolist() == [0.0] and s.tolist() == [1.0]


# ---- 4: log-rank --------------------------------------------------------------------------------------------------------


def test_logrank_statistic_and_variance_match_the_risk_set_loop():
    rng = np.random.default_rng(5)
    for _ in range(100):
        n = int(rng.integers(2, 30))
        times, events = random_runs(rng, n)
        group = rng.random(n) < 0.5
        stat, var = slow_logrank(times.tolist(), events.tolist(), group.tolist())
        assert survival.logrank_statistic(times, events, group) == pytest.approx(stat, abs=1e-10)
        assert survival.logrank_variance(times, events, group) == pytest.approx(var, abs=1e-10)
        assert float(survival.logrank_scores(times, events)[group].sum()) == pytest.approx(stat, abs=1e-10)


@pytest.mark.parametrize("alternative", survival.ALTERNATIVES)
def test_exact_permutation_p_matches_brute_force_over_all_relabellings(alternative):
    rng = np.random.default_rng(6)
    for _ in range(15):
        ta, ea = random_runs(rng, 4, budget=8)
        tb, eb = random_runs(rng, 4, budget=8)
        times, events = np.concatenate([ta, tb]), np.concatenate([ea, eb])
        observed = slow_logrank(times.tolist(), events.tolist(), [True] * 4 + [False] * 4)[0]
        extreme = 0
        for chosen in itertools.combinations(range(8), 4):
            stat = slow_logrank(times.tolist(), events.tolist(), [i in chosen for i in range(8)])[0]
            extreme += {"greater": stat >= observed - 1e-9, "less": stat <= observed + 1e-9,
                        "two-sided": abs(stat) >= abs(observed) - 1e-9}[alternative]
        res = survival.logrank_test(ta, ea, tb, eb, alternative=alternative)
        expected_p = 1.0 if not events.any() else extreme / math.comb(8, 4)
        assert res["p"] == pytest.approx(expected_p, abs=1e-12)
        assert res["statistic"] == pytest.approx(observed, abs=1e-10)
        assert (res["n_a"], res["n_b"]) == (4, 4)


def test_z_matches_scipy_logrank_in_size_and_sign():
    rng = np.random.default_rng(7)
    for _ in range(40):
        ta, ea = random_runs(rng, 8)
        tb, eb = random_runs(rng, 8, solve_rate=0.4)
        res = survival.logrank_test(ta, ea, tb, eb, alternative="two-sided")
        if not res["variance"] > 0:
            continue
        ref = scipy.stats.logrank(scipy.stats.CensoredData.right_censored(ta, ~ea), scipy.stats.CensoredData.right_censored(tb, ~eb))
        assert res["z"] ** 2 == pytest.approx(ref.statistic**2, abs=1e-9)
        assert res["z"] == pytest.approx(ref.statistic, abs=1e-9)  # scipy's statistic is the signed (O_a - E_a) / sqrt(V)
        assert ref.pvalue == pytest.approx(scipy.stats.chi2.sf(res["z"] ** 2, 1), rel=1e-9)
        assert abs(res["p"] - ref.pvalue) < 0.15  # the permutation p and the asymptotic one tell the same story at 8 v 8


def test_greater_means_a_solves_sooner_like_scipy():
    ta, ea = np.array([3, 4, 5, 6, 8, 9, 10, 12.0]), np.ones(8, bool)
    tb, eb = np.array([20, 25, 30, 30, 30, 30, 30, 30.0]), np.array([True, True] + [False] * 6)
    sooner = survival.logrank_test(ta, ea, tb, eb, alternative="greater")
    later = survival.logrank_test(ta, ea, tb, eb, alternative="less")
    assert sooner["statistic"] > 0 and sooner["p"] < 0.01 < 0.99 < later["p"]
    ref = scipy.stats.logrank(scipy.stats.CensoredData.right_censored(ta, ~ea), scipy.stats.CensoredData.right_censored(tb, ~eb),
                              alternative="greater")
    assert ref.pvalue < 0.01


def test_swapping_the_groups_swaps_greater_and_less():
    rng = np.random.default_rng(8)
    for _ in range(10):
        ta, ea = random_runs(rng, 6)
        tb, eb = random_runs(rng, 5)
        ab = {alt: survival.logrank_test(ta, ea, tb, eb, alternative=alt) for alt in survival.ALTERNATIVES}
        ba = {alt: survival.logrank_test(tb, eb, ta, ea, alternative=alt) for alt in survival.ALTERNATIVES}
        assert ab["greater"]["statistic"] == pytest.approx(-ba["greater"]["statistic"], abs=1e-10)
        assert ab["greater"]["p"] == pytest.approx(ba["less"]["p"], abs=1e-12)
        assert ab["less"]["p"] == pytest.approx(ba["greater"]["p"], abs=1e-12)
        assert ab["two-sided"]["p"] == pytest.approx(ba["two-sided"]["p"], abs=1e-12)


def test_10_v_10_is_exact_and_monte_carlo_agrees_with_it():
    rng = np.random.default_rng(9)
    ta, ea = random_runs(rng, 10, solve_rate=0.7)
    tb, eb = random_runs(rng, 10, solve_rate=0.4)
    exact = survival.logrank_test(ta, ea, tb, eb)  # 184,756 relabellings
    assert exact["method"] == "exact permutation"
    mc = survival.logrank_test(ta, ea, tb, eb, exact_limit=0, draws=50_000, seed=3)
    assert mc["method"] == "Monte Carlo permutation (50000 draws, seed 3)"
    se = math.sqrt(exact["p"] * (1 - exact["p"]) / 50_000)
    assert abs(mc["p"] - exact["p"]) < 4 * se + 1 / 50_000
    assert survival.logrank_test(ta, ea, tb, eb, exact_limit=0, draws=50_000, seed=3)["p"] == mc["p"]  # seeded: reproducible


def test_20_v_20_uses_monte_carlo():
    rng = np.random.default_rng(10)
    ta, ea = random_runs(rng, 20)
    tb, eb = random_runs(rng, 20)
    res = survival.logrank_test(ta, ea, tb, eb, draws=20_000)
    assert res["method"] == "Monte Carlo permutation (20000 draws, seed 0)"
    assert 1 / 20_001 <= res["p"] <= 1


def test_monte_carlo_counts_the_observed_labelling_in():
    # a's 11 runs all solved before any of b's: the observed labelling is the one most extreme of C(22, 11) = 705,432
    ta, ea = np.arange(1, 12, dtype=float), np.ones(11, bool)
    tb, eb = np.full(11, 100.0), np.zeros(11, bool)
    assert survival.logrank_test(ta, ea, tb, eb, draws=2000)["p"] == pytest.approx(1 / 2001, rel=1e-12)
    assert survival.logrank_test(ta, ea, tb, eb, exact_limit=10**6)["p"] == pytest.approx(1 / math.comb(22, 11), rel=1e-9)


def test_no_solved_run_anywhere_gives_p_one_with_a_note():
    res = survival.logrank_test([100] * 10, [False] * 10, [100] * 10, [False] * 10)
    assert res["p"] == 1.0 and res["statistic"] == 0.0 and res["note"] and math.isnan(res["z"])


def test_one_side_all_censored_at_the_budget():
    # common at large depths: b never solves, a solves in some runs
    ta, ea = np.array([40, 55, 70, 100, 100, 100.0]), np.array([True, True, True, False, False, False])
    tb, eb = np.full(6, 100.0), np.zeros(6, bool)
    res = survival.logrank_test(ta, ea, tb, eb)
    pooled_t, pooled_e = np.concatenate([ta, tb]), np.concatenate([ea, eb])
    stats = [slow_logrank(pooled_t.tolist(), pooled_e.tolist(), [i in c for i in range(12)])[0] for c in itertools.combinations(range(12), 6)]
    assert res["p"] == pytest.approx(np.mean(np.array(stats) >= res["statistic"] - 1e-9), abs=1e-12)
    assert res["note"] is None and res["method"] == "exact permutation"


# ---- 5, 6: Fisher -------------------------------------------------------------------------------------------------------


def hypergeometric_tail(solved_a, n_a, solved_b, n_b):
    """P(a holds >= solved_a of the solved runs), the solved total and the group sizes fixed."""
    k, n = solved_a + solved_b, n_a + n_b
    return sum(math.comb(k, x) * math.comb(n - k, n_a - x) for x in range(solved_a, min(k, n_a) + 1)) / math.comb(n, n_a)


def test_fisher_one_sided_matches_the_hypergeometric_tail():
    for n_a, n_b in [(10, 10), (5, 8), (3, 1)]:
        for xa, xb in itertools.product(range(n_a + 1), range(n_b + 1)):
            assert stats.fisher_one_sided(xa, n_a, xb, n_b) == pytest.approx(hypergeometric_tail(xa, n_a, xb, n_b), rel=1e-9, abs=1e-15)


def test_fisher_at_10_v_10_against_none_needs_4_solved_runs():
    significant = [x for x in range(11) if stats.fisher_one_sided(x, 10, 0, 10) < 0.05]
    assert min(significant) == 4


def slow_power(n_a, n_b, p_a, p_b, alpha):
    binom = lambda x, n, p: math.comb(n, x) * p**x * (1 - p) ** (n - x)
    return sum(binom(xa, n_a, p_a) * binom(xb, n_b, p_b) for xa in range(n_a + 1) for xb in range(n_b + 1)
               if hypergeometric_tail(xa, n_a, xb, n_b) <= alpha)


def test_fisher_power_matches_the_outcome_sum_and_grows_with_p_a():
    for n_a, n_b, p_b in [(10, 10, 0.0), (10, 10, 0.2), (6, 9, 0.1)]:
        grid = np.linspace(0, 1, 41)
        powers = [survival.fisher_power(n_a, n_b, p, p_b) for p in grid]
        np.testing.assert_allclose(powers, [slow_power(n_a, n_b, p, p_b, 0.05) for p in grid], atol=1e-12)
        assert np.all(np.diff(powers) >= -1e-12)
    assert survival.fisher_power(10, 10, 1.0, 0.0) == pytest.approx(1.0, abs=1e-12)


def test_detectable_rate():
    # 10 v 10 against none solved: rejected exactly when a solves >= 4, so the rate solves P(Binomial(10, p) >= 4) = 0.8
    root = scipy.optimize.brentq(lambda p: scipy.stats.binom.sf(3, 10, p) - 0.8, 0.01, 0.99)
    got = survival.detectable_rate(10, 10, 0.0)
    assert root <= got <= root + 1.01e-4
    got = survival.detectable_rate(8, 12, 0.1)
    assert survival.fisher_power(8, 12, got, 0.1) >= 0.8 > survival.fisher_power(8, 12, got - 1e-4, 0.1)
    assert survival.detectable_rate(2, 2, 0.0) is None  # 2 of 2 against 0 of 2: p = 1/6, never significant


# ---- 7: a uniformly random agent ----------------------------------------------------------------------------------------


def test_random_agent_find_probability():
    for depth, episodes in [(1, 1), (3, 200), (10, 1000), (20, 10_000)]:
        assert survival.random_agent_find_probability(depth, episodes) == pytest.approx(1 - (1 - 2.0**-depth) ** episodes, rel=1e-9)
    assert survival.random_agent_find_probability(60, 1) == pytest.approx(2.0**-60, rel=1e-12)  # 1 - (1 - p) would be 0 here


def test_random_agent_solve_probability_matches_enumeration_of_every_history():
    for depth, episodes, fraction in [(1, 12, 0.1), (2, 14, 0.1), (3, 13, 0.25), (4, 11, 0.0)]:
        p = 2.0**-depth
        total = 0.0
        for bits in itertools.product([0, 1], repeat=episodes):
            successes = [i + 1 for i, b in enumerate(bits) if b]
            if slow_solve_episode(successes, episodes, fraction) is not None:
                total += p ** len(successes) * (1 - p) ** (episodes - len(successes))
        assert survival.random_agent_solve_probability(depth, episodes, fraction) == pytest.approx(total, abs=1e-12)


def test_solve_episode_checked_after_the_warmup_matches_the_slow_walk():
    rng = np.random.default_rng(5)
    for trial in range(3000):
        budget = int(rng.integers(1, 60))
        after = int(rng.integers(0, budget + 3))
        successes = sorted(int(e) for e in np.nonzero(rng.random(budget) < rng.choice([0.05, 0.2, 0.5]))[0] + 1)
        fraction = float(rng.choice([0.0, 0.1, 0.25]))
        assert survival.solve_episode(successes, budget, fraction, after) == slow_solve_episode(successes, budget, fraction, after), \
            (trial, successes, budget, after)
    # luck in the warm-up: solved at episode 1 by the plain rule; checked after 10 episodes, 1 of 11 is not above 0.1
    assert survival.solve_episode([1], 20, 0.1) == 1 and survival.solve_episode([1], 20, 0.1, after=10) is None
    assert survival.solve_episode([1, 2], 20, 0.1, after=5) == 6  # 2 of 6 > 0.1 at the first checked episode, no success there
    with pytest.raises(ValueError):
        survival.solve_episode([1], 10, 0.1, after=-1)


def test_random_agent_solve_probability_after_the_warmup_matches_enumeration():
    for depth, episodes, fraction, after in [(1, 12, 0.1, 4), (2, 13, 0.1, 6), (3, 12, 0.25, 3), (2, 10, 0.0, 10), (1, 9, 0.2, 12)]:
        p = 2.0**-depth
        total = 0.0
        for bits in itertools.product([0, 1], repeat=episodes):
            successes = [i + 1 for i, b in enumerate(bits) if b]
            if slow_solve_episode(successes, episodes, fraction, after) is not None:
                total += p ** len(successes) * (1 - p) ** (episodes - len(successes))
        assert survival.random_agent_solve_probability(depth, episodes, fraction, after) == pytest.approx(total, abs=1e-12), (depth, after)


def test_random_agent_solve_probability_after_the_warmup_matches_simulated_agents():
    rng = np.random.default_rng(12)
    agents, episodes, after = 20_000, 1000, 100
    found = rng.random((agents, episodes)) < 2.0**-4
    ratio = np.cumsum(found, axis=1) / np.arange(1, episodes + 1)
    solved = (ratio[:, after:] > 0.1).any(axis=1)
    exact = survival.random_agent_solve_probability(4, episodes, 0.1, after)
    assert 0.1 < exact < 0.14  # the simulated 0.12 at depth 4, 100 warm-up episodes of 1,000
    assert abs(solved.mean() - exact) < 4 * math.sqrt(exact * (1 - exact) / agents)


def test_random_agent_solve_probability_matches_simulated_agents():
    rng = np.random.default_rng(11)
    agents, episodes = 20_000, 200
    for depth in (3, 4):
        found = rng.random((agents, episodes)) < 2.0**-depth
        solved = (np.cumsum(found, axis=1) / np.arange(1, episodes + 1) > 0.1).any(axis=1)
        if depth == 3:  # the same verdicts from solve_episode, agent by agent
            verdicts = [survival.solve_episode(np.nonzero(row)[0] + 1, episodes) is not None for row in found]
            assert verdicts == solved.tolist()
        exact = survival.random_agent_solve_probability(depth, episodes)
        assert abs(solved.mean() - exact) < 3 * math.sqrt(exact * (1 - exact) / agents)


def test_random_agent_solve_probability_at_10000_episodes_is_monotone():
    prob = survival.random_agent_solve_probability(5, 10_000)
    # within 9 episodes, solved is found at least once (1 / e > 0.1 for e <= 9); and more episodes can only add solved runs
    early = survival.random_agent_solve_probability(5, 9)
    assert early == pytest.approx(survival.random_agent_find_probability(5, 9), rel=1e-12)
    assert early < survival.random_agent_solve_probability(5, 1000) <= prob < 1


# ---- 8: half-solve depth ------------------------------------------------------------------------------------------------


def test_half_solve_depth_interpolates_between_the_last_depth_at_or_above_and_the_first_below():
    value, kind = survival.half_solve_depth([5, 10, 15, 20], [1.0, 0.7, 0.3, 0.0])
    assert kind == survival.INTERPOLATED
    assert value == pytest.approx(np.interp(0.5, [0.3, 0.7], [15, 10]))  # 12.5
    assert survival.half_solve_depth([5, 10, 15], [0.8, 0.5, 0.2]) == (pytest.approx(10.0), survival.INTERPOLATED)  # 0.5 is not below
    value, _ = survival.half_solve_depth([4, 8, 12, 16], [0.9, 0.4, 0.8, 0.1])  # only the first fall counts
    assert value == pytest.approx(np.interp(0.5, [0.4, 0.9], [8, 4]))


def test_half_solve_depth_edge_cases():
    assert survival.half_solve_depth([5, 10], [0.4, 0.1]) == (5.0, survival.BELOW_AT_SMALLEST)
    assert survival.half_solve_depth([5, 10, 20], [1.0, 0.9, 0.5]) == (None, survival.NOT_BELOW)
    with pytest.raises(ValueError):
        survival.half_solve_depth([10, 5], [0.9, 0.1])


# ---- one owner of each statistic, and the bound of an undecided solve-rate verdict ---------------------------------------
def test_each_count_statistic_has_one_definition_in_the_reports():
    """fisher_one_sided, kaplan_meier, km_median, wilson_interval and difference_interval are defined once (counts.py);
    survival and stats hand on that same function, so the explore and DeepSea reports cannot drift apart."""
    import ast
    from pathlib import Path

    from harness.report import counts

    folder = Path(counts.__file__).parent
    for name in ("fisher_one_sided", "kaplan_meier", "km_median", "wilson_interval", "difference_interval"):
        defined = [p.name for p in sorted(folder.glob("*.py"))
                   if any(isinstance(n, ast.FunctionDef) and n.name == name for n in ast.walk(ast.parse(p.read_text())))]
        assert defined == ["counts.py"], (name, defined)
    assert survival.kaplan_meier is counts.kaplan_meier is stats.kaplan_meier
    assert survival.fisher_one_sided is counts.fisher_one_sided is stats.fisher_one_sided


def test_newcombe_interval_matches_the_published_examples():
    """Newcombe (1998), Table II, method 10 (hybrid score, no continuity correction)."""
    from harness.report.counts import difference_interval

    d, low, high = difference_interval(56, 70, 48, 80)
    assert d == pytest.approx(0.2) and (low, high) == pytest.approx((0.0524, 0.3339), abs=5e-5)
    _, low, high = difference_interval(9, 10, 3, 10)
    assert (low, high) == pytest.approx((0.1705, 0.8090), abs=5e-5)
    _, low, high = difference_interval(0, 10, 0, 20)
    assert (low, high) == pytest.approx((-0.1611, 0.2775), abs=5e-5)
    assert all(math.isnan(x) for x in difference_interval(1, 0, 0, 5))


def test_newcombe_interval_covers_the_true_difference_about_95_percent():
    from harness.report.counts import difference_interval

    rng = np.random.default_rng(21)
    n, pa, pb, draws = 30, 0.5, 0.2, 4000
    ka, kb = rng.binomial(n, pa, draws), rng.binomial(n, pb, draws)
    covered = np.mean([lo <= pa - pb <= hi for lo, hi in (difference_interval(a, n, b, n)[1:] for a, b in zip(ka, kb))])
    assert 0.93 < covered < 0.97


def test_the_bound_of_an_undecided_verdict_says_what_it_rules_out_and_flags_disagreement():
    from harness.report.counts import bound_text, fisher_verdict

    _, p_more, p_less = fisher_verdict(2, 10, 2, 10)
    text = bound_text(2, 10, 2, 10, p_more, p_less)
    assert text.startswith("rules out a difference of solve rates (a - b) below -0.3") and " or above +0.3" in text and "disagree" not in text
    # 5 of 12 against 0 of 8: the interval excludes 0 (low +0.02), while the one-sided Fisher p is 0.051 (they disagree)
    _, p_more, p_less = fisher_verdict(5, 12, 0, 8)
    assert p_more > 0.05 and "disagree" in bound_text(5, 12, 0, 8, p_more, p_less)


def test_ruled_out_leaves_out_a_side_whose_interval_reaches_the_end_of_the_range():
    from harness.report.counts import ruled_out

    assert ruled_out("P(a > b)", 0.0, 0.64, 0.0, 1.0) == "rules out P(a > b) above 0.64"
    assert ruled_out("P(a > b)", 0.2, 0.9, 0.0, 1.0) == "rules out P(a > b) below 0.20 or above 0.90"
    assert ruled_out("d", -1.0, 1.0, -1.0, 1.0, "+.2f") == "rules out no value of d (its interval spans the whole range)"
