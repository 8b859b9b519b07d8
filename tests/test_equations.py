"""Each algorithm's targets, losses and action selection against slow loops written from the equations."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch

import algorithms
from algorithms.base import adam
from algorithms.buffer import Batch

from .conftest import OBS_DIM, algo_config, box, capture_steps, fill, make_agent
from .slow_reference import (
    actor_head,
    clip_action,
    dbddpg_actor_loss,
    dbddpg_critic_loss,
    ddpg_actor_loss,
    ddpg_critic_loss,
    ddpg_next_value,
    multi_td3_penalty,
    multi_td3_q_term,
    q_concat,
    q_late,
    td3_critic_loss,
    td3_next_value,
)


def sample_batch(agent, batch_size=8):
    state = agent.sample_gen.get_state()
    batch = agent.buffer.sample(batch_size, agent.sample_gen)
    agent.sample_gen.set_state(state)  # so that agent.update() draws this same batch
    return batch


def smoothing_noise(agent, shape):
    """The noise draw target_smoothing makes next, reproduced from a saved generator state."""
    state = agent.noise_gen.get_state()
    eps = torch.randn(shape, generator=agent.noise_gen)
    agent.noise_gen.set_state(state)
    max_action = (agent.action_high - agent.action_low) / 2
    return eps, (eps * agent.cfg.target_noise).clamp(-agent.cfg.target_noise_clip, agent.cfg.target_noise_clip) * max_action


# --- TD3 ----------------------------------------------------------------------------------------
def test_td3_target_eq3():
    agent = make_agent("td3")
    fill(agent)
    batch = sample_batch(agent)
    _, noise = smoothing_noise(agent, (8, agent.act_dim))
    y = agent.compute_target(batch)
    g, lo, hi = agent.cfg.gamma, agent.action_low, agent.action_high
    for b in range(8):
        a2 = clip_action(actor_head(agent.actor_target, 0, batch.next_obs[b]) + noise[b], lo, hi)
        q = min(q_concat(agent.critic_target, j, batch.next_obs[b], a2) for j in range(2))
        expected = batch.reward[b] + g * (1 - batch.terminated[b]) * q
        torch.testing.assert_close(y[b], expected, rtol=1e-5, atol=1e-5)


def test_td3_smoothing_noise_is_clipped_gaussian():
    agent = make_agent("td3", target_noise=100.0, target_noise_clip=0.5, action_high=4.0)
    out = agent.target_smoothing(torch.zeros(4000, agent.act_dim))
    assert out.abs().max() <= 0.5 * 4.0 + 1e-6  # clip 0.5 times max_action 4
    assert (out.abs() > 0.5 * 4.0 - 1e-6).float().mean() > 0.95  # sigma 100 saturates the clip
    agent = make_agent("td3", target_noise=0.2, target_noise_clip=0.5, action_high=4.0)
    out = agent.target_smoothing(torch.zeros(20000, agent.act_dim))
    assert abs(out.std().item() - 0.2 * 4.0) < 0.03 * 0.8  # clipping at 2.5 sigma barely changes the std
    assert abs(out.mean().item()) < 0.02


def member_params(net, j):
    """Member j's slice of every parameter of an ensemble network (Q1 = 0, Q2 = 1 of the twin critics)."""
    return [p.detach()[j].clone() for p in net.parameters()]


def snap(net):
    return [p.detach().clone() for p in net.parameters()]


def same(a, b):
    return all(torch.equal(x, y) for x, y in zip(a, b))


def assert_polyak(new, old, source, tau):
    """theta' = (1 - tau) theta'_old + tau theta, every tensor, written out."""
    for t_new, t_old, p in zip(new, old, source):
        torch.testing.assert_close(t_new, (1 - tau) * t_old + tau * p, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("name,delay", [("td3", 2), ("td3", 3), ("multi_td3", 2)])
def test_td3_policy_delay(name, delay):
    """The critics (Q1 and Q2) step on every update; the actor and all three target networks (actor target,
    Q1 target, Q2 target) change only on every `policy_delay`-th update, and then by Polyak averaging with
    the freshly updated networks."""
    agent = make_agent(name, policy_delay=delay, **({"n_heads": 3} if name == "multi_td3" else {}))
    fill(agent)
    tau = agent.cfg.tau
    for step in range(1, 3 * delay + 1):
        actor0, critic0 = snap(agent.actor), snap(agent.critic)
        actor_t0 = snap(agent.actor_target)
        q_t0 = [member_params(agent.critic_target, j) for j in range(2)]
        metrics = agent.update()
        for j in range(2):  # each of the twin critics on every update
            assert not same(member_params(agent.critic, j), [p[j] for p in critic0]), (step, j)
        q_t1 = [member_params(agent.critic_target, j) for j in range(2)]
        if step % delay == 0:
            assert "actor_loss" in metrics, step
            assert not same(snap(agent.actor), actor0), step
            assert not same(snap(agent.actor_target), actor_t0), step
            assert_polyak(snap(agent.actor_target), actor_t0, snap(agent.actor), tau)
            for j in range(2):
                assert not same(q_t1[j], q_t0[j]), (step, j)
                assert_polyak(q_t1[j], q_t0[j], member_params(agent.critic, j), tau)
        else:
            assert "actor_loss" not in metrics, step
            assert same(snap(agent.actor), actor0), step
            assert same(snap(agent.actor_target), actor_t0), step
            for j in range(2):
                assert same(q_t1[j], q_t0[j]), (step, j)


@pytest.mark.parametrize("name", ["td3", "multi_td3"])
def test_td3_critic_loss_is_whole_batch_and_ignores_masks(name):
    """TD3's critic loss sum_j mean_b (Q_j(s, a) - y)^2 on the whole minibatch, for TD3 and Multi-TD3 alike:
    the loss stepped (value and gradients) equals the loop over the batch, and an agent whose stored masks are
    the complement of another's takes exactly the same critic steps (while its actor, which the masks do reach,
    moves differently)."""
    extra = {"n_heads": 4, "mask_prob": 0.5} if name == "multi_td3" else {}
    a, b = make_agent(name, seed=5, policy_delay=2, **extra), make_agent(name, seed=5, policy_delay=2, **extra)
    fill(a)
    fill(b)
    if name == "multi_td3":
        masks = a.buffer._arrays["mask"]
        assert 0 < masks[:64].mean() < 1
        b.buffer._arrays["mask"][:] = 1.0 - masks  # every bit flipped
    batch = sample_batch(a)
    n = a.actor.n_heads
    _, noise = smoothing_noise(a, (n, 8, a.act_dim))
    calls = capture_steps(a)
    a.update()
    b.update()
    critic_call = calls[0]
    assert critic_call["name"] == "critic"
    nets = critic_call["nets"]
    with torch.no_grad():
        y = [batch.reward[i] + a.cfg.gamma * (1 - batch.terminated[i])
             * td3_next_value(nets["actor_target"], nets["critic_target"], batch.next_obs[i], noise[:, i], a.action_low, a.action_high)
             for i in range(8)]
    slow = td3_critic_loss(nets["critic"], y, batch.obs, batch.action)
    torch.testing.assert_close(critic_call["loss"], slow.detach(), rtol=1e-5, atol=1e-6)
    for got, expected in zip(critic_call["grads"], torch.autograd.grad(slow, list(nets["critic"].parameters()))):
        torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-6)
    assert same(snap(a.critic), snap(b.critic))  # the masks did not touch the critic step
    a.update()
    b.update()  # the second critic step, then the (delayed) actor step
    assert same(snap(a.critic), snap(b.critic))
    if name == "multi_td3":
        assert not same(snap(a.actor), snap(b.actor))  # ... while they did reach the actor


