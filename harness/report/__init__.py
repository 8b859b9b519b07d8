"""Reports recomputed from run directories only: the registry of report kinds, and the loader that feeds them.

Nothing here trains: every number is read from `<out>/runs/...` (evaluations.csv, meta.json, profile.json), so a report
can be regenerated at any time with `python -m harness reproduce <name> --report-only`.

A report kind is a module with `render(records, spec) -> Rendered` (markdown and figures, no file I/O), the `TESTS` its
claims may name and the `METRICS` they may compare; an experiment yaml names its kind (`report:`). `spec_for` reads what a
report needs besides its runs (the yaml, its normalisation reference, the budget), `load` reads the runs, and
`writer.write` writes what `render` returned.

Two reports are not drawn from an experiment's runs, and follow the same pattern outside `KINDS`: the benchmark's
(`harness.report.bench.render(result)`) and a sweep's (`sweeps.report.render(study, settings, run_info)`, which reads its
runs through `harness.records` as these do). Each returns a `Rendered`, and `writer.write` writes it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from algorithms.config import ConfigError

from .. import experiment
from ..runner import TrialSpec
from . import ablation, explore, header, precision, returns, runtime, scaling, writer
from .explore_data import load_explore
from .header import BUDGET_NOTE, Context, gather
from .loader import LAST_K, load_trials, summarise
from .sections import failures_section, holm_lines
from .spec import Records, Rendered, Spec

__all__ = ["BUDGET_NOTE", "KINDS", "LAST_K", "Context", "Kind", "Records", "Rendered", "Spec", "failures_section",
           "gather", "holm_lines", "kind_of", "load", "load_trials", "provenance_block", "render", "render_report", "spec_for", "summarise"]


@dataclass(frozen=True)
class Kind:
    """A report kind: its renderer, the tests and metrics its claims may name (and its checks', outside the Holm family),
    whether its records are profiles rather than trials, what the plan checks of it before any work, and how its runs are
    read (trials -> (curves, trials) frames)."""

    render: Callable[[Records, Spec], Rendered]
    tests: dict = field(default_factory=dict)
    metrics: tuple[str, ...] = ()
    check_tests: dict = field(default_factory=dict)
    profiles: bool = False
    check: Callable[[Spec], None] | None = None
    read: Callable = load_trials


_PANELS = Kind(ablation.render, ablation.TESTS, ablation.METRICS)
KINDS: dict[str, Kind] = {
    "returns": Kind(returns.render, returns.TESTS, returns.METRICS, returns.CHECKS),
    "panels": _PANELS,
    "ablation": _PANELS,  # a panel rendered alone
    "grid_curve": _PANELS,
    "runtime": Kind(runtime.render, runtime.TESTS, runtime.METRICS, profiles=True),
    "precision": Kind(precision.render),
    "explore": Kind(explore.render, explore.TESTS, explore.METRICS, check=explore.check, read=load_explore),
    "scaling": Kind(scaling.render, scaling.TESTS, scaling.METRICS, check=scaling.check),
}


def kind_of(name: str) -> Kind:
    """The kind of a report (by the name of the experiment that owns it); an unknown `report:` is one line."""
    entry = experiment.catalogue()[name]
    if entry.kind not in KINDS:
        raise ConfigError(f"{entry.path}: report={entry.kind!r}: unknown report kind; known are {', '.join(KINDS)}")
    return KINDS[entry.kind]


def targets_of(name: str) -> tuple[str, ...]:
    """The reproduce targets whose commands (in reproduce.json) train a report's runs: it, its panels, and `all`."""
    entry = experiment.catalogue()[name]
    return (name, *entry.panels, *((experiment.ALL,) if entry.in_all else ()))


def spec_for(name: str, budget: str, out: Path) -> Spec:
    """What report `name` needs besides its runs, read once: the yamls (resolved at `budget`), references, budget note."""
    entry = experiment.catalogue()[name]
    own = experiment.load(name, budget)
    experiments = {n: (own if n == name else experiment.load(n, budget)) for n in experiment.trained_by(name)}
    references = {n: experiment.reference(str(e.normalisation)) if e.get("normalisation") else None for n, e in experiments.items()}
    bud = experiment.budget_config(budget)
    return Spec(name, entry.kind, entry.title, entry.output, budget, str(Path(out)), own, experiments, references,
                header.budget_note(budget, bud), bool((bud.get("reproduce") or {}).get("separation", False)), targets_of(name))


def load(spec: Spec, trials: dict[str, list[TrialSpec]], context: Context, profiles: dict | None = None) -> Records:
    """The runs of a report, read once (`loader.load_trials`) for each of its experiments."""
    if KINDS[spec.kind].profiles:
        return Records(trials, {}, context, profiles)
    specs = {n: trials.get(n, []) for n in spec.experiments}
    read = KINDS[spec.kind].read
    return Records(specs, {n: read(s) for n, s in specs.items()}, context, profiles)


def render(records: Records, spec: Spec) -> Rendered:
    return KINDS[spec.kind].render(records, spec)


def render_report(name: str, budget: str, out: Path, run_info: dict, trials: dict[str, list[TrialSpec]] | None = None,
                  profiles: dict | None = None) -> Path:
    """Read, render and write one report (`trials`: experiment -> its trials; `profiles`: a runtime report's)."""
    spec = spec_for(name, budget, out)
    records = load(spec, trials or {}, gather(run_info), profiles)
    return writer.write(Path(out), [(spec.output, render(records, spec))])[0]


def fig2_report(specs: list[TrialSpec], budget: str, out: Path, run_info: dict) -> Path:
    return render_report("fig2", budget, out, run_info, {"fig2": specs})


def fig3_report(specs_n: list[TrialSpec], specs_beta: list[TrialSpec], budget: str, out: Path, run_info: dict) -> Path:
    return render_report("fig3", budget, out, run_info, {"fig3_n": specs_n, "fig3_beta": specs_beta})


def precision_report(specs: list[TrialSpec], budget: str, out: Path, run_info: dict) -> Path:
    return render_report("precision", budget, out, run_info, {"precision": specs})


def explore_report(specs: list[TrialSpec], budget: str, out: Path, run_info: dict) -> Path:
    return render_report("explore", budget, out, run_info, {"explore": specs})


def table1_report(results: dict, budget: str, out: Path, run_info: dict, specs: list[TrialSpec] = ()) -> Path:
    return render_report("table1", budget, out, run_info, {"table1": list(specs)}, results)


def provenance_block(title: str, budget: str, trials, run_info: dict, extra: list[str] = (), unit: str = "trials",
                     commits: list[str] | None = None, concurrency: str | None = None, budget_note: str | None = None,
                     targets: tuple[str, ...] = (), metas: list[dict] | None = None) -> str:
    """`header.block` with the context gathered here, for a report outside the registry (a sweep's)."""
    note = BUDGET_NOTE.get(budget, "") if budget_note is None else budget_note
    return header.block(title, budget, note, gather(run_info), trials, list(extra), unit, commits, concurrency, targets, metas)
