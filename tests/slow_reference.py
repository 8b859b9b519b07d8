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
