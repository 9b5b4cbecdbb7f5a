"""A DDS rehearsal whose pipeline falls behind the bike is measured and flagged invalid."""

import json

from motorace.cli import main


def test_a_rehearsal_that_lags_is_flagged_invalid(tmp_path, capsys):
    """Free pacing far faster than the nodes keep up: the lag is measured and flagged."""
    out = tmp_path / 'lagged.mcap'
    args = ['--track', 'assen', '--rate', '100', '--imu-rate', '100', '--pacing', 'free']
    code = main(['--json', 'rehearse', *args, '--unlimited', '--out', str(out)])
    result = json.loads(capsys.readouterr().out)
    assert code == 3
    assert result['valid'] is False
    lag = result['pipeline_lag']
    worst = max(lag[t]['p99_s'] or 0.0 for t in ('/lap/progress', '/battery/state', '/imu/cog'))
    assert worst > result['max_lag_s'] == 0.5
    assert any('pipeline lag' in v for v in result['violations'])
