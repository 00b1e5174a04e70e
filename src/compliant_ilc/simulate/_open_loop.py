"""Open-loop trials of the arm alone: the identification's shootings.

The trials of :func:`.kernels.run_batch` with neither feedback nor laboratory, bit for bit, without
the closed loop's controller, filter and records (:func:`run_open_loop`). The loop compiles the
dynamics of :mod:`compliant_ilc.model.kernels` into itself, as the closed-loop drivers do (an edit
of those drops the cached kernels: :func:`compliant_ilc._jit.drop_stale_kernels`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .._jit import kernel_options
from ..model.kernels import (
    DynamicsScratch,
    PackedArm,
    _no_friction,
    apply_friction,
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
from ._parallel import in_parallel
from .kernels import _member

_JIT = kernel_options().jit


def run_open_loop(
    arms: PackedArm,
    U: np.ndarray,
    q0: np.ndarray,
    qd0: np.ndarray,
    dt: float,
    qmax: float,
    qdmax: float,
    q_out: np.ndarray,
    last: np.ndarray,
) -> None:
    """B open-loop trials of the arm alone under held inputs: the angles and the last sample of each.

    ``arms``: stacked packed models (:func:`compliant_ilc.model.kernels.pack_batch`), one per
    trial; ``U`` (B, L, m) the inputs, each held over its sample; ``q0``, ``qd0`` (B, n) the
    initial states; ``qmax``, ``qdmax`` the bounds beyond which a trial stops (as
    :func:`.kernels.run_trial`'s). ``q_out`` (B, L, n) receives the angles of the samples each trial
    completed, ``last`` (B,) the index of its last (-1 when its first sample failed).

    The trials of :func:`.kernels.run_batch` with neither feedback nor laboratory, bit for bit (the same
    accelerations, RK4 step and bounds: a test holds them equal), without the controller, the
    filter and the other records, for the identification's shootings
    (:mod:`compliant_ilc.analysis.identification`): a fifth to a third less time per sample
    (``benchmarks/bench_identify.py --part shoot``), and about a fifth less time for a norm-optimal
    run with model refits, which no longer allocates those records on every call. The trials run
    in chunks on the threads of :func:`in_parallel`.
    """
    arms, dt = read_only(arms), float(dt)
    B, L, m = U.shape
    n = q0.shape[1]
    pins = size_pins(n, m)
    chunks = max(1, min(B, 2 * nb.get_num_threads()))
    tasks = []
    for c in range(chunks):
        b0, b1 = (c * B) // chunks, ((c + 1) * B) // chunks
        space = (np.empty((17, n)), np.empty((2, n, n)), np.empty(m))
        tasks.append((arms, U, q0, qd0, dt, float(qmax), float(qdmax), q_out, last, b0, b1, space, pins))
    in_parallel(_open_loop, tasks)


@nb.njit(**dict(_JIT, no_cfunc_wrapper=True))
def _open_loop(arms, U, Q0, QD0, dt, qmax, qdmax, Q, last, b0, b1, space, pins):
    """Trials ``b0 <= b < b1`` of :func:`run_open_loop` on the scratch ``space`` (vectors, matrices, input).

    Per sample the operations of :func:`.kernels.closed_loop_sample` without feedback and laboratory:
    the plant's terms and factor at the state, the input ``uff + 0.0`` (its feedback, zero), the
    accelerations under it, the RK4 step.
    """
    V, MM, u = space
    n = Q0.shape[1]
    m = U.shape[2]
    npin = len(pins[0])
    mpin = len(pins[1])
    if (npin != 0 and (n != npin or V.shape[1] != npin or MM.shape[1] != npin or MM.shape[2] != npin)) or (
        mpin != 0 and (m != mpin or u.shape[0] != mpin)
    ):
        for b in range(b0, b1):
            last[b] = -1  # (the driver gives the sizes; the check tells the compiler)
        return
    q, qd, qn, qdn, qdd, c, s, w2, N, f, qt = V[0], V[1], V[2], V[3], V[4], V[5], V[6], V[7], V[8], V[9], V[10]
    Vs, As = V[11:14], V[14:17]
    M, Lf = MM[0], MM[1]
    ws = DynamicsScratch(M, Lf, c, s, w2, N, f, qt, Vs, As)  # the RK4 stages' scratch
    fric = _no_friction()  # the joints' own damping only, as without a laboratory
    K = U.shape[1]
    for b in range(b0, b1):
        arm = _member(arms, b)
        for i in range(n):
            q[i] = Q0[b, i]
            qd[i] = QD0[b, i]
        done = -1
        for k in range(K):
            for r in range(m):
                u[r] = U[b, k, r] + 0.0  # the closed loop's u_ff + u_fb (a -0.0 input becomes 0.0 there too)
            link_angles(q, c, s)
            link_speeds(qd, w2)
            mass_bias(q, qd, arm, c, s, w2, M, N, True)
            if not mass_factor(M, Lf):
                break
            net_force(q, u, N, arm, f)
            apply_friction(qd, fric, f)
            mass_solve(Lf, f, qdd)
            for i in range(n):
                Q[b, k, i] = q[i]
            done = k
            if k == K - 1:
                break
            if not rk4_step_ws(q, qd, qdd, u, dt, arm, fric, qn, qdn, ws):
                break
            out = False
            for i in range(n):
                if not (np.isfinite(qn[i]) and np.isfinite(qdn[i])) or abs(qn[i]) > qmax or abs(qdn[i]) > qdmax:
                    out = True
            if out:
                break
            for i in range(n):
                q[i] = qn[i]
                qd[i] = qdn[i]
        last[b] = done
