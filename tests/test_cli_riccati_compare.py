"""CLI contract of ``workbench riccati`` and ``workbench compare`` (keys of shared/CLI.md)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from workbench.shell.cli import main


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench.shell.cli", *args],
                          capture_output=True, text=True, timeout=300)


def json_of(capsys, *args) -> dict:
    assert main([*args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_riccati_position_only_matches_closed_form():
    r = run_cli("riccati", "--sa", "1e-4", "--rx", "0.4", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    w = (1e-4 / 0.4) ** (1 / 6)
    assert doc["measurements"] == ["x"]
    np.testing.assert_allclose(np.array(doc["gain_full"])[:, 0], [2 * w, 2 * w**2, w**3],
                               rtol=1e-9)
    P = 0.4 * np.array([[2 * w, 2 * w**2, w**3], [2 * w**2, 3 * w**3, 2 * w**4],
                        [w**3, 2 * w**4, 2 * w**5]])
    np.testing.assert_allclose(doc["P"], P, rtol=1e-9)
    poles = np.array(doc["poles"])
    assert poles.shape == (3, 2) and np.all(poles[:, 0] < 0)
    np.testing.assert_allclose(np.hypot(poles[:, 0], poles[:, 1]), w, rtol=1e-9)
    assert "gain_reduced" not in doc


def test_riccati_with_velocity_has_the_cli_keys(capsys):
    doc = json_of(capsys, "riccati", "--sa", "1e-4", "--rx", "0.4", "--rv", "1e-3")
    assert doc["measurements"] == ["x", "v"]
    K = np.array(doc["gain_full"])
    assert K.shape == (3, 2) and np.array(doc["P"]).shape == (3, 3)
    assert len(doc["poles"]) == 3
    g = doc["gain_reduced"]
    assert set(g) == {"K1", "K2", "K3"}
    assert (g["K1"], g["K2"], g["K3"]) == (K[0, 0], K[1, 1], K[2, 0])
    # the KF with both measurements is at least as good as with position only
    P_x_only = json_of(capsys, "riccati", "--sa", "1e-4", "--rx", "0.4")["P"]
    assert doc["P"][0][0] <= P_x_only[0][0] and doc["P"][1][1] <= P_x_only[1][1]


@pytest.mark.parametrize("args,field", [(("--sa", "0", "--rx", "1"), "S_a"),
                                        (("--sa", "-1", "--rx", "1"), "S_a"),
                                        (("--sa", "nan", "--rx", "1"), "S_a"),
                                        (("--sa", "1e-4", "--rx", "0"), "R_x"),
                                        (("--sa", "1e-4", "--rx", "inf"), "R_x"),
                                        (("--sa", "1e-4", "--rx", "1", "--rv", "-1"), "R_v"),
                                        (("--sa", "1e-4", "--rx", "1", "--rv", "nan"), "R_v")])
def test_riccati_bad_input_exit_2_one_line(args, field, capsys):
    assert main(["riccati", *args, "--json"]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in cap.err


def test_riccati_bad_input_process_exit_code():
    r = run_cli("riccati", "--sa", "-1e-4", "--rx", "0.4", "--json")
    assert r.returncode == 2 and r.stdout == "" and len(r.stderr.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def compare_tuned():
    r = run_cli("compare", "--tune", "--json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_compare_tune_has_the_cli_keys(compare_tuned):
    doc = compare_tuned
    l1 = doc["level1"]["estimators"]
    assert {"aperiodic", "paper3", "astatic3", "butter2", "kf2"} <= set(l1)
    for e in l1.values():
        assert {"rms_angle_deg", "T", "contrib_deg"} <= set(e)
        assert {"gyro_noise", "gyro_bias_drift", "accel_noise"} <= set(e["contrib_deg"])
        # independent sources: the total variance is the sum of the contributions
        tot = math.sqrt(sum(v**2 for v in e["contrib_deg"].values()))
        assert e["rms_angle_deg"] == pytest.approx(tot, rel=1e-9)
    assert l1["kf2"]["T"] is None and l1["paper3"]["T"] > 0
    # astatism 1 against a random-walk drift: reported unbounded, not as a number
    assert l1["aperiodic"]["rms_angle_deg_random_walk_bias"] is None
    assert l1["butter2"]["rms_angle_deg_random_walk_bias"] is None
    assert l1["paper3"]["rms_angle_deg_random_walk_bias"] is not None
    l2 = doc["level2"]["estimators"]
    assert {"kf_full", "kf_reduced", "mc"} <= set(l2)
    for e in l2.values():
        assert {"rms_x_m", "rms_v_mps", "contrib"} <= set(e)
        for src in ("accel_error", "gnss_pos_noise", "gnss_vel_noise"):
            assert {"x_m", "v_mps"} <= set(e["contrib"][src])
        r = e["ratios"][e["ratio_cost"]]    # the ratio under the design's own cost
        assert r["reference"] == {"continuous": "kf_full", "discrete": "kf_discrete"}[
            e["ratio_cost"]]
        if e.get("discrete_only"):   # kf_discrete: no continuous-time analysis
            assert e["rms_x_m"] is None and e["cost_J"] is None and r["v"] == 1.0
            for key, u in (("rms_x_m_discrete", "x_m"), ("rms_v_mps_discrete", "v_mps")):
                tot = math.sqrt(sum(c[u] ** 2 for c in e["contrib_discrete"].values()))
                assert e[key] == pytest.approx(tot, rel=1e-9)
            continue
        for key, u in (("rms_x_m", "x_m"), ("rms_v_mps", "v_mps")):
            tot = math.sqrt(sum(c[u] ** 2 for c in e["contrib"].values()))
            assert e[key] == pytest.approx(tot, rel=1e-9)
        assert e["rms_x_m"] >= l2["kf_full"]["rms_x_m"] * (1 - 1e-9)
        assert e["rms_v_mps"] >= l2["kf_full"]["rms_v_mps"] * (1 - 1e-9)
    assert l2["mc"]["tuned"] is True and all(l2["mc"][k] > 0 for k in ("T", "T2", "T1"))
    assert doc["level2"]["reduced_variant"].startswith("a")
    assert l2["kf_reduced_optimal"]["cost_J"] <= l2["kf_reduced"]["cost_J"]


def test_compare_paper_claim_is_computed_from_the_numbers(compare_tuned):
    l2 = compare_tuned["level2"]
    pc = l2["paper_claim"]
    e = l2["estimators"]
    full = pc["vs_kf_full"]
    assert full["rms_x_ratio"] == pytest.approx(e["mc"]["rms_x_m"] / e["kf_full"]["rms_x_m"])
    assert full["gnss_noise_x_ratio"] == pytest.approx(
        e["mc"]["gnss_noise"]["x_m"] / e["kf_full"]["gnss_noise"]["x_m"])
    assert full["not_inferior_in_accuracy"] == (
        max(full["rms_x_ratio"], full["rms_v_ratio"]) <= 1 + pc["not_inferior_tolerance"])
    assert pc["claim_holds_vs_full_kf"] == (full["not_inferior_in_accuracy"] and any(
        full["exceeds_in_gnss_noise_filtering"].values()))
    assert isinstance(pc["verdict"], str) and "kf_full" in pc["verdict"]


def test_compare_scenario_overlay(tmp_path, capsys):
    f = tmp_path / "rw.toml"
    f.write_text('[level1]\nbias_model = "random_walk"\nT = 2.0\n')
    doc = json_of(capsys, "compare", "--scenario", str(f))
    l1 = doc["level1"]["estimators"]
    assert doc["level1"]["bias_model"] == "random_walk"
    assert l1["aperiodic"]["rms_angle_deg"] is None
    assert l1["aperiodic"]["contrib_deg"]["gyro_bias_drift"] is None
    assert l1["paper3"]["T"] == 2.0 and l1["paper3"]["rms_angle_deg"] is not None
    bad = tmp_path / "bad.toml"
    bad.write_text('[level1]\nbias_modle = "random_walk"\n')
    assert main(["compare", "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bias_model" in err and len(err.strip().splitlines()) == 1
    worse = tmp_path / "worse.toml"
    worse.write_text('[level1]\nbias_model = "brownian"\n')
    assert main(["compare", "--scenario", str(worse)]) == 2
    assert "bias_model" in capsys.readouterr().err


def test_compare_text_summary(capsys):
    assert main(["compare"]) == 0
    out = capsys.readouterr().out
    assert "kf_full" in out and "verdict" in out and "unbounded" in out
