"""Fast engine of :func:`workbench.models.level2.run_estimator`.

Implements the recursion of :class:`~workbench.models.level2.DiscreteLevel2`::

    x[k+1] = Φ x[k] + Γ u[k],  u[k] = z[k] + z[k+1]   if the step is valid (GNSS at k and k+1)
    x[k+1] = Φ_coast x[k]                              otherwise (coasting)
    y[k]   = C x[k]                                    ([ΔX̂, ΔV̂, Δâ])

Two exact forms of the same recursion:

* **blocked** (no coasting step anywhere): the epochs are cut into blocks of
  ``L`` steps.  Within block ``b`` (first epoch ``k0 = bL``, state ``x_b``)::

      y[k0 + j] = C Φ^j x_b + Σ_{i<j} C Φ^{j−1−i} Γ u[k0 + i]     j = 0 … L−1
      x_{b+1}   = Φ^L x_b + Σ_{i<L} Φ^{L−1−i} Γ u[k0 + i]

  i.e. three matrix products over all blocks at once (``U Tᵀ``, ``U Mᵀ``,
  ``X Oᵀ`` with the block-Toeplitz ``T`` of the Markov parameters
  ``C Φ^i Γ``, ``M = [Φ^{L−1}Γ … Γ]``, ``O = [C; CΦ; …; CΦ^{L−1}]``) and one
  short sequential recursion over the ``m/L`` block states (numba).  The
  estimators are stable (``|eig Φ| < 1``), so the powers ``Φ^j`` are bounded
  and the reordering changes the result only at rounding level.
* **per-epoch loop** (numba, serial, scalar arithmetic) when any step coasts.

Only the outputs are stored (3 per epoch instead of ``n`` states).  Both are
tested against the vectorised per-epoch Python loop (``engine="loop"``) to
1e-9 (tests/test_level2_fast.py).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["run"]


@numba.njit(cache=True, error_model="numpy")
def _one(r, Phi, Gam, Phic, C, z, ok, x0, y):
    n = Phi.shape[0]
    m = z.shape[1]
    x = np.empty(n)
    xn = np.empty(n)
    for i in range(n):
        x[i] = x0[r, i]
    for k in range(m):
        for o in range(3):
            s = 0.0
            for i in range(n):
                s += C[o, i] * x[i]
            y[r, k, o] = s
        if k == m - 1:
            break
        if ok[r, k]:
            u0 = z[r, k, 0] + z[r, k + 1, 0]
            u1 = z[r, k, 1] + z[r, k + 1, 1]
            for i in range(n):
                s = Gam[i, 0] * u0 + Gam[i, 1] * u1
                for j in range(n):
                    s += Phi[i, j] * x[j]
                xn[i] = s
        else:
            for i in range(n):
                s = 0.0
                for j in range(n):
                    s += Phic[i, j] * x[j]
                xn[i] = s
        for i in range(n):
            x[i] = xn[i]


@numba.njit(cache=True)
def _core_serial(Phi, Gam, Phic, C, z, ok, x0, y):
    for r in range(z.shape[0]):
        _one(r, Phi, Gam, Phic, C, z, ok, x0, y)


@numba.njit(cache=True)
def _block_states(PhiL, S, x0, X):
    """X[r, b] = x_b: X[r, 0] = x0[r], X[r, b+1] = PhiL X[r, b] + S[r, b] (X may be a
    strided view: it is written in place)."""
    R, nb, n = S.shape
    for r in range(R):
        for i in range(n):
            X[r, 0, i] = x0[r, i]
        for b in range(nb - 1):
            for i in range(n):
                s = S[r, b, i]
                for j in range(n):
                    s += PhiL[i, j] * X[r, b, j]
                X[r, b + 1, i] = s


#: Steps per block of the blocked form.
BLOCK = 8


def block_matrices(disc, L: int = BLOCK):
    """``T`` (3L, 2L), ``M`` (n, 2L), ``O`` (3L, n) and ``Φ^L`` of the blocked form."""
    Phi, Gam, C = disc.Phi, disc.Gamma, disc.output
    n = Phi.shape[0]
    powers = [np.eye(n)]
    for _ in range(L):
        powers.append(powers[-1] @ Phi)
    Ob = np.concatenate([C @ powers[j] for j in range(L)])                # (3L, n)
    markov = [C @ powers[i] @ Gam for i in range(L)]                       # C Φ^i Γ, (3, 2)
    T = np.zeros((3 * L, 2 * L))
    for j in range(L):
        for i in range(j):
            T[3 * j:3 * j + 3, 2 * i:2 * i + 2] = markov[j - 1 - i]
    M = np.concatenate([powers[L - 1 - i] @ Gam for i in range(L)], axis=1)  # (n, 2L)
    return T, M, Ob, powers[L]


def _blocked(disc, z: np.ndarray, x0: np.ndarray, L: int = BLOCK) -> np.ndarray:
    R, m, _ = z.shape
    n = disc.Phi.shape[0]
    nb = -(-m // L)
    T, M, Ob, PhiL = block_matrices(disc, L)
    # one buffer per block: [u (2L) | x_b (n)], so the outputs are one product with [T | O]ᵀ
    U = np.empty((R, nb * L, 2))
    np.add(z[:, :-1], z[:, 1:], out=U[:, :m - 1])
    U[:, m - 1:] = 0.0
    U = U.reshape(R, nb, 2 * L)                   # a view: U is contiguous
    S = U @ M.T                                   # (R, nb, n): forced end-of-block states
    W = np.empty((R, nb, 2 * L + n))
    W[..., :2 * L] = U
    _block_states(np.ascontiguousarray(PhiL), S, np.ascontiguousarray(x0, dtype=float),
                  W[..., 2 * L:])
    Y = W.reshape(R * nb, 2 * L + n) @ np.concatenate([T, Ob], axis=1).T
    return Y.reshape(R, nb * L, 3)[:, :m]


def run(disc, z: np.ndarray, step_ok: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Run the recursion above.

    Parameters
    ----------
    disc : DiscreteLevel2
        Discretised estimator (``Phi``, ``Gamma``, ``Phi_coast``, ``output``).
    z : ndarray, shape (R, m, 2)
        ``[Z1, Z2]`` (m, m/s), zero where not valid.
    step_ok : ndarray of bool, shape (R, m - 1)
        Step k → k+1 uses the measurements.
    x0 : ndarray, shape (R, n)
        Initial states.

    Returns
    -------
    ndarray, shape (R, m, 3)
        ``[ΔX̂, ΔV̂, Δâ]`` at every epoch.
    """
    R, m = z.shape[0], z.shape[1]
    f = np.ascontiguousarray
    if m > 1 and bool(np.all(step_ok)):
        return _blocked(disc, f(z, dtype=float), x0)
    y = np.empty((R, m, 3))
    ok = np.ones((R, max(m - 1, 1)), dtype=np.bool_)
    if m > 1:
        ok[:] = step_ok
    _core_serial(f(disc.Phi, dtype=float), f(disc.Gamma, dtype=float),
                 f(disc.Phi_coast, dtype=float), f(disc.output, dtype=float),
                 f(z, dtype=float), ok, f(x0, dtype=float), y)
    return y
