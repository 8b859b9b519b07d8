"""What the runs can and cannot say: has learning happened, rliable-style statistics, one verdict per claim.

Scores. A run's score is the mean of its last `FINAL_EVALS` evaluations (the last fifth of training at the evidence
budget): one evaluation is the mean of a few seeded greedy episodes, and single evaluations of early training swing by
hundreds (TD3 on HalfCheetah went 557, -876, 242 at 20k, 22.5k, 25k steps in one run). Its step-0 return is its first
evaluation (the untrained policy).

Normalisation (for aggregating over envs): per env, `(score - low) / (high - low)` with `low` the mean step-0 return of every
run on that env (untrained policies) and `high` a published return on that env, from the experiment's reference
(`harness/conf/reference/<name>.yaml`, which says where each number comes from). An env without a published `high` has no
such scale: `normalised` then keeps the raw score (`norm = score`), which a rank test on one env, or within each env, reads
the same way; only an aggregate over several envs needs the common scale, and the report says when it has none.

Verdicts. A claim "X beats Y" is judged on the probability of improvement P(X > Y) (Agarwal et al. 2021) and its 95%
stratified-bootstrap interval: supported when the interval lies above 0.5, contradicted when it lies below 0.5, undecided
otherwise. "Beats relative to its base" compares normalised IQM gains (X - X's base vs Y - Y's base) by the 95% bootstrap
interval of the difference of gains: supported above 0, contradicted below 0. A verdict is never stronger than this rule.

The exact rule (`claim_exact`). That interval rule is not a 5% test: at 5 v 5 runs on one env it decides about whenever an
exact rank test has p <= 0.095 (tests/test_exact.py measures 9.5% on identical distributions). `claim_exact` decides "X beats
Y" by an exact two-sided rank test at ALPHA instead (`exact_test`: Mann-Whitney U on one env, the sum of per-env U permuted
within env over several): supported when p <= ALPHA and P(X > Y) > 0.5, contradicted when p <= ALPHA and P(X > Y) < 0.5,
undecided otherwise (`verdict_exact`), with P(X > Y) and its bootstrap CI beside it as the effect size. A difference of gains
keeps its bootstrap interval, with GAIN_REPS samples when it decides (`gain_difference(..., reps=GAIN_REPS)`): no exact
distribution-free test of a difference of differences exists (under "no difference of gains" the four variants' runs are
not exchangeable), so its p beside the interval is the bootstrap's achieved significance level, not an exact p, and it
stays outside the Holm family of exact tests.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd

from ..status import FINISHED
from . import power, power_gain, stats

FINAL_EVALS = 3
REPS = 2000
GAIN_REPS = 10_000  # bootstrap samples for a verdict on a difference of gains (its interval is the test there)
ALPHA = stats.ALPHA  # the exact tests' level, two-sided
MIN_RUNS = 5  # below this many runs a side, P(X > Y) is shown without an interval (a bootstrap over 2 runs gives intervals like
              # [0, 0] that look certain and mean nothing); the exact test decides at any size (3 v 3 cannot reach p <= 0.05)


def run_scores(curves: pd.DataFrame, trials: pd.DataFrame) -> pd.DataFrame:
    """One row per finished trial: env, variant, seed, step0 (first evaluation), score (mean of the last FINAL_EVALS)."""
    rows = []
    fin = trials[trials.status == FINISHED]
    for r in fin.itertuples():
        c = curves[(curves.env == r.env) & (curves.variant == r.variant) & (curves.seed == r.seed)].sort_values("step")
        if len(c) < 2:
            continue
        rows.append({"env": r.env, "variant": r.variant, "seed": r.seed, "step0": float(c.mean_return.iloc[0]),
                     "score": float(c.mean_return.iloc[-FINAL_EVALS:].mean()), "final_step": int(c.step.iloc[-1])})
    return pd.DataFrame(rows, columns=["env", "variant", "seed", "step0", "score", "final_step"])


def learning_table(scores: pd.DataFrame) -> tuple[list[str], dict]:
    """Per (env, variant): mean step-0 return, mean score, the paired difference with a 95% bootstrap CI, learned?"""
    lines = [f"| env | variant | runs | step-0 return | score (last {FINAL_EVALS} evals) | gain, 95% CI | learned? |",
             "|---|---|---|---|---|---|---|"]
    learned = {}
    for (env, variant), g in scores.groupby(["env", "variant"], sort=False):
        diff = (g.score - g.step0).to_numpy()
        lo, hi = stats.bootstrap_ci(diff)
        ok = bool(np.isfinite(lo) and lo > 0)
        learned[(env, variant)] = ok
        verdict = "yes (CI above 0)" if ok else ("no (CI below 0)" if np.isfinite(hi) and hi < 0 else "not shown (CI includes 0)")
        lines.append(f"| {env} | {variant} | {len(g)} | {g.step0.mean():.1f} | {g.score.mean():.1f} | {diff.mean():+.1f} "
                     f"[{lo:+.1f}, {hi:+.1f}] | {verdict} |")
    return lines, learned


def normalised(scores: pd.DataFrame, high: Mapping[str, float] | None = None) -> pd.DataFrame:
    """`scores` with `low`, `high` and `norm`: per env (score - low) / (high - low), `low` the env's mean step-0 return and
    `high` its published return (`high`: env -> return); `high=None`, or an env it does not list, keeps the raw score."""
    out = scores.copy()
    out["low"] = out.env.map(scores.groupby("env").step0.mean())
    out["high"] = out.env.map(dict(high or {})).astype(float)
    scaled = (out.score - out.low) / (out.high - out.low)
    out["norm"] = scaled.where(out.high.notna(), out.score)
    return out


def score_matrix(norm: pd.DataFrame, variant: str, envs: list[str]) -> np.ndarray | None:
    """`[runs, tasks]` over `envs` with the runs every env has (seeds in common), or None if an env has none."""
    g = norm[norm.variant == variant]
    seeds = None
    for env in envs:
        s = set(g[g.env == env].seed)
        seeds = s if seeds is None else seeds & s
    if not seeds:
        return None
    seeds = sorted(seeds)
    return np.array([[float(g[(g.env == env) & (g.seed == sd)].norm.iloc[0]) for env in envs] for sd in seeds])


def envs_of(norm: pd.DataFrame, *variants: str) -> list[str]:
    envs = [e for e in dict.fromkeys(norm.env) if all(((norm.env == e) & (norm.variant == v)).any() for v in variants)]
    return envs


def poi(norm: pd.DataFrame, x: str, y: str, envs: list[str]) -> stats.Interval | None:
    mx, my = score_matrix(norm, x, envs), score_matrix(norm, y, envs)
    if mx is None or my is None:
        return None
    if min(len(mx), len(my)) < MIN_RUNS:  # the point estimate, no interval and no verdict
        return stats.Interval(stats.probability_of_improvement(mx, my), float("nan"), float("nan"))
    return stats.probability_of_improvement_ci(mx, my, reps=REPS, seed=0)


def verdict_poi(iv: stats.Interval | None) -> str:
    if iv is None:
        return "undecided (no runs)"
    if not np.isfinite(iv.low):
        return f"undecided (fewer than {MIN_RUNS} runs per algorithm)"
    if iv.low > 0.5:
        return "supported"
    if iv.high < 0.5:
        return "contradicted"
    return "undecided"


class GainDifference(NamedTuple):
    point: float
    low: float
    high: float
    pvalue: float  # the bootstrap's two-sided achieved significance level of d = 0 (`stats.bootstrap_asl`), not exact


def gain_matrices(norm: pd.DataFrame, x: str, x_base: str, y: str, y_base: str, envs: list[str]) -> list | None:
    """The four [runs, envs] score matrices of a difference of gains, or None when one has fewer than MIN_RUNS runs."""
    mats = [score_matrix(norm, v, envs) for v in (x, x_base, y, y_base)]
    return None if any(m is None or len(m) < MIN_RUNS for m in mats) else mats


def gain_difference(norm: pd.DataFrame, x: str, x_base: str, y: str, y_base: str, envs: list[str],
                    reps: int = REPS) -> GainDifference | None:
    """IQM(x) - IQM(x_base) - (IQM(y) - IQM(y_base)) over `envs`, with a 95% stratified bootstrap interval of `reps` samples
    (`stats.gain_difference_samples`, seed 0) and the same samples' p. Deciding a claim on it wants reps >= GAIN_REPS."""
    mats = gain_matrices(norm, x, x_base, y, y_base, envs)
    if mats is None:
        return None
    point, boot = stats.gain_difference_samples(*mats, reps=reps, seed=0)
    iv = stats.percentile_interval(point, boot)
    return GainDifference(iv.point, iv.low, iv.high, stats.bootstrap_asl(boot))


