"""DeepSea (`environments.deep_sea`, bsuite's env behind Gymnasium), the success and solved rules (`harness.success`), and
the `scaling` report's data and tests (`harness.report.scaling_data`)."""

from __future__ import annotations

import itertools
import json
import signal

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from bsuite.environments.deep_sea import DeepSea as BsuiteDeepSea

import environments.deep_sea  # noqa: F401  (registers DeepSea-<N>-v0)
from harness import config as harness_config
from harness.config import ConfigError
from harness.records import load_record
from harness.report import scaling_data, stats, survival
from harness.success import SolvedRule, SuccessLog, end_step, solved_rule
from tests.test_reproduce import _cli, _past_checkpoint, _wait_for


# --- the wrapper against bsuite's own env -------------------------------------------------------------------------
@pytest.mark.parametrize("size", [1, 3, 6, 10])
def test_the_wrapper_agrees_with_bsuite_on_every_transition_and_reward(size):
    """Random Box actions through the wrapper and their discrete translation through bsuite's env, side by side, over
    many episodes: the same observation (flattened), reward, episode end, and is_success exactly when bsuite's
    denoised return grew (the treasure)."""
    wrapped = gym.make(f"DeepSea-{size}-v0")
    ours = BsuiteDeepSea(size=size, deterministic=True, randomize_actions=True, seed=42, mapping_seed=42)
    rng = np.random.default_rng(size)
    found = 0
    for episode in range(300):
        obs, _ = wrapped.reset(seed=episode)
        ts = ours.reset()
        assert np.array_equal(obs, ts.observation.reshape(-1)) and obs.dtype == np.float32
        before = ours.bsuite_info()["denoised_return"]
        # half the episodes follow the optimal path (so the treasure is reached often), the rest act at random
        for t in range(size):
            if episode % 2 == 0:
                right = ours._action_mapping[t, t]
                a = np.array([0.5 if right == 1 else -0.5], np.float32)
            else:
                a = rng.uniform(-1, 1, 1).astype(np.float32)
            discrete = int(a[0] >= 0)
            obs, reward, terminated, truncated, info = wrapped.step(a)
            ts = ours.step(discrete)
            assert np.array_equal(obs, ts.observation.reshape(-1))
            assert reward == ts.reward
            assert terminated == ts.last() == (t == size - 1)
        treasure = ours.bsuite_info()["denoised_return"] > before
        assert info["is_success"] == treasure
        found += treasure
    assert found >= 150  # every optimal-path episode found it: the comparison saw successes, not only failures


def test_the_wrapper_keeps_bsuites_action_mapping_for_every_seed():
    a, b = gym.make("DeepSea-8-v0").unwrapped, gym.make("DeepSea-8-v0").unwrapped
    a.reset(seed=1)
    b.reset(seed=2)
    expected = np.random.RandomState(42).binomial(1, 0.5, [8, 8])
    assert np.array_equal(a.bsuite._action_mapping, expected) and np.array_equal(b.bsuite._action_mapping, expected)


# --- the solved rule in a trial -----------------------------------------------------------------------------------
def test_the_success_log_solves_and_stops_as_the_rule_says():
    log = SuccessLog("is_success", SolvedRule(0.1, 2))
    outcomes = [False] * 9 + [True] + [False] * 11 + [True, True]  # 1 of 10 is not > 0.1, nor 2 of 22; 3 of 23 is
    for episode, ok in enumerate(outcomes, start=1):
        log.end_episode(episode, episode * 4, terminated=True, info={"is_success": ok})
        if episode < 23:
            assert log.solved_episode is None
    assert log.success_episodes == [10, 22, 23] and log.first_success_step == 40 and log.solved_episode == 23
    assert log.solved_episode == survival.solve_episode(log.success_episodes, 23, 0.1)
    ev = [{"success_rate": 1.0}, {"success_rate": 0.0}, {"success_rate": 1.0}]
    assert not log.may_stop(ev, "success_rate") and log.may_stop(ev + [{"success_rate": 1.0}], "success_rate")


def test_the_success_log_checks_only_after_the_warmup_when_the_rule_says_so():
    outcomes = [True, False, True] + [False] * 10 + [True] * 3  # lucky in a 5-episode warm-up of 4-step episodes
    logs = {after: SuccessLog("is_success", SolvedRule(0.1, None, after), warmup_steps=20) for after in (False, True)}
    for after, log in logs.items():
        for episode, ok in enumerate(outcomes, start=1):
            log.end_episode(episode, episode * 4, terminated=True, info={"is_success": ok})
        assert log.solved_episode == survival.solve_episode(log.success_episodes, len(outcomes), 0.1, 5 if after else 0)
    assert logs[False].solved_episode == 1  # the plain rule: solved by the warm-up's luck
    assert logs[True].solved_episode == 6  # checked from episode 6 (step 24 > 20): 2 of 6 found it, still > 0.1


