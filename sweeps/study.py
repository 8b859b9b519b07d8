"""Optuna studies that survive restarts: shared storage, heartbeats, retries of killed trials, exact trial counts.

- Storage (`sweeps.storage`): SQLite by default (`<studies>/<study>.db`), a journal file with --backend slurm
  (`<studies>/<study>.journal`), or any RDB URL (`postgresql://...`) shared by many workers on many machines. Rerunning
  the same command loads the study and continues it.
- Two ways to run trials, by what the backend's processes are (`harness.backends`). Workers (loky, Dask: a process runs
  trial after trial): each worker asks the study for a trial, runs it and tells it, until the study has its count
  (`worker`). One job per trial (slurm): this process asks, fixes the trial's value, and submits one job for that trial
  number through the backend (`run_as_jobs`); the job runs its seeds and tells the study itself (`run_job`), so a result
  is kept even when this process is gone.
- Preemption on Slurm: the requeued job continues the same Optuna trial (its number travels with the job, its value is
  fixed before the job starts) and its seeds resume byte-identically from their checkpoints (run dirs keyed by the
  value), so the trial's objective is the one an uninterrupted job reports, and the study gains no extra trial. Trials
  are not retried by heartbeat there: a job pending in the queue after a requeue sends none, and a retry would run the
  same runs a second time. A job that ends without a result (cancelled, killed outside Python) is failed without an
  error, not counted, and queued again with its value by the next launch, which resumes its runs (`retry_of`).
- The study keeps what it was made with (budget, env, seeds, overrides, space, pruner, sampler seed) in its user
  attributes. A later command that says otherwise is refused, one line naming the key, the stored value and the
  command's; `--report-only` renders from the stored values what the command left to its defaults.
- A trial's seeds train in `<studies>/<study>/runs/<value>/seed<k>`, keyed by the swept value, so a trial retried after its
  worker was killed resumes its seeds from their checkpoints. The trial stores these paths relative to the studies
  folder, so a report finds them from any working directory, and after the folder moved.
- Killed workers: every running trial sends a heartbeat; one whose heartbeat stops, and whose worker is not alive on this
  host, is failed and re-queued with the same parameters (Optuna's `RetryHeartbeatStaleTrialCallback`). A launch that
  finds running trials of dead or distant workers first waits out their grace period.
- A late result (a worker on another host failed as stale while it still computed) is closed with one line and not
  counted: its retry, resuming the same run folders, counts instead. Each trial is told exactly once.
- Ctrl-C: the stopped trial fails without an error and is not counted; the next launch queues its point again
  (`retry_of`), so its seeds resume from their checkpoints instead of being orphaned by a fresh draw.
- Counting: the study stops at `--trials` finished trials (complete, pruned, or failed with an error).
  A worker starts a trial only while finished + running trials are fewer than that; a trial that loses
  the race is closed at once as `surplus` and never counted.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from algorithms.config import ConfigError

from .spaces import Space, get_space
from .storage import WORKER_ATTR, Heartbeat, open_storage, storage_file, this_worker, worker_alive

LAST_K = 5  # the paper's Fig. 3 metric: mean of the last five evaluations
SETTINGS_ATTR, TRIALS_ATTR = "settings", "trials_requested"  # the study's user attributes: what it was made with, how many asked


@dataclass(frozen=True)
class SweepSettings:
    sweep: str
    budget: str
    env: str
    trials: int
    seeds: int
    storage: str
    study_name: str
    studies_dir: str
    workers: int = 1
    pruner: str = "median"
    sampler_seed: int = 0
    heartbeat: int = 10
    overrides: tuple[str, ...] = field(default_factory=tuple)
    space: Space | None = None  # default: the space file of `sweep`
    launched: tuple[tuple[str, str], ...] = ()  # (("command", ...), ("sitting", ...)): recorded in each run's attempt
    backend: str = "loky"  # harness.backends' name: where the trials run
    cluster: str | None = None  # --cluster (slurm)
    scheduler: str | None = None  # --scheduler (dask)

    def __post_init__(self):
        if self.space is None:
            object.__setattr__(self, "space", get_space(self.sweep))

    @property
    def jobs_per_trial(self) -> bool:
        """Whether each trial is its own job (slurm) rather than one of a worker's trials (loky, Dask)."""
        from harness import backends

        return not backends.get(self.backend).reuses_workers

    def open_storage(self):
        """The study's storage; heartbeats only for workers (a job per trial is followed by its queue, `sweeps.storage`)."""
        return open_storage(self.storage, None if self.jobs_per_trial else self.heartbeat)

    def identity(self) -> dict:
        """What must not change when a study is continued (the trial count may grow), as stored (JSON) values."""
        d = {k: getattr(self, k) for k in ("sweep", "budget", "env", "seeds", "study_name", "pruner", "sampler_seed")}
        return json.loads(json.dumps({**d, "overrides": list(self.overrides), "space": self.space.identity()}))

    def with_stored(self, stored: dict) -> SweepSettings:
        """These settings with the stored values of the study's identity (the space's drawing with it)."""
        simple = {k: stored[k] for k in ("env", "seeds", "pruner", "sampler_seed") if k in stored}
        space = self.space
        if "space" in stored:
            s = stored["space"]
            dist = {k: tuple(v) if isinstance(v, list) else v for k, v in s["dist"].items()}
            space = dataclasses.replace(space, key=s["key"], base=tuple(s["base"]), kind=s["kind"], dist=dist, first=tuple(s["first"]))
        return dataclasses.replace(self, **simple, overrides=tuple(stored.get("overrides", self.overrides)), space=space)


