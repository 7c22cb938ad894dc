"""Typed, validated configuration sections built from frozen dataclasses.

A machine that reads a wrong stroke or a speed in the wrong unit can crash an axis, so a
configuration is checked completely when it is loaded, never when a value is first used:
every key must be known, every value must have the right type and lie in its range, and a
refusal names the key, what was given and what is allowed. Sections declare their options
with `opt()` (range, unit, choices, help); nested dataclasses are sub-tables.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from core.errors import UserError


class ConfigError(UserError):
    """A configuration that cannot be used; the message names the key and what is allowed."""


def opt(
    default: Any,
    *,
    min: float | None = None,
    max: float | None = None,
    unit: str = "",
    choices: tuple | None = None,
    doc: str = "",
    check: Callable[[Any], str | None] | None = None,
):
    """Declare an option. `check` returns an error text for values the range cannot express."""
    meta = {"min": min, "max": max, "unit": unit, "choices": choices, "doc": doc, "check": check}
    if isinstance(default, (list, dict)):
        raise TypeError("use tuples for sequence defaults: configuration is immutable")
    return field(default=default, metadata=meta)


def section(cls: type, doc: str = "", **defaults):
    """Declare a sub-table whose defaults differ from the class's own (e.g. one axis class, three axes)."""
    return field(default_factory=lambda: cls(**defaults), metadata={"doc": doc or (cls.__doc__ or "").strip()})


@dataclass(frozen=True)
class OptionInfo:
    key: str
    type_name: str
    default: Any
    unit: str
    min: float | None
    max: float | None
    choices: tuple | None
    doc: str


def build(cls: type, data: Mapping[str, Any] | None, *, prefix: str = "", base: Any = None) -> Any:
    """An instance of `cls` from `base` (or the class defaults) with `data` applied and checked."""
    data = dict(data or {})
    instance = base if base is not None else cls()
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in known:
            raise ConfigError(_unknown_key_message(prefix, key, known))
    changes = {}
    for name, value in data.items():
        f = known[name]
        full_key = f"{prefix}{name}"
        kind = hints[name]
        if dataclasses.is_dataclass(kind):
            if not isinstance(value, Mapping):
                raise ConfigError(f"{full_key} must be a table [{full_key}], got {_describe(value)}")
            changes[name] = build(kind, value, prefix=f"{full_key}.", base=getattr(instance, name))
        else:
            changes[name] = _coerce(full_key, kind, value, f.metadata)
    result = dataclasses.replace(instance, **changes) if changes else instance
    if hasattr(result, "validate"):
        message = result.validate()
        if message:
            raise ConfigError(f"{prefix.rstrip('.') or 'configuration'}: {message}")
    return result


