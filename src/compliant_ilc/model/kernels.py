"""Compiled (numba) dynamics kernels: the expressions of :mod:`.dynamics` in O(n^2) loops.

An arm is passed to the kernels as a *packed model*, the :class:`PackedArm` returned by
:func:`pack`; the joint friction of a laboratory as a :class:`Friction`, and the scratch of the
allocation-free kernels as a :class:`DynamicsScratch`. numba compiles named tuples like plain
ones: the kernels read the fields by name at no cost.

``M = T^T H T`` is formed by suffix sums (``T`` lower-triangular ones); the solve with it is
Cramer's rule for two joints and a Cholesky factorization otherwise (:func:`mass_factor`);
``cos(phi_k - phi_s)`` uses the addition theorem so that only O(n) trigonometric calls are
made per evaluation.

Performance notes
-----------------
The public kernels that need scratch (:func:`accel`, :func:`rk4_step`, :func:`decoupling`,
...) allocate it on each call, which is convenient but for small n costs more than the
arithmetic. The ``*_ws`` variants take their scratch from the caller; the trial loop
of :mod:`compliant_ilc.simulate.kernels` allocates it once per trial. Both paths run the same
floating-point operations in the same order, so they agree bit for bit.

Allocation-free kernels are compiled without numba's reference-counting runtime
(``_nrt=False``) and inlined into their callers by LLVM (``forceinline=True``, LLVM's
``alwaysinline``). A call between compiled functions otherwise increments and decrements the
reference count of every array argument (two atomic operations each) and passes each array as
a seven-word struct; in the trial loop that overhead was several times the arithmetic. numba's
own inlining (``inline="always"``) gives the same code but copies the function's IR at every
call site, at a cost that grows with the square of its size: with it the 2-DoF trial loop took
92 s to compile on an empty cache, with LLVM's 17 s (2-core AMD EPYC, numba 0.68.1). A kernel
that returns arrays (views) must keep the runtime: its caller owns what it returns, and frees it.

Every compiled function called by another is compiled, optimized and translated to machine code
on its own and again inside each caller, so the loops are called from Python, which allocates
their scratch (:func:`decoupling_many`), with no compiled entry point above them: each level
above the trial loop cost another 2 s of compiling. The exceptions are a batch's loops over its
trials (:func:`compliant_ilc.simulate.kernels.run_batch`, and the open-loop batch of
:func:`compliant_ilc.simulate._open_loop.run_open_loop`): a call from Python per trial costs
more than a short trial.
The kernels called only from compiled code are compiled without numba's Python and C wrappers
(``no_cpython_wrapper``, ``no_cfunc_wrapper``), which are machine code too; calling one of them
from Python would crash the process, so the few that Python calls keep their Python wrapper
(``_INLINE``), and a test holds every Python function of the package to that.

The loops over many states (:func:`accel_many`, :func:`decoupling_many`) run in functions
of their own without reference counting, called with scratch allocated by the public entry:
inside a reference-counted function, every row view ``Q[k]`` is counted too.

``M`` and ``N`` come from one pass over the rows (:func:`mass_bias`), and the arithmetic of
every entry is the same as in the separate loops this module used before, so results did
not change.

Springs
-------
The accelerations add each spring torque once, at the spring's true deflection: ``T(q)`` for
torque input, ``T(q - S theta_e)`` for a motor-equilibrium input (as
:func:`.dynamics.forward_dynamics` does), never ``T(q) - T(q - S u)`` on top of a bias that
holds ``+T(q)``: a qbMove's ``T(pi)`` is about 1e8 N m, and that difference would keep only
the last digits of the result. :func:`input_force` and :func:`mass_and_bias` still return
the two terms of eq. (1) separately, for callers that need them.

Packed models are cached on the :class:`~compliant_ilc.model.ArmParams` (frozen, so the
pack cannot go stale); their arrays are read-only.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from .._jit import kernel_options

# leaves inlined by LLVM (_INLINE, _LEAF: the latter called only from compiled code); loops over
# many states: allocation-free, a function of their own (a reference-counted loop would count
# every row view it takes)
_JIT, _INLINE, _LEAF, _LOOP = kernel_options()


class PackedArm(NamedTuple):
    """An arm as the kernels read it (:func:`pack`); stacked along a new axis 0 by :func:`pack_batch`."""

    h: np.ndarray
    """(n, n): inertia coefficients h_ks [kg m^2]."""
    gmu: np.ndarray
    """(n,): g mu_k [N m]."""
    damp: np.ndarray
    """(n,): joint damping F_ii [N m s/rad]."""
    coeff: np.ndarray
    """(n,): elastic law coefficient A (:mod:`.elastic`) [N m/rad or N m]."""
    kappa: np.ndarray
    """(n,): elastic law exponent kappa [1/rad] (0 for a linear spring)."""
    act: np.ndarray
    """(m,) int64: actuated joint indices."""
    eq: np.int64
    """1 if the input is the motor equilibrium theta_e [rad], 0 for torque [N m]."""


class Friction(NamedTuple):
    """Joint friction ``Fc tanh(qd / v0) + Fv qd`` (:func:`apply_friction`); empty arrays for none."""

    coulomb: np.ndarray
    """(n,) or (0,): Coulomb friction Fc [N m]."""
    viscous: np.ndarray
    """(n,) or (0,): viscous friction Fv on top of the model's damping [N m s/rad]."""
    v0: float
    """Velocity scale [rad/s] over which the Coulomb friction is smoothed."""


