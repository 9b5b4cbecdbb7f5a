"""Lean (roll), pitch and speed: an EKF fusing gyro, accelerometer and delayed GPS speed.

Frames: REP-103 ``base_link`` at the CoG (x forward, y left, z up), ENU world, z-y-x Euler
angles. Roll φ is positive with the right side down (the same sign as in SAE); pitch θ is
positive nose down (the opposite of SAE, see :mod:`motorace.frames`). Inputs are the CoG
angular rate and specific force from :class:`~motorace.estimation.imu.ImuToCog`.

State ``x = [φ, θ, v, b_p, b_q, b_r]``: roll, pitch, speed along the body x axis and the
three gyro biases. Model (no side slip, velocity along body x):

- predict: Euler-angle kinematics with the bias-corrected rate ω = ω_m − b,
  φ̇ = p + (q sin φ + r cos φ) tan θ, θ̇ = q cos φ − r sin φ, and v̇ = f_x + g sin θ;
- gravity update (accelerometer y, z): the specific force of a body moving along its x axis,
  f = [v̇ − g sin θ, v r + g sin φ cos θ, −v q + g cos φ cos θ]; in a steady turn f_y = 0
  exactly when the lean equals the kinematic lean, so this also carries the tyre-width
  effect (a round tyre leans more than atan(a_y/g));
- kinematic-lean update: tan φ_eff = −v ψ̇ / g (thesis 4.23–4.28 balance, ``a_y = v ψ̇``)
  corrected for the crown radius t of a round tyre and the CoG height h (Cossalter):
  φ = φ_eff + asin(t sin φ_eff / (h − t));
- GPS speed update with latency compensation: a fix delivered at t measures v(t − L), which
  is predicted as v(t) minus the accelerometer speed gain over the last L seconds (kept in a
  short history in the state).

Every update rejects NaN and gates on the Mahalanobis distance (:func:`ekf_update`).
Neglected: CoG motion relative to the contact line during roll transients (≈ h φ̈), side
slip, suspension pitch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from motorace.estimation.kalman import Gaussian, UpdateInfo, ekf_update
from motorace.model.sensors import SensorParams

__all__ = [
    'RollEstimator',
    'RollOptions',
    'RollState',
    'RollTrack',
    'kinematic_lean',
]

G = 9.81
ROLL, PITCH, SPEED, BP, BQ, BR = range(6)
_EYE6 = np.eye(6)
_EYE6.flags.writeable = False


def _crown_lean(
    a_y: ArrayLike, crown_radius_m: float, h_cg_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Lean for lateral acceleration ``a_y = v ψ̇`` (left +) and dφ/da_y."""
    a_y = np.asarray(a_y, dtype=float)
    phi_eff = np.arctan2(-a_y, G)
    ratio = crown_radius_m * np.sin(phi_eff) / (h_cg_m - crown_radius_m)
    gain = 1.0 + crown_radius_m * np.cos(phi_eff) / (
        (h_cg_m - crown_radius_m) * np.sqrt(1.0 - ratio**2)
    )
    return phi_eff + np.arcsin(ratio), -gain * G / (G**2 + a_y**2)


def _crown_lean_scalar(a_y: float, crown_radius_m: float, h_cg_m: float) -> tuple[float, float]:
    """:func:`_crown_lean` of one Python float (the same operations, without numpy)."""
    phi_eff = math.atan2(-a_y, G)
    ratio = crown_radius_m * math.sin(phi_eff) / (h_cg_m - crown_radius_m)
    gain = 1.0 + crown_radius_m * math.cos(phi_eff) / (
        (h_cg_m - crown_radius_m) * math.sqrt(1.0 - ratio * ratio)
    )
    return phi_eff + math.asin(ratio), -gain * G / (G**2 + a_y * a_y)


def kinematic_lean(
    speed_mps: ArrayLike, yaw_rate_radps: ArrayLike, crown_radius_m: float, h_cg_m: float
) -> np.ndarray:
    """Steady-turn lean of a bike on round tyres (right side down +; REP-103 yaw rate).

    tan φ_eff = −v ψ̇ / g, then φ = φ_eff + asin(t sin φ_eff / (h − t)) (t: crown radius).
    """
    a_y = np.asarray(speed_mps) * np.asarray(yaw_rate_radps)
    return _crown_lean(a_y, crown_radius_m, h_cg_m)[0]


