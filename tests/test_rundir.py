"""The run directory's own checks (`harness.rundir`), each on a real run: the manifest of a finished run and what it catches,
a checkpoint changed in place, SIGTERM and a full disk leaving the run resumable and honestly `interrupted`, a dead pid read
as interrupted, folders that are not run directories, CUDA indices that do not exist, the copy of a shared run, and the
backfill of runs that predate the manifest."""

from __future__ import annotations

import errno
import json
import os
import shlex
import signal
import struct
import subprocess
import sys
import time
import zipfile
from datetime import datetime, timedelta, timezone
from pathlib import Path

import pytest
import torch

from harness import config as harness_config
from harness import rundir
from harness.__main__ import main
from harness.config import ConfigError
from harness.runner import TrialSpec, status_of
from harness.status import host_name
from harness.train import TrialStopped, resolve_device, run_trial

REPO = Path(__file__).resolve().parent.parent
SMOKE = ["env=pendulum", "budget=smoke", "algo.hidden=[16,16]", "algo.buffer_size=2000", "progress=false", "eval_episodes=1"]
# long enough to be caught between two checkpoints, and updating (start_steps < total_steps) so that a resume is a real test
LONGER = [*SMOKE, "total_steps=1200", "start_steps=100", "eval_every=200", "checkpoint_every=200", "log_every=50"]


def _cfg(run_dir: Path, *extra: str) -> dict:
    return harness_config.to_container(harness_config.load([*SMOKE, f"run_dir={run_dir}", *extra]))


def _one_line_error(capsys, argv: list[str], code: int = 2) -> str:
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _meta(run_dir: Path) -> dict:
    return json.loads((run_dir / rundir.META).read_text())


def _spec(run_dir: Path, *extra: str) -> TrialSpec:
    cfg = _cfg(run_dir, *extra)
    return TrialSpec("t", "test", "v", "pendulum", 0, cfg)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """One uninterrupted run of LONGER: what every interrupted-then-resumed run must equal byte for byte."""
    run_dir = tmp_path_factory.mktemp("ref") / "run"
    assert main(["train", *LONGER, f"run_dir={run_dir}"]) == 0
    return run_dir


# --- the manifest -------------------------------------------------------------------------------------------------
def test_a_finished_run_records_the_sha256_of_every_file_it_wrote(tmp_path):
    run_dir = tmp_path / "run"
    run_trial(_cfg(run_dir, "logger=tensorboard") if _has_tensorboard() else _cfg(run_dir))
    meta = _meta(run_dir)
    written = sorted(p.relative_to(run_dir).as_posix() for p in run_dir.rglob("*") if p.is_file())
    expected = [n for n in written if n not in (rundir.META, rundir.PROGRESS, rundir.LOCK) and not n.startswith("tb/")]
    assert sorted(meta["manifest"]) == expected and {"config.yaml", "evaluations.csv", "metrics.csv", "agent.pt"} <= set(expected)
    assert all(meta["manifest"][n] == rundir.file_sha256(run_dir / n) for n in expected)
    assert rundir.verify_manifest(run_dir, meta) == []
    assert status_of(_spec(run_dir)) == "finished"


def _has_tensorboard() -> bool:
    import importlib.util

    return importlib.util.find_spec("tensorboard") is not None


