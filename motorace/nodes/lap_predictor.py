"""``lap_predictor``: lap time, energy and peak temperature of the lap in progress.

Subscribes (STATE QoS): ``/lap/progress`` (telemetry: distance, speed, lap time so far),
``/battery/state`` (estimator: SOC in ``percentage``, cell temperature); (PLAN QoS)
``/strategy/torque_limits`` (the active plan).

At ``rate_hz`` (wall clock) it calls :class:`motorace.estimation.lap_predictor.LapPredictor`:
the rest of the lap simulated from the current distance, speed, SOC and cell temperature
under the active plan's torque limits, compared with the whole planned lap (simulated once
per plan, from ``initial_soc`` / ``initial_cell_temp_c`` at the line). The plan's speed
limits are not on the contract topic, so only its torque limits apply; ``power_limit_w``
should be the planner's global cap.

Publishes ``/lap/prediction`` ``std_msgs/Float64MultiArray`` (STATE QoS), labelled (one
layout dimension, comma-separated field names with units), in this order: ``lap_time_s``
(predicted finish time of the lap), ``delta_to_plan_s``, ``energy_kwh`` (of the whole lap:
used so far + rest), ``delta_energy_kwh``, ``end_soc``, ``peak_temp_c`` (hottest cell of
the lap), ``delta_peak_temp_c``, ``plan_lap_time_s``, ``plan_elapsed_s`` (planned time to
here), ``elapsed_s``, ``distance_m`` and ``stamp_s`` (of the ``/lap/progress`` used).
Before the first lap-line crossing the elapsed time is the plan's time to here.

Robustness: ``/lap/progress``, ``/battery/state`` and plan values outside the vehicle's
gates (:mod:`motorace.estimation.gates`) are rejected and counted (WARN); a prediction with
a non-finite field is not published (ERROR on ``/diagnostics``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from motorace.estimation.lap_predictor import LapPredictor as Predictor
from motorace.estimation.live import PREDICTION_FIELDS
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.battery import PackState
from motorace.model.lapsim import LapOptions, LapSimulator
from motorace.nodes._msgs import labelled_msg, straights_in
from motorace.nodes._runtime import (
    Health,
    NodeStatus,
    RaceInputs,
    declare,
    declare_conditions,
    declare_positive,
    spin_node,
)
from motorace.nodes.qos import publisher, subscription
from motorace.strategy.limits import power_capped
from motorace.topics import LAP_PREDICTION, TORQUE_LIMITS

__all__ = ['LapPredictor', 'create_node', 'main']

_PLAN = TORQUE_LIMITS.path


class LapPredictor(Node):
    """Rest-of-lap prediction from the live state, compared with the active plan."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('lap_predictor', **kwargs)
        vehicle = load_vehicle(declare(self, 'vehicle', 'tt2018', 'vehicle name or YAML path'))
        self.track = load_track(declare(self, 'track', 'isle_of_man_tt', 'track name or file'))
        power = declare(self, 'power_limit_w', 0.0, "planner's global power cap [W] (0: none)")
        soc0 = declare(self, 'initial_soc', 1.0, 'SOC at the line of the planned lap')
        temp0 = declare(self, 'initial_cell_temp_c', 25.0, 'cell temperature then [°C]')
        rate = declare_positive(self, 'rate_hz', 1.0, 'prediction rate (wall clock) [Hz]')
        diag = declare_positive(self, 'diagnostics_rate_hz', 1.0, 'heartbeat on /diagnostics')
        stale = declare_positive(self, 'stale_after_s', 3.0, 'input silence that is STALE [s]')
        bike = power_capped(vehicle, power if power > 0.0 else None)
        self.sim = LapSimulator(bike)
        self.plan_options = LapOptions(
            initial_soc=soc0, initial_cell_temp_c=temp0, conditions=declare_conditions(self)
        )
        self.no_limit_nm = float(max(bike.motor.demand_torque_nm))
        self.capacity_kwh = self.sim.pack.capacity_wh / 1e3
        self.predictor = self._predictor(None)
        self.has_plan = False
        self.lap_start: tuple[float, float, float] | None = None  # lap, SOC, peak temp
        self.last: dict[str, float] = {}
        self.compute_s = math.nan
        self.pub = publisher(self, LAP_PREDICTION)
        required = (RaceInputs.PROGRESS, RaceInputs.BATTERY)
        self.health = Health(self, required, self._status, rate_hz=diag, stale_after_s=stale)
        self.inputs = RaceInputs(self, self.health, self.predictor.gates)
        self.inputs.on_battery = self._track_lap
        subscription(self, TORQUE_LIMITS, self.health.guard(_PLAN, self.on_plan))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / rate, self.health.guard('prediction', self.predict), clock=steady)

    def _predictor(self, straights: Sequence[tuple[float, float, float]] | None) -> Predictor:
        torque = None
        if straights is not None:
            s = self.track.s_m
            torque = np.full(s.shape, self.no_limit_nm)
            for start, end, limit in straights:
                torque[(s >= start) & (s < end)] = min(limit, self.no_limit_nm)
        return Predictor(
            self.sim.vehicle,
            self.track,
            torque_limit_nm=torque,
            plan_options=self.plan_options,
            simulator=self.sim,
        )

    def on_plan(self, msg: Float64MultiArray) -> None:
        """A new plan: its per-point torque caps, its whole lap simulated once."""
        self.predictor = self._predictor(self.predictor.gates.straights(straights_in(msg)))
        self.has_plan = True

    def _track_lap(self) -> None:
        """SOC at the start of this lap and the hottest cell temperature since."""
        lap = self.inputs.progress.get('lap')
        soc, temp = self.inputs.soc, self.inputs.cell_temp_c
        if lap is None:
            return
        if self.lap_start is None or lap != self.lap_start[0]:
            self.lap_start = (lap, soc, temp)
        else:
            self.lap_start = (lap, self.lap_start[1], max(self.lap_start[2], temp))

    def predict(self) -> None:
        """Predict the rest of the lap and publish ``/lap/prediction``."""
        state = self.inputs.state()
        if state is None or self.lap_start is None:
            return
        progress = self.inputs.progress
        plan = self.predictor.plan
        elapsed = progress.get('lap_time_s', math.nan)
        if not math.isfinite(elapsed):  # before the first crossing: the plan's time to here
            elapsed = float(np.interp(state['distance_m'], plan.s_m, plan.t_s))
        t0 = time.perf_counter()
        p = self.predictor.predict(
            s_m=state['distance_m'],
            elapsed_s=elapsed,
            speed_mps=state['speed_mps'],
            pack_state=PackState(soc=state['soc'], t_cell_c=state['cell_temp_c']),
            energy_used_kwh=max(self.lap_start[1] - state['soc'], 0.0) * self.capacity_kwh,
            peak_cell_temp_c=self.lap_start[2],
        )
        self.compute_s = time.perf_counter() - t0
        self.last = dict(
            zip(
                PREDICTION_FIELDS,
                (
                    p.finish_time_s,
                    p.delta_time_s,
                    p.energy_kwh,
                    p.delta_energy_kwh,
                    p.final_soc,
                    p.peak_cell_temp_c,
                    p.delta_peak_temp_c,
                    p.plan_finish_time_s,
                    p.plan_elapsed_s,
                    p.elapsed_s,
                    p.s_m,
                    progress['stamp_s'],
                ),
                strict=True,
            )
        )
        self.health.publish(self.pub, LAP_PREDICTION.path, labelled_msg(self.last))

    def _status(self) -> NodeStatus:
        values: dict[str, object] = {
            'plan': 'received' if self.has_plan else 'none (unlimited lap)',
            'compute_s': self.compute_s,
            **{k: self.last[k] for k in ('lap_time_s', 'delta_to_plan_s') if k in self.last},
        }
        if not self.last:
            return 'WARN', 'waiting for /lap/progress and /battery/state', values
        return 'OK', f'lap {self.last["lap_time_s"]:.1f} s predicted', values


def create_node() -> Node:
    """The node, for ``main`` and for ``motorace run --single-process``."""
    return LapPredictor()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run motorace lap_predictor``."""
    return spin_node(create_node, args)
