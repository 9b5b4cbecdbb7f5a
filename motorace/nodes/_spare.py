"""A warm spare of a node: imported, off the ROS graph, started by one line on stdin.

``python -m motorace.nodes._spare <node> [--ros-args ...]`` imports
``motorace.nodes.<node>`` (the bulk of a node's start-up time) and waits. ``go`` on stdin
runs the node's ``main`` with the given arguments, as its executable would; end of input
(the supervisor stopped or died) exits quietly. ``motorace run`` keeps one for the planner,
so a killed planner's successor publishes the persisted plan without a cold start.
"""

from __future__ import annotations

import importlib
import sys

__all__ = ['main']


def main(argv: list[str] | None = None) -> int:
    """Import the node, wait for ``go``, run it (see the module docstring)."""
    name, *rest = sys.argv[1:] if argv is None else argv
    try:
        module = importlib.import_module(f'motorace.nodes.{name}')
        if sys.stdin.readline().strip() != 'go':
            return 0
    except KeyboardInterrupt:  # stopped while waiting: nothing ran, nothing to say
        return 0
    sys.argv = [name, *rest]
    return int(module.main() or 0)


if __name__ == '__main__':
    raise SystemExit(main())
