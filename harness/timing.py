"""A runtime experiment's records (Table 1): each variant profiled in its own process, one after another, so that timings
share the machine with no other work. A profile is `<out>/runs/<experiment>/<variant>/profile.json` (and
`profile.round<k>.json` for its later rounds); a rerun reuses the profiles on disk instead of timing again.

A profile is sealed as a finished run's meta.json is (`rundir.sealed`: the sha256 of its fields, or their HMAC-SHA256 with
HARNESS_SEAL_KEY's key), and read only after
`read_profile` has checked it: it parses, its seal holds, every time in it is a finite positive number, and it is the
profile of its variant (the keys the variant sets have its values). Anything else is refused in one line naming the file,
never counted."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import config as harness_config
from . import experiment
from .config import ConfigError
from .io import atomic_write_json
from .rundir import PROFILE, SEAL, comparable_config, seal_problem, sealed
from .runner import TrialSpec, slug


def profile_specs(name: str, budget: str, out: Path, extra: list[str] = ()) -> list[TrialSpec]:
    """One spec per variant of a runtime experiment (seed 0, on its `env`), composed and validated."""
    exp = experiment.load(name, budget)
    specs = []
    for variant, overrides in exp.variants.items():
        trial_id = f"{name}/{slug(variant)}"
        try:
            cfg = harness_config.load([*overrides, f"env={exp.env}", f"budget={budget}", "seed=0", "progress=false", "threads=1",
                                       f"run_dir={out / 'runs' / trial_id}", *extra])
        except ConfigError as e:
            raise ConfigError(f"{trial_id} (variant {variant!r} of experiment {name}): {e}") from None
        specs.append(TrialSpec(trial_id, name, variant, str(exp.env), 0, harness_config.to_container(cfg)))
    return specs


def _profile_job(cfg: dict, iterations: int, actions: int) -> dict:
    from . import provenance
    from .profile import profile_config

    result = profile_config(cfg, iterations, actions)
    result.update(config=cfg, commit=provenance.git_commit(), versions=provenance.versions(), machine=provenance.machine(cfg["device"]))
    return result


def _round_path(spec: TrialSpec, r: int) -> Path:
    return spec.run_dir / (PROFILE if r == 0 else f"profile.round{r + 1}.json")


TIMES = ("training_ms", "inference_ms")
_REDO = "delete it to profile that variant again"


def _select(cfg: dict, dotted: str):
    for part in dotted.split("."):
        cfg = cfg.get(part) if isinstance(cfg, dict) else None
    return cfg


def read_profile(path: Path, cfg: dict, variant_keys: tuple[str, ...] = ()) -> dict:
    """The profile at `path`, checked before it is believed (see the module's docstring). `cfg`: the variant's config;
    `variant_keys`: the config keys its variant sets (`algo` for `algo=...`), whose values the profile's config must have."""
    try:
        profile = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ConfigError(f"{path}: unreadable ({type(e).__name__}: {str(e).splitlines()[0][:80]}); {_REDO}") from None
    if not isinstance(profile, dict) or not isinstance(profile.get("config"), dict):
        raise ConfigError(f"{path}: not a profile (no config in it); {_REDO}")
    if SEAL not in profile:
        raise ConfigError(f"{path}: has no seal (the sha256 of its fields; without it a time could be edited unseen); {_REDO}")
    problem = seal_problem(profile, str(path), "after it was written")
    if problem:
        raise ConfigError(f"{problem}; {_REDO}")
    for key in TIMES:
        _check_times(path, key, profile.get(key))
    for key in variant_keys:
        dotted = "algo.name" if key == "algo" else key
        mine, theirs = _select(profile["config"], dotted), _select(cfg, dotted)
        if mine != theirs:
            raise ConfigError(f"{path}: the profile of another variant ({key}={mine!r}, this variant's: {theirs!r}); {_REDO}")
    return profile


def _check_times(path: Path, key: str, stats) -> None:
    """A profile's timing `key`: finite mean and median > 0, std >= 0; else one line naming the file."""
    values = [stats.get(k) if isinstance(stats, dict) else None for k in ("mean", "std", "median")]
    finite = all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in values)
    if not finite or values[0] <= 0 or values[2] <= 0 or values[1] < 0:
        raise ConfigError(f"{path}: {key} is {stats!r}: expected finite mean and median > 0 and std >= 0; {_REDO}")


