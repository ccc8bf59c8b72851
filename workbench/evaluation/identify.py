"""Noise identification of the user's own IMU from a static recording, written as a scenario.

Works on any :class:`workbench.data.Recording` (PX4, BROAD, NaveGo, CSV, ArduPilot):
only ``time``, ``gyro``, ``accel``, ``rate_hz`` and the descriptive fields are used.

1. :func:`rest_segments` finds the stretches at rest: windows of ``window_s`` in
   which the mean rate and the rate's spread are below ``gyro_tol`` and the
   specific-force norm stays within ``accel_tol`` of g (mean and spread), never
   across a time gap.
2. :func:`identify` computes the overlapping Allan deviation of each gyro and
   accelerometer axis on one segment (the longest, or ``segment``), fits white
   noise, bias instability, random walk and quantisation and the equivalent
   Gauss–Markov drift (:mod:`workbench.analysis.allan`), and says which terms
   the segment is too short to show.
3. :meth:`IdentifyResult.scenario` puts the figures into a scenario with the
   shipped scenario's keys and units; :meth:`IdentifyResult.scenario_toml`
   writes it, with the PSD convention of every conversion and the provenance.

PSD convention: two-sided, ``E[w(t)w(t')] = S δ(t − t')``.  The Allan
white-noise coefficient N (the −½ asymptote at τ = 1 s) gives ``S = N²``, the
scenario's ``noise_density_*``; a discrete σ at rate f is ``S = σ²/f``.
The scenario's ``bias_instability_*`` is the stationary σ of its Gauss–Markov
drift (:func:`workbench.models.errormodels.noise_model`), so the scenario gets
the fitted Gauss–Markov σ there and the fitted τ_c as ``bias_correlation_time_s``;
the Allan bias-instability figure B (flat floor / 0.664) is reported beside it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.analysis import allan
from workbench.data.recording import GAP_FACTOR, Recording
from workbench.core.validate import positive
from workbench.core.constants import G0
from workbench.scenario import Scenario, as_scenario, toml_text

__all__ = [
    "IdentifyResult",
    "MIN_REST_S",
    "NEEDS",
    "identify",
    "rest_segments",
    "parse_segment",
    "scenario_to_toml",
]

_DEG = math.pi / 180.0
_UG = 1e-6 * G0
#: Shortest rest (s) from which anything is fitted: white noise needs seconds.
MIN_REST_S = 10.0
#: The rest each parameter typically needs (for the "not identifiable" messages).
NEEDS = {"white": "10 s", "quantization": "10 s", "random_walk": "~10 min",
         "bias_instability": "hours", "gauss_markov": "hours"}
_AXES = ("x", "y", "z")

#: The rows of :meth:`IdentifyResult.table` (SI units in the names): triad -> name ->
#: (``"allan"``, Allan-model term) or (``"gm"``, Gauss–Markov attribute).
TABLE_ROWS = {
    "gyro": {"noise_density_rad_per_s_rthz": ("allan", "white"),
             "bias_instability_rad_per_s": ("allan", "bias_instability"),
             "rate_random_walk_rad_per_s_per_rts": ("allan", "random_walk"),
             "quantization_rad": ("allan", "quantization"),
             "gm_sigma_rad_per_s": ("gm", "gm_sigma"),
             "gm_tau_s": ("gm", "gm_tau")},
    "accel": {"noise_density_mps2_rthz": ("allan", "white"),
              "bias_instability_mps2": ("allan", "bias_instability"),
              "accel_random_walk_mps2_per_rts": ("allan", "random_walk"),
              "quantization_mps": ("allan", "quantization"),
              "gm_sigma_mps2": ("gm", "gm_sigma"),
              "gm_tau_s": ("gm", "gm_tau")},
}
#: Default shortest averaging time, in sample periods: below it the Allan curve shows the
#: anti-aliasing and logging low-pass filters (flat, not white), not the sensor's noise.
FIT_TAU_MIN_SAMPLES = 10


def rest_segments(rec: Recording, window_s: float = 1.0, gyro_tol: float = 0.05,
                  accel_tol: float = 0.5) -> list[tuple[int, int]]:
    """Index ranges ``[i0, i1)`` of the rest stretches of a recording, longest first.

    A window of ``window_s`` (s) is at rest when ``‖mean ω‖`` and the largest
    per-axis standard deviation of ω are below ``gyro_tol`` (rad/s; the bias is
    part of the mean), and ``| ‖mean f‖ − g |`` and the largest per-axis standard
    deviation of f are below ``accel_tol`` (m/s²).  Consecutive rest windows join
    unless a time gap (a step > ``GAP_FACTOR`` median steps) separates them.
    """
    positive("window_s", window_s)
    positive("gyro_tol", gyro_tol)
    positive("accel_tol", accel_tol)
    n = rec.n
    w = max(int(round(window_s * rec.rate_hz)), 2)
    k = n // w
    if k == 0:
        return []
    g = rec.gyro[:k * w].reshape(k, w, 3)
    a = rec.accel[:k * w].reshape(k, w, 3)
    rest = ((np.linalg.norm(g.mean(axis=1), axis=1) < gyro_tol)
            & (g.std(axis=1).max(axis=1) < gyro_tol)
            & (np.abs(np.linalg.norm(a.mean(axis=1), axis=1) - G0) < accel_tol)
            & (a.std(axis=1).max(axis=1) < accel_tol))
    dt = np.diff(rec.time)
    gap = np.zeros(n, dtype=bool)
    gap[1:] = dt > GAP_FACTOR * np.median(dt)
    gap_in = gap[:k * w].reshape(k, w)
    rest &= ~gap_in[:, 1:].any(axis=1)          # a gap inside a window: not usable
    out = []
    i = 0
    while i < k:
        if not rest[i]:
            i += 1
            continue
        j = i + 1
        while j < k and rest[j] and not gap_in[j, 0]:
            j += 1
        out.append((i * w, j * w))
        i = j
    return sorted(out, key=lambda s: s[0] - s[1])


def parse_segment(text: str) -> tuple[float, float]:
    """``"START:END"`` (s) → ``(start, end)``; ValueError naming the problem."""
    parts = str(text).split(":")
    if len(parts) != 2:
        raise ValueError(f"--segment must be START:END in seconds, got {text!r}")
    try:
        a, b = float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(f"--segment must be START:END in seconds, got {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"--segment must be finite, got {text!r}")
    return a, b


@dataclass(frozen=True)
class IdentifyResult:
    """Noise figures of one IMU identified on a rest segment (SI inside).

    Attributes
    ----------
    name, kind, path : str, str, str or None
        The recording.
    rate_hz : float
        Its sample rate.
    segment_s : (float, float)
        Rest segment used, on the recording's time axis (s).
    gyro, accel : tuple of 3 AllanFit
        Per-axis fits (rad/s-based, m/s²-based).
    not_identifiable : list of str
        One line per parameter the segment cannot show, with what it needs.
    warnings : list of str
    longest_rest_s : float
        Longest rest found in the recording (s).
    """

    name: str
    kind: str
    path: str | None
    rate_hz: float
    segment_s: tuple
    gyro: tuple
    accel: tuple
    not_identifiable: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    longest_rest_s: float = 0.0

    @property
    def duration_s(self) -> float:
        return float(self.segment_s[1] - self.segment_s[0])

    # -- per-axis values in display units ------------------------------------------
    def _vals(self, triad: str, term: str, scale: float) -> list:
        return [None if (v := f.value(term)) is None else v * scale
                for f in getattr(self, triad)]

    def _gm(self, triad: str, which: str, scale: float) -> list:
        return [None if getattr(f, which) is None else getattr(f, which) * scale
                for f in getattr(self, triad)]

    def to_dict(self) -> dict:
        """The ``identify --json`` document (units named in the keys, ``None`` = not identified)."""
        return {
            "name": self.name, "kind": self.kind, "rate_hz": self.rate_hz,
            "segment_s": list(self.segment_s),
            "gyro": {
                "noise_density_dps_rthz": self._vals("gyro", "white", 1 / _DEG),
                "angle_random_walk_deg_rth": self._vals("gyro", "white", 60 / _DEG),
                "bias_instability_dph": self._vals("gyro", "bias_instability", 3600 / _DEG),
                "rate_random_walk_dps_per_rts": self._vals("gyro", "random_walk", 1 / _DEG),
                "quantization_deg": self._vals("gyro", "quantization", 1 / _DEG),
                "gm_sigma_dps": self._gm("gyro", "gm_sigma", 1 / _DEG),
                "gm_tau_s": self._gm("gyro", "gm_tau", 1.0),
            },
            "accel": {
                "noise_density_ug_rthz": self._vals("accel", "white", 1 / _UG),
                "velocity_random_walk_mps_rth": self._vals("accel", "white", 60.0),
                "bias_instability_ug": self._vals("accel", "bias_instability", 1 / _UG),
                "accel_random_walk_ug_per_rts": self._vals("accel", "random_walk", 1 / _UG),
                "quantization_mps": self._vals("accel", "quantization", 1.0),
                "gm_sigma_ug": self._gm("accel", "gm_sigma", 1 / _UG),
                "gm_tau_s": self._gm("accel", "gm_tau", 1.0),
            },
            "intervals_68": self._intervals(),
            "not_identifiable": list(self.not_identifiable),
            "warnings": list(self.warnings),
            "longest_rest_s": self.longest_rest_s,
            "psd_convention": "two-sided: S = N**2 for a density N; Allan sigma^2(tau) = N**2/tau",
        }

    def _intervals(self) -> dict:
        out: dict = {}
        for triad, scale in (("gyro", {"white": 1 / _DEG, "bias_instability": 3600 / _DEG,
                                       "random_walk": 1 / _DEG, "quantization": 1 / _DEG}),
                             ("accel", {"white": 1 / _UG, "bias_instability": 1 / _UG,
                                        "random_walk": 1 / _UG, "quantization": 1.0})):
            out[triad] = {t: [None if t not in f.interval else
                              [f.interval[t][0] * s, f.interval[t][1] * s]
                              for f in getattr(self, triad)] for t, s in scale.items()}
        return out

    def table(self):
        """pandas DataFrame of the identified figures in SI: one row per figure
        (``gyro.noise_density_rad_per_s_rthz``, ...; :data:`TABLE_ROWS`), columns
        ``x``, ``y``, ``z``; NaN where a figure cannot be identified."""
        import pandas as pd

        rows = {}
        for triad, figures in TABLE_ROWS.items():
            for key, (kind, term) in figures.items():
                vals = (self._vals(triad, term, 1.0) if kind == "allan"
                        else self._gm(triad, term, 1.0))
                rows[f"{triad}.{key}"] = [np.nan if v is None else float(v) for v in vals]
        return pd.DataFrame.from_dict(rows, orient="index", columns=list(_AXES)) \
            .rename_axis("parameter")

    def plot(self):
        """Figure: Allan deviation per axis with the fitted asymptotes and the 68 % band."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
        for ax, triad, unit, scale in ((axes[0], "gyro", "°/h", 3600 / _DEG),
                                       (axes[1], "accel", "µg", 1 / _UG)):
            for i, f in enumerate(getattr(self, triad)):
                c = f.curve
                lo, hi = c.interval(0)
                line, = ax.loglog(c.tau, c.adev * scale, "o-", ms=3, lw=1, label=_AXES[i])
                ax.fill_between(c.tau, lo * scale, hi * scale, color=line.get_color(), alpha=0.2)
                ax.loglog(c.tau, f.model_adev() * scale, "-", color=line.get_color(), lw=0.6)
                t = c.tau
                if f.identified["white"]:
                    ax.loglog(t, f.coef["white"] / np.sqrt(t) * scale, ":", color="k", lw=0.6)
                if f.identified["bias_instability"]:
                    ax.loglog(t, np.full_like(t, allan.FLICKER_FACTOR * f.coef["bias_instability"])
                              * scale, "--", color="k", lw=0.6)
                if f.identified["random_walk"]:
                    ax.loglog(t, f.coef["random_walk"] * np.sqrt(t / 3) * scale, "-.", color="k",
                              lw=0.6)
            ax.set_xlabel("averaging time τ (s)")
            ax.set_ylabel(f"Allan deviation ({unit})")
            ax.set_title(f"{triad}", fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8)
        fig.suptitle(f"{self.name}: rest {self.segment_s[0]:.1f}–{self.segment_s[1]:.1f} s "
                     f"at {self.rate_hz:.4g} Hz; band 68 % interval; thin: fitted model; black: "
                     "asymptotes −½ white (:), 0 bias instability (--), +½ random walk (-.)",
                     fontsize=9)
        fig.tight_layout()
        return fig

    # -- scenario --------------------------------------------------------------------
    def scenario(self, base: Scenario | Mapping | None = None) -> tuple[Scenario, list[str]]:
        """The base scenario with the identified IMU figures, and the keys set.

        Per triad the scenario takes the quadratic mean over the identified axes
        (the mean PSD) of the noise density and of the Gauss–Markov σ, and the
        geometric mean of τ_c; a figure no axis shows keeps the base value.

        Parameters
        ----------
        base : Scenario, dict or None
            The scenario the identified figures replace keys of; ``None`` = the default.

        Returns
        -------
        scenario : Scenario
            A new, validated scenario.
        keys : list of str
            The flattened keys set.
        """
        sc = as_scenario(base).to_dict()
        setk: list[str] = []

        def qmean(vals):
            v = [x for x in vals if x is not None]
            return None if not v else float(math.sqrt(np.mean(np.square(v))))

        def gmean(vals):
            v = [x for x in vals if x is not None]
            return None if not v else float(math.exp(np.mean(np.log(v))))

        for triad, nk, bk, bscale, nscale in (
                ("gyro", "noise_density_dps_rthz", "bias_instability_dph", 3600 / _DEG, 1 / _DEG),
                ("accel", "noise_density_ug_rthz", "bias_instability_ug", 1 / _UG, 1 / _UG)):
            fits = getattr(self, triad)
            tab = sc["imu"][triad]
            n = qmean([f.value("white") for f in fits])
            if n is not None:
                tab[nk] = n * nscale
                setk.append(f"imu.{triad}.{nk}")
            s = qmean([f.gm_sigma for f in fits])
            t = gmean([f.gm_tau for f in fits])
            if s is not None and t is not None:
                tab[bk] = s * bscale
                tab["bias_correlation_time_s"] = t
                setk += [f"imu.{triad}.{bk}", f"imu.{triad}.bias_correlation_time_s"]
        sc["imu"]["rate_hz"] = float(self.rate_hz)
        setk.append("imu.rate_hz")
        if "provenance" in sc:
            rec_path = str(Path(self.path).resolve()) if self.path else ""
            sc["provenance"].update(source="identify", recording=rec_path,
                                    kind=self.kind, segment_s=[float(x) for x in self.segment_s])
        return Scenario(sc), setk

    def scenario_toml(self, base: Scenario | Mapping | None = None,
                      base_name: str = "the shipped scenario") -> str:
        """The scenario as TOML text, with the conventions and provenance in comments."""
        sc, setk = self.scenario(base)
        head = [
            f"# Scenario written by `workbench identify` from {self.path or self.name} "
            f"({self.kind}),",
            f"# rest segment {self.segment_s[0]:.3f}-{self.segment_s[1]:.3f} s "
            f"({self.duration_s:.1f} s at {self.rate_hz:.6g} Hz); other keys from {base_name}.",
            "# PSD convention: two-sided, E[w(t)w(t')] = S delta(t-t'); a density N is S = N**2.",
            "# noise_density_* = the Allan white-noise coefficient (sigma_A(tau) = N/sqrt(tau),",
            "#   read at tau = 1 s), quadratic mean over the identified axes: S = N**2 directly.",
            "# bias_instability_* = the stationary sigma of the fitted first-order Gauss-Markov",
            "#   drift db/dt = -b/tau + w, E[w w'] = (2 sigma**2/tau) delta, with",
            "#   tau = bias_correlation_time_s (the drift model of the scenario and the KFs).",
            "# Identified here: " + ", ".join(setk) + ".",
        ]
        for line in self.not_identifiable:
            head.append(f"# not identifiable: {line} (base value kept)")
        return scenario_to_toml(sc, head)


