"""Runner and reports: kill-and-resume, atomic files, failures recorded, Dask = loky, report numbers."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from harness import config as harness_config
from harness import report
from harness.io import atomic_write_text
from harness.report.stats import bootstrap_ci, iqm
from harness.rundir import sealed
from harness.runner import TrialSpec, run_trials
from tests.conftest import default_sigint
from tests.specs_cache import expand  # composed once per session: the set-up, not the thing tested

REPO = Path(__file__).resolve().parent.parent
SMALL = ["algo.hidden=[32,32]", "algo.buffer_size=5000", "progress=false", "eval_episodes=1"]


TWO_TRIALS = ["--only", "fig2/hopper/td3/*", "--only", "fig2/hopper/ddpg/*"]  # of smoke fig2's four: enough to stop one mid-way beside another


def _cli(*args: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "harness", *args], cwd=REPO, env=env, preexec_fn=default_sigint,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, **kw)


def _past_checkpoint(run_dir: Path) -> bool:
    """True once a run has logged a step after its checkpoint's (its `progress` file): killed then, it dies between two checkpoints."""
    import torch

    try:
        step = torch.load(run_dir / "checkpoint.pt", weights_only=True)["step"]
        return int((run_dir / "progress").read_text()) > step
    except (OSError, ValueError, RuntimeError, KeyError):  # not there yet (each file is replaced atomically, never half-written)
        return False


def _wait_for(predicate, timeout: float, proc: subprocess.Popen) -> None:
    end = time.time() + timeout
    while time.time() < end:
        if predicate():
            return
        if proc.poll() is not None:
            raise AssertionError(f"process ended before the condition held: {proc.stderr.read()}")
        time.sleep(0.05)
    raise AssertionError("timed out")


@pytest.mark.parametrize("env,steps", [("pendulum", ["total_steps=1400", "start_steps=200", "eval_every=200", "checkpoint_every=400"]),
                                       ("hopper", ["total_steps=900", "start_steps=150", "eval_every=150", "checkpoint_every=200"])])
