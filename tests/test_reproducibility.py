"""The same seed and inputs give byte-identical results.

Two fresh interpreters (different ``PYTHONHASHSEED``, so set/dict ordering that
depends on string hashing would show) each run ``analyze``, ``riccati``,
``compare``, ``simulate level1``, ``simulate level2`` (a short mission overlay,
``--runs 2``) and ``replay`` (a BROAD recording, ``--peers none``) through
:func:`workbench.shell.cli.main` — the console script's own entry point — and
build the report's findings with
:func:`workbench.shell.report.build.build_document`.  The JSON stdout of every
command and every table of the report must be identical byte for byte.

The two interpreters run concurrently (the commands share one interpreter each
so the ~3 s import cost is paid twice, not twelve times).  The report is built
*without* its real-recordings section (``SECTION_BUILDERS`` patched in the
child): that section replays every shared file (~1 min) and its replay path is
covered by the ``replay`` command here.  A fresh process per build matters: a
second build in the same process could reuse cached tunings and prove nothing.

A Monte Carlo must not depend on how its runs are chunked either, nor on whether its
frequency-separation check runs in a worker process (``workers=2``)
(``montecarlo.chunk_runs`` 1 vs 2 for 2 runs; the analogue of 1 vs several
workers — the sweep tests cover worker processes): the per-run random streams
are derived from the seed and the run index, not from the chunk, and every sum
is taken run by run, so the JSON is byte-identical.

The compiled level-1 kernels give the same bits freshly compiled and loaded from numba's
cache (a fresh interpreter on an empty cache, then one loading it), and no compiled
kernel uses ``fastmath`` (docs/reproducibility.md).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import _synth as S
from workbench.scenario import Scenario, load_scenario
from workbench.shell.jsonout import dumps
from workbench.simulation import montecarlo, montecarlo_level2

BROAD = "broad/02_undisturbed_slow_rotation_B.hdf5"

COMMANDS = {
    "analyze": ["analyze", "--T", "0.7", "--json"],
    "riccati": ["riccati", "--sa", "1e-4", "--rx", "1.25", "--rv", "5e-4", "--json"],
    "compare": ["compare", "--scenario", "{mission}", "--json"],
    "simulate_level1": ["simulate", "level1", "--runs", "2", "--seed", "5", "--scenario",
                        "{mission}", "--json"],
    "simulate_level2": ["simulate", "level2", "--runs", "2", "--seed", "5", "--scenario",
                        "{mission}", "--json"],
    "replay": ["replay", "{broad}", "--peers", "none", "--json"],
}

#: Child program: run every command in-process, write stdout/exit code per command,
#: then build the report (without the recordings section) and dump every table.
CHILD = r"""
import contextlib, io, json, sys
from pathlib import Path
from workbench.shell.cli import main
out, mission = Path(sys.argv[1]), sys.argv[2]
commands = json.loads(sys.argv[3])
for name, argv in commands.items():
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(argv)
    (out / f"{name}.json").write_text(buf.getvalue())
    (out / f"{name}.rc").write_text(str(code))
import workbench.shell.report.build as b
b.SECTION_BUILDERS = tuple(r for r in b.SECTION_BUILDERS if not r.endswith(":section_recordings"))
doc = b.build_document(b.ReportOptions(runs=2, seed=1, scenario=mission, cache=False),
                       parallel=False)   # each interpreter computes every section itself
tables = [[s.title, blk.head, blk.rows, blk.caption] for s in doc.sections[:-1]
          for blk in s.blocks if type(blk).__name__ == "Table"]
texts = [[s.title, getattr(blk, "text")] for s in doc.sections[:-1] for blk in s.blocks
         if hasattr(blk, "text")]
