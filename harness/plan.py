"""The plan of a `reproduce` command, built once from experiment + budget + command line and checked whole before any
work: every trial's config (each override against each trial's own algorithm), every override of a key the command
sets itself, every claim's variants, tests and metrics, every normalisation reference, every output path (the folder,
each report's file, `figures/`), reproduce.json, the backend (`harness.backends`: its scheduler or cluster, memory for
its trials), and runs or profiles of another config in the way. A mistake costs one line, not the hours of training
before it; nothing is written here.
"""

from __future__ import annotations

import contextlib
import fnmatch
import os
import shlex
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from . import backends, experiment, layout, timing
from . import config as harness_config
from .config import ConfigError
from .history import FILE, read_run_info
from .report import KINDS, Spec, kind_of, spec_for
from .report import claims as claims_mod
from .report.writer import check_outputs
from .runner import TrialSpec, refuse_stale, trial_count, trials_of

MAX_SEEDS, MAX_JOBS = 1000, 1024  # far beyond any budget (the paper: 4 seeds); a typo like --seeds 100000 is refused at once


@dataclass
class Plan:
    """What one `reproduce` command will do. `trials`: every trial its reports count; `to_run`: those it trains (its
    target's, matching --only); `sources`: trials of other experiments whose finished runs it may copy; `profiles`: the
    runtime experiments' variants it profiles; `reports`: what it writes; `previous`: reproduce.json as it was."""

    target: str
    budget: str
    out: Path
    jobs: int
    backend: str
    scheduler: str | None
    command: str
    cluster: str | None = None
    report_only: bool = False
    dry_run: bool = False
    overrides: list[str] = field(default_factory=list)
    trials: list[TrialSpec] = field(default_factory=list)
    to_run: list[TrialSpec] = field(default_factory=list)
    sources: list[TrialSpec] = field(default_factory=list)
    profiles: dict[str, list[TrialSpec]] = field(default_factory=dict)
    reports: list[Spec] = field(default_factory=list)
    previous: dict = field(default_factory=dict)
    backend_overrides: list[str] = field(default_factory=list)  # what the backend gives every trial (slurm with GPUs: device=cuda)
    backend_note: str | None = None  # what the backend could not check (an unreachable Slurm under --dry-run)

    @property
    def training(self) -> bool:
        return not (self.report_only or self.dry_run)

    def by_experiment(self) -> dict[str, list[TrialSpec]]:
        out: dict[str, list[TrialSpec]] = {}
        for s in self.trials:
            out.setdefault(s.experiment, []).append(s)
        return {**out, **self.profiles}


# --- the command line ----------------------------------------------------------------------------------------------
def check_counts(args) -> None:
    """--jobs and --seeds: whole numbers in a sane range, before anything is composed."""
    for option, value, high in (("--jobs", args.jobs, MAX_JOBS), ("--seeds", args.seeds, MAX_SEEDS)):
        if value is not None and not 1 <= value <= high:
            raise ConfigError(f"{option}={value}: allowed is a whole number from 1 to {high}")


def check_out_path(out: Path) -> None:
    """Each trial's run_dir (under --out) goes to Hydra as an override: a path its grammar cannot read unquoted would
    fail there, as a message about run_dir."""
    if harness_config.unreadable_override(f"run_dir={out}"):
        raise ConfigError(f"--out={str(out)!r}: the trials' run_dir would hold a character Hydra's override grammar cannot read (e.g. "
                          "a non-ASCII letter); choose a path of ASCII letters, digits and - _ . /")


OWNED = {
    "seed": ("set per trial by reproduce (use --seeds N)", None),
    "run_dir": ("set per trial by reproduce, under --out (use --out DIR)", None),
    "budget": ("set by reproduce (use --budget NAME)", None),
    "budget.": ("part of the budget, which reproduce sets (use --budget NAME)", None),
    "env": ("set per trial by reproduce from the budget's env list (use --budget, or --only to pick trials)", None),
    "env.": ("set per trial by reproduce from the budget's env list (use --budget, or --only to pick trials)", None),
    "progress": ("set per trial by reproduce (one progress bar covers every trial)", "false"),
    "threads": ("set per trial by reproduce (one torch thread per trial; --jobs sets how many trials run at once)", "1"),
}


def owned_keys(target: str, budget: str) -> dict[str, tuple[str, str | None]]:
    """Keys `reproduce` sets itself for every trial, and the keys each variant of the target's experiments sets: an
    override of one would silently replace them (every trial seed 5, every variant N = 3) while the report still names
    the variants. Keys an experiment lists as `run_keys` (explore's steps, taken from the budget) stay overridable."""
    owned = dict(OWNED)
    for name in experiment.experiments_of(target):
        exp = experiment.load(name, budget)
        run_keys = {harness_config.override_key(str(k)) for k in exp.get("run_keys") or []}
        for label, overrides in exp.variants.items():
            for o in overrides:
                key = harness_config.override_key(str(o))
                if key not in run_keys and key not in owned:
                    owned[key] = (f"set per variant by experiment {name} (its variant {label!r} sets {o}; "
                                  f"{experiment.where(name)})", None)
    return owned


