"""`logger=tensorboard`: the run's scalars as TensorBoard events in `<run_dir>/tb/`, beside the CSVs (the CSVs stay the record).

Every row of `metrics.csv` and every evaluation is written at its env step, under Stable-Baselines3's names, so that a
TensorBoard of our runs and of SB3 runs line up:

    metrics.csv                      TensorBoard tag
    episode_return                   rollout/episode_return (the last finished episode's return)
    (episode returns so far)         rollout/ep_rew_mean    (mean return of the last 100 finished episodes, as SB3's)
    reward_abs_max                   rollout/reward_abs_max
    critic_loss, actor_loss, q_mean,
    any other training metric        train/<name>           (train/penalty, train/head, train/head_spread, train/confidence_k, ...)
    episodes                         time/episodes
    time_s                           time/time_elapsed
    step / time_s                    time/fps               (over the whole run, resumed parts included)
    evaluations.csv
    mean_return, std_return          eval/mean_reward, eval/std_reward
    success_rate (success envs)      eval/success_rate

A value that is not finite (`episode_return` before the first episode ends) is left out, as SB3 leaves out what it
does not have yet.

Resume: a run resumed from its checkpoint at step S opens its writer with `purge_step=S`, so TensorBoard drops every
event at a step >= S from the interrupted process (whatever it wrote after the checkpoint), and the resumed run
rewrites the rows at step S it restored from the checkpoint; the evaluation at S follows the checkpoint, so the
resumed run computes and writes it again. A run that (re)starts from step 0 purges everything before it. Each
step therefore holds one point per tag. Events are flushed at every checkpoint and closed at the end.
"""

from __future__ import annotations

import math
from pathlib import Path

from algorithms.config import ConfigError

from .rundir import TB

INSTALL_HINT = "pip install -e '.[tensorboard]'"
EP_REW_WINDOW = 100  # SB3's stats_window_size
METRIC_TAGS = {"episode_return": "rollout/episode_return", "reward_abs_max": "rollout/reward_abs_max",
               "episodes": "time/episodes", "time_s": "time/time_elapsed"}
EVAL_TAGS = {"mean_return": "eval/mean_reward", "std_return": "eval/std_reward", "success_rate": "eval/success_rate"}


def metric_tag(key: str) -> str:
    """TensorBoard tag of a metrics.csv column (`step` has none: it is the x axis)."""
    return METRIC_TAGS.get(key, f"train/{key}")


def ep_rew_mean(episode_returns: list[float], episodes: int) -> float:
    """SB3's `rollout/ep_rew_mean` when `episodes` episodes had finished: the mean of their last 100 returns (NaN if none)."""
    window = episode_returns[:episodes][-EP_REW_WINDOW:]
    return math.fsum(window) / len(window) if window else float("nan")


class TensorBoardLog:
    """A SummaryWriter on `<run_dir>/tb/`; `purge_step` = the step the run (re)starts from."""

    def __init__(self, run_dir: Path, purge_step: int):
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as e:
            raise ConfigError(f"logger=tensorboard: needs the tensorboard package ({e}); {INSTALL_HINT}, or logger=none") from None
        self.dir = Path(run_dir) / TB
        self.writer = SummaryWriter(str(self.dir), purge_step=int(purge_step), flush_secs=30)

    def _scalar(self, tag: str, value, step: int) -> None:
        value = float(value)
        if math.isfinite(value):
            self.writer.add_scalar(tag, value, int(step))

    def metrics(self, row: dict, episode_returns: list[float]) -> None:
        """One metrics.csv row (and SB3's ep_rew_mean and fps, from the episodes finished when it was taken)."""
        step = int(row["step"])
        for key, value in row.items():
            if key != "step":
                self._scalar(metric_tag(key), value, step)
        self._scalar("rollout/ep_rew_mean", ep_rew_mean(episode_returns, int(row.get("episodes", len(episode_returns)))), step)
        if row.get("time_s", 0) > 0:
            self._scalar("time/fps", step / float(row["time_s"]), step)

    def evaluation(self, row: dict) -> None:
        for key, tag in EVAL_TAGS.items():
            if key in row:
                self._scalar(tag, row[key], int(row["step"]))

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()
