"""Interrupted runs (issue 19): nothing truncated under an output's name, no input touched.

``synth``, ``replay``, ``log import``, ``sweep`` and ``rehearse`` are stopped at seeded random
points of their run, alternately by Ctrl-C (SIGINT to the process group, as a terminal sends
it) and by ``kill -9`` of the CLI process. After each, every output is either absent or
complete: a bag that reads without damage and (for the deterministic commands) with the
message counts of an uninterrupted run, a truth JSON equal to it, a CSV with all its rows,
whole PNGs, a report directory with its index, summary and every image. The inputs hash
the same before and after. A Ctrl-C exits 130 with ``motorace: interrupted`` as its last
line, no traceback of the CLI and no hidden temporary left behind.

``MOTORACE_INTERRUPT_POINTS`` sets the points per command, two run at a time (the acceptance
run: 20 or more); without it the suite runs 6 of each. ``MOTORACE_CLI`` another
``motorace`` executable to try (e.g. an older install).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import hashlib
import itertools
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest

from motorace.atomic import PARTIAL_SUFFIX
from motorace.config import resolve
from motorace.io import bags

pytestmark = pytest.mark.slow

POINTS = int(os.environ.get('MOTORACE_INTERRUPT_POINTS', '6'))
SEED = 19
MOTORACE = os.environ.get('MOTORACE_CLI') or str(Path(sys.executable).parent / 'motorace')
EMOTO = Path(__file__).parents[2] / 'motorace' / 'data' / 'emoto' / 'kiro_4.txt'
STARTUP_S = 0.4  # the interpreter's own start-up: an interrupt there is not motorace's
EXIT_S = 2.0  # a run that ends this soon after a Ctrl-C with exit 0 had finished its work
_PNG_END = b'IEND\xaeB`\x82'


@dataclass(frozen=True)
class Command:
    """A command line (``{i}``: the inputs directory) run in a fresh directory, its outputs."""

    name: str
    line: str
    outputs: tuple[str, ...]
    deterministic: bool = True

    def argv(self, inputs: Path) -> list[str]:
        return self.line.format(i=inputs).split()


COMMANDS = {
    c.name: c
    for c in (
        Command('synth', 'synth --track assen --out s.mcap --truth t.json', ('s.mcap', 't.json')),
        Command(
            'replay',
            'replay {i}/in.mcap --track assen --out r.mcap --report rep --no-progress '
            '--plan-cache {i}/plans',
            ('r.mcap', 'rep'),
        ),
        Command(
            'log import', 'log import {i}/kiro_4.txt --format emoto --out k.mcap', ('k.mcap',)
        ),
        Command(
            'sweep',
            'sweep --vehicle tt2018 --track assen --vary mass_kg=300:320:3 --out sw.csv '
            '--plot sw.png --no-cache --workers 2',
            ('sw.csv', 'sw.png'),
        ),
        Command(
            'rehearse',
            'rehearse --track assen --laps 1 --rate 50 --out rh.mcap --report rep',
            ('rh.mcap', 'rep'),
            deterministic=False,
        ),
    )
}


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    for file in sorted(path.rglob('*')) if path.is_dir() else [path]:
        if file.is_file():
            h.update(file.name.encode())
            h.update(file.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope='module')
def inputs(tmp_path_factory) -> Path:
    """The input log (a synthesised Assen lap) and a copy of an eMoto log."""
    directory = tmp_path_factory.mktemp('inputs')
    subprocess.run(
        [MOTORACE, 'synth', '--track', 'assen', '--seed', '3', '--out', 'in.mcap'],
        cwd=directory,
        check=True,
        capture_output=True,
    )
    shutil.copy(EMOTO, directory / 'kiro_4.txt')
    return directory


def _input_files(inputs: Path) -> list[Path]:
    tracks = Path(__file__).parents[2] / 'motorace' / 'data' / 'tracks'
    shipped = [resolve('vehicles', 'tt2018'), tracks / 'assen.json']
    return [inputs / 'in.mcap', inputs / 'kiro_4.txt', *shipped]


_RUNS = itertools.count()


def _env(tag: str) -> dict[str, str]:
    """The environment of one run: a tag to find its processes, a DDS domain of its own.

    A fresh domain per run (1-99, apart from conftest's 100-219): a run killed with ``kill
    -9`` can leave its domain's Fast DDS shared-memory ports half made, and the next
    participant to open one waits for ever (motorace.nodes.dds cleans what it can see).
    """
    domain = 1 + (os.getpid() * 37 + next(_RUNS)) % 99
    return {**os.environ, 'MOTORACE_TEST_TAG': tag, 'ROS_DOMAIN_ID': str(domain)}


def _tagged(tag: str) -> list[int]:
    """The live processes of a run (by the tag in their environment)."""
    needle = f'MOTORACE_TEST_TAG={tag}'.encode()
    found = []
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit() or proc.name == str(os.getpid()):
            continue
        try:
            environ = (proc / 'environ').read_bytes().split(b'\0')
            state = (proc / 'stat').read_text().rsplit(')', 1)[1].split()[0]
        except OSError:  # gone meanwhile, or not ours to read
            continue
        if needle in environ and state != 'Z':
            found.append(int(proc.name))
    return found


def _kill_tagged(tag: str, grace_s: float) -> int:
    """SIGKILL what of a run is still alive after ``grace_s``; how many there were."""
    end = time.monotonic() + grace_s
    while (left := _tagged(tag)) and time.monotonic() < end:
        time.sleep(0.2)
    for pid in left:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    return len(left)


def _run(command: Command, inputs: Path, cwd: Path, kill: tuple[int, float] | None) -> dict:
    """Run ``command`` in ``cwd``; with ``kill = (signal, after_s)`` stop it then.

    ``left`` counts the processes of the run (forked workers, nodes) still alive 3 s after
    the CLI process ended; they are killed then.
    """
    cwd.mkdir()
    tag = uuid.uuid4().hex
    start = time.monotonic()
    with (cwd.parent / f'{cwd.name}.stderr').open('w+b') as err:
        proc = subprocess.Popen(
            [MOTORACE, *command.argv(inputs)],
            cwd=cwd,
            env=_env(tag),
            stdout=subprocess.DEVNULL,
            stderr=err,
            start_new_session=True,
        )
        signalled = False
        try:
            proc.wait(timeout=kill[1] if kill else 600)
        except subprocess.TimeoutExpired:
            signalled = True
            if kill[0] == signal.SIGINT:
                os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C
            else:
                proc.kill()  # kill -9 of the CLI process alone
            try:
                proc.wait(timeout=120)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        wall = time.monotonic() - start
        left = _kill_tagged(tag, 3.0 if signalled else 0.0)
        err.seek(0)
        text = err.read().decode(errors='replace')
    return {'rc': proc.returncode, 'stderr': text, 'signalled': signalled, 'wall_s': wall,
            'left': left}  # fmt: skip


@functools.cache
def _bag_state(path: Path) -> dict:
    with bags.BagReader(path) as reader:
        return {'damage': reader.damage, 'counts': dict(reader.counts)}


def _png_ok(path: Path) -> bool:
    data = path.read_bytes()
    return data.startswith(b'\x89PNG\r\n\x1a\n') and data.endswith(_PNG_END)


def _report_problem(path: Path, reference: Path) -> str | None:
    if not (path / 'index.html').is_file():
        return 'report without index.html'
    summary = json.loads((path / 'summary.json').read_text())
    for image in summary['report']['images']:
        if not _png_ok(path / image):
            return f'report image {image} not a whole PNG'
    if sorted(p.name for p in path.iterdir()) != sorted(p.name for p in reference.iterdir()):
        return 'report files differ from a complete run'
    return None


def _problem(path: Path, reference: Path, deterministic: bool) -> str | None:
    """Why the output ``path`` is not a complete output (None: it is)."""
    try:
        if path.suffix == '.mcap':
            state, full = _bag_state.__wrapped__(path), _bag_state(reference)
            if state['damage'] is not None:
                return f'damaged bag: {state["damage"]}'
            if deterministic and state['counts'] != full['counts']:
                return f'bag counts {state["counts"]} != {full["counts"]}'
            if not sum(state['counts'].values()):
                return 'empty bag'
            return None
        if path.is_dir():
            return _report_problem(path, reference)
        if path.suffix == '.png':
            return None if _png_ok(path) else 'not a whole PNG'
        if path.suffix == '.json':
            return None if path.read_bytes() == reference.read_bytes() else 'JSON differs'
        if path.suffix == '.csv':
            lines, full = path.read_text().splitlines(), reference.read_text().splitlines()
            same = len(lines) == len(full) and lines[0] == full[0]
            return None if same else f'CSV of {len(lines)} lines, complete: {len(full)}'
    except Exception as exc:  # unreadable: truncated
        return f'unreadable: {exc!r}'
    return f'no check for {path}'


def _points(name: str, wall_s: float) -> list[tuple[int, float]]:
    """Seeded kill points spread over the command's run, alternately SIGINT and SIGKILL.

    Stratified: one random point in each of ``POINTS`` equal slices of the run (the faster
    of two complete runs, plus 2 %), so the short phases (writing the bag at the end) get
    their share. Runs vary under load: a third of the points must interrupt (the rest may
    finish first).
    """
    rng = random.Random(f'{SEED}:{name}')
    signals = (signal.SIGINT, signal.SIGKILL)
    slices = [(k + rng.random()) / POINTS for k in range(POINTS)]
    order = rng.sample(range(POINTS), POINTS)  # which signal a slice gets: seeded, mixed
    return [(signals[order[k] % 2], (0.02 + 1.0 * f) * wall_s) for k, f in enumerate(slices)]


def _check(
    command: Command, run: dict, cwd: Path, reference: Path, kill: tuple[int, float]
) -> list[str]:
    """What is wrong after one interrupted run (an empty list: nothing)."""
    problems = []
    for name in command.outputs:
        path = cwd / name
        if path.exists() and (why := _problem(path, reference / name, command.deterministic)):
            problems.append(f'{name}: {why}')
    left = [p.name for p in cwd.glob(f'.*{PARTIAL_SUFFIX}')]
    if not run['signalled'] or kill[0] != signal.SIGINT:
        return problems
    if left:
        problems.append(f'Ctrl-C left temporaries {left}')
    if run['left']:
        problems.append(f'Ctrl-C left {run["left"]} processes running')
    lines = run['stderr'].strip().splitlines()
    own = run['stderr'] if command.name != 'rehearse' else ''  # nodes print their own
    traceback = 'Traceback' in own or 'motorace/cli.py' in run['stderr']
    done = all((cwd / name).exists() for name in command.outputs)  # and complete (above)
    if kill[1] < STARTUP_S or (done and run['rc'] == -signal.SIGINT and not traceback):
        return problems  # in the interpreter's own start-up or exit: not motorace's code
    if done and run['rc'] == 0 and not traceback and run['wall_s'] - kill[1] < EXIT_S:
        return problems  # the command had finished: the signal came in the interpreter's exit
    if run['rc'] != 130:
        problems.append(f'Ctrl-C exit {run["rc"]}, not 130')
    if not lines or lines[-1] != 'motorace: interrupted':
        problems.append(f'Ctrl-C: last line {lines[-1:]}')
    if traceback:
        problems.append('Ctrl-C printed a traceback')
    return problems


@pytest.mark.timeout(1800)  # rehearse: 8 DDS pipelines, 2 at a time; 740 s at load 22
@pytest.mark.parametrize('name', list(COMMANDS))
def test_interrupts_leave_nothing_truncated_and_inputs_untouched(name, inputs, tmp_path):
    command = COMMANDS[name]
    before = {p: _digest(p) for p in _input_files(inputs)}
    reference = tmp_path / 'complete'
    with concurrent.futures.ThreadPoolExecutor(2) as pool:  # timed as the points run: two
        dirs = [reference, tmp_path / 'complete2']
        runs = list(pool.map(lambda d: _run(command, inputs, d, None), dirs))
    for run in runs:
        assert run['rc'] == 0, run['stderr'][-2000:]
    for output in command.outputs:
        assert _problem(reference / output, reference / output, True) is None
    full = min(runs, key=lambda run: run['wall_s'])  # a loaded machine slows runs unevenly

    def one(point: tuple[int, tuple[int, float]]) -> tuple[tuple[int, float], dict, list[str]]:
        k, kill = point
        cwd = tmp_path / f'point{k:03d}'
        run = _run(command, inputs, cwd, kill)
        return kill, run, _check(command, run, cwd, reference, kill)

    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        results = list(pool.map(one, enumerate(_points(name, full['wall_s']))))
    outcomes: Counter[str] = Counter()
    for (sig, _), run, _ in results:
        kind = 'SIGINT' if sig == signal.SIGINT else 'SIGKILL'
        outcomes[f'{kind} {"interrupted" if run["signalled"] else "finished first"}'] += 1
    orphans = sum(run['left'] for (sig, _), run, _ in results if sig == signal.SIGKILL)
    partials = len(list(tmp_path.glob(f'point*/.*{PARTIAL_SUFFIX}')))
    print(
        f'\n{name}: {len(results)} points, complete run {full["wall_s"]:.1f} s:',
        dict(outcomes),
        f'after kill -9: {orphans} orphaned processes, {partials} hidden temporaries',
    )
    failures = [f'{sig.name} at {t:.2f} s: {p}' for (sig, t), _, p in results if p]
    assert not failures, '\n'.join(failures)
    assert {p: _digest(p) for p in before} == before
    assert outcomes['SIGINT interrupted'] + outcomes['SIGKILL interrupted'] >= POINTS // 3
