"""The in-memory recording every reader returns, and the checks every reader runs.

A :class:`Recording` holds the IMU samples in the sensor's *own* axes (never
rotated: BROAD stays in its housing axes, PX4 and NaveGo are body FRD), an
optional GNSS :class:`Track`, an optional :class:`Reference`, and the list of
:class:`ReaderIssue` found while reading (gaps, duplicates, NaN rows, clipping,
...) with what the reader did about each.

Frame-agnostic scoring
----------------------
Whatever the recording's reference (a quaternion to ENU or NED, or Euler angles),
the reader converts it to the *gravity direction in the sensor frame*: the unit
vector ``d`` pointing down (along gravity), expressed in the sensor's axes.  For
a quaternion ``q`` (w first) rotating sensor vectors into the earth frame,
``v_earth = R(q) v_sensor``, and

.. math::  d = R(q)^T\\,e_{down},\\qquad e_{down} = (0,0,1)^T\\ (NED),\\ (0,0,-1)^T\\ (ENU)

so ``d`` is ``±`` the third row of ``R(q)``.  For Euler angles (FRD body, NED,
3-2-1 sequence) ``d = (-\\sin\\theta, \\sin\\phi\\cos\\theta, \\cos\\phi\\cos\\theta)``.
An accelerometer at rest measures the specific force ``f = -g``: ``d = -f/|f|``.

Replay in a few lines::

    rec = read_recording(path)
    ref = rec.reference_down_imu          # (n, 3), NaN where no reference
    mask = rec.scored_mask                # (n,) bool
    err = metrics.inclination_rms(est_down, ref, mask)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from workbench.core.constants import WGS84_A, WGS84_E2

__all__ = [
    "ReaderIssue",
    "Track",
    "Reference",
    "Recording",
    "KINDS",
    "GAP_FACTOR",
    "REPAIR_CODES",
    "down_from_quaternion",
    "geodetic_to_ned",
    "clean_time",
    "clean_imu",
    "span_limit",
    "nan_rows",
    "implausible_rows",
    "static_mask",
]

#: Recording kinds the readers produce.
KINDS = ("ulog", "broad", "navego", "csv", "ardupilot")
#: Reader issues that mean the IMU/GNSS samples were not clean as recorded: bad or
#: gapped time stamps, NaN rows, a truncated file.  ``replay --strict`` refuses them
#: (exit 2) instead of repairing and reporting them.
REPAIR_CODES = frozenset({"time_gap", "duplicate_time", "non_monotonic_time", "nan_rows",
                          "truncated", "corrupt", "implausible_rows", "stray_time"})
#: A step longer than ``GAP_FACTOR`` times the median sample period is a gap.
GAP_FACTOR = 1.5
#: A series' time span may hold at most ``MAX_SPAN_FACTOR * n + MAX_SPAN_SLACK`` sample
#: periods for ``n`` samples: consumers that resample onto a uniform grid then allocate
#: at most that many points (bounded by the file's size, since n is).  Time stamps
#: beyond it are corrupt (a flipped high bit makes a sample 10^9 s late).
MAX_SPAN_FACTOR = 10
MAX_SPAN_SLACK = 2 ** 20
_DUP_FRACTION = 1e-6
#: Most stray clusters peeled off before the time stamps are refused as a whole.
_MAX_PEELS = 64


@dataclass(frozen=True)
class ReaderIssue:
    """One thing a reader found wrong, and what it did about it.

    Attributes
    ----------
    code : str
        Machine-readable kind: ``time_gap``, ``duplicate_time``,
        ``non_monotonic_time``, ``nan_rows``, ``clipping``, ``reference_gap``,
        ``reference_norm``, ``invalid_fix``, ``ignored_columns``,
        ``converted_units``, ``truncated``, ``timestamp_offset``, ``missing_file``,
        ``rate_mismatch``, ``ambiguous_struct``.
    series : str
        Which series it concerns: ``imu``, ``reference``, ``gnss``, ``file``.
    message : str
        What was wrong, with numbers.
    action : str
        What the reader did (dropped, kept, converted, excluded from scoring, ...).
    count : int
        Number of samples concerned (0 if not countable).
    """

    code: str
    series: str
    message: str
    action: str
    count: int = 0

    def __str__(self) -> str:
        return f"{self.series}: {self.message} -> {self.action}"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _opt(name: str, a, n: int | None, tail: tuple = ()) -> np.ndarray | None:
    """Optional float array of shape (n, *tail) (NaN allowed)."""
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    if n is not None and a.shape != (n, *tail):
        raise ValueError(f"{name} must have shape {(n, *tail)}, got {a.shape}")
    return a


@dataclass(frozen=True, eq=False)
class Track:
    """Positions/velocities on their own time base (GNSS fixes or a reference trajectory).

    Attributes
    ----------
    time : ndarray, shape (m,)
        Seconds, on the recording's time base (same origin as ``Recording.time``).
    position_ned : ndarray, shape (m, 3) or None
        Position (m) north/east/down of ``origin`` in the local tangent plane
        (exact ECEF->NED of the geodetic position when that is the source).
    velocity_ned : ndarray, shape (m, 3) or None
        Velocity north/east/down (m/s).
    lat, lon : ndarray, shape (m,) or None
        Geodetic latitude/longitude (rad, WGS-84).
    h : ndarray, shape (m,) or None
        Ellipsoidal (or MSL, as the source states) height (m).
    position_std, velocity_std : ndarray, shape (3,) or (m, 3) or None
        One-sigma errors, NED (m, m/s), as stated by the source.
    origin : tuple (lat_rad, lon_rad, h_m) or None
        Origin of ``position_ned``.
    """

    time: np.ndarray
    position_ned: np.ndarray | None = None
    velocity_ned: np.ndarray | None = None
    lat: np.ndarray | None = None
    lon: np.ndarray | None = None
    h: np.ndarray | None = None
    position_std: np.ndarray | None = None
    velocity_std: np.ndarray | None = None
    origin: tuple | None = None

    def __post_init__(self):
        t = np.asarray(self.time, dtype=float)
        if t.ndim != 1:
            raise ValueError(f"track time must be 1-D, got shape {t.shape}")
        object.__setattr__(self, "time", t)
        m = t.size
        for k, tail in (("position_ned", (3,)), ("velocity_ned", (3,)),
                        ("lat", ()), ("lon", ()), ("h", ())):
            object.__setattr__(self, k, _opt(f"track {k}", getattr(self, k), m, tail))
        for k in ("position_std", "velocity_std"):
            v = getattr(self, k)
            if v is not None:
                object.__setattr__(self, k, np.asarray(v, dtype=float))

    def horizontal_sigma(self, which: str) -> float | None:
        """The one-sigma horizontal error the source states, one number (m or m/s).

        ``which``: ``"position"`` or ``"velocity"``.  The mean of the north and east
        entries over every fix (``(3,)`` or ``(m, 3)`` arrays alike), finite and
        positive ones only; None when the source states none.
        """
        v = {"position": self.position_std, "velocity": self.velocity_std}[which]
        if v is None:
            return None
        h = np.atleast_2d(np.asarray(v, float))[:, :2]
        h = h[np.isfinite(h) & (h > 0)]
        return float(np.mean(h)) if h.size else None

    def select(self, keep: np.ndarray) -> "Track":
        """A track with only the rows where ``keep`` (bool, shape (m,)) is true."""
        kw = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray) and v.shape[:1] == (self.time.size,) and \
                    not (f.name.endswith("_std") and v.ndim == 1):
                v = v[keep]
            kw[f.name] = v
        return Track(**kw)


@dataclass(frozen=True, eq=False)
class Reference:
    """The recording's reference attitude (and trajectory), converted to the sensor frame.

    Attributes
    ----------
    source : str
        ``optical`` (BROAD motion capture), ``truth`` (simulator), ``ekf2``
        (the flight controller's own estimate), ``csv`` (user supplied).
    time : ndarray, shape (k,)
        Seconds on the recording's time base.
    down : ndarray, shape (k, 3)
        Unit gravity direction (pointing down) in the sensor's axes; NaN rows where
        the reference is unavailable.
    quaternion : ndarray, shape (k, 4) or None
        w-first unit quaternion rotating sensor vectors into ``earth_frame``.
    earth_frame : str or None
        ``ENU`` or ``NED``.
    roll, pitch, yaw : ndarray, shape (k,) or None
        3-2-1 Euler angles (rad) of a FRD sensor frame relative to NED.
    track : Track or None
        Reference position/velocity, on its own time base.
    """

    source: str
    time: np.ndarray
    down: np.ndarray
    quaternion: np.ndarray | None = None
    earth_frame: str | None = None
    roll: np.ndarray | None = None
    pitch: np.ndarray | None = None
    yaw: np.ndarray | None = None
    track: Track | None = None

    def __post_init__(self):
        t = np.asarray(self.time, dtype=float)
        if t.ndim != 1:
            raise ValueError(f"reference time must be 1-D, got shape {t.shape}")
        object.__setattr__(self, "time", t)
        k = t.size
        object.__setattr__(self, "down", _opt("reference down", self.down, k, (3,)))
        object.__setattr__(self, "quaternion",
                           _opt("reference quaternion", self.quaternion, k, (4,)))
        for a in ("roll", "pitch", "yaw"):
            object.__setattr__(self, a, _opt(f"reference {a}", getattr(self, a), k))
        if self.earth_frame not in (None, "ENU", "NED"):
            raise ValueError(f"reference earth_frame must be ENU or NED, got {self.earth_frame!r}")

    def down_at(self, t: np.ndarray, max_gap_s: float | None = None) -> np.ndarray:
        """Reference down vector at times ``t`` (s), shape (len(t), 3).

        Each component is interpolated linearly between the two neighbouring
        reference samples and the result renormalised.  NaN where ``t`` is outside
        the reference time span, where a neighbour is NaN, or where the two
        neighbours are more than ``max_gap_s`` apart (default: 3 median
        reference periods).
        """
        t = np.asarray(t, dtype=float)
        tr, d = self.time, self.down
        if tr.size == 0:
            return np.full((t.size, 3), np.nan)
        if tr.size == t.size and np.array_equal(tr, t):
            return d.copy()
        if tr.size == 1:
            out = np.full((t.size, 3), np.nan)
            out[t == tr[0]] = d[0]
            return out
        if max_gap_s is None:
            max_gap_s = 3.0 * float(np.median(np.diff(tr)))
        j = np.clip(np.searchsorted(tr, t, side="right"), 1, tr.size - 1)
        t0, t1 = tr[j - 1], tr[j]
        w = ((t - t0) / (t1 - t0))[:, None]
        out = (1.0 - w) * d[j - 1] + w * d[j]
        out /= np.linalg.norm(out, axis=1, keepdims=True)
        bad = (t < tr[0]) | (t > tr[-1]) | ((t1 - t0) > max_gap_s)
        out[bad] = np.nan
        return out


@dataclass(frozen=True, eq=False)
class Recording:
    """One IMU recording in the sensor's own axes, with what the reader found.

    Attributes
    ----------
    name : str
        Short name (file stem).
    kind : str
        ``ulog``, ``broad``, ``navego``, ``csv`` or ``ardupilot``.
    time : ndarray, shape (n,)
        Seconds since the first IMU sample, strictly increasing (the readers sort
        and de-duplicate; gaps are kept and reported).
    gyro : ndarray, shape (n, 3)
        Angular rate (rad/s) in the sensor axes.
    accel : ndarray, shape (n, 3)
        Specific force (m/s^2) in the sensor axes: at rest ``accel = -g``, i.e.
        ``|accel| ~ 9.81`` pointing *up* (FRD at rest: ``accel_z ~ -9.81``).
    rate_hz : float
        Nominal sample rate (the file's declared rate, else 1/median step).
    sensor_frame : str
        Description of the sensor axes.
    frd : bool
        True if the sensor axes are the vehicle body FRD axes (roll/pitch meaningful).
    path : str or None
        File read.
    gnss : Track or None
        GNSS fixes.
    reference : Reference or None
        Reference attitude (and trajectory).
    score : ndarray, shape (n,), bool
        Samples the recording designates for scoring (BROAD ``movement``; else all).
    accel_clipped, gyro_clipped : ndarray, shape (n,), bool
        Samples flagged as saturated by the source (never silently dropped:
        estimators should treat them as unreliable; scoring keeps them).
    issues : tuple of ReaderIssue
        Everything the reader found wrong and what it did.
    metadata : dict
        Source-specific extras (sensor error parameters, time origin, ...).
    """

    name: str
    kind: str
    time: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    rate_hz: float
    sensor_frame: str
    frd: bool = False
    path: str | None = None
    gnss: Track | None = None
    reference: Reference | None = None
    score: np.ndarray | None = None
    accel_clipped: np.ndarray | None = None
    gyro_clipped: np.ndarray | None = None
    issues: tuple = ()
    metadata: dict[str, Any] = field(default_factory=dict)

    def repairs(self) -> list[ReaderIssue]:
        """The issues of :data:`REPAIR_CODES` concerning the IMU, GNSS or the whole file.

        Reference-side issues (optical-truth gaps, an invalid EKF estimate) are
        excluded: they restrict the scoring, not the estimators' input.
        """
        return [i for i in self.issues
                if i.code in REPAIR_CODES and i.series in ("imu", "gnss", "file")]

    def __post_init__(self):
        who = self.path or self.name
        t = np.asarray(self.time, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f"{who}: IMU time must be 1-D with at least 2 samples, "
                             f"got shape {t.shape}")
        if np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
            raise ValueError(f"{who}: IMU time must be finite and strictly increasing")
        n = t.size
        object.__setattr__(self, "time", t)
        for k in ("gyro", "accel"):
            a = np.asarray(getattr(self, k), dtype=float)
            if a.shape != (n, 3):
                raise ValueError(f"{who}: {k} must have shape {(n, 3)}, got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{who}: {k} contains non-finite values")
            object.__setattr__(self, k, a)
        for k in ("score", "accel_clipped", "gyro_clipped"):
            v = getattr(self, k)
            default = k == "score"
            v = np.full(n, default) if v is None else np.asarray(v, dtype=bool)
            if v.shape != (n,):
                raise ValueError(f"{who}: {k} must have shape {(n,)}, got {v.shape}")
            object.__setattr__(self, k, v)
        if not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"{who}: rate_hz must be positive, got {self.rate_hz!r}")
        periods = (t[-1] - t[0]) * self.rate_hz
        if not periods <= span_limit(n):
            raise ValueError(f"{who}: IMU time span {t[-1] - t[0]:.6g} s holds "
                             f"{periods:.3g} periods at {self.rate_hz:.6g} Hz for only {n} "
                             f"samples (limit {span_limit(n)}): corrupt time stamps or rate")
        object.__setattr__(self, "rate_hz", float(self.rate_hz))
        object.__setattr__(self, "issues", tuple(self.issues))

    # -- derived quantities -------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of IMU samples."""
        return int(self.time.size)

    @property
    def duration_s(self) -> float:
        """``time[-1] - time[0]`` plus one nominal period (s)."""
        return float(self.time[-1] - self.time[0] + 1.0 / self.rate_hz)

    @cached_property
    def reference_down_imu(self) -> np.ndarray:
        """Reference down vector at each IMU sample, shape (n, 3); NaN where none."""
        if self.reference is None:
            return np.full((self.n, 3), np.nan)
        return self.reference.down_at(self.time)

    @cached_property
    def scored_mask(self) -> np.ndarray:
        """``score`` and a finite reference at the sample, shape (n,), bool."""
        return self.score & np.all(np.isfinite(self.reference_down_imu), axis=1)

    @property
    def accel_down(self) -> np.ndarray:
        """The accelerometer vertical ``-accel/|accel|``, shape (n, 3)."""
        return -self.accel / np.linalg.norm(self.accel, axis=1, keepdims=True)

    @property
    def time_origin_s(self) -> float:
        """The recording's own time stamp (s) of ``time = 0``: ``metadata['time_origin_s']``
        (or ``time_origin_us`` x 1e-6; PX4 and ArduPilot: the boot time), else 0."""
        m = self.metadata
        if "time_origin_s" in m:
            return float(m["time_origin_s"])
        if "time_origin_us" in m:
            return float(m["time_origin_us"]) * 1e-6
        return 0.0

    def summary(self) -> dict:
        """JSON-ready summary (kind, duration, rate, counts, issues)."""
        return {
            "name": self.name, "kind": self.kind, "samples": self.n,
            "duration_s": self.duration_s, "rate_hz": self.rate_hz,
            "time_origin_s": self.time_origin_s, "sensor_frame": self.sensor_frame,
            "reference": None if self.reference is None else self.reference.source,
            "gnss_fixes": 0 if self.gnss is None else int(self.gnss.time.size),
            "scored_samples": int(self.scored_mask.sum()),
            "accel_clipped_samples": int(self.accel_clipped.sum()),
            "gyro_clipped_samples": int(self.gyro_clipped.sum()),
            "issues": [i.to_dict() for i in self.issues],
        }

    # -- derived recordings ----------------------------------------------------------
    def slice(self, start: int, stop: int) -> "Recording":
        """The samples ``start:stop`` (reference and GNSS cut to the same time span).

        Time keeps its origin (it is not reset to zero).
        """
        sl = slice(start, stop)
        t = self.time[sl]
        if t.size < 2:
            raise ValueError(f"{self.name}: slice {start}:{stop} leaves fewer than 2 samples")
        lo, hi = t[0], t[-1]
        ref = self.reference
        if ref is not None:
            keep = (ref.time >= lo) & (ref.time <= hi)
            kw = {f.name: getattr(ref, f.name) for f in dataclasses.fields(ref)}
            for k in ("time", "down", "quaternion", "roll", "pitch", "yaw"):
                if kw[k] is not None:
                    kw[k] = kw[k][keep]
            if ref.track is not None:
                kw["track"] = ref.track.select((ref.track.time >= lo) & (ref.track.time <= hi))
            ref = Reference(**kw)
        gnss = self.gnss
        if gnss is not None:
            gnss = gnss.select((gnss.time >= lo) & (gnss.time <= hi))
        return dataclasses.replace(
            self, time=t, gyro=self.gyro[sl], accel=self.accel[sl], score=self.score[sl],
            accel_clipped=self.accel_clipped[sl], gyro_clipped=self.gyro_clipped[sl],
            reference=ref, gnss=gnss)

    def with_gnss_outages(self, windows) -> "Recording":
        """A copy with the GNSS fixes inside each ``(t_start, t_end)`` window (s) removed.

        Used to insert GNSS outages (e.g. 30 s and 60 s windows) for level 2.
        """
        if self.gnss is None:
            raise ValueError(f"{self.name}: no GNSS to blank")
        keep = np.ones(self.gnss.time.size, dtype=bool)
        for w in windows:
            a, b = (float(x) for x in w)
            if not (np.isfinite(a) and np.isfinite(b) and b > a):
                raise ValueError(f"GNSS outage window must be (start, end) with end > start, "
                                 f"got {w!r}")
            keep &= ~((self.gnss.time >= a) & (self.gnss.time < b))
        return dataclasses.replace(self, gnss=self.gnss.select(keep))


# ---------------------------------------------------------------------------------------
# Frame helpers
# ---------------------------------------------------------------------------------------
def down_from_quaternion(q: np.ndarray, earth_frame: str) -> np.ndarray:
    """Gravity direction in the sensor frame from a sensor->earth quaternion.

    Parameters
    ----------
    q : ndarray, shape (k, 4)
        w-first quaternions (normalised here); ``v_earth = R(q) v_sensor``.
    earth_frame : {'ENU', 'NED', 'NWU'}
        Earth frame of ``q``; down is ``-z`` for ENU/NWU and ``+z`` for NED.

    Returns
    -------
    ndarray, shape (k, 3)
        ``R(q)^T e_down``, i.e. ``±`` the third row of ``R(q)``:
        ``(2(xz - wy), 2(yz + wx), w^2 - x^2 - y^2 + z^2)``.  NaN rows stay NaN.
    """
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    row3 = np.stack([2.0 * (x * z - w * y), 2.0 * (y * z + w * x),
                     w * w - x * x - y * y + z * z], axis=-1)
    if earth_frame == "NED":
        return row3
    if earth_frame in ("ENU", "NWU"):
        return -row3
    raise ValueError(f"earth_frame must be ENU, NWU or NED, got {earth_frame!r}")


def _ecef(lat, lon, h):
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    return np.stack([(n + h) * np.cos(lat) * np.cos(lon),
                     (n + h) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - WGS84_E2) + h) * np.sin(lat)], axis=-1)


