"""Many flights at once: every recording under some folders replayed and summarised.

:func:`discover` lists every file under the paths and tells a recording from
anything else the way ``replay --kind auto`` does (:func:`workbench.data.detect_kind`:
the suffix, else the magic bytes); a file no reader knows is listed with
``status = "skipped"`` and the reason, never an error.  NaveGo ``gnss.mat`` /
``ref.mat`` are companions the IMU file's reader opens, not recordings.

:func:`fleet_file` is the pure function run on each recording (in this process,
in spawned local processes or on a Dask cluster: the same numbers wherever it
runs).  It reads the file, runs :func:`workbench.evaluation.replay.replay` with the replay
command's defaults and takes the default estimator's inclination RMS, the peers'
and the GNSS delay (``streams.gnss_delay_s``, when the replay reports it) from
:meth:`ReplayResult.to_dict` — the very document ``replay --json`` prints —,
the vibration and clipping from :func:`workbench.evaluation.spectrum.spectrum` (the
``spectrum`` command's ``vibration`` section) and the noise densities from
:func:`workbench.evaluation.identify.identify` on the longest rest, when the log has one.
A file the replay refuses becomes an entry with ``status = "error"`` and the
message ``replay`` prints for it (after ``workbench replay: ``).

Entries are cached per file (:class:`FleetCache`): the key hashes the file's
bytes (and a NaveGo file's companions), its path, the settings, the library's
source and the versions of the libraries that compute it, as the report's replay
cache does; a folder of a thousand logs with ten new ones recomputes ten.

Units: the entry keys carry them (``_deg``, ``_s``, ``_hz``, ``_mps2``,
``_dps_rthz`` °/s/√Hz, ``_ug_rthz`` µg/√Hz, two-sided PSD convention ``S = N²``
for a density ``N``).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from workbench.core.processes import caused_by_interrupt
from workbench.tools.content_key import code_fingerprint, recording_hashes, versions

__all__ = ["FleetSettings", "FlagLimits", "FleetCache", "FleetResult", "discover",
           "fleet_file", "run_fleet", "flags", "ENTRY_KEYS", "CSV_COLUMNS"]

#: Bumped when an entry's content changes (part of the cache key).
ENTRY_FORMAT = 2
#: Keys of every entry, in the order of the CSV (and the JSON).
ENTRY_KEYS = ("path", "kind", "status", "error", "exit_code", "reason", "name", "duration_s",
              "rate_hz", "reference", "scored", "default_estimator", "rms_inclination_deg",
              "best_peer", "best_peer_rms_inclination_deg", "default_level2_estimator",
              "level2_rms_horizontal_m", "vibration_accel_rms_mps2",
              "vibration_accel_peak_mps2", "vibration_hf_rms_mps2", "clipped_samples",
              "clipped_accel_samples", "clipped_gyro_samples", "gnss_delay_s", "rest_s",
              "gyro_noise_density_dps_rthz", "accel_noise_density_ug_rthz", "noise_note",
              "issues", "notes", "flags")
#: Columns of ``fleet.csv`` (lists joined by "; ").
CSV_COLUMNS = ENTRY_KEYS


@dataclass(frozen=True)
class FleetSettings:
    """What each file is run with (part of the cache key).

    Attributes
    ----------
    peers : tuple of str
        Peer libraries of the replay (default: the replay command's, ``FAST_PEERS``).
    level2 : bool
        Run level 2 where the log has GNSS (the replay command's default: yes).
    noise : bool
        Identify the noise on the longest rest (:func:`workbench.evaluation.identify.identify`).
    vibration_band_hz : float
        Lower edge (Hz) of the band whose accelerometer disturbance counts as vibration
        (``vibration_hf_rms_mps2``): above it lie engine, propeller and structure
        vibration, below it the vehicle's own manoeuvres.
    """

    peers: tuple = ()
    level2: bool = True
    noise: bool = True
    vibration_band_hz: float = 10.0

    @classmethod
    def default(cls) -> "FleetSettings":
        from workbench.evaluation.replay import FAST_PEERS

        return cls(peers=tuple(FAST_PEERS))

    def to_dict(self) -> dict:
        return {"peers": list(self.peers), "level2": self.level2, "noise": self.noise,
                "vibration_band_hz": self.vibration_band_hz}


@dataclass(frozen=True)
class FlagLimits:
    """When a flight needs a look (the flags do not enter the cache).

    Attributes
    ----------
    vibration_hf_rms_mps2 : float
        RMS (m/s²) of the accelerometer disturbance across gravity above
        :attr:`FleetSettings.vibration_band_hz` (``vibration_hf_rms_mps2``) above which a
        flight is flagged for vibration.  (The whole disturbance, spectrum's
        ``accel_rms_mps2``, mixes vibration with manoeuvres: BROAD's hand-held fast
        translation reaches 10.7 m/s², its phone-vibration trial 3.4 m/s², of which 2.84
        above 10 Hz against 0.7 for the translation.)
    gnss_delay_s : float
        ``|gnss_delay_s|`` above which the GNSS delay is flagged (s).
    worse_ratio : float
        Default estimator's RMS over the best peer's above which it is flagged ...
    worse_min_deg : float
        ... when it is also this much worse (deg).
    """

    vibration_hf_rms_mps2: float = 2.0
    gnss_delay_s: float = 0.1
    worse_ratio: float = 2.0
    worse_min_deg: float = 0.5


# ---------------------------------------------------------------------------- discovery
def _kind_or_reason(path: Path) -> tuple[str | None, str | None]:
    """(kind, None) for a recording as ``replay --kind auto`` sees it, else (None, why)."""
    from workbench.data import detect_kind

    low = path.suffix.lower()
    if low == ".mat" and path.stem.lower() in ("gnss", "ref"):
        return None, (f"NaveGo companion: read with the IMU .mat file beside it "
                      f"({path.name} is not a recording by itself)")
    try:
        if path.stat().st_size == 0:
            return None, "empty file"
        kind = detect_kind(path)
    except (ValueError, OSError) as e:
        return None, str(e)
    if kind == "csv" and low == ".csv":
        with open(path, "rb") as f:
            head = f.read(4096)
        if b"time_s" not in head:
            return None, "a CSV without the recording schema's time_s column"
    return kind, None


def discover(paths: Iterable[str | Path]) -> list[tuple[Path, str | None, str | None]]:
    """Every file under ``paths`` (files or folders, recursively; hidden names skipped),
    sorted, each as ``(path, kind or None, reason it is not a recording or None)``.

    Raises
    ------
    ValueError
        A path that does not exist; no path at all.
    """
    found: dict[str, Path] = {}
    paths = list(paths)
    if not paths:
        raise ValueError("no PATH given: name files or folders of recordings")
    for p in paths:
        p = Path(p)
        if p.is_file():
            found.setdefault(str(p), p)
        elif p.is_dir():
            for root, dirs, files in os.walk(p, followlinks=True):
                dirs[:] = sorted(d for d in dirs if not d.startswith("."))
                for n in files:
                    if not n.startswith("."):
                        q = Path(root) / n
                        if q.is_file():
                            found.setdefault(str(q), q)
        else:
            raise ValueError(f"{p}: no such file or folder")
    return [(q, *_kind_or_reason(q)) for _, q in sorted(found.items())]


# ---------------------------------------------------------------------------- one file
def _plain(x):
    """JSON-ready plain Python values (numpy scalars, tuples; non-finite -> None)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_plain(v) for v in (x.tolist() if isinstance(x, np.ndarray) else x)]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    return x


def _blank(path: str, kind: str | None, status: str) -> dict:
    e = dict.fromkeys(ENTRY_KEYS)
    e.update(path=path, kind=kind or "unknown", status=status, issues=[], notes=[], flags=[])
    return e


def entry_from_document(path: str, doc: dict) -> dict:
    """The fleet entry of one file from its ``replay --json`` document (its keys as given)."""
    e = _blank(path, doc.get("kind"), "ok")
    name = doc.get("default_estimator")
    est = (doc.get("estimators") or {}).get(name) or {}
    peers = {k: v.get("rms_inclination_deg") for k, v in (doc.get("peers") or {}).items()
             if isinstance(v, dict) and v.get("rms_inclination_deg") is not None}
    best = min(peers, key=peers.get) if peers else None
    l2name = doc.get("default_level2_estimator")
    l2 = (doc.get("level2") or {}).get(l2name) or {}
    e.update(name=doc.get("name"), duration_s=doc.get("duration_s"), rate_hz=doc.get("rate_hz"),
             reference=doc.get("reference"),
             scored=doc.get("scored", doc.get("reference") is not None),
             default_estimator=name, rms_inclination_deg=est.get("rms_inclination_deg"),
             best_peer=best, best_peer_rms_inclination_deg=None if best is None else peers[best],
             default_level2_estimator=l2name, level2_rms_horizontal_m=l2.get("rms_horizontal_m"),
             gnss_delay_s=(doc.get("streams") or {}).get("gnss_delay_s"),
             issues=list(doc.get("issues") or []), notes=list(doc.get("notes") or []))
    return e


def _vibration(rec, e: dict, band_hz: float) -> None:
    """Spectrum's vibration section, and the RMS of the across-gravity disturbance above
    ``band_hz``: ``g·√(2∫_{band}^{f_s/2} S_δ df)`` (m/s²) from spectrum's two-sided Welch
    PSD ``S_δ`` of the AV tilt disturbance (rad²/Hz)."""
    from workbench.evaluation.spectrum import G0, spectrum

    try:
        sp = spectrum(rec, estimators=(), replay_errors=False)
    except ValueError as exc:
        e["notes"].append(f"vibration not computed: {exc}")
        return
    v = sp.vibration
    c = v["clipping"]
    m = sp.f_hz >= band_hz
    hf = G0 * float(np.sqrt(2.0 * np.trapezoid(sp.tilt_psd[m], sp.f_hz[m]))) if m.sum() > 1 \
        else None
    e.update(vibration_accel_rms_mps2=v["accel_rms_mps2"], vibration_hf_rms_mps2=hf,
             vibration_accel_peak_mps2=v["accel_peak_mps2"],
             clipped_accel_samples=c["accel_samples"], clipped_gyro_samples=c["gyro_samples"],
             clipped_samples=c["accel_samples"] + c["gyro_samples"])
    e["notes"] += [f"vibration: {w}" for w in v["warnings"]]


def _noise(rec, e: dict) -> None:
    from workbench.evaluation.identify import identify

    try:
        r = identify(rec)
    except ValueError as exc:
        e["noise_note"] = str(exc)
        return
    d = r.to_dict()

    def mean(vals):
        v = [x for x in vals if x is not None]
        return float(np.mean(v)) if v else None

    e.update(rest_s=r.duration_s,
             gyro_noise_density_dps_rthz=mean(d["gyro"]["noise_density_dps_rthz"]),
             accel_noise_density_ug_rthz=mean(d["accel"]["noise_density_ug_rthz"]))
    e["noise_note"] = (f"rest {d['segment_s'][0]:.1f}-{d['segment_s'][1]:.1f} s; mean of the "
                       "identified axes")
    miss = [x for x in d["not_identifiable"] if "noise_density" in x]
    if miss:
        e["noise_note"] += "; " + "; ".join(miss)


def fleet_file(task: dict) -> dict:
    """Replay and summarise one recording: ``task = {"path", "kind", "settings"}``.

    Returns ``{"entry": dict (ENTRY_KEYS), "timing": {"read_s", "replay_s", "extras_s",
    "total_s", "pid"}}`` (``pid``: the process that ran it).  A ``ValueError`` of the
    reader or the replay (bad input) gives
    ``status = "error"`` with ``error`` = its message and ``exit_code`` 2, any other
    exception ``error = "internal error: <type>: <message>"`` and ``exit_code`` 1 — the
    line ``replay`` prints on stderr after ``workbench replay: ``.  A Ctrl-C propagates.
    """
    from workbench.data import read_recording
    from workbench.evaluation.replay import replay

    path, s = task["path"], task["settings"]
    t0 = time.perf_counter()
    timing = {"read_s": None, "replay_s": None, "extras_s": None, "pid": os.getpid()}
    try:
        rec = read_recording(path, kind="auto")
        t1 = time.perf_counter()
        doc = replay(rec, peers=tuple(s["peers"]), level2=s["level2"]).to_dict()
        t2 = time.perf_counter()
        timing.update(read_s=t1 - t0, replay_s=t2 - t1)
    except KeyboardInterrupt:
        raise
    except ValueError as exc:
        e = _blank(path, task.get("kind"), "error")
        e.update(error=str(exc), exit_code=2)
        return {"entry": _plain(e), "timing": {**timing, "total_s": time.perf_counter() - t0}}
    except Exception as exc:  # noqa: BLE001 - one broken file never stops the rest
        if caused_by_interrupt(exc):
            raise KeyboardInterrupt from exc
        e = _blank(path, task.get("kind"), "error")
        e.update(error=f"internal error: {type(exc).__name__}: {exc}", exit_code=1)
        return {"entry": _plain(e), "timing": {**timing, "total_s": time.perf_counter() - t0}}
    e = entry_from_document(path, _plain(doc))
    _vibration(rec, e, s.get("vibration_band_hz", 10.0))
    if s.get("noise", True):
        _noise(rec, e)
    else:
        e["noise_note"] = "noise identification off"
    t3 = time.perf_counter()
    timing.update(extras_s=t3 - t2, total_s=t3 - t0)
    return {"entry": json.loads(json.dumps(_plain(e))), "timing": timing}


def flags(e: dict, limits: FlagLimits = FlagLimits()) -> list[str]:
    """Why a flight needs a look: vibration, clipping, GNSS delay, the default estimator
    much worse than the best peer (one line each; empty: nothing to look at)."""
    out = []
    if e.get("status") != "ok":
        return out
    v = e.get("vibration_hf_rms_mps2")
    if v is not None and v > limits.vibration_hf_rms_mps2:
        out.append(f"vibration: accelerometer disturbance above the manoeuvre band, RMS "
                   f"{v:.2f} m/s² > {limits.vibration_hf_rms_mps2:g} m/s²")
    if e.get("clipped_samples"):
        out.append(f"clipping: {e['clipped_accel_samples']} accelerometer and "
                   f"{e['clipped_gyro_samples']} gyro samples flagged by the log")
    sat = [n for n in e.get("notes", []) if n.startswith("vibration:") and "sit at" in n]
    out += [f"clipping: {n[len('vibration: '):]}" for n in sat]
    d = e.get("gnss_delay_s")
    if d is not None and abs(d) > limits.gnss_delay_s:
        out.append(f"GNSS delay: {1e3 * d:.0f} ms (limit {1e3 * limits.gnss_delay_s:.0f} ms)")
    r, b = e.get("rms_inclination_deg"), e.get("best_peer_rms_inclination_deg")
    if r is not None and b is not None and r > limits.worse_ratio * b \
            and r - b > limits.worse_min_deg:
        out.append(f"estimator: {e['default_estimator']} {r:.2f}° RMS vs best peer "
                   f"{e['best_peer']} {b:.2f}° ({r / b:.1f}x)")
    return out


# ---------------------------------------------------------------------------- cache


@dataclass
class FleetCache:
    """Entries on disk, one JSON file per key, under ``folder``.

    The default folder is ``platformdirs.user_cache_path("workbench") / "fleet"``
    (``XDG_CACHE_HOME`` moves it), beside the report's ``replay`` cache.  Writes
    are atomic (temporary file, then ``os.replace``); an unreadable entry is a miss.
    """

    folder: Path | None = None

    def __post_init__(self):
        if self.folder is None:
            import platformdirs

            self.folder = Path(platformdirs.user_cache_path("workbench")) / "fleet"
        self.folder = Path(self.folder)

    @staticmethod
    def key(path: str | Path, settings: FleetSettings) -> str:
        """Hex SHA-256 of the file's bytes (and NaveGo companions), its absolute path,
        the settings, the library's source and the versions."""
        path = Path(path)
        material = {"files": recording_hashes(path), "path": str(path.absolute()),
                    "format": ENTRY_FORMAT, "settings": settings.to_dict(),
                    "code": code_fingerprint(), "versions": versions()}
        return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()

    def get(self, key: str) -> dict | None:
        try:
            with open(self.folder / f"{key}.json", encoding="utf-8") as f:
                return json.load(f)
        except (OSError, ValueError):
            return None

    def put(self, key: str, entry: dict) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.folder, prefix=".tmp-", suffix=".json")
            try:
                with os.fdopen(fd, "w", encoding="utf-8") as f:
                    json.dump(entry, f)
                os.replace(tmp, self.folder / f"{key}.json")
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
        except OSError:
            pass                                   # a read-only cache is not an error


