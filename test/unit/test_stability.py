"""Sharp (1971) two-frame model: Whipple limit, Sharp's published table, thesis Figs 3.13/3.14."""

import dataclasses
import math

import numpy as np
import pytest
import yaml

from motorace.config import build, load_params
from motorace.errors import ConfigError, ModelError
from motorace.model import stability as st
from motorace.resources import params_dir

FT = 0.3048
# Sharp (1971) Tables 1-3 case 1 (spec tyre-and-stability-data.md §2): u ft/s -> roots
SHARP_SPEEDS_FTPS = np.array([10, 20, 30, 50, 70, 100, 130, 160.0])
SHARP_CAPSIZE = [-3.56, -2.83, -0.13, 0.08, 0.08, 0.07, 0.05, 0.04]
SHARP_WEAVE = [2.01 + 1.63j, -0.18 + 2.09j, -3.36 + 4.56j, -6.59 + 11.4j, -3.97 + 16.8j,
               -1.82 + 19.2j, -1.13 + 20.4j, -0.96 + 21.2j]  # fmt: skip
SHARP_WOBBLE = [-5.20 + 55.7j, -5.91 + 55.8j, -6.42 + 55.5j, -6.52 + 54.6j, -5.70 + 54.0j,
                -3.94 + 54.3j, -2.24 + 55.6j, -0.82 + 57.5j]  # fmt: skip
SPEEDS = np.linspace(1.0, 70.0, 277)  # 0.25 m/s


def _set(name, **changes):
    params = load_params(st.StabilitySet, 'stability', name).sharp71
    return dataclasses.replace(params, **changes)


def _table(params):
    return st.mode_table(st.linearise(st.from_sharp71(params)), SPEEDS)


@pytest.fixture(scope='module')
def sharp():
    return _table(_set('sharp1971'))


def _at(table, name, speeds_mps):
    lam = table.modes[name]
    u = table.speeds_mps
    return np.interp(speeds_mps, u, lam.real) + 1j * np.interp(speeds_mps, u, lam.imag)


# --- rigid-tyre limit: Meijaard et al. (2007) Whipple benchmark, Table 2 -----------------


def _whipple(stiffness=1e7, relaxation=1e-4):
    def body(m, x, z, inertia, front):
        return st.Body(mass_kg=m, com_m=(x, 0.0, z), inertia_kgm2=inertia, front=front)

    def wheel(x, r, spin):
        return st.Wheel(
            centre_m=(x, 0.0, -r),
            radius_m=r,
            spin_inertia_kgm2=spin,
            cornering_npr=stiffness,
            camber_npr=0.0,
            relaxation_m=relaxation,
        )

    diag = lambda a, b: ((a, 0, 0), (0, b, 0), (0, 0, a))  # noqa: E731
    return st.TwoFrameModel(
        bodies=(
            body(85.0, 0.3, -0.9, ((9.2, 0, 2.4), (0, 11, 0), (2.4, 0, 2.8)), False),
            body(2.0, 0.0, -0.3, diag(0.0603, 0.12), False),
            body(
                4.0,
                0.9,
                -0.7,
                ((0.05892, 0, -0.00756), (0, 0.06, 0), (-0.00756, 0, 0.00708)),
                True,
            ),
            body(3.0, 1.02, -0.35, diag(0.1405, 0.28), True),
        ),
        rear=wheel(0.0, 0.3, 0.12),
        front=wheel(1.02, 0.35, 0.28),
        axis_point_m=(1.02 + 0.08, 0.0, 0.0),
        caster_rad=math.pi / 10,
        steer_damping_nmsprad=0.0,
    )


WHIPPLE = {  # v: (capsize, weave, castering)
    1: (-3.13423125066578, 3.52696170990070 + 0.8077402751993j, -7.11008014637442),
    3: (-2.63366137253667, 1.70675605663975 + 2.31582447384325j, -10.35101467245920),
    5: (-0.32286642900409, -0.77534188219585 + 4.46486771378823j, -14.07838969279822),
    7: (0.10268170574766, -2.13875644258362 + 7.19525913329805j, -18.15788466125262),
    10: (0.16105338653172, -3.72016840437287 + 10.90681139476287j, -24.62459635017404),
}


@pytest.fixture(scope='module')
def whipple():
    return st.linearise(_whipple())


def test_whipple_stiffness_and_gyroscopic_terms_are_the_benchmark_ones(whipple):
    # g K0 of Meijaard et al. (2007) for (φ, δ): gravity with the contact constraint
    k0 = 9.81 * np.array([[-80.95, -2.59951685249872], [-2.59951685249872, -0.80329488458618]])
    np.testing.assert_allclose(whipple.stiffness[2:, 2:], k0, rtol=1e-6)
    assert whipple.mass[2, 2] == pytest.approx(80.81722, rel=1e-6)
    # yaw-rate/roll gyroscopic coupling per unit speed: −Σ i_spin / R
    assert whipple.gyro[1, 2] == pytest.approx(-(0.12 / 0.3 + 0.28 / 0.35), rel=1e-6)


