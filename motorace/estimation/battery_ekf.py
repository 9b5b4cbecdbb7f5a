"""Battery state EKF on the RC-1 + hysteresis + thermal pack model (thesis 5.22–5.28).

State ``x = [soc, i_rc1, h, T_cell, ρ]``: energy SOC (5.6), the RC-branch cell current
(5.28), the Plett hysteresis state h1 (5.23), the cell temperature (°C, 5.24–5.25) and a
resistance-growth factor ρ that scales R0 and R1 (1 = the fitted maps). Inputs: measured
pack current (discharge positive), air temperature, road speed (duct cooling). Measurements:
pack terminal voltage (5.27 plus R_DC) and cell temperature.

The model is the one of :class:`motorace.model.battery.Pack` (the same OCV table, (5.26)
maps, hysteresis and thermal update), evaluated on scalars with analytic Jacobians so that
a predict + update costs well under 100 µs. Per step the SOC advance is linearised
(``Δsoc = −i Δt OCV / (3600 Q E_ah)``, second-order exact for 0.1 s steps) and the RC and
hysteresis Jacobians ignore the weak dependence of τ1 on T and OCV.

Current-sensor gain error is modelled as SOC process noise: a gain uncertainty σ_g
correlated over ``gain_correlation_s`` adds ``(σ_g |i| Δt / 3600 Q E)² · τ_c / Δt`` per step.
A missing (NaN) current is a dropout: the state is held and SOC uncertainty grows with
``dropout_current_std_a``. Measurements with NaN are skipped; the rest are gated
(Mahalanobis, :func:`~motorace.estimation.kalman.ekf_update`). A voltage far from the
prediction (NIS > ``iterate_nis``) uses the iterated update (the OCV curve is strongly
nonlinear over a 20 % SOC error); after ``max_gated`` gated voltages in a row the SOC
variance is raised to explain the innovation. The mean is clipped into the physical box
(h in [−1, 1]). SOC and hysteresis are only separable through their different dynamics
(the OCV is flat mid-range: 1 % SOC ≈ 3–10 mV per cell, M1 h up to 30 mV).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motorace.errors import DataError
from motorace.estimation.kalman import (
    Gaussian,
    StateBox,
    UpdateInfo,
    ekf_update,
    iterated_update,
)
from motorace.model.battery import Pack, resistance_map
from motorace.model.cooling import duct_conductance_wpk
from motorace.model.thermal import KELVIN_OFFSET, cooling_conductance_wpk

__all__ = [
    'HYS',
    'IRC',
    'RHO',
    'SOC',
    'STATE_BOX',
    'TEMP',
    'BatteryEKF',
    'BatteryEstimate',
    'BatteryOptions',
    'BatteryTrack',
    'PowerLimits',
    'map_and_slopes',
]

SOC, IRC, HYS, TEMP, RHO = range(5)
_GRID = 4001
_LOWER = np.array([-0.05, -np.inf, -1.0, -50.0, 0.3])  # physical bounds of the state
_UPPER = np.array([1.05, np.inf, 1.0, 150.0, 5.0])
STATE_BOX = StateBox(
    names=('SOC', 'RC current', 'hysteresis', 'cell temperature', 'resistance factor'),
    lower=tuple(_LOWER),
    upper=tuple(_UPPER),
    max_var=(1.0, 1e8, 10.0, 1e4, 100.0),
)
"""Where the filter state may be; outside it the estimate is re-initialised."""


def map_and_slopes(
    coeffs: tuple[tuple[float, ...], ...], t_c: float, ocv: float
) -> tuple[list[float], list[float], list[float]]:
    """(5.26) maps with their ∂/∂T and ∂/∂OCV, for each coefficient set a1…a8 (scalars).

    ``X = a1 e^(−a2 T) + (a3 T + a4)(a5 (OCV + a8)² + a6 (OCV + a8) + a7)``.
    """
    values, d_t, d_ocv = [], [], []
    for a1, a2, a3, a4, a5, a6, a7, a8 in coeffs:
        x = ocv + a8
        quad = (a5 * x + a6) * x + a7
        e = a1 * math.exp(-a2 * t_c)
        lin = a3 * t_c + a4
        values.append(e + lin * quad)
        d_t.append(-a2 * e + a3 * quad)
        d_ocv.append(lin * (2 * a5 * x + a6))
    return values, d_t, d_ocv


@dataclass(frozen=True, kw_only=True)
class BatteryOptions:
    """Noise and limit settings of the battery EKF (1σ values).

    Parameters
    ----------
    voltage_noise_cell_v
        Voltage noise per cell; the pack measurement noise is this × cells in series.
    temperature_noise_c
        Cell-temperature sensor noise.
    current_noise_a
        Pack current sensor white noise.
    current_gain_std
        Current-sensor gain uncertainty (fraction).
    gain_correlation_s
        Correlation time of the gain error.
    rc_noise_a, hysteresis_noise, temperature_process_c, rho_walk
        Per-√s random walks on i_rc1, h, T and ρ (model error).
    dropout_current_std_a
        Pack-current uncertainty assumed while the current is missing.
    v_min_cell_v, v_max_cell_v
        Terminal-voltage window for the available-power limits.
    gate_prob
        Chi-square probability of the validation gates.
    iterate_nis
        Voltage innovations with a larger NIS use the iterated update.
    max_gated
        After this many voltages gated in a row the SOC variance is raised by the SOC error
        that would explain the innovation, and the next voltage is accepted.
    """

    voltage_noise_cell_v: float = 0.005
    temperature_noise_c: float = 0.5
    current_noise_a: float = 1.0
    current_gain_std: float = 0.005
    gain_correlation_s: float = 60.0
    rc_noise_a: float = 0.5
    hysteresis_noise: float = 0.002
    temperature_process_c: float = 0.02
    rho_walk: float = 1e-4
    dropout_current_std_a: float = 150.0
    v_min_cell_v: float = 3.0
    v_max_cell_v: float = 4.2
    gate_prob: float = 0.9999
    max_gated: int = 10
    iterate_nis: float = 9.0


@dataclass(frozen=True, kw_only=True)
class BatteryEstimate:
    """Filter state: Gaussian over ``x`` and the voltage-gate lock-out count."""

    filt: Gaussian
    n_gated: int = 0

    @property
    def soc(self) -> float:
        """Energy SOC estimate."""
        return float(self.filt.x[SOC])

    @property
    def soc_std(self) -> float:
        """One-sigma SOC uncertainty."""
        return float(math.sqrt(self.filt.P[SOC, SOC]))


@dataclass(frozen=True, kw_only=True)
class PowerLimits:
    """Available power over a horizon: discharge and regen (both ≥ 0) and their currents."""

    discharge_w: float
    regen_w: float
    discharge_current_a: float
    regen_current_a: float


@dataclass(frozen=True, kw_only=True)
class BatteryTrack:
    """Replay output at each sample: state mean, covariance, measurement statuses."""

    t_s: np.ndarray
    x: np.ndarray
    P: np.ndarray
    voltage_status: tuple[str, ...]


def _project(filt: Gaussian, n_gated: int) -> BatteryEstimate:
    """Clip the mean into the physical box (h in [−1, 1], SOC near [0, 1], ρ > 0)."""
    x = np.minimum(np.maximum(filt.x, _LOWER), _UPPER)
    return BatteryEstimate(filt=Gaussian(x=x, P=filt.P), n_gated=n_gated)


class BatteryEKF:
    """Extended Kalman filter for a :class:`~motorace.model.battery.Pack` (RC-1 + hysteresis).

    Parameters
    ----------
    pack
        The pack model (its ``model`` should be ``'RC-1'``; RC-2's second pair is ignored).
    options
        Noise and limit settings.
    """

    def __init__(self, pack: Pack, options: BatteryOptions | None = None) -> None:
        self.pack = pack
        self.opt = options or BatteryOptions()
        p = pack.params
        self.ns, self.np_ = p.cells_series, p.cells_parallel
        self.q_as = p.cell_capacity_ah * 3600.0
        self.e_ah = pack.nominal_voltage_v / p.cells_series  # cell Wh per Ah
        self.maps = (p.r0_coeffs, p.r1_coeffs, p.tau1_coeffs)
        self.grid = np.linspace(0.0, 1.0, _GRID)
        ocv = pack.ocv(self.grid)
        self.ocv_grid = ocv.tolist()
        self.docv_grid = np.gradient(ocv, self.grid).tolist()
        self.dodt_grid = pack.docv_dt(self.grid).tolist()
        self.m1 = p.hysteresis_m1_v if pack.hysteresis else 0.0
        self.m0 = p.hysteresis_m0_v if pack.hysteresis else 0.0
        self.mcp = pack.heat_capacity_jpk
        self.r_v = (self.opt.voltage_noise_cell_v * self.ns) ** 2

    # ---- model pieces -----------------------------------------------------------------
    def _lookup(self, soc: float) -> tuple[float, float, float]:
        """OCV, dOCV/dsoc and dOCV/dT at ``soc`` (linear on a fine grid, clamped)."""
        u = min(max(soc, 0.0), 1.0) * (_GRID - 1)
        k = min(int(u), _GRID - 2)
        w = u - k
        o, d, e = self.ocv_grid, self.docv_grid, self.dodt_grid
        return (
            o[k] + w * (o[k + 1] - o[k]),
            d[k] + w * (d[k + 1] - d[k]),
            (e[k] + w * (e[k + 1] - e[k])) * float(self.pack.entropic),
        )

    def _cooling(self, t_c: float, t_air_c: float, speed_mps: float) -> float:
        p = self.pack.params
        g = cooling_conductance_wpk(p.thermal, t_c, t_air_c)
        if p.duct.enabled:
            g = g + duct_conductance_wpk(p.duct, speed_mps) / self.pack.n_cells
        return float(g)

    def voltage(self, x: np.ndarray, current_a: float) -> tuple[float, np.ndarray]:
        """Pack terminal voltage at state ``x`` and its gradient ∂V/∂x (5.27 plus R_DC)."""
        soc, irc, h, t_c, rho = x
        i = current_a / self.np_
        ocv, docv, _ = self._lookup(soc)
        (r0, r1, _), (dr0_t, dr1_t, _), (dr0_o, dr1_o, _) = map_and_slopes(self.maps, t_c, ocv)
        sgn = math.copysign(1.0, i) if i else 0.0
        cell = ocv - rho * (i * r0 + irc * r1) + self.m1 * h - self.m0 * sgn
        grad = np.array(
            [
                docv * (1.0 - rho * (i * dr0_o + irc * dr1_o)),
                -rho * r1,
                self.m1,
                -rho * (i * dr0_t + irc * dr1_t),
                -(i * r0 + irc * r1),
            ]
        )
        return self.ns * cell - current_a * self.pack.params.r_dc_ohm, self.ns * grad

    def initial(
        self,
        soc: float,
        t_cell_c: float,
        *,
        soc_std: float = 0.25,
        t_std_c: float = 2.0,
        h: float = 0.0,
        h_std: float = 0.6,
        rho_std: float = 0.1,
    ) -> BatteryEstimate:
        """Rested pack (RC current 0) at ``soc ± soc_std``, hysteresis ``h ± h_std``."""
        x = np.array([soc, 0.0, h, t_cell_c, 1.0])
        P = np.diag([soc_std**2, 2.0**2, h_std**2, t_std_c**2, rho_std**2])
        return BatteryEstimate(filt=Gaussian(x=x, P=P))

    # ---- filter -------------------------------------------------------------------------
    def predict(
        self,
        est: BatteryEstimate,
        current_a: float,
        dt_s: float,
        t_air_c: float = 25.0,
        speed_mps: float = 0.0,
    ) -> BatteryEstimate:
        """Advance ``dt_s`` with the measured pack current held (NaN: dropout)."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise DataError(f'battery EKF: time step must be finite and >= 0, got {dt_s!r}')
        opt = self.opt
        dropout = not math.isfinite(current_a)
        current = 0.0 if dropout else current_a
        soc, irc, h, t_c, rho = est.filt.x
        i = current / self.np_
        ocv, docv, dodt = self._lookup(soc)
        (r0, r1, tau1), (dr0_t, dr1_t, _), _ = map_and_slopes(self.maps, t_c, ocv)
        tau1 = max(tau1, 1e-3)
        k = dt_s / (3600.0 * self.pack.params.cell_capacity_ah * self.e_ah)
        a1 = math.exp(-dt_s / tau1)
        sgn = math.copysign(1.0, i) if i else 0.0
        a_h = math.exp(-abs(i * self.pack.params.hysteresis_gamma * dt_s / self.q_as))
        if not self.pack.hysteresis:
            a_h, sgn_h = 1.0, 0.0
        else:
            sgn_h = sgn
        # thermal (5.24-5.25): T' = a T + (1 - a)(T_air + Q / G), exact for frozen Q, G
        drop = rho * (i * r0 + irc * r1) - self.m1 * h + self.m0 * sgn  # OCV - V (cell)
        heat = i * drop - i * (t_c + KELVIN_OFFSET) * dodt
        g = self._cooling(t_c, t_air_c, speed_mps)
        a_t = math.exp(-g * dt_s / self.mcp)
        phi = (1.0 - a_t) / g if g > 0 else dt_s / self.mcp
        t_new = a_t * t_c + (1.0 - a_t) * t_air_c + phi * heat
        x_new = np.array(
            [
                soc - k * i * ocv,
                a1 * irc + (1.0 - a1) * i,
                a_h * h - (1.0 - a_h) * sgn_h,
                t_new,
                rho,
            ]
        )
        F = np.eye(5)
        F[SOC, SOC] = 1.0 - k * i * docv
        F[IRC, IRC] = a1
        F[HYS, HYS] = a_h
        F[TEMP, TEMP] = a_t + phi * (i * rho * (i * dr0_t + irc * dr1_t) - i * dodt)
        F[TEMP, IRC] = phi * i * rho * r1
        F[TEMP, HYS] = -phi * i * self.m1
        F[TEMP, RHO] = phi * i * (i * r0 + irc * r1)
        # process noise: current noise and gain error on SOC, RC and temperature
        i_std = (opt.dropout_current_std_a if dropout else opt.current_noise_a) / self.np_
        # a gain error correlated over τ_c as an equivalent white current noise
        gain_var = (opt.current_gain_std * i) ** 2 * opt.gain_correlation_s / max(dt_s, 1e-9)
        du = np.array([-k * ocv, 1.0 - a1, 0.0, phi * drop, 0.0])
        Q = np.outer(du, du) * (i_std**2 + gain_var)
        Q[IRC, IRC] += opt.rc_noise_a**2 * dt_s
        Q[HYS, HYS] += opt.hysteresis_noise**2 * dt_s
        Q[TEMP, TEMP] += opt.temperature_process_c**2 * dt_s
        Q[RHO, RHO] += opt.rho_walk**2 * dt_s
        P = F @ est.filt.P @ F.T + Q
        return BatteryEstimate(filt=Gaussian(x=x_new, P=0.5 * (P + P.T)), n_gated=est.n_gated)

    def update_voltage(
        self, est: BatteryEstimate, voltage_v: float, current_a: float
    ) -> tuple[BatteryEstimate, UpdateInfo]:
        """Pack terminal voltage measured with pack current ``current_a``."""
        if not math.isfinite(current_a):
            nan = np.array([math.nan])
            return est, UpdateInfo(status='nan', innovation=nan, nis=math.nan)
        v_pred, grad = self.voltage(est.filt.x, current_a)
        prior = est.filt
        gate: float | None = self.opt.gate_prob
        y = voltage_v - v_pred
        s_var = float(grad @ prior.P @ grad) + self.r_v
        if est.n_gated >= self.opt.max_gated:  # locked out: SOC is off by more than P says
            P = prior.P.copy()
            P[SOC, SOC] += (y / grad[SOC]) ** 2 if grad[SOC] else 0.0
            prior, gate = Gaussian(x=prior.x, P=P), None
        R = np.array([[self.r_v]])
        z = np.array([voltage_v])
        if y * y > self.opt.iterate_nis * s_var:  # far from the prior: relinearise
            filt, info = iterated_update(
                prior, z, lambda x: self._voltage_row(x, current_a), R, gate_prob=gate
            )
        else:
            filt, info = ekf_update(prior, z, np.array([v_pred]), grad[None, :], R, gate_prob=gate)
        if info.status == 'nan':
            return est, info
        n_gated = est.n_gated + 1 if info.status == 'gated' else 0
        return _project(filt, n_gated), info

    def _voltage_row(self, x: np.ndarray, current_a: float) -> tuple[np.ndarray, np.ndarray]:
        v, grad = self.voltage(x, current_a)
        return np.array([v]), grad[None, :]

    def update_temperature(
        self, est: BatteryEstimate, t_cell_c: float
    ) -> tuple[BatteryEstimate, UpdateInfo]:
        """Measured cell temperature (°C)."""
        H = np.zeros((1, 5))
        H[0, TEMP] = 1.0
        filt, info = ekf_update(
            est.filt, np.array([t_cell_c]), est.filt.x[[TEMP]], H,
            np.array([[self.opt.temperature_noise_c**2]]), gate_prob=self.opt.gate_prob,
        )  # fmt: skip
        return _project(filt, est.n_gated), info

    # ---- outputs ------------------------------------------------------------------------
    def energy_remaining_wh(self, est: BatteryEstimate) -> tuple[float, float]:
        """Energy remaining (zero-loss, Wh) and its 1σ."""
        cap = self.pack.capacity_wh
        return est.soc * cap, est.soc_std * cap

    def available_power(
        self, est: BatteryEstimate, horizon_s: float = 10.0, t_air_c: float = 25.0
    ) -> PowerLimits:
        """Largest constant discharge and regen power sustainable for ``horizon_s``.

        A constant pack current is feasible if at the end of the horizon the terminal
        voltage is inside [v_min, v_max] per cell, the cell temperature at most the pack
        limit and the SOC inside [0, 1]; the power is the terminal power at the end (the
        lowest over the horizon for discharge). Evaluated from the mean state on a grid of
        801 currents up to 100C, with the constant-current RC, hysteresis and SOC solutions,
        the (5.26) maps at the end state and the heat by the trapezoid rule.
        """
        soc, irc, h, t_c, rho = est.filt.x
        ocv0, _, dodt = self._lookup(soc)
        p = self.pack.params
        limit_i = 100.0 * p.cell_capacity_ah
        i = np.linspace(-limit_i, limit_i, 801)
        k = horizon_s / (3600.0 * p.cell_capacity_ah * self.e_ah)
        soc_end = soc - k * i * ocv0
        ocv_end = self.pack.ocv(np.clip(soc_end, 0.0, 1.0))
        sgn = np.sign(i)
        a_h = np.exp(-np.abs(i * p.hysteresis_gamma * horizon_s / self.q_as))
        v_hyst = self.m1 * (a_h * h - (1 - a_h) * sgn) - self.m0 * sgn
        g = self._cooling(t_c, t_air_c, 0.0)
        r0_start = resistance_map(p.r0_coeffs, t_c, ocv0)
        r1_start = resistance_map(p.r1_coeffs, t_c, ocv0)
        heat_start = i * rho * (i * r0_start + irc * r1_start) - i * (t_c + KELVIN_OFFSET) * dodt
        t_end = np.full_like(i, t_c)
        for _ in range(3):  # maps at the end state; heat by the trapezoid rule
            r0 = resistance_map(p.r0_coeffs, t_end, ocv_end)
            r1 = resistance_map(p.r1_coeffs, t_end, ocv_end)
            tau1 = np.maximum(resistance_map(p.tau1_coeffs, t_end, ocv_end), 1e-3)
            a1 = np.exp(-horizon_s / tau1)
            irc_end = a1 * irc + (1 - a1) * i
            cell_v = ocv_end - rho * (i * r0 + irc_end * r1) + v_hyst
            heat_end = i * (ocv_end - cell_v) - i * (t_end + KELVIN_OFFSET) * dodt
            heat = 0.5 * (heat_start + heat_end)
            t_end = t_c + (heat - g * (t_c - t_air_c)) * horizon_s / self.mcp
        power = (self.ns * cell_v - i * self.np_ * p.r_dc_ohm) * i * self.np_
        ok = (t_end <= p.max_cell_temperature_c) & (soc_end >= 0.0) & (soc_end <= 1.0)
        dis = ok & (i > 0) & (cell_v >= self.opt.v_min_cell_v)
        reg = ok & (i < 0) & (cell_v <= self.opt.v_max_cell_v)
        k_dis = int(np.argmax(np.where(dis, power, -np.inf))) if dis.any() else None
        k_reg = int(np.argmin(np.where(reg, power, np.inf))) if reg.any() else None
        return PowerLimits(
            discharge_w=float(power[k_dis]) if k_dis is not None else 0.0,
            regen_w=float(-power[k_reg]) if k_reg is not None else 0.0,
            discharge_current_a=float(i[k_dis] * self.np_) if k_dis is not None else 0.0,
            regen_current_a=float(i[k_reg] * self.np_) if k_reg is not None else 0.0,
        )

    def replay(
        self,
        t_s: np.ndarray,
        current_a: np.ndarray,
        voltage_v: np.ndarray,
        t_cell_c: np.ndarray | None,
        est: BatteryEstimate,
        t_air_c: float = 25.0,
    ) -> BatteryTrack:
        """Run over arrays; NaN current = dropout, NaN voltage/temperature = skipped."""
        t = np.asarray(t_s, dtype=float)
        cur = np.asarray(current_a, dtype=float)
        volt = np.asarray(voltage_v, dtype=float)
        temp = None if t_cell_c is None else np.asarray(t_cell_c, dtype=float)
        xs, Ps, status = np.empty((t.size, 5)), np.empty((t.size, 5, 5)), []
        for k in range(t.size):
            if k:
                est = self.predict(est, cur[k - 1], t[k] - t[k - 1], t_air_c)
            est, info = self.update_voltage(est, volt[k], cur[k])
            status.append(info.status)
            if temp is not None and math.isfinite(temp[k]):
                est, _ = self.update_temperature(est, temp[k])
            xs[k], Ps[k] = est.filt.x, est.filt.P
        return BatteryTrack(t_s=t, x=xs, P=Ps, voltage_status=tuple(status))
