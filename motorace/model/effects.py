"""The catalogue of hidden effects: named ways in which the "real" bike differs from its file.

``motorace synth --effect NAME=VALUE`` rides a :class:`RealBike` built by
:func:`apply_effects`; ``motorace diagnose`` names the effect back, with its parameter in the
same unit. Every :class:`Effect` has a name, a unit, a documented range (what tests draw
magnitudes from; values outside it are rejected), the nominal value (what the vehicle file
and sensor parameters already say, i.e. no effect) and a pure ``apply(bike, value)``.
It lives in the model (vehicle and sensor parameters only), below both the generator
(:mod:`motorace.synth`) and the diagnosis that names the effects back.

=========================  ======  ===============  ========================================
name                       unit    range (nominal)  what the real bike has
=========================  ======  ===============  ========================================
``tyre_grip``              ×       0.80–1.10 (1)    λμy front and rear scaled (GGV)
``aero_drag``              ×       0.80–1.30 (1)    CdA (body + winglets) scaled
``headwind_mps``           m/s     0–12 (0)         wind from the start-line heading
``battery_resistance``     ×       0.80–1.80 (1)    R0 and R1 maps (5.26) scaled: more sag
                                                    and more ohmic heat (5.24)
``series_resistance_ohm``  Ω       0–0.2 (0)        resistance outside the cells (connector,
                                                    busbar): voltage drop, no cell heat
``battery_hysteresis``     V       0–0.10 (0.03)    M1 per cell (5.22)
``battery_entropic_heat``  ×       0–3 (1)          dOCV/dT scaled (entropic heat, 5.24)
``motor_derate_c``         °C      80–120 (200)     winding temperature above which the
                                                    drive derates torque (see below)
``rolling_radius``         ×       0.97–1.03 (1)    front and rear rolling radii scaled
``road_gradient``          ×       0–1.5 (0)        scale on :func:`reference_gradient`,
                                                    an elevation profile the file lacks
``imu_lever_arm_m``        m       −0.2–0.2 (0)     IMU this much higher (base_link +z)
                                                    than the lever arm in the params
``gps_latency_s``          s       0–1 (0.25)       true GPS latency (params: 0.25 s)
=========================  ======  ===============  ========================================

Sensor calibration effects follow (``kind='sensor'``): the gain and offset of each logged
channel, :data:`~motorace.model.calibration.SENSOR_RANGES` (``current_offset_a``,
``current_gain``, ``voltage_gain``, ``voltage_offset_v``, ``temperature_offset_c``,
``torque_gain``, ``motor_speed_gain``, ``gps_speed_gain``, ``imu_ay_gain``); the truth is
unchanged, the sensors read ``gain × true + offset`` (:class:`RealBike.calibration`).

``headwind_mps`` blows from the bearing the bike rides at the start line
(:func:`wind_from_deg`), i.e. it is a headwind there and a crosswind/tailwind elsewhere, and
goes through :class:`~motorace.model.lapsim.LapOptions` (``wind_mps``, ``wind_from_deg``).

Rider effects follow (``kind='rider'``): the real bike's rider is not the full-effort rider
of the vehicle file (:class:`~motorace.model.rider.RiderParams`; the machine is unchanged):

=================================  ====  ============  ====================================
name                               unit  range (nom.)  what the real rider does
=================================  ====  ============  ====================================
``rider_corner_utilisation``       ×     0.80–1 (1)    uses this fraction of a_y,max
``rider_slow_corner_utilisation``  ×     0.75–1 (1)    … in corners slower than 25 m/s only
``rider_brake_utilisation``        ×     0.60–1 (1)    brakes at this fraction of X_min
``rider_liftoff_s``                s     0–2 (0)       coasts this long before braking
``rider_throttle_pickup_s``        s     0–2 (0)       holds the apex speed this long
``rider_warmup_utilisation``       ×     0.80–1 (1)    starts at this factor on u and b,
                                                       warm after 3 km (Pikes Peak, 6.4.2)
``rider_fatigue_per_km``           1/km  0–0.005 (0)   loses this much of u and b per km
=================================  ====  ============  ====================================

The motor derate needs the winding temperature, which the vehicle model lacks: the virtual
bike carries a lumped winding model (:class:`MotorThermal`, assumed values, not thesis):
copper loss ``1.5 R_s (T / k_t)²`` with ``k_t = 1.5 p ψ_e``, one thermal mass cooled to a
coolant, integrated exactly like the cells (5.25). Above ``motor_derate_c`` the torque cap
falls linearly over ``derate_band_k`` to ``min_torque_fraction`` of the peak demand. The
nominal 200 °C is never reached (no derate). The winding temperature is logged on
``/motor/temperature`` whatever the derate.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorace.errors import ConfigError, UsageError
from motorace.model.battery import CellTable, Pack, load_cell_table, ltv_filter
from motorace.model.calibration import SENSOR_RANGES, SensorCalibration
from motorace.model.rider import RiderParams
from motorace.model.sensors import GpsParams, ImuParams, SensorParams
from motorace.model.thermal import thermal_update
from motorace.model.track import Track
from motorace.model.vehicle import Vehicle

__all__ = [
    'EFFECTS',
    'Effect',
    'MotorThermal',
    'RealBike',
    'apply_effects',
    'describe_effects',
    'motor_torque_cap_nm',
    'parse_effects',
    'reference_gradient',
    'wind_from_deg',
    'winding_temperature_c',
]

Array = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class MotorThermal:
    """Lumped winding thermal model of the virtual bike (assumed values, not thesis).

    Parameters
    ----------
    heat_capacity_jpk
        Winding plus the stator teeth it heats quickly.
    conductance_wpk
        Winding to coolant.
    coolant_c
        Coolant (and initial winding) temperature.
    derate_band_k
        Above the derate temperature the torque cap falls linearly over this band …
    min_torque_fraction
        … to this fraction of the peak demand torque.
    """

    heat_capacity_jpk: float = 5000.0
    conductance_wpk: float = 12.0
    coolant_c: float = 50.0
    derate_band_k: float = 30.0
    min_torque_fraction: float = 0.2


_NOMINAL_SENSORS = SensorParams(
    imu=ImuParams(rate_hz=400.0), gps=GpsParams(rate_hz=10.0, latency_s=GpsParams().latency_s)
)


@dataclass(frozen=True, kw_only=True, eq=False)
class RealBike:
    """The bike the virtual rider actually rides: the file's vehicle plus hidden effects.

    Parameters
    ----------
    vehicle
        Physical parameters the real bike has (grip, drag, battery, radii).
    cell_table
        Its cells' OCV and dOCV/dT table.
    sensors
        Where its sensors really are and how they really behave (lever arm, latency).
    params_sensors
        What the sensor parameters say (the nominal setup the estimators assume).
    headwind_mps
        Wind speed from :func:`wind_from_deg`.
    gradient_scale
        Scale on :func:`reference_gradient` added to the course's own gradient.
    motor_derate_c
        Winding temperature above which the drive derates (inf: never).
    motor_thermal
        The winding thermal model.
    calibration
        How its sensors read against the truth (gains and offsets of the logged channels).
    effects
        The applied effects, ``{name: value}``.
    """

    vehicle: Vehicle
    cell_table: CellTable
    sensors: SensorParams
    params_sensors: SensorParams
    headwind_mps: float = 0.0
    gradient_scale: float = 0.0
    motor_derate_c: float = math.inf
    motor_thermal: MotorThermal = field(default_factory=MotorThermal)
    calibration: SensorCalibration = field(default_factory=SensorCalibration)
    effects: Mapping[str, float] = field(default_factory=dict)

    @staticmethod
    def nominal_sensors() -> SensorParams:
        """The default sensor parameters: IMU 400 Hz, GPS 10 Hz with 0.25 s latency."""
        return _NOMINAL_SENSORS

    @classmethod
    def nominal(cls, vehicle: Vehicle, sensors: SensorParams | None = None) -> RealBike:
        """The bike exactly as its files describe it (no hidden effect)."""
        sensors = sensors or _NOMINAL_SENSORS
        return cls(
            vehicle=vehicle,
            cell_table=load_cell_table(vehicle.battery.cell_table),
            sensors=sensors,
            params_sensors=sensors,
        )

    def pack(self) -> Pack:
        """Its battery pack (RC-1 with hysteresis and entropic heat)."""
        return Pack.from_vehicle(self.vehicle, table=self.cell_table)

    def course(self, track: Track) -> Track:
        """The course as ridden: the file's gradient plus the hidden elevation profile."""
        if self.gradient_scale == 0.0:
            return track
        grad = track.gradient + self.gradient_scale * reference_gradient(track)
        ds = track.segment_lengths()
        elev = track.elevation_m[0] + np.concatenate([[0.0], np.cumsum(grad[:-1] * ds[:-1])])
        return dataclasses.replace(track, gradient=grad, elevation_m=elev, has_elevation=True)

    def lap_options(self, track: Track) -> dict[str, float]:
        """The :class:`~motorace.model.lapsim.LapOptions` keywords of its weather."""
        return {'wind_mps': self.headwind_mps, 'wind_from_deg': wind_from_deg(track)}


