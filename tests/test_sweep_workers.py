"""Many workers on one study: a queued trial is claimed by one worker only, even with the cores busy; a live trial is never
failed for a late heartbeat; a trial another worker failed as stale while it ran is closed in one line, never told twice,
never counted twice."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
from optuna.storages import fail_stale_trials

from sweeps.storage import WORKER_ATTR, make_storage, this_worker
from sweeps.study import TrialWriter, counted, finished_count, run_next_trial

ROOT = Path(__file__).resolve().parent.parent


def _study(tmp_path: Path, heartbeat: int = 1):
    url = f"sqlite:///{tmp_path / 's.db'}"
    storage = make_storage(url, heartbeat)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna.create_study(study_name="s", storage=storage, direction="maximize", load_if_exists=True), storage, url


def _age_heartbeats(tmp_path: Path) -> None:
    """Every heartbeat an hour old, as if the workers had been silent that long (the grace period is 2 s)."""
    with sqlite3.connect(tmp_path / "s.db") as db:
        db.execute("UPDATE trial_heartbeats SET heartbeat = datetime('now', '-1 hour')")


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _running_with_heartbeat(study, storage, worker: dict):
    trial = study.ask()
    trial.set_user_attr(WORKER_ATTR, worker)
    storage.record_heartbeat(storage.get_trial_id_from_study_id_trial_number(storage.get_study_id_from_name("s"), trial.number))
    return trial


def test_a_late_heartbeat_fails_a_trial_only_when_its_worker_is_not_seen_alive(tmp_path):
    study, storage, _ = _study(tmp_path)
    alive = _running_with_heartbeat(study, storage, this_worker())  # this process: alive, however late its heartbeat
    dead = _running_with_heartbeat(study, storage, {**this_worker(), "pid": _dead_pid()})
    remote = _running_with_heartbeat(study, storage, {**this_worker(), "host": "another-host"})  # judged by its heartbeat alone
    _age_heartbeats(tmp_path)
    fail_stale_trials(study)
    state = {t.number: t.state.name for t in study.get_trials()}
    assert state[alive.number] == "RUNNING"
    assert state[dead.number] == "FAIL" and state[remote.number] == "FAIL"
    retries = sorted(t.system_attrs["failed_trial"] for t in study.get_trials() if t.state.name == "WAITING")
    assert retries == sorted([dead.number, remote.number])  # queued again with their parameters, once each


def test_a_result_that_comes_after_its_trial_was_failed_as_stale_is_closed_in_one_line_and_counted_once(tmp_path):
    """A worker on another host was silent past the grace period while it computed: another worker failed its trial as
    stale and queued a retry. Its reports and its result are then closed without a traceback and not counted; the retry's
    result counts, once."""
    study, storage, _ = _study(tmp_path)
    lines: list[str] = []

    def slow_remote_objective(trial):
        trial.set_user_attr(WORKER_ATTR, {**this_worker(), "host": "another-host"})
        _age_heartbeats(tmp_path)
        fail_stale_trials(optuna.load_study(study_name="s", storage=make_storage(f"sqlite:///{tmp_path / 's.db'}", 1)))
        writer = TrialWriter(trial)
        assert writer.report(1.0, 1) is False and writer.lost  # noticed, not raised: training goes on, nothing is pruned
        writer.attr("seed_values", [1.0])
        return 42.0

    assert run_next_trial(study, storage, slow_remote_objective, heartbeat=3600, log=lines.append) == "FAIL"
    assert len(lines) == 1 and "failed it as stale while it ran" in lines[0] and "not counted" in lines[0], lines
    first = study.get_trials()[0]
    assert first.state.name == "FAIL" and "error" not in first.user_attrs and "seed_values" not in first.user_attrs
    assert finished_count(study, include_running=True) == 0

    assert run_next_trial(study, storage, lambda t: 42.0, heartbeat=3600, log=lines.append) == "COMPLETE"  # the retry
    retry = study.get_trials()[1]
    assert retry.system_attrs["failed_trial"] == first.number and retry.value == 42.0
    assert [t.number for t in study.get_trials() if counted(t)] == [retry.number] and len(lines) == 1


def test_a_failing_objective_is_one_line_and_a_counted_failure(tmp_path):
    study, storage, _ = _study(tmp_path)
    lines: list[str] = []

    def broken(trial):
        trial.set_user_attr("error", "RuntimeError: injected")
        raise RuntimeError("injected\nsecond line")

    assert run_next_trial(study, storage, broken, heartbeat=3600, log=lines.append) == "FAIL"
    assert lines == ["trial #0 failed: RuntimeError: injected"]
    assert finished_count(study, include_running=False) == 1


CLAIM = """
import sys, optuna
from sweeps.storage import make_storage
optuna.logging.set_verbosity(optuna.logging.ERROR)
study = optuna.load_study(study_name="s", storage=make_storage(sys.argv[1], 10))
print(" ".join(str(study.ask().number) for _ in range(int(sys.argv[2]))))
"""


@pytest.fixture
def busy_cores():
    """One CPU-bound process per core for the test's duration, so that the workers under test are descheduled between
    their reads and writes, as on a machine busy with other jobs."""
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count() or 2)]
    yield
    for p in burners:
        p.kill()
        p.wait()


@pytest.mark.slow  # > 10 s: two processes claim 100 trials on busy cores
def test_two_workers_never_claim_the_same_queued_trial_with_the_cores_busy(tmp_path, busy_cores):
    study, _, url = _study(tmp_path)
    for i in range(100):
        study.enqueue_trial({"x": float(i)}, skip_if_exists=False)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([sys.executable, "-c", CLAIM, url, "50"], env=env, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    claimed = [set(map(int, p.communicate(timeout=300)[0].split())) for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert not claimed[0] & claimed[1], f"both workers ran trials {sorted(claimed[0] & claimed[1])}"
    assert claimed[0] | claimed[1] == set(range(100))  # every queued trial claimed once, none created beside them
