"""Compiled engine of the level-1 estimator: the recursion as one numba loop per run.

Implements exactly the recursion of
:mod:`workbench.estimators.level1.reference` (equations in ``docs/level1.md``)
sample by sample with scalar arithmetic, reading the same
:class:`~workbench.estimators.level1.plan.Level1Params`; runs are distributed
over threads with ``numba.prange``.  Tested against the reference engine to
``1e-9`` rad (tests/test_level1_fast.py).  Call it through
``level1.estimate(..., engine="fast")``.

The vector states are scalar triples and the sample step stays one loop body
(:func:`_one`): moving the correction-loop step into an ``inline="always"``
helper that takes the state arrays measured 1.7-2.5x slower per sample with
numba 0.68, so only the leaf operations (Rodrigues rotation, renormalisation,
the DF2T/SOS filter steps, state save/restore) are separate functions.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: |f|² (m²/s⁴) below which the specific force has no direction (a free-fall sample).
ZERO_F2 = 1e-12

__all__ = ["run", "core", "core_serial", "time_check"]

#: Below this squared rotation angle (rad²) Rodrigues' coefficients use their series.
_SERIES_A2 = 1e-3

_R6, _R20, _R42, _R24, _R30, _R56 = (1.0 / k for k in (6.0, 20.0, 42.0, 24.0, 30.0, 56.0))

#: No ``fastmath``: it lets LLVM reassociate and fuse multiply-adds per compilation, so
#: the cached and a fresh compilation (and ``core`` vs ``core_serial``) gave different
#: last bits (docs/reproducibility.md).  Its speed came from ``arcp`` (x/6 -> x*(1/6)),
#: written out in :func:`_coef`.
_FAST = dict(cache=True, inline="always", error_model="numpy")


@numba.njit(cache=True)
def time_check(t, rtol):  # pragma: no cover - compiled
    """One pass each over ``t``: ``(code, i, dt)`` with code 0 ok, 1 ``t[i+1] <= t[i]``
    (first such i), 2 ``|t[i+1] - t[i] - dt| > rtol*dt`` (first such i; only if
    code 1 does not apply); ``dt = (t[-1] - t[0]) / (n - 1)``."""
    n = t.size
    for i in range(n - 1):
        if not t[i + 1] > t[i]:
            return 1, i, 0.0
    dt = (t[n - 1] - t[0]) / (n - 1)
    tol = rtol * dt
    for i in range(n - 1):
        if abs((t[i + 1] - t[i]) - dt) > tol:
            return 2, i, dt
    return 0, -1, dt


@numba.njit(**_FAST)
def _coef(a2):
    if a2 < _SERIES_A2:   # by reciprocals: a division is several multiplications slow
        sa = 1.0 - a2 * _R6 * (1.0 - a2 * _R20 * (1.0 - a2 * _R42))
        ca = 0.5 - a2 * _R24 * (1.0 - a2 * _R30 * (1.0 - a2 * _R56))
    else:
        a = math.sqrt(a2)
        sa = math.sin(a) / a
        ca = (1.0 - math.cos(a)) / a2
    return sa, ca


@numba.njit(**_FAST)
def _rot(dx, dy, dz, wx, wy, wz):
    """exp(-[w×]) d (Rodrigues)."""
    sa, ca = _coef(wx * wx + wy * wy + wz * wz)
    c1x = wy * dz - wz * dy
    c1y = wz * dx - wx * dz
    c1z = wx * dy - wy * dx
    c2x = wy * c1z - wz * c1y
    c2y = wz * c1x - wx * c1z
    c2z = wx * c1y - wy * c1x
    return dx - sa * c1x + ca * c2x, dy - sa * c1y + ca * c2y, dz - sa * c1z + ca * c2z


@numba.njit(**_FAST)
def _unit(x, y, z):
    """Renormalise a vector of norm 1 + O(eps): v (3 - |v|^2)/2 (Newton step for 1/|v|)."""
    s = 1.5 - 0.5 * (x * x + y * y + z * z)
    return x * s, y * s, z * s


@numba.njit(cache=True, inline="always")
def _save(row, dbc, y, e_prev, u, uI, chain, z0, zF):
    """Pack the estimator state into ``row`` (see :func:`_load`): ``dbc`` the scalar
    state ``(dx, dy, dz, bx, by, bz, cx, cy, cz)`` (as :func:`_load` returns it)."""
    dx, dy, dz, bx, by, bz, cx, cy, cz = dbc
    row[0], row[1], row[2] = dx, dy, dz
    row[3], row[4], row[5] = bx, by, bz
    row[6], row[7], row[8] = cx, cy, cz
    for c in range(3):
        row[9 + c] = y[c]
        row[12 + c] = e_prev[c]
        row[15 + c] = u[c]
        row[18 + c] = uI[c]
    p = 21
    for A in (chain, z0, zF):
        for q in range(A.shape[0]):
            for c in range(3):
                row[p] = A[q, c]
                p += 1


@numba.njit(cache=True, inline="always")
def _load(row, y, e_prev, u, uI, chain, z0, zF):
    """Unpack a :func:`_save` row: arrays filled in place, (d, b, c) returned."""
    for c in range(3):
        y[c] = row[9 + c]
        e_prev[c] = row[12 + c]
        u[c] = row[15 + c]
        uI[c] = row[18 + c]
    p = 21
    for A in (chain, z0, zF):
        for q in range(A.shape[0]):
            for c in range(3):
                A[q, c] = row[p]
                p += 1
    return row[0], row[1], row[2], row[3], row[4], row[5], row[6], row[7], row[8]


@numba.njit(**_FAST)
def _df2t3(b, a, z, x0, x1, x2):
    """One transposed direct-form-II step of ``b/a`` on three channels; ``z`` (L-1, 3) in place."""
    L = b.size
    y0 = b[0] * x0
    y1 = b[0] * x1
    y2 = b[0] * x2
    if L > 1:
        y0 += z[0, 0]
        y1 += z[0, 1]
        y2 += z[0, 2]
        for q in range(L - 1):
            n0 = 0.0
            n1 = 0.0
            n2 = 0.0
            if q + 1 < L - 1:
                n0, n1, n2 = z[q + 1, 0], z[q + 1, 1], z[q + 1, 2]
            z[q, 0] = b[q + 1] * x0 - a[q + 1] * y0 + n0
            z[q, 1] = b[q + 1] * x1 - a[q + 1] * y1 + n1
            z[q, 2] = b[q + 1] * x2 - a[q + 1] * y2 + n2
    return y0, y1, y2


@numba.njit(**_FAST)
def _sos3(sos, z, x0, x1, x2):
    """One step of second-order sections (DF2T) on three channels; ``z`` (2·n_s, 3)."""
    for s in range(sos.shape[0]):
        y0 = sos[s, 0] * x0 + z[2 * s, 0]
        y1 = sos[s, 0] * x1 + z[2 * s, 1]
        y2 = sos[s, 0] * x2 + z[2 * s, 2]
        z[2 * s, 0] = sos[s, 1] * x0 - sos[s, 4] * y0 + z[2 * s + 1, 0]
        z[2 * s, 1] = sos[s, 1] * x1 - sos[s, 4] * y1 + z[2 * s + 1, 1]
        z[2 * s, 2] = sos[s, 1] * x2 - sos[s, 4] * y2 + z[2 * s + 1, 2]
        z[2 * s + 1, 0] = sos[s, 2] * x0 - sos[s, 5] * y0
        z[2 * s + 1, 1] = sos[s, 2] * x1 - sos[s, 5] * y1
        z[2 * s + 1, 2] = sos[s, 2] * x2 - sos[s, 5] * y2
        x0, x1, x2 = y0, y1, y2
    return x0, x1, x2


@numba.njit(cache=True, error_model="numpy")
def _one(r, inputs, p, diag, out):
    """Run run ``r``.  ``inputs = (G, Fz, d0, b0, avbad)``: G, Fz (R, n, 3); d0, b0 (R, 3);
    avbad (R, n) bool.  ``out = (down, bias, turn, gv, av, bad, gated)``: down, bias, gv,
    av (R, n, 3), turn, gated (R, n) filled in place (gv, av only if ``diag``);
    ``bad[r]`` is set to the first sample whose specific force is (numerically) zero,
    else -1.  ``p`` is the :class:`~workbench.estimators.level1.plan.Level1Params`."""
    G, Fz, d0, b0, avbad = inputs
    down, bias, turn, gv, av, bad, gated = out
    dt, loop, cal, gonly, kcal = p.dt, p.loop, p.calibration, p.gyros_only, p.kcal
    use_turn, thr, thr_off, tbeta, nrb = p.turn, p.turn_on, p.turn_off, p.turn_beta, p.rollback
    nhold, use_agate, agate, grav = p.holdoff, p.accel_gate, p.accel_limit, p.gravity
    use_cgate, cgate, use_nmax, nmax = p.angle_gate, p.cos_angle, p.timeout, p.timeout_samples
    alpha, k, cb, ca, c0, fsos = p.gate_alpha, p.k, p.cb, p.ca, p.c0, p.sos
    n = G.shape[1]
    m = k.size
    L0 = cb.size
    LF = 2 * fsos.shape[0] + 1  # state rows of the sections + 1
    h = 0.5 * dt
    den = 1.0 / (1.0 + c0 * h)
    rdt = 1.0 / dt
    bad[r] = -1
    if Fz[r, 0, 0] ** 2 + Fz[r, 0, 1] ** 2 + Fz[r, 0, 2] ** 2 < ZERO_F2:
        bad[r] = 0
    chain = np.zeros((max(m, 1), 3))
    z0 = np.zeros((max(L0 - 1, 1), 3))
    zF = np.zeros((max(LF - 1, 1), 3))
    e_prev = np.zeros(3)
    u = np.zeros(3)
    uI = np.zeros(3)
    y = np.zeros(3)
    dx, dy, dz = d0[r, 0], d0[r, 1], d0[r, 2]
    gx, gy, gz = dx, dy, dz
    cx, cy, cz = dx, dy, dz
    bx, by, bz = b0[r, 0], b0[r, 1], b0[r, 2]
    down[r, 0, 0], down[r, 0, 1], down[r, 0, 2] = dx, dy, dz
    bias[r, 0, 0], bias[r, 0, 1], bias[r, 0, 2] = bx, by, bz
    if diag:
        gv[r, 0, 0], gv[r, 0, 1], gv[r, 0, 2] = gx, gy, gz
        f0x, f0y, f0z = Fz[r, 0, 0], Fz[r, 0, 1], Fz[r, 0, 2]
        s0 = -1.0 / math.sqrt(f0x * f0x + f0y * f0y + f0z * f0z)
        av[r, 0, 0], av[r, 0, 1], av[r, 0, 2] = f0x * s0, f0y * s0, f0z * s0
    rbar = (G[r, 0, 0] - bx) * dx + (G[r, 0, 1] - by) * dy + (G[r, 0, 2] - bz) * dz
    turning = False
    if use_turn:
        turning = abs(rbar) > thr
    turn[r, 0] = turning
    # ring of the estimator states after the last nrb + 1 samples (rollback)
    nI = chain.shape[0]
    n0 = z0.shape[0]
    nF = zF.shape[0]
    ring = np.empty((nrb + 1 if nrb > 0 else 1, 21 + 3 * (nI + n0 + nF)))
    if nrb > 0:
        _save(ring[0], (dx, dy, dz, bx, by, bz, cx, cy, cz), y, e_prev, u, uI, chain, z0, zF)
    streak = 0
    trusted = nhold
    gated[r, 0] = False
    count = 0
    gating = use_agate or use_cgate
    hx, hy, hz = Fz[r, 0, 0], Fz[r, 0, 1], Fz[r, 0, 2]
    hn = 0.0
    for i in range(1, n):
        wx = 0.5 * (G[r, i - 1, 0] + G[r, i, 0])
        wy = 0.5 * (G[r, i - 1, 1] + G[r, i, 1])
        wz = 0.5 * (G[r, i - 1, 2] + G[r, i, 2])
        if diag:
            gx, gy, gz = _rot(gx, gy, gz, dt * wx, dt * wy, dt * wz)
            gx, gy, gz = _unit(gx, gy, gz)
        wcx, wcy, wcz = wx - bx, wy - by, wz - bz
        onset = False
        if use_turn:
            rk = wcx * dx + wcy * dy + wcz * dz
            rbar = (1.0 - tbeta) * rbar + tbeta * rk if tbeta < 1.0 else rk
            now = abs(rbar) > (thr_off if turning else thr)
            onset = now and not turning
            turning = now
        turn_on = not turning
        # accelerometer vertical
        fx, fy, fz = Fz[r, i, 0], Fz[r, i, 1], Fz[r, i, 2]
        f2 = fx * fx + fy * fy + fz * fz
        if f2 < ZERO_F2 and bad[r] < 0:
            bad[r] = i
        s = -1.0 / math.sqrt(f2)
        ax, ay, az = fx * s, fy * s, fz * s
        # acceleration-disturbance gate on the rotation-compensated low-passed f
        cond = False
        if gating:
            if alpha < 1.0:
                gx_, gy_, gz_ = _rot(hx, hy, hz, dt * wcx, dt * wcy, dt * wcz)
                hx = (1.0 - alpha) * gx_ + alpha * fx
                hy = (1.0 - alpha) * gy_ + alpha * fy
                hz = (1.0 - alpha) * gz_ + alpha * fz
            else:
                hx, hy, hz = fx, fy, fz
            hn = math.sqrt(hx * hx + hy * hy + hz * hz)
        if use_agate:
            cond = abs(hn - grav) > agate
        if use_cgate:
            if loop:
                px, py, pz = _rot(dx, dy, dz, dt * wcx + h * u[0], dt * wcy + h * u[1],
                                  dt * wcz + h * u[2])
            else:
                px, py, pz = _rot(cx, cy, cz, dt * wcx, dt * wcy, dt * wcz)
                px, py, pz = _unit(px, py, pz)
                px, py, pz = _rot(px, py, pz, -y[0], -y[1], -y[2])
            if -(hx * px + hy * py + hz * pz) < cgate * hn:
                cond = True
        cut = cond
        if use_nmax and count >= nmax:
            cut = False
        if cond:
            count += 1
        else:
            count = 0
        if avbad[r, i]:  # flagged samples (e.g. clipping): always cut, calibration frozen
            cut = True
            cond = True
        on = turn_on and not cut
        ok = turn_on and not cond
        if ok:
            trusted += 1
        else:
            trusted = 0
        gated[r, i] = cut
        if onset and nrb > 0 and streak > 0:
            # restore the state before the roll-in and re-run it on the gyros alone
            M = min(nrb, streak)
            dx, dy, dz, bx, by, bz, cx, cy, cz = _load(ring[(i - 1 - M) % (nrb + 1)], y,
                                                        e_prev, u, uI, chain, z0, zF)
            for j in range(i - M, i):
                vx = 0.5 * (G[r, j - 1, 0] + G[r, j, 0]) - bx
                vy = 0.5 * (G[r, j - 1, 1] + G[r, j, 1]) - by
                vz = 0.5 * (G[r, j - 1, 2] + G[r, j, 2]) - bz
                if loop:
                    qx, qy, qz = 0.0, 0.0, 0.0
                    if not gonly:
                        qx, qy, qz = uI[0], uI[1], uI[2]
                    dx, dy, dz = _rot(dx, dy, dz, dt * vx + 2.0 * h * qx,
                                      dt * vy + 2.0 * h * qy, dt * vz + 2.0 * h * qz)
                    dx, dy, dz = _unit(dx, dy, dz)
                    u[0], u[1], u[2] = qx, qy, qz
                else:
                    cx, cy, cz = _rot(cx, cy, cz, dt * vx, dt * vy, dt * vz)
                    cx, cy, cz = _unit(cx, cy, cz)
                    dx, dy, dz = _rot(cx, cy, cz, -y[0], -y[1], -y[2])
                    dx, dy, dz = _unit(dx, dy, dz)
            wcx, wcy, wcz = wx - bx, wy - by, wz - bz
        rx = 0.0
        ry = 0.0
        rz = 0.0
        ux = 0.0
        uy = 0.0
        uz = 0.0
        if loop:
            # held correction while disconnected: 0 in a turn on the gyros alone, else u_I
            if not (gonly and turning):
                ux, uy, uz = uI[0], uI[1], uI[2]
            if on:
                qx, qy, qz = u[0], u[1], u[2]
            else:
                qx, qy, qz = 2.0 * ux, 2.0 * uy, 2.0 * uz
            Dx, Dy, Dz = dt * wcx + h * qx, dt * wcy + h * qy, dt * wcz + h * qz
            mx, my, mz = _rot(dx, dy, dz, Dx, Dy, Dz)
            if on:
                emx = ay * mz - az * my
                emy = az * mx - ax * mz
                emz = ax * my - ay * mx
                # free response of C_d
                fr0 = 0.0
                fr1 = 0.0
                fr2 = 0.0
                if L0 > 1:
                    fr0, fr1, fr2 = z0[0, 0], z0[0, 1], z0[0, 2]
                xp0, xp1, xp2 = e_prev[0], e_prev[1], e_prev[2]
                xn0 = 0.0
                xn1 = 0.0
                xn2 = 0.0
                for j in range(m):
                    i0 = chain[j, 0] + h * (xp0 + xn0)
                    i1 = chain[j, 1] + h * (xp1 + xn1)
                    i2 = chain[j, 2] + h * (xp2 + xn2)
                    fr0 += k[j] * i0
                    fr1 += k[j] * i1
                    fr2 += k[j] * i2
                    xp0, xp1, xp2 = chain[j, 0], chain[j, 1], chain[j, 2]
                    xn0, xn1, xn2 = i0, i1, i2
                sd = fr0 * mx + fr1 * my + fr2 * mz
                ex = (emx - h * (fr0 - sd * mx)) * den
                ey = (emy - h * (fr1 - sd * my)) * den
                ez = (emz - h * (fr2 - sd * mz)) * den
                # integrator chain step
                ui0 = 0.0
                ui1 = 0.0
                ui2 = 0.0
                xp0, xp1, xp2 = e_prev[0], e_prev[1], e_prev[2]
                xn0, xn1, xn2 = ex, ey, ez
                for j in range(m):
                    o0, o1, o2 = chain[j, 0], chain[j, 1], chain[j, 2]
                    chain[j, 0] = o0 + h * (xp0 + xn0)
                    chain[j, 1] = o1 + h * (xp1 + xn1)
                    chain[j, 2] = o2 + h * (xp2 + xn2)
                    ui0 += k[j] * chain[j, 0]
                    ui1 += k[j] * chain[j, 1]
                    ui2 += k[j] * chain[j, 2]
                    xp0, xp1, xp2 = o0, o1, o2
                    xn0, xn1, xn2 = chain[j, 0], chain[j, 1], chain[j, 2]
                # C0_d (DF2T)
                y0, y1, y2 = _df2t3(cb, ca, z0, ex, ey, ez)
                e_prev[0], e_prev[1], e_prev[2] = ex, ey, ez
                uI[0], uI[1], uI[2] = ui0, ui1, ui2
                u[0], u[1], u[2] = ui0 + y0, ui1 + y1, ui2 + y2
                rx = -0.5 * (qx + u[0])
                ry = -0.5 * (qy + u[1])
                rz = -0.5 * (qz + u[2])
                # one rotation from d_{k-1} by the whole step (no split: exact stationarity)
                mx, my, mz = _rot(dx, dy, dz, Dx + h * u[0], Dy + h * u[1], Dz + h * u[2])
            else:
                u[0], u[1], u[2] = ux, uy, uz
            dx, dy, dz = _unit(mx, my, mz)
        else:
            cx, cy, cz = _rot(cx, cy, cz, dt * wcx, dt * wcy, dt * wcz)
            cx, cy, cz = _unit(cx, cy, cz)
            if on:
                # delta = angle * unit(dc x dav)
                vx = cy * az - cz * ay
                vy = cz * ax - cx * az
                vz = cx * ay - cy * ax
                sn = math.sqrt(vx * vx + vy * vy + vz * vz)
                sc = 0.0
                if sn > 0.0:
                    sc = math.atan2(sn, cx * ax + cy * ay + cz * az) / sn
                x0, x1, x2 = vx * sc, vy * sc, vz * sc
                y0, y1, y2 = _sos3(fsos, zF, x0, x1, x2)
                rx = (y0 - y[0]) * rdt
                ry = (y1 - y[1]) * rdt
                rz = (y2 - y[2]) * rdt
                y[0], y[1], y[2] = y0, y1, y2
            dx, dy, dz = _rot(cx, cy, cz, -y[0], -y[1], -y[2])
            dx, dy, dz = _unit(dx, dy, dz)
        if cal and ok and trusted > nhold:
            # (calibrated gyro rate - rate of the estimate), projected on the tilt plane
            wd = rx * dx + ry * dy + rz * dz
            bx += kcal * (rx - wd * dx)
            by += kcal * (ry - wd * dy)
            bz += kcal * (rz - wd * dz)
        if nrb > 0:
            _save(ring[i % (nrb + 1)], (dx, dy, dz, bx, by, bz, cx, cy, cz), y, e_prev, u, uI,
                  chain, z0, zF)
        if on:
            streak += 1
        else:
            streak = 0
        down[r, i, 0], down[r, i, 1], down[r, i, 2] = dx, dy, dz
        if loop and not cal:
            bias[r, i, 0] = bx - uI[0]
            bias[r, i, 1] = by - uI[1]
            bias[r, i, 2] = bz - uI[2]
        else:
            bias[r, i, 0], bias[r, i, 1], bias[r, i, 2] = bx, by, bz
        if diag:
            gv[r, i, 0], gv[r, i, 1], gv[r, i, 2] = gx, gy, gz
            av[r, i, 0], av[r, i, 1], av[r, i, 2] = ax, ay, az
        turn[r, i] = turning


@numba.njit(cache=True, parallel=True)
def core(inputs, p, diag, out):
    """All runs, distributed over threads (``numba.prange``); see :func:`_one`."""
    for r in numba.prange(inputs[0].shape[0]):
        _one(r, inputs, p, diag, out)


@numba.njit(cache=True)
def core_serial(inputs, p, diag, out):
    """All runs in the calling thread; see :func:`_one`."""
    for r in range(inputs[0].shape[0]):
        _one(r, inputs, p, diag, out)


def run(plan, diagnostics: bool = True):
    """Run :func:`core` for a :class:`~workbench.estimators.level1.plan.Plan`.

    Returns ``(down, bias, turn, gv, av, bad, gated)``; with ``diagnostics=False``
    the GV-alone and AV-alone outputs are not computed (``gv``, ``av`` are None).
    """
    R, n, _ = plan.gyro.shape
    shape = (R, n, 3) if diagnostics else (1, 1, 3)
    out = (np.empty((R, n, 3)), np.empty((R, n, 3)), np.empty((R, n), dtype=np.bool_),
           np.empty(shape), np.empty(shape), np.empty(R, dtype=np.int64),
           np.empty((R, n), dtype=np.bool_))
    inputs = (plan.gyro, plan.f, plan.d0, plan.b0, plan.av_invalid)
    kernel = core if R > 1 else core_serial
    kernel(inputs, plan.params, bool(diagnostics), out)
    down, bias, turn, gv, av, bad, gated = out
    if not diagnostics:
        gv = av = None
    return down, bias, turn, gv, av, bad, gated
