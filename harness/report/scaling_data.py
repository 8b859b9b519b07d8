"""What the `scaling` report reads from each run, and the tests its claims name: time to solve, as censored data.

An experiment of this kind runs success envs with a solved rule (`harness.success`: env.success and env.solved) that lie
on a scale (its yaml's `scale.values`: env -> a number, DeepSea's depth). Per finished run, from its own files:

  meta.json        success_episodes (every training episode that succeeded, 1-based), episodes (trained), and the
                   solved rule's own record, solved_episode and stopped_solved
  config.yaml      env.solved.fraction: the rule the run was judged by
  evaluations.csv  the greedy policy's last return and success rate
  metrics.csv      head_spread, where the algorithm logs it (Multi-TD3: the heads' mean pairwise action distance)

A run's *episodes to solve* is recomputed here from success_episodes (`survival.solve_episode`) and must equal the
solved_episode the run recorded; a run never solved is censored at the episodes it trained (its whole budget: only a
solved run stops early). A finished run without success_episodes, or whose record disagrees with itself, is not
counted and is named with its reason.

Tests (a claim's `test`), one-sided in the claim's direction, each p-value joining the report's Holm family:
  time_to_solve  per env: `episodes_to_solve` by the exact permutation log-rank test, `solved` by Fisher's exact test
  scaling        the half-solve scale of each side (`survival.half_solve_depth`), and the log-rank statistic summed over
                 the envs, labels permuted within each env (exact when the relabellings are few, else Monte Carlo)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from .. import success
from ..status import FINISHED, NOT_COUNTED
from . import survival
from .claims import Decision, title
from .counts import bound_text, fisher_one_sided, km_median

ALPHA = 0.05
METRICS = ("episodes_to_solve", "solved")
STRATIFIED_DRAWS, STRATIFIED_SEED, EXACT_LIMIT = 20_000, 0, 200_000
SUMMARY_COLUMNS = ["env", "scale", "variant", "n", "solved", "fraction", "km_median", "budget", "found", "first_median", "final_return",
                   "greedy_found", "stopped", "wall_time_s", "head_spread", "outside"]
RUN_COLUMNS = ["env", "scale", "variant", "seed", "episodes", "solved", "time", "first_success", "final_return", "final_success",
               "stopped", "wall_time_s", "head_spread", "outside"]


def _meta_problem(meta: Mapping, fraction: float, after: int = 0) -> str | None:
    listed, episodes = meta.get("success_episodes"), meta.get("episodes")
    if not isinstance(listed, list) or not isinstance(episodes, int):
        return "meta.json has no success_episodes list (a run from before the field, or not a success env's run)"
    if listed != sorted(set(listed)) or any(not isinstance(e, int) or not 1 <= e <= episodes for e in listed):
        return f"meta.json's success_episodes are not distinct episodes 1..{episodes} in order"
    solve = survival.solve_episode(listed, episodes, fraction, after)
    if meta.get("solved_episode") != solve:
        return f"meta.json's solved_episode {meta.get('solved_episode')} differs from its success_episodes' {solve}"
    if meta.get("stopped_solved") is not None and solve is None:
        return "meta.json says the run stopped solved, but its success_episodes never solve it"
    return None


def checked_after(config: Mapping, episode_steps: int) -> int:
    """The episodes a run's solved rule does not check (`env.solved.after_warmup`): those ending within its warm-up of
    start_steps, with episodes of `episode_steps` steps each (DeepSea's: its depth); 0 without after_warmup."""
    rule = success.solved_rule(config)
    return int(config["start_steps"]) // int(episode_steps) if rule is not None and rule.after_warmup else 0


def outside_scorer(exp: Mapping):
    """The experiment's `outside_score.function` ("module:function", called as f(success_episodes, episodes, scale) ->
    bool: whether an outside definition counts the run as solved, e.g. bsuite's own DeepSea score), or None."""
    import importlib

    from algorithms.config import ConfigError

    spec = (exp.get("outside_score") or {}).get("function")
    if spec is None:
        return None
    module, _, name = str(spec).partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as e:
        raise ConfigError(f"outside_score.function={spec!r}: not an importable module:function ({type(e).__name__}: {e})") from None


def _run_row(r, scale: float, episode_steps: int, scorer=None) -> dict | str:
    rec = r.record
    rule = success.solved_rule(rec.config or {})
    if rule is None:
        return "its config has no env.solved rule"
    after = checked_after(rec.config, episode_steps)
    problem = _meta_problem(rec.meta, rule.fraction, after)
    if problem:
        return problem
    meta, ev, metrics = rec.meta, rec.evaluations, rec.metrics
    solve = survival.solve_episode(meta["success_episodes"], meta["episodes"], rule.fraction, after)
    spread = metrics["head_spread"].dropna() if metrics is not None and "head_spread" in metrics else pd.Series(dtype=float)
    return {"env": r.env, "scale": scale, "variant": r.variant, "seed": r.seed, "episodes": meta["episodes"],
            "solved": solve is not None, "time": float(solve if solve is not None else meta["episodes"]),
            "first_success": survival.first_success_episode(meta["success_episodes"]),
            "final_return": float(ev["mean_return"].iloc[-1]), "final_success": float(ev["success_rate"].iloc[-1]),
            "stopped": meta.get("stopped_solved") is not None, "wall_time_s": float(meta.get("wall_time_s") or np.nan),
            "head_spread": float(spread.mean()) if len(spread) else np.nan,
            "outside": float(scorer(meta["success_episodes"], meta["episodes"], int(scale))) if scorer is not None else np.nan}


def run_table(trials: pd.DataFrame, scales: Mapping[str, float], episode_steps: Mapping[str, int],
              scorer=None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(runs: one row per counted run, RUN_COLUMNS; trials: the frame with every finished run this table cannot count
    marked `not counted`, its reason as `error`, so that the report's failures section names it)."""
    trials = trials.copy()
    rows = []
    for i, r in trials[trials.status == FINISHED].iterrows():
        row = _run_row(r, float(scales[r.env]), int(episode_steps[r.env]), scorer)
        if isinstance(row, str):
            trials.loc[i, ["status", "error"]] = [NOT_COUNTED, row]
        else:
            rows.append(row)
    return pd.DataFrame(rows, columns=RUN_COLUMNS), trials


def summary(runs: pd.DataFrame, variants: list[str], envs: list[str]) -> pd.DataFrame:
    """Per (env, variant): runs, solved, the KM median, first success, the greedy policy's last return and success, stops."""
    rows = []
    for env in envs:
        for variant in variants:
            g = runs[(runs.env == env) & (runs.variant == variant)]
            if not len(g):
                continue
            rows.append({"env": env, "scale": g.scale.iloc[0], "variant": variant, "n": len(g), "solved": int(g.solved.sum()),
                         "fraction": float(g.solved.mean()), "km_median": km_median(g.time.to_numpy(), g.solved.to_numpy()),
                         "budget": int(g.episodes[~g.solved].max()) if (~g.solved).any() else None,
                         "found": int(g.first_success.notna().sum()), "first_median": g.first_success.median(),
                         "final_return": float(g.final_return.mean()), "greedy_found": int((g.final_success >= 1.0).sum()),
                         "stopped": int(g.stopped.sum()), "wall_time_s": float(g.wall_time_s.sum()),
                         "head_spread": float(g.head_spread.mean()), "outside": float(g.outside.mean())})
    return pd.DataFrame(rows, columns=SUMMARY_COLUMNS)  # no counted run: still every column, so the report renders


# --- the tests -------------------------------------------------------------------------------------------------------
def _sides(runs: pd.DataFrame, claim: Mapping, env: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    here = runs[runs.env == env]
    return here[here.variant == claim["a"]], here[here.variant == claim["b"]]


def _verdict(p: float, p_reverse: float) -> str:
    return "supported" if p < ALPHA else "contradicted" if p_reverse < ALPHA else "undecided"


def _logrank(a: pd.DataFrame, b: pd.DataFrame, direction: str) -> tuple[float, float, str]:
    args = (a.time.to_numpy(), a.solved.to_numpy(), b.time.to_numpy(), b.solved.to_numpy())
    forward = survival.logrank_test(*args, alternative="greater" if direction == "greater" else "less")
    reverse = survival.logrank_test(*args, alternative="less" if direction == "greater" else "greater")
    return forward["p"], reverse["p"], forward["method"]


def _fisher(a: pd.DataFrame, b: pd.DataFrame, direction: str) -> tuple[float, float]:
    ka, na, kb, nb = int(a.solved.sum()), len(a), int(b.solved.sum()), len(b)
    greater, less = fisher_one_sided(ka, na, kb, nb), fisher_one_sided(kb, nb, ka, na)
    return (greater, less) if direction == "greater" else (less, greater)


def _bound(a: pd.DataFrame, b: pd.DataFrame) -> str:
    """An undecided solve-rate test's bound: the difference of solve rates that its runs rule out (`counts.bound_text`)."""
    ka, na, kb, nb = int(a.solved.sum()), len(a), int(b.solved.sum()), len(b)
    return bound_text(ka, na, kb, nb, fisher_one_sided(ka, na, kb, nb), fisher_one_sided(kb, nb, ka, na))


def _envs_of(runs: pd.DataFrame, claim: Mapping) -> list[str]:
    both = [e for e in dict.fromkeys(runs.env) if {claim["a"], claim["b"]} <= set(runs[runs.env == e].variant)]
    wanted = claim.get("envs")  # a list (a ListConfig from the yaml), or absent / "shared": every env both sides ran
    listed = isinstance(wanted, Sequence) and not isinstance(wanted, str)
    return [e for e in both if not listed or e in wanted]


def _counts(a: pd.DataFrame, b: pd.DataFrame) -> str:
    return f"{int(a.solved.sum())} of {len(a)} against {int(b.solved.sum())} of {len(b)} solved"


def _opened(claim: Mapping, runs: pd.DataFrame) -> tuple[Decision, list[str]]:
    """A claim's first line, and the envs where both its sides have counted runs (none: the claim says it was not run)."""
    envs = _envs_of(runs, claim)
    d = Decision([f"- **{title(claim)}**"])
    if not envs:
        d.lines += ["  - not run: no env has counted runs of both sides", ""]
    return d, envs


def time_to_solve(claim: Mapping, runs: pd.DataFrame) -> Decision:
    """Per env, each of the claim's metrics (default both): log-rank on episodes to solve, Fisher on solved or not."""
    d, envs = _opened(claim, runs)
    if not envs:
        return d
    direction = claim.get("direction", "greater")
    for env in envs:
        a, b = _sides(runs, claim, env)
        for metric in claim.get("metrics") or METRICS:
            if metric == "episodes_to_solve":
                p, p_rev, method = _logrank(a, b, direction)
                how = f"log-rank, {method}"
            else:
                (p, p_rev), how = _fisher(a, b, direction), "Fisher's exact test"
            d.family[f"{claim['id']} {env} {metric}"] = p
            bound = f"; {_bound(a, b)}" if metric == "solved" and _verdict(p, p_rev) == "undecided" else ""
            d.lines.append(f"  - {env}, {metric.replace('_', ' ')}: {_verdict(p, p_rev)}, p = {p:.3g} (one-sided {how}; "
                           f"{_counts(a, b)}; {len(a)} v {len(b)} runs){bound}")
    d.lines.append("")
    return d


def _stratified_statistic(scores: list[np.ndarray], labels: list[np.ndarray]) -> float:
    return float(sum(s[g].sum() for s, g in zip(scores, labels)))


def stratified_logrank(strata: list[tuple[pd.DataFrame, pd.DataFrame]], direction: str, draws: int = STRATIFIED_DRAWS,
                       seed: int = STRATIFIED_SEED) -> tuple[float, str]:
    """One-sided p of the log-rank statistic summed over strata (envs), O_a - E_a computed within each, against the
    distribution of relabellings permuted within each stratum: exact when their count (the product of each stratum's
    C(n, n_a)) is at most EXACT_LIMIT, else `draws` Monte Carlo relabellings (numpy default_rng(seed)), observed counted in."""
    scores, labels = [], []
    for a, b in strata:
        times = np.concatenate([a.time.to_numpy(), b.time.to_numpy()])
        events = np.concatenate([a.solved.to_numpy(), b.solved.to_numpy()]).astype(bool)
        scores.append(survival.logrank_scores(times, events) * (1 if direction == "greater" else -1))
        labels.append(np.arange(len(times)) < len(a))
    observed = _stratified_statistic(scores, labels)
    if not any(s.any() for s in scores):
        return 1.0, "none (no solved run in any stratum)"
    total = math.prod(math.comb(len(g), int(g.sum())) for g in labels)
    if total <= EXACT_LIMIT:
        return _exact_stratified(scores, labels, observed, total), "exact permutation within each env"
    rng = np.random.default_rng(seed)
    hits = sum(_stratified_statistic(scores, [rng.permutation(g) for g in labels]) >= observed - survival.TIE_TOLERANCE
               for _ in range(draws))
    return (1 + hits) / (1 + draws), f"Monte Carlo permutation within each env ({draws} draws, seed {seed})"


def _exact_stratified(scores: list[np.ndarray], labels: list[np.ndarray], observed: float, total: int) -> float:
    """The exact distribution as a convolution: each stratum's relabelling sums, combined by every choice of one per stratum."""
    import itertools

    sums = np.zeros(1)
    for s, g in zip(scores, labels):
        own = np.array([s[list(c)].sum() for c in itertools.combinations(range(len(s)), int(g.sum()))])
        sums = (sums[:, None] + own[None, :]).reshape(-1)
    return float((sums >= observed - survival.TIE_TOLERANCE).sum()) / total


def scaling(claim: Mapping, runs: pd.DataFrame) -> Decision:
    """The half-solve scale of each side, and the stratified log-rank test over the claim's envs as its p-value."""
    d, envs = _opened(claim, runs)
    if not envs:
        return d
    cells = []
    for side in (claim["a"], claim["b"]):
        g = runs[(runs.variant == side) & runs.env.isin(envs)].groupby("scale", sort=True).solved.mean()
        value, kind = survival.half_solve_depth(list(g.index), list(g.to_numpy()))
        cells.append(f"{side}: {'beyond ' + format(g.index.max(), 'g') if value is None else format(value, '.3g')} ({kind})")
    direction = claim.get("direction", "greater")
    strata = [_sides(runs, claim, env) for env in envs]
    p, method = stratified_logrank(strata, direction)
    p_rev, _ = stratified_logrank(strata, "less" if direction == "greater" else "greater")
    d.family[f"{claim['id']} stratified log-rank"] = p
    d.lines += [f"  - where the solve fraction falls below one half: {'; '.join(cells)}",
                f"  - {_verdict(p, p_rev)}, p = {p:.3g} (one-sided log-rank summed over {len(envs)} envs, {method}; "
                f"{sum(len(a) for a, _ in strata)} v {sum(len(b) for _, b in strata)} runs)"]
    if _verdict(p, p_rev) == "undecided":  # the half-solve depth has no sampling interval: its bounds are the per-depth ones
        d.lines += [f"  - bound at {env}: {_bound(a, b)}" for env, (a, b) in zip(envs, strata)]
    d.lines.append("")
    return d


TESTS = {"time_to_solve": time_to_solve, "scaling": scaling}
__all__ = ["ALPHA", "METRICS", "TESTS", "checked_after", "outside_scorer", "run_table", "scaling", "stratified_logrank", "summary", "time_to_solve"]
