"""The planner's narrow interface to the lap simulator: laps under deployment limits.

:class:`LapRunner` binds one vehicle (with the plan's global power cap folded into its demand
map and the planner's cell temperature limit as the penalty threshold) to one course, turns a
:class:`~motorace.strategy.limits.Limits` into the simulator's per-point torque caps and speed
limits, runs a lap from the start line or from a mid-lap state, and runs batches of laps on a
process pool (``concurrent.futures``, fork start: workers inherit the built tables).
"""

from __future__ import annotations

import concurrent.futures
import copy
import dataclasses
import multiprocessing
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from motorace.errors import ModelError
from motorace.model.atmosphere import Conditions
from motorace.model.battery import PackState
from motorace.model.lapsim import LapOptions, LapResult, LapSimulator, lap_mode
from motorace.model.laptables import with_pack
from motorace.model.track import Track
from motorace.model.vehicle import Vehicle
from motorace.strategy.limits import Limits, power_capped

__all__ = ['LapRunner', 'MidLapState', 'sub_track']

_WORKER: LapRunner | None = None


@dataclass(frozen=True, kw_only=True)
class MidLapState:
    """Where the bike is: distance from the start line, speed, SOC and cell temperature.

    ``rc_current_a`` (the cells' RC-branch current) and ``hysteresis`` (h, −1…1) are the
    battery EKF's; 0 (a rested pack) when unknown. A re-plan from a rested pack after a hard
    straight misses the R1 heat still to come (τ1 ≈ 15 s).
    """

    distance_m: float
    speed_mps: float
    soc: float
    cell_temp_c: float
    rc_current_a: float = 0.0
    hysteresis: float = 0.0

    def __post_init__(self) -> None:
        checks = (
            ('distance_m', self.distance_m, 0.0, np.inf),
            ('speed_mps', self.speed_mps, 0.0, 100.0),
            ('soc', self.soc, 0.0, 1.0),
            ('cell_temp_c', self.cell_temp_c, -40.0, 150.0),
            ('rc_current_a', self.rc_current_a, -1e4, 1e4),
            ('hysteresis', self.hysteresis, -1.0, 1.0),
        )
        for name, value, lo, hi in checks:
            if not lo <= value <= hi:
                raise ModelError(f'mid-lap state {name} = {value!r} out of [{lo}, {hi}]')

    def pack_state(self) -> PackState:
        """The pack at this SOC, temperature, RC current and hysteresis (RC-2's second 0)."""
        return PackState(
            soc=self.soc,
            t_cell_c=self.cell_temp_c,
            i_rc=(self.rc_current_a, 0.0),
            h=self.hysteresis,
        )


def sub_track(track: Track, start_i: int) -> Track:
    """The open course from point ``start_i`` to the finish line (of a closed lap: point 0)."""
    n = track.n_points
    if not 0 <= start_i < n - 1:
        raise ModelError(f'start point {start_i} outside the course (0..{n - 2})')
    idx = np.arange(start_i, n)
    if track.closed:
        idx = np.append(idx, 0)

    def take(a: np.ndarray) -> np.ndarray:
        return a[idx]

    ds = track.ds_m[start_i:]
    return dataclasses.replace(
        track,
        closed=False,
        s_m=np.concatenate([[0.0], np.cumsum(ds)]),
        ds_m=ds,
        east_m=take(track.east_m),
        north_m=take(track.north_m),
        elevation_m=take(track.elevation_m),
        curvature_1pm=take(track.curvature_1pm),
        gradient=take(track.gradient),
        length_m=float(ds.sum()),
    )