@dataclass(frozen=True, kw_only=True)
class Effect:
    """One hidden effect: a named, unit-carrying difference of the real bike.

    ``apply(bike, value)`` returns a new :class:`RealBike`; ``value`` is what the real bike
    has, in ``unit``, within ``[low, high]``; ``nominal`` means no effect. ``kind`` is
    ``'physical'`` (the bike differs), ``'sensor'`` (a logged channel reads it wrongly) or
    ``'rider'`` (the rider uses less of the envelope than the vehicle file's rider).
    """

    name: str
    unit: str
    low: float
    high: float
    nominal: float
    doc: str
    apply: Callable[[RealBike, float], RealBike] = field(repr=False)
    kind: str = 'physical'

    def check(self, value: float) -> float:
        """``value`` as a float if it is nominal or in the documented range (else ConfigError)."""
        if value != self.nominal and not (math.isfinite(value) and self.low <= value <= self.high):
            raise ConfigError(
                '--effect',
                self.name,
                f'{value!r} is out of the documented range [{self.low}, {self.high}] {self.unit}',
            )
        return float(value)


def _vehicle(bike: RealBike, section: str, **changes: Any) -> RealBike:
    """``bike`` with fields of one vehicle section replaced."""
    part = dataclasses.replace(getattr(bike.vehicle, section), **changes)
    return dataclasses.replace(bike, vehicle=dataclasses.replace(bike.vehicle, **{section: part}))


