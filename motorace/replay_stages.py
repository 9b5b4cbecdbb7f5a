"""Lap-based replay stages: telemetry, battery state, planner and lap prediction.

Each stage runs the estimator or planner the node runs (the pure cores of
:mod:`motorace.estimation.live` and :mod:`motorace.strategy.live`) over the windows of
:func:`motorace.replay.replay`, emits the node's derived topic with the node's layout
(``/imu/cog``, ``/vehicle/odom``, ``/lap/progress``, ``/battery/state``,
``/strategy/torque_limits``, ``/strategy/torque_limit``, ``/lap/prediction``; rosbags
messages of :mod:`motorace.io.bags`), and hands plain records to the later stages on a
shared :class:`Bus` (stage order: telemetry, battery_state, planner, prediction).

A log that already holds a stage's derived topic (``motorace replay --rate R`` records the
live nodes; ``motorace rehearse``) is *reported*, not recomputed (``derived='auto'``):
the stage decodes the recorded messages into the same records, so the report is built the
same way from either source.

Offline rates (what keeps ``--rate 0`` many times faster than real time): the lean filter
runs on IMU block means at ``roll_rate_hz`` (noise scaled by 1/√k for k samples per block;
``/imu/cog`` at that rate), the battery EKF on ``battery_rate_hz`` block means of the pack
measurement, the wheel speed on motor-speed means per ``battery_rate_hz`` block, and the lap
prediction every ``prediction_every_m`` of the lap (the node: 1 Hz wall clock). GPS fixes
and speeds are used one by one. The start-up plan is cached on disk (``plan_cache``).
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import hashlib
import math
import pickle
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from motorace import atomic
from motorace.errors import MotoraceError, UsageError
from motorace.estimation.live import PREDICTION_FIELDS, PROGRESS_FIELDS, BatteryCore, TelemetryCore
from motorace.estimation.live import CogChunks as _CogChunks
from motorace.frames import quaternion_rpy
from motorace.io import bags
from motorace.model.powertrain import peak_torque_nm
from motorace.model.track import Track, azimuthal_equidistant
from motorace.model.vehicle import Vehicle
from motorace.topics import (
    BATTERY_MEASURED,
    BATTERY_STATE,
    GPS_FIX,
    GPS_VEL,
    IMU_COG,
    IMU_RAW,
    LAP_PREDICTION,
    LAP_PROGRESS,
    MOTOR_STATE,
    TORQUE_LIMIT,
    TORQUE_LIMITS,
    VEHICLE_ODOM,
)

__all__ = [
    'GAP_MIN_S',
    'GAP_PERIODS',
    'LAP_STAGES',
    'BatteryStateStage',
    'Bus',
    'PlannerStage',
    'PredictionStage',
    'ReplaySetup',
    'TelemetryStage',
    'lap_table',
]

_NS = 1_000_000_000
_COMPLETE = 0.98  # share of the lap length that makes a log part a complete lap
_UNKNOWN_VAR = 1e6  # variance of an angle that is not estimated (yaw of /imu/cog)
GAP_PERIODS, GAP_MIN_S = 5.0, 2.0
"""An interval of an input longer than 5 nominal periods (its median interval) and 2 s is a gap
(the GPS dropout of the input statistics; the measured energy does not bridge it)."""
IMU, FIX, VEL, BAT, MOTOR = (
    IMU_RAW.path,
    GPS_FIX.path,
    GPS_VEL.path,
    BATTERY_MEASURED.path,
    MOTOR_STATE.path,
)
COG, ODOM, PROGRESS = IMU_COG.path, VEHICLE_ODOM.path, LAP_PROGRESS.path
STATE, PREDICTION = BATTERY_STATE.path, LAP_PREDICTION.path
LIMITS, LIMIT = TORQUE_LIMITS.path, TORQUE_LIMIT.path


@dataclass(frozen=True, kw_only=True)
class ReplaySetup:
    """What the lap stages need: bike, course, start state, planner settings, offline rates.

    Parameters
    ----------
    vehicle, track
        Loaded vehicle and course; ``vehicle_key``/``track_key`` name them in files.
    derived
        ``'auto'``: report a derived topic the log already holds, else compute it;
        ``'compute'`` or ``'recorded'`` force one.
    roll_rate_hz, battery_rate_hz, prediction_every_m
        Offline rates (module docstring).
    strategy, energy_kwh, power_limit_w, initial_soc, initial_cell_temp_c
        Start-up plan (:func:`~motorace.strategy.strategies.make_plan`), as the planner node.
    soc_tolerance, temperature_tolerance_c, min_replan_interval_s
        Re-plan policy (:class:`~motorace.strategy.live.ReplanPolicy`, log time).
    battery_initial_soc, air_temp_c, motor_joint
        Battery EKF start (< 0: from the first voltage at its current), ambient air, JointState
        motor name.
    plan_cache
        Directory of pickled start-up plans (``None``: plan every run).
    """

    vehicle: Vehicle
    track: Track
    vehicle_key: str = 'tt2018'
    track_key: str = 'isle_of_man_tt'
    derived: str = 'auto'
    roll_rate_hz: float = 10.0
    battery_rate_hz: float = 5.0
    prediction_every_m: float = 5000.0
    strategy: str = 'energy'
    energy_kwh: float | None = None
    power_limit_w: float | str | None = 'default'
    initial_soc: float = 1.0
    initial_cell_temp_c: float = 25.0
    soc_tolerance: float = 0.01
    temperature_tolerance_c: float = 2.0
    min_replan_interval_s: float = 2.0
    battery_initial_soc: float = -1.0
    air_temp_c: float = 25.0
    motor_joint: str = 'motor'
    plan_cache: Path | None = None

    def __post_init__(self) -> None:
        if self.derived not in ('auto', 'compute', 'recorded'):
            raise UsageError(f'derived must be auto, compute or recorded, got {self.derived!r}')
        for name in ('roll_rate_hz', 'battery_rate_hz', 'prediction_every_m'):
            if not getattr(self, name) > 0:
                raise UsageError(f'{name} must be > 0, got {getattr(self, name)}')

    @classmethod
    def load(
        cls, vehicle: str = 'tt2018', track: str = 'isle_of_man_tt', **options: Any
    ) -> ReplaySetup:
        """Load the vehicle (name or YAML) and the course (name or file)."""
        from motorace.io.params import load_vehicle
        from motorace.io.tracks import load_track

        return cls(
            vehicle=load_vehicle(vehicle),
            track=load_track(track),
            vehicle_key=vehicle,
            track_key=track,
            **options,
        )


class Bus:
    """Plain records ``(t_ns, fields)`` per topic, read by later stages in time order."""

    def __init__(self) -> None:
        self.records: dict[str, list[tuple[int, Any]]] = {}
        self._read: dict[tuple[str, int], int] = {}
        self.lap_rows: Callable[[], list[dict[str, Any]]] = list
        """The laps so far (set by the telemetry stage)."""

    def publish(self, topic: str, t_ns: int, fields: Any) -> None:
        """Add one record."""
        self.records.setdefault(topic, []).append((int(t_ns), fields))

    def new(self, topic: str, reader: object) -> list[tuple[int, Any]]:
        """Records of ``topic`` that ``reader`` has not seen yet."""
        rows = self.records.get(topic, [])
        key = (topic, id(reader))
        start = self._read.get(key, 0)
        self._read[key] = len(rows)
        return rows[start:]

    def all(self, topic: str) -> list[tuple[int, Any]]:
        """Every record of ``topic``."""
        return self.records.get(topic, [])


class _Decimator:
    """Means of samples over fixed time bins; the last (open) bin waits for more samples."""

    def __init__(self, rate_hz: float) -> None:
        self.bin_ns = round(_NS / rate_hz)
        self._held: tuple[np.ndarray, ...] | None = None

    def push(self, t_ns: np.ndarray, *columns: np.ndarray, final: bool = False) -> tuple:
        """Bin means ``(t_ns, *columns)`` of the bins closed by these samples."""
        arrays = (np.asarray(t_ns, dtype=np.int64), *(np.asarray(c, float) for c in columns))
        if self._held is not None:
            arrays = tuple(np.concatenate([h, a]) for h, a in zip(self._held, arrays, strict=True))
        t = arrays[0]
        if not len(t):
            return arrays
        b = t // self.bin_ns
        cut = len(t) if final else int(np.searchsorted(b, b[-1]))
        self._held = tuple(a[cut:] for a in arrays)
        if cut == 0:
            return tuple(a[:0] for a in arrays)
        starts = np.flatnonzero(np.r_[True, np.diff(b[:cut]) != 0])
        counts = np.diff(np.r_[starts, cut])
        out = [np.add.reduceat(t[:cut].astype(float), starts) / counts]
        for a in arrays[1:]:
            c = counts.reshape((-1,) + (1,) * (a.ndim - 1))
            out.append(np.add.reduceat(a[:cut], starts, axis=0) / c)
        out[0] = np.round(out[0]).astype(np.int64)
        return tuple(out)


def _recorded(setup: ReplaySetup, topics: dict[str, str], topic: str) -> bool:
    return setup.derived == 'recorded' or (setup.derived == 'auto' and topic in topics)


def _labelled(raw: bags.RawMessage) -> dict[str, float] | None:
    """``{label: value}`` of a labelled Float64MultiArray; None if it does not parse."""
    try:
        msg = raw.decode()
    except Exception:  # a corrupt derived message is skipped (counted by the caller)
        return None
    labels = [s.strip() for s in msg.layout.dim[0].label.split(',')] if msg.layout.dim else []
    if len(labels) != len(msg.data):
        return None
    return dict(zip(labels, (float(v) for v in msg.data), strict=True))


_XYZ, _XYZW = ('x', 'y', 'z'), ('x', 'y', 'z', 'w')
_STAMP = ('header.stamp.sec', 'header.stamp.nanosec')


@functools.cache
def _encoder(topic: str) -> bags.CdrEncoder:
    """The serialiser of a derived topic (frame ids and field labels as the nodes')."""
    if topic == COG:
        template = bags.imu_msg(
            0,
            frame_id='base_link',
            angular_velocity_rad_s=(0, 0, 0),
            linear_acceleration_m_s2=(0, 0, 0),
            orientation_xyzw=(0, 0, 0, 1),
        )
        paths = (
            *_STAMP,
            *(f'orientation.{c}' for c in _XYZW),
            'orientation_covariance',
            *(f'angular_velocity.{c}' for c in _XYZ),
            'angular_velocity_covariance',
            *(f'linear_acceleration.{c}' for c in _XYZ),
            'linear_acceleration_covariance',
        )
    elif topic == ODOM:
        t = bags.typestore().types
        template = t['nav_msgs/msg/Odometry'](
            header=t['std_msgs/msg/Header'](
                stamp=t['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id='map'
            ),
            child_frame_id='base_link',
            pose=t['geometry_msgs/msg/PoseWithCovariance'](
                pose=t['geometry_msgs/msg/Pose'](
                    position=t['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.0),
                    orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
                ),
                covariance=np.zeros(36),
            ),
            twist=t['geometry_msgs/msg/TwistWithCovariance'](
                twist=t['geometry_msgs/msg/Twist'](
                    linear=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                    angular=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                ),
                covariance=np.zeros(36),
            ),
        )
        paths = (
            *_STAMP,
            *(f'pose.pose.position.{c}' for c in _XYZ),
            *(f'pose.pose.orientation.{c}' for c in _XYZW),
            'pose.covariance',
            *(f'twist.twist.linear.{c}' for c in _XYZ),
            *(f'twist.twist.angular.{c}' for c in _XYZ),
            'twist.covariance',
        )
    elif topic == PROGRESS:
        template = bags.labelled_array_msg(PROGRESS_FIELDS, [0.0] * len(PROGRESS_FIELDS))
        paths = ('data',)
    else:
        template = bags.battery_msg(0, voltage_v=0.0, current_a=0.0)
        floats = ('voltage', 'temperature', 'current', 'charge', 'capacity', 'design_capacity')
        paths = (*_STAMP, *floats, 'percentage', 'power_supply_status')
    return bags.CdrEncoder(template, paths)


def _odometry_cdr(o: dict[str, float]) -> bags.Cdr:
    """``nav_msgs/Odometry`` as the telemetry node publishes it (``map`` → ``base_link``)."""
    pose_cov = np.diag([o['position_std_m'] ** 2] * 2 + [_UNKNOWN_VAR] * 4).ravel()
    twist_cov = np.diag([o['speed_std_mps'] ** 2] + [_UNKNOWN_VAR] * 5).ravel()
    q = quaternion_rpy(o['roll_rad'], o['pitch_rad'], o['yaw_rad'])
    stamp = o['t_ns']
    return _encoder(ODOM).encode(
        stamp // _NS, stamp % _NS, o['east_m'], o['north_m'], 0.0, *q, pose_cov,
        o['speed_mps'], 0.0, 0.0, 0.0, 0.0, o['yaw_rate_radps'], twist_cov,
    )  # fmt: skip


def _cog_cdr(c: dict[str, Any]) -> bags.Cdr:
    """``/imu/cog`` as the telemetry node publishes it (roll/pitch in ``orientation``)."""
    cov = np.zeros((3, 3))
    cov[:2, :2] = c['roll_pitch_cov']
    cov[2, 2] = _UNKNOWN_VAR
    stamp = c['t_ns']
    return _encoder(COG).encode(
        stamp // _NS, stamp % _NS, *quaternion_rpy(c['roll_rad'], c['pitch_rad'], 0.0),
        cov.ravel(), *c['gyro_radps'], (np.eye(3) * c['gyro_std_radps'] ** 2).ravel(),
        *c['accel_mps2'], np.diag(np.asarray(c['accel_std_mps2']) ** 2).ravel(),
    )  # fmt: skip


def _state_cdr(t_ns: int, voltage_v: float, current_a: float, est: dict, capacity_ah: float):
    """``/battery/state`` as the battery node publishes it (SOC clipped to [0, 1])."""
    soc = min(max(est['soc'], 0.0), 1.0)
    status = 2 if current_a < 0 else (1 if current_a > 0 else 0)  # as bags.battery_msg
    return _encoder(STATE).encode(
        t_ns // _NS, t_ns % _NS, voltage_v, est['cell_temp_c'], current_a, soc * capacity_ah,
        capacity_ah, capacity_ah, soc, status,
    )  # fmt: skip


def _plot(path: Path, title: str, xlabel: str, panels: Sequence[tuple]) -> None:
    """Stacked panels ``(ylabel, [(x, y, label, band or None), ...])``; band = (lo, hi)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(panels), 1, sharex=True, figsize=(10, 2.6 * len(panels)))
    for ax, (ylabel, lines) in zip(np.atleast_1d(axes), panels, strict=True):
        for x, y, label, band in lines:
            (line,) = ax.plot(x, y, lw=0.8, label=label)
            if band is not None:
                ax.fill_between(x, band[0], band[1], color=line.get_color(), alpha=0.25, lw=0)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if any(label for _, _, label, _ in lines):
            ax.legend(loc='upper right', fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel(xlabel)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _rows(records: list[tuple[int, dict]], *keys: str) -> tuple[np.ndarray, ...]:
    """Columns ``(t_s, key1, ...)`` of bus records."""
    t = np.array([r[0] for r in records], dtype=float) / _NS
    return (t, *(np.array([r[1].get(k, math.nan) for r in records], dtype=float) for k in keys))


def _lap_of(records: list[tuple[int, dict]]) -> np.ndarray:
    return np.array([r[1]['lap'] for r in records], dtype=float)


class _LapStage:
    """Common parts: setup, bus, the derived topic that decides computed vs recorded."""

    name = ''
    topics: tuple[str, ...] = ()
    output = ''

    def __init__(self, setup: ReplaySetup | None = None, bus: Bus | None = None) -> None:
        self.explicit = setup is not None
        self.setup = setup or _default_setup()
        self.bus = bus
        self.recorded = False
        self.active = True
        self.emitted = 0
        self.errors: dict[str, int] = {}

    def start(self, topics: dict[str, str], bus: Bus) -> None:
        """Before the first window: the log's topics and the shared bus (if none was given).

        A derived topic the log holds is reported; a stage made without a setup computes
        nothing (it only reports what was recorded).
        """
        self.bus = self.bus or bus
        self.recorded = _recorded(self.setup, topics, self.output)
        self.active = self.recorded or self.explicit

    @property
    def source(self) -> str:
        """``'recorded'``, ``'computed'`` or ``'off'`` (no setup and nothing recorded)."""
        return 'recorded' if self.recorded else 'computed' if self.active else 'off'

    @property
    def computing(self) -> bool:
        """Whether this stage computes its topic (active, and the log does not hold it)."""
        return self.active and not self.recorded

    def process(self, window: Any, emit: Callable) -> None:
        """One window: decode the recorded derived topic, or compute it."""
        if self.recorded:
            self._process_recorded(window)
        elif self.active:
            self._compute(window, emit)

    def _process_recorded(self, window: Any) -> None:
        raise NotImplementedError

    def _compute(self, window: Any, emit: Callable) -> None:
        raise NotImplementedError

    def _error(self, what: str) -> None:
        self.errors[what] = self.errors.get(what, 0) + 1


class TelemetryStage(_LapStage):
    """IMU to CoG, lean estimate with bounds, track position, lap crossings and lap times.

    Emits ``/imu/cog`` (at ``roll_rate_hz``), ``/vehicle/odom`` and ``/lap/progress`` (per
    GPS fix); publishes ``progress``, ``roll`` and ``crossings`` records on the bus.
    """

    name = 'telemetry'
    topics = (IMU, FIX, VEL, MOTOR)
    output = PROGRESS

    def __init__(self, setup: ReplaySetup | None = None, bus: Bus | None = None) -> None:
        super().__init__(setup, bus)
        s = self.setup
        self.core: TelemetryCore | None = None
        self._imu = _Decimator(s.roll_rate_hz)
        self._motor = _Decimator(s.battery_rate_hz)
        self._last = {k: -1 for k in range(4)}
        self.fix_status: dict[str, int] = {}
        self.out_of_order = 0
        self._crossings = 0

    def start(self, topics: dict[str, str], bus: Bus) -> None:
        """As every lap stage; the laps are offered on the bus."""
        super().start(topics, bus)
        self.bus.lap_rows = self.lap_rows

    def _make_core(self, imu: bags.ImuSeries) -> TelemetryCore:
        s = self.setup
        dt = np.diff(imu.stamp_ns) / _NS
        dt = dt[dt > 0]
        log_hz = 1.0 / float(np.median(dt)) if len(dt) else s.roll_rate_hz
        k = max(1.0, log_hz / s.roll_rate_hz)
        sensors = s.vehicle.sensors
        imu_p = dataclasses.replace(
            sensors.imu,
            rate_hz=min(s.roll_rate_hz, log_hz),
            gyro_noise_radps=sensors.imu.gyro_noise_radps / math.sqrt(k),
            accel_noise_mps2=sensors.imu.accel_noise_mps2 / math.sqrt(k),
        )
        return TelemetryCore(dataclasses.replace(sensors, imu=imu_p), s.vehicle, s.track)

    def _events(self, window: Any, final: bool) -> list[tuple]:
        ev: list[tuple] = []
        imu = window.series.get(IMU) if window is not None else None
        cols: tuple = (np.empty(0, np.int64), np.empty((0, 3)), np.empty((0, 3)))
        if imu is not None and len(imu):
            if self.core is None:
                self.core = self._make_core(imu)
                self._cog = _CogChunks(self.core)
            ok = imu.valid
            cols = (
                imu.stamp_ns[ok],
                imu.angular_velocity_rad_s[ok],
                imu.linear_acceleration_m_s2[ok],
            )
        if self.core is not None:
            t, g, a = self._imu.push(*cols, final=final)
            t, g, a, std = self._cog.push(t / _NS, g, a, final)
            ev += [
                (round(ti * _NS), 0, ti, gi, ai, si)
                for ti, gi, ai, si in zip(t.tolist(), g, a, std, strict=True)
            ]
        if window is None:
            return ev
        vel = window.series.get(VEL)
        if vel is not None and len(vel):
            ok = vel.valid
            ev += [
                (ti, 1, si, vi)
                for ti, si, vi in zip(
                    vel.stamp_ns[ok].tolist(), vel.speed_m_s[ok].tolist(), vel.linear_m_s[ok],
                    strict=True,
                )
            ]  # fmt: skip
        motor = window.series.get(MOTOR)
        if motor is not None and len(motor) and self.setup.motor_joint in motor.name:
            j = motor.name.index(self.setup.motor_joint)
            w = motor.velocity[:, j]
            ok = np.isfinite(w)
            t, w = self._motor.push(motor.stamp_ns[ok], w[ok])
            ev += [(ti, 2, wi) for ti, wi in zip(t.tolist(), w.tolist(), strict=True)]
        fix = window.series.get(FIX)
        if fix is not None and len(fix):
            ok = fix.valid
            tr = self.setup.track
            east, north = azimuthal_equidistant(
                fix.latitude_deg[ok], fix.longitude_deg[ok], tr.centre_lat_deg, tr.centre_lon_deg
            )
            ev += [
                (ti, 3, e, n)
                for ti, e, n in zip(
                    fix.stamp_ns[ok].tolist(), np.atleast_1d(east).tolist(),
                    np.atleast_1d(north).tolist(), strict=True,
                )
            ]  # fmt: skip
        ev.sort(key=lambda e: (e[0], e[1]))
        return ev

    def _compute(self, window: Any, emit: Callable) -> None:
        """Run the telemetry core over this window's inputs."""
        self._run(self._events(window, final=False), emit)

    def _run(self, events: list[tuple], emit: Callable) -> None:
        core = self.core
        if core is None:
            return
        for ev in events:
            t_ns, kind = ev[0], ev[1]
            if t_ns <= self._last[kind]:  # as the node: a stamp not after the last is dropped
                self.out_of_order += 1
                continue
            self._last[kind] = t_ns
            try:
                if kind == 0:
                    out = core.lean(ev[2], ev[3], ev[4], ev[5])
                    if out is not None:
                        emit(COG, _cog_cdr(out), out['t_ns'])
                        std = math.sqrt(out['roll_pitch_cov'][0, 0])
                        self.bus.publish('roll', out['t_ns'], (out['roll_rad'], std))
                elif kind == 1:
                    core.gps_speed_update(t_ns, ev[2], ev[3])
                elif kind == 2:
                    core.wheel_update(t_ns, ev[2])
                else:
                    matched = core.fix(t_ns, ev[2], ev[3])
                    if matched is None:  # the track filter re-initialises (core.faults)
                        continue
                    progress, odom, status = matched
                    self.fix_status[status] = self.fix_status.get(status, 0) + 1
                    emit(ODOM, _odometry_cdr(odom), t_ns)
                    emit(PROGRESS, _encoder(PROGRESS).encode(list(progress.values())), t_ns)
                    self.emitted += 3
                    self.bus.publish('progress', t_ns, progress)
                    for c in core.crossings_s[self._crossings :]:
                        self.bus.publish('crossings', round(c * _NS), c)
                    self._crossings = len(core.crossings_s)
            except MotoraceError as exc:  # the node counts an estimator refusal, goes on
                self._error(getattr(exc, 'reason', type(exc).__name__))

    def _process_recorded(self, window: Any) -> None:
        for raw in window.raw.get(PROGRESS, []):
            fields = _labelled(raw)
            if fields is None or not math.isfinite(fields.get('lap', math.nan)):
                self._error('bad_progress')
                continue
            t_ns = round(fields.get('stamp_s', raw.log_time_ns / _NS) * _NS)
            prev = self.bus.all('progress')
            if prev and fields['lap'] > prev[-1][1]['lap']:
                c = fields['stamp_s'] - fields['lap_time_s']
                if math.isfinite(c):
                    self.bus.publish('crossings', round(c * _NS), c)
            self.bus.publish('progress', t_ns, fields)
        raws = window.raw.get(COG, [])
        if raws:
            cog, _ = bags.decode_series(bags.IMU, raws)
            q = cog.orientation_xyzw
            roll = np.arctan2(
                2 * (q[:, 3] * q[:, 0] + q[:, 1] * q[:, 2]), 1 - 2 * (q[:, 0] ** 2 + q[:, 1] ** 2)
            )
            std = np.sqrt(np.maximum(cog.orientation_covariance[:, 0], 0.0))
            for t, r, s in zip(cog.stamp_ns.tolist(), roll.tolist(), std.tolist(), strict=True):
                self.bus.publish('roll', t, (r, s))

    def finish(self, emit: Callable) -> None:
        """Flush the open IMU bin at the end of the log."""
        if self.computing:
            self._run(self._events(None, final=True), emit)

    def crossings_s(self) -> np.ndarray:
        """Lap-line crossing times [s]."""
        return np.array([c for _, c in self.bus.all('crossings')], dtype=float)

    def lap_rows(self) -> list[dict[str, Any]]:
        """Laps between crossings (and from the log start / to its end), with their times.

        A lap is ``complete`` when it covers at least ``complete_fraction`` of the lap: every
        lap between two crossings, and a first or last part of the log that starts or ends
        that close to the line (a log that starts at the line).
        """
        progress = self.bus.all('progress')
        if not progress:
            return []
        length = self._lap_length(progress)
        t = np.array([r[0] for r in progress]) / _NS
        step = np.diff([r[1]['distance_m'] for r in progress])
        run = np.r_[0.0, np.cumsum((step + 0.5 * length) % length - 0.5 * length)]
        edges = [t[0], *self.crossings_s().tolist(), t[-1]]
        rows = []
        for k in range(len(edges) - 1):
            t0, t1 = edges[k], edges[k + 1]
            covered = float(np.interp(t1, t, run) - np.interp(t0, t, run))
            if t1 <= t0 or covered <= 0:
                continue
            rows.append(
                {
                    'lap': k + 1,
                    'start_s': t0,
                    'end_s': t1,
                    'lap_time_s': t1 - t0,
                    'distance_m': covered,
                    'complete': covered >= _COMPLETE * length,
                }
            )
        return rows

    def _lap_length(self, progress: list[tuple[int, dict]]) -> float:
        """Lap length of the progress records (distance / lap fraction), else the setup's."""
        _, d, frac = _rows(progress[:: max(len(progress) // 200, 1)], 'distance_m', 'lap_fraction')
        ok = frac > 0.05
        return float(np.median(d[ok] / frac[ok])) if ok.any() else self.setup.track.length_m

    def summary(self) -> dict[str, Any]:
        """Section of summary.json: laps, lap times, fix statuses."""
        crossings = self.crossings_s()
        progress = self.bus.all('progress')
        roll = self.bus.all('roll')
        out: dict[str, Any] = {
            'source': self.source,
            'progress_messages': len(progress),
            'roll_samples': len(roll),
            'crossings_s': crossings.round(3).tolist(),
            'lap_times_s': [round(r['lap_time_s'], 3) for r in self.lap_rows() if r['complete']],
            'completed_laps': sum(r['complete'] for r in self.lap_rows()),
            'fix_status': self.fix_status,
            'out_of_order': self.out_of_order,
            'errors': self.errors,
            'filter_resets': dict(self.core.faults.counts) if self.core else {},
        }
        if roll:
            r = np.array([v[0] for _, v in roll])
            out['max_lean_deg'] = float(np.degrees(np.abs(r).max()))
        return out

    def figures(self, directory: Path) -> list[str]:
        """``roll.png``: lean estimate ± 2σ against log time."""
        roll = self.bus.all('roll')
        if not roll:
            return []
        t = np.array([r[0] for r in roll]) / _NS
        r = np.degrees([v[0] for _, v in roll])
        s = np.degrees([v[1] for _, v in roll])
        lines = [(t, r, 'roll estimate (right down +)', (r - 2 * s, r + 2 * s))]
        _plot(
            directory / 'roll.png',
            'Lean angle estimate ± 2σ',
            'log time [s]',
            [('roll [°]', lines)],
        )
        return ['roll.png']


class BatteryStateStage(_LapStage):
    """Battery EKF: SOC ± 2σ, cell temperature ± 2σ, energy remaining; energy per lap.

    Emits ``/battery/state`` per (block-mean) measurement; publishes ``battery`` records.
    """

    name = 'battery_state'
    topics = (BAT,)
    output = STATE

    def __init__(self, setup: ReplaySetup | None = None, bus: Bus | None = None) -> None:
        super().__init__(setup, bus)
        s = self.setup
        self.core = BatteryCore(
            s.vehicle, air_temp_c=s.air_temp_c, initial_soc=s.battery_initial_soc
        )
        self._dec = _Decimator(s.battery_rate_hz)
        self._energy: list[np.ndarray] = []  # (t_s, cumulative discharge energy Wh) columns
        self._e_total = 0.0
        self._last_p: tuple[float, float] | None = None
        self._measured_temp: list[np.ndarray] = []
        self._valid_t: list[np.ndarray] = []  # log times [s] of the valid measurements
        self._last_ns = -1

    def _accumulate_energy(self, s: bags.BatterySeries) -> None:
        ok = s.valid
        t = s.log_time_ns[ok] / _NS
        p = s.discharge_power_w[ok]
        self._valid_t.append(t)
        if self._last_p is not None:
            t, p = np.r_[self._last_p[0], t], np.r_[self._last_p[1], p]
        if len(t) >= 2:
            dt = np.diff(t)
            inc = np.where(dt <= GAP_MIN_S, 0.5 * (p[1:] + p[:-1]) * dt, 0.0) / 3600.0
            e = self._e_total + np.cumsum(inc)
            self._energy.append(np.column_stack([t[1:], e]))
            self._e_total = float(e[-1])
        if len(t):
            self._last_p = (float(t[-1]), float(p[-1]))
        self._measured_temp.append(np.column_stack([s.log_time_ns / _NS, s.temperature_c]))

    def process(self, window: Any, emit: Callable) -> None:
        """The measured energy in both modes, then the recorded or computed pack state."""
        s = window.series.get(BAT)
        if self.active and s is not None and len(s):
            self._accumulate_energy(s)
        super().process(window, emit)

    def _process_recorded(self, window: Any) -> None:
        """Decode ``/battery/state`` onto the bus."""
        raws = window.raw.get(STATE, [])
        if raws:
            st, _ = bags.decode_series(bags.BATTERY, raws)
            for t, soc, temp in zip(
                st.stamp_ns.tolist(),
                st.percentage.tolist(),
                st.temperature_c.tolist(),
                strict=True,
            ):
                self.bus.publish('battery', t, {'soc': soc, 'cell_temp_c': temp})

    def _compute(self, window: Any, emit: Callable) -> None:
        """Battery EKF over the window's pack measurements."""
        s = window.series.get(BAT)
        if s is None or not len(s):
            return
        self._run(
            self._dec.push(
                s.stamp_ns[s.valid],
                s.voltage_v[s.valid],
                -s.current_a[s.valid],
                s.temperature_c[s.valid],
            ),
            emit,
        )

    def _run(self, cols: tuple, emit: Callable) -> None:
        progress = self.bus.all('progress')
        for t_ns, v, i, temp in zip(*(c.tolist() for c in cols), strict=True):
            if t_ns <= self._last_ns or not v > 0:
                self._error('out_of_order' if t_ns <= self._last_ns else 'malformed')
                continue
            self._last_ns = t_ns
            if progress:
                self.core.speed_mps = max(progress[-1][1]['speed_mps'], 0.0)
            try:
                est = self.core.measured(t_ns, v, i, temp)
            except MotoraceError as exc:  # gated, as the node counts it
                self._error(getattr(exc, 'reason', type(exc).__name__))
                continue
            if est is None:  # the EKF re-initialises (core.faults)
                continue
            self.bus.publish('battery', t_ns, est)
            emit(STATE, _state_cdr(t_ns, v, -i, est, self.core.capacity_ah), t_ns)
            self.emitted += 1

    def finish(self, emit: Callable) -> None:
        """Flush the open measurement bin."""
        if self.computing:
            e = np.empty(0)
            self._run(self._dec.push(np.empty(0, np.int64), e, e, e, final=True), emit)

    def energy_between(self, t0_s: float, t1_s: float) -> float:
        """Measured discharge energy [kWh] between two log times."""
        if not self._energy:
            return math.nan
        e = np.concatenate(self._energy)
        return float(np.interp(t1_s, e[:, 0], e[:, 1]) - np.interp(t0_s, e[:, 0], e[:, 1])) / 1e3

    def measured_times_s(self) -> np.ndarray:
        """Log times [s] of the valid ``/battery/measured`` samples (energy, temperature)."""
        return np.concatenate(self._valid_t) if self._valid_t else np.empty(0)

    def peak_measured_c(self, t0_s: float = -math.inf, t1_s: float = math.inf) -> float | None:
        """Hottest measured pack temperature between two log times."""
        if not self._measured_temp:
            return None
        m = np.concatenate(self._measured_temp)
        sel = m[(m[:, 0] >= t0_s) & (m[:, 0] <= t1_s), 1]
        sel = sel[np.isfinite(sel)]
        return float(sel.max()) if len(sel) else None

    def summary(self) -> dict[str, Any]:
        """Section of summary.json."""
        rows = self.bus.all('battery')
        out: dict[str, Any] = {
            'source': self.source,
            'estimates': len(rows),
            'energy_used_kwh': self._e_total / 1e3,
            'peak_measured_temp_c': self.peak_measured_c(),
            'errors': self.errors,
            'filter_resets': dict(self.core.faults.counts),
        }
        if rows:
            temp = _rows(rows, 'cell_temp_c')[1]
            last = rows[-1][1]
            out |= {
                'final_soc': last['soc'],
                'final_soc_std': last.get('soc_std'),
                'peak_cell_temp_c': float(np.nanmax(temp)),
                'energy_remaining_wh': last.get('energy_remaining_wh'),
                'voltage_updates': dict(self.core.voltage_status),
            }
        return out

    def figures(self, directory: Path) -> list[str]:
        """``soc_temperature.png``: SOC and cell temperature ± 2σ, measured temperature."""
        rows = self.bus.all('battery')
        if not rows:
            return []
        t, soc, s_std, temp, t_std = _rows(
            rows, 'soc', 'soc_std', 'cell_temp_c', 'cell_temp_std_c'
        )
        soc_band = (
            None if np.isnan(s_std).all() else (100 * (soc - 2 * s_std), 100 * (soc + 2 * s_std))
        )
        t_band = None if np.isnan(t_std).all() else (temp - 2 * t_std, temp + 2 * t_std)
        temp_lines = [(t, temp, 'cell (estimate ± 2σ)', t_band)]
        if self._measured_temp:  # under the estimate
            m = np.concatenate(self._measured_temp)
            temp_lines.insert(0, (m[:, 0], m[:, 1], 'pack sensor', None))
        _plot(
            directory / 'soc_temperature.png',
            'Battery state estimate',
            'log time [s]',
            [
                ('SOC [%]', [(t, 100 * soc, 'SOC (estimate ± 2σ)', soc_band)]),
                ('temperature [°C]', temp_lines),
            ],
        )
        return ['soc_temperature.png']


class PlannerStage(_LapStage):
    """Start-up plan (``make_plan``, cached), re-planned on drift or a new lap as the node.

    Emits ``/strategy/torque_limits`` on every plan and ``/strategy/torque_limit`` when the
    limit where the bike is changes; publishes ``plan`` (segments) and ``limit`` records.
    """

    name = 'planner'
    topics = ()
    output = LIMITS

    def __init__(self, setup: ReplaySetup | None = None, bus: Bus | None = None) -> None:
        super().__init__(setup, bus)
        self.policy = None
        self.plan_cached = False
        self.no_limit_nm = peak_torque_nm(self.setup.vehicle)
        self._current: float | None = None  # the torque limit last emitted
        self._limits: Any = None  # the active plan's strategy.limits.Limits
        self._starts: list[float] = []  # its segment starts
        self._key: tuple | None = None  # (segment, at its speed limit), limit: the last limit
        self._segments: list[tuple[float, float, float]] = []
        self._state: dict[str, float] = {}
        self._limit_rows: list[tuple[int, float]] = []

    def _make_plan(self) -> Any:
        from motorace.strategy.strategies import make_plan

        s = self.setup
        args = {
            'strategy': s.strategy, 'track_key': s.track_key, 'energy_kwh': s.energy_kwh,
            'power_limit_w': s.power_limit_w, 'initial_soc': s.initial_soc,
            'initial_cell_temp_c': s.initial_cell_temp_c,
        }  # fmt: skip
        path = None
        if s.plan_cache is not None:
            key = hashlib.sha256(
                repr(
                    (
                        s.vehicle,
                        s.track.name,
                        s.track.length_m,
                        s.track.n_points,
                        sorted(args.items()),
                    )
                ).encode()
            ).hexdigest()[:20]
            path = Path(s.plan_cache) / f'plan-{key}.pickle'
            if path.is_file():
                try:
                    self.plan_cached = True
                    return pickle.loads(path.read_bytes())
                except Exception:  # a stale or corrupt cache entry: plan again
                    self.plan_cached = False
        plan = make_plan(s.vehicle, s.track, **args)
        if path is not None:
            atomic.write_bytes(path, pickle.dumps(plan))  # concurrent replays: one wins
        return plan

    def _compute(self, window: Any, emit: Callable) -> None:
        """Re-plan on the window's progress and battery records; current limit changes."""
        rows = [(t, 0, f) for t, f in self.bus.new('progress', self)]
        if self.policy is None:  # plan once the bike is on the course
            if not rows:
                return
            from motorace.strategy.live import ReplanPolicy

            s = self.setup
            self.policy = ReplanPolicy(
                base=self._make_plan(),
                soc_tolerance=s.soc_tolerance,
                temperature_tolerance_c=s.temperature_tolerance_c,
                min_interval_s=s.min_replan_interval_s,
            )
            self._set_plan(self.policy.plan, window.start_ns, emit)
        rows += [(t, 1, f) for t, f in self.bus.new('battery', self)]
        rows.sort(key=lambda r: (r[0], r[1]))
        for t_ns, kind, fields in rows:
            if kind == 0:
                self._state.update(
                    distance_m=fields['distance_m'],
                    speed_mps=max(fields['speed_mps'], 0.0),
                    lap=fields['lap'],
                )
            else:
                self._state.update(soc=fields['soc'], cell_temp_c=fields['cell_temp_c'])
            self._current_limit(t_ns, emit)
            if len(self._state) == 5:
                self._maybe_replan(t_ns, emit)

    def _maybe_replan(self, t_ns: int, emit: Callable) -> None:
        from motorace.strategy.laps import MidLapState

        st = self._state
        try:
            state = MidLapState(
                distance_m=st['distance_m'],
                speed_mps=st['speed_mps'],
                soc=st['soc'],
                cell_temp_c=st['cell_temp_c'],
            )
            first = self.policy.replans == 0 and self.policy.lap is None
            now = t_ns / _NS
            if first:  # as the node: the start-up plan is re-planned from the first live state
                self.policy.due(now, st['lap'], state)
                plan = self.policy.replan(now, state)
            else:
                plan = self.policy.step(now, st['lap'], state)
        except MotoraceError as exc:  # the node keeps the last plan and reports the error
            self._error(type(exc).__name__)
            return
        if plan is not None:
            self._set_plan(plan, t_ns, emit)

    def _set_plan(self, plan: Any, t_ns: int, emit: Callable) -> None:
        segs = [(g.start_m, g.end_m, g.torque_limit_nm) for g in plan.limits.segments]
        self._segments = segs
        self._limits = plan.limits
        self._starts = [g.start_m for g in plan.limits.segments]
        self._key = None
        labels = [f'S{k}:{a:.1f}-{b:.1f}' for k, (a, b, _) in enumerate(segs, start=1)]
        emit(LIMITS, bags.labelled_array_msg(labels, [g[2] for g in segs]), t_ns)
        self.bus.publish('plan', t_ns, segs)
        self._current = None
        self._current_limit(t_ns, emit)

    def _current_limit(self, t_ns: int, emit: Callable | None) -> None:
        """The limit the planner node publishes here: as ``deployment_planner`` computes it."""
        from motorace.strategy.live import REPUBLISH_NM

        if 'distance_m' not in self._state or self._limits is None:
            return
        d, v = self._state['distance_m'], self._state['speed_mps']
        # the limit depends only on the segment the bike is in and whether it is at the
        # segment's speed limit: the same key gives the same limit without recomputing it
        k = bisect.bisect_right(self._starts, d) - 1
        inside = k >= 0 and d < self._limits.segments[k].end_m
        key = (k, v >= self._limits.segments[k].speed_limit_mps) if inside else None
        if self._key is not None and key == self._key[0]:
            current = self._key[1]
        else:
            current = min(
                self._limits.controller_torque_nm(self.setup.vehicle, d, v), self.no_limit_nm
            )
            self._key = (key, current)
        if self._current is not None and abs(current - self._current) < REPUBLISH_NM:
            return
        self._current = current
        self._limit_rows.append((t_ns, current))
        if emit is not None:
            emit(LIMIT, bags.float64_cdr(current), t_ns)
            self.emitted += 1

    def _process_recorded(self, window: Any) -> None:
        for raw in window.raw.get(LIMITS, []):
            fields = _labelled(raw)
            if fields is None:
                self._error('bad_limits')
                continue
            segs = []
            for label, value in fields.items():
                rng = label.split(':', 1)[-1].rsplit('-', 1)
                try:
                    segs.append((float(rng[0]), float(rng[1]), value))
                except (ValueError, IndexError):
                    self._error('bad_limits')
            self.bus.publish('plan', raw.log_time_ns, segs)
        for raw in window.raw.get(LIMIT, []):
            try:
                self._limit_rows.append((raw.log_time_ns, float(raw.decode().data)))
            except Exception:  # corrupt message: counted
                self._error('bad_limit')

    def limit_at_times(self, t_ns: np.ndarray) -> np.ndarray:
        """The published current torque limit in force at each time (NaN before the first)."""
        if not self._limit_rows:
            return np.full(len(t_ns), np.nan)
        lt = np.array([r[0] for r in self._limit_rows])
        lv = np.array([r[1] for r in self._limit_rows])
        k = np.searchsorted(lt, t_ns, side='right') - 1
        return np.where(k >= 0, lv[np.maximum(k, 0)], np.nan)

    def summary(self) -> dict[str, Any]:
        """Section of summary.json."""
        out: dict[str, Any] = {
            'source': self.source,
            'plans_published': len(self.bus.all('plan')),
            'limit_changes': len(self._limit_rows),
            'errors': self.errors,
        }
        if self.policy is not None:
            base = self.policy.base
            out |= {
                'strategy': base.strategy,
                'plan_from_cache': self.plan_cached,
                'replans': self.policy.replans,
                'segments': len(base.limits.segments),
                'planned_lap_time_s': base.result.lap_time_s,
                'planned_energy_kwh': base.result.energy_kwh,
                'planned_max_cell_temp_c': base.result.max_cell_temp_c,
                'feasible': base.feasible,
            }
        return out

    def figures(self, directory: Path) -> list[str]:
        """``speed_torque_limit.png``: speed and torque limit against lap distance, per lap."""
        progress = self.bus.all('progress')
        if not progress:
            return []
        _, d, v = _rows(progress, 'distance_m', 'speed_mps')
        lap = _lap_of(progress)
        limit = self.limit_at_times(np.array([r[0] for r in progress]))
        speed_lines, limit_lines = [], []
        for n in np.unique(lap):
            sel = lap == n
            order = np.argsort(d[sel], kind='stable')
            label = f'lap {int(n) + 1}' if n >= 0 else ''
            speed_lines.append((d[sel][order] / 1e3, 3.6 * v[sel][order], label, None))
            limit_lines.append((d[sel][order] / 1e3, limit[sel][order], label, None))
        _plot(
            directory / 'speed_torque_limit.png',
            'Speed and motor torque limit per lap',
            'distance from the lap line [km]',
            [('speed [km/h]', speed_lines), ('torque limit [N·m]', limit_lines)],
        )
        return ['speed_torque_limit.png']


class PredictionStage(_LapStage):
    """Rest-of-lap prediction under the active plan every ``prediction_every_m``.

    Emits ``/lap/prediction`` (:data:`~motorace.estimation.live.PREDICTION_FIELDS`).
    """

    name = 'prediction'
    topics = ()
    output = PREDICTION

    def __init__(self, setup: ReplaySetup | None = None, bus: Bus | None = None) -> None:
        super().__init__(setup, bus)
        self._sim = None
        self._predictor = None
        self._segments: list | None = None
        self._plan_stale = True
        self._battery: dict[str, float] | None = None
        self._lap_start: tuple[float, float, float] | None = None
        self._next_m: tuple[float, float] | None = None
        self.rows: list[tuple[int, dict]] = []

    def _ensure(self) -> None:
        from motorace.estimation.lap_predictor import LapPredictor
        from motorace.model.lapsim import LapOptions, LapSimulator
        from motorace.strategy.live import torque_caps

        s = self.setup
        if self._sim is None:
            self._sim = LapSimulator(s.vehicle)
            self.no_limit_nm = peak_torque_nm(s.vehicle)
        if self._predictor is None or self._plan_stale:
            torque = (
                None
                if self._segments is None
                else torque_caps(s.track.s_m, self._segments, self.no_limit_nm)
            )
            start = LapOptions(
                initial_soc=s.initial_soc, initial_cell_temp_c=s.initial_cell_temp_c
            )
            self._predictor = LapPredictor(
                s.vehicle, s.track, torque_limit_nm=torque, simulator=self._sim, plan_options=start
            )
            self._plan_stale = False

    def _process_recorded(self, window: Any) -> None:
        """Decode the recorded ``/lap/prediction``."""
        for raw in window.raw.get(PREDICTION, []):
            fields = _labelled(raw)
            if fields is None:
                self._error('bad_prediction')
                continue
            self.rows.append((raw.log_time_ns, fields))

    def _compute(self, window: Any, emit: Callable) -> None:
        """Predict at each ``prediction_every_m`` step of the lap."""
        from motorace.strategy.live import lap_start

        rows = [(t, 0, f) for t, f in self.bus.new('progress', self)]
        rows += [(t, 1, f) for t, f in self.bus.new('battery', self)]
        rows += [(t, 2, f) for t, f in self.bus.new('plan', self)]
        rows.sort(key=lambda r: (r[0], r[1]))
        step = self.setup.prediction_every_m
        for t_ns, kind, f in rows:
            if kind == 2:
                self._segments, self._plan_stale = f, True
                continue
            if kind == 1:
                self._battery = f
                lap = self.bus.all('progress')
                if lap:
                    self._lap_start = lap_start(
                        self._lap_start, lap[-1][1]['lap'], f['soc'], f['cell_temp_c']
                    )
                continue
            key = (f['lap'], math.floor(f['distance_m'] / step))
            if self._battery is None or self._lap_start is None or key == self._next_m:
                continue
            self._next_m = key
            try:
                self._predict(t_ns, f, emit)
            except MotoraceError as exc:
                self._error(type(exc).__name__)

    def _predict(self, t_ns: int, progress: dict, emit: Callable) -> None:
        from motorace.model.battery import PackState

        self._ensure()
        plan = self._predictor.plan
        b = self._battery
        elapsed = progress.get('lap_time_s', math.nan)
        if not math.isfinite(elapsed):  # before the first crossing: the plan's time to here
            elapsed = float(np.interp(progress['distance_m'], plan.s_m, plan.t_s))
        capacity_kwh = self._sim.pack.capacity_wh / 1e3
        p = self._predictor.predict(
            s_m=progress['distance_m'],
            elapsed_s=elapsed,
            speed_mps=max(progress['speed_mps'], 0.0),
            pack_state=PackState(soc=b['soc'], t_cell_c=b['cell_temp_c']),
            energy_used_kwh=max(self._lap_start[1] - b['soc'], 0.0) * capacity_kwh,
            peak_cell_temp_c=self._lap_start[2],
        )
        values = (
            p.finish_time_s, p.delta_time_s, p.energy_kwh, p.delta_energy_kwh, p.final_soc,
            p.peak_cell_temp_c, p.delta_peak_temp_c, p.plan_finish_time_s, p.plan_elapsed_s,
            p.elapsed_s, p.s_m, progress['stamp_s'],
        )  # fmt: skip
        fields = dict(zip(PREDICTION_FIELDS, (float(v) for v in values), strict=True))
        fields['lap'] = progress['lap']
        self.rows.append((t_ns, fields))
        emit(PREDICTION, bags.labelled_array_msg(PREDICTION_FIELDS, values), t_ns)
        self.emitted += 1

    def _by_lap(self) -> dict[int, tuple[dict | None, list[dict]]]:
        """Lap number (1-based) -> (its lap row or None, its predictions)."""
        laps = self.bus.lap_rows()
        out: dict[int, tuple[dict | None, list[dict]]] = {}
        for t_ns, f in self.rows:
            if 'lap' in f:
                n = int(f['lap']) + 1
            else:  # recorded: the lap whose span holds the stamp
                t = f.get('stamp_s', t_ns / _NS)
                n = next(
                    (r['lap'] for r in laps if t < r['end_s']), laps[-1]['lap'] if laps else 1
                )
            row = next((r for r in laps if r['lap'] == n), None)
            out.setdefault(n, (row, []))[1].append(f)
        return out

    def summary(self) -> dict[str, Any]:
        """Section of summary.json: per lap, predictions against the actual lap time."""
        laps = []
        for n, (row, preds) in sorted(self._by_lap().items()):
            pred = np.array([f['lap_time_s'] for f in preds])
            item: dict[str, Any] = {'lap': n, 'predictions': len(pred)}
            if row is not None and row['complete']:
                err = pred - row['lap_time_s']
                item |= {
                    'actual_lap_time_s': row['lap_time_s'],
                    'first_error_s': float(err[0]),
                    'last_error_s': float(err[-1]),
                    'mean_abs_error_s': float(np.abs(err).mean()),
                }
            laps.append(item)
        return {
            'source': self.source,
            'predictions': len(self.rows),
            'laps': laps,
            'errors': self.errors,
        }

    def figures(self, directory: Path) -> list[str]:
        """``lap_prediction.png``: predicted lap time against distance, actual as a line."""
        if not self.rows:
            return []
        lines = []
        for n, (row, preds) in sorted(self._by_lap().items()):
            d = np.array([f['distance_m'] for f in preds]) / 1e3
            lines.append((d, [f['lap_time_s'] for f in preds], f'lap {n} predicted', None))
            lines.append((d, [f['plan_lap_time_s'] for f in preds], f'lap {n} plan', None))
            if row is not None and row['complete']:
                actual = [row['lap_time_s']] * 2
                lines.append((d[[0, -1]], actual, f'lap {n} actual', None))
        _plot(
            directory / 'lap_prediction.png',
            'Predicted vs actual lap time',
            'distance from the lap line [km]',
            [('lap time [s]', lines)],
        )
        return ['lap_prediction.png']


LAP_STAGES: dict[str, type[_LapStage]] = {
    'telemetry': TelemetryStage,
    'battery_state': BatteryStateStage,
    'planner': PlannerStage,
    'prediction': PredictionStage,
}
"""The lap stages in their run order (each reads the records of the earlier ones)."""


def _gaps(topic: str, t_s: np.ndarray, t0: float, t1: float) -> list[dict[str, Any]]:
    """Gaps of ``topic`` (sample times ``t_s``) within ``[t0, t1]`` (see :data:`GAP_PERIODS`)."""
    t = np.sort(t_s)
    nominal = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    edges = np.r_[t0, t[(t > t0) & (t < t1)], t1]
    dt = np.diff(edges)
    at = np.flatnonzero(dt > max(GAP_PERIODS * nominal, GAP_MIN_S)) if nominal > 0 else [0]
    return [
        {
            'topic': topic,
            'start_s': round(float(edges[i]), 3),
            'duration_s': round(float(dt[i]), 3),
        }
        for i in at
    ]


def lap_table(stages: Sequence[Any]) -> list[dict[str, Any]]:
    """Per lap: time, completeness, measured energy, peak measured and estimated temperature.

    ``gaps`` lists the gaps (intervals over 5 nominal periods and 2 s) of the
    inputs the lap's figures come from: the GPS progress (time, distance) and, with the
    battery stage, ``/battery/measured`` (energy, temperatures). A lap with a gap is not
    ``complete``, however much of the course it covers (``distance_m``).
    """
    tel = next((s for s in stages if isinstance(s, TelemetryStage)), None)
    bat = next((s for s in stages if isinstance(s, BatteryStateStage)), None)
    if tel is None or tel.bus is None:
        return []
    est = bat.bus.all('battery') if bat is not None and bat.bus is not None else []
    t_est, temp = _rows(est, 'cell_temp_c') if est else (np.empty(0), np.empty(0))
    t_fix = np.array([r[0] for r in tel.bus.all('progress')]) / _NS
    t_bat = bat.measured_times_s() if bat is not None else None
    out = []
    for row in tel.lap_rows():
        t0, t1 = row['start_s'], row['end_s']
        gaps = _gaps(FIX, t_fix, t0, t1)
        if bat is not None:
            sel = temp[(t_est >= t0) & (t_est <= t1)]
            gaps += _gaps(BAT, t_bat, t0, t1)
            row |= {
                'energy_kwh': bat.energy_between(t0, t1),
                'peak_measured_temp_c': bat.peak_measured_c(t0, t1),
                'peak_cell_temp_c': float(np.nanmax(sel)) if len(sel) else None,
            }
        row |= {'complete': row['complete'] and not gaps, 'gaps': gaps}
        out.append(row)
    return out


_DEFAULT: list[ReplaySetup] = []


def _default_setup() -> ReplaySetup:
    """tt2018 on the TT course (a stage made without a setup)."""
    if not _DEFAULT:
        _DEFAULT.append(ReplaySetup.load())
    return _DEFAULT[0]
