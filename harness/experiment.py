"""Experiments are data: every `conf/experiment/<name>.yaml` is found by its name, with no registration in code.

A yaml says what it is:

    title:   the report's title (for people; `reproduce --help` lists it)
    report:  its report kind (`harness.report.KINDS`: returns, n_ablation, beta_curve, panels, runtime, precision, explore)
    output:  the report's file name (`<output>.md`, `figures/<output>*.png`); default: the yaml's name
    in_all:  true for the experiments `reproduce all` runs
    panels:  (a `panels` report) the experiments whose runs it shows, one section each, under one claims check

and what it runs: `variants` (key: overrides; the key is the variant's name in every table, never parsed), `envs`,
`seeds`, `first_seed` (the seeds are first_seed .. first_seed + seeds - 1; default 0), `run_keys` (overrides every variant
gets after its own), `grid` (one variant per value of one key), `outside` (variants of an outside library, added where
the budget names them), `variants_on` (env: the variants run there), `run_first`, and for the report its `claims`
(`harness.report.claims`) and its `normalisation` reference (`conf/reference/<name>.yaml`).

Experiments and references of your own can live outside the package: point `HARNESS_EXTRA_CONF` at a folder laid out
like `harness/conf` (`experiment/*.yaml`, `reference/*.yaml`, and `algo/*.yaml`, `env/*.yaml` for the config groups;
several folders separated by `:`). They join the catalogue beside the shipped ones (a name that clashes with a shipped
one is refused, for every kind of file, naming both files). Every file is read through `harness.config.load_yaml`: one
that is not YAML, or holds a list where a mapping belongs, is one line naming it.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from algorithms.config import ConfigError

from .config import CONF_DIR, EXTRA_CONF, check_budget, conf_dirs, conf_files, load_yaml

EXPERIMENT_DIR = CONF_DIR / "experiment"
REFERENCE_DIR = CONF_DIR / "reference"
ALL = "all"
EXTRA = EXTRA_CONF




def _algo_note(name: str) -> str:
    """`${algo_note:NAME}` in an experiment yaml: a note of `algorithms.notes` (torch-free), quoted in a report's header."""
    from algorithms import notes

    if not isinstance(getattr(notes, name, None), str):
        raise ConfigError(f"${{algo_note:{name}}}: not a note of algorithms/notes.py")
    return getattr(notes, name)


OmegaConf.register_new_resolver("algo_note", _algo_note, replace=True)


@dataclass(frozen=True)
class Entry:
    """What a yaml says of itself, read without a budget: enough to list it, find its report and build the plan."""

    name: str
    title: str
    kind: str
    output: str
    in_all: bool
    panels: tuple[str, ...]
    path: Path


EXPERIMENT_FILE = "a mapping of title, report, variants, envs, claims ... (harness/experiment.py)"


def _entry(path: Path) -> Entry:
    raw = load_yaml(path, EXPERIMENT_FILE)
    title = raw.get("title")
    kind = raw.get("report")
    if not isinstance(title, str) or not title:
        raise ConfigError(f"{path}: title: missing; every experiment names its report's title (title: \"...\")")
    if not isinstance(kind, str) or not kind:
        raise ConfigError(f"{path}: report: missing; every experiment names its report kind (e.g. report: returns)")
    output = str(raw.get("output") or path.stem)
    if not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", output):
        raise ConfigError(f"{path}: output={output!r}: allowed is a file name of letters, digits and - _ .")
    return Entry(path.stem, title, kind, output, bool(raw.get("in_all", False)), tuple(str(p) for p in raw.get("panels") or ()), path)


def catalogue() -> dict[str, Entry]:
    """Every experiment yaml by name: those `reproduce all` runs first, then the others, by name. Read again whenever a
    file of the folders changes."""
    files = tuple((p, p.stat().st_mtime_ns) for d in conf_dirs() for p in sorted((d / "experiment").glob("*.yaml")))
    return _catalogue(files)


def _entries(files: tuple[tuple[Path, int], ...]) -> list[Entry]:
    entries: dict[str, Entry] = {}
    for path, _ in files:
        if path.stem in entries or path.stem == ALL:
            raise ConfigError(f"{path}: experiment {path.stem!r} is already {entries[path.stem].path if path.stem in entries else 'a target'}; "
                              "choose another name")
        entries[path.stem] = _entry(path)
    return list(entries.values())


@functools.cache
def _catalogue(files: tuple[tuple[Path, int], ...]) -> dict[str, Entry]:
    entries = _entries(files)
    by_name = {e.name: e for e in entries}
    for e in entries:
        missing = [p for p in e.panels if p not in by_name]
        if missing:
            raise ConfigError(f"{e.path}: panels: {missing[0]!r} is not an experiment; known are {', '.join(by_name)}")
    outputs: dict[str, str] = {}
    for e in entries:
        owner = report_of(e.name, by_name)
        if outputs.setdefault(e.output, owner) != owner:
            raise ConfigError(f"{e.path}: output={e.output!r}: already the output of {outputs[e.output]}; each report has its own "
                              "output name (a new experiment would overwrite the other's report)")
    return {e.name: e for e in sorted(entries, key=lambda e: (not e.in_all, e.name))}


def report_of(name: str, entries: dict[str, Entry] | None = None) -> str:
    """The experiment whose report shows `name`'s runs: the `panels` report that lists it, else itself."""
    entries = catalogue() if entries is None else entries
    return next((e.name for e in entries.values() if name in e.panels), name)


