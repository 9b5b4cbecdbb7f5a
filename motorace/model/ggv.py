"""Quasi-steady GGV performance envelope of a motorcycle (thesis ch. 4.2, 4.32–4.36).

For a speed V and lateral acceleration a_y the bike leans by tan φ = a_y/g (4.26) and each
tyre carries Fy = Fz tan φ; the friction ellipse (4.3) of each tyre then leaves a
longitudinal capacity ``μx(Fz) Fz √(1 − (tan φ/μy(Fz, φ))²)`` whose load Fz itself depends
on the longitudinal force through the load transfer (4.27), so each limit is the root of a
monotone scalar equation, solved with the load-sensitive μ directly (the thesis iterates μ).

Convention for the lap simulator: ``ax_max``/``ax_min`` are **tyre-force limits**: the
largest/smallest sum of the tyre longitudinal forces divided by the mass, X/m, with the
aerodynamic drag, downforce and its pitch moment included in the load balance but **not
subtracted**. The bike's acceleration is ``(min(F_motor, m·ax_max) − drag − F_rr)/m_eq`` in
traction and ``(m·ax_min − drag − F_rr)/m`` at the braking limit. The motor (powertrain
limit) is not part of this module. Rear drive uses the rear tyre only (α = 0, 4.13); two-wheel
drive and braking use the optimal split with both tyres saturated (4.34).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorace.config import as_dict
from motorace.errors import ConfigError, ModelError
from motorace.model.chassis import aero_forces, normal_loads, stoppie_force, wheelie_force
from motorace.model.tyre import Tyre, checked_array, solve_increasing, tyres_of
from motorace.model.vehicle import Vehicle

__all__ = [
    'GGV',
    'LIMITS',
    'LimitPoint',
    'ay_limit',
    'build_ggv',
    'cache_key',
    'rear_slip',
    'solve_limit',
]

Array = NDArray[np.float64]
LIMITS = ('front_friction', 'rear_friction', 'front_rear_friction', 'wheelie', 'stoppie')
_FRONT, _REAR, _BOTH, _WHEELIE, _STOPPIE = range(len(LIMITS))
_DEFAULT_SPEEDS = tuple(float(v) for v in range(91))
_N_THETA = 41


@dataclass(frozen=True, kw_only=True, eq=False)
class LimitPoint:
    """Solved limit points (arrays of one shape); forces in N, SAE, Fz ground-normal."""

    speed_mps: Array
    ay_mps2: Array
    ax_mps2: Array  # tyre-force acceleration X/m (see module docstring)
    roll_rad: Array
    drag_n: Array
    fx_front_n: Array
    fx_rear_n: Array
    fy_front_n: Array
    fy_rear_n: Array
    fz_front_n: Array
    fz_rear_n: Array
    kappa_front: Array
    kappa_rear: Array
    alpha_front_rad: Array
    alpha_rear_rad: Array
    limit: NDArray[np.int8]

    @property
    def labels(self) -> NDArray[np.str_]:
        """Binding constraint of each point, one of :data:`LIMITS`."""
        return np.asarray(LIMITS)[self.limit]

    def net_ax_mps2(self, mass_kg: float) -> Array:
        """The bike's acceleration (X − drag)/m at the point (rolling resistance excluded)."""
        return (self.fx_front_n + self.fx_rear_n - self.drag_n) / mass_kg


def _capacity(tyre: Tyre, fz: Array, tan_phi: Array, phi: Array) -> Array:
    """Longitudinal force the friction ellipse (4.3) leaves at lateral use tan φ."""
    mu_y = tyre.mu_y(fz, phi)
    spare = np.sqrt(np.maximum(1.0 - (tan_phi / mu_y) ** 2, 0.0))
    return np.where(fz > 0.0, tyre.mu_x(fz) * fz * spare, 0.0)


def _checked_speed_ay(v_mps: ArrayLike, ay_mps2: ArrayLike) -> tuple[Array, Array]:
    v = checked_array('speed', v_mps, ge=0.0)
    ay = checked_array('lateral acceleration', ay_mps2)
    v, ay = np.broadcast_arrays(v, ay)
    return v, ay


