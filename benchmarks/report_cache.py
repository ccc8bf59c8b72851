"""Cold and warm ``workbench report`` wall time, with each part's share.

``python -m benchmarks.report_cache [--repeats N] [--quick]`` from the project root.

Each run is a fresh ``workbench report`` process writing HTML and PDF into a
temporary folder, with ``XDG_CACHE_HOME`` pointing at a temporary cache:

* **cold** — an empty cache (every recording replayed with every peer);
* **warm** — the cache the previous cold run filled.

Reported: the median wall time of each (the quoted figure is the median of 5;
``--quick`` runs 1 of each); the CPU time of the report process and its workers,
which does not depend on other jobs sharing the machine (on 2 free cores the wall
time is at least half of it); and, from the report's progress lines on stderr,
the share of the wall time between consecutive parts of the main process.  The
sections run in worker processes; the main process assembles the recordings' jobs
first, then collects the other sections in report order, so a part's share is how
long the main process waited for it: the critical path.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_LINE = re.compile(r"^\[report\s+([0-9.]+) s\] (.*)$")


def _part(msg: str) -> str:
    """Group progress messages into parts (drop per-item details)."""
    msg = msg.split(":")[0]
    return re.sub(r"\d+", "N", msg)[:60]


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def one_run(cache_home: Path, out: Path, extra=()) -> tuple[float, float, dict[str, float]]:
    """(wall s, CPU s of the report and its workers, {part: wall s})."""
    env = {**os.environ, "XDG_CACHE_HOME": str(cache_home),
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    code = "from workbench.shell.cli import main; raise SystemExit(main())"
    c0 = _children_cpu()
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code, "report", "--out", str(out), *extra],
                       capture_output=True, text=True, env=env, cwd=str(ROOT))
    wall = time.perf_counter() - t0
    cpu = _children_cpu() - c0
    if p.returncode != 0:
        raise RuntimeError(p.stderr[-2000:])
    marks = [(float(m.group(1)), m.group(2)) for ln in p.stderr.splitlines()
             if (m := _LINE.match(ln.strip()))]
    shares: dict[str, float] = defaultdict(float)
    ends = [t for t, _ in marks[1:]] + [wall]
    start = 0.0
    for (t, msg), end in zip(marks, ends, strict=True):
        shares["startup (imports)"] += t - start if start == 0.0 else 0.0
        shares[_part(msg)] += end - t
        start = t
    return wall, cpu, dict(shares)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.report_cache",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="one cold and one warm run")
    a = ap.parse_args(argv)
    n = 1 if a.quick else a.repeats
    res = {"cold": [], "warm": []}
    cpus = {"cold": [], "warm": []}
    shares = {"cold": [], "warm": []}
    for i in range(n):
        with tempfile.TemporaryDirectory(prefix="wb-bench-") as tmp:
            tmp = Path(tmp)
            for kind in ("cold", "warm"):
                w, c, s = one_run(tmp / "cache", tmp / f"out_{kind}")
                res[kind].append(w)
                cpus[kind].append(c)
                shares[kind].append(s)
                print(f"[bench] run {i + 1}/{n} {kind}: {w:.1f} s", file=sys.stderr, flush=True)
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    print(f"workbench report, {n} run(s) each, {os.cpu_count()} cores, load average "
          f"{load[0]:.1f} at the end")
    for kind in ("cold", "warm"):
        med = statistics.median(res[kind])
        print(f"\n{kind}: median {med:.1f} s wall (runs: "
              f"{', '.join(f'{x:.1f}' for x in res[kind])}); CPU of the report and its "
              f"workers median {statistics.median(cpus[kind]):.1f} s (load-independent; "
              f"wall >= CPU / {os.cpu_count()})")
        last = shares[kind][len(shares[kind]) // 2]
        tot = sum(last.values())
        for k, v in sorted(last.items(), key=lambda kv: -kv[1]):
            if v / tot >= 0.01:
                print(f"  {v:6.1f} s  {100 * v / tot:5.1f} %  {k}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
