"""Compiled kernels of the model's hot loops (numba), the numpy/Python code as reference.

The lap simulator's forward/backward passes (:mod:`motorace.model.lapsim`, thesis
6.11–6.19, with the GGV and drive-map lookups they make), the rear tyre's slip reported
along the lap (:func:`motorace.model.ggv.rear_slip`, the MF inverses of 4.1–4.2) and the
battery's linear time-varying scan (:func:`motorace.model.battery.ltv_filter`, 5.23–5.25)
each have a compiled twin in :mod:`motorace.model.kernels._jit`. The wrappers here answer
``None`` when the caller is to run its own code, the reference implementation:

- ``MOTORACE_KERNELS=reference`` (or ``0``, ``off``): always the reference;
  ``MOTORACE_KERNELS=compiled`` (or ``1``, ``on``): always the kernels; unset (``auto``):
  the kernels for a call of at least :data:`AUTO_MIN_POINTS` points (a TT lap, a run of
  laps), the reference below (a single lap of a short circuit costs less in Python than
  numba's start-up, about 0.8 s of CPU per process: import and cache load). The choice
  depends on the call alone, never on what the process ran before, so a computation gives
  the same numbers in any process. Read at every call (a test can switch it);
- numba not installed (``ImportError``): the reference, silently.

``import numba`` happens here, when a kernel first runs: ``motorace --help`` and commands
that simulate nothing never pay it. The compiled code is cached on disk (``cache=True``,
in ``__pycache__`` beside the module or ``NUMBA_CACHE_DIR``); a cold cache compiles each
kernel once per process (about 5 s for all). The lap passes use no fast-math, the same
IEEE operations in the same order as the reference: their results are bit-identical. The
battery scan is the recursion itself where the reference evaluates its closed form
(cumulative products and sums), and the slip solves the reference's equations by regula
falsi instead of 60 bisections: both agree with the reference to about 1e-12 relative.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from motorace.model.vehicle import Vehicle

__all__ = [
    'AUTO_MIN_POINTS',
    'ENV_VAR',
    'compiled',
    'lap_backward',
    'lap_forward',
    'ltv_scan',
    'rear_slip',
]

Array = NDArray[np.float64]
Tables = tuple[tuple[Array, ...], Array]

ENV_VAR = 'MOTORACE_KERNELS'
#: Points of a call from which ``auto`` runs the kernels (25 km of course at 5 m).
AUTO_MIN_POINTS = 5000
_OFF = frozenset({'0', 'off', 'reference', 'false', 'no'})
_ON = frozenset({'1', 'on', 'compiled', 'true', 'yes'})
_module: ModuleType | None = None
_tried = False


def compiled(points: int | None = None) -> ModuleType | None:
    """The kernels (:mod:`motorace.model.kernels._jit`) for a call of ``points``, or None.

    None: run the reference (see the module docstring; ``points=None``: any size).
    """
    global _module, _tried
    choice = os.environ.get(ENV_VAR, '').strip().lower()
    if choice in _OFF:
        return None
    if choice not in _ON and points is not None and points < AUTO_MIN_POINTS:
        return None
    if not _tried:
        _tried = True
        try:
            from motorace.model.kernels import _jit
        except ImportError:
            _jit = None  # type: ignore[assignment]
        _module = _jit
    return _module


def lap_backward(tables: Tables, rows: Array, v_end: float) -> list[float] | None:
    """The lap's braking envelope, compiled; None: run the reference (``lapsim``).

    ``tables``: :attr:`~motorace.model.laptables.LapTables.arrays`; ``rows``: the course
    (:mod:`motorace.model.kernels._jit` lists both).
    """
    jit = compiled(rows.shape[1])
    if jit is None:
        return None
    vb: list[float] = jit.backward(*tables, rows, float(v_end)).tolist()
    return vb


def lap_forward(
    tables: Tables,
    rows: Array,
    vb: Sequence[float],
    vdc: Array | None,
    start: tuple[float, int, float, float],
    codes: Sequence[int],
) -> tuple[list[float], list[float], list[int]] | None:
    """The lap's traction pass, compiled; None: run the reference (``lapsim``).

    ``start`` = (v0, first unpowered point, penalty speed, stalled speed); ``codes``: the
    step labels PART, COAST, REGEN, BRAKING, STALLED, MOTOR, TORQUE_LIMIT, TYRE; ``vdc``
    the bus voltage per point (full mode) or None (fast mode).
    """
    jit = compiled(rows.shape[1])
    if jit is None:
        return None
    bus = _NO_BUS if vdc is None else np.ascontiguousarray(vdc, dtype=float)
    v_b = np.asarray(vb, dtype=float)
    lut, sc = tables
    vf, force, label = jit.forward(lut, sc, rows, v_b, bus, start, np.asarray(codes))
    return vf.tolist(), force.tolist(), label.tolist()


def ltv_scan(a: Array, u: Array, x0: float) -> Array | None:
    """``x[k+1] = a[k] x[k] + u[k]`` (x[0 … n]) compiled; None: run the reference."""
    jit = compiled(np.size(a))
    if jit is None:
        return None
    out: Array = jit.ltv_scan(
        np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(u, dtype=float), float(x0)
    )
    return out


def rear_slip(
    vehicle: Vehicle, v_mps: Array, ay_mps2: Array, roll_rad: Array, fx_rear_n: Array
) -> Array | None:
    """:func:`motorace.model.ggv.rear_slip`, compiled; None: run that reference.

    The loads as the reference takes them, then the MF inverses (bisections of the same
    brackets and counts) point by point.
    """
    jit = compiled(max(np.size(v_mps), np.size(fx_rear_n)))
    if jit is None:
        return None
    from motorace.model.chassis import normal_loads
    from motorace.model.tyre import _ALPHA_CAP_RAD, tyres_of

    _, rear = tyres_of(vehicle.tyres)
    fields = jit.TYRE_FIELDS
    coeffs = np.array(
        [getattr(rear, f) for f in fields[:2]] + [getattr(rear.coeffs, f) for f in fields[2:]]
    )
    phi = np.abs(np.asarray(roll_rad, dtype=float))
    fx = np.asarray(fx_rear_n, dtype=float)
    _, fz_r = normal_loads(vehicle, v_mps, phi, fx)
    fz_r = np.maximum(fz_r, 0.0)
    fy_r = fz_r * np.abs(np.asarray(ay_mps2, dtype=float)) / vehicle.chassis.gravity_mps2
    shape = np.broadcast(fz_r, fy_r, phi, fx).shape
    fz, fy, lean, force = (
        np.broadcast_to(x, shape).astype(float).ravel() for x in (fz_r, fy_r, phi, fx)
    )
    out: Array = jit.rear_slip(coeffs, fz, fy, lean, force, _ALPHA_CAP_RAD).reshape(shape)
    return out


_NO_BUS = np.empty(0)
