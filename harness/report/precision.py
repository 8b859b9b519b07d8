"""Report kind `precision`: does a low-precision variant's mean return lie within its full-precision twin's
trial-to-trial spread? The yaml pairs them (`pairs: [[low, full], ...]`, by variant key)."""

from __future__ import annotations

from ..status import FINISHED
from . import figures, header
from .loader import LAST_K, summarise
from .sections import failures_section, summary_table
from .spec import Records, Rendered, Spec
from .text import fmt


def _pair_row(trials, env: str, low: str, full: str) -> str:
    def finished(v: str):
        return trials[(trials.env == env) & (trials.variant == v) & (trials.status == FINISHED)].last5_return.dropna()

    f32, b16 = finished(full), finished(low)
    if f32.empty or b16.empty:
        return f"| {env}: {low} vs {full} | n/a | n/a | no finished trials |"
    inside = f32.min() <= b16.mean() <= f32.max()
    return (f"| {env}: {low} vs {full} | {fmt(f32.min())} .. {fmt(f32.max())} | {fmt(b16.mean())} | "
            f"{'yes' if inside else 'no'} ({len(f32)} fp32, {len(b16)} bf16 trials) |")


def render(records: Records, spec: Spec) -> Rendered:
    exp, specs = spec.experiment, records.specs[spec.name]
    curves, trials = records.frames[spec.name]
    summary = summarise(trials, "last5_return")
    envs = list(dict.fromkeys(s.env for s in specs))
    path = f"figures/{spec.output}.png"
    fig = figures.curves(curves, envs, str(exp.get("figure_title") or spec.title))
    parts = [header.block(spec.title, spec.budget, spec.budget_note, records.context, trials, targets=spec.targets),
             f"Objective per trial: the mean of the last {LAST_K} evaluations. The question: does a bf16 variant's mean lie "
             "within the range of its fp32 twin's trials (the fp32 trial-to-trial spread)? Speed-ups are in `bench.md`.", "",
             f"![{exp.get('alt') or spec.title}]({path})", "",
             summary_table(summary, f"return (mean of the last {LAST_K} evaluations)"), "",
             "| pair | fp32 trials (min .. max) | bf16 mean | within the fp32 spread? |", "|---|---|---|---|"]
    present = set(summary.variant) if len(summary) else set()
    for env in envs:
        parts += [_pair_row(trials, env, low, full) for low, full in exp.pairs if low in present]
    parts += ["", "With this few trials, \"within the spread\" means bf16 shows no effect this budget can detect; "
              "it does not prove bf16 is harmless at the paper's scale.", "", failures_section(trials)]
    return Rendered("\n".join(parts).rstrip() + "\n", {path: fig})
