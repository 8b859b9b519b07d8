"""Experiment -> trials -> a backend (`harness.backends`: loky here, Dask across machines, Slurm array tasks), resumable.

A trial is identified by its place in the experiment (`<experiment>/<env>/<variant>/seed<k>`) and runs in
`<out>/runs/<that id>`. Rerunning the same command skips finished trials (their `meta.json` says so and
their config is unchanged) and resumes unfinished ones from their last checkpoint. A failed trial is
recorded in its `meta.json` with its error; the others finish.
"""

from __future__ import annotations

import contextlib
import os
import re
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from . import config as harness_config
from . import experiment
from .config import ConfigError
from .rundir import CHECKPOINT, PROGRESS, comparable_config, copy_run, finished_files_problem, read_config, read_meta, verify_manifest
from .status import ALTERED, FAILED, FINISHED, INTERRUPTED, MISSING, NOT_COUNTED, RESUMABLE, RUNNING, STALE, effective_status
from .success import end_step


@dataclass
class TrialSpec:
    trial_id: str
    experiment: str
    variant: str
    env: str
    seed: int
    config: dict = field(repr=False)
    priority: int = 0  # within an env, trials run in (priority, listed) order: an experiment's `run_first` variants first
    launcher_pid: int | None = None  # the process that dispatched this trial (its workers exit when it dies)
    command: str | None = None  # the command line that dispatched it, and its reproduce.json entry: recorded in its attempt
    sitting: str | None = None

    @property
    def run_dir(self) -> Path:
        return Path(self.config["run_dir"])


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.]+", "_", text).strip("_").lower()


def _priority(exp) -> dict[str, int]:
    """variant -> its place in the experiment's `run_first` (the rest after them); a budget may leave some out (SB3 TD3)."""
    first = [v for v in exp.get("run_first") or [] if v in exp.variants]
    return {v: first.index(v) if v in first else len(first) for v in exp.variants}


def cells(name: str, exp) -> list[tuple[str, str, list[str]]]:
    """(env, variant, overrides) of every trial cell of an experiment, env by env: `variants_on` keeps an env's listed ones."""
    only = exp.get("variants_on") or {}
    for env_name, labels in only.items():
        bad = [v for v in labels if v not in exp.variants]
        if bad:
            raise ConfigError(f"experiment {name}: variants_on.{env_name}={bad[0]!r}: not a variant; variants are {', '.join(exp.variants)}")
    return [(env, variant, list(overrides)) for env in exp.envs for variant, overrides in exp.variants.items()
            if env not in only or variant in only[env]]


def compose(name: str, env: str, variant: str, overrides: list[str], seed: int, budget: str, out: Path, extra: list[str] = (),
            priority: int = 0) -> TrialSpec:
    """One trial, its config composed and validated; a refusal names the trial."""
    trial_id = f"{name}/{env}/{slug(variant)}/seed{seed}"
    try:
        cfg = harness_config.load([*overrides, f"env={env}", f"budget={budget}", f"seed={seed}", f"run_dir={out / 'runs' / trial_id}",
                                   "progress=false", "threads=1", *extra])
    except ConfigError as e:
        raise ConfigError(f"{trial_id} (variant {variant!r} of experiment {name}): {e}") from None
    return TrialSpec(trial_id, name, variant, env, seed, harness_config.to_container(cfg), priority)


def seeds_at(exp, env: str, seeds: int) -> int:
    """Trials per variant at `env`: `seeds`, or fewer where the experiment's `seeds_on` caps that env (env: the most
    seeds run there; a positive control needs fewer runs than the comparison it guards)."""
    cap = (exp.get("seeds_on") or {}).get(env)
    if cap is None:
        return seeds
    if isinstance(cap, bool) or not isinstance(cap, int) or cap < 1:
        raise ConfigError(f"seeds_on.{env}={cap!r}: allowed is a whole number >= 1 (the most seeds run at that env)")
    return min(seeds, cap)


def trials_of(name: str, budget: str, out: Path, seeds: int | None = None, extra: list[str] = (), strict: bool = True) -> list[TrialSpec]:
    """Every trial of one experiment. `strict=False`: a trial whose config the extra overrides do not fit (another
    algorithm's key) is left out instead of refused: what another experiment's runs are, to copy from."""
    exp = experiment.load(name, budget)
    n_seeds, priority, first = seeds or experiment.seeds(exp, budget), _priority(exp), experiment.first_seed(exp)
    specs = []
    for env, variant, overrides in cells(name, exp):
        for seed in range(first, first + seeds_at(exp, env, n_seeds)):
            try:
                specs.append(compose(name, env, variant, overrides, seed, budget, out, extra, priority[variant]))
            except ConfigError:
                if strict:
                    raise
    return specs


def trial_count(name: str, budget: str, seeds: int | None = None) -> int:
    """How many trials `trials_of` will compose (without composing them)."""
    exp = experiment.load(name, budget)
    n_seeds = seeds or experiment.seeds(exp, budget)
    return sum(seeds_at(exp, env, n_seeds) for env, _, _ in cells(name, exp))


