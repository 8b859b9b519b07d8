"""`logger=tensorboard`: the events hold metrics.csv and evaluations.csv under SB3's names, once per step, across a resume."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from harness import config as harness_config
from harness.config import ConfigError
from harness.tblog import ep_rew_mean, metric_tag
from harness.train import Trial, TrialStopped, _comparable, run_trial


def _cfg(run_dir, *extra):
    return harness_config.to_container(harness_config.load(
        ["algo=multi_td3", "algo.n_heads=3", "env=pendulum", "total_steps=600", "start_steps=100", "eval_every=200", "eval_episodes=1",
         "log_every=50", "checkpoint_every=200", "algo.hidden=[16,16]", "algo.buffer_size=1000", "progress=false",
         f"run_dir={run_dir}", *extra]))


def _events(run_dir) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir / "tb"), size_guidance={"scalars": 0})  # 0: keep every point
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def _expected(run_dir, episode_returns) -> dict[str, list[tuple[int, float]]]:
    """What the events must hold: every finite metrics.csv / evaluations.csv value at its step, as float32."""
    metrics, ev = pd.read_csv(run_dir / "metrics.csv"), pd.read_csv(run_dir / "evaluations.csv")
    want: dict[str, list] = {}
    for col in metrics.columns.drop("step"):
        want[metric_tag(col)] = [(int(s), float(np.float32(v))) for s, v in zip(metrics.step, metrics[col]) if math.isfinite(v)]
    want["rollout/ep_rew_mean"] = [(int(s), float(np.float32(ep_rew_mean(episode_returns, int(n))))) for s, n in zip(metrics.step, metrics.episodes)
                                   if n > 0]
    want["time/fps"] = [(int(s), float(np.float32(s / t))) for s, t in zip(metrics.step, metrics.time_s)]
    for col, tag in (("mean_return", "eval/mean_reward"), ("std_return", "eval/std_reward")):
        want[tag] = [(int(s), float(np.float32(v))) for s, v in zip(ev.step, ev[col])]
    return want


@pytest.fixture
def trials(monkeypatch):
    """Every Trial that runs in this test, to read its episode returns after it ends."""
    seen = []
    original = Trial.run

    def spy(self):
        seen.append(self)
        return original(self)

    monkeypatch.setattr(Trial, "run", spy)
    return seen


def test_events_equal_the_csvs_under_sb3_names(tmp_path, trials):
    pytest.importorskip("tensorboard")
    run_dir = tmp_path / "run"
    run_trial(_cfg(run_dir, "logger=tensorboard"))
    events, want = _events(run_dir), _expected(run_dir, trials[0].episode_returns)
    assert {"rollout/ep_rew_mean", "rollout/episode_return", "train/critic_loss", "train/actor_loss", "train/q_mean", "train/head_spread",
            "train/penalty", "eval/mean_reward", "eval/std_reward", "time/fps"} <= set(events)
    assert set(events) == set(want)
    for tag in want:
        assert events[tag] == want[tag], tag  # both float32: TensorBoard stores float32 scalars
    assert [s for s, _ in events["eval/mean_reward"]] == [0, 200, 400, 600]
    assert (run_dir / "evaluations.csv").read_text().splitlines()[0] == "step,mean_return,std_return"  # the CSVs unchanged


def test_a_resumed_run_has_one_point_per_step_and_the_uninterrupted_values(tmp_path, trials):
    """Stopped at the evaluation of step 400, right after the checkpoint at 400 (the process had written that evaluation
    and more): the resumed run purges from 400 on and writes it again, once."""
    pytest.importorskip("tensorboard")
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    run_trial(_cfg(ref, "logger=tensorboard"))
    with pytest.raises(TrialStopped):
        run_trial(_cfg(cut, "logger=tensorboard"), on_evaluation=lambda step, ev: step == 400)
    assert (cut / "checkpoint.pt").exists()
    run_trial(_cfg(cut, "logger=tensorboard"))
    assert trials[-1].checkpoint_path.exists() is False and trials[-1].step == 600
    a, b = _events(ref), _events(cut)
    assert set(a) == set(b)
    for tag in a:
        steps = [s for s, _ in b[tag]]
        assert steps == sorted(set(steps)), f"{tag}: a step twice"
        if not tag.startswith("time/"):  # wall-clock tags differ between runs; the rest is bitwise the same run
            assert b[tag] == a[tag], tag
    assert [s for s, _ in b["eval/mean_reward"]] == [0, 200, 400, 600]
    assert (cut / "evaluations.csv").read_bytes() == (ref / "evaluations.csv").read_bytes()
    with np.load(ref / "visits.npz") as r, np.load(cut / "visits.npz") as c:  # the resumed buffer: the same visits
        assert np.array_equal(r["counts"], c["counts"]) and r["counts"].sum() == 600


def test_logger_is_refused_before_any_work_when_tensorboard_is_missing(tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "tensorboard" else real(name, *a))
    with pytest.raises(ConfigError, match=r"logger='tensorboard': allowed is none, or tensorboard once installed \(pip install"):
        harness_config.load(["env=pendulum", "logger=tensorboard", f"run_dir={tmp_path / 'run'}"])
    cfg = _cfg(tmp_path / "run")
    with pytest.raises(ConfigError, match="tensorboard package is not installed"):
        run_trial({**cfg, "logger": "tensorboard"})  # a plain mapping (a worker's): the same rule, before any file
    assert not (tmp_path / "run").exists()
    with pytest.raises(ConfigError, match="logger='wandb': allowed is none"):
        harness_config.load(["env=pendulum", "logger=wandb"])


def test_logger_does_not_change_what_a_run_is():
    cfg = {"seed": 0, "algo": {"name": "td3"}, "logger": "none", "progress": True, "run_dir": "a"}
    assert _comparable(cfg) == _comparable({**cfg, "logger": "tensorboard"}) == _comparable({k: v for k, v in cfg.items() if k != "logger"})


def test_ep_rew_mean_is_sb3s_last_100_episodes_at_the_time_of_the_row():
    returns = list(map(float, range(150)))
    assert ep_rew_mean(returns, 150) == pytest.approx(np.mean(returns[50:]))
    assert ep_rew_mean(returns, 10) == pytest.approx(np.mean(returns[:10]))  # the episodes finished when the row was taken
    assert math.isnan(ep_rew_mean(returns, 0))
