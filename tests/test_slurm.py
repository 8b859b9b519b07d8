"""`--backend slurm` (harness/backends.py) against a real one-node Slurm that scripts/local_slurm.sh starts on this machine.

The cluster file's checks need no Slurm and always run. The rest start a real Slurm (as root: apt-get install slurm-wlm
munge, /etc/slurm/slurm.conf written, three daemons), so they run only with HARNESS_TEST_SLURM=1 (the project's own
variable, not the generic CI, which many users' machines set) and then must run: they fail instead of skipping where
the script cannot start Slurm (not root, no apt-get, a slurm.conf of another cluster) or submitit is not installed.
Without it they skip, saying so. A Slurm that the suite started is left running (`scripts/local_slurm.sh stop`): the two Slurm modules share it.
Measured on 2 shared cores under load: the whole module in about 2 minutes (the apt install, the first time, adds one).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from harness import backends
from harness import config as harness_config
from harness.config import ConfigError
from harness.runner import TrialSpec, _run_one
from tests.conftest import submitit_or_skip

REPO = Path(__file__).resolve().parent.parent
SMALL = ["algo.hidden=[32,32]", "algo.buffer_size=5000", "progress=false", "eval_episodes=1"]


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _one_line(e: pytest.ExceptionInfo) -> str:
    message = str(e.value)
    assert "\n" not in message, message
    return message


# --- the cluster file, no Slurm needed -------------------------------------------------------------------------------
def test_the_shipped_default_names_no_partition_and_passes_its_own_checks():
    cluster = backends.load_cluster(None, partitions=lambda: pytest.fail("default.yaml names no partition: sinfo is not asked"))
    assert cluster.partition is None and cluster.source.endswith("conf/cluster/default.yaml")
    params = cluster.executor_parameters()
    assert "partition" not in params and "gpus_per_node" not in params and params["time"] == cluster.time_limit_min


@pytest.mark.parametrize("text,words", [
    ("partitoin: debug\n", ["partitoin", "not a cluster key", "allowed are partition, account"]),
    ("time_limit_min: 0\n", ["time_limit_min=0", "allowed is a whole number of minutes"]),
    ("mem_gb: -1\n", ["mem_gb=-1", "allowed is a number of GB above 0"]),
    ("cpus_per_task: true\n", ["cpus_per_task=True", "allowed is a whole number"]),
    ("setup: module load python\n", ["setup='module load python'", "allowed is a list of shell lines"]),
    ("partition: two words\n", ["partition='two words'", "allowed is null"]),
    ("time_limit_min: 1\nsignal_delay_s: 60\n", ["signal_delay_s=60", "below time_limit_min (1 min = 60 s)"]),
    ("- a list\n", ["holds a list, not a mapping"]),
    ("sbatch: {time: 5}\n", ["sbatch.time: set by time_limit_min", "allowed under sbatch are the options"]),
    ("sbatch: {cpus_per_task: 2}\n", ["sbatch.cpus_per_task: set by cpus_per_task"]),
    ("sbatch: {output: x.log}\n", ["sbatch.output: set by submitit"]),
    ("sbatch: {hold: false}\n", ["sbatch={'hold': False}", "allowed is a mapping of further sbatch options"]),
    ("sbatch: {exclude: [node3]}\n", ["sbatch={'exclude': ['node3']}", "true for a bare flag"]),
    ("sbatch: [hold]\n", ["sbatch=['hold']", "allowed is a mapping"]),
    ("sbatch: {nice: .inf}\n", ["sbatch={'nice': inf}", "allowed is a mapping"]),
])
def test_a_bad_cluster_file_is_one_line_naming_key_value_and_what_is_allowed(tmp_path, text, words):
    path = _write(tmp_path / "mine.yaml", text)
    with pytest.raises(ConfigError) as e:
        backends.load_cluster(str(path), partitions=lambda: ["debug"])
    message = _one_line(e)
    assert str(path) in message and all(w in message for w in words), message


def test_sbatch_options_reach_the_job_script_as_submitit_writes_it(tmp_path):
    _make_sbatch_string = submitit_or_skip().slurm.slurm._make_sbatch_string
    path = _write(tmp_path / "mine.yaml", "sbatch: {exclude: 'node[3-4]', mail-type: END, hold: true, nice: 10}\n")
    cluster = backends.load_cluster(str(path))
    script = _make_sbatch_string(command="true", folder=str(tmp_path), **cluster.executor_parameters())
    for line in ("#SBATCH --exclude='node[3-4]'", "#SBATCH --mail-type=END", "#SBATCH --hold", "#SBATCH --nice=10"):
        assert line + "\n" in script, script
    assert "additional_parameters" not in backends.load_cluster(None).executor_parameters()  # none asked: none passed


def test_a_cluster_name_that_is_not_shipped_names_the_shipped_ones():
    with pytest.raises(ConfigError) as e:
        backends.load_cluster("nosuch")
    assert "--cluster='nosuch'" in _one_line(e) and "default" in str(e.value)


def test_options_of_another_backend_are_refused_in_one_line():
    with pytest.raises(ConfigError) as e:
        backends.get("loky").check(SimpleNamespace(scheduler=None, cluster="default", jobs=None))
    assert _one_line(e).startswith("--cluster='default': only with --backend slurm")
    with pytest.raises(ConfigError) as e:
        backends.get("slurm").check(SimpleNamespace(scheduler="tcp://h:8786", cluster=None, jobs=None))
    assert _one_line(e).startswith("--scheduler='tcp://h:8786': only with --backend dask")
    with pytest.raises(ConfigError) as e:
        backends.get("nosuch")
    assert _one_line(e) == "--backend='nosuch': allowed are loky, dask, slurm"
    assert [b.reuses_workers for b in backends.BACKENDS.values()] == [True, True, False]


def test_a_broken_job_record_is_one_line_naming_it_and_the_way_out(tmp_path):
    folder = tmp_path / "slurm"
    folder.mkdir()
    assert backends.read_jobs(folder) == {}
    for text, words in (('{"fig2/a": {"job_id": "12_0"', "not valid JSON"), ('["12_0"]', "not a job record"),
                        ('{"fig2/a": {"job": 12}}', "not a job record")):
        (folder / "jobs.json").write_text(text)
        with pytest.raises(ConfigError) as e:
            backends.read_jobs(folder)
        assert str(folder / "jobs.json") in _one_line(e) and words in str(e.value) and "move it aside" in str(e.value)
    (folder / "jobs.json").write_text('{"fig2/a": {"job_id": "12_0", "submitted": "2026-12-23T20:00:00Z"}}')
    assert backends.read_jobs(folder) == {"fig2/a": {"job_id": "12_0", "submitted": "2026-12-23T20:00:00Z"}}


# --- a real Slurm ----------------------------------------------------------------------------------------------------
# `slurm`, the fixture, is tests/conftest.py's: one local Slurm for this module and the other Slurm module.


TOTAL = 1000  # steps of the test trial: Pendulum's episodes are 200 steps, a checkpoint at each episode's end


def _spec(root: Path, name: str, total_steps: int = TOTAL) -> TrialSpec:
    cfg = harness_config.load(["algo=td3", "env=pendulum", f"total_steps={total_steps}", "start_steps=100", "eval_every=200",
                               "checkpoint_every=200", "log_every=50", f"run_dir={root / name}", *SMALL])
    return TrialSpec(name, "test", name, "pendulum", 0, harness_config.to_container(cfg))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The trial run in this process, uninterrupted: what every Slurm run of it must equal byte for byte."""
    from harness.train import run_trial

    spec = _spec(tmp_path_factory.mktemp("reference"), "in_process")
    t0 = time.perf_counter()
    run_trial(spec.config, progress=False)
    return SimpleNamespace(evaluations=(spec.run_dir / "evaluations.csv").read_bytes(), seconds=time.perf_counter() - t0)


