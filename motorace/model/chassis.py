"""Rigid-body chassis and aerodynamics (thesis ch. 4.2–4.3, Appendix B).

Quasi-steady rigid body with point contacts and no suspension (4.23–4.28). Positions are
measured from the front contact patch: ``l`` backwards along the ground, ``h`` up in the
bike's plane of symmetry, which is rolled by φ (SAE: φ > 0 leans right). Aerodynamic forces
act in that plane: drag along −x, lift/downforce along the bike's own z axis, so a lean
keeps ``tan φ = a_y/g`` (4.26) and every tyre's resultant lies in the bike's plane
(``Fy_i = Fz_i tan φ``). ``Fz`` here is the ground-normal load on a tyre (positive pushing
up); ``X`` is the sum of the tyre longitudinal forces, so ``m a_x = X − drag`` (4.23).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorace.config import param

if TYPE_CHECKING:
    from motorace.model.vehicle import Vehicle

__all__ = [
    'AeroForces',
    'AeroParams',
    'ChassisParams',
    'aero_forces',
    'balance_residual',
    'effective_mass',
    'normal_loads',
    'powertrain_inertia',
    'stoppie_force',
    'wheelie_force',
]

Array = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class ChassisParams:
    """Mass and geometry; lengths measured from the front tyre contact patch."""

    mass_kg: float = param('mass with rider', gt=0.0, le=2000.0)
    wheelbase_m: float = param('wheelbase', gt=0.5, le=3.0)
    l_cg_m: float = param('CoG distance behind the front contact patch', gt=0.0, le=3.0)
    h_cg_m: float = param('CoG height above ground', gt=0.0, le=2.0)
    front_wheel_inertia_kgm2: float = param('front wheel spin inertia', ge=0.0, le=10.0)
    rear_wheel_inertia_kgm2: float = param('rear wheel spin inertia', ge=0.0, le=10.0)
    gravity_mps2: float = param('gravitational acceleration', default=9.81, gt=9.7, lt=9.9)

    def validate(self) -> tuple[str, str] | None:
        """Cross-field check: the CoG lies between the contact patches."""
        if self.l_cg_m >= self.wheelbase_m:
            return 'l_cg_m', f'{self.l_cg_m} must be less than wheelbase_m {self.wheelbase_m}'
        return None


@dataclass(frozen=True, kw_only=True)
class AeroParams:
    """Body and winglet aerodynamics, F = ½ ρ V² C·A (4.37)."""

    cd_a_m2: float = param('body drag area', ge=0.0, le=2.0)
    cl_a_m2: float = param('body lift area (positive = lift)', ge=-2.0, le=2.0)
    l_b_m: float = param('body centre of pressure behind the front contact', ge=0.0, le=3.0)
    h_b_m: float = param('body centre of pressure height', ge=0.0, le=3.0)
    winglet_cl_a_m2: float = param('winglet downforce area (positive = down)', ge=-1.0, le=1.0)
    winglet_cd_a_m2: float = param('winglet drag area', ge=0.0, le=1.0)
    winglet_l_m: float = param('winglet position behind the front contact', ge=-1.0, le=3.0)
    winglet_h_m: float = param('winglet height', ge=0.0, le=3.0)
    air_density_kgpm3: float = param('air density', default=1.2, gt=0.5, lt=1.5)


@dataclass(frozen=True, kw_only=True)
class AeroForces:
    """Body and winglet forces at one speed (4.37), N; ``down`` positive = downforce."""

    drag_body_n: Array
    drag_winglet_n: Array
    down_body_n: Array
    down_winglet_n: Array

    @property
    def drag_n(self) -> Array:
        """Total drag."""
        return self.drag_body_n + self.drag_winglet_n

    @property
    def down_n(self) -> Array:
        """Total downforce (along the bike's z axis)."""
        return self.down_body_n + self.down_winglet_n


def aero_forces(aero: AeroParams, v_mps: ArrayLike) -> AeroForces:
    """Drag and downforce ½ρV²·CA of body and winglet (4.37)."""
    q = 0.5 * aero.air_density_kgpm3 * np.asarray(v_mps, dtype=float) ** 2
    return AeroForces(
        drag_body_n=q * aero.cd_a_m2,
        drag_winglet_n=q * aero.winglet_cd_a_m2,
        down_body_n=-q * aero.cl_a_m2,
        down_winglet_n=q * aero.winglet_cl_a_m2,
    )


def _rear_load_at_zero_force(vehicle: Vehicle, f: AeroForces, cos_phi: Array) -> Array:
    """Rear normal load with no tyre longitudinal force, from the pitch balance (4.27)."""
    c, a = vehicle.chassis, vehicle.aero
    moment = c.mass_kg * c.gravity_mps2 * c.l_cg_m + cos_phi * (
        f.drag_body_n * (a.h_b_m - c.h_cg_m)
        + f.drag_winglet_n * (a.winglet_h_m - c.h_cg_m)
        + f.down_body_n * a.l_b_m
        + f.down_winglet_n * a.winglet_l_m
    )
    return moment / c.wheelbase_m


def _total_load(vehicle: Vehicle, f: AeroForces, cos_phi: Array) -> Array:
    """Sum of the normal loads, from the vertical balance (4.25)."""
    c = vehicle.chassis
    return c.mass_kg * c.gravity_mps2 + f.down_n * cos_phi


def normal_loads(
    vehicle: Vehicle, v_mps: ArrayLike, roll_rad: ArrayLike, fx_total_n: ArrayLike
) -> tuple[Array, Array]:
    """(front, rear) ground-normal tyre loads for a total tyre force X (4.25, 4.27), N.

    Linear in X: the load transfer is ``X h cos φ / l_wb`` (the drag is accounted at its
    own height, ``m a_x = X − drag``). A negative load means that wheel has lifted.
    """
    f = aero_forces(vehicle.aero, v_mps)
    cos_phi = np.cos(np.asarray(roll_rad, dtype=float))
    c = vehicle.chassis
    transfer = np.asarray(fx_total_n, dtype=float) * c.h_cg_m * cos_phi / c.wheelbase_m
    rear = _rear_load_at_zero_force(vehicle, f, cos_phi) + transfer
    return _total_load(vehicle, f, cos_phi) - rear, rear


def wheelie_force(vehicle: Vehicle, v_mps: ArrayLike, roll_rad: ArrayLike) -> Array:
    """Total tyre force X at which the front load vanishes, F_fz = 0 (4.35), N."""
    f = aero_forces(vehicle.aero, v_mps)
    cos_phi = np.cos(np.asarray(roll_rad, dtype=float))
    c = vehicle.chassis
    front0 = _total_load(vehicle, f, cos_phi) - _rear_load_at_zero_force(vehicle, f, cos_phi)
    return front0 * c.wheelbase_m / (c.h_cg_m * cos_phi)


def stoppie_force(vehicle: Vehicle, v_mps: ArrayLike, roll_rad: ArrayLike) -> Array:
    """Total tyre force X (negative) at which the rear load vanishes, F_rz = 0 (4.36), N."""
    f = aero_forces(vehicle.aero, v_mps)
    cos_phi = np.cos(np.asarray(roll_rad, dtype=float))
    c = vehicle.chassis
    rear0 = _rear_load_at_zero_force(vehicle, f, cos_phi)
    return -rear0 * c.wheelbase_m / (c.h_cg_m * cos_phi)


def balance_residual(
    vehicle: Vehicle,
    v_mps: ArrayLike,
    roll_rad: ArrayLike,
    ax_mps2: ArrayLike,
    ay_mps2: ArrayLike,
    tyre_forces_n: tuple[ArrayLike, ...],
) -> Array:
    """Residuals of the six rigid-body balances (4.23–4.28), relative to m·g and m·g·l_wb.

    An independent 3-D check (vector sums of forces and of moments about the front contact,
    SAE axes) of a solution; ``tyre_forces_n`` is (Fx_f, Fx_r, Fy_f, Fy_r, Fz_f, Fz_r) with
    Fz the ground-normal loads. Returns an array ``(..., 6)``.
    """
    c, a = vehicle.chassis, vehicle.aero
    phi = np.asarray(roll_rad, dtype=float)
    fx_f, fx_r, fy_f, fy_r, fz_f, fz_r = (np.asarray(x, dtype=float) for x in tyre_forces_n)
    f = aero_forces(a, v_mps)
    shape = np.broadcast_shapes(phi.shape, fx_f.shape, np.shape(ax_mps2), np.shape(v_mps))
    zero = np.zeros(shape)
    up = np.stack([zero, -np.sin(phi) + zero, np.cos(phi) + zero], axis=-1)  # bike z axis

    def at(l_m: float, h_m: float) -> Array:
        return np.stack([zero - l_m, h_m * np.sin(phi) + zero, -h_m * np.cos(phi) + zero], -1)

    def vec(x: ArrayLike, y: ArrayLike, z: ArrayLike) -> Array:
        return np.stack([zero + np.asarray(u, dtype=float) for u in (x, y, z)], axis=-1)

    m, g = c.mass_kg, c.gravity_mps2
    loads = [
        (at(0.0, 0.0), vec(fx_f, fy_f, -fz_f)),
        (at(c.wheelbase_m, 0.0), vec(fx_r, fy_r, -fz_r)),
        (at(c.l_cg_m, c.h_cg_m), vec(-m * np.asarray(ax_mps2), -m * np.asarray(ay_mps2), m * g)),
        (at(a.l_b_m, a.h_b_m), vec(-f.drag_body_n, 0.0, 0.0) + f.down_body_n[..., None] * up),
        (
            at(a.winglet_l_m, a.winglet_h_m),
            vec(-f.drag_winglet_n, 0.0, 0.0) + f.down_winglet_n[..., None] * up,
        ),
    ]
    force = sum(fv for _, fv in loads)
    moment = sum(np.cross(r, fv) for r, fv in loads)
    return np.concatenate([force / (m * g), moment / (m * g * c.wheelbase_m)], axis=-1)


def powertrain_inertia(vehicle: Vehicle) -> float:
    """I_pt = I_rw + I_rot (N2/N1)² (4.39), kg·m²."""
    d = vehicle.driveline
    ratio = d.wheel_sprocket_teeth / d.motor_sprocket_teeth
    return vehicle.chassis.rear_wheel_inertia_kgm2 + d.rotor_inertia_kgm2 * ratio**2


def effective_mass(vehicle: Vehicle, kappa_rear: ArrayLike = 0.0) -> Array:
    """Equivalent translating mass m + I_fw/R_fw² + I_pt (1 + κ_r)/R_rw² (4.40–4.41), kg."""
    c, t = vehicle.chassis, vehicle.tyres
    kappa = np.asarray(kappa_rear, dtype=float)
    return (
        c.mass_kg
        + c.front_wheel_inertia_kgm2 / t.front_rolling_radius_m**2
        + powertrain_inertia(vehicle) * (1.0 + kappa) / t.rear_rolling_radius_m**2
    )
