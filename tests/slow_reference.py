"""Slow reference computations written straight from the paper's equations: one sample, one head at a time."""

from __future__ import annotations

import torch


def member_mlp(layers, e: int, x: torch.Tensor) -> torch.Tensor:
    """Member e of a stack of EnsembleLinear layers on one input vector (a shared layer has one member)."""
    for n, layer in enumerate(layers):
        idx = 0 if layer.ensemble_size == 1 else e
        x = x @ layer.weight[idx] + layer.bias[idx, 0]
        if n < len(layers) - 1:
            x = torch.relu(x)
    return x


def actor_head(actor, i: int, s: torch.Tensor) -> torch.Tensor:
    return actor.action_center + actor.action_scale * torch.tanh(member_mlp(actor.layers, i, s))


def q_concat(critic, j: int, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """Q_j(s, a) of an input-concatenating critic (TD3 layout)."""
    return member_mlp(critic.layers, j, torch.cat([s, a]))[0]


def q_late(critic, k: int, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """Q_k(s, a) of the late-action critic: [relu(W0 s + b0), a] through head k."""
    feat = torch.relu(s @ critic.state_layer.weight[0] + critic.state_layer.bias[0, 0])
    return member_mlp(critic.head_layers, k, torch.cat([feat, a]))[0]


def clip_action(a, low, high):
    return torch.max(torch.min(a, high), low)


# --- targets, one sample at a time ---------------------------------------------------------------
def ddpg_next_value(actor_target, critic_target, k: int, s2: torch.Tensor) -> torch.Tensor:
    """Q'_k(s', pi'_k(s')) of DDPG head k (DDPG itself is k = 0)."""
    return q_late(critic_target, k, s2, actor_head(actor_target, k, s2))


def td3_next_value(actor_target, critic_target, s2: torch.Tensor, noise: torch.Tensor, low, high) -> torch.Tensor:
    """max_i min_j Q'_j(s', clip(pi'_i(s') + eps_i)); `noise [N, A]`, one smoothed action per head (TD3: N = 1)."""
    per_head = []
    for i in range(noise.shape[0]):
        a2 = clip_action(actor_head(actor_target, i, s2) + noise[i], low, high)
        per_head.append(min(q_concat(critic_target, j, s2, a2) for j in range(2)))
    return max(per_head)


# --- losses, as loops over the minibatch ---------------------------------------------------------
def ddpg_critic_loss(critic, critic_target, actor_target, batch, gamma: float) -> torch.Tensor:
    """(1 / B) sum_b (Q(s_b, a_b) - y_b)^2, y_b = r_b + gamma (1 - terminated_b) Q'(s'_b, pi'(s'_b))."""
    B = batch.obs.shape[0]
    total = torch.zeros(())
    for b in range(B):
        with torch.no_grad():
            y = batch.reward[b] + gamma * (1 - batch.terminated[b]) * ddpg_next_value(actor_target, critic_target, 0, batch.next_obs[b])
        total = total + (q_late(critic, 0, batch.obs[b], batch.action[b]) - y) ** 2
    return total / B


def ddpg_actor_loss(actor, critic, obs) -> torch.Tensor:
    """-(1 / B) sum_b Q(s_b, pi(s_b))."""
    return -sum(q_late(critic, 0, obs[b], actor_head(actor, 0, obs[b])) for b in range(obs.shape[0])) / obs.shape[0]


def dbddpg_critic_loss(critic, critic_target, actor_target, batch, gamma: float, K: int) -> torch.Tensor:
    """sum_k [ sum_b m_bk (Q_k(s_b, a_b) - y_kb)^2 / max(1, sum_b m_bk) ], y_kb from head k's own targets."""
    B, total = batch.obs.shape[0], torch.zeros(())
    for k in range(K):
        head = torch.zeros(())
        for b in range(B):
            with torch.no_grad():
                y = batch.reward[b] + gamma * (1 - batch.terminated[b]) * ddpg_next_value(actor_target, critic_target, k, batch.next_obs[b])
            head = head + batch.mask[b, k] * (q_late(critic, k, batch.obs[b], batch.action[b]) - y) ** 2
        total = total + head / max(1.0, float(batch.mask[:, k].sum()))
    return total


def dbddpg_actor_loss(actor, critic, obs, mask, K: int) -> torch.Tensor:
    """sum_k [ -sum_b m_bk Q_k(s_b, pi_k(s_b)) / max(1, sum_b m_bk) ]: actor k through critic k."""
    total = torch.zeros(())
    for k in range(K):
        q = sum(mask[b, k] * q_late(critic, k, obs[b], actor_head(actor, k, obs[b])) for b in range(obs.shape[0]))
        total = total - q / max(1.0, float(mask[:, k].sum()))
    return total


def td3_critic_loss(critic, y, obs, action) -> torch.Tensor:
    """sum_{j=1,2} (1 / B) sum_b (Q_j(s_b, a_b) - y_b)^2 on the whole minibatch (no masks)."""
    B = obs.shape[0]
    return sum(sum((q_concat(critic, j, obs[b], action[b]) - y[b]) ** 2 for b in range(B)) / B for j in range(2))


def multi_td3_q_term(actor, critic, obs, mask, N: int) -> torch.Tensor:
    """Eq. (6), first term: sum_i [ -sum_b m_bi Q1(s_b, pi_i(s_b)) / max(1, sum_b m_bi) ]."""
    total = torch.zeros(())
    for i in range(N):
        q = sum(mask[b, i] * q_concat(critic, 0, obs[b], actor_head(actor, i, obs[b])) for b in range(obs.shape[0]))
        total = total - q / max(1.0, float(mask[:, i].sum()))
    return total


def multi_td3_penalty(actor, obs, N: int, beta: float, delta: float) -> torch.Tensor:
    """Eq. (6), second term: beta sum_i sum_{j != i} (1 / B) sum_b 1 / max(||pi_i(s_b) - pi_j(s_b)||^2, delta)."""
    B = obs.shape[0]
    acts = [[actor_head(actor, i, obs[b]) for b in range(B)] for i in range(N)]
    total = torch.zeros(())
    for i in range(N):
        for j in range(N):
            if i != j:
                total = total + beta * sum(1.0 / torch.clamp(((acts[i][b] - acts[j][b]) ** 2).sum(), min=delta) for b in range(B)) / B
    return total
