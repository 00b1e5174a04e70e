"""Compiled closed loop: one sample (feedback, measurement, implicit y'', RK4 step) and its drivers.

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

The closed-loop sample
----------------------
:func:`closed_loop_sample` is the only place where this loop is written. Its compiled drivers,
all in this file, add only what is theirs: :func:`run_trial` and :func:`run_batch` (noise,
records, state bounds), :func:`_along_loop` (central differences of one sample, behind
:meth:`.sensitivity.SampledLoop.linearize`, or the law at recorded states and its
q-derivative, Proposition 1). The arguments come in groups (tuples: a compiled
call of more than 30 arguments becomes a star-args call, which cannot pass literal sizes):
``arms = (plant, nominal, C, same)``; ``law``, the controller's parameters with one sub-group
per part of the loop, ``(feedback, measurement, lab)``, built only by :func:`controller_law`;
``state = (q, qd, z, w)`` and ``nxt``, the plant's, the filter's and the laboratory's state
before and after; ``obs = (qm, uffk, ydk, vk)``, what the sample is given: the encoder's
positions, feedforward, reference, input noise.

The laboratory effects (:mod:`compliant_ilc.system.lab`: servo lag, rate and range, delay,
encoder rounding, controller period, input noise, friction) are the sub-group ``lab``
(:func:`._lab.lab_law`), read by :func:`closed_loop_sample`; the drivers pass ``law`` through
unopened. The effects with memory (servo, delay line, held command) live in ``w``, which the
three functions that map the state to the sensitivities' state vector (:func:`_load_state`,
:func:`_perturb_state`, :func:`_state_component`) include; friction acts in every RK4 stage
(:func:`compliant_ilc.model.kernels._friction`). With no effect on, a sample does the same
floating-point operations as without a laboratory.

Status codes returned by :func:`run_trial`: 0 ok, 1 non-finite state, 2 state bound
exceeded, 3 singular decoupling matrix, 4 mass matrix not positive definite,
5 algebraic loop did not converge.

The loop compiles the dynamics of :mod:`compliant_ilc.model.kernels` and the pieces of
:mod:`._implicit` and :mod:`._dense` into itself. numba's on-disk cache checks only the file
that defines a cached function, so after editing those delete the ``kernels.*.nbi``/``.nbc``
files under ``simulate/__pycache__`` (or touch this file), or the trials keep running the old
code. For the same reason every compiled caller of :func:`closed_loop_sample` lives in this file.
"""

from __future__ import annotations

import functools
from typing import Any

import numba as nb
import numpy as np

from ..model.kernels import (
    _angles,
    _decoupling_from_factor,
    _friction,
    _mass_bias,
    _net_force,
    _rk4_ws,
    _speeds,
    cho_solve,
    cholesky,
    read_only,
)
from ..system.feedback import Feedback, derivative_filter
from ._dense import _dinv_gain
from ._implicit import _into_drivers, implicit_feedback
from ._lab import ideal_group
from ._parallel import in_parallel

_JIT: dict[str, Any] = dict(cache=True, nogil=True, error_model="numpy")
_LEAF: dict[str, Any] = dict(_JIT, _nrt=False, inline="always")  # allocation-free: see compliant_ilc.model.kernels
# the large pieces of the sample: inlined into the drivers, not into the sample (see _into_drivers)
_PIECE: dict[str, Any] = dict(_JIT, _nrt=False, inline=_into_drivers)
# the loops of the drivers: allocation-free too, but functions of their own, not inlined into
# the reference-counted functions that allocate their workspace (where every use of a
# workspace view would be counted)
_LOOP: dict[str, Any] = dict(_JIT, _nrt=False)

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
# returned by closed_loop_sample when the sample itself is valid but the RK4 step from it
# failed (the mass matrix at a stage): a trial still records the sample, then stops (status 4)
_STEP_FAILED = -4


# ---------------------------------------------------------------------------------------------
# the controller's parameters


@functools.lru_cache(maxsize=64)
def _filter(bandwidth: float, dt: float):
    return derivative_filter(bandwidth, dt)


def controller_law(feedback: Feedback | None, m: int, dt: float, lab: tuple | None = None) -> tuple:
    """The parameter group ``law`` of :func:`closed_loop_sample` for ``feedback`` (None: open loop).

    ``m``: number of inputs and outputs; ``dt``: sample time [s]; ``lab``: the laboratory group
    (:func:`._lab.lab_law`; None: no effect). The measured-mode filter is discretized at the
    controller's period. Returns ``((fb_mode, gamma_const (m, m), gamma_scale, ups (3,)),
    (meas_mode, Ad (3, 3), Bd (3,)), lab)``.
    """
    if lab is None:
        lab = ideal_group(m)
    if feedback is None:
        return (FB_NONE, np.zeros((m, m)), 1.0, np.zeros(3)), (MODE_MODEL, np.eye(3), np.zeros(3)), lab
    if not isinstance(feedback, Feedback):
        raise ValueError(f"feedback must be a Feedback, got {type(feedback).__name__}")
    fb = (FB_DINV if isinstance(feedback.gamma, str) else FB_CONST,
          np.ascontiguousarray(feedback.gamma_matrix(m), dtype=float), float(feedback.scale),
          np.ascontiguousarray(feedback.gains, dtype=float))
    if feedback.mode == "measured":
        Ad, Bd = _filter(float(feedback.bandwidth), float(dt) * lab[0])
        return fb, (MODE_MEASURED, Ad, Bd), lab
    return fb, (MODE_MODEL, np.eye(3), np.zeros(3)), lab


