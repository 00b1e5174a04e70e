"""Linearization at an equilibrium and its spectra (Sec. III-C, eqs. 27-30 and 33).

Also the spectra of the loop as the trials run it: the poles of the sampled closed loop at the
upright (:func:`closed_loop_upright_poles`) and the output's transmission zeros there
(:func:`upright_zeros`), which the feedback design and the learning loop consult.

Everything here is a pure function of an :class:`~compliant_ilc.model.ArmParams` (or of the
:class:`Linearization` it gives) returning a frozen result object with ``to_dict()``,
``summary()`` and, where there is a picture, ``plot()`` (see :mod:`compliant_ilc.analysis`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import scipy.linalg

from .. import plots
from .._checks import choice
from ..model import dynamics as _dyn
from ..model import elastic as _el
from ..model.params import ArmParams
from ..simulate.sensitivity import SampledLoop
from ..system.feedback import Feedback
from ..system.output import describe_output, output_matrix
from ._results import Summarized, _floats, _fmt_evs, _fmt_gains, _num, _pairs

#: Real parts above this [1/s] count as unstable (a marginal eigenvalue at 0 is not stable).
STABILITY_TOL = 1e-9

LINEARIZATION_METHODS = ("analytic", "numeric")
ZERO_METHODS = ("normal_form", "pencil")


def _sorted(ev) -> np.ndarray:
    """Eigenvalues sorted by decreasing real part, then by imaginary part (deterministic order)."""
    ev = np.asarray(ev, dtype=complex).ravel()
    ev = np.where(np.abs(ev.imag) < 1e-12 * np.maximum(1.0, np.abs(ev)), ev.real + 0j, ev)
    return ev[np.lexsort((ev.imag, -ev.real))]


def _margin(ev) -> float:
    """Stability margin -max Re(ev) [1/s]; +inf for an empty spectrum."""
    ev = np.asarray(ev)
    return float(-np.max(ev.real)) if ev.size else float("inf")


def _inf_norm(X) -> float:
    """Induced infinity norm (largest absolute row sum); the paper's matrix norm."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    return float(np.max(np.sum(np.abs(X), axis=1))) if X.size else 0.0


def _check_arm(arm, name: str = "arm") -> ArmParams:
    if not isinstance(arm, ArmParams):
        raise ValueError(f"{name} must be an ArmParams, got {type(arm).__name__}")
    return arm