def geodetic_to_ned(lat, lon, h, origin: tuple) -> np.ndarray:
    """Exact WGS-84 geodetic -> local tangent-plane NED (m) about ``origin``.

    ``p_ned = C_ne (r_ecef(lat, lon, h) - r_ecef(origin))`` with ``C_ne`` the
    ECEF->NED rotation at the origin.  Angles in rad, heights in m; shape (m, 3).
    """
    lat0, lon0, h0 = (float(v) for v in origin)
    d = _ecef(np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)) - \
        _ecef(lat0, lon0, h0)
    sl, cl, so, co = np.sin(lat0), np.cos(lat0), np.sin(lon0), np.cos(lon0)
    c_ne = np.array([[-sl * co, -sl * so, cl], [-so, co, 0.0], [-cl * co, -cl * so, -sl]])
    return d @ c_ne.T


# ---------------------------------------------------------------------------------------
# Checks shared by the readers
# ---------------------------------------------------------------------------------------
_GAP_ACTION = {
    "imu": "kept (not interpolated): the time vector carries the gaps; fixed-rate consumers "
           "see each gap as one step",
    "reference": "kept: the reference is interpolated onto IMU samples only across steps of at "
                 "most 3 median periods; samples inside longer gaps are not scored",
    "gnss": "kept (no fixes in the gaps)",
}


