"""Corner speed limits: the envelope's (fig. 6.9) and the rider's (:mod:`motorace.model.rider`)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorace.errors import ModelError
from motorace.model.ggv import GGV
from motorace.model.rider import RiderParams, corner_utilisation

__all__ = ['SPEED_STEP_MPS', 'lateral_speed_limit', 'rider_lateral_speed_limit']

Array = NDArray[np.float64]
SPEED_STEP_MPS = 0.25
"""Uniform speed grid of the lap simulator's lookup tables and of the lateral limit, m/s."""


def lateral_speed_limit(ggv: GGV, curvature_1pm: ArrayLike, v_top_mps: float) -> Array:
    """Highest speed with ``v² |κ| ≤ a_y,max(v)`` at each point, capped at ``v_top_mps``.

    ``a_y,max(v)/v²`` decreases with speed, so the crossing is found by interpolating
    the curvature on that curve over the GGV's speed grid (exact for its tabulation).
    """
    kappa = np.abs(np.asarray(curvature_1pm, dtype=float))
    v = np.linspace(0.0, v_top_mps, math.ceil(v_top_mps / SPEED_STEP_MPS) + 1)[1:]
    k_lim = ggv.ay_max(v) / v**2  # decreasing in v
    if np.any(np.diff(k_lim) >= 0.0):
        raise ModelError('a_y,max(v)/v² must decrease with speed for the lateral limit')
    return np.interp(kappa, k_lim[::-1], v[::-1], left=v_top_mps, right=v[0])


def rider_lateral_speed_limit(
    ggv: GGV, curvature_1pm: ArrayLike, v_top_mps: float, rider: RiderParams, distance_m: ArrayLike
) -> Array:
    """The rider's corner speed: ``v² |κ| = u · a_y,max(v)`` at each point (rider module).

    ``u`` is the rider's corner utilisation at the session distance ``distance_m``, by the
    corner-speed class of the envelope speed :func:`lateral_speed_limit`; that is the limit
    of the curvature ``|κ| / u``. The full-effort rider gets the envelope speed itself.
    """
    v_env = lateral_speed_limit(ggv, curvature_1pm, v_top_mps)
    if rider.full_effort:
        return v_env
    u = corner_utilisation(rider, v_env, distance_m)
    return lateral_speed_limit(ggv, np.abs(np.asarray(curvature_1pm, dtype=float)) / u, v_top_mps)
