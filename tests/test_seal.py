"""The seal, and the check every reader applies whatever a run's status says (issue 34, items 4 and 6).

- evaluate checks the record whatever the status word says: a meta.json whose seal no longer holds is refused as altered
  (a finished run's status edited by hand turns no check off, and its re-saved agent.pt is never called a finished run);
  an agent.pt that no seal covers is never evaluated beside a meta.json of another status; an unknown word is named;
- the seal is unkeyed (sha256) by default; with HARNESS_SEAL_KEY it is HMAC-SHA256 and says so, a seal recomputed
  without the key does not verify, and a seal this environment cannot check is refused as such, not called altered;
- every committed meta.json and profile under reports/ verifies as before (unkeyed).

The runs here are written by hand (a real agent.pt, config and seal; no training), so the file takes seconds.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
import yaml

import algorithms
from algorithms.config import ConfigError
from harness import config as harness_config
from harness import rundir, timing
from harness.__main__ import main
from harness.agent_file import save_agent
from harness.envs import make_env
from harness.records import load_record
from harness.status import ALTERED, FINISHED

REPO = Path(__file__).resolve().parents[1]
ENV = "Pendulum-v1"


def _config(run_dir: Path) -> dict:
    cfg = harness_config.load(["algo=td3", f"env={ENV}", "budget=smoke", "progress=false", "algo.hidden=[8,8]", f"run_dir={run_dir}"])
    return harness_config.to_container(cfg)


def _agent(path: Path, cfg: dict, seed: int = 0) -> None:
    env = make_env(ENV)
    try:
        agent = algorithms.make("td3", env.observation_space, env.action_space, cfg["algo"], seed)
        save_agent(path, agent, cfg, env.observation_space, env.action_space)
    finally:
        env.close()


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished run's record as a trial writes it: config, CSVs, agent.pt, and meta.json with its manifest and seal."""
    run_dir = tmp_path_factory.mktemp("seal") / "run"
    run_dir.mkdir()
    cfg = _config(run_dir)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    (run_dir / "evaluations.csv").write_text("step,mean_return,std_return\n0,-1200.0,0.0\n300,-1100.0,0.0\n")
    (run_dir / "metrics.csv").write_text("step,critic_loss\n50,1.0\n")
    _agent(run_dir / "agent.pt", cfg)
    meta = {"status": FINISHED, "seed": 0, "algo": "td3", "env": ENV, "steps": 300, "commit": "abc", "wall_time_s": 1.0,
            "diverged": None, "manifest": rundir.manifest_of(run_dir)}
    (run_dir / "meta.json").write_text(json.dumps(rundir.sealed(meta)))
    return run_dir


def _copy(run: Path, to: Path, **meta_changes) -> Path:
    shutil.copytree(run, to)
    if meta_changes:
        meta = json.loads((to / "meta.json").read_text())
        meta.update(meta_changes)
        (to / "meta.json").write_text(json.dumps({k: v for k, v in meta.items() if v is not _DROP}))
    return to


_DROP = object()


def evaluate(run: Path, capsys) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = main(["evaluate", str(run), "--episodes", "1", "--max-steps", "5"])
    out, err = capsys.readouterr()
    return rc, out, err


def refused(run: Path, capsys, pattern: str) -> str:
    rc, out, err = evaluate(run, capsys)
    assert rc == 2 and out == "" and err.startswith("error: ") and err.count("\n") == 1, (rc, out, err)
    assert re.search(pattern, err), err
    return err


# --- evaluate: the record is checked whatever its status says ------------------------------------------------------
def test_a_sealed_finished_run_is_evaluated_as_a_finished_run(finished, capsys):
    rc, out, err = evaluate(finished, capsys)
    assert rc == 0, err
    assert "finished run, agent.pt at step 300" in out


