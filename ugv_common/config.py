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
import json
import math
import re
import reprlib
import types
import typing
from pathlib import Path
from typing import Any, Mapping, TypeVar

import yaml

T = TypeVar("T")

# Bounds on YAML input, checked before anything is built: a small file must not expand into gigabytes
# (nested aliases, "billion laughs") or recurse the parser to death.
MAX_YAML_BYTES = 4 << 20  # [bytes] of text
MAX_YAML_DEPTH = 50  # nested lists / mappings
MAX_YAML_NODES = 200_000  # values after every alias is expanded (a 10,000-obstacle layout has ~120,000)
SHOWN_CHARACTERS = 60  # the longest value an error message repeats


class ConfigError(ValueError):
    """A configuration key or value is invalid; the message names the key and the value."""


_SHORT_REPR = reprlib.Repr()
_SHORT_REPR.maxlevel, _SHORT_REPR.maxlist, _SHORT_REPR.maxtuple, _SHORT_REPR.maxdict = 3, 6, 6, 4
_SHORT_REPR.maxstring, _SHORT_REPR.maxlong, _SHORT_REPR.maxother = SHOWN_CHARACTERS, 30, SHOWN_CHARACTERS


def shown(value: Any, limit: int = SHOWN_CHARACTERS) -> str:
    """A short ``repr`` of `value` (at most `limit` characters, a few items of a few levels, so even a
    value that shares its parts a billion times is shown at once): how error messages show input."""
    text = _SHORT_REPR.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class _YAMLSyntaxError(ConfigError):
    """The text is not YAML (as opposed to YAML beyond the bounds)."""


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, reading `1e-3` and `1e308` as numbers (YAML 1.2; PyYAML's 1.1 needs a dot)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789"))


def parse_yaml(text: str, source: str) -> Any:
    """Parse YAML text with the safe loader, within the bounds above.

    Args:
        text: the document.
        source: what it is (a path, "--set key"), for the message.

    Raises:
        ConfigError: not valid YAML, or larger, deeper or expanding to more values than the bounds allow.
    """
    if len(text) > MAX_YAML_BYTES:
        raise ConfigError(f"{source}: {len(text):,} characters, more than the {MAX_YAML_BYTES:,} a config or layout may have")
    try:
        depth = 0
        for event in yaml.parse(text, Loader=_Loader):  # the event parser is iterative: safe at any depth
            if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
                depth += 1
                if depth > MAX_YAML_DEPTH:
                    raise ConfigError(f"{source}: nested more than {MAX_YAML_DEPTH} levels deep")
            elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
                depth -= 1
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            _check_expanded_size(node, source)
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except yaml.YAMLError as err:
        raise _YAMLSyntaxError(f"{source}: not valid YAML ({_yaml_problem(err)})") from None


def _yaml_problem(error: yaml.YAMLError) -> str:
    """PyYAML's problem and position in one short line (its message spans several, with a source excerpt)."""
    problem = getattr(error, "problem", None) or str(error)
    mark = getattr(error, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return " ".join(str(problem).split())[:120] + where


def _check_expanded_size(root: yaml.Node, source: str) -> None:
    """Count the values `root` holds once every alias is expanded, without expanding anything."""
    sizes: dict[int, int] = {}
    in_progress: set[int] = set()

    def size(node: yaml.Node) -> int:  # depth is bounded by MAX_YAML_DEPTH
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in in_progress:
            raise ConfigError(f"{source}: a recursive alias (a value that contains itself)")
        in_progress.add(key)
        total = 1
        if isinstance(node, yaml.SequenceNode):
            total += sum(size(child) for child in node.value)
        elif isinstance(node, yaml.MappingNode):
            total += sum(size(k) + size(v) for k, v in node.value)
        if total > MAX_YAML_NODES:
            raise ConfigError(f"{source}: expands to more than {MAX_YAML_NODES:,} values (nested aliases?)")
        in_progress.discard(key)
        sizes[key] = total
        return total

    size(root)


def parse_json(text: str, source: str) -> Any:
    """Parse JSON text, raising ConfigError naming `source` (deep nesting included: no RecursionError)."""
    if len(text) > MAX_YAML_BYTES:
        raise ConfigError(f"{source}: {len(text):,} characters, more than the {MAX_YAML_BYTES:,} read")
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise ConfigError(f"{source}: not valid JSON ({err.msg} at line {err.lineno}, column {err.colno})") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply") from None


def read_json_file(path: str | Path, what: str, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """`parse_json` of a UTF-8 file (see `read_text_file`)."""
    return parse_json(read_text_file(path, what, max_bytes), str(path))


def checked_file_size(path: str | Path, what: str, max_bytes: int) -> int:
    """The size of `path` [bytes], or a ValueError naming the file when it cannot be read or exceeds `max_bytes`
    (checked before anything is loaded, so that a huge file handed over costs nothing)."""
    try:
        size = Path(path).stat().st_size
    except OSError as error:
        raise ValueError(f"{path}: cannot read the {what} ({error.strerror or error})") from None
    if size > max_bytes:
        raise ValueError(f"{path}: {size:,} bytes, larger than any {what} ({max_bytes:,} bytes at most); not loaded")
    return size


def read_text_file(path: str | Path, what: str, max_bytes: int = MAX_YAML_BYTES) -> str:
    """The text of a UTF-8 file (a byte-order mark is dropped), or a ConfigError naming the file.

    Args:
        path: the file.
        what: what it should be ("config file", "layout file"), for the message.
        max_bytes: the largest file read.
    """
    path = Path(path)
    try:
        if path.stat().st_size > max_bytes:
            raise ConfigError(f"{path}: larger than {max_bytes:,} bytes; not a {what}")
        data = path.read_bytes()
    except OSError as err:
        raise ConfigError(f"{path}: cannot read {what} ({err.strerror or err})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not UTF-8 text (byte {data[err.start]:#04x} at offset {err.start})") from None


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
    named = shown(f"{prefix}{name}" if prefix else name)  # input may be huge: shown short
    hint = suggest(name, [str(c) for c in choices], prefix) if isinstance(name, str) else ""
    return f"unknown {what} {named}{hint}; {listed} {choices}"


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


def _is_finite_number(value: Any) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int too large for a float
        return False


def check_positive(key: str, value: float, allow_zero: bool = False) -> None:
    """Raise ConfigError unless `value` is a finite number > 0 (or >= 0 with allow_zero)."""
    if not _is_finite_number(value):
        raise ConfigError(f"{key}: must be a finite number, got {shown(value)}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(f"{key}: must be {'>= 0' if allow_zero else '> 0'}, got {shown(value)}")


def check_range(key: str, value: float, low: float, high: float, or_zero: bool = False) -> None:
    """Raise ConfigError unless `value` is a finite number with low <= value <= high (or exactly 0 with
    `or_zero`: "off" for a setting whose smallest working value is `low`; a tiny positive value would divide)."""
    if not _is_finite_number(value):
        raise ConfigError(f"{key}: must be a finite number, got {shown(value)}")
    if not (low <= value <= high or (or_zero and value == 0)):
        raise ConfigError(f"{key}: must be {'0 or ' if or_zero else ''}in [{low}, {high}], got {shown(value)}")


def check_count(key: str, value: int, low: int, high: int) -> None:
    """Raise ConfigError unless `value` is an integer with low <= value <= high."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{key}: expected an integer, got {shown(value)}")
    if value < low:
        raise ConfigError(f"{key}: must be >= {low}, got {shown(value)}")
    if value > high:
        raise ConfigError(f"{key}: must be <= {high:,}, got {shown(value)}")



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
        raise ConfigError(errors[0] if errors else f"{key}: invalid value {shown(value)}")
    if dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a mapping of {hint.__name__} fields, got {shown(value)}")
        return from_dict(hint, value, prefix=f"{key}.")
    if origin is tuple:
        args = typing.get_args(hint)
        if isinstance(value, (str, bytes)) or not isinstance(value, typing.Sequence):
            raise ConfigError(f"{key}: expected a list, got {shown(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{key}[{i}]", v, args[0]) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}: {shown(value)}")
        return tuple(_coerce(f"{key}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args)))
    if origin in (dict, Mapping) or hint is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a mapping, got {shown(value)}")
        args = typing.get_args(hint)
        if len(args) == 2:
            return {str(k): _coerce(f"{key}.{k}", v, args[1]) for k, v in value.items()}
        return dict(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {shown(value)}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{key}: expected an integer, got {shown(value)}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {shown(value)}")
        try:
            value = float(value)
        except OverflowError:
            raise ConfigError(f"{key}: {shown(value)} is too large for a number") from None
        if math.isnan(value):
            raise ConfigError(f"{key}: must not be NaN")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {shown(value)}")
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
        raise ConfigError(f"{prefix.rstrip('.') or cls.__name__}: expected a mapping, got {shown(data)}")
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
    """Read a YAML mapping (within the bounds of `parse_yaml`), raising ConfigError that names the file."""
    path = Path(path)
    data = parse_yaml(read_text_file(path, "config file"), str(path))
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at top level, got {type(data).__name__}")
    return data


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse a `--set key.sub=value` override: the dotted key and the YAML-parsed value."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set {shown(text)}: expected key=value")
    try:
        value = parse_yaml(raw, f"--set {key.strip()}") if raw.strip() else ""
    except _YAMLSyntaxError:
        value = raw  # not YAML: the text itself (the field's type check judges it)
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
