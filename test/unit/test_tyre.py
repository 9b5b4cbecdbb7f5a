"""Magic Formula motorcycle tyres against the published Evangelou / de Vries & Pacejka sets."""

import dataclasses
import math

import numpy as np
import pytest
import yaml

from motorace.config import available
from motorace.errors import ConfigError, ModelError
from motorace.io.params import load_vehicle
from motorace.model.tyre import Tyre, load_tyre_coefficients, tyres_of
from motorace.resources import params_dir


def _unscaled(name: str, radius: float = 0.3) -> Tyre:
    coeffs = load_tyre_coefficients(name)
    return Tyre(coeffs=coeffs, lambda_mu_x=1.0, lambda_mu_y=1.0, radius_m=radius)


FRONT = _unscaled('mf_120_70_17')
REAR = _unscaled('mf_180_55_17', 0.347)


def test_shipped_sets_cite_their_source():
    assert {'mf_120_70_17', 'mf_180_55_17'} <= set(available('tyres'))
    for name in ('mf_120_70_17', 'mf_180_55_17'):
        text = (params_dir() / 'tyres' / f'{name}.yaml').read_text()
        assert 'Evangelou' in text
        assert 'de Vries & Pacejka' in text


@pytest.mark.parametrize(
    ('tyre', 'kx', 'ky', 'kg', 'mu_x'),
    [(FRONT, 28533.0, 18359.0, 766.0, 1.3806), (REAR, 41502.0, 21487.0, 728.0, 1.3548)],
)
def test_stiffnesses_and_peaks_at_nominal_load_match_the_derived_table(tyre, kx, ky, kg, mu_x):
    # tyre-and-stability-data.md §1, derived at Fz0, γ = 0
    fz0 = tyre.coeffs.fz0_n
    eps = 1e-7
    assert tyre.fx0(eps, fz0) / eps == pytest.approx(kx, rel=1e-3)
    assert tyre.fy0(eps, 0.0, fz0) / eps == pytest.approx(ky, rel=1e-3)
    assert tyre.fy0(0.0, eps, fz0) / eps == pytest.approx(kg, rel=1e-3)
    kappa = np.linspace(-0.6, 0.6, 24001)
    fx = tyre.fx0(kappa, fz0)
    assert fx.max() / fz0 == pytest.approx(mu_x, rel=1e-6)
    assert -fx.min() / fz0 == pytest.approx(mu_x, rel=1e-6)
    assert tyre.kappa_peak(fz0) == pytest.approx(kappa[fx.argmax()], abs=1e-4)
    assert tyre.kappa_peak(fz0, braking=True) == pytest.approx(kappa[fx.argmin()], abs=1e-4)
    # lateral peak μy = 1.3 is reached with camber (4.2), at the computed peak slip
    alpha = np.linspace(-0.4, 0.4, 16001)
    fy = tyre.fy0(alpha, 0.7, fz0)
    assert fy.max() / fz0 == pytest.approx(1.3, rel=1e-6)
    assert tyre.alpha_peak(0.7, fz0) == pytest.approx(alpha[fy.argmax()], abs=1e-4)


def test_load_sensitivity_and_friction_modifiers():
    fz0 = REAR.coeffs.fz0_n
    # μx = pDx1 + pDx2 dfz: at twice the nominal load dfz = 1
    assert REAR.mu_x(2 * fz0) == pytest.approx(1.3548 - 0.060295)
    assert REAR.mu_x(3 * fz0) < REAR.mu_x(2 * fz0) < REAR.mu_x(fz0)
    scaled = dataclasses.replace(REAR, lambda_mu_x=0.8, lambda_mu_y=0.9)
    kappa = np.linspace(0.0, 0.5, 5001)
    peak = scaled.fx0(kappa, fz0).max()
    assert peak == pytest.approx(0.8 * 1.3548 * fz0, rel=1e-6)
    assert scaled.mu_y(fz0, 0.5) == pytest.approx(0.9 * 1.3)