@pytest.mark.parametrize("status", ["running", "interrupted", "failed", "stopped", "done"])
def test_a_finished_runs_status_edited_by_hand_is_refused_as_altered(finished, tmp_path, capsys, status):
    """The seal covers the status: whatever word replaces `finished`, meta.json no longer gives its seal."""
    edited = _copy(finished, tmp_path / "edited", status=status)
    _agent(edited / "agent.pt", _config(edited), seed=7)  # a re-saved agent.pt: only the checks can tell
    refused(edited, capsys, r"edited: not as the run left it \(meta.json: its fields no longer give its seal")


def test_an_unsealed_agent_beside_a_meta_json_of_another_status_is_not_evaluated(finished, tmp_path, capsys):
    """Status edited, seal and manifest removed too: an agent.pt no seal covers, and no checkpoint, is refused, never called
    a finished run."""
    stripped = _copy(finished, tmp_path / "stripped", status="interrupted", seal=_DROP, manifest=_DROP)
    refused(stripped, capsys, r"stripped: agent.pt beside a meta.json that says 'interrupted', and no checkpoint.pt: not a finished "
            r"run's record")
    manifest_only = _copy(finished, tmp_path / "manifest_only", status="running", seal=_DROP)
    refused(manifest_only, capsys, r"not as the run left it \(meta.json: holds a manifest but no seal")


def test_an_unknown_status_is_named_as_unknown(finished, tmp_path, capsys):
    unknown = _copy(finished, tmp_path / "unknown", status="done", seal=_DROP, manifest=_DROP)
    refused(unknown, capsys, r"unknown/meta.json: status 'done' is unknown; this harness writes running, finished, failed, "
            r"interrupted, stopped")
    none = _copy(finished, tmp_path / "none", status=_DROP, seal=_DROP, manifest=_DROP)
    refused(none, capsys, r"none/meta.json: has no status; this harness writes running, finished")


def test_a_report_reads_a_status_edited_by_hand_as_altered(finished, tmp_path):
    edited = _copy(finished, tmp_path / "edited", status="interrupted")
    rec = load_record(edited)
    assert rec.status == ALTERED and not rec.counted and rec.flagged
    assert rec.problems == ["meta.json: its fields no longer give its seal (a field edited, added or removed after it was sealed?)"]
    assert load_record(finished).counted


# --- the keyed seal -----------------------------------------------------------------------------------------------------
META = {"status": FINISHED, "seed": 0, "algo": "td3", "env": ENV, "wall_time_s": 1.0, "manifest": {}}


def test_the_seal_is_an_unkeyed_sha256_unless_a_key_is_set(monkeypatch):
    plain = rundir.sealed(META)
    assert set(plain) == {*META, "seal"} and rundir.seal_problem(plain) is None
    monkeypatch.setenv("HARNESS_SEAL_KEY", "lab key")
    keyed = rundir.sealed(META)
    assert keyed["seal_kind"] == "hmac-sha256" and keyed["seal_key_id"] == rundir.key_id(b"lab key") and keyed["seal"] != plain["seal"]
    assert rundir.seal_problem(keyed) is None
    assert rundir.verify_manifest(Path("/nonexistent"), keyed)[0].startswith("meta.json: its manifest does not cover config.yaml")


def test_a_seal_recomputed_without_the_key_fails_verification(monkeypatch):
    monkeypatch.setenv("HARNESS_SEAL_KEY", "lab key")
    keyed = rundir.sealed(META)
    forged = {**keyed, "wall_time_s": 0.5}
    monkeypatch.delenv("HARNESS_SEAL_KEY")
    resealed = rundir.sealed(forged)  # what anyone can do without the key: an unkeyed seal over the edited fields
    sha_in_keyed_clothes = {**forged, "seal": rundir.meta_digest(forged)}  # the sha256 of the fields, kind fields kept
    monkeypatch.setenv("HARNESS_SEAL_KEY", "lab key")
    with pytest.raises(ConfigError, match=r"meta.json: its seal is unkeyed \(a sha256 anyone can recompute\), and HARNESS_SEAL_KEY is set"):
        rundir.verify_manifest(Path("/nonexistent"), resealed)
    assert rundir.seal_problem(sha_in_keyed_clothes) == ("meta.json: its fields no longer give its seal (a field edited, added or "
                                                         "removed after the run finished?)")
    assert rundir.seal_problem({**keyed, "wall_time_s": 0.5}) is not None and rundir.seal_problem(keyed) is None


