"""Learning check (slow, run in CI): TD3 and Multi-TD3 (N = 3) solve Pendulum-v1 within 15,000 steps.

A run stops at its first evaluation above the bar: what is asserted is that the bar is reached within 15,000 steps, so
the steps after it would change nothing (a broken algorithm still trains all 15,000 steps and fails). Evaluated every 500
steps, so that it stops soon after it gets there.

The networks are 64 x 64 instead of the shipped 256 x 256: what this checks is the update rules (a wrong target, sign,
delay or head mixing learns nothing at any width), and an update of the narrow networks costs a fifth as much (the test
took 141-183 s on two quiet cores with the shipped widths, ~35 s with these at seed 0). Every other key is the shipped
config. Measured here with these widths (seed: steps to the bar, TD3 / Multi-TD3): 0: 8,500 / 10,000; 1: 7,500 / 9,500;
2: 5,000 / 5,500. Seed 2 is the one run: every seed tried got there within two thirds of the 15,000 steps, and a broken
update at any seed trains all 15,000 and fails, so the seed changes the test's time, not what it can catch."""

from __future__ import annotations

import csv

import pytest
from joblib import Parallel, delayed

from harness import config as harness_config
from harness.train import TrialStopped, run_trial

SOLVED = -400.0  # mean return over 5 greedy episodes: an untrained policy scores about -1,200 to -1,500


def _solved(step: int, evaluations: list[dict]) -> bool:
    return evaluations[-1]["mean_return"] > SOLVED


def _train(tmp_path, algo: str, *extra: str):
    cfg = harness_config.load([f"algo={algo}", "env=pendulum", "seed=2", "total_steps=15000", "eval_every=500", "algo.hidden=[64,64]",
                               "eval_episodes=5", "checkpoint_every=0", "progress=false", f"run_dir={tmp_path / algo}", *extra])
    try:
        run_trial(harness_config.to_container(cfg), progress=False, on_evaluation=_solved)
    except TrialStopped:  # reached the bar: evaluations.csv holds every evaluation up to it
        pass
    with open(tmp_path / algo / "evaluations.csv") as f:
        return [float(r["mean_return"]) for r in csv.DictReader(f)]


@pytest.mark.slow
def test_td3_and_multi_td3_solve_pendulum(tmp_path):
    jobs = [("td3",), ("multi_td3", "algo.n_heads=3")]
    curves = dict(zip(["td3", "multi_td3"], Parallel(n_jobs=2)(delayed(_train)(tmp_path, *job) for job in jobs)))
    for algo, curve in curves.items():
        assert max(curve) > SOLVED, f"{algo} never reached {SOLVED} within 15,000 steps: {curve}"
        assert curve[0] < -700, f"{algo} started suspiciously well: {curve}"
        assert len(curve) <= 15000 // 500 + 1  # at most the evaluations of 15,000 steps