# --- Multi-TD3 ------------------------------------------------------------------------------------
def test_multi_td3_target_eq5():
    agent = make_agent("multi_td3", n_heads=4)
    fill(agent)
    batch = sample_batch(agent)
    _, noise = smoothing_noise(agent, (4, 8, agent.act_dim))  # independent noise per head
    y = agent.compute_target(batch)
    lo, hi = agent.action_low, agent.action_high
    for b in range(8):
        per_head = []
        for i in range(4):
            a2 = clip_action(actor_head(agent.actor_target, i, batch.next_obs[b]) + noise[i, b], lo, hi)
            per_head.append(min(q_concat(agent.critic_target, j, batch.next_obs[b], a2) for j in range(2)))
        expected = batch.reward[b] + agent.cfg.gamma * (1 - batch.terminated[b]) * max(per_head)
        torch.testing.assert_close(y[b], expected, rtol=1e-5, atol=1e-5)


def eq6_slow(agent, obs, mask, beta, delta):
    N = agent.cfg.n_heads
    return multi_td3_q_term(agent.actor, agent.critic, obs, mask, N) + multi_td3_penalty(agent.actor, obs, N, beta, delta)


def test_multi_td3_actor_loss_eq6_value_and_gradients():
    agent = make_agent("multi_td3", n_heads=4, beta=0.05, penalty_delta=1e-2)
    fill(agent)
    with torch.no_grad():  # heads 2 and 3 identical: their distance hits the lower bound delta
        for layer in agent.actor.layers:
            if layer.ensemble_size > 1:
                layer.weight[3].copy_(layer.weight[2])
                layer.bias[3].copy_(layer.bias[2])
    batch = sample_batch(agent)
    mask = torch.tensor(np.random.default_rng(0).random((8, 4)) < 0.5, dtype=torch.float32)
    mask[:, 1] = 0  # a head with an empty subset this minibatch
    batch = batch._replace(mask=mask)
    fast, metrics = agent.actor_loss(batch)
    grads_fast = torch.autograd.grad(fast, list(agent.actor.parameters()))
    slow = eq6_slow(agent, batch.obs, mask, 0.05, 1e-2)
    grads_slow = torch.autograd.grad(slow, list(agent.actor.parameters()))
    torch.testing.assert_close(fast, slow, rtol=1e-5, atol=1e-5)
    assert metrics["penalty"] > 0
    for gf, gs in zip(grads_fast, grads_slow):
        torch.testing.assert_close(gf, gs, rtol=1e-4, atol=1e-5)


def head_slices(actor, grads, head):
    """Head `head`'s own slices of gradients aligned with `actor.parameters()` (layers with one member per head)."""
    return [g[head] for g, p in zip(grads, actor.parameters()) if p.shape[0] == actor.n_heads and p.shape[0] > 1]


@pytest.mark.parametrize("shared_layers", [0, 1])
@pytest.mark.parametrize("beta", [0.0, 0.05])
def test_empty_mask_head_gets_no_q_gradient(shared_layers, beta):
    """A head whose mask is all zero in the minibatch: every one of its own parameters (hidden and output
    layers, weights and biases) gets exactly zero gradient with beta = 0, and with beta > 0 exactly the gradient
    of the penalty term alone, computed by the slow loop."""
    N, delta = 3, 1e-2
    agent = make_agent("multi_td3", n_heads=N, beta=beta, penalty_delta=delta, shared_layers=shared_layers)
    fill(agent)
    batch = sample_batch(agent)
    mask = torch.ones(8, N)
    mask[::2, 1] = 0  # head 1 on half the batch
    mask[:, 2] = 0  # head 2 on nothing
    loss, _ = agent.actor_loss(batch._replace(mask=mask))
    params = list(agent.actor.parameters())
    grads = torch.autograd.grad(loss, params)
    n_own = len(agent.actor.layers) - shared_layers
    own = head_slices(agent.actor, grads, 2)
    assert len(own) == 2 * n_own  # weight and bias of every layer the head owns
    for other in (0, 1):
        assert all(torch.count_nonzero(g) > 0 for g in head_slices(agent.actor, grads, other)[-2:])
    q_for_head_2 = torch.autograd.grad(multi_td3_q_term(agent.actor, agent.critic, batch.obs, torch.ones(8, N), N), params)
    assert all(g.abs().max() > 1e-4 for g in head_slices(agent.actor, q_for_head_2, 2)[-2:])  # a Q gradient would show
    if beta == 0:
        for g in own:
            assert torch.count_nonzero(g) == 0
    else:
        penalty_only = head_slices(agent.actor, torch.autograd.grad(multi_td3_penalty(agent.actor, batch.obs, N, beta, delta), params), 2)
        assert all(g.abs().max() > 1e-4 for g in penalty_only[-2:])
        for got, expected in zip(own, penalty_only):
            torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-7)


