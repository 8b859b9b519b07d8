"""Sections more than one report kind shows: the summary table, failed and uncounted runs, diverged runs, the Holm line,
the exact test's wording, and the header's notes an experiment declares. Pure functions of frames and configs."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..rundir import DIVERGENCE_RULE
from ..status import FINISHED, SAYS_FINISHED_NOT_COUNTED
from . import stats
from .loader import config_value
from .text import fmt

EXACT_RULE = ("decided by an exact two-sided rank test at alpha = 0.05 (`harness/report/evidence.py`): on one env, Mann-Whitney U "
              "of X's runs against Y's; over several envs, the sum of the per-env U with runs permuted within each env, its null "
              "distribution counted exactly (no sampling). **Supported** when p <= 0.05 and P(X > Y) > 0.5, **contradicted** when "
              "p <= 0.05 and P(X > Y) < 0.5, **undecided** otherwise. P(X > Y), the probability that a run of X scores higher than a "
              "run of Y, with its 95% stratified bootstrap CI, is the effect size beside it (rliable's definition); it plays no part "
              "in the verdict, so no bootstrap seed can move one.")


def summary_table(summary: pd.DataFrame, value_name: str) -> str:
    lines = [f"| env | variant | finished / failed | mean {value_name} | 95% CI | IQM | best trial |", "|---|---|---|---|---|---|---|"]
    for r in summary.itertuples():
        lines.append(f"| {r.env} | {r.variant} | {r.finished} / {r.failed} | {fmt(r.mean)} | [{fmt(r.ci_low)}, {fmt(r.ci_high)}] "
                     f"| {fmt(r.iqm)} | {fmt(r.best)} |")
    return "\n".join(lines)


def _cell(text, width: int) -> str:
    return str(text or "").replace("|", "/")[:width]


def failures_section(trials: pd.DataFrame) -> str:
    """The trials not counted: failed or missing ones, then (their own section) runs that say finished but fail a check of
    `harness.records`, each with its one-line problem."""
    flagged = trials.status.isin(SAYS_FINISHED_NOT_COUNTED)
    bad, out = trials[(trials.status != FINISHED) & ~flagged], trials[flagged]
    lines = []
    if not bad.empty:
        lines += ["## Failed or missing trials", "", "| trial | status | error |", "|---|---|---|"]
        lines += [f"| `{r.run_dir}` | {r.status} | {_cell(r.error, 200)} |" for r in bad.itertuples()]
    if not out.empty:
        lines += ["" if lines else None, "## Runs not counted", "",
                  "These runs say they finished, but a file does not hold what a finished run of this trial writes (or no longer "
                  "matches the sha256 its run recorded): no number above comes from them.", "",
                  "| trial | status | problem |", "|---|---|---|"]
        lines += [f"| `{r.run_dir}` | {r.status} | {_cell(r.error, 300)} |" for r in out.itertuples()]
    return "\n".join(x for x in lines if x is not None) + "\n" if lines else ""


def diverged_section(trials: pd.DataFrame) -> str:
    # counted runs only: an altered run's meta.json (its `diverged` included) is not believed, and is listed as altered instead
    bad = [r for r in trials.itertuples() if isinstance(getattr(r, "diverged", None), dict) and r.status == FINISHED]
    if not bad:
        return f"No run was flagged as diverged ({DIVERGENCE_RULE})\n"
    lines = ["## Diverged runs", "", DIVERGENCE_RULE, "", "| trial | step | q_mean | bound |", "|---|---|---|---|"]
    for r in bad:
        lines.append(f"| `{r.run_dir}` | {r.diverged['step']} | {r.diverged['q_mean']:.3g} | {r.diverged['bound']:.3g} |")
    return "\n".join(lines) + "\n"


def holm_lines(decided: dict[str, float], what: str) -> list[str]:
    """The Holm-Bonferroni adjustment over the claims a report decides by a p-value (`decided`: claim -> p), and which of
    its verdicts survive it at alpha = 0.05."""
    if not decided:
        return []
    adjusted = stats.holm(decided)
    cells = "; ".join(f"{k}: p = {decided[k]:.3g}, Holm {adjusted[k]:.3g} ({'survives' if adjusted[k] <= stats.ALPHA else 'does not survive'})"
                      for k in decided)
    kept = [k for k in decided if adjusted[k] <= stats.ALPHA]
    claims = "the 1 claim" if len(decided) == 1 else f"the {len(decided)} claims"  # one claim: Holm is its own p
    return [f"- **Holm over {claims} {what}** (family-wise error rate <= 0.05): {cells}. "
            + (f"Significant after the correction: {', '.join(kept)}." if kept else "None is significant after the correction.")]


def poi_text(iv) -> str:
    from .evidence import MIN_RUNS

    if iv is None:
        return "n/a"
    if not np.isfinite(iv.low):
        return f"{iv.point:.2f} (no CI: fewer than {MIN_RUNS} runs)"
    return f"{iv.point:.2f} [{iv.low:.2f}, {iv.high:.2f}]"


def exact_text(c, x: str, y: str) -> str:
    """'p = 0.019 (U = 3.0, 5 v 5 runs), P(x > y) = 0.18 [0.00, 0.40]' for an `evidence.ExactClaim`."""
    return f"p = {c.pvalue:.3g} (U = {c.statistic:g}, {c.runs[0]} v {c.runs[1]} runs), P({x} > {y}) = {poi_text(c.poi)}"


# --- the header's notes (an experiment's `notes`) -----------------------------------------------------------------------
def _algos(trials: pd.DataFrame) -> set:
    return set(trials.algo.dropna()) if "algo" in trials else set()


def _key_note(note, trials: pd.DataFrame) -> list[str]:
    """`{value}` and `{runs}`: the runs of `note.algo` (by their stored config.yaml) grouped by their `note.key`."""
    groups: dict[str, int] = {}
    for r in trials.itertuples():
        stored = r.record.config if r.record is not None else None
        if stored is None or r.algo != note.algo:
            continue
        value = config_value(stored, f"algo.{note.key}")
        value = note.get("missing") if value is None else value
        groups[str(value)] = groups.get(str(value), 0) + 1
    return [f"- {note.text.format(value=v, runs=n)}" for v, n in groups.items()]


def note_lines(notes, trials: pd.DataFrame, run_keys_line: str | None = None) -> list[str]:
    """The header lines an experiment declares (`notes`), in its order: a plain note where a trial of its algorithm is in the
    report, a note with a `key` once per value the runs stored, and `{run_keys: true}` where the run keys' line goes."""
    lines: list[str] = []
    for note in notes or []:
        if note.get("run_keys"):
            lines += [run_keys_line] if run_keys_line else []
        elif note.get("key"):
            lines += _key_note(note, trials)
        elif note.algo in _algos(trials):
            lines.append(f"- {note.text}")
    return lines
