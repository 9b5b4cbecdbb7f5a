"""Offline replay of a rosbag2 through pluggable analysis stages, faster than real time.

:func:`replay` reads a bag in receive-time order, cuts it into windows (default 1 s of
log time), decodes the input topics a stage asks for into typed series
(:mod:`motorace.io.bags`), and calls every stage on every window in time order. Stages
emit derived messages; the output bag gets the input messages copied unchanged plus the
derived ones. At the end each stage adds its section to ``summary.json`` and its PNGs to
the report (``index.html``).

A stage is any object with ``name``, ``topics`` (input topics it needs decoded),
``process(window, emit)``, ``summary() -> dict`` and ``figures(directory) -> list[str]``
(file names written); optional ``start(topics, bus)`` before the first window and
``finish(emit)`` after the last. The built-in stages: input statistics, speed from GPS,
battery power and energy, motor, and the lap stages (telemetry, battery state, planner,
lap prediction; :func:`make_stages` builds them on one vehicle/track setup and one record
bus). Damage (truncated/corrupt bag) and bad messages
(undecodable, NaN, header stamps going backwards, gaps) are counted, never fatal.

Speed (``--rate 0``): the input messages are copied into the output bag in bulk and
decoded straight from their CDR bytes (:mod:`motorace.io.bags`); on two or more cores the
telemetry stage (the lean and track-position filters, the costliest stage) runs in a
forked worker that reads the bag itself, in step with the main loop, and the report's
figures are drawn in parallel (``parallel=False``: everything in one process).

Modules: :mod:`~motorace.replay.windows` (the Stage protocol, windows, decoder),
:mod:`~motorace.replay.engine` (the run loop), :mod:`~motorace.replay.stages` (the built-in
stages), :mod:`~motorace.replay.worker` (the fork worker), :mod:`~motorace.replay.report`
(the HTML report) and :mod:`~motorace.replay.live` (the live replay through the nodes: the
one module that touches ROS, when called). The rest is a no-ROS layer.
"""

from __future__ import annotations

from motorace.replay.engine import ReplayOptions, replay
from motorace.replay.live import LIVE_TOPICS, replay_live
from motorace.replay.report import write_report
from motorace.replay.stages import (
    GAP_MIN_S,
    GAP_PERIODS,
    LAP_STAGES,
    STAGES,
    BatteryStage,
    BatteryStateStage,
    Bus,
    GpsSpeedStage,
    InputStatsStage,
    MotorStage,
    PlannerStage,
    PredictionStage,
    ReplaySetup,
    TelemetryStage,
    lap_table,
    make_stages,
)
from motorace.replay.windows import Emit, Stage, Window

__all__ = [
    'GAP_MIN_S',
    'GAP_PERIODS',
    'LAP_STAGES',
    'LIVE_TOPICS',
    'STAGES',
    'BatteryStage',
    'BatteryStateStage',
    'Bus',
    'Emit',
    'GpsSpeedStage',
    'InputStatsStage',
    'MotorStage',
    'PlannerStage',
    'PredictionStage',
    'ReplayOptions',
    'ReplaySetup',
    'Stage',
    'TelemetryStage',
    'Window',
    'lap_table',
    'make_stages',
    'replay',
    'replay_live',
    'write_report',
]
