"""Baseline residuals, fit of candidate causes on one part of a log, held-out selection.

The log is split in time: the first ``fit_fraction`` fits, the rest scores (or, with
``split='blocks'``, the first ``fit_fraction`` of every block). A cause's
parameter is fitted (bounded by its prior range: a grid, then Brent's method around the best
node) to minimise the normalised squared residual of the channels it changes on the fit part,
each channel weighted by its sensor-noise variance (estimated from the baseline residual).
On the held-out part the cause is **significant** when

- its gain channel's RMSE falls by at least ``min_gain_pct``,
- no other channel it touches gets more than 10 % worse (the log contradicts it), and
- the Bayesian information criterion improves by more than ``bic_margin`` (6: "strong"
  evidence on Kass and Raftery's scale):
  ``ΔBIC = Σ_c n_c ln(SSE_c,after / SSE_c,before) + k ln Σ n_c`` over the channels ``c``
  the cause touches (each its own noise variance), with ``k = 1`` parameter and ``n_c`` the
  held-out samples divided by the residual's correlation length (a residual sampled at
  10 Hz is not 10 independent samples a second).

Selection is greedy: the best significant cause joins the model, all joined parameters are
refitted together (bounded Powell), the rest are refitted on top. When no single cause is
significant, pairs of the causes that improve the fit part most are refitted jointly
(effects on one channel can mask each other on part of the log); it stops when neither
finds anything ("no significant cause" when nothing is found at the first round). A cause
is scored on the channels it touches (:attr:`~motorace.diagnosis.causes.Cause.touches`)
only. After each joint refit every joined cause is tested for removal (:func:`_prune`): the
others refitted without it, it must still be significant on top of them, or it is dropped
(a second cause that only repaired a side effect of the first). What the final model leaves
well above the noise is reported by :mod:`motorace.diagnosis.unexplained`.

A selected ``tyre_grip`` is checked against the rider (``rider_check``, with a track and GPS
speed: :func:`motorace.diagnosis.rider.rider_or_grip`): the apex lateral acceleration a grip
loss lowers is lowered as much by a rider's corner margin, the lap's entries and exits are
not; when the held-out speeds call it the rider's, ``tyre_grip`` is dropped and the rider's
``rider_corner_utilisation`` named instead.

Every candidate also reports the band of its prior range this log cannot resolve
(:func:`unresolved_band`): values there would shift its channel by too little against the
floor of noise and model error to give a held-out gain of ``resolve_gain_pct`` — on a
log without the effect, the smallest departure the diagnosis could name.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypedDict

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize, minimize_scalar

from motorace.diagnosis.causes import CATALOGUE, Cause, by_name, nominal_effects
from motorace.diagnosis.channels import GROUPS, Context, Prediction, available_groups, predict
from motorace.diagnosis.log import DiagLog
from motorace.diagnosis.rider import GripCheck, rider_or_grip
from motorace.diagnosis.stats import channel_stats, correlation_length
from motorace.errors import DataError
from motorace.model.track import Track
from motorace.model.vehicle import Vehicle

__all__ = [
    'CandidateFit',
    'Diagnosis',
    'channel_stats',
    'correlation_length',
    'diagnose',
    'fit_mask',
    'unresolved_band',
    'usable_causes',
]

Array = NDArray[np.float64]
_GRID = 13
_PAIR_POOL = 4  # causes refitted in pairs when no single one is significant
_CONTRADICTION = 0.10  # a touched channel this much worse on the held-out part: contradicted


@dataclass(frozen=True, kw_only=True)
class DiagnoseOptions:
    """Settings of :func:`diagnose`.

    Attributes
    ----------
    fit_fraction, split, block_s
        Share of the log used to fit: with ``split='time'`` the first ``fit_fraction`` of
        it; with ``'blocks'`` the first ``fit_fraction`` of every ``block_s`` (effects that
        grow over a run, such as a winding derate, then appear in both parts).
    causes
        Candidates to consider (default: the whole catalogue the log supports).
    max_causes
        Most causes in the diagnosis.
    min_gain_pct, bic_margin
        Significance: held-out RMSE gain on the cause's channel and ΔBIC margin.
    resolve_gain_pct
        Held-out gain that sets each candidate's ``unresolved`` band
        (:func:`unresolved_band`): values inside it would not improve its channel that much.
    explain
        Report the channels the selected model leaves unexplained
        (:mod:`motorace.diagnosis.unexplained`).
    rider_check
        Check a selected ``tyre_grip`` against the rider's corner margin (see module doc).
    """

    fit_fraction: float = 0.6
    split: str = 'time'
    block_s: float = 100.0
    causes: tuple[Cause, ...] | None = None
    max_causes: int = 3
    min_gain_pct: float = 10.0
    bic_margin: float = 6.0
    resolve_gain_pct: float = 50.0
    explain: bool = True
    rider_check: bool = True

    def check(self) -> None:
        """DataError on a setting out of range."""
        if not 0.1 <= self.fit_fraction <= 0.9:
            raise DataError(f'fit fraction {self.fit_fraction!r} out of [0.1, 0.9]')
        if self.max_causes < 0:
            raise DataError(f'max causes {self.max_causes!r} must be >= 0')


@dataclass(frozen=True, kw_only=True)
class CandidateFit:
    """One cause fitted on the fit part and scored on the held-out part."""

    cause: str
    parameters: dict[str, float]
    channel: str
    rmse_before: float
    rmse_after: float
    gain_pct: float
    delta_bic: float
    significant: bool
    unresolved: tuple[float, float] | None = None
    kind: str = 'physical'
    channels: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Held-out RMSE ``(before, after)`` of every channel the cause touches."""

    @property
    def score(self) -> float:
        """Held-out evidence for the cause, ``−ΔBIC`` (higher is better)."""
        return -self.delta_bic

    def as_dict(self) -> dict[str, Any]:
        """JSON form (the ``candidates`` entries of ``motorace diagnose``)."""
        return {
            'cause': self.cause,
            'parameters': self.parameters,
            'channel': self.channel,
            'rmse_before': self.rmse_before,
            'rmse_after': self.rmse_after,
            'gain_pct': self.gain_pct,
            'score': round(self.score, 3),
            'significant': self.significant,
            'kind': self.kind,
            'unresolved': None if self.unresolved is None else [*map(_round, self.unresolved)],
            'channels': {
                k: {'rmse_before': _round(b), 'rmse_after': _round(a)}
                for k, (b, a) in self.channels.items()
            },
        }


