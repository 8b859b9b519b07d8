"""The Agent interface is explicit (algorithms/interface.py): the harness uses no member of an agent that it does not
declare, a class lacking one is refused when it registers and an agent lacking one when it is built (each in one line
naming the member), and a stochastic policy gets no Gaussian exploration noise on top of its own unless it asks.

The plugins here are registered by the `registry` fixture, which restores the registry afterwards: a name left behind
would change what other tests see as the registry (tests/test_structure.py compares it with a fresh process's)."""

from __future__ import annotations

import ast
import copy
import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import algorithms
from algorithms import interface
from algorithms.base import Agent, CommonConfig
from algorithms.config import ConfigError
from algorithms.td3 import TD3

from .conftest import ACT_DIM, OBS_DIM, algo_config, box, clean_env, make_agent

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "extending.md"
SHIPPED = ("ddpg", "td3", "dbddpg", "multi_td3")


@pytest.fixture
def registry():
    """algorithms.REGISTRY, restored to what it held when the test ends."""
    saved = dict(algorithms.REGISTRY)
    yield algorithms.REGISTRY
    algorithms.REGISTRY.clear()
    algorithms.REGISTRY.update(saved)


def doc_block(header: str) -> str:
    """The python block of docs/extending.md that starts with `# <header>`."""
    (block,) = [b for b in re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S) if b.startswith(f"# {header}\n")]
    return block


def exec_block(header: str) -> dict:
    namespace: dict = {"__name__": header.removesuffix(".py")}
    exec(compile(doc_block(header), str(DOC), "exec"), namespace)
    return namespace


# --- the harness uses what the interface declares, and nothing else --------------------------------------------------
CLASS_MEMBERS = {*interface.TO_IMPLEMENT, *interface.PROVIDED, *interface.FLAGS}
AGENT_MEMBERS = CLASS_MEMBERS | set(interface.INSTANCE)
# Uses of an undeclared member still to remove, each in a file another change owns: (file, what, member). The set may
# only shrink: a new use fails the test, and so does a fixed one left here.
PENDING: set = set()  # members the harness still reads undeclared (none: train.save_visits reads buffer.observations())


def _is_agent(node: ast.AST) -> bool:
    """`agent` or `<anything>.agent`: how harness/ and sweeps/ name an agent."""
    return (isinstance(node, ast.Name) and node.id == "agent") or (isinstance(node, ast.Attribute) and node.attr == "agent")


def _is_class(node: ast.AST) -> bool:
    """`REGISTRY[...]`, `registry[...]`, `algorithms.get(...)`: an algorithm class."""
    if isinstance(node, ast.Subscript):
        target = node.value
        return (isinstance(target, ast.Name) and target.id in ("REGISTRY", "registry")) or (isinstance(target, ast.Attribute) and target.attr == "REGISTRY")
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get"
            and isinstance(node.func.value, ast.Name) and node.func.value.id == "algorithms")


def _aliases(tree: ast.AST) -> dict[str, str]:
    """Names bound to an agent's actor or buffer (`buffer = self.agent.buffer`): name -> "actor" or "buffer"."""
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Attribute) and _is_agent(node.value.value):
            if node.value.attr in ("actor", "buffer"):
                out.update({t.id: node.value.attr for t in node.targets if isinstance(t, ast.Name)})
    return out


def _kind(node: ast.AST, aliases: dict[str, str]) -> str | None:
    if _is_agent(node):
        return "agent"
    if _is_class(node):
        return "class"
    if isinstance(node, ast.Attribute) and node.attr in ("actor", "buffer") and _is_agent(node.value):
        return node.attr
    if isinstance(node, ast.Name) and node.id in aliases:
        return aliases[node.id]
    return None


def uses(source: str) -> set[tuple[str, str]]:
    """(what, member) for every attribute read on an agent ("agent"), its class ("class"), its actor or its buffer."""
    tree = ast.parse(source)
    aliases = _aliases(tree)
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            kind = _kind(node.value, aliases)
            if kind is not None:
                found.add((kind, node.attr))
    return found


