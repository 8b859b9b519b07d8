"""One status vocabulary (`harness.status`): every module says a run's status in its words, a zombie is dead, and the
planner and the records name each state on disk with one of them."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness import status
from harness.records import load_record
from harness.rundir import CHECKPOINT, CONFIG, META
from harness.runner import TrialSpec, status_of
from harness.status import pid_alive

ROOT = Path(__file__).resolve().parents[1]
WORDS = set(status.WRITTEN) | set(status.READ)


def _literal_status_words(path: Path, root: Path = ROOT) -> list[str]:
    """Places in a module where a status word is spelled as a literal: compared, a `.get("status", default)`, returned,
    or given as `status=` or a dict's "status"."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        consts = []
        if isinstance(node, ast.Compare):
            for side in [node.left, *node.comparators]:
                elts = side.elts if isinstance(side, (ast.Tuple, ast.List, ast.Set)) else [side]
                consts += [e for e in elts if isinstance(e, ast.Constant)]
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "get" and len(node.args) == 2:
            if isinstance(node.args[0], ast.Constant) and node.args[0].value == "status" and isinstance(node.args[1], ast.Constant):
                consts.append(node.args[1])
        elif isinstance(node, ast.Return) and isinstance(node.value, ast.Constant):
            consts.append(node.value)
        elif isinstance(node, ast.keyword) and node.arg == "status" and isinstance(node.value, ast.Constant):
            consts.append(node.value)
        elif isinstance(node, ast.Dict):
            consts += [v for k, v in zip(node.keys, node.values) if isinstance(k, ast.Constant) and k.value == "status"
                       and isinstance(v, ast.Constant)]
        found += [f"{path.relative_to(root)}:{c.lineno} {c.value!r}" for c in consts if c.value in WORDS]
    return found


def test_no_module_spells_a_status_word_of_its_own():
    """A status is compared against `harness.status`'s constants only: a new word, or a word spelled another way, cannot
    slip into one module unseen."""
    modules = [p for d in ("harness", "sweeps") for p in sorted((ROOT / d).rglob("*.py")) if p.name != "status.py"]
    assert len(modules) > 30
    assert [hit for p in modules for hit in _literal_status_words(p)] == []


def test_the_scan_sees_a_literal_status_word(tmp_path):
    """The scan above is not blind: it finds each form it looks for."""
    (tmp_path / "m.py").write_text('if s == "finished" or s in ("altered", "x"):\n    meta.get("status", "running")\n'
                                   'def f():\n    g(status="failed", row={"status": "stopped"})\n    return "resumable"\n')
    hits = _literal_status_words(tmp_path / "m.py", tmp_path)
    assert sorted(h.split(" ", 1)[1] for h in hits) == sorted(["'finished'", "'altered'", "'running'", "'failed'", "'stopped'",
                                                                "'resumable'"])


def test_a_zombie_is_dead():
    """A child that has exited but was never reaped still answers `kill -0`; it is not alive."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    for _ in range(200):
        state = Path(f"/proc/{child.pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        if state == "Z":
            break
        time.sleep(0.05)
    else:
        pytest.fail("the child never became a zombie")
    try:
        assert not pid_alive(child.pid)
    finally:
        child.wait()
    me = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        assert pid_alive(me.pid)
    finally:
        me.kill()
        me.wait()


def _spec(run_dir: Path, config: dict) -> TrialSpec:
    return TrialSpec(trial_id="t", experiment="e", variant="v", env="env", seed=0, config={**config, "run_dir": str(run_dir)})


@pytest.mark.parametrize(
    "meta, checkpoint, other_config, expected",
    [
        (None, False, False, status.MISSING),
        ({"status": "running", "pid": 2**22 + 4321}, False, False, status.INTERRUPTED),
        ({"status": "running", "pid": 2**22 + 4321}, True, False, status.RESUMABLE),
        ({"status": "failed"}, False, False, status.FAILED),
        ({"status": "stopped"}, False, False, status.STOPPED),
        ({}, False, False, status.UNKNOWN),
        ({"status": "failed"}, False, True, status.STALE),
        ({"status": "finished"}, False, False, status.NOT_COUNTED),  # no evaluations.csv: its files are not whole
    ],
)
def test_planner_and_records_name_each_state_in_the_vocabulary(tmp_path, meta, checkpoint, other_config, expected):
    import yaml

    config = {"seed": 0, "total_steps": 10, "algo": {"name": "td3"}, "env": {"id": "X-v0"}}
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    if meta is not None:
        (run_dir / META).write_text(json.dumps(meta))
        stored = {**config, "run_dir": str(run_dir)}
        (run_dir / CONFIG).write_text(yaml.safe_dump({**stored, "seed": 1} if other_config else stored))
    if checkpoint:
        (run_dir / CHECKPOINT).write_bytes(b"")
    assert status_of(_spec(run_dir, config)) == expected
    assert load_record(run_dir, {**config, "run_dir": str(run_dir)}).status in WORDS


# --- the lease: a run on another host is checked by how recently its holder renewed its lock -------------------------
def test_a_run_on_another_host_is_running_while_its_lease_is_renewed_and_interrupted_once_it_lapses(tmp_path):
    import os
    import time

    from harness import rundir
    from harness.status import LEASE_S, LOCK_FILE, effective_status

    assert LOCK_FILE == rundir.LOCK
    meta = {"status": "running", "host": "a-lost-node", "pid": 1, "started": "2026-01-01T00:00:00+00:00"}
    assert effective_status(meta) == "running"  # no run dir: nothing to check from here
    assert effective_status(meta, tmp_path) == "interrupted"  # no lock file: nobody holds it
    lock = tmp_path / LOCK_FILE
    lock.write_text("host a-lost-node pid 1\n")
    assert effective_status(meta, tmp_path) == "running"  # just renewed
    old = time.time() - LEASE_S - 5
    os.utime(lock, (old, old))
    assert effective_status(meta, tmp_path) == "interrupted"  # not renewed for longer than the lease: its node is gone
    assert effective_status({**meta, "status": "finished"}, tmp_path) == "finished"


def test_the_run_lock_names_its_holder_and_renews_its_lease_while_held(tmp_path, monkeypatch):
    import os
    import threading
    import time

    from harness import run_claim
    from harness.status import LOCK_FILE, host_name

    monkeypatch.setattr(run_claim, "LEASE_BEAT_S", 0.05)
    monkeypatch.setenv("SLURM_JOB_ID", "4711")
    lock = tmp_path / "run" / LOCK_FILE
    with run_claim.run_lock(tmp_path / "run"):
        assert lock.read_text() == f"host {host_name()} pid {os.getpid()} (Slurm job 4711)\n"
        os.utime(lock, (1.0, 1.0))
        deadline = time.monotonic() + 10
        while lock.stat().st_mtime < 10 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert time.time() - lock.stat().st_mtime < 5  # renewed by the holder's heartbeat
    assert not [t for t in threading.enumerate() if t.name == "run-lease"]  # the heartbeat ends with the lock
    os.utime(lock, (1.0, 1.0))
    time.sleep(0.2)
    assert lock.stat().st_mtime == 1.0  # nobody renews a lock that is not held
