"""A user's own flight: replay without a reference, no truth inside any estimator, the
default chosen from what the log holds, bad sensor-model fields, peers that fail."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.stats

from workbench.evaluation import replay
from workbench.data import read_recording
from workbench.data.csvlog import read_csv, write_csv
from workbench.data.geodesy import ned_to_geodetic
from workbench.data.recording import geodetic_to_ned
from workbench.data.sensor_model import (
    file_sensor_model,
    noise_from_second_differences,
    sensor_model,
)
from workbench.evaluation.replay.consistency import innovation_statistics


@pytest.fixture(scope="module")
def navego(data_dir):
    return read_recording(data_dir / "navego" / "imu1.mat")


@pytest.fixture(scope="module")
def both(navego, tmp_path_factory):
    """The NaveGo flight replayed from the .mat (with its truth) and from a CSV of the
    same samples without any reference column."""
    path = write_csv(navego, tmp_path_factory.mktemp("own") / "navego.csv", reference=False)
    bare = read_csv(path)
    kw = {"peers": (), "budget": False, "outages_s": ()}
    return replay.replay(navego, **kw), replay.replay(bare, **kw), bare


def test_the_csv_holds_the_aircraft_data_bit_for_bit(navego, both):
    bare = both[2]
    assert bare.reference is None and bare.kind == "csv"
    for k in ("time", "gyro", "accel"):
        assert np.array_equal(getattr(bare, k), getattr(navego, k)), k
    for k in ("time", "position_ned", "velocity_ned", "position_std", "velocity_std"):
        assert np.array_equal(getattr(bare.gnss, k), getattr(navego.gnss, k)), k
    assert bare.rate_hz == navego.rate_hz and bare.gnss.origin == navego.gnss.origin


def test_no_truth_reaches_an_estimator(both):
    """Every estimator, level 2's states and the exported navigation: the same bits with
    and without the reference (the truth only scores)."""
    with_ref, without, _ = both
    non_oracle = [n for n in with_ref.down if not replay.is_oracle(n)]
    assert set(non_oracle) == set(without.down)
    for n in non_oracle:
        assert np.array_equal(with_ref.down[n], without.down[n]), n
    for n, q in with_ref.level2_run.states.items():
        assert np.array_equal(q, without.level2_run.states[n]), n
    h1, r1 = replay.export_columns(with_ref)
    h2, r2 = replay.export_columns(without)
    assert h1 == h2 and h1[-6:] == list(replay.NAV_COLUMNS)
    nav = slice(len(h1) - 6, None)
    assert np.array_equal(r1[:, nav], r2[:, nav], equal_nan=True)
    # the oracle is fed with the truth and is kept apart
    assert "double_deck_oracle" in with_ref.oracles and "double_deck_oracle" not in \
        with_ref.estimators


def test_reference_free_document(both):
    d = both[1].to_dict()
    assert d["reference"] is None and d["scored"] is False
    assert d["default_estimator"] == "double_deck" and "GNSS velocity" in d["default_reason"]
    assert d["default_level2_estimator"] == replay.DEFAULT_LEVEL2_ESTIMATOR
    assert d["estimators"]["double_deck"] == {} and "level2" not in d
    inn = d["unscored"]["innovation"]
    lo, hi = inn["nis_band"]
    assert lo < 2.0 < hi and inn["epochs"] > 1000
    assert set(d["unscored"]["agreement_deg"]) >= {"paper3_cal", "av"}
    assert d["unscored"]["double_deck_channels"]["alignment_chi2"] is not None
    with pytest.raises(ValueError, match="no reference"):
        both[1].settled_scores(["double_deck"])


def test_the_exported_navigation_follows_the_gnss(both):
    """After level 2 has settled, the exported horizontal position lies within a few
    GNSS sigmas of the fixes (5 m per axis stated), and is empty before the first fix."""
    res = both[1]
    lat, lon, h, v = replay.navigation_solution(res)
    g = res.recording.gnss
    j = np.searchsorted(res.recording.time, g.time)
    x = geodetic_to_ned(lat[j], lon[j], h[j], g.origin)
    late = g.time > 100.0
    d = np.linalg.norm(x[late, :2] - g.position_ned[late, :2], axis=1)
    assert np.sqrt(np.mean(d ** 2)) < 3 * 5.0 * math.sqrt(2)
    assert np.isfinite(lat).all()          # the first fix is at the first IMU sample


def test_ned_to_geodetic_inverts_geodetic_to_ned():
    rng = np.random.default_rng(0)
    origin = (-0.573, -1.2007, 700.0)
    p = rng.uniform(-5e4, 5e4, (200, 3))
    p[:, 2] = rng.uniform(-3000.0, 100.0, 200)
    lat, lon, h = ned_to_geodetic(p, origin)
    np.testing.assert_allclose(geodetic_to_ned(lat, lon, h, origin), p, atol=1e-6)
    with pytest.raises(ValueError, match="shape"):
        ned_to_geodetic(np.zeros(3), origin)


def test_imu_only_log_runs_with_the_any_orientation_default(navego):
    rec = dataclasses.replace(navego.slice(0, 4000), gnss=None, reference=None)
    res = replay.replay(rec, peers=(), budget=False)
    d = res.to_dict()
    assert d["scored"] is False and d["default_estimator"] == replay.DEFAULT_ESTIMATOR
    assert "no GNSS" in d["default_reason"]
    assert "double_deck" not in res.down and "level2" not in d
    head, rows = replay.export_columns(res)
    assert rows.shape[0] == rec.n and "nav_lat_rad" not in head


def test_noise_density_from_second_differences():
    """White noise of σ = 0.01: the robust estimate is within 4 SE of σ.  The MAD's
    standard error for n independent normal samples is 1.17 σ/√n; second differences are
    correlated (lag-1 ρ = −2/3), so n/3 independent samples are taken, conservatively."""
    rng = np.random.default_rng(5)
    n = 30000
    t = np.arange(n) / 200.0
    x = 0.01 * rng.standard_normal((n, 3)) + np.sin(0.3 * t)[:, None]   # slow motion added
    s = noise_from_second_differences(x)
    se = 1.17 * 0.01 / math.sqrt(n / 3)
    assert np.all(np.abs(s - 0.01) < 4 * se), s


def test_sensor_model_never_reads_the_files_error_fields(navego):
    m = sensor_model(navego)
    bad = dataclasses.replace(navego, metadata={**navego.metadata, "sensor_errors": {
        "arw": np.full(3, 1.0), "gb_sta": np.full(3, 9.0)}})
    assert sensor_model(bad) == m
    assert "second differences" in m["source"]
    # NaveGo's own density (arw 5.8e-4 rad/s/√Hz) is what the log's samples show
    assert m["gyro_noise"] == pytest.approx(5.82e-4, rel=0.05)


def test_bad_sensor_model_fields_are_named_and_mended(navego):
    err = {"arw": np.full(3, 5.8e-4), "vrw": np.array([3e-3, np.nan, 3e-3]),
           "gb_sta": -np.full(3, 0.05), "ab_sta": np.full(3, 0.49)}
    rec = dataclasses.replace(navego.slice(0, 2000),
                              metadata={**navego.metadata, "sensor_errors": err})
    notes = []
    m = file_sensor_model(rec, notes)
    assert m["gyro_bias_sd"] == pytest.approx(0.05)
    assert m["accel_noise"] == sensor_model(rec)["accel_noise"]
    assert any("'gb_sta'" in n and "magnitude" in n for n in notes)
    assert any("'vrw'" in n and "not finite" in n for n in notes)
    del err["ab_sta"]
    notes.clear()
    file_sensor_model(rec, notes)
    assert any("no 'ab_sta'" in n for n in notes)


def test_a_failing_peer_is_noted_not_fatal(navego, monkeypatch):
    from workbench.evaluation.peers import attitude as peerlib

    def boom(rec, names):
        raise KeyError("bias_x")

    monkeypatch.setattr(peerlib, "run_peers", boom)
    rec = navego.slice(0, 4000)
    res = replay.replay(rec, estimators=["av"], peers=("vqf",), level2=False, budget=False)
    assert res.peer_notes["vqf"].startswith("failed: KeyError")


def test_innovation_statistics_of_the_model_itself():
    """Measurements simulated from the filter's own model: the NIS mean lies inside its
    95 % band in at least 17 of 20 seeded runs (binomial, p = 0.95: P(< 17) ≈ 1.6 %)."""
    from workbench.evaluation.replay.consistency import _discrete_model

    dt, S_a, sx, sv, m = 0.2, 1e-3, 2.0, 0.05, 1500
    Phi, Q = _discrete_model(S_a, dt)
    Lq = np.linalg.cholesky(Q + 1e-30 * np.eye(3))
    t = np.arange(m) * dt
    inside = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        x = np.zeros((2, 3))
        z = np.empty((2, m, 2))
        for k in range(m):
            x = x @ Phi.T + rng.standard_normal((2, 3)) @ Lq.T
            z[:, k, 0] = x[:, 0] - sx * rng.standard_normal(2)
            z[:, k, 1] = x[:, 1] - sv * rng.standard_normal(2)
        s = innovation_statistics(t, z, np.ones(m, bool), S_a, sx, sv)
        inside += s["consistent"]
    assert inside >= 17
    assert scipy.stats.binom.cdf(16, 20, 0.95) < 0.02


def test_cli_replays_a_reference_free_csv(navego, tmp_path):
    path = write_csv(navego.slice(0, 24000), tmp_path / "own.csv", reference=False)
    out = tmp_path / "export.csv"
    p = subprocess.run([sys.executable, "-m", "workbench.shell.cli", "replay", str(path),
                        "--peers", "none", "--json", "--export", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["reference"] is None and d["scored"] is False
    assert d["export"]["rows"] == 24000 and d["export"]["columns"][-6:] == list(
        replay.NAV_COLUMNS)
    head = out.read_text().splitlines()[0].split(",")
    assert head[:4] == ["time_s", "down_x", "down_y", "down_z"]
