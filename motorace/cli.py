"""``motorace <subcommand>``: the command-line interface.

Subcommands are the modules of :mod:`motorace.commands`, discovered at start-up, so a
new command is one new file. Each module defines ``NAME``, ``HELP``,
``add_arguments(parser)`` and ``run(args) -> dict`` (and optionally ``render(result) ->
str`` for human text); heavy imports stay inside ``run`` so ``--help`` is fast. A
sub-subcommand sets its own ``run``/``render`` with ``parser.set_defaults``.

``--json`` is accepted before the subcommand and after it (``motorace params show
--vehicle tt2018 --json``).

Exit codes:

- 0: success;
- 1: an internal error (a bug: traceback);
- 2: bad usage or bad input: one line on stderr naming the file, key, option or value, no
  traceback, nothing written;
- 3: the command ran and wrote its outputs, but its result violates a limit: a lap that ran
  the pack empty or over its cell temperature limit, an infeasible plan (``feasible: false``
  in the limits file), a replay whose track matched no GPS fix. The result mapping carries
  ``valid: false`` and ``violations`` (one line each, also printed on stderr). A result's
  ``warnings`` (e.g. ``simulate --torque-limits`` of a plan marked infeasible) are printed
  on stderr whatever the exit code;
- 130: interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import pkgutil
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from motorace import __version__, commands
from motorace.errors import MotoraceError

__all__ = ['EXIT_BAD_INPUT', 'EXIT_VIOLATED', 'build_parser', 'main', 'render_default']

EXIT_BAD_INPUT = 2
EXIT_VIOLATED = 3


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


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (the usage is one ``--help`` away)."""

    def error(self, message: str) -> NoReturn:
        command = self.prog.removeprefix('motorace').strip()
        where = f'{command}: ' if command else ''
        self.exit(EXIT_BAD_INPUT, f'motorace: error: {where}{message} (see {self.prog} --help)\n')


def _json_everywhere(parser: argparse.ArgumentParser) -> None:
    """Accept ``--json`` on every (sub-)subcommand too: users type it last."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                sub.add_argument(
                    '--json', action='store_true', default=argparse.SUPPRESS, help=_JSON_HELP
                )
                _json_everywhere(sub)


_JSON_HELP = 'print one JSON object on stdout (for scripts)'


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one subparser per module in :mod:`motorace.commands`."""
    parser = _Parser(
        prog='motorace',
        description='Electric race-motorcycle lap simulation and battery deployment.',
    )
    parser.add_argument('--version', action='version', version=f'motorace {__version__}')
    parser.add_argument('--json', action='store_true', help=_JSON_HELP)
    sub = parser.add_subparsers(title='subcommands', metavar='<subcommand>')
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith('_'):
            continue
        module = importlib.import_module(f'{commands.__name__}.{info.name}')
        cmd = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        cmd.set_defaults(
            _run=getattr(module, 'run', None), _render=getattr(module, 'render', None)
        )
        module.add_arguments(cmd)
    _json_everywhere(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version or a usage error (its line is printed)
        return int(exc.code or 0)
    run = getattr(args, '_run', None)
    if run is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        result = run(args)
    except MotoraceError as exc:
        print(f'motorace: error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print('motorace: interrupted', file=sys.stderr)
        return 130
    try:
        if args.json:
            json.dump(result, sys.stdout, indent=None, default=str)
            sys.stdout.write('\n')
        elif result is not None:
            render = args._render or render_default
            print(render(result))
        sys.stdout.flush()
    except BrokenPipeError:  # output piped into `head` etc.: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return _verdict(result)


def _verdict(result: Any) -> int:
    """0, or :data:`EXIT_VIOLATED` (each violation on stderr) for a ``valid: false`` result.

    A result's ``warnings`` (e.g. an input marked infeasible) go to stderr in any case.
    """
    if not isinstance(result, dict):
        return 0
    for line in result.get('warnings') or []:
        print(f'motorace: warning: {line}', file=sys.stderr)
    if result.get('valid', True):
        return 0
    for line in result.get('violations') or ['result flagged invalid']:
        print(f'motorace: warning: {line}', file=sys.stderr)
    return EXIT_VIOLATED