def undeclared(found: set[tuple[str, str]]) -> set[tuple[str, str]]:
    allowed = {"agent": AGENT_MEMBERS, "class": CLASS_MEMBERS, "actor": set(interface.ACTOR), "buffer": set(interface.BUFFER)}
    return {(kind, m) for kind, m in found if m not in allowed[kind]}


def test_the_scan_finds_every_kind_of_use():
    source = ("def f(self, agent, registry):\n    agent.act(obs); self.agent.actor.n_heads; registry[n].memory_bytes\n"
              "    buffer = self.agent.buffer\n    buffer._arrays; agent.nope; algorithms.get(n).Config; algorithms.REGISTRY[n].oops\n")
    found = uses(source)
    assert {("agent", "act"), ("actor", "n_heads"), ("class", "memory_bytes"), ("buffer", "_arrays"), ("class", "Config")} <= found
    assert undeclared(found) == {("buffer", "_arrays"), ("agent", "nope"), ("class", "oops")}


def test_harness_and_sweeps_use_no_member_of_an_agent_that_the_interface_does_not_declare():
    found = set()
    for package in ("harness", "sweeps"):
        for path in sorted((ROOT / package).rglob("*.py")):
            found |= {(str(path.relative_to(ROOT)), kind, m) for kind, m in undeclared(uses(path.read_text()))}
    assert sorted(found - PENDING) == [], "declare these in algorithms/interface.py (and on Agent), or use a declared member"
    assert sorted(PENDING - found) == [], "fixed: remove these from PENDING so that they cannot come back"


def test_every_declared_member_is_on_agent_and_the_abstract_ones_are_the_ones_to_implement():
    for member in {*interface.PROVIDED, *interface.FLAGS}:
        assert callable(getattr(Agent, member)) if member in interface.PROVIDED else hasattr(Agent, member), member
    assert Agent.__abstractmethods__ == set(interface.TO_IMPLEMENT) - {"name", "Config"}
    assert {"name", "Config", "actor"} <= set(Agent.__annotations__)
    with pytest.raises(TypeError, match="abstract"):
        Agent(OBS_DIM, ACT_DIM, -np.ones(ACT_DIM), np.ones(ACT_DIM), None, 0)


def test_the_shipped_four_meet_the_interface():
    assert set(SHIPPED) <= set(algorithms.REGISTRY)
    for name in SHIPPED:
        interface.check_class(algorithms.get(name))
        interface.check_agent(make_agent(name))  # algorithms.make ran it too


def test_the_buffers_observations_are_what_was_stored_as_a_read_only_view():
    from .conftest import fill

    agent = make_agent("td3", buffer_size=50)
    fill(agent, 30)
    obs = agent.buffer.observations()
    assert obs.shape == (30, OBS_DIM) and not obs.flags.writeable
    assert np.array_equal(obs, agent.buffer.state_dict()["obs"])
    fill(agent, 40, seed=1)  # the storage stays writable (the view alone is read-only); the ring wraps: all 50 slots held
    assert np.array_equal(agent.buffer.observations(), agent.buffer.state_dict()["obs"]) and len(agent.buffer.observations()) == 50
    assert np.shares_memory(obs, agent.buffer.observations())  # a view of the storage, not a copy


# --- a class that lacks a member is refused when it registers ----------------------------------------------------------
def plain(**members) -> type:
    """The page's algorithm on Agent alone (tiny_ddpg.py), as a class named `plain` with `members` set, or removed where
    the value is `...` (registering the block itself is left to the `registry` fixture to undo)."""
    tiny = exec_block("tiny_ddpg.py")["TinyDDPG"]
    body = {k: v for k, v in vars(tiny).items() if k not in ("__dict__", "__weakref__", "_abc_impl", "__abstractmethods__")}
    body = {**body, "name": "plain", **members}
    return type("Plain", (Agent,), {k: v for k, v in body.items() if v is not ...})


def refusal(cls) -> str:
    before = dict(algorithms.REGISTRY)
    with pytest.raises(ConfigError) as e:
        algorithms.register(cls)
    assert dict(algorithms.REGISTRY) == before  # nothing registered
    message = str(e.value)
    assert "\n" not in message and message.startswith("algorithms.register(")
    return message


def test_a_complete_plugin_registers(registry):
    cls = plain()
    assert algorithms.register(cls) is cls and registry["plain"] is cls


