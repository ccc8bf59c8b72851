"""Error models of the two estimation levels and the default noise intensities.

Level 1 (one tilt axis, roll or pitch)
--------------------------------------
Angle ``θ`` and gyro bias ``b``::

    θ̇ = ω_gyro − b − n_g,        ḃ = n_b           (Kalman design model)
    θ_AV = θ + n_a                                   (accelerometer vertical)

``n_g`` is the gyro white rate noise (S_g, rad²/s), ``n_b`` the bias drive
(S_b, rad²/s³), ``n_a`` the white AV angle noise (S_av, rad²·s).  In error
terms the gyro vertical ``θ_GV = ∫ω_gyro`` has the error ``ξ1 = θ_GV − θ`` with
``ξ̇1 = b + n_g``; the truth model of the covariance analysis lets the drift be
a random walk (``ḃ = n_b``) or, as the scenario's datasheet figures describe it,
a first-order Gauss–Markov process ``ḃ = −b/τ + n_b`` whose stationary standard
deviation ``σ_b`` (the Allan bias instability) fixes ``S_b = 2σ_b²/τ``.  The same
``S_b`` is the random-walk intensity of the Kalman design model: over times
short against ``τ`` both processes grow alike.

Level 2 (one horizontal channel)
--------------------------------
INS coordinate, velocity and acceleration errors::

    ΔẊ = ΔV,   ΔV̇ = Δa,   Δȧ = ξ,    E[ξ(t)ξ(t')] = S_a δ(t − t')
    Z1 = X_INS − X_SNS = ΔX − ζx,     Z2 = V_INS − V_SNS = ΔV − ζv

with white GNSS noises of intensities ``R_x`` (m²·s) and ``R_v`` (m²/s).

Noise intensities (the package convention, :mod:`workbench`)
-------------------------------------------------------------
Two-sided PSD ``S`` with ``E[w(t)w(t')] = S δ(t − t')``: a datasheet noise
density ``N`` (unit/√Hz) gives ``S = N²``; a discrete white sequence of
standard deviation ``σ`` at rate ``f`` gives ``S = σ²/f``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np

from workbench.core.validate import choice, nonnegative, positive
from workbench.core.constants import G0
from workbench.scenario import Scenario, as_scenario

__all__ = [
    "G0",
    "DEG",
    "Level1Noise",
    "Level2Noise",
    "NoiseModel",
    "noise_model",
    "compute_noise_model",
    "level1_design_matrices",
    "level1_truth",
    "level2_matrices",
    "level2_truth",
    "TruthModel",
    "BIAS_MODELS",
]

#: One degree in radians.
DEG = math.pi / 180.0
#: Truth models of the level-1 gyro drift.
BIAS_MODELS = ("gauss_markov", "random_walk")


@dataclass(frozen=True)
class Level1Noise:
    """Level-1 (single tilt axis) noise intensities, SI.

    Attributes
    ----------
    S_g : float
        Gyro white rate noise, rad²/s (``S = N²`` for a density N in rad/s/√Hz).
    S_b : float
        Gyro bias drift drive, rad²/s³ (``S_b = 2σ_b²/τ``).
    S_av : float
        AV angle white noise, rad²·s (``S = (N_acc/g)²``, N_acc in m/s²/√Hz).
    tau_b : float
        Correlation time of the Gauss–Markov drift, s.
    sigma_b0 : float
        1-σ residual turn-on gyro bias (a random constant), rad/s.
    bias_model : str
        ``"gauss_markov"`` or ``"random_walk"``: truth model of the drift.
    """

    S_g: float
    S_b: float
    S_av: float
    tau_b: float = math.inf
    sigma_b0: float = 0.0
    bias_model: str = "random_walk"

    def __post_init__(self):
        positive("S_g", self.S_g)
        nonnegative("S_b", self.S_b)
        positive("S_av", self.S_av)
        nonnegative("sigma_b0", self.sigma_b0)
        choice("bias_model", self.bias_model, BIAS_MODELS)
        if self.bias_model == "gauss_markov":
            positive("tau_b", self.tau_b)


@dataclass(frozen=True)
class Level2Noise:
    """Level-2 (one horizontal channel) noise intensities, SI.

    Attributes
    ----------
    S_a : float
        Drive of the INS acceleration error, m²/s⁵.
    R_x : float
        GNSS position noise, m²·s (``σ_x²/f``).
    R_v : float
        GNSS velocity noise, m²/s (``σ_v²/f``).
    """

    S_a: float
    R_x: float
    R_v: float

    def __post_init__(self):
        positive("S_a", self.S_a)
        positive("R_x", self.R_x)
        positive("R_v", self.R_v)


@dataclass(frozen=True)
class NoiseModel:
    """Both levels' noise intensities plus the provenance of each number."""

    level1: Level1Noise
    level2: Level2Noise

    def as_dict(self) -> dict:
        return {"level1": asdict(self.level1), "level2": asdict(self.level2)}


