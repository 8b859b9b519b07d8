"""Compose and check a run's configuration (Hydra config groups), before any work starts.

Every check raises `ConfigError` with one line naming the key, the value and what is allowed.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import difflib
import math
import os
import re
from pathlib import Path

import yaml
from hydra import compose, initialize_config_module
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

import algorithms
from algorithms.config import ConfigError, from_mapping, positive, spec

CONF_DIR = Path(__file__).parent / "conf"
GROUPS = ("algo", "env", "budget")
# The env group's keys, each with where it goes: a key not listed here would be written to config.yaml but never
# reach the environment (`make_env` takes the id alone), so it is refused.
ENV_KEYS = {"id": "the Gymnasium id", "name": "the short name in run folders and reports",
            "success": "which episode end counts as a success (terminated or is_success; harness.success)",
            "solved": "when a run counts as solved, and whether a solved run may stop (fraction, stop_after_greedy_successes)"}

# `min` for budget-dependent defaults in conf/ (an env's warm-up never longer than its budget's: env/pendulum.yaml)
OmegaConf.register_new_resolver("min", lambda *values: min(values), replace=True)
# `mul` for steps counted in episodes of a fixed length (env/deep_sea_*.yaml: episodes x depth)
OmegaConf.register_new_resolver("mul", lambda *values: math.prod(values), replace=True)


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Run-level keys of `conf/config.yaml` and the rules they obey."""

    seed: int = spec("a whole number in [0, 2^32)", lambda v: 0 <= v < 2**32)
    run_dir: str = spec("a path")
    total_steps: int = positive("a whole number >= 1")
    start_steps: int = spec("a whole number >= 0", lambda v: v >= 0)
    eval_every: int = positive("a whole number >= 1")
    eval_episodes: int = positive("a whole number >= 1")
    checkpoint_every: int = spec("a whole number >= 0 (0 = off)", lambda v: v >= 0)
    log_every: int = positive("a whole number >= 1")
    device: str = spec("cpu, cuda, cuda:<index> or auto", lambda v: re.fullmatch(r"cpu|auto|cuda(:\d+)?", v) is not None)
    precision: str = spec("fp32 or bf16", lambda v: v in ("fp32", "bf16"))
    threads: int = positive("a whole number >= 1")
    progress: bool = spec("true or false")
    logger: str = spec("none, or tensorboard once installed (pip install -e '.[tensorboard]')",
                       lambda v: v == "none" or v == "tensorboard" and __import__("importlib.util").util.find_spec(v) is not None)


EXTRA_CONF = "HARNESS_EXTRA_CONF"  # folders laid out like harness/conf (algo/, env/, experiment/, ...), separated by ':'
CONF_GROUPS_FROM_EXTRA = ("algo", "env", "sweep")  # the folders of HARNESS_EXTRA_CONF that may add options (sweep: `python -m sweeps NAME`)


def conf_dirs() -> tuple[Path, ...]:
    """The shipped `harness/conf`, then each folder of `HARNESS_EXTRA_CONF`."""
    extra = [Path(p) for p in os.environ.get(EXTRA_CONF, "").split(":") if p]
    return (CONF_DIR, *extra)


def yaml_problem(e: yaml.YAMLError) -> str:
    """A YAML parser's error as a few words and where: `expected ',' or ']' (line 2, column 7)`."""
    mark = getattr(e, "problem_mark", None)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    return f"{getattr(e, 'problem', None) or str(e).splitlines()[0]}{where}"


def load_yaml(path: Path, what: str = "a mapping of keys to values"):
    """A config file of a conf folder (shipped or HARNESS_EXTRA_CONF's) as a DictConfig: one `ConfigError` line naming the
    file, where it breaks and what is allowed when it is not YAML, or not a mapping. Every config file a command reads
    is read through here (or Hydra's compose, whose YAML errors `_compose` words the same way)."""
    from omegaconf import ListConfig

    try:
        loaded = OmegaConf.load(path)
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {yaml_problem(e)}; allowed is {what}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: unreadable ({getattr(e, 'strerror', None) or type(e).__name__})") from None
    if isinstance(loaded, ListConfig) or not isinstance(loaded, DictConfig):
        raise ConfigError(f"{path}: holds a list, not a mapping; allowed is {what}")
    return loaded


