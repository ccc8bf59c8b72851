"""Figures of the analytic error budgets (returned, never shown).

Used by the design-review report and the notebooks, so that no plotting logic
lives in notebook cells.
"""

from __future__ import annotations

import math

import matplotlib.figure
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["variance_shares", "total_rms", "variance_share_figure"]


def total_rms(contrib: dict) -> float | None:
    """RMS of independent contributions, ``√(Σ c_i²)``; ``None`` if any is unbounded (None/inf).

    Parameters
    ----------
    contrib : dict
        source -> RMS (any unit) or ``None`` for unbounded.
    """
    vals = list(contrib.values())
    if any(v is None or not math.isfinite(v) for v in vals):
        return None
    return float(math.sqrt(sum(v * v for v in vals)))


def variance_shares(contrib: dict) -> dict:
    """Share of each independent source in the total variance, ``c_i² / Σ_j c_j²``.

    Parameters
    ----------
    contrib : dict
        source -> RMS contribution (any unit) or ``None`` for unbounded.

    Returns
    -------
    dict
        source -> share in [0, 1]; every share is ``None`` if any contribution is
        unbounded (the total is then infinite), and 0 if the total is zero.
    """
    tot = total_rms(contrib)
    if tot is None:
        return {s: None for s in contrib}
    if tot == 0.0:
        return {s: 0.0 for s in contrib}
    return {s: float(v * v / tot**2) for s, v in contrib.items()}


def variance_share_figure(panels: dict, title: str = "") -> "matplotlib.figure.Figure":
    """Horizontal 100 %-stacked bars of the variance share of each noise source.

    Each bar is one estimator; its segments are :func:`variance_shares` of the
    estimator's contributions and the total RMS is written at the bar's end
    (estimators whose error is unbounded get the label "unbounded" and no bar).
    Shares rather than absolute variances keep estimators whose RMS differ by
    orders of magnitude readable on one axis.

    Parameters
    ----------
    panels : dict
        panel title -> ``(unit, {estimator label: {source: RMS or None}})``;
        every estimator of a panel must have the same sources.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    n = len(panels)
    if n == 0:
        raise ValueError("variance_share_figure needs at least one panel")
    height = sum(0.45 * len(v[1]) + 1.1 for v in panels.values()) + 0.6
    fig, axes = plt.subplots(n, 1, figsize=(7.5, height), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (ptitle, (unit, ests)) in zip(axes[:, 0], panels.items(), strict=True):
        labels = list(ests)
        sources = list(next(iter(ests.values()))) if ests else []
        y = np.arange(len(labels))[::-1]
        left = np.zeros(len(labels))
        for k, src in enumerate(sources):
            w = np.array([(variance_shares(ests[lab])[src] or 0.0) for lab in labels])
            ax.barh(y, 100 * w, left=100 * left, color=colors[k % len(colors)],
                    label=src.replace("_", " "), height=0.6)
            left += w
        for yi, lab in zip(y, labels, strict=True):
            tot = total_rms(ests[lab])
            text = "unbounded" if tot is None else f"RMS {tot:.3g} {unit}"
            ax.text(101, yi, text, va="center", fontsize=8)
        ax.set_yticks(y)
        ax.set_yticklabels(labels, fontsize=8)
        ax.set_xlim(0, 135)
        ax.set_xticks([0, 25, 50, 75, 100])
        ax.set_xlabel("share of the error variance (%)")
        ax.set_title(ptitle, fontsize=10)
        ax.grid(True, axis="x", alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=max(1, len(labels)), fontsize=8,
               frameon=False)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0.0, 0.5 / height, 1.0, 1.0))
    return fig
