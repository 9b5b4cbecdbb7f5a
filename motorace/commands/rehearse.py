"""``motorace rehearse``: race day, closed loop — the virtual bike ridden by the node suite.

Starts the pipeline nodes (``telemetry``, ``battery_estimator``, ``lap_predictor``,
``deployment_planner``; separate processes on sim time) and the ``virtual_bike``, which rides
at ``--rate`` × real time, publishes the input topics and ``/clock`` and obeys
``/strategy/torque_limit``. The planner gets the per-lap energy target
``initial SOC × pack energy × terminal share × (1 − reserve) / laps`` (the terminal share
of the stored energy, from a flat-out lap) and the pack's temperature limit. The
bike waits at the start line for the planner's first plan. Every topic is recorded into
``--out`` (receive time = sim time); at the end the replay report is written into
``--report`` (:mod:`motorace.replay`) and the laps are printed with their time, energy and
peak temperature, checked against the energy and temperature limits. Outputs go only where
asked: with neither ``--out`` nor ``--report``, both go into a new run directory
``rehearsal_YYYY_MM_DD-HH_MM_SS/`` (``rehearsal.mcap``, ``report/``; as ``ros2 bag record``
names its bags), printed when the rehearsal starts; with only one of them, only that one is
written. Both are written atomically: Ctrl-C stops the nodes, discards the recording and
exits 130, leaving no bag or report (and no empty run directory). ``--unlimited`` leaves
the planner out (a rider without limits), for comparison. ``--rider`` (a rider file, as
``simulate --rider``: ``params/riders/``) replaces the vehicle file's ``rider:`` for the
whole loop: the vehicle with that rider is written into the run's work directory and every
part (the virtual bike, the planner, the lap predictor; in process, the same cores) loads it.

Two engines give the same race (``--engine``): ``dds`` (default) runs the real node
processes over DDS with sim time paced by the bike (lock-step: ``/clock`` waits while the
pipeline's ``/lap/progress``, ``/battery/state`` or ``/imu/cog`` trails the bike's inputs by
more than ``--lockstep-lag``; ``--pacing free`` rides on the wall clock alone, as before);
``inprocess`` runs the same cores in this process without DDS, as fast as the CPU allows,
deterministic for a seed (:mod:`motorace.closedloop`; ``--rate`` there only sets the sensor
rates, as it does for the DDS bike: IMU 400 Hz and BMS 50 Hz at ``--rate 1``, 50 and 20 Hz
at 20). Both write the same bag topics, summary and report. Every rehearsal measures its
pipeline lag (p50/p99/max per topic in sim seconds: over DDS as the bike sees it, how long
the oldest unanswered input has been out, at every tick; in the bag, each derived message's
recorded time minus its input's, :mod:`motorace.closedloop.lag`) and is **invalid**
(``valid: false``, a banner in the report, exit 3) when the p99 lag of a topic the planner
acts on exceeds ``--max-lag`` (0.5 s): its re-plans acted on a stale state.

The topics carry motor torque limits only, while the ``temperature`` and ``combined``
strategies (thesis 7.1.2) also set per-straight speed limits and a global power cap. By
default (``--obey plan``) the bike therefore rides by the planner's plan file (rewritten after
every plan, as a motor controller would be loaded with it) at its own position; ``--obey
limit`` obeys the live ``/strategy/torque_limit`` alone.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from motorace.commands._args import (
    CELL_TEMP_C,
    add_conditions,
    add_rider,
    conditions_of,
    integer,
    number,
)
from motorace.nodes import PIPELINE
from motorace.processes import spawn, stop_processes
from motorace.topics import LAP_PROGRESS

NAME = 'rehearse'
HELP = 'closed-loop race rehearsal: virtual bike + node suite, bag and replay report'

__all__ = ['HELP', 'NAME', 'add_arguments', 'render', 'run']

#: Wall seconds the lock-stepped bike waits for a silent pipeline before riding past it: a
#: re-plan of the whole lap (the planner rebased on the pack as measured) on a loaded CPU
#: takes tens of seconds, and sim time must wait for it to give the load-free answer.
LOCKSTEP_TIMEOUT_S = 60.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``motorace rehearse``."""
    parser.add_argument('--vehicle', default='tt2018', help='vehicle name or YAML path')
    parser.add_argument('--track', default='isle_of_man_tt', help='closed course name or file')
    parser.add_argument(
        '--laps', type=integer(ge=1, le=100), default=1, help='race distance in laps'
    )
    parser.add_argument(
        '--rate', type=number(gt=0.0, le=1000.0), default=20.0, help='sim time × real time'
    )
    parser.add_argument('--seed', type=integer(ge=0), default=0, help='rider and sensor seed')
    parser.add_argument(
        '--effect', action='append', default=[], metavar='NAME=VALUE', help='hidden effect'
    )
    parser.add_argument(
        '--strategy', default='combined', help='planner strategy (combined: energy and heat)'
    )
    parser.add_argument(
        '--soc', type=number(gt=0.0, le=1.0), default=1.0, help='SOC at the start (0–1)'
    )
    parser.add_argument('--cell-temp', type=CELL_TEMP_C, default=25.0, help='cell °C at the start')
    parser.add_argument(
        '--reserve',
        type=number(ge=0.0, lt=0.5),
        default=0.05,
        help='energy kept back (fraction of the start)',
    )
    parser.add_argument(
        '--imu-rate',
        type=number(ge=10.0, le=1000.0),
        help='IMU rate [Hz] (default 400 up to --rate 2, then 800/rate, at least 50: the '
        'Python nodes keep up with about 1000 IMU messages per wall second)',
    )
    parser.add_argument(
        '--obey',
        choices=('plan', 'limit'),
        default='plan',
        help="the bike applies the planner's plan file by its own position (plan: torque and "
        'speed limits, power cap), or the live /strategy/torque_limit (limit: torque only, '
        'its pipeline lag scales with --rate)',
    )
    parser.add_argument('--unlimited', action='store_true', help='no planner: ride flat out')
    parser.add_argument(
        '--engine',
        choices=('dds', 'inprocess'),
        default='dds',
        help='dds: the node processes over DDS; inprocess: the same cores in this process, '
        'no DDS, as fast as the CPU allows (deterministic)',
    )
    parser.add_argument(
        '--max-lag',
        type=number(gt=0.0, le=60.0),
        help='p99 pipeline lag [sim s] above which the run is invalid, exit 3 (default 0.5: '
        'motorace.closedloop.lag.DEFAULT_MAX_LAG_S)',
    )
    parser.add_argument(
        '--pacing',
        choices=('lockstep', 'free'),
        default='lockstep',
        help='dds: sim time waits for the pipeline (lockstep) or follows the wall clock (free)',
    )
    parser.add_argument(
        '--lockstep-lag',
        type=number(gt=0.0, le=5.0),
        default=0.2,
        help='dds lockstep: hold /clock while the pipeline trails the inputs by more [sim s]',
    )
    parser.add_argument(
        '--out', help='bag of every topic (default: in a new run directory, see --report)'
    )
    parser.add_argument(
        '--report',
        help='replay report directory (with neither --out nor --report: both go into a new '
        'run directory rehearsal_<date>-<time>/)',
    )
    parser.add_argument('--force', action='store_true', help='overwrite an existing --out')
    add_conditions(parser)
    add_rider(parser, 'the rider of the virtual bike, the planner and the lap predictor')
    parser.add_argument(
        '--timeout',
        type=number(gt=0.0),
        help='wall seconds before giving up (default: 3 × the race at --rate, with lock-step '
        'at real time, + 300)',
    )


