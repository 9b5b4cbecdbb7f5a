"""``motorace run``: start the node pipeline without ``ros2 launch``.

By default every node is its own process (the executables ``ros2 run`` would start), so a
node can be killed and restarted without the others noticing; a node that dies (killed, or
an unexpected exit code) is started again at once, and after 0.5, 1.5, 3.5 ... s while it
keeps dying within 10 s of its start, up to ``--max-restarts`` times in a row; the planner
is replaced by its warm spare (:mod:`motorace.nodes._spare`), without a cold start.
``--single-process`` runs all of them in one process on a multi-threaded executor (lower
latency, one log). With ``--bag`` a ``bag_player`` replays the log at ``--rate`` and every
node runs on sim time; the player waits (up to 10 s) until the nodes subscribe, and the
pipeline stops when the bag ends. Node parameters beyond vehicle and track:
``--params-file`` (one YAML with a section per node, as ``params/nodes/<node>.yaml``).

- Namespace: ``--namespace /bike2`` starts every node (and the player) under ``/bike2``
  (``-r __ns:=/bike2``): its topics are ``/bike2/battery/measured``, ... and its sim time
  ``/bike2/clock`` (``-r /clock:=/bike2/clock``), so pipelines of several bikes run side by
  side; ``/diagnostics`` stays global (:mod:`motorace.topics`). Default ``/``: the topics
  of the contract as they are.

- Course: ``--track``; without it, with ``--bag``, the shipped course the bag's GPS fixes lie
  on (:mod:`motorace.io.track_match`), else ``isle_of_man_tt``; a line on stderr says which
  and why, and a warning when an explicit ``--track`` is not the bag's.
- State: the planner persists its current plan in ``--state-dir`` (default
  ``$XDG_STATE_HOME/motorace``, i.e. ``~/.local/state/motorace``; ``--state-dir ''`` turns it
  off), so a restarted planner republishes it at once.
- Status: every ``--status-every`` s one line per node on stderr (state, pid, uptime,
  restarts, its last ``/diagnostics`` status); the result (stdout, ``--json``) is the summary.
- Stopping: SIGINT (Ctrl-C), SIGTERM or SIGHUP stop the nodes (SIGTERM to each node's
  process group, SIGKILL after ``--stop-timeout``; a second Ctrl-C kills at once) and wait
  for them; nodes are also SIGTERMed if ``motorace run`` itself is killed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from motorace import interrupts
from motorace.nodes import PIPELINE

NAME = 'run'
HELP = 'start the node pipeline (separate processes or one process)'
PLAYER_WAIT_S = 10.0
DEFAULT_TRACK = 'isle_of_man_tt'
PLAN_FILE = 'current_plan.yaml'


def default_state_dir() -> Path:
    """``$XDG_STATE_HOME/motorace`` (default ``~/.local/state/motorace``)."""
    base = os.environ.get('XDG_STATE_HOME') or Path.home() / '.local' / 'state'
    return Path(base) / 'motorace'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``motorace run``."""
    parser.add_argument('--vehicle', default='tt2018', help='vehicle name or YAML path')
    parser.add_argument(
        '--track', help=f"track name or file (default: the bag's course, else {DEFAULT_TRACK})"
    )
    parser.add_argument('--bag', help='replay this rosbag2 (MCAP/sqlite3) as the input')
    parser.add_argument('--rate', type=float, default=1.0, help='replay speed (× real time)')
    parser.add_argument(
        '--nodes', default=','.join(PIPELINE), help='comma-separated executables to start'
    )
    parser.add_argument('--params-file', help='ROS parameter YAML passed to every node')
    parser.add_argument(
        '--namespace', default='/', help='ROS namespace of the whole pipeline (e.g. /bike2)'
    )
    parser.add_argument('--duration', type=float, help='stop after this many seconds')
    parser.add_argument(
        '--single-process', action='store_true', help='all nodes in one multi-threaded process'
    )
    parser.add_argument(
        '--state-dir',
        help="where the planner persists its plan (default $XDG_STATE_HOME/motorace; '' off)",
    )
    parser.add_argument(
        '--status-every', type=float, default=5.0, help='status lines every S s (0: none)'
    )
    parser.add_argument(
        '--max-restarts', type=int, default=5, help='respawns of a crash-looping node (0: none)'
    )
    parser.add_argument(
        '--stop-timeout', type=float, default=10.0, help='wait S s for the nodes, then kill'
    )


def _note(text: str) -> None:
    print(f'motorace run: {text}', file=sys.stderr, flush=True)


@dataclass(frozen=True)
class Setup:
    """What the nodes are started with: the course (and why), the persisted plan."""

    nodes: tuple[str, ...]
    track: str
    track_source: str  # 'given', 'bag' or 'default'
    plan_file: Path | None


