"""The rider model: known answers of each parameter in the lap simulator's passes."""

import dataclasses
import json
import math

import numpy as np
import pytest
import yaml
from scipy import optimize
from test_lapsim import make_track, resistance_n

from motorace.config import as_dict
from motorace.errors import ConfigError
from motorace.io.params import load_rider, load_vehicle
from motorace.io.tracks import load_track
from motorace.model.ggv import ay_limit, build_ggv
from motorace.model.lapsim import LapOptions, LapSimulator, rider_lateral_speed_limit
from motorace.model.powertrain import build_drive_map
from motorace.model.rider import FULL_EFFORT, RiderParams, session_factor


@pytest.fixture(scope='module')
def tt():
    return load_vehicle('tt2018')


@pytest.fixture(scope='module')
def sim(tt):
    return LapSimulator(tt)


def _circle(radius_m):
    n = round(2 * math.pi * radius_m / 2.0)
    return make_track(np.full(n, 1.0 / radius_m), 2 * math.pi * radius_m / n, closed=True)


def _hairpin_course():
    kappa = np.zeros(1201)
    kappa[800:830] = 1 / 15.0  # hairpin after 4 km of straight, 1.85 km after it
    return make_track(kappa, 5.0, closed=False)


def test_full_effort_rider_is_the_simulation_as_before(tt, sim):
    """Default, explicit and unit-utilisation riders give bit-identical laps (Assen, 2 laps)."""
    assen = load_track('assen')
    base = sim.simulate(assen, LapOptions(laps=2))
    unit = RiderParams(slow_corner_utilisation=1.0, warmup_distance_m=500.0)  # u = b = 1
    assert not unit.full_effort
    assert FULL_EFFORT.full_effort
    for rider in (FULL_EFFORT, unit):
        other = sim.simulate(assen, LapOptions(laps=2, rider=rider))
        for name in ('v_mps', 'drive_force_n', 'soc', 't_cell_c', 'limit'):
            np.testing.assert_array_equal(getattr(other, name), getattr(base, name))
    in_file = LapSimulator(dataclasses.replace(tt, rider=FULL_EFFORT)).simulate(assen)
    np.testing.assert_array_equal(in_file.v_mps, sim.simulate(assen).v_mps)


@pytest.mark.parametrize('u', [0.81, 0.9])
def test_corner_utilisation_on_a_circle(tt, sim, u):
    """v² / R = u a_y,max(v) exactly; ≈ √u of the full-effort speed (a_y,max nearly flat)."""
    radius = 80.0
    track = _circle(radius)
    full = sim.simulate(track).v_mps.mean()
    res = sim.simulate(track, LapOptions(rider=RiderParams(corner_utilisation=u)))
    v_expected = optimize.brentq(lambda v: v * v / radius - u * ay_limit(tt, v)[0], 1.0, 80.0)
    np.testing.assert_allclose(res.v_mps, v_expected, rtol=1e-4)
    assert set(res.limit) == {'lateral'}
    assert v_expected == pytest.approx(math.sqrt(u) * full, rel=0.01)


def test_slow_corner_class_applies_below_its_speed(tt, sim):
    ggv = build_ggv(tt)
    kappa = np.array([1 / 15.0, 1 / 300.0])  # a hairpin (~16 m/s) and a fast bend (~45 m/s)
    rider = RiderParams(corner_utilisation=0.95, slow_corner_utilisation=0.8)
    v_env = rider_lateral_speed_limit(ggv, kappa, 80.0, FULL_EFFORT, 0.0)
    v = rider_lateral_speed_limit(ggv, kappa, 80.0, rider, 0.0)
    assert v_env[0] < rider.slow_corner_speed_mps < v_env[1]
    np.testing.assert_allclose(v**2 * kappa, [0.8, 0.95] * ggv.ay_max(v), rtol=1e-3)


