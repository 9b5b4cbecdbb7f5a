"""Compiled kernels (motorace.model.kernels) against their reference implementations.

The lap passes are compared bit for bit (same IEEE operations in the same order; 1e-12
relative allowed for libm's asin between builds), whole laps to 1e-9 relative: the battery
scan is the recursion itself where the reference is its closed form (cumulative products
and sums, rounding of order n·eps of the signal's scale), and full mode feeds the pack
voltage back into the passes. Each kernel compiles once per session (module fixtures); a
cold numba cache costs a few seconds once.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model import kernels
from motorace.model import lapsim as ls
from motorace.model.battery import ltv_filter
from motorace.model.ggv import rear_slip
from motorace.model.lapsim import LapOptions, LapSimulator
from motorace.model.rider import RiderParams

pytest.importorskip('numba')

RTOL = 1e-9
_RIDER = RiderParams(brake_utilisation=0.85, liftoff_s=0.8, throttle_pickup_s=0.5)


@pytest.fixture(autouse=True)
def _kernels_on(monkeypatch: pytest.MonkeyPatch) -> None:
    """The kernels at any size (``auto`` leaves short courses to the reference)."""
    monkeypatch.setenv(kernels.ENV_VAR, 'compiled')


@pytest.fixture(scope='module')
def sim() -> LapSimulator:
    return LapSimulator(load_vehicle('tt2018'))


@pytest.fixture(scope='module')
def tracks() -> dict:
    return {name: load_track(name) for name in ('assen', 'pikes_peak')}


def _reference(monkeypatch: pytest.MonkeyPatch, run):
    with monkeypatch.context() as m:
        m.setenv(kernels.ENV_VAR, 'reference')
        assert kernels.compiled() is None
        return run()


def _course(sim: LapSimulator, track, opts: LapOptions):
    air, ggv, tab = sim._in_air(track, opts.conditions)
    rider = sim.vehicle.rider if opts.rider is None else opts.rider
    return tab, ls._course(track, opts, tab, ggv, air, rider)


@pytest.mark.parametrize('track_name', ['assen', 'pikes_peak'])
@pytest.mark.parametrize('rider', [None, _RIDER], ids=['default', 'rider'])
def test_passes_are_bit_identical(sim, tracks, monkeypatch, track_name, rider):
    """Backward and forward pass (fast and full bus, penalty) equal the Python reference."""
    assert kernels.compiled() is not None
    tab, c = _course(sim, tracks[track_name], LapOptions(rider=rider))
    n = c.s.size
    bus = np.linspace(560.0, 640.0, n)  # a sagging pack: the full-mode table is used

    def passes():
        vb = ls._backward(tab, c, 30.0)
        out = [vb]
        for vdc, penalty in ((None, None), (bus, None), (bus, n // 2)):
            out.extend(ls._forward(tab, c, vb, 20.0, vdc, penalty, 5.0))
        return [np.asarray(x, dtype=float) for x in out]

    compiled, reference = passes(), _reference(monkeypatch, passes)
    for got, want in zip(compiled, reference, strict=True):
        np.testing.assert_array_equal(got, want)
    labels = reference[3::3]
    assert all(len(np.unique(lab)) >= 4 for lab in labels)  # motor, tyre, part, braking ...


@pytest.mark.parametrize('mode', ['fast', 'full'])
@pytest.mark.parametrize('track_name', ['assen', 'pikes_peak'])
def test_laps_agree_with_the_reference(sim, tracks, monkeypatch, mode, track_name):
    """Whole laps, battery along them included, to 1e-9 relative (see the module note)."""
    track = tracks[track_name]
    laps = 2 if track.closed else 1
    opts = LapOptions(mode=mode, laps=laps)
    got = sim.simulate(track, opts)
    want = _reference(monkeypatch, lambda: sim.simulate(track, opts))
    assert got.iterations == want.iterations
    np.testing.assert_array_equal(got.limit, want.limit)
    for name in ('v_mps', 't_s', 'drive_force_n', 'battery_power_w', 'pack_voltage_v', 'soc'):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=RTOL, atol=0)
    np.testing.assert_allclose(got.t_cell_c, want.t_cell_c, rtol=RTOL)
    assert got.energy_kwh == pytest.approx(want.energy_kwh, rel=RTOL)


def test_ltv_scan_agrees_with_the_closed_form(monkeypatch):
    """The compiled recursion and the closed form, slow and fast decays, a sign change."""
    rng = np.random.default_rng(26)
    a = np.exp(-rng.uniform(0.0, 0.05, 5000))
    a[::97] = 1e-20  # an explicit step of the closed form
    u = rng.normal(0.0, 1.0, a.size)
    got = ltv_filter(a, u, 2.0)
    want = _reference(monkeypatch, lambda: ltv_filter(a, u, 2.0))
    assert got.shape == (a.size + 1,)
    np.testing.assert_allclose(got, want, rtol=0, atol=RTOL * np.max(np.abs(want)))
    x = 2.0
    for k in (0, 1, 2):  # the recursion itself
        assert got[k] == x
        x = a[k] * x + u[k]


def test_without_numba_the_reference_runs(monkeypatch, sim, tracks):
    """An ImportError of numba (no wheel on this machine) selects the reference path."""
    monkeypatch.setattr(kernels, '_tried', False)
    monkeypatch.setattr(kernels, '_module', None)
    monkeypatch.setitem(sys.modules, 'numba', None)  # import numba -> ImportError
    monkeypatch.delitem(sys.modules, 'motorace.model.kernels._jit', raising=False)
    monkeypatch.delattr(kernels, '_jit', raising=False)
    assert kernels.compiled() is None
    res = sim.simulate(tracks['assen'], LapOptions())
    assert 100.0 < res.lap_time_s < 130.0


def test_auto_runs_the_kernels_on_large_calls_only(monkeypatch):
    """Unset: by the size of the call alone (the same numbers in any process)."""
    monkeypatch.delenv(kernels.ENV_VAR)
    assert kernels.compiled(kernels.AUTO_MIN_POINTS - 1) is None
    assert kernels.compiled(kernels.AUTO_MIN_POINTS) is not None
    a = np.full(10, 0.5)
    assert kernels.ltv_scan(a, a, 0.0) is None
    assert kernels.ltv_scan(np.full(kernels.AUTO_MIN_POINTS, 0.5), np.zeros(5000), 1.0) is not None


def test_numba_is_imported_only_when_a_kernel_runs():
    """The CLI's start and the model's import leave numba out (``--help`` stays fast)."""
    code = (
        'import sys\nfrom motorace.cli import build_parser\nbuild_parser()\n'
        'import motorace.model.lapsim, motorace.model.battery\n'
        "print('numba' in sys.modules)\n"
        'from motorace.model import kernels\nkernels.compiled(10**6)\n'
        "print('numba' in sys.modules)"
    )
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ['False', 'True']


def test_rear_slip_agrees_with_the_reference(monkeypatch, sim):
    """The MF inverses of the rear slip, drive and braking, upright and leaned, no load."""
    rng = np.random.default_rng(7)
    v = rng.uniform(5.0, 80.0, 400)
    ay = rng.uniform(-14.0, 14.0, v.size)
    fx = rng.uniform(-3000.0, 4000.0, v.size)
    fx[::50] = 0.0
    fx[1::50] = 3e4  # beyond the tyre: clipped at the peak slip; the wheel may lift
    roll = sim.ggv.roll_rad(ay)
    got = kernels.rear_slip(sim.ggv.vehicle, v, ay, roll, fx)
    want = _reference(monkeypatch, lambda: rear_slip(sim.ggv.vehicle, v, ay, roll, fx))
    assert got is not None
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=1e-15)
    assert np.any(want > 0.05)
    assert np.any(want < 0.0)
    assert np.any(want == 0.0)