class DynamicsScratch(NamedTuple):
    """Caller-owned scratch of :func:`rk4_step_ws` (and of the accelerations it evaluates)."""

    M: np.ndarray
    """(n, n): the mass matrix M(q) on return."""
    L: np.ndarray
    """(n, n): its factor (:func:`mass_factor`)."""
    c: np.ndarray
    """(n,): cos of the absolute link angles."""
    s: np.ndarray
    """(n,): sin of the absolute link angles."""
    w2: np.ndarray
    """(n,): squared absolute link speeds."""
    N: np.ndarray
    """(n,): the spring-free bias (:func:`mass_bias`)."""
    f: np.ndarray
    """(n,): the net force."""
    qt: np.ndarray
    """(n,): the angles of an RK4 stage."""
    Vs: np.ndarray
    """(3, n): the velocities of the last three RK4 stages."""
    As: np.ndarray
    """(3, n): their accelerations."""


def pack(p):
    """The :class:`PackedArm` of :class:`~compliant_ilc.model.ArmParams` ``p`` for the kernels.

    Computed once per arm and kept in its cache of derived values; the arrays are read-only
    (copy them to modify).
    """
    d = p._derived
    pk = d.get("pack")
    if pk is None:
        coeff, kappa = p.elastic_coefficients
        pk = PackedArm(
            h=np.ascontiguousarray(p.inertia_coefficients),
            gmu=np.ascontiguousarray(p.gravity * p.gravity_coefficients),
            damp=np.asarray(p.damping, dtype=np.float64).copy(),
            coeff=coeff.astype(np.float64),
            kappa=kappa.astype(np.float64),
            act=np.asarray(p.actuated, dtype=np.int64),
            eq=np.int64(1 if p.input == "equilibrium" else 0),
        )
        for a in pk[:6]:
            a.flags.writeable = False
        d["pack"] = pk
    return pk


def pack_batch(params):
    """Stack the packed models of a sequence of arms of equal n and m along a new axis 0 (read-only)."""
    packs = [pack(p) for p in params]
    out = []
    for i in range(6):
        out.append(np.ascontiguousarray(np.stack([pk[i] for pk in packs])))
    out.append(np.array([pk[6] for pk in packs], dtype=np.int64))
    for a in out[:6]:
        a.flags.writeable = False  # as pack(): a trial of a batch then has the type of a single trial
    return PackedArm(*out)


