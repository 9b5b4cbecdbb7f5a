"""``virtual_bike``: the simulated bike, ridden live, emitting the input topics and ``/clock``.

Rides :class:`motorace.synth.live.LiveRide` (lap simulation with battery, thermal and
winding state, rider variation, hidden effects) at ``rate`` × real time: every wall tick it
advances sim time, publishes ``/clock`` and the sensor messages stamped up to it
(``/imu/data_raw``, ``/gps/fix``, ``/gps/vel``, ``/battery/measured``, ``/motor/state``,
``/motor/temperature``; serialised CDR, sensor QoS), so the node suite runs on sim time
(``use_sim_time:=true``) exactly as on a logged race.

Limits: with ``obey:=limit`` (default) it obeys ``/strategy/torque_limit`` (std_msgs/Float64,
reliable + transient-local) from the next course point on. With ``obey:=plan`` it applies
the plan by its own position, as a motor controller loaded with it would, immune to the
pipeline's latency (at 20× real time, 20× as long in sim time): the per-straight torque
limits of ``/strategy/torque_limits``, or, with ``plan_file`` (the planner's own, rewritten
after every plan), the whole limits file with speed limits and the power cap, which the
topics do not carry.

Pacing (``lockstep_lag_s`` > 0, what ``motorace rehearse`` uses): sim time advances at most
``max_step_s`` per tick, and not at all while the pipeline is behind — while the newest
``/lap/progress`` stamp trails the newest ``/gps/fix`` sent, the newest ``/battery/state``
stamp the newest ``/battery/measured``, the newest ``/imu/cog`` the newest
``/imu/data_raw`` (its stamp is half a derivative window back), or, once the planner has
sent one, the newest ``/strategy/stamp`` (the progress the planner has acted on, its re-plan
published) the newest ``/gps/fix``, by more than ``lockstep_lag_s`` of sim time (before
a stream's first output: ``lockstep_grace_s`` after its first input). So ``rate`` is an upper
bound, the pipeline never falls behind the bike and a re-plan takes no sim time whatever
the machine's load (as in the in-process loop); a pipeline that does not answer for
``lockstep_timeout_s`` wall seconds (a node restarting) is ridden past (counted,
``lockstep_timeouts``). ``lockstep_lag_s:=0`` rides on the wall clock alone.

At the race distance it logs the laps, writes ``summary_path`` (per-lap time, energy, peak
temperatures) and ``truth_path`` (true states at 10 Hz), and exits when ``exit_at_end``.

Parameters: ``vehicle``, ``track``, ``laps``, ``rate``, ``seed``, ``effects``
(``['NAME=VALUE', ...]``), ``sensors_file``, ``imu_rate_hz`` and ``battery_rate_hz`` (lower
rates for fast rehearsals: the Python nodes take about 1000 messages per wall second),
``initial_soc``, ``initial_cell_temp_c``, ``obey``, ``plan_file``, ``start_delay_s``,
``wait_for_plan_s`` (hold at the start line until the planner's first
``/strategy/torque_limits``), ``tick_hz``, ``lockstep_lag_s``, ``lockstep_grace_s``,
``lockstep_timeout_s``, ``max_step_s``, ``summary_path``, ``truth_path``, ``exit_at_end``,
and the race-day conditions (``conditions_file``, ``air_temp_c``, ``pressure_pa``,
``altitude_m``, ``wind_mps``, ``wind_from_deg``; NaN = not given).

Robustness: a torque limit or plan outside the vehicle's gates (NaN, negative, above twice
the motor's peak torque, an empty or out-of-course segment; ``inf`` is no limit) is ignored
and counted (WARN on ``/diagnostics``); an exception in a callback or timer is logged and
counted (ERROR), never stops the ride.
"""

from __future__ import annotations

import bisect
import dataclasses
import json
import math
import os
import struct
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import BatteryState, Imu
from std_msgs.msg import Float64, Float64MultiArray