def _queue_ids() -> set[str]:
    out = subprocess.run(["squeue", "-h", "-r", "--states=all", "-o", "%i"], capture_output=True, text=True, timeout=30).stdout
    return set(out.split())


@pytest.mark.slow  # > 10 s: starts Slurm (installing it the first time) or trains
def test_a_partition_slurm_does_not_list_is_refused_in_one_line_before_any_file(slurm, tmp_path):
    mine = _write(tmp_path / "mine.yaml", "partition: nosuchpartition\n")
    args = SimpleNamespace(backend="slurm", scheduler=None, cluster=str(mine), jobs=None)
    before_files, before_jobs = sorted(tmp_path.rglob("*")), _queue_ids()
    with pytest.raises(ConfigError) as e:
        backends.get("slurm").check(args)
    message = _one_line(e)
    listed = backends.sinfo_partitions()
    assert listed and f"partition='nosuchpartition': not a partition of this cluster; allowed are {', '.join(listed)}" in message
    folder = tmp_path / "jobs"
    with pytest.raises(ConfigError):  # run() itself checks again: nothing is submitted, no folder made
        next(backends.get("slurm").run(_run_one, [_spec(tmp_path, "t")], cluster=str(mine), folder=folder))
    assert sorted(tmp_path.rglob("*")) == before_files and not folder.exists() and _queue_ids() == before_jobs


