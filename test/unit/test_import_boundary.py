"""Import boundaries of motorace, read statically (``ast``) from every module under motorace/.

Every import counts, including those inside functions (the lazy ones) and under
``TYPE_CHECKING``; only the module cycle test leaves the ``TYPE_CHECKING`` ones out (they
never run). A *unit* is a top-level package (``model/``) or module (``cli.py``) of
motorace.

(a) No import cycle between units, nor between modules.
(b) The layer matrix :data:`MAY_IMPORT` (which unit may import which; README's Layout
    section lists it line for line) is acyclic, names every unit, and every import obeys it.
(c) No unit imports another unit's private (``_name``) module or name, nor reads one as an
    attribute of an imported module.
(d) ROS (rclpy and the message packages) only in nodes/ and commands/ (the live parts of
    ``run`` and ``rehearse``): every other unit, the replay engine included, neither imports
    it nor reaches it through the imports it runs when it is imported.
(e) Some edges of the matrix only named modules of the unit may take (:data:`ONLY_IN`): of
    replay/, only ``replay/live.py`` (the live replay) imports nodes/.
"""

from __future__ import annotations

import ast
import dataclasses
import sys
import textwrap
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

import motorace

ROOT = Path(motorace.__file__).parent
README = ROOT.parent / 'README.md'

BASE = (
    'motorace',
    'errors',
    'atomic',
    'resources',
    'config',
    'frames',
    'units',
    'topics',
    'interrupts',
    'processes',
)
"""The foundation: small modules every layer above the model may use (``motorace``: the
package's own ``__init__``, ``__version__`` and the error names)."""

ANALYSIS = ('io', 'estimation', 'strategy', 'diagnosis', 'synth', 'sweep')
"""The pure layers on top of the model (the order among them: :data:`MAY_IMPORT`)."""

MAY_IMPORT: dict[str, str] = {
    'errors': '',
    'interrupts': '',
    'processes': '',
    'frames': '',
    'units': '',
    'atomic': 'errors',
    'resources': 'errors',
    'config': 'errors, resources',
    'topics': 'errors',
    'motorace': 'errors',
    'model': 'errors, config, atomic, units',
    'io': 'base, model',
    'estimation': 'base, model',
    'strategy': 'base, model',
    'diagnosis': 'base, model, io, estimation',
    'synth': 'base, model, io, estimation, strategy, diagnosis',
    'sweep': 'base, model, io, estimation, strategy',
    'closedloop': 'base, model, io, estimation, strategy, synth',
    'dashboard': 'base, model, io',
    'nodes': 'base, model, analysis, dashboard',
    'replay': 'base, model, io, estimation, strategy, nodes',
    'commands': 'base, model, analysis, closedloop, dashboard, nodes, replay',
    'cli': 'base, commands',
    '__main__': 'cli',
}
"""Which unit may import which (``base``: :data:`BASE`, ``analysis``: :data:`ANALYSIS`)."""

ONLY_IN: dict[tuple[str, str], frozenset[str]] = {
    ('replay', 'nodes'): frozenset({'motorace.replay.live'}),
}
"""Edges ``(unit, imported unit)`` of the matrix that only these modules of the unit may take.

The replay engine (windows, run loop, stages, fork worker, report) is a no-ROS layer; the live
replay, which starts the node executables and records with the nodes' recorder, is the one
module of it that imports nodes/ (inside the function that runs it)."""

ROS_UNITS = frozenset({'nodes', 'commands'})
ROS_MODULES = frozenset(
    {'rclpy', 'rosidl_runtime_py', 'rosbag2_py', 'launch', 'launch_ros', 'tf2_ros'}
)
ROS_SUFFIXES = ('_msgs', '_srvs', '_interfaces')


@dataclass(frozen=True)
class Import:
    """One imported module (or one name of it) in one module's source."""

    source: str
    target: str
    line: int
    name: str | None = None  # ``from target import name`` where name is no module
    lazy: bool = False  # inside a function: runs when called, not on import
    type_only: bool = False  # under ``if TYPE_CHECKING:``


