"""Optuna studies that survive restarts: RDB storage, heartbeats, retries of killed trials, exact trial counts.

- Storage: SQLite by default (`<studies>/<study>.db`), or any RDB URL (`postgresql://...`) shared by many
  workers on many machines. Rerunning the same command loads the study and continues it.
- A trial's seeds train in `<studies>/<study>/runs/<value>/seed<k>`, keyed by the swept value, so a trial
  retried after its worker was killed resumes its seeds from their checkpoints.
- Killed workers: every running trial sends a heartbeat; one whose heartbeat stops is failed and re-queued
  with the same parameters (Optuna's `RetryHeartbeatStaleTrialCallback`). A launch that finds running
  trials first waits out their grace period, so it never counts a dead trial as running.
- Ctrl-C: the stopped trial fails without an error and is not counted; the next launch queues its point again
  (`retry_of`), so its seeds resume from their checkpoints instead of being orphaned by a fresh draw.
- Counting: the study stops at `--trials` finished trials (complete, pruned, or failed with an error).
  A worker starts a trial only while finished + running trials are fewer than that; a trial that loses
  the race is closed at once as `surplus` and never counted.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

from algorithms.config import ConfigError

from .spaces import Space, get_space

LAST_K = 5  # the paper's Fig. 3 metric: mean of the last five evaluations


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
    beta_range: tuple[float, float] | None = None
    overrides: tuple[str, ...] = field(default_factory=tuple)

    @property
    def space(self) -> Space:
        return get_space(self.sweep, self.beta_range)

    def identity(self) -> dict:
        """What must not change when a study is continued (the trial count may grow)."""
        d = asdict(self)
        for k in ("trials", "workers", "storage", "studies_dir", "heartbeat"):
            d.pop(k)
        d["beta_range"] = list(d["beta_range"]) if d["beta_range"] else None
        d["overrides"] = list(d["overrides"])
        return d


class SurplusTrial(Exception):
    """Another worker already started the last trial the study needed."""


# --- storage ------------------------------------------------------------------------------------
def make_storage(settings: SweepSettings):
    import optuna
    from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

    url = settings.storage
    engine = {"connect_args": {"timeout": 60}} if url.startswith("sqlite") else {}
    if url.startswith("sqlite:///"):
        Path(url[len("sqlite:///"):]).parent.mkdir(parents=True, exist_ok=True)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    warnings.filterwarnings("ignore", category=FutureWarning, module="optuna")
    try:
        return RDBStorage(url, engine_kwargs=engine, heartbeat_interval=settings.heartbeat, grace_period=2 * settings.heartbeat,
                          heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=3))
    except Exception as e:  # unreachable server, missing driver, bad path: one line, nothing created
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ConfigError(f"--storage={url!r}: cannot open it ({type(e).__name__}: {reason[:160]})") from None


SQLITE_MAGIC = b"SQLite format 3\x00"  # the first 16 bytes of every SQLite database file


def check_storage_reachable(url: str, must_exist: bool = False) -> None:
    """Before anything is created (folders, BUDGET stamps): a SQLite path must be a folder we can write in and, where the
    file exists, an SQLite database; any other URL must connect. `must_exist` (--report-only): the SQLite file must be
    there (opening a missing one would create an empty study database)."""
    if url.startswith("sqlite:///"):
        path = Path(url[len("sqlite:///"):])
        if path.is_dir():
            raise ConfigError(f"--storage={url!r}: {str(path)!r} is a folder, not a database file; name a .db file")
        if path.exists():
            try:
                with open(path, "rb") as f:
                    head = f.read(len(SQLITE_MAGIC))
            except OSError as e:
                raise ConfigError(f"--storage={url!r}: cannot read {str(path)!r} ({e.strerror})") from None
            if head and head != SQLITE_MAGIC:
                raise ConfigError(f"--storage={url!r}: {str(path)!r} is not an SQLite database; choose another --storage, or move the "
                                  "file aside if it is yours")
            return
        if must_exist:
            raise ConfigError(f"--storage={url!r}: no study database at {str(path)!r}; run the sweep first (without --report-only), "
                              "or name its --storage or --studies")
        missing = [p for p in (path.parent, *path.parent.parents) if not p.exists()]
        try:  # create the missing folders to learn whether they can be, then remove them again: nothing is left
            for folder in reversed(missing):
                folder.mkdir()
        except OSError as e:
            raise ConfigError(f"--storage={url!r}: cannot create its folder {str(path.parent)!r} ({e.strerror})") from None
        finally:
            for folder in missing:
                with contextlib.suppress(OSError):
                    folder.rmdir()
        if not os.access(path.parent if path.parent.exists() else next(p for p in path.parents if p.exists()), os.W_OK):
            raise ConfigError(f"--storage={url!r}: no write access to {str(path.parent)!r}")
        return
    try:
        import sqlalchemy

        engine = sqlalchemy.create_engine(url)
        with engine.connect():
            pass
        engine.dispose()
    except Exception as e:
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ConfigError(f"--storage={url!r}: cannot connect ({type(e).__name__}: {reason[:160]})") from None


def make_pruner(name: str, settings: SweepSettings):
    import optuna

    if name == "none" or settings.space.grid is not None:
        return optuna.pruners.NopPruner()
    if name == "median":  # compare from the second half of the first seed on, once 2 trials have finished
        from harness import config as harness_config

        budget = harness_config.load([f"budget={settings.budget}", f"env={settings.env}"])
        return optuna.pruners.MedianPruner(n_startup_trials=2, n_warmup_steps=int(budget.total_steps) // 2)
    raise ConfigError(f"--pruner={name!r}: allowed are median, none")


class _InterruptWithoutTraceback:
    """Logging filter: Optuna logs a trial stopped by Ctrl-C with the KeyboardInterrupt's traceback, one per worker;
    keep its one-line warning (which trial, which parameters) and drop the traceback."""

    @staticmethod
    def filter(record) -> bool:
        if record.exc_info and isinstance(record.exc_info[1], KeyboardInterrupt):
            record.exc_info = record.exc_text = None
        return True


def open_study(settings: SweepSettings, create: bool):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    for handler in optuna.logging.get_logger("optuna").handlers:  # a handler's filters see its child loggers' records too
        if not any(isinstance(f, _InterruptWithoutTraceback) for f in handler.filters):
            handler.addFilter(_InterruptWithoutTraceback())
    storage = make_storage(settings)
    sampler = optuna.samplers.TPESampler(seed=settings.sampler_seed, n_startup_trials=3)
    pruner = make_pruner(settings.pruner, settings)
    if create:
        return optuna.create_study(study_name=settings.study_name, storage=storage, sampler=sampler, pruner=pruner,
                                   direction="maximize", load_if_exists=True)
    try:
        return optuna.load_study(study_name=settings.study_name, storage=storage, sampler=sampler, pruner=pruner)
    except KeyError:  # optuna: "Record does not exist."
        known = optuna.study.get_all_study_names(storage)
        raise ConfigError(f"--study-name={settings.study_name!r}: no such study at {settings.storage}; "
                          + (f"studies there: {', '.join(known)}" if known else "it holds none; run the sweep first (without --report-only)")) from None


def prepare_study(settings: SweepSettings):
    """Create or continue the study; enqueue the space's first points once; refuse a changed sweep."""
    from harness import provenance

    study = open_study(settings, create=True)
    stored = study.user_attrs.get("settings")
    if stored is None:
        for point in settings.space.initial_points(settings.trials):
            study.enqueue_trial(point["params"], user_attrs=point["user_attrs"])
        study.set_user_attr("settings", settings.identity())
        study.set_user_attr("created_commit", provenance.git_commit())
    elif stored != settings.identity():
        diff = sorted(k for k in stored if stored[k] != settings.identity().get(k))
        raise ConfigError(f"--study-name={settings.study_name!r}: the stored study was made with other settings ({', '.join(diff)}); "
                          "choose another --study-name or --storage")
    from optuna.trial import TrialState

    if settings.space.grid is None:  # a trial stopped by Ctrl-C failed with no error: queue its point again, once
        trials = study.get_trials(deepcopy=False)
        retried = {t.user_attrs.get("retry_of") for t in trials} | {t.system_attrs.get("failed_trial") for t in trials}
        for t in trials:
            if t.state == TrialState.FAIL and not {"error", "surplus"} & set(t.user_attrs) and t.number not in retried:
                attrs = {k: t.user_attrs[k] for k in settings.space.enqueue_attrs if k in t.user_attrs}
                study.enqueue_trial(t.params, user_attrs={**attrs, "retry_of": t.number})
    if settings.space.grid is not None:  # every grid point once: enqueue those no live trial holds yet

        held = {t.params.get("n_heads") for t in study.get_trials(deepcopy=False)
                if t.state != TrialState.FAIL or "error" in t.user_attrs}
        held |= {t.system_attrs.get("fixed_params", {}).get("n_heads") for t in study.get_trials(deepcopy=False, states=(TrialState.WAITING,))}
        for point in settings.space.grid_points(settings.trials):
            if point["params"]["n_heads"] not in held:
                study.enqueue_trial(point["params"], user_attrs=point["user_attrs"])
    return study