def test_a_seal_this_environment_cannot_check_is_said_so_not_called_altered(monkeypatch):
    monkeypatch.setenv("HARNESS_SEAL_KEY", "lab key")
    keyed = rundir.sealed(META)
    monkeypatch.delenv("HARNESS_SEAL_KEY")
    with pytest.raises(ConfigError, match=r"its seal is keyed \(hmac-sha256, with the key in HARNESS_SEAL_KEY\), and HARNESS_SEAL_KEY is "
                                          r"not set here, so it cannot be checked"):
        rundir.seal_problem(keyed)
    monkeypatch.setenv("HARNESS_SEAL_KEY", "another key")
    with pytest.raises(ConfigError, match=r"sealed with another key than this HARNESS_SEAL_KEY \(key id '[0-9a-f]{16}', this key's "):
        rundir.seal_problem(keyed)
    with pytest.raises(ConfigError, match=r"seal_kind='rot13': not a seal this harness writes; allowed are hmac-sha256"):
        rundir.seal_problem({**keyed, "seal_kind": "rot13"})


def test_evaluate_under_a_key_checks_a_keyed_run_and_refuses_an_unkeyed_one_in_one_line(finished, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HARNESS_SEAL_KEY", "lab key")
    refused(finished, capsys, r"error: \S*/run/meta.json: its seal is unkeyed")
    keyed = _copy(finished, tmp_path / "keyed")
    (keyed / "meta.json").write_text(json.dumps(rundir.sealed(json.loads((keyed / "meta.json").read_text()))))
    rc, out, err = evaluate(keyed, capsys)
    assert rc == 0 and "finished run" in out, err
    monkeypatch.delenv("HARNESS_SEAL_KEY")
    refused(keyed, capsys, r"its seal is keyed .* HARNESS_SEAL_KEY is not set here")


def test_a_keyed_profile_verifies_under_its_key_only(tmp_path, monkeypatch):
    cfg = {"algo": {"name": "td3"}}
    profile = {"config": cfg, "training_ms": {"mean": 1.0, "std": 0.1, "median": 1.0}, "inference_ms": {"mean": 0.1, "std": 0.0, "median": 0.1}}
    path = tmp_path / "profile.json"
    monkeypatch.setenv("HARNESS_SEAL_KEY", "lab key")
    path.write_text(json.dumps(rundir.sealed(profile)))
    assert timing.read_profile(path, cfg)["training_ms"]["mean"] == 1.0
    path.write_text(json.dumps({**json.loads(path.read_text()), "training_ms": {"mean": 0.5, "std": 0.1, "median": 0.5}}))
    with pytest.raises(ConfigError, match=r"profile.json: its fields no longer give its seal \(a field edited, added or removed after it "
                                          r"was written\?\); delete it"):
        timing.read_profile(path, cfg)


def test_every_committed_record_verifies_unkeyed_as_before():
    """The committed runs and profiles were sealed before keyed seals existed: each still verifies (no key set)."""
    metas = sorted((REPO / "reports").rglob("meta.json"))
    assert metas
    for path in metas:
        meta = json.loads(path.read_text())
        if meta.get("status") == FINISHED:
            assert "seal_kind" not in meta and rundir.seal_problem(meta) is None, path
    for path in sorted((REPO / "reports").rglob("profile*.json")):
        assert rundir.seal_problem(json.loads(path.read_text()), str(path)) is None, path
