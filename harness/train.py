"""One trial: a pure function of (config, seed) that leaves a self-describing run directory (its files: `harness.rundir`).

A trial writes config.yaml; evaluations.csv (step, mean_return, std_return from step 0, one row per evaluation; for an
env whose config says `env.success` (`harness.success`), also success_rate: the fraction of the evaluation's episodes
that succeeded); metrics.csv (losses, Q means, penalty, head, episode returns, every `log_every` steps); meta.json
(status, commit, versions, machine, pid and host, attempts, wall time, the error if any; for a success env the training
episodes' successes, and with `env.solved` the episode it solved at and whether it stopped there; once finished the
manifest and the seal); visits.npz (`harness.visits`); tb/ with `logger=tensorboard`; checkpoint.pt at
episode boundaries (agent, optimisers, replay buffer, generators, and the run it belongs to); agent.pt once finished
(`harness.agent_file`); progress (the latest step, for other processes' progress bars).

The folder is claimed first (`harness.run_claim`: checked, locked, cleared of a killed writer's temporaries). Ctrl-C,
SIGTERM and a full disk leave meta.json `interrupted` and the run resumable; a resume reads the checkpoint as
`harness.agent_file.read_checkpoint` checks it (CRCs, format, the run it belongs to).

Determinism across interruption: a checkpoint is taken only at an episode boundary, and the training env is rebuilt
right after every checkpoint, in an uninterrupted run as in a resumed one; every episode is reset with a seed derived
from (seed, episode index), so the env never carries hidden state across a checkpoint. Each evaluation replays the same
seeded episodes on a fresh env (`harness.episodes`), so evaluations are comparable along the curve.
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import sys
import time
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path

import yaml
from omegaconf import DictConfig, OmegaConf

import algorithms

from . import run_meta, rundir
from .agent_file import CHECKPOINT_FORMAT, atomic_torch_save, read_checkpoint, save_agent, tensors_for_weights_only
from .config import ConfigError, validate
from .envs import make_env
from .episodes import TRAIN_STREAM, episode_seed, evaluate, evaluate_episodes
from .io import atomic_write_text
from .outside import SB3Trial
from .outside_config import OUTSIDE_ALGOS
from .run_claim import check_run_dir, held_run, remove_leftover_temporaries, run_lock
from .run_meta import NO_ROOM
from .rundir import AGENT, CHECKPOINT, CONFIG, DIVERGENCE_FACTOR, EVAL_COLUMNS, PROGRESS, VISITS, comparable_config
from .status import FINISHED
from .success import RULES, SuccessLog, end_step, solved_rule, success_rule
from .trials import (
    SUCCESS_COLUMN,
    Terminated,
    TrialFailed,
    TrialStopped,
    evaluation_row,
    progress_bar,
    record_evaluation,
    resolve_device,
    sigterm_interrupts,
    torch_settings,
    write_metrics,
)
from .visits import visit_bounds, visit_histogram, write_visits

__all__ = [  # the trial, and names callers import from here that live in harness.episodes, .trials, .visits and .rundir
    "LOGGERS", "NO_ROOM", "SUCCESS_RULES", "TRIALS", "Trial", "default_run_dir", "run_trial", "success_rule",
    "EVAL_COLUMNS", "SUCCESS_COLUMN", "Terminated", "TrialFailed", "TrialStopped", "episode_seed", "evaluate", "evaluate_episodes",
    "resolve_device", "sigterm_interrupts", "visit_histogram",
]

SUCCESS_RULES = tuple(RULES)  # env.success (harness.success): terminated, is_success
LOGGERS = ("none", "tensorboard")
TRIALS = dict.fromkeys(OUTSIDE_ALGOS, SB3Trial)  # algo name -> its trial, where it is not ours (`Trial`)


def default_run_dir(cfg: Mapping) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{cfg['env']['name']}__{cfg['algo']['name']}__{cfg['seed']}__{stamp}"


class Trial:
    """The env loop of one run; `run()` trains to `total_steps`, resuming from a checkpoint if one exists."""

    def __init__(self, cfg: Mapping, run_dir: Path, progress: bool, on_evaluation=None):
        self.cfg, self.run_dir, self.progress = cfg, Path(run_dir), progress
        self.on_evaluation = on_evaluation  # (step, evaluations so far) -> True to stop
        self.env_id, self.seed = cfg["env"]["id"], int(cfg["seed"])
        self.device = resolve_device(cfg["device"])
        torch_settings(int(cfg["threads"]))
        self._open_env = None  # the env until `close` (harness.envs: a PyBullet env holds a physics client till then)
        self.new_env()
        try:
            self.agent = algorithms.make(cfg["algo"]["name"], self.env.observation_space, self.env.action_space,
                                         cfg["algo"], self.seed, self.device, cfg["precision"])
        except BaseException:
            self.close()
            raise
        self.step, self.episode, self.wall = 0, 0, 0.0
        self.start_step: int | None = None  # where this process began (meta.json's attempts), once `run` has resumed
        self.evaluations: list[dict] = []
        self.metrics: list[dict] = []
        self.episode_returns: list[float] = []
        self.last_checkpoint = 0
        self.reward_abs_max = 0.0
        self.diverged: dict | None = None  # {step, q_mean, bound} the first time rundir.DIVERGENCE_RULE fires
        self.success = success_rule(cfg)  # env.success (harness.success): success_rate, and the training episodes' successes
        self.successes = SuccessLog(self.success, solved_rule(cfg), warmup_steps=int(cfg["start_steps"])) if self.success else None
        self.stopped_solved: int | None = None  # the step a solved run stopped at (env.solved.stop_after_greedy_successes)
        self.visit_bounds = visit_bounds(self.env.observation_space)
        self.logger = cfg.get("logger", "none")
        self.tb = None  # harness.tblog.TensorBoardLog while run() runs, with logger=tensorboard

    # --- the env ----------------------------------------------------------------------------------
    def new_env(self) -> None:
        """Close the env (if open) and make a fresh one."""
        self.close()
        self.env = self._open_env = make_env(self.env_id)

    def close(self) -> None:
        """Close the env now, not when the garbage collector finds it; idempotent, and `self.env` keeps its spaces.

        A PyBullet env holds a physics client until closed, and clients are handed out lowest-free-first: a trial's env
        that outlived it (one stopped by an exception) held the low ids, and freed them at a random later time."""
        env, self._open_env = self._open_env, None
        if env is not None:
            env.close()

    def __enter__(self) -> Trial:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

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
                 **(self.successes.state() if self.successes else {"first_success_step": None, "train_successes": 0})}
        atomic_torch_save(self.checkpoint_path, state)
        self.last_checkpoint = self.step
        self.save_visits()
        if self.tb is not None:
            self.tb.flush()  # what TensorBoard holds up to this step survives a crash (a resume purges what follows)
        self.new_env()  # see the module docstring: no env state crosses a checkpoint

    def load_checkpoint(self) -> None:
        path = self.checkpoint_path
        state = read_checkpoint(path, self.identity(), self.device)  # CRCs first: torch.load checks none
        try:
            self.agent.load_state_dict(state["agent"])
        except (KeyError, RuntimeError, ValueError, TypeError) as e:
            raise ConfigError(f"{path}: does not fit this agent ({type(e).__name__}: {str(e).splitlines()[0][:100]}); "
                              f"delete it to restart this run from step 0 (rm {path})") from None
        self.step, self.episode, self.wall = state["step"], state["episode"], state["wall"]
        self.evaluations, self.metrics = state["evaluations"], state["metrics"]
        self.episode_returns = state["episode_returns"]
        self.reward_abs_max, self.diverged = state["reward_abs_max"], state["diverged"]
        if self.successes is not None:
            self.successes.load(state)
        self.last_checkpoint = self.step

    def save_visits(self) -> None:
        """`visits.npz`: the replay buffer's observations, first two dimensions, on fixed bins (`harness.visits`)."""
        if self.visit_bounds is None:
            return
        buffer = self.agent.buffer
        write_visits(self.run_dir / VISITS, buffer.observations(), self.visit_bounds, self.step, buffer.capacity)  # a read-only view, no copy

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
        self.start_step = self.step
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
            if self._evaluation_due(total, eval_every):
                self.record_evaluation(bar)
            if self.step >= total or self.stopped_solved is not None:
                break
            if obs is None:  # episode start
                obs, _ = self.env.reset(seed=episode_seed(self.seed, self.episode, TRAIN_STREAM))
                self.agent.begin_episode()
                ep_return = 0.0
            next_obs, reward, terminated, truncated, info = self._act_and_learn(obs, start_steps, last_metrics)
            ep_return += reward
            if self.step % log_every == 0:
                self.record_metrics(last_metrics, time.perf_counter() - t0)
                atomic_write_text(self.run_dir / PROGRESS, f"{self.step}\n")  # read by the runner's progress bar
            obs = None if terminated or truncated else next_obs
            if obs is None:
                self._end_episode(ep_return, terminated, info)
                if self._checkpoint_due(total, ckpt_every):
                    self.wall = time.perf_counter() - t0
                    self.save_checkpoint()
            bar.update(1)
        self.wall = time.perf_counter() - t0
        bar.close()
        self.close()
        self.save_visits()

    def _evaluation_due(self, total: int, eval_every: int) -> bool:
        """At step 0, every `eval_every` steps and at the last step; once per step (a resume has its evaluation already)."""
        due = self.step % eval_every == 0 or self.step == total
        return due and not (self.evaluations and self.evaluations[-1]["step"] == self.step)

    def _checkpoint_due(self, total: int, ckpt_every: int) -> bool:
        """At an episode's end, `ckpt_every` steps after the last checkpoint (0: never), but not at the end (the run is done)."""
        return bool(ckpt_every) and self.step - self.last_checkpoint >= ckpt_every and self.step < total

    def _act_and_learn(self, obs, start_steps: int, last_metrics: dict) -> tuple:
        """One env step (uniform random actions during the warm-up, then the agent's exploring ones), stored; then one
        update once past the warm-up. Returns (next obs, reward, terminated, truncated, info)."""
        action = self.agent.random_action() if self.step < start_steps else self.agent.act(obs, explore=True)
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        self.agent.store(obs, action, float(reward), next_obs, bool(terminated))
        self.step += 1
        self.reward_abs_max = max(self.reward_abs_max, abs(float(reward)))
        if self.step > start_steps:
            last_metrics.update(self.agent.update())
        return next_obs, float(reward), terminated, truncated, info

    def _end_episode(self, ep_return: float, terminated: bool, info: Mapping) -> None:
        self.episode += 1
        self.episode_returns.append(ep_return)
        if self.successes is not None:
            self.successes.end_episode(self.episode, self.step, terminated, info)

    def record_evaluation(self, bar) -> None:
        row = evaluation_row(self.agent, self.cfg, self.step, self.success)
        self.evaluations.append(row)
        if self.tb is not None:
            self.tb.evaluation(row)
        record_evaluation(self.run_dir, self.evaluations, self.metrics, self.success, self.on_evaluation, bar)
        if self.successes is not None and self.successes.may_stop(self.evaluations, SUCCESS_COLUMN):
            self.stopped_solved = self.step  # solved, and the greedy policy succeeded K evaluations in a row: the run is done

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

    # --- the result -------------------------------------------------------------------------------
    def save_result(self) -> list[str]:
        """agent.pt (and visits.npz, already written at the end of the loop): the record's files beside the CSVs."""
        save_agent(self.run_dir / AGENT, self.agent, self.cfg, self.env.observation_space, self.env.action_space)
        return [AGENT, *([VISITS] if self.visit_bounds is not None else [])]

    def finished_fields(self) -> dict:
        """A success env's training successes (`harness.success`: first_success_step null if none, censored at total_steps)."""
        return self.successes.finished_fields(self.stopped_solved) if self.successes is not None else {}