def finished_count(study, include_running: bool) -> int:
    from optuna.trial import TrialState

    n = 0
    for t in study.get_trials(deepcopy=False):
        if t.state in (TrialState.COMPLETE, TrialState.PRUNED) or (t.state == TrialState.FAIL and "error" in t.user_attrs):
            n += 1
        elif include_running and t.state == TrialState.RUNNING:
            n += 1
    return n


def wait_for_stale(study, settings: SweepSettings, log=print) -> None:
    """Running trials at launch may be dead (a killed sweep) or alive elsewhere: wait out their grace period."""
    from optuna.storages import fail_stale_trials
    from optuna.trial import TrialState

    running = [t.number for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))]
    if not running:
        return
    grace = 2 * settings.heartbeat
    log(f"{len(running)} trial(s) marked running ({running}); waiting {grace + 1} s for their heartbeat: "
        "dead ones are failed and queued again with the same parameters")
    time.sleep(grace + 1)
    fail_stale_trials(study)


# --- the objective -------------------------------------------------------------------------------
def last_k_mean(evaluations) -> float:
    values = [float(e["mean_return"]) for e in evaluations][-LAST_K:]
    return sum(values) / len(values)


def seed_config(settings: SweepSettings, value_overrides: list[str], value_key: str, seed: int) -> dict:
    from harness import config as harness_config

    run_dir = Path(settings.studies_dir) / settings.study_name / "runs" / value_key / f"seed{seed}"
    cfg = harness_config.load([*settings.space.base, *value_overrides, f"env={settings.env}", f"budget={settings.budget}",
                               f"seed={seed}", f"run_dir={run_dir}", "progress=false", "threads=1", *settings.overrides])
    return harness_config.to_container(cfg)


