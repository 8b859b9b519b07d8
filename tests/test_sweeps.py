"""Optuna sweeps end to end at the smoke budget: report, objective, SIGKILL and resume, two workers, bad input; sweeps as
yaml spaces (a new one over another algorithm's key), what a stored study was made with, run dirs found from anywhere."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml

from algorithms.config import ConfigError
from tests.conftest import default_sigint

ROOT = Path(__file__).resolve().parent.parent


# Small networks and buffers in every trial: what these tests check is the sweep's bookkeeping, not what a 256-wide net
# learns in 300 steps, and a trial then costs a third of the CPU time. Tests that count completed trials switch the median
# pruner off: whether it prunes a trial depends on the returns that trial happens to reach.
SMALL = ("algo.hidden=[16,16]", "algo.buffer_size=1000")
UNPRUNED = ("--pruner", "none", *SMALL)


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


def last5_from_csv(run_dir: str, studies: Path) -> float:
    """The objective of one seed from its own files; a trial stores its run dirs relative to the studies folder."""
    assert not Path(run_dir).is_absolute() and Path(run_dir).parts[0] != "studies", run_dir
    ev = pd.read_csv(studies / run_dir / "evaluations.csv")
    return float(ev["mean_return"].tail(5).mean())


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_beta_sweep_writes_report_and_objective_matches_evaluations(tmp_path):
    res = run_sweep(tmp_path, "beta", "--seeds", "2", *UNPRUNED)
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
        expected = sum(last5_from_csv(d, tmp_path / "studies") for d in dirs) / len(dirs)
        assert t.value == pytest.approx(expected, rel=1e-12, abs=1e-9)
        assert f"| {t.number} | {t.user_attrs['beta']:g} | {t.value:.1f} |" in report
    best = max(done, key=lambda t: t.value)
    assert f"**{best.value:.1f}**" in report


def _training(studies: Path) -> bool:
    """A seed run is inside its training: its meta.json says running and it has logged a step (its `progress` file)."""
    for meta in studies.glob("*/runs/*/seed*/meta.json"):
        try:
            if json.loads(meta.read_text()).get("status") == "running" and (meta.parent / "progress").exists():
                return True
        except (OSError, ValueError):  # between its creation and its first whole write
            pass
    return False


def _wait_for_complete_and_running(db: Path, proc, timeout: float = 600) -> None:
    """Until one trial is complete and the next is inside its training (then return at once: a fixed wait there could
    outlast a small trial, and the whole study)."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the sweep exited early ({proc.returncode})")
        if db.exists():
            try:
                rows = [r[0] for r in sqlite3.connect(db, timeout=30).execute("SELECT state FROM trials ORDER BY number")]
            except sqlite3.OperationalError:
                rows = []
            if rows.count("COMPLETE") >= 1 and "RUNNING" in rows and _training(db.parent):
                return
        time.sleep(0.05)
    pytest.fail("the sweep never had a complete and a running trial")


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_sigkill_mid_study_then_rerun_keeps_completed_and_reaches_count(tmp_path):
    args = ("beta", "--trials", "3", "--heartbeat", "1", *UNPRUNED)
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
    args = ("beta", "--trials", "3", "--heartbeat", "1", *UNPRUNED)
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
    res = run_sweep(tmp_path, "n", "--trials", "3", "--workers", "2", *SMALL)
    assert res.returncode == 0, res.stderr[-2000:]
    study = load(tmp_path, "n-hopper-smoke")
    numbers = [t.number for t in study.trials]
    assert len(numbers) == len(set(numbers))
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert sorted(t.params["n_heads"] for t in done) == [1, 2, 5]  # the grid's first three points, each once
    assert len(done) == 3
    assert "| 5 |" in (tmp_path / "out" / "sweep_n.md").read_text().split("## All trials")[1]

    res = run_sweep(tmp_path, "n", "--trials", "2", *SMALL)  # fewer than done: nothing runs, nothing is lost
    assert res.returncode == 0, res.stderr[-2000:]
    assert sorted(t.params["n_heads"] for t in load(tmp_path, "n-hopper-smoke").trials if t.state.name == "COMPLETE") == [1, 2, 5]


