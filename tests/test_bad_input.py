"""Every malformed input a probe tried: one `error:` line, exit 2, and nothing written (not a file, not a folder). Each
message is checked for what it must say (the key or option, its value, and what is allowed or what to do), so an error
that merely echoes the input does not pass.

`python -m pytest -q tests/test_bad_input.py` counts them: one test per input.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from harness import config as harness_config
from harness.__main__ import main as harness_main
from sweeps.__main__ import main as sweeps_main

T = "{tmp}"  # placeholder for the test's own folder
SMOKE = ["budget=smoke", "progress=false", f"run_dir={T}/run"]

BUDGETS = ", ".join(harness_config.group_options("budget"))
ALGOS = ", ".join(harness_config.group_options("algo"))
# a CUDA index no machine has: refused on a CPU host (no CUDA) and on a GPU host (no such index) alike
CUDA_99 = ("device='cuda:99': this machine has" if torch.cuda.is_available() else "device='cuda:99': no CUDA device is available here; use device=cpu")

CASES = [  # (command, argv, the message: the key or option, its value, and what is allowed or what to do)
    # train: config values, keys, envs, devices, paths
    ("train", ["algo=td4", *SMOKE], f"algo='td4': unknown algo; known are {ALGOS}"),
    ("train", ["env=CartPole-v1", *SMOKE], "env='CartPole-v1': its action space is Discrete(2); allowed are envs with a flat Box action space"),
    ("train", ["env=NoSuchEnv-v0", *SMOKE], "env='NoSuchEnv-v0': not a registered Gymnasium id; use an alias (env=ant | "),
    ("train", ["device=cuda:99", *SMOKE], CUDA_99),
    ("train", ["device=tpu", *SMOKE], "device='tpu': allowed is cpu, cuda, cuda:<index> or auto"),
    ("train", ["seed=-1", *SMOKE], "seed=-1: allowed is a whole number in [0, 2^32)"),
    ("train", ["seed=1e30", *SMOKE], "seed=1e+30: allowed is a whole number in [0, 2^32)"),
    ("train", ["seed=abc", *SMOKE], "seed='abc': expected a whole number"),
    ("train", ["total_steps=0", *SMOKE], "total_steps=0: allowed is a whole number >= 1"),
    ("train", ["eval_every=0", *SMOKE], "eval_every=0: allowed is a whole number >= 1"),
    ("train", ["eval_episodes=-3", *SMOKE], "eval_episodes=-3: allowed is a whole number >= 1"),
    ("train", ["precision=fp16", *SMOKE], "precision='fp16': allowed is fp32 or bf16"),
    ("train", ["threads=0", *SMOKE], "threads=0: allowed is a whole number >= 1"),
    ("train", ["algo.gamma=1.5", *SMOKE], "algo.gamma=1.5: allowed is a number in [0, 1]"),
    ("train", ["algo.tau=0", *SMOKE], "algo.tau=0: allowed is a number in (0, 1]"),
    ("train", ["algo.hidden=[0,256]", *SMOKE], "algo.hidden=[0, 256]: allowed is a list of widths >= 1"),
    ("train", ["algo.hidden=256", *SMOKE], "algo.hidden=256: expected a list, e.g. [256, 256]"),
    ("train", ["algo.critic_lr=-1", *SMOKE], "algo.critic_lr=-1: allowed is a number > 0"),
    ("train", ["algo.batch_size=2.5", *SMOKE], "algo.batch_size=2.5: expected a whole number"),
    ("train", ["algo.expl_noise=nan", *SMOKE], "algo.expl_noise=nan: expected a finite number"),
    ("train", ["algo=multi_td3", "algo.n_heads=0", *SMOKE], "algo.n_heads=0: allowed is a whole number >= 1"),
    ("train", ["algo=multi_td3", "algo.mask_prob=0", *SMOKE], "algo.mask_prob=0: allowed is a number in (0, 1]"),
    ("train", ["algo=multi_td3", "algo.beta=-1", *SMOKE], "algo.beta=-1: allowed is a number >= 0"),
    ("train", ["algo=dbddpg", "algo.confidence_rule=weird", *SMOKE], "algo.confidence_rule='weird': allowed is relative or absolute"),
    ("train", ["algo=sb3_td3", "algo.train_freq=2", *SMOKE], "algo.train_freq=2: allowed is 1 (one env step per rollout"),
    ("train", ["algo.nosuchkey=1", *SMOKE], "algo.nosuchkey: unknown key; allowed here are actor_lr, batch_size, buffer_size,"),
    ("train", ["nosuchkey=1", *SMOKE], "nosuchkey: unknown key; allowed here are algo, budget, checkpoint_every,"),
    ("train", ["budget=huge", *SMOKE], f"budget='huge': unknown budget; known are {BUDGETS}"),
    ("train", ["notakeyvalue", *SMOKE], "'notakeyvalue': expected key=value (e.g. seed=1, algo.batch_size=128)"),
    ("train", ["budget=smoke", "progress=false", f"run_dir={T}/a_file"], f"run_dir='{T}/a_file': is a file, not a folder; choose another run_dir"),
    ("train", ["budget=smoke", "progress=false", "run_dir=/proc/harness-bad-input/run"],
     "run_dir='/proc/harness-bad-input/run': cannot write there (No such file or directory); choose another run_dir"),
    # reproduce
    ("reproduce", ["fig9"], "argument target: invalid choice: 'fig9' (choose from 'fig2', 'fig3', 'table1', 'all'"),
    ("reproduce", ["fig2", "--jobs", "abc", "--out", f"{T}/out"], "argument --jobs: invalid int value: 'abc'"),
    ("reproduce", ["fig2", "--jobs", "0", "--out", f"{T}/out"], "--jobs=0: allowed is a whole number from 1 to 1024"),
    ("reproduce", ["fig2", "--seeds", "0", "--out", f"{T}/out"], "--seeds=0: allowed is a whole number from 1 to 1000"),
    ("reproduce", ["fig2", "--budget", "huge", "--out", f"{T}/out"], f"--budget='huge': unknown budget; known are {BUDGETS}"),
    ("reproduce", ["fig2", "--budget", "smoke", "--out", f"{T}/a_file"], f"--out='{T}/a_file': is a file, not a folder; choose a folder"),
    ("reproduce", ["fig2", "--budget", "smoke", "--out", f"{T}/stamped_reduced"],
     f"--out='{T}/stamped_reduced': holds results of budget 'reduced', not 'smoke'; each budget has its own folder"),
    ("reproduce", ["fig2", "--budget", "smoke", "--backend", "spark", "--out", f"{T}/out"],
     "argument --backend: invalid choice: 'spark' (choose from 'loky', 'dask', 'slurm')"),
    ("reproduce", ["fig2", "--budget", "smoke", "--out", f"{T}/out", "device=cuda:99"], CUDA_99),
    ("reproduce", ["fig2", "--budget", "smoke", "--out", f"{T}/out", "algo.nosuch=1"], "algo.nosuch: unknown key; allowed here are actor_lr,"),
    ("reproduce", ["fig2", "--budget", "smoke", "--out", "/proc/harness-bad-input/out"],
     "--out='/proc/harness-bad-input/out': cannot write there (No such file or directory); choose another folder"),
    ("reproduce", ["fig2", "--budget", "smoke", "--out", f"{T}/out", "--frobnicate"], "unrecognized arguments: --frobnicate"),
    # evaluate
    ("evaluate", [f"{T}/no_such_run"], f"{T}/no_such_run: no such run directory"),
    ("evaluate", [f"{T}/empty_run"], f"{T}/empty_run: no config.yaml, so nothing says which run this is"),
    # a corrupted agent.pt of a real run: tests/test_evaluate.py
    ("evaluate", [f"{T}/garbage_agent"], f"{T}/garbage_agent: no config.yaml, so nothing says which run this is"),
    ("evaluate", [f"{T}/garbage_agent", "--episodes", "0"], "--episodes 0: must be a whole number >= 1"),
    ("evaluate", [f"{T}/garbage_agent", "--video", f"{T}/x.avi"], f"--video {T}/x.avi: cannot write .avi; use FILE.gif (Pillow) or FILE.mp4"),
    ("evaluate", [], "the following arguments are required: RUN_DIR"),
    # profile, bench
    ("profile", ["--iterations", "0", "budget=smoke"], "--iterations=0: allowed is a whole number from 1 to 10000000"),
    ("profile", ["algo=td4"], f"algo='td4': unknown algo; known are {ALGOS}"),
    ("bench", ["--n", "0,2", "--out", f"{T}/bench"], "--n='0,2': allowed is a comma-separated list of whole numbers >= 1"),
    ("bench", ["--precision", "fp16", "--out", f"{T}/bench"], "--precision='fp16': allowed are fp32, bf16 or fp32,bf16"),
    ("bench", ["--device", "cuda:99", "--out", f"{T}/bench"], CUDA_99),
    ("bench", ["--out", f"{T}/a_file"], f"--out='{T}/a_file': is a file, not a folder; choose a folder (default: results/bench)"),
    ("unknown-command", [], "unknown command 'unknown-command'; known are train, reproduce, evaluate, profile, bench"),
    # sweeps
    ("sweeps", ["gamma", "--budget", "smoke", "--out", f"{T}/sw"], "sweep='gamma': unknown sweep; known are beta, n"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--sampler-seed", "-1"], "--sampler-seed=-1: allowed is a whole number in [0, 2^32)"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--beta-range", "1e-9", "inf"], "--beta-range=1e-09 inf: allowed is 0 < low < high < inf"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--beta-range", "1e-2", "1e-9"], "--beta-range=0.01 1e-09: allowed is 0 < low < high < inf"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--beta-range", "x", "1"], "argument --beta-range: invalid float value: 'x'"),
    ("sweeps", ["n", "--budget", "smoke", "--out", f"{T}/sw", "--trials", "99"], "--trials=99: the n sweep is a grid of 5 points; allowed is 1..5"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--pruner", "hyperband"], "--pruner='hyperband': allowed are median, none"),
    ("sweeps", ["beta", "--budget", "huge", "--out", f"{T}/sw"], f"--budget='huge': unknown budget; known are {BUDGETS}"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--workers", "0"], "--workers=0: allowed is a whole number from 1 to 1024"),
    ("sweeps", ["n", "--budget", "smoke", "--out", f"{T}/sw", "--beta-range", "1e-9", "1e-2"], "--beta-range: only the beta sweep has a beta range"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/a_file"], f"--out='{T}/a_file': is a file, not a folder; choose a folder"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/stamped_reduced"],
     f"--out='{T}/stamped_reduced': holds results of budget 'reduced', not 'smoke'; each budget has its own folder"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--env", "CartPole-v1"],
     "env='CartPole-v1': its action space is Discrete(2); allowed are envs with a flat Box action space"),
    ("sweeps", ["beta", "--budget", "smoke", "--out", f"{T}/sw", "--storage", "nosuchdb://x"], "--storage='nosuchdb://x': cannot connect (NoSuchModuleError"),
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
    message = message.replace(T, str(tmp_path))
    code = sweeps_main(argv) if command == "sweeps" else harness_main([command, *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.startswith("error: ") and len(err.splitlines()) == 1, err
    assert message in err, err
    assert _snapshot(tmp_path) == before


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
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
