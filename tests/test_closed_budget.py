"""What the closed double deck's tilt error on NaveGo is made of, and the levelled starts.

The budget re-runs the closed deck without its in-motion alignment, and without it
but with the file's realised biases (from the truth) removed and the matching
channels frozen.  Checked here: the run as is equals the replay's own settled score
(one computation, two routes); the alignment and, without it, the given biases both
take the tilt far below the unaligned run (the unaligned gap is the channels'
convergence); the alignment's bias errors are within its own posterior SDs; a
levelled start begins exactly at the levelling angle of the realised accelerometer
bias, ``∠(d_ref, g d_ref − b_a)`` — for the closed deck and for python-ins alike.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from workbench.evaluation import metrics, replay
from workbench.data import read_recording
from workbench.core.constants import G0


@pytest.fixture(scope="module")
def navego(data_dir):
    return read_recording(data_dir / "navego" / "imu1.mat")


def _levelling_angle(rec) -> float:
    """∠(d_ref, g d_ref − b_a) at the first sample (rad): a static levelling's tilt."""
    _, ba = replay.realised_biases(rec)
    d = rec.reference_down_imu[0]
    v = G0 * d - ba
    return float(np.arccos(np.clip(d @ v / np.linalg.norm(v), -1.0, 1.0)))


def test_closed_budget_decomposes_the_settled_tilt(navego):
    """The budget computed on its own (the closed deck run again) gives the replay's
    settled score as run (to 1e-9 deg) and the replay's budget (which reuses the run);
    the aligned run and, unaligned, both biases given are each below a quarter of the
    unaligned run, and both given is below either single bias given (measured 0.144
    and 0.115 against 1.87; 2.01 and 1.31 deg): with the biases known the structure is
    at python-ins's level (0.106 deg), and the alignment supplies them."""
    res = replay.replay(navego, estimators=["double_deck"], peers=(), outages_s=(),
                        budget=True)
    c = replay.closed_deck_budget(navego)
    s = replay.settled_scores(res, ["double_deck"])
    assert c["as_run_deg"] == pytest.approx(np.rad2deg(s["double_deck"]["tilt_rms_rad"]),
                                            abs=1e-9)
    assert c.keys() == res.closed_budget.keys()
    for k, v in c.items():
        if isinstance(v, (float, list)):
            assert np.allclose(v, res.closed_budget[k], rtol=0, atol=1e-9), k
        else:
            assert v == res.closed_budget[k], k
    assert c["as_run_deg"] < 0.25 * c["unaligned_deg"]
    assert c["biases_given_deg"] < 0.25 * c["unaligned_deg"]
    assert c["biases_given_deg"] < min(c["gyro_bias_given_deg"], c["accel_bias_given_deg"])
    assert c["alignment_s"] == pytest.approx(replay.DD_ALIGNMENT_S, abs=0.01)
    # the first heading change: the reference yaw rate's first crossing of the threshold
    yaw_rate = np.abs(np.gradient(np.unwrap(navego.reference.yaw), navego.time))
    k = np.argmax(yaw_rate > replay.BUDGET_TURN_RATE)
    assert c["first_turn_s"] == pytest.approx(navego.time[k] - navego.time[0])
    assert "closed_deck_budget" in res.to_dict()
    # the method keeps what it computed (the report computes it in its worker)
    m = res.settled_scores(["double_deck"])
    assert m is res.settled_scores(("double_deck",))
    assert m["double_deck"]["tilt_rms_rad"] == s["double_deck"]["tilt_rms_rad"]


def test_alignment_bias_errors_are_within_its_posterior(navego):
    """The alignment's gyro and horizontal accelerometer bias errors against the
    realised biases are within 4 posterior SDs; the vertical one is the gravity
    models' difference — the realised bias is taken against 9.80665 m/s², the deck
    works with the normal gravity γ of the site — within 4 SDs of ``(γ − 9.80665)/g``;
    the fit's χ²/n is within 4 of its own standard deviations of 1 (measured 0.90)."""
    res = replay.replay(navego, estimators=["double_deck"], peers=(), outages_s=(),
                        budget=True)
    c = res.closed_budget
    eg, sg = (np.array(c[f"alignment_gyro_bias_{k}_dps"]) for k in ("error", "sd"))
    ea, sa = (np.array(c[f"alignment_accel_bias_{k}_mg"]) for k in ("error", "sd"))
    assert np.all(np.abs(eg) < 4 * sg), (eg, sg)
    assert np.all(np.abs(ea[:2]) < 4 * sa[:2]), (ea, sa)
    gamma = res.outputs["double_deck"].info["gravity_mps2"]
    assert abs(ea[2] - (gamma - G0) / G0 * 1e3) < 4 * sa[2]
    al = res.to_dict()["double_deck_alignment"]
    assert al["fixes"] == int(round(replay.DD_ALIGNMENT_S * 5))
    # χ²/n of 3·fixes whitened residuals: 1 ± √(2/n) when the noise model fits
    n = 3 * al["fixes"]
    assert abs(al["chi2"] - 1) < 4 * np.sqrt(2 / n), al["chi2"]


