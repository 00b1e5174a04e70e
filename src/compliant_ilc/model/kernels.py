"""Compiled (numba) dynamics kernels: the expressions of :mod:`.dynamics` in O(n^2) loops.

An arm is passed to the kernels as a *packed model*, the tuple returned by :func:`pack`:
``(h, gmu, damp, coeff, kappa, act, eq)`` with

* ``h`` (n, n): inertia coefficients h_ks [kg m^2];
* ``gmu`` (n,): g mu_k [N m];
* ``damp`` (n,): F_ii [N m s/rad];
* ``coeff``, ``kappa`` (n,): elastic law ``(A, kappa)`` (:mod:`.elastic`);
* ``act`` (m,) int64: actuated joint indices;
* ``eq``: 1 if the input is the motor equilibrium theta_e, 0 for torque.

``M = T^T H T`` is formed by suffix sums (``T`` lower-triangular ones), the solve is a
Cholesky factorization; ``cos(phi_k - phi_s)`` uses the addition theorem so that only
O(n) trigonometric calls are made per evaluation.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_JIT = dict(cache=True, nogil=True)


def pack(p):
    """Packed model tuple of :class:`~compliant_ilc.model.ArmParams` ``p`` for the kernels."""
    coeff, kappa = p.elastic_coefficients
    return (np.ascontiguousarray(p.inertia_coefficients),
            np.ascontiguousarray(p.gravity * p.gravity_coefficients),
            np.asarray(p.damping, dtype=np.float64).copy(),
            coeff.astype(np.float64), kappa.astype(np.float64),
            np.asarray(p.actuated, dtype=np.int64),
            np.int64(1 if p.input == "equilibrium" else 0))


def pack_batch(params):
    """Stack the packed models of a sequence of arms of equal n and m along a new axis 0."""
    packs = [pack(p) for p in params]
    out = []
    for i in range(6):
        out.append(np.ascontiguousarray(np.stack([pk[i] for pk in packs])))
    out.append(np.array([pk[6] for pk in packs], dtype=np.int64))
    return tuple(out)


@nb.njit(**_JIT)
def spring_torque(delta, A, kap):
    """Elastic torque of one joint at deflection ``delta``."""
    if kap == 0.0:
        return A * delta
    return A * np.sinh(kap * delta)


@nb.njit(**_JIT)
def spring_stiffness(delta, A, kap):
    """d tau_e / d delta of one joint."""
    if kap == 0.0:
        return A
    return A * kap * np.cosh(kap * delta)


@nb.njit(**_JIT)
def mass_and_bias(q, qd, h, gmu, damp, coeff, kappa, M, N):
    """Fill ``M`` (n, n) with M(q) and ``N`` (n,) with C qd + G + F qd + T(q) (theta_e = 0)."""
    n = q.shape[0]
    c = np.empty(n)
    s = np.empty(n)
    w2 = np.empty(n)
    phi = 0.0
    w = 0.0
    for k in range(n):
        phi += q[k]
        w += qd[k]
        c[k] = np.cos(phi)
        s[k] = np.sin(phi)
        w2[k] = w * w
    # R[k, j] = sum_{s >= j} H[k, s]; then M[i, j] = sum_{k >= i} R[k, j]
    R = np.empty((n, n))
    cab = np.empty(n)
    for k in range(n):
        acc = 0.0
        cor = 0.0
        for j in range(n - 1, -1, -1):
            hk = h[k, j]
            acc += hk * (c[k] * c[j] + s[k] * s[j])
            R[k, j] = acc
            cor += hk * (s[k] * c[j] - c[k] * s[j]) * w2[j]
        cab[k] = cor + gmu[k] * s[k]
    for j in range(n):
        acc = 0.0
        for i in range(n - 1, -1, -1):
            acc += R[i, j]
            M[i, j] = acc
    acc = 0.0
    for i in range(n - 1, -1, -1):
        acc += cab[i]
        N[i] = acc + damp[i] * qd[i] + spring_torque(q[i], coeff[i], kappa[i])
    # symmetrize the round-off of the two summation orders
    for i in range(n):
        for j in range(i):
            v = 0.5 * (M[i, j] + M[j, i])
            M[i, j] = v
            M[j, i] = v


@nb.njit(**_JIT)
def input_force(q, u, coeff, kappa, act, eq, out):
    """Fill ``out`` (n,) with the generalized torque of input ``u`` (m,) at ``q``."""
    out[:] = 0.0
    for a in range(act.shape[0]):
        i = act[a]
        if eq == 0:
            out[i] = u[a]
        else:
            out[i] = spring_torque(q[i], coeff[i], kappa[i]) - spring_torque(q[i] - u[a], coeff[i], kappa[i])


@nb.njit(**_JIT)
def cholesky(M, L):
    """Lower Cholesky factor of SPD ``M`` into ``L``; returns False if not positive definite."""
    n = M.shape[0]
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            v = M[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@nb.njit(**_JIT)
def cho_solve(L, b, x):
    """Solve ``L L^T x = b`` in place into ``x``."""
    n = L.shape[0]
    for i in range(n):
        v = b[i]
        for k in range(i):
            v -= L[i, k] * x[k]
        x[i] = v / L[i, i]
    for i in range(n - 1, -1, -1):
        v = x[i]
        for k in range(i + 1, n):
            v -= L[k, i] * x[k]
        x[i] = v / L[i, i]


@nb.njit(**_JIT)
def accel(q, qd, u, h, gmu, damp, coeff, kappa, act, eq, qdd):
    """Joint accelerations into ``qdd``; returns False if M is not positive definite."""
    n = q.shape[0]
    M = np.empty((n, n))
    L = np.empty((n, n))
    N = np.empty(n)
    f = np.empty(n)
    mass_and_bias(q, qd, h, gmu, damp, coeff, kappa, M, N)
    input_force(q, u, coeff, kappa, act, eq, f)
    for i in range(n):
        f[i] -= N[i]
    if not cholesky(M, L):
        return False
    cho_solve(L, f, qdd)
    return True


@nb.njit(**_JIT)
def rk4_step(q, qd, u, dt, h, gmu, damp, coeff, kappa, act, eq, qn, qdn):
    """One classical RK4 step of length ``dt`` with ``u`` held constant; writes ``qn``, ``qdn``."""
    n = q.shape[0]
    a1 = np.empty(n)
    a2 = np.empty(n)
    a3 = np.empty(n)
    a4 = np.empty(n)
    qt = np.empty(n)
    vt = np.empty(n)
    v2 = np.empty(n)
    v3 = np.empty(n)
    ok = accel(q, qd, u, h, gmu, damp, coeff, kappa, act, eq, a1)
    for i in range(n):
        qt[i] = q[i] + 0.5 * dt * qd[i]
        vt[i] = qd[i] + 0.5 * dt * a1[i]
    v2[:] = vt
    ok &= accel(qt, vt, u, h, gmu, damp, coeff, kappa, act, eq, a2)
    for i in range(n):
        qt[i] = q[i] + 0.5 * dt * v2[i]
        vt[i] = qd[i] + 0.5 * dt * a2[i]
    v3[:] = vt
    ok &= accel(qt, vt, u, h, gmu, damp, coeff, kappa, act, eq, a3)
    for i in range(n):
        qt[i] = q[i] + dt * v3[i]
        vt[i] = qd[i] + dt * a3[i]
    ok &= accel(qt, vt, u, h, gmu, damp, coeff, kappa, act, eq, a4)
    for i in range(n):
        qn[i] = q[i] + dt / 6.0 * (qd[i] + 2.0 * v2[i] + 2.0 * v3[i] + vt[i])
        qdn[i] = qd[i] + dt / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i])
    return ok


@nb.njit(**_JIT)
def input_jacobian_columns(q, u, coeff, kappa, act, eq, Bu):
    """Fill ``Bu`` (n, m) with d(input_force)/du at ``(q, u)``."""
    Bu[:, :] = 0.0
    for a in range(act.shape[0]):
        i = act[a]
        if eq == 0:
            Bu[i, a] = 1.0
        else:
            Bu[i, a] = spring_stiffness(q[i] - u[a], coeff[i], kappa[i])


@nb.njit(**_JIT)
def decoupling(q, u, C, h, gmu, damp, coeff, kappa, act, eq, D):
    """Decoupling matrix D = C M^{-1} dF/du (m, m) at ``(q, u)`` into ``D``; False if M singular.

    For torque input this is ``C M^{-1} S`` (eq. 38); for a motor-equilibrium input the
    columns of S are scaled by the actuated springs' stiffness.
    """
    n = q.shape[0]
    m = act.shape[0]
    M = np.empty((n, n))
    L = np.empty((n, n))
    N = np.empty(n)
    qd0 = np.zeros(n)
    mass_and_bias(q, qd0, h, gmu, damp, coeff, kappa, M, N)
    if not cholesky(M, L):
        return False
    Bu = np.empty((n, m))
    input_jacobian_columns(q, u, coeff, kappa, act, eq, Bu)
    col = np.empty(n)
    x = np.empty(n)
    for a in range(m):
        for i in range(n):
            col[i] = Bu[i, a]
        cho_solve(L, col, x)
        for r in range(C.shape[0]):
            v = 0.0
            for i in range(n):
                v += C[r, i] * x[i]
            D[r, a] = v
    return True


@nb.njit(**_JIT)
def accel_many(Q, QD, U, h, gmu, damp, coeff, kappa, act, eq, out):
    """Accelerations for many states: ``Q``, ``QD`` (K, n), ``U`` (K, m) into ``out`` (K, n)."""
    ok = True
    for k in range(Q.shape[0]):
        ok &= accel(Q[k], QD[k], U[k], h, gmu, damp, coeff, kappa, act, eq, out[k])
    return ok


@nb.njit(**_JIT)
def decoupling_many(Q, U, C, h, gmu, damp, coeff, kappa, act, eq, out):
    """Decoupling matrices along a trajectory: ``Q`` (K, n), ``U`` (K, m) into ``out`` (K, m, m)."""
    ok = True
    for k in range(Q.shape[0]):
        ok &= decoupling(Q[k], U[k], C, h, gmu, damp, coeff, kappa, act, eq, out[k])
    return ok


def forward_dynamics(p, q, qd, u):
    """Compiled counterpart of :func:`.dynamics.forward_dynamics` (same signature and result)."""
    pk = pack(p)
    out = np.empty(p.n)
    ok = accel(np.asarray(q, float), np.asarray(qd, float), np.asarray(u, float).reshape(-1), *pk, out)
    if not ok:
        raise ValueError("mass matrix is not positive definite at this q")
    return out


def mass_matrix(p, q):
    """Compiled counterpart of :func:`.dynamics.mass_matrix`."""
    h, gmu, damp, coeff, kappa, _, _ = pack(p)
    n = p.n
    M = np.empty((n, n))
    N = np.empty(n)
    mass_and_bias(np.asarray(q, float), np.zeros(n), h, gmu, damp, coeff, kappa, M, N)
    return M


def bias(p, q, qd):
    """Compiled counterpart of :func:`.dynamics.bias`."""
    h, gmu, damp, coeff, kappa, _, _ = pack(p)
    n = p.n
    M = np.empty((n, n))
    N = np.empty(n)
    mass_and_bias(np.asarray(q, float), np.asarray(qd, float), h, gmu, damp, coeff, kappa, M, N)
    return N