def conf_files(folder: str, from_extra: bool = True) -> dict[str, Path]:
    """Every yaml of `folder` (algo, env, sweep, experiment, reference ...) by name: the shipped ones, then those of
    HARNESS_EXTRA_CONF's folders (`from_extra`); a name that two folders define is refused in one line naming both
    files, never silently shadowed, whatever the kind of file."""
    files: dict[str, Path] = {}
    for root in conf_dirs() if from_extra else (CONF_DIR,):
        for path in sorted((root / folder).glob("*.yaml")):
            if path.stem in files:
                raise ConfigError(f"{EXTRA_CONF}: {path} defines {folder} {path.stem!r}, which {files[path.stem]} already defines; "
                                  "rename one")
            files[path.stem] = path
    return files


def group_files(group: str) -> dict[str, Path]:
    """Every option of a config group (name -> its yaml): the shipped ones, then those of HARNESS_EXTRA_CONF's folders
    (algo, env and sweep only); a name that two folders define is refused, not silently shadowed."""
    return conf_files(group, from_extra=group in CONF_GROUPS_FROM_EXTRA)


def group_options(group: str) -> list[str]:
    return sorted(group_files(group))


def check_budget(budget: str) -> None:
    """`--budget` of reproduce and sweeps: one line naming the known budgets."""
    if budget not in group_options("budget"):
        raise ConfigError(f"--budget={budget!r}: unknown budget; known are {', '.join(group_options('budget'))}")


def env_alias_for(value: str) -> list[str]:
    """`env=<alias>` picks conf/env/<alias>.yaml; `env=<gym id>` picks the file with that id, else `gym`."""
    if value in group_options("env"):
        return [f"env={value}"]
    for name in group_options("env"):
        env = load_yaml(group_files("env")[name], "an env option: a mapping with env: {id: ...}").get("env")
        if isinstance(env, DictConfig) and env.get("id") == value:
            return [f"env={name}"]
    return ["env=gym", f"env.id={value}"]


def override_key(override: str) -> str:
    """The key an override sets, whatever its spelling: `key=v`, `+key=v`, `++key=v`, `~key` or `~key=v`."""
    return override.split("=", 1)[0].lstrip("+~")


def refuse_owned(overrides: list[str], owned: dict[str, tuple[str, str | None]]) -> None:
    """Refuse an override of a key that a command sets itself (per trial, per grid point): it would silently replace
    what the command and its report say. `owned`: key -> (who sets it and the option to use, a value that may be
    given anyway because it is the one the command sets, or None). A key ending in `.` owns every key below it."""
    for o in overrides:
        key = override_key(o)
        value = o.split("=", 1)[1] if "=" in o and not o.startswith("~") else None
        match = owned.get(key) or next((why for k, why in owned.items() if k.endswith(".") and key.startswith(k)), None)
        if match is None:
            continue
        reason, same = match
        if same is not None and value is not None and value.strip().lower() == same:
            continue
        raise ConfigError(f"{o}: {reason}; remove the override")


def unreadable_override(override: str) -> bool:
    """True when Hydra's override grammar cannot read `override` (unquoted, a value with a non-ASCII letter, say)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        OverridesParser.create().parse_overrides([override])
    except HydraException:
        return True
    return False


def _lexer_hint(overrides: list[str]) -> str | None:
    """The override Hydra's grammar cannot read unquoted, with how to quote it."""
    for o in overrides:
        if unreadable_override(o):
            key, _, value = o.partition("=")
            return (f"{o}: Hydra cannot read this value unquoted (a character outside its grammar, e.g. a non-ASCII letter); "
                    f"quote it: '{key}=\"{value}\"'")
    return None