# ------------------------------------------------------------------------------ TOML writer
def scenario_to_toml(scenario: Scenario | Mapping, header: list[str] = ()) -> str:
    """A scenario as TOML text (tables, scalars, lists, lists of inline tables).

    The writer of :meth:`workbench.scenario.Scenario.to_toml`
    (:func:`workbench.scenario.toml_text`), with ``header`` comment lines first.
    """
    return toml_text(scenario, header)


# ------------------------------------------------------------------------------ identify
def _select(rec: Recording, segment, min_rest_s: float, **rest_kw):
    segs = rest_segments(rec, **rest_kw)
    longest = 0.0 if not segs else float(rec.time[segs[0][1] - 1] - rec.time[segs[0][0]])
    if segment is None:
        if not segs or longest < min_rest_s:
            where = "" if not segs else (f" ({rec.time[segs[0][0]]:.1f}-"
                                         f"{rec.time[segs[0][1] - 1]:.1f} s)")
            raise ValueError(
                f"{rec.name}: no rest segment long enough: white noise needs at least "
                f"{min_rest_s:g} s at rest, bias instability hours; the longest rest found is "
                f"{longest:.1f} s{where}")
        return segs[0], longest
    a, b = (float(x) for x in segment)
    t0, t1 = float(rec.time[0]), float(rec.time[-1])
    if not b > a:
        raise ValueError(f"segment {a:g}:{b:g} s is reversed or empty (END must exceed START)")
    if a < t0 - 1e-9 or b > t1 + 1.0 / rec.rate_hz + 1e-9:
        raise ValueError(f"segment {a:g}:{b:g} s lies outside the recording "
                         f"({t0:g}-{t1:g} s)")
    i0, i1 = int(np.searchsorted(rec.time, a)), int(np.searchsorted(rec.time, b, side="right"))
    if (i1 - i0) / rec.rate_hz < min_rest_s:
        raise ValueError(f"segment {a:g}:{b:g} s is {(i1 - i0) / rec.rate_hz:.1f} s long: "
                         f"white noise needs at least {min_rest_s:g} s")
    dt = np.diff(rec.time[i0:i1])
    if dt.size and np.any(dt > GAP_FACTOR * np.median(dt)):
        raise ValueError(f"segment {a:g}:{b:g} s contains a time gap; the Allan deviation needs "
                         "evenly spaced samples (choose a segment without gaps)")
    return (i0, i1), longest


