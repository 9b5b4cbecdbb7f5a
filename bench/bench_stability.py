"""Sharp (1971) stability: derivation of the linear model and eigenvalues over speed."""

from __future__ import annotations

import numpy as np

from bench import Figure, best_time


def run() -> list[Figure]:
    from motorace.config import load_params
    from motorace.model import stability as st

    params = load_params(st.StabilitySet, 'stability', 'tt2018').sharp71
    model = st.from_sharp71(params)
    lin = st.linearise(model)
    speeds = np.linspace(1.0, 70.0, 200)

    def derive_uncached() -> None:
        st.linearise.cache_clear()
        st.linearise(model)

    derive = best_time(derive_uncached, repeat=3)
    eig = best_time(lambda: np.linalg.eig(st.state_matrices(lin, speeds)), repeat=5)
    table = best_time(lambda: st.mode_table(lin, speeds), repeat=5)
    return [
        Figure(
            'stability: derive linear model (numeric Lagrangian)', derive * 1e3, 'ms', '< 500 ms'
        ),
        Figure('stability: eigenvalues at 200 speeds', eig * 1e3, 'ms', '< 500 ms'),
        Figure('stability: modes tracked, 1-70 m/s, 200 speeds', table * 1e3, 'ms', '< 500 ms'),
    ]