# ---------------------------------------------------------------------------- the run
@dataclass
class FleetResult:
    """One entry per file (:data:`ENTRY_KEYS`), how the run went, and its summary.

    Attributes
    ----------
    files : list of dict
        Sorted by path; ``status`` ``"ok"``, ``"error"`` or ``"skipped"``.
    wall_s : float
        Wall time of the run (s).
    workers : int
        Local processes used (0 with a Dask scheduler).
    scheduler : str or None
    cached, computed : int
        Entries read from the cache / computed in this run.
    timings : dict
        Path -> ``{"read_s", "replay_s", "extras_s", "total_s", "pid"}`` of the files
        computed in this run, measured where they ran.
    limits : FlagLimits
    settings : FleetSettings
    """

    files: list
    wall_s: float = 0.0
    workers: int = 1
    scheduler: str | None = None
    cached: int = 0
    computed: int = 0
    timings: dict = field(default_factory=dict)
    limits: FlagLimits = field(default_factory=FlagLimits)
    settings: FleetSettings | None = None

    def summary(self) -> dict:
        st = [e["status"] for e in self.files]
        return {"files": len(st), "ok": st.count("ok"), "errors": st.count("error"),
                "skipped": st.count("skipped"),
                "flagged": sum(1 for e in self.files if e["flags"]),
                "wall_s": self.wall_s, "workers": self.workers, "scheduler": self.scheduler,
                "cached": self.cached, "computed": self.computed,
                "limits": asdict(self.limits),
                "settings": None if self.settings is None else self.settings.to_dict()}

    def to_dict(self) -> dict:
        """The ``fleet --json`` document: ``files`` and ``summary``."""
        return {"files": [dict(e) for e in self.files], "summary": self.summary()}

    def flagged(self) -> list[tuple[str, list[str]]]:
        """(path, reasons) of every flight with a flag."""
        return [(e["path"], list(e["flags"])) for e in self.files if e["flags"]]

    def table(self):
        """pandas DataFrame, one row per file, the columns :data:`ENTRY_KEYS` (lists
        kept as lists)."""
        import pandas as pd

        return pd.DataFrame([{k: e.get(k) for k in ENTRY_KEYS} for e in self.files],
                            columns=list(ENTRY_KEYS))

    def to_csv(self) -> str:
        """``fleet.csv``: :data:`CSV_COLUMNS`, lists joined by "; ", empty for null."""
        import csv
        import io

        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for e in self.files:
            row = []
            for k in CSV_COLUMNS:
                v = e.get(k)
                row.append("" if v is None else "; ".join(map(str, v)) if isinstance(v, list)
                           else repr(v) if isinstance(v, float) else str(v))
            w.writerow(row)
        return buf.getvalue()

    def plot(self):
        """Figure: distributions over the flights of the identified gyro and accelerometer
        noise densities and of the default estimator's RMS over the best peer's."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
        from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

        ok = [e for e in self.files if e["status"] == "ok"]
        series = [
            ([e["gyro_noise_density_dps_rthz"] for e in ok], "gyro noise density (°/s/√Hz)",
             None),
            ([e["accel_noise_density_ug_rthz"] for e in ok], "accel noise density (µg/√Hz)",
             None),
            ([e["rms_inclination_deg"] / e["best_peer_rms_inclination_deg"] for e in ok
              if e["rms_inclination_deg"] is not None and e["best_peer_rms_inclination_deg"]],
             "default estimator RMS / best peer RMS", self.limits.worse_ratio)]
        fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
        for ax, (vals, label, limit) in zip(axes, series, strict=True):
            v = np.array([x for x in vals if x is not None and x > 0], dtype=float)
            ax.set_xlabel(label, fontsize=9)
            ax.set_xscale("log")
            if v.size == 0:
                ax.text(0.5, 0.5, "no flight gives it", ha="center", va="center",
                        transform=ax.transAxes, fontsize=9, color="0.4")
                ax.set_yticks([])
                continue
            lo, hi = v.min() / 1.3, v.max() * 1.3
            if limit is not None:
                lo, hi = min(lo, 0.8), max(hi, limit * 1.3)
            bins = np.geomspace(lo, hi, int(np.clip(np.sqrt(v.size) * 2, 10, 30)) + 1)
            ax.hist(v, bins=bins, color="#4c72b0", alpha=0.8)
            ax.plot(v, np.zeros_like(v), "|", color="k", ms=14, mew=1.2)
            if limit is not None:
                ax.axvline(1.0, color="0.5", lw=0.8, ls=":")
                ax.axvline(limit, color="#c44e52", lw=1.0, ls="--", label=f"flag at {limit:g}x")
                ax.legend(fontsize=8, loc="upper center")
            ax.set_ylabel("flights", fontsize=9)
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
            ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.grid(True, which="both", alpha=0.3)
        n_noise = sum(1 for e in ok if e["gyro_noise_density_dps_rthz"] is not None)
        fig.suptitle(f"{len(ok)} flights replayed; noise identified on {n_noise} (those with "
                     "a rest of 10 s or more); ticks: one flight each", fontsize=10)
        fig.tight_layout()
        return fig


def warm_up() -> int:
    """A spawned worker's first job: import what :func:`fleet_file` needs (seconds)."""
    import workbench.data  # noqa: F401
    import workbench.evaluation.identify  # noqa: F401
    import workbench.evaluation.replay  # noqa: F401
    import workbench.evaluation.spectrum  # noqa: F401

    return os.getpid()


