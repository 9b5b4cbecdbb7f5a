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

Outputs: the options in :data:`OUTPUT_OPTIONS` (``--out``, ``--report``, ``--plot``, ...)
name outputs, checked before the command runs (:func:`motorace.atomic.check_outputs`): a
directory that cannot be written, an existing ``--out`` without ``--force``, or an output
that is, is inside, or contains an input (:data:`INPUT_OPTIONS`) is refused with exit 2
before any work. An ``OSError`` on a named file that still escapes a command (permission,
missing or full disk, ...) is one line and exit 2 too.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import json
import os
import pkgutil
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from motorace import __version__, commands
from motorace.errors import MotoraceError

__all__ = [
    'EXIT_BAD_INPUT',
    'EXIT_VIOLATED',
    'INPUT_OPTIONS',
    'OUTPUT_OPTIONS',
    'build_parser',
    'main',
]

EXIT_BAD_INPUT = 2
EXIT_VIOLATED = 3

OUTPUT_OPTIONS = ('out', 'report', 'plot', 'truth', 'extend', 'fit_vehicle')
"""Argument names that are output paths, in every command."""

INPUT_OPTIONS = (
    'log', 'file', 'pulse', 'test', 'cycle', 'map', 'study', 'sensors', 'torque_limits',
    'demand_map', 'params_file', 'bag', 'plan', 'reference',
)  # fmt: skip
"""Argument names that are input paths (a name that is no existing path is no input)."""

_USER_ERRNOS = frozenset(
    {
        errno.EACCES, errno.EPERM, errno.ENOENT, errno.ENOTDIR, errno.EISDIR, errno.EROFS,
        errno.ENOSPC, errno.EDQUOT, errno.EEXIST, errno.ENAMETOOLONG, errno.ELOOP,
        errno.ENOTEMPTY,
    }
)  # fmt: skip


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


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse unwritable outputs and outputs that are inputs before the command runs."""
    from motorace.atomic import check_outputs

    outputs = {f'--{name.replace("_", "-")}': getattr(args, name, None) for name in OUTPUT_OPTIONS}
    inputs: list[Any] = []
    for name in (*INPUT_OPTIONS, 'vehicle', 'track'):
        value = getattr(args, name, None)
        inputs.extend(value if isinstance(value, list) else [value])
    inputs = [v for v in inputs if isinstance(v, str) and v and os.path.exists(v)]
    if 'force' in args and getattr(args, 'out', None) is not None:  # refused without --force
        check_outputs({'--out': args.out}, overwrite=args.force)
    check_outputs(outputs, inputs)


def _os_error(exc: OSError) -> str | None:
    """One line for an OSError a user causes (on a named file, or a full disk), else None."""
    if exc.errno not in _USER_ERRNOS:
        return None
    if exc.filename is None:
        return exc.strerror if exc.errno in (errno.ENOSPC, errno.EDQUOT) else None
    return f'{exc.filename}: {exc.strerror or exc}'


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code (130 and one line when interrupted)."""
    try:
        return _main(argv)
    except KeyboardInterrupt:  # at any point: parsing, the command, printing its result
        pass
    except Exception as exc:  # e.g. a RuntimeError raised for an interrupted class creation
        if not _caused_by_interrupt(exc):
            raise
    print('motorace: interrupted', file=sys.stderr)
    return 130


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether a Ctrl-C is the cause (or context) of ``exc``."""
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return True
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return False


def _main(argv: Sequence[str] | None) -> int:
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
        _check_outputs(args)
        result = run(args)
    except MotoraceError as exc:
        print(f'motorace: error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        line = _os_error(exc)
        if line is None:
            raise
        print(f'motorace: error: {line}', file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        if args.json:
            json.dump(result, sys.stdout, indent=None, default=str)
            sys.stdout.write('\n')
        elif result is not None:
            render = args._render or commands.render_default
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
