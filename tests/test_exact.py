"""Verdicts by exact rank tests (harness/report/evidence.py's `claim_exact`, on stats.py's `rank_test_tasks`): the rule errs as
often as it says, and no bootstrap seed can move it.

Why the rule changed. The reports' rule "the 95% percentile-bootstrap CI of P(X > Y) excludes 0.5" (`evidence.verdict_poi`
on `evidence.poi`) decides, at 5 v 5 runs on one env, about whenever U <= 4 or U >= 21 of the 25 pairs: an exact test at
p <= 24/252 = 0.095, so on identical distributions it calls about 9.5% of comparisons. The exact rule (two-sided p <= 0.05,
direction from P(X > Y)) calls at most 5%: at 5 v 5 exactly 8/252 = 3.2% (U <= 2 or U >= 23).

Monte-Carlo tolerance: a rate estimated from `SIMS` independent experiments has standard error sqrt(r (1 - r) / SIMS); the
bound asserted is ALPHA + 3 standard errors at r = ALPHA (at 2,000 experiments: 5% + 1.46 points).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from harness.report import evidence, stats

SIMS = 2000
TOLERANCE = 3 * math.sqrt(evidence.ALPHA * (1 - evidence.ALPHA) / SIMS)


def table(x: np.ndarray, y: np.ndarray, envs: list[str]) -> pd.DataFrame:
    """The pooled normalised score table `evidence.poi` takes (env, variant, seed, score, norm) for runs x [seeds, envs] of
    variant X and y of variant Y."""
    rows = [{"env": env, "variant": v, "seed": s, "score": float(m[s, t]), "norm": float(m[s, t])}
            for v, m in (("X", x), ("Y", y)) for s in range(m.shape[0]) for t, env in enumerate(envs)]
    return pd.DataFrame(rows)


def new_rule_rate(m: int, n: int, tasks: int, seed: int) -> tuple[float, int]:
    """(rate, U values seen): the fraction of SIMS experiments on identical continuous distributions (the same skewed law
    per env, a different law per env) that the exact rule calls supported or contradicted."""
    rng = np.random.default_rng(seed)
    level = np.arange(tasks) * 3.0  # envs differ in level: a test that mixed envs would see it
    decided, us = 0, set()
    for _ in range(SIMS):
        x, y = level + rng.lognormal(0, 1, (m, tasks)), level + rng.lognormal(0, 1, (n, tasks))
        u, p = stats.rank_test_tasks(x, y)
        us.add(u)
        # P(X > Y) = U_sum / (m n tasks) with the same runs on every env (tests/test_stats.py checks the sign agrees)
        decided += evidence.verdict_exact(p, u / (m * n * tasks)) != "undecided"
    return decided / SIMS, len(us)


@pytest.mark.parametrize("m,n,tasks,exact_rate", [(5, 5, 1, 8 / 252), (5, 5, 2, None), (10, 10, 1, None)])
def test_exact_rule_calls_at_most_5_percent_of_comparisons_of_identical_distributions(m, n, tasks, exact_rate):
    rate, distinct_u = new_rule_rate(m, n, tasks, seed=100 * m + tasks)
    assert rate <= evidence.ALPHA + TOLERANCE, f"{m} v {n} on {tasks} env(s): {rate:.1%} decided"
    assert rate > 0.01 and distinct_u > 10  # the rule does decide sometimes: the bound is not met by never deciding
    if exact_rate is not None:  # 5 v 5: U <= 2 or U >= 23, 8 of the 252 equally likely orderings
        assert abs(rate - exact_rate) <= 3 * math.sqrt(exact_rate * (1 - exact_rate) / SIMS)


def test_exact_rule_keeps_its_level_with_ties():
    """Rounded scores tie often; the permutation distribution then has atoms, and the exact test stays at or below 5%."""
    rng = np.random.default_rng(7)
    sims, decided = 400, 0
    for _ in range(sims):
        x, y = np.round(rng.normal(0, 1, 5)), np.round(rng.normal(0, 1, 5))
        u, p = stats.rank_test(x, y)
        decided += evidence.verdict_exact(p, u / 25) != "undecided"
    assert decided / sims <= evidence.ALPHA + 3 * math.sqrt(evidence.ALPHA * (1 - evidence.ALPHA) / sims)


def old_rule_decisions(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """The old rule on many 5 v 5 one-env experiments at once (xs, ys [E, 5]): `evidence.poi`'s interval is
    `stats.probability_of_improvement_ci(x, y, reps=evidence.REPS, seed=0)`, whose bootstrap indices depend only on the seed
    and the shapes, so every experiment gets the same ones; they are drawn here as stats.py draws them (its generator for the
    pair, X's runs then Y's in one chunk). `test_old_rule_batched_is_evidence_poi_and_verdict_poi` checks the result against
    the reports' own functions."""
    rng = stats._rng_for(0, "P(X>Y)")
    ix = stats.stratified_bootstrap(np.arange(5.0)[:, None], evidence.REPS, rng)[:, :, 0].astype(int)  # [reps, 5]
    iy = stats.stratified_bootstrap(np.arange(5.0)[:, None], evidence.REPS, rng)[:, :, 0].astype(int)
    out = []
    for start in range(0, len(xs), 100):  # 100 experiments at a time: [100, reps, 5, 5] comparisons
        bx, by = xs[start:start + 100][:, ix], ys[start:start + 100][:, iy]  # [E, reps, 5] each
        poi = ((bx[..., :, None] > by[..., None, :]) + 0.5 * (bx[..., :, None] == by[..., None, :])).mean(axis=(2, 3))
        lo, hi = np.percentile(poi, [2.5, 97.5], axis=1)
        out.append((lo > 0.5) | (hi < 0.5))
    return np.concatenate(out)


