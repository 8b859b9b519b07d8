"""The evidence report's verdicts on synthetic runs whose answer is known: supported, contradicted, undecided."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import yaml

from harness import experiment, report
from harness.report import evidence
from harness.rundir import backfill_manifest
from tests.specs_cache import expand  # composed once per session: the set-up, not the thing tested


def _write_runs(tmp_path, level: dict[str, float], spread: float = 10.0, seeds: int = 5):
    specs = expand(["fig2"], "smoke", tmp_path, seeds=seeds)
    rng = np.random.default_rng(0)
    for s in specs:
        s.run_dir.mkdir(parents=True)
        final = level[s.variant] + spread * rng.normal()
        steps = list(range(0, int(s.config["total_steps"]) + 1, int(s.config["eval_every"])))
        returns = [0.0] + [final] * (len(steps) - 1)  # step 0: untrained, then the run's level
        pd.DataFrame({"step": steps, "mean_return": returns, "std_return": 0.0}).to_csv(s.run_dir / "evaluations.csv", index=False)
        (s.run_dir / "metrics.csv").write_text("step\n")
        (s.run_dir / "config.yaml").write_text(yaml.safe_dump(s.config))
        (s.run_dir / "meta.json").write_text(json.dumps({"status": "finished", "commit": "abc", "wall_time_s": 1.0}))
        backfill_manifest(s.run_dir)  # the manifest (and seal) a finished run records
    return specs


def _claims(path) -> dict[str, str]:
    out = {}
    for line in path.read_text().splitlines():
        if line.startswith("- (") and "**" in line:
            out[line[2:5]] = line.split("**")[1]
    return out


def test_clear_gaps_are_supported_or_contradicted(tmp_path):
    specs = _write_runs(tmp_path, {"Multi-TD3 (N=10)": 300.0, "TD3": 200.0, "DDPG": 250.0, "DBDDPG (K=5)": 100.0})
    path = report.fig2_report(specs, "smoke", tmp_path, {"command": "test"})
    claims = _claims(path)
    assert claims["(1)"] == "supported"        # 300 vs 200, spread 10: every pair ordered
    assert claims["(2)"] == "contradicted"     # TD3 200 below DDPG 250
    assert claims["(3a"] == "supported"        # 300 vs 100
    # (3b): gains 300 - 200 = +100 against 100 - 250 = -150, i.e. +250 return: supported
    assert claims["(3b"] == "supported"
    text = path.read_text()
    assert "yes (CI above 0)" in text  # every variant left step 0 (0 -> its level)


def test_fig2_scores_csv_holds_the_normalised_scores_in_the_crosschecks_format(tmp_path):
    """The report writes the very scores its statistics use; the cross-check script reads them into one dataset per env
    and one over both envs for the variants that ran on both (smoke fig2: hopper only, so one env here, plus a second)."""
    from tests.crosscheck_rliable import load_csv

    specs = _write_runs(tmp_path, {"Multi-TD3 (N=10)": 300.0, "TD3": 200.0, "DDPG": 250.0, "DBDDPG (K=5)": 100.0})
    report.fig2_report(specs, "smoke", tmp_path, {"command": "test"})
    csv = pd.read_csv(tmp_path / "fig2_scores.csv")
    assert list(csv.columns[:4]) == ["algorithm", "task", "run", "score"] and len(csv) == len(specs)
    row = csv[(csv.algorithm == "TD3") & (csv.run == 0)].iloc[0]
    high = experiment.reference("rl_zoo_pybullet").high[row.task]  # fig2's normalisation reference
    norm = (row.raw_score - csv[csv.task == row.task].step0.mean()) / (high - csv[csv.task == row.task].step0.mean())
    assert row.score == pytest.approx(norm)
    extra = csv[csv.algorithm == "TD3"].assign(task="ant")  # TD3 on a second env: the all-tasks set holds TD3 only
    both = tmp_path / "both.csv"
    pd.concat([csv, extra]).to_csv(both, index=False)
    sets = load_csv(both)
    assert sorted(sets) == [f"{both} (all tasks)", f"{both} (ant)", f"{both} ({row.task})"]
    assert list(sets[f"{both} (all tasks)"]) == ["TD3"] and sets[f"{both} (all tasks)"]["TD3"].shape == (5, 2)
    assert sets[f"{both} ({row.task})"]["DDPG"].shape == (5, 1)


def test_overlapping_runs_are_undecided_and_few_runs_decide_nothing(tmp_path, monkeypatch):
    import functools

    from harness.report import power_gain

    # An undecided difference of gains gets a line saying what it would take, by simulation; its numbers are
    # tests/test_power_gain.py's to check, here only that it is there: 50 data sets of 200 resamples, not 500 of 1,000
    monkeypatch.setattr(power_gain, "runs_needed_line", functools.partial(power_gain.runs_needed_line, sims=50, reps=200))
    specs = _write_runs(tmp_path / "a", {"Multi-TD3 (N=10)": 200.0, "TD3": 200.0, "DDPG": 200.0, "DBDDPG (K=5)": 200.0}, spread=50.0)
    path = report.fig2_report(specs, "smoke", tmp_path / "a", {"command": "test"})
    claims = _claims(path)
    assert claims["(1)"] == "undecided" and claims["(2)"] == "undecided"
    lines = path.read_text().splitlines()
    gains = next(i for i, x in enumerate(lines) if x.startswith("- (3b"))
    under = [x for x in lines[gains + 1:gains + 4] if x.startswith("  - what it would take: ")]  # among its sub-lines
    assert claims["(3b"] == "undecided" and len(under) == 1 and "200 samples each, on 50 smoothed-bootstrap data sets" in under[0]
    # an exact test holds at any size: a huge gap at 4 v 4 runs decides (p = 2 / C(8, 4) = 0.029), at 2 v 2 it cannot
    # (the smallest two-sided p is 2 / C(4, 2) = 0.33), and below 5 runs there is no bootstrap interval beside it
    specs = _write_runs(tmp_path / "b", {"Multi-TD3 (N=10)": 900.0, "TD3": 100.0, "DDPG": 100.0, "DBDDPG (K=5)": 100.0}, seeds=4)
    text = report.fig2_report(specs, "smoke", tmp_path / "b", {"command": "test"}).read_text()
    assert _claims(tmp_path / "b" / "fig2.md")["(1)"] == "supported" and "p = 0.0286 (U = 16, 4 v 4 runs)" in text
    assert "(no CI: fewer than 5 runs)" in text
    specs = _write_runs(tmp_path / "c", {"Multi-TD3 (N=10)": 900.0, "TD3": 100.0, "DDPG": 100.0, "DBDDPG (K=5)": 100.0}, seeds=2)
    claims = _claims(report.fig2_report(specs, "smoke", tmp_path / "c", {"command": "test"}))
    assert claims["(1)"] == "undecided"


def test_normalisation_uses_step0_and_the_reference_and_keeps_raw_scores_where_it_has_none():
    scores = pd.DataFrame({"env": ["hopper"] * 2 + ["InvertedPendulum-v5"] * 2, "variant": ["TD3"] * 4, "seed": [0, 1, 0, 1],
                           "step0": [10.0, 30.0, 5.0, 7.0], "score": [20.0 + 2662.0, 20.0, 900.0, 1000.0], "final_step": [300] * 4})
    norm = evidence.normalised(scores, experiment.reference("rl_zoo_pybullet").high)
    assert norm.norm.tolist()[:2] == pytest.approx([1.0, 0.0])  # low = mean step-0 (20), high = RL Zoo TD3 on Hopper (2682)
    assert norm.norm.tolist()[2:] == [900.0, 1000.0] and norm.high.isna().tolist()[2:] == [True, True]  # no reference: raw
    assert evidence.normalised(scores).norm.tolist() == scores.score.tolist()  # no reference at all: every score raw


def test_run_score_is_the_mean_of_the_last_evaluations():
    curves = pd.DataFrame({"env": "e", "variant": "v", "seed": 0, "step": [0, 1, 2, 3, 4], "mean_return": [5.0, 1.0, 2.0, 3.0, 7.0]})
    trials = pd.DataFrame({"env": ["e"], "variant": ["v"], "seed": [0], "status": ["finished"]})
    s = evidence.run_scores(curves, trials).iloc[0]
    assert s.step0 == 5.0 and s.score == pytest.approx((2.0 + 3.0 + 7.0) / 3)


def test_a_claim_without_a_seed_common_to_every_env_is_undecided_not_a_crash():
    from harness.report import returns

    rows = [{"env": env, "variant": v, "seed": seed, "step0": 0.0, "score": 100.0 + seed, "final_step": 300}
            for v in ("Multi-TD3 (N=10)", "TD3") for env, seeds in (("hopper", range(0, 5)), ("ant", range(5, 10))) for seed in seeds]
    norm = evidence.normalised(pd.DataFrame(rows), experiment.reference("rl_zoo_pybullet").high)
    data = returns.Data(norm, ["Multi-TD3 (N=10)", "TD3"], ["hopper", "ant"], True)
    lines = returns.claims_section(experiment.load("fig2", "smoke"), data, {}, "smoke", "")
    (line,) = [x for x in lines if x.startswith("- (1)")]
    assert line == "- (1) Multi-TD3 beats TD3: undecided (no seed of both finished on every one of hopper, ant)"
    assert not any("Holm" in x for x in lines)  # nothing was tested, so there is no family to correct
