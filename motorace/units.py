"""Unit constants shared by every layer (imports nothing).

Time is integer nanoseconds throughout motorace (stamps, bag times); ``NS_PER_S`` converts
it to and from seconds: ``t_s = t_ns / NS_PER_S``, ``t_ns = round(t_s * NS_PER_S)``, and a
ROS ``Time`` is ``(t_ns // NS_PER_S, t_ns % NS_PER_S)``.
"""

from __future__ import annotations

__all__ = ['NS_PER_S']

NS_PER_S = 1_000_000_000
"""Nanoseconds per second (an int: integer stamps stay exact under ``//`` and ``%``)."""