def test_old_rule_batched_is_evidence_poi_and_verdict_poi():
    """The batched old rule gives the reports' decision on every one of 120 null experiments, 40 of them at the U values
    where it switches (U = 4, 5, 20, 21)."""
    rng = np.random.default_rng(3)
    xs, ys, edge = [], [], 0
    while len(xs) < 120:
        x, y = rng.normal(size=5), rng.normal(size=5)
        u = stats.rank_test(x, y)[0]
        at_edge = u in (4, 5, 20, 21)
        if at_edge or len(xs) - edge < 80:
            xs.append(x), ys.append(y)
            edge += at_edge
    batched = old_rule_decisions(np.array(xs), np.array(ys))
    reports = [evidence.verdict_poi(evidence.poi(table(x[:, None], y[:, None], ["e"]), "X", "Y", ["e"])) != "undecided"
               for x, y in zip(xs, ys)]
    assert batched.tolist() == reports
    assert edge >= 40 and 0 < sum(reports) < len(reports)


def test_old_rule_bootstrap_ci_excludes_half_calls_about_9_percent_at_5_v_5():
    """Why the rule changed: on identical distributions, the old rule (CI of P(X > Y) excludes 0.5) decides 5 v 5 on one env
    about 9.5% of the time (the issue measured 9.4%), well above its nominal 5%, where the exact rule decides 3.2%."""
    rng = np.random.default_rng(11)
    xs, ys = rng.lognormal(0, 1, (SIMS, 5)), rng.lognormal(0, 1, (SIMS, 5))
    old = old_rule_decisions(xs, ys)
    assert old.mean() > evidence.ALPHA + TOLERANCE, f"old rule decided {old.mean():.1%}"
    assert abs(old.mean() - 24 / 252) <= 3 * math.sqrt((24 / 252) * (1 - 24 / 252) / SIMS)  # about U <= 4 or U >= 21
    u = ((xs[:, :, None] > ys[:, None, :]).sum(axis=(1, 2)))
    assert np.all(old[(u <= 3) | (u >= 22)]) and not np.any(old[(u >= 6) & (u <= 19)])  # it decides on U, up to the edges


# --- the verdict does not depend on the bootstrap seed ------------------------------------------------------------------------

def test_exact_verdict_is_the_same_for_every_bootstrap_seed_where_the_old_one_flips():
    """At U = 21 of 25 (exact p = 0.095, like claim (4)'s runs) the old verdict is 'supported' for some bootstrap seeds and
    'undecided' for others; the exact verdict is 'undecided' for all, and a clear case is 'supported' or 'contradicted' for
    all, while the effect size's interval itself moves with the seed."""
    x, y = np.array([9.0, 8.0, 6.0, 1.0, 7.0]), np.array([5.0, 4.0, 2.0, 0.0, 3.0])
    cases = {"edge": (x, y, "undecided"), "clear": (x + 10, y, "supported"), "reverse": (y, x + 10, "contradicted")}
    seeds = range(12)
    for name, (a, b, expected) in cases.items():
        norm = table(a[:, None], b[:, None], ["e"])
        claims = [evidence.claim_exact(norm, "X", "Y", ["e"], seed=s) for s in seeds]
        assert {c.verdict for c in claims} == {expected}, name
        assert len({(c.statistic, c.pvalue, c.poi.point) for c in claims}) == 1
        if name == "edge":
            assert claims[0].statistic == 21 and claims[0].pvalue == pytest.approx(24 / 252)
            assert len({(c.poi.low, c.poi.high) for c in claims}) > 1  # the interval moves with the seed, the verdict does not
            old = {evidence.verdict_poi(stats.probability_of_improvement_ci(a[:, None], b[:, None], reps=evidence.REPS, seed=s))
                   for s in seeds}
            assert old == {"supported", "undecided"}  # the old rule's verdict depends on the seed here
    assert claims[0].poi == evidence.poi(norm, "X", "Y", ["e"])  # seed 0: the interval the reports print today


