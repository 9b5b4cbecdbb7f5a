"""The node suite in one process: each synthetic message through the nodes' cores.

:class:`Pipeline` takes the virtual bike's messages of one step (CDR, receive-time order),
decodes them per topic at once (:func:`motorace.io.bags.decode_series`) and hands every
message, in receive order, to the core its node runs, with the node's conversions:

- ``telemetry`` (:class:`~motorace.estimation.live.TelemetryCore`): IMU → CoG (the step's
  samples at once, :class:`~motorace.estimation.live.CogChunks`) and lean,
  GPS speed, motor speed as wheel speed, fixes map-matched into ``/vehicle/odom`` and
  ``/lap/progress``;
- ``battery_estimator`` (:class:`~motorace.estimation.live.BatteryCore`): the pack
  measurement (current sign flipped to discharge-positive; the hottest cell thermistor
  when the pack temperature is NaN), road speed from the odometry;
- ``lap_predictor`` (:class:`~motorace.estimation.live.PredictorCore`) every
  ``prediction_period_s`` of sim time;
- ``deployment_planner`` (:class:`~motorace.closedloop.planner.LoopPlanner`) on every
  progress and battery state.

Each derived message is recorded at the receive time of its input (zero pipeline lag: the
loop waits for every core). A gated input or a refused estimate is counted in ``errors``
(by reason), as the nodes count it, and the ride goes on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from motorace.closedloop import messages
from motorace.closedloop.planner import LoopPlanner
from motorace.errors import MotoraceError
from motorace.estimation.live import (
    ESTIMATE_PERIOD_S,
    BatteryCore,
    CogChunks,
    PredictorCore,
    TelemetryCore,
)
from motorace.io import bags
from motorace.model.track import Track, azimuthal_equidistant
from motorace.strategy.limits import Limits
from motorace.topics import BATTERY_MEASURED, GPS_FIX, GPS_VEL, IMU_RAW, MOTOR_STATE

__all__ = ['Pipeline']

_NS = 1_000_000_000
_IMU, _VEL, _MOTOR, _FIX, _BAT = range(5)
_DECODED = {
    IMU_RAW.path: (_IMU, bags.IMU),
    GPS_VEL.path: (_VEL, bags.TWIST),
    MOTOR_STATE.path: (_MOTOR, bags.JOINT),
    GPS_FIX.path: (_FIX, bags.NAVSATFIX),
    BATTERY_MEASURED.path: (_BAT, bags.BATTERY),
}


class Pipeline:
    """The four pipeline nodes' cores on one bike's messages (module docstring).

    Parameters
    ----------
    telemetry, battery, predictor
        The estimation cores.
    planner
        The planner (``None``: no planner, the rider rides flat out).
    track
        The course (its centre is the ENU origin of the map-matching).
    prediction_period_s
        Sim time between lap predictions.
    motor_joint
        JointState name of the motor.
    record
        Build the derived messages (for a bag); without, the cores run alone (faster).
    """

    def __init__(
        self,
        telemetry: TelemetryCore,
        battery: BatteryCore,
        predictor: PredictorCore,
        planner: LoopPlanner | None,
        track: Track,
        *,
        prediction_period_s: float = 20.0,
        motor_joint: str = 'motor',
        record: bool = True,
    ) -> None:
        self.telemetry, self.battery, self.predictor = telemetry, battery, predictor
        self.planner = planner
        self._estimate_ns = -(2**62)
        self.track = track
        self.period_s = prediction_period_s
        self.joint = motor_joint
        self.record = record
        self.chunks = CogChunks(telemetry)
        self._half_s = telemetry.cog.window // 2 * telemetry.cog.dt
        self.progress: dict[str, float] = {}
        self.soc = math.nan
        self.cell_temp_c = math.nan
        self.next_prediction_s = 0.0
        self.errors: dict[str, int] = {}
        self.limits: Limits | None = None  # a plan not yet handed to the bike
        self.limit_nm: float | None = None  # the last torque limit, not yet handed on
        self.out: list[bags.RawMessage] = []
        if planner is not None:
            self._plan_out(planner.limits, 0)

    # ------------------------------------------------------------------ input
    def step(self, raws: Sequence[bags.RawMessage]) -> list[bags.RawMessage]:
        """Every message of one step through the cores; the derived messages, in order."""
        self.out = []
        for event in self._events(raws):
            try:
                self._dispatch(event)
            except MotoraceError as exc:  # gated or refused, as the node counts it
                self._error(getattr(exc, 'reason', type(exc).__name__))
        return self.out

    def _events(self, raws: Sequence[bags.RawMessage]) -> list[tuple]:
        by_topic: dict[str, list[bags.RawMessage]] = {}
        for raw in raws:
            if raw.topic in _DECODED:
                by_topic.setdefault(raw.topic, []).append(raw)
        events: list[tuple] = []
        for topic, group in by_topic.items():
            kind, msgtype = _DECODED[topic]
            series, bad = bags.decode_series(msgtype, group)
            if bad:
                self._error('undecodable', bad)
            if kind == _IMU:
                events += self._cog_rows(series)
            else:
                events += _rows(kind, series, self.track, self.joint)
        events.sort(key=lambda e: (e[0], e[1]))
        return events

    def _cog_rows(self, s: Any) -> list[tuple]:
        """The step's IMU samples (gated) through the CoG transform at once.

        :class:`~motorace.estimation.live.CogChunks` gives every sample the result
        :meth:`~motorace.estimation.imu.ImuToCog.step` gives it, once the samples half a
        derivative window later have arrived: each CoG sample is an event at the receive
        time of the IMU sample that completes its window, as in the node.
        """
        g = self.telemetry.gates
        gyro, accel = s.angular_velocity_rad_s, s.linear_acceleration_m_s2
        inside = np.all((gyro >= g.gyro_radps.lo) & (gyro <= g.gyro_radps.hi), axis=1) & np.all(
            (accel >= g.accel_mps2.lo) & (accel <= g.accel_mps2.hi), axis=1
        )
        ok = np.asarray(s.valid, dtype=bool) & inside
        if (~inside).any():
            self._error('range', int((~inside).sum()))
        t, w, a, std = self.chunks.push(s.stamp_ns[ok] / _NS, gyro[ok], accel[ok], False)
        if not len(t):
            return []
        stamps, logs = s.stamp_ns[ok], s.log_time_ns[ok]
        k = np.searchsorted(stamps, np.round((t + self._half_s) * _NS), side='right') - 1
        log = logs[np.clip(k, 0, len(logs) - 1)].tolist()
        t_ns = np.round(t * _NS).astype(np.int64).tolist()
        return list(zip(log, [_IMU] * len(t), t_ns, t.tolist(), w, a, std, strict=True))

    def _dispatch(self, e: tuple) -> None:
        log_ns, kind, t_ns = e[0], e[1], e[2]
        tel = self.telemetry
        if kind == _IMU:
            cog = tel.lean(e[3], e[4], e[5], e[6])
            if cog is not None and self.record:
                self.out.append(messages.cog(cog, log_ns))
        elif kind == _VEL:
            tel.gps_speed_update(t_ns, e[3], e[4])
        elif kind == _MOTOR:
            tel.wheel_update(t_ns, e[3], e[4])
        elif kind == _FIX:
            self._fix(log_ns, t_ns, e[3], e[4])
        else:
            self._measured(log_ns, t_ns, e[3], e[4], e[5])

    def _fix(self, log_ns: int, t_ns: int, east_m: float, north_m: float) -> None:
        matched = self.telemetry.fix(t_ns, east_m, north_m)
        if matched is None:  # the track filter re-initialises from the next fix
            return
        progress, odom, status = matched
        if status != 'ok':
            self._error(f'gps_{status}')
        if self.record:
            self.out.append(messages.odometry(odom, log_ns))
            self.out.append(messages.progress(progress, log_ns))
        self.battery.speed_mps = max(odom['speed_mps'], 0.0)  # the cooling's road speed
        self.progress = progress
        if self.planner is not None:
            self._planned(self.planner.on_progress(log_ns / _NS, progress), log_ns)
        if log_ns / _NS >= self.next_prediction_s and math.isfinite(self.soc):
            self.next_prediction_s = log_ns / _NS + self.period_s
            fields = self.predictor.predict(progress, self.soc, self.cell_temp_c)
            if fields is not None and self.record:
                self.out.append(messages.prediction(fields, log_ns))

    def _measured(self, log_ns: int, t_ns: int, voltage: float, current: float, temp: float):
        est = self.battery.measured(t_ns, voltage, -current, temp)
        if est is None:  # the EKF re-initialises from the next measurement
            return
        if self.record:
            cap = self.battery.capacity_ah
            self.out.append(messages.state(t_ns, (voltage, current), est, cap, log_ns))
            if t_ns - self._estimate_ns >= ESTIMATE_PERIOD_S * _NS:  # as the node sends it
                self._estimate_ns = t_ns
                self.out.append(messages.estimate(t_ns, est, log_ns))
        self.soc, self.cell_temp_c = est['soc'], est['cell_temp_c']
        self.predictor.battery(self.progress.get('lap'), self.soc, self.cell_temp_c)
        if self.planner is not None:
            out = self.planner.on_battery(log_ns / _NS, self.soc, self.cell_temp_c, est)
            self._planned(out, log_ns)

    # ------------------------------------------------------------------ output
    def _planned(self, out: Any, log_ns: int) -> None:
        if out.limits is not None:
            self._plan_out(out.limits, log_ns)
        if out.limit_nm is not None:
            self.limit_nm = out.limit_nm
            if self.record:
                self.out.append(messages.limit(out.limit_nm, log_ns))

    def _plan_out(self, limits: Limits, log_ns: int) -> None:
        self.limits = limits
        if self.record:
            self.out.append(messages.plan(limits.segments, log_ns))
        self.predictor.set_plan([(g.start_m, g.end_m, g.torque_limit_nm) for g in limits.segments])

    def _error(self, what: str, n: int = 1) -> None:
        self.errors[what] = self.errors.get(what, 0) + n


def _rows(kind: int, s: Any, track: Track, joint: str) -> list[tuple]:
    """``(log_ns, kind, stamp_ns, *values)`` per valid message of one decoded series."""
    ok = np.asarray(s.valid, dtype=bool)
    log, stamp = s.log_time_ns[ok].tolist(), s.stamp_ns[ok].tolist()
    if kind == _VEL:
        cols = [s.speed_m_s[ok].tolist(), list(s.linear_m_s[ok])]
    elif kind == _MOTOR:
        if joint not in s.name:
            return []
        j = s.name.index(joint)
        cols = [s.velocity[ok, j].tolist(), s.effort[ok, j].tolist()]
    elif kind == _FIX:
        east, north = azimuthal_equidistant(
            s.latitude_deg[ok], s.longitude_deg[ok], track.centre_lat_deg, track.centre_lon_deg
        )
        cols = [np.atleast_1d(east).tolist(), np.atleast_1d(north).tolist()]
    else:
        temp = s.temperature_c[ok]
        cells = s.cell_temperature_c[ok]
        hottest = np.where(np.isfinite(cells), cells, -np.inf).max(axis=1, initial=-np.inf)
        temp = np.where(np.isfinite(temp), temp, np.where(np.isfinite(hottest), hottest, np.nan))
        cols = [s.voltage_v[ok].tolist(), s.current_a[ok].tolist(), temp.tolist()]
    return [(lg, kind, st, *vals) for lg, st, *vals in zip(log, stamp, *cols, strict=True)]