def test_closed_deck_levelled_start_begins_at_the_levelling_angle(navego):
    rec = navego.slice(0, 400)
    est = dataclasses.replace(replay.ESTIMATOR_OBJECTS["double_deck"], start="levelled")
    out = est.run(replay.Context(rec, replay.FLIGHT_CONFIG))
    e0 = metrics.inclination_error(out.down[:1], rec.reference_down_imu[:1])[0]
    assert e0 == pytest.approx(_levelling_angle(rec), rel=1e-6)
    assert out.info["start"].startswith("accelerometer-levelled")


def test_levelled_start_needs_a_full_truth(navego):
    bare = dataclasses.replace(navego.slice(0, 400), reference=None)
    est = dataclasses.replace(replay.ESTIMATOR_OBJECTS["double_deck"], start="levelled")
    with pytest.raises(ValueError, match="levelled start needs a reference"):
        est.run(replay.Context(bare, replay.FLIGHT_CONFIG))


def test_pyins_start_modes(navego):
    pytest.importorskip("pyins")
    from workbench.evaluation.peers import pyins as peers_pyins

    rec = navego.slice(0, 500)
    r = peers_pyins.run_pyins(rec, start="reference")
    assert r.initialisation == "reference"
    assert metrics.inclination_error(r.down[:1], rec.reference_down_imu[:1])[0] < 1e-9
    notes = []
    peers_pyins.run_pyins(rec, start="reference", notes=notes)
    assert notes == []                      # NaveGo's error-model fields are all well formed
    with pytest.raises(ValueError, match="start must be"):
        peers_pyins.run_pyins(rec, start="truth")


def test_an_alignment_the_data_contradict_is_rejected(navego):
    """GNSS velocity 10× noisier than its stated σ: the alignment's χ²/n is about 100,
    far above :data:`DD_ALIGNMENT_MAX_CHI2`, so the deck runs unaligned and says why;
    with the stated noise the same 70 s align (χ²/n near 1)."""
    rec = navego.slice(0, 14000)
    est = replay.ESTIMATOR_OBJECTS["double_deck"]
    ok = est.run(replay.Context(rec, replay.FLIGHT_CONFIG))
    assert ok.info["alignment"] is not None and ok.info["alignment"].chi2 < 2.0
    rng = np.random.default_rng(4)
    g = rec.gnss
    noisy = dataclasses.replace(g, velocity_ned=g.velocity_ned + rng.normal(
        0.0, 10 * float(np.max(g.velocity_std)), g.velocity_ned.shape))
    bad = est.run(replay.Context(dataclasses.replace(rec, gnss=noisy), replay.FLIGHT_CONFIG))
    assert bad.info["alignment"] is None
    assert bad.info["alignment_note"].startswith("alignment rejected: chi2/n")


def test_without_a_reference_the_heading_is_searched(navego):
    """NaveGo with its reference removed: the deck starts from the first specific force
    (tilted 22° by the 3.9 m/s² start) and an unknown heading, the alignment searches
    the heading, and the tilt after the first 10 % is below a quarter of the unaligned
    deck's from the same start (measured 0.153° against 1.98°)."""
    bare = dataclasses.replace(navego, reference=None)
    est = replay.ESTIMATOR_OBJECTS["double_deck"]
    o = est.run(replay.Context(bare, replay.FLIGHT_CONFIG))
    o2 = dataclasses.replace(est, alignment_s=None).run(replay.Context(bare,
                                                                         replay.FLIGHT_CONFIG))
    assert o.info["alignment"] is not None and o.info["alignment"].heading_searched
    assert "heading searched" in o.info["start"]
    m = navego.time >= navego.time[0] + 0.1 * (navego.time[-1] - navego.time[0])
    ref = navego.reference_down_imu
    e = metrics.inclination_rms(o.down, ref, m)
    e2 = metrics.inclination_rms(o2.down, ref, m)
    assert e < 0.25 * e2, (np.rad2deg(e), np.rad2deg(e2))


def test_level2_ins_start_from_the_reference(navego):
    """Level 2's INS started from the GNSS fix (the default, what the aircraft has) and,
    as a diagnostic, from the reference's initial state: on the truth attitude the
    steady-state ``kf_full`` carries the fix's 5 m error for ~1/K_x ≈ 100 s, so after
    the first 10 % its position RMS from the fix is more than twice that from the
    reference (measured 1.57 against 0.42 m), and the velocity is the same to 1 %."""
    t_cut = navego.time[0] + 0.1 * (navego.time[-1] - navego.time[0])
    ref = navego.reference_down_imu
    yaw = np.interp(navego.time, navego.reference.time, np.unwrap(navego.reference.yaw))
    _, ba = replay.realised_biases(navego)
    ab = np.tile(ba, (ref.shape[0], 1))
    runs = {s: replay.level2_replay(navego, ref, accel_bias=ab, score_after_s=t_cut,
                                    ins_start=s, yaw=yaw) for s in (None, "reference", "gnss")}
    assert runs[None][1]["ins_start"] == "gnss"
    kr, kg = runs["reference"][0]["kf_full"], runs["gnss"][0]["kf_full"]
    assert kg["rms_horizontal_m"] > 2 * kr["rms_horizontal_m"]
    assert kg["rms_velocity_mps"] == pytest.approx(kr["rms_velocity_mps"], rel=0.01)
    with pytest.raises(ValueError, match="ins_start"):
        replay.level2_replay(navego, ref, ins_start="truth")
