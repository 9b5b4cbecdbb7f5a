"""Roll (lean) EKF on a synthetic TT-like lap with known truth (REP-103 frames)."""

import dataclasses

import numpy as np
import pytest
from estimation_synth import CROWN, H_CG, add_imu_noise, gps_fixes, tt_like_lap

from motorace.estimation.roll import RollEstimator, RollOptions, kinematic_lean
from motorace.model.sensors import GpsParams, SensorParams

SENSORS = SensorParams(gps=GpsParams(rate_hz=5.0, latency_s=0.25), crown_radius_m=CROWN)


@pytest.fixture(scope='module')
def data():
    lap = tt_like_lap(seed=1)
    rng = np.random.default_rng(7)
    gyro, accel = add_imu_noise(
        lap.gyro, lap.accel, rng, gyro_noise=0.01, gyro_bias=0.01, accel_noise=0.2
    )
    gps = gps_fixes(lap, rng, rate_hz=5.0, latency_s=0.25, speed_noise=0.1)
    return lap, gyro, accel, gps


def _run(data, options=None, sensors=SENSORS, gps=None):
    lap, gyro, accel, fixes = data
    fixes = fixes if gps is None else gps
    est = RollEstimator(sensors, H_CG, options)
    return est.replay(lap.t, gyro, accel, fixes.t, fixes.speed)


def _rms_deg(track, lap, after_s=0.0):
    err = (track.roll_rad - lap.roll)[lap.t >= after_s]
    return float(np.degrees(np.sqrt(np.mean(err**2))))


@pytest.fixture(scope='module')
def nominal(data):
    return _run(data)


def test_lap_is_tt_like(data):
    lap = data[0]
    assert np.degrees(np.abs(lap.roll).max()) > 45.0
    assert lap.speed.max() > 75.0
    assert lap.speed.min() < 35.0


def test_roll_rms_below_one_degree(data, nominal):
    lap = data[0]
    assert _rms_deg(nominal, lap) < 1.0
    # the reported uncertainty is honest: normalised error RMS close to 1
    z = (nominal.roll_rad - lap.roll) / nominal.std[:, 0]
    assert 0.5 < np.sqrt(np.mean(z**2)) < 2.0


def test_pitch_speed_and_gyro_bias_are_estimated(data, nominal):
    lap = data[0]
    assert np.degrees(np.sqrt(np.mean((nominal.pitch_rad - lap.pitch) ** 2))) < 0.5
    assert np.sqrt(np.mean((nominal.x[:, 2] - lap.speed) ** 2)) < 0.3
    np.testing.assert_allclose(nominal.x[-1, 3:], 0.01, atol=0.002)


def test_without_latency_compensation_the_error_is_larger(data, nominal):
    lap = data[0]
    off = _run(data, RollOptions(latency_compensation=False))
    assert _rms_deg(off, lap) > 1.8 * _rms_deg(nominal, lap)
    speed_err = np.sqrt(np.mean((off.x[:, 2] - lap.speed) ** 2))
    assert speed_err > 3 * np.sqrt(np.mean((nominal.x[:, 2] - lap.speed) ** 2))


def test_kinematic_lean_needs_the_crown_correction(data):
    lap = data[0]
    kin = RollOptions(use_gravity=False)
    # after the 5 s start-up transient (the filter starts upright, the bike at 7°)
    with_crown = _rms_deg(_run(data, kin), lap, after_s=5.0)
    flat_tyres = dataclasses.replace(SENSORS, crown_radius_m=0.0)
    flat = _rms_deg(_run(data, kin, flat_tyres), lap, after_s=5.0)
    assert with_crown < 1.0
    assert flat > 3.0 * with_crown


def test_survives_gps_dropout_outliers_and_nan_imu(data):
    lap, gyro, accel, gps = data
    keep = (gps.t < 40.0) | (gps.t > 50.0)  # 10 s without GPS
    speed = gps.speed.copy()
    speed[::50] += 25.0  # outliers
    speed[5::50] = np.nan
    fixes = dataclasses.replace(gps, t=gps.t[keep], speed=speed[keep])
    gyro = gyro.copy()
    gyro[3000:3010] = np.nan  # 0.1 s of broken IMU samples
    bad = RollEstimator(SENSORS, H_CG).replay(lap.t, gyro, accel, fixes.t, fixes.speed)
    assert _rms_deg(bad, lap) < 1.0
    assert bad.gps_status.count('gated') >= np.sum(keep[::50])
    assert 'nan' in bad.gps_status