def gain_what_it_would_take(mats: list, g: GainDifference) -> str | None:
    """For an undecided difference of gains: the runs of each variant its interval test would need to decide it with 80%
    power if d is the observed one, or either end of its interval (`power_gain.runs_needed_line`, by simulation)."""
    if verdict_interval(g.low, g.high) != "undecided" or g.low == g.high:  # equal ends: no spread to model
        return None
    return "  - " + power_gain.runs_needed_line(mats, g.point, (g.low, g.high), min_runs=MIN_RUNS)


def verdict_interval(lo: float, hi: float, null: float = 0.0) -> str:
    return "supported" if lo > null else ("contradicted" if hi < null else "undecided")


def _iqm_cell(m: np.ndarray, v: str) -> str:
    iv = stats.aggregate_metrics({v: m}, reps=REPS, seed=0)[v]["iqm"]
    return f"{iv.point:.3f} [{iv.low:.3f}, {iv.high:.3f}]"


def iqm_table(norm: pd.DataFrame, variants: list[str], pooled: bool = True) -> list[str]:
    """Per env (one task: the stratified bootstrap is the plain one) and aggregated over the envs each variant ran on.
    `pooled=False` (raw returns, no common scale): the aggregate only where a variant ran on one env."""
    envs = list(dict.fromkeys(norm.env))
    head = "| variant | " + " | ".join(f"{e}: IQM [95% CI]" for e in envs) + " | all envs it ran on: IQM [95% CI] |"
    lines = [head, "|---|" + "---|" * (len(envs) + 1)]
    for v in variants:
        cells = []
        for e in envs:
            m = score_matrix(norm, v, [e])
            cells.append("not run" if m is None else _iqm_cell(m, v))
        ran = envs_of(norm, v)
        m = score_matrix(norm, v, ran)
        if m is None:
            cells.append("n/a")
        elif not pooled and len(ran) > 1:
            cells.append("n/a (raw returns: no common scale)")
        else:
            cells.append(f"{_iqm_cell(m, v)} ({', '.join(ran)})")
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    return lines


