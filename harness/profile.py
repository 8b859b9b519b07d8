"""Table 1 protocol: per-iteration training time and per-action inference time (paper Sec. 4.3).

Training: one env interaction plus one optimisation step, `iterations` times, no evaluation, after a
warm-up that fills the buffer (not timed). Inference: `actions` greedy actions on random states drawn
beforehand (sampling excluded from the timing). One process per variant, one torch thread.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time

import numpy as np
import torch

import algorithms

from .envs import make_env


def profile_config(cfg: dict, iterations: int, actions: int, warmup: int = 1000, raw: bool = False, ops: int = 0) -> dict:
    """Time one configuration; returns mean/std/median in milliseconds for training and inference
    (and, with `raw`, every sample in seconds as `train_s` / `infer_s`; with `ops > 0`, the `ops` costliest
    operators of an update and of an action under torch.profiler, taken after the timed blocks)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch.set_num_threads(int(cfg["threads"]))
    torch.set_flush_denormal(True)  # as every trial does (harness.train.FLUSH_DENORMAL_NOTE)
    env = make_env(cfg["env"]["id"])
    agent = algorithms.make(cfg["algo"]["name"], env.observation_space, env.action_space, cfg["algo"], int(cfg["seed"]), cfg["device"], cfg["precision"])
    obs, _ = env.reset(seed=int(cfg["seed"]))
    agent.begin_episode()

    def interact(random: bool):
        nonlocal obs
        action = agent.random_action() if random else agent.act(obs, explore=True)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        agent.store(obs, action, float(reward), next_obs, bool(terminated))
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
            agent.begin_episode()

    sync = torch.cuda.synchronize if str(cfg["device"]).startswith("cuda") else (lambda: None)  # time the work, not its launch

    for _ in range(max(warmup, agent.cfg.batch_size)):
        interact(random=True)
    for _ in range(20):  # untimed: first-call allocations
        interact(random=False)
        agent.update()
    train = np.empty(iterations)
    for i in range(iterations):
        t = time.perf_counter()
        interact(random=False)
        agent.update()
        sync()
        train[i] = time.perf_counter() - t
    rng = np.random.default_rng(0)
    low = np.maximum(env.observation_space.low, -1.0)
    high = np.minimum(env.observation_space.high, 1.0)
    states = rng.uniform(low, high, (actions, env.observation_space.shape[0])).astype(np.float32)
    infer = np.empty(actions)
    for i in range(actions):
        t = time.perf_counter()
        agent.act(states[i], explore=False)  # returns a host array: includes the device-to-host copy
        infer[i] = time.perf_counter() - t
    if ops > 0:
        from torch.profiler import profile

        op_tables = {}
        for what, n, step in (("update", min(iterations, 50), lambda i: (interact(random=False), agent.update())),
                              ("action", min(actions, 500), lambda i: agent.act(states[i], explore=False))):
            with _fd2_silenced():  # kineto prints a 'USDT ... profiler_start/stop' line per session on fd 2
                prof = profile()
                prof.start()
            for i in range(n):
                step(i)
            with _fd2_silenced():
                prof.stop()
            op_tables[what] = top_operators(prof, n, ops)
    env.close()
    ms = lambda a: {"mean": float(a.mean() * 1e3), "std": float(a.std() * 1e3), "median": float(np.median(a) * 1e3)}  # noqa: E731
    result = {"training_ms": ms(train), "inference_ms": ms(infer), "iterations": iterations, "actions": actions,
              "threads": int(cfg["threads"]), "device": cfg["device"], "precision": cfg.get("precision", "fp32")}
    if raw:
        result.update(train_s=train, infer_s=infer)
    if ops > 0:
        result["ops"] = op_tables
    return result


@contextlib.contextmanager
def _fd2_silenced():
    """Point the process's stderr file descriptor at /dev/null for the duration (C++ log lines included)."""
    sys.stderr.flush()
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def top_operators(prof, calls: int, k: int) -> list[dict]:
    """The `k` aten operators with the most self CPU time, per call of the profiled step, with their share."""
    events = [e for e in prof.key_averages() if e.key.startswith("aten::")]
    total = sum(e.self_cpu_time_total for e in events) or 1.0
    events.sort(key=lambda e: -e.self_cpu_time_total)
    return [{"op": e.key, "us": e.self_cpu_time_total / calls, "share": e.self_cpu_time_total / total, "calls": e.count / calls}
            for e in events[:k]]
