"""`reproduce explore` (issue 13): success in evaluation and training, visits, head spread, the report's statistics and verdicts."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from harness import config as harness_config
from harness.__main__ import main
from harness.experiment import load as load_experiment
from harness.report import explore_report
from harness.report.explore_data import load_explore, summarise_success
from harness.report.stats import fisher_verdict, kaplan_meier, km_median, smallest_decisive_count, wilson_interval
from harness.rundir import backfill_manifest
from harness.train import EVAL_COLUMNS, Trial, episode_seed, evaluate_episodes, visit_histogram
from tests.specs_cache import expand  # composed once per session: the set-up, not the thing tested

MC = "MountainCarContinuous-v0"


class BangBang:
    """A scripted MountainCar policy: full force in the direction of motion (pushing left from rest), which pumps energy
    into the swing and reaches the flag well within the 999-step limit. With `only_left_of`, it acts only in episodes
    that start left of that position, and otherwise does nothing (and so never reaches the flag)."""

    def __init__(self, only_left_of: float | None = None):
        self.only_left_of, self.active = only_left_of, True

    def act(self, obs, explore):
        position, velocity = float(obs[0]), float(obs[1])
        if velocity == 0.0 and self.only_left_of is not None:  # an episode's first state (starts at rest)
            self.active = position < self.only_left_of
        if not self.active:
            return np.zeros(1, np.float32)
        return np.array([1.0 if velocity > 0 else -1.0], np.float32)


def _rollout(policy, reset_seed: int) -> tuple[int, bool]:
    """(steps, terminated) of one MountainCar episode under `policy`, written out plainly (the reference)."""
    import gymnasium as gym

    env = gym.make(MC)
    obs, _ = env.reset(seed=reset_seed)
    for t in range(1, 10_000):
        obs, _, terminated, truncated, _ = env.step(policy.act(obs, explore=False))
        if terminated or truncated:
            env.close()
            return t, bool(terminated)
    raise AssertionError("no time limit")


def test_success_rate_counts_the_episodes_that_reach_the_flag():
    steps, reached = _rollout(BangBang(), episode_seed(0, 0, stream=1))
    assert reached and steps < 999  # the scripted policy does reach the flag, before the time limit
    returns, terminated = evaluate_episodes(BangBang(), MC, seed=0, episodes=3)
    assert terminated == [True, True, True] and all(r > 90 for r in returns)  # +100 minus the action cost
    returns, terminated = evaluate_episodes(type("Idle", (), {"act": lambda self, o, explore: np.zeros(1, np.float32)})(), MC, 0, 2)
    assert terminated == [False, False] and returns == [0.0, 0.0]  # truncated at 999 steps: no success
    # a policy that acts only from some start states: the fraction is exactly that of the episodes that terminate
    policy = BangBang(only_left_of=-0.5)
    expected = [_rollout(BangBang(only_left_of=-0.5), episode_seed(0, ep, stream=1))[1] for ep in range(8)]
    assert 0 < sum(expected) < 8  # both kinds of episode are among the eight
    assert evaluate_episodes(policy, MC, 0, 8)[1] == expected


def _mountaincar_cfg(tmp_path, *extra):
    return harness_config.to_container(harness_config.load(
        ["algo=td3", "env=mountaincar", "total_steps=1200", "start_steps=0", "eval_every=600", "eval_episodes=4", "log_every=100",
         "checkpoint_every=0", "algo.hidden=[16,16]", "algo.buffer_size=2000", "progress=false", f"run_dir={tmp_path}", *extra]))


def test_trial_records_success_rate_and_first_success_step(tmp_path, monkeypatch):
    """A trial on MountainCar driven by the scripted policy: evaluations.csv's success_rate is the fraction of evaluation
    episodes that terminate, and first_success_step is the step at which the first training episode did."""
    from harness.train import run_trial

    policy = BangBang(only_left_of=-0.5)
    seen = []

    def scripted(self):
        self.agent.act = policy.act
        self.agent.update = lambda: {}
        seen.append(self)
        return original(self)

    original = Trial.run
    monkeypatch.setattr(Trial, "run", scripted)
    run_trial(_mountaincar_cfg(tmp_path))
    ev = pd.read_csv(tmp_path / "evaluations.csv")
    assert list(ev.columns) == [*EVAL_COLUMNS, "success_rate"]
    expected = np.mean([_rollout(BangBang(only_left_of=-0.5), episode_seed(0, ep, stream=1))[1] for ep in range(4)])
    assert ev.success_rate.tolist() == [expected] * 3  # the same scripted policy at steps 0, 600 and 1200
    # training: the first episode that terminates ends at the first success step
    t, first, ep = 0, None, 0
    while t < 1200:
        steps, reached = _rollout(BangBang(only_left_of=-0.5), episode_seed(0, ep, stream=0))
        if reached and first is None and t + steps <= 1200:
            first = t + steps
        t, ep = t + steps, ep + 1
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert first is not None and meta["first_success_step"] == first
    assert meta["train_successes"] == sum(1 for r in seen[0].episode_returns if r > 50)
    with np.load(tmp_path / "visits.npz") as z:
        assert z["counts"].sum() == 1200 and z["counts"].shape == (50, 50)  # every transition of the buffer, in bounds
        assert z["x_edges"][0] == pytest.approx(-1.2) and z["x_edges"][-1] == pytest.approx(0.6)
        assert z["y_edges"][0] == pytest.approx(-0.07) and z["y_edges"][-1] == pytest.approx(0.07)


def test_no_success_column_or_field_for_envs_without_a_success_rule(tmp_path):
    from harness.train import run_trial

    cfg = harness_config.to_container(harness_config.load(
        ["algo=td3", "env=pendulum", "total_steps=200", "start_steps=100", "eval_every=100", "eval_episodes=1", "log_every=50",
         "algo.hidden=[16,16]", "algo.buffer_size=1000", "progress=false", f"run_dir={tmp_path}"]))
    run_trial(cfg)
    assert (tmp_path / "evaluations.csv").read_text().splitlines()[0] == ",".join(EVAL_COLUMNS)
    assert "first_success_step" not in json.loads((tmp_path / "meta.json").read_text())


def test_env_success_rule_is_checked_before_any_file(tmp_path):
    from harness.config import ConfigError
    from harness.train import run_trial

    cfg = _mountaincar_cfg(tmp_path / "run")
    with pytest.raises(ConfigError, match="env.success='reached': allowed is terminated"):
        run_trial({**cfg, "env": {**cfg["env"], "success": "reached"}})
    assert not (tmp_path / "run").exists()


def test_visit_histogram_uses_fixed_bins_over_the_bounds():
    low, high = np.array([-1.2, -0.07]), np.array([0.6, 0.07])
    obs = np.array([[-1.2, -0.07], [0.6, 0.07], [-0.5, 0.01], [5.0, 0.0]])  # the corners, the middle, one outside
    counts, xe, ye = visit_histogram(obs, low, high, bins=4)
    assert counts.sum() == 4 and counts[0, 0] == 1 and counts[3, 3] == 1 and counts[3, 2] == 1  # outside: into the edge bin
    assert counts[1, 2] == 1 and np.allclose(xe, np.linspace(-1.2, 0.6, 5)) and np.allclose(ye, np.linspace(-0.07, 0.07, 5))


def test_head_spread_is_the_mean_pairwise_distance_of_the_heads_actions():
    import torch

    from tests.conftest import fill, make_agent

    for beta in (0.0, 1e-6):
        agent = make_agent("multi_td3", n_heads=4, beta=beta, mask_prob=0.5, policy_delay=1)
        fill(agent)
        batch = agent.buffer.sample(8, torch.Generator().manual_seed(0))
        _, metrics = agent.actor_loss(batch)
        with torch.no_grad():
            a = agent.actor(batch.obs)  # [N, B, A]
            pairs = [(a[i] - a[j]).norm(dim=-1).mean() for i in range(4) for j in range(4) if i < j]
        torch.testing.assert_close(metrics["head_spread"], torch.stack(pairs).mean())
        assert not metrics["head_spread"].requires_grad
    one = make_agent("multi_td3", n_heads=1)
    fill(one)
    # one head has no pair to be apart: logged as 0, so metrics.csv has the same columns for every N
    assert float(one.actor_loss(one.buffer.sample(8, torch.Generator().manual_seed(0)))[1]["head_spread"]) == 0.0


# --- the report's statistics --------------------------------------------------------------------------
def test_wilson_interval_matches_newcombes_worked_values():
    """Newcombe (1998), Statistics in Medicine 17:857, Table I, method 3 (Wilson score, no continuity correction)."""
    for k, n, lo, hi in [(81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611), (1, 29, 0.0061, 0.1718)]:
        got = wilson_interval(k, n)
        assert got == pytest.approx((lo, hi), abs=5e-5), (k, n, got)
    assert wilson_interval(10, 10)[1] == 1.0 and wilson_interval(0, 10)[0] == 0.0
    assert all(np.isnan(wilson_interval(0, 0)))


def test_verdicts_follow_one_sided_fisher_tests():
    assert fisher_verdict(5, 5, 0, 5)[0] == "supported"  # p = 1/252
    assert fisher_verdict(0, 5, 5, 5)[0] == "contradicted"
    assert fisher_verdict(3, 5, 1, 5)[0] == "undecided"  # p = 0.26: this few seeds cannot tell
    assert fisher_verdict(1, 1, 0, 1)[0] == "undecided"
    verdict, p_more, p_less = fisher_verdict(5, 5, 0, 5)
    assert p_more == pytest.approx(1 / 252) and p_less == 1.0


def test_kaplan_meier_counts_censored_seeds_as_censored_not_as_events():
    times, observed = [100, 300, 300, 200], [True, False, False, True]  # two seeds never succeeded: censored at T = 300
    steps, surviving = kaplan_meier(times, observed)
    assert steps.tolist() == [0, 100, 200] and (1 - surviving).tolist() == [0.0, 0.25, 0.5]  # no event at 300
    assert km_median(times, observed) == 200
    assert km_median([100, 300, 300], [True, False, False]) is None  # a third of the seeds: the median is never reached


def _synthetic(tmp_path, outcome):
    """Run directories for every explore trial at the smoke budget (300 steps), with 5 seeds and 4 evaluation episodes:
    `outcome[variant]` = per seed (final success_rate, first_success_step or None)."""
    specs = expand(["explore"], "smoke", tmp_path, seeds=5, extra=["eval_episodes=4"])
    for s in specs:
        s.run_dir.mkdir(parents=True)
        final, first = outcome[s.variant][s.seed]
        pd.DataFrame({"step": range(0, 400, 100), "mean_return": [-1.0, -1.0, -1.0, 90 * final], "std_return": 0.0,
                      "success_rate": [0.0, 0.0, 0.0, final]}).to_csv(s.run_dir / "evaluations.csv", index=False)
        pd.DataFrame({"step": [100, 200, 300], "head_spread": [0.3, 0.2, 0.1]}).to_csv(s.run_dir / "metrics.csv", index=False)
        counts = np.zeros((50, 50), np.int64)
        counts[10 + s.seed, 25] = 300
        np.savez_compressed(s.run_dir / "visits.npz", counts=counts, x_edges=np.linspace(-1.2, 0.6, 51), y_edges=np.linspace(-0.07, 0.07, 51))
        (s.run_dir / "config.yaml").write_text(yaml.safe_dump(s.config))
        (s.run_dir / "meta.json").write_text(json.dumps({"status": "finished", "wall_time_s": 1.0, "commit": "abc",
                                                         "first_success_step": first, "train_successes": 0 if first is None else 1}))
        backfill_manifest(s.run_dir)  # the manifest (and seal) a finished run records
    return specs


def reseal(run_dir: Path) -> None:
    """A synthetic run's files changed after it was written: record its manifest (and seal) afresh."""
    meta = json.loads((run_dir / "meta.json").read_text())
    (run_dir / "meta.json").write_text(json.dumps({k: v for k, v in meta.items() if k not in ("manifest", "seal")}))
    backfill_manifest(run_dir)


