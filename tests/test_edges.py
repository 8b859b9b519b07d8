"""The edges a new user meets, each refused where it lives (issue 34, items 4 and 5): every file a command reads goes
through the one-line error path (`error: ...`, exit 2, nothing written); clashes between a user's conf folder and the
shipped one are refused for every kind of file; sweep spaces are checked whole before any study, report or BUDGET stamp;
a launch of a sweep is recorded beside its study; a trial stopped by a full disk is printed as its record says.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

import algorithms
from harness import config as harness_config
from harness import experiment
from harness.__main__ import main as harness_main
from sweeps.__main__ import main as sweeps_main


def _snapshot(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): (p.stat().st_size if p.is_file() else -1) for p in sorted(root.rglob("*"))}


def refused(root: Path, capsys, main, argv: list[str]) -> str:
    """`main(argv)`: one `error:` line, exit 2, and nothing made or changed under `root`."""
    before = _snapshot(root)
    capsys.readouterr()
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1, (code, out, err)
    assert _snapshot(root) == before
    return err.strip()


@pytest.fixture
def conf(tmp_path, monkeypatch) -> Path:
    """A user's conf folder (`HARNESS_EXTRA_CONF`), empty."""
    folder = tmp_path / "conf"
    for sub in ("experiment", "reference", "algo", "env"):
        (folder / sub).mkdir(parents=True)
    monkeypatch.setenv(harness_config.EXTRA_CONF, str(folder))
    return folder


def experiment_yaml(conf: Path, name: str, **fields) -> Path:
    spec = {"title": f"{name}: return", "report": "returns", "envs": ["hopper"], "normalisation": "rl_zoo_pybullet",
            "variants": {"B": ["algo=td3"], "A": ["algo=ddpg"]},
            "claims": [{"id": "1", "text": "B beats A", "test": "rank", "metric": "score", "a": "B", "b": "A"}], **fields}
    path = conf / "experiment" / f"{name}.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def reproduce(target: str, out: Path) -> list[str]:
    return ["reproduce", target, "--budget", "smoke", "--out", out, "--dry-run"]


# --- every file a command reads: one line ------------------------------------------------------------------------------
def test_a_yaml_syntax_error_in_a_users_conf_folder_is_one_line_naming_the_file_and_where(conf, tmp_path, capsys):
    broken = conf / "experiment" / "broken.yaml"
    broken.write_text("title: [unclosed\nreport: returns\n")
    err = refused(tmp_path, capsys, harness_main, reproduce("fig2", tmp_path / "out"))  # every reproduce reads the catalogue
    assert err == (f"error: {broken}: not valid YAML: expected ',' or ']', but got ':' (line 2, column 7); allowed is a mapping of title, "
                   "report, variants, envs, claims ... (harness/experiment.py)")
    broken.unlink()
    (conf / "algo" / "mine.yaml").write_text("name: [mine\n")
    err = refused(tmp_path, capsys, harness_main, ["train", "algo=mine", "budget=smoke", "--cfg"])
    assert err.startswith(f"error: {conf / 'algo' / 'mine.yaml'}: not valid YAML: expected ',' or ']'") and "(line 2, column 1)" in err
    (conf / "algo" / "mine.yaml").unlink()
    (conf / "env" / "mine.yaml").write_text("env: {id: [x\n")
    err = refused(tmp_path, capsys, harness_main, ["train", "env=Pendulum-v1", "budget=smoke", "--cfg"])  # a gym id reads every env file
    assert err.startswith(f"error: {conf / 'env' / 'mine.yaml'}: not valid YAML: ") and "allowed is an env option" in err


def test_an_experiment_yaml_that_holds_a_list_is_one_line(conf, tmp_path, capsys):
    (conf / "experiment" / "listed.yaml").write_text("- title: x\n- report: returns\n")
    err = refused(tmp_path, capsys, harness_main, reproduce("fig2", tmp_path / "out"))
    assert err == (f"error: {conf / 'experiment' / 'listed.yaml'}: holds a list, not a mapping; allowed is a mapping of title, report, "
                   "variants, envs, claims ... (harness/experiment.py)")


@pytest.mark.parametrize("claim,message", [
    ({"a": "B", "b": 5}, "claims[0].b=5: allowed is a variant key (text) or {end: largest} / {end: smallest}"),
    ({"a": 1.5e-6, "b": "A"}, "claims[0].a=1.5e-06: allowed is a variant key (text) or {end: largest}"),
    ({"a": {"end": "middle"}, "b": "A"}, "claims[0].a={'end': 'middle'}: allowed is a variant key (text) or {end: largest}"),
    ({"a": "B"}, "claims[0]: has a but no b; a claim compares two sides: give both a and b"),
    ({"b": "A"}, "claims[0]: has b but no a; a claim compares two sides: give both a and b"),
    ({"a": "B", "b": "A", "a_base": "A"}, "claims[0]: has a_base but no b_base; a claim compares two sides: give both a_base and b_base"),
    ({"a": "B", "b": "A", "id": None}, "claims[0]: has no id; every entry of claims names itself (id, text)"),
])
def test_a_claim_whose_side_is_not_a_side_is_one_line_naming_the_file_and_the_key(conf, tmp_path, capsys, claim, message):
    path = experiment_yaml(conf, "mine", claims=[{"id": "1", "text": "B beats A", "test": "rank", "metric": "score", **claim}])
    err = refused(tmp_path, capsys, harness_main, reproduce("mine", tmp_path / "out"))
    assert err.startswith(f"error: {experiment.shown(path)}: {message}"), err


