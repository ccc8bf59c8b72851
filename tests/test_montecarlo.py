"""Monte Carlo of both levels: reproducibility and the frequency-separation check."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.scenario import load_scenario
from workbench.simulation import montecarlo as mc


@pytest.fixture(scope="module")
def quiet_scenario(tmp_path_factory):
    # No turn-on biases and no scale-factor errors (per-run constants that are not part
    # of the spectral model): the stationary-leg errors are then driven by the stochastic
    # sources only, so N_eff is large and the comparison with the analysis is sharp.
    p = tmp_path_factory.mktemp("sc") / "quiet.toml"
    p.write_text("[imu.gyro]\nturn_on_bias_dps = 0.0\nscale_factor_ppm = 0.0\n"
                 "[imu.accel]\nturn_on_bias_mg = 0.0\nbias_instability_ug = 0.0\n"
                 "scale_factor_ppm = 0.0\n")
    return load_scenario(p)


@pytest.fixture(scope="module")
def level1_quiet(quiet_scenario):
    return mc.simulate_level1(quiet_scenario, 4, 7)


@pytest.mark.parametrize("name", ["aperiodic", "paper3", "astatic3", "av", pytest.param(
    "kf2", marks=pytest.mark.xfail(strict=True, reason=(
        "known open defect: kf2's slowest pole (~53 s) leaves only 60 s of the 240 s "
        "stationary leg scored, and the MC RMS disagrees with the steady-state prediction")))])
def test_level1_frequency_separation(level1_quiet, name):
    e = level1_quiet["estimators"][name]
    for axis in ("roll", "pitch"):
        chk = e[f"check_{axis}"]
        assert chk["ok"], (name, axis, chk)


@pytest.fixture(scope="module")
def level2_run():
    return mc.simulate_level2(load_scenario(), 4, 3, outage_durations=(30.0,), tuned=False)


@pytest.mark.parametrize("name", ["kf_full", "mc", pytest.param(
    "kf_reduced_optimal", marks=pytest.mark.xfail(strict=True, reason=(
        "known open defect: the velocity RMS is 0.85x the prediction, outside the chi-square "
        "bound from the estimated N_eff; not yet explained")))])
def test_level2_frequency_separation(level2_run, name):
    s = level2_run["separation"][name]
    assert s["check_x"]["ok"] and s["check_v"]["ok"], s
    # and they are not vacuous: at least 20 independent samples behind each
    assert s["check_x"]["n_eff"] > 20


def test_level2_full_kf_is_best_on_the_design_model(level2_run):
    sep = level2_run["separation"]
    # the optimal filter's Monte Carlo error is the smallest, within the MC spread
    kf = sep["kf_full"]["check_x"]
    for name in ("kf_reduced_optimal", "mc"):
        assert sep[name]["rms_x_m"] > kf["lower"]


def test_same_seed_same_numbers_different_seed_different(quiet_scenario):
    a = mc.simulate_level1(quiet_scenario, 2, 11)
    b = mc.simulate_level1(quiet_scenario, 2, 11)
    c = mc.simulate_level1(quiet_scenario, 2, 12)
    assert json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True, default=str)
    ra = a["estimators"]["paper3"]["rms_roll_deg"]
    assert ra != c["estimators"]["paper3"]["rms_roll_deg"]


def test_bad_runs():
    with pytest.raises(ValueError, match="runs must be at least 1"):
        mc.simulate_level1(load_scenario(), 0, 1)
    with pytest.raises(ValueError, match="do not fit"):
        mc.simulate_level2(load_scenario(), 1, 1, outage_durations=(1000.0,))


def test_design_model_sampler_has_the_exact_covariance():
    # Var ΔV(t) = S_a t³/3 for ΔV̇ = Δa, Δȧ = ξ from rest
    S_a, dt, m = 2.0, 0.5, 40
    x, v = mc._design_model_errors(5, np.arange(400), m, dt, S_a)
    t = m * dt
    var_v = np.var(v[..., -1])
    rel = np.sqrt(2 / v[..., -1].size)  # relative std of a variance estimate
    assert var_v == pytest.approx(S_a * t**3 / 3, rel=4 * rel)
    assert np.var(x[..., -1]) == pytest.approx(S_a * t**5 / 20, rel=4 * rel)
