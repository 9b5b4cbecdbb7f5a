"""Sharp (1971) linear stability of a two-frame motorcycle: capsize, weave, wobble (ch. 3.4).

Two rigid frames (rear frame with rider, steered front frame) joined at the steering axis,
thin-disc wheels with gyroscopic spin, a linear steering damper and first-order lagged
tyre side forces ``(σ/u) Ẏ + Y = C1 α + C2 γ`` (Sharp 1971, Appendix 1). Constant speed u.

The linear equations are not typed in by hand: they are derived numerically from the
Lagrangian (3.3) of the exact nonlinear kinematics (yaw, roll, steer, with the pitch of the
rear frame solved from the front-wheel contact constraint, as in (3.6)–(3.13)), giving
``M q̈ + C(u) q̇ + K q = Jᵀ Y`` (3.4) for q = (y, ψ, φ, δ). The lateral position and heading
are then replaced by the lateral velocity v = ẏ − uψ and yaw rate r, giving Sharp's
8-state form (3.5) with z = (v, r, φ, δ, φ̇, δ̇, Y_f, Y_r). In the rigid-tyre limit
(C1 → ∞, σ → 0) the model becomes the Whipple bicycle of Meijaard et al. (2007).

Axes are SAE (x forward, y right, z down); origin at the rear contact point.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from functools import lru_cache
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from motorace.config import param
from motorace.errors import ModelError
from motorace.model.squat import SquatGeometry

__all__ = [
    'MODE_NAMES',
    'Body',
    'LinearModel',
    'ModeTable',
    'Sharp71Params',
    'StabilitySet',
    'TwoFrameModel',
    'Wheel',
    'crossing_speeds',
    'extremum_speed',
    'from_sharp71',
    'linearise',
    'mode_table',
    'state_matrices',
    'summary',
    'swap_front_end',
]

MODE_NAMES = ('capsize', 'weave', 'wobble')
_H_FD = 1e-4  # central-difference step on angles/lengths (error ~1e-8)
_H_CS = 1e-20  # complex-step size for velocities (exact to round-off)
_TRACK_STEP_MPS = 0.25  # finest speed step used to follow the modes


@dataclass(frozen=True, kw_only=True)
class Sharp71Params:
    """A machine in Sharp's (1971) notation, SI units (symbols in brackets).

    Lengths follow Sharp's Fig. 1: A is the ground point below the rear-frame mass centre
    G_r; B is the foot of the perpendicular from A onto the steering axis; G_f lies ``e``
    ahead of the steering axis (perpendicular to it) and ``f`` above B along it. The trail
    ``t`` is the front contact's distance from the steering axis, normal to it (the
    ground-plane trail is t sec ε): with this reading the model reproduces Sharp's
    published eigenvalues to about 1 % and Appendix B's l = 0.7537 m to 0.1 %.
    """

    m_f_kg: float = param('front frame mass incl. wheel [M_f]', gt=0.0, le=200.0)
    m_r_kg: float = param('rear frame mass incl. wheel and rider [M_r]', gt=0.0, le=1000.0)
    z_f_n: float = param('published static front tyre load, z down [Z_f] (cross-check)', lt=0.0)
    i_rx_kgm2: float = param('rear frame roll inertia about G_r [I_rx]', gt=0.0, le=200.0)
    i_rz_kgm2: float = param('rear frame yaw inertia about G_r [I_rz]', gt=0.0, le=200.0)
    c_rxz_kgm2: float = param('rear frame product of inertia ∫xz dm, z down [C_rxz]')
    i_fx_kgm2: float = param('front frame inertia ⟂ steer axis about G_f [I_fx]', gt=0.0)
    i_fz_kgm2: float = param('front frame inertia ∥ steer axis about G_f [I_fz]', gt=0.0)
    i_fy_kgm2: float = param('front wheel spin inertia [i_fy]', ge=0.0, le=10.0)
    i_ry_kgm2: float = param('rear wheel spin inertia [i_ry]', ge=0.0, le=10.0)
    engine_inertia_kgm2: float = param('engine/motor rotor spin inertia [i]', ge=0.0, le=10.0)
    engine_speed_ratio: float = param('engine speed / rear wheel speed [λ]', gt=0.0, le=50.0)
    a_m: float = param('A to steering axis, perpendicular [a]', gt=0.0, le=3.0)
    b_m: float = param('rear contact to A, horizontal [b]', gt=0.0, le=3.0)
    e_m: float = param('G_f ahead of the steering axis [e]', ge=-1.0, le=1.0)
    f_m: float = param('G_f above B along the steering axis [f]', ge=-1.0, le=1.0)
    h_m: float = param('height of G_r [h]', gt=0.0, le=2.0)
    r_f_m: float = param('front wheel radius [R_f]', gt=0.1, le=1.0)
    r_r_m: float = param('rear wheel radius [R_r]', gt=0.1, le=1.0)
    t_m: float = param('trail, normal to the steering axis [t]', ge=0.0, le=0.5)
    caster_rad: float = param('steering axis caster from vertical [ε]', ge=0.0, lt=1.2)
    c_f1_npr: float = param('front cornering stiffness [C_f1]', gt=0.0)
    c_f2_npr: float = param('front camber stiffness [C_f2]', ge=0.0)
    c_r1_npr: float = param('rear cornering stiffness [C_r1]', gt=0.0)
    c_r2_npr: float = param('rear camber stiffness [C_r2]', ge=0.0)
    k_nmsprad: float = param('steering damper [K]', ge=0.0, le=1000.0)
    sigma_f_m: float = param('front tyre relaxation length [σ]', gt=0.0, le=2.0)
    sigma_r_m: float = param('rear tyre relaxation length [σ]', gt=0.0, le=2.0)
    gravity_mps2: float = param('gravitational acceleration [g]', default=9.81, gt=9.7, lt=9.9)

    @property
    def rear_spin_inertia_kgm2(self) -> float:
        """Gyroscopic spin inertia on the rear axle, Sharp's ``i_ry + λ i``.

        A rotor turning λ times faster than the wheel (chain drive, same sense) carries
        λ times the wheel's angular velocity, so its angular momentum reflects with λ, not
        with the λ² of the kinetic-energy equivalent (4.39).
        """
        return self.i_ry_kgm2 + self.engine_speed_ratio * self.engine_inertia_kgm2

    @property
    def wheelbase_m(self) -> float:
        """Wheelbase b + l implied by a, b, t and ε: l = (a − t) sec ε."""
        return self.b_m + (self.a_m - self.t_m) / np.cos(self.caster_rad)


@dataclass(frozen=True, kw_only=True)
class StabilitySet:
    """One ``params/stability/<name>.yaml``: a Sharp-71 set and optional drive geometry."""

    name: str = param('short name (the vehicle name where there is one)')
    description: str = param('what machine this is and where the numbers come from')
    sharp71: Sharp71Params = param('Sharp (1971) model parameters')
    squat: SquatGeometry | None = param('chain-drive geometry for the squat ratio', default=None)


@dataclass(frozen=True, kw_only=True)
class Body:
    """A rigid body of one frame in the upright reference pose (origin: rear contact)."""

    mass_kg: float
    com_m: tuple[float, float, float]
    inertia_kgm2: tuple[tuple[float, ...], ...]  # 3×3 tensor about the mass centre
    front: bool


@dataclass(frozen=True, kw_only=True)
class Wheel:
    """A thin-disc wheel: centre, radius, spin inertia (gyroscopic) and its tyre."""

    centre_m: tuple[float, float, float]
    radius_m: float
    spin_inertia_kgm2: float
    cornering_npr: float
    camber_npr: float
    relaxation_m: float


@dataclass(frozen=True, kw_only=True)
class TwoFrameModel:
    """Generic two-frame machine: bodies, two wheels, steering axis, damper, gravity."""

    bodies: tuple[Body, ...]
    rear: Wheel
    front: Wheel
    axis_point_m: tuple[float, float, float]  # a point of the steering axis
    caster_rad: float  # axis direction (sin ε, 0, cos ε), positive steer turns right
    steer_damping_nmsprad: float
    gravity_mps2: float = 9.81


def _front_inertia(p: Sharp71Params) -> np.ndarray:
    lam = np.array([np.sin(p.caster_rad), 0.0, np.cos(p.caster_rad)])
    nrm = np.array([np.cos(p.caster_rad), 0.0, -np.sin(p.caster_rad)])
    y = np.array([0.0, 1.0, 0.0])
    return (
        p.i_fx_kgm2 * np.outer(nrm, nrm)
        + (p.i_fx_kgm2 + p.i_fz_kgm2) * np.outer(y, y)  # pitch axis: enters at 4th order
        + p.i_fz_kgm2 * np.outer(lam, lam)
    )


def _tuple3x3(m: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in m)


def from_sharp71(p: Sharp71Params) -> TwoFrameModel:
    """Build the generic model from Sharp's parameters (geometry of his Fig. 1)."""
    eps = p.caster_rad
    lam = np.array([np.sin(eps), 0.0, np.cos(eps)])
    nrm = np.array([np.cos(eps), 0.0, -np.sin(eps)])
    b_point = np.array([p.b_m + p.a_m * np.cos(eps), 0.0, -p.a_m * np.sin(eps)])
    g_f = b_point + p.e_m * nrm - p.f_m * lam
    i_r = np.array(
        [
            [p.i_rx_kgm2, 0.0, -p.c_rxz_kgm2],
            [0.0, p.i_rx_kgm2 + p.i_rz_kgm2, 0.0],
            [-p.c_rxz_kgm2, 0.0, p.i_rz_kgm2],
        ]
    )
    rear = Body(
        mass_kg=p.m_r_kg, com_m=(p.b_m, 0.0, -p.h_m), inertia_kgm2=_tuple3x3(i_r), front=False
    )
    front = Body(
        mass_kg=p.m_f_kg,
        com_m=(float(g_f[0]), float(g_f[1]), float(g_f[2])),
        inertia_kgm2=_tuple3x3(_front_inertia(p)),
        front=True,
    )
    return TwoFrameModel(
        bodies=(rear, front),
        rear=Wheel(
            centre_m=(0.0, 0.0, -p.r_r_m),
            radius_m=p.r_r_m,
            spin_inertia_kgm2=p.rear_spin_inertia_kgm2,
            cornering_npr=p.c_r1_npr,
            camber_npr=p.c_r2_npr,
            relaxation_m=p.sigma_r_m,
        ),
        front=Wheel(
            centre_m=(p.wheelbase_m, 0.0, -p.r_f_m),
            radius_m=p.r_f_m,
            spin_inertia_kgm2=p.i_fy_kgm2,
            cornering_npr=p.c_f1_npr,
            camber_npr=p.c_f2_npr,
            relaxation_m=p.sigma_f_m,
        ),
        axis_point_m=(float(b_point[0]), 0.0, float(b_point[2])),
        caster_rad=eps,
        steer_damping_nmsprad=p.k_nmsprad,
        gravity_mps2=p.gravity_mps2,
    )