def test_report_counts_successes_censors_and_judges_the_claims(tmp_path):
    """Multi-TD3 (beta=1e-6) reaches the goal in all five seeds, TD3 in none: supported. The penalty: beta=1e-6 vs beta=0
    at 5 and 4 of 5: undecided. A seed that never succeeded in training is censored at T = 300, never counted as 300."""
    solved = [(1.0, 120), (1.0, 250), (0.75, 180), (1.0, 60), (1.0, 200)]
    outcome = {"Multi-TD3 (N=5, beta=1e-6)": solved, "Multi-TD3 (N=5, beta=0)": [*solved[:4], (0.25, None)],
               "TD3": [(0.0, None)] * 4 + [(0.25, 120)], "DDPG": [(0.0, None)] * 5, "DBDDPG (K=5)": [(0.0, None)] * 5}
    specs = _synthetic(tmp_path, outcome)
    _, trials = load_explore(specs)
    summary = summarise_success(trials, list(outcome)).set_index("variant")
    mt, td3, beta0 = summary.loc["Multi-TD3 (N=5, beta=1e-6)"], summary.loc["TD3"], summary.loc["Multi-TD3 (N=5, beta=0)"]
    assert (mt.solved, mt.n, mt.successes, mt.episodes) == (5, 5, 19, 20)  # 0.75 of 4 episodes: 3 successes, and solved
    assert (mt.median_first, mt.km_median) == (180, 180)
    assert (td3.solved, td3.successes, td3.reached, td3.censored, td3.censored_at) == (0, 1, 1, 4, [300])
    assert td3.median_first == 120  # the one success, not the median of [120, 300, 300, 300, 300]
    assert np.isnan(td3.km_median)  # 1 of 5 seeds: the Kaplan-Meier median is never reached
    assert (beta0.solved, beta0.reached, beta0.median_first, beta0.km_median) == (4, 4, 150, 180)
    text = explore_report(specs, "smoke", tmp_path, {"jobs": 1, "wall_time_s": 1.0}).read_text()
    lines = text.splitlines()

    def claim(start):
        return next(x for x in lines if x.startswith(start))

    final = claim("- **Multi-TD3 reaches the goal in more seeds than TD3** (final policy")
    assert "**supported at this budget**" in final and "5 of 5 seeds, TD3: 0 of 5" in final and "p = 0.004" in final
    training = claim("- **Multi-TD3 reaches the goal in more seeds than TD3** (reached")
    assert "**supported at this budget**" in training and "5 of 5 seeds, TD3: 1 of 5" in training and "p = 0.024" in training
    penalty = claim("- **the penalty adds to Thompson sampling** (final policy")
    assert "**undecided at this budget**" in penalty and "5 of 5 seeds, Multi-TD3 (N=5, beta=0): 4 of 5" in penalty
    assert "p = 0.500" in penalty
    holm = claim("- **Holm over the 4 claims")  # the claims' Fisher p in the claimed direction, step-down adjusted
    assert "(survives)" in holm and "(does not survive)" in holm
    td3_row = claim("| TD3 | 1 of 5 |")
    assert td3_row == "| TD3 | 1 of 5 | 120 | not reached (> 300) | 4 (censored at 300) | 120 |"  # never 300 as a first success
    assert "| TD3 | 5 | 0 of 5 | [0%, 43%] | 1 of 20 |" in text  # Wilson 95% for 0 of 5
    # the return statistics: score = mean of the last 3 evaluations, e.g. (-1 - 1 + 90 x 0.75) / 3 = 21.8 (hand-computed)
    assert claim("- On the return: P(Multi-TD3 (N=5, beta=1e-6) > TD3)") == (
        "- On the return: P(Multi-TD3 (N=5, beta=1e-6) > TD3) = 1.00 [1.00, 1.00], exact two-sided rank test p = 0.00794 (5 v 5 runs): "
        "supported")  # every one of 5 above every one of 5: 2 / C(10, 5), the test decides, not the interval
    # 4 of 5 beta=1e-6 scores (29.3) tie 3 and beat 2 of beta=0's, the fifth (21.8) ties 1 and beats 1: (4 x 3.5 + 1.5) / 25
    assert claim("- On the return: P(Multi-TD3 (N=5, beta=1e-6) > Multi-TD3 (N=5, beta=0)) = 0.62 [")
    assert claim("| TD3 | 5 | -0.67 [")  # IQM of (-0.67 x 4, 6.83): the middle three of five
    for fig in ("explore_first_success.png", "explore_returns.png", "explore_visits.png", "explore_head_spread.png"):
        assert (tmp_path / "figures" / fig).stat().st_size > 0


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_explore_end_to_end_at_smoke(tmp_path):
    """The real command, tiny: every variant trains on MountainCar, writes visits.npz and success columns; the report exists."""
    out = tmp_path / "out"
    code = main(["reproduce", "explore", "--budget", "smoke", "--out", str(out), "--jobs", "2", "algo.hidden=[16,16]",
                 "algo.buffer_size=1000", "total_steps=200", "eval_every=200"])
    assert code == 0
    runs = sorted(out.glob("runs/explore/mountaincar/*/seed0"))
    assert [r.parent.name for r in runs] == ["dbddpg_k_5", "ddpg", "multi_td3_n_5_beta_0", "multi_td3_n_5_beta_1e_6", "td3"]
    for r in runs:
        with np.load(r / "visits.npz") as z:
            assert z["counts"].sum() == 200
        assert pd.read_csv(r / "evaluations.csv").columns.tolist() == [*EVAL_COLUMNS, "success_rate"]
        assert "first_success_step" in json.loads((r / "meta.json").read_text())
    assert "head_spread" in pd.read_csv(out / "runs/explore/mountaincar/multi_td3_n_5_beta_0/seed0/metrics.csv")
    text = (out / "explore.md").read_text()
    assert text.startswith("# Deep exploration on MountainCarContinuous") and "**Budget: `smoke`.**" in text
    assert "## Claims" in text and (out / "figures" / "explore_visits.png").exists()