def modules(root: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package at ``root``."""
    out = {}
    for path in sorted(root.rglob('*.py')):
        parts = list(path.relative_to(root.parent).with_suffix('').parts)
        if parts[-1] == '__init__':
            parts.pop()
        out['.'.join(parts)] = path
    return out


def unit(module: str) -> str:
    """The top-level package or module of motorace that ``module`` belongs to."""
    parts = module.split('.')
    return parts[1] if len(parts) > 1 else parts[0]


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == 'TYPE_CHECKING') or (
        isinstance(test, ast.Attribute) and test.attr == 'TYPE_CHECKING'
    )


class _Collector(ast.NodeVisitor):
    """Every import statement of one module, with where it runs."""

    def __init__(self, source: str, known: Mapping[str, Path]) -> None:
        self.source, self.known = source, known
        self.found: list[Import] = []  # targets as written, motorace or not
        self.aliases: dict[str, str] = {}  # local name -> motorace module it is bound to
        self._depth = 0
        self._type_only = 0

    def _add(self, target: str, name: str | None, line: int) -> None:
        lazy, type_only = self._depth > 0, self._type_only > 0
        self.found.append(Import(self.source, target, line, name, lazy, type_only))

    def _function(self, node: ast.AST) -> None:
        self._depth += 1
        self.generic_visit(node)
        self._depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def visit_If(self, node: ast.If) -> None:
        if not _is_type_checking(node.test):
            self.generic_visit(node)
            return
        self._type_only += 1
        for child in node.body:
            self.visit(child)
        self._type_only -= 1
        for child in node.orelse:
            self.visit(child)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name, None, node.lineno)
            if alias.asname and alias.name in self.known:
                self.aliases[alias.asname] = alias.name

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        base = node.module or ''
        if node.level:  # relative: from the module's package, one level up per extra dot
            package = self.source.split('.')
            if self.known[self.source].name != '__init__.py':
                package.pop()
            package = package[: len(package) - node.level + 1]
            base = '.'.join([*package, base] if base else package)
        for alias in node.names:
            full = f'{base}.{alias.name}'
            if full in self.known:
                self._add(full, None, node.lineno)
                self.aliases[alias.asname or alias.name] = full
            else:
                self._add(base, alias.name, node.lineno)


def _owner(target: str, known: Mapping[str, Path]) -> str:
    """The motorace module ``target`` names: its longest known prefix."""
    while target not in known:
        target = target.rpartition('.')[0]
    return target


@dataclass(frozen=True)
class Scan:
    """The imports of a package's modules."""

    ours: list[Import]  # of the package's own modules (target: the module)
    foreign: list[Import]  # of anything else (target: the top-level name, ``rclpy``)
    private_attrs: list[Import]  # ``module._name`` reads of an imported own module


def scan(root: Path) -> Scan:
    """Every import of every module of the package at ``root``."""
    known = modules(root)
    result = Scan([], [], [])
    for source, path in known.items():
        tree = ast.parse(path.read_text(encoding='utf-8'), filename=str(path))
        col = _Collector(source, known)
        col.visit(tree)
        for imp in col.found:
            top = imp.target.split('.')[0]
            if top == root.name:
                result.ours.append(dataclasses.replace(imp, target=_owner(imp.target, known)))
            else:
                result.foreign.append(dataclasses.replace(imp, target=top))
        result.private_attrs.extend(
            Import(source, col.aliases[node.value.id], node.lineno, node.attr)
            for node in ast.walk(tree)
            if isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in col.aliases
            and _private(node.attr)
        )
    return result


def _private(name: str) -> bool:
    return name.startswith('_') and not (name.startswith('__') and name.endswith('__'))


def cycles(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """The strongly connected components with more than one node (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def _graph(edges: Iterable[tuple[str, str]]) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for a, b in edges:
        if a != b:
            graph.setdefault(a, set()).add(b)
    return graph


def _describe(found: list[list[str]], imports: list[Import], key) -> str:
    """Each cycle, then each edge inside it with its first import (file:line) and count."""
    lines = []
    for component in found:
        members = set(component)
        lines.append(' <-> '.join(component))
        edges: dict[tuple[str, str], list[Import]] = {}
        for imp in imports:
            a, b = key(imp.source), key(imp.target)
            if a != b and a in members and b in members:
                edges.setdefault((a, b), []).append(imp)
        for (a, b), imps in sorted(edges.items()):
            first = imps[0]
            more = len({(i.source, i.line) for i in imps}) - 1
            also = f' (+{more} more)' if more else ''
            lines.append(
                f'    {a} -> {b}: {first.source}:{first.line} imports {first.target}{also}'
            )
    return '\n'.join(lines)


def allowed(matrix: Mapping[str, str] = MAY_IMPORT) -> dict[str, set[str]]:
    """The matrix as sets of units, ``base`` and ``analysis`` expanded."""
    out = {}
    for name, text in matrix.items():
        names = {n.strip() for n in text.split(',') if n.strip()}
        groups = {'base': BASE, 'analysis': ANALYSIS}
        out[name] = set().union(*(groups.get(n, (n,)) for n in names))
    return out


def is_ros(top: str) -> bool:
    return top in ROS_MODULES or top.endswith(ROS_SUFFIXES)


# ------------------------------------------------------------------------- checks


def unit_cycles(imports: list[Import]) -> str:
    found = cycles(_graph((unit(i.source), unit(i.target)) for i in imports))
    return _describe(found, imports, unit)


def module_cycles(imports: list[Import]) -> str:
    runtime = [i for i in imports if not i.type_only]
    found = cycles(_graph((i.source, i.target) for i in runtime))
    return _describe(found, runtime, lambda m: m)


def _lines(found: Iterable[tuple[str, int, str]]) -> list[str]:
    """``source:line text`` for each distinct (source, line, text), in file and line order."""
    return [f'{source}:{line} {text}' for source, line, text in sorted(set(found))]


def matrix_violations(imports: list[Import], matrix: Mapping[str, set[str]]) -> list[str]:
    return _lines(
        (i.source, i.line, f'imports {i.target} ({a} may not import {b})')
        for i in imports
        if (a := unit(i.source)) != (b := unit(i.target)) and b not in matrix.get(a, set())
    )


def only_in_violations(
    imports: list[Import], only_in: Mapping[tuple[str, str], frozenset[str]] = ONLY_IN
) -> list[str]:
    """Imports along an :data:`ONLY_IN` edge from a module not named for it."""
    return _lines(
        (i.source, i.line, f'imports {i.target} ({a} -> {b}: only {", ".join(sorted(names))})')
        for i in imports
        if (names := only_in.get((a := unit(i.source), b := unit(i.target)))) is not None
        and i.source not in names
    )


def private_violations(found: Scan) -> list[str]:
    out = []
    for imp in [*found.ours, *found.private_attrs]:
        if unit(imp.source) == unit(imp.target):
            continue
        parts = [*imp.target.split('.')[1:], *([imp.name] if imp.name else [])]
        hidden = [p for p in parts if _private(p)]
        if hidden:
            what = f'{imp.target}.{imp.name}' if imp.name else imp.target
            out.append((imp.source, imp.line, f'uses {what} (private: {hidden[0]})'))
    return _lines(out)


def ros_violations(found: Scan, name: str) -> list[str]:
    """The ROS imports written in unit ``name``'s modules."""
    return _lines(
        (i.source, i.line, f'imports {i.target}')
        for i in found.foreign
        if unit(i.source) == name and is_ros(i.target)
    )


def ros_reached_on_import(found: Scan, start: str) -> list[str]:
    """The ROS imports that run, directly or not, when module ``start`` is imported."""
    eager: dict[str, set[str]] = {}
    for i in found.ours:
        if not i.lazy and not i.type_only:
            parts = i.target.split('.')
            # importing a.b.c runs the __init__ of a.b first
            eager.setdefault(i.source, set()).update(
                '.'.join(parts[:k]) for k in range(1, len(parts) + 1)
            )
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(eager.get(m, ()))
    return sorted(
        {
            f'{i.source} imports {i.target}'
            for i in found.foreign
            if i.source in seen and not i.lazy and not i.type_only and is_ros(i.target)
        }
    )


# ------------------------------------------------------------------------- the tests


@pytest.fixture(scope='module')
def found() -> Scan:
    return scan(ROOT)


def test_no_import_cycle_between_packages(found):
    assert unit_cycles(found.ours) == ''


def test_no_import_cycle_between_modules(found):
    assert module_cycles(found.ours) == ''


def test_layer_matrix_is_acyclic_and_names_every_unit():
    matrix = allowed()
    assert cycles(matrix) == []
    units = {unit(m) for m in modules(ROOT)}
    assert units - set(matrix) == set(), 'place the new unit in MAY_IMPORT (and README)'
    assert set(matrix) - units == set(), 'MAY_IMPORT names a unit that does not exist'
    assert all(b in matrix for deps in matrix.values() for b in deps)


def test_every_import_obeys_the_layer_matrix(found):
    assert matrix_violations(found.ours, allowed()) == []


def test_model_imports_only_the_standard_library_numpy_and_scipy(found):
    """And numba in the compiled kernels alone (``model/kernels/``, imported lazily)."""
    stdlib = {*sys.stdlib_module_names, '__future__'}
    model = [i for i in found.foreign if unit(i.source) == 'model']
    other = {i.target for i in model} - stdlib
    assert other <= {'numpy', 'scipy', 'numba'}, sorted(other)
    jit = {i.source for i in model if i.target == 'numba'}
    assert all(m.startswith('motorace.model.kernels') for m in jit), sorted(jit)


def test_only_the_live_replay_imports_the_nodes(found):
    assert only_in_violations(found.ours) == []
    assert all(set(m) <= set(modules(ROOT)) for m in ONLY_IN.values())


def test_no_private_names_across_packages(found):
    assert private_violations(found) == []


NO_ROS = sorted(set(MAY_IMPORT) - ROS_UNITS)


@pytest.mark.parametrize('name', NO_ROS)
def test_no_ros_outside_nodes_and_commands(found, name):
    assert ros_violations(found, name) == []
    reached = {m: ros_reached_on_import(found, m) for m in modules(ROOT) if unit(m) == name}
    assert {m: r for m, r in reached.items() if r} == {}


def readme_layers() -> str:
    """The "may import" block README's Layout section carries (generated from the matrix)."""
    width = max(len(n) for n in MAY_IMPORT) + 4
    stem = {n: _label(n).rstrip('/').removesuffix('.py') for n in MAY_IMPORT}
    rows = [
        f'  {group:<{width}}= {", ".join(stem[n] for n in members)}'
        for group, members in (('base', BASE), ('analysis', ANALYSIS))
    ]
    rows += [
        f'  {_label(name):<{width}}{deps or "-"}{_only_in(name)}'
        for name, deps in MAY_IMPORT.items()
    ]
    return '\n'.join(rows)


def _only_in(name: str) -> str:
    """`` (nodes: only replay/live.py)`` for the :data:`ONLY_IN` edges of unit ``name``."""

    def path(module: str) -> str:
        return module.removeprefix('motorace.').replace('.', '/') + '.py'

    notes = [
        f'{b}: only {", ".join(sorted(map(path, mods)))}'
        for (a, b), mods in ONLY_IN.items()
        if a == name
    ]
    return f' ({"; ".join(notes)})' if notes else ''


def _label(name: str) -> str:
    if name == 'motorace':
        return '__init__.py'
    return f'{name}.py' if (ROOT / f'{name}.py').is_file() else f'{name}/'


def test_readme_lists_the_layer_matrix():
    expected = readme_layers()
    assert expected in README.read_text(encoding='utf-8'), (
        f'README Layout should read:\n{expected}'
    )


# ------------------------------------------------------------- the checkers can fail


def _tree(tmp_path: Path, files: Mapping[str, str]) -> Path:
    root = tmp_path / 'motorace'
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
    for d in [root, *root.rglob('*')]:
        if d.is_dir() and not (d / '__init__.py').exists():
            (d / '__init__.py').write_text('')
    return root


def test_checkers_detect_cycles_private_names_layers_and_ros(tmp_path):
    root = _tree(
        tmp_path,
        {
            'model/a.py': 'from motorace.io.b import load\n',
            'io/b.py': 'def load():\n    from motorace.model import a\n',
            'io/_hidden.py': 'X = 1\n',
            'synth/s.py': 'from motorace.io import bags\nbags._payloads\nimport rclpy\n',
            'io/bags.py': 'import numpy\n',
            'replay.py': 'from motorace.nodes import n\n',
            'nodes/n.py': 'from motorace.synth.s import bags\n',
            'diagnosis/d.py': 'from motorace.io._hidden import X\nfrom motorace.io.b import _y\n',
        },
    )
    found = scan(root)
    assert unit_cycles(found.ours).splitlines()[0] == 'io <-> model'
    assert 'motorace.io.b <-> motorace.model.a' in module_cycles(found.ours)
    assert matrix_violations(found.ours, allowed()) == [
        'motorace.model.a:1 imports motorace.io.b (model may not import io)'
    ]
    assert private_violations(found) == [
        'motorace.diagnosis.d:1 uses motorace.io._hidden.X (private: _hidden)',
        'motorace.diagnosis.d:2 uses motorace.io.b._y (private: _y)',
        'motorace.synth.s:2 uses motorace.io.bags._payloads (private: _payloads)',
    ]
    assert ros_violations(found, 'synth') == ['motorace.synth.s:3 imports rclpy']
    assert ros_reached_on_import(found, 'motorace.replay') == ['motorace.synth.s imports rclpy']


def test_type_checking_imports_close_no_module_cycle(tmp_path):
    root = _tree(
        tmp_path,
        {
            'model/a.py': 'from motorace.model.b import B\n',
            'model/b.py': 'from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n'
            '    from motorace.model.a import A\nB = 1\n',
        },
    )
    found = scan(root)
    assert module_cycles(found.ours) == ''
    assert unit_cycles(found.ours) == ''
    assert [i.type_only for i in found.ours if i.source == 'motorace.model.b'] == [True]


def test_only_in_edges_are_checked(tmp_path):
    root = _tree(
        tmp_path,
        {
            'replay/live.py': 'def live():\n    from motorace.nodes import n\n',
            'replay/engine.py': 'from motorace.nodes import n\n',
            'nodes/n.py': '',
        },
    )
    found = scan(root)
    assert only_in_violations(found.ours) == [
        'motorace.replay.engine:1 imports motorace.nodes.n (replay -> nodes: only '
        'motorace.replay.live)'
    ]


def test_a_lazy_import_is_not_run_on_import(tmp_path):
    root = _tree(tmp_path, {'replay.py': 'def live():\n    import rclpy\n'})
    found = scan(root)
    assert ros_violations(found, 'replay') == ['motorace.replay:2 imports rclpy']
    assert ros_reached_on_import(found, 'motorace.replay') == []
