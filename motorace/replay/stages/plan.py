"""The plan stages: the deployment planner and the lap prediction under its plan (the nodes')."""

from __future__ import annotations

import bisect
import hashlib
import math
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from motorace import atomic
from motorace.errors import MotoraceError
from motorace.estimation.live import PREDICTION_FIELDS, PredictorCore
from motorace.io import bags
from motorace.model.powertrain import peak_torque_nm
from motorace.replay.stages.lap import (
    Bus,
    LapStage,
    ReplaySetup,
    labelled,
    lap_of,
    plot,
    record_columns,
)
from motorace.topics import LAP_PREDICTION, TORQUE_LIMIT, TORQUE_LIMITS
from motorace.units import NS_PER_S

if TYPE_CHECKING:
    from motorace.strategy.live import ReplanPolicy
    from motorace.strategy.strategies import Plan

__all__ = ['PlannerStage', 'PredictionStage']

PREDICTION, LIMITS, LIMIT = LAP_PREDICTION.path, TORQUE_LIMITS.path, TORQUE_LIMIT.path


class PlannerStage(LapStage):
    """Start-up plan (``make_plan``, cached), re-planned on drift or a new lap as the node.

    Emits ``/strategy/torque_limits`` on every plan and ``/strategy/torque_limit`` when the
    limit where the bike is changes; publishes ``plan`` (segments) and ``limit`` records.
    """

    name = 'planner'
    topics = ()
    output = LIMITS

    def __init__(self, setup: ReplaySetup | None = None, bus: Bus | None = None) -> None:
        super().__init__(setup, bus)
        self.policy: ReplanPolicy | None = None
        self.plan_cached = False
        self.no_limit_nm = peak_torque_nm(self.setup.vehicle)
        self._current: float | None = None  # the torque limit last emitted
        self._limits: Any = None  # the active plan's strategy.limits.Limits
        self._starts: list[float] = []  # its segment starts
        self._key: tuple | None = None  # (segment, at its speed limit), limit: the last limit
        self._segments: list[tuple[float, float, float]] = []
        self._state: dict[str, float] = {}
        self._limit_rows: list[tuple[int, float]] = []

    def _make_plan(self) -> Any:
        from motorace.strategy.strategies import PlanSettings, make_plan

        s = self.setup
        args = {
            'strategy': s.strategy, 'track_key': s.track_key, 'energy_kwh': s.energy_kwh,
            'power_limit_w': s.power_limit_w, 'initial_soc': s.initial_soc,
            'initial_cell_temp_c': s.initial_cell_temp_c,
        }  # fmt: skip
        path = None
        if s.plan_cache is not None:
            key = hashlib.sha256(
                repr(
                    (
                        s.vehicle,
                        s.track.name,
                        s.track.length_m,
                        s.track.n_points,
                        sorted(args.items()),
                    )
                ).encode()
            ).hexdigest()[:20]
            path = Path(s.plan_cache) / f'plan-{key}.pickle'
            if path.is_file():
                try:
                    self.plan_cached = True
                    return pickle.loads(path.read_bytes())
                except Exception:  # a stale or corrupt cache entry: plan again
                    self.plan_cached = False
        settings = PlanSettings(
            track_key=s.track_key,
            energy_kwh=s.energy_kwh,
            power_limit_w=s.power_limit_w,
            initial_soc=s.initial_soc,
            initial_cell_temp_c=s.initial_cell_temp_c,
        )
        plan = make_plan(s.vehicle, s.track, s.strategy, settings)
        if path is not None:
            atomic.write_bytes(path, pickle.dumps(plan))  # concurrent replays: one wins
        return plan

    def _compute(self, window: Any, emit: Callable) -> None:
        """Re-plan on the window's progress and battery records; current limit changes."""
        rows = [(t, 0, f) for t, f in self.bus.new('progress', self)]
        if self.policy is None:  # plan once the bike is on the course
            if not rows:
                return
            from motorace.strategy.live import ReplanPolicy

            s = self.setup
            policy = ReplanPolicy(
                base=self._make_plan(),
                soc_tolerance=s.soc_tolerance,
                temperature_tolerance_c=s.temperature_tolerance_c,
                min_interval_s=s.min_replan_interval_s,
            )
            self.policy = policy
            self._set_plan(policy.plan, window.start_ns, emit)
        rows += [(t, 1, f) for t, f in self.bus.new('battery', self)]
        rows.sort(key=lambda r: (r[0], r[1]))
        for t_ns, kind, fields in rows:
            if kind == 0:
                self._state.update(
                    distance_m=fields['distance_m'],
                    speed_mps=max(fields['speed_mps'], 0.0),
                    lap=fields['lap'],
                )
            else:
                self._state.update(soc=fields['soc'], cell_temp_c=fields['cell_temp_c'])
            self._current_limit(t_ns, emit)
            if len(self._state) == 5:
                self._maybe_replan(t_ns, emit)

    def _maybe_replan(self, t_ns: int, emit: Callable) -> None:
        from motorace.strategy.laps import MidLapState

        st, policy = self._state, self.policy
        if policy is None:
            return
        try:
            state = MidLapState(
                distance_m=st['distance_m'],
                speed_mps=st['speed_mps'],
                soc=st['soc'],
                cell_temp_c=st['cell_temp_c'],
            )
            first = policy.replans == 0 and policy.lap is None
            now = t_ns / NS_PER_S
            if first:  # as the node: the start-up plan is re-planned from the first live state
                policy.due(now, st['lap'], state)
                plan: Plan | None = policy.replan(now, state)
            else:
                plan = policy.step(now, st['lap'], state)
        except MotoraceError as exc:  # the node keeps the last plan and reports the error
            self._error(type(exc).__name__)
            return
        if plan is not None:
            self._set_plan(plan, t_ns, emit)

    def _set_plan(self, plan: Any, t_ns: int, emit: Callable) -> None:
        segs = [(g.start_m, g.end_m, g.torque_limit_nm) for g in plan.limits.segments]
        self._segments = segs
        self._limits = plan.limits
        self._starts = [g.start_m for g in plan.limits.segments]
        self._key = None
        labels = [f'S{k}:{a:.1f}-{b:.1f}' for k, (a, b, _) in enumerate(segs, start=1)]
        emit(LIMITS, bags.labelled_array_msg(labels, [g[2] for g in segs]), t_ns)
        self.bus.publish('plan', t_ns, segs)
        self._current = None
        self._current_limit(t_ns, emit)

    def _current_limit(self, t_ns: int, emit: Callable | None) -> None:
        """The limit the planner node publishes here: as ``deployment_planner`` computes it."""
        from motorace.strategy.live import REPUBLISH_NM

        if 'distance_m' not in self._state or self._limits is None:
            return
        d, v = self._state['distance_m'], self._state['speed_mps']
        # the limit depends only on the segment the bike is in and whether it is at the
        # segment's speed limit: the same key gives the same limit without recomputing it
        k = bisect.bisect_right(self._starts, d) - 1
        inside = k >= 0 and d < self._limits.segments[k].end_m
        key = (k, v >= self._limits.segments[k].speed_limit_mps) if inside else None
        if self._key is not None and key == self._key[0]:
            current = self._key[1]
        else:
            current = min(
                self._limits.controller_torque_nm(self.setup.vehicle, d, v), self.no_limit_nm
            )
            self._key = (key, current)
        if self._current is not None and abs(current - self._current) < REPUBLISH_NM:
            return
        self._current = current
        self._limit_rows.append((t_ns, current))
        if emit is not None:
            emit(LIMIT, bags.float64_cdr(current), t_ns)
            self.emitted += 1

    def _process_recorded(self, window: Any) -> None:
        for raw in window.raw.get(LIMITS, []):
            fields = labelled(raw)
            if fields is None:
                self._error('bad_limits')
                continue
            segs = []
            for label, value in fields.items():
                rng = label.split(':', 1)[-1].rsplit('-', 1)
                try:
                    segs.append((float(rng[0]), float(rng[1]), value))
                except (ValueError, IndexError):
                    self._error('bad_limits')
            self.bus.publish('plan', raw.log_time_ns, segs)
        for raw in window.raw.get(LIMIT, []):
            try:
                self._limit_rows.append((raw.log_time_ns, float(raw.decode().data)))
            except Exception:  # corrupt message: counted
                self._error('bad_limit')

    def limit_at_times(self, t_ns: np.ndarray) -> np.ndarray:
        """The published current torque limit in force at each time (NaN before the first)."""
        if not self._limit_rows:
            return np.full(len(t_ns), np.nan)
        lt = np.array([r[0] for r in self._limit_rows])
        lv = np.array([r[1] for r in self._limit_rows])
        k = np.searchsorted(lt, t_ns, side='right') - 1
        return np.where(k >= 0, lv[np.maximum(k, 0)], np.nan)

    def summary(self) -> dict[str, Any]:
        """Section of summary.json."""
        out: dict[str, Any] = {
            'source': self.source,
            'plans_published': len(self.bus.all('plan')),
            'limit_changes': len(self._limit_rows),
            'errors': self.errors,
        }
        if self.policy is not None:
            base = self.policy.base
            out |= {
                'strategy': base.strategy,
                'plan_from_cache': self.plan_cached,
                'replans': self.policy.replans,
                'segments': len(base.limits.segments),
                'planned_lap_time_s': base.result.lap_time_s,
                'planned_energy_kwh': base.result.energy_kwh,
                'planned_max_cell_temp_c': base.result.max_cell_temp_c,
                'feasible': base.feasible,
            }
        return out

    def figures(self, directory: Path) -> list[str]:
        """``speed_torque_limit.png``: speed and torque limit against lap distance, per lap."""
        progress = self.bus.all('progress')
        if not progress:
            return []
        _, d, v = record_columns(progress, 'distance_m', 'speed_mps')
        lap = lap_of(progress)
        limit = self.limit_at_times(np.array([r[0] for r in progress]))
        speed_lines, limit_lines = [], []
        for n in np.unique(lap):
            sel = lap == n
            order = np.argsort(d[sel], kind='stable')
            label = f'lap {int(n) + 1}' if n >= 0 else ''
            speed_lines.append((d[sel][order] / 1e3, 3.6 * v[sel][order], label, None))
            limit_lines.append((d[sel][order] / 1e3, limit[sel][order], label, None))
        plot(
            directory / 'speed_torque_limit.png',
            'Speed and motor torque limit per lap',
            'distance from the lap line [km]',
            [('speed [km/h]', speed_lines), ('torque limit [N·m]', limit_lines)],
        )
        return ['speed_torque_limit.png']


