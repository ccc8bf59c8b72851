"""The report's replay cache: a cached result is the fresh result, byte for byte.

A 12 s CSV cut from the PX4 flight (with its EKF2 down vector as reference) is
replayed as the report replays a recording (every estimator and peer).  The
comparison is canonical: the JSON document of the result plus the raw bytes of
every array (pickle bytes themselves are not canonical: unpickling interns
strings, which changes the memo on a second pickling).
"""

from __future__ import annotations

import csv
import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.data import read_recording
from workbench.data.csvlog import REQUIRED_COLUMNS
from workbench.shell.jsonout import dumps
from workbench.shell.report import cache
from workbench.shell.report import sections_recordings as sr

ROOT = Path(__file__).resolve().parents[1]


def digest(result) -> str:
    """SHA-256 of the result's JSON document and of every array it holds."""
    h = hashlib.sha256(dumps(result.to_dict()).encode())
    for k in sorted(result.down):
        h.update(k.encode() + np.ascontiguousarray(result.down[k]).tobytes())
    rec = result.recording
    for a in (rec.time, rec.gyro, rec.accel, rec.reference_down_imu, result.turning):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def short_log(data_dir, tmp_path_factory) -> Path:
    rec = read_recording(data_dir / "px4" / "sample.ulg").slice(2000, 5000)
    p = tmp_path_factory.mktemp("cache") / "px4_cut.csv"
    with open(p, "w", newline="") as f:
        f.write("# sensor_frame: FRD\n")
        w = csv.writer(f, lineterminator="\n")
        w.writerow([*REQUIRED_COLUMNS, "ref_down_x", "ref_down_y", "ref_down_z"])
        for r in np.column_stack([rec.time, rec.gyro, rec.accel, rec.reference_down_imu]):
            w.writerow([repr(float(v)) if np.isfinite(v) else "" for v in r])
    return p


@pytest.fixture()
def cache_home(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    return tmp_path / "xdg" / "workbench" / "replay"


def test_cache_folder_follows_xdg_cache_home(cache_home):
    assert cache.cache_dir() == cache_home


def test_cached_result_is_byte_identical_to_a_fresh_one(short_log, cache_home, monkeypatch):
    fresh = sr.run_job((str(short_log), False))
    assert not cache_home.exists()                      # --no-cache writes nothing
    stored = sr.run_job((str(short_log), True))        # miss: computed and stored
    assert len(list(cache_home.glob("*.pickle"))) == 1

    def no_replay(*a, **k):
        raise AssertionError("a cache hit must not replay")

    monkeypatch.setattr(sr.lib, "replay", no_replay)
    hit = sr.run_job((str(short_log), True))
    assert digest(fresh) == digest(stored) == digest(hit)
    assert dumps(hit.to_dict()) == dumps(fresh.to_dict())


def test_key_changes_with_the_file_and_the_configuration(short_log, tmp_path):
    cfg = {"estimators": ["a"], "peers": []}
    k = cache.replay_key(short_log, cfg)
    assert k == cache.replay_key(short_log, dict(cfg))
    assert k != cache.replay_key(short_log, {**cfg, "peers": ["vqf"]})
    other = tmp_path / short_log.name
    data = bytearray(short_log.read_bytes())
    data[-3] = ord("9") if data[-3] != ord("9") else ord("8")     # one digit of one sample
    other.write_bytes(bytes(data))
    assert cache.replay_key(other, cfg) != k


def test_an_unreadable_entry_is_recomputed(tmp_path):
    (tmp_path / "k.pickle").write_bytes(b"not a pickle")
    assert cache.cached("k", lambda: {"x": 1}, tmp_path) == {"x": 1}
    assert cache.cached("k", lambda: {"x": 2}, tmp_path) == {"x": 1}   # now stored


_CHILD = """
import sys
sys.path.insert(0, {tests!r})
from test_report_cache import digest
from workbench.shell.report.sections_recordings import run_job
print(digest(run_job(({path!r}, {use_cache}))))
"""


def test_reproducible_across_processes_with_cache_on_and_off(short_log, tmp_path):
    """Three fresh interpreters (different hash seeds): cache off, cache cold, cache warm."""
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "xdg"),
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = []
    for seed, use_cache in (("1", False), ("2", True), ("3", True)):
        code = _CHILD.format(tests=str(Path(__file__).parent), path=str(short_log),
                             use_cache=use_cache)
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           env={**env, "PYTHONHASHSEED": seed}, timeout=300, cwd=str(ROOT))
        assert p.returncode == 0, p.stderr[-2000:]
        out.append(p.stdout.strip().splitlines()[-1])
    assert out[0] == out[1] == out[2]
    assert len(list((tmp_path / "xdg" / "workbench" / "replay").glob("*.pickle"))) == 1


def test_cached_section_equals_a_fresh_one(cache_home, monkeypatch):
    """A report section from the cache is equal, element by element, to a fresh one,
    and a cache hit does not compute it."""
    from workbench.shell.report import build

    ref = "workbench.shell.report.sections_analysis:section_riccati"
    fresh = build._run_builder(ref, build.ReportOptions(runs=2, cache=False), print)
    assert not cache_home.exists()
    stored = build._run_builder(ref, build.ReportOptions(runs=2), print)
    monkeypatch.setattr(build, "_resolve", lambda r: pytest.fail("a hit must not compute"))
    hit = build._run_builder(ref, build.ReportOptions(runs=2), print)
    assert repr(fresh) == repr(stored) == repr(hit) and fresh == hit
    other = cache.section_key(ref, {"runs": 3})
    assert other != cache.section_key(ref, {"runs": 2})
