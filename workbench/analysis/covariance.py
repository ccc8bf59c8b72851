"""Steady-state covariance analysis of any linear estimator against its truth model.

Truth (:class:`workbench.models.errormodels.TruthModel`), scalar white sources
``w_i`` of intensity ``S_i``::

    ẋ = A x + Σ G_i w_i,     y = C x + Σ D_i w_i,     q = E x

Estimator (:class:`LinearEstimator`)::

    ξ̇ = A_e ξ + B_e y,       q̂ = C_e ξ + D_e y,       error e = q − q̂

The truth usually has marginal modes (integrators: the INS error chain, the GV
error, a random-walk bias), so the augmented system ``[x; ξ]`` is not stable
even when the error is.  The analysis therefore

1. block-diagonalises ``A`` into a stable part ``s`` and a marginal part ``u``
   (real Schur form, then a Sylvester equation removes the coupling);
2. removes ``u`` from the estimator: ``ε = ξ − M u`` with
   ``A_e M − M A_u + B_e C_u = 0`` (Sylvester; unique as ``A_e`` is stable), so
   ``ε̇ = A_e ε + B_e C_s s + (B_e D_i − M G_{u,i}) w_i``;
3. the error is ``e = (E_s − D_e C_s) s + R_u u − C_e ε − D_e D_i w_i`` with
   ``R_u = E_u − C_e M − D_e C_u``.  Row ``j`` of the error due to source ``i``
   is bounded iff ``R_{u,j}`` annihilates the part of ``u`` that ``w_i`` reaches
   (``R_{u,j}·[G_{u,i}, A_u G_{u,i}, …] = 0``: the estimator's astatism is high
   enough) and ``D_e D_i`` has no entry in that row (no white feed-through);
4. for the stable state ``z = [s; ε]`` the steady-state covariance solves

   .. math:: A_z X + X A_z^T + B_{z,i} S_i B_{z,i}^T = 0

   (:func:`scipy.linalg.solve_continuous_lyapunov`), and the error covariance
   due to source ``i`` is ``C_z X C_zᵀ``.  Sources are independent, so the
   contributions add.

Unbounded entries are ``inf`` in the arrays and ``None`` in the dict results.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from workbench.analysis import designs
from workbench.models import errormodels, filters
from workbench.models.errormodels import Level1Noise, TruthModel
from workbench.models.filters import FilterLike
from workbench.core.validate import positive

__all__ = [
    "LinearEstimator",
    "ErrorBudget",
    "estimator_from_gain",
    "estimator_from_tf",
    "controller_form",
    "error_budget",
    "chain_covariance",
    "level1_estimator",
    "level1_error_rms",
    "AngleErrorRMS",
    "rms_or_none",
]


@dataclass(frozen=True)
class LinearEstimator:
    """A linear time-invariant estimator ``ξ̇ = A ξ + B y``, ``q̂ = C ξ + D y``.

    Attributes
    ----------
    A : ndarray (r, r)
    B : ndarray (r, m)
    C : ndarray (k, r)
    D : ndarray (k, m)
    name : str
    error_chain : tuple of (num, den), optional
        For an estimator of the kinematic chain ``[ΔX, ΔV, Δa]`` from ``[Z1, Z2]``
        whose error to the acceleration error's white driver ξ (``Δȧ = ξ``) is a
        chain of strictly proper blocks ``L_a, L_v, L_x`` (descending coefficients):
        ``e_a = L_a ξ``, ``e_v = L_v e_a``, ``e_x = L_x e_v``.  :func:`error_budget`
        then computes that source on the chain alone (:func:`chain_covariance`).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    name: str = ""
    error_chain: tuple | None = None

    @property
    def stable(self) -> bool:
        return self.A.size == 0 or bool(np.max(np.linalg.eigvals(self.A).real) < 0)


@dataclass(frozen=True)
class ErrorBudget:
    """Steady-state error covariance, per source and in total.

    Attributes
    ----------
    contributions : dict
        source name -> ndarray (k, k), units of the estimated quantities squared;
        rows/columns of unbounded outputs are ``inf``.
    total : ndarray (k, k)
        Sum of the contributions.
    outputs : tuple of str
        Names of the k quantities.
    """

    contributions: dict
    total: np.ndarray
    outputs: tuple

    def variance(self, output: str, source: str | None = None) -> float:
        j = self.outputs.index(output)
        M = self.total if source is None else self.contributions[source]
        return float(M[j, j])


