"""Multi-TD3 (the paper, Sec. 3.2, Alg. 1): N bootstrapped actor heads on TD3's twin critics.

Thompson sampling picks one head per training episode; evaluation acts greedily over heads (Eq. 4);
the critic target maximises over the heads' smoothed target actions (Eq. 5); each head's Q-term uses
only its bootstrap subset and a potential-field penalty repels the heads from each other (Eq. 6).
"""

from __future__ import annotations

import dataclasses

import torch

from .base import masked_mean
from .config import ConfigError, positive, spec, unit_open_closed
from .td3 import TD3, TD3Config


@dataclasses.dataclass(frozen=True)
class MultiTD3Config(TD3Config):
    n_heads: int = positive("a whole number >= 1", "N, the number of actor heads")
    mask_prob: float = unit_open_closed("p, the Bernoulli probability that a head trains on a transition")
    beta: float = spec("a number >= 0", lambda v: v >= 0, "weight of the potential penalty, Eq. (6)")
    penalty_delta: float = positive(doc="lower bound delta of the squared distance in the penalty")
    shared_layers: int = spec("a whole number >= 0 (at most len(hidden))", lambda v: v >= 0, "hidden layers shared by all heads")
    shared_grad_scale: float = unit_open_closed("gradient scale on the shared layers; 1 = Eq. (6) as written, 1/N = Bootstrapped DQN")

    def __post_init__(self):
        if self.shared_layers > len(self.hidden):
            raise ConfigError(f"algo.shared_layers={self.shared_layers}: allowed is 0 to len(algo.hidden)={len(self.hidden)}")


class MultiTD3(TD3):
    name = "multi_td3"
    Config = MultiTD3Config
    bootstrapped = True  # m ~ Bernoulli(p)^N, drawn when the transition is stored
    greedy_rule = "Eq. 4: argmax_i Q1(s, pi_i(s))"

    def __init__(self, obs_dim, act_dim, action_low, action_high, config: MultiTD3Config, seed: int, device="cpu"):
        super().__init__(obs_dim, act_dim, action_low, action_high, config, seed, device)
        self.actor.shared_grad_scale = self.actor_target.shared_grad_scale = config.shared_grad_scale
        self.thompson_head = 0

    @staticmethod
    def actor_layout(config):
        return config.n_heads, config.shared_layers

    @classmethod
    def extra_activations(cls, config) -> int:
        """The potential penalty's N x N pairwise head distances for every sample of the batch."""
        return int(config.batch_size) * config.n_heads * config.n_heads

    def begin_episode(self):
        """Thompson sampling: one head, drawn uniformly, acts for the whole episode."""
        self.thompson_head = int(self.rng.integers(self.cfg.n_heads))

    def train_action(self, obs):
        return self.actor.act_one(obs, head=self.thompson_head)[0]

    def greedy_heads(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Eq. (4) for a batch `[B, S]`: the head maximising Q1(s, pi_i(s)) and its action `[B, A]`."""
        actions = self.actor(obs)  # [N, B, A]
        q1 = self.critic.q1(obs, actions)  # [N, B]
        best = q1.argmax(0)  # [B]
        return best, actions[best, torch.arange(obs.shape[0], device=obs.device)]

    def greedy_action(self, obs):
        """Eq. (4) for one state: `greedy_heads` on the one-state paths of actor and critic (bitwise the same
        numbers, a third of the operator calls), and a Python int picks the head."""
        actions = self.actor.act_one(obs)  # [N, A]
        q1 = self.critic.q_one(obs, actions, member=0)  # [N]
        return actions[int(q1.argmax())]

    def compute_target(self, batch):
        """Eq. (5): y = r + gamma (1 - terminated) max_i min_j Q'_j(s', pi'_i(s') + eps_i)."""
        with torch.no_grad():
            next_actions = self.target_smoothing(self.actor_target(batch.next_obs))  # [N, B, A], own noise per head
            next_q = self.critic_target(batch.next_obs, next_actions).amin(0).amax(0)  # [2,N,B] -> [B]
            return batch.reward + self.cfg.gamma * (1.0 - batch.terminated) * next_q

    def actor_loss(self, batch):
        """Eq. (6): per-head masked mean of -Q1 plus beta * sum_{i != j} mean_b 1 / max(||pi_i - pi_j||^2, delta).

        One path for every N and beta, so every run logs the same metrics: with beta = 0 or one head the penalty is 0
        (and no graph is built for it); `head_spread` is logged either way."""
        actions = self.actor(batch.obs)  # [N, B, A]
        q_term = -masked_mean(self.critic.q1(batch.obs, actions), batch.mask).sum()  # a head with an empty subset: no Q-term gradient
        repelled = self.cfg.beta > 0 and self.cfg.n_heads > 1
        pair = actions if repelled else actions.detach()
        sq_dist = (pair[:, None] - pair[None, :]).pow(2).sum(-1)  # [N, N, B]
        if repelled:
            inv = 1.0 / sq_dist.clamp(min=self.cfg.penalty_delta)
            off_diagonal = 1.0 - torch.eye(self.cfg.n_heads, device=inv.device)
            penalty = self.cfg.beta * (inv.mean(-1) * off_diagonal).sum()
        else:
            penalty = sq_dist.new_zeros(())
        return q_term + penalty, {"penalty": penalty.detach(), "head_spread": self.head_spread(sq_dist.detach())}

    @staticmethod
    def head_spread(sq_dist: torch.Tensor) -> torch.Tensor:
        """Mean pairwise L2 distance between the heads' actions, over heads i != j and the minibatch, from the squared
        distances `[N, N, B]` (a logged metric, `head_spread`: how far apart the heads act; no gradient, no random numbers).
        One head has no pair to be apart: 0."""
        n = sq_dist.shape[0]
        return sq_dist.float().sqrt().mean(-1).sum() / max(1, n * (n - 1))  # the diagonal is 0: summing it adds nothing

    def train_step(self):
        return {**super().train_step(), "head": torch.tensor(float(self.thompson_head))}

    def extra_state(self):
        return {**super().extra_state(), "thompson_head": self.thompson_head}

    def load_extra_state(self, state):
        super().load_extra_state(state)
        self.thompson_head = state["thompson_head"]