def test_outside_reference_counts_runs_at_gymnasiums_solved_threshold(tmp_path):
    """Scores (mean of the last 3 evaluations) of 90.0 and 95 count as solved (gymnasium's reward_threshold 90 for
    MountainCarContinuous-v0); 89.9 does not. RL Zoo's tuned TD3 and DDPG are named with their steps and noise."""
    outcome = {v: [(0.0, None)] * 5 for v in ("Multi-TD3 (N=5, beta=1e-6)", "Multi-TD3 (N=5, beta=0)", "TD3", "DDPG", "DBDDPG (K=5)")}
    specs = _synthetic(tmp_path, outcome)
    last3 = {("TD3", 0): [95.0] * 3, ("TD3", 1): [90.0] * 3, ("TD3", 2): [89.9] * 3, ("DDPG", 4): [80.0, 100.0, 90.0]}
    for s in specs:
        if (s.variant, s.seed) in last3:
            pd.DataFrame({"step": range(0, 400, 100), "mean_return": [-1.0, *last3[s.variant, s.seed]], "std_return": 0.0,
                          "success_rate": [0.0, 1.0, 1.0, 1.0]}).to_csv(s.run_dir / "evaluations.csv", index=False)
            reseal(s.run_dir)
    lines = explore_report(specs, "smoke", tmp_path, {"jobs": 1, "wall_time_s": 1.0}).read_text().splitlines()
    start = lines.index("## Outside reference")
    section = lines[start:next(i for i in range(start + 1, len(lines)) if lines[i].startswith("## "))]
    assert "TD3 93.5 and DDPG 93.5" in section[2] and "300,000 steps" in section[2] and "Ornstein-Uhlenbeck" in section[2]
    assert "TD3 sigma 0.1" in section[2] and "DDPG sigma 0.2" in section[2]  # the paper's noise, read from the trials' configs
    rows = {x.split(" | ")[0][2:]: x for x in section if x.startswith("| ") and not x.startswith("| variant")}
    assert rows["TD3"] == "| TD3 | 5 | 2 | 95.00 |"  # 95 and 90.0 count, 89.9 does not
    assert rows["DDPG"] == "| DDPG | 5 | 1 | 90.00 |"  # (80 + 100 + 90) / 3 = 90: the mean of the last 3, not the last
    assert rows["Multi-TD3 (N=5, beta=0)"] == "| Multi-TD3 (N=5, beta=0) | 5 | 0 | -0.67 |"  # (-1 - 1 + 0) / 3


