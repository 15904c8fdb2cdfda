"""Typed, validated configuration: dataclasses built from dicts / YAML with unknown keys rejected.

Every config in the project (env, sensors, faults, training) is a frozen dataclass, and `from_dict` is the
one way plain data (a YAML file, `gym.make` kwargs, `--set key=value` overrides) becomes one. It rejects any
key the dataclass does not declare, with a "did you mean" suggestion: a misspelt option is never silently
ignored. Its rules, the same at every depth:

- a mapping for a nested config changes that field's default key by key (`env: {sensors: ideal}` keeps
  every other env setting the training config's default has);
- a config class with presets (a `PRESET_FOLDER` class attribute naming its folder in the shipped
  `configs/`) reads `preset: NAME` as "start from configs/<folder>/NAME.yaml" (or a YAML path), and the other
  keys of the mapping change that preset key by key.

The messages of the whole project for an unknown name come from :func:`unknown`.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from pathlib import Path
from typing import Any, Mapping, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration key or value is invalid; the message names the key and the value."""


def suggest(name: str, choices: typing.Iterable[str], prefix: str = "") -> str:
    """Return ' (did you mean 'x'?)' for the closest choice (written after `prefix`), or '' when none is close."""
    close = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {prefix + close[0]!r}?)" if close else ""


def unknown(what: str, name: Any, choices: typing.Iterable[Any], listed: str = "choose from", prefix: str = "") -> str:
    """The one phrase of the project for a name that is not among `choices`, with the nearest one and the list.

    ``unknown("value", "papr", ["paper", "adam"])`` is ``"unknown value 'papr' (did you mean 'paper'?); choose
    from ['paper', 'adam']"``; callers put the key or file in front (``f"{key}: {unknown(...)}"``).

    Args:
        what: what the name is (``"value"``, ``"config key"``, ``"fault preset"``, ``"controller"``).
        name: the name given.
        choices: the names allowed.
        listed: the words before the list (``"choose from"``, ``"known keys:"``, ``"presets:"``).
        prefix: where the name sits in a larger config (``"env."``): shown before the name and the suggestion.
    """
    choices = list(choices)
    shown = f"{prefix}{name}" if prefix else name
    return f"unknown {what} {shown!r}{suggest(str(name), [str(c) for c in choices], prefix)}; {listed} {choices}"


def check_choice(key: str, value: Any, choices: typing.Iterable[Any]) -> Any:
    """Return `value` if it is one of `choices`, else raise ConfigError naming `key`, the nearest choice and all."""
    choices = list(choices)
    if value not in choices:
        raise ConfigError(f"{key}: {unknown('value', value, choices)}")
    return value


def check_keys(where: str, keys: typing.Iterable[str], known: typing.Iterable[str]) -> None:
    """Raise ConfigError naming the first of `keys` that is not in `known` (with the nearest and the list).

    Args:
        where: what the keys belong to, for the message (e.g. ``"table2.yaml: fuzzy parameters"``).
        keys: the keys given.
        known: the keys allowed.
    """
    known = list(known)
    for key in keys:
        if key not in known:
            raise ConfigError(f"{where}: {unknown('key', key, known, 'known keys:')}")


def check_positive(key: str, value: float, allow_zero: bool = False) -> None:
    """Raise ConfigError unless `value` is a finite number > 0 (or >= 0 with allow_zero)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ConfigError(f"{key}: must be a finite number, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(f"{key}: must be {'>= 0' if allow_zero else '> 0'}, got {value!r}")


def check_range(key: str, value: float, low: float, high: float) -> None:
    """Raise ConfigError unless low <= value <= high."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ConfigError(f"{key}: must be a finite number, got {value!r}")
    if not low <= value <= high:
        raise ConfigError(f"{key}: must be in [{low}, {high}], got {value!r}")


#: The key that names a preset in the mapping of a config class with presets.
PRESET_KEY = "preset"


def _preset_data(cls: type, name: Any, prefix: str) -> dict[str, Any]:
    """The plain data of preset `name` of `cls` (a shipped name, or a user's YAML path)."""
    from ugv_common.resources import preset_file  # resources builds on this module

    path = preset_file(f"{prefix}{PRESET_KEY}", name, cls.PRESET_FOLDER, cls.PRESET_KIND)
    data = load_yaml(path)
    check_keys(str(path), data, [f.name for f in dataclasses.fields(cls) if f.init])
    return data


