"""Preallocated ring replay buffer (Fujimoto's layout) with per-transition bootstrap masks."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    obs: torch.Tensor  # [B, S]
    action: torch.Tensor  # [B, A]
    reward: torch.Tensor  # [B]
    next_obs: torch.Tensor  # [B, S]
    terminated: torch.Tensor  # [B], 1.0 only for true terminations (never for time-limit truncations)
    mask: torch.Tensor  # [B, N] bootstrap mask, float 0/1


class ReplayBuffer:
    """Stores `terminated` (not `done`): a truncated transition keeps its bootstrap term.

    Storage is numpy (cheap single-row writes from the env loop); `sample` indexes zero-copy torch views
    and moves the batch to `device` (from pinned memory when that is a GPU).
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, n_masks: int, device: torch.device):
        self.capacity, self.device, self.ptr, self.size = int(capacity), torch.device(device), 0, 0
        self._arrays = {
            "obs": np.zeros((self.capacity, obs_dim), np.float32),
            "action": np.zeros((self.capacity, act_dim), np.float32),
            "reward": np.zeros((self.capacity,), np.float32),
            "next_obs": np.zeros((self.capacity, obs_dim), np.float32),
            "terminated": np.zeros((self.capacity,), np.float32),
            "mask": np.zeros((self.capacity, n_masks), np.float32),
        }
        pin = self.device.type == "cuda"
        self._views = {k: (torch.from_numpy(v).pin_memory() if pin else torch.from_numpy(v)) for k, v in self._arrays.items()}
        if pin:  # pinned copies own their memory: write through them
            self._arrays = {k: v.numpy() for k, v in self._views.items()}

    def add(self, obs, action, reward: float, next_obs, terminated: bool, mask) -> None:
        i, a = self.ptr, self._arrays
        a["obs"][i], a["action"][i], a["reward"][i] = obs, action, reward
        a["next_obs"][i], a["terminated"][i], a["mask"][i] = next_obs, float(terminated), mask
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator) -> Batch:
        """Uniform indices with replacement, drawn from the trial's own generator."""
        idx = torch.randint(0, self.size, (batch_size,), generator=generator)
        v, dev = self._views, self.device
        return Batch(*(v[k].index_select(0, idx).to(dev, non_blocking=True) for k in Batch._fields))

    def __len__(self) -> int:
        return self.size

    def observations(self) -> np.ndarray:
        """The stored observations `[size, S]`, a read-only view of the storage, no copy (harness.visits' histogram)."""
        view = self._arrays["obs"][: self.size]
        view.flags.writeable = False
        return view

    def state_dict(self) -> dict:
        return {"ptr": self.ptr, "size": self.size, **{k: v[: self.size].copy() for k, v in self._arrays.items()}}

    def load_state_dict(self, state: dict) -> None:
        self.ptr, self.size = int(state["ptr"]), int(state["size"])
        for k, v in self._arrays.items():
            v[: self.size] = np.asarray(state[k])  # numpy, or the tensors of a weights-only checkpoint