@dataclass(frozen=True, kw_only=True)
class Diagnosis:
    """Result of :func:`diagnose`."""

    baseline: dict[str, dict[str, Any]]
    candidates: list[CandidateFit]
    selected: list[CandidateFit]
    effects: dict[str, float]
    heldout_after: dict[str, dict[str, Any]] = field(default_factory=dict)
    split_s: float = 0.0
    track: Track | None = field(default=None, repr=False)
    dropped: list[dict[str, Any]] = field(default_factory=list)
    unexplained: list[dict[str, Any]] = field(default_factory=list)
    rider_check: GripCheck | None = None

    def as_dict(self) -> dict[str, Any]:
        """The JSON result of ``motorace diagnose``."""
        named = []
        check = self.rider_check
        if check is not None and check.verdict == 'rider':
            u = check.rider.parameters['corner_utilisation']
            named = [
                {
                    'cause': 'rider_corner_utilisation',
                    'kind': 'rider',
                    'parameters': {'rider_corner_utilisation': round(u, 4)},
                    'gain_pct': round(check.rider.gain_pct, 2),
                    'at_bound': check.rider.at_bound['corner_utilisation'],
                }
            ]
        return {
            'baseline': {'channels': self.baseline},
            'split_s': self.split_s,
            'candidates': [c.as_dict() for c in self.candidates],
            'diagnosis': [
                {
                    'cause': c.cause,
                    'kind': c.kind,
                    'parameters': c.parameters,
                    'gain_pct': c.gain_pct,
                    'at_bound': _at_bound(c),
                }
                for c in self.selected
            ]
            + named,
            'dropped': self.dropped,
            'rider_check': None if check is None else check.as_dict(),
            'extended_heldout': self.heldout_after,
            'unexplained': self.unexplained,
        }


