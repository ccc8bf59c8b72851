"""Noise identification from static logs: Allan fits, PSD convention, rest detection, scenario."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.signal

from workbench.analysis import allan
from workbench.data.recording import Recording
from workbench.evaluation.identify import identify, rest_segments
from workbench.simulation.sensors import gauss_markov, random_walk, white_sigma

G = 9.80665
F = 100.0                      # Hz
N_ONE_HOUR = 360_000           # one hour at 100 Hz
N_G, K_G = 1e-4, 3e-5          # gyro white (rad/s/√Hz), rate RW (rad/s/√s): √3N/K = 5.8 s
N_A, K_A = 2e-3, 6e-4          # accel white (m/s²/√Hz) and random walk (m/s²/√s)
# Over 30 seeds the fitted K scatters by 4.5 % (1σ), so the 20 % bound is 4σ per channel.


def _static(seed, n=N_ONE_HOUR, gyro_drift=None, accel_drift=None, moving=None):
    """A static log: project sensor model (white + drift), gravity on -z, optional motion."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / F
    gyro = rng.standard_normal((n, 3)) * white_sigma(N_G, F)
    accel = rng.standard_normal((n, 3)) * white_sigma(N_A, F) + [0.0, 0.0, -G]
    gyro += random_walk(rng, n, [K_G] * 3, 1 / F) if gyro_drift is None else gyro_drift
    accel += random_walk(rng, n, [K_A] * 3, 1 / F) if accel_drift is None else accel_drift
    if moving is not None:
        i0, i1 = (int(x * F) for x in moving)
        gyro[i0:i1] += 0.5 * np.sin(np.arange(i1 - i0) / F * 2.0)[:, None]
    return Recording(name="synthetic", kind="csv", time=t, gyro=gyro, accel=accel, rate_hz=F,
                     sensor_frame="FRD", frd=True)


def test_allan_white_coefficient_is_the_two_sided_density():
    """Discrete σ at f: S = σ²/f = N²; σ_A(τ) = N/√τ; the two-sided Welch PSD is N² too."""
    rng = np.random.default_rng(3)
    sigma = 0.02
    x = rng.standard_normal(200_000) * sigma
    N = sigma / math.sqrt(F)
    fit = allan.fit_allan(allan.allan_deviation(x, F))
    assert fit.identified["white"]
    assert abs(fit.coef["white"] / N - 1) < 0.02
    _, p = scipy.signal.welch(x, fs=F, nperseg=4096, return_onesided=False)
    assert abs(np.mean(p) / N**2 - 1) < 0.02           # two-sided PSD S = N²
    _, p1 = scipy.signal.welch(x, fs=F, nperseg=4096)
    assert abs(np.median(p1) / (2 * N**2) - 1) < 0.05  # one-sided is 2N²: not our convention


def test_gauss_markov_avar_limits():
    """K²τ/3 with K² = 2σ²/τc for τ ≪ τc, 2σ²τc/τ for τ ≫ τc, peak 0.62σ at 1.89 τc."""
    s, tc = 2.0, 10.0
    assert allan.gauss_markov_avar(np.array([1e-3]), s, tc)[0] == pytest.approx(
        2 * s**2 / tc * 1e-3 / 3, rel=1e-3)
    assert allan.gauss_markov_avar(np.array([1e5]), s, tc)[0] == pytest.approx(
        2 * s**2 * tc / 1e5, rel=1e-3)
    tau = np.logspace(-1, 3, 4001)
    a = np.sqrt(allan.gauss_markov_avar(tau, s, tc))
    assert a.max() / s == pytest.approx(0.6180, abs=2e-3)
    assert tau[np.argmax(a)] / tc == pytest.approx(1.89, abs=0.02)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_white_within_5_and_random_walk_within_20_percent(seed):
    res = identify(_static(seed))
    for fits, N, K in ((res.gyro, N_G, K_G), (res.accel, N_A, K_A)):
        for f in fits:
            assert f.identified["white"] and f.identified["random_walk"]
            assert abs(f.coef["white"] / N - 1) < 0.05
            assert abs(f.coef["random_walk"] / K - 1) < 0.20


