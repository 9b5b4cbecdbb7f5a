"""Road speed from the motor speed: the rear rim's speed less the drive slip.

Under drive the rear tyre slips (thesis 4.1: the MF longitudinal force needs a slip ratio
κ), so the rim turns faster than the road passes: ``ω r / G = v (1 + κ)``. The virtual bike
reports that rim speed on ``/motor/state`` (:func:`~motorace.model.ggv.rear_slip` of its
drive force), as a real motor's encoder would. :class:`WheelOdometry` inverts it with the
same model: the drive force from the motor torque through the mechanical and chain losses
(5.10, :meth:`~motorace.model.powertrain.DriveMap.wheel_force_from_torque`), the lateral
acceleration of a steady turn ``a_y = v ψ̇`` at the lean φ = atan(a_y/g) (4.26) the lap
simulator gives it, and κ the MF combined-slip inverse at the rear load and side slip.
Braking and regeneration are taken as slip-free, as in the lap (their split is not
modelled). A fixed-point iteration on ``v = rim / (1 + κ(v))`` (the loads and the aero
depend on v) converges in :data:`SLIP_ROUNDS` rounds: κ is a few per cent, its change with
v tenths of that.

The MF inverse is two bisections (tens of milliseconds for one sample), so κ is tabulated
once per vehicle over (v, a_y, F_x) (:data:`TABLE_POINTS`, built vectorised in well under a
second) and interpolated linearly (tens of microseconds); the table's κ is within 0.002 of
the direct solve over the lap's range (``test_wheel``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from motorace.model.ggv import rear_slip
from motorace.model.powertrain import DriveMap, build_drive_map
from motorace.model.vehicle import Vehicle

__all__ = ['SLIP_ROUNDS', 'TABLE_POINTS', 'SlipTable', 'WheelOdometry', 'slip_table']

SLIP_ROUNDS = 2
TABLE_POINTS = (12, 17, 25)  # road speed to the top speed, a_y to 1.6 g, F_x to peak torque
_AY_MAX_G = 1.6


@dataclass(frozen=True, eq=False)
class SlipTable:
    """κ on a uniform grid from 0 to ``tops`` = (v [m/s], a_y [m/s²], F_x [N]), trilinear."""

    tops: tuple[float, float, float]
    kappa: np.ndarray

    def __call__(self, v_mps: float, ay_mps2: float, fx_n: float) -> float:
        """κ at a point (each coordinate clipped to its axis; plain floats: microseconds)."""
        idx, frac = [], []
        point = (v_mps, abs(ay_mps2), fx_n)
        for x, top, n in zip(point, self.tops, self.kappa.shape, strict=True):
            u = min(max(x, 0.0), top) / top * (n - 1)
            i = min(int(u), n - 2)
            idx.append(i)
            frac.append(u - i)
        (i, j, k), (a, b, c) = idx, frac
        cube = self.kappa[i : i + 2, j : j + 2, k : k + 2]
        face = cube[0] + a * (cube[1] - cube[0])
        edge = face[0] + b * (face[1] - face[0])
        return float(edge[0] + c * (edge[1] - edge[0]))


@functools.lru_cache(maxsize=16)
def slip_table(vehicle: Vehicle) -> SlipTable:
    """κ = ``rear_slip(v, a_y, atan(a_y/g), F_x)`` on a (v, a_y, F_x) grid of :data:`TABLE_POINTS`.

    Speeds up to the motor's top speed, a_y to 1.6 g (|a_y| beyond is clipped to it),
    drive forces up to the demand map's peak torque at the wheel.
    """
    drive = build_drive_map(vehicle)
    g = vehicle.chassis.gravity_mps2
    v_top = vehicle.motor.max_speed_rpm / float(drive.motor_speed_rpm(1.0))
    f_top = float(drive.wheel_force_from_torque(0.0, max(vehicle.motor.demand_torque_nm)))
    tops = (v_top, _AY_MAX_G * g, f_top)
    axes = [np.linspace(0.0, top, n) for top, n in zip(tops, TABLE_POINTS, strict=True)]
    v, ay, fx = np.meshgrid(*axes, indexing='ij')
    return SlipTable(tops=tops, kappa=rear_slip(vehicle, v, ay, np.arctan(ay / g), fx))


@dataclass(frozen=True, eq=False)
class WheelOdometry:
    """Motor speed and torque to road speed and rear slip (pure; one vehicle)."""

    vehicle: Vehicle
    drive: DriveMap
    slip: SlipTable

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle) -> WheelOdometry:
        """The odometry of ``vehicle`` (its drive map at the nominal voltage, its κ table)."""
        return cls(vehicle, build_drive_map(vehicle), slip_table(vehicle))

    @property
    def rim_m_per_rad(self) -> float:
        """Rear rim travel per motor radian, ``r / G`` [m]."""
        return self.vehicle.tyres.rear_rolling_radius_m / self.vehicle.driveline.gear_ratio

    def road_speed(
        self, motor_speed_radps: float, torque_nm: float, yaw_rate_radps: float = 0.0
    ) -> tuple[float, float]:
        """``(v [m/s], κ)``: road speed ``ω r / (G (1 + κ))`` and the rear slip κ.

        ``torque_nm`` is the motor's electromagnetic torque (``/motor/state`` effort),
        ``yaw_rate_radps`` the course rate ψ̇ (either sign). The sign of the motor speed is
        kept (a wheel turning backwards); κ is that of the speed's magnitude.
        """
        rim = motor_speed_radps * self.rim_m_per_rad
        kappa = 0.0
        if torque_nm <= 0.0:
            return rim, kappa
        for _ in range(SLIP_ROUNDS):
            v = abs(rim) / (1.0 + kappa)
            force = float(self.drive.wheel_force_from_torque(v, torque_nm))
            if force <= 0.0:  # the torque does not overcome the losses: no drive
                return rim, 0.0
            kappa = self.slip(v, v * yaw_rate_radps, force)
        return rim / (1.0 + kappa), kappa
