"""Synthetic sensors: statistics match their configuration; truth is consistent and separate."""

import ast
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import motorace.synth
from motorace.estimation.imu import ImuToCog
from motorace.estimation.roll import kinematic_lean
from motorace.io import bags
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.effects import apply_effects
from motorace.model.sensors import GpsParams, ImuParams, SensorParams
from motorace.model.track import azimuthal_equidistant
from motorace.synth.sensors import TOPICS, SensorNoise, SensorSynth
from motorace.synth.session import Rider, RideSpec, ride, synth_session, trajectory_of

NS = 1_000_000_000
SENSORS = SensorParams(
    imu=ImuParams(
        rate_hz=400.0,
        lever_arm_m=(0.3, 0.05, 0.25),
        mount_rpy_rad=(0.02, -0.05, 0.1),
        gyro_noise_radps=0.01,
        accel_noise_mps2=0.2,
        gyro_bias_walk_radps2=1e-4,
    ),
    gps=GpsParams(rate_hz=10.0, latency_s=0.25, position_noise_m=1.5, speed_noise_mps=0.1),
)
QUIET = SensorNoise(gyro_bias_radps=0.0, accel_bias_mps2=0.0, accel_bias_walk=0.0)


@pytest.fixture(scope='module')
def track():
    return load_track('assen')


@pytest.fixture(scope='module')
def bike():
    return apply_effects(load_vehicle('tt2018'), {}, sensors=SENSORS)


@pytest.fixture(scope='module')
def traj(bike, track):
    return trajectory_of(ride(bike, track, RideSpec(seed=5)))


def _synth(bike, track, sensors=SENSORS, noise=None, seed=11):
    v = bike.vehicle
    return SensorSynth(
        sensors,
        noise,
        cells_series=v.battery.cells_series,
        capacity_ah=v.battery.cells_parallel * v.battery.cell_capacity_ah,
        origin_deg=(track.centre_lat_deg, track.centre_lon_deg),
        seed=seed,
    )


def _clean(sensors):
    imu = dataclasses.replace(
        sensors.imu, gyro_noise_radps=1e-15, accel_noise_mps2=1e-15, gyro_bias_walk_radps2=0.0
    )
    return dataclasses.replace(sensors, imu=imu)