def _split(overrides: list[str]) -> tuple[list[str], list[str]]:
    groups, values = [], []
    for o in overrides:
        if "=" not in o:
            raise ConfigError(f"{o!r}: expected key=value (e.g. seed=1, algo.batch_size=128)")
        key, value = o.split("=", 1)
        if key.lstrip("+~") in GROUPS:
            if key == "env":
                groups += env_alias_for(value)
            elif value not in group_options(key):
                raise ConfigError(_unknown_option(key, value))
            else:
                groups.append(o)
        else:
            values.append(o)
    return groups, values


def _unknown_option(group: str, value: str) -> str:
    """Why `group=value` names no option: an algorithm registered by a plugin with no yaml is said to be just that."""
    known = f"known are {', '.join(group_options(group))}"
    if group == "algo" and value in algorithms.REGISTRY:
        folders = ", ".join(str(d / "algo") for d in conf_dirs()[1:]) or f"a folder named in {EXTRA_CONF}"
        return (f"algo={value!r}: registered ({algorithms.PLUGINS}) but has no config yaml, so its keys have no values; add "
                f"algo/{value}.yaml (name: {value} and every key of its Config) to {folders} (docs/extending.md); {known}")
    return f"{group}={value!r}: unknown {group}; {known}"


def _compose(overrides: list[str]) -> DictConfig:
    try:
        extra = [f"file://{d.resolve()}" for d in conf_dirs()[1:]]
        search = [f"hydra.searchpath=[{','.join(extra)}]"] if extra else []  # HARNESS_EXTRA_CONF's algo/ and env/ options
        with initialize_config_module("harness.conf", version_base="1.3"):
            return compose("config", overrides=[*search, *overrides])
    except yaml.YAMLError as e:  # a config file of a conf folder that is not YAML: the file, where, and what is allowed
        mark = getattr(e, "problem_mark", None)
        raise ConfigError(f"{getattr(mark, 'name', 'a config file')}: not valid YAML: {yaml_problem(e)}; allowed is a mapping "
                          "of keys to values") from None
    except (HydraException, OmegaConfBaseException) as e:
        first = str(e).strip().splitlines()[0]
        if "LexerNoViableAlt" in first or "token recognition error" in first:
            raise ConfigError(_lexer_hint(overrides) or first) from None
        raise ConfigError(first) from None


def unknown_key_problem(base: DictConfig, key: str, leaf_only: bool = True) -> str | None:
    """Why `key` is not a value of the composed config `base` (None if it is): a misspelt key names the nearest real one
    (Hydra's own message is a paragraph); with `leaf_only`, a group of keys (`algo`) is not a value either."""
    parent, _, leaf = key.rpartition(".")
    node = OmegaConf.select(base, parent) if parent else base
    if not isinstance(node, DictConfig) or leaf not in node.keys():  # keys(): `in` is False for a key whose value is ???
        known = sorted(node.keys()) if isinstance(node, DictConfig) else []
        close = difflib.get_close_matches(leaf, known, n=1)
        hint = f"did you mean {parent + '.' if parent else ''}{close[0]}? " if close else ""
        return f"{key}: unknown key; {hint}allowed here are {', '.join(map(str, known))}"
    if leaf_only and isinstance(OmegaConf.select(node, leaf, throw_on_missing=False), DictConfig):
        return f"{key}: a group of keys, not a value; allowed are the keys in it: {', '.join(f'{key}.{k}' for k in node[leaf].keys())}"
    return None


def _check_keys(base: DictConfig, values: list[str]) -> None:
    for o in values:
        key = o.split("=", 1)[0]
        if key.startswith(("+", "~")):
            continue
        problem = unknown_key_problem(base, key, leaf_only=False)
        if problem is not None:
            raise ConfigError(problem)


