"""The package's imports point inwards only and form no circle (read with ast, nothing imported).

Layers, innermost first; a module may import modules of its own layer or of an
inner one, never of an outer one::

    0 base        workbench, validate, processes, scenario, scenarios
    1 models      transfer-function and error models (pure), and the discrete forms of the
                  filters as they run (simulation.discretize, simulation.level2: pure,
                  built on models only; the exact discrete-time analysis reads them)
    2 analysis    frequency-domain, Riccati and covariance analysis
    3 simulation  time-domain flight, sensors, estimators; metrics
    4 data        readers, replay, peers, bench, sweep; identify, spectrum, design card and
                  the C export (they read recordings or run the engines)
    5 front ends  workbench.api (the public facade) and workbench.shell (CLI and
                  report); nothing in the library (layers 0-4) imports either, and
                  the facade uses the shell only to write the report

Imports inside functions count: a deferred import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "workbench"

LAYERS = {
    "workbench": 0, "workbench.validate": 0, "workbench.processes": 0,
    "workbench.scenario": 0, "workbench.scenarios": 0,
    "workbench.models": 1,
    # the discrete filters as they run (Tustin forms, level-2 state-space estimators):
    # pure definitions on models only, which the exact discrete-time analysis reads
    "workbench.simulation.discretize": 1, "workbench.simulation.level2": 1,
    "workbench.simulation._level2_fast": 1,
    "workbench.analysis": 2,
    "workbench.simulation": 3, "workbench.metrics": 3,
    "workbench.data": 4, "workbench.replay": 4, "workbench.peers": 4, "workbench.peers_pyins": 4,
    "workbench.bench": 4, "workbench.sweep": 4, "workbench.fleet": 4,
    "workbench.identify": 4, "workbench.spectrum": 4, "workbench.design_card": 4,
    "workbench.export": 4,
    "workbench.api": 5,
    "workbench.shell": 5,
}


def _modules() -> dict[str, Path]:
    out = {}
    for p in PACKAGE.rglob("*.py"):
        parts = list(p.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Modules of the package that ``name`` imports (at module level or inside functions)."""
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:
                sub = f"{mod}.{a.name}"
                found.add(sub if sub in MODULES else mod)
    return {m for m in found if m in MODULES and m != name}


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def layer(module: str) -> int:
    """Layer of a module: that of its longest prefix in :data:`LAYERS`."""
    parts = module.split(".")
    for i in range(len(parts), 0, -1):
        key = ".".join(parts[:i])
        if key in LAYERS:
            return LAYERS[key]
    raise KeyError(module)


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (a list of modules, first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state and (c := visit(t)):
                return c
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (c := visit(m)):
            return c
    return None


def test_every_module_has_a_layer():
    missing = [m for m in MODULES if not any(m == k or m.startswith(k + ".") for k in LAYERS)]
    assert not missing, f"add these modules to LAYERS: {missing}"


def test_graph_is_read():
    # the walk finds real edges (a parser that found nothing would pass the tests below)
    assert "workbench.models.filters" in GRAPH["workbench.analysis.exact"]
    assert "workbench.analysis.compare" in GRAPH["workbench.shell.commands.compare"]


def test_no_import_circle():
    c = _cycle(GRAPH)
    assert c is None, "import circle: " + " -> ".join(c)


def test_imports_point_inwards():
    bad = [f"{m} (layer {layer(m)}) imports {t} (layer {layer(t)})"
           for m, targets in GRAPH.items() for t in targets if layer(t) > layer(m)]
    assert not bad, "\n".join(bad)


def test_library_never_imports_the_front_ends():
    bad = [(m, t) for m, ts in GRAPH.items() if layer(m) < 5 for t in ts if layer(t) == 5]
    assert not bad
    # the facade reaches the shell only for the report writer and the design card's document
    assert {t for t in GRAPH["workbench.api"] if t.startswith("workbench.shell")} <= {
        "workbench.shell.documents", "workbench.shell.report.build", "workbench.shell.report.write",
        "workbench.shell.report.html", "workbench.shell.report.pdf"}
    assert not any(t == "workbench.api" for m, ts in GRAPH.items() if layer(m) < 5 for t in ts)


@pytest.mark.parametrize("graph,expect", [
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, True),
    ({"a": {"b"}, "b": {"c"}, "c": set()}, False),
    ({"a": {"a2"}, "a2": {"b"}, "b": {"a2"}}, True),
])
def test_cycle_finder(graph, expect):
    assert (_cycle(graph) is not None) == expect


def test_models_circle_would_be_caught():
    """The circle the package once had (models.filters importing analysis.riccati)."""
    g = {k: set(v) for k, v in GRAPH.items()}
    g["workbench.models.filters"].add("workbench.analysis.riccati")
    assert _cycle(g) is not None
    assert layer("workbench.analysis.riccati") > layer("workbench.models.filters")
