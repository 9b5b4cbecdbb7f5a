"""The one place where SAE (model layer) and REP-103 (ROS edge) axes are converted.

Body axes
    SAE (thesis, ``motorace.model``): x forward, y right, z down.
    REP-103 ``base_link`` (ROS messages, ``motorace.estimation``): x forward, y left, z up.
    The two differ by a half turn about x, ``S = diag(1, -1, -1)``: a body vector converts
    as ``v' = S v`` and a rotation matrix as ``R' = S R S`` (``S`` is its own inverse).
World axes
    SAE world is NED (x north, y east, z down); REP-103 world is ENU (x east, y north,
    z up). A world vector converts by swapping x and y and negating z.
Euler angles (intrinsic z-y-x: yaw ψ, then pitch θ, then roll φ; ``R = Rz Ry Rx`` maps
body to world in both conventions)
    Roll keeps its sign (positive: right side down in both). Pitch changes sign (SAE
    positive nose up, REP-103 positive nose down), and so does the yaw *rate*; the yaw
    *angle* maps as ψ_ENU = π/2 − ψ_NED (heading from north clockwise vs from east
    anticlockwise).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    'BODY_FLIP',
    'body_rep103_to_sae',
    'body_sae_to_rep103',
    'enu_to_ned',
    'euler_rep103_to_sae',
    'euler_sae_to_rep103',
    'ned_to_enu',
    'quaternion_rpy',
    'rotation_rep103_to_sae',
    'rotation_rpy',
    'rotation_sae_to_rep103',
]

BODY_FLIP = np.diag([1.0, -1.0, -1.0])
"""``S``: maps body vectors between SAE and REP-103 (self-inverse)."""

_BODY_SIGN = np.array([1.0, -1.0, -1.0])


def _vec(v: ArrayLike) -> np.ndarray:
    arr = np.asarray(v, dtype=float)
    if arr.shape[-1:] != (3,):
        raise ValueError(f'expected vectors of length 3 on the last axis, got shape {arr.shape}')
    return arr


def body_sae_to_rep103(v: ArrayLike) -> np.ndarray:
    """Body vector(s) ``(..., 3)`` from SAE (x fwd, y right, z down) to REP-103."""
    return _vec(v) * _BODY_SIGN


def body_rep103_to_sae(v: ArrayLike) -> np.ndarray:
    """Body vector(s) ``(..., 3)`` from REP-103 (x fwd, y left, z up) to SAE."""
    return _vec(v) * _BODY_SIGN


def rotation_sae_to_rep103(R: ArrayLike) -> np.ndarray:
    """Rotation matrix (or stack ``(..., 3, 3)``) between SAE axes, expressed in REP-103."""
    R = np.asarray(R, dtype=float)
    return R * np.outer(_BODY_SIGN, _BODY_SIGN)


rotation_rep103_to_sae = rotation_sae_to_rep103  # S R S both ways


def ned_to_enu(v: ArrayLike) -> np.ndarray:
    """World vector(s) ``(..., 3)`` from north-east-down to east-north-up."""
    v = _vec(v)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_to_ned(v: ArrayLike) -> np.ndarray:
    """World vector(s) ``(..., 3)`` from east-north-up to north-east-down."""
    v = _vec(v)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def euler_sae_to_rep103(
    roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(roll, pitch, yaw) of the body in NED/SAE to the same attitude in ENU/REP-103."""
    return (
        np.asarray(roll, dtype=float),
        -np.asarray(pitch, dtype=float),
        np.pi / 2 - np.asarray(yaw, dtype=float),
    )


def euler_rep103_to_sae(
    roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(roll, pitch, yaw) of the body in ENU/REP-103 to the same attitude in NED/SAE."""
    return (
        np.asarray(roll, dtype=float),
        -np.asarray(pitch, dtype=float),
        np.pi / 2 - np.asarray(yaw, dtype=float),
    )


def quaternion_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion ``(x, y, z, w)`` of ``Rz(yaw) Ry(pitch) Rx(roll)`` (:func:`rotation_rpy`)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def rotation_rpy(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> np.ndarray:
    """Body-to-world rotation ``Rz(yaw) Ry(pitch) Rx(roll)``, shape ``(..., 3, 3)``.

    The same formula holds in either convention; feed it angles of one convention.
    """
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rows = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    shape = np.broadcast(cr, cp, cy).shape
    out = np.empty((*shape, 3, 3))
    for i in range(3):
        for j in range(3):
            out[..., i, j] = rows[i][j]
    return out