def test_kaplan_meier_median_is_not_lost_to_rounding():
    """Ties at steps 1 and 2 then one at 3, five censored at 100: 1 - (8/10)(6/8)(5/6) = 0.5 exactly, which floating point
    gives as 0.4999...: half the seeds have reached the goal by step 3, so the median is 3, not 'never reached'."""
    times, observed = [1, 1, 2, 2, 3, 100, 100, 100, 100, 100], [True] * 5 + [False] * 5
    assert km_median(times, observed) == 3


def test_claims_say_when_no_seed_reached_the_goal_and_what_these_seeds_could_detect(tmp_path):
    """0 of 5 against 0 of 5: undecided, and the line says the test had nothing to compare and that 4 of 5 against 0 of 5
    is the smallest split that would reach p < 0.05 (Fisher: p = 0.024 at 4 v 0, 0.083 at 3 v 0). A run whose meta.json
    lacks first_success_step is left out of the training counts instead of being counted as censored."""
    assert smallest_decisive_count(5, 5) == 4 and smallest_decisive_count(10, 10) == 4 and smallest_decisive_count(1, 1) is None
    outcome = {v: [(0.0, None)] * 5 for v in ("Multi-TD3 (N=5, beta=1e-6)", "Multi-TD3 (N=5, beta=0)", "TD3", "DDPG", "DBDDPG (K=5)")}
    specs = _synthetic(tmp_path, outcome)
    old = next(s for s in specs if s.variant == "TD3" and s.seed == 0)
    meta = json.loads((old.run_dir / "meta.json").read_text())
    del meta["first_success_step"]
    (old.run_dir / "meta.json").write_text(json.dumps(meta))
    reseal(old.run_dir)  # a run from before the field, sealed as it was written
    lines = explore_report(specs, "smoke", tmp_path, {"jobs": 1, "wall_time_s": 1.0}).read_text().splitlines()
    final = next(x for x in lines if x.startswith("- **Multi-TD3 reaches the goal in more seeds than TD3** (final policy"))
    assert "**undecided at this budget**" in final and "p = 1.000" in final
    assert "No seed of either variant reached the goal" in final and "at least 4 of 5 against TD3's 0" in final
    training = next(x for x in lines if x.startswith("- **Multi-TD3 reaches the goal in more seeds than TD3** (reached"))
    assert "TD3: 0 of 4" in training  # the seed without the field is unknown, not censored
    assert next(x for x in lines if x.startswith("| TD3 | 0 of 4 |")).endswith("| 4 (censored at 300) | none |")
    ret = next(x for x in lines if x.startswith("- On the return: P(Multi-TD3 (N=5, beta=1e-6) > TD3)"))
    assert "no seed of either reached the flag" in ret and "action cost alone" in ret