def test_a_file_edited_after_the_run_finished_is_named_and_the_run_counts_as_altered(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_trial(_cfg(run_dir))
    ev = run_dir / rundir.EVALUATIONS
    before = ev.read_bytes()
    lines = before.decode().splitlines()
    lines[1] = lines[1].replace(lines[1].split(",")[1], "99999.0")  # a plausible, whole, finite edit: only the hash sees it
    ev.write_text("\n".join(lines) + "\n")
    problems = rundir.verify_manifest(run_dir, _meta(run_dir))
    assert problems == ["evaluations.csv: sha256 differs from the manifest in meta.json (edited after the run finished?)"]
    assert status_of(_spec(run_dir)) == "altered"
    (run_dir / "metrics.csv").unlink()
    assert "metrics.csv: missing (listed in the manifest in meta.json)" in rundir.verify_manifest(run_dir, _meta(run_dir))
    (run_dir / "notes.txt").write_text("a file the run did not write is not checked\n")
    assert len(rundir.verify_manifest(run_dir, _meta(run_dir))) == 2
    # a rerun says which file and trains the run again: a trial is a pure function of (config, seed)
    run_trial(_cfg(run_dir))
    assert "metrics.csv: missing" in capsys.readouterr().err
    assert ev.read_bytes() == before and rundir.verify_manifest(run_dir, _meta(run_dir)) == []


def test_a_detached_agent_is_allowed_but_a_changed_one_is_not(tmp_path):
    """Committed runs keep their small files only: a manifest-listed agent.pt that is absent leaves the record trusted (evaluate
    says it is missing), one that is there but changed does not."""
    run_dir = tmp_path / "run"
    run_trial(_cfg(run_dir))
    agent = (run_dir / rundir.AGENT).read_bytes()
    (run_dir / rundir.AGENT).unlink()
    assert rundir.verify_manifest(run_dir, _meta(run_dir)) == [] and status_of(_spec(run_dir)) == "finished"
    (run_dir / rundir.AGENT).write_bytes(agent[:-1] + bytes([agent[-1] ^ 1]))
    assert rundir.verify_manifest(run_dir, _meta(run_dir)) == ["agent.pt: sha256 differs from the manifest in meta.json (edited after the run finished?)"]


def _reseal(run_dir: Path, meta: dict) -> None:
    """What a careful forger does after an edit: write meta.json sealed again."""
    (run_dir / rundir.META).write_text(json.dumps(rundir.sealed(meta), indent=2, sort_keys=True) + "\n")


def test_the_seal_cannot_be_switched_off(tmp_path):
    """Each way of taking a finished run out of its own checks is itself seen, and the run is not counted."""
    run_dir = tmp_path / "run"
    run_trial(_cfg(run_dir))
    meta = _meta(run_dir)
    assert rundir.SEAL in meta and meta[rundir.SEAL] == rundir.meta_digest(meta)
    ev = run_dir / rundir.EVALUATIONS
    lines = ev.read_text().splitlines()
    lines[-1] = lines[-1].replace(lines[-1].split(",")[1], "99999.0")
    ev.write_text("\n".join(lines) + "\n")  # an edited return, then each way of hiding it:
    no_manifest = {k: v for k, v in meta.items() if k != "manifest"}
    (run_dir / rundir.META).write_text(json.dumps(no_manifest))  # 1. drop the manifest
    assert rundir.verify_manifest(run_dir, no_manifest)[0].startswith("meta.json: finished but has no manifest")
    assert status_of(_spec(run_dir)) == "altered"
    no_seal = {k: v for k, v in no_manifest.items() if k != rundir.SEAL}  # 2. drop the manifest and the seal
    assert rundir.verify_manifest(run_dir, no_seal)[0].startswith("meta.json: finished but has no manifest")
    assert rundir.verify_manifest(run_dir, {**no_seal, "manifest": meta["manifest"]})[0].startswith("meta.json: finished but has no seal")
    fewer = {**meta, "manifest": {k: v for k, v in meta["manifest"].items() if k != rundir.EVALUATIONS}}
    assert rundir.verify_manifest(run_dir, fewer) == ["meta.json: its fields no longer give its seal (a field edited, added or removed after the run finished?)"]
    _reseal(run_dir, fewer)  # 3. drop evaluations.csv from the manifest and seal again
    assert rundir.verify_manifest(run_dir, _meta(run_dir)) == ["meta.json: its manifest does not cover evaluations.csv, which every reader reads"]
    assert status_of(_spec(run_dir)) == "altered"


def test_meta_fields_are_sealed_and_a_copy_under_another_seed_is_named(tmp_path):
    run_dir = tmp_path / "seed0"
    run_trial(_cfg(run_dir))
    meta = _meta(run_dir)
    forged = {**meta, "diverged": True}  # a forged flag would list the run as diverged
    (run_dir / rundir.META).write_text(json.dumps(forged))
    assert rundir.verify_manifest(run_dir, forged)[0].startswith("meta.json: its fields no longer give its seal")
    (run_dir / rundir.META).write_text(json.dumps(meta))
    # a copy of seed 0 passed off as seed 1: config.yaml edited, the manifest and the seal recomputed, meta.json's seed left
    twin = tmp_path / "seed1"
    twin.mkdir()
    for name in rundir.manifest_of(run_dir):
        (twin / name).write_bytes((run_dir / name).read_bytes())
    config = (twin / rundir.CONFIG).read_text().replace("seed: 0\n", "seed: 1\n", 1)
    assert config != (run_dir / rundir.CONFIG).read_text()
    (twin / rundir.CONFIG).write_text(config.replace(str(run_dir), str(twin)))
    _reseal(twin, {**meta, "manifest": rundir.manifest_of(twin)})
    assert rundir.verify_manifest(twin, _meta(twin)) == ["meta.json: seed=0 but config.yaml says 1 (a run copied under another name?)"]


def test_a_file_is_hashed_once_per_command_until_it_changes(tmp_path, monkeypatch):
    path = tmp_path / "f"
    path.write_text("one")
    opened = []
    real_open = open
    monkeypatch.setattr("builtins.open", lambda p, *a, **k: (opened.append(str(p)), real_open(p, *a, **k))[1])
    first = rundir.file_sha256(path)
    assert rundir.file_sha256(path) == first and opened.count(str(path)) == 1
    path.write_text("two, longer")  # another size and mtime: hashed again
    assert rundir.file_sha256(path) != first and opened.count(str(path)) == 2


def test_manifest_leaves_out_live_state_and_temporaries(tmp_path):
    for name in ("config.yaml", "meta.json", "checkpoint.pt", "progress", ".lock", ".evaluations.csv.x.tmp", "tb/events", "sub/f"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(name)
    assert sorted(rundir.manifest_of(tmp_path)) == ["config.yaml", "sub/f"]
    assert rundir.manifest_of(tmp_path, ["progress"]) == {"progress": rundir.file_sha256(tmp_path / "progress")}


def test_backfill_adds_only_the_manifest_and_the_seal_and_only_to_finished_runs(tmp_path):
    run_dir = tmp_path / "run"
    run_trial(_cfg(run_dir))
    meta = _meta(run_dir)
    manifest, seal = meta.pop("manifest"), meta.pop(rundir.SEAL)
    (run_dir / rundir.META).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")  # as a run before the manifest
    assert rundir.backfill_manifest(run_dir) is True
    assert _meta(run_dir) == {**meta, "manifest": manifest, rundir.SEAL: seal}
    text = (run_dir / rundir.META).read_text()
    assert text == json.dumps({**meta, "manifest": manifest, rundir.SEAL: seal}, indent=2, sort_keys=True) + "\n"  # as the writer writes it
    assert rundir.backfill_manifest(run_dir) is False and (run_dir / rundir.META).read_text() == text  # once
    (run_dir / rundir.META).write_text(json.dumps({**meta, "manifest": manifest}, indent=2, sort_keys=True) + "\n")  # manifest, no seal
    assert rundir.backfill_manifest(run_dir) is True and _meta(run_dir)[rundir.SEAL] == seal  # sealed, its manifest kept
    other = tmp_path / "stopped"
    with pytest.raises(TrialStopped):
        run_trial(_cfg(other), on_evaluation=lambda step, ev: step >= 200)
    before = (other / rundir.META).read_bytes()
    assert rundir.backfill_manifest(other) is False and (other / rundir.META).read_bytes() == before


# --- the checkpoint -----------------------------------------------------------------------------------------------
def _entry_holding(path: Path, data: bytes) -> tuple[int, int]:
    """(offset, size) in a torch zip of the stored entry whose bytes are `data` (a tensor's storage)."""
    with zipfile.ZipFile(path) as zf:
        info = next(i for i in zf.infolist() if i.file_size == len(data) and zf.read(i) == data)
    with open(path, "rb") as f:
        f.seek(info.header_offset)
        header = f.read(30)
    name_len, extra_len = struct.unpack("<HH", header[26:30])
    return info.header_offset + 30 + name_len + extra_len, info.file_size


def test_a_checkpoint_changed_in_place_is_refused_not_resumed(tmp_path, capsys):
    run_dir = tmp_path / "run"
    with pytest.raises(TrialStopped):
        run_trial(_cfg(run_dir, *LONGER[len(SMOKE):]), on_evaluation=lambda step, ev: step >= 400)
    ckpt = run_dir / rundir.CHECKPOINT
    rundir.verify_checkpoint(ckpt)  # whole: passes
    before = torch.load(ckpt, weights_only=True)
    size = ckpt.stat().st_size
    offset, length = _entry_holding(ckpt, before["agent"]["buffer"]["obs"].numpy().tobytes())  # the replay buffer's observations
    with open(ckpt, "r+b") as f:  # the same length, in place: only the CRC can tell
        f.seek(offset + length // 2)
        chunk = f.read(64)
        f.seek(offset + length // 2)
        f.write(bytes(b ^ 0x5A for b in chunk))
    assert ckpt.stat().st_size == size
    after = torch.load(ckpt, weights_only=True)  # torch.load does not notice ...
    assert not torch.equal(before["agent"]["buffer"]["obs"], after["agent"]["buffer"]["obs"])  # ... that the buffer changed
    err = _one_line_error(capsys, ["train", *LONGER, f"run_dir={run_dir}"])
    assert f"{ckpt}: corrupted" in err and "CRC" in err and f"rm {ckpt}" in err
    assert _meta(run_dir)["status"] == "failed" and ckpt.read_bytes() != b""  # refused: nothing trained, the file kept for a look
    ckpt.unlink()  # the way out the message names
    assert main(["train", *LONGER, f"run_dir={run_dir}"]) == 0 and _meta(run_dir)["status"] == "finished"


def test_verify_checkpoint_names_a_file_that_is_no_zip(tmp_path):
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(ConfigError, match=r"checkpoint.pt: not a readable checkpoint .*rm "):
        rundir.verify_checkpoint(path)


# --- honest status ------------------------------------------------------------------------------------------------
def _popen_train(run_dir: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "harness", "train", *LONGER, f"run_dir={run_dir}"], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _wait_until(predicate, proc: subprocess.Popen, timeout: float = 240) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        assert proc.poll() is None, f"the run ended first: {proc.stderr.read()}"
        assert time.monotonic() < end, "timed out"
        time.sleep(0.05)


def test_sigterm_records_interrupted_in_one_line_and_the_run_resumes_byte_identical(tmp_path, reference):
    run_dir = tmp_path / "run"
    proc = _popen_train(run_dir)
    _wait_until(lambda: (run_dir / rundir.CHECKPOINT).exists(), proc)
    assert _meta(run_dir)["status"] == "running"
    proc.send_signal(signal.SIGTERM)
    code = proc.wait(timeout=60)
    err = proc.stderr.read()
    assert code in (130, 143), err  # as Ctrl-C (130), or 128 + SIGTERM as a shell reports it; not -15 (killed without a word)
    assert "interrupted" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    meta = _meta(run_dir)
    assert meta["status"] == "interrupted" and "SIGTERM" in meta["error"]
    assert (run_dir / rundir.CHECKPOINT).exists() and status_of(_spec(run_dir, *LONGER[len(SMOKE):])) == "resumable"
    assert main(["train", *LONGER, f"run_dir={run_dir}"]) == 0
    assert (run_dir / rundir.EVALUATIONS).read_bytes() == (reference / rundir.EVALUATIONS).read_bytes()
    assert _meta(run_dir)["status"] == "finished"


def test_running_with_a_dead_pid_reads_as_interrupted(tmp_path):
    run_dir = tmp_path / "run"
    proc = _popen_train(run_dir)
    _wait_until(lambda: (run_dir / rundir.CHECKPOINT).exists(), proc)
    meta = _meta(run_dir)
    assert meta["pid"] == proc.pid and meta["host"] == rundir.host_name()
    assert rundir.effective_status(meta) == "running" and status_of(_spec(run_dir, *LONGER[len(SMOKE):])) == "running"
    proc.send_signal(signal.SIGKILL)  # no chance to write anything
    proc.wait()
    meta = _meta(run_dir)
    assert meta["status"] == "running" and rundir.effective_status(meta) == "interrupted"
    assert status_of(_spec(run_dir, *LONGER[len(SMOKE):])) == "resumable"


def test_pid_checks_see_reuse_and_leave_other_hosts_alone():
    now = datetime.now(timezone.utc)
    me = {"status": "running", "pid": os.getpid(), "started": (now + timedelta(seconds=5)).isoformat(timespec="seconds")}
    assert rundir.effective_status(me) == "running"  # this process, started before its meta.json was written
    reused = {**me, "started": "2000-01-01T00:00:00+00:00"}  # a live pid that began long after the run: another process
    assert rundir.effective_status(reused) == "interrupted"
    elsewhere = {**reused, "host": rundir.host_name() + "-elsewhere"}
    assert rundir.effective_status(elsewhere) == "running"  # its pid means nothing here: cannot tell, so not called dead
    assert rundir.effective_status({"status": "finished", "pid": 1}) == "finished" and rundir.effective_status(None) == "missing"
    assert not rundir.pid_alive("not a pid") and not rundir.pid_alive(0)


def _fail_on_call(n: int, real):
    calls = {"n": 0}

    def writer(path, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == n:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real(path, *args, **kwargs)

    return writer


@pytest.mark.parametrize("meta_too", [False, True], ids=["checkpoint", "checkpoint_and_meta"])
def test_a_full_disk_is_one_line_leaves_interrupted_and_the_run_resumes(tmp_path, capsys, monkeypatch, reference, meta_too):
    import harness.run_meta as run_meta
    import harness.train as train

    run_dir = tmp_path / "run"
    monkeypatch.setattr(train, "atomic_torch_save", _fail_on_call(3, train.atomic_torch_save))  # the third checkpoint
    if meta_too:  # not even meta.json can be replaced atomically: it is rewritten in place
        real_json = run_meta.atomic_write_json
        monkeypatch.setattr(run_meta, "atomic_write_json", lambda path, obj: (
            _raise(OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))) if obj.get("status") != "running" else real_json(path, obj)))
    err = _one_line_error(capsys, ["train", *LONGER, f"run_dir={run_dir}"])
    assert "no space left on device" in err and "checkpoint.pt" in err and "resumes from its last checkpoint" in err
    meta = _meta(run_dir)
    assert meta["status"] == "interrupted" and "No space left" in meta["error"] and meta["failed_at_step"] >= 600
    monkeypatch.undo()  # space again
    assert main(["train", *LONGER, f"run_dir={run_dir}"]) == 0
    assert (run_dir / rundir.EVALUATIONS).read_bytes() == (reference / rundir.EVALUATIONS).read_bytes()


def _raise(e: BaseException):
    raise e


def test_a_run_resumed_under_another_commit_records_both_attempts_and_reports_both(tmp_path, monkeypatch, reference):
    """Stopped at its third checkpoint under one commit, resumed under another: meta.json's attempts say which commit
    trained which steps, the report's commit line names both, and a restart from step 0 keeps no earlier attempt."""
    import harness.train as train
    from harness import provenance
    from harness.report import sittings

    run_dir, real_save = tmp_path / "run", train.atomic_torch_save
    monkeypatch.setattr(provenance, "git_commit", lambda: "a" * 40)
    monkeypatch.setattr(train, "atomic_torch_save", _fail_on_call(3, train.atomic_torch_save))  # checkpoints at 200, 400, then stop
    assert main(["train", *LONGER, f"run_dir={run_dir}"]) == 2
    (first,) = _meta(run_dir)["attempts"]
    assert first["commit"] == "a" * 40 and first["status"] == "interrupted" and first["from_step"] == 0 and first["to_step"] == 600
    assert first["host"] == host_name() and first["pid"] == os.getpid() and first["slurm_job_id"] is None and first["sitting"] is None
    assert first["command"] == "python -m harness train " + shlex.join([*LONGER, f"run_dir={run_dir}"])  # who trained it, how
    monkeypatch.undo()
    monkeypatch.setattr(provenance, "git_commit", lambda: "b" * 40)
    assert main(["train", *LONGER, f"run_dir={run_dir}"]) == 0
    meta = _meta(run_dir)
    assert meta["commit"] == "b" * 40 and rundir.run_commits(meta) == ["a" * 40, "b" * 40]
    old, new = meta["attempts"]
    assert old["commit"] == "a" * 40 and new["commit"] == "b" * 40 and new["status"] == "finished"
    assert new["from_step"] == 400 and new["to_step"] == 1200  # resumed from the checkpoint at 400: 400-600 trained again
    assert (run_dir / rundir.EVALUATIONS).read_bytes() == (reference / rundir.EVALUATIONS).read_bytes()  # still the same run
    (line,) = [x for x in sittings.lines([{**meta, "trial_id": "t"}], []) if "commits" in x]
    assert line.endswith("`t` was trained under 2 commits, by attempt: aaaaaaa (steps 0-600), bbbbbbb (steps 400-1200)")

    fresh = tmp_path / "fresh"  # interrupted before any checkpoint: the rerun starts at step 0 and is one attempt
    monkeypatch.setattr(train, "atomic_torch_save", _fail_on_call(1, train.atomic_torch_save))
    assert main(["train", *LONGER, f"run_dir={fresh}"]) == 2
    (fresh / rundir.CHECKPOINT).unlink(missing_ok=True)
    monkeypatch.setattr(train, "atomic_torch_save", real_save)
    assert main(["train", *LONGER, f"run_dir={fresh}"]) == 0
    (only,) = _meta(fresh)["attempts"]
    assert only["commit"] == "b" * 40 and only["from_step"] == 0 and only["status"] == "finished"


# --- folders that are not run directories ---------------------------------------------------------------------------
def test_a_folder_of_other_files_is_refused_and_left_untouched(tmp_path, capsys):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("keep\n")
    err = _one_line_error(capsys, ["train", *SMOKE, f"run_dir={folder}"])
    assert "holds files that are not a run's (notes.txt)" in err
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt"]  # no .lock, no config.yaml
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["train", *SMOKE, f"run_dir={empty}"]) == 0  # an empty folder is a new run dir


def test_a_dangling_symlink_run_dir_says_so(tmp_path, capsys):
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "gone")
    err = _one_line_error(capsys, ["train", *SMOKE, f"run_dir={link}"])
    assert "is a dangling symlink (to " in err and "gone" in err and "File exists" not in err
    err = _one_line_error(capsys, ["train", *SMOKE, f"run_dir={link / 'run'}"])  # on the way to it
    assert "is a dangling symlink (to " in err
    with pytest.raises(ConfigError, match="is a dangling symlink"):  # a config that did not come through harness.config too
        run_trial({**_cfg(tmp_path / "x"), "run_dir": str(link)})
    assert not (tmp_path / "gone").exists() and not (tmp_path / "x").exists()


# --- devices ------------------------------------------------------------------------------------------------------
def test_a_cuda_index_past_the_last_device_is_refused(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert resolve_device("cuda:0") == "cuda:0" and resolve_device("cuda") == "cuda"
    with pytest.raises(ConfigError, match=r"device='cuda:7': this machine has 1 CUDA device\(s\); allowed are cpu, cuda, cuda:0$"):
        resolve_device("cuda:7")
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    with pytest.raises(ConfigError, match=r"has 2 CUDA device\(s\); allowed are cpu, cuda, cuda:0, cuda:1$"):
        resolve_device("cuda:2")
    assert resolve_device("cuda:1") == "cuda:1"


def test_a_cuda_index_that_does_not_exist_is_refused_on_this_host(tmp_path, capsys):
    """No GPU: 'no CUDA device'; on a GPU host: the index past its last device. Either way before any file."""
    run_dir = tmp_path / "run"
    err = _one_line_error(capsys, ["train", *SMOKE, f"run_dir={run_dir}", "device=cuda:99"])
    assert ("this machine has" in err) if torch.cuda.is_available() else ("no CUDA device is available here" in err)
    assert not run_dir.exists()


# --- the copy of a shared run ---------------------------------------------------------------------------------------
def test_copy_run_gives_the_twin_every_file_and_its_own_config(tmp_path):
    source, twin = tmp_path / "a", tmp_path / "b"
    run_trial(_cfg(source))
    twin_cfg = _cfg(twin)
    meta = rundir.copy_run(source, twin, twin_cfg)
    for name in _meta(source)["manifest"]:
        if name != rundir.CONFIG:
            assert (twin / name).read_bytes() == (source / name).read_bytes(), name
    assert rundir.read_config(twin)["run_dir"] == str(twin) and meta["copied_from"] == str(source)
    assert rundir.verify_manifest(twin, _meta(twin)) == [] and status_of(_spec(twin)) == "finished"
    (source / rundir.METRICS).write_text("step\n")
    with pytest.raises(ConfigError, match=r"altered since it finished \(metrics.csv: sha256 differs"):
        rundir.copy_run(source, tmp_path / "c")
    assert not (tmp_path / "c").exists()


def test_earlier_attempts_come_only_with_a_checkpoint_to_resume_and_old_meta_says_it_is_partial(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    old = {"status": "interrupted", "commit": "a" * 40, "started": "2026-01-01T10:00:00+00:00"}  # written before attempts existed
    assert rundir.earlier_attempts(old, run_dir) == []  # no checkpoint: the next process starts from step 0, a new run
    (run_dir / rundir.CHECKPOINT).write_bytes(b"")
    (att,) = rundir.earlier_attempts(old, run_dir)
    assert att["commit"] == "a" * 40 and att["status"] == "interrupted" and "earlier attempt is not on disk" in att["note"]
    assert rundir.earlier_attempts({**old, "status": "finished"}, run_dir) == []
    dead = {"status": "running", "pid": 2**22 + 12345, "host": rundir.host_name(), "attempts": [{"commit": "b" * 40, "from_step": 0}]}
    (att,) = rundir.earlier_attempts(dead, run_dir)
    assert att["status"] == "interrupted"  # a dead pid's attempt ends as what it was, not "running"
    assert rundir.run_commits({"commit": "b" * 40, "attempts": [{"commit": "a" * 40}, {"commit": "b" * 40}, {"commit": "a" * 40}]}) == ["a" * 40, "b" * 40]
    assert rundir.run_commits(old) == ["a" * 40] and rundir.run_commits(None) == []


def test_an_attempt_names_its_slurm_job_as_squeue_does():
    from harness.run_meta import slurm_job_id

    assert slurm_job_id({}) is None
    assert slurm_job_id({"SLURM_JOB_ID": "812"}) == "812"
    assert slurm_job_id({"SLURM_JOB_ID": "815", "SLURM_ARRAY_JOB_ID": "812", "SLURM_ARRAY_TASK_ID": "3"}) == "812_3"
