"""Quasi-steady lap simulation (thesis ch. 6.3, model-reference §7).

Three speed limits, combined by taking the minimum (fig. 6.9):

1. **Lateral**: ``v² |κ| = a_y,max(v)`` from the GGV, capped by the motor's top speed and
   the planner's per-point speed limits.
2. **Braking** (backward pass, 6.11–6.14): from the end of the course back to the start,
   ``a_x = (X_min(v, a_y) − F_drag − F_rr − m g sin θ) / m`` with the GGV's tyre/stoppie
   limit X_min (brakes and regen together), constant over each spatial step.
3. **Traction** (forward pass, 6.15–6.19): ``a_x = (min(F_motor, X_max) − F_drag − F_rr −
   m g sin θ) / m_eq`` with the rear-wheel force of the drive map under the per-point motor
   torque cap; where the next point's limit is lower, the force that meets it exactly is
   used (part throttle, lift, regen up to the motor's regen limit, then brakes). At the
   lateral limit itself the tyres have no longitudinal capacity left, yet the thesis
   treats ``v_lat`` as a steady-state speed: there the drive may balance the resistance,
   so a constant-radius corner is taken at exactly ``√(a_y,max R)``.

Time follows from distance and speed, ``Δt = 2 Δs / (v_i + v_{i+1})``; the rear-wheel force
then gives the DC power (all powertrain losses) and the pack is simulated in full along the
lap (RC-1, hysteresis, entropic heat, cooling) with the current that delivers that power at
its own terminal voltage. ``fast`` mode uses the drive map interpolated at the nominal voltage;
``full`` mode tabulates the torque envelope against the DC-link voltage and evaluates the full
powertrain solver at every point with the simulated pack voltage, iterating lap ↔ battery to a
fixed point. With ``enforce_limits`` the penalty of thesis 6.3.4 applies once the pack is empty
or over temperature: power off, coast, never below 5 m/s.

The day's air (:class:`~motorace.model.atmosphere.Conditions`, ``options.conditions``)
follows the course elevation (barometric formula): the drag of each step uses the density
there, the GGV (downforce, hence grip and wheelie) and the rolling resistance use the mean
density of the lap, and the pack is cooled by the local air temperature and density (duct
Reynolds number). Without conditions the vehicle file's constant density applies, as before.

The rider (:mod:`motorace.model.rider`; ``options.rider``, default the vehicle's) is a
small input to the passes: corner utilisation in the lateral limit, braking utilisation in
the backward pass, apex holds and lift-off coasts as caps on the braking envelope (from a
nominal-voltage traction pass). The full-effort rider leaves every pass as it was.

The rear tyre's longitudinal slip κ (:func:`~motorace.model.ggv.rear_slip`: the MF
combined-slip inverse at the rear load and lean, from the drive force) sets the reported
motor speed ``v (1 + κ) N2/(N1 R_rw)`` (thesis: up to 1000 rpm at a traction-limited exit).

Simplifications (documented, not thesis): tyre slip is ignored in the speed passes, the
effective mass and the DC power (the slip power F v κ is not drawn); it is that of the drive
force only (the front rolls free; under regen and brakes, whose split the lap does not
resolve, κ = 0);
rolling resistance uses the static loads at zero longitudinal force;
the aerodynamic load in the GGV uses road speed, drag uses air speed (wind).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorace.errors import DataError, ModelError
from motorace.model import kernels
from motorace.model.atmosphere import Air, Conditions, air_along
from motorace.model.battery import Pack, PackState, SimResult
from motorace.model.cornering import (
    SPEED_STEP_MPS,
    lateral_speed_limit,
    rider_lateral_speed_limit,
)
from motorace.model.ggv import GGV, build_ggv, rear_slip
from motorace.model.laptables import LapTables, fast_map, fast_map_source, lap_tables
from motorace.model.laptrace import LapResult, LapTrace, Mode, battery_along_lap
from motorace.model.powertrain import (
    DriveMap,
    build_drive_map,
)
from motorace.model.rider import FULL_EFFORT, RiderParams, brake_utilisation, rider_envelope
from motorace.model.track import Track
from motorace.model.vehicle import Vehicle

__all__ = [
    'LIMIT_LABELS',
    'LapOptions',
    'LapResult',
    'LapSimulator',
    'battery_along_lap',
    'fast_map',
    'fast_map_source',
    'hold_torque_nm',
    'lap_mode',
    'lateral_speed_limit',
    'rider_lateral_speed_limit',
    'simulate_lap',
]

Array = NDArray[np.float64]

#: Binding constraint per point: what sets the speed (lateral, speed_limit, top_speed) or
#: the force on the step leaving the point.
LIMIT_LABELS = (
    'lateral',
    'speed_limit',
    'top_speed',
    'braking',
    'regen',
    'part_throttle',
    'tyre',
    'wheelie',
    'motor',
    'torque_limit',
    'coast',
    'stalled',
)
(
    _LATERAL,
    _SPEED_LIMIT,
    _TOP_SPEED,
    _BRAKING,
    _REGEN,
    _PART,
    _TYRE,
    _WHEELIE,
    _MOTOR,
    _TORQUE_LIMIT,
    _COAST,
    _STALLED,
) = range(len(LIMIT_LABELS))

#: The labels the compiled forward pass sets (:func:`motorace.model.kernels.lap_forward`).
_LABEL_CODES = (_PART, _COAST, _REGEN, _BRAKING, _STALLED, _MOTOR, _TORQUE_LIMIT, _TYRE)
_DV = SPEED_STEP_MPS  # m/s, uniform speed grid of the scalar lookup tables (laptables)
_MIN_STEP_SPEED = 0.5  # m/s: a stalled bike is carried on at this speed (labelled)
_MAX_ITER = 8  # lap <-> battery rounds (full mode, penalty)
_FULL_TOL_S = 0.2  # full mode: stop when the lap time changes less than this (s)
_SAG_TOL_V = 1.0  # fast mode: a pack this far below the map's bus takes a second round


def lap_mode(mode: str) -> Mode:
    """``mode`` as a simulator :data:`Mode`; ModelError if it is not ``'fast'`` or ``'full'``."""
    if mode == 'fast':
        return 'fast'
    if mode == 'full':
        return 'full'
    raise ModelError(f"lap mode must be 'fast' or 'full', got {mode!r}")


@dataclass(frozen=True, kw_only=True, eq=False)
class LapOptions:
    """How to run a lap (SI units; arrays are per lap point or per simulated point).

    Parameters
    ----------
    mode
        ``'fast'`` nominal-voltage drive map, ``'full'`` voltage-dependent full solver.
    laps
        Laps of a closed course, battery state carried across them.
    start_speed_mps
        ``None``: flying start on a closed course (the lap's periodic speed), standing
        (0) on an open one; otherwise this speed at the start line.
    torque_limit_nm, speed_limit_mps
        The planner's per-point motor torque caps and speed limits (scalar or array).
    enforce_limits
        Apply the penalty (power off, coast, ≥ 5 m/s) once the pack is empty or over its
        cell temperature limit; otherwise only report where that happened.
    initial_state
        Pack state at the start (default: rested at ``initial_soc``, ``initial_cell_temp_c``).
    conditions
        The day's air and wind (default: none given, the model as before).
    rider
        Who rides (default ``None``: the vehicle file's ``rider:`` section).
    session_distance_m
        Distance the rider has ridden in the session before the start (warm-up, fatigue).
    """

    mode: Mode = 'fast'
    laps: int = 1
    start_speed_mps: float | None = None
    torque_limit_nm: ArrayLike | None = None
    speed_limit_mps: ArrayLike | None = None
    enforce_limits: bool = False
    initial_soc: float = 1.0
    initial_cell_temp_c: float = 25.0
    initial_state: PackState | None = None
    conditions: Conditions = field(default_factory=Conditions)
    penalty_speed_mps: float = 5.0
    rider: RiderParams | None = None
    session_distance_m: float = 0.0

    def __post_init__(self) -> None:
        lap_mode(self.mode)
        if not isinstance(self.laps, int) or self.laps < 1:
            raise ModelError(f'laps must be a positive integer, got {self.laps!r}')
        if self.start_speed_mps is not None and not 0.0 <= self.start_speed_mps < 100.0:
            raise ModelError(f'start speed {self.start_speed_mps!r} m/s out of [0, 100)')
        if not 0.0 <= self.initial_soc <= 1.0:
            raise ModelError(f'initial SOC {self.initial_soc!r} out of [0, 1]')
        if not 0.0 < self.penalty_speed_mps < 30.0:
            raise ModelError(f'penalty speed {self.penalty_speed_mps!r} m/s out of (0, 30)')
        if not 0.0 <= self.session_distance_m < 1e7:
            raise ModelError(f'session distance {self.session_distance_m!r} m out of [0, 1e7)')


@dataclass(frozen=True, eq=False)
class _Course:
    """Per-point inputs of the run (``n`` points incl. the finish, ``n − 1`` steps)."""

    s: Array
    ds: Array
    kappa: Array
    grad: Array
    headwind: Array
    lap: NDArray[np.int64]
    v_cap: Array
    cap_label: NDArray[np.int8]
    torque_cap: Array
    k_drag: Array  # ½ ρ C_D A of each step's air, N/(m/s)²
    air: Air
    brake_scale: Array | None = None  # the rider's braking utilisation (None: full)

    @functools.cached_property
    def rows(self) -> Array:
        """The course as rows of one array, for the compiled passes (:mod:`.kernels`)."""
        scale = np.ones(self.s.size) if self.brake_scale is None else self.brake_scale
        fields = (np.append(self.ds, 0.0), self.kappa, self.grad, self.headwind, self.k_drag)
        return np.stack([*fields, self.v_cap, self.torque_cap, scale]).astype(float)


def _per_point(name: str, value: ArrayLike | None, n_lap: int, laps: int, default: float) -> Array:
    """Expand a scalar / per-lap / per-run array to the run's ``n_lap · laps`` points."""
    total = n_lap * laps
    if value is None:
        return np.full(total, default)
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(total, float(arr))
    elif arr.size == n_lap:
        arr = np.tile(arr, laps)
    elif arr.size != total:
        raise DataError(
            f'{name}: {arr.size} values; expected 1, {n_lap} (per lap point) or {total}'
        )
    if np.any(np.isnan(arr)) or np.any(arr < 0.0):
        raise DataError(f'{name}: values must be >= 0 (inf = no limit), got NaN or negative')
    return arr


def _course(
    track: Track, opts: LapOptions, tab: LapTables, ggv: GGV, air: Air, rider: RiderParams
) -> _Course:
    laps = opts.laps
    if not track.closed and laps != 1:
        raise ModelError(f'{track.name} is an open course: laps must be 1, got {laps}')
    n = track.n_points
    seg = track.segment_lengths()
    fields = (track.curvature_1pm, track.gradient, track.east_m, track.north_m)
    n_steps = n if track.closed else n - 1
    bad_steps = np.shape(track.ds_m) != (n_steps,) or np.any(track.ds_m <= 0.0)
    if n < 3 or any(np.shape(x) != (n,) for x in fields) or bad_steps:
        raise ModelError(f'{track.name}: inconsistent track arrays or non-positive steps')
    if track.closed:
        d_east = np.roll(track.east_m, -1) - np.roll(track.east_m, 1)
        d_north = np.roll(track.north_m, -1) - np.roll(track.north_m, 1)
    else:
        d_east, d_north = np.gradient(track.east_m), np.gradient(track.north_m)
    heading = np.arctan2(d_east, d_north)  # bearing of travel, from north
    wind = opts.conditions
    headwind = wind.wind_mps * np.cos(heading - math.radians(wind.wind_from_deg))
    torque = _per_point('torque_limit_nm', opts.torque_limit_nm, n, laps, np.inf)
    speed = _per_point('speed_limit_mps', opts.speed_limit_mps, n, laps, np.inf)

    def run(x: Array) -> Array:
        """Lap arrays over the run, plus the finish point (start of the next lap)."""
        tiled = np.tile(x, laps)
        return np.append(tiled, x[0]) if track.closed else tiled

    kappa = run(track.curvature_1pm)
    ds = np.tile(seg, laps)[: kappa.size - 1]
    s = np.concatenate([[0.0], np.cumsum(ds)])
    x = s + opts.session_distance_m
    v_lat = rider_lateral_speed_limit(ggv, kappa, tab.v_top, rider, x)
    brake_scale = None if rider.full_effort else brake_utilisation(rider, x)
    if track.closed:
        torque, speed = np.append(torque, torque[-1]), np.append(speed, speed[-1])
    lap = np.minimum(np.arange(kappa.size) // n, laps - 1)
    top = np.full(kappa.size, tab.v_top)
    caps = np.stack([v_lat, speed, top])
    label = np.argmin(caps, axis=0).astype(np.int8)  # 0 lateral, 1 speed limit, 2 top speed
    run_air = Air(density_kgpm3=run(air.density_kgpm3), temperature_c=run(air.temperature_c))
    return _Course(
        s=s,
        ds=ds,
        kappa=kappa,
        grad=run(track.gradient),
        headwind=run(headwind),
        lap=lap,
        v_cap=caps.min(axis=0),
        cap_label=label,
        torque_cap=torque,
        k_drag=0.5 * run_air.density_kgpm3 * tab.cd_a_m2,
        air=run_air,
        brake_scale=brake_scale,
    )


def _backward(tab: LapTables, c: _Course, v_end: float) -> list[float]:
    """Braking envelope (6.11–6.14), compiled (:mod:`~motorace.model.kernels`) or reference."""
    vb = kernels.lap_backward(tab.arrays, c.rows, v_end)
    return _backward_reference(tab, c, v_end) if vb is None else vb


def _backward_reference(tab: LapTables, c: _Course, v_end: float) -> list[float]:
    """:func:`_backward` in Python: the reference of the compiled pass."""
    n = c.s.size
    vb = c.v_cap.tolist()
    vb[-1] = min(vb[-1], v_end)
    ds, kap, grad, wind = c.ds.tolist(), c.kappa.tolist(), c.grad.tolist(), c.headwind.tolist()
    inv_dv, kmax, nt = 1.0 / _DV, tab.n_v - 2, tab.n_theta
    ay_max, x_min, frr = tab.ay_max, tab.x_min, tab.frr
    m, kd, mg = tab.mass, c.k_drag.tolist(), tab.mass * tab.gravity
    theta_scale = (nt - 1) / (0.5 * math.pi)
    scale = None if c.brake_scale is None else c.brake_scale.tolist()
    for i in range(n - 2, -1, -1):
        v = vb[i + 1]
        x = v * inv_dv
        k = min(int(x), kmax)
        wv = x - k
        am = ay_max[k] + (ay_max[k + 1] - ay_max[k]) * wv
        r = v * v * abs(kap[i]) / am
        if r >= 1.0:
            xb = 0.0
        else:
            th = math.asin(r) * theta_scale
            j = min(int(th), nt - 2)
            wt = th - j
            p = k * nt + j
            lo_v = x_min[p] + (x_min[p + 1] - x_min[p]) * wt
            p += nt
            hi_v = x_min[p] + (x_min[p + 1] - x_min[p]) * wt
            xb = lo_v + (hi_v - lo_v) * wv
            if scale is not None:
                xb *= scale[i]
        air = v + wind[i]
        resist = kd[i] * air * abs(air) + frr[k] + (frr[k + 1] - frr[k]) * wv + mg * grad[i]
        v2 = v * v - 2.0 * ds[i] * (xb - resist) / m
        vi = math.sqrt(v2) if v2 > 0.0 else 0.0
        if vi < vb[i]:
            vb[i] = vi
    return vb


def _forward(
    tab: LapTables,
    c: _Course,
    vb: list[float],
    v0: float,
    vdc: Array | None,
    penalty_from: int | None,
    penalty_speed: float,
) -> tuple[list[float], list[float], list[int]]:
    """Traction pass (6.15–6.19), compiled (:mod:`~motorace.model.kernels`) or reference."""
    stop = c.s.size if penalty_from is None else penalty_from
    start = (float(v0), stop, float(penalty_speed), _MIN_STEP_SPEED)
    out = kernels.lap_forward(tab.arrays, c.rows, vb, vdc, start, _LABEL_CODES)
    if out is None:
        return _forward_reference(tab, c, vb, v0, vdc, penalty_from, penalty_speed)
    return out


def _forward_reference(
    tab: LapTables,
    c: _Course,
    vb: list[float],
    v0: float,
    vdc: Array | None,
    penalty_from: int | None,
    penalty_speed: float,
) -> tuple[list[float], list[float], list[int]]:
    """:func:`_forward` in Python: the reference of the compiled pass."""
    n = c.s.size
    vf = [0.0] * n
    force = [0.0] * n
    label = [_PART] * n
    vf[0] = min(v0, vb[0])
    ds, kap, grad, wind = c.ds.tolist(), c.kappa.tolist(), c.grad.tolist(), c.headwind.tolist()
    tcap, vcap = c.torque_cap.tolist(), c.v_cap.tolist()
    inv_dv, kmax, nt = 1.0 / _DV, tab.n_v - 2, tab.n_theta
    ay_max, x_max, frr = tab.ay_max, tab.x_max, tab.frr
    gain, offset, coast, fmin = tab.f_gain, tab.f_offset, tab.f_coast, tab.f_min
    t_fast, t_full, vdc_grid = tab.t_max_fast, tab.t_max_full, tab.vdc
    n_vdc = len(vdc_grid)
    vdc0, inv_dvdc = vdc_grid[0], (n_vdc - 1) / (vdc_grid[-1] - vdc_grid[0])
    vdc_list = None if vdc is None else vdc.tolist()
    m_eq, kd, mg = tab.m_eq, c.k_drag.tolist(), tab.mass * tab.gravity
    theta_scale = (nt - 1) / (0.5 * math.pi)
    stop = n if penalty_from is None else penalty_from
    for i in range(n - 1):
        v = vf[i]
        x = v * inv_dv
        k = min(int(x), kmax)
        wv = x - k
        air = v + wind[i]
        resist = kd[i] * air * abs(air) + frr[k] + (frr[k + 1] - frr[k]) * wv + mg * grad[i]
        powered = i < stop
        if powered:
            am = ay_max[k] + (ay_max[k + 1] - ay_max[k]) * wv
            r = v * v * abs(kap[i]) / am
            if r >= 1.0:
                xt = 0.0
            else:
                th = math.asin(r) * theta_scale
                j = min(int(th), nt - 2)
                wt = th - j
                p = k * nt + j
                lo_v = x_max[p] + (x_max[p + 1] - x_max[p]) * wt
                p += nt
                hi_v = x_max[p] + (x_max[p + 1] - x_max[p]) * wt
                xt = lo_v + (hi_v - lo_v) * wv
            if vdc_list is None:
                tm = t_fast[k] + (t_fast[k + 1] - t_fast[k]) * wv
            else:
                y = min(max((vdc_list[i] - vdc0) * inv_dvdc, 0.0), n_vdc - 1.000001)
                q = int(y)
                wq = y - q
                p = k * n_vdc + q
                lo_t = t_full[p] + (t_full[p + 1] - t_full[p]) * wq
                p += n_vdc
                hi_t = t_full[p] + (t_full[p + 1] - t_full[p]) * wq
                tm = lo_t + (hi_t - lo_t) * wv
            lab = _MOTOR
            if tcap[i] < tm:
                tm, lab = tcap[i], _TORQUE_LIMIT
            if tm > 0.0:
                fm = (
                    (gain[k] + (gain[k + 1] - gain[k]) * wv) * tm
                    + offset[k]
                    + (offset[k + 1] - offset[k]) * wv
                )
            else:
                fm = coast[k] + (coast[k + 1] - coast[k]) * wv
            if v >= vcap[i] * (1.0 - 1e-9) and xt < resist:
                xt = resist  # steady cornering at the thesis' lateral limit holds the speed
            if xt < fm:
                fm, lab = xt, _TYRE
            f_low = fmin[k] + (fmin[k + 1] - fmin[k]) * wv
        else:
            fm = coast[k] + (coast[k + 1] - coast[k]) * wv
            f_low, lab = fm, _COAST
        v2 = v * v + 2.0 * ds[i] * (fm - resist) / m_eq
        vn = math.sqrt(v2) if v2 > 0.0 else 0.0
        if vn > vb[i + 1]:
            vn = vb[i + 1]
            need = m_eq * (vn * vn - v * v) / (2.0 * ds[i]) + resist
            if need >= 0.0:
                fm, lab = need, (_PART if powered else _COAST)
            elif need >= f_low:
                fm, lab = need, (_REGEN if powered else _COAST)
            else:
                fm, lab = f_low, (_BRAKING if powered else _COAST)
        floor = _MIN_STEP_SPEED if powered else penalty_speed
        if vn < floor:
            vn = min(floor, vb[i + 1])
            lab = _STALLED if powered else _COAST
        vf[i + 1] = vn
        force[i] = fm
        label[i] = lab
    force[-1], label[-1] = force[-2], label[-2]
    return vf, force, label


def _coast_accel(tab: LapTables, c: _Course) -> Callable[[int, float], float]:
    """Acceleration of the bike coasting (zero motor torque) at point ``i``, speed ``v``."""
    inv_dv, kmax, coast, frr = 1.0 / _DV, tab.n_v - 2, tab.f_coast, tab.frr
    kd, wind, grad = c.k_drag.tolist(), c.headwind.tolist(), c.grad.tolist()
    mg, m_eq = tab.mass * tab.gravity, tab.m_eq

    def accel(i: int, v: float) -> float:
        x = v * inv_dv
        k = min(int(x), kmax)
        wv = x - k
        air = v + wind[i]
        resist = kd[i] * air * abs(air) + frr[k] + (frr[k + 1] - frr[k]) * wv + mg * grad[i]
        return (coast[k] + (coast[k + 1] - coast[k]) * wv - resist) / m_eq

    return accel


def _rider_envelope(
    tab: LapTables,
    c: _Course,
    vb: list[float],
    v0: float,
    rider: RiderParams,
    penalty_speed: float,
) -> tuple[list[float], NDArray[np.bool_] | None]:
    """The braking envelope ``vb`` with the rider's apex holds and lift-off coasts.

    :func:`~motorace.model.rider.rider_envelope` on traction passes under the envelope; a
    braking onset is a step braking or regenerating down onto it.
    """

    def traction(env: list[float]) -> tuple[Array, NDArray[np.bool_]]:
        vf, _, label = _forward(tab, c, env, v0, None, None, penalty_speed)
        return np.asarray(vf), np.isin(np.asarray(label), (_REGEN, _BRAKING))

    corner = np.where(c.cap_label == _TOP_SPEED, np.inf, c.v_cap)  # a rider's pace: a cap
    return rider_envelope(vb, c.s, corner, c.ds, rider, traction, _coast_accel(tab, c))


def _step_times(ds: Array, v: Array) -> Array:
    mean = 0.5 * (v[:-1] + v[1:])
    if np.any(mean <= 0.0):
        raise ModelError('the bike stands still on a step: no lap time')
    return ds / mean


class LapSimulator:
    """Lap simulation of one vehicle; GGV, drive map and lookup tables are cached.

    Parameters
    ----------
    vehicle
        The bike.
    pack
        Battery model (default :meth:`Pack.from_vehicle`, RC-1 with hysteresis/entropy).
    """

    def __init__(self, vehicle: Vehicle, pack: Pack | None = None) -> None:
        self.vehicle = vehicle
        # the machine alone keys the caches: riders share one GGV, drive map and tables
        machine = vehicle if vehicle.rider.full_effort else _machine(vehicle)
        self._machine = machine
        self.ggv: GGV = build_ggv(machine)
        self.drive: DriveMap = build_drive_map(machine)
        self.pack = pack or Pack.from_vehicle(vehicle)
        self.tables = lap_tables(machine)

    def _rotated(self, track: Track, c: _Course, lap: int) -> tuple[_Course, int, float]:
        """Lap ``lap`` of the run re-started at its slowest corner.

        Both passes are anchored at the lateral limit there, which gives the periodic
        solution of a lap ridden repeatedly. Returns the rotated lap, the position of the
        start line in it and the anchor speed.
        """
        n = track.n_points
        base = lap * n
        anchor = int(np.argmin(c.v_cap[base : base + n]))
        order = base + np.append((np.arange(n) + anchor) % n, anchor)
        rot = _Course(
            s=c.s[order],
            ds=np.roll(track.segment_lengths(), -anchor),
            kappa=c.kappa[order],
            grad=c.grad[order],
            headwind=c.headwind[order],
            lap=np.zeros(n + 1, dtype=np.int64),
            v_cap=c.v_cap[order],
            cap_label=c.cap_label[order],
            torque_cap=c.torque_cap[order],
            k_drag=c.k_drag[order],
            air=Air(
                density_kgpm3=c.air.density_kgpm3[order],
                temperature_c=c.air.temperature_c[order],
            ),
            brake_scale=None if c.brake_scale is None else c.brake_scale[order],
        )
        return rot, (n - anchor) % n, float(c.v_cap[base + anchor])

    def _power(
        self, v: Array, force: Array, label: NDArray[np.int8], vdc: Array | None, c: _Course
    ) -> tuple[Array, Array]:
        """Rear-wheel force and DC power of each step: nominal map (fast) or full solver.

        Forces on the motor envelope are clipped to the exact envelope of the map used
        (the passes interpolate it), so the power solver never sees an infeasible force.
        """
        fast = fast_map(self.vehicle)
        force = np.maximum(force, fast.wheel_force_min(v))
        if vdc is None:
            force = np.minimum(force, fast.wheel_force_max(v, c.torque_cap))
            return force, fast.battery_power(v, force)
        top = (label == _MOTOR) | (label == _TORQUE_LIMIT) | (label == _TYRE)
        force[top] = np.minimum(
            force[top],
            self.drive.wheel_force_max(v[top], vdc[top], torque_limit_nm=c.torque_cap[top]),
        )
        return force, self.drive.battery_power(v, force, vdc)

    def _in_air(self, track: Track, conditions: Conditions) -> tuple[Air, GGV, LapTables]:
        """The air along ``track`` and the GGV and tables at its mean density (cached)."""
        rho0 = self._machine.aero.air_density_kgpm3
        air = air_along(conditions, track.elevation_m, rho0)
        if not conditions.has_atmosphere:
            return air, self.ggv, self.tables
        rho = round(float(np.mean(air.density_kgpm3)), 3)  # 1 g/m³: cache-friendly
        aero = dataclasses.replace(self._machine.aero, air_density_kgpm3=rho)
        vehicle = dataclasses.replace(self._machine, aero=aero)
        return air, build_ggv(vehicle), lap_tables(vehicle)

    def simulate(self, track: Track, options: LapOptions | None = None) -> LapResult:
        """Simulate ``options.laps`` laps of ``track`` (see the module docstring)."""
        opts = options or LapOptions()
        air, ggv, tab = self._in_air(track, opts.conditions)
        rider = self.vehicle.rider if opts.rider is None else opts.rider
        c = _course(track, opts, tab, ggv, air, rider)
        pen = opts.penalty_speed_mps
        pack_rho = c.air.density_kgpm3 if opts.conditions.has_atmosphere else None
        notes: list[str] = []
        if track.closed:
            rot, start, v_anchor = self._rotated(track, c, opts.laps - 1)
            v_end = _backward(tab, rot, v_anchor)[start]  # periodic: the next lap's start
        else:
            v_end = math.inf
        vb = _backward(tab, c, v_end)
        if opts.start_speed_mps is not None:
            v0 = opts.start_speed_mps
        elif track.closed:
            rot, start, v_anchor = self._rotated(track, c, 0)
            vb_rot = _backward(tab, rot, v_anchor)
            vb_rot, _ = _rider_envelope(tab, rot, vb_rot, v_anchor, rider, pen)
            v0 = _forward(tab, rot, vb_rot, v_anchor, None, None, pen)[0][start]
        else:
            v0 = 0.0
        vb, coast = _rider_envelope(tab, c, vb, v0, rider, pen)
        state0 = opts.initial_state or self.pack.initial_state(
            soc=opts.initial_soc, t_cell_c=opts.initial_cell_temp_c
        )
        vdc = None
        penalty = None
        prev_time = math.inf
        current = None
        for iterations in range(1, _MAX_ITER + 1):  # noqa: B007 (reported)
            vf, force, label = _forward(tab, c, vb, v0, vdc, penalty, opts.penalty_speed_mps)
            v, f, lab = np.asarray(vf), np.asarray(force), np.asarray(label, dtype=np.int8)
            if coast is not None:  # the rider's lift-off: zero torque, whatever meets the cap
                lab[coast & np.isin(lab, (_PART, _REGEN, _BRAKING))] = _COAST
            dt = np.append(_step_times(c.ds, v), 0.0)
            f, p = self._power(v, f, lab, vdc if opts.mode == 'full' else None, c)
            if penalty is not None:
                p[penalty:] = 0.0
            sim, pack_current, clipped = battery_along_lap(
                self.pack,
                state0,
                p,
                dt,
                t_air_c=c.air.temperature_c,
                speed_mps=v,
                current_a=current,
                air_density_kgpm3=pack_rho,
            )
            current = pack_current  # the next round's first guess
            lap_time = float(dt.sum())
            if opts.mode == 'full' and abs(lap_time - prev_time) > _FULL_TOL_S:
                vdc, prev_time = sim.voltage_v, lap_time
                continue
            if opts.mode == 'fast' and vdc is None and penalty is None:
                vdc = self._sagged(v, lab, sim)
                if vdc is not None:
                    continue
            crossing = self._crossing(sim)
            if opts.enforce_limits and crossing is not None and penalty is None:
                penalty = crossing
                notes.append(f'penalty from s = {c.s[crossing]:.0f} m: power off, coast')
                continue
            break
        else:
            notes.append(f'lap/battery iteration stopped after {_MAX_ITER} rounds')
        if np.any(clipped):
            notes.append(f'{int(clipped.sum())} steps beyond the pack power E²/4R')
        trace = LapTrace(
            v_mps=v,
            drive_force_n=f,
            label=lab,
            battery_power_w=p,
            dt_s=dt,
            pack_current_a=pack_current,
            battery=sim,
            penalty_from=penalty,
        )
        return self._result(track, opts, c, trace, ggv, iterations, notes)

    def _sagged(self, v: Array, label: NDArray[np.int8], sim: SimResult) -> Array | None:
        """Fast mode's bus where the pack sagged below its map on the motor envelope, else None.

        Late in a long race the pack's loaded voltage falls below the map's (the OCV below
        3.85 V per cell): there the next round takes the envelope at the simulated voltage,
        never above the map's, so the shortcut stays slower than the full solver.
        """
        fast = fast_map(self.vehicle)
        bus = np.interp(v, fast.v_mps, fast.v_dc_v)
        low = (label == _MOTOR) & (sim.voltage_v < bus - _SAG_TOL_V)
        return np.minimum(sim.voltage_v, bus) if np.any(low) else None

    def _crossing(self, sim: SimResult) -> int | None:
        """First sample where the pack is empty or over its cell temperature limit."""
        bad = (sim.soc <= 0.0) | (sim.t_cell_c > self.pack.params.max_cell_temperature_c)
        idx = np.flatnonzero(bad)
        return int(idx[0]) if idx.size else None

    def _result(
        self,
        track: Track,
        opts: LapOptions,
        c: _Course,
        trace: LapTrace,
        ggv: GGV,
        iterations: int,
        notes: list[str],
    ) -> LapResult:
        """The reported run of the final lap/battery round ``trace`` (``ggv`` of its air)."""
        v, f, p, dt = trace.v_mps, trace.drive_force_n, trace.battery_power_w, trace.dt_s
        sim, penalty = trace.battery, trace.penalty_from
        at_cap = v >= c.v_cap - 1e-6
        lab = np.where(at_cap, c.cap_label, trace.label)
        ay = v**2 * c.kappa
        tyre = lab == _TYRE
        if np.any(tyre):
            names = ggv.limit_max(np.minimum(v[tyre], ggv.speeds_mps[-1]), ay[tyre])
            lab[np.flatnonzero(tyre)[names == 'wheelie']] = _WHEELIE
        t = np.concatenate([[0.0], np.cumsum(dt[:-1])])
        ax = np.append((v[1:] ** 2 - v[:-1] ** 2) / (2.0 * c.ds), 0.0)
        ax[-1] = ax[-2]
        drive = np.maximum(f, 0.0)  # regen and brakes: no slip (their split is not modelled)
        slip = kernels.rear_slip(ggv.vehicle, v, ay, ggv.roll_rad(ay), drive)
        if slip is None:
            slip = rear_slip(ggv.vehicle, v, ay, ggv.roll_rad(ay), drive)
        torque = self.drive.torque_for_wheel_force(v, f)
        if penalty is not None:
            torque[penalty:] = 0.0
        bounds = np.minimum(np.arange(opts.laps + 1) * track.n_points, t.size - 1)
        lap_times = tuple(np.diff(t[bounds]).tolist())
        mt = self.pack.params.max_cell_temperature_c
        empty = np.flatnonzero(sim.soc <= 0.0)
        hot = np.flatnonzero(sim.t_cell_c > mt)
        return LapResult(
            vehicle=self.vehicle.name,
            track=track.name,
            mode=opts.mode,
            s_m=c.s,
            t_s=t,
            lap=c.lap,
            v_mps=v,
            ax_mps2=ax,
            ay_mps2=ay,
            roll_rad=ggv.roll_rad(ay),
            curvature_1pm=c.kappa,
            gradient=c.grad,
            drive_force_n=f,
            motor_torque_nm=torque,
            motor_speed_rpm=self.drive.motor_speed_rpm(v, slip),
            rear_slip=slip,
            battery_power_w=p,
            pack_voltage_v=sim.voltage_v,
            pack_current_a=trace.pack_current_a,
            soc=sim.soc,
            t_cell_c=sim.t_cell_c,
            limit=np.asarray(LIMIT_LABELS)[lab],
            lap_times_s=lap_times,
            energy_kwh=float(np.sum(p * dt)) / 3.6e6,
            final_state=sim.final,
            soc_empty_at_m=float(c.s[empty[0]]) if empty.size else None,
            over_temperature_at_m=float(c.s[hot[0]]) if hot.size else None,
            penalty_at_m=None if penalty is None else float(c.s[penalty]),
            iterations=iterations,
            notes=tuple(notes),
            cell_temp_limit_c=float(mt),
        )


def _machine(vehicle: Vehicle) -> Vehicle:
    """``vehicle`` with the full-effort rider: the machine alone."""
    return dataclasses.replace(vehicle, rider=FULL_EFFORT)


def simulate_lap(vehicle: Vehicle, track: Track, options: LapOptions | None = None) -> LapResult:
    """Simulate a lap (or ``options.laps``) of ``track`` with ``vehicle``."""
    return LapSimulator(vehicle).simulate(track, options)


def hold_torque_nm(vehicle: Vehicle, v_mps: ArrayLike, gradient: ArrayLike = 0.0) -> Array:
    """Motor torque that holds a steady speed: drag + rolling resistance + grade (6.16–6.19).

    This is how a speed limit becomes the torque limit a motor controller applies: capped at
    this torque, the bike's terminal speed is ``v_mps`` (still air, straight road; ``gradient``
    is sin θ, uphill positive). Never negative (downhill: 0, coast).
    """
    tab = lap_tables(vehicle)
    v = np.asarray(v_mps, dtype=float)
    grid = np.arange(tab.n_v) * _DV
    resist = (
        tab.k_drag * v**2
        + np.interp(v, grid, tab.frr)
        + tab.mass * tab.gravity * np.asarray(gradient, dtype=float)
    )
    torque = (resist - np.interp(v, grid, tab.f_offset)) / np.interp(v, grid, tab.f_gain)
    return np.maximum(torque, 0.0)