def test_exploration_numbers_read_coverage_farthest_position_and_head_spread_from_the_runs(tmp_path):
    """Seed s of the synthetic runs visits one bin, position bin 10 + s of 50 over [-1.2, 0.6]: coverage 1/2500 and
    farthest position = that bin's upper edge, -1.2 + (11 + s) x 0.036; head_spread logged as 0.3, 0.2, 0.1: mean 0.2.
    A seed given a wider histogram scores higher, and the claim pair's P(A > B) follows."""
    from harness.report.explore import exploration_numbers
    from harness.report.explore_data import exploration_per_run

    outcome = {v: [(0.0, None)] * 5 for v in ("Multi-TD3 (N=5, beta=1e-6)", "Multi-TD3 (N=5, beta=0)", "TD3", "DDPG", "DBDDPG (K=5)")}
    specs = _synthetic(tmp_path, outcome)
    for s in specs:
        if s.variant == "Multi-TD3 (N=5, beta=1e-6)":  # every seed also reaches position bin 45 (upper edge 0.456)
            with np.load(s.run_dir / "visits.npz") as z:
                counts, xe, ye = z["counts"].copy(), z["x_edges"], z["y_edges"]
            counts[45, 20] = 7
            np.savez_compressed(s.run_dir / "visits.npz", counts=counts, x_edges=xe, y_edges=ye)
            reseal(s.run_dir)
    _, trials = load_explore(specs)
    runs = exploration_per_run(trials).set_index(["variant", "seed"])
    for seed in range(5):
        assert runs.loc[("TD3", seed), "farthest"] == pytest.approx(-1.2 + (11 + seed) * 0.036, abs=1e-6)
        assert runs.loc[("TD3", seed), "coverage"] == pytest.approx(1 / 2500)
        assert runs.loc[("Multi-TD3 (N=5, beta=1e-6)", seed), "farthest"] == pytest.approx(0.456, abs=1e-6)
        assert runs.loc[("Multi-TD3 (N=5, beta=1e-6)", seed), "coverage"] == pytest.approx(2 / 2500)
    assert runs.head_spread.unique().tolist() == [pytest.approx(0.2)]
    lines = exploration_numbers(trials, list(outcome), load_experiment("explore", "smoke").claims, 0.45)
    assert "| TD3 | 5 | 0.0 [0.0, 0.0]% | -0.732 [" in "\n".join(lines)  # mean of bins 11..15's upper edges: -1.2 + 13 x 0.036
    assert ("- farthest position: P(Multi-TD3 (N=5, beta=1e-6) > TD3) = 1.00 [1.00, 1.00], exact two-sided rank test "
            "p = 0.00794 (5 v 5 runs): supported") in lines
    assert "- head spread: P(Multi-TD3 (N=5, beta=1e-6) > Multi-TD3 (N=5, beta=0)) = 0.50 [" in "\n".join(lines)  # all tied


