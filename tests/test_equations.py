"""Each algorithm's targets, losses and action selection against slow loops written from the equations."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from algorithms.base import adam
from algorithms.buffer import Batch

from .conftest import fill, make_agent
from .slow_reference import actor_head, clip_action, q_concat, q_late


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


def test_td3_policy_delay():
    agent = make_agent("td3", policy_delay=2)
    fill(agent)
    snap = lambda m: [p.detach().clone() for p in m.parameters()]  # noqa: E731
    same = lambda a, b: all(torch.equal(x, y) for x, y in zip(a, b))  # noqa: E731
    actor0, critic0, actor_t0, critic_t0 = snap(agent.actor), snap(agent.critic), snap(agent.actor_target), snap(agent.critic_target)
    m1 = agent.update()
    assert "actor_loss" not in m1
    assert same(snap(agent.actor), actor0) and same(snap(agent.actor_target), actor_t0) and same(snap(agent.critic_target), critic_t0)
    assert not same(snap(agent.critic), critic0)
    m2 = agent.update()
    assert "actor_loss" in m2
    assert not same(snap(agent.actor), actor0) and not same(snap(agent.actor_target), actor_t0)
    # Polyak: theta' = (1 - tau) theta'_old + tau theta
    tau = agent.cfg.tau
    for t_new, t_old, p in zip(agent.actor_target.parameters(), actor_t0, agent.actor.parameters()):
        torch.testing.assert_close(t_new, (1 - tau) * t_old + tau * p)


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
    N, B = agent.cfg.n_heads, obs.shape[0]
    acts = [[actor_head(agent.actor, i, obs[b]) for b in range(B)] for i in range(N)]
    loss = torch.zeros(())
    for i in range(N):
        q_sum = sum(mask[b, i] * q_concat(agent.critic, 0, obs[b], acts[i][b]) for b in range(B))
        loss = loss - q_sum / max(1.0, float(mask[:, i].sum()))
    for i in range(N):
        for j in range(N):
            if i != j:
                loss = loss + beta * sum(1.0 / torch.clamp(((acts[i][b] - acts[j][b]) ** 2).sum(), min=delta) for b in range(B)) / B
    return loss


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


def test_empty_mask_head_gets_no_q_gradient():
    agent = make_agent("multi_td3", n_heads=3, beta=0.0)
    fill(agent)
    batch = sample_batch(agent)
    mask = torch.ones(8, 3)
    mask[:, 2] = 0
    loss, _ = agent.actor_loss(batch._replace(mask=mask))
    loss.backward()
    out = agent.actor.layers[-1]
    assert torch.count_nonzero(out.weight.grad[2]) == 0 and torch.count_nonzero(out.weight.grad[0]) > 0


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


def test_bootstrap_masks_are_bernoulli_and_stored():
    agent = make_agent("multi_td3", n_heads=10, mask_prob=0.3)
    fill(agent, n=500)
    masks = agent.buffer._arrays["mask"][:500]
    assert set(np.unique(masks)) <= {0.0, 1.0}
    assert abs(masks.mean() - 0.3) < 0.03
    assert len({tuple(m) for m in masks}) > 100  # drawn per transition, not shared


# --- DDPG and DBDDPG -------------------------------------------------------------------------------
def test_ddpg_target():
    agent = make_agent("ddpg")
    fill(agent)
    batch = sample_batch(agent)
    y = agent.compute_target(batch)  # [1, B]
    for b in range(8):
        q = q_late(agent.critic_target, 0, batch.next_obs[b], actor_head(agent.actor_target, 0, batch.next_obs[b]))
        torch.testing.assert_close(y[0, b], batch.reward[b] + agent.cfg.gamma * (1 - batch.terminated[b]) * q, rtol=1e-5, atol=1e-5)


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
    net_b = __import__("copy").deepcopy(net_a)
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


@pytest.mark.parametrize("name", ["ddpg", "td3", "dbddpg", "multi_td3"])
def test_termination_drops_bootstrap_truncation_keeps_it(name):
    agent = make_agent(name)
    fill(agent)
    batch = sample_batch(agent)
    ones, zeros = torch.ones_like(batch.terminated), torch.zeros_like(batch.terminated)
    y_term = agent.compute_target(batch._replace(terminated=ones))
    torch.testing.assert_close(y_term, batch.reward.expand_as(y_term))  # y = r
    y_trunc = agent.compute_target(batch._replace(terminated=zeros))  # a truncated transition is stored as not terminated
    assert (y_trunc - batch.reward).abs().min() > 0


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
    assert Batch._fields == ("obs", "action", "reward", "next_obs", "terminated", "mask")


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
    net_b = __import__("copy").deepcopy(net_a)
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
    import copy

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
    from algorithms.base import LeanAdam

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
