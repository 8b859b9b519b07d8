"""Learning check (slow, run in CI): TD3 and Multi-TD3 (N = 3) solve Pendulum-v1 within 15,000 steps."""

from __future__ import annotations

import csv

import pytest
from joblib import Parallel, delayed

from harness import config as harness_config
from harness.train import run_trial


def _train(tmp_path, algo: str, *extra: str):
    cfg = harness_config.load([f"algo={algo}", "env=pendulum", "seed=0", "total_steps=15000", "eval_every=2500",
                               "eval_episodes=5", "checkpoint_every=0", "progress=false", f"run_dir={tmp_path / algo}", *extra])
    run_dir = run_trial(harness_config.to_container(cfg), progress=False)
    with open(run_dir / "evaluations.csv") as f:
        return [float(r["mean_return"]) for r in csv.DictReader(f)]


@pytest.mark.slow
def test_td3_and_multi_td3_solve_pendulum(tmp_path):
    jobs = [("td3",), ("multi_td3", "algo.n_heads=3")]
    curves = dict(zip(["td3", "multi_td3"], Parallel(n_jobs=2)(delayed(_train)(tmp_path, *job) for job in jobs)))
    for algo, curve in curves.items():
        assert max(curve) > -400, f"{algo} never reached -400 within 15,000 steps: {curve}"
        assert curve[0] < -700, f"{algo} started suspiciously well: {curve}"
