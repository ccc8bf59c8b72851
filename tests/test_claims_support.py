"""Which recordings can support a real-recording claim (workbench.analysis.claims).

A claim on a real recording needs at least a few minutes of settled, airborne flight with
GNSS and no crash: the rule on synthetic time lines (closed forms of the settled time), and
on the shared recordings: the 41 s ArduPilot sample (a hand launch ending in a crash, 3 s
scored) is not judged, NaveGo ``imu1`` (437 s, GNSS throughout) is.
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.analysis.claims import (
    MIN_SETTLED_FLIGHT_S,
    SETTLE_S,
    recording_support,
)


def _line(duration, rate=100.0):
    return np.arange(int(duration * rate)) / rate


def test_settled_time_is_airborne_after_the_settling_with_gnss():
    t = _line(600.0)
    air = (t >= 100.0) & (t < 500.0)
    tg = np.arange(0.0, 600.0, 0.2)
    s = recording_support(t, air, tg, crashed=False)
    assert s.settled_flight_s == pytest.approx(400.0 - SETTLE_S, abs=0.02)
    assert s.judged
    # a GNSS gap removes its span (beyond GNSS_GAP_S either side of the last/next fix)
    kept = tg[(tg < 200.0) | (tg > 300.0)]          # last fix 199.8 s, next 300.2 s
    gap = recording_support(t, air, kept, crashed=False)
    assert gap.settled_flight_s == pytest.approx(400.0 - SETTLE_S - (300.2 - 199.8 - 2 * 1.0),
                                                 abs=0.02)


def test_short_crashed_or_gnss_free_recordings_are_not_judged():
    t = _line(MIN_SETTLED_FLIGHT_S + SETTLE_S + 10.0)
    tg = np.arange(0.0, t[-1], 0.2)
    ok = recording_support(t, np.ones(t.size, bool), tg, crashed=False)
    assert ok.judged
    short = recording_support(t[: t.size // 2], np.ones(t.size // 2, bool), tg, crashed=False)
    assert not short.judged and "under" in short.reason
    crash = recording_support(t, np.ones(t.size, bool), tg, crashed=True)
    assert not crash.judged and "crash" in crash.reason
    assert not recording_support(t, np.ones(t.size, bool), None, crashed=False).judged
    assert not recording_support(t, np.zeros(t.size, bool), tg, crashed=False).judged
    with pytest.raises(ValueError):
        recording_support(t, np.ones(3, bool), tg, crashed=False)


def test_shared_recordings(data_dir):
    from workbench.data import read_recording
    from workbench.shell.report.sections_recordings import _recording_support

    root = data_dir
    ap = _recording_support(read_recording(root / "ardupilot" / "sample.bin"))
    assert not ap.judged and "crash" in ap.reason
    nav = _recording_support(read_recording(root / "navego" / "imu1.mat"))
    assert nav.judged and nav.settled_flight_s > MIN_SETTLED_FLIGHT_S
