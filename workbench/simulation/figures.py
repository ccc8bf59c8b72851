"""Figures of the paper's experiments, reproduced (Fig. 2, Fig. 3, Fig. 5, autonomy).

Each function takes the result of :func:`workbench.simulation.montecarlo.simulate_level1`
or :func:`~workbench.simulation.montecarlo_level2.simulate_level2` computed with
``keep_traces=True`` and returns a Matplotlib figure (never shown).  Angles are
displayed in degrees, time in seconds.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["fig2_level1", "fig3_calibration", "fig5_level2", "autonomy_figure",
           "mission_prediction_figure"]


#: Points drawn per curve: time series are thinned to about this many (by striding), which
#: keeps the vector figures small; the statistics are computed on every sample.
MAX_POINTS = 4000


def _stride(n: int) -> slice:
    return slice(None, None, max(1, n // MAX_POINTS))


def _traces(result: dict) -> dict:
    if "traces" not in result:
        raise ValueError("the result has no traces: run the simulation with keep_traces=True")
    return result["traces"]


def _shade(ax, t, mask, label=None):
    if mask is None or not np.any(mask):
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for i, (a, b) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color="0.9", zorder=0,
                   label=label if i == 0 else None)


def fig2_level1(result: dict, names=("gv", "av", "aperiodic", "paper3", "astatic3", "kf2")):
    """Fig. 2 analogue: roll and pitch error of the GV, the AV and each compensation filter.

    Plotted is the RMS over the Monte Carlo runs at each instant (deg, log scale),
    turns shaded.
    """
    tr = _traces(result)
    t = tr["time"]
    k = _stride(t.size)
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    for ax, key in zip(axes, ("roll", "pitch"), strict=True):
        _shade(ax, t, tr["turning"], "turning")
        for name in names:
            ax.semilogy(t[k], np.degrees(tr[key][name]["rms"][k]) + 1e-6, lw=0.8, label=name)
        ax.set_ylabel(f"{key} error RMS (deg)")
        ax.set_ylim(1e-3, 100)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_title(f"Level 1: GV, AV and compensation filters ({result['runs']} runs, "
                      f"seed {result['seed']})")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(fontsize=7, ncol=4, loc="upper left")
    fig.tight_layout()
    return fig


def fig3_calibration(result: dict):
    """Fig. 3 analogue: error with and without in-flight calibration, and the bias estimates.

    Top: roll error RMS of ``paper3`` (no calibration, no turn disconnection) and
    ``paper3_calibrated``; bottom: the first run's gyro-bias estimates against the
    simulated biases (x and y axes, deg/s).
    """
    tr = _traces(result)
    t = tr["time"]
    k = _stride(t.size)
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    _shade(axes[0], t, tr["turning"], "turning")
    for name in ("paper3", "paper3_calibrated"):
        axes[0].semilogy(t[k], np.degrees(tr["roll"][name]["rms"][k]) + 1e-6, lw=0.8,
                         label=name)
    axes[0].set_ylabel("roll error RMS (deg)")
    axes[0].set_ylim(1e-3, 100)
    axes[0].legend(fontsize=8)
    axes[0].grid(True, which="both", alpha=0.3)
    _shade(axes[1], t, tr["bias_turning"], "AV disconnected")
    for i, c in zip(range(2), ("C0", "C1"), strict=True):
        axes[1].plot(t[k], np.degrees(tr["bias_true"][k, i]), c, lw=1.5, alpha=0.5,
                     label=f"true bias {'xy'[i]}")
        axes[1].plot(t[k], np.degrees(tr["bias_est"][k, i]), c, lw=0.8, ls="--",
                     label=f"estimate {'xy'[i]}")
    lim = 4 * np.degrees(np.max(np.abs(tr["bias_true"][:, :2]))) + 1e-3
    axes[1].set_ylim(-lim, lim)
    axes[1].set_ylabel("gyro bias (deg/s)")
    axes[1].set_xlabel("time (s)")
    axes[1].legend(fontsize=7, ncol=3)
    axes[1].grid(True, alpha=0.3)
    axes[0].set_title("Level 1 with in-flight calibration and GV correction")
    fig.tight_layout()
    return fig


def fig5_level2(result: dict, names=("kf_full", "kf_reduced", "kf_reduced_optimal", "mc",
                                     "mc_tuned")):
    """Fig. 5 analogue: estimation of the INS coordinate error, cascade vs Kalman filters.

    Top: the first run's north-position INS error ΔX, the GNSS difference Z1 and
    each estimate over a 60 s window of the stationary leg; bottom: the RMS
    estimation error over runs (m) along the flight.
    """
    tr = _traces(result)
    t = tr["time"]
    fr = tr["first_run"]
    st = tr["stationary"]
    t0 = t[st][0] + 0.4 * (t[st][-1] - t[st][0])
    w = (t >= t0) & (t <= t0 + 60)
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6.5))
    axes[0].plot(t[w], fr["Z1"][w] - fr["dX"][w], ".", ms=2, color="0.6",
                 label="Z1 − ΔX (GNSS noise)")
    for name in names:
        if name in fr["est"]:
            axes[0].plot(t[w], fr["est"][name][w] - fr["dX"][w], lw=1, label=name)
    axes[0].set_ylabel("estimate − ΔX (m)")
    axes[0].set_xlabel("time (s)")
    axes[0].legend(fontsize=7, ncol=3)
    axes[0].grid(True, alpha=0.3)
    _shade(axes[1], t, st, "stationary leg")
    for name in names:
        if name in tr["x"]:
            axes[1].semilogy(t, tr["x"][name]["rms"] + 1e-6, lw=0.8, label=name)
    axes[1].set_ylim(1e-2, 1e3)
    axes[1].set_ylabel("position-error estimate RMS (m)")
    axes[1].set_xlabel("time (s)")
    axes[1].legend(fontsize=7, ncol=3)
    axes[1].grid(True, which="both", alpha=0.3)
    axes[0].set_title(f"Level 2: INS error estimation ({result['runs']} runs)")
    fig.tight_layout()
    return fig


def autonomy_figure(result: dict):
    """Horizontal error during the GNSS outages (RMS over runs), calibrated vs uncalibrated."""
    tr = _traces(result)
    curves = tr["outage_curves"]
    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    for (est, variant), (tt, e) in curves.items():
        ax.semilogy(tt, e + 1e-3, lw=1, ls="-" if variant == "calibrated" else "--",
                    label=f"{est}, {variant}")
    ax.axhline(result["outage"]["threshold_m"], color="k", lw=0.8, ls=":", label="threshold")
    ax.set_xlabel("time since GNSS loss (s)")
    ax.set_ylabel("horizontal error RMS (m)")
    ax.set_title(f"GNSS outage of {result['outage']['duration_s']:g} s from "
                 f"{result['outage']['start_s']:g} s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def mission_prediction_figure(result: dict,
                              panels=(("kf2", "pitch"), ("paper3_calibrated", "roll"))):
    """Level-1 mission prediction (mean ± σ band) over the Monte Carlo mean ± σ, per panel
    ``(estimator, axis)``; the scored stationary leg and the turns are shaded."""
    from workbench.simulation.prediction import band_figure

    tr = _traces(result)
    pred = tr.get("prediction", {})
    panels = [p for p in panels if p[0] in pred]
    if not panels:
        raise ValueError("the result has no mission prediction (ideal sensors?)")
    fig = plt.figure(figsize=(9, 3.2 * len(panels)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True))
    t = tr["time"]
    for ax, (name, axis) in zip(axes, panels, strict=True):
        p = pred[name][axis]
        env = tr[axis][name]
        first = tr["first_run"].get(name)
        errs = {"mean": np.degrees(env["mean"]), "std": np.degrees(env["std"]),
                "first": None if first is None else np.degrees(first[0 if axis == "roll" else 1])}
        _shade(ax, t, tr["stationary"], "stationary leg")
        band_figure(t, np.degrees(p["mean"]), np.degrees(np.degrees(p["var"])), errs,
                    turning=tr["turning"], label=f"{name} {axis} error (deg)", ax=ax)
    axes[0].set_title(f"Mission prediction vs Monte Carlo ({result['runs']} runs)", fontsize=9)
    return fig
