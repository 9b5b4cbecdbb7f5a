"""motorace campaign: the draw, the score and the verdict (known answers; no race ridden)."""

from __future__ import annotations

import argparse

import pytest

from motorace.closedloop.campaign import CAMPAIGN_EFFECTS, Setting, draw_runs, score, summarize
from motorace.commands.campaign import parse_setting
from motorace.errors import UsageError
from motorace.model.effects import EFFECTS


def test_draw_is_seeded_within_the_ranges_and_covers_every_effect():
    settings = (Setting(track='assen', laps=2, initial_soc=0.15), Setting(track='jerez'))
    runs = draw_runs(32, settings, seed=7)
    assert runs == draw_runs(32, settings, seed=7)
    assert runs != draw_runs(32, settings, seed=8)
    names = {e.split('=')[0] for r in runs for e in r.effects}
    assert names == set(CAMPAIGN_EFFECTS)
    for r in runs:
        for item in r.effects:
            name, value = item.split('=')
            assert EFFECTS[name].low <= float(value) <= EFFECTS[name].high
    assert {r.setting for r in runs} == set(settings)
    assert any(len(r.effects) == 2 for r in runs)
    assert runs[0].label == runs[0].effects[0].split('=')[0] or '+' in runs[0].label
    with pytest.raises(UsageError):
        draw_runs(3, settings, effects=('no_such_effect',))


def _row(**kw):
    row = {'label': 'aero_drag', 'finished': True, 'replans': 3, 'race_time_s': 103.0,
           'nominal_race_time_s': 102.0, 'nominal_plan_time_s': 100.0, 'oracle_time_s': 100.5,
           'peak_cell_temp_c': 73.2, 'final_soc': 0.01}  # fmt: skip
    return {**row, **kw}


def test_score_takes_the_race_overhead_out_of_the_regret():
    s = score(_row(), limit_c=73.0, reserve_soc=0.0075)
    # overhead 2 s: (103 − 2 − 100.5) / 100.5
    assert s['regret'] == pytest.approx(0.5 / 100.5, abs=1e-5)
    assert s['overshoot_c'] == pytest.approx(0.2)
    assert s['soc_short'] == pytest.approx(-0.0025)


def test_summary_per_effect_and_the_verdict():
    rows = [{**_row(), **score(_row(), limit_c=73.0, reserve_soc=0.0)} for _ in range(19)]
    hot = _row(label='aero_drag+tyre_grip', peak_cell_temp_c=74.0)
    rows.append({**hot, **score(hot, limit_c=73.0, reserve_soc=0.0)})
    out = summarize(rows)
    assert out['all']['runs'] == 20
    assert out['all']['overshoot_ok_share'] == pytest.approx(0.95)
    assert out['by_effect']['tyre_grip']['runs'] == 1
    assert out['by_effect']['aero_drag']['worst_overshoot_c'] == pytest.approx(1.0)
    assert out['accepted']
    short = _row(final_soc=-0.01)
    rows.append({**short, **score(short, limit_c=73.0, reserve_soc=0.0)})
    assert not summarize(rows)['accepted']
    assert not summarize([])['accepted']


def test_setting_syntax():
    assert parse_setting('assen:2:0.15:30') == Setting(
        track='assen', laps=2, initial_soc=0.15, initial_cell_temp_c=30.0
    )
    assert parse_setting('jerez') == Setting(track='jerez')
    for bad in ('assen:0', 'assen:1:1.5', 'assen:x', 'a:1:1:25:9'):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_setting(bad)
