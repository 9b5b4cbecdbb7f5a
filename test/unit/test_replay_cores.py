"""The pure live cores the replay stages (and the nodes) share: plan use and estimation."""

import math

import numpy as np
import pytest

from motorace.errors import ModelError
from motorace.estimation.live import BatteryCore
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.battery import Pack
from motorace.strategy.laps import MidLapState
from motorace.strategy.limits import Limits, Segment
from motorace.strategy.live import ReplanPolicy, lap_start, torque_caps
from motorace.strategy.strategies import PlanSettings, make_plan

SEGMENTS = [(0.0, 100.0, 50.0), (200.0, 300.0, 0.0)]


def test_torque_caps_equal_the_limits_file_arrays():
    s = np.linspace(0.0, 400.0, 801)
    limits = Limits(
        vehicle='tt2018',
        track='t',
        strategy='energy',
        lap_length_m=400.0,
        segments=tuple(
            Segment(start_m=a, end_m=b, speed_limit_mps=math.inf, torque_limit_nm=c)
            for a, b, c in SEGMENTS
        ),
    )
    np.testing.assert_array_equal(
        torque_caps(s, SEGMENTS, 260.0), np.minimum(limits.arrays(s)[0], 260.0)
    )


def test_lap_start_keeps_the_start_soc_and_the_peak():
    state = None
    for lap, soc, temp in ((0, 0.9, 30.0), (0, 0.85, 35.0), (0, 0.8, 33.0), (1, 0.75, 34.0)):
        state = lap_start(state, lap, soc, temp)
        if lap == 0:
            assert state[1] == 0.9
    assert state == (1, 0.75, 34.0)
    assert lap_start((0, 0.9, 30.0), 0, 0.8, 35.0) == (0, 0.9, 35.0)


def test_replan_policy_on_drift_interval_and_new_lap():
    plan = make_plan(
        load_vehicle('tt2018'), load_track('assen'), 'energy', PlanSettings(energy_kwh=1.5)
    )
    r = plan.result
    i = int(np.searchsorted(r.s_m, 2000.0))
    on_plan = MidLapState(
        distance_m=float(r.s_m[i]),
        speed_mps=float(r.v_mps[i]),
        soc=float(r.soc[i]),
        cell_temp_c=float(r.t_cell_c[i]),
    )
    low = MidLapState(**{**on_plan.__dict__, 'soc': on_plan.soc - 0.02})
    policy = ReplanPolicy(base=plan, min_interval_s=5.0)
    assert policy.step(10.0, 0, on_plan) is None
    assert policy.drift == pytest.approx((0.0, 0.0), abs=1e-9)
    new = policy.step(11.0, 0, low)
    assert new is not None
    assert policy.replans == 1
    assert policy.drift[0] == pytest.approx(-0.02, abs=1e-6)
    assert policy.step(12.0, 0, low) is None  # within the interval (and on the new plan)
    assert policy.step(20.0, 1, on_plan) is not None  # a new lap re-plans from the base plan
    assert policy.replans == 2
    policy.plan = None  # a caller that drops the active plan gets a motorace error
    with pytest.raises(ModelError, match='no active plan'):
        policy.step(30.0, 1, on_plan)


def test_battery_core_starts_at_the_ocv_soc():
    vehicle = load_vehicle('tt2018')
    pack = Pack.from_vehicle(vehicle)
    core = BatteryCore(vehicle)
    v = float(pack.ocv(np.array([0.8]))[0]) * vehicle.battery.cells_series
    for k in range(50):
        est = core.measured(k * 20_000_000, v, 0.0, 25.0)
    assert est['soc'] == pytest.approx(0.8, abs=0.01)
    assert est['energy_remaining_wh'] == pytest.approx(est['soc'] * pack.capacity_wh)


def test_battery_core_starts_loaded_at_the_true_soc_and_reports_full_as_one():
    """A first measurement under 250 A reads through R0; a full pack reports SOC <= 1."""
    vehicle = load_vehicle('tt2018')
    pack = Pack.from_vehicle(vehicle)
    loaded = pack.terminal_voltage(pack.initial_state(soc=0.7, t_cell_c=25.0), 250.0)
    core = BatteryCore(vehicle)
    assert core.measured(0, loaded, 250.0, 25.0)['soc'] == pytest.approx(0.7, abs=0.005)
    full = BatteryCore(vehicle)
    v_full = pack.terminal_voltage(pack.initial_state(soc=1.0, t_cell_c=25.0), 0.0) + 1.0
    socs = [full.measured(k * 20_000_000, v_full, 0.0, 25.0)['soc'] for k in range(50)]
    assert max(socs) == 1.0


def test_windowed_map_matching_equals_the_scan_of_every_segment():
    """CoursePath.project near s bisects its candidates: the segments of the full scan."""
    from motorace.estimation.trackpos import CoursePath

    tr = load_track('isle_of_man_tt')
    rng = np.random.default_rng(7)
    for closed in (True, False):
        path = CoursePath(tr.s_m, tr.east_m, tr.north_m, closed=closed)
        for _ in range(500):
            near = rng.uniform(-100.0, path.length_m + 100.0)
            window = float(rng.choice([5.0, 100.0, 400.0]))
            k = rng.integers(len(tr.s_m))
            east, north = tr.east_m[k] + rng.normal(0, 20), tr.north_m[k] + rng.normal(0, 20)
            gap = path._mid - float(path.wrap(near))
            if closed:
                gap = (gap + 0.5 * path.length_m) % path.length_m - 0.5 * path.length_m
            seg = np.flatnonzero(np.abs(gap) <= window + path._ds)
            scan = (
                path._project_segments(seg, east, north) if seg.size else path.project(east, north)
            )
            assert path.project(east, north, near, window) == scan
