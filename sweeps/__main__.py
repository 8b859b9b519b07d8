"""`python -m sweeps NAME`: an Optuna study over one config key, resumable, on one or many workers. NAME is a space file of
harness/conf/sweep (beta: Multi-TD3's beta; n: its N), or the path of one; adding a sweep is adding a file there."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import shlex
import sys
import textwrap
import time
from pathlib import Path

from algorithms.config import ConfigError
from harness.cli import OneLineParser

from .spaces import PRUNERS, Space, get_space, load_space, range_options, space_names, space_path

HEAD = """\
Optuna sweeps of one config key each (objective: the Fig. 3 metric, the mean of the last five evaluations, averaged
over the budget's seeds; every trial uses the same seeds). A sweep is a yaml file of harness/conf/sweep: its key, how
its values are drawn, the base config. The sweeps there:
"""
TAIL = """
Where the trials run (--backend):
{backends}
  A sweep on loky or Dask runs --workers worker processes, each running trial after trial. On slurm each Optuna
  trial (its seeds inside) is one job, and --workers jobs are in the queue at once (settings: --cluster); the job tells
  the study its result itself, so Ctrl-C here detaches and the jobs run on.

Storage: SQLite at <studies>/<study>.db by default, where every trial runs on this machine. With --backend slurm the
default is an Optuna journal file, <studies>/<study>.journal (journal:///PATH): SQLite's file locks are broken on many
shared (NFS) filesystems, so SQLite is refused there, while the journal appends under a link() lock that NFS keeps
atomic and needs no server. --storage takes any RDB URL (postgresql://user@host/db) on every backend: for many
workers on many machines, or a site that runs a database. Rerunning the same command continues the study.

Killed and preempted trials: a killed worker's trial (loky, Dask) is retried from its seeds' checkpoints once its
heartbeat stops (--heartbeat). A preempted or requeued Slurm job continues the same Optuna trial, its seeds resuming
byte-identically from their checkpoints; a job cancelled or killed outside Python leaves its trial failed and not
counted, and the next run of the same command queues its value again and resumes its runs.

Examples:
  python -m sweeps beta --budget smoke
  python -m sweeps n --budget reduced --workers 2
  python -m sweeps beta --storage postgresql://me@db/sweeps --workers 4   # on each of several machines
  python -m sweeps beta --budget reduced --backend slurm --cluster mycluster.yaml --workers 8
  python -m sweeps my_space.yaml --budget smoke                          # a space file of your own
  optuna-dashboard sqlite:///results/reduced/studies/beta-ant-reduced.db   # watch it (a journal: optuna-dashboard FILE)
"""


def _help() -> str:
    lines = []
    for name in space_names():
        try:
            text = load_space(space_path(name)).help
        except ConfigError as e:
            text = f"(unreadable: {e})"
        lines += textwrap.wrap(text, 110, initial_indent=f"  {name:<5} ", subsequent_indent=" " * 8) or [f"  {name}"]
    from harness import backends

    return HEAD + "\n".join(lines) + "\n" + TAIL.format(backends=backends.help_text())


def _dest(option: str) -> str:
    return option.lstrip("-").replace("-", "_")


def parse(argv: list[str]) -> argparse.Namespace:
    from harness import backends

    p = OneLineParser(prog="python -m sweeps", description=_help(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep", help=f"{' | '.join(space_names())}, or the path of a space .yaml file")
    p.add_argument("--budget", default="reduced", help="smoke | ci | reduced | evidence | paper (default: reduced)")
    p.add_argument("--env", default=None, help="env alias or id (default: the budget's sweep env)")
    p.add_argument("--trials", type=int, default=None, help="finished Optuna trials to reach (default: the budget's; a grid: all its points)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per trial (default: the budget's)")
    p.add_argument("--workers", type=int, default=1, help="trials at once (default: 1): worker processes (loky, Dask), or jobs in "
                   "the queue (slurm)")
    p.add_argument("--backend", default=backends.DEFAULT, choices=backends.names(),
                   help=f"where the trials run, listed above (default: {backends.DEFAULT})")
    p.add_argument("--cluster", default=None, metavar="NAME|FILE.yaml",
                   help=f"Slurm settings (with --backend slurm): harness/conf/cluster/NAME.yaml ({', '.join(backends.cluster_names())}) "
                   "or a file of yours (default: default)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (with --backend dask; default: a local cluster)")
    p.add_argument("--storage", default=None, help="an RDB URL, sqlite:///FILE or journal:///FILE (default: sqlite:///<studies>/<study>.db; "
                   "with --backend slurm journal:///<studies>/<study>.journal)")
    p.add_argument("--studies", default=None, help="folder of SQLite studies and their trial runs (default: <out>/studies)")
    p.add_argument("--study-name", default=None, help="default: <sweep>-<env>-<budget>")
    p.add_argument("--pruner", default=None, help="median | none (default: the space's; a grid is never pruned)")
    for option, name in range_options().items():
        p.add_argument(option, nargs=2, type=float, default=None, metavar=("LOW", "HIGH"), dest=_dest(option),
                       help=f"the {name} sweep only: its range (default: its space file's)")
    p.add_argument("--sampler-seed", type=int, default=None, help="seed of the TPE sampler (default 0; each worker launch draws from "
                   "(seed, worker, trials so far))")
    p.add_argument("--heartbeat", type=int, default=10, help="seconds between trial heartbeats (loky, Dask workers); a trial silent "
                   "for twice this, whose worker is not alive on this host, is retried")
    p.add_argument("--out", default=None, help="folder of the report sweep_<name>.md, figures/ and sweeps/<study>.csv (default: "
                   "results/<budget>, git-ignored; the committed results are reports/<budget>, written only when named here)")
    p.add_argument("--report-only", action="store_true", help="rewrite the report from the stored study, run nothing")
    p.add_argument("overrides", nargs="*", help="extra key=value overrides for every run (e.g. device=cuda)")
    return p.parse_intermixed_args(argv)


BOUNDS = {"trials": 10_000, "seeds": 1000, "workers": 1024, "heartbeat": 3600}  # far beyond any budget: a typo is refused at once


SET_BY_THE_SWEEP: dict[str, tuple[str, str | None]] = {  # keys every run gets from the sweep itself (a key ending in `.`: all below it)
    "seed": ("set per run by the sweep (use --seeds N)", None),
    "run_dir": ("set per run by the sweep, under --studies (use --studies DIR)", None),
    "budget": ("set by the sweep (use --budget NAME)", None),
    "budget.": ("part of the budget, which the sweep sets (use --budget NAME)", None),
    "env": ("set by the sweep (use --env NAME)", None),
    "env.": ("set by the sweep (use --env NAME)", None),
    "progress": ("set per run by the sweep (runs train without a progress bar)", "false"),
    "threads": ("set per run by the sweep (one torch thread per run; --workers sets how many run at once)", "1"),
}


def owned_keys(space: Space) -> dict[str, tuple[str, str | None]]:
    """Keys the sweep sets itself for every run: an override of one would silently replace the swept value (every grid
    point trained with N = 3, reported as N = 1, 2, ...) or what the report says the sweep holds fixed."""
    from harness.config import override_key

    owned = dict(SET_BY_THE_SWEEP)
    if space.grid is not None:
        what = "--trials picks how many of the grid's points"
    else:
        what = f"{space.range_option} LOW HIGH sets its range" if space.range_option else f"its range is in {space.source}"
    owned[space.key] = (f"swept by `sweeps {space.name}` ({what})", None)
    for o in space.base:
        owned.setdefault(override_key(o), (f"fixed by `sweeps {space.name}` ({space.title}: {o})", None))
    return owned


# --- the plan: every input checked, nothing touched ------------------------------------------------------------------
def chosen_space(args: argparse.Namespace) -> Space:
    """The sweep's space, with the range its option gave; a range option of another sweep is refused."""
    space = get_space(args.sweep)
    for option, owner in range_options().items():
        value = getattr(args, _dest(option), None)
        if value is not None and owner != space.name:
            raise ConfigError(f"{option}: only the {owner} sweep has a {get_space(owner).param} range")
        if value is not None:
            space = space.with_range(*value)
    return space


def budget_plan(budget: str):
    """The budget's `sweep` block: env, seeds, trials per sweep name, default_trials."""
    from harness import config as harness_config

    harness_config.check_budget(budget)
    plan = harness_config.load_yaml(harness_config.CONF_DIR / "budget" / f"{budget}.yaml").get("sweep")
    if plan is None:
        raise ConfigError(f"--budget={budget!r}: this budget has no `sweep` block")
    return plan


def check_options(args: argparse.Namespace) -> None:
    for key, high in BOUNDS.items():
        value = getattr(args, key)
        if value is not None and not 1 <= value <= high:
            raise ConfigError(f"--{key}={value}: allowed is a whole number from 1 to {high}")
    if args.pruner is not None and args.pruner not in PRUNERS:
        raise ConfigError(f"--pruner={args.pruner!r}: allowed are {', '.join(PRUNERS)}")
    if args.sampler_seed is not None and not (0 <= args.sampler_seed < 2**32):
        raise ConfigError(f"--sampler-seed={args.sampler_seed}: allowed is a whole number in [0, 2^32)")


def trial_count(args: argparse.Namespace, plan, space: Space) -> int:
    """--trials, else the budget's count for this sweep, else a grid's every point, else the budget's default_trials."""
    per_sweep = plan.get("trials") or {}
    trials = args.trials or per_sweep.get(space.name) or (len(space.grid) if space.grid is not None else plan.get("default_trials"))
    if trials is None:
        raise ConfigError(f"--trials: the {args.budget} budget gives no trial count for the {space.name} sweep (its sweep block has no "
                          f"trials.{space.name} and no default_trials); give --trials N")
    if space.grid is not None and int(trials) > len(space.grid):
        raise ConfigError(f"--trials={trials}: the {space.name} sweep is a grid of {len(space.grid)} points; allowed is 1..{len(space.grid)}")
    return int(trials)


def check_folders(args: argparse.Namespace) -> None:
    """--out and --studies (their defaults filled in): folders of this budget, whose runs' paths Hydra can read."""
    from harness import config as harness_config
    from harness import layout

    args.out = args.out or str(layout.default_out(args.budget))
    args.studies = args.studies or str(Path(args.out) / "studies")
    layout.check_out(Path(args.out), args.budget)
    layout.check_out(Path(args.studies), args.budget, "--studies")
    if harness_config.unreadable_override(f"run_dir={Path(args.studies) / 'x'}"):
        raise ConfigError(f"--studies={args.studies!r}: the runs' run_dir would hold a character Hydra's override grammar cannot read "
                          "(e.g. a non-ASCII letter); choose a path of ASCII letters, digits and - _ . /")


def check_space(space: Space) -> None:
    """The space's key, before anything is composed: not a key the sweep sets itself for every run (seed, env, ...), and
    not one its own base sets (the swept value would replace it in every run, and the report would say base fixes it)."""
    from harness.config import override_key

    key = space.key
    owner = SET_BY_THE_SWEEP.get(key) or next((why for k, why in SET_BY_THE_SWEEP.items() if k.endswith(".") and key.startswith(k)), None)
    if owner is not None:
        raise ConfigError(f"{space.source}: key: {key}: {owner[0]}, so it cannot be swept; allowed is a config key the sweep does not "
                          "set itself, e.g. algo.beta")
    fixed = [o for o in space.base if override_key(o) == key]
    if fixed:
        raise ConfigError(f"{space.source}: key: {key} is also set by base ({fixed[0]}): the swept value would replace it in every run; "
                          f"allowed is a key base does not set (remove {fixed[0]} from base)")


def swept_values(space: Space) -> list:
    """Every value the sweep can set, as far as they are known before sampling: its first values, and its grid's points
    or its range's ends."""
    drawn = list(space.grid) if space.grid is not None else [space.dist["low"], space.dist["high"]]
    return list(dict.fromkeys([*space.first, *drawn]))


def check_swept_values(space: Space, cfg) -> None:
    """The space's key is a value of the composed config (not a misspelt key, not a group), and every value it can take
    passes the config's checks; one line naming the space file."""
    from omegaconf import OmegaConf

    from harness import config as harness_config

    problem = harness_config.unknown_key_problem(cfg, space.key)
    if problem is not None:
        raise ConfigError(f"{space.source}: key: {problem}")
    for value in swept_values(space):
        trial = cfg.copy()
        OmegaConf.update(trial, space.key, value, merge=False)
        try:
            harness_config.validate(trial)
        except ConfigError as e:
            raise ConfigError(f"{space.source}: {space.key}={value!r}, a value of the sweep: {e}") from None


def check_outputs(out: Path, sweep: str, study_name: str) -> None:
    """The report's paths (its markdown, figure and CSV; `sweeps.report`) are free for it, before any study or run: a
    folder or file in the way is one line now, not after the sweep has trained."""
    from harness.report.writer import check_outputs as check_report
    from harness.report.writer import check_paths

    check_report(out, f"sweep_{sweep}")
    check_paths(out, [f"sweeps/{study_name}.csv", f"figures/sweep_{sweep}.png"])


def check_trial_config(args: argparse.Namespace, space: Space, env: str, trials: int, name: str) -> None:
    """Compose a trial's config (checks env and overrides), the swept key and its values against it, and that its runs fit:
    K workers' runs at once in this machine's memory, or each trial in one job (the backend's `check_trials`: a job's
    memory, and its time limit against the estimator's probe)."""
    from harness import backends
    from harness import config as harness_config

    backend = backends.get(args.backend)
    with harness_config.trials_run_elsewhere() if backend.runs_elsewhere else contextlib.nullcontext():  # a job's node checks its device
        _check_trial_config(args, space, env, trials, name, backend)


def _check_trial_config(args: argparse.Namespace, space: Space, env: str, trials: int, name: str, backend) -> None:
    from harness import config as harness_config
    from harness.envs import check_env_spaces

    cfg = harness_config.load([*space.base, f"env={env}", f"budget={args.budget}", *args.overrides])
    check_swept_values(space, cfg)
    if backend.reuses_workers:
        harness_config.check_memory(harness_config.to_container(cfg)["algo"], *check_env_spaces(cfg.env.id), cfg.device,
                                    copies=args.workers, option="--workers")
    elif not args.report_only:  # nothing is submitted to render a report
        backend.check_trials(job_specs(args, space, env, trials, name), args.workers, args.cluster)


def job_specs(args: argparse.Namespace, space: Space, env: str, trials: int, name: str) -> list:
    """The sweep's trials as the backend checks them (`harness.runner.TrialSpec`, seed 0): one per value it will train
    that can cost differently (a grid's first `trials` points; a range's ends), each with the run dir it would use."""
    from harness.runner import TrialSpec

    from .study import SweepSettings, run_dir_of, seed_config, value_key

    values = list(space.grid[:trials]) if space.grid is not None else [space.dist["low"], space.dist["high"]]
    settings = SweepSettings(sweep=space.name, budget=args.budget, env=env, trials=trials, seeds=1, storage="", study_name=name,
                             studies_dir=args.studies, overrides=tuple(args.overrides), space=space)
    specs = []
    for value in dict.fromkeys(values):
        key = value_key(space, value)
        config = seed_config(settings, [f"{space.key}={value!r}"], key, 0)
        specs.append(TrialSpec(str(run_dir_of(settings, key, 0)), f"sweep {space.name}", key, env, 0, config))
    return specs


def across_hosts(args: argparse.Namespace) -> bool:
    """Whether the trials may run on other hosts than this one: a cluster's jobs, or a Dask scheduler's workers."""
    from harness import backends

    backend = backends.get(args.backend)
    return backend.takes_cluster or (backend.takes_scheduler and args.scheduler is not None)


def check_backend(args: argparse.Namespace) -> None:
    """The storage fits the backend (`sweeps.storage.check_choice`: no SQLite across hosts, no journal for workers), then the
    backend's own refusals (its options, its library, a cluster file's keys and partition), all before any file."""
    from harness import backends

    from .storage import check_choice

    backend = backends.get(args.backend)
    hosts = across_hosts(args)
    if args.storage is None and hosts and backend.reuses_workers and not args.report_only:
        raise ConfigError(f"--backend={args.backend} --scheduler={args.scheduler!r}: its workers run on other machines, which need a "
                          "shared RDB storage; give --storage postgresql://user@host/db")
    check_choice(args.storage, args.backend, hosts, backend.reuses_workers, args.report_only)
    backend.check(args)
    args.overrides = [*args.overrides, *backend.trial_overrides(args)]  # slurm with GPUs: device=cuda (a device= of yours clashes)


def given_keys(args: argparse.Namespace) -> set[str]:
    """The settings the command set itself, not left to a default (--report-only renders the rest as stored)."""
    given = {k for k in ("env", "seeds", "pruner", "sampler_seed", "trials") if getattr(args, k) is not None}
    given |= {"overrides"} if args.overrides else set()
    given |= {"space"} if any(getattr(args, _dest(o), None) is not None for o in range_options()) else set()
    return given


def settings_from(args: argparse.Namespace):
    """Every input checked, nothing touched: the sweep's settings."""
    from harness.config import refuse_owned

    from .storage import default_url
    from .study import SweepSettings

    space = chosen_space(args)
    check_space(space)
    plan = budget_plan(args.budget)
    check_options(args)
    check_backend(args)
    refuse_owned(args.overrides, owned_keys(space))
    trials = trial_count(args, plan, space)
    check_folders(args)
    env = args.env or str(plan.env)
    name = args.study_name or f"{space.name}-{env}-{args.budget}"
    check_trial_config(args, space, env, trials, name)
    check_outputs(Path(args.out), space.name, name)
    return SweepSettings(sweep=space.name, budget=args.budget, env=env, trials=trials, seeds=args.seeds or int(plan.seeds),
                         storage=args.storage or default_url(Path(args.studies), name, across_hosts(args)), study_name=name,
                         studies_dir=args.studies, workers=args.workers, pruner=args.pruner or space.pruner,
                         sampler_seed=args.sampler_seed or 0, heartbeat=args.heartbeat, overrides=tuple(args.overrides), space=space,
                         backend=args.backend, cluster=args.cluster, scheduler=args.scheduler)


# --- run, record, report -----------------------------------------------------------------------------------------
def launch(settings):
    """Create or continue the study, and run it to the trial count on its backend (`harness.backends`): worker processes
    that run trial after trial (loky, Dask), or one job per trial (slurm, `study.run_as_jobs`); the study."""
    from joblib import Parallel, delayed

    from harness import backends

    from .study import prepare_study, run_as_jobs, wait_for_stale, worker

    study = prepare_study(settings)
    backend = backends.get(settings.backend)
    how = f"{settings.workers} job(s) at once on {backend.name}" if settings.jobs_per_trial else f"{settings.workers} worker(s)"
    if not settings.jobs_per_trial:
        wait_for_stale(study, settings)
    print(f"sweep {settings.sweep}: study {settings.study_name!r} at {settings.storage}; {settings.trials} trials x "
          f"{settings.seeds} seed(s) on {settings.env} ({settings.budget} budget), {how}", flush=True)
    if not settings.jobs_per_trial:
        with backend.context(settings.workers, settings.scheduler):  # the registry's loky or Dask; --workers at once
            Parallel()(delayed(worker)(settings, k, os.getpid()) for k in range(settings.workers))
        return study
    from harness.trials import sigterm_interrupts

    try:
        with sigterm_interrupts():  # SIGTERM, as Ctrl-C: the client stops following, the jobs run on
            lost = run_as_jobs(study, settings)
    except KeyboardInterrupt:
        raise _detached(settings) from None
    if lost:
        print(f"trial(s) {lost}: their jobs ended without a result (cancelled, or killed outside Python); they are not counted, "
              "and rerunning the same command queues their values again, resuming their runs", file=sys.stderr, flush=True)
    return study


def _detached(settings) -> KeyboardInterrupt:
    """Ctrl-C on a client of jobs: they run on and tell the study themselves; what to do next, in one line."""
    from harness import backends

    folder = Path(settings.studies_dir) / settings.study_name
    print(f"\ndetached: the sweep's jobs run on and tell the study their results; rerun the same command to re-attach and go on; "
          f"python -m harness cancel {folder} cancels them (job logs: {folder / 'slurm'})", file=sys.stderr, flush=True)
    return getattr(backends, "Detached", KeyboardInterrupt)("detached from the sweep's jobs")


def recorded_launch(settings, command: str, argv: list[str]):
    """Launch the study (`launch`), recorded in `<studies>/<study>.json` from its start to its end (`harness.history`'s
    form: command, argv, cwd, commit, host, pid, started, finished, status, wall time, and the trials finished by then)."""
    from harness import history, provenance
    from harness.status import FAILED, FINISHED, INTERRUPTED, host_name

    from .study import finished_count, record_path

    extra = {"argv": argv, "cwd": os.getcwd(), "commit": provenance.git_commit(), "host": host_name(), "storage": settings.storage,
             "sweep": settings.sweep, "budget": settings.budget, "trials_requested": settings.trials}
    sitting = history.Sitting(Path(settings.studies_dir), settings.study_name, command, settings.workers,
                              file=record_path(settings).name, extra=extra)
    status, study = FAILED, None
    try:
        study = launch(dataclasses.replace(settings, launched=(("command", command), ("sitting", sitting.id))))
        status = FINISHED
    except KeyboardInterrupt as e:  # a client of Slurm jobs detaches: they run on
        status = getattr(history, "DETACHED", INTERRUPTED) if type(e).__name__ == "Detached" else INTERRUPTED
        raise
    finally:
        done = finished_count(study, include_running=False) if study is not None else None
        sitting.close(status, {"trials_finished": done})
    return study


def run(args: argparse.Namespace) -> int:
    from harness import layout

    from .report import write_report
    from .storage import check_storage_reachable
    from .study import check_continuation, finished_count, open_study, stored_settings

    settings = settings_from(args)
    check_storage_reachable(settings.storage, must_exist=args.report_only)
    if not args.report_only:
        check_continuation(settings)  # a stored study of other settings: refused before any folder is stamped
    t0 = time.perf_counter()
    argv = list(getattr(args, "argv", sys.argv[1:]))
    command = "python -m sweeps " + shlex.join(argv)
    if args.report_only:  # a missing study is one line (study.open_study), none is created
        study = open_study(settings, create=False)
        settings = stored_settings(study, settings, given_keys(args))
    else:
        layout.claim_out(Path(args.out), settings.budget)
        layout.claim_out(Path(settings.studies_dir), settings.budget, "--studies")
        study = recorded_launch(settings, command, argv)
    run_info = {"device": "cpu", "jobs": settings.workers, "wall_time_s": time.perf_counter() - t0, "command": command}
    if args.report_only:  # nothing ran: the report says so instead of a wall time
        del run_info["wall_time_s"]
    path = write_report(study, settings, Path(args.out), run_info)
    failed = [t.number for t in study.get_trials(deepcopy=False) if t.state.name == "FAIL" and "error" in t.user_attrs]
    print(f"report written: {path}" + (f"; failed trials: {failed}" if failed else ""))
    short = settings.jobs_per_trial and not args.report_only and finished_count(study, include_running=False) < settings.trials
    return 1 if failed or short else 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = parse(argv)
        args.argv = argv
        return run(args)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # the interrupted trials checkpointed their seeds; the study keeps every finished trial
        if type(e).__name__ != "Detached":  # a client of jobs has said what runs on (`_detached`)
            print("\ninterrupted: finished trials are kept in the study and interrupted seeds checkpointed; rerun the same "
                  "command to continue", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
