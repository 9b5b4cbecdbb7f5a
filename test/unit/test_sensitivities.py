"""Design sensitivities: signs, physics cross-checks and the CLI (Assen, energy strategy)."""

from __future__ import annotations

import json

import pytest

from motorace.strategy.sensitivities import (
    Sensitivity,
    driveline_efficiency_pct,
    sensitivities,
    winglet_break_even,
)
from motorace.strategy.strategies import PlanSettings, make_plan


@pytest.fixture(scope='module')
def vehicle():
    from motorace.io.params import load_vehicle

    return load_vehicle('tt2018')


@pytest.fixture(scope='module')
def rows(vehicle):
    from motorace.io.tracks import load_track

    plan = make_plan(vehicle, load_track('assen'), 'energy', PlanSettings(energy_kwh=1.3))
    return {r.name: r for r in sensitivities(plan)}


def test_chain_efficiency_in_renold_range(vehicle):
    # thesis 5.4: realistic chain efficiency 98.4-98.9 % (motor mechanical losses excluded
    # from this torque ratio only if they are not applied at the shaft: allow a little more)
    assert 97.8 <= driveline_efficiency_pct(vehicle) <= 99.2


@pytest.mark.slow
def test_signs_and_magnitudes(rows):
    assert rows['mass'].value > 0.0  # heavier is slower
    assert rows['rotor_inertia'].value > 0.0
    assert rows['cd_a'].value > 0.0
    assert rows['energy'].value < 0.0  # more energy is faster
    assert rows['driveline_efficiency'].value < 0.0
    assert rows['cl_a'].value <= 0.0  # downforce helps (a little) in the corners
    # rotor inertia acts through m_eq = m + I (N2/N1)^2 / R^2: per kg·m² it is 176.6 kg of
    # accelerated mass; it weighs more than that against real mass because tyre-limited
    # traction and braking scale with mass (mass-neutral) but not with inertia
    # (TT: 39.6 / 0.144 = 275; thesis 48.8 / 0.139-0.261 = 187-351)
    ratio = rows['rotor_inertia'].value / rows['mass'].value
    equivalent = (83.0 / 18.0) ** 2 / 0.347**2
    assert 0.8 * equivalent < ratio < 3.0 * equivalent
    # Assen is 4.5 km: the TT's 0.1-0.4 s/kg (60 km) scales to ~0.007-0.03 s/kg here
    assert 0.005 < rows['mass'].value < 0.05
    ld = winglet_break_even(list(rows.values()))
    assert ld is None or ld > 1.0


def test_break_even_known_answer():
    def row(name, value):
        return Sensitivity(
            name=name,
            unit='',
            value=value,
            step=1.0,
            lap_time_minus_s=0.0,
            lap_time_plus_s=0.0,
            thesis=(),
        )

    assert winglet_break_even([row('cd_a', 0.22), row('cl_a', -0.0078)]) == pytest.approx(
        28.2, abs=0.1
    )
    assert winglet_break_even([row('cd_a', 0.22), row('cl_a', 0.001)]) is None


def test_cli_json_and_table(capsys):
    from motorace.cli import main

    argv = [
        'sensitivities',
        '--vehicle',
        'tt2018',
        '--track',
        'assen',
        '--energy-kwh',
        '1.3',
        '--workers',
        '1',
    ]
    assert main(['--json', *argv, '--only', 'cd_a']) == 0
    result = json.loads(capsys.readouterr().out)
    assert [r['name'] for r in result['sensitivities']] == ['cd_a']
    assert result['sensitivities'][0]['value'] > 0.0
    assert result['winglet_break_even_l_over_d'] is None
    assert main([*argv, '--only', 'weight']) == 2
    assert 'weight' in capsys.readouterr().err