@pytest.mark.parametrize("member", sorted(set(interface.TO_IMPLEMENT) - {"name", "Config"}))
def test_a_class_without_a_member_to_implement_is_refused_naming_it(member, registry):
    message = refusal(plain(**{member: ...}))
    assert re.search(rf"lacks {member} of the Agent interface \({member}: ", message), message


@pytest.mark.parametrize("member", ["name", "Config"])
def test_a_class_without_a_name_or_config_is_refused_naming_it(member, registry):
    assert f"lacks {member} of the Agent interface" in refusal(plain(**{member: ...}))


@pytest.mark.parametrize("member", sorted(interface.PROVIDED))
def test_a_class_that_replaces_a_provided_method_by_a_non_callable_is_refused_naming_it(member, registry):
    assert f"lacks {member} of the Agent interface" in refusal(plain(**{member: None}))


@pytest.mark.parametrize("setting, named", [
    ({"name": ""}, "name='': allowed is a non-empty string"),
    ({"bootstrapped": 1}, "bootstrapped=1: allowed is True or False"),
    ({"greedy_rule": 4}, "greedy_rule=4: allowed is None or a string"),
    ({"stochastic_policy": "yes"}, "stochastic_policy='yes': allowed is True or False"),
    ({"exploration_noise": 0.1}, "exploration_noise=0.1: allowed is None, True or False"),
    ({"Config": dict}, "Config=<class 'dict'>: allowed is a dataclass subclassing algorithms.base.CommonConfig"),
    ({"bootstrapped": True}, "bootstrapped = True: its Config TinyDDPGConfig needs the keys n_heads and mask_prob"),
    ({"__init__": lambda self, config, seed: None}, "allowed is __init__(self, obs_dim, act_dim, action_low, action_high, config, seed, device)"),
])
def test_a_class_member_of_the_wrong_kind_is_refused_naming_it(setting, named, registry):
    assert named in refusal(plain(**setting))


def test_what_is_not_an_agent_class_is_refused(registry):
    for thing in (TD3(OBS_DIM, ACT_DIM, -np.ones(ACT_DIM), np.ones(ACT_DIM), algorithms.make_config("td3", algo_config("td3")), 0),
                  dict, "td3"):
        assert "allowed is an algorithms.Agent subclass" in refusal(thing)


HALF_PLUGIN = """
import algorithms
from algorithms.base import Agent
from algorithms.td3 import TD3Config


@algorithms.register
class Half(Agent):  # a subclass of algorithms.Agent, and nothing more than its four obvious methods
    name, Config = "half", TD3Config

    def greedy_action(self, obs): ...

    def train_step(self): ...

    def networks(self): return {}

    def optimizers(self): return {}
"""


def test_a_plugin_named_in_algorithms_plugins_that_lacks_a_member_stops_a_command_in_one_line(tmp_path):
    """As a user meets it: `python -m harness train` with the plugin's module in ALGORITHMS_PLUGINS exits 2 before any
    file, with one line naming the member (not a traceback after training, as `memory_bytes` gave before)."""
    (tmp_path / "half_plugin.py").write_text(HALF_PLUGIN)
    run_dir = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "harness", "train", "algo=td3", "env=pendulum", "budget=smoke", f"run_dir={run_dir}"],
                         cwd=tmp_path, env=clean_env(PYTHONPATH=f"{tmp_path}:{ROOT}", ALGORITHMS_PLUGINS="half_plugin"),
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and not run_dir.exists(), res.stderr[-2000:]
    assert res.stderr.startswith("error: algorithms.register(Half): lacks actor_layout of the Agent interface (actor_layout: ")
    assert len(res.stderr.strip().splitlines()) == 1


# --- an agent whose __init__ leaves a member unset is refused when it is built -----------------------------------------
def _built_without(member: str, registry) -> type:
    def __init__(self, *args):
        TD3.__init__(self, *args)
        head, _, attr = member.partition(".")
        if attr:
            setattr(self, head, copy.copy(getattr(self, head)))
            if attr in vars(getattr(self, head)):
                delattr(getattr(self, head), attr)
            else:  # a method of its class: hide it behind a non-callable
                setattr(getattr(self, head), attr, None)
        else:
            delattr(self, head)

    cls = type("Forgetful", (TD3,), {"name": "forgetful", "__init__": __init__})
    return algorithms.register(cls)


