"""Peer attitude libraries run on a :class:`~workbench.data.Recording`.

Each wrapper feeds one library with the units and sign conventions it expects and
returns the estimated gravity direction in the sensor frame, shape (n, 3), unit
vectors pointing *down* -- the quantity every recording's reference is converted
to, so :func:`workbench.evaluation.metrics.inclination_rms` scores any peer on any recording.

Conventions (all libraries are given the raw specific force, which at rest
points *up*; none of them needs the sensor axes to be FRD or z-up):

``vqf`` / ``vqf_offline`` / ``basicvqf`` (package ``vqf``)
    rad/s, m/s^2; ``quat6D`` is w-first sensor -> earth with earth z *up*
    (ENU-like): ``down = R(q)^T (0, 0, -1)``.  ``vqf`` and ``basicvqf`` are
    causal (real-time, batch ``updateBatch``); ``vqf_offline`` is the acausal
    ``offlineVQF`` (uses future samples; a reference, not a competitor).
``mahony`` / ``madgwick`` (package ``ahrs``)
    rad/s, m/s^2; quaternion w-first sensor -> earth with earth z along the
    at-rest specific force (up): ``down = R(q)^T (0, 0, -1)``.  Initialised by the
    library from the first accelerometer sample (``acc2q``).  Library default
    gains (Mahony ``k_P = 1``, ``k_I = 0.3``; Madgwick ``gain = 0.033``).
``complementary`` (package ``ahrs``)
    Euler roll/pitch from ``atan2(a_y, a_z)``, ``atan2(-a_x, hypot(a_y, a_z))``
    (z-up accelerometer convention) blended with integrated body rates:
    ``down = -(-sin(theta), sin(phi) cos(theta), cos(phi) cos(theta))``.  The
    library's default ``gain = 0.9`` is *per sample* (time constant 9 dt =
    0.03 s at 285 Hz, i.e. nearly the accelerometer vertical), so the gain is set
    from a time constant, ``gain = tau / (tau + dt)`` with ``tau = 1 s`` (the
    same 1 s as Mahony's default ``k_P = 1 1/s``).  Its Euler integration of
    body rates assumes a z-up sensor near level, so FRD recordings are fed in FLU
    axes ``(x, -y, -z)`` and the result mapped back; a sensor far from level
    (BROAD) meets the library's own limits.
``imufusion`` (package ``imufusion``, x-io Fusion)
    deg/s and g (``accel / 9.80665``), per-sample loop of
    ``update_no_magnetometer``; convention NED, so the quaternion is sensor ->
    NED-like earth and ``down = R(q)^T (0, 0, 1)``.  Settings are the Python
    binding's defaults (gain 0.5; gyroscope-range, acceleration-rejection and
    recovery features off).  Fusion's example configuration (rejection 10 deg,
    recovery 5 s) locks out the accelerometer under sustained acceleration and
    then drifts (inclination RMS 80 deg on NaveGo ``imu1``, 26 deg on BROAD 27);
    pass ``acceleration_rejection_deg``/``recovery_s`` to use it.

All peers assume a constant sample period ``1 / rec.rate_hz``; time gaps in the
recording (reported by the reader) are seen as one step.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field

import numpy as np

from workbench.data.recording import Recording, down_from_quaternion
from workbench.core.geometry import down_from_roll_pitch
from workbench.core.validate import choice, positive
from workbench.core.constants import G0

__all__ = ["PEERS", "NAV_PEERS", "ALL_PEERS", "PeerOutcome", "available", "run_peer",
           "run_peers"]

STANDARD_GRAVITY = G0

#: peer name -> Python package it needs.
PEERS = {
    "vqf": "vqf",
    "basicvqf": "vqf",
    "vqf_offline": "vqf",
    "mahony": "ahrs",
    "madgwick": "ahrs",
    "complementary": "ahrs",
    "imufusion": "imufusion",
}


#: Navigation peers: full INS/GNSS filters run at both levels by
#: :func:`workbench.evaluation.replay.replay` on recordings with GNSS
#: (:mod:`workbench.evaluation.peers.pyins`); name -> package.
#: ``pyins`` starts from the aircraft's own data; ``pyins_oracle`` is the diagnostic
#: started from the reference (``run_pyins(start="reference")``): the upper anchor,
#: shown apart, never a verdict.
NAV_PEERS = {"pyins": "pyins", "pyins_oracle": "pyins"}
#: Every peer name :func:`workbench.evaluation.replay.replay` accepts.
ALL_PEERS = (*PEERS, *NAV_PEERS)


def available() -> dict[str, str | None]:
    """Peer name -> None if its package imports, else the reason it does not."""
    out, cache = {}, {}
    for name, pkg in PEERS.items():
        if pkg not in cache:
            try:
                importlib.import_module(pkg)
                cache[pkg] = None
            except Exception as e:  # ImportError, or a broken binary wheel
                cache[pkg] = f"package '{pkg}' not importable ({type(e).__name__}: {e}); " \
                             f"install the 'peers' extra"
        out[name] = cache[pkg]
    return out


def _inputs(rec: Recording) -> tuple[np.ndarray, np.ndarray, float]:
    gyr = np.ascontiguousarray(rec.gyro, dtype=float)
    acc = np.ascontiguousarray(rec.accel, dtype=float)
    return gyr, acc, 1.0 / rec.rate_hz


def _vqf(rec: Recording, **params) -> np.ndarray:
    from vqf import VQF
    gyr, acc, dt = _inputs(rec)
    q = VQF(dt, **params).updateBatch(gyr, acc)["quat6D"]
    return down_from_quaternion(q, "ENU")


def _basicvqf(rec: Recording, **params) -> np.ndarray:
    from vqf import BasicVQF
    gyr, acc, dt = _inputs(rec)
    q = BasicVQF(dt, **params).updateBatch(gyr, acc)["quat6D"]
    return down_from_quaternion(q, "ENU")


def _vqf_offline(rec: Recording, **params) -> np.ndarray:
    from vqf import offlineVQF
    gyr, acc, dt = _inputs(rec)
    q = offlineVQF(gyr, acc, None, dt, params or None)["quat6D"]
    return down_from_quaternion(q, "ENU")


def _mahony(rec: Recording, **params) -> np.ndarray:
    from ahrs.filters import Mahony
    gyr, acc, dt = _inputs(rec)
    q = Mahony(gyr=gyr, acc=acc, frequency=1.0 / dt, **params).Q
    return down_from_quaternion(q, "ENU")


def _madgwick(rec: Recording, **params) -> np.ndarray:
    from ahrs.filters import Madgwick
    gyr, acc, dt = _inputs(rec)
    q = Madgwick(gyr=gyr, acc=acc, frequency=1.0 / dt, **params).Q
    return down_from_quaternion(q, "ENU")


def _complementary(rec: Recording, tau_s: float = 1.0, **params) -> np.ndarray:
    from ahrs.filters import Complementary
    gyr, acc, dt = _inputs(rec)
    tau = positive("complementary tau_s", tau_s)
    params.setdefault("gain", tau / (tau + dt))
    flip = np.array([1.0, -1.0, -1.0]) if rec.frd else np.ones(3)   # FRD -> FLU (z up)
    w = Complementary(gyr=gyr * flip, acc=acc * flip, frequency=1.0 / dt, **params).W
    return -down_from_roll_pitch(w[:, 0], w[:, 1]) * flip


def _imufusion(rec: Recording, gain: float = 0.5, gyroscope_range_deg_s: float = 0.0,
               acceleration_rejection_deg: float = 0.0, recovery_s: float = 0.0) -> np.ndarray:
    import imufusion
    gyr, acc, dt = _inputs(rec)
    ahrs = imufusion.Ahrs()
    s = imufusion.AhrsSettings()
    s.convention = imufusion.CONVENTION_NED
    s.gain = float(gain)
    s.gyroscope_range = float(gyroscope_range_deg_s)
    s.acceleration_rejection = float(acceleration_rejection_deg)
    s.magnetic_rejection = 0.0
    s.rejection_timeout = int(round(recovery_s / dt))
    s.sample_rate = 1.0 / dt
    ahrs.set_settings(s)
    g_deg = np.degrees(gyr)
    a_g = acc / STANDARD_GRAVITY
    q = np.empty((rec.n, 4))
    upd, getq = ahrs.update_no_magnetometer, ahrs.get_quaternion
    for k in range(rec.n):
        upd(g_deg[k], a_g[k])
        q[k] = getq()
    return down_from_quaternion(q, "NED")


_RUNNERS = {"vqf": _vqf, "basicvqf": _basicvqf, "vqf_offline": _vqf_offline, "mahony": _mahony,
            "madgwick": _madgwick, "complementary": _complementary, "imufusion": _imufusion}


def run_peer(name: str, rec: Recording, **params) -> np.ndarray:
    """Run one peer on ``rec``; return its gravity direction, shape (n, 3), unit, down.

    Parameters
    ----------
    name : str
        One of :data:`PEERS`.
    rec : Recording
        Constant-rate recording (``rec.rate_hz``).
    **params
        Library parameters overriding the defaults described in the module docstring.

    Raises
    ------
    ValueError
        Unknown peer (with suggestion) or its package missing.
    """
    choice("peer", name, PEERS)
    why = available()[name]
    if why is not None:
        raise ValueError(f"peer {name!r} unavailable: {why}")
    d = _RUNNERS[name](rec, **params)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@dataclass
class PeerOutcome:
    """Result of :func:`run_peers`.

    Attributes
    ----------
    down : dict
        Peer name -> gravity direction (n, 3) for every peer that ran.
    notes : dict
        Peer name -> why it is absent (package missing, or the error it raised).
    """

    down: dict[str, np.ndarray] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)


def run_peers(rec: Recording, names=None, params: dict | None = None) -> PeerOutcome:
    """Run every available peer (or ``names``) on ``rec``.

    Missing packages are not errors: the peer is absent from ``down`` and its
    reason is in ``notes``.  ``params`` maps a peer name to keyword overrides.
    """
    names = list(PEERS) if names is None else [choice("peer", n, PEERS) for n in names]
    params = params or {}
    avail = available()
    out = PeerOutcome()
    for n in names:
        if avail[n] is not None:
            out.notes[n] = avail[n]
            continue
        try:
            out.down[n] = run_peer(n, rec, **params.get(n, {}))
        except (ValueError, RuntimeError, FloatingPointError) as e:
            out.notes[n] = f"failed: {type(e).__name__}: {e}"
    return out
