"""Norm-optimal ILC on the nominal model, and a stabilizing output feedback for non-minimum-phase outputs.

The paper's update (eqs. 7-8) is causal and follows the sign of the decoupling matrix D. For an
output whose zero dynamics at the upright are unstable (the tip angle of the paper's arm) that
sign is opposite to the low-frequency gain and the law diverges; so does the feedback with
``Gamma_fb = D^{-1}``. This module offers what works instead:

* :func:`stabilizing_feedback` finds a low-gain output feedback of the paper's form with the
  opposite sign, ``Gamma = s D^{-1}`` with ``s < 0``, from the eigenvalues of the sampled closed
  loop linearized at the upright (the nominal arm and perturbed copies of it), within
  Proposition 1's stiffness bound when it can. By default Gamma is frozen at its upright
  value: along a swing of the 3-DoF arm the tip output's D(x) crosses zero, where
  ``s D^{-1}(x)`` explodes;
* :class:`NormOptimalLearner` updates the feedforward between trials by minimizing

      ||e_{j+1}||_Q^2 + ||x_{j+1} - x_up||_{W, hold}^2 + ||u_{j+1} - u_j||_R^2 (+ ||u_{j+1}||_S^2)

  over a cubic B-spline correction of the feedforward, with e_{j+1} and x_{j+1} predicted by the
  nominal model linearized along the last recorded trial *including the in-trial feedback*
  (the lifted closed-loop sensitivity of the whole trajectory to the feedforward). The
  minimization is non-causal in time, so a right-half-plane zero does not make it unstable,
  and it is step-controlled by a trust region on the RMS of the input change whose radius
  adapts to the ratio of the actual to the predicted decrease of the objective.

:func:`make_norm_optimal` assembles both for :func:`compliant_ilc.control.learning.swing_up`;
by default it first runs the same update on simulated trials of the nominal model (a warm
start that uses no plant trial). :func:`stiffness_variation` evaluates Proposition 1 along a
recorded trial.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numba as nb
import numpy as np
import scipy.linalg
import scipy.optimize
from scipy.interpolate import BSpline

from .._checks import choice, finite_float, float_tuple, positive_int
from ..model.kernels import _angles, _decoupling_from_factor, _mass_bias, _net_force, _speeds, cho_solve, \
    cholesky, decoupling, pack, rk4_step
from ..model.params import ArmParams
from ..simulate import kernels as _sk
from ..simulate.trial import Trial, filtered_reference, simulate
from .feedback import Feedback, derivative_filter
from .paper import paper_feedback, smoothed_derivatives

__all__ = ["NormOptimalOptions", "NormOptimalLearner", "FeedbackDesign", "make_norm_optimal",
           "stabilizing_feedback", "upright_zeros", "closed_loop_upright_poles", "stiffness_variation"]

_JIT = dict(cache=True, nogil=True)

FEEDBACK_CHOICES = ("auto", "stabilizing", "paper", "none")

# ---------------------------------------------------------------------------------------------
# compiled closed-loop step (the sample of simulate.kernels.run_trial, without noise)


@nb.njit(**_JIT)
def _cl_step(ph, pg, pd, pc, pk, pa, pe, nh, ng, nd, nc, nk, na, ne,
             C, q, qd, z, uffk, ydk, fb_mode, gconst, gscale, ups, meas, Ad, Bd, dt,
             qn, qdn, zn, u, ufb, qdd, V, Mx, Mm, Bu, Sm):
    """One sample of the closed loop: feedback at (q, qd, z), input held, one RK4 step.

    Mirrors one sample of :func:`compliant_ilc.simulate.kernels.run_trial` with exact
    measurements: ``Gamma = gscale D_nom^{-1}`` at the state and the feedforward ``uffk``,
    each spring evaluated once at its true deflection (``q - S u`` for a motor-equilibrium
    input), and in model mode the algebraic loop solved by the same damped Newton iteration.
    Writes the next state ``qn``, ``qdn``, ``zn``, the applied input ``u``, its feedback part
    ``ufb`` and the acceleration ``qdd``. Scratch: ``V`` (6, n), ``Mx`` (2, n, n), ``Mm``
    (4, m, m), ``Bu`` (n, m, unused), ``Sm`` (6, m). Returns a status code of ``run_trial``.
    """
    n = q.shape[0]
    m = uffk.shape[0]
    N, f, a0, c, s, w2 = V[0], V[1], V[2], V[3], V[4], V[5]
    x = s  # scratch of the decoupling matrix once M and the bias are formed
    M, L = Mx[0], Mx[1]
    Dn, G, Dp, J = Mm[0], Mm[1], Mm[2], Mm[3]
    E, rhs, du, step, ubest, e1 = Sm[0], Sm[1], Sm[2], Sm[3], Sm[4], Sm[5]
    if fb_mode == _sk.FB_DINV:
        if not decoupling(q, uffk, C, nh, ng, nd, nc, nk, na, ne, Dn):
            return 4
        if not _sk._invert_small(Dn, G):
            return 3
        for i in range(m):
            for j in range(m):
                G[i, j] *= gscale
    elif fb_mode == _sk.FB_CONST:
        for i in range(m):
            for j in range(m):
                G[i, j] = gconst[i, j]
    # plant terms; N is the spring-free bias, the springs enter through _net_force
    _angles(q, c, s)
    _speeds(qd, w2)
    _mass_bias(q, qd, ph, pg, pd, pc, pk, c, s, w2, M, N, True)
    if not cholesky(M, L):
        return 4
    for r in range(m):
        ufb[r] = 0.0
    have_qdd = False
    if meas == _sk.MODE_MEASURED:
        if fb_mode != _sk.FB_NONE:
            for r in range(m):
                E[r] = (ups[0] * (ydk[0, r] - z[0, r]) + ups[1] * (ydk[1, r] - z[1, r])
                        + ups[2] * (ydk[2, r] - z[2, r]))
            for i in range(m):
                v = 0.0
                for j in range(m):
                    v += G[i, j] * E[j]
                ufb[i] = v
    elif fb_mode != _sk.FB_NONE:
        for r in range(m):
            y0 = 0.0
            y1 = 0.0
            for i in range(n):
                y0 += C[r, i] * q[i]
                y1 += C[r, i] * qd[i]
            E[r] = ups[0] * (ydk[0, r] - y0) + ups[1] * (ydk[1, r] - y1) + ups[2] * ydk[2, r]
        # the same damped Newton iteration as the simulator
        converged = _sk.implicit_feedback(q, uffk, E, G, ups, N, L, C, pc, pk, pa, pe, Dn, False, ufb, u, f, a0,
                                          x, Dp, J, rhs, e1, du, step, ubest, np.empty((m, m)), np.empty(m))
        if not converged:
            return 5
        have_qdd = True
    for r in range(m):
        u[r] = uffk[r] + ufb[r]
    if have_qdd:
        for i in range(n):
            qdd[i] = a0[i]
    else:
        _net_force(q, u, N, pc, pk, pa, pe, f)
        cho_solve(L, f, qdd)
    if meas == _sk.MODE_MEASURED:
        for r in range(m):
            y0 = 0.0
            for i in range(n):
                y0 += C[r, i] * q[i]
            for i in range(3):
                v = Bd[i] * y0
                for j in range(3):
                    v += Ad[i, j] * z[j, r]
                zn[i, r] = v
    if not rk4_step(q, qd, u, dt, ph, pg, pd, pc, pk, pa, pe, qn, qdn):
        return 4
    return 0


@nb.njit(**_JIT)
def _linearize(ph, pg, pd, pc, pk, pa, pe, nh, ng, nd, nc, nk, na, ne,
               C, Q, QD, Z, UFF, YD, fb_mode, gconst, gscale, ups, meas, Ad, Bd, dt, h, F, G):
    """Central-difference Jacobians of the sampled closed loop along a trajectory.

    State ``x = (q, qd)`` (plus the filter state ``z`` row by row in measured mode). Fills
    ``F`` (K - 1, nx, nx) = d x_{k+1} / d x_k and ``G`` (K - 1, nx, m) = d x_{k+1} / d uff_k.
    Returns the first sample whose step failed, or -1.
    """
    K, n = Q.shape
    m = UFF.shape[1]
    nz = 3 * m if meas == _sk.MODE_MEASURED else 0
    nx = 2 * n + nz
    q = np.empty(n)
    qd = np.empty(n)
    z = np.empty((3, m))
    uff = np.empty(m)
    qn = np.empty(n)
    qdn = np.empty(n)
    zn = np.zeros((3, m))
    u = np.empty(m)
    ufb = np.empty(m)
    qdd = np.empty(n)
    V = np.empty((6, n))
    Mx = np.empty((2, n, n))
    Mm = np.empty((4, m, m))
    Bu = np.empty((n, m))
    Sm = np.empty((6, m))
    ydk = np.empty((3, m))
    for k in range(K - 1):
        for r in range(m):
            for a in range(3):
                ydk[a, r] = YD[k, a, r]
        for j in range(nx + m):
            for sgn in range(2):
                d = h if sgn == 0 else -h
                for i in range(n):
                    q[i] = Q[k, i]
                    qd[i] = QD[k, i]
                for a in range(3):
                    for r in range(m):
                        z[a, r] = Z[k, a, r]
                for r in range(m):
                    uff[r] = UFF[k, r]
                if j < n:
                    q[j] += d
                elif j < 2 * n:
                    qd[j - n] += d
                elif j < nx:
                    jj = j - 2 * n
                    z[jj // m, jj % m] += d
                else:
                    uff[j - nx] += d
                st = _cl_step(ph, pg, pd, pc, pk, pa, pe, nh, ng, nd, nc, nk, na, ne,
                              C, q, qd, z, uff, ydk, fb_mode, gconst, gscale, ups, meas, Ad, Bd, dt,
                              qn, qdn, zn, u, ufb, qdd, V, Mx, Mm, Bu, Sm)
                if st != 0:
                    return k
                w = 0.5 / d
                for i in range(nx):
                    if i < n:
                        v = qn[i] * w
                    elif i < 2 * n:
                        v = qdn[i - n] * w
                    else:
                        ii = i - 2 * n
                        v = zn[ii // m, ii % m] * w
                    if j < nx:
                        if sgn == 0:
                            F[k, i, j] = v
                        else:
                            F[k, i, j] += v
                    else:
                        if sgn == 0:
                            G[k, i, j - nx] = v
                        else:
                            G[k, i, j - nx] += v
    return -1


@nb.njit(**_JIT)
def _accumulate(H, g, cols, na, a, r, w):
    """``H += w a a^T`` (lower triangle) and ``g += w a r`` on the columns ``cols[:na]``."""
    for j1 in range(na):
        v = w * a[j1]
        c1 = cols[j1]
        g[c1] += v * r
        for j2 in range(j1 + 1):
            H[c1, cols[j2]] += v * a[j2]


@nb.njit(**_JIT)
def _lifted(F, G, bidx, bval, nbasis, C, wq, ws, wv, e, dq, qd, H, g, store):
    """Lifted sensitivity to the spline coefficients and the normal equations of the objective.

    ``S_0 = 0`` and ``S_{k+1} = F_k S_k + G_k Phi_k`` (S: d x_k / d theta, ``nx`` by ``m nbasis``),
    with ``Phi_k`` the sparse basis row of sample k (``bidx``, ``bval`` (K, 4)); coefficient
    ``r * nbasis + b`` acts on input r. Only the basis functions whose support has started are
    propagated (the map is causal). The residual rows of sample k are ``sqrt(wq_k) e_k`` with
    Jacobian ``-sqrt(wq_k) C S_q``, ``sqrt(ws_k) dq_k`` with ``sqrt(ws_k) S_q`` and
    ``sqrt(wv_k) qd_k`` with ``sqrt(wv_k) S_qd``; ``H`` (nt, nt) receives ``J^T J`` and ``g``
    (nt,) ``J^T r``. ``store`` (K, 2n, nt) receives S's physical rows unless it has no samples.
    Returns False when S is not finite.
    """
    K = bidx.shape[0]
    nx = F.shape[1]
    m = G.shape[2]
    n = dq.shape[1]
    nt = m * nbasis
    S = np.zeros((nx, nt))
    Sn = np.zeros((nx, nt))
    cols = np.empty(nt, dtype=np.int64)
    a = np.empty(nt)
    H[:, :] = 0.0
    g[:] = 0.0
    keep = store.shape[0] > 0
    hi = 0
    for k in range(K):
        if k > 0:
            kk = k - 1
            hk = max(hi, bidx[kk, 3] + 1)
            for i in range(nx):
                for r in range(m):
                    base = r * nbasis
                    for c in range(hi):
                        v = 0.0
                        for j in range(nx):
                            v += F[kk, i, j] * S[j, base + c]
                        Sn[i, base + c] = v
                    for c in range(hi, hk):
                        Sn[i, base + c] = 0.0
                    for b in range(4):
                        Sn[i, base + bidx[kk, b]] += G[kk, i, r] * bval[kk, b]
            hi = hk
            S, Sn = Sn, S
        na = 0
        for r in range(m):
            for c in range(hi):
                cols[na] = r * nbasis + c
                na += 1
        if wq[k] > 0.0:
            for r in range(m):
                for j in range(na):
                    v = 0.0
                    for i in range(n):
                        v -= C[r, i] * S[i, cols[j]]
                    a[j] = v
                _accumulate(H, g, cols, na, a, e[k, r], wq[k])
        if ws[k] > 0.0:
            for i in range(n):
                for j in range(na):
                    a[j] = S[i, cols[j]]
                _accumulate(H, g, cols, na, a, dq[k, i], ws[k])
        if wv[k] > 0.0:
            for i in range(n):
                for j in range(na):
                    a[j] = S[n + i, cols[j]]
                _accumulate(H, g, cols, na, a, qd[k, i], wv[k])
        if keep:
            for i in range(2 * n):
                for c in range(nt):
                    store[k, i, c] = 0.0
                for j in range(na):
                    store[k, i, cols[j]] = S[i, cols[j]]
    for i in range(nt):
        for j in range(i):
            H[j, i] = H[i, j]
    for i in range(nt):
        if not np.isfinite(g[i]) or not np.isfinite(H[i, i]):
            return False
    return True


@nb.njit(**_JIT)
def _trust_step(H, g, M, radius, theta):
    """Minimize ``2 g^T theta + theta^T H theta`` subject to ``theta^T M theta <= radius^2`` into ``theta``.

    H and M symmetric positive definite. More-Sorensen: ``(H + mu M) theta = -g`` with mu = 0
    if that step is inside, else Newton's method on ``1/||theta||_M - 1/radius`` for mu > 0.
    Returns 0, or 1 if ``H + mu M`` is not positive definite.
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
    for it in range(100):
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
# the sampled closed loop as a Python object