def _at_bound(fit: CandidateFit) -> bool:
    """Whether the fitted value sits at an end of its prior range (effect likely outside)."""
    c, value = by_name(fit.cause), fit.parameters[fit.cause]
    return bool(min(value - c.low, c.high - value) <= 1e-3 * (c.high - c.low))


def fit_mask(t_s: Array, fit_fraction: float, split: str, block_s: float) -> NDArray[np.bool_]:
    """Samples used to fit (the rest is held out), see :func:`diagnose`."""
    if split == 'time':
        return np.arange(t_s.size) < round(fit_fraction * t_s.size)
    if split == 'blocks':
        if not block_s > 0.0:
            raise DataError(f'block length {block_s!r} s must be > 0')
        return np.mod(t_s - t_s[0], block_s) < fit_fraction * block_s
    raise DataError(f"split {split!r}: choose 'time' or 'blocks'")


def usable_causes(
    log: DiagLog, causes: Sequence[Cause] = CATALOGUE, *, has_track: bool = False
) -> list[Cause]:
    """Causes whose gain channel the log can compute (the gradient needs a track)."""
    groups = set(available_groups(log))
    out = []
    for c in causes:
        if not log.has(*c.requires()) or not set(c.groups) & groups:
            continue
        if c.name == 'road_gradient' and not (has_track and log.has('lat_deg')):
            continue
        out.append(c)
    return out


class _Problem:
    """Masks, weights and cached predictions of one log split."""

    def __init__(self, ctx: Context, fit: NDArray[np.bool_]) -> None:
        self.ctx = ctx
        self.fit = fit
        self.held = ~fit

    def predictions(self, effects: Mapping[str, float], groups: Sequence[str]):
        return predict(self.ctx, effects, list(groups))

    def set_reference(self, preds: Mapping[str, Prediction]) -> None:
        """Masks from the nominal predictions; weights 1/σ² of each channel's noise.

        σ² is half the mean square of the baseline residual's sample-to-sample difference
        on the fit part (white sensor noise; model error is slow), floored at 1 % of the
        baseline mean square so a near-noiseless channel cannot take all the weight.
        """
        self.masks = {k: p.mask for k, p in preds.items()}
        self.weights: dict[str, float] = {}
        self.noise: dict[str, float] = {}  # white-noise variance of each channel
        for k, p in preds.items():
            r = np.where(self.masks[k] & self.fit, p.residual, np.nan)
            d = np.diff(r)
            d = d[np.isfinite(d)]
            ms = float(np.nanmean(r * r)) if np.isfinite(r).any() else 1.0
            noise = 0.5 * float(np.mean(d * d)) if d.size > 3 else ms
            self.noise[k] = noise
            self.weights[k] = 1.0 / max(noise, 0.01 * ms, 1e-12)

    def sse(
        self, preds: Mapping[str, Prediction], part: NDArray[np.bool_]
    ) -> dict[str, tuple[float, int]]:
        """Per channel: mean square × reference samples (masks may shrink), and samples."""
        out = {}
        for k, p in preds.items():
            ref = self.masks.get(k)
            if ref is None:
                continue
            base = ref & part
            m = base & p.mask
            if m.sum() < 3:
                continue
            r = p.residual[m]
            out[k] = (float(np.mean(r * r)) * int(base.sum()), int(base.sum()))
        return out

    def signature_ms(self, pred: Prediction | None, ref: Prediction | None, channel: str) -> float:
        """Held-out mean square of the predicted change ``pred − ref`` on ``channel``."""
        if pred is None or ref is None or channel not in self.masks:
            return 0.0
        d = pred.predicted - ref.predicted
        m = self.masks[channel] & self.held & np.isfinite(d)
        return float(np.mean(d[m] * d[m])) if m.sum() >= 3 else 0.0

    def objective(self, preds: Mapping[str, Prediction]) -> float:
        return sum(self.weights[k] * s for k, (s, _) in self.sse(preds, self.fit).items())