def test_the_median_pruner_stops_a_trial_below_the_median_after_the_warm_up_and_none_never_does(tmp_path):
    """What `--pruner` switches (the sweep tests above that count completed trials run with it off): after two finished
    trials, a trial whose running objective is below their median at the same step is pruned once past half of the
    budget's steps (smoke: 300, so from step 150), and never with `none`."""
    import optuna

    from sweeps.__main__ import parse, settings_from
    from sweeps.study import TrialWriter, make_pruner

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    for pruner, pruned in (("median", True), ("none", False)):
        settings = settings_from(parse(["beta", "--budget", "smoke", "--pruner", pruner, "--studies", str(tmp_path / "s"),
                                        "--out", str(tmp_path / "o")]))
        study = optuna.create_study(direction="maximize", pruner=make_pruner(settings))
        for value in (100.0, 110.0):
            done = study.ask()
            for step in (100, 200, 300):
                done.report(value, step)
            study.tell(done, value)
        writer = TrialWriter(study.ask())
        assert not writer.report(0.0, 100)  # inside the warm-up: never pruned
        assert bool(writer.report(50.0, 200)) is pruned  # below the median (105) at step 200
        assert bool(writer.report(50.0, 200)) is pruned and writer.reported == {100, 200}  # a step reported twice is kept once