@functools.lru_cache(maxsize=16)
def _filter(bandwidth: float, dt: float):
    return derivative_filter(bandwidth, dt)


class _ClosedLoop:
    """Packed plant and controller models plus the feedback's parameters, for the kernels."""

    def __init__(self, plant: ArmParams, nominal: ArmParams, C: np.ndarray, feedback: Feedback | None, dt: float):
        self.plant, self.nominal = plant, nominal
        self.pp, self.pn = pack(plant), pack(nominal)
        self.C = np.ascontiguousarray(C, dtype=float)
        self.dt = float(dt)
        self._eq = None
        self.set_feedback(feedback)

    def set_feedback(self, feedback: Feedback | None):
        """Use ``feedback`` (None: open loop) from now on."""
        m = self.plant.m
        self.feedback = feedback
        if feedback is None:
            self.fb_mode, self.gconst, self.scale, self.ups, self.meas = _sk.FB_NONE, np.zeros((m, m)), 1.0, \
                np.zeros(3), _sk.MODE_MODEL
            self.Ad, self.Bd = np.eye(3), np.zeros(3)
        else:
            self.fb_mode = _sk.FB_DINV if isinstance(feedback.gamma, str) else _sk.FB_CONST
            self.gconst = np.ascontiguousarray(feedback.gamma_matrix(m))
            self.scale = float(feedback.scale)
            self.ups = np.asarray(feedback.gains, dtype=float)
            self.meas = _sk.MODE_MEASURED if feedback.mode == "measured" else _sk.MODE_MODEL
            self.Ad, self.Bd = _filter(feedback.bandwidth, self.dt) if self.meas == _sk.MODE_MEASURED else \
                (np.eye(3), np.zeros(3))
        self.nx = 2 * self.plant.n + (3 * m if self.meas == _sk.MODE_MEASURED else 0)

    @property
    def measured(self) -> bool:
        return self.meas == _sk.MODE_MEASURED

    def _tail(self):
        return (self.fb_mode, self.gconst, self.scale, self.ups, self.meas, self.Ad, self.Bd, self.dt)

    def linearize(self, Q, QD, Z, UFF, YD, h=1e-6):
        """F (K-1, nx, nx), G (K-1, nx, m) along the trajectory; ValueError if a step fails."""
        K = Q.shape[0]
        m = UFF.shape[1]
        F = np.empty((K - 1, self.nx, self.nx))
        G = np.empty((K - 1, self.nx, m))
        bad = _linearize(*self.pp, *self.pn, self.C, np.ascontiguousarray(Q), np.ascontiguousarray(QD),
                         np.ascontiguousarray(Z), np.ascontiguousarray(UFF),
                         np.ascontiguousarray(YD), *self._tail(), float(h), F, G)
        if bad >= 0:
            raise ValueError(f"the nominal closed loop cannot be linearized at t = {bad * self.dt:.3f} s "
                             "(singular decoupling or mass matrix along the recorded trial)")
        return F, G

    def _equilibrium(self):
        """Two samples at rest at the plant's upright with its equilibrium input (cached)."""
        if self._eq is None:
            p = self.plant
            m = p.m
            q_up = p.upright()
            u_eq = p.equilibrium_input(q_up)
            y_up = self.C @ q_up
            yd = np.zeros((2, 3, m))
            yd[:, 0] = y_up
            Z = np.zeros((2, 3, m))
            Z[:, 0] = y_up
            self._eq = (np.vstack([q_up, q_up]), np.zeros((2, p.n)), Z, np.vstack([u_eq, u_eq]), yd)
        return self._eq

    def equilibrium_step_matrix(self, h=1e-6):
        """d x_{k+1} / d x_k of the sampled closed loop at the plant's upright (nx, nx)."""
        Q, QD, Z, U, yd = self._equilibrium()
        F, _ = self.linearize(Q, QD, Z, U, yd, h=h)
        return F[0]

    def feedback_stiffness(self, q, qd, z, uff, yd, h=1e-6) -> float:
        """Proposition 1 at one state: ``max_i sum_j |S d tau_fb,i / dq_j|`` [N m/rad] by central differences.

        The feedback law is evaluated as in the trial (y'' through the algebraic loop in model
        mode); for a motor-equilibrium input the torque equivalent is ``sigma_a(q_a - u) du`` to
        first order. In measured mode the position estimate moves with q and the derivative
        estimates are held. ``inf`` when the law cannot be evaluated.
        """
        if self.fb_mode == _sk.FB_NONE:
            return 0.0
        p = self.plant
        n, m = p.n, p.m
        qn, qdn, zn, u, ufb, qdd = np.empty(n), np.empty(n), np.zeros((3, m)), np.empty(m), np.empty(m), np.empty(n)
        V, Mx, Mm, Bu, Sm = np.empty((6, n)), np.empty((2, n, n)), np.empty((4, m, m)), np.empty((n, m)), \
            np.empty((6, m))
        q0, qd0 = np.array(q, dtype=float), np.array(qd, dtype=float)
        z0 = np.array(z, dtype=float).reshape(3, m)
        uf, ydk = np.array(uff, dtype=float), np.array(yd, dtype=float).reshape(3, m)
        d = np.empty((m, n))
        for i in range(n):
            vals = []
            for sgn in (1.0, -1.0):
                qp = q0.copy()
                qp[i] += sgn * h
                zp = z0.copy()
                if self.measured:
                    zp[0] += sgn * h * self.C[:, i]
                st = _cl_step(*self.pp, *self.pn, self.C, qp, qd0.copy(), zp, uf, ydk, *self._tail(),
                              qn, qdn, zn, u, ufb, qdd, V, Mx, Mm, Bu, Sm)
                if st != 0:
                    return math.inf
                vals.append(ufb.copy())
            d[:, i] = (vals[0] - vals[1]) / (2 * h)
        if p.input == "equilibrium":
            if _cl_step(*self.pp, *self.pn, self.C, q0.copy(), qd0.copy(), z0.copy(), uf, ydk, *self._tail(),
                        qn, qdn, zn, u, ufb, qdd, V, Mx, Mm, Bu, Sm) != 0:
                return math.inf
            coeff, kappa = p.elastic_coefficients
            a = list(p.actuated)
            dl = q0[a] - u
            sig = np.where(kappa[a] == 0.0, coeff[a], coeff[a] * kappa[a] * np.cosh(kappa[a] * dl))
            d = sig[:, None] * d
        return float(np.max(np.sum(np.abs(d), axis=1)))

    def upright_stiffness(self, h=1e-6) -> float:
        """:meth:`feedback_stiffness` at rest at the plant's upright with its equilibrium input."""
        Q, QD, Z, U, yd = self._equilibrium()
        return self.feedback_stiffness(Q[0], QD[0], Z[0], U[0], yd[0], h=h)