def test_shared_grad_scale_scales_only_the_shared_layer_gradient():
    """`shared_grad_scale = 1/N` from the config: the Eq. (6) loss value and every head parameter's gradient are
    those of the slow loop (which knows nothing of the option); only the shared layer's gradient is scaled."""
    N, beta, delta, scale = 4, 0.05, 1e-2, 0.25
    agent = make_agent("multi_td3", n_heads=N, beta=beta, penalty_delta=delta, shared_layers=1, shared_grad_scale=scale)
    fill(agent)
    batch = sample_batch(agent)
    mask = torch.tensor(np.random.default_rng(1).random((8, N)) < 0.5, dtype=torch.float32)
    batch = batch._replace(mask=mask)
    loss, _ = agent.actor_loss(batch)
    params = list(agent.actor.parameters())
    grads = torch.autograd.grad(loss, params)
    slow = eq6_slow(agent, batch.obs, mask, beta, delta)
    slow_grads = torch.autograd.grad(slow, params)
    torch.testing.assert_close(loss, slow, rtol=1e-5, atol=1e-6)
    shared = [layer.ensemble_size == 1 for layer in agent.actor.layers for _ in (0, 1)]  # weight, bias
    assert shared == [True, True, False, False, False, False]
    for is_shared, got, expected in zip(shared, grads, slow_grads):
        assert expected.abs().max() > 1e-4
        torch.testing.assert_close(got, scale * expected if is_shared else expected, rtol=1e-4, atol=1e-7)


def test_multi_td3_greedy_eq4():
    agent = make_agent("multi_td3", n_heads=5)
    obs = torch.randn(16, agent.obs_dim) * 3
    best, actions = agent.greedy_heads(obs)
    for b in range(16):
        q = [q_concat(agent.critic, 0, obs[b], actor_head(agent.actor, i, obs[b])) for i in range(5)]
        k = int(torch.stack(q).argmax())
        assert best[b] == k
        torch.testing.assert_close(actions[b], actor_head(agent.actor, k, obs[b]))
        single = agent.act(obs[b].numpy(), explore=False)  # the one-state path of evaluation
        np.testing.assert_allclose(single, actor_head(agent.actor, k, obs[b]).detach().numpy(), rtol=1e-5, atol=1e-6)


def test_multi_td3_with_one_head_equals_td3():
    td3 = make_agent("td3", seed=3)
    multi = make_agent("multi_td3", seed=3, n_heads=1, mask_prob=1.0, beta=1e-6)
    for key, value in td3.actor.state_dict().items():
        assert torch.equal(value, multi.actor.state_dict()[key]), key
    for key, value in td3.critic.state_dict().items():
        assert torch.equal(value, multi.critic.state_dict()[key]), key
    fill(td3)
    fill(multi)
    batch = sample_batch(td3)
    torch.testing.assert_close(td3.compute_target(batch), multi.compute_target(batch), rtol=0, atol=0)
    for _ in range(6):
        td3.update()
        multi.update()
    for p, q in zip(list(td3.actor.parameters()) + list(td3.critic.parameters()), list(multi.actor.parameters()) + list(multi.critic.parameters())):
        torch.testing.assert_close(p, q, rtol=1e-6, atol=1e-7)
    obs = np.random.default_rng(1).normal(size=td3.obs_dim)
    np.testing.assert_allclose(td3.act(obs, explore=False), multi.act(obs, explore=False), rtol=1e-6)


def test_thompson_head_constant_within_episode_and_uniform():
    agent = make_agent("multi_td3", n_heads=4, expl_noise=0.0)
    fill(agent, n=32)
    rng = np.random.default_rng(0)
    for _ in range(5):
        agent.begin_episode()
        head = agent.thompson_head
        for _ in range(10):
            obs = rng.normal(size=agent.obs_dim).astype(np.float32)
            expected = agent.actor(torch.as_tensor(obs)[None])[head, 0].detach().numpy()
            np.testing.assert_allclose(agent.act(obs, explore=True), expected, rtol=1e-5, atol=1e-6)
            agent.store(obs, expected, 0.0, obs, False)
            agent.update()
            assert agent.thompson_head == head
    counts = np.bincount([(agent.begin_episode(), agent.thompson_head)[1] for _ in range(8000)], minlength=4)
    chi2 = ((counts - 2000) ** 2 / 2000).sum()
    assert chi2 < 16.27, counts  # chi-square, 3 dof, p = 0.001


@pytest.mark.parametrize("name", ["multi_td3", "dbddpg"])
def test_bootstrap_masks_are_bernoulli_and_stored(name):
    agent = make_agent(name, n_heads=10, mask_prob=0.3)
    fill(agent, n=500)
    masks = agent.buffer._arrays["mask"][:500]
    assert masks.shape == (500, 10) and set(np.unique(masks)) <= {0.0, 1.0}
    assert abs(masks.mean() - 0.3) < 0.03
    assert len({tuple(m) for m in masks}) > 100  # drawn per transition, not shared