def targets() -> list[str]:
    """What `reproduce` takes: every experiment by name, and `all`, in the order `--help` lists them."""
    names = list(catalogue())
    first = [n for n in names if catalogue()[n].in_all]
    return [*first, ALL, *[n for n in names if n not in first]]


def check_target(target: str) -> None:
    if target not in targets():
        raise ConfigError(f"reproduce {target!r}: no such experiment; known are {', '.join(targets())} "
                          f"(each a file in {', '.join(str(d / 'experiment') for d in conf_dirs())})")


def reports_of(target: str) -> list[str]:
    """The reports a target writes (by the name of the experiment that owns each), in catalogue order."""
    check_target(target)
    names = [n for n, e in catalogue().items() if e.in_all] if target == ALL else [target]
    return list(dict.fromkeys(report_of(n) for n in names))


def trained_by(report: str) -> list[str]:
    """The experiments whose trials (or profiles) a report shows: its panels, or itself."""
    return list(catalogue()[report].panels) or [report]


def experiments_of(target: str) -> list[str]:
    """The experiments a target trains: those of every report it writes (a panel alone: that panel)."""
    check_target(target)
    if target != ALL and not catalogue()[target].panels:
        return [target]
    return [n for r in reports_of(target) for n in trained_by(r)]


def help_lines() -> list[str]:
    """`  name   title` for every target, for `reproduce --help`."""
    width = max(len(n) for n in targets())
    lines = []
    for name in targets():
        if name == ALL:
            members = ", ".join(n for n, e in catalogue().items() if e.in_all)
            lines.append(f"  {name:<{width}}  {members}")
        else:
            e = catalogue()[name]
            part = f" (shown in {report_of(name)}.md)" if report_of(name) != name else ""
            title = re.sub(r"\s*\(\{\w+\}\)|\{\w+\}", "", e.title)  # a placeholder the report fills (its envs)
            lines.append(f"  {name:<{width}}  {title}{part}")
    return lines


def _budget(budget: str) -> DictConfig:
    check_budget(budget)
    return load_yaml(CONF_DIR / "budget" / f"{budget}.yaml", "a budget: a mapping of its steps and plans")


def _grid_variants(exp: DictConfig) -> None:
    """One variant per grid value, `<label>=<value>`: the base overrides and `<key>=<value>`; the grid's two ends run first
    unless the yaml says otherwise (an interior optimum needs both ends; a sitting cut short keeps them)."""
    grid = exp.grid
    values = list(grid["values"])
    exp.variants = {f"{grid.label}={v:g}": [*exp.get("base", []), f"{grid.key}={v}"] for v in values}
    if not exp.get("run_first"):
        exp.run_first = [f"{grid.label}={v:g}" for v in (min(values), max(values))]


def load(name: str, budget: str) -> DictConfig:
    """`conf/experiment/<name>.yaml` resolved against `conf/budget/<budget>.yaml`, its variants complete: the grid's
    points, the budget's outside references, and each variant's overrides followed by the experiment's `run_keys`."""
    exp = load_yaml(catalogue()[name].path, EXPERIMENT_FILE)
    merged = OmegaConf.merge({"budget": _budget(budget)}, {"experiment": exp})
    exp = merged.experiment
    OmegaConf.resolve(merged)
    if exp.get("grid"):
        _grid_variants(exp)
    if exp.get("outside"):  # outside references of this budget (SB3's TD3), drawn beside ours
        exp.variants = {**exp.variants, **exp.outside}
    run_keys = list(exp.get("run_keys") or [])
    if run_keys:
        exp.variants = {k: [*v, *run_keys] for k, v in exp.variants.items()}
    return exp


def seeds(exp: DictConfig, budget: str) -> int:
    """Trials per variant: the experiment's own `seeds`, else the budget's `reproduce.trials`."""
    return int(exp.get("seeds") or _budget(budget).reproduce.trials)


def first_seed(exp: DictConfig) -> int:
    """The first seed of an experiment's trials (its `first_seed`, default 0): seeds first .. first + seeds - 1. A design
    chosen from one set of runs takes fresh seeds for its evidence, so that the seeds that chose it are not its proof."""
    first = exp.get("first_seed", 0)
    if isinstance(first, bool) or not isinstance(first, int) or not 0 <= first < 1_000_000:
        raise ConfigError(f"first_seed={first!r}: allowed is a whole number from 0 to 999999")
    return first


def budget_config(budget: str) -> DictConfig:
    """The budget's yaml as written (what a report says of its budget: `reproduce.separation`, ...)."""
    return _budget(budget)


def shown(path: Path) -> str:
    """A config file's path as an error names it: relative to the working folder where it lies under it, else absolute."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def where(name: str) -> str:
    """The file of experiment `name` as an error names it (a shipped one, or one from HARNESS_EXTRA_CONF)."""
    return shown(catalogue()[name].path)


def reference_path(name: str) -> Path | None:
    """The file `reference(name)` reads, None if there is none. A reference of HARNESS_EXTRA_CONF with a shipped one's name
    (or another folder's) is refused in one line naming both files, never silently shadowed."""
    return conf_files("reference").get(name)


def reference(name: str) -> DictConfig:
    """`conf/reference/<name>.yaml` (or an extra conf folder's): published returns an experiment's normalisation uses."""
    path = reference_path(name)
    if path is not None:
        return load_yaml(path, "a reference: a mapping with high: {env: return} (and where each comes from)")
    known = ", ".join(sorted(conf_files("reference")))
    raise ConfigError(f"normalisation={name!r}: no such reference in {', '.join(str(d / 'reference') for d in conf_dirs())}; known are {known}")
