"""The eMoto vehicle built from its own log, and the real-data diagnosis of kiro_4."""

from __future__ import annotations

import numpy as np
import pytest

from motorace.diagnosis.emoto_vehicle import fit_emoto_vehicle, fit_motor_dq, gear_over_radius
from motorace.diagnosis.log import DiagLog
from motorace.errors import DataError
from motorace.resources import data_dir


def _log(**signals):
    n = len(next(iter(signals.values())))
    return DiagLog(source='test', t_s=np.arange(n) * 0.2, signals=signals)


def test_dq_fit_recovers_known_motor_parameters():
    rng = np.random.default_rng(4)
    n, p = 400, 5
    rs, ld, lq, psi = 0.012, 4.0e-5, 7.0e-5, 0.021
    omega = rng.uniform(50.0, 500.0, n)
    i_d, i_q = rng.uniform(-80.0, 10.0, n), rng.uniform(0.0, 600.0, n)
    w_e = p * omega
    u_d = rs * i_d - w_e * lq * i_q
    u_q = rs * i_q + w_e * (ld * i_d + psi)
    fit = fit_motor_dq(
        _log(id_a=i_d, iq_a=i_q, ud_v=u_d, uq_v=u_q, motor_speed_rad_s=omega), pole_pairs=p
    )
    assert fit['rs_ohm'] == pytest.approx(rs, rel=1e-6)
    assert fit['ld_h'] == pytest.approx(ld, rel=1e-6)
    assert fit['lq_h'] == pytest.approx(lq, rel=1e-6)
    assert fit['psi_wb'] == pytest.approx(psi, rel=1e-6)
    assert fit['rms_v'] < 1e-9


def test_gear_over_radius_is_the_median_ratio_above_5_mps():
    v = np.r_[np.full(50, 2.0), np.linspace(6.0, 30.0, 100)]
    omega = v * 18.5
    omega[:50] = 0.0  # clutch-in at walking pace: ignored
    assert gear_over_radius(_log(gps_speed_mps=v, motor_speed_rad_s=omega)) == pytest.approx(18.5)
    with pytest.raises(DataError, match='above 5 m/s'):
        gear_over_radius(_log(gps_speed_mps=v[:50], motor_speed_rad_s=omega[:50]))


@pytest.mark.slow
def test_kiro_4_vehicle_is_reproducible_and_diagnosed(tmp_path):
    """Fitted on the first 20 % of kiro_4; the held-out diagnosis names the GPS latency."""
    from motorace.diagnosis.log import load_log
    from motorace.diagnosis.select import DiagnoseOptions, diagnose
    from motorace.io.emoto import import_emoto
    from motorace.io.params import load_vehicle

    bag = tmp_path / 'kiro_4.mcap'
    import_emoto(data_dir() / 'emoto' / 'kiro_4.txt', bag)
    out = fit_emoto_vehicle(bag, tmp_path / 'emoto.yaml', fit_fraction=0.2)
    fitted, shipped = load_vehicle(tmp_path / 'emoto.yaml'), load_vehicle('emoto')
    assert fitted.battery == shipped.battery
    assert fitted.motor == shipped.motor
    assert out['summary']['gear_over_radius_1pm'] == pytest.approx(18.6, abs=0.1)
    assert fitted.battery.cells_series == 29
    result = diagnose(shipped, load_log(bag, dt_s=0.2), options=DiagnoseOptions(fit_fraction=0.2))
    assert result.baseline['pack_voltage']['rmse'] < 1.5  # V, on a ~118 V pack
    assert [c.cause for c in result.selected] == ['gps_latency_s']
    assert result.selected[0].parameters['gps_latency_s'] == pytest.approx(0.57, abs=0.1)