def test_after_warmup_is_checked_as_a_boolean():
    with pytest.raises(ConfigError, match="after_warmup='yes'"):
        solved_rule({"env": {"success": "is_success", "solved": {"fraction": 0.1, "after_warmup": "yes"}}})
    assert solved_rule({"env": {"success": "is_success", "solved": {"fraction": 0.1, "after_warmup": True}}}).after_warmup


@pytest.mark.parametrize("solved,message", [
    ({"fraction": 1.5}, "env.solved.fraction=1.5: allowed is a number with 0 <= fraction < 1"),
    ({"fraction": 0.1, "stop_after_greedy_successes": 0}, "env.solved.stop_after_greedy_successes=0: allowed is a whole number >= 1"),
    ({"fraction": 0.1, "patience": 3}, "env.solved="),
])
def test_a_bad_solved_rule_is_one_line_before_any_work(solved, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)").replace("+", r"\+")):
        solved_rule({"env": {"success": "is_success", "solved": solved}})
    with pytest.raises(ConfigError, match="env.solved: needs env.success"):
        solved_rule({"env": {"solved": {"fraction": 0.1}}})


def _cfg(tmp_path, *extra):
    return harness_config.to_container(harness_config.load(
        ["algo=td3", "env=deep_sea_4", "algo.hidden=[16,16]", "algo.buffer_size=2000", "progress=false", f"run_dir={tmp_path}", *extra]))


@pytest.mark.slow  # > 10 s: trains
def test_a_deep_sea_run_records_its_successes_solves_stops_and_counts(tmp_path):
    """A real TD3 run on depth 4: meta.json's success_episodes are the training episodes whose return found the treasure
    (> 0.5), its solved_episode is the rule's on them, a run that stopped once solved ends its evaluations at the stop
    with the last K greedy evaluations successful, and the record reader counts it as finished."""
    from harness.train import Trial, run_trial

    seen = []
    original = Trial.run
    Trial.run = lambda self: (seen.append(self), original(self))[1]
    try:
        run_trial(_cfg(tmp_path, "budget=smoke"))
    finally:
        Trial.run = original
    meta = json.loads((tmp_path / "meta.json").read_text())
    returns = seen[0].episode_returns
    assert meta["success_episodes"] == [i + 1 for i, r in enumerate(returns) if r > 0.5]
    assert meta["solved_episode"] == survival.solve_episode(meta["success_episodes"], meta["episodes"], 0.1)
    ev = pd.read_csv(tmp_path / "evaluations.csv")
    cfg = yaml_config(tmp_path)
    if meta["stopped_solved"] is not None:
        assert meta["solved_episode"] is not None and ev.step.iloc[-1] == meta["stopped_solved"] < cfg["total_steps"]
        assert (ev.success_rate.iloc[-3:] == 1.0).all()
    else:
        assert ev.step.iloc[-1] == cfg["total_steps"]
    assert end_step(cfg, meta, cfg["total_steps"]) == ev.step.iloc[-1]
    assert load_record(tmp_path, cfg).counted


def test_a_run_ends_where_it_stopped_solved_only_where_its_config_lets_it_stop():
    from harness.records import _end_of

    stops = {"total_steps": 120, "env": {"success": "is_success", "solved": {"fraction": 0.1, "stop_after_greedy_successes": 3}}}
    never = {"total_steps": 120, "env": {"success": "is_success", "solved": {"fraction": 0.1}}}
    assert _end_of(stops, {"stopped_solved": 40}) == (40, "the step it stopped at once solved (meta.json's stopped_solved)")
    assert _end_of(stops, {"stopped_solved": None}) == (120, "total_steps")
    assert _end_of(never, {"stopped_solved": 40}) == (120, "total_steps")  # a forged stop is held to total_steps
    assert _end_of({"total_steps": 120, "env": {"solved": "yes"}}, {"stopped_solved": 40}) == (120, "total_steps")  # never raises


def yaml_config(run_dir):
    import yaml

    return yaml.safe_load((run_dir / "config.yaml").read_text())


