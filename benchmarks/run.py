"""Run the benchmarks: ``python -m benchmarks.run [--quick] [--json]`` from the project root.

The same measurements as ``workbench bench`` (library: :mod:`workbench.tools.bench`);
prints the table (or the JSON document) and, with ``--markdown``, the README
table.  Throughput is measured in a fresh interpreter with one BLAS/OpenMP
thread, against ``scipy.signal.sosfilt`` measured in that same interpreter.
"""

from __future__ import annotations

import argparse
import sys


def markdown(r: dict) -> str:
    """The measured table in Markdown (for the README)."""
    base = r["baseline_sosfilt_samples_per_s"]
    rows = [("level 1, full estimator (GV, compensation, calibration, turn cut-off)",
             r["level1_samples_per_s"], r["samples"]),
            (f"scipy.signal.sosfilt, order {r['baseline_filter_order']}, 3 axes (baseline)",
             base, r["samples"])]
    for name, p in r["peers"].items():
        rows.append((f"peer {name}", p["samples_per_s"], p["samples"]))
    for name, e in r["level2"].items():
        rows.append((f"level 2 {name} ({e['states']} states, 2 axes)", e["samples_per_s"],
                     r["samples"]))
        rows.append((f"sosfilt order {e['states']}, 2 axes x [Z1, Z2] (matched baseline)",
                     e["matched_baseline_sosfilt_samples_per_s"], r["samples"]))
    lf = r.get("level1_floor")
    if lf:
        what = {"numba_level1": "level-1 floor: level 1 numba core (same data)",
                "numba_inertial": f"level-1 floor: {lf['estimator']} numba engine",
                "c": f"level-1 floor: {lf['estimator']} exported C ({lf.get('c_flags', '')})"}
        for k, label in what.items():
            if k in lf["ns_per_sample"]:
                rows.append((label, 1e9 / lf["ns_per_sample"][k], lf["samples"]))
        rows.append(("level-1 floor: sosfilt order 3, 3 axes (same data)",
                     1e9 / lf["ns_per_sample"]["sosfilt"], lf["samples"]))
    out = ["| what | samples/s | samples | / baseline |", "|---|---:|---:|---:|"]
    out += [f"| {w} | {v:.3g} | {n} | {v / base:.3g} |" for w, v, n in rows]
    if "montecarlo" in r:
        mc = r["montecarlo"]
        out.append(f"| default Monte Carlo, {mc['runs']} runs × 600 s × 200 Hz, both levels | "
                   f"{mc['wall_s']:.1f} s wall | peak {mc['peak_rss_bytes'] / 1e6:.0f} MB | |")
    if "report" in r:
        cold, warm = r["report"]["cold"], r["report"]["warm"]
        out.append(f"| default `workbench report` | cold {cold['wall_s']:.1f} s, warm "
                   f"{warm['wall_s']:.1f} s wall | peak {cold['peak_rss_bytes'] / 1e6:.0f} MB | |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.run",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="throughput only")
    ap.add_argument("--json", action="store_true", help="print the JSON document")
    ap.add_argument("--markdown", action="store_true", help="print the README table")
    a = ap.parse_args(argv)
    from workbench.tools.bench import run_bench
    from workbench.shell.commands.bench import render
    from workbench.shell.jsonout import dumps

    r = run_bench("quick" if a.quick else "full",
                  progress=lambda m: print(f"[bench] {m}", file=sys.stderr, flush=True))
    print(dumps(r) if a.json else (markdown(r) if a.markdown else render(r)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
