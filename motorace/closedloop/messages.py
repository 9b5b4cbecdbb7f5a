"""The pipeline's derived topics as CDR, laid out as the nodes publish them (no ROS).

What the in-process loop records in its bag, so that the report reads it exactly as it
reads a DDS rehearsal's recording: ``/imu/cog`` (roll/pitch in ``orientation``, yaw variance
1e6), ``/vehicle/odom`` (``map`` → ``base_link``), ``/lap/progress`` and ``/lap/prediction``
(labelled ``Float64MultiArray``), ``/battery/state`` (SOC in ``percentage``, clipped to
[0, 1]), ``/strategy/torque_limits`` (``S<k>:<start_m>-<end_m>``) and
``/strategy/torque_limit``. The fixed layouts are :mod:`motorace.io.bags.derived`'s (shared
with the replay's stages); the plan's labels vary, so it is serialised by ``rosbags``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from motorace.estimation.live import ESTIMATE_FIELDS, PREDICTION_FIELDS, PROGRESS_FIELDS
from motorace.io import bags
from motorace.topics import (
    BATTERY_ESTIMATE,
    BATTERY_STATE,
    IMU_COG,
    LAP_PREDICTION,
    LAP_PROGRESS,
    TORQUE_LIMIT,
    TORQUE_LIMITS,
    VEHICLE_ODOM,
)
from motorace.units import NS_PER_S

__all__ = ['cog', 'estimate', 'limit', 'odometry', 'plan', 'prediction', 'progress', 'state']


def cog(c: Mapping[str, Any], log_time_ns: int) -> bags.RawMessage:
    """``/imu/cog`` of a :meth:`~motorace.estimation.live.TelemetryCore.imu` output."""
    return bags.serialized(IMU_COG.path, bags.cog_cdr(c), log_time_ns)


def odometry(o: Mapping[str, float], log_time_ns: int) -> bags.RawMessage:
    """``/vehicle/odom`` of a :meth:`~motorace.estimation.live.TelemetryCore.fix` output."""
    return bags.serialized(VEHICLE_ODOM.path, bags.odometry_cdr(o), log_time_ns)


def progress(fields: Mapping[str, float], log_time_ns: int) -> bags.RawMessage:
    """``/lap/progress`` (:data:`~motorace.estimation.live.PROGRESS_FIELDS`)."""
    data = bags.labelled_cdr(PROGRESS_FIELDS, [fields[k] for k in PROGRESS_FIELDS])
    return bags.serialized(LAP_PROGRESS.path, data, log_time_ns)


def prediction(fields: Mapping[str, float], log_time_ns: int) -> bags.RawMessage:
    """``/lap/prediction`` (:data:`~motorace.estimation.live.PREDICTION_FIELDS`)."""
    data = bags.labelled_cdr(PREDICTION_FIELDS, [fields[k] for k in PREDICTION_FIELDS])
    return bags.serialized(LAP_PREDICTION.path, data, log_time_ns)


def estimate(t_ns: int, est: Mapping[str, float], log_time_ns: int) -> bags.RawMessage:
    """``/battery/estimate`` (:data:`~motorace.estimation.live.ESTIMATE_FIELDS`, ``stamp_s``)."""
    values = [est[k] for k in ESTIMATE_FIELDS] + [t_ns / NS_PER_S]
    data = bags.labelled_cdr((*ESTIMATE_FIELDS, 'stamp_s'), values)
    return bags.serialized(BATTERY_ESTIMATE.path, data, log_time_ns)


def state(
    t_ns: int,
    measured: tuple[float, float],
    est: Mapping[str, float],
    capacity_ah: float,
    log_time_ns: int,
) -> bags.RawMessage:
    """``/battery/state``; ``measured`` = (voltage, current in the BatteryState sign)."""
    data = bags.state_cdr(t_ns, measured, est, capacity_ah)
    return bags.serialized(BATTERY_STATE.path, data, log_time_ns)


def plan(segments: Sequence[Any], log_time_ns: int) -> bags.RawMessage:
    """``/strategy/torque_limits``: one limit per plan segment, labelled by its range."""
    labels = [f'S{k}:{g.start_m:.1f}-{g.end_m:.1f}' for k, g in enumerate(segments, start=1)]
    msg = bags.labelled_array_msg(labels, [g.torque_limit_nm for g in segments])
    return bags.serialized(TORQUE_LIMITS.path, msg, log_time_ns)


def limit(torque_nm: float, log_time_ns: int) -> bags.RawMessage:
    """``/strategy/torque_limit``."""
    return bags.serialized(TORQUE_LIMIT.path, bags.float64_cdr(torque_nm), log_time_ns)
