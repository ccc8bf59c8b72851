"""Physical constants and the WGS-84 normal gravity, defined once for the whole package.

SI units: m, s, rad.
"""

from __future__ import annotations

import math

__all__ = ["G0", "WGS84_A", "WGS84_E2", "EARTH_RATE", "normal_gravity"]

#: Standard gravity (m/s²), positive down in NED.
G0 = 9.80665
#: WGS-84 semi-major axis (m) and first eccentricity squared.
WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3
#: Earth rotation rate (rad/s, WGS-84).
EARTH_RATE = 7.292115e-5


def normal_gravity(lat: float, h: float) -> float:
    """WGS-84 normal gravity (m/s²) at geodetic latitude ``lat`` (rad), height ``h`` (m).

    Somigliana ``γ = γ_e(1 + k sin²φ)/√(1 − e² sin²φ)`` with the free-air term
    ``−3.086e-6 h``.
    """
    s2 = math.sin(lat) ** 2
    return 9.7803253359 * (1 + 0.00193185265241 * s2) / math.sqrt(
        1 - 0.00669437999013 * s2) - 3.086e-6 * h
