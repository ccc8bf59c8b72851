"""``workbench fleet`` wall time: 2 workers against 1, growth with the number of files, and
the per-file overhead beside the replay's own time.

``python -m benchmarks.fleet [--copies 10,30,100] [--log PATH] [--json]`` from the project
root.  The folder holds N symbolic links to one shared log (default ``px4/sample.ulg``, the
shortest replay of the shared recordings; each link has its own name, so each is a file of
its own to the fleet).  Every run is a fresh ``workbench fleet DIR --no-cache`` process
(start-up, discovery, the worker processes' start and the writing of fleet.csv/html/json
included), with ``XDG_CACHE_HOME`` in a temporary folder:

* **growth** — ``--workers 2`` on 10, 30 and 100 copies, and the marginal time per file;
* **speed-up** — ``--workers 1`` against ``--workers 2`` on the 10 and the 30 copies
  (``--speedup``); the target on 2 cores is a ratio of at most 0.7.  The spawned
  worker's start-up (imports, the first file's compiled-code loading: about 5 s on a
  free core) is paid once, so the ratio falls towards 0.5 as the folder grows;
* **warm** — 3 copies with the cache filled (start-up, discovery and hashing only);
* **overhead** — in this process, :func:`workbench.tools.fleet.run_fleet` on 3 copies with one
  worker after a warm-up: per file the replay's own time (``replay()``), the reading,
  the extras (spectrum's vibration, the noise identification) and what the fleet adds
  around them; beside it a ``workbench replay FILE --json`` process, as run by hand.

The machine's load average is printed with the figures, and the CPU time of each run
(the command and its workers) over its wall time: the cores it actually obtained.  On
cores shared with other jobs a second worker may get no second core, and the ratio
then says nothing about the fleet.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _data() -> Path:
    return Path(os.environ.get("WORKBENCH_DATA", ROOT.parent / "shared" / "data")).resolve()


def _folder(base: Path, log: Path, n: int, tag: str = "copies") -> Path:
    d = base / f"{tag}_{n}"
    d.mkdir()
    for i in range(n):
        (d / f"flight_{i:03d}{log.suffix}").symlink_to(log)
    return d


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _cli(args: list[str], env: dict, cpu: list | None = None) -> tuple[float, dict]:
    """Wall time and JSON of one ``workbench`` process; its CPU time (with its workers')
    appended to ``cpu``."""
    c0 = _cpu()
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "workbench.shell.cli", *args, "--json"],
                       capture_output=True, text=True, env=env, cwd=ROOT)
    wall = time.perf_counter() - t0
    if cpu is not None:
        cpu.append(_cpu() - c0)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} exited {p.returncode}: {p.stderr[-500:]}")
    return wall, json.loads(p.stdout)


def run(copies=(10, 30, 100), log: Path | None = None, speedup_sizes=(10, 30)) -> dict:
    log = _data() / "px4" / "sample.ulg" if log is None else Path(log).resolve()
    out: dict = {"log": str(log), "copies": list(copies), "cpus": os.cpu_count(),
                 "load_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        env = {**os.environ, "XDG_CACHE_HOME": str(tmp / "cache"),
               "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
        folders = {n: _folder(tmp, log, n) for n in copies}
        fleet = ["fleet", "--out", str(tmp / "out"), "--no-cache"]
        growth, speedup = [], []
        for n in copies:              # each 1-worker run right after the 2-worker one
            cpu: list = []
            w2, d2 = _cli([*fleet, str(folders[n]), "--workers", "2"], env, cpu)
            growth.append({"files": n, "wall_s": w2, "per_file_s": w2 / n,
                           "inner_wall_s": d2["summary"]["wall_s"], "cpu_s": cpu[0],
                           "cores_used": cpu[0] / w2})
            if n in speedup_sizes:
                w1, d1 = _cli([*fleet, str(folders[n]), "--workers", "1"], env, cpu)
                assert d1["files"] == d2["files"], "1 and 2 workers disagree"
                speedup.append({"files": n, "workers_1_s": w1, "workers_2_s": w2,
                                "ratio": w2 / w1, "cpu_1_s": cpu[1], "cpu_2_s": cpu[0],
                                "cores_used_1": cpu[1] / w1, "cores_used_2": cpu[0] / w2})
        out["growth"], out["speedup"] = growth, speedup
        if len(growth) > 1:
            a, b = growth[0], growth[-1]
            out["marginal_per_file_s"] = (b["wall_s"] - a["wall_s"]) / (b["files"] - a["files"])
        out["overhead"], warm_dir = _overhead(tmp, log)
        ww, dw = _cli(["fleet", "--out", str(tmp / "out"), str(warm_dir), "--workers", "2"],
                      env)
        out["warm"] = {"files": len(dw["files"]), "wall_s": ww,
                       "inner_wall_s": dw["summary"]["wall_s"],
                       "cached": dw["summary"]["cached"]}
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "workbench.shell.cli", "replay", str(log),
                            "--json"], capture_output=True, env=env, cwd=ROOT)
        out["overhead"]["replay_cli_process_s"] = time.perf_counter() - t0
        assert p.returncode == 0
    out["load_after"] = os.getloadavg()
    return out


def _overhead(tmp: Path, log: Path) -> tuple[dict, Path]:
    from workbench.tools import fleet

    d = _folder(tmp, log, 3, "overhead")
    # warm-up (imports, numba caches), filling the cache the "warm" CLI run then reads
    fleet.run_fleet([d], workers=1, cache=fleet.FleetCache(tmp / "cache" / "workbench" / "fleet"))
    t0 = time.perf_counter()
    r = fleet.run_fleet([d], workers=1, cache=False)
    wall = time.perf_counter() - t0
    t = list(r.timings.values())

    def mean(k):
        return sum(x[k] for x in t) / len(t)

    return {"files": len(t), "wall_per_file_s": wall / len(t), "replay_s": mean("replay_s"),
            "read_s": mean("read_s"), "extras_s": mean("extras_s"),
            "worker_total_s": mean("total_s"),
            "fleet_around_s": wall / len(t) - mean("total_s")}, d


def markdown(r: dict) -> str:
    o = r["overhead"]
    lines = [f"Log: `{Path(r['log']).name}` × N symlinks, `--no-cache`, a fresh process per run; "
             f"{r['cpus']} CPUs, load average before {r['load_before'][0]:.1f}, after "
             f"{r['load_after'][0]:.1f}.", "",
             "| files | 2 workers wall s | per file s | CPU s (cores used) | 1 worker wall s | "
             "CPU s (cores used) | 2 / 1 |", "|---:|---:|---:|---:|---:|---:|---:|"]
    sp = {x["files"]: x for x in r["speedup"]}
    for g in r["growth"]:
        x = sp.get(g["files"])
        lines.append(f"| {g['files']} | {g['wall_s']:.1f} | {g['per_file_s']:.2f} | "
                     f"{g['cpu_s']:.0f} ({g['cores_used']:.2f}) | "
                     + (f"{x['workers_1_s']:.1f} | {x['cpu_1_s']:.0f} ({x['cores_used_1']:.2f}) "
                        f"| **{x['ratio']:.2f}** |" if x else "| | |"))
    w = r["warm"]
    lines += ["", f"Cache warm, {w['files']} files, 2 workers: {w['wall_s']:.1f} s "
              f"({w['inner_wall_s']:.2f} s inside the command: discovery and hashing)."]
    if "marginal_per_file_s" in r:
        lines.append(f"Marginal time per file, {r['growth'][0]['files']} → "
                     f"{r['growth'][-1]['files']} files: {r['marginal_per_file_s']:.2f} s.")
    lines += ["", f"Per file, one worker, warm ({o['files']} files): wall "
              f"{o['wall_per_file_s']:.2f} s = replay() {o['replay_s']:.2f} s + reading "
              f"{o['read_s']:.2f} s + vibration "
              f"and noise {o['extras_s']:.2f} s + around them {o['fleet_around_s']:.3f} s; "
              f"one `workbench replay FILE --json` process: {o['replay_cli_process_s']:.1f} s."]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.fleet",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--copies", default="10,30,100", help="folder sizes (default 10,30,100)")
    ap.add_argument("--log", default=None, help="the log to copy (default px4/sample.ulg)")
    ap.add_argument("--speedup", default="10,30",
                    help="folder sizes also run with 1 worker (default 10,30)")
    ap.add_argument("--json", action="store_true", help="print the JSON document")
    a = ap.parse_args(argv)
    copies = tuple(int(x) for x in a.copies.split(",") if x.strip())
    r = run(copies, a.log, tuple(int(x) for x in a.speedup.split(",") if x.strip()))
    print(json.dumps(r, indent=1) if a.json else markdown(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