@pytest.mark.parametrize('speed', sorted(WHIPPLE))
def test_rigid_tyre_limit_is_the_whipple_benchmark(whipple, speed):
    roots = np.linalg.eigvals(st.state_matrices(whipple, [speed])[0])
    slow = roots[np.abs(roots) < 60.0]  # the tyre lags are ~u/σ, C/(m u) away
    for expected in WHIPPLE[speed]:
        assert np.min(np.abs(slow - expected)) < 2e-3 * max(1.0, abs(expected))


def test_whipple_self_stable_speed_range(whipple):
    u = np.linspace(3.5, 7.0, 71)
    table = st.mode_table(whipple, u, seed_speed_mps=5.0)
    weave, capsize = table.modes['weave'].real, table.modes['capsize'].real
    assert st.crossing_speeds(u, weave) == [pytest.approx(4.29238, abs=3e-3)]
    assert st.crossing_speeds(u, capsize) == [pytest.approx(6.02426, abs=3e-3)]


def test_heading_and_position_drop_out(whipple):
    # Sharp's v = ẏ − uψ reduction needs: no y/ψ stiffness, no ẏ gyroscopics, and the
    # slip from heading equal and opposite to the slip from lateral velocity.
    assert np.abs(whipple.stiffness[:, :2]).max() < 1e-6
    assert np.abs(whipple.gyro[:, 0]).max() < 1e-9
    np.testing.assert_allclose(whipple.slip_shift[:, 1], -whipple.contact_jac[:, 0], atol=1e-8)
    np.testing.assert_allclose(whipple.slip_shift[:, 0], 0.0, atol=1e-8)


# --- Sharp (1971): published standard machine ------------------------------------------


def test_static_front_load_matches_the_published_z_f():
    for name in ('sharp1971', 'tt2018'):
        params = _set(name)
        lin = st.linearise(st.from_sharp71(params))
        assert lin.front_load_n == pytest.approx(-params.z_f_n, rel=0.005), name


def test_sharp_weave_and_wobble_match_the_published_table(sharp):
    u = SHARP_SPEEDS_FTPS * FT
    for name, published in (('weave', SHARP_WEAVE), ('wobble', SHARP_WOBBLE)):
        ours, ref = _at(sharp, name, u), np.array(published)
        np.testing.assert_allclose(ours.imag, ref.imag, rtol=0.01, err_msg=name)  # frequency
        np.testing.assert_allclose(ours.real, ref.real, atol=0.02, err_msg=name)  # damping
    np.testing.assert_allclose(_at(sharp, 'capsize', u).real, SHARP_CAPSIZE, atol=0.03)


def test_sharp_weave_decays_fastest_where_the_table_says(sharp):
    # vertex of the parabola through Sharp's 30/50/70 ft/s weave real parts
    coef = np.polyfit(SHARP_SPEEDS_FTPS[2:5] * FT, np.real(SHARP_WEAVE[2:5]), 2)
    published = -coef[1] / (2 * coef[0])
    ours = st.extremum_speed(sharp.speeds_mps, sharp.modes['weave'].real)
    assert ours == pytest.approx(published, rel=0.05)
    # damping ratio falls steadily above that: least damped at the top of the table
    zeta = sharp.damping_ratio('weave')
    band = (SPEEDS > 25.0) & (SPEEDS <= 160 * FT)
    assert np.argmin(zeta[band]) == band.sum() - 1


def test_sharp_stability_changes_are_where_the_literature_says(sharp):
    # weave stable from just below 20 ft/s; capsize unstable above ~35 ft/s (between the
    # 30 and 50 ft/s table entries) and mildly divergent (< 0.1 1/s) above
    (weave_on,) = st.crossing_speeds(SPEEDS, sharp.modes['weave'].real)
    (capsize_off,) = st.crossing_speeds(SPEEDS, sharp.modes['capsize'].real)
    assert 15 * FT < weave_on < 20 * FT
    assert 30 * FT < capsize_off < 50 * FT
    assert capsize_off == pytest.approx(35 * FT, rel=0.05)
    assert sharp.modes['capsize'].real[SPEEDS > 15.0].max() < 0.1
    assert np.all(sharp.frequency_hz('wobble')[SPEEDS < 50.0] == pytest.approx(8.8, abs=0.4))


# --- thesis Fig. 3.13 / 3.14: Nottingham machine against Sharp's ------------------------


def _wobble_gap(a, b, band):
    return float(np.sqrt(np.mean((a.modes['wobble'].real - b.modes['wobble'].real)[band] ** 2)))


