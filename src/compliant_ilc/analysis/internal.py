"""The motion that perfect tracking of an output leaves: the internal dynamics along the reference.

With ``y = C q`` held exactly on ``y_d(t)``, the arm has ``n - m`` degrees of freedom left, and
their motion is fixed by the reference and the initial state alone (the zero dynamics of eq. 30,
here nonlinear and along the whole reference, not linearized at the upright). No learning of
that output can change it: a learning law that drives the tracking error to zero ends the trial
in the state computed here (on the arm alone: a laboratory's friction, servo and sampling are
not in it). :func:`ideal_tracking` integrates it, and gives the input that
produces it, so a user can tell, before any trial, whether an output can end a swing-up at rest.

The equations: eq. (1) with the actuated joints' spring torques ``w`` as the unknowns,

    M(q) q'' + C(q, q') q' + G(q) + F q' + T_p(q) = S w,      C q'' = y_d'',

(``T_p`` the springs of the passive joints), solved for ``(q'', w)`` at every RK4 stage; the
input is the torque ``w + T_a(q_a)`` (torque input: the motor also holds its joint's spring) or
the motor position ``theta_e = q_a - T_a^-1(-w)`` that makes the actuated springs give ``w``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import finite_float, real_array
from ..model import dynamics as _dyn
from ..model import elastic as _el
from ..model.params import ArmParams
from ._results import Summarized, _floats, _num
from .linear import _check_arm

__all__ = ["IdealTracking", "ideal_tracking"]


@dataclass(frozen=True)
class IdealTracking(Summarized):
    """The motion of an arm whose output follows its reference exactly (:func:`ideal_tracking`).

    Attributes
    ----------
    t : ndarray, shape (K,)
        Sample times [s].
    q, qd : ndarray, shape (K, n)
        Joint positions [rad] and velocities [rad/s].
    u : ndarray, shape (K, m)
        The input that gives it: torque [N m], or theta_e [rad] for a motor-equilibrium input.
    tf : float
        End of the transition [s]; the end state is read at the last sample.
    end_q : float
        ``max |q - q_up|`` at the last sample [rad].
    end_qd : float
        ``max |qd|`` at the last sample [rad/s].
    ok : bool
        The integration reached the last sample with a finite state (and, for theta_e input,
        every torque was one the actuated springs can give).
    message : str
        Why not, when ``ok`` is False.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    tf: float
    end_q: float
    end_qd: float
    ok: bool
    message: str = ""

    def summary(self) -> str:
        """One sentence: where perfect tracking leaves the arm."""
        if not self.ok:
            return f"Perfect tracking of the output cannot be followed to the end: {self.message}."
        return (
            f"Perfect tracking of the output leaves the arm, at t = {self.t[-1]:g} s, "
            f"{self.end_q:.3g} rad from the upright (max over the joints) and moving at {self.end_qd:.3g} rad/s: "
            "a learning that drives this output's error to zero ends there."
        )

    def to_dict(self) -> dict:
        """JSON-ready: ``end_q`` [rad], ``end_qd`` [rad/s], ``ok``, ``message``, ``tf`` [s] and the
        end state ``q_end``, ``qd_end``."""
        return dict(
            ok=bool(self.ok),
            message=self.message,
            tf=float(self.tf),
            end_q=_num(self.end_q),
            end_qd=_num(self.end_qd),
            q_end=_floats(self.q[-1]),
            qd_end=_floats(self.qd[-1]),
        )


class _Constrained:
    """The constrained dynamics of ``p`` with ``C q'' = ydd``: what does not depend on the state, once."""

    def __init__(self, p: ArmParams, C: np.ndarray):
        n, m = p.n, p.m
        self.p, self.n = p, n
        coeff, kappa = p.elastic_coefficients
        self.passive = np.ones(n, dtype=bool)
        self.passive[list(p.actuated)] = False
        self.cp, self.kp = coeff[self.passive], kappa[self.passive]
        self.damping = np.asarray(p.damping, dtype=float)
        self.A = np.zeros((n + m, n + m))  # [[M(q), -S], [C, 0]]; M is filled per call
        self.A[:n, n:] = -p.S
        self.A[n:, :n] = C
        self.rhs = np.zeros(n + m)

    def accel(self, q: np.ndarray, qd: np.ndarray, ydd: np.ndarray):
        """(q'', w) at (q, qd)."""
        p, n = self.p, self.n
        rest = _dyn.coriolis(p, q, qd) + _dyn.gravity_torque(p, q) + self.damping * qd
        rest[self.passive] += _el.elastic_torque(q[self.passive], self.cp, self.kp)
        self.A[:n, :n] = _dyn.mass_matrix(p, q)
        self.rhs[:n], self.rhs[n:] = -rest, ydd
        sol = np.linalg.solve(self.A, self.rhs)
        return sol[:n], sol[n:]


