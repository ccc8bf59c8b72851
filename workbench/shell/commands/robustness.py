"""``workbench robustness``: estimators designed at the scenario, judged against scaled truths."""

from __future__ import annotations

import math

from workbench.analysis.robustness import DEFAULT_FACTORS, parse_factors, robustness
from workbench.scenario import as_scenario
from workbench.shell.tables import text_table

NAME = "robustness"
HELP = ("robustness to model mismatch: estimators of both levels designed at the scenario, "
        "evaluated against truths with one noise intensity (or Gauss-Markov sigma/tau) scaled")


def add_arguments(p) -> None:
    p.add_argument("--scenario", default=None, metavar="FILE",
                   help="scenario TOML overlaid on the default (or a shipped name: white_gnss)")
    p.add_argument("--factors", default=",".join(f"{f:g}" for f in DEFAULT_FACTORS),
                   metavar="F1,F2,...", help="multipliers of one truth parameter at a time "
                   "(each finite and > 0; default %(default)s)")
    p.add_argument("--tune", action="store_true",
                   help="judge every level-1 compensation filter at its tuned T and the "
                        "level-2 cascade at its tuned time constants (else at the scenario's)")


def run(args) -> dict:
    factors = parse_factors(args.factors)          # bad factors: exit 2 before any work
    r = robustness(as_scenario(args.scenario), factors,
                   tune=bool(getattr(args, "tune", False))).to_dict()
    deg = 180.0 / math.pi
    for pars in r["level1"].values():
        for rows in pars.values():
            for row in rows:
                v = row.pop("rms_angle_rad")
                row["rms_angle_deg"] = None if v is None else v * deg
    return r


def _f(x) -> str:
    return "unbounded" if x is None else f"{x:.3g}"


def render(r: dict) -> str:
    d = r["design"]
    lines = [f"Ratio to the Kalman filter designed for the truth; one parameter scaled by "
             f"{', '.join(f'{f:g}' for f in r['factors'])}; designs at the "
             + ("tuned" if r["designed_at"] == "tuned" else "scenario's")
             + " time constants: " + ", ".join(f"{n} T = {T:.3g} s" for n, T in d["level1"].items())
             + f"; mc T = {d['mc']['T']:.3g}, T2 = {d['mc']['T2']:.3g}, "
               f"T1 = {d['mc']['T1']:.3g} s", ""]
    for lvl in ("level1", "level2"):
        rows = [[n, _f(v["worst_ratio"]), str(v["worst_parameter"]), _f(v["worst_factor"]),
                 "yes" if v["robust"] else "no"] for n, v in r["verdicts"][lvl].items()]
        lines += [f"{lvl}: worst ratio over every parameter and factor "
                  f"(robust: bounded and <= {r['robust_ratio']:g})", "",
                  text_table(["estimator", "worst ratio", "parameter", "factor", "robust"], rows),
                  ""]
    return "\n".join(lines)