def _check(args: argparse.Namespace) -> None:
    from motorace.closedloop.lag import DEFAULT_MAX_LAG_S
    from motorace.model.effects import parse_effects

    parse_effects(args.effect)
    if args.max_lag is None:
        args.max_lag = DEFAULT_MAX_LAG_S


def _spec(args: argparse.Namespace, energy: float | None = None) -> Any:
    """The :class:`~motorace.closedloop.spec.LoopSpec` of these options."""
    from motorace.closedloop import LoopSpec

    imu_hz, bms_hz = _rates(args)
    return LoopSpec(
        vehicle=getattr(args, 'vehicle_file', args.vehicle),
        track=args.track,
        laps=args.laps,
        seed=args.seed,
        effects=tuple(args.effect),
        strategy=None if args.unlimited else args.strategy,
        initial_soc=args.soc,
        initial_cell_temp_c=args.cell_temp,
        reserve=args.reserve,
        energy_kwh=energy,
        obey=args.obey,
        imu_rate_hz=imu_hz,
        battery_rate_hz=bms_hz,
        conditions=conditions_of(args),
    )


def _rates(args: argparse.Namespace) -> tuple[float, float]:
    """IMU and BMS/motor rates [Hz]: the Python nodes take ~1000 messages per wall second."""
    imu_hz = args.imu_rate or min(400.0, max(50.0, 800.0 / args.rate))
    bms_hz = min(50.0, max(10.0, 400.0 / args.rate))  # BMS/motor: ≤ 400 messages per wall s
    return float(imu_hz), float(bms_hz)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Start the suite and the bike, record, wait for the race to end, report."""
    _check(args)
    from motorace.closedloop import energy_target_kwh
    from motorace.io.params import load_vehicle
    from motorace.io.tracks import load_track
    from motorace.nodes.recorder import recording
    from motorace.topics import LIVE, SYNTH, type_map

    vehicle = load_vehicle(args.vehicle, args.rider)
    track = load_track(args.track)
    energy = energy_target_kwh(vehicle, track, _spec(args))
    if args.engine == 'inprocess':
        return _inprocess(args, vehicle, track, energy)
    nodes = [n for n in PIPELINE if not (args.unlimited and n == 'deployment_planner')]
    bindir = Path(sys.executable).parent
    # lock-step: --rate is an upper bound, a loaded machine rides slower (time for real time)
    pace = min(args.rate, 1.0) if args.pacing == 'lockstep' else args.rate
    race_wall = args.laps * track.length_m / 40.0 / pace
    timeout = args.timeout or 3.0 * race_wall + 300.0
    procs: dict[str, subprocess.Popen] = {}
    timed_out = False
    topics = type_map((*SYNTH, *LIVE))
    with contextlib.ExitStack() as stack:
        work = Path(tempfile.mkdtemp(prefix='rehearse-'))
        stack.callback(shutil.rmtree, work, ignore_errors=True)
        args = _with_rider(_outputs(args, work, stack), vehicle, work)
        node_args, bike_args = _ros_args(args, energy, work)
        with recording(args.bag, topics, name='rehearsal', overwrite=args.force) as recorder:
            try:
                # own process groups: Ctrl-C reaches the nodes once, from stop_processes;
                # SIGTERMed if rehearse itself is killed (no node outlives it)
                for name in nodes:
                    cmd = [str(bindir / name), *node_args]
                    procs[name] = spawn(cmd)
                time.sleep(1.0)
                bike_cmd = [str(bindir / 'virtual_bike'), *bike_args]
                procs['virtual_bike'] = spawn(bike_cmd)
                end = time.monotonic() + timeout
                while procs['virtual_bike'].poll() is None:
                    if time.monotonic() > end:
                        timed_out = True
                        break
                    time.sleep(0.2)
            finally:  # Ctrl-C: the nodes stopped, the recording discarded, exit 130
                stop_processes(procs)
        bike = _bike_summary(work / 'summary.json', procs, timed_out)
        codes = {name: p.returncode for name, p in procs.items()}
        return _result(args, vehicle, track, bike, codes, recorder.count)


def _inprocess(args: argparse.Namespace, vehicle: Any, track: Any, energy: float) -> dict:
    """The same race through :func:`motorace.closedloop.run_closed_loop`; bag and report."""
    from motorace.closedloop import run_closed_loop

    with contextlib.ExitStack() as stack:
        work = Path(tempfile.mkdtemp(prefix='rehearse-'))
        stack.callback(shutil.rmtree, work, ignore_errors=True)
        args = _with_rider(_outputs(args, work, stack), vehicle, work)
        loop = run_closed_loop(_spec(args, energy), bag=args.bag, overwrite=args.force)
        result = _result(args, vehicle, track, loop.bike_summary(), {}, loop.messages)
        return result | {'wall_s': round(loop.wall_s, 2), 'planner_replans': loop.planner_replans}


def _bike_summary(path: Path, procs: dict, timed_out: bool) -> dict[str, Any]:
    """The virtual bike's summary, or the one-line reason there is none."""
    from motorace.errors import DataError

    if not path.is_file():
        codes = {name: p.returncode for name, p in procs.items()}
        raise DataError(
            f'rehearsal did not finish ({"timed out" if timed_out else "virtual_bike failed"}; '
            f'exit codes {codes})'
        )
    return json.loads(path.read_text(encoding='utf-8'))


