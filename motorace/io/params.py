"""Load vehicle files by name or path; every other kind: :func:`motorace.config.load_params`."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from motorace.config import load_params
from motorace.model.rider import RiderParams
from motorace.model.vehicle import Vehicle

__all__ = ['load_rider', 'load_vehicle']


def load_rider(name_or_path: str | Path) -> RiderParams:
    """Load a rider by shipped name (``params/riders/``: ``cautious``) or YAML path."""
    return load_params(RiderParams, 'riders', name_or_path)


def load_vehicle(name_or_path: str | Path, rider: str | Path | None = None) -> Vehicle:
    """Load a vehicle by shipped name (``tt2018``, ``pphic2019``) or YAML path.

    ``rider`` (a rider file, :func:`load_rider`) replaces the vehicle file's ``rider:``
    section (default: the section, or the full-effort rider without one).
    """
    vehicle = load_params(Vehicle, 'vehicles', name_or_path)
    if rider is None:
        return vehicle
    return dataclasses.replace(vehicle, rider=load_rider(rider))
