"""The default estimator follows the log, and on every kind of vehicle it holds its own
against the best causal peer (settled tilt: after the first 10 %, as the flight verdict)."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.data import read_recording
from workbench.data.multicopter import simulate_multicopter
from workbench.evaluation import replay

#: Peers that use future samples (offline smoothers) are not what a real-time default is
#: held against; they are shown in every replay, but not compared here.
OFFLINE_PEERS = ("vqf_offline",)
#: The default's settled tilt may be at most this multiple of the best causal peer's.
MARGIN = 1.1


def _recordings(data_dir):
    return sorted(replay.recordings_in(data_dir))


def _ratio(res) -> tuple[float, str, float]:
    peers = ["peer:" + p for p in res.peers if p not in OFFLINE_PEERS]
    s = res.settled_scores([res.default_estimator, *peers])
    best = min(peers, key=lambda n: s[n]["tilt_rms_rad"])
    return s[res.default_estimator]["tilt_rms_rad"] / s[best]["tilt_rms_rad"], best, \
        s[best]["tilt_rms_rad"]


@pytest.mark.slow
def test_default_holds_against_the_best_causal_peer_on_every_shared_recording(data_dir):
    """Fixed wing (NaveGo, ArduPilot), multicopter without GNSS (PX4), hand-held (BROAD):
    measured ratios 0.15 (NaveGo, against python-ins from the aircraft's data) to 1.04
    (BROAD 27, against VQF on the compensated gyro)."""
    seen = {}
    for path in _recordings(data_dir):
        rec = read_recording(path)
        nav = ("pyins",) if rec.kind == "navego" else ()
        res = replay.replay(rec, peers=replay.FAST_PEERS + nav, budget=False, outages_s=())
        expected = "double_deck" if rec.gnss is not None and not replay.gnss_problems(rec) \
            else replay.DEFAULT_ESTIMATOR
        assert res.default_estimator == expected, (path.name, res.default_reason)
        r, best, _ = _ratio(res)
        seen[path.name] = (r, best)
        assert r <= MARGIN, (path.name, res.default_estimator, best, r)
    assert len(seen) >= 9


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_default_holds_on_the_simulated_multicopter(seed):
    """Hover, slow translations, vibration and a u-blox-class receiver (``simulate_multicopter``):
    the closed double deck is the default and beats VQF and the other causal peers (measured
    0.49-0.67° settled against VQF's 0.74-1.25° in hover).  Three seeds, each asserted: a
    per-seed margin, not an average, so no run-count tolerance is needed."""
    rec = simulate_multicopter(seed, 240.0)
    res = replay.replay(rec, peers=("vqf", "basicvqf", "complementary", "imufusion"),
                        budget=False, outages_s=())
    assert res.default_estimator == "double_deck"
    r, best, b = _ratio(res)
    assert r <= MARGIN, (seed, best, r, np.rad2deg(b))
