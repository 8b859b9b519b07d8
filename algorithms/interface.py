"""The `Agent` interface as data: every member of an algorithm that the harness uses, what it uses it for, and the two
checks that refuse an algorithm lacking one, each in one line naming the member.

- `check_class`, when a class registers (`algorithms.register`; the shipped four when the registry is built): the class
  members, which exist before any agent does.
- `check_agent`, when `algorithms.make` has built an agent (before any training): the instance attributes that
  `__init__` must leave, above all the `actor` that `evaluate` reads.

The tables are the list that docs/extending.md#the-agent-interface prints, and tests/test_agent_interface.py checks both
ways: that harness/ and sweeps/ use no member of an agent outside them, and that each check refuses a class or an agent
that lacks each member.
"""

from __future__ import annotations

import dataclasses
import inspect

from .base import Agent, CommonConfig
from .config import ConfigError

WHERE = "docs/extending.md#the-agent-interface"

# Class members an algorithm must define: what the harness does with each.
TO_IMPLEMENT = {
    "name": "a string: algo=NAME, the registry's key, agent.pt's algorithm",
    "Config": "its hyperparameters: a dataclass subclassing algorithms.base.CommonConfig (the shared keys), checked against "
              "the yaml by make_config",
    "actor_layout": "a staticmethod or classmethod, config -> (actor heads, shared hidden layers): the memory check before "
                    "any work (memory_bytes)",
    "greedy_action": "one state's evaluation action [S] -> [A], no noise: every evaluation episode (act(obs, explore=False))",
    "train_step": "one gradient step from a sampled minibatch, returning its detached scalar metrics: update()",
    "networks": "every network by name (<name>_target: the target copy of <name>): agent.pt, evaluate, the checkpoint",
    "optimizers": "every optimiser by name: the resume checkpoint (state_dict)",
}

# Implemented by Agent; an algorithm may override them (same signature).
PROVIDED = {
    "act": "act(obs, explore): the training loop's and every evaluation's action, as a float32 array in the bounds",
    "train_action": "the training action before exploration noise (default: greedy_action; a stochastic policy samples here)",
    "random_action": "a uniform warm-up action from the agent's own generator (the first start_steps steps)",
    "store": "store(obs, action, reward, next_obs, terminated): one transition into the replay buffer",
    "update": "one gradient step at the agent's precision (train_step under autocast for bf16); its metrics go to metrics.csv",
    "begin_episode": "called at every episode start (Multi-TD3 draws its Thompson head)",
    "state_dict": "everything a resume needs (networks, optimisers, generators, buffer, extra_state): checkpoint.pt",
    "load_state_dict": "the inverse of state_dict: a resume",
    "extra_state": "the state beyond the networks that acting needs (tensors, numbers, strings): agent.pt and checkpoint.pt",
    "load_extra_state": "the inverse of extra_state",
    "memory_bytes": "memory_bytes(config, obs_dim, act_dim): bytes by part, for the memory check (from actor_layout, "
                    "critic_members, extra_activations, bootstrapped)",
    "critic_members": "critics in the ensemble, for memory_bytes (default 2, TD3's twin critics)",
    "extra_activations": "values an update keeps beyond the hidden layers' activations, for memory_bytes (default 0)",
    "adds_exploration_noise": "whether act adds Gaussian noise to train_action (from stochastic_policy and exploration_noise)",
}

# Class attributes with a default in Agent: (allowed values, what reads them).
FLAGS = {
    "bootstrapped": ("True or False", "each transition gets Bernoulli(mask_prob) mask bits per head (Config needs n_heads, "
                                      "mask_prob)"),
    "greedy_rule": ("None or a string", "how a greedy action picks among heads, as evaluate prints it (None: one actor)"),
    "stochastic_policy": ("True or False", "True: train_action samples from the policy's own distribution, and act adds no "
                                           "Gaussian noise on top unless exploration_noise is True"),
    "exploration_noise": ("None, True or False", "Gaussian noise N(0, expl_noise * max_action) on the training action; "
                                                 "None: unless stochastic_policy"),
}
_FLAG_OK = {"bootstrapped": lambda v: isinstance(v, bool), "greedy_rule": lambda v: v is None or isinstance(v, str),
            "stochastic_policy": lambda v: isinstance(v, bool), "exploration_noise": lambda v: v is None or isinstance(v, bool)}

