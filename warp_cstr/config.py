"""Typed configuration: dataclasses filled from YAML and ``key=value`` overrides, unknown keys refused."""
from __future__ import annotations

import dataclasses
import difflib
import pathlib
import typing
from typing import Any, Iterable, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration that names an unknown key or holds a value of the wrong type."""


def from_dict(cls: type[T], data: dict[str, Any] | None, where: str = "config") -> T:
    """Build dataclass `cls` from a (nested) dict; every key must be a field of `cls`."""
    if data is not None and not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping (a section of keys), got {data!r}")
    data = dict(data or {})
    if hasattr(cls, "fold_keys"):  # a config that takes keys written flat (MPCConfig's backoff_<variable>)
        try:
            data = cls.fold_keys(data)
        except ValueError as e:
            raise ConfigError(f"{where}: {e}") from None
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(unknown_keys(where, unknown, fields))
    hints = typing.get_type_hints(cls)
    values = {name: _convert(hints[name], value, f"{where}.{name}") for name, value in data.items()}
    try:
        return cls(**values)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: {e}") from None


def unknown_keys(where: str, unknown: Iterable[str], known: Iterable[str]) -> str:
    """The message for keys a config does not have, with a "did you mean" for each near miss."""
    known = list(known)
    guesses = [f"{k} (did you mean {close[0]}?)" if (close := difflib.get_close_matches(k, known, n=1)) else k
               for k in unknown]
    return f"{where}: unknown key(s) {', '.join(guesses)}; known keys: {', '.join(known)}"


def check_ranges(config, **rules) -> None:
    """rules: FIELD=(predicate, "what it needs"); a ValueError naming every field whose value fails, with the
    value (`gamma=1.5: need 0 < gamma <= 1`)."""
    bad = [f"{name}={getattr(config, name)!r}: need {need}" for name, (ok, need) in rules.items()
           if not ok(getattr(config, name))]
    if bad:
        raise ValueError("; ".join(bad))


def _convert(hint, value, where: str):
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value, where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, where) for v in value)
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, where) for a, v in zip(args, value))
    if origin is typing.Union:
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        hint = next(a for a in args if a is not type(None))
        return _convert(hint, value, where)
    if hint is float:
        if isinstance(value, str):  # YAML 1.1 reads 3e-3 (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return int(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def value_text(value) -> str:
    """A setting's value as labels and row names print it: a float in %g (0.05, 1e-08), anything else as str."""
    return f"{value:g}" if isinstance(value, float) else str(value)


def to_dict(config) -> dict[str, Any]:
    """Plain nested dict (tuples as lists), ready for YAML."""
    def plain(v):
        if isinstance(v, (tuple, list)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v
    return plain(dataclasses.asdict(config))


def apply_overrides(data: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Apply ``dotted.key=value`` overrides (values parsed as YAML) to a nested dict, returning a copy."""
    data = yaml.safe_load(yaml.safe_dump(data)) or {}
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected KEY=VALUE")
        key, raw = item.split("=", 1)
        node = data
        parts = key.strip().split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {p} is not a section")
        node[parts[-1]] = parse_yaml(raw, f"override {item!r}")
    return data


def parse_yaml(text: str, where: str) -> Any:
    """yaml.safe_load with a one-line error that names `where` (a file, an override) and the position."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError(f"{where}: not valid YAML{at}: {problem}") from None


def read_yaml(path: str | pathlib.Path | None) -> tuple[dict[str, Any], str]:
    """A config file's mapping (empty without a file) and the name its errors should give."""
    if path is None:
        return {}, "config"
    path = pathlib.Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    data = parse_yaml(path.read_text(), str(path)) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data, str(path)


def load_config(cls: type[T], path: str | pathlib.Path | None = None, overrides: Iterable[str] = ()) -> T:
    """Defaults of `cls`, updated by the YAML file at `path` (if any), then by `overrides`."""
    data, where = read_yaml(path)
    return from_dict(cls, apply_overrides(data, overrides), where)
