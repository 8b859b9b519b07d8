"""`<out>/sweep_<name>.md`, its figure and a CSV of every trial, read back from the study and its run dirs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from harness.io import atomic_write_text
from harness.report import provenance_block
from harness.report.text import fmt as _fmt

from .spaces import GOOD_START_BETA
from .study import SweepSettings


def trials_frame(study, settings: SweepSettings) -> pd.DataFrame:
    """One row per Optuna trial: number, swept value, objective, per-seed values, state, duration, note."""
    param = settings.space.param
    rows = []
    for t in study.get_trials(deepcopy=False):
        last = t.intermediate_values[max(t.intermediate_values)] if t.intermediate_values else np.nan
        note = t.user_attrs.get("error", "")
        if t.user_attrs.get("surplus"):
            note = "surplus: beyond the requested trial count, not run"
        elif t.state.name == "FAIL" and not note:
            note = "stale (its worker died); queued again"
        if t.state.name == "PRUNED":  # Optuna stores the last intermediate value as a pruned trial's value
            note = f"pruned at step {max(t.intermediate_values)}; last reported value {last:.1f}" if t.intermediate_values else "pruned"
        if "failed_trial" in t.system_attrs:
            note = (note + "; " if note else "") + f"retry of #{t.system_attrs['failed_trial']}"
        duration = t.duration.total_seconds() if t.duration is not None else np.nan
        rows.append({"number": t.number, param: t.user_attrs.get(param, t.params.get(param, np.nan)), "state": t.state.name,
                     "value": t.value if t.value is not None and t.state.name == "COMPLETE" else np.nan, "last_intermediate": last,
                     "seed_values": t.user_attrs.get("seed_values", []), "duration_s": duration,
                     "run_dirs": t.user_attrs.get("run_dirs", []), "note": note})
    return pd.DataFrame(rows, columns=["number", param, "state", "value", "last_intermediate", "seed_values", "duration_s", "run_dirs", "note"])


NOT_COUNTED = "NOT_COUNTED"  # a trial whose runs fail a check of harness.records, or were trained with another swept value


def check_runs(trials: pd.DataFrame, param: str) -> tuple[pd.DataFrame, list[str]]:
    """Each trial's run dirs, read once (`harness.records.load_record`): (one row per run for the provenance block, one line
    per run not counted). A run not counted (a problem in its files, or its config.yaml's swept value, `algo.<param>`, is not
    the trial's) makes its trial NOT_COUNTED in `trials` (changed in place): its objective is left out of the best and the figure."""
    from harness.records import load_record

    rows, lines = [], []
    for i, r in trials.iterrows():
        problems = []
        for d in r.run_dirs:
            rec = load_record(d)
            meta = rec.meta or {}
            value = getattr(rec, param)
            mine = list(rec.problems)
            if rec.config is not None and not pd.isna(r[param]) and (value is None or not np.isclose(value, float(r[param]), rtol=1e-12, atol=0)):
                mine.append(f"config.yaml: algo.{param}={'none' if value is None else f'{value:g}'}, but the study's trial #{r.number} "
                            f"is {param}={float(r[param]):g}")
            rows.append({"status": "not counted" if mine and rec.status == "finished" else rec.status, "commit": meta.get("commit"),
                         "wall_time_s": meta.get("wall_time_s", np.nan)})
            lines += [f"- `{d}` (trial #{r.number}): {'; '.join(mine)}"] if mine else []
            problems += mine
        if problems and r.state in ("COMPLETE", "PRUNED"):
            trials.loc[i, ["state", "value"]] = [NOT_COUNTED, np.nan]
            trials.loc[i, "note"] = (str(r.note) + "; " if r.note else "") + "not counted: " + problems[0]
    return pd.DataFrame(rows, columns=["status", "commit", "wall_time_s"]), lines


def figure(trials: pd.DataFrame, settings: SweepSettings, path: Path) -> Path:
    from harness.report.figures import plt, save

    param = settings.space.param
    done = trials[trials.state == "COMPLETE"]
    pruned = trials[trials.state == "PRUNED"]
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    if param == "beta":
        zero, pos = done[done.beta == 0], done[done.beta > 0]
        for r in pos.itertuples():
            ax.scatter([r.beta] * len(r.seed_values), r.seed_values, color="C0", alpha=0.35, s=12)
        ax.scatter(pos.beta, pos.value, color="C0", s=40, label="trial (mean over seeds; dots: seeds)", zorder=3)
        if len(pruned):
            ax.scatter(pruned.beta, pruned.last_intermediate, marker="x", color="C3", label="pruned (last reported value)")
        for r in zero.itertuples():
            ax.axhline(r.value, color="C2", linestyle="--", label=f"beta = 0 (no penalty): {r.value:.1f}")
        ax.axvline(GOOD_START_BETA, color="0.4", linestyle=":", label="paper: 1e-6 is a good start")
        ax.set_xscale("log")
        ax.set_xlabel("beta (log scale)")
    else:
        order = sorted(done[param].unique())
        for r in done.itertuples():
            ax.scatter([getattr(r, param)] * len(r.seed_values), r.seed_values, color="C0", alpha=0.35, s=12)
        agg = done.groupby(param).value.mean().reindex(order)
        ax.plot(agg.index, agg.values, "o-", color="C0", label="mean over seeds (dots: seeds)")
        ax.set_xscale("log")
        ax.set_xticks(order, [str(int(v)) for v in order])
        ax.set_xlabel("N (bootstrapped heads)")
    ax.set_ylabel("objective: mean of last 5 evaluations")
    ax.set_title(f"{settings.space.title}, {settings.env}, budget {settings.budget}", fontsize=9)
    ax.legend(fontsize=7)
    return save(fig, path)


def write_report(study, settings: SweepSettings, out: Path, run_info: dict) -> Path:
    param = settings.space.param
    trials = trials_frame(study, settings)
    runs, not_counted = check_runs(trials, param)
    out = Path(out)
    csv_path = out / "sweeps" / f"{settings.study_name}.csv"
    atomic_write_text(csv_path, trials.to_csv(index=False))
    fig_path = figure(trials, settings, out / "figures" / f"sweep_{settings.sweep}.png")
    done = trials[trials.state == "COMPLETE"]
    counts = trials.state.value_counts().to_dict()
    url = settings.storage
    lines = [provenance_block(f"Sweep: {settings.space.title}", settings.budget, runs, run_info, [
        f"- study `{settings.study_name}` in `{url}`; env `{settings.env}`; {settings.trials} trials requested, "
        f"{settings.seeds} seed(s) per trial (the same seeds 0..{settings.seeds - 1} for every trial, a paired comparison)",
        f"- trial states: {', '.join(f'{k.lower()} {v}' for k, v in sorted(counts.items()))}",
        f"- base config: `{' '.join(settings.space.base)}`; pruner `{settings.pruner if settings.space.grid is None else 'none (grid)'}`",
        "- objective (the paper's Fig. 3 metric): mean of the last five evaluations of each seed, averaged over seeds"], unit="seed runs")]
    if done.empty:
        lines.append("No trial completed.\n")
    else:
        best = done.loc[done.value.idxmax()]
        spread = np.mean([np.std(v) for v in done.seed_values if len(v) > 1]) if settings.seeds > 1 else np.nan
        lines += ["## Best", "",
                  f"Best {param} = **{best[param]:g}** with objective **{best.value:.1f}** (seeds: {', '.join(f'{v:.1f}' for v in best.seed_values)}; "
                  f"trial #{int(best.number)}).", ""]
        note = (f"The mean seed-to-seed spread (std) within a trial is {_fmt(spread)}; differences between trials smaller than that "
                "are not evidence. " if np.isfinite(spread) else "With one seed per trial there is no spread to judge differences by. ")
        lines += ["## What this budget supports", "",
                  note + f"At the `{settings.budget}` budget the ranking says which {param} learns fastest early in training, "
                  "not which is best at the paper's 1M steps.", ""]
    if not_counted:
        lines += ["## Runs not counted", "", "Their trials' objectives are left out of the best and the figure:", "", *not_counted, ""]
    lines += [f"![objective against {param}](figures/{fig_path.name})", "",
              "## All trials", "", f"| # | {param} | objective | per seed | state | duration (s) | note |", "|---|---|---|---|---|---|---|"]
    for r in trials.itertuples():
        seeds = ", ".join(f"{v:.1f}" for v in r.seed_values)
        value = getattr(r, param)
        lines.append(f"| {r.number} | {'' if pd.isna(value) else f'{value:g}'} | {_fmt(r.value)} | {seeds} | {r.state.lower()} "
                     f"| {_fmt(r.duration_s, 0)} | {str(r.note).replace('|', '/')[:160]} |")
    lines += ["", f"Every trial as CSV: `{csv_path.relative_to(out)}`. Open the study in optuna-dashboard: "
              f"`pip install optuna-dashboard && optuna-dashboard {url}`.", ""]
    path = out / f"sweep_{settings.sweep}.md"
    atomic_write_text(path, "\n".join(lines))
    return path
