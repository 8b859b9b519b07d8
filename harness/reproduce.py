"""`python -m harness reproduce`: expand, (dry-)run, profile, report. Validation happens before any work."""

from __future__ import annotations

import fnmatch
import json
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from . import config as harness_config
from . import report
from .config import ConfigError
from .io import atomic_write_json
from .outside import OUTSIDE_ALGOS
from .runner import TARGETS, _dedupe, expand, load_experiment, refuse_stale, run_trials, slug, status_of
from .train import resolve_device


def _table1_specs(budget: str, out: Path, extra: list[str]) -> dict[str, dict]:
    from . import config as harness_config

    exp = load_experiment("table1", budget)
    specs = {}
    for variant, overrides in exp.variants.items():
        cfg = harness_config.load([*overrides, f"env={exp.env}", f"budget={budget}", "seed=0", "progress=false", "threads=1",
                                   f"run_dir={out / 'runs' / 'table1' / slug(variant)}", *extra])
        specs[variant] = harness_config.to_container(cfg)
    return specs


def _profile_job(cfg: dict, iterations: int, actions: int) -> dict:
    from . import provenance
    from .profile import profile_config

    result = profile_config(cfg, iterations, actions)
    result.update(config=cfg, commit=provenance.git_commit(), versions=provenance.versions(), machine=provenance.machine(cfg["device"]))
    return result