(out / "report_tables.json").write_text(json.dumps({"tables": tables, "texts": texts}))
"""


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory, data_dir):
    root = tmp_path_factory.mktemp("repro")
    mission = root / "mission.toml"
    mission.write_text(S.SHORT_MISSION)
    cmds = {k: [a.format(mission=mission, broad=data_dir / BROAD) for a in v]
            for k, v in COMMANDS.items()}
    procs, dirs = [], []
    for i, hashseed in enumerate(("0", "12345")):
        d = root / f"run{i}"
        d.mkdir()
        env = dict(os.environ, PYTHONHASHSEED=hashseed)
        procs.append(subprocess.Popen([sys.executable, "-c", CHILD, str(d), str(mission),
                                       json.dumps(cmds)], env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True))
        dirs.append(d)
    for p in procs:
        _, err = p.communicate(timeout=900)  # a cold numba cache compiles every kernel
        assert p.returncode == 0, err[-3000:]
    return dirs


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_json_stdout_is_byte_identical_across_processes(two_runs, name):
    a, b = ((d / f"{name}.json").read_bytes() for d in two_runs)
    assert all((d / f"{name}.rc").read_text() == "0" for d in two_runs)
    doc = json.loads(a)  # one valid JSON document, not empty
    assert doc
    assert a == b, f"{name}: JSON differs between two runs with the same seed and inputs"


def test_simulate_json_records_its_seed_and_runs(two_runs):
    for name in ("simulate_level1", "simulate_level2"):
        doc = json.loads((two_runs[0] / f"{name}.json").read_text())
        assert doc["runs"] == 2 and doc["seed"] == 5


def test_report_findings_are_identical_across_processes(two_runs):
    a, b = (json.loads((d / "report_tables.json").read_text()) for d in two_runs)
    fa = next(t for t in a["tables"] if t[0] == "Claims")
    fb = next(t for t in b["tables"] if t[0] == "Claims")
    assert len(fa[2]) >= 5  # level-1, Riccati, covariance, simulation, autonomy findings
    for ra, rb in zip(fa[2], fb[2], strict=True):
        assert ra == rb
    # and every other table and paragraph of the report (the reproducibility section,
    # which states the run time, is excluded in the child)
    assert a["tables"] == b["tables"]
    assert a["texts"] == b["texts"]


@pytest.fixture(scope="module")
def mission_scenario(tmp_path_factory):
    p = tmp_path_factory.mktemp("sc") / "mission.toml"
    p.write_text(S.SHORT_MISSION)
    return load_scenario(p)


def _with_chunk(sc: Scenario, n: int) -> Scenario:
    return sc.overlay({"montecarlo": {"chunk_runs": n}})


_CHUNKED: dict = {}


def _chunked(sc: Scenario, level: str) -> tuple[str, str]:
    """JSON of a 2-run simulation (seed 3) in chunks of 1 and of 2 runs (computed once)."""
    if level not in _CHUNKED:
        fn = montecarlo.simulate_level1 if level == "level1" else montecarlo_level2.simulate_level2
        _CHUNKED[level] = tuple(dumps(fn(_with_chunk(sc, n), 2, 3)) for n in (1, 2))
    return _CHUNKED[level]


@pytest.mark.parametrize("level", ["level1", "level2"])
def test_simulate_does_not_depend_on_chunking(mission_scenario, level):
    one, two = _chunked(mission_scenario, level)
    assert one == two
    assert json.loads(one)["runs"] == 2


def test_a_different_seed_gives_a_different_simulation(two_runs, mission_scenario):
    """The byte-identity above is not vacuous: the seed does reach the result."""
    from workbench.shell.documents import simulate_document
    from workbench.simulation.results import MonteCarloResult

    other = dumps(simulate_document(MonteCarloResult.from_simulation(
        "level1", montecarlo.simulate_level1(mission_scenario, 2, 6))))
    ref = (Path(two_runs[0]) / "simulate_level1.json").read_text()
    a, b = json.loads(ref), json.loads(other)
    assert a.keys() == b.keys() and a["estimators"].keys() == b["estimators"].keys()
    assert a["estimators"]["paper3"].keys() == b["estimators"]["paper3"].keys()
    assert a["estimators"] != b["estimators"]


@pytest.mark.parametrize("level", ["level1", "level2"])
def test_simulate_does_not_depend_on_the_worker_process(mission_scenario, level):
    """``workers=2`` runs the frequency-separation check in a spawned process; the JSON
    is that of one process, byte for byte (its random streams are the run's own)."""
    fn = montecarlo.simulate_level1 if level == "level1" else montecarlo_level2.simulate_level2
    one = _chunked(mission_scenario, level)[1]
    two = dumps(fn(_with_chunk(mission_scenario, 2), 2, 3, workers=2))
    assert one == two
    assert "separation" in json.loads(two)


#: Child program for the compiled-kernel test: the level-1 engine on two runs, either
#: both at once (``numba.prange`` kernel ``core``) or run by run (``core_serial``, the
#: kernel of a one-run chunk); prints the SHA-256 of every run's output bytes.
KERNEL_CHILD = r"""
import hashlib, json, sys
import numpy as np
from workbench.estimators import level1 as l1
rng = np.random.default_rng(7)
n = 24000                                    # 120 s at 200 Hz, two 15 s turns
t = np.arange(n) / 200.0
gyro = 0.01 + 0.02 * rng.standard_normal((2, n, 3))
gyro[..., 2] += np.where((t % 60.0) < 15.0, 0.2, 0.0)
accel = np.array([0.0, 0.0, -9.80665]) + 0.3 * rng.standard_normal((2, n, 3))
cfg = l1.Level1Config(filter="paper3", T=1.0, gv_correction=True, calibration=True,
                      calibration_tau=20.0, turn_threshold=float(np.deg2rad(5.0))).validated()

def digests(res, runs):
    return [hashlib.sha256(b"".join(np.ascontiguousarray(np.asarray(x)[r]).tobytes()
                                    for x in (res.down, res.gyro_bias, res.turning,
                                              res.gv_down, res.av_down))).hexdigest()
            for r in runs]

out = {"both": digests(l1.estimate(t, gyro, accel, cfg), (0, 1))}
if sys.argv[1] == "single":
    out["single"] = [digests(l1.estimate(t, gyro[r:r + 1], accel[r:r + 1], cfg), (0,))[0]
                     for r in (0, 1)]
print(json.dumps(out))
"""


def _kernel_child(mode: str, cache_dir: Path) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    p = subprocess.run([sys.executable, "-c", KERNEL_CHILD, mode], env=env,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.splitlines()[-1])


def test_compiled_level1_gives_the_same_bits_fresh_and_from_the_cache(tmp_path):
    """numba's machine code for a kernel differs between a fresh compilation and one
    loaded from its cache (and between the serial and the ``prange`` kernel); only
    IEEE-ordered arithmetic (no ``fastmath``) makes both give the same bits.  The first
    interpreter compiles the two-run kernel into an empty cache; the second loads it and
    compiles the one-run kernel afresh, as a test worker does after another has filled
    the cache."""
    first = _kernel_child("both", tmp_path)
    assert any(tmp_path.rglob("*.nbi")), "the first interpreter wrote no numba cache"
    second = _kernel_child("single", tmp_path)
    assert second["both"] == first["both"]        # cached vs freshly compiled `core`
    assert second["single"] == first["both"]      # `core_serial` vs `core`, run by run
    assert first["both"][0] != first["both"][1]   # the two runs do differ


def _numba_modules() -> list[str]:
    root = Path(__file__).resolve().parents[1] / "workbench"
    return sorted(".".join(p.relative_to(root.parent).with_suffix("").parts)
                  for p in root.rglob("*.py") if "numba" in p.read_text(encoding="utf-8"))


def test_no_compiled_kernel_uses_fastmath():
    """``fastmath`` lets LLVM reassociate and fuse (FMA) as each compilation sees fit,
    which is what made one-run and two-run chunks differ in the last bits; every
    compiled kernel of the library keeps IEEE order."""
    import importlib

    from numba.core.registry import CPUDispatcher

    kernels = {}
    for mod in _numba_modules():
        m = importlib.import_module(mod.removesuffix(".__init__"))
        kernels.update({f"{mod}.{k}": v for k, v in vars(m).items()
                        if isinstance(v, CPUDispatcher) and v.__module__ == m.__name__})
    assert len(kernels) >= 10
    fast = sorted(k for k, v in kernels.items() if v.targetoptions.get("fastmath"))
    assert not fast, f"compiled with fastmath: {fast}"
