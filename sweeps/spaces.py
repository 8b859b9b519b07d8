"""Search spaces as data: one yaml file per sweep in `harness/conf/sweep/`, looked up by its name (RL Zoo's sampler
registry, with the samplers written as yaml instead of functions). A space turns an Optuna trial into Hydra overrides.

A space file holds:

    title: Potential penalty beta (Multi-TD3, N = 5)     the report's title
    help: Multi-TD3 N=5, beta log-uniform ...             its paragraph in `python -m sweeps --help`
    base: [algo=multi_td3, algo.n_heads=5]                the overrides every trial starts from
    key: algo.beta                                        the config key swept
    float: {low: 1.0e-9, high: 1.0e-2, log: true}         exactly one of float: / int: (sampled by TPE, with step:)
                                                          or grid: [1, 2, 5] (each point once, in order, never pruned)
    first: [{value: 0.0, label: no penalty}]              values tried before any sampled one (may lie outside the range)
    range_option: --beta-range                            the option that sets low and high on the command line
    pruner: median                                        median | none (default: median; a grid is never pruned)
    axis: {label: beta (log scale), scale: log, references: [{value: 1.0e-6, label: "paper: ..."}]}

A sweep named on the command line is a file of that folder, or the path of such a file anywhere.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import OmegaConf

from algorithms.config import ConfigError
from harness.config import CONF_DIR, group_files

SPACE_DIR = CONF_DIR / "sweep"  # the shipped sweeps (a HARNESS_EXTRA_CONF folder may add its own sweep/)
KINDS = ("float", "int", "grid")
PRUNERS = ("median", "none")


def _number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def _suggest_float(trial, name: str, d: dict):
    return trial.suggest_float(name, d["low"], d["high"], log=d["log"])


def _suggest_int(trial, name: str, d: dict):
    return trial.suggest_int(name, d["low"], d["high"], log=d["log"], step=d["step"])


def _suggest_grid(trial, name: str, d: dict):
    return trial.suggest_categorical(name, list(d["values"]))


SUGGEST = {"float": _suggest_float, "int": _suggest_int, "grid": _suggest_grid}


@dataclass(frozen=True)
class Space:
    """One sweep: the key it sets, how its values are drawn, and how its report draws them."""

    name: str
    title: str
    key: str  # the config key swept, e.g. algo.beta
    base: tuple[str, ...]  # overrides every trial starts from
    kind: str  # float | int | grid
    dist: dict  # float/int: low, high, log (int: step); grid: values
    first: tuple = ()  # values enqueued before any sampling
    labels: dict = field(default_factory=dict)  # first value -> what it means (the report's legend)
    range_option: str | None = None
    pruner: str = "median"
    help: str = ""
    axis: dict = field(default_factory=dict)  # label, scale (log | linear), references [(value, label)]
    source: str = ""  # the yaml file it was read from

    @property
    def param(self) -> str:
        """The Optuna parameter and the report's column: the key's last part (algo.beta -> beta)."""
        return self.key.rsplit(".", 1)[-1]

    @property
    def grid(self) -> tuple | None:
        return tuple(self.dist["values"]) if self.kind == "grid" else None

    @property
    def fixed_attr(self) -> str:
        """The user attribute that carries an enqueued value outside the sampled range (beta = 0 of a log range)."""
        return f"fixed_{self.param}"

    @property
    def enqueue_attrs(self) -> tuple[str, ...]:
        """The user attributes that choose a point, carried when an interrupted trial is queued again."""
        return (self.fixed_attr,)

    def identity(self) -> dict:
        """What defines the trials (stored with the study, compared when it is continued or reported)."""
        return {"key": self.key, "base": list(self.base), "kind": self.kind, "dist": {k: _plain(v) for k, v in self.dist.items()},
                "first": list(self.first)}

    def initial_points(self) -> list[dict]:
        """Trials enqueued when the study is created, as {"params": ..., "user_attrs": ...} each."""
        return [{"params": {}, "user_attrs": {self.fixed_attr: v}} for v in self.first]

    def grid_points(self, n_trials: int) -> list[dict]:
        """A grid's first `n_trials` points (enqueued on every launch, so a grown study gets the rest)."""
        return [{"params": {self.param: v}, "user_attrs": {}} for v in (self.grid or ())[:n_trials]]

    def suggest(self, trial) -> tuple[object, list[str]]:
        """(the swept value, the overrides of this trial)."""
        if self.fixed_attr in trial.user_attrs:
            value = trial.user_attrs[self.fixed_attr]
        else:
            value = SUGGEST[self.kind](trial, self.param, self.dist)
        trial.set_user_attr(self.param, value)
        return value, [f"{self.key}={value!r}"]

    def describe(self) -> str:
        """One line of what is swept, for the report."""
        d = self.dist
        if self.kind == "grid":
            text = f"the grid {', '.join(f'{v:g}' for v in d['values'])}, each point once"
        else:
            what = {"float": "uniform", "int": "whole numbers"}[self.kind] + (f" in steps of {d['step']}" if d.get("step", 1) != 1 else "")
            text = f"{'log-' if d['log'] else ''}{what} over [{d['low']:g}, {d['high']:g}]"
        first = f"; first tried: {', '.join(f'{v:g}' for v in self.first)}" if self.first else ""
        return f"`{self.key}`, {text}{first}"

    def with_range(self, low: float, high: float) -> Space:
        """The space with the range its `range_option` gave on the command line."""
        option = self.range_option or "the range"
        if self.kind == "grid":
            raise ConfigError(f"{option}: the {self.name} sweep is a grid; it has no range")
        log = self.dist["log"]
        ok = 0 < low < high < math.inf if log else -math.inf < low < high < math.inf
        if self.kind == "int":
            ok = ok and float(low).is_integer() and float(high).is_integer()
            low, high = int(low), int(high)
        if not ok:
            allowed = "0 < low < high < inf (a log-uniform range" if log else "low < high, both finite (a uniform range"
            first = f"; {self.param} = {', '.join(f'{v:g}' for v in self.first)} is always tried first" if self.first else ""
            raise ConfigError(f"{option}={low:g} {high:g}: allowed is {allowed}{first})")
        return dataclasses.replace(self, dist={**self.dist, "low": type(self.dist["low"])(low), "high": type(self.dist["high"])(high)})


