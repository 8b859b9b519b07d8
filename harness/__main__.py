"""Command line: `python -m harness train|reproduce|evaluate|profile|bench ...` (see `--help` of each)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from algorithms.config import ConfigError

from .cli import OneLineParser

TRAIN_HELP = """\
Train one trial. Arguments are Hydra overrides (key=value):
  algo=<{algos}>   env=<alias or Gymnasium id>   budget=<{budgets}>
  seed=<int>   run_dir=<path>   total_steps=  start_steps=  eval_every=  eval_episodes=
  device=<cpu|cuda|auto>   threads=<int>   and any key of the algorithm (harness/conf/algo/<name>.yaml), e.g. algo.batch_size=128
Env aliases: {envs} (harness/conf/env), or any registered Gymnasium id.
Example: python -m harness train algo={example} env=pendulum seed=0 budget=ci run_dir=runs/demo
Show the resolved config without training: python -m harness train --cfg ...
"""


def cmd_train(argv: list[str]) -> int:
    from . import config

    algos = config.group_options("algo")
    description = TRAIN_HELP.format(algos="|".join(algos), budgets="|".join(config.group_options("budget")), example=algos[0],
                                    envs=" ".join(e for e in config.group_options("env") if e != "gym"))
    parser = OneLineParser(prog="python -m harness train", description=description,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cfg", action="store_true", help="print the resolved config and exit")
    parser.add_argument("overrides", nargs="*", help="key=value overrides")
    args = parser.parse_args(argv)
    from omegaconf import OmegaConf

    cfg = config.load(args.overrides)
    if args.cfg:
        print(OmegaConf.to_yaml(cfg, resolve=True), end="")
        return 0
    from .train import TrialFailed, run_trial

    try:
        run_dir = run_trial(cfg, launched={"command": "python -m harness train " + shlex.join(argv)})  # no sitting: a train alone
    except TrialFailed as e:  # recorded in the run's meta.json; a traceback would add nothing
        print(f"error: trial failed: {e} (recorded in {cfg.run_dir or 'its run dir'}/meta.json)", file=sys.stderr)
        return 1
    print(f"run written to {run_dir}")
    return 0


REPRODUCE_HELP = """\
Regenerate a report of an experiment (harness/conf/experiment/<name>.yaml) as <out>/<output>.md with PNG figures.
Experiments (each yaml found by its name; `all` runs those marked in_all):
{experiments}
Trials run on a backend (--backend):
{backends}
Rerunning the same command skips finished trials and resumes unfinished ones from their last checkpoint.
Budgets: {budgets}.
"""


def reproduce_parser() -> OneLineParser:
    """`python -m harness reproduce`'s arguments (its --help lists the experiments, backends and budgets)."""
    from . import backends, config, experiment

    description = REPRODUCE_HELP.format(experiments="\n".join(experiment.help_lines()), backends=backends.help_text(),
                                        budgets=", ".join(config.group_options("budget")))
    parser = OneLineParser(prog="python -m harness reproduce", description=description,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("target", choices=experiment.targets(), help="an experiment (listed above), or all")
    parser.add_argument("--budget", default="ci", help=f"{' | '.join(config.group_options('budget'))} (default: ci)")
    parser.add_argument("--jobs", type=int, default=None, help="parallel trials (default: number of cores; not with --backend slurm, "
                        "where the cluster file's array_parallelism says)")
    parser.add_argument("--out", default=None, help="output folder for reports, figures and runs/ (default: results/<budget>, "
                        "git-ignored; the committed results are reports/<budget>, written only when named here)")
    parser.add_argument("--backend", default=backends.DEFAULT, choices=backends.names(),
                        help=f"where the trials run, listed above (default: {backends.DEFAULT})")
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address (with --backend dask; default: a local cluster)")
    parser.add_argument("--cluster", default=None, metavar="NAME|FILE.yaml",
                        help=f"Slurm settings (with --backend slurm): harness/conf/cluster/NAME.yaml ({', '.join(backends.cluster_names())}) "
                             "or a file of your own with its keys (default: default, Slurm's default partition)")
    parser.add_argument("--seeds", type=int, default=None, help="trials per variant (default: the budget's)")
    parser.add_argument("--only", action="append", default=None, metavar="PATTERN",
                        help="run only the trials whose id matches this glob (repeatable), e.g. 'fig2/halfcheetah/*' or 'fig3_n/*' "
                             "(a budget too big for one sitting, in parts); the report still covers every trial, missing ones listed")
    parser.add_argument("--dry-run", action="store_true", help="list the trials and an estimate of the wall time (with --backend slurm: "
                        "the cost plan: jobs, time limit, core-h, wall time at K jobs), run nothing")
    parser.add_argument("--report-only", action="store_true", help="rewrite the reports from the runs on disk, train nothing")
    parser.add_argument("overrides", nargs="*", help="extra key=value overrides for every trial (e.g. device=cuda)")
    return parser


def cmd_reproduce(argv: list[str]) -> int:
    args = reproduce_parser().parse_intermixed_args(argv)
    from .reproduce import reproduce

    return reproduce(args)


def cmd_profile(argv: list[str]) -> int:
    parser = OneLineParser(prog="python -m harness profile",
                                     description="Table 1 protocol for one configuration: ms per training iteration "
                                                 "(env step + update) and per greedy action, mean / std / median.")
    parser.add_argument("--iterations", type=int, default=10000, help="timed training iterations (paper: 10,000)")
    parser.add_argument("--actions", type=int, default=10000, help="timed greedy actions on random states (paper: 10,000)")
    parser.add_argument("overrides", nargs="*", help="key=value overrides, e.g. algo=<name> algo.batch_size=128 env=halfcheetah")
    args = parser.parse_intermixed_args(argv)
    for option, value in (("--iterations", args.iterations), ("--actions", args.actions)):
        if not 1 <= value <= 10_000_000:  # the paper's protocol is 10,000 of each
            raise ConfigError(f"{option}={value}: allowed is a whole number from 1 to 10000000")
    from . import config
    from .profile import profile_config

    cfg = config.to_container(config.load(args.overrides))
    res = profile_config(cfg, args.iterations, args.actions)
    t, i = res["training_ms"], res["inference_ms"]
    print(f"{cfg['algo']['name']} on {cfg['env']['id']} ({res['threads']} thread(s), {res['device']}): "
          f"training {t['mean']:.3f} +- {t['std']:.3f} ms/iter (median {t['median']:.3f}); "
          f"inference {i['mean']:.4f} +- {i['std']:.4f} ms/action (median {i['median']:.4f})")
    return 0


def cmd_bench(argv: list[str]) -> int:
    parser = OneLineParser(prog="python -m harness bench", description=(
        "Training-iteration and inference time of every algorithm, of Multi-TD3 and DBDDPG over N, in fp32 and bf16, "
        "beside Stable-Baselines3's TD3 and DDPG when it is installed (pip install -e '.[bench]'), and how far each "
        "case is from this machine's floor (its matmul FLOPs at the core's 256^3 matmul rate, its weight bytes at the measured read bandwidth). "
        "Prints the table and the goal ratios; writes <out>/bench.md, bench.json and figures/bench_scaling.png."))
    parser.add_argument("--env", default="halfcheetah", help="env alias or id (default: halfcheetah, HalfCheetahBulletEnv-v0)")
    parser.add_argument("--iterations", type=int, default=150, help="timed training iterations per block (default: 150)")
    parser.add_argument("--actions", type=int, default=1000, help="timed greedy actions per block (default: 1000)")
    parser.add_argument("--repeats", type=int, default=3, help="rounds; each measures every case once (one block, own process); "
                        "a case's figure is the median over rounds (default: 3)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: 1, as in every trial)")
    parser.add_argument("--n", default="1,2,5,10,20", help="N (and K) values of the scaling curves (default: 1,2,5,10,20)")
    parser.add_argument("--precision", default="fp32,bf16", help="fp32, bf16 or fp32,bf16 (default: both)")
    parser.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N (default: cpu)")
    parser.add_argument("--no-sb3", action="store_true", help="skip Stable-Baselines3 even when installed")
    parser.add_argument("--ops", type=int, default=0, metavar="K",
                        help="also print each case's K costliest operators per update and per action (torch.profiler, "
                             "after the timed blocks; default: 0, none)")
    parser.add_argument("--out", default="results/bench", help="folder of bench.md, bench.json, figures/ (default: results/bench, "
                        "git-ignored; the committed table is reports/bench)")
    parser.add_argument("overrides", nargs="*", help="extra key=value overrides for every case")
    args = parser.parse_intermixed_args(argv)
    from . import layout

    layout.check_out(Path(args.out), "bench")  # before minutes of timing
    from .bench import run_bench

    return run_bench(args)


def cmd_evaluate(argv: list[str]) -> int:
    from .evaluate import cli

    return cli(argv)


def cmd_cancel(argv: list[str]) -> int:
    from . import backends

    parser = OneLineParser(prog="python -m harness cancel",
                           description="Cancel the Slurm jobs of an output folder: every job recorded in <out>/slurm/jobs.json that "
                                       "Slurm still lists as pending or running, through submitit. Their trials end as "
                                       "interrupted; rerunning the same reproduce command resumes them from their checkpoints.")
    parser.add_argument("out", help="the output folder of a `reproduce --backend slurm` (its slurm/ holds the job record)")
    args = parser.parse_args(argv)
    folder = Path(args.out) / "slurm"
    if not (folder / backends.JOBS_FILE).is_file():
        raise ConfigError(f"{args.out}: no Slurm jobs recorded there ({folder / backends.JOBS_FILE} is missing); cancel takes the --out "
                          "of a reproduce --backend slurm")
    backends.get("slurm").check(argparse.Namespace(cluster=None, scheduler=None, jobs=None))  # submitit, and Slurm answering
    cancelled = backends.cancel(folder)
    print(f"cancelled {len(cancelled)} job(s)" + (f": {', '.join(cancelled)}" if cancelled else " (none was pending or running)"))
    return 0


COMMANDS = {"train": cmd_train, "reproduce": cmd_reproduce, "evaluate": cmd_evaluate, "profile": cmd_profile, "bench": cmd_bench,
            "cancel": cmd_cancel}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        print(__doc__.strip())
        print(f"commands: {', '.join(COMMANDS)}; `python -m harness <command> --help` for each")
        if argv and argv[0] not in ("-h", "--help"):
            print(f"error: unknown command {argv[0]!r}; known are {', '.join(COMMANDS)}", file=sys.stderr)
            return 2
        return 0
    try:
        return COMMANDS[argv[0]](argv[1:])
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # Ctrl-C or SIGTERM: each running trial has checkpointed and recorded itself as interrupted
        if type(e).__name__ == "Detached":  # a Slurm client: its jobs run on, and it has said how to re-attach and cancel
            return 130
        print("\ninterrupted: finished runs are kept and interrupted ones checkpointed; rerun the same command to resume",
              file=sys.stderr)
        return 143 if type(e).__name__ == "Terminated" else 130  # 128 + the signal, as a shell reports it


if __name__ == "__main__":
    sys.exit(main())
