"""python-ins as a two-level peer: frames, time stamps, missing package, real static rest.

Frames are checked with a known answer: a sensor at rest on the Earth (gyros read the
Earth rate, accelerometers read −g_n in body axes) rotated about body x through 90°
in 9 s, then about body z.  A wrong axis or sign convention shows as degrees of error;
the tolerance, 0.05°, is the attitude error the filter's own covariance allows with a
1° initial level SD after 60 position/velocity fixes of a sensor at rest (an order
below any convention error).
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.evaluation import metrics, replay
from workbench.evaluation.peers import pyins as peers_pyins
from workbench.data import read_recording
from workbench.data.recording import Recording, Reference, Track
from workbench.core.geometry import down_from_roll_pitch as down_from_euler

pyins = pytest.importorskip("pyins")

LAT, LON, H = np.deg2rad(-32.8), np.deg2rad(-68.8), 700.0


def _rotating(rate=50.0, duration=11.0, start_ok=True):
    from pyins import earth

    from workbench.core import geometry as kin

    t = np.arange(0.0, duration, 1.0 / rate)
    roll = np.deg2rad(np.clip(10.0 * (t - 1.0), 0.0, 90.0))
    yaw = np.deg2rad(20.0 + 5.0 * np.clip(t - 10.0, 0.0, None))
    pitch = np.full_like(t, np.deg2rad(5.0))
    e = np.stack([roll, pitch, yaw], -1)
    C = kin.euler_to_dcm(e)                                      # body -> NED
    q = kin.euler_to_quat(e)
    w = kin.quat_to_rotvec(kin.quat_multiply(kin.quat_conjugate(q[:-1]), q[1:])) * rate
    w_b = np.vstack([w[:1], 0.5 * (w[1:] + w[:-1]), w[-1:]])
    w_ie = earth.RATE * np.array([np.cos(LAT), 0.0, -np.sin(LAT)])
    gyro = w_b + np.einsum("nji,j->ni", C, w_ie)
    g = earth.gravity(np.rad2deg(LAT), H)
    accel = np.einsum("nji,j->ni", C, [0.0, 0.0, -g])
    tg = np.arange(0.0, duration, 0.2) + (0.0 if start_ok else duration)
    n = tg.size
    gnss = Track(time=tg, lat=np.full(n, LAT), lon=np.full(n, LON), h=np.full(n, H),
                 velocity_ned=np.zeros((n, 3)), position_ned=np.zeros((n, 3)),
                 position_std=np.array([0.5, 0.5, 1.0]), velocity_std=np.array([0.01] * 3),
                 origin=(LAT, LON, H))
    ref = Reference("truth", t, down_from_euler(roll, pitch), roll=roll, pitch=pitch, yaw=yaw,
                    track=Track(time=t, position_ned=np.zeros((t.size, 3)),
                                velocity_ned=np.zeros((t.size, 3)), lat=np.full(t.size, LAT),
                                lon=np.full(t.size, LON), h=np.full(t.size, H),
                                origin=(LAT, LON, H)))
    return Recording("rot", "csv", t, gyro, accel, rate, "FRD", frd=True, gnss=gnss,
                     reference=ref)


def test_frames_on_a_synthetic_rotation():
    rec = _rotating()
    r = peers_pyins.run_pyins(rec, start="reference")
    assert r.initialisation == "reference"
    e = np.rad2deg(metrics.inclination_error(r.down, rec.reference_down_imu))
    assert e.max() < 0.05, e.max()
    assert np.abs(r.position_ned).max() < 0.5 and np.abs(r.velocity_ned).max() < 0.05


def test_without_reference_aligns_from_gnss_and_static_rest():
    rec = _rotating()
    import dataclasses
    bare = dataclasses.replace(rec, reference=None)
    r = peers_pyins.run_pyins(bare)
    assert r.initialisation == "gnss+static alignment"
    # the aircraft start reads no reference: the same numbers with and without one
    r2 = peers_pyins.run_pyins(rec)
    assert np.array_equal(r.down, r2.down) and np.array_equal(r.position_ned, r2.position_ned)
    e = np.rad2deg(metrics.inclination_error(r.down, rec.reference_down_imu))
    assert e[rec.time > 2.0].max() < 0.1, e.max()


def test_initial_timestamp_pitfall_is_a_clear_message():
    rec = _rotating(start_ok=False)                # every fix after the last IMU sample
    with pytest.raises(ValueError, match="no GNSS fix after the first IMU time stamp"):
        peers_pyins.run_pyins(rec)


def test_static_rest_of_navego(data_dir):
    """NaveGo's first 2.5 s are at rest: started from the reference, pyins's vertical
    drifts at most as fast as the unaided gyros would with the file's ~3 deg/s biases
    (|b| t; a wrong frame would give tens of degrees at once) and starts on the truth."""
    rec = read_recording(data_dir / "navego" / "imu1.mat").slice(0, 500)
    r = peers_pyins.run_pyins(rec, start="reference")
    assert r.initialisation == "reference"
    e = metrics.inclination_error(r.down, rec.reference_down_imu)
    bg, _ = replay.realised_biases(rec)
    t = rec.time - rec.time[0]
    assert e[0] < 1e-6
    assert np.all(e <= np.linalg.norm(bg) * t + np.deg2rad(0.05))


def test_missing_package_note(monkeypatch, capsys, data_dir):
    monkeypatch.setattr(peers_pyins, "pyins_available", lambda: peers_pyins.PYINS_MISSING)
    rec = read_recording(data_dir / "navego" / "imu1.mat").slice(0, 2000)
    res = replay.replay(rec, estimators=["av"], peers=("pyins",), level2=False, budget=False)
    assert res.peer_notes["pyins"] == "not installed (pip install .[peers])"
    assert "pyins" not in res.peers
    from workbench.shell.commands import replay as cmd
    text = cmd.render(res.to_dict())
    assert "pyins: not installed (pip install .[peers])" in text


def test_time_step_defaults_to_the_gnss_interval_and_is_checked():
    rec = _rotating()
    assert peers_pyins._time_step(rec, None) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="time_step must be positive"):
        peers_pyins.run_pyins(rec, time_step=-0.1)
