"""`reproduce --dry-run`: the trials a command would run, each one's status, and a measured estimate of the wall time.
Runs nothing and writes nothing; the estimate times a short probe of each distinct (variant, env)."""

from __future__ import annotations

import json
import os
import time

from .outside_config import OUTSIDE_ALGOS
from .runner import dedupe, status_of
from .status import FINISHED, RESUMABLE, RUNNING

_PROBED: dict[str, float] = {}  # probe key -> seconds per step, measured once per process (a plan's check and its dry run)


def _probe_key(cfg: dict, probe_iterations: int) -> str:
    return json.dumps([cfg["algo"], cfg["env"]["id"], cfg["device"], cfg.get("precision"), probe_iterations], sort_keys=True, default=str)


def estimate_seconds(specs, probe_iterations: int = 40) -> dict[tuple[str, str], float]:
    """Measured seconds per training iteration for each distinct (variant, env), from a short probe (each distinct config
    probed once per process)."""
    from .profile import profile_config

    costs: dict[tuple[str, str], float] = {}
    for s in specs:
        key = (s.variant, s.env)
        if key not in costs:
            cfg = {**s.config, "algo": {**s.config["algo"], "buffer_size": 5000}}
            probe = _probe_key(cfg, probe_iterations)
            if probe not in _PROBED:
                if cfg["algo"]["name"] in OUTSIDE_ALGOS:
                    _PROBED[probe] = outside_seconds_per_step(cfg, probe_iterations)
                else:
                    _PROBED[probe] = profile_config(cfg, probe_iterations, 1, warmup=300)["training_ms"]["median"] / 1e3
            costs[key] = _PROBED[probe]
    return costs


def seconds_left(s, per_step_s: float) -> float:
    """Seconds left to train a trial at `per_step_s`: from a resumable (or running) run's checkpoint on, the warm-up steps
    (random actions, no update) free."""
    from .rundir import checkpoint_step

    begin = checkpoint_step(s.run_dir) or 0 if status_of(s) in (RESUMABLE, RUNNING) else 0
    return per_step_s * max(0, int(s.config["total_steps"]) - max(begin, int(s.config["start_steps"])))


def outside_seconds_per_step(cfg: dict, iterations: int, warmup: int = 300) -> float:
    """An outside library's training step (env step + update), timed over `iterations` steps after `warmup`."""
    import torch

    from .envs import make_env
    from .outside import build_model

    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    env = make_env(cfg["env"]["id"])
    try:
        model = build_model(cfg["algo"], env, int(cfg["seed"]), learning_starts=warmup // 2)
        model.learn(warmup)
        t0 = time.perf_counter()
        model.learn(iterations, reset_num_timesteps=False)
        return (time.perf_counter() - t0) / iterations
    finally:
        env.close()  # a probe on a Bullet env would otherwise hold a physics client until the collector frees it


def _line(s, costs: dict, twins: dict) -> tuple[str, float]:
    """One trial's line and the seconds left to train it: from a resumable (or running) run's checkpoint on, warm-up
    steps (random actions, no update) free, a copy of a twin or a finished run nothing."""
    from .rundir import checkpoint_step

    status, begin, note = status_of(s), 0, ""
    if status in (RESUMABLE, RUNNING) and (begin := checkpoint_step(s.run_dir) or 0):
        note = f" (from its checkpoint at step {begin:,})"
    sec = seconds_left(s, costs[(s.variant, s.env)])
    if s.trial_id in twins:
        status, sec = f"copy       = {twins[s.trial_id][0].trial_id}", 0.0
    sec = 0.0 if status == FINISHED else sec
    return f"  {s.trial_id:60s} {status:10s} ~{sec / 60:6.1f} min{note}", sec


def dry_run(plan) -> int:
    """List the plan's trials to run, their status and the estimated wall time, and what the backend adds (the slurm
    backend's cost plan, `harness.backends.Backend.plan_lines`); run nothing, write nothing."""
    from .backends import get

    specs = plan.to_run
    costs = estimate_seconds(specs)
    _, twins = dedupe([s for s in specs if status_of(s) != FINISHED], [*plan.sources, *plan.trials])
    backend = get(plan.backend)
    where = "" if backend.runs_elsewhere else f", {plan.jobs} parallel jobs"
    print(f"{len(specs)} trials at budget {plan.budget} on {plan.backend}{where}:")
    total, rows = 0.0, []
    for s in specs:
        line, sec = _line(s, costs, twins)
        total += sec
        rows.append((s, sec))
        print(line)
    if plan.profiles:
        print(f"  + {', '.join(plan.profiles)} profiles (sequential, in this process)")
    if not backend.runs_elsewhere:
        print(f"estimated wall time: ~{total / plan.jobs / 60:.1f} min for the trials (measured per-iteration cost x steps left to "
              f"train after the warm-up / jobs; evaluations add ~10-20%)")
    for line in backend.plan_lines(rows, plan.cluster):
        print(line)
    if plan.backend_note:
        print(f"note: {plan.backend_note}")
    load = os.getloadavg()[0]
    if load > 0.5:
        print(f"note: measured with a load average of {load:.1f} on {os.cpu_count()} cores: other work slowed the probe, "
              "so the estimate is high", flush=True)
    return 0
