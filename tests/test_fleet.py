"""``workbench fleet``: one entry per file, each good one equal to ``replay`` (and ``spectrum``,
``identify``) on that file, broken ones with replay's message; the same numbers on a Dask
LocalCluster; the cache used and equal to a fresh run; an interrupt writes nothing."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from workbench.tools import fleet
from workbench.shell.cli import main

#: Small recordings of three kinds (a few seconds of replay each).
GOOD = {"27_disturbed_phone_vibration_B.hdf5": "broad/27_disturbed_phone_vibration_B.hdf5",
        "sample.ulg": "px4/sample.ulg", "sample.bin": "ardupilot/sample.bin"}


@pytest.fixture(scope="module")
def folder(tmp_path_factory, data_dir) -> Path:
    """Symlinks to shared logs, a truncated ULog, a text file, a lone NaveGo companion
    and a hidden file (not listed)."""
    d = tmp_path_factory.mktemp("fleet_logs")
    for name, rel in GOOD.items():
        (d / name).symlink_to(data_dir / rel)
    (d / "broken.ulg").write_bytes((data_dir / "px4/sample.ulg").read_bytes()[:300_000])
    (d / "notes.txt").write_text("pilot's notes, not a recording\n")
    (d / "sub").mkdir()
    (d / "sub" / "gnss.mat").symlink_to(data_dir / "navego/gnss.mat")
    (d / ".hidden.ulg").write_bytes(b"ULog")
    return d


@pytest.fixture(scope="module")
def fresh(folder) -> fleet.FleetResult:
    """The first run, in this process, into the session's (empty) user cache folder."""
    res = fleet.run_fleet([folder], workers=1)
    assert res.cached == 0 and res.computed == 4      # 3 logs + the truncated one
    return res


def _by_name(res) -> dict:
    return {Path(e["path"]).name: e for e in res.files}


def _cli_json(capsys, argv) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_one_entry_per_file(folder, fresh):
    listed = sorted(str(p) for p in folder.rglob("*")
                    if p.is_file() and not p.name.startswith("."))
    assert [e["path"] for e in fresh.files] == listed
    st = {n: e["status"] for n, e in _by_name(fresh).items()}
    assert st == {**dict.fromkeys(GOOD, "ok"), "broken.ulg": "error", "notes.txt": "skipped",
                  "gnss.mat": "skipped"}
    e = _by_name(fresh)
    assert "companion" in e["gnss.mat"]["reason"]
    assert "cannot tell the recording kind" in e["notes.txt"]["reason"]
    s = fresh.summary()
    assert (s["files"], s["ok"], s["errors"], s["skipped"]) == (6, 3, 1, 2)
    assert all(set(x) >= set(fleet.ENTRY_KEYS) for x in fresh.files)


def test_broken_file_has_the_message_replay_prints(folder, fresh, capsys):
    e = _by_name(fresh)["broken.ulg"]
    assert main(["replay", e["path"], "--json"]) == e["exit_code"] == 2
    err = capsys.readouterr().err
    assert err == f"workbench replay: error: {e['error']}\n"
    assert e["kind"] == "ulog" and e["rms_inclination_deg"] is None and e["flags"] == []


@pytest.mark.parametrize("name", sorted(GOOD))
def test_good_entry_equals_replay_spectrum_and_identify(folder, fresh, capsys, name):
    e = _by_name(fresh)[name]
    path = str(folder / name)
    r = _cli_json(capsys, ["replay", path, "--json"])
    assert (e["kind"], e["duration_s"], e["rate_hz"], e["reference"], e["default_estimator"]) \
        == (r["kind"], r["duration_s"], r["rate_hz"], r["reference"], r["default_estimator"])
    assert e["rms_inclination_deg"] == r["estimators"][r["default_estimator"]][
        "rms_inclination_deg"]
    peers = {k: v["rms_inclination_deg"] for k, v in r["peers"].items()}
    assert e["best_peer_rms_inclination_deg"] == min(peers.values()) == peers[e["best_peer"]]
    assert e["gnss_delay_s"] == (r.get("streams") or {}).get("gnss_delay_s")
    assert e["issues"] == r["issues"]
    v = _cli_json(capsys, ["spectrum", path, "--no-replay", "--json"])["vibration"]
    assert e["vibration_accel_rms_mps2"] == v["accel_rms_mps2"]
    assert e["vibration_accel_peak_mps2"] == v["accel_peak_mps2"]
    assert e["clipped_samples"] == v["clipping"]["accel_samples"] + \
        v["clipping"]["gyro_samples"]
    # the part above 10 Hz of spectrum's two-sided PSD: at most the whole disturbance across
    # gravity, whose variance is the PSD's integral (Welch: within a few per cent)
    from workbench.api import read_recording, spectrum
    from workbench.evaluation.spectrum import G0

    sp = spectrum(read_recording(path), estimators=(), replay_errors=False)
    whole = G0 * np.sqrt(2 * np.trapezoid(sp.tilt_psd, sp.f_hz))
    m = sp.f_hz >= 10.0
    assert e["vibration_hf_rms_mps2"] == pytest.approx(
        G0 * np.sqrt(2 * np.trapezoid(sp.tilt_psd[m], sp.f_hz[m])), rel=1e-12)
    assert 0 < e["vibration_hf_rms_mps2"] < whole <= e["vibration_accel_rms_mps2"] * 1.05
    i = _cli_json(capsys, ["identify", path, "--json"])
    g = [x for x in i["gyro"]["noise_density_dps_rthz"] if x is not None]
    assert e["rest_s"] == pytest.approx(i["segment_s"][1] - i["segment_s"][0], rel=1e-12)
    assert e["gyro_noise_density_dps_rthz"] == pytest.approx(np.mean(g), rel=1e-12)


