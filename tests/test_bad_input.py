"""Every malformed input a probe tried: one `error:` line, exit 2, and nothing written (not a file, not a folder).

`python -m pytest -q tests/test_bad_input.py` counts them: one test per input.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from harness.__main__ import main as harness_main
from sweeps.__main__ import main as sweeps_main

T = "{tmp}"  # placeholder for the test's own folder
SMOKE = ["budget=smoke", "progress=false", f"run_dir={T}/run"]

CASES = [
    # train: config values, keys, envs, devices, paths
    ("train", ["algo=td4", *SMOKE], "unknown algo"),
    ("train", ["env=CartPole-v1", *SMOKE], "env='CartPole-v1': its action space is Discrete(2)"),
    ("train", ["env=NoSuchEnv-v0", *SMOKE], "not a registered Gymnasium id"),
    ("train", ["device=cuda", *SMOKE], "device="),
    ("train", ["device=tpu", *SMOKE], "device='tpu'"),
    ("train", ["seed=-1", *SMOKE], "seed=-1"),
    ("train", ["seed=1e30", *SMOKE], "seed=1e+30"),
    ("train", ["seed=abc", *SMOKE], "seed='abc'"),
    ("train", ["total_steps=0", *SMOKE], "total_steps=0"),
    ("train", ["eval_every=0", *SMOKE], "eval_every=0"),
    ("train", ["eval_episodes=-3", *SMOKE], "eval_episodes=-3"),
    ("train", ["precision=fp16", *SMOKE], "precision='fp16'"),
    ("train", ["threads=0", *SMOKE], "threads=0"),
    ("train", ["algo.gamma=1.5", *SMOKE], "algo.gamma=1.5"),
    ("train", ["algo.tau=0", *SMOKE], "algo.tau=0"),
    ("train", ["algo.hidden=[0,256]", *SMOKE], "algo.hidden"),
    ("train", ["algo.hidden=256", *SMOKE], "algo.hidden=256"),
    ("train", ["algo.critic_lr=-1", *SMOKE], "algo.critic_lr=-1"),
    ("train", ["algo.batch_size=2.5", *SMOKE], "algo.batch_size=2.5"),
    ("train", ["algo.expl_noise=nan", *SMOKE], "algo.expl_noise"),
    ("train", ["algo=multi_td3", "algo.n_heads=0", *SMOKE], "algo.n_heads=0"),
    ("train", ["algo=multi_td3", "algo.mask_prob=0", *SMOKE], "algo.mask_prob=0"),
    ("train", ["algo=multi_td3", "algo.beta=-1", *SMOKE], "algo.beta=-1"),
    ("train", ["algo=dbddpg", "algo.confidence_rule=weird", *SMOKE], "algo.confidence_rule='weird'"),
    ("train", ["algo=sb3_td3", "algo.train_freq=2", *SMOKE], "algo.train_freq=2"),
    ("train", ["algo.nosuchkey=1", *SMOKE], "algo.nosuchkey: unknown key"),
    ("train", ["nosuchkey=1", *SMOKE], "nosuchkey: unknown key"),
    ("train", ["budget=huge", *SMOKE], "budget='huge'"),
    ("train", ["notakeyvalue", *SMOKE], "expected key=value"),
    ("train", ["budget=smoke", "progress=false", f"run_dir={T}/a_file"], "is a file, not a folder"),
    ("train", ["budget=smoke", "progress=false", "run_dir=/proc/harness-bad-input/run"], "cannot write there"),
    # reproduce
    ("reproduce", ["fig9"], "invalid choice: 'fig9'"),
    ("reproduce", ["fig2", "--jobs", "abc", "--out", f"{T}/out"], "invalid int value: 'abc'"),
    ("reproduce", ["fig2", "--jobs", "0", "--out", f"{T}/out"], "--jobs=0"),
    ("reproduce", ["fig2", "--seeds", "0", "--out", f"{T}/out"], "--seeds=0"),
    ("reproduce", ["fig2", "--budget", "huge", "--out", f"{T}/out"], "--budget='huge'"),
    ("reproduce", ["fig2", "--budget", "smoke", "--out", f"{T}/a_file"], "is a file, not a folder"),
    ("reproduce", ["fig2", "--budget", "smoke", "--out", f"{T}/stamped_reduced"], "holds results of budget 'reduced'"),
    ("reproduce", ["fig2", "--budget", "smoke", "--backend", "spark", "--out", f"{T}/out"], "invalid choice: 'spark'"),
    ("reproduce", ["fig2", "--budget", "smoke", "--out", f"{T}/out", "device=cuda:3"], "device="),
    ("reproduce", ["fig2", "--budget", "smoke", "--out", f"{T}/out", "algo.nosuch=1"], "algo.nosuch: unknown key"),
    ("reproduce", ["fig2", "--budget", "smoke", "--out", "/proc/harness-bad-input/out"], "cannot write there"),
    ("reproduce", ["fig2", "--budget", "smoke", "--out", f"{T}/out", "--frobnicate"], "unrecognized arguments"),
    # evaluate
    ("evaluate", [f"{T}/no_such_run"], "no_such_run"),
    ("evaluate", [f"{T}/empty_run"], "empty_run"),
    ("evaluate", [f"{T}/garbage_agent"], "agent"),
    ("evaluate", [f"{T}/garbage_agent", "--episodes", "0"], "--episodes"),
    ("evaluate", [f"{T}/garbage_agent", "--video", f"{T}/x.avi"], ".avi"),
    ("evaluate", [], "RUN_DIR"),
    # profile, bench
    ("profile", ["--iterations", "0", "budget=smoke"], "--iterations=0"),
    ("profile", ["algo=td4"], "unknown algo"),
    ("bench", ["--n", "0,2", "--out", f"{T}/bench"], "--n"),
    ("bench", ["--precision", "fp16", "--out", f"{T}/bench"], "fp16"),
    ("bench", ["--out", f"{T}/a_file"], "is a file, not a folder"),
    ("unknown-command", [], "unknown command"),
    # sweeps
    ("sweeps", ["gamma", "--budget", "smoke", "--out", f"{T}/sw"], "sweep='gamma'"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--sampler-seed", "-1"], "--sampler-seed=-1"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--beta-range", "1e-9", "inf"], "--beta-range"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--beta-range", "1e-2", "1e-9"], "--beta-range"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--beta-range", "x", "1"], "invalid float value"),
    ("sweeps", ["n", "--budget", "smoke", "--out", f"{T}/sw", "--trials", "99"], "--trials=99"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--pruner", "hyperband"], "--pruner='hyperband'"),
    ("sweeps", ["beta", "--budget", "huge", "--out", f"{T}/sw"], "--budget='huge'"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--workers", "0"], "--workers=0"),
    ("sweeps", ["n", "--budget", "smoke", "--out", f"{T}/sw", "--beta-range", "1e-9", "1e-2"], "only the beta sweep"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/a_file"], "is a file, not a folder"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/stamped_reduced"], "holds results of budget 'reduced'"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--env", "CartPole-v1"], "CartPole-v1"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--storage", "nosuchdb://x"], "--storage"),
]


def _snapshot(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): (p.stat().st_size if p.is_file() else -1) for p in sorted(root.rglob("*"))}


@pytest.mark.parametrize("command,argv,message", CASES, ids=[f"{c} {' '.join(a)[:60]}" for c, a, _ in CASES])
def test_refused_in_one_line_before_anything_is_written(tmp_path, capsys, monkeypatch, command, argv, message):
    monkeypatch.chdir(tmp_path)  # relative defaults (results/...) would land here: the snapshot sees them
    (tmp_path / "a_file").write_text("keep\n")
    (tmp_path / "stamped_reduced").mkdir()
    (tmp_path / "stamped_reduced" / "BUDGET").write_text("reduced\n")
    (tmp_path / "empty_run").mkdir()
    (tmp_path / "garbage_agent").mkdir()
    (tmp_path / "garbage_agent" / "agent.pt").write_bytes(os.urandom(256))
    before = _snapshot(tmp_path)
    argv = [a.replace(T, str(tmp_path)) for a in argv]
    code = sweeps_main(argv) if command == "sweeps" else harness_main([command, *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.startswith("error: ") and len(err.splitlines()) == 1, err
    assert message in err, err
    assert _snapshot(tmp_path) == before


def test_only_runs_the_matching_trials_and_the_report_lists_the_rest(tmp_path):
    from harness.runner import status_of

    out = tmp_path / "out"
    common = ["--budget", "smoke", "--out", str(out), "--jobs", "1", "algo.hidden=[16,16]", "algo.buffer_size=1000", "eval_episodes=1"]
    assert harness_main(["reproduce", "fig2", "--only", "fig2/hopper/td3/*", *common]) == 0
    from harness.runner import expand

    specs = expand(["fig2"], "smoke", out, extra=["algo.hidden=[16,16]", "algo.buffer_size=1000", "eval_episodes=1"])
    ran = {s.trial_id for s in specs if status_of(s) == "finished"}
    assert ran == {"fig2/hopper/td3/seed0"}
    text = (out / "fig2.md").read_text()
    assert "fig2/hopper/ddpg/seed0` | missing" in text and "TD3 | 1 / 0" in text
