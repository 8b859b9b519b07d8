"""What the explore report reads from each run, on top of `loader.load_trials`: success rates, first success, visited states.

What each trial's run directory gives (harness/train.py):
  evaluations.csv  success_rate: the fraction of an evaluation's greedy episodes that terminated (reached the flag)
                   before the 999-step limit (envs whose config says env.success: terminated)
  meta.json        first_success_step: the env step at which the first *training* episode reached the flag; null when
                   none did, i.e. censored at the run's total_steps (never a number for such a seed)
  visits.npz       a 2D histogram of the replay buffer's observations (position, velocity) on fixed bins
  metrics.csv      head_spread (Multi-TD3): mean pairwise L2 distance between the heads' actions on the minibatch

Definitions used below:
  - a seed *reaches the goal* (final policy) when at least SOLVED_FRACTION of its last evaluation's episodes do;
  - a seed *reaches the goal in training* when first_success_step is not null;
  - the Wilson score interval (`stats.wilson_interval`) for a proportion k/n;
  - a claim "A reaches the goal in more seeds than B" is *supported* when the one-sided Fisher exact test of A's
    against B's seed counts gives p < ALPHA, *contradicted* when the reverse one-sided test does, else *undecided*;
  - a seed whose meta.json has no first_success_step key (a run from before the field) is left out of the training
    counts, not counted as censored.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..runner import TrialSpec
from ..status import FINISHED
from .loader import load_trials
from .stats import km_median, wilson_interval

SOLVED_FRACTION = 0.5


def load_explore(specs: list[TrialSpec]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(curves, trials): `report.load_trials` plus, per trial, the final success rate, its episodes, first_success_step,
    from the run's record (read once by `load_trials`)."""
    curves, trials = load_trials(specs)
    extra = []
    for s, row in zip(specs, trials.itertuples()):
        rec = {"final_success": np.nan, "eval_episodes": int(s.config["eval_episodes"]), "total_steps": int(s.config["total_steps"]),
               "first_success_step": np.nan, "reached_in_training": False, "training_known": False, "train_successes": np.nan}
        if row.status == FINISHED:
            ev, meta = row.record.evaluations, row.record.meta
            if "success_rate" in ev and len(ev):
                rec["final_success"] = float(ev["success_rate"].iloc[-1])
            first = meta.get("first_success_step")
            rec["training_known"] = "first_success_step" in meta  # absent (a run from before the field): unknown, not censored
            rec["reached_in_training"] = first is not None
            rec["first_success_step"] = float(first) if first is not None else np.nan
            rec["train_successes"] = meta.get("train_successes", np.nan)
        extra.append(rec)
    return curves, pd.concat([trials, pd.DataFrame(extra, index=trials.index)], axis=1)


def summarise_success(trials: pd.DataFrame, variants: list[str]) -> pd.DataFrame:
    """Per variant: seeds finished, seeds whose final policy reaches the goal, pooled final-episode successes (Wilson CIs),
    seeds that reached the goal in training, median first success among them, KM median, censoring step."""
    rows = []
    for variant in variants:
        g = trials[(trials.variant == variant) & (trials.status == FINISHED)]
        has = g.final_success.notna()
        n, fs = int(has.sum()), g.final_success[has]
        solved = int((fs >= SOLVED_FRACTION).sum())
        episodes = int(g.eval_episodes[has].sum())
        successes = int(np.rint(fs * g.eval_episodes[has]).sum())
        known = g[g.training_known]
        reached = known[known.reached_in_training]
        times = [float(t) if r else float(T) for t, r, T in zip(known.first_success_step, known.reached_in_training, known.total_steps)]
        rows.append({
            "variant": variant, "finished": len(g), "known": len(known), "n": n, "solved": solved, "solved_ci": wilson_interval(solved, n),
            "successes": successes, "episodes": episodes, "success_ci": wilson_interval(successes, episodes),
            "mean_final_success": float(fs.mean()) if n else np.nan,
            "reached": len(reached), "median_first": float(reached.first_success_step.median()) if len(reached) else None,
            "km_median": km_median(times, list(known.reached_in_training)) if len(known) else None,
            "censored": len(known) - len(reached), "censored_at": sorted({int(t) for t in known.total_steps[~known.reached_in_training]}),
            "first_steps": sorted(int(t) for t in reached.first_success_step)})
    return pd.DataFrame(rows)


def load_visits(trials: pd.DataFrame, variants: list[str]) -> dict[str, dict]:
    """Per variant: the visits.npz counts summed over its finished seeds (same bins), with the edges and the seed count."""
    out = {}
    for variant in variants:
        total, edges, n = None, None, 0
        for r in trials[(trials.variant == variant) & (trials.status == FINISHED)].itertuples():
            z = r.record.visits
            if z is None:
                continue
            counts, these = z["counts"], (z["x_edges"], z["y_edges"])
            if edges is not None and not all(np.array_equal(a, b) for a, b in zip(edges, these)):
                raise ValueError(f"{Path(r.run_dir) / 'visits.npz'}: other bins than the variant's other seeds")
            total, edges, n = (counts if total is None else total + counts), these, n + 1
        if total is not None:
            out[variant] = {"counts": total, "x_edges": edges[0], "y_edges": edges[1], "seeds": n}
    return out


def load_head_spread(trials: pd.DataFrame) -> pd.DataFrame:
    """Rows (variant, seed, step, head_spread) from the metrics.csv of every finished trial that logs it."""
    frames = []
    for r in trials[trials.status == FINISHED].itertuples():
        m = r.record.metrics
        if m is not None and "head_spread" in m:
            m = m[["step", "head_spread"]].dropna()
            frames.append(m.assign(variant=r.variant, seed=r.seed))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["step", "head_spread", "variant", "seed"])


def exploration_per_run(trials: pd.DataFrame, spread: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per finished trial with a visits.npz: `coverage`, the fraction of the histogram's bins its replay buffer
    visited; `farthest`, the upper edge of the rightmost visited position bin (dimension 0); `head_spread`, the mean of
    its logged head_spread (NaN where the algorithm logs none). `spread`: `load_head_spread(trials)`, if already read."""
    spread = (load_head_spread(trials) if spread is None else spread).groupby(["variant", "seed"]).head_spread.mean()
    rows = []
    for r in trials[trials.status == FINISHED].itertuples():
        z = r.record.visits
        if z is None:
            continue
        counts, x_edges = z["counts"], z["x_edges"]
        cols = np.nonzero(counts.sum(1))[0]  # counts[position bin, velocity bin]
        rows.append({"env": r.env, "variant": r.variant, "seed": r.seed, "coverage": float((counts > 0).mean()),
                     "farthest": float(x_edges[cols.max() + 1]) if len(cols) else float("nan"),
                     "head_spread": float(spread.get((r.variant, r.seed), float("nan")))})
    return pd.DataFrame(rows, columns=["env", "variant", "seed", "coverage", "farthest", "head_spread"])