def estimator_from_gain(A, K, H, name: str = "") -> LinearEstimator:
    """Observer ``x̂' = A x̂ + K (y − H x̂)`` as a :class:`LinearEstimator` (q̂ = x̂)."""
    A, K, H = (np.asarray(m, dtype=float) for m in (A, K, H))
    n = A.shape[0]
    return LinearEstimator(A - K @ H, K, np.eye(n), np.zeros((n, H.shape[0])), name)


def controller_form(num, den) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Proper SISO ``num/den`` (descending coefficients) → ``(A, B, C, D)``, the
    controller canonical form of :func:`scipy.signal.tf2ss` built directly.

    With ``d = den/den[0]`` and ``q`` = ``num/den[0]`` padded to ``len(den)``:
    ``A[0] = −d[1:]``, ones on the subdiagonal, ``B = e₁``, ``C = q[1:] − q[0]·d[1:]``,
    ``D = q[0]`` (the same arrays as ``tf2ss``, which the cascade's tuning and the
    error chains would otherwise call thousands of times).  Static gains and
    degenerate input go to ``tf2ss`` itself.
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, float)), "f")
    den = np.atleast_1d(np.asarray(den, float))
    n = den.size - 1
    if n < 1 or num.size > den.size or den[0] == 0.0:
        import scipy.signal

        A, B, C, D = scipy.signal.tf2ss(num, den)
        return (np.atleast_2d(A), np.atleast_2d(B).reshape(-1, 1),
                np.atleast_2d(C).reshape(1, -1), np.atleast_2d(D).reshape(1, 1))
    d = den / den[0]
    q = np.zeros(n + 1)
    q[n + 1 - num.size:] = num / den[0]
    A = np.zeros((n, n))
    A[0, :] = -d[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    return A, B, (q[1:] - q[0] * d[1:]).reshape(1, -1), np.array([[q[0]]])


def estimator_from_tf(num, den, name: str = "") -> LinearEstimator:
    """SISO estimator ``q̂ = (num/den)(p) y`` (descending coefficients, proper), in the
    controller canonical form (:func:`controller_form`: the realisation of
    :func:`scipy.signal.tf2ss`, which python-control builds without slycot)."""
    return LinearEstimator(*controller_form(num, den), name=name)


def _split_stable(A: np.ndarray):
    """``A = V blockdiag(A_s, A_u) V⁻¹`` with A_s stable, A_u marginal (Re λ ≥ 0)."""
    n = A.shape[0]
    tol = 1e-9 * (1.0 + np.linalg.norm(A, 2))
    T, Z, sdim = scipy.linalg.schur(A, output="real", sort=lambda re, im: re < -tol)
    T11, T12, T22 = T[:sdim, :sdim], T[:sdim, sdim:], T[sdim:, sdim:]
    Y = (scipy.linalg.solve_sylvester(T11, -T22, T12) if 0 < sdim < n
         else np.zeros((sdim, n - sdim)))
    W = np.eye(n)
    W[:sdim, sdim:] = -Y
    V = Z @ W
    return V, T11, T22, sdim


def chain_covariance(chain) -> np.ndarray:
    """Steady-state covariance of the taps of a chain of strictly proper SISO blocks.

    For ``u_1 = L_1 w``, ``u_j = L_j u_{j−1}`` driven by white ``w`` of unit
    intensity, the covariance of ``[u_m, …, u_1]`` (last tap first), from the
    Lyapunov equation of the series connection (balanced, then
    :func:`scipy.linalg.solve_continuous_lyapunov`):

    .. math:: A X + X A^T + B B^T = 0,\\qquad \\Sigma = C X C^T

    The series connection holds only the blocks' own poles: with stable blocks
    it is stable whatever the spread of their time constants.

    Parameters
    ----------
    chain : sequence of (num, den)
        Descending coefficients of each block, ``deg num < deg den``.

    Returns
    -------
    ndarray, shape (m, m)
        Per unit intensity (units of the taps squared per unit of ``w``'s PSD).
    """
    blocks = []
    for num, den in chain:
        if (np.trim_zeros(np.asarray(num, float), "f").size >= np.size(den)
                or np.size(den) < 2 or np.asarray(den, float)[0] == 0.0):
            raise ValueError("every block of an error chain must be strictly proper")
        Ab, _, Cb, _ = controller_form(num, den)
        blocks.append((Ab, Cb[0]))
    sizes = [b[0].shape[0] for b in blocks]
    off = np.concatenate([[0], np.cumsum(sizes)])
    N = int(off[-1])
    A = np.zeros((N, N))
    B = np.zeros((N, 1))
    C = np.zeros((len(blocks), N))
    B[0, 0] = 1.0
    for j, (Ab, Cb) in enumerate(blocks):
        sl = slice(off[j], off[j + 1])
        A[sl, sl] = Ab
        if j:   # u_{j-1} drives the first state of block j (controllable form)
            A[off[j], off[j - 1]:off[j]] = blocks[j - 1][1]
        C[len(blocks) - 1 - j, sl] = Cb
    if np.max(np.linalg.eigvals(A).real) >= 0:
        return np.full((len(blocks),) * 2, np.inf)
    _, (s, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    A, B, C = A * (1 / s)[:, None] * s[None, :], B / s[:, None], C * s[None, :]
    X = scipy.linalg.solve_continuous_lyapunov(A, -(B @ B.T))
    cov = C @ X @ C.T
    return 0.5 * (cov + cov.T)


#: State matrix of the kinematic chain ΔẊ = ΔV, ΔV̇ = Δa, Δȧ = ξ.
_KINEMATIC_A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])


