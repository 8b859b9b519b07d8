"""`python -m sweeps --backend slurm`: one Optuna trial (its seeds inside) is one Slurm job, every job on the study's shared
storage (a journal file beside the study by default), a preempted or requeued job continuing the same trial.

The refusals and the job bookkeeping need no Slurm and always run (the bookkeeping on a stand-in backend that runs each
"job" in this process). The rest run against the real one-node Slurm of scripts/local_slurm.sh, only with
HARNESS_TEST_SLURM=1 (the project's own variable, as tests/test_slurm.py): then they must run, and fail instead of
skipping where Slurm cannot start or submitit is missing; without it they skip, saying so.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from algorithms.config import ConfigError
from harness import backends

from .conftest import submitit_or_skip

ROOT = Path(__file__).resolve().parent.parent
# Tiny nets and buffers (what is checked is the sweep's bookkeeping, not what a net learns); 1,000 Pendulum steps, a
# checkpoint at every 200-step episode, so that a job can be requeued after its first checkpoint and before its end.
TOTAL = 1000
SMALL = ("algo.hidden=[16,16]", "algo.buffer_size=1000", f"total_steps={TOTAL}", "eval_every=200", "checkpoint_every=200")
GRID = ("n", "--env", "pendulum", "--trials", "2", "--seeds", "1", *SMALL)  # the n grid's first two points: 1 and 2 heads
STUDY = "n-pendulum-smoke"


def _args(tmp: Path, *args: str) -> list[str]:
    return [*args, "--budget", "smoke", "--studies", str(tmp / "studies"), "--out", str(tmp / "out")]


def _main(tmp: Path, *args: str) -> int:
    from sweeps.__main__ import main

    return main(_args(tmp, *args))


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


# --- refusals, no Slurm needed ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, words", [
    (("--backend", "slurm", "--storage", "sqlite:///x.db"), ["--storage='sqlite:///x.db'", "SQLite is unsafe with --backend slurm",
                                                             "journal:///<studies>/<study>.journal", "RDB URL"]),
    (("--cluster", "default"), ["--cluster='default': only with --backend slurm"]),
    (("--storage", "journal:///x.journal"), ["a journal storage has no heartbeats", "--backend loky"]),
    (("--backend", "slurm", "--storage", "journal:x.journal"), ["a journal storage is written journal:///PATH"]),
    (("--backend", "dask", "--scheduler", "tcp://127.0.0.1:9"), ["its workers run on other machines", "RDB storage"]),
    (("--backend", "nosuch"), ["--backend: invalid choice: 'nosuch'", "'loky', 'dask', 'slurm'"]),
])
def test_a_storage_or_option_the_backend_cannot_take_is_one_line_before_any_file(tmp_path, capsys, args, words):
    assert _main(tmp_path, "beta", *args) == 2
    line = _one_error_line(capsys)
    assert all(w in line for w in words), line
    assert not list(tmp_path.iterdir()), "nothing is written before the refusal"


def test_a_bad_cluster_file_is_refused_by_the_backend_in_one_line_before_any_file(tmp_path, capsys):
    submitit_or_skip("the slurm backend's own check needs submitit (pip install -e '.[slurm]')")
    mine = tmp_path / "cfg" / "mine.yaml"
    mine.parent.mkdir()
    mine.write_text("time_limit_min: 0\n")
    assert _main(tmp_path, "beta", "--backend", "slurm", "--cluster", str(mine)) == 2
    line = _one_error_line(capsys)
    assert f"{mine}: time_limit_min=0: allowed is a whole number of minutes" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cfg"]


def test_slurm_defaults_to_a_journal_beside_the_study_and_loky_to_sqlite(tmp_path):
    submitit_or_skip("the slurm backend's own check needs submitit (pip install -e '.[slurm]')")
    from sweeps.__main__ import parse, settings_from

    studies, small = tmp_path / "studies", ("--env", "pendulum", *SMALL)  # small: the slurm check times a probe of each trial
    slurm = settings_from(parse(_args(tmp_path, "beta", *small, "--backend", "slurm")))
    assert slurm.storage == f"journal:///{studies / 'beta-pendulum-smoke.journal'}" and slurm.jobs_per_trial
    loky = settings_from(parse(_args(tmp_path, "beta", *small)))
    assert loky.storage == f"sqlite:///{studies / 'beta-pendulum-smoke.db'}" and not loky.jobs_per_trial
    assert not list(tmp_path.iterdir())


def test_a_gpu_cluster_gives_every_sweep_run_device_cuda_planned_on_a_cpu_host(tmp_path, monkeypatch, capsys):
    """gpus_per_node > 0: the sweep's runs get device=cuda, composed and checked here though this host has no GPU (the job's
    node checks its device); a device= of the user's clashes, in one line."""
    submitit_or_skip("the slurm backend's own check needs submitit (pip install -e '.[slurm]')")
    from harness import backends
    from sweeps.__main__ import main, parse, settings_from

    gpu = tmp_path / "gpu.yaml"
    gpu.write_text("gpus_per_node: 1\n")
    monkeypatch.setattr(backends.Slurm, "check_trials", lambda self, specs, jobs, cluster=None: None)  # no probe on a GPU here
    small = ("--env", "pendulum", *SMALL, "--backend", "slurm", "--cluster", str(gpu))
    settings = settings_from(parse(_args(tmp_path, "beta", *small)))
    assert "device=cuda" in settings.overrides
    assert main(_args(tmp_path, "beta", *small, "device=cpu")) == 2
    assert "device=cpu: set by --cluster (its gpus_per_node gives every trial device=cuda)" in _one_error_line(capsys)


