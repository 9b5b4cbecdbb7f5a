"""The complete vehicle parameter set: one frozen dataclass per section."""

from __future__ import annotations

from dataclasses import dataclass

from motorace.config import param
from motorace.model.battery import BatteryParams
from motorace.model.chassis import AeroParams, ChassisParams
from motorace.model.motor import DrivelineParams, InverterParams, MotorParams
from motorace.model.rider import RiderParams
from motorace.model.sensors import SensorParams
from motorace.model.tyre import TyreSetup

__all__ = ['Vehicle']


@dataclass(frozen=True, kw_only=True)
class Vehicle:
    """A bike as described by one ``params/vehicles/<name>.yaml`` file (SI units)."""

    name: str = param('short name of the vehicle')
    description: str = param('what this bike is and where its numbers come from')
    chassis: ChassisParams = param('mass and geometry')
    aero: AeroParams = param('body and winglet aerodynamics')
    tyres: TyreSetup = param('tyre sets and friction modifiers')
    driveline: DrivelineParams = param('chain drive and inertias')
    motor: MotorParams = param('PMSM motor and drive')
    inverter: InverterParams = param('motor drive switching devices and DC limits')
    battery: BatteryParams = param('battery pack')
    sensors: SensorParams = param('IMU/GPS mounting and noise', default=SensorParams())
    rider: RiderParams = param(
        'how much of the envelope the rider uses (default: full effort)', default=RiderParams()
    )
