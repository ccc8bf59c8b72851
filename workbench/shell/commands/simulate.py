"""``workbench simulate {level1,level2}``: seeded Monte Carlo with a progress bar on stderr."""

from __future__ import annotations

import sys

from workbench.shell.tables import text_table

NAME = "simulate"
HELP = "seeded Monte Carlo of the time-domain system (level1 or level2)"


def add_arguments(p) -> None:
    p.add_argument("level", choices=["level1", "level2"], help="which level to simulate")
    p.add_argument("--scenario", default=None, metavar="FILE",
                   help="scenario TOML (default: shipped)")
    p.add_argument("--runs", type=int, default=20, metavar="N",
                   help="Monte Carlo runs (default 20)")
    p.add_argument("--seed", type=int, default=1, metavar="S", help="random seed (default 1)")
    p.add_argument("--workers", type=int, default=2, metavar="N",
                   help="processes (default 2: the frequency-separation check runs beside "
                        "the mission; 1: one process; same numbers either way)")


def run(args) -> dict:
    from tqdm import tqdm

    from workbench.scenario import as_scenario
    from workbench.shell.documents import simulate_document
    from workbench.simulation import montecarlo, montecarlo_level2
    from workbench.simulation.results import MonteCarloResult

    if args.runs < 1:
        raise ValueError(f"--runs must be at least 1, got {args.runs}")
    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    if args.seed < 0:
        raise ValueError(f"--seed must be non-negative, got {args.seed}")
    sc = as_scenario(args.scenario)
    bar = tqdm(total=args.runs, file=sys.stderr, desc=args.level, unit="run", leave=False)

    def progress(msg, done, total):
        bar.n = done
        bar.refresh()

    try:
        fn = (montecarlo.simulate_level1 if args.level == "level1"
              else montecarlo_level2.simulate_level2)
        out = fn(sc, args.runs, args.seed, progress=progress, workers=args.workers)
    finally:
        bar.close()
    return simulate_document(MonteCarloResult.from_simulation(args.level, out))


def _g(x):
    return "—" if x is None else f"{x:.4g}"


def _chk(row: dict, key: str) -> str:
    c = row.get(key)
    return "—" if not c else f"{c['ratio']:.3f} {'ok' if c['ok'] else 'OUTSIDE'}"


def render(r: dict) -> str:
    lines = [f"{r['level']}: {r['runs']} runs, seed {r['seed']}", ""]
    if r["level"] == "level1":
        rows = [[k, _g(e["rms_roll_deg_flight"]), _g(e.get("predicted_rms_roll_deg_flight")),
                 _chk(e, "check_roll_flight"), _g(e["rms_pitch_deg_flight"]),
                 _g(e.get("predicted_rms_pitch_deg_flight")), _chk(e, "check_pitch_flight"),
                 _g(e["rms_roll_deg"]), _g(e["predicted_rms_roll_deg"]), _chk(e, "check_roll"),
                 _g(e["rms_pitch_deg"]), _g(e["predicted_rms_pitch_deg"]),
                 _chk(e, "check_pitch")]
                for k, e in r["estimators"].items()]
        lines += ["Mission (deg): whole flight and the scored stationary leg, predicted = mission "
                  "prediction (mean along the truth + covariance through the flight, per-run "
                  "constants included)",
                  text_table(["estimator", "roll flight", "predicted", "MC/pred", "pitch flight",
                              "predicted", "MC/pred", "roll scored", "predicted", "MC/pred",
                              "pitch scored", "predicted", "MC/pred"], rows), ""]
        sep = {k: v for k, v in r["separation"].items() if isinstance(v, dict)}
        rows = [[k, _g(e["rms_roll_deg"]), _g(e["rms_pitch_deg"]), _g(e["predicted_rms_roll_deg"]),
                 _chk(e, "check_roll"), _chk(e, "check_pitch")] for k, e in sep.items()]
        lines += ["Frequency-separation check, steady cruise of "
                  f"{r['separation']['duration_s']:.0f} s "
                  "(MC/predicted within the chi-square bound from the run count and correlation)",
                  text_table(["estimator", "roll deg", "pitch deg", "predicted", "roll MC/pred",
                              "pitch MC/pred"], rows)]
    else:
        rows = [[k, _g(e["rms_x_m"]), _g(e["rms_v_mps"]), _g(e["predicted_rms_x_m"]),
                 _g(e["predicted_rms_v_mps"])] for k, e in r["estimators"].items()]
        lines += ["Full system over the stationary leg (predicted = design model, continuous)",
                  text_table(["estimator", "x m", "v m/s", "predicted x", "predicted v"], rows), ""]
        sep = {k: v for k, v in r["separation"].items() if isinstance(v, dict)}
        rows = [[k, _g(e["rms_x_m"]), _g(e.get("predicted_discrete_rms_x_m")), _chk(e, "check_x"),
                 _g(e["rms_v_mps"]), _g(e.get("predicted_discrete_rms_v_mps")), _chk(e, "check_v")]
                for k, e in sep.items()]
        lines += ["Frequency-separation check on the design error model (discrete-time prediction)",
                  text_table(["estimator", "x m", "predicted", "MC/pred", "v m/s", "predicted",
                              "MC/pred"], rows)]
        o = r["outage"]
        lines += ["", f"GNSS outage of {o['duration_s']:g} s from {o['start_s']:g} s "
                      f"({o['estimator']}, threshold {o['threshold_m']:g} m):"]
        for v in ("calibrated", "uncalibrated"):
            lines.append(f"  {v:12s} final error {o[v]['final_error_m']:.3g} m, "
                         f"autonomy {o[v]['autonomy_s']:.3g} s")
    return "\n".join(lines)