def read_only(pk):
    """The packed model ``pk`` with read-only arrays, as :func:`pack` makes them (views of writable ones).

    The compiled loops are specialized on their argument types, and a writable array is another
    type than a read-only one: a pack from elsewhere (unpickled, built by hand) would compile
    every loop once more.
    """
    if not any(a.flags.writeable for a in pk[:6]):
        return pk
    out = []
    for a in pk[:6]:
        if a.flags.writeable:
            a = a.view()
            a.flags.writeable = False
        out.append(a)
    return PackedArm(*out, pk.eq)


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


# ---------------------------------------------------------------- building blocks (no allocation)


@nb.njit(**_LEAF)
def link_angles(q, c, s):
    """``c``, ``s`` (n,): cos and sin of the absolute link angles phi = cumsum(q)."""
    phi = 0.0
    for k in range(q.shape[0]):
        phi += q[k]
        c[k] = np.cos(phi)
        s[k] = np.sin(phi)


@nb.njit(**_LEAF)
def link_speeds(qd, w2):
    """``w2`` (n,): squared absolute link speeds, cumsum(qd)**2."""
    w = 0.0
    for k in range(qd.shape[0]):
        w += qd[k]
        w2[k] = w * w


@nb.njit(**_LEAF)
def mass_bias(q, qd, arm, c, s, w2, M, N, with_bias):
    """M(q) into ``M`` (n, n) and, when ``with_bias``, the bias without the springs into ``N`` (n,).

    ``N = C(q, qd) qd + G(q) + F qd``: the spring torques are added by :func:`net_force`,
    which knows the input and so the springs' true deflection. ``arm``: the packed model
    (:class:`PackedArm`; the springs are not read); ``c``, ``s`` from :func:`link_angles`,
    ``w2`` from :func:`link_speeds` (read only with the bias). One pass over the rows from the
    last: with ``R[k, j] = sum_{s >= j} H[k, s]``, row k of M is row k + 1 plus row k of R
    (M = T^T H T), and the Coriolis and gravity terms of joint k are suffix sums over the same
    rows (C qd = T^T c, G = T^T g mu sin phi).
    """
    h, gmu, damp = arm.h, arm.gmu, arm.damp
    n = q.shape[0]
    acc_n = 0.0
    for kk in range(n):
        k = n - 1 - kk
        ck = c[k]
        sk = s[k]
        acc = 0.0
        cor = 0.0
        for jj in range(n):
            j = n - 1 - jj
            hk = h[k, j]
            acc += hk * (ck * c[j] + sk * s[j])
            if with_bias:
                cor += hk * (sk * c[j] - ck * s[j]) * w2[j]
            if kk == 0:
                M[k, j] = acc
            else:
                M[k, j] = M[k + 1, j] + acc
        if with_bias:
            acc_n += cor + gmu[k] * sk
            N[k] = acc_n + damp[k] * qd[k]
    # the upper triangle is the same sum in another order: average the round-off
    for i in range(n):
        for j in range(i):
            v = 0.5 * (M[i, j] + M[j, i])
            M[i, j] = v
            M[j, i] = v


@nb.njit(**_INLINE)  # called from Python too (the MuJoCo engine's passive forces)
def net_force(q, u, N, arm, f):
    """``f`` (n,) = S u - N - T(q) for torque input, ``-N - T(q - S u)`` for a motor equilibrium.

    ``N`` is the spring-free bias of :func:`mass_bias`, ``arm`` the packed model (its springs
    and actuation are read). Each spring is evaluated once, at its true deflection: writing the
    motor-equilibrium force as ``T(q) - T(q - S u)`` and subtracting the ``T(q)`` of the bias
    would cancel catastrophically for a qbMove far from q = 0 (T(pi) is about 1e8 N m) and
    leave only the last digits of the result.
    """
    coeff, kappa, act, eq = arm.coeff, arm.kappa, arm.act, arm.eq
    for i in range(q.shape[0]):
        d = q[i]
        if eq != 0:
            for a in range(act.shape[0]):
                if act[a] == i:
                    d = q[i] - u[a]
        f[i] = -(N[i] + spring_torque(d, coeff[i], kappa[i]))
    if eq == 0:
        for a in range(act.shape[0]):
            f[act[a]] += u[a]


