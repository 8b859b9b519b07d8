"""Stable-Baselines3's TD3 as an outside reference (`harness/outside.py`): lockstep with our TD3, and its trial."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

pytest.importorskip("stable_baselines3")

import algorithms  # noqa: E402
from algorithms.config import ConfigError  # noqa: E402
from harness import config as harness_config  # noqa: E402
from harness import outside  # noqa: E402
from harness.config import _compose  # noqa: E402
from harness.episodes import episode_seed  # noqa: E402

from .conftest import box  # noqa: E402

# harness.config.load validates through algorithms.make_config, which knows only our four algorithms; until
# validate dispatches to harness.outside.check_config, the sb3_td3 config is composed with Hydra directly.


def sb3_config(*overrides: str) -> dict:
    cfg = OmegaConf.to_container(_compose(["algo=sb3_td3", "env=pendulum", *overrides]), resolve=True)
    outside.check_config(cfg["algo"])
    return cfg


def td3_config(*overrides: str) -> dict:
    return harness_config.to_container(harness_config.load(["algo=td3", "env=Pendulum-v1", *overrides]))


def test_shipped_config_is_set_b():
    """sb3_td3.yaml holds td3.yaml's values under td3.yaml's keys (set B), plus SB3's rollout settings."""
    ours = OmegaConf.to_container(OmegaConf.load(harness_config.CONF_DIR / "algo" / "td3.yaml"))
    theirs = OmegaConf.to_container(OmegaConf.load(harness_config.CONF_DIR / "algo" / "sb3_td3.yaml"))
    assert set(theirs) - set(ours) == {"train_freq", "gradient_steps"}
    assert {k: theirs[k] for k in ours if k != "name"} == {k: v for k, v in ours.items() if k != "name"}
    assert (theirs["name"], theirs["train_freq"], theirs["gradient_steps"]) == ("sb3_td3", 1, 1)
    outside.check_config(theirs)


@pytest.mark.parametrize("bad, key", [({"bogus": 1}, "algo.bogus: unknown key"), ({"train_freq": 4}, "algo.train_freq=4: allowed is 1"),
                                      ({"tau": 0}, "algo.tau=0: allowed is"), ({"name": "td3"}, "algo.name='td3': not an outside")])
def test_bad_config_is_one_line(bad, key):
    algo = sb3_config()["algo"]
    with pytest.raises(ConfigError) as e:
        outside.check_config({**algo, **bad})
    assert str(e.value).startswith(key) and "\n" not in str(e.value)
    missing = dict(algo)
    del missing["gamma"]
    with pytest.raises(ConfigError, match=r"^algo\.gamma: missing"):
        outside.check_config(missing)


class SpacesEnv(gym.Env):
    """Only the spaces: SB3 builds its model from an env; the lockstep test never steps it."""

    def __init__(self, obs_dim: int, act_dim: int):
        self.observation_space, self.action_space = box(obs_dim, -10, 10), box(act_dim)  # actions in [-1, 1]: SB3's rescaling is the identity

    def reset(self, *, seed=None, options=None):
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        raise NotImplementedError


def _linears(seq) -> list[torch.nn.Linear]:
    return [m for m in seq if isinstance(m, torch.nn.Linear)]


def _pairs(ours, model) -> list[tuple[str, torch.Tensor, torch.Tensor]]:
    """(name, our tensor in SB3's layout, SB3's parameter) for every weight and bias of all four networks."""
    out = []
    for name, our_net, their_nets in (("actor", ours.actor, [model.actor.mu]), ("actor_target", ours.actor_target, [model.actor_target.mu]),
                                      ("critic", ours.critic, model.critic.q_networks),
                                      ("critic_target", ours.critic_target, model.critic_target.q_networks)):
        for member, seq in enumerate(their_nets):
            for i, (layer, lin) in enumerate(zip(our_net.layers, _linears(seq), strict=True)):
                out.append((f"{name}[{member}].{i}.weight", layer.weight[member].T, lin.weight))  # ours [E, in, out], nn.Linear [out, in]
                out.append((f"{name}[{member}].{i}.bias", layer.bias[member, 0], lin.bias))
    return out


