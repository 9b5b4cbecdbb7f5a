"""Motorcycle tyres (thesis ch. 4.1): Magic Formula forces, rolling radius and resistance.

The Magic Formula is the motorcycle form of de Vries & Pacejka (Pacejka 2002 §11.5) with
its own camber term, as fitted by Evangelou (2004) to the de Vries & Pacejka 1998 data
(``params/tyres/*.yaml``). Sign convention: a positive side slip ``alpha`` and a positive
camber ``gamma`` (leaning right, SAE) both give a positive (rightward) lateral force, i.e.
``alpha`` is Evangelou's β = −Vy/|Vx|; a positive ``kappa`` gives a driving force. All
functions are vectorised over numpy arrays and broadcast their arguments.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorace.config import load_params, param
from motorace.errors import ModelError

__all__ = [
    'Tyre',
    'TyreCoefficients',
    'TyreSetup',
    'checked_array',
    'load_tyre_coefficients',
    'solve_increasing',
    'tyres_of',
]

Array = NDArray[np.float64]
_ALPHA_CAP_RAD = 0.4  # the 1998 fits hold to about 23° of side slip


@dataclass(frozen=True, kw_only=True)
class TyreSetup:
    """Which coefficient sets the bike runs and the friction modifiers per axle."""

    front_set: str = param('front tyre coefficient set (name under params/tyres/ or path)')
    rear_set: str = param('rear tyre coefficient set (name under params/tyres/ or path)')
    lambda_mu_x_front: float = param('front longitudinal friction modifier', gt=0.0, le=2.0)
    lambda_mu_y_front: float = param('front lateral friction modifier', gt=0.0, le=2.0)
    lambda_mu_x_rear: float = param('rear longitudinal friction modifier', gt=0.0, le=2.0)
    lambda_mu_y_rear: float = param('rear lateral friction modifier', gt=0.0, le=2.0)
    front_rolling_radius_m: float = param('front unloaded rolling radius', gt=0.1, le=0.5)
    rear_rolling_radius_m: float = param('rear rolling radius', gt=0.1, le=0.5)


def _c(doc: str) -> float:
    return param(doc, ge=-100.0, le=100.0)


@dataclass(frozen=True, kw_only=True)
class TyreCoefficients:
    """One ``params/tyres/<name>.yaml`` set: MF-MC coefficients (dimensionless) and geometry."""

    name: str = param('short name of the coefficient set')
    description: str = param('tyre size and source of the coefficients')
    fz0_n: float = param('nominal load Fz0', gt=0.0, le=20000.0)
    crown_radius_m: float = param('crown (profile) radius Rc (4.4)', gt=0.0, le=0.3)
    radial_stiffness_npm: float = param('radial stiffness K (4.5)', gt=1e3, le=1e7)
    p_cx1: float = param('longitudinal shape Cx', gt=0.0, lt=2.0)
    p_dx1: float = param('longitudinal friction μx at Fz0', gt=0.0, le=5.0)
    p_dx2: float = _c('load dependence of μx')
    p_ex1: float = _c('longitudinal curvature Ex at Fz0')
    p_ex2: float = _c('load dependence of Ex')
    p_ex3: float = _c('second-order load dependence of Ex')
    p_ex4: float = _c('asymmetry of Ex (drive/brake)')
    p_kx1: float = param('longitudinal slip stiffness Kx/Fz at Fz0', gt=0.0, le=200.0)
    p_kx2: float = _c('load dependence of Kx/Fz')
    p_kx3: float = _c('exponential load dependence of Kx')
    p_cy1: float = param('lateral shape Cy', gt=0.0, lt=2.0)
    p_dy1: float = param('lateral friction μy at Fz0', gt=0.0, le=5.0)
    p_dy2: float = _c('load dependence of μy (exponential)')
    p_dy3: float = _c('camber dependence of μy')
    p_ey1: float = _c('lateral curvature Ey')
    p_ey2: float = _c('camber² dependence of Ey')
    p_ey3: float = _c('asymmetry of Ey')
    p_ey4: float = _c('camber asymmetry of Ey')
    p_ky1: float = param('cornering stiffness peak Kyα/Fz0', gt=0.0, le=200.0)
    p_ky2: float = param('cornering stiffness shape (multiplier on atan)', gt=0.0, le=10.0)
    p_ky3: float = param('cornering stiffness load scale (/Fz0)', gt=0.0, le=20.0)
    p_ky4: float = _c('camber dependence of the load scale')
    p_ky5: float = _c('camber dependence of Kyα')
    p_ky6: float = _c('camber stiffness Kyγ/Fz')
    p_ky7: float = _c('load dependence of Kyγ/Fz')
    p_cy2: float = param('camber shape Cγ', gt=0.0, lt=2.0)
    p_ey5: float = _c('camber curvature Eγ')
    r_bx1: float = _c('combined slip: Bxα')
    r_bx2: float = _c('combined slip: κ dependence of Bxα')
    r_cx1: float = _c('combined slip: Cxα')
    r_by1: float = _c('combined slip: Byκ')
    r_by2: float = _c('combined slip: α dependence of Byκ')
    r_by3: float = _c('combined slip: α shift of Byκ')
    r_cy1: float = _c('combined slip: Cyκ')
    q_sy1: float = param('rolling resistance coefficient (4.6)', ge=0.0, le=0.2)
    q_sy2: float = _c('rolling resistance: Fx/Fz0 term (4.6)')
    q_sy3: float = param('rolling resistance: |V/V0| term (4.6)', ge=0.0, le=0.2)
    q_sy4: float = param('rolling resistance: (V/V0)⁴ term (4.6)', ge=0.0, le=0.01)
    v0_mps: float = param('reference speed V0 of (4.6)', gt=0.0, le=100.0)


def checked_array(name: str, value: ArrayLike, *, ge: float | None = None) -> Array:
    """``value`` as a float array; ModelError naming ``name`` if NaN/inf or below ``ge``."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ModelError(f'{name} must be finite, got {arr[~np.isfinite(arr)].flat[0]!r}')
    if ge is not None and np.any(arr < ge):
        raise ModelError(f'{name} must be >= {ge}, got {float(arr.min())!r}')
    return arr


