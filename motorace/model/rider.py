"""The rider: how much of the machine's envelope a rider uses (the ``rider:`` section).

The lap simulator (:mod:`motorace.model.lapsim`) finds the speed of a rider who uses the
whole envelope everywhere. The thesis explains most of its own gap between simulation and
race by the rider, not the bike (ch. 6.4: TT 2018 1081 s simulated against 1138.6 s raced,
Pikes Peak 2019 566 s against 619 s): a cautious approach on a cold track for the first
~3 km, lifting off earlier and braking more gently than optimal, apex speeds and throttle
pick-up with room to spare, and a correlation that deteriorates as the race goes on
(fitness, altitude). :class:`RiderParams` states that rider; the default is the full-effort
rider of the thesis' simulation (every pass exactly as without a rider).

What each parameter does in the speed-profile passes (exact relations implemented):

- **Corner utilisation** ``u`` (fraction of the lateral limit): the lateral speed limit
  solves ``v² |κ| = u · a_y,max(v)`` instead of ``v² |κ| = a_y,max(v)`` (fig. 6.9). With a
  speed-independent ``a_y,max`` this is ``v = √u · v_limit``; with downforce or load
  transfer the GGV's ``a_y,max(v)`` moves it a little. ``slow_corner_utilisation`` applies
  instead where the full-envelope corner speed is below ``slow_corner_speed_mps``
  (corner-speed classes).
- **Braking utilisation** ``b``: the backward pass (6.11–6.14) brakes with
  ``b · X_min(v, a_y)`` (tyre/stoppie limit times ``b``): braking points move earlier.
- **Lift-off** ``t_c``: the rider closes the throttle ``t_c`` seconds before the braking
  point and coasts (zero motor torque: driveline drag, aerodynamic drag, rolling
  resistance, grade) until the braking curve; the lift point is found so that the coast
  lasts ``t_c`` (bisection over the course points, one step's resolution).
- **Throttle pick-up** ``t_p``: after each apex (a minimum of the speed at the corner
  limit) the rider holds the apex speed for ``t_p`` seconds, i.e. over ``v_apex · t_p``
  metres, before the traction pass (6.15–6.19) opens the throttle.
- **Warm-up** and **fatigue** scale ``u`` and ``b`` along the session distance ``x``:
  ``m(x) = w(x) (1 − f x / 1000)``, ``w`` rising linearly from ``warmup_utilisation`` at
  the start to 1 at ``warmup_distance_m``, ``f = fatigue_per_km``.

Ranges are what the thesis' races suggest (sources on each field); the lower ends go a
little below them so that a first outing (the eMoto log) is inside.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorace.config import param

__all__ = [
    'FULL_EFFORT',
    'RiderParams',
    'apex_hold_envelope',
    'brake_utilisation',
    'corner_utilisation',
    'liftoff_envelope',
    'rider_envelope',
    'session_factor',
]

Array = NDArray[np.float64]
_MIN_UTILISATION = 0.05  # floor of u and b after warm-up and fatigue (a bike never stops)
_APEX_OF_LIMIT = 0.99  # a speed minimum this close to the corner limit is an apex


@dataclass(frozen=True, kw_only=True)
class RiderParams:
    """How much of the envelope the rider uses (all defaults: the full-effort rider)."""

    corner_utilisation: float = param(
        'lateral acceleration used at the apex / a_y,max (TT 2018: λμy 0.9 was fitted on '
        'apex speeds for rider confidence, thesis 4.4); typical 0.80-1.0',
        default=1.0,
        gt=0.5,
        le=1.0,
    )
    slow_corner_utilisation: float | None = param(
        'corner utilisation where the envelope corner speed is below slow_corner_speed_mps '
        '(null: corner_utilisation everywhere); typical 0.75-1.0',
        default=None,
        gt=0.5,
        le=1.0,
    )
    slow_corner_speed_mps: float = param(
        'envelope corner speed below which a corner is "slow" (hairpins, Pikes Peak)',
        default=25.0,
        gt=0.0,
        le=100.0,
    )
    brake_utilisation: float = param(
        'braking force used / the tyre-stoppie limit X_min (TT 2018 λμx 0.8, "braking more '
        'gently than optimal" at Pikes Peak, thesis 6.4.2); typical 0.6-1.0',
        default=1.0,
        gt=0.3,
        le=1.0,
    )
    liftoff_s: float = param(
        'coast time between closing the throttle and the braking point ("lifting off '
        'earlier", thesis 6.4.2; no number given: 0-2 s chosen, ~100 m at 50 m/s)',
        default=0.0,
        ge=0.0,
        le=3.0,
    )
    throttle_pickup_s: float = param(
        'time the apex speed is held before the throttle opens ("get on the power '
        'earlier", thesis 6.4.3; 0-2 s chosen)',
        default=0.0,
        ge=0.0,
        le=3.0,
    )
    warmup_distance_m: float = param(
        'session distance over which the rider warms up (Pikes Peak: cold track, no warm-up '
        'lap, apex speeds matched after ~3 km, thesis 6.4.2); 0 = no warm-up',
        default=0.0,
        ge=0.0,
        le=20000.0,
    )
    warmup_utilisation: float = param(
        'factor on corner and brake utilisation at the session start, rising linearly to 1 '
        'at warmup_distance_m; typical 0.8-1.0',
        default=1.0,
        gt=0.5,
        le=1.0,
    )
    fatigue_per_km: float = param(
        'loss of corner and brake utilisation per km ridden (Pikes Peak fig. 6.16: '
        'correlation deteriorates over the 20 km climb; 0-0.005 chosen: 10 % at 20 km)',
        default=0.0,
        ge=0.0,
        le=0.01,
    )

    @property
    def full_effort(self) -> bool:
        """True for the rider who uses the whole envelope everywhere (the default)."""
        return self == FULL_EFFORT


FULL_EFFORT = RiderParams()
"""The full-effort rider of the thesis' lap simulation."""