def _groups_of(causes: Sequence[Cause]) -> list[str]:
    return sorted({g for c in causes for g in c.groups})


def _touched(causes: Sequence[Cause]) -> set[str]:
    return {k for c in causes for k in c.touches}


def _only(preds: Mapping[str, Prediction], channels: set[str]) -> dict[str, Prediction]:
    return {k: p for k, p in preds.items() if k in channels}


class _ScoreOptions(TypedDict):
    """The significance settings :func:`_score` takes from :func:`diagnose`."""

    min_gain_pct: float
    bic_margin: float
    resolve_gain_pct: float


@dataclass(frozen=True)
class _Fit:
    """A 1-D fit: the value, the grid it searched and the held-out signature on that grid."""

    value: float
    grid: Array
    signature_ms: Array  # held-out mean square of pred(grid) − pred(start), gain channel
    objective_ratio: float  # fit-part objective at the value over that at the start


def _fit_one(
    problem: _Problem, base: Mapping[str, float], cause: Cause, channel: str | None = None
) -> _Fit:
    """Bounded 1-D fit of ``cause`` on the fit part, other effects held at ``base``.

    The objective is the cause's own gain channel (the other channels of its groups carry
    model error of their own that would pull the parameter). A grid over the prior range and
    the current value, then Brent's method around the best node; a flat objective (e.g. a
    derate threshold never reached) keeps the current value. The grid's predictions also
    give the cause's held-out signature (for :func:`unresolved_band`).
    """
    groups = list(cause.groups)
    channel = channel or cause.channel

    def gain_channel(x: float) -> Prediction | None:
        return problem.predictions({**base, cause.name: x}, groups).get(channel)

    def cost(pred: Prediction | None) -> float:
        return problem.objective({} if pred is None else {channel: pred})

    def f(x: float) -> float:
        return cost(gain_channel(x))

    start = float(base[cause.name])
    grid = np.union1d(np.linspace(cause.low, cause.high, _GRID), [start])
    preds = [gain_channel(x) for x in grid]
    values = np.array([cost(q) for q in preds])
    at_start = int(np.searchsorted(grid, start))
    signature = np.array([problem.signature_ms(q, preds[at_start], channel) for q in preds])
    if values.min() >= values[at_start] * (1.0 - 1e-9):
        k = at_start  # nothing on the grid beats the current value: refine around it
    else:
        ties = np.flatnonzero(values <= values.min() * (1.0 + 1e-9) + 1e-12)
        k = int(ties[np.argmin(np.abs(grid[ties] - start))])  # flat: nearest the current value
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    res = minimize_scalar(
        f, bounds=(lo, hi), method='bounded', options={'xatol': 1e-4 * (cause.high - cause.low)}
    )
    better = res.fun < values[k] * (1.0 - 1e-9)
    value, best = (float(res.x), float(res.fun)) if better else (float(grid[k]), values[k])
    ratio = best / values[at_start] if values[at_start] > 0.0 else 1.0
    return _Fit(value=value, grid=grid, signature_ms=signature, objective_ratio=float(ratio))


