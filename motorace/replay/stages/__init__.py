"""The built-in replay stages: the measured inputs and the lap stages, in their run order.

The stages of the measured inputs (:mod:`~motorace.replay.stages.measured`: input statistics,
speed from GPS, battery power and energy, motor) read the decoded input series. The lap
stages (telemetry, battery state, planner and lap prediction; their common parts in
:mod:`~motorace.replay.stages.lap`): each runs the estimator or planner the node runs (the
pure cores of :mod:`motorace.estimation.live` and :mod:`motorace.strategy.live`) over the
windows of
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

from collections.abc import Callable, Iterable

from motorace.errors import UsageError
from motorace.replay.stages.battery import BatteryStateStage
from motorace.replay.stages.lap import GAP_MIN_S, GAP_PERIODS, Bus, ReplaySetup
from motorace.replay.stages.laps import lap_table
from motorace.replay.stages.measured import (
    BatteryStage,
    GpsSpeedStage,
    InputStatsStage,
    MotorStage,
)
from motorace.replay.stages.plan import PlannerStage, PredictionStage
from motorace.replay.stages.telemetry import TelemetryStage
from motorace.replay.windows import Stage

__all__ = [
    'GAP_MIN_S',
    'GAP_PERIODS',
    'LAP_STAGES',
    'STAGES',
    'BatteryStage',
    'BatteryStateStage',
    'Bus',
    'GpsSpeedStage',
    'InputStatsStage',
    'MotorStage',
    'PlannerStage',
    'PredictionStage',
    'ReplaySetup',
    'TelemetryStage',
    'lap_table',
    'make_stages',
]


LAP_STAGES: dict[str, Callable[[ReplaySetup | None, Bus | None], Stage]] = {
    'telemetry': TelemetryStage,
    'battery_state': BatteryStateStage,
    'planner': PlannerStage,
    'prediction': PredictionStage,
}
"""The lap stages in their run order (each reads the records of the earlier ones)."""


STAGES: dict[str, Callable[..., Stage]] = {
    'inputs': InputStatsStage,
    'gps_speed': GpsSpeedStage,
    'battery': BatteryStage,
    'motor': MotorStage,
    **LAP_STAGES,
}
"""Built-in stages by name, in run order; the lap stages take ``(setup, bus)``."""


def make_stages(names: Iterable[str] | None = None, setup: ReplaySetup | None = None) -> list:
    """The named built-in stages (default all) in run order, lap stages on one setup and bus.

    Without a ``setup`` the lap stages only report derived topics the log already holds.
    """
    wanted = list(STAGES) if names is None else list(names)
    unknown = [n for n in wanted if n not in STAGES]
    if unknown:
        raise UsageError(f'unknown stage {unknown[0]!r} (available: {", ".join(STAGES)})')
    bus = Bus()
    return [
        STAGES[n](setup, bus) if n in LAP_STAGES else STAGES[n]() for n in STAGES if n in wanted
    ]
