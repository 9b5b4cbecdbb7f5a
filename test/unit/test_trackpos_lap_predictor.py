"""Lap predictor (rest-of-lap simulation under the plan) against simulated outcomes."""

import numpy as np
import pytest

from motorace.errors import DataError
from motorace.estimation.lap_predictor import LapPredictor
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.battery import PackState
from motorace.model.lapsim import LapOptions, LapSimulator


@pytest.fixture(scope='module')
def setup():
    vehicle = load_vehicle('tt2018')
    track = load_track('assen')
    sim = LapSimulator(vehicle)
    predictor = LapPredictor(vehicle, track, simulator=sim)  # plan: no limits
    n = track.n_points
    caps = np.full(n, 1000.0)
    caps[: n // 2] = 150.0  # the rider was slow (or the motor derated) in the first half
    outcome = sim.simulate(track, LapOptions(torque_limit_nm=caps))
    return predictor, outcome, n


def _state_at(outcome, k, d_s=0.0, d_v=0.0, d_soc=0.0, d_t=0.0):
    used = float(np.sum(outcome.battery_power_w[:k] * np.diff(outcome.t_s[: k + 1]))) / 3.6e6
    return {
        's_m': float(outcome.s_m[k]) + d_s,
        'elapsed_s': float(outcome.t_s[k]),
        'speed_mps': float(outcome.v_mps[k]) + d_v,
        'pack_state': PackState(
            soc=float(outcome.soc[k]) + d_soc, t_cell_c=float(outcome.t_cell_c[k]) + d_t
        ),
        'energy_used_kwh': used,
        'peak_cell_temp_c': float(outcome.t_cell_c[: k + 1].max()),
    }


def test_outcome_differs_from_plan(setup):
    predictor, outcome, _ = setup
    assert outcome.lap_time_s - predictor.plan.lap_time_s > 1.0  # ≈ 1.9 s lost


def test_half_lap_prediction_within_one_percent(setup):
    predictor, outcome, n = setup
    pred = predictor.predict(**_state_at(outcome, n // 2))
    assert pred.finish_time_s == pytest.approx(outcome.lap_time_s, rel=0.01)
    assert pred.energy_kwh == pytest.approx(outcome.energy_kwh, rel=0.01)
    assert pred.peak_cell_temp_c == pytest.approx(outcome.max_cell_temp_c, abs=0.5)
    # the comparison with the plan shows the time lost in the first half
    lost = outcome.lap_time_s - predictor.plan.lap_time_s
    assert pred.delta_time_s == pytest.approx(lost, abs=0.1)
    assert pred.plan_elapsed_s < pred.elapsed_s


def test_half_lap_prediction_with_estimation_errors(setup):
    predictor, outcome, n = setup
    noisy = _state_at(outcome, n // 2, d_s=5.0, d_v=-0.3, d_soc=-0.01, d_t=0.5)
    pred = predictor.predict(**noisy)
    assert pred.finish_time_s == pytest.approx(outcome.lap_time_s, rel=0.01)


def test_prediction_from_the_line_is_the_plan(setup):
    predictor, _, _ = setup
    plan = predictor.plan
    start = {
        's_m': 0.0,
        'elapsed_s': 0.0,
        'speed_mps': float(plan.v_mps[0]),
        'pack_state': PackState(soc=1.0, t_cell_c=25.0),
    }
    pred = predictor.predict(**start)
    assert pred.finish_time_s == pytest.approx(plan.lap_time_s, rel=1e-3)
    assert pred.energy_kwh == pytest.approx(plan.energy_kwh, rel=1e-3)
    assert pred.delta_time_s == pytest.approx(0.0, abs=0.1)


def test_bad_inputs(setup):
    predictor, outcome, n = setup
    state = _state_at(outcome, n // 2)
    state['speed_mps'] = float('nan')
    with pytest.raises(DataError, match='road speed is nan'):
        predictor.predict(**state)
