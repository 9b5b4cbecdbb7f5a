"""Compiled kernels of the model's hot loops (numba), the numpy/Python code as reference.

The lap simulator's forward/backward passes (:mod:`motorace.model.lapsim`, thesis
6.11–6.19, with the GGV and drive-map lookups they make) and the battery's linear
time-varying scan (:func:`motorace.model.battery.ltv_filter`) each have a compiled twin
in :mod:`motorace.model.kernels._jit`. The callers ask :func:`compiled` for it and run their
own Python/numpy code, the reference implementation, when it answers ``None``:

- the environment variable ``MOTORACE_KERNELS=reference`` (or ``0``, ``off``) forces the
  reference path (read at every call, so a test can switch it);
- numba not installed (``ImportError``): the reference path, silently.

``import numba`` costs about a second, so it happens only here, when a kernel first runs:
``motorace --help`` and the commands that simulate nothing never pay it. The compiled code
is cached on disk (numba's ``cache=True``, in ``__pycache__`` beside the module or
``NUMBA_CACHE_DIR``); a cold cache compiles each kernel once per process. The kernels
use no fast-math: the same IEEE operations in the same order as the reference, so their
results agree with it to the last bit on this machine (the tests allow 1e-12 relative:
``libm``'s ``asin`` may differ by an ulp between builds).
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

__all__ = ['ENV_VAR', 'compiled', 'lap_backward', 'lap_forward', 'ltv_scan', 'rear_slip']

Array = NDArray[np.float64]
Tables = tuple[tuple[Array, ...], Array]

ENV_VAR = 'MOTORACE_KERNELS'
_OFF = frozenset({'0', 'off', 'reference', 'false', 'no'})
_module: ModuleType | None = None
_tried = False


def compiled() -> ModuleType | None:
    """The compiled kernels (:mod:`motorace.model.kernels._jit`), or None: reference path."""
    global _module, _tried
    if os.environ.get(ENV_VAR, '').strip().lower() in _OFF:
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
    jit = compiled()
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
    jit = compiled()
    if jit is None:
        return None
    bus = _NO_BUS if vdc is None else np.ascontiguousarray(vdc, dtype=float)
    v_b = np.asarray(vb, dtype=float)
    lut, sc = tables
    vf, force, label = jit.forward(lut, sc, rows, v_b, bus, start, np.asarray(codes))
    return vf.tolist(), force.tolist(), label.tolist()


def ltv_scan(a: Array, u: Array, x0: float) -> Array | None:
    """``x[k+1] = a[k] x[k] + u[k]`` (x[0 … n]) compiled; None: run the reference."""
    jit = compiled()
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
    jit = compiled()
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