@pytest.mark.slow  # > 10 s: trains, kills
def test_a_deep_sea_run_killed_after_a_checkpoint_resumes_bit_identical(tmp_path):
    """SIGKILL past a checkpoint, then the same command: evaluations.csv and the successes in meta.json are those of an
    uninterrupted run (the success log travels in the checkpoint). The solved rule here has no early stop, so the run
    trains to total_steps and lives long enough to be killed."""
    args = ["train", "algo=multi_td3", "algo.n_heads=3", "env=deep_sea_6", "seed=3", "env.solved={fraction:0.1}",  # no early stop
            "total_steps=720", "start_steps=60", "eval_every=60", "checkpoint_every=120", "log_every=60",
            "algo.hidden=[16,16]", "algo.buffer_size=2000", "progress=false"]
    ref = _cli(*args, f"run_dir={tmp_path / 'ref'}")
    killed = tmp_path / "killed"
    victim = _cli(*args, f"run_dir={killed}")
    _wait_for(lambda: _past_checkpoint(killed), 240, victim)
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    resumed = _cli(*args, f"run_dir={killed}")
    assert resumed.wait(timeout=600) == 0, resumed.stderr.read()
    assert ref.wait(timeout=600) == 0, ref.stderr.read()
    assert (killed / "evaluations.csv").read_bytes() == (tmp_path / "ref" / "evaluations.csv").read_bytes()
    a, b = (json.loads((d / "meta.json").read_text()) for d in (killed, tmp_path / "ref"))
    keys = ("success_episodes", "first_success_step", "train_successes", "solved_episode", "stopped_solved", "episodes")
    assert {k: a[k] for k in keys} == {k: b[k] for k in keys}


# --- the report's data and tests ----------------------------------------------------------------------------------
def _runs(spec: dict[tuple[str, str], list[tuple[float, bool]]], scales: dict[str, float]) -> pd.DataFrame:
    rows = []
    for (env, variant), cells in spec.items():
        for seed, (time, solved) in enumerate(cells):
            rows.append({"env": env, "scale": scales[env], "variant": variant, "seed": seed, "episodes": 50, "solved": solved,
                         "time": time, "first_success": None, "final_return": 0.0, "final_success": 0.0, "stopped": False,
                         "wall_time_s": 1.0, "head_spread": np.nan})
    return pd.DataFrame(rows, columns=scaling_data.RUN_COLUMNS)


def test_time_to_solve_claims_use_the_log_rank_and_fisher_p_values_per_env():
    scales = {"e4": 4.0, "e6": 6.0}
    runs = _runs({("e4", "A"): [(5, True), (7, True), (9, True), (50, False)], ("e4", "B"): [(20, True), (50, False), (50, False), (50, False)],
                  ("e6", "A"): [(30, True), (50, False), (50, False)], ("e6", "B"): [(50, False), (50, False), (50, False)]}, scales)
    claim = {"id": "x", "text": "A beats B", "a": "A", "b": "B", "metrics": ["episodes_to_solve", "solved"]}
    d = scaling_data.time_to_solve(claim, runs)
    a4, b4 = runs[(runs.env == "e4") & (runs.variant == "A")], runs[(runs.env == "e4") & (runs.variant == "B")]
    expected = survival.logrank_test(a4.time, a4.solved, b4.time, b4.solved, alternative="greater")["p"]
    assert d.family["x e4 episodes_to_solve"] == pytest.approx(expected)
    assert d.family["x e4 solved"] == pytest.approx(stats.fisher_one_sided(3, 4, 1, 4))
    assert d.family["x e6 solved"] == pytest.approx(stats.fisher_one_sided(1, 3, 0, 3))
    less = scaling_data.time_to_solve({**claim, "direction": "less"}, runs)
    assert less.family["x e4 solved"] == pytest.approx(stats.fisher_one_sided(1, 4, 3, 4))


def test_the_stratified_log_rank_is_the_permutation_within_each_env_by_brute_force():
    scales = {"e4": 4.0, "e6": 6.0}
    runs = _runs({("e4", "A"): [(3, True), (8, True), (50, False)], ("e4", "B"): [(12, True), (50, False), (50, False)],
                  ("e6", "A"): [(10, True), (50, False)], ("e6", "B"): [(40, True), (50, False), (50, False)]}, scales)
    strata = [(runs[(runs.env == e) & (runs.variant == "A")], runs[(runs.env == e) & (runs.variant == "B")]) for e in scales]
    p, method = scaling_data.stratified_logrank(strata, "greater")
    assert method.startswith("exact")

    def statistic(labels):  # O_a - E_a per stratum, from the definition, summed
        total = 0.0
        for (a, b), in_a in zip(strata, labels):
            t = np.concatenate([a.time, b.time])
            e = np.concatenate([a.solved, b.solved]).astype(bool)
            g = np.zeros(len(t), bool)
            g[list(in_a)] = True
            total += survival.logrank_statistic(t, e, g)
        return total

    observed = statistic([range(len(a)) for a, _ in strata])
    choices = [itertools.combinations(range(len(a) + len(b)), len(a)) for a, b in strata]
    stats = [statistic(labels) for labels in itertools.product(*choices)]
    assert p == pytest.approx(np.mean([s >= observed - 1e-9 for s in stats]))