def test_brake_utilisation_scales_the_braking_force(tt, sim):
    b = 0.6
    course = _hairpin_course()
    full = sim.simulate(course)
    res = sim.simulate(course, LapOptions(rider=RiderParams(brake_utilisation=b)))
    ggv = build_ggv(tt)
    m = tt.chassis.mass_kg
    brake = res.limit == 'braking'
    v = res.v_mps[brake]
    # m a = b X_min(v, a_y) - drag - rolling resistance on a braking step (one step's speed)
    floor = (b * m * ggv.ax_min(v, res.ay_mps2[brake]) - resistance_n(tt, v)) / m
    assert np.all(res.ax_mps2[brake] >= floor * 1.03 - 0.05)
    assert np.median(res.ax_mps2[brake] / floor) == pytest.approx(1.0, abs=0.05)
    assert res.v_mps[800:830].max() == pytest.approx(full.v_mps[800:830].max(), rel=1e-3)
    zone = np.flatnonzero(res.limit[:800] == 'braking')
    full_zone = np.flatnonzero(full.limit[:800] == 'braking')
    assert zone.size / full_zone.size == pytest.approx(1 / b, rel=0.15)  # s = Δv² / 2a


@pytest.mark.parametrize('liftoff_s', [0.5, 1.5])
def test_liftoff_coasts_for_its_time_before_the_braking_point(tt, sim, liftoff_s):
    course = _hairpin_course()
    full = sim.simulate(course)
    rider = RiderParams(liftoff_s=liftoff_s)
    res = sim.simulate(course, LapOptions(rider=rider))
    coast = np.flatnonzero(res.limit == 'coast')
    assert coast.size > 0
    assert np.all(np.diff(coast) == 1)  # one coast, before the hairpin
    assert res.limit[coast[-1] + 1] == 'braking'
    dt = np.diff(res.t_s)[coast]
    # the lift point is a course point: moving it one step back lengthens the coast by
    # dt (a_drive + |a_brake|) / (|a_brake| - |a_coast|) ~ 1.5 dt
    assert dt.sum() == pytest.approx(liftoff_s, abs=2 * dt.max())
    drive = build_drive_map(tt)
    v = res.v_mps[coast]
    m_eq = (drive.wheel_force_from_torque(v, 0.0) - resistance_n(tt, v)) / res.ax_mps2[coast]
    np.testing.assert_allclose(m_eq, m_eq[0], rtol=0.02)  # zero torque: coast physics
    distance = coast.size * 5.0
    assert distance == pytest.approx(v.mean() * liftoff_s, abs=2 * 5.0)
    assert res.lap_time_s > full.lap_time_s
    np.testing.assert_array_equal(res.v_mps[: coast[0] - 1], full.v_mps[: coast[0] - 1])


@pytest.mark.parametrize('pace', [None, 0.97])
def test_throttle_pickup_holds_the_apex_speed(tt, sim, pace):
    """Also at an apex capped below the corner limit (the virtual rider's pace)."""
    course = _hairpin_course()
    t_p = 1.0
    limit = None
    if pace is not None:
        limit = pace * rider_lateral_speed_limit(
            build_ggv(tt), course.curvature_1pm, 80.0, FULL_EFFORT, 0.0
        )
    full = sim.simulate(course, LapOptions(speed_limit_mps=limit))
    rider = RiderParams(throttle_pickup_s=t_p)
    res = sim.simulate(course, LapOptions(rider=rider, speed_limit_mps=limit))
    v_apex = full.v_mps[800:840].min()
    apex = int(np.flatnonzero(full.v_mps <= v_apex * (1 + 1e-9))[-1])  # the corner's last
    hold = math.floor(v_apex * t_p / 5.0)  # points within v_apex t_p after the apex
    assert full.v_mps[apex + 1] > v_apex * 1.005
    np.testing.assert_allclose(res.v_mps[apex : apex + hold + 1], v_apex, rtol=1e-6)
    assert res.v_mps[apex + hold + 2] > v_apex * 1.005
    assert res.lap_time_s > full.lap_time_s


def test_warmup_and_fatigue_over_a_session(sim):
    rider = RiderParams(warmup_distance_m=1000.0, warmup_utilisation=0.85, fatigue_per_km=0.004)
    x = np.array([0.0, 500.0, 1000.0, 5000.0])
    np.testing.assert_allclose(
        session_factor(rider, x), [0.85, 0.925 * 0.998, 0.996, 0.98], rtol=1e-12
    )
    # a 1 km oval: 300 m straights, 200 m half-turns (R 63.7 m)
    bend = np.full(100, 1.0 / (100 * 2.0 / math.pi))
    oval = make_track(np.concatenate([np.zeros(150), bend, np.zeros(150), bend]), 2.0, closed=True)
    laps = sim.simulate(oval, LapOptions(laps=5, rider=rider)).lap_times_s
    warm_only = dataclasses.replace(rider, fatigue_per_km=0.0)
    warm = sim.simulate(oval, LapOptions(laps=5, rider=warm_only)).lap_times_s
    full = sim.simulate(oval, LapOptions(laps=5)).lap_times_s
    assert warm[0] > warm[1] > warm[2] == pytest.approx(full[2], rel=1e-9)  # warm after 1 km
    assert np.all(np.diff(laps[2:]) > 0.0)  # tiring
    later = sim.simulate(
        oval, LapOptions(laps=1, rider=warm_only, session_distance_m=2000.0)
    ).lap_times_s
    assert later[0] == pytest.approx(full[0], rel=1e-9)  # warmed up in an earlier run


