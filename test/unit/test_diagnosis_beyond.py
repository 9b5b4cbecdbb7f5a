"""Diagnosis beyond its own catalogue (issue 22): channels a cause touches, sensor causes,
effects written by independent code, the removal test, and the unexplained report.

The written effects edit the battery channel of a clean synth bag with the code of
``bench/bench_diagnosis_written.py`` (its own maths, not the project's battery model); the
out-of-catalogue effect is a hill the course file lacks whose profile (harmonics 4 and 7
of the lap) is orthogonal to the ``road_gradient`` cause's reference profile.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bench.bench_diagnosis_written import CASES, rewrite_battery
from motorace.diagnosis.causes import CATALOGUE, invisible_effects
from motorace.diagnosis.channels import CHANNELS, Context, predict
from motorace.diagnosis.log import load_log
from motorace.diagnosis.select import DiagnoseOptions, diagnose
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.calibration import SENSOR_RANGES, SensorCalibration
from motorace.model.effects import EFFECTS, apply_effects
from motorace.synth.hidden import synth_log
from motorace.synth.session import RideSpec, synth_session

# the rider effects (kind 'rider', issue 23) are fitted by diagnosis.rider, not causes
_MACHINE_EFFECTS = [
    n for n in EFFECTS if n not in invisible_effects() and EFFECTS[n].kind != 'rider'
]


@pytest.fixture(scope='module')
def tt():
    return load_vehicle('tt2018')


@pytest.fixture(scope='module')
def assen():
    return load_track('assen')


@pytest.fixture(scope='module')
def assen_log(tt, assen):
    return synth_log(tt, assen, {}, laps=1, seed=41, imu_rate_hz=20.0)


def test_catalogue_kinds_channels_and_ranges():
    assert [c.name for c in CATALOGUE] == _MACHINE_EFFECTS
    assert list(SENSOR_RANGES) == [f.name for f in dataclasses.fields(SensorCalibration)]
    for c in CATALOGUE:
        assert c.channel in c.touches
        assert set(c.touches) <= set(CHANNELS)
        assert {CHANNELS[k].group for k in c.touches} <= set(c.groups)
        assert c.kind == ('sensor' if c.name in SENSOR_RANGES else 'physical')
    by = {c.name: c for c in CATALOGUE}
    assert by['series_resistance_ohm'].touches == ('pack_voltage',)
    assert set(by['battery_hysteresis'].touches) == {'pack_voltage', 'cell_temperature'}
    assert set(by['battery_resistance'].touches) == {'pack_voltage', 'cell_temperature'}


@pytest.mark.parametrize(
    ('name', 'value'),
    [('series_resistance_ohm', 0.08), ('voltage_gain', 1.015)],
)  # not the hysteresis: its voltage times the current is cell heat (5.24), see below
def test_a_voltage_only_cause_never_moves_the_temperature(tt, assen, assen_log, name, value):
    """Exactly the same temperature prediction, through the start SOC too, voltage changed."""
    ctx = Context(tt, assen_log, assen)
    from motorace.diagnosis.causes import nominal_effects

    nominal = nominal_effects(tt)
    before = predict(ctx, nominal, ['battery'])
    after = predict(ctx, {**nominal, name: value}, ['battery'])
    np.testing.assert_array_equal(
        after['cell_temperature'].predicted, before['cell_temperature'].predicted
    )
    change = after['pack_voltage'].predicted - before['pack_voltage'].predicted
    assert np.sqrt(np.nanmean(change**2)) > 0.2  # V: it does move the voltage (the start
    # SOC, fitted, takes up most of a voltage gain)


def test_the_hysteresis_heats_the_cells_as_5_24_says(tt, assen, assen_log):
    """Heat ``i (V − OCV)`` holds ``−i M1 h``: discharging drives h to −1, so a larger M1
    heats the cells by about ``i ΔM1`` per cell (as the synth pack does), not the voltage only."""
    from motorace.diagnosis.causes import nominal_effects

    ctx = Context(tt, assen_log, assen)
    nominal = nominal_effects(tt)
    before = predict(ctx, nominal, ['battery'])['cell_temperature'].predicted
    hot = {**nominal, 'battery_hysteresis': 0.09}
    after = predict(ctx, hot, ['battery'])['cell_temperature'].predicted
    rise = after - before
    assert np.nanmax(rise) > 0.1  # K on one Assen lap: the extra i·0.06 V per cell
    assert np.nanmean(rise[-100:]) > 0.0
    clean = synth_log(tt, assen, {'battery_hysteresis': 0.09}, laps=1, seed=41, imu_rate_hz=20.0)
    logged = clean['temperature_c'] - assen_log['temperature_c']  # the synth pack heats too
    assert np.nanmean(logged[-100:]) == pytest.approx(np.nanmean(rise[-100:]), rel=0.3)


def test_sensor_synth_reads_through_the_calibration(tt, assen):
    """+4 A and ×1.1 torque in the log, the truth untouched."""
    clean = synth_log(tt, assen, {}, laps=1, seed=3, imu_rate_hz=20.0)
    off = synth_log(
        tt, assen, {'current_offset_a': 4.0, 'torque_gain': 1.1}, laps=1, seed=3, imu_rate_hz=20.0
    )
    di = off['current_a'] - clean['current_a']
    assert np.nanmean(di) == pytest.approx(4.0, abs=0.05)
    busy = np.abs(clean['torque_nm']) > 50.0
    ratio = off['torque_nm'][busy] / clean['torque_nm'][busy]
    assert np.nanmedian(ratio) == pytest.approx(1.1, abs=0.01)
    np.testing.assert_allclose(off['voltage_v'], clean['voltage_v'], atol=1e-3)


def _written_log(tt, track, tmp_path, case: str, *, laps: int, seed: int):
    sensors = apply_effects(tt, {}).sensors
    sensors = dataclasses.replace(sensors, imu=dataclasses.replace(sensors.imu, rate_hz=20.0))
    clean, bag = tmp_path / 'clean.mcap', tmp_path / f'{case}.mcap'
    bike = apply_effects(tt, {}, sensors=sensors)
    synth_session(bike, track, clean, RideSpec(laps=laps, seed=seed))
    rewrite_battery(clean, bag, CASES[case][0])
    return load_log(bag)


@pytest.mark.parametrize('case', list(CASES))
def test_written_cases_are_named_alone(tt, assen, tmp_path, case):
    """The issue's three cases written into a real bag by independent code: the right cause
    (kind included), alone, within ±20 % (5 Mugello laps, more seeds: bench_diagnosis_written)."""
    _, cause, value = CASES[case]
    log = _written_log(tt, assen, tmp_path, case, laps=2, seed=52)
    result = diagnose(tt, log, track=assen)
    assert [c.cause for c in result.selected] == [cause], result.selected
    assert result.selected[0].parameters[cause] == pytest.approx(value, rel=0.2)
    expected_kind = 'sensor' if case == 'current_offset' else 'physical'
    assert result.selected[0].kind == expected_kind


def _unmapped_hill(track, peak: float = 0.03):
    """The course with a hill its file lacks: harmonics 4 and 7 of the lap, ``peak`` grade."""
    x = 2.0 * np.pi * np.asarray(track.s_m, dtype=float) / track.length_m
    extra = peak * (0.7 * np.sin(4 * x + 0.4) + 0.3 * np.sin(7 * x + 1.9))
    grad = track.gradient + extra
    ds = track.segment_lengths()
    elev = track.elevation_m[0] + np.concatenate([[0.0], np.cumsum(grad[:-1] * ds[:-1])])
    return dataclasses.replace(track, gradient=grad, elevation_m=elev, has_elevation=True)


def test_unmapped_hill_is_unexplained_acceleration_never_another_cause(tt, assen):
    log = synth_log(tt, _unmapped_hill(assen), {}, laps=2, seed=71, imu_rate_hz=20.0)
    result = diagnose(tt, log, track=assen)
    assert result.selected == []
    entry = {u['channel']: u for u in result.unexplained}['acceleration']
    assert entry['ratio_to_noise'] > 5.0
    assert 'worst_lap_span_m' in entry['where']


@pytest.mark.acceptance
@pytest.mark.slow
def test_unmapped_hill_over_seeds(tt, assen):
    """Unexplained on the acceleration channel and no cause named, in >= 90 % of 5 seeds."""
    ok = 0
    for seed in range(80, 85):
        log = synth_log(tt, _unmapped_hill(assen), {}, laps=2, seed=seed, imu_rate_hz=20.0)
        result = diagnose(tt, log, track=assen)
        unexplained = {u['channel'] for u in result.unexplained}
        ok += not result.selected and 'acceleration' in unexplained
    assert ok >= 0.9 * 5


def test_options_are_checked():
    from motorace.errors import DataError

    with pytest.raises(DataError, match='fit fraction'):
        DiagnoseOptions(fit_fraction=0.95).check()
