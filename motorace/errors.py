"""The one exception hierarchy of motorace.

Every error a user can cause (bad file, bad key, bad value, corrupt bag, unknown track)
is a :class:`MotoraceError`; the CLI turns it into a one-line message and exit code 2.
"""

from __future__ import annotations

__all__ = [
    'BagError',
    'ConfigError',
    'DataError',
    'ModelError',
    'MotoraceError',
    'OutputError',
    'TrackError',
    'UsageError',
]


class MotoraceError(Exception):
    """Base class of every error motorace raises on purpose."""


class UsageError(MotoraceError):
    """A command was called with arguments that do not make sense."""


class ConfigError(MotoraceError):
    """A parameter file or parameter value is invalid.

    Parameters
    ----------
    source
        File (or other origin) the value came from.
    key
        Dotted key path inside the source, e.g. ``chassis.mass_kg``.
    message
        What is wrong with it.
    """

    def __init__(self, source: str, key: str, message: str) -> None:
        self.source = source
        self.key = key
        self.message = message
        where = f'{source}: {key}' if key else source
        super().__init__(f'{where}: {message}')


class DataError(MotoraceError):
    """Measured or input data (logs, CSV, arrays) is malformed or inconsistent."""


class BagError(DataError):
    """A rosbag2 file is missing, truncated, corrupt or lacks a topic."""


class TrackError(DataError):
    """A track name is unknown or a track file cannot be turned into a path."""


class ModelError(MotoraceError):
    """A model was asked for something outside its domain (e.g. negative speed)."""


class OutputError(MotoraceError):
    """An output cannot be written (no permission, no space, it is an input, ...)."""