def _plain(v):
    return list(v) if isinstance(v, tuple) else v


# --- reading a space file -----------------------------------------------------------------------------------------
def space_names() -> list[str]:
    """The sweeps `python -m sweeps NAME` knows: the yaml files of harness/conf/sweep and of each HARNESS_EXTRA_CONF's sweep/."""
    return sorted(group_files("sweep"))


def space_path(name: str) -> Path:
    """The yaml file of sweep `name`: a file of the sweep folder, or a path to a .yaml file."""
    if name in space_names():
        return group_files("sweep")[name]
    known = f"known are {', '.join(space_names())}, or the path of a space .yaml file"
    if name.endswith((".yaml", ".yml")):
        if Path(name).is_file():
            return Path(name)
        raise ConfigError(f"sweep={name!r}: no such file; {known}")
    raise ConfigError(f"sweep={name!r}: unknown sweep; {known}")


def _read(path: Path) -> dict:
    try:
        raw = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    except Exception as e:  # unreadable yaml: one line naming the file
        raise ConfigError(f"{path}: not a readable space file ({type(e).__name__}: {str(e).splitlines()[0][:160]})") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: a space file is a mapping of title, base, key and one of {', '.join(KINDS)}")
    return raw


def _grid(d, where: str) -> dict:
    if not isinstance(d, list) or not d or not all(_number(v) for v in d) or len(set(d)) != len(d):
        raise ConfigError(f"{where}: grid: allowed is a list of distinct numbers, e.g. [1, 2, 5]")
    return {"values": tuple(d)}


RANGE_FIELDS = {"float": {"low", "high", "log"}, "int": {"low", "high", "log", "step"}}
RANGE_RULE = {"float": "low < high, both > 0 with log: true", "int": "whole numbers, low < high, both > 0 with log: true"}


def _range_ok(kind: str, dist: dict) -> bool:
    values = [v for k, v in dist.items() if k != "log"]
    if not all(map(_number, values)) or (kind == "int" and not all(isinstance(v, int) for v in values)):
        return False
    return dist["low"] < dist["high"] and (dist["low"] > 0 or not dist["log"])


def _range(kind: str, d, where: str) -> dict:
    """float: {low, high, log}; int: the same with step."""
    if not isinstance(d, dict) or not {"low", "high"} <= set(d) or set(d) - RANGE_FIELDS[kind]:
        raise ConfigError(f"{where}: {kind}: allowed fields are {', '.join(sorted(RANGE_FIELDS[kind]))} (low and high required)")
    dist = {"low": d["low"], "high": d["high"], "log": bool(d.get("log", False))}
    dist.update({"step": d.get("step", 1)} if kind == "int" else {})
    if not _range_ok(kind, dist):
        raise ConfigError(f"{where}: {kind}: low={dist['low']!r}, high={dist['high']!r}: allowed is {RANGE_RULE[kind]}")
    if kind == "float":
        dist["low"], dist["high"] = float(dist["low"]), float(dist["high"])
    return dist