@pytest.mark.parametrize("name", ["td3", "ddpg"])
def test_unbootstrapped_masks_are_one_bit_and_draw_nothing(name):
    """TD3 and DDPG train on every transition: one mask bit, always 1, and the host generator is left untouched
    (so exploration noise is the same numbers as if masks did not exist)."""
    agent = make_agent(name)
    state = copy.deepcopy(agent.rng.bit_generator.state)
    masks = np.stack([agent.bootstrap_mask() for _ in range(20)])
    assert masks.shape == (20, 1) and (masks == 1.0).all()
    assert agent.rng.bit_generator.state == state


def test_target_smoothing_is_td3s_alone():
    """Target policy smoothing is part of TD3's target (Eq. 3) and Multi-TD3's (Eq. 5), not of DDPG's or DBDDPG's."""
    assert all(hasattr(make_agent(name), "target_smoothing") for name in ("td3", "multi_td3"))
    assert not any(hasattr(make_agent(name), "target_smoothing") for name in ("ddpg", "dbddpg"))


def test_multi_td3_logs_the_same_metrics_for_every_n_and_beta():
    """One `actor_loss` path: every (N, beta) logs penalty and head_spread, the penalty 0 where there is nothing to
    repel (beta = 0 or one head), head_spread 0 for one head (no pair to be apart) and > 0 for distinct heads."""
    keys = {}
    for n_heads, beta in ((1, 0.0), (1, 1e-3), (2, 0.0), (3, 1e-3)):
        agent = make_agent("multi_td3", n_heads=n_heads, beta=beta, policy_delay=1)
        fill(agent)
        metrics = agent.update()
        keys[n_heads, beta] = list(metrics)
        assert (float(metrics["penalty"]) > 0) == (beta > 0 and n_heads > 1), (n_heads, beta)
        assert (float(metrics["head_spread"]) > 0) == (n_heads > 1), (n_heads, beta)
    assert len({tuple(k) for k in keys.values()}) == 1, keys


# --- DDPG and DBDDPG -------------------------------------------------------------------------------
def test_ddpg_target():
    agent = make_agent("ddpg")
    fill(agent)
    batch = sample_batch(agent)
    y = agent.compute_target(batch)  # [1, B]
    for b in range(8):
        q = q_late(agent.critic_target, 0, batch.next_obs[b], actor_head(agent.actor_target, 0, batch.next_obs[b]))
        torch.testing.assert_close(y[0, b], batch.reward[b] + agent.cfg.gamma * (1 - batch.terminated[b]) * q, rtol=1e-5, atol=1e-5)


def test_ddpg_critic_and_actor_losses():
    """DDPG steps its critic on mean_b (Q(s, a) - y)^2 and then its actor on -mean_b Q(s, pi(s)), on every update:
    values and gradients of both stepped losses equal the slow loops (on the networks as they were at each step)."""
    agent = make_agent("ddpg")
    fill(agent)
    calls = capture_steps(agent)
    for update in range(2):
        batch = sample_batch(agent)
        metrics = agent.update()
        critic_call, actor_call = calls[2 * update:]
        assert (critic_call["name"], actor_call["name"]) == ("critic", "actor")  # the actor steps every update
        nets = critic_call["nets"]
        slow = ddpg_critic_loss(nets["critic"], nets["critic_target"], nets["actor_target"], batch, agent.cfg.gamma)
        torch.testing.assert_close(critic_call["loss"], slow.detach(), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(metrics["critic_loss"], slow.detach(), rtol=1e-5, atol=1e-6)
        for got, expected in zip(critic_call["grads"], torch.autograd.grad(slow, list(nets["critic"].parameters()))):
            torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-6)
        nets = actor_call["nets"]
        slow = ddpg_actor_loss(nets["actor"], nets["critic"], batch.obs)
        torch.testing.assert_close(actor_call["loss"], slow.detach(), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(metrics["actor_loss"], slow.detach(), rtol=1e-5, atol=1e-6)
        for got, expected in zip(actor_call["grads"], torch.autograd.grad(slow, list(nets["actor"].parameters()))):
            assert expected.abs().max() > 0
            torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-7)


def test_dbddpg_per_head_masked_losses_actor_k_through_critic_k():
    """DBDDPG: critic head k on its own masked subset with its own target, and actor k through critic k,
    -sum_b m_bk Q_k(s_b, pi_k(s_b)) / max(1, sum_b m_bk), summed over heads: values and gradients against the slow
    loops; a head with an empty subset gets no gradient in its own actor and critic parameters."""
    K = 3
    agent = make_agent("dbddpg", n_heads=K, mask_prob=0.5)
    fill(agent)
    masks = agent.buffer._arrays["mask"]
    masks[:, 2] = 0.0  # head 2 trains on nothing
    batch = sample_batch(agent)
    assert 0 < batch.mask[:, :2].sum() < 16 and batch.mask[:, 2].sum() == 0
    calls = capture_steps(agent)
    metrics = agent.update()
    critic_call, actor_call = calls
    assert (critic_call["name"], actor_call["name"]) == ("critic", "actor")
    nets = critic_call["nets"]
    slow = dbddpg_critic_loss(nets["critic"], nets["critic_target"], nets["actor_target"], batch, agent.cfg.gamma, K)
    torch.testing.assert_close(critic_call["loss"], slow.detach(), rtol=1e-5, atol=1e-6)
    for got, expected in zip(critic_call["grads"], torch.autograd.grad(slow, list(nets["critic"].parameters()))):
        torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-6)
    assert [n for n, _ in nets["critic"].named_parameters()][:2] == ["state_layer.weight", "state_layer.bias"]
    head_grads = critic_call["grads"][2:]  # the K-member head layers, after the shared state layer
    assert all(torch.count_nonzero(g[2]) == 0 for g in head_grads) and all(torch.count_nonzero(g[0]) > 0 for g in head_grads)
    nets = actor_call["nets"]
    slow = dbddpg_actor_loss(nets["actor"], nets["critic"], batch.obs, batch.mask, K)
    torch.testing.assert_close(actor_call["loss"], slow.detach(), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(metrics["actor_loss"], slow.detach(), rtol=1e-5, atol=1e-6)
    for got, expected in zip(actor_call["grads"], torch.autograd.grad(slow, list(nets["actor"].parameters()))):
        torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-7)
    own = head_slices(nets["actor"], actor_call["grads"], 2)
    assert len(own) == 4 and all(torch.count_nonzero(g) == 0 for g in own)
    assert all(torch.count_nonzero(g) > 0 for g in head_slices(nets["actor"], actor_call["grads"], 0))