class PredictionStage(LapStage):
    """Rest-of-lap prediction under the active plan every ``prediction_every_m``.

    Emits ``/lap/prediction`` (:data:`~motorace.estimation.live.PREDICTION_FIELDS`).
    """

    name = 'prediction'
    topics = ()
    output = PREDICTION

    def __init__(self, setup: ReplaySetup | None = None, bus: Bus | None = None) -> None:
        super().__init__(setup, bus)
        self._core: PredictorCore | None = None  # the lap_predictor node's core, when needed
        self._segments: list[tuple[float, float, float]] | None = None  # a plan not yet set
        self._battery: dict[str, float] | None = None
        self._next_m: tuple[float, float] | None = None
        self.rows: list[tuple[int, dict]] = []

    def _ensure(self) -> PredictorCore:
        """The node's core (made on first use), with the latest plan set."""
        core = self._core
        if core is None:
            s = self.setup
            core = self._core = PredictorCore(
                s.vehicle,
                s.track,
                initial_soc=s.initial_soc,
                initial_cell_temp_c=s.initial_cell_temp_c,
            )
        if self._segments is not None:
            core.set_plan(self._segments)
            self._segments = None
        return core

    def _process_recorded(self, window: Any) -> None:
        """Decode the recorded ``/lap/prediction``."""
        for raw in window.raw.get(PREDICTION, []):
            fields = labelled(raw)
            if fields is None:
                self._error('bad_prediction')
                continue
            self.rows.append((raw.log_time_ns, fields))

    def _compute(self, window: Any, emit: Callable) -> None:
        """Predict at each ``prediction_every_m`` step of the lap, as the node."""
        rows = [(t, 0, f) for t, f in self.bus.new('progress', self)]
        rows += [(t, 1, f) for t, f in self.bus.new('battery', self)]
        rows += [(t, 2, f) for t, f in self.bus.new('plan', self)]
        rows.sort(key=lambda r: (r[0], r[1]))
        step = self.setup.prediction_every_m
        for t_ns, kind, f in rows:
            if kind == 2:
                self._segments = f
                continue
            core = self._ensure()
            if kind == 1:
                self._battery = f
                lap = self.bus.all('progress')
                core.battery(lap[-1][1]['lap'] if lap else None, f['soc'], f['cell_temp_c'])
                continue
            key = (f['lap'], math.floor(f['distance_m'] / step))
            if self._battery is None or core.lap_start is None or key == self._next_m:
                continue
            self._next_m = key
            try:
                self._predict(core, t_ns, f, emit)
            except MotoraceError as exc:
                self._error(type(exc).__name__)

    def _predict(self, core: PredictorCore, t_ns: int, progress: dict, emit: Callable) -> None:
        b = self._battery
        fields = core.predict(progress, b['soc'], b['cell_temp_c']) if b is not None else None
        if fields is None:
            return
        values = [fields[k] for k in PREDICTION_FIELDS]
        fields['lap'] = progress['lap']
        self.rows.append((t_ns, fields))
        emit(PREDICTION, bags.labelled_array_msg(PREDICTION_FIELDS, values), t_ns)
        self.emitted += 1

    def _by_lap(self) -> dict[int, tuple[dict | None, list[dict]]]:
        """Lap number (1-based) -> (its lap row or None, its predictions)."""
        laps = self.bus.lap_rows()
        out: dict[int, tuple[dict | None, list[dict]]] = {}
        for t_ns, f in self.rows:
            if 'lap' in f:
                n = int(f['lap']) + 1
            else:  # recorded: the lap whose span holds the stamp
                t = f.get('stamp_s', t_ns / NS_PER_S)
                n = next(
                    (r['lap'] for r in laps if t < r['end_s']), laps[-1]['lap'] if laps else 1
                )
            row = next((r for r in laps if r['lap'] == n), None)
            out.setdefault(n, (row, []))[1].append(f)
        return out

    def summary(self) -> dict[str, Any]:
        """Section of summary.json: per lap, predictions against the actual lap time."""
        laps = []
        for n, (row, preds) in sorted(self._by_lap().items()):
            pred = np.array([f['lap_time_s'] for f in preds])
            item: dict[str, Any] = {'lap': n, 'predictions': len(pred)}
            if row is not None and row['complete']:
                err = pred - row['lap_time_s']
                item |= {
                    'actual_lap_time_s': row['lap_time_s'],
                    'first_error_s': float(err[0]),
                    'last_error_s': float(err[-1]),
                    'mean_abs_error_s': float(np.abs(err).mean()),
                }
            laps.append(item)
        return {
            'source': self.source,
            'predictions': len(self.rows),
            'laps': laps,
            'errors': self.errors,
        }

    def figures(self, directory: Path) -> list[str]:
        """``lap_prediction.png``: predicted lap time against distance, actual as a line."""
        if not self.rows:
            return []
        lines = []
        for n, (row, preds) in sorted(self._by_lap().items()):
            d = np.array([f['distance_m'] for f in preds]) / 1e3
            lines.append((d, [f['lap_time_s'] for f in preds], f'lap {n} predicted', None))
            lines.append((d, [f['plan_lap_time_s'] for f in preds], f'lap {n} plan', None))
            if row is not None and row['complete']:
                actual = [row['lap_time_s']] * 2
                lines.append((d[[0, -1]], actual, f'lap {n} actual', None))
        plot(
            directory / 'lap_prediction.png',
            'Predicted vs actual lap time',
            'distance from the lap line [km]',
            [('lap time [s]', lines)],
        )
        return ['lap_prediction.png']