@pytest.mark.parametrize("args, key", [
    (("beta", "--trials", "0"), "--trials=0"),
    (("gamma",), "sweep='gamma'"),
    (("beta", "--beta-range", "1e-2", "1e-9"), "--beta-range"),
    (("n", "--trials", "6"), "--trials=6"),
    (("beta", "--storage", "postgresql://nobody@127.0.0.1:9/none"), "--storage="),
    (("beta", "--storage", "sqlite:////proc/no/such/dir/x.db"), "--storage="),
    (("beta", "--env", "nosuchenv"), "env"),
])
def test_bad_input_one_line_exit_2_no_study(tmp_path, monkeypatch, capsys, args, key):
    """In this process (`sweeps.__main__.main`'s return is the command's exit code: the next test runs one as a user
    does), so that seven refusals cost no seven interpreter starts."""
    from sweeps.__main__ import main

    monkeypatch.chdir(tmp_path)
    assert main(sweep_cmd(tmp_path, *args)[3:]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and key in lines[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_refusal_is_exit_2_and_one_line_from_the_command_itself(tmp_path):
    res = run_sweep(tmp_path, "beta", "--trials", "0", timeout=120)
    assert res.returncode == 2 and res.stderr.strip().splitlines() == [res.stderr.strip()], res.stderr
    assert res.stderr.startswith("error: --trials=0") and not list(tmp_path.iterdir())


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_failing_trials_are_marked_failed_with_their_error_and_the_study_goes_on(tmp_path):
    res = run_sweep(tmp_path, "beta", "--trials", "2", "--env", "tests.faulty_envs:Raises-v0", "total_steps=200", "algo.hidden=[16,16]")
    assert res.returncode == 1, res.stderr[-2000:]  # failures make the exit code non-zero, after the study is done
    study = load(tmp_path, "beta-tests.faulty_envs:Raises-v0-smoke")
    assert states(study) == ["FAIL", "FAIL"]  # both requested trials ran; the first failure did not stop the study
    assert all("injected failure" in t.user_attrs["error"] for t in study.trials)
    report = (tmp_path / "out" / "sweep_beta.md").read_text()
    assert report.count("injected failure") == 2 and "No trial completed." in report


# --- sweeps are data -----------------------------------------------------------------------------------------------
TAU_SPACE = """\
title: Target smoothing tau (TD3)
help: TD3, tau over a two-point grid.
base: [algo=td3]
key: algo.tau
grid: [0.005, 0.02]
axis: {label: tau (Polyak step), scale: linear}
"""


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_a_sweep_over_another_algorithms_key_is_one_yaml_file_and_its_report_finds_its_runs_from_anywhere(tmp_path):
    """A space file outside the package (TD3's tau, a 2-point grid; no trial count in the budget for it) sweeps at the
    smoke budget; its report's axis is tau; each run trained with its trial's tau; a report rendered from another working
    directory, with relative paths, finds every run."""
    (tmp_path / "tau.yaml").write_text(TAU_SPACE)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "sweeps", "tau.yaml", "--budget", "smoke", "--studies", "studies", "--out", "out", *SMALL]
    res = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    study = load(tmp_path, "tau-hopper-smoke")
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert sorted(t.params["tau"] for t in done) == [0.005, 0.02]  # the whole grid: the budget names no count for `tau`
    for t in done:
        (run_dir,) = t.user_attrs["run_dirs"]
        cfg = yaml.safe_load((tmp_path / "studies" / run_dir / "config.yaml").read_text())
        assert cfg["algo"]["name"] == "td3" and cfg["algo"]["tau"] == t.params["tau"]
    report = (tmp_path / "out" / "sweep_tau.md").read_text()
    assert "# Sweep: Target smoothing tau (TD3)" in report and "- swept: `algo.tau`, the grid 0.005, 0.02, each point once" in report
    assert "| # | tau | objective |" in report and "Best tau = **" in report
    assert (tmp_path / "out" / "figures" / "sweep_tau.png").stat().st_size > 1000
    assert "- seed runs: 2 (2 finished, 0 failed, 0 missing" in report

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    cmd = [sys.executable, "-m", "sweeps", "../tau.yaml", "--budget", "smoke", "--studies", "../studies", "--out", "../out", "--report-only"]
    res = subprocess.run(cmd, cwd=elsewhere, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    again = (tmp_path / "out" / "sweep_tau.md").read_text()
    assert "- seed runs: 2 (2 finished, 0 failed, 0 missing" in again and "Runs not counted" not in again


def test_a_sweep_in_an_extra_conf_folder_is_known_by_name_and_a_clash_with_a_shipped_one_is_refused(tmp_path, monkeypatch):
    """HARNESS_EXTRA_CONF's sweep/ adds sweeps as its algo/ and env/ add options: `python -m sweeps tau` finds tau.yaml."""
    from harness.config import EXTRA_CONF
    from sweeps.spaces import get_space, space_names, space_path

    (tmp_path / "sweep").mkdir()
    (tmp_path / "sweep" / "tau.yaml").write_text(TAU_SPACE)
    monkeypatch.setenv(EXTRA_CONF, str(tmp_path))
    assert "tau" in space_names() and {"beta", "n"} <= set(space_names())
    assert space_path("tau") == tmp_path / "sweep" / "tau.yaml" and get_space("tau").key == "algo.tau"
    (tmp_path / "sweep" / "beta.yaml").write_text(TAU_SPACE)
    with pytest.raises(ConfigError, match=r"defines sweep 'beta', which .*harness/conf/sweep/beta.yaml already defines"):
        space_names()


def _made_study(tmp_path: Path, *args: str):
    """A study prepared as `python -m sweeps` does (settings stored, first points queued), without training."""
    from sweeps.__main__ import parse, settings_from
    from sweeps.study import prepare_study

    return prepare_study(settings_from(parse(["beta", "--budget", "smoke", "--studies", str(tmp_path / "studies"),
                                              "--out", str(tmp_path / "out"), *args])))


def test_report_only_refuses_a_command_that_contradicts_the_stored_study_and_renders_the_rest_from_it(tmp_path, capsys):
    from sweeps.__main__ import main

    study = _made_study(tmp_path, "--seeds", "2", "algo.hidden=[16,16]")
    assert study.user_attrs["settings"]["seeds"] == 2 and study.user_attrs["settings"]["overrides"] == ["algo.hidden=[16,16]"]
    where = ["--studies", str(tmp_path / "studies"), "--out", str(tmp_path / "out"), "--report-only"]
    db = f"sqlite:///{tmp_path / 'studies' / 'beta-hopper-smoke.db'}"
    for args, shown in [(["--budget", "ci", "--study-name", "beta-hopper-smoke", "--storage", db], 'budget "smoke", this command gives "ci" (--budget)'),
                        (["--budget", "smoke", "--seeds", "3"], "seeds 2, this command gives 3 (--seeds)"),
                        (["--budget", "smoke", "algo.hidden=[32,32]"], 'overrides ["algo.hidden=[16,16]"], this command gives ["algo.hidden=[32,32]"]'),
                        (["--budget", "smoke", "--beta-range", "1e-6", "1e-3"],
                         "log-uniform over [1e-09, 0.01]; first tried: 0 from `algo=multi_td3 algo.n_heads=5`, this command gives "
                         "`algo.beta`, log-uniform over [1e-06, 0.001]; first tried: 0 from `algo=multi_td3 algo.n_heads=5` (--beta-range)")]:
        capsys.readouterr()
        assert main(["beta", *args, *where]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and shown in err[0], err
    assert not (tmp_path / "out" / "sweep_beta.md").exists()

    assert main(["beta", "--budget", "smoke", *where]) == 0  # what the command left to its defaults is the study's
    report = (tmp_path / "out" / "sweep_beta.md").read_text()
    assert "2 seed(s) per trial" in report and "- the command's overrides, in every run: `algo.hidden=[16,16]`" in report
    assert "3 trials requested" in report and "**Budget: `smoke`.**" in report


def test_continuing_a_study_with_other_settings_is_refused_naming_the_key_and_both_values(tmp_path, capsys):
    from sweeps.__main__ import main

    _made_study(tmp_path, "--seeds", "2")
    capsys.readouterr()
    assert main(["beta", "--budget", "smoke", "--studies", str(tmp_path / "studies"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("error: --study-name='beta-hopper-smoke': the stored study was made with seeds 2, this command gives 1 (--seeds); "
                   "give the stored value, or choose another --study-name or --storage"), err


def test_stored_run_dirs_resolve_against_the_studies_folder_wherever_the_command_runs(tmp_path):
    from sweeps.study import SweepSettings, resolve_run_dir

    settings = SweepSettings(sweep="n", budget="smoke", env="hopper", trials=2, seeds=1, storage="sqlite:///x.db",
                             study_name="n-ant-reduced", studies_dir="reports/reduced/studies")
    assert resolve_run_dir("n-ant-reduced/runs/n_heads_1/seed0", settings) == Path("reports/reduced/studies/n-ant-reduced/runs/n_heads_1/seed0")
    # stored by an older version, relative to its first command's working directory (the studies folder has moved since)
    assert resolve_run_dir("reports/studies/n-ant-reduced/runs/n_heads_1/seed0", settings) == \
        Path("reports/reduced/studies/n-ant-reduced/runs/n_heads_1/seed0")
    assert resolve_run_dir(str(tmp_path / "x" / "seed0"), settings) == tmp_path / "x" / "seed0"


def test_the_trial_count_defaults_to_the_budget_then_the_grid_then_the_budget_default():
    from omegaconf import OmegaConf

    from sweeps.__main__ import parse, trial_count
    from sweeps.spaces import Space

    grid = Space(name="g", title="g", key="algo.tau", base=(), kind="grid", dist={"values": (0.1, 0.2, 0.3)})
    ranged = Space(name="r", title="r", key="algo.tau", base=(), kind="float", dist={"low": 0.001, "high": 0.1, "log": True})
    plan = OmegaConf.create({"trials": {"g": 2}, "default_trials": 7})
    args = parse(["g", "--budget", "smoke"])
    assert trial_count(args, plan, grid) == 2 and trial_count(args, plan, ranged) == 7
    assert trial_count(args, OmegaConf.create({"trials": {}}), grid) == 3
    with pytest.raises(ConfigError, match=r"^--trials: the smoke budget gives no trial count for the r sweep"):
        trial_count(args, OmegaConf.create({"trials": {}}), ranged)


def test_an_unknown_sweep_names_the_value_and_the_sweeps_of_the_folder(tmp_path, capsys):
    from sweeps.__main__ import main
    from sweeps.spaces import SPACE_DIR, space_names

    assert space_names() == sorted(p.stem for p in SPACE_DIR.glob("*.yaml")) and {"beta", "n"} <= set(space_names())
    for name, what in [("gamma", "unknown sweep"), ("nothing/here.yaml", "no such file")]:
        assert main([name, "--budget", "smoke", "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err.strip()
        assert err == f"error: sweep={name!r}: {what}; known are {', '.join(space_names())}, or the path of a space .yaml file", err


@pytest.mark.parametrize("text, message", [
    ("key: algo.tau\nfloat: {low: 0.1, high: 0.01}\n", "float: low=0.1, high=0.01: allowed is low < high"),
    ("key: algo.tau\ngrid: [1, 1]\n", "grid: allowed is a list of distinct numbers"),
    ("key: algo.tau\ngrid: [1]\nfloat: {low: 0.1, high: 1.0}\n", "give exactly one of float, int, grid"),
    ("key: algo.tau\nint: {low: 1, high: 8, log: true, step: 0.5}\n", "int: low=1, high=8: allowed is whole numbers"),
    ("key: algo.tau\ngrid: [1, 2]\nrange_option: --tau-range\n", "range_option='--tau-range': allowed is an option name"),
    ("key: algo.tau\ngrid: [1, 2]\nsamples: 3\n", "unknown field(s) samples"),
    ("grid: [1, 2]\n", "key: allowed is a config key"),
])
def test_a_broken_space_file_is_one_line_naming_the_file_and_the_field(tmp_path, text, message):
    from sweeps.spaces import get_space

    (tmp_path / "bad.yaml").write_text(text)
    with pytest.raises(ConfigError) as e:
        get_space(str(tmp_path / "bad.yaml"))
    assert str(e.value).startswith(f"{tmp_path / 'bad.yaml'}: ") and message in str(e.value) and "\n" not in str(e.value)


def test_no_sweep_name_or_swept_key_is_written_in_the_sweeps_code():
    """beta and n are two yaml files; the code knows neither (no string constant is a sweep's name, key or parameter)."""
    import ast

    from sweeps.spaces import get_space, space_names

    names = set()
    for name in space_names():
        space = get_space(name)
        names |= {name, space.key, space.param, space.fixed_attr}
    for path in sorted((ROOT / "sweeps").glob("*.py")):
        constants = {n.value for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
        assert not constants & names, f"{path.name}: {sorted(constants & names)}"