@pytest.mark.slow  # > 10 s: starts Slurm (installing it the first time) or trains
def test_a_trial_through_slurm_equals_the_same_trial_in_process(slurm, reference, tmp_path, capsys):
    spec = _spec(tmp_path, "through_slurm")
    t0 = time.perf_counter()
    rows = list(backends.get("slurm").run(_run_one, [spec], folder=tmp_path / "jobs", lost=backends.lost_row))
    wall = time.perf_counter() - t0
    assert [r["status"] for r in rows] == ["finished"], rows
    assert (spec.run_dir / "evaluations.csv").read_bytes() == reference.evaluations
    meta = json.loads((spec.run_dir / "meta.json").read_text())
    assert len(meta["attempts"]) == 1 and meta["pid"] != os.getpid()  # trained by the job's process, not this one
    err = capsys.readouterr().err
    assert "submitted 1 trial(s) as job array" in err and "0 pending, 0 running, 1 done" in err
    assert "accounting storage is disabled" not in err  # submitit's sacct poll is never made
    print(f"in process {reference.seconds:.1f} s, through slurm {wall:.1f} s (submit to result)")


def _wait(what: str, ok, timeout_s: float = 240.0, every_s: float = 0.2):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = ok()
        if value:
            return value
        time.sleep(every_s)
    pytest.fail(f"timed out after {timeout_s:g} s waiting for {what}")


def _job_state(job_id: str) -> str:
    out = subprocess.run(["scontrol", "show", "job", "-o", job_id], capture_output=True, text=True, timeout=30).stdout
    return next((w.split("=", 1)[1] for w in out.split() if w.startswith("JobState=")), "")


def _progress(run_dir: Path) -> int:
    try:
        return int((run_dir / "progress").read_text())
    except (OSError, ValueError):
        return 0


def _requeue_mid_training(jobs: dict[str, tuple[Path, list[str]]]) -> None:
    """Once each trial has written its first checkpoint, end its job with its Slurm command, wait for each requeued job
    to pend, and lift its BeginTime delay (`scontrol requeue` holds a requeued job back for a while)."""
    for job_id, (run_dir, _) in jobs.items():
        _wait(f"{job_id} past its first checkpoint", lambda d=run_dir: (d / "checkpoint.pt").exists() and _progress(d) > 200)
    for job_id, (run_dir, how) in jobs.items():
        assert _progress(run_dir) < TOTAL, f"{job_id} finished before it could be requeued"
        subprocess.run([*how, job_id], check=True, capture_output=True, timeout=30)
    for job_id in jobs:
        _wait(f"{job_id} requeued (pending)", lambda j=job_id: _job_state(j) == "PENDING")
        subprocess.run(["scontrol", "update", f"JobId={job_id}", "StartTime=now"], check=True, capture_output=True, timeout=30)