def test_claims_that_are_not_a_list_are_one_line(conf, tmp_path, capsys):
    path = experiment_yaml(conf, "mine", claims={"id": "1"})
    err = refused(tmp_path, capsys, harness_main, reproduce("mine", tmp_path / "out"))
    assert err.startswith(f"error: {experiment.shown(path)}: claims: holds dict {{'id': '1'}}; allowed is a list of claims"), err


def test_a_registered_algorithm_without_a_yaml_is_said_to_be_just_that(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(algorithms.REGISTRY, "mine", algorithms.REGISTRY["td3"])  # what a plugin's register() does
    err = refused(tmp_path, capsys, harness_main, ["train", "algo=mine", "budget=smoke", "--cfg"])
    assert err.startswith("error: algo='mine': registered (ALGORITHMS_PLUGINS) but has no config yaml, so its keys have no values; add "
                          "algo/mine.yaml (name: mine and every key of its Config) to a folder named in HARNESS_EXTRA_CONF"), err
    assert "unknown algo" not in err
    err = refused(tmp_path, capsys, harness_main, ["train", "algo=td4", "budget=smoke", "--cfg"])
    assert err.startswith("error: algo='td4': unknown algo; known are ")


# --- clashes with the shipped conf folder, for every kind ----------------------------------------------------------------
def test_a_reference_with_a_shipped_ones_name_is_refused_naming_both_files(conf, tmp_path, capsys):
    mine = conf / "reference" / "rl_zoo_pybullet.yaml"
    mine.write_text("high: {hopper: 1.0}\n")
    err = refused(tmp_path, capsys, harness_main, reproduce("fig2", tmp_path / "out"))
    assert err == (f"error: HARNESS_EXTRA_CONF: {mine} defines reference 'rl_zoo_pybullet', which "
                   f"{harness_config.CONF_DIR / 'reference' / 'rl_zoo_pybullet.yaml'} already defines; rename one")
    mine.rename(conf / "reference" / "mine.yaml")
    assert experiment.reference_path("mine") == conf / "reference" / "mine.yaml"
    assert experiment.reference("rl_zoo_pybullet").high.hopper != 1.0


# --- sweep spaces: checked whole before any file ------------------------------------------------------------------------
SPACE = """\
title: mine
base: [{base}]
key: {key}
{dist}
"""
BASE = "algo=multi_td3, algo.n_heads=2"


@pytest.mark.parametrize("base,key,dist,message", [
    (BASE, "algo.nosuch", "float: {low: 0.1, high: 0.5}", "key: algo.nosuch: unknown key; allowed here are actor_lr, batch_size"),
    (BASE, "algo.betta", "float: {low: 0.1, high: 0.5}", "key: algo.betta: unknown key; did you mean algo.beta? allowed here are"),
    ("algo.tau=0.01", "algo", "grid: [1, 2]", "key: algo: a group of keys, not a value; allowed are the keys in it: algo.name, "),
    (BASE, "seed", "grid: [1, 2]", "key: seed: set per run by the sweep (use --seeds N), so it cannot be swept; allowed is a config key "
                                   "the sweep does not set itself"),
    (BASE, "env.id", "grid: [1, 2]", "key: env.id: set by the sweep (use --env NAME), so it cannot be swept"),
    (BASE, "algo.n_heads", "grid: [1, 3]", "key: algo.n_heads is also set by base (algo.n_heads=2): the swept value would replace it in "
                                           "every run; allowed is a key base does not set (remove algo.n_heads=2 from base)"),
    ("algo=multi_td3", "algo.n_heads", "grid: [1, 0]", "algo.n_heads=0, a value of the sweep: algo.n_heads=0: allowed is a whole number >= 1"),
    ("algo=multi_td3", "algo.beta", "float: {low: 1.0e-9, high: 1.0e-2, log: true}\nfirst: [-1.0]",
     "algo.beta=-1.0, a value of the sweep: algo.beta=-1.0: allowed is a number >= 0"),
])
def test_a_sweep_space_is_checked_whole_before_any_study_report_or_stamp(tmp_path, capsys, base, key, dist, message):
    space = tmp_path / "space.yaml"
    space.write_text(SPACE.format(base=base, key=key, dist=dist))
    out = tmp_path / "out"
    err = refused(tmp_path, capsys, sweeps_main, [space, "--budget", "smoke", "--out", out, "--trials", "2"])
    assert err.startswith(f"error: {space}: {message}"), err
    assert not out.exists()  # no study, no report, no BUDGET stamp


def test_continuing_a_study_with_other_settings_is_refused_before_any_stamp(tmp_path, capsys):
    from sweeps.__main__ import parse, settings_from
    from sweeps.study import prepare_study

    studies = tmp_path / "studies"
    prepare_study(settings_from(parse(["beta", "--budget", "smoke", "--studies", str(studies), "--out", str(tmp_path / "first")])))
    fresh = tmp_path / "fresh"
    err = refused(tmp_path, capsys, sweeps_main, ["beta", "--budget", "smoke", "--studies", studies, "--out", fresh, "--seeds", "2"])
    assert "the stored study was made with seeds 1, this command gives 2 (--seeds)" in err and not fresh.exists()


def test_a_report_path_in_the_way_is_refused_before_the_sweep(tmp_path, capsys):
    out = tmp_path / "out"
    (out / "sweeps").mkdir(parents=True)
    (out / "sweeps" / "beta-hopper-smoke.csv").mkdir()
    err = refused(tmp_path, capsys, sweeps_main, ["beta", "--budget", "smoke", "--out", out])
    assert "beta-hopper-smoke.csv is a folder, where the report writes a file" in err and not (out / "studies").exists()


# --- a sweep's launches are recorded beside its study ----------------------------------------------------------------------
def test_a_sweep_launch_is_recorded_beside_its_study(tmp_path, monkeypatch):
    import sweeps.__main__ as sweeps_cli
    from harness import provenance
    from sweeps.study import prepare_study

    argv = ["beta", "--budget", "smoke", "--studies", str(tmp_path / "studies"), "--out", str(tmp_path / "out")]
    settings = sweeps_cli.settings_from(sweeps_cli.parse(argv))
    (tmp_path / "studies").mkdir()  # claimed (stamped) by `run` before it launches
    monkeypatch.setattr(provenance, "git_commit", lambda: "c0ffee")
    monkeypatch.setattr(sweeps_cli, "launch", prepare_study)  # the study made, no worker started
    sweeps_cli.recorded_launch(settings, "python -m sweeps " + " ".join(argv), argv)

    def stop(settings):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweeps_cli, "launch", stop)
    with pytest.raises(KeyboardInterrupt):
        sweeps_cli.recorded_launch(settings, "python -m sweeps again", ["again"])
    record = json.loads((tmp_path / "studies" / "beta-hopper-smoke.json").read_text())
    first, second = record["history"]
    assert first["command"] == "python -m sweeps " + " ".join(argv) and first["argv"] == argv and first["cwd"] == str(Path.cwd())
    assert first["status"] == "finished" and first["commit"] == "c0ffee" and first["host"] and isinstance(first["pid"], int)
    assert first["started"] and first["finished"] and first["trials_finished"] == 0 and first["storage"] == settings.storage
    assert second["status"] == "interrupted" and second["argv"] == ["again"]