def identify(rec: Recording | str | Path, segment: tuple[float, float] | None = None,
             tau_range: tuple[float | None, float | None] = (None, None),
             min_rest_s: float = MIN_REST_S, window_s: float = 1.0, gyro_tol: float = 0.05,
             accel_tol: float = 0.5, kind: str = "auto") -> IdentifyResult:
    """Identify the noise of a recording's gyros and accelerometers on a rest segment.

    Parameters
    ----------
    rec : Recording or path
        Any recording the readers produce, or a file for
        :func:`workbench.data.read_recording` (with ``kind``).
    segment : (start, end), optional
        Rest segment on the recording's time axis (s); default the longest rest found
        by :func:`rest_segments` (``window_s``, ``gyro_tol`` rad/s, ``accel_tol`` m/s²).
    tau_range : (min, max), optional
        Averaging times (s) to use; a minimum below one sample period or a maximum
        beyond a quarter of the segment is warned about.
    min_rest_s : float
        Shortest usable segment (s).

    Returns
    -------
    IdentifyResult

    Raises
    ------
    ValueError
        No rest segment of ``min_rest_s``; a segment outside the recording,
        reversed, too short or with a time gap.
    """
    if not isinstance(rec, Recording):
        from workbench.data import read_recording

        rec = read_recording(rec, kind=kind)
    (i0, i1), longest = _select(rec, segment, positive("min_rest_s", min_rest_s),
                                window_s=window_s, gyro_tol=gyro_tol, accel_tol=accel_tol)
    f = rec.rate_hz
    n = i1 - i0
    dur = n / f
    warn: list[str] = []
    lo, hi = tau_range
    if lo is not None and lo < 1.0 / f * (1 - 1e-9):
        warn.append(f"rate {f:.4g} Hz is too low for tau_min = {lo:g} s: the Allan deviation "
                    f"starts at one sample period, {1 / f:.4g} s")
    if hi is not None and hi > n // 4 / f * (1 + 1e-9):
        warn.append(f"segment of {dur:.1f} s is too short for tau_max = {hi:g} s: the curve stops "
                    f"at a quarter of it, {n // 4 / f:.4g} s")
    if f < 20.0:
        warn.append(f"rate {f:.4g} Hz: below 20 Hz the white-noise asymptote is seen only from "
                    f"tau = {1 / f:.3g} s and may mix with quantisation")
    if lo is None:     # the shortest τ show the sensor's and the logger's low-pass filters
        lo = FIT_TAU_MIN_SAMPLES / f
    taus = allan.default_taus(n, f, tau_range=(lo, hi))
    if taus.size < 3:
        raise ValueError(f"tau range {lo}:{hi} s leaves {taus.size} averaging time(s) on a "
                         f"{dur:.1f} s segment at {f:.4g} Hz (need 3)")
    fits = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for triad in ("gyro", "accel"):
            x = getattr(rec, triad)[i0:i1]
            fits[triad] = tuple(allan.fit_allan(allan.allan_deviation(x[:, k], f, taus))
                                for k in range(3))
    ni = []
    names = {"gyro": {"white": "noise_density_dps_rthz", "bias_instability": "bias_instability_dph",
                      "random_walk": "rate_random_walk_dps_per_rts"},
             "accel": {"white": "noise_density_ug_rthz", "bias_instability": "bias_instability_ug",
                       "random_walk": "accel_random_walk_ug_per_rts"}}
    for triad, keys in names.items():
        for term, key in keys.items():
            miss = [_AXES[k] for k, fit in enumerate(fits[triad]) if not fit.identified[term]]
            if miss and term == "white" and dur >= min_rest_s:
                ni.append(f"{triad}.{key} ({','.join(miss)}): not identifiable from this "
                          f"{dur:.0f} s rest: no tau range where white noise (slope -1/2) "
                          "dominates the Allan curve (a tone, filter or drift covers it)")
            elif miss:
                ni.append(f"{triad}.{key} ({','.join(miss)}): not identifiable from {dur:.0f} s "
                          f"at rest (needs {NEEDS[term]})")
        miss = [_AXES[k] for k, fit in enumerate(fits[triad]) if fit.gm_sigma is None]
        if miss:
            ni.append(f"{triad}.gm_sigma/gm_tau ({','.join(miss)}): not identifiable from "
                      f"{dur:.0f} s at rest (needs {NEEDS['gauss_markov']}: the drift's Allan "
                      "bump must lie inside the tau range)")
    return IdentifyResult(
        name=rec.name, kind=rec.kind, path=rec.path, rate_hz=f,
        segment_s=(float(rec.time[i0]), float(rec.time[i1 - 1] + 1.0 / f)),
        gyro=fits["gyro"], accel=fits["accel"], not_identifiable=ni, warnings=warn,
        longest_rest_s=longest)