def ay_limit(vehicle: Vehicle, v_mps: ArrayLike) -> tuple[Array, NDArray[np.int8]]:
    """Pure-lateral limit a_y,max (m/s², zero tyre longitudinal force) and its binding tyre.

    Solves ``tan φ = min_i μy_i(Fz_i(φ), γ = φ)`` for φ (load sensitivity and downforce
    included); then ``a_y,max = g tan φ``.
    """
    v = checked_array('speed', v_mps, ge=0.0)
    front, rear = tyres_of(vehicle.tyres)

    def mu_y(phi: Array) -> tuple[Array, Array]:
        fz_f, fz_r = normal_loads(vehicle, v, phi, 0.0)
        return front.mu_y(fz_f, phi), rear.mu_y(fz_r, phi)

    phi = solve_increasing(lambda p: np.tan(p) - np.minimum(*mu_y(p)), 0.0, 1.5)
    mu_f, mu_r = mu_y(phi)
    label = np.where(mu_f <= mu_r, _FRONT, _REAR).astype(np.int8)
    return vehicle.chassis.gravity_mps2 * np.tan(phi), label


def solve_limit(
    vehicle: Vehicle, v_mps: ArrayLike, ay_mps2: ArrayLike, *, braking: bool = False
) -> LimitPoint:
    """Exact traction (or braking) limit at (V, a_y), vectorised (4.32–4.36).

    Finds the largest tyre force X ≥ 0 (braking: the most negative X) that the friction
    ellipses of the driven (braking: both) tyres can transmit, capped by the wheelie
    (F_fz = 0) or stoppie (F_rz = 0) force. |a_y| beyond a_y,max gives X = 0.
    """
    v, ay = _checked_speed_ay(v_mps, ay_mps2)
    c = vehicle.chassis
    g, m = c.gravity_mps2, c.mass_kg
    front, rear = tyres_of(vehicle.tyres)
    side = np.where(ay < 0.0, -1.0, 1.0)
    tan_phi = np.abs(ay) / g
    phi = np.arctan(tan_phi)
    sign = -1.0 if braking else 1.0
    use_front = braking or vehicle.driveline.layout == 'two_wheel'
    flying = np.sum(normal_loads(vehicle, v, phi, 0.0), axis=0) <= 0.0
    if np.any(flying):
        speed = float(v[flying].min())
        raise ModelError(f'{vehicle.name}: aerodynamic lift exceeds the weight at {speed} m/s')
    geometric = stoppie_force(vehicle, v, phi) if braking else wheelie_force(vehicle, v, phi)
    y_geo = np.maximum(sign * geometric, 0.0)

    def capacities(y: Array) -> tuple[Array, Array]:
        fz_f, fz_r = normal_loads(vehicle, v, phi, sign * y)
        cap_f = _capacity(front, fz_f, tan_phi, phi) if use_front else np.zeros_like(y)
        return cap_f, _capacity(rear, fz_r, tan_phi, phi)

    def excess(y: Array) -> Array:
        cap_f, cap_r = capacities(y)
        return y - cap_f - cap_r

    lifted = (excess(y_geo) <= 0.0) | (y_geo <= 0.0)
    y = np.where(lifted, y_geo, solve_increasing(excess, 0.0, y_geo))
    cap_f, cap_r = capacities(y)
    if braking:
        fx_f = np.where(lifted, -y, -cap_f)
        fx_r = np.where(lifted, 0.0, -cap_r)
        friction = _BOTH
    else:
        fx_f = np.where(lifted, 0.0, cap_f)
        fx_r = np.where(lifted, y, cap_r)
        friction = _BOTH if use_front else _REAR
    x = fx_f + fx_r
    fz_f, fz_r = normal_loads(vehicle, v, phi, x)
    if braking:
        fz_r = np.where(lifted, 0.0, fz_r)
    else:
        fz_f = np.where(lifted, 0.0, fz_f)
    fy_f, fy_r = side * fz_f * tan_phi, side * fz_r * tan_phi
    kappa_f, alpha_f = _slips(front, fx_f, fy_f, fz_f, side * phi)
    kappa_r, alpha_r = _slips(rear, fx_r, fy_r, fz_r, side * phi)
    return LimitPoint(
        speed_mps=v,
        ay_mps2=ay,
        ax_mps2=x / m,
        roll_rad=side * phi,
        drag_n=aero_forces(vehicle.aero, v).drag_n,
        fx_front_n=fx_f,
        fx_rear_n=fx_r,
        fy_front_n=fy_f,
        fy_rear_n=fy_r,
        fz_front_n=fz_f,
        fz_rear_n=fz_r,
        kappa_front=kappa_f,
        kappa_rear=kappa_r,
        alpha_front_rad=alpha_f,
        alpha_rear_rad=alpha_r,
        limit=np.where(lifted, _STOPPIE if braking else _WHEELIE, friction).astype(np.int8),
    )