def _chain_sources(truth: TruthModel, est: LinearEstimator) -> set:
    """Sources of ``truth`` whose error ``est.error_chain`` gives exactly.

    Those driving only ``Δa`` of a truth whose first three states are the
    kinematic chain ``[ΔX, ΔV, Δa]``, measured as ``Z1 = ΔX + …``, ``Z2 = ΔV + …``,
    estimated as ``(x, v, a)``, and not coupled to the truth's other states.
    """
    if est.error_chain is None or tuple(truth.outputs) != ("x", "v", "a"):
        return set()
    A, C, E = (np.asarray(m, float) for m in (truth.A, truth.C, truth.E))
    if (A.shape[0] < 3 or C.shape[0] != 2 or not np.array_equal(A[:3, :3], _KINEMATIC_A)
            or np.any(A[:3, 3:]) or np.any(A[3:, :3])
            or not np.array_equal(C[:, :3], np.eye(2, 3)) or not np.array_equal(E[:, :3], np.eye(3))
            or np.any(E[:, 3:])):
        return set()
    e3 = np.zeros(A.shape[0])
    e3[2] = 1.0
    return {name for name, (G, D, _) in truth.sources.items()
            if np.array_equal(np.asarray(G, float).reshape(-1), e3) and not np.any(D)}