def test_a_run_whose_record_disagrees_with_itself_is_named_not_counted():
    meta = {"success_episodes": [3, 4], "episodes": 10, "solved_episode": 7}
    assert "differs from its success_episodes' 3" in scaling_data._meta_problem(meta, 0.1)
    assert "no success_episodes" in scaling_data._meta_problem({"episodes": 10}, 0.1)
    assert "in order" in scaling_data._meta_problem({"success_episodes": [4, 3], "episodes": 10, "solved_episode": None}, 0.1)
    assert scaling_data._meta_problem({"success_episodes": [1], "episodes": 10, "solved_episode": 1, "stopped_solved": 4}, 0.1) is None


def test_a_report_over_no_counted_run_still_has_every_column(tmp_path):
    """No counted run (none finished yet, or every one refused): the summary keeps its columns and the report renders."""
    from harness.__main__ import main

    empty = scaling_data.summary(pd.DataFrame(columns=scaling_data.RUN_COLUMNS), ["A"], ["e4"])
    assert list(empty.columns) == scaling_data.SUMMARY_COLUMNS and not len(empty)
    assert main(["reproduce", "deep_sea", "--budget", "smoke", "--out", str(tmp_path / "out"), "--report-only"]) == 0
    text = (tmp_path / "out" / "deep_sea.md").read_text()
    assert "No run is counted yet." in text and "## Claims" in text


# --- issue 35: the claim's own envs, the bound of an undecided verdict, bsuite's own score ---------------------------
def test_a_claim_listing_its_envs_is_tested_there_only_even_from_a_yaml_list():
    from omegaconf import OmegaConf

    scales = {"e4": 4.0, "e8": 8.0}
    runs = _runs({("e4", "A"): [(5, True), (50, False)], ("e4", "B"): [(50, False), (50, False)],
                  ("e8", "A"): [(30, True), (50, False)], ("e8", "B"): [(50, False), (50, False)]}, scales)
    claim = OmegaConf.create({"id": "x", "text": "A beats B", "a": "A", "b": "B", "metrics": ["solved"], "envs": ["e8"]})
    d = scaling_data.time_to_solve(claim, runs)
    assert list(d.family) == ["x e8 solved"]  # a ListConfig is a list of envs too (it was ignored: every env was tested)


def test_an_undecided_solve_count_says_what_it_rules_out():
    from harness.report.counts import difference_interval

    scales = {"e8": 8.0}
    runs = _runs({("e8", "A"): [(30, True)] * 2 + [(50, False)] * 8, ("e8", "B"): [(40, True)] * 2 + [(50, False)] * 8}, scales)
    claim = {"id": "x", "text": "A beats B", "a": "A", "b": "B", "metrics": ["solved"]}
    line = next(x for x in scaling_data.time_to_solve(claim, runs).lines if "e8, solved" in x)
    _, low, high = difference_interval(2, 10, 2, 10)
    assert "undecided" in line and f"rules out a difference of solve rates (a - b) below {low:+.2f} or above {high:+.2f}" in line
    decided = _runs({("e8", "A"): [(30, True)] * 9 + [(50, False)], ("e8", "B"): [(50, False)] * 10}, scales)
    assert "rules out" not in " ".join(scaling_data.time_to_solve(claim, decided).lines)  # supported: no bound line


def test_bsuite_score_from_bsuites_own_code_on_runs_whose_score_is_known():
    from harness.report.bsuite_score import beats_dithering, bsuite_frame

    frame = bsuite_frame([2, 3], 5, 8)
    assert frame.episode.tolist() == [1, 2, 3, 4, 5] and frame.total_bad_episodes.tolist() == [1, 1, 1, 2, 3]
    assert beats_dithering([1], 1000, 8)  # 0 bad of 1 at episode 1: solved at once, long before 2^8 + 100
    assert not beats_dithering([], 1000, 8)  # never found it
    assert not beats_dithering(list(range(400, 460)), 1000, 8)  # solved at 445: after 356, so it did not beat dithering
    assert beats_dithering(list(range(300, 340)), 1000, 8)  # solved at 333 (34 of 333 > 0.1): before 356
    assert not beats_dithering(list(range(300, 340)), 1000, 5)  # the same run at depth 5 is slower than 2^5 + 100 = 132
    # bsuite's solve episode is our solve_episode from episode 1 (no warm-up exclusion), run by run
    rng = np.random.default_rng(3)
    for _ in range(30):
        hits = sorted(set(int(e) for e in rng.integers(1, 400, int(rng.integers(0, 60)))))
        ours = survival.solve_episode(hits, 400, 0.1)
        assert beats_dithering(hits, 400, 8) == (ours is not None and ours < 2**8 + 100), hits
    assert not hasattr(pd.Series, "append")  # the shim lived for its call only


