"""Sensor mounting and noise parameters (the ``sensors:`` section of a vehicle file).

Frames are REP-103: ``base_link`` at the CoG (x forward, y left, z up), ``imu_link`` at the
IMU. Every field has a default, so a vehicle file may leave the section out.
"""

from __future__ import annotations

from dataclasses import dataclass

from motorace.config import build, load_yaml, param

__all__ = ['GpsParams', 'ImuParams', 'SensorParams', 'load_sensors']


@dataclass(frozen=True, kw_only=True)
class ImuParams:
    """Where the IMU sits and how noisy it is."""

    lever_arm_m: tuple[float, float, float] = param(
        'vector r from the CoG to the IMU, in base_link (REP-103)',
        default=(0.0, 0.0, 0.0),
        ge=-3.0,
        le=3.0,
    )
    mount_rpy_rad: tuple[float, float, float] = param(
        'roll, pitch, yaw of imu_link in base_link (z-y-x)',
        default=(0.0, 0.0, 0.0),
        ge=-3.15,
        le=3.15,
    )
    rate_hz: float = param('sample rate', default=100.0, gt=1.0, le=10000.0)
    gyro_noise_radps: float = param('gyro white noise per sample', default=0.01, gt=0.0)
    accel_noise_mps2: float = param('accelerometer white noise per sample', default=0.2, gt=0.0)
    gyro_bias_walk_radps2: float = param(
        'gyro bias random walk (per √s)', default=1e-4, ge=0.0, le=1.0
    )
    derivative_window_s: float = param(
        'Savitzky–Golay window of the angular-acceleration derivative', default=0.2, gt=0.0
    )


@dataclass(frozen=True, kw_only=True)
class GpsParams:
    """GPS receiver: rate, latency and noise."""

    rate_hz: float = param('fix rate', default=5.0, gt=0.0, le=100.0)
    latency_s: float = param('velocity/position latency', default=0.25, ge=0.0, le=2.0)
    position_noise_m: float = param('horizontal position noise (1σ)', default=3.0, gt=0.0)
    speed_noise_mps: float = param('ground-speed noise (1σ)', default=0.1, gt=0.0)


@dataclass(frozen=True, kw_only=True)
class SensorParams:
    """IMU and GPS, plus the tyre crown radius used by the kinematic lean."""

    imu: ImuParams = param('inertial measurement unit', default=ImuParams())
    gps: GpsParams = param('GPS receiver', default=GpsParams())
    crown_radius_m: float = param(
        'effective tyre crown radius for the kinematic lean (rear 180/55: 0.09)',
        default=0.09,
        ge=0.0,
        le=0.2,
    )


def load_sensors(path: str | None) -> SensorParams | None:
    """The nominal sensor parameters: a ``SensorParams`` YAML, or None (the synth defaults)."""
    if path is None:
        return None
    return build(SensorParams, load_yaml(path), path)
