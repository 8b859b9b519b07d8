"""An outside reference for our TD3: Stable-Baselines3's TD3 trained and evaluated in this harness's protocol.

What it is for: a learning curve from an independent, widely used implementation beside our TD3's, at the same
steps, seeds and evaluation episodes, so that a report can show that our TD3 learns as a standard TD3 does (and
that a gap between Multi-TD3 and TD3 is not a weakness of our TD3). It is not a reimplementation of ours: SB3
runs its own env loop (`learn`), networks, replay buffer and generators.

What is the same as our TD3 (`algorithms/td3.py`, `conf/algo/td3.yaml`, set B): every hyperparameter
(`conf/algo/sb3_td3.yaml`: widths and ReLU, gamma, tau, batch, buffer, policy delay, target smoothing noise and
clip, Gaussian exploration noise, coupled L2 as Adam weight decay 2 x l2, actor and critic learning rates);
`start_steps` uniform random actions, then one update per env step from step `start_steps + 1`; no bootstrap cut
at time-limit truncations; twin critics on concatenated (s, a); the delayed actor step through Q1 and both target
updates after it. `tests/test_sb3.py` trains both side by side on the same minibatches from the same weights and
checks that every parameter agrees to float32 rounding.

How it differs (details in `conf/algo/sb3_td3.yaml`):
  - SB3 learns in actions rescaled to [-1, 1] (actor output, replay actions, critic input, noise, clipping);
    `predict` maps back to [low, high]. Ours works in env units. Same function on a box, up to that map.
  - One learning rate in SB3, reset on every train step from its schedule: `SplitLRTD3` sets the critic's.
  - Initialisation, target noise and minibatch indices come from torch's global generator and SB3's buffer
    (seeded by `set_random_seed(seed)`), exploration noise from its own NumPy generator (`SeededNormalNoise`),
    warm-up actions from the action space's generator: the same distributions as ours, other draws. Runs are
    deterministic for a given seed and thread count, not bitwise equal to our TD3's.
  - torch's (non-fused) Adam where ours uses the fused kernel: the same update up to rounding.
  - No checkpoints and no `agent.pt`: SB3 cannot resume bit-identically, so an interrupted run restarts from
    step 0 (`checkpoint.pt` is never written; `checkpoint_every` is ignored). A finished run leaves SB3's own
    `sb3_model.zip` (`SB3Trial.save_model`; policy and optimisers, no replay buffer).
  - No `q_mean` in the metrics (SB3 does not log it), hence no divergence flag (`diverged` stays None).
  - fp32 only (`precision=bf16` is refused).

Training resets: SB3's vector env resets itself at every episode end; `SeededResets` replaces the seed of each
reset with our `episode_seed(seed, episode, TRAIN_STREAM)`, so episode k starts in the same state as episode k of our
trials with that seed. Evaluation is exactly ours: `harness.trials.evaluation_row` over `harness.episodes`'s
episodes, greedy actions from `predict(deterministic=True)`, at step 0, every `eval_every` steps and at the last step. To evaluate at exact
steps SB3's `learn` is called in chunks that end at every evaluation and `log_every` step
(`reset_num_timesteps=False`: one uninterrupted SB3 run, the same updates as one `learn(total_steps)` call).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from algorithms.config import ConfigError

from .envs import make_env
from .episodes import TRAIN_STREAM, episode_seed
from .io import atomic_write_text
from .outside_config import MODEL_FILE, OUTSIDE_ALGOS, SCHEMAS, SB3TD3Config, check_config, typed_config  # noqa: F401 (re-exported)
from .rundir import CHECKPOINT, PROGRESS, SB3_MODEL
from .trials import TrialFailed, evaluation_row, progress_bar, record_evaluation, resolve_device, torch_settings

# SB3 logger keys -> our metric names
LOGGED_METRICS = {"train/critic_loss": "critic_loss", "train/actor_loss": "actor_loss"}


# --- SB3 pieces ------------------------------------------------------------------------------------------
def _sb3():
    try:
        import stable_baselines3
    except ImportError:
        raise ConfigError("algo=sb3_td3: stable-baselines3 is not installed (pip install -e '.[bench]')") from None
    return stable_baselines3


def _classes():
    """SplitLRTD3 and SeededNormalNoise, defined on first use so that this module imports without SB3."""
    global SplitLRTD3, SeededNormalNoise, LatestLogger
    if "SplitLRTD3" in globals():
        return
    _sb3()
    from stable_baselines3 import TD3
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.utils import update_learning_rate

    class SplitLRTD3(TD3):
        """SB3's TD3 with its own critic learning rate (the only change).

        SB3 has one `learning_rate` and `train` resets both optimisers to it from the schedule at every call
        (`_update_learning_rate`); after that the critic's Adam is set to `critic_learning_rate`. None: the
        same rate as the actor (SB3's behaviour).
        """

        def __init__(self, *args, critic_learning_rate: float | None = None, **kwargs):
            self.critic_learning_rate = critic_learning_rate
            super().__init__(*args, **kwargs)
            if kwargs.get("_init_setup_model", True) and critic_learning_rate is not None:
                update_learning_rate(self.critic.optimizer, critic_learning_rate)

        def _update_learning_rate(self, optimizers) -> None:
            super()._update_learning_rate(optimizers)
            if self.critic_learning_rate is not None:
                update_learning_rate(self.critic.optimizer, self.critic_learning_rate)
                self.logger.record("train/critic_learning_rate", self.critic_learning_rate)

    class SeededNormalNoise(NormalActionNoise):
        """SB3's Gaussian action noise from its own generator instead of NumPy's global one, so that nothing
        else in the process (an env, an evaluation) can shift the exploration noise of a run."""

        def __init__(self, mean: np.ndarray, sigma: np.ndarray, seed: int):
            super().__init__(mean, sigma)
            self.rng = np.random.default_rng(seed)

        def __call__(self) -> np.ndarray:
            return self.rng.normal(self._mu, self._sigma).astype(self._dtype)

    class LatestLogger(Logger):
        """An SB3 logger with no outputs that keeps the latest value of every key (`latest`), dumps or not."""

        def __init__(self):
            super().__init__(folder=None, output_formats=[])
            self.latest: dict[str, Any] = {}

        def record(self, key, value, exclude=None) -> None:
            super().record(key, value, exclude)
            self.latest[key] = value

    SplitLRTD3.__module__ = SeededNormalNoise.__module__ = LatestLogger.__module__ = __name__
    SplitLRTD3.__qualname__, SeededNormalNoise.__qualname__, LatestLogger.__qualname__ = "SplitLRTD3", "SeededNormalNoise", "LatestLogger"


def __getattr__(name: str):  # `harness.outside.SplitLRTD3` etc. (pickling, tests) without importing SB3 at import time
    if name in ("SplitLRTD3", "SeededNormalNoise", "LatestLogger"):
        _classes()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def build_model(algo: Mapping[str, Any] | SB3TD3Config, env, seed: int, learning_starts: int, device: str = "cpu"):
    """SB3's TD3 (`SplitLRTD3`) with the settings of an `sb3_td3` algo group (see `conf/algo/sb3_td3.yaml`).

    Seeds SB3 first (`set_random_seed(seed)`: Python, NumPy and torch global generators) and passes the model
    seed (which seeds them again, the action space and the env). Its logger is a `LatestLogger`.
    """
    _classes()
    from stable_baselines3.common.utils import set_random_seed

    cfg = algo if isinstance(algo, SB3TD3Config) else typed_config(algo)
    set_random_seed(int(seed))
    n_act = env.action_space.shape[0]
    noise = SeededNormalNoise(np.zeros(n_act), np.full(n_act, cfg.expl_noise), int(seed)) if cfg.expl_noise > 0 else None
    model = SplitLRTD3(
        "MlpPolicy", env,
        learning_rate=cfg.actor_lr, critic_learning_rate=cfg.critic_lr,
        buffer_size=cfg.buffer_size, learning_starts=int(learning_starts), batch_size=cfg.batch_size,
        tau=cfg.tau, gamma=cfg.gamma, train_freq=(cfg.train_freq, "step"), gradient_steps=cfg.gradient_steps,
        action_noise=noise, policy_delay=cfg.policy_delay,
        target_policy_noise=cfg.target_noise, target_noise_clip=cfg.target_noise_clip,
        policy_kwargs={"net_arch": list(cfg.hidden), "activation_fn": torch.nn.ReLU,
                       "optimizer_kwargs": {"weight_decay": 2.0 * cfg.l2}},  # coupled L2: grad of l2 ||w||^2 = 2 l2 w
        seed=int(seed), device=device, verbose=0)
    model.set_logger(LatestLogger())
    return model


class SeededResets(gym.Wrapper):
    """Resets episode k with `episode_seed(seed, k, stream=0)` (as our trials do) whatever seed the caller passes
    (SB3's vector env passes its own once, then none); counts finished episodes and their returns."""

    def __init__(self, env: gym.Env, seed: int):
        super().__init__(env)
        self.trial_seed, self.resets, self.episodes = int(seed), 0, 0
        self.episode_returns: list[float] = []
        self.reward_abs_max, self._return = 0.0, 0.0

    def reset(self, *, seed=None, options=None):
        episode_start = episode_seed(self.trial_seed, self.resets, TRAIN_STREAM)
        self.resets += 1
        self._return = 0.0
        return self.env.reset(seed=episode_start, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._return += float(reward)
        self.reward_abs_max = max(self.reward_abs_max, abs(float(reward)))
        if terminated or truncated:
            self.episodes += 1
            self.episode_returns.append(self._return)
        return obs, reward, terminated, truncated, info


class GreedyPolicy:
    """What an evaluation episode needs of an agent (`harness.episodes.Policy`): `act(obs, explore=False)`, here SB3's
    deterministic `predict`."""

    def __init__(self, model):
        self.model = model

    def act(self, obs: np.ndarray, explore: bool = False) -> np.ndarray:
        if explore:
            raise ValueError("GreedyPolicy acts greedily only (SB3 explores inside learn)")
        action, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=np.float32)


def _next_multiple(step: int, every: int) -> int:
    return (step // every + 1) * every


class SB3Trial:
    """A trial (`harness.trials.TrialLike`) of an outside reference: `run()` trains to `total_steps` with SB3.

    No resume: SB3 cannot continue a run bit-identically, so an interrupted run restarts from step 0 when it is
    run again (its CSVs are rewritten from the start). `checkpoint.pt` is never written; `checkpoint_path` names
    it only so that callers can unlink it as they do for `Trial`.
    """

    def __init__(self, cfg: Mapping, run_dir: Path, progress: bool, on_evaluation=None):
        self.cfg, self.run_dir, self.progress = cfg, Path(run_dir), progress
        self.on_evaluation = on_evaluation  # (step, evaluations so far) -> True to stop
        self.env_id, self.seed = cfg["env"]["id"], int(cfg["seed"])
        self.algo = typed_config(cfg["algo"])
        if cfg.get("precision", "fp32") != "fp32":
            raise ConfigError(f"precision={cfg['precision']!r}: algo={cfg['algo']['name']} runs in fp32 only; allowed is fp32")
        if cfg.get("logger", "none") != "none":
            print(f"warning: {run_dir}: logger={cfg['logger']} is not written for algo={cfg['algo']['name']} (an outside library's "
                  "loop); its CSVs are the record", file=sys.stderr, flush=True)
        self.device = resolve_device(cfg["device"])
        torch_settings(int(cfg["threads"]))
        self.env, self._closed = SeededResets(make_env(self.env_id), self.seed), False
        try:
            self.model = build_model(self.algo, self.env, self.seed, int(cfg["start_steps"]), self.device)
        except BaseException:  # the env is closed on every exit path (a PyBullet env holds a physics client until then)
            self.close()
            raise
        self.step, self.episode, self.wall = 0, 0, 0.0
        self.start_step = 0  # no resume: every attempt trains from step 0
        self.evaluations: list[dict] = []
        self.metrics: list[dict] = []
        self.diverged: dict | None = None  # SB3 logs no q_mean: the divergence rule cannot fire

    def close(self) -> None:
        """Close the env now (idempotent), as `harness.train.Trial.close` does."""
        if not self._closed:
            self._closed = True
            self.env.close()  # the wrapper stays: episode_returns and the counters are read after the run

    def __enter__(self) -> SB3Trial:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / CHECKPOINT

    @property
    def episode_returns(self) -> list[float]:
        return self.env.episode_returns

    def run(self) -> None:
        cfg = self.cfg
        total, eval_every, log_every = int(cfg["total_steps"]), int(cfg["eval_every"]), int(cfg["log_every"])
        bar = progress_bar(total, 0, f"{cfg['algo']['name']} {cfg['env']['name']} s{self.seed}", self.progress)
        t0 = time.perf_counter()
        self.record_evaluation(bar)  # step 0
        while self.step < total:
            target = min(total, _next_multiple(self.step, eval_every), _next_multiple(self.step, log_every))
            self.model.learn(target - self.step, reset_num_timesteps=False, log_interval=None, progress_bar=False)
            if self.model.num_timesteps != target:
                raise RuntimeError(f"SB3 stopped at step {self.model.num_timesteps}, not {target}")
            bar.update(target - self.step)
            self.step, self.episode = target, self.env.episodes
            if self.step % log_every == 0:
                self.record_metrics(time.perf_counter() - t0)
                atomic_write_text(self.run_dir / PROGRESS, f"{self.step}\n")  # read by the runner's progress bar
            if self.step % eval_every == 0 or self.step == total:
                self.record_evaluation(bar)
        self.wall = time.perf_counter() - t0
        bar.close()
        self.close()

    def record_evaluation(self, bar) -> None:
        self.evaluations.append(evaluation_row(GreedyPolicy(self.model), self.cfg, self.step, rule=None))
        record_evaluation(self.run_dir, self.evaluations, self.metrics, False, self.on_evaluation, bar)

    def record_metrics(self, elapsed: float) -> None:
        returns = self.env.episode_returns
        row = {"step": self.step, "episodes": self.episode, "time_s": round(elapsed, 3),
               "episode_return": returns[-1] if returns else float("nan")}
        latest = self.model.logger.latest
        for sb3_key, key in LOGGED_METRICS.items():
            if sb3_key in latest:
                row[key] = float(latest[sb3_key])
                if not math.isfinite(row[key]):
                    raise TrialFailed(f"non-finite {key} ({row[key]}) at step {self.step}")
        row["reward_abs_max"] = self.env.reward_abs_max
        self.metrics.append(row)

    def save_model(self) -> Path:
        """SB3's own file of the finished model (policy and optimisers, no replay buffer), `run_dir/sb3_model.zip`."""
        path = self.run_dir / SB3_MODEL
        self.model.save(path)
        return path

    def save_result(self) -> list[str]:
        """What the run learned, in SB3's own format (not agent.pt): the record's file beside the CSVs."""
        self.save_model()
        return [SB3_MODEL]

    def finished_fields(self) -> dict:
        return {}  # no success fields: SB3 runs its own loop, which counts no successes
