"""Level-2 error predicted through a GNSS outage: the exact discrete covariance propagated in time.

The discretised estimator (:class:`workbench.models.level2.DiscreteLevel2`)
runs its innovation recursion while GNSS is valid at both ends of a step and
coasts on ``Φ_coast`` otherwise.  With the joint state ``s = [ε, g, ζ_k]`` of
:func:`workbench.analysis.gnss_errors.joint_matrices` (``ε = x̂ − M x``, the GM
errors ``g`` and the stored white noise ``ζ_k``) both modes are linear:

* running: ``s_{k+1} = A s_k + B v_k`` (the stationary recursion);
* coasting: ``ε_{k+1} = Φ_c ε_k + (Φ_c M − M Φ) x_k − M w_k``,
  ``g_{k+1} = φ g_k + u_k``, ``ζ_{k+1}`` fresh.

For a Kalman-type filter (``M = [I; 0]``, coasting on the sampled chain,
``Φ_c M = M Φ``) the truth ``x`` drops out, so the covariance
``P_{k+1} = A_k P_k A_kᵀ + B_k W B_kᵀ`` started from the stationary solution
is the exact error covariance at every epoch, through the outage and the
reconvergence after it.  Other estimators (the cascade, whose correction states
coast frozen) keep a dependence on the unbounded truth and are refused.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from workbench.analysis import gnss_errors as ge

__all__ = ["outage_error_variance", "band_figure"]


def outage_error_variance(disc, e: ge.GnssErrors, valid) -> np.ndarray:
    """Predicted variances of ``[ΔX̂ − ΔX, ΔV̂ − ΔV, Δâ − Δa]`` at each epoch.

    Parameters
    ----------
    disc : DiscreteLevel2
        The discretised estimator (its ``Phi_coast`` is used where a step coasts).
    e : GnssErrors
        Truth statistics (white and Gauss–Markov GNSS errors, ``S_a``).
    valid : array_like of bool, shape (m,)
        GNSS available at each epoch; a step k → k+1 runs only if both are valid.
        Epoch 0 starts from the stationary covariance of the running filter.

    Returns
    -------
    ndarray, shape (m, 3)
        Error variances (m², m²/s², m²/s⁴).

    Raises
    ------
    ValueError
        If the estimator is unstable, does not track the polynomial truth, or is
        not of Kalman type (its coasting error would depend on the truth itself).
    """
    valid = np.asarray(valid, dtype=bool)
    if valid.ndim != 1 or valid.size < 1:
        raise ValueError(f"valid must be a 1-D boolean array, got shape {valid.shape}")
    j = ge.joint_matrices(disc, e)
    if j is None:
        raise ValueError(f"estimator {disc.name!r} has no bounded steady-state error")
    A, B, W, n, M, Phi, ng = j["A"], j["B"], j["W"], j["n"], j["M"], j["Phi"], j["ng"]
    Pc = disc.Phi_coast
    if np.linalg.norm(Pc @ M - M @ Phi) > 1e-9 * (1.0 + np.linalg.norm(Pc)):
        raise ValueError(f"estimator {disc.name!r} is not of Kalman type: through an outage "
                         "its error depends on the truth itself (no stationary prediction)")
    N = A.shape[0]
    Ac = np.zeros((N, N))
    Ac[:n, :n] = Pc
    Ac[n:n + ng, n:n + ng] = np.diag(j["phi"])
    Bc = np.zeros_like(B)
    Bc[:n, :3] = -M
    Bc[n:n + ng, 3:3 + ng] = np.eye(ng)
    Bc[n + ng:, 3 + ng:] = np.eye(2)
    Q_run, Q_coast = B @ W @ B.T, Bc @ W @ Bc.T
    P = scipy.linalg.solve_discrete_lyapunov(A, Q_run)
    C = disc.output
    out = np.empty((valid.size, 3))
    for k in range(valid.size):
        out[k] = np.diag(C @ P[:n, :n] @ C.T)
        if k + 1 < valid.size:
            run = valid[k] and valid[k + 1]
            P = A @ P @ A.T + Q_run if run else Ac @ P @ Ac.T + Q_coast
    return out


def band_figure(time, variance, errors, valid=None, label: str = "position error (m)"):
    """The predicted ±σ band over Monte Carlo error traces (a Matplotlib figure).

    Parameters
    ----------
    time : array_like, shape (m,)
        Epoch times (s).
    variance : array_like, shape (m,)
        Predicted error variance at each epoch (e.g. a column of
        :func:`outage_error_variance`).
    errors : array_like, shape (R, m)
        Monte Carlo errors of the same quantity.
    valid : array_like of bool, shape (m,), optional
        GNSS availability; outages are shaded.
    """
    from matplotlib.figure import Figure

    t = np.asarray(time, float)
    sd = np.sqrt(np.asarray(variance, float))
    err = np.atleast_2d(np.asarray(errors, float))
    fig = Figure(figsize=(8, 3.5), layout="constrained")
    ax = fig.subplots()
    for r in err[:20]:
        ax.plot(t, r, color="0.6", lw=0.4)
    ax.fill_between(t, -sd, sd, color="tab:blue", alpha=0.25, label="predicted ±σ")
    ax.plot(t, np.sqrt(np.mean(err**2, axis=0)), color="tab:red", lw=1.0,
            label=f"Monte Carlo RMS ({err.shape[0]} runs)")
    if valid is not None:
        off = ~np.asarray(valid, bool)
        ax.fill_between(t, 0, 1, where=off, transform=ax.get_xaxis_transform(), color="k",
                        alpha=0.08, label="GNSS outage")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(label)
    ax.legend(fontsize=7, loc="upper left")
    return fig
