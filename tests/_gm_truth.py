"""Seeded samples of the level-2 design model with Gauss–Markov GNSS errors (test helper).

Truth ``x = [ΔX, ΔV, Δa]`` of ``ΔẊ = ΔV, ΔV̇ = Δa, Δȧ = ξ`` (``E[ξξ'] = S_a δ``)
sampled exactly at ``dt``; measurements ``z = [ΔX, ΔV] − ζ − g`` with white ``ζ``
(two-sided intensities ``R_x``, ``R_v``: σ² = R/dt per sample) and first-order
Gauss–Markov errors ``g`` (stationary σ, correlation time τ), started stationary.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.models import level2 as l2t


def truth_and_measurements(e, runs: int, m: int, dt: float, rng: np.random.Generator):
    """``(x, z)``: truth (runs, m, 3) and measurements (runs, m, 2) for the errors ``e``
    (:class:`workbench.analysis.gnss_errors.GnssErrors`)."""
    Phi, Q = l2t.design_model_discrete(dt, e.S_a)
    w = rng.standard_normal((runs, m, 3)) @ np.linalg.cholesky(Q).T
    x = np.zeros((runs, m, 3))
    for k in range(1, m):
        x[:, k] = x[:, k - 1] @ Phi.T + w[:, k]
    gm = np.empty((runs, m, 2))
    for j, (s, tau) in enumerate(((e.sigma_gx, e.tau_gx), (e.sigma_gv, e.tau_gv))):
        phi = math.exp(-dt / tau)
        u = rng.standard_normal((runs, m)) * s
        u[:, 1:] *= math.sqrt(1 - phi**2)
        g = np.empty((runs, m))
        g[:, 0] = u[:, 0]
        for k in range(1, m):
            g[:, k] = phi * g[:, k - 1] + u[:, k]
        gm[..., j] = g
    zeta = rng.standard_normal((runs, m, 2)) * np.sqrt([e.R_x / dt, e.R_v / dt])
    return x, x[..., :2] - zeta - gm
