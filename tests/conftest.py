"""Shared helpers: real algorithm configs (from the shipped YAML files), shrunk for speed; and two checks on every test:

- sealed from the user's environment: the variables that point the harness at a user's code, config or identity
  (`USER_VARIABLES`) are removed from `os.environ` when this file is imported (before any test module is collected:
  tests/test_cli.py builds the algorithm registry, which imports ALGORITHMS_PLUGINS, at collection) and again before
  and after each test. Subprocesses inherit `os.environ`, so they start clean too (`clean_env` for an explicit `env=`);
  a test that needs a variable sets it itself (`monkeypatch.setenv`, or `env={**clean_env(), NAME: value}`).
- no PyBullet physics client outlives its test: a test that leaves one connected, or leaves an env for the garbage
  collector to disconnect, fails at its teardown (`_no_physics_client_left`).

And the one real Slurm of tests/test_slurm.py and tests/test_sweeps_slurm.py (`slurm`, `submitit_or_skip`).
"""

from __future__ import annotations

import copy
import functools
import gc
import os
import signal
import subprocess
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import algorithms
from harness import config as harness_config
from harness.envs import quiet_stdout

ROOT = Path(__file__).resolve().parent.parent
USER_VARIABLES = ("ALGORITHMS_PLUGINS", "HARNESS_EXTRA_CONF", "HARNESS_COMMIT", "HARNESS_SEAL_KEY")


def scrub_user_environment(environ=os.environ) -> None:
    """Remove every variable of `USER_VARIABLES` from `environ`. Platform variables (MUJOCO_GL, ...) stay."""
    for name in USER_VARIABLES:
        environ.pop(name, None)


def clean_env(**extra: str) -> dict[str, str]:
    """An environment for a subprocess: `os.environ` less `USER_VARIABLES`, plus `extra`."""
    env = dict(os.environ)
    scrub_user_environment(env)
    return {**env, **extra}


scrub_user_environment()  # at import, before any test module is collected (none of the imports above reads them)


@functools.cache
def _shipped_algo_config(name: str) -> dict:
    return harness_config.to_container(harness_config.load([f"algo={name}", "env=Pendulum-v1"]))["algo"]


def algo_config(name: str, **overrides) -> dict:
    """The shipped `conf/algo/<name>.yaml`, with small networks unless overridden. The composed YAML is cached
    per name (composing costs ~0.3 s); every call gets its own deep copy."""
    cfg = copy.deepcopy(_shipped_algo_config(name))
    cfg.update(hidden=[16, 16], batch_size=8, buffer_size=1000)
    cfg.update(overrides)
    return cfg


def box(dim: int, low: float = -1.0, high: float = 1.0) -> gym.spaces.Box:
    return gym.spaces.Box(low, high, (dim,), np.float32)


OBS_DIM, ACT_DIM = 5, 3


def make_agent(name: str, seed: int = 0, action_high: float = 2.0, **overrides) -> algorithms.Agent:
    return algorithms.make(name, box(OBS_DIM, -10, 10), box(ACT_DIM, -action_high, action_high), algo_config(name, **overrides), seed)


def fill(agent: algorithms.Agent, n: int = 64, seed: int = 0, terminal_every: int = 7) -> None:
    """Random transitions, every `terminal_every`-th one terminal."""
    rng = np.random.default_rng(seed)
    low, high = agent._low_np, agent._high_np
    for i in range(n):
        agent.store(rng.normal(size=agent.obs_dim), rng.uniform(low, high), float(rng.normal()),
                    rng.normal(size=agent.obs_dim), i % terminal_every == 0)


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _sealed_from_user_environment():
    """Each test starts without the user's USER_VARIABLES, and leaves none behind that it set without monkeypatch."""
    scrub_user_environment()
    yield
    scrub_user_environment()


