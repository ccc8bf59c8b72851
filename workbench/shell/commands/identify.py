"""``workbench identify``: noise identification from a static recording, written as a scenario."""

from __future__ import annotations

import sys
from pathlib import Path

NAME = "identify"
HELP = ("Allan-deviation noise identification of the gyros and accelerometers on a rest "
        "segment of a recording; writes a scenario TOML with the identified figures")


def add_arguments(p) -> None:
    p.add_argument("file", metavar="FILE", help="the recording (any kind replay reads)")
    p.add_argument("--kind", default="auto", help="auto|ulog|broad|navego|csv|... (default auto)")
    p.add_argument("--segment", default=None, metavar="START:END",
                   help="rest segment in seconds of the recording (default: the longest rest)")
    p.add_argument("--tau", default=None, metavar="MIN:MAX",
                   help="range of averaging times in s (default: one sample to a quarter "
                        "of the segment)")
    p.add_argument("--scenario", default=None, metavar="BASE",
                   help="base scenario whose other keys are copied (default: the shipped one)")
    p.add_argument("--out", default=None, metavar="SCENARIO.toml",
                   help="write the identified scenario here")
    p.add_argument("--figure", default=None, metavar="OUT.svg|png",
                   help="write the Allan-deviation figure here")


def run(args) -> dict:
    from workbench.data import read_recording
    from workbench.evaluation.identify import identify, parse_segment
    from workbench.scenario import as_scenario
    from workbench.shell.report.write import write_atomic

    base = as_scenario(args.scenario)          # fail early on a bad base scenario
    seg = None if args.segment is None else parse_segment(args.segment)
    tau = (None, None)
    if args.tau is not None:
        tau = parse_segment(args.tau)
        if not 0 < tau[0] < tau[1]:
            raise ValueError(f"--tau must be MIN:MAX with 0 < MIN < MAX, got {args.tau!r}")
    rec = read_recording(args.file, kind=args.kind)
    res = identify(rec, segment=seg, tau_range=tau)
    for w in res.warnings:
        sys.stderr.write(f"workbench identify: warning: {w}\n")
    out = res.to_dict()
    out["scenario"] = None
    if args.out:
        path = Path(args.out)
        text = res.scenario_toml(base, base_name=args.scenario or "the shipped scenario")
        write_atomic({path: text.encode()})
        as_scenario(path)                      # what was written must load
        out["scenario"] = str(path)
    if args.figure:
        import io

        fig = res.plot()
        buf = io.BytesIO()
        fmt = Path(args.figure).suffix.lstrip(".").lower() or "svg"
        fig.savefig(buf, format=fmt)
        import matplotlib.pyplot as plt

        plt.close(fig)
        write_atomic({Path(args.figure): buf.getvalue()})
        out["figure"] = args.figure
    return out


def _row(name, vals, spec=".4g"):
    return [name] + ["—" if v is None else format(v, spec) for v in vals]


def render(r: dict) -> str:
    from workbench.shell.tables import text_table

    g, a = r["gyro"], r["accel"]
    rows = [_row("gyro noise density °/s/√Hz", g["noise_density_dps_rthz"]),
            _row("gyro angle random walk °/√h", g["angle_random_walk_deg_rth"]),
            _row("gyro bias instability °/h", g["bias_instability_dph"]),
            _row("gyro rate random walk (°/s)/√s", g["rate_random_walk_dps_per_rts"]),
            _row("gyro Gauss–Markov σ °/s", g["gm_sigma_dps"]),
            _row("gyro Gauss–Markov τ s", g["gm_tau_s"]),
            _row("accel noise density µg/√Hz", a["noise_density_ug_rthz"]),
            _row("accel velocity random walk m/s/√h", a["velocity_random_walk_mps_rth"]),
            _row("accel bias instability µg", a["bias_instability_ug"]),
            _row("accel random walk µg/√s", a["accel_random_walk_ug_per_rts"]),
            _row("accel Gauss–Markov σ µg", a["gm_sigma_ug"]),
            _row("accel Gauss–Markov τ s", a["gm_tau_s"])]
    s0, s1 = r["segment_s"]
    lines = [f"{r['name']} ({r['kind']}): rest {s0:.2f}–{s1:.2f} s ({s1 - s0:.1f} s at "
             f"{r['rate_hz']:.4g} Hz); overlapping Allan deviation (allantools)", "",
             text_table(["parameter", "x", "y", "z"], rows), "",
             "PSD convention: two-sided, S = N² for a density N (σ_A² = N²/τ)."]
    lines += [f"  not identifiable: {x}" for x in r["not_identifiable"]]
    lines += [f"  warning: {x}" for x in r["warnings"]]
    if r["scenario"]:
        lines.append(f"Wrote the scenario {r['scenario']}")
    if r.get("figure"):
        lines.append(f"Wrote the figure {r['figure']}")
    return "\n".join(lines)