def _check(args: argparse.Namespace) -> list[str]:
    from motorace.errors import UsageError
    from motorace.topics import check_namespace

    nodes = [n for n in args.nodes.split(',') if n]
    known = {*PIPELINE, 'virtual_bike', 'dashboard'}
    unknown = sorted(set(nodes) - known)
    if unknown:
        raise UsageError(f'--nodes: unknown node(s) {unknown} (known: {sorted(known)})')
    try:
        check_namespace(args.namespace)
    except UsageError as exc:
        raise UsageError(f'--namespace: {exc}') from None
    if args.bag and not Path(args.bag).exists():
        raise UsageError(f'--bag: {args.bag}: no such file or directory')
    for key in ('rate', 'stop_timeout'):
        if not getattr(args, key) > 0:
            raise UsageError(f'--{key.replace("_", "-")}: must be > 0, got {getattr(args, key)}')
    if not args.status_every >= 0 or args.max_restarts < 0:
        raise UsageError('--status-every and --max-restarts must be >= 0')
    return nodes


def _course(args: argparse.Namespace) -> tuple[str, str]:
    """The track key and where it came from; notes on stderr (module docstring)."""
    from motorace.errors import MotoraceError

    if not args.bag:
        return (args.track, 'given') if args.track else (DEFAULT_TRACK, 'default')
    from motorace.io.track_match import MIN_SHARE, bag_fixes, match_course, share_on_track
    from motorace.io.tracks import load_track

    try:
        lat, lon = bag_fixes(args.bag)
    except MotoraceError as exc:
        if not args.track:
            _note(f'course {DEFAULT_TRACK} (the default: {exc}; set --track)')
        return (args.track, 'given') if args.track else (DEFAULT_TRACK, 'default')
    match = match_course(lat, lon)
    where = f'{match.track} ({match.share:.0%} of them)' if match else 'no shipped course'
    if args.track:
        share = share_on_track(load_track(args.track), lat, lon)
        if share < MIN_SHARE:
            _note(
                f"warning: --track {args.track}: {share:.0%} of the bag's {lat.size} GPS "
                f'fixes lie on it; they lie on {where}'
            )
        return args.track, 'given'
    if match is None:
        _note(f"course {DEFAULT_TRACK} (the default: the bag's GPS fixes lie on {where})")
        return DEFAULT_TRACK, 'default'
    _note(f'course {match.track} (from the bag: {match.share:.0%} of {lat.size} GPS fixes)')
    return match.track, 'bag'


def _plan_file(args: argparse.Namespace) -> Path | None:
    """The planner's persisted plan in the state directory (created), or None (off)."""
    if args.state_dir == '':
        return None
    state = Path(args.state_dir).expanduser() if args.state_dir else default_state_dir()
    try:
        state.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _note(f'warning: --state-dir {state}: {exc.strerror or exc}; the plan is not persisted')
        return None
    return state.resolve() / PLAN_FILE


