"""Every undecided verdict says what its runs rule out: the ends of a 95% interval of the claim's own effect (P(x > y) by
the stratified bootstrap for the rank claims, the difference of solve rates by Newcombe's score interval for the count
claims), and where that interval and the exact test disagree at small n."""

from __future__ import annotations

import numpy as np
import pandas as pd

from harness.report import evidence, explore, stats


def _claim(verdict: str, p: float, low: float, high: float) -> evidence.ExactClaim:
    return evidence.ExactClaim(verdict, 3.0, p, (5, 5), ("e",), stats.Interval(0.3, low, high))


def test_an_undecided_rank_claim_rules_out_the_effects_outside_its_interval():
    line = evidence.rules_out(_claim("undecided", 0.31, 0.04, 0.64), "A", "B")
    assert line.startswith("  - rules out P(A > B) below 0.04 or above 0.64 (outside its 95% stratified bootstrap interval [0.04, 0.64]")
    assert "disagree" not in line and "exact test decides" not in line
    assert evidence.rules_out(_claim("supported", 0.01, 0.7, 1.0), "A", "B") is None  # a decided claim needs no bound
    few = evidence.rules_out(_claim("undecided", 0.31, float("nan"), float("nan")), "A", "B")  # too few runs: no interval
    assert few.startswith("  - rules out nothing yet: with 5 v 5 runs")


def test_where_the_interval_excludes_no_difference_but_the_exact_test_does_not_decide_the_report_says_so():
    line = evidence.rules_out(_claim("undecided", 0.056, 0.52, 0.98), "A", "B")
    assert "excludes 0.5 while the exact test's p = 0.056 does not decide: the exact test decides" in line


def test_a_real_rank_claim_at_five_a_side_gets_its_bound_from_the_bootstrap_that_ships():
    rng = np.random.default_rng(0)
    norm = pd.DataFrame([{"env": "e", "variant": v, "seed": s, "norm": float(rng.normal(mu))}
                         for v, mu in (("A", 0.3), ("B", 0.0)) for s in range(5)])
    c = evidence.claim_exact(norm, "A", "B", ["e"])
    assert c.verdict == "undecided"
    line = evidence.rules_out(c, "A", "B")
    assert f"[{c.poi.low:.2f}, {c.poi.high:.2f}]" in line


def test_an_undecided_success_count_on_mountaincar_says_what_it_rules_out():
    summary = pd.DataFrame([{"variant": "A", "n": 10, "known": 10, "solved": 0, "reached": 2},
                            {"variant": "B", "n": 10, "known": 10, "solved": 0, "reached": 1}])
    line, _ = explore.fisher_line("A reaches it more often", "A", "B", summary, "reached")
    _, low, high = stats.difference_interval(2, 10, 1, 10)
    assert "undecided" in line and f"rules out a difference of success rates (a - b) below {low:+.2f} or above {high:+.2f}" in line
    decided = summary.assign(reached=[10, 0])
    assert "rules out" not in explore.fisher_line("A reaches it more often", "A", "B", decided, "reached")[0]