def session_factor(rider: RiderParams, distance_m: ArrayLike) -> Array:
    """``m(x) = w(x) (1 − f x / 1000)`` at session distances ``x`` (module docstring)."""
    x = np.asarray(distance_m, dtype=float)
    warm = np.ones_like(x)
    if rider.warmup_distance_m > 0.0:
        ramp = np.clip(x / rider.warmup_distance_m, 0.0, 1.0)
        warm = rider.warmup_utilisation + (1.0 - rider.warmup_utilisation) * ramp
    return warm * (1.0 - rider.fatigue_per_km * x / 1000.0)


def corner_utilisation(
    rider: RiderParams, v_envelope_mps: ArrayLike, distance_m: ArrayLike
) -> Array:
    """Utilisation ``u`` of the lateral limit per point (corner-speed class, session)."""
    v_env = np.asarray(v_envelope_mps, dtype=float)
    u = np.full(v_env.shape, rider.corner_utilisation)
    if rider.slow_corner_utilisation is not None:
        u = np.where(v_env < rider.slow_corner_speed_mps, rider.slow_corner_utilisation, u)
    return np.clip(u * session_factor(rider, distance_m), _MIN_UTILISATION, 1.0)


def brake_utilisation(rider: RiderParams, distance_m: ArrayLike) -> Array:
    """Utilisation ``b`` of the braking limit per point (over the session)."""
    b = rider.brake_utilisation * session_factor(rider, distance_m)
    return np.clip(b, _MIN_UTILISATION, 1.0)


def apex_hold_envelope(s_m: Array, v_mps: Array, v_corner_mps: Array, pickup_s: float) -> Array:
    """Speed cap of a rider who holds each apex speed ``pickup_s`` before opening the throttle.

    An apex is a minimum of the speed ``v_mps`` (a traction pass) within 1 % of the corner
    speed cap ``v_corner_mps`` there or one point before (the lateral limit, or a lower cap
    such as the virtual rider's pace; the minimum can fall a step after the cap itself,
    where the tyre has no traction to spare); the cap is ``v_apex`` over
    ``(s_apex, s_apex + v_apex pickup_s]`` and ``inf`` elsewhere.
    """
    cap = np.full(v_mps.shape, np.inf)
    if pickup_s <= 0.0 or v_mps.size < 3:
        return cap
    prev, here, nxt = v_mps[:-2], v_mps[1:-1], v_mps[2:]
    at_limit = here >= _APEX_OF_LIMIT * np.minimum(v_corner_mps[1:-1], v_corner_mps[:-2])
    apex = np.flatnonzero((here <= prev * (1.0 + 1e-9)) & (here < nxt) & at_limit) + 1
    for i in apex.tolist():
        end = int(np.searchsorted(s_m, s_m[i] + v_mps[i] * pickup_s, side='right'))
        cap[i + 1 : end] = np.minimum(cap[i + 1 : end], v_mps[i])
    return cap


#: ``coast_accel(i, v)``: acceleration (m/s²) of the coasting bike at point ``i``, speed ``v``.
CoastAccel = Callable[[int, float], float]