def _slips(tyre: Tyre, fx: Array, fy: Array, fz: Array, gamma: Array) -> tuple[Array, Array]:
    """(κ, α) of a tyre at its forces (approximate, on the pure-slip curves 4.1–4.2).

    κ is read on the longitudinal curve shrunk by the lateral use of the ellipse (4.3), so
    a tyre on its ellipse sits at the longitudinal peak slip (thesis fig. 4.3); α is read on
    the unshrunk lateral curve at camber γ = φ (the ellipse gives no unique α).
    """
    loaded = np.maximum(fz, 1e-6)
    use_y = np.clip(np.abs(fy) / (tyre.mu_y(loaded, gamma) * loaded), 0.0, 1.0)
    shrink_x = np.maximum(np.sqrt(1.0 - use_y**2), 1e-9)
    kappa = tyre.kappa_for_force(fx / shrink_x, fz)
    side = np.where(gamma < 0.0, -1.0, 1.0)
    alpha = side * tyre.alpha_for_force(np.abs(fy), np.abs(gamma), fz)
    return kappa, alpha


def rear_slip(
    vehicle: Vehicle,
    v_mps: ArrayLike,
    ay_mps2: ArrayLike,
    roll_rad: ArrayLike,
    fx_rear_n: ArrayLike,
) -> Array:
    """Rear longitudinal slip ratio κ that carries ``fx_rear_n`` in steady lean (MF, 4.1–4.2).

    The front rolls free, so ``fx_rear_n`` is the tyres' whole longitudinal force (load
    transfer, 4.27); the lateral force of the steady turn is ``Fz a_y / g``, which at camber
    φ (the lean ``roll_rad``) sets the side slip α (4.2); κ is the MF combined-slip inverse
    at that α (:meth:`~motorace.model.tyre.Tyre.kappa_for_combined_force`), clipped at the
    peak slip where the force is beyond the tyre. Zero where the wheel has lifted.
    """
    _, rear = tyres_of(vehicle.tyres)
    phi = np.abs(np.asarray(roll_rad, dtype=float))
    fx = np.asarray(fx_rear_n, dtype=float)
    _, fz_r = normal_loads(vehicle, v_mps, phi, fx)
    fz_r = np.maximum(fz_r, 0.0)
    fy_r = fz_r * np.abs(np.asarray(ay_mps2, dtype=float)) / vehicle.chassis.gravity_mps2
    alpha = rear.alpha_for_force(fy_r, phi, fz_r)
    kappa = rear.kappa_for_combined_force(fx, alpha, fz_r)
    return np.where(fz_r > 0.0, kappa, 0.0)


