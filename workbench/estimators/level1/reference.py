"""Reference engine: the level-1 recursion in numpy, one sample at a time, all runs at once.

A readable statement of the recursion derived in ``docs/level1.md``;
:mod:`workbench.estimators.level1.compiled` runs the same recursion compiled
(tested equal to 1e-9 rad).  Both read the same
:class:`~workbench.estimators.level1.plan.Level1Params`.
"""

from __future__ import annotations

import numpy as np

from workbench.core.geometry import (
    down_from_specific_force,
    renormalize,
    rotate,
    rotation_vector_between,
    vcross,
    vdot,
)
from workbench.estimators.level1.plan import Level1Params, Plan

__all__ = ["run_reference", "df2t_step", "sos_step", "chain_free", "chain_step"]


# --- the per-sample filters (DF2T per component; chain of trapezoid integrators) ---

def df2t_step(b: np.ndarray, a: np.ndarray, z: np.ndarray, x: np.ndarray) -> np.ndarray:
    """One transposed-direct-form-II step; ``z`` shape (L-1, R, 3) updated in place."""
    y = b[0] * x + (z[0] if z.shape[0] else 0.0)
    L = b.size
    for i in range(L - 1):
        z[i] = b[i + 1] * x - a[i + 1] * y + (z[i + 1] if i + 1 < L - 1 else 0.0)
    return y


def sos_step(sos: np.ndarray, z: np.ndarray, x: np.ndarray) -> np.ndarray:
    """One step of second-order sections (DF2T each); ``z`` shape (2·n_sections, R, c)
    updated in place (rows 2s, 2s+1 belong to section s)."""
    for i in range(sos.shape[0]):
        b0, b1, b2, _, a1, a2 = sos[i]
        y = b0 * x + z[2 * i]
        z[2 * i] = b1 * x - a1 * y + z[2 * i + 1]
        z[2 * i + 1] = b2 * x - a2 * y
        x = y
    return x


def chain_free(k: np.ndarray, chain: np.ndarray, e_prev: np.ndarray, h: float) -> np.ndarray:
    """Output of the integrator chain for a zero input (the state's contribution)."""
    out = np.zeros_like(e_prev)
    x_prev = e_prev
    x_new = np.zeros_like(e_prev)
    for j in range(k.size):
        Ij = chain[j] + h * (x_prev + x_new)
        out = out + k[j] * Ij
        x_prev, x_new = chain[j], Ij
    return out


def chain_step(k: np.ndarray, chain: np.ndarray, e_prev: np.ndarray, e: np.ndarray,
               h: float) -> np.ndarray:
    """Advance the chain with input ``e`` (``I`` updated in place); return ``Σ k_j I_j``."""
    out = np.zeros_like(e)
    x_prev = e_prev
    x_new = e
    for j in range(k.size):
        old = chain[j].copy()
        chain[j] = old + h * (x_prev + x_new)
        out = out + k[j] * chain[j]
        x_prev, x_new = old, chain[j]
    return out


# --- the recursion ------------------------------------------------------------------

def _initial_state(plan: Plan) -> dict:
    """Estimator state (everything a rollback restores), arrays over the R runs."""
    p, R = plan.params, plan.gyro.shape[0]
    st = {"d": plan.d0.copy(), "b": plan.b0.copy()}
    if p.loop:
        st["I"] = np.zeros((p.k.size, R, 3))       # integrator-chain outputs
        st["e_prev"] = np.zeros((R, 3))            # last error fed to the chain
        st["z0"] = np.zeros((p.cb.size - 1, R, 3))  # C0_d states
        st["u"] = np.zeros((R, 3))                 # last correction rate applied
        st["uI"] = np.zeros((R, 3))                # its integrating part
    else:
        st["zF"] = np.zeros((2 * p.sos.shape[0], R, 3))
        st["y"] = np.zeros((R, 3))
        st["dc"] = plan.d0.copy()                  # calibrated free GV
    return st


def _free_step(p: Level1Params, s: dict, w: np.ndarray, idx) -> None:
    """One disconnected (turn) step of run ``idx`` on the interval-mean gyro rate ``w``."""
    wc = w - s["b"][idx]
    if p.loop:
        ud = np.zeros(3) if p.gyros_only else s["uI"][idx]
        s["d"][idx] = renormalize(rotate(s["d"][idx], p.dt * wc + p.dt * ud))
        s["u"][idx] = ud
    else:
        s["dc"][idx] = renormalize(rotate(s["dc"][idx], p.dt * wc))
        s["d"][idx] = renormalize(rotate(s["dc"][idx], -s["y"][idx]))


