"""The report's limit lines: cell temperature limit and SOC reserve, their crossings marked.

The crossings ``summary.json`` states are checked against the derived series of the output
bag (``/battery/state``, ``/lap/progress``), read back and searched independently.
"""

import dataclasses
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from report_html import PNG_MAGIC, image_sources

from motorace import replay
from motorace.io import bags
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.effects import apply_effects
from motorace.replay.stages.limits import check_limit, place
from motorace.synth.session import RideSpec, synth_session

NS = 1_000_000_000
T_LIMIT_C, RESERVE_SOC = 27.0, 0.97  # inside what one seeded Assen lap reaches (25 -> 28.6 °C)


@settings(max_examples=200, deadline=None)
@given(
    values=st.lists(st.floats(-50.0, 150.0), min_size=1, max_size=60),
    limit=st.floats(-50.0, 150.0),
    maximum=st.booleans(),
)
def test_the_first_crossing_is_the_first_sample_beyond_the_limit(values, limit, maximum):
    t = 0.5 * np.arange(len(values))
    check = check_limit(t, np.array(values), limit, maximum=maximum)
    beyond = [i for i, v in enumerate(values) if (v > limit if maximum else v < limit)]
    if beyond:
        assert (check.crossing.t_s, check.crossing.value) == (t[beyond[0]], values[beyond[0]])
    else:
        assert check.crossing is None
    worst = max(values) if maximum else min(values)
    assert check.worst.value == worst
    assert check.time_beyond_s == pytest.approx(0.5 * len([i for i in beyond if i < len(t) - 1]))
    assert check.summary()['crossed'] == bool(beyond)


def test_non_finite_samples_are_left_out_and_an_empty_series_crosses_nothing():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    check = check_limit(t, np.array([20.0, np.nan, np.inf, 80.0]), 73.0, maximum=True)
    assert (check.crossing.t_s, check.worst.value) == (3.0, 80.0)
    empty = check_limit(t, np.full(4, np.nan), 73.0, maximum=True)
    assert (empty.crossing, empty.worst, empty.time_beyond_s) == (None, None, 0.0)


def test_a_point_is_placed_between_the_progress_records_of_its_lap():
    progress = [
        (10 * NS, {'lap': 0, 'distance_m': 4000.0}),
        (11 * NS, {'lap': 0, 'distance_m': 4060.0}),
        (12 * NS, {'lap': 1, 'distance_m': 20.0}),
    ]
    assert place(progress, 9.0) == (None, None)
    assert place(progress, 10.25) == (1, pytest.approx(4015.0))
    assert place(progress, 11.5) == (1, 4060.0)  # the next record is in the next lap
    assert place(progress, 13.0) == (2, 20.0)


@pytest.fixture(scope='module')
def lap(tmp_path_factory):
    """One seeded Assen lap replayed with a low cell limit and a high reserve: both crossed."""
    tmp = tmp_path_factory.mktemp('limits')
    log = tmp / 'assen.mcap'
    vehicle = load_vehicle('tt2018')
    synth_session(apply_effects(vehicle, {}), load_track('assen'), log, RideSpec(laps=1, seed=3))
    battery = dataclasses.replace(vehicle.battery, max_cell_temperature_c=T_LIMIT_C)
    setup = replay.ReplaySetup(
        vehicle=dataclasses.replace(vehicle, battery=battery),
        track=load_track('assen'),
        track_key='assen',
        reserve_soc=RESERVE_SOC,
    )
    out, report = tmp / 'derived.mcap', tmp / 'report'
    stages = replay.make_stages(['telemetry', 'battery_state'], setup=setup)
    summary = replay.replay(
        log, replay.ReplayOptions(out=out, report=report, stages=stages, progress=False)
    )
    with bags.BagReader(out) as reader:
        state = bags.decode_series(bags.BATTERY, list(reader.raw_messages(['/battery/state'])))[0]
        progress = [m.decode() for m in reader.raw_messages(['/lap/progress'])]
    return {'summary': summary, 'report': report, 'state': state, 'progress': progress}


def _first(t_s: np.ndarray, beyond: np.ndarray) -> tuple[float, int]:
    k = next(i for i, b in enumerate(beyond) if b)
    return float(t_s[k]), k


def _progress_at(progress, t_s: float) -> tuple[int, float]:
    """Lap (1-based) and distance of the last /lap/progress before ``t_s``, run on at its speed."""
    rows = [dict(zip(m.layout.dim[0].label.split(','), m.data, strict=True)) for m in progress]
    last = max((r for r in rows if r['stamp_s'] <= t_s), key=lambda r: r['stamp_s'])
    return int(last['lap']) + 1, last['distance_m'] + last['speed_mps'] * (t_s - last['stamp_s'])


@pytest.mark.parametrize(
    ('key', 'column', 'limit', 'maximum'),
    [('cell_temp_c', 'temperature_c', T_LIMIT_C, True), ('soc', 'percentage', RESERVE_SOC, False)],
)
def test_the_summary_states_where_the_limits_are_crossed(lap, key, column, limit, maximum):
    s = lap['summary']['battery_state']['limits'][key]
    t = lap['state'].stamp_ns / NS
    y = getattr(lap['state'], column)
    t_cross, k = _first(t, y > limit if maximum else y < limit)
    assert (s['limit'], s['crossed']) == (limit, True)
    assert s['crossing']['t_s'] == pytest.approx(t_cross, abs=1e-6)
    assert s['crossing']['value'] == pytest.approx(y[k], abs=1e-5)  # float32 on the wire
    worst = int(np.argmax(y) if maximum else np.argmin(y))
    assert (s['worst']['t_s'], s['worst']['value']) == pytest.approx(
        (t[worst], y[worst]), abs=1e-5
    )
    lap_no, distance_m = _progress_at(lap['progress'], t_cross)
    assert s['crossing']['lap'] == lap_no
    assert s['crossing']['distance_m'] == pytest.approx(distance_m, abs=5.0)
    beyond_s = np.diff(t)[(y > limit if maximum else y < limit)[:-1]].sum()
    assert s['time_beyond_s'] == pytest.approx(beyond_s, abs=1e-6)


def test_the_report_carries_the_crossings_and_the_marked_figure(lap):
    saved = json.loads((lap['report'] / 'summary.json').read_text())
    assert saved['battery_state']['limits'] == lap['summary']['battery_state']['limits']
    assert 'soc_temperature.png' in image_sources(lap['report'])
    assert (lap['report'] / 'soc_temperature.png').read_bytes()[:8] == PNG_MAGIC


def test_a_replay_within_the_limits_crosses_nothing(lap):
    """The same lap against the tt2018's own 73 °C and an empty-pack reserve."""
    setup = replay.ReplaySetup.load('tt2018', 'assen', derived='recorded')
    stages = replay.make_stages(['telemetry', 'battery_state'], setup=setup)
    again = replay.replay(
        lap['summary']['out'], replay.ReplayOptions(stages=stages, progress=False)
    )
    limits = again['battery_state']['limits']
    assert (limits['cell_temp_c']['limit'], limits['cell_temp_c']['crossed']) == (73.0, False)
    assert (limits['soc']['limit'], limits['soc']['crossed']) == (0.0, False)
    assert limits['cell_temp_c']['worst']['value'] == pytest.approx(
        float(np.max(lap['state'].temperature_c)), abs=1e-5
    )