def test_synth_layer_has_no_ros_imports():
    ros = {'rclpy', 'sensor_msgs', 'std_msgs', 'geometry_msgs', 'rosgraph_msgs'}
    for path in Path(motorace.synth.__file__).parent.glob('*.py'):
        tree = ast.parse(path.read_text())
        names = {
            (n.module or '').split('.')[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
        } | {
            a.name.split('.')[0]
            for n in ast.walk(tree)
            if isinstance(n, ast.Import)
            for a in n.names
        }
        assert not names & ros, path


def test_imu_noise_and_bias_match_the_configuration(bike, track, traj):
    t_end = 100.0
    synth = _synth(bike, track)
    t, gyro, accel = synth.imu_arrays(traj, 0.0, t_end)
    _, gyro0, accel0 = _synth(bike, track, _clean(SENSORS), QUIET).imu_arrays(traj, 0.0, t_end)
    assert np.allclose(np.diff(t), 1.0 / 400.0)
    for meas, clean, sigma, bias in (
        (gyro, gyro0, 0.01, synth.initial_gyro_bias),
        (accel, accel0, 0.2, synth.initial_accel_bias),
    ):
        r = meas - clean
        white = np.diff(r, axis=0).std(axis=0) / np.sqrt(2.0)
        np.testing.assert_allclose(white, sigma, rtol=0.03)
        # bias: the drawn constant plus a slow walk (σ_walk √t ≪ σ_bias after 100 s)
        np.testing.assert_allclose(r[:4000].mean(axis=0), bias, atol=3e-3 + 4 * sigma / 63)
    drift = (gyro - gyro0)[-4000:].mean(axis=0) - (gyro - gyro0)[:4000].mean(axis=0)
    assert np.all(np.abs(drift) < 5 * 1e-4 * np.sqrt(t_end))


def test_imu_at_lever_arm_and_mount_is_what_imu_to_cog_inverts(bike, track, traj):
    """ImuToCog (the telemetry's transform) recovers the true CoG specific force."""
    t, gyro, accel = _synth(bike, track, _clean(SENSORS), QUIET).imu_arrays(traj, 10.0, 90.0)
    cog = ImuToCog(SENSORS.imu).transform(t, gyro, accel)
    truth = traj.sample(t)
    inner = slice(100, -100)
    np.testing.assert_allclose(cog.gyro_radps[inner], truth.gyro_radps[inner], atol=1e-9)
    err = cog.accel_mps2[inner] - truth.specific_force_mps2[inner]
    assert np.sqrt(np.mean(err**2, axis=0)).max() < 0.05
    # without the lever-arm correction the error is much larger (the arm matters)
    raw = accel @ np.linalg.inv(ImuToCog(SENSORS.imu).R_mount.T)
    assert np.sqrt(np.mean((raw - truth.specific_force_mps2) ** 2)) > 0.3


def test_truth_frames_and_lean(traj):
    s = traj.sample(np.arange(5.0, 100.0, 0.05))
    # REP-103: a left turn (yaw rate > 0) leans left (roll < 0)
    turning = np.abs(s.gyro_radps[:, 2]) > 0.2
    assert np.all(np.sign(s.roll_rad[turning]) == -np.sign(s.gyro_radps[turning, 2]))
    yaw_rate = s.gyro_radps[:, 2] / np.cos(s.roll_rad)
    lean = kinematic_lean(s.speed_mps, yaw_rate, 0.09, 0.612)
    steady = turning & (np.abs(s.angular_accel_radps2[:, 0]) < 0.3)
    assert np.degrees(np.abs(lean - s.roll_rad)[steady]).max() < 2.0
    assert np.degrees(np.abs(s.roll_rad)).max() > 40.0
    # specific force at rest-like straights is about g up
    assert np.median(s.specific_force_mps2[:, 2]) > 9.0


def test_gps_noise_latency_rate_and_position(bike, track, traj):
    lat_true = 0.6
    sensors = dataclasses.replace(
        SENSORS, gps=dataclasses.replace(SENSORS.gps, latency_s=lat_true)
    )
    noise = SensorNoise(gps_dropouts_per_min=0.0)
    streams = _synth(bike, track, sensors, noise).streams(traj, 0.0, traj.t_end_s)
    log_ns, fixes = streams['/gps/fix']
    msgs = [bags.RawMessage('/gps/fix', bags.NAVSATFIX, 0, d).decode() for d in fixes]
    stamp = np.array([bags.stamp_ns(m) for m in msgs]) / NS
    assert np.allclose(np.diff(stamp), 0.1)
    np.testing.assert_array_equal(log_ns - np.round(stamp * NS), 1_000_000)
    lat = np.array([m.latitude for m in msgs])
    lon = np.array([m.longitude for m in msgs])
    east, north = azimuthal_equidistant(lat, lon, track.centre_lat_deg, track.centre_lon_deg)
    keep = stamp > 1.0
    lags = np.arange(0.0, 1.2, 0.02)
    rms = []
    for lag in lags:
        s = traj.sample(stamp[keep] - lag)
        rms.append(np.sqrt(np.mean((east[keep] - s.east_m) ** 2 + (north[keep] - s.north_m) ** 2)))
    assert lags[int(np.argmin(rms))] == pytest.approx(lat_true, abs=0.021)
    s = traj.sample(stamp - lat_true)
    np.testing.assert_allclose(np.std(east - s.east_m), 1.5, rtol=0.1)
    np.testing.assert_allclose(np.std(north - s.north_m), 1.5, rtol=0.1)
    vel = np.array(
        [
            [m.twist.linear.x, m.twist.linear.y]
            for m in (
                bags.RawMessage('/gps/vel', bags.TWIST, 0, d).decode()
                for d in streams['/gps/vel'][1]
            )
        ]
    )
    np.testing.assert_allclose(np.std(vel - s.vel_enu_mps[:, :2], axis=0), 0.1, rtol=0.1)


def test_gps_dropouts(bike, track, traj):
    noise = SensorNoise(gps_dropouts_per_min=10.0, gps_dropout_mean_s=1.0)
    _, fixes = _synth(bike, track, noise=noise).streams(traj, 0.0, traj.t_end_s)['/gps/fix']
    expected = traj.t_end_s * 10.0
    missing = 1.0 - len(fixes) / expected
    # Poisson gaps at 1/6 per s of mean 1 s: about 14 % of the fixes missing
    assert 0.04 < missing < 0.35
    none = SensorNoise(gps_dropouts_per_min=0.0)
    _, fixes = _synth(bike, track, noise=none).streams(traj, 0.0, traj.t_end_s)['/gps/fix']
    assert abs(len(fixes) - expected) <= 1


def test_battery_and_motor_streams(bike, track, traj):
    noise = SensorNoise()
    streams = _synth(bike, track, noise=noise).streams(traj, 0.0, 100.0)
    raws = [
        bags.RawMessage('/battery/measured', bags.BATTERY, int(t), d)
        for t, d in zip(*streams['/battery/measured'], strict=True)
    ]
    b, bad = bags.decode_series(bags.BATTERY, raws)
    assert bad == 0
    assert len(b) == 5000
    t = b.stamp_ns / NS
    assert np.allclose(np.diff(t), 0.02)
    s = traj.sample(t)
    np.testing.assert_allclose(np.std(b.voltage_v - s.pack_voltage_v), 0.5, rtol=0.05)
    np.testing.assert_allclose(np.std(-b.current_a - s.pack_current_a), 1.0, rtol=0.05)
    assert np.mean(b.current_a) < -50.0  # BatteryState: negative while discharging
    n_s = bike.vehicle.battery.cells_series
    assert b.cell_voltage_v.shape == (5000, n_s)
    cell_mean = b.cell_voltage_v.mean(axis=1)
    np.testing.assert_allclose(cell_mean, s.cell_voltage_v, atol=0.002)
    # cells sum to the pack voltage plus the DC-link drop
    pack = s.pack_voltage_v + s.pack_current_a * bike.vehicle.battery.r_dc_ohm
    np.testing.assert_allclose(b.cell_voltage_v.sum(axis=1), pack, rtol=2e-3)
    assert b.cell_temperature_c.shape[1] == noise.cell_temp_sensors
    raws = [
        bags.RawMessage('/motor/state', bags.JOINT, int(t), d)
        for t, d in zip(*streams['/motor/state'], strict=True)
    ]
    j, _ = bags.decode_series(bags.JOINT, raws)
    np.testing.assert_allclose(
        np.std(j.velocity[:, 0] - s.motor_speed_radps), noise.motor_speed_noise_radps, rtol=0.05
    )
    np.testing.assert_allclose(
        np.std(j.effort[:, 0] - s.motor_torque_nm), noise.motor_torque_noise_nm, rtol=0.05
    )
    # the motor turns with the rear wheel, which slips: wheel speed = road speed (1 + κ)
    gear = s.motor_speed_radps / (s.speed_mps * (1.0 + s.rear_slip))
    r = bike.vehicle.tyres.rear_rolling_radius_m
    np.testing.assert_allclose(gear * r, 83 / 18, rtol=2e-3)
    assert 0.05 < s.rear_slip.max() < 0.15  # traction-limited exits (thesis: up to 1000 rpm)


def test_session_is_deterministic_and_truth_stays_out_of_the_log(bike, track, tmp_path):
    def messages(path):
        with bags.BagReader(path) as reader:
            return [(m.topic, m.log_time_ns, m.data) for m in reader.raw_messages()]

    out = synth_session(
        bike, track, tmp_path / 'a.mcap', RideSpec(seed=7), truth=tmp_path / 't.json'
    )
    synth_session(bike, track, tmp_path / 'b.mcap', RideSpec(seed=7))
    synth_session(bike, track, tmp_path / 'c.mcap', RideSpec(seed=8))
    a, b, c = (messages(tmp_path / f'{x}.mcap') for x in 'abc')
    assert a == b
    assert a != c
    assert {m[0] for m in a} == set(TOPICS)
    assert [m[1] for m in a] == sorted(m[1] for m in a)  # receive-time order
    truth = json.loads((tmp_path / 't.json').read_text())
    assert set(truth['truth']) >= {'roll_rad', 'soc', 't_cell_c', 'east_m', 'lat_deg'}
    assert truth['messages'] == out['messages']
    assert truth['messages']['/imu/data_raw'] == pytest.approx(400 * out['duration_s'], abs=2)
    soc = np.array(truth['truth']['soc'])
    assert soc[0] == pytest.approx(1.0, abs=1e-3)
    assert np.all(np.diff(soc) <= 1e-4)


def test_rider_varies_lap_to_lap_deterministically(bike, track):
    varied = ride(bike, track, RideSpec(laps=5, seed=4))
    again = ride(bike, track, RideSpec(laps=5, seed=4))
    steady = ride(
        bike, track, RideSpec(laps=5, seed=4, rider=Rider(lap_sigma=0.0, local_sigma=0.0))
    )
    limit = ride(
        bike, track, RideSpec(laps=1, seed=4, rider=Rider(pace=1.0, lap_sigma=0, local_sigma=0))
    )
    assert varied.result.lap_times_s == again.result.lap_times_s
    # σ 2 % on the corner speeds: a few tenths of a second lap to lap (≈ 0.3 % of 110 s)
    assert 0.3 < np.ptp(varied.result.lap_times_s) < 3.0
    assert np.ptp(steady.result.lap_times_s) < 0.05
    # nobody beats the lateral limit: the pace-1 lap is the fastest
    assert min(varied.result.lap_times_s) > limit.result.lap_time_s - 0.05