def _outputs(
    args: argparse.Namespace, work: Path, stack: contextlib.ExitStack
) -> argparse.Namespace:
    """``args`` with where the bag and report go: as asked, or into a new run directory.

    ``bag`` is the recording: ``--out``, or a temporary file when only ``--report`` is
    asked for. The run directory is removed again if the rehearsal leaves nothing in it.
    """
    out, report = args.out, args.report
    if out is None and report is None:
        run_dir = Path(time.strftime('rehearsal_%Y_%m_%d-%H_%M_%S'))
        run_dir.mkdir()
        stack.callback(_remove_if_empty, run_dir)
        out, report = run_dir / 'rehearsal.mcap', run_dir / 'report'
        print(f'motorace rehearse: writing {out} and {report}/', file=sys.stderr, flush=True)
    bag = Path(out) if out is not None else work / 'rehearsal.mcap'
    return argparse.Namespace(**{**vars(args), 'out': out, 'report': report, 'bag': bag})


def _with_rider(args: argparse.Namespace, vehicle: Any, work: Path) -> argparse.Namespace:
    """``args`` with ``vehicle_file``: the vehicle with the ``--rider`` written into ``work``.

    Every part of the loop loads its vehicle by name or path; without ``--rider`` that is
    ``--vehicle`` itself.
    """
    if args.rider is None:
        return argparse.Namespace(**{**vars(args), 'vehicle_file': args.vehicle})
    import yaml

    from motorace.config import as_dict

    path = work / 'vehicle.yaml'
    text = yaml.safe_dump(as_dict(vehicle), sort_keys=False, allow_unicode=True)
    path.write_text(f'# {vehicle.name} with the rider {args.rider}\n{text}', encoding='utf-8')
    return argparse.Namespace(**{**vars(args), 'vehicle_file': str(path)})


