"""Per-straight deployment: settings, sampled responses and the sensitivity frontier.

Thesis 7.1.1: each straight's response (lap-time delta and energy, or temperature, delta) is
sampled at several settings of its control variable — the power-cut ("clip") point for the
energy strategy, the speed limit for the temperature strategy — and interpolated. Straights
are treated as independent: one sample lap sets every other straight (alternating parity) and
leaves its neighbours at full deployment, and each straight's window includes the straight after
it, so a slower arrival at the next apex is charged to the straight that caused it.

The :class:`Frontier` ranks all (straight, setting-interval) pieces by sensitivity — lap-time
gain per kWh or per °C — on the lower convex hull of each straight's (cost, time) samples, so
the ranking is monotone down each straight ("ranked by distance along it", thesis fig. 7.2).
Spending a budget greedily in that order is the thesis' sensitivity threshold: the threshold is
the sensitivity of the last piece bought.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from motorace.errors import ModelError
from motorace.model.lapsim import LapResult
from motorace.model.powertrain import peak_torque_nm
from motorace.strategy.laps import LapRunner
from motorace.strategy.limits import Limits, Segment
from motorace.strategy.straights import Straight, window_sums

__all__ = [
    'COST_UNITS',
    'Deployment',
    'Frontier',
    'Responses',
    'build_frontier',
    'clip_grid',
    'lap_costs',
    'sample_responses',
    'to_limits',
]

#: Units of the two cost axes of a frontier.
COST_UNITS = {'energy': 'kWh', 'heat': '°C'}


@dataclass(frozen=True, kw_only=True, eq=False)
class Deployment:
    """Per-straight settings: power cut as a fraction of the straight, and speed limit.

    ``clip[k] = 1`` deploys to the end of straight ``k``; ``speed_limit_mps[k] = inf`` is none.
    """

    clip: np.ndarray
    speed_limit_mps: np.ndarray

    @classmethod
    def full(cls, n: int) -> Deployment:
        """No cut, no speed limit on any of ``n`` straights."""
        return cls(clip=np.ones(n), speed_limit_mps=np.full(n, np.inf))

    def with_clip(self, clip: np.ndarray) -> Deployment:
        """Same speed limits, new cut points."""
        return Deployment(clip=np.clip(clip, 0.0, 1.0), speed_limit_mps=self.speed_limit_mps)

    def with_speed(self, speed_mps: np.ndarray) -> Deployment:
        """Same cut points, new speed limits."""
        return Deployment(clip=self.clip, speed_limit_mps=np.asarray(speed_mps, dtype=float))


def to_limits(
    deployment: Deployment,
    straights: tuple[Straight, ...],
    runner: LapRunner,
    *,
    vehicle: str,
    track: str,
    strategy: str,
    predicted: dict[str, float] | None = None,
) -> Limits:
    """The limits file of a deployment (values rounded as written: 0.1 m, 0.01 m/s, 0.1 N·m).

    Each straight gives one segment, or two when it has a power cut: full torque up to the cut,
    zero torque (coast, then regen/brakes as the next corner needs) after it. Full torque is
    the motor's peak (:func:`~motorace.model.powertrain.peak_torque_nm`, rounded down), never
    the demand map's nominal maximum above it.
    """
    v_top = np.floor(runner.top_speed_mps * 100.0) / 100.0
    t_full = math.floor(peak_torque_nm(runner.vehicle) * 10.0) / 10.0
    segments = []
    for g, u, v in zip(straights, deployment.clip, deployment.speed_limit_mps, strict=True):
        speed = float(min(np.floor(v * 100.0) / 100.0, v_top)) if np.isfinite(v) else v_top
        cut = round(g.start_m + float(u) * g.length_m, 1)
        end = round(g.end_m, 1)
        start = round(g.start_m, 1)
        if u < 1.0 and cut < end:
            if cut > start:
                segments.append(
                    Segment(
                        start_m=start, end_m=cut, speed_limit_mps=speed, torque_limit_nm=t_full
                    )
                )
            segments.append(
                Segment(
                    start_m=max(cut, start), end_m=end, speed_limit_mps=speed, torque_limit_nm=0.0
                )
            )
        else:
            segments.append(
                Segment(start_m=start, end_m=end, speed_limit_mps=speed, torque_limit_nm=t_full)
            )
    return Limits(
        vehicle=vehicle,
        track=track,
        strategy=strategy,
        lap_length_m=round(runner.track.length_m, 1),
        segments=tuple(segments),
        power_limit_w=runner.power_limit_w,
        predicted=dict(predicted or {}),
    )


def lap_costs(lap: LapResult, runner: LapRunner) -> dict[str, np.ndarray]:
    """Per-step time (s), energy (kWh) and ohmic heat as cell temperature rise (°C).

    The heat proxy is ``(I/N_p)² R_cell Δt / (m c_p)`` with the fixed cell resistance (R0 + R1
    at 25 °C): the temperature a straight adds before cooling, independent of history.
    """
    dt = np.diff(lap.t_s)
    bat = runner.vehicle.battery
    i_cell = lap.pack_current_a[:-1] / bat.cells_parallel
    heat = i_cell**2 * bat.r_fixed_ohm * dt / (bat.cell_mass_kg * bat.cell_cp_jpkgk)
    return {
        'time': dt,
        'energy': lap.battery_power_w[:-1] * dt / 3.6e6,
        'heat': heat,
    }


def clip_grid(samples: int) -> np.ndarray:
    """Cut-point fractions, denser near the apex where the gain per kWh is highest."""
    if samples < 3:
        raise ModelError(f'need at least 3 samples per straight, got {samples}')
    return np.linspace(0.0, 1.0, samples) ** 2


@dataclass(frozen=True, kw_only=True, eq=False)
class Responses:
    """Sampled responses: ``[straight, sample]`` deltas against full deployment."""

    u: np.ndarray  # settings sampled (last = 1, full deployment)
    time_s: np.ndarray  # extra lap time over the window
    cost: dict[str, np.ndarray]  # saved energy (kWh) and heat (°C) over the window
    min_speed_mps: np.ndarray  # lowest speed on the straight itself
    reference: LapResult
    laps: int


def sample_responses(
    runner: LapRunner,
    straights: tuple[Straight, ...],
    base: Deployment,
    setting: Callable[[Deployment, np.ndarray, float], Deployment],
    u: np.ndarray,
) -> Responses:
    """Sample each straight at settings ``u`` (``setting(base, k_mask, u) -> Deployment``).

    Two laps per setting below 1 (even, odd straights) plus the reference lap at ``base``;
    the laps run on the runner's process pool.
    """
    n = len(straights)
    parity = np.arange(n) % 2
    u = np.asarray(u, dtype=float)
    if u[-1] != 1.0:
        u = np.append(u, 1.0)
    plans = [_limits(base, straights, runner)]
    for x in u[:-1]:
        for p in (0, 1):
            plans.append(_limits(setting(base, parity == p, x), straights, runner))
    laps = runner.simulate_many(plans)
    ref = laps[0]
    ref_cost = lap_costs(ref, runner)
    ref_sum = {k: window_sums(v, straights, 2) for k, v in ref_cost.items()}
    k_s = len(u)
    time_s = np.zeros((n, k_s))
    cost = {'energy': np.zeros((n, k_s)), 'heat': np.zeros((n, k_s))}
    vmin = np.zeros((n, k_s))
    vmin[:, -1] = [ref.v_mps[g.start_i : g.end_i + 1].min() for g in straights]
    for j in range(k_s - 1):
        for p in (0, 1):
            lap = laps[1 + 2 * j + p]
            sums = {k: window_sums(v, straights, 2) for k, v in lap_costs(lap, runner).items()}
            sel = parity == p
            time_s[sel, j] = (sums['time'] - ref_sum['time'])[sel]
            for name in cost:
                cost[name][sel, j] = (ref_sum[name] - sums[name])[sel]
            vmin[sel, j] = [
                lap.v_mps[g.start_i : g.end_i + 1].min()
                for g, on in zip(straights, sel, strict=True)
                if on
            ]
    return Responses(
        u=u, time_s=time_s, cost=cost, min_speed_mps=vmin, reference=ref, laps=len(laps)
    )


def _limits(dep: Deployment, straights: tuple[Straight, ...], runner: LapRunner) -> Limits:
    return to_limits(dep, straights, runner, vehicle='', track='', strategy='sample')


@dataclass(frozen=True, kw_only=True, eq=False)
class Frontier:
    """Deployment pieces in decreasing sensitivity (lap-time gain per unit cost).

    Piece ``p`` raises straight ``straight[p]``'s setting from ``u0[p]`` to ``u1[p]`` at cost
    ``cost[p]`` (kWh or °C) for ``gain[p]`` seconds.
    """

    kind: str
    floor: np.ndarray  # per-straight lower bound setting
    straight: np.ndarray
    u0: np.ndarray
    u1: np.ndarray
    cost: np.ndarray
    gain: np.ndarray

    @property
    def sensitivity(self) -> np.ndarray:
        """Lap-time gain per unit cost of each piece (s/kWh or s/°C)."""
        return self.gain / np.maximum(self.cost, 1e-12)

    @property
    def total_cost(self) -> float:
        """Cost of buying every piece (full deployment over the lower bound)."""
        return float(self.cost.sum())

    def _free(self, free: np.ndarray | None) -> np.ndarray:
        return np.ones(self.straight.size, bool) if free is None else free[self.straight]

    def allocate(self, budget: float, free: np.ndarray | None = None) -> np.ndarray:
        """Settings per straight after spending ``budget`` in sensitivity order.

        ``free`` (per straight) restricts the spending to those straights (re-planning).
        """
        on = self._free(free)
        cost = np.where(on, self.cost, 0.0)
        cum = np.cumsum(cost)
        spent_before = cum - cost
        frac = np.clip((budget - spent_before) / np.maximum(cost, 1e-12), 0.0, 1.0)
        frac = frac * on
        u = self.floor.copy()
        reached = self.u0 + frac * (self.u1 - self.u0)
        np.maximum.at(u, self.straight, np.where(frac > 0.0, reached, -np.inf))
        return u

    def spent(self, u: np.ndarray, free: np.ndarray | None = None) -> float:
        """Budget that :meth:`allocate` needs to reach settings ``u`` on the free straights."""
        on = self._free(free)
        have = u[self.straight]
        frac = np.clip((have - self.u0) / np.maximum(self.u1 - self.u0, 1e-12), 0.0, 1.0)
        return float(np.sum(frac * self.cost * on))

    def threshold(self, budget: float, free: np.ndarray | None = None) -> float:
        """Sensitivity of the last piece bought with ``budget`` (the thesis' threshold)."""
        cost = np.where(self._free(free), self.cost, 0.0)
        bought = np.flatnonzero((cost > 0.0) & (np.cumsum(cost) - cost < budget))
        return float(self.sensitivity[bought[-1]]) if bought.size else float('inf')


def _lower_hull(c: np.ndarray, t: np.ndarray) -> list[int]:
    """Indices of the lower convex hull of points sorted by ``c`` (monotone chain)."""
    hull: list[int] = []
    for i in range(c.size):
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            cross = (c[b] - c[a]) * (t[i] - t[a]) - (t[b] - t[a]) * (c[i] - c[a])
            if cross > 0.0:
                break
            hull.pop()
        hull.append(i)
    return hull


def build_frontier(resp: Responses, kind: str, floor: np.ndarray) -> Frontier:
    """The sensitivity-ordered pieces of every straight above its lower-bound setting.

    Parameters
    ----------
    resp
        Sampled responses (:func:`sample_responses`).
    kind
        ``'energy'`` (lap time per kWh) or ``'heat'`` (lap time per °C).
    floor
        Lower-bound setting of each straight (a sampled value of ``resp.u``).
    """
    if kind not in COST_UNITS:
        raise ModelError(f'unknown frontier cost {kind!r} (choose from {list(COST_UNITS)})')
    rows = []
    for k in range(resp.time_s.shape[0]):
        j0 = int(np.searchsorted(resp.u, floor[k] - 1e-12))
        u = resp.u[j0:]
        # cost used over the lower bound and time relative to it, made monotone in the setting
        used = np.maximum.accumulate(resp.cost[kind][k, j0] - resp.cost[kind][k, j0:])
        t = np.minimum.accumulate(resp.time_s[k, j0:])
        hull = _lower_hull(used, t)
        for a, b in itertools.pairwise(hull):
            gain = t[a] - t[b]
            if gain <= 0.0:
                break
            rows.append((k, u[a], u[b], used[b] - used[a], gain))
    if not rows:
        z = np.zeros(0)
        return Frontier(kind=kind, floor=floor, straight=z.astype(int), u0=z, u1=z, cost=z, gain=z)
    arr = np.array(rows)
    sens = arr[:, 4] / np.maximum(arr[:, 3], 1e-12)
    order = np.lexsort((arr[:, 1], arr[:, 0], -sens))
    arr = arr[order]
    return Frontier(
        kind=kind,
        floor=np.asarray(floor, dtype=float),
        straight=arr[:, 0].astype(int),
        u0=arr[:, 1],
        u1=arr[:, 2],
        cost=arr[:, 3],
        gain=arr[:, 4],
    )