def unresolved_band(
    grid: Array, signature_ms: Array, start: float, floor_ms: float, gain_pct: float
) -> tuple[float, float]:
    """Values around ``start`` the log cannot resolve with a held-out gain of ``gain_pct``.

    A true value ``x`` shifts the channel by its signature ``S(x)`` (mean square over the
    held-out part); the model at ``start`` then has ``RMSE² = floor + S(x)`` against the
    ``floor`` (noise and model error) left by the better model, so the gain reaches ``g`` only
    where ``S(x) ≥ (1/(1 − g)² − 1) floor``. The band's ends are interpolated in ``√S``
    (linear in a small departure) between the grid nodes; a side with no resolvable node
    ends at the prior range.
    """
    g = min(gain_pct, 99.0) / 100.0
    need = np.sqrt((1.0 / (1.0 - g) ** 2 - 1.0) * max(floor_ms, 0.0))
    root = np.sqrt(np.maximum(signature_ms, 0.0))
    k0 = int(np.argmin(np.abs(grid - start)))

    def end(step: int) -> float:
        k = k0
        while 0 <= k + step < grid.size:
            if root[k + step] >= need:
                span = root[k + step] - root[k]
                w = (need - root[k]) / span if span > 0.0 else 1.0
                return float(grid[k] + np.clip(w, 0.0, 1.0) * (grid[k + step] - grid[k]))
            k += step
        return float(grid[k])

    return end(-1), end(1)


def _fit_joint(problem: _Problem, base: Mapping[str, float], causes: Sequence[Cause]):
    """Bounded Powell refit of several causes together, started from ``base``."""
    groups, touched = _groups_of(causes), _touched(causes)
    lows = np.array([c.low for c in causes])
    spans = np.array([c.high - c.low for c in causes])

    def f(u: Array) -> float:
        values = lows + np.clip(u, 0.0, 1.0) * spans
        eff = {**base, **{c.name: float(v) for c, v in zip(causes, values, strict=True)}}
        return problem.objective(_only(problem.predictions(eff, groups), touched))

    u0 = np.clip((np.array([base[c.name] for c in causes]) - lows) / spans, 0.0, 1.0)
    res = minimize(
        f,
        u0,
        method='Powell',
        bounds=[(0.0, 1.0)] * len(causes),
        options={'xtol': 1e-4, 'ftol': 1e-7},
    )
    values = lows + np.clip(res.x if res.fun <= f(u0) else u0, 0.0, 1.0) * spans
    return {**base, **{c.name: float(v) for c, v in zip(causes, values, strict=True)}}


def _moved(before: Mapping[str, float], after: Mapping[str, float]) -> set[str]:
    """Channel groups whose predictions can differ between two sets of effects.

    Those of the causes whose values differ (an effect of no catalogue cause: every group).
    The thermal chain's start SOC (:attr:`Context.committed`) follows the battery causes.
    """
    groups: set[str] = set()
    for name in set(before) | set(after):
        if before.get(name) != after.get(name):
            known = [c for c in CATALOGUE if c.name == name]
            groups |= set(known[0].groups) if known else set(GROUPS)
    return groups


def _rmse(preds: Mapping[str, Prediction], problem: _Problem, channel: str) -> float:
    s = problem.sse({channel: preds[channel]}, problem.held).get(channel)
    return float(np.sqrt(s[0] / s[1])) if s else float('nan')


def _contradicted(channels: Mapping[str, tuple[float, float]]) -> bool:
    """Whether a touched channel's held-out RMSE gets worse by more than a tenth.

    A real cause moves every channel it touches towards the log; one that buys its gain
    channel by making another channel it touches worse is contradicted by the log.
    """
    return any(a > (1.0 + _CONTRADICTION) * b for b, a in channels.values() if b > 0.0)