from motorace.errors import ConfigError, DataError, MotoraceError
from motorace.estimation.gates import InputGates
from motorace.nodes._msgs import labelled_in, stamp_ns, straights_in, time_msg
from motorace.nodes._runtime import declare, declare_conditions, guarded, spin_node
from motorace.nodes.qos import publisher, subscription
from motorace.strategy.limits import read_limits
from motorace.topics import (
    BATTERY_MEASURED,
    BATTERY_STATE,
    CLOCK,
    DIAGNOSTICS,
    GPS_FIX,
    IMU_COG,
    IMU_RAW,
    LAP_PROGRESS,
    PLAN_STAMP,
    SYNTH,
    TORQUE_LIMIT,
    TORQUE_LIMITS,
)
from motorace.units import NS_PER_S

__all__ = ['VirtualBike', 'create_node', 'main']


def _stamp(t_s: float) -> Time:
    return time_msg(round(t_s * NS_PER_S))


class VirtualBike(Node):
    """Publishes the sensor topics of a live simulated race and obeys the torque limit."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('virtual_bike', **kwargs)
        from motorace.io.params import load_vehicle
        from motorace.io.tracks import load_track
        from motorace.model.effects import RealBike, apply_effects, parse_effects
        from motorace.model.sensors import load_sensors
        from motorace.synth.live import LiveRide
        from motorace.synth.sensors import SensorNoise
        from motorace.synth.session import RideSpec

        vehicle = declare(self, 'vehicle', 'tt2018', 'vehicle name or YAML path')
        track = declare(self, 'track', 'isle_of_man_tt', 'track name or file')
        laps = declare(self, 'laps', 1, 'race distance in laps')
        self._rate = declare(self, 'rate', 1.0, 'sim time as a multiple of real time')
        seed = declare(self, 'seed', 0, 'seed of rider variation and sensor noise')
        effects = declare(self, 'effects', [''], "hidden effects ['NAME=VALUE', ...]")
        sensors = declare(self, 'sensors_file', '', 'SensorParams YAML (empty: defaults)')
        imu_hz = declare(self, 'imu_rate_hz', 0.0, 'IMU rate override [Hz] (0: sensors_file)')
        bms_hz = declare(self, 'battery_rate_hz', 50.0, 'BMS and motor controller rate [Hz]')
        soc = declare(self, 'initial_soc', 1.0, 'SOC at the start')
        temp = declare(self, 'initial_cell_temp_c', 25.0, 'cell temperature at the start [°C]')
        self._delay_s = declare(self, 'start_delay_s', 1.0, 'wall seconds before riding off')
        self._wait_plan_s = declare(
            self, 'wait_for_plan_s', 0.0, "wait up to this long for the planner's first plan"
        )
        tick_hz = declare(self, 'tick_hz', 50.0, 'wall-clock publishing ticks per second')
        self._pacing = _Pacing(
            lag_s=declare(self, 'lockstep_lag_s', 0.0, 'hold sim time while the pipeline '
                          'trails the inputs by more [s] (0: wall clock only)'),
            grace_s=declare(self, 'lockstep_grace_s', 3.0, 'sim time to the first output [s]'),
            timeout_s=declare(self, 'lockstep_timeout_s', 5.0, 'wall s to ride past a hold'),
        )  # fmt: skip
        self._max_step_s = declare(self, 'max_step_s', 0.0, 'sim time per tick at most (0: any)')
        self._summary = declare(self, 'summary_path', '', 'write the lap summary JSON here')
        self._truth = declare(self, 'truth_path', '', 'write the true states JSON here')
        self._exit = declare(self, 'exit_at_end', True, 'shut down at the race distance')
        self._obey = declare(
            self, 'obey', 'limit', "'limit': /strategy/torque_limit; 'plan': per straight"
        )
        if self._obey not in ('limit', 'plan'):
            raise ConfigError('virtual_bike', 'obey', f"{self._obey!r}: 'limit' or 'plan'")
        self._plan_file = declare(
            self,
            'plan_file',
            '',
            "obey:=plan: the planner's limits file (speed limits, power cap)",
        )
        self._plan_mtime = 0.0
        if not self._rate > 0.0:
            raise ConfigError('virtual_bike', 'rate', f'must be > 0, got {self._rate}')
        if not tick_hz > 0.0:
            raise ConfigError('virtual_bike', 'tick_hz', f'must be > 0, got {tick_hz}')
        if laps < 1:
            raise ConfigError('virtual_bike', 'laps', f'must be >= 1, got {laps}')
        params = load_sensors(sensors or None) or RealBike.nominal_sensors()
        if imu_hz > 0.0:
            imu = dataclasses.replace(params.imu, rate_hz=float(imu_hz))
            params = dataclasses.replace(params, imu=imu)
        base = load_vehicle(vehicle)
        self._gates = InputGates.from_vehicle(base)
        bike = apply_effects(base, parse_effects(e for e in effects if e), sensors=params)
        start = bike.pack().initial_state(soc=soc, t_cell_c=temp)
        conditions = declare_conditions(self)
        self.ride = LiveRide(
            bike,
            load_track(track),
            RideSpec(laps=laps, seed=seed, initial_state=start, conditions=conditions),
            noise=SensorNoise(battery_rate_hz=bms_hz, motor_rate_hz=bms_hz),
        )
        self._pubs = {topic.path: publisher(self, topic) for topic in SYNTH}
        self._clock_pub = publisher(self, CLOCK)
        self._diag = publisher(self, DIAGNOSTICS)
        self.limits_received = 0
        self.plans_received = 0
        self.infeasible_plans = 0  # plan files adopted although the planner marked them so
        self.published = 0
        self.rejected: Counter[str] = Counter()  # per input topic
        self.failures: Counter[str] = Counter()  # exceptions per callback
        self._at_report = (0, 0)
        self.last_problem = ''
        subscription(self, TORQUE_LIMIT, self._guard('limit', self._on_limit))
        subscription(self, TORQUE_LIMITS, self._guard('plan', self._on_plan))
        # the pipeline's outputs: the lag as the bike sees it, and the lock-step
        subscription(self, LAP_PROGRESS, self._guard('progress', self._on_progress))
        subscription(self, BATTERY_STATE, self._guard('battery', self._on_battery))
        subscription(self, IMU_COG, self._guard('cog', self._on_cog))
        subscription(self, PLAN_STAMP, self._guard('planned', self._on_planned))
        self._last_tick: float | None = None
        self._wall0: float | None = None
        self._created = time.monotonic()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        tick = guarded(self, 'tick', self._tick, self._bug('tick'), fatal=(MotoraceError,))
        self.create_timer(1.0 / tick_hz, tick, clock=self._steady)
        self.create_timer(1.0, self._guard('report', self._report), clock=self._steady)
        self._clock_pub.publish(ClockMsg(clock=_stamp(0.0)))

    def _bug(self, name: str) -> Callable[[str], None]:
        def bug(detail: str) -> None:
            self.failures[name] += 1
            self.last_problem = f'{name}: {detail}'

        return bug

    def _guard(self, name: str, callback: Callable[..., None]) -> Callable[..., None]:
        """``callback`` counting rejected input and exceptions instead of raising."""

        def counted(*args: Any) -> None:
            try:
                callback(*args)
            except MotoraceError as exc:  # a bad plan or limit: ignored, counted (WARN)
                self.rejected[name] += 1
                self.last_problem = f'{name} ignored: {exc}'

        return guarded(self, name, counted, self._bug(name))

    def _on_plan(self, msg: Float64MultiArray) -> None:
        self.plans_received += 1
        if self._obey != 'plan' or self._plan_file:
            return
        self.ride.set_torque_plan(self._gates.straights(straights_in(msg)))

    def _on_progress(self, msg: Float64MultiArray) -> None:
        self._pacing.got(LAP_PROGRESS.path, labelled_in(msg).get('stamp_s', math.nan))

    def _on_battery(self, msg: BatteryState) -> None:
        self._pacing.got(BATTERY_STATE.path, stamp_ns(msg.header.stamp) / NS_PER_S)

    def _on_cog(self, msg: Imu) -> None:
        self._pacing.got(IMU_COG.path, stamp_ns(msg.header.stamp) / NS_PER_S)

    def _on_planned(self, msg: Float64) -> None:
        self._pacing.got(PLAN_STAMP.path, float(msg.data))

    def _on_limit(self, msg: Float64) -> None:
        self.limits_received += 1
        limit = float(msg.data)
        if limit != math.inf:  # inf: no limit
            limit = self._gates.torque_limit_nm.check(limit)
        if self._obey == 'limit' and self.ride.set_torque_limit(limit):
            self.get_logger().debug(f'torque limit {limit:.1f} N·m at t = {self.ride.t_s:.1f}')

    def _load_plan_file(self) -> None:
        """obey:=plan with a plan file: adopt it whenever the planner rewrites it."""
        try:
            mtime = os.stat(self._plan_file).st_mtime
        except OSError:
            return
        if mtime == self._plan_mtime:
            return
        try:
            limits = read_limits(self._plan_file)
        except MotoraceError as exc:  # caught mid-write: try again on the next tick
            self.get_logger().debug(f'plan file not readable yet: {exc}')
            return
        self._plan_mtime = mtime
        if not limits.feasible:  # still the planner's best deployment: ride it, say so
            why = '; '.join(limits.violations) or 'no reason given'
            self.get_logger().warning(f'{self._plan_file}: infeasible plan adopted ({why})')
            self.infeasible_plans += 1
        self.ride.set_limits(limits)

    def _tick(self) -> None:
        now = time.monotonic()
        if self.ride.finished:
            return
        if self._obey == 'plan' and self._plan_file:
            self._load_plan_file()
        if self._wall0 is None:
            waiting = self.plans_received == 0 and now - self._created < self._wait_plan_s
            if now - self._created < self._delay_s or waiting:
                self._clock_pub.publish(ClockMsg(clock=_stamp(0.0)))
                return
            self._wall0 = self._last_tick = now
        step = (now - (self._last_tick or now)) * self._rate
        self._last_tick = now
        if self._max_step_s > 0.0:
            step = min(step, self._max_step_s)
        if self._pacing.holding(now):  # the pipeline is behind: sim time waits for it
            self._clock_pub.publish(ClockMsg(clock=_stamp(self.ride.t_s)))
            return
        self._pacing.sample(self.ride.t_s)
        msgs = self.ride.advance(self.ride.t_s + step)
        self._clock_pub.publish(ClockMsg(clock=_stamp(self.ride.t_s)))
        self._pacing.advanced(self.ride.t_s)
        for m in msgs:
            self._pubs[m.topic].publish(m.data)
            self._pacing.sent(m.topic, _header_s(m.data))
        self.published += len(msgs)
        if self.ride.finished:  # advance() may have finished the ride
            self._pacing.sample(self.ride.t_s)  # type: ignore[unreachable]  # what the pipeline still owes at the flag
            self._finish()

    def _status(self) -> DiagnosticStatus:
        r = self.ride
        values = {
            'sim_time_s': f'{r.t_s:.2f}',
            'torque_limit_nm': f'{r.torque_limit_nm:.1f}',
            'limits_received': str(self.limits_received),
            'plans_received': str(self.plans_received),
            'replans': str(r.replans),
            'messages_published': str(self.published),
            'finished': str(r.finished).lower(),
            'lockstep_holds': str(self._pacing.holds),
            'lockstep_timeouts': str(self._pacing.timeouts),
            **{f'rejected.{k}': str(n) for k, n in sorted(self.rejected.items())},
            **{f'exceptions.{k}': str(n) for k, n in sorted(self.failures.items())},
        }
        counts = (self.rejected.total(), self.failures.total())
        new = (counts[0] - self._at_report[0], counts[1] - self._at_report[1])
        self._at_report = counts
        level, message = DiagnosticStatus.OK, 'race finished' if r.finished else 'riding'
        if new[1]:
            level, message = DiagnosticStatus.ERROR, f'{new[1]} callback(s) failed: '
        elif new[0]:
            level, message = DiagnosticStatus.WARN, f'{new[0]} input(s) rejected: '
        if new[0] or new[1]:
            message += self.last_problem
        return DiagnosticStatus(
            level=level,
            name='virtual_bike',
            message=message,
            hardware_id='motorace',
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )

    def _report(self) -> None:
        msg = DiagnosticArray(status=[self._status()])
        msg.header.stamp = _stamp(self.ride.t_s)
        self._diag.publish(msg)

    def _finish(self) -> None:
        from motorace.synth.session import truth_columns

        laps = self.ride.lap_table()
        for row in laps:
            self.get_logger().info(
                f'lap {row["lap"]}: {row["lap_time_s"]:.2f} s, {row["energy_kwh"]:.3f} kWh, '
                f'peak cell {row["peak_cell_temp_c"]:.1f} °C'
            )
        summary = {
            'laps': laps,
            'race_time_s': round(self.ride.t_s, 3),
            'replans': self.ride.replans,
            'limits_received': self.limits_received,
            'infeasible_plans': self.infeasible_plans,
            'effects': dict(self.ride.bike.effects),
            'lockstep': self._pacing.summary(),
        }
        outputs = [(self._summary, summary)]
        if self._truth:
            truth = self.ride.truth()
            columns = truth_columns(truth) if truth is not None else {}
            outputs.append((self._truth, {**summary, 'truth': columns}))
        for path, data in outputs:
            if path:
                try:
                    Path(path).write_text(json.dumps(data), encoding='utf-8')
                except OSError as exc:
                    raise DataError(f'{path}: cannot write: {exc.strerror or exc}') from exc
        self._report()
        if self._exit:  # after a moment, so the last messages leave the process
            self.create_timer(0.5, self.context.try_shutdown, clock=self._steady)


_FIX, _BMS, _IMU = GPS_FIX.path, BATTERY_MEASURED.path, IMU_RAW.path
_HEADER = struct.Struct('<iI')  # builtin_interfaces/Time right after the CDR header
_WATCHED = {
    LAP_PROGRESS.path: _FIX,
    BATTERY_STATE.path: _BMS,
    IMU_COG.path: _IMU,
    PLAN_STAMP.path: _FIX,
}
"""Pipeline output the bike watches -> the input stream whose stamps it carries."""
_INPUTS = frozenset(_WATCHED.values())
_ONCE_HEARD = frozenset({PLAN_STAMP.path})
"""Outputs watched from their first message on: the planner's (a rehearsal may have none)."""


