"""Seeded greedy episodes: the one episode loop behind every evaluation of a policy.

A run's periodic evaluations (`harness.train`, and the SB3 reference in `harness.outside`), `python -m harness
evaluate` and its videos (`harness.render`) all play their episodes here, so "the run's own evaluation episodes" has
one definition: a fresh env per evaluation, episode k reset with `episode_seed(seed, k, EVAL_STREAM)` (Fujimoto's
seed + 100 convention, generalised to one seed per episode), greedy actions (`act(obs, explore=False)`), until the
env terminates or its time limit truncates (or `max_steps`, for a shorter look).

Training episodes are reset from the other stream (`episode_seed(seed, k, TRAIN_STREAM)`), so an env never carries
hidden state across a checkpoint and no evaluation shifts the training episodes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Protocol

import numpy as np

from .envs import make_env

TRAIN_STREAM, EVAL_STREAM = 0, 1


def episode_seed(seed: int, episode: int, stream: int) -> int:
    """Seed of one env reset: stream 0 (TRAIN_STREAM) trains, stream 1 (EVAL_STREAM) evaluates."""
    return int(np.random.SeedSequence([seed, stream, episode]).generate_state(1)[0])


class Policy(Protocol):
    """What an episode needs of an agent: our agents, one head of one (`harness.evaluate.HeadPolicy`), SB3's model."""

    def act(self, obs: np.ndarray, explore: bool = False) -> np.ndarray: ...


@dataclasses.dataclass(frozen=True)
class Episode:
    ret: float  # the undiscounted return
    steps: int
    seed: int  # of its reset
    terminated: bool  # ended by the env (e.g. reached MountainCar's goal), not by the time limit or max_steps
    info: dict = dataclasses.field(default_factory=dict)  # the last step's info (its "is_success", where the env sets one)


def play(env, policy: Policy, seed: int, max_steps: int | None = None,
         on_step: Callable[[int, float, bool], None] | None = None) -> Episode:
    """One greedy episode on `env` from `reset(seed=seed)`. `on_step(t, return so far, done)` is called after the reset
    (t = 0) and after every step (how a video draws its frames). An episode whose last step both terminates and truncates
    counts as terminated."""
    obs, _ = env.reset(seed=seed)
    total, steps, terminated, done, info = 0.0, 0, False, False, {}
    if on_step is not None:
        on_step(0, total, done)
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy.act(obs, explore=False))
        total += float(reward)
        steps += 1
        done = terminated or truncated or (max_steps is not None and steps >= max_steps)
        if on_step is not None:
            on_step(steps, total, done)
    return Episode(total, steps, seed, bool(terminated), dict(info))


def run_episodes(policy: Policy, env_id: str, seed: int, episodes: int, max_steps: int | None = None) -> list[Episode]:
    """The evaluation episodes 0..episodes-1 of `seed` on a fresh env (closed afterwards)."""
    env = make_env(env_id)
    try:
        return [play(env, policy, episode_seed(seed, k, EVAL_STREAM), max_steps) for k in range(episodes)]
    finally:
        env.close()


def evaluate_episodes(policy: Policy, env_id: str, seed: int, episodes: int) -> tuple[list[float], list[bool]]:
    """Each evaluation episode's return, and whether it terminated (rather than hit the time limit)."""
    played = run_episodes(policy, env_id, seed, episodes)
    return [e.ret for e in played], [e.terminated for e in played]


def evaluate(policy: Policy, env_id: str, seed: int, episodes: int) -> tuple[float, float]:
    """Mean and (population) std of the greedy return over the evaluation episodes: a row of evaluations.csv."""
    returns, _ = evaluate_episodes(policy, env_id, seed, episodes)
    return float(np.mean(returns)), float(np.std(returns))