def swap_front_end(machine: Sharp71Params, donor: Sharp71Params) -> Sharp71Params:
    """``machine`` with the front frame of ``donor`` (geometry, mass, inertias, wheel).

    The front end is M_f, I_fx, I_fz, i_fy, e, f, ε, t, R_f (thesis Fig. 3.14); a is
    re-derived so the steering axis keeps ``machine``'s wheelbase.
    """
    a_m = (machine.wheelbase_m - machine.b_m) * np.cos(donor.caster_rad) + donor.t_m
    return replace(
        machine,
        m_f_kg=donor.m_f_kg,
        i_fx_kgm2=donor.i_fx_kgm2,
        i_fz_kgm2=donor.i_fz_kgm2,
        i_fy_kgm2=donor.i_fy_kgm2,
        e_m=donor.e_m,
        f_m=donor.f_m,
        caster_rad=donor.caster_rad,
        t_m=donor.t_m,
        r_f_m=donor.r_f_m,
        a_m=float(a_m),
    )


# --- nonlinear kinematics (works on complex numbers for complex-step velocities) ---------


def _rot(axis: np.ndarray, angle: complex) -> np.ndarray:
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


_EX, _EY, _EZ = np.eye(3)


class _Kinematics:
    """Poses of the two frames for qfull = (x, y, ψ, φ, δ) and pitch θ (about the rear axle)."""

    def __init__(self, model: TwoFrameModel) -> None:
        self.model = model
        self.lam = np.array([np.sin(model.caster_rad), 0.0, np.cos(model.caster_rad)])
        self.c_r0 = np.asarray(model.rear.centre_m, dtype=float)
        self.s0 = np.asarray(model.axis_point_m, dtype=float)

    def frames(self, q: np.ndarray, theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rear-wheel centre and rotation matrices of the rear and front frames."""
        x, y, psi, phi, delta = q
        yaw_roll = _rot(_EZ, psi) @ _rot(_EX, phi)
        c_r = np.array([x, y, 0.0]) + yaw_roll @ self.c_r0
        r_rear = yaw_roll @ _rot(_EY, theta)
        r_front = r_rear @ _rot(self.lam, delta)
        return c_r, r_rear, r_front

    def point(self, q: np.ndarray, theta: float, p0: np.ndarray, front: bool) -> np.ndarray:
        """World position of a point fixed in one frame, given in the reference pose."""
        c_r, r_rear, r_front = self.frames(q, theta)
        if not front:
            return c_r + r_rear @ (p0 - self.c_r0)
        return c_r + r_rear @ (self.s0 - self.c_r0) + r_front @ (p0 - self.s0)

    def contact(
        self, q: np.ndarray, theta: float, wheel: Wheel, front: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centre, axle, contact point (lowest point of the disc) of a wheel."""
        _, r_rear, r_front = self.frames(q, theta)
        axle = (r_front if front else r_rear) @ _EY
        centre = self.point(q, theta, np.asarray(wheel.centre_m, dtype=float), front)
        down = _EZ - (_EZ @ axle) * axle
        down = down / np.sqrt(down @ down)
        return centre, axle, centre + wheel.radius_m * down

    def pitch(self, q: np.ndarray) -> float:
        """Pitch θ that keeps the front wheel on the ground (holonomic constraint)."""
        theta = 0.0
        for _ in range(30):
            height = self.contact(q, theta, self.model.front, True)[2][2]
            slope = (
                self.contact(q, theta + _H_FD, self.model.front, True)[2][2]
                - self.contact(q, theta - _H_FD, self.model.front, True)[2][2]
            ) / (2 * _H_FD)
            step = height / slope
            theta -= step
            if abs(step) < 1e-15:
                return theta
        raise ModelError('front-wheel contact constraint did not converge')


@dataclass(frozen=True)
class LinearModel:
    """Speed-independent matrices of the linear equations (3.4) for q = (y, ψ, φ, δ).

    ``M q̈ + (u·G + D) q̇ + K q = Σ J_iᵀ Y_i`` with, per tyre i, slip
    ``α_i = −(J_i q̇ + u S_i q)/u``, camber ``γ_i = Γ_i q``.
    """

    mass: np.ndarray  # M (4×4)
    gyro: np.ndarray  # G per unit speed, skew-symmetric (4×4)
    damping: np.ndarray  # D: steering damper (4×4)
    stiffness: np.ndarray  # K (4×4): gravity and contact constraint
    contact_jac: np.ndarray  # J_f, J_r (2×4): lateral motion of the contact material point
    slip_shift: np.ndarray  # S_f, S_r (2×4): slip velocity per unit speed from q
    camber: np.ndarray  # Γ_f, Γ_r (2×4)
    cornering_npr: np.ndarray  # C1 front, rear
    camber_npr: np.ndarray  # C2 front, rear
    relaxation_m: np.ndarray  # σ front, rear
    front_load_n: float  # static front normal load (positive up on the tyre)


def _pad(w: np.ndarray) -> np.ndarray:
    return np.concatenate(([0.0], w))  # qfull = (x, ...) with x = 0 in the pose


class _Lagrangian:
    """Kinetic and potential energy, contact slip and camber of a model at (q, q̇, speed).

    ``q4``/``w4`` are the lateral coordinates and their rates (yaw, roll, steer, ...), the
    forward speed enters as the rate of the path coordinate; velocities come from a
    complex step of the exact kinematics at the pitch solved from the front contact.
    """

    def __init__(self, model: TwoFrameModel) -> None:
        self.model = model
        self.kin = _Kinematics(model)
        self.wheels = ((model.front, True), (model.rear, False))

    def state(self, q4: np.ndarray) -> tuple[np.ndarray, float]:
        qf = _pad(q4)
        return qf, self.kin.pitch(qf)

    def velocity_terms(self, q4: np.ndarray, w4: np.ndarray, speed: float):
        """Body velocities, angular velocities (complex step) at fixed pitch."""
        qf, theta = self.state(q4)
        dq = np.concatenate(([speed], w4))
        qc = qf + 1j * _H_CS * dq
        _, rr, rf = self.kin.frames(qf, theta)
        _, rrc, rfc = self.kin.frames(qc, theta)
        omega = {}
        for front, r0, rc in ((False, rr, rrc), (True, rf, rfc)):
            wx = (rc.imag / _H_CS) @ r0.T
            omega[front] = np.array([wx[2, 1], wx[0, 2], wx[1, 0]])
        return qf, qc, theta, omega

    def kinetic(self, q4: np.ndarray, w4: np.ndarray, speed: float) -> float:
        kin = self.kin
        qf, qc, theta, omega = self.velocity_terms(q4, w4, speed)
        _, rr, rf = kin.frames(qf, theta)
        energy = 0.0
        for body in self.model.bodies:
            p0 = np.asarray(body.com_m, dtype=float)
            vel = kin.point(qc, theta, p0, body.front).imag / _H_CS
            rot = rf if body.front else rr
            inertia = rot @ np.asarray(body.inertia_kgm2) @ rot.T
            om = omega[body.front]
            energy += 0.5 * body.mass_kg * vel @ vel + 0.5 * om @ inertia @ om
        for wheel, front in self.wheels:
            axle = (rf if front else rr) @ _EY
            spin = -speed / wheel.radius_m  # forward rolling spins about −y (SAE)
            energy += wheel.spin_inertia_kgm2 * spin * (axle @ omega[front])
        return float(energy)

    def potential(self, q4: np.ndarray) -> float:
        qf, theta = self.state(q4)
        height = sum(
            -body.mass_kg * self.kin.point(qf, theta, np.asarray(body.com_m), body.front)[2]
            for body in self.model.bodies
        )
        return self.model.gravity_mps2 * float(height)

    def slip(self, q4: np.ndarray, w4: np.ndarray, speed: float) -> np.ndarray:
        """Lateral velocity of each tyre's contact material point (front, rear)."""
        kin = self.kin
        qf, qc, theta, omega = self.velocity_terms(q4, w4, speed)
        out = []
        for wheel, front in self.wheels:
            centre, axle, point = kin.contact(qf, theta, wheel, front)
            v_c = kin.point(qc, theta, np.asarray(wheel.centre_m, dtype=float), front).imag / _H_CS
            spin = omega[front] - (speed / wheel.radius_m) * axle
            v_p = v_c + np.cross(spin, point - centre)
            heading = np.cross(axle, _EZ)
            side = np.cross(_EZ, heading / np.linalg.norm(heading))
            out.append(side @ v_p)
        return np.array(out)

    def camber(self, q4: np.ndarray) -> np.ndarray:
        qf, theta = self.state(q4)
        return np.array(
            [np.arcsin(self.kin.contact(qf, theta, w, f)[1] @ _EZ) for w, f in self.wheels],
            dtype=float,
        )


_N = 4  # lateral coordinates of the linear model
_EYE = np.eye(_N)
_ZERO = np.zeros(_N)


def _d_dq(func: Callable[[np.ndarray], Any]) -> np.ndarray:
    """Central finite-difference Jacobian of ``func`` at q = 0 (last axis: q)."""
    cols = [(func(_H_FD * _EYE[j]) - func(-_H_FD * _EYE[j])) / (2 * _H_FD) for j in range(_N)]
    return np.stack(cols, axis=-1)


def _energy_matrices(lag: _Lagrangian) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M = ∂²T/∂q̇², G = ∂²T/∂q̇∂q − transpose (unit speed), K = ∂²V/∂q² of (3.3)."""
    kinetic = lag.kinetic
    mass = (
        np.array(
            [
                [
                    kinetic(_ZERO, _EYE[i] + _EYE[j], 0.0) - kinetic(_ZERO, _EYE[i] - _EYE[j], 0.0)
                    for j in range(_N)
                ]
                for i in range(_N)
            ]
        )
        / 2.0
    )  # polarisation of the quadratic form: T(a+b) − T(a−b) = 2 aᵀMb

    def momentum(q4: np.ndarray) -> np.ndarray:  # ∂T/∂q̇ at q̇ = 0, unit speed
        return np.array(
            [(kinetic(q4, _EYE[i], 1.0) - kinetic(q4, -_EYE[i], 1.0)) / 2.0 for i in range(_N)]
        )

    g_part = _d_dq(momentum)
    stiffness = _d_dq(lambda q: _d_dq(lambda q2: lag.potential(q + q2)))
    t_hess = _d_dq(lambda q: _d_dq(lambda q2: kinetic(q + q2, _ZERO, 1.0)))
    if np.abs(t_hess).max() > 1e-6 * max(1.0, np.abs(mass).max()):
        raise ModelError('unexpected speed-squared stiffness in the kinetic energy')
    return mass, g_part - g_part.T, 0.5 * (stiffness + stiffness.T)


@lru_cache(maxsize=32)
def linearise(model: TwoFrameModel) -> LinearModel:
    """Derive the linear matrices of (3.4) numerically from the exact kinematics (cached).

    Mass, gyroscopic and stiffness terms come from the Lagrangian (3.3): M = ∂²T/∂q̇²,
    G = ∂²T/∂q̇∂q − transpose (velocity-linear part at unit speed), K = ∂²V/∂q² with the
    pitch solved from the front contact. Tyre forces act on the wheel material point at the
    contact, so J gives their generalised forces and the slip velocity. The returned arrays
    are read-only (the result is shared through the cache).
    """
    lag = _Lagrangian(model)
    mass, gyro, stiffness = _energy_matrices(lag)
    damping = np.zeros((_N, _N))
    damping[3, 3] = model.steer_damping_nmsprad
    front_x = model.front.centre_m[0]
    front_load = model.gravity_mps2 * sum(b.mass_kg * b.com_m[0] for b in model.bodies) / front_x
    lin = LinearModel(
        mass=mass,
        gyro=gyro,
        damping=damping,
        stiffness=stiffness,
        contact_jac=np.stack([lag.slip(_ZERO, _EYE[k], 0.0) for k in range(_N)], axis=-1),
        slip_shift=_d_dq(lambda q: lag.slip(q, _ZERO, 1.0)),
        camber=_d_dq(lag.camber),
        cornering_npr=np.array([model.front.cornering_npr, model.rear.cornering_npr]),
        camber_npr=np.array([model.front.camber_npr, model.rear.camber_npr]),
        relaxation_m=np.array([model.front.relaxation_m, model.rear.relaxation_m]),
        front_load_n=float(front_load),
    )
    for f in fields(lin):
        value = getattr(lin, f.name)
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return lin


def state_matrices(lin: LinearModel, speeds_mps: np.ndarray) -> np.ndarray:
    """Sharp's 8-state matrices A(u) (3.5), z = (v, r, φ, δ, φ̇, δ̇, Y_f, Y_r), shape (n, 8, 8).

    Heading and lateral position drop out through v = ẏ − uψ (their columns vanish for a
    consistent model, see the tests), which removes the two zero roots of (3.4).
    """
    u = np.atleast_1d(np.asarray(speeds_mps, dtype=float))
    if np.any(u <= 0.0) or not np.all(np.isfinite(u)):
        raise ModelError(f'speeds must be finite and > 0 m/s, got {u.min()!r}')
    ns = u.size
    sel_rate = np.zeros((4, 8))
    sel_rate[[0, 1, 2, 3], [0, 1, 4, 5]] = 1.0  # q̇ = (v, r, φ̇, δ̇)
    sel_ang = np.zeros((4, 8))
    sel_ang[[2, 3], [2, 3]] = 1.0  # q = (0, 0, φ, δ)
    sel_force = np.zeros((2, 8))
    sel_force[[0, 1], [6, 7]] = 1.0
    u3 = u[:, None, None]
    rhs = (
        -(u3 * lin.gyro + lin.damping) @ sel_rate
        - lin.stiffness @ sel_ang
        + lin.contact_jac.T @ sel_force
    )
    rhs[:, :, 1] -= u[:, None] * lin.mass[:, 0]  # M ÿ with ÿ = v̇ + u r
    acc = np.linalg.solve(lin.mass, rhs)  # rows (v̇, ṙ, φ̈, δ̈)
    c1 = lin.cornering_npr[:, None]
    tyre = (
        -c1 * (lin.contact_jac @ sel_rate) / u3
        + (-c1 * lin.slip_shift + lin.camber_npr[:, None] * lin.camber) @ sel_ang
        - sel_force
    ) * (u3 / lin.relaxation_m[:, None])
    a = np.zeros((ns, 8, 8))
    a[:, [0, 1, 4, 5], :] = acc
    a[:, 2, 4] = 1.0
    a[:, 3, 5] = 1.0
    a[:, 6:8, :] = tyre
    return a


@dataclass(frozen=True)
class ModeTable:
    """Eigenvalues per speed with the three named modes tracked by eigenvector."""

    speeds_mps: np.ndarray  # (n,)
    eigenvalues: np.ndarray  # (n, 8) all roots, 1/s
    modes: dict[str, np.ndarray]  # name -> (n,) complex root (upper half-plane)

    def subset(self, speeds_mps: np.ndarray) -> ModeTable:
        """The rows at ``speeds_mps``, which must be speeds of this table."""
        idx = np.searchsorted(self.speeds_mps, speeds_mps).clip(0, self.speeds_mps.size - 1)
        if not np.allclose(self.speeds_mps[idx], speeds_mps, rtol=0.0, atol=1e-9):
            raise ModelError('subset speeds must be speeds of the table')
        modes = {name: lam[idx] for name, lam in self.modes.items()}
        return ModeTable(self.speeds_mps[idx], self.eigenvalues[idx], modes)

    def frequency_hz(self, name: str) -> np.ndarray:
        """Damped frequency Im λ / 2π of a mode."""
        return np.abs(self.modes[name].imag) / (2 * np.pi)

    def damping_ratio(self, name: str) -> np.ndarray:
        """ζ = −Re λ / |λ| (1 or −1 for a real root)."""
        lam = self.modes[name]
        return -lam.real / np.maximum(np.abs(lam), 1e-300)


def _mac(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Modal assurance criterion between rows of a (k, m) and rows of b (j, m)."""
    num = np.abs(np.conj(a) @ b.T) ** 2
    den = np.outer(np.sum(np.abs(a) ** 2, axis=1), np.sum(np.abs(b) ** 2, axis=1))
    return num / np.maximum(den, 1e-300)


def _shape(vectors: np.ndarray) -> np.ndarray:
    """Roll/steer part (φ, δ) of eigenvectors (columns), one row per root."""
    return vectors[[2, 3], :].T


def _seed(lam: np.ndarray, vec: np.ndarray) -> list[int]:
    """Indices of capsize, weave, wobble at one speed from frequency and mode shape."""
    up = np.flatnonzero(lam.imag >= 0.0)
    shape = np.abs(_shape(vec))
    steer_share = shape[:, 1] / np.maximum(shape.sum(axis=1), 1e-300)
    osc = [i for i in up if lam[i].imag > 1.0]
    real = [i for i in up if abs(lam[i].imag) <= 1e-9]
    if len(osc) < 2 or not real:
        raise ModelError('cannot identify weave and wobble at the seed speed')
    wobble = max(osc, key=lambda i: (steer_share[i], -abs(lam[i].real)))
    rest = [i for i in osc if i != wobble]
    weave = min(rest, key=lambda i: abs(lam[i]))
    capsize = min(real, key=lambda i: abs(lam[i]))
    return [int(capsize), int(weave), int(wobble)]


def mode_table(
    lin: LinearModel, speeds_mps: np.ndarray, seed_speed_mps: float = 20.0
) -> ModeTable:
    """Eigenvalues of A(u) (3.5) with capsize, weave and wobble tracked over speed.

    Modes are named at the speed nearest ``seed_speed_mps`` (wobble: the oscillatory root
    with the largest steer share of the (φ, δ) eigenvector; weave: the slowest other
    oscillation; capsize: the slowest real root) and followed to the other speeds by the
    eigenvector (MAC) and eigenvalue proximity, on a grid no coarser than 0.25 m/s (the
    requested speeds are a subset of it).
    """
    wanted = np.sort(np.atleast_1d(np.asarray(speeds_mps, dtype=float)))
    span = wanted[-1] - wanted[0]
    step = max(_TRACK_STEP_MPS, span / 4000.0)
    u = np.union1d(wanted, np.linspace(wanted[0], wanted[-1], int(span / step) + 1))
    lam, vec = np.linalg.eig(state_matrices(lin, u))
    k0 = int(np.argmin(np.abs(u - seed_speed_mps)))
    picks = np.zeros((u.size, 3), dtype=int)
    picks[k0] = _seed(lam[k0], vec[k0])
    for order in (range(k0 + 1, u.size), range(k0 - 1, -1, -1)):
        prev = k0
        for k in order:
            cand = np.flatnonzero(lam[k].imag >= 0.0)
            old = lam[prev][picks[prev]]
            dist = np.abs(old[:, None] - lam[k][cand][None, :]) / (1.0 + np.abs(old[:, None]))
            mac = _mac(_shape(vec[prev])[picks[prev]], _shape(vec[k])[cand])
            rows, cols = linear_sum_assignment(dist + (1.0 - mac))
            picks[k, rows] = cand[cols]
            prev = k
    keep = np.searchsorted(u, wanted)
    roots = np.take_along_axis(lam, picks, axis=1)[keep]
    modes = {name: roots[:, i] for i, name in enumerate(MODE_NAMES)}
    return ModeTable(speeds_mps=wanted, eigenvalues=lam[keep], modes=modes)


def crossing_speeds(speeds_mps: np.ndarray, values: np.ndarray) -> list[float]:
    """Speeds where ``values`` changes sign (linear interpolation between samples)."""
    u, y = np.asarray(speeds_mps, dtype=float), np.asarray(values, dtype=float)
    idx = np.flatnonzero(np.signbit(y[:-1]) != np.signbit(y[1:]))
    return [float(u[i] - y[i] * (u[i + 1] - u[i]) / (y[i + 1] - y[i])) for i in idx]


def extremum_speed(speeds_mps: np.ndarray, values: np.ndarray) -> float:
    """Speed of the minimum of ``values``, refined by a parabola through three samples."""
    u, y = np.asarray(speeds_mps, dtype=float), np.asarray(values, dtype=float)
    k = int(np.clip(np.argmin(y), 1, u.size - 2))
    coef = np.polyfit(u[k - 1 : k + 2], y[k - 1 : k + 2], 2)
    if coef[0] <= 0.0:
        return float(u[int(np.argmin(y))])
    return float(-coef[1] / (2 * coef[0]))


def summary(table: ModeTable) -> dict[str, object]:
    """Key speeds of the three modes: stability changes, weave and wobble damping."""
    u = table.speeds_mps
    out: dict[str, object] = {}
    for name in MODE_NAMES:
        re = table.modes[name].real
        zeta = table.damping_ratio(name)
        out[name] = {
            'unstable_at_min_speed': bool(re[0] > 0.0),
            'stability_changes_mps': [round(s, 3) for s in crossing_speeds(u, re)],
            'fastest_decay_speed_mps': round(extremum_speed(u, re), 3),
            'least_damping_ratio': round(float(zeta.min()), 5),
            'least_damping_ratio_speed_mps': round(float(u[int(np.argmin(zeta))]), 3),
        }
    return out
