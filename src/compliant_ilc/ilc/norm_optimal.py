"""Norm-optimal ILC on the nominal model, linearized along the last recorded trial.

:class:`NormOptimalLearner` updates the feedforward between trials by minimizing

    ||e_{j+1}||_Q^2 + ||x_{j+1} - x_up||_{W, hold}^2 + ||du_{j+1}/dt||_{V, hold}^2
        + ||u_{j+1} - u_j||_R^2 (+ ||u_{j+1}||_S^2)

over a cubic B-spline correction of the feedforward, with e_{j+1} and x_{j+1} predicted by the
nominal model linearized along the last recorded trial *including the in-trial feedback*
(the lifted closed-loop sensitivity of the whole trajectory to the feedforward). The
minimization is non-causal in time, so a right-half-plane zero does not make it unstable,
and it is step-controlled by a trust region on the RMS of the input change whose radius
adapts to the ratio of the actual to the predicted decrease of the objective.

:func:`build_norm_optimal` (registered as ``"norm-optimal"``) assembles the learner and its in-trial feedback (for a
non-minimum-phase output the ``"stabilizing"`` strategy of
:func:`~compliant_ilc.analysis.design.feedback.design_feedback`); by default it first runs the same update on
simulated trials of the nominal model (a warm start that uses no plant trial).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.interpolate import BSpline

from .._checks import finite_float, positive_int
from ..analysis.design.feedback import scaled_feedback
from ..model.params import ArmParams
from ..simulate.record import Record, as_record
from ..simulate.sensitivity import SampledLoop
from ..simulate.trial import filtered_reference, simulate
from ..system.feedback import Feedback
from ..system.lab import Lab
from . import _state
from ._feedback_choice import choose_feedback
from .base import Problem, Setup, register
from .lifted import Linearized as _Lin
from .lifted import _lifted, _lifted_gradient, _trust_step, clip_input, least_distance_step, limit_rows
from .norm_options import FEEDBACK_CHOICES, NormOptimalOptions
from .paper import smoothed_derivatives
from .refine import ModelRefiner, refine_model, replan, use_model

__all__ = ["FEEDBACK_CHOICES", "NormOptimalOptions", "NormOptimalLearner", "build_norm_optimal"]

#: The longest measurement delay [samples] the model loop of the update includes (its state holds
#: n joint angles per delayed sample; a longer delay is left out of the model, with a note).
MODEL_DELAY_SAMPLES = 5

#: The bounded step's passes that add the worst sample of each run of violations to its
#: constraints, and the passes in all (the later ones add every violating sample).
_RUN_PASSES = 8
_BOUND_PASSES = 40

#: The scalars of :meth:`NormOptimalLearner.state`.
_STATE_KEYS = (
    "iteration",
    "radius",
    "clipped",
    "history",
    "warm_history",
    "warm_trials",
    "rewarm_trials",
    "rewarm_due",
    "stalled",
    "notes",
    "pending",
    "last_step",
    "nominal",
    "best",
    "best_record",
    "refiner",
)

# ---------------------------------------------------------------------------------------------
# options and learner


@dataclass
class _Base:
    """Linearized lifted model around one recorded trial (the current best).

    ``lin`` is the linearization the normal equations were summed from; the step's refinement
    (``NormOptimalLearner._refined``) multiplies by J and J^T through it.
    """

    u_ff: np.ndarray
    cost: float
    H: np.ndarray
    Hobj: np.ndarray
    g: np.ndarray
    rms: float
    lin: _Lin | None = None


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
    input_limits : (float, float, float), optional
        ``(lo, hi, rate)`` of the input [u, u, u/s]: the update keeps the feedforward inside
        (``_bounded``, then ``lifted.clip_input``); :attr:`clipped` lists, per update,
        the fraction of samples the projection moved.
    lab : Lab, optional
        The laboratory of the plant's trials: the linearized model loop and the warm start's
        model trials include its servo lag, delay line, controller period and friction (not its
        encoder rounding and noises, nor the range and rate, which are ``input_limits``, nor a
        delay longer than ``MODEL_DELAY_SAMPLES``); the
        memory along a record is rebuilt from its measured angles and its command, the servo
        run over the command exactly (``SampledLoop.lab_history``).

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
    ``||B theta||_rms <= radius`` (More-Sorensen on the normal equations, whose condition number
    is the square of J's, then two steps of refinement with the residual of the least-squares
    problem itself, ``J^T (r + J theta)``, from the linearized loop: the corrected semi-normal
    equations of Bjorck, which give the step to the accuracy of a QR solution at the cost of
    a trial's linear recursion; ``_refined``). The ratio of the next trial's actual decrease
    of the objective to the predicted one sets the next radius (a quarter of the step when the
    objective did not decrease, half of it below 0.25, doubled above 0.75 at the boundary). A
    step that does not decrease the objective is rejected: the next trial starts again from
    the best feedforward with the smaller radius, so a poor model slows learning down instead
    of blowing it up. The lifted model is linearized along the best trial only.
    """

    def __init__(
        self,
        nominal: ArmParams,
        C,
        yd,
        dt,
        u0,
        tf,
        feedback: Feedback | None,
        options: NormOptimalOptions | None = None,
        *,
        input_limits: tuple[float, float, float] | None = None,
        lab: Lab | None = None,
    ):
        self.nominal = nominal
        self.limits = input_limits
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
        # the model's loop has the laboratory's servo lag, delay, controller period and friction;
        # not its noises, and not its range and rate, which the update takes as constraints (a
        # clipped input would have a zero derivative in the model)
        model_notes = []
        if lab is not None:
            lab = dataclasses.replace(lab.without("range"), servo_rate=math.inf)
            if lab.samples("delay", self.dt) > MODEL_DELAY_SAMPLES:
                # the lifted model's memory and time grow with the square of its state, which
                # holds n angles per delayed sample
                model_notes.append(
                    f"The measurement delay of {lab.delay:g} s is longer than the norm-optimal model "
                    f"holds ({MODEL_DELAY_SAMPLES} samples): its linearization leaves the delay out."
                )
                lab = lab.without("delay")
        self._loop = SampledLoop(nominal, nominal, self.C, feedback, self.dt, lab=lab)
        # the plant's feedback computes Gamma with this model whatever the refits find
        self._gamma_model = nominal
        o = self.options
        self.refiner = (
            None
            if o.refine is False or (o.refine == "auto" and lab is not None and not lab.ideal)
            else ModelRefiner(nominal, records=o.refine_records, segment=o.refine_segment, params=o.refine_params)
        )
        self._best_record: Record | None = None
        self._rewarm_due = False
        self.rewarm_trials = 0
        self._yd_fb = self.yd
        if self._loop.measured:
            z0 = np.zeros((3, m))
            z0[0] = self.C @ np.zeros(nominal.n)
            self._yd_fb = filtered_reference(self.yd, self._loop.Ad, self._loop.Bd, z0, self._loop.lab_params.period)
        self._basis()
        self.u_ff, frac = clip_input(u0.copy(), self.limits, self.dt)
        #: per update, the fraction of samples of the new feedforward moved onto the input limits
        self.clipped: list[float] = [frac] if self.limits is not None else []
        self.radius = self.options.radius
        self.iteration = 0
        self.history: list[dict] = []
        self.warm_history: list[dict] = []
        self.warm_trials = 0
        self.notes: list[str] = model_notes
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
        # the feedforward's rate over the hold, by forward differences, weighted like the state
        self._rate_w = self._ramp()[:-1]
        self._DB = ((D[1:] - D[:-1]) / self.dt).tocsr()
        rate_gram = np.asarray((self._DB.T @ self._DB.multiply(self._rate_w[:, None])).toarray()) / K
        self._rate_gram_m = np.ascontiguousarray(np.kron(np.eye(self.nominal.m), rate_gram))

    @property
    def n_coefficients(self) -> int:
        """Number of spline coefficients of one update (m times the basis size)."""
        return self.nominal.m * self.nbasis

    def _expand(self, theta: np.ndarray) -> np.ndarray:
        """Feedforward change (K, m) of coefficients ``theta`` (m * nbasis,)."""
        m = self.nominal.m
        return np.asarray(self._B @ theta.reshape(m, self.nbasis).T)

    # ------------------------------------------------------------------ measurements
    def _measured(self, record: Record):
        """Measured positions, velocities (measured or smoothed) and filter states of a record."""
        K = self.yd.shape[0]
        if record.steps != K:
            raise ValueError(f"the record has {record.steps} samples, expected {K}")
        q = np.asarray(record.q, dtype=float)
        if self._loop.measured:
            if record.y is None:
                raise ValueError(
                    "with the measured-mode feedback the record must hold the controller's filtered "
                    "output estimates (record.y), along which the closed loop is linearized"
                )
            Z = np.asarray(record.y, dtype=float)
        else:
            Z = np.zeros((K, 3, self.nominal.m))
        if self._loop.measured or record.qd is None:
            qd = smoothed_derivatives(q, self.dt)[:, 1, :]
        else:
            qd = np.asarray(record.qd, dtype=float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise ValueError("the record contains non-finite states")
        return q, qd, Z

    def _ramp(self) -> np.ndarray:
        """The hold's weight profile per sample: 0 before t_f, rising to 1 at the end (``state_ramp``)."""
        # the state weight rises linearly over the hold: at t_f the zero dynamics may still move
        # (exact tracking excites them), at the end the arm must be at rest at the upright
        T = self.t[-1]
        if not self.options.state_ramp:
            return self.hold.astype(float)
        return np.where(self.hold, (self.t - self.tf) / max(T - self.tf, 1e-12), 0.0)

    def _weights(self):
        o = self.options
        K = self.t.size
        wq = np.full(K, o.track_weight / K)
        ramp = self._ramp()
        ws = ramp * o.state_weight / K
        wv = ramp * o.velocity_weight / K
        # the end state, over the last end_window seconds: a single sample of measured (noisy)
        # angles and smoothed velocities would make the objective a draw of the noise
        w = min(K, max(1, int(round(o.end_window / self.dt))))
        ws[K - w :] += o.end_weight * o.state_weight / w
        wv[K - w :] += o.end_weight * o.velocity_weight / w
        return wq, ws, wv

    def _residual(self, q, qd):
        """Weighted residual vector r (the objective is ||r||^2) and its blocks' weights."""
        wq, ws, wv = self._weights()
        e = self.yd[:, 0, :] - q @ self.C.T  # (K, m)
        dq = q - self.nominal.upright()[None, :]
        r = np.concatenate(
            [
                (np.sqrt(wq)[:, None] * e).ravel(),
                (np.sqrt(ws)[:, None] * dq)[ws > 0].ravel(),
                (np.sqrt(wv)[:, None] * qd)[wv > 0].ravel(),
            ]
        )
        return r, (wq, ws, wv)

    def objective(self, record: Record) -> float:
        """The measured objective of a trial's record: ||r||^2 plus the effort term (no step term)."""
        record = as_record(record)
        q, qd, _ = self._measured(record)
        r, _ = self._residual(q, qd)
        return float(r @ r) + self._effort(record.u_ff)

    def _effort(self, u_ff) -> float:
        """The input terms of the objective: effort S and the rate over the hold V."""
        o = self.options
        c = float(o.effort_weight * np.mean(np.sum(u_ff**2, axis=1))) if o.effort_weight > 0.0 else 0.0
        if o.hold_rate_weight > 0.0:
            rate = np.diff(np.asarray(u_ff, dtype=float), axis=0) / self.dt
            c += float(o.hold_rate_weight * np.sum(rate * self._weighted_rate(u_ff)) / u_ff.shape[0])
        return c

    def _weighted_rate(self, u_ff) -> np.ndarray:
        """The feedforward's rate over the hold (forward differences) times its ramp, shape (K - 1, m)."""
        return self._rate_w[:, None] * np.diff(np.asarray(u_ff, dtype=float), axis=0) / self.dt

    # ------------------------------------------------------------------ model
    def _linearization(self, record: Record) -> _Lin:
        """The nominal closed loop linearized along a record, with the residual's weights and signals."""
        q, qd, Z = self._measured(record)
        u_ff = np.asarray(record.u_ff, dtype=float)
        W = self._loop.lab_history(q, np.asarray(record.u, dtype=float), start=u_ff[0])
        F, G = self._loop.linearize(q, qd, Z, u_ff, self._yd_fb, h=self.options.fd_step, W=W)
        _, (wq, ws, wv) = self._residual(q, qd)
        e = np.ascontiguousarray(self.yd[:, 0, :] - q @ self.C.T)
        dq = np.ascontiguousarray(q - self.nominal.upright()[None, :])
        return _Lin(F, G, wq, ws, wv, e, dq, np.ascontiguousarray(qd))

    def _linear_model(self, record: Record) -> _Base:
        q, qd, _ = self._measured(record)
        u_ff = np.asarray(record.u_ff, dtype=float)
        n, m = self.nominal.n, self.nominal.m
        lin = self._linearization(record)
        K = q.shape[0]
        nt = m * self.nbasis
        r, _ = self._residual(q, qd)
        Hobj = np.empty((nt, nt))
        g = np.empty(nt)
        ok = _lifted(
            lin.F, lin.G, self._bidx, self._bval, self.nbasis, self.C, *lin[2:], Hobj, g, np.empty((0, 2 * n, nt))
        )
        if not ok:
            raise ValueError(
                "the lifted sensitivity of the nominal closed loop is not finite "
                "(the linearized loop is unstable along the trial)"
            )
        o = self.options
        if o.effort_weight > 0.0:
            Hobj = Hobj + o.effort_weight * self._gram_m
            g = g + o.effort_weight * np.asarray(self._B.T @ u_ff).T.ravel() / K
        if o.hold_rate_weight > 0.0:
            Hobj = Hobj + o.hold_rate_weight * self._rate_gram_m
            g = g + o.hold_rate_weight * np.asarray(self._DB.T @ self._weighted_rate(u_ff)).T.ravel() / K
        H = Hobj + o.input_weight * self._gram_m
        track = self.t <= self.tf + 1e-12
        rms = float(np.sqrt(np.mean((self.yd[:, 0, :] - q @ self.C.T)[track] ** 2)))
        return _Base(u_ff=u_ff, cost=float(r @ r) + self._effort(u_ff), H=H, Hobj=Hobj, g=g, rms=rms, lin=lin)

    def _model_gradient(self, base: _Base, theta: np.ndarray) -> np.ndarray:
        """``g + Hobj theta`` from the least-squares problem itself, without the normal matrix.

        ``J^T (r + J theta)`` by the linearized loop (:func:`.lifted._lifted_gradient`), the
        hold's input rate and the effort from their rows (``D B``, ``B``, sparse): the product
        with J and J^T instead of with ``J^T J``.
        """
        assert base.lin is not None
        lin = base.lin
        o = self.options
        K = base.u_ff.shape[0]
        grad = np.empty_like(theta)
        _lifted_gradient(lin.F, lin.G, self._bidx, self._bval, self.nbasis, self.C, *lin[2:], theta, grad)
        u1 = base.u_ff + self._expand(theta)
        if o.effort_weight > 0.0:
            grad += o.effort_weight * np.asarray(self._B.T @ u1).T.ravel() / K
        if o.hold_rate_weight > 0.0:
            grad += o.hold_rate_weight * np.asarray(self._DB.T @ self._weighted_rate(u1)).T.ravel() / K
        return grad

    def _refined(self, base: _Base, theta: np.ndarray, mu: float, steps: int = 2) -> np.ndarray:
        """The step of ``(H + mu M) theta = -g`` refined with residuals of the least-squares problem.

        ``theta += (H + mu M)^-1 rho`` with ``rho = -(g + Hobj theta) - (R + mu M) theta``, ``g +
        Hobj theta`` formed as ``J^T (r + J theta)`` plus the input terms (:meth:`_model_gradient`)
        rather than with the normal matrix: the corrected semi-normal equations (A. Bjorck,
        "Stability analysis of the method of seminormal equations for linear least squares
        problems", Linear Algebra Appl. 88/89, 1987; *Numerical Methods for Least Squares
        Problems*, SIAM 1996, sec. 2.5.3). The normal matrix's solution is accurate to about
        ``cond(H) eps``; one step of this refinement brings it to about ``cond(J) eps``, the
        square root, as a QR factorization of the stacked system would, at the cost of a
        forward and an adjoint pass of the linearized loop instead of a QR of its K (m + 2n)
        rows. ``M`` the basis Gram matrix, ``R = input_weight M``.
        """
        if base.lin is None or steps <= 0:
            return theta
        A = base.H + mu * self._gram_m
        cf = scipy.linalg.cho_factor(A, lower=True, check_finite=False)
        reg = self.options.input_weight + mu
        for _ in range(steps):
            rho = -(self._model_gradient(base, theta) + reg * (self._gram_m @ theta))
            delta = scipy.linalg.cho_solve(cf, rho, check_finite=False)
            if not np.all(np.isfinite(delta)):
                break
            theta = theta + delta
        return theta

    def _solve(self, base: _Base, radius: float):
        """Trust-region step: theta, predicted decrease of the objective, RMS of the step.

        More-Sorensen on the normal equations (:func:`.lifted._trust_step`), then the step at
        its multiplier refined by the least-squares residual (``_refined``) and kept inside
        the radius.
        """
        theta = np.empty(base.g.shape[0])
        mu = np.zeros(1)
        st = _trust_step(base.H, base.g, self._gram_m, float(radius), theta, mu)
        if st != 0:
            raise ValueError("the norm-optimal normal matrix is not positive definite (increase input_weight)")
        theta = self._refined(base, theta, float(mu[0]))
        nrm = math.sqrt(max(float(theta @ (self._gram_m @ theta)), 0.0))
        if nrm > radius:
            theta *= radius / nrm
        pred = -float(2.0 * base.g @ theta + theta @ (base.Hobj @ theta))
        step = float(math.sqrt(max(theta @ (self._gram_m @ theta), 0.0)))
        return theta, pred, step

    def _bounded(self, base: _Base, radius: float, theta: np.ndarray, du: np.ndarray):
        """The step with the input range and rate as linear constraints ``A theta <= b``.

        ``min 2 g^T theta + theta^T H theta`` subject to ``A theta <= b``, the limits at the
        samples where the unconstrained trust-region step ``theta`` comes near them
        (:func:`.lifted.limit_rows`). With ``H = L L^T`` and ``x = L^T theta + L^-1 g`` it is a
        least-distance problem, solved exactly (:func:`.lifted.least_distance_step`); the rows of
        the samples the solution still violates are added, the worst of each run of violations
        for :data:`_RUN_PASSES` passes, then every violating sample, until none is violated (at
        most :data:`_BOUND_PASSES` passes), and the step is shrunk onto the trust region. Both
        keep the step feasible and a descent: ``theta = 0`` (the best input, in range) is
        feasible and the objective is convex. The input is projected onto the limits afterwards in
        any case (``lifted.clip_input``).
        """
        assert self.limits is not None
        A, b = limit_rows(base.u_ff, self._B, self.limits, self.dt, du, 0.02)
        if A.shape[0] == 0 or np.all(A @ theta <= b + 1e-12):
            return theta, *self._predicted(base, theta), du
        L = scipy.linalg.cholesky(base.H, lower=True)
        half = scipy.linalg.solve_triangular(L, base.g, lower=True)  # L^-1 g
        for passes in range(_BOUND_PASSES):  # the samples the constrained step still violates join the rows
            step = least_distance_step(L, half, A, b)
            th = np.zeros_like(theta) if step is None else step
            if step is None:  # no feasible step found: keep the best input
                break
            # the worst sample of each run of violations, past _RUN_PASSES every violating sample
            every = passes >= _RUN_PASSES
            A2, b2 = limit_rows(base.u_ff, self._B, self.limits, self.dt, self._expand(th), 0.0, every=every)
            held = A2 @ th <= b2 + 1e-9
            if held.all():
                break
            if every:  # not the rows of samples already held to within round-off
                A2, b2 = A2[~held], b2[~held]
            A, b = np.vstack([A, A2]), np.concatenate([b, b2])
        nrm = math.sqrt(max(float(th @ (self._gram_m @ th)), 0.0))
        if nrm > radius:
            th *= radius / nrm
        if not np.all(np.isfinite(th)):
            th = np.zeros_like(theta)
        return th, *self._predicted(base, th), self._expand(th)

    def _predicted(self, base: _Base, theta: np.ndarray) -> tuple[float, float]:
        """Predicted decrease of the objective and RMS of the step ``theta`` (as :meth:`_solve`)."""
        pred = -float(2.0 * base.g @ theta + theta @ (base.Hobj @ theta))
        return pred, float(math.sqrt(max(theta @ (self._gram_m @ theta), 0.0)))

    # ------------------------------------------------------------------ protocol
    def feedforward(self) -> np.ndarray:
        """The feedforward input to apply in the next trial, shape (K, m)."""
        return self.u_ff.copy()

    def update(self, record: Record) -> None:
        """Step control on the record of the trial just run, then the next feedforward.

        Raises
        ------
        ValueError
            When the trial does not match the reference, the nominal closed loop cannot be
            linearized along it, or rejected steps shrank the trust radius below ``min_radius``.
        """
        record = as_record(record)
        if not record.ok:
            raise ValueError(f"the trial did not complete ({record.message})")
        o = self.options
        cost = self.objective(record)
        if not math.isfinite(cost):
            raise ValueError("the objective of the trial is not finite")
        rec = dict(cost=cost, predicted=math.nan, ratio=math.nan, accepted=True, radius=self.radius, step=0.0)
        if self._stalled and self._best is not None and cost >= self._best.cost:
            rec["accepted"] = False
            self.iteration += 1
            self.history.append(rec)
            return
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
        changed = self._refine(record)
        if accepted or self._best is None:
            self._best = self._linear_model(record)
            self._best_record = record
        elif changed and self._best_record is not None:
            self._best = self._linear_model(self._best_record)
        self.iteration += 1
        rec["radius"] = self.radius
        self.history.append(rec)
        if self.radius < o.min_radius:
            self._pending = None
            self.u_ff = self._best.u_ff.copy()
            if self._best.rms > o.converged_rms:
                raise ValueError(
                    f"the trust region collapsed (radius {self.radius:.3g} < min_radius {o.min_radius:g}) "
                    f"at a tracking RMS of {self._best.rms:.3g} rad: the plant does not confirm the "
                    "improvements the nominal model predicts"
                )
            # converged as far as the model resolves: hold the best input
            if not self._warming:
                self.notes.append(
                    f"Norm-optimal learning converged at trial {self.iteration} (RMS "
                    f"{self._best.rms:.3g} rad): the nominal model predicts no further improvement "
                    "that the plant confirms; the best input is held."
                )
            self._stalled = True
            rec["radius"] = self.radius = max(self.radius, o.min_radius)
            return
        radius = self.radius
        theta, pred, step = self._solve(self._best, radius)
        du = self._expand(theta)
        if self.limits is not None:
            theta, pred, step, du = self._bounded(self._best, radius, theta, du)
        self._pending = dict(pred=pred, step=step)
        self._last_step = step
        self.u_ff, frac = clip_input(self._best.u_ff + du, self.limits, self.dt)
        if self.limits is not None:
            self.clipped.append(frac)
        rec["step"] = step
        if changed and self._rewarm_due:
            self._rewarm()

    # ------------------------------------------------------------------ checkpoint
    def state(self) -> tuple[dict, dict]:
        """The learned state (``Resumable``).

        The feedforward, the step control (trust radius, best trial and its linearized model,
        pending step), the records of the updates and of the warm start, the notes, the refined
        model and the refiner's records. The warm start's result is part of it: a rebuilt learner
        warm-starts again (the same numbers, deterministically) and this state then replaces it.
        """
        scalars: dict = dict(
            iteration=self.iteration,
            radius=self.radius,
            clipped=list(self.clipped),
            history=copy.deepcopy(self.history),
            warm_history=copy.deepcopy(self.warm_history),
            warm_trials=self.warm_trials,
            rewarm_trials=self.rewarm_trials,
            rewarm_due=bool(self._rewarm_due),
            stalled=bool(self._stalled),
            notes=list(self.notes),
            pending=None if self._pending is None else dict(self._pending),
            last_step=getattr(self, "_last_step", None),
            nominal=None if self.nominal is self._gamma_model else self.nominal.to_dict(),
            best=None if self._best is None else dict(cost=self._best.cost, rms=self._best.rms),
            best_record=None,
            refiner=None,
        )
        arrays: dict = dict(u_ff=self.u_ff)
        if self._best is not None:
            b = self._best
            arrays.update({"best.u_ff": b.u_ff, "best.H": b.H, "best.Hobj": b.Hobj, "best.g": b.g})
        if self._best_record is not None:
            scalars["best_record"], rec = _state.record_state(self._best_record)
            arrays.update(_state.prefixed(rec, "best_record"))
        if self.refiner is not None:
            scalars["refiner"], ref = self.refiner.state()
            arrays.update(_state.prefixed(ref, "refiner"))
        return scalars, arrays

    def restore(self, scalars: dict, arrays: dict) -> None:
        """Set the :meth:`state` of a learner built for the same problem back (ValueError when foreign)."""
        owner = "the norm-optimal learner's state"
        _state.keys(owner, scalars, _STATE_KEYS)
        K, m = self.u_ff.shape
        nt = self.n_coefficients
        u_ff = _state.array(owner, arrays, "u_ff", (K, m))
        best = None
        if scalars["best"] is not None:
            b = _state.keys(f"{owner}: best", scalars["best"], ("cost", "rms"))
            best = _Base(
                u_ff=_state.array(owner, arrays, "best.u_ff", (K, m)).copy(),
                cost=float(_state.number(f"{owner}: best cost", b["cost"])),  # type: ignore[arg-type]
                H=_state.array(owner, arrays, "best.H", (nt, nt)).copy(),
                Hobj=_state.array(owner, arrays, "best.Hobj", (nt, nt)).copy(),
                g=_state.array(owner, arrays, "best.g", (nt,)).copy(),
                rms=float(_state.number(f"{owner}: best rms", b["rms"])),  # type: ignore[arg-type]
            )
        n = self.nominal.n
        rec = None
        if scalars["best_record"] is not None:
            rec = as_record(
                _state.record_from_state(
                    f"{owner}: best record", scalars["best_record"], _state.sub(arrays, "best_record"), n=n, m=m
                )
            )
        allowed = {"u_ff"} | ({"best.u_ff", "best.H", "best.Hobj", "best.g"} if best is not None else set())
        extra = sorted(k for k in arrays if k not in allowed and not k.startswith(("best_record.", "refiner.")))
        if extra:
            raise ValueError(f"{owner}: unexpected array {extra[0]!r}")
        if (scalars["refiner"] is None) != (self.refiner is None):
            raise ValueError(
                f"{owner}: {'a' if self.refiner is None else 'no'} model refiner where the options say otherwise"
            )
        if self.refiner is not None:
            self.refiner.restore(scalars["refiner"], _state.sub(arrays, "refiner"))
        pending = scalars["pending"]
        if pending is not None:
            p = _state.keys(f"{owner}: pending", pending, ("pred", "step"))
            pending = {k: _state.number(f"{owner}: pending {k}", v) for k, v in p.items()}
        if scalars["nominal"] is not None:
            arm = ArmParams.from_dict(scalars["nominal"], f"{owner}: nominal")
            if (arm.n, arm.m) != (n, m):
                raise ValueError(
                    f"{owner}: its nominal has {arm.n} links and {arm.m} inputs, the learner's {n} and {m}"
                )
            use_model(self, arm)
        self.u_ff = u_ff.copy()
        if best is not None and rec is not None:
            # the linearization the refinement multiplies through: the same numbers again, from the record
            best.lin = self._linearization(rec)
        self._best, self._best_record, self._pending = best, rec, pending
        self.iteration = _state.integer(f"{owner}: iteration", scalars["iteration"])
        self.radius = float(_state.number(f"{owner}: radius", scalars["radius"]))  # type: ignore[arg-type]
        self.clipped = _state.float_list(f"{owner}: clipped", scalars["clipped"])
        self.history = _state.scalar_dicts(f"{owner}: history", scalars["history"])
        self.warm_history = _state.scalar_dicts(f"{owner}: warm_history", scalars["warm_history"])
        self.warm_trials = _state.integer(f"{owner}: warm_trials", scalars["warm_trials"])
        self.rewarm_trials = _state.integer(f"{owner}: rewarm_trials", scalars["rewarm_trials"])
        self._rewarm_due = _state.flag(f"{owner}: rewarm_due", scalars["rewarm_due"])
        self._stalled = _state.flag(f"{owner}: stalled", scalars["stalled"])
        self.notes = _state.strings(f"{owner}: notes", scalars["notes"])
        if scalars["last_step"] is not None:
            self._last_step = float(_state.number(f"{owner}: last_step", scalars["last_step"]))  # type: ignore[arg-type]
        elif hasattr(self, "_last_step"):
            del self._last_step

    # ------------------------------------------------------------------ model refinement
    @property
    def model_estimates(self) -> list[dict]:
        """The refits so far, one dict per refit (see ``ModelRefiner``)."""
        return [] if self.refiner is None else list(self.refiner.estimates)

    def _refine(self, record: Record) -> bool:
        """Refit the model on the recent plant trials (``refine``); True when the model changed."""
        return refine_model(self, record)

    def _rewarm(self) -> None:
        """The warm start again on the refined model (see :func:`~compliant_ilc.ilc.refine.replan`)."""
        replan(self)

    # ------------------------------------------------------------------ warm start
    def _restart_steps(self):
        self._best = None
        self._pending = None
        self._stalled = False
        self.radius = self.options.radius

    def _model_iterations(
        self, feedback, budget: int, rms_stop: float, progress=None, offset: int = 0, total: int = 0
    ) -> tuple[int, bool]:
        """Updates on simulated trials of the nominal model under ``feedback``: (trials used, first blew up)."""
        o = self.options
        used = 0
        while used < budget:
            tr = simulate(
                self.nominal,
                self.u_ff,
                dt=self.dt,
                output=self.C,
                reference=self.yd,
                feedback=feedback,
                nominal=self._gamma_model,
                noise=0.0,
                lab=self._loop.lab,
            )
            used += 1
            if progress is not None:
                best = f", best model RMS {self._best.rms:.3g} rad" if self._best is not None else ""
                progress(f"warm start on the nominal model: model trial {offset + used} of at most {total}{best}")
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
                self.update(as_record(tr))
            except ValueError:
                break
            if self._stalled:
                break
            assert self._best is not None  # update() always leaves a best trial
            h = self.history[-1]
            if h["accepted"] and (
                self._best.rms < rms_stop
                or (self._best.cost > (1.0 - o.warm_rtol) * prev and self._last_step < 0.95 * h["radius"])
            ):
                break
        if self._best is not None:
            self.u_ff = self._best.u_ff.copy()
        return used, False

    def warm_start(self, iterations: int | None = None, *, progress=None) -> int:
        """Run the update on simulated trials of the nominal model; returns the model trials used.

        ``progress(text)``, when given, is called after every model trial.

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
            fb = full if (full is None or c == 1.0) else scaled_feedback(full, c)
            self._loop.set_feedback(fb)
            self._restart_steps()
            n_used, blew = self._model_iterations(fb, budget - used, 0.0 if c == 1.0 else 1e-2, progress, used, budget)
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
        self.notes.append(
            f"Norm-optimal warm start: {used} simulated trials of the nominal model"
            + (f" (feedback continuation, reached {c_ok:g} of the gain)" if partial else "")
            + (f", model RMS {rms:.3g} rad." if math.isfinite(rms) else ".")
        )
        self.warm_history = hist
        self.warm_trials = used
        self.history = []
        self._restart_steps()
        self.iteration = 0
        return used


# ---------------------------------------------------------------------------------------------
# assembly


@register(
    "norm-optimal",
    options=NormOptimalOptions,
    default_output="tip",
    learning_gain=lambda factor: dict(radius=1.0 * factor, max_radius=max(20.0, 1.0 * factor)),
    linearizes_trial=True,
    setup_text="feedback design and warm start on the nominal model",
    feedback_option="feedback",
    model_based=True,
    default_hold=2.0,
    summary="trust-region norm-optimal ILC on the nominal closed loop linearized along the best trial "
    "(non-causal: works for non-minimum-phase outputs)",
)
def build_norm_optimal(problem: Problem, options: NormOptimalOptions) -> Setup:
    """The norm-optimal learner and its in-trial feedback, warm-started on the nominal model.

    The feedback is ``options.feedback``: for ``"auto"`` the stabilizing design of
    ``design_feedback(..., strategy="stabilizing")`` when the output is non-minimum
    phase at the nominal upright, else Theorem 2's. With ``warm_start > 0`` the learner is
    warm-started on simulated trials of the nominal model before it is returned.
    """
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
        options=options,
        notes=notes,
    )
    learner = NormOptimalLearner(
        problem.nominal,
        problem.C,
        problem.yd,
        problem.dt,
        problem.u0,
        problem.tf,
        feedback,
        options,
        input_limits=problem.input_limits(),
        lab=problem.lab,
    )
    learner.notes.extend(notes)
    if options.warm_start > 0:
        learner.warm_start(progress=problem.on_phase)
    return Setup(learner=learner, feedback=feedback, notes=tuple(learner.notes))