def _remove_if_empty(directory: Path) -> None:
    with contextlib.suppress(OSError):
        directory.rmdir()


def _ros_args(args: argparse.Namespace, energy: float, work: Path) -> tuple[list, list]:
    """The ``--ros-args`` of the pipeline nodes and of the virtual bike."""
    imu_hz, bms_hz = _rates(args)
    lockstep = args.lockstep_lag if args.pacing == 'lockstep' else 0.0
    summary_path = work / 'summary.json'
    plan_file = work / 'plan.yaml'
    common = [
        '--ros-args',
        '-p', f'vehicle:={args.vehicle_file}',
        '-p', f'track:={args.track}',
        '-p', f'initial_soc:={float(args.soc)}',
        '-p', f'initial_cell_temp_c:={float(args.cell_temp)}',
        *_condition_params(args),
    ]  # fmt: skip
    node_args = [
        *common,
        '-p', 'use_sim_time:=true',
        '-p', f'strategy:={args.strategy}',
        '-p', f'energy_kwh:={energy}',
        '-p', f'race_laps:={args.laps}',
        '-p', f'reserve_soc:={float(args.soc) * float(args.reserve)}',
        '-p', f'plan_file:={plan_file}',
        '-p', f'imu_rate_hz:={imu_hz}',
    ]  # fmt: skip
    effects = '[' + ','.join(f'"{e}"' for e in args.effect) + ']' if args.effect else "['']"
    bike_args = [
        *common,
        '-p', f'laps:={args.laps}',
        '-p', f'rate:={float(args.rate)}',
        '-p', f'seed:={args.seed}',
        '-p', f'effects:={effects}',
        '-p', f'summary_path:={summary_path}',
        '-p', f'wait_for_plan_s:={0.0 if args.unlimited else 300.0}',
        '-p', 'start_delay_s:=2.0',
        '-p', f'battery_rate_hz:={bms_hz}',
        '-p', f'obey:={args.obey}',
        '-p', f'plan_file:={plan_file if args.obey == "plan" else ""}',
        '-p', f'imu_rate_hz:={imu_hz}',
        '-p', f'lockstep_lag_s:={float(lockstep)}',
        '-p', f'max_step_s:={float(lockstep)}',
        '-p', f'lockstep_timeout_s:={LOCKSTEP_TIMEOUT_S}',
    ]  # fmt: skip
    return node_args, bike_args


