"""`<out>/sweep_<name>.md`, its figure and a CSV of every trial, read back from the study and its run dirs. The axis, its
scale, its reference lines and the values tried first come from the sweep's space; nothing here knows a sweep by name."""

from __future__ import annotations

import math
import numbers
from pathlib import Path

import numpy as np
import pandas as pd

from harness.history import read_run_info
from harness.report import provenance_block, writer
from harness.report.spec import Rendered
from harness.report.text import fmt as _fmt
from harness.status import FINISHED, NOT_COUNTED

from .study import LAST_K, SweepSettings, record_path, resolve_run_dir

COLUMNS = ["number", "state", "value", "last_intermediate", "seed_values", "duration_s", "run_dirs", "note"]
TRIAL_NOT_COUNTED = "NOT_COUNTED"  # the Optuna state column's word for a trial whose runs fail a check of harness.records, or were trained with another swept value


def _note(t) -> str:
    """What the table says of a trial beside its numbers: its error, surplus, stale, pruned, retry."""
    note = t.user_attrs.get("error", "")
    if t.user_attrs.get("surplus"):
        note = "surplus: beyond the requested trial count, not run"
    elif t.state.name == "FAIL" and not note and "lost" in t.user_attrs:
        note = f"its job was lost ({t.user_attrs['lost']}); the next launch queues its value again"
    elif t.state.name == "FAIL" and not note:
        note = "stale (its worker died); queued again"
    if t.state.name == "PRUNED":  # Optuna stores the last intermediate value as a pruned trial's value
        last = t.intermediate_values[max(t.intermediate_values)] if t.intermediate_values else None
        note = f"pruned at step {max(t.intermediate_values)}; last reported value {last:.1f}" if last is not None else "pruned"
    if "failed_trial" in t.system_attrs:
        note = (note + "; " if note else "") + f"retry of #{t.system_attrs['failed_trial']}"
    return note


def trials_frame(study, settings: SweepSettings) -> pd.DataFrame:
    """One row per Optuna trial: number, swept value, objective, per-seed values, state, duration, run dirs, note. The run
    dirs are resolved against the studies folder, wherever the command runs."""
    param = settings.space.param
    rows = []
    for t in study.get_trials(deepcopy=False):
        iv = t.intermediate_values
        rows.append({"number": t.number, param: t.user_attrs.get(param, t.params.get(param, np.nan)), "state": t.state.name,
                     "value": t.value if t.value is not None and t.state.name == "COMPLETE" else np.nan,
                     "last_intermediate": iv[max(iv)] if iv else np.nan, "seed_values": t.user_attrs.get("seed_values", []),
                     "duration_s": t.duration.total_seconds() if t.duration is not None else np.nan,
                     "run_dirs": [str(resolve_run_dir(d, settings)) for d in t.user_attrs.get("run_dirs", [])], "note": _note(t)})
    return pd.DataFrame(rows, columns=[COLUMNS[0], param, *COLUMNS[1:]])


def _select(config: dict | None, key: str):
    node = config
    for part in key.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return node


def _same(a, b) -> bool:
    if isinstance(a, numbers.Real) and isinstance(b, numbers.Real) and not isinstance(a, bool):
        return bool(np.isclose(a, b, rtol=1e-12, atol=0))
    return a == b


def _shown(v) -> str:
    return "none" if v is None else f"{v:g}" if isinstance(v, numbers.Real) and not isinstance(v, bool) else str(v)


def _run_problems(rec, r, key: str, param: str) -> list[str]:
    """A run's problems: its files' (harness.records), and a swept value in its config.yaml that is not its trial's."""
    mine = list(rec.problems)
    value = _select(rec.config, key)
    if rec.config is not None and not pd.isna(r[param]) and not _same(value, r[param]):
        mine.append(f"config.yaml: {key}={_shown(value)}, but the study's trial #{r.number} is {param}={_shown(r[param])}")
    return mine


def check_runs(trials: pd.DataFrame, settings: SweepSettings) -> tuple[pd.DataFrame, list[str]]:
    """Each trial's run dirs, read once (`harness.records.load_record`): (one row per run for the provenance block, one line
    per run not counted). A run not counted (a problem in its files, or its config.yaml's swept value is not the trial's)
    makes its trial TRIAL_NOT_COUNTED in `trials` (changed in place): its objective is left out of the best and the figure."""
    from harness.records import load_record

    key, param = settings.space.key, settings.space.param
    rows, lines = [], []
    for i, r in trials.iterrows():
        problems = []
        for d in r.run_dirs:
            rec = load_record(d)
            mine = _run_problems(rec, r, key, param)
            meta = rec.meta or {}
            rows.append({"status": NOT_COUNTED if mine and rec.status == FINISHED else rec.status, "commit": meta.get("commit"),
                         "wall_time_s": meta.get("wall_time_s", np.nan), "run_dir": str(d), "record": rec})  # its versions and machine
            lines += [f"- `{d}` (trial #{r.number}): {'; '.join(mine)}"] if mine else []
            problems += mine
        if problems and r.state in ("COMPLETE", "PRUNED"):
            trials.loc[i, ["state", "value"]] = [TRIAL_NOT_COUNTED, np.nan]
            trials.loc[i, "note"] = (str(r.note) + "; " if r.note else "") + "not counted: " + problems[0]
    return pd.DataFrame(rows, columns=["status", "commit", "wall_time_s", "run_dir", "record"]), lines