def test_dbddpg_selection_uses_confidence_weighted_k_by_k():
    agent = make_agent("dbddpg", n_heads=4, confidence_temperature=0.5)
    agent.td_ema.copy_(torch.tensor([0.3, 0.1, 2.0, 0.7]))
    e = [0.3, 0.1, 2.0, 0.7]
    relative = [v / (sum(e) / 4) for v in e]  # e_k / mean(e), written out
    c = torch.softmax(-torch.tensor(relative) / 0.5, 0)
    torch.testing.assert_close(agent.confidence(), c)
    obs = torch.randn(12, agent.obs_dim) * 3
    best, actions = agent.select(obs)
    for b in range(12):
        proposals = [actor_head(agent.actor, k, obs[b]) for k in range(4)]
        scores = [sum(c[j] * q_late(agent.critic, j, obs[b], proposals[k]) for j in range(4)) for k in range(4)]
        k = int(torch.stack(scores).argmax())
        assert best[b] == k
        torch.testing.assert_close(actions[b], proposals[k])


def test_dbddpg_per_head_targets_losses_and_confidence_update():
    agent = make_agent("dbddpg", n_heads=3, mask_prob=0.5, confidence_ema=0.1)
    fill(agent)
    batch = sample_batch(agent)
    K, B, g = 3, 8, agent.cfg.gamma
    y = agent.compute_target(batch)
    td = []
    for k in range(K):
        for b in range(B):
            q2 = q_late(agent.critic_target, k, batch.next_obs[b], actor_head(agent.actor_target, k, batch.next_obs[b]))
            torch.testing.assert_close(y[k, b], batch.reward[b] + g * (1 - batch.terminated[b]) * q2, rtol=1e-5, atol=1e-5)
        sq = sum(batch.mask[b, k] * (q_late(agent.critic, k, batch.obs[b], batch.action[b]) - y[k, b]) ** 2 for b in range(B))
        td.append(sq / max(1.0, float(batch.mask[:, k].sum())))
    metrics = agent.update()
    torch.testing.assert_close(metrics["critic_loss"], torch.stack(td).sum().detach(), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(agent.td_ema, 0.1 * torch.stack(td).detach(), rtol=1e-5, atol=1e-6)  # EMA from e = 0


# --- shared machinery -----------------------------------------------------------------------------
def test_coupled_l2_equals_explicit_penalty():
    """Adam with weight_decay = 2 l2 takes the same step as Adam on loss + l2 * sum ||w||^2."""
    torch.manual_seed(0)
    net_a = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.ReLU(), torch.nn.Linear(8, 1))
    net_b = copy.deepcopy(net_a)
    x, l2 = torch.randn(16, 4), 1e-2
    opt_a, opt_b = adam(net_a.parameters(), 1e-2, l2), torch.optim.Adam(net_b.parameters(), lr=1e-2)
    for _ in range(5):
        opt_a.zero_grad()
        net_a(x).pow(2).mean().backward()
        opt_a.step()
        opt_b.zero_grad()
        (net_b(x).pow(2).mean() + l2 * sum(p.pow(2).sum() for p in net_b.parameters())).backward()
        opt_b.step()
    for p, q in zip(net_a.parameters(), net_b.parameters()):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)


def next_values_slow(agent, batch, noise):
    """The bootstrap value each target adds, from the slow loops: `[K, B]` for DDPG / DBDDPG (per head),
    `[B]` for TD3 / Multi-TD3; `noise` is the smoothing noise the next `compute_target` call draws."""
    nets, B = agent.networks(), batch.obs.shape[0]
    with torch.no_grad():
        if agent.name in ("ddpg", "dbddpg"):
            K = agent.actor.n_heads
            return torch.stack([torch.stack([ddpg_next_value(nets["actor_target"], nets["critic_target"], k, batch.next_obs[b])
                                             for b in range(B)]) for k in range(K)])
        noise = noise.reshape(agent.actor.n_heads, B, agent.act_dim)
        return torch.stack([td3_next_value(nets["actor_target"], nets["critic_target"], batch.next_obs[b], noise[:, b],
                                           agent.action_low, agent.action_high) for b in range(B)])


def noise_shape(agent, B=8):
    return (B, agent.act_dim) if agent.name == "td3" else (agent.actor.n_heads, B, agent.act_dim)