def expand(targets: list[str], budget: str, out: Path, seeds: int | None = None, extra: list[str] = ()) -> list[TrialSpec]:
    """Every trial of the experiments behind `targets` (each a `reproduce` target), with its fully composed and validated config."""
    harness_config.check_budget(budget)
    return [s for target in targets for name in experiment.experiments_of(target) if not _profiled(name)
            for s in trials_of(name, budget, out, seeds, extra)]


def _profiled(name: str) -> bool:
    """An experiment whose records are profiles, not trained trials (a runtime report's: `harness.timing`)."""
    return experiment.catalogue()[name].kind == "runtime"


_TERMINATED = [False]  # set in a worker whose trial a SIGTERM (or Ctrl-C) ended


def _run_one(spec: TrialSpec) -> dict:
    """Worker body: one trial in its own process, one torch thread; never raises. The row says whether this process
    trained the run (`trained`: meta.json's pid is its own), so a command is credited only with what it trained."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from .isolate import exit_with_parent
    from .train import run_trial

    exit_with_parent(spec.launcher_pid, spec.run_dir)
    if _TERMINATED[0]:  # this worker was told SIGTERM during an earlier trial: it starts no other
        return {"trial_id": spec.trial_id, "status": INTERRUPTED, "error": "not started: the launcher was terminated",
                "seconds": 0.0, "trained": False}
    t0 = time.perf_counter()
    try:
        run_trial(spec.config, progress=False, launched={"command": spec.command, "sitting": spec.sitting})
        status, error = FINISHED, None
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM (passed on by the launcher): recorded; the queued trials are not started
        _TERMINATED[0] = True
        raise
    except Exception as e:  # recorded in meta.json by run_trial; reported, not raised
        status, error = FAILED, f"{type(e).__name__}: {e}"
    meta = read_meta(spec.run_dir) or {}
    return {"trial_id": spec.trial_id, "status": meta.get("status", status), "error": meta.get("error", error),
            "seconds": round(time.perf_counter() - t0, 1),
            "trained": meta.get("pid") == os.getpid()}  # this process trained it (not: found it trained by another, after waiting)


def status_of(spec: TrialSpec) -> str:
    """The trial's run dir in `harness.status`'s words: missing | stale (holds a run of another config) | finished |
    not counted (says finished, its files are not whole: trained again) | altered (says finished, a file differs from its
    seal: trained again) | running (its process lives on this host) | resumable (a checkpoint to resume) | else meta.json's
    status read honestly (interrupted, failed, stopped, unknown: trained again from step 0)."""
    meta = read_meta(spec.run_dir)
    if meta is None:
        return MISSING
    stored = read_config(spec.run_dir)
    if stored is not None and comparable_config(stored) != comparable_config(spec.config):
        return STALE
    status = effective_status(meta, spec.run_dir)
    if status == FINISHED:
        if finished_files_problem(spec.run_dir, end_step(spec.config, meta, int(spec.config["total_steps"]))):
            return NOT_COUNTED
        return ALTERED if verify_manifest(spec.run_dir, meta) else FINISHED
    if status == RUNNING:
        return RUNNING
    return RESUMABLE if (spec.run_dir / CHECKPOINT).exists() else status


def refuse_stale(specs: list[TrialSpec]) -> None:
    """Never mix runs of another config (say, another budget) into a report, and never overwrite them."""
    stale = [s for s in specs if status_of(s) == STALE]
    if stale:
        raise ConfigError(f"run_dir={str(stale[0].run_dir)!r}: holds a run with a different config ({len(stale)} of {len(specs)} trials do); "
                          "choose another --out or delete those runs")


def run_order(specs: list[TrialSpec]) -> list[TrialSpec]:
    """One env at a time (in listed order), within it each experiment's `run_first` variants first, else as listed: a
    command cut short leaves whole envs and the variants its claims need most, not a little of each."""
    env_rank = {env: i for i, env in enumerate(dict.fromkeys(s.env for s in specs))}
    return sorted(specs, key=lambda s: (env_rank[s.env], s.priority))


class _Progress:
    """One progress bar over every running trial's steps, read from their `progress` files every 2 s (any backend that
    shares the disk)."""

    def __init__(self, todo: list[TrialSpec], show: bool):
        from tqdm.auto import tqdm

        self.todo, self.done = todo, set()
        self.steps = {s.trial_id: int(s.config["total_steps"]) for s in todo}
        self.lock, self.stop = threading.Lock(), threading.Event()
        self.bar = tqdm(total=sum(self.steps.values()), unit="step", desc=f"{len(todo)} trials", disable=not show,
                        dynamic_ncols=True, smoothing=0.05)
        self.thread = threading.Thread(target=self._poll_loop, daemon=True)

    def poll(self) -> None:
        with self.lock:
            self.bar.n = sum(self.steps[t] if t in self.done else min(_progress(s.run_dir), self.steps[t])
                             for s in self.todo for t in (s.trial_id,))
            self.bar.refresh()

    def _poll_loop(self) -> None:
        while not self.stop.wait(2.0):
            self.poll()

    def finished(self, row: dict) -> None:
        self.done.add(row["trial_id"])
        with self.lock:
            self.bar.set_postfix(last=row["trial_id"], status=row["status"], refresh=False)
        self.poll()

    def __enter__(self) -> _Progress:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join()
        self.bar.close()


def _copy_finished_twins(row: dict, twins: dict) -> list[dict]:
    """The twins of a trial that just finished, copied from it (`_copy_twin`), each removed from `twins`."""
    if row["status"] != FINISHED:
        return []
    return [_copy_twin(*twins.pop(t)) for t in [t for t in twins if twins[t][0].trial_id == row["trial_id"]]]


def run_trials(specs: list[TrialSpec], jobs: int, backend: str = "loky", scheduler: str | None = None, progress: bool = True,
               sources: list[TrialSpec] = (), cluster: str | None = None, command: str | None = None, sitting: str | None = None) -> list[dict]:
    """Run every trial that is not finished on `backend` (`harness.backends`); returns one result row per trial
    (finished ones included).

    `sources`: other trials of the same output folder (fig2's, for a `reproduce fig3`): a trial whose config equals
    a finished one of theirs is copied from it instead of trained again. `cluster`: the slurm backend's --cluster.
    `command`, `sitting`: the launching command line and its reproduce.json entry's id, recorded in each trial's attempt."""
    from .backends import get, lost_row
    from .isolate import sigterm_reaches_trials

    todo, twins, results = _todo(specs, sources)
    if not todo:
        return results
    for s in todo:
        s.command, s.sitting = command, sitting
    chosen = get(backend)
    passed_on = sigterm_reaches_trials([s.run_dir for s in todo]) if chosen.owns_processes else contextlib.nullcontext()
    rows = chosen.run(_run_one, todo, jobs, scheduler, cluster=cluster, folder=_out_of(todo[0]) / "slurm", lost=lost_row,
                      key=lambda s: s.trial_id, busy=lambda s: status_of(s) == RUNNING)
    with _Progress(todo, progress) as bar, passed_on, contextlib.closing(rows):
        for row in rows:
            results += [row, *_copy_finished_twins(row, twins)]
            bar.finished(row)
    return results


def _out_of(spec: TrialSpec) -> Path:
    """The output folder a trial's run dir lies in (`<out>/runs/<trial id>`)."""
    return spec.run_dir.parents[len(Path(spec.trial_id).parts)]


def _todo(specs: list[TrialSpec], sources: list[TrialSpec]) -> tuple[list[TrialSpec], dict, list[dict]]:
    """(trials to train, in run order, each told this launcher's pid; their twins still to copy; the result rows of the
    trials already finished, or copied now from a finished twin). Refuses a stale run dir first."""
    refuse_stale(specs)
    todo = run_order([s for s in specs if status_of(s) != FINISHED])
    results = [{"trial_id": s.trial_id, "status": FINISHED, "error": None, "seconds": 0.0} for s in specs if s not in todo]
    todo, twins = dedupe(todo, [*sources, *specs])  # the same config in two experiments (fig2 N=10 = fig3 N=10) trains once
    for s in todo:
        s.launcher_pid = os.getpid()
    for s in [t for t in twins if status_of(twins[t][0]) == FINISHED]:
        results.append(_copy_twin(*twins.pop(s)))
    return todo, twins, results


def _config_key(spec: TrialSpec) -> str:
    import json

    return json.dumps(comparable_config(spec.config), sort_keys=True, default=str)


def dedupe(todo: list[TrialSpec], candidates: list[TrialSpec]) -> tuple[list[TrialSpec], dict[str, tuple[TrialSpec, TrialSpec]]]:
    """(trials to run, {twin id: (source, twin)}): a trial to run whose config equals an earlier candidate's that is
    finished or about to run becomes that one's twin. A candidate that will not run (left out by --only, another
    experiment's unfinished run) is no source: its twins train themselves."""
    todo_ids = {s.trial_id for s in todo}
    first: dict[str, TrialSpec] = {}
    for s in candidates:
        key = _config_key(s)
        if key not in first and (s.trial_id in todo_ids or status_of(s) == FINISHED):
            first[key] = s
    run, twins = [], {}
    for s in todo:
        source = first.get(_config_key(s), s)
        if source is s:
            run.append(s)
        else:
            twins[s.trial_id] = (source, s)
    return run, twins


def _copy_twin(source: TrialSpec, twin: TrialSpec) -> dict:
    """Give `twin` the record of `source` (an identical config elsewhere), its own config.yaml, and a note (`rundir.copy_run`)."""
    copy_run(source.run_dir, twin.run_dir, twin.config)
    return {"trial_id": twin.trial_id, "status": FINISHED, "error": None, "seconds": 0.0}


def _progress(run_dir: Path) -> int:
    try:
        return int((run_dir / PROGRESS).read_text())
    except (OSError, ValueError):
        return 0