@dataclass(frozen=True, eq=False)
class Linearization(Summarized):
    """The linear model (27)-(28) of an arm at an equilibrium ``(q_bar, u_bar)``.

    State ``xi = x - x_bar`` with ``x = (q, qd)``, input ``omega = u - u_bar``, output
    ``zeta = y - C x_bar``: ``xi' = A xi + B omega``, ``zeta = C xi``.

    Attributes
    ----------
    A : ndarray, shape (2n, 2n)
        ``[[0, I], [-A21, -A22]]`` [1/s^2 and 1/s blocks].
    B : ndarray, shape (2n, m)
        ``[[0], [B2]]``.
    C : ndarray, shape (m, 2n)
        ``[C1, 0]``: the output weights on q (y = C1 q).
    q_bar : ndarray, shape (n,)
        Equilibrium configuration [rad].
    u_bar : ndarray, shape (m,)
        Equilibrium input (N m for torque input, rad for a motor-equilibrium input).
    mass_matrix : ndarray, shape (n, n)
        M(q_bar) [kg m^2].
    gravity_jacobian : ndarray, shape (n, n)
        dG/dq at q_bar [N m/rad] (symmetric).
    stiffness : ndarray, shape (n, n)
        Elastic stiffness K at the equilibrium [N m/rad] (diagonal): dT/dq at the springs'
        deflection ``q_bar - S u_bar`` for a motor-equilibrium input, at ``q_bar`` for torque input.
    input_matrix : ndarray, shape (n, m)
        Derivative of the generalized input force with respect to u: ``S`` for torque input,
        ``S diag(sigma_a(q_a - u))`` [N m/rad] for a motor-equilibrium input.
    damping : ndarray, shape (n, n)
        F [N m s/rad] (diagonal).
    input_kind : str
        ``"torque"`` or ``"equilibrium"`` (the arm's ``input``).
    method : str
        ``"analytic"`` (eq. 28) or ``"numeric"`` (central differences of eq. 1).
    stable : bool
        Property: the equilibrium is open-loop asymptotically stable (A is Hurwitz).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    q_bar: np.ndarray
    u_bar: np.ndarray
    mass_matrix: np.ndarray
    gravity_jacobian: np.ndarray
    stiffness: np.ndarray
    input_matrix: np.ndarray
    damping: np.ndarray
    input_kind: str
    method: str = "analytic"

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.q_bar.shape[0]

    @property
    def m(self) -> int:
        """Number of inputs (= outputs, Assumption A1)."""
        return self.B.shape[1]

    @property
    def A21(self) -> np.ndarray:
        """``M^{-1} (dG/dq + K)`` at the equilibrium, shape (n, n) (eq. 28)."""
        return -self.A[self.n :, : self.n]

    @property
    def A22(self) -> np.ndarray:
        """``M^{-1} F``, shape (n, n) (eq. 28)."""
        return -self.A[self.n :, self.n :]

    @property
    def B2(self) -> np.ndarray:
        """``M^{-1} S`` (times the actuated springs' stiffness for a motor-equilibrium input), (n, m)."""
        return self.B[self.n :]

    @property
    def C1(self) -> np.ndarray:
        """Output weights dh/dq, shape (m, n) (eq. 28)."""
        return self.C[:, : self.n]

    @property
    def decoupling(self) -> np.ndarray:
        """Decoupling matrix ``D = C A B = C1 B2`` at the equilibrium, shape (m, m) (eq. 38)."""
        return self.C @ self.A @ self.B

    @property
    def eigenvalues(self) -> np.ndarray:
        """Open-loop eigenvalues of A [1/s], shape (2n,), by decreasing real part."""
        return _sorted(np.linalg.eigvals(self.A))

    @property
    def output_description(self) -> str:
        """``"y = q1 + q2"`` etc."""
        return describe_output(self.C1)

    @property
    def stable(self) -> bool:
        """True when every open-loop eigenvalue has a negative real part (A is Hurwitz)."""
        return bool(_margin(self.eigenvalues) > STABILITY_TOL)

    def with_output(self, output) -> Linearization:
        """The same linearization with another output (weights or ``"tip"``)."""
        C1 = output_matrix(SimpleNamespace(n=self.n, m=self.m), output)
        return dataclasses.replace(self, C=np.hstack([C1, np.zeros((self.m, self.n))]))

    def to_dict(self) -> dict:
        """JSON-ready dictionary of every attribute and of the derived eigenvalues, D and verdict.

        Returns
        -------
        dict
            Matrices as nested lists, ``eigenvalues`` as ``[[re, im], ...]``, ``stable`` (bool).
        """
        return dict(
            n=self.n,
            m=self.m,
            input_kind=self.input_kind,
            method=self.method,
            output_description=self.output_description,
            q_bar=_floats(self.q_bar),
            u_bar=_floats(self.u_bar),
            A=_floats(self.A),
            B=_floats(self.B),
            C=_floats(self.C),
            mass_matrix=_floats(self.mass_matrix),
            gravity_jacobian=_floats(self.gravity_jacobian),
            stiffness=_floats(self.stiffness),
            input_matrix=_floats(self.input_matrix),
            damping=_floats(self.damping),
            decoupling=_floats(self.decoupling),
            eigenvalues=_pairs(self.eigenvalues),
            stable=self.stable,
        )

    def summary(self) -> str:
        """The equilibrium, the open-loop eigenvalues and D, one item per line.

        Returns
        -------
        str
        """
        D = self.decoupling
        dtxt = f"{D[0, 0]:.4g}" if D.shape == (1, 1) else np.array2string(D, precision=4)
        return "\n".join(
            [
                f"Linearization ({self.method}, eqs. 27-28) at q_bar = {np.array2string(self.q_bar, precision=4)}, "
                f"u_bar = {np.array2string(self.u_bar, precision=4)} ({self.input_kind} input), "
                f"output {self.output_description}",
                f"open-loop eigenvalues: {_fmt_evs(self.eigenvalues)} -> {'stable' if self.stable else 'unstable'}",
                f"decoupling matrix D = C A B: {dtxt}",
            ]
        )

    def plot(self, *, ax=None, **kw):
        """Draw the open-loop eigenvalues in the complex plane.

        Parameters
        ----------
        ax : Axes, optional
            Draw into these axes instead of a new figure.
        **kw
            Passed to :func:`compliant_ilc.plots.plot_eigenvalues`.

        Returns
        -------
        Figure
        """
        kw.setdefault("title", "Open-loop eigenvalues (eqs. 27-28)")
        return plots.plot_eigenvalues({"open loop": self.eigenvalues}, ax=ax, **kw)


def _input_jacobian(arm: ArmParams, q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """d(generalized input force)/du at (q, u), shape (n, m)."""
    S = arm.S
    if arm.input == "torque":
        return S
    coeff, kappa = arm.elastic_coefficients
    a = list(arm.actuated)
    sig = _el.elastic_stiffness(q[a] - u, coeff[a], kappa[a])
    return S * sig[None, :]


def _effective_stiffness(arm: ArmParams, q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """dT/dq at the springs' actual deflection, shape (n, n)."""
    if arm.input == "torque":
        return arm.elastic_stiffness(q)
    return arm.elastic_stiffness(q, arm.S @ u)


def _residual(arm: ArmParams, q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``M qdd`` at rest: input force minus gravity and springs, shape (n,)."""
    if arm.input == "torque":
        return arm.S @ u - arm.gravity_torque(q) - arm.elastic_torque(q)
    return -(arm.gravity_torque(q) + arm.elastic_torque(q, arm.S @ u))


def equilibrium(arm: ArmParams, q_bar=None, *, u_bar=None, atol: float = 1e-8) -> tuple[np.ndarray, np.ndarray]:
    """Check and complete an equilibrium: ``(q_bar (n,), u_bar (m,))``.

    Parameters
    ----------
    arm : ArmParams
    q_bar : array_like, shape (n,), optional
        Configuration [rad]; default the upright (pi, 0, ..., 0).
    u_bar : array_like, shape (m,), optional
        Input holding it; default ``arm.equilibrium_input(q_bar)``.
    atol : float
        Tolerance [N m] on the unbalanced generalized torque.

    Raises
    ------
    ValueError
        Naming ``q_bar`` if no input holds ``q_bar`` at rest (a passive joint is unbalanced),
        or ``u_bar`` if the given input does not.
    """
    _check_arm(arm)
    n, m = arm.n, arm.m
    q = arm.upright() if q_bar is None else np.asarray(q_bar, dtype=float)
    if q.shape != (n,) or not np.all(np.isfinite(q)):
        raise ValueError(f"q_bar must be a finite array of shape ({n},), got {q_bar!r}")
    if u_bar is None:
        try:
            u = np.asarray(arm.equilibrium_input(q, atol=atol), dtype=float).reshape(m)
        except ValueError as exc:
            raise ValueError(f"q_bar is not an equilibrium of the arm: {exc}") from None
    else:
        u = np.asarray(u_bar, dtype=float).reshape(-1)
        if u.shape != (m,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u_bar must be a finite array of shape ({m},), got {u_bar!r}")
    res = _residual(arm, q, u)
    # round-off of the balance grows with the torques involved (a qbMove at q = pi: ~1e7 N m)
    scale = 1.0 + float(np.max(np.abs(arm.gravity_torque(q))) + np.max(np.abs(arm.elastic_torque(q))))
    if not np.max(np.abs(res)) <= 10.0 * atol + 1e-9 * scale:
        who = "q_bar" if u_bar is None else "u_bar"
        raise ValueError(
            f"{who}: (q_bar={np.array2string(q, precision=4)}, u_bar="
            f"{np.array2string(u, precision=4)}) is not an equilibrium; unbalanced "
            f"torque {np.max(np.abs(res)):.3g} N m"
        )
    return q, u


def linearize(
    arm: ArmParams, q_bar=None, *, output="tip", u_bar=None, method: str = "analytic", atol: float = 1e-8
) -> Linearization:
    """Linearize the arm (eq. 1) at the equilibrium ``(q_bar, u_bar)`` (eqs. 27-28).

    Parameters
    ----------
    arm : ArmParams
        Either elastic law and either input kind.
    q_bar : array_like, shape (n,), optional
        Equilibrium configuration [rad]; default the upright (pi, 0, ..., 0).
    output : "tip" or array_like, shape (n,) or (m, n)
        Output weights y = C1 q (see :func:`~compliant_ilc.system.output.output_matrix`).
    u_bar : array_like, shape (m,), optional
        Equilibrium input; default from the model, ``arm.equilibrium_input(q_bar)``.
    method : {"analytic", "numeric"}
        ``"analytic"``: eq. (28) generalized to both input kinds (below).
        ``"numeric"``: central differences of the reference dynamics (a cross-check).
    atol : float
        Equilibrium tolerance [N m].

    Returns
    -------
    Linearization

    Raises
    ------
    ValueError
        If ``(q_bar, u_bar)`` is not an equilibrium, or the output is malformed or not
        square (Assumption A1).

    Notes
    -----
    With ``M q'' = F(q, u) - C(q, q') q' - G(q) - F q' - T(q)`` and ``F(q, u)`` the generalized
    force of the input (``S u`` for torque, ``T(q) - T(q - S u)`` for a motor equilibrium), the
    Coriolis term is quadratic in q' and the right-hand side vanishes at the equilibrium, so
    dM^{-1}/dq does not enter:

    .. math:: A_{21} = M^{-1}(\\partial G/\\partial q + K),\\quad A_{22} = M^{-1} F,\\quad
              B_2 = M^{-1}\\,\\partial F/\\partial u,\\quad C_1 = \\partial h/\\partial q,

    where K is dT/dq at the springs' deflection (q - S u for a motor-equilibrium input) and
    dF/du = S diag(sigma_a(q_a - u)) for that input (S for torque). For linear springs and
    torque input this is eq. (28) verbatim.
    """
    _check_arm(arm)
    choice("method", method, LINEARIZATION_METHODS)
    n, m = arm.n, arm.m
    C1 = output_matrix(arm, output)
    q, u = equilibrium(arm, q_bar, u_bar=u_bar, atol=atol)
    M = arm.mass_matrix(q)
    dG = arm.gravity_jacobian(q)
    Kq = _effective_stiffness(arm, q, u)
    Bu = _input_jacobian(arm, q, u)
    F = np.diag(np.asarray(arm.damping, dtype=float))
    if method == "analytic":
        Minv = np.linalg.inv(M)
        A21 = Minv @ (dG + Kq)
        A22 = Minv @ F
        B2 = Minv @ Bu
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-A21, -A22]])
        B = np.vstack([np.zeros((n, m)), B2])
    else:
        A, B = _numeric_jacobians(arm, q, u)
    C = np.hstack([C1, np.zeros((m, n))])
    return Linearization(
        A=A,
        B=B,
        C=C,
        q_bar=q,
        u_bar=u,
        mass_matrix=M,
        gravity_jacobian=dG,
        stiffness=Kq,
        input_matrix=Bu,
        damping=F,
        input_kind=arm.input,
        method=method,
    )


def _numeric_jacobians(arm: ArmParams, q: np.ndarray, u: np.ndarray):
    """Central differences of x' = (qd, qdd(q, qd, u)) at (q, 0, u): ``(A (2n, 2n), B (2n, m))``."""
    n, m = arm.n, arm.m

    def f(x, w):
        return np.concatenate([x[n:], _dyn.forward_dynamics(arm, x[:n], x[n:], w)])

    x0 = np.concatenate([q, np.zeros(n)])
    A = np.empty((2 * n, 2 * n))
    B = np.empty((2 * n, m))
    for j in range(2 * n):
        h = 1e-6 * max(1.0, abs(x0[j]))
        e = np.zeros(2 * n)
        e[j] = h
        A[:, j] = (f(x0 + e, u) - f(x0 - e, u)) / (2 * h)
    for j in range(m):
        h = 1e-6 * max(1.0, abs(u[j]))
        e = np.zeros(m)
        e[j] = h
        B[:, j] = (f(x0, u + e) - f(x0, u - e)) / (2 * h)
    return A, B


# ---------------------------------------------------------------------------- zero dynamics
@dataclass(frozen=True, eq=False)
class ZeroDynamics(Summarized):
    """Zero dynamics of ``(A, B, C)`` at the equilibrium (eq. 30).

    Attributes
    ----------
    eigenvalues : ndarray, shape (2n - r m,)
        Transmission zeros [1/s], by decreasing real part (empty when r m = 2n).
    relative_degree : int
        r: the first i with ``C A^{i-1} B`` invertible (0 if there is none).
    matrix : ndarray, shape (2n - r m, 2n - r m)
        The zero-dynamics matrix (the block acting on alpha in eq. 30 when zeta = 0), in the
        coordinates ``alpha = E_1 xi`` with ``E_1 = basis.T`` (normal-form method only; empty
        for the pencil method).
    basis : ndarray, shape (2n, 2n - r m)
        Orthonormal basis of ker [C; C A; ...; C A^{r-1}] (rows of E_1 transposed).
    method : str
        ``"normal_form"`` or ``"pencil"``.
    minimum_phase : bool
        Property: every zero has a negative real part.
    """

    eigenvalues: np.ndarray
    relative_degree: int
    matrix: np.ndarray
    basis: np.ndarray
    method: str

    @property
    def margin(self) -> float:
        """-max Re(zeros) [1/s]; +inf when there are no zero dynamics."""
        return _margin(self.eigenvalues)

    @property
    def minimum_phase(self) -> bool:
        """True when every zero has a negative real part (the zero dynamics are asymptotically stable)."""
        return bool(self.margin > STABILITY_TOL)

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the attributes, the margin and the verdict.

        Returns
        -------
        dict
            ``eigenvalues`` as ``[[re, im], ...]``, ``matrix`` and ``basis`` as nested lists,
            ``margin`` (None when there are no zero dynamics), ``minimum_phase`` (bool).
        """
        return dict(
            eigenvalues=_pairs(self.eigenvalues),
            relative_degree=int(self.relative_degree),
            method=self.method,
            margin=_num(self.margin),
            minimum_phase=self.minimum_phase,
            matrix=_floats(self.matrix),
            basis=_floats(self.basis),
        )

    def summary(self) -> str:
        """The zeros and whether the output is minimum phase, on one line.

        Returns
        -------
        str
        """
        if self.eigenvalues.size == 0:
            return (
                f"Zero dynamics (eq. 30, relative degree r = {self.relative_degree}): none (r m = 2n) -> minimum phase"
            )
        return (
            f"Zero dynamics (eq. 30, relative degree r = {self.relative_degree}, {self.method}): "
            f"{_fmt_evs(self.eigenvalues)} -> {'minimum phase' if self.minimum_phase else 'non-minimum phase'} "
            f"(margin {self.margin:.3g} 1/s)"
        )

    def plot(self, *, ax=None, **kw):
        """Draw the transmission zeros in the complex plane.

        Parameters
        ----------
        ax : Axes, optional
            Draw into these axes instead of a new figure.
        **kw
            Passed to :func:`compliant_ilc.plots.plot_eigenvalues`.

        Returns
        -------
        Figure
        """
        kw.setdefault("title", "Zero dynamics (eq. 30)")
        return plots.plot_eigenvalues(zeros={"transmission zeros": self.eigenvalues}, ax=ax, **kw)


def relative_degree(lin: Linearization, *, rtol: float = 1e-9) -> int:
    """Uniform relative degree r of the linearization: first i with C A^{i-1} B invertible (0: none)."""
    A, B, C = lin.A, lin.B, lin.C
    scale = 1.0
    X = B
    for r in range(1, A.shape[0] + 1):
        CX = C @ X
        s = np.linalg.svd(CX, compute_uv=False)
        scale = max(scale, float(np.linalg.norm(C) * np.linalg.norm(X)))
        if s.size and s.min() > rtol * scale:
            return r
        X = A @ X
    return 0


def zero_dynamics(lin: Linearization, *, method: str = "normal_form") -> ZeroDynamics:
    """Transmission zeros of the linearization: the spectrum of its zero dynamics (eq. 30).

    Parameters
    ----------
    lin : Linearization
    method : {"normal_form", "pencil"}
        ``"normal_form"``: with r the relative degree and ``D_r = C A^{r-1} B`` invertible,
        the input ``omega = -D_r^{-1} C A^r xi`` keeps zeta = 0 and leaves the subspace
        ``ker [C; ...; C A^{r-1}]`` invariant; E_1 is an orthonormal basis of it and the zero
        dynamics matrix is ``E_1 (A - B D_r^{-1} C A^r) E_1^T``.
        ``"pencil"``: finite generalized eigenvalues of the Rosenbrock pencil
        ``[[A, B], [C, 0]] - s [[I, 0], [0, 0]]`` (``scipy.linalg.eig``); eigenvalues with
        ``|beta| <= 1e-6 |alpha|`` are taken as infinite. Works when no uniform relative
        degree exists.

    Returns
    -------
    ZeroDynamics

    Raises
    ------
    ValueError
        If ``method="normal_form"`` and no ``C A^{i-1} B`` is invertible (Assumption A2 fails
        at the equilibrium); use ``method="pencil"`` then.
    """
    choice("method", method, ZERO_METHODS)
    A, B, C = lin.A, lin.B, lin.C
    N, m = A.shape[0], B.shape[1]
    r = relative_degree(lin)
    if method == "pencil":
        a = np.block([[A, B], [C, np.zeros((m, m))]])
        b = np.zeros_like(a)
        b[:N, :N] = np.eye(N)
        alpha, beta = scipy.linalg.eig(a, b, right=False, homogeneous_eigvals=True)
        finite = np.abs(beta) > 1e-6 * np.abs(alpha)
        z = alpha[finite] / beta[finite]
        return ZeroDynamics(
            eigenvalues=_sorted(z), relative_degree=r, matrix=np.zeros((0, 0)), basis=np.zeros((N, 0)), method=method
        )
    if r == 0:
        raise ValueError(
            "lin: no C A^(i-1) B is invertible at this equilibrium, so there is no uniform "
            "relative degree (Assumption A2 fails); use method='pencil'"
        )
    O = np.vstack([C @ np.linalg.matrix_power(A, i) for i in range(r)])
    E1t = scipy.linalg.null_space(O)
    Dr = C @ np.linalg.matrix_power(A, r - 1) @ B
    Astar = A - B @ np.linalg.solve(Dr, C @ np.linalg.matrix_power(A, r))
    Z = E1t.T @ Astar @ E1t
    ev = np.linalg.eigvals(Z) if Z.size else np.zeros(0, dtype=complex)
    return ZeroDynamics(eigenvalues=_sorted(ev), relative_degree=r, matrix=Z, basis=E1t, method=method)


# ---------------------------------------------------------------------------- closed loop
@dataclass(frozen=True, eq=False)
class ClosedLoop(Summarized):
    """The linearization under the output feedback of eq. (33).

    Attributes
    ----------
    A : ndarray, shape (2n, 2n)
        Closed-loop matrix ``A + B K``.
    K : ndarray, shape (m, 2n)
        State gain of the linear feedback, ``omega = K xi`` (eq. 33).
    gamma : ndarray, shape (m, m)
        Gamma_fb at the equilibrium.
    P : ndarray, shape (m, m)
        ``I + Gamma Ups_2 C A B`` (eq. 33).
    eigenvalues : ndarray, shape (2n,)
        Closed-loop eigenvalues [1/s], by decreasing real part.
    stiffness : ndarray, shape (m, n)
        Torque-equivalent ``d tau_fb / dq`` at the equilibrium [N m/rad] (Proposition 1): the
        q-block of K, times the actuated springs' stiffness for a motor-equilibrium input.
    feedback : Feedback
        The feedback analysed.
    stable : bool
        Property: every closed-loop eigenvalue has a negative real part.
    """

    A: np.ndarray
    K: np.ndarray
    gamma: np.ndarray
    P: np.ndarray
    eigenvalues: np.ndarray
    stiffness: np.ndarray
    feedback: Feedback

    @property
    def margin(self) -> float:
        """Stability margin -max Re(eig) [1/s]; positive when the equilibrium is asymptotically stable."""
        return _margin(self.eigenvalues)

    @property
    def stable(self) -> bool:
        """True when every closed-loop eigenvalue has a negative real part."""
        return bool(self.margin > STABILITY_TOL)

    @property
    def stiffness_norm(self) -> float:
        """``|S d tau_fb/dq|`` (infinity norm) [N m/rad]: the stiffness change ``|K' - K|`` of eq. (5)."""
        return _inf_norm(self.stiffness)

    @property
    def rho_fb(self) -> float:
        """``|P^{-1}|`` at the equilibrium: the feedback part of condition (9) for a perfect model."""
        return _inf_norm(np.linalg.inv(self.P))

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the attributes and of the margin, stiffness norm, rho_fb and verdict.

        Returns
        -------
        dict
            Matrices as nested lists, ``eigenvalues`` as ``[[re, im], ...]``, ``feedback`` as
            ``{gains, gamma, scale, mode, bandwidth}``, ``stable`` (bool).
        """
        return dict(
            eigenvalues=_pairs(self.eigenvalues),
            stable=self.stable,
            margin=_num(self.margin),
            stiffness_norm=_num(self.stiffness_norm),
            rho_fb=_num(self.rho_fb),
            feedback=self.feedback.to_dict(),
            A=_floats(self.A),
            K=_floats(self.K),
            gamma=_floats(self.gamma),
            P=_floats(self.P),
            stiffness=_floats(self.stiffness),
        )

    def summary(self) -> str:
        """The feedback, the closed-loop eigenvalues, the stiffness change and ``|P^-1|``, one item per line.

        Returns
        -------
        str
        """
        fb = self.feedback
        return "\n".join(
            [
                f"Closed loop under the feedback Ups = {_fmt_gains(fb.gains)}, {_gamma_text(self)} (eq. 33): "
                f"eigenvalues {_fmt_evs(self.eigenvalues)} -> {'stable' if self.stable else 'unstable'} "
                f"(margin {self.margin:.3g} 1/s)",
                f"stiffness change |S d tau_fb/dq| = {self.stiffness_norm:.3g} N m/rad (Proposition 1); "
                f"|P^-1| = {self.rho_fb:.3g} (feedback part of condition 9)",
            ]
        )

    def plot(self, *, ax=None, **kw):
        """Draw the closed-loop eigenvalues in the complex plane.

        Parameters
        ----------
        ax : Axes, optional
            Draw into these axes instead of a new figure.
        **kw
            Passed to :func:`compliant_ilc.plots.plot_eigenvalues`.

        Returns
        -------
        Figure
        """
        kw.setdefault("title", "Closed-loop eigenvalues (eq. 33)")
        return plots.plot_eigenvalues({"closed loop": self.eigenvalues}, ax=ax, **kw)


def _gamma_text(cl: ClosedLoop) -> str:
    """``"Gamma = D^-1"``, ``"Gamma = -0.5 D^-1"`` or ``"constant Gamma = [[...]]"``."""
    fb = cl.feedback
    if isinstance(fb.gamma, str):
        return "Gamma = " + ("D^-1" if fb.scale == 1.0 else f"{fb.scale:.4g} D^-1")
    return f"constant Gamma = {np.array2string(cl.gamma, precision=4)}"


def _as_feedback(feedback, fb_gains=None) -> Feedback:
    if feedback is None:
        return Feedback(gains=(200.0, 40.0, 1.0) if fb_gains is None else fb_gains)
    if not isinstance(feedback, Feedback):
        raise ValueError(f"feedback must be a Feedback, got {type(feedback).__name__}")
    return feedback


def feedback_gamma(lin: Linearization, feedback: Feedback, *, nominal: ArmParams | None = None) -> np.ndarray:
    """Gamma_fb (m, m) at the equilibrium: ``scale * D_nom^{-1}`` (Theorem 2) or the constant gamma.

    ``D_nom`` is the nominal model's decoupling matrix at ``(q_bar, u_bar)`` (the plant's
    equilibrium), as the simulator evaluates it; without a nominal model it is ``C A B``.
    """
    m = lin.m
    if not isinstance(feedback.gamma, str):
        return feedback.gamma_matrix(m)
    if nominal is None:
        D = lin.decoupling
    else:
        _check_arm(nominal, "nominal")
        if nominal.n != lin.n or nominal.m != m or nominal.input != lin.input_kind:
            raise ValueError("nominal must have the same joints, actuation and input kind as the plant")
        D = lin.C1 @ np.linalg.solve(nominal.mass_matrix(lin.q_bar), _input_jacobian(nominal, lin.q_bar, lin.u_bar))
    scale = np.linalg.norm(lin.C1) * np.linalg.norm(np.linalg.solve(lin.mass_matrix, lin.input_matrix))
    if np.linalg.svd(D, compute_uv=False).min() <= 1e-9 * scale:
        raise ValueError(
            f"feedback: the decoupling matrix D = {np.array2string(D, precision=4)} is singular "
            f"at the equilibrium, so Gamma = D^-1 does not exist (Assumption A2 fails)"
        )
    return feedback.scale * np.linalg.inv(D)


def closed_loop(
    lin: Linearization, feedback: Feedback | None = None, *, nominal: ArmParams | None = None
) -> ClosedLoop:
    """Close the loop of the linearization with the output feedback of the paper's form (eq. 33).

    Parameters
    ----------
    lin : Linearization
        The plant's linearization.
    feedback : Feedback, optional
        Gains ``(Ups_0, Ups_1, Ups_2)`` and Gamma (``"dinv"`` times ``scale``, or a constant);
        default ``Feedback()`` = Theorem 2 with Table I's (200, 40, 1).
    nominal : ArmParams, optional
        The controller's model for Gamma = D^{-1}; default the plant.

    Returns
    -------
    ClosedLoop

    Raises
    ------
    ValueError
        If Gamma = D^{-1} does not exist or ``P`` is singular.

    Notes
    -----
    With ``y^(i) = C A^i xi`` for i < 2 and ``y'' = C A^2 xi + C A B omega``, the law
    ``omega = -Gamma (Ups_0 C xi + Ups_1 C A xi + Ups_2 y'')`` is implicit in omega; solved,

    .. math:: \\omega = -P^{-1} \\Gamma \\sum_{i=0}^{2} \\Upsilon_i C A^i \\xi,\\qquad
              P = I + \\Gamma \\Upsilon_2 C A B \\qquad (33)

    (``C A B = D`` at the equilibrium). The state dependence of Gamma(x) = D^{-1}(x) does not
    enter: it multiplies an error that vanishes at the equilibrium. This is the "model" mode
    law; the measured-mode filter and its delay are not part of this linear analysis.
    """
    feedback = _as_feedback(feedback)
    A, B, C = lin.A, lin.B, lin.C
    m = lin.m
    U0, U1, U2 = feedback.gains
    G = feedback_gamma(lin, feedback, nominal=nominal)
    P = np.eye(m) + U2 * G @ (C @ A @ B)
    if np.linalg.matrix_rank(P) < m or np.linalg.cond(P) > 1e12:
        raise ValueError(
            f"feedback: P = I + Gamma Ups_2 D = {np.array2string(P, precision=4)} is singular, so "
            f"the implicit feedback (eq. 33) has no unique solution"
        )
    K = -np.linalg.solve(P, G @ (U0 * C + U1 * C @ A + U2 * C @ A @ A))
    Acl = A + B @ K
    return ClosedLoop(
        A=Acl,
        K=K,
        gamma=G,
        P=P,
        eigenvalues=_sorted(np.linalg.eigvals(Acl)),
        stiffness=torque_equivalent(lin, K[:, : lin.n]),
        feedback=feedback,
    )


def torque_equivalent(lin: Linearization, du_dq: np.ndarray) -> np.ndarray:
    """Turn ``d u_fb / dq`` (m, n) into ``d tau_fb / dq`` [N m/rad] (Proposition 1).

    For torque input they are equal; for a motor-equilibrium input a change du of theta_e adds
    ``sigma_a(q_a - u) du`` to the actuated joint's torque.
    """
    scale = np.sum(lin.input_matrix, axis=0)  # one nonzero entry per column
    return scale[:, None] * np.asarray(du_dq, dtype=float)


# ---------------------------------------------------------------------------------------------
# the sampled closed loop at the upright, as the trials run it


def _upright_poles(loop: SampledLoop) -> np.ndarray:
    """Continuous-equivalent closed-loop poles ln(lambda)/dt of the sampled loop at the upright."""
    lam = np.linalg.eigvals(loop.equilibrium_step_matrix())
    with np.errstate(divide="ignore"):
        return np.log(lam.astype(complex)) / loop.dt


def closed_loop_upright_poles(
    plant: ArmParams, C, feedback: Feedback | None, *, nominal: ArmParams | None = None, dt: float = 1e-3
) -> np.ndarray:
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
    return _upright_poles(SampledLoop(plant, nominal, np.atleast_2d(np.asarray(C, float)), feedback, dt))


def upright_zeros(arm: ArmParams, C) -> np.ndarray:
    """Transmission zeros [1/s] of y = C q linearized at the upright (open loop), largest real part first.

    The finite generalized eigenvalues of the Rosenbrock pencil of the analytic linearization
    (:func:`zero_dynamics` with ``method="pencil"``). A zero with
    positive real part makes the output non-minimum phase (Assumption A6 fails).
    """
    z = zero_dynamics(linearize(arm, output=np.atleast_2d(np.asarray(C, dtype=float))), method="pencil").eigenvalues
    return z[np.argsort(-z.real)]