def test_flags_of_the_logs(fresh):
    e = _by_name(fresh)
    # the phone-vibration trial and the crashed ArduPilot flight shake above 10 Hz (the
    # hand-held rotations and translations of BROAD move below it); the crash clips, while
    # its default estimator (the closed double deck: the log has GNSS velocity) is ahead of
    # the best peer; PX4 is clean
    assert [f.split(":")[0] for f in e["27_disturbed_phone_vibration_B.hdf5"]["flags"]] \
        == ["vibration"]
    assert [f.split(":")[0] for f in e["sample.bin"]["flags"]] == ["vibration", "clipping"]
    assert e["sample.ulg"]["flags"] == []
    assert [p for p, _ in fresh.flagged()] == [e["27_disturbed_phone_vibration_B.hdf5"]["path"],
                                                e["sample.bin"]["path"]]


def test_flag_rules():
    lim = fleet.FlagLimits(vibration_hf_rms_mps2=2.0, gnss_delay_s=0.1, worse_ratio=2.0,
                           worse_min_deg=0.5)
    base = {"status": "ok", "notes": [], "default_estimator": "a", "best_peer": "b"}
    assert fleet.flags({**base, "rms_inclination_deg": 1.2,
                        "best_peer_rms_inclination_deg": 1.0}, lim) == []
    # twice as bad but by less than 0.5 deg: not flagged; by more: flagged
    assert fleet.flags({**base, "rms_inclination_deg": 0.6,
                        "best_peer_rms_inclination_deg": 0.2}, lim) == []
    assert len(fleet.flags({**base, "rms_inclination_deg": 2.1,
                            "best_peer_rms_inclination_deg": 1.0}, lim)) == 1
    f = fleet.flags({**base, "vibration_hf_rms_mps2": 2.01, "clipped_samples": 2,
                     "clipped_accel_samples": 2, "clipped_gyro_samples": 0,
                     "gnss_delay_s": -0.15}, lim)
    assert [x.split(":")[0] for x in f] == ["vibration", "clipping", "GNSS delay"]
    assert fleet.flags({**base, "vibration_hf_rms_mps2": 1.99, "vibration_accel_rms_mps2": 9.0,
                        "gnss_delay_s": 0.1}, lim) == []
    assert fleet.flags({"status": "error"}, lim) == []


def test_dask_local_cluster_gives_the_same_entries(folder, fresh):
    import os

    distributed = pytest.importorskip("dask.distributed")
    saved = dict(os.environ)      # dask's nannies set thread limits in this process's env
    try:
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      protocol="tcp", host="127.0.0.1",
                                      dashboard_address=None) as cluster:
            res = fleet.run_fleet([folder], scheduler=cluster.scheduler_address, cache=False)
    finally:
        os.environ.clear()
        os.environ.update(saved)
    assert res.computed == 4 and res.workers == 0
    assert res.files == fresh.files


def test_two_local_processes_give_the_same_entries(folder, fresh):
    # this process and one spawned worker share the files
    res = fleet.run_fleet([folder], workers=2, cache=False)
    assert res.computed == 4 and res.workers == 2
    assert res.files == fresh.files


