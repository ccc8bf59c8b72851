"""``workbench riccati``: steady-state Kalman filter of the level-2 error model."""

from __future__ import annotations

from workbench.shell.tables import text_table

NAME = "riccati"
HELP = ("steady-state Kalman gains and covariance of the level-2 error model "
        "dX'=dV, dV'=da, da'=xi (E[xi xi']=S_A delta), measuring X (and V)")


def add_arguments(p) -> None:
    p.add_argument("--sa", type=float, required=True, metavar="S_A",
                   help="intensity of the acceleration-error drive xi (m^2/s^5)")
    p.add_argument("--rx", type=float, required=True, metavar="R_X",
                   help="GNSS position noise intensity (m^2 s), sigma_x^2/f")
    p.add_argument("--rv", type=float, default=None, metavar="R_V",
                   help="GNSS velocity noise intensity (m^2/s), sigma_v^2/f; "
                        "omit for position only")


def run(args) -> dict:
    from workbench.analysis.level2 import riccati_analysis

    return riccati_analysis(args.sa, args.rx, args.rv).to_dict()


def _row(v) -> str:
    return "  ".join(f"{x:+.6g}" for x in v)


def render(r: dict) -> str:
    lines = [f"Steady-state KF, S_a = {r['S_a']:g} m^2/s^5, R_x = {r['R_x']:g} m^2 s"
             + (f", R_v = {r['R_v']:g} m^2/s" if r["R_v"] is not None else " (position only)"),
             "", "gain K (rows dX, dV, da; columns " + ", ".join(r["measurements"]) + "):"]
    lines += ["  " + _row(k) for k in r["gain_full"]]
    lines += ["", "covariance P:"] + ["  " + _row(k) for k in r["P"]]
    lines += ["", "poles of A - K H: " + ", ".join(f"{a:.4g}{b:+.4g}j" for a, b in r["poles"]),
              f"RMS error: x {r['rms_x_m']:.4g} m, v {r['rms_v_mps']:.4g} m/s"]
    if "closed_form" in r:
        lines.append(f"closed form (omega = {r['closed_form']['omega']:.6g} 1/s): K = "
                     + _row(r["closed_form"]["gain"]))
    if "gain_reduced" in r:
        rows = [[name, f"{g['K1']:.6g}", f"{g['K2']:.6g}", f"{g['K3']:.6g}",
                 "yes" if st else "NO"]
                for name, g, st in (("a (paper's)", r["gain_reduced"], r["gain_reduced_stable"]),
                                    ("b (optimal, continuous cost J)", r["gain_reduced_optimal"],
                                     r["gain_reduced_optimal_stable"]))]
        lines += ["", "reduced filter [[K1,0],[0,K2],[K3,0]]:",
                  text_table(["variant", "K1", "K2", "K3", "stable"], rows)]
    return "\n".join(lines)
