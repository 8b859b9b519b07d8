"""What a newcomer runs into: run files that are not this run's, broken or unreadable; divergence with finite
numbers; a killed launcher; a locked run dir; file modes; a disk that fills up mid-write; what a killed writer leaves
behind. Each case behaves as the README says, in one line, and leaves a refused folder as it was."""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness import agent_file
from harness import config as harness_config
from harness.__main__ import main
from harness.config import ConfigError
from harness.runner import expand, status_of
from harness.train import Trial, TrialStopped, run_trial

REPO = Path(__file__).resolve().parent.parent
SMOKE = ["env=pendulum", "budget=smoke", "algo.hidden=[16,16]", "algo.buffer_size=2000", "progress=false", "eval_episodes=1"]


def _cfg(run_dir: Path, *extra: str):
    return harness_config.load([*SMOKE, f"run_dir={run_dir}", *extra])


def _stopped_run(run_dir: Path, *extra: str) -> Path:
    """A run stopped after its first checkpoint (step 200 of 300 at the smoke budget): it leaves checkpoint.pt."""
    with pytest.raises(TrialStopped):
        run_trial(_cfg(run_dir, *extra), on_evaluation=lambda step, ev: step >= 300 - 100 and (run_dir / "checkpoint.pt").exists())
    assert (run_dir / "checkpoint.pt").exists()
    return run_dir / "checkpoint.pt"


def _one_line_error(capsys, argv: list[str], code: int = 2) -> str:
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and len(err.splitlines()) == 1, err
    return err