def to_dict(instance: Any) -> dict:
    """Plain TOML-ready data (tuples become lists)."""
    out = {}
    for f in dataclasses.fields(instance):
        value = getattr(instance, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        else:
            out[f.name] = _plain(value)
    return out


def describe(cls: type, instance: Any = None, prefix: str = "") -> list[OptionInfo]:
    """Every option with its type, default, unit, range and help: for docs and `config --show`."""
    instance = instance if instance is not None else cls()
    hints = typing.get_type_hints(cls)
    infos: list[OptionInfo] = []
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        value = getattr(instance, f.name)
        if dataclasses.is_dataclass(kind):
            infos.extend(describe(kind, value, f"{prefix}{f.name}."))
            continue
        meta = f.metadata
        infos.append(
            OptionInfo(
                key=f"{prefix}{f.name}",
                type_name=_type_name(kind),
                default=_plain(value),
                unit=meta.get("unit", ""),
                min=meta.get("min"),
                max=meta.get("max"),
                choices=meta.get("choices"),
                doc=meta.get("doc", ""),
            )
        )
    return infos


# --- coercion ---------------------------------------------------------------------------

def _coerce(key: str, kind: Any, value: Any, meta: Mapping[str, Any]) -> Any:
    origin = typing.get_origin(kind)
    if origin is tuple:
        return _coerce_tuple(key, kind, value, meta)
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {_describe(value)}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be a whole number{_unit(meta)}, got {_describe(value)}")
        _check_range(key, value, meta)
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number{_unit(meta)}, got {_describe(value)}")
        if not math.isfinite(value):
            raise ConfigError(f"{key} must be a finite number, got {value!r}")
        value = float(value)
        _check_range(key, value, meta)
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {_describe(value)}")
        _check_choices(key, value, meta)
        _run_check(key, value, meta)
        return value
    raise TypeError(f"unsupported option type {kind!r} for {key}")


def _coerce_tuple(key: str, kind: Any, value: Any, meta: Mapping[str, Any]) -> tuple:
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{key} must be a list, got {_describe(value)}")
    args = typing.get_args(kind)
    if len(args) == 2 and args[1] is Ellipsis:
        item_kinds = [args[0]] * len(value)
    else:
        if len(value) != len(args):
            raise ConfigError(f"{key} must be a list of {len(args)} values, got {len(value)}")
        item_kinds = list(args)
    item_meta = {k: v for k, v in meta.items() if k != "check"}
    result = tuple(_coerce(f"{key}[{i}]", k, v, item_meta) for i, (k, v) in enumerate(zip(item_kinds, value, strict=True)))
    _run_check(key, result, meta)
    return result


def _check_range(key: str, value: float, meta: Mapping[str, Any]) -> None:
    low, high = meta.get("min"), meta.get("max")
    if (low is not None and value < low) or (high is not None and value > high):
        raise ConfigError(f"{key} = {value:g} is out of range: allowed {_range_text(meta)}")
    _check_choices(key, value, meta)
    _run_check(key, value, meta)


def _check_choices(key: str, value: Any, meta: Mapping[str, Any]) -> None:
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        allowed = ", ".join(repr(c) if isinstance(c, str) else f"{c:g}" for c in choices)
        raise ConfigError(f"{key} = {value!r} is not allowed: choose one of {allowed}")


def _run_check(key: str, value: Any, meta: Mapping[str, Any]) -> None:
    check = meta.get("check")
    if check is not None:
        problem = check(value)
        if problem:
            raise ConfigError(f"{key} = {_plain(value)!r}: {problem}")


def _range_text(meta: Mapping[str, Any]) -> str:
    low, high, unit = meta.get("min"), meta.get("max"), meta.get("unit") or ""
    unit = f" {unit}" if unit else ""
    if low is not None and high is not None:
        return f"{low:g} .. {high:g}{unit}"
    if low is not None:
        return f">= {low:g}{unit}"
    return f"<= {high:g}{unit}"


def _unit(meta: Mapping[str, Any]) -> str:
    return f" ({meta['unit']})" if meta.get("unit") else ""


def _describe(value: Any) -> str:
    names = {str: "string", bool: "boolean", int: "integer", float: "number", list: "list", dict: "table"}
    return f"{names.get(type(value), type(value).__name__)} {value!r}"


def _unknown_key_message(prefix: str, key: str, known: Mapping[str, Any]) -> str:
    where = f"[{prefix.rstrip('.')}]" if prefix else "the top level"
    close = difflib.get_close_matches(key, list(known), n=1)
    hint = f" (did you mean '{prefix}{close[0]}'?)" if close else ""
    return f"unknown key '{prefix}{key}'{hint}; keys allowed in {where}: {', '.join(known)}"


def _type_name(kind: Any) -> str:
    if typing.get_origin(kind) is tuple:
        args = typing.get_args(kind)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_type_name(args[0])}"
        return "[" + ", ".join(_type_name(a) for a in args) + "]"
    return {float: "number", int: "integer", bool: "boolean", str: "string", type(None): "none"}.get(kind, str(kind))


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value
