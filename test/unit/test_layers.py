# SPDX-License-Identifier: Apache-2.0
"""The layers of the package import one way (docs/architecture.md).

Every ``import`` of the two packages is read from the source (module level and inside
functions alike) and checked against three rules: a layer imports only the layers
below it, no module imports a private name (``_x``) of another, and the modules form
no cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ('exca_funnel_control', 'exca_plant_sim')

#: layer -> the layers it may import (besides itself)
ALLOWED: dict[str, set[str]] = {
    'model': set(),
    'reference': {'model'},
    'control': {'model', 'reference'},
    'safety': {'model', 'reference'},
    'plant': {'model'},
    'ros': {'model', 'reference', 'control', 'safety'},
    'plant_node': {'model', 'reference', 'ros', 'plant'},
    'evaluation': {'model', 'reference', 'control', 'safety', 'ros', 'plant', 'plant_node'},
    'testing': {'model', 'reference', 'control', 'safety', 'ros', 'plant', 'plant_node'},
    'root': set(),
}


def layer_of(module: str) -> str:
    parts = module.split('.')
    if parts[0] == 'exca_plant_sim':
        return 'plant_node' if module == 'exca_plant_sim.plant_node' else 'plant'
    return parts[1] if len(parts) > 1 else 'root'


def modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in (REPO / package).rglob('*.py'):
            parts = path.relative_to(REPO).with_suffix('').parts
            name = '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)
            found[name] = path
    return found


def imports(name: str, path: Path, known: dict[str, Path]) -> list[tuple[str, str]]:
    """Return (imported module, imported name or '') for every import of the two packages."""
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            out += [(a.name, '') for a in node.names if a.name.split('.')[0] in PACKAGES]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                anchor = package.split('.')[: len(package.split('.')) - node.level + 1]
                base = '.'.join(anchor + ([base] if base else []))
            if base.split('.')[0] not in PACKAGES:
                continue
            for alias in node.names:
                sub = f'{base}.{alias.name}'
                out.append((sub, '') if sub in known else (base, alias.name))
    return out


def graph() -> dict[str, list[tuple[str, str]]]:
    known = modules()
    return {name: imports(name, path, known) for name, path in known.items()}


def upward(g: dict[str, list[tuple[str, str]]]) -> list[str]:
    return [f'{name} imports {target}' for name, deps in g.items() for target, _ in deps
            if target not in PACKAGES
            and layer_of(target) not in ALLOWED[layer_of(name)] | {layer_of(name)}]


def test_every_layer_imports_only_the_layers_below_it() -> None:
    found = upward(graph())
    assert not found, '\n'.join(found)


def test_no_module_imports_a_private_name_of_another() -> None:
    private = [f'{name} imports {target}.{what}' for name, deps in graph().items()
               for target, what in deps if what.startswith('_') and target != name]
    assert not private, '\n'.join(private)


def test_the_modules_form_no_cycle() -> None:
    g = {name: sorted({t for t, _ in deps if t != name}) for name, deps in graph().items()}
    # packages import their own modules (``__init__`` re-exports): not a cycle
    edges = {n: [t for t in ts if not t.startswith(n + '.')] for n, ts in g.items()}
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in edges.get(node, []):
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node, [node])
    assert not cycles, '\n'.join(' -> '.join(c) for c in cycles)


def test_the_rules_see_the_imports() -> None:
    # the checks above read real edges: the controller node imports the factory, and a
    # made-up upward import is caught
    g = graph()
    node = {target for target, _ in g['exca_funnel_control.ros.controller_node']}
    assert 'exca_funnel_control.control.factory' in node
    g['exca_funnel_control.model.params'].append(('exca_funnel_control.evaluation.cli', ''))
    g['exca_plant_sim.plant'].append(('exca_funnel_control.control.factory', 'make_controller'))
    assert upward(g) == [
        'exca_funnel_control.model.params imports exca_funnel_control.evaluation.cli',
        'exca_plant_sim.plant imports exca_funnel_control.control.factory']
