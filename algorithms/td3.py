"""TD3 (Fujimoto et al., 2018): twin critics, target policy smoothing, delayed actor and target updates."""

from __future__ import annotations

import copy
import dataclasses

import torch

from .base import Agent, CommonConfig, adam
from .config import positive, spec
from .nets import EnsembleCritic, MultiHeadActor, polyak_update


@dataclasses.dataclass(frozen=True)
class TD3Config(CommonConfig):
    policy_delay: int = positive("a whole number >= 1", "critic updates per actor and target update")
    target_noise: float = spec("a number >= 0", lambda v: v >= 0, "target smoothing noise std, times max_action")
    target_noise_clip: float = spec("a number >= 0", lambda v: v >= 0, "target smoothing noise clip, times max_action")


class TD3(Agent):
    name = "td3"
    Config = TD3Config

    def __init__(self, obs_dim, act_dim, action_low, action_high, config: TD3Config, seed: int, device="cpu"):
        super().__init__(obs_dim, act_dim, action_low, action_high, config, seed, device)
        g = self.init_gen
        n_heads, shared_layers = self.actor_layout(config)
        self.actor = MultiHeadActor(obs_dim, act_dim, config.hidden, n_heads, shared_layers,
                                    self.action_low.cpu(), self.action_high.cpu(), g).to(self.device)
        self.critic = EnsembleCritic(obs_dim, act_dim, config.hidden, 2, g).to(self.device)  # Q1, Q2 batched
        self.actor_target, self.critic_target = copy.deepcopy(self.actor), copy.deepcopy(self.critic)
        self.actor_opt = adam(self.actor.parameters(), config.actor_lr, config.l2)
        self.critic_opt = adam(self.critic.parameters(), config.critic_lr, config.l2)

    @staticmethod
    def actor_layout(config) -> tuple[int, int]:
        """(heads, shared layers) of the actor: TD3 has one head."""
        return 1, 0

    def networks(self):
        return {"actor": self.actor, "critic": self.critic, "actor_target": self.actor_target, "critic_target": self.critic_target}

    def optimizers(self):
        return {"actor": self.actor_opt, "critic": self.critic_opt}

    def update_targets(self) -> None:
        polyak_update(self.actor_target, self.actor, self.cfg.tau)
        polyak_update(self.critic_target, self.critic, self.cfg.tau)

    def greedy_action(self, obs):
        return self.actor.act_one(obs)[0]

    def target_smoothing(self, target_actions: torch.Tensor) -> torch.Tensor:
        """Target policy smoothing (Eq. 3's eps): a' + clip(N(0, sigma), -c, c) * max_action, clipped to the bounds."""
        cfg = self.cfg
        noise = torch.randn(target_actions.shape, generator=self.noise_gen, device=self.device).mul_(cfg.target_noise)
        noise = noise.clamp_(-cfg.target_noise_clip, cfg.target_noise_clip).mul_(self.max_action)
        return (target_actions + noise).clamp_(self.action_low, self.action_high)  # = min(max(., low), high), exactly

    def compute_target(self, batch) -> torch.Tensor:
        """Eq. (3): y = r + gamma (1 - terminated) min_j Q'_j(s', pi'(s') + eps)."""
        with torch.no_grad():
            next_action = self.target_smoothing(self.actor_target(batch.next_obs)[0])  # [B, A]
            next_q = self.critic_target(batch.next_obs, next_action).amin(0)  # [B]; no argmin computed
            return batch.reward + self.cfg.gamma * (1.0 - batch.terminated) * next_q

    def actor_loss(self, batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Deterministic policy gradient through Q1: -mean_b Q1(s, pi(s))."""
        return -self.critic.q1(batch.obs, self.actor(batch.obs)[0]).mean(), {}

    def train_step(self):
        self.updates += 1
        batch = self.buffer.sample(self.cfg.batch_size, self.sample_gen)
        y = self.compute_target(batch)
        q = self.critic(batch.obs, batch.action)  # [2, B]
        critic_loss = (q - y).pow(2).mean(1).sum()  # MSE(Q1, y) + MSE(Q2, y)
        self.step_on(critic_loss, self.critic_opt)
        metrics = {"critic_loss": critic_loss.detach(), "q_mean": q.detach().mean()}

        if self.updates % self.cfg.policy_delay == 0:  # delayed policy updates
            actor_loss, actor_metrics = self.actor_loss(batch)
            self.step_on(actor_loss, self.actor_opt)
            self.update_targets()
            metrics.update(actor_loss=actor_loss.detach(), **actor_metrics)
        return metrics