def test_kinematic_lean_known_answers():
    # a_y = v·ψ̇ = -g (right turn): 45° on knife-edge tyres
    assert np.degrees(kinematic_lean(30.0, -9.81 / 30.0, 0.0, H_CG)) == pytest.approx(45.0)
    # round tyre: + asin(t sin45 / (h - t)) = 7.01°
    extra = np.degrees(np.arcsin(0.09 * np.sin(np.pi / 4) / (H_CG - 0.09)))
    assert extra == pytest.approx(7.01, abs=0.01)
    assert np.degrees(kinematic_lean(30.0, -9.81 / 30.0, 0.09, H_CG)) == pytest.approx(
        45.0 + extra
    )
    # left turn mirrors
    assert kinematic_lean(30.0, 0.2, 0.09, H_CG) == pytest.approx(
        -kinematic_lean(30.0, -0.2, 0.09, H_CG)
    )


def test_live_steps_match_replay(data):
    lap, gyro, accel, gps = data
    est = RollEstimator(SENSORS, H_CG)
    n = 200
    replay = est.replay(lap.t[:n], gyro[:n], accel[:n], gps.t, gps.speed)
    v0 = np.median(gps.speed[:5])
    state = est.initial(lap.t[0], speed_mps=v0, speed_std=3.0, gyro=gyro[0])
    j = 0
    for k in range(1, n):
        state = est.step(state, lap.t[k] - lap.t[k - 1], gyro[k], accel[k])
        while gps.t[j] <= lap.t[k]:
            state, _ = est.update_gps_speed(state, gps.speed[j])
            j += 1
    np.testing.assert_allclose(state.filt.x, replay.x[-1], atol=1e-12)
    assert state.roll_std_rad == pytest.approx(replay.std[-1, 0])


def test_full_chain_from_an_offset_rotated_imu(data):
    # IMU 0.5 m above and 0.3 m behind the CoG, slightly rotated: ImuToCog, then the EKF
    from estimation_synth import imu_at

    from motorace.estimation.imu import ImuToCog
    from motorace.model.sensors import ImuParams

    lap, _, _, gps = data
    lever, mount = (-0.3, 0.1, 0.5), (0.02, -0.03, 0.05)
    gyro, accel = imu_at(lap, lever, mount)
    rng = np.random.default_rng(11)
    gyro, accel = add_imu_noise(gyro, accel, rng, gyro_noise=0.01, gyro_bias=0.01)
    cog = ImuToCog(ImuParams(lever_arm_m=lever, mount_rpy_rad=mount)).transform(lap.t, gyro, accel)
    est = RollEstimator(SENSORS, H_CG)
    track = est.replay(lap.t, cog.gyro_radps, cog.accel_mps2, gps.t, gps.speed)
    assert _rms_deg(track, lap) < 1.0


def test_a_start_mid_corner_finds_the_lean_at_once(data):
    """Started at 50° of lean, the filter begins at the steady-turn lean of the first gyro."""
    lap, gyro, accel, fixes = data
    est = RollEstimator(SENSORS, H_CG)
    starts = np.flatnonzero(np.abs(lap.roll) > np.radians(40.0))[::400][:8]
    assert len(starts) == 8
    for k0 in starts:
        g = fixes.t >= lap.t[k0]
        track = est.replay(lap.t[k0:], gyro[k0:], accel[k0:], fixes.t[g], fixes.speed[g])
        err = np.degrees(track.roll_rad - lap.roll[k0:])
        t = lap.t[k0:] - lap.t[k0]
        assert abs(err[t <= 0.5][-1]) < 3.0
        assert np.sqrt(np.mean(err[t > 2.0] ** 2)) < 1.0
    upright = est.initial(0.0, speed_mps=40.0, speed_std=30.0, gyro=gyro[starts[0]])
    assert upright.roll_rad == 0.0  # speed unknown: no lean can be read from the yaw rate