@nb.njit(**_INLINE)  # called from Python too (the MuJoCo engine's passive forces)
def apply_friction(qd, fric, f):
    """Subtract the joint friction ``Fc tanh(qd / v0) + Fv qd`` from the net force ``f`` (n,).

    ``fric``: the :class:`Friction`; Coulomb friction smoothed over the velocity scale ``v0``
    (a sign function would make the RK4 right-hand side discontinuous at rest), and viscous
    friction on top of the model's damping F. Empty arrays (the default of every caller but a
    laboratory trial) leave ``f`` untouched.
    """
    fc, fv, v0 = fric.coulomb, fric.viscous, fric.v0
    for i in range(fc.shape[0]):
        f[i] -= fc[i] * np.tanh(qd[i] / v0) + fv[i] * qd[i]


@nb.njit(**_JIT)
def _no_friction():
    """The :class:`Friction` of joints without friction (empty arrays)."""
    return Friction(np.empty(0), np.empty(0), 1.0)


@nb.njit(**_JIT)
def _scratch(n):
    """A :class:`DynamicsScratch` for n joints (the allocating public kernels)."""
    MM = np.empty((2, n, n))
    V = np.empty((6, n))
    ST = np.empty((2, 3, n))
    return DynamicsScratch(MM[0], MM[1], V[0], V[1], V[2], V[3], V[4], V[5], ST[0], ST[1])


@nb.njit(**_LEAF)
def _accel_ws(q, qd, u, arm, fric, qdd, ws):
    """:func:`accel` with caller-owned scratch ``ws`` (:class:`DynamicsScratch`; its RK4 stages unused).

    On return ``ws.M`` holds M(q), ``ws.L`` its factor (:func:`mass_factor`) and ``ws.N`` the spring-free
    bias (:func:`mass_bias`). ``fric``: joint friction (:func:`apply_friction`; empty arrays for none).
    """
    link_angles(q, ws.c, ws.s)
    link_speeds(qd, ws.w2)
    mass_bias(q, qd, arm, ws.c, ws.s, ws.w2, ws.M, ws.N, True)
    net_force(q, u, ws.N, arm, ws.f)
    apply_friction(qd, fric, ws.f)
    if not mass_factor(ws.M, ws.L):
        return False
    mass_solve(ws.L, ws.f, qdd)
    return True


@nb.njit(**_LEAF)
def rk4_step_ws(q, qd, a1, u, dt, arm, fric, qn, qdn, ws):
    """RK4 step of length ``dt`` [s] from ``(q, qd)`` whose first-stage acceleration ``a1`` is known.

    ``u`` (m,) held over the step, ``arm`` the packed model, ``fric`` the joint friction;
    writes ``qn``, ``qdn`` (n,). ``ws``: scratch (:class:`DynamicsScratch`). The three
    remaining stages run as one loop so that the dynamics are compiled (inlined) once, not
    three times.
    """
    n = q.shape[0]
    qt, Vs, As = ws.qt, ws.Vs, ws.As
    ok = True
    for st in range(3):
        cst = dt if st == 2 else 0.5 * dt
        for i in range(n):
            if st == 0:
                qt[i] = q[i] + cst * qd[i]
                Vs[st, i] = qd[i] + cst * a1[i]
            else:
                qt[i] = q[i] + cst * Vs[st - 1, i]
                Vs[st, i] = qd[i] + cst * As[st - 1, i]
        ok &= _accel_ws(qt, Vs[st], u, arm, fric, As[st], ws)
    for i in range(n):
        qn[i] = q[i] + dt / 6.0 * (qd[i] + 2.0 * Vs[0, i] + 2.0 * Vs[1, i] + Vs[2, i])
        qdn[i] = qd[i] + dt / 6.0 * (a1[i] + 2.0 * As[0, i] + 2.0 * As[1, i] + As[2, i])
    return ok


