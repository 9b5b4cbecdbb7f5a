"""Named check sets: a bike's frame repairs that a DBC cannot state (``checks:`` of a mapping).

A check sees each frame the DBC decoded and gated (:mod:`motorace.io.candecode`): the
message name, the payload and the physical values. It returns a :class:`Verdict`: a reason
to reject the frame (counted under that reason), or values to replace (glitches set to NaN,
counted per reason in ``nan``). A bike whose DBC says everything needs none.

``emoto``: the eMoto BMS frames look mis-assembled at times (``motorace/data/emoto/README.md``):

- any all-zero BMS frame is a missing one (``bms_all_zero``);
- pack temperatures (``BMS_TEMPS``) outside 1–100 °C: mis-assembled
  (``bms_temperature_misassembled``);
- cell frames with a zero (no value) cell slot or non-zero padding: mis-assembled
  (``bms_cells_misassembled``); cells outside 2.5–4.25 V or more than 0.4 V from the frame's
  median are glitches set to NaN (``bms_cell_glitch``);
- pack voltages outside [2.5, 4.25] V × the pack's cells are NaN
  (``bms_pack_voltage_implausible``); the total is NaN then, or when it is more than 10 % off
  the sum of the packs (``bms_total_implausible``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np

__all__ = ['CHECKS', 'OK', 'Check', 'Verdict', 'emoto']


class Verdict(NamedTuple):
    """What a check makes of a frame (see the module docstring)."""

    reject: str = ''
    values: Mapping[str, Any] | None = None
    nan: Mapping[str, int] = {}


OK = Verdict()
Check = Callable[[str, bytes, Mapping[str, Any]], Verdict]

_CELL_MIN_V, _CELL_MAX_V, _CELL_SPREAD_V = 2.5, 4.25, 0.4
_TEMP_MIN_C, _TEMP_MAX_C = 1, 100
_PACK_CELLS = np.array((5, 6, 6, 6, 6))


def _packs(values: Mapping[str, Any]) -> Verdict:
    packs = np.array([values[f'pack_{i}'] for i in range(1, 6)], dtype=float)
    bad = (packs < _PACK_CELLS * _CELL_MIN_V) | (packs > _PACK_CELLS * _CELL_MAX_V)
    packs[bad] = np.nan
    nan = {'bms_pack_voltage_implausible': int(bad.sum())} if bad.any() else {}
    total = float(values['total'])
    if bad.any() or abs(total - packs.sum()) > 0.1 * packs.sum():
        nan['bms_total_implausible'] = 1
        total = math.nan
    out = dict(values) | {f'pack_{i}': float(v) for i, v in enumerate(packs, start=1)}
    return Verdict(values=out | {'total': total}, nan=nan)


def _cells(message: str, data: bytes, values: Mapping[str, Any]) -> Verdict:
    first = message == 'BMS_CELLS_1'
    raw = data[1:6] if first else data[:6]
    if not all(raw) or data[6] or data[7]:
        return Verdict('bms_cells_misassembled')
    names = [f'cell_{i}' for i in range(1, len(raw) + 1)]
    volts = np.array([values[n] for n in names], dtype=float)
    bad = (volts < _CELL_MIN_V) | (volts > _CELL_MAX_V)
    bad |= np.abs(volts - np.median(volts)) > _CELL_SPREAD_V
    if not bad.any():
        return OK
    volts[bad] = np.nan
    out = dict(values) | {n: float(v) for n, v in zip(names, volts, strict=True)}
    return Verdict(values=out, nan={'bms_cell_glitch': int(bad.sum())})


def emoto(message: str, data: bytes, values: Mapping[str, Any]) -> Verdict:
    """The eMoto BMS repairs (module docstring); controller frames pass unchanged."""
    if not message.startswith('BMS_'):
        return OK
    if not any(data):
        return Verdict('bms_all_zero')
    if message == 'BMS_PACKS':
        return _packs(values)
    if message == 'BMS_TEMPS':
        temps = [values[f'temperature_{i}'] for i in (1, 2, 3)]
        if not all(_TEMP_MIN_C <= x <= _TEMP_MAX_C for x in temps):
            return Verdict('bms_temperature_misassembled')
        return OK
    return _cells(message, data, values)


CHECKS: Mapping[str, Check] = {'emoto': emoto}
"""The check sets a mapping may name."""
