"""Report kind `panels` (Fig. 3): one section per panel experiment, one claims check over them all, one Holm family.

Panel kinds (a panel alone renders as a one-panel report):

  ablation    curves of variants that differ in one key (`axis: {key, label, where}`: Fig. 3 left, N), and the summary
              table of the metric (`last5_return`: the mean of a run's last LAST_K evaluations)
  grid_curve  the metric against a grid's value (`grid: {key, label, values}`: Fig. 3 right, beta), one point per value

Tests a claim may name (`panel:` the experiment whose runs it reads):

  rank              a beats b by the exact rank test, where a and b may be the ends of the panel's axis
                    (`{end: largest}`, `{end: smallest}`), in the Holm family
  interior_optimum  the grid value with the highest IQM beats both ends of the grid (an intersection-union test: its p is
                    the larger of the two); in the Holm family
"""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from . import claims as claims_mod
from . import evidence, figures, header
from .claims import Decision, flip
from .loader import LAST_K, config_value, last_k_scores, summarise
from .sections import EXACT_RULE, exact_text, failures_section, holm_lines, note_lines, summary_table
from .spec import Records, Rendered, Spec
from .stats import iqm
from .text import fmt

METRICS = ("last5_return",)


@dataclass(frozen=True)
class Data:
    """Per panel: its experiment, planned trials and frames."""

    spec: Spec
    records: Records

    def scores(self, panel: str) -> pd.DataFrame:
        return last_k_scores(*self.records.frames[panel])

    def axis_values(self, panel: str) -> dict:
        """value -> variant along the panel's axis (its `axis`, or its `grid`), from the trials' planned configs, for the
        variants that match the axis' `where`."""
        exp = self.spec.experiments[panel]
        axis = exp.get("axis") or exp.get("grid")
        where = dict(axis.get("where") or {})
        out = {}
        for s in self.records.specs.get(panel, []):
            if all(config_value(s.config, k) == v for k, v in where.items()):
                value = config_value(s.config, axis.key)
                if value is not None:
                    out[value] = s.variant
        return out


def _label(exp) -> str:
    return str((exp.get("axis") or exp.get("grid")).label)


def _panel_of(claim, data: Data) -> str:
    """The experiment a claim reads: its `panel`, else the report's own (a panel rendered alone)."""
    return claim.get("panel") or data.spec.name


def _pair(claim, values: dict) -> tuple:
    """(a's axis value, b's): `{end: largest}` / `{end: smallest}` of the axis, or a variant key."""
    ends = {"largest": max(values), "smallest": min(values)}
    by_variant = {v: k for k, v in values.items()}
    return tuple(ends[x.end] if not isinstance(x, str) else by_variant.get(x) for x in (claim.a, claim.b))


def rank(claim, data: Data) -> Decision:
    """a beats b on the panel's metric by the exact rank test (one env); `{end: ...}` names an end of the panel's axis."""
    panel = _panel_of(claim, data)
    label, values = _label(data.spec.experiments[panel]), data.axis_values(panel)
    head = f"- ({claim.id}) {claim.text}"
    if len(values) < 2:
        return Decision([f"{head}: undecided (fewer than two {label} at this budget)"])
    hi, lo = _pair(claim, values)
    if hi is None or lo is None:
        return Decision([f"{head}: undecided (not run at this budget)"])
    sc = data.scores(panel)
    on = evidence.envs_of(sc, values[hi], values[lo]) if len(sc) else []
    c = evidence.claim_exact(sc, values[hi], values[lo], on) if on else None
    by = ", ".join(f"{label}={n:g}: {fmt(iqm(sc[sc.variant == v].score))}" for n, v in sorted(values.items())) if len(sc) else "n/a"
    if c is None:
        return Decision([f"{head}: undecided (no finished runs of {label}={hi:g} and {label}={lo:g} yet); IQM of the metric by {label}: {by}"])
    names = (f'{label}={hi:g}', f'{label}={lo:g}')
    take = evidence.what_it_would_take(sc, values[hi], values[lo], on, c, names)
    bound = evidence.rules_out(c, *names)
    return Decision([f"{head}: **{flip(c.verdict, claim)}**. {label}={hi:g} against {label}={lo:g}: "
                     f"{exact_text(c, *names)}; IQM of the metric by {label}: {by}", *([bound] if bound else []), *([take] if take else [])],
                    {f"({claim.id})": c.pvalue})