# --- the reports ---------------------------------------------------------------------------------------------------
def _variant_elsewhere(name: str) -> Callable[[str], bool]:
    """Whether a key is a variant of experiment `name` at some budget (a claim's variant the budget at hand leaves out)."""
    def at_some_budget(key: str) -> bool:
        return any(key in experiment.load(name, b).variants for b in harness_config.group_options("budget"))

    return at_some_budget


SIDES = (("a", "b"), ("a_base", "b_base"))  # a claim compares two sides (and a gain difference two baselines): both or neither
SIDE_RULE = "a variant key (text) or {end: largest} / {end: smallest} (an end of the panel's axis)"


def _check_side(where: str, key: str, value) -> None:
    if value is None or isinstance(value, str):
        return
    if not (isinstance(value, DictConfig | dict) and set(value) == {"end"} and value.get("end") in claims_mod.ENDS):
        raise ConfigError(f"{where}.{key}={_plain(value)!r}: allowed is {SIDE_RULE}")


def _plain(value):
    return OmegaConf.to_container(value) if isinstance(value, DictConfig | ListConfig) else value


def check_claim_shapes(name: str, claims, section: str) -> None:
    """The shape of a report's `claims:` or `checks:` as the yaml holds it, before any claim is read: a list of mappings,
    each side a variant key or an end of the axis, sides in pairs (`a` with `b`, `a_base` with `b_base`). One line naming
    the file, the entry and the key, and what is allowed."""
    where = f"{experiment.where(name)}: {section}"
    if claims is None:
        return
    if not isinstance(claims, ListConfig | list):
        raise ConfigError(f"{where}: holds {type(_plain(claims)).__name__} {_plain(claims)!r}; allowed is a list of claims, each a mapping "
                          "of id, text, test, metric, a, b ...")
    for i, claim in enumerate(claims):
        _check_claim(f"{where}[{i}]", claim, section)


def _check_claim(where: str, claim, section: str) -> None:
    if not isinstance(claim, DictConfig | dict):
        raise ConfigError(f"{where}: {_plain(claim)!r}; allowed is a mapping of id, text, test, metric, a, b ...")
    named = ("id", "text") if section == "claims" else ("text",)  # a report names a claim "(id) text", a check by its text
    missing = [k for k in named if claim.get(k) is None]
    if missing:
        raise ConfigError(f"{where}: has no {missing[0]}; every entry of {section} names itself ({', '.join(named)})")
    for pair in SIDES:
        given = [k for k in pair if claim.get(k) is not None]
        if len(given) == 1:
            other = next(k for k in pair if k not in given)
            raise ConfigError(f"{where}: has {given[0]} but no {other}; a claim compares two sides: give both {' and '.join(pair)} "
                              f"({SIDE_RULE})")
        for key in pair:
            _check_side(where, key, claim.get(key))


def check_claims(spec: Spec) -> None:
    """Every claim and check of a report names a test and metric of its kind and variants of its experiments."""
    kind = KINDS[spec.kind]
    variants = {n: dict(e.variants) for n, e in spec.experiments.items()}
    for section, tests in (("claims", kind.tests), ("checks", kind.check_tests)):
        check_claim_shapes(spec.name, spec.experiment.get(section), section)
        claims_mod.check(spec.name, spec.experiment.get(section), section, tests, kind.metrics, variants, _variant_elsewhere(spec.name))


def check_references(spec: Spec) -> None:
    """An experiment that refuses raw returns (`unnormalised: refuse`) has a reference for every env it runs."""
    for name, exp in spec.experiments.items():
        if exp.get("unnormalised", "raw") not in ("raw", "refuse"):
            raise ConfigError(f"{experiment.where(name)}: unnormalised={exp.unnormalised!r}: allowed are raw, refuse")
        ref = spec.references.get(name)
        high = dict(ref.high) if ref is not None and ref.get("high") else {}
        missing = [e for e in exp.get("envs") or [] if e not in high]
        if missing and exp.get("unnormalised", "raw") == "refuse":
            where = experiment.shown(experiment.reference_path(str(exp.normalisation))) if ref is not None else "no normalisation reference"
            raise ConfigError(f"experiment {name}: env {missing[0]!r} has no high in {where}; add one (and where it comes from), "
                              "or set unnormalised: raw to report raw returns")