def _scaled_map(coeffs: tuple[float, ...], k: float) -> tuple[float, ...]:
    """(5.26) coefficients whose map is ``k`` times the original: a1, a3, a4 scale."""
    a = list(coeffs)
    for i in (0, 2, 3):
        a[i] *= k
    return tuple(a)


def _tyre_grip(bike: RealBike, k: float) -> RealBike:
    t = bike.vehicle.tyres
    return _vehicle(
        bike,
        'tyres',
        lambda_mu_y_front=t.lambda_mu_y_front * k,
        lambda_mu_y_rear=t.lambda_mu_y_rear * k,
    )


def _aero_drag(bike: RealBike, k: float) -> RealBike:
    a = bike.vehicle.aero
    return _vehicle(bike, 'aero', cd_a_m2=a.cd_a_m2 * k, winglet_cd_a_m2=a.winglet_cd_a_m2 * k)


def _battery_resistance(bike: RealBike, k: float) -> RealBike:
    b = bike.vehicle.battery
    return _vehicle(
        bike,
        'battery',
        r0_coeffs=_scaled_map(b.r0_coeffs, k),
        r1_coeffs=_scaled_map(b.r1_coeffs, k),
        r_fixed_ohm=b.r_fixed_ohm * k,
    )


def _entropic(bike: RealBike, k: float) -> RealBike:
    table = bike.cell_table
    scaled = tuple(k * x for x in table.docv_dt_vpk)
    return dataclasses.replace(bike, cell_table=dataclasses.replace(table, docv_dt_vpk=scaled))


def _series_resistance(bike: RealBike, ohm: float) -> RealBike:
    return _vehicle(bike, 'battery', r_dc_ohm=bike.vehicle.battery.r_dc_ohm + ohm)


