"""`python -m sweeps beta|n`: an Optuna study of Multi-TD3's beta or N, resumable, on one or many workers."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

from algorithms.config import ConfigError
from harness.cli import OneLineParser

HELP = """\
Optuna sweeps of the paper's two new hyperparameters (objective: the Fig. 3 metric, the mean of the last
five evaluations, averaged over the budget's seeds; every trial uses the same seeds).

  beta  Multi-TD3 N=5, beta log-uniform over --beta-range (default 1e-9 1e-2); beta = 0 is tried first.
        TPE sampler (seeded), median pruner on the periodic evaluations (--pruner none to switch off).
  n     Multi-TD3, N over the grid {1, 2, 5, 10, 20}, each point once, no pruning.

Storage: SQLite at <studies>/<study>.db by default; --storage takes any RDB URL (postgresql://user@host/db)
for many workers on many machines. Rerunning the same command continues the study; trials of a killed
sweep are retried from their checkpoints. --workers K runs K processes on the same storage.

Examples:
  python -m sweeps beta --budget smoke
  python -m sweeps n --budget reduced --workers 2
  python -m sweeps beta --storage postgresql://me@db/sweeps --workers 4   # on each of several machines
  optuna-dashboard sqlite:///results/reduced/studies/beta-ant-reduced.db   # watch it
"""


def parse(argv: list[str]) -> argparse.Namespace:
    p = OneLineParser(prog="python -m sweeps", description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep", help="beta | n")
    p.add_argument("--budget", default="reduced", help="smoke | ci | reduced | evidence | paper (default: reduced)")
    p.add_argument("--env", default=None, help="env alias or id (default: the budget's sweep env, Ant)")
    p.add_argument("--trials", type=int, default=None, help="finished Optuna trials to reach (default: the budget's)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per trial (default: the budget's)")
    p.add_argument("--workers", type=int, default=1, help="worker processes on this machine (default: 1)")
    p.add_argument("--storage", default=None, help="RDB URL (default: sqlite:///<studies>/<study>.db)")
    p.add_argument("--studies", default=None, help="folder of SQLite studies and their trial runs (default: <out>/studies)")
    p.add_argument("--study-name", default=None, help="default: <sweep>-<env>-<budget>")
    p.add_argument("--pruner", default=None, help="median | none (default: median for beta, none for the n grid)")
    p.add_argument("--beta-range", nargs=2, type=float, default=None, metavar=("LOW", "HIGH"), help="beta sweep only (default: 1e-9 1e-2)")
    p.add_argument("--sampler-seed", type=int, default=0, help="seed of the TPE sampler (each worker launch draws from (seed, worker, trials so far))")
    p.add_argument("--heartbeat", type=int, default=10, help="seconds between trial heartbeats; a trial silent for twice this is retried")
    p.add_argument("--out", default=None, help="folder of the report sweep_<name>.md, figures/ and sweeps/<study>.csv (default: "
                   "results/<budget>, git-ignored; the committed results are reports/<budget>, written only when named here)")
    p.add_argument("--report-only", action="store_true", help="rewrite the report from the stored study, run nothing")
    p.add_argument("overrides", nargs="*", help="extra key=value overrides for every run (e.g. device=cuda)")
    return p.parse_intermixed_args(argv)


BOUNDS = {"trials": 10_000, "seeds": 1000, "workers": 1024, "heartbeat": 3600}  # far beyond any budget: a typo is refused at once


def owned_keys(space) -> dict[str, tuple[str, str | None]]:
    """Keys the sweep sets itself for every run: an override of one would silently replace the swept value (every grid
    point trained with N = 3, reported as N = 1, 2, ...) or what the report says the sweep holds fixed."""
    owned: dict[str, tuple[str, str | None]] = {
        "seed": ("set per run by the sweep (use --seeds N)", None),
        "run_dir": ("set per run by the sweep, under --studies (use --studies DIR)", None),
        "budget": ("set by the sweep (use --budget NAME)", None),
        "budget.": ("part of the budget, which the sweep sets (use --budget NAME)", None),
        "env": ("set by the sweep (use --env NAME)", None),
        "env.": ("set by the sweep (use --env NAME)", None),
        "progress": ("set per run by the sweep (runs train without a progress bar)", "false"),
        "threads": ("set per run by the sweep (one torch thread per run; --workers sets how many run at once)", "1"),
    }
    what = "--beta-range LOW HIGH sets its range" if space.name == "beta" else "--trials picks how many of the grid's points"
    owned[f"algo.{space.param}"] = (f"swept by `sweeps {space.name}` ({what})", None)
    from harness.config import override_key

    for o in space.base:
        owned.setdefault(override_key(o), (f"fixed by `sweeps {space.name}` ({space.title}: {o})", None))
    return owned


def settings_from(args: argparse.Namespace):
    """Every input checked, nothing touched: the sweep's settings."""
    from omegaconf import OmegaConf

    from harness import config as harness_config

    from .spaces import SPACES, get_space
    from .study import SweepSettings

    if args.sweep not in SPACES:
        raise ConfigError(f"sweep={args.sweep!r}: unknown sweep; known are {', '.join(SPACES)}")
    space = get_space(args.sweep, tuple(args.beta_range) if args.beta_range else None)
    harness_config.check_budget(args.budget)
    plan = OmegaConf.load(harness_config.CONF_DIR / "budget" / f"{args.budget}.yaml").get("sweep")
    if plan is None:
        raise ConfigError(f"--budget={args.budget!r}: this budget has no `sweep` block")
    for key, high in BOUNDS.items():
        value = getattr(args, key)
        if value is not None and not 1 <= value <= high:
            raise ConfigError(f"--{key}={value}: allowed is a whole number from 1 to {high}")
    harness_config.refuse_owned(args.overrides, owned_keys(space))
    trials = args.trials or int(plan.trials[args.sweep])
    if space.grid is not None and trials > len(space.grid):
        raise ConfigError(f"--trials={trials}: the {args.sweep} sweep is a grid of {len(space.grid)} points; allowed is 1..{len(space.grid)}")
    pruner = args.pruner or space.default_pruner
    if pruner not in ("median", "none"):
        raise ConfigError(f"--pruner={pruner!r}: allowed are median, none")
    if not (0 <= args.sampler_seed < 2**32):
        raise ConfigError(f"--sampler-seed={args.sampler_seed}: allowed is a whole number in [0, 2^32)")
    from harness import layout

    args.out = args.out or str(layout.default_out(args.budget))
    args.studies = args.studies or str(Path(args.out) / "studies")
    layout.check_out(Path(args.out), args.budget)
    layout.check_out(Path(args.studies), args.budget, "--studies")
    env = args.env or str(plan.env)
    if harness_config.unreadable_override(f"run_dir={Path(args.studies) / 'x'}"):
        raise ConfigError(f"--studies={args.studies!r}: the runs' run_dir would hold a character Hydra's override grammar cannot read "
                          "(e.g. a non-ASCII letter); choose a path of ASCII letters, digits and - _ . /")
    cfg = harness_config.load([*space.base, f"env={env}", f"budget={args.budget}", *args.overrides])  # checks env and overrides
    from harness.envs import check_env_spaces

    harness_config.check_memory(harness_config.to_container(cfg)["algo"], *check_env_spaces(cfg.env.id), cfg.device,
                                copies=args.workers, option="--workers")  # K workers train K runs at once
    name = args.study_name or f"{args.sweep}-{env}-{args.budget}"
    storage = args.storage or f"sqlite:///{Path(args.studies) / (name + '.db')}"
    return SweepSettings(sweep=args.sweep, budget=args.budget, env=env, trials=trials, seeds=args.seeds or int(plan.seeds),
                         storage=storage, study_name=name, studies_dir=args.studies, workers=args.workers, pruner=pruner,
                         sampler_seed=args.sampler_seed, heartbeat=args.heartbeat, beta_range=space.options.get("beta_range"),
                         overrides=tuple(args.overrides))


def run(args: argparse.Namespace) -> int:
    from .report import write_report
    from .study import check_storage_reachable, open_study, prepare_study, wait_for_stale, worker

    settings = settings_from(args)
    check_storage_reachable(settings.storage, must_exist=args.report_only)
    t0 = time.perf_counter()
    if args.report_only:
        study = open_study(settings, create=False)  # a missing study is one line (study.open_study), none is created
    else:
        from harness import layout

        layout.claim_out(Path(args.out), settings.budget)
        layout.claim_out(Path(settings.studies_dir), settings.budget, "--studies")
        study = prepare_study(settings)
        wait_for_stale(study, settings)
        print(f"sweep {settings.sweep}: study {settings.study_name!r} at {settings.storage}; {settings.trials} trials x "
              f"{settings.seeds} seed(s) on {settings.env} ({settings.budget} budget), {settings.workers} worker(s)", flush=True)
        from joblib import Parallel, delayed

        Parallel(n_jobs=settings.workers, backend="loky")(delayed(worker)(settings, k, os.getpid()) for k in range(settings.workers))
    run_info = {"device": "cpu", "jobs": settings.workers, "wall_time_s": time.perf_counter() - t0,
                "command": "python -m sweeps " + shlex.join(sys.argv[1:])}
    if args.report_only:  # nothing ran: the report says so instead of a wall time
        del run_info["wall_time_s"]
    path = write_report(study, settings, Path(args.out), run_info)
    failed = [t.number for t in study.get_trials(deepcopy=False) if t.state.name == "FAIL" and "error" in t.user_attrs]
    print(f"report written: {path}" + (f"; failed trials: {failed}" if failed else ""))
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    try:
        return run(parse(sys.argv[1:] if argv is None else argv))
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # the interrupted trials checkpointed their seeds; the study keeps every finished trial
        print("\ninterrupted: finished trials are kept in the study and interrupted seeds checkpointed; rerun the same "
              "command to continue", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
