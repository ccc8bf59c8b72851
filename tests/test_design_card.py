"""The design card of `compare`: shares of the variance, discrete filters at the sensor's rate."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import scipy.signal

from workbench.analysis.compare import compare_estimators
from workbench.evaluation.design_card import DesignCard, design_card
from workbench.models import filters
from workbench.scenario import load_scenario
from workbench.shell.documents import card_rows, design_card_document


@pytest.fixture(scope="module")
def result():
    sc = load_scenario(None)
    return compare_estimators(sc, tune=False), sc


@pytest.fixture(scope="module")
def card(result):
    cmp_, sc = result
    return design_card_document(design_card(cmp_, sc)), sc


def test_shares_add_to_one_and_rms_is_compare_s(card, result):
    c, sc = card
    cmp_ = result[0]
    for name, e in c["level1"].items():
        assert sum(e["share"].values()) == pytest.approx(1.0, rel=1e-12)
        assert e["rms_angle_deg"] == pytest.approx(math.degrees(cmp_.level1[name].rms), rel=1e-15)
        assert e["T"] == sc["level1"]["T"]
    assert sum(c["level2"]["share_x"].values()) == pytest.approx(1.0, rel=1e-12)


def test_sos_is_the_tustin_image_of_F_at_the_imu_rate(card):
    c, sc = card
    fs = sc["imu"]["rate_hz"]
    for name, e in c["level1"].items():
        sos = np.array(e["sos"])
        f = np.array([0.01, 0.1, 1.0])
        _, hd = scipy.signal.sosfreqz(sos, worN=f, fs=fs)
        # Tustin: F_d(e^{jωΔt}) = F(j ω_a) with ω_a = (2/Δt) tan(ωΔt/2)
        wa = 2 * fs * np.tan(np.pi * f / fs)
        num, den = filters.coefficients(name, e["T"])
        _, h = scipy.signal.freqs(num, den, worN=wa)
        assert np.allclose(hd, h, rtol=1e-6, atol=1e-9)
        assert abs(np.prod([np.sum(r[:3]) / np.sum(r[3:]) for r in sos]) - 1) < 1e-9
    head, rows = card_rows(c)
    assert len(rows) == len(c["level1"]) and len(head) == len(rows[0])


def test_card_is_si_frozen_with_a_table(result):
    cmp_, sc = result
    card = design_card(cmp_, sc)
    assert isinstance(card, DesignCard)
    with pytest.raises(AttributeError):
        card.level1 = {}
    d = card.to_dict()
    t = card.table()
    assert isinstance(t, pd.DataFrame) and list(t.index) == list(card.level1)
    for name, c in card.level1.items():
        assert c.rms_angle == cmp_.level1[name].rms                 # rad, the compare row's
        assert d["level1"][name]["rms_angle_rad"] == c.rms_angle
        assert t.loc[name, "rms_angle_rad"] == c.rms_angle
        assert t.loc[name, "T"] == c.T
        for k, v in c.share.items():
            assert t.loc[name, f"share_{k}"] == v
    assert card.level2.rms_x == cmp_.level2["mc"].rms_x
    json.dumps(d)                                                   # plain values


def test_cli_design_card_json_from_compare_result():
    """``compare --json``'s ``design_card`` is the card of the CompareResult, computed here
    independently: degrees only for the level-1 RMS, shares ``c²/Σc²`` of the SI parts."""
    from workbench.models.discretize import compensation_sos

    r = subprocess.run([sys.executable, "-m", "workbench.shell.cli", "compare", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    card = json.loads(r.stdout)["design_card"]
    sc = load_scenario(None)
    cmp_ = compare_estimators(sc, tune=False)
    fs = float(sc["imu"]["rate_hz"])
    want = {n: row for n, row in cmp_.level1.items()
            if n in filters.names() and filters.get(n).parametric and row.T is not None}
    assert set(card["level1"]) == set(want)
    for name, row in want.items():
        e = card["level1"][name]
        assert e["rms_angle_deg"] == pytest.approx(np.rad2deg(row.rms), rel=1e-15)
        assert e["T"] == row.T and e["tuned"] == row.tuned and e["rate_hz"] == fs
        tot = sum(v * v for v in row.error.contrib.values())
        assert e["share"] == pytest.approx({k: v * v / tot for k, v in row.error.contrib.items()},
                                           rel=1e-14)
        assert np.allclose(e["sos"], compensation_sos(name, row.T, 1 / fs), rtol=1e-14, atol=0)
    mc = cmp_.level2["mc"]
    l2 = card["level2"]
    assert (l2["rms_x_m"], l2["rms_v_mps"]) == (mc.rms_x, mc.rms_v)
    assert (l2["T"], l2["T2"], l2["T1"]) == (mc.entry["T"], mc.entry["T2"], mc.entry["T1"])
    assert l2["rate_hz"] == float(sc["gnss"]["rate_hz"])
    tot = sum(c["x_m"] ** 2 for c in mc.entry["contrib"].values())
    assert l2["share_x"] == pytest.approx({k: c["x_m"] ** 2 / tot
                                           for k, c in mc.entry["contrib"].items()}, rel=1e-14)
