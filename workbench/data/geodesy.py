"""Local NED back to WGS-84 geodetic coordinates (the inverse of
:func:`workbench.data.recording.geodetic_to_ned`)."""

from __future__ import annotations

import numpy as np

from workbench.core.constants import WGS84_A, WGS84_E2

__all__ = ["ned_to_geodetic"]


def ned_to_geodetic(p_ned: np.ndarray, origin: tuple) -> tuple[np.ndarray, np.ndarray,
                                                                np.ndarray]:
    """Local tangent-plane NED (m) about ``origin`` -> WGS-84 latitude, longitude (rad),
    height (m).

    ``r_ecef = r_ecef(origin) + C_neᵀ p_ned``, then the geodetic coordinates by
    Bowring's iteration ``φ = atan2(z + e'² b sin³u, ρ − e² a cos³u)`` (three passes:
    sub-millimetre at any aircraft height).  ``p_ned`` shape (n, 3); NaN rows stay NaN.
    """
    p = np.asarray(p_ned, float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"p_ned must have shape (n, 3), got {p.shape}")
    lat0, lon0, h0 = (float(v) for v in origin)
    a, e2 = WGS84_A, WGS84_E2
    sl, cl, so, co = np.sin(lat0), np.cos(lat0), np.sin(lon0), np.cos(lon0)
    c_ne = np.array([[-sl * co, -sl * so, cl], [-so, co, 0.0], [-cl * co, -cl * so, -sl]])
    n0 = a / np.sqrt(1.0 - e2 * sl ** 2)
    r0 = np.array([(n0 + h0) * cl * co, (n0 + h0) * cl * so, (n0 * (1.0 - e2) + h0) * sl])
    r = r0 + p @ c_ne
    x, y, z = r[:, 0], r[:, 1], r[:, 2]
    lon = np.arctan2(y, x)
    rho = np.hypot(x, y)
    b = a * np.sqrt(1.0 - e2)
    ep2 = e2 / (1.0 - e2)
    lat = np.arctan2(z, rho * (1.0 - e2))
    for _ in range(3):
        u = np.arctan2(b * np.sin(lat), a * np.cos(lat))
        lat = np.arctan2(z + ep2 * b * np.sin(u) ** 3, rho - e2 * a * np.cos(u) ** 3)
    n = a / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
    h = np.where(np.abs(np.cos(lat)) > 1e-9, rho / np.cos(lat) - n, np.abs(z) - b)
    return lat, lon, h
