"""``lap_predictor``: lap time, energy and peak temperature of the lap in progress.

Subscribes (STATE QoS): ``/lap/progress`` (telemetry: distance, speed, lap time so far),
``/battery/state`` (estimator: SOC in ``percentage``, cell temperature); (PLAN QoS)
``/strategy/torque_limits`` (the active plan).

At ``rate_hz`` (wall clock), when a progress or battery state or a plan has arrived since the
last prediction (a held rehearsal, a stopped bag: the same state and plan give the same
prediction, so it is not computed again), it calls
:class:`motorace.estimation.lap_predictor.LapPredictor`: the rest of the lap simulated
from the current distance, speed, SOC and cell temperature under the active plan's torque
limits, compared with the whole planned lap (simulated once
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

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from motorace.estimation.live import PredictorCore
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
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
        track = load_track(declare(self, 'track', 'isle_of_man_tt', 'track name or file'))
        power = declare(self, 'power_limit_w', 0.0, "planner's global power cap [W] (0: none)")
        soc0 = declare(self, 'initial_soc', 1.0, 'SOC at the line of the planned lap')
        temp0 = declare(self, 'initial_cell_temp_c', 25.0, 'cell temperature then [°C]')
        rate = declare_positive(self, 'rate_hz', 1.0, 'prediction rate (wall clock) [Hz]')
        diag = declare_positive(self, 'diagnostics_rate_hz', 1.0, 'heartbeat on /diagnostics')
        stale = declare_positive(self, 'stale_after_s', 3.0, 'input silence that is STALE [s]')
        self.core = PredictorCore(
            power_capped(vehicle, power if power > 0.0 else None),
            track,
            initial_soc=soc0,
            initial_cell_temp_c=temp0,
            conditions=declare_conditions(self),
        )
        self.last: dict[str, float] = {}
        self.plans = 0
        self._predicted: tuple[object, ...] = ()  # the plan and state of the last prediction
        self.compute_s = math.nan
        self.pub = publisher(self, LAP_PREDICTION)
        required = (RaceInputs.PROGRESS, RaceInputs.BATTERY)
        self.health = Health(self, required, self._status, rate_hz=diag, stale_after_s=stale)
        self.inputs = RaceInputs(self, self.health, self.core.gates)
        self.inputs.on_battery = self._track_lap
        subscription(self, TORQUE_LIMITS, self.health.guard(_PLAN, self.on_plan))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / rate, self.health.guard('prediction', self.predict), clock=steady)

    def on_plan(self, msg: Float64MultiArray) -> None:
        """A new plan: its per-point torque caps, its whole lap simulated once."""
        self.core.set_plan(self.core.gates.straights(straights_in(msg)))
        self.plans += 1

    def _track_lap(self) -> None:
        """SOC at the start of this lap and the hottest cell temperature since."""
        lap = self.inputs.progress.get('lap')
        self.core.battery(lap, self.inputs.soc, self.inputs.cell_temp_c)

    def predict(self) -> None:
        """Predict the rest of the lap and publish ``/lap/prediction``."""
        state = self.inputs.state()
        if state is None:
            return
        key = (self.plans, self.inputs.progress['stamp_s'], state['soc'], state['cell_temp_c'])
        if key == self._predicted:
            return
        self._predicted = key
        t0 = time.perf_counter()
        fields = self.core.predict(self.inputs.progress, state['soc'], state['cell_temp_c'])
        self.compute_s = time.perf_counter() - t0
        if fields is None:
            return
        self.last = fields
        self.health.publish(self.pub, LAP_PREDICTION.path, labelled_msg(self.last))

    def _status(self) -> NodeStatus:
        values: dict[str, object] = {
            'plan': 'received' if self.core.has_plan else 'none (unlimited lap)',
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
