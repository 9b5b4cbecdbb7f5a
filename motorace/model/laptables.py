"""The lap simulator's lookup tables of one vehicle, and the fast mode's drive map.

:class:`LapTables` holds, on a uniform speed grid
(:data:`~motorace.model.cornering.SPEED_STEP_MPS`), what the forward/backward passes of
:mod:`motorace.model.lapsim` look up at every step: the GGV's lateral and longitudinal
limits, rolling resistance, driveline drag, the wheel force per motor torque, the fast-mode
torque envelope and the full-mode one over DC-link voltage. They are Python lists: the passes
index them point by point. :func:`fast_map` is the fast mode's loaded-voltage drive map
(:func:`fast_map_source`: the pack at its nominal voltage under a straight's load), so the
shortcut errs slow.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from motorace.model.battery import Pack
from motorace.model.chassis import effective_mass, normal_loads
from motorace.model.cornering import SPEED_STEP_MPS
from motorace.model.ggv import build_ggv
from motorace.model.powertrain import (
    NOMINAL_CELL_VOLTAGE_V,
    FastMap,
    Source,
    build_drive_map,
)
from motorace.model.tyre import tyres_of
from motorace.model.vehicle import Vehicle

__all__ = ['LapTables', 'fast_map', 'fast_map_source', 'lap_tables', 'with_pack']

_DV = SPEED_STEP_MPS  # m/s, uniform speed grid of the tables
_N_VDC = 10  # DC-link voltage levels of the full-mode torque envelope


@dataclass(frozen=True, eq=False)
class LapTables:
    """Scalar lookup tables of one vehicle on a uniform speed grid (Python lists)."""

    n_v: int
    n_theta: int
    v_top: float
    ay_max: list[float]
    x_max: list[float]  # tyre/wheelie traction force X (N), row-major (v, θ)
    x_min: list[float]  # tyre/stoppie braking force X (N, ≤ 0)
    frr: list[float]
    f_coast: list[float]  # rear-wheel force with zero motor torque (driveline drag)
    f_gain: list[float]  # F = gain · T + offset for T > 0 (losses linear in T)
    f_offset: list[float]
    f_min: list[float]  # regen force limit (≤ 0), nominal map
    t_max_fast: list[float]
    t_max_full: list[float]  # (v, V_dc) row-major
    vdc: list[float]
    mass: float
    m_eq: float
    k_drag: float
    cd_a_m2: float
    gravity: float

    @functools.cached_property
    def arrays(self) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        """The tables as arrays for the compiled passes (:mod:`motorace.model.kernels`).

        ``(ay_max, x_min, x_max, frr, f_coast, f_gain, f_offset, f_min, t_max_fast,
        t_max_full, vdc)`` and the scalars ``1/Δv, k_max, n_θ, m, m_eq, m g, θ scale,
        V_dc,0, 1/ΔV_dc, n_Vdc``, each computed as the reference passes compute it.
        """
        names: tuple[str, ...] = ('ay_max', 'x_min', 'x_max', 'frr', 'f_coast', 'f_gain')
        names += ('f_offset', 'f_min', 't_max_fast', 't_max_full', 'vdc')
        lut = tuple(np.asarray(getattr(self, name), dtype=float) for name in names)
        n_vdc = len(self.vdc)
        scalars = np.array(
            [
                1.0 / _DV,
                self.n_v - 2,
                self.n_theta,
                self.mass,
                self.m_eq,
                self.mass * self.gravity,
                (self.n_theta - 1) / (0.5 * math.pi),
                self.vdc[0],
                (n_vdc - 1) / (self.vdc[-1] - self.vdc[0]),
                n_vdc,
            ]
        )
        return lut, scalars


@functools.lru_cache(maxsize=16)
def fast_map(vehicle: Vehicle) -> FastMap:
    """The fast mode's drive map: loaded-voltage, fed by :func:`fast_map_source` (cached)."""
    return FastMap(build_drive_map(vehicle), fast_map_source(vehicle))


