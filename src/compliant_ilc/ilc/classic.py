"""Classic ILC laws, the baselines every ILC user compares against, behind the learner contract.

Four registered laws (:func:`~compliant_ilc.ilc.base.register`), each learning the feedforward
of the chosen output ``y = C q`` following ``y_d`` (the same task as the paper's law), with
``e_j = y_d - y_j`` the error of trial j from the measured positions:

``p-type``
    Arimoto's P-type law with a learning-step lead and a zero-phase Q filter (the heuristic ILC
    of IterativeLearningControl2.jl, Simulink's ILC block):
    ``u_ff,j+1(t) = Q[u_j(t) + k_p Dbar^{-1} e_j(t + delta)]``.
``pd-type``
    Arimoto's PD-type law: ``u_ff,j+1(t) = Q[u_j(t) + Dbar^{-1} (k_p e_j + k_d e'_j)(t + delta)]``.
``gradient``
    Steepest-descent lifted ILC: ``u_ff,j+1 = Q[u_ff,j + gamma G_j^T e_j]``, with ``G_j`` the lifted
    sampled closed loop of the nominal model (feedforward to output, the in-trial feedback
    included) linearized along trial j, and ``gamma = step / ||G_j||_2^2``.
``inversion``
    Regularized lifted model inversion with a Q filter:
    ``u_ff,j+1 = Q[u_ff,j + (G_j^T G_j + lambda I)^{-1} G_j^T e_j]``,
    ``lambda = regularization ||G_j||_2^2``.

By default (``base="applied"``) the lifted laws step from the whole input ``u_j`` with
the error the lifted model predicts for it, ``e_j - G_j u_fb,j``, in place of ``u_ff,j`` and
``e_j``: the same step on the linear model, but the learned input keeps the feedback's share
where G barely reaches (the end of the trial). ``u_j`` is the record's ``u``: the command the
controller sent (feedforward plus feedback), not a servo's output (``record.u_applied``).

``Dbar = C M^{-1}(0) S`` is the nominal decoupling matrix at the straight configuration (the
relative-degree-two "high-frequency gain" of the output, eq. 38 with C for the tip's row), which makes the P- and
PD-type gains dimensionless in the plant's scale ([1/s^2] and [1/s]) and gives them the sign
the learning needs. ``u_j`` is the whole input applied in trial j, as in the paper's eq. (7)
(``base="feedforward"`` uses the feedforward alone). G's products ``G du`` and ``G^T e`` are
the forward and the adjoint recursions of the Jacobians of the compiled closed-loop sample
(:class:`~compliant_ilc.simulate.sensitivity.SampledLoop`), never a K x K matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np
import scipy.sparse.linalg

# scipy.signal is imported where it is used: importing it (with scipy.stats) takes about
# a second, which a run whose law filters nothing would spend for nothing
from .._checks import choice, finite_float, positive_int
from .._jit import cache_kernels
from ..model.kernels import decoupling_many, pack
from ..model.params import ArmParams
from ..simulate.record import Record, as_record
from ..simulate.sensitivity import SampledLoop
from ..simulate.trial import filtered_reference
from ..system.feedback import Feedback
from . import _state
from ._feedback_choice import choose_feedback
from .base import Problem, Setup, q_filter_corner, register
from .lifted import clip_input
from .norm_optimal import FEEDBACK_CHOICES, NormOptimalOptions
from .paper import smoothed_derivatives

__all__ = [
    "ClassicLearner",
    "GradientOptions",
    "InversionOptions",
    "LiftedLoop",
    "PDTypeOptions",
    "PTypeOptions",
    "zero_phase_lowpass",
]

_JIT: dict[str, Any] = dict(cache=cache_kernels(), nogil=True)
BASES = ("applied", "feedforward")


# ---------------------------------------------------------------------------------------------
# pieces


def zero_phase_lowpass(x: np.ndarray, cutoff: float | None, dt: float) -> np.ndarray:
    """The Q filter: a 2nd-order Butterworth low-pass run forward and backward (zero phase).

    Parameters
    ----------
    x : ndarray, shape (K, m)
        Signal along axis 0 (time).
    cutoff : float or None
        Corner frequency [Hz]; None returns a copy of ``x``.
    dt : float
        Sample time [s].

    Returns
    -------
    ndarray, shape (K, m)

    Notes
    -----
    ``scipy.signal.filtfilt`` with odd padding over three time constants of the corner: the
    magnitude is ``|Q(j w)|^2`` of the Butterworth filter and the phase is zero, so the learned
    input is not delayed by its filter (the usual robustness filter of ILC practice).
    """
    x = np.asarray(x, dtype=float)
    if cutoff is None:
        return x.copy()
    import scipy.signal  # where it is used (see the module's imports)

    b, a = scipy.signal.butter(2, cutoff, fs=1.0 / dt)
    K = x.shape[0]
    return scipy.signal.filtfilt(b, a, x, axis=0, padtype="odd", padlen=min(K - 1, 3 * int(1.0 / (cutoff * dt))))


def straight_decoupling(nominal: ArmParams, C: np.ndarray) -> np.ndarray:
    """``Dbar = C M^{-1}(0) S`` of the nominal model at the straight configuration, shape (m, m)."""
    m = nominal.m
    D = np.empty((1, C.shape[0], m))
    ok = decoupling_many(
        np.zeros((1, nominal.n)), np.zeros((1, m)), np.ascontiguousarray(C, dtype=float), pack(nominal), D
    )
    if not ok:
        raise ValueError("the nominal mass matrix is not positive definite at the straight configuration")
    return D[0]


@nb.njit(**_JIT)
def _forward(F, G, Cx, du, dy):
    """``dy = G_lifted du``: ``x_0 = 0``, ``x_{k+1} = F_k x_k + G_k du_k``, ``dy_k = Cx x_k``."""
    K = du.shape[0]
    nx = F.shape[1]
    m = du.shape[1]
    p = Cx.shape[0]
    x = np.zeros(nx)
    xn = np.empty(nx)
    for r in range(p):
        dy[0, r] = 0.0
    for k in range(K - 1):
        for i in range(nx):
            v = 0.0
            for j in range(nx):
                v += F[k, i, j] * x[j]
            for j in range(m):
                v += G[k, i, j] * du[k, j]
            xn[i] = v
        for i in range(nx):
            x[i] = xn[i]
        for r in range(p):
            v = 0.0
            for i in range(nx):
                v += Cx[r, i] * x[i]
            dy[k + 1, r] = v


@nb.njit(**_JIT)
def _adjoint(F, G, Cx, e, g):
    """``g = G_lifted^T e`` by the adjoint recursion.

    ``lam_{K-1} = Cx^T e_{K-1}``, ``lam_k = Cx^T e_k + F_k^T lam_{k+1}``, ``g_k = G_k^T lam_{k+1}``.
    """
    K = e.shape[0]
    nx = F.shape[1]
    m = g.shape[1]
    p = Cx.shape[0]
    lam = np.zeros(nx)
    ln = np.empty(nx)
    for j in range(m):
        g[K - 1, j] = 0.0
    for i in range(nx):
        v = 0.0
        for r in range(p):
            v += Cx[r, i] * e[K - 1, r]
        lam[i] = v
    for kk in range(K - 1):
        k = K - 2 - kk
        for j in range(m):
            v = 0.0
            for i in range(nx):
                v += G[k, i, j] * lam[i]
            g[k, j] = v
        if k == 0:
            break
        for i in range(nx):
            v = 0.0
            for r in range(p):
                v += Cx[r, i] * e[k, r]
            for l in range(nx):
                v += F[k, l, i] * lam[l]
            ln[i] = v
        for i in range(nx):
            lam[i] = ln[i]


#: Samples at the end of a trial whose input the lifted output barely sees (relative degree 2:
#: u_{K-1} acts after the last sample, u_{K-2} only through one sample's second-order term).
_TAIL = 2


def _hold_tail(du: np.ndarray) -> np.ndarray:
    """``du`` with its last samples held at the value before them (they are not learned otherwise)."""
    du = du.copy()
    du[-_TAIL:] = du[-_TAIL - 1]
    return du


class LiftedLoop:
    """The lifted sampled closed loop of the nominal model along one trial: feedforward to output.

    ``dy = G du`` with ``du`` (K, m) a feedforward change and ``dy`` (K, m) the output change,
    from the Jacobians ``F_k = dx_{k+1}/dx_k``, ``G_k = dx_{k+1}/du_ff,k`` of the compiled
    closed-loop sample (:meth:`SampledLoop.linearize`; the in-trial feedback, and in measured
    mode its filter, are part of the loop). :attr:`operator` is the
    ``scipy.sparse.linalg.LinearOperator`` of G on flattened arrays (``matvec``: forward
    recursion, ``rmatvec``: adjoint recursion, O(K nx^2) each).

    Parameters
    ----------
    F : ndarray, shape (K - 1, nx, nx)
    G : ndarray, shape (K - 1, nx, m)
    C : ndarray, shape (m, n)
        Output matrix; the output reads the first n state entries (the joint angles).
    """

    def __init__(self, F: np.ndarray, G: np.ndarray, C: np.ndarray):
        self.F = np.ascontiguousarray(F)
        self.G = np.ascontiguousarray(G)
        m, n = C.shape
        nx = self.F.shape[1]
        self.Cx = np.zeros((m, nx))
        self.Cx[:, :n] = C
        self.K = self.F.shape[0] + 1
        self.m = self.G.shape[2]
        size = self.K * self.m
        self.operator = scipy.sparse.linalg.LinearOperator(
            (self.K * m, size), matvec=self._mv, rmatvec=self._rmv, dtype=float
        )
        self._norm: float | None = None

    def apply(self, du: np.ndarray) -> np.ndarray:
        """``G du``: the output change (K, m) of a feedforward change ``du`` (K, m)."""
        dy = np.empty((self.K, self.Cx.shape[0]))
        _forward(self.F, self.G, self.Cx, np.ascontiguousarray(du, dtype=float), dy)
        return dy

    def adjoint(self, e: np.ndarray) -> np.ndarray:
        """``G^T e`` (K, m) of an output-space signal ``e`` (K, m)."""
        g = np.empty((self.K, self.m))
        _adjoint(self.F, self.G, self.Cx, np.ascontiguousarray(e, dtype=float), g)
        return g

    def _mv(self, v):
        return self.apply(np.reshape(v, (self.K, self.m))).ravel()

    def _rmv(self, v):
        return self.adjoint(np.reshape(v, (self.K, self.Cx.shape[0]))).ravel()

    def norm(self) -> float:
        """``||G||_2``, the largest singular value (ARPACK, ``scipy.sparse.linalg.svds``)."""
        if self._norm is None:
            v0 = np.ones(min(self.operator.shape))
            s = scipy.sparse.linalg.svds(self.operator, k=1, return_singular_vectors=False, v0=v0, tol=1e-3)
            self._norm = float(s[0])
        return self._norm


# ---------------------------------------------------------------------------------------------
# options


def _check_feedback(opts) -> None:
    if not isinstance(opts.feedback, Feedback):
        choice("feedback", opts.feedback, FEEDBACK_CHOICES)


def _check_q_filter(opts) -> None:
    object.__setattr__(opts, "q_filter", q_filter_corner(opts.q_filter))


@dataclass(frozen=True)
class PTypeOptions:
    """Options of the P-type law (``method="p-type"``; keywords of :func:`compliant_ilc.swing_up`).

    Parameters
    ----------
    kp : float
        Learning gain on the error [1/s^2], positive: ``L = kp Dbar^{-1}``.
    lead : float
        Learning-step lead delta [s]: the update at t uses the error at t + delta (the phase
        lead a relative-degree-two loop needs).
    q_filter : float or None
        Corner [Hz] of the zero-phase Q filter (``zero_phase_lowpass``); None or 0: no filter.
    base : {"applied", "feedforward"}
        What the update adds to: the whole input of the last trial as commanded (eq. 7's ``u_j``,
        the record's ``u``; the feedback's share is learned into the feedforward) or its
        feedforward part.
    feedback : {"auto", "stabilizing", "paper", "none"} or Feedback
        In-trial feedback, as for the norm-optimal method: ``"auto"`` is Theorem 2's for a
        minimum-phase output and the designed stabilizing one otherwise.
    """

    kp: float = 20.0
    lead: float = 0.01
    q_filter: float | None = 5.0
    base: str = "applied"
    feedback: object = "auto"

    def __post_init__(self):
        object.__setattr__(self, "kp", finite_float("kp", self.kp, positive=True))
        object.__setattr__(self, "lead", finite_float("lead", self.lead, nonnegative=True))
        _check_q_filter(self)
        choice("base", self.base, BASES)
        _check_feedback(self)


@dataclass(frozen=True)
class PDTypeOptions:
    """Options of the PD-type law (``method="pd-type"``; keywords of :func:`compliant_ilc.swing_up`).

    Parameters
    ----------
    kp : float
        Learning gain on the error [1/s^2]: ``L_p = kp Dbar^{-1}``.
    kd : float
        Learning gain on the error's derivative [1/s]: ``L_d = kd Dbar^{-1}`` (the derivative is
        the zero-phase Savitzky-Golay estimate of the measured output's).
    lead, q_filter, base, feedback
        As for :class:`PTypeOptions`.
    """

    kp: float = 20.0
    kd: float = 4.0
    lead: float = 0.01
    q_filter: float | None = 5.0
    base: str = "applied"
    feedback: object = "auto"

    def __post_init__(self):
        object.__setattr__(self, "kp", finite_float("kp", self.kp, nonnegative=True))
        object.__setattr__(self, "kd", finite_float("kd", self.kd, nonnegative=True))
        if self.kp == 0.0 and self.kd == 0.0:
            raise ValueError("kp and kd must not both be 0 (the update would learn nothing)")
        object.__setattr__(self, "lead", finite_float("lead", self.lead, nonnegative=True))
        _check_q_filter(self)
        choice("base", self.base, BASES)
        _check_feedback(self)


@dataclass(frozen=True)
class GradientOptions:
    """Options of steepest-descent lifted ILC (``method="gradient"``).

    Parameters
    ----------
    step : float
        ``gamma = step / ||G||_2^2``, in (0, 2): on the exact linear model every step then
        decreases ``||e||^2`` (``e_{j+1} = (I - gamma G G^T) e_j`` and ``0 < gamma ||G||^2 < 2``);
        1 is the step that removes the error along G's largest singular direction in one trial.
    q_filter : float or None
        Corner [Hz] of the zero-phase Q filter applied to the new feedforward; None or 0: none (the
        monotone decrease above holds without it).
    base : {"applied", "feedforward"}
        What the step adds to (see :class:`PTypeOptions`); with ``"applied"`` the step is taken
        on the error the lifted model predicts for the whole input ``u_j`` as feedforward,
        ``e_j - G u_fb,j``, so that the learned input keeps the feedback's share, also at the
        end of the trial where G's columns are small.
    feedback : {"auto", "stabilizing", "paper", "none"} or Feedback
        In-trial feedback (see :class:`PTypeOptions`).
    fd_step : float
        Central-difference step of the linearization.
    """

    step: float = 1.0
    q_filter: float | None = 5.0
    base: str = "applied"
    feedback: object = "auto"
    fd_step: float = 1e-6

    def __post_init__(self):
        object.__setattr__(self, "step", finite_float("step", self.step, positive=True))
        if self.step >= 2.0:
            raise ValueError(f"step must be in (0, 2), got {self.step!r}")
        choice("base", self.base, BASES)
        _check_q_filter(self)
        object.__setattr__(self, "fd_step", finite_float("fd_step", self.fd_step, positive=True))
        _check_feedback(self)


@dataclass(frozen=True)
class InversionOptions:
    """Options of regularized lifted model inversion (``method="inversion"``).

    Parameters
    ----------
    regularization : float
        ``lambda / ||G||_2^2`` of the Tikhonov term: the correction solves
        ``min ||G du - e||^2 + lambda ||du||^2`` (``scipy.sparse.linalg.lsqr`` with damping).
    q_filter : float or None
        Corner [Hz] of the zero-phase Q filter applied to the new feedforward; None or 0: none.
    max_iter : int
        Iterations of LSQR per update.
    feedback, fd_step
        As for :class:`GradientOptions`.
    """

    regularization: float = 1e-4
    q_filter: float | None = 5.0
    max_iter: int = 300
    base: str = "applied"
    feedback: object = "auto"
    fd_step: float = 1e-6

    def __post_init__(self):
        object.__setattr__(self, "regularization", finite_float("regularization", self.regularization, positive=True))
        _check_q_filter(self)
        object.__setattr__(self, "max_iter", positive_int("max_iter", self.max_iter))
        choice("base", self.base, BASES)
        object.__setattr__(self, "fd_step", finite_float("fd_step", self.fd_step, positive=True))
        _check_feedback(self)


_LAWS = {PTypeOptions: "p-type", PDTypeOptions: "pd-type", GradientOptions: "gradient", InversionOptions: "inversion"}

# ---------------------------------------------------------------------------------------------
# learner


class ClassicLearner:
    """Between-trial update of one of the classic laws (see the module); the law follows the options' type.

    Parameters
    ----------
    nominal : ArmParams
        The controller's model (Dbar, and the lifted loop of the gradient and inversion laws).
    C : ndarray, shape (m, n)
        Output matrix.
    yd : ndarray, shape (K, 3, m)
        Reference and derivatives at the samples.
    dt : float
        Sample time [s].
    u0 : ndarray, shape (K, m)
        Initial feedforward.
    options : PTypeOptions, PDTypeOptions, GradientOptions or InversionOptions
    feedback : Feedback or None
        The in-trial feedback the trials run with (part of the lifted loop).
    input_limits : (float, float, float), optional
        ``(lo, hi, rate)``: range [u] and rate [u/s] of the input (a servo's, from the
        laboratory); every feedforward is projected onto them (``lifted.clip_input``).

    Attributes
    ----------
    law : str
        The registered name of the law.
    iteration : int
        Trials learned from.
    history : list of dict
        Per update: ``error`` (``||e_j||`` over the trial, rad), and for the lifted laws
        ``norm_G`` and ``step`` (RMS of the feedforward change).
    clipped : list of float
        With ``input_limits``: per feedforward, the fraction of its samples that had to be moved.
    """

    def __init__(
        self,
        nominal: ArmParams,
        C,
        yd,
        dt,
        u0,
        options,
        feedback: Feedback | None = None,
        *,
        input_limits: tuple[float, float, float] | None = None,
    ):
        if type(options) not in _LAWS:
            raise TypeError(
                f"options must be one of {', '.join(c.__name__ for c in _LAWS)}, got {type(options).__name__}"
            )
        if not isinstance(nominal, ArmParams):
            raise ValueError(f"nominal must be an ArmParams, got {type(nominal).__name__}")
        if feedback is not None and not isinstance(feedback, Feedback):
            raise ValueError(f"feedback must be a Feedback or None, got {type(feedback).__name__}")
        self.options = options
        self.law = _LAWS[type(options)]
        self.nominal = nominal
        self.C = np.ascontiguousarray(np.atleast_2d(np.asarray(C, dtype=float)))
        self.yd = np.asarray(yd, dtype=float)
        self.dt = finite_float("dt", dt, positive=True)
        K, m = self.yd.shape[0], nominal.m
        if self.yd.ndim != 3 or self.yd.shape[1:] != (3, m):
            raise ValueError(f"yd must have shape (K, 3, {m}), got {self.yd.shape}")
        u0 = np.asarray(u0, dtype=float)
        if u0.shape != (K, m):
            raise ValueError(f"u0 must have shape ({K}, {m}), got {u0.shape}")
        qf = getattr(options, "q_filter", None)
        if qf is not None and qf >= 0.5 / self.dt:
            raise ValueError(f"q_filter must be below the Nyquist frequency {0.5 / self.dt:g} Hz, got {qf!r}")
        self.feedback = feedback
        self.limits = input_limits
        self.u_ff, frac = clip_input(u0.copy(), self.limits, self.dt)
        self.clipped: list[float] = [frac] if self.limits is not None else []
        self.iteration = 0
        self.history: list[dict] = []
        if self.law in ("p-type", "pd-type"):
            Dbar = straight_decoupling(nominal, self.C)
            if abs(np.linalg.det(Dbar)) < 1e-12:
                raise ValueError("the nominal decoupling matrix is singular at the straight configuration")
            self._Dinv = np.linalg.inv(Dbar)
            self._lead = int(round(options.lead / self.dt))
            if self._lead >= K:
                raise ValueError(f"lead = {options.lead:g} s is longer than the trial ({K} samples of {self.dt:g} s)")
        else:
            self._loop = SampledLoop(nominal, nominal, self.C, feedback, self.dt)
            self._yd_fb = self.yd
            if self._loop.measured:
                z0 = np.zeros((3, m))
                self._yd_fb = filtered_reference(self.yd, self._loop.Ad, self._loop.Bd, z0)

    # ------------------------------------------------------------------ pieces
    def error(self, record: Record) -> np.ndarray:
        """``e_j = y_d - C q_j`` (K, m) from the measured positions."""
        return self.yd[:, 0, :] - record.q @ self.C.T

    def _lifted(self, record: Record) -> LiftedLoop:
        """The nominal lifted loop linearized along the recorded trial."""
        q = np.asarray(record.q, dtype=float)
        K, m = q.shape[0], self.nominal.m
        if self._loop.measured:
            if record.y is None:
                raise ValueError(
                    "with the measured-mode feedback the record must hold the filtered estimates (record.y)"
                )
            Z = np.asarray(record.y, dtype=float)
        else:
            Z = np.zeros((K, 3, m))
        qd = (
            record.qd if (record.qd is not None and not self._loop.measured) else smoothed_derivatives(q, self.dt)[:, 1]
        )
        F, G = self._loop.linearize(q, qd, Z, record.u_ff, self._yd_fb, h=self.options.fd_step)
        return LiftedLoop(F, G, self.C)

    def _shifted(self, x: np.ndarray) -> np.ndarray:
        """``x(t + delta)``, the last sample held beyond the end (as many samples as ``x``)."""
        d = min(self._lead, x.shape[0])
        if d == 0:
            return x
        return np.concatenate([x[d:], np.repeat(x[-1:], d, axis=0)])

    # ------------------------------------------------------------------ protocol
    def feedforward(self) -> np.ndarray:
        """The feedforward input to apply in the next trial, shape (K, m)."""
        return self.u_ff.copy()

    def update(self, record: Record) -> None:
        """The next feedforward from the record of the trial just run (the module's update laws).

        Raises
        ------
        ValueError
            When the record does not match the reference, did not complete (a lifted law needs
            the whole trial to linearize along), or its error is not finite.
        """
        record = as_record(record)
        K = self.yd.shape[0]
        if record.steps != K:
            raise ValueError(f"the record has {record.steps} samples, expected {K}")
        e = self.error(record)
        if not np.all(np.isfinite(e)):
            raise ValueError("the trial's error is not finite")
        o = self.options
        rec: dict = dict(error=float(np.linalg.norm(e)))
        if self.law in ("p-type", "pd-type"):
            base = record.u if o.base == "applied" else record.u_ff
            v = o.kp * e
            if self.law == "pd-type":
                ed = self.yd[:, 1, :] - smoothed_derivatives(record.q @ self.C.T, self.dt)[:, 1, :]
                v = v + o.kd * ed
            u_next = zero_phase_lowpass(base + self._shifted(v) @ self._Dinv.T, o.q_filter, self.dt)
        else:
            if not record.ok:
                raise ValueError(f"the trial did not complete ({record.message}); the lifted law needs the whole trial")
            lifted = self._lifted(record)
            nG = lifted.norm()
            if not (math.isfinite(nG) and nG > 0.0):
                raise ValueError(f"the lifted nominal loop has no finite, nonzero gain (||G|| = {nG!r})")
            base = record.u_ff
            if o.base == "applied":
                # u_j = u_ff,j + u_fb,j as the next feedforward predicts e_j - G u_fb,j on the lifted model
                base = record.u
                e = e - lifted.apply(record.u_fb)
            if self.law == "gradient":
                du = _hold_tail((o.step / nG**2) * lifted.adjoint(e))
                u_next = zero_phase_lowpass(base + du, o.q_filter, self.dt)
            else:
                sol = scipy.sparse.linalg.lsqr(
                    lifted.operator, e.ravel(), damp=math.sqrt(o.regularization) * nG, iter_lim=o.max_iter
                )
                du = _hold_tail(sol[0].reshape(K, self.nominal.m))
                u_next = zero_phase_lowpass(base + du, o.q_filter, self.dt)
            rec.update(norm_G=nG, step=float(np.sqrt(np.mean(du**2))))
        if not np.all(np.isfinite(u_next)):
            raise ValueError("the learned feedforward is not finite")
        self.u_ff, frac = clip_input(u_next, self.limits, self.dt)
        if self.limits is not None:
            self.clipped.append(frac)
        self.iteration += 1
        self.history.append(rec)

    # ------------------------------------------------------------------ checkpoint
    def state(self) -> tuple[dict, dict]:
        """The learned state (``Resumable``): the feedforward and the updates' records."""
        scalars = dict(iteration=self.iteration, clipped=list(self.clipped), history=[dict(h) for h in self.history])
        return scalars, dict(u_ff=self.u_ff)

    def restore(self, scalars: dict, arrays: dict) -> None:
        """Set the :meth:`state` of a learner built for the same problem back (ValueError when foreign)."""
        owner = f"the {self.law} learner's state"
        _state.keys(owner, scalars, ("iteration", "clipped", "history"))
        _state.keys(owner + " (arrays)", arrays, ("u_ff",))
        u_ff = _state.array(owner, arrays, "u_ff", self.u_ff.shape)
        iteration = _state.integer(f"{owner}: iteration", scalars["iteration"])
        clipped = _state.float_list(f"{owner}: clipped", scalars["clipped"])
        history = _state.scalar_dicts(f"{owner}: history", scalars["history"])
        self.u_ff, self.iteration, self.clipped, self.history = u_ff.copy(), iteration, clipped, history


# ---------------------------------------------------------------------------------------------
# assembly


def _build(problem: Problem, options) -> Setup:
    notes: list[str] = []
    feedback = choose_feedback(
        problem.nominal,
        problem.C,
        option=options.feedback,
        fb_gains=problem.fb_gains,
        fb_scale=problem.fb_scale,
        mode=problem.mode,
        bandwidth=problem.bandwidth,
        dt=problem.dt,
        options=NormOptimalOptions(),
        notes=notes,
        law=_LAWS[type(options)],
    )
    learner = ClassicLearner(
        problem.nominal,
        problem.C,
        problem.yd,
        problem.dt,
        problem.u0,
        options,
        feedback,
        input_limits=problem.input_limits(),
    )
    return Setup(learner=learner, feedback=feedback, notes=tuple(notes))


@register(
    "p-type",
    learning_gain=lambda factor: dict(kp=20.0 * factor),
    options=PTypeOptions,
    needs_minimum_phase=True,
    summary="Arimoto P-type: u_j + kp Dbar^-1 e_j(t + lead), zero-phase Q filter",
)
def build_p_type(problem: Problem, options: PTypeOptions) -> Setup:
    """The P-type learner and its in-trial feedback (``options.feedback``)."""
    return _build(problem, options)


@register(
    "pd-type",
    learning_gain=lambda factor: dict(kp=20.0 * factor, kd=4.0 * factor),
    options=PDTypeOptions,
    needs_minimum_phase=True,
    summary="Arimoto PD-type: u_j + Dbar^-1 (kp e_j + kd e_j')(t + lead), zero-phase Q filter",
)
def build_pd_type(problem: Problem, options: PDTypeOptions) -> Setup:
    """The PD-type learner and its in-trial feedback (``options.feedback``)."""
    return _build(problem, options)


@register(
    "gradient",
    learning_gain=lambda factor: dict(step=min(1.0 * factor, 1.9)),
    options=GradientOptions,
    summary="steepest-descent lifted ILC: Q[u_ff + gamma G^T e_j], gamma = step / ||G||^2 (nominal closed loop)",
)
def build_gradient(problem: Problem, options: GradientOptions) -> Setup:
    """The gradient learner and its in-trial feedback (``options.feedback``)."""
    return _build(problem, options)


@register(
    "inversion",
    learning_gain=lambda factor: dict(regularization=1e-4 / factor),
    options=InversionOptions,
    summary="regularized lifted model inversion: Q[u_ff + (G^T G + lambda I)^-1 G^T e_j] (nominal closed loop)",
)
def build_inversion(problem: Problem, options: InversionOptions) -> Setup:
    """The inversion learner and its in-trial feedback (``options.feedback``)."""
    return _build(problem, options)


def law_options(name: str) -> type:
    """The options dataclass of the classic law ``name``."""
    for cls, law in _LAWS.items():
        if law == name:
            return cls
    raise ValueError(f"not a classic law: {name!r}")