# --- the figure -----------------------------------------------------------------------------------------------------
def _placeable(v, log: bool) -> bool:
    return isinstance(v, numbers.Real) and math.isfinite(v) and (v > 0 or not log)


def _on_axis(frame: pd.DataFrame, param: str, log: bool, placeable: bool = True) -> pd.DataFrame:
    """The rows whose swept value the axis can (or, with placeable=False, cannot) place."""
    return frame[frame[param].map(lambda v: _placeable(v, log) == placeable).astype(bool)]


def _draw_trials(ax, done: pd.DataFrame, pruned: pd.DataFrame, settings: SweepSettings, log: bool) -> None:
    """Seeds as dots, trials as points (a grid: their means joined by a line), pruned trials as crosses."""
    param, grid = settings.space.param, settings.space.grid
    on_axis = _on_axis(done, param, log)
    for r in on_axis.itertuples():
        ax.scatter([getattr(r, param)] * len(r.seed_values), r.seed_values, color="C0", alpha=0.35, s=12)
    if grid is not None:
        order = sorted(on_axis[param].unique())
        agg = on_axis.groupby(param).value.mean().reindex(order)
        ax.plot(agg.index, agg.values, "o-", color="C0", label="mean over seeds (dots: seeds)")
        ax.set_xticks(order, [f"{v:g}" for v in order])
    else:
        ax.scatter(on_axis[param], on_axis.value, color="C0", s=40, label="trial (mean over seeds; dots: seeds)", zorder=3)
    pruned = _on_axis(pruned, param, log)
    if len(pruned):
        ax.scatter(pruned[param], pruned.last_intermediate, marker="x", color="C3", label="pruned (last reported value)")


def _draw_lines(ax, done: pd.DataFrame, settings: SweepSettings, log: bool) -> None:
    """Trials at a value the axis cannot place (beta = 0 on a log axis) as horizontal lines; the space's references."""
    space = settings.space
    for r in _on_axis(done, space.param, log, placeable=False).itertuples():
        value = getattr(r, space.param)
        meaning = f" ({space.labels[value]})" if value in space.labels else ""
        ax.axhline(r.value, color="C2", linestyle="--", label=f"{space.param} = {_shown(value)}{meaning}: {r.value:.1f}")
    for value, label in space.axis.get("references", ()):
        ax.axvline(value, color="0.4", linestyle=":", label=label or f"{space.param} = {value:g}")


def figure(trials: pd.DataFrame, settings: SweepSettings):
    """The objective against the swept value (a matplotlib figure; the reports' writer saves it)."""
    from harness.report.figures import pyplot

    plt = pyplot()

    space = settings.space
    log = space.axis.get("scale") == "log"
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    if log:  # before the points: a grid's ticks are set on the scale they will be read on
        ax.set_xscale("log")
    _draw_trials(ax, trials[trials.state == "COMPLETE"], trials[trials.state == "PRUNED"], settings, log)
    _draw_lines(ax, trials[trials.state == "COMPLETE"], settings, log)
    ax.set_xlabel(space.axis.get("label", space.key))
    ax.set_ylabel("objective: mean of last 5 evaluations")
    ax.set_title(f"{space.title}, {settings.env}, budget {settings.budget}", fontsize=9)
    ax.legend(fontsize=7)
    return fig


# --- the report -----------------------------------------------------------------------------------------------------
def _facts(trials: pd.DataFrame, settings: SweepSettings, runs: pd.DataFrame) -> list[str]:
    space = settings.space
    counts = trials.state.value_counts().to_dict()
    lines = [f"- study `{settings.study_name}` in `{settings.storage}`; env `{settings.env}`; {settings.trials} trials requested, "
             f"{settings.seeds} seed(s) per trial (the same seeds 0..{settings.seeds - 1} for every trial, a paired comparison)",
             f"- trial states: {', '.join(f'{k.lower()} {v}' for k, v in sorted(counts.items()))}",
             f"- swept: {space.describe()}",
             f"- base config: `{' '.join(space.base)}`; pruner `{settings.pruner if space.grid is None else 'none (grid)'}`"]
    if settings.overrides:
        lines.append(f"- the command's overrides, in every run: `{' '.join(settings.overrides)}`")
    return [*lines, "- objective (the paper's Fig. 3 metric): mean of the last five evaluations of each seed, averaged over seeds"
            + _short_runs_note(runs)]


