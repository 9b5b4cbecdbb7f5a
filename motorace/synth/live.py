"""The virtual bike ridden live: advanced in time steps, re-planned when the torque limit moves.

:class:`LiveRide` is what the ``virtual_bike`` node runs (pure, no ROS): it holds a plan — one
lap-simulation horizon (:func:`~motorace.synth.session.ride` on the course rotated to start
at the bike's position) with its :class:`~motorace.synth.trajectory.Trajectory` — and emits
the sensor messages of each time step (:class:`~motorace.synth.sensors.SensorSynth`).
:meth:`LiveRide.set_torque_limit` obeys a new limit from the next course point on
(:meth:`LiveRide.set_torque_plan` obeys per-segment torque limits by position instead,
:meth:`LiveRide.set_limits` a whole limits file with speed limits and power cap): the pack
state (RC currents, hysteresis, temperature), winding temperature and speed there seed
a new horizon. The horizon is renewed before it runs out; the ride ends at the race
distance. Re-plans start at course points, so the speed and states stay continuous.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motorace.errors import ModelError
from motorace.io.bags import RawMessage
from motorace.model.battery import PackState
from motorace.model.effects import RealBike
from motorace.model.track import Track
from motorace.strategy.limits import Limits, power_capped
from motorace.synth.sensors import SensorNoise, SensorSynth
from motorace.synth.session import (
    Ride,
    RideLeg,
    RideSpec,
    corner_fractions,
    ride,
    split_seed,
    trajectory_of,
)
from motorace.synth.trajectory import Trajectory, TruthSample

__all__ = ['LiveRide', 'TrajectoryChain']

Array = NDArray[np.float64]
_KEEP_S = 5.0  # past trajectory kept for late samples (GPS latency)
_RENEW_S = 5.0  # renew the horizon this long before it ends
_LOG_HZ = 10.0


class TrajectoryChain:
    """Consecutive trajectories of a re-planned ride; each holds from its start time on."""

    def __init__(self) -> None:
        self.parts: list[Trajectory] = []

    def append(self, traj: Trajectory) -> None:
        """Continue with ``traj`` from its start time (older parts are dropped)."""
        self.parts.append(traj)
        while len(self.parts) > 1 and self.parts[1].t_start_s < traj.t_start_s - _KEEP_S:
            self.parts.pop(0)

    def sample(self, t_s: Array) -> TruthSample:
        """True states at ``t_s``, each from the part in force at that time."""
        t = np.asarray(t_s, dtype=float)
        starts = np.array([p.t_start_s for p in self.parts])
        which = np.clip(np.searchsorted(starts, t, side='right') - 1, 0, len(self.parts) - 1)
        samples = {int(k): self.parts[int(k)].sample(t[which == k]) for k in np.unique(which)}
        if len(samples) <= 1:
            return next(iter(samples.values())) if samples else self.parts[-1].sample(t)
        out = {}
        for f in dataclasses.fields(TruthSample):
            first = getattr(next(iter(samples.values())), f.name)
            col = np.empty((t.size, *first.shape[1:]), dtype=first.dtype)
            for k, s in samples.items():
                col[which == k] = getattr(s, f.name)
            out[f.name] = col
        return TruthSample(**out)


@dataclass(frozen=True, kw_only=True, eq=False)
class _Plan:
    ride: Ride
    traj: Trajectory
    start_point: int  # global point index (lap · n + i) of the first point
    offset_m: float  # race distance of that point
    t0_s: float
    state0: PackState


class LiveRide:
    """A race of ``spec.laps`` laps ridden live (see the module docstring).

    Parameters
    ----------
    bike, track
        The real bike and the course file.
    spec
        The race: laps, seed (of the rider and the sensors), rider, lap simulator mode, the
        pack state and air temperature at the start.
    noise
        Sensor imperfections.
    replan_tolerance_nm
        Smaller torque-limit changes are ignored.
    """

    def __init__(
        self,
        bike: RealBike,
        track: Track,
        spec: RideSpec | None = None,
        *,
        noise: SensorNoise | None = None,
        replan_tolerance_nm: float = 0.5,
    ) -> None:
        spec = spec or RideSpec()
        if not track.closed:
            raise ModelError(f'{track.name}: a live race needs a closed course')
        self.bike = bike
        self.track = track
        self.course = bike.course(track)
        self.spec = spec
        self.laps = spec.laps
        self.race_m = spec.laps * track.length_m
        self.tolerance_nm = replan_tolerance_nm
        ride_seed, sensor_seed = split_seed(spec.seed)
        n = track.n_points
        self._frac = corner_fractions(
            spec.rider, n, spec.laps + 2, float(np.median(track.ds_m)), ride_seed
        )
        v = bike.vehicle
        self.synth = SensorSynth(
            bike.sensors,
            noise,
            cells_series=v.battery.cells_series,
            capacity_ah=v.battery.cells_parallel * v.battery.cell_capacity_ah,
            origin_deg=(track.centre_lat_deg, track.centre_lon_deg),
            seed=sensor_seed,
            calibration=bike.calibration,
        )
        self._pack = bike.pack()
        self.chain = TrajectoryChain()
        self._cap = np.full(n, np.inf)  # motor torque cap per course point
        self._speed = np.full(n, np.inf)  # planner's speed limit per course point
        self._power_w: float | None = None  # planner's global motor power cap
        self.t_s = 0.0
        self.finished = False
        self.replans = 0
        self._log: list[TruthSample] = []
        self._log_next = 0.0
        state = spec.initial_state or self._pack.initial_state()
        self._plan = self._new_plan(0, 0.0, None, state, None)

    # ---------------------------------------------------------------- planning
    def _new_plan(
        self, point: int, t0: float, v0: float | None, state: PackState, winding: float | None
    ) -> _Plan:
        n = self.track.n_points
        frac = np.resize(self._frac[point:], n)
        i = point % n
        bike = self.bike
        if self._power_w is not None:
            bike = dataclasses.replace(bike, vehicle=power_capped(bike.vehicle, self._power_w))
        offset = (point // n) * self.track.length_m + float(self.track.s_m[point % n])
        leg = RideLeg(
            start_index=i,
            session_distance_m=offset,
            start_speed_mps=v0,
            initial_winding_c=winding,
            corner_fraction=frac,
            torque_limit_nm=np.roll(self._cap, -i),
            speed_limit_mps=np.roll(self._speed, -i),
        )
        r = ride(
            bike, self.track, dataclasses.replace(self.spec, laps=1, initial_state=state), leg
        )
        traj = trajectory_of(r, t0, course=self.course, distance_offset_m=offset)
        self.chain.append(traj)
        return _Plan(ride=r, traj=traj, start_point=point, offset_m=offset, t0_s=t0, state0=state)

    def _replan_at_now(self) -> None:
        """New horizon from the first course point at or after the current time."""
        p = self._plan
        r = p.ride.result
        k = int(np.searchsorted(r.t_s + p.t0_s, self.t_s, side='left'))
        k = min(k, r.t_s.size - 1)
        dt = np.diff(r.t_s[: k + 1])
        state = (
            self._pack.simulate(p.state0, r.pack_current_a[:k], dt_s=dt).final if k else p.state0
        )
        self._plan = self._new_plan(
            p.start_point + k,
            p.t0_s + float(r.t_s[k]),
            float(r.v_mps[k]),
            state,
            float(p.ride.winding_c[k]),
        )
        self.replans += 1

    @property
    def torque_limit_nm(self) -> float:
        """The motor torque cap in force where the bike is now (inf: none)."""
        s = self.chain.sample(np.array([self.t_s])).lap_distance_m[0]
        k = int(np.searchsorted(self.track.s_m, s, side='right') - 1)
        return float(self._cap[max(k, 0)])

    def _set_caps(
        self, torque: Array, speed: Array | None = None, power_w: float | None = None
    ) -> bool:
        """Adopt new limits; re-plan from the next point if any changed beyond tolerance."""
        if self.finished:
            return False
        speed = np.full(self.track.n_points, np.inf) if speed is None else speed

        def changed(new: Array, old: Array, tol: float) -> bool:
            same_inf = np.isinf(new) & np.isinf(old)
            diff = np.abs(np.where(same_inf, 0.0, new) - np.where(same_inf, 0.0, old))
            return bool(np.any(diff > tol))

        if not (
            changed(torque, self._cap, self.tolerance_nm)
            or changed(speed, self._speed, 0.05)
            or power_w != self._power_w
        ):
            return False
        self._cap, self._speed, self._power_w = torque, speed, power_w
        self._replan_at_now()
        return True

    def set_torque_limit(self, torque_nm: float) -> bool:
        """Obey one motor torque limit (N·m, inf = none) everywhere from the next point on.

        Returns True if the ride was re-planned.
        """
        value = float(torque_nm) if math.isfinite(torque_nm) else math.inf
        return self._set_caps(np.full(self.track.n_points, max(value, 0.0)))

    def set_torque_plan(self, segments: Sequence[tuple[float, float, float]]) -> bool:
        """Obey per-segment limits ``(start_m, end_m, torque_nm)`` by lap distance.

        As a motor controller loaded with the plan does: outside every segment, no limit.
        Returns True if the ride was re-planned.
        """
        cap = np.full(self.track.n_points, np.inf)
        s = self.track.s_m
        for start, end, torque in segments:
            value = float(torque) if math.isfinite(torque) else math.inf
            cap[(s >= start) & (s < end)] = max(value, 0.0)
        return self._set_caps(cap)

    def set_limits(self, limits: Limits) -> bool:
        """Obey a whole limits file: per-segment torque and speed limits and the power cap.

        As the motor controller loaded with the planner's plan file does (the topics carry
        the torque limits only). Returns True if the ride was re-planned.
        """
        torque, speed = limits.arrays(self.track.s_m)
        return self._set_caps(np.maximum(torque, 0.0), speed, limits.power_limit_w)

    # ---------------------------------------------------------------- riding
    @property
    def finish_time_s(self) -> float | None:
        """Time the race distance is reached, if within the current horizon."""
        p = self._plan
        r = p.ride.result
        s = r.s_m + p.offset_m
        if s[-1] < self.race_m:
            return None
        return float(np.interp(self.race_m, s, r.t_s + p.t0_s))

    def advance(self, t1_s: float) -> list[RawMessage]:
        """Ride on to sim time ``t1_s``; the sensor messages stamped in between."""
        if self.finished or t1_s <= self.t_s:
            return []
        while self._plan.traj.t_end_s - _RENEW_S < t1_s and self.finish_time_s is None:
            self._replan_at_now()
        finish = self.finish_time_s
        if finish is not None and t1_s >= finish:
            t1_s, self.finished = finish, True
        msgs = self.synth.messages(self.chain, self.t_s, t1_s)
        grid = np.arange(self._log_next, t1_s, 1.0 / _LOG_HZ)
        if grid.size:
            self._log.append(self.chain.sample(grid))
            self._log_next = float(grid[-1]) + 1.0 / _LOG_HZ
        self.t_s = t1_s
        return msgs

    def truth(self) -> TruthSample | None:
        """The true states logged at 10 Hz so far."""
        if not self._log:
            return None
        return TruthSample(
            **{
                f.name: np.concatenate([getattr(s, f.name) for s in self._log])
                for f in dataclasses.fields(TruthSample)
            }
        )

    def lap_table(self) -> list[dict[str, Any]]:
        """Per lap ridden so far: time, battery energy, peak cell/winding temperature, SOC."""
        s = self.truth()
        if s is None:
            return []
        dt = np.append(np.diff(s.t_s), 0.0)
        energy = s.pack_voltage_v * s.pack_current_a * dt / 3.6e6
        length = self.track.length_m
        lap = np.minimum(s.lap, self.laps - 1)
        rows = []
        t_prev = 0.0
        for k in range(int(lap.max()) + 1):
            on = lap == k
            complete = s.distance_m[-1] >= (k + 1) * length - 1e-6 or (
                self.finished and k == self.laps - 1
            )
            t_end = (
                float(np.interp((k + 1) * length, s.distance_m, s.t_s)) if complete else self.t_s
            )
            if self.finished and k == self.laps - 1:
                t_end = self.t_s
            rows.append(
                {
                    'lap': k + 1,
                    'complete': bool(complete),
                    'lap_time_s': round(t_end - t_prev, 2),
                    'energy_kwh': round(float(energy[on].sum()), 3),
                    'peak_cell_temp_c': round(float(s.t_cell_c[on].max()), 2),
                    'peak_winding_c': round(float(s.winding_c[on].max()), 1),
                    'end_soc': round(float(s.soc[on][-1]), 4),
                }
            )
            t_prev = t_end
        return rows