def _calibrated(name: str) -> Callable[[RealBike, float], RealBike]:
    def apply(bike: RealBike, value: float) -> RealBike:
        calibration = dataclasses.replace(bike.calibration, **{name: value})
        return dataclasses.replace(bike, calibration=calibration)

    return apply


def _sensor_effects() -> tuple[Effect, ...]:
    nominal = SensorCalibration()
    return tuple(
        Effect(
            name=name, unit=unit, low=low, high=high, nominal=getattr(nominal, name), doc=doc,
            apply=_calibrated(name), kind='sensor',
        )
        for name, (unit, low, high, doc) in SENSOR_RANGES.items()
    )  # fmt: skip


def _rolling_radius(bike: RealBike, k: float) -> RealBike:
    t = bike.vehicle.tyres
    return _vehicle(
        bike,
        'tyres',
        front_rolling_radius_m=t.front_rolling_radius_m * k,
        rear_rolling_radius_m=t.rear_rolling_radius_m * k,
    )


def _sensor(bike: RealBike, which: str, **changes: Any) -> RealBike:
    part = dataclasses.replace(getattr(bike.sensors, which), **changes)
    return dataclasses.replace(bike, sensors=dataclasses.replace(bike.sensors, **{which: part}))


def _lever_arm(bike: RealBike, dz: float) -> RealBike:
    x, y, z = bike.params_sensors.imu.lever_arm_m
    return _sensor(bike, 'imu', lever_arm_m=(x, y, z + dz))


_GPS_LATENCY_NOMINAL = _NOMINAL_SENSORS.gps.latency_s
_RIDER_WARMUP_M = 3000.0  # the thesis' Pikes Peak: apex speeds matched after ~3 km (6.4.2)


def _rider(field_name: str) -> Callable[[RealBike, float], RealBike]:
    """Apply: the real bike's rider with ``field_name`` at the value (the machine unchanged)."""

    def apply(bike: RealBike, value: float) -> RealBike:
        if value == EFFECTS[f'rider_{field_name}'].nominal:
            return bike  # no effect: the vehicle file's rider
        changes: dict[str, float] = {field_name: value}
        if field_name == 'warmup_utilisation' and bike.vehicle.rider.warmup_distance_m == 0.0:
            changes['warmup_distance_m'] = _RIDER_WARMUP_M
        return _vehicle(bike, 'rider', **changes)

    return apply


_RIDER_EFFECTS = (
    # field of RiderParams (the effect is rider_<field>), unit, low, high, doc
    ('corner_utilisation', '×', 0.8, 1.0, 'fraction of a_y,max the rider uses in corners'),
    ('slow_corner_utilisation', '×', 0.75, 1.0, 'the same in corners slower than 25 m/s only'),
    ('brake_utilisation', '×', 0.6, 1.0, 'fraction of the braking limit X_min the rider uses'),
    ('liftoff_s', 's', 0.0, 2.0, 'coast between closing the throttle and the braking point'),
    ('throttle_pickup_s', 's', 0.0, 2.0, 'apex speed held before the throttle opens'),
    ('warmup_utilisation', '×', 0.8, 1.0, 'factor on corner/brake use at the start, 1 at 3 km'),
    ('fatigue_per_km', '1/km', 0.0, 0.005, 'loss of corner and brake use per km ridden'),
)


def _rider_effects() -> tuple[Effect, ...]:
    full = RiderParams()
    return tuple(
        Effect(
            name=f'rider_{name}', unit=unit, low=low, high=high,
            nominal=1.0 if name == 'slow_corner_utilisation' else getattr(full, name),
            doc=doc, apply=_rider(name), kind='rider',
        )
        for name, unit, low, high, doc in _RIDER_EFFECTS
    )  # fmt: skip