class LapRunner:
    """Laps of one vehicle on one course (closed: flying start; open: standing) under limits.

    Parameters
    ----------
    vehicle, track
        The bike and the course.
    power_limit_w
        Global motor shaft power cap (thesis 7.1.2: 120 kW), or ``None``.
    max_cell_temp_c
        Cell temperature limit of the plan (penalty threshold); default the vehicle's.
    initial_soc, initial_cell_temp_c
        Pack state at the start line.
    conditions
        The day's air and wind (default: none given, the vehicle file's air).
    workers
        Processes for :meth:`simulate_many` (1: in this process).
    mode
        Simulator mode: ``'fast'`` (nominal-voltage drive map) or ``'full'``.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        track: Track,
        *,
        power_limit_w: float | None = None,
        max_cell_temp_c: float | None = None,
        initial_soc: float = 1.0,
        initial_cell_temp_c: float = 25.0,
        conditions: Conditions | None = None,
        workers: int = 1,
        mode: str = 'fast',
    ) -> None:
        if workers < 1:
            raise ModelError(f'workers must be >= 1, got {workers}')
        bike = power_capped(vehicle, power_limit_w)
        if max_cell_temp_c is not None:
            battery = dataclasses.replace(bike.battery, max_cell_temperature_c=max_cell_temp_c)
            bike = dataclasses.replace(bike, battery=battery)
        self.vehicle = bike
        self.track = track
        self.power_limit_w = power_limit_w
        self.max_cell_temp_c = bike.battery.max_cell_temperature_c
        self.initial_soc = initial_soc
        self.initial_cell_temp_c = initial_cell_temp_c
        self.conditions = conditions or Conditions()
        self.workers = workers
        self.mode = lap_mode(mode)
        self.sim = LapSimulator(bike)

    def with_battery(self, vehicle: Vehicle) -> LapRunner:
        """A copy of the runner with the pack of ``vehicle`` (its battery; e.g. as measured).

        Only the pack changes (resistance maps, heat capacity, and the fast map's loaded
        voltage): the GGV, drive map and the other speed tables are the ones built already,
        and the plan's power cap and cell limit stay.
        """
        battery = dataclasses.replace(vehicle.battery, max_cell_temperature_c=self.max_cell_temp_c)
        new = copy.copy(self)
        new.vehicle = dataclasses.replace(self.vehicle, battery=battery)
        new.sim = copy.copy(self.sim)
        new.sim.vehicle = new.vehicle
        new.sim.pack = dataclasses.replace(self.sim.pack, params=battery)
        new.sim.tables = with_pack(self.sim.tables, new.vehicle)
        return new

    @property
    def top_speed_mps(self) -> float:
        """Top speed of the simulator's tables (the motor's speed limit)."""
        return float(self.sim.tables.v_top)

    @property
    def capacity_kwh(self) -> float:
        """Pack energy from full to empty."""
        return self.sim.pack.capacity_wh / 1e3

    def caps(
        self, limits: Limits | None, s_m: np.ndarray | None = None
    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Per-point torque caps and speed limits of ``limits`` (default: the lap's points)."""
        if limits is None:
            return None, None
        return limits.arrays(self.track.s_m if s_m is None else s_m)

    def simulate(
        self,
        limits: Limits | None = None,
        *,
        enforce_limits: bool = False,
        state: MidLapState | None = None,
    ) -> LapResult:
        """One lap under ``limits``; from ``state`` (mid-lap) its rest to the finish line.

        A mid-lap result's ``s_m`` starts at 0 at ``state.distance_m``.
        """
        if state is None:
            torque, speed = self.caps(limits)
            opts = LapOptions(
                mode=self.mode,
                torque_limit_nm=torque,
                speed_limit_mps=speed,
                enforce_limits=enforce_limits,
                initial_soc=self.initial_soc,
                initial_cell_temp_c=self.initial_cell_temp_c,
                conditions=self.conditions,
            )
            return self.sim.simulate(self.track, opts)
        start_i = self.start_index(state.distance_m)
        rest = sub_track(self.track, start_i)
        torque, speed = self.caps(limits, self.track.s_m[start_i] + rest.s_m)
        opts = LapOptions(
            mode=self.mode,
            torque_limit_nm=torque,
            speed_limit_mps=speed,
            enforce_limits=enforce_limits,
            start_speed_mps=min(max(state.speed_mps, 0.0), 99.0),
            initial_state=state.pack_state(),
            conditions=self.conditions,
        )
        return self.sim.simulate(rest, opts)

    def start_index(self, distance_m: float) -> int:
        """Lap point at or after ``distance_m`` (clamped inside the lap)."""
        i = int(np.searchsorted(self.track.s_m, distance_m - 1e-9))
        return min(i, self.track.n_points - 2)

    def simulate_many(self, plans: Sequence[Limits | None]) -> list[LapResult]:
        """Full laps under each of ``plans`` (parallel over ``workers`` processes)."""
        if self.workers == 1 or len(plans) == 1:
            return [self.simulate(p) for p in plans]
        global _WORKER
        _WORKER = self
        ctx = multiprocessing.get_context('fork')
        with concurrent.futures.ProcessPoolExecutor(self.workers, mp_context=ctx) as pool:
            return list(pool.map(_simulate_in_worker, plans))


def _simulate_in_worker(limits: Limits | None) -> LapResult:
    assert _WORKER is not None
    return _WORKER.simulate(limits)
