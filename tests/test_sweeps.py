"""Optuna sweeps end to end at the smoke budget: report, objective, SIGKILL and resume, two workers, bad input."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from tests.conftest import default_sigint

ROOT = Path(__file__).resolve().parent.parent


def sweep_cmd(tmp: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "sweeps", *args, "--budget", "smoke", "--studies", str(tmp / "studies"), "--out", str(tmp / "out")]


def run_sweep(tmp: Path, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(sweep_cmd(tmp, *args), cwd=tmp, env=env, capture_output=True, text=True, timeout=timeout)


def load(tmp: Path, name: str):
    import optuna

    return optuna.load_study(study_name=name, storage=f"sqlite:///{tmp / 'studies' / (name + '.db')}")


def states(study) -> list[str]:
    return [t.state.name for t in study.get_trials(deepcopy=False)]


def last5_from_csv(run_dir: str, cwd: Path) -> float:
    ev = pd.read_csv(cwd / run_dir / "evaluations.csv")
    return float(ev["mean_return"].tail(5).mean())


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_beta_sweep_writes_report_and_objective_matches_evaluations(tmp_path):
    res = run_sweep(tmp_path, "beta", "--seeds", "2")
    assert res.returncode == 0, res.stderr[-2000:]
    report = (tmp_path / "out" / "sweep_beta.md").read_text()
    assert (tmp_path / "out" / "figures" / "sweep_beta.png").stat().st_size > 1000
    study = load(tmp_path, "beta-hopper-smoke")
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert len(done) == 3
    assert done[0].user_attrs["beta"] == 0.0  # beta = 0 is enqueued first
    assert all(1e-9 <= t.params["beta"] <= 1e-2 for t in done[1:])
    for t in done:  # objective = mean over seeds of the mean of the last five evaluations, from the runs' own files
        dirs = t.user_attrs["run_dirs"]
        assert [Path(d).name for d in dirs] == ["seed0", "seed1"]
        expected = sum(last5_from_csv(d, tmp_path) for d in dirs) / len(dirs)
        assert t.value == pytest.approx(expected, rel=1e-12, abs=1e-9)
        assert f"| {t.number} | {t.user_attrs['beta']:g} | {t.value:.1f} |" in report
    best = max(done, key=lambda t: t.value)
    assert f"**{best.value:.1f}**" in report


def _wait_for_complete_and_running(db: Path, proc, timeout: float = 300) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the sweep exited early ({proc.returncode})")
        if db.exists():
            try:
                rows = [r[0] for r in sqlite3.connect(db, timeout=30).execute("SELECT state FROM trials ORDER BY number")]
            except sqlite3.OperationalError:
                rows = []
            if rows.count("COMPLETE") >= 1 and "RUNNING" in rows:
                time.sleep(2.0)  # inside the running trial's training
                return
        time.sleep(0.2)
    pytest.fail("the sweep never had a complete and a running trial")


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_sigkill_mid_study_then_rerun_keeps_completed_and_reaches_count(tmp_path):
    args = ("beta", "--trials", "3", "--heartbeat", "1")
    db = tmp_path / "studies" / "beta-hopper-smoke.db"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(sweep_cmd(tmp_path, *args), cwd=tmp_path, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for_complete_and_running(db, proc)  # kill once one trial is complete and the next is running
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    before = {t.number: t.value for t in load(tmp_path, "beta-hopper-smoke").trials if t.state.name == "COMPLETE"}
    assert len(before) >= 1 and "RUNNING" in states(load(tmp_path, "beta-hopper-smoke"))

    res = run_sweep(tmp_path, *args)
    assert res.returncode == 0, res.stderr[-2000:]
    study = load(tmp_path, "beta-hopper-smoke")
    done = {t.number: t for t in study.trials if t.state.name == "COMPLETE"}
    assert len(done) == 3  # the requested count, no more
    assert all(done[n].value == v for n, v in before.items())  # nothing completed was lost or recomputed
    betas = [t.user_attrs["beta"] for t in done.values()]
    assert len(set(betas)) == len(betas)  # none duplicated
    killed = [t for t in study.trials if t.state.name == "FAIL"]
    assert len(killed) == 1 and "RUNNING" not in states(study)
    retry = [t for t in done.values() if t.system_attrs.get("failed_trial") == killed[0].number]
    assert len(retry) == 1 and retry[0].user_attrs["beta"] == killed[0].user_attrs["beta"]  # re-run with its parameters


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_ctrl_c_stops_with_one_line_then_rerun_reaches_the_count(tmp_path):
    """Ctrl-C (SIGINT to the process group) mid-trial: exit 130 with one line and no traceback; the same command then
    completes the study to its count, keeping what had completed."""
    args = ("beta", "--trials", "3", "--heartbeat", "1")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(sweep_cmd(tmp_path, *args), cwd=tmp_path, env=env, start_new_session=True, preexec_fn=default_sigint,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_complete_and_running(tmp_path / "studies" / "beta-hopper-smoke.db", proc)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=120) == 130
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err = proc.stderr.read()
    assert "interrupted: finished trials are kept" in err and "Traceback" not in err, err[-2000:]
    before = {t.number: t.value for t in load(tmp_path, "beta-hopper-smoke").trials if t.state.name == "COMPLETE"}
    assert len(before) >= 1 and "RUNNING" not in states(load(tmp_path, "beta-hopper-smoke"))  # closed, not left running

    stopped = [t for t in load(tmp_path, "beta-hopper-smoke").trials if t.state.name == "FAIL"]
    assert len(stopped) == 1 and "error" not in stopped[0].user_attrs

    res = run_sweep(tmp_path, *args)
    assert res.returncode == 0, res.stderr[-2000:]
    study = load(tmp_path, "beta-hopper-smoke")
    done = {t.number: t for t in study.trials if t.state.name == "COMPLETE"}
    assert len(done) == 3 and all(done[n].value == v for n, v in before.items())
    betas = [t.user_attrs["beta"] for t in done.values()]
    assert len(set(betas)) == len(betas)
    retry = [t for t in done.values() if t.user_attrs.get("retry_of") == stopped[0].number]
    assert len(retry) == 1 and retry[0].user_attrs["beta"] == stopped[0].user_attrs["beta"]  # the stopped point, again


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_two_workers_share_one_storage(tmp_path):
    res = run_sweep(tmp_path, "n", "--trials", "3", "--workers", "2")
    assert res.returncode == 0, res.stderr[-2000:]
    study = load(tmp_path, "n-hopper-smoke")
    numbers = [t.number for t in study.trials]
    assert len(numbers) == len(set(numbers))
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert sorted(t.params["n_heads"] for t in done) == [1, 2, 5]  # the grid's first three points, each once
    assert len(done) == 3
    assert "| 5 |" in (tmp_path / "out" / "sweep_n.md").read_text().split("## All trials")[1]

    res = run_sweep(tmp_path, "n", "--trials", "2")  # fewer than done: nothing runs, nothing is lost
    assert res.returncode == 0, res.stderr[-2000:]
    assert sorted(t.params["n_heads"] for t in load(tmp_path, "n-hopper-smoke").trials if t.state.name == "COMPLETE") == [1, 2, 5]


@pytest.mark.parametrize("args, key", [
    (("beta", "--trials", "0"), "--trials=0"),
    (("gamma",), "sweep='gamma'"),
    (("beta", "--beta-range", "1e-2", "1e-9"), "--beta-range"),
    (("n", "--trials", "6"), "--trials=6"),
    (("beta", "--storage", "postgresql://nobody@127.0.0.1:9/none"), "--storage="),
    (("beta", "--storage", "sqlite:////proc/no/such/dir/x.db"), "--storage="),
    (("beta", "--env", "nosuchenv"), "env"),
])
def test_bad_input_one_line_exit_2_no_study(tmp_path, args, key):
    res = run_sweep(tmp_path, *args, timeout=120)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and key in lines[0], res.stderr
    assert not (tmp_path / "studies").exists() and not (tmp_path / "out").exists()


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_failing_trials_are_marked_failed_with_their_error_and_the_study_goes_on(tmp_path):
    res = run_sweep(tmp_path, "beta", "--trials", "2", "--env", "tests.faulty_envs:Raises-v0", "total_steps=200", "algo.hidden=[16,16]")
    assert res.returncode == 1, res.stderr[-2000:]  # failures make the exit code non-zero, after the study is done
    study = load(tmp_path, "beta-tests.faulty_envs:Raises-v0-smoke")
    assert states(study) == ["FAIL", "FAIL"]  # both requested trials ran; the first failure did not stop the study
    assert all("injected failure" in t.user_attrs["error"] for t in study.trials)
    report = (tmp_path / "out" / "sweep_beta.md").read_text()
    assert report.count("injected failure") == 2 and "No trial completed." in report