EFFECTS: dict[str, Effect] = {
    e.name: e
    for e in (
        Effect(
            name='tyre_grip',
            unit='×',
            low=0.8,
            high=1.1,
            nominal=1.0,
            doc='scale on the lateral friction modifiers λμy, front and rear',
            apply=_tyre_grip,
        ),
        Effect(
            name='aero_drag',
            unit='×',
            low=0.8,
            high=1.3,
            nominal=1.0,
            doc='scale on the drag area CdA (body and winglets)',
            apply=_aero_drag,
        ),
        Effect(
            name='headwind_mps',
            unit='m/s',
            low=0.0,
            high=12.0,
            nominal=0.0,
            doc='wind speed, blowing against the bike on the start line (wind_from_deg)',
            apply=lambda b, v: dataclasses.replace(b, headwind_mps=v),
        ),
        Effect(
            name='battery_resistance',
            unit='×',
            low=0.8,
            high=1.8,
            nominal=1.0,
            doc='scale on the cell R0 and R1 maps (5.26): more sag and more ohmic heat',
            apply=_battery_resistance,
        ),
        Effect(
            name='series_resistance_ohm',
            unit='Ω',
            low=0.0,
            high=0.2,
            nominal=0.0,
            doc='resistance outside the cells (connector, busbar): voltage drop, no cell heat',
            apply=_series_resistance,
        ),
        Effect(
            name='battery_hysteresis',
            unit='V',
            low=0.0,
            high=0.1,
            nominal=0.03,
            doc='dynamic hysteresis M1 per cell (5.22)',
            apply=lambda b, v: _vehicle(b, 'battery', hysteresis_m1_v=v),
        ),
        Effect(
            name='battery_entropic_heat',
            unit='×',
            low=0.0,
            high=3.0,
            nominal=1.0,
            doc='scale on the entropic coefficient dOCV/dT (reversible heat, 5.24)',
            apply=_entropic,
        ),
        Effect(
            name='motor_derate_c',
            unit='°C',
            low=80.0,
            high=120.0,
            nominal=200.0,
            doc='winding temperature above which the drive derates torque',
            apply=lambda b, v: dataclasses.replace(b, motor_derate_c=v),
        ),
        Effect(
            name='rolling_radius',
            unit='×',
            low=0.97,
            high=1.03,
            nominal=1.0,
            doc='scale on the front and rear rolling radii',
            apply=_rolling_radius,
        ),
        Effect(
            name='road_gradient',
            unit='×',
            low=0.0,
            high=1.5,
            nominal=0.0,
            doc='scale on the reference elevation profile the course file lacks',
            apply=lambda b, v: dataclasses.replace(b, gradient_scale=v),
        ),
        Effect(
            name='imu_lever_arm_m',
            unit='m',
            low=-0.2,
            high=0.2,
            nominal=0.0,
            doc='IMU this much higher (base_link +z) than the lever arm in the params',
            apply=_lever_arm,
        ),
        Effect(
            name='gps_latency_s',
            unit='s',
            low=0.0,
            high=1.0,
            nominal=_GPS_LATENCY_NOMINAL,
            doc=f'true GPS latency (the params say {_GPS_LATENCY_NOMINAL} s)',
            apply=lambda b, v: _sensor(b, 'gps', latency_s=v),
        ),
        *_sensor_effects(),
        *_rider_effects(),
    )
}
"""The catalogue, by name, in a stable order."""


def _effect(name: str) -> Effect:
    if name not in EFFECTS:
        close = difflib.get_close_matches(name, list(EFFECTS), n=1)
        hint = f' (did you mean {close[0]!r}?)' if close else ''
        raise UsageError(f'--effect: unknown effect {name!r}{hint}; see --list-effects')
    return EFFECTS[name]


def apply_effects(
    vehicle: Vehicle, effects: Mapping[str, float], *, sensors: SensorParams | None = None
) -> RealBike:
    """The real bike: ``vehicle`` (and the sensor params) with the named effects applied.

    Parameters
    ----------
    vehicle
        The nominal vehicle file.
    effects
        ``{name: value}``, values in each effect's unit and documented range.
    sensors
        The nominal sensor parameters (default: IMU 400 Hz, GPS 10 Hz, latency 0.25 s).

    Raises
    ------
    UsageError
        Unknown effect name.
    ConfigError
        Value outside the documented range.
    """
    bike = RealBike.nominal(vehicle, sensors)
    applied: dict[str, float] = {}
    for name, value in effects.items():
        effect = _effect(name)
        applied[name] = effect.check(float(value))
    for name in EFFECTS:  # catalogue order, so the result does not depend on dict order
        if name in applied:
            bike = EFFECTS[name].apply(bike, applied[name])
    return dataclasses.replace(bike, effects=applied)


