"""Compiled closed-loop trial: RK4 plant, controller evaluated at every sample.

The controller is the output feedback of the paper's form (eq. 7, feedback part)

    u_k = uff_k + u_fb,k,   u_fb,k = Gamma_k * sum_i Ups_i (y_d^(i)(t_k) - y^(i)(t_k)),   i = 0, 1, 2,

with ``Gamma_k`` either ``scale * D_nom^{-1}(x_k)`` (Theorem 2, ``scale = 1``), a constant
matrix, or absent. In ``model`` mode the acceleration term is resolved exactly: ``y'' `` is
the plant's output acceleration under ``u_k`` itself, so ``u_fb`` solves the algebraic loop
``(I + Gamma Ups_2 D(x)) u_fb = Gamma (...)`` (eqs. 33-34; Newton iterations when the input
enters through a nonlinear spring). In ``measured`` mode the controller sees only noisy joint
positions: a causal third-order state-variable filter estimates y, y', y'' and the estimate
used at sample k includes measurements up to k-1 (one sample of delay).

Status codes returned by :func:`run_trial`: 0 ok, 1 non-finite state, 2 state bound
exceeded, 3 singular decoupling matrix, 4 mass matrix not positive definite,
5 algebraic loop did not converge.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..model.kernels import cho_solve, cholesky, decoupling, input_force, input_jacobian_columns, \
    mass_and_bias, rk4_step

_JIT = dict(cache=True, nogil=True)

FB_NONE = 0
FB_DINV = 1
FB_CONST = 2
MODE_MODEL = 0
MODE_MEASURED = 1

STATUS_MESSAGES = {
    0: "ok",
    1: "the state became non-finite",
    2: "the state left the allowed bounds (|q| or |qd| too large): the trial blew up",
    3: "the decoupling matrix D(x) became singular (Assumption A2 fails)",
    4: "the mass matrix is not positive definite",
    5: "the implicit feedback (algebraic loop of eq. 7) did not converge",
}


@nb.njit(**_JIT)
def _solve_small(A, b, x):
    """Solve the small dense system A x = b by Gaussian elimination with partial pivoting."""
    m = A.shape[0]
    W = A.copy()
    r = b.copy()
    for c in range(m):
        piv = c
        best = abs(W[c, c])
        for i in range(c + 1, m):
            if abs(W[i, c]) > best:
                best = abs(W[i, c])
                piv = i
        if best == 0.0 or not np.isfinite(best):
            return False
        if piv != c:
            for j in range(m):
                t = W[c, j]
                W[c, j] = W[piv, j]
                W[piv, j] = t
            t = r[c]
            r[c] = r[piv]
            r[piv] = t
        for i in range(c + 1, m):
            f = W[i, c] / W[c, c]
            for j in range(c, m):
                W[i, j] -= f * W[c, j]
            r[i] -= f * r[c]
    for i in range(m - 1, -1, -1):
        v = r[i]
        for j in range(i + 1, m):
            v -= W[i, j] * x[j]
        x[i] = v / W[i, i]
    return True


@nb.njit(**_JIT)
def _invert_small(A, Ainv):
    m = A.shape[0]
    e = np.zeros(m)
    x = np.empty(m)
    for j in range(m):
        e[:] = 0.0
        e[j] = 1.0
        if not _solve_small(A, e, x):
            return False
        for i in range(m):
            Ainv[i, j] = x[i]
    return True


@nb.njit(**_JIT)
def run_trial(ph, pg, pd, pc, pk, pa, pe,
              nh, ng, nd, nc, nk, na, ne,
              C, q0, qd0, dt, uff, yd, fb_mode, gamma_const, gamma_scale, ups,
              meas_mode, noise, Ad, Bd, z0, qmax, qdmax,
              Q, QD, QDD, Y, YM, U, UFB):
    """Simulate one closed-loop trial; fills the output arrays and returns ``(status, last)``.

    Arrays have time along axis 0 with K = steps + 1 samples: ``uff`` (K, m), ``yd`` (K, 3, m),
    ``noise`` (K, n) position noise [rad]; outputs ``Q``, ``QD``, ``QDD`` (K, n), ``Y`` (K, 3, m)
    true output and derivatives, ``YM`` (K, 3, m) what the controller used, ``U``, ``UFB`` (K, m).
    ``last`` is the index of the last valid sample.
    """
    K = uff.shape[0]
    n = q0.shape[0]
    m = uff.shape[1]
    q = q0.copy()
    qd = qd0.copy()
    qn = np.empty(n)
    qdn = np.empty(n)
    qm = np.empty(n)
    Dn = np.empty((m, m))
    G = np.empty((m, m))
    Dp = np.empty((m, m))
    M = np.empty((n, n))
    L = np.empty((n, n))
    N = np.empty(n)
    f = np.empty(n)
    a0 = np.empty(n)
    qdd = np.empty(n)
    Bu = np.empty((n, m))
    col = np.empty(n)
    x = np.empty(n)
    E = np.empty(m)
    rhs = np.empty(m)
    du = np.empty(m)
    ufb = np.zeros(m)
    u = np.empty(m)
    uprev = uff[0].copy()
    J = np.empty((m, m))
    z = z0.copy()  # filter state (3, m): estimates of y, y', y''
    zn = np.empty((3, m))
    ymeas = np.empty(m)
    status = 0
    last = -1
    for k in range(K):
        # --- measurement
        for i in range(n):
            qm[i] = q[i] + noise[k, i]
        for r in range(m):
            v = 0.0
            for i in range(n):
                v += C[r, i] * qm[i]
            ymeas[r] = v
        # --- gain
        if fb_mode == FB_DINV:
            if not decoupling(qm, uprev, C, nh, ng, nd, nc, nk, na, ne, Dn):
                status = 4
                break
            if not _invert_small(Dn, G):
                status = 3
                break
            for i in range(m):
                for j in range(m):
                    G[i, j] *= gamma_scale
        elif fb_mode == FB_CONST:
            for i in range(m):
                for j in range(m):
                    G[i, j] = gamma_const[i, j]
        # --- plant terms at the true state
        mass_and_bias(q, qd, ph, pg, pd, pc, pk, M, N)
        if not cholesky(M, L):
            status = 4
            break
        # --- feedback
        for r in range(m):
            ufb[r] = 0.0
        if meas_mode == MODE_MEASURED:
            for r in range(m):
                YM[k, 0, r] = z[0, r]
                YM[k, 1, r] = z[1, r]
                YM[k, 2, r] = z[2, r]
            if fb_mode != FB_NONE:
                for r in range(m):
                    E[r] = (ups[0] * (yd[k, 0, r] - z[0, r]) + ups[1] * (yd[k, 1, r] - z[1, r])
                            + ups[2] * (yd[k, 2, r] - z[2, r]))
                for i in range(m):
                    v = 0.0
                    for j in range(m):
                        v += G[i, j] * E[j]
                    ufb[i] = v
            for r in range(m):
                u[r] = uff[k, r] + ufb[r]
        else:
            # E = Ups0 e0 + Ups1 e1 + Ups2 y''_d, with y measured (noisy), y' exact
            for r in range(m):
                yv = 0.0
                for i in range(n):
                    yv += C[r, i] * qd[i]
                YM[k, 0, r] = ymeas[r]
                YM[k, 1, r] = yv
                E[r] = ups[0] * (yd[k, 0, r] - ymeas[r]) + ups[1] * (yd[k, 1, r] - yv) + ups[2] * yd[k, 2, r]
            converged = fb_mode == FB_NONE
            if fb_mode != FB_NONE:
                for it in range(30):
                    for r in range(m):
                        u[r] = uff[k, r] + ufb[r]
                    input_force(q, u, pc, pk, pa, pe, f)
                    for i in range(n):
                        f[i] -= N[i]
                    cho_solve(L, f, a0)
                    input_jacobian_columns(q, u, pc, pk, pa, pe, Bu)
                    for a in range(m):
                        for i in range(n):
                            col[i] = Bu[i, a]
                        cho_solve(L, col, x)
                        for r in range(m):
                            v = 0.0
                            for i in range(n):
                                v += C[r, i] * x[i]
                            Dp[r, a] = v
                    # residual R = u_fb - G (E - Ups2 y''(u))
                    for r in range(m):
                        v = 0.0
                        for i in range(n):
                            v += C[r, i] * a0[i]
                        rhs[r] = E[r] - ups[2] * v
                    big = 0.0
                    for i in range(m):
                        v = ufb[i]
                        for j in range(m):
                            v -= G[i, j] * rhs[j]
                        du[i] = v
                        if abs(v) > big:
                            big = abs(v)
                    scale = 1.0
                    for i in range(m):
                        if abs(ufb[i]) > scale:
                            scale = abs(ufb[i])
                    if big <= 1e-12 * scale:
                        converged = True
                        break
                    # Jacobian I + G Ups2 Dp
                    for i in range(m):
                        for j in range(m):
                            v = 0.0
                            for l in range(m):
                                v += G[i, l] * Dp[l, j]
                            J[i, j] = ups[2] * v + (1.0 if i == j else 0.0)
                    if not _solve_small(J, du, rhs):
                        break
                    for i in range(m):
                        ufb[i] -= rhs[i]
            if not converged:
                status = 5
                break
            for r in range(m):
                u[r] = uff[k, r] + ufb[r]
        # --- accelerations under the applied input
        input_force(q, u, pc, pk, pa, pe, f)
        for i in range(n):
            f[i] -= N[i]
        cho_solve(L, f, qdd)
        for i in range(n):
            Q[k, i] = q[i]
            QD[k, i] = qd[i]
            QDD[k, i] = qdd[i]
        for r in range(m):
            y0 = 0.0
            y1 = 0.0
            y2 = 0.0
            for i in range(n):
                y0 += C[r, i] * q[i]
                y1 += C[r, i] * qd[i]
                y2 += C[r, i] * qdd[i]
            Y[k, 0, r] = y0
            Y[k, 1, r] = y1
            Y[k, 2, r] = y2
            if meas_mode == MODE_MODEL:
                YM[k, 2, r] = y2
            U[k, r] = u[r]
            UFB[k, r] = ufb[r]
            uprev[r] = u[r]
        last = k
        if meas_mode == MODE_MEASURED:
            # filter update with this sample's measurement: z <- Ad z + Bd y_meas
            for r in range(m):
                for i in range(3):
                    v = Bd[i] * ymeas[r]
                    for j in range(3):
                        v += Ad[i, j] * z[j, r]
                    zn[i, r] = v
            z[:, :] = zn
        if k == K - 1:
            break
        ok = rk4_step(q, qd, u, dt, ph, pg, pd, pc, pk, pa, pe, qn, qdn)
        if not ok:
            status = 4
            break
        bad = False
        out = False
        for i in range(n):
            if not (np.isfinite(qn[i]) and np.isfinite(qdn[i])):
                bad = True
            elif abs(qn[i]) > qmax or abs(qdn[i]) > qdmax:
                out = True
        if bad:
            status = 1
            break
        if out:
            status = 2
            break
        q[:] = qn
        qd[:] = qdn
    return status, last


@nb.njit(parallel=True, cache=True)
def run_batch(ph, pg, pd, pc, pk, pa, pe,
              nh, ng, nd, nc, nk, na, ne,
              C, q0, qd0, dt, uff, yd, fb_mode, gamma_const, gamma_scale, ups,
              meas_mode, noise, Ad, Bd, z0, qmax, qdmax,
              Q, QD, QDD, Y, YM, U, UFB, status, last):
    """Run B independent trials in parallel; every per-plant array has a leading axis B."""
    B = uff.shape[0]
    for b in nb.prange(B):
        s, l = run_trial(ph[b], pg[b], pd[b], pc[b], pk[b], pa[b], pe[b],
                         nh[b], ng[b], nd[b], nc[b], nk[b], na[b], ne[b],
                         C, q0[b], qd0[b], dt, uff[b], yd, fb_mode, gamma_const[b], gamma_scale, ups,
                         meas_mode, noise[b], Ad, Bd, z0[b], qmax, qdmax,
                         Q[b], QD[b], QDD[b], Y[b], YM[b], U[b], UFB[b])
        status[b] = s
        last[b] = l