def _score(
    problem: _Problem,
    base: Mapping[str, float],
    trial: Mapping[str, float],
    cause: Cause,
    *,
    min_gain_pct: float,
    bic_margin: float,
    parameters: Mapping[str, float],
    fit: _Fit | None = None,
    resolve_gain_pct: float = 50.0,
    others: Sequence[Cause] = (),
) -> CandidateFit:
    """Held-out evidence for ``trial`` over ``base``: gain-channel RMSE gain and ΔBIC.

    Scored on the channels ``cause`` (and the ``others`` refitted with it) touch.
    """
    groups, touched = _groups_of([cause, *others]), _touched([cause, *others])
    before = _only(problem.predictions(base, groups), touched)
    after = _only(problem.predictions(trial, groups), touched)
    sse_b = problem.sse(before, problem.held)
    sse_a = problem.sse(after, problem.held)
    keys = sorted(k for k in set(sse_b) & set(sse_a) if sse_b[k][0] > 0.0)
    n_k = {k: sse_a[k][1] / correlation_length(after[k].residual[problem.held]) for k in keys}
    n_eff = sum(n_k.values())
    if n_eff < 2:
        delta = 0.0
    else:  # each channel its own noise variance: the log-likelihoods add
        delta = sum(n_k[k] * float(np.log(max(sse_a[k][0], 1e-300) / sse_b[k][0])) for k in keys)
        delta += float(np.log(n_eff))
    rb, ra = _rmse(before, problem, cause.channel), _rmse(after, problem, cause.channel)
    gain = 100.0 * (1.0 - ra / rb) if rb > 0 and np.isfinite(ra) else 0.0
    band = None
    if fit is not None and np.isfinite(ra):
        floor = min(ra, rb) ** 2  # what the better of the two models leaves
        start = float(base[cause.name])
        band = unresolved_band(fit.grid, fit.signature_ms, start, floor, resolve_gain_pct)
    channels = {k: (_rmse(before, problem, k), _rmse(after, problem, k)) for k in keys}
    return CandidateFit(
        cause=cause.name,
        kind=cause.kind,
        channels=channels,
        parameters={k: _round(v) for k, v in parameters.items()},
        channel=cause.channel,
        rmse_before=_round(rb),
        rmse_after=_round(ra),
        gain_pct=round(gain, 2),
        delta_bic=float(delta),
        significant=bool(
            gain >= min_gain_pct
            and delta < -bic_margin
            and abs(trial[cause.name] - base[cause.name]) >= cause.resolution
            and not _contradicted(channels)
        ),
        unresolved=band,
    )


def _pair(
    problem: _Problem,
    current: Mapping[str, float],
    chosen: Sequence[Cause],
    pool: Sequence[Cause],
    ratios: Mapping[str, float],
    opts: _ScoreOptions,
) -> tuple[dict[str, float], list[tuple[Cause, CandidateFit]]] | None:
    """Two causes that explain the held-out part only together, when no single one does.

    Effects on one channel can mask each other part of the time (a drag increase and a
    wind that blows from behind on the held-out laps); each alone then fits the fit part
    and fails the held-out one. The :data:`_PAIR_POOL` causes that improve the fit part
    most (of those sharing a channel group with another one that improves it) are refitted
    in pairs sharing a channel group; a pair is taken when each member is significant on
    top of the other (its score: the sum of both).
    """
    ranked = sorted(
        (c for c in pool if ratios.get(c.name, 1.0) < 0.95), key=lambda c: ratios[c.name]
    )
    pairable = [c for c in ranked if any(set(c.groups) & set(o.groups) for o in ranked if o != c)]
    best = None
    for a, b in itertools.combinations(pairable[:_PAIR_POOL], 2):
        if not set(a.groups) & set(b.groups):
            continue  # independent channels: the single-cause rounds would have found them
        trial = _fit_joint(problem, current, [*chosen, a, b])
        fits = [
            (c, _score(
                problem, {**trial, c.name: current[c.name]}, trial, c,
                parameters={c.name: trial[c.name]}, **opts,
            ))
            for c in (a, b)
        ]  # fmt: skip
        if all(f.significant for _, f in fits):
            score = sum(f.score for _, f in fits)
            if best is None or score > best[0]:
                best = (score, trial, fits)
    return None if best is None else (best[1], best[2])


def _round(x: float) -> float:
    return float(f'{x:.5g}') if np.isfinite(x) else float('nan')


