"""Fuzz of the estimation cores the nodes and the replay run (no ROS).

Bursts of generated inputs (NaN, inf, 1e30, negatives, zero and backwards stamps, any
float) into :class:`BatteryCore`, :class:`TelemetryCore` (IMU to CoG, lean EKF, track
position) and :class:`LapPredictor`: every call either rejects the input
(:class:`RejectedError` / :class:`DataError`) or returns finite outputs; a good stream
afterwards gets every output back within ``RECOVER`` samples. See fuzz_inputs.py for the
example count.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
from fuzz_inputs import (
    BURST,
    FUZZ,
    MIN_BURST,
    RECOVER,
    Ride,
    count,
    stamp,
    stamp_offset_ns,
    value,
    write_report,
)
from hypothesis import given
from hypothesis import strategies as st

from motorace.errors import DataError
from motorace.estimation.gates import InputGates, RejectedError
from motorace.estimation.live import BatteryCore, FaultLog, TelemetryCore, finite_values
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.battery import PackState

VEHICLE = load_vehicle('tt2018')
SIZES = {'min_size': min(MIN_BURST, BURST), 'max_size': BURST}


@pytest.fixture(scope='module', autouse=True)
def report():
    yield
    write_report()


def _finite(out: dict | None) -> None:
    if out is not None:
        assert finite_values(out) == '', out


# ---- battery ------------------------------------------------------------------------------
BATTERY = st.tuples(stamp_offset_ns(), value(400.0, 700.0), value(-300.0, 300.0), value(0.0, 60.0))


@pytest.fixture(scope='module')
def battery():
    return BatteryCore(VEHICLE, initial_soc=0.8)


@FUZZ
@given(burst=st.lists(BATTERY, **SIZES))
def test_battery_core_never_breaks_and_recovers(battery, burst):
    core = battery
    t = core.t_ns + 20_000_000
    for offset, v, i, temp in burst:
        count('BatteryCore', 'measured')
        try:
            out = core.measured(stamp(t, offset), v, i, temp)
        except RejectedError:
            continue
        _finite(out)
        assert out is None or 0.0 <= out['soc'] <= 1.0
    t = max(t, core.t_ns)
    outs = []
    for _k in range(RECOVER):
        t += 20_000_000
        outs.append(core.measured(t, 600.0, 50.0, 30.0))
    assert outs[-1] is not None
    _finite(outs[-1])
    assert core.est is not None
    assert np.isfinite(core.est.filt.P).all()


def test_battery_core_reinitialises_a_nonfinite_state():
    core = BatteryCore(VEHICLE, initial_soc=0.8)
    assert core.measured(10**9, 600.0, 50.0, 30.0) is not None
    est = core.est
    core.est = type(est)(filt=type(est.filt)(x=est.filt.x * np.nan, P=est.filt.P))
    out = core.measured(2 * 10**9, 610.0, 50.0, 30.0)  # dropped, started from this voltage
    assert core.faults.counts == {'battery_ekf': 1}
    assert 'non-finite' in core.faults.last
    fresh = BatteryCore(VEHICLE).measured(2 * 10**9, 610.0, 50.0, 30.0)
    assert out == pytest.approx(fresh, abs=1e-9)  # not initial_soc: the voltage's SOC
    assert out['soc'] != pytest.approx(0.8, abs=0.05)


def test_gates_come_from_the_vehicle():
    g = InputGates.from_vehicle(VEHICLE)
    ns = VEHICLE.battery.cells_series
    assert g.pack_voltage_v.lo == pytest.approx(ns * 0.5 * 3.0, rel=0.2)  # half the empty OCV
    assert g.pack_voltage_v.hi == pytest.approx(ns * 1.25 * 4.2, rel=0.05)
    assert g.pack_current_a.hi == 3.0 * VEHICLE.inverter.dc_current_limit_a
    top = VEHICLE.motor.max_speed_rpm * math.pi / 30 * VEHICLE.tyres.rear_rolling_radius_m
    assert g.road_speed_mps.hi == pytest.approx(1.5 * top / VEHICLE.driveline.gear_ratio)
    with pytest.raises(RejectedError, match=r'pack voltage 1e\+30 V outside'):
        g.pack_voltage_v.check(1e30)
    with pytest.raises(RejectedError, match='nan'):
        g.gyro_radps.check_all([0.0, math.nan, 0.0])
    assert g.accel_mps2.check_all([0.0, 0.0, 9.81]).tolist() == [0.0, 0.0, 9.81]


# ---- telemetry ----------------------------------------------------------------------------
TRACK = load_track('jerez')
IMU_HZ = 100.0
VEC = st.tuples(value(-5.0, 5.0), value(-5.0, 5.0), value(-5.0, 15.0))
TELEMETRY = st.one_of(
    st.tuples(st.just('imu'), stamp_offset_ns(), VEC, VEC),
    st.tuples(st.just('vel'), stamp_offset_ns(), value(0.0, 80.0), VEC),
    st.tuples(st.just('motor'), stamp_offset_ns(), value(-100.0, 1200.0), value(-300.0, 300.0)),
    st.tuples(st.just('fix'), stamp_offset_ns(), value(-3000.0, 3000.0), value(-3000.0, 3000.0)),
)


@pytest.fixture(scope='module')
def telemetry():
    from motorace.model.sensors import SensorParams

    sensors = SensorParams()
    imu = type(sensors.imu)(rate_hz=IMU_HZ)
    core = TelemetryCore(type(sensors)(imu=imu), VEHICLE, TRACK)
    return core, Ride(TRACK, IMU_HZ)


def _feed(core: TelemetryCore, kind: str, t_ns: int, a, b) -> list[dict]:
    """One input into the core; the outputs it gave (each checked finite)."""
    if kind == 'imu':
        out = core.imu(t_ns, np.asarray(a, float), np.asarray(b, float))
        outs = [] if out is None else [out]
    elif kind == 'vel':
        core.gps_speed_update(t_ns, a, np.asarray(b, float))
        outs = []
    elif kind == 'motor':
        core.wheel_update(t_ns, a, b)
        outs = []
    else:
        res = core.fix(t_ns, a, b)
        outs = [] if res is None else list(res[:2])
    for out in outs:
        _finite(out)
    return outs


def _good(core: TelemetryCore, ride: Ride) -> tuple[bool, bool]:
    """One good IMU sample (and every tenth a speed, fix and motor speed)."""
    t = ride.advance()
    cog = bool(_feed(core, 'imu', t, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)))
    fix = False
    if ride.k % 10 == 0:
        _feed(core, 'vel', t, 30.0, ride.velocity())
        _feed(core, 'motor', t, 30.0 / core.wheel_m_per_rad, 0.0)
        fix = bool(_feed(core, 'fix', t, *ride.east_north()))
    return cog, fix


@FUZZ
@given(burst=st.lists(TELEMETRY, **SIZES))
def test_telemetry_core_never_breaks_and_recovers(telemetry, burst):
    core, ride = telemetry
    for kind, offset, a, b in burst:
        count('TelemetryCore', kind)
        with contextlib.suppress(RejectedError, DataError):
            _feed(core, kind, stamp(ride.t_ns, offset), a, b)
    got = [_good(core, ride) for _ in range(RECOVER * 3)]  # 3 windows of 21 IMU samples
    assert any(c for c, _ in got[-30:]), 'no /imu/cog after the burst'
    assert any(f for _, f in got[-30:]), 'no /lap/progress after the burst'
    assert core.roll is not None
    assert core.pos is not None


def test_telemetry_core_resets_a_broken_lean_filter(telemetry):
    core, ride = telemetry
    for _ in range(40):
        _good(core, ride)
    bad = core.roll.filt
    core.roll = type(core.roll)(
        t_s=core.roll.t_s,
        filt=type(bad)(x=bad.x + np.array([3.0, 0, 0, 0, 0, 0]), P=bad.P),
        hist_t=core.roll.hist_t,
        hist_gain=core.roll.hist_gain,
    )
    before = core.faults.counts['roll']
    assert not _good(core, ride)[0]  # roll 3 rad: withheld, re-initialised
    assert core.faults.counts['roll'] == before + 1
    assert 'roll' in core.faults.last
    assert 'outside' in core.faults.last
    assert any(_good(core, ride)[0] for _ in range(5))  # back from the next good sample


@pytest.mark.parametrize('kind', ['fix', 'vel', 'motor'])
def test_telemetry_core_restarts_the_track_filter_after_a_far_future_stamp(kind):
    """A stamp 11.6 days ahead at top speed once counted 34,000 phantom laps (8.6 s in one
    callback); now the track filter restarts, from this fix or the next."""
    from motorace.model.sensors import SensorParams

    core = TelemetryCore(SensorParams(), VEHICLE, TRACK)
    east, north = float(TRACK.east_m[0]), float(TRACK.north_m[0])
    v_top = core.gates.road_speed_mps.hi
    core.gps_speed_update(10**12, v_top, np.array([v_top, 0.0, 0.0]))
    assert core.fix(10**12, east, north) is not None
    assert core.pos.filt.x[1] == pytest.approx(v_top)
    later = 10**12 + 10**15
    a, b = {'fix': (east, north), 'vel': (v_top, np.zeros(3)), 'motor': (1.0, 0.0)}[kind]
    outs = _feed(core, kind, later, a, b)
    assert len(outs) == (2 if kind == 'fix' else 0)  # a fix starts it again at once
    assert core.faults.counts['track_position'] == 1
    assert 'jumped forward 1000000 s' in core.faults.last
    assert core.crossings_s == ()
    progress, _, _ = core.fix(later + 10**8, east, north)
    assert progress['lap'] == 0.0
    assert progress['distance_m'] == pytest.approx(0.0, abs=TRACK.length_m / 2)


def test_fault_log_counts_per_filter():
    log = FaultLog()
    log.record('roll', 'non-finite state')
    log.record('roll', 'time went backwards')
    log.record('track_position', 'x')
    assert log.total == 3
    assert log.counts['roll'] == 2
    assert log.last == 'track_position: x'


# ---- lap predictor ------------------------------------------------------------------------
@pytest.fixture(scope='module')
def predictor():
    from motorace.estimation.lap_predictor import LapPredictor

    return LapPredictor(VEHICLE, TRACK)


PREDICT = st.fixed_dictionaries(
    {
        's_m': value(0.0, 4400.0),
        'elapsed_s': value(0.0, 120.0),
        'speed_mps': value(0.0, 90.0),
        'soc': value(0.0, 1.0),
        't_cell_c': value(10.0, 70.0),
        'energy_used_kwh': value(0.0, 2.0),
        'peak_cell_temp_c': st.one_of(st.none(), value(10.0, 70.0)),
    }
)


PREDICT_SIZES = {k: min(n, 60) for k, n in SIZES.items()}
"""Bursts of up to 60 calls: 120 of these 7-float dicts overrun hypothesis' buffer."""


@FUZZ
@given(burst=st.lists(PREDICT, **PREDICT_SIZES))
def test_lap_predictor_rejects_or_predicts_finite(predictor, burst):
    for args in burst:
        count('LapPredictor', 'predict')
        pack = PackState(soc=args.pop('soc'), t_cell_c=args.pop('t_cell_c'))
        try:
            pred = predictor.predict(pack_state=pack, **args)
        except DataError:  # RejectedError is one
            continue
        assert all(math.isfinite(v) for v in pred.summary().values())
        assert pred.finish_time_s > 0.0
