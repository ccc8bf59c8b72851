"""``workbench bench [--quick] [--json]``: estimator throughput against a same-process baseline."""

from __future__ import annotations

import argparse
import sys

from workbench.shell.tables import text_table

NAME = "bench"
HELP = ("throughput of the estimators and peers against scipy.signal.sosfilt measured in the "
        "same run")


def add_arguments(p) -> None:
    p.add_argument("--quick", action="store_true",
                   help="throughput only (10^6 samples, short peer slices); no Monte Carlo / "
                        "report wall times")
    p.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)  # tests: 4000 samples
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the synthetic data")


def run(args) -> dict:
    from workbench.tools.bench import run_bench

    if args.seed < 0:
        raise ValueError(f"--seed must be non-negative, got {args.seed}")
    mode = "tiny" if args.tiny else ("quick" if args.quick else "full")

    def progress(msg: str) -> None:
        sys.stderr.write(f"[bench] {msg}\n")
        sys.stderr.flush()

    return run_bench(mode, args.seed, progress)


def _r(x: float) -> str:
    return f"{x:.3g}"


def render(r: dict) -> str:
    base = r["baseline_sosfilt_samples_per_s"]
    rows = [["level 1 (full estimator)", _r(r["level1_samples_per_s"]), str(r["samples"]),
             _r(r["level1_ratio_to_baseline"])],
            [f"sosfilt order {r['baseline_filter_order']}, 3 axes (baseline)", _r(base),
             str(r["samples"]), "1"]]
    for name, p in r["peers"].items():
        rows.append([f"peer {name}", _r(p["samples_per_s"]), str(p["samples"]),
                     _r(p["samples_per_s"] / base)])
    for name, e in r["level2"].items():
        rows.append([f"level 2 {name} ({e['states']} states)", _r(e["samples_per_s"]),
                     str(r["samples"]), _r(e["samples_per_s"] / base)])
        rows.append([f"  sosfilt order {e['states']}, 2 axes x 2 (matched)",
                     _r(e["matched_baseline_sosfilt_samples_per_s"]), str(r["samples"]),
                     _r(e["matched_baseline_sosfilt_samples_per_s"] / base)])
    lines = [f"bench ({r['mode']}, threads: {r['threads']}); ratio = samples/s over the "
             "level-1 sosfilt baseline", "",
             text_table(["what", "samples/s", "samples", "ratio"], rows)]
    if "montecarlo" in r:
        mc = r["montecarlo"]
        lines.append("")
        lines.append(f"default Monte Carlo, {mc['runs']} runs x both levels: {mc['wall_s']:.1f} s "
                     f"(level 1 {mc['level1_s']:.1f} s, level 2 {mc['level2_s']:.1f} s), peak "
                     f"{mc['peak_rss_bytes'] / 1e6:.0f} MB; {mc['small']['runs']} runs: "
                     f"{mc['small']['wall_s']:.1f} s, {mc['small']['peak_rss_bytes'] / 1e6:.0f} MB")
    fl = r.get("flight", {})
    if "double_deck_samples_per_s" in fl:
        lines.append("")
        lines.append(f"NaveGo flight, {fl['samples']} samples: closed double deck "
                     f"{fl['double_deck_samples_per_s']:.3g} samples/s (numba compile "
                     f"{fl['double_deck_compile_s']:.1f} s)" + (
                         f"; python-ins EKF {fl['pyins_samples_per_s']:.3g} samples/s (numba "
                         f"compile {fl['pyins_compile_s']:.1f} s); ratio {fl['speed_ratio']:.3g}"
                         if "speed_ratio" in fl else f"; {fl.get('note', '')}"))
    elif fl.get("note"):
        lines.append(f"NaveGo flight: {fl['note']}")
    lf = r.get("level1_floor")
    if lf:
        ns, rat = lf["ns_per_sample"], lf["ratio_to_sosfilt"]
        lines.append("")
        lines.append(f"level-1 floor, same {lf['samples']} samples, ns/sample (throughput / "
                     "sosfilt): " + ", ".join(f"{k} {v:.0f} ({rat.get(k, 1.0):.2f})"
                                            for k, v in ns.items())
                     + (f"; {lf['note']}" if "note" in lf else
                        f"; C = {lf['estimator']} export, {lf['c_flags']}"))
    if "report" in r:
        cold, warm = r["report"]["cold"], r["report"]["warm"]
        lines.append(f"default report: cold {cold['wall_s']:.1f} s, warm (cached) "
                     f"{warm['wall_s']:.1f} s, peak {cold['peak_rss_bytes'] / 1e6:.0f} MB")
    lines.append("")
    lines.append("targets:")
    for k, t in r["targets"].items():
        lines.append(f"  {k:28s} {t['value']:.4g}  goal {t['goal']:8s} "
                     f"{'met' if t['met'] else 'NOT met'}")
    return "\n".join(lines)
