"""Small pure helpers shared by the stream checks (SI units)."""

from __future__ import annotations

import numpy as np

__all__ = ["num", "median_period", "parabola"]


def num(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def median_period(t: np.ndarray) -> float:
    """Median sample period (s) of increasing time stamps ``t``; NaN with one sample."""
    return float(np.median(np.diff(t))) if t.size > 1 else float("nan")


def parabola(y_m: float, y_0: float, y_p: float) -> float:
    """Offset (in grid steps, within ±0.5) of the extremum of the parabola through 3 points."""
    den = y_m - 2.0 * y_0 + y_p
    if not np.isfinite(den) or den == 0.0:
        return 0.0
    return float(np.clip(0.5 * (y_m - y_p) / den, -0.5, 0.5))