def test_verdict_exact_table():
    assert evidence.verdict_exact(0.05, 0.9) == "supported" and evidence.verdict_exact(0.01, 0.1) == "contradicted"
    assert evidence.verdict_exact(0.0501, 0.9) == "undecided" and evidence.verdict_exact(0.5, 0.1) == "undecided"
    assert evidence.verdict_exact(0.01, 0.5) == "undecided" and evidence.verdict_exact(float("nan"), 0.9) == "undecided"
    assert evidence.verdict_exact(0.04, 0.9, alpha=0.01) == "undecided"


def test_exact_test_over_envs_uses_the_seeds_every_env_has_and_is_stratified():
    rng = np.random.default_rng(5)
    x, y = rng.normal(0.8, 1, (6, 2)), rng.normal(0, 1, (5, 2))
    norm = table(x, y, ["a", "b"])
    norm = norm[~((norm.variant == "X") & (norm.seed == 5) & (norm.env == "b"))]  # X's seed 5 lacks env b
    assert evidence.exact_test(norm, "X", "Y", ["a"]) == stats.rank_test(x[:, 0], y[:, 0])  # one env: all 6 of X's runs
    both = evidence.exact_test(norm, "X", "Y", ["a", "b"])
    assert both == stats.stratified_rank_test([(x[:5, 0], y[:, 0]), (x[:5, 1], y[:, 1])])  # seeds 0-4 on both envs
    c = evidence.claim_exact(norm, "X", "Y", ["a", "b"])
    assert (c.statistic, c.pvalue, c.runs, c.envs) == (*both, (5, 5), ("a", "b"))
    assert c.poi == evidence.poi(norm, "X", "Y", ["a", "b"])
    assert evidence.claim_exact(norm, "X", "Z", ["a"]) is None and evidence.exact_test(norm, "Z", "Y", ["a"]) is None


def test_claim_exact_below_min_runs_has_a_p_but_no_interval():
    """4 v 4 can reach p = 2/70 = 0.029; the exact test is valid at any size, the bootstrap interval is not given."""
    norm = table(np.array([[5.0], [6.0], [7.0], [8.0]]), np.array([[1.0], [2.0], [3.0], [4.0]]), ["e"])
    c = evidence.claim_exact(norm, "X", "Y", ["e"])
    assert c.verdict == "supported" and c.pvalue == pytest.approx(2 / 70) and c.poi.point == 1.0 and np.isnan(c.poi.low)


def test_gain_difference_keeps_its_default_and_takes_more_resamples():
    rng = np.random.default_rng(8)
    rows = [{"env": "e", "variant": v, "seed": s, "norm": float(rng.normal(mu, 0.3))}
            for v, mu in (("A", 0.6), ("A0", 0.1), ("B", 0.4), ("B0", 0.1)) for s in range(5)]
    norm = pd.DataFrame(rows)
    mats = [evidence.score_matrix(norm, v, ["e"]) for v in ("A", "A0", "B", "B0")]
    default = evidence.gain_difference(norm, "A", "A0", "B", "B0", ["e"])
    iv = stats.gain_difference_ci(*mats, reps=evidence.REPS, seed=0)
    assert default[:3] == (iv.point, iv.low, iv.high)
    more = evidence.gain_difference(norm, "A", "A0", "B", "B0", ["e"], reps=evidence.GAIN_REPS)
    assert evidence.GAIN_REPS >= 10_000 and more[0] == default[0] and more[1:3] != default[1:3]
    big = stats.gain_difference_ci(*mats, reps=evidence.GAIN_REPS, seed=0)
    assert more[:3] == (big.point, big.low, big.high)