# --- PyBullet physics clients -----------------------------------------------------------------------
class _BulletClients:
    """What this process did with PyBullet physics clients since the last check: the ids it connected, and the ids the
    garbage collector disconnected (a `BulletClient` collected while still connected: its env was never closed)."""

    def __init__(self):
        self.pybullet = None
        self.opened: list[int] = []
        self.collected: list[int] = []
        self.reported: set[int] = set()  # left connected and said so: its collection later is not blamed again

    def watch(self) -> None:
        """Wrap `pybullet.connect` and `BulletClient.__del__` (pybullet_envs_gymnasium connects through both)."""
        try:
            with quiet_stdout((1, 2)):  # pybullet prints its build time to fd 2 on import
                import pybullet
                from pybullet_utils import bullet_client
        except ImportError:
            return
        self.pybullet, connect, collect = pybullet, pybullet.connect, bullet_client.BulletClient.__del__

        @functools.wraps(connect)
        def watched_connect(*args, **kwargs):
            client = connect(*args, **kwargs)
            if client >= 0:
                self.opened.append(client)
            return client

        def watched_del(client_object):
            client = getattr(client_object, "_client", -1)
            if client >= 0 and getattr(client_object, "_pid", None) == os.getpid() and pybullet.isConnected(client):
                if client in self.reported:
                    self.reported.discard(client)
                else:
                    self.collected.append(client)
            collect(client_object)

        pybullet.connect, bullet_client.BulletClient.__del__ = watched_connect, watched_del

    def connected(self, clients) -> list[int]:
        return sorted({c for c in clients if self.pybullet.isConnected(c)})

    def problems(self, before: int) -> list[str]:
        """Since the last check: the clients that this test connected (`opened[before:]`) and left connected, and those
        that the collector disconnected. A few isConnected calls when all is well; a collection only when a client is
        still connected, to tell an env that is still referenced from one left to the collector."""
        if self.pybullet is None or not (self.opened or self.collected):
            return []
        left, fixtures = self.connected(self.opened[before:]), self.connected(self.opened[:before])
        if left or fixtures:  # fixtures: connected by a wider fixture's setup, which may hold its env on purpose
            gc.collect()  # an env left unreachable is disconnected now (and counted as collected), not at a random later time
            left = self.connected(left)
        collected = sorted(set(self.collected))
        self.opened, self.collected = [], []
        self.reported |= set(left)
        out = []
        if left:
            out.append(f"left PyBullet physics client(s) {left} connected (an env still referenced, never closed)")
        if collected:
            out.append(f"left PyBullet physics client(s) {collected} to the garbage collector, which disconnected them "
                       "(an env never closed)")
        return out


BULLET = _BulletClients()
BULLET.watch()


@pytest.fixture(autouse=True)
def _no_physics_client_left():
    """A test that leaves a PyBullet env open fails by itself. Client ids are handed out lowest-free-first, and an env
    left open holds one until the collector frees it at a random later time; pybullet 3.2.7 asks client 0 for some
    calls whatever client they name, so a leaked env once broke another test's rendering (issue 34). A client that a
    wider-scoped fixture connected and still holds is allowed; one that the collector had to disconnect never is."""
    before = len(BULLET.opened)
    yield
    problems = BULLET.problems(before)
    if problems:
        pytest.fail(f"this test (or a fixture it set up) {'; and '.join(problems)}: close every env it opens "
                    "(env.close(), harness.render.close_env), on every way out, exceptions included", pytrace=False)


def capture_steps(agent: algorithms.Agent) -> list[dict]:
    """Record every optimiser step the agent takes: which network it steps ("actor" / "critic"), the loss,
    the loss's gradients w.r.t. that network's parameters (in `parameters()` order), and deep copies of all
    networks as they were when the loss was stepped (so a slow reference can recompute it). The step itself
    then runs unchanged."""
    calls: list[dict] = []
    nets, opts = agent.networks(), agent.optimizers()
    original = agent.step_on

    def step_on(loss, optimizer):
        name = next(k for k, o in opts.items() if o is optimizer)
        params = list(nets[name].parameters())
        grads = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
        calls.append({
            "name": name, "loss": loss.detach().clone(),
            "grads": [torch.zeros_like(p) if g is None else g.detach().clone() for p, g in zip(params, grads)],
            "nets": {k: copy.deepcopy(v) for k, v in nets.items()},
        })
        original(loss, optimizer)

    agent.step_on = step_on
    return calls


