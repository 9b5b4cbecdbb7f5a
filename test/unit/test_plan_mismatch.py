"""Which persisted plans a restarted planner may republish (``plan_mismatch``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from motorace.errors import MotoraceError
from motorace.io.params import load_vehicle
from motorace.strategy.limits import Limits, Segment, read_limits, write_limits
from motorace.strategy.live import plan_mismatch

VEHICLE = load_vehicle('tt2018')
PEAK_NM = max(VEHICLE.motor.demand_torque_nm)


def _plan(**changes):
    seg = Segment(start_m=0.0, end_m=800.0, speed_limit_mps=70.0, torque_limit_nm=PEAK_NM)
    fields = dict(vehicle='tt2018', track='jerez', strategy='energy', lap_length_m=4377.3,
                  segments=(seg,))  # fmt: skip
    return Limits(**{**fields, **changes})


def _segment(**changes):
    return dataclasses.replace(_plan().segments[0], **changes)


def test_a_plan_of_this_vehicle_course_and_strategy_is_accepted():
    assert plan_mismatch(_plan(), VEHICLE, 'jerez', 'energy') == ''
    assert plan_mismatch(_plan(segments=()), VEHICLE, 'jerez', 'energy') == ''


@pytest.mark.parametrize(
    ('changes', 'why'),
    [
        ({'vehicle': 'other'}, "made for vehicle 'other', not 'tt2018'"),
        ({'track': 'assen'}, "made for track 'assen', not 'jerez'"),
        ({'strategy': 'global'}, "made for strategy 'global', not 'energy'"),
        ({'lap_length_m': 0.0}, 'lap_length_m 0.0 is not > 0'),
        ({'segments': (_segment(end_m=4400.0),)}, 'segment 0 ends at 4400.0 m, past the lap'),
        ({'segments': (_segment(torque_limit_nm=PEAK_NM + 1),)}, 'above the motor peak'),
    ],
)
def test_a_foreign_or_impossible_plan_is_refused(changes, why):
    assert why in plan_mismatch(_plan(**changes), VEHICLE, 'jerez', 'energy')


def test_any_damaged_file_reads_as_a_plan_or_a_motorace_error(tmp_path):
    # seeded fuzz (hypothesis is not a dependency yet): truncated files with garbage after
    path = tmp_path / 'plan.yaml'
    write_limits(_plan(), path)
    text = path.read_bytes()
    rng = np.random.default_rng(19)
    outcomes = {'plan': 0, 'error': 0}
    for _ in range(300):
        garbage = rng.integers(0, 256, rng.integers(0, 40), dtype=np.uint8).tobytes()
        path.write_bytes(text[: rng.integers(0, len(text) + 1)] + garbage)
        try:
            limits = read_limits(path)
        except (MotoraceError, UnicodeDecodeError):  # the planner ignores it with a warning
            outcomes['error'] += 1
            continue
        outcomes['plan'] += 1
        assert isinstance(plan_mismatch(limits, VEHICLE, 'jerez', 'energy'), str)
    assert outcomes['error'] > 100