def _local(tasks, n, on_done) -> None:
    """Run ``tasks`` with ``n`` processes: this one and ``n - 1`` spawned ones.

    This process, whose imports are paid for, starts at once on the back of the list
    (the smallest files); the spawned workers first import the libraries and only then
    get files, from the front (the largest), two each in flight.  So a worker never
    holds a file while it starts, and a small folder is never slower than one process.
    ``on_done(i, out)`` after each file.
    """
    if n == 1 or len(tasks) == 1:
        for i, t in enumerate(tasks):
            on_done(i, fleet_file(t))
        return
    from concurrent.futures import FIRST_COMPLETED, wait

    from workbench.core.processes import spawn_pool

    pool = spawn_pool(n - 1)
    warm: list = []
    try:
        warm += [pool.submit(warm_up) for _ in range(n - 1)]
        inflight: dict = {}
        front, back = 0, len(tasks) - 1

        def collect(done) -> None:
            for fut in done:
                i = inflight.pop(fut)
                on_done(i, _result_or_lost(fut, tasks[i]))

        def feed() -> None:
            nonlocal front
            ready = sum(1 for w in warm if w.done() and w.exception() is None)
            while ready and front <= back and len(inflight) < 2 * ready:
                inflight[pool.submit(fleet_file, tasks[front])] = front
                front += 1

        while front <= back:
            feed()
            collect([f for f in list(inflight) if f.done()])
            if front <= back:
                i, back = back, back - 1
                on_done(i, fleet_file(tasks[i]))
        while inflight:
            done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
            collect(done)
    finally:
        # done, or Ctrl-C: the workers are idle, importing, or on a file not to be waited for
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for w in warm:
            w.cancel()
        for proc in procs:                      # idle, or still importing: not waited for
            proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)


