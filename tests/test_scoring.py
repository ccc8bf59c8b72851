"""The compiled one-pass tilt scoring against the numpy form of the same errors."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.core.geometry import roll_pitch_from_down, wrap_angle
from workbench.simulation.montecarlo import _tilt_errors
from workbench.simulation.scoring import tilt_scores


def _case(R=3, n=2000, seed=0):
    rng = np.random.default_rng(seed)
    att = np.stack([rng.uniform(-3.1, 3.1, n), rng.uniform(-1.5, 1.5, n), np.zeros(n)], -1)
    down = rng.standard_normal((R, n, 3))
    down /= np.linalg.norm(down, axis=-1, keepdims=True)
    return down, att


def test_scores_equal_the_full_errors_where_masked_and_the_flight_sums():
    down, att = _case()
    n = att.shape[0]
    mask = np.zeros(n, bool)
    mask[700:1500] = True
    flight = np.arange(n) >= 300
    er, ep, s = tilt_scores(down, att, mask, flight)
    fr, fp = _tilt_errors(down, att)
    np.testing.assert_array_equal(er, fr[:, mask])       # same operations: bit-identical
    np.testing.assert_array_equal(ep, fp[:, mask])
    roll, pitch = roll_pitch_from_down(down)
    np.testing.assert_allclose(er, wrap_angle(roll - att[:, 0])[:, mask], atol=1e-12)
    np.testing.assert_allclose(ep, wrap_angle(pitch - att[:, 1])[:, mask], atol=1e-12)
    assert s[0] == pytest.approx(np.sum(fr[:, flight] ** 2), rel=1e-12)
    assert s[1] == pytest.approx(np.sum(fp[:, flight] ** 2), rel=1e-12)
    assert s[2] == 3 * flight.sum()
    # chunk-invariant: runs scored one by one give the same sums
    parts = [tilt_scores(down[r:r + 1], att, mask, flight)[2] for r in range(3)]
    acc = np.zeros(3)
    for p in parts:
        acc += p
    np.testing.assert_array_equal(acc, s)
    assert tilt_scores(down, att, mask)[2] is None
    with pytest.raises(ValueError, match="mask"):
        tilt_scores(down, att, mask[:10])
