"""How a configuration field is declared, checked and set from the command line.

A field's range is declared beside it (``x: float = positive(0.2)``) and kept in the
field's metadata; :func:`check_leaf` checks a value against it, and :func:`set_leaves`
parses dotted overrides (``dqn.episodes=200``) into the field's type. Nothing here knows
the project's fields: :mod:`lander.config` holds them, its presets and the rules between
fields.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import field, fields, replace
from typing import Any


class ConfigError(ValueError):
    """An unknown preset or key, a value of the wrong type, or a value out of range."""


def _ranged(default: Any, check: str, allowed: tuple[Any, ...] = ()) -> Any:
    return field(default=default, metadata={"check": check, "allowed": allowed})


def positive(default: Any) -> Any:
    """A field whose value (each element of a tuple) must be > 0."""
    return _ranged(default, "positive")


def non_negative(default: Any) -> Any:
    """A field whose value (each element of a tuple) must be >= 0."""
    return _ranged(default, "non_negative")


def unit_interval(default: Any) -> Any:
    """A field whose value must lie in [0, 1]."""
    return _ranged(default, "unit_interval")


def one_of(default: Any, allowed: tuple[Any, ...]) -> Any:
    """A field whose value must be one of ``allowed``."""
    return _ranged(default, "one_of", allowed)


_RULES = {
    "positive": (lambda v: v > 0, "must be > 0"),
    "non_negative": (lambda v: v >= 0, "must be >= 0"),
    "unit_interval": (lambda v: 0 <= v <= 1, "must lie in [0, 1]"),
}


def check_leaf(key: str, f: dataclasses.Field, value: Any) -> None:
    """The range of field ``f`` (its metadata: :func:`positive`, :func:`one_of`, ...)."""
    check = f.metadata.get("check")
    if check == "one_of":
        if value not in f.metadata["allowed"]:
            raise ConfigError(f"{key}={value!r} is not one of {f.metadata['allowed']}")
        return
    if check is None:
        return
    holds, says = _RULES[check]
    for v in value if isinstance(value, tuple) else (value,):
        if isinstance(v, int | float) and not isinstance(v, bool) and not holds(v):
            raise ConfigError(f"{key}={value!r} {says}")


def check_ranges(cfg: Any) -> None:
    """Every leaf of the configuration tree ``cfg`` against its field's range."""
    for section in fields(cfg):
        sub = getattr(cfg, section.name)
        if dataclasses.is_dataclass(sub):
            for f in fields(sub):
                check_leaf(f"{section.name}.{f.name}", f, getattr(sub, f.name))


def leaf_keys(cfg: Any) -> list[str]:
    """Every dotted ``section.leaf`` key of a configuration tree ``cfg``."""
    keys = []
    for section in fields(cfg):
        sub = getattr(cfg, section.name)
        if dataclasses.is_dataclass(sub):
            keys += [f"{section.name}.{f.name}" for f in fields(sub)]
    return keys


def _scalar(key: str, annotation: Any, raw: Any) -> Any:
    """``raw`` (a command-line string or a Python value) as a bool, int, float or str."""
    if annotation is bool and isinstance(raw, bool):
        return raw
    if annotation is bool and isinstance(raw, str) and raw.lower() in ("true", "false"):
        return raw.lower() == "true"
    number = isinstance(raw, int | float) and not isinstance(raw, bool)
    if annotation is int and (isinstance(raw, int) and not isinstance(raw, bool)):
        return raw
    if annotation is float and number:
        return float(raw)
    if annotation in (int, float) and isinstance(raw, str):
        try:
            return annotation(raw.strip())
        except ValueError:
            pass
    if annotation is str and isinstance(raw, str):
        return raw.strip()
    what = {bool: "true/false", int: "an integer", float: "a number", str: "a string"}
    if annotation not in what:
        raise ConfigError(f"{key}: unsupported type {annotation!r}")
    raise ConfigError(f"{key} expects {what[annotation]}, got {raw!r}")


def _coerce(key: str, annotation: Any, raw: Any) -> Any:
    """Turn ``raw`` into the leaf's type: a scalar, or a tuple of them (fixed or ``...``)."""
    if isinstance(annotation, str):
        annotation = eval(annotation, vars(typing), {})  # noqa: S307 - annotations are ours
    if typing.get_origin(annotation) is not tuple:
        return _scalar(key, annotation, raw)
    args = typing.get_args(annotation)
    if isinstance(raw, str):
        raw = [p for p in raw.strip("()[] ").split(",") if p.strip()]
    if not isinstance(raw, list | tuple):
        raise ConfigError(f"{key} expects a tuple, got {raw!r}")
    kinds = [args[0]] * len(raw) if args[1:] == (Ellipsis,) else list(args)
    if len(raw) != len(kinds):
        raise ConfigError(f"{key} expects {len(args)} values, got {len(raw)}")
    return tuple(_coerce(key, t, r) for t, r in zip(kinds, raw, strict=True))


def set_leaves(cfg: Any, overrides: dict[str, Any] | list[str], keys: list[str]) -> Any:
    """``cfg`` (a tree of frozen dataclasses) with each dotted override set: a mapping
    ``{"dqn.episodes": 200}`` or a list of ``"key=value"`` strings as given on the command
    line, each key one of ``keys``, each value parsed to its field's type and checked
    against its range (:func:`check_leaf`). The rules between fields are the caller's."""
    if isinstance(overrides, list | tuple):
        parsed: dict[str, Any] = {}
        for item in overrides:
            if "=" not in item:
                raise ConfigError(f"override {item!r} is not of the form key=value")
            k, v = item.split("=", 1)
            parsed[k.strip()] = v
        overrides = parsed
    for key, raw in overrides.items():
        if key not in keys:
            near = [k for k in keys if k.split(".")[-1] == key.split(".")[-1]]
            hint = f" Did you mean {near}?" if near else ""
            raise ConfigError(f"unknown config key {key!r}.{hint} Valid keys: {', '.join(keys)}")
        section_name, leaf = key.split(".")
        section = getattr(cfg, section_name)
        f = {f.name: f for f in fields(section)}[leaf]
        value = _coerce(key, f.type, raw)
        check_leaf(key, f, value)
        cfg = replace(cfg, **{section_name: replace(section, **{leaf: value})})
    return cfg