def _condition_params(args: argparse.Namespace) -> list[str]:
    """``-p NAME:=VALUE`` of the given race-day conditions (every node reads the same)."""
    import dataclasses

    conditions = conditions_of(args)
    out = []
    for f in dataclasses.fields(conditions):
        value = getattr(conditions, f.name)
        if value is not None:
            out += ['-p', f'{f.name}:={float(value)}']
    return out


def _report(
    args: argparse.Namespace, vehicle: Any, track: Any, lag: dict, violations: list[str]
) -> dict[str, Any] | None:
    """Write the replay report of the recording; its limit checks (crossings of the limits).

    The stages report the recorded derived topics (nothing is recomputed) on this bike and
    course: the temperature plot draws its cell limit, the SOC plot the reserve. An invalid
    run (the pipeline lagged) gets a banner on top.
    """
    import html

    from motorace import atomic
    from motorace.replay import ReplayOptions, ReplaySetup, make_stages, replay

    setup = ReplaySetup(
        vehicle=vehicle,
        track=track,
        vehicle_key=args.vehicle,
        track_key=args.track,
        derived='recorded',
        initial_soc=args.soc,
        initial_cell_temp_c=args.cell_temp,
        reserve_soc=args.soc * args.reserve,
    )
    context = {
        'vehicle': args.vehicle,
        'track': args.track,
        'rehearsal': True,
        'engine': args.engine,
        'pipeline_lag': lag,
        'valid': not violations,
        'violations': violations,
    }
    with atomic.replacing(args.report, directory=True, marker='index.html') as building:
        options = ReplayOptions(
            report=building, stages=make_stages(setup=setup), progress=False, context=context
        )
        summary = replay(args.bag, options)
        if violations:
            index = building / 'index.html'
            banner = ''.join(f'<br>{html.escape(v)}' for v in violations)
            page = index.read_text(encoding='utf-8').replace(
                '<body>', f'<body><p class="damage"><b>INVALID RUN</b>{banner}</p>', 1
            )
            index.write_text(page, encoding='utf-8')
    return summary.get('battery_state', {}).get('limits')