@nb.njit(**_LEAF)
def decoupling_from_factor(L, q, u, C, arm, D, x):
    """D = C M^{-1} dF/du (m, m) into ``D`` given the factor ``L`` of M(q) (:func:`mass_factor`).

    ``arm``: the packed model (its springs and actuation are read); ``x`` (n,) is scratch.
    """
    coeff, kappa, act, eq = arm.coeff, arm.kappa, arm.act, arm.eq
    n = q.shape[0]
    for a in range(act.shape[0]):
        i = act[a]
        for k in range(n):
            x[k] = 0.0
        if eq == 0:
            x[i] = 1.0
        else:
            x[i] = spring_stiffness(q[i] - u[a], coeff[i], kappa[i])
        mass_solve(L, x, x)
        for r in range(C.shape[0]):
            v = 0.0
            for k in range(n):
                v += C[r, k] * x[k]
            D[r, a] = v


@nb.njit(**_LEAF)
def _decoupling_ws(q, u, C, arm, D, M, L, c, s, x):
    """:func:`decoupling` with caller-owned scratch ``M``, ``L`` (n, n) and ``c, s, x`` (n,)."""
    link_angles(q, c, s)
    mass_bias(q, q, arm, c, s, c, M, c, False)  # the bias arguments are unused
    if not mass_factor(M, L):
        return False
    decoupling_from_factor(L, q, u, C, arm, D, x)
    return True


# ---------------------------------------------------------------- public kernels


@nb.njit(**_INLINE)  # called from Python too
def input_force(q, u, arm, out):
    """Fill ``out`` (n,) with the generalized torque of input ``u`` (m,) at ``q`` (``arm``: :class:`PackedArm`)."""
    coeff, kappa, act, eq = arm.coeff, arm.kappa, arm.act, arm.eq
    for i in range(q.shape[0]):
        out[i] = 0.0
    for a in range(act.shape[0]):
        i = act[a]
        if eq == 0:
            out[i] = u[a]
        else:
            out[i] = spring_torque(q[i], coeff[i], kappa[i]) - spring_torque(q[i] - u[a], coeff[i], kappa[i])


@nb.njit(**_LEAF)
def input_jacobian_columns(q, u, arm, Bu):
    """Fill ``Bu`` (n, m) with d(input_force)/du at ``(q, u)`` (``arm``: :class:`PackedArm`)."""
    coeff, kappa, act, eq = arm.coeff, arm.kappa, arm.act, arm.eq
    for i in range(Bu.shape[0]):
        for a in range(Bu.shape[1]):
            Bu[i, a] = 0.0
    for a in range(act.shape[0]):
        i = act[a]
        if eq == 0:
            Bu[i, a] = 1.0
        else:
            Bu[i, a] = spring_stiffness(q[i] - u[a], coeff[i], kappa[i])


@nb.njit(**_INLINE)  # called from Python too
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


@nb.njit(**_INLINE)  # called from Python too
def cho_solve(L, b, x):
    """Solve ``L L^T x = b`` into ``x`` (``x`` may be ``b``)."""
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