def _turn_test(p: Level1Params, rbar, turning, wc, d):
    """Low-passed yaw rate with hysteresis: ``(r̄_k, s_k, onset_k)``."""
    rk = vdot(wc, d)
    rbar = rk if p.turn_beta == 1.0 else (1.0 - p.turn_beta) * rbar + p.turn_beta * rk
    now = np.where(turning, np.abs(rbar) > p.turn_off, np.abs(rbar) > p.turn_on)
    return rbar, now, now & ~turning


def _gate_condition(p: Level1Params, st: dict, fbar, f_k, wc):
    """Gate signal ``f̄_k`` (rotation-compensated low-pass) and the gate condition ``G_k``."""
    dt, R = p.dt, wc.shape[0]
    if p.gate_alpha < 1.0:
        fbar = (1.0 - p.gate_alpha) * rotate(fbar, dt * wc) + p.gate_alpha * f_k
    else:
        fbar = f_k
    fn = np.sqrt(vdot(fbar, fbar))
    cond = np.zeros(R, dtype=bool)
    if p.accel_gate:
        cond |= np.abs(fn - p.gravity) > p.accel_limit
    if p.angle_gate:
        if p.loop:
            prior = rotate(st["d"], dt * wc + 0.5 * dt * st["u"])
        else:
            prior = rotate(renormalize(rotate(st["dc"], dt * wc)), -st["y"])
        cond |= -vdot(fbar, prior) < p.cos_angle * fn
    return fbar, cond


def _rollback(p: Level1Params, st: dict, ring: dict, G: np.ndarray, k: int, runs) -> None:
    """Turn onset: restore the state before the roll-in, re-run it on the gyros alone."""
    for r, streak in runs:
        M = int(min(p.rollback, streak))
        slot = (k - 1 - M) % (p.rollback + 1)
        for key in st:
            st[key][..., r, :] = ring[key][slot][..., r, :]
        for j in range(k - M, k):
            _free_step(p, st, 0.5 * (G[r, j - 1] + G[r, j]), r)


def _loop_step(p: Level1Params, st: dict, dav_k, wc, m, turning):
    """Correction-loop step; returns ``(d̂_k, ω_g - b̂ - ω̂)`` (the latter ``-ū``)."""
    h = 0.5 * p.dt
    u, uI, chain, z0, e_prev = st["u"], st["uI"], st["I"], st["z0"], st["e_prev"]
    # held correction while disconnected: 0 in a turn on the gyros alone, else u_I
    ud = np.where((p.gyros_only & turning)[:, None], 0.0, uI)
    # connected: the loop step;  disconnected: gyro + held correction ud
    known = p.dt * wc + h * np.where(m, u, 2.0 * ud)
    d = st["d"]
    dm = rotate(d, known)
    em = vcross(dav_k, dm)
    s = (z0[0] if z0.shape[0] else 0.0) + chain_free(p.k, chain, e_prev, h)
    s_perp = s - vdot(s, dm)[:, None] * dm
    e = (em - h * s_perp) / (1.0 + p.c0 * h)
    I_new = chain.copy()
    z0_new = z0.copy()
    uI_new = chain_step(p.k, I_new, e_prev, e, h)
    u_new = uI_new + df2t_step(p.cb, p.ca, z0_new, e)
    st["I"] = np.where(m[None], I_new, chain)
    st["z0"] = np.where(m[None], z0_new, z0)
    st["e_prev"] = np.where(m, e, e_prev)
    st["uI"] = np.where(m, uI_new, uI)
    st["u"] = np.where(m, u_new, ud)
    d = renormalize(np.where(m, rotate(d, known + h * st["u"]), dm))
    return d, -0.5 * (u + u_new)


def _open_step(p: Level1Params, st: dict, dav_k, wc, m):
    """Open-loop step; returns ``(d̂_k, GV rate - rate of the estimate)``."""
    zF, y = st["zF"], st["y"]
    dc = renormalize(rotate(st["dc"], p.dt * wc))
    delta = rotation_vector_between(dc, dav_k)     # x_GV - x_AV
    zF_new = zF.copy()
    y_new = sos_step(p.sos, zF_new, delta)
    st["zF"] = np.where(m[None], zF_new, zF)
    st["y"] = np.where(m, y_new, y)
    st["dc"] = dc
    return renormalize(rotate(dc, -st["y"])), (y_new - y) / p.dt