def _result_or_lost(fut, task: dict) -> dict:
    """A finished future's result; a worker lost on the file gives its error entry, an
    interrupt is raised as one."""
    try:
        return fut.result()
    except Exception as exc:  # noqa: BLE001 - a worker lost on one file
        if caused_by_interrupt(exc):
            raise KeyboardInterrupt from exc
        return _lost(task, exc)


def _lost(task: dict, exc: BaseException) -> dict:
    e = _blank(task["path"], task.get("kind"), "error")
    e.update(error=f"internal error: {type(exc).__name__}: {exc}", exit_code=1)
    return {"entry": _plain(e), "timing": {}}


def _dask(tasks, scheduler: str, on_done) -> None:
    from workbench.tools.sweep import connect_scheduler

    with connect_scheduler(scheduler) as client:
        from dask.distributed import as_completed

        futs = client.map(fleet_file, tasks, pure=False)
        index = {f.key: i for i, f in enumerate(futs)}
        try:
            for fut in as_completed(futs):
                i = index[fut.key]
                on_done(i, _result_or_lost(fut, tasks[i]))
        except BaseException:
            client.cancel(futs)
            raise


def run_fleet(paths: Sequence[str | Path], workers: int | None = None,
              scheduler: str | None = None, settings: FleetSettings | None = None,
              cache: bool | FleetCache = True, limits: FlagLimits = FlagLimits(),
              progress: Callable[[int, int, dict], None] = lambda done, total, e: None,
              ) -> FleetResult:
    """Every recording under ``paths`` replayed and summarised (module docstring).

    Parameters
    ----------
    paths : sequence of str or Path
        Files or folders (searched recursively).
    workers : int or None
        Local processes, this one included (1: this process alone; None:
        ``os.cpu_count()``), at most one per file to compute.  Ignored with ``scheduler``.
    scheduler : str or None
        Address of a running Dask distributed scheduler (``tcp://host:8786``).
    settings : FleetSettings, optional
        Default :meth:`FleetSettings.default` (the replay command's defaults).
    cache : bool or FleetCache
        True: the user cache folder; False: compute every file.
    limits : FlagLimits
        When a flight is flagged.
    progress : callable
        ``progress(done, total, entry)`` after each file to compute (and once with
        ``done = 0``, ``entry = None`` before the first).

    Raises
    ------
    ValueError
        A path that does not exist, ``workers < 1``, no Dask or no scheduler there.
    """
    t0 = time.perf_counter()
    settings = FleetSettings.default() if settings is None else settings
    n = (os.cpu_count() or 1) if workers is None else int(workers)
    if scheduler is None and n < 1:
        raise ValueError(f"workers must be at least 1, got {workers!r}")
    store = cache if isinstance(cache, FleetCache) else (FleetCache() if cache else None)
    found = discover(paths)
    entries: list = [None] * len(found)
    todo: list[tuple[int, dict, str | None]] = []
    n_cached = 0
    for i, (p, kind, why) in enumerate(found):
        if kind is None:
            e = _blank(str(p), None, "skipped")
            e["reason"] = why
            entries[i] = e
            continue
        key = None if store is None else FleetCache.key(p, settings)
        hit = None if key is None else store.get(key)
        if hit is not None and hit.get("path") == str(p):
            entries[i] = hit
            n_cached += 1
            continue
        todo.append((i, {"path": str(p), "kind": kind, "settings": settings.to_dict()}, key))
    # the largest files first: the last file to start is a short one
    todo.sort(key=lambda x: -Path(x[1]["path"]).stat().st_size)
    timings: dict = {}

    def on_done(j: int, out: dict) -> None:
        i, task, key = todo[j]
        e = out["entry"]
        entries[i] = e
        timings[task["path"]] = out["timing"]
        if store is not None and key is not None and e.get("exit_code", 2) != 1:
            store.put(key, e)                 # bad input is as cacheable as a result
        progress(len(timings), len(todo), e)

    tasks = [t for _, t, _ in todo]
    progress(0, len(todo), None)
    if tasks:
        if scheduler is not None:
            _dask(tasks, scheduler, on_done)
        else:
            _local(tasks, min(n, len(tasks)), on_done)
    for e in entries:
        e["flags"] = flags(e, limits)
    return FleetResult(files=entries, wall_s=time.perf_counter() - t0,
                       workers=0 if scheduler is not None else min(n, max(len(tasks), 1)),
                       scheduler=scheduler, cached=n_cached, computed=len(tasks),
                       timings=timings, limits=limits, settings=settings)
