"""``workbench fleet PATH...``: every recording under the paths replayed and summarised.

Writes ``fleet.csv``, ``fleet.html`` and ``fleet.json`` into ``--out`` atomically (all
or nothing: an interrupt leaves the previous files as they were); see
:mod:`workbench.tools.fleet` for what each entry holds, the cache and where files run.
"""

from __future__ import annotations

import sys
from pathlib import Path

NAME = "fleet"
HELP = ("replay every recording under the given files and folders (any kind replay reads) on "
        "local processes or a Dask cluster, and summarise each flight: default estimator and "
        "best peer, vibration, clipping, GNSS delay, identified noise")


def add_arguments(p) -> None:
    p.add_argument("paths", nargs="+", metavar="PATH", help="recordings or folders of them")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local processes (default: number of CPUs; 1 = this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="run on an existing Dask distributed scheduler, e.g. tcp://host:8786")
    p.add_argument("--out", default="reports/fleet", metavar="DIR",
                   help="output folder (default reports/fleet/)")
    p.add_argument("--peers", default=None, metavar="LIST",
                   help="comma-separated peer libraries, 'all' or 'none' (default: replay's, "
                        "the fast ones)")
    p.add_argument("--no-cache", action="store_true",
                   help="recompute every file (default: reuse cached entries)")


def _peers(spec: str) -> tuple:
    """``--peers``: a comma-separated list, ``all`` or ``none`` (as ``replay --peers``)."""
    from workbench.evaluation.peers.attitude import ALL_PEERS
    from workbench.core.validate import choice

    s = spec.strip().lower()
    if s in ("none", ""):
        return ()
    if s == "all":
        return tuple(ALL_PEERS)
    return tuple(choice("peer", x.strip(), ALL_PEERS) for x in s.split(",") if x.strip())


class _Bar:
    """tqdm bar on stderr, a file per step."""

    def __init__(self):
        self.bar = None

    def __call__(self, done: int, total: int, entry: dict | None) -> None:
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, file=sys.stderr, unit="file", desc="fleet",
                            leave=False, mininterval=0.5)
        if entry is None:
            self.bar.refresh()
            return
        self.bar.set_postfix_str(f"{Path(entry['path']).name[:30]} {entry['status']}")
        self.bar.update(1)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def run(args) -> dict:
    import io

    import matplotlib.pyplot as plt

    from workbench.tools import fleet
    from workbench.shell.fleet_html import render_fleet_html
    from workbench.shell.jsonout import dumps
    from workbench.shell.report.write import write_atomic

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    settings = fleet.FleetSettings.default()
    if args.peers is not None:
        settings = fleet.FleetSettings(peers=_peers(args.peers))
    bar = _Bar()
    try:
        res = fleet.run_fleet(args.paths, workers=args.workers, scheduler=args.scheduler,
                              settings=settings, cache=not args.no_cache, progress=bar)
    finally:
        bar.close()
    doc = res.to_dict()
    fig = res.plot()
    svg = io.BytesIO()
    fig.savefig(svg, format="svg", metadata={"Date": None})
    plt.close(fig)
    written = write_atomic({out / "fleet.csv": res.to_csv().encode(),
                            out / "fleet.html": render_fleet_html(doc, svg.getvalue()),
                            out / "fleet.json": (dumps(doc) + "\n").encode()})
    doc["summary"]["written"] = [str(p) for p in written]
    return doc


def _f(x, spec):
    return "—" if x is None else format(x, spec)


def render(r: dict) -> str:
    from workbench.shell.tables import text_table

    rows = []
    for e in r["files"]:
        what = e["error"] or e["reason"] or "; ".join(e["flags"])
        rows.append([Path(e["path"]).name, e["kind"], e["status"],
                     _f(e["duration_s"], ".1f"), _f(e["rms_inclination_deg"], ".3f"),
                     e["best_peer"] or "—", _f(e["best_peer_rms_inclination_deg"], ".3f"),
                     _f(e["vibration_accel_rms_mps2"], ".2f"),
                     _f(e["vibration_hf_rms_mps2"], ".2f"), _f(e["clipped_samples"], "d"),
                     _f(e["gyro_noise_density_dps_rthz"], ".3g"), what[:70]])
    s = r["summary"]
    lines = [f"fleet: {s['files']} files, {s['ok']} ok, {s['errors']} errors, {s['skipped']} "
             f"skipped, {s['flagged']} flagged; {s['computed']} computed, {s['cached']} cached, "
             f"{s['wall_s']:.1f} s", "",
             text_table(["file", "kind", "status", "dur s", "RMS deg", "best peer", "peer deg",
                         "accel m/s2", "vib m/s2", "clipped", "gyro dps/rtHz",
                         "flags / message"], rows),
             "", "written:", *s.get("written", [])]
    return "\n".join(lines)
