"""Shared Kalman-filter pieces: Gaussian state, gated (Mahalanobis) EKF update, NaN checks.

Every estimator in :mod:`motorace.estimation` keeps an explicit, frozen :class:`Gaussian`
(mean ``x``, covariance ``P``) and calls :func:`ekf_update` for each measurement, which

- rejects a measurement containing NaN/inf (state unchanged, status ``'nan'``),
- gates it on the normalised innovation squared (NIS, the squared Mahalanobis distance
  of the innovation) against a chi-square quantile (status ``'gated'``),
- otherwise applies the Joseph-form update, which keeps ``P`` symmetric positive definite.

:class:`StateBox` tells a filter whose state went non-finite or out of its physical box
(after a numerically hopeless step), so that it re-initialises from the next good sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Literal

import numpy as np
from scipy import stats

__all__ = [
    'Gaussian',
    'StateBox',
    'UpdateInfo',
    'chi2_bound',
    'ekf_update',
    'iterated_update',
]

Status = Literal['ok', 'nan', 'gated']


@dataclass(frozen=True, kw_only=True)
class Gaussian:
    """Mean ``x`` (n,) and covariance ``P`` (n, n) of a filter state."""

    x: np.ndarray
    P: np.ndarray

    def std(self) -> np.ndarray:
        """One-sigma uncertainty of each state."""
        return np.sqrt(np.diag(self.P))


@dataclass(frozen=True, kw_only=True)
class UpdateInfo:
    """What happened to one measurement: status, innovation and its NIS."""

    status: Status
    innovation: np.ndarray
    nis: float

    @property
    def accepted(self) -> bool:
        """True when the measurement was used."""
        return self.status == 'ok'


@lru_cache(maxsize=64)
def chi2_bound(dim: int, prob: float) -> float:
    """Chi-square quantile with ``dim`` degrees of freedom (cached)."""
    return float(stats.chi2.ppf(prob, dim))


def ekf_update(
    state: Gaussian,
    z: np.ndarray,
    z_pred: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
    *,
    gate_prob: float | None = 0.9999,
    wrap: np.ndarray | None = None,
) -> tuple[Gaussian, UpdateInfo]:
    """Gated EKF measurement update (Joseph form).

    Parameters
    ----------
    state
        Prior mean and covariance.
    z, z_pred
        Measurement (m,) and its prediction h(x) (m,).
    H
        Measurement Jacobian (m, n).
    R
        Measurement noise covariance (m, m).
    gate_prob
        Chi-square probability of the validation gate; ``None`` disables gating.
    wrap
        Optional (m,) periods: innovations are wrapped into ±period/2 where > 0.

    Returns
    -------
    Gaussian, UpdateInfo
        The posterior (the prior itself when the measurement is rejected) and what happened.
    """
    z = np.atleast_1d(np.asarray(z, dtype=float))
    y = z - np.atleast_1d(z_pred)
    if not np.isfinite(y).all():
        return state, UpdateInfo(status='nan', innovation=y, nis=float('nan'))
    if wrap is not None:
        period = np.where(wrap > 0, wrap, 1.0)
        y = np.where(wrap > 0, (y + period / 2) % period - period / 2, y)
    H, R = np.asarray(H), np.asarray(R)
    H = H if H.ndim == 2 else np.atleast_2d(H)
    R = R if R.ndim == 2 else np.atleast_2d(R)
    PHt = state.P @ H.T
    if y.size == 1:  # scalar fast path: Joseph form as rank-one updates
        s_var = float(H[0] @ PHt[:, 0]) + float(R[0, 0])
        nis = float(y[0] * y[0] / s_var)
        if gate_prob is not None and nis > chi2_bound(1, gate_prob):
            return state, UpdateInfo(status='gated', innovation=y, nis=nis)
        k = PHt[:, 0] / s_var
        hp = PHt[:, 0]  # P Hᵀ = (H P)ᵀ
        kc, hc = k[:, None], hp[:, None]  # the outer products (np.outer) without its wrapper
        P = state.P - kc * hp - hc * k + kc * k * s_var
        return Gaussian(x=state.x + k * y[0], P=0.5 * (P + P.T)), UpdateInfo(
            status='ok', innovation=y, nis=nis
        )
    S = H @ PHt + R
    S_inv = np.linalg.inv(S)
    nis = float(y @ S_inv @ y)
    if gate_prob is not None and nis > chi2_bound(y.size, gate_prob):
        return state, UpdateInfo(status='gated', innovation=y, nis=nis)
    K = PHt @ S_inv
    I_KH = np.eye(state.x.size) - K @ H
    P = I_KH @ state.P @ I_KH.T + K @ R @ K.T
    return Gaussian(x=state.x + K @ y, P=0.5 * (P + P.T)), UpdateInfo(
        status='ok', innovation=y, nis=nis
    )


@dataclass(frozen=True, kw_only=True)
class StateBox:
    """Where a filter state may be: per-state bounds of the mean and largest variance."""

    names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    max_var: tuple[float, ...]

    @cached_property
    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bounds and variance limits as arrays (built once: ``fault`` runs every step)."""
        return np.asarray(self.lower), np.asarray(self.upper), np.asarray(self.max_var)

    def fault(self, state: Gaussian) -> str | None:
        """Why ``state`` is unusable (non-finite, outside the box, a bad variance), or None."""
        x, P = state.x, state.P
        # a finite sum has no NaN/inf term (an overflowing one is checked element-wise)
        if not math.isfinite(x.sum() + P.sum()) and not (
            np.isfinite(x).all() and np.isfinite(P).all()
        ):
            return 'non-finite state'
        lo, hi, max_var = self._arrays
        out = (x < lo) | (x > hi)
        if out.any():
            k = int(np.argmax(out))
            return f'{self.names[k]} {x[k]:.6g} outside [{lo[k]:.6g}, {hi[k]:.6g}]'
        var = P.diagonal()
        bad = (var < 0.0) | (var > max_var)
        if bad.any():
            k = int(np.argmax(bad))
            return f'{self.names[k]} variance {var[k]:.6g} out of range'
        return None


def iterated_update(
    state: Gaussian,
    z: np.ndarray,
    h_fn: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    R: np.ndarray,
    *,
    gate_prob: float | None = 0.9999,
    max_iter: int = 5,
    tol: float = 1e-9,
) -> tuple[Gaussian, UpdateInfo]:
    """Iterated EKF update (Gauss–Newton on the MAP cost) for strongly nonlinear h.

    ``h_fn(x)`` returns ``(h(x), H(x))``. Gating uses the innovation at the prior mean;
    each iteration relinearises at the latest estimate.
    """
    z = np.atleast_1d(np.asarray(z, dtype=float))
    R = np.atleast_2d(R)
    x0, P = state.x, state.P
    z_pred, H = h_fn(x0)
    first, info = ekf_update(state, z, z_pred, H, R, gate_prob=gate_prob)
    if not info.accepted:
        return first, info
    x = first.x
    for _ in range(max_iter - 1):
        z_pred, H = h_fn(x)
        H = np.atleast_2d(H)
        y = z - np.atleast_1d(z_pred) - H @ (x0 - x)
        PHt = P @ H.T
        K = PHt @ np.linalg.inv(H @ PHt + R)
        x_new = x0 + K @ y
        done = np.max(np.abs(x_new - x)) < tol
        x = x_new
        if done:
            break
    I_KH = np.eye(x0.size) - K @ H
    P_new = I_KH @ P @ I_KH.T + K @ R @ K.T
    return Gaussian(x=x, P=0.5 * (P_new + P_new.T)), info