# --- verdicts by exact tests ------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ExactClaim:
    """A claim "x beats y" decided by an exact rank test: its verdict, the rank statistic (U on one env, the sum of per-env U
    over several), its exact two-sided p-value, the runs each side had (per env: the seeds every env has), and P(x > y) with
    its stratified bootstrap CI as the effect size (no interval below MIN_RUNS runs each, as `poi`)."""

    verdict: str
    statistic: float
    pvalue: float
    runs: tuple[int, int]
    envs: tuple[str, ...]
    poi: stats.Interval


def verdict_exact(p: float, poi_point: float, alpha: float = ALPHA) -> str:
    """A claim "x beats y" from the exact two-sided p and P(x > y): supported when p <= alpha and P(x > y) > 0.5, contradicted when
    p <= alpha and P(x > y) < 0.5, undecided otherwise. The bootstrap interval plays no part, so no seed can move it."""
    if not (np.isfinite(p) and np.isfinite(poi_point)):
        return "undecided"
    if p <= alpha and poi_point > 0.5:
        return "supported"
    if p <= alpha and poi_point < 0.5:
        return "contradicted"
    return "undecided"


def exact_test(norm: pd.DataFrame, x: str, y: str, envs: list[str]) -> tuple[float, float] | None:
    """(U, p) of x's runs against y's on the rows of `norm` (columns env, variant, seed, norm) over `envs`: Mann-Whitney U
    with its exact p on one env, the sum of per-env U permuted within env (`stats.stratified_rank_test`) over several. The
    runs are those `poi` compares (`score_matrix`: on several envs, the seeds every env has). None without runs."""
    mx, my = score_matrix(norm, x, envs), score_matrix(norm, y, envs)
    if mx is None or my is None:
        return None
    return stats.rank_test_tasks(mx, my)