@pytest.mark.parametrize('i_ry', [0.90, 1.364 - 83 / 18 * 0.0233])
def test_uon_wobble_is_more_damped_weave_and_capsize_change_little(sharp, i_ry):
    # i_ry + λi: 1.007 as reflected here, or Appendix B's lumped 1.364 (the split is unknown)
    uon = _table(_set('tt2018', i_ry_kgm2=i_ry))
    high = SPEEDS >= 20.0
    gap = sharp.modes['wobble'].real - uon.modes['wobble'].real
    assert np.all(gap[high] > 0.0)
    assert np.all(gap[SPEEDS >= 30.0] > 1.5)
    assert np.all(uon.modes['wobble'].real[high] < 0.0)  # Sharp's wobble goes unstable
    assert np.any(sharp.modes['wobble'].real[high] > 0.0)
    # weave: same shape, frequencies within 10 % and decay rates within 1 1/s at speed
    np.testing.assert_allclose(uon.frequency_hz('weave')[high], sharp.frequency_hz('weave')[high],
                               rtol=0.10)  # fmt: skip
    assert np.abs(uon.modes['weave'].real - sharp.modes['weave'].real)[SPEEDS >= 25].max() < 1.0
    # capsize: within 0.2 1/s above 20 m/s, better damped in the 10-20 m/s band
    fast = SPEEDS >= 20.0
    assert np.abs(uon.modes['capsize'].real - sharp.modes['capsize'].real)[fast].max() < 0.2
    band = (SPEEDS >= 10.0) & (SPEEDS <= 20.0)
    assert np.all(uon.modes['capsize'].real[band] < sharp.modes['capsize'].real[band])


@pytest.mark.parametrize('i_fx', [0.3, 0.54, 1.2])
def test_sharp_front_end_removes_most_of_the_wobble_difference(sharp, i_fx):
    # I_fx of the UoN set is an estimate: the Fig. 3.14 conclusion must not hinge on it
    uon = _table(_set('tt2018', i_fx_kgm2=i_fx))
    hybrid = _table(st.swap_front_end(_set('tt2018', i_fx_kgm2=i_fx), _set('sharp1971')))
    band = SPEEDS >= 10.0
    assert _wobble_gap(hybrid, sharp, band) < 0.5 * _wobble_gap(uon, sharp, band)


def test_swapping_the_front_end_keeps_the_wheelbase():
    uon, sharp = _set('tt2018'), _set('sharp1971')
    hybrid = st.swap_front_end(uon, sharp)
    assert hybrid.wheelbase_m == pytest.approx(uon.wheelbase_m, abs=1e-12)
    assert (hybrid.caster_rad, hybrid.m_f_kg, hybrid.i_fy_kgm2) == (0.4715, sharp.m_f_kg, 0.7186)
    assert hybrid.m_r_kg == uon.m_r_kg


def test_appendix_b_geometry_is_consistent():
    # b + l with l = (a − t) sec ε reproduces Appendix B's l = 0.7537 m and 1.42 m wheelbase
    assert _set('tt2018').wheelbase_m == pytest.approx(0.6663 + 0.7537, abs=0.002)


def test_rotor_spin_reflects_with_the_speed_ratio_into_the_gyroscopic_terms():
    uon = _set('tt2018')
    assert uon.rear_spin_inertia_kgm2 == pytest.approx(0.90 + 83 / 18 * 0.0233, rel=1e-5)
    bare = dataclasses.replace(uon, engine_inertia_kgm2=0.0)
    g_with = st.linearise(st.from_sharp71(uon)).gyro[1, 2]
    g_bare = st.linearise(st.from_sharp71(bare)).gyro[1, 2]
    assert g_with - g_bare == pytest.approx(-83 / 18 * 0.0233 / uon.r_r_m, rel=1e-5)


def test_state_matrices_reject_non_positive_speed():
    lin = st.linearise(st.from_sharp71(_set('sharp1971')))
    with pytest.raises(ModelError, match='speeds'):
        st.state_matrices(lin, [0.0, 5.0])
    assert st.state_matrices(lin, np.array([5.0, 10.0])).shape == (2, 8, 8)


def test_stability_file_errors_name_the_key(tmp_path):
    data = yaml.safe_load((params_dir() / 'stability' / 'tt2018.yaml').read_text())
    data['sharp71']['caster_deg'] = 24.0
    with pytest.raises(ConfigError, match=r'sharp71\.caster_deg: unknown key'):
        build(st.StabilitySet, data, 'bike.yaml')
    data['sharp71'].pop('caster_deg')
    data['sharp71']['m_f_kg'] = -1.0
    with pytest.raises(ConfigError, match=r'bike\.yaml: sharp71\.m_f_kg'):
        build(st.StabilitySet, data, 'bike.yaml')
