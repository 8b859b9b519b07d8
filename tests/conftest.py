"""Shared helpers: real algorithm configs (from the shipped YAML files), shrunk for speed."""

from __future__ import annotations

import copy
import functools
import signal

import gymnasium as gym
import numpy as np
import pytest
import torch

import algorithms
from harness import config as harness_config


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
