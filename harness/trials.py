"""What every trial shares, ours (`harness.train.Trial`) and an outside library's (`harness.outside.SB3Trial`).

`TrialLike` is what `harness.train.run_trial` asks of either: train, then save what the run learned and say which
files that wrote. Around it: how a trial ends early (`TrialFailed`, `TrialStopped`, SIGTERM as `Terminated`), its
device and torch settings, its progress bar, and how it records an evaluation in evaluations.csv and metrics.csv.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import signal
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import numpy as np

from .config import check_device
from .episodes import run_episodes
from .io import atomic_write_text
from .rundir import EVAL_COLUMNS, EVALUATIONS, METRICS
from .success import succeeded

SUCCESS_COLUMN = "success_rate"  # evaluations.csv, only for envs whose config says env.success (harness.success)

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


class TrialLike(Protocol):
    """A trial as `harness.train.run_trial` drives it; `run()` trains to `total_steps` (resuming where it can)."""

    step: int  # steps trained so far
    episode: int  # training episodes finished
    wall: float  # seconds of training, over every attempt that the state carries
    start_step: int | None  # where this process began (None until `run` knows)
    diverged: dict | None  # the divergence flag, None if it never fired
    metrics: list[dict]
    checkpoint_path: Path  # removed once the run has finished

    def run(self) -> None: ...

    def save_result(self) -> list[str]:
        """Write what the run learned; the names of the record's files this wrote (beside the CSVs and config.yaml)."""

    def finished_fields(self) -> dict:
        """What meta.json says of a finished run beyond the common fields (a success env's first success, say)."""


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


def resolve_device(device: str) -> str:
    """`auto` -> cuda if there is a GPU, else cpu; any other name is checked by `harness.config.check_device` (a CUDA
    device that is not here, no GPU or an index past the last, is refused)."""
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    check_device(device)
    return device


def torch_settings(threads: int) -> None:
    """The process's torch settings for training and evaluating: `threads` intra-op threads, denormals flushed to zero
    (FLUSH_DENORMAL_NOTE)."""
    import torch

    torch.set_num_threads(int(threads))
    torch.set_flush_denormal(True)


# tqdm's default lock adds a multiprocessing lock: a named semaphore in a trial worker (a spawned or loky process), which a
# worker ended without its finalizers (SIGKILL by its pool, os._exit when its launcher died) leaves to the resource
# tracker, which then warns of a leaked semaphore. A trial's bar is drawn by its own process only: a thread lock will do.
_BAR_LOCK = threading.RLock()


def progress_bar(total: int, initial: int, desc: str, enabled: bool):
    from tqdm.auto import tqdm

    tqdm.set_lock(_BAR_LOCK)
    return tqdm(total=total, initial=initial, desc=desc, unit="step", disable=not enabled, dynamic_ncols=True,
                smoothing=0.05, mininterval=0.5)


# --- the run's tables -------------------------------------------------------------------------------------------------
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


def write_metrics(run_dir: Path, metrics: list[dict]) -> None:
    write_csv(Path(run_dir) / METRICS, metrics, metric_columns(metrics) or ["step"])


def evaluation_row(policy, cfg: dict, step: int, rule: str | None) -> dict:
    """The row of evaluations.csv at `step`: the mean and std of the greedy return over the run's evaluation episodes
    (`harness.episodes`), and for a success env (`rule`: its env.success, `harness.success`) the fraction that succeeded.
    A non-finite mean fails the trial."""
    played = run_episodes(policy, cfg["env"]["id"], int(cfg["seed"]), int(cfg["eval_episodes"]))
    returns = [e.ret for e in played]
    mean, std = float(np.mean(returns)), float(np.std(returns))
    if not math.isfinite(mean):
        raise TrialFailed(f"non-finite evaluation return at step {step}")
    row = {"step": step, "mean_return": mean, "std_return": std}
    if rule:
        row[SUCCESS_COLUMN] = float(np.mean([succeeded(rule, e.terminated, e.info) for e in played]))
    return row


def record_evaluation(run_dir: Path, evaluations: list[dict], metrics: list[dict], success: bool,
                      on_evaluation: Callable | None, bar) -> None:
    """Write the evaluations so far (the last one just appended) and the metrics, show the last return on `bar`, then ask
    `on_evaluation(step, evaluations)` whether to stop (`TrialStopped`)."""
    write_csv(Path(run_dir) / EVALUATIONS, evaluations, [*EVAL_COLUMNS, *([SUCCESS_COLUMN] if success else [])])
    write_metrics(run_dir, metrics)
    last = evaluations[-1]
    bar.set_postfix(eval=f"{last['mean_return']:.1f}", refresh=False)
    if on_evaluation is not None and on_evaluation(last["step"], list(evaluations)):
        raise TrialStopped(f"stopped by the evaluation callback at step {last['step']}")
