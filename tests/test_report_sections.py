"""Report sections 3 (Riccati) and 4 (covariance): tables equal the library and the closed forms,
verdicts follow from the ratios and the thresholds of workbench.analysis.compare."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.analysis import compare, level2, riccati, tuning
from workbench.analysis.compare import NOT_INFERIOR_TOL
from workbench.analysis.covariance import level1_error_rms
from workbench.analysis.plots import total_rms, variance_share_figure, variance_shares
from workbench.models import errormodels
from workbench.scenario import load_scenario
from workbench.shell.report import build
from workbench.shell.report import sections_analysis as sa
from workbench.shell.report.content import Figure, Table


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


@pytest.fixture(scope="module")
def noise(scenario):
    return errormodels.noise_model(scenario)


@pytest.fixture(scope="module")
def riccati_section():
    return sa.section_riccati(build.ReportOptions(), lambda m: None)


@pytest.fixture(scope="module")
def covariance_section():
    return sa.section_covariance(build.ReportOptions(), lambda m: None)


def _table(section, first_head: str, nth: int = 0) -> Table:
    tabs = [b for b in section.blocks if isinstance(b, Table) and b.head[0] == first_head]
    return tabs[nth]


def _rows(table: Table) -> dict:
    return {r[0]: r for r in table.rows}


def _num(cell: str) -> float:
    return float(cell.split()[0])


def test_registered_after_level1_filters():
    assert [build._resolve(r) for r in build.SECTION_BUILDERS[:3]] == [
        build._section_level1_filters, sa.section_riccati, sa.section_covariance]


def test_titles(riccati_section, covariance_section):
    assert riccati_section[0].title == build.SECTION_TITLES[2] == "Riccati gains and poles"
    assert covariance_section[0].title == build.SECTION_TITLES[3] == "Covariance analysis"


# --------------------------------------------------------------------------- section 3

def test_position_only_table_equals_closed_form(riccati_section, scenario):
    # independent of the library: S_a from the scenario, R_x = sigma^2 / f
    S_a = scenario["level2"]["accel_error_psd"]
    R_x = scenario["gnss"]["position_sigma_m"] ** 2 / scenario["gnss"]["rate_hz"]
    w = (S_a / R_x) ** (1 / 6)
    expect = {"K₁ (1/s)": 2 * w, "K₂ (1/s²)": 2 * w**2, "K₃ (1/s³)": w**3,
              "P_xx": 2 * w * R_x, "P_xv": 2 * w**2 * R_x, "P_xa": w**3 * R_x,
              "P_vv": 3 * w**3 * R_x, "P_va": 2 * w**4 * R_x, "P_aa": 2 * w**5 * R_x}
    rows = _rows(_table(riccati_section[0], "quantity"))
    for key, val in expect.items():
        assert _num(rows[key][2]) == pytest.approx(val, rel=1e-5), key      # closed-form column
        assert _num(rows[key][1]) == pytest.approx(val, rel=1e-5), key      # Riccati column
        assert float(rows[key][4]) < 1e-9, key                               # relative difference


def test_full_gain_table_equals_riccati(riccati_section, noise):
    n2 = noise.level2
    sol = riccati.level2_kalman(n2.S_a, n2.R_x, n2.R_v)
    rows = _rows(_table(riccati_section[0], "state"))
    for i, s in enumerate("xva"):
        assert _num(rows[s][1]) == pytest.approx(sol.K[i, 0], rel=1e-5)
        assert _num(rows[s][2]) == pytest.approx(sol.K[i, 1], rel=1e-5)
        for j in range(3):
            assert _num(rows[s][3 + j]) == pytest.approx(sol.P[i, j], rel=1e-3)


def test_reduced_table_gains_and_stability(riccati_section, noise):
    n2 = noise.level2
    K = riccati.level2_kalman(n2.S_a, n2.R_x, n2.R_v).K
    rows = _rows(_table(riccati_section[0], "reduced filter"))
    a = rows["(a) Riccati entries"]
    assert [_num(c) for c in a[1:4]] == pytest.approx([K[0, 0], K[1, 1], K[2, 0]], rel=1e-3)
    for lab in ("(a) Riccati entries", "(b) continuous-cost optimum"):
        K1, K2, K3 = (_num(c) for c in rows[lab][1:4])
        roots = np.roots([1.0, K1 + K2, K1 * K2, K3])
        assert rows[lab][5] == ("yes" if np.all(roots.real < 0) else "NO")
    # J of the full KF is 2 by construction; (b) is never worse than (a)
    J = {lab: _num(r[6]) for lab, r in rows.items()}
    assert J["full KF"] == 2
    assert 2 <= J["(b) continuous-cost optimum"] <= J["(a) Riccati entries"]
    # the section says which variant is the paper's
    text = " ".join(b.text for b in riccati_section[0].blocks if hasattr(b, "text"))
    assert "Which variant is the paper's: a:" in text


def test_kf2_table_equals_closed_form(riccati_section, scenario):
    g, acc = scenario["imu"]["gyro"], scenario["imu"]["accel"]
    S_g = (g["noise_density_dps_rthz"] * math.pi / 180) ** 2
    S_b = 2 * (g["bias_instability_dph"] * math.pi / 180 / 3600) ** 2 / g["bias_correlation_time_s"]
    S_av = (acc["noise_density_ug_rthz"] * 1e-6) ** 2
    k2 = math.sqrt(S_b / S_av)
    k1 = math.sqrt(S_g / S_av + 2 * k2)
    rows = _rows(_table(riccati_section[0], "coefficient"))
    for key, val in (("k1 (1/s)", k1), ("k2 (1/s²)", k2)):
        assert _num(rows[key][1]) == pytest.approx(val, rel=1e-5)
        assert _num(rows[key][2]) == pytest.approx(val, rel=1e-5)
        assert float(rows[key][3]) < 1e-9


def test_reduced_riccati_finding_follows_ratio(riccati_section, noise):
    n2 = noise.level2
    P = riccati.level2_kalman(n2.S_a, n2.R_x, n2.R_v).P
    ga = riccati.reduced_gains_from_full(riccati.level2_kalman(n2.S_a, n2.R_x, n2.R_v).K)
    r = level2.level2_error_rms("kf_reduced", ga, n2).to_dict()
    rx, rv = r["rms_x_m"] / math.sqrt(P[0, 0]), r["rms_v_mps"] / math.sqrt(P[1, 1])
    (f,) = riccati_section[1]
    ok = rx <= 1 + NOT_INFERIOR_TOL and rv <= 1 + NOT_INFERIOR_TOL
    assert f.verdict.startswith("confirmed") == ok
    assert f.verdict.startswith("not confirmed") == (not ok)
    assert f"{rx:.3g}×" in f.figure


def test_reduced_riccati_verdict_thresholds():
    tol = NOT_INFERIOR_TOL
    assert sa.reduced_riccati_verdict(1 + tol * 0.9, 1.0, tol).startswith("confirmed")
    assert sa.reduced_riccati_verdict(1 + tol * 1.1, 1.0, tol).startswith("not confirmed")
    assert sa.reduced_riccati_verdict(None, 1.0, tol).startswith("not confirmed")


# --------------------------------------------------------------------------- section 4

def test_level1_tables_equal_library(covariance_section, scenario, noise):
    T0 = scenario["level1"]["T"]
    sc_rows = _rows(_table(covariance_section[0], "filter", 0))
    for name in ("aperiodic", "paper3", "astatic3", "butter2"):
        r = level1_error_rms(name, T0, noise.level1)
        assert _num(sc_rows[name][2]) == pytest.approx(math.degrees(r.rms), rel=1e-3)
        # the contributions add in variance to the total
        c = [_num(x) for x in sc_rows[name][3:7]]
        assert math.sqrt(sum(x * x for x in c)) == pytest.approx(math.degrees(r.rms), rel=5e-3)
    tuned = _rows(_table(covariance_section[0], "filter", 1))
    t = tuning.tune_filter_T("paper3", noise.level1)
    assert _num(tuned["paper3"][1]) == pytest.approx(t.T, rel=1e-2)
    assert _num(tuned["paper3"][2]) == pytest.approx(math.degrees(t.rms), rel=1e-3)
    # astatism 1 against a random-walk drift is unbounded; the RW column says so
    assert sc_rows["aperiodic"][7] == "unbounded" and sc_rows["paper3"][7] != "unbounded"


def test_level2_tables_kf_full_is_riccati(covariance_section, scenario):
    from workbench.analysis import gnss_errors

    # the scenario's optimal filter: the KF augmented with its Gauss-Markov GNSS states
    P = gnss_errors.augmented_kalman(gnss_errors.gnss_errors(scenario))[0].P
    x = _rows(_table(covariance_section[0], "estimator", 0))
    v = _rows(_table(covariance_section[0], "estimator", 1))
    assert _num(x["kf_full"][1]) == pytest.approx(math.sqrt(P[0, 0]), rel=1e-3)
    assert _num(v["kf_full"][1]) == pytest.approx(math.sqrt(P[1, 1]), rel=1e-3)
    assert _num(x["kf_full"][-1]) == pytest.approx(2.0, rel=1e-3)
    # the KF minimises every diagonal entry of the error covariance: no row is below it
    for lab in x:
        assert _num(x[lab][1]) >= _num(x["kf_full"][1]) * (1 - 1e-3), lab
        assert _num(v[lab][1]) >= _num(v["kf_full"][1]) * (1 - 1e-3), lab


def test_figures_present(covariance_section):
    figs = [b for b in covariance_section[0].blocks if isinstance(b, Figure)]
    # level-1 and level-2 variance shares, robustness heat map
    assert len(figs) == 3 and all(f.svg.lstrip().startswith(b"<?xml") for f in figs)


def test_level1_finding_follows_ratio(covariance_section, noise):
    t = tuning.tune_filter_T("paper3", noise.level1)
    kf = level1_error_rms("kf2", None, noise.level1).rms
    ratio = t.rms / kf
    f = covariance_section[1][0]
    assert f.verdict.startswith("confirmed") == (ratio <= 1 + NOT_INFERIOR_TOL)
    assert f.verdict.startswith("not confirmed") == (ratio > 1 + NOT_INFERIOR_TOL)
    assert f"{ratio:.3g} at its tuned" in f.figure
    assert "not even worse than the scheme of optimal Kalman filtration" in f.paper_words


def test_level2_finding_follows_ratios(covariance_section, scenario):
    claim = compare.compare_estimators(scenario, tune=True).level2_claim

    def holds(d):
        return (d["rms_x_ratio"] <= 1 + NOT_INFERIOR_TOL
                and d["rms_v_ratio"] <= 1 + NOT_INFERIOR_TOL
                and (d["gnss_noise_x_ratio"] < 1 or d["gnss_noise_v_ratio"] < 1))

    f = covariance_section[1][1]
    if holds(claim["vs_kf_full"]):
        assert f.verdict.startswith("confirmed")
    elif holds(claim["vs_kf_reduced"]) or holds(claim["vs_kf_reduced_optimal"]):
        assert f.verdict.startswith("partly")
    else:
        assert f.verdict.startswith("not confirmed")
    assert f"total RMS x {claim['vs_kf_full']['rms_x_ratio']:.3g}" in f.figure
    assert "even exceeds the quality of filtration of the noise components" in f.paper_words


def _claim(full, red_a, red_b):
    def d(rx, rv, gx, gv):
        return {"rms_x_ratio": rx, "rms_v_ratio": rv,
                "gnss_noise_x_ratio": gx, "gnss_noise_v_ratio": gv,
                "not_inferior_in_accuracy": (rx <= 1 + NOT_INFERIOR_TOL
                                             and rv <= 1 + NOT_INFERIOR_TOL),
                "exceeds_in_gnss_noise_filtering": {"x": gx < 1, "v": gv < 1}}
    return {"vs_kf_full": d(*full), "vs_kf_reduced": d(*red_a), "vs_kf_reduced_optimal": d(*red_b)}


def test_level2_verdict_branches():
    bad = (1.2, 1.2, 1.1, 1.1)
    good = (1.0, 1.04, 0.9, 1.1)
    assert sa.level2_claim_verdict(_claim(good, bad, bad)).startswith("confirmed")
    assert sa.level2_claim_verdict(_claim(bad, good, bad)).startswith("partly")
    assert "reduced KF (a)" in sa.level2_claim_verdict(_claim(bad, good, bad))
    assert sa.level2_claim_verdict(_claim(bad, bad, good)).startswith("partly")
    assert sa.level2_claim_verdict(_claim(bad, bad, bad)).startswith("not confirmed")
    # accurate but not better at GNSS noise is not the claim
    verdict = sa.level2_claim_verdict(_claim((1.0, 1.0, 1.0, 1.0), bad, bad))
    assert verdict.startswith("not confirmed")


def test_level1_verdict_thresholds():
    tol = NOT_INFERIOR_TOL
    assert sa.level1_claim_verdict(1 + 0.9 * tol, tol).startswith("confirmed")
    assert sa.level1_claim_verdict(1 + 1.1 * tol, tol).startswith("not confirmed")
    assert sa.level1_claim_verdict(None, tol).startswith("not confirmed")


# --------------------------------------------------------------------------- plots

def test_variance_shares_identities():
    c = {"a": 3.0, "b": 4.0, "c": 0.0}
    assert total_rms(c) == pytest.approx(5.0)
    assert variance_shares(c) == pytest.approx({"a": 9 / 25, "b": 16 / 25, "c": 0.0})
    assert variance_shares({"a": None, "b": 1.0}) == {"a": None, "b": None}
    assert total_rms({"a": math.inf}) is None


def test_share_figure_bars_are_the_shares():
    import matplotlib.pyplot as plt

    fig = variance_share_figure({"p": ("m", {"e1": {"a": 3.0, "b": 4.0},
                                             "e2": {"a": 1.0, "b": 0.0}})})
    ax = fig.axes[0]
    widths = sorted(round(p.get_width(), 9) for p in ax.patches)
    assert widths == pytest.approx(sorted([36.0, 64.0, 100.0, 0.0]))
    assert any("RMS 5 m" in t.get_text() for t in ax.texts)
    plt.close(fig)


class _FlightResult:
    """What the flight verdict reads from a replay result, with given scores."""

    def __init__(self, dd_tilt, dd_l2, py, gn, run_s=(30.0, 0.2)):
        from types import SimpleNamespace

        self._s = {"double_deck": {"tilt_rms_rad": dd_tilt, "level2": dd_l2},
                   "peer:pyins": py, "gnss_alone": gn}
        self.pyins = SimpleNamespace(run_s=run_s[0])
        self.outputs = {"double_deck": SimpleNamespace(info={"run_s": run_s[1]})}
        self.recording = SimpleNamespace(name="flight")
        self.closed_budget = {}

    def settled_scores(self, names):
        return self._s


@pytest.mark.parametrize("vel, verdict", [(0.041, "confirmed"), (0.05, "not confirmed")])
def test_flight_verdict_uses_the_designed_cascade_and_the_targets(vel, verdict):
    """The verdict compares the cascade designed from the flight's noise (mc_tuned)
    with python-ins: tilt ≤ 2×, position ≤ 1.5×, velocity ≤ 1.5× and below GNSS
    alone; the ratios in the text are the scores' own."""
    from workbench.shell.report.build import Finding
    from workbench.shell.report.sections_recordings import _flight_finding

    py = {"tilt_rms_rad": 0.001, "position_rms_m": 0.44, "velocity_rms_mps": 0.029}
    l2 = {"mc_tuned": {"position_rms_m": 0.48, "velocity_rms_mps": vel},
          "mc": {"position_rms_m": 0.9, "velocity_rms_mps": 0.2},
          "kf_full": {"position_rms_m": 0.4, "velocity_rms_mps": 0.03}}
    res = _FlightResult(0.0014, l2, py, {"velocity_rms_mps": 0.073})
    f = _flight_finding(res, Finding)
    assert f.verdict == verdict
    assert f"({0.48 / 0.44:.2f}×)" in f.figure and f"({vel / 0.029:.2f}×" in f.figure
    assert "(1.40×)" in f.figure and "150× faster" in f.figure
    assert "0.9 m (2.05×)" in f.figure