def load(overrides: list[str]) -> DictConfig:
    """Compose `conf/config.yaml` with command-line overrides and check every value. No side effects.

    Composed once, and every key checked against what was composed: Hydra itself takes keys the config does not have
    (`hydra.run.dir=...`, then ignored) and list items (`algo.hidden.0=5`), both refused here. Only where Hydra refuses
    the overrides are the groups composed alone, to name an unknown key's nearest real one (Hydra's message is a paragraph)."""
    groups, values = _split(overrides)
    try:
        cfg = _compose(groups + values)
    except ConfigError:
        if values:
            _check_keys(_compose(groups), values)
        raise
    _check_keys(cfg, values)
    validate(cfg)
    return cfg


def validate(cfg: DictConfig) -> None:
    """All checks that need no work: run keys, the algorithm's schema, the env id."""
    try:
        container = OmegaConf.to_container(cfg, resolve=True)
    except OmegaConfBaseException as e:
        raise ConfigError(str(e).strip().splitlines()[0]) from None
    run = {k: v for k, v in container.items() if k not in ("algo", "env", "budget")}
    if run.get("run_dir") is None:
        run["run_dir"] = ""
    run = from_mapping(RunConfig, run, prefix="", exclude=())
    if run.start_steps >= run.total_steps:
        raise ConfigError(f"start_steps={run.start_steps}: not below total_steps={run.total_steps}, so the agent would act at random "
                          "throughout and never update; allowed is start_steps < total_steps")
    check_device(run.device)
    if run.run_dir:
        from .layout import check_path

        check_path(Path(run.run_dir), "run_dir")
    from .outside_config import OUTSIDE_ALGOS, check_config  # here, not at the top: its schema imports torch (TD3Config)

    name = container["algo"]["name"]
    if name in OUTSIDE_ALGOS:
        check_config(container["algo"])
    else:
        algorithms.make_config(name, container["algo"])
    env = container["env"]
    unknown = sorted(set(env) - set(ENV_KEYS))
    if unknown:
        raise ConfigError(f"env.{unknown[0]}: not passed to the environment (the env is made from its id alone); "
                          f"allowed env keys are {', '.join(ENV_KEYS)}")
    from .envs import check_env_id, check_env_spaces
    from .success import solved_rule, success_rule

    success_rule(container)
    solved_rule(container)

    check_env_id(env["id"], tuple(o for o in group_options("env") if o != "gym"))  # gym: the file behind env=<any id>
    obs_dim, act_dim = check_env_spaces(env["id"])
    check_memory(container["algo"], obs_dim, act_dim, run.device)


_ELSEWHERE = contextvars.ContextVar("trials_run_elsewhere", default=False)


@contextlib.contextmanager
def trials_run_elsewhere():
    """While inside, configs are checked for a machine other than this one (a Slurm job's node): the device's existence and
    this machine's free memory are not checked here (the job's `mem_gb` is, `harness.backends.Slurm.check_trials`, and the
    trial checks its device on its node before any work)."""
    token = _ELSEWHERE.set(True)
    try:
        yield
    finally:
        _ELSEWHERE.reset(token)


def check_device(device: str) -> None:
    """A CUDA device must exist here, index included (cuda:7 on a one-GPU machine), before any work (unless the trials run
    elsewhere: `trials_run_elsewhere`)."""
    if not device.startswith("cuda") or _ELSEWHERE.get():
        return
    import torch

    if not torch.cuda.is_available():
        raise ConfigError(f"device={device!r}: no CUDA device is available here; use device=cpu")
    count, index = torch.cuda.device_count(), int(device.partition(":")[2] or 0)
    if index >= count:
        raise ConfigError(f"device={device!r}: this machine has {count} CUDA device(s); allowed are cpu, cuda, "
                          + ", ".join(f"cuda:{i}" for i in range(count)))


# What `check_memory` measures a key against when it names the key that asks for too much: the shipped TD3's sizes.
_REFERENCE = {"buffer_size": 1_000_000, "n_heads": 1, "hidden": [256, 256], "batch_size": 256}


