"""The live ride: continuous across re-plans, obeys limits, ends at the race distance."""

import numpy as np
import pytest

from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.effects import apply_effects
from motorace.synth.live import LiveRide
from motorace.synth.session import Rider, RideSpec, ride, rotate_course


@pytest.fixture(scope='module')
def bike():
    return apply_effects(load_vehicle('tt2018'), {})


@pytest.fixture(scope='module')
def assen():
    return load_track('assen')


def _race(live, step_s=2.0, at=None):
    t = 0.0
    while not live.finished:
        t += step_s
        if at is not None:
            at(live, t)
        live.advance(t)
    return live.truth()


def test_unlimited_live_ride_is_the_offline_ride(bike, assen):
    steady = Rider(lap_sigma=0.0, local_sigma=0.0)
    live = LiveRide(bike, assen, RideSpec(laps=2, rider=steady))
    truth = _race(live)
    offline = ride(bike, assen, RideSpec(laps=2, rider=steady))
    assert live.t_s == pytest.approx(offline.result.lap_time_s, rel=2e-3)
    assert truth.distance_m[-1] <= 2 * assen.length_m + 1e-6
    laps = live.lap_table()
    assert [row['lap'] for row in laps] == [1, 2]
    energy = sum(row['energy_kwh'] for row in laps)
    assert energy == pytest.approx(offline.result.energy_kwh, rel=0.02)


def test_limits_are_obeyed_and_states_stay_continuous(bike, assen):
    def script(live, t):
        if t == 20.0:
            assert live.set_torque_limit(90.0)
        if t == 40.0:
            assert not live.set_torque_limit(90.2)  # within the tolerance
        if t == 60.0:
            assert live.set_torque_plan([(0.0, 1500.0, 0.0), (3000.0, 4000.0, 120.0)])

    live = LiveRide(bike, assen, RideSpec(laps=2, seed=1))
    truth = _race(live, at=script)
    assert live.replans >= 2
    t = truth.t_s
    torque = truth.motor_torque_nm
    mid = (t > 21.0) & (t < 58.0)  # until the plan replaces the limit at t ≈ 58 s
    assert torque[mid].max() <= 90.0 + 1e-6
    late = t > 62.0
    s = truth.lap_distance_m
    assert torque[late & (s < 1500.0)].max() <= 1e-6  # a power cut: no drive torque
    assert torque[late & (s >= 3000.0) & (s < 4000.0)].max() <= 120.0 + 1e-6
    assert torque[late & (s > 1600.0) & (s < 2900.0)].max() > 200.0  # no limit there
    # re-plans start from the live state: speed, SOC and temperature have no jumps
    dv = np.abs(np.diff(truth.speed_mps)) / np.diff(t)
    assert dv.max() < 15.0
    assert np.all(np.diff(truth.soc) <= 1e-4)
    assert np.abs(np.diff(truth.t_cell_c)).max() < 0.05


def test_rotated_course_is_the_same_loop(assen):
    rot = rotate_course(assen, 100)
    assert rot.length_m == pytest.approx(assen.length_m)
    assert rot.s_m[0] == 0.0
    assert rot.east_m[0] == assen.east_m[100]
    np.testing.assert_allclose(np.sort(rot.curvature_1pm), np.sort(assen.curvature_1pm))


def test_a_limits_file_sets_speed_limits_and_the_power_cap(bike, assen):
    from motorace.strategy.limits import Limits, Segment

    limits = Limits(
        vehicle='tt2018',
        track='assen',
        strategy='combined',
        lap_length_m=assen.length_m,
        segments=(
            Segment(start_m=0.0, end_m=2000.0, speed_limit_mps=40.0, torque_limit_nm=200.0),
        ),
        power_limit_w=60_000.0,
    )
    live = LiveRide(bike, assen, RideSpec(laps=1, seed=2))
    live.advance(1.0)
    assert live.set_limits(limits)
    assert not live.set_limits(limits)  # the same plan again: nothing to do
    truth = _race(live)
    late = truth.t_s > 2.0
    s = truth.lap_distance_m
    inside = late & (s > 100.0) & (s < 2000.0)
    assert truth.speed_mps[inside].max() <= 40.0 + 1e-6
    assert truth.motor_torque_nm[inside].max() <= 200.0 + 1e-6
    # the cap is folded into the demand map at the motor speed of the road speed: the slip
    # of a traction-limited exit (κ up to ~0.1) turns the motor faster than that
    power = truth.motor_torque_nm * truth.motor_speed_radps / (1.0 + truth.rear_slip)
    # T ≤ P/ω is folded into the demand map on a 64-point rpm grid (linear between points,
    # above the hyperbola) and the torque is held over each step: a few per cent over
    assert power[late].max() <= 60_000.0 * 1.05
    assert truth.speed_mps[late & (s > 2100.0)].max() > 45.0  # outside: no speed limit


def test_riding_the_planners_plan_reproduces_its_prediction(bike, assen):
    """The plan, applied by position on the virtual bike, gives the lap the planner predicted."""
    from motorace.strategy.strategies import PlanSettings, make_plan

    plan = make_plan(bike.vehicle, assen, 'energy', PlanSettings(energy_kwh=1.2))
    live = LiveRide(
        bike, assen, RideSpec(laps=1, rider=Rider(pace=1.0, lap_sigma=0.0, local_sigma=0.0))
    )
    assert live.set_limits(plan.limits)
    _race(live, step_s=10.0)
    lap = live.lap_table()[0]
    assert lap['lap_time_s'] == pytest.approx(plan.limits.predicted['lap_time_s'], rel=0.015)
    assert lap['energy_kwh'] == pytest.approx(plan.limits.predicted['energy_kwh'], rel=0.05)
    unlimited = ride(bike, assen, RideSpec(rider=Rider(pace=1.0, lap_sigma=0.0, local_sigma=0.0)))
    assert lap['energy_kwh'] < 0.8 * unlimited.result.energy_kwh