def test_the_reports_statistics_are_stats_own():
    """The explore report keeps no copy of a statistic: its Wilson, Fisher, Kaplan-Meier and decisive-count functions are
    stats.py's (checked against rliable and scipy there), and its verdicts use stats' alpha."""
    from harness.report import explore, explore_data, explore_figures, stats

    for name in ("wilson_interval", "fisher_verdict", "kaplan_meier", "km_median", "smallest_decisive_count"):
        found = [getattr(m, name) for m in (explore, explore_data, explore_figures) if hasattr(m, name)]
        assert found and all(f is getattr(stats, name) for f in found), name
    assert explore.ALPHA == stats.ALPHA


def test_env_facts_the_report_quotes_are_gymnasiums():
    """explore.yaml's env_facts (read when rendering, so that no gymnasium is imported) hold gymnasium's own time limit,
    solved threshold and goal position for each env listed, and list every budget's explore env."""
    import gymnasium as gym

    from harness.report.explore import env_facts

    conf = Path(harness_config.CONF_DIR)
    table = yaml.safe_load((conf / "experiment" / "explore.yaml").read_text())["env_facts"]
    assert table
    for env_id, facts in table.items():
        spec = gym.spec(env_id)
        assert facts["max_episode_steps"] == spec.max_episode_steps, env_id
        assert facts["reward_threshold"] == spec.reward_threshold, env_id
        env = gym.make(env_id)
        assert facts.get("goal_position") == getattr(env.unwrapped, "goal_position", None), env_id
        env.close()
    for budget in sorted(p.stem for p in (conf / "budget").glob("*.yaml")):
        exp = load_experiment("explore", budget)
        for env in exp.envs:
            env_id = yaml.safe_load((conf / "env" / f"{env}.yaml").read_text())["env"]["id"]
            assert env_facts(exp, env_id) == table[env_id], (budget, env_id)


