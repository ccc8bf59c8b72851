"""``workbench simulate {level1,level2}``: seeded Monte Carlo with a progress bar on stderr."""

from __future__ import annotations

import sys

from workbench.shell.tables import text_table

NAME = "simulate"
HELP = "seeded Monte Carlo of the time-domain system (level1 or level2)"


def add_arguments(p) -> None:
    p.add_argument("level", choices=["level1", "level2"], help="which level to simulate")
    p.add_argument("--scenario", default=None, metavar="FILE", help="scenario TOML (default: shipped)")
    p.add_argument("--runs", type=int, default=20, metavar="N", help="Monte Carlo runs (default 20)")
    p.add_argument("--seed", type=int, default=1, metavar="S", help="random seed (default 1)")


def run(args) -> dict:
    from tqdm import tqdm

    from workbench.scenario import load_scenario
    from workbench.simulation import montecarlo

    if args.runs < 1:
        raise ValueError(f"--runs must be at least 1, got {args.runs}")
    if args.seed < 0:
        raise ValueError(f"--seed must be non-negative, got {args.seed}")
    sc = load_scenario(args.scenario)
    bar = tqdm(total=args.runs, file=sys.stderr, desc=args.level, unit="run", leave=False)

    def progress(msg, done, total):
        bar.n = done
        bar.refresh()

    try:
        fn = montecarlo.simulate_level1 if args.level == "level1" else montecarlo.simulate_level2
        out = fn(sc, args.runs, args.seed, progress=progress)
    finally:
        bar.close()
    out["level"] = args.level
    return out


def _g(x):
    return "—" if x is None else f"{x:.4g}"


def render(r: dict) -> str:
    lines = [f"{r['level']}: {r['runs']} runs, seed {r['seed']} "
             "(RMS over the stationary leg; predicted = covariance analysis, same spectra)", ""]
    if r["level"] == "level1":
        rows = [[k, _g(e["rms_roll_deg"]), _g(e["predicted_rms_roll_deg"]),
                 _g(e["rms_pitch_deg"]), _g(e["predicted_rms_pitch_deg"])]
                for k, e in r["estimators"].items()]
        lines.append(text_table(["estimator", "roll deg", "predicted", "pitch deg", "predicted"],
                                rows))
    else:
        rows = [[k, _g(e["rms_x_m"]), _g(e["rms_v_mps"]), _g(s["rms_x_m"]), _g(s["rms_v_mps"]),
                 _g(e["predicted_rms_x_m"]), _g(e["predicted_rms_v_mps"])]
                for (k, e), s in zip(r["estimators"].items(), r["separation"].values())]
        lines.append(text_table(["estimator", "x m (system)", "v m/s (system)",
                                 "x m (model)", "v m/s (model)", "predicted x", "predicted v"],
                                rows))
        o = r["outage"]
        lines += ["", f"GNSS outage of {o['duration_s']:g} s from {o['start_s']:g} s "
                      f"(threshold {o['threshold_m']:g} m):"]
        for v in ("calibrated", "uncalibrated"):
            lines.append(f"  {v:12s} final error {o[v]['final_error_m']:.3g} m, "
                         f"autonomy {o[v]['autonomy_s']:.3g} s")
    return "\n".join(lines)