def _upright_poles(loop: _ClosedLoop) -> np.ndarray:
    """Continuous-equivalent closed-loop poles ln(lambda)/dt of the sampled loop at the upright."""
    lam = np.linalg.eigvals(loop.equilibrium_step_matrix())
    with np.errstate(divide="ignore"):
        return np.log(lam.astype(complex)) / loop.dt


def closed_loop_upright_poles(plant: ArmParams, C, feedback: Feedback | None, *, nominal: ArmParams | None = None,
                              dt: float = 1e-3) -> np.ndarray:
    """Poles [1/s] of the sampled closed loop linearized at the upright, ``ln(lambda) / dt``.

    Parameters
    ----------
    plant : ArmParams
        The arm whose dynamics close the loop.
    C : array_like, shape (m, n)
        Output matrix.
    feedback : Feedback or None
        The in-trial feedback (None: open loop).
    nominal : ArmParams, optional
        The controller's model for ``Gamma = D^{-1}`` (default: the plant).
    dt : float
        Sample time [s].

    Returns
    -------
    ndarray, shape (nx,)
        Complex poles; the loop is stable when every real part is negative. In measured mode
        the three filter states per output are included.
    """
    nominal = plant if nominal is None else nominal
    return _upright_poles(_ClosedLoop(plant, nominal, np.atleast_2d(np.asarray(C, float)), feedback, dt))


def _open_loop_linearization(arm: ArmParams, h: float = 1e-6):
    """(A, B) of the arm at the upright by central differences of the forward dynamics."""
    n, m = arm.n, arm.m
    q0 = arm.upright()
    u0 = arm.equilibrium_input(q0)
    x0 = np.concatenate([q0, np.zeros(n)])

    def f(x, u):
        return np.concatenate([x[n:], arm.forward_dynamics(x[:n], x[n:], u)])

    A = np.empty((2 * n, 2 * n))
    B = np.empty((2 * n, m))
    for i in range(2 * n):
        e = np.zeros(2 * n)
        e[i] = h
        A[:, i] = (f(x0 + e, u0) - f(x0 - e, u0)) / (2 * h)
    for i in range(m):
        e = np.zeros(m)
        e[i] = h
        B[:, i] = (f(x0, u0 + e) - f(x0, u0 - e)) / (2 * h)
    return A, B


def upright_zeros(arm: ArmParams, C) -> np.ndarray:
    """Transmission zeros [1/s] of y = C q linearized at the upright (open loop).

    The finite generalized eigenvalues of the Rosenbrock pencil ``[[A, B], [Cx, 0]]``, with A and
    B by central differences of :meth:`ArmParams.forward_dynamics`. A zero with positive real
    part makes the output non-minimum phase (Assumption A6 fails).
    """
    C = np.atleast_2d(np.asarray(C, dtype=float))
    A, B = _open_loop_linearization(arm)
    n2, m = B.shape
    Cx = np.hstack([C, np.zeros_like(C)])
    P = np.block([[A, B], [Cx, np.zeros((m, m))]])
    E = np.zeros_like(P)
    E[:n2, :n2] = np.eye(n2)
    z = scipy.linalg.eigvals(P, E)
    z = z[np.isfinite(z)]
    return z[np.argsort(-z.real)]


# ---------------------------------------------------------------------------------------------
# stabilizing feedback design