def test_help_lists_the_backends_and_says_which_storage_and_what_a_preempted_job_does(capsys):
    from sweeps.__main__ import parse

    with pytest.raises(SystemExit):
        parse(["--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert " ".join(backends.help_text().split()) in out
    for words in ("--backend {loky,dask,slurm}", "each Optuna trial (its seeds inside) is one job",
                  "<studies>/<study>.journal", "SQLite's file locks are broken on many shared (NFS) filesystems",
                  "A preempted or requeued Slurm job continues the same Optuna trial"):
        assert words in out, words


# --- the job bookkeeping, on a stand-in backend (no Slurm) ---------------------------------------------------------
class InProcess(backends.Backend):
    """A backend whose every "job" runs here, at once: `outcome(item, lost)` says what the job does."""

    name, reuses_workers, owns_processes = "in_process", False, False

    def __init__(self, outcome):
        self.outcome, self.submitted = outcome, []

    def describe(self) -> str:
        return "in_process: a test's stand-in for a backend of one job per trial"

    def run(self, fn, items, jobs=1, scheduler=None, *, lost=None, key=None, busy=None, **kwargs):
        for item in items:
            self.submitted.append((item.number, key(item)))
            yield self.outcome(item, lost)


def _settings(tmp_path: Path, **kw):
    from sweeps.study import SweepSettings

    base = {"sweep": "n", "budget": "smoke", "env": "pendulum", "trials": 2, "seeds": 1, "study_name": "s",
            "storage": f"journal:///{tmp_path / 's.journal'}", "studies_dir": str(tmp_path), "backend": InProcess.name}
    return SweepSettings(**{**base, **kw})


def _told_complete(item, lost):
    """The job's part, as `run_job` does it: tell the study (here, objective = 10 x the number of heads)."""
    from sweeps.study import _frozen, _outcome, open_study

    study = open_study(item.settings, create=False)
    heads = _frozen(study, item.number).user_attrs["n_heads"]
    study.tell(item.number, 10.0 * heads)
    return _outcome(_frozen(study, item.number))


@pytest.fixture
def stand_in(monkeypatch):
    def install(outcome):
        backend = InProcess(outcome)
        monkeypatch.setitem(backends.BACKENDS, InProcess.name, backend)
        return backend
    return install


def _states(study) -> list[tuple[int, str, object]]:
    return [(t.number, t.state.name, t.user_attrs.get("n_heads")) for t in study.get_trials(deepcopy=False)]


def test_each_trial_is_one_job_whose_value_is_fixed_before_it_is_submitted(tmp_path, stand_in):
    from sweeps.study import SUBMITTED_ATTR, prepare_study, run_as_jobs

    seen = []

    def outcome(item, lost):
        from sweeps.study import _frozen, open_study

        frozen = _frozen(open_study(item.settings, create=False), item.number)
        seen.append((frozen.state.name, frozen.user_attrs.get("n_heads"), SUBMITTED_ATTR in frozen.user_attrs))
        return _told_complete(item, lost)

    backend = stand_in(outcome)
    settings = _settings(tmp_path)
    study = prepare_study(settings)
    assert run_as_jobs(study, settings, log=lambda line: None) == []
    assert backend.submitted == [(0, "trial0"), (1, "trial1")]  # one job per trial, each under its own stable key
    assert seen == [("RUNNING", 1, True), ("RUNNING", 2, True)]  # running, its value fixed, before its job starts
    assert _states(study) == [(0, "COMPLETE", 1), (1, "COMPLETE", 2)]


def test_a_trial_left_running_by_a_killed_client_is_submitted_again_under_its_own_number(tmp_path, stand_in):
    from sweeps.study import SUBMITTED_ATTR, prepare_study, run_as_jobs, this_worker

    backend = stand_in(_told_complete)
    settings = _settings(tmp_path)
    study = prepare_study(settings)
    left = study.ask()  # what a killed client leaves: asked, its value fixed, its job submitted, never told
    left.set_user_attr(SUBMITTED_ATTR, this_worker())
    settings.space.suggest(left)
    assert run_as_jobs(study, settings, log=lambda line: None) == []
    assert [n for n, _ in backend.submitted] == [left.number, 1]
    assert _states(study) == [(0, "COMPLETE", 1), (1, "COMPLETE", 2)]  # no second trial for the point it held


def test_a_job_lost_without_a_result_fails_its_trial_uncounted_and_the_next_launch_runs_its_value_again(tmp_path, stand_in):
    from sweeps.report import trials_frame
    from sweeps.study import finished_count, prepare_study, run_as_jobs

    backend = stand_in(lambda item, lost: lost(item, "Slurm job 7 ended CANCELLED without a result"))
    settings = _settings(tmp_path)
    study = prepare_study(settings)
    assert run_as_jobs(study, settings, log=lambda line: None) == [0]
    assert len(backend.submitted) == 1, "the slot submits no more once its job was lost (a cancel is honoured)"
    assert _states(study)[0] == (0, "FAIL", 1) and finished_count(study, include_running=False) == 0
    assert "its job was lost (Slurm job 7 ended CANCELLED" in trials_frame(study, settings).note[0]

    backend = stand_in(_told_complete)
    study = prepare_study(settings)  # the next launch
    assert run_as_jobs(study, settings, log=lambda line: None) == []
    done = sorted(heads for _, state, heads in _states(study) if state == "COMPLETE")
    assert done == [1, 2] and finished_count(study, include_running=False) == 2


def test_a_job_stopped_by_slurms_signal_leaves_its_trial_running_and_its_next_attempt_continues_it(tmp_path, monkeypatch):
    """What the requeued job relies on: SIGTERM or Requeued (a KeyboardInterrupt) inside the objective is not told, so the
    job run again with the same item finds the same trial running and finishes it; a job run after that returns the
    outcome it finds."""
    from harness.backends import Requeued
    from sweeps import study as study_module

    settings = _settings(tmp_path, backend="slurm")
    study = study_module.prepare_study(settings)
    trial = study.ask()
    settings.space.suggest(trial)
    calls = []

    def objective(t, s):
        calls.append(t.number)
        if len(calls) == 1:
            raise Requeued("USR2: the job was requeued (it was preempted)", preempted=True)
        return 42.0

    monkeypatch.setattr(study_module, "objective", objective)
    job = study_module.TrialJob(settings, trial.number)
    with pytest.raises(Requeued):
        study_module.run_job(job)
    assert _states(study)[0] == (0, "RUNNING", 1)
    assert study_module.run_job(job) == {"number": 0, "state": "COMPLETE", "value": 42.0, "note": None}
    assert study_module.run_job(job)["note"] == "told before this job ran" and calls == [0, 0]
    assert [t.state.name for t in study.get_trials()] == ["COMPLETE", "WAITING"]  # the grid's second point, untouched


def test_a_journal_that_is_not_one_is_refused_in_one_line(tmp_path):
    from sweeps.storage import check_storage_reachable

    bad = tmp_path / "x.journal"
    bad.write_text("not json\n")
    with pytest.raises(ConfigError) as e:
        check_storage_reachable(f"journal:///{bad}")
    assert "is not an Optuna journal" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(ConfigError) as e:
        check_storage_reachable(f"journal:///{tmp_path / 'none.journal'}", must_exist=True)
    assert "no study journal at" in str(e.value) and not (tmp_path / "none.journal").exists()


# --- a real Slurm --------------------------------------------------------------------------------------------------
# `slurm`, the fixture, is tests/conftest.py's: one local Slurm for this module and the other Slurm module.


def _cmd(tmp: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "sweeps", *_args(tmp, *args)]


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def _objectives(study) -> dict[int, float]:
    return {t.user_attrs["n_heads"]: t.value for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"}


def _load(url: str):
    import optuna

    from sweeps.storage import open_storage

    return optuna.load_study(study_name=STUDY, storage=open_storage(url, None))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The sweep's two trials trained here, uninterrupted, as a worker trains them (the sweep's own run configs): each
    run's evaluations.csv and each trial's objective (by the point's number of heads)."""
    from harness.rundir import read_evaluation_rows
    from harness.train import run_trial
    from sweeps.__main__ import parse, settings_from
    from sweeps.study import last_k_mean, seed_config, value_key

    tmp = tmp_path_factory.mktemp("uninterrupted")
    settings = settings_from(parse(_args(tmp, *GRID)))
    space, objectives, evaluations = settings.space, {}, {}
    for heads in space.grid[:2]:
        run_dir = run_trial(seed_config(settings, [f"{space.key}={heads!r}"], value_key(space, heads), 0), progress=False)
        objectives[heads] = last_k_mean(read_evaluation_rows(run_dir))
        evaluations[run_dir.parent.name] = (run_dir / "evaluations.csv").read_bytes()
    return {"objectives": objectives, "evaluations": evaluations}


def _wait(what: str, ok, timeout_s: float = 240.0, every_s: float = 0.2, proc=None):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = ok()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the sweep exited ({proc.returncode}) while waiting for {what}: {proc.stderr.read()[-2000:] if proc.stderr else ''}")
        time.sleep(every_s)
    pytest.fail(f"timed out after {timeout_s:g} s waiting for {what}")


def _progress(run_dir: Path) -> int:
    try:
        return int((run_dir / "progress").read_text())
    except (OSError, ValueError):
        return 0


def _job_state(job_id: str) -> str:
    out = subprocess.run(["scontrol", "show", "job", "-o", job_id], capture_output=True, text=True, timeout=30).stdout
    return next((w.split("=", 1)[1] for w in out.split() if w.startswith("JobState=")), "")


def _jobs(tmp: Path) -> dict[str, str]:
    """{trial key: its Slurm job id}, as the client recorded them (harness.backends' jobs.json)."""
    try:
        return {k: v["job_id"] for k, v in backends.read_jobs(tmp / "studies" / STUDY / "slurm").items()}
    except ConfigError:  # between its creation and its first whole write
        return {}


def _run_dirs(tmp: Path) -> dict[str, Path]:
    return {key: tmp / "studies" / STUDY / "runs" / f"n_heads_{n}" / "seed0" for key, n in (("trial0", 1), ("trial1", 2))}


def _mid_training(tmp: Path, proc, trials: int = 2) -> tuple[dict[str, str], dict[str, Path]]:
    """Once the trials' jobs are recorded and each run is past its first checkpoint: (their job ids, their run dirs)."""
    jobs = _wait("the trials' jobs", lambda: (j := _jobs(tmp)) and len(j) == trials and j, proc=proc)
    dirs = dict(list(_run_dirs(tmp).items())[:trials])
    for key, d in dirs.items():
        _wait(f"{key} past its first checkpoint", lambda d=d: (d / "checkpoint.pt").exists() and _progress(d) > 200, proc=proc)
        assert _progress(d) < TOTAL, f"{key} finished before it could be interrupted"
    return jobs, dirs


def _attempts(run_dir: Path) -> list[dict]:
    return json.loads((run_dir / "meta.json").read_text())["attempts"]


@pytest.mark.slow  # > 10 s: Slurm jobs that train
def test_a_partition_slurm_does_not_list_is_refused_in_one_line_before_any_file(slurm, tmp_path, capsys):
    mine = tmp_path / "cfg" / "mine.yaml"
    mine.parent.mkdir()
    mine.write_text("partition: nosuchpartition\n")
    assert _main(tmp_path, *GRID, "--backend", "slurm", "--cluster", str(mine)) == 2
    line = _one_error_line(capsys)
    assert "partition='nosuchpartition': not a partition of this cluster; allowed are" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cfg"]


@pytest.mark.slow  # > 10 s: Slurm jobs that train
def test_requeued_sweep_jobs_continue_their_trials_and_each_objective_is_the_uninterrupted_ones(slurm, reference, tmp_path):
    """Two trials, two jobs at once. Mid-training, trial 0's job gets USR2 (Slurm's signal before the time limit, or a
    preemption: submitit's Checkpointable requeue) and trial 1's a hard `scontrol requeue` (SIGTERM). Each requeued job
    continues its own Optuna trial: the study ends with exactly its two trials complete, none failed or retried, each
    objective and each run's evaluations.csv the uninterrupted loky sweep's, each run with two attempts in one job."""
    proc = subprocess.Popen(_cmd(tmp_path, *GRID, "--backend", "slurm", "--workers", "2"), cwd=tmp_path, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        jobs, dirs = _mid_training(tmp_path, proc)
        subprocess.run(["scancel", "--signal=USR2", jobs["trial0"]], check=True, capture_output=True, timeout=30)
        subprocess.run(["scontrol", "requeue", jobs["trial1"]], check=True, capture_output=True, timeout=30)
        for job_id in jobs.values():
            _wait(f"{job_id} requeued (pending)", lambda j=job_id: _job_state(j) == "PENDING", proc=proc)
            subprocess.run(["scontrol", "update", f"JobId={job_id}", "StartTime=now"], check=True, capture_output=True, timeout=30)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err[-3000:]
    study = _load(f"journal:///{tmp_path / 'studies' / (STUDY + '.journal')}")
    assert [t.state.name for t in study.get_trials()] == ["COMPLETE", "COMPLETE"], err[-3000:]
    assert _objectives(study) == reference["objectives"]
    for (key, run_dir), first in zip(dirs.items(), ("preempted", "interrupted")):
        assert (run_dir / "evaluations.csv").read_bytes() == reference["evaluations"][run_dir.parent.name], key
        attempts = _attempts(run_dir)
        assert [a["status"] for a in attempts] == [first, "finished"], attempts
        assert 200 <= attempts[1]["from_step"] <= attempts[0]["to_step"] < TOTAL, attempts  # resumed from its checkpoint
        assert {a["slurm_job_id"] for a in attempts} <= {jobs[key], f"{jobs[key]}_0"}, (attempts, jobs)  # one job, two attempts
    assert _jobs(tmp_path) == jobs  # no job submitted but the first two


class _Lines:
    """A child's stderr, read line by line from a thread (so that a test can wait for a line while the child runs on)."""

    def __init__(self, stream):
        import threading

        self.lines: list[str] = []
        self.thread = threading.Thread(target=lambda: self.lines.extend(iter(stream.readline, "")), daemon=True)
        self.thread.start()

    def has(self, words: str) -> bool:
        return any(words in line for line in list(self.lines))

    def text(self) -> str:
        self.thread.join(timeout=10)
        return "".join(self.lines)


@pytest.mark.slow  # > 10 s: Slurm jobs that train
def test_a_killed_client_rerun_reattaches_to_its_requeued_job_and_submits_nothing_twice(slurm, reference, tmp_path):
    """SIGKILL the client mid-training (one trial, to keep it short), then requeue its job (`scontrol requeue`: it waits
    in the queue). The same command again finds the trial running, re-attaches to that job instead of submitting one,
    and once the job runs again it continues the same trial: the study ends with its one trial, its objective the
    uninterrupted one's, its run with two attempts of the one job."""
    cmd = _cmd(tmp_path, *GRID, "--trials", "1", "--backend", "slurm")
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        jobs, dirs = _mid_training(tmp_path, proc, trials=1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    job_id = jobs["trial0"]
    subprocess.run(["scontrol", "requeue", job_id], check=True, capture_output=True, timeout=30)
    _wait(f"{job_id} requeued (pending)", lambda: _job_state(job_id) == "PENDING")
    rerun = subprocess.Popen(cmd, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err = _Lines(rerun.stderr)
    try:
        _wait("the rerun to re-attach", lambda: err.has("re-attached"), proc=rerun)
        subprocess.run(["scontrol", "update", f"JobId={job_id}", "StartTime=now"], check=True, capture_output=True, timeout=30)
        rerun.wait(timeout=300)
    finally:
        if rerun.poll() is None:
            rerun.kill()
    text = err.text()
    assert rerun.returncode == 0, text[-3000:]
    assert "left running by an earlier launch ([0])" in rerun.stdout.read() and "submitted" not in text, text[-3000:]
    study = _load(f"journal:///{tmp_path / 'studies' / (STUDY + '.journal')}")
    assert [t.state.name for t in study.get_trials()] == ["COMPLETE"], text[-3000:]
    assert _objectives(study) == {1: reference["objectives"][1]}
    assert _jobs(tmp_path) == jobs  # the one job, recorded once
    run_dir = dirs["trial0"]
    assert (run_dir / "evaluations.csv").read_bytes() == reference["evaluations"][run_dir.parent.name]
    attempts = _attempts(run_dir)
    assert [a["status"] for a in attempts] == ["interrupted", "finished"] and attempts[1]["from_step"] >= 200, attempts
