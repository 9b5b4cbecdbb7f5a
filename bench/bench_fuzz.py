"""Fuzz acceptance (issue 19): >= 10,000 generated messages per input topic per node.

Runs the fuzz tests (``test/integration/test_fuzz_nodes.py`` per node,
``test/unit/test_fuzz_cores.py``) as a user would with pytest, with bursts of 120-150
generated messages per example and no shrinking (``MOTORACE_FUZZ_*``, see
``test/unit/fuzz_inputs.py``), and reads their report: the fewest messages of any topic of
any node or core, callback exceptions (crashes), non-finite publishes and failed tests
(all must be 0), and the wall time. ``MOTORACE_FUZZ_REPORT=<path>`` keeps the report
(per node and topic); otherwise it is printed to stderr.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import Figure

ROOT = Path(__file__).parents[1]
NODES = 'test/integration/test_fuzz_nodes.py'
CORES = 'test/unit/test_fuzz_cores.py'
RUNS = (  # (test file, -k, examples, longest burst): each topic >= 10,000 with a margin
    (NODES, 'telemetry', 400, 50),  # the node tests allow 3x the burst: 120-150 messages
    (NODES, 'battery_estimator', 200, 50),
    (NODES, 'lap_predictor', 300, 50),
    (NODES, 'deployment_planner', 300, 50),  # three topics
    (NODES, 'virtual_bike', 200, 50),
    (NODES, 'dashboard', 700, 50),
    (CORES, 'never_breaks or rejects_or_predicts', 400, 150),
)
GOAL = 10_000


def _pytest(path: str, select: str, examples: int, burst: int, report: Path) -> int:
    """Failed (or errored) tests of one run; the counts go to ``report``."""
    env = os.environ | {
        'MOTORACE_FUZZ_EXAMPLES': str(examples),
        'MOTORACE_FUZZ_BURST': str(burst),
        'MOTORACE_FUZZ_MIN_BURST': '120',
        'MOTORACE_FUZZ_SHRINK': '0',
        'MOTORACE_FUZZ_REPORT': str(report),
    }
    cmd = [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', path, '-k', select]
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    tail = done.stdout.strip().splitlines()[-1:] or ['(no output)']
    print(f'fuzz {select}: {tail[0]}', file=sys.stderr)
    if done.returncode not in (0, 1):
        return 1
    return sum(int(n) for n in re.findall(r'(\d+) (?:failed|error)', tail[0]))


def run() -> list[Figure]:
    keep = os.environ.get('MOTORACE_FUZZ_REPORT')
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(keep or Path(tmp) / 'fuzz.json')
        report.unlink(missing_ok=True)
        start = time.perf_counter()
        failed = sum(_pytest(*spec, report) for spec in RUNS)
        wall = time.perf_counter() - start
        data = json.loads(report.read_text()) if report.exists() else {}
    if not keep:
        print(json.dumps(data, indent=1), file=sys.stderr)
    messages, outcomes = data.get('messages', {}), data.get('outcomes', {})

    def total(what: str) -> float:
        return float(sum(n for k, n in outcomes.items() if k.endswith(f' {what}')))

    return [
        Figure('fuzz messages per topic (fewest)', min(messages.values(), default=0), 'msgs',
               f'>= {GOAL}'),
        Figure('fuzz topics fuzzed', len(messages), 'topics', '27 (21 of 6 nodes, 6 of 3 cores)'),
        Figure('fuzz callback exceptions', total('crashes'), 'count', '0'),
        Figure('fuzz non-finite publishes', total('nonfinite'), 'count', '0'),
        Figure('fuzz failed tests', failed, 'tests', '0'),
        Figure('fuzz wall time', wall, 's', 'practical (minutes)'),
    ]  # fmt: skip
