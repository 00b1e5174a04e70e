"""Lifted norm-optimal ILC pieces: sensitivity to spline coefficients, normal equations and residual, trust step."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numba as nb
import numpy as np
import scipy.linalg
import scipy.optimize

from .._jit import cache_kernels
from ..model.kernels import cho_solve, cholesky


class Linearized(NamedTuple):
    """The linearized loop along a trial, the residual's weights and signals: the lifted kernels' arguments."""

    F: np.ndarray
    G: np.ndarray
    wq: np.ndarray
    ws: np.ndarray
    wv: np.ndarray
    e: np.ndarray
    dq: np.ndarray
    qd: np.ndarray


_JIT: dict[str, Any] = dict(cache=cache_kernels(), nogil=True)


@nb.njit(**_JIT)
def _weights(k, C, wq, ws, wv, e, dq, qd, W, w):
    """The objective's weight ``W`` (nx, nx) and linear term ``w`` (nx,) at sample k.

    The residual rows of sample k are ``sqrt(wq_k) e_k``, ``sqrt(ws_k) dq_k`` and
    ``sqrt(wv_k) qd_k``; with ``x = (q, qd, z)`` their Jacobians are ``-sqrt(wq_k) C``,
    ``sqrt(ws_k) I`` on q and ``sqrt(wv_k) I`` on qd, so ``W = wq C^T C + ws I`` on the q block,
    ``wv I`` on the qd block, and ``w = -wq C^T e + ws dq`` on q, ``wv qd`` on qd.
    """
    nx = W.shape[0]
    m = C.shape[0]
    n = C.shape[1]
    for i in range(nx):
        w[i] = 0.0
        for j in range(nx):
            W[i, j] = 0.0
    for i in range(n):
        v = ws[k] * dq[k, i]
        for r in range(m):
            v -= wq[k] * C[r, i] * e[k, r]
        w[i] = v
        w[n + i] = wv[k] * qd[k, i]
        for j in range(n):
            v = 0.0
            for r in range(m):
                v += C[r, i] * C[r, j]
            W[i, j] = wq[k] * v
        W[i, i] += ws[k]
        W[n + i, n + i] = wv[k]


@nb.njit(**_JIT)
def _lifted(F, G, bidx, bval, nbasis, C, wq, ws, wv, e, dq, qd, H, g, store):
    """Lifted sensitivity to the spline coefficients and the normal equations of the objective.

    ``S_0 = 0`` and ``S_{k+1} = F_k S_k + B_k`` with ``B_k = G_k Phi_k`` (S: d x_k / d theta,
    ``nx`` by ``nt = m nbasis``), ``Phi_k`` the sparse basis row of sample k (``bidx``,
    ``bval`` (K, 4)); coefficient ``r * nbasis + b`` acts on input r. The residual rows of
    sample k are those of :func:`_weights`; ``H`` (nt, nt) receives ``J^T J = sum_k S_k^T W_k
    S_k`` and ``g`` (nt,) ``J^T r = sum_k S_k^T w_k``. ``store`` (K, 2n, nt) receives S's
    physical rows unless it has no samples. Returns False when S is not finite.

    Notes
    -----
    With the backward sums ``P_k = W_k + F_k^T P_{k+1} F_k`` and
    ``lambda_k = w_k + F_k^T lambda_{k+1}`` (``P_{K-1} = W_{K-1}``, ``lambda_{K-1} = w_{K-1}``)
    the sum over samples telescopes (``S_0 = 0``):

    .. math:: H = \\sum_{k=0}^{K-2} S_{k+1}^T P_{k+1} B_k + B_k^T P_{k+1} S_{k+1} - B_k^T P_{k+1} B_k,
              \\qquad g = \\sum_{k=0}^{K-2} B_k^T \\lambda_{k+1}.

    ``B_k`` has four nonzero columns per input (the cubic B-splines active at t_k), so a
    sample costs O(nt nx) instead of the O(nt^2) of adding ``S_k^T W_k S_k``: the adjoint of
    the lifted system. Only the basis functions whose support has started are propagated
    (the map is causal).
    """
    K = bidx.shape[0]
    nx = F.shape[1]
    m = G.shape[2]
    n = dq.shape[1]
    nt = m * nbasis
    # backward: P_k and lambda_k
    P = np.empty((K, nx, nx))
    lam = np.empty((K, nx))
    W = np.empty((nx, nx))
    w = np.empty(nx)
    T = np.empty((nx, nx))
    for kk in range(K - 1):
        k = K - 1 - kk
        _weights(k, C, wq, ws, wv, e, dq, qd, W, w)
        if k == K - 1:
            for i in range(nx):
                lam[k, i] = w[i]
                for j in range(nx):
                    P[k, i, j] = W[i, j]
            continue
        for i in range(nx):
            for j in range(nx):
                v = 0.0
                for l in range(nx):
                    v += P[k + 1, i, l] * F[k, l, j]
                T[i, j] = v
        for i in range(nx):
            v = w[i]
            for l in range(nx):
                v += F[k, l, i] * lam[k + 1, l]
            lam[k, i] = v
            for j in range(nx):
                v = W[i, j]
                for l in range(nx):
                    v += F[k, l, i] * T[l, j]
                P[k, i, j] = v
    # forward: S_{k+1} and the sums; H holds A = sum_k B_k^T P_{k+1} (S_{k+1} - B_k / 2) until the end
    S = np.zeros((nx, nt))
    Sn = np.zeros((nx, nt))
    pg = np.empty((m, nx))
    gpg = np.empty((m, m))
    u = np.zeros(nt)
    H[:, :] = 0.0
    g[:] = 0.0
    keep = store.shape[0] > 0
    if keep:
        store[0, :, :] = 0.0
    hi = 0
    for k in range(K - 1):
        hk = max(hi, bidx[k, 3] + 1)
        # row views from the input's first column, indexed from 0: the loops then have provably
        # nonnegative indices (no wraparound select) and compile to vector instructions
        for i in range(nx):
            for r in range(m):
                lo = r * nbasis
                dst = Sn[i, lo : lo + nbasis]
                f = F[k, i, 0]
                src = S[0, lo : lo + nbasis]
                for c in range(hi):
                    dst[c] = f * src[c]
                for j in range(1, nx):
                    f = F[k, i, j]
                    src = S[j, lo : lo + nbasis]
                    for c in range(hi):
                        dst[c] += f * src[c]
                for c in range(hi, hk):
                    dst[c] = 0.0
                for b in range(4):
                    dst[bidx[k, b]] += G[k, i, r] * bval[k, b]
        hi = hk
        S, Sn = Sn, S
        for r in range(m):
            for i in range(nx):
                v = 0.0
                for j in range(nx):
                    v += P[k + 1, i, j] * G[k, j, r]
                pg[r, i] = v
        for r in range(m):
            for s in range(m):
                v = 0.0
                for i in range(nx):
                    v += G[k, i, r] * pg[s, i]
                gpg[r, s] = v
        for r in range(m):
            gl = 0.0
            for i in range(nx):
                gl += G[k, i, r] * lam[k + 1, i]
            # u = S_{k+1}^T P_{k+1} G_k e_r, shared by the four coefficients of input r active at t_k
            for s in range(m):
                lo = s * nbasis
                us = u[lo : lo + nbasis]
                f = pg[r, 0]
                src = S[0, lo : lo + nbasis]
                for c in range(hi):
                    us[c] = f * src[c]
                for i in range(1, nx):
                    f = pg[r, i]
                    src = S[i, lo : lo + nbasis]
                    for c in range(hi):
                        us[c] += f * src[c]
            for b in range(4):
                col = r * nbasis + bidx[k, b]
                vb = bval[k, b]
                g[col] += vb * gl
                for s in range(m):
                    lo = s * nbasis
                    row = H[col, lo : lo + nbasis]
                    us = u[lo : lo + nbasis]
                    for c in range(hi):
                        row[c] += vb * us[c]
                    for b2 in range(4):
                        row[bidx[k, b2]] -= 0.5 * vb * bval[k, b2] * gpg[r, s]
        if keep:
            for i in range(2 * n):
                for c in range(nt):
                    store[k + 1, i, c] = S[i, c]
    for i in range(nt):
        for j in range(i + 1):
            v = H[i, j] + H[j, i]
            H[i, j] = v
            H[j, i] = v
    for i in range(nt):
        if not np.isfinite(g[i]) or not np.isfinite(H[i, i]):
            return False
    return True


@nb.njit(**_JIT)
def _lifted_gradient(F, G, bidx, bval, nbasis, C, wq, ws, wv, e, dq, qd, theta, grad):
    """``J^T (r + J theta)`` into ``grad`` (nt,) without forming J or ``J^T J``; returns ``||r + J theta||^2``.

    The residual rows and their Jacobian J are those of :func:`_lifted` (``r`` the rows of
    :func:`_weights` at the recorded trial). Forward, the linearized loop's response
    ``dx_{k+1} = F_k dx_k + G_k Phi_k theta`` (``dx_0 = 0``) gives the residual ``r + J theta``
    sample by sample; backward, ``lambda_k = w_k + F_k^T lambda_{k+1}`` (``w_k`` its rows times
    their Jacobian in x) and ``grad = sum_k Phi_k^T G_k^T lambda_{k+1}``: one pass each way,
    O(K nx^2), the product with J and its transpose as the adjoint computes them.
    """
    K = bidx.shape[0]
    nx = F.shape[1]
    m = G.shape[2]
    n = dq.shape[1]
    w = np.zeros((K, nx))
    dx = np.zeros(nx)
    nxt = np.empty(nx)
    du = np.empty(m)
    cq = np.empty(m)
    cost = 0.0
    for k in range(K):
        # the residual rows of sample k at dx_k, and their Jacobian's transpose times them
        for r in range(m):
            v = e[k, r]
            for i in range(n):
                v -= C[r, i] * dx[i]
            cq[r] = v
            cost += wq[k] * v * v
        for i in range(n):
            v = 0.0
            for r in range(m):
                v -= C[r, i] * cq[r]
            a = dq[k, i] + dx[i]
            b = qd[k, i] + dx[n + i]
            cost += ws[k] * a * a + wv[k] * b * b
            w[k, i] = wq[k] * v + ws[k] * a
            w[k, n + i] = wv[k] * b
        if k == K - 1:
            break
        for r in range(m):
            v = 0.0
            for b in range(4):
                v += bval[k, b] * theta[r * nbasis + bidx[k, b]]
            du[r] = v
        for i in range(nx):
            v = 0.0
            for j in range(nx):
                v += F[k, i, j] * dx[j]
            for r in range(m):
                v += G[k, i, r] * du[r]
            nxt[i] = v
        for i in range(nx):
            dx[i] = nxt[i]
    lam = w[K - 1].copy()
    nl = np.empty(nx)
    grad[:] = 0.0
    for kk in range(K - 1):
        k = K - 2 - kk
        # lam holds lambda_{k+1}
        for r in range(m):
            v = 0.0
            for i in range(nx):
                v += G[k, i, r] * lam[i]
            for b in range(4):
                grad[r * nbasis + bidx[k, b]] += bval[k, b] * v
        for i in range(nx):
            v = w[k, i]
            for l in range(nx):
                v += F[k, l, i] * lam[l]
            nl[i] = v
        for i in range(nx):
            lam[i] = nl[i]
    return cost


@nb.njit(**_JIT)
def _trust_step(H, g, M, radius, theta, mu_out):
    """Minimize ``2 g^T theta + theta^T H theta`` subject to ``theta^T M theta <= radius^2`` into ``theta``.

    H and M symmetric positive definite. More-Sorensen: ``(H + mu M) theta = -g`` with mu = 0
    if that step is inside, else Newton's method on ``1/||theta||_M - 1/radius`` for mu > 0;
    ``mu_out[0]`` receives mu. Returns 0, or 1 if ``H + mu M`` is not positive definite.
    """
    n = g.shape[0]
    A = np.empty((n, n))
    L = np.empty((n, n))
    b = np.empty(n)
    w = np.empty(n)
    Mt = np.empty(n)
    for i in range(n):
        b[i] = -g[i]
    mu = 0.0
    mu_out[0] = 0.0
    for _ in range(100):
        for i in range(n):
            for j in range(n):
                A[i, j] = H[i, j] + mu * M[i, j]
        if not cholesky(A, L):
            return 1
        cho_solve(L, b, theta)
        for i in range(n):
            v = 0.0
            for j in range(n):
                v += M[i, j] * theta[j]
            Mt[i] = v
        nrm2 = 0.0
        for i in range(n):
            nrm2 += theta[i] * Mt[i]
        nrm = math.sqrt(max(nrm2, 0.0))
        mu_out[0] = mu
        if nrm <= radius * (1.0 + 1e-9) and (mu == 0.0 or nrm >= radius * (1.0 - 1e-6)):
            return 0
        # d ||theta||_M^2 / d mu = -2 ||L^{-1} M theta||^2
        for i in range(n):
            v = Mt[i]
            for k in range(i):
                v -= L[i, k] * w[k]
            w[i] = v / L[i, i]
        wn2 = 0.0
        for i in range(n):
            wn2 += w[i] * w[i]
        if wn2 <= 0.0:
            return 0
        mu = max(mu + (nrm2 / wn2) * (nrm - radius) / radius, 0.0)
    # not converged to the tolerance: scale onto the boundary (still a descent step)
    if nrm > radius:
        for i in range(n):
            theta[i] *= radius / nrm
    return 0


# ---------------------------------------------------------------------------------------------
# input limits (the laboratory's range and rate of the servo)


def clip_input(u: np.ndarray, limits: tuple[float, float, float] | None, dt: float) -> tuple[np.ndarray, float]:
    """``u`` (K, m) projected onto the input range and rate; returns it and the fraction of samples changed.

    ``limits = (lo, hi, rate)`` [u, u, u/s] (None: ``u`` unchanged). Every sample is clipped to
    ``[lo, hi]``, then, from the first, each within ``rate dt`` of the one before: a feasible
    input that a servo with these limits gives exactly as asked.
    """
    u = np.asarray(u, dtype=float)
    if limits is None:
        return u, 0.0
    lo, hi, rate = limits
    v = np.clip(u, lo, hi)
    if math.isfinite(rate):
        _rate_limit(v, rate * dt)
    changed = np.any(v != u, axis=1)
    return v, float(np.mean(changed))


@nb.njit(**_JIT)
def _rate_limit(v, d):
    """Each sample of ``v`` (K, m), from the second, clipped in place to within ``d`` of the one before."""
    for k in range(1, v.shape[0]):
        for j in range(v.shape[1]):
            lo = v[k - 1, j] - d
            hi = v[k - 1, j] + d
            v[k, j] = min(max(v[k, j], lo), hi)


def _worst(sel: np.ndarray, score: np.ndarray) -> list[int]:
    """In each run of consecutive True entries of ``sel``, the index of the largest ``score``."""
    idx = np.flatnonzero(sel)
    if idx.size == 0:
        return []
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    return [int(run[np.argmax(score[run])]) for run in runs]


def limit_rows(
    u0: np.ndarray,
    B,
    limits: tuple[float, float, float],
    dt: float,
    du: np.ndarray,
    margin: float,
    *,
    every: bool = False,
):
    """Linear constraints ``A theta <= b`` on a spline step ``theta`` that keep ``u0 + B theta`` in range and rate.

    ``u0`` (K, m) the base input, ``B`` the (K, nbasis) basis (sparse), ``du`` (K, m) the
    unconstrained step. Only the samples where ``u0 + du`` comes within ``margin`` of a limit
    (or beyond) give rows, one per run of consecutive such samples (the one nearest the limit or
    furthest beyond it), or with ``every`` one per such sample; the caller adds the rows of the
    samples its constrained step still violates. Returns ``(A, b)`` (dense).
    """
    lo, hi, rate = limits
    K, m = u0.shape
    nb_ = B.shape[1]
    Bd = B.toarray() if hasattr(B, "toarray") else np.asarray(B)
    rows, rhs = [], []
    u1 = u0 + du
    for r in range(m):
        cols = slice(r * nb_, (r + 1) * nb_)

        def add(sel, sign, bound, base, M, cols=cols, score=None):
            for k in np.flatnonzero(sel) if every else _worst(sel, score):
                a = np.zeros(m * nb_)
                a[cols] = sign * M[k]
                rows.append(a)
                rhs.append(sign * (bound - base[k]))

        span = hi - lo if math.isfinite(hi - lo) else 1.0
        if math.isfinite(hi):
            add(u1[:, r] > hi - margin * span, 1.0, hi, u0[:, r], Bd, score=u1[:, r])
        if math.isfinite(lo):
            add(u1[:, r] < lo + margin * span, -1.0, lo, u0[:, r], Bd, score=-u1[:, r])
        if math.isfinite(rate):
            dB = np.diff(Bd, axis=0)
            d0 = np.diff(u0[:, r])
            d1 = np.diff(u1[:, r])
            step = rate * dt
            add(d1 > (1.0 - margin) * step, 1.0, step, d0, dB, score=d1)
            add(d1 < -(1.0 - margin) * step, -1.0, -step, d0, dB, score=-d1)
    if not rows:
        return np.zeros((0, m * nb_)), np.zeros(0)
    return np.array(rows), np.array(rhs)


def least_distance_step(L: np.ndarray, half: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """``theta`` minimizing ``|L^T theta + half|^2`` subject to ``A theta <= b``; None when infeasible.

    ``L`` lower triangular. With ``x = L^T theta + half`` a least-distance problem, ``min |x|^2``
    subject to ``-W x >= -(b + W half)``, ``W = A L^-T``, solved exactly by non-negative least
    squares (Lawson and Hanson, ch. 23; :func:`scipy.optimize.nnls`).
    """
    W = scipy.linalg.solve_triangular(L, A.T, lower=True).T  # A L^-T
    E = np.vstack([-W.T, -(b + W @ half)[None, :]])
    f = np.zeros(E.shape[0])
    f[-1] = 1.0
    lam, _ = scipy.optimize.nnls(E, f, maxiter=50 * E.shape[1])
    r = E @ lam - f
    if not r[-1] < -1e-12:
        return None
    x = -r[:-1] / r[-1]
    return scipy.linalg.solve_triangular(L, x - half, lower=True, trans="T")
