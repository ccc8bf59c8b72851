"""The package's imports point inwards only and form no circle (read with ast, nothing imported).

One folder, one layer.  Layers, innermost first; a module may import modules of its own
layer or of an inner one, never of an outer one::

    0 core        workbench (the root package), workbench.core: geometry, validation,
                  random processes, physical constants, shared compiled kernels
    1 scenario    the scenario loader and the shipped scenario TOMLs
    2 models      transfer-function and error models, the discrete filters as they run
                  (discretize, the level-2 state-space estimators): pure definitions
    3 analysis    frequency-domain, Riccati, covariance, tuning, robustness, claims
    4 estimators  estimator engines: level 1 (GV/AV, inertial), the closed double deck
                  and its alignment
    5 simulation  flight, sensors, GNSS, strapdown, Monte Carlo, prediction, statistics,
                  scoring, results and figures
    6 data        readers of real recordings, the Recording type, what a recording says
                  about its IMU
    7 evaluation  replay on recordings, peer libraries, metrics, noise identification,
                  spectra, design cards
    8 tools       the benchmark, the parameter sweep, the C export
    9 front ends  workbench.api (the public facade), workbench.shell (CLI and
                  report) and ``python -m workbench``; nothing in the library
                  (layers 0-8) imports either, and the facade uses the shell only
                  to write the report

Inside a layer the folders' sub-packages and loose modules (``workbench.evaluation.replay``,
``workbench.evaluation.peers``, ``workbench.evaluation.metrics``...) form no circle either.

Imports inside functions count: a deferred import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "workbench"

LAYERS = {
    "workbench": 0, "workbench.core": 0,
    "workbench.scenario": 1,
    "workbench.models": 2,
    "workbench.analysis": 3,
    "workbench.estimators": 4,
    "workbench.simulation": 5,
    "workbench.data": 6,
    "workbench.evaluation": 7,
    "workbench.tools": 8,
    "workbench.api": 9,
    "workbench.__main__": 9,
    "workbench.shell": 9,
}
#: The outermost layer (the front ends).
FRONT = max(LAYERS.values())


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


def _outward(graph: dict[str, set[str]]) -> list[str]:
    """The imports of ``graph`` that run back up (to an outer layer)."""
    return [f"{m} (layer {layer(m)}) imports {t} (layer {layer(t)})"
            for m, targets in graph.items() for t in targets if layer(t) > layer(m)]


def _unit(module: str) -> str:
    """The folder-level unit of a module: ``workbench.<folder>.<module or sub-package>``."""
    return ".".join(module.split(".")[:3])


def _unit_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for m, ts in graph.items():
        out.setdefault(_unit(m), set()).update(_unit(t) for t in ts if _unit(t) != _unit(m))
    return out


def test_imports_point_inwards():
    bad = _outward(GRAPH)
    assert not bad, "\n".join(bad)


def test_no_circle_between_units():
    c = _cycle(_unit_graph(GRAPH))
    assert c is None, "circle between sub-packages: " + " -> ".join(c)


def test_every_folder_is_a_layer():
    folders = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert {f"workbench.{f}" for f in folders} <= set(LAYERS)
    loose = [p.name for p in PACKAGE.glob("*.py") if p.name not in ("__init__.py", "api.py")]
    assert len(loose) <= 6, loose


@pytest.mark.parametrize("module,target", [
    ("workbench.analysis.covariance", "workbench.simulation.montecarlo"),
    ("workbench.models.filters", "workbench.analysis.riccati"),
    ("workbench.core.geometry", "workbench.data.recording"),
    ("workbench.data.recording", "workbench.evaluation.metrics"),
])
def test_an_import_back_up_would_fail(module, target):
    g = {k: set(v) for k, v in GRAPH.items()}
    g[module].add(target)
    assert _outward(g) == [f"{module} (layer {layer(module)}) imports {target} "
                           f"(layer {layer(target)})"]


def test_peers_and_replay_circle_would_be_caught():
    """The circle the package once had: the peers importing the replay's settings."""
    assert not any(t.startswith("workbench.evaluation.replay")
                   for m, ts in GRAPH.items() if m.startswith("workbench.evaluation.peers")
                   for t in ts)
    g = {k: set(v) for k, v in GRAPH.items()}
    g["workbench.evaluation.peers.pyins"].add("workbench.evaluation.replay.settings")
    assert _cycle(_unit_graph(g)) is not None


def test_library_never_imports_the_front_ends():
    bad = [(m, t) for m, ts in GRAPH.items() if layer(m) < FRONT for t in ts if layer(t) == FRONT]
    assert not bad
    # the facade reaches the shell only for the report writer and the design card's document
    assert {t for t in GRAPH["workbench.api"] if t.startswith("workbench.shell")} <= {
        "workbench.shell.documents", "workbench.shell.report.build", "workbench.shell.report.write",
        "workbench.shell.report.html", "workbench.shell.report.pdf"}
    assert not any(t == "workbench.api" for m, ts in GRAPH.items() if layer(m) < FRONT for t in ts)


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