@pytest.mark.slow  # > 10 s: starts Slurm (installing it the first time) or trains
def test_a_trial_requeued_mid_training_finishes_byte_identical_with_two_attempts(slurm, reference, tmp_path):
    """Task 0 gets USR2, as Slurm sends it signal_delay_s before the time limit (submitit's Checkpointable requeue); task 1
    a hard `scontrol requeue` (SIGTERM, as on a preemption). Each resumes from its checkpoint in a second attempt."""
    specs = [_spec(tmp_path, "usr2"), _spec(tmp_path, "scontrol_requeue")]
    folder, rows, errors = tmp_path / "jobs", [], []

    def client():
        try:
            rows.extend(backends.get("slurm").run(_run_one, specs, folder=folder, lost=backends.lost_row))
        except BaseException as e:  # noqa: BLE001 (reported by the test below)
            errors.append(e)

    thread = threading.Thread(target=client, daemon=True)
    thread.start()
    array = _wait("the array's submission", lambda: next((p.name.split("_")[0] for p in folder.glob("*_submission.sh")), None)
                  if folder.is_dir() else None)
    _requeue_mid_training({f"{array}_0": (specs[0].run_dir, ["scancel", "--signal=USR2"]),
                           f"{array}_1": (specs[1].run_dir, ["scontrol", "requeue"])})
    thread.join(timeout=300)
    assert not thread.is_alive(), "the client did not see both trials finish"
    assert not errors, errors
    assert sorted(r["status"] for r in rows) == ["finished", "finished"], rows
    for spec, task, first in ((specs[0], f"{array}_0", "preempted"), (specs[1], f"{array}_1", "interrupted")):
        assert (spec.run_dir / "evaluations.csv").read_bytes() == reference.evaluations, spec.trial_id
        attempts = json.loads((spec.run_dir / "meta.json").read_text())["attempts"]
        assert len(attempts) == 2, attempts
        # USR2 minutes before a 480-min limit is a preemption by submitit's rule; scontrol requeue's SIGTERM says nothing more
        assert attempts[0]["status"] == first and attempts[1]["status"] == "finished", attempts
        assert 200 <= attempts[1]["from_step"] <= attempts[0]["to_step"] < TOTAL, attempts  # resumed from a checkpoint, not step 0
        for a in attempts:  # each job's process recorded itself: its host, pid, Slurm job id and command
            assert a["slurm_job_id"] == task and a["host"] and a["pid"] != os.getpid() and "submitit" in a["command"], a
        assert attempts[0]["pid"] != attempts[1]["pid"] or attempts[0]["started"] != attempts[1]["started"], attempts


@pytest.mark.slow  # > 10 s: starts Slurm (installing it the first time) or trains
def test_the_registrys_loky_runs_a_trial_as_runner_does_today(reference, tmp_path):
    """loky through the registry, --jobs 1 (each trial in a fresh process): the reference's bytes (no Slurm needed)."""
    spec = _spec(tmp_path, "loky")
    rows = list(backends.get("loky").run(_run_one, [spec], jobs=1))
    assert [r["status"] for r in rows] == ["finished"] and rows[0]["trained"], rows
    assert (spec.run_dir / "evaluations.csv").read_bytes() == reference.evaluations


@pytest.mark.slow  # > 10 s: trains fig2's smoke trials twice
def test_smoke_fig2_through_slurm_equals_loky(slurm, tmp_path):
    """`reproduce fig2 --budget smoke --backend slurm`: every trial one array task, each run's evaluations.csv the bytes
    that loky's gives; the report is written, and the jobs' files lie under <out>/slurm. Two of fig2's four trials (TD3,
    and Multi-TD3 with its heads): an array of two tasks is an array; the other two would each add a job's start and a
    trial, twice."""
    from harness.__main__ import main

    small = ["algo.hidden=[32,32]", "algo.buffer_size=5000", "eval_episodes=1", "--only", "fig2/hopper/td3/*", "--only", "fig2/hopper/multi_td3_n_10/*"]
    runs = {}
    for backend, extra in (("loky", ["--jobs", "2"]), ("slurm", [])):
        out = tmp_path / backend
        assert main(["reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--backend", backend, *extra, *small]) == 0
        runs[backend] = {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted((out / "runs").rglob("evaluations.csv"))}
        assert (out / "fig2.md").is_file()
    assert len(runs["slurm"]) == 2 and runs["slurm"] == runs["loky"]
    assert sorted((tmp_path / "slurm" / "slurm").glob("*_submission.sh")), "the jobs' files are under <out>/slurm"


def _client(out: Path, *extra: str) -> subprocess.Popen:
    """`reproduce fig2 --backend slurm` on one smoke trial, as a user types it, in its own process group."""
    from tests.conftest import clean_env, default_sigint

    cmd = [sys.executable, "-m", "harness", "reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--backend", "slurm",
           "--only", "fig2/hopper/td3/seed0", "algo.hidden=[32,32]", "algo.buffer_size=5000", "eval_episodes=1", *extra]
    # default_sigint: Ctrl-C as a terminal sends it, also when the suite runs in the background
    proc = subprocess.Popen(cmd, cwd=REPO, env=clean_env(PYTHONUNBUFFERED="1"), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True, preexec_fn=default_sigint)
    _CLIENTS.append(proc)
    return proc


_CLIENTS: list[subprocess.Popen] = []  # every client started, for `held` to kill what a failed test left running