def build_reports(target: str, budget: str, out: Path) -> list[Spec]:
    """The reports the target writes, each checked: its kind, claims, references and output paths."""
    specs = []
    for name in experiment.reports_of(target):
        kind = kind_of(name)
        spec = spec_for(name, budget, out)
        check_claims(spec)
        check_references(spec)
        if kind.check is not None:
            kind.check(spec)
        check_outputs(out, spec.output)
        specs.append(spec)
    return specs


# --- the trials ----------------------------------------------------------------------------------------------------
def _select(specs: list[TrialSpec], patterns: list[str] | None) -> list[TrialSpec]:
    chosen = [s for s in specs if not patterns or any(fnmatch.fnmatchcase(s.trial_id, p) for p in patterns)]
    if patterns and not chosen:
        raise ConfigError(f"--only={' '.join(patterns)!r}: matches no trial; trial ids look like "
                          f"{specs[0].trial_id if specs else 'fig2/hopper/td3/seed0'}")
    return chosen


def _sources(names: list[str], planned: set[str], budget: str, out: Path, seeds, extra) -> list[TrialSpec]:
    """Trials of the experiments the target's experiments copy finished runs from (`copies_from`), those not planned
    already; a trial the overrides do not fit (another algorithm's key) is no source."""
    wanted = [n for name in names for n in experiment.load(name, budget).get("copies_from") or [] if n not in planned]
    return [s for n in dict.fromkeys(wanted) for s in trials_of(n, budget, out, seeds, extra, strict=False)]


def _warn_if_many(names: list[str], budget: str, seeds) -> None:
    n = sum(trial_count(name, budget, seeds) for name in names)
    if n > 200:
        print(f"composing and checking {n} trials before any work (~{n * 0.3 / 60:.0f} min)", file=sys.stderr, flush=True)


def _runtime(names: list[str]) -> set[str]:
    return {n for n in names if experiment.catalogue()[n].kind == "runtime"}


def _compose(plan: Plan, args) -> None:
    """Every trial and profile of the plan, composed and validated: the trials of every experiment its reports show,
    those of the target's it trains (--only), the target's runtime variants, and (training) the runs it may copy."""
    trained = experiment.experiments_of(plan.target)
    shown = [n for spec in plan.reports for n in spec.experiments]
    runtime = _runtime(shown)
    _warn_if_many([n for n in shown if n not in runtime], plan.budget, args.seeds)
    overrides = [*plan.overrides, *plan.backend_overrides]  # the profiles run in this process: without the backend's
    plan.trials = [s for n in shown if n not in runtime for s in trials_of(n, plan.budget, plan.out, args.seeds, overrides)]
    plan.to_run = _select([s for s in plan.trials if s.experiment in trained], args.only)
    plan.profiles = {n: timing.profile_specs(n, plan.budget, plan.out, plan.overrides) for n in trained if n in runtime}
    if not plan.report_only:
        plan.sources = _sources(trained, set(shown), plan.budget, plan.out, args.seeds, overrides)


def build(args) -> Plan:
    """The plan of `reproduce` with these arguments, every part checked; raises `ConfigError` (one line) on the first
    problem, having written nothing."""
    check_counts(args)
    harness_config.check_budget(args.budget)
    experiment.check_target(args.target)
    harness_config.refuse_owned(args.overrides, owned_keys(args.target, args.budget))
    backend = backends.get(args.backend)
    note = backend.check(args)  # its options, its library, its scheduler or cluster (harness.backends)
    extra = backend.trial_overrides(args)
    out = Path(args.out) if args.out else layout.default_out(args.budget)
    layout.check_out(out, args.budget)
    check_out_path(out)
    command = "python -m harness " + shlex.join(sys.argv[1:]) if sys.argv[1:] else "reproduce"
    plan = Plan(args.target, args.budget, out, args.jobs or _cores(), args.backend, args.scheduler, command, getattr(args, "cluster", None),
                args.report_only, args.dry_run, list(args.overrides), previous=read_run_info(out / FILE), backend_overrides=extra,
                backend_note=note)
    plan.reports = build_reports(args.target, args.budget, out)
    with harness_config.trials_run_elsewhere() if backend.runs_elsewhere else contextlib.nullcontext():
        _compose(plan, args)  # on slurm a trial's device and memory are its node's, not this machine's
    if not plan.report_only:  # memory: this machine's (loky), a job's (slurm); a job's time limit (slurm)
        backend.check_trials(plan.to_run, plan.jobs, plan.cluster)
    if plan.training:  # never mix in, or overwrite, runs or profiles of another config
        refuse_stale([s for s in plan.trials if s.experiment in experiment.experiments_of(plan.target)])
        for specs in plan.profiles.values():
            timing.refuse_stale(specs)
    return plan


def _cores() -> int:
    return os.cpu_count() or 1