def parse_effects(items: Iterable[str]) -> dict[str, float]:
    """``['tyre_grip=0.9', ...]`` (the repeated ``--effect`` option) to ``{name: value}``."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition('=')
        name = name.strip()
        if not sep or not name:
            raise UsageError(f'--effect {item!r}: expected NAME=VALUE')
        effect = _effect(name)
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f'--effect {item!r}: {text!r} is not a number') from None
        if name in out:
            raise UsageError(f'--effect {name} given twice')
        out[name] = effect.check(value)
    return out


def describe_effects() -> list[dict[str, Any]]:
    """The catalogue as plain rows (``motorace synth --list-effects``)."""
    return [
        {
            'name': e.name,
            'unit': e.unit,
            'low': e.low,
            'high': e.high,
            'nominal': e.nominal,
            'kind': e.kind,
            'doc': e.doc,
        }
        for e in EFFECTS.values()
    ]


# ---------------------------------------------------------------------- course, weather

_GRADE_HARMONICS = ((1, 0.6, 0.3), (2, 0.3, 2.1), (3, 0.25, 4.0), (5, 0.15, 1.2))
_GRADE_REF = 0.03


def reference_gradient(track: Track) -> Array:
    """Reference gradient ``dz/ds`` of the hidden elevation profile (scale 1), per point.

    ``0.03 Σ c_k cos(2π k s / L + φ_k)`` over the harmonics k = 1, 2, 3, 5 with fixed
    ``c_k`` (0.6, 0.3, 0.25, 0.15) and phases: peak gradient about 3 %, and the elevation
    closes over a lap (every term integrates to zero over the course length L).
    """
    x = 2.0 * math.pi * np.asarray(track.s_m, dtype=float) / track.length_m
    terms = np.array([c * np.cos(k * x + p) for k, c, p in _GRADE_HARMONICS])
    return _GRADE_REF * terms.sum(axis=0)


def wind_from_deg(track: Track) -> float:
    """Bearing (from north, clockwise) the bike rides at the start line: the wind source."""
    e, n = track.east_m, track.north_m
    if track.closed:
        de, dn = e[1] - e[-1], n[1] - n[-1]
    else:
        de, dn = e[1] - e[0], n[1] - n[0]
    return math.degrees(math.atan2(de, dn)) % 360.0


# ---------------------------------------------------------------------- motor winding


def winding_temperature_c(
    vehicle: Vehicle,
    thermal: MotorThermal,
    torque_nm: ArrayLike,
    dt_s: ArrayLike,
    t0_c: float | None = None,
) -> Array:
    """Winding temperature at each sample (before its step) under the motor torque profile.

    Copper loss ``1.5 R_s (T / k_t)²``, ``k_t = 1.5 p ψ_e(0)``; exact exponential update of
    one thermal mass cooled to the coolant (the cells' 5.25 integrator, no radiation).
    """
    m = vehicle.motor
    kt = 1.5 * m.pole_pairs * m.psi_e_poly_wb[-1]
    torque = np.asarray(torque_nm, dtype=float)
    heat = 1.5 * m.stator_resistance_ohm * (torque / kt) ** 2
    dt = np.broadcast_to(np.asarray(dt_s, dtype=float), torque.shape)
    t0 = thermal.coolant_c if t0_c is None else t0_c
    a, u = thermal_update(
        t0, heat, thermal.conductance_wpk, thermal.coolant_c, dt, thermal.heat_capacity_jpk
    )
    return ltv_filter(a, u, t0)[:-1]


def motor_torque_cap_nm(vehicle: Vehicle, bike: RealBike, winding_c: ArrayLike) -> Array:
    """Torque cap of the derating drive at the winding temperature (inf below the threshold)."""
    th = bike.motor_thermal
    peak = max(vehicle.motor.demand_torque_nm)
    excess = (np.asarray(winding_c, dtype=float) - bike.motor_derate_c) / th.derate_band_k
    frac = np.clip(1.0 - excess, th.min_torque_fraction, 1.0)
    return np.where(excess > 0.0, peak * frac, np.inf)
