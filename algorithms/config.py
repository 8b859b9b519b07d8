"""Typed algorithm configs: the dataclass is the schema, the YAML file is the one source of every value.

Fields carry no defaults on purpose (a number a config cannot reach is a bug); each field names what it
allows, and `from_mapping` turns any violation into one line naming the key, the value and the rule.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Callable, Mapping
from typing import Any


class ConfigError(ValueError):
    """A bad configuration value; the message is one line meant for the user."""


def spec(allowed: str, ok: Callable[[Any], bool] = lambda v: True, doc: str = ""):
    """A dataclass field with its rule: `allowed` is the human text, `ok` the predicate."""
    return dataclasses.field(metadata={"allowed": allowed, "ok": ok, "doc": doc})


def positive(allowed: str = "a number > 0", doc: str = ""):
    return spec(allowed, lambda v: v > 0, doc)


def unit_open_closed(doc: str = ""):
    return spec("a number in (0, 1]", lambda v: 0 < v <= 1, doc)


def _coerce(key: str, value: Any, tp: Any) -> Any:
    """`value` as type `tp` (a list of a type, bool, int, float or str; any other type is taken as given), else one line
    naming `key`, the value and what was expected."""
    if typing.get_origin(tp) is list:
        return _coerce_list(key, value, tp)
    if tp is bool:
        return _coerce_bool(key, value)
    if tp is int:
        return _coerce_int(key, value)
    if tp is float:
        return _coerce_float(key, value)
    if tp is str:
        return _coerce_str(key, value)
    return value


def _coerce_list(key: str, value: Any, tp: Any) -> list:
    (item_tp,) = typing.get_args(tp)
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ConfigError(f"{key}={value!r}: expected a list, e.g. [256, 256]")
    return [_coerce(f"{key}[{i}]", v, item_tp) for i, v in enumerate(value)]


def _coerce_bool(key: str, value: Any) -> bool:
    if isinstance(value, bool):
        return value
    raise ConfigError(f"{key}={value!r}: expected true or false")


def _coerce_int(key: str, value: Any) -> int:
    if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
        raise ConfigError(f"{key}={value!r}: expected a whole number")
    return int(value)


def _coerce_float(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{key}={value!r}: expected a finite number")
    return float(value)


def _coerce_str(key: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{key}={value!r}: expected a string")
    return value


def from_mapping(cls: type, mapping: Mapping[str, Any], prefix: str = "algo", exclude: tuple[str, ...] = ("name",)):
    """Build and check config dataclass `cls` from a plain mapping (e.g. the resolved `algo` group)."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    given = {k: v for k, v in mapping.items() if k not in exclude}
    dotted = (lambda name: f"{prefix}.{name}") if prefix else (lambda name: name)
    unknown = sorted(set(given) - set(fields))
    if unknown:
        raise ConfigError(f"{dotted(unknown[0])}: unknown key; allowed keys are {', '.join(sorted(fields))}")
    missing = sorted(set(fields) - set(given))
    if missing:
        raise ConfigError(f"{dotted(missing[0])}: missing; every value must come from the config file")
    values = {}
    for name, f in fields.items():
        key = dotted(name)
        value = _coerce(key, given[name], hints[name])
        if not f.metadata.get("ok", lambda v: True)(value):
            raise ConfigError(f"{key}={given[name]!r}: allowed is {f.metadata['allowed']}")
        values[name] = value
    return cls(**values)

