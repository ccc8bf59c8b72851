"""Peer libraries driven with their conventions: at rest they report the reference vertical.

A wrong axis, unit or sign convention shows up as a 180 deg (or 90 deg) error.
Each peer runs on static segments: BROAD (z up), PX4 (FRD, z down) and BROAD's
rest rotated into arbitrary orientations (the reference rotated with it).

Tolerance: mean over the second half of the segment of the angle between peer
and reference; 0.5 deg for the optical/EKF2-vs-accelerometer alignment and bias
budget (see test_readers) + gyro bias (< 0.005 rad/s) x filter time constant
(<= 1 s) = 0.3 deg, + 3 sigma/sqrt(N) of the accelerometer-vertical noise.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from workbench.evaluation import metrics
from workbench.evaluation.peers import attitude as peers
from workbench.data import read_recording
from workbench.data.recording import static_mask

AVAILABLE = [n for n, why in peers.available().items() if why is None]


def _axis_angle_matrix(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@pytest.fixture(scope="module")
def broad_rest(data_dir):
    rec = read_recording(data_dir / "broad" / "10_undisturbed_slow_translation_A.hdf5")
    n = int(20 * rec.rate_hz)
    assert not rec.score[:n].any()  # the sensor lies still before 'movement'
    return rec.slice(0, n)


@pytest.fixture(scope="module")
def px4_rest(data_dir):
    rec = read_recording(data_dir / "px4" / "sample.ulg")
    rest = static_mask(rec.gyro, rec.accel, rec.rate_hz)
    stop = int(np.argmin(rest))  # first non-rest sample: the log starts at rest
    assert stop > 1.5 * rec.rate_hz
    return rec.slice(0, stop)


def _rotated(rec, R):
    """The same rest seen by a sensor mounted with rotation R (v' = R v)."""
    ref = rec.reference
    ref = dataclasses.replace(ref, down=ref.down @ R.T, quaternion=None, earth_frame=None)
    return dataclasses.replace(rec, gyro=rec.gyro @ R.T, accel=rec.accel @ R.T, reference=ref,
                               frd=False)


def _tolerance_deg(rec):
    half = rec.n // 2
    sig = rec.accel_down[half:].std(axis=0).max()
    return 0.8 + np.degrees(3 * sig / np.sqrt(rec.n - half))


def _check(name, rec):
    d = peers.run_peer(name, rec)
    assert d.shape == (rec.n, 3)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    half = rec.n // 2
    e = metrics.inclination_error(d[half:], rec.reference_down_imu[half:])
    ok = np.isfinite(e)
    assert ok.sum() > 0.9 * (rec.n - half)
    assert np.degrees(e[ok].mean()) < _tolerance_deg(rec), name


@pytest.mark.parametrize("name", AVAILABLE)
def test_peer_static_broad(name, broad_rest):
    _check(name, broad_rest)


@pytest.mark.parametrize("name", AVAILABLE)
def test_peer_static_px4_frd(name, px4_rest):
    _check(name, px4_rest)


ROTATIONS = {
    "upside_down": ([1, 0, 0], np.pi),
    "on_side": ([0, 1, 0], np.pi / 2),
    "oblique": ([1, 2, 3], 2.0),
}


@pytest.mark.parametrize("rot", list(ROTATIONS))
@pytest.mark.parametrize("name", [n for n in AVAILABLE if n != "complementary"])
def test_peer_static_any_orientation(name, rot, broad_rest):
    """Quaternion peers work at any attitude (complementary is Euler-based: excluded)."""
    R = _axis_angle_matrix(*ROTATIONS[rot])
    rec = _rotated(broad_rest, R)
    # the rotated accelerometer vertical still matches the rotated reference
    assert np.degrees(metrics.inclination_error(rec.accel_down.mean(0),
                                                np.nanmean(rec.reference_down_imu, 0))) < 0.5
    _check(name, rec)


def test_complementary_static_upside_down(broad_rest):
    """ahrs.Complementary integrates body rates as Euler rates (wrong far from level
    in motion); at rest there is no rotation, so even upside down its vertical is right."""
    if "complementary" not in AVAILABLE:
        pytest.skip("ahrs not installed")
    _check("complementary", _rotated(broad_rest, _axis_angle_matrix([1, 0, 0], np.pi)))


def test_missing_peer_is_absent_with_note(monkeypatch, broad_rest):
    real = peers.available()
    fake = dict(real, vqf="package 'vqf' not importable (ImportError: test)")
    monkeypatch.setattr(peers, "available", lambda: fake)
    out = peers.run_peers(broad_rest.slice(0, 300), names=["vqf", "basicvqf"])
    assert "vqf" not in out.down and "not importable" in out.notes["vqf"]
    if real["basicvqf"] is None:
        assert out.down["basicvqf"].shape == (300, 3)
    with pytest.raises(ValueError, match="unavailable"):
        peers.run_peer("vqf", broad_rest)


def test_unknown_peer(broad_rest):
    with pytest.raises(ValueError, match="did you mean 'mahony'"):
        peers.run_peer("mahoney", broad_rest)