def test_cache_is_used_and_equals_a_fresh_run(folder, fresh, monkeypatch, tmp_path):
    def never(task):
        raise AssertionError(f"{task['path']} recomputed despite the cache")

    monkeypatch.setattr(fleet, "fleet_file", never)
    again = fleet.run_fleet([folder], workers=1)
    assert (again.cached, again.computed) == (4, 0)
    assert again.files == fresh.files
    monkeypatch.undo()
    # one more log in the folder: one file computed, the rest from the cache
    extra = tmp_path / "more"
    extra.mkdir()
    (extra / "another.ulg").symlink_to(folder / "sample.ulg")
    both = fleet.run_fleet([folder, extra], workers=1)
    assert (both.cached, both.computed) == (4, 1)
    new = _by_name(both)["another.ulg"]
    old = _by_name(fresh)["sample.ulg"]
    assert {k: v for k, v in new.items() if k not in ("path", "name")} == \
        {k: v for k, v in old.items() if k not in ("path", "name")}
    # the key follows the content, the path and the settings
    s = fleet.FleetSettings.default()
    k = fleet.FleetCache.key(folder / "sample.ulg", s)
    assert k == fleet.FleetCache.key(folder / "sample.ulg", s)
    assert k != fleet.FleetCache.key(extra / "another.ulg", s)
    assert k != fleet.FleetCache.key(folder / "sample.ulg", fleet.FleetSettings(peers=("vqf",)))
    assert k != fleet.FleetCache.key(folder / "sample.bin", s)


def test_cli_writes_csv_html_json(folder, fresh, tmp_path, capsys):
    out = tmp_path / "out"
    doc = _cli_json(capsys, ["fleet", str(folder), "--workers", "1", "--out", str(out),
                             "--json"])
    assert doc["files"] == fresh.to_dict()["files"]
    assert doc["summary"]["cached"] == 4
    assert sorted(p.name for p in out.iterdir()) == ["fleet.csv", "fleet.html", "fleet.json"]
    rows = list(csv.DictReader(io.StringIO((out / "fleet.csv").read_text())))
    assert [r["path"] for r in rows] == [e["path"] for e in fresh.files]
    for r, e in zip(rows, fresh.files, strict=True):
        for k in ("rms_inclination_deg", "vibration_accel_rms_mps2"):
            assert (float(r[k]) if r[k] else None) == e[k]
        assert r["status"] == e["status"]
    page = (out / "fleet.html").read_text()
    table = page.split('id="fleet"')[1].split("</table>")[0]
    assert table.count("<tr") == 1 + len(fresh.files)      # the header and one row a file
    assert page.count("<svg") == 1 and "<script>" in page      # figure and sorting inline
    assert "<link" not in page and " src=" not in page and "url(http" not in page
    assert json.loads((out / "fleet.json").read_text())["files"] == doc["files"]


def test_cli_bad_path_is_one_line_exit_2(tmp_path, capsys):
    assert main(["fleet", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such file or folder" in err
    assert not (tmp_path / "o").exists()


def test_interrupt_leaves_no_partial_output(folder, tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "fleet.csv").write_text("previous\n")
    cache = tmp_path / "cache"
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    calls = []

    def interrupted_on_the_second(task):
        calls.append(task["path"])
        if len(calls) == 2:
            raise KeyboardInterrupt
        e = fleet._blank(task["path"], task["kind"], "error")
        e.update(error="stand-in", exit_code=2)
        return {"entry": e, "timing": {}}

    monkeypatch.setattr(fleet, "fleet_file", interrupted_on_the_second)
    assert main(["fleet", str(folder), "--workers", "1", "--out", str(out)]) == 130
    assert len(calls) == 2
    assert "interrupted" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["fleet.csv"]
    assert (out / "fleet.csv").read_text() == "previous\n"
    # the cache holds the one finished entry, whole, and no temporary file
    entries = list(cache.rglob("*.json"))
    assert len(entries) == 1 and not list(cache.rglob(".tmp-*"))
    assert json.loads(entries[0].read_text())["path"] == calls[0]


def test_api_table_and_plot(folder, fresh):
    import workbench.api as wb

    res = wb.fleet(folder, workers=1)
    assert res.cached == 4 and res.files == fresh.files
    t = res.table()
    assert list(t.columns) == list(fleet.ENTRY_KEYS) and len(t) == len(fresh.files)
    ok = t[t.status == "ok"]
    assert ok.rms_inclination_deg.tolist() == [e["rms_inclination_deg"] for e in fresh.files
                                               if e["status"] == "ok"]
    fig = res.plot()
    counts = [sum(p.get_height() for p in ax.patches) for ax in fig.axes]
    assert counts == [3, 3, 3]          # every ok log has a rest, a score and peers
