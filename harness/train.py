"""One trial: a pure function of (config, seed) that leaves a self-describing run directory.

Run directory (the unit of truth for every report):
  config.yaml        fully resolved config
  evaluations.csv    step,mean_return,std_return (first row at step 0, one row per evaluation); for an env whose config
                     says `env.success: terminated` (MountainCarContinuous), also success_rate: the fraction of the
                     evaluation's episodes that terminated (reached the goal) before the time limit
  metrics.csv        training losses, Q means, penalty, head, episode returns (every `log_every` steps)
  meta.json          status, git commit, package versions, machine, device, pid and host, wall time (error if failed);
                     attempts (each process that trained the run: commit, start, end, status, from_step, to_step); for a
                     success env, first_success_step (the step at which the first training episode reached the goal;
                     null if none did: censored at total_steps) and train_successes (training episodes that did); once
                     finished, the manifest: the sha256 of every file above that the run wrote (`harness.rundir`)
  visits.npz         where the training data lies: a 2D histogram of the replay buffer's observations over their
                     first two dimensions, on fixed bins over the observation space's bounds (envs whose first two
                     dimensions are bounded, e.g. MountainCar's position and velocity), at each checkpoint and at the end
  tb/                with `logger=tensorboard`: the same scalars as TensorBoard events (harness/tblog.py)
  checkpoint.pt      agent + optimisers + replay buffer + every generator, at episode boundaries, with its
                     format and the run's config and seed (a checkpoint of another run is refused)
  agent.pt           once finished: the networks and what rebuilds the agent (`harness.agent_file`)
  progress           the latest step (every `log_every` steps), for progress bars of other processes

File names, the run's identity and the checks of its files live in `harness.rundir`. Ctrl-C, SIGTERM and a full disk leave
meta.json `interrupted` and the run resumable; a resume checks the checkpoint's CRCs before it loads it.

Determinism across interruption: a checkpoint is taken only at an episode boundary, and the training
env is rebuilt right after every checkpoint, in an uninterrupted run as in a resumed one; every episode
is reset with a seed derived from (seed, episode index), so the env never carries hidden state across a
checkpoint. Each evaluation builds a fresh env and replays the same seeded episodes (Fujimoto's seed+100
convention, generalised), so evaluations are comparable along the curve.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import io
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Mapping
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch
import yaml
from omegaconf import DictConfig, OmegaConf

import algorithms

from . import provenance, rundir
from .agent_file import CHECKPOINT_FORMAT, atomic_torch_save, load_weights_only, save_agent, tensors_for_weights_only
from .config import ConfigError, validate
from .envs import make_env
from .io import atomic_write, atomic_write_json, atomic_write_text, json_text
from .rundir import AGENT, CHECKPOINT, CONFIG, DIVERGENCE_FACTOR, EVAL_COLUMNS, EVALUATIONS, LOCK, META, METRICS, PROGRESS, VISITS, comparable_config

SUCCESS_COLUMN = "success_rate"  # evaluations.csv, only for envs whose config says env.success: terminated
SUCCESS_RULES = ("terminated",)  # env.success: an episode succeeds if it terminates (reaches the goal) before truncation
LOGGERS = ("none", "tensorboard")
VISIT_BINS = 50  # per axis of visits.npz

FLUSH_DENORMAL_NOTE = (
    "Every trial flushes denormal floats to zero (torch.set_flush_denormal). Adam's second moments and small "
    "gradients underflow into denormals as training goes on, and x86 CPUs compute those up to 10x slower: "
    "a DDPG update on Ant went from 7 ms to 67 ms by step 8,000 without it. Values below 1.2e-38 become 0.")


class TrialFailed(RuntimeError):
    """Training diverged (a non-finite loss or return)."""


class TrialStopped(Exception):
    """The `on_evaluation` callback asked to stop (an Optuna pruner, say); the run dir says `stopped`."""


class Terminated(KeyboardInterrupt):
    """SIGTERM while a trial trains: handled as Ctrl-C is (the run dir says `interrupted` and resumes from its checkpoint)."""


DISK_FULL = (errno.ENOSPC, errno.EDQUOT)


@contextlib.contextmanager
def sigterm_interrupts():
    """While inside: SIGTERM raises `Terminated` where the main thread is, so the trial records itself `interrupted` as on
    Ctrl-C instead of dying with `running` in its meta.json. A second SIGTERM while that is recorded is ignored. Off the main
    thread (where Python cannot take signals) it does nothing. The previous handler comes back on the way out."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise Terminated(f"terminated by {signal.Signals(signum).name}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def episode_seed(seed: int, episode: int, stream: int) -> int:
    """Seed of one env reset: stream 0 trains, stream 1 evaluates."""
    return int(np.random.SeedSequence([seed, stream, episode]).generate_state(1)[0])