def _header_s(cdr: bytes) -> float:
    """Header stamp [s] of a serialised stamped message (what its outputs carry)."""
    sec, nanosec = _HEADER.unpack_from(cdr, 4)
    return sec + nanosec / NS_PER_S


class _Pacing:
    """Lock-step back-pressure and the pipeline lag as the bike sees it (module docstring).

    The lag is sampled at every tick that advances sim time (before it does) and at the
    finish: how long, in sim time, the oldest input the pipeline has not answered yet has
    been out (since the end of the tick that published it; 0 when every input sent is
    answered) — how stale the state the loop acts on is, whatever the recorder's own delays,
    counting the outputs that never come and not the gaps of the input itself (a GPS
    dropout).
    """

    def __init__(self, *, lag_s: float, grace_s: float, timeout_s: float) -> None:
        self.lag_s, self.grace_s, self.timeout_s = lag_s, grace_s, timeout_s
        self.first: dict[str, float] = {}  # per input stream: first and last sim time sent
        self.last: dict[str, float] = {}
        self.stamps: dict[str, list[float]] = {}  # every input sent, in order
        self.output: dict[str, float] = {}  # newest input stamp answered per output topic
        self.ticks: list[float] = []  # sim time at the end of each tick that advanced
        self.lags: dict[str, list[float]] = {k: [] for k in _WATCHED if k not in _ONCE_HEARD}
        self.held_since: float | None = None
        self.holds = 0
        self.timeouts = 0
        self.held_wall_s = 0.0

    def advanced(self, t_s: float) -> None:
        """A tick advanced sim time to ``t_s`` (its messages go out now)."""
        self.ticks.append(t_s)

    def sent(self, topic: str, t_s: float) -> None:
        """An input message of ``topic`` went out, stamped ``t_s`` (its header stamp)."""
        if topic in _INPUTS:
            self.first.setdefault(topic, t_s)
            self.last[topic] = t_s
            self.stamps.setdefault(topic, []).append(t_s)

    def got(self, output: str, stamp_s: float) -> None:
        """An ``output`` message carrying its input's stamp ``stamp_s`` arrived."""
        if math.isfinite(stamp_s) and output in _WATCHED:
            self.output[output] = max(stamp_s, self.output.get(output, -math.inf))
            self.lags.setdefault(output, [])

    def _watched(self) -> list[tuple[str, str]]:
        """``(output, input stream)`` pairs watched now (:data:`_ONCE_HEARD` once heard)."""
        return [
            (out, stream)
            for out, stream in _WATCHED.items()
            if stream in self.last and (out not in _ONCE_HEARD or out in self.output)
        ]

    def _out_at(self, stamp_s: float) -> float:
        """Sim time an input stamped ``stamp_s`` went out: the end of the tick that sent it."""
        k = bisect.bisect_right(self.ticks, stamp_s)
        return self.ticks[k] if k < len(self.ticks) else stamp_s

    def sample(self, now_s: float) -> None:
        """The lag of each input stream at sim time ``now_s`` (class docstring)."""
        for out, stream in self._watched():
            sent = self.stamps[stream]
            k = bisect.bisect_right(sent, self.output.get(out, -math.inf))
            lag = now_s - self._out_at(sent[k]) if k < len(sent) else 0.0
            self.lags[out].append(max(lag, 0.0))

    def behind(self) -> bool:
        """Whether some output trails its newest input by more than ``lag_s``."""
        for out, stream in self._watched():
            done = self.output.get(out, self.first[stream] + self.grace_s)
            if self.last[stream] - done > self.lag_s:
                return True
        return False

    def holding(self, now: float) -> bool:
        """Hold sim time now? False when off, caught up, or held past the timeout."""
        if self.lag_s <= 0.0 or not self.behind():
            if self.held_since is not None:
                self.held_wall_s += now - self.held_since
            self.held_since = None
            return False
        if self.held_since is None:
            self.held_since = now
            self.holds += 1
        if now - self.held_since > self.timeout_s:  # a silent pipeline: ride past it
            self.timeouts += 1
            self.held_wall_s += now - self.held_since
            self.held_since = None
            self.output = {out: self.last[stream] for out, stream in self._watched()}
            return False
        return True

    def summary(self) -> dict[str, Any]:
        """Holds, timeouts, wall seconds held; per output topic the lag p50/p99/max [s]."""
        lag = {}
        for topic, values in self.lags.items():
            a = np.asarray(values)
            lag[topic] = {
                'count': int(a.size),
                **{
                    name: round(float(np.percentile(a, q)), 4) if a.size else None
                    for name, q in (('p50_s', 50), ('p99_s', 99), ('max_s', 100))
                },
            }
        return {
            'lag_s': self.lag_s,
            'holds': self.holds,
            'timeouts': self.timeouts,
            'held_wall_s': round(self.held_wall_s, 3),
            'lag': lag,
        }


def create_node() -> Node:
    """The node, for ``main`` and for ``motorace run --single-process``."""
    return VirtualBike()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run motorace virtual_bike``."""
    return spin_node(create_node, args)