def _coast_from(
    lift: int, stop: int, v_lift: float, brake: list[float], ds: list[float], accel: CoastAccel
) -> tuple[list[float], float]:
    """Speeds of a coast from point ``lift`` until it meets the braking curve, and its time.

    The coast ends at the latest at point ``stop`` (the apex).
    """
    v, speeds, t = v_lift, [v_lift], 0.0
    for i in range(lift, stop):
        v2 = v * v + 2.0 * ds[i] * accel(i, v)
        vn = math.sqrt(v2) if v2 > 0.0 else 0.0
        if vn >= brake[i + 1]:
            return speeds, t
        t += 2.0 * ds[i] / max(v + vn, 1e-9)
        v = vn
        speeds.append(v)
    return speeds, t


def liftoff_envelope(
    v_mps: Array, v_brake_mps: Array, ds_m: Array, onsets: NDArray[np.int64],
    liftoff_s: float, accel: CoastAccel,
) -> tuple[Array, NDArray[np.bool_]]:  # fmt: skip
    """Speed cap of a rider who coasts ``liftoff_s`` before each braking point, and the coast.

    ``v_mps`` is a traction pass under the braking curve ``v_brake_mps``; ``onsets`` the
    steps where it starts braking. For each, the lift point ``L`` (between the speed minimum
    before the onset and the onset) is the latest whose coast lasts at least ``liftoff_s``
    before it meets the braking curve (bisection: the coast time grows as ``L`` moves back);
    the cap is the coast's speed from ``L`` to that meeting point (a coast that falls below
    the braking curve all the way to the apex ends there). Returns the cap (``inf``
    elsewhere) and the mask of the coast's steps.
    """
    cap = np.full(v_mps.shape, np.inf)
    coast = np.zeros(v_mps.shape, dtype=bool)
    if liftoff_s <= 0.0:
        return cap, coast
    brake, ds, v = v_brake_mps.tolist(), ds_m.tolist(), v_mps.tolist()
    last = len(v) - 1
    for j in onsets.tolist():
        lo, stop = j, j
        while lo > 0 and v[lo - 1] <= v[lo] + 1e-9:
            lo -= 1  # back to the previous speed minimum (the apex before this straight)
        while stop < last and v[stop + 1] <= v[stop] + 1e-9:
            stop += 1  # on to the apex of this braking zone
        best = lo
        hi = j
        while hi - lo > 1:  # invariant: coast time from lo >= liftoff_s > from hi
            mid = (lo + hi) // 2
            if _coast_from(mid, stop, v[mid], brake, ds, accel)[1] >= liftoff_s:
                lo = best = mid
            else:
                hi = mid
        speeds, _ = _coast_from(best, stop, v[best], brake, ds, accel)
        k = best + np.arange(len(speeds))
        cap[k] = np.minimum(cap[k], speeds)
        coast[k[:-1]] = True
    return cap, coast


#: ``traction(envelope)``: a traction pass under a braking envelope: its speeds, and per step
#: whether it brakes (or regenerates) down onto the envelope.
Traction = Callable[[list[float]], tuple[Array, NDArray[np.bool_]]]


def rider_envelope(
    v_brake_mps: list[float], s_m: Array, v_corner_mps: Array, ds_m: Array,
    rider: RiderParams, traction: Traction, accel: CoastAccel,
) -> tuple[list[float], NDArray[np.bool_] | None]:  # fmt: skip
    """The braking envelope with the rider's apex holds, then lift-off coasts (lap simulator).

    Both caps come from a traction pass under the envelope: first the apex speed held for
    the throttle pick-up (:func:`apex_hold_envelope`), then, on the pass under that, the
    coast before each braking onset (:func:`liftoff_envelope`). Returns the envelope and
    the coast's steps (``None``: no coast).
    """
    if rider.throttle_pickup_s <= 0.0 and rider.liftoff_s <= 0.0:
        return v_brake_mps, None
    env = np.asarray(v_brake_mps)
    v, braking = traction(v_brake_mps)
    if rider.throttle_pickup_s > 0.0:
        env = np.minimum(env, apex_hold_envelope(s_m, v, v_corner_mps, rider.throttle_pickup_s))
        if rider.liftoff_s <= 0.0:
            return env.tolist(), None
        v, braking = traction(env.tolist())
    onsets = np.flatnonzero(braking & ~np.concatenate([[False], braking[:-1]]))
    cap, coast = liftoff_envelope(v, env, ds_m, onsets, rider.liftoff_s, accel)
    return np.minimum(env, cap).tolist(), coast
