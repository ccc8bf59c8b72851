"""BROAD benchmark HDF5 reader (``h5py``).

Datasets read: ``imu_gyr`` (n, 3) rad/s, ``imu_acc`` (n, 3) m/s^2 (specific
force), ``opt_quat`` (n, 4) w-first unit quaternion sensor -> ENU from optical
motion capture (NaN rows where the cameras lost the markers), ``movement`` (n,)
bool (the samples over which errors are scored), attribute ``sampling_rate`` (Hz).
``opt_pos`` (m, ENU) becomes the reference track (converted to NED: ``(y, x, -z)``).

The IMU keeps its own housing axes (z up when the sensor lies flat): it is *not*
rotated into FRD.  The reference is converted to the down vector in those axes,
``down = R(q)^T (0, 0, -1)``.  There is no time vector in the file:
``time = arange(n) / sampling_rate``.

Reference: D. Laidig, M. Caruso, A. Cereatti, T. Seel, "BROAD -- A Benchmark for
Robust Inertial Orientation Estimation", Data 6(7), 2021.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.data.recording import (
    ReaderIssue, Recording, Reference, Track, clean_imu,
)
from workbench.core.processes import reraise_interrupt

__all__ = ["read_broad"]

_REQUIRED = ("imu_gyr", "imu_acc", "opt_quat", "movement")


def _scalar(path: Path, value, what: str) -> float:
    """One real number from an HDF5 attribute, or a ValueError naming it."""
    a = np.asarray(value)
    if a.size != 1 or a.dtype.kind not in "iuf":
        raise ValueError(f"{path}: {what} must be one number, got dtype {a.dtype} shape "
                         f"{a.shape}")
    return float(a.ravel()[0])


def _numeric(path: Path, f, name: str, kinds: str = "iuf") -> np.ndarray:
    """Dataset ``name`` as float, or a ValueError naming it if its dtype is not numeric."""
    ds = f[name]
    if ds.dtype.kind not in kinds:
        raise ValueError(f"{path}: dataset {name} has dtype {ds.dtype}, expected a real "
                         f"number type")
    return np.asarray(ds[()], dtype=float)


def read_broad(path: str | Path) -> Recording:
    """Read one BROAD trial into a :class:`Recording`.

    Returns
    -------
    Recording
        ``kind='broad'``, ``rate_hz`` from the ``sampling_rate`` attribute,
        ``score`` = ``movement``, reference ``optical`` (NaN rows kept, not scored).

    Raises
    ------
    ValueError
        Missing/truncated/not-HDF5 file, missing dataset or attribute, wrong shapes.
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    try:
        with h5py.File(path, "r") as f:
            missing = [k for k in _REQUIRED if k not in f]
            if missing:
                raise ValueError(f"{path}: dataset(s) {', '.join(missing)} missing "
                                 f"(present: {', '.join(sorted(f.keys())) or 'none'})")
            if "sampling_rate" not in f.attrs:
                raise ValueError(f"{path}: attribute 'sampling_rate' missing")
            rate = _scalar(path, f.attrs["sampling_rate"], "attribute sampling_rate")
            gyr, acc, quat = (_numeric(path, f, k) for k in ("imu_gyr", "imu_acc", "opt_quat"))
            move = _numeric(path, f, "movement", "biuf").astype(bool).ravel()
            pos = _numeric(path, f, "opt_pos") if "opt_pos" in f else None
            # the 'info' text attribute is not read: it is a variable-length string in
            # the global heap, and libhdf5 loops forever on a damaged heap (found by the
            # fuzzer; a hang in C cannot be interrupted)
    except ValueError:
        raise
    except Exception as e:  # h5py raises OSError/KeyError/RuntimeError on damaged files
        reraise_interrupt(e)
        raise ValueError(f"{path}: not a readable HDF5 file ({type(e).__name__}: {e})") from None

    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"{path}: sampling_rate must be positive, got {rate!r}")
    n = gyr.shape[0] if gyr.ndim == 2 else -1
    for name, a, tail in (("imu_gyr", gyr, (3,)), ("imu_acc", acc, (3,)),
                          ("opt_quat", quat, (4,))):
        if a.ndim != 2 or a.shape[1:] != tail or a.shape[0] != n:
            raise ValueError(f"{path}: dataset {name} has shape {a.shape}, expected "
                             f"({max(n, 0)}, {tail[0]})")
    if move.shape != (n,):
        raise ValueError(f"{path}: dataset movement has shape {move.shape}, expected ({n},)")
    if pos is not None and pos.shape != (n, 3):
        pos = None

    issues: list[ReaderIssue] = []
    time_all = np.arange(n) / rate
    good, iss = clean_imu(path, time_all, gyr, acc,
                          nan_action="dropped (the time vector keeps the gap)")
    issues += iss
    nq = np.linalg.norm(quat, axis=1)
    qnan = ~np.isfinite(nq)
    if qnan.any():
        issues.append(ReaderIssue(
            "reference_gap", "reference",
            f"optical reference missing (NaN) on {int(qnan.sum())} of {n} samples, "
            f"{int((qnan & move).sum())} of them inside 'movement'",
            "kept as NaN: those samples are not scored", int(qnan.sum())))
    off = ~qnan & (np.abs(nq - 1.0) > 1e-3)
    if off.any():
        issues.append(ReaderIssue("reference_norm", "reference",
                                  f"{int(off.sum())} quaternion(s) off unit norm by > 1e-3",
                                  "normalised", int(off.sum())))
    down = np.full((n, 3), np.nan)
    w, x, y, z = (quat[~qnan] / nq[~qnan, None]).T
    down[~qnan] = -np.stack([2 * (x * z - w * y), 2 * (y * z + w * x),
                             w * w - x * x - y * y + z * z], axis=1)
    track = None
    if pos is not None:
        track = Track(time=time_all, position_ned=np.stack([pos[:, 1], pos[:, 0], -pos[:, 2]], 1))
    ref = Reference(source="optical", time=time_all, down=down, quaternion=quat,
                    earth_frame="ENU", track=track)
    rec = Recording(
        name=path.stem, kind="broad", path=str(path), time=time_all[good], gyro=gyr[good],
        accel=acc[good], rate_hz=rate,
        sensor_frame="BROAD IMU housing axes (myon aktos-t; z up when lying flat; not FRD)",
        frd=False, reference=ref, score=move[good], issues=tuple(issues),
        metadata={"movement_samples": int(move.sum())})
    return rec
