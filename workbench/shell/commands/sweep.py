"""``workbench sweep [SPEC.toml] [--set KEY=V1,V2 ...]``: Monte Carlo over a parameter grid.

Writes ``sweep.csv``, ``sweep.json`` and ``sweep_heatmap.svg`` into ``--out``
atomically (all or nothing); see :mod:`workbench.tools.sweep` for the grid, seeds and
where the points run (local processes, or ``--scheduler`` a Dask cluster).
"""

from __future__ import annotations

import io
import sys
import time
from pathlib import Path

from workbench.shell.tables import text_table

NAME = "sweep"
HELP = "Monte Carlo at every point of a grid (time constants, sensor grade, GNSS noise, outage)"


def add_arguments(p) -> None:
    p.add_argument("spec", nargs="?", default=None, metavar="SPEC.toml",
                   help="sweep spec TOML (grid, runs, seed, levels, scenario, ...)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="grid parameter and its values (scenario key such as level1.T, "
                        "gnss.position_sigma_m, or sensor_grade, outage_s); repeatable")
    p.add_argument("--runs", type=int, default=None, metavar="N", help="runs per point (default 5)")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="root seed (default 1)")
    p.add_argument("--levels", default=None, metavar="LIST", help="level1,level2 (default both)")
    p.add_argument("--scenario", default=None, metavar="FILE", help="scenario overlay TOML")
    p.add_argument("--seed-mode", default=None, choices=["common", "per_point"],
                   help="common random numbers (default) or a seed per point")
    p.add_argument("--outage-s", type=float, default=None, metavar="S",
                   help="GNSS outage length when outage_s is not swept (default 60)")
    p.add_argument("--metric", default=None, metavar="NAME", help="heat-map metric")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local processes (default: number of CPUs; 1 = this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on an existing Dask distributed scheduler, e.g. tcp://host:8786")
    p.add_argument("--out", default="sweep", metavar="DIR", help="output folder (default sweep/)")


def _value(text: str):
    t = text.strip()
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        return t  # a grade name


def _grid(items: list[str]) -> dict:
    grid = {}
    for item in items:
        key, sep, vals = item.partition("=")
        if not sep or not key.strip() or not vals.strip():
            raise ValueError(f"--set must look like KEY=V1,V2,..., got {item!r}")
        grid[key.strip()] = [_value(v) for v in vals.split(",") if v.strip()]
    return grid


def run(args) -> dict:
    from workbench.tools import sweep
    from workbench.shell.report.write import write_atomic

    grid = _grid(args.set)
    over = {"runs": args.runs, "seed": args.seed, "scenario": args.scenario,
            "seed_mode": args.seed_mode, "outage_s": args.outage_s, "metric": args.metric,
            "levels": None if args.levels is None else tuple(
                x.strip() for x in args.levels.split(",") if x.strip())}
    if args.spec is not None:
        spec = sweep.load_spec(args.spec, **over)
        if grid:
            spec = sweep.SweepSpec(**{**spec.__dict__, "grid": {**spec.grid, **grid}})
    else:
        spec = sweep.SweepSpec(grid=grid, **{k: v for k, v in over.items() if v is not None})
    spec = spec.validated()
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    t0 = time.perf_counter()

    def progress(done, total):
        sys.stderr.write(f"[sweep {time.perf_counter() - t0:6.1f} s] {done}/{total} points\n")
        sys.stderr.flush()

    res = sweep.run_sweep(spec, workers=args.workers, scheduler=args.scheduler, progress=progress)
    fig = sweep.heatmap(res, spec.metric)
    svg = io.BytesIO()
    fig.savefig(svg, format="svg", metadata={"Date": None})
    written = write_atomic({out / "sweep.csv": sweep.to_csv(res).encode(),
                            out / "sweep.json": sweep.to_json(res).encode(),
                            out / "sweep_heatmap.svg": svg.getvalue()})
    return {**res, "written": [str(p) for p in written],
            "elapsed_s": time.perf_counter() - t0}


def render(r: dict) -> str:
    shown = [m for m in r["metrics"] if m.endswith(("rms_roll_deg", "rms_x_m", "autonomy_s"))][:6]
    rows = [[*(f"{row['point'][p]:g}" for p in r["params"]),
             *("—" if row["metrics"][m] is None else f"{row['metrics'][m]:.4g}" for m in shown)]
            for row in r["rows"]]
    lines = [f"sweep: {len(r['rows'])} points x {r['runs']} runs, seed {r['seed']} "
             f"({r['seed_mode']}), {r['elapsed_s']:.1f} s", "",
             text_table([*r["params"], *shown], rows), "", "written:", *r["written"]]
    return "\n".join(lines)