def _prune(
    problem: _Problem,
    current: dict[str, float],
    chosen: list[Cause],
    nominal: Mapping[str, float],
    opts: _ScoreOptions,
) -> tuple[dict[str, float], list[Cause], list[dict[str, Any]]]:
    """Drop every joined cause the held-out part does not need once the others are in.

    Each cause in turn is removed, the others refitted jointly without it, and it is
    scored on top of them: a cause that is no longer significant there (it only repaired a
    side effect of another: a temperature the first cause moved, say) is dropped, the
    weakest first, and the rest refitted.
    """
    dropped: list[dict[str, Any]] = []
    while chosen:  # a lone survivor of a pair too: it was not significant alone
        weakest = None
        for c in chosen:  # only causes sharing a channel with c can take over from it
            rest = [o for o in chosen if o is not c and set(o.touches) & set(c.touches)]
            without = {**current, c.name: nominal[c.name]}
            if rest:
                without = _fit_joint(problem, without, rest)
            fit = _score(
                problem, without, current, c, parameters={c.name: current[c.name]}, others=rest,
                **opts,
            )  # fmt: skip
            if not fit.significant and (weakest is None or fit.score < weakest[0]):
                weakest = (fit.score, c, without, fit)
        if weakest is None:
            break
        _, c, without, fit = weakest
        dropped.append(
            {
                'cause': c.name,
                'parameters': fit.parameters,
                'gain_pct_on_top_of_the_others': fit.gain_pct,
                'reason': 'not significant once the other selected causes are refitted '
                'without it (it only repaired a side effect of theirs)',
            }
        )
        chosen = [o for o in chosen if o is not c]
        current = without
        if chosen:
            current = _fit_joint(problem, current, chosen)
    return current, chosen, dropped