@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_sigkill_after_checkpoint_then_resume_is_bit_identical(tmp_path, env, steps):
    args = ["train", "algo=multi_td3", "algo.n_heads=3", f"env={env}", "seed=5", *steps, *SMALL]
    ref = _cli(*args, f"run_dir={tmp_path / 'ref'}")
    killed_dir = tmp_path / "killed"
    victim = _cli(*args, f"run_dir={killed_dir}")
    _wait_for(lambda: _past_checkpoint(killed_dir), 240, victim)  # past the checkpoint, mid-way to the next one
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    meta = json.loads((killed_dir / "meta.json").read_text())
    assert meta["status"] == "running"  # killed: no chance to write anything else
    resumed = _cli(*args, f"run_dir={killed_dir}")
    assert resumed.wait(timeout=600) == 0, resumed.stderr.read()
    assert ref.wait(timeout=600) == 0, ref.stderr.read()
    assert (killed_dir / "evaluations.csv").read_bytes() == (tmp_path / "ref" / "evaluations.csv").read_bytes()
    assert json.loads((killed_dir / "meta.json").read_text())["status"] == "finished"


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_killed_multi_trial_job_rerun_loses_and_duplicates_nothing(tmp_path):
    out = tmp_path / "out"
    args = ["reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--jobs", "2", "algo.hidden=[32,32]", "algo.buffer_size=1000"]
    first = _cli(*args)
    finished = lambda: any(json.loads(p.read_text()).get("status") == "finished" for p in out.glob("runs/**/meta.json"))  # noqa: E731
    _wait_for(finished, 300, first)
    first.send_signal(signal.SIGKILL)
    first.wait()
    on_disk = lambda: [json.loads(p.read_text()).get("status") for p in out.glob("runs/**/meta.json")]  # noqa: E731
    end = time.time() + 90  # orphaned workers notice their parent is gone, and their trials record themselves
    while "running" in on_disk() and time.time() < end:
        time.sleep(0.2)
    assert "running" not in on_disk(), on_disk()  # not one dead run says it is training
    second = _cli(*args)
    assert second.wait(timeout=600) == 0, second.stderr.read()
    metas = sorted(out.glob("runs/fig2/*/*/*/meta.json"))
    assert len(metas) == 4  # four algorithms x one seed, each exactly once
    assert all(json.loads(p.read_text())["status"] == "finished" for p in metas)
    for p in metas:
        steps = pd.read_csv(p.parent / "evaluations.csv").step.tolist()
        assert steps == [0, 100, 200, 300]  # no row lost or repeated
    assert (out / "fig2.md").exists() and (out / "figures" / "fig2.png").exists()


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_ctrl_c_with_one_job_stops_at_once_keeps_runs_and_resumes(tmp_path):
    """Ctrl-C (SIGINT to the process group) with --jobs 1, where each trial runs in a spawned child: the command
    stops within seconds with one line and exit 130, the running trial records itself interrupted, and the same
    command then finishes every trial (two of them: one finished and one running when it stops)."""
    out = tmp_path / "out"
    args = ["reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--jobs", "1", *TWO_TRIALS, "algo.hidden=[32,32]", "algo.buffer_size=1000"]
    first = _cli(*args, start_new_session=True)
    status = lambda: [json.loads(p.read_text()).get("status") for p in out.glob("runs/fig2/*/*/*/meta.json")]  # noqa: E731
    _wait_for(lambda: "finished" in status() and "running" in status(), 300, first)
    os.killpg(first.pid, signal.SIGINT)
    assert first.wait(timeout=60) == 130
    err = first.stderr.read()
    assert "interrupted: finished runs are kept" in err and "Traceback" not in err
    assert "interrupted" in status() and "running" not in status()
    second = _cli(*args)
    assert second.wait(timeout=600) == 0, second.stderr.read()
    assert status() == ["finished"] * 2


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_sigterm_to_the_launcher_alone_leaves_no_run_saying_running(tmp_path):
    """SIGTERM to `reproduce --jobs 2` itself (as a scheduler sends it, not to the process group): the launcher passes it
    on to its trials and waits for them, so every run that was training says `interrupted` on disk, none `running`
    (joblib's teardown alone would kill the workers without a word). The same command then finishes every trial (two,
    both training when the signal comes)."""
    out = tmp_path / "out"
    args = ["reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--jobs", "2", *TWO_TRIALS, "algo.hidden=[32,32]", "algo.buffer_size=1000"]
    first = _cli(*args, start_new_session=True)
    status = lambda: [json.loads(p.read_text()).get("status") for p in out.glob("runs/fig2/*/*/*/meta.json")]  # noqa: E731
    _wait_for(lambda: status().count("running") == 2, 300, first)
    first.send_signal(signal.SIGTERM)
    assert first.wait(timeout=120) == 143
    assert "Traceback" not in first.stderr.read()
    assert "running" not in status() and "interrupted" in status(), status()
    second = _cli(*args)
    assert second.wait(timeout=600) == 0, second.stderr.read()
    assert status() == ["finished"] * 2


def test_atomic_write_keeps_old_file_when_writer_fails(tmp_path):
    target = tmp_path / "result.csv"
    atomic_write_text(target, "old\n")

    def broken(tmp: Path):
        tmp.write_text("half a fi")
        raise OSError("disk full")

    with pytest.raises(OSError):
        from harness.io import atomic_write

        atomic_write(target, broken)
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.csv"]  # no temporary left behind