def test_gauss_markov_drift_recovered_and_bias_instability_within_its_interval():
    """GM drift (σ, τc) of the project's sensor model; a flicker floor from allantools (Kasdin)."""
    from allantools import noise_kasdin

    rng = np.random.default_rng(5)
    sig, tc = 2e-4, 30.0
    gm = gauss_markov(rng, N_ONE_HOUR, [sig] * 3, tc, 1 / F)
    np.random.seed(7)                        # allantools' generator draws from numpy's global state
    floor = 3e-5                             # flicker-FM Allan floor (rad/s)
    flick = []
    for _ in range(3):
        nz = noise_kasdin.Noise(N_ONE_HOUR + 1, qd=1.0, b=-3)   # phase PSD ∝ f^-3: flicker FM
        nz.generateNoise()
        y = np.diff(nz.time_series) / (1 / F)
        flick.append(y * floor / nz.adev(1 / F, 10.0))
    flick = np.stack(flick, axis=1)
    rec = _static(5, gyro_drift=gm, accel_drift=flick * 10)
    res = identify(rec)
    for f in res.gyro:                       # Gauss–Markov: σ, τc
        assert f.gm_sigma is not None and abs(f.gm_sigma / sig - 1) < 0.3
        assert 0.5 < f.gm_tau / tc < 2.0
    b_true = 10 * floor / allan.FLICKER_FACTOR
    fits = [allan.fit_allan(f.curve, ci=0.95) for f in res.accel]
    for f in fits:
        assert f.identified["bias_instability"]
        lo, hi = f.interval["bias_instability"]
        assert lo <= b_true <= hi, (lo, b_true, hi)


def test_rest_segments_and_bad_segments():
    rec = _static(1, n=120 * int(F), moving=(40.0, 55.0))
    segs = rest_segments(rec)
    assert len(segs) == 2
    longest = (segs[0][1] - segs[0][0]) / F
    assert 60 < longest <= 65.01
    res = identify(rec)
    assert res.segment_s[0] >= 55.0 - 1.0
    with pytest.raises(ValueError, match="reversed"):
        identify(rec, segment=(50.0, 20.0))
    with pytest.raises(ValueError, match="outside"):
        identify(rec, segment=(10.0, 500.0))
    r2 = identify(rec, segment=(0.0, 39.0), tau_range=(0.001, None))
    assert any("too low" in w and "100 Hz" in w for w in r2.warnings)
    assert any("bias_instability" in x and "needs hours" in x for x in r2.not_identifiable)
    assert r2.to_dict()["gyro"]["bias_instability_dph"] == [None, None, None]


def test_no_rest_names_the_longest_rest():
    rec = _static(2, n=60 * int(F), moving=(5.0, 60.0))
    with pytest.raises(ValueError, match=r"longest rest found is 5\.0 s"):
        identify(rec)


def test_identified_scenario_round_trips_through_compare(tmp_path):
    from workbench.analysis.compare import compare_estimators
    from workbench.shell.documents import compare_document

    def compare_result(sc):
        return compare_document(compare_estimators(sc))

    from workbench.scenario import load_scenario

    res = identify(_static(4, n=600 * int(F)))
    path = tmp_path / "mine.toml"
    path.write_text(res.scenario_toml())
    sc = load_scenario(path)
    assert sc["provenance"]["source"] == "identify"
    g, a = sc["imu"]["gyro"], sc["imu"]["accel"]
    n_g = math.sqrt(np.mean([f.coef["white"] ** 2 for f in res.gyro])) * 180 / math.pi
    assert g["noise_density_dps_rthz"] == pytest.approx(n_g, rel=1e-12)
    hand = tmp_path / "hand.toml"
    hand.write_text(
        f"[imu]\nrate_hz = {sc['imu']['rate_hz']!r}\n"
        f"[imu.gyro]\nnoise_density_dps_rthz = {g['noise_density_dps_rthz']!r}\n"
        f"bias_instability_dph = {g['bias_instability_dph']!r}\n"
        f"bias_correlation_time_s = {g['bias_correlation_time_s']!r}\n"
        f"[imu.accel]\nnoise_density_ug_rthz = {a['noise_density_ug_rthz']!r}\n"
        f"bias_instability_ug = {a['bias_instability_ug']!r}\n"
        f"bias_correlation_time_s = {a['bias_correlation_time_s']!r}\n")
    r1 = compare_result(load_scenario(path))
    r2 = compare_result(load_scenario(hand))
    e1, e2 = r1["level1"]["estimators"], r2["level1"]["estimators"]
    assert e1.keys() == e2.keys()
    for k in e1:
        assert e1[k]["rms_angle_deg"] == e2[k]["rms_angle_deg"]
        assert e1[k]["T"] == e2[k]["T"]
    assert r1["level2"] == r2["level2"]
    # and the identified noise moved the answer away from the shipped datasheet figures
    r0 = compare_result(load_scenario(None))
    assert r0["level1"]["estimators"]["paper3"]["rms_angle_deg"] != \
        e1["paper3"]["rms_angle_deg"]