def _grid_points(data: Data, panel: str) -> tuple[list[str], pd.DataFrame]:
    """The grid's variants in the order of their value that have two finished runs (the ends: the extreme values), and
    the panel's scores."""
    values, sc = data.axis_values(panel), data.scores(panel)
    return [values[k] for k in sorted(values) if len(sc) and (sc.variant == values[k]).sum() >= 2], sc


def _optimum_verdict(best: str, ends: list[str], beats_all: bool) -> tuple[str, str]:
    """(verdict, where the best is): an end that beats every other point contradicts the claim; an interior point that
    beats both ends supports it; anything else is undecided."""
    if best in ends:
        return ("contradicted" if beats_all else "undecided"), f"at the end of the grid, {best}"
    return ("supported" if beats_all else "undecided"), f"at {best}, inside the grid"


def interior_optimum(claim, data: Data) -> Decision:
    """The best grid value (highest IQM) against both ends: supported when it is inside the grid and beats both;
    contradicted when it is an end and beats every other point."""
    panel = _panel_of(claim, data)
    if not data.records.specs.get(panel):
        return Decision([])
    head = f"- ({claim.id}) {claim.text}"
    have, sc = _grid_points(data, panel)
    if len(have) < 3:
        return Decision([f"{head}: undecided (fewer than three {_label(data.spec.experiments[panel])} values with two finished runs)"])
    by_iqm = {v: iqm(sc[sc.variant == v].score) for v in have}
    best = max(by_iqm, key=by_iqm.get)
    ends = [have[0], have[-1]]
    rivals = [v for v in have if v != best] if best in ends else ends
    cs = [evidence.claim_exact(sc, best, o, list(dict.fromkeys(sc.env))) for o in rivals]
    p = max(c.pvalue for c in cs)
    verdict, where = _optimum_verdict(best, ends, all(c.verdict == "supported" for c in cs))
    detail = "; ".join(f"{best} against {o}: {exact_text(c, best, o)}" for o, c in zip(rivals, cs))
    bounds = _bounds(best, rivals, cs) if verdict == "undecided" else []
    return Decision([f"{head}: **{flip(verdict, claim)}** (p = {p:.3g}). The highest IQM is {where}; {detail}", *bounds], {f"({claim.id})": p})


def _bounds(best: str, rivals: list[str], cs: list) -> list[str]:
    """An undecided optimum's bounds: what each comparison of the best point against a rival rules out."""
    return [b for b in (evidence.rules_out(c, best, o) for o, c in zip(rivals, cs)) if b]


TESTS = {"rank": rank, "interior_optimum": interior_optimum}


# --- the panels -------------------------------------------------------------------------------------------------------
def ablation_section(name: str, exp, records: Records) -> tuple[list[str], dict]:
    curves, trials = records.frames[name]
    envs = list(dict.fromkeys(s.env for s in records.specs[name]))
    path = f"figures/{name}.png"
    fig = figures.curves(curves, envs, str(exp.get("figure_title") or exp.title))
    return ([f"## {exp.get('heading') or exp.title}", "", str(exp.get("description") or ""), "",
             f"![{exp.get('alt') or exp.title}]({path})", "",
             summary_table(summarise(trials, "last5_return"), f"return (mean of the last {LAST_K} evaluations)"), ""], {path: fig})


