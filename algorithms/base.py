"""The one interface every algorithm implements (`Agent`), and the thin off-policy core they share.

The core owns what is the same for all four algorithms (docs/method.md#common-to-all-algorithms): the replay buffer and
its bootstrap masks, the trial's random generators, Gaussian exploration noise clipped to the bounds, coupled L2
regularisation and save/load. An algorithm is its networks, its `update` and its action selection.

`Agent` declares every member the harness uses: the abstract ones an algorithm must implement, the ones the core
implements for it, and the instance attributes its `__init__` must leave (`actor`, an `Actor`; the core's `cfg`,
`device`, `buffer` ...). `algorithms.interface` lists them with what each is for, refuses a class that lacks one when it
registers, and an agent whose `__init__` left one unset when it is built.
"""

from __future__ import annotations

import copy
import dataclasses
from abc import ABC, abstractmethod
from typing import Any, ClassVar, Protocol

import numpy as np
import torch
from torch import nn

from .buffer import ReplayBuffer
from .config import positive, spec, unit_open_closed
from .lean_adam import LeanAdam, optimizer_step


def _hidden_ok(v: list[int]) -> bool:
    return len(v) >= 1 and all(h >= 1 for h in v)


@dataclasses.dataclass(frozen=True)
class CommonConfig:
    """Hyperparameters every algorithm has (paper Sec. 4.1; docs/method.md#hyperparameters)."""

    hidden: list[int] = spec("a list of widths >= 1, e.g. [256, 256]", _hidden_ok, "hidden layer widths")
    gamma: float = spec("a number in [0, 1]", lambda v: 0 <= v <= 1, "discount factor")
    tau: float = unit_open_closed("Polyak factor of the target networks")
    actor_lr: float = positive(doc="actor Adam learning rate")
    critic_lr: float = positive(doc="critic Adam learning rate")
    expl_noise: float = spec("a number >= 0", lambda v: v >= 0, "exploration noise std, times max_action (none is added to a "
                             "stochastic policy's own unless its class asks: `Agent.adds_exploration_noise`)")
    l2: float = spec("a number >= 0", lambda v: v >= 0, "coupled L2 coefficient: loss += l2 * sum ||w||^2")
    batch_size: int = positive("a whole number >= 1", "minibatch size")
    buffer_size: int = positive("a whole number >= 1", "replay capacity (transitions)")


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per head: sum_b m_bk v_kb / max(1, sum_b m_bk), each head's mean over its bootstrap subset (a head with an
    empty subset gets 0 and no gradient). `values [K, B]`, `mask [B, K]` -> `[K]`."""
    m = mask.T
    return (m * values).sum(1) / m.sum(1).clamp(min=1.0)


def _autocast_on(device_type: str) -> bool:
    try:
        return torch.is_autocast_enabled(device_type)
    except TypeError:  # torch < 2.4 takes no device type
        return torch.is_autocast_enabled() if device_type == "cuda" else torch.is_autocast_cpu_enabled()


def adam(params, lr: float, l2: float) -> torch.optim.Adam:
    """Adam on `loss + l2 * sum ||w||^2` (coupled L2, as a Keras kernel regulariser, not AdamW;
    docs/method.md#coupled-l2-regularisation).

    The gradient of that term is `2 * l2 * w`, which is exactly what Adam's (coupled) `weight_decay`
    adds to each gradient before the moment estimates; tests check the equivalence.
    """
    return LeanAdam(params, lr=lr, weight_decay=2.0 * l2, fused=True)


def estimate_bytes(obs_dim: int, act_dim: int, hidden: list[int], batch: int, buffer: int, actor_heads: int = 1,
                   shared_layers: int = 0, masks: int = 1, critic_members: int = 2, extra_activations: int = 0) -> dict[str, float]:
    """Bytes an agent of this shape allocates, by part (float32 throughout), for a check before any work:
    - the replay buffer, preallocated as `ReplayBuffer` does: per transition obs, next_obs, action, reward, terminated
      and `masks` bootstrap-mask values (exact);
    - the networks: actor (shared layers once, the others per head) and critic ensemble, each with its target copy,
      gradients and Adam's two moments (5 copies);
    - one update's activations: the batch through every hidden layer of every actor head and critic member, kept for
      the backward pass, plus `extra_activations` values of the algorithm's own."""
    def mlp(widths: list[int], copies: int, shared: int = 0) -> int:
        return sum((w_in * w_out + w_out) * (1 if i < shared else copies) for i, (w_in, w_out) in enumerate(zip(widths, widths[1:])))

    actor = mlp([obs_dim, *hidden, act_dim], actor_heads, shared_layers)
    critic = mlp([obs_dim + act_dim, *hidden, 1], critic_members)
    activations = 3 * batch * sum(hidden) * (actor_heads + critic_members) + extra_activations
    return {"replay buffer": 4.0 * buffer * (2 * obs_dim + act_dim + 2 + masks), "networks": 4.0 * 5 * (actor + critic),
            "one update's activations": 4.0 * activations}


class Actor(Protocol):
    """What the harness reads of an agent's `actor` (`harness.evaluate`: `--head`, one head's greedy episodes)."""

    n_heads: int  # actor heads; 1 for a one-actor algorithm

    def act_one(self, obs: torch.Tensor) -> torch.Tensor:
        """Every head's action for one state `[S] -> [n_heads, A]`, in the bounds, no noise, no autograd."""
        ...


class Agent(ABC):
    """The interface every algorithm implements; `algorithms.interface` lists each member and what the harness does with it.

    To implement: `name`, `Config` (a dataclass subclass of `CommonConfig`), `actor_layout`, `greedy_action`, `train_step`,
    `networks`, `optimizers`, and an `actor` (an `Actor`) set in `__init__`, which takes the arguments below and calls
    `super().__init__` first. Implemented here, and overridable: `act`, `train_action`, `random_action`, `store`,
    `update`, `begin_episode`, `state_dict` / `load_state_dict`, `extra_state` / `load_extra_state`, `memory_bytes`,
    `critic_members`, `extra_activations`."""

    name: ClassVar[str]
    Config: ClassVar[type]
    bootstrapped: ClassVar[bool] = False  # heads train on Bernoulli(mask_prob) subsets (config: n_heads, mask_prob)
    greedy_rule: ClassVar[str | None] = None  # how a greedy action picks among several heads, as `evaluate` prints it; None: one actor
    stochastic_policy: ClassVar[bool] = False  # True: `train_action` samples from the policy's own distribution
    exploration_noise: ClassVar[bool | None] = None  # Gaussian noise on the training action; None: unless stochastic_policy

    actor: Actor  # set by the algorithm's __init__

    @classmethod
    def adds_exploration_noise(cls) -> bool:
        """Whether `act(obs, explore=True)` adds N(0, expl_noise * max_action) to `train_action`: a deterministic policy
        gets it; a stochastic one (`stochastic_policy = True`) explores by its own sampling and gets none on top, unless
        its class asks (`exploration_noise = True`)."""
        return (not cls.stochastic_policy) if cls.exploration_noise is None else bool(cls.exploration_noise)

    @staticmethod
    @abstractmethod
    def actor_layout(config) -> tuple[int, int]:
        """(actor heads, shared hidden layers) for `config` (typed, or the `algo` keys as attributes): what the memory
        check counts, before any agent is built."""

    @staticmethod
    def critic_members(config) -> int:
        """Critics in the ensemble (the TD3 family's twin critics by default)."""
        return 2

    @classmethod
    def extra_activations(cls, config) -> int:
        """Values an update keeps beyond the hidden layers' activations (none by default)."""
        return 0

    @classmethod
    def memory_bytes(cls, config, obs_dim: int, act_dim: int) -> dict[str, float]:
        """What a trial of this algorithm with `config` (its typed config) allocates, by part (`estimate_bytes`): for the
        harness's memory check before any work; never used in training."""
        heads, shared = cls.actor_layout(config)
        return estimate_bytes(obs_dim, act_dim, [int(h) for h in config.hidden], int(config.batch_size), int(config.buffer_size),
                              heads, shared, config.n_heads if cls.bootstrapped else 1, cls.critic_members(config),
                              cls.extra_activations(config))

    def __init__(self, obs_dim: int, act_dim: int, action_low: np.ndarray, action_high: np.ndarray,
                 config: Any, seed: int, device: str | torch.device = "cpu"):
        self.cfg, self.device = config, torch.device(device)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        init_seq, sample_seq, noise_seq, host_seq = np.random.SeedSequence(seed).spawn(4)
        self.init_gen = torch.Generator().manual_seed(int(init_seq.generate_state(1, np.uint64)[0]))
        self.sample_gen = torch.Generator().manual_seed(int(sample_seq.generate_state(1, np.uint64)[0]))
        self.noise_gen = torch.Generator(self.device).manual_seed(int(noise_seq.generate_state(1, np.uint64)[0]))
        self.rng = np.random.default_rng(host_seq)  # exploration noise, bootstrap masks, Thompson head
        self.action_low = torch.as_tensor(action_low, dtype=torch.float32, device=self.device)
        self.action_high = torch.as_tensor(action_high, dtype=torch.float32, device=self.device)
        self.max_action = (self.action_high - self.action_low) / 2  # half the range, per dimension
        self._low_np, self._high_np = np.asarray(action_low, np.float32), np.asarray(action_high, np.float32)
        self._max_action_np = (self._high_np - self._low_np) / 2
        self.n_masks = config.n_heads if self.bootstrapped else 1  # bootstrap mask bits per transition
        self.buffer = ReplayBuffer(config.buffer_size, obs_dim, act_dim, self.n_masks, self.device)
        self.updates = 0  # gradient steps taken (critic updates)
        self.precision = "fp32"  # or "bf16"; set by `algorithms.make`

    # --- to implement -----------------------------------------------------------------------------
    @abstractmethod
    def greedy_action(self, obs: torch.Tensor) -> torch.Tensor:
        """Evaluation action for one state `[S] -> [A]`, no noise (a stochastic policy: its mean or mode)."""

    def train_action(self, obs: torch.Tensor) -> torch.Tensor:
        """Data-collection action before noise; by default the greedy one. A stochastic policy samples here, from the
        agent's own generators (`rng`, `noise_gen`), so that a trial stays a pure function of its seed."""
        return self.greedy_action(obs)

    @abstractmethod
    def train_step(self) -> dict[str, torch.Tensor]:
        """One gradient step from a sampled minibatch; returns detached scalar metrics (metrics.csv's columns)."""

    @abstractmethod
    def networks(self) -> dict[str, nn.Module]:
        """Every network by name. `<name>_target` is the target copy of `<name>`: agent.pt keeps `<name>` only and loads it
        into both."""

    @abstractmethod
    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Every optimiser by name (the resume checkpoint keeps their state)."""

    # --- shared behaviour -------------------------------------------------------------------------
    def begin_episode(self) -> None:
        """Called at every episode start (Multi-TD3 draws its Thompson head here); nothing by default."""
        return None

    def bootstrap_mask(self) -> np.ndarray:
        """Mask bits for a new transition, drawn when it is stored: m ~ Bernoulli(p)^K for a bootstrapped algorithm
        (head k trains on it where m_k = 1); a single 1 otherwise (every transition, and no random number drawn)."""
        if not self.bootstrapped:
            return np.ones(1, np.float32)
        return (self.rng.random(self.cfg.n_heads) < self.cfg.mask_prob).astype(np.float32)

    def autocast(self):
        """`precision = bf16`: the updates' matmuls in bfloat16 (AMX CPUs, GPUs); weights, optimiser state and
        losses stay fp32. Acting stays fp32: for one state per call, casting the weights costs more than it saves."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.precision == "bf16")

    def update(self) -> dict[str, torch.Tensor]:
        """One gradient step (`train_step`) at the agent's precision."""
        if self.precision == "fp32" and not _autocast_on(self.device.type):
            return self.train_step()  # no autocast context to enter and leave (one would only disable autocast)
        with self.autocast():
            return self.train_step()

    @torch.inference_mode()
    def act(self, obs: np.ndarray, explore: bool) -> np.ndarray:
        """`explore=True`: training action + N(0, expl_noise * max_action), clipped to the bounds (a stochastic policy:
        its own sample, with no noise on top unless its class asks, `adds_exploration_noise`)."""
        obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        action = (self.train_action(obs_t) if explore else self.greedy_action(obs_t)).cpu().numpy()
        if explore and self.cfg.expl_noise > 0 and self.adds_exploration_noise():
            action = action + self.rng.normal(0.0, self.cfg.expl_noise * self._max_action_np)
            action = np.clip(action, self._low_np, self._high_np)
        return action.astype(np.float32, copy=False)  # a fresh array either way (the noise sum, or a new tensor's memory)

    def random_action(self) -> np.ndarray:
        """Uniform warm-up action from the agent's own generator."""
        return self.rng.uniform(self._low_np, self._high_np).astype(np.float32)

    def store(self, obs, action, reward: float, next_obs, terminated: bool) -> None:
        self.buffer.add(obs, action, reward, next_obs, terminated, self.bootstrap_mask())

    def state_dict(self) -> dict:
        return {
            "networks": {k: v.state_dict() for k, v in self.networks().items()},
            "optimizers": {k: v.state_dict() for k, v in self.optimizers().items()},
            "generators": {k: getattr(self, k).get_state() for k in ("init_gen", "sample_gen", "noise_gen")},
            "rng": self.rng.bit_generator.state,
            "buffer": self.buffer.state_dict(),
            "extra": self.extra_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        for k, v in self.networks().items():
            v.load_state_dict(state["networks"][k])
        for k, v in self.optimizers().items():  # deepcopy: Optimizer.load_state_dict would alias the tensors
            v.load_state_dict(copy.deepcopy(state["optimizers"][k]))
        for k, v in state["generators"].items():
            getattr(self, k).set_state(v)
        self.rng.bit_generator.state = state["rng"]
        self.buffer.load_state_dict(state["buffer"])
        self.load_extra_state(state["extra"])

    def extra_state(self) -> dict:
        return {"updates": self.updates}

    def load_extra_state(self, state: dict) -> None:
        self.updates = state["updates"]

    @staticmethod
    def step_on(loss: torch.Tensor, optimizer: torch.optim.Optimizer) -> None:
        """One optimiser step on `loss` w.r.t. the parameters `optimizer` updates, and only those. Autograd then
        skips the weight gradients of every other network on the path (the critic under an actor loss), which a
        plain `loss.backward()` would compute and throw away, and no `zero_grad` is needed: the gradients are
        assigned, not accumulated (bitwise what `zero_grad(set_to_none=True); loss.backward()` leaves there)."""
        params = []
        for group in optimizer.param_groups:
            for p in group["params"]:
                if p.requires_grad:
                    params.append(p)
                else:
                    p.grad = None  # a frozen parameter takes no step (zero_grad would have cleared it too)
        grads = torch.autograd.grad(loss, params, allow_unused=True)
        for p, g in zip(params, grads):
            if g is not None and g.stride() != p.stride():  # the fused kernel reads raw memory: the parameter's layout,
                g = torch.empty_strided(p.shape, p.stride(), dtype=g.dtype, device=g.device).copy_(g)  # as backward() stores it
            p.grad = g
        optimizer_step(optimizer)