@dataclass(frozen=True, kw_only=True, eq=False)
class GGV:
    """Tabulated envelope of one vehicle, interpolated fast in (V, a_y).

    Tables are on ``speeds_mps`` × θ, with a_y = a_y,max(V) sin θ for θ uniform on
    [0, π/2] (nodes dense near the lateral limit, where the envelope is steep). Negative
    a_y is the mirror image; |a_y| above a_y,max gives zero longitudinal capacity.
    """

    vehicle: Vehicle
    speeds_mps: Array
    ay_max_mps2: Array
    ay_max_limit: NDArray[np.int8]  # binding tyre of a_y,max (index into LIMITS)
    traction: LimitPoint
    braking: LimitPoint

    def _check_speed(self, v_mps: ArrayLike) -> Array:
        v = checked_array('speed', v_mps, ge=0.0)
        top = self.speeds_mps[-1]
        if np.any(v > top):
            raise ModelError(f'speed {float(v.max())!r} m/s is beyond the GGV range (≤ {top})')
        return v

    def ay_max(self, v_mps: ArrayLike) -> Array:
        """Pure-lateral limit a_y,max(V), m/s² (positive)."""
        return np.interp(self._check_speed(v_mps), self.speeds_mps, self.ay_max_mps2)

    def _locate(self, v_mps: ArrayLike, ay_mps2: ArrayLike) -> tuple[Array, ...]:
        """(flat index of the lower-left node, speed weight, θ weight) of each query."""
        v, ay = np.broadcast_arrays(self._check_speed(v_mps), checked_array('a_y', ay_mps2))
        speeds = self.speeds_mps
        steps = np.diff(speeds)
        if np.allclose(steps, steps[0]):
            i = np.minimum(((v - speeds[0]) / steps[0]).astype(np.intp), len(speeds) - 2)
        else:
            i = np.clip(np.searchsorted(speeds, v, side='right') - 1, 0, len(speeds) - 2)
        i = np.maximum(i, 0)
        wv = (v - speeds[i]) / steps[i]
        ay_max = self.ay_max_mps2[i] * (1.0 - wv) + self.ay_max_mps2[i + 1] * wv
        theta = np.arcsin(np.minimum(np.abs(ay) / ay_max, 1.0)) * ((_N_THETA - 1) / (np.pi / 2))
        j = np.minimum(theta.astype(np.intp), _N_THETA - 2)
        return i * _N_THETA + j, wv, theta - j

    def _interp(self, table: Array, v_mps: ArrayLike, ay_mps2: ArrayLike) -> Array:
        k, wv, wt = self._locate(v_mps, ay_mps2)
        flat = table.ravel()
        low = flat[k] + (flat[k + 1] - flat[k]) * wt
        k = k + _N_THETA
        high = flat[k] + (flat[k + 1] - flat[k]) * wt
        return low + (high - low) * wv

    def _label(self, codes: NDArray[np.int8], v_mps: ArrayLike, ay_mps2: ArrayLike) -> Array:
        k, wv, wt = self._locate(v_mps, ay_mps2)
        nearest = k + _N_THETA * np.rint(wv).astype(np.intp) + np.rint(wt).astype(np.intp)
        return np.asarray(LIMITS)[codes.ravel()[nearest]]

    def ax_max(self, v_mps: ArrayLike, ay_mps2: ArrayLike) -> Array:
        """Traction limit X/m the tyres/wheelie allow (≥ 0, drag not subtracted), m/s²."""
        return self._interp(self.traction.ax_mps2, v_mps, ay_mps2)

    def ax_min(self, v_mps: ArrayLike, ay_mps2: ArrayLike) -> Array:
        """Braking limit X/m the tyres/stoppie allow (≤ 0, drag not included), m/s²."""
        return self._interp(self.braking.ax_mps2, v_mps, ay_mps2)

    def fx_rear_max(self, v_mps: ArrayLike, ay_mps2: ArrayLike) -> Array:
        """Rear-tyre longitudinal force at the traction limit, N."""
        return self._interp(self.traction.fx_rear_n, v_mps, ay_mps2)

    def limit_max(self, v_mps: ArrayLike, ay_mps2: ArrayLike) -> Array:
        """Binding constraint of the traction limit (nearest table node)."""
        return self._label(self.traction.limit, v_mps, ay_mps2)

    def limit_min(self, v_mps: ArrayLike, ay_mps2: ArrayLike) -> Array:
        """Binding constraint of the braking limit (nearest table node)."""
        return self._label(self.braking.limit, v_mps, ay_mps2)

    def roll_rad(self, ay_mps2: ArrayLike) -> Array:
        """Roll angle φ = atan(a_y/g) (4.26), rad (positive leaning right)."""
        ay = checked_array('a_y', ay_mps2)
        return np.arctan(ay / self.vehicle.chassis.gravity_mps2)

    def limit_point(
        self, v_mps: ArrayLike, ay_mps2: ArrayLike, braking: bool = False
    ) -> LimitPoint:
        """Exactly solved limit point(s) with tyre forces, slips and roll (not interpolated)."""
        self._check_speed(v_mps)
        return solve_limit(self.vehicle, v_mps, ay_mps2, braking=braking)


