"""``workbench compare``: analytic steady-state error of every estimator on one noise model."""

from __future__ import annotations

from workbench.shell.tables import text_table

NAME = "compare"
HELP = ("analytic (Lyapunov) steady-state error of every level-1 and level-2 estimator, "
        "with the share of each noise source")


def add_arguments(p) -> None:
    p.add_argument("--scenario", default=None, metavar="FILE",
                   help="scenario TOML overlaid on the default")
    p.add_argument("--tune", action="store_true",
                   help="choose each estimator's time constants to minimise its analytic error")


def run(args) -> dict:
    from workbench.analysis.compare import compare_estimators
    from workbench.evaluation.design_card import design_card
    from workbench.scenario import as_scenario
    from workbench.shell.documents import compare_document, design_card_document

    scenario = as_scenario(args.scenario)
    result = compare_estimators(scenario, tune=args.tune)
    out = compare_document(result)
    out["design_card"] = design_card_document(design_card(result, scenario))
    return out


def _f(x, spec=".4g") -> str:
    return "unbounded" if x is None else format(x, spec)


def render(r: dict) -> str:
    l1 = r["level1"]["estimators"]
    rows1 = [[n, "-" if e["T"] is None else _f(e["T"]), _f(e["rms_angle_deg"]),
              _f(e["contrib_deg"]["gyro_noise"]),
              _f(e["contrib_deg"]["gyro_bias_drift"]), _f(e["contrib_deg"]["accel_noise"]),
              _f(e["contrib_deg"]["gyro_turn_on_bias"]), _f(e["rms_angle_deg_random_walk_bias"])]
             for n, e in l1.items()]
    l2 = r["level2"]["estimators"]
    rows2 = []
    for n, e in l2.items():
        if e.get("discrete_only"):
            rows2.append([n + " (discrete)", _f(e["rms_x_m_discrete"]),
                          _f(e["rms_v_mps_discrete"]), *(["-"] * 5), "-"])
            continue
        c = e["contrib"]
        rows2.append([n, _f(e["rms_x_m"]), _f(e["rms_v_mps"]),
                      _f(c["accel_error"]["x_m"]), _f(c["gnss_pos_noise"]["x_m"]),
                      _f(c["gnss_vel_noise"]["x_m"]), _f(c["accel_error"]["v_mps"]),
                      _f(c["gnss_vel_noise"]["v_mps"]), _f(e["cost_J"])])
    mc = l2["mc"]
    pc = r["level2"]["paper_claim"]
    return "\n".join([
        f"Level 1 (one tilt axis, {r['level1']['bias_model']} gyro drift), RMS angle error in deg"
        + (" (T tuned)" if r["tuned"] else ""), "",
        text_table(["filter", "T s", "total", "gyro noise", "bias drift", "AV noise",
                    "turn-on bias", "total, RW drift"], rows1), "",
        "Level 2 (one horizontal channel), RMS error; columns by source"
        + (f"; mc T = {mc['T']:.3g}, T2 = {mc['T2']:.3g}, T1 = {mc['T1']:.3g} s"), "",
        text_table(["estimator", "x m", "v m/s", "x: accel", "x: GNSS pos", "x: GNSS vel",
                    "v: accel", "v: GNSS vel", "J"], rows2), "",
        f"reduced KF 'kf_reduced' = variant {r['level2']['reduced_variant']}", "",
        "The paper's level-2 claim (tuned cascade):",
        f"  paper  : {pc['statement']}",
        f"  verdict: {pc['verdict']}", "",
        "Level 1, the paper's 'not even worse than optimal Kalman filtration':",
        f"  {r['level1']['paper_claim']['verdict']}", "",
        "One verdict per claim (judged at the tuned design, shown at the scenario's):",
        *(f"  {c['claim']}: {c['verdict']}  [{c['tolerance_rule']}]" for c in r["claims"]),
    ] + _card(r))


def _card(r: dict) -> list[str]:
    from workbench.shell.documents import card_rows

    card = r.get("design_card")
    if not card:
        return []
    head, rows = card_rows(card)
    l2 = card["level2"]
    sx = l2["share_x"]
    pct = lambda x: "—" if x is None else f"{100 * x:.0f}%"  # noqa: E731
    return ["", "Design card" + (" (T tuned)" if r["tuned"] else " (T of the scenario)")
            + ": level-1 filters, share of each source in the error variance, discrete F",
            "", text_table(head, rows), "",
            f"Level 2 cascade: T = {l2['T']:.4g}, T2 = {l2['T2']:.4g}, T1 = {l2['T1']:.4g} s; "
            f"RMS x {_f(l2['rms_x_m'])} m, v {_f(l2['rms_v_mps'])} m/s; position variance "
            + ", ".join(f"{k} {pct(v)}" for k, v in sx.items())
            + f"; discrete at {l2['rate_hz']:g} Hz in the JSON (design_card.level2.sos)"]
