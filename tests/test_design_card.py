"""The design card of `compare`: shares of the variance, discrete filters at the sensor's rate."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from workbench.analysis.compare import compare_estimators
from workbench.shell.documents import compare_document
from workbench.evaluation.design_card import card_rows, design_card
from workbench.models import filters
from workbench.scenario import load_scenario


@pytest.fixture(scope="module")
def card():
    sc = load_scenario(None)
    return design_card(compare_document(compare_estimators(sc, tune=False)), sc), sc


def test_shares_add_to_one_and_rms_is_compare_s(card):
    c, sc = card
    cmp_ = compare_document(compare_estimators(sc))["level1"]["estimators"]
    for name, e in c["level1"].items():
        assert sum(e["share"].values()) == pytest.approx(1.0, rel=1e-12)
        assert e["rms_angle_deg"] == cmp_[name]["rms_angle_deg"]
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