def build_ggv(
    vehicle: Vehicle,
    speeds_mps: Sequence[float] | ArrayLike | None = None,
    *,
    cache_dir: str | Path | None = None,
) -> GGV:
    """The GGV of ``vehicle`` on ``speeds_mps`` (default 0–90 m/s in 1 m/s).

    Cached in memory per (vehicle, speeds); also on disk in ``cache_dir`` (default: the
    ``MOTORACE_CACHE_DIR`` environment variable; no disk cache when neither is set) as an
    ``.npz`` named by a hash of the vehicle, its tyre coefficient sets, the speeds and the
    source of the tyre/chassis/GGV modules, so any change rebuilds.
    """
    speeds = _DEFAULT_SPEEDS if speeds_mps is None else tuple(np.asarray(speeds_mps, float))
    folder = cache_dir if cache_dir is not None else os.environ.get('MOTORACE_CACHE_DIR')
    return _build(vehicle, speeds, str(folder) if folder else None)


def cache_key(vehicle: Vehicle, speeds: tuple[float, ...]) -> str:
    """Hash of everything a GGV table depends on (parameters, tyre sets, speeds, code)."""
    front, rear = tyres_of(vehicle.tyres)
    here = Path(__file__).parent
    code = b''.join((here / f).read_bytes() for f in ('tyre.py', 'chassis.py', 'ggv.py'))
    payload = json.dumps(
        {
            'vehicle': as_dict(vehicle),
            'tyres': [as_dict(front.coeffs), as_dict(rear.coeffs)],
            'speeds': speeds,
            'theta_nodes': _N_THETA,
            'code': hashlib.sha256(code).hexdigest(),
        },
        sort_keys=True,
    )
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


_POINT_FIELDS = tuple(f.name for f in dataclasses.fields(LimitPoint))


def _save(table: GGV, path: Path) -> None:
    arrays: dict[str, np.ndarray] = {'speeds_mps': table.speeds_mps, 'ay_max': table.ay_max_mps2}
    arrays['ay_limit'] = table.ay_max_limit
    for side in ('traction', 'braking'):
        point = getattr(table, side)
        arrays.update({f'{side}.{name}': getattr(point, name) for name in _POINT_FIELDS})
    tmp = path.with_suffix(f'.{os.getpid()}.tmp.npz')
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(tmp, allow_pickle=False, **arrays)  # numeric arrays only: no pickles
        os.replace(tmp, path)
    except OSError as exc:
        raise ConfigError(str(path.parent), '', f'cannot write the GGV cache: {exc}') from exc


def _load(vehicle: Vehicle, path: Path) -> GGV | None:
    """The cached table, or None when the file is missing or unreadable (then rebuilt)."""
    try:
        with np.load(path) as data:
            points = {
                side: LimitPoint(**{n: data[f'{side}.{n}'] for n in _POINT_FIELDS})
                for side in ('traction', 'braking')
            }
            return GGV(
                vehicle=vehicle,
                speeds_mps=data['speeds_mps'],
                ay_max_mps2=data['ay_max'],
                ay_max_limit=data['ay_limit'],
                **points,
            )
    except (OSError, KeyError, ValueError):
        return None


@functools.lru_cache(maxsize=16)
def _build(vehicle: Vehicle, speeds: tuple[float, ...], cache_dir: str | None) -> GGV:
    v = checked_array('speeds_mps', speeds, ge=0.0)
    if v.ndim != 1 or v.size < 2 or np.any(np.diff(v) <= 0.0):
        raise ModelError('speeds_mps must be at least two strictly increasing speeds')
    path = Path(cache_dir) / f'ggv-{cache_key(vehicle, speeds)}.npz' if cache_dir else None
    if path is not None and (cached := _load(vehicle, path)) is not None:
        return cached
    ay_max, ay_label = ay_limit(vehicle, v)
    theta = np.linspace(0.0, np.pi / 2, _N_THETA)
    vv = np.broadcast_to(v[:, None], (v.size, _N_THETA))
    ay = ay_max[:, None] * np.sin(theta)[None, :]
    table = GGV(
        vehicle=vehicle,
        speeds_mps=v,
        ay_max_mps2=ay_max,
        ay_max_limit=ay_label,
        traction=solve_limit(vehicle, vv, ay),
        braking=solve_limit(vehicle, vv, ay, braking=True),
    )
    if path is not None:
        _save(table, path)
    return table