def noise_model(scenario: Scenario | Mapping) -> NoiseModel:
    """SI noise intensities of a scenario, computed once per :class:`~workbench.scenario.Scenario`.

    A plain dict is validated into a Scenario first (:func:`workbench.scenario.as_scenario`);
    the value of :func:`compute_noise_model` is kept in the Scenario
    (:meth:`~workbench.scenario.Scenario.cached`), so it is computed once per scenario.

    Returns
    -------
    NoiseModel
    """
    return as_scenario(scenario).cached("noise_model", compute_noise_model)


def compute_noise_model(scenario: Scenario) -> NoiseModel:
    """SI noise intensities from a scenario (:func:`workbench.scenario.load_scenario`).

    Conversions (two-sided PSD, ``E[w w'] = S δ``):

    * gyro rate noise density ``N_g`` (°/s/√Hz): ``S_g = (N_g·π/180)²`` rad²/s;
    * gyro bias instability ``σ_b`` (°/h) with correlation time ``τ`` (s), a
      Gauss–Markov drift ``ḃ = −b/τ + n_b`` of stationary variance ``σ_b²``:
      ``S_b = 2σ_b²/τ`` rad²/s³;
    * accelerometer noise density ``N_a`` (µg/√Hz): the AV angle noise of a
      near-level axis is ``n_a ≈ δf/g``, so ``S_av = (N_a·10⁻⁶)²`` rad²·s;
    * GNSS position / velocity σ at rate ``f``: ``R_x = σ_x²/f``, ``R_v = σ_v²/f``;
    * level-2 acceleration-error drive ``S_a`` is given directly (m²/s⁵).

    Use :func:`noise_model` (cached); this function computes afresh.

    Returns
    -------
    NoiseModel
    """
    gyro = scenario.imu.gyro
    acc = scenario.imu.accel
    gnss = scenario.gnss
    l2 = scenario.level2
    N_g = positive("imu.gyro.noise_density_dps_rthz", gyro.noise_density_dps_rthz) * DEG
    sigma_b = nonnegative("imu.gyro.bias_instability_dph", gyro.bias_instability_dph) \
        * DEG / 3600.0
    tau = positive("imu.gyro.bias_correlation_time_s", gyro.bias_correlation_time_s)
    N_a = positive("imu.accel.noise_density_ug_rthz", acc.noise_density_ug_rthz) * 1e-6
    f = positive("gnss.rate_hz", gnss.rate_hz)
    sx = positive("gnss.position_sigma_m", gnss.position_sigma_m)
    sv = positive("gnss.velocity_sigma_mps", gnss.velocity_sigma_mps)
    level1 = Level1Noise(
        S_g=N_g**2,
        S_b=2.0 * sigma_b**2 / tau,
        S_av=N_a**2,  # (N_a g / g)^2: the density in g/sqrt(Hz) is the angle density
        tau_b=tau,
        sigma_b0=nonnegative("imu.gyro.turn_on_bias_dps", gyro.turn_on_bias_dps) * DEG,
        bias_model=choice("level1.bias_model", scenario.level1.bias_model,
                          BIAS_MODELS),
    )
    level2 = Level2Noise(
        S_a=positive("level2.accel_error_psd", l2.accel_error_psd),
        R_x=sx**2 / f,
        R_v=sv**2 / f,
    )
    return NoiseModel(level1, level2)


# --- state-space matrices --------------------------------------------------

def level1_design_matrices(noise: Level1Noise):
    """Kalman design model of level 1, states ``[θ, b]``.

    ``ẋ = A x + G w + [1, 0]ᵀ ω_gyro``, ``w = [n_g, n_b]``, ``E[w w'] = Q δ``,
    ``θ_AV = H x + n_a``, ``E[n_a n_a'] = R δ``.

    Returns
    -------
    A (2, 2), G (2, 2), Q (2, 2), H (1, 2), R (1, 1) : ndarray
    """
    A = np.array([[0.0, -1.0], [0.0, 0.0]])
    G = np.array([[-1.0, 0.0], [0.0, 1.0]])
    Q = np.diag([noise.S_g, noise.S_b])
    H = np.array([[1.0, 0.0]])
    R = np.array([[noise.S_av]])
    return A, G, Q, H, R