@nb.njit(**_LEAF)
def _same_model(plant, nominal):
    """True when the nominal packed model equals the plant's (the controller knows the plant)."""
    ph, pg, pd, pc, pk, _, pe = plant
    nh, ng, nd, nc, nk, _, ne = nominal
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


# ---------------------------------------------------------------------------------------------
# the closed-loop sample


@nb.njit(**_JIT)
def _sample_work(n, m):
    """``(VW (9, n), MM (3, n, n), ST (2, 3, n), SM (10, m), MMm (5, m, m))``: see :func:`closed_loop_sample`."""
    return (np.empty((9, n)), np.empty((3, n, n)), np.empty((2, 3, n)), np.zeros((10, m)), np.empty((5, m, m)))


@nb.njit(**_PIECE)
def _gain(D, scale, G, W, e, x, r):
    """:func:`._dense._dinv_gain`, inlined as a piece of the sample (see :func:`_into_drivers`)."""
    return _dinv_gain(D, scale, G, W, e, x, r)


@nb.njit(**_PIECE)
def _rk4(q, qd, a1, u, dt, h, gmu, damp, coeff, kappa, act, eq, qn, qdn, qt, Vs, As, M, L, c, s, w2, N, f, fric):
    """:func:`compliant_ilc.model.kernels._rk4_ws`, inlined as a piece of the sample (:func:`_into_drivers`)."""
    return _rk4_ws(q, qd, a1, u, dt, h, gmu, damp, coeff, kappa, act, eq, qn, qdn, qt, Vs, As, M, L, c, s, w2, N, f,
                   fric)