def _read_until(proc: subprocess.Popen, words: str, seen: list[str], timeout_s: float = 180.0) -> None:
    """Read the client's output line by line (into `seen`) until a line holds `words`."""
    result: list[bool] = []

    def reader():
        for line in proc.stdout:
            seen.append(line)
            if words in line:
                result.append(True)
                return

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    thread.join(timeout_s)
    assert result, f"no line with {words!r} within {timeout_s:g} s; the client said:\n{''.join(seen)}"


@pytest.fixture
def held(tmp_path):
    """`--cluster` of a file whose jobs are submitted held (`sbatch --hold`, through the `sbatch` key) until `scontrol
    release`. A `scontrol hold` after the submission came too late once: the idle local Slurm had started the trial, and
    it had finished before the next client looked (a quiet run, seed 1795723865). On the way out, failed or not, every
    client still running is killed and every job recorded under tmp_path cancelled: a held job would wait forever."""
    started = len(_CLIENTS)
    yield ["--cluster", str(_write(tmp_path / "held.yaml", "sbatch: {hold: true}\n"))]
    for proc in _CLIENTS[started:]:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    del _CLIENTS[started:]
    jobs = sorted({v["job_id"] for f in tmp_path.glob("**/slurm/jobs.json") for v in backends.read_jobs(f.parent).values()})
    if jobs:
        subprocess.run(["scancel", *jobs], capture_output=True, timeout=30)


def _submitted_held_and_client_killed(out: Path, cluster: list[str]) -> tuple[str, Path]:
    """A client submits the trial, held pending, and is SIGKILLed: (job id, jobs.json)."""
    a = _client(out, *cluster)
    jobs_file = out / "slurm" / "jobs.json"
    _wait("the job record", jobs_file.is_file)
    (job,) = {v["job_id"] for v in json.loads(jobs_file.read_text()).values()}
    assert _job_state(job) == "PENDING", _job_state(job)
    os.killpg(a.pid, signal.SIGKILL)
    a.wait(timeout=30)
    return job, jobs_file


@pytest.mark.slow  # > 10 s: starts Slurm (installing it the first time) or trains
def test_a_killed_client_rerun_reattaches_to_its_job_and_never_starts_a_second_process(slurm, held, tmp_path):
    """Client A submits the trial and is SIGKILLed while its job is held pending; client B, the same command, re-attaches
    to that job (no second submission) and Ctrl-C detaches it (its entry in reproduce.json: detached); client C re-attaches
    again and, once the job is released, finishes: one job, one attempt, the report written."""
    out, seen = tmp_path / "out", []
    job, jobs_file = _submitted_held_and_client_killed(out, held)
    b = _client(out, *held)
    _read_until(b, "re-attached to 1 trial(s)", seen)
    os.killpg(b.pid, signal.SIGINT)
    b_out, _ = b.communicate(timeout=60)
    assert b.returncode == 130 and "detached:" in b_out and "rerun the same command to re-attach" in b_out, b_out
    assert f"python -m harness cancel {out}" in b_out
    history = json.loads((out / "reproduce.json").read_text())["history"]
    assert [h["status"] for h in history] == ["running", "detached"], history  # A was killed without a word
    c = _client(out, *held)
    _read_until(c, "re-attached to 1 trial(s)", seen)
    subprocess.run(["scontrol", "release", job], check=True, capture_output=True, timeout=30)
    c_out, _ = c.communicate(timeout=240)
    assert c.returncode == 0, "".join(seen) + c_out
    assert "submitted" not in "".join(seen) + c_out  # B and C submitted nothing
    assert {v["job_id"] for v in json.loads(jobs_file.read_text()).values()} == {job}
    assert len(list((out / "slurm").glob("*_submission.sh"))) == 1
    meta = json.loads((out / "runs" / "fig2/hopper/td3/seed0" / "meta.json").read_text())
    assert meta["status"] == "finished" and len(meta["attempts"]) == 1 and meta["attempts"][0]["slurm_job_id"] == job
    assert meta["attempts"][0]["sitting"] == history[0]["sitting"]  # launched by A, the client that submitted it
    assert (out / "fig2.md").is_file() and (out / "slurm" / "trials" / "fig2/hopper/td3/seed0.err").is_symlink()


