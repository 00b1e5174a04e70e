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
records, state bounds), :func:`_along_loop` (central or forward differences of one sample,
behind :meth:`.sensitivity.SampledLoop.linearize`, or the law at recorded states and its
q-derivative, Proposition 1). The open-loop trials of the arm alone that the identification
shoots (:func:`._open_loop.run_open_loop`, no controller) repeat only the sample's plant part,
the same operations, which a test holds to :func:`run_batch` without feedback, bit for bit.
The arguments travel in the named groups of :mod:`._groups`:

* :class:`._groups.LoopParams`, what stays fixed over a trial: the packed plant and nominal
  models, the controller's law (:class:`._groups.LawParams`), the laboratory
  (:class:`._lab.LabParams`) and the sample time; passed through the drivers unopened;
* :class:`._groups.LoopState`, the plant's, the filter's and the laboratory's state before a
  sample and after it; :class:`._groups.SampleInputs`, what the sample is given (the encoder's
  positions, feedforward, reference, input noise); :class:`._groups.SampleOutputs`, what it
  returns; :class:`._groups.SampleWork`, its scratch;
* :class:`._groups.TrialInputs` and :class:`._groups.TrialRecords`, a trial's inputs and
  records; :class:`._groups.Trajectory`, :class:`._groups.Jacobians` and
  :class:`._groups.LawRecords`, the recorded states of the sensitivity drivers and what they
  return.

The laboratory effects (:mod:`compliant_ilc.system.lab`: servo lag, rate and range, delay,
encoder rounding, controller period, input noise, friction) are read by
:func:`closed_loop_sample` only. The effects with memory (servo, delay line, held command)
live in ``w``, which the map between the state and the sensitivities' state vector
(:func:`._groups.load_state`, :func:`._groups.perturb_state`, :func:`._groups.state_component`)
includes; friction acts in every RK4 stage (:func:`compliant_ilc.model.kernels.apply_friction`).
With no effect on, a sample does the same floating-point operations as without a laboratory.

Status codes returned by :func:`run_trial`: 0 ok, 1 non-finite state, 2 state bound
exceeded, 3 singular decoupling matrix, 4 mass matrix not positive definite,
5 algebraic loop did not converge.

The loop compiles the dynamics of :mod:`compliant_ilc.model.kernels` and the pieces of
:mod:`._implicit`, :mod:`._dense` and :mod:`._groups` into itself. numba's on-disk cache
checks only the file that defines a cached function (a hash of its contents), so an edit of one
of those alone would leave the cached loops with the old pieces, beside the new pieces compiled
again: an edit of the mass solve in :mod:`compliant_ilc.model.kernels` made every 3-DoF
closed-loop trial stop at t = 0 that way, while the same code ran on an empty cache. So the
package deletes its cached kernels when any of its compiled sources changed
(:func:`compliant_ilc._jit.drop_stale_kernels`, at import), and every compiled caller of
:func:`closed_loop_sample` lives in this file, beside it.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .._jit import kernel_options
from ..model.kernels import (
    DynamicsScratch,
    PackedArm,
    apply_friction,
    decoupling_from_factor,
    link_angles,
    link_speeds,
    mass_bias,
    mass_factor,
    mass_solve,
    net_force,
    read_only,
    rk4_step_ws,
    size_pins,
)
from ._dense import dinv_gain
from ._groups import (
    FB_CONST,
    FB_DINV,
    FB_NONE,
    MODE_MEASURED,
    MODE_MODEL,
    Jacobians,
    LabParams,
    LawParams,
    LawRecords,
    LoopParams,
    LoopState,
    SampleInputs,
    SampleOutputs,
    SampleWork,
    Trajectory,
    TrialInputs,
    TrialRecords,
    load_state,
    perturb_state,
    same_model,
    sample_work,
    shift_states_leaf,
    state_component,
)
from ._implicit import ImplicitScratch, implicit_feedback
from ._parallel import in_parallel