def error_budget(truth: TruthModel, est: LinearEstimator) -> ErrorBudget:
    """Steady-state error covariance of ``est`` against ``truth``, per source.

    See the module docstring for the equations.  An unstable estimator gives
    ``inf`` everywhere.  A source that drives only the acceleration error of the
    kinematic chain is computed on ``est.error_chain`` when the estimator has one
    (:func:`chain_covariance`): the general route's Sylvester step removes the
    truth's triple integrator by subtraction, which loses the position variance
    to round-off once the estimator's time constants span more than about 10³.

    Returns
    -------
    ErrorBudget
    """
    on_chain = _chain_sources(truth, est)
    chain_cov = chain_covariance(est.error_chain) if on_chain else None
    A, C, E = (np.asarray(m, float) for m in (truth.A, truth.C, truth.E))
    Ae, Be, Ce, De = est.A, est.B, est.C, est.D
    k, m = E.shape[0], C.shape[0]
    if Be.shape[1] != m or Ce.shape[0] != k or De.shape != (k, m):
        raise ValueError(f"estimator {est.name!r} has {Be.shape[1]} inputs and {Ce.shape[0]} "
                         f"outputs; the truth model has {m} measurements and {k} quantities")
    contributions: dict[str, np.ndarray] = {}
    if not est.stable:
        for name in truth.sources:
            contributions[name] = np.full((k, k), np.inf)
        return ErrorBudget(contributions, np.full((k, k), np.inf), truth.outputs)
    # Diagonal (power-of-two) scaling of the augmented system [[Ae, Be C], [0, A]]:
    # exact in floating point, and it keeps the Sylvester solution M well conditioned
    # when the time constants are spread over decades.
    r = Ae.shape[0]
    n = A.shape[0]
    aug = np.block([[Ae, Be @ C], [np.zeros((n, r)), A]])
    _, (sc, _) = scipy.linalg.matrix_balance(aug, permute=False, separate=True)
    se, st = sc[:r], sc[r:]
    Ae, Be, Ce = Ae * (1 / se)[:, None] * se[None, :], Be / se[:, None], Ce * se[None, :]
    A, C, E = A * (1 / st)[:, None] * st[None, :], C * st[None, :], E * st[None, :]
    V, As, Au, ns = _split_stable(A)
    Vi = np.linalg.inv(V)
    nu = A.shape[0] - ns
    Cs, Cu = (C @ V)[:, :ns], (C @ V)[:, ns:]
    Es, Eu = (E @ V)[:, :ns], (E @ V)[:, ns:]
    if nu:
        M = scipy.linalg.solve_sylvester(Ae, -Au, -Be @ Cu) if r else np.zeros((0, nu))
        Ru = Eu - Ce @ M - De @ Cu
        ru_scale = (np.linalg.norm(Eu) + np.linalg.norm(Ce) * np.linalg.norm(M)
                    + np.linalg.norm(De) * np.linalg.norm(Cu) + 1e-300)
    else:
        M = np.zeros((r, 0))
        Ru = np.zeros((k, 0))
        ru_scale = 1.0
    Az = np.block([[As, np.zeros((ns, r))], [Be @ Cs, Ae]])
    Cz = np.hstack([Es - De @ Cs, -Ce])
    total = np.zeros((k, k))
    for name, (G, D, S) in truth.sources.items():
        if name in on_chain:
            cov = S * chain_cov
            contributions[name] = cov
            total = total + cov
            continue
        G = np.asarray(G, float).reshape(-1) / st
        D = np.asarray(D, float).reshape(-1)
        Gw = Vi @ G
        Gs, Gu = Gw[:ns], Gw[ns:]
        Bz = np.concatenate([Gs, Be @ D - M @ Gu])[:, None]
        unbounded = np.zeros(k, dtype=bool)
        if nu and np.any(Gu):
            ctrb = np.column_stack([np.linalg.matrix_power(Au, i) @ Gu for i in range(nu)])
            lim = 1e-7 * ru_scale * np.linalg.norm(ctrb)
            unbounded |= np.max(np.abs(Ru @ ctrb), axis=1) > lim
        feed = De @ D
        unbounded |= np.abs(feed) > 1e-12 * (np.linalg.norm(De) * np.linalg.norm(D) + 1e-300)
        if Az.size:
            X = scipy.linalg.solve_continuous_lyapunov(Az, -S * (Bz @ Bz.T))
            cov = Cz @ X @ Cz.T
            cov = 0.5 * (cov + cov.T)
        else:
            cov = np.zeros((k, k))
        cov[unbounded, :] = np.inf
        cov[:, unbounded] = np.inf
        contributions[name] = cov
        total = total + cov
    return ErrorBudget(contributions, total, truth.outputs)


def rms_or_none(variance: float, scale: float = 1.0) -> float | None:
    """``sqrt(variance)/scale``, or ``None`` if the variance is unbounded."""
    if not np.isfinite(variance):
        return None
    return float(np.sqrt(max(variance, 0.0)) / scale)


# --- level 1 ---------------------------------------------------------------

