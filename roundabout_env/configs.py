"""Typed frozen-dataclass configurations merged recursively from plain dictionaries or ``a.b=value`` text.

One merge for every config of the project (the env's, the sampler's, each IRL method's): a nested dict
updates only the keys it names, values are checked against the fields' type hints (lists become tuples
for tuple fields), the dataclass's own ``__post_init__`` validates the result, and an unknown key or a bad
value raises a :class:`ConfigError` naming its path. :func:`parse_assignments` turns command-line
``--set sampler.speed.n_caps=4`` strings into such a dict, parsing each value to its field's type.
"""
from __future__ import annotations

import dataclasses
import json
import types
import typing
from typing import Any, Literal, Sequence


class ConfigError(ValueError):
    """A bad configuration value: names the key path and what is wrong."""


def merge_config(base: Any, overrides: Any, path: str = "config") -> Any:
    """``base`` (a config dataclass) with ``overrides`` (a dict, or a dataclass of the same type) applied
    recursively; validated."""
    if overrides is None:
        return base
    if dataclasses.is_dataclass(overrides):
        overrides = dataclasses.asdict(overrides)
    if not isinstance(overrides, typing.Mapping):
        raise ConfigError(f"{path}: expected a dict, got {type(overrides).__name__}")
    fields = {f.name: f for f in dataclasses.fields(base)}
    hints = typing.get_type_hints(type(base))
    changes = {}
    for key, value in overrides.items():
        if key not in fields:
            raise ConfigError(f"{path}: unknown key {key!r}; known keys: {', '.join(fields)}")
        current = getattr(base, key)
        where = f"{path}.{key}"
        if dataclasses.is_dataclass(current):
            changes[key] = merge_config(current, value, where)
        elif isinstance(current, dict) and isinstance(value, dict):
            changes[key] = {**current, **value}
        else:
            changes[key] = _coerce(value, hints[key], where)
    try:
        return dataclasses.replace(base, **changes)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    except (ValueError, TypeError) as e:   # a config's own __post_init__ check
        raise ConfigError(f"{path}: {e}") from None


def _coerce(value: Any, hint: Any, where: str) -> Any:
    """Check ``value`` against a field's type hint (lists become tuples for tuple fields)."""
    origin = typing.get_origin(hint)
    if origin is Literal:
        if value not in typing.get_args(hint):
            raise ConfigError(f"{where}: {value!r} is not one of {', '.join(map(repr, typing.get_args(hint)))}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ConfigError:
                pass
        raise ConfigError(f"{where}: {value!r} has the wrong type (expected {hint})")
    if hint is bool:
        if not isinstance(value, (bool,)):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, (int,)) and not (
                isinstance(value, float) and value.is_integer()):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return int(value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if hint is tuple or origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        return tuple(value)
    if hint is dict or origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a dict, got {value!r}")
        return dict(value)
    return value


def parse_value(text: str, hint: Any, where: str) -> Any:
    """A command-line string as a value of type ``hint``: numbers, true/false, none, JSON lists, or
    comma-separated items for tuple fields; anything else stays a string (then checked by the merge)."""
    low = text.strip().lower()
    if hint is str:
        return text
    if low in ("none", "null"):
        return None
    if hint is bool or low in ("true", "false"):
        if low not in ("true", "false"):
            raise ConfigError(f"{where}: expected true or false, got {text!r}")
        return low == "true"
    origin = typing.get_origin(hint)
    if hint is tuple or origin is tuple:
        if text.strip().startswith("["):
            return _json(text, where)
        args = typing.get_args(hint)
        item = args[0] if args else Any
        return [parse_value(t, item, f"{where}[{i}]") for i, t in enumerate(text.split(",")) if t.strip()]
    if text.strip().startswith(("[", "{")):
        return _json(text, where)
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def _json(text: str, where: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{where}: cannot parse {text!r} ({e})") from None


def parse_assignments(assignments: Sequence[str], roots: typing.Mapping[str, Any]) -> dict[str, dict]:
    """``["sampler.speed.n_caps=4", ...]`` as ``{"sampler": {"speed": {"n_caps": 4}}}``, each value parsed
    to its field's type. ``roots`` maps a first name to its config dataclass instance (whose fields type
    the rest of the path), or to None for a free-form mapping (values parsed by their text alone)."""
    out: dict[str, dict] = {}
    for a in assignments:
        if "=" not in a:
            raise ConfigError(f"--set {a!r}: expected KEY.PATH=VALUE")
        key, text = a.split("=", 1)
        parts = [p.strip() for p in key.split(".")]
        if len(parts) < 2 or not all(parts):
            raise ConfigError(f"--set {a!r}: expected a dotted key such as sampler.speed.n_caps")
        if parts[0] not in roots:
            raise ConfigError(f"--set {key}: unknown config {parts[0]!r}; known: {', '.join(roots)}")
        obj, hint = roots[parts[0]], Any
        for i, name in enumerate(parts[1:], 1):
            if obj is None:
                hint = Any
                continue
            if not dataclasses.is_dataclass(obj):
                raise ConfigError(f"--set {key}: {'.'.join(parts[:i])} has no fields")
            names = {f.name for f in dataclasses.fields(obj)}
            if name not in names:
                raise ConfigError(f"--set {key}: unknown field {name!r} of {'.'.join(parts[:i])}; "
                                  f"known: {', '.join(sorted(names))}")
            hint = typing.get_type_hints(type(obj))[name]
            obj = getattr(obj, name)
        node = out
        for name in parts[:-1]:
            node = node.setdefault(name, {})
        node[parts[-1]] = parse_value(text, hint, key)
    return out
