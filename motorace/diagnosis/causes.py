"""Candidate causes: named model extensions with one parameter and a prior range each.

Names, units, nominal values and prior ranges are those of the hidden-effect catalogue of
``motorace synth --effect`` (:data:`motorace.model.effects.EFFECTS`, imported, not copied):
a parameter is what the real bike has, in the unit given. Each cause names the
channel groups of :mod:`motorace.diagnosis.channels` whose forward model it changes, the
channel its gain is measured on, and how to write it into a vehicle file
(:meth:`Cause.extend`). Adding one: subclass :class:`Cause`, give its fields, override
``extend`` if it maps to vehicle parameters, read ``effects[name]`` in the forward model, and
add its gain channel and groups to ``_CHANNEL_OF``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from motorace.diagnosis.channels import CHANNELS, scaled_grip
from motorace.model.effects import EFFECTS
from motorace.model.vehicle import Vehicle

__all__ = ['CATALOGUE', 'Cause', 'by_name', 'nominal_effects']


@dataclass(frozen=True, kw_only=True)
class Cause:
    """One candidate cause: a model extension with one bounded parameter.

    Attributes
    ----------
    name, unit, doc
        Effect name (as ``--effect``), its unit and meaning.
    nominal
        Value of the nominal model (what the vehicle file says), or ``None`` to read it
        from the vehicle with :meth:`nominal_value`.
    low, high
        Prior range of the real bike's value.
    channel
        The channel the cause's gain is measured on.
    groups
        Channel groups whose predictions depend on the parameter.
    resolution
        Smallest departure from nominal the forward model can tell from its own
        approximations; a fit closer to nominal is never significant.
    """

    name: str
    unit: str
    doc: str
    nominal: float | None
    low: float
    high: float
    channel: str
    groups: tuple[str, ...]
    resolution: float = 0.0

    def nominal_value(self, vehicle: Vehicle) -> float:
        """The parameter's value in the nominal model of ``vehicle``."""
        assert self.nominal is not None
        return self.nominal

    def requires(self) -> tuple[str, ...]:
        """Log signals needed to see the cause (those of its gain channel)."""
        return CHANNELS[self.channel].requires

    def extend(self, vehicle: Vehicle, value: float) -> Vehicle | None:
        """The vehicle with the cause included, or ``None`` if no vehicle key holds it."""
        return None


@dataclass(frozen=True, kw_only=True)
class _Hysteresis(Cause):
    def nominal_value(self, vehicle: Vehicle) -> float:
        return vehicle.battery.hysteresis_m1_v

    def extend(self, vehicle: Vehicle, value: float) -> Vehicle:
        battery = dataclasses.replace(vehicle.battery, hysteresis_m1_v=float(value))
        return dataclasses.replace(vehicle, battery=battery)


@dataclass(frozen=True, kw_only=True)
class _Resistance(Cause):
    def extend(self, vehicle: Vehicle, value: float) -> Vehicle:
        from motorace.diagnosis.channels import scaled_battery
        from motorace.model.battery import Pack

        m1 = vehicle.battery.hysteresis_m1_v
        pack = scaled_battery(Pack.from_vehicle(vehicle), value, m1, 1.0)
        return dataclasses.replace(vehicle, battery=pack.params)


@dataclass(frozen=True, kw_only=True)
class _Grip(Cause):
    def extend(self, vehicle: Vehicle, value: float) -> Vehicle:
        return scaled_grip(vehicle, value)


@dataclass(frozen=True, kw_only=True)
class _Drag(Cause):
    def extend(self, vehicle: Vehicle, value: float) -> Vehicle:
        a = vehicle.aero
        aero = dataclasses.replace(
            a, cd_a_m2=a.cd_a_m2 * value, winglet_cd_a_m2=a.winglet_cd_a_m2 * value
        )
        return dataclasses.replace(vehicle, aero=aero)


@dataclass(frozen=True, kw_only=True)
class _Radius(Cause):
    def extend(self, vehicle: Vehicle, value: float) -> Vehicle:
        t = vehicle.tyres
        tyres = dataclasses.replace(
            t,
            front_rolling_radius_m=t.front_rolling_radius_m * value,
            rear_rolling_radius_m=t.rear_rolling_radius_m * value,
        )
        return dataclasses.replace(vehicle, tyres=tyres)


# What the forward models' own approximations fit on logs without any effect (largest
# departure over 20 null virtual-bike rides of 2-12 laps, x1.5, rounded up): rider pace and
# path curvature at the apexes; static-load rolling resistance and held torque on the
# straights; the steady-turn lean against the bike's finite roll rate; the temperature's
# start value.
_RESOLUTION = {
    'tyre_grip': 0.05,
    'aero_drag': 0.02,
    'headwind_mps': 0.1,
    'road_gradient': 0.1,
    'imu_lever_arm_m': 0.05,
    'battery_entropic_heat': 0.15,
}

_CHANNEL_OF = {
    'tyre_grip': ('apex_lateral', ('grip',), _Grip),
    'aero_drag': ('acceleration', ('longitudinal',), _Drag),
    'headwind_mps': ('acceleration', ('longitudinal',), Cause),
    'battery_resistance': ('pack_voltage', ('battery',), _Resistance),
    'battery_hysteresis': ('pack_voltage', ('battery',), _Hysteresis),
    'battery_entropic_heat': ('cell_temperature', ('battery',), Cause),
    'motor_derate_c': ('motor_torque', ('torque',), Cause),
    'rolling_radius': ('motor_speed', ('speed', 'longitudinal', 'imu', 'grip'), _Radius),
    'road_gradient': ('acceleration', ('longitudinal',), Cause),
    'imu_lever_arm_m': ('lateral_acceleration', ('imu',), Cause),
    'gps_latency_s': ('motor_speed', ('speed',), Cause),
}


def _catalogue() -> tuple[Cause, ...]:
    """One cause per hidden effect of ``motorace synth``, with its name, unit and range."""
    out = []
    for name, (channel, groups, cls) in _CHANNEL_OF.items():
        e = EFFECTS[name]
        out.append(
            cls(
                name=name,
                unit=e.unit,
                doc=e.doc,
                nominal=None if cls is _Hysteresis else e.nominal,
                low=e.low,
                high=e.high,
                channel=channel,
                groups=groups,
                resolution=_RESOLUTION.get(name, 0.0),
            )
        )
    return tuple(out)


CATALOGUE: tuple[Cause, ...] = _catalogue()
"""Every candidate cause, in the order of the issue's list."""


def by_name(name: str) -> Cause:
    """The cause called ``name`` (KeyError lists the names)."""
    for cause in CATALOGUE:
        if cause.name == name:
            return cause
    raise KeyError(f'unknown cause {name!r} (known: {", ".join(c.name for c in CATALOGUE)})')


def nominal_effects(vehicle: Vehicle) -> dict[str, float]:
    """Every cause at its nominal value: the parameters of the nominal model."""
    return {c.name: c.nominal_value(vehicle) for c in CATALOGUE}