@pytest.mark.slow  # > 10 s: starts Slurm (installing it the first time) or trains
def test_cancel_cancels_the_recorded_jobs_of_an_output_folder_through_submitit(slurm, held, tmp_path):
    from harness.__main__ import main

    out = tmp_path / "out"
    job, jobs_file = _submitted_held_and_client_killed(out, held)
    assert main(["cancel", str(out)]) == 0
    _wait(f"{job} cancelled", lambda: _job_state(job) in ("CANCELLED", ""))
    assert main(["cancel", str(out)]) == 0  # nothing left to cancel: says so, exit 0
    assert main(["cancel", str(tmp_path / "nothing")]) == 2  # no record: one line, exit 2


# --- the cost plan and the time limit, no Slurm needed ----------------------------------------------------------------
def _trial(trial_id: str, total: int = 100_000, start: int = 10_000, every: int = 5_000) -> SimpleNamespace:
    return SimpleNamespace(trial_id=trial_id, variant="v", env="e",
                           config={"total_steps": total, "start_steps": start, "checkpoint_every": every})


def test_the_cost_plan_counts_jobs_core_hours_gpu_hours_and_wall_time_at_k_jobs(tmp_path):
    """Three trials to train (2 h, 2 h, 8 h estimated) and a finished one; 4 CPUs and 1 GPU a job, 100 at once, 6 h limit:
    3 jobs; 12 h x 4 = 48 core-h, 12 GPU-h; at 1 job 12 h, at 3 (and 100) the longest trial's 8 h; the 8 h trial takes
    ceil(8 x 2 / (6 h - 2 min - 2 min - its 0.67 h checkpoint interval at 2x)) = 4 jobs."""
    mine = _write(tmp_path / "gpu.yaml", "time_limit_min: 360\ncpus_per_task: 4\ngpus_per_node: 1\narray_parallelism: 100\n")
    rows = [(_trial("a"), 7200.0), (_trial("b"), 7200.0), (_trial("c"), 28800.0), (_trial("done"), 0.0)]
    lines = backends.get("slurm").plan_lines(rows, str(mine))
    assert lines[0].startswith(f"slurm plan ({mine}): 3 jobs, one job array of 3 tasks, at most 100 running at once; time limit 360 "
                               "min per job, 4 CPU(s) and 4 GB each, 1 GPU(s) each; Slurm's default partition")
    assert lines[1] == "  compute: ~48.00 core-h estimated (96.00 core-h at 2x, the load margin), ~12.00 GPU-h"
    assert lines[2] == "  1 trial(s) longer than one job at 2x: each spans up to 4 jobs by checkpoint and requeue"
    assert lines[3].startswith("  wall time at 1 concurrent job(s): ~12.0 h (~24.0 h at 2x)")
    assert lines[4].startswith("  wall time at 3 concurrent job(s): ~8.0 h (~16.0 h at 2x)")
    assert len(lines) == 5  # k = 1, min(10, 3) and min(100, 3): two distinct
    held = _write(tmp_path / "held.yaml", "sbatch: {hold: true, mail-type: END}\n")
    assert backends.get("slurm").plan_lines(rows, str(held))[0].endswith("; Slurm's default partition; sbatch --hold --mail-type=END")


def test_a_trial_whose_checkpoint_interval_does_not_fit_in_a_job_is_refused_in_one_line(tmp_path):
    """At 1 s a step, 5,000 steps between checkpoints are 2.8 h at 2x: a 2 h job would be requeued for ever, never past
    its last checkpoint. The line names the file, the key, the trial and the time limit that would do."""
    mine = _write(tmp_path / "short.yaml", "time_limit_min: 120\n")
    settings = backends.load_cluster(str(mine))
    with pytest.raises(ConfigError) as e:
        backends._jobs_for(settings, _trial("fig2/hopper/td3/seed0"), 1.0, 90_000.0)
    message = _one_line(e)
    assert message.startswith(f"{mine}: time_limit_min=120: trial fig2/hopper/td3/seed0 checkpoints every 5,000 steps, ~167 min")
    assert message.endswith("allowed is time_limit_min >= 214 for these trials")  # ceil((10000 + 120 + 120) s / 60 x 1.25)
    assert backends._jobs_for(settings, _trial("t"), 0.1, 9_000.0) == 4  # 0.1 s a step: ceil(18000 / (7200 - 240 - 1000)) = 4


