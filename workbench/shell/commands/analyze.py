"""``workbench analyze``: exact and frequency-domain analysis of the level-1 filters."""

from __future__ import annotations

from workbench.shell.tables import text_table

NAME = "analyze"
HELP = "frequency-domain analysis of the level-1 compensation filters F(p) at time constant T"


def add_arguments(p) -> None:
    p.add_argument("--T", type=float, default=1.0, metavar="SECONDS",
                   help="time constant T of the filters (s), default 1.0")
    p.add_argument("--scenario", default=None, metavar="FILE",
                   help="scenario TOML overlaid on the default; kf2 is designed from its noise")


def run(args) -> dict:
    from workbench.analysis.level1_filters import analyze_filters
    from workbench.models.errormodels import noise_model
    from workbench.scenario import as_scenario

    noise = noise_model(as_scenario(args.scenario)).level1
    return analyze_filters(args.T, noise=noise).to_dict()


def _fmt(x, spec=".4g"):
    return "unbounded" if x is None else format(x, spec)


def render(result: dict) -> str:
    rows = []
    for name, f in result["filters"].items():
        cf = f.get("residual_closed_form") or {}
        res = " / ".join(
            f"{_fmt(f['residual'][k])}" + (f" ({cf[k]})" if cf.get(k) not in (None, "0") else "")
            for k in ("step", "ramp", "parabola"))
        rows.append([name, f["formula"], str(f["astatism_order"]), res,
                     _fmt(f["neb_hz"]), _fmt(f["bandwidth_3db_hz"]),
                     f"{f['peak_gain_db']:+.2f} @ {f['peak_freq_hz']:.3g} Hz",
                     f"{f['hf_slope_F_db_per_decade']:+.0f}/{f['lf_slope_1mF_db_per_decade']:+.0f}"])
    head = ["filter", "F(p)", "astatism", "residual step / ramp / parabola",
            "NEB Hz", "-3dB Hz", "peak dB", "slopes F/1-F dB/dec"]
    c = result["paper_claim"]
    lines = [f"Level-1 compensation filters at T = {result['T']:g} s", "",
             text_table(head, rows), "",
             "The paper's claim about filter (1):",
             f"  paper : {c['paper_statement']}",
             f"  exact : 1 - F(p) = {c['exact_complement']}  (astatism order "
             f"{c['exact_astatism_order']}, parabola t^2/2 residual {c['parabola_residual']})",
             f"  T^3p^3/(Tp+1)^3 is the complement of: "
             f"{', '.join(c['filters_with_exact_T3p3_complement'])}",
             f"  verdict: {c['verdict']}"]
    return "\n".join(lines)