def _ros_args(args: argparse.Namespace, setup: Setup, node: str | None = None) -> list[str]:
    """The ``--ros-args`` of ``node`` (None: of every node in one process)."""
    out = ['--ros-args', '-p', f'vehicle:={args.vehicle}', '-p', f'track:={setup.track}']
    if setup.plan_file is not None and node in (None, 'deployment_planner'):
        out += ['-p', f'deployment_planner:plan_file:={setup.plan_file}']
    if args.bag or 'virtual_bike' in setup.nodes:  # both drive /clock
        out += ['-p', 'use_sim_time:=true']
    if args.params_file:  # after the defaults above: its values win
        out += ['--params-file', args.params_file]
    if args.namespace != '/':
        from motorace.topics import CLOCK

        out += [
            '-r',
            f'__ns:={args.namespace}',
            '-r',
            f'{CLOCK.name}:={args.namespace}{CLOCK.name}',
        ]
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Start the nodes and wait for the bag to end, ``--duration`` or a signal."""
    nodes = tuple(_check(args))
    track, source = _course(args)
    setup = Setup(nodes=nodes, track=track, track_source=source, plan_file=_plan_file(args))
    if setup.plan_file is not None and 'deployment_planner' in nodes:
        _note(f'plan persisted in {setup.plan_file}')
    run_mode = _run_single if args.single_process else _run_processes
    result = run_mode(args, setup)
    return {
        'mode': result.pop('mode'),
        'track': track,
        'track_source': source,
        'plan_file': str(setup.plan_file) if setup.plan_file else None,
        **result,
    }


def render(result: dict[str, Any]) -> str:
    """The final summary: course, plan file, what stopped the run, one line per node."""
    from motorace.processes import exit_text

    lines = [
        f'course {result["track"]} ({result["track_source"]}), plan file '
        f'{result["plan_file"] or "none"}, stopped by {result["stopped_by"]}'
        + (f' after {result["elapsed_s"]} s' if 'elapsed_s' in result else '')
    ]
    codes = result.get('exit_codes') or dict.fromkeys(result.get('nodes', []))
    width = max((len(name) for name in codes), default=0)
    for name, code in codes.items():
        restarts = result.get('restarts', {}).get(name, 0)
        state = 'in one process' if result['mode'] == 'single-process' else exit_text(code)
        extra = f', {restarts} restart(s)' if restarts else ''
        lines.append(f'  {name:<{width}}  {state}{extra}')
    return '\n'.join(lines)


def _player_args(args: argparse.Namespace) -> list[str]:
    # the nodes subscribe once loaded: play from the first message when they are up
    wait = ['-p', f'wait_for_subscribers_s:={PLAYER_WAIT_S}']
    return ['-p', f'bag_path:={args.bag}', '-p', f'rate:={args.rate}', *wait]


def _run_processes(args: argparse.Namespace, setup: Setup) -> dict[str, Any]:
    from motorace.nodes.dds import clean_shared_memory
    from motorace.nodes.watch import DiagnosticsWatch
    from motorace.processes import Child, Supervisor, stop_requests

    bindir = Path(sys.executable).parent
    children = [Child(name, [str(bindir / name), *_ros_args(args, setup, name)])
                for name in setup.nodes]  # fmt: skip
    for child in children:  # the planner's successor must publish the plan at once
        if child.name == 'deployment_planner' and args.max_restarts:
            spare = [sys.executable, '-m', 'motorace.nodes._spare', child.name]
            child.spare = [*spare, *child.argv[1:]]
    if args.bag:
        player = [str(bindir / 'bag_player'), *_ros_args(args, setup, ''), *_player_args(args)]
        children.append(Child('bag_player', player, respawn=False))
    sup = Supervisor(children, max_restarts=args.max_restarts)
    clean_shared_memory()  # a killed earlier run's zombie ports would hang the nodes' start
    watch = DiagnosticsWatch()
    try:
        with stop_requests() as stop:
            sup.start()
            pids = (f'{c.name} ({c.proc.pid if c.proc else "-"})' for c in children)
            _note(f'started {", ".join(pids)}')
            try:
                reason = _supervise(args, sup, stop, watch)
            finally:  # also after a bug: never leave a node running
                sup.stop(args.stop_timeout, hurry=lambda: stop().hurry)
    finally:
        watch.close()
    return {
        'mode': 'processes',
        'stopped_by': reason,
        'elapsed_s': round(time.monotonic() - sup.t0, 1),
        'exit_codes': sup.codes(),
        'restarts': {c.name: c.restarts for c in children},
    }


def _supervise(args: argparse.Namespace, sup: Any, stop: Any, watch: Any) -> str:
    """Respawn, print status, until a signal, the bag's end, ``--duration`` or no node left."""
    end = sup.t0 + args.duration if args.duration else float('inf')
    every = args.status_every
    next_status = sup.t0 + every
    while True:
        request = stop()
        if request.signal:
            live = sum(sup.running(c.name) for c in sup.children)
            _note(f'{request.signal}: stopping {live} node(s) (up to {args.stop_timeout:g} s)')
            return request.signal
        for line in sup.poll():
            _note(line)
        now = time.monotonic()
        if now >= end:
            return 'duration'
        if args.bag and not sup.running('bag_player'):
            return 'bag end'
        if not sup.running():
            return 'every node exited'
        if every and now >= next_status:
            next_status = now + every
            for line in sup.status_lines(watch.detail):
                print(f'[{now - sup.t0:7.1f} s] {line}', file=sys.stderr, flush=True)
        watch.wait(0.05)


def _run_single(args: argparse.Namespace, setup: Setup) -> dict[str, Any]:
    import importlib

    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

    ros = _ros_args(args, setup)
    if args.bag:
        ros += _player_args(args)
    executor = None
    created = []
    started = []
    reason = 'every node exited'
    try:
        names = [*setup.nodes, 'bag_player'] if args.bag else list(setup.nodes)
        with interrupts.held():  # Ctrl-C once DDS is up (its threads never see it)
            rclpy.init(args=['motorace', *ros])
            executor = MultiThreadedExecutor()
            for name in names:
                node = importlib.import_module(f'motorace.nodes.{name}').create_node()
                created.append(node)
                started.append(node.get_name())
                executor.add_node(node)
        _note(f'started {", ".join(started)} in one process ({os.getpid()})')
        end = time.monotonic() + args.duration if args.duration else float('inf')
        while rclpy.ok() and time.monotonic() < end:
            try:
                executor.spin_once(timeout_sec=0.1)
            except Exception:  # the bag_player ends the context while callbacks run
                if rclpy.ok():
                    raise
        reason = 'duration' if rclpy.ok() else 'shutdown'
    except (KeyboardInterrupt, ExternalShutdownException):
        reason = 'SIGINT'
        _note('SIGINT: stopping')
    finally:
        if executor is not None:
            executor.shutdown()
        for node in created:
            node.destroy_node()
        rclpy.try_shutdown()
    return {'mode': 'single-process', 'stopped_by': reason, 'nodes': started}