@pytest.mark.parametrize("member", [*sorted(interface.INSTANCE), "actor.n_heads", "actor.act_one",
                                    *(f"buffer.{m}" for m in interface.BUFFER)])
def test_an_agent_built_without_a_member_is_refused_naming_it(member, registry):
    _built_without(member, registry)
    if member == "precision":  # algorithms.make sets it after __init__: only an agent built by hand lacks it
        agent = registry["forgetful"](OBS_DIM, ACT_DIM, -np.ones(ACT_DIM), np.ones(ACT_DIM), algorithms.make_config("td3", algo_config("td3")), 0)
        with pytest.raises(ConfigError) as e:
            interface.check_agent(agent)
    else:
        with pytest.raises(ConfigError) as e:
            algorithms.make("forgetful", box(OBS_DIM), box(ACT_DIM), algo_config("td3"), 0)
    message = str(e.value)
    assert "\n" not in message and message.startswith(f"algo='forgetful': the agent Forgetful.__init__ built has no {member} ("), message


def test_an_actor_with_a_head_count_that_is_not_a_whole_number_is_refused(registry):
    def __init__(self, *args):
        TD3.__init__(self, *args)
        self.actor.n_heads = 1.0

    algorithms.register(type("Forgetful", (TD3,), {"name": "forgetful", "__init__": __init__}))
    with pytest.raises(ConfigError, match=r"has no actor.n_heads \(actor.n_heads: an int >= 1"):
        algorithms.make("forgetful", box(OBS_DIM), box(ACT_DIM), algo_config("td3"), 0)