def clean_time(t: np.ndarray, series: str, unit_scale: float = 1.0,
               report_gaps: bool = True) -> tuple[np.ndarray, list[ReaderIssue]]:
    """Indices that make ``t`` finite and strictly increasing, and what was done.

    Non-finite times are dropped; a non-monotonic sequence is stably sorted;
    duplicate timestamps keep their first sample.  Gaps (steps longer than
    ``GAP_FACTOR`` median steps) are *kept* and reported.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Time stamps (any unit; ``unit_scale`` converts them to s for messages).
    series : str
        ``imu``, ``reference`` or ``gnss`` (for the messages).

    Returns
    -------
    idx : ndarray of int
        Indices into ``t`` to keep, in time order.
    issues : list of ReaderIssue
    """
    t = np.asarray(t, dtype=float)
    issues: list[ReaderIssue] = []
    idx = np.arange(t.size)
    fin = np.isfinite(t)
    if not fin.all():
        nb = int((~fin).sum())
        issues.append(ReaderIssue("nan_rows", series,
                                  f"{nb} sample(s) with a non-finite time stamp", "dropped", nb))
        idx = idx[fin]
    d = np.diff(t[idx])
    if np.any(d < 0):
        nb = int((d < 0).sum())
        i = int(np.argmax(d < 0))
        issues.append(ReaderIssue(
            "non_monotonic_time", series,
            f"{nb} backward time step(s), first at sample {idx[i + 1]} "
            f"({t[idx[i + 1]] * unit_scale:.6g} s after {t[idx[i]] * unit_scale:.6g} s)",
            "samples sorted by time (stable)", nb))
        idx = idx[np.argsort(t[idx], kind="stable")]
        d = np.diff(t[idx])
    # a step below 1e-6 of the median is a duplicate too: no sensor samples that fast, and
    # subtracting the first time stamp could round it to zero (time must stay increasing)
    tiny = d <= _DUP_FRACTION * (float(np.median(d)) if d.size else 0.0)
    if np.any(tiny):
        dup = np.concatenate([[False], tiny])
        nb = int(dup.sum())
        issues.append(ReaderIssue(
            "duplicate_time", series,
            f"{nb} duplicate time stamp(s) (equal, or closer than {_DUP_FRACTION:g} of the "
            f"median step), first at {t[idx[np.argmax(dup)]] * unit_scale:.6g} s",
            "kept the first sample of each time stamp, dropped the others", nb))
        idx = idx[~dup]
        d = np.diff(t[idx])
    idx, iss = _peel_strays(t, idx, series, unit_scale)
    issues += iss
    d = np.diff(t[idx])
    if report_gaps and d.size:
        med = float(np.median(d))
        gap = d > GAP_FACTOR * med
        if gap.any():
            nb = int(gap.sum())
            lost = float(np.sum(d[gap] - med)) * unit_scale
            issues.append(ReaderIssue(
                "time_gap", series,
                f"{nb} gap(s) longer than {GAP_FACTOR:g} x the median step "
                f"{med * unit_scale:.4g} s; largest {d.max() * unit_scale:.4g} s at "
                f"{t[idx[int(np.argmax(d))]] * unit_scale:.6g} s; about {lost:.4g} s missing",
                _GAP_ACTION.get(series, "kept"), nb))
    return idx, issues


