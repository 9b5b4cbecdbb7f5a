"""Race-day conditions and the air along the course (ISA barometric formula).

The thesis takes the air density as a constant (ρ in 4.37, the chassis file's
``aero.air_density_kgpm3`` = 1.2 kg/m³). At Pikes Peak (start 2,862 m, finish 4,302 m) the
air is a third thinner, and drag, winglet downforce and the cooling duct's air mass flow all
scale with it. :class:`Conditions` is the day's weather at the start line; :func:`air_along`
carries it along the course's elevation with the troposphere of the International Standard
Atmosphere (ICAO Doc 7488, ISO 2533:1975; constant lapse rate L = 6.5 K/km):

    T(z) = T_ref − L (z − z_ref)
    p(z) = p_ref (T(z) / T_ref)^(g₀ / (R L))          (barometric formula, L ≠ 0)
    ρ    = p / (R T)                                  (ideal gas, dry air)

with g₀ = 9.80665 m/s², R = 287.05287 J/(kg·K) (g₀/(R L) = 5.2559). Altitudes are
geopotential metres (≈ geometric: 2.5 m apart at 4 km).

Where no air is given (``Conditions()``: no temperature, pressure or altitude), the lap is run
as before: the vehicle file's constant density and an ambient of 25 °C for the pack, so every
earlier result is unchanged. Give any of them and the atmosphere applies: the reference point
is the start line at ``altitude_m`` (default: the course's own elevation there), its pressure
``pressure_pa`` (default: ISA at that altitude) and temperature ``air_temp_c`` (default: ISA
at that altitude).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorace.config import build, load_yaml, param
from motorace.errors import ConfigError

__all__ = [
    'AMBIENT_C',
    'GAS_CONSTANT_AIR_JPKGK',
    'ISA_LAPSE_RATE_KPM',
    'ISA_PRESSURE_PA',
    'ISA_TEMPERATURE_K',
    'STANDARD_GRAVITY_MPS2',
    'Air',
    'Conditions',
    'air_along',
    'air_density_kgpm3',
    'barometric_pressure_pa',
    'isa_pressure_pa',
    'isa_temperature_k',
    'load_conditions',
]

Array = NDArray[np.float64]

ISA_TEMPERATURE_K = 288.15  # sea level (ISO 2533)
ISA_PRESSURE_PA = 101_325.0  # sea level
ISA_LAPSE_RATE_KPM = 0.0065  # troposphere, below 11 km
STANDARD_GRAVITY_MPS2 = 9.80665
GAS_CONSTANT_AIR_JPKGK = 287.05287  # R* / M of dry air (ISO 2533)
AMBIENT_C = 25.0  # the pack's ambient air when no conditions are given (as before)
_KELVIN = 273.15
_EXPONENT = STANDARD_GRAVITY_MPS2 / (GAS_CONSTANT_AIR_JPKGK * ISA_LAPSE_RATE_KPM)


def isa_temperature_k(altitude_m: ArrayLike) -> Array:
    """ISA temperature at a (geopotential) altitude in the troposphere, K."""
    return ISA_TEMPERATURE_K - ISA_LAPSE_RATE_KPM * np.asarray(altitude_m, dtype=float)


def barometric_pressure_pa(
    altitude_m: ArrayLike, ref_pressure_pa: float, ref_temperature_k: float, ref_altitude_m: float
) -> Array:
    """Pressure at ``altitude_m`` from a reference point, barometric formula with L = 6.5 K/km."""
    t = ref_temperature_k - ISA_LAPSE_RATE_KPM * (np.asarray(altitude_m, float) - ref_altitude_m)
    return ref_pressure_pa * (t / ref_temperature_k) ** _EXPONENT


def isa_pressure_pa(altitude_m: ArrayLike) -> Array:
    """ISA pressure at a (geopotential) altitude in the troposphere, Pa."""
    return barometric_pressure_pa(altitude_m, ISA_PRESSURE_PA, ISA_TEMPERATURE_K, 0.0)


def air_density_kgpm3(pressure_pa: ArrayLike, temperature_k: ArrayLike) -> Array:
    """Dry-air density ρ = p / (R T), kg/m³."""
    return np.asarray(pressure_pa, dtype=float) / (
        GAS_CONSTANT_AIR_JPKGK * np.asarray(temperature_k, dtype=float)
    )


@dataclass(frozen=True, kw_only=True)
class Conditions:
    """The day's weather at the start line (a ``conditions`` YAML file has these keys).

    ``None`` = not given (see the module docstring: nothing given = as before).
    The wind blows from the bearing ``wind_from_deg`` (0 = from north, clockwise).
    """

    air_temp_c: float | None = param(
        'air temperature at the start line [°C]', default=None, ge=-40.0, le=60.0
    )
    pressure_pa: float | None = param(
        'static air pressure at the start line [Pa]', default=None, ge=30_000.0, le=110_000.0
    )
    altitude_m: float | None = param(
        'altitude of the start line above sea level [m]', default=None, ge=-500.0, le=8000.0
    )
    wind_mps: float = param('wind speed [m/s]', default=0.0, ge=0.0, le=60.0)
    wind_from_deg: float = param(
        'bearing the wind blows from [deg]', default=0.0, ge=-360.0, le=360.0
    )

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            low, high = f.metadata['ge'], f.metadata['le']
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ConfigError('conditions', f.name, f'must be a finite number, got {value!r}')
            if not low <= value <= high:
                raise ConfigError('conditions', f.name, f'{value!r} out of [{low:g}, {high:g}]')

    @property
    def has_atmosphere(self) -> bool:
        """Whether any of temperature, pressure or altitude is given."""
        return any(x is not None for x in (self.air_temp_c, self.pressure_pa, self.altitude_m))

    @property
    def ambient_c(self) -> float:
        """The air temperature at the start for a node without a course (the battery estimator).

        ``air_temp_c``; else ISA at ``altitude_m`` (sea level if only the pressure is given)
        when the atmosphere applies; else 25 °C, as before.
        """
        if self.air_temp_c is not None:
            return self.air_temp_c
        if self.has_atmosphere:
            return float(isa_temperature_k(self.altitude_m or 0.0)) - _KELVIN
        return AMBIENT_C

    def with_wind(self, wind_mps: float, wind_from_deg: float) -> Conditions:
        """These conditions with another wind added (vector sum of the two)."""
        if wind_mps == 0.0:
            return self
        a, b = math.radians(self.wind_from_deg), math.radians(wind_from_deg)
        east = self.wind_mps * math.sin(a) + wind_mps * math.sin(b)
        north = self.wind_mps * math.cos(a) + wind_mps * math.cos(b)
        return dataclasses.replace(
            self,
            wind_mps=math.hypot(east, north),
            wind_from_deg=math.degrees(math.atan2(east, north)),
        )


@dataclass(frozen=True, eq=False)
class Air:
    """The air along the course: per point density (kg/m³) and temperature (°C)."""

    density_kgpm3: Array
    temperature_c: Array


def air_along(conditions: Conditions, elevation_m: ArrayLike, default_density_kgpm3: float) -> Air:
    """Air density and temperature at each course point (``elevation_m[0]`` is the start).

    Nothing given: ``default_density_kgpm3`` and 25 °C throughout (the model as before).
    Otherwise the start line is at ``altitude_m`` (default ``elevation_m[0]``) and the
    course rises and falls from it by its own elevation profile.
    """
    z_course = np.asarray(elevation_m, dtype=float)
    if not conditions.has_atmosphere:
        return Air(
            density_kgpm3=np.full(z_course.shape, default_density_kgpm3),
            temperature_c=np.full(z_course.shape, AMBIENT_C),
        )
    z0 = float(z_course[0]) if conditions.altitude_m is None else conditions.altitude_m
    z = z0 + (z_course - z_course[0])
    t_ref = (
        float(isa_temperature_k(z0))
        if conditions.air_temp_c is None
        else conditions.air_temp_c + _KELVIN
    )
    p_ref = conditions.pressure_pa
    if p_ref is None:
        p_ref = float(isa_pressure_pa(z0))
    t = t_ref - ISA_LAPSE_RATE_KPM * (z - z0)
    p = barometric_pressure_pa(z, p_ref, t_ref, z0)
    return Air(density_kgpm3=air_density_kgpm3(p, t), temperature_c=t - _KELVIN)


def load_conditions(path: str | Path) -> Conditions:
    """A ``conditions`` YAML file (keys as :class:`Conditions`); ConfigError naming the key."""
    return build(Conditions, load_yaml(path), str(path))