# --- exploration noise: a deterministic policy gets it, a stochastic one only when it asks -------------------------------
def _act_and_own(agent, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """(act(obs, explore=True), the training action from the same generator states, whether act drew from `rng`)."""
    rng_state, gen_state = copy.deepcopy(agent.rng.bit_generator.state), agent.noise_gen.get_state()
    acted = agent.act(obs, explore=True)
    drew = agent.rng.bit_generator.state != rng_state
    after = agent.noise_gen.get_state()
    agent.noise_gen.set_state(gen_state)
    with torch.inference_mode():
        own = agent.train_action(torch.as_tensor(obs, dtype=torch.float32)).numpy()
    assert torch.equal(agent.noise_gen.get_state(), after)  # train_action drew what act drew
    agent.rng.bit_generator.state = rng_state
    return acted, own, drew


def _gaussian(agent, own: np.ndarray) -> np.ndarray:
    """What act adds to `own` with the agent's rng as it was: N(0, expl_noise * max_action), then the bounds."""
    noisy = own + agent.rng.normal(0.0, agent.cfg.expl_noise * agent._max_action_np)
    return np.clip(noisy, agent._low_np, agent._high_np).astype(np.float32)


OBS = np.linspace(-1.0, 1.0, OBS_DIM).astype(np.float32)


@pytest.mark.parametrize("name", SHIPPED)
def test_the_shipped_algorithms_still_get_gaussian_noise_on_their_training_action(name):
    agent = make_agent(name, expl_noise=0.3)
    agent.begin_episode()
    assert agent.adds_exploration_noise() and not agent.stochastic_policy
    acted, own, drew = _act_and_own(agent, OBS)
    assert drew and np.array_equal(acted, _gaussian(agent, own)) and not np.array_equal(acted, own)


def test_a_stochastic_policy_gets_no_gaussian_noise_on_top_of_its_own_sample(registry):
    exec_block("sampled_td3.py")
    agent = algorithms.make("sampled_td3", box(OBS_DIM, -10, 10), box(ACT_DIM, -2, 2), algo_config("td3", expl_noise=0.3), 0)
    assert agent.stochastic_policy and not agent.adds_exploration_noise()
    acted, own, drew = _act_and_own(agent, OBS)
    assert not drew and np.array_equal(acted, own)  # its own sample, and no random number drawn for Gaussian noise
    assert not np.array_equal(acted, agent.act(OBS, explore=False))  # the sample is not the greedy action
    assert np.array_equal(agent.act(OBS, explore=False), agent.act(OBS, explore=False))


def test_a_stochastic_policy_that_asks_for_gaussian_noise_gets_it(registry):
    sampled = exec_block("sampled_td3.py")["SampledTD3"]
    asking = algorithms.register(type("AskingTD3", (sampled,), {"name": "asking_td3", "exploration_noise": True}))
    agent = algorithms.make("asking_td3", box(OBS_DIM, -10, 10), box(ACT_DIM, -2, 2), algo_config("td3", expl_noise=0.3), 0)
    assert asking.adds_exploration_noise()
    acted, own, drew = _act_and_own(agent, OBS)
    assert drew and np.array_equal(acted, _gaussian(agent, own))


def test_the_outside_reference_names_no_gaussian_noise_for_a_stochastic_policy(registry):
    """The MountainCar report says which Gaussian noise each variant's agent adds: the config's expl_noise for a shipped
    algorithm (and SB3's TD3), none for a stochastic plugin that explores by its own sampling, expl_noise again once it asks."""
    from harness.report.explore import _added_noise

    sampled = exec_block("sampled_td3.py")["SampledTD3"]
    algorithms.register(type("AskingTD3", (sampled,), {"name": "asking_td3", "exploration_noise": True}))
    assert _added_noise({"name": "td3", "expl_noise": 0.1}) == 0.1
    assert _added_noise({"name": "sb3_td3", "expl_noise": 0.1}) == 0.1
    assert _added_noise({"name": "sampled_td3", "expl_noise": 0.3}) is None
    assert _added_noise({"name": "asking_td3", "expl_noise": 0.3}) == 0.3


@pytest.mark.parametrize("stochastic, asks, adds", [(False, None, True), (True, None, False), (True, True, True),
                                                    (False, False, False), (True, False, False), (False, True, True)])
def test_who_gets_gaussian_noise(stochastic, asks, adds):
    cls = type("Flagged", (TD3,), {"stochastic_policy": stochastic, "exploration_noise": asks})
    assert cls.adds_exploration_noise() is adds


# --- the docs -------------------------------------------------------------------------------------------------------------
def test_the_docs_list_every_member_of_the_interface_the_shared_keys_and_copies_from():
    text = DOC.read_text()
    section = text[text.index("### The Agent interface"):text.index("### An algorithm on Agent alone")]
    for member in [*interface.TO_IMPLEMENT, *interface.PROVIDED, *interface.FLAGS, *interface.INSTANCE,
                   *(f"actor.{m}" for m in interface.ACTOR), *interface.BUFFER]:
        assert re.search(rf"`{re.escape(member)}[`(]", section), member
    for key in (f.name for f in dataclasses.fields(CommonConfig)):
        assert f"`{key}`" in section, key
    assert "`copies_from: [" in text and "nothing in `harness/` names an algorithm" not in text.lower()


def test_the_algorithm_written_on_agent_alone_trains_and_evaluates_every_head(registry, tmp_path, monkeypatch, capsys):
    """The page's block on Agent alone, registered here, with the yaml the page describes: a smoke run trains, resumes
    nothing, writes agent.pt, and `evaluate --head all` replays its head (what the harness needs of `actor`)."""
    from harness import config as harness_config
    from harness.__main__ import main
    from harness.train import run_trial

    exec_block("tiny_ddpg.py")
    (tmp_path / "conf" / "algo").mkdir(parents=True)
    (tmp_path / "conf" / "algo" / "tiny_ddpg.yaml").write_text("defaults:\n  - ddpg\n  - _self_\nname: tiny_ddpg\n")
    monkeypatch.setenv("HARNESS_EXTRA_CONF", str(tmp_path / "conf"))
    run_dir = tmp_path / "run"
    cfg = harness_config.load(["algo=tiny_ddpg", "env=pendulum", "budget=smoke", "progress=false", "algo.hidden=[16,16]",
                               "algo.buffer_size=1000", f"run_dir={run_dir}"])
    run_trial(cfg)
    assert (run_dir / "agent.pt").exists()
    assert main(["evaluate", str(run_dir), "--head", "all", "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert "tiny_ddpg on Pendulum-v1" in out and "head 0" in out and "greedy" in out
