"""Candidate causes: named model extensions with one parameter and a prior range each.

Names, units, nominal values and prior ranges are those of the hidden-effect catalogue of
``motorace synth --effect`` (:data:`motorace.model.effects.EFFECTS`, imported, not copied):
a parameter is what the real bike has, in the unit given. Each cause names the
channel groups of :mod:`motorace.diagnosis.channels` whose forward model it changes, the
channels it **touches** (whose prediction it may move; every other channel's prediction it
leaves exactly as it is), the channel its gain is measured on, its kind (``physical`` or
``sensor``: a mis-calibrated logged channel) and how to write it into a vehicle file
(:meth:`Cause.extend`). Physics that differ in what they change are separate causes: cell
resistance (``battery_resistance``: voltage and cell heat) against a resistance outside the
cells (``series_resistance_ohm``: voltage only). The hysteresis M1 touches both: the heat
(5.24) is ``i (V − OCV + T dOCV/dT)`` with the terminal voltage (5.27) holding ``M1 h``.

Sensor causes that no log can see are left out: a thermistor offset (the air is at the
start temperature, so the whole thermal chain moves with it), a pack-voltage offset (the
fitted start SOC takes it up), the IMU's lateral accelerometer scale (a leaning bike's
body-frame lateral force is near zero in a steady turn: a scale on it moves almost nothing).

Adding one: subclass :class:`Cause`, give its fields, override ``extend`` if it maps to
vehicle parameters, read ``effects[name]`` in the forward model, and add its gain channel,
groups and touched channels to ``_CHANNEL_OF``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from motorace.diagnosis.channels import CHANNELS, scaled_grip
from motorace.model.effects import EFFECTS
from motorace.model.vehicle import Vehicle

__all__ = ['CATALOGUE', 'Cause', 'by_name', 'invisible_effects', 'nominal_effects']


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
    touches
        Channels whose predictions depend on it (the others never move with it).
    kind
        ``'physical'`` or ``'sensor'``.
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
    touches: tuple[str, ...]
    kind: str = 'physical'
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
        from motorace.diagnosis.battery import scaled_battery
        from motorace.model.battery import Pack

        m1 = vehicle.battery.hysteresis_m1_v
        pack = scaled_battery(Pack.from_vehicle(vehicle), value, m1, 1.0)
        return dataclasses.replace(vehicle, battery=pack.params)


@dataclass(frozen=True, kw_only=True)
class _Series(Cause):
    def extend(self, vehicle: Vehicle, value: float) -> Vehicle:
        battery = dataclasses.replace(
            vehicle.battery, r_dc_ohm=vehicle.battery.r_dc_ohm + float(value)
        )
        return dataclasses.replace(vehicle, battery=battery)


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
    'torque_gain': 0.01,
    'headwind_mps': 0.1,
    'road_gradient': 0.1,
    'imu_lever_arm_m': 0.05,
    'battery_entropic_heat': 0.15,
}

_V, _T = 'pack_voltage', 'cell_temperature'
_SPEED_CHANNELS = ('motor_speed', 'acceleration', 'lateral_acceleration', 'apex_lateral')
_CHANNEL_OF: dict[str, tuple[str, tuple[str, ...], tuple[str, ...], type[Cause]]] = {
    # name: (gain channel, groups, touched channels, class)
    'tyre_grip': ('apex_lateral', ('grip',), ('apex_lateral',), _Grip),
    'aero_drag': ('acceleration', ('longitudinal',), ('acceleration',), _Drag),
    'headwind_mps': ('acceleration', ('longitudinal',), ('acceleration',), Cause),
    'battery_resistance': (_V, ('battery',), (_V, _T), _Resistance),
    'series_resistance_ohm': (_V, ('battery',), (_V,), _Series),
    'battery_hysteresis': (_V, ('battery',), (_V, _T), _Hysteresis),  # V_hyst i heats (5.24)
    'battery_entropic_heat': (_T, ('battery',), (_T,), Cause),
    'motor_derate_c': ('motor_torque', ('torque',), ('motor_torque',), Cause),
    'rolling_radius': (
        'motor_speed',
        ('speed', 'longitudinal', 'imu', 'grip'),
        _SPEED_CHANNELS,
        _Radius,
    ),
    'road_gradient': ('acceleration', ('longitudinal',), ('acceleration',), Cause),
    'imu_lever_arm_m': ('lateral_acceleration', ('imu',), ('lateral_acceleration',), Cause),
    'gps_latency_s': ('motor_speed', ('speed',), ('motor_speed',), Cause),
    'current_offset_a': (_V, ('battery',), (_V, _T), Cause),
    'current_gain': (_V, ('battery',), (_V, _T), Cause),
    'voltage_gain': (_V, ('battery',), (_V,), Cause),
    'torque_gain': (
        'acceleration',
        ('longitudinal', 'torque'),
        ('acceleration', 'motor_torque'),
        Cause,
    ),
    'motor_speed_gain': (
        'motor_speed',
        ('speed', 'longitudinal', 'imu', 'grip'),
        _SPEED_CHANNELS,
        Cause,
    ),
    'gps_speed_gain': ('motor_speed', ('gps', 'speed'), ('gps_speed', 'motor_speed'), Cause),
}
_INVISIBLE = ('temperature_offset_c', 'voltage_offset_v', 'imu_ay_gain')  # see the module doc


def _catalogue() -> tuple[Cause, ...]:
    """One cause per hidden effect of ``motorace synth``, with its name, unit and range."""
    out = []
    for name, (channel, groups, touches, cls) in _CHANNEL_OF.items():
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
                touches=touches,
                kind=e.kind,
                resolution=_RESOLUTION.get(name, 0.0),
            )
        )
    return tuple(out)


CATALOGUE: tuple[Cause, ...] = _catalogue()
"""Every candidate cause: the effect catalogue but for the sensor effects no log can see."""


def by_name(name: str) -> Cause:
    """The cause called ``name`` (KeyError lists the names)."""
    for cause in CATALOGUE:
        if cause.name == name:
            return cause
    raise KeyError(f'unknown cause {name!r} (known: {", ".join(c.name for c in CATALOGUE)})')


def nominal_effects(vehicle: Vehicle) -> dict[str, float]:
    """Every cause at its nominal value: the parameters of the nominal model."""
    return {c.name: c.nominal_value(vehicle) for c in CATALOGUE}


def invisible_effects() -> tuple[str, ...]:
    """Effects of the synth catalogue with no cause: no log can tell them (module doc)."""
    return _INVISIBLE
