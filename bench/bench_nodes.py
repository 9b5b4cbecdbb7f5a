"""Node suite: telemetry cost per IMU message, loss on loopback, planner re-plan latency.

- Telemetry in this process: the subscription callbacks (decode checks, IMU-to-CoG, roll EKF,
  map matching, message build and publish) fed 400 Hz IMU + 10 Hz GPS + 50 Hz motor of
  ``synthetic_session`` (test/unit/session_synth.py) on its 1 km circle (written as a track CSV).
- The same session replayed in real time by a ``bag_player`` process to a ``telemetry``
  process over loopback DDS: IMU messages used by telemetry / IMU messages played.
- Planner in this process on the TT course (energy strategy, 22.5 kWh): start-up plan time,
  then SOC 3 % below the plan at 1 km and at 30 km: time from that input to the new limits
  published (at 1 km nearly the whole lap is re-planned: the worst case).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench import Figure

BIN = Path(sys.executable).parent
IMU_HZ, GPS_HZ, SESSION_S = 400.0, 10.0, 20.0


def _circle_track(path: Path) -> None:
    """The course of ``synthetic_session`` (1 km circle) as a lat/lon CSV."""
    radius = 1000 / (2 * math.pi)
    h = np.linspace(0.0, 2 * math.pi, 400, endpoint=False)
    lat = 54.0 + radius * np.sin(h) / 111_320
    lon = -4.5 + radius * (1 - np.cos(h)) / 65_450
    rows = '\n'.join(f'{a:.8f},{b:.8f}' for a, b in zip(lat, lon, strict=True))
    path.write_text('lat,lon\n' + rows + '\n')


def _telemetry_in_process(track: Path) -> tuple[float, float, float]:
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message
    from session_synth import synthetic_session

    from motorace.nodes.qos import message_class
    from motorace.nodes.telemetry import Telemetry

    context = Context()
    rclpy.init(context=context)
    node = Telemetry(context=context, parameter_overrides=[Parameter('track', value=str(track))])
    callbacks = {
        t: node.health.guard(t, cb)
        for t, cb in (
            ('/imu/data_raw', node.on_imu),
            ('/gps/fix', node.on_fix),
            ('/gps/vel', node.on_vel),
            ('/motor/state', node.on_motor),
        )
    }
    msgs = [
        (raw.topic, deserialize_message(raw.data, message_class(raw.msgtype)))
        for raw in synthetic_session(SESSION_S, imu_hz=IMU_HZ, gps_hz=GPS_HZ)
        if raw.topic in callbacks
    ]
    cost: dict[str, list[float]] = {t: [] for t in callbacks}
    for topic, msg in msgs:
        t0 = time.perf_counter()
        callbacks[topic](msg)
        cost[topic].append(time.perf_counter() - t0)
    rejected = node.health.rejected_total()
    node.destroy_node()
    rclpy.shutdown(context=context)
    if rejected:
        raise RuntimeError(f'telemetry rejected {rejected} messages: {node.health.counts}')
    imu = np.array(cost['/imu/data_raw'])
    return float(imu.mean()), float(np.percentile(imu, 99)), float(np.mean(cost['/gps/fix']))


def _loopback(track: Path, tmp: Path) -> float:
    """Fraction of the IMU messages played in real time that telemetry used."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from session_synth import synthetic_session

    from motorace.io.bags import BagWriter
    from motorace.nodes.qos import STATE

    bag = tmp / 'session.mcap'
    played = 0
    with BagWriter(bag) as writer:
        for raw in synthetic_session(10.0, imu_hz=IMU_HZ, gps_hz=GPS_HZ):
            writer.write_raw(raw)
            played += raw.topic == '/imu/data_raw'
    env = {**os.environ, 'ROS_DOMAIN_ID': str(150 + os.getpid() % 60)}
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.update(env)
    tel = subprocess.Popen(
        [str(BIN / 'telemetry'), '--ros-args', '-p', f'track:={track}', '-p',
         'diagnostics_rate_hz:=5.0'],
        env=env, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    context = Context()
    rclpy.init(context=context)
    node = Node('bench_watch', context=context)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    used = []

    def on_diag(msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name == 'telemetry':
                values = {kv.key: kv.value for kv in s.values}
                used.append(int(values.get('/imu/data_raw.used', 0)))

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, STATE)
    player = subprocess.Popen(
        [str(BIN / 'bag_player'), '--ros-args', '-p', f'bag_path:={bag}', '-p',
         'wait_for_subscribers_s:=20.0'],
        env=env, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    end = time.monotonic() + 40.0
    while player.poll() is None and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    settle = time.monotonic() + 1.0
    while time.monotonic() < settle:
        ex.spin_once(timeout_sec=0.05)
    tel.terminate()
    tel.wait(timeout=10)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=context)
    return (max(used) if used else 0) / played


def _planner(distances_m: tuple[float, ...]) -> tuple[float, list[float]]:
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from motorace.nodes._msgs import labelled_msg
    from motorace.nodes.deployment_planner import DeploymentPlanner
    from motorace.strategy.live import plan_drift

    context = Context()
    rclpy.init(context=context)
    params = {'track': 'isle_of_man_tt', 'energy_kwh': 22.5, 'min_replan_interval_s': 0.0}
    t0 = time.monotonic()
    node = DeploymentPlanner(
        context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
    )
    while node.plan is None and time.monotonic() - t0 < 120:
        time.sleep(0.05)
    plan_s = time.monotonic() - t0
    latencies = []
    for k, d in enumerate(distances_m, start=1):
        node.plan = node.base
        soc, temp = plan_drift(node.plan, d, 0.0, 0.0)
        node.inputs.soc, node.inputs.cell_temp_c = -soc - 0.03, -temp
        fields = {'lap': 0.0, 'distance_m': d, 'speed_mps': 60.0, 'stamp_s': float(k)}
        node.inputs._progress(labelled_msg(fields))
        while (node.busy or node.replans < k) and time.monotonic() - t0 < 300:
            time.sleep(0.005)
        latencies.append(node.latency_s)
    node.destroy_node()
    rclpy.shutdown(context=context)
    return plan_s, latencies


def run() -> list[Figure]:
    with tempfile.TemporaryDirectory() as tmp:
        track = Path(tmp) / 'circle.csv'
        _circle_track(track)
        imu_mean, imu_p99, gps_mean = _telemetry_in_process(track)
        used = _loopback(track, Path(tmp))
    plan_s, (early, mid) = _planner((1_000.0, 30_000.0))
    return [
        Figure('telemetry per IMU message (400 Hz + 10 Hz GPS), mean', imu_mean * 1e6, 'µs',
               '< 1000 µs'),
        Figure('telemetry per IMU message, 99th percentile', imu_p99 * 1e6, 'µs', '-'),
        Figure('telemetry per GPS fix (map matching), mean', gps_mean * 1e6, 'µs', '-'),
        Figure('IMU messages used by telemetry, real-time loopback', used * 100, '%', '100 %'),
        Figure('planner start-up plan, TT energy 22.5 kWh', plan_s, 's', '-'),
        Figure('planner update after a state change, TT at 1 km', early, 's', '< 1 s'),
        Figure('planner update after a state change, TT at 30 km', mid, 's', '< 1 s'),
    ]  # fmt: skip