def default_sigint() -> None:
    """`preexec_fn` of a child that a test stops with Ctrl-C: a test run launched in the background (`nohup ... &`)
    ignores SIGINT, and children inherit that; the child must see Ctrl-C as a user's terminal sends it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The shuffle's seed on the last lines too (`-q` hides pytest-randomly's header): a failing order can be replayed
    with `python -m pytest --randomly-seed=N`."""
    seed = getattr(config.option, "randomly_seed", None)
    if seed is not None:
        terminalreporter.write_line(f"shuffled by pytest-randomly, seed {seed} (replay: python -m pytest --randomly-seed={seed})")



@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """The files that hold slow tests (`-m slow`: they train, kill, sweep or learn) are handed out first, each file's place
    among them and every test's place within its file still pytest-randomly's shuffle (this wrapper is outside its: it
    sorts after the shuffle, stably). pytest-xdist's --dist loadfile gives each worker a file at a time in this order, so
    a long file (test_learning.py: over 4 min beside other work) no longer starts last and leaves the other worker idle
    meanwhile. (Taken back once, in 2438a36, on a suspicion that the order caused a worker's closed output; that was
    submitit's import closing absl's log stream, `harness.backends.import_submitit`.)"""
    result = yield
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow)
    return result


# --- a real Slurm -----------------------------------------------------------------------------------------------------
SLURM_SCRIPT = ROOT / "scripts" / "local_slurm.sh"
SLURM_MUST = os.environ.get("HARNESS_TEST_SLURM") == "1"  # the project's own variable: then the Slurm tests must run


def skip_or_fail(why: str):
    """Skip, saying why; with HARNESS_TEST_SLURM=1, fail instead (a Slurm test that was asked for must not skip)."""
    if SLURM_MUST:
        pytest.fail(f"HARNESS_TEST_SLURM=1 but {why}")
    pytest.skip(why)


def submitit_or_skip(why: str = "submitit is not installed (pip install -e '.[slurm]')"):
    """submitit, imported as the harness imports it (`harness.backends.import_submitit`: a plain `import submitit` runs
    a logging.config.dictConfig that closes every handler the process has, absl's closing the capture file of this
    pytest worker with it); a skip where it is not installed."""
    from harness.backends import import_submitit

    try:
        return import_submitit()
    except ImportError:
        pytest.skip(why)


@pytest.fixture(scope="module")
def slurm():
    """A running local Slurm, started here unless it was up already. It is left running (`scripts/local_slurm.sh stop`
    stops it; .ci/run does so at its end): two modules on two xdist workers share it, and one module's end must not stop
    it under the other."""
    if not SLURM_MUST:
        pytest.skip("a real Slurm is started only with HARNESS_TEST_SLURM=1 (it installs slurm-wlm and munge as root and "
                    "writes /etc/slurm/slurm.conf; .ci/run sets it)")
    from harness.backends import import_submitit

    try:
        import_submitit()
    except ImportError:
        skip_or_fail("submitit is not installed (pip install -e '.[slurm]')")
    if not SLURM_SCRIPT.is_file():
        pytest.fail(f"{SLURM_SCRIPT} is missing")
    proc = subprocess.run(["bash", str(SLURM_SCRIPT), "start"], capture_output=True, text=True, timeout=900)
    if proc.returncode == 2:
        skip_or_fail(f"Slurm cannot start here: {proc.stderr.strip()}")
    assert proc.returncode == 0, proc.stdout + proc.stderr
