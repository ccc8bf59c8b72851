"""The bench library in its tiny mode: keys of shared/CLI.md, positive finite numbers (no
timing assertions), and the level-2 fast engine equal to the loop."""

from __future__ import annotations

import json
import math

import pytest

from workbench.tools import bench
from workbench.shell.cli import main

CLI_KEYS = ("samples", "level1_samples_per_s", "level2_samples_per_s",
            "baseline_sosfilt_samples_per_s", "peers")


def _positive_finite(x) -> bool:
    return isinstance(x, float) and math.isfinite(x) and x > 0


@pytest.fixture(scope="module")
def tiny():
    return bench.run_bench("tiny", isolate=False)


def test_keys_and_values(tiny):
    for k in CLI_KEYS:
        assert k in tiny
    assert tiny["samples"] == bench.MODES["tiny"].samples
    for k in ("level1_samples_per_s", "level2_samples_per_s", "baseline_sosfilt_samples_per_s",
              "level1_ratio_to_baseline", "level2_ratio_to_baseline",
              "level2_ratio_to_matched_baseline"):
        assert _positive_finite(tiny[k]), k
    assert tiny["baseline_filter_order"] == 3           # filter (1) is third order
    assert set(tiny["level2"]) == {"kf_full", "kf_reduced", "mc"}
    from workbench.analysis.gnss_errors import gnss_errors
    from workbench.scenario import load_scenario

    # kf_full carries one state per Gauss-Markov GNSS error of the default receiver
    n_gm = len(gnss_errors(load_scenario()).gm)
    assert tiny["level2"]["mc"]["states"] == 7
    assert tiny["level2"]["kf_full"]["states"] == 3 + n_gm
    for e in tiny["level2"].values():
        assert _positive_finite(e["samples_per_s"])
    assert tiny["level2_samples_per_s"] == min(e["samples_per_s"] for e in tiny["level2"].values())
    assert tiny["level1_ratio_to_baseline"] == pytest.approx(
        tiny["level1_samples_per_s"] / tiny["baseline_sosfilt_samples_per_s"], rel=1e-12)


def test_peers_present_and_measured(tiny):
    assert {"vqf", "imufusion", "ahrs_mahony", "ahrs_madgwick", "filterpy"} <= set(tiny["peers"])
    for name, p in tiny["peers"].items():
        assert _positive_finite(p["samples_per_s"]), name
        assert 0 < p["samples"] <= tiny["samples"]
    assert tiny["peers"]["vqf"]["samples"] == tiny["samples"]       # batch peer: all samples
    assert tiny["fastest_peer"] in tiny["peers"]


def test_level2_fast_engine_equals_the_loop(tiny):
    assert tiny["level2_fast_vs_loop_max_abs"] <= 1e-9


def test_targets_are_booleans_from_the_ratios(tiny):
    t = tiny["targets"]
    assert t["level1_vs_sosfilt"]["met"] == (tiny["level1_ratio_to_baseline"] >= 1 / 3)
    assert t["level2_vs_matched_sosfilt"]["met"] == \
        (tiny["level2_ratio_to_matched_baseline"] >= 0.5)


def test_report_and_montecarlo_targets_are_the_stated_goals(tiny):
    """Cold report < 90 s, warm < 30 s, Monte Carlo < 30 s, judged on the measured values."""
    r = {**tiny, "report": {"cold": {"wall_s": 95.0, "peak_rss_bytes": 1e9},
                            "warm": {"wall_s": 12.0, "peak_rss_bytes": 1e9}},
         "montecarlo": {"wall_s": 29.0, "peak_rss_bytes": 1e9}}
    t = bench.targets(r)
    assert (t["report_cold_wall_s"]["met"], t["report_warm_wall_s"]["met"]) == (False, True)
    assert t["report_cold_wall_s"]["goal"] == "< 90" and t["report_warm_wall_s"]["goal"] == "< 30"
    assert t["montecarlo_wall_s"]["met"] and t["montecarlo_peak_bytes"]["met"]


def test_data_shapes():
    t, g, a = bench.level1_data(40000)
    assert t.shape == (40000,) and g.shape == a.shape == (40000, 3)
    assert (g[:, 2] > 0.1).mean() == pytest.approx(0.2, abs=0.03)   # 20 s turns every 100 s
    assert bench.level2_data(7).shape == (2, 7, 2)


def test_cli_json_prints_the_interface_keys(capsys):
    assert main(["bench", "--tiny", "--json"]) == 0     # isolated subprocess
    doc = json.loads(capsys.readouterr().out)
    for k in CLI_KEYS:
        assert k in doc
    assert doc["peers"]["vqf"]["samples_per_s"] > 0


def test_level1_floor_same_data_sosfilt_numba_and_c(tiny):
    from workbench.tools.export.check import find_compiler

    f = tiny["level1_floor"]
    assert f["samples"] == tiny["samples"] and f["estimator"] == "paper3_inertial_cal"
    try:
        find_compiler()
        has_cc = True
    except ValueError:
        has_cc = False
    names = {"sosfilt", "numba_level1", "numba_inertial"} | ({"c"} if has_cc else set())
    assert set(f["ns_per_sample"]) == names
    for k, v in f["ns_per_sample"].items():
        assert _positive_finite(v), k
    for k, r in f["ratio_to_sosfilt"].items():
        assert r == pytest.approx(f["ns_per_sample"]["sosfilt"] / f["ns_per_sample"][k],
                                  rel=1e-12)