def resolve_device(device: str) -> str:
    """`auto` -> cuda if there is a GPU, else cpu; a CUDA device that is not here (no GPU, or an index past the last) is refused."""
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(f"device={device!r}: no CUDA device is available here; use device=cpu")
        try:
            index = torch.device(device).index
        except (RuntimeError, ValueError):
            raise ConfigError(f"device={device!r}: not a device name; allowed is cpu, cuda, cuda:<index> or auto") from None
        count = torch.cuda.device_count()
        if index is not None and index >= count:  # worded as harness.config's check of a composed config
            raise ConfigError(f"device={device!r}: this machine has {count} CUDA device(s); allowed are cpu, cuda, "
                              + ", ".join(f"cuda:{i}" for i in range(count)))
    return device


def default_run_dir(cfg: Mapping) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{cfg['env']['name']}__{cfg['algo']['name']}__{cfg['seed']}__{stamp}"


def evaluate_episodes(agent: algorithms.Agent, env_id: str, seed: int, episodes: int) -> tuple[list[float], list[bool]]:
    """The greedy policy's return and whether it terminated (rather than hit the time limit), for each of `episodes`
    seeded episodes on a fresh env. An episode whose last step both terminates and truncates counts as terminated."""
    env = make_env(env_id)
    returns, terminations = [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=episode_seed(seed, ep, stream=1))
        total, done, terminated = 0.0, False, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(agent.act(obs, explore=False))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
        terminations.append(bool(terminated))
    env.close()
    return returns, terminations


def evaluate(agent: algorithms.Agent, env_id: str, seed: int, episodes: int) -> tuple[float, float]:
    """Mean and std of the greedy policy's return over `episodes` seeded episodes on a fresh env."""
    returns, _ = evaluate_episodes(agent, env_id, seed, episodes)
    return float(np.mean(returns)), float(np.std(returns))


def success_rule(cfg: Mapping) -> str | None:
    """`env.success` of a config (None: the env has no success notion); any other value than SUCCESS_RULES is refused."""
    rule = (cfg.get("env") or {}).get("success")
    if rule is not None and rule not in SUCCESS_RULES:
        raise ConfigError(f"env.success={rule!r}: allowed is {' or '.join(SUCCESS_RULES)} (an episode succeeds if it terminates "
                          "before the time limit), or no key")
    return rule


def visit_bounds(observation_space) -> tuple[np.ndarray, np.ndarray] | None:
    """(low, high) of the first two observation dimensions, None unless both are finite (no fixed bins otherwise)."""
    low, high = np.asarray(observation_space.low, np.float64), np.asarray(observation_space.high, np.float64)
    if low.shape[0] < 2 or not (np.all(np.isfinite(low[:2])) and np.all(np.isfinite(high[:2]))):
        return None
    return low[:2], high[:2]


