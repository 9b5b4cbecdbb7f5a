"""Road speed from motor speed and torque: the rear slip taken out (issue 24)."""

import numpy as np
import pytest
from scipy.optimize import brentq

from motorace.estimation.wheel import WheelOdometry
from motorace.io.params import load_vehicle
from motorace.model.chassis import normal_loads
from motorace.model.ggv import rear_slip
from motorace.model.tyre import tyres_of

VEHICLE = load_vehicle('tt2018')


@pytest.fixture(scope='module')
def odometry():
    return WheelOdometry.from_vehicle(VEHICLE)


@pytest.mark.parametrize(('v_mps', 'torque_nm'), [(25.0, 160.0), (45.0, 120.0), (60.0, 80.0)])
def test_constant_torque_straight_recovers_the_road_speed(odometry, v_mps, torque_nm):
    # upright and steady: κ solves the rear tyre's pure longitudinal curve Fx0(κ, Fz) = Fx
    # (4.1) at the rear load of that drive force (4.27), found here by its own root search
    fx = float(odometry.drive.wheel_force_from_torque(v_mps, torque_nm))
    _, fz_r = normal_loads(VEHICLE, v_mps, 0.0, fx)
    _, rear = tyres_of(VEHICLE.tyres)
    peak = float(rear.kappa_peak(fz_r))  # the stable branch: [0, κ at the force peak]
    kappa = brentq(lambda k: float(rear.fx0(k, fz_r)) - fx, 0.0, peak, xtol=1e-12)
    assert 0.01 < kappa < 0.08  # a few per cent: the slip the odometry must take out
    rim_mps = v_mps * (1.0 + kappa)
    v, k = odometry.road_speed(rim_mps / odometry.rim_m_per_rad, torque_nm)
    assert k == pytest.approx(kappa, abs=2e-3)
    assert v == pytest.approx(v_mps, rel=2e-3)  # the rim speed alone is κ (1-8 %) off


def test_no_drive_no_slip(odometry):
    # braking and regeneration are slip-free (as in the lap); a torque under the losses too
    w = 40.0 / odometry.rim_m_per_rad
    for torque in (-50.0, 0.0, 0.5):
        assert odometry.road_speed(w, torque, 0.3) == (pytest.approx(40.0, rel=1e-12), 0.0)
    v, k = odometry.road_speed(-w, 100.0)  # backwards: the sign kept
    assert v < 0.0
    assert k > 0.0


def test_table_follows_the_direct_inverse_in_a_turn(odometry):
    # the tabulated κ against the MF combined-slip inverse at lean, over the lap's range
    rng = np.random.default_rng(5)
    v = rng.uniform(15.0, 75.0, 40)
    ay = rng.uniform(0.0, 12.0, 40)
    fx = rng.uniform(0.0, 2500.0, 40)
    direct = rear_slip(VEHICLE, v, ay, np.arctan(ay / 9.81), fx)
    table = np.array([odometry.slip(*p) for p in zip(v, ay, fx, strict=True)])
    assert np.abs(table - direct).max() < 0.006
    assert np.abs(table - direct).mean() < 0.001
    # the lateral use of the tyre raises the slip a drive force needs (Gxα < 1)
    assert odometry.slip(40.0, 10.0, 1500.0) > odometry.slip(40.0, 0.0, 1500.0)
