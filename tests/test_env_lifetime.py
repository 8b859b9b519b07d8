"""Every env a trial opens is closed when the trial ends, on every way out (finished, stopped, failed, Ctrl-C, a config
its agent refuses), not when the garbage collector finds it; and a test that leaves a PyBullet physics client
connected fails by itself (tests/conftest.py). Issue 34: a leaked env held PyBullet client 0, and the collector freed it
in the middle of another test's video."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from harness import config as harness_config
from harness.envs import make_env
from harness.train import Trial, TrialFailed, TrialStopped, run_trial

from .conftest import BULLET, clean_env

ROOT = Path(__file__).resolve().parents[1]


class Counted(gym.Env):
    """A 1-D drift env that keeps count of its open instances (`LIVE`); mode 'raise' raises at step `fail_at`."""

    LIVE: set[int] = set()
    observation_space = gym.spaces.Box(-10, 10, (2,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, mode: str = "ok", fail_at: int = 15):
        self.mode, self.fail_at, self.t = mode, fail_at, 0
        Counted.LIVE.add(id(self))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.np_random.normal(size=2).astype(np.float32), {}

    def step(self, action):
        self.t += 1
        if self.mode == "raise" and self.t >= self.fail_at:
            raise RuntimeError(f"injected failure at step {self.t}")
        return self.np_random.normal(size=2).astype(np.float32), -float(np.square(action).sum()), False, self.t % 10 == 0, {}

    def close(self):
        Counted.LIVE.discard(id(self))


for _id, _mode in (("HarnessTest/Counted-v0", "ok"), ("HarnessTest/CountedRaises-v0", "raise")):
    if _id not in gym.registry:
        gym.register(_id, entry_point=Counted, kwargs={"mode": _mode})


def _cfg(run_dir: Path, env_id: str = "HarnessTest/Counted-v0", *extra: str) -> dict:
    return harness_config.to_container(harness_config.load([
        "algo=td3", f"env={env_id}", "total_steps=60", "start_steps=10", "eval_every=20", "eval_episodes=1",
        "checkpoint_every=20", "log_every=10", "progress=false", f"run_dir={run_dir}",
        "algo.hidden=[8,8]", "algo.batch_size=4", "algo.buffer_size=100", *extra]))


@pytest.fixture
def live():
    Counted.LIVE.clear()
    yield Counted.LIVE
    Counted.LIVE.clear()


def _stop_at(step: int, error: type[BaseException] | None = None):
    def on_evaluation(s, evaluations):
        if s >= step and error is not None:
            raise error()
        return s >= step
    return on_evaluation


@pytest.mark.parametrize("how", ["finished", "stopped", "failed", "ctrl-c"])
def test_a_trial_closes_every_env_it_opened_on_every_way_out(tmp_path, live, how):
    """The training env (rebuilt after every checkpoint), the evaluation envs: none is open once run_trial returns or
    raises. Stopped (a sweep's pruning), failed and Ctrl-C went out without closing the training env before."""
    env_id = "HarnessTest/CountedRaises-v0" if how == "failed" else "HarnessTest/Counted-v0"
    on_evaluation = {"finished": None, "stopped": _stop_at(40), "failed": None, "ctrl-c": _stop_at(40, KeyboardInterrupt)}[how]
    expected = {"finished": None, "stopped": TrialStopped, "failed": (TrialFailed, RuntimeError), "ctrl-c": KeyboardInterrupt}[how]
    cfg = _cfg(tmp_path / "run", env_id)
    if expected is None:
        run_trial(cfg, on_evaluation=on_evaluation)
    else:
        with pytest.raises(expected) as caught:  # the traceback, held here, holds the trial and its env
            run_trial(cfg, on_evaluation=on_evaluation)
        assert caught.traceback
    assert not live


def test_a_trial_whose_agent_is_refused_closes_its_env(tmp_path, live):
    cfg = _cfg(tmp_path / "run")
    with pytest.raises(Exception, match="precision"):
        Trial({**cfg, "precision": "fp8"}, tmp_path / "run", progress=False)
    assert not live


def test_close_is_idempotent_and_a_trial_is_a_context_manager(tmp_path, live):
    cfg = _cfg(tmp_path / "run")
    with Trial(cfg, tmp_path / "run", progress=False) as trial:
        assert len(live) == 1
        trial.close()
        assert not live
        trial.close()
        assert trial.env.observation_space.shape == (2,)  # a closed env keeps its spaces (save_result reads them)
    trial.close()
    with Trial(cfg, tmp_path / "run", progress=False):
        assert len(live) == 1
    assert not live


def test_a_stopped_bullet_trial_leaves_no_physics_client(tmp_path):
    """The cause seen in issue 34, end to end: a Hopper trial stopped by a sweep's pruning at its first evaluation.
    Checked without a garbage collection, while the caught exception still holds the trial."""
    cfg = harness_config.load(["algo=td3", "env=hopper", "budget=smoke", "progress=false", "algo.hidden=[8,8]",
                               f"run_dir={tmp_path / 'run'}"])
    with pytest.raises(TrialStopped) as caught:
        run_trial(cfg, on_evaluation=lambda step, evaluations: True)
    assert caught.traceback and BULLET.connected(BULLET.opened) == []


def test_a_bullet_env_whose_first_reset_fails_is_closed(monkeypatch):
    """make_env resets the env it makes; a reset that raises (after PyBullet connected) leaves no client behind."""
    from pybullet_envs_gymnasium.env_bases import MJCFBaseBulletEnv

    original = MJCFBaseBulletEnv.reset

    def failing_reset(self, seed=None, options=None):
        original(self, seed=seed, options=options)
        raise RuntimeError("injected failure after the first reset")

    monkeypatch.setattr(MJCFBaseBulletEnv, "reset", failing_reset)
    start = len(BULLET.opened)
    with pytest.raises(RuntimeError, match="injected") as caught:
        make_env("HopperBulletEnv-v0")
    assert caught.traceback and BULLET.opened[start:] and BULLET.connected(BULLET.opened[start:]) == []


# --- the conftest check -------------------------------------------------------------------------------
LEAKS = '''
from harness.envs import make_env

HELD = []


def test_closes():
    make_env("HopperBulletEnv-v0").close()


def test_leaves_a_client_connected():
    HELD.append(make_env("HopperBulletEnv-v0"))


def test_leaves_an_env_to_the_collector():
    env = make_env("HopperBulletEnv-v0")
    env.unwrapped.cycle = env  # unreachable once the test returns, but freed by a collection only
    del env


def test_next_one_is_clean():
    make_env("HopperBulletEnv-v0").close()
'''


def test_a_test_that_leaves_a_physics_client_connected_fails(tmp_path):
    """The autouse check of tests/conftest.py, in a pytest run of its own: the two leaking tests fail (at teardown), the
    others pass, and the leak of one is not blamed on the next."""
    (tmp_path / "conftest.py").write_text('pytest_plugins = ["tests.conftest"]\n')
    (tmp_path / "test_leaks.py").write_text(LEAKS)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:randomly", "-p", "no:cacheprovider", "test_leaks.py"],
                          cwd=tmp_path, env=clean_env(PYTHONPATH=str(ROOT)), capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out
    assert "4 passed, 2 errors" in out, out
    assert "ERROR test_leaks.py::test_leaves_a_client_connected" in out
    assert "ERROR test_leaks.py::test_leaves_an_env_to_the_collector" in out
    assert "left PyBullet physics client(s) [0] connected (an env still referenced" in out
    assert "left PyBullet physics client(s) [1] to the garbage collector, which disconnected them" in out