@dataclass(frozen=True, kw_only=True)
class RollOptions:
    """Tuning of the roll filter (noise terms are 1σ).

    Parameters
    ----------
    latency_compensation
        Compare GPS speed with the predicted speed L seconds ago (off: with the current one).
    use_gravity, use_kinematic
        Which attitude updates to apply.
    accel_model_noise_mps2
        Unmodelled specific force (vibration, roll-transient CoG motion), added to the
        accelerometer noise in the gravity update.
    kinematic_noise_rad
        Model error of the steady-turn kinematic lean.
    max_dt_s
        Longer prediction steps are IMU dropouts: the state is held and P inflated.
    dropout_rate_radps
        Attitude-rate uncertainty used to inflate P over a dropout.
    gate_prob
        Chi-square probability of the validation gates.
    max_gated
        After this many GPS speeds gated in a row the speed state is deemed lost: its
        variance is inflated by the innovation squared and the next fix is accepted.
    """

    latency_compensation: bool = True
    use_gravity: bool = True
    use_kinematic: bool = True
    accel_model_noise_mps2: float = 0.3
    kinematic_noise_rad: float = 0.05
    max_dt_s: float = 0.1
    dropout_rate_radps: float = 0.5
    gate_prob: float = 0.9999
    max_gated: int = 5


@dataclass(frozen=True, kw_only=True)
class RollState:
    """Filter state: time, Gaussian over ``x``, speed-gain history, GPS gate lock-out count."""

    t_s: float
    filt: Gaussian
    hist_t: np.ndarray
    hist_gain: np.ndarray
    n_gated: int = 0

    @property
    def roll_rad(self) -> float:
        """Lean angle, right side down positive."""
        return float(self.filt.x[ROLL])

    @property
    def roll_std_rad(self) -> float:
        """One-sigma uncertainty of the lean angle."""
        return float(np.sqrt(self.filt.P[ROLL, ROLL]))


@dataclass(frozen=True, kw_only=True)
class RollTrack:
    """Replay output: state mean and 1σ at each IMU sample (columns as in ``x``)."""

    t_s: np.ndarray
    x: np.ndarray
    std: np.ndarray
    gps_status: tuple[str, ...]

    @property
    def roll_rad(self) -> np.ndarray:
        """Lean angle at each sample."""
        return self.x[:, ROLL]

    @property
    def pitch_rad(self) -> np.ndarray:
        """Pitch (REP-103, nose down positive) at each sample."""
        return self.x[:, PITCH]


def _with_filt(state: RollState, filt: Gaussian, n_gated: int | None = None) -> RollState:
    """``state`` with a new Gaussian (``dataclasses.replace`` without its per-call cost)."""
    n = state.n_gated if n_gated is None else n_gated
    return RollState(
        t_s=state.t_s, filt=filt, hist_t=state.hist_t, hist_gain=state.hist_gain, n_gated=n
    )