def test_dry_run_without_slurm_prints_the_plan_and_says_the_cluster_was_not_checked(tmp_path):
    """No Slurm commands on PATH (a laptop): a real run is refused in one line, a --dry-run prints the cost plan and says
    what it could not check; neither writes a file. Run as a user runs it, in its own process."""
    from tests.conftest import clean_env

    mine = _write(tmp_path / "mine.yaml", "partition: gpu\n")
    base = [sys.executable, "-m", "harness", "reproduce", "fig2", "--budget", "smoke", "--out", str(tmp_path / "out"), "--backend",
            "slurm", "--cluster", str(mine), "--only", "fig2/hopper/td3/seed0", "algo.hidden=[16,16]", "algo.buffer_size=5000"]
    env = clean_env(PATH=str(tmp_path / "no_slurm_here"))  # sinfo and squeue cannot be found
    refused = subprocess.run(base, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert refused.returncode == 2 and "sinfo is not on PATH" in refused.stderr, refused.stderr
    planned = subprocess.run([*base, "--dry-run"], cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert planned.returncode == 0, planned.stderr
    out = planned.stdout
    assert "1 trials at budget smoke on slurm:" in out and f"slurm plan ({mine}): 1 jobs, one job array of 1 tasks" in out
    assert "core-h estimated" in out and "note: the cluster was not checked (its partition, that Slurm answers)" in out
    assert not (tmp_path / "out").exists()


_IMPORT_BESIDE_ABSL = """
import io, logging, sys
bound = sys.stderr = io.StringIO()
import absl.logging  # noqa: F401  (its handler binds the sys.stderr of this moment, as under pytest: the capture file)
sys.stderr = io.StringIO()  # replaced, as capsys replaces it
mine = logging.FileHandler(sys.argv[1], mode="w")  # as logging.basicConfig(filename=..., filemode="w")
logging.getLogger().addHandler(mine)
if sys.argv[2] == "plain":
    import submitit  # noqa: F401
else:
    from harness.backends import import_submitit
    import_submitit()
now = sys.stderr = io.StringIO()
logging.getLogger("submitit").warning("from submitit")
logging.getLogger().warning("from the user")
sys.stderr = sys.__stderr__
print("RESULT", bound.closed, "from the user" in open(sys.argv[1]).read(), "from submitit" in now.getvalue())
"""


def test_importing_submitit_leaves_every_logging_handler_and_its_stream_open(tmp_path):
    """A plain `import submitit` runs logging.config.dictConfig, which closes every handler the process has: a user's
    FileHandler stops writing, and absl's handler closes the stream it bound when that is no longer sys.stderr. Under
    pytest that stream was an xdist worker's capture file, and every later test on the worker errored with "I/O operation
    on closed file" (shuffled runs at seeds 2937572324 and 2608731989). `backends.import_submitit` closes nothing, and
    submitit's logger still writes to the sys.stderr of the moment. Both run in a fresh process, as a user's would."""
    pytest.importorskip("absl.logging", reason="needs absl (bsuite brings it: the test extra)")
    from tests.conftest import clean_env

    def run(how: str) -> list[str]:
        log = tmp_path / f"{how}.log"
        done = subprocess.run([sys.executable, "-c", _IMPORT_BESIDE_ABSL, str(log), how], cwd=REPO, env=clean_env(),
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        (line,) = [x for x in done.stdout.splitlines() if x.startswith("RESULT ")]
        return line.split()[1:]

    # absl's stream closed; the user's log file silent from then on; submitit's records to a stream bound at its import
    assert run("plain") == ["True", "False", "False"]
    assert run("harness") == ["False", "True", "True"]


def test_a_submitit_log_level_that_is_no_level_is_one_line_before_any_work(tmp_path):
    """submitit reads SUBMITIT_LOG_LEVEL at its import; a value logging does not know was a ValueError's traceback."""
    from tests.conftest import clean_env

    submitit_or_skip()
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "harness", "reproduce", "fig2", "--budget", "smoke", "--backend", "slurm", "--out", str(out)],
                          cwd=REPO, env=clean_env(SUBMITIT_LOG_LEVEL="LOUD"), capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith("error: SUBMITIT_LOG_LEVEL='LOUD': not a logging level; allowed are DEBUG"), done.stderr
    assert not out.exists()


def test_quiet_stdout_gives_the_fds_back_even_when_a_stream_is_closed_inside(tmp_path):
    """A stream closed inside `quiet_stdout` (as one test's capture can be) must not leave fd 1 pointing at /dev/null: the
    fds are given back whatever the flush says (a run of the suite lost its worker's output so, and every later test)."""
    import io

    from harness.envs import quiet_stdout

    before = os.readlink("/proc/self/fd/1")
    real = sys.stdout
    try:
        sys.stdout = io.StringIO()
        with quiet_stdout():
            sys.stdout.close()
        assert os.readlink("/proc/self/fd/1") == before
    finally:
        sys.stdout = real


def test_a_gpu_cluster_gives_every_trial_device_cuda_and_refuses_a_device_override(tmp_path, monkeypatch):
    """gpus_per_node > 0: the composed trials get device=cuda (planned on this CPU machine: the node checks its device);
    a device=... of the user's clashes with it, in one line."""
    from harness import plan as harness_plan
    from harness.__main__ import reproduce_parser

    mine = _write(tmp_path / "gpu.yaml", "gpus_per_node: 1\n")
    base = ["fig2", "--budget", "smoke", "--out", str(tmp_path / "out"), "--backend", "slurm", "--cluster", str(mine), "--dry-run",
            "--only", "fig2/hopper/td3/seed0"]
    monkeypatch.setattr(backends.Slurm, "check", lambda self, args: None)  # no Slurm needed to compose
    monkeypatch.setattr(backends.Slurm, "check_trials", lambda self, specs, jobs, cluster=None: None)  # nor a probe
    built = harness_plan.build(reproduce_parser().parse_intermixed_args(base))
    assert {s.config["device"] for s in built.to_run} == {"cuda"} and built.backend_overrides == ["device=cuda"]
    with pytest.raises(ConfigError) as e:
        harness_plan.build(reproduce_parser().parse_intermixed_args([*base, "device=cpu"]))
    assert _one_line(e).startswith("device=cpu: set by --cluster (its gpus_per_node gives every trial device=cuda)")
    with pytest.raises(ConfigError):  # planned for this machine (loky), device=cuda is checked here, and this one has none
        harness_plan.build(reproduce_parser().parse_intermixed_args(["fig2", "--budget", "smoke", "--out", str(tmp_path / "o2"), "--dry-run",
                                                          "--only", "fig2/hopper/td3/seed0", "device=cuda"]))


def test_progress_says_why_trials_wait_and_speaks_up_when_the_queue_is_slow():
    """The progress line counts pending (with squeue's reasons), running, done and requeued; a queue that does not move for
    quiet_s is said again, naming the arrays to look at, then again only after another quiet_s."""
    states = {"7_0": ("PENDING", 0, "Resources"), "7_1": ("PENDING", 1, "Priority"), "7_2": ("PENDING", 0, "Resources"),
              "7_3": ("RUNNING", 0, "None")}
    line = backends._counts(states, dict.fromkeys(states), 2)
    assert line == "3 pending (2 Resources, 1 Priority), 1 running, 2 done, 1 requeued"
    assert backends._counts({}, {"7_0": None}, 0, followed=1) == "0 pending, 0 running, 0 done, 0 requeued, 1 followed"
    assert backends._progress(line, None, 0.0, 5.0, 600.0, ["7"]) == (line, 5.0)  # new: said
    assert backends._progress(line, line, 5.0, 300.0, 600.0, ["7"]) == (None, 5.0)  # unchanged, not yet slow: quiet
    said, changed = backends._progress(line, line, 5.0, 905.0, 600.0, ["7", "9"])
    assert said == f"no change for 15 min: {line}; squeue -j 7,9 shows why" and changed == 905.0
    assert backends._progress(line, line, 905.0, 1200.0, 600.0, ["7"]) == (None, 905.0)


def _environ_value(name: str) -> str | None:
    return os.environ.get(name)


def test_loky_workers_see_the_environment_of_the_command_that_uses_them(monkeypatch):
    """loky reuses its workers across commands in one process; a variable set between two commands (a PYTHONPATH naming a
    user's env module) reaches the second command's trials, not the first one's environment."""
    loky = backends.get("loky")
    monkeypatch.setenv("HARNESS_TEST_MARK", "first")
    assert list(loky.run(_environ_value, ["HARNESS_TEST_MARK"] * 2, jobs=2)) == ["first", "first"]
    monkeypatch.setenv("HARNESS_TEST_MARK", "second")
    assert list(loky.run(_environ_value, ["HARNESS_TEST_MARK"] * 2, jobs=2)) == ["second", "second"]
