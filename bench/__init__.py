"""Benchmarks: each ``bench/bench_*.py`` defines ``run() -> list[Figure]``."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

__all__ = ['Figure', 'best_time']

TEST_HELPERS = Path(__file__).parents[1] / 'test' / 'unit'
"""The tests' data helpers (``session_synth``: a synthetic input session), which the
benchmarks feed too: importable as top-level modules, as in the tests."""
if str(TEST_HELPERS) not in sys.path:
    sys.path.append(str(TEST_HELPERS))


@dataclass(frozen=True)
class Figure:
    """One measured figure with its goal (goal text such as '< 2 s')."""

    name: str
    value: float
    unit: str
    goal: str


def best_time(func: Callable[[], object], repeat: int = 5, number: int = 1) -> float:
    """Best wall time of ``number`` calls over ``repeat`` tries, in seconds per call."""
    best = float('inf')
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            func()
        best = min(best, (time.perf_counter() - start) / number)
    return best