def run_trial(cfg: DictConfig | Mapping, progress: bool | None = None, on_evaluation=None, launched: dict | None = None) -> Path:
    """Train one trial to completion (or resume it) and return its run directory.

    `on_evaluation(step, evaluations)` is called after each evaluation; returning True stops the trial
    with `TrialStopped` (how a sweep prunes). `launched`: the launching command's `command` and `sitting` id, recorded in
    this process's attempt (`run_meta.attempt_record`).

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
    solved_rule(cfg)
    _check_logger(cfg.get("logger", "none"))
    check_run_dir(run_dir)
    held_run(cfg, run_dir)  # before the lock: a refused folder is left as it was
    with sigterm_interrupts(), run_lock(run_dir):  # one writer per run directory: a rerun waits for an orphaned worker
        try:
            return _run_trial_locked(cfg, run_dir, progress, on_evaluation, launched)
        except OSError as e:
            if e.errno not in NO_ROOM:
                raise
            where = f" writing {e.filename}" if e.filename else ""
            room = "raise the file-size limit (ulimit -f)" if e.errno == errno.EFBIG else "free some space"
            raise ConfigError(f"run_dir={str(run_dir)!r}: {os.strerror(e.errno).lower()}{where}; {room} and rerun the same "
                              "command: the run resumes from its last checkpoint") from None


def _run_trial_locked(cfg: dict, run_dir: Path, progress: bool | None, on_evaluation, launched: dict | None) -> Path:
    remove_leftover_temporaries(run_dir)
    old, meta = held_run(cfg, run_dir)
    if old is not None and _finished_and_whole(cfg, run_dir, meta):
        return run_dir
    atomic_write_text(run_dir / CONFIG, yaml.safe_dump(cfg, sort_keys=False))
    meta = run_meta.write_running(cfg, run_dir, rundir.earlier_attempts(meta, run_dir), resolve_device(cfg["device"]), launched)
    trial = None
    try:
        trial = TRIALS.get(cfg["algo"]["name"], Trial)(cfg, run_dir, cfg["progress"] if progress is None else progress, on_evaluation)
        try:
            trial.run()
        except BaseException:  # TrialStopped, Ctrl-C, SIGTERM, a failure: no env outlives its trial
            with contextlib.suppress(Exception):
                close_trial(trial)  # the trial's own error is the one to report
            raise
        close_trial(trial)
        _finish(trial, run_dir, meta)
    except BaseException as e:
        run_meta.write_ended(run_dir, meta, trial, e)
        raise
    trial.checkpoint_path.unlink(missing_ok=True)  # the run is complete; its files are the record
    return run_dir


def close_trial(trial) -> None:
    """Close a trial's env: `trial.close()` where it has one (`Trial`), else its `env` (an outside trial's)."""
    close = getattr(trial, "close", None)
    if callable(close):
        close()
    elif getattr(trial, "env", None) is not None:
        trial.env.close()


def _finished_and_whole(cfg: dict, run_dir: Path, meta: dict | None) -> bool:
    """Whether the run is finished with its files whole and as it wrote them (then it is left as it is); a run that says
    finished but is not is said so, naming every file that is not, and trained again from step 0."""
    if not meta or meta.get("status") != FINISHED:
        return False
    problems = rundir.verify_manifest(run_dir, meta) or [rundir.finished_files_problem(run_dir, end_step(cfg, meta, int(cfg["total_steps"])))]
    if problems == [None]:
        return True
    print(f"warning: {run_dir} says finished but {'; '.join(problems)}: training it again from step 0", file=sys.stderr, flush=True)
    return False


def _finish(trial, run_dir: Path, meta: dict) -> None:
    """The finished record: metrics.csv, what the run learned, then meta.json finished and sealed (`harness.run_meta`)."""
    write_metrics(run_dir, trial.metrics)
    own = trial.save_result()
    run_meta.write_finished(run_dir, meta, trial, own)


def _check_logger(logger: str) -> None:
    """`logger` of a config that did not come through harness.config (a plain mapping): the same rule, before any file."""
    if logger not in LOGGERS:
        raise ConfigError(f"logger={logger!r}: allowed is {' or '.join(LOGGERS)}")
    if logger == "tensorboard":
        import importlib.util

        if importlib.util.find_spec("tensorboard") is None:
            from .tblog import INSTALL_HINT

            raise ConfigError(f"logger=tensorboard: the tensorboard package is not installed; {INSTALL_HINT}, or logger=none")


_comparable = comparable_config  # the name an older caller imports
