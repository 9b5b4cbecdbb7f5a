"""CLI subcommands, one module each (discovered by :mod:`motorace.cli`).

:func:`render_default` is the text of a result whose command has no ``render`` of its own
(and the body of some that have one).
"""

from __future__ import annotations

from typing import Any

__all__ = ['render_default']


def render_default(result: Any, indent: int = 0) -> str:
    """Human-readable ``key: value`` text of a nested result mapping."""
    pad = '  ' * indent
    if isinstance(result, dict):
        lines = []
        for key, value in result.items():
            if isinstance(value, dict):
                lines.append(f'{pad}{key}:')
                lines.append(render_default(value, indent + 1))
            else:
                lines.append(f'{pad}{key}: {value}')
        return '\n'.join(lines)
    return f'{pad}{result}'
