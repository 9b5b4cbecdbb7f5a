"""Range-checked numeric option types for the subcommands' argparse parsers.

``parser.add_argument('--speed-mps', type=number(gt=0.0, le=150.0))`` rejects a value that
is not a finite number or lies outside its physical range with one line naming the option
and the value (``argument --speed-mps: 1e+09 is out of range: must be <= 150``), exit 2.

:func:`add_conditions` / :func:`conditions_of` are the race-day conditions every simulating
command shares (``--conditions FILE.yaml`` and the flags that override its keys).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from motorace.model.atmosphere import Conditions

__all__ = ['CELL_TEMP_C', 'SOC', 'add_conditions', 'conditions_of', 'integer', 'number']


def _bounds(ge: float | None, gt: float | None, le: float | None, lt: float | None) -> str:
    low = f'>= {ge:g}' if ge is not None else f'> {gt:g}' if gt is not None else ''
    high = f'<= {le:g}' if le is not None else f'< {lt:g}' if lt is not None else ''
    return ' and '.join(part for part in (low, high) if part)


def _check(
    value: float, ge: float | None, gt: float | None, le: float | None, lt: float | None
) -> bool:
    return not (
        (ge is not None and value < ge)
        or (gt is not None and value <= gt)
        or (le is not None and value > le)
        or (lt is not None and value >= lt)
    )


def _bounded(
    kind: type, ge: float | None, gt: float | None, le: float | None, lt: float | None
) -> Callable[[str], Any]:
    word = 'a number' if kind is float else 'an integer'

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not {word}') from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f'{text!r} is not a finite number')
        if not _check(value, ge, gt, le, lt):
            raise argparse.ArgumentTypeError(
                f'{value:g} is out of range: must be {_bounds(ge, gt, le, lt)}'
            )
        return value

    parse.__name__ = kind.__name__
    return parse


def number(
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
) -> Callable[[str], float]:
    """An argparse ``type``: a finite float within the given bounds."""
    return _bounded(float, ge, gt, le, lt)


def integer(*, ge: int | None = None, le: int | None = None) -> Callable[[str], int]:
    """An argparse ``type``: an integer within ``[ge, le]``."""
    return _bounded(int, ge, None, le, None)


#: Initial / ambient cell temperature options [°C].
CELL_TEMP_C = number(ge=-40.0, le=100.0)
#: State-of-charge options (0 = empty, 1 = full).
SOC = number(ge=0.0, le=1.0)


#: ``--flag``: (Conditions key, type, help) of the race-day condition flags.
_CONDITION_FLAGS = {
    '--air-temp': ('air_temp_c', number(ge=-40.0, le=60.0), 'air temperature at the start, °C'),
    '--pressure': (
        'pressure_pa',
        number(ge=30_000.0, le=110_000.0),
        'static air pressure at the start, Pa (default: ISA at the altitude)',
    ),
    '--altitude': (
        'altitude_m',
        number(ge=-500.0, le=8000.0),
        "altitude of the start line, m (default: the course file's elevation)",
    ),
    '--wind': ('wind_mps', number(ge=0.0, le=60.0), 'wind speed, m/s'),
    '--wind-from': (
        'wind_from_deg',
        number(ge=-360.0, le=360.0),
        'bearing the wind blows from, degrees (0 = north)',
    ),
}


def add_rider(parser: argparse.ArgumentParser, who: str = 'the rider') -> None:
    """``--rider``: a rider file replacing the vehicle file's ``rider:`` section."""
    parser.add_argument(
        '--rider',
        metavar='NAME|FILE',
        help=f'{who}: a shipped rider (params/riders/: full_effort, cautious) or a rider YAML '
        "(motorace.model.rider); default: the vehicle file's rider: section (full effort)",
    )


def add_conditions(parser: argparse.ArgumentParser) -> None:
    """The race-day conditions options (none given: the vehicle file's air, 25 °C, no wind)."""
    group = parser.add_argument_group(
        'race-day conditions',
        'air density from the barometric formula along the course elevation; any of '
        "temperature, pressure or altitude switches it on (default: the vehicle file's "
        'constant density, 25 °C for the pack)',
    )
    group.add_argument(
        '--conditions',
        metavar='FILE',
        help='conditions YAML (keys: '
        + ', '.join(key for key, _, _ in _CONDITION_FLAGS.values())
        + '); the flags below override it',
    )
    for flag, (key, kind, text) in _CONDITION_FLAGS.items():
        group.add_argument(
            flag, dest=key, metavar=key.rsplit('_', 1)[-1].upper(), type=kind, help=text
        )


def conditions_of(args: argparse.Namespace, base: Conditions | None = None) -> Conditions:
    """The :class:`Conditions` of :func:`add_conditions`' options (ConfigError naming the key).

    The ``--conditions`` file replaces ``base`` (default: none given); the flags override it.
    """
    from motorace.model.atmosphere import Conditions, load_conditions

    if args.conditions:
        base = load_conditions(args.conditions)
    base = base or Conditions()
    given = {
        key: getattr(args, key)
        for key, _, _ in _CONDITION_FLAGS.values()
        if getattr(args, key) is not None
    }
    return dataclasses.replace(base, **given)