def claim_exact(norm: pd.DataFrame, x: str, y: str, envs: list[str], *, reps: int = REPS, seed: int = 0,
                alpha: float = ALPHA) -> ExactClaim | None:
    """A claim "x beats y" over `envs` decided by `exact_test` and `verdict_exact`, with P(x > y) and its bootstrap CI (`reps` samples,
    `seed`; at reps=REPS, seed=0 the interval `poi` gives) beside it. None without runs of both."""
    mx, my = score_matrix(norm, x, envs), score_matrix(norm, y, envs)
    if mx is None or my is None:
        return None
    u, p = stats.rank_test_tasks(mx, my)
    if min(len(mx), len(my)) < MIN_RUNS:
        iv = stats.Interval(stats.probability_of_improvement(mx, my), float("nan"), float("nan"))
    else:
        iv = stats.probability_of_improvement_ci(mx, my, reps=reps, seed=seed)
    return ExactClaim(verdict_exact(p, iv.point, alpha), u, p, (len(mx), len(my)), tuple(envs), iv)


def rules_out(c: ExactClaim | None, x: str, y: str) -> str | None:
    """For an undecided claim: the effects its runs rule out, the ends of the 95% stratified bootstrap interval of
    P(x > y) (`stats.probability_of_improvement_ci`, REPS samples, seed 0), and a warning where that interval and the exact
    test disagree (the interval excludes 0.5 though p > ALPHA: at small n the exact test decides); with fewer than
    MIN_RUNS runs a side (no interval), that nothing is ruled out yet. None where decided."""
    if c is None or c.verdict != "undecided":
        return None
    if not np.isfinite([c.poi.low, c.poi.high]).all():
        return (f"  - rules out nothing yet: with {c.runs[0]} v {c.runs[1]} runs (fewer than {MIN_RUNS} a side) no interval of "
                f"P({x} > {y}) is computed, so no effect size is excluded")
    line = (f"  - {stats.ruled_out(f'P({x} > {y})', c.poi.low, c.poi.high, 0.0, 1.0)} (outside its 95% stratified bootstrap "
            f"interval [{c.poi.low:.2f}, {c.poi.high:.2f}], {REPS:,} samples; 0.5 is no difference)")
    if c.poi.low > 0.5 or c.poi.high < 0.5:
        line += (f"; at {c.runs[0]} v {c.runs[1]} runs this interval excludes 0.5 while the exact test's p = {c.pvalue:.3g} does not "
                 "decide: the exact test decides, the interval is too narrow at this n")
    return line


def what_it_would_take(norm: pd.DataFrame, x: str, y: str, envs: list[str], c: ExactClaim | None,
                       names: tuple[str, str] | None = None) -> str | None:
    """For an undecided claim with at least MIN_RUNS runs a side: the runs a side the same exact test would need to decide it
    with 80% power if the effect is the observed P(x > y), or either end of its interval (`power.runs_needed_line`, by
    simulation). None where the claim is decided, or too few runs say what the effect is."""
    if c is None or c.verdict != "undecided" or min(c.runs) < MIN_RUNS or not np.isfinite([c.poi.low, c.poi.high]).all():
        return None
    mx, my = score_matrix(norm, x, envs), score_matrix(norm, y, envs)
    return "  - " + power.runs_needed_line(mx, my, c.poi.point, (c.poi.low, c.poi.high), names=names or (x, y), alpha=ALPHA)
