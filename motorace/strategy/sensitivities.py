"""Design sensitivities: lap time per unit change of a design variable (thesis 7.2).

Central finite differences ``(t(p + h) − t(p − h)) / 2h`` of the planned lap time with the
chosen strategy. Each variant keeps the baseline plan's straights and sensitivity frontier
(the thesis drops its final optimisation step for the sweeps too) and re-solves the strategy
parameter on full laps against the same constraints, so the strategy adapts to the variant —
e.g. a heavier bike spends more energy per lap and must cut power earlier, which is why the
thesis' mass sensitivity doubles from global limits to the energy strategy. The search runs at
a tight tolerance so that its noise stays well below the differences.

Driveline efficiency is varied through the chain pin-joint friction (the chain's torque loss is
proportional to torque, 5.19–5.21); the efficiency change is measured on the drive map at
150 N·m and 50 m/s. The winglet break-even lift-to-drag ratio is ``(∂t/∂CdA) / (−∂t/∂ClA)``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from motorace.model.powertrain import build_drive_map
from motorace.model.vehicle import Vehicle
from motorace.strategy.deploy import to_limits
from motorace.strategy.laps import LapRunner
from motorace.strategy.strategies import Constraints, Plan, solve

__all__ = [
    'THESIS_TT',
    'Sensitivity',
    'driveline_efficiency_pct',
    'sensitivities',
    'winglet_break_even',
]

#: Thesis TT 2018 values (7.2), as d(lap time)/d(variable) per reported unit.
THESIS_TT = {
    'mass': (0.139, 0.261),  # global limits, energy strategy
    'energy': (-4.32,),
    'driveline_efficiency': (-1.92,),
    'rotor_inertia': (48.8,),
    'cd_a': (0.22,),
    'cl_a': (-0.0078,),
}
_SEARCH_TOL = 0.0005
_EFF_TORQUE_NM = 150.0
_EFF_SPEED_MPS = 50.0


@dataclass(frozen=True, kw_only=True)
class Sensitivity:
    """``d(lap time)/d(variable)`` in seconds per ``unit``."""

    name: str
    unit: str
    value: float
    step: float
    lap_time_minus_s: float
    lap_time_plus_s: float
    thesis: tuple[float, ...]

    def as_dict(self) -> dict[str, Any]:
        """JSON row."""
        return {
            'name': self.name,
            'unit': self.unit,
            'value': round(self.value, 5),
            'step': self.step,
            'lap_time_minus_s': round(self.lap_time_minus_s, 3),
            'lap_time_plus_s': round(self.lap_time_plus_s, 3),
            'thesis': list(self.thesis),
        }


def driveline_efficiency_pct(vehicle: Vehicle) -> float:
    """Motor-shaft-to-wheel torque efficiency at 150 N·m, 50 m/s (percent)."""
    drive = build_drive_map(vehicle)
    d = vehicle.driveline
    ideal = (
        _EFF_TORQUE_NM
        * d.wheel_sprocket_teeth
        / (d.motor_sprocket_teeth * vehicle.tyres.rear_rolling_radius_m)
    )
    return 100.0 * float(drive.wheel_force_from_torque(_EFF_SPEED_MPS, _EFF_TORQUE_NM)) / ideal


def _section(vehicle: Vehicle, section: str, **changes: float) -> Vehicle:
    return dataclasses.replace(
        vehicle, **{section: dataclasses.replace(getattr(vehicle, section), **changes)}
    )


Variant = Callable[[Vehicle, Constraints, float], tuple[Vehicle, Constraints]]


def _vary(section: str, key: str, scale: float = 1.0) -> Variant:
    def apply(v: Vehicle, c: Constraints, d: float) -> tuple[Vehicle, Constraints]:
        return _section(v, section, **{key: getattr(getattr(v, section), key) + d * scale}), c

    return apply


def _vary_energy(capacity_kwh: float) -> Variant:
    def apply(v: Vehicle, c: Constraints, d: float) -> tuple[Vehicle, Constraints]:
        if c.energy_kwh is not None:
            return v, dataclasses.replace(c, energy_kwh=c.energy_kwh + d)
        ah = v.battery.cell_capacity_ah * (capacity_kwh + d) / capacity_kwh
        return _section(v, 'battery', cell_capacity_ah=ah), c

    return apply


def sensitivities(plan: Plan, *, names: tuple[str, ...] | None = None) -> list[Sensitivity]:
    """Lap-time sensitivities of a plan's vehicle with the plan's strategy.

    Parameters
    ----------
    plan
        The baseline plan (its vehicle, course, constraints, straights and frontier).
    names
        Subset of ``mass, energy, driveline_efficiency, rotor_inertia, cd_a, cl_a``.
    """
    base = plan.runner
    veh = base.vehicle  # power cap and temperature limit already folded in
    mu = veh.driveline.chain_joint_friction
    d_mu = max(0.5 * mu, 0.02)
    eff = (
        driveline_efficiency_pct(_section(veh, 'driveline', chain_joint_friction=mu + d_mu))
        - driveline_efficiency_pct(_section(veh, 'driveline', chain_joint_friction=mu - d_mu))
    ) / (2.0 * d_mu)  # % per unit friction (negative)
    table: dict[str, tuple[str, float, float, Variant]] = {
        'mass': ('kg', 5.0, 1.0, _vary('chassis', 'mass_kg')),
        'energy': ('kWh', 0.5, 1.0, _vary_energy(base.capacity_kwh)),
        'driveline_efficiency': (
            '%',
            abs(eff) * d_mu,
            1.0,
            _vary('driveline', 'chain_joint_friction', 1.0 / eff),
        ),
        'rotor_inertia': ('kg·m²', 0.01, 1.0, _vary('driveline', 'rotor_inertia_kgm2')),
        'cd_a': ('0.001 m²', 0.005, 1e-3, _vary('aero', 'cd_a_m2')),
        'cl_a': ('0.001 m² (winglet downforce)', 0.02, 1e-3, _vary('aero', 'winglet_cl_a_m2')),
    }
    out = []
    for name in names or tuple(table):
        unit, h, per, variant = table[name]
        times = []
        for d in (-h, h):
            vehicle, cons = variant(veh, plan.constraints, d)
            runner = LapRunner(
                vehicle,
                base.track,
                max_cell_temp_c=base.max_cell_temp_c,
                initial_soc=base.initial_soc,
                initial_cell_temp_c=base.initial_cell_temp_c,
                conditions=base.conditions,
                workers=base.workers,
                mode=base.mode,
            )

            def limits_of(dep, runner=runner):
                return to_limits(dep, plan.straights, runner, vehicle='', track='', strategy='')

            _, lap, _, _ = solve(
                runner, plan.family, cons, limits_of, tol=_SEARCH_TOL, max_rounds=16
            )
            times.append(lap.lap_time_s)
        thesis = THESIS_TT[name]
        if name == 'mass':
            thesis = thesis[:1] if plan.strategy == 'global' else thesis[1:]
        out.append(
            Sensitivity(
                name=name,
                unit=unit,
                value=(times[1] - times[0]) / (2.0 * h) * per,
                step=h,
                lap_time_minus_s=times[0],
                lap_time_plus_s=times[1],
                thesis=thesis,
            )
        )
    return out


def winglet_break_even(rows: list[Sensitivity]) -> float | None:
    """Lift-to-drag ratio above which a winglet gains lap time: ``∂t/∂CdA / (−∂t/∂ClA)``."""
    by = {r.name: r.value for r in rows}
    if 'cd_a' not in by or 'cl_a' not in by or by['cl_a'] >= 0.0:
        return None
    return by['cd_a'] / -by['cl_a']