@nb.njit(**_INLINE)  # called from Python too
def mass_factor(M, F):
    """Factor the mass matrix ``M`` (n, n) into ``F`` for :func:`mass_solve`; False if not positive definite.

    Two joints: ``F`` holds M's entries ``a = M[0, 0]``, ``b = M[1, 0]``, ``d = M[1, 1]`` and
    its determinant ``a d - b^2`` (in ``F[0, 1]``), and :func:`mass_solve` applies Cramer's rule;
    M is positive definite when ``a > 0`` and the determinant is. Other sizes: ``F`` is the
    lower Cholesky factor (:func:`cholesky`).

    Why two paths: the Cholesky solve of a 2 x 2 system waits on six square roots and
    divisions in a row (``sqrt(a)``, ``b / l11``, ``sqrt(d - l21^2)``, then a division forward
    and two back), while Cramer's rule needs the determinant and two independent divisions;
    the dynamics solve with M in every RK4 stage, so the short chain makes a 2-DoF trial
    markedly faster (the speed guide has the figures). Both solve a well-conditioned M to
    round-off (the paper's 2-DoF arm: condition number 3.8 to 10.4 over the elbow angle); their
    results differ in the last bits.
    """
    if M.shape[0] == 2:
        a = M[0, 0]
        b = M[1, 0]
        d = M[1, 1]
        det = a * d - b * b
        F[0, 0] = a
        F[1, 0] = b
        F[1, 1] = d
        F[0, 1] = det
        return a > 0.0 and det > 0.0
    return cholesky(M, F)


@nb.njit(**_INLINE)  # called from Python too
def mass_solve(F, b, x):
    """Solve ``M x = b`` into ``x`` (``x`` may be ``b``), ``F`` from :func:`mass_factor` of M."""
    if F.shape[0] == 2:
        b0 = b[0]
        b1 = b[1]
        det = F[0, 1]
        x[0] = (F[1, 1] * b0 - F[1, 0] * b1) / det
        x[1] = (F[0, 0] * b1 - F[1, 0] * b0) / det
        return
    cho_solve(F, b, x)


@nb.njit(**_JIT)
def mass_and_bias(q, qd, arm, M, N):
    """Fill ``M`` (n, n) with M(q) and ``N`` (n,) with C qd + G + F qd + T(q) (theta_e = 0)."""
    n = q.shape[0]
    V = np.empty((3, n))
    link_angles(q, V[0], V[1])
    link_speeds(qd, V[2])
    mass_bias(q, qd, arm, V[0], V[1], V[2], M, N, True)
    for k in range(n):
        N[k] = N[k] + spring_torque(q[k], arm.coeff[k], arm.kappa[k])


@nb.njit(**_JIT)
def accel(q, qd, u, arm, qdd):
    """Joint accelerations into ``qdd`` (``arm``: :class:`PackedArm`); False if M is not positive definite."""
    return _accel_ws(q, qd, u, arm, _no_friction(), qdd, _scratch(q.shape[0]))


@nb.njit(**_JIT)
def rk4_step(q, qd, u, dt, arm, qn, qdn):
    """One classical RK4 step of length ``dt`` with ``u`` held constant; writes ``qn``, ``qdn``."""
    n = q.shape[0]
    ws = _scratch(n)
    a1 = np.empty(n)
    fric = _no_friction()
    ok = _accel_ws(q, qd, u, arm, fric, a1, ws)
    ok &= rk4_step_ws(q, qd, a1, u, dt, arm, fric, qn, qdn, ws)
    return ok


@nb.njit(**_JIT)
def decoupling(q, u, C, arm, D):
    """Decoupling matrix D = C M^{-1} dF/du (m, m) at ``(q, u)`` into ``D``; False if M singular.

    For torque input this is ``C M^{-1} S`` (eq. 38); for a motor-equilibrium input the
    columns of S are scaled by the actuated springs' stiffness.
    """
    n = q.shape[0]
    MM = np.empty((2, n, n))
    V = np.empty((3, n))
    return _decoupling_ws(q, u, C, arm, D, MM[0], MM[1], V[0], V[1], V[2])


@nb.njit(**_LOOP)
def _accel_loop(Q, QD, U, arm, out, fric, ws):
    ok = True
    for k in range(Q.shape[0]):
        ok &= _accel_ws(Q[k], QD[k], U[k], arm, fric, out[k], ws)
    return ok