class _Ring:
    """States after the last ``N_r + 1`` samples (for the rollback at a turn onset)."""

    def __init__(self, st: dict, size: int):
        self.size = size
        self.data = {key: np.empty((size,) + v.shape) for key, v in st.items()}
        self.store(st, 0)

    def store(self, st: dict, k: int) -> None:
        for key, v in st.items():
            self.data[key][k % self.size] = v


def run_reference(plan: Plan):
    """The recursion, one sample at a time, all runs at once.

    Returns ``(down, bias, turn, gv, gated)``: arrays (R, n, 3) and (R, n) bool.
    """
    p, dt = plan.params, plan.dt
    G, Fz = plan.gyro, plan.f
    R, n, _ = G.shape
    dav = down_from_specific_force(Fz)
    down = np.empty((R, n, 3))
    bias = np.empty((R, n, 3))
    gv = np.empty((R, n, 3))
    turn = np.zeros((R, n), dtype=bool)
    gated = np.zeros((R, n), dtype=bool)

    st = _initial_state(plan)                     # estimator state (rolled back)
    dg = plan.d0.copy()                           # GV alone (raw gyro)
    ring = _Ring(st, p.rollback + 1) if p.rollback > 0 else None
    streak = np.zeros(R, dtype=np.int64)          # consecutive connected samples (k >= 1)
    trusted = np.full(R, p.holdoff, dtype=np.int64)  # consecutive samples with a trusted AV
    count = np.zeros(R, dtype=np.int64)           # consecutive samples with the gate condition
    down[:, 0], gv[:, 0], bias[:, 0] = st["d"], dg, st["b"]
    rbar = vdot(G[:, 0] - st["b"], st["d"])        # turn test signal (low-passed yaw rate)
    turning = np.abs(rbar) > p.turn_on if p.turn else np.zeros(R, dtype=bool)
    turn[:, 0] = turning
    fbar = Fz[:, 0].copy()                        # gate signal (rotation-compensated low-pass)
    no_cut = np.zeros(R, dtype=bool)

    for k in range(1, n):
        wbar = 0.5 * (G[:, k - 1] + G[:, k])
        dg = renormalize(rotate(dg, dt * wbar))
        wc = wbar - st["b"]
        onset = no_cut
        if p.turn:
            rbar, turning, onset = _turn_test(p, rbar, turning, wc, st["d"])
        cond = no_cut
        if p.gating:
            fbar, cond = _gate_condition(p, st, fbar, Fz[:, k], wc)
        cut = cond & (count < p.timeout_samples) if p.timeout else cond
        count = np.where(cond, count + 1, 0)
        cut = cut | plan.av_invalid[:, k]         # flagged samples (e.g. clipping): always cut
        cond = cond | plan.av_invalid[:, k]
        on = ~turning & ~cut
        ok = ~turning & ~cond                     # AV trusted (calibration frozen otherwise)
        trusted = np.where(ok, trusted + 1, 0)
        upd = ok & (trusted > p.holdoff)          # ... and for N_h samples after reconnection
        gated[:, k] = cut
        if ring is not None:
            runs = [(r, streak[r]) for r in np.flatnonzero(onset & (streak > 0))]
            _rollback(p, st, ring.data, G, k, runs)
            wc = wbar - st["b"]
        m = on[:, None]
        if p.loop:
            d, rate_diff = _loop_step(p, st, dav[:, k], wc, m, turning)
        else:
            d, rate_diff = _open_step(p, st, dav[:, k], wc, m)
        b = st["b"]
        if p.calibration:
            # (calibrated gyro rate) - (rate of the estimate), projected on the tilt plane
            rd = rate_diff - vdot(rate_diff, d)[:, None] * d
            b = np.where(upd[:, None], b + p.kcal * rd, b)
        st["d"], st["b"] = d, b
        if ring is not None:
            ring.store(st, k)
        streak = np.where(on, streak + 1, 0)
        down[:, k] = d
        gv[:, k] = dg
        bias[:, k] = b - st["uI"] if p.loop and not p.calibration else b
        turn[:, k] = turning
    return down, bias, turn, gv, gated