def test_rider_files_load_and_reject_bad_values(tmp_path):
    assert load_rider('full_effort').full_effort
    cautious = load_rider('cautious')
    assert cautious.brake_utilisation < 1.0
    assert cautious.liftoff_s > 0.0
    assert load_vehicle('tt2018', 'cautious').rider == cautious
    bad = tmp_path / 'r.yaml'
    bad.write_text('corner_utilisation: 1.2\n')
    with pytest.raises(ConfigError, match=r'corner_utilisation: 1.2 is out of range'):
        load_rider(bad)
    vehicle_file = tmp_path / 'v.yaml'
    data = as_dict(load_vehicle('tt2018'))
    data['rider'] = {'liftoff_s': 0.7, 'brake_utilisation': 0.9}
    vehicle_file.write_text(yaml.safe_dump(data, allow_unicode=True))
    v = load_vehicle(vehicle_file)
    assert (v.rider.liftoff_s, v.rider.brake_utilisation) == (0.7, 0.9)
    data['rider'] = {'liftof_s': 0.7}
    vehicle_file.write_text(yaml.safe_dump(data, allow_unicode=True))
    with pytest.raises(ConfigError, match=r"rider\.liftof_s: unknown key.*'liftoff_s'"):
        load_vehicle(vehicle_file)


def test_cli_rider_option(capsys, tmp_path):
    """``--rider`` changes the simulated lap; a bad rider is one line, exit 2."""
    from motorace.cli import main

    base = ['--json', 'simulate', '--vehicle', 'tt2018', '--track', 'assen', '--fast']
    assert main(base) == 0
    full = json.loads(capsys.readouterr().out)['lap_time_s']
    assert main([*base, '--rider', 'cautious']) == 0
    cautious = json.loads(capsys.readouterr().out)['lap_time_s']
    assert cautious > full + 2.0
    bad = tmp_path / 'r.yaml'
    bad.write_text('liftoff_s: 9\n')
    for argv, needle in (
        ([*base, '--rider', str(bad)], 'liftoff_s: 9.0 is out of range'),
        ([*base, '--rider', 'brave'], 'unknown name in params/riders/'),
        (['diagnose', '--log', str(bad), '--fit-rider'], '--fit-rider needs --track'),
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count('\n') == 1
        assert needle in err


def test_rehearse_rider_reaches_every_part_of_the_loop(tmp_path):
    """``rehearse --rider``: the one vehicle file of the loop (nodes and in process) has it."""
    import argparse

    from motorace.commands import rehearse

    parser = argparse.ArgumentParser()
    rehearse.add_arguments(parser)
    args = parser.parse_args(['--track', 'assen', '--rider', 'cautious'])
    rehearse._check(args)
    vehicle = load_vehicle(args.vehicle, args.rider)
    args = rehearse._with_rider(argparse.Namespace(**vars(args), bag=None), vehicle, tmp_path)
    path = tmp_path / 'vehicle.yaml'
    assert args.vehicle_file == str(path)
    assert load_vehicle(path) == vehicle
    assert load_vehicle(path).rider == load_rider('cautious') != FULL_EFFORT
    assert rehearse._spec(args).vehicle == str(path)  # the in-process engine
    node_args, bike_args = rehearse._ros_args(args, 1.0, tmp_path)  # the DDS nodes and bike
    assert f'vehicle:={path}' in node_args
    assert f'vehicle:={path}' in bike_args
    plain = parser.parse_args(['--track', 'assen'])
    rehearse._check(plain)
    assert rehearse._with_rider(plain, vehicle, tmp_path).vehicle_file == 'tt2018'
