"""The closed loop without DDS: virtual bike, node cores and planner in one process.

``run_closed_loop(LoopSpec(...)) -> LoopResult`` (:mod:`motorace.closedloop.engine`) is the
stable entry point (``motorace rehearse --engine inprocess``, robustness campaigns);
:mod:`motorace.closedloop.lag` measures the pipeline lag of any rehearsal bag.
"""

from motorace.closedloop.engine import energy_target_kwh, run_closed_loop, start_plan
from motorace.closedloop.spec import LoopResult, LoopSpec

__all__ = ['LoopResult', 'LoopSpec', 'energy_target_kwh', 'run_closed_loop', 'start_plan']
