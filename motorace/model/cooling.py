"""Cell-edge air-cooling duct: heat transfer and drag (thesis ch. 7.1.3, eqs. 7.1–7.4).

Air flows through rectangular channels of width W (the edge gap between cells) and height H
over the pouch-cell edges. The rectangular duct is treated as circular with the hydraulic
diameter ``D_h = 2 W H / (W + H)``. The Nusselt number is Gnielinski's simplified form
``0.0214 (Re^0.8 − 100) Pr^0.4`` above Re 2300 (7.1) and Nusselt–Graetz
``1.61 (Pe D_h / L)^(1/3)`` below (7.2); ``h = Nu k_air / D_h``. Heat removed is
``h H L (T_batt − T_air)`` per channel (7.4). Friction is Darcy ``f = 0.075`` (very rough,
cell edges) above Re 2300 and ``64/Re`` below; the drag is the pressure loss
``Δp = f (L/D_h) ½ ρ v²`` times the channel cross-section ``W H`` (7.3 as printed lacks the
H factor, read here as an OCR loss; the force must scale with the flow area). Duct air speed is
``ratio × road speed``, capped at 100 m/s. Air properties: dry air near 300 K; the
Reynolds number scales with the air density (``ν = μ / ρ``, μ held at its 300 K value), so
thin air (altitude) carries less heat at the same speed (not thesis: it takes sea level).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorace.config import param

if TYPE_CHECKING:
    from motorace.model.vehicle import Vehicle

__all__ = [
    'AIR_CONDUCTIVITY_WPMK',
    'AIR_DENSITY_300K_KGPM3',
    'AIR_KINEMATIC_VISCOSITY_M2PS',
    'AIR_PRANDTL',
    'DuctParams',
    'duct_cd_a_m2',
    'duct_conductance_wpk',
    'duct_drag_n',
    'hydraulic_diameter_m',
    'nusselt',
    'with_duct_drag',
]

AIR_CONDUCTIVITY_WPMK = 0.0263
AIR_KINEMATIC_VISCOSITY_M2PS = 1.59e-5
AIR_PRANDTL = 0.707
AIR_DENSITY_300K_KGPM3 = 1.177  # the density at which ν above holds (1 atm, 300 K)
_RE_TRANSITION = 2300.0
_F_ROUGH = 0.075


@dataclass(frozen=True, kw_only=True)
class DuctParams:
    """Geometry of the cell-edge cooling channels of the whole pack (7.1–7.4)."""

    enabled: bool = param('whether the bike has the duct fitted')
    width_m: float = param('channel width W (edge gap between cells)', gt=0.0, le=0.1)
    height_m: float = param('channel height H', gt=0.0, le=0.5)
    length_m: float = param('channel length L along the flow', gt=0.0, le=5.0)
    channels: int = param('number of parallel channels in the pack', gt=0, le=10000)
    speed_ratio: float = param('duct air speed / road speed', gt=0.0, le=2.0)
    max_speed_mps: float = param('upper bound on duct air speed', default=100.0, gt=0.0)


def hydraulic_diameter_m(duct: DuctParams) -> float:
    """``D_h = 4 A / P = 2 W H / (W + H)`` of one channel."""
    return 2.0 * duct.width_m * duct.height_m / (duct.width_m + duct.height_m)


def _duct_speed_re(
    duct: DuctParams, speed_mps: ArrayLike, air_density_kgpm3: ArrayLike | None = None
) -> tuple[NDArray, NDArray]:
    v = np.minimum(
        duct.speed_ratio * np.abs(np.asarray(speed_mps, dtype=float)), duct.max_speed_mps
    )
    re = v * hydraulic_diameter_m(duct) / AIR_KINEMATIC_VISCOSITY_M2PS
    if air_density_kgpm3 is not None:
        re = re * (np.asarray(air_density_kgpm3, dtype=float) / AIR_DENSITY_300K_KGPM3)
    return v, re


def nusselt(duct: DuctParams, reynolds: ArrayLike) -> NDArray[np.float64]:
    """Nusselt number: Gnielinski above Re 2300 (7.1), Nusselt–Graetz below (7.2)."""
    re = np.asarray(reynolds, dtype=float)
    turbulent = 0.0214 * (np.maximum(re, _RE_TRANSITION) ** 0.8 - 100.0) * AIR_PRANDTL**0.4
    graetz = 1.61 * (re * AIR_PRANDTL * hydraulic_diameter_m(duct) / duct.length_m) ** (1.0 / 3.0)
    return np.where(re > _RE_TRANSITION, turbulent, graetz)


def duct_conductance_wpk(
    duct: DuctParams | None, speed_mps: ArrayLike, air_density_kgpm3: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Pack-total thermal conductance ``channels · h H L`` of the duct in W/K (7.4).

    ``air_density_kgpm3`` scales the Reynolds number (None: the 300 K sea-level air of ν).
    """
    speed = np.asarray(speed_mps, dtype=float)
    if duct is None or not duct.enabled:
        return np.zeros_like(speed)
    _, re = _duct_speed_re(duct, speed, air_density_kgpm3)
    h = nusselt(duct, re) * AIR_CONDUCTIVITY_WPMK / hydraulic_diameter_m(duct)
    return duct.channels * h * duct.height_m * duct.length_m


def duct_drag_n(
    duct: DuctParams | None, speed_mps: ArrayLike, air_density_kgpm3: float
) -> NDArray[np.float64]:
    """Drag of all channels, ``channels · f (L/D_h) ½ ρ v_d² · W H`` (7.3)."""
    speed = np.asarray(speed_mps, dtype=float)
    if duct is None or not duct.enabled:
        return np.zeros_like(speed)
    v, re = _duct_speed_re(duct, speed)
    d_h = hydraulic_diameter_m(duct)
    # laminar f = 64/Re, written as f v² = 64 ν v / D_h so that v = 0 is finite
    f_v2 = np.where(
        re > _RE_TRANSITION, _F_ROUGH * v * v, 64.0 * AIR_KINEMATIC_VISCOSITY_M2PS * v / d_h
    )
    dp = f_v2 * (duct.length_m / d_h) * 0.5 * air_density_kgpm3
    return duct.channels * dp * duct.width_m * duct.height_m


def duct_cd_a_m2(duct: DuctParams | None) -> float:
    """Equivalent drag area of the duct in turbulent flow, ``F / (½ ρ V²)`` at road speed V.

    Exact while the duct air speed is below its cap and Re > 2300 (f constant); the laminar
    regime (a few m/s) contributes negligible drag.
    """
    if duct is None or not duct.enabled:
        return 0.0
    area = duct.width_m * duct.height_m
    return (
        duct.channels
        * _F_ROUGH
        * duct.length_m
        / hydraulic_diameter_m(duct)
        * area
        * (duct.speed_ratio**2)
    )


def with_duct_drag(vehicle: Vehicle, *, enabled: bool | None = None) -> Vehicle:
    """The vehicle with the duct's drag area added to the body ``aero.cd_a_m2``.

    Parameters
    ----------
    vehicle
        A vehicle whose ``battery.duct`` section describes the channels.
    enabled
        Override ``battery.duct.enabled`` (None keeps the file's choice).
    """
    duct = vehicle.battery.duct
    if enabled is not None:
        duct = dataclasses.replace(duct, enabled=enabled)
    battery = dataclasses.replace(vehicle.battery, duct=duct)
    aero = dataclasses.replace(vehicle.aero, cd_a_m2=vehicle.aero.cd_a_m2 + duct_cd_a_m2(duct))
    return dataclasses.replace(vehicle, battery=battery, aero=aero)