def visit_histogram(obs: np.ndarray, low: np.ndarray, high: np.ndarray, bins: int = VISIT_BINS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(counts [bins, bins], edges of dim 0, edges of dim 1) of `obs[:, :2]` on fixed bins over [low, high] (values
    outside the bounds fall in the edge bins)."""
    x_edges, y_edges = np.linspace(low[0], high[0], bins + 1), np.linspace(low[1], high[1], bins + 1)
    pts = np.clip(np.asarray(obs, np.float64)[:, :2], low, high)
    counts, _, _ = np.histogram2d(pts[:, 0], pts[:, 1], bins=[x_edges, y_edges])
    return counts.astype(np.int64), x_edges, y_edges


def csv_text(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def write_csv(path: Path, rows: list[dict], columns: list[str]) -> None:
    atomic_write_text(path, csv_text(rows, columns))


def metric_columns(rows: list[dict]) -> list[str]:
    cols: dict[str, None] = {}
    for row in rows:
        cols.update(dict.fromkeys(row))
    return list(cols)


class Trial:
    """The env loop of one run; `run()` trains to `total_steps`, resuming from a checkpoint if one exists."""

    def __init__(self, cfg: Mapping, run_dir: Path, progress: bool, on_evaluation=None):
        self.cfg, self.run_dir, self.progress = cfg, Path(run_dir), progress
        self.on_evaluation = on_evaluation  # (step, evaluations so far) -> True to stop
        self.env_id, self.seed = cfg["env"]["id"], int(cfg["seed"])
        self.device = resolve_device(cfg["device"])
        torch.set_num_threads(int(cfg["threads"]))
        torch.set_flush_denormal(True)  # see FLUSH_DENORMAL_NOTE
        self.env = make_env(self.env_id)
        self.agent = algorithms.make(cfg["algo"]["name"], self.env.observation_space, self.env.action_space,
                                     cfg["algo"], self.seed, self.device, cfg["precision"])
        self.step, self.episode, self.wall = 0, 0, 0.0
        self.evaluations: list[dict] = []
        self.metrics: list[dict] = []
        self.episode_returns: list[float] = []
        self.last_checkpoint = 0
        self.reward_abs_max = 0.0
        self.diverged: dict | None = None  # {step, q_mean, bound} the first time rundir.DIVERGENCE_RULE fires
        self.success = success_rule(cfg) is not None  # env.success: terminated -> success_rate, first_success_step
        self.first_success_step: int | None = None  # step at which the first training episode terminated (success envs)
        self.train_successes = 0  # training episodes that terminated (success envs)
        self.visit_bounds = visit_bounds(self.env.observation_space)
        self.logger = cfg.get("logger", "none")
        self.tb = None  # harness.tblog.TensorBoardLog while run() runs, with logger=tensorboard

    # --- checkpoints ------------------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / CHECKPOINT

    def identity(self) -> dict:
        """What a checkpoint belongs to: the config keys that change results (seed included)."""
        return comparable_config(self.cfg)

    def save_checkpoint(self) -> None:
        state = {"format": CHECKPOINT_FORMAT, "identity": self.identity(),
                 "agent": tensors_for_weights_only(self.agent.state_dict()), "step": self.step, "episode": self.episode,
                 "wall": self.wall, "evaluations": self.evaluations, "metrics": self.metrics,
                 "episode_returns": self.episode_returns, "reward_abs_max": self.reward_abs_max, "diverged": self.diverged,
                 "first_success_step": self.first_success_step, "train_successes": self.train_successes}
        atomic_torch_save(self.checkpoint_path, state)
        self.last_checkpoint = self.step
        self.save_visits()
        if self.tb is not None:
            self.tb.flush()  # what TensorBoard holds up to this step survives a crash (a resume purges what follows)
        self.env.close()
        self.env = make_env(self.env_id)  # see the module docstring: no env state crosses a checkpoint

    def load_checkpoint(self) -> None:
        path = self.checkpoint_path
        way_out = f"delete it to restart this run from step 0 (rm {path})"
        rundir.verify_checkpoint(path)  # torch.load checks no CRC: bytes changed on disk would resume into other results
        state = load_weights_only(path, "checkpoint", way_out, self.device)
        if state.get("format") != CHECKPOINT_FORMAT:
            raise ConfigError(f"{path}: checkpoint format {state.get('format')!r}, this harness resumes format {CHECKPOINT_FORMAT}; {way_out}")
        mine, theirs = self.identity(), state.get("identity") or {}
        if theirs != mine:
            diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
            shown = ", ".join(f"{k}={theirs.get(k)!r} (this run: {mine.get(k)!r})" for k in diff if k != "algo")
            raise ConfigError(f"{path}: a checkpoint of another run ({shown or 'other algo settings'}); {way_out}")
        try:
            self.agent.load_state_dict(state["agent"])
        except (KeyError, RuntimeError, ValueError, TypeError) as e:
            raise ConfigError(f"{path}: does not fit this agent ({type(e).__name__}: {str(e).splitlines()[0][:100]}); {way_out}") from None
        self.step, self.episode, self.wall = state["step"], state["episode"], state["wall"]
        self.evaluations, self.metrics = state["evaluations"], state["metrics"]
        self.episode_returns = state["episode_returns"]
        self.reward_abs_max, self.diverged = state["reward_abs_max"], state["diverged"]
        self.first_success_step, self.train_successes = state.get("first_success_step"), state.get("train_successes", 0)
        self.last_checkpoint = self.step

    def save_visits(self) -> None:
        """`visits.npz`: the replay buffer's observations, first two dimensions, on fixed bins (see the module docstring)."""
        if self.visit_bounds is None:
            return
        buffer = self.agent.buffer
        obs = buffer._arrays["obs"][: buffer.size]  # a read of the buffer's storage, no copy of the whole buffer
        counts, x_edges, y_edges = visit_histogram(obs, *self.visit_bounds)
        arrays = {"counts": counts, "x_edges": x_edges, "y_edges": y_edges, "dims": np.array([0, 1]), "step": np.array(self.step),
                  "transitions": np.array(buffer.size), "capacity": np.array(buffer.capacity)}

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as f:  # a file object: np.savez would append .npz to the temporary's name
                np.savez_compressed(f, **arrays)

        atomic_write(self.run_dir / VISITS, write)

    def open_logger(self) -> None:
        """logger=tensorboard: a writer that purges what an interrupted process wrote at or after this step, then the rows at
        this step that the checkpoint restored (see harness/tblog.py)."""
        if self.logger != "tensorboard":
            return
        from .tblog import TensorBoardLog

        self.tb = TensorBoardLog(self.run_dir, purge_step=self.step)
        for row in self.metrics:
            if row["step"] >= self.step:
                self.tb.metrics(row, self.episode_returns)
        for row in self.evaluations:
            if row["step"] >= self.step:
                self.tb.evaluation(row)

    # --- the loop ---------------------------------------------------------------------------------
    def run(self) -> None:
        cfg = self.cfg
        total, start_steps, eval_every = int(cfg["total_steps"]), int(cfg["start_steps"]), int(cfg["eval_every"])
        ckpt_every, log_every = int(cfg["checkpoint_every"]), int(cfg["log_every"])
        if self.checkpoint_path.exists():
            self.load_checkpoint()
        self.start_step = self.step  # where this process began: meta.json's attempts
        self.open_logger()
        try:
            self._loop(total, start_steps, eval_every, ckpt_every, log_every)
        finally:
            if self.tb is not None:
                self.tb.close()
                self.tb = None

    def _loop(self, total: int, start_steps: int, eval_every: int, ckpt_every: int, log_every: int) -> None:
        cfg = self.cfg
        bar = progress_bar(total, self.step, f"{cfg['algo']['name']} {cfg['env']['name']} s{self.seed}", self.progress)
        t0, obs, ep_return, last_metrics = time.perf_counter() - self.wall, None, 0.0, {}
        while True:
            due = self.step % eval_every == 0 or self.step == total
            if due and (not self.evaluations or self.evaluations[-1]["step"] != self.step):
                self.record_evaluation(bar)
            if self.step >= total:
                break
            if obs is None:  # episode start
                obs, _ = self.env.reset(seed=episode_seed(self.seed, self.episode, stream=0))
                self.agent.begin_episode()
                ep_return = 0.0
            action = self.agent.random_action() if self.step < start_steps else self.agent.act(obs, explore=True)
            next_obs, reward, terminated, truncated, _ = self.env.step(action)
            self.agent.store(obs, action, float(reward), next_obs, bool(terminated))
            self.step += 1
            ep_return += float(reward)
            self.reward_abs_max = max(self.reward_abs_max, abs(float(reward)))
            if self.step > start_steps:
                last_metrics.update(self.agent.update())
            if self.step % log_every == 0:
                self.record_metrics(last_metrics, time.perf_counter() - t0)
                atomic_write_text(self.run_dir / PROGRESS, f"{self.step}\n")  # read by the runner's progress bar
            if terminated or truncated:
                obs = None
                self.episode += 1
                self.episode_returns.append(ep_return)
                if self.success and terminated:
                    self.train_successes += 1
                    if self.first_success_step is None:
                        self.first_success_step = self.step
                if ckpt_every and self.step - self.last_checkpoint >= ckpt_every and self.step < total:
                    self.wall = time.perf_counter() - t0
                    self.save_checkpoint()
            else:
                obs = next_obs
            bar.update(1)
        self.wall = time.perf_counter() - t0
        bar.close()
        self.env.close()
        self.save_visits()

    def record_evaluation(self, bar) -> None:
        returns, terminations = evaluate_episodes(self.agent, self.env_id, self.seed, int(self.cfg["eval_episodes"]))
        mean, std = float(np.mean(returns)), float(np.std(returns))  # exactly `evaluate`'s
        if not math.isfinite(mean):
            raise TrialFailed(f"non-finite evaluation return at step {self.step}")
        row = {"step": self.step, "mean_return": mean, "std_return": std}
        if self.success:
            row[SUCCESS_COLUMN] = float(np.mean(terminations))
        self.evaluations.append(row)
        write_csv(self.run_dir / EVALUATIONS, self.evaluations, [*EVAL_COLUMNS, *([SUCCESS_COLUMN] if self.success else [])])
        if self.tb is not None:
            self.tb.evaluation(row)
        write_csv(self.run_dir / METRICS, self.metrics, metric_columns(self.metrics) or ["step"])
        bar.set_postfix(eval=f"{mean:.1f}", refresh=False)
        if self.on_evaluation is not None and self.on_evaluation(self.step, list(self.evaluations)):
            raise TrialStopped(f"stopped by the evaluation callback at step {self.step}")

    def record_metrics(self, last: dict, elapsed: float) -> None:
        row = {"step": self.step, "episodes": self.episode, "time_s": round(elapsed, 3),
               "episode_return": self.episode_returns[-1] if self.episode_returns else float("nan")}
        for key, value in last.items():
            row[key] = float(value)
            if key.endswith("loss") and not math.isfinite(row[key]):
                raise TrialFailed(f"non-finite {key} ({row[key]}) at step {self.step}")
        row["reward_abs_max"] = self.reward_abs_max
        self.metrics.append(row)
        if self.tb is not None:
            self.tb.metrics(row, self.episode_returns)
        bound = DIVERGENCE_FACTOR * self.reward_abs_max / max(1e-8, 1.0 - float(self.cfg["algo"]["gamma"]))
        if self.diverged is None and "q_mean" in row and abs(row["q_mean"]) > bound > 0:
            self.diverged = {"step": self.step, "q_mean": row["q_mean"], "bound": bound}
            print(f"warning: {self.run_dir}: diverged at step {self.step}: |q_mean| = {abs(row['q_mean']):.3g} > {bound:.3g} "
                  f"= {DIVERGENCE_FACTOR:g} x max|reward| / (1 - gamma); training goes on, the run is flagged", file=sys.stderr, flush=True)


def progress_bar(total: int, initial: int, desc: str, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="step", disable=not enabled, dynamic_ncols=True,
                smoothing=0.05, mininterval=0.5)


def run_trial(cfg: DictConfig | Mapping, progress: bool | None = None, on_evaluation=None) -> Path:
    """Train one trial to completion (or resume it) and return its run directory.

    `on_evaluation(step, evaluations)` is called after each evaluation; returning True stops the trial
    with `TrialStopped` (how a sweep prunes).

    A finished run directory with the same config is left as it is; one with a different config is
    refused rather than overwritten. A failure is recorded in `meta.json` and re-raised.
    """
    if isinstance(cfg, DictConfig):
        validate(cfg)
        cfg = OmegaConf.to_container(cfg, resolve=True)
    run_dir = Path(cfg["run_dir"]) if cfg.get("run_dir") else default_run_dir(cfg)
    cfg = {**cfg, "run_dir": str(run_dir)}
    resolve_device(cfg["device"])  # every check that needs no file comes before the first file is written
    success_rule(cfg)
    _check_logger(cfg.get("logger", "none"))
    check_run_dir(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        lock = open(run_dir / LOCK, "a+")
    except OSError as e:
        raise ConfigError(f"run_dir={str(run_dir)!r}: cannot write there ({e.strerror}); choose another run_dir") from None
    with lock, sigterm_interrupts():  # one writer per run directory: a rerun waits for an orphaned worker
        _acquire(lock, run_dir)
        try:
            return _run_trial_locked(cfg, run_dir, progress, on_evaluation)
        except OSError as e:
            if e.errno not in DISK_FULL:
                raise
            where = f" writing {e.filename}" if e.filename else ""
            raise ConfigError(f"run_dir={str(run_dir)!r}: {os.strerror(e.errno).lower()}{where}; free some space and rerun the same "
                              "command: the run resumes from its last checkpoint") from None


RUN_MARKERS = (CONFIG, META, CHECKPOINT, LOCK)  # a folder holding one of these is a run directory (perhaps one cut short)


def check_run_dir(run_dir: Path) -> None:
    """Refuse, before anything is created, a run_dir that cannot be one: a file, a symlink to nothing (on the way to it), or a
    folder with files that no run wrote (training there would mix a run's files into someone else's)."""
    run_dir = Path(run_dir)
    for p in (run_dir, *run_dir.parents):
        if p.is_symlink() and not p.exists():
            raise ConfigError(f"run_dir={str(run_dir)!r}: {p} is a dangling symlink (to {os.readlink(p)!r}); remove it or point it at a "
                              "folder")
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"run_dir={str(run_dir)!r}: is a file, not a folder; choose another run_dir")
    if not run_dir.is_dir():
        return
    try:
        entries = sorted(p.name for p in run_dir.iterdir())
    except OSError as e:
        raise ConfigError(f"run_dir={str(run_dir)!r}: cannot read there ({e.strerror}); choose another run_dir") from None
    if entries and not any(name in entries for name in RUN_MARKERS):
        shown = ", ".join(entries[:3]) + (f" and {len(entries) - 3} more" if len(entries) > 3 else "")
        raise ConfigError(f"run_dir={str(run_dir)!r}: holds files that are not a run's ({shown}); a run_dir is a new or empty folder "
                          "or one a run wrote; choose another run_dir")


def _acquire(lock, run_dir: Path) -> None:
    """The run dir's lock; says once, naming the holder's pid, when it has to wait for it."""
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.seek(0)
        holder = lock.read().strip() or "unknown"
        print(f"waiting for {run_dir}: pid {holder} is training it (its lock is freed when it ends)", file=sys.stderr, flush=True)
        fcntl.flock(lock, fcntl.LOCK_EX)
    lock.seek(0)
    lock.truncate()
    lock.write(f"{os.getpid()}\n")
    lock.flush()


def _run_trial_locked(cfg: dict, run_dir: Path, progress: bool | None, on_evaluation) -> Path:
    config_text = yaml.safe_dump(cfg, sort_keys=False)
    existing = run_dir / CONFIG
    old = rundir.read_config(run_dir)
    if old is not None:
        if comparable_config(old) != comparable_config(cfg):
            raise ConfigError(f"run_dir={str(run_dir)!r}: holds a run with a different config; choose another run_dir or delete it")
        meta = rundir.read_meta(run_dir)
        if meta and meta.get("status") == "finished":
            problem = rundir.finished_files_problem(run_dir, int(cfg["total_steps"])) or next(iter(rundir.verify_manifest(run_dir, meta)), None)
            if problem is None:
                return run_dir
            print(f"warning: {run_dir} says finished but {problem}: training it again from step 0", file=sys.stderr, flush=True)
    earlier = rundir.earlier_attempts(rundir.read_meta(run_dir) if old is not None else None, run_dir)
    atomic_write_text(existing, config_text)
    device = resolve_device(cfg["device"])
    commit, started = provenance.git_commit(), _now()
    attempt = {"commit": commit, "started": started, "from_step": None}  # completed when this process ends (see _end_attempt)
    meta = {"status": "running", "seed": cfg["seed"], "algo": cfg["algo"]["name"], "env": cfg["env"]["id"],
            "commit": commit, "versions": provenance.versions(), "machine": provenance.machine(device),
            "threads": cfg["threads"], "flush_denormal": True, "started": started,
            "pid": os.getpid(), "host": rundir.host_name(), "attempts": [*earlier, attempt]}
    atomic_write_json(run_dir / META, meta)
    trial = None
    try:
        from .outside import OUTSIDE_ALGOS, SB3Trial  # lazy: outside imports this module

        trial_class = SB3Trial if cfg["algo"]["name"] in OUTSIDE_ALGOS else Trial
        if trial_class is SB3Trial and cfg.get("logger", "none") != "none":
            print(f"warning: {run_dir}: logger={cfg['logger']} is not written for algo={cfg['algo']['name']} (an outside library's "
                  "loop); its CSVs are the record", file=sys.stderr, flush=True)
        trial = trial_class(cfg, run_dir, cfg["progress"] if progress is None else progress, on_evaluation)
        trial.run()
        write_csv(run_dir / METRICS, trial.metrics, metric_columns(trial.metrics) or ["step"])
        if isinstance(trial, Trial):
            save_agent(run_dir / AGENT, trial.agent, cfg, trial.env.observation_space, trial.env.action_space)
        else:
            trial.save_model()  # an outside library's agent: its own file format (sb3_model.zip), not agent.pt
        finished = {"status": "finished", "wall_time_s": round(trial.wall, 3), "steps": trial.step, "episodes": trial.episode,
                    "diverged": trial.diverged, "finished": _now()}
        _end_attempt(meta["attempts"], trial, "finished", finished["finished"])
        if getattr(trial, "success", False):  # null first_success_step: no training episode reached the goal (censored at steps)
            finished.update(first_success_step=trial.first_success_step, train_successes=trial.train_successes, success_rule=success_rule(cfg))
        finished["manifest"] = rundir.manifest_of(run_dir, _written_files(trial))  # what a reader checks the run against
        atomic_write_json(run_dir / META, {**meta, **finished})
    except BaseException as e:
        meta.update(status=_failure_status(e), error=f"{type(e).__name__}: {e}", failed_at_step=trial.step if trial else 0)
        _end_attempt(meta["attempts"], trial, meta["status"], _now())
        _write_meta_anyway(run_dir / META, meta)
        raise
    trial.checkpoint_path.unlink(missing_ok=True)  # the run is complete; its files are the record
    return run_dir


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _end_attempt(attempts: list[dict], trial, status: str, ended: str) -> None:
    """Complete this process's entry of meta.json's `attempts`: how it ended, the step it began at and the step it reached.
    A process killed without a word (SIGKILL) leaves its entry without them: unknown, and reported so."""
    attempts[-1].update(ended=ended, status=status, from_step=getattr(trial, "start_step", None), to_step=trial.step if trial is not None else None)


def _written_files(trial) -> list[str]:
    """The files of the record a finished trial wrote (not a stranger's file that happens to lie in its folder)."""
    from .outside import MODEL_FILE

    own = [AGENT, *([VISITS] if trial.visit_bounds is not None else [])] if isinstance(trial, Trial) else [MODEL_FILE]
    return [CONFIG, EVALUATIONS, METRICS, *own]


def _failure_status(e: BaseException) -> str:
    """meta.json's status for a run that ended by `e`: Ctrl-C, SIGTERM and a full disk leave it resumable (`interrupted`), a
    callback's stop is `stopped`, anything else `failed`."""
    if isinstance(e, KeyboardInterrupt) or (isinstance(e, OSError) and e.errno in DISK_FULL):
        return "interrupted"
    return "stopped" if isinstance(e, TrialStopped) else "failed"


def _write_meta_anyway(path: Path, meta: dict) -> None:
    """meta.json, atomically if the disk allows; on a full disk in place (the old file's blocks are freed as it is truncated, so
    a file of about its size fits). If even that fails it keeps `running` with this process's pid, which readers take for
    `interrupted` once the process has ended (`harness.rundir.effective_status`)."""
    try:
        atomic_write_json(path, meta)
        return
    except OSError as e:
        if e.errno not in DISK_FULL:
            raise
    with contextlib.suppress(OSError):
        with open(path, "w") as f:
            f.write(json_text(meta))


def _check_logger(logger: str) -> None:
    """`logger` of a config that did not come through harness.config (a plain mapping): the same rule, before any file."""
    if logger not in LOGGERS:
        raise ConfigError(f"logger={logger!r}: allowed is {' or '.join(LOGGERS)}")
    if logger == "tensorboard":
        import importlib.util

        if importlib.util.find_spec("tensorboard") is None:
            from .tblog import INSTALL_HINT

            raise ConfigError(f"logger=tensorboard: the tensorboard package is not installed; {INSTALL_HINT}, or logger=none")


# Names callers found here before harness.rundir owned them; new code imports them from harness.rundir.
_comparable = comparable_config
read_meta, read_config, finished_files_problem = rundir.read_meta, rundir.read_config, rundir.finished_files_problem