@pytest.mark.parametrize("name", ["ddpg", "td3", "dbddpg", "multi_td3"])
def test_termination_drops_bootstrap_truncation_keeps_it(name):
    """y = r exactly on `terminated`; a truncated transition (stored as not terminated, as the env loop does)
    keeps its bootstrap term: y = r + gamma * next value, the next value from the slow loops. Checked on a
    sampled minibatch holding both kinds and with `terminated` forced to all ones and all zeros."""
    agent = make_agent(name, **({"n_heads": 3} if name in ("dbddpg", "multi_td3") else {}))
    fill(agent, terminal_every=2)  # half the stored transitions terminated, half truncated-or-running
    batch = sample_batch(agent)
    assert 0 < batch.terminated.sum() < 8
    g = agent.cfg.gamma
    for terminated in (batch.terminated, torch.ones_like(batch.terminated), torch.zeros_like(batch.terminated)):
        forced = batch._replace(terminated=terminated)
        noise = smoothing_noise(agent, noise_shape(agent))[1] if agent.name in ("td3", "multi_td3") else None
        v = next_values_slow(agent, forced, noise)
        assert (g * v).abs().min() > 1e-3  # a dropped bootstrap term would show
        y = agent.compute_target(forced)
        expected = torch.where(terminated.bool(), batch.reward, batch.reward + g * v)  # terminated: r; otherwise r + gamma v
        torch.testing.assert_close(y, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", ["ddpg", "td3", "dbddpg", "multi_td3"])
def test_state_dict_round_trip_continues_identically(name):
    a, b = make_agent(name, seed=1), make_agent(name, seed=2)
    fill(a)
    a.begin_episode()
    for _ in range(3):
        a.update()
    b.load_state_dict(a.state_dict())
    for _ in range(3):
        ma, mb = a.update(), b.update()
        assert {k: float(v) for k, v in ma.items()} == {k: float(v) for k, v in mb.items()}
    obs = np.ones(a.obs_dim, np.float32)
    assert np.array_equal(a.act(obs, explore=True), b.act(obs, explore=True))


def test_batch_fields():
    """`buffer.sample` returns exactly the stored transitions (every field, mask bits and `terminated` included)
    at the indices the trial's generator draws (uniform with replacement over the filled part of the ring)."""
    N, capacity, n = 4, 50, 70
    agent = make_agent("multi_td3", n_heads=N, mask_prob=0.5, buffer_size=capacity)
    drawn_masks = []
    draw = agent.bootstrap_mask
    agent.bootstrap_mask = lambda: (drawn_masks.append(draw()), drawn_masks[-1])[1]
    rng = np.random.default_rng(7)
    stored = []
    for t in range(n):  # transition t is recognisable by obs[0] == t
        obs = np.concatenate([[t], rng.normal(size=OBS_DIM - 1)])
        row = (obs, rng.uniform(-2, 2, agent.act_dim), float(rng.normal()), rng.normal(size=OBS_DIM), bool(rng.random() < 0.3))
        agent.store(*row)
        stored.append(row)
    masks = np.stack(drawn_masks)
    assert 0 < masks.mean() < 1 and len({tuple(m) for m in masks}) > 4
    # the ring holds transitions 20..69: slot i holds t = 50 + i for i < 20, t = i otherwise
    slot_to_t = [capacity + i if i < n - capacity else i for i in range(capacity)]
    assert len(agent.buffer) == capacity
    for _ in range(3):
        gen = torch.Generator().set_state(agent.sample_gen.get_state())
        batch = agent.buffer.sample(32, agent.sample_gen)
        idx = torch.randint(0, capacity, (32,), generator=gen)  # the draw from the generator's state
        assert isinstance(batch, Batch)
        assert all(v.dtype == torch.float32 for v in batch)
        assert [tuple(v.shape) for v in batch] == [(32, OBS_DIM), (32, agent.act_dim), (32,), (32, OBS_DIM), (32,), (32, N)]
        for b in range(32):
            t = slot_to_t[int(idx[b])]
            obs, action, reward, next_obs, terminated = stored[t]
            f32 = lambda x: torch.as_tensor(np.asarray(x, np.float32))  # noqa: E731
            assert torch.equal(batch.obs[b], f32(obs)), (b, t)
            assert torch.equal(batch.action[b], f32(action)), (b, t)
            assert torch.equal(batch.reward[b], f32(reward)), (b, t)
            assert torch.equal(batch.next_obs[b], f32(next_obs)), (b, t)
            assert batch.terminated[b].item() == (1.0 if terminated else 0.0), (b, t)
            assert torch.equal(batch.mask[b], f32(masks[t])), (b, t)
    # uniform with replacement over all 50 slots (and only those)
    big = agent.buffer.sample(25000, torch.Generator().manual_seed(0))
    counts = np.bincount(big.obs[:, 0].numpy().astype(int), minlength=n)
    assert counts[:n - capacity].sum() == 0  # overwritten transitions are gone
    counts = counts[n - capacity:]
    chi2 = ((counts - 500) ** 2 / 500).sum()
    assert chi2 < 85.35, counts  # chi-square, 49 dof, p = 0.001


EXPLORE_LOW, EXPLORE_HIGH = np.array([-1.0, 0.0, -10.0], np.float32), np.array([1.0, 4.0, 30.0], np.float32)


def centred_agent(name, **overrides):
    """An agent on bounds whose half-range differs per dimension (1, 2, 20), its actor's output layer zeroed so
    that every head's greedy action is exactly the centre of the box."""
    extra = {"n_heads": 3} if name in ("dbddpg", "multi_td3") else {}
    space = gym.spaces.Box(EXPLORE_LOW, EXPLORE_HIGH, dtype=np.float32)
    agent = algorithms.make(name, box(OBS_DIM, -10, 10), space, algo_config(name, **extra, **overrides), 0)
    with torch.no_grad():
        agent.actor.layers[-1].weight.zero_()
        agent.actor.layers[-1].bias.zero_()
    agent.begin_episode()
    return agent


@pytest.mark.parametrize("name", ["ddpg", "td3", "dbddpg", "multi_td3"])
def test_exploration_noise_scale_per_dimension(name):
    """act(obs, explore=True) - greedy action ~ N(0, expl_noise * max_action), max_action = (high - low) / 2 per
    dimension (here 1, 2, 20), with the configured expl_noise (0.2 or 0.1): the bounds are 5 sigma or more away,
    so clipping does not bias the std. 2000 samples give the std to about 1.6%; the tolerance is 6%, which 2x,
    the full range, one scalar max_action or a missing max_action all fail."""
    agent = centred_agent(name)
    max_action = (EXPLORE_HIGH - EXPLORE_LOW) / 2
    obs = np.random.default_rng(0).normal(size=OBS_DIM).astype(np.float32)
    greedy = agent.act(obs, explore=False)
    np.testing.assert_allclose(greedy, (EXPLORE_HIGH + EXPLORE_LOW) / 2, atol=1e-6)
    n = 2000
    deltas = np.stack([agent.act(obs, explore=True) for _ in range(n)]) - greedy
    sigma = agent.cfg.expl_noise * max_action
    assert agent.cfg.expl_noise in (0.1, 0.2)  # the shipped configs
    np.testing.assert_allclose(deltas.std(0), sigma, rtol=0.06)
    assert (np.abs(deltas.mean(0)) < 4 * sigma / np.sqrt(n)).all()
    assert (np.abs(deltas) < 5.5 * sigma).all() and (np.abs(deltas) > 2 * sigma).any(0).all()  # Gaussian tails, per dimension


@pytest.mark.parametrize("name", ["td3", "multi_td3"])
def test_exploration_noise_is_clipped_to_the_bounds(name):
    """With expl_noise = 1 the noise std is the half-range, so a centred action lands on each bound with
    probability P(Z > 1) = 0.1587 and the clipped noise has std 0.7183 * max_action (written out below)."""
    from math import erf, exp, pi, sqrt

    agent = centred_agent(name, expl_noise=1.0)
    max_action = (EXPLORE_HIGH - EXPLORE_LOW) / 2
    obs = np.zeros(OBS_DIM, np.float32)
    n = 3000
    acts = np.stack([agent.act(obs, explore=True) for _ in range(n)])
    assert (acts >= EXPLORE_LOW).all() and (acts <= EXPLORE_HIGH).all()
    tail = 0.5 * (1 - erf(1 / sqrt(2)))  # P(Z > 1)
    np.testing.assert_allclose((acts == EXPLORE_HIGH).mean(0), tail, atol=0.025)
    np.testing.assert_allclose((acts == EXPLORE_LOW).mean(0), tail, atol=0.025)
    inner = (1 - 2 * tail) - 2 * exp(-0.5) / sqrt(2 * pi)  # E[Z^2; |Z| < 1]
    clipped_std = sqrt(inner + 2 * tail)  # Var of clip(Z, -1, 1), mean 0
    np.testing.assert_allclose(acts.std(0), clipped_std * max_action, rtol=0.06)


@pytest.mark.parametrize("name", ["td3", "multi_td3", "ddpg", "dbddpg"])
def test_bf16_autocast_updates_keep_fp32_weights_and_finite_losses(name):
    """precision=bf16 changes the matmuls only: parameters and optimiser state stay fp32, actions are fp32,
    and the update moves the weights by about what the fp32 update does."""
    extra = {"n_heads": 3} if name in ("multi_td3", "dbddpg") else {}
    agents = {}
    for precision in ("fp32", "bf16"):
        agent = make_agent(name, seed=3, hidden=[64, 64], batch_size=32, **extra)
        agent.precision = precision
        fill(agent, 128)
        before = [p.detach().clone() for p in agent.actor.parameters()] + [p.detach().clone() for p in agent.critic.parameters()]
        for _ in range(4):
            metrics = agent.update()
        assert all(torch.isfinite(v).all() for v in metrics.values())
        params = list(agent.actor.parameters()) + list(agent.critic.parameters())
        assert all(p.dtype == torch.float32 for p in params)
        assert all(s.dtype == torch.float32 for st in agent.critic_opt.state.values() for s in st.values() if torch.is_tensor(s) and s.dim())
        agents[precision] = [p.detach() - b for p, b in zip(params, before)]
        assert agent.act(np.zeros(agent.obs_dim, np.float32), explore=False).dtype == np.float32
    step32 = torch.cat([d.flatten() for d in agents["fp32"]])
    step16 = torch.cat([d.flatten() for d in agents["bf16"]])
    assert not torch.equal(step32, step16)  # autocast really ran in bf16
    assert torch.nn.functional.cosine_similarity(step32, step16, dim=0) > 0.9  # and computed the same update


def test_lean_adam_steps_bitwise_as_fused_adam(monkeypatch):
    """`LeanAdam` calls the fused kernel directly; its parameters and state must be exactly Adam(fused=True)'s."""
    generic_steps = []
    adam_step = torch.optim.Adam.step
    monkeypatch.setattr(torch.optim.Adam, "step", lambda self, closure=None: (generic_steps.append(self), adam_step(self, closure))[1])
    torch.manual_seed(0)
    net_a = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.ReLU(), torch.nn.Linear(8, 1))
    net_b = copy.deepcopy(net_a)
    opt_a, opt_b = adam(net_a.parameters(), 3e-3, 1e-2), torch.optim.Adam(net_b.parameters(), lr=3e-3, weight_decay=2e-2, fused=True)
    for _ in range(6):
        x = torch.randn(16, 4)
        for net, opt in ((net_a, opt_a), (net_b, opt_b)):
            opt.zero_grad()
            net(x).pow(2).mean().backward()
            opt.step()
    for p, q in zip(net_a.parameters(), net_b.parameters()):
        assert torch.equal(p, q)
        for key in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(opt_a.state[p][key], opt_b.state[q][key]), key
    assert float(opt_a.state[next(net_a.parameters())]["step"]) == 6
    assert sum(o is opt_a for o in generic_steps) == 1  # only the first step (state initialisation) took the generic path