@dataclass(frozen=True)
class FeedbackDesign:
    """Outcome of :func:`stabilizing_feedback`.

    Attributes
    ----------
    feedback : Feedback
        The designed feedback: ``gamma="dinv"`` with ``scale < 0``, or its constant form
        ``gamma = s D^{-1}(x_up)``.
    effective_gains : ndarray, shape (3,)
        ``k_i = s Ups_i / (1 + s Ups_2)``, through which alone the gains act (eq. 33).
    abscissa : float
        Largest real part [1/s] of the closed-loop poles at the upright with the nominal arm as plant.
    robust_abscissa : float
        The same, maximized over the nominal arm and its perturbed copies (the design's plants).
    stiffness : float
        Proposition 1's ``max |S d tau_fb / dq|`` at the nominal upright [N m/rad].
    beta : float
        The stiffness bound the design aimed at [N m/rad].
    zeros : ndarray
        Transmission zeros [1/s] of the output at the upright (open loop).
    """

    feedback: Feedback
    effective_gains: np.ndarray
    abscissa: float
    robust_abscissa: float
    stiffness: float
    beta: float
    zeros: np.ndarray

    @property
    def within_beta(self) -> bool:
        """The stiffness change at the upright is within beta (Proposition 1)."""
        return bool(self.stiffness <= self.beta * (1.0 + 1e-4))

    def describe(self) -> str:
        """One sentence about the design."""
        fb = self.feedback
        g = ", ".join(f"{x:.4g}" for x in fb.gains)
        k = ", ".join(f"{x:.3g}" for x in self.effective_gains)
        if isinstance(fb.gamma, str):
            gam = f"Gamma = {fb.scale:.4g} D^-1(x)"
        else:
            gam = f"Gamma = {fb.gamma_matrix(len(fb.gamma))[0, 0]:.4g} (s D^-1 at the upright, held constant)"
        s = (f"Stabilizing output feedback of the paper's form with the opposite sign: {gam}, "
             f"Ups = [{g}] (effective gains [{k}]); closed-loop abscissa at the upright {self.abscissa:.3g} 1/s, "
             f"worst over the design's perturbed models {self.robust_abscissa:.3g} 1/s; "
             f"|S d tau_fb/dq| = {self.stiffness:.3g} N m/rad at the upright")
        return s + (f" <= beta = {self.beta:g}." if self.within_beta else
                    f" > beta = {self.beta:g}: no robustly stabilizing gains within beta were found.")


def _paper_form(k, ups0, mode, bandwidth) -> Feedback:
    """Feedback(Ups, "dinv", s) with effective gains k (all <= 0, k_0 < 0) and Ups_0 = ups0."""
    rho = k[0] / ups0
    return Feedback(gains=(ups0, k[1] / rho, k[2] / rho), gamma="dinv", scale=rho / (1.0 - k[2]), mode=mode,
                    bandwidth=bandwidth)


def _constant_form(fb: Feedback, nominal: ArmParams, C) -> Feedback:
    """``fb`` (gamma="dinv") with Gamma frozen at its upright value ``s D^{-1}(x_up, u_eq)``."""
    q_up = nominal.upright()
    u_eq = nominal.equilibrium_input(q_up)
    m = nominal.m
    D = np.empty((m, m))
    if not decoupling(q_up, np.asarray(u_eq, float), np.ascontiguousarray(C, dtype=float), *pack(nominal), D):
        raise ValueError("the nominal mass matrix is not positive definite at the upright")
    return Feedback(gains=fb.gains, gamma=fb.scale * np.linalg.inv(D), scale=1.0, mode=fb.mode,
                    bandwidth=fb.bandwidth)


def _scaled(fb: Feedback, c: float) -> Feedback:
    """``fb`` with its Gamma multiplied by ``c``."""
    if isinstance(fb.gamma, str):
        return dataclasses.replace(fb, scale=fb.scale * c)
    return dataclasses.replace(fb, gamma=np.asarray(fb.gamma, dtype=float) * c)


def _effective(fb: Feedback) -> np.ndarray:
    s = fb.scale
    return np.array([s * g for g in fb.gains]) / (1.0 + s * fb.gains[2])


def stabilizing_feedback(nominal: ArmParams, C, *, gains=(200.0, 40.0, 1.0), mode: str = "model",
                         bandwidth: float = 40.0, dt: float = 1e-3, beta: float = 2.0, uncertainty: float = 0.25,
                         draws: int = 12, seed: int = 0, margin: float = 0.5, gamma: str = "constant",
                         candidates=()) -> FeedbackDesign:
    """A low-gain output feedback of the paper's form with the opposite sign that holds the upright.

    Parameters
    ----------
    nominal : ArmParams
        The controller's model (the design never sees the plant).
    C : array_like, shape (m, n)
        Output matrix.
    gains : sequence of 3 floats
        ``(Ups_0, Ups_1, Ups_2)``; their scale is scanned first, and ``Ups_0`` normalizes the result.
    mode : {"model", "measured"}
        Feedback evaluation (see :class:`Feedback`); the measured-mode filter is part of the loop.
    bandwidth : float
        Measured-mode filter corner [rad/s].
    dt : float
        Sample time [s]: the loop is designed as sampled, as it runs.
    beta : float
        Bound on Proposition 1's stiffness change ``|S d tau_fb/dq|`` at the upright [N m/rad].
    uncertainty : float
        The design's plants are the nominal arm and ``draws`` copies with every parameter
        scaled by a factor in [1 - uncertainty, 1 + uncertainty] (Gamma from the nominal).
    draws : int
        Number of perturbed plants.
    seed : int
        Seed of the perturbed plants.
    margin : float
        Required worst-case stability margin [1/s] over the design's plants.
    gamma : {"constant", "dinv"}
        Form of the result: ``Gamma = s D^{-1}(x)`` along the motion ("dinv", Theorem 2's form
        with the opposite sign) or the constant ``Gamma = s D^{-1}(x_up)`` of the upright
        ("constant", Remark 4's form). Both have the same poles at the upright; they differ
        away from it, where D(x) of a non-minimum-phase output may cross zero during a
        swing (the tip angle of the 3-DoF arm does) and ``s D^{-1}(x)`` then explodes.
    candidates : sequence of Feedback
        Further candidates to consider (e.g. another design), in the "dinv" form.

    Returns
    -------
    FeedbackDesign

    Raises
    ------
    ValueError
        When no feedback of this form stabilizes the nominal arm's upright.

    Notes
    -----
    ``u_fb = s D^{-1}(x) sum_i Ups_i (y_d^(i) - y^(i))`` with ``s < 0`` and y'' resolved through
    ``P = 1 + s Ups_2`` (eqs. 33-34) acts through the effective gains
    ``k_i = s Ups_i / (1 + s Ups_2)``. The poles are those of the sampled loop (RK4 plant, input
    held over a sample), ``ln(lambda) / dt``. Among the scale scan of ``gains``, the
    ``candidates`` and Nelder-Mead searches over ``log |k|``, the choice is: the largest
    worst-case margin with the stiffness change within beta; if none is robustly stable within
    beta, the smallest stiffness change among the robustly stable ones; else the most stable.
    """
    C = np.atleast_2d(np.asarray(C, dtype=float))
    gains = float_tuple("gains", gains, length=3, nonnegative=True)
    if gains[0] <= 0.0:
        raise ValueError(f"gains[0] (Ups_0) must be positive, got {gains!r}")
    choice("mode", mode, ("model", "measured"))
    beta = finite_float("beta", beta, nonnegative=True)
    uncertainty = finite_float("uncertainty", uncertainty, nonnegative=True)
    if uncertainty >= 1.0:
        raise ValueError(f"uncertainty must be in [0, 1), got {uncertainty!r}")
    draws = positive_int("draws", draws, minimum=0)
    margin = finite_float("margin", margin, nonnegative=True)
    choice("gamma", gamma, ("constant", "dinv"))
    rng = np.random.default_rng(seed)
    plants = [nominal] + ([nominal.perturbed(rng, uncertainty) for _ in range(draws)] if uncertainty > 0 else [])
    loops = [_ClosedLoop(p, nominal, C, None, dt) for p in plants]
    zeros = upright_zeros(nominal, C)
    seen: dict = {}

    def evaluate(k):
        key = tuple(np.round(np.log(np.abs(k) + 1e-300), 10))
        if key in seen:
            return seen[key]
        fb = _paper_form(k, gains[0], mode, bandwidth)
        worst, nom_a = -math.inf, math.inf
        for i, lp in enumerate(loops):
            lp.set_feedback(fb)
            try:
                a = float(np.max(_upright_poles(lp).real))
            except (ValueError, np.linalg.LinAlgError):
                a = math.inf
            a = a if math.isfinite(a) else math.inf
            worst = max(worst, a)
            if i == 0:
                nom_a = a
                if not math.isfinite(a):
                    worst = math.inf
                    break
        st = loops[0].upright_stiffness() if math.isfinite(nom_a) else math.inf
        seen[key] = (worst, nom_a, st, fb, np.asarray(k, float))
        return seen[key]

    def pick():
        ev = list(seen.values())
        ok = [e for e in ev if e[0] < -margin and e[2] <= beta * (1.0 + 1e-4)]
        if ok:
            return min(ok, key=lambda e: e[0]), True
        ok = [e for e in ev if e[0] < -margin]
        if ok:
            return min(ok, key=lambda e: e[2]), False
        ok = [e for e in ev if e[1] < 0.0]
        return (min(ok, key=lambda e: e[0]), False) if ok else (None, False)

    smax = 0.6 / gains[2] if gains[2] > 0 else 10.0
    for sc in -np.geomspace(1e-3 * smax, smax, 40):
        evaluate(np.array(gains) * sc / (1.0 + sc * gains[2]))
    for fb in candidates:
        if isinstance(fb, Feedback) and isinstance(fb.gamma, str) and fb.scale < 0 and fb.gains[0] > 0:
            evaluate(_effective(fb))
    best, within = pick()

    lo, hi = math.log(1e-4), math.log(1e3)

    def search(cost, start):
        def f(v):
            if np.any(v < lo) or np.any(v > hi):
                return 1e6
            e = evaluate(-np.exp(v))
            val = cost(e)
            return val if math.isfinite(val) else 1e6
        v0 = np.clip(np.log(np.maximum(np.abs(start), 1e-4)), lo, hi)
        r = scipy.optimize.minimize(f, v0, method="Nelder-Mead", options=dict(maxiter=300, xatol=1e-3, fatol=1e-5))
        return r

    starts = [best[4]] if best is not None else []
    if not within:
        # a coarse grid of effective gains, screened on the nominal arm alone; the most stable
        # ones start the searches
        screened = []
        lp = loops[0]
        for k0 in np.geomspace(0.3, 100.0, 11):
            for k1 in np.concatenate([[1e-3], np.geomspace(0.1, 30.0, 6)]):
                for k2 in (1e-3, 0.1, 0.3, 0.6, 1.0, 2.0):
                    k = -np.array([k0, k1, k2])
                    lp.set_feedback(_paper_form(k, gains[0], mode, bandwidth))
                    try:
                        a = float(np.max(_upright_poles(lp).real))
                    except (ValueError, np.linalg.LinAlgError):
                        continue
                    if math.isfinite(a):
                        screened.append((a, k))
        screened.sort(key=lambda e: e[0])
        for _, k in screened[:4]:
            evaluate(k)
            starts.append(k)
    for k0 in starts:
        search(lambda e: e[0] + 10.0 * max(0.0, e[2] - beta), k0)
    best, within = pick()
    if not within and best is not None:
        search(lambda e: e[2] + 100.0 * max(0.0, e[0] + margin), best[4])
        best, within = pick()
    if best is None or not best[1] < 0.0:
        raise ValueError("no output feedback of the form s D^-1 sum Ups_i e^(i) with s < 0 stabilizes the upright "
                         "of the nominal arm for this output")
    worst, nom_a, st, fb, k = best
    if gamma == "constant":
        fb = _constant_form(fb, nominal, C)
    return FeedbackDesign(feedback=fb, effective_gains=k, abscissa=float(nom_a), robust_abscissa=float(worst),
                          stiffness=float(st), beta=beta, zeros=zeros)