@nb.njit(**_LEAF)
def closed_loop_sample(arms, law, dt, state, obs, nxt, outs, work, advance, npin, mpin):
    """One sample of the closed loop: effects, gain, feedback (eq. 7), accelerations, filter, RK4 step.

    Parameters
    ----------
    arms : tuple
        ``(plant, nominal, C, same)``: packed plant and nominal models, output matrix (m, n),
        and True when the two models are equal (:func:`_same_model`).
    law : tuple
        The controller's parameters (:func:`controller_law`).
    dt : float
        Sample time and RK4 step [s].
    state : tuple
        ``(q (n,), qd (n,), z (3, m), w (nw,))``: the plant's state at t_k, the filter state
        (the estimate of y, y', y'' from the measurements up to k-1; read in measured mode
        only) and the laboratory's memory (:func:`lab_size`).
    obs : tuple
        ``(qm (n,), uffk (m,), ydk (3, m), vk (m,))``: joint positions as the encoder reads
        them [rad] (before rounding and delay), feedforward, reference y_d, y_d', y_d'' (in
        measured mode, the filtered reference), and the input noise.
    nxt : tuple
        ``(qn, qdn, zn, wn)`` receive the state at t_{k+1} (``qn``, ``qdn`` only with ``advance``).
    outs : tuple
        ``(u, ufb (m,), qdd (n,), ym (3, m), qc (n,))`` receive the applied input, its feedback
        part, the accelerations under it, what the controller used for y, y', y'', and the joint
        angles it measured.
    work : tuple
        Scratch (:func:`_sample_work`). When the laboratory shapes the input (servo, range or
        input noise), ``work[3][9]`` (m,) receives the controller's command of the sample (u_ff
        plus the commanded feedback, after the zero-order hold, before servo, range and noise),
        which the trial drivers record as the command.
    advance : bool
        Take the RK4 step (the input held over the sample).
    npin, mpin : int
        0, or n and m as compile-time constants (:func:`pinned_sizes`): the sample is compiled
        once per pinned size and shared by all drivers.

    Returns
    -------
    int
        0, a status code of :data:`STATUS_MESSAGES` (3, 4, 5: the sample is invalid), or
        :data:`_STEP_FAILED` (the sample is valid, the step from it failed).

    Notes
    -----
    The plant's M(q) is factored once and serves the implicit feedback, the accelerations and
    the first RK4 stage; when the nominal model is the plant and the measurement is exact,
    the same factor also gives Gamma = D^{-1}. So a step costs four evaluations of M (the RK4
    minimum), five when the controller's model differs from the plant or the measurement is
    noisy. The laboratory (:mod:`compliant_ilc.system.lab`) acts in the order of that module:
    measurement, controller tick, servo and range, input noise; friction in every RK4 stage.
    """
    plant, nominal, C, same = arms
    ph, pg, pd, pc, pk, pa, pe = plant
    nh, ng, nd, nc, nk, na, ne = nominal
    fbl, msl, lbl = law
    fb_mode, gamma_const, gamma_scale, ups = fbl
    meas_mode, Ad, Bd = msl
    period, a_servo, lo, hi, rate_step, shaped, servo, delay, qstep, fric, noisy = lbl
    q, qd, z, w = state
    qm, uffk, ydk, vk = obs
    qn, qdn, zn, wn = nxt
    u, ufb, qdd, ym, qc = outs
    VW, MM, ST, SM, MMm = work
    n = q.shape[0]
    m = uffk.shape[0]
    c, s, w2, N, f, qt, x, fs, a0 = VW[0], VW[1], VW[2], VW[3], VW[4], VW[5], VW[6], VW[7], VW[8]
    Vs, As = ST[0], ST[1]  # RK4 stage velocities and accelerations (3, n)
    M, L, LN = MM[0], MM[1], MM[2]  # L: Cholesky factor of M(q); LN: of the nominal M at the measured q
    E, rhs, du, e1, r1, x1, step, ubest, ymeas = SM[0], SM[1], SM[2], SM[3], SM[4], SM[5], SM[6], SM[7], SM[8]
    ucmd = SM[9]
    Dn, G, Dp, J, Wm = MMm[0], MMm[1], MMm[2], MMm[3], MMm[4]
    if not _pinned(work, n, m, npin, mpin) or (npin != 0 and C.shape[1] != npin) \
            or (mpin != 0 and (pa.shape[0] != mpin or na.shape[0] != mpin or C.shape[0] != mpin)):
        return 4  # (the drivers guarantee the sizes; the checks tell the compiler)
    # --- measurement: encoder rounding, then the delay line w[ns:oh] (newest first)
    ns = m if servo else 0
    oh = ns + delay * n
    for i in range(n):
        v = qm[i]
        if qstep > 0.0:
            v = qstep * np.floor(v / qstep + 0.5)
        qc[i] = v
    if delay > 0:
        for i in range(n):
            v = w[oh - n + i]
            for j in range(delay - 1, 0, -1):
                wn[ns + j * n + i] = w[ns + (j - 1) * n + i]
            wn[ns + i] = qc[i]
            qc[i] = v
    # a controller tick: every sample, or when the counter w[oh + m] is back at 0
    tick = period <= 1 or w[oh + m] < 0.5
    exact = True
    for i in range(n):
        if qc[i] != q[i]:
            exact = False
    for r in range(m):
        v = 0.0
        for i in range(n):
            v += C[r, i] * qc[i]
        ymeas[r] = v
    reuse = fb_mode == FB_DINV and same and exact
    # --- gain from the nominal model at the measured state and the feedforward input (see the
    # module notes); when the plant's factor serves, from that
    if fb_mode == FB_DINV and not reuse and tick:
        _angles(qc, c, s)
        _mass_bias(qc, qc, nh, ng, nd, nc, nk, c, s, w2, M, N, False)
        if not cholesky(M, LN):
            return 4
    # --- plant terms at the true state
    _angles(q, c, s)
    _speeds(qd, w2)
    _mass_bias(q, qd, ph, pg, pd, pc, pk, c, s, w2, M, N, True)
    if not cholesky(M, L):
        return 4
    if fb_mode == FB_DINV and tick:
        _decoupling_from_factor(L if reuse else LN, qc, uffk, C, nc, nk, na, ne, Dn, x)
        if not _gain(Dn, gamma_scale, G, Wm, e1, x1, r1):
            return 3
    elif fb_mode == FB_CONST:
        for i in range(m):
            for j in range(m):
                G[i, j] = gamma_const[i, j]
    # --- feedback
    for r in range(m):
        ufb[r] = 0.0
    have_qdd = False
    active = fb_mode != FB_NONE and tick
    if meas_mode == MODE_MEASURED:
        for r in range(m):
            ym[0, r] = z[0, r]
            ym[1, r] = z[1, r]
            ym[2, r] = z[2, r]
        if active:
            for r in range(m):
                E[r] = (ups[0] * (ydk[0, r] - z[0, r]) + ups[1] * (ydk[1, r] - z[1, r])
                        + ups[2] * (ydk[2, r] - z[2, r]))
            for i in range(m):
                v = 0.0
                for j in range(m):
                    v += G[i, j] * E[j]
                ufb[i] = v
        for r in range(m):
            u[r] = uffk[r] + ufb[r]
    else:
        # E = Ups0 e0 + Ups1 e1 + Ups2 y''_d, with y measured (noisy), y' exact
        for r in range(m):
            yv = 0.0
            for i in range(n):
                yv += C[r, i] * qd[i]
            ym[0, r] = ymeas[r]
            ym[1, r] = yv
            E[r] = ups[0] * (ydk[0, r] - ymeas[r]) + ups[1] * (ydk[1, r] - yv) + ups[2] * ydk[2, r]
        converged = not active
        if active:
            converged = implicit_feedback(q, qd, uffk, E, G, ups, N, L, C, pc, pk, pa, pe, fric, Dn,
                                          reuse and pe == 0, ufb, u, f, a0, x, Dp, J, rhs, e1, du, step, ubest, Wm, r1)
            # the converged iterate's acceleration is the one under the applied input
            have_qdd = converged
        if not converged:
            return 5
        for r in range(m):
            u[r] = uffk[r] + ufb[r]
    # --- the command held between ticks, the servo, its range and the input noise
    if not tick:
        for r in range(m):
            u[r] = w[oh + r]
    changed = not tick
    if shaped:
        for r in range(m):
            ucmd[r] = u[r]
            v = u[r]
            if servo:
                # exact first-order step over the sample toward the command, rate and range limited
                prev = w[r]
                v = v + (prev - v) * a_servo
                if v - prev > rate_step:
                    v = prev + rate_step
                elif v - prev < -rate_step:
                    v = prev - rate_step
            v = min(max(v, lo[r]), hi[r])
            if servo:
                wn[r] = v
            if noisy:
                v = min(max(v + vk[r], lo[r]), hi[r])
            if v != u[r]:
                changed = True
            u[r] = v
    if period > 1:
        for r in range(m):
            wn[oh + r] = ucmd[r] if shaped else u[r]
        wn[oh + m] = 0.0 if w[oh + m] + 1.0 > period - 0.5 else w[oh + m] + 1.0
    if changed:
        # the record's feedback part is the applied input minus the feedforward
        for r in range(m):
            ufb[r] = u[r] - uffk[r]
        have_qdd = False
    # --- accelerations under the applied input
    if have_qdd:
        for i in range(n):
            qdd[i] = a0[i]
    else:
        _net_force(q, u, N, pc, pk, pa, pe, f)
        _friction(qd, fric, f)
        cho_solve(L, f, qdd)
    if meas_mode == MODE_MODEL:
        for r in range(m):
            v = 0.0
            for i in range(n):
                v += C[r, i] * qdd[i]
            ym[2, r] = v
    # --- filter update with this sample's measurement: z <- Ad z + Bd y_meas (at the ticks)
    if meas_mode == MODE_MEASURED and tick:
        for r in range(m):
            for i in range(3):
                v = Bd[i] * ymeas[r]
                for j in range(3):
                    v += Ad[i, j] * z[j, r]
                zn[i, r] = v
    else:
        for i in range(3):
            for r in range(m):
                zn[i, r] = z[i, r]
    if not advance:
        return 0
    # the first RK4 stage is qdd: same state, same input, same operations
    if not _rk4(q, qd, qdd, u, dt, ph, pg, pd, pc, pk, pa, pe, qn, qdn, qt, Vs, As, M, L, c, s, w2, fs, f, fric):
        return _STEP_FAILED
    return 0