def test_lean_step_skips_torchs_wrapper_only_when_nothing_observes_it():
    """`lean_step` = `step` bitwise; a registered step hook still runs and a profiler still sees the step."""
    from torch.profiler import profile

    torch.manual_seed(0)
    net_a = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.ReLU(), torch.nn.Linear(8, 1))
    net_b = copy.deepcopy(net_a)
    opt_a, opt_b = adam(net_a.parameters(), 3e-3, 0.0), adam(net_b.parameters(), 3e-3, 0.0)
    calls = []

    def train(take_step):
        for net, opt in ((net_a, opt_a), (net_b, opt_b)):
            opt.zero_grad()
            net(torch.ones(3, 4)).pow(2).mean().backward()
            take_step(opt)

    for _ in range(3):
        train(lambda opt: opt.lean_step() if opt is opt_a else opt.step())
    assert all(torch.equal(p, q) for p, q in zip(net_a.parameters(), net_b.parameters()))

    handle = opt_a.register_step_post_hook(lambda opt, args, kwargs: calls.append(opt))
    train(lambda opt: opt.lean_step())
    assert calls == [opt_a]  # the hook saw the lean step
    handle.remove()
    from torch.optim.optimizer import register_optimizer_step_pre_hook

    global_handle = register_optimizer_step_pre_hook(lambda opt, args, kwargs: calls.append(opt))
    train(lambda opt: opt.lean_step())
    global_handle.remove()
    assert calls == [opt_a, opt_a, opt_b]
    with profile() as prof:
        train(lambda opt: opt.lean_step())
    assert sum(e.count for e in prof.key_averages() if e.key == "Optimizer.step#LeanAdam.step") == 2  # both steps seen
    assert all(torch.equal(p, q) for p, q in zip(net_a.parameters(), net_b.parameters()))