def _over_default(field: dataclasses.Field, hint: Any, value: Any) -> Any:
    """A mapping for a nested config field, completed from the field's default (unless it names a preset)."""
    if not (dataclasses.is_dataclass(hint) and isinstance(value, Mapping)):
        return value
    if hasattr(hint, "PRESET_FOLDER") and PRESET_KEY in value:
        return value
    default = field.default_factory() if field.default_factory is not dataclasses.MISSING else field.default
    return merge(to_dict(default), value) if isinstance(default, hint) else value


def _coerce(key: str, value: Any, hint: Any) -> Any:
    """Convert plain data to the annotated type `hint`, or raise ConfigError naming `key`."""
    origin = typing.get_origin(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(key, value, arg)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(errors[0] if errors else f"{key}: invalid value {value!r}")
    if dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a mapping of {hint.__name__} fields, got {value!r}")
        return from_dict(hint, value, prefix=f"{key}.")
    if origin is tuple:
        args = typing.get_args(hint)
        if isinstance(value, (str, bytes)) or not isinstance(value, typing.Sequence):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{key}[{i}]", v, args[0]) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}: {value!r}")
        return tuple(_coerce(f"{key}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args)))
    if origin in (dict, Mapping) or hint is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a mapping, got {value!r}")
        args = typing.get_args(hint)
        if len(args) == 2:
            return {str(k): _coerce(f"{key}.{k}", v, args[1]) for k, v in value.items()}
        return dict(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        value = float(value)
        if math.isnan(value):
            raise ConfigError(f"{key}: must not be NaN")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build dataclass `cls` from `data`, validating every key and value.

    Args:
        cls: a dataclass type whose fields carry type annotations.
        data: plain data; nested dataclass fields take nested mappings (see the module docstring for
            defaults and presets).
        prefix: dotted path of `data` inside a larger config, used in error messages.

    Raises:
        ConfigError: unknown key (with a suggestion), a value of the wrong type, or whatever the
            dataclass's own `__post_init__` validation rejects.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{prefix.rstrip('.') or cls.__name__}: expected a mapping, got {data!r}")
    if hasattr(cls, "PRESET_FOLDER") and PRESET_KEY in data:
        data = merge(_preset_data(cls, data[PRESET_KEY], prefix), data)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for key, value in data.items():
        if key not in fields:
            raise ConfigError(unknown("config key", key, sorted(fields), "known keys:", prefix))
        kwargs[key] = _coerce(f"{prefix}{key}", _over_default(fields[key], hints[key], value), hints[key])
    try:
        return cls(**kwargs)
    except ConfigError as err:
        if prefix and not str(err).startswith(prefix):
            raise ConfigError(f"{prefix}{err}") from None
        raise


def to_dict(config: Any) -> dict[str, Any]:
    """The config as plain data (lists for tuples), ready for YAML/JSON."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, (tuple, list)):
            return [plain(v) for v in value]
        if isinstance(value, Mapping):
            return {k: plain(v) for k, v in value.items()}
        return value

    return plain(config)


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Deep-merge `override` into `base` (mappings merge, everything else replaces)."""
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def difference(data: Mapping[str, Any], base: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of plain config data `data` that differ from `base`; mappings are compared key by key, so
    `merge(base, difference(data, base)) == data` for data with the same keys as `base`."""
    changed = {}
    for key, value in data.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), Mapping):
            inner = difference(value, base[key])
            if inner:
                changed[key] = inner
        elif key not in base or base[key] != value:
            changed[key] = value
    return changed


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping, raising ConfigError that names the file when it cannot be parsed."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read config file ({err.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({err})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at top level, got {type(data).__name__}")
    return data


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse a `--set key.sub=value` override: the dotted key and the YAML-parsed value."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set {text!r}: expected key=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return key.strip().split("."), value


def apply_overrides(data: Mapping[str, Any], overrides: typing.Iterable[str]) -> dict[str, Any]:
    """Apply `key.sub=value` overrides to plain config data (validation happens in from_dict)."""
    result = dict(data)
    for text in overrides:
        path, value = parse_override(text)
        patch: Any = value
        for part in reversed(path):
            patch = {part: patch}
        result = merge(result, patch)
    return result
