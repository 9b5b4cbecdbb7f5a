"""Range gates: the physically possible range of every live input field, from the vehicle.

A sample outside its gate is not noise but a broken sensor, a unit error or a corrupt
message (``1e30`` V, a 400 m/s wheel, a 90 g IMU): the filters must never see it. The gates
are plain values derived from the vehicle file (:meth:`InputGates.from_vehicle`) with wide
margins, so no real sample of the bike is ever rejected:

- pack voltage: ``cells_series`` × [``cell_low_factor`` × lowest OCV,
  ``cell_high_factor`` × highest OCV] of the cell table (a sag under load, a charger);
- pack current: ± ``current_factor`` × the drive's DC-link current limit;
- temperatures: [``min_temp_c``, ``max_temp_c``];
- road speed: ``speed_factor`` × the speed at the motor's maximum speed (gearing, rear
  rolling radius); motor speed: ± ``speed_factor`` × the maximum motor speed;
- IMU: each gyro axis within ± ``gyro_range_radps``, each accelerometer axis within
  ± ``accel_range_mps2`` (the range of a motorsport IMU with margin);
- GPS latitude/longitude in [−90, 90] / [−180, 180] degrees, a position on the track's
  ENU plane within half the Earth's circumference of the course centre;
- SOC in [0, 1]; torque limits in [0, ``torque_factor`` × the motor's peak torque], the
  motor's torque within ± that;
  distances along the course in [0, ``max_distance_m``].

:meth:`Gate.check` returns the value or raises :class:`RejectedError` with ``reason``
``'nan'`` (non-finite) or ``'range'`` and a message naming the field, the value and the
limits. The nodes count these per topic on ``/diagnostics`` and the offline replay
(:mod:`motorace.replay.stages`) counts them per stage: both run the same cores
(:mod:`motorace.estimation.live`), which call these gates.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from motorace.errors import DataError
from motorace.model.battery import Pack
from motorace.model.vehicle import Vehicle

__all__ = ['Gate', 'GateOptions', 'InputGates', 'RejectedError']

_RPM = 2.0 * math.pi / 60.0
_HALF_EARTH = math.pi * 6371008.8  # the farthest point of an azimuthal-equidistant plane


class RejectedError(DataError):
    """An input that cannot be used; ``reason`` is its diagnostics counter.

    ``'nan'`` (non-finite), ``'range'`` (outside its gate), ``'malformed'``, ``'no_fix'``.
    """

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f'{reason}: {detail}')


@dataclass(frozen=True, kw_only=True)
class Gate:
    """The possible range ``[lo, hi]`` of one input field (``unit`` for messages)."""

    field: str
    unit: str
    lo: float
    hi: float

    def check(self, value: float) -> float:
        """``value`` as a float, or :class:`RejectedError` (``'nan'`` or ``'range'``)."""
        v = float(value)
        if not math.isfinite(v):
            raise RejectedError('nan', f'{self.field} is {v}')
        if not self.lo <= v <= self.hi:
            raise RejectedError(
                'range', f'{self.field} {v:.6g} {self.unit} outside [{self.lo:.6g}, {self.hi:.6g}]'
            )
        return v

    def check_all(self, values: ArrayLike) -> np.ndarray:
        """Every component of ``values`` (e.g. the three gyro axes) through :meth:`check`."""
        arr = np.asarray(values, dtype=float)
        if not np.isfinite(arr).all():
            raise RejectedError('nan', f'{self.field} has NaN/inf')
        bad = (arr < self.lo) | (arr > self.hi)
        if bad.any():
            self.check(float(arr[bad][0]))  # raises with the first offending value
        return arr


@dataclass(frozen=True, kw_only=True)
class GateOptions:
    """Margins of :meth:`InputGates.from_vehicle` (see the module docstring)."""

    cell_low_factor: float = 0.5
    cell_high_factor: float = 1.25
    current_factor: float = 3.0
    min_temp_c: float = -40.0
    max_temp_c: float = 150.0
    speed_factor: float = 1.5
    gyro_range_radps: float = 40.0
    accel_range_mps2: float = 200.0
    torque_factor: float = 2.0
    max_distance_m: float = 1.0e6


@dataclass(frozen=True, kw_only=True)
class InputGates:
    """One :class:`Gate` per live input field of the node suite."""

    pack_voltage_v: Gate
    pack_current_a: Gate
    temperature_c: Gate
    road_speed_mps: Gate
    motor_speed_radps: Gate
    gyro_radps: Gate
    accel_mps2: Gate
    latitude_deg: Gate
    longitude_deg: Gate
    plane_m: Gate
    soc: Gate
    torque_limit_nm: Gate
    motor_torque_nm: Gate
    distance_m: Gate

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle, options: GateOptions | None = None) -> InputGates:
        """The gates of ``vehicle`` with the margins of ``options``."""
        o = options or GateOptions()
        pack = Pack.from_vehicle(vehicle)
        ocv = pack.ocv(np.linspace(0.0, 1.0, 201))
        ns = vehicle.battery.cells_series
        i_max = o.current_factor * vehicle.inverter.dc_current_limit_a
        w_max = o.speed_factor * vehicle.motor.max_speed_rpm * _RPM
        v_max = w_max * vehicle.tyres.rear_rolling_radius_m / vehicle.driveline.gear_ratio
        g, a = o.gyro_range_radps, o.accel_range_mps2
        t_max = o.torque_factor * float(max(vehicle.motor.demand_torque_nm))
        return cls(
            pack_voltage_v=Gate(
                field='pack voltage',
                unit='V',
                lo=ns * o.cell_low_factor * float(ocv.min()),
                hi=ns * o.cell_high_factor * float(ocv.max()),
            ),
            pack_current_a=Gate(field='pack current', unit='A', lo=-i_max, hi=i_max),
            temperature_c=Gate(field='temperature', unit='°C', lo=o.min_temp_c, hi=o.max_temp_c),
            road_speed_mps=Gate(field='road speed', unit='m/s', lo=-0.1 * v_max, hi=v_max),
            motor_speed_radps=Gate(field='motor speed', unit='rad/s', lo=-w_max, hi=w_max),
            gyro_radps=Gate(field='IMU angular rate', unit='rad/s', lo=-g, hi=g),
            accel_mps2=Gate(field='IMU acceleration', unit='m/s²', lo=-a, hi=a),
            latitude_deg=Gate(field='latitude', unit='°', lo=-90.0, hi=90.0),
            longitude_deg=Gate(field='longitude', unit='°', lo=-180.0, hi=180.0),
            plane_m=Gate(field='track-plane position', unit='m', lo=-_HALF_EARTH, hi=_HALF_EARTH),
            soc=Gate(field='SOC', unit='', lo=0.0, hi=1.0),
            torque_limit_nm=Gate(field='torque limit', unit='N·m', lo=0.0, hi=t_max),
            motor_torque_nm=Gate(field='motor torque', unit='N·m', lo=-t_max, hi=t_max),
            distance_m=Gate(field='distance', unit='m', lo=0.0, hi=o.max_distance_m),
        )

    def straights(
        self, segments: Iterable[tuple[float, float, float]]
    ) -> list[tuple[float, float, float]]:
        """Plan segments ``(start_m, end_m, torque_nm)`` with their distances and limits gated."""
        out = []
        for start, end, torque in segments:
            start, end = self.distance_m.check(start), self.distance_m.check(end)
            if not start < end:
                raise RejectedError('range', f'plan segment {start:.6g}-{end:.6g} m is empty')
            out.append((start, end, self.torque_limit_nm.check(torque)))
        return out
