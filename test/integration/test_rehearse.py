"""Closed loop: the planner keeps the virtual bike within its energy where flat out runs dry."""

import json
import math

import pytest

from motorace.cli import main
from motorace.io import bags
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.effects import apply_effects
from motorace.synth.live import LiveRide
from motorace.synth.session import RideSpec

pytestmark = pytest.mark.slow

LAPS, SOC = 2, 0.1  # 2.5 kWh for two 1.7 kWh laps of Assen: flat out cannot make it


def test_unlimited_rider_runs_out():
    """The same live ride without a planner (the physics the virtual_bike node runs)."""
    bike = apply_effects(load_vehicle('tt2018'), {})
    race = LiveRide(
        bike,
        load_track('assen'),
        RideSpec(laps=LAPS, seed=0, initial_state=bike.pack().initial_state(soc=SOC)),
    )
    t = 0.0
    while not race.finished:
        t += 5.0
        race.advance(t)
    laps = race.lap_table()
    assert len(laps) == LAPS
    assert laps[-1]['end_soc'] < 0.0  # ran out before the flag
    assert sum(row['energy_kwh'] for row in laps) > SOC * 25.3


def test_rehearsal_with_the_planner_finishes_within_limits(tmp_path, capsys):
    out, report = tmp_path / 'rehearsal.mcap', tmp_path / 'report'
    args = ['--track', 'assen', '--laps', str(LAPS), '--rate', '40', '--soc', str(SOC)]
    code = main(['--json', 'rehearse', *args, '--out', str(out), '--report', str(report)])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert result['planner']
    assert result['within_limits'] == {'energy': True, 'temperature': True}
    assert result['final_soc'] >= 0.0
    assert result['peak_cell_temp_c'] <= 73.0
    assert len(result['lap_summary']) == LAPS
    assert all(row['complete'] for row in result['lap_summary'])
    assert result['limits_received'] > 0
    # the planner made the bike lift: slower than a flat-out Assen lap (about 110 s)
    assert sum(row['lap_time_s'] for row in result['lap_summary']) > LAPS * 111.0
    assert math.isfinite(result['energy_kwh'])
    with bags.BagReader(out) as reader:
        topics = set(reader.topics) if hasattr(reader, 'topics') else None
        present = {m.topic for m in reader.raw_messages()}
    assert {'/imu/data_raw', '/battery/measured', '/strategy/torque_limit'} <= present
    assert {'/lap/progress', '/battery/state'} <= present
    assert topics is None or present <= topics
    assert (report / 'index.html').is_file()
    saved = json.loads((report / 'summary.json').read_text())
    # the report on this bike's limits: under the 73 °C cell limit and above the reserve
    limits = saved['battery_state']['limits']
    assert result['limit_crossings'] == limits
    assert (limits['cell_temp_c']['limit'], limits['cell_temp_c']['crossed']) == (73.0, False)
    assert limits['soc']['limit'] == pytest.approx(SOC * 0.05)  # the default --reserve
    soc = limits['soc']
    assert soc['crossed'] == (soc['worst']['value'] < soc['limit'])
    assert soc['worst']['value'] <= saved['battery_state']['final_soc']


@pytest.mark.timeout(1800)  # lock-step: a loaded machine slows the DDS run, never skews it
def test_inprocess_and_dds_rehearsals_agree_at_real_time(tmp_path, capsys):
    """Assen, one lap, combined strategy: the in-process loop is the DDS loop.

    Lock-step pacing (the pipeline's outputs and the planner's re-plans hold sim time) and
    the planner's intervals on sim time make the DDS answer independent of the rate and of
    the machine's load; the suite runs it at 20× (IMU 50 Hz, BMS 20 Hz: a quarter of the
    messages of 4×; the acceptance figure at ``--rate 1`` is measured by hand: identical).
    The timeout is the race's wall time on a machine so loaded it rides at 0.1× real time.
    """
    figures = {}
    for engine in ('inprocess', 'dds'):
        report = tmp_path / f'{engine}-report'
        args = ['--track', 'assen', '--rate', '20', '--engine', engine, '--report', str(report)]
        args += ['--timeout', '1500']
        code = main(['--json', 'rehearse', *args, '--out', str(tmp_path / f'{engine}.mcap')])
        result = json.loads(capsys.readouterr().out)
        assert code == 0, result['violations']
        assert result['valid']
        assert (report / 'index.html').is_file()
        figures[engine] = result
    a, b = figures['inprocess'], figures['dds']
    assert a['race_time_s'] == pytest.approx(b['race_time_s'], rel=0.005)
    assert a['energy_kwh'] == pytest.approx(b['energy_kwh'], rel=0.01)
    assert a['peak_cell_temp_c'] == pytest.approx(b['peak_cell_temp_c'], abs=0.5)
    assert b['pipeline_lag']['/lap/progress']['p99_s'] < 0.5
