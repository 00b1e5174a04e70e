"""The implicit feedback of the closed-loop sample: the algebraic loop of eq. (7) in model mode.

A piece of :func:`.kernels.closed_loop_sample`, compiled into it (an edit here drops the cached
kernels: :func:`compliant_ilc._jit.drop_stale_kernels`).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from .._jit import kernel_options
from ..model.kernels import apply_friction, decoupling_from_factor, mass_solve, net_force
from ._dense import solve_small_ws

# implicit feedback: Newton iterations at most, and halvings of one step at most
_NEWTON_ITERATIONS = 60
_HALVINGS = 30


# inlined by LLVM into the closed-loop sample, called only from compiled code
_PIECE = kernel_options().leaf


class ImplicitScratch(NamedTuple):
    """Scratch of :func:`implicit_feedback` (views of the sample's workspace)."""

    f: np.ndarray
    """(n,): the net force."""
    x: np.ndarray
    """(n,): a column of M^{-1} dF/du."""
    Dp: np.ndarray
    """(m, m): D at the current iterate."""
    J: np.ndarray
    """(m, m): the Newton Jacobian."""
    W: np.ndarray
    """(m, m): the small solver's copy of J."""
    rhs: np.ndarray
    """(m,): E - Ups2 y''."""
    e1: np.ndarray
    """(m,): the size of the terms of the residual."""
    du: np.ndarray
    """(m,): the residual."""
    step: np.ndarray
    """(m,): the Newton step."""
    ubest: np.ndarray
    """(m,): the last accepted iterate."""
    r: np.ndarray
    """(m,): the small solver's right-hand side."""


@nb.njit(**_PIECE)
def implicit_feedback(q, qd, uffk, E, G, law, plant, fric, N, L, Dn, reuse, ufb, u, a0, ws):
    """Solve the algebraic loop of eq. (7) for the feedback ``ufb`` (m,); True if it converged.

    Damped Newton on R(u_fb) = u_fb - G (E - Ups2 y''(uff + u_fb)), from u_fb = 0. A step that
    does not decrease max ``|R|`` (or leaves the finite numbers) is halved, from the last accepted
    iterate ``ws.ubest``. When that iterate's residual is already at the round-off of the terms
    of R (a stiff spring far from rest), it is taken as the solution. With torque input R is
    linear: the first step lands on the root and the iterates are those of plain Newton.

    ``E`` (m,) is the error without the acceleration term, ``G`` (m, m) the gain, ``law`` the
    law (:class:`._groups.LawParams`: its output matrix and Upsilon); ``plant`` the packed plant
    (:class:`~compliant_ilc.model.kernels.PackedArm`), ``fric`` its joint friction at the
    velocities ``qd`` (:func:`compliant_ilc.model.kernels.apply_friction`), ``L`` the factor of
    its M(q) (:func:`compliant_ilc.model.kernels.mass_factor`) and ``N`` its spring-free bias. On
    return ``u = uffk + ufb`` and ``a0`` holds the accelerations under ``u``. ``reuse``: ``Dn`` is
    the plant's C M^{-1} S (torque input, nominal = plant) and serves as the Jacobian's D.
    ``ws``: scratch (:class:`ImplicitScratch`).
    """
    C, ups = law.C, law.gains
    f, x, Dp, J, Wm, r1 = ws.f, ws.x, ws.Dp, ws.J, ws.W, ws.r
    rhs, e1, du, step, ubest = ws.rhs, ws.e1, ws.du, ws.step, ws.ubest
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
    for _ in range(_NEWTON_ITERATIONS):
        for r in range(m):
            u[r] = uffk[r] + ufb[r]
        net_force(q, u, N, plant, f)
        apply_friction(qd, fric, f)
        mass_solve(L, f, a0)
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
            decoupling_from_factor(L, q, u, C, plant, Dp, x)
        for i in range(m):
            for j in range(m):
                v = 0.0
                for l in range(m):
                    v += G[i, l] * Dp[l, j]
                J[i, j] = ups[2] * v + (1.0 if i == j else 0.0)
        if not solve_small_ws(J, du, step, Wm, r1):
            break
        t = 1.0
        for i in range(m):
            ufb[i] = ubest[i] - step[i]
    return converged
