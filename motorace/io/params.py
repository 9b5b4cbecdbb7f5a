"""Load vehicle files by name or path; every other kind: :func:`motorace.config.load_params`."""

from __future__ import annotations

from pathlib import Path

from motorace.config import load_params
from motorace.model.vehicle import Vehicle

__all__ = ['load_vehicle']


def load_vehicle(name_or_path: str | Path) -> Vehicle:
    """Load a vehicle by shipped name (``tt2018``, ``pphic2019``) or YAML path."""
    return load_params(Vehicle, 'vehicles', name_or_path)