# Attributes an agent has once built: set by Agent.__init__ (call it first), except `actor` and `precision`.
INSTANCE = {
    "actor": "set by the algorithm's __init__: n_heads (an int >= 1) and act_one(obs [S]) -> [n_heads, A], each head's "
             "greedy action (evaluate --head)",
    "cfg": "the typed config (the training loop and profile read its shared keys)",
    "device": "the torch device the agent computes on (evaluate moves each state there)",
    "obs_dim": "the observation's length",
    "act_dim": "the action's length",
    "buffer": "the replay buffer: size, capacity, observations() (visits.npz)",
    "precision": "fp32 or bf16, set by algorithms.make",
}
ACTOR = {"n_heads": "an int >= 1, the actor's heads", "act_one": "act_one(obs [S]) -> [n_heads, A], each head's greedy action"}
BUFFER = ("size", "capacity", "observations")

ARGUMENTS = ("obs_dim", "act_dim", "action_low", "action_high", "config", "seed", "device")  # __init__'s, in this order


def _missing(cls: type) -> list[str]:
    """Members the class lacks: a name or Config not set, an abstract method not implemented, a method set to a non-callable."""
    missing = [m for m in ("name", "Config") if getattr(cls, m, None) is None]
    abstract = set(getattr(cls, "__abstractmethods__", ()))
    missing += [m for m in [*TO_IMPLEMENT, *PROVIDED] if m not in ("name", "Config") and (m in abstract or not callable(getattr(cls, m, None)))]
    return missing


def _config_problem(cls: type) -> str | None:
    config = cls.Config
    if not (isinstance(config, type) and dataclasses.is_dataclass(config) and issubclass(config, CommonConfig)):
        return f"Config={config!r}: allowed is a dataclass subclassing algorithms.base.CommonConfig (the shared keys)"
    keys = {f.name for f in dataclasses.fields(config)}
    if cls.bootstrapped and not {"n_heads", "mask_prob"} <= keys:
        return f"bootstrapped = True: its Config {config.__qualname__} needs the keys n_heads and mask_prob"
    return None


def _value_problems(cls: type) -> list[str]:
    problems = [] if isinstance(cls.name, str) and cls.name else [f"name={cls.name!r}: allowed is a non-empty string"]
    problems += [f"{flag}={getattr(cls, flag)!r}: allowed is {FLAGS[flag][0]}" for flag, ok in _FLAG_OK.items() if not ok(getattr(cls, flag))]
    config = _config_problem(cls)
    problems += [config] if config else []
    try:
        inspect.signature(cls).bind(*ARGUMENTS)
    except (TypeError, ValueError):
        problems.append(f"__init__{inspect.signature(cls)}: allowed is __init__(self, {', '.join(ARGUMENTS)})")
    return problems


def check_class(cls) -> None:
    """Refuse, in one line naming the member, a class that lacks a member of the Agent interface or sets one wrongly."""
    if not isinstance(cls, type) or not issubclass(cls, Agent):
        raise ConfigError(f"algorithms.register({cls!r}): allowed is an algorithms.Agent subclass with a name ({WHERE})")
    missing = _missing(cls)
    if missing:
        what = "; ".join(f"{m}: {TO_IMPLEMENT.get(m) or PROVIDED[m]}" for m in missing)
        raise ConfigError(f"algorithms.register({cls.__qualname__}): lacks {', '.join(missing)} of the Agent interface ({what}; {WHERE})")
    problems = _value_problems(cls)
    if problems:
        raise ConfigError(f"algorithms.register({cls.__qualname__}): {'; '.join(problems)} ({WHERE})")


def _actor_missing(actor) -> list[tuple[str, str]]:
    n_heads = getattr(actor, "n_heads", None)
    missing = [] if isinstance(n_heads, int) and not isinstance(n_heads, bool) and n_heads >= 1 else [("actor.n_heads", ACTOR["n_heads"])]
    return missing + ([] if callable(getattr(actor, "act_one", None)) else [("actor.act_one", ACTOR["act_one"])])


def _buffer_missing(buffer) -> list[tuple[str, str]]:
    return [(f"buffer.{m}", INSTANCE["buffer"]) for m in BUFFER
            if not hasattr(buffer, m) or (m == "observations" and not callable(buffer.observations))]


def _agent_missing(agent: Agent) -> list[tuple[str, str]]:
    """(member, what it is) for each instance attribute the agent lacks."""
    missing = [(m, what) for m, what in INSTANCE.items() if not hasattr(agent, m)]
    if hasattr(agent, "actor"):
        missing += _actor_missing(agent.actor)
    if hasattr(agent, "buffer"):
        missing += _buffer_missing(agent.buffer)
    return missing


def check_agent(agent: Agent) -> None:
    """Refuse, in one line naming the member, an agent whose `__init__` left an attribute of the interface unset."""
    missing = _agent_missing(agent)
    if missing:
        cls = type(agent).__qualname__
        what = "; ".join(f"{m}: {w}" for m, w in missing)
        raise ConfigError(f"algo={agent.name!r}: the agent {cls}.__init__ built has no {', '.join(m for m, _ in missing)} "
                          f"({what}; {WHERE})")