def _spec(tmp_path: Path, name: str, env: str, *extra: str) -> TrialSpec:
    cfg = harness_config.load(["algo=td3", f"env={env}", "total_steps=400", "start_steps=100", "eval_every=100", "eval_episodes=1",
                               "checkpoint_every=0", "log_every=20", "progress=false", f"run_dir={tmp_path / name}", *SMALL, *extra])
    return TrialSpec(name, "test", name, env, 0, harness_config.to_container(cfg))


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_failing_trials_are_recorded_while_others_finish(tmp_path):
    specs = [_spec(tmp_path, "nan", "tests.faulty_envs:NaNReward-v0"), _spec(tmp_path, "raises", "tests.faulty_envs:Raises-v0"),
             _spec(tmp_path, "good", "pendulum")]
    results = {r["trial_id"]: r for r in run_trials(specs, jobs=2, progress=False)}
    assert results["good"]["status"] == "finished"
    assert results["nan"]["status"] == "failed" and "non-finite critic_loss" in results["nan"]["error"]
    assert results["raises"]["status"] == "failed" and "injected failure" in results["raises"]["error"]
    _, trials = report.load_trials(specs)
    section = report.failures_section(trials)
    assert "injected failure" in section and "non-finite critic_loss" in section and "good" not in section
    # the report's exit code: reproduce returns non-zero when a trial failed
    out = tmp_path / "rep"
    proc = subprocess.run([sys.executable, "-m", "harness", "reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--jobs", "2",
                           "--only", "fig2/hopper/td3/*", "algo.critic_lr=1e30", "algo.hidden=[16,16]"], cwd=REPO, capture_output=True,
                          text=True, timeout=600)  # a critic that blows up; one trial of the four is enough to fail the command
    assert proc.returncode == 1, proc.stderr
    assert "FAILED fig2/hopper/td3/seed0" in proc.stderr
    assert "## Failed or missing trials" in (out / "fig2.md").read_text()


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_dask_backend_gives_the_same_results_as_loky(tmp_path):
    pytest.importorskip("dask.distributed")
    by_backend = {}
    for backend in ("loky", "dask"):
        specs = [_spec(tmp_path / backend, f"s{seed}", "pendulum", f"seed={seed}") for seed in (0, 1)]
        results = run_trials(specs, jobs=2, backend=backend, progress=False)
        assert all(r["status"] == "finished" for r in results), results
        by_backend[backend] = [(s.run_dir / "evaluations.csv").read_bytes() for s in specs]
    assert by_backend["loky"] == by_backend["dask"]
    assert by_backend["loky"][0] != by_backend["loky"][1]


def _finish_synthetic(spec: TrialSpec) -> None:
    """A synthetic run's config.yaml (its trial's) and a finished meta.json with the manifest a finished run records."""
    import yaml

    from harness.rundir import backfill_manifest

    (spec.run_dir / "config.yaml").write_text(yaml.safe_dump(spec.config, sort_keys=False))
    (spec.run_dir / "meta.json").write_text(json.dumps({"status": "finished", "wall_time_s": 1.0, "commit": "abc"}))
    backfill_manifest(spec.run_dir)  # the manifest (and seal) a finished run records