@nb.njit(**_JIT)
def accel_many(Q, QD, U, arm, out):
    """Accelerations for many states: ``Q``, ``QD`` (K, n), ``U`` (K, m) into ``out`` (K, n)."""
    return _accel_loop(Q, QD, U, arm, out, _no_friction(), _scratch(Q.shape[1]))


@nb.njit(**_LOOP)
def _decoupling_loop(Q, U, C, arm, out, M, L, c, s, x, pins):
    """The loop of :func:`decoupling_many`; ``pins`` as :func:`size_pins` gives them.

    After the size checks every loop bound taken from these shapes is a constant of the
    compiled code, which lets the compiler unroll the small loops (the same operations, in the
    same order).
    """
    npin = len(pins[0])
    mpin = len(pins[1])
    if npin != 0 and (Q.shape[1] != npin or M.shape[0] != npin or M.shape[1] != npin or L.shape[0] != npin):
        return False
    if npin != 0 and (L.shape[1] != npin or c.shape[0] != npin or s.shape[0] != npin or x.shape[0] != npin):
        return False
    if mpin != 0 and (U.shape[1] != mpin or C.shape[0] != mpin or arm.act.shape[0] != mpin or out.shape[2] != mpin):
        return False
    ok = True
    for k in range(Q.shape[0]):
        ok &= _decoupling_ws(Q[k], U[k], C, arm, out[k], M, L, c, s, x)
    return ok


#: ``(n, m)`` pairs with size-specialized compiled loops (here and in ``simulate.kernels``): the
#: paper's 2- and 3-link arms driven at one joint. Any other size runs the general loops. Each
#: specialization is compiled (and cached) on first use.
PINNED_SIZES = ((2, 1), (3, 1))


def pinned_sizes(n, m):
    """``(n, m)`` when that size has a specialized loop, else ``(0, 0)`` (the general loop)."""
    return (int(n), int(m)) if (n, m) in PINNED_SIZES else (0, 0)


def size_pins(n, m) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The sizes of :func:`pinned_sizes` as types: a tuple of ``n`` zeros and one of ``m`` zeros.

    The compiled loops take this argument and read ``len`` of its two tuples, a constant of
    each compilation (0 for the general loop, ``((), ())``): numba compiles a loop once per
    type of its arguments, so each pinned size gets its own copy of the loop, chosen at the
    call from Python as any other specialization, with no compiled entry point per size.
    """
    npin, mpin = pinned_sizes(n, m)
    return ((0,) * npin, (0,) * mpin)


def decoupling_many(Q, U, C, arm, out):
    """Decoupling matrices along a trajectory: ``Q`` (K, n), ``U`` (K, m) into ``out`` (K, m, m).

    The sizes of :data:`PINNED_SIZES` run a loop compiled for their size; the numbers are
    those of the general loop.
    """
    n = Q.shape[1]
    MM = np.empty((2, n, n))
    V = np.empty((3, n))
    return _decoupling_loop(Q, U, C, arm, out, MM[0], MM[1], V[0], V[1], V[2], size_pins(n, U.shape[1]))


def forward_dynamics(p, q, qd, u):
    """Compiled counterpart of :func:`.dynamics.forward_dynamics` (same signature and result)."""
    out = np.empty(p.n)
    ok = accel(np.asarray(q, float), np.asarray(qd, float), np.asarray(u, float).reshape(-1), pack(p), out)
    if not ok:
        raise ValueError("mass matrix is not positive definite at this q")
    return out


def mass_matrix(p, q):
    """Compiled counterpart of :func:`.dynamics.mass_matrix`."""
    n = p.n
    M = np.empty((n, n))
    N = np.empty(n)
    mass_and_bias(np.asarray(q, float), np.zeros(n), pack(p), M, N)
    return M


def bias(p, q, qd):
    """Compiled counterpart of :func:`.dynamics.bias`."""
    n = p.n
    M = np.empty((n, n))
    N = np.empty(n)
    mass_and_bias(np.asarray(q, float), np.asarray(qd, float), pack(p), M, N)
    return N
