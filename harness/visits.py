"""`visits.npz`: where a run's training data lies, as a 2D histogram of the replay buffer's observations.

Over their first two dimensions, on fixed bins over the observation space's bounds, so that histograms of runs and of
steps compare bin for bin: only for envs whose first two dimensions are bounded (MountainCar's position and velocity).
Written at each checkpoint and at the end of a run (`harness.train.Trial.save_visits`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .io import atomic_write

VISIT_BINS = 50  # per axis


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


def write_visits(path: Path, obs: np.ndarray, bounds: tuple[np.ndarray, np.ndarray], step: int, capacity: int) -> None:
    """visits.npz of the observations `obs` held in a buffer of `capacity`, at training step `step` (atomically)."""
    counts, x_edges, y_edges = visit_histogram(obs, *bounds)
    arrays = {"counts": counts, "x_edges": x_edges, "y_edges": y_edges, "dims": np.array([0, 1]), "step": np.array(step),
              "transitions": np.array(len(obs)), "capacity": np.array(capacity)}

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:  # a file object: np.savez would append .npz to the temporary's name
            np.savez_compressed(f, **arrays)

    atomic_write(Path(path), write)