def _design_from_analysis(nominal, C, gains, mode, bandwidth, beta):
    """The analysis package's feedback design (a candidate for ours) when it is available, else None."""
    try:
        from ..analysis import design_feedback  # type: ignore[attr-defined]
    except ImportError:
        return None
    try:
        d = design_feedback(nominal, output=C, fb_gains=gains, beta=beta)
    except (ValueError, TypeError):
        return None
    fb = d if isinstance(d, Feedback) else getattr(d, "feedback", None)
    if not isinstance(fb, Feedback):
        return None
    if fb.mode != mode or fb.bandwidth != bandwidth:
        fb = dataclasses.replace(fb, mode=mode, bandwidth=bandwidth)
    return fb


# ---------------------------------------------------------------------------------------------
# options and learner


@dataclass(frozen=True)
class NormOptimalOptions:
    """Options of the norm-optimal learner (keyword ``**method_options`` of ``swing_up``).

    Parameters
    ----------
    track_weight : float
        Q: weight of the mean-square output error y_d - y over the whole trial [1/rad^2].
    state_weight : float
        Weight of the mean-square deviation of every joint from the upright over the hold
        (t > t_f) [1/rad^2].
    velocity_weight : float
        Weight of the mean-square joint velocities over the hold [s^2/rad^2].
    end_weight : float
        Weight of the final state deviation (``state_weight |q - q_up|^2 + velocity_weight |qd|^2``
        at the last sample) relative to the mean-square terms.
    state_ramp : bool
        Let the state weights rise linearly from 0 at t_f to their value at the end of the hold
        (True), or apply them uniformly over the hold.
    input_weight : float
        R: weight of the mean-square change of the feedforward ``u_{j+1} - u_j`` [1/input^2].
    effort_weight : float
        S: weight of the mean-square feedforward itself [1/input^2] (0: none).
    knot_spacing : float
        Spacing of the cubic B-spline knots of the feedforward correction [s].
    radius : float
        Initial trust radius: the RMS of the feedforward change per trial [input units].
    max_radius : float
        Largest trust radius [input units].
    min_radius : float
        Smallest trust radius. When rejected steps shrink the radius below it, learning has
        gone as far as the nominal model allows: if the best trial's tracking RMS is at most
        ``converged_rms`` the learner holds the best input from then on, otherwise the update
        raises ValueError (the run stops and says why).
    converged_rms : float
        See ``min_radius`` [rad].
    accept_ratio : float
        A trial's step is kept when (actual decrease) / (predicted decrease) exceeds this;
        otherwise the next trial starts again from the best feedforward with a smaller radius.
    stall_tol : float
        A step whose predicted decrease is below this fraction of the objective is judged by
        the objective alone (kept if it did not increase it) and leaves the radius unchanged:
        the learner has converged as far as the model resolves, and the ratio is noise.
    warm_start : int
        Before the first trial, up to this many updates on simulated trials of the nominal
        model itself (no plant trial is used); 0 starts from ``u0``.
    warm_rtol : float
        The warm start stops when a model trial improves the objective by less than this
        fraction.
    fd_step : float
        Central-difference step of the linearization.
    feedback : {"auto", "stabilizing", "paper", "none"} or Feedback
        In-trial feedback. ``"auto"``: the designed stabilizing feedback (:func:`stabilizing_feedback`)
        when the output is non-minimum phase at the nominal upright, else the paper's
        (Theorem 2). ``fb_scale`` multiplies the chosen scale.
    fb_gamma : {"constant", "dinv"}
        Form of the designed stabilizing feedback (see :func:`stabilizing_feedback`).
    design_beta : float
        Proposition 1's bound on the designed feedback's stiffness change at the upright [N m/rad].
    design_uncertainty : float
        Parameter spread of the perturbed models the feedback design must also stabilize.
    design_draws : int
        Number of those perturbed models.
    """

    track_weight: float = 1.0
    state_weight: float = 1.0
    velocity_weight: float = 0.1
    end_weight: float = 1.0
    state_ramp: bool = True
    input_weight: float = 1e-6
    effort_weight: float = 0.0
    knot_spacing: float = 0.05
    radius: float = 1.0
    max_radius: float = 20.0
    min_radius: float = 1e-6
    converged_rms: float = 1e-2
    accept_ratio: float = 0.0
    stall_tol: float = 1e-3
    warm_start: int = 30
    warm_rtol: float = 1e-2
    fd_step: float = 1e-6
    feedback: object = "auto"
    fb_gamma: str = "constant"
    design_beta: float = 2.0
    design_uncertainty: float = 0.25
    design_draws: int = 12

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        for name in ("track_weight", "state_weight", "velocity_weight", "end_weight", "effort_weight"):
            set_(name, finite_float(name, getattr(self, name), nonnegative=True))
        for name in ("input_weight", "knot_spacing", "radius", "max_radius", "min_radius", "fd_step", "warm_rtol",
                     "stall_tol", "converged_rms"):
            set_(name, finite_float(name, getattr(self, name), positive=True))
        if not isinstance(self.state_ramp, (bool, np.bool_)):
            raise ValueError(f"state_ramp must be True or False, got {self.state_ramp!r}")
        set_("state_ramp", bool(self.state_ramp))
        if self.track_weight == 0.0:
            raise ValueError(f"track_weight must be positive, got {self.track_weight!r}")
        if self.max_radius < self.radius:
            raise ValueError(f"max_radius must be >= radius ({self.radius!r}), got {self.max_radius!r}")
        if self.min_radius >= self.radius:
            raise ValueError(f"min_radius must be < radius ({self.radius!r}), got {self.min_radius!r}")
        set_("accept_ratio", finite_float("accept_ratio", self.accept_ratio))
        if not 0.0 <= self.accept_ratio < 1.0:
            raise ValueError(f"accept_ratio must be in [0, 1), got {self.accept_ratio!r}")
        set_("warm_start", positive_int("warm_start", self.warm_start, minimum=0))
        if not isinstance(self.feedback, Feedback):
            choice("feedback", self.feedback, FEEDBACK_CHOICES)
        choice("fb_gamma", self.fb_gamma, ("constant", "dinv"))
        set_("design_beta", finite_float("design_beta", self.design_beta, positive=True))
        set_("design_uncertainty", finite_float("design_uncertainty", self.design_uncertainty, nonnegative=True))
        if self.design_uncertainty >= 1.0:
            raise ValueError(f"design_uncertainty must be in [0, 1), got {self.design_uncertainty!r}")
        set_("design_draws", positive_int("design_draws", self.design_draws, minimum=0))

    @classmethod
    def from_kwargs(cls, **kw) -> "NormOptimalOptions":
        """Build from keyword options, naming any unknown one in the ValueError."""
        names = {f.name for f in dataclasses.fields(cls)}
        bad = sorted(set(kw) - names)
        if bad:
            raise ValueError(f"unknown norm-optimal option(s) {', '.join(map(repr, bad))}; "
                             f"known: {', '.join(sorted(names))}")
        return cls(**kw)


