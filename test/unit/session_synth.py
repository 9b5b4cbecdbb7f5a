"""A synthetic input session as serialised messages: the bike lapping a 1 km circle.

Test and benchmark data (``bench/`` imports it too): the input topics of the node suite at
their rates, seeded, in receive-time order.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from motorace.io.bags import (
    IMU,
    INPUT_TOPICS,
    RawMessage,
    battery_msg,
    imu_payloads,
    joint_state_msg,
    navsatfix_msg,
    twist_msg,
    typestore,
)
from motorace.topics import BATTERY_MEASURED, GPS_FIX, GPS_VEL, IMU_RAW, MOTOR_STATE

__all__ = ['synthetic_session']

_NS = 1_000_000_000


def synthetic_session(
    duration_s: float,
    *,
    imu_hz: float = 400.0,
    gps_hz: float = 10.0,
    battery_hz: float = 50.0,
    seed: int = 0,
) -> Iterator[RawMessage]:
    """Plausible input topics of a bike lapping a 1 km circle, for tests and benchmarks.

    Speed 30 +- 15 m/s (60 s period), lateral acceleration v^2/R, pack 120 V - sag,
    discharge current from v·a; ``/motor/state`` at the battery rate. Seeded noise.
    Messages come out in receive-time order (receive = stamp + 1 ms).
    """
    rng = np.random.default_rng(seed)
    radius = 1000 / (2 * math.pi)

    def times(hz: float) -> np.ndarray:
        return np.arange(0, round(duration_s * _NS), round(_NS / hz), dtype=np.int64)

    def speed(t: np.ndarray) -> np.ndarray:
        return 30 + 15 * np.sin(2 * np.pi * t / _NS / 60)

    t_imu = times(imu_hz)
    v = speed(t_imu)
    acc = np.column_stack(
        (
            np.gradient(v, t_imu / _NS) if len(v) > 1 else 0 * v,
            v**2 / radius,
            np.full(len(v), 9.81),
        )
    )
    gyro = np.column_stack((np.zeros(len(v)), np.zeros(len(v)), v / radius))
    acc += rng.normal(0, 0.2, acc.shape)
    gyro += rng.normal(0, 0.01, gyro.shape)
    streams: list[list[RawMessage]] = [
        [
            RawMessage(IMU_RAW.path, IMU, int(t) + 1_000_000, data)
            for t, data in zip(t_imu, imu_payloads(t_imu, gyro, acc, 'imu_link'), strict=True)
        ]
    ]
    store = typestore()

    def stream(topic: str, hz: float, build: Any) -> list[RawMessage]:
        return [
            RawMessage(
                topic,
                INPUT_TOPICS[topic],
                int(t) + 1_000_000,
                bytes(store.serialize_cdr(m := build(int(t)), m.__msgtype__)),
            )
            for t in times(hz)
        ]

    def heading(t: int) -> float:
        distance = 30 * t / _NS - 15 * 60 / (2 * math.pi) * (
            math.cos(2 * math.pi * t / _NS / 60) - 1
        )
        return distance / radius

    def fix(t: int) -> Any:
        h = heading(t)
        return navsatfix_msg(
            t,
            latitude_deg=54.0 + radius * math.sin(h) / 111_320,
            longitude_deg=-4.5 + radius * (1 - math.cos(h)) / 65_450,
            altitude_m=100.0,
        )

    def vel(t: int) -> Any:
        h, u = heading(t), float(speed(np.array([t]))[0])
        return twist_msg(t, linear_m_s=(u * math.sin(h), u * math.cos(h), 0.0))

    def battery(t: int) -> Any:
        u = float(speed(np.array([t]))[0])
        current = 0.15 * u**2 + rng.normal(0, 2)
        voltage = 120 - 0.01 * t / _NS - 0.05 * current
        return battery_msg(
            t,
            voltage_v=voltage,
            current_a=-current,
            temperature_c=25 + 0.01 * t / _NS,
            cell_voltage_v=np.full(29, voltage / 29),
        )

    def motor(t: int) -> Any:
        u = float(speed(np.array([t]))[0])
        return joint_state_msg(t, velocity=[u / 0.3 * 4], effort=[60 + rng.normal(0, 1)])

    streams.append(stream(GPS_FIX.path, gps_hz, fix))
    streams.append(stream(GPS_VEL.path, gps_hz, vel))
    streams.append(stream(BATTERY_MEASURED.path, battery_hz, battery))
    streams.append(stream(MOTOR_STATE.path, battery_hz, motor))
    return heapq.merge(*streams, key=lambda m: m.log_time_ns)
