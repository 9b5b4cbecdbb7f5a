"""Validated loading of YAML parameter files into frozen, typed dataclasses.

A parameter dataclass declares each field with :func:`param`, giving its physical range
and a description; :func:`build` converts a mapping (from YAML) into the dataclass and
rejects missing keys, unknown keys (with a did-you-mean hint), wrong types, NaN/inf and
out-of-range values with a :class:`~motorace.errors.ConfigError` naming file and key.
Units live in key names (``mass_kg``, ``cd_a_m2``), as in PyBaMM parameter sets.
:func:`load_params` loads one shipped file by name (or a YAML path) into its dataclass:
below :mod:`motorace.model`, which loads its cell and tyre tables with it.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml

from motorace.errors import ConfigError
from motorace.resources import params_dir

__all__ = [
    'MAX_YAML_BYTES',
    'as_dict',
    'available',
    'build',
    'load_params',
    'load_yaml',
    'param',
    'read_yaml',
    'resolve',
]

MAX_YAML_BYTES = 5 * 1024 * 1024
"""Largest YAML file read (5 MiB; the shipped files are < 10 kB): rejected before parsing."""

T = TypeVar('T')
_MISSING = dataclasses.MISSING


def param(
    doc: str,
    *,
    default: Any = _MISSING,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> Any:
    """Declare a parameter field with a description and an optional physical range.

    Parameters
    ----------
    doc
        One-line description (shown by ``motorace params show``).
    default
        Default value; without it the key is required in the file.
    gt, ge, lt, le
        Bounds applied to the number, or to every element of a tuple of numbers.
    """
    meta = {'doc': doc, 'gt': gt, 'ge': ge, 'lt': lt, 'le': le}
    if isinstance(default, list | dict):
        raise TypeError('use a tuple default, not a mutable one')
    return dataclasses.field(default=default, metadata=meta)


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file (any document); every problem is a one-line ConfigError naming it.

    The one place motorace reads YAML: files over :data:`MAX_YAML_BYTES` are refused before
    they are read, non-UTF-8 or binary content and YAML syntax errors are named with their
    position.
    """
    path = Path(path)
    src = str(path)
    try:
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise ConfigError(
                src, '', f'{size / 2**20:.1f} MiB is too large (limit {MAX_YAML_BYTES >> 20} MiB)'
            )
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(src, '', f'cannot read: {exc.strerror or exc}') from exc
    try:
        text = raw.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise ConfigError(
            src, '', f'not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})'
        ) from exc
    try:
        return yaml.safe_load(text)
    except (yaml.YAMLError, ValueError, TypeError, RecursionError) as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        reason = ' '.join(str(getattr(exc, 'problem', None) or exc).split())
        raise ConfigError(src, '', f'invalid YAML{where}: {reason or type(exc).__name__}') from exc


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping (:func:`read_yaml`); any problem is a ConfigError naming the file."""
    path = Path(path)
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(str(path), '', 'top level must be a mapping of keys to values')
    return data


def _join(prefix: str, name: str) -> str:
    return f'{prefix}.{name}' if prefix else name


def _check_number(value: float, meta: Mapping[str, Any], source: str, key: str) -> None:
    if not math.isfinite(value):
        raise ConfigError(source, key, f'must be a finite number, got {value!r}')
    bounds = (
        ('gt', lambda b: value > b, '>'),
        ('ge', lambda b: value >= b, '>='),
        ('lt', lambda b: value < b, '<'),
        ('le', lambda b: value <= b, '<='),
    )
    for name, ok, sym in bounds:
        bound = meta.get(name)
        if bound is not None and not ok(bound):
            raise ConfigError(source, key, f'{value!r} is out of range (must be {sym} {bound})')


def _convert(tp: Any, value: Any, meta: Mapping[str, Any], source: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return build(tp, value, source, key)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(inner[0], value, meta, source, key)
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(source, key, f'{value!r} is not one of {list(choices)}')
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(source, key, f'expected a list, got {type(value).__name__}')
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(
                _convert(args[0], v, meta, source, f'{key}[{i}]') for i, v in enumerate(value)
            )
        if len(args) != len(value):
            raise ConfigError(source, key, f'expected {len(args)} values, got {len(value)}')
        return tuple(
            _convert(a, v, meta, source, f'{key}[{i}]')
            for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f'expected true/false, got {value!r}')
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f'expected an integer, got {value!r}')
        _check_number(float(value), meta, source, key)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, key, f'expected a number, got {value!r}')
        _check_number(float(value), meta, source, key)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f'expected a string, got {value!r}')
        return value
    raise TypeError(f'unsupported parameter type {tp!r} for {key}')


def build(cls: type[T], data: Any, source: str, prefix: str = '') -> T:
    """Build the frozen dataclass ``cls`` from a mapping, validating every key.

    Parameters
    ----------
    cls
        A dataclass whose fields are declared with :func:`param` (or nested dataclasses).
    data
        The mapping read from YAML.
    source
        Name of the file, for error messages.
    prefix
        Dotted key path of ``data`` inside the file.

    Raises
    ------
    ConfigError
        On a missing, unknown, wrongly typed, non-finite or out-of-range value.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(source, prefix, f'expected a mapping, got {type(data).__name__}')
    hints = typing.get_type_hints(cls)
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    names = [f.name for f in fields]
    for key in data:
        if key not in names:
            close = difflib.get_close_matches(str(key), names, n=1)
            hint = f' (did you mean {close[0]!r}?)' if close else ''
            raise ConfigError(source, _join(prefix, str(key)), f'unknown key{hint}')
    values = {}
    for f in fields:
        key = _join(prefix, f.name)
        if f.name not in data:
            if f.default is not _MISSING or f.default_factory is not _MISSING:
                continue
            raise ConfigError(source, key, 'missing required key')
        values[f.name] = _convert(hints[f.name], data[f.name], f.metadata, source, key)
    instance = cls(**values)
    check = getattr(instance, 'validate', None)
    if check is not None:
        problem = check()
        if problem:
            bad_key, message = problem
            raise ConfigError(source, _join(prefix, bad_key), message)
    return instance


def as_dict(obj: Any) -> Any:
    """Plain-JSON form of a parameter dataclass (tuples become lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: as_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [as_dict(v) for v in obj]
    return obj


def available(kind: str) -> list[str]:
    """Names of the shipped parameter files of one kind (``vehicles``, ``tyres``, ...)."""
    return sorted(p.stem for p in (params_dir() / kind).glob('*.yaml'))


def resolve(kind: str, name_or_path: str | Path) -> Path:
    """Turn a shipped name (``tt2018``) or a path to a YAML file into a path."""
    text = str(name_or_path)
    if text.endswith(('.yaml', '.yml')) or '/' in text or Path(text).is_file():
        path = Path(text)
        if not path.is_file():
            raise ConfigError(text, '', 'file not found')
        return path
    path = params_dir() / kind / f'{text}.yaml'
    if not path.is_file():
        names = ', '.join(available(kind)) or 'none'
        raise ConfigError(text, '', f'unknown name in params/{kind}/ (available: {names})')
    return path


def load_params(cls: type[T], kind: str, name_or_path: str | Path) -> T:
    """Load and validate one parameter file into ``cls``."""
    path = resolve(kind, name_or_path)
    data: dict[str, Any] = load_yaml(path)
    return build(cls, data, str(path))