def grid_section(name: str, exp, records: Records, note: str) -> tuple[list[str], dict]:
    curves, trials = records.frames[name]
    grid, label = exp.grid, str(exp.grid.label)
    values = {s.variant: config_value(s.config, grid.key) for s in records.specs[name]}
    summary = summarise(trials, "last5_return")
    summary[label] = summary.variant.map(values)
    summary = summary.sort_values(label)
    path = f"figures/{name}.png"
    mark = dict(exp.mark) if exp.get("mark") else None
    fig = figures.grid_curve(summary, label, str(exp.get("figure_title") or exp.title), mark)
    parts = [f"## {exp.get('heading') or exp.title}", "", str(exp.get("description") or ""), "",
             f"![{exp.get('alt') or exp.title}]({path})", "",
             f"| {label} | finished / failed | mean | 95% CI | IQM | best |", "|---|---|---|---|---|---|"]
    for r in summary.itertuples():
        parts.append(f"| {getattr(r, label):g} | {r.finished} / {r.failed} | {fmt(r.mean)} | [{fmt(r.ci_low)}, {fmt(r.ci_high)}] "
                     f"| {fmt(r.iqm)} | {fmt(r.best)} |")
    if summary["mean"].notna().any():
        best = summary.loc[summary["mean"].idxmax()]
        parts += ["", f"Highest mean here: {label} = {best[label]:g} ({fmt(best['mean'])}). " + note]
    return parts + [""], {path: fig}


def _panel(name: str, spec: Spec, records: Records) -> tuple[list[str], dict]:
    if not records.specs.get(name):
        return [], {}
    exp = spec.experiments[name]
    return grid_section(name, exp, records, spec.budget_note) if exp.report == "grid_curve" else ablation_section(name, exp, records)


def _separation(spec: Spec, records: Records, data: Data) -> tuple[list[str], dict]:
    """"When do the curves separate?" for each claim that asks (`separation: true`) and whose pair this budget has."""
    from . import separation

    lines, files = [], {}
    for c in spec.experiment.get("claims") or []:
        panel = _panel_of(c, data)
        if not c.get("separation") or not records.specs.get(panel):
            continue
        label, values = _label(spec.experiments[panel]), data.axis_values(panel)
        hi, lo = _pair(c, values) if len(values) >= 2 else (None, None)
        if hi is None or lo is None:
            continue
        envs = list(dict.fromkeys(s.env for s in records.specs[panel]))
        part, figs = separation.section(records.frames[panel][0], [(f"({c.id}) {label}={hi:g} beats {label}={lo:g}", values[hi], values[lo])],
                                        envs, spec.output)
        lines += part
        files.update(figs)
    return lines, files


def claims_section(spec: Spec, data: Data) -> list[str]:
    exp = spec.experiment
    intro = str(exp.get("claims_intro") or "On the metric (the mean of the last evaluations, one env), {exact_rule}")
    lines, family = claims_mod.decide(exp.get("claims"), TESTS, data)
    return ["## Claims check", "", intro.format(exact_rule=EXACT_RULE), "", *lines,
            *holm_lines(family, "this report tests exactly"), "", spec.budget_note, ""]


def render(records: Records, spec: Spec) -> Rendered:
    names = [n for n in spec.experiments if n in records.frames]
    trials = records.all_trials(names)
    every = [s for n in names for s in records.specs[n]]
    envs = ", ".join(dict.fromkeys(s.env for s in every))  # the paper's Fig. 3 is on Ant; a budget picks
    exp = spec.experiment
    parts = [header.block(spec.title.format(envs=envs), spec.budget, spec.budget_note, records.context, trials,
                          note_lines(exp.get("notes"), trials), targets=spec.targets)]
    files: dict = {}
    for name in names:
        lines, figs = _panel(name, spec, records)
        parts += lines
        files.update(figs)
    data = Data(spec, records)
    parts += claims_section(spec, data)
    if spec.separation:
        lines, figs = _separation(spec, records, data)
        parts += lines
        files.update(figs)
    parts.append(failures_section(trials))
    return Rendered("\n".join(parts).rstrip() + "\n", files)
