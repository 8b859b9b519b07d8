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


def profile_config(cfg: dict, iterations: int, actions: int, warmup: int = 1000, raw: bool = False, ops: int = 0,
                   work: bool = False) -> dict:
    """Time one configuration; returns mean/std/median in milliseconds for training and inference, and the mean
    env step inside the timed iterations (`env_step_ms`) and alone, in the random warm-up (`env_step_alone_ms`). With `raw`, every sample in seconds as `train_s` /
    `infer_s`; with `ops > 0`, the `ops` costliest operators of an update and of an action under torch.profiler,
    taken after the timed blocks; with `work`, what an update and an action ask of the machine (`work_per_step`)."""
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
        t = time.perf_counter()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        env_s[0] += time.perf_counter() - t
        agent.store(obs, action, float(reward), next_obs, bool(terminated))
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
            agent.begin_episode()

    sync = torch.cuda.synchronize if str(cfg["device"]).startswith("cuda") else (lambda: None)  # time the work, not its launch

    env_s = [0.0]
    for _ in range(max(warmup, agent.cfg.batch_size)):
        interact(random=True)
    env_alone_ms = env_s[0] / max(warmup, agent.cfg.batch_size) * 1e3  # random actions, no updates in between
    for _ in range(20):  # untimed: first-call allocations
        interact(random=False)
        agent.update()
    train = np.empty(iterations)
    env_s[0] = 0.0
    for i in range(iterations):
        t = time.perf_counter()
        interact(random=False)
        agent.update()
        sync()
        train[i] = time.perf_counter() - t
    env_step_ms = env_s[0] / iterations * 1e3  # inside the training loop, after each update
    rng = np.random.default_rng(0)
    low = np.maximum(env.observation_space.low, -1.0)
    high = np.minimum(env.observation_space.high, 1.0)
    states = rng.uniform(low, high, (actions, env.observation_space.shape[0])).astype(np.float32)
    infer = np.empty(actions)
    for i in range(actions):
        t = time.perf_counter()
        agent.act(states[i], explore=False)  # returns a host array: includes the device-to-host copy
        infer[i] = time.perf_counter() - t
    op_tables, profiles = {}, {}
    if ops > 0:  # plain sessions: recording shapes and FLOPs would inflate the operators' times
        op_tables = {"update": top_operators(*_profiled(lambda i: (interact(random=False), agent.update()), min(iterations, 50)), ops),
                     "action": top_operators(*_profiled(lambda i: agent.act(states[i], explore=False), min(actions, 500)), ops)}
    if work:  # the update alone (not the iteration's action), and actions, with shapes and FLOP counts
        profiles = {"update": _profiled(lambda i: agent.update(), min(iterations, 50), shapes=True),
                    "action": _profiled(lambda i: agent.act(states[i], explore=False), min(actions, 500), shapes=True)}
    env.close()
    ms = lambda a: {"mean": float(a.mean() * 1e3), "std": float(a.std() * 1e3), "median": float(np.median(a) * 1e3)}  # noqa: E731
    result = {"training_ms": ms(train), "inference_ms": ms(infer), "env_step_ms": env_step_ms, "env_step_alone_ms": env_alone_ms,
              "iterations": iterations, "actions": actions,
              "threads": int(cfg["threads"]), "device": cfg["device"], "precision": cfg.get("precision", "fp32")}
    if raw:
        result.update(train_s=train, infer_s=infer)
    if ops > 0:
        result["ops"] = op_tables
    if work:
        result["work"] = work_per_step(*profiles["update"], *profiles["action"])
    return result


# Where each matmul's weight operand sits: `baddbmm(bias, x, weight)`, `bmm(x, weight)`, `addmm(bias, x, weight)`, ...
_WEIGHT_OPERAND = {"aten::baddbmm": 2, "aten::bmm": 1, "aten::addmm": 2, "aten::mm": 1, "aten::addmv": 1, "aten::mv": 0}


def work_per_step(update_prof, updates: int, action_prof, actions: int) -> dict:
    """What one update and one action ask of the machine, from profiles taken with shapes and FLOP counts.

    `update_gflop`: matmul FLOPs per update as torch.profiler counts them (forward and backward). `action_weight_mb`:
    the bytes of every matrix a greedy action multiplies by (the second operand of each matmul: the weights, plus, for
    DBDDPG, its K x K score product's few bytes; fp32, as acting runs), i.e. the weights it must read at least once.
    """
    flops = sum(e.flops or 0 for e in _outermost(update_prof) if e.name in _WEIGHT_OPERAND)  # the profiler also counts adds, muls
    weight_bytes = 0
    for e in _outermost(action_prof):
        index = _WEIGHT_OPERAND.get(e.name)
        if index is not None and len(e.input_shapes) > index and e.input_shapes[index]:
            weight_bytes += 4 * int(np.prod(e.input_shapes[index]))
    return {"update_gflop": flops / updates / 1e9, "action_weight_mb": weight_bytes / actions / 1e6}


def _outermost(prof) -> list:
    """The profile's events minus those whose direct parent has the same name (autocast re-dispatches a matmul to
    itself, and both calls are recorded: counting both would double its FLOPs)."""
    return [e for e in prof.events() if e.cpu_parent is None or e.cpu_parent.name != e.name]


def _profiled(step, n: int, shapes: bool = False) -> tuple:
    """`(profile, n)` of `step(0) .. step(n - 1)` under torch.profiler (with input shapes and FLOP counts if `shapes`)."""
    from torch.profiler import profile

    with _fd2_silenced():  # kineto prints a 'USDT ... profiler_start/stop' line per session on fd 2
        prof = profile(record_shapes=shapes, with_flops=shapes)
        prof.start()
    for i in range(n):
        step(i)
    with _fd2_silenced():
        prof.stop()
    return prof, n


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
