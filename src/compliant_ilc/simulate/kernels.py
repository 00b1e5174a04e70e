"""Compiled closed-loop trial: RK4 plant, controller evaluated at every sample.

The controller is the output feedback of the paper's form (eq. 7, feedback part)

    u_k = uff_k + u_fb,k,   u_fb,k = Gamma_k * sum_i Ups_i (y_d^(i)(t_k) - y^(i)(t_k)),   i = 0, 1, 2,

with ``Gamma_k`` either ``scale * D_nom^{-1}(x_k)`` (Theorem 2, ``scale = 1``), a constant
matrix, or absent. Gamma_fb = D^{-1} at the measured state and the feedforward input:
``D_nom`` is evaluated at ``(q_measured,k, uff_k)``. For torque input D does not depend on
the input; for a motor-equilibrium input D = C M^{-1} S sigma(q_a - theta_e) depends
exponentially on theta_e (a qbMove), and evaluating it at the previous sample's applied input,
which the feedback itself just chose, makes the loop chatter with a period of a few samples;
the feedforward is a smooth signal known in advance.

In ``model`` mode the acceleration term is resolved exactly: ``y'' `` is the plant's output
acceleration under ``u_k`` itself, so ``u_fb`` solves the algebraic loop
``u_fb = Gamma (E - Ups_2 y''(uff + u_fb))`` (eqs. 33-34), linear for torque input. It is
solved by Newton's method with step halving on the residual: when the input enters through a
stiffening spring, a full Newton step can overshoot where the spring torque grows
exponentially, and it is halved until the residual decreases. In ``measured`` mode the
controller sees only noisy joint positions: a causal third-order state-variable filter
estimates y, y', y'' and the estimate used at sample k includes measurements up to k-1 (one
sample of delay).

Status codes returned by :func:`run_trial`: 0 ok, 1 non-finite state, 2 state bound
exceeded, 3 singular decoupling matrix, 4 mass matrix not positive definite,
5 algebraic loop did not converge.

The loop compiles the dynamics of :mod:`compliant_ilc.model.kernels` into itself. numba's
on-disk cache checks only the file that defines a cached function, so after editing the model
kernels delete the ``kernels.*.nbi``/``.nbc`` files under ``simulate/__pycache__`` (or touch
this file), or the trials keep running the old dynamics.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..model.kernels import _angles, _decoupling_from_factor, _mass_bias, _net_force, _rk4_ws, _speeds, cho_solve, \
    cholesky

_JIT = dict(cache=True, nogil=True, error_model="numpy")
_LEAF = dict(_JIT, _nrt=False, inline="always")  # allocation-free: see compliant_ilc.model.kernels
# the time loop: allocation-free too, but a function of its own, not inlined into the
# reference-counted _run_trial (where every use of a workspace view would be counted)
_LOOP = dict(_JIT, _nrt=False)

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


@nb.njit(**_LEAF)
def _solve_small_ws(A, b, x, W, r):
    """Solve the small dense system A x = b by Gaussian elimination with partial pivoting.

    ``W`` (m, m) and ``r`` (m,) are scratch; ``A`` and ``b`` are not modified.
    """
    m = A.shape[0]
    if m == 1:  # the usual single-input arm: the same arithmetic without the loops
        a = A[0, 0]
        if abs(a) == 0.0 or not np.isfinite(abs(a)):
            return False
        x[0] = b[0] / a
        return True
    for i in range(m):
        r[i] = b[i]
        for j in range(m):
            W[i, j] = A[i, j]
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
def _solve_small(A, b, x):
    """Solve the small dense system A x = b (allocating its own scratch)."""
    m = A.shape[0]
    return _solve_small_ws(A, b, x, np.empty((m, m)), np.empty(m))


@nb.njit(**_LEAF)
def _invert_small_ws(A, Ainv, W, e, x, r):
    """Inverse of the small matrix ``A`` into ``Ainv``; scratch ``W`` (m, m), ``e, x, r`` (m,)."""
    m = A.shape[0]
    if m == 1:
        a = A[0, 0]
        if abs(a) == 0.0 or not np.isfinite(abs(a)):
            return False
        Ainv[0, 0] = 1.0 / a
        return True
    for j in range(m):
        for i in range(m):
            e[i] = 0.0
        e[j] = 1.0
        if not _solve_small_ws(A, e, x, W, r):
            return False
        for i in range(m):
            Ainv[i, j] = x[i]
    return True


@nb.njit(**_JIT)
def _invert_small(A, Ainv):
    m = A.shape[0]
    return _invert_small_ws(A, Ainv, np.empty((m, m)), np.empty(m), np.empty(m), np.empty(m))


@nb.njit(**_LEAF)
def _dinv_gain(D, scale, G, W, e, x, r):
    """Gamma = scale * D^{-1} into ``G`` (m, m); False if D is singular. Scratch as :func:`_invert_small_ws`."""
    if not _invert_small_ws(D, G, W, e, x, r):
        return False
    m = D.shape[0]
    for i in range(m):
        for j in range(m):
            G[i, j] *= scale
    return True


@nb.njit(**_LEAF)
def _same_model(ph, pg, pd, pc, pk, pe, nh, ng, nd, nc, nk, ne):
    """True when the nominal packed model equals the plant's (the controller knows the plant)."""
    if pe != ne:
        return False
    n = pg.shape[0]
    for i in range(n):
        if pg[i] != ng[i] or pd[i] != nd[i] or pc[i] != nc[i] or pk[i] != nk[i]:
            return False
        for j in range(n):
            if ph[i, j] != nh[i, j]:
                return False
    return True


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

    Notes
    -----
    The workspace is allocated once per trial; the time loop (:func:`_trial_loop`) allocates
    nothing. Per sample the plant's M(q) is factored once and serves the implicit feedback, the
    recorded acceleration and the first RK4 stage; when the nominal model is the plant and the
    measurement is exact, the same factor also gives Gamma = D^{-1}. So a sample costs four
    evaluations of M (the RK4 minimum), five when the controller's model differs from the plant
    or the measurement is noisy.

    The sizes in :data:`PINNED_SIZES` (the paper's arms) run a copy of the loop compiled with
    n and m known, which lets the compiler unroll the small loops.
    """
    entry = _TRIAL_ENTRIES[pinned_sizes(q0.shape[0], uff.shape[1])]
    return entry((ph, pg, pd, pc, pk, pa, pe), (nh, ng, nd, nc, nk, na, ne), C, q0, qd0, dt, uff, yd,
                 (fb_mode, gamma_const, gamma_scale, ups), (meas_mode, noise, Ad, Bd, z0), (qmax, qdmax),
                 (Q, QD, QDD, Y, YM, U, UFB))


#: ``(n, m)`` pairs with a size-specialized compiled trial loop: the paper's 2- and 3-link arms
#: driven at one joint. Any other size runs the general loop. Each specialization is compiled
#: (and cached) on first use.
PINNED_SIZES = ((2, 1), (3, 1))


def pinned_sizes(n, m):
    """``(n, m)`` when that size has a specialized loop, else ``(0, 0)`` (the general loop)."""
    return (int(n), int(m)) if (n, m) in PINNED_SIZES else (0, 0)


# One compiled entry point per pinned size, called from Python. Each passes its sizes as
# constants, so that only the sizes actually used get compiled; a single entry taking the sizes
# as arguments would make numba retype every call from Python to find the constants.
@nb.njit(**_JIT)
def _trial_any(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs):
    return _run_trial(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs, 0, 0)


@nb.njit(**_JIT)
def _trial_21(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs):
    return _run_trial(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs, 2, 1)


@nb.njit(**_JIT)
def _trial_31(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs):
    return _run_trial(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs, 3, 1)


@nb.njit(**_JIT)
def _batch_any(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs, status, last):
    _run_batch(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs, status, last, 0, 0)


@nb.njit(**_JIT)
def _batch_21(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs, status, last):
    _run_batch(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs, status, last, 2, 1)


@nb.njit(**_JIT)
def _batch_31(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs, status, last):
    _run_batch(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs, status, last, 3, 1)


_TRIAL_ENTRIES = {(0, 0): _trial_any, (2, 1): _trial_21, (3, 1): _trial_31}
_BATCH_ENTRIES = {(0, 0): _batch_any, (2, 1): _batch_21, (3, 1): _batch_31}


# Compiled functions below take their many arrays in tuples: a call with more than 30
# arguments compiles to a star-args call, through which numba cannot pass literal sizes.


@nb.njit(**_JIT)
def _run_trial(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs, npin, mpin):
    """:func:`run_trial` with grouped arguments: allocate the workspace, run :func:`_trial_loop`.

    ``npin``, ``mpin`` are compiled in as constants (one compiled version per pinned size).
    """
    nb.literally(npin)  # first, so that the attempt without constants stops before any work
    nb.literally(mpin)
    ph, pg, pd, pc, pk, pa, pe = plant
    nh, ng, nd, nc, nk, na, ne = nominal
    z0 = meas[4]
    n = q0.shape[0]
    m = uff.shape[1]
    V = np.empty((_NV, n))
    for i in range(n):
        V[_Q, i] = q0[i]
        V[_QD, i] = qd0[i]
    MM = np.empty((3, n, n))
    ST = np.empty((2, 3, n))
    SM = np.zeros((_NS, m))
    MMm = np.empty((5, m, m))
    z = z0.copy()
    zn = np.empty((3, m))
    same = _same_model(ph, pg, pd, pc, pk, pe, nh, ng, nd, nc, nk, ne)
    return _trial_loop(plant, nominal, C, dt, uff, yd, ctrl, meas, bounds, outs, same,
                       (V, MM, ST, SM, MMm, z, zn), npin, mpin)


# rows of the trial workspace V (_NV, n) that carry the initial state; sizes of V and SM (_NS, m)
_Q, _QD, _NV = 0, 1, 15
_NS = 11
# implicit feedback: Newton iterations at most, and halvings of one step at most
_NEWTON_ITERATIONS = 60
_HALVINGS = 30


@nb.njit(**_LEAF)
def implicit_feedback(q, uffk, E, G, ups, N, L, C, pc, pk, pa, pe, Dn, reuse,
                      ufb, u, f, a0, x, Dp, J, rhs, e1, du, step, ubest, Wm, r1):
    """Solve the algebraic loop of eq. (7) for the feedback ``ufb`` (m,); True if it converged.

    Damped Newton on R(u_fb) = u_fb - G (E - Ups2 y''(uff + u_fb)), from u_fb = 0. A step that
    does not decrease max |R| (or leaves the finite numbers) is halved, from the last accepted
    iterate ``ubest``. When that iterate's residual is already at the round-off of the terms of
    R (a stiff spring far from rest), it is taken as the solution. With torque input R is
    linear: the first step lands on the root and the iterates are those of plain Newton.

    ``L`` is the Cholesky factor of the plant's M(q), ``N`` its spring-free bias; on return
    ``u = uffk + ufb`` and ``a0`` holds the accelerations under ``u``. ``reuse``: ``Dn`` is
    the plant's C M^{-1} S (torque input, nominal = plant) and serves as the Jacobian's D.
    The other arrays are scratch.
    """
    n = q.shape[0]
    m = uffk.shape[0]
    converged = False
    best = np.inf
    floor = 0.0
    t = 1.0
    halvings = 0
    final = False
    for r in range(m):
        ubest[r] = 0.0
    for it in range(_NEWTON_ITERATIONS):
        for r in range(m):
            u[r] = uffk[r] + ufb[r]
        _net_force(q, u, N, pc, pk, pa, pe, f)
        cho_solve(L, f, a0)
        # residual R = u_fb - G (E - Ups2 y''(u)), and the size of its terms
        for r in range(m):
            v = 0.0
            for i in range(n):
                v += C[r, i] * a0[i]
            rhs[r] = E[r] - ups[2] * v
            e1[r] = abs(E[r]) + abs(ups[2] * v)
        big = 0.0
        scale = 1.0
        terms = 1.0
        for i in range(m):
            v = ufb[i]
            w = abs(ufb[i])
            for j in range(m):
                v -= G[i, j] * rhs[j]
                w += abs(G[i, j]) * e1[j]
            du[i] = v
            if not abs(v) <= big:  # NaN counts as large
                big = abs(v)
            if abs(ufb[i]) > scale:
                scale = abs(ufb[i])
            if w > terms:
                terms = w
        if big <= 1e-12 * scale or final:
            converged = True
            break
        if not big < best:
            if best <= floor:
                # no further progress below round-off: take the accepted iterate
                final = True
                for i in range(m):
                    ufb[i] = ubest[i]
                continue
            if halvings < _HALVINGS:
                t *= 0.5
                halvings += 1
                for i in range(m):
                    ufb[i] = ubest[i] - t * step[i]
                continue
        best = big
        floor = 1e-12 * terms
        halvings = 0
        for i in range(m):
            ubest[i] = ufb[i]
        # Newton step with the Jacobian I + G Ups2 Dp, Dp = C M^{-1} dF/du at u; for a
        # torque input dF/du = S, so Dp is the Dn just computed from the same factor
        if reuse:
            for i in range(m):
                for j in range(m):
                    Dp[i, j] = Dn[i, j]
        else:
            _decoupling_from_factor(L, q, u, C, pc, pk, pa, pe, Dp, x)
        for i in range(m):
            for j in range(m):
                v = 0.0
                for l in range(m):
                    v += G[i, l] * Dp[l, j]
                J[i, j] = ups[2] * v + (1.0 if i == j else 0.0)
        if not _solve_small_ws(J, du, step, Wm, r1):
            break
        t = 1.0
        for i in range(m):
            ufb[i] = ubest[i] - step[i]
    return converged


@nb.njit(**_LOOP)
def _trial_loop(plant, nominal, C, dt, uff, yd, ctrl, meas, bounds, outs, same, work, npin, mpin):
    """The time loop of :func:`run_trial` on a preallocated workspace; returns ``(status, last)``.

    ``work`` is ``(V, MM, ST, SM, MMm, z, zn)``, the other groups as in :func:`run_trial`.
    Scratch: ``V`` (_NV, n), ``MM`` (3, n, n), ``ST`` (2, 3, n), ``SM`` (_NS, m), ``MMm`` (5, m, m),
    ``zn`` (3, m).
    ``V[_Q]``, ``V[_QD]`` and the filter state ``z`` (3, m) hold the initial state.
    ``npin``, ``mpin``: 0, or the sizes n and m as compile-time constants (:func:`pinned_sizes`);
    the shape checks below then let the compiler treat every loop bound as that constant.
    """
    ph, pg, pd, pc, pk, pa, pe = plant
    nh, ng, nd, nc, nk, na, ne = nominal
    fb_mode, gamma_const, gamma_scale, ups = ctrl
    meas_mode, noise, Ad, Bd, _ = meas
    qmax, qdmax = bounds
    Q, QD, QDD, Y, YM, U, UFB = outs
    V, MM, ST, SM, MMm, z, zn = work
    # (the dispatch in run_trial guarantees these shapes; the checks tell the compiler)
    if npin != 0:
        if V.shape[1] != npin or MM.shape[1] != npin or MM.shape[2] != npin or ST.shape[2] != npin:
            return -1, -1
    if mpin != 0:
        if (uff.shape[1] != mpin or pa.shape[0] != mpin or na.shape[0] != mpin or C.shape[0] != mpin
                or SM.shape[1] != mpin or MMm.shape[1] != mpin or MMm.shape[2] != mpin):
            return -1, -1
    K = uff.shape[0]
    n = V.shape[1]
    m = uff.shape[1]
    q, qd, qn, qdn, qm, qdd, a0 = V[0], V[1], V[2], V[3], V[4], V[5], V[6]
    c, s, w2, N, f, qt, x, fs = V[7], V[8], V[9], V[10], V[11], V[12], V[13], V[14]
    Vs, As = ST[0], ST[1]  # RK4 stage velocities and accelerations (3, n)
    M, L, LN = MM[0], MM[1], MM[2]  # L: Cholesky factor of M(q); LN: of the nominal M at the measured q
    E, rhs, du, u, e1, r1, x1, ufb, step, ubest, ymeas = (SM[0], SM[1], SM[2], SM[3], SM[4], SM[5], SM[6],
                                                          SM[7], SM[8], SM[9], SM[10])
    Dn, G, Dp, J, Wm = MMm[0], MMm[1], MMm[2], MMm[3], MMm[4]
    status = 0
    last = -1
    for k in range(K):
        # --- measurement
        exact = True
        for i in range(n):
            qm[i] = q[i] + noise[k, i]
            if qm[i] != q[i]:
                exact = False
        for r in range(m):
            v = 0.0
            for i in range(n):
                v += C[r, i] * qm[i]
            ymeas[r] = v
        reuse = fb_mode == FB_DINV and same and exact
        # --- gain from the nominal model at the measured state and the feedforward input (see the
        # module notes), unless the plant's factor serves
        if fb_mode == FB_DINV and not reuse:
            _angles(qm, c, s)
            _mass_bias(qm, qm, nh, ng, nd, nc, nk, c, s, w2, M, N, False)
            if not cholesky(M, LN):
                status = 4
                break
            _decoupling_from_factor(LN, qm, uff[k], C, nc, nk, na, ne, Dn, x)
            if not _dinv_gain(Dn, gamma_scale, G, Wm, e1, x1, r1):
                status = 3
                break
        elif fb_mode == FB_CONST:
            for i in range(m):
                for j in range(m):
                    G[i, j] = gamma_const[i, j]
        # --- plant terms at the true state
        _angles(q, c, s)
        _speeds(qd, w2)
        _mass_bias(q, qd, ph, pg, pd, pc, pk, c, s, w2, M, N, True)
        if not cholesky(M, L):
            status = 4
            break
        if reuse:
            _decoupling_from_factor(L, qm, uff[k], C, nc, nk, na, ne, Dn, x)
            if not _dinv_gain(Dn, gamma_scale, G, Wm, e1, x1, r1):
                status = 3
                break
        # --- feedback
        for r in range(m):
            ufb[r] = 0.0
        have_qdd = False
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
                converged = implicit_feedback(q, uff[k], E, G, ups, N, L, C, pc, pk, pa, pe, Dn, reuse and pe == 0,
                                              ufb, u, f, a0, x, Dp, J, rhs, e1, du, step, ubest, Wm, r1)
                # the converged iterate's acceleration is the one under the applied input
                have_qdd = converged
            if not converged:
                status = 5
                break
            for r in range(m):
                u[r] = uff[k, r] + ufb[r]
        # --- accelerations under the applied input
        if have_qdd:
            for i in range(n):
                qdd[i] = a0[i]
        else:
            _net_force(q, u, N, pc, pk, pa, pe, f)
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
        last = k
        if meas_mode == MODE_MEASURED:
            # filter update with this sample's measurement: z <- Ad z + Bd y_meas
            for r in range(m):
                for i in range(3):
                    v = Bd[i] * ymeas[r]
                    for j in range(3):
                        v += Ad[i, j] * z[j, r]
                    zn[i, r] = v
            for i in range(3):
                for r in range(m):
                    z[i, r] = zn[i, r]
        if k == K - 1:
            break
        # the first RK4 stage is qdd: same state, same input, same operations
        ok = _rk4_ws(q, qd, qdd, u, dt, ph, pg, pd, pc, pk, pa, pe, qn, qdn,
                     qt, Vs, As, M, L, c, s, w2, fs, f)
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
        for i in range(n):
            q[i] = qn[i]
            qd[i] = qdn[i]
    return status, last


@nb.njit(**_JIT)
def filter_reference(yd, Ad, Bd, z0, out):
    """The reference through the measured-mode filter: ``out`` (K, 3, m) from ``yd`` (K, 3, m).

    Row k is the filter state after the samples 0..k-1 of ``yd[:, 0]``, from ``z0`` (3, m);
    ``z <- Ad z + Bd y`` with the arithmetic of the filter update in :func:`_trial_loop`, so
    that an output equal to the reference gives a filtered error of exactly zero.
    """
    K = yd.shape[0]
    m = yd.shape[2]
    z = z0.copy()
    zn = np.empty(3)
    for k in range(K):
        for r in range(m):
            for i in range(3):
                out[k, i, r] = z[i, r]
            for i in range(3):
                v = Bd[i] * yd[k, 0, r]
                for j in range(3):
                    v += Ad[i, j] * z[j, r]
                zn[i] = v
            for i in range(3):
                z[i, r] = zn[i]


def run_batch(ph, pg, pd, pc, pk, pa, pe,
              nh, ng, nd, nc, nk, na, ne,
              C, q0, qd0, dt, uff, yd, fb_mode, gamma_const, gamma_scale, ups,
              meas_mode, noise, Ad, Bd, z0, qmax, qdmax,
              Q, QD, QDD, Y, YM, U, UFB, status, last):
    """Run B independent trials in parallel; every per-plant array has a leading axis B.

    The trials are spread over numba's threads (``numba.get_num_threads()``) by ``prange``;
    ``status`` and ``last`` (B,) receive what :func:`run_trial` returns for each.
    """
    entry = _BATCH_ENTRIES[pinned_sizes(q0.shape[1], uff.shape[2])]
    entry((ph, pg, pd, pc, pk, pa, pe), (nh, ng, nd, nc, nk, na, ne), C, q0, qd0, dt, uff, yd,
          (fb_mode, gamma_const, gamma_scale, ups), (meas_mode, noise, Ad, Bd, z0), (qmax, qdmax),
          (Q, QD, QDD, Y, YM, U, UFB), status, last)


@nb.njit(parallel=True, cache=True, nogil=True)
def _run_batch(plant, nominal, C, q0, qd0, dt, uff, yd, ctrl, meas, bounds, outs, status, last, npin, mpin):
    nb.literally(npin)
    nb.literally(mpin)
    ph, pg, pd, pc, pk, pa, pe = plant
    nh, ng, nd, nc, nk, na, ne = nominal
    fb_mode, gamma_const, gamma_scale, ups = ctrl
    meas_mode, noise, Ad, Bd, z0 = meas
    Q, QD, QDD, Y, YM, U, UFB = outs
    for b in nb.prange(uff.shape[0]):
        s, l = _run_trial((ph[b], pg[b], pd[b], pc[b], pk[b], pa[b], pe[b]),
                          (nh[b], ng[b], nd[b], nc[b], nk[b], na[b], ne[b]),
                          C, q0[b], qd0[b], dt, uff[b], yd, (fb_mode, gamma_const[b], gamma_scale, ups),
                          (meas_mode, noise[b], Ad, Bd, z0[b]), bounds,
                          (Q[b], QD[b], QDD[b], Y[b], YM[b], U[b], UFB[b]), npin, mpin)
        status[b] = s
        last[b] = l
