"""DBDDPG (Zheng et al., "Self-Adaptive Double Bootstrapped DDPG", IJCAI 2018), as reconstructed in SPEC sec. 1.

ASSUMPTION (the original method section is not available): K DDPG actor-critic pairs with shared first
layers, each pair trained on its bootstrap subset; a self-adaptive confidence c = softmax(-e / T) over
the critic heads, e_k an exponential moving average of head k's TD loss (this rule is ours); the executed
action, in training and evaluation, is argmax_k sum_j c_j Q_j(s, pi_k(s)), a K x K evaluation.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from .config import positive, spec, unit_open_closed
from .ddpg import DDPG, DDPGConfig

RECONSTRUCTION_NOTE = (
    "DBDDPG is a reconstruction (SPEC sec. 1): the original method section was not available. K DDPG "
    "actor-critic heads on shared first layers, each trained on its Bernoulli(p) bootstrap subset; critic "
    "confidence c = softmax(-EMA(TD loss) / T) (our rule); executed action argmax_k sum_j c_j Q_j(s, pi_k(s)) "
    "in training and evaluation (K x K critic evaluations per action)."
)


@dataclasses.dataclass(frozen=True)
class DBDDPGConfig(DDPGConfig):
    n_heads: int = positive("a whole number >= 1", "K, the number of actor-critic heads")
    mask_prob: float = unit_open_closed("p, the Bernoulli probability that a head trains on a transition")
    shared_layers: int = spec("exactly 1 (the shared state layer of actor and critic)", lambda v: v == 1, "shared hidden layers")
    confidence_temperature: float = positive(doc="T in c = softmax(-e / T)")
    confidence_ema: float = unit_open_closed("EMA rate of the per-head TD loss e_k")


class DBDDPG(DDPG):
    name = "dbddpg"
    Config = DBDDPGConfig

    def __init__(self, obs_dim, act_dim, action_low, action_high, config: DBDDPGConfig, seed: int, device="cpu"):
        self.n_masks = config.n_heads
        super().__init__(obs_dim, act_dim, action_low, action_high, config, seed, device)
        self.td_ema = torch.zeros(config.n_heads, device=self.device)  # e_k = 0: uniform confidence at start

    @staticmethod
    def actor_layout(config):
        return config.n_heads, config.shared_layers

    def bootstrap_mask(self):
        return (self.rng.random(self.cfg.n_heads) < self.cfg.mask_prob).astype(np.float32)

    def confidence(self) -> torch.Tensor:
        """c = softmax(-e / T) over the critic heads `[K]`."""
        return torch.softmax(-self.td_ema / self.cfg.confidence_temperature, dim=0)

    def after_update(self, td_loss):
        self.td_ema.lerp_(td_loss, self.cfg.confidence_ema)

    def select(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """argmax_k sum_j c_j Q_j(s, pi_k(s)) for `obs [B, S]`: one K x K critic call. Returns (k, action)."""
        proposals = self.actor(obs)  # [K, B, A]
        q = self.critic(obs, proposals)  # [K critic heads, K proposals, B]
        score = torch.einsum("j,jkb->kb", self.confidence(), q)  # [K, B]
        best = score.argmax(0)  # [B]
        return best, proposals[best, torch.arange(obs.shape[0], device=obs.device)]

    def greedy_action(self, obs):
        return self.select(obs[None])[1][0]

    def extra_state(self):
        return {**super().extra_state(), "td_ema": self.td_ema.clone()}

    def load_extra_state(self, state):
        super().load_extra_state(state)
        self.td_ema.copy_(state["td_ema"])
