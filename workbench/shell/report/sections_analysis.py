"""Report sections 3 and 4: Riccati gains and poles; covariance analysis.

Each builder has the signature ``fn(opts, progress) -> (Section, [Finding])`` of
:mod:`workbench.shell.report.build`.  Numbers come from the library
(:mod:`workbench.analysis.riccati`, ``level2``, ``covariance``, ``compare``);
the closed forms are written here beside them only as the values they must
equal, and every verdict is computed from the ratios with the thresholds of
:mod:`workbench.analysis.compare` (``NOT_INFERIOR_TOL``: "not inferior" = RMS
ratio ≤ 1 + tol; "exceeds in filtering GNSS noise" = GNSS-noise ratio < 1).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

from workbench.shell.report.content import Equation, Figure, Paragraph, Section, Table

if TYPE_CHECKING:  # pragma: no cover
    from workbench.shell.report.build import Finding, ReportOptions

__all__ = ["section_riccati", "section_covariance", "covariance_data", "level1_claim_verdict",
           "level2_claim_verdict", "reduced_riccati_verdict", "PAPER_WORDS"]

#: The paper's words (quoted from shared/paper/000_aeb3ba63bfdcf594.txt) for the findings rows.
PAPER_WORDS = {
    "level1_vs_kf": ("“The filter also provides sufficiently high accuracy characteristics of the "
                     "estimation of the angular orientation parameters, not even worse than the "
                     "scheme of optimal Kalman filtration.”"),
    "level2_vs_kf": ("“… the proposed compensation scheme with the dynamic filter F2 (p), which is "
                     "based on the second-order Bateworth filter, is not inferior to the scheme of "
                     "optimal Kalman filtration, but even exceeds the quality of filtration of the "
                     "noise components of the SNS.”"),
    "reduced_riccati": ("“K_φi, i = 1, 3 – coefficients of filtering, which can be obtained as "
                        "constants from steady-state Riccati equations.”"),
}

_L1_SOURCES = ("gyro_noise", "gyro_bias_drift", "accel_noise", "gyro_turn_on_bias")
_L2_SOURCES = ("accel_error", "gnss_pos_noise", "gnss_vel_noise")


def _g(x, spec: str = ".4g") -> str:
    return "unbounded" if x is None or not math.isfinite(x) else format(x, spec)


def _rel(a: float, b: float) -> float:
    """Relative difference ``|a − b| / |b|`` (absolute if ``b = 0``)."""
    return abs(a - b) / abs(b) if b != 0 else abs(a - b)


def _noise(opts):
    from workbench.models import errormodels
    from workbench.scenario import as_scenario

    sc = as_scenario(opts.scenario)
    return sc, errormodels.noise_model(sc)


def _share_cell(c, share) -> str:
    if c is None:
        return "unbounded"
    return f"{c:.3g} ({100 * share:.0f} %)" if share is not None else f"{c:.3g}"


# --------------------------------------------------------------------------- verdicts

def level1_claim_verdict(ratio: float | None, tol: float) -> str:
    """Verdict of "level-1 accuracy is not worse than Kalman filtering".

    From the ratio RMS(paper3)/RMS(kf2).
    """
    if ratio is None:
        return "not confirmed: the error of filter (1) is unbounded"
    if ratio <= 1 + tol:
        return f"confirmed (analytic): RMS ratio {ratio:.3g} ≤ 1 + {tol:g}"
    return (f"not confirmed (analytic): filter (1), even at its best T, has {ratio:.3g}× the "
            f"RMS angle error of the steady-state KF (tolerance {tol:.0%})")


def _holds(d: dict) -> bool:
    return bool(d["not_inferior_in_accuracy"]
                and any(d["exceeds_in_gnss_noise_filtering"].values()))


def level2_claim_verdict(claim: dict) -> str:
    """Verdict of the level-2 claim from ``compare``'s ``paper_claim`` ratios.

    "confirmed" if it holds against the full KF (RMS ratios ≤ 1 + tol in x and v
    and a GNSS-noise ratio < 1 in x or v); "partly" if it holds only against a
    reduced KF (the paper's variant (a) or the optimised variant (b));
    otherwise "not confirmed".
    """
    if _holds(claim["vs_kf_full"]):
        return "confirmed (analytic) against the full steady-state KF"
    vs = [name for name, key in
          (("the paper's reduced KF (a)", "vs_kf_reduced"),
           ("the reduced KF with optimised gains (b)", "vs_kf_reduced_optimal"))
          if _holds(claim[key])]
    full = claim["vs_kf_full"]
    why = []
    if not full["not_inferior_in_accuracy"]:
        why.append(f"total RMS x {full['rms_x_ratio']:.3g}×, "
                   f"v {full['rms_v_ratio']:.3g}× the full KF")
    if not any(full["exceeds_in_gnss_noise_filtering"].values()):
        why.append(f"GNSS-noise part x {full['gnss_noise_x_ratio']:.3g}×, "
                   f"v {full['gnss_noise_v_ratio']:.3g}×")
    if vs:
        return ("partly (analytic): holds against " + " and ".join(vs)
                + "; not against the full KF (" + "; ".join(why) + ")")
    return "not confirmed (analytic): " + "; ".join(why)


def reduced_riccati_verdict(rx_ratio: float | None, rv_ratio: float | None, tol: float) -> str:
    """Verdict on the reduced filter with Riccati entries (a) from its RMS ratios to the full KF."""
    if rx_ratio is None or rv_ratio is None:
        return "not confirmed: the reduced filter with the Riccati entries has an unbounded error"
    if rx_ratio <= 1 + tol and rv_ratio <= 1 + tol:
        return "confirmed: the Riccati entries give the reduced filter the full KF's accuracy"
    return (f"not confirmed as a good choice: with the Riccati entries the reduced filter has "
            f"{rx_ratio:.3g}× (x) and {rv_ratio:.3g}× (v) the full KF's RMS error "
            f"(tolerance {tol:.0%}); gains optimised for the reduced structure (b) do far better")


# --------------------------------------------------------------------------- section 3

def _poles_text(poles) -> str:
    return ", ".join(f"{p.real:.4g}{p.imag:+.4g}j" if abs(p.imag) > 0 else f"{p.real:.4g}"
                     for p in poles)


def section_riccati(opts: "ReportOptions", progress) -> tuple[Section, list["Finding"]]:
    """Section 3: steady-state gains of both levels with their closed-form cross-checks."""
    import control

    from workbench.analysis import designs, level2, riccati
    from workbench.analysis.compare import NOT_INFERIOR_TOL, REDUCED_VARIANT
    from workbench.models import errormodels, filters
    from workbench.shell.report.build import SECTION_TITLES, Finding

    progress("Riccati gains and poles")
    _, noise = _noise(opts)
    n2, n1 = noise.level2, noise.level1
    s = Section(SECTION_TITLES[2])
    s.add(Paragraph(
        "Level-2 error model of one horizontal channel and its observations; GNSS noises white "
        f"with intensities R = σ²/f (two-sided PSD, E[w w'] = S δ). Scenario: S_a = {n2.S_a:.4g} "
        f"m²/s⁵, R_x = {n2.R_x:.4g} m²·s, R_v = {n2.R_v:.4g} m²/s."))
    s.add(Equation("ΔẊ = ΔV,  ΔV̇ = Δa,  Δȧ = ξ,  E[ξξ'] = S_a δ\n"
                   "Z1 = ΔX − ζx,  Z2 = ΔV − ζv\n"
                   "A P + P Aᵀ − P Hᵀ R⁻¹ H P + G S_a Gᵀ = 0,   K = P Hᵀ R⁻¹  "
                   "(scipy.linalg.solve_continuous_are)"))

    # position only, with the closed form
    sx = riccati.level2_kalman(n2.S_a, n2.R_x)
    w = (n2.S_a / n2.R_x) ** (1.0 / 6.0)
    Kc = [2 * w, 2 * w**2, w**3]
    Pc = n2.R_x * np.array([[2 * w, 2 * w**2, w**3], [2 * w**2, 3 * w**3, 2 * w**4],
                            [w**3, 2 * w**4, 2 * w**5]])
    rows = []
    gains = [("K₁ (1/s)", "2ω"), ("K₂ (1/s²)", "2ω²"), ("K₃ (1/s³)", "ω³")]
    for i, (lab, form) in enumerate(gains):
        rows.append([lab, f"{sx.K[i, 0]:.6g}", f"{Kc[i]:.6g}", form,
                     f"{_rel(sx.K[i, 0], Kc[i]):.1e}"])
    pform = {(0, 0): "2ω R_x", (0, 1): "2ω² R_x", (0, 2): "ω³ R_x", (1, 1): "3ω³ R_x",
             (1, 2): "2ω⁴ R_x", (2, 2): "2ω⁵ R_x"}
    names = "xva"
    for (i, j), form in pform.items():
        rows.append([f"P_{names[i]}{names[j]}", f"{sx.P[i, j]:.6g}", f"{Pc[i, j]:.6g}", form,
                     f"{_rel(sx.P[i, j], Pc[i, j]):.1e}"])
    pc = np.sort_complex(np.array([-w, w * complex(-0.5, math.sqrt(3) / 2),
                                   w * complex(-0.5, -math.sqrt(3) / 2)]))
    pn = np.sort_complex(sx.poles)
    rows.append(["poles (1/s)", _poles_text(pn), _poles_text(pc), "−ω, ω(−½ ± j√3/2)",
                 f"{max(abs(a - b) for a, b in zip(pn, pc, strict=True)) / w:.1e}"])
    s.add(Table(["quantity", "Riccati", "closed form", "formula", "relative difference"], rows,
                caption=f"Position-only measurement: ω = (S_a/R_x)^(1/6) = {w:.6g} 1/s; "
                        "characteristic polynomial p³ + 2ωp² + 2ω²p + ω³ = (p + ω)(p² + ωp + ω²)."))

    # position + velocity, cross-checked with control.lqe (5-argument form)
    sf = riccati.level2_kalman(n2.S_a, n2.R_x, n2.R_v)
    A, G, Q, H, R = errormodels.level2_matrices(n2.S_a, n2.R_x, n2.R_v)
    L, P_lqe, _ = control.lqe(A, G, H, Q, R)
    L, P_lqe = np.asarray(L), np.asarray(P_lqe)
    rows = [[f"{names[i]}", f"{sf.K[i, 0]:.6g}", f"{sf.K[i, 1]:.6g}", f"{sf.P[i, 0]:.4g}",
             f"{sf.P[i, 1]:.4g}", f"{sf.P[i, 2]:.4g}"] for i in range(3)]
    rel_diff_K = np.max(np.abs(L - sf.K)) / np.max(np.abs(sf.K))
    rel_diff_P = np.max(np.abs(P_lqe - sf.P)) / np.max(np.abs(sf.P))
    s.add(Table(["state", "K (from Z1)", "K (from Z2)", "P ·x", "P ·v", "P ·a"], rows,
                caption=(f"Position + velocity: full steady-state gain K (3×2) and covariance P. "
                         f"control.lqe agrees to {rel_diff_K:.1e} "
                         f"(K) and {rel_diff_P:.1e} (P), "
                         f"relative to the largest entry. RMS x = {math.sqrt(sf.P[0, 0]):.4g} m, "
                         f"v = {math.sqrt(sf.P[1, 1]):.4g} m/s. "
                         f"Poles: {_poles_text(sf.poles)} 1/s.")))

    # the paper's reduced filter, variants (a) and (b)
    s.add(Paragraph(
        "The paper's reduced filter keeps the gain structure K = [[K1, 0], [0, K2], [K3, 0]]; its "
        "error dynamics have the characteristic polynomial below (Routh–Hurwitz: stable iff all "
        "coefficients are positive and (K1 + K2)·K1K2 > K3). Variant (a) takes K11, K22, K31 of "
        "the full gain; variant (b) with the continuous cost (riccati's gain_reduced_optimal) "
        "minimises the reduced filter's own normalised error J = σ_x²/P*_xx + σ_v²/P*_vv (P* "
        "of the full KF, J ≥ 2) from the continuous Lyapunov equation. It is not compare's "
        "kf_reduced_optimal, variant (b) with the discrete cost J_d (the filter as it runs at "
        "the GNSS rate, P* of the discrete-time KF kf_discrete), shown in section 4."))
    s.add(Equation("ΔX̂' = ΔV̂ + K1(Z1 − ΔX̂),  ΔV̂' = Δâ + K2(Z2 − ΔV̂),  Δâ' = K3(Z1 − ΔX̂)\n"
                   "det(pI − A + KH) = p³ + (K1 + K2)p² + K1K2·p + K3"))
    ga = riccati.reduced_gains_from_full(sf.K)
    gb = level2.reduced_gains_optimal(n2)
    rows = []
    red = {}
    for lab, g, est in (("(a) Riccati entries", ga, "kf_reduced"),
                        ("(b) continuous-cost optimum", gb, "kf_reduced_optimal")):
        poly = riccati.reduced_characteristic_polynomial(**g)
        roots = np.sort_complex(np.roots(poly))
        J = level2.reduced_cost((g["K1"], g["K2"], g["K3"]), n2)
        r = level2.level2_error_rms(est, g, n2).to_dict()
        red[est] = r
        rows.append([lab, f"{g['K1']:.4g}", f"{g['K2']:.4g}", f"{g['K3']:.4g}",
                     _poles_text(roots), "yes" if riccati.reduced_is_stable(**g) else "NO",
                     _g(J), _g(r["rms_x_m"]), _g(r["rms_v_mps"])])
    rows.append(["full KF", "—", "—", "—", _poles_text(sf.poles), "yes", "2",
                 f"{math.sqrt(sf.P[0, 0]):.4g}", f"{math.sqrt(sf.P[1, 1]):.4g}"])
    s.add(Table(["reduced filter", "K1 (1/s)", "K2 (1/s)", "K3 (1/s³)", "roots (1/s)", "stable",
                 "J", "RMS x (m)", "RMS v (m/s)"], rows,
                caption="Reduced filter gains, roots of p³ + (K1+K2)p² + K1K2p + K3, stability and "
                        "analytic steady-state error."))
    s.add(Paragraph("Which variant is the paper's: " + REDUCED_VARIANT + "."))

    # level 1: kf2
    k1, k2 = riccati.level1_kf_coefficients(n1)
    k2c = math.sqrt(n1.S_b / n1.S_av)
    k1c = math.sqrt(n1.S_g / n1.S_av + 2 * k2c)
    num_reg, den_reg = filters.coefficients(designs.level1_filter("kf2", n1), 1.0)
    p1 = np.sort_complex(riccati.level1_kalman(n1).poles)
    s.add(Paragraph(
        "Level 1: the steady-state KF of the single-axis model θ̇ = ω_gyro − b − n_g, ḃ = n_b, "
        f"θ_AV = θ + n_a (S_g = {n1.S_g:.4g} rad²/s, S_b = {n1.S_b:.4g} rad²/s³, "
        f"S_av = {n1.S_av:.4g} rad²·s) written as the compensation filter kf2."))
    s.add(Equation("F_kf(p) = (k1 p + k2)/(p² + k1 p + k2),  k2 = √(S_b/S_av),  "
                   "k1 = √(S_g/S_av + 2 k2),  1 − F_kf = p²/(p² + k1 p + k2)"))
    s.add(Table(["coefficient", "Riccati", "closed form", "relative difference", "kf2 used"], [
        ["k1 (1/s)", f"{k1:.6g}", f"{k1c:.6g}", f"{_rel(k1, k1c):.1e}", f"{den_reg[1]:.6g}"],
        ["k2 (1/s²)", f"{k2:.6g}", f"{k2c:.6g}", f"{_rel(k2, k2c):.1e}", f"{den_reg[2]:.6g}"],
        ["poles (1/s)", _poles_text(p1), _poles_text(np.sort_complex(np.roots([1, k1c, k2c]))),
         "", ""]],
        caption=(f"ω_n = √k2 = {math.sqrt(k2):.4g} rad/s, "
                 f"ζ = k1/(2√k2) = {k1 / (2 * math.sqrt(k2)):.3g}. "
                 "The kf2 used by the level-1 analyses is designed from this scenario's noise.")))

    rx = red["kf_reduced"]["rms_x_m"]
    rv = red["kf_reduced"]["rms_v_mps"]
    rx_ratio = None if rx is None else rx / math.sqrt(sf.P[0, 0])
    rv_ratio = None if rv is None else rv / math.sqrt(sf.P[1, 1])
    rbx = red["kf_reduced_optimal"]["rms_x_m"]
    finding = Finding(
        "The reduced KF's coefficients are the steady-state Riccati gains",
        PAPER_WORDS["reduced_riccati"],
        f"variant (a) K1 = {ga['K1']:.3g}, K2 = {ga['K2']:.3g}, K3 = {ga['K3']:.3g}: RMS x "
        f"{_g(rx, '.3g')} m ({_g(rx_ratio, '.3g')}× the full KF), v {_g(rv, '.3g')} m/s "
        f"({_g(rv_ratio, '.3g')}×); variant (b), continuous cost J, x {_g(rbx, '.3g')} m "
        f"({_g(None if rbx is None else rbx / math.sqrt(sf.P[0, 0]), '.3g')}×).",
        reduced_riccati_verdict(rx_ratio, rv_ratio, NOT_INFERIOR_TOL),
        short=f"reading (a): x {_g(rx_ratio, '.3g')}×, v {_g(rv_ratio, '.3g')}× the full KF")
    return s, [finding]


# --------------------------------------------------------------------------- section 4

def _level1_table(entries: dict, caption: str) -> Table:
    from workbench.analysis.plots import variance_shares

    rows = []
    for name, e in entries.items():
        sh = variance_shares(e["contrib_deg"])
        rows.append([name, _g(e["T"], ".3g") if e["T"] is not None else "—", _g(e["rms_angle_deg"]),
                     *(_share_cell(e["contrib_deg"][k], sh[k]) for k in _L1_SOURCES),
                     _g(e["rms_angle_deg_random_walk_bias"])])
    return Table(["filter", "T (s)", "RMS (deg)", "gyro noise", "bias drift", "AV noise",
                  "turn-on bias", "RMS, RW drift (deg)"], rows, caption=caption)


def _level2_table(entries: dict, q: str, unit: str, caption: str) -> Table:
    from workbench.analysis.plots import variance_shares

    key = {"x": "x_m", "v": "v_mps"}[q]
    srcs = _l2_sources(entries)
    rows = []
    for lab, e in entries.items():
        c = {k: e["contrib"][k][key] for k in srcs}
        sh = variance_shares(c)
        rows.append([lab, _g(e[f"rms_{key}"]), *(_share_cell(c[k], sh[k]) for k in srcs),
                     _g(e["gnss_noise"][key]), _g(e["cost_J"])])
    return Table(["estimator", f"RMS {q} ({unit})", *(_L2_LABELS[k] for k in srcs),
                  f"GNSS part ({unit})", "J"], rows, caption=caption)


_L2_LABELS = {"accel_error": "accel error", "gnss_pos_noise": "GNSS pos noise",
              "gnss_vel_noise": "GNSS vel noise", "gnss_pos_gm": "GNSS pos GM",
              "gnss_vel_gm": "GNSS vel GM"}


def _l2_sources(entries: dict) -> list[str]:
    """Level-2 sources present in every entry (the GM ones only with GM errors)."""
    return [k for k in _L2_LABELS if all(k in e["contrib"] for e in entries.values())]


def _ratio_cell(e: dict, cost: str) -> str:
    r = (e.get("ratios") or {}).get(cost)
    if not r or r["x"] is None and r["v"] is None:
        return "—"
    return (f"{_g(r['x'], '.3g')}, {_g(r['v'], '.3g')}"
            + (" *" if e.get("ratio_cost") == cost else ""))


def _readings_table(est: dict) -> Table:
    rows, notes = [], []
    for name in ("kf_discrete", "kf_full", "kf_unaugmented", "kf_reduced_a",
                 "kf_reduced_a_total", "kf_reduced_c",
                 "kf_reduced_d", "kf_reduced_optimal", "kf_reduced_d_optimal", "mc"):
        if name not in est:
            continue
        e = est[name]
        g = e.get("gains")
        rows.append([name,
                     "—" if not g else f"{g['K1']:.3g}, {g['K2']:.3g}, {g['K3']:.3g}",
                     *(("—", "—") if e.get("discrete_only") else
                       (_g(e["rms_x_m"], ".3g"), _g(e["rms_v_mps"], ".3g"))),
                     _g(e["rms_x_m_discrete"], ".3g"), _g(e["rms_v_mps_discrete"], ".3g"),
                     _g(e["cost_J_discrete"], ".3g"), *(_ratio_cell(e, c) for c in
                                                         ("continuous", "discrete"))])
        reading = e.get("reading") if g else None
        notes.append((f"Reading {reading}. " if reading else "") + f"Cost minimised: {e['cost']}.")
    return Table(["estimator", "K1, K2, K3", "x (m)", "v (m/s)", "x discrete (m)",
                  "v discrete (m/s)", "J_d", "x, v / kf_full (cost J)",
                  "x, v / kf_discrete (cost J_d)"], rows, notes=notes,
                 caption="Every reading of the reduced filter beside the discrete-time KF at the "
                         "GNSS rate (kf_discrete, the P* of J_d), the optimal filter, the KF "
                         "that ignores the Gauss–Markov GNSS errors and the tuned cascade: "
                         "continuous analysis and the exact discrete covariance of the filter "
                         "as it runs at the GNSS rate (discrete Lyapunov); under each row the "
                         "reading and the cost its gains minimise. Ratios under both "
                         "costs, the one the design was chosen by marked *.")


def covariance_data(opts: "ReportOptions") -> dict:
    """Everything section 4 shows: ``compare`` (tuned) plus the estimators at the scenario's T.

    Returns
    -------
    dict
        ``compare`` (the :func:`workbench.shell.documents.compare_document` document
        with ``tune=True``), ``level1_scenario_T`` {filter: entry like compare's},
        ``level2_rows`` {label: level-2 entry}, ``T_scenario`` {"level1", "level2"}.
    """
    from workbench.analysis import compare, designs
    from workbench.analysis.covariance import level1_error_rms
    from workbench.shell.documents import compare_document, to_deg

    sc, noise = _noise(opts)
    cmp = compare_document(compare.compare_estimators(sc, tune=True))
    T0 = float(sc["level1"]["T"])
    rw = dataclasses.replace(noise.level1, bias_model="random_walk")
    l1 = {}
    for name, spec in designs.level1_filters(noise.level1).items():
        T = T0 if spec.parametric else None
        r = level1_error_rms(spec, T, noise.level1)
        l1[name] = {"T": T, "rms_angle_deg": to_deg(r.rms),
                    "contrib_deg": {k: to_deg(v) for k, v in r.contrib.items()},
                    "rms_angle_deg_random_walk_bias": to_deg(level1_error_rms(spec, T, rw).rms)}
    Tsc = {"T": float(sc["level2"]["T_accel"]), "T2": float(sc["level2"]["T_velocity"]),
           "T1": float(sc["level2"]["T_position"])}
    est = cmp["level2"]["estimators"]
    from workbench.analysis.level2_compare import mc_entry

    mc_sc = mc_entry(sc, Tsc, False)
    rows = {"kf_full": est["kf_full"]}
    if "kf_unaugmented" in est:
        rows["kf_unaugmented"] = est["kf_unaugmented"]
    rows.update({"kf_reduced (a)": est["kf_reduced"], "kf_reduced_c": est["kf_reduced_c"],
                 "kf_reduced_d": est["kf_reduced_d"],
                 "kf_reduced_optimal (b)": est["kf_reduced_optimal"],
                 "mc, scenario T": mc_sc, "mc, tuned T": est["mc"]})
    return {"compare": cmp, "level1_scenario_T": l1, "level2_rows": rows,
            "T_scenario": {"level1": T0, "level2": Tsc}}


def section_covariance(opts: "ReportOptions", progress) -> tuple[Section, list["Finding"]]:
    """Section 4: analytic RMS per estimator with the share of each noise source."""
    from workbench.analysis.compare import NOT_INFERIOR_TOL
    from workbench.analysis.plots import variance_share_figure
    from workbench.shell.report.build import SECTION_TITLES, Finding

    progress("covariance analysis (tuning the estimators)")
    d = covariance_data(opts)
    cmp = d["compare"]
    l1t = cmp["level1"]["estimators"]
    T0 = d["T_scenario"]["level1"]
    s = Section(SECTION_TITLES[3])
    s.add(Paragraph(
        "Analytic steady-state error of every estimator against its truth model: the augmented "
        "system's covariance by the Lyapunov equation, one independent white source at a time, so "
        "the variances add (workbench.analysis.covariance). Each cell gives the source's RMS "
        "contribution and its share of the total variance. Level 1 (one tilt axis): "
        "e = [1 − F(p)]·ξ1 + F(p)·n_a with ξ̇1 = b + n_g, the drift b of the scenario's bias model "
        f"({cmp['level1']['bias_model']}) and a random turn-on bias; the last column is the RMS "
        "if the drift were a random walk (unbounded for astatism 1)."))
    s.add(Equation("A_z X + X A_zᵀ + B_z,i S_i B_z,iᵀ = 0,   var e_i = C_z X C_zᵀ,   "
                   "share_i = var e_i / Σ_j var e_j"))
    s.add(_level1_table(d["level1_scenario_T"], f"Level 1 at the scenario's T = {T0:g} s."))
    s.add(_level1_table(l1t, "Level 1 with each filter's T tuned to minimise its RMS angle error "
                             "(kf2 has no T)."))
    panels = {
        f"scenario T = {T0:g} s": ("deg", {n: e["contrib_deg"]
                                           for n, e in d["level1_scenario_T"].items()}),
        "tuned T": ("deg", {(f"{n} (T = {e['T']:.3g} s)" if e["T"] is not None else n):
                            e["contrib_deg"] for n, e in l1t.items()}),
    }
    s.add(Figure.of(variance_share_figure(panels,
                                                  "Level 1: RMS angle error by noise source"),
                 caption="Level 1: share of each noise source in the angle-error variance, "
                         "total RMS at the bar's end."))

    rows = d["level2_rows"]
    s.add(Paragraph(
        "Level 2 (one horizontal channel): the full steady-state KF, the paper's reduced KF with "
        "the Riccati entries (a), the reduced KF with optimised gains (b) and the compensation "
        "cascade (filter (1) in the acceleration channel, Butterworth F2, F1) at the scenario's "
        "and at the tuned time constants. Sources: the INS acceleration-error drive ξ (S_a), "
        "GNSS position noise ζx (R_x) and velocity noise ζv (R_v); 'GNSS part' is the RMS of ζx "
        "and ζv together; J = σ_x²/P*_xx + σ_v²/P*_vv."))
    s.add(_level2_table(rows, "x", "m", "Level 2, position error."))
    s.add(_level2_table(rows, "v", "m/s", "Level 2, velocity error."))
    s.add(_readings_table(cmp["level2"]["estimators"]))
    srcs = _l2_sources(rows)
    panels = {
        "position error": ("m", {k: {src: e["contrib"][src]["x_m"] for src in srcs}
                                 for k, e in rows.items()}),
        "velocity error": ("m/s", {k: {src: e["contrib"][src]["v_mps"] for src in srcs}
                                   for k, e in rows.items()}),
    }
    s.add(Figure.of(variance_share_figure(panels, "Level 2: RMS error by noise source"),
                 caption="Level 2: share of each noise source in the position and velocity error "
                         "variance, total RMS at the bar's end."))

    # tuned time constants
    trow = [[f"level 1, {n}", f"T = {T0:g}",
             f"T = {e['T']:.4g}" + (" (at search bound)" if e["T_at_search_bound"] else ""),
             _g(d["level1_scenario_T"][n]["rms_angle_deg"]) + " deg",
             _g(e["rms_angle_deg"]) + " deg"]
            for n, e in l1t.items() if e["tuned"]]
    Tsc = d["T_scenario"]["level2"]
    mc = cmp["level2"]["estimators"]["mc"]
    trow.append(["level 2, cascade mc",
                 ", ".join(f"{k} = {Tsc[k]:g}" for k in ("T", "T2", "T1")),
                 ", ".join(f"{k} = {mc[k]:.4g}" for k in ("T", "T2", "T1")),
                 f"J = {_g(rows['mc, scenario T']['cost_J'])}", f"J = {_g(mc['cost_J'])}"])
    s.add(Table(["estimator", "scenario (s)", "tuned (s)", "error, scenario", "error, tuned"], trow,
                caption="Tuned time constants (scipy.optimize on log T within 0.01–1000 s): "
                        "level 1 minimises the RMS angle error, level 2 the normalised cost J."))

    # findings
    pc1 = cmp["level1"]["paper_claim"]
    ratio1 = pc1["rms_ratio_paper3_to_kf2"]
    kf = l1t["kf2"]["rms_angle_deg"]
    best = min((n for n, e in l1t.items() if n != "kf2" and e["rms_angle_deg"] is not None),
               key=lambda n: l1t[n]["rms_angle_deg"])
    p3_sc = d["level1_scenario_T"]["paper3"]["rms_angle_deg"]
    kf_sc = d["level1_scenario_T"]["kf2"]["rms_angle_deg"]
    f1 = Finding(
        "Level-1 accuracy is not worse than Kalman filtering (analytic part)",
        PAPER_WORDS["level1_vs_kf"],
        f"RMS angle error of filter (1) / steady-state KF kf2: {_g(ratio1, '.3g')} at its tuned "
        f"T = {pc1['paper3_T']:.3g} s ({_g(l1t['paper3']['rms_angle_deg'], '.3g')}° "
        f"vs {_g(kf, '.3g')}°); "
        f"{_g(None if p3_sc is None or kf_sc is None else p3_sc / kf_sc, '.3g')} at the scenario's "
        f"T = {T0:g} s; best compensation filter {best}: "
        f"{_g(l1t[best]['rms_angle_deg'] / kf if kf else None, '.3g')}.",
        level1_claim_verdict(ratio1, NOT_INFERIOR_TOL),
        short=f"{_g(ratio1, '.3g')}× kf2's error at the tuned T")
    pc2 = cmp["level2"]["paper_claim"]
    fig_parts = []
    for lab, key in (("full KF", "vs_kf_full"), ("reduced KF (a)", "vs_kf_reduced"),
                     ("reduced KF (b)", "vs_kf_reduced_optimal")):
        r = pc2[key]
        fig_parts.append(f"vs {lab}: total RMS x {_g(r['rms_x_ratio'], '.3g')}, "
                         f"v {_g(r['rms_v_ratio'], '.3g')}; "
                         f"GNSS part x {_g(r['gnss_noise_x_ratio'], '.3g')}, "
                         f"v {_g(r['gnss_noise_v_ratio'], '.3g')}")
    ct = pc2["cascade_time_constants"]
    f2 = Finding(
        "The level-2 cascade is not inferior to Kalman filtering and exceeds it in filtering GNSS "
        "noise (analytic part)",
        PAPER_WORDS["level2_vs_kf"],
        f"ratios of the tuned cascade "
        f"(T = {ct['T']:.3g}, T2 = {ct['T2']:.3g}, T1 = {ct['T1']:.3g} s): "
        + "; ".join(fig_parts) + ".",
        level2_claim_verdict(pc2),
        short=f"tuned cascade: x {_g(pc2['vs_kf_full']['rms_x_ratio'], '.3g')}×, "
              f"v {_g(pc2['vs_kf_full']['rms_v_ratio'], '.3g')}× the full KF")
    crow = [[c["claim"], c["judged_at"], c["tolerance_rule"], c["verdict"]] for c in cmp["claims"]]
    s.add(Table(["claim", "judged at", "tolerance rule", "verdict (tuned; scenario design shown)"],
                crow, caption="One verdict per claim: judged at the tuned design, the scenario's "
                              "design shown in the same row (workbench.analysis.claims)."))
    _robustness_part(s, opts, progress)
    l2e = cmp["level2"]["estimators"]
    s.facts["design"] = {
        "level1": {"name": "paper3", "T_s": pc1["paper3_T"],
                   "rms_deg": l1t["paper3"]["rms_angle_deg"], "optimum": "kf2",
                   "optimum_rms_deg": kf},
        "level2": {"name": "mc", "T_s": ct, "rms_x_m": l2e["mc"]["rms_x_m"],
                   "rms_v_mps": l2e["mc"]["rms_v_mps"], "optimum": "kf_full",
                   "optimum_rms_x_m": l2e["kf_full"]["rms_x_m"],
                   "optimum_rms_v_mps": l2e["kf_full"]["rms_v_mps"]}}
    return s, [f1, f2]


def _robustness_part(s: Section, opts: "ReportOptions", progress) -> None:
    """Robustness to model mismatch: heat map and verdict rows (workbench.analysis.robustness).

    Both designs are shown, the tuned one (each filter at its best T, the cascade at its
    tuned time constants: what a designer would fly) decides the verdict.
    """
    from workbench.analysis import robustness as rb

    progress("robustness to model mismatch")
    sc, _ = _noise(opts)
    r = rb.robustness(sc, tune=True)
    r_sc = rb.robustness(sc, tune=False)
    s.add(Paragraph(
        "Robustness to model mismatch: every estimator designed at the scenario, evaluated against "
        "truths with one noise intensity (or Gauss–Markov σ, τ) multiplied by "
        + ", ".join(f"{f:g}" for f in r.factors) + "; the ratio divides by the RMS of the "
        "Kalman filter designed for that truth. An estimator is called robust when its error "
        f"stays bounded and within {rb.ROBUST_RATIO:g}× that optimum everywhere. Each "
        "compensation filter is judged at its tuned T ("
        + ", ".join(f"{n} {T:.3g} s" for n, T in r.design["level1"].items())
        + ") and the cascade at its tuned time constants (T = "
        + ", ".join(f"{r.design['mc'][k]:.3g}" for k in ("T", "T2", "T1"))
        + " s), the design a designer would fly; the verdict uses it. The scenario's design "
        f"(T = {r_sc.design['level1']['paper3']:g} s; cascade "
        + ", ".join(f"{r_sc.design['mc'][k]:g}" for k in ("T", "T2", "T1"))
        + " s) is shown beside it."))
    s.add(Figure.of(rb.figure(r),
                 caption="log10 of the ratio to the optimal filter for the truth, per estimator, "
                         "parameter and factor (tuned designs)."))

    def cell(v):
        return (f"{_g(v['worst_ratio'], '.3g')} ({v['worst_parameter']} ×"
                f"{_g(v['worst_factor'], 'g')})")

    rows = [[lvl.replace("level", "level "), n, cell(v), cell(r_sc.verdicts[lvl][n]),
             "robust" if v["robust"] else "not robust",
             "robust" if r_sc.verdicts[lvl][n]["robust"] else "not robust"]
            for lvl in ("level1", "level2") for n, v in r.verdicts[lvl].items()]
    s.add(Table(["level", "estimator", "worst ratio, tuned design", "worst ratio, scenario's "
                 "design", "verdict (tuned design)", "scenario's design"], rows,
                caption="Verdict per estimator: the worst ratio over every parameter and factor; "
                        "the verdict is that of the tuned design."))