def test_a_checkpoint_of_another_run_is_refused_and_says_how_to_start_afresh(tmp_path, capsys):
    ckpt = _stopped_run(tmp_path / "seed0", "seed=0")
    other = tmp_path / "seed1"
    other.mkdir()
    shutil.copy(ckpt, other / "checkpoint.pt")
    err = _one_line_error(capsys, ["train", *SMOKE, f"run_dir={other}", "seed=1"])
    assert "a checkpoint of another run" in err and "seed=0 (this run: 1)" in err and f"rm {other / 'checkpoint.pt'}" in err
    (other / "checkpoint.pt").unlink()  # the way out the message names
    assert main(["train", *SMOKE, f"run_dir={other}", "seed=1"]) == 0
    # and a changed hyperparameter is another run too
    lr = tmp_path / "lr"
    lr.mkdir()
    shutil.copy(ckpt, lr / "checkpoint.pt")
    assert "another run" in _one_line_error(capsys, ["train", *SMOKE, f"run_dir={lr}", "seed=0", "algo.tau=0.02"])


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty", "pickle_with_code"])
def test_an_unreadable_checkpoint_is_one_line_naming_the_file(tmp_path, capsys, damage):
    run_dir = tmp_path / "run"
    ckpt = _stopped_run(run_dir)
    data = ckpt.read_bytes()
    if damage == "garbage":
        ckpt.write_bytes(os.urandom(4096))
    elif damage == "truncated":
        ckpt.write_bytes(data[: len(data) // 2])
    elif damage == "empty":
        ckpt.write_bytes(b"")
    else:  # a file that would run code if loaded without weights_only
        import torch

        torch.save({"format": 2, "payload": Path("x")}, ckpt)
    err = _one_line_error(capsys, ["train", *SMOKE, f"run_dir={run_dir}"])
    assert str(ckpt) in err and "delete it" in err


@pytest.mark.parametrize("name,content", [("config.yaml", "a: [unclosed\n"), ("meta.json", "{not json"), ("config.yaml", "- a list\n")])
def test_unparseable_run_files_are_one_line(tmp_path, capsys, name, content):
    run_dir = tmp_path / "run"
    assert main(["train", *SMOKE, f"run_dir={run_dir}"]) == 0
    (run_dir / name).write_text(content)
    err = _one_line_error(capsys, ["train", *SMOKE, f"run_dir={run_dir}"])
    assert str(run_dir / name) in err and "rm -r" in err


def test_a_finished_run_with_missing_evaluations_is_trained_again_not_counted(tmp_path):
    out = tmp_path / "out"
    specs = expand(["fig2"], "smoke", out, extra=["algo.hidden=[16,16]", "algo.buffer_size=2000", "eval_episodes=1"])[:1]
    run_trial(specs[0].config)
    ev = specs[0].run_dir / "evaluations.csv"
    before = ev.read_bytes()
    assert status_of(specs[0]) == "finished"
    ev.unlink()
    assert status_of(specs[0]) == "not counted"
    from harness.report import load_trials

    _, trials = load_trials(specs)
    assert trials.status.iloc[0] != "finished" and "evaluations.csv: missing" in trials.error.iloc[0]  # not counted, and named
    run_trial(specs[0].config)  # trains it again: a trial is a pure function of (config, seed)
    assert ev.read_bytes() == before and status_of(specs[0]) == "finished"
    ev.write_text("step,mean_return,std_return\n0,1.0,0.0\n")  # cut short: it must reach total_steps
    assert status_of(specs[0]) == "not counted"


def test_divergence_with_finite_numbers_is_flagged_by_the_stated_rule(tmp_path, capsys):
    cfg = harness_config.to_container(_cfg(tmp_path / "run"))
    trial = Trial(cfg, tmp_path / "run", progress=False)
    trial.reward_abs_max = 2.0  # so no true return exceeds 2 / (1 - gamma)
    bound = 10 * 2.0 / (1 - cfg["algo"]["gamma"])
    trial.record_metrics({"critic_loss": 1.0, "q_mean": -0.99 * bound}, 1.0)
    assert trial.diverged is None
    trial.record_metrics({"critic_loss": 7e23, "q_mean": -1.01 * bound}, 1.0)
    assert trial.diverged == {"step": 0, "q_mean": -1.01 * bound, "bound": pytest.approx(bound)}
    assert "diverged at step 0" in capsys.readouterr().err
    trial.env.close()


@pytest.mark.parametrize("overrides,message", [
    (["env=CartPole-v1"], "env='CartPole-v1': its action space is Discrete(2)"),
    (["device=cuda:99"], "cuda"),  # an index no machine has: refused with or without a GPU (see below)
    (["seed=1e30"], "seed=1e+30: allowed is a whole number in [0, 2^32)"),
])
def test_refused_before_any_file_is_written(tmp_path, capsys, overrides, message):
    if message == "cuda":
        import torch

        message = "CUDA device(s)" if torch.cuda.is_available() else "no CUDA device is available here"
    run_dir = tmp_path / "run"
    assert message in _one_line_error(capsys, ["train", *SMOKE, f"run_dir={run_dir}", *overrides])
    assert not run_dir.exists()


def test_run_dir_that_is_a_file_and_an_unwritable_one(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("keep me\n")
    assert "is a file, not a folder" in _one_line_error(capsys, ["train", *SMOKE, f"run_dir={f}"])
    assert f.read_text() == "keep me\n"
    assert "cannot write there" in _one_line_error(capsys, ["train", *SMOKE, "run_dir=/proc/harness-test/run"])


def _children(pid: int) -> list[int]:
    kids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if int((p / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    kids.append(int(p.name))
            except (OSError, IndexError, ValueError):
                pass
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        return state != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("jobs", ["1", "2"])
@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_sigkill_of_reproduce_leaves_no_worker_behind_and_the_rerun_resumes(tmp_path, jobs):
    out = tmp_path / "out"
    two = ["--only", "fig2/hopper/td3/*", "--only", "fig2/hopper/ddpg/*"]  # two of smoke fig2's four trials: as many as --jobs 2 runs at once
    cmd = [sys.executable, "-m", "harness", "reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--jobs", jobs, *two,
           "total_steps=1000", "checkpoint_every=200", "algo.hidden=[16,16]", "algo.buffer_size=4000", "eval_episodes=1"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        end = time.time() + 600  # a first checkpoint, 800 steps before its trial's end: killed mid-training
        while time.time() < end and not list(out.glob("runs/fig2/*/*/seed0/checkpoint.pt")):
            time.sleep(0.2)
        assert list(out.glob("runs/fig2/*/*/seed0/checkpoint.pt")), "no trial checkpointed in time"
        descendants = _children(proc.pid)
        descendants += [g for c in descendants for g in _children(c)]
        assert descendants
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        end = time.time() + 120  # an orphan records its trial first (harness.isolate.PARENT_GONE_GRACE_S at most), on busy cores
        while time.time() < end and any(_alive(p) for p in descendants):
            time.sleep(0.2)
        assert not [p for p in descendants if _alive(p)], "workers or trackers outlived the killed launcher"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert main(["reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--jobs", jobs, *cmd[9:]]) == 0
    assert sorted(json.loads(p.read_text())["status"] for p in out.glob("runs/fig2/*/*/seed0/meta.json")) == ["finished"] * 2


def test_a_waiting_command_says_for_which_pid(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    with open(run_dir / ".lock", "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        lock.write(f"{os.getpid()}\n")
        lock.flush()
        proc = subprocess.Popen([sys.executable, "-m", "harness", "train", *SMOKE, f"run_dir={run_dir}"], cwd=REPO,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        line = proc.stderr.readline()
        assert f"waiting for {run_dir}: pid {os.getpid()} is training it" in line
        assert proc.poll() is None  # still waiting
    assert proc.wait(timeout=120) == 0  # the lock is free: it runs


def test_run_files_follow_the_umask(tmp_path):
    run_dir = tmp_path / "run"
    code = f"import os; os.umask(0o027); from harness.__main__ import main; raise SystemExit(main({['train', *SMOKE, f'run_dir={run_dir}']!r}))"
    assert subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True).returncode == 0
    for name in ("config.yaml", "meta.json", "evaluations.csv", "metrics.csv", "agent.pt"):
        assert stat.S_IMODE((run_dir / name).stat().st_mode) == 0o640, name


def test_check_out_refuses_another_budgets_folder_and_a_file(tmp_path):
    from harness.layout import check_out, claim_out

    claim_out(tmp_path / "reduced", "reduced")
    assert (tmp_path / "reduced" / "BUDGET").read_text() == "reduced\n"
    check_out(tmp_path / "reduced", "reduced")
    with pytest.raises(ConfigError, match="holds results of budget 'reduced', not 'ci'"):
        check_out(tmp_path / "reduced", "ci")
    (tmp_path / "f").write_text("")
    with pytest.raises(ConfigError, match="is a file"):
        check_out(tmp_path / "f", "ci")


# --- a refused folder is left as it was ----------------------------------------------------------------------------
def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("files,message", [
    ({"config.yaml": "- a list, not a run's config\n", "notes.txt": "mine\n"}, "not a run's config.yaml"),
    ({"config.yaml": "seed: 7\nalgo: {name: td3}\n"}, "holds a run with a different config"),
    ({"meta.json": '{"owner": "someone else"}\n', "data.csv": "a,b\n"}, "holds a meta.json but no config.yaml"),
], ids=["foreign_config", "other_run", "foreign_meta"])
def test_a_refused_folder_gets_no_lock(tmp_path, capsys, files, message):
    """A folder that holds a run marker (config.yaml, meta.json) but is not this run's is refused before the lock is taken:
    no .lock, no file written or changed."""
    folder = tmp_path / "foreign"
    folder.mkdir()
    for name, text in files.items():
        (folder / name).write_text(text)
    before = _snapshot(folder)
    assert message in _one_line_error(capsys, ["train", *SMOKE, f"run_dir={folder}"])
    assert not (folder / ".lock").exists() and _snapshot(folder) == before


# --- a disk that fills up in the middle of a checkpoint ----------------------------------------------------------
class _FullDisk:
    """A file on a disk with `room` bytes left: a write past it writes what fits and then fails with ENOSPC, as a buffered
    file does when the disk fills (the kernel's short write, then the error)."""

    def __init__(self, f, room: int):
        self.f, self.room = f, room

    def write(self, data) -> int:
        data = bytes(memoryview(data).cast("B"))
        if len(data) > self.room:
            self.f.write(data[: self.room])
            self.room = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self.f.write(data)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()

    def __getattr__(self, name):
        return getattr(self.f, name)


LONGER = [*SMOKE, "total_steps=1200", "start_steps=100", "eval_every=200", "checkpoint_every=200", "log_every=50"]


def test_a_disk_full_in_the_middle_of_a_checkpoint_is_one_line_and_the_run_resumes(tmp_path, capsys, monkeypatch):
    """The disk fills while the second checkpoint is written, part way into torch's zip (whose writer swallows the error and
    fails later with its own 'unexpected pos'): one line, meta.json `interrupted`, the first checkpoint kept, and the rerun
    resumes from it to the same run as one never interrupted."""
    reference = tmp_path / "reference"
    assert main(["train", *LONGER, f"run_dir={reference}"]) == 0
    real_open, checkpoints = open, []

    def disk_filling_open(path, mode="r", *args, **kwargs):
        f = real_open(path, mode, *args, **kwargs)
        if Path(path).name.startswith(".checkpoint.pt.") and "w" in mode:
            checkpoints.append(path)
            if len(checkpoints) == 2:
                return _FullDisk(f, room=20_000)
        return f

    monkeypatch.setattr(agent_file, "open", disk_filling_open, raising=False)
    run_dir = tmp_path / "run"
    err = _one_line_error(capsys, ["train", *LONGER, f"run_dir={run_dir}"])
    assert "no space left on device writing" in err and "checkpoint.pt" in err and "resumes from its last checkpoint" in err
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "interrupted" and meta["error"].startswith("OSError: [Errno 28]"), meta["error"]
    assert (run_dir / "checkpoint.pt").is_file() and not list(run_dir.glob(".checkpoint.pt.*"))  # the first one, and no temporary
    monkeypatch.undo()  # room again
    assert main(["train", *LONGER, f"run_dir={run_dir}"]) == 0
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["attempts"][-1]["from_step"] == 200
    assert (run_dir / "evaluations.csv").read_bytes() == (reference / "evaluations.csv").read_bytes()


def test_a_short_write_of_the_kernel_is_an_oserror_not_a_torch_runtimeerror(tmp_path):
    """Under a file-size limit the kernel writes part of a block and then refuses (EFBIG): `atomic_torch_save` raises that
    OSError, naming the file, and leaves no temporary (a fresh process, so that the limit is its own)."""
    code = ("import resource, torch; from harness.agent_file import atomic_torch_save\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (50_000, 50_000))\n"
            f"try: atomic_torch_save({str(tmp_path / 'x.pt')!r}, {{'a': torch.zeros(40_000)}})\n"
            "except OSError as e: print('OSError', e.errno, e.filename)\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.stdout.split() == ["OSError", str(errno.EFBIG), str(tmp_path / "x.pt")], proc.stdout + proc.stderr
    assert list(tmp_path.iterdir()) == []


# --- what a killed writer leaves behind --------------------------------------------------------------------------
def test_a_resume_removes_the_temporaries_a_killed_write_left_and_only_those(tmp_path):
    run_dir = tmp_path / "run"
    _stopped_run(run_dir)
    left = [".checkpoint.pt.k1ll3d_x.tmp", ".meta.json.abcd1234.tmp", ".evaluations.csv.q9w8e7r6.tmp"]  # what a kill mid-write leaves
    others = [".notes.tmp", ".checkpoint.pt.backup", "my.checkpoint.pt.x.tmp"]  # not the run's temporaries: kept
    for name in left + others:
        (run_dir / name).write_bytes(b"partial")
    run_trial(_cfg(run_dir))  # resumes from the checkpoint and finishes
    assert json.loads((run_dir / "meta.json").read_text())["status"] == "finished"
    assert [n for n in left if (run_dir / n).exists()] == [] and all((run_dir / n).read_bytes() == b"partial" for n in others)


# --- a trial process ended without its finalizers ----------------------------------------------------------------
def test_a_trial_worker_ended_without_finalizers_leaks_no_semaphore(tmp_path):
    """A trial's progress bar in a spawned worker that then ends without running finalizers (as a pool's SIGKILL or
    `exit_with_parent`'s os._exit ends one): the resource tracker finds no semaphore of it to warn about."""
    code = ("import multiprocessing as mp, os\n"
            "def worker():\n"
            "    from harness.trials import progress_bar\n"
            "    progress_bar(10, 0, 'trial', False).close()\n"
            "    os._exit(0)\n"
            "if __name__ == '__main__':\n"
            "    p = mp.get_context('spawn').Process(target=worker); p.start(); p.join(); print('exit', p.exitcode)\n")
    script = tmp_path / "probe.py"  # a file: a spawned child imports its parent's main module
    script.write_text(code)
    proc = subprocess.run([sys.executable, str(script)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.stdout.split() == ["exit", "0"], proc.stdout + proc.stderr
    assert "leaked semaphore" not in proc.stderr, proc.stderr
