"""The telemetry stage: IMU to CoG, lean, track position, lap crossings (the telemetry node)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np

from motorace.errors import MotoraceError
from motorace.estimation.live import PROGRESS_FIELDS, CogChunks, TelemetryCore
from motorace.io import bags
from motorace.model.track import azimuthal_equidistant
from motorace.replay.stages.lap import (
    Bus,
    Decimator,
    LapStage,
    ReplaySetup,
    labelled,
    plot,
    record_columns,
)
from motorace.topics import (
    GPS_FIX,
    GPS_VEL,
    IMU_COG,
    IMU_RAW,
    LAP_PROGRESS,
    MOTOR_STATE,
    VEHICLE_ODOM,
)
from motorace.units import NS_PER_S

__all__ = ['TelemetryStage']

IMU, FIX, VEL, MOTOR = IMU_RAW.path, GPS_FIX.path, GPS_VEL.path, MOTOR_STATE.path
COG, ODOM, PROGRESS = IMU_COG.path, VEHICLE_ODOM.path, LAP_PROGRESS.path
_COMPLETE = 0.98  # share of the lap length that makes a log part a complete lap


class TelemetryStage(LapStage):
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
        self._imu = Decimator(s.roll_rate_hz)
        self._motor = Decimator(s.battery_rate_hz)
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
        dt = np.diff(imu.stamp_ns) / NS_PER_S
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
                self._cog = CogChunks(self.core)
            ok = imu.valid
            cols = (
                imu.stamp_ns[ok],
                imu.angular_velocity_rad_s[ok],
                imu.linear_acceleration_m_s2[ok],
            )
        if self.core is not None:
            t, g, a = self._imu.push(*cols, final=final)
            t, g, a, std = self._cog.push(t / NS_PER_S, g, a, final)
            ev += [
                (round(ti * NS_PER_S), 0, ti, gi, ai, si)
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
            w, tq = motor.velocity[:, j], motor.effort[:, j]
            ok = np.isfinite(w)
            tq = np.where(np.isfinite(tq), tq, 0.0)  # a log without torque: no drive slip
            t, w, tq = self._motor.push(motor.stamp_ns[ok], w[ok], tq[ok])
            ev += [
                (ti, 2, wi, qi)
                for ti, wi, qi in zip(t.tolist(), w.tolist(), tq.tolist(), strict=True)
            ]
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
                        emit(COG, bags.cog_cdr(out), out['t_ns'])
                        std = math.sqrt(out['roll_pitch_cov'][0, 0])
                        self.bus.publish('roll', out['t_ns'], (out['roll_rad'], std))
                elif kind == 1:
                    core.gps_speed_update(t_ns, ev[2], ev[3])
                elif kind == 2:
                    core.wheel_update(t_ns, ev[2], ev[3])
                else:
                    matched = core.fix(t_ns, ev[2], ev[3])
                    if matched is None:  # the track filter re-initialises (core.faults)
                        continue
                    progress, odom, status = matched
                    self.fix_status[status] = self.fix_status.get(status, 0) + 1
                    emit(ODOM, bags.odometry_cdr(odom), t_ns)
                    values = [progress[k] for k in PROGRESS_FIELDS]
                    emit(PROGRESS, bags.labelled_cdr(PROGRESS_FIELDS, values), t_ns)
                    self.emitted += 3
                    self.bus.publish('progress', t_ns, progress)
                    for c in core.crossings_s[self._crossings :]:
                        self.bus.publish('crossings', round(c * NS_PER_S), c)
                    self._crossings = len(core.crossings_s)
            except MotoraceError as exc:  # the node counts an estimator refusal, goes on
                self._error(getattr(exc, 'reason', type(exc).__name__))

    def _process_recorded(self, window: Any) -> None:
        for raw in window.raw.get(PROGRESS, []):
            fields = labelled(raw)
            if fields is None or not math.isfinite(fields.get('lap', math.nan)):
                self._error('bad_progress')
                continue
            t_ns = round(fields.get('stamp_s', raw.log_time_ns / NS_PER_S) * NS_PER_S)
            prev = self.bus.all('progress')
            if prev and fields['lap'] > prev[-1][1]['lap']:
                c = fields['stamp_s'] - fields['lap_time_s']
                if math.isfinite(c):
                    self.bus.publish('crossings', round(c * NS_PER_S), c)
            self.bus.publish('progress', t_ns, fields)
        raws = window.raw.get(COG, [])
        if raws:
            cog = cast(bags.ImuSeries, bags.decode_series(bags.IMU, raws)[0])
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
        t = np.array([r[0] for r in progress]) / NS_PER_S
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
        _, d, frac = record_columns(
            progress[:: max(len(progress) // 200, 1)], 'distance_m', 'lap_fraction'
        )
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
        t = np.array([r[0] for r in roll]) / NS_PER_S
        r = np.degrees([v[0] for _, v in roll])
        s = np.degrees([v[1] for _, v in roll])
        lines = [(t, r, 'roll estimate (right down +)', (r - 2 * s, r + 2 * s))]
        plot(
            directory / 'roll.png',
            'Lean angle estimate ± 2σ',
            'log time [s]',
            [('roll [°]', lines)],
        )
        return ['roll.png']