def span_limit(n: int) -> int:
    """Most sample periods a series of ``n`` samples may span (see ``MAX_SPAN_FACTOR``)."""
    return MAX_SPAN_FACTOR * int(n) + MAX_SPAN_SLACK


def _peel_strays(t: np.ndarray, idx: np.ndarray, series: str,
                 unit_scale: float) -> tuple[np.ndarray, list[ReaderIssue]]:
    """Drop the smaller side of the largest gap while the time stamps look corrupt.

    ``idx`` indexes ``t`` in strictly increasing time order.  A corrupt time stamp
    sorts to either end of the series behind a huge gap.  The samples on the
    smaller side of the largest gap are dropped, at most ``_MAX_PEELS`` times,
    while either the span exceeds :func:`span_limit` (a uniform grid over it
    would not be bounded by the sample count) or that side holds at most 1 % of
    the samples and the gap is longer than the whole of the other side (an
    isolated cluster farther from the recording than the recording is long).

    Raises
    ------
    ValueError
        If the span still exceeds the limit after that (the time stamps as a whole
        cannot be trusted).
    """
    issues: list[ReaderIssue] = []
    dropped, first, worst = 0, None, 0.0
    for peel in range(_MAX_PEELS + 1):
        if idx.size < 2:
            break
        d = np.diff(t[idx])
        med = float(np.median(d))
        k = int(np.argmax(d))
        left, right = idx[:k + 1], idx[k + 1:]
        small, big = (left, right) if left.size < right.size else (right, left)
        too_long = (t[idx[-1]] - t[idx[0]]) > med * span_limit(idx.size)
        stray = (small.size <= max(1, idx.size // 100)
                 and d[k] > max(t[big[-1]] - t[big[0]], GAP_FACTOR * med))
        if not (too_long or stray):
            break
        if peel == _MAX_PEELS:
            raise ValueError(f"{series} time stamps cannot be trusted: after dropping "
                             f"{dropped} stray sample(s) they still span "
                             f"{(t[idx[-1]] - t[idx[0]]) * unit_scale:.6g} s for {idx.size} "
                             f"samples at a median step of {med * unit_scale:.4g} s")
        worst = max(worst, float(d[k]))
        drop, idx = small, big
        dropped += drop.size
        first = int(drop.min()) if first is None else min(first, int(drop.min()))
    if dropped:
        issues.append(ReaderIssue(
            "stray_time", series,
            f"{dropped} sample(s) with time stamps far from the rest (first at row {first}; "
            f"largest gap {worst * unit_scale:.4g} s), isolated beyond gaps longer than the "
            f"rest of the series (corrupt time stamps)", "dropped", dropped))
    return idx, issues


def clean_imu(path, time: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
              nan_action: str | None = None) -> tuple[np.ndarray, list[ReaderIssue]]:
    """The readers' shared IMU clean-up: rows to keep, in time order, and what was done.

    Drops rows with a non-finite time, rate or specific force (:func:`nan_rows`)
    or an impossible magnitude (:func:`implausible_rows`), then makes the time
    strictly increasing and bounded (:func:`clean_time`: sort, de-duplicate,
    drop stray time stamps, report gaps).

    Parameters
    ----------
    path : str or Path
        The file (for messages).
    time : ndarray, shape (n,)
        Time stamps (s).
    gyro, accel : ndarray, shape (n, 3)
        Angular rate (rad/s) and specific force (m/s^2).
    nan_action : str, optional
        Replaces the ``action`` of the NaN-row issue (default ``dropped``).

    Returns
    -------
    sel : ndarray of int
        Row indices to keep, in time order (at least 2).
    issues : list of ReaderIssue

    Raises
    ------
    ValueError
        Fewer than 2 valid samples remain, or the time stamps cannot be trusted.
    """
    good, issues = nan_rows("imu", time, gyro, accel)
    if issues and nan_action:
        i = issues[0]
        issues[0] = ReaderIssue(i.code, i.series, i.message, nan_action, i.count)
    sane, iss = implausible_rows(gyro, accel)
    issues += iss
    good &= sane
    if good.sum() < 2:
        raise ValueError(f"{path}: fewer than 2 rows with finite time, gyro and accel")
    try:
        idx, iss = clean_time(time[good], "imu")
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    issues += iss
    sel = np.flatnonzero(good)[idx]
    if sel.size < 2:
        raise ValueError(f"{path}: fewer than 2 valid IMU samples")
    return sel, issues


def nan_rows(series: str, *arrays: np.ndarray) -> tuple[np.ndarray, list[ReaderIssue]]:
    """Mask of rows where every array is finite, and an issue if some are not.

    Returns ``(good, issues)``; ``good`` has shape (n,), bool.  The caller drops
    the rows (IMU, GNSS) or keeps them as NaN (reference), and says so via the
    issue's ``action`` which is filled in here as ``dropped``.
    """
    good = np.ones(arrays[0].shape[0], dtype=bool)
    for a in arrays:
        a = np.asarray(a, dtype=float)
        good &= np.all(np.isfinite(a.reshape(a.shape[0], -1)), axis=1)
    issues = []
    if not good.all():
        nb = int((~good).sum())
        issues.append(ReaderIssue("nan_rows", series,
                                  f"{nb} sample(s) with NaN/inf values (first at row "
                                  f"{int(np.argmax(~good))})", "dropped", nb))
    return good, issues


#: Magnitudes no IMU produces (rad/s, m/s^2): a sample beyond them is corrupt.
MAX_RATE = 200.0
MAX_SPECIFIC_FORCE = 2000.0


def implausible_rows(gyro: np.ndarray, accel: np.ndarray) -> tuple[np.ndarray, list[ReaderIssue]]:
    """Mask of IMU rows with physically possible values, and an issue if some are not.

    A rate norm above ``MAX_RATE`` (200 rad/s) or a specific-force norm above
    ``MAX_SPECIFIC_FORCE`` (2000 m/s^2, ~200 g) marks a corrupt sample (e.g. a
    flipped exponent bit).  Such rows are dropped and reported.  Non-finite
    entries are left to :func:`nan_rows`.
    """
    g = np.where(np.isfinite(gyro), gyro, 0.0)    # non-finite rows: see nan_rows
    a = np.where(np.isfinite(accel), accel, 0.0)
    with np.errstate(over="ignore"):
        good = (np.linalg.norm(g, axis=1) <= MAX_RATE) & \
            (np.linalg.norm(a, axis=1) <= MAX_SPECIFIC_FORCE)
    issues = []
    if not good.all():
        nb = int((~good).sum())
        issues.append(ReaderIssue(
            "implausible_rows", "imu", f"{nb} sample(s) with |gyro| > {MAX_RATE:g} rad/s or "
            f"|accel| > {MAX_SPECIFIC_FORCE:g} m/s^2 (corrupt values), first at row "
            f"{int(np.argmax(~good))}", "dropped", nb))
    return good, issues


def static_mask(gyro: np.ndarray, accel: np.ndarray, rate_hz: float, window_s: float = 1.0,
                gyro_tol: float = 0.02, accel_tol: float = 0.15) -> np.ndarray:
    """Samples inside windows where the IMU is at rest.

    A window of ``window_s`` seconds is at rest when every sample's rate norm is
    below ``gyro_tol`` (rad/s, gyro bias included) and the specific-force norm
    stays within ``accel_tol`` (m/s^2) of the window median.  Shape (n,), bool.
    """
    n = gyro.shape[0]
    w = max(int(round(window_s * rate_hz)), 2)
    gn = np.linalg.norm(gyro, axis=1)
    an = np.linalg.norm(accel, axis=1)
    out = np.zeros(n, dtype=bool)
    for s in range(0, n - w + 1, max(w // 2, 1)):
        g, a = gn[s:s + w], an[s:s + w]
        if g.max() < gyro_tol and np.abs(a - np.median(a)).max() < accel_tol:
            out[s:s + w] = True
    return out