def test_report_numbers_equal_an_independent_computation(tmp_path):
    """Synthetic run directories with known returns -> the fig2 table shows exactly their statistics."""
    specs = expand(["fig2"], "smoke", tmp_path, seeds=4)
    rng = np.random.default_rng(0)
    finals = {}
    for s in specs:
        s.run_dir.mkdir(parents=True)
        returns = rng.normal(-500, 200, 4)
        pd.DataFrame({"step": [0, 100, 200, 300], "mean_return": returns, "std_return": 0.0}).to_csv(s.run_dir / "evaluations.csv", index=False)
        (s.run_dir / "metrics.csv").write_text("step\n")  # a finished run's files are whole, or it does not count
        _finish_synthetic(s)
        finals.setdefault(s.variant, []).append(returns[-1])
    path = report.fig2_report(specs, "smoke", tmp_path, {"jobs": 2, "wall_time_s": 60.0})
    text = path.read_text()
    for variant, values in finals.items():
        v = np.array(values)
        row = next(line for line in text.splitlines() if line.startswith(f"| hopper | {variant} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[2] == "4 / 0"
        assert float(cells[3]) == pytest.approx(round(v.mean(), 1), abs=0.051)
        lo, hi = (float(x) for x in re.findall(r"-?\d+\.\d", cells[4]))
        assert lo <= v.mean() <= hi and v.min() <= lo and hi <= v.max()
        assert float(cells[5]) == pytest.approx(np.sort(v)[1:3].mean(), abs=0.051)  # IQM of 4 = mean of the middle two
        assert float(cells[6]) == pytest.approx(v.max(), abs=0.051)
    assert (tmp_path / "figures" / "fig2.png").stat().st_size > 1000
    assert text.startswith("# Fig. 2") and "**Budget: `smoke`.**" in text and "DBDDPG is a reconstruction" in text


def test_stats_helpers():
    assert iqm([1, 2, 3, 100]) == 2.5
    assert iqm([5]) == 5
    lo, hi = bootstrap_ci([1.0, 2.0, 3.0, 4.0])
    assert 1.0 <= lo < 2.5 < hi <= 4.0
    assert np.isnan(bootstrap_ci([1.0])[0])


def test_run_dirs_of_another_budget_are_refused_before_any_work(tmp_path):
    """A reduced-budget reproduce must never count (or overwrite) ci-budget runs in the same --out."""
    from harness.__main__ import main

    out = tmp_path / "out"
    specs = expand(["fig2"], "smoke", out, extra=SMALL)[:1]
    run_trials(specs, jobs=1, progress=False)
    before = (specs[0].run_dir / "evaluations.csv").read_bytes()
    code = main(["reproduce", "fig2", "--budget", "smoke", "--out", str(out), "total_steps=200", *SMALL])
    assert code == 2
    assert (specs[0].run_dir / "evaluations.csv").read_bytes() == before
    assert not (out / "fig2.md").exists()


def test_precision_report_judges_bf16_against_the_fp32_spread(tmp_path):
    """Synthetic runs: TD3 bf16 inside its fp32 twin's range, Multi-TD3 bf16 far outside it."""
    specs = expand(["precision"], "smoke", tmp_path, seeds=3)
    level = {"TD3 fp32": [10.0, 20.0, 30.0], "TD3 bf16": [18.0, 22.0, 20.0],
             "Multi-TD3 (N=5) fp32": [10.0, 11.0, 12.0], "Multi-TD3 (N=5) bf16": [50.0, 52.0, 54.0]}
    for s in specs:
        s.run_dir.mkdir(parents=True)
        v = level[s.variant][s.seed]
        pd.DataFrame({"step": range(0, 301, 50), "mean_return": [0.0, 0.0, v, v, v, v, v], "std_return": 0.0}).to_csv(
            s.run_dir / "evaluations.csv", index=False)  # up to the smoke budget's total_steps (300), as a finished run
        (s.run_dir / "metrics.csv").write_text("step\n")
        _finish_synthetic(s)
    text = report.precision_report(specs, "smoke", tmp_path, {"jobs": 1, "wall_time_s": 1.0}).read_text()
    td3 = next(line for line in text.splitlines() if line.startswith("| hopper: TD3 bf16 vs TD3 fp32"))
    mt = next(line for line in text.splitlines() if line.startswith("| hopper: Multi-TD3 (N=5) bf16"))
    assert "10.0 .. 30.0 | 20.0 | yes (3 fp32, 3 bf16 trials)" in td3  # last five evaluations are all v
    assert "10.0 .. 12.0 | 52.0 | no" in mt


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_identical_configs_in_two_experiments_train_once(tmp_path):
    """fig2 and fig3 share DBDDPG (K=5) on the same env: one run, copied to the twin, with a note."""
    specs = [s for s in expand(["all"], "smoke", tmp_path / "out", extra=SMALL) if s.variant == "DBDDPG (K=5)"]
    assert [s.experiment for s in specs] == ["fig2", "fig3_n"]
    rows = run_trials(specs, jobs=1, progress=False)
    assert sorted(r["status"] for r in rows) == ["finished", "finished"]
    src, twin = (s.run_dir for s in specs)
    assert json.loads((src / "meta.json").read_text())["pid"] != os.getpid()  # --jobs 1 still trains in its own process
    assert (src / "evaluations.csv").read_bytes() == (twin / "evaluations.csv").read_bytes()
    meta = json.loads((twin / "meta.json").read_text())
    assert meta["copied_from"] == str(src) and "copied_from" not in json.loads((src / "meta.json").read_text())
    assert str(twin) in (twin / "config.yaml").read_text()  # the twin's own config, not the source's
    assert run_trials(specs, jobs=1, progress=False)[0]["seconds"] == 0.0  # both finished now: nothing reruns


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_a_fig3_command_copies_finished_fig2_twins_and_trains_the_rest(tmp_path, capsys):
    """`reproduce fig3` after `reproduce fig2` in the same --out: fig3's DBDDPG (K=5) is fig2's finished run, copied,
    not trained (its pid is fig2's); with fig2's run unfinished it trains itself; --dry-run says which is which."""
    from harness.__main__ import main

    out = tmp_path / "out"
    fig2 = [s for s in expand(["fig2"], "smoke", out, extra=SMALL) if s.variant == "DBDDPG (K=5)"]
    fig3 = [s for s in expand(["fig3"], "smoke", out, extra=SMALL) if s.variant == "DBDDPG (K=5)"]
    assert len(fig2) == len(fig3) == 1
    assert run_trials(fig3, jobs=1, progress=False, sources=fig2)[0]["status"] == "finished"  # fig2's not run: no source
    assert "copied_from" not in json.loads((fig3[0].run_dir / "meta.json").read_text())
    import shutil

    shutil.rmtree(fig3[0].run_dir)
    run_trials(fig2, jobs=1, progress=False)
    assert main(["reproduce", "fig3", "--budget", "smoke", "--out", str(out), "--dry-run", "--only", "fig3_n/*/dbddpg*", *SMALL]) == 0
    assert f"copy       = {fig2[0].trial_id}" in capsys.readouterr().out
    rows = run_trials(fig3, jobs=1, progress=False, sources=fig2)
    assert rows == [{"trial_id": fig3[0].trial_id, "status": "finished", "error": None, "seconds": 0.0}]
    meta = json.loads((fig3[0].run_dir / "meta.json").read_text())
    assert meta["copied_from"] == str(fig2[0].run_dir)
    assert meta["pid"] == json.loads((fig2[0].run_dir / "meta.json").read_text())["pid"]
    assert (fig3[0].run_dir / "evaluations.csv").read_bytes() == (fig2[0].run_dir / "evaluations.csv").read_bytes()
    _, trials = report.load_trials([*fig2, *fig3])  # a report over both counts the training time once: 1 h, not 2
    assert "1 finished trials are copies" in report.provenance_block("t", "smoke", trials.assign(wall_time_s=3600.0), {})
    assert "- training wall time: 1.00 h summed" in report.provenance_block("t", "smoke", trials.assign(wall_time_s=3600.0), {})


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_reports_list_every_training_command_with_its_wall_time(tmp_path, monkeypatch):
    """Two sittings (`--only` TD3, then `--only` DDPG) and a re-render: fig2.md names both training commands with their
    minutes, the re-render adds none; a reproduce.json of the older flat format is kept as the first entry."""
    from harness.__main__ import main

    out = tmp_path / "out"
    out.mkdir()
    (out / "BUDGET").write_text("smoke\n")
    (out / "reproduce.json").write_text(json.dumps({"command": "python -m harness reproduce fig2 --budget smoke", "wall_time_s": 600.0,
                                                    "jobs": 2, "budget": "smoke"}))
    base = ["reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--jobs", "1", *SMALL]
    for variant in ("td3", "ddpg"):
        monkeypatch.setattr(sys, "argv", ["harness", *base, "--only", f"fig2/*/{variant}/*"])
        assert main([*base, "--only", f"fig2/*/{variant}/*"]) == 0
    monkeypatch.setattr(sys, "argv", ["harness", *base, "--report-only"])
    assert main([*base, "--report-only"]) == 0
    history = json.loads((out / "reproduce.json").read_text())["history"]
    assert [h["command"].split("--only ")[-1].split()[0] for h in history[1:]] == ["'fig2/*/td3/*'", "'fig2/*/ddpg/*'"]
    assert history[0] == {"target": "fig2", "command": "python -m harness reproduce fig2 --budget smoke", "wall_time_s": 600.0,
                          "jobs": 2, "finished": None, "trials_trained": None}
    assert [h["trials_trained"] for h in history[1:]] == [1, 1]
    for h in history[1:]:  # each trained run's attempt names the sitting that launched it, and that sitting's command
        (trial,) = h["trials"]
        (attempt,) = json.loads((out / "runs" / trial / "meta.json").read_text())["attempts"]
        assert h["sitting"].startswith(f"{h['host']}:{h['pid']}:{h['started']}:") and attempt["sitting"] == h["sitting"], (h, attempt)
        assert attempt["command"] == h["command"] and attempt["pid"] != h["pid"] and attempt["slurm_job_id"] is None
    text = (out / "fig2.md").read_text()
    assert "  - `python -m harness reproduce fig2 --budget smoke`: 10.0 min, 2 parallel" in text
    lines = [x for x in text.splitlines() if x.startswith("  - `python -m harness reproduce fig2") and "--only" in x]
    assert len(lines) == 2 and all(", 1 parallel, 1 trials trained, finished 20" in x for x in lines)
    assert "- wall time of the command: n/a, re-rendered" in text


def test_run_order_puts_each_envs_run_first_variants_and_the_beta_grids_ends_first(tmp_path):
    """fig2 at evidence: HalfCheetah's trials before Hopper's, TD3 and Multi-TD3 before the rest within each; fig3: the
    N variants, then beta = 0 and the grid's largest beta, then the interior points (ci's grid: 0, 1e-6, 1e-3)."""
    from harness.runner import run_order

    fig2 = [(s.env, s.variant) for s in run_order(expand(["fig2"], "evidence", tmp_path, seeds=1))]
    assert [e for e, _ in fig2] == sorted((e for e, _ in fig2), key=["halfcheetah", "hopper"].index)
    assert [v for e, v in fig2 if e == "hopper"][:2] == ["TD3", "Multi-TD3 (N=10)"]
    assert [v for e, v in fig2 if e == "halfcheetah"][:3] == ["TD3", "Multi-TD3 (N=10)", "SB3 TD3"]
    assert [s.variant for s in run_order(expand(["fig3"], "ci", tmp_path, seeds=1)) if s.experiment == "fig3_beta"] == [
        "beta=0", "beta=0.001", "beta=1e-06"]
    fig3 = [s.variant for s in run_order(expand(["fig3"], "evidence", tmp_path, seeds=1))]
    assert fig3 == ["Multi-TD3 (N=2)", "Multi-TD3 (N=5)", "Multi-TD3 (N=10)", "DBDDPG (K=5)",
                    "beta=0", "beta=0.01", "beta=1e-06"]


def test_table1_claim_needs_the_same_order_in_every_round():
    """Claim (6) with rounds: TD3 faster than Multi-TD3 in all three rounds is ordered; Multi-TD3 (N=5) faster than N=10
    in two rounds of three is not (the machine drifted), even though the mean says so by far more than 4 SE."""
    from omegaconf import OmegaConf

    from harness.report.runtime import claims_section
    from harness.timing import merge_rounds

    exp = OmegaConf.create({"iterations": 3000, "actions": 3000, "paper": {
        "training": {"TD3": 0.5, "Multi-TD3 (N=5)": 1.0, "Multi-TD3 (N=10)": 2.0}, "inference": {"TD3": 0.5, "Multi-TD3 (N=5)": 1.0}},
        "claims": [{"id": "6", "text": "training order of Table 1", "test": "runtime_order", "metric": "training_ms", "order": "paper.training"},
                   {"id": "6", "text": "inference order of Table 1", "test": "runtime_order", "metric": "inference_ms", "order": "paper.inference"}]})

    def rounds(*train):
        return merge_rounds([{"training_ms": {"mean": m, "std": 0.1, "median": m}, "inference_ms": {"mean": m, "std": 0.1, "median": m}}
                             for m in train])

    results = {"TD3": rounds(1.0, 1.0, 1.0), "Multi-TD3 (N=5)": rounds(2.0, 2.0, 9.0), "Multi-TD3 (N=10)": rounds(3.0, 3.0, 4.0)}
    assert results["Multi-TD3 (N=5)"]["training_ms"]["mean"] == pytest.approx(13 / 3)
    lines = claims_section(results, exp)
    training = next(x for x in lines if x.startswith("- (6) training"))
    assert "**undecided**" in training and "too close to order: Multi-TD3 (N=5) ~ Multi-TD3 (N=10)" in training
    assert "TD3 (1.000 ms) < Multi-TD3 (N=5) (4.333 ms) ~ Multi-TD3 (N=10) (3.333 ms)" in training  # the measured relations
    inference = next(x for x in lines if x.startswith("- (6) inference"))
    assert "**supported**" in inference  # TD3 below Multi-TD3 (N=5) in every round
    results["Multi-TD3 (N=5)"] = rounds(2.0, 2.0, 2.5)  # now ordered in every round as well
    assert "**supported**" in next(x for x in claims_section(results, exp) if x.startswith("- (6) training"))


def _table1_args(out: Path) -> list[str]:
    return ["reproduce", "table1", "--budget", "smoke", "--out", str(out), "algo.hidden=[32,32]", "algo.buffer_size=2000"]


@pytest.fixture(scope="module")
def table1_profiled(tmp_path_factory) -> tuple[Path, str]:
    """`reproduce table1` at the smoke budget, profiled once for the tests below (five profiles, each in its own process),
    and the commit it ran at; each test works on its own copy (`_table1_copy`): a profile's config does not hold where it
    lives, so a copy is the same record."""
    from harness import provenance
    from harness.__main__ import main

    out = tmp_path_factory.mktemp("table1") / "out"
    assert main(_table1_args(out)) == 0
    return out, provenance.git_commit()


def _table1_copy(profiled: tuple[Path, str], tmp_path: Path) -> tuple[Path, list[str]]:
    import shutil

    out = tmp_path / "out"
    shutil.copytree(profiled[0], out)
    return out, _table1_args(out)


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_table1_profiles_each_variant_once_and_reports_ratios_with_provenance(table1_profiled, tmp_path):
    """`reproduce table1`: one profile per variant (in its own process), normalised by Multi-TD3 N=5, the profiles'
    commit in the header; a rerun reuses the profiles instead of timing again."""
    from harness.__main__ import main

    out, args = _table1_copy(table1_profiled, tmp_path)
    commit = table1_profiled[1]  # the checkout's commit when it profiled (a commit landing since must not fail this test)
    profiles = sorted((out / "runs" / "table1").glob("*/profile.json"))
    assert len(profiles) == 5
    first = {p: p.read_bytes() for p in profiles}
    for p in profiles:
        prof = json.loads(first[p])
        assert prof["commit"] == commit and prof["config"]["algo"]["hidden"] == [32, 32]
        assert prof["iterations"] == 50 and prof["actions"] == 100 and prof["training_ms"]["mean"] > 0
    text = (out / "table1.md").read_text()
    assert f"- commit(s) of the runs: `{commit}`" in text
    assert "one profile at a time" in text and "parallel trials" not in text  # profiles never share the machine
    ref = json.loads((out / "runs" / "table1" / "multi_td3_n_5" / "profile.json").read_text())
    td3 = json.loads((out / "runs" / "table1" / "td3" / "profile.json").read_text())
    assert re.search(r"\| Multi-TD3 \(N=5\) \| [^|]+ \| 1\.000 \| 1\.0 \|", text)
    ratio = td3["training_ms"]["mean"] / ref["training_ms"]["mean"]
    assert f"| {ratio:.3f} | 0.609 |" in text  # TD3's normalised training time, beside the paper's
    assert main(args) == 0
    assert {p: p.read_bytes() for p in profiles} == first  # nothing re-timed
    assert re.search(r"- wall time of the command: \d+\.\d min", (out / "table1.md").read_text())
    assert main([*args, "--report-only"]) == 0
    assert {p: p.read_bytes() for p in profiles} == first
    assert "- wall time of the command: n/a, re-rendered from existing runs (`" in (out / "table1.md").read_text()  # no borrowed time
    td3_path = out / "runs" / "table1" / "td3" / "profile.json"
    td3["config"]["budget"]["reproduce"]["fig2_envs"] = ["hopper"]  # another budget plan: not a different profile
    td3_path.write_text(json.dumps(sealed(td3)))
    assert main(args) == 0 and json.loads(td3_path.read_text()) == sealed(td3)
    td3["config"]["algo"]["tau"] = 0.5  # a different algorithm config: refused, not overwritten
    td3_path.write_text(json.dumps(sealed(td3)))
    assert main(args) == 2 and json.loads(td3_path.read_text()) == sealed(td3)


@pytest.mark.slow  # > 10 s: profiles every variant
def test_a_tampered_cut_or_swapped_profile_is_refused_in_one_line_naming_it(table1_profiled, tmp_path, capsys):
    """Table 1 reads its timings only from profiles whose seal holds, whose times are finite and positive, and which are
    their variant's: an edited time, a NaN, a cut file or another variant's profile is refused (exit 2), even by
    --report-only (which accepts a profile of another config), and the report is not rewritten."""
    from harness.__main__ import main

    out, args = _table1_copy(table1_profiled, tmp_path)
    report = (out / "table1.md").read_bytes()
    runs = out / "runs" / "table1"
    td3_path, original = runs / "td3" / "profile.json", (runs / "td3" / "profile.json").read_text()
    td3 = json.loads(original)
    nan = {**td3, "training_ms": {**td3["training_ms"], "mean": float("nan")}}
    cases = {
        "edited": (json.dumps({**td3, "training_ms": {**td3["training_ms"], "mean": 500.0}}), "no longer give its seal"),
        "unsealed": (json.dumps({k: v for k, v in td3.items() if k != "seal"}), "has no seal"),
        "nan": (json.dumps(sealed(nan)), "training_ms is"),
        "cut": (original[:300], "unreadable (JSONDecodeError"),
        "swapped": ((runs / "multi_td3_n_10" / "profile.json").read_text(), "the profile of another variant (algo='multi_td3'"),
    }
    for case, (text, message) in cases.items():
        td3_path.write_text(text)
        capsys.readouterr()
        assert main([*args, "--report-only"]) == 2, case
        err = capsys.readouterr().err
        assert str(td3_path) in err and message in err and len(err.strip().splitlines()) == 1, (case, err)
        assert (out / "table1.md").read_bytes() == report
    td3_path.write_text(original)
    assert main([*args, "--report-only"]) == 0


def test_dry_run_counts_only_the_steps_left_to_train(tmp_path, capsys, monkeypatch):
    """--dry-run's estimate: a new trial costs its steps after the warm-up, a resumable one the steps after its checkpoint,
    (with a cost of 1 s a step, the minutes printed are those step counts / 60)."""
    import torch
    import yaml

    import harness.estimate as estimate
    from harness.__main__ import main

    out = tmp_path / "out"
    specs = [s for s in expand(["fig2"], "smoke", out, 2, extra=SMALL) if s.variant == "TD3"][:2]
    monkeypatch.setattr(estimate, "estimate_seconds", lambda specs: {(s.variant, s.env): 1.0 for s in specs})
    new, resumable = specs
    total, warm = int(new.config["total_steps"]), int(new.config["start_steps"])
    resumable.run_dir.mkdir(parents=True)
    (resumable.run_dir / "config.yaml").write_text(yaml.safe_dump(resumable.config, sort_keys=False))
    (resumable.run_dir / "meta.json").write_text(json.dumps({"status": "interrupted"}))
    at = warm + (total - warm) // 2
    torch.save({"step": at}, resumable.run_dir / "checkpoint.pt")
    only = [a for s in specs for a in ("--only", s.trial_id)]
    assert main(["reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--dry-run", "--jobs", "1", "--seeds", "2", *only, *SMALL]) == 0
    text = capsys.readouterr().out
    assert re.search(rf"{re.escape(new.trial_id)}\s+missing\s+~\s*{(total - warm) / 60:.1f} min\n", text), text
    assert re.search(rf"{re.escape(resumable.trial_id)}\s+resumable\s+~\s*{(total - at) / 60:.1f} min \(from its checkpoint at step {at:,}\)", text), text
    assert f"estimated wall time: ~{(2 * total - warm - at) / 60:.1f} min" in text