class RollEstimator:
    """EKF for lean, pitch, speed and gyro biases; see the module docstring.

    Parameters
    ----------
    sensors
        IMU/GPS noise and latency, crown radius (:class:`SensorParams`).
    h_cg_m
        CoG height above ground (for the crown-radius correction).
    options
        Filter tuning.
    """

    def __init__(
        self, sensors: SensorParams, h_cg_m: float, options: RollOptions | None = None
    ) -> None:
        self.sensors = sensors
        self.h_cg_m = h_cg_m
        self.opt = options or RollOptions()
        imu = sensors.imu
        self.latency_s = sensors.gps.latency_s if self.opt.latency_compensation else 0.0
        self.n_hist = int(np.ceil(self.latency_s * imu.rate_hz * 1.5)) + 3
        self._walk = np.eye(3) * imu.gyro_bias_walk_radps2**2

    def initial(
        self,
        t_s: float = 0.0,
        speed_mps: float = 0.0,
        speed_std: float = 30.0,
        gyro: ArrayLike | None = None,
    ) -> RollState:
        """Level ± 0.1 rad, biases 0 ± 0.02 rad/s, speed ± ``speed_std``; the lean below.

        Upright ± 0.8 rad; with the first gyro sample and a known speed (σ ≤ 5 m/s, above
        3 m/s) at the steady-turn lean of that yaw rate (4.26 with the crown correction,
        ``ψ̇ = sign(ω_z) |(ω_y, ω_z)|``) ± 0.15 rad, so a start mid-corner does not have to
        find a 50° lean through gated updates.
        """
        phi, phi_var = 0.0, 0.8**2
        if gyro is not None and speed_mps > 3.0 and speed_std <= 5.0:
            w = np.asarray(gyro, dtype=float)
            if np.all(np.isfinite(w)):
                yaw_rate = float(np.copysign(np.hypot(w[1], w[2]), w[2]))
                phi = float(kinematic_lean(speed_mps, yaw_rate, self.sensors.crown_radius_m,
                                           self.h_cg_m))  # fmt: skip
                phi_var = 0.15**2
        P = np.diag([phi_var, 0.1**2, speed_std**2, 0.02**2, 0.02**2, 0.02**2])
        x = np.array([phi, 0.0, speed_mps, 0.0, 0.0, 0.0])
        return RollState(
            t_s=t_s,
            filt=Gaussian(x=x, P=P),
            hist_t=np.full(self.n_hist, t_s),
            hist_gain=np.zeros(self.n_hist),
        )

    def predict(
        self, state: RollState, dt_s: float, gyro: ArrayLike, accel: ArrayLike
    ) -> RollState:
        """Propagate by ``dt_s`` with the CoG rate and specific force (base_link)."""
        gyro = np.asarray(gyro, dtype=float)
        accel = np.asarray(accel, dtype=float)
        x, P = state.filt.x, state.filt.P
        imu = self.sensors.imu
        finite = math.isfinite(gyro.sum() + accel.sum()) or (
            np.isfinite(gyro).all() and np.isfinite(accel).all()
        )
        if not finite or dt_s > self.opt.max_dt_s or dt_s <= 0.0:
            dt = max(dt_s, 0.0)
            q = (self.opt.dropout_rate_radps * dt) ** 2
            Q = np.diag([q, q, (5.0 * dt) ** 2, 0.0, 0.0, 0.0])
            Q[BP:, BP:] = np.eye(3) * imu.gyro_bias_walk_radps2**2 * dt
            filt = Gaussian(x=x, P=P + Q)
            return self._advance(state, filt, dt, 0.0)
        # scalar arithmetic on Python floats: the same IEEE operations as on numpy scalars
        phi, th, _, bp, bq, br = x.tolist()
        wp, wq, wr = gyro.tolist()
        p, q_, r = wp - bp, wq - bq, wr - br
        sf, cf, tt, ct = math.sin(phi), math.cos(phi), math.tan(th), math.cos(th)
        vdot = float(accel[0]) + G * math.sin(th)
        xdot = np.array([p + (q_ * sf + r * cf) * tt, q_ * cf - r * sf, vdot, 0.0, 0.0, 0.0])
        A = np.zeros((6, 6))
        A[ROLL] = [(q_ * cf - r * sf) * tt, (q_ * sf + r * cf) / ct**2, 0.0, -1.0,
                   -sf * tt, -cf * tt]  # fmt: skip
        A[PITCH] = [-q_ * sf - r * cf, 0.0, 0.0, 0.0, -cf, sf]
        A[SPEED, PITCH] = G * ct
        F = _EYE6 + A * dt_s
        # gyro and accelerometer noise enter through the rate and v̇ inputs
        Gw = -A[:, BP:] * dt_s
        Q = Gw @ Gw.T * imu.gyro_noise_radps**2
        Q[SPEED, SPEED] += (imu.accel_noise_mps2 * dt_s) ** 2 + (0.05 * dt_s) ** 2
        Q[BP:, BP:] += self._walk * dt_s
        P = F @ P @ F.T + Q
        filt = Gaussian(x=x + xdot * dt_s, P=0.5 * (P + P.T))
        return self._advance(state, filt, dt_s, vdot * dt_s)

    def _advance(self, state: RollState, filt: Gaussian, dt: float, gain: float) -> RollState:
        t = state.t_s + dt
        hist_t, hist_gain = np.empty(self.n_hist), np.empty(self.n_hist)
        hist_t[:-1], hist_t[-1] = state.hist_t[1:], t
        hist_gain[:-1], hist_gain[-1] = state.hist_gain[1:], state.hist_gain[-1] + gain
        return RollState(
            t_s=t, filt=filt, hist_t=hist_t, hist_gain=hist_gain, n_gated=state.n_gated
        )

    def update_attitude(
        self, state: RollState, gyro: ArrayLike, accel: ArrayLike
    ) -> tuple[RollState, UpdateInfo]:
        """Gravity (accelerometer y, z) and kinematic-lean updates, applied jointly.

        The kinematic lean enters as the pseudo-measurement 0 = φ − φ_kin(x, ω). Both rows
        use the measured pitch and yaw rates, so their gyro noise is propagated into a full
        measurement covariance ``R = diag(R_model) + J Σ_gyro Jᵀ`` (no double counting).
        """
        x = state.filt.x
        gyro = np.asarray(gyro, dtype=float)
        accel = np.asarray(accel, dtype=float)
        phi, th, v, _, bq, br = x.tolist()
        q_, r = float(gyro[1]) - bq, float(gyro[2]) - br
        sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
        imu = self.sensors.imu
        z, z_pred, H, J, var = [], [], [], [], []
        if self.opt.use_gravity:
            z += [float(accel[1]), float(accel[2])]
            z_pred += [v * r + G * sf * ct, -v * q_ + G * cf * ct]
            Hg = np.zeros((2, 6))
            Hg[0, [ROLL, PITCH, SPEED, BR]] = [G * cf * ct, -G * sf * st, r, -v]
            Hg[1, [ROLL, PITCH, SPEED, BQ]] = [-G * sf * ct, -G * cf * st, -q_, v]
            H += list(Hg)
            J += [[0.0, v], [-v, 0.0]]  # d h / d (q, r)
            var += [imu.accel_noise_mps2**2 + self.opt.accel_model_noise_mps2**2] * 2
        if self.opt.use_kinematic:
            yaw_rate = (q_ * sf + r * cf) / ct
            phi_kin, d_ay = _crown_lean_scalar(
                v * yaw_rate, self.sensors.crown_radius_m, self.h_cg_m
            )
            d_yaw, d_v = d_ay * v, d_ay * yaw_rate  # d φ_kin / d ψ̇, d φ_kin / d v
            jq, jr = d_yaw * sf / ct, d_yaw * cf / ct
            Hk = np.zeros(6)
            Hk[:] = [1.0 - d_yaw * (q_ * cf - r * sf) / ct, -d_yaw * yaw_rate * math.tan(th),
                     -d_v, 0.0, jq, jr]  # fmt: skip
            z.append(0.0)
            z_pred.append(phi - phi_kin)
            H.append(Hk)
            J.append([-jq, -jr])
            var.append(self.opt.kinematic_noise_rad**2)
        if not z:
            return state, UpdateInfo(status='ok', innovation=np.zeros(0), nis=0.0)
        Jm = np.array(J)
        R = np.diag(var) + Jm @ Jm.T * imu.gyro_noise_radps**2
        filt, info = ekf_update(
            state.filt, np.array(z), np.array(z_pred), np.array(H), R,
            gate_prob=self.opt.gate_prob,
        )  # fmt: skip
        return _with_filt(state, filt), info

    def update_gps_speed(
        self, state: RollState, speed_mps: float, speed_std: float | None = None
    ) -> tuple[RollState, UpdateInfo]:
        """GPS ground speed delivered now, measured ``latency_s`` ago."""
        x = state.filt.x
        past = np.interp(state.t_s - self.latency_s, state.hist_t, state.hist_gain)
        z_pred = x[SPEED] - (state.hist_gain[-1] - past)
        H = np.zeros((1, 6))
        H[0, SPEED] = 1.0
        std = self.sensors.gps.speed_noise_mps if speed_std is None else speed_std
        prior = state.filt
        gate: float | None = self.opt.gate_prob
        if state.n_gated >= self.opt.max_gated:  # locked out: the speed state is wrong
            P = prior.P.copy()
            P[SPEED, SPEED] += (speed_mps - z_pred) ** 2
            prior, gate = Gaussian(x=prior.x, P=P), None
        filt, info = ekf_update(
            prior, np.atleast_1d(speed_mps), np.atleast_1d(z_pred), H,
            np.array([[std**2]]), gate_prob=gate,
        )  # fmt: skip
        n_gated = state.n_gated + 1 if info.status == 'gated' else 0
        return _with_filt(state, filt, n_gated), info

    def step(self, state: RollState, dt_s: float, gyro: ArrayLike, accel: ArrayLike) -> RollState:
        """Predict with one IMU sample, then apply the enabled attitude updates."""
        state = self.predict(state, dt_s, gyro, accel)
        return self.update_attitude(state, gyro, accel)[0]

    def replay(
        self,
        t_s: ArrayLike,
        gyro: ArrayLike,
        accel: ArrayLike,
        gps_t_s: ArrayLike,
        gps_speed_mps: ArrayLike,
    ) -> RollTrack:
        """Run over whole arrays: IMU (n,), (n, 3), (n, 3) and GPS arrival times and speeds.

        GPS arrival times share the IMU clock; a fix is applied once the filter reaches it
        (fed from ``ImuToCog``, whose output lags by half its window, the filter time
        is the CoG sample time).

        The filter starts at the median of the first five GPS speeds (at rest if none), at
        the steady-turn lean of the first gyro sample (:meth:`initial`).
        """
        t = np.asarray(t_s, dtype=float)
        gyro = np.asarray(gyro, dtype=float)
        accel = np.asarray(accel, dtype=float)
        gt = np.asarray(gps_t_s, dtype=float)
        gv = np.asarray(gps_speed_mps, dtype=float)
        first = gv[np.isfinite(gv)][:5]
        v0 = float(np.median(first)) if first.size else 0.0
        state = self.initial(t[0], speed_mps=v0, speed_std=3.0, gyro=gyro[0] if t.size else None)
        xs, stds, status = np.empty((t.size, 6)), np.empty((t.size, 6)), []
        j = 0
        for k in range(t.size):
            dt = t[k] - state.t_s if k else 0.0
            if k:
                state = self.step(state, dt, gyro[k], accel[k])
            while j < gt.size and gt[j] <= t[k]:
                state, info = self.update_gps_speed(state, gv[j])
                status.append(info.status)
                j += 1
            xs[k] = state.filt.x
            stds[k] = state.filt.std()
        return RollTrack(t_s=t, x=xs, std=stds, gps_status=tuple(status))
