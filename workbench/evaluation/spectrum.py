"""Vibration spectra of a recording and the tilt noise they predict through each level-1 filter.

PSD convention (the package's): two-sided, ``E[w(t)w(t')] = S δ(t − t')``, so the
variance of a signal is ``∫_{−f_s/2}^{f_s/2} S(f) df``.  Welch's one-sided estimate
(:func:`scipy.signal.welch`) is ``2S`` on ``0 < f < f_s/2``; :func:`welch_two_sided`
halves it.

Accelerometer-vertical disturbance: the specific force minus gravity in the sensor
axes, ``a = f + g·d`` (``d`` the unit vector down: the recording's reference where it
has one, else the level-1 estimate; ``f = −g·d`` at rest).  Its part across gravity
tilts the AV by ``δ = (a − (a·d) d)/g`` (rad, small angles); the AV error of the
estimator ``x̂ = x_GV − F(p)(x_GV − x_AV)`` passes through ``F``, so the predicted
inclination variance of a filter at its T is

.. math::  \\sigma^2 = \\int_{-f_s/2}^{f_s/2} S_\\delta(f)\\,|F(j2\\pi f)|^2\\,df,
           \\qquad S_\\delta = \\sum_{i=1}^{3} S_{\\delta_i}

(the frequency-separation argument: the filter removes what lies above 1/T).  The
gyro-side error (bias drift through ``1 − F``) and the reference's own error are not
in it; the replayed RMS contains both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.signal

from workbench.data.recording import Recording
from workbench.core.constants import G0

__all__ = ["SpectrumResult", "spectrum", "welch_two_sided", "predicted_tilt_rms",
           "FILTER_ESTIMATORS", "vibration"]

#: Replay estimators that are one compensation filter F(p) at one T (no calibration/turn logic).
FILTER_ESTIMATORS = ("paper3", "aperiodic", "astatic3", "kf2")
#: Common accelerometer full-scale ranges (g) checked for saturation.
FULL_SCALES_G = (2.0, 4.0, 8.0, 16.0, 32.0)


def welch_two_sided(x: np.ndarray, rate_hz: float, nperseg: int = 1024):
    """Two-sided PSD ``S`` (unit²/Hz) on ``0 ≤ f ≤ f_s/2`` of each column of ``x``.

    Returns ``(f_hz (k,), S (k, m))`` with ``∫_{−f_s/2}^{f_s/2} S df = 2∫_0^{f_s/2} S df``
    = the variance.
    """
    x = np.asarray(x, dtype=float)
    nper = int(min(nperseg, x.shape[0]))
    f, p = scipy.signal.welch(x, fs=rate_hz, nperseg=nper, axis=0, detrend="constant")
    p = p / 2.0
    p[0] *= 2.0                           # DC and Nyquist bins are not doubled by welch
    if nper % 2 == 0:
        p[-1] *= 2.0
    return f, p


def predicted_tilt_rms(f_hz: np.ndarray, S: np.ndarray, filter_name: str, T: float) -> float:
    """``√(2∫_0^{f_s/2} S(f)|F(j2πf)|² df)`` (rad) for a two-sided PSD ``S`` (rad²/Hz).

    ``S`` is interpolated linearly onto a grid 50 times finer than ``1/(2πT)`` (|F|²
    changes on that scale, the Welch bins may not); the DC bin, biased by the
    detrending, takes the value of the first bin above it.
    """
    from workbench.models import filters

    f_hz = np.asarray(f_hz, dtype=float)
    S = np.array(S, dtype=float)
    if S.size > 1:
        S[0] = S[1]
    df = min(1.0 / (2 * np.pi * T) / 50.0, f_hz[1] - f_hz[0])
    ff = np.arange(0.0, f_hz[-1] + df / 2, df)
    Sf = np.interp(ff, f_hz, S)
    num, den = filters.coefficients(filter_name, T)
    _, h = scipy.signal.freqs(num, den, worN=2 * np.pi * ff)
    return float(np.sqrt(2.0 * np.trapezoid(Sf * np.abs(h) ** 2, ff)))


def vibration(rec: Recording, a_dist: np.ndarray) -> dict:
    """Peak and 99th-percentile disturbance, clipping counts and a range warning (SI)."""
    mag = np.linalg.norm(a_dist, axis=1)
    out = {"accel_peak_mps2": float(mag.max()), "accel_p99_mps2": float(np.percentile(mag, 99)),
           "accel_rms_mps2": float(np.sqrt(np.mean(mag**2))),
           "clipping": {"accel_samples": int(rec.accel_clipped.sum()),
                        "gyro_samples": int(rec.gyro_clipped.sum())},
           "warnings": []}
    c = out["clipping"]
    if c["accel_samples"] or c["gyro_samples"]:
        out["warnings"].append(f"the log flags clipping: {c['accel_samples']} accelerometer and "
                               f"{c['gyro_samples']} gyro samples")
    peak_axis = np.abs(rec.accel).max()
    for fs in FULL_SCALES_G:
        lim = fs * G0
        at = int(np.sum(np.abs(np.abs(rec.accel) - lim) <= 0.005 * lim))
        if at >= 3 and peak_axis <= lim * 1.005:
            out["warnings"].append(f"{at} accelerometer readings sit at ±{fs:g} g: vibration "
                                   "reaches the range (saturation)")
            break
    out["clean"] = not out["warnings"]
    return out


@dataclass
class SpectrumResult:
    """PSDs, predicted and replayed tilt noise, vibration diagnostics (SI)."""

    name: str
    kind: str
    rate_hz: float
    down_source: str
    f_hz: np.ndarray
    gyro_psd: np.ndarray
    tilt_psd: np.ndarray
    estimators: dict = field(default_factory=dict)
    vibration: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The ``spectrum --json`` document (degrees where named)."""
        return {
            "name": self.name, "kind": self.kind, "rate_hz": self.rate_hz,
            "down_source": self.down_source,
            "psd_convention": "two-sided: variance = integral over -fs/2..fs/2 of S df",
            "estimators": {k: {"T": v["T"],
                               "predicted_tilt_rms_deg": float(np.rad2deg(v["predicted_rad"])),
                               "replayed_tilt_rms_deg": v["replayed_deg"]}
                           for k, v in self.estimators.items()},
            "vibration": self.vibration,
            "psd": self._psd_summary(),
        }

    def _psd_summary(self, bins: int = 200) -> dict:
        """The PSDs at up to ``bins`` log-spaced frequencies (the JSON stays small)."""
        f = self.f_hz
        idx = np.unique(np.round(np.logspace(0, np.log10(f.size - 1), bins)).astype(int))
        return {"f_hz": f[idx], "gyro_rad2_s2_per_hz": self.gyro_psd[idx],
                "av_tilt_rad2_per_hz": self.tilt_psd[idx]}

    def plot(self):
        """Figure: gyro PSDs and the AV-tilt PSD with |F|² of each filter."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        f = self.f_hz[1:]
        for i, a in enumerate("xyz"):
            ax[0].loglog(f, self.gyro_psd[1:, i], lw=0.8, label=f"gyro {a}")
        ax[0].set_xlabel("f (Hz)")
        ax[0].set_ylabel("two-sided PSD ((rad/s)²/Hz)")
        ax[0].legend(fontsize=8)
        ax[1].loglog(f, self.tilt_psd[1:], "k", lw=0.8, label="AV tilt disturbance")
        ax[1].set_xlabel("f (Hz)")
        ax[1].set_ylabel("two-sided PSD (rad²/Hz)")
        ax[1].legend(fontsize=8)
        for a in ax:
            a.grid(True, which="both", alpha=0.3)
        fig.suptitle(f"{self.name}: spectra (Welch)", fontsize=10)
        fig.tight_layout()
        return fig


def spectrum(rec: Recording, estimators=FILTER_ESTIMATORS, replay_errors: bool = True,
             nperseg: int | None = None) -> SpectrumResult:
    """Welch PSDs of a recording and the predicted vs replayed tilt noise of each filter.

    Parameters
    ----------
    rec : Recording
        Any reader's output (evenly sampled; gaps are treated as one step).
    estimators : iterable of str
        Names among :data:`FILTER_ESTIMATORS`, with the replay's F and T for ``rec``.
    replay_errors : bool
        Run :func:`workbench.evaluation.replay.replay` for the measured inclination RMS
        (needs a reference; None otherwise).
    nperseg : int, optional
        Welch segment length; default the power of two nearest 32 s of samples
        (bins of ~0.03 Hz, fine enough for T of a few seconds), at most the record.
    """
    from workbench.evaluation import replay as rp
    from workbench.core.validate import choice

    names = [choice("spectrum estimator", e, FILTER_ESTIMATORS) for e in estimators]
    configs = rp.level1_configs(rec)
    d = rec.reference_down_imu
    source = "reference"
    if not np.all(np.isfinite(d)):
        est = rp.replay(rec, estimators=[rp.DEFAULT_ESTIMATOR], peers=None, level2=False,
                        budget=False).down[rp.DEFAULT_ESTIMATOR]
        if rec.reference is None:
            d, source = est, f"estimate ({rp.DEFAULT_ESTIMATOR})"
        else:
            bad = ~np.all(np.isfinite(d), axis=1)
            d = np.where(bad[:, None], est, d)
            source = f"reference, estimate ({rp.DEFAULT_ESTIMATOR}) where it has none"
    if nperseg is None:
        nperseg = int(2 ** round(np.log2(32.0 * rec.rate_hz)))
    nperseg = int(min(nperseg, rec.n))
    a = rec.accel + G0 * d
    across = a - np.sum(a * d, axis=1, keepdims=True) * d
    f, S_tilt = welch_two_sided(across / G0, rec.rate_hz, nperseg)
    S_tilt = S_tilt.sum(axis=1)
    _, S_gyro = welch_two_sided(rec.gyro, rec.rate_hz, nperseg)
    replayed: dict = {}
    if replay_errors and rec.reference is not None and rec.scored_mask.any():
        res = rp.replay(rec, estimators=names, peers=None, level2=False, budget=False)
        replayed = {k: v["rms_inclination_deg"] for k, v in res.estimators.items()}
    out = {}
    for k in names:
        cfg = configs[k]
        out[k] = {"T": float(cfg.T), "filter": getattr(cfg.filter, "name", cfg.filter),
                  "predicted_rad": predicted_tilt_rms(f, S_tilt, cfg.filter, cfg.T),
                  "replayed_deg": replayed.get(k)}
    return SpectrumResult(name=rec.name, kind=rec.kind, rate_hz=rec.rate_hz, down_source=source,
                          f_hz=f, gyro_psd=S_gyro, tilt_psd=S_tilt, estimators=out,
                          vibration=vibration(rec, a))
