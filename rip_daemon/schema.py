"""Strict conversion of parsed YAML into frozen dataclasses, with key paths in every error.

The dataclass fields are the schema: their type hints say what is accepted, their defaults
what may be omitted, and `metadata` holds bounds (positive, non_negative, max, length).
Unknown keys, wrong types, booleans where numbers belong, NaN and infinities are refused.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, Literal, Union

from hal.errors import SettingError

MAX_LIST_LENGTH = 1000


class ConfigError(SettingError):
    """A config value is wrong; `path` is the dotted key path, `message` what is wrong."""


def _describe(value: Any) -> str:
    if value is None:
        return "nothing"
    if isinstance(value, bool):
        return f"a boolean ({value})"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"the text {shown!r}"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


def number(value: Any, path: str) -> float:
    """A finite real number (int or float, never a boolean)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(path, f"expected a number, got {_describe(value)}")
    try:
        value = float(value)
    except OverflowError:
        raise ConfigError(path, "number too large") from None
    if not math.isfinite(value):
        raise ConfigError(path, f"expected a finite number, got {value}")
    return value


def _check_bounds(value: float, meta: typing.Mapping[str, Any], path: str) -> None:
    if meta.get("positive") and not value > 0:
        raise ConfigError(path, f"must be positive, got {value:g}")
    if meta.get("non_negative") and value < 0:
        raise ConfigError(path, f"must not be negative, got {value:g}")
    if "max" in meta and value > meta["max"]:
        raise ConfigError(path, f"must be at most {meta['max']:g}, got {value:g}")
    if "min" in meta and value < meta["min"]:
        raise ConfigError(path, f"must be at least {meta['min']:g}, got {value:g}")


def convert(tp: Any, value: Any, path: str, meta: typing.Mapping[str, Any] | None = None) -> Any:
    """Convert `value` to the type `tp`, raising ConfigError(path, ...) when it does not fit."""
    meta = meta or {}
    if tp is Any:
        return value  # checked by the owner of the field
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return convert(args[0], value, path, meta)
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices or isinstance(value, bool) or type(value) not in {type(c) for c in choices}:
            raise ConfigError(path, f"expected one of {', '.join(map(str, choices))}; got {_describe(value)}")
        return value
    if origin is tuple:
        return _convert_tuple(tp, value, path, meta)
    if dataclasses.is_dataclass(tp):
        return from_mapping(tp, value, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"expected true or false, got {_describe(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"expected a whole number, got {_describe(value)}")
        if abs(value) > 2**53:
            raise ConfigError(path, "number too large")
        _check_bounds(float(value), meta, path)
        return value
    if tp is float:
        out = number(value, path)
        _check_bounds(out, meta, path)
        return out
    if tp is str:
        if not isinstance(value, str) or not value:
            raise ConfigError(path, f"expected a non-empty text, got {_describe(value)}")
        if not value.isprintable():
            raise ConfigError(path, "must not contain control characters")
        return value
    raise TypeError(f"schema: unsupported field type {tp!r} at {path}")  # a programming error


def _convert_tuple(tp: Any, value: Any, path: str, meta: typing.Mapping[str, Any]) -> tuple:
    args = typing.get_args(tp)
    if not isinstance(value, list):
        raise ConfigError(path, f"expected a list, got {_describe(value)}")
    if len(args) == 2 and args[1] is Ellipsis:
        if len(value) > MAX_LIST_LENGTH:
            raise ConfigError(path, f"at most {MAX_LIST_LENGTH} entries, got {len(value)}")
        return tuple(convert(args[0], v, f"{path}[{i}]", meta) for i, v in enumerate(value))
    if len(value) != len(args):
        kind = "numbers" if all(a is float for a in args) else "entries"
        raise ConfigError(path, f"expected {len(args)} {kind}, got {len(value)}")
    return tuple(convert(a, v, f"{path}[{i}]", meta) for i, (a, v) in enumerate(zip(args, value)))


def from_mapping(cls: type, data: Any, path: str) -> Any:
    """Build dataclass `cls` from a mapping, rejecting unknown and missing keys."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected a mapping of keys, got {_describe(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if not isinstance(key, str) or key not in fields:
            known = ", ".join(fields)
            raise ConfigError(_join(path, key_text(key)), f"unknown key (known here: {known})")
    kwargs = {}
    for name, f in fields.items():
        sub = _join(path, name)
        if name in data:
            kwargs[name] = convert(hints[name], data[name], sub, f.metadata)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(sub, "missing (required)")
    return cls(**kwargs)


def key_text(key: Any) -> str:
    """A key as it may appear in a one-line error: quoted when empty, odd or not printable."""
    text = str(key)
    if isinstance(key, str) and text and text.isprintable() and text.strip() == text and len(text) <= 60:
        return text
    return repr(key)[:80]


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key
