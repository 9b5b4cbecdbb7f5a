"""``motorace dashboard``: the pit-wall page, live (ROS node) or for a finished session (bag)."""

from __future__ import annotations

import argparse
import threading
from typing import Any

from motorace.commands._args import integer, number

NAME = 'dashboard'
HELP = 'serve the pit-wall web page: live from the node suite, or a finished session (--bag)'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the dashboard options."""
    parser.add_argument('--bag', help='show a finished session from this rosbag2 (.mcap, .db3)')
    parser.add_argument(
        '--rate',
        type=number(gt=0.0, le=1000.0),
        help='with --bag: replay at this multiple of real time',
    )
    parser.add_argument('--host', default='127.0.0.1', help='bind address (default 127.0.0.1)')
    parser.add_argument(
        '--port', type=integer(ge=0, le=65535), default=8080, help='HTTP port (0: any free port)'
    )
    parser.add_argument('--track', default='', help='track name or file for the map')
    parser.add_argument('--plan', default='', help='plan file with the straights (start_m, end_m)')
    parser.add_argument(
        '--stale-after',
        type=number(gt=0.0, le=3600.0),
        default=1.5,
        help='staleness threshold [s]',
    )
    parser.add_argument(
        '--update-rate', type=number(gt=0.0, le=100.0), default=10.0, help='push rate [Hz]'
    )
    parser.add_argument(
        '--foxglove', action='store_true', help='also stream the topics to the Foxglove app'
    )
    parser.add_argument(
        '--foxglove-port', type=integer(ge=0, le=65535), default=8765, help='Foxglove port'
    )
    parser.add_argument(
        '--duration',
        type=number(gt=0.0),
        help='with --bag: stop after this many seconds (default: until Ctrl-C)',
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Serve until Ctrl-C (or ``--duration``); returns what was served."""
    if args.bag is None:
        return _live(args)
    if args.foxglove:
        from motorace.errors import UsageError

        raise UsageError('--foxglove is for live topics; open the bag in Foxglove directly')
    from motorace.dashboard.server import ServerConfig
    from motorace.dashboard.session import BagSession, build_state, start_server

    state = build_state(
        stale_after_s=args.stale_after, history_s=1e9, track=args.track, plan_file=args.plan
    )
    session = BagSession(path=args.bag, state=state, rate=args.rate)
    config = ServerConfig(host=args.host, port=args.port, rate_hz=args.update_rate)
    server = start_server(state, session.clock, config, mode='bag')
    print(f'motorace dashboard: {args.bag} at {server.url}', flush=True)
    try:
        threading.Event().wait(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return {'url': server.url, **session.summary()}


def _live(args: argparse.Namespace) -> dict[str, Any]:
    from motorace.errors import UsageError
    from motorace.nodes.dashboard import main

    if args.rate is not None or args.duration is not None:
        raise UsageError('--rate and --duration need --bag')
    ros_args = {
        'host': args.host,
        'port': args.port,
        'track': args.track,
        'plan_file': args.plan,
        'stale_after_s': args.stale_after,
        'update_rate_hz': args.update_rate,
        'foxglove': str(args.foxglove).lower(),
        'foxglove_port': args.foxglove_port,
    }
    argv = ['dashboard', '--ros-args']
    for key, value in ros_args.items():
        text = repr(value) if isinstance(value, str) and key != 'foxglove' else value
        argv += ['-p', f'{key}:={text}']
    code = main(argv)
    return {'exit_code': code}
