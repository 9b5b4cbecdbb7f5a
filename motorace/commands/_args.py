"""Range-checked numeric option types for the subcommands' argparse parsers.

``parser.add_argument('--speed-mps', type=number(gt=0.0, le=150.0))`` rejects a value that
is not a finite number or lies outside its physical range with one line naming the option
and the value (``argument --speed-mps: 1e+09 is out of range: must be <= 150``), exit 2.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import Any

__all__ = ['CELL_TEMP_C', 'SOC', 'integer', 'number']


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