OPTION = {"budget": "--budget", "env": "--env", "seeds": "--seeds", "pruner": "--pruner", "sampler_seed": "--sampler-seed",
          "overrides": "the overrides", "sweep": "sweep", "study_name": "--study-name"}


def _space_text(space: Space) -> str:
    return f"{space.describe()} from `{' '.join(space.base)}`"


def reconcile(stored: dict, settings: SweepSettings, given: set[str] | None) -> SweepSettings:
    """The settings to continue or render the stored study with. `given`: the identity keys the command set itself
    (None: all of them, as when a study is continued). A key it set that differs from the stored one is refused; one it
    left to its default takes the stored value. Keys stored by an older version and no longer used are ignored."""
    current = settings.identity()
    for key in sorted(set(stored) & set(current)):
        if stored[key] != current[key] and (given is None or key in given or key in ("sweep", "budget")):
            option = OPTION.get(key) or (settings.space.range_option if key == "space" and settings.space.range_option else "the space")
            shown = {"space": lambda d: _space_text(settings.with_stored({"space": d}).space)}.get(key, json.dumps)
            raise ConfigError(f"--study-name={settings.study_name!r}: the stored study was made with {key} {shown(stored[key])}, "
                              f"this command gives {shown(current[key])} ({option}); give the stored value, or choose another "
                              "--study-name or --storage")
    return settings.with_stored(stored)


class SurplusTrial(Exception):
    """Another worker already started the last trial the study needed."""


