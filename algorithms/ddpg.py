"""DDPG (Lillicrap et al., 2016), written over K heads so that DBDDPG is this file plus its selection rule.

With one head and full masks every masked mean below is a plain minibatch mean: that is DDPG.
"""

from __future__ import annotations

import copy
import dataclasses

import torch

from .base import Agent, CommonConfig, adam, masked_mean
from .nets import LateActionCritic, MultiHeadActor, polyak_update


@dataclasses.dataclass(frozen=True)
class DDPGConfig(CommonConfig):
    pass


class DDPG(Agent):
    name = "ddpg"
    Config = DDPGConfig

    def __init__(self, obs_dim, act_dim, action_low, action_high, config, seed: int, device="cpu"):
        super().__init__(obs_dim, act_dim, action_low, action_high, config, seed, device)
        g, (n_heads, shared_layers) = self.init_gen, self.actor_layout(config)
        self.actor = MultiHeadActor(obs_dim, act_dim, config.hidden, n_heads, shared_layers,
                                    self.action_low.cpu(), self.action_high.cpu(), g).to(self.device)
        self.critic = LateActionCritic(obs_dim, act_dim, config.hidden, n_heads, g).to(self.device)
        self.actor_target, self.critic_target = copy.deepcopy(self.actor), copy.deepcopy(self.critic)
        self.actor_opt = adam(self.actor.parameters(), config.actor_lr, config.l2)
        self.critic_opt = adam(self.critic.parameters(), config.critic_lr, config.l2)

    @staticmethod
    def actor_layout(config) -> tuple[int, int]:
        return 1, 0

    @classmethod
    def critic_members(cls, config) -> int:
        """One critic per actor head (DDPG: one)."""
        return cls.actor_layout(config)[0]

    def networks(self):
        return {"actor": self.actor, "critic": self.critic, "actor_target": self.actor_target, "critic_target": self.critic_target}

    def optimizers(self):
        return {"actor": self.actor_opt, "critic": self.critic_opt}

    def greedy_action(self, obs):
        return self.actor.act_one(obs)[0]

    def compute_target(self, batch) -> torch.Tensor:
        """Per head k: y_k = r + gamma (1 - terminated) Q'_k(s', pi'_k(s')). Returns `[K, B]`."""
        with torch.no_grad():
            next_q = self.critic_target(batch.next_obs, self.actor_target(batch.next_obs), paired=True)  # [K, B]
            return batch.reward + self.cfg.gamma * (1.0 - batch.terminated) * next_q

    def train_step(self):
        self.updates += 1
        batch = self.buffer.sample(self.cfg.batch_size, self.sample_gen)
        y = self.compute_target(batch)
        q = self.critic(batch.obs, batch.action)  # [K, B]: every head on the stored action
        td_loss = masked_mean((q - y).pow(2), batch.mask)  # [K], head k on its own subset
        self.step_on(td_loss.sum(), self.critic_opt)

        q_pi = self.critic(batch.obs, self.actor(batch.obs), paired=True)  # [K, B]: actor k through critic k
        actor_loss = -masked_mean(q_pi, batch.mask).sum()
        self.step_on(actor_loss, self.actor_opt)
        polyak_update(self.actor_target, self.actor, self.cfg.tau)
        polyak_update(self.critic_target, self.critic, self.cfg.tau)
        self.after_update(td_loss.detach())
        return {"critic_loss": td_loss.detach().sum(), "q_mean": q.detach().mean(), "actor_loss": actor_loss.detach()}

    def after_update(self, td_loss: torch.Tensor) -> None:
        """Hook for per-head statistics (DBDDPG's confidence)."""