def level2_matrices(S_a: float, R_x: float, R_v: float | None = None):
    """Level-2 error model ``ΔẊ = ΔV, ΔV̇ = Δa, Δȧ = ξ`` and its observations.

    Parameters
    ----------
    S_a : float
        Intensity of ξ, m²/s⁵.
    R_x : float
        Intensity of ζx, m²·s.
    R_v : float, optional
        Intensity of ζv, m²/s; ``None`` = position measurement only.

    Returns
    -------
    A (3, 3), G (3, 1), Q (1, 1), H (m, 3), R (m, m) : ndarray
        ``m = 1`` (Z1) or ``m = 2`` (Z1, Z2).
    """
    A = np.diag([1.0, 1.0], k=1)
    G = np.array([[0.0], [0.0], [1.0]])
    Q = np.array([[float(S_a)]])
    if R_v is None:
        H = np.array([[1.0, 0.0, 0.0]])
        R = np.array([[float(R_x)]])
    else:
        H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        R = np.diag([float(R_x), float(R_v)])
    return A, G, Q, H, R


@dataclass(frozen=True)
class TruthModel:
    """Linear truth model seen by an estimator, with named white sources.

    ``ẋ = A x + Σ_i G_i w_i``, measurement ``y = C x + Σ_i D_i w_i``, quantities
    to estimate ``q = E x``; every source ``w_i`` is scalar white noise of
    intensity ``S_i``.

    Attributes
    ----------
    A : ndarray (n, n)
    C : ndarray (m, n)
    E : ndarray (k, n)
    sources : dict
        name -> (G_i (n,), D_i (m,), S_i float).
    outputs : tuple of str
        Names of the k estimated quantities.
    inputs : tuple of str
        Names of the m measurements.
    """

    A: np.ndarray
    C: np.ndarray
    E: np.ndarray
    sources: dict
    outputs: tuple
    inputs: tuple


def level1_truth(noise: Level1Noise) -> TruthModel:
    """Truth model of the level-1 compensation scheme for one axis.

    States ``[ξ1, b]``: the GV error ``ξ̇1 = b + n_g`` and the gyro drift
    (``ḃ = n_b`` or ``ḃ = −b/τ + n_b``).  The scheme's input is the difference
    ``y = x_GV − x_AV = ξ1 − n_a``; it estimates ``q = ξ1`` (``x̂ − x = ξ1 − ξ̂1``).
    Sources: ``gyro_noise`` (S_g), ``gyro_bias_drift`` (S_b), ``accel_noise`` (S_av).
    """
    a22 = -1.0 / noise.tau_b if noise.bias_model == "gauss_markov" else 0.0
    A = np.array([[0.0, 1.0], [0.0, a22]])
    sources = {
        "gyro_noise": (np.array([1.0, 0.0]), np.array([0.0]), noise.S_g),
        "gyro_bias_drift": (np.array([0.0, 1.0]), np.array([0.0]), noise.S_b),
        "accel_noise": (np.array([0.0, 0.0]), np.array([-1.0]), noise.S_av),
    }
    return TruthModel(A=A, C=np.array([[1.0, 0.0]]), E=np.array([[1.0, 0.0]]),
                      sources=sources, outputs=("angle",), inputs=("gv_minus_av",))


def level2_truth(noise: Level2Noise) -> TruthModel:
    """Truth model of level 2: states ``[ΔX, ΔV, Δa]``, measurements ``[Z1, Z2]``.

    ``Z1 = ΔX − ζx``, ``Z2 = ΔV − ζv``; estimated quantities ``ΔX, ΔV, Δa``.
    Sources: ``accel_error`` (ξ, S_a), ``gnss_pos_noise`` (ζx, R_x),
    ``gnss_vel_noise`` (ζv, R_v).
    """
    A, _, _, H, _ = level2_matrices(noise.S_a, noise.R_x, noise.R_v)
    sources = {
        "accel_error": (np.array([0.0, 0.0, 1.0]), np.zeros(2), noise.S_a),
        "gnss_pos_noise": (np.zeros(3), np.array([-1.0, 0.0]), noise.R_x),
        "gnss_vel_noise": (np.zeros(3), np.array([0.0, -1.0]), noise.R_v),
    }
    return TruthModel(A=A, C=H, E=np.eye(3), sources=sources,
                      outputs=("x", "v", "a"), inputs=("Z1", "Z2"))