def run_table1(budget: str, out: Path, extra: list[str], report_only: bool, refuse_stale: bool = True) -> dict[str, dict]:
    """Profile each variant in its own process, one after another (timings are not shared with other work).
    `report_only`: profile nothing; `refuse_stale=False`: read profiles of another config too (a re-rendered report)."""
    from .isolate import in_fresh_process
    from .train import _comparable

    exp = load_experiment("table1", budget)
    specs = _table1_specs(budget, out, extra)
    rounds = int(exp.get("rounds") or 1)
    iterations, actions = -(-int(exp.iterations) // rounds), -(-int(exp.actions) // rounds)  # the protocol's total, split
    per_round: dict[str, list[dict]] = {v: [] for v in specs}
    for r in range(rounds):  # rounds outside, variants inside: a slow spell of the machine hits every variant alike
        for variant, cfg in specs.items():
            path = Path(cfg["run_dir"]) / ("profile.json" if r == 0 else f"profile.round{r + 1}.json")
            stale = path.exists() and _comparable(json.loads(path.read_text()).get("config") or {}) != _comparable(cfg)  # as trials compare
            if stale and refuse_stale:
                raise ConfigError(f"run_dir={cfg['run_dir']!r}: holds a profile with a different config; choose another --out or delete it")
            if not path.exists() and not report_only:
                print(f"table1: profiling {variant}, round {r + 1} of {rounds} ({iterations} iterations, {actions} actions)", flush=True)
                res = in_fresh_process(_profile_job, cfg, iterations, actions)
                atomic_write_json(path, res)
            if path.exists():
                per_round[variant].append(json.loads(path.read_text()))
    return {v: merge_rounds(rs) for v, rs in per_round.items() if rs}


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


def estimate_seconds(specs, probe_iterations: int = 40) -> dict[tuple[str, str], float]:
    """Measured ms per training iteration for each distinct (variant, env), from a short probe."""
    from .profile import profile_config

    costs: dict[tuple[str, str], float] = {}
    for s in specs:
        key = (s.variant, s.env)
        if key not in costs:
            cfg = {**s.config, "algo": {**s.config["algo"], "buffer_size": 5000}}
            if cfg["algo"]["name"] in OUTSIDE_ALGOS:
                costs[key] = outside_seconds_per_step(cfg, probe_iterations)
            else:
                costs[key] = profile_config(cfg, probe_iterations, 1, warmup=300)["training_ms"]["median"] / 1e3
    return costs


def outside_seconds_per_step(cfg: dict, iterations: int, warmup: int = 300) -> float:
    """An outside library's training step (env step + update), timed over `iterations` steps after `warmup`."""
    import torch

    from .envs import make_env
    from .outside import build_model

    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    model = build_model(cfg["algo"], make_env(cfg["env"]["id"]), int(cfg["seed"]), learning_starts=warmup // 2)
    model.learn(warmup)
    t0 = time.perf_counter()
    model.learn(iterations, reset_num_timesteps=False)
    return (time.perf_counter() - t0) / iterations


def command_history(previous: dict) -> list[dict]:
    """The training commands recorded in a `reproduce.json` so far (oldest first). A file written before the history
    existed holds one command, flat: it becomes the first entry."""
    if "history" in previous:
        return list(previous["history"])
    if "wall_time_s" in previous and "command" in previous:
        words = previous["command"].split()
        target = words[words.index("reproduce") + 1] if "reproduce" in words[:-1] else "?"
        return [{"target": target, "command": previous["command"], "wall_time_s": round(float(previous["wall_time_s"]), 1),
                 "jobs": previous.get("jobs"), "finished": None, "trials_trained": None}]
    return []


def reproduce(args) -> int:
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError(f"--jobs={args.jobs}: allowed is a whole number >= 1")
    if args.seeds is not None and args.seeds < 1:
        raise ConfigError(f"--seeds={args.seeds}: allowed is a whole number >= 1")
    from . import layout

    jobs = args.jobs or os.cpu_count() or 1
    harness_config.check_budget(args.budget)
    out = Path(args.out) if args.out else layout.default_out(args.budget)
    layout.check_out(out, args.budget)
    targets = [args.target]
    specs = expand(targets, args.budget, out, args.seeds, args.overrides)  # composes and validates every trial
    to_run = [sp for sp in specs if not args.only or any(fnmatch.fnmatchcase(sp.trial_id, pat) for pat in args.only)]
    if args.only and not to_run:
        raise ConfigError(f"--only={' '.join(args.only)!r}: matches no trial; trial ids look like {specs[0].trial_id if specs else 'fig2/hopper/td3/seed0'}")
    for device in sorted({s.config["device"] for s in specs}):
        resolve_device(device)  # device=cuda without a GPU: one line now, not one failure per trial
    do_table1 = args.target in ("table1", "all")
    if do_table1:
        _table1_specs(args.budget, out, args.overrides)  # validate before any work
    # fig2 and fig3 share runs (fig3's N=10 and DBDDPG are fig2's on the same env): either command copies the other's
    sources = [] if args.target not in ("fig2", "fig3") else expand(["fig3" if args.target == "fig2" else "fig2"], args.budget, out,
                                                                    args.seeds, args.overrides)
    if args.dry_run:
        specs = to_run
        costs = estimate_seconds(specs)
        _, twins = _dedupe([s for s in specs if status_of(s) != "finished"], [*sources, *specs])
        total = 0.0
        print(f"{len(specs)} trials at budget {args.budget}, {jobs} parallel jobs:")
        for s in specs:
            sec = costs[(s.variant, s.env)] * int(s.config["total_steps"])
            status = status_of(s)
            if s.trial_id in twins:
                status, sec = f"copy       = {twins[s.trial_id][0].trial_id}", 0.0
            total += 0 if status == "finished" else sec
            print(f"  {s.trial_id:60s} {status:10s} ~{sec / 60:6.1f} min")
        if do_table1:
            print("  + table1 profiles (sequential)")
        print(f"estimated wall time: ~{total / jobs / 60:.1f} min for the trials (measured per-iteration cost x steps / jobs; "
              f"evaluations add ~10-20%)")
        load = os.getloadavg()[0]
        if load > 0.5:
            print(f"note: measured with a load average of {load:.1f} on {os.cpu_count()} cores: other work slowed the probe, "
                  "so the estimate is high", flush=True)
        return 0

    if not args.report_only:  # before any work: never mix in, or overwrite, runs of another config
        refuse_stale(specs)
        if do_table1:
            run_table1(args.budget, out, args.overrides, report_only=True)
        layout.claim_out(out, args.budget)
    t0 = time.perf_counter()
    results = [] if args.report_only else run_trials(to_run, jobs, args.backend, args.scheduler, sources=sources)  # the report covers every trial
    profiles_before = len(list((out / "runs" / "table1").glob("*/profile*.json")))
    profiles = run_table1(args.budget, out, args.overrides, args.report_only, refuse_stale=not args.report_only) if do_table1 else {}
    profiles_made = len(list((out / "runs" / "table1").glob("*/profile*.json"))) - profiles_before
    info_path = out / "reproduce.json"
    previous = json.loads(info_path.read_text()) if info_path.exists() else {}
    history = command_history(previous)
    command = "python -m harness " + shlex.join(sys.argv[1:]) if sys.argv[1:] else "reproduce"
    run_info = {**{k: previous[k] for k in ("budget", "jobs", "backend", "device") if k in previous}, "command": command} if args.report_only else {
        "budget": args.budget, "jobs": jobs, "backend": args.backend, "device": specs[0].config["device"] if specs else "cpu",
        "wall_time_s": time.perf_counter() - t0, "command": command}  # --report-only claims no wall time (nothing ran)
    if not args.report_only:
        history.append({"target": args.target, "command": command, "wall_time_s": round(run_info["wall_time_s"], 1), "jobs": jobs,
                        "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                        "trials_trained": sum(1 for r in results if r["seconds"] > 0), "profiles_made": profiles_made})
        atomic_write_json(info_path, {**run_info, "history": history})
    run_info["history"] = history  # every training command of this --out so far: each report lists those behind it
    written = []
    by_exp = {name: [s for s in specs if s.experiment == name] for name in TARGETS["all"]}
    if by_exp["fig2"]:
        written.append(report.fig2_report(by_exp["fig2"], args.budget, out, run_info))
    if by_exp["fig3_n"] or by_exp["fig3_beta"]:
        written.append(report.fig3_report(by_exp["fig3_n"], by_exp["fig3_beta"], args.budget, out, run_info))
    if do_table1:
        written.append(report.table1_report(profiles, args.budget, out, run_info))
    precision_specs = [s for s in specs if s.experiment == "precision"]
    if precision_specs:
        written.append(report.precision_report(precision_specs, args.budget, out, run_info))
    explore_specs = [s for s in specs if s.experiment == "explore"]
    if explore_specs:
        from .report.explore import explore_report

        written.append(explore_report(explore_specs, args.budget, out, run_info))
    failed = [r for r in results if r["status"] != "finished"]
    for r in failed:
        print(f"FAILED {r['trial_id']}: {r['error']}", file=sys.stderr)
    print("report written: " + ", ".join(str(p) for p in written), flush=True)
    return 1 if failed else 0