def test_px4_rest_gyro_within_factor_2_of_the_published_density(data_dir):
    """PX4 sample (AUAV-X21, primary IMU MPU-6000: device id 0x21 in CAL_GYRO0_ID) at rest
    after the hand rotation: the identified gyro densities lie within a factor of 2 of the
    MPU-6000/6050 datasheet density 0.005 °/s/√Hz."""
    from workbench.data import read_recording

    rec = read_recording(data_dir / "px4" / "sample.ulg")
    res = identify(rec)
    assert res.segment_s[0] > 5.0 and res.duration_s > 30.0
    dens = [v for v in res.to_dict()["gyro"]["noise_density_dps_rthz"] if v is not None]
    assert dens
    for v in dens:
        assert 0.5 < v / 0.005 < 2.0
    # the x and y gyros carry a tone (Allan nulls at τ = k/6 Hz) below 0.5 s: above it every
    # axis shows its white noise
    res = identify(rec, tau_range=(0.5, None))
    dens = res.to_dict()["gyro"]["noise_density_dps_rthz"]
    assert None not in dens
    for v in dens:
        assert 0.5 < v / 0.005 < 2.0


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "workbench.shell.cli", *args],
                          capture_output=True, text=True, timeout=300)


def test_cli_bad_input_exit_2(data_dir):
    p = _cli("identify", str(data_dir / "navego" / "imu1.mat"))
    assert p.returncode == 2 and "longest rest found" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    ulg = str(data_dir / "px4" / "sample.ulg")
    for seg in ("30:10", "0:900"):
        p = _cli("identify", ulg, "--segment", seg, "--json")
        assert p.returncode == 2 and p.stdout == ""
        assert len(p.stderr.strip().splitlines()) == 1


def test_cli_json_layout_and_scenario(data_dir, tmp_path, capsys):
    import json

    from workbench.scenario import load_scenario
    from workbench.shell.cli import main

    out = tmp_path / "px4.toml"
    assert main(["identify", str(data_dir / "px4" / "sample.ulg"), "--out", str(out),
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d["gyro"]) >= {"noise_density_dps_rthz", "bias_instability_dph",
                              "rate_random_walk_dps_per_rts", "gm_sigma_dps", "gm_tau_s"}
    assert set(d["accel"]) >= {"noise_density_ug_rthz", "bias_instability_ug",
                               "accel_random_walk_ug_per_rts"}
    assert d["scenario"] == str(out) and len(d["segment_s"]) == 2
    listed = {"gyro": ("noise_density_dps_rthz", "bias_instability_dph",
                       "rate_random_walk_dps_per_rts"),
              "accel": ("noise_density_ug_rthz", "bias_instability_ug",
                        "accel_random_walk_ug_per_rts")}
    for triad, keys in listed.items():
        for key in keys:
            if None in d[triad][key]:    # every null of the interface is named
                assert any(x.startswith(f"{triad}.{key}") for x in d["not_identifiable"])
        if None in d[triad]["gm_tau_s"]:
            assert any(x.startswith(f"{triad}.gm_sigma/gm_tau") for x in d["not_identifiable"])
    sc = load_scenario(out)
    assert sc["provenance"]["segment_s"] == pytest.approx(d["segment_s"])
    assert main(["spectrum", str(data_dir / "px4" / "sample.ulg"), "--no-replay",
                 "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert set(s["estimators"]["paper3"]) >= {"predicted_tilt_rms_deg", "replayed_tilt_rms_deg"}
    assert set(s["vibration"]) >= {"accel_peak_mps2", "accel_p99_mps2", "clipping"}


def test_table_is_a_dataframe_of_the_si_figures():
    """``.table()``: one row per figure (SI units in the names), columns x, y, z, equal to the
    fits' own values; the degree figures of the JSON document are the same numbers scaled."""
    import pandas as pd

    from workbench.evaluation.identify import TABLE_ROWS

    res = identify(_static(3, n=60_000))
    t = res.table()
    assert isinstance(t, pd.DataFrame) and list(t.columns) == ["x", "y", "z"]
    assert list(t.index) == [f"{tr}.{k}" for tr, rows in TABLE_ROWS.items() for k in rows]
    for i, f in enumerate(res.gyro):
        assert t.loc["gyro.noise_density_rad_per_s_rthz", "xyz"[i]] == f.value("white")
        assert t.loc["gyro.noise_density_rad_per_s_rthz", "xyz"[i]] == pytest.approx(N_G, rel=0.2)
    for i, f in enumerate(res.accel):
        assert t.loc["accel.noise_density_mps2_rthz", "xyz"[i]] == f.value("white")
    doc = res.to_dict()
    np.testing.assert_allclose(np.rad2deg(t.loc["gyro.noise_density_rad_per_s_rthz"].to_numpy()),
                               doc["gyro"]["noise_density_dps_rthz"], rtol=1e-15)
    rw = [np.nan if v is None else v for v in doc["gyro"]["rate_random_walk_dps_per_rts"]]
    np.testing.assert_allclose(np.rad2deg(t.loc["gyro.rate_random_walk_rad_per_s_per_rts"]
                                          .to_numpy(float)), rw, rtol=1e-15)
