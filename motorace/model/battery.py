"""Battery pack: cell equivalent-circuit models, hysteresis, heat (thesis ch. 5.6, App. B).

One cell model, scaled to ``cells_series × cells_parallel`` plus a fixed DC-link/busbar
resistance ``R_DC``. Cell current ``i = I_pack / N_p`` is positive for discharge. Terminal
voltage (5.27) ``V = OCV(SOC) − i R0 − i_R1 R1 − i_R2 R2 + V_hyst`` with the RC currents
(5.28–5.29) ``i_R[k+1] = e^(−Δt/τ) i_R[k] + (1 − e^(−Δt/τ)) i[k]`` and R0, R1, τ1 (R2, τ2)
maps of cell temperature and OCV (5.26). Plett hysteresis (5.22–5.23)
``V_hyst = M0 h0 + M1 h1``, ``h1[k+1] = e^(−|i γ Δt / Q|) h1[k] − (1 − e^(−|i γ Δt/Q|)) sign(i)``;
h0 is taken as ``−sign(i)`` so that M0 ≥ 0, like M1 h1, lowers the voltage on discharge.
SOC is energy remaining relative to a zero-loss discharge (5.6), advanced exactly through the
charge throughput. Heat (5.24) is ohmic ``i (OCV − V)`` plus entropic ``−i T dOCV/dT``; the
lumped thermal model and cooling are in :mod:`motorace.model.thermal` and
:mod:`motorace.model.cooling`.

Model variants (the thesis' comparison): ``0RC-fixed`` (one constant resistance),
``RC-0`` (mapped R0), ``RC-1`` (mapped R0, R1, τ1; the thesis' choice), ``RC-2``
(a second RC pair). Hysteresis and entropic heat can be switched off per variant.

The discrete update is one set of pure functions used by :meth:`Pack.step` and by the
vectorised :meth:`Pack.simulate` (thermal coupling by waveform relaxation over the whole
cycle, converging to the same discrete solution as stepping).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorace.config import load_params, param
from motorace.errors import DataError, ModelError
from motorace.model import kernels
from motorace.model.cooling import DuctParams, duct_conductance_wpk
from motorace.model.thermal import (
    ThermalParams,
    cooling_conductance_wpk,
    entropic_heat_w,
    thermal_update,
)

if TYPE_CHECKING:
    from motorace.model.vehicle import Vehicle

__all__ = [
    'MODELS',
    'BatteryParams',
    'CellTable',
    'ModelName',
    'Pack',
    'PackState',
    'SimResult',
    'load_cell_table',
    'ltv_filter',
    'resistance_map',
]

ModelName = Literal['0RC-fixed', 'RC-0', 'RC-1', 'RC-2']
MODELS: tuple[ModelName, ...] = ('0RC-fixed', 'RC-0', 'RC-1', 'RC-2')
_N_RC = {'0RC-fixed': 0, 'RC-0': 0, 'RC-1': 1, 'RC-2': 2}
_MAP_NAMES = ('r0_coeffs', 'r1_coeffs', 'tau1_coeffs', 'r2_coeffs', 'tau2_coeffs')
_STATE_FIELDS = ('soc', 'i_rc1', 'i_rc2', 'h', 't_cell_c')


@dataclass(frozen=True, kw_only=True)
class BatteryParams:
    """Cells in series × parallel plus a fixed DC-link/busbar resistance."""

    cells_series: int = param('cells in series', gt=0, le=1000)
    cells_parallel: int = param('cells in parallel', gt=0, le=100)
    cell_capacity_ah: float = param('cell capacity', gt=0.0, le=500.0)
    cell_mass_kg: float = param('cell mass', gt=0.0, le=10.0)
    cell_cp_jpkgk: float = param('cell specific heat capacity', gt=100.0, le=5000.0)
    r_dc_ohm: float = param('fixed DC-link and busbar resistance', ge=0.0, le=1.0)
    hysteresis_m0_v: float = param('instantaneous hysteresis M0 (5.22)', ge=0.0, le=0.5)
    hysteresis_m1_v: float = param('dynamic hysteresis M1 (5.22)', ge=0.0, le=0.5)
    hysteresis_gamma: float = param('hysteresis rate γ (5.23)', ge=0.0, le=1000.0)
    r0_coeffs: tuple[float, ...] = param('R0(T, OCV) coefficients a1…a8 (5.26)')
    r1_coeffs: tuple[float, ...] = param('R1(T, OCV) coefficients a1…a8 (5.26)')
    tau1_coeffs: tuple[float, ...] = param('τ1(T, OCV) coefficients a1…a8 (5.26)')
    r2_coeffs: tuple[float, ...] = param('R2(T, OCV) coefficients a1…a8 (5.26), RC-2 only')
    tau2_coeffs: tuple[float, ...] = param('τ2(T, OCV) coefficients a1…a8 (5.26), RC-2 only')
    r_fixed_ohm: float = param('cell resistance of the 0RC-fixed model', gt=0.0, le=1.0)
    cell_table: str = param('OCV and dOCV/dT table (name under params/cells/ or path)')
    thermal: ThermalParams = param('per-cell cooling paths to air (5.25)')
    duct: DuctParams = param('cell-edge air-cooling duct (7.1–7.4)')
    max_cell_temperature_c: float = param('cell temperature limit', gt=0.0, le=100.0)

    def validate(self) -> tuple[str, str] | None:
        """Each (5.26) map needs exactly eight coefficients."""
        for name in _MAP_NAMES:
            if len(getattr(self, name)) != 8:
                return name, 'needs exactly 8 coefficients a1…a8'
        return None


@dataclass(frozen=True, kw_only=True)
class CellTable:
    """OCV and entropic coefficient of a cell vs charge fraction (``params/cells/*.yaml``)."""

    name: str = param('short name of the table')
    description: str = param('what cell the curves describe')
    sources: tuple[str, ...] = param('where the numbers come from')
    soc: tuple[float, ...] = param('charge fraction breakpoints, 0 … 1', ge=0.0, le=1.0)
    ocv_v: tuple[float, ...] = param('open-circuit voltage at the breakpoints', gt=0.0, lt=6.0)
    docv_dt_vpk: tuple[float, ...] = param('entropic coefficient dOCV/dT', ge=-0.01, le=0.01)

    def validate(self) -> tuple[str, str] | None:
        """Breakpoints span 0 … 1 strictly increasing; OCV increases; lengths match."""
        for name in ('ocv_v', 'docv_dt_vpk'):
            if len(getattr(self, name)) != len(self.soc):
                return name, 'must have as many values as soc'
        if len(self.soc) < 2 or self.soc[0] != 0.0 or self.soc[-1] != 1.0:
            return 'soc', 'must start at 0 and end at 1'
        if any(b <= a for a, b in itertools.pairwise(self.soc)):
            return 'soc', 'breakpoints must be strictly increasing'
        if any(b <= a for a, b in itertools.pairwise(self.ocv_v)):
            return 'ocv_v', 'must increase strictly with soc'
        return None


def load_cell_table(name_or_path: str | Path) -> CellTable:
    """Load a cell table by shipped name (``nmc_power_pouch``) or YAML path."""
    return load_params(CellTable, 'cells', name_or_path)


def resistance_map(coeffs: ArrayLike, t_cell_c: ArrayLike, ocv_v: ArrayLike) -> NDArray:
    """(5.26): ``a1 e^(−a2 T) + (a3 T + a4)(a5 (OCV + a8)² + a6 (OCV + a8) + a7)``.

    Used for R0, R1, τ1 (and R2, τ2); T in °C, OCV in V.
    """
    a1, a2, a3, a4, a5, a6, a7, a8 = np.asarray(coeffs, dtype=float)
    t = np.asarray(t_cell_c, dtype=float)
    x = np.asarray(ocv_v, dtype=float) + a8
    return a1 * np.exp(-a2 * t) + (a3 * t + a4) * ((a5 * x + a6) * x + a7)


_MAX_DECAY = 30.0
_THERMAL_TOL_C = 1e-5  # Pack.simulate: relaxation converged (K)
_THERMAL_ITER = 50  # ... or an error after this many rounds


def ltv_filter(a: ArrayLike, u: ArrayLike, x0: float) -> NDArray[np.float64]:
    """Vectorised ``x[k+1] = a[k] x[k] + u[k]`` for ``0 < a ≤ 1``; returns x[0 … n].

    Closed form ``x[k+1] = P_k (x0 + Σ_{j≤k} u_j / P_j)`` with ``P_k = Π_{j≤k} a_j``,
    evaluated in blocks whose decay ``−log P`` stays below 30 so no term overflows: the
    reference of the compiled scan (:func:`motorace.model.kernels.ltv_scan`, the recursion
    itself), which runs instead when there is one.
    """
    a = np.asarray(a, dtype=float)
    u = np.asarray(u, dtype=float)
    scanned = kernels.ltv_scan(a, u, x0)
    if scanned is not None:
        return scanned
    n = a.size
    out = np.empty(n + 1)
    out[0] = x0
    log_a = np.log(np.maximum(a, 1e-300))
    start, x = 0, float(x0)
    while start < n:
        if log_a[start] < -_MAX_DECAY:  # fast decay: one explicit step
            x = a[start] * x + u[start]
            out[start + 1] = x
            start += 1
            continue
        decay = -np.cumsum(log_a[start:])
        stop = start + int(np.searchsorted(decay, _MAX_DECAY, side='right'))
        p = np.exp(-decay[: stop - start])
        out[start + 1 : stop + 1] = p * (x + np.cumsum(u[start:stop] / p))
        x = out[stop]
        start = stop
    return out


@dataclass(frozen=True, kw_only=True)
class PackState:
    """State of the (identical) cells: energy SOC, RC currents, hysteresis, temperature."""

    soc: float
    i_rc: tuple[float, float] = (0.0, 0.0)
    h: float = 0.0
    t_cell_c: float = 25.0

    def as_vector(self) -> NDArray[np.float64]:
        """``[soc, i_rc1, i_rc2, h, t_cell_c]`` for estimators."""
        return np.array([self.soc, self.i_rc[0], self.i_rc[1], self.h, self.t_cell_c])

    @classmethod
    def from_vector(cls, x: ArrayLike) -> PackState:
        """Inverse of :meth:`as_vector`."""
        soc, i1, i2, h, t = (float(v) for v in np.asarray(x, dtype=float))
        return cls(soc=soc, i_rc=(i1, i2), h=h, t_cell_c=t)


@dataclass(frozen=True, kw_only=True)
class SimResult:
    """Arrays over a cycle; states are at the start of each sample (before its current)."""

    t_s: NDArray[np.float64]
    current_a: NDArray[np.float64]
    voltage_v: NDArray[np.float64]
    cell_voltage_v: NDArray[np.float64]
    ocv_v: NDArray[np.float64]
    soc: NDArray[np.float64]
    i_rc: NDArray[np.float64]
    h: NDArray[np.float64]
    t_cell_c: NDArray[np.float64]
    heat_w: NDArray[np.float64]
    entropic_heat_w: NDArray[np.float64]
    final: PackState
    energy_wh: NDArray[np.float64]
    iterations: int


@dataclass(frozen=True)
class _SocTable:
    """Energy-SOC grid with charge fraction, OCV and dOCV/dT on it."""

    soc: NDArray[np.float64]
    z: NDArray[np.float64]
    ocv: NDArray[np.float64]
    docv_dt: NDArray[np.float64]
    cell_wh_per_ah: float


@functools.lru_cache(maxsize=16)
def _soc_table(table: CellTable) -> _SocTable:
    z = np.linspace(0.0, 1.0, 2001)
    ocv = np.interp(z, table.soc, table.ocv_v)
    energy = np.concatenate(([0.0], np.cumsum(0.5 * (ocv[1:] + ocv[:-1]) * np.diff(z))))
    return _SocTable(
        soc=energy / energy[-1],
        z=z,
        ocv=ocv,
        docv_dt=np.interp(z, table.soc, table.docv_dt_vpk),
        cell_wh_per_ah=float(energy[-1]),
    )


def _interp_extrap(x: NDArray, xp: NDArray, fp: NDArray) -> NDArray:
    """Linear interpolation, extrapolated linearly with the end slopes."""
    y = np.interp(x, xp, fp)
    lo = (fp[1] - fp[0]) / (xp[1] - xp[0])
    hi = (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    return y + np.minimum(x - xp[0], 0.0) * lo + np.maximum(x - xp[-1], 0.0) * hi


@dataclass(frozen=True, kw_only=True)
class Pack:
    """A battery pack model of one variant; pure: every method maps inputs to outputs."""

    params: BatteryParams
    table: CellTable
    model: ModelName = 'RC-1'
    hysteresis: bool = True
    entropic: bool = True

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ModelError(f'unknown battery model {self.model!r} (choose from {MODELS})')

    @classmethod
    def from_vehicle(
        cls,
        vehicle: Vehicle,
        model: ModelName = 'RC-1',
        *,
        hysteresis: bool = True,
        entropic: bool = True,
        duct: bool | None = None,
        table: CellTable | None = None,
    ) -> Pack:
        """The pack of a vehicle; ``duct`` overrides ``battery.duct.enabled``."""
        params = vehicle.battery
        if duct is not None:
            params = dataclasses.replace(
                params, duct=dataclasses.replace(params.duct, enabled=duct)
            )
        return cls(
            params=params,
            table=table or load_cell_table(params.cell_table),
            model=model,
            hysteresis=hysteresis,
            entropic=entropic,
        )

    # ---- sizes ------------------------------------------------------------------------
    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return self.params.cells_series * self.params.cells_parallel

    @property
    def heat_capacity_jpk(self) -> float:
        """``m c_p`` of one cell."""
        return self.params.cell_mass_kg * self.params.cell_cp_jpkgk

    @property
    def capacity_wh(self) -> float:
        """Pack energy at zero loss from full to empty (SOC 1 → 0)."""
        return self.n_cells * self.params.cell_capacity_ah * _soc_table(self.table).cell_wh_per_ah

    @property
    def nominal_voltage_v(self) -> float:
        """Pack energy / pack capacity (the mean OCV times cells in series)."""
        return self.params.cells_series * _soc_table(self.table).cell_wh_per_ah

    def energy_wh(self, soc: ArrayLike) -> NDArray[np.float64]:
        """Energy remaining in Wh at an energy SOC."""
        return np.asarray(soc, dtype=float) * self.capacity_wh

    # ---- cell functions ---------------------------------------------------------------
    def ocv(self, soc: ArrayLike) -> NDArray[np.float64]:
        """Cell open-circuit voltage at energy SOC (clamped at the table ends)."""
        t = _soc_table(self.table)
        return np.interp(np.asarray(soc, dtype=float), t.soc, t.ocv)

    def docv_dt(self, soc: ArrayLike) -> NDArray[np.float64]:
        """Entropic coefficient dOCV/dT (V/K) at energy SOC; zero when entropy is off."""
        t = _soc_table(self.table)
        return np.interp(np.asarray(soc, dtype=float), t.soc, t.docv_dt) * float(self.entropic)

    def soc_from_ocv(self, ocv_v: ArrayLike) -> NDArray[np.float64]:
        """Energy SOC at which the OCV is ``ocv_v`` (inverse of :meth:`ocv`)."""
        t = _soc_table(self.table)
        return np.interp(np.asarray(ocv_v, dtype=float), t.ocv, t.soc)

    def parameters(self, t_cell_c: ArrayLike, ocv_v: ArrayLike) -> tuple[NDArray, ...]:
        """Cell ``(R0, R1, τ1, R2, τ2)`` of this variant at temperature and OCV (5.26)."""
        p = self.params
        n_rc = _N_RC[self.model]
        shape = np.broadcast(np.asarray(t_cell_c), np.asarray(ocv_v)).shape
        if self.model == '0RC-fixed':
            r0 = np.full(shape, p.r_fixed_ohm)
        else:
            r0 = resistance_map(p.r0_coeffs, t_cell_c, ocv_v)
        out = [r0]
        for k, (r_name, tau_name) in enumerate(
            (('r1_coeffs', 'tau1_coeffs'), ('r2_coeffs', 'tau2_coeffs'))
        ):
            if k < n_rc:
                out.append(resistance_map(getattr(p, r_name), t_cell_c, ocv_v))
                out.append(np.maximum(resistance_map(getattr(p, tau_name), t_cell_c, ocv_v), 1e-3))
            else:
                out.extend((np.zeros(shape), np.ones(shape)))
        return tuple(out)

    def _hyst_v(self, h: ArrayLike, current_a: ArrayLike) -> NDArray[np.float64]:
        if not self.hysteresis:
            return np.zeros(np.shape(h))
        i = np.asarray(current_a, dtype=float) / self.params.cells_parallel
        return self.params.hysteresis_m0_v * -np.sign(
            i
        ) + self.params.hysteresis_m1_v * np.asarray(h)

    def _cell_terminal(self, soc, i_rc1, i_rc2, h, t_cell_c, current_a):
        """Cell OCV, terminal voltage and time constants (5.26–5.27) at one state."""
        ocv = self.ocv(soc)
        r0, r1, tau1, r2, tau2 = self.parameters(t_cell_c, ocv)
        i = np.asarray(current_a, dtype=float) / self.params.cells_parallel
        v = _terminal(ocv, i, r0, i_rc1 * r1 + i_rc2 * r2, self._hyst_v(h, current_a))
        return ocv, v, (tau1, tau2)

    def _pack_voltage(self, cell_v: ArrayLike, current_a: ArrayLike) -> NDArray[np.float64]:
        return (
            self.params.cells_series * np.asarray(cell_v)
            - np.asarray(current_a) * self.params.r_dc_ohm
        )

    def _advance_soc(self, soc: float, charge_ah: ArrayLike) -> NDArray[np.float64]:
        """Energy SOC after ``charge_ah`` cell charge out, exact via the charge fraction (5.6)."""
        t = _soc_table(self.table)
        z = _interp_extrap(np.asarray(soc, dtype=float), t.soc, t.z)
        dz = np.asarray(charge_ah, dtype=float) / self.params.cell_capacity_ah
        return _interp_extrap(z - dz, t.z, t.soc)

    def _hyst_coeffs(self, current_a: ArrayLike, dt_s: ArrayLike) -> tuple[NDArray, NDArray]:
        """``h[k+1] = a h[k] + u`` of (5.23), η = 1."""
        i = np.asarray(current_a, dtype=float) / self.params.cells_parallel
        q_as = self.params.cell_capacity_ah * 3600.0
        a = np.exp(-np.abs(i * self.params.hysteresis_gamma * np.asarray(dt_s) / q_as))
        return a, -(1.0 - a) * np.sign(i)

    def _cooling_wpk(
        self, t_cell_c, t_air_c, speed_mps, air_density_kgpm3=None
    ) -> NDArray[np.float64]:
        """Per-cell conductance to air, including the duct shared equally by all cells."""
        duct = duct_conductance_wpk(self.params.duct, speed_mps, air_density_kgpm3) / self.n_cells
        return cooling_conductance_wpk(self.params.thermal, t_cell_c, t_air_c) + duct

    # ---- public API ---------------------------------------------------------------------
    def initial_state(self, soc: float = 1.0, t_cell_c: float = 25.0, h: float = 0.0) -> PackState:
        """Rested pack: RC currents zero."""
        return PackState(soc=float(soc), i_rc=(0.0, 0.0), h=float(h), t_cell_c=float(t_cell_c))

    def rested_state_for(
        self, voltage_v: float, current_a: float, t_cell_c: float = 25.0, h: float = 0.0
    ) -> PackState:
        """Rested state whose terminal voltage at ``current_a`` is ``voltage_v``.

        The SOC the first measurement implies when the pack is already loaded: the OCV is
        read through the R0 (and R_DC) drop at that current (5.27), not taken as the loaded
        voltage. Clipped to 0 or 1 when the voltage is outside what the pack can show.
        """
        from scipy.optimize import brentq

        def gap(soc: float) -> float:
            state = self.initial_state(soc=soc, t_cell_c=t_cell_c, h=h)
            return self.terminal_voltage(state, current_a) - voltage_v

        lo, hi = gap(0.0), gap(1.0)
        soc = 0.0 if lo >= 0.0 else 1.0 if hi <= 0.0 else brentq(gap, 0.0, 1.0, xtol=1e-6)
        return self.initial_state(soc=float(soc), t_cell_c=t_cell_c, h=h)

    def terminal_voltage(self, state: PackState, current_a: float) -> float:
        """Pack terminal voltage at this state and pack current (5.27 plus R_DC)."""
        _, v, _ = self._cell_terminal(state.soc, *state.i_rc, state.h, state.t_cell_c, current_a)
        return float(self._pack_voltage(v, current_a))

    def heat_w(self, state: PackState, current_a: float) -> tuple[float, float]:
        """Pack cell heat ``(ohmic, entropic)`` in W at this state and current (5.24)."""
        ocv, v, _ = self._cell_terminal(state.soc, *state.i_rc, state.h, state.t_cell_c, current_a)
        i = current_a / self.params.cells_parallel
        ent = entropic_heat_w(i, state.t_cell_c, self.docv_dt(state.soc))
        return float(i * (ocv - v) * self.n_cells), float(ent * self.n_cells)

    def step(
        self,
        state: PackState,
        current_a: float,
        dt_s: float,
        t_air_c: float,
        speed_mps: float = 0.0,
    ) -> tuple[PackState, float]:
        """Advance one step with pack current held for ``dt_s``; returns (state, terminal V).

        The voltage is the terminal voltage at the start of the step (with this current).
        ``speed_mps`` is the road speed that drives the cooling duct.
        """
        ocv, v, (tau1, tau2) = self._cell_terminal(
            state.soc, *state.i_rc, state.h, state.t_cell_c, current_a
        )
        i = current_a / self.params.cells_parallel
        heat = i * (ocv - v) + entropic_heat_w(i, state.t_cell_c, self.docv_dt(state.soc))
        g = self._cooling_wpk(state.t_cell_c, t_air_c, speed_mps)
        a_t, u_t = thermal_update(state.t_cell_c, heat, g, t_air_c, dt_s, self.heat_capacity_jpk)
        a_h, u_h = self._hyst_coeffs(current_a, dt_s)
        a1, a2 = np.exp(-dt_s / tau1), np.exp(-dt_s / tau2)
        new = PackState(
            soc=float(self._advance_soc(state.soc, i * dt_s / 3600.0)),
            i_rc=(
                float(a1 * state.i_rc[0] + (1 - a1) * i),
                float(a2 * state.i_rc[1] + (1 - a2) * i),
            ),
            h=float(a_h * state.h + u_h),
            t_cell_c=float(a_t * state.t_cell_c + u_t),
        )
        return new, float(self._pack_voltage(v, current_a))

    def simulate(
        self,
        state0: PackState,
        current_a: ArrayLike,
        *,
        dt_s: ArrayLike | None = None,
        t_s: ArrayLike | None = None,
        t_air_c: ArrayLike = 25.0,
        speed_mps: ArrayLike = 0.0,
        current_ms_a2: ArrayLike | None = None,
        t_cell_guess_c: ArrayLike | None = None,
        air_density_kgpm3: ArrayLike | None = None,
        t_cell_c: ArrayLike | None = None,
    ) -> SimResult:
        """Simulate a current profile; the same discrete solution as repeated :meth:`step`.

        Parameters
        ----------
        state0
            State at the first sample.
        current_a
            Pack current per sample (held until the next sample), discharge positive.
        dt_s, t_s
            Either the step length(s) or the sample times (the last sample gets Δt = 0).
        t_air_c, speed_mps
            Air temperature and road speed, scalars or per sample.
        current_ms_a2
            Mean square pack current over each step (A², at least ``current_a²``), for a
            current averaged over the step (a logger's sample): the ripple it hides adds
            ``R0 (⟨i²⟩ − i²)`` of ohmic heat per cell (5.23). Default: no ripple.
        t_cell_guess_c
            Cell temperature per sample to start the thermal relaxation from (e.g. the
            ``t_cell_c`` of a simulation of a nearly equal current); the same solution in
            fewer iterations. Default: the start temperature throughout.
        air_density_kgpm3
            Air density (scalar or per sample) for the duct's Reynolds number (None: the
            300 K sea-level air of :mod:`~motorace.model.cooling`).
        t_cell_c
            Cell temperature per sample, prescribed (e.g. that of another simulation): the
            electrical states at those temperatures, no thermal relaxation.

        The thermal waveform relaxation stops when no cell temperature changes by more than
        1e-5 K; ModelError if it needs more than 50 rounds.
        """
        current = np.asarray(current_a, dtype=float)
        n = current.size
        dt, times = _time_base(n, dt_s, t_s)
        t_air = np.broadcast_to(np.asarray(t_air_c, dtype=float), (n,))
        speed = np.broadcast_to(np.asarray(speed_mps, dtype=float), (n,))
        rho = None if air_density_kgpm3 is None else np.broadcast_to(air_density_kgpm3, (n,))
        i = current / self.params.cells_parallel
        ripple = (
            0.0
            if current_ms_a2 is None
            else np.maximum(
                np.asarray(current_ms_a2, float) / self.params.cells_parallel**2 - i * i, 0.0
            )
        )
        soc = np.concatenate(
            ([state0.soc], self._advance_soc(state0.soc, np.cumsum(i * dt) / 3600.0))
        )
        a_h, u_h = self._hyst_coeffs(current, dt)
        h = ltv_filter(a_h, u_h, state0.h)
        docv_dt = self.docv_dt(soc[:-1])
        ocv = self.ocv(soc[:-1])
        v_hyst = self._hyst_v(h[:-1], current)
        temp = np.full(n + 1, state0.t_cell_c)
        if t_cell_c is not None:
            temp[:-1] = np.broadcast_to(np.asarray(t_cell_c, dtype=float), (n,))
            temp[-1] = temp[-2]
        elif t_cell_guess_c is not None:
            guess = np.asarray(t_cell_guess_c, dtype=float)
            if guess.shape == (n,) and np.all(np.isfinite(guess)):
                temp[1:] = np.append(guess[1:], guess[-1])
        for iteration in range(1, _THERMAL_ITER + 1):  # noqa: B007 (reported)
            r0, r1, tau1, r2, tau2 = self.parameters(temp[:-1], ocv)
            a1, a2 = np.exp(-dt / tau1), np.exp(-dt / tau2)
            i_rc1 = ltv_filter(a1, (1 - a1) * i, state0.i_rc[0])
            i_rc2 = ltv_filter(a2, (1 - a2) * i, state0.i_rc[1])
            v = _terminal(ocv, i, r0, i_rc1[:-1] * r1 + i_rc2[:-1] * r2, v_hyst)
            ohmic = i * (ocv - v) + r0 * ripple
            ent = entropic_heat_w(i, temp[:-1], docv_dt)
            if t_cell_c is not None:
                break
            g = self._cooling_wpk(temp[:-1], t_air, speed, rho)
            a_t, u_t = thermal_update(temp[:-1], ohmic + ent, g, t_air, dt, self.heat_capacity_jpk)
            new_temp = ltv_filter(a_t, u_t, state0.t_cell_c)
            change = float(np.max(np.abs(new_temp - temp)))
            temp = new_temp
            if change < _THERMAL_TOL_C:
                break
        else:
            raise ModelError(
                f'thermal coupling did not converge in {_THERMAL_ITER} iterations ({change:.3g} K)'
            )
        final = PackState(
            soc=float(soc[-1]),
            i_rc=(float(i_rc1[-1]), float(i_rc2[-1])),
            h=float(h[-1]),
            t_cell_c=float(temp[-1]),
        )
        return SimResult(
            t_s=times,
            current_a=current,
            voltage_v=self._pack_voltage(v, current),
            cell_voltage_v=v,
            ocv_v=ocv,
            soc=soc[:-1],
            i_rc=np.stack((i_rc1[:-1], i_rc2[:-1]), axis=1),
            h=h[:-1],
            t_cell_c=temp[:-1],
            heat_w=ohmic * self.n_cells,
            entropic_heat_w=ent * self.n_cells,
            final=final,
            energy_wh=self.energy_wh(soc[:-1]),
            iterations=iteration,
        )

    def _emf_and_resistance(self, state: PackState, sign: float) -> tuple[float, float]:
        """Pack ``V = E − R I`` at this state: E (V) and R (Ω) for a current of this sign."""
        ocv = self.ocv(state.soc)
        r0, r1, _, r2, _ = self.parameters(state.t_cell_c, ocv)
        p = self.params
        cell_e = ocv - state.i_rc[0] * r1 - state.i_rc[1] * r2 + self._hyst_v(state.h, sign)
        return float(p.cells_series * cell_e), float(
            p.cells_series * r0 / p.cells_parallel + p.r_dc_ohm
        )

    def max_power_w(self, state: PackState) -> float:
        """Largest terminal power the pack can deliver at this state, ``E² / 4R``."""
        e, r = self._emf_and_resistance(state, 1.0)
        return e * e / (4.0 * r)

    def current_for_power(self, state: PackState, power_w: float, *, strict: bool = True) -> float:
        """Pack current that gives terminal power ``power_w`` (negative = regen).

        Solves ``P = E I − R I²`` (5.27 with R_DC) for the smaller root. If the power is
        beyond ``E²/4R``: ModelError when ``strict``, else the current at that maximum.
        """
        e, r = self._emf_and_resistance(state, np.sign(power_w))
        disc = e * e - 4.0 * r * power_w
        if disc < 0.0:
            if strict:
                raise ModelError(
                    f'battery power {power_w / 1e3:.1f} kW is not deliverable '
                    f'(max {e * e / 4e3 / r:.1f} kW at SOC {state.soc:.3f}, '
                    f'{state.t_cell_c:.1f} °C)'
                )
            return e / (2.0 * r)
        return (e - np.sqrt(disc)) / (2.0 * r)

    def transition(
        self, x: ArrayLike, current_a: float, dt_s: float, t_air_c: float, speed_mps: float = 0.0
    ) -> NDArray:
        """State vector update ``x[k+1] = f(x[k], I[k])`` (see :meth:`PackState.as_vector`)."""
        new, _ = self.step(PackState.from_vector(x), current_a, dt_s, t_air_c, speed_mps)
        return new.as_vector()

    def measurement(self, x: ArrayLike, current_a: float) -> float:
        """Pack terminal voltage ``y = g(x, I)`` (5.27 plus R_DC)."""
        return self.terminal_voltage(PackState.from_vector(x), current_a)

    def jacobians(
        self, x: ArrayLike, current_a: float, dt_s: float, t_air_c: float, speed_mps: float = 0.0
    ) -> tuple[NDArray, NDArray]:
        """``(F, H)``: ∂f/∂x (5×5) and ∂g/∂x (5,) by central differences, for an EKF."""
        x = np.asarray(x, dtype=float)
        steps = np.array([1e-6, 1e-4, 1e-4, 1e-6, 1e-4])
        f_jac = np.empty((5, 5))
        h_jac = np.empty(5)
        for k, d in enumerate(steps):
            e = np.zeros(5)
            e[k] = d
            f_jac[:, k] = (
                self.transition(x + e, current_a, dt_s, t_air_c, speed_mps)
                - self.transition(x - e, current_a, dt_s, t_air_c, speed_mps)
            ) / (2 * d)
            h_jac[k] = (
                self.measurement(x + e, current_a) - self.measurement(x - e, current_a)
            ) / (2 * d)
        return f_jac, h_jac


def _terminal(ocv, i, r0, v_rc, v_hyst):
    """Cell terminal voltage (5.27): ``OCV − i R0 − Σ i_Rj Rj + V_hyst``."""
    return ocv - i * r0 - v_rc + v_hyst


def _time_base(n: int, dt_s: ArrayLike | None, t_s: ArrayLike | None) -> tuple[NDArray, NDArray]:
    """Step lengths and sample times from exactly one of ``dt_s`` and ``t_s``."""
    if (dt_s is None) == (t_s is None):
        raise ModelError('give exactly one of dt_s and t_s')
    if t_s is not None:
        times = np.asarray(t_s, dtype=float)
        if times.shape != (n,):
            raise DataError(f't_s: {times.size} samples for {n} currents')
        dt = np.append(np.diff(times), 0.0)
    else:
        dt = np.broadcast_to(np.asarray(dt_s, dtype=float), (n,)).copy()
        times = np.concatenate(([0.0], np.cumsum(dt[:-1])))
    if not np.all(np.isfinite(dt)) or np.any(dt < 0.0):
        raise DataError('time: must be finite and non-decreasing')
    return dt, times