# the sample and its pieces inlined by LLVM (compliant_ilc.model.kernels); the loops of the
# drivers: allocation-free too, but functions of their own, not inlined into
# the reference-counted functions that allocate their workspace (where every use of a
# workspace view would be counted)
_JIT, _INLINE, _LEAF, _LOOP = kernel_options()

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
# the closed-loop sample


@nb.njit(**_INLINE)  # called from Python too (the MuJoCo engine's loop)
def closed_loop_sample(loop, state, inputs, nxt, outs, work, advance, pins):
    """One sample of the closed loop: effects, gain, feedback (eq. 7), accelerations, filter, RK4 step.

    Parameters
    ----------
    loop : LoopParams
        Models, law, laboratory and sample time (:func:`loop_params`).
    state : LoopState
        The state at t_k.
    inputs : SampleInputs
        The encoder's angles, feedforward, reference and input noise of the sample.
    nxt : LoopState
        Receives the state at t_{k+1} (``q``, ``qd`` only with ``advance``).
    outs : SampleOutputs
        Receive the applied input, its feedback part, the accelerations under it, what the
        controller used for y, y', y'', and the joint angles it measured.
    work : SampleWork
        Scratch (:func:`sample_work`). When the laboratory shapes the input (servo, range or
        input noise), ``work.command`` (m,) receives the controller's command of the sample
        (u_ff plus the commanded feedback, after the zero-order hold, before servo, range and
        noise), which the trial drivers record as the command.
    advance : bool
        Take the RK4 step (the input held over the sample).
    pins : tuple of two tuples
        The sizes of :func:`compliant_ilc.model.kernels.size_pins`: ``((), ())``, or n and m
        zeros; their lengths are constants of the compiled sample (0: any size).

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
    plant, nominal, same, law, lab, dt = loop.plant, loop.nominal, loop.same, loop.law, loop.lab, loop.dt
    C, fb_mode, gamma_const, gamma_scale, ups = law.C, law.feedback, law.gamma, law.scale, law.gains
    meas_mode, Ad, Bd = law.mode, law.Ad, law.Bd
    period, a_servo, lo, hi, rate_step = lab.period, lab.servo_decay, lab.lo, lab.hi, lab.rate_step
    shaped, servo, delay, noisy = lab.shaped, lab.servo, lab.delay, lab.noisy
    qstep, fric = lab.encoder_step, lab.friction
    q, qd, z, w = state.q, state.qd, state.z, state.w
    qm, uffk, ydk, vk = inputs.qm, inputs.uff, inputs.yd, inputs.v
    qn, qdn, zn, wn = nxt.q, nxt.qd, nxt.z, nxt.w
    u, ufb, qdd, ym, qc = outs.u, outs.ufb, outs.qdd, outs.ym, outs.qc
    VW, MM, ST, SM, MMm = work.n_vectors, work.n_matrices, work.stages, work.m_vectors, work.m_matrices
    ucmd = work.command
    n = q.shape[0]
    m = uffk.shape[0]
    c, s, w2, N, f, qt, x, fs, a0 = VW[0], VW[1], VW[2], VW[3], VW[4], VW[5], VW[6], VW[7], VW[8]
    Vs, As = ST[0], ST[1]  # RK4 stage velocities and accelerations (3, n)
    M, L, LN = MM[0], MM[1], MM[2]  # L: the factor of M(q) (mass_factor); LN: of the nominal M at the measured q
    E, rhs, du, e1, r1, x1, step, ubest, ymeas = SM[0], SM[1], SM[2], SM[3], SM[4], SM[5], SM[6], SM[7], SM[8]
    Dn, G, Dp, J, Wm = MMm[0], MMm[1], MMm[2], MMm[3], MMm[4]
    npin = len(pins[0])
    mpin = len(pins[1])
    if (
        not _pinned(work, n, m, npin, mpin)
        or (npin != 0 and C.shape[1] != npin)
        or (mpin != 0 and (plant.act.shape[0] != mpin or nominal.act.shape[0] != mpin or C.shape[0] != mpin))
    ):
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
        link_angles(qc, c, s)
        mass_bias(qc, qc, nominal, c, s, w2, M, N, False)
        if not mass_factor(M, LN):
            return 4
    # --- plant terms at the true state
    link_angles(q, c, s)
    link_speeds(qd, w2)
    mass_bias(q, qd, plant, c, s, w2, M, N, True)
    if not mass_factor(M, L):
        return 4
    if fb_mode == FB_DINV and tick:
        decoupling_from_factor(L if reuse else LN, qc, uffk, C, nominal, Dn, x)
        if not dinv_gain(Dn, gamma_scale, G, Wm, e1, x1, r1):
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
                E[r] = ups[0] * (ydk[0, r] - z[0, r]) + ups[1] * (ydk[1, r] - z[1, r]) + ups[2] * (ydk[2, r] - z[2, r])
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
            ws = ImplicitScratch(f, x, Dp, J, Wm, rhs, e1, du, step, ubest, r1)
            same_d = reuse and plant.eq == 0  # Dn is the plant's C M^{-1} S: the Jacobian's D too
            converged = implicit_feedback(q, qd, uffk, E, G, law, plant, fric, N, L, Dn, same_d, ufb, u, a0, ws)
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
        net_force(q, u, N, plant, f)
        apply_friction(qd, fric, f)
        mass_solve(L, f, qdd)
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
    if not rk4_step_ws(q, qd, qdd, u, dt, plant, fric, qn, qdn, DynamicsScratch(M, L, c, s, w2, fs, f, qt, Vs, As)):
        return _STEP_FAILED
    return 0


@nb.njit(**_LEAF)
def _pinned(work, n, m, npin, mpin):
    """False unless the workspace has the pinned sizes; its checks tell the compiler n and m.

    ``npin``, ``mpin``: 0, or the sizes n and m as constants of the driver's compiled code
    (:func:`compliant_ilc.model.kernels.size_pins`).
    After a True return every loop bound taken from these shapes is that constant, which
    lets the compiler unroll the small loops.
    """
    VW, MM, ST, SM, MMm = work.n_vectors, work.n_matrices, work.stages, work.m_vectors, work.m_matrices
    if npin != 0:
        if n != npin or VW.shape[1] != npin or MM.shape[1] != npin or MM.shape[2] != npin or ST.shape[2] != npin:
            return False
    if mpin != 0:
        if (
            m != mpin
            or SM.shape[1] != mpin
            or MMm.shape[1] != mpin
            or MMm.shape[2] != mpin
            or work.command.shape[0] != mpin
        ):
            return False
    return True


# ---------------------------------------------------------------------------------------------
# trials


def run_trial(loop: LoopParams, inputs: TrialInputs, outs: TrialRecords):
    """Simulate one closed-loop trial; fills the records ``outs`` and returns ``(status, last)``.

    ``loop``: models, law, laboratory and sample time (:func:`loop_params`); ``inputs``: the
    initial state, feedforward, reference, noises and state bounds (:func:`trial_inputs`; status
    2 beyond the bounds); ``outs``: the records, K rows each (the controller's command and its
    feedback part, the true output and what the controller used, the angles it measured, the
    laboratory's memory before each sample, the input that acted: the servo's output; without
    a laboratory's servo, range or input noise ``u_applied`` equals ``u``). Returns the status
    code (:data:`STATUS_MESSAGES`) and the last valid sample.

    The workspace is allocated here; the time loop (:func:`_trial_loop`) allocates nothing and
    calls :func:`closed_loop_sample` once per sample. The sizes in :data:`PINNED_SIZES` (the
    paper's arms) run a copy of the loop compiled with n and m known
    (:func:`compliant_ilc.model.kernels.size_pins`).
    """
    n, m, nw = inputs.q0.shape[0], inputs.uff.shape[1], inputs.w0.shape[0]
    status, last = _trial_loop(loop, inputs, outs, _trial_own(n, m, nw), sample_work(n, m), size_pins(n, m))
    return int(status), int(last)


def _trial_own(n: int, m: int, nw: int, count: int | None = None):
    """The state arrays of :func:`_trial_loop` (it loads the initial state into them); with
    ``count``, those of ``count`` trials, each block with a leading axis of that length."""
    lead = () if count is None else (int(count),)
    return np.empty(lead + (6, n)), np.empty(lead + (2, 3, m)), np.empty(lead + (2, m)), np.empty(lead + (2, nw))


@nb.njit(**_LOOP)
def _trial_loop(loop, inputs, outs, own, work, pins):
    """The time loop of :func:`run_trial` on a preallocated workspace; returns ``(status, last)``.

    ``own = (V (6, n), ZZ (2, 3, m), SO (2, m), WW (2, nw))``: the state arrays, into whose rows
    0 (and 1 of ``V``) the initial state of ``inputs`` is loaded first; ``work`` is the sample's
    scratch; ``pins``: the sizes of :func:`compliant_ilc.model.kernels.size_pins`.
    """
    npin = len(pins[0])
    mpin = len(pins[1])
    qmax, qdmax = inputs.qmax, inputs.qdmax
    uff, yd, noise, vnoise = inputs.uff, inputs.yd, inputs.encoder_noise, inputs.input_noise
    Q, QD, QDD, Y, YM = outs.q, outs.qd, outs.qdd, outs.y, outs.y_measured
    U, UFB, QM, WR, UA = outs.u, outs.u_fb, outs.q_measured, outs.lab_state, outs.u_applied
    V, ZZ, SO, WW = own
    C = loop.law.C
    K = uff.shape[0]
    n = V.shape[1]
    m = uff.shape[1]
    if (
        not _pinned(work, n, m, npin, mpin)
        or (npin != 0 and (C.shape[1] != npin or noise.shape[1] != npin))
        or (mpin != 0 and (C.shape[0] != mpin or SO.shape[1] != mpin or ZZ.shape[2] != mpin))
    ):
        return -1, -1  # (the dispatch in run_trial guarantees the sizes; the checks tell the compiler)
    q, qd, qn, qdn, qm, qdd = V[0], V[1], V[2], V[3], V[4], V[5]
    z, zn = ZZ[0], ZZ[1]
    w, wn = WW[0], WW[1]
    u, ufb = SO[0], SO[1]
    q0, qd0, z0, w0 = inputs.q0, inputs.qd0, inputs.z0, inputs.w0
    for i in range(n):
        q[i] = q0[i]
        qd[i] = qd0[i]
    for a in range(3):
        for r in range(m):
            z[a, r] = z0[a, r]
    for i in range(w.shape[0]):
        w[i] = w0[i]
    ucmd = work.command  # the command before the servo (closed_loop_sample writes it when shaped)
    shaped = loop.lab.shaped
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
        st = closed_loop_sample(
            loop,
            LoopState(q, qd, z, w),
            SampleInputs(qm, uff[k], yd[k], vnoise[k]),
            LoopState(qn, qdn, zn, wn),
            SampleOutputs(u, ufb, qdd, ym, QM[k]),
            work,
            k < K - 1,
            pins,
        )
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


def run_batch(
    plants: PackedArm,
    nominals: PackedArm,
    law: LawParams,
    lab: LabParams,
    dt: float,
    inputs: TrialInputs,
    outs: TrialRecords,
    status: np.ndarray,
    last: np.ndarray,
):
    """Run B independent trials in parallel; every per-plant array has a leading axis B.

    ``plants``, ``nominals``: stacked packed models (:func:`compliant_ilc.model.kernels.pack_batch`);
    ``law``, ``lab`` and ``dt`` as in :func:`loop_params`, shared; ``inputs`` and ``outs`` as in
    :func:`run_trial` with a leading axis B (but ``inputs.yd``, shared). The trials run in chunks
    on the threads of :func:`in_parallel`, each chunk one call of :func:`_batch_loop`, which runs
    the trial loop of :func:`run_trial` for each of its trials (one call from Python per chunk:
    a call from Python per trial costs more than a short trial); ``status`` and ``last`` (B,)
    receive what :func:`run_trial` returns for each.
    """
    plants, nominals, dt = read_only(plants), read_only(nominals), float(dt)
    B, n, m, nw = inputs.uff.shape[0], inputs.q0.shape[1], inputs.uff.shape[2], inputs.w0.shape[1]
    pins = size_pins(n, m)
    chunks = max(1, min(B, 2 * nb.get_num_threads()))
    tasks = []
    for c in range(chunks):
        b0, b1 = (c * B) // chunks, ((c + 1) * B) // chunks
        space = (_trial_own(n, m, nw, b1 - b0), sample_work(n, m, b1 - b0))
        tasks.append((plants, nominals, law, lab, dt, inputs, outs, status, last, b0, b1, space, pins))
    in_parallel(_batch_loop, tasks)


@nb.njit(**_JIT)
def _member(arms, b):
    """Arm ``b`` of stacked packed models (:func:`compliant_ilc.model.kernels.pack_batch`).

    Reference-counted (its caller owns the views it returns), not inlined by LLVM.
    """
    return PackedArm(arms.h[b], arms.gmu[b], arms.damp[b], arms.coeff[b], arms.kappa[b], arms.act[b], arms.eq[b])


@nb.njit(**dict(_JIT, no_cfunc_wrapper=True))
def _batch_loop(plants, nominals, law, lab, dt, inputs, outs, status, last, b0, b1, space, pins):
    """Trials ``b0 <= b < b1`` of :func:`run_batch`, each on its slices of ``space`` (the stacked
    state arrays and scratch of :func:`_trial_own` and :func:`._groups.sample_work`)."""
    I, R = inputs, outs
    (OV, OZ, OS, OW), SW = space
    for b in range(b0, b1):
        j = b - b0
        plant, nominal = _member(plants, b), _member(nominals, b)
        s, l = _trial_loop(
            LoopParams(plant, nominal, same_model(plant, nominal), law, lab, dt),
            TrialInputs(
                I.q0[b],
                I.qd0[b],
                I.z0[b],
                I.w0[b],
                I.uff[b],
                I.yd,
                I.encoder_noise[b],
                I.input_noise[b],
                I.qmax,
                I.qdmax,
            ),
            TrialRecords(
                R.q[b],
                R.qd[b],
                R.qdd[b],
                R.y[b],
                R.y_measured[b],
                R.u[b],
                R.u_fb[b],
                R.q_measured[b],
                R.lab_state[b],
                R.u_applied[b],
            ),
            (OV[j], OZ[j], OS[j], OW[j]),
            SampleWork(
                SW.n_vectors[j], SW.n_matrices[j], SW.stages[j], SW.m_vectors[j], SW.m_matrices[j], SW.command[j]
            ),
            pins,
        )
        status[b] = s
        last[b] = l


# ---------------------------------------------------------------------------------------------
# sensitivities and the feedback law along recorded states


def linearize_samples(
    loop: LoopParams,
    path: Trajectory,
    h: float,
    jac: Jacobians,
    k0: int,
    k1: int,
    every: bool = False,
    forward: bool = False,
) -> int:
    """Samples ``k0 <= k < k1`` of the linearization into ``jac``; the first that failed, or -1.

    Called by :meth:`.sensitivity.SampledLoop.linearize`, on threads (the loop releases the GIL).
    ``every``: run the sample for every column, also those written without it (the delay line's
    shift, the columns the sample does not read): the same numbers, bit for bit, at more cost.
    ``forward``: forward differences ``(x_{k+1}(x_k + h e_j) - x_{k+1}(x_k)) / h``, one sample
    per column and one unperturbed, instead of central differences (two per column).
    """
    m = path.uff.shape[1]
    n = path.q.shape[1]
    none = LawRecords(np.empty((0, m)), np.empty((0, m)), np.empty((0, m, n)), np.empty(0, dtype=np.int64))
    return int(_along(loop, path, h, jac, none, k0, k1, True, bool(every), bool(forward)))


def feedback_samples(loop: LoopParams, path: Trajectory, h: float, law_out: LawRecords) -> None:
    """The feedback law along the recorded states ``path`` into ``law_out``.

    Called by :meth:`.sensitivity.SampledLoop.feedback_along`.
    """
    none = Jacobians(np.empty((0, 0, 0)), np.empty((0, 0, 0)), np.empty((0, 0)))
    _along(loop, path, h, none, law_out, 0, path.q.shape[0], False, False, False)


def _along(loop, path, h, jac, law_out, k0, k1, lin, every, forward):
    """:func:`_along_loop` with its workspace: one compiled loop (per pinned size) for both uses."""
    n, m, nw = path.q.shape[1], path.uff.shape[1], path.w.shape[1]
    # the unperturbed next state of a forward difference: (q, qd, z, w) at most
    base = np.empty(2 * n + 3 * m + nw if lin and forward else 0)
    own = (np.empty((7, n)), np.empty((2, 3, m)), np.empty((5, m)), np.empty((3, m)), np.empty((2, nw)), base)
    work, pins = sample_work(n, m), size_pins(n, m)
    return _along_loop(loop, path, h, jac, law_out, int(k0), int(k1), bool(lin), bool(every), own, work, pins)


@nb.njit(**_LOOP)
def _along_loop(loop, path, h, jac, law_out, k0, k1, lin, every, own, work, pins):
    """Samples ``k0 <= k < k1`` of the linearization (``lin``; returns the first that failed, or -1)
    or of the feedback law along recorded states: one loop, so the sample is compiled once per size.

    ``path``: the recorded states (:class:`Trajectory`); ``h``: the difference step; ``jac``
    (:class:`Jacobians`) receives the linearization (without the delay line's shift when
    ``jac.V`` has rows), ``law_out`` (:class:`LawRecords`) the law.
    Linearization: the state vector is ``(q, qd, z (measured mode), w without the tick counter)``;
    the measured positions are the state's, the noises zero; ``every``: no column written
    without running the sample; forward differences when ``own[5]`` (the unperturbed next state)
    has entries, else central ones. ``pins``: the sizes of
    :func:`compliant_ilc.model.kernels.size_pins`."""
    npin = len(pins[0])
    mpin = len(pins[1])
    Q, QD, Z, W, UFF, YD = path.q, path.qd, path.z, path.w, path.uff, path.yd
    F, G, VS = jac.F, jac.G, jac.V
    U, UFB, DUDQ, status = law_out.u, law_out.u_fb, law_out.du_fb_dq, law_out.status
    V, ZZ, SM, ym, WW, base = own
    C = loop.law.C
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
    # without the shift (VS with rows), F holds the states that are not shifted (Jacobians)
    compact = lin and VS.shape[0] > 0
    ns = VS.shape[1] if compact else 0
    nx = F.shape[1] + ns
    nz = nx - 2 * n - (w.shape[0] - (1 if loop.lab.period > 1 else 0))
    # the input columns only when G has them (a Jacobian of the state alone skips them);
    # forward differences: the unperturbed sample first (into base), then one per column
    fwd = lin and base.shape[0] > 0
    if fwd and base.shape[0] < nx:
        return k0
    if lin:
        evaluations = 1 + nx + G.shape[2] if fwd else 2 * (nx + G.shape[2])
    else:
        evaluations = 1 + 2 * n if DUDQ.shape[0] > 0 else 1
    # the delay line but its oldest angles is a shift register (closed_loop_sample copies entry
    # j - 1 to j): the difference of such a column is written without running the sample, with
    # the sample's arithmetic, so the numbers are the same
    shift0, line1 = shift_states_leaf(loop.lab, n, m, nz)
    shift1 = shift0 if every else line1
    if compact and (every or line1 - shift0 != ns):
        return k0  # (the driver gives the shift's size; the check tells the compiler)
    # a compact F leaves out the shifted states' rows [row_lo, row_hi) and columns [shift0, line1)
    row_lo, row_hi = shift0 + n, line1 + n
    nxr = F.shape[1]
    # between the controller's ticks the sample reads neither the filter nor the angles leaving
    # the delay line (the filter is held, the command too), and at a tick not the held command:
    # those columns are the sample's difference of equal numbers (zeros; the held filter's own
    # entry (z + d) / (2 d)), written without running the sample, with its arithmetic
    period = loop.lab.period
    old0 = line1  # the angles leaving the delay line (n), after the shifted ones
    held0 = old0 + n if loop.lab.delay > 0 else old0  # the held command (m), when period > 1
    counter = held0 + m - 2 * n - nz  # the tick counter's place in w
    for k in range(k0, k1):
        if not lin:
            status[k] = 0
        elif shift1 > shift0:
            # the shift columns' zeros in one pass over the sample's rows (the other columns are
            # written whole below)
            for i in range(nxr):
                for j in range(nxr):
                    F[k, i, j] = 0.0
        tick = period <= 1 or W[k, counter] < 0.5
        j, sgn, d, cj = 0, 0, h, 0
        for jj in range(evaluations):
            unperturbed = fwd and jj == 0
            if lin and not unperturbed:
                # central: columns j = jj // 2 at +h then -h, each half the difference; forward:
                # j = jj - 1 at +h, the difference with the unperturbed sample
                j = jj - 1 if fwd else jj // 2
                sgn = 0 if fwd else jj % 2
                d = h if sgn == 0 else -h
                if shift0 <= j < shift1:
                    wj = W[k, j - 2 * n - nz]
                    v = ((wj + d) - wj) / d if fwd else (wj + d) * (0.5 / d)
                    if compact:
                        if sgn == 0:
                            VS[k, j - shift0] = v
                        else:
                            VS[k, j - shift0] += v
                    elif sgn == 0:
                        F[k, j + n, j] = v
                    else:
                        F[k, j + n, j] += v
                    continue
                # column of state j in F (not a shifted one: those were written above)
                cj = j - ns if j >= line1 else j
                held_z = not tick and 2 * n <= j < 2 * n + nz
                unread = (not tick and old0 <= j < held0) or (tick and period > 1 and held0 <= j < held0 + m)
                if not every and (held_z or unread):
                    if sgn == 0:
                        for i in range(nxr):
                            F[k, i, cj] = 0.0
                    if held_z:
                        # a filter state: a row and a column before the delay line
                        jz = j - 2 * n
                        zj = Z[k, jz // m, jz % m]
                        v = ((zj + d) - zj) / d if fwd else (zj + d) * (0.5 / d)
                        if sgn == 0:
                            F[k, j, j] = v
                        else:
                            F[k, j, j] += v
                    continue
            load_state(Q, QD, Z, W, k, q, qd, z, w)
            for r in range(m):
                uff[r] = UFF[k, r]
            if lin:
                if unperturbed:
                    pass
                elif j < nx:
                    perturb_state(q, qd, z, w, nz, j, d)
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
            st = closed_loop_sample(
                loop,
                LoopState(q, qd, z, w),
                SampleInputs(qm, uff, YD[k], vk),
                LoopState(qn, qdn, zn, wn),
                SampleOutputs(u, ufb, qdd, ym, qc),
                work,
                lin,
                pins,
            )
            if st != 0:
                if lin:
                    return k
                status[k] = st
                break
            if unperturbed:
                for i in range(nx):
                    base[i] = state_component(qn, qdn, zn, wn, nz, i)
            elif lin:
                hw = 0.5 / d
                for i in range(nx):
                    if compact and row_lo <= i < row_hi:
                        continue  # a shifted state's row: its column's single entry, in VS
                    xi = state_component(qn, qdn, zn, wn, nz, i)
                    v = (xi - base[i]) / d if fwd else xi * hw
                    ri = i - ns if i >= row_hi else i
                    if j < nx:
                        if sgn == 0:
                            F[k, ri, cj] = v
                        else:
                            F[k, ri, cj] += v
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