@pytest.mark.parametrize("target_noise, l2", [(0.0, 0.0), (0.2, 1e-4)])
def test_lockstep_with_our_td3(target_noise, l2):
    """Our TD3 and SB3's (through harness.outside.build_model, set-B learning rates 1e-4 / 8e-4 on both) from the same
    weights on the same minibatches: every parameter of the actor, the critics and their targets agrees after 8 updates
    (4 delayed actor and target steps) to float32 rounding. With target smoothing noise, both draw it from generators
    seeded alike before each update (torch's global one for SB3, our agent's `noise_gen`): `normal_(0, s)` and
    `randn() * s` give the same numbers."""
    obs_dim, act_dim, seed = 4, 2, 3
    overrides = ["algo.hidden=[32,32]", f"algo.l2={l2}", f"algo.target_noise={target_noise}", "algo.batch_size=64",
                 "algo.buffer_size=1000", "algo.actor_lr=1e-4", "algo.critic_lr=8e-4"]
    ours = algorithms.make("td3", box(obs_dim, -10, 10), box(act_dim), td3_config(*overrides)["algo"], seed)
    model = outside.build_model(sb3_config(*overrides)["algo"], SpacesEnv(obs_dim, act_dim), seed, learning_starts=0)
    rng = np.random.default_rng(0)
    for i in range(500):
        ours.store(rng.normal(size=obs_dim), rng.uniform(-1, 1, act_dim), float(rng.normal()), rng.normal(size=obs_dim), i % 7 == 0)

    with torch.no_grad():
        for _, mine, theirs in _pairs(ours, model):
            theirs.copy_(mine)

    batches, sample = [], ours.buffer.sample
    ours.buffer.sample = lambda n, gen: batches.append(sample(n, gen)) or batches[-1]  # record our minibatch

    def sb3_sample(batch_size, env=None):
        from stable_baselines3.common.type_aliases import ReplayBufferSamples

        b = batches[-1]
        assert batch_size == b.obs.shape[0]
        return ReplayBufferSamples(b.obs, b.action, b.next_obs, b.terminated[:, None], b.reward[:, None])

    model.replay_buffer.sample = sb3_sample
    for update in range(8):
        ours.noise_gen.manual_seed(1000 + update)
        ours.train_step()
        torch.manual_seed(1000 + update)
        model.train(gradient_steps=1, batch_size=64)

    assert (ours.updates, model._n_updates) == (8, 8)
    assert model.actor.optimizer.param_groups[0]["lr"] == 1e-4 and model.critic.optimizer.param_groups[0]["lr"] == 8e-4
    assert model.critic.optimizer.param_groups[0]["weight_decay"] == pytest.approx(2 * l2)
    moved = diffs = 0.0
    for name, mine, theirs in _pairs(ours, model):
        torch.testing.assert_close(theirs.detach(), mine.detach(), atol=1e-5, rtol=1e-4, msg=lambda m, n=name: f"{n}: {m}")
        diffs = max(diffs, (theirs - mine).abs().max().item())
    for (_, _, a), (_, _, b) in zip(_pairs(ours, model)[:6], _pairs(ours, model)[6:12]):  # actor vs its target: both moved
        moved = max(moved, (a - b).abs().max().item())
    assert moved > 1e-6  # the actor and target steps happened (not vacuous agreement)
    print(f"lockstep target_noise={target_noise} l2={l2}: max |ours - SB3| over all parameters after 8 updates = {diffs:.3g}")


def _smoke_cfg(run_dir, **extra) -> dict:
    cfg = sb3_config("budget=smoke", "start_steps=100", "algo.hidden=[64,64]", "seed=5")
    return {**cfg, "run_dir": str(run_dir), "progress": False, **extra}