@dataclass
class _Base:
    """Linearized lifted model around one recorded trial (the current best)."""

    u_ff: np.ndarray
    cost: float
    H: np.ndarray
    Hobj: np.ndarray
    g: np.ndarray
    rms: float


class NormOptimalLearner:
    """Trust-region norm-optimal ILC on the nominal model linearized along the best recorded trial.

    Holds the feedforward; :meth:`update` takes each recorded trial. Only the nominal model is
    used (for the linearization and the feedback's ``Gamma``); the plant is seen through its
    trials.

    Parameters
    ----------
    nominal : ArmParams
        The controller's model.
    C : ndarray, shape (m, n)
        Output matrix.
    yd : ndarray, shape (K, 3, m)
        Reference and derivatives at the samples.
    dt : float
        Sample time [s].
    u0 : ndarray, shape (K, m)
        Initial feedforward.
    tf : float
        End of the transition [s]; the samples after it are the hold.
    feedback : Feedback or None
        The in-trial feedback the trials run with (part of the linearized closed loop).
    options : NormOptimalOptions
        Weights, basis and step control.

    Attributes
    ----------
    radius : float
        Current trust radius (RMS of the next feedforward change) [input units].
    history : list of dict
        Per update: ``cost`` (the trial's objective), ``predicted`` and ``ratio`` (of the step
        that led to it), ``accepted``, ``radius`` and ``step`` (RMS of the next change).
    iteration : int
        Number of plant trials processed.
    warm_history : list of dict
        The same records for the warm start's model trials; ``warm_trials`` counts them.
    notes : list of str
        Sentences about the feedback design and the warm start (``swing_up`` adds them to the
        run's diagnostics).

    Notes
    -----
    With ``x_{k+1} = Phi(x_k, uff_k + u_fb(x_k, uff_k))`` the sampled closed loop of the nominal
    model, the trial's state responds to a feedforward change ``du = B theta`` (cubic B-splines)
    as ``dx_k = S_k theta``, ``S_{k+1} = F_k S_k + G_k B_k`` with F, G its Jacobians along the
    recorded trial (central differences of the compiled closed-loop step, which reproduces the
    simulator's sample). With residuals ``r`` (weighted output error over [0, T]; deviation of
    every joint and velocity from the upright over the hold, with a weight rising linearly
    from t_f, and at the end) and ``J = dr/dtheta``, the update minimizes
    ``||r + J theta||^2 + theta^T (R + S) theta + 2 theta^T B^T S u`` subject to
    ``||B theta||_rms <= radius`` (More-Sorensen). The ratio of the next trial's actual decrease
    of the objective to the predicted one sets the next radius (a quarter of the step when the
    objective did not decrease, half of it below 0.25, doubled above 0.75 at the boundary). A
    step that does not decrease the objective is rejected: the next trial starts again from
    the best feedforward with the smaller radius, so a poor model slows learning down instead
    of blowing it up. The lifted model is linearized along the best trial only.
    """

    def __init__(self, nominal: ArmParams, C, yd, dt, u0, tf, feedback: Feedback | None,
                 options: NormOptimalOptions | None = None):
        self.nominal = nominal
        self.C = np.ascontiguousarray(np.atleast_2d(np.asarray(C, dtype=float)))
        self.yd = np.asarray(yd, dtype=float)
        self.dt = finite_float("dt", dt, positive=True)
        self.tf = finite_float("tf", tf, positive=True)
        self.options = NormOptimalOptions() if options is None else options
        if not isinstance(self.options, NormOptimalOptions):
            raise ValueError(f"options must be a NormOptimalOptions, got {type(options).__name__}")
        if feedback is not None and not isinstance(feedback, Feedback):
            raise ValueError(f"feedback must be a Feedback or None, got {type(feedback).__name__}")
        self.feedback = feedback
        K = self.yd.shape[0]
        m = nominal.m
        if self.yd.ndim != 3 or self.yd.shape[1:] != (3, m):
            raise ValueError(f"yd must have shape (K, 3, {m}), got {self.yd.shape}")
        u0 = np.asarray(u0, dtype=float)
        if u0.shape != (K, m):
            raise ValueError(f"u0 must have shape ({K}, {m}), got {u0.shape}")
        self.t = np.arange(K) * self.dt
        self.hold = self.t > self.tf + 1e-12
        self._loop = _ClosedLoop(nominal, nominal, self.C, feedback, self.dt)
        self._yd_fb = self.yd
        if self._loop.measured:
            z0 = np.zeros((3, m))
            z0[0] = self.C @ np.zeros(nominal.n)
            self._yd_fb = filtered_reference(self.yd, self._loop.Ad, self._loop.Bd, z0)
        self._basis()
        self.u_ff = u0.copy()
        self.radius = self.options.radius
        self.iteration = 0
        self.history: list[dict] = []
        self.warm_history: list[dict] = []
        self.warm_trials = 0
        self.notes: list[str] = []
        self._best: _Base | None = None
        self._pending: dict | None = None
        self._stalled = False
        self._warming = False

    # ------------------------------------------------------------------ basis
    def _basis(self):
        T = self.t[-1]
        k = 3
        n_int = max(1, int(round(T / self.options.knot_spacing)))
        inner = np.linspace(0.0, T, n_int + 1)
        knots = np.r_[[0.0] * k, inner, [T] * k]
        D = BSpline.design_matrix(np.clip(self.t, 0.0, T), knots, k)
        D = D.tocsr()
        counts = np.diff(D.indptr)
        if not np.all(counts == k + 1):
            raise ValueError("unexpected B-spline design matrix layout")
        self._bidx = np.ascontiguousarray(D.indices.reshape(-1, k + 1).astype(np.int64))
        self._bval = np.ascontiguousarray(D.data.reshape(-1, k + 1))
        self.nbasis = D.shape[1]
        self._B = D  # sparse (K, nbasis)
        K = self.t.size
        self._gram = np.asarray((D.T @ D).toarray()) / K
        self._gram_m = np.ascontiguousarray(np.kron(np.eye(self.nominal.m), self._gram))

    @property
    def n_coefficients(self) -> int:
        """Number of spline coefficients of one update (m times the basis size)."""
        return self.nominal.m * self.nbasis

    def _expand(self, theta: np.ndarray) -> np.ndarray:
        """Feedforward change (K, m) of coefficients ``theta`` (m * nbasis,)."""
        m = self.nominal.m
        return np.asarray(self._B @ theta.reshape(m, self.nbasis).T)

    # ------------------------------------------------------------------ measurements
    def _measured(self, trial: Trial):
        K = self.yd.shape[0]
        if trial.t.shape[0] != K:
            raise ValueError(f"trial has {trial.t.shape[0]} samples, expected {K}")
        noise = trial.meta.get("noise", 0.0) if trial.meta else 0.0
        q = np.asarray(trial.q + noise, dtype=float)
        if self._loop.measured:
            qd = smoothed_derivatives(q, self.dt)[:, 1, :]
            Z = np.asarray(trial.y_measured, dtype=float)
        else:
            qd = np.asarray(trial.qd, dtype=float)
            Z = np.zeros((K, 3, self.nominal.m))
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise ValueError("the recorded trial contains non-finite states")
        return q, qd, Z

    def _weights(self):
        o = self.options
        K = self.t.size
        wq = np.full(K, o.track_weight / K)
        # the state weight rises linearly over the hold: at t_f the zero dynamics may still move
        # (exact tracking excites them), at the end the arm must be at rest at the upright
        T = self.t[-1]
        ramp = np.where(self.hold, (self.t - self.tf) / max(T - self.tf, 1e-12), 0.0) if o.state_ramp \
            else self.hold.astype(float)
        ws = ramp * o.state_weight / K
        wv = ramp * o.velocity_weight / K
        ws[-1] += o.end_weight * o.state_weight
        wv[-1] += o.end_weight * o.velocity_weight
        return wq, ws, wv

    def _residual(self, q, qd):
        """Weighted residual vector r (the objective is ||r||^2) and its blocks' weights."""
        wq, ws, wv = self._weights()
        e = self.yd[:, 0, :] - q @ self.C.T  # (K, m)
        dq = q - self.nominal.upright()[None, :]
        r = np.concatenate([(np.sqrt(wq)[:, None] * e).ravel(), (np.sqrt(ws)[:, None] * dq)[ws > 0].ravel(),
                            (np.sqrt(wv)[:, None] * qd)[wv > 0].ravel()])
        return r, (wq, ws, wv)

    def objective(self, trial: Trial) -> float:
        """The measured objective of a trial: ||r||^2 plus the effort term (no step term)."""
        q, qd, _ = self._measured(trial)
        r, _ = self._residual(q, qd)
        return float(r @ r) + self._effort(trial.u - trial.u_fb)

    def _effort(self, u_ff) -> float:
        w = self.options.effort_weight
        return float(w * np.mean(np.sum(u_ff**2, axis=1))) if w > 0.0 else 0.0

    # ------------------------------------------------------------------ model
    def _linear_model(self, trial: Trial) -> _Base:
        q, qd, Z = self._measured(trial)
        u_ff = np.asarray(trial.u - trial.u_fb, dtype=float)
        n, m = self.nominal.n, self.nominal.m
        F, G = self._loop.linearize(q, qd, Z, u_ff, self._yd_fb, h=self.options.fd_step)
        K = q.shape[0]
        nt = m * self.nbasis
        r, (wq, ws, wv) = self._residual(q, qd)
        e = self.yd[:, 0, :] - q @ self.C.T
        dq = q - self.nominal.upright()[None, :]
        Hobj = np.empty((nt, nt))
        g = np.empty(nt)
        ok = _lifted(F, G, self._bidx, self._bval, self.nbasis, self.C, wq, ws, wv, np.ascontiguousarray(e),
                     np.ascontiguousarray(dq), np.ascontiguousarray(qd), Hobj, g, np.empty((0, 2 * n, nt)))
        if not ok:
            raise ValueError("the lifted sensitivity of the nominal closed loop is not finite "
                             "(the linearized loop is unstable along the trial)")
        o = self.options
        if o.effort_weight > 0.0:
            Hobj = Hobj + o.effort_weight * self._gram_m
            g = g + o.effort_weight * np.asarray(self._B.T @ u_ff).T.ravel() / K
        H = Hobj + o.input_weight * self._gram_m
        track = self.t <= self.tf + 1e-12
        rms = float(np.sqrt(np.mean((self.yd[:, 0, :] - q @ self.C.T)[track] ** 2)))
        return _Base(u_ff=u_ff, cost=float(r @ r) + self._effort(u_ff), H=H, Hobj=Hobj, g=g, rms=rms)

    def _solve(self, base: _Base, radius: float):
        """Trust-region step: theta, predicted decrease of the objective, RMS of the step."""
        theta = np.empty(base.g.shape[0])
        st = _trust_step(base.H, base.g, self._gram_m, float(radius), theta)
        if st != 0:
            raise ValueError("the norm-optimal normal matrix is not positive definite (increase input_weight)")
        pred = -float(2.0 * base.g @ theta + theta @ (base.Hobj @ theta))
        step = float(math.sqrt(max(theta @ (self._gram_m @ theta), 0.0)))
        return theta, pred, step

    # ------------------------------------------------------------------ protocol
    def config(self) -> dict:
        """JSON-ready description: the feedback, the options and the warm start."""
        fb = self.feedback
        if fb is None:
            fbd = None
        else:
            fbd = dict(gains=[float(x) for x in fb.gains], scale=float(fb.scale), mode=fb.mode,
                       bandwidth=float(fb.bandwidth),
                       gamma=fb.gamma if isinstance(fb.gamma, str) else [[float(x) for x in r] for r in fb.gamma])
        opts = {}
        for f in dataclasses.fields(self.options):
            v = getattr(self.options, f.name)
            opts[f.name] = "user Feedback" if isinstance(v, Feedback) else v
        return dict(feedback=fbd, options=opts, coefficients=self.n_coefficients,
                    warm_start_trials=self.warm_trials)

    def feedforward(self) -> np.ndarray:
        """The feedforward input to apply in the next trial, shape (K, m)."""
        return self.u_ff.copy()

    def update(self, trial: Trial) -> np.ndarray:
        """Step control on the trial just run, then the next feedforward, shape (K, m).

        Raises
        ------
        ValueError
            When the trial does not match the reference, the nominal closed loop cannot be
            linearized along it, or rejected steps shrank the trust radius below ``min_radius``.
        """
        if not trial.ok:
            raise ValueError(f"the trial did not complete ({trial.message})")
        o = self.options
        cost = self.objective(trial)
        if not math.isfinite(cost):
            raise ValueError("the objective of the trial is not finite")
        rec = dict(cost=cost, predicted=math.nan, ratio=math.nan, accepted=True, radius=self.radius, step=0.0)
        if self._stalled and self._best is not None and cost >= self._best.cost:
            rec["accepted"] = False
            self.iteration += 1
            self.history.append(rec)
            return self.u_ff
        self._stalled = False
        accepted = True
        if self._pending is not None and self._best is not None:
            pred = self._pending["pred"]
            actual = self._best.cost - cost
            step = self._pending["step"]
            ratio = actual / pred if pred > 0.0 else math.nan
            rec.update(predicted=pred, ratio=ratio)
            if pred <= o.stall_tol * self._best.cost:
                # converged as far as the model can tell: the ratio is round-off or noise, so
                # keep the better trial and leave the radius alone
                accepted = cost <= self._best.cost
            else:
                accepted = ratio > o.accept_ratio
                if not accepted:
                    self.radius = 0.25 * step
                elif ratio < 0.25:
                    self.radius = max(0.5 * step, o.min_radius)
                elif ratio > 0.75 and step >= 0.95 * self.radius:
                    self.radius = min(2.0 * self.radius, o.max_radius)
            rec["accepted"] = accepted
        if accepted or self._best is None:
            self._best = self._linear_model(trial)
        self.iteration += 1
        rec["radius"] = self.radius
        self.history.append(rec)
        if self.radius < o.min_radius:
            self._pending = None
            self.u_ff = self._best.u_ff.copy()
            if self._best.rms > o.converged_rms:
                raise ValueError(f"the trust region collapsed (radius {self.radius:.3g} < min_radius {o.min_radius:g}) "
                                 f"at a tracking RMS of {self._best.rms:.3g} rad: the plant does not confirm the "
                                 "improvements the nominal model predicts")
            # converged as far as the model resolves: hold the best input
            if not self._warming:
                self.notes.append(f"Norm-optimal learning converged at trial {self.iteration} (RMS "
                                  f"{self._best.rms:.3g} rad): the nominal model predicts no further improvement "
                                  "that the plant confirms; the best input is held.")
            self._stalled = True
            rec["radius"] = self.radius = max(self.radius, o.min_radius)
            return self.u_ff
        radius = self.radius
        theta, pred, step = self._solve(self._best, radius)
        self._pending = dict(pred=pred, step=step)
        self._last_step = step
        self.u_ff = self._best.u_ff + self._expand(theta)
        rec["step"] = step
        return self.u_ff

    # ------------------------------------------------------------------ warm start
    def _restart_steps(self):
        self._best = None
        self._pending = None
        self._stalled = False
        self.radius = self.options.radius

    def _model_iterations(self, feedback, budget: int, rms_stop: float) -> tuple[int, bool]:
        """Updates on simulated trials of the nominal model under ``feedback``: (trials used, first blew up)."""
        o = self.options
        used = 0
        while used < budget:
            tr = simulate(self.nominal, self.u_ff, dt=self.dt, output=self.C, reference=self.yd,
                          feedback=feedback, nominal=self.nominal, noise=0.0)
            used += 1
            if not tr.ok:
                if self._best is None or self._pending is None:
                    return used, True
                # a model trial that blows up is a rejected step
                self.radius = 0.25 * self._pending["step"]
                if self.radius < o.min_radius:
                    break
                theta, pred, step = self._solve(self._best, self.radius)
                self._pending = dict(pred=pred, step=step)
                self.u_ff = self._best.u_ff + self._expand(theta)
                continue
            prev = self._best.cost if self._best is not None else math.inf
            try:
                self.update(tr)
            except ValueError:
                break
            if self._stalled:
                break
            h = self.history[-1]
            if h["accepted"] and (self._best.rms < rms_stop or (self._best.cost > (1.0 - o.warm_rtol) * prev
                                                                and self._last_step < 0.95 * h["radius"])):
                break
        if self._best is not None:
            self.u_ff = self._best.u_ff.copy()
        return used, False

    def warm_start(self, iterations: int | None = None) -> int:
        """Run the update on simulated trials of the nominal model; returns the model trials used.

        The plant is not involved. When the first model trial under the full feedback leaves
        the state bounds (far from the upright a feedback designed for it may destabilize the
        swing; with ``Gamma = s D^{-1}(x)``, D can cross zero), the feedback is scaled down for
        the model trials and restored step by step (a continuation in the feedback gain). The
        first plant trial then applies the best feedforward found, and the step control restarts.
        """
        o = self.options
        budget = o.warm_start if iterations is None else positive_int("warm_start", iterations, minimum=0)
        full = self.feedback
        used = 0
        c, c_ok = 1.0, None
        hist = []
        self._warming = True
        while used < budget:
            fb = full if (full is None or c == 1.0) else _scaled(full, c)
            self._loop.set_feedback(fb)
            self._restart_steps()
            n_used, blew = self._model_iterations(fb, budget - used, 0.0 if c == 1.0 else 1e-2)
            used += n_used
            hist.extend(self.history)
            self.history = []
            if blew:
                c = 0.5 * c if c_ok is None else 0.5 * (c + c_ok)
                if c < 1.0 / 64 or (c_ok is not None and c - c_ok < 1e-2):
                    break
                continue
            c_ok = c
            if c == 1.0:
                break
            c = min(1.0, 2.0 * c)
        self._warming = False
        self._loop.set_feedback(full)
        rms = self._best.rms if self._best is not None else math.nan
        partial = c_ok is not None and c_ok < 1.0
        self.notes.append(f"Norm-optimal warm start: {used} simulated trials of the nominal model"
                          + (f" (feedback continuation, reached {c_ok:g} of the gain)" if partial else "")
                          + (f", model RMS {rms:.3g} rad." if math.isfinite(rms) else "."))
        self.warm_history = hist
        self.warm_trials = used
        self.history = []
        self._restart_steps()
        self.iteration = 0
        return used