def diagnose(
    vehicle: Vehicle,
    log: DiagLog,
    *,
    track: Track | None = None,
    options: DiagnoseOptions | None = None,
) -> Diagnosis:
    """Baseline residuals, candidate fits and greedy held-out selection (see module doc).

    Parameters
    ----------
    vehicle
        Nominal vehicle.
    log
        Measured log on a grid (:func:`motorace.diagnosis.log.load_log`).
    track
        The course ridden: its gradient, the reference elevation profile and the start
        direction of the wind (without it: flat, wind from the first GPS course).
    options
        :class:`DiagnoseOptions` (default: its defaults).
    """
    o = options or DiagnoseOptions()
    o.check()
    groups = available_groups(log)
    if not groups:
        raise DataError(f'{log.source}: the log has none of the signals of any channel')
    fit = fit_mask(log.t_s, o.fit_fraction, o.split, o.block_s)
    ctx = Context(vehicle, log, track, fit=fit)
    problem = _Problem(ctx, fit)
    effects = nominal_effects(vehicle)
    nominal = problem.predictions(effects, groups)
    problem.set_reference(nominal)
    lap_m = ctx.lap_position  # None without a track
    lap_length_m = 0.0 if track is None or lap_m is None else float(track.length_m)
    baseline = {
        k: channel_stats(p, log.t_s, lap_m=lap_m, lap_length_m=lap_length_m)
        for k, p in nominal.items()
    }
    pool = usable_causes(
        log, CATALOGUE if o.causes is None else o.causes, has_track=track is not None
    )
    opts: _ScoreOptions = {
        'min_gain_pct': o.min_gain_pct,
        'bic_margin': o.bic_margin,
        'resolve_gain_pct': o.resolve_gain_pct,
    }
    ratios: dict[str, float] = {}
    done: dict[str, tuple[Mapping[str, float], CandidateFit]] = {}  # last fit of each cause

    def round_of(base: Mapping[str, float], pool: Sequence[Cause]) -> list[CandidateFit]:
        fits = []
        for cause in pool:
            if cause.name in done and not set(cause.groups) & _moved(done[cause.name][0], base):
                fits.append(done[cause.name][1])  # its channels' predictions are unchanged
                continue
            fit = _fit_one(problem, base, cause)
            ratios[cause.name] = fit.objective_ratio
            trial = {**base, cause.name: fit.value}
            fits.append(
                _score(
                    problem, base, trial, cause, parameters={cause.name: fit.value}, fit=fit,
                    **opts,
                )
            )  # fmt: skip
            done[cause.name] = (base, fits[-1])
        return sorted(fits, key=lambda c: (c.significant, c.score), reverse=True)

    candidates = round_of(effects, pool)
    chosen: list[Cause] = []
    dropped: list[dict[str, Any]] = []
    current = dict(effects)
    fits = candidates
    while len(chosen) < o.max_causes:
        if fits and fits[0].significant:
            best = next(c for c in pool if c.name == fits[0].cause)
            trial = _fit_joint(problem, {**current, **fits[0].parameters}, [*chosen, best])
            added = [best]
        else:
            rescue = None
            if len(chosen) + 2 <= o.max_causes:
                rescue = _pair(problem, current, chosen, pool, ratios, opts)
            if rescue is None:
                break
            trial, pair = rescue
            added = [c for c, _ in pair]
        ctx.committed = trial  # the thermal chain's start SOC follows the accepted model
        current, chosen, out = _prune(problem, trial, [*chosen, *added], effects, opts)
        ctx.committed = current
        dropped += out
        pool = [c for c in pool if c not in chosen and c.name not in {d['cause'] for d in out}]
        fits = round_of(current, pool)
    check = _rider_check(problem, current, chosen) if o.rider_check else None
    if check is not None and check.verdict == 'rider':
        dropped.append({'cause': 'tyre_grip', 'parameters': {'tyre_grip': current['tyre_grip']},
                        'reason': check.reason()})  # fmt: skip
        chosen = [c for c in chosen if c.name != 'tyre_grip']
        current = {**current, 'tyre_grip': effects['tyre_grip']}
        current = _fit_joint(problem, current, chosen) if chosen else current
    selected = _selected(problem, current, chosen, effects, opts)
    after = problem.predictions(current, groups)
    held = {
        k: channel_stats(
            Prediction(measured=np.where(problem.held, p.measured, np.nan), predicted=p.predicted),
            log.t_s,
        )
        for k, p in after.items()
    }
    unexplained: list[dict[str, Any]] = []
    if o.explain:
        from motorace.diagnosis.unexplained import Explainer

        def fit_on(base: Mapping[str, float], cause: Cause, channel: str) -> float:
            return _fit_one(problem, base, cause, channel).value

        def score_of(
            base: Mapping[str, float], trial: Mapping[str, float], cause: Cause
        ) -> CandidateFit:
            parameters = {cause.name: trial[cause.name]}
            return _score(problem, base, trial, cause, parameters=parameters, **opts)

        causes_all = usable_causes(log, has_track=track is not None)
        explainer = Explainer(problem, causes_all, opts, fit=fit_on, score=score_of)
        unexplained = explainer.report(current, after, fits)
    return Diagnosis(
        baseline=baseline,
        candidates=candidates,
        selected=selected,
        effects=current,
        heldout_after={k: {'rmse': v['rmse'], 'bias': v['bias']} for k, v in held.items()},
        split_s=float(log.t_s[np.argmax(~problem.fit)]) if o.split == 'time' else 0.0,
        track=track,
        dropped=dropped,
        unexplained=unexplained,
        rider_check=check,
    )


def _rider_check(
    problem: _Problem, current: Mapping[str, float], chosen: Sequence[Cause]
) -> GripCheck | None:
    """Rider or grip for a selected ``tyre_grip`` (None: not selected, or no speeds to test)."""
    ctx = problem.ctx
    if not any(c.name == 'tyre_grip' for c in chosen) or ctx.track_index is None:
        return None
    if not ctx.log.has('gps_speed_mps'):
        return None
    try:
        return rider_or_grip(ctx, problem.fit, float(current['tyre_grip']))
    except DataError:  # too few moving samples on one side of the split
        return None


def _selected(
    problem: _Problem,
    current: Mapping[str, float],
    chosen: Sequence[Cause],
    nominal: Mapping[str, float],
    opts: _ScoreOptions,
) -> list[CandidateFit]:
    """Each selected cause scored on top of the others (its value in the final model)."""
    out = []
    for c in chosen:
        base = {**current, c.name: nominal[c.name]}
        fit = _score(problem, base, current, c, parameters={c.name: current[c.name]}, **opts)
        out.append(fit)
    return out