def _input(p: ArmParams, q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The input that makes ``w`` the actuated joints' torque beside the rest of eq. (1): the torque
    ``u = w + T_a(q_a)`` (the motor also holds the spring), or theta_e with ``-T_a(q_a - theta_e) = w``."""
    a = list(p.actuated)
    coeff, kappa = p.elastic_coefficients
    if p.input == "torque":
        return w + _el.elastic_torque(q[a], coeff[a], kappa[a])
    return q[a] - _el.elastic_deflection(-w, coeff[a], kappa[a])


def ideal_tracking(arm: ArmParams, C, yd, *, dt: float, tf: float | None = None, q0=None, qd0=None) -> IdealTracking:
    """Integrate the arm with its output ``C q`` held on the reference ``yd`` (the internal motion).

    Parameters
    ----------
    arm : ArmParams
        The arm (a plant, a nominal model or its qbMove twin).
    C : array_like, shape (m, n)
        Output matrix; ``C S`` must be invertible (the output's relative degree is two).
    yd : ndarray, shape (K, 3, m)
        Reference and its first two derivatives at the samples.
    dt : float
        Sample time and RK4 step [s].
    tf : float, optional
        End of the transition [s] (reported; default the last sample).
    q0, qd0 : array_like, shape (n,), optional
        Initial state; default hanging at rest. ``C q0`` and ``C qd0`` should match ``yd[0]``.

    Returns
    -------
    IdealTracking

    Raises
    ------
    ValueError
        For a bad argument, or an output whose ``C S`` is singular.
    """
    arm = _check_arm(arm)
    n, m = arm.n, arm.m
    C = real_array("C", np.atleast_2d(np.asarray(C, dtype=float)), shape=(m, n))
    yd = real_array("yd", yd)
    if yd.ndim != 3 or yd.shape[1] != 3 or yd.shape[2] != m or yd.shape[0] < 2:
        raise ValueError(f"yd must have shape (K >= 2, 3, {m}), got {yd.shape}")
    dt = finite_float("dt", dt, positive=True)
    if abs(np.linalg.det(C @ arm.S)) < 1e-12:
        raise ValueError("C S is singular: the output does not have relative degree two from the input")
    K = yd.shape[0]
    tf = (K - 1) * dt if tf is None else finite_float("tf", tf, positive=True)
    q = np.zeros(n) if q0 is None else real_array("q0", np.ravel(q0), shape=(n,)).copy()
    qd = np.zeros(n) if qd0 is None else real_array("qd0", np.ravel(qd0), shape=(n,)).copy()
    Q, QD, U = np.full((K, n), np.nan), np.full((K, n), np.nan), np.full((K, m), np.nan)
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging motion is reported, not warned about
        ok, msg = _integrate(arm, C, yd, dt, q, qd, Q, QD, U)
    t = np.arange(K) * dt
    end_q = float(np.max(np.abs(Q[-1] - arm.upright()))) if ok else np.nan
    end_qd = float(np.max(np.abs(QD[-1]))) if ok else np.nan
    return IdealTracking(t=t, q=Q, qd=QD, u=U, tf=float(tf), end_q=end_q, end_qd=end_qd, ok=ok, message=msg)


#: Rate [1/s] at which the integration pulls C q back onto y_d (Baumgarte's stabilization of the
#: constraint: without it the RK4 error of C q drifts; with it, it decays at this rate).
_PULL = 50.0


def _integrate(arm, C, yd, dt, q, qd, Q, QD, U) -> tuple[bool, str]:
    """RK4 of the constrained dynamics, filling Q, QD, U sample by sample; (ok, why not).

    The constraint acceleration is ``y_d'' + 2 a (y_d' - C q') + a^2 (y_d - C q)`` with
    ``a = _PULL``; the reference between samples is the mean of its neighbours (RK4's half step).
    """
    K = yd.shape[0]
    mids = 0.5 * (yd[:-1] + yd[1:])
    dyn = _Constrained(arm, C)

    def acc(q, qd, r):
        return dyn.accel(q, qd, r[2] + 2 * _PULL * (r[1] - C @ qd) + _PULL**2 * (r[0] - C @ q))

    for k in range(K):
        Q[k], QD[k] = q, qd
        a1, w = acc(q, qd, yd[k])
        U[k] = _input(arm, q, w)
        if not np.all(np.isfinite(U[k])):
            return False, f"at t = {k * dt:g} s the actuated springs cannot give the torque {w.tolist()} N m"
        if k == K - 1:
            break
        k1q, k1v = qd, a1
        k2q, k2v = qd + 0.5 * dt * k1v, acc(q + 0.5 * dt * k1q, qd + 0.5 * dt * k1v, mids[k])[0]
        k3q, k3v = qd + 0.5 * dt * k2v, acc(q + 0.5 * dt * k2q, qd + 0.5 * dt * k2v, mids[k])[0]
        k4q, k4v = qd + dt * k3v, acc(q + dt * k3q, qd + dt * k3v, yd[k + 1])[0]
        q = q + dt / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
        qd = qd + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))) or np.max(np.abs(q)) > 100.0:
            return False, f"the internal motion left the bounds at t = {(k + 1) * dt:g} s"
    return True, ""