def test_mirror_symmetry_and_unloaded_tyre():
    alpha = np.array([0.01, 0.05, 0.2])
    gamma = np.array([0.1, 0.5, 0.9])
    assert np.allclose(FRONT.fy0(-alpha, -gamma, 1500.0), -FRONT.fy0(alpha, gamma, 1500.0))
    assert np.all(FRONT.fx0([0.1, -0.1], [0.0, -10.0]) == 0.0)
    assert np.all(FRONT.fy0(0.1, 0.5, [0.0, -10.0]) == 0.0)


def test_combined_slip_weights_reduce_forces():
    fz = 1600.0
    fx0 = REAR.fx0(0.08, fz)
    fy0 = REAR.fy0(0.05, 0.4, fz)
    fx, fy = REAR.combined(0.08, 0.0, 0.4, fz)
    assert fx == pytest.approx(fx0)
    fx, fy = REAR.combined(0.0, 0.05, 0.4, fz)
    assert fy == pytest.approx(fy0)
    fx, fy = REAR.combined(0.08, [0.02, 0.05, 0.1], 0.4, fz)
    assert np.all(np.diff(fx) < 0.0)
    assert np.all(fx < fx0)
    assert REAR.combined(0.08, 0.05, 0.4, fz)[1] < fy0


def test_slip_inverses_round_trip():
    fz = np.array([800.0, 1600.0, 3000.0])
    kappa = np.array([0.02, -0.05, 0.07])
    fx = REAR.fx0(kappa, fz)
    assert np.allclose(REAR.kappa_for_force(fx, fz), kappa, atol=1e-9)
    alpha = np.array([0.01, 0.03, -0.02])
    gamma = np.array([0.2, 0.6, 0.8])
    fy = FRONT.fy0(alpha, gamma, fz)
    assert np.allclose(FRONT.alpha_for_force(fy, gamma, fz), alpha, atol=1e-9)


def test_rolling_radius_with_lean_and_load():
    # (4.4–4.5) by hand: R0 − Rc (1 − cos φ) − Fz/(K cos φ)
    phi, fz = 0.8, 2000.0
    expected = 0.347 - 0.09 * (1.0 - math.cos(phi)) - fz / (140000.0 * math.cos(phi))
    assert REAR.rolling_radius(phi, fz) == pytest.approx(expected, rel=1e-12)
    assert REAR.rolling_radius(0.0, 0.0) == pytest.approx(0.347)
    assert expected == pytest.approx(0.347 - 0.0273 - 0.0205, abs=1e-4)


def test_rolling_resistance():
    c = REAR.coeffs
    fz = 2000.0
    at_v0 = fz * (c.q_sy1 + c.q_sy3 + c.q_sy4)
    assert REAR.rolling_resistance(c.v0_mps, fz) == pytest.approx(at_v0)
    frr = REAR.rolling_resistance([0.0, 20.0, 40.0, 70.0], fz)
    assert frr[0] == pytest.approx(0.010 * fz)
    assert np.all(np.diff(frr) > 0.0)
    assert 0.015 < frr[-1] / fz < 0.025


def test_vehicle_tyres_carry_the_tt_friction_modifiers():
    front, rear = tyres_of(load_vehicle('tt2018').tyres)
    assert (front.lambda_mu_x, front.lambda_mu_y) == (0.8, 0.9)
    assert rear.coeffs.name == 'mf_180_55_17'
    assert rear.radius_m == 0.347


def test_missing_coefficient_is_a_clear_error(tmp_path):
    data = yaml.safe_load((params_dir() / 'tyres' / 'mf_180_55_17.yaml').read_text())
    del data['p_dx1']
    path = tmp_path / 'bad_tyre.yaml'
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r'bad_tyre\.yaml: p_dx1: missing required key'):
        load_tyre_coefficients(str(path))


@pytest.mark.parametrize('speed', [-1.0, float('nan')])
def test_bad_speed_is_rejected(speed):
    with pytest.raises(ModelError, match='v_mps'):
        REAR.rolling_resistance(speed, 1000.0)
