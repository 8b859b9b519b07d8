"""EnsembleLinear equals a loop of nn.Linear (forward, gradients, initialisation); actor head layout."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from algorithms.nets import EnsembleCritic, EnsembleLinear, LateActionCritic, MultiHeadActor

from .slow_reference import actor_head


def as_linears(layer: EnsembleLinear) -> list[nn.Linear]:
    """One nn.Linear per member, with the member's parameters copied in."""
    out = []
    for e in range(layer.ensemble_size):
        lin = nn.Linear(layer.in_features, layer.out_features)
        with torch.no_grad():
            lin.weight.copy_(layer.weight[e].T)
            lin.bias.copy_(layer.bias[e, 0])
        out.append(lin)
    return out


@pytest.mark.parametrize("shared_input", [False, True])
def test_ensemble_linear_matches_loop_forward_and_grad(shared_input):
    torch.manual_seed(0)
    E, B, fin, fout = 4, 6, 5, 3
    layer = EnsembleLinear(E, fin, fout, torch.Generator().manual_seed(1))
    linears = as_linears(layer)
    x = torch.randn(B, fin) if shared_input else torch.randn(E, B, fin)
    y = layer(x)
    assert y.shape == (E, B, fout)
    loops = torch.stack([lin(x if shared_input else x[e]) for e, lin in enumerate(linears)])
    torch.testing.assert_close(y, loops)
    # gradients: a loss that weights members differently
    w = torch.arange(1, E + 1, dtype=torch.float32)[:, None, None]
    (w * y.pow(2)).sum().backward()
    (w * loops.pow(2)).sum().backward()
    for e, lin in enumerate(linears):
        torch.testing.assert_close(layer.weight.grad[e], lin.weight.grad.T)
        torch.testing.assert_close(layer.bias.grad[e, 0], lin.bias.grad)


def test_ensemble_linear_member_slice():
    layer = EnsembleLinear(3, 4, 2, torch.Generator().manual_seed(0))
    x = torch.randn(5, 4)
    torch.testing.assert_close(layer(x, slice(1, 2))[0], layer(x)[1])


def test_ensemble_linear_init_matches_nn_linear_distribution():
    """Same support U(-1/sqrt(in), 1/sqrt(in)) and variance as nn.Linear, weights and biases."""
    fin, fout, E = 64, 64, 50
    layer = EnsembleLinear(E, fin, fout, torch.Generator().manual_seed(0))
    torch.manual_seed(0)
    ref = [nn.Linear(fin, fout) for _ in range(E)]
    bound = 1 / math.sqrt(fin)
    for ours, theirs in ((layer.weight, torch.stack([r.weight for r in ref])), (layer.bias, torch.stack([r.bias for r in ref]))):
        assert ours.abs().max() <= bound and theirs.abs().max() <= bound
        assert ours.abs().max() > 0.95 * bound
        torch.testing.assert_close(ours.var(), theirs.var(), rtol=0.05, atol=0)
        torch.testing.assert_close(ours.var(), torch.tensor(bound**2 / 3), rtol=0.05, atol=0)


def test_actor_shares_first_layer_and_head_slice_matches():
    g = torch.Generator().manual_seed(0)
    actor = MultiHeadActor(5, 2, [8, 8], n_heads=4, shared_layers=1, action_low=-torch.ones(2) * 3, action_high=torch.ones(2), generator=g)
    assert [layer.ensemble_size for layer in actor.layers] == [1, 4, 4]
    obs = torch.randn(7, 5)
    all_heads = actor(obs)
    assert all_heads.shape == (4, 7, 2)
    assert (all_heads >= -3).all() and (all_heads <= 1).all()
    for h in range(4):
        torch.testing.assert_close(actor(obs, head=h)[0], all_heads[h])
    # the shared layer receives the sum of every head's gradient
    all_heads.sum().backward()
    shared_grad = actor.layers[0].weight.grad.clone()
    per_head = torch.zeros_like(shared_grad)
    for h in range(4):
        actor.zero_grad()
        actor(obs)[h].sum().backward()
        per_head += actor.layers[0].weight.grad
    torch.testing.assert_close(shared_grad, per_head)


