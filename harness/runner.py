"""Experiment -> trials -> joblib (one process per trial; loky here, Dask across machines), resumable.

A trial is identified by its place in the experiment (`<experiment>/<env>/<variant>/seed<k>`) and runs in
`<out>/runs/<that id>`. Rerunning the same command skips finished trials (their `meta.json` says so and
their config is unchanged) and resumes unfinished ones from their last checkpoint. A failed trial is
recorded in its `meta.json` with its error; the others finish.
"""

from __future__ import annotations

import contextlib
import functools
import os
import re
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from . import config as harness_config
from .config import ConfigError
from .rundir import CHECKPOINT, PROGRESS, comparable_config, copy_run, effective_status, finished_files_problem, read_config, read_meta, verify_manifest

EXPERIMENTS = ("fig2", "fig3_n", "fig3_beta")
TARGETS = {"fig2": ("fig2",), "fig3": ("fig3_n", "fig3_beta"), "table1": (), "all": EXPERIMENTS, "precision": ("precision",), "explore": ("explore",)}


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

    @property
    def run_dir(self) -> Path:
        return Path(self.config["run_dir"])


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.]+", "_", text).strip("_").lower()


def load_experiment(name: str, budget: str) -> DictConfig:
    """`conf/experiment/<name>.yaml` resolved against `conf/budget/<budget>.yaml`."""
    exp = OmegaConf.load(harness_config.CONF_DIR / "experiment" / f"{name}.yaml")
    bud = OmegaConf.load(harness_config.CONF_DIR / "budget" / f"{budget}.yaml")
    merged = OmegaConf.merge({"budget": bud}, {"experiment": exp})
    exp = merged.experiment
    OmegaConf.resolve(merged)
    if exp.get("outside"):  # outside references of this budget (SB3's TD3), drawn beside ours
        exp.variants = {**exp.variants, **exp.outside}
    if "beta_grid" in exp:  # one variant per grid point
        exp.variants = {f"beta={b:g}": [*exp.base, f"algo.beta={b}"] for b in exp.beta_grid}
        if not exp.get("run_first"):  # the grid's two ends first: an interior optimum needs both ends, a sitting cut short keeps them
            exp.run_first = [f"beta={b:g}" for b in (min(exp.beta_grid), max(exp.beta_grid))]
    return exp


def expand(targets: list[str], budget: str, out: Path, seeds: int | None = None, extra: list[str] = ()) -> list[TrialSpec]:
    """Every trial of the experiments behind `targets`, with its fully composed and validated config."""
    harness_config.check_budget(budget)
    specs: list[TrialSpec] = []
    for target in targets:
        for name in TARGETS[target]:
            exp = load_experiment(name, budget)
            first = [v for v in exp.get("run_first") or [] if v in exp.variants]  # a budget may leave some out (SB3 TD3)
            n_seeds = seeds or int(exp.get("seeds") or OmegaConf.load(harness_config.CONF_DIR / "budget" / f"{budget}.yaml").reproduce.trials)
            only = exp.get("variants_on") or {}
            for env_name, labels in only.items():
                bad = [v for v in labels if v not in exp.variants]
                if bad:
                    raise ConfigError(f"experiment {name}: variants_on.{env_name}={bad[0]!r}: not a variant; variants are {', '.join(exp.variants)}")
            for env in exp.envs:
                for variant, overrides in exp.variants.items():
                    if env in only and variant not in only[env]:
                        continue
                    for seed in range(n_seeds):
                        trial_id = f"{name}/{env}/{slug(variant)}/seed{seed}"
                        cfg = harness_config.load([*overrides, f"env={env}", f"budget={budget}", f"seed={seed}",
                                                   f"run_dir={out / 'runs' / trial_id}", "progress=false", "threads=1", *extra])
                        specs.append(TrialSpec(trial_id, name, variant, env, seed, harness_config.to_container(cfg),
                                               first.index(variant) if variant in first else len(first)))
    return specs


