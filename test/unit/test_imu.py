"""IMU-to-CoG transform and the SAE/REP-103 conversions, on a synthetic lap with known truth."""

import numpy as np
import pytest
from estimation_synth import add_imu_noise, imu_at, tt_like_lap

from motorace import frames
from motorace.errors import DataError
from motorace.estimation.imu import ImuToCog, lever_arm_acceleration
from motorace.model.sensors import ImuParams

LEVER = (-0.3, 0.1, 0.5)
MOUNT = (0.02, -0.03, 0.05)


@pytest.fixture(scope='module')
def lap():
    return tt_like_lap(seed=1)


@pytest.fixture(scope='module')
def imu(lap):
    gyro, accel = imu_at(lap, LEVER, MOUNT)
    rng = np.random.default_rng(42)
    gyro_n, _ = add_imu_noise(gyro, accel, rng, gyro_noise=0.01, gyro_bias=0.01)
    return gyro_n, accel


def _rms(err):
    return float(np.sqrt(np.mean(err**2)))


def test_lever_arm_matters_on_this_lap(lap, imu):
    # the IMU itself is far from the CoG truth: the test is not trivially passed
    accel_base = imu[1] @ frames.rotation_rpy(*MOUNT).T
    assert _rms(accel_base - lap.accel) > 0.15


def test_transformed_acceleration_matches_cog_truth(lap, imu):
    tf = ImuToCog(ImuParams(lever_arm_m=LEVER, mount_rpy_rad=MOUNT))
    out = tf.transform(lap.t, *imu)
    assert _rms(out.accel_mps2 - lap.accel) < 0.05
    assert _rms(out.gyro_radps - lap.gyro) < 0.02  # noise 0.01 + bias 0.01 per axis
    assert out.accel_std_mps2.shape == lap.accel.shape


def test_wrong_sign_lever_arm_fails(lap, imu):
    wrong = ImuToCog(ImuParams(lever_arm_m=tuple(-x for x in LEVER), mount_rpy_rad=MOUNT))
    assert _rms(wrong.transform(lap.t, *imu).accel_mps2 - lap.accel) > 0.2


def test_ignoring_the_mounting_rotation_fails(lap, imu):
    unrotated = ImuToCog(ImuParams(lever_arm_m=LEVER))
    assert _rms(unrotated.transform(lap.t, *imu).accel_mps2 - lap.accel) > 0.2


def test_live_equals_replay_after_the_window(lap, imu):
    tf = ImuToCog(ImuParams(lever_arm_m=LEVER, mount_rpy_rad=MOUNT))
    n = 300
    replay = tf.transform(lap.t[:n], imu[0][:n], imu[1][:n])
    buf, live = tf.initial(), []
    for k in range(n):
        buf, out = tf.step(buf, lap.t[k], imu[0][k], imu[1][k])
        if out is not None:
            live.append(out)
    half = tf.window // 2
    assert len(live) == n - tf.window + 1
    assert live[0].t_s == pytest.approx(lap.t[half])
    got = np.array([s.accel_mps2 for s in live])
    np.testing.assert_allclose(got, replay.accel_mps2[half : n - half], atol=1e-9)


def test_live_restarts_after_nan_and_gap(lap, imu):
    tf = ImuToCog(ImuParams(lever_arm_m=LEVER))
    buf = tf.initial()
    outputs = []
    for k in range(100):
        g = imu[0][k] if k != 30 else np.array([np.nan, 0.0, 0.0])
        t = lap.t[k] + (1.0 if k >= 60 else 0.0)  # a 1 s gap before sample 60
        buf, out = tf.step(buf, t, g, imu[1][k])
        outputs.append(out is not None)
    w = tf.window
    expected = sum(max(0, m - w + 1) for m in (30, 29, 40))
    assert sum(outputs) == expected


def test_replay_splits_at_gaps_and_keeps_nan(lap, imu):
    tf = ImuToCog(ImuParams(lever_arm_m=LEVER, mount_rpy_rad=MOUNT))
    g = imu[0][:400].copy()
    g[200] = np.nan
    t = lap.t[:400].copy()
    t[300:] += 5.0
    out = tf.transform(t, g, imu[1][:400])
    assert np.all(np.isnan(out.accel_mps2[200]))
    ok = np.r_[20:190, 210:290, 310:390]
    assert _rms(out.accel_mps2[ok] - lap.accel[:400][ok]) < 0.05


def test_shape_errors_are_data_errors(lap):
    tf = ImuToCog(ImuParams())
    with pytest.raises(DataError, match='gyro'):
        tf.step(tf.initial(), 0.0, [1.0, 2.0], [0.0, 0.0, 9.81])
    with pytest.raises(DataError, match='disagree'):
        tf.transform(lap.t[:10], np.zeros((9, 3)), np.zeros((9, 3)))


def test_lever_arm_formula_known_answer():
    # pure yaw at 2 rad/s, IMU 0.5 m ahead: centripetal 2² × 0.5 = 2 m/s² towards the CoG
    a = lever_arm_acceleration([0.0, 0.0, 2.0], [0.0, 0.0, 0.0], [0.5, 0.0, 0.0])
    np.testing.assert_allclose(a, [-2.0, 0.0, 0.0])
    # roll acceleration 3 rad/s² about x, IMU 0.5 m above: moves it to the right (−y)
    a = lever_arm_acceleration([0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 0.0, 0.5])
    np.testing.assert_allclose(a, [0.0, -1.5, 0.0])


def test_body_conversion_round_trip_and_known_vectors():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(5, 3))
    np.testing.assert_allclose(frames.body_rep103_to_sae(frames.body_sae_to_rep103(v)), v)
    # 'right' in SAE is y = +1; in REP-103 right is y = -1; 'down' is z = -1 in REP-103
    np.testing.assert_allclose(frames.body_sae_to_rep103([0.0, 1.0, 1.0]), [0.0, -1.0, -1.0])
    np.testing.assert_allclose(frames.ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_allclose(frames.enu_to_ned(frames.ned_to_enu(v)), v)
    with pytest.raises(ValueError, match='length 3'):
        frames.body_sae_to_rep103([1.0, 2.0])


@pytest.mark.parametrize('angles', [(0.3, 0.1, 0.7), (-0.6, -0.2, -2.5), (0.9, 0.05, 3.0)])
def test_euler_conversion_describes_the_same_attitude(angles):
    # R_enu<-rep = M · R_ned<-sae · S, with M the NED->ENU matrix and S the body flip
    M = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    R_sae = frames.rotation_rpy(*angles)
    R_rep = frames.rotation_rpy(*frames.euler_sae_to_rep103(*angles))
    np.testing.assert_allclose(R_rep, M @ R_sae @ frames.BODY_FLIP, atol=1e-12)
    back = frames.euler_rep103_to_sae(*frames.euler_sae_to_rep103(*angles))
    np.testing.assert_allclose(back, angles)
    # a rotation between body axes converts with S R S
    R_body = frames.rotation_rpy(0.2, -0.1, 0.4)
    np.testing.assert_allclose(
        frames.rotation_sae_to_rep103(R_body),
        frames.BODY_FLIP @ R_body @ frames.BODY_FLIP,
    )
