"""A race session with known truth for the node tests: a simulated lap as raw sensor topics.

``race_session`` runs the lap simulator (tt2018 on a shipped course) and samples the ride as
the bike's logger would: IMU at the CoG in ``imu_link`` (REP-103, leaning by the kinematic
lean of a round tyre), GPS fix (with latency) and ENU velocity, pack voltage/current (sign of
``BatteryState``)/temperature and the motor's JointState. The tests here check the generator
itself against the lap it came from, so the node tests can trust it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pytest

from motorace.estimation.roll import kinematic_lean
from motorace.io.bags import (
    BagReader,
    battery_msg,
    imu_msg,
    joint_state_msg,
    navsatfix_msg,
    read_series,
    twist_msg,
    write_bag,
)
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.lapsim import LapOptions, LapSimulator
from motorace.model.track import EARTH_RADIUS_M, azimuthal_equidistant

NS = 1_000_000_000
T0_NS = 1_700_000_000 * NS
G = 9.81
CROWN_M = 0.09
GPS_LATENCY_S = 0.25


@dataclass(frozen=True)
class Truth:
    """The ride sampled at the IMU times (seconds from the session start)."""

    t_s: np.ndarray
    s_m: np.ndarray
    v_mps: np.ndarray
    roll_rad: np.ndarray
    lap_length_m: float
    lap_time_s: float


@functools.cache
def simulated_lap(track: str = 'jerez', vehicle: str = 'tt2018', soc: float = 0.9):
    """One flying lap (cached): (Track, LapResult)."""
    trk = load_track(track)
    result = LapSimulator(load_vehicle(vehicle)).simulate(
        trk, LapOptions(laps=2, initial_soc=soc, initial_cell_temp_c=30.0)
    )
    return trk, result


def _inverse_projection(east, north, lat0, lon0):
    rho = np.hypot(east, north)
    c = rho / EARTH_RADIUS_M
    phi0, lam0 = math.radians(lat0), math.radians(lon0)
    with np.errstate(invalid='ignore', divide='ignore'):
        ratio = np.where(rho > 0, north * np.sin(c) / np.where(rho > 0, rho, 1.0), 0.0)
    lat = np.arcsin(np.cos(c) * math.sin(phi0) + ratio * math.cos(phi0))
    lon = lam0 + np.arctan2(
        east * np.sin(c), rho * math.cos(phi0) * np.cos(c) - north * math.sin(phi0) * np.sin(c)
    )
    return np.degrees(lat), np.degrees(lon)


def race_session(
    duration_s: float,
    *,
    start_s: float = 0.0,
    imu_hz: float = 400.0,
    gps_hz: float = 10.0,
    battery_hz: float = 50.0,
    seed: int = 0,
    track: str = 'jerez',
):
    """``(items, truth)``: ``(topic, rosbags msg, receive_ns)`` items and the sampled truth."""
    rng = np.random.default_rng(seed)
    trk, lap = simulated_lap(track)
    vehicle = load_vehicle('tt2018')
    t_lap, s_lap = lap.t_s, lap.s_m
    ts = start_s + np.arange(0.0, duration_s, 1.0 / imu_hz)
    s = np.interp(ts, t_lap, s_lap)
    v = np.interp(ts, t_lap, lap.v_mps)
    ax = np.interp(ts, t_lap, lap.ax_mps2)
    kappa = np.interp(s % trk.length_m, trk.s_m, trk.curvature_1pm, period=trk.length_m)
    yaw_rate = -v * kappa  # REP-103: SAE curvature is positive to the right
    roll = kinematic_lean(v, yaw_rate, CROWN_M, vehicle.chassis.h_cg_m)
    roll_rate = np.gradient(roll, ts)
    ay_left = v * yaw_rate
    cr, sr = np.cos(roll), np.sin(roll)
    gyro = np.column_stack([roll_rate, sr * yaw_rate, cr * yaw_rate])
    accel = np.column_stack([ax, cr * ay_left + sr * G, -sr * ay_left + cr * G])
    gyro += rng.normal(0.0, 0.01, gyro.shape)
    accel += rng.normal(0.0, 0.2, accel.shape)
    items = []
    for t, w, a in zip(ts, gyro, accel, strict=True):
        stamp = T0_NS + round(t * NS)
        msg = imu_msg(stamp, angular_velocity_rad_s=w, linear_acceleration_m_s2=a)
        items.append(('/imu/data_raw', msg, stamp + 1_000_000))
    tg = start_s + np.arange(0.0, duration_s, 1.0 / gps_hz)
    s_then = np.interp(tg - GPS_LATENCY_S, t_lap, s_lap) % trk.length_m
    east = np.interp(s_then, trk.s_m, trk.east_m, period=trk.length_m)
    north = np.interp(s_then, trk.s_m, trk.north_m, period=trk.length_m)
    lat, lon = _inverse_projection(
        east + rng.normal(0, 1.0, east.shape),
        north + rng.normal(0, 1.0, north.shape),
        trk.centre_lat_deg,
        trk.centre_lon_deg,
    )
    d = 1.0
    de = np.interp(s_then + d, trk.s_m, trk.east_m, period=trk.length_m) - east
    dn = np.interp(s_then + d, trk.s_m, trk.north_m, period=trk.length_m) - north
    vg = np.interp(tg - GPS_LATENCY_S, t_lap, lap.v_mps) + rng.normal(0, 0.1, tg.shape)
    for k, t in enumerate(tg):
        stamp = T0_NS + round(t * NS)
        fix = navsatfix_msg(stamp, latitude_deg=lat[k], longitude_deg=lon[k], altitude_m=30.0)
        u = np.array([de[k], dn[k]]) / math.hypot(de[k], dn[k]) * vg[k]
        vel = twist_msg(stamp, linear_m_s=(u[0], u[1], 0.0))
        items += [('/gps/fix', fix, stamp + 1_000_000), ('/gps/vel', vel, stamp + 1_000_000)]
    tb = start_s + np.arange(0.0, duration_s, 1.0 / battery_hz)
    volt = np.interp(tb, t_lap, lap.pack_voltage_v) + rng.normal(0, 0.5, tb.shape)
    curr = np.interp(tb, t_lap, lap.pack_current_a) + rng.normal(0, 1.0, tb.shape)
    temp = np.interp(tb, t_lap, lap.t_cell_c)
    omega = np.interp(tb, t_lap, lap.motor_speed_rpm) * math.pi / 30.0
    torque = np.interp(tb, t_lap, lap.motor_torque_nm)
    for k, t in enumerate(tb):
        stamp = T0_NS + round(t * NS)
        bat = battery_msg(
            stamp, voltage_v=volt[k], current_a=-curr[k], temperature_c=float(temp[k])
        )
        mot = joint_state_msg(stamp, velocity=[omega[k]], effort=[torque[k]])
        items += [
            ('/battery/measured', bat, stamp + 1_000_000),
            ('/motor/state', mot, stamp + 2_000_000),
        ]
    items.sort(key=lambda item: item[2])
    truth = Truth(
        t_s=ts,
        s_m=s,
        v_mps=v,
        roll_rad=roll,
        lap_length_m=trk.length_m,
        lap_time_s=lap.lap_times_s[0],
    )
    return items, truth


def test_session_follows_the_simulated_lap(tmp_path):
    items, truth = race_session(20.0, start_s=30.0, imu_hz=100.0)
    bag = tmp_path / 'ride.mcap'
    counts = write_bag(bag, items)
    assert counts['/imu/data_raw'] == 2000
    assert counts['/gps/fix'] == counts['/gps/vel'] == 200
    assert counts['/battery/measured'] == counts['/motor/state'] == 1000
    trk, lap = simulated_lap()
    with BagReader(bag) as reader:
        fix = read_series(reader, '/gps/fix')
        bat = read_series(reader, '/battery/measured')
    east, north = azimuthal_equidistant(
        fix.latitude_deg, fix.longitude_deg, trk.centre_lat_deg, trk.centre_lon_deg
    )
    t_fix = (fix.stamp_ns - T0_NS) / NS
    s_then = np.interp(t_fix - GPS_LATENCY_S, lap.t_s, lap.s_m) % trk.length_m
    err = np.hypot(
        east - np.interp(s_then, trk.s_m, trk.east_m),
        north - np.interp(s_then, trk.s_m, trk.north_m),
    )
    assert np.sqrt(np.mean(err**2)) == pytest.approx(math.sqrt(2.0), rel=0.25)  # 1 m per axis
    # discharge in the lap is negative current in BatteryState
    t_bat = (bat.stamp_ns - T0_NS) / NS
    expected = -np.interp(t_bat, lap.t_s, lap.pack_current_a)
    assert np.mean(np.abs(bat.current_a - expected)) < 1.5
    assert np.all(np.abs(truth.roll_rad) < 1.1)


def to_rclpy(topic_msg):
    """A ``rosbags`` message as the rclpy message a subscriber would receive (via CDR)."""
    from rclpy.serialization import deserialize_message

    from motorace.io.bags import typestore
    from motorace.nodes.qos import message_class

    msgtype = topic_msg.__msgtype__
    data = typestore().serialize_cdr(topic_msg, msgtype)
    return deserialize_message(bytes(data), message_class(msgtype))