def fast_map_source(vehicle: Vehicle) -> Source:
    """The pack as the fast map's source: at its nominal voltage, under a straight's load.

    ``E`` is the thesis' nominal 3.85 V per cell; ``R`` is the pack's R0 + R1 at 25 °C there
    (a straight lasts about τ1) plus R_DC. Each speed of the map stands at the bus voltage
    ``E − R I`` of the drive's envelope current there (:class:`FastMap`).
    """
    pack = Pack.from_vehicle(vehicle)
    par = pack.params
    r0, r1 = pack.parameters(25.0, NOMINAL_CELL_VOLTAGE_V)[:2]
    r_source = par.cells_series * float(r0 + r1) / par.cells_parallel + par.r_dc_ohm
    return Source(v_open_v=NOMINAL_CELL_VOLTAGE_V * par.cells_series, r_source_ohm=r_source)


@functools.lru_cache(maxsize=8)
def lap_tables(vehicle: Vehicle) -> LapTables:
    """The scalar tables of ``vehicle`` for the lap passes (GGV, drive, fast map; cached)."""
    ggv = build_ggv(vehicle)
    drive = build_drive_map(vehicle)
    fast = fast_map(vehicle)
    v_motor = float(fast.v_mps[-1])
    v_top = min(float(ggv.speeds_mps[-1]), v_motor)
    v = np.arange(0.0, v_top + 0.5 * _DV, _DV)
    n_theta = 41
    theta = np.linspace(0.0, 0.5 * np.pi, n_theta)
    ay_max = ggv.ay_max(v)
    vv = np.repeat(v, n_theta)
    ay = (ay_max[:, None] * np.sin(theta)[None, :]).ravel()
    m = vehicle.chassis.mass_kg
    front, rear = tyres_of(vehicle.tyres)
    fz_f, fz_r = normal_loads(vehicle, v, 0.0, 0.0)
    frr = front.rolling_resistance(v, np.maximum(fz_f, 0.0)) + rear.rolling_resistance(
        v, np.maximum(fz_r, 0.0)
    )
    f1 = drive.wheel_force_from_torque(v, 100.0)
    f2 = drive.wheel_force_from_torque(v, 200.0)
    gain = (f2 - f1) / 100.0
    t_max_fast = np.interp(v, fast.v_mps, fast.t_max_nm, right=0.0)
    v_nom = drive.v_dc_nominal_v
    vdc = np.linspace(0.6 * v_nom, min(1.15 * v_nom, vehicle.inverter.max_dc_voltage_v), _N_VDC)
    t_full = drive.max_torque_nm(v[:, None], vdc[None, :])
    a = vehicle.aero
    return LapTables(
        n_v=v.size,
        n_theta=n_theta,
        v_top=float(v[-1]),
        ay_max=ay_max.tolist(),
        x_max=(m * ggv.ax_max(vv, ay)).tolist(),
        x_min=(m * ggv.ax_min(vv, ay)).tolist(),
        frr=frr.tolist(),
        f_coast=drive.wheel_force_from_torque(v, 0.0).tolist(),
        f_gain=gain.tolist(),
        f_offset=(f1 - 100.0 * gain).tolist(),
        f_min=fast.wheel_force_min(v).tolist(),
        t_max_fast=t_max_fast.tolist(),
        t_max_full=t_full.ravel().tolist(),
        vdc=vdc.tolist(),
        mass=m,
        m_eq=float(effective_mass(vehicle)),
        k_drag=0.5 * a.air_density_kgpm3 * (a.cd_a_m2 + a.winglet_cd_a_m2),
        cd_a_m2=a.cd_a_m2 + a.winglet_cd_a_m2,
        gravity=vehicle.chassis.gravity_mps2,
    )


def with_pack(tables: LapTables, vehicle: Vehicle) -> LapTables:
    """``tables`` with the fast-mode entries of ``vehicle``'s pack (its loaded voltage).

    The fast map stands at the pack's bus voltage under load (:func:`fast_map_source`), so a
    pack with another resistance moves the fast-mode torque envelope and regen limit; the
    GGV, drag and driveline entries do not depend on the pack and stay.
    """
    fast = fast_map(vehicle)
    v = np.arange(tables.n_v) * _DV
    return dataclasses.replace(
        tables,
        t_max_fast=np.interp(v, fast.v_mps, fast.t_max_nm, right=0.0).tolist(),
        f_min=fast.wheel_force_min(v).tolist(),
    )