def solve_increasing(
    func: Callable[[Array], Array], lo: ArrayLike, hi: ArrayLike, iterations: int = 60
) -> Array:
    """Vectorised bisection for the root of an increasing ``func`` on ``[lo, hi]``.

    Where ``func`` does not change sign in the bracket the nearer end is returned.
    """
    lo, hi = np.broadcast_arrays(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    lo, hi = lo.copy(), hi.copy()
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        below = func(mid) < 0.0
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def _mf(b: Array, c: Array | float, e: Array, x: Array) -> Array:
    """Magic Formula argument C·atan(Bx − E(Bx − atan Bx)) (4.1, 4.2)."""
    bx = b * x
    return c * np.arctan(bx - e * (bx - np.arctan(bx)))


def _peak_argument(c: float | Array, e: Array, target_angle: Array) -> Array:
    """Solve C·atan(u − E(u − atan u)) = target for u ≥ 0 (E ≤ 1, so monotone in u)."""
    psi = np.tan(np.clip(target_angle / c, 0.0, np.pi / 2 - 1e-6))
    return solve_increasing(lambda u: u - e * (u - np.arctan(u)) - psi, 0.0, 1e3, 50)


@dataclass(frozen=True, kw_only=True)
class Tyre:
    """A coefficient set on one axle with its friction modifiers λμx, λμy and radius R0."""

    coeffs: TyreCoefficients
    lambda_mu_x: float
    lambda_mu_y: float
    radius_m: float

    def _dfz(self, fz: Array) -> Array:
        return (fz - self.coeffs.fz0_n) / self.coeffs.fz0_n

    def mu_x(self, fz_n: ArrayLike) -> Array:
        """Peak longitudinal friction λμx(pDx1 + pDx2·dfz) with load sensitivity."""
        dfz = self._dfz(np.asarray(fz_n, dtype=float))
        return self.lambda_mu_x * (self.coeffs.p_dx1 + self.coeffs.p_dx2 * dfz)

    def mu_y(self, fz_n: ArrayLike, gamma_rad: ArrayLike = 0.0) -> Array:
        """Peak lateral friction λμy·pDy1·exp(pDy2·dfz)/(1 + pDy3·γ²)."""
        c = self.coeffs
        dfz = self._dfz(np.asarray(fz_n, dtype=float))
        gamma = np.asarray(gamma_rad, dtype=float)
        return self.lambda_mu_y * c.p_dy1 * np.exp(c.p_dy2 * dfz) / (1.0 + c.p_dy3 * gamma**2)

    def _x_shape(self, kappa_sign: Array, fz: Array) -> tuple[Array, Array, Array]:
        """(Bx, Dx, Ex) of the longitudinal curve at load ``fz`` (> 0)."""
        c = self.coeffs
        dfz = self._dfz(fz)
        dx = self.mu_x(fz) * fz
        kx = fz * (c.p_kx1 + c.p_kx2 * dfz) * np.exp(c.p_kx3 * dfz)
        ex = (c.p_ex1 + c.p_ex2 * dfz + c.p_ex3 * dfz**2) * (1.0 - c.p_ex4 * kappa_sign)
        return kx / (c.p_cx1 * dx), dx, np.minimum(ex, 1.0)

    def _y_shape(self, alpha_sign: Array, gamma: Array, fz: Array) -> tuple[Array, ...]:
        """(By, Dy, Ey, camber argument) of the lateral curve (4.2) at load ``fz`` (> 0)."""
        c = self.coeffs
        dfz = self._dfz(fz)
        dy = self.mu_y(fz, gamma) * fz
        g2 = gamma**2
        load = np.arctan(fz / ((c.p_ky3 + c.p_ky4 * g2) * c.fz0_n))
        ky = c.p_ky1 * c.fz0_n * np.sin(c.p_ky2 * load) / (1.0 + c.p_ky5 * g2)
        ey = c.p_ey1 + c.p_ey2 * g2 + (c.p_ey3 + c.p_ey4 * gamma) * alpha_sign
        kyg = (c.p_ky6 + c.p_ky7 * dfz) * fz
        camber = _mf(kyg / (c.p_cy2 * dy), c.p_cy2, np.full_like(dy, c.p_ey5), gamma)
        return ky / (c.p_cy1 * dy), dy, np.minimum(ey, 1.0), camber

    @staticmethod
    def _loaded(fz_n: ArrayLike) -> tuple[Array, NDArray[np.bool_]]:
        fz = np.asarray(fz_n, dtype=float)
        return np.maximum(fz, 1e-6), fz > 0.0

    def fx0(self, kappa: ArrayLike, fz_n: ArrayLike) -> Array:
        """Pure longitudinal force (4.1), N; zero where the tyre is unloaded."""
        fz, loaded = self._loaded(fz_n)
        kappa = np.asarray(kappa, dtype=float)
        bx, dx, ex = self._x_shape(np.sign(kappa), fz)
        return np.where(loaded, dx * np.sin(_mf(bx, self.coeffs.p_cx1, ex, kappa)), 0.0)

    def fy0(self, alpha_rad: ArrayLike, gamma_rad: ArrayLike, fz_n: ArrayLike) -> Array:
        """Pure lateral force with camber (4.2), N; zero where the tyre is unloaded."""
        fz, loaded = self._loaded(fz_n)
        alpha = np.asarray(alpha_rad, dtype=float)
        gamma = np.asarray(gamma_rad, dtype=float)
        by, dy, ey, camber = self._y_shape(np.sign(alpha), gamma, fz)
        arg = _mf(by, self.coeffs.p_cy1, ey, alpha) + camber
        return np.where(loaded, dy * np.sin(arg), 0.0)

    def combined(
        self, kappa: ArrayLike, alpha_rad: ArrayLike, gamma_rad: ArrayLike, fz_n: ArrayLike
    ) -> tuple[Array, Array]:
        """(Fx, Fy) under combined slip with the MF weighting functions Gxα, Gyκ, N."""
        c = self.coeffs
        kappa = np.asarray(kappa, dtype=float)
        alpha = np.asarray(alpha_rad, dtype=float)
        b_xa = c.r_bx1 * np.cos(np.arctan(c.r_bx2 * kappa))
        g_xa = np.cos(c.r_cx1 * np.arctan(b_xa * alpha))
        b_yk = c.r_by1 * np.cos(np.arctan(c.r_by2 * (alpha - c.r_by3)))
        g_yk = np.cos(c.r_cy1 * np.arctan(b_yk * kappa))
        return g_xa * self.fx0(kappa, fz_n), g_yk * self.fy0(alpha, gamma_rad, fz_n)

    def kappa_peak(self, fz_n: ArrayLike, braking: bool = False) -> Array:
        """Longitudinal slip at the peak of (4.1) (positive; negated when ``braking``)."""
        fz, _ = self._loaded(fz_n)
        sign = -1.0 if braking else 1.0
        bx, _, ex = self._x_shape(np.full_like(fz, sign), fz)
        return sign * _peak_argument(self.coeffs.p_cx1, ex, np.full_like(fz, np.pi / 2)) / bx

    def alpha_peak(self, gamma_rad: ArrayLike, fz_n: ArrayLike) -> Array:
        """Side slip (≥ 0, capped at 0.4 rad) where (4.2) peaks at camber ``gamma``."""
        fz, _ = self._loaded(fz_n)
        gamma = np.broadcast_to(np.asarray(gamma_rad, dtype=float), fz.shape)
        by, _, ey, camber = self._y_shape(np.ones_like(fz), gamma, fz)
        reachable = np.pi / 2 - camber < self.coeffs.p_cy1 * (np.pi / 2 - 1e-3)
        u = _peak_argument(self.coeffs.p_cy1, ey, np.pi / 2 - camber)
        return np.where(reachable, np.minimum(u / by, _ALPHA_CAP_RAD), _ALPHA_CAP_RAD)

    def kappa_for_force(self, fx_n: ArrayLike, fz_n: ArrayLike) -> Array:
        """Slip on the stable branch of (4.1) giving ``fx_n`` (clipped to the peak)."""
        fx = np.asarray(fx_n, dtype=float)
        fz = np.asarray(fz_n, dtype=float)
        braking = fx < 0.0
        peak = np.where(braking, -self.kappa_peak(fz, True), self.kappa_peak(fz))
        target = np.abs(fx)
        signed = np.where(braking, -1.0, 1.0)
        kappa = solve_increasing(lambda k: signed * self.fx0(signed * k, fz) - target, 0.0, peak)
        return np.where(fz > 0.0, signed * kappa, 0.0)

    def kappa_for_combined_force(
        self, fx_n: ArrayLike, alpha_rad: ArrayLike, fz_n: ArrayLike
    ) -> Array:
        """Slip κ whose combined force ``Gxα(κ, α) Fx0(κ)`` is ``fx_n`` at side slip α.

        On ``[0, κ_peak]`` of the pure curve (4.1), where both factors rise with |κ|; a
        force beyond what the tyre gives there is clipped to that peak slip.
        """
        fx = np.asarray(fx_n, dtype=float)
        fz = np.asarray(fz_n, dtype=float)
        alpha = np.asarray(alpha_rad, dtype=float)
        braking = fx < 0.0
        peak = np.where(braking, -self.kappa_peak(fz, True), self.kappa_peak(fz))
        signed = np.where(braking, -1.0, 1.0)

        def excess(k: Array) -> Array:
            return signed * self.combined(signed * k, alpha, 0.0, fz)[0] - np.abs(fx)

        kappa = solve_increasing(excess, 0.0, peak)
        return np.where((fz > 0.0) & (fx != 0.0), signed * kappa, 0.0)

    def alpha_for_force(self, fy_n: ArrayLike, gamma_rad: ArrayLike, fz_n: ArrayLike) -> Array:
        """Side slip on the stable branch of (4.2) giving ``fy_n`` at camber ``gamma``."""
        fy = np.asarray(fy_n, dtype=float)
        fz = np.asarray(fz_n, dtype=float)
        gamma = np.asarray(gamma_rad, dtype=float)
        hi = self.alpha_peak(gamma, fz)
        alpha = solve_increasing(lambda a: self.fy0(a, gamma, fz) - fy, -_ALPHA_CAP_RAD, hi)
        return np.where(fz > 0.0, alpha, 0.0)

    def rolling_radius(self, roll_rad: ArrayLike, fz_n: ArrayLike) -> Array:
        """Effective rolling radius R0 − Rc(1 − cos φ) − Fz/(K cos φ) (4.4–4.5), m."""
        phi = checked_array('roll_rad', roll_rad)
        fz = checked_array('fz_n', fz_n, ge=0.0)
        cos_phi = np.cos(phi)
        c = self.coeffs
        return (
            self.radius_m
            - c.crown_radius_m * (1.0 - cos_phi)
            - fz / (c.radial_stiffness_npm * cos_phi)
        )

    def rolling_resistance(
        self, v_mps: ArrayLike, fz_n: ArrayLike, fx_n: ArrayLike = 0.0
    ) -> Array:
        """Rolling resistance force magnitude (4.6), N (opposes the motion).

        ``Fz (qsy1 + qsy2 Fx/Fz0 + qsy3 |V/V0| + qsy4 (V/V0)⁴)``.
        """
        v = checked_array('v_mps', v_mps, ge=0.0)
        fz = checked_array('fz_n', fz_n, ge=0.0)
        fx = checked_array('fx_n', fx_n)
        c = self.coeffs
        ratio = v / c.v0_mps
        return fz * (c.q_sy1 + c.q_sy2 * fx / c.fz0_n + c.q_sy3 * ratio + c.q_sy4 * ratio**4)


@functools.lru_cache(maxsize=32)
def load_tyre_coefficients(name_or_path: str | Path) -> TyreCoefficients:
    """Load a shipped coefficient set (``mf_180_55_17``) or a YAML path; cached."""
    return load_params(TyreCoefficients, 'tyres', name_or_path)


@functools.lru_cache(maxsize=32)
def tyres_of(setup: TyreSetup) -> tuple[Tyre, Tyre]:
    """(front, rear) tyres of a vehicle's tyre section, friction modifiers applied."""
    front = Tyre(
        coeffs=load_tyre_coefficients(setup.front_set),
        lambda_mu_x=setup.lambda_mu_x_front,
        lambda_mu_y=setup.lambda_mu_y_front,
        radius_m=setup.front_rolling_radius_m,
    )
    rear = Tyre(
        coeffs=load_tyre_coefficients(setup.rear_set),
        lambda_mu_x=setup.lambda_mu_x_rear,
        lambda_mu_y=setup.lambda_mu_y_rear,
        radius_m=setup.rear_rolling_radius_m,
    )
    return front, rear
