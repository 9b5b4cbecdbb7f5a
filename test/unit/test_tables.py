"""``log export --to parquet|csv``: tables read back equal the bag; the sweep writes Parquet."""

import csv
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from motorace.cli import main
from motorace.io import bags, emoto

EXCERPT = Path(__file__).resolve().parents[1] / 'data' / 'emoto' / 'kiro_4_excerpt.txt'


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    out = tmp_path_factory.mktemp('bag') / 'excerpt.mcap'
    emoto.import_emoto(EXCERPT, out)
    return out


def _export(bag, out, fmt, capsys):
    assert main(['--json', 'log', 'export', str(bag), '--to', fmt, str(out)]) == 0
    return json.loads(capsys.readouterr().out)


def test_parquet_round_trips_the_bag(bag, tmp_path, capsys):
    out = tmp_path / 'tables'
    report = _export(bag, out, 'parquet', capsys)
    index = json.loads((out / 'tables.json').read_text())
    with bags.BagReader(bag) as reader:
        assert set(report['tables']) == set(reader.topics)
        battery = bags.read_series(reader, '/battery/measured')
        motor = bags.read_series(reader, '/motor/state')
        fixes = bags.read_series(reader, '/gps/fix')
    table = pq.read_table(out / 'battery__measured.parquet')
    assert table.schema.field('log_time_ns').type == 'int64'
    assert table.schema.field('voltage_v').metadata == {b'unit': b'V'}
    t = table.to_pydict()
    np.testing.assert_array_equal(t['log_time_ns'], battery.log_time_ns)
    np.testing.assert_array_equal(t['stamp_ns'], battery.stamp_ns)
    np.testing.assert_array_equal(t['voltage_v'], battery.voltage_v)
    np.testing.assert_array_equal(t['current_a'], battery.current_a)
    cells = np.array([t[f'cell_voltage_v_{k}'] for k in range(29)]).T
    np.testing.assert_array_equal(cells, np.asarray(battery.cell_voltage_v, dtype=np.float32))
    m = pq.read_table(out / 'motor__state.parquet').to_pydict()
    np.testing.assert_array_equal(m['velocity_rad_s_motor'], motor.velocity[:, 0])
    np.testing.assert_array_equal(m['effort_nm_motor'], motor.effort[:, 0])
    g = pq.read_table(out / 'gps__fix.parquet').to_pydict()
    np.testing.assert_array_equal(g['latitude_deg'], fixes.latitude_deg)
    ctrl = pq.read_table(out / 'emoto__controller.parquet').column_names
    assert set(emoto.CONTROLLER_LABELS) <= set(ctrl)
    assert index['tables']['/battery/measured']['columns']['voltage_v'] == 'V'
    assert index['tables']['/battery/measured']['rows'] == len(battery.voltage_v)


def test_csv_is_exact_and_an_export_is_not_overwritten(bag, tmp_path, capsys):
    out = tmp_path / 'csv'
    _export(bag, out, 'csv', capsys)
    with (out / 'battery__measured.csv').open() as fh:
        rows = list(csv.DictReader(fh))
    with bags.BagReader(bag) as reader:
        battery = bags.read_series(reader, '/battery/measured')
    assert [int(r['stamp_ns']) for r in rows] == list(battery.stamp_ns)
    assert [float(r['voltage_v']) for r in rows] == list(battery.voltage_v)
    assert main(['log', 'export', str(bag), '--to', 'csv', str(out)]) == 2
    assert 'exists already' in capsys.readouterr().err
    assert main(['log', 'export', str(bag), '--to', 'parquet', str(out), '--force']) == 0


def test_the_sweep_writes_parquet(tmp_path, capsys):
    out = tmp_path / 'sweep.parquet'
    argv = ['--json', 'sweep', '--vehicle', 'tt2018', '--track', 'assen', '--workers', '1']
    argv += ['--vary', 'mass_kg=300,380', '--out', str(out), '--cache-dir', str(tmp_path)]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    table = pq.read_table(out).to_pydict()
    assert table['mass_kg'] == [300.0, 380.0]
    assert result['points'] == 2
    assert table['lap_time_s'][0] < table['lap_time_s'][1]  # the lighter bike laps faster