def calibrated_coefficients(num, den, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed-loop filter of the scheme with in-flight gyro calibration of time constant τ.

    Calibration adds integral action on the correction, ``C_eff = C (1 + 1/(τp))``
    with ``C = pN/(D − N)``, hence

    .. math:: F_{eff}(p) = \\frac{N(p)(\\tau p + 1)}{\\tau p D(p) + N(p)},
              \\qquad 1 - F_{eff} = \\frac{\\tau p (D - N)}{\\tau p D + N},

    one astatism order more than F (see :mod:`workbench.estimators.level1`).
    """
    tau = positive("calibration_tau", tau)
    num, den = np.asarray(num, float), np.asarray(den, float)
    n_eff = np.polymul(num, [tau, 1.0])
    d_eff = np.concatenate([tau * den, [0.0]])
    d_eff[d_eff.size - num.size:] += num
    return n_eff, d_eff


def level1_estimator(filter_name: FilterLike, T: float | None = None,
                     calibration_tau: float | None = None) -> LinearEstimator:
    """The level-1 scheme's GV-error estimator ``ξ̂1 = F(p)(x_GV − x_AV)`` as state space.

    ``filter_name`` is a registered name, a :class:`FilterSpec` or a
    ``control.TransferFunction``; ``T`` (s) is ignored (may be ``None``) for
    non-parametric filters such as ``kf2``; with ``calibration_tau`` the filter
    is the calibrated closed loop (:func:`calibrated_coefficients`).
    """
    spec = filters.resolve(filter_name)
    num, den = filters.coefficients(spec, T if spec.parametric else 1.0)
    if calibration_tau is not None:
        num, den = calibrated_coefficients(num, den, calibration_tau)
    return estimator_from_tf(num, den, name=spec.name)


@dataclass(frozen=True)
class AngleErrorRMS:
    """Analytic steady-state RMS angle error of one level-1 scheme (SI: rad).

    Attributes
    ----------
    filter : str
        Name of the compensation filter.
    T : float or None
        Its time constant (s); None for non-parametric filters.
    rms : float or None
        Total RMS angle error (rad); None if unbounded.
    contrib : dict
        source -> RMS contribution (rad) or None if unbounded; the sources are
        independent, so ``rms² = Σ contrib²``.
    """

    filter: str
    T: float | None
    rms: float | None
    contrib: dict

    def to_dict(self) -> dict:
        """``{"rms_rad": ..., "contrib_rad": {source: ...}}`` (SI, JSON-ready)."""
        return {"rms_rad": self.rms, "contrib_rad": dict(self.contrib)}

    def table(self):
        """pandas DataFrame: one row per source, column ``rms_rad``, plus ``total``."""
        import pandas as pd

        rows = {**self.contrib, "total": self.rms}
        return pd.DataFrame({"rms_rad": list(rows.values())},
                            index=pd.Index(list(rows), name="source"))


def level1_error_rms(filter_name: FilterLike, T: float | None, noise: Level1Noise,
                     calibration_tau: float | None = None) -> AngleErrorRMS:
    """Analytic steady-state RMS angle error of the level-1 scheme with filter ``F``.

    ``e = x̂ − x = [1 − F(p)] ξ1 + F(p) n_a`` with ``ξ̇1 = b + n_g`` and the drift
    of ``noise.bias_model``; contributions ``gyro_noise``, ``gyro_bias_drift``,
    ``accel_noise`` from :func:`error_budget`, and ``gyro_turn_on_bias``: a random
    constant ``b0`` (σ = ``noise.sigma_b0``) makes ``ξ1`` a ramp ``b0·t`` and
    leaves the final-value error ``b0·ρ`` (``ρ`` the ramp residual of
    :func:`workbench.analysis.exact.residual`; 0 for astatism ≥ 2).  A filter of
    astatism 1 against a random-walk drift gives ``None`` (unbounded): the drift
    enters the error through ``(1 − F)/p²``.

    Parameters
    ----------
    filter_name : str, FilterSpec or control.TransferFunction
        The filter; ``"kf2"`` is designed from ``noise``
        (:func:`workbench.analysis.designs.level1_filter`).
    T : float or None
        Time constant, s (ignored for non-parametric filters).
    noise : Level1Noise
        Two-sided PSDs of the level-1 noise sources.
    calibration_tau : float, optional
        In-flight calibration time constant (s): analyse the calibrated loop
        (its complement has astatism ≥ 2, so a turn-on bias leaves no residual).

    Returns
    -------
    AngleErrorRMS
        Total and per-source RMS angle error (rad), None where unbounded.
    """
    from workbench.analysis.exact import residual

    spec = designs.level1_filter(filter_name, noise)
    budget = error_budget(errormodels.level1_truth(noise),
                          level1_estimator(spec, T, calibration_tau))
    var = {s: budget.variance("angle", s) for s in budget.contributions}
    if calibration_tau is not None:
        var["gyro_turn_on_bias"] = 0.0
    elif noise.sigma_b0 > 0:
        rho = residual(spec, 1, T if spec.parametric else None).value
        var["gyro_turn_on_bias"] = np.inf if rho is None else (noise.sigma_b0 * rho) ** 2
    else:
        var["gyro_turn_on_bias"] = 0.0
    total = float(sum(var.values()))
    return AngleErrorRMS(filter=spec.name, T=T if spec.parametric else None,
                         rms=rms_or_none(total),
                         contrib={s: rms_or_none(v) for s, v in var.items()})