def test_lean_step_really_skips_the_wrapped_step_when_unobserved(monkeypatch):
    from algorithms.lean_adam import LeanAdam

    net = torch.nn.Linear(3, 2)
    opt = adam(net.parameters(), 1e-3, 0.0)
    net(torch.ones(1, 3)).sum().backward()
    opt.step()  # state initialisation
    wrapped_calls = []
    step = LeanAdam.step
    monkeypatch.setattr(LeanAdam, "step", lambda self, closure=None: (wrapped_calls.append(1), step(self, closure))[1])
    for _ in range(3):
        opt.lean_step()
    assert wrapped_calls == []
    scheduler = torch.optim.lr_scheduler.StepLR(opt, 10)  # wraps this instance's step to count its calls
    opt.lean_step()
    with __import__("warnings").catch_warnings(record=True) as caught:
        __import__("warnings").simplefilter("always")
        scheduler.step()  # warns "lr_scheduler.step() before optimizer.step()" unless its counter saw the lean step
    assert not [w for w in caught if "optimizer.step()" in str(w.message)]


def _reference_td3_update(agent) -> None:
    """TD3's update written with the plain calls the lean path replaces: zero_grad + backward, Adam's own step,
    min(0).values, the unfused smoothing. `agent.update()` must leave bitwise the same parameters."""
    cfg = agent.cfg
    agent.updates += 1
    batch = agent.buffer.sample(cfg.batch_size, agent.sample_gen)
    with torch.no_grad():
        next_action = agent.actor_target(batch.next_obs)[0]
        noise = torch.randn(next_action.shape, generator=agent.noise_gen) * cfg.target_noise
        noise = noise.clamp(-cfg.target_noise_clip, cfg.target_noise_clip) * ((agent.action_high - agent.action_low) / 2)
        next_action = torch.minimum(torch.maximum(next_action + noise, agent.action_low), agent.action_high)
        y = batch.reward + cfg.gamma * (1.0 - batch.terminated) * agent.critic_target(batch.next_obs, next_action).min(0).values
    q = agent.critic(batch.obs, batch.action)
    agent.critic_opt.zero_grad(set_to_none=True)
    (q - y).pow(2).mean(1).sum().backward()
    torch.optim.Adam.step(agent.critic_opt)
    if agent.updates % cfg.policy_delay == 0:
        agent.actor_opt.zero_grad(set_to_none=True)
        agent.critic_opt.zero_grad(set_to_none=True)
        (-agent.critic(batch.obs, agent.actor(batch.obs)[0], members=slice(0, 1)).mean()).backward()
        torch.optim.Adam.step(agent.actor_opt)
        agent.critic_opt.zero_grad(set_to_none=True)  # the critic's gradients from the actor loss are thrown away
        for target, source in ((agent.actor_target, agent.actor), (agent.critic_target, agent.critic)):
            with torch.no_grad():
                for t, p in zip(target.parameters(), source.parameters()):
                    t.lerp_(p, cfg.tau)


def test_td3_update_is_bitwise_the_plain_reference():
    lean, plain = make_agent("td3", seed=3), make_agent("td3", seed=3)
    for agent in (lean, plain):
        fill(agent, 300)
    for _ in range(5):
        lean.update()
        _reference_td3_update(plain)
    for name, net in lean.networks().items():
        for (key, a), b in zip(net.state_dict().items(), plain.networks()[name].state_dict().values()):
            assert torch.equal(a, b), f"{name}.{key}"


def test_dbddpg_confidence_is_scale_free_and_uniform_before_any_update():
    agent = make_agent("dbddpg", n_heads=4, confidence_temperature=1.0)
    torch.testing.assert_close(agent.confidence(), torch.full((4,), 0.25))  # e = 0: no evidence yet
    agent.td_ema.copy_(torch.tensor([0.3, 0.1, 2.0, 0.7]))
    c = agent.confidence().clone()
    assert c.max() / c.min() > 2  # the heads are told apart ...
    for reward_scale in (1e-3, 1e3):  # ... and a reward scale s scales TD losses by s^2 and leaves c as it was
        agent.td_ema.copy_(torch.tensor([0.3, 0.1, 2.0, 0.7]) * reward_scale**2)
        torch.testing.assert_close(agent.confidence(), c)
    fill(agent)
    metrics = agent.update()  # c is logged (to metrics.csv) after each update, from the EMA that update moved
    torch.testing.assert_close(torch.stack([metrics[f"confidence_{k}"] for k in range(4)]), agent.confidence())