RENDER_EXPLORE = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    from harness.report import explore_report
    from harness.runner import TrialSpec
    out = Path(sys.argv[1])
    specs = [TrialSpec(**d) for d in json.loads((out / "specs.json").read_text())]
    explore_report(specs, "smoke", out, {"jobs": 1, "wall_time_s": 1.0})
    print("heavy:", ",".join(sorted(m for m in ("torch", "gymnasium") if m in sys.modules)) or "none")
""")


def test_rendering_the_explore_report_imports_neither_torch_nor_gymnasium(tmp_path):
    """A fresh process renders explore.md from run directories alone: the goal, time limit and solved threshold come from
    env_facts, the statistics from stats.py, the DBDDPG note from algorithms.notes."""
    outcome = {v: [(0.0, None)] * 4 + [(1.0, 150)] for v in ("Multi-TD3 (N=5, beta=1e-6)", "Multi-TD3 (N=5, beta=0)", "TD3", "DDPG", "DBDDPG (K=5)")}
    specs = _synthetic(tmp_path, outcome)
    (tmp_path / "specs.json").write_text(json.dumps([dataclasses.asdict(s) for s in specs]))
    proc = subprocess.run([sys.executable, "-c", RENDER_EXPLORE, str(tmp_path)], cwd=Path(__file__).resolve().parents[1],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = (tmp_path / "explore.md").read_text()
    assert "999 steps per episode" in text and "solved at a return of 90 (`reward_threshold`)" in text
    assert "the goal is at 0.45" in text
    assert (tmp_path / "figures" / "explore_visits.png").stat().st_size > 0
    assert proc.stdout.strip().splitlines()[-1] == "heavy: none"
