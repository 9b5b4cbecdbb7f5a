"""Study parameters: vehicle keys by short or dotted name, run options, re-validation.

Every leaf of :class:`~motorace.model.vehicle.Vehicle` is a parameter under its dotted key
(``chassis.mass_kg``, ``battery.duct.height_m``); a short name stands for the one key that
ends with it (``mass_kg``, ``duct.height_m``, ``turns``). The run options of a point
(:class:`RunOptions`: strategy, energy target, ...) are parameters too, under ``run.``.
Overridden values go back through :func:`motorace.config.build`, so an impossible vehicle is
the same :class:`~motorace.errors.ConfigError` a bad file gives.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from motorace.config import build, param
from motorace.errors import ConfigError
from motorace.model.atmosphere import Conditions
from motorace.model.cooling import with_duct_drag
from motorace.model.vehicle import Vehicle
from motorace.sweep import SWEEP_STRATEGIES

__all__ = [
    'RUN_PREFIX',
    'RunOptions',
    'apply_overrides',
    'build_point',
    'canonical_value',
    'parameter_types',
    'resolve_key',
]

#: ``none`` is a plain lap at full deployment; the others are the planner's strategies.
#: Prefix of the run options among the study parameters (``run.energy_kwh``).
RUN_PREFIX = 'run'


@dataclass(frozen=True, kw_only=True)
class RunOptions:
    """How each point is run: strategy, simulator mode and the planner's targets."""

    strategy: Literal[SWEEP_STRATEGIES] = param(  # type: ignore[valid-type]  # choices at run time
        'none (plain lap) or a planner strategy', default='none'
    )
    mode: Literal['fast', 'full'] = param('lap simulator mode', default='fast')
    energy_kwh: float | None = param('energy target of the lap', default=None, gt=0.0)
    max_cell_temp_c: float | None = param(
        "cell temperature limit (default: the vehicle's)", default=None, gt=0.0, lt=200.0
    )
    power_limit_kw: float | None = param(
        "global motor power cap, 0 = none (default: the strategy's)", default=None, ge=0.0
    )
    initial_soc: float = param('SOC at the start line', default=1.0, gt=0.0, le=1.0)
    initial_cell_temp_c: float = param('cell temperature at the start', default=25.0, ge=-30.0)
    samples: int = param('planner settings sampled per straight', default=8, ge=3, le=64)
    conditions: Conditions = dataclasses.field(default_factory=Conditions)

    def validate(self) -> tuple[str, str] | None:
        """Reject a cell start temperature at or over the limit (the lap would be penalised)."""
        if self.max_cell_temp_c is not None and self.initial_cell_temp_c >= self.max_cell_temp_c:
            return 'initial_cell_temp_c', 'must be below max_cell_temp_c'
        return None


def _leaves(cls: type, prefix: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, tp in typing.get_type_hints(cls).items():
        key = f'{prefix}.{name}' if prefix else name
        inner = tp
        if typing.get_origin(tp) in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            inner = args[0] if len(args) == 1 else tp
        if isinstance(inner, type) and dataclasses.is_dataclass(inner):
            out.update(_leaves(inner, key))
        else:
            out[key] = tp
    return out


@functools.cache
def parameter_types() -> dict[str, Any]:
    """Dotted key -> declared type of every vehicle leaf and every ``run.`` option."""
    return {**_leaves(Vehicle, ''), **_leaves(RunOptions, RUN_PREFIX)}


def resolve_key(name: str, source: str) -> str:
    """The full dotted key a parameter name stands for.

    Raises
    ------
    ConfigError
        ``source: name: ...`` for an unknown name (with a did-you-mean hint) or a short
        name that ends more than one key.
    """
    keys = parameter_types()
    if name in keys:
        return name
    matches = [k for k in keys if k.endswith('.' + name)]
    if len(matches) == 1:
        return matches[0]
    if matches:
        raise ConfigError(source, name, f'ambiguous, give the full key: {", ".join(matches)}')
    leaves = {k.rsplit('.', 1)[-1]: k for k in keys}
    close = difflib.get_close_matches(name, [*keys, *leaves], n=1)
    hint = f' (did you mean {leaves.get(close[0], close[0])!r}?)' if close else ''
    raise ConfigError(source, name, f'unknown parameter{hint}')


def _is_type(tp: Any, wanted: type) -> bool:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return wanted in typing.get_args(tp)
    return tp is wanted


def canonical_value(key: str, value: Any) -> Any:
    """``value`` in the declared type of ``key`` where that is lossless, else unchanged.

    300 becomes 300.0 for a float key and 165.0 becomes 165 for an integer one, so equal
    settings hash equally.
    """
    tp = parameter_types()[key]
    if isinstance(value, bool):
        return value
    if _is_type(tp, float) and isinstance(value, int):
        return float(value)
    if _is_type(tp, int) and isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def apply_overrides(
    vehicle_data: Mapping[str, Any], values: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Plain vehicle mapping and run-option mapping with ``values`` (full keys) set.

    ``vehicle_data`` is :func:`motorace.config.as_dict` of a validated vehicle; it is not
    modified. Nothing is validated here (see :func:`build_point`).
    """
    vehicle = copy.deepcopy(dict(vehicle_data))
    run: dict[str, Any] = {}
    for key, value in values.items():
        value = canonical_value(key, value)
        head, _, rest = key.partition('.')
        if head == RUN_PREFIX:
            section, _, leaf = rest.rpartition('.')  # run.conditions.altitude_m: nested
            (run.setdefault(section, {}) if section else run)[leaf] = value
            continue
        *sections, leaf = key.split('.')
        node = vehicle
        for section in sections:
            node = node[section]
        node[leaf] = value
    return vehicle, run


def build_point(
    vehicle_data: Mapping[str, Any],
    run_data: Mapping[str, Any],
    base: RunOptions,
    source: str,
) -> tuple[Vehicle, RunOptions]:
    """Validate one point: the vehicle (duct drag added when the duct is fitted) and options.

    Raises
    ------
    ConfigError
        Naming ``source`` and the offending key, e.g. ``chassis.mass_kg: -3.0 is out of
        range (must be > 0.0)``.
    """
    vehicle = build(Vehicle, vehicle_data, source)
    merged = dataclasses.asdict(base)
    for key, value in run_data.items():  # a nested section (conditions) is merged key by key
        old = merged.get(key)
        merged[key] = {**old, **value} if isinstance(old, dict) else value
    options = build(RunOptions, merged, source, prefix=RUN_PREFIX)
    return with_duct_drag(vehicle), options
