"""IMU to CoG: rotate the sensor into ``base_link`` and remove the lever-arm accelerations.

Frames (REP-103): ``imu_link`` at the sensor, ``base_link`` at the CoG, x forward, y left,
z up. ``r`` (``ImuParams.lever_arm_m``) is the vector **from the CoG to the IMU** in
``base_link``; ``mount_rpy_rad`` is the attitude of ``imu_link`` in ``base_link``
(``v_base = R_mount v_imu``). For a rigid body,

    a_imu = a_cg + α × r + ω × (ω × r)   ⇒   a_cg = a_imu − α × r − ω × (ω × r),

and the same holds for specific force (gravity is uniform). ω is the same everywhere on the
body. α = dω/dt comes from a Savitzky–Golay derivative (quadratic, centred window); the live
:meth:`ImuToCog.step` outputs the sample at the window centre, so it lags by half a window
(0.1 s by default) and then equals the whole-array :meth:`ImuToCog.transform`. A time gap
longer than 1.5 sample periods, a non-increasing stamp or a NaN sample restarts the window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import signal

from motorace.errors import DataError
from motorace.frames import rotation_rpy
from motorace.model.sensors import ImuParams

__all__ = ['CogSample', 'ImuBuffer', 'ImuToCog', 'lever_arm_acceleration']


def lever_arm_acceleration(omega: ArrayLike, alpha: ArrayLike, r: ArrayLike) -> np.ndarray:
    """α × r + ω × (ω × r): what a point at ``r`` feels beyond the reference point."""
    omega = np.asarray(omega, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    r = np.asarray(r, dtype=float)
    return np.cross(alpha, r) + np.cross(omega, np.cross(omega, r))


@dataclass(frozen=True, kw_only=True)
class CogSample:
    """Motion of the CoG in ``base_link``; arrays are (3,) live or (n, 3) replayed."""

    t_s: np.ndarray
    gyro_radps: np.ndarray
    accel_mps2: np.ndarray
    angular_accel_radps2: np.ndarray
    accel_std_mps2: np.ndarray


@dataclass(frozen=True, kw_only=True)
class ImuBuffer:
    """Live state: the last ``count`` samples (oldest first), already in ``base_link``."""

    t_s: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    count: int


class ImuToCog:
    """Transforms IMU samples to the CoG, live (:meth:`step`) or on whole arrays.

    Parameters
    ----------
    imu
        Mounting, lever arm, rate and noise (:class:`~motorace.model.sensors.ImuParams`).
    """

    def __init__(self, imu: ImuParams) -> None:
        self.imu = imu
        self.r = np.asarray(imu.lever_arm_m, dtype=float)
        self.R_mount = rotation_rpy(*imu.mount_rpy_rad)
        self.dt = 1.0 / imu.rate_hz
        half = max(1, round(imu.derivative_window_s * imu.rate_hz / 2))
        self.window = 2 * half + 1
        # dot(coeffs, ω[k-half : k+half+1]) = dω/dt at the centre sample k
        self.coeffs = signal.savgol_coeffs(self.window, 2, deriv=1, delta=self.dt, use='dot')
        sigma_alpha = imu.gyro_noise_radps * float(np.linalg.norm(self.coeffs))
        cross_var = sigma_alpha**2 * (self.r @ self.r - self.r**2)
        self.accel_std = np.sqrt(imu.accel_noise_mps2**2 + cross_var)

    def initial(self) -> ImuBuffer:
        """An empty live buffer."""
        return ImuBuffer(
            t_s=np.zeros(self.window),
            gyro=np.zeros((self.window, 3)),
            accel=np.zeros((self.window, 3)),
            count=0,
        )

    def _to_base(self, name: str, v: ArrayLike) -> np.ndarray:
        arr = np.asarray(v, dtype=float)
        if arr.shape[-1:] != (3,):
            raise DataError(f'IMU {name}: expected 3 components, got shape {arr.shape}')
        return arr @ self.R_mount.T

    def _output(
        self, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, alpha: np.ndarray
    ) -> CogSample:
        a_cg = accel - lever_arm_acceleration(gyro, alpha, self.r)
        return CogSample(
            t_s=t,
            gyro_radps=gyro,
            accel_mps2=a_cg,
            angular_accel_radps2=alpha,
            accel_std_mps2=np.broadcast_to(self.accel_std, a_cg.shape).copy(),
        )

    def step(
        self, buf: ImuBuffer, t_s: float, gyro: ArrayLike, accel: ArrayLike
    ) -> tuple[ImuBuffer, CogSample | None]:
        """Add one IMU sample (in ``imu_link``); returns the CoG sample at the window centre.

        Returns ``None`` until the window is full (after start, a gap or a NaN sample).
        """
        g = self._to_base('gyro', gyro)
        a = self._to_base('accel', accel)
        if not (np.isfinite(t_s) and np.all(np.isfinite(g)) and np.all(np.isfinite(a))):
            return self.initial(), None
        gap = buf.count and not (0.0 < t_s - buf.t_s[-1] < 1.5 * self.dt)
        count = 1 if gap else min(buf.count + 1, self.window)
        new = ImuBuffer(
            t_s=np.append(buf.t_s[1:], t_s),
            gyro=np.vstack([buf.gyro[1:], g]),
            accel=np.vstack([buf.accel[1:], a]),
            count=count,
        )
        if count < self.window:
            return new, None
        c = self.window // 2
        alpha = self.coeffs @ new.gyro
        return new, self._output(new.t_s[c], new.gyro[c], new.accel[c], alpha)

    def transform(self, t_s: ArrayLike, gyro: ArrayLike, accel: ArrayLike) -> CogSample:
        """Whole arrays (n,), (n, 3), (n, 3) in ``imu_link`` to the CoG.

        Contiguous runs (split at gaps) are differentiated separately; NaN samples stay NaN.
        """
        t = np.asarray(t_s, dtype=float)
        g = self._to_base('gyro', gyro)
        a = self._to_base('accel', accel)
        if g.shape != a.shape or g.shape[:1] != t.shape:
            raise DataError(f'IMU arrays disagree: t {t.shape}, gyro {g.shape}, accel {a.shape}')
        good = np.isfinite(t) & np.all(np.isfinite(g), axis=1) & np.all(np.isfinite(a), axis=1)
        alpha = np.full_like(g, np.nan)
        idx = np.flatnonzero(good)
        if idx.size:
            dt = np.diff(t[idx])
            breaks = np.flatnonzero((dt <= 0.0) | (dt >= 1.5 * self.dt)) + 1
            for run in np.split(idx, breaks):
                alpha[run] = self._derivative(g[run])
        return self._output(t, g, a, alpha)

    def _derivative(self, gyro: np.ndarray) -> np.ndarray:
        n = gyro.shape[0]
        if n >= self.window:
            return signal.savgol_filter(
                gyro, self.window, 2, deriv=1, delta=self.dt, axis=0, mode='interp'
            )
        if n >= 2:
            return np.gradient(gyro, self.dt, axis=0)
        return np.zeros_like(gyro)
