"""The one place to find how to run things: `nox -l` lists the sessions.

Every session installs torch from TORCH_SPEC (default `torch==2.13.0`, the CPU build on this project's
machines); set TORCH_SPEC to bring another build, e.g. `TORCH_SPEC="torch==2.5.1" nox -s tests`.
"""

from __future__ import annotations

import os

import nox

nox.options.sessions = ["lint", "tests"]
nox.options.reuse_existing_virtualenvs = True
TORCH = os.environ.get("TORCH_SPEC", "torch==2.13.0")


def install(session: nox.Session, extras: str = "test") -> None:
    session.install(TORCH, "-e", f".[{extras}]")


@nox.session
def tests(session: nox.Session) -> None:
    """The test suite (the README's test command); posargs go to pytest, e.g. `nox -s tests -- -m 'not slow'`."""
    install(session)
    session.run("python", "-m", "pytest", "-q", *session.posargs)


@nox.session
def lint(session: nox.Session) -> None:
    """ruff over the whole tree."""
    session.install("ruff")
    session.run("ruff", "check", ".")


@nox.session
def train(session: nox.Session) -> None:
    """One trial: `nox -s train -- algo=multi_td3 env=ant budget=ci`."""
    install(session)
    session.run("python", "-m", "harness", "train", *session.posargs)


@nox.session
def reproduce(session: nox.Session) -> None:
    """The paper's figures and table: `nox -s reproduce -- all --budget reduced` (default: `all --budget ci`)."""
    install(session, "dask")
    session.run("python", "-m", "harness", "reproduce", *(session.posargs or ["all", "--budget", "ci"]))


def _sweep(session: nox.Session, name: str) -> None:
    install(session)
    args = list(session.posargs)
    if "--budget" not in args:
        args = ["--budget", "reduced", *args]
    session.run("python", "-m", "sweeps", name, *args)


@nox.session
def sweep_beta(session: nox.Session) -> None:
    """Optuna sweep of beta (Multi-TD3 N=5): posargs `--budget --env --trials --storage --workers ...` (default: reduced, Ant)."""
    _sweep(session, "beta")


@nox.session
def sweep_n(session: nox.Session) -> None:
    """Optuna grid over N in {1, 2, 5, 10, 20}: posargs `--budget --env --trials --storage --workers ...` (default: reduced, Ant)."""
    _sweep(session, "n")


@nox.session
def bench(session: nox.Session) -> None:
    """Speed table beside Stable-Baselines3 (`python -m harness bench`); posargs go to it, e.g. `-- --threads 2`."""
    install(session, "bench")
    session.run("python", "-m", "harness", "bench", *session.posargs)


@nox.session
def bench_slurm(session: nox.Session) -> None:
    """The Slurm backend's overhead per trial against loky at the smoke budget (scripts/bench_slurm.py; needs a Slurm:
    scripts/local_slurm.sh start)."""
    install(session, "slurm")
    session.run("python", "scripts/bench_slurm.py", *session.posargs)


@nox.session
def crosscheck(session: nox.Session) -> None:
    """stats.py against rliable 1.2.0 itself, in a venv of its own: `nox -s crosscheck -- [runs.csv ...] [--perturb iqm]`.

    The venv has rliable==1.2.0, pandas<3, arch==7.2.0, numpy, scipy; no torch and not this project (the script loads
    harness/report/stats.py by file path). Point estimates must agree within 1e-9, the 95% CIs (20000 samples each) within a
    Monte-Carlo tolerance stated in the script. posargs go to tests/crosscheck_rliable.py: CSV files (columns
    algorithm,task,run,score), --reps, --seed, --no-synthetic, --perturb NAME (a wrong definition: must exit non-zero).
    Several minutes on 2 cores (rliable bootstraps in a Python loop)."""
    # rliable 1.2.0 does not import with pandas 3, hence pandas<3 here (the project itself is on pandas 3).
    session.install("rliable==1.2.0", "pandas<3", "arch==7.2.0", "numpy", "scipy")
    session.run("python", "tests/crosscheck_rliable.py", *session.posargs)