# --- the study --------------------------------------------------------------------------------------------------
def make_pruner(settings: SweepSettings):
    import optuna

    if settings.pruner == "none" or settings.space.grid is not None:
        return optuna.pruners.NopPruner()
    from harness import config as harness_config  # compare from the second half of the first seed on, once 2 trials have finished

    budget = harness_config.load([f"budget={settings.budget}", f"env={settings.env}"])
    return optuna.pruners.MedianPruner(n_startup_trials=2, n_warmup_steps=int(budget.total_steps) // 2)


def open_study(settings: SweepSettings, create: bool, storage=None):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = storage or settings.open_storage()
    sampler = optuna.samplers.TPESampler(seed=settings.sampler_seed, n_startup_trials=3)
    if create:
        return optuna.create_study(study_name=settings.study_name, storage=storage, sampler=sampler, pruner=make_pruner(settings),
                                   direction="maximize", load_if_exists=True)
    try:
        return optuna.load_study(study_name=settings.study_name, storage=storage, sampler=sampler, pruner=make_pruner(settings))
    except KeyError:  # optuna: "Record does not exist."
        known = optuna.study.get_all_study_names(storage)
        raise ConfigError(f"--study-name={settings.study_name!r}: no such study at {settings.storage}; "
                          + (f"studies there: {', '.join(known)}" if known else "it holds none; run the sweep first (without --report-only)")) from None


def stored_settings(study, settings: SweepSettings, given: set[str] | None) -> SweepSettings:
    """`settings` reconciled with what `study` was made with (see `reconcile`); the trial count the last launch asked
    for where the command gave none."""
    stored = study.user_attrs.get(SETTINGS_ATTR)
    if stored is None:
        return settings
    settings = reconcile(stored, settings, given)
    if given is not None and "trials" not in given and TRIALS_ATTR in study.user_attrs:
        settings = dataclasses.replace(settings, trials=int(study.user_attrs[TRIALS_ATTR]))
    return settings


def check_continuation(settings: SweepSettings) -> None:
    """Before anything is written: a study of this name already in the storage must have been made with these settings
    (`reconcile`, which `prepare_study` applies again when it opens the study). A SQLite or journal file not made yet holds
    none (and opening it would make it)."""
    path = storage_file(settings.storage)
    if path is not None and not path.is_file():
        return
    try:
        study = open_study(settings, create=False)
    except ConfigError:  # no study of this name there yet: the launch creates it
        return
    stored_settings(study, settings, None)


def prepare_study(settings: SweepSettings):
    """Create or continue the study: refuse a changed sweep, record the settings, enqueue the points it still needs."""
    from harness import provenance

    study = open_study(settings, create=True)
    if SETTINGS_ATTR not in study.user_attrs:
        for point in settings.space.initial_points():
            study.enqueue_trial(point["params"], user_attrs=point["user_attrs"])
        study.set_user_attr("created_commit", provenance.git_commit())
    settings = stored_settings(study, settings, None)
    study.set_user_attr(SETTINGS_ATTR, settings.identity())  # a study stored by an older version gains its space here
    study.set_user_attr(TRIALS_ATTR, settings.trials)
    (enqueue_grid if settings.space.grid is not None else requeue_interrupted)(study, settings)
    return study


def requeue_interrupted(study, settings: SweepSettings) -> None:
    """A trial stopped by Ctrl-C failed with no error: queue its point again, once."""
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    retried = {t.user_attrs.get("retry_of") for t in trials} | {t.system_attrs.get("failed_trial") for t in trials}
    for t in trials:
        if t.state == TrialState.FAIL and not {"error", "surplus"} & set(t.user_attrs) and t.number not in retried:
            attrs = {k: t.user_attrs[k] for k in settings.space.enqueue_attrs if k in t.user_attrs}
            study.enqueue_trial(t.params, user_attrs={**attrs, "retry_of": t.number})


def enqueue_grid(study, settings: SweepSettings) -> None:
    """Every grid point once: enqueue those no live or counted trial holds yet."""
    from optuna.trial import TrialState

    param, trials = settings.space.param, study.get_trials(deepcopy=False)
    held = {t.params.get(param) for t in trials if t.state != TrialState.FAIL or "error" in t.user_attrs}
    held |= {t.system_attrs.get("fixed_params", {}).get(param) for t in trials if t.state == TrialState.WAITING}
    for point in settings.space.grid_points(settings.trials):
        if point["params"][param] not in held:
            study.enqueue_trial(point["params"], user_attrs=point["user_attrs"])


def counted(t) -> bool:
    """Whether a finished trial counts towards the study's trials: complete, pruned, or failed with an error."""
    return t.state.name in ("COMPLETE", "PRUNED") or (t.state.name == "FAIL" and "error" in t.user_attrs)


def finished_count(study, include_running: bool) -> int:
    return sum(1 for t in study.get_trials(deepcopy=False) if counted(t) or (include_running and t.state.name == "RUNNING"))


def wait_for_stale(study, settings: SweepSettings, log=print) -> None:
    """Running trials at launch may be dead (a killed sweep) or alive elsewhere: wait out their grace period. Those whose
    worker runs on this host are alive and need no wait."""
    from optuna.storages import fail_stale_trials
    from optuna.trial import TrialState

    running = [t.number for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
               if not worker_alive(t.user_attrs.get(WORKER_ATTR))]
    if not running:
        return
    grace = 2 * settings.heartbeat
    log(f"{len(running)} trial(s) marked running ({running}); waiting {grace + 1} s for their heartbeat: "
        "dead ones are failed and queued again with the same parameters")
    time.sleep(grace + 1)
    fail_stale_trials(study)


RECORD = "{study}.json"  # beside the study (<studies>/<study>.db): every launch of it, as reproduce.json records reproduce's


def record_path(settings: SweepSettings) -> Path:
    return Path(settings.studies_dir) / RECORD.format(study=settings.study_name)


# --- run dirs ------------------------------------------------------------------------------------------------------
def value_key(space: Space, value) -> str:
    return f"{space.param}_{value!r}".replace("+", "")


def run_dir_of(settings: SweepSettings, key: str, seed: int) -> Path:
    """Where a trial's seed trains, relative to the studies folder (what the trial stores)."""
    return Path(settings.study_name) / "runs" / key / f"seed{seed}"


def resolve_run_dir(stored: str, settings: SweepSettings) -> Path:
    """A run dir a trial stored: absolute as it is; relative to the studies folder from the study's own folder on (a path
    stored by an older version, relative to its command's working directory, is re-rooted there too)."""
    p = Path(stored)
    if p.is_absolute():
        return p
    parts = p.parts
    start = parts.index(settings.study_name) if settings.study_name in parts else 0
    return Path(settings.studies_dir).joinpath(*parts[start:])


def seed_config(settings: SweepSettings, value_overrides: list[str], key: str, seed: int) -> dict:
    from harness import config as harness_config

    run_dir = Path(settings.studies_dir) / run_dir_of(settings, key, seed)
    cfg = harness_config.load([*settings.space.base, *value_overrides, f"env={settings.env}", f"budget={settings.budget}",
                               f"seed={seed}", f"run_dir={run_dir}", "progress=false", "threads=1", *settings.overrides])
    return harness_config.to_container(cfg)


# --- the objective ---------------------------------------------------------------------------------------------------
def last_k_mean(evaluations) -> float:
    values = [float(e["mean_return"]) for e in evaluations][-LAST_K:]
    return sum(values) / len(values)


class TrialWriter:
    """A running trial's writes (intermediate values, user attributes), noticing once another worker has closed it (failed
    as stale while this one computed): from then on nothing is written and nothing pruned; training goes on, so that the
    run folders are whole for the trial's retry, which waits on their locks and then finds them finished."""

    def __init__(self, trial):
        self.trial, self.reported, self.lost = trial, set(), False

    def _write(self, fn, *args) -> None:
        from optuna.exceptions import UpdateFinishedTrialError

        if not self.lost:
            try:
                fn(*args)
            except UpdateFinishedTrialError:
                self.lost = True

    def attr(self, key: str, value) -> None:
        self._write(self.trial.set_user_attr, key, value)

    def report(self, value: float, step: int) -> bool:
        """Report the running objective at `step` (once per step: a resumed seed may reach a step twice); True to prune."""
        if step not in self.reported:
            self.reported.add(step)
            self._write(self.trial.report, value, step)
        return not self.lost and self.trial.should_prune()


def check_not_surplus(trial, settings: SweepSettings) -> None:
    rank = sum(1 for t in trial.study.get_trials(deepcopy=False)
               if t.number < trial.number and (counted(t) or t.state.name == "RUNNING"))
    if rank >= settings.trials:
        trial.set_user_attr("surplus", True)
        raise SurplusTrial(f"the study already has {settings.trials} trials")


def run_seeds(writer: TrialWriter, settings: SweepSettings, overrides: list[str], key: str) -> list[float]:
    """Train the trial's seeds in turn; report the running mean after each evaluation. Returns the per-seed objectives."""
    from harness.rundir import read_evaluation_rows
    from harness.train import run_trial

    per_seed: list[float] = []
    run_dirs: list[str] = []
    for k in range(settings.seeds):
        cfg = seed_config(settings, overrides, key, k)
        offset = k * (int(cfg["total_steps"]) + 1)  # intermediate steps: seed k's evaluations after seed k-1's

        def on_evaluation(step, evaluations, offset=offset):
            return writer.report((sum(per_seed) + last_k_mean(evaluations)) / (len(per_seed) + 1), offset + step)

        run_dir = run_trial(cfg, progress=False, on_evaluation=on_evaluation, launched=dict(settings.launched))
        per_seed.append(last_k_mean(read_evaluation_rows(run_dir)))
        run_dirs.append(str(run_dir_of(settings, key, k)))
        writer.report(sum(per_seed) / len(per_seed), offset + int(cfg["total_steps"]))
        writer.attr("seed_values", per_seed)
        writer.attr("run_dirs", run_dirs)
    return per_seed


def objective(trial, settings: SweepSettings) -> float:
    """Mean over seeds of the mean of the last five evaluations; reports running values for pruning."""
    import optuna

    from harness.train import TrialStopped

    check_not_surplus(trial, settings)
    space = settings.space
    value, overrides = space.suggest(trial)
    if space.grid is not None and value not in space.grid[: settings.trials]:  # queued when the study asked for more points
        trial.set_user_attr("surplus", True)
        raise SurplusTrial(f"{space.param}={value} is beyond the {settings.trials} grid points now requested")
    writer = TrialWriter(trial)
    try:
        per_seed = run_seeds(writer, settings, overrides, value_key(space, value))
    except TrialStopped:
        raise optuna.TrialPruned(f"pruned during seed {len(trial.user_attrs.get('seed_values', []))}") from None
    except Exception as e:
        writer.attr("error", f"{type(e).__name__}: {e}"[:500])
        raise
    result = sum(per_seed) / len(per_seed)
    if not math.isfinite(result):
        writer.attr("error", f"non-finite objective {result}")
        raise ValueError(f"non-finite objective {result}")
    return result


# --- the worker loop -------------------------------------------------------------------------------------------------
def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run_and_tell(study, trial, objective_fn, log, fail_on_interrupt: bool = True, around=contextlib.nullcontext) -> str:
    """Run `objective_fn(trial)` inside `around()` (a heartbeat), tell its outcome once; the state the trial ends in. A late
    result (another process closed the trial meanwhile) is closed with one line and not counted. Ctrl-C or SIGTERM
    (KeyboardInterrupt): the trial is failed without an error (`fail_on_interrupt`, a worker's: its point is queued again
    by the next launch), or left running (a Slurm job's: the requeued job continues it), and the interrupt goes on."""
    import optuna
    from optuna.trial import TrialState

    state, value = TrialState.FAIL, None
    try:
        with around():
            value, state = objective_fn(trial), TrialState.COMPLETE
    except optuna.TrialPruned:
        state = TrialState.PRUNED
    except SurplusTrial:
        pass
    except Exception as e:
        log(f"trial #{trial.number} failed: {type(e).__name__}: {str(e).strip().splitlines()[0][:300] if str(e).strip() else ''}")
    except KeyboardInterrupt:
        if fail_on_interrupt:
            study.tell(trial, state=TrialState.FAIL, skip_if_finished=True)
        raise
    if state == TrialState.COMPLETE and not (isinstance(value, (int, float)) and math.isfinite(value)):
        state, value = TrialState.FAIL, None
    told = study.tell(trial, value, state=state, skip_if_finished=True)
    if told.state != state or (state == TrialState.COMPLETE and told.values != [value]):
        log(f"trial #{trial.number}: another worker failed it as stale while it ran (its heartbeat came late); its result "
            f"({state.name.lower()}) is not counted, its retry is")
    return told.state.name


def run_next_trial(study, storage, objective_fn, heartbeat: float, log=None) -> str:
    """Ask for one trial, run `objective_fn` on it with a heartbeat, tell its outcome once. Returns the state it ends in.

    Optuna's `study.optimize` does the same, but tells unconditionally: a trial that another worker failed as stale
    meanwhile then ends in a traceback ("Cannot tell a FAIL trial"). Here such a late result is closed with one line and not
    counted; the trial's retry counts instead."""
    from optuna.storages import fail_stale_trials

    fail_stale_trials(study)  # what study.optimize does before each trial (live workers on this host are spared)
    trial = study.ask()
    trial.set_user_attr(WORKER_ATTR, this_worker())
    return run_and_tell(study, trial, objective_fn, log or _stderr,
                        around=lambda: Heartbeat(storage, study.study_name, trial.number, heartbeat))


def worker(settings: SweepSettings, worker_id: int, launcher_pid: int | None = None) -> int:
    """One process: run trials until the study has `settings.trials` finished ones. Returns trials run here."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from harness.isolate import exit_with_parent

    exit_with_parent(launcher_pid)  # a killed sweep leaves no worker behind (its trial is retried on the next launch)
    storage = settings.open_storage()
    study = open_study(dataclasses.replace(settings, sampler_seed=_sampler_seed(settings, worker_id, storage)), create=False,
                       storage=storage)
    ran = 0
    while finished_count(study, include_running=True) < settings.trials:
        run_next_trial(study, storage, lambda t: objective(t, settings), settings.heartbeat)
        ran += 1
    return ran


def _sampler_seed(settings: SweepSettings, worker_id: int, storage) -> int:
    """A relaunched sweep must not replay its sampler's first draws: seed from (seed, worker, trials so far)."""
    import numpy as np

    existing = len(open_study(settings, create=False, storage=storage).get_trials(deepcopy=False))
    return int(np.random.SeedSequence([settings.sampler_seed, worker_id, existing]).generate_state(1)[0])


# --- one job per trial (slurm) ---------------------------------------------------------------------------------------
SUBMITTED_ATTR = "submitted"  # a trial's user attribute: the launch that fixed its value and submitted its job


@dataclass(frozen=True)
class TrialJob:
    """What one Slurm job runs: trial `number` of the study, whose value was fixed before the job was submitted. A requeued
    job gets the same item again, and continues the same trial."""

    settings: SweepSettings
    number: int

    @property
    def key(self) -> str:
        """Its stable name in the job folder (`harness.backends`' re-attaching): the same trial, the same job."""
        return f"trial{self.number}"


def trial_run_dirs(settings: SweepSettings, frozen) -> list[Path]:
    """The run dirs of a trial's seeds, from its value (fixed when it was asked)."""
    param = settings.space.param
    value = frozen.user_attrs.get(param, frozen.params.get(param))
    if value is None:
        return []
    key = value_key(settings.space, value)
    return [Path(settings.studies_dir) / run_dir_of(settings, key, k) for k in range(settings.seeds)]


def _frozen(study, number: int):
    storage = study._storage  # optuna's Study keeps no public handle on a trial by number
    return storage.get_trial(storage.get_trial_id_from_study_id_trial_number(study._study_id, number))


def _outcome(frozen, note: str | None = None) -> dict:
    return {"number": frozen.number, "state": frozen.state.name, "value": frozen.value if frozen.state.name == "COMPLETE" else None,
            "note": note}


def run_job(job: TrialJob) -> dict:
    """In the Slurm job: run trial `job.number` (its seeds, resumed from their checkpoints where a previous attempt of this
    job got that far) and tell the study its outcome; returns it. A trial told already (a job run again after its result
    was in) is returned as it is. Slurm's signal or SIGTERM leaves the trial running, for the requeued job."""
    import warnings

    import optuna

    from harness.run_meta import slurm_job_id

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    warnings.filterwarnings("ignore", message="The reported value is ignored because this `step`")  # a resumed seed's early steps
    settings = job.settings
    study = open_study(settings, create=False)
    frozen = _frozen(study, job.number)
    if frozen.state.is_finished():
        return _outcome(frozen, "told before this job ran")
    trial = optuna.trial.Trial(study, frozen._trial_id)
    trial.set_user_attr(WORKER_ATTR, {**this_worker(), "slurm_job_id": slurm_job_id()})
    run_and_tell(study, trial, lambda t: objective(t, settings), _stderr, fail_on_interrupt=False)
    return _outcome(_frozen(study, job.number))


class JobClient:
    """The launching side of `run_as_jobs`: `settings.workers` slots, each submitting one trial's job at a time through the
    backend and waiting for it (so the sampler sees every finished trial before it draws the next, as a worker's does).
    Trials left running by an earlier launch are submitted first under their own numbers (the backend re-attaches to a
    job still queued or running, and follows a run still trained elsewhere)."""

    def __init__(self, study, settings: SweepSettings, resume: list[int], log=print):
        from harness import backends

        self.study, self.settings, self.resume, self.log = study, settings, list(resume), log
        self.backend = backends.get(settings.backend)
        self.folder = Path(settings.studies_dir) / settings.study_name / "slurm"
        self.lock = threading.Lock()
        self.lost: list[int] = []
        self.errors: list[BaseException] = []

    def next_job(self) -> TrialJob | None:
        """The next trial to submit: one left running by an earlier launch, else a new one while the study needs one, its
        value drawn and fixed here (so a requeued job continues it); None when the study has its count."""
        with self.lock:
            while self.resume:
                number = self.resume.pop(0)
                if not _frozen(self.study, number).state.is_finished():  # its job may have told it since the launch looked
                    return TrialJob(self.settings, number)
            if finished_count(self.study, include_running=True) >= self.settings.trials:
                return None
            trial = self.study.ask()
            trial.set_user_attr(SUBMITTED_ATTR, {**this_worker(), "backend": self.settings.backend})
            self.settings.space.suggest(trial)
            return TrialJob(self.settings, trial.number)

    def busy(self, job: TrialJob) -> bool:
        """Whether one of the trial's runs is trained now by a live process (its pid here, its lease elsewhere)."""
        from harness.rundir import read_meta
        from harness.status import RUNNING, effective_status

        dirs = trial_run_dirs(self.settings, _frozen(self.study, job.number))
        return any(effective_status(read_meta(d), d) == RUNNING for d in dirs if (d / "meta.json").is_file())

    def on_lost(self, job: TrialJob, why: str) -> dict:
        """A job that ended without a result: its trial, unless its job told it already, is failed without an error (not
        counted; the next launch queues its value again and resumes its runs). This slot submits no more (a cancel is
        honoured)."""
        import optuna

        with self.lock:
            frozen = _frozen(self.study, job.number)
            if frozen.state.is_finished():
                return _outcome(frozen, "told by its job")
            optuna.trial.Trial(self.study, frozen._trial_id).set_user_attr("lost", why[:300])
            self.study.tell(job.number, state=optuna.trial.TrialState.FAIL, skip_if_finished=True)
            self.lost.append(job.number)
            return {**_outcome(_frozen(self.study, job.number), f"its job was lost: {why}"), "lost": True}

    def slot(self) -> None:
        """Submit, wait, repeat: until the study has its count, a job of this slot is lost, or another slot failed."""
        try:
            lost = False
            while not lost and not self.errors:
                job = self.next_job()
                if job is None:
                    return
                for row in self.backend.run(run_job, [job], 1, self.settings.scheduler, cluster=self.settings.cluster, folder=self.folder,
                                            lost=self.on_lost, key=lambda j: j.key, busy=self.busy):
                    lost = lost or bool(row.get("lost"))
                    shown = f", objective {row['value']:.4g}" if row.get("value") is not None else ""
                    self.log(f"trial #{row['number']}: {row['state'].lower()}{shown}" + (f" ({row['note']})" if row.get("note") else ""))
        except BaseException as e:  # noqa: BLE001 (raised again by run_as_jobs, in the launching thread)
            self.errors.append(e)


def run_as_jobs(study, settings: SweepSettings, log=print) -> list[int]:
    """Run the study to its count, one job per trial, `settings.workers` jobs at once; the trials whose jobs were lost."""
    from optuna.trial import TrialState

    resume = [t.number for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))  # all but a live worker's here
              if SUBMITTED_ATTR in t.user_attrs or not worker_alive(t.user_attrs.get(WORKER_ATTR))]
    if resume:
        log(f"{len(resume)} trial(s) left running by an earlier launch ({resume}): submitted again under their own numbers "
            "(a job still queued or running is re-attached to; their runs resume from their checkpoints)")
    client = JobClient(study, settings, resume, log)
    threads = [threading.Thread(target=client.slot, name=f"slot-{k}", daemon=True) for k in range(settings.workers)]
    for t in threads:
        t.start()
    for t in threads:
        while t.is_alive():  # a timeout, so that Ctrl-C reaches this thread
            t.join(timeout=0.5)
    if client.errors:
        raise client.errors[0]
    return client.lost