# ---------------------------------------------------------------------------------------------
# assembly


def _choose_feedback(nominal, C, *, option, fb_gains, fb_scale, mode, bandwidth, dt, options, notes):
    if isinstance(option, Feedback):
        notes.append("norm-optimal feedback: user-supplied")
        return option
    if fb_scale == 0.0 or option == "none":
        notes.append("norm-optimal: no in-trial feedback")
        return None
    zeros = upright_zeros(nominal, C)
    rhp = zeros[zeros.real > 1e-9]
    if option == "auto":
        option = "stabilizing" if rhp.size else "paper"
        if rhp.size:
            notes.append(f"The output is non-minimum phase at the upright (zero at "
                         f"{', '.join(f'{z.real:.3g}' for z in rhp)} 1/s): Theorem 2's feedback "
                         "Gamma = D^-1 destabilizes it; using a designed low-gain feedback of the opposite sign.")
    if option == "paper":
        notes.append("norm-optimal feedback: Theorem 2 (Gamma = D^-1)")
        return paper_feedback(fb_gains, mode=mode, scale=fb_scale, bandwidth=bandwidth)
    other = _design_from_analysis(nominal, C, fb_gains, mode, bandwidth, options.design_beta)
    d = stabilizing_feedback(nominal, C, gains=fb_gains, mode=mode, bandwidth=bandwidth, dt=dt,
                             beta=options.design_beta, uncertainty=options.design_uncertainty,
                             draws=options.design_draws, gamma=options.fb_gamma,
                             candidates=[other] if other is not None else [])
    fb = d.feedback
    notes.append(d.describe())
    if fb_scale != 1.0:
        fb = _scaled(fb, fb_scale)
    return fb


