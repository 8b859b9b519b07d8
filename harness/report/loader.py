"""Run directories to the frames every report reads: one row per evaluation (curves), one row per trial (trials).

Each run is read once (`harness.records.load_record`, checked against its trial's config) and kept in the trial's
`record` column; a run that says finished but fails a check has status `not counted` (`altered`: a file differs from its
manifest) and its problem as `error`, so it is listed, never counted.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..records import derived, load_record
from ..runner import TrialSpec
from ..status import ALTERED, FAILED, FINISHED, NOT_COUNTED
from .stats import bootstrap_ci, iqm

LAST_K = 5  # the ablation metric: mean of the last five evaluations
TRIAL_COLUMNS = ["trial", "experiment", "env", "variant", "seed", "status", "error", "wall_time_s", "commit", "diverged", "copied_from",
                 "final_return", "last5_return", "run_dir", "algo", "n_heads", "beta", "record"]
CURVE_COLUMNS = ["step", "mean_return", "std_return", "env", "variant", "seed"]


def _trial_row(s: TrialSpec, rec) -> dict:
    meta = rec.meta or {}
    status = rec.status if not rec.flagged else ALTERED if rec.status == ALTERED else NOT_COUNTED
    error = rec.problem if rec.flagged or rec.meta is None and rec.problems else meta.get("error")
    fields = derived(rec.config if rec.counted else s.config)  # a run not counted: the trial's planned values
    return {"trial": s.trial_id, "experiment": s.experiment, "env": s.env, "variant": s.variant, "seed": s.seed, "status": status,
            "error": error, "wall_time_s": meta.get("wall_time_s", np.nan), "commit": meta.get("commit"),
            "diverged": meta.get("diverged"), "copied_from": meta.get("copied_from"),
            "final_return": np.nan, "last5_return": np.nan, "run_dir": str(s.run_dir),
            "algo": fields["algo"], "n_heads": fields["n_heads"], "beta": fields["beta"], "record": rec}


def load_trials(specs: list[TrialSpec]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(curves: one row per evaluation, trials: one row per trial with status, final return, provenance). `algo`, `n_heads`
    and `beta` come from a counted run's config.yaml (the trial's config for any other): reports read N and beta there,
    not from the variant's name."""
    curves, trials = [], []
    for s in specs:
        rec = load_record(s.run_dir, s.config)
        row = _trial_row(s, rec)
        ev = rec.evaluations if row["status"] == FINISHED else None
        if ev is not None and len(ev):
            row["final_return"] = float(ev["mean_return"].iloc[-1])
            row["last5_return"] = float(ev["mean_return"].iloc[-LAST_K:].mean())
            curves.append(ev.assign(env=s.env, variant=s.variant, seed=s.seed))
        trials.append(row)
    curve_df = pd.concat(curves, ignore_index=True) if curves else pd.DataFrame(columns=CURVE_COLUMNS)
    return curve_df, pd.DataFrame(trials, columns=TRIAL_COLUMNS)  # no trials: still every column, so a report over none renders


def summarise(trials: pd.DataFrame, value: str = "final_return") -> pd.DataFrame:
    """Per (env, variant): trials finished/failed, mean, 95% bootstrap CI, IQM and best of `value`."""
    rows = []
    for (env, variant), g in trials.groupby(["env", "variant"], sort=False):
        v = g.loc[g.status == FINISHED, value].dropna().to_numpy()
        lo, hi = bootstrap_ci(v)
        rows.append({"env": env, "variant": variant, "finished": len(v), "failed": int((g.status == FAILED).sum()),
                     "mean": float(v.mean()) if len(v) else np.nan, "ci_low": lo, "ci_high": hi,
                     "iqm": iqm(v), "best": float(v.max()) if len(v) else np.nan})
    return pd.DataFrame(rows)


def last_k_scores(curves: pd.DataFrame, trials: pd.DataFrame) -> pd.DataFrame:
    """The ablation metric per finished run (mean of the last LAST_K evaluations), as `evidence.run_scores`' frame, with
    `norm` equal to the raw score (one env: a rank test needs no scale)."""
    scores = []
    for r in trials[trials.status == FINISHED].itertuples():
        c = curves[(curves.env == r.env) & (curves.variant == r.variant) & (curves.seed == r.seed)]
        if len(c):
            scores.append({"env": r.env, "variant": r.variant, "seed": r.seed, "score": float(r.last5_return), "norm": float(r.last5_return)})
    return pd.DataFrame(scores, columns=["env", "variant", "seed", "score", "norm"])


def by_variant(trials: pd.DataFrame, key: str) -> dict[str, float]:
    """variant -> its `key` (n_heads or beta) as `load_trials` read it from the runs' config.yaml, in the variants' order
    (variants whose config has no such value are left out)."""
    if not len(trials):
        return {}
    return {v: g[key].iloc[0] for v, g in trials.dropna(subset=[key]).groupby("variant", sort=False)}


def config_value(config: dict | None, dotted: str):
    """`algo.n_heads` of a config dict; None where absent."""
    node = config
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node
