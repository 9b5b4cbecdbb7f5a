"""The in-process closed loop: deterministic, the nodes' topics in its bag, lag measured."""

import math

import pytest

from motorace.closedloop import LoopSpec, run_closed_loop
from motorace.closedloop import messages as cdr
from motorace.closedloop.lag import DEFAULT_MAX_LAG_S, LagMeter, lag_verdict, pipeline_lag
from motorace.errors import UsageError
from motorace.estimation.live import PROGRESS_FIELDS
from motorace.io import bags
from motorace.topics import BATTERY_STATE, IMU_COG, LAP_PROGRESS, LIVE, SYNTH, VEHICLE_ODOM

# a flat-out Assen lap (no planner: no start-up plan to wait for) at low sensor rates
FAST = {'track': 'assen', 'strategy': None, 'imu_rate_hz': 20.0, 'battery_rate_hz': 10.0}


@pytest.fixture(scope='module')
def flat_out(tmp_path_factory):
    bag = tmp_path_factory.mktemp('loop') / 'loop.mcap'
    return run_closed_loop(LoopSpec(**FAST, seed=3), bag=bag), bag


def test_spec_refuses_impossible_races():
    for bad in ({'laps': 0}, {'obey': 'both'}, {'step_s': 0.0}, {'effects': 'aero_drag=1.1'},
                {'initial_soc': 1.5}, {'imu_rate_hz': math.nan}):  # fmt: skip
        with pytest.raises(UsageError):
            LoopSpec(**bad)


def test_flat_out_lap_is_the_live_ride(flat_out):
    result, _ = flat_out
    assert result.finished
    assert len(result.laps) == 1
    assert result.laps[0]['complete']
    # a flat-out Assen lap of the tt2018 (README: 109.8 s, 1.72 kWh with the planner idle)
    assert 105.0 < result.race_time_s < 115.0
    assert 1.5 < result.energy_kwh < 1.9
    assert result.planner_replans == 0
    assert result.limits_received == 0


@pytest.mark.slow
def test_a_seed_gives_one_race_bit_for_bit(flat_out):
    result, _ = flat_out
    again = run_closed_loop(LoopSpec(**FAST, seed=3))
    assert again.laps == result.laps
    assert again.race_time_s == result.race_time_s
    other = run_closed_loop(LoopSpec(**FAST, seed=4))
    assert other.laps != result.laps  # another rider and other sensor noise


def test_bag_holds_the_rehearsal_topics_with_zero_pipeline_lag(flat_out):
    _result, bag = flat_out
    with bags.BagReader(bag) as reader:
        counts = reader.counts
        stamps = [m.log_time_ns for m in reader.raw_messages()]
    bike = {t.path for t in SYNTH}
    derived = {t.path for t in LIVE} - {'/diagnostics', '/lap/prediction'}
    derived -= {'/strategy/torque_limits', '/strategy/torque_limit'}  # no planner
    assert bike | derived <= {t for t, n in counts.items() if n}
    assert stamps == sorted(stamps)
    # one progress and one odometry per GPS fix the track filter matched
    assert counts[LAP_PROGRESS.path] == counts[VEHICLE_ODOM.path]
    assert counts[LAP_PROGRESS.path] >= 0.9 * counts['/gps/fix']
    lag = pipeline_lag(bag)
    for topic in (LAP_PROGRESS.path, BATTERY_STATE.path):
        assert lag[topic]['count'] > 100
        assert lag[topic]['max_s'] == 0.0  # recorded at its input's receive time
    # the CoG sample comes with the IMU sample that completes its derivative window
    assert lag[IMU_COG.path]['p50_s'] == pytest.approx(0.1, abs=0.051)
    assert lag_verdict(lag, DEFAULT_MAX_LAG_S) == []


def _progress(stamp_s: float, log_s: float) -> bags.RawMessage:
    fields = dict.fromkeys(PROGRESS_FIELDS, 0.0) | {'stamp_s': stamp_s}
    return cdr.progress(fields, round(log_s * 1e9))


def _state(stamp_s: float, log_s: float) -> bags.RawMessage:
    est = {'soc': 0.5, 'cell_temp_c': 30.0}
    return cdr.state(round(stamp_s * 1e9), (600.0, -100.0), est, 20.0, round(log_s * 1e9))


def test_lag_meter_reads_stamps_of_both_layouts_and_bounds_the_p99():
    """Derived messages without their inputs in the bag: the lag from the stamps."""
    meter = LagMeter()
    lags = [0.01 * k for k in range(100)]  # 0 .. 0.99 s
    meter.add_all(_progress(10.0 + k, 10.0 + k + lag) for k, lag in enumerate(lags))
    meter.add_all(_state(5.0, 5.2) for _ in range(10))
    s = meter.summary()
    assert s[LAP_PROGRESS.path]['count'] == 100
    assert s[LAP_PROGRESS.path]['p50_s'] == pytest.approx(0.495, abs=1e-3)
    assert s[LAP_PROGRESS.path]['max_s'] == pytest.approx(0.99, abs=1e-3)
    assert s[BATTERY_STATE.path]['p99_s'] == pytest.approx(0.2, abs=1e-6)
    violations = lag_verdict(s, 0.5)
    assert len(violations) == 1
    assert LAP_PROGRESS.path in violations[0]
    assert lag_verdict(s, 1.0) == []
    assert lag_verdict(LagMeter().summary(), 1.0)  # nothing derived at all: invalid


def test_lag_is_measured_from_the_inputs_receive_time():
    """A fix received 0.3 s after its stamp (a batch sent at once) is no pipeline lag."""
    fix = bags.serialized(
        '/gps/fix', bags.navsatfix_msg(10 * 10**9, latitude_deg=52.0, longitude_deg=6.5),
        10_300_000_000,
    )  # fmt: skip
    meter = LagMeter()
    meter.add_all([fix, _progress(10.0, 10.4), _progress(11.0, 11.2)])  # the second: no fix
    assert meter.lags_s[LAP_PROGRESS.path] == pytest.approx([0.1, 0.2])


def test_race_day_conditions_reach_the_in_process_loop(flat_out):
    """Thin cold air (2000 m, 5 °C): less drag energy and a cooler pack than the default day."""
    from motorace.model.atmosphere import Conditions

    day = Conditions(altitude_m=2000.0, air_temp_c=5.0)
    result = run_closed_loop(LoopSpec(**FAST, seed=3, conditions=day))
    default, _ = flat_out
    assert result.finished
    assert result.spec.conditions == day
    assert result.energy_kwh < default.energy_kwh - 0.02  # ρ 1.2 → 1.04 kg/m³: less drag
    assert result.peak_cell_temp_c < default.peak_cell_temp_c - 0.05  # 5 °C cooling air (one lap)
    assert result.race_time_s < default.race_time_s