# --- a trial a full disk stopped is printed as its record says ------------------------------------------------------------
def test_an_unfinished_trial_is_printed_in_its_records_words(tmp_path, capsys):
    from harness.plan import Plan
    from harness.reproduce import print_unfinished
    from harness.runner import TrialSpec

    specs = [TrialSpec(f"fig2/hopper/td3/seed{i}", "fig2", "TD3", "hopper", i, {"run_dir": str(tmp_path / f"s{i}")}) for i in range(3)]
    for spec, meta in zip(specs, [{"status": "interrupted"}, {"status": "running", "pid": 1 << 30}, {"status": "failed"}]):
        spec.run_dir.mkdir()
        (spec.run_dir / "meta.json").write_text(json.dumps(meta))
    plan = Plan("fig2", "smoke", tmp_path, 1, "loky", None, "reproduce", trials=specs)
    rows = [{"trial_id": s.trial_id, "status": "failed", "error": "OSError: [Errno 28] No space left on device"} for s in specs]
    assert len(print_unfinished(plan, rows)) == 3
    err = capsys.readouterr().err.splitlines()
    assert err == ["INTERRUPTED fig2/hopper/td3/seed0: OSError: [Errno 28] No space left on device",
                   "INTERRUPTED fig2/hopper/td3/seed1: OSError: [Errno 28] No space left on device",  # its end never written
                   "FAILED fig2/hopper/td3/seed2: OSError: [Errno 28] No space left on device"]


def test_two_launches_in_one_second_of_one_process_are_two_entries(tmp_path, monkeypatch):
    """A sitting is known by its id, not by (pid, started): two commands started in the same second by one process (a test,
    a notebook) each keep their entry, and each id is unique."""
    from harness import history

    monkeypatch.setattr(history, "_now", lambda: "2026-12-23T21:00:00Z")
    a = history.Sitting(tmp_path, "fig2", "first", 1)
    b = history.Sitting(tmp_path, "fig2", "second", 1)
    a.end("finished", [], 0)
    entries = b.end("interrupted", [], 0)
    assert [(h["command"], h["status"]) for h in entries] == [("first", "finished"), ("second", "interrupted")]
    assert a.id != b.id and a.id.rsplit(":", 1)[0] == b.id.rsplit(":", 1)[0]
