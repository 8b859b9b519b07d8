"""DBDDPG (Zheng et al., "Self-Adaptive Double Bootstrapped DDPG", IJCAI 2018), as reconstructed here (docs/method.md#dbddpg).

ASSUMPTION (the original method section is not available): K DDPG actor-critic pairs with shared first
layers, each pair trained on its bootstrap subset; a self-adaptive confidence c = softmax(-(e / mean(e)) / T)
over the critic heads, e_k an exponential moving average of head k's TD loss (this rule is ours, and scale-free); the executed
action, in training and evaluation, is argmax_k sum_j c_j Q_j(s, pi_k(s)), a K x K evaluation.
"""

from __future__ import annotations

import dataclasses

import torch

from .config import positive, spec, unit_open_closed
from .ddpg import DDPG, DDPGConfig
from .notes import RECONSTRUCTION_NOTE  # noqa: F401 (kept importable from here; the text lives torch-free in notes)


@dataclasses.dataclass(frozen=True)
class DBDDPGConfig(DDPGConfig):
    n_heads: int = positive("a whole number >= 1", "K, the number of actor-critic heads")
    mask_prob: float = unit_open_closed("p, the Bernoulli probability that a head trains on a transition")
    shared_layers: int = spec("exactly 1 (the shared state layer of actor and critic)", lambda v: v == 1, "shared hidden layers")
    confidence_rule: str = spec("relative or absolute", lambda v: v in ("relative", "absolute"),
                                "relative: c = softmax(-(e / mean(e)) / T), scale-free; absolute: c = softmax(-e / T), the "
                                "earlier rule (near one-hot or near uniform depending on the reward scale), kept so that runs "
                                "made with it stay labelled and reproducible")
    confidence_temperature: float = positive(doc="T in c = softmax(-(e / mean(e)) / T)")
    confidence_ema: float = unit_open_closed("EMA rate of the per-head TD loss e_k")


class DBDDPG(DDPG):
    name = "dbddpg"
    Config = DBDDPGConfig
    bootstrapped = True  # head k trains on the transitions whose mask bit m_k ~ Bernoulli(p) is 1
    greedy_rule = "argmax_k sum_j c_j Q_j(s, pi_k(s))"

    def __init__(self, obs_dim, act_dim, action_low, action_high, config: DBDDPGConfig, seed: int, device="cpu"):
        super().__init__(obs_dim, act_dim, action_low, action_high, config, seed, device)
        self.td_ema = torch.zeros(config.n_heads, device=self.device)  # e_k = 0: uniform confidence at start

    @staticmethod
    def actor_layout(config):
        return config.n_heads, config.shared_layers

    def confidence(self) -> torch.Tensor:
        """c = softmax(-(e / mean(e)) / T) over the critic heads `[K]`; uniform before the first update.

        Dividing by the heads' mean makes the rule scale-free: TD losses are in reward-squared units, so
        `softmax(-e / T)` would be near one-hot on an env with large rewards and near uniform on one with small
        rewards. The ratio `e_k / mean(e)` is unchanged by any reward scale, and also by the EMA's start at 0
        (the bias correction `1 / (1 - (1 - rate)^t)` is the same factor for every head and cancels)."""
        if self.cfg.confidence_rule == "absolute":
            return torch.softmax(-self.td_ema / self.cfg.confidence_temperature, dim=0)
        scale = self.td_ema.mean()
        if not scale > 0:
            return torch.full_like(self.td_ema, 1.0 / self.cfg.n_heads)
        return torch.softmax(-(self.td_ema / scale) / self.cfg.confidence_temperature, dim=0)

    def after_update(self, td_loss):
        self.td_ema.lerp_(td_loss, self.cfg.confidence_ema)

    def train_step(self):
        metrics = super().train_step()
        c = self.confidence()
        metrics.update({f"confidence_{k}": c[k] for k in range(self.cfg.n_heads)})
        return metrics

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