def _result(args, vehicle, track, bike, codes, messages) -> dict[str, Any]:
    """The rehearsal's result from the bike's summary; pipeline lag and validity; report."""
    from motorace.closedloop.lag import lag_verdict, pipeline_lag

    laps = bike['laps']
    t_max = vehicle.battery.max_cell_temperature_c
    final_soc = laps[-1]['end_soc'] if laps else math.nan
    peak = max((row['peak_cell_temp_c'] for row in laps), default=math.nan)
    recorded = pipeline_lag(args.bag)
    # dds: as the bike saw it (the recorder's own delays under load are not the loop's)
    seen = (bike.get('lockstep') or {}).get('lag')
    lag = {'source': 'recorded', **recorded} if seen is None else {'source': 'bike', **seen}
    violations = lag_verdict(lag, args.max_lag)
    crossings = None
    if args.report is not None:
        crossings = _report(args, vehicle, track, lag, violations)
    return {
        'vehicle': vehicle.name,
        'rider': args.rider or 'vehicle file',
        'track': track.name,
        'laps': args.laps,
        'engine': args.engine,
        'planner': not args.unlimited,
        'effects': bike['effects'],
        'lap_summary': laps,
        'race_time_s': bike['race_time_s'],
        'energy_kwh': round(sum(row['energy_kwh'] for row in laps), 3),
        'final_soc': final_soc,
        'peak_cell_temp_c': peak,
        'max_cell_temp_c': t_max,
        'within_limits': {'energy': final_soc >= 0.0, 'temperature': peak <= t_max},
        'limit_crossings': crossings,
        'limits_received': bike['limits_received'],
        'replans': bike['replans'],
        'pipeline_lag': lag,
        'recorded_lag': recorded,
        'max_lag_s': args.max_lag,
        'lockstep': bike.get('lockstep'),
        'valid': not violations,
        'violations': violations,
        'messages_recorded': messages,
        'exit_codes': codes,
        'out': None if args.out is None else str(args.out),
        'report': None if args.report is None else str(args.report),
    }


def render(result: dict[str, Any]) -> str:
    """Per-lap table and the limit check."""
    who = 'planner in the loop' if result['planner'] else 'unlimited rider'
    lines = [f'{result["vehicle"]} on {result["track"]}, {result["laps"]} lap(s), {who}']
    for row in result['lap_summary']:
        lines.append(
            f'  lap {row["lap"]}: {row["lap_time_s"]:8.2f} s  {row["energy_kwh"]:7.3f} kWh  '
            f'peak cell {row["peak_cell_temp_c"]:5.1f} °C  SOC {row["end_soc"]:.3f}'
        )
    ok = result['within_limits']
    lines.append(
        f'energy {result["energy_kwh"]:.2f} kWh, final SOC {result["final_soc"]:.3f} '
        f'({"ok" if ok["energy"] else "RAN OUT"}); peak cell {result["peak_cell_temp_c"]:.1f} °C '
        f'of {result["max_cell_temp_c"]:.0f} ({"ok" if ok["temperature"] else "OVERHEATED"})'
    )
    lines.append(f'limits received {result["limits_received"]}, re-plans {result["replans"]}')
    lag = (result.get('pipeline_lag') or {}).get(LAP_PROGRESS.path) or {}
    if lag.get('count'):
        verdict = 'ok' if result['valid'] else f'INVALID: over {result["max_lag_s"]:g} s'
        lines.append(
            f'pipeline lag of {LAP_PROGRESS.path}: p50 {lag["p50_s"]:.3f} s, p99 '
            f'{lag["p99_s"]:.3f} s, max {lag["max_s"]:.3f} s of sim time ({verdict})'
        )
    for line in result.get('violations') or []:
        lines.append(f'  {line}')
    if result['out']:
        lines.append(f'bag: {result["out"]}')
    if result['report']:
        lines.append(f'report: {Path(result["report"]) / "index.html"}')
    return '\n'.join(lines)
