"""`python -m harness reproduce NAME`: plan, run, record, report.

    plan     `harness.plan.build`: every trial, claim, reference and output path checked; nothing written
    run      train the trials (`harness.runner`) and profile the runtime variants (`harness.timing`); nothing for
             --report-only, and `harness.estimate.dry_run` instead for --dry-run
    record   this command's entry in reproduce.json (`harness.history.Sitting`), from its start to its end
    report   every report of the target rendered from the runs on disk (`harness.report`) and written by one writer

Rerunning the same command skips finished trials and resumes unfinished ones from their last checkpoint.
"""

from __future__ import annotations

import contextlib
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from . import estimate, history, layout, report, timing
from .config import ConfigError
from .plan import Plan, build
from .report import writer
from .rundir import read_meta
from .status import FINISHED, INTERRUPTED, RUNNING, effective_status


@dataclass
class Ran:
    """What the run step did: reproduce.json's view of this command (`run_info`), one result row per trial, and the
    runtime experiments' profiles (experiment -> variant -> profile)."""

    run_info: dict
    results: list[dict] = field(default_factory=list)
    profiles: dict[str, dict] = field(default_factory=dict)


def reproduce(args) -> int:
    plan = build(args)
    if plan.dry_run:
        return estimate.dry_run(plan)
    ran = rerender(plan) if plan.report_only else run(plan)
    return write_reports(plan, ran)


def rerender(plan: Plan) -> Ran:
    """--report-only: nothing runs, so no wall time is claimed; the profiles on disk are read, of another config too."""
    kept = {k: plan.previous[k] for k in ("budget", "jobs", "backend", "device") if k in plan.previous}
    profiles = {n: timing.run_profiles(n, plan.budget, specs, report_only=True, strict=False) for n, specs in plan.profiles.items()}
    return Ran({**kept, "command": plan.command, "history": history.command_history(plan.previous)}, [], profiles)


def _profiles_on_disk(plan: Plan) -> int:
    return sum(timing.count(specs) for specs in plan.profiles.values())


def run(plan: Plan) -> Ran:
    """Train the trials and profile the runtime variants, recorded in reproduce.json from start to end (the folder stamped
    with its budget first, now that the plan holds). Ctrl-C and SIGTERM record the sitting as interrupted, with what it
    trained, then propagate."""
    from .runner import run_trials, status_of
    from .train import sigterm_interrupts

    layout.claim_out(plan.out, plan.budget)
    profiles_before = _profiles_on_disk(plan)
    finished_before = {s.trial_id for s in plan.to_run if status_of(s) == FINISHED}
    sitting = history.Sitting(plan.out, plan.target, plan.command, plan.jobs)
    results: list[dict] = []
    try:
        with sigterm_interrupts():
            results = run_trials(plan.to_run, plan.jobs, plan.backend, plan.scheduler, sources=[*plan.sources, *plan.trials],
                                 cluster=plan.cluster, command=plan.command, sitting=sitting.id)
            profiles = {n: timing.run_profiles(n, plan.budget, specs, report_only=False) for n, specs in plan.profiles.items()}
    except KeyboardInterrupt as e:  # a Slurm client detaches (its jobs run on): its entry says detached, not interrupted
        trained = [s.trial_id for s in plan.to_run if s.trial_id not in finished_before and status_of(s) == FINISHED]
        sitting.end(history.DETACHED if type(e).__name__ == "Detached" else INTERRUPTED, trained, _profiles_on_disk(plan) - profiles_before)
        raise
    device = plan.to_run[0].config["device"] if plan.to_run else "cpu"
    top = {"budget": plan.budget, "jobs": plan.jobs, "backend": plan.backend, "device": device,
           "wall_time_s": time.perf_counter() - sitting.t0, "command": plan.command}
    trained = [r["trial_id"] for r in results if r.get("trained") and r["status"] == FINISHED]
    sitting.end(FINISHED, trained, _profiles_on_disk(plan) - profiles_before, top)
    return Ran(top, results, profiles)


def write_reports(plan: Plan, ran: Ran) -> int:
    """Every report of the plan, rendered from the run directories with reproduce.json as it stands now (read under its
    lock, so a report written last knows how every command before it ended), then written by one writer."""
    out = Path(plan.out)
    with history.locked(out) if out.is_dir() else contextlib.nullcontext():  # a --report-only into a folder not made yet
        latest = history.read_run_info(out / history.FILE)
        run_info = {**ran.run_info, "history": history.command_history(latest) if latest else ran.run_info.get("history", [])}
        context = report.gather(run_info)
        trials = plan.by_experiment()
        rendered = [(spec.output, report.render(report.load(spec, trials, context, ran.profiles.get(spec.name)), spec))
                    for spec in plan.reports]
        written = writer.write(out, rendered)
    unfinished = print_unfinished(plan, ran.results)
    print("report written: " + ", ".join(str(p) for p in written), flush=True)
    return 1 if unfinished else 0


def print_unfinished(plan: Plan, results: list[dict]) -> list[dict]:
    """One line per trial this command did not finish, in the words its record says (`harness.status`: interrupted for a
    full disk or a killed worker, failed for an error ...), not one word for all; returns those rows."""
    run_dirs = {s.trial_id: s.run_dir for s in plan.trials + plan.to_run}
    unfinished = [r for r in results if r["status"] != FINISHED]
    for r in unfinished:
        status = _record_status(run_dirs.get(r["trial_id"]), r["status"])
        print(f"{str(status).upper()} {r['trial_id']}: {r['error']}", file=sys.stderr)
    return unfinished


def _record_status(run_dir: Path | None, runner_word: str) -> str:
    """The status a trial's meta.json says, read honestly; the runner's word where there is no readable record. Its worker
    has returned, so a record still `running` is one whose end could not be written (a full disk): interrupted, as a
    dead `running` reads (the worker process itself may live on, to run the next trial)."""
    try:
        meta = read_meta(run_dir) if run_dir is not None else None
    except ConfigError:
        return runner_word
    status = effective_status(meta, run_dir) if meta is not None else runner_word
    return INTERRUPTED if status == RUNNING else status