def head_weighted_loss_slow(actor, obs):
    """sum_h (h + 1) sum_b ||pi_h(s_b) - 0.3||^2 from the slow per-sample reference (which knows no gradient scale)."""
    return sum((h + 1) * sum(((actor_head(actor, h, obs[b]) - 0.3) ** 2).sum() for b in range(obs.shape[0]))
               for h in range(actor.n_heads))


def check_shared_grad_scale(shared_layers, scale=0.25):
    g = torch.Generator().manual_seed(0)
    actor = MultiHeadActor(5, 2, [8, 8, 8], 4, shared_layers, -torch.ones(2), torch.ones(2) * 2, g)
    obs = torch.randn(7, 5)
    params = list(actor.parameters())
    expected = torch.autograd.grad(head_weighted_loss_slow(actor, obs), params)
    actor.shared_grad_scale = scale
    out = actor(obs)
    w = torch.arange(1, 5, dtype=torch.float32)[:, None, None]
    torch.testing.assert_close(out, torch.stack([torch.stack([actor_head(actor, h, o) for o in obs]) for h in range(4)]))  # forward unchanged
    got = torch.autograd.grad((w * (out - 0.3).pow(2)).sum(), params)
    shared = [layer.ensemble_size == 1 for layer in actor.layers for _ in (0, 1)]  # weight, bias per layer
    assert sum(shared) == 2 * shared_layers
    for (name, _), is_shared, gg, ge in zip(actor.named_parameters(), shared, got, expected):
        assert ge.abs().max() > 0, name
        torch.testing.assert_close(gg, scale * ge if is_shared else ge, rtol=1e-4, atol=1e-6, msg=lambda m, n=name: f"{n}: {m}")


def test_shared_grad_scale_scales_only_the_shared_gradient():
    """One shared layer (the paper's layout): its weight and bias get `scale` times the summed head gradients of
    the slow reference, every head layer (hidden and output, weights and biases) exactly the unscaled gradient."""
    check_shared_grad_scale(shared_layers=1)


def test_shared_grad_scale_with_two_shared_layers_scales_each_once():
    """Two shared layers: the scale is applied once, where the heads' gradients join the trunk, so each shared layer
    (the first one too) gets `scale` times the summed head gradient, not `scale**2` from a scale after every shared
    layer; Bootstrapped DQN's 1/N normalises the gradient entering the trunk, once. Head layers stay unscaled."""
    check_shared_grad_scale(shared_layers=2)


def test_q1_is_the_first_member_alone():
    """`q1` = the twin critics' first member, bitwise the one-member call, and the full call's Q1 to rounding."""
    g = torch.Generator().manual_seed(0)
    critic = EnsembleCritic(5, 2, [8, 8], 2, g)
    obs, act = torch.randn(6, 5), torch.randn(3, 6, 2)
    q1 = critic.q1(obs, act)
    assert q1.shape == (3, 6)
    assert torch.equal(q1, critic(obs, act, members=slice(0, 1))[0])
    torch.testing.assert_close(q1, critic(obs, act)[0])
    assert not torch.allclose(q1, critic(obs, act)[1])  # Q2 is another network


def test_critics_fold_leading_dims():
    g = torch.Generator().manual_seed(0)
    critic = EnsembleCritic(5, 2, [8, 8], 2, g)
    obs, act = torch.randn(6, 5), torch.randn(3, 6, 2)  # three action sets for one batch of states
    q = critic(obs, act)
    assert q.shape == (2, 3, 6)
    for m in range(3):
        torch.testing.assert_close(q[:, m], critic(obs, act[m]))
    late = LateActionCritic(5, 2, [8, 8], 4, g)
    cross = late(obs, torch.randn(4, 6, 2))
    assert cross.shape == (4, 4, 6)
    proposals = torch.randn(4, 6, 2)
    paired, cross = late(obs, proposals, paired=True), late(obs, proposals)
    torch.testing.assert_close(paired, torch.stack([cross[k, k] for k in range(4)]))


