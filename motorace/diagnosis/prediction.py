"""One compared channel: measured and predicted values on the log grid."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ['Prediction']

Array = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class Prediction:
    """Measured and predicted values of one channel on the log grid (NaN = not compared)."""

    measured: Array
    predicted: Array

    @property
    def mask(self) -> NDArray[np.bool_]:
        """Samples where both are finite."""
        return np.isfinite(self.measured) & np.isfinite(self.predicted)

    @property
    def residual(self) -> Array:
        """``measured − predicted`` (NaN where not compared)."""
        return self.measured - self.predicted
