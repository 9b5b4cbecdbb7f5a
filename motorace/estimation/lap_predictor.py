"""Lap predictor: finish time, energy and peak temperature from the live state and the plan.

From the current position (arc length), speed and pack state, the rest of the lap is
simulated with the lap simulator (:class:`motorace.model.lapsim.LapSimulator`, quasi-steady,
``fast`` mode) under the active plan's per-point torque and speed limits, and compared with
the planned lap. Kept cheap for live use: the simulator's GGV, drive map and tables are
built once, the remaining courses are cached per start point, and only the remaining
distance (plus a look-ahead into the next lap, so braking for the first corner after the
line is right) is simulated.

Approximations: the run starts at the first course point at or after ``s`` (the gap is
covered at the current speed); the pack state needs only SOC and cell temperature (RC
current and hysteresis default to rest unless a full :class:`PackState` is given).

Inputs pass the range gates of the vehicle (:class:`~motorace.estimation.gates.InputGates`:
speed, SOC, cell temperature; distances and times finite and not negative) and raise
:class:`~motorace.estimation.gates.RejectedError`; a prediction that would have a
non-finite field raises :class:`~motorace.errors.DataError` instead of being returned.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from motorace.errors import DataError
from motorace.estimation.gates import Gate, InputGates, RejectedError
from motorace.model.battery import PackState
from motorace.model.lapsim import LapOptions, LapResult, LapSimulator
from motorace.model.track import Track
from motorace.model.vehicle import Vehicle

__all__ = ['LapPrediction', 'LapPredictor']

_ELAPSED = Gate(field='elapsed lap time', unit='s', lo=0.0, hi=1.0e6)


@dataclass(frozen=True, kw_only=True)
class LapPrediction:
    """Predicted end of the lap and its difference from the plan (SI units, kWh)."""

    s_m: float
    elapsed_s: float
    finish_time_s: float
    energy_kwh: float
    peak_cell_temp_c: float
    final_soc: float
    plan_finish_time_s: float
    plan_elapsed_s: float
    delta_time_s: float
    delta_energy_kwh: float
    delta_peak_temp_c: float

    def summary(self) -> dict[str, float]:
        """Plain dict (for JSON and ROS diagnostics)."""
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}


def _per_point(value: ArrayLike | None, n: int, name: str) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(arr)):
        raise DataError(f'lap plan: {name} must be finite')
    return arr


def _session_distance(given: float | None, s_m: float) -> float:
    """The session distance to simulate from: ``given`` within [s_m, 1000 km], else ``s_m``."""
    if given is None or not math.isfinite(given):
        return s_m
    return min(max(given, s_m), 1e6)


class LapPredictor:
    """Predicts the rest of a lap of ``track`` under a plan.

    Parameters
    ----------
    vehicle, track
        The bike and a closed or open course.
    torque_limit_nm, speed_limit_mps
        The plan: per-point motor torque caps and speed limits (scalar or per track point).
    lookahead_m
        Distance simulated past the line on a closed course.
    plan_options
        Options of the planned lap (start, initial SOC and temperature, air); the planned
        lap is simulated once here.
    simulator
        A ready :class:`LapSimulator` for ``vehicle`` (to share its cached tables).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        track: Track,
        *,
        torque_limit_nm: ArrayLike | None = None,
        speed_limit_mps: ArrayLike | None = None,
        lookahead_m: float = 1500.0,
        plan_options: LapOptions | None = None,
        simulator: LapSimulator | None = None,
    ) -> None:
        self.track = track
        self.sim = simulator or LapSimulator(vehicle)
        self.gates = InputGates.from_vehicle(vehicle)
        n = track.n_points
        self.torque = _per_point(torque_limit_nm, n, 'torque_limit_nm')
        self.speed = _per_point(speed_limit_mps, n, 'speed_limit_mps')
        base = plan_options or LapOptions()
        self.conditions = base.conditions
        self.plan: LapResult = self.sim.simulate(
            track,
            dataclasses.replace(
                base, laps=1, torque_limit_nm=self.torque, speed_limit_mps=self.speed
            ),
        )
        seg = track.segment_lengths()
        self.n_ahead = int(np.searchsorted(np.cumsum(seg), lookahead_m)) + 1 if track.closed else 0
        self._remainder = functools.lru_cache(maxsize=512)(self._build_remainder)

    def _build_remainder(self, k: int) -> tuple[Track, int, np.ndarray]:
        """Course from point k to the line (+ look-ahead), the line index, the point indices."""
        tr = self.track
        n = tr.n_points
        idx = np.arange(k, n)
        if tr.closed:
            idx = np.concatenate([idx, np.arange(min(self.n_ahead, n))])
        seg = tr.segment_lengths()[idx[:-1]]
        s = np.concatenate([[0.0], np.cumsum(seg)])
        sub = dataclasses.replace(
            tr,
            name=f'{tr.name} from {tr.s_m[k]:.0f} m',
            closed=False,
            s_m=s,
            ds_m=seg,
            east_m=tr.east_m[idx],
            north_m=tr.north_m[idx],
            elevation_m=tr.elevation_m[idx],
            curvature_1pm=tr.curvature_1pm[idx],
            gradient=tr.gradient[idx],
            length_m=float(s[-1]),
        )
        line = n - k if tr.closed else idx.size - 1
        return sub, line, idx

    def predict(
        self,
        *,
        s_m: float,
        elapsed_s: float,
        speed_mps: float,
        pack_state: PackState,
        energy_used_kwh: float = 0.0,
        peak_cell_temp_c: float | None = None,
        session_distance_m: float | None = None,
    ) -> LapPrediction:
        """Predict the lap from arc length ``s_m`` (wrapped into the lap) onwards.

        ``energy_used_kwh`` and ``peak_cell_temp_c`` are what the lap has used and reached
        so far (from telemetry); they are added to the simulated remainder.
        ``session_distance_m`` is the distance ridden in the session (the rider's warm-up
        and fatigue, :mod:`motorace.model.rider`; default: ``s_m``, the first lap).
        """
        g = self.gates
        s_m = g.distance_m.check(s_m)
        elapsed_s = _ELAPSED.check(elapsed_s)
        speed_mps = g.road_speed_mps.check(speed_mps)
        g.soc.check(pack_state.soc)
        g.temperature_c.check(pack_state.t_cell_c)
        if peak_cell_temp_c is not None:
            g.temperature_c.check(peak_cell_temp_c)
        if not math.isfinite(energy_used_kwh):
            raise RejectedError('nan', f'energy used so far is {energy_used_kwh}')
        tr = self.track
        s = s_m % tr.length_m if tr.closed else min(max(s_m, 0.0), tr.length_m)
        k = int(np.searchsorted(tr.s_m, s))
        if k >= tr.n_points:  # past the last point of a closed lap: next lap's start
            k = 0
        gap = (tr.s_m[k] if k else (tr.length_m if s > 0 else 0.0)) - s
        sub, line, idx = self._remainder(k)
        opts = LapOptions(
            start_speed_mps=max(speed_mps, 0.0),
            initial_state=pack_state,
            torque_limit_nm=None if self.torque is None else self.torque[idx],
            speed_limit_mps=None if self.speed is None else self.speed[idx],
            conditions=self.conditions,
            session_distance_m=_session_distance(session_distance_m, s),
        )
        res = self.sim.simulate(sub, opts)
        t_gap = gap / max(speed_mps, 1.0)
        dt = np.diff(res.t_s[: line + 1])
        energy = float(np.sum(res.battery_power_w[:line] * dt)) / 3.6e6
        peak = float(res.t_cell_c[: line + 1].max())
        if peak_cell_temp_c is not None:
            peak = max(peak, peak_cell_temp_c)
        finish = elapsed_s + t_gap + float(res.t_s[line])
        plan = self.plan
        plan_elapsed = float(np.interp(s, plan.s_m, plan.t_s))
        total_energy = energy_used_kwh + energy
        out = LapPrediction(
            s_m=s,
            elapsed_s=elapsed_s,
            finish_time_s=finish,
            energy_kwh=total_energy,
            peak_cell_temp_c=peak,
            final_soc=float(res.soc[line]),
            plan_finish_time_s=plan.lap_time_s,
            plan_elapsed_s=plan_elapsed,
            delta_time_s=finish - plan.lap_time_s,
            delta_energy_kwh=total_energy - plan.energy_kwh,
            delta_peak_temp_c=peak - plan.max_cell_temp_c,
        )
        bad = [k for k, v in out.summary().items() if not math.isfinite(v)]
        if bad:
            raise DataError(f'lap predictor: non-finite {", ".join(bad)} (not published)')
        return out
