"""In-process closed loop: a TT lap, every estimator, predictor and re-plan, × real time."""

from __future__ import annotations

import time

from bench import Figure


def run() -> list[Figure]:
    from motorace.closedloop import LoopSpec, run_closed_loop, start_plan

    # the rehearsal's defaults (combined strategy, sensor rates of --rate 20), one TT lap
    spec = LoopSpec(vehicle='tt2018', track='isle_of_man_tt', laps=1, strategy='combined')
    start = time.perf_counter()
    plan = start_plan(spec)  # the planner node's start-up plan: made once, before the flag
    planning = time.perf_counter() - start
    cpu = time.process_time()
    result = run_closed_loop(spec, plan=plan)
    cpu = time.process_time() - cpu
    unlimited = run_closed_loop(LoopSpec(track='isle_of_man_tt', strategy=None))
    return [
        Figure('closed loop: TT start-up plan (combined)', planning, 's', 'once per race'),
        Figure(
            'closed loop: TT lap, in-process, × real time (CPU)',
            result.race_time_s / cpu,
            '×',
            '>= 50× on one core',
        ),
        Figure('closed loop: TT lap, wall time', result.wall_s, 's', '< 21 s'),
        Figure('closed loop: TT lap, re-plans of the planner', result.planner_replans, '', '-'),
        Figure(
            'closed loop: TT flat out (no planner), × real time',
            unlimited.race_time_s / unlimited.wall_s,
            '×',
            '-',
        ),
    ]
