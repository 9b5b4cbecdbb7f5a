"""Sensor calibration: how each logged channel that feeds a model reads against the truth.

A race log's commonest "effect" is a mis-calibrated sensor, not a physical change: a
mis-zeroed current sensor, a voltage divider a little off, an inverter's torque estimate
scaled by a wrong flux constant. Each logged channel reads ``gain × true + offset``;
:class:`SensorCalibration` holds every gain and offset, nominal = a perfect sensor. The
virtual bike writes its log through it (:class:`~motorace.synth.sensors.SensorSynth`), the
diagnosis names each one back as a sensor cause (never as a physical one).

=========================  ======  ==============  ========================================
name                       unit    range           sensor (reason for the range)
=========================  ======  ==============  ========================================
``current_offset_a``       A       −10–10          pack current zero (Hall sensor: ~1 % of
                                                   a 1000 A range), discharge positive
``current_gain``           ×       0.90–1.10       pack current scale (shunt or Hall gain)
``voltage_gain``           ×       0.98–1.02       pack voltage divider scale (BMS: ±2 %)
``voltage_offset_v``       V       −5–5            pack voltage zero
``temperature_offset_c``   °C      −5–5            cell thermistor offset
``torque_gain``            ×       0.85–1.15       inverter torque estimate (flux constant)
``motor_speed_gain``       ×       0.97–1.03       motor speed (resolver scaling)
``gps_speed_gain``         ×       0.97–1.03       GPS ground speed
``imu_ay_gain``            ×       0.95–1.05       IMU lateral (imu_link y) accelerometer
=========================  ======  ==============  ========================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['SENSOR_RANGES', 'SensorCalibration']


@dataclass(frozen=True, kw_only=True)
class SensorCalibration:
    """Gain and offset of every logged channel: ``logged = gain × true + offset``."""

    current_offset_a: float = 0.0
    current_gain: float = 1.0
    voltage_gain: float = 1.0
    voltage_offset_v: float = 0.0
    temperature_offset_c: float = 0.0
    torque_gain: float = 1.0
    motor_speed_gain: float = 1.0
    gps_speed_gain: float = 1.0
    imu_ay_gain: float = 1.0

    def current(self, true_a: ArrayLike) -> NDArray[np.float64]:
        """Logged pack current (discharge positive) of the true one."""
        return self.current_gain * np.asarray(true_a, dtype=float) + self.current_offset_a

    def voltage(self, true_v: ArrayLike) -> NDArray[np.float64]:
        """Logged pack voltage of the true one."""
        return self.voltage_gain * np.asarray(true_v, dtype=float) + self.voltage_offset_v


#: ``name -> (unit, low, high, doc)`` of every calibration field (see the module table).
SENSOR_RANGES: dict[str, tuple[str, float, float, str]] = {
    'current_offset_a': ('A', -10.0, 10.0, 'pack current sensor zero (discharge positive)'),
    'current_gain': ('×', 0.9, 1.1, 'pack current sensor scale'),
    'voltage_gain': ('×', 0.98, 1.02, 'pack voltage sensor scale'),
    'voltage_offset_v': ('V', -5.0, 5.0, 'pack voltage sensor zero'),
    'temperature_offset_c': ('°C', -5.0, 5.0, 'cell temperature sensor offset'),
    'torque_gain': ('×', 0.85, 1.15, 'logged motor torque over the true torque'),
    'motor_speed_gain': ('×', 0.97, 1.03, 'logged motor speed over the true speed'),
    'gps_speed_gain': ('×', 0.97, 1.03, 'logged GPS velocity over the true velocity'),
    'imu_ay_gain': ('×', 0.95, 1.05, 'IMU lateral accelerometer scale'),
}