def test_the_power_design_is_the_issues_table_and_its_control_is_not_passable_by_chance():
    assert round(survival.fisher_power(30, 30, 0.5, 0.2), 2) == 0.71 and round(survival.fisher_power(30, 30, 0.6, 0.2), 2) == 0.91
    assert round(survival.fisher_power(40, 40, 0.5, 0.2), 2) == 0.84 and round(survival.fisher_power(40, 40, 0.6, 0.2), 2) == 0.97
    assert survival.random_agent_solve_probability(5, 1000, 0.1, after=100) < 0.05 < survival.random_agent_solve_probability(5, 1000, 0.1)
    cfg = harness_config.load(["algo=td3", "env=deep_sea_5", "budget=evidence", "+env.solved.after_warmup=true"])
    assert solved_rule(harness_config.to_container(cfg)).after_warmup
    assert scaling_data.checked_after(harness_config.to_container(cfg), 5) == 100  # 500 warm-up steps of 5-step episodes


def test_the_control_line_prints_randoms_chance_and_the_primary_line_its_power():
    from omegaconf import OmegaConf

    from harness.report import scaling

    scales = {"e5": 5.0, "e8": 8.0}
    runs = _runs({("e5", "A"): [(150, True)] * 3, ("e5", "B"): [(160, True)] * 2 + [(50, False)],
                  ("e8", "A"): [(300, True)] + [(50, False)] * 2, ("e8", "B"): [(50, False)] * 3}, scales)
    table = scaling_data.summary(runs, ["A", "B"], ["e5", "e8"])
    held = scaling._control(table, {"e5": 0.0008, "e8": 0.0})
    assert held.startswith("The positive control held: at e5") and "probability 0.0008" in held and "A 3 of 3, B 2 of 3" in held
    chance = scaling._control(table, {"e5": 0.6})
    assert "above 0.05: passing it does not tell learning from chance" in chance
    exp = OmegaConf.create({"seeds": 30, "primary": {"claim": "7a", "env": "e8", "metric": "solved", "alternative": {"a": 0.5, "b": 0.2}},
                            "claims": [{"id": "7a", "text": "A beats B", "a": "A", "b": "B"}]})
    line = scaling._primary(exp, table, {"7a e8 solved": 0.5}, {"7a e8 solved": 1.0})[0]
    assert "0.71 at 30 v 30 as designed" in line and f"{survival.fisher_power(3, 3, 0.5, 0.2):.2f} at the 3 v 3 runs counted" in line
    assert "p = 0.5, Holm-adjusted 1" in line


def test_the_power_design_runs_fresh_seeds_and_fewer_at_its_control(tmp_path, monkeypatch):
    from harness import experiment, runner

    composed = []  # every trial the experiment composes (composing each config for real costs seconds: one is enough)
    monkeypatch.setattr(runner, "compose", lambda name, env, variant, overrides, seed, *a, **k: composed.append((env, variant, seed)) or
                        runner.TrialSpec(f"{name}/{env}/{variant}/seed{seed}", name, variant, env, seed, {}))
    specs = runner.trials_of("deep_sea_power", "evidence", tmp_path)
    seeds = {(e, v): sorted(x for e2, v2, x in composed if (e2, v2) == (e, v)) for e, v, _ in composed}
    assert seeds[("deep_sea_8", "TD3")] == list(range(10, 40)) == seeds[("deep_sea_8", "Multi-TD3 (N=10, beta=1e-6)")]
    assert seeds[("deep_sea_5", "TD3")] == list(range(10, 20))  # seeds_on caps the control at 10 a side
    assert runner.trial_count("deep_sea_power", "evidence") == len(specs) == 80
    monkeypatch.undo()
    exp = experiment.load("deep_sea_power", "evidence")
    one = runner.compose("deep_sea_power", "deep_sea_5", "TD3", list(exp.variants["TD3"]), 10, "evidence", tmp_path)
    assert one.config["env"]["solved"]["after_warmup"] is True
    with pytest.raises(ConfigError, match="seeds_on.e=0"):
        runner.seeds_at({"seeds_on": {"e": 0}}, "e", 5)