def make_norm_optimal(*, arm: ArmParams, nominal: ArmParams, C, yd, dt: float, u0, tf: float,
                      fb_gains=(200.0, 40.0, 1.0), fb_scale: float = 1.0, mode: str = "model",
                      bandwidth: float = 40.0, **options) -> tuple[NormOptimalLearner, Feedback | None]:
    """Norm-optimal learner and its in-trial feedback for :func:`~compliant_ilc.control.learning.swing_up`.

    Parameters
    ----------
    arm : ArmParams
        The plant; only its sizes are checked (the learner never uses its parameters).
    nominal : ArmParams
        The controller's model: linearization, feedback design and ``Gamma = D^{-1}``.
    C : ndarray, shape (m, n)
        Output matrix.
    yd : ndarray, shape (K, 3, m)
        Reference over [0, t_f + hold] at the samples.
    dt : float
        Sample time [s].
    u0 : ndarray, shape (K, m)
        Initial feedforward (the warm start begins from it).
    tf : float
        Transition time [s]; later samples are the hold.
    fb_gains : sequence of 3 floats
        Ups of the feedback (the stabilizing design chooses their scale, or all three).
    fb_scale : float
        Multiplies the chosen feedback's scale (0 switches it off).
    mode : {"model", "measured"}
        Feedback evaluation.
    bandwidth : float
        Measured-mode filter corner [rad/s].
    **options
        Fields of :class:`NormOptimalOptions`; an unknown name raises ValueError.

    Returns
    -------
    learner : NormOptimalLearner
        Already warm-started on the nominal model when ``warm_start > 0``.
    feedback : Feedback or None
    """
    opts = NormOptimalOptions.from_kwargs(**options)
    if not isinstance(nominal, ArmParams) or not isinstance(arm, ArmParams):
        raise ValueError("arm and nominal must be ArmParams")
    if nominal.n != arm.n or nominal.actuated != arm.actuated:
        raise ValueError("nominal must have the same joints and actuation as arm")
    choice("mode", mode, ("model", "measured"))
    fb_gains = float_tuple("fb_gains", fb_gains, length=3, nonnegative=True)
    fb_scale = finite_float("fb_scale", fb_scale)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    notes: list[str] = []
    feedback = _choose_feedback(nominal, C, option=opts.feedback, fb_gains=fb_gains, fb_scale=fb_scale, mode=mode,
                                bandwidth=bandwidth, dt=dt, options=opts, notes=notes)
    learner = NormOptimalLearner(nominal, C, yd, dt, u0, tf, feedback, opts)
    learner.notes.extend(notes)
    if opts.warm_start > 0:
        learner.warm_start()
    return learner, feedback


# ---------------------------------------------------------------------------------------------
# Proposition 1


def stiffness_variation(trial: Trial, feedback: Feedback | None, *, plant: ArmParams, nominal: ArmParams | None = None,
                        C=None, h: float = 1e-6, stride: int = 10) -> float:
    """Proposition 1's stiffness change along a trial: max over samples of ``|S d tau_fb / dq|`` [N m/rad].

    Central differences of the feedback law (eq. 7; y'' resolved through the loop in model mode)
    with respect to each joint angle at the recorded states, every ``stride``-th sample, in
    the infinity norm of eq. (6).

    Parameters
    ----------
    trial : Trial
        A recorded trial (its ``meta`` holds the output matrix and the reference).
    feedback : Feedback or None
        The feedback the trial ran with (None gives 0).
    plant, nominal : ArmParams
        The simulated arm and the controller's model (default: the plant).
    C : array_like, optional
        Output matrix (default ``trial.meta["C"]``).
    h : float
        Difference step [rad].
    stride : int
        Sample stride.

    Raises
    ------
    ValueError
        When the feedback law cannot be evaluated at a recorded state.
    """
    if feedback is None:
        return 0.0
    nominal = plant if nominal is None else nominal
    C = np.atleast_2d(np.asarray(trial.meta["C"] if C is None else C, dtype=float))
    loop = _ClosedLoop(plant, nominal, C, feedback, trial.dt)
    yd = np.asarray(trial.meta["yd"], dtype=float)
    m = plant.m
    if loop.measured:
        z0 = np.zeros((3, m))
        z0[0] = C @ trial.q[0]
        yd = filtered_reference(yd, loop.Ad, loop.Bd, z0)
        Z = trial.y_measured
    else:
        Z = np.zeros((trial.steps, 3, m))
    uff = trial.u - trial.u_fb
    best = 0.0
    for k in range(0, trial.steps, positive_int("stride", stride)):
        v = loop.feedback_stiffness(trial.q[k], trial.qd[k], Z[k], uff[k], yd[k], h=h)
        if not math.isfinite(v):
            raise ValueError(f"the feedback law cannot be evaluated at t = {trial.t[k]:.3f} s")
        best = max(best, v)
    return best
