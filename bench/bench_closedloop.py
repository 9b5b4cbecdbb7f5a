"""In-process closed loop: a TT lap, every estimator, predictor and re-plan, × real time.

And the robustness campaign's throughput on 1 and 2 workers: four Jerez races (hidden
effects, each with its oracle plan), the start-up and nominal plans made before the workers
fork (so both runs pay the per-race work only); races per minute and the speed-up. On a
shared machine the wall-clock speed-up is below two by whatever CPU the others take.
"""

from __future__ import annotations

import time

from bench import Figure

_RACES = 4


def _campaign(workers: int) -> tuple[float, float]:
    """Races per minute of a small campaign on ``workers`` and CPU seconds per race."""
    from motorace.closedloop.campaign import Setting, draw_runs, evaluate_run
    from motorace.sweep.executors import LocalExecutor, run_points

    runs = draw_runs(_RACES, [Setting(track='jerez')], seed=5)
    cpu = time.process_time()
    start = time.perf_counter()
    outcomes = run_points(runs, evaluate_run, executor=LocalExecutor(workers))
    wall = time.perf_counter() - start
    if not all(o.ok for o in outcomes):
        raise RuntimeError(f'bench campaign: {[o.error for o in outcomes if not o.ok]}')
    return 60.0 * _RACES / wall, (time.process_time() - cpu) / _RACES


def run() -> list[Figure]:
    from motorace.closedloop import LoopSpec, run_closed_loop, start_plan
    from motorace.closedloop.campaign import Setting, draw_runs, evaluate_run

    # the rehearsal's defaults (combined strategy, sensor rates of --rate 20), one TT lap
    spec = LoopSpec(vehicle='tt2018', track='isle_of_man_tt', laps=1, strategy='combined')
    start = time.perf_counter()
    plan = start_plan(spec)  # the planner node's start-up plan: made once, before the flag
    planning = time.perf_counter() - start
    cpu = time.process_time()
    result = run_closed_loop(spec, plan=plan)
    cpu = time.process_time() - cpu
    unlimited = run_closed_loop(LoopSpec(track='isle_of_man_tt', strategy=None))
    evaluate_run(None, draw_runs(1, [Setting(track='jerez')], seed=5)[0])  # plans, cached
    one, cpu_one = _campaign(1)
    two, _ = _campaign(2)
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
        Figure('campaign: Jerez races per minute, 1 worker', one, '/min', '-'),
        Figure('campaign: CPU per race, 1 worker (race + oracle plan)', cpu_one, 's', '-'),
        Figure('campaign: Jerez races per minute, 2 workers', two, '/min', '-'),
        Figure('campaign: speed-up, 2 / 1 workers', two / one, '×', '≈ 2 on 2 idle cores'),
    ]
