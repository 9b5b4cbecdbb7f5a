"""Diagnosis of effects written by independent code, not by the synth catalogue (issue 22).

A clean ``motorace synth`` bag (TT bike, 5 laps of Mugello) has its battery channel edited
by the code below, which does not use the project's battery model or effect catalogue:

- ``series``: a resistance outside the cells, ``V −= R I`` (no cell heat);
- ``hysteresis``: Plett hysteresis M1 = 0.072 V/cell from h = +1 in place of the vehicle
  file's 0.03 V/cell from h = 0 (its own integration of dh/dt = −|γ i / Q| (h + sgn i)),
  and the heat it adds to the cells: (5.24) ``Q = i (V − OCV + T dOCV/dT)`` holds the
  terminal voltage, so ``−i ΔV_hyst`` per cell, into a lumped cell (m c_p of the file,
  linearised loss to the air of 0.1 W/K), and the lower resistance of the warmer cells in
  the voltage (``∂(R0 + R1)/∂T`` of the file's (5.26) maps at 3.8 V, 30 °C);
- ``current_offset``: the logged pack current reads +4 A (a mis-zeroed sensor).

Each is diagnosed with the real CLI (``motorace --json diagnose``) on seeds the diagnosis was
not tuned to, and the named causes are compared with what was written.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bench import Figure

__all__ = [
    'CASES',
    'rewrite_battery',
    'run',
    'written_hysteresis',
    'written_offset',
    'written_series',
]

Edit = Callable[
    [np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray | float]
]  # (t, current, voltage) -> (current, voltage, cell temperature change)
_CELLS, _PARALLEL, _CELL_AH, _GAMMA, _M1_FILE = 171, 4, 10.0, 10.0, 0.03  # tt2018.yaml
_CELL_JPK = 0.198 * 890.0  # tt2018.yaml: cell mass × c_p
_CELL_LOSS_WPK = 0.1  # convection 10 W/m²K × 0.005 m², tabs 0.02 W/K, radiation ~0.03 W/K
_R_MAPS = (  # tt2018.yaml r0_coeffs, r1_coeffs (a1..a8 of 5.26)
    (0.005552, 0.02541, 0.001943, 1.0, -0.0001049, 0.0004931, 0.0008159, 0.0),
    (0.001941, 0.03033, 0.001426, 1.0, -4.957e-5, -8.605e-5, 0.002015, 0.0),
)


def _dr_dt(temp_c: float = 30.0, ocv_v: float = 3.8) -> float:
    """``∂(R0 + R1)/∂T`` of (5.26), Ω/K per cell."""
    total = 0.0
    for a1, a2, a3, _, a5, a6, a7, a8 in _R_MAPS:
        x = ocv_v + a8
        total += -a1 * a2 * np.exp(-a2 * temp_c) + a3 * (a5 * x * x + a6 * x + a7)
    return float(total)


def written_series(ohm: float) -> Edit:
    """``V −= R I``: a connector or busbar outside the cells."""
    return lambda t, i, v: (i, v - ohm * i, 0.0)


def written_offset(amps: float) -> Edit:
    """The current sensor reads ``amps`` more than flows (discharge positive)."""
    return lambda t, i, v: (i + amps, v, 0.0)


def _plett(t: np.ndarray, i: np.ndarray, h0: float) -> np.ndarray:
    """Hysteresis state of (5.23) integrated step by step from ``h0`` (η = 1)."""
    h = np.empty(t.size)
    h[0] = h0
    dt = np.diff(t)
    for k in range(t.size - 1):
        a = np.exp(-abs(i[k] / _PARALLEL * _GAMMA * dt[k] / (_CELL_AH * 3600.0)))
        h[k + 1] = a * h[k] - (1.0 - a) * np.sign(i[k])
    return h


def _cell_warming(t: np.ndarray, heat_w: np.ndarray) -> np.ndarray:
    """Temperature rise of a lumped cell heated by ``heat_w``, losing 0.1 W/K to the air."""
    rise = np.zeros(t.size)
    dt = np.diff(t)
    for k in range(t.size - 1):
        rise[k + 1] = rise[k] + dt[k] * (heat_w[k] - _CELL_LOSS_WPK * rise[k]) / _CELL_JPK
    return rise


def written_hysteresis(m1_v: float, h0: float) -> Edit:
    """The file's hysteresis (0.03 V/cell from h = 0) replaced by ``m1_v`` from ``h0``.

    With the heat the extra hysteresis voltage makes in the cells (5.24), and what that
    warming does to their resistance.
    """

    def edit(t, i, v):
        cell = m1_v * _plett(t, i, h0) - _M1_FILE * _plett(t, i, 0.0)
        rise = _cell_warming(t, -i / _PARALLEL * cell)
        drop = i / _PARALLEL * _dr_dt() * rise  # < 0: the warmer cells drop less
        return i, v + _CELLS * (cell - drop), rise

    return edit


def rewrite_battery(src: Path, dst: Path, edit: Edit) -> None:
    """Copy the bag ``src`` to ``dst`` with ``/battery/measured`` edited (current, voltage,
    the mean cell temperature and every thermistor)."""
    from motorace.io.bags import BagReader, BagWriter, stamp_ns
    from motorace.topics import BATTERY_MEASURED

    with BagReader(src) as reader:
        raws = list(reader.raw_messages())
    battery = [k for k, r in enumerate(raws) if r.topic == BATTERY_MEASURED.path]
    msgs = [raws[k].decode() for k in battery]
    t = np.array([stamp_ns(m) for m in msgs], dtype=float) * 1e-9
    current = -np.array([m.current for m in msgs], dtype=float)  # BatteryState: − discharging
    voltage = np.array([m.voltage for m in msgs], dtype=float)
    current, voltage, warming = edit(t - t[0], current, voltage)
    warming = np.broadcast_to(warming, t.shape)
    for m, a, b, w in zip(msgs, current, voltage, warming, strict=True):
        m.current, m.voltage = float(-a), float(b)
        m.temperature = float(m.temperature + w)
        m.cell_temperature = m.cell_temperature + np.float32(w)
    edited = dict(zip(battery, msgs, strict=True))
    with BagWriter(dst) as writer:
        for k, raw in enumerate(raws):
            if k in edited:
                writer.write(raw.topic, edited[k], raw.log_time_ns)
            else:
                writer.write_raw(raw)


CASES: dict[str, tuple[Edit, str, float]] = {
    # case: (edit, the cause it must be named as, its value)
    'series': (written_series(0.05), 'series_resistance_ohm', 0.05),
    'hysteresis': (written_hysteresis(0.072, 1.0), 'battery_hysteresis', 0.072),
    'current_offset': (written_offset(4.0), 'current_offset_a', 4.0),
}


def _cli(*args: str) -> dict:
    done = subprocess.run(
        [sys.executable, '-m', 'motorace', '--json', *args],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    return json.loads(done.stdout) if done.stdout.strip().startswith('{') else {}


def run(seeds: tuple[int, ...] = (31, 32), track: str = 'mugello', laps: int = 5) -> list[Figure]:
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            clean = Path(tmp) / f'clean{seed}.mcap'
            _cli('synth', '--track', track, '--laps', str(laps), '--seed', str(seed),
                 '--out', str(clean))  # fmt: skip
            for case, (edit, cause, value) in CASES.items():
                bag = Path(tmp) / f'{case}{seed}.mcap'
                rewrite_battery(clean, bag, edit)
                res = _cli('diagnose', '--log', str(bag), '--vehicle', 'tt2018', '--track', track)
                named = {d['cause']: d['parameters'][d['cause']] for d in res['diagnosis']}
                got = named.get(cause, float('nan'))
                ok = list(named) == [cause] and abs(got / value - 1.0) <= 0.2
                out.append(
                    Figure(
                        f'{case} seed {seed}: named {named or "nothing"}; written {value}',
                        100.0 * (got / value - 1.0),
                        '% error',
                        'only it, within ±20 %' + ('' if ok else ' (FAILED)'),
                    )
                )
    return out


if __name__ == '__main__':
    for f in run(tuple(int(s) for s in sys.argv[1:]) or (31, 32)):
        print(f'{f.name}: {f.value:.1f} {f.unit} [{f.goal}]')