def _distribution(raw: dict, where: str) -> tuple[str, dict]:
    kinds = [k for k in KINDS if k in raw]
    if len(kinds) != 1:
        raise ConfigError(f"{where}: give exactly one of {', '.join(KINDS)} (found {', '.join(kinds) or 'none'})")
    kind = kinds[0]
    return kind, _grid(raw[kind], where) if kind == "grid" else _range(kind, raw[kind], where)


def _first(raw: dict, where: str) -> tuple[tuple, dict]:
    values, labels = [], {}
    for item in raw.get("first") or []:
        value, label = (item.get("value"), item.get("label")) if isinstance(item, dict) else (item, None)
        if not _number(value):
            raise ConfigError(f"{where}: first: {item!r}: allowed is a number or {{value: NUMBER, label: TEXT}}")
        values.append(value)
        if label:
            labels[value] = str(label)
    return tuple(values), labels


def _axis(raw: dict, where: str, kind: str, dist: dict) -> dict:
    axis = dict(raw.get("axis") or {})
    scale = axis.get("scale", "log" if kind != "grid" and dist.get("log") else "linear")
    if scale not in ("log", "linear"):
        raise ConfigError(f"{where}: axis.scale={scale!r}: allowed are log, linear")
    refs = axis.get("references") or []
    if not all(isinstance(r, dict) and _number(r.get("value")) for r in refs):
        raise ConfigError(f"{where}: axis.references: allowed is a list of {{value: NUMBER, label: TEXT}}")
    return {"label": str(axis.get("label", raw["key"])), "scale": scale, "references": tuple((r["value"], str(r.get("label", ""))) for r in refs)}


FIELDS = ("title", "help", "base", "key", *KINDS, "first", "range_option", "pruner", "axis")


def _key_and_base(raw: dict, where: str) -> tuple[str, tuple[str, ...]]:
    unknown = sorted(set(raw) - set(FIELDS))
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {', '.join(unknown)}; allowed are {', '.join(FIELDS)}")
    key = raw.get("key")
    if not isinstance(key, str) or not key or "=" in key or key.startswith(("+", "~")):
        raise ConfigError(f"{where}: key: allowed is a config key, e.g. algo.beta")
    base = raw.get("base") or []
    if not isinstance(base, list) or not all(isinstance(o, str) and "=" in o for o in base):
        raise ConfigError(f"{where}: base: allowed is a list of key=value overrides, e.g. [algo=multi_td3, algo.n_heads=5]")
    return key, tuple(base)


def _pruner_and_option(raw: dict, where: str, kind: str) -> tuple[str, str | None]:
    pruner = raw.get("pruner", "none" if kind == "grid" else "median")
    if pruner not in PRUNERS:
        raise ConfigError(f"{where}: pruner={pruner!r}: allowed are {', '.join(PRUNERS)}")
    option = raw.get("range_option")
    if option is not None and (kind == "grid" or not isinstance(option, str) or not option.startswith("--")):
        raise ConfigError(f"{where}: range_option={option!r}: allowed is an option name such as --beta-range, for a float or int space")
    return pruner, option


def load_space(path: Path, name: str | None = None) -> Space:
    """The space in `path`, checked whole: a mistake is one line naming the file and the field."""
    raw, where = _read(path), str(path)
    key, base = _key_and_base(raw, where)
    kind, dist = _distribution(raw, where)
    pruner, option = _pruner_and_option(raw, where, kind)
    first, labels = _first(raw, where)
    return Space(name=name or Path(path).stem, title=str(raw.get("title", key)), key=key, base=base, kind=kind, dist=dist,
                 first=first, labels=labels, range_option=option, pruner=pruner, help=str(raw.get("help", "")),
                 axis=_axis(raw, where, kind, dist), source=where)


def get_space(name: str, value_range: tuple[float, float] | None = None) -> Space:
    """The space of sweep `name` (a name of the sweep folder or a path), with its range replaced where one is given."""
    space = load_space(space_path(name))
    return space.with_range(*value_range) if value_range is not None else space


def range_options() -> dict[str, str]:
    """option -> sweep name, for the sweep folder's spaces that declare one (the command line offers each)."""
    found = {}
    for name in space_names():
        try:
            option = OmegaConf.load(space_path(name)).get("range_option")
        except Exception:  # a broken file is reported when its sweep is chosen, not by every other sweep
            continue
        if isinstance(option, str) and option.startswith("--"):
            found[option] = name
    return found