def memory_need(algo: dict, obs_dim: int, act_dim: int) -> dict[str, float]:
    """Bytes a trial allocates, by part: the algorithm's own estimate (`Agent.memory_bytes`, from its shape: actor heads,
    critic members, bootstrap masks), exact for the replay buffer, which dominates every shipped config. An algorithm of
    an outside library (not in `algorithms.REGISTRY`) is estimated as one actor on twin critics."""
    from types import SimpleNamespace

    from algorithms.base import estimate_bytes

    registry = algorithms.REGISTRY
    if algo["name"] in registry:
        return registry[algo["name"]].memory_bytes(SimpleNamespace(**algo), obs_dim, act_dim)
    return estimate_bytes(obs_dim, act_dim, [int(h) for h in algo["hidden"]], int(algo["batch_size"]), int(algo["buffer_size"]))


def _gb(n: float) -> str:
    unit, scale = next(((u, f) for u, f in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9)) if n >= f / 10), ("MB", 1e6))
    return f"{n / scale:.3g} {unit}"


def _number(v):
    return int(v) if isinstance(v, float) and v.is_integer() else v


def available_memory() -> float:
    import psutil

    return float(psutil.virtual_memory().available)


def check_memory(algo: dict, obs_dim: int, act_dim: int, device: str = "cpu", copies: int = 1, option: str | None = None) -> None:
    """Refuse, before any work, a trial (or `copies` trials at once, `option` naming what sets their number) that cannot
    fit in this machine's free memory. The message names the key whose size asks for the most: the one that, set back to
    the shipped TD3's size, frees the most. The replay buffer lives in host memory on every device; on a GPU the
    networks and activations are measured against the GPU's free memory."""
    if int(algo["batch_size"]) > int(algo["buffer_size"]):
        raise ConfigError(f"algo.batch_size={_number(algo['batch_size'])}: larger than algo.buffer_size={_number(algo['buffer_size'])} (a batch is drawn from "
                          "the replay buffer); allowed is algo.batch_size <= algo.buffer_size")
    need = memory_need(algo, obs_dim, act_dim)
    compute = need["networks"] + need["one update's activations"]
    checks = [(need["replay buffer"] + (0.0 if device.startswith("cuda") else compute), available_memory, "free memory")]
    if device.startswith("cuda"):
        checks.append((compute, lambda: _gpu_free(device), "free GPU memory"))
    if _ELSEWHERE.get():  # not this machine's memory: the job's (`trials_run_elsewhere`)
        checks = []
    for needed, free, where in checks:
        if needed * copies <= (room := free()):
            continue
        parts = ", ".join(f"{k} {_gb(v)}" for k, v in need.items())
        if option is not None and needed <= room:
            raise ConfigError(f"{option}={copies}: {copies} trials at once need ~{_gb(needed * copies)} ({_gb(needed)} each: {parts}), more "
                              f"than the {_gb(room)} of {where} here; allowed here is {option} <= {max(1, int(room // needed))}")
        culprit = min((k for k in _REFERENCE if k in algo), key=lambda k: sum(memory_need({**algo, k: _REFERENCE[k]}, obs_dim, act_dim).values()))
        allowed = f"lower algo.{culprit}"
        if culprit == "buffer_size" and where == "free memory":
            per = need["replay buffer"] / max(int(algo["buffer_size"]), 1)
            allowed = f"allowed here is algo.buffer_size <= {max(0, int((room / copies - (needed - need['replay buffer'])) // per)):,}"
        raise ConfigError(f"algo.{culprit}={_number(algo[culprit])}: a trial would need ~{_gb(needed * copies)} ({parts}), more than the "
                          f"{_gb(room)} of {where} here; {allowed}")


def _gpu_free(device: str) -> float:
    import torch

    return float(torch.cuda.mem_get_info(torch.device(device))[0])


def to_container(cfg: DictConfig) -> dict:
    return OmegaConf.to_container(cfg, resolve=True)