@nb.njit(**_LEAF)
def _load_state(Q, QD, Z, W, k, q, qd, z, w):
    """Sample k of a recorded trajectory into the state arrays ``q``, ``qd`` (n,), ``z`` (3, m), ``w`` (nw,)."""
    for i in range(q.shape[0]):
        q[i] = Q[k, i]
        qd[i] = QD[k, i]
    for a in range(3):
        for r in range(z.shape[1]):
            z[a, r] = Z[k, a, r]
    for i in range(w.shape[0]):
        w[i] = W[k, i]


@nb.njit(**_LEAF)
def _perturb_state(q, qd, z, w, nz, j, d):
    """Add ``d`` to component j of the state vector ``x = (q, qd, z row by row (nz), w)``.

    ``nz``: 3 m in measured mode, else 0 (the filter is not part of the state).
    """
    n = q.shape[0]
    m = z.shape[1]
    if j < n:
        q[j] += d
    elif j < 2 * n:
        qd[j - n] += d
    elif j < 2 * n + nz:
        jj = j - 2 * n
        z[jj // m, jj % m] += d
    else:
        w[j - 2 * n - nz] += d


@nb.njit(**_LEAF)
def _state_component(qn, qdn, zn, wn, nz, i):
    """Component i of the state vector ``x = (q, qd, z row by row (nz), w)``."""
    n = qn.shape[0]
    m = zn.shape[1]
    if i < n:
        return qn[i]
    if i < 2 * n:
        return qdn[i - n]
    if i < 2 * n + nz:
        ii = i - 2 * n
        return zn[ii // m, ii % m]
    return wn[i - 2 * n - nz]


@nb.njit(**_LEAF)
def _pinned(work, n, m, npin, mpin):
    """False unless the workspace has the pinned sizes; its checks tell the compiler n and m.

    ``npin``, ``mpin``: 0, or the sizes n and m as compile-time constants (:func:`pinned_sizes`).
    After a True return every loop bound taken from these shapes is that constant, which
    lets the compiler unroll the small loops.
    """
    VW, MM, ST, SM, MMm = work
    if npin != 0:
        if n != npin or VW.shape[1] != npin or MM.shape[1] != npin or MM.shape[2] != npin or ST.shape[2] != npin:
            return False
    if mpin != 0:
        if m != mpin or SM.shape[1] != mpin or MMm.shape[1] != mpin or MMm.shape[2] != mpin:
            return False
    return True


#: ``(n, m)`` pairs with size-specialized compiled loops: the paper's 2- and 3-link arms driven
#: at one joint. Any other size runs the general loops. Each specialization is compiled (and
#: cached) on first use.
PINNED_SIZES = ((2, 1), (3, 1))


def pinned_sizes(n, m):
    """``(n, m)`` when that size has a specialized loop, else ``(0, 0)`` (the general loop)."""
    return (int(n), int(m)) if (n, m) in PINNED_SIZES else (0, 0)


# ---------------------------------------------------------------------------------------------
# trials


def c_float(a) -> np.ndarray:
    """``a`` as a writable C-contiguous float64 array, the one array type the drivers are compiled for."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=np.float64, order="C")


def _inputs(plant, nominal, C, state0, uff, yd, noise):
    """The inputs of :func:`run_trial` and :func:`run_batch` in the one form their loops are compiled for."""
    if isinstance(noise, tuple):
        noise = tuple(c_float(a) for a in noise)
    else:
        noise = c_float(noise)
    return (read_only(plant), read_only(nominal), c_float(C), tuple(c_float(a) for a in state0), c_float(uff),
            c_float(yd), noise)


def _full(state0, noise, outs, lead, K, m):
    """Default the laboratory's parts of :func:`run_trial`'s arguments (no memory, no input noise)."""
    if len(state0) == 3:
        state0 = (*state0, np.zeros(lead + (0,)))
    if not isinstance(noise, tuple):
        noise = (noise, np.zeros(lead + (K, m)))
    if len(outs) == 7:
        outs = (*outs, np.empty(outs[0].shape), np.empty(lead + (K, state0[3].shape[-1])))
    if len(outs) == 9:
        outs = (*outs, np.empty(outs[5].shape))
    return state0, noise, outs


def run_trial(plant, nominal, C, law, state0, dt, uff, yd, noise, bounds, outs):
    """Simulate one closed-loop trial; fills the output arrays and returns ``(status, last)``.

    ``plant``, ``nominal``: packed models (:func:`compliant_ilc.model.kernels.pack`); ``C``
    (m, n) output matrix; ``law`` the controller (:func:`controller_law`); ``state0 = (q0 (n,),
    qd0 (n,), z0 (3, m), w0 (nw,))`` (``w0``: the laboratory's memory, :func:`._lab.lab_initial`;
    may be left out without one); ``dt`` [s]; ``uff`` (K, m) feedforward; ``yd`` (K, 3, m) the
    reference as the controller compares it (filtered in measured mode); ``noise = (W (K, n),
    V (K, m))`` [rad] added to the joint angles the encoder reads and to the applied input (an
    array: ``W`` alone); ``bounds = (qmax, qdmax)`` (status 2 beyond them); ``outs = (Q, QD,
    QDD (K, n), Y, YM (K, 3, m), U, UFB (K, m), QM (K, n), WR (K, nw), UA (K, m))`` receive the
    records (true output and derivatives ``Y``, what the controller used ``YM``, the controller's
    command and its feedback part, the angles the controller measured, the laboratory's memory
    before each sample, the input that acted: the servo's output; the last three, or the last
    one, may be left out). Without a laboratory's servo, range or input noise ``UA`` equals
    ``U``. Returns the status code (:data:`STATUS_MESSAGES`) and the last valid sample.

    The workspace is allocated once per trial; the time loop (:func:`_trial_loop`) allocates
    nothing and calls :func:`closed_loop_sample` once per sample. The sizes in
    :data:`PINNED_SIZES` (the paper's arms) run a copy of the loop compiled with n and m known.
    """
    entry = _TRIAL_ENTRIES[pinned_sizes(state0[0].shape[0], uff.shape[1])]
    plant, nominal, C, state0, uff, yd, noise = _inputs(plant, nominal, C, state0, uff, yd, noise)
    state0, noise, outs = _full(state0, noise, outs, (), uff.shape[0], uff.shape[1])
    return entry(plant, nominal, C, law, state0, dt, uff, yd, noise, bounds, outs)


# One compiled entry point per pinned size, called from Python. Each passes its sizes as
# constants, so that only the sizes actually used get compiled; a single entry taking the sizes
# as arguments would make numba retype every call from Python to find the constants.
@nb.njit(**_JIT)
def _trial_any(plant, nominal, C, law, state0, dt, uff, yd, noise, bounds, outs):
    return _run_trial(plant, nominal, C, law, state0, dt, uff, yd, noise, bounds, outs, 0, 0)


@nb.njit(**_JIT)
def _trial_21(plant, nominal, C, law, state0, dt, uff, yd, noise, bounds, outs):
    return _run_trial(plant, nominal, C, law, state0, dt, uff, yd, noise, bounds, outs, 2, 1)


@nb.njit(**_JIT)
def _trial_31(plant, nominal, C, law, state0, dt, uff, yd, noise, bounds, outs):
    return _run_trial(plant, nominal, C, law, state0, dt, uff, yd, noise, bounds, outs, 3, 1)


_TRIAL_ENTRIES = {(0, 0): _trial_any, (2, 1): _trial_21, (3, 1): _trial_31}


@nb.njit(**_JIT)
def _run_trial(plant, nominal, C, law, state0, dt, uff, yd, noise, bounds, outs, npin, mpin):
    """:func:`run_trial` compiled for one pinned size: allocate the workspace, run :func:`_trial_loop`."""
    nb.literally(npin)  # first, so that the attempt without constants stops before any work
    nb.literally(mpin)
    q0, qd0, z0, w0 = state0
    n = q0.shape[0]
    m = uff.shape[1]
    V = np.empty((6, n))
    for i in range(n):
        V[0, i] = q0[i]
        V[1, i] = qd0[i]
    ZZ = np.empty((2, 3, m))
    for a in range(3):
        for r in range(m):
            ZZ[0, a, r] = z0[a, r]
    SO = np.empty((2, m))
    WW = np.empty((2, w0.shape[0]))
    for i in range(w0.shape[0]):
        WW[0, i] = w0[i]
    same = _same_model(plant, nominal)
    return _trial_loop((plant, nominal, C, same), law, dt, uff, yd, noise, bounds, outs, (V, ZZ, SO, WW),
                       _sample_work(n, m), npin, mpin)


@nb.njit(**_LOOP)
def _trial_loop(arms, law, dt, uff, yd, noise, bounds, outs, own, work, npin, mpin):
    """The time loop of :func:`run_trial` on a preallocated workspace; returns ``(status, last)``.

    ``own = (V (6, n), ZZ (2, 3, m), SO (2, m), WW (2, nw))``: rows 0 and 1 of ``V``, ``ZZ[0]``
    and ``WW[0]`` hold the initial state; ``work`` is the sample's scratch. ``npin``, ``mpin`` as
    in :func:`_pinned`.
    """
    qmax, qdmax = bounds
    Q, QD, QDD, Y, YM, U, UFB, QM, WR, UA = outs
    V, ZZ, SO, WW = own
    noise, vnoise = noise
    C = arms[2]
    K = uff.shape[0]
    n = V.shape[1]
    m = uff.shape[1]
    if not _pinned(work, n, m, npin, mpin) or (npin != 0 and (C.shape[1] != npin or noise.shape[1] != npin)) \
            or (mpin != 0 and (C.shape[0] != mpin or SO.shape[1] != mpin or ZZ.shape[2] != mpin)):
        return -1, -1  # (the dispatch in run_trial guarantees the sizes; the checks tell the compiler)
    q, qd, qn, qdn, qm, qdd = V[0], V[1], V[2], V[3], V[4], V[5]
    z, zn = ZZ[0], ZZ[1]
    w, wn = WW[0], WW[1]
    u, ufb = SO[0], SO[1]
    ucmd = work[3][9]  # the command before the servo (closed_loop_sample writes it when shaped)
    shaped = law[2][5]
    ym = YM[0]
    status = 0
    last = -1
    nw = w.shape[0]
    for k in range(K):
        for i in range(n):
            qm[i] = q[i] + noise[k, i]
        for i in range(nw):
            WR[k, i] = w[i]
        ym = YM[k]
        st = closed_loop_sample(arms, law, dt, (q, qd, z, w), (qm, uff[k], yd[k], vnoise[k]), (qn, qdn, zn, wn),
                                (u, ufb, qdd, ym, QM[k]), work, k < K - 1, npin, mpin)
        if st > 0:
            status = st
            break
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
            UA[k, r] = u[r]
            if shaped:
                U[k, r] = ucmd[r]
                UFB[k, r] = ucmd[r] - uff[k, r]
            else:
                U[k, r] = u[r]
                UFB[k, r] = ufb[r]
        last = k
        for a in range(3):
            for r in range(m):
                z[a, r] = zn[a, r]
        for i in range(nw):
            w[i] = wn[i]
        if st == _STEP_FAILED:
            status = 4
            break
        if k == K - 1:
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


def run_batch(plants, nominals, C, law, state0, dt, uff, yd, noise, bounds, outs, status, last):
    """Run B independent trials in parallel; every per-plant array has a leading axis B.

    ``plants``, ``nominals``: stacked packed models (:func:`compliant_ilc.model.kernels.pack_batch`);
    ``state0``, ``uff``, ``noise`` and ``outs`` as in :func:`run_trial` with a leading axis B;
    ``C``, ``law``, ``yd`` and ``bounds`` are shared. The trials run in chunks on the threads of
    :func:`in_parallel`; ``status`` and ``last`` (B,) receive what :func:`run_trial` returns
    for each.
    """
    entry = _BATCH_ENTRIES[pinned_sizes(state0[0].shape[1], uff.shape[2])]
    plants, nominals, C, state0, uff, yd, noise = _inputs(plants, nominals, C, state0, uff, yd, noise)
    B = uff.shape[0]
    state0, noise, outs = _full(state0, noise, outs, (B,), uff.shape[1], uff.shape[2])
    chunks = max(1, min(B, 2 * nb.get_num_threads()))
    in_parallel(entry, [(plants, nominals, C, law, state0, dt, uff, yd, noise, bounds, outs, status, last,
                         (c * B) // chunks, ((c + 1) * B) // chunks) for c in range(chunks)])


@nb.njit(**_JIT)
def _batch_any(plants, nominals, C, law, state0, dt, uff, yd, noise, bounds, outs, status, last, b0, b1):
    _run_batch(plants, nominals, C, law, state0, dt, uff, yd, noise, bounds, outs, status, last, b0, b1, 0, 0)


@nb.njit(**_JIT)
def _batch_21(plants, nominals, C, law, state0, dt, uff, yd, noise, bounds, outs, status, last, b0, b1):
    _run_batch(plants, nominals, C, law, state0, dt, uff, yd, noise, bounds, outs, status, last, b0, b1, 2, 1)


@nb.njit(**_JIT)
def _batch_31(plants, nominals, C, law, state0, dt, uff, yd, noise, bounds, outs, status, last, b0, b1):
    _run_batch(plants, nominals, C, law, state0, dt, uff, yd, noise, bounds, outs, status, last, b0, b1, 3, 1)


_BATCH_ENTRIES = {(0, 0): _batch_any, (2, 1): _batch_21, (3, 1): _batch_31}


@nb.njit(**_JIT)
def _run_batch(plants, nominals, C, law, state0, dt, uff, yd, noise, bounds, outs, status, last, b0, b1, npin, mpin):
    """Trials ``b0 <= b < b1`` of :func:`run_batch`."""
    nb.literally(npin)
    nb.literally(mpin)
    ph, pg, pd, pc, pk, pa, pe = plants
    nh, ng, nd, nc, nk, na, ne = nominals
    q0, qd0, z0, w0 = state0
    W, V = noise
    Q, QD, QDD, Y, YM, U, UFB, QM, WR, UA = outs
    for b in range(b0, b1):
        s, l = _run_trial((ph[b], pg[b], pd[b], pc[b], pk[b], pa[b], pe[b]),
                          (nh[b], ng[b], nd[b], nc[b], nk[b], na[b], ne[b]),
                          C, law, (q0[b], qd0[b], z0[b], w0[b]), dt, uff[b], yd, (W[b], V[b]), bounds,
                          (Q[b], QD[b], QDD[b], Y[b], YM[b], U[b], UFB[b], QM[b], WR[b], UA[b]), npin, mpin)
        status[b] = s
        last[b] = l


# ---------------------------------------------------------------------------------------------
# sensitivities and the feedback law along recorded states


@nb.njit(**_JIT)
def _linearize_any(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, F, G, k0, k1):
    return _linearize_run(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, F, G, k0, k1, 0, 0)


@nb.njit(**_JIT)
def _linearize_21(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, F, G, k0, k1):
    return _linearize_run(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, F, G, k0, k1, 2, 1)


@nb.njit(**_JIT)
def _linearize_31(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, F, G, k0, k1):
    return _linearize_run(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, F, G, k0, k1, 3, 1)


# the entries of the sensitivity drivers, called by SampledLoop: samples k0 <= k < k1 of the
# linearization (returning the first that failed, or -1), and the feedback along recorded states
LINEARIZE_ENTRIES = {(0, 0): _linearize_any, (2, 1): _linearize_21, (3, 1): _linearize_31}


@nb.njit(**_JIT)
def _linearize_run(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, F, G, k0, k1, npin, mpin):
    nb.literally(npin)
    nb.literally(mpin)
    m = UFF.shape[1]
    return _along_run(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, F, G, np.empty((0, m)), np.empty((0, m)),
                      np.empty((0, m, Q.shape[1])), np.empty(0, dtype=np.int64), k0, k1, k1 >= 0, npin, mpin)  # lin


@nb.njit(**_JIT)
def _along_run(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, F, G, U, UFB, DUDQ, status, k0, k1, lin, npin,
               mpin):
    """The workspace of :func:`_along_loop`, for :func:`_linearize_run` and :func:`_feedback_run`."""
    n = Q.shape[1]
    m = UFF.shape[1]
    return _along_loop((plant, nominal, C, _same_model(plant, nominal)), law, dt, Q, QD, Z, W, UFF, YD, h, F, G, U, UFB,
                       DUDQ, status, k0, k1, lin, (np.empty((7, n)), np.empty((2, 3, m)), np.empty((5, m)),
                                                  np.empty((3, m)), np.empty((2, W.shape[1]))), _sample_work(n, m),
                       npin, mpin)


@nb.njit(**_LOOP)
def _along_loop(arms, law, dt, Q, QD, Z, W, UFF, YD, h, F, G, U, UFB, DUDQ, status, k0, k1, lin, own, work, npin,
                mpin):
    """Samples ``k0 <= k < k1`` of the linearization (``lin``; returns the first that failed, or -1)
    or of the feedback law along recorded states: one loop, so the sample is compiled once per size.

    Linearization: the state vector is ``(q, qd, z (measured mode), w without the tick counter)``;
    the measured positions are the state's, the noises zero."""
    V, ZZ, SM, ym, WW = own
    C = arms[2]
    n = V.shape[1]
    m = SM.shape[1]
    if not _pinned(work, n, m, npin, mpin) or (mpin != 0 and (ZZ.shape[2] != mpin or ym.shape[1] != mpin)):
        return k0
    q, qd, qn, qdn, qm, qdd, qc = V[0], V[1], V[2], V[3], V[4], V[5], V[6]
    z, zn = ZZ[0], ZZ[1]
    w, wn = WW[0], WW[1]
    uff, u, ufb, up, vk = SM[0], SM[1], SM[2], SM[3], SM[4]
    for r in range(m):
        vk[r] = 0.0
    nx = F.shape[1]
    nz = nx - 2 * n - (w.shape[0] - (1 if law[2][0] > 1 else 0))
    evaluations = 2 * (nx + m) if lin else (1 + 2 * n if DUDQ.shape[0] > 0 else 1)
    for k in range(k0, k1):
        if not lin:
            status[k] = 0
        for jj in range(evaluations):
            _load_state(Q, QD, Z, W, k, q, qd, z, w)
            for r in range(m):
                uff[r] = UFF[k, r]
            if lin:
                j = jj // 2
                sgn = jj % 2
                d = h if sgn == 0 else -h
                if j < nx:
                    _perturb_state(q, qd, z, w, nz, j, d)
                else:
                    uff[j - nx] += d
            else:
                j = jj
                sgn = 0
                i = (j - 1) // 2
                if j > 0:
                    d = h if j % 2 == 1 else -h
                    q[i] += d
                    for r in range(m):
                        z[0, r] += d * C[r, i]
            for i2 in range(n):
                qm[i2] = q[i2]
            st = closed_loop_sample(arms, law, dt, (q, qd, z, w), (qm, uff, YD[k], vk), (qn, qdn, zn, wn),
                                    (u, ufb, qdd, ym, qc), work, lin, npin, mpin)
            if st != 0:
                if lin:
                    return k
                status[k] = st
                break
            if lin:
                hw = 0.5 / d
                for i in range(nx):
                    v = _state_component(qn, qdn, zn, wn, nz, i) * hw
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
            elif j == 0:
                for r in range(m):
                    U[k, r] = u[r]
                    UFB[k, r] = ufb[r]
            elif j % 2 == 1:
                for r in range(m):
                    up[r] = ufb[r]
            else:
                for r in range(m):
                    DUDQ[k, r, i] = (up[r] - ufb[r]) / (2 * h)
    return -1


@nb.njit(**_JIT)
def _feedback_any(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, U, UFB, DUDQ, status):
    _feedback_run(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, U, UFB, DUDQ, status, 0, 0)


@nb.njit(**_JIT)
def _feedback_21(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, U, UFB, DUDQ, status):
    _feedback_run(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, U, UFB, DUDQ, status, 2, 1)


@nb.njit(**_JIT)
def _feedback_31(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, U, UFB, DUDQ, status):
    _feedback_run(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, U, UFB, DUDQ, status, 3, 1)


FEEDBACK_ENTRIES = {(0, 0): _feedback_any, (2, 1): _feedback_21, (3, 1): _feedback_31}


@nb.njit(**_JIT)
def _feedback_run(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, U, UFB, DUDQ, status, npin, mpin):
    nb.literally(npin)
    nb.literally(mpin)
    # k0 = 0 and lin = False as values, not constants: the types of _linearize_run's call, one compilation
    _along_run(plant, nominal, C, law, dt, Q, QD, Z, W, UFF, YD, h, np.empty((0, 0, 0)), np.empty((0, 0, 0)), U, UFB,
               DUDQ, status, Q.shape[0] - Q.shape[0], Q.shape[0], Q.shape[0] < 0, npin, mpin)