@pytest.mark.parametrize("n_heads,shared_layers", [(1, 0), (4, 1), (3, 0), (5, 2)])
def test_one_state_paths_equal_the_batched_forward_bitwise(n_heads, shared_layers):
    """The acting paths (`act_one`, `q_one`) run the same kernels on the same shapes as `forward`: equal, not close."""
    g = torch.Generator().manual_seed(1)
    actor = MultiHeadActor(5, 2, [16, 16], n_heads, shared_layers, -torch.ones(2) * 2, torch.ones(2), g)
    critic = EnsembleCritic(5, 2, [16, 16], 2, g)
    with torch.inference_mode():
        for _ in range(5):
            obs = torch.randn(5) * 3
            actions = actor.act_one(obs)
            assert actions.shape == (n_heads, 2)
            assert torch.equal(actions, actor(obs[None])[:, 0])
            for h in range(n_heads):
                assert torch.equal(actor.act_one(obs, head=h), actor(obs[None], head=h)[:, 0])
            for member in range(2):
                q = critic.q_one(obs, actions, member)
                assert q.shape == (n_heads,)
                assert torch.equal(q, critic(obs[None], actions[:, None], members=slice(member, member + 1))[0, :, 0])


def test_operands_follow_every_way_the_parameters_change():
    """The networks read their layers' parameters from the live dicts, not through `layer.weight`: they must see
    in-place updates, `load_state_dict` (copying or assigning), `.to()`, a parameter replaced by assignment, and a
    deepcopy (the target networks) must act on its own parameters."""
    import copy

    g = torch.Generator().manual_seed(2)
    actor = MultiHeadActor(5, 2, [16, 16], 3, 1, -torch.ones(2), torch.ones(2), g)
    critic = EnsembleCritic(5, 2, [16, 16], 2, g)
    other_actor = MultiHeadActor(5, 2, [16, 16], 3, 1, -torch.ones(2), torch.ones(2), g)
    other_critic = EnsembleCritic(5, 2, [16, 16], 2, g)
    obs = torch.randn(5)

    def agrees(a, c, x=obs):
        with torch.no_grad():
            acts = a.act_one(x)
            return torch.equal(acts, a(x[None])[:, 0]) and torch.equal(c.q_one(x, acts, 1), c(x[None], acts[:, None], members=slice(1, 2))[0, :, 0])

    assert agrees(actor, critic)
    before = actor.act_one(obs).clone()
    opt = torch.optim.SGD([*actor.parameters(), *critic.parameters()], lr=0.5)
    (actor(obs[None]).sum() + critic(obs[None], torch.zeros(1, 2)).sum()).backward()
    opt.step()  # in place
    assert not torch.equal(actor.act_one(obs), before) and agrees(actor, critic)

    target = copy.deepcopy(actor)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(1.0)  # the original moves; the copy must not
    assert agrees(target, critic) and not torch.equal(target.act_one(obs), actor.act_one(obs))

    actor.load_state_dict(other_actor.state_dict())  # copies in place
    critic.load_state_dict(other_critic.state_dict(), assign=True)  # replaces the Parameter objects
    assert torch.equal(actor.act_one(obs), other_actor.act_one(obs)) and agrees(actor, critic)
    assert torch.equal(critic.q_one(obs, actor.act_one(obs), 0), other_critic.q_one(obs, actor.act_one(obs), 0))

    replaced = nn.Parameter(torch.randn_like(critic.layers[1].weight))
    critic.layers[1].weight = replaced
    assert agrees(actor, critic) and critic._modules["layers"][1]._parameters["weight"] is replaced

    actor.double(), critic.double()  # `_apply` swaps the tensors: stale fp32 operands would raise on a double input
    with torch.no_grad():
        acts = actor.act_one(obs.double())
        assert acts.dtype == torch.float64 and critic.q_one(obs.double(), acts, 1).dtype == torch.float64
        torch.testing.assert_close(acts, actor(obs.double()[None])[:, 0].double())  # forward rounds its last layer through fp32