def test_sb3_trial_protocol_and_determinism(tmp_path):
    texts = []
    for name in ("a", "b"):
        run_dir = tmp_path / name
        run_dir.mkdir()
        seen = []
        trial = outside.SB3Trial(_smoke_cfg(run_dir), run_dir, progress=False, on_evaluation=lambda s, ev, seen=seen: seen.append(s))
        trial.run()
        assert seen == [0, 100, 200, 300] and [e["step"] for e in trial.evaluations] == seen
        assert (trial.step, trial.episode, trial.diverged, trial.model._n_updates) == (300, 1, None, 200)
        assert not trial.checkpoint_path.exists()
        texts.append((run_dir / "evaluations.csv").read_text())
        metrics = (run_dir / "metrics.csv").read_text().splitlines()
        assert metrics[0].split(",")[:4] == ["step", "episodes", "time_s", "episode_return"] and "critic_loss" in metrics[0]
        assert [int(line.split(",")[0]) for line in metrics[1:]] == [50, 100, 150, 200, 250, 300]
        # training episodes start where ours do: episode k reset with episode_seed(seed, k, stream=0)
        env = gym.make("Pendulum-v1")
        for k, row in ((0, 0), (1, 200)):
            np.testing.assert_array_equal(trial.model.replay_buffer.observations[row, 0], env.reset(seed=episode_seed(5, k, stream=0))[0])
    lines = texts[0].splitlines()
    assert lines[0] == "step,mean_return,std_return" and [int(line.split(",")[0]) for line in lines[1:]] == [0, 100, 200, 300]
    assert texts[0] == texts[1]  # same seed, same curve


def test_sb3_trial_stops_and_refuses(tmp_path):
    from harness.trials import TrialStopped

    trial = outside.SB3Trial(_smoke_cfg(tmp_path), tmp_path, progress=False, on_evaluation=lambda s, ev: s >= 100)
    with pytest.raises(TrialStopped):
        trial.run()
    assert [e["step"] for e in trial.evaluations] == [0, 100]
    cfg = _smoke_cfg(tmp_path)
    with pytest.raises(ConfigError, match=r"^algo\.bogus: unknown key"):
        outside.SB3Trial({**cfg, "algo": {**cfg["algo"], "bogus": 1}}, tmp_path, progress=False)
    with pytest.raises(ConfigError, match=r"^precision='bf16'"):
        outside.SB3Trial({**cfg, "precision": "bf16"}, tmp_path, progress=False)


def test_a_whole_sb3_run_leaves_a_sealed_record_of_its_own_files(tmp_path, capsys):
    """`run_trial` drives the SB3 trial as it drives ours (the same trial protocol): its record is config.yaml, the CSVs and
    SB3's own model file, sealed in meta.json; no checkpoint, no agent.pt; a second call leaves the finished run as it is."""
    import json

    from harness import rundir
    from harness.train import run_trial

    run_dir = tmp_path / "run"
    assert run_trial(_smoke_cfg(run_dir, logger="tensorboard")) == run_dir
    assert "logger=tensorboard is not written for algo=sb3_td3" in capsys.readouterr().err
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["steps"] == 300 and meta["attempts"][-1]["from_step"] == 0
    assert sorted(meta["manifest"]) == ["config.yaml", "evaluations.csv", "metrics.csv", "sb3_model.zip"]
    assert rundir.verify_manifest(run_dir, meta) == []
    assert not (run_dir / "checkpoint.pt").exists() and not (run_dir / "agent.pt").exists() and not (run_dir / "tb").exists()
    before = (run_dir / "meta.json").read_bytes()
    run_trial(_smoke_cfg(run_dir, logger="tensorboard"))
    assert (run_dir / "meta.json").read_bytes() == before


def test_an_sb3_trial_whose_model_cannot_be_built_closes_its_env(tmp_path, monkeypatch):
    """The env is opened before SB3's model is built: when the build raises, the PyBullet client is released at once, not
    whenever the collector finds it (a leaked low client id broke another test's rendering, issue 34)."""
    import pybullet

    def connected() -> list[int]:
        return [c for c in range(64) if pybullet.isConnected(c)]

    def broken(*args, **kwargs):
        raise RuntimeError("no model today")

    cfg = {**sb3_config("budget=smoke", "env=hopper", "algo.hidden=[16,16]"), "run_dir": str(tmp_path), "progress": False}
    before = connected()
    monkeypatch.setattr(outside, "build_model", broken)
    with pytest.raises(RuntimeError, match="no model today"):
        outside.SB3Trial(cfg, tmp_path, progress=False)
    assert connected() == before
    monkeypatch.undo()
    with outside.SB3Trial(cfg, tmp_path, progress=False) as trial:  # the context manager closes it too, once
        assert len(connected()) == len(before) + 1
    trial.close()
    assert connected() == before
