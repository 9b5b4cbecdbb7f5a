"""The rider as measured: fit :class:`~motorace.model.rider.RiderParams` to a log's speeds.

The forward model is the lap simulator itself (:mod:`motorace.model.lapsim`) with the
rider as its input: the log's laps are simulated from the start line with a candidate
rider (the session distance of every point known, so warm-up and fatigue apply where they
do) and the GPS speed of every sample is compared with the simulated speed at its course
point and lap (``ctx.track_index``; a GPS fix carries its position and its speed with the
same latency). The residual is ``v_GPS − v_sim(lap, point)``.

The fit is bounded coordinate descent (Brent's method per parameter within its documented
range, :data:`FIT_RANGES`, two sweeps) on the fit part of the log; the gain is the
held-out speed RMSE against the vehicle file's rider (normally full effort). A value that
ends within 0.5 % of the far end of its range (away from full effort) is flagged
``at_bound``: the rider lies beyond the range, and the value is not a measurement.

Rider or grip (:func:`attribute_corners`): a grip loss (λμy scaled, the ``tyre_grip``
cause) shrinks the whole friction ellipse, so it limits every corner's entry and exit as
well as its apex; a rider's corner margin lowers the apex speed and leaves the tyre
longitudinal capacity to spare on the way in and out. On the lap simulator the two give
different speed profiles: the model that predicts the held-out speeds best (a rider, a grip
scale, both, or neither; the simpler one unless the other is better by ``margin``) is the
verdict, and ``diagnose --fit-rider`` drops a ``tyre_grip`` the speeds call the rider's.
The default diagnosis runs the same test, cheaper (:func:`rider_or_grip`: the corner
utilisation alone against the grip scale alone), whenever it selects ``tyre_grip``.

:func:`utilisation_profile` gives, per course point, the speed used (median over the log's
passes) against the envelope's speed (the full-effort lap): the report's "rider
utilisation" plot, where the time goes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from motorace.diagnosis.channels import Context, scaled_grip
from motorace.errors import DataError
from motorace.model.effects import EFFECTS
from motorace.model.lapsim import LapOptions, LapSimulator
from motorace.model.rider import FULL_EFFORT, RiderParams

__all__ = [
    'DEFAULT_PARAMETERS',
    'FIT_RANGES',
    'Attribution',
    'GripCheck',
    'RiderFit',
    'attribute_corners',
    'fit_rider',
    'lap_positions',
    'rider_or_grip',
    'utilisation_profile',
]

Array = NDArray[np.float64]

#: Fitted fields and their ranges: the documented ranges of the ``rider_*`` synth effects.
FIT_RANGES: dict[str, tuple[float, float]] = {
    name.removeprefix('rider_'): (e.low, e.high)
    for name, e in EFFECTS.items()
    if e.kind == 'rider'
}
DEFAULT_PARAMETERS = ('corner_utilisation', 'brake_utilisation', 'liftoff_s')
"""What ``diagnose --fit-rider`` fits unless told otherwise (the thesis' three)."""
_SWEEPS = 2
_XTOL = 2e-3  # of the range: Brent's tolerance
_BOUND = 5e-3  # of the range: a fit this close to an end is at the bound (> Brent's tolerance)
_MIN_SAMPLES = 20
_MIN_SPEED_MPS = 5.0  # slower samples (pit lane, stopped) are no evidence about the rider


@dataclass(frozen=True, kw_only=True)
class RiderFit:
    """A rider fitted on one part of a log and scored on the rest (speeds in m/s)."""

    rider: RiderParams
    parameters: dict[str, float]
    at_bound: dict[str, bool]
    rmse_before_mps: float  # held out, the vehicle file's rider
    rmse_after_mps: float  # held out, the fitted rider
    gain_pct: float
    laps: int

    def as_dict(self) -> dict[str, Any]:
        """JSON form (``rider`` of ``motorace diagnose --fit-rider``)."""
        return {
            'parameters': {k: round(v, 4) for k, v in self.parameters.items()},
            'at_bound': self.at_bound,
            'rmse_before_mps': round(self.rmse_before_mps, 4),
            'rmse_after_mps': round(self.rmse_after_mps, 4),
            'gain_pct': round(self.gain_pct, 2),
            'laps': self.laps,
        }


def lap_positions(ctx: Context) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Lap (0 from the first sample) and course point of every sample of a log with a track.

    A lap starts where the course point falls back by more than half the course.
    """
    idx, track = ctx.track_index, ctx.track
    if idx is None or track is None:
        raise DataError(f'{ctx.log.source}: the rider fit needs --track and GPS positions')
    wraps = np.diff(idx) < -track.n_points // 2
    lap = np.concatenate([[0], np.cumsum(wraps)]).astype(np.intp)
    return lap, idx


class _Speeds:
    """The measured speeds and the lap simulation they are compared with."""

    def __init__(self, ctx: Context, base: RiderParams) -> None:
        if ctx.track is None or not ctx.log.has('gps_speed_mps'):
            raise DataError(f'{ctx.log.source}: the rider fit needs --track and GPS speed')
        self.track = ctx.track
        self.lap, self.point = lap_positions(ctx)
        self.laps = int(self.lap[-1]) + 1
        measured = ctx.log['gps_speed_mps']
        self.ok = np.isfinite(measured) & (measured > _MIN_SPEED_MPS)
        self.measured = np.where(self.ok, measured, 0.0)
        self.sim = LapSimulator(dataclasses.replace(ctx.vehicle, rider=FULL_EFFORT))
        self.base = base
        self._cache: dict[RiderParams, Array] = {}

    def predicted(self, rider: RiderParams) -> Array:
        """Simulated speed at every sample's lap and course point."""
        if rider not in self._cache:
            res = self.sim.simulate(self.track, LapOptions(laps=self.laps, rider=rider))
            n = self.track.n_points
            self._cache[rider] = res.v_mps[self.lap * n + self.point]
        return self._cache[rider]

    def rmse(self, rider: RiderParams, part: NDArray[np.bool_]) -> float:
        m = part & self.ok
        r = self.measured[m] - self.predicted(rider)[m]
        return float(np.sqrt(np.mean(r * r)))


def _with(rider: RiderParams, name: str, value: float) -> RiderParams:
    changes: dict[str, float] = {name: float(value)}
    if name == 'warmup_utilisation' and rider.warmup_distance_m == 0.0:
        changes['warmup_distance_m'] = 3000.0  # as the synth effect (effects.py)
    return dataclasses.replace(rider, **changes)


def _at_far_bound(name: str, value: float) -> bool:
    """Whether ``value`` sits at the end of its range away from the full-effort rider.

    That end is where a rider beyond the range would be fitted; the other end is the
    full-effort value itself (no effect), a measurement like any other.
    """
    lo, hi = FIT_RANGES[name]
    full = EFFECTS[f'rider_{name}'].nominal
    far = lo if abs(full - hi) < abs(full - lo) else hi
    return bool(abs(value - far) <= _BOUND * (hi - lo))


def fit_rider(
    ctx: Context,
    fit: NDArray[np.bool_],
    parameters: Sequence[str] = DEFAULT_PARAMETERS,
) -> RiderFit:
    """Fit the rider's ``parameters`` on the samples ``fit``; score on the others.

    Starts from the vehicle file's rider; each parameter within :data:`FIT_RANGES`.
    """
    bad = [p for p in parameters if p not in FIT_RANGES]
    if bad:
        raise DataError(f'rider fit: unknown parameter(s) {bad} (known: {list(FIT_RANGES)})')
    speeds = _Speeds(ctx, ctx.vehicle.rider)
    held = ~fit
    if (fit & speeds.ok).sum() < _MIN_SAMPLES or (held & speeds.ok).sum() < _MIN_SAMPLES:
        raise DataError(f'{ctx.log.source}: too few moving samples for the rider fit')
    rider = ctx.vehicle.rider
    for _ in range(_SWEEPS):
        for name in parameters:
            lo, hi = FIT_RANGES[name]
            res = minimize_scalar(
                lambda x, n=name, r=rider: speeds.rmse(_with(r, n, x), fit),
                bounds=(lo, hi),
                method='bounded',
                options={'xatol': _XTOL * (hi - lo)},
            )
            if res.fun < speeds.rmse(rider, fit):
                rider = _with(rider, name, float(res.x))
    values = {name: float(getattr(rider, name)) for name in parameters}
    at_bound = {name: _at_far_bound(name, v) for name, v in values.items()}
    before = speeds.rmse(ctx.vehicle.rider, held)
    after = speeds.rmse(rider, held)
    return RiderFit(
        rider=rider,
        parameters=values,
        at_bound=at_bound,
        rmse_before_mps=before,
        rmse_after_mps=after,
        gain_pct=100.0 * (1.0 - after / before) if before > 0.0 else 0.0,
        laps=speeds.laps,
    )


def utilisation_profile(ctx: Context, rider: RiderParams | None = None) -> dict[str, Array]:
    """Per course point: the speed used (median of the log's passes) and the envelope speed.

    ``envelope_mps`` is the full-effort lap of the vehicle, ``rider_mps`` the lap of
    ``rider`` (if given), ``used_mps`` NaN where the log never passed.
    """
    speeds = _Speeds(ctx, FULL_EFFORT)
    track = speeds.track
    n = track.n_points
    used = np.full(n, np.nan)
    for k in np.unique(speeds.point[speeds.ok]).tolist():
        used[k] = float(np.median(speeds.measured[speeds.ok & (speeds.point == k)]))
    lap = speeds.sim.simulate(track, LapOptions(laps=1))
    out = {'s_m': np.asarray(track.s_m, dtype=float), 'used_mps': used,
           'envelope_mps': lap.v_mps[:n]}  # fmt: skip
    if rider is not None:
        out['rider_mps'] = speeds.sim.simulate(track, LapOptions(rider=rider)).v_mps[:n]
    return out


_GRIP = EFFECTS['tyre_grip']


@dataclass(frozen=True, kw_only=True)
class Attribution:
    """Whose the corner speeds are: held-out speed RMSE of each model, and the verdict."""

    verdict: str  # 'neither', 'rider', 'grip' or 'both'
    grip: float  # the grip scale of the verdict's model (1: none)
    rider: RiderFit  # the rider fitted on the verdict's grip (grip, both) or on the file's
    rmse_mps: dict[str, float]  # held out: nominal, rider, grip, both

    def as_dict(self) -> dict[str, Any]:
        """JSON form (``rider.attribution`` of ``motorace diagnose --fit-rider``)."""
        return {
            'verdict': self.verdict,
            'tyre_grip': round(self.grip, 4),
            'heldout_speed_rmse_mps': {k: round(v, 4) for k, v in self.rmse_mps.items()},
        }


def _fit_grip(ctx: Context, rider: RiderParams, fit: NDArray[np.bool_]) -> float:
    """Grip scale (``tyre_grip`` range) that best predicts the fit part's speeds."""
    speeds: dict[float, _Speeds] = {}

    def cost(g: float) -> float:
        key = round(float(g), 4)
        if key not in speeds:
            speeds[key] = _Speeds(_grip_context(ctx, key), rider)
        return speeds[key].rmse(rider, fit)

    res = minimize_scalar(
        cost, bounds=(_GRIP.low, _GRIP.high), method='bounded', options={'xatol': 2e-3}
    )
    return round(float(res.x), 4)


def _grip_context(ctx: Context, grip: float, rider: RiderParams | None = None) -> Context:
    """``ctx`` with the vehicle's grip scaled (and its rider replaced, if given)."""
    vehicle = scaled_grip(ctx.vehicle, grip)
    if rider is not None:
        vehicle = dataclasses.replace(vehicle, rider=rider)
    return Context(vehicle, ctx.log, ctx.track, ctx.fit)


_GRID_GRIP = np.linspace(_GRIP.low, 1.0, 7)
_GRID_U = np.linspace(FIT_RANGES['corner_utilisation'][0], 1.0, 9)


def _grid_both(ctx: Context, fit: NDArray[np.bool_]) -> tuple[float, float]:
    """Grip scale and corner utilisation together: the best node of a grid on ``fit``.

    One at a time, each takes the other's share (a rider margin on a grip loss is a
    larger grip loss, or a larger margin): the pair is searched jointly.
    """
    best = (np.inf, 1.0, 1.0)
    base = ctx.vehicle.rider
    for g in _GRID_GRIP.tolist():
        speeds = _Speeds(_grip_context(ctx, g), base)
        for u in _GRID_U.tolist():
            cost = speeds.rmse(dataclasses.replace(base, corner_utilisation=u), fit)
            best = min(best, (cost, g, u))
    return round(best[1], 4), round(best[2], 4)


def attribute_corners(
    ctx: Context,
    fit: NDArray[np.bool_],
    parameters: Sequence[str] = DEFAULT_PARAMETERS,
    margin: float = 0.1,
    min_gain_pct: float = 25.0,
) -> Attribution:
    """Rider, grip, both or neither: the model whose lap predicts the held-out speeds.

    Four models, each fitted on ``fit``: nominal; the rider (:func:`fit_rider`); a grip
    scale with the vehicle's rider; both (grip and corner utilisation on a grid, then the
    rider refitted on that grip). The verdict is the simplest model (in that order) whose
    held-out RMSE is within ``margin`` of the best one's; ``neither`` unless the best
    cuts the nominal held-out RMSE by ``min_gain_pct`` (the virtual bike's own rider, at
    0.99 of the corner speed, gains ~20 %: no rider cause).
    """
    held = ~fit
    rider_fit = fit_rider(ctx, fit, parameters)
    base = ctx.vehicle.rider
    g_only = _fit_grip(ctx, base, fit)
    g_both, u_both = _grid_both(ctx, fit)
    start = dataclasses.replace(base, corner_utilisation=u_both)
    both_ctx = _grip_context(ctx, g_both, start)
    both_fit = fit_rider(both_ctx, fit, parameters)
    rmse = {
        'nominal': rider_fit.rmse_before_mps,
        'rider': rider_fit.rmse_after_mps,
        'grip': _Speeds(_grip_context(ctx, g_only), base).rmse(base, held),
        'both': both_fit.rmse_after_mps,
    }
    best = min(rmse.values())
    verdict = next(
        k for k in ('nominal', 'rider', 'grip', 'both') if rmse[k] <= best * (1 + margin)
    )
    if best > (1.0 - min_gain_pct / 100.0) * rmse['nominal']:
        verdict = 'nominal'
    grip = {'nominal': 1.0, 'rider': 1.0, 'grip': g_only, 'both': g_both}[verdict]
    chosen = rider_fit
    if verdict in ('grip', 'both'):  # the rider on that grip, scored against the file's
        after = both_fit.rmse_after_mps
        gain = 100.0 * (1.0 - after / rmse['nominal']) if rmse['nominal'] > 0.0 else 0.0
        chosen = dataclasses.replace(both_fit, rmse_before_mps=rmse['nominal'], gain_pct=gain)
    return Attribution(
        verdict='neither' if verdict == 'nominal' else verdict,
        grip=grip,
        rider=chosen,
        rmse_mps=rmse,
    )


@dataclass(frozen=True, kw_only=True)
class GripCheck:
    """Rider or grip for a selected ``tyre_grip``: held-out speed RMSE of each, the verdict."""

    verdict: str  # 'rider' or 'grip'
    grip: float  # the grip scale fitted on the speeds near the selection's
    rider: RiderFit  # the corner utilisation fitted on the speeds
    rmse_mps: dict[str, float]  # held out: nominal, rider, grip

    def as_dict(self) -> dict[str, Any]:
        """JSON form (``rider_check`` of ``motorace diagnose``)."""
        return {
            'verdict': self.verdict,
            'tyre_grip': round(self.grip, 4),
            'corner_utilisation': round(self.rider.parameters['corner_utilisation'], 4),
            'at_bound': self.rider.at_bound['corner_utilisation'],
            'heldout_speed_rmse_mps': {k: round(v, 4) for k, v in self.rmse_mps.items()},
        }

    def reason(self) -> str:
        """Why ``tyre_grip`` was dropped (verdict ``rider``)."""
        r = self.rmse_mps
        return (
            "the corner speeds are the rider's: a corner margin predicts the held-out speeds "
            f'to {r["rider"]:.3g} m/s, a grip loss to {r["grip"]:.3g} m/s (a grip loss would '
            'limit the entries and exits too)'
        )


_CHECK_STEP = 0.05  # grip nodes either side of the selection's value (apex lateral fit)


def _grip_near(ctx: Context, fit: NDArray[np.bool_], grip: float) -> tuple[float, _Speeds]:
    """Grip scale near ``grip`` that best predicts the fit part's speeds, and its lap.

    Three nodes ``grip ± 0.05`` and the vertex of the parabola through their fit-part RMSE
    (four envelopes: a grip scale needs a new one, ~3 s each, so no full Brent search);
    the apex lateral fit can be 5 % off a grip loss' speeds.
    """
    base = ctx.vehicle.rider
    laps: dict[float, _Speeds] = {}

    def cost(g: float) -> float:
        key = round(float(np.clip(g, _GRIP.low, _GRIP.high)), 4)
        if key not in laps:
            laps[key] = _Speeds(_grip_context(ctx, key), base)
        return laps[key].rmse(base, fit)

    nodes = np.array([grip - _CHECK_STEP, grip, grip + _CHECK_STEP])
    costs = np.array([cost(g) for g in nodes])
    curve = costs[0] - 2.0 * costs[1] + costs[2]
    if curve > 0.0:  # the vertex, within the nodes
        vertex = grip - 0.5 * _CHECK_STEP * (costs[2] - costs[0]) / curve
        cost(float(np.clip(vertex, nodes[0], nodes[2])))
    best = min(laps, key=lambda g: laps[g].rmse(base, fit))
    return best, laps[best]


def rider_or_grip(ctx: Context, fit: NDArray[np.bool_], grip: float) -> GripCheck:
    """Whether a selected grip loss ``grip`` is the rider's corner margin (held-out speeds).

    The cheap form of :func:`attribute_corners` the default diagnosis runs when it selects
    ``tyre_grip`` at ``grip`` (fitted to the apex lateral acceleration, which a rider's
    margin lowers as much): the corner utilisation alone (Brent on one lap simulator)
    against the grip scale alone (:func:`_grip_near`), both fitted to the log's speeds on
    ``fit``. A grip loss limits every corner's entry and exit too, a rider's margin only
    its apex: the model with the lower held-out speed RMSE is the verdict.
    """
    rider_fit = fit_rider(ctx, fit, ('corner_utilisation',))
    base = ctx.vehicle.rider
    g, speeds = _grip_near(ctx, fit, grip)
    rmse = {
        'nominal': rider_fit.rmse_before_mps,
        'rider': rider_fit.rmse_after_mps,
        'grip': speeds.rmse(base, ~fit),
    }
    verdict = 'rider' if rmse['rider'] < rmse['grip'] else 'grip'
    return GripCheck(verdict=verdict, grip=g, rider=rider_fit, rmse_mps=rmse)