def _run_one(spec: TrialSpec) -> dict:
    """Worker body: one trial in its own process, one torch thread; never raises."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from .isolate import exit_with_parent
    from .train import run_trial

    exit_with_parent(spec.launcher_pid)
    t0 = time.perf_counter()
    try:
        run_trial(spec.config, progress=False)
        status, error = "finished", None
    except Exception as e:  # recorded in meta.json by run_trial; reported, not raised
        status, error = "failed", f"{type(e).__name__}: {e}"
    meta = read_meta(spec.run_dir) or {}
    return {"trial_id": spec.trial_id, "status": meta.get("status", status), "error": meta.get("error", error),
            "seconds": round(time.perf_counter() - t0, 1)}


def status_of(spec: TrialSpec) -> str:
    """new | finished | broken (says finished, files are not whole: trained again) | altered (says finished, a file differs
    from its manifest: trained again) | running (its process lives on this host) | resumable | restart (interrupted, failed,
    or `running` with a dead process: `harness.rundir.effective_status`) | stale (the run directory holds a run with another
    config)."""
    meta = read_meta(spec.run_dir)
    if meta is None:
        return "new"
    stored = read_config(spec.run_dir)
    if stored is not None and comparable_config(stored) != comparable_config(spec.config):
        return "stale"
    status = effective_status(meta)
    if status == "finished":
        if finished_files_problem(spec.run_dir, int(spec.config["total_steps"])):
            return "broken"
        return "altered" if verify_manifest(spec.run_dir, meta) else "finished"
    if status == "running":
        return "running"
    return "resumable" if (spec.run_dir / CHECKPOINT).exists() else "restart"


def refuse_stale(specs: list[TrialSpec]) -> None:
    """Never mix runs of another config (say, another budget) into a report, and never overwrite them."""
    stale = [s for s in specs if status_of(s) == "stale"]
    if stale:
        raise ConfigError(f"run_dir={str(stale[0].run_dir)!r}: holds a run with a different config ({len(stale)} of {len(specs)} trials do); "
                          "choose another --out or delete those runs")


@contextlib.contextmanager
def backend_context(backend: str, jobs: int, scheduler: str | None) -> Iterator[None]:
    """loky: local processes. dask: joblib's Dask backend on an existing cluster (or a local one)."""
    import joblib

    if backend == "loky":
        with joblib.parallel_config(backend="loky", n_jobs=jobs, inner_max_num_threads=1):
            yield
        return
    if backend != "dask":
        raise ConfigError(f"--backend={backend!r}: allowed are loky, dask")
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ConfigError("--backend=dask: needs dask[distributed]; pip install -e '.[dask]'") from None
    cluster = None if scheduler else LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(scheduler or cluster)
    try:
        with joblib.parallel_config(backend="dask", n_jobs=jobs):
            yield
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_order(specs: list[TrialSpec]) -> list[TrialSpec]:
    """One env at a time (in listed order), within it each experiment's `run_first` variants first, else as listed: a
    command cut short leaves whole envs and the variants its claims need most, not a little of each."""
    env_rank = {env: i for i, env in enumerate(dict.fromkeys(s.env for s in specs))}
    return sorted(specs, key=lambda s: (env_rank[s.env], s.priority))


def run_trials(specs: list[TrialSpec], jobs: int, backend: str = "loky", scheduler: str | None = None, progress: bool = True,
               sources: list[TrialSpec] = ()) -> list[dict]:
    """Run every trial that is not finished; returns one result row per trial (finished ones included).

    `sources`: other trials of the same output folder (fig2's, for a `reproduce fig3`): a trial whose config equals
    a finished one of theirs is copied from it instead of trained again."""
    from joblib import Parallel, delayed
    from tqdm.auto import tqdm

    from .isolate import in_fresh_process

    refuse_stale(specs)
    todo = run_order([s for s in specs if status_of(s) != "finished"])
    results = [{"trial_id": s.trial_id, "status": "finished", "error": None, "seconds": 0.0} for s in specs if s not in todo]
    todo, twins = dedupe(todo, [*sources, *specs])  # the same config in two experiments (fig2 N=10 = fig3 N=10) trains once
    for s in todo:
        s.launcher_pid = os.getpid()
    for s in [t for t in twins if status_of(twins[t][0]) == "finished"]:
        results.append(_copy_twin(*twins.pop(s)))
    if not todo:
        return results
    steps = {s.trial_id: int(s.config["total_steps"]) for s in todo}
    done: set[str] = set()
    lock, stop = threading.Lock(), threading.Event()

    def poll() -> None:  # steps of running trials, from their `progress` files (works for any backend sharing the disk)
        with lock:
            bar.n = sum(steps[s.trial_id] if s.trial_id in done else min(_progress(s.run_dir), steps[s.trial_id]) for s in todo)
            bar.refresh()

    def poller() -> None:
        while not stop.wait(2.0):
            poll()

    with tqdm(total=sum(steps.values()), unit="step", desc=f"{len(todo)} trials", disable=not progress, dynamic_ncols=True,
              smoothing=0.05) as bar:
        thread = threading.Thread(target=poller, daemon=True)
        thread.start()
        try:
            with backend_context(backend, jobs, scheduler):
                one = _run_one
                if backend == "loky" and jobs == 1:  # joblib would run n_jobs=1 in this process: still one process per trial
                    one = functools.partial(in_fresh_process, _run_one)
                for row in Parallel(return_as="generator_unordered")(delayed(one)(s) for s in todo):
                    results.append(row)
                    done.add(row["trial_id"])
                    for t in [t for t in twins if twins[t][0].trial_id == row["trial_id"]]:
                        if row["status"] == "finished":
                            results.append(_copy_twin(*twins.pop(t)))
                    with lock:
                        bar.set_postfix(last=row["trial_id"], status=row["status"], refresh=False)
                    poll()
        finally:
            stop.set()
            thread.join()
    return results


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
        if key not in first and (s.trial_id in todo_ids or status_of(s) == "finished"):
            first[key] = s
    run, twins = [], {}
    for s in todo:
        source = first.get(_config_key(s), s)
        if source is s:
            run.append(s)
        else:
            twins[s.trial_id] = (source, s)
    return run, twins


_dedupe = dedupe  # the old private name (harness.reproduce still uses it)


def _copy_twin(source: TrialSpec, twin: TrialSpec) -> dict:
    """Give `twin` the record of `source` (an identical config elsewhere), its own config.yaml, and a note (`rundir.copy_run`)."""
    copy_run(source.run_dir, twin.run_dir, twin.config)
    return {"trial_id": twin.trial_id, "status": "finished", "error": None, "seconds": 0.0}


def _progress(run_dir: Path) -> int:
    try:
        return int((run_dir / PROGRESS).read_text())
    except (OSError, ValueError):
        return 0