def _is_stale(path: Path, cfg: dict) -> bool:
    """A profile on disk of another config (compared as trials compare theirs)."""
    return path.exists() and comparable_config(read_profile(path, cfg).get("config") or {}) != comparable_config(cfg)


def _protocol(name: str, budget: str) -> tuple[int, int, int]:
    """(rounds, iterations per round, actions per round): the experiment's totals split over its rounds."""
    exp = experiment.load(name, budget)
    rounds = int(exp.get("rounds") or 1)
    return rounds, -(-int(exp.iterations) // rounds), -(-int(exp.actions) // rounds)


def refuse_stale(specs: list[TrialSpec]) -> None:
    """Never mix in, or overwrite, a profile of another config."""
    for spec in specs:
        for path in sorted(spec.run_dir.glob("profile*.json")):
            if _is_stale(path, spec.config):
                raise ConfigError(f"run_dir={spec.config['run_dir']!r}: holds a profile with a different config; choose another --out or delete it")


def run_profiles(name: str, budget: str, specs: list[TrialSpec], report_only: bool, strict: bool = True) -> dict[str, dict]:
    """Profile each variant in its own process, one after another (timings are not shared with other work), rounds outside
    and variants inside: a slow spell of the machine hits every variant alike. `report_only`: profile nothing;
    `strict=False`: read profiles of another config too (a re-rendered report). Returns variant -> merged profile."""
    from .isolate import in_fresh_process

    rounds, iterations, actions = _protocol(name, budget)
    variants = experiment.load(name, budget).variants
    per_round: dict[str, list[dict]] = {s.variant: [] for s in specs}
    for r in range(rounds):
        for spec in specs:
            path = _round_path(spec, r)
            if strict and _is_stale(path, spec.config):
                raise ConfigError(f"run_dir={spec.config['run_dir']!r}: holds a profile with a different config; choose another --out or delete it")
            if not path.exists() and not report_only:
                print(f"{name}: profiling {spec.variant}, round {r + 1} of {rounds} ({iterations} iterations, {actions} actions)", flush=True)
                atomic_write_json(path, sealed(in_fresh_process(_profile_job, spec.config, iterations, actions)))
            if path.exists():
                keys = tuple(harness_config.override_key(str(o)) for o in variants[spec.variant])
                per_round[spec.variant].append(read_profile(path, spec.config, keys))
    return {v: merge_rounds(rs) for v, rs in per_round.items() if rs}


def count(specs: list[TrialSpec]) -> int:
    """Profiles on disk (for a sitting's record of what it made)."""
    return sum(len(list(s.run_dir.glob("profile*.json"))) for s in specs)


def merge_rounds(rounds: list[dict]) -> dict:
    """One profile from several rounds of one variant: per quantity, the mean of the round means and the std over every
    timed sample (within-round spread plus the spread of the round means); `rounds` keeps each round's own figures."""
    if len(rounds) == 1:
        return {**rounds[0], "rounds": rounds}
    merged = dict(rounds[0])
    for key in ("training_ms", "inference_ms"):
        means = np.array([r[key]["mean"] for r in rounds])
        stds = np.array([r[key]["std"] for r in rounds])
        merged[key] = {**rounds[0][key], "mean": float(means.mean()), "std": float(np.sqrt((stds ** 2).mean() + means.var())),
                       "median": float(np.median([r[key]["median"] for r in rounds]))}
    merged["rounds"] = rounds
    return merged