def value_key(space: Space, value) -> str:
    return f"{space.param}_{value!r}".replace("+", "")


def objective(trial, settings: SweepSettings) -> float:
    """Mean over seeds of the mean of the last five evaluations; reports running values for pruning."""
    import csv

    import optuna

    from harness.train import TrialStopped, run_trial

    rank = sum(1 for t in trial.study.get_trials(deepcopy=False)
               if t.number < trial.number and (t.state.is_finished() or t.state.name == "RUNNING")
               and not (t.state.name == "FAIL" and "error" not in t.user_attrs))
    if rank >= settings.trials:
        trial.set_user_attr("surplus", True)
        raise SurplusTrial(f"the study already has {settings.trials} trials")
    space = settings.space
    value, overrides = space.suggest(trial)
    if space.grid is not None and value not in space.grid[: settings.trials]:  # queued when the study asked for more points
        trial.set_user_attr("surplus", True)
        raise SurplusTrial(f"{space.param}={value} is beyond the {settings.trials} grid points now requested")
    key = value_key(space, value)
    per_seed: list[float] = []
    run_dirs: list[str] = []
    reported: set[int] = set()

    def report(value: float, step: int) -> None:
        if step not in reported:  # a resumed or finished seed may reach a step twice
            reported.add(step)
            trial.report(value, step)

    try:
        for k in range(settings.seeds):
            cfg = seed_config(settings, overrides, key, k)
            offset = k * (int(cfg["total_steps"]) + 1)  # intermediate steps: seed k's evaluations after seed k-1's

            def on_evaluation(step, evaluations, offset=offset):
                report((sum(per_seed) + last_k_mean(evaluations)) / (len(per_seed) + 1), offset + step)
                return trial.should_prune()

            run_dir = run_trial(cfg, progress=False, on_evaluation=on_evaluation)
            with open(Path(run_dir) / "evaluations.csv") as f:
                per_seed.append(last_k_mean(list(csv.DictReader(f))))
            run_dirs.append(str(run_dir))
            report(sum(per_seed) / len(per_seed), offset + int(cfg["total_steps"]))
            trial.set_user_attr("seed_values", per_seed)
            trial.set_user_attr("run_dirs", run_dirs)
    except TrialStopped:
        raise optuna.TrialPruned(f"pruned during seed {len(per_seed)}") from None
    except Exception as e:
        trial.set_user_attr("error", f"{type(e).__name__}: {e}"[:500])
        raise
    result = sum(per_seed) / len(per_seed)
    if not math.isfinite(result):
        trial.set_user_attr("error", f"non-finite objective {result}")
        raise ValueError(f"non-finite objective {result}")
    return result


def worker(settings: SweepSettings, worker_id: int, launcher_pid: int | None = None) -> int:
    """One process: run trials until the study has `settings.trials` finished ones. Returns trials run here."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from harness.isolate import exit_with_parent

    exit_with_parent(launcher_pid)  # a killed sweep leaves no worker behind (its trial is retried on the next launch)
    import dataclasses

    import numpy as np

    existing = len(open_study(settings, create=False).get_trials(deepcopy=False))
    # a relaunched sweep must not replay its sampler's first draws: seed from (seed, worker, trials so far)
    seed = int(np.random.SeedSequence([settings.sampler_seed, worker_id, existing]).generate_state(1)[0])
    study = open_study(dataclasses.replace(settings, sampler_seed=seed), create=False)
    ran = 0
    while finished_count(study, include_running=True) < settings.trials:
        study.optimize(lambda t: objective(t, settings), n_trials=1, catch=(Exception,), gc_after_trial=False)
        ran += 1
    return ran