def _short_runs_note(runs: pd.DataFrame) -> str:
    """Where the runs have five evaluations or fewer, the objective is the mean of all of them, step 0's included: said."""
    lengths = [len(r.evaluations) for r in runs.record if r is not None and r.counted and r.evaluations is not None]
    if not lengths or min(lengths) > LAST_K:
        return ""
    return (f"; these runs have {min(lengths)}{'' if min(lengths) == max(lengths) else f' to {max(lengths)}'} evaluations, "
            f"so it is the mean of {'all of them' if max(lengths) <= LAST_K else 'the last five or all'}, the untrained step 0 included")


def _best(done: pd.DataFrame, settings: SweepSettings) -> list[str]:
    if done.empty:
        return ["No trial completed.\n"]
    param = settings.space.param
    best = done.loc[done.value.idxmax()]
    spread = np.mean([np.std(v) for v in done.seed_values if len(v) > 1]) if settings.seeds > 1 else np.nan
    note = (f"The mean seed-to-seed spread (std) within a trial is {_fmt(spread)}; differences between trials smaller than that "
            "are not evidence. " if np.isfinite(spread) else "With one seed per trial there is no spread to judge differences by. ")
    return ["## Best", "",
            f"Best {param} = **{_shown(best[param])}** with objective **{best.value:.1f}** (seeds: "
            f"{', '.join(f'{v:.1f}' for v in best.seed_values)}; trial #{int(best.number)}).", "",
            "## What this budget supports", "",
            note + f"At the `{settings.budget}` budget the ranking says which {param} learns fastest early in training, "
            "not which is best at the paper's 1M steps.", ""]


def _table(trials: pd.DataFrame, param: str) -> list[str]:
    lines = [f"| # | {param} | objective | per seed | state | duration (s) | note |", "|---|---|---|---|---|---|---|"]
    for r in trials.itertuples():
        value = getattr(r, param)
        lines.append(f"| {r.number} | {'' if pd.isna(value) else _shown(value)} | {_fmt(r.value)} | "
                     f"{', '.join(f'{v:.1f}' for v in r.seed_values)} | {r.state.lower()} | {_fmt(r.duration_s, 0)} "
                     f"| {str(r.note).replace('|', '/')[:160]} |")
    return lines


def dashboard_arg(url: str) -> str:
    """What optuna-dashboard takes for the study's storage: an RDB URL as it is, a journal file by its path."""
    from .storage import is_journal, journal_path

    return str(journal_path(url)) if is_journal(url) else url


def render(study, settings: SweepSettings, run_info: dict) -> tuple[str, Rendered]:
    """(output name, the report): markdown, the figure and every trial as CSV, drawn from the study and its runs; no file
    is written here (`write_report` writes it with the reports' one writer)."""
    param = settings.space.param
    trials = trials_frame(study, settings)
    runs, not_counted = check_runs(trials, settings)
    csv_rel, fig_rel = f"sweeps/{settings.study_name}.csv", f"figures/sweep_{settings.sweep}.png"
    run_info = {"history": read_run_info(record_path(settings)).get("history", []), "record": record_path(settings).name,
                **run_info}  # its launches: the sittings, from the study's own record
    lines = [provenance_block(f"Sweep: {settings.space.title}", settings.budget, runs, run_info, _facts(trials, settings, runs), unit="seed runs",
                              targets=(settings.study_name,)),
             *_best(trials[trials.state == "COMPLETE"], settings)]
    if not_counted:
        lines += ["## Runs not counted", "", "Their trials' objectives are left out of the best and the figure:", "", *not_counted, ""]
    lines += [f"![objective against {param}]({fig_rel})", "", "## All trials", "", *_table(trials, param),
              "", f"Every trial as CSV: `{csv_rel}`. Open the study in optuna-dashboard: "
              f"`pip install optuna-dashboard && optuna-dashboard {dashboard_arg(settings.storage)}`.", ""]
    return f"sweep_{settings.sweep}", Rendered("\n".join(lines), {csv_rel: trials.to_csv(index=False), fig_rel: figure(trials, settings)})


def write_report(study, settings: SweepSettings, out: Path, run_info: dict) -> Path:
    """Render the sweep's report and write it (every path checked first, the markdown last); returns its path."""
    return writer.write(Path(out), [render(study, settings, run_info)])[0]
