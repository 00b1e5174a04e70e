"""Conditions along recorded trials: convergence (eq. 9) and stiffness preservation (Prop. 1)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .. import plots
from .._checks import finite_float, float_tuple, positive_int
from ..model import elastic as _el
from ..model.kernels import decoupling_many, pack
from ..model.params import ArmParams
from ..simulate.kernels import STATUS_MESSAGES
from ..simulate.sensitivity import SampledLoop
from ..simulate.trial import Trial, filtered_reference
from ..system.feedback import Feedback
from ..system.output import output_matrix
from ._results import Summarized
from .linear import _check_arm


def _batch_inf_norm(X: np.ndarray) -> np.ndarray:
    """Infinity norm of each matrix of a stack (..., a, b)."""
    return np.max(np.sum(np.abs(X), axis=-1), axis=-1)


def decoupling_along(arm: ArmParams, C, q, u) -> np.ndarray:
    """Decoupling matrices ``D(x) = C M^{-1}(q) dF/du`` along states, shape (K, m, m) (eq. 38).

    Parameters
    ----------
    arm : ArmParams
    C : array_like, shape (m, n)
        Output weights.
    q : array_like, shape (K, n)
        Joint angles [rad].
    u : array_like, shape (K, m)
        Inputs (only used for a motor-equilibrium input, whose springs' stiffness at
        ``q_a - u`` scales the columns).
    """
    _check_arm(arm)
    Q = np.ascontiguousarray(np.atleast_2d(np.asarray(q, dtype=float)))
    U = np.ascontiguousarray(np.asarray(u, dtype=float).reshape(Q.shape[0], arm.m))
    C = np.ascontiguousarray(np.atleast_2d(np.asarray(C, dtype=float)))
    out = np.empty((Q.shape[0], arm.m, arm.m))
    if not decoupling_many(Q, U, C, pack(arm), out):
        raise ValueError("q: the mass matrix is not positive definite along these states")
    return out


def _output(plant: ArmParams, output) -> np.ndarray:
    """The output matrix (m, n) of ``output``, which a recorded trial does not carry: required."""
    if output is None:
        raise ValueError("output is required: the output weights the trial was run with ('tip' or (m, n))")
    return np.ascontiguousarray(output_matrix(plant, output))


def _check_trial(name: str, trial, plant: ArmParams) -> Trial:
    if not isinstance(trial, Trial):
        raise ValueError(f"{name} must be a Trial, got {type(trial).__name__}")
    if trial.q.ndim != 2 or trial.q.shape[1] != plant.n or trial.u.shape[1:] != (plant.m,):
        raise ValueError(
            f"{name} does not match the plant: q {trial.q.shape}, u {trial.u.shape} for n={plant.n}, m={plant.m}"
        )
    if trial.q.shape[0] < 1:
        raise ValueError(f"{name} has no samples")
    return trial


def _intervals(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """Maximal runs of True in ``mask`` as (t_start, t_end) pairs."""
    out = []
    k = 0
    K = mask.size
    while k < K:
        if mask[k]:
            j = k
            while j + 1 < K and mask[j + 1]:
                j += 1
            out.append((float(t[k]), float(t[j])))
            k = j + 1
        else:
            k += 1
    return out


# ---------------------------------------------------------------------------- eq. (9)
@dataclass(frozen=True, eq=False)
class ConvergenceCheck(Summarized):
    """The convergence condition (9) of Theorem 1 evaluated sample by sample.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Sample times [s].
    rho_fb : ndarray, shape (K,)
        ``|(I + Gamma_fb Ups_2 D(x_{j+1}))^{-1}|`` (infinity norm) along trial j+1.
    rho_ff : ndarray, shape (K,)
        ``|I - Gamma_ff Ups_2,ff D(x_j)|`` along trial j.
    holds : bool
        Property: both parts of (9) hold at every sample.
    """

    t: np.ndarray
    rho_fb: np.ndarray
    rho_ff: np.ndarray

    @property
    def max_rho_fb(self) -> float:
        """max_t rho_fb."""
        return float(np.max(self.rho_fb))

    @property
    def max_rho_ff(self) -> float:
        """max_t rho_ff."""
        return float(np.max(self.rho_ff))

    @property
    def t_max_fb(self) -> float:
        """Time [s] of the largest rho_fb."""
        return float(self.t[int(np.argmax(self.rho_fb))])

    @property
    def t_max_ff(self) -> float:
        """Time [s] of the largest rho_ff."""
        return float(self.t[int(np.argmax(self.rho_ff))])

    @property
    def holds(self) -> bool:
        """Both parts of (9) hold at every sample (rho < 1)."""
        return bool(self.max_rho_fb < 1.0 and self.max_rho_ff < 1.0)

    @property
    def fb_violations(self) -> list[tuple[float, float]]:
        """Time intervals [s] where rho_fb >= 1."""
        return _intervals(self.t, self.rho_fb >= 1.0)

    @property
    def ff_violations(self) -> list[tuple[float, float]]:
        """Time intervals [s] where rho_ff >= 1."""
        return _intervals(self.t, self.rho_ff >= 1.0)

    def summary(self) -> str:
        """The verdict on each part of (9), one sentence per line.

        Returns
        -------
        str
        """
        out = []
        for name, rho, tmax, viol in (
            ("feedback", self.max_rho_fb, self.t_max_fb, self.fb_violations),
            ("feedforward", self.max_rho_ff, self.t_max_ff, self.ff_violations),
        ):
            if rho < 1.0:
                out.append(f"Condition (9), {name} part: max rho = {rho:.3g} < 1 (at t = {tmax:.3g} s).")
            else:
                spans = ", ".join(f"[{a:.3g}, {b:.3g}] s" for a, b in viol[:3])
                more = f" and {len(viol) - 3} more" if len(viol) > 3 else ""
                out.append(
                    f"Condition (9), {name} part, fails: max rho = {rho:.3g} >= 1 (at t = {tmax:.3g} s); "
                    f"rho >= 1 on {spans}{more}."
                )
        return "\n".join(out)

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the verdict, the maxima, the violations and the series.

        Returns
        -------
        dict
            ``holds`` (bool), ``max_rho_fb``, ``max_rho_ff`` and their times [s], the violation
            intervals ``[[t_start, t_end], ...]`` [s], and ``t``, ``rho_fb``, ``rho_ff`` as
            lists (NaN as None).
        """

        def floats(a):
            return np.where(np.isfinite(a), a, None).tolist()

        return dict(
            holds=self.holds,
            max_rho_fb=floats(self.max_rho_fb),
            max_rho_ff=floats(self.max_rho_ff),
            t_max_fb=self.t_max_fb,
            t_max_ff=self.t_max_ff,
            fb_violations=[list(v) for v in self.fb_violations],
            ff_violations=[list(v) for v in self.ff_violations],
            t=floats(self.t),
            rho_fb=floats(self.rho_fb),
            rho_ff=floats(self.rho_ff),
        )

    def plot(self, *, ax=None, **kw):
        """Draw rho_fb and rho_ff along the trial against the bound 1.

        Parameters
        ----------
        ax : Axes, optional
            Draw into these axes instead of a new figure.
        **kw
            Passed to :func:`compliant_ilc.plots.plot_convergence_check`.

        Returns
        -------
        Figure
        """
        kw.setdefault("title", "Convergence condition (9)")
        return plots.plot_convergence_check(self, ax=ax, **kw)


def convergence_condition(
    plant: ArmParams,
    trial: Trial,
    *,
    previous: Trial | None = None,
    nominal: ArmParams | None = None,
    output=None,
    feedback: Feedback | None = None,
    ff_gains=(50.0, 5.0, 1.0),
    epsilon: float = 0.9,
) -> ConvergenceCheck:
    """Evaluate the convergence condition (9) along recorded trials.

    Parameters
    ----------
    plant : ArmParams
        The true system: D(x) is the plant's decoupling matrix.
    trial : Trial
        Trial j+1 (its states enter rho_fb).
    previous : Trial, optional
        Trial j (its states enter rho_ff); default ``trial`` itself.
    nominal : ArmParams, optional
        The controller's model, which gives the gains; default the plant (a perfect model).
    output : "tip" or array_like
        Output weights the trial was run with (required; a ValueError names it when missing).
    feedback : Feedback, optional
        The in-trial feedback, default ``Feedback()`` (Theorem 2: Gamma_fb = D_nom^{-1}(x),
        Ups = (200, 40, 1)). For a run without feedback pass ``Feedback(gains=(0, 0, 0))``
        (rho_fb = 1: the feedback part of (9) is then not met).
    ff_gains : sequence of 3 floats
        Feedforward ``Ups`` (Table I); Ups_2,ff must be positive.
    epsilon : float
        Theorem 2's epsilon in [0, 1): ``Gamma_ff = (1 - epsilon) D_nom^{-1}(x_j) / Ups_2,ff`` (eq. 32).

    Returns
    -------
    ConvergenceCheck

    Notes
    -----
    Eq. (9) with the infinity norm:

    .. math:: \\rho_{fb}(t) = \\|(I + \\Gamma_{fb}\\Upsilon_2 D(x_{j+1}))^{-1}\\|,\\qquad
              \\rho_{ff}(t) = \\|I - \\Gamma_{ff}\\Upsilon_{2,ff} D(x_j)\\|.

    The gains use the nominal model at the recorded states and inputs (the simulator evaluates
    D_nom at the measured q and the feedforward; for torque input D does not depend on the
    input). With a perfect model and Theorem 2's gains, rho_fb = 1/(1 + Ups_2) and rho_ff = epsilon.
    """
    _check_arm(plant, "plant")
    nominal = plant if nominal is None else _check_arm(nominal, "nominal")
    if nominal.n != plant.n or nominal.actuated != plant.actuated or nominal.input != plant.input:
        raise ValueError("nominal must have the same joints, actuation and input kind as the plant")
    trial = _check_trial("trial", trial, plant)
    previous = trial if previous is None else _check_trial("previous", previous, plant)
    ffg = float_tuple("ff_gains", ff_gains, length=3, nonnegative=True)
    if ffg[2] <= 0.0:
        raise ValueError(
            f"ff_gains[2] (Ups_r of the feedforward) must be positive for Theorem 2's Gamma_ff, got {ff_gains!r}"
        )
    eps = finite_float("epsilon", epsilon)
    if not 0.0 <= eps < 1.0:
        raise ValueError(f"epsilon must be in [0, 1), got {epsilon!r}")
    C = _output(plant, output)
    m = plant.m
    eye = np.eye(m)
    # feedback part along trial j+1
    Dp = decoupling_along(plant, C, trial.q, trial.u)
    if feedback is None:
        feedback = Feedback()
    elif not isinstance(feedback, Feedback):
        raise ValueError(f"feedback must be a Feedback, got {type(feedback).__name__}")
    if isinstance(feedback.gamma, str):
        Gfb = feedback.scale * np.linalg.inv(decoupling_along(nominal, C, trial.q, trial.u))
    else:
        Gfb = np.broadcast_to(feedback.gamma_matrix(m), Dp.shape)
    rho_fb = _batch_inf_norm(np.linalg.inv(eye + feedback.gains[2] * Gfb @ Dp))
    # feedforward part along trial j
    Dp_prev = decoupling_along(plant, C, previous.q, previous.u)
    Gff = (1.0 - eps) * np.linalg.inv(decoupling_along(nominal, C, previous.q, previous.u)) / ffg[2]
    rho_ff = _batch_inf_norm(eye - ffg[2] * Gff @ Dp_prev)
    K = min(rho_fb.size, rho_ff.size)
    return ConvergenceCheck(t=np.asarray(trial.t[:K], dtype=float).copy(), rho_fb=rho_fb[:K], rho_ff=rho_ff[:K])


# ---------------------------------------------------------------------------- Proposition 1
@dataclass(frozen=True, eq=False)
class StiffnessCheck(Summarized):
    """Stiffness change of the feedback along trials (Proposition 1, eqs. 5-6).

    Attributes
    ----------
    t : ndarray, shape (S,)
        Times [s] of the evaluated samples.
    trial : ndarray of int, shape (S,)
        Index of the trial each sample comes from.
    dtau_dq : ndarray, shape (S, m, n)
        Torque-equivalent ``d tau_fb / dq`` [N m/rad] of the feedback law at the recorded states.
    open_loop_stiffness : ndarray, shape (S, n, n)
        K: the springs' stiffness dT/dq at the recorded deflections [N m/rad].
    selector : ndarray, shape (n, m)
        The underactuation matrix S.
    beta : float
        The bound of (5)-(6) [N m/rad].
    method : str
        How d tau_fb/dq was obtained (``"finite differences of the feedback law"``).
    within_beta : bool
        Property: ``|K' - K|`` <= beta at every sample (eq. 5).
    """

    t: np.ndarray
    trial: np.ndarray
    dtau_dq: np.ndarray
    open_loop_stiffness: np.ndarray
    selector: np.ndarray
    beta: float
    method: str = "central finite differences of the feedback law at the recorded states"

    @property
    def closed_loop_stiffness(self) -> np.ndarray:
        """K' = K - S d tau_fb/dq [N m/rad], shape (S, n, n).

        The paper writes K + S d tau_fb/dq; with the input on the right-hand side of eq. (1) the
        restoring stiffness is K - S d tau_fb/dq. The distance ``|K' - K|`` is the same.
        """
        return self.open_loop_stiffness - self.selector[None] @ self.dtau_dq

    @property
    def distance(self) -> np.ndarray:
        """``|K' - K| = |S d tau_fb/dq|`` (infinity norm) per sample [N m/rad]."""
        return _batch_inf_norm(self.dtau_dq)

    @property
    def mean(self) -> float:
        """Average of ``|K' - K|`` over the samples [N m/rad] (the paper reports ~0.65 over its experiments)."""
        return float(np.mean(self.distance))

    @property
    def max(self) -> float:
        """Largest ``|K' - K|`` [N m/rad]."""
        return float(np.max(self.distance))

    @property
    def t_max(self) -> float:
        """Time [s] of the largest ``|K' - K|``."""
        return float(self.t[int(np.argmax(self.distance))])

    @property
    def within_beta(self) -> bool:
        """``|K' - K|`` <= beta at every sample (eq. 5)."""
        return bool(self.max <= self.beta)

    @property
    def fraction_exceeding(self) -> float:
        """Share of the samples with ``|K' - K|`` > beta."""
        return float(np.mean(self.distance > self.beta))

    def summary(self) -> str:
        """The verdict of Proposition 1 along the trials, one sentence.

        Returns
        -------
        str
        """
        s = (
            f"Stiffness change of the feedback (Proposition 1): |K' - K| averages {self.mean:.3g} N m/rad, "
            f"max {self.max:.3g} N m/rad at t = {self.t_max:.3g} s"
        )
        if self.within_beta:
            return s + f", within beta = {self.beta:g}."
        return s + f", above beta = {self.beta:g} on {100 * self.fraction_exceeding:.0f}% of the samples."

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the verdict, the statistics and every sample.

        Returns
        -------
        dict
            ``within_beta`` (bool), ``mean``, ``max``, ``t_max``, ``beta``,
            ``fraction_exceeding``, ``method``; ``t``, ``trial``, ``distance`` (S,),
            ``dtau_dq`` (S, m, n), ``open_loop_stiffness`` (S, n, n) and ``selector`` (n, m)
            as nested lists (NaN as None).
        """

        def floats(a):
            return np.where(np.isfinite(a), a, None).tolist()

        return dict(
            within_beta=self.within_beta,
            mean=floats(self.mean),
            max=floats(self.max),
            t_max=self.t_max,
            beta=self.beta,
            fraction_exceeding=self.fraction_exceeding,
            method=self.method,
            t=floats(self.t),
            trial=np.asarray(self.trial).astype(int).tolist(),
            distance=floats(self.distance),
            dtau_dq=floats(self.dtau_dq),
            open_loop_stiffness=floats(self.open_loop_stiffness),
            selector=floats(self.selector),
        )

    def plot(self, *, ax=None, **kw):
        """Draw ``|K' - K|`` along the trials against beta.

        Parameters
        ----------
        ax : Axes, optional
            Draw into these axes instead of a new figure.
        **kw
            Passed to :func:`compliant_ilc.plots.plot_stiffness_check`.

        Returns
        -------
        Figure
        """
        kw.setdefault("title", "Stiffness change of the feedback (Proposition 1)")
        return plots.plot_stiffness_check(self, ax=ax, **kw)


def _law_inputs(loop: SampledLoop, trial: Trial, yd: np.ndarray):
    """Filter states ``Z`` (K, 3, m) and the reference as the controller compares it, for ``loop``.

    In measured mode the recorded ``y_measured`` is the filter state the controller used, and
    the reference passes through the same filter from the same initial state (as in a trial);
    in model mode the filter plays no part.
    """
    if loop.measured:
        Z = np.ascontiguousarray(trial.y_measured, dtype=float)
        return Z, filtered_reference(yd, loop.Ad, loop.Bd, Z[0])
    return np.zeros((trial.q.shape[0], 3, loop.plant.m)), np.ascontiguousarray(yd, dtype=float)


def _loop(plant, nominal, C, fb, trial: Trial) -> SampledLoop:
    # with one sample the sample time is not recorded; it only enters the measured-mode filter,
    # whose first state is the recorded one whatever the sample time
    dt = trial.dt if math.isfinite(trial.dt) and trial.dt > 0 else 1.0
    return SampledLoop(plant, nominal, C, fb, dt)


def _check_status(status: np.ndarray, t: np.ndarray):
    bad = np.flatnonzero(status)
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"feedback: the feedback law (eqs. 7, 33-34) cannot be evaluated at the recorded state at "
            f"t = {t[k]:.3f} s ({STATUS_MESSAGES.get(int(status[k]), 'error')})"
        )


def feedback_input(
    plant: ArmParams,
    trial: Trial,
    *,
    nominal: ArmParams | None = None,
    output=None,
    feedback: Feedback | None = None,
    reference=None,
) -> np.ndarray:
    """Re-evaluate the feedback law at every recorded state of ``trial``: u_fb, shape (K, m).

    Parameters
    ----------
    plant : ArmParams
        The arm the trial was run on (its dynamics resolve y'' in model mode).
    trial : Trial
        The recorded trial: states, inputs and (measured mode) the filter's estimates.
    nominal : ArmParams, optional
        The controller's model (for Gamma = D_nom^{-1}); default the plant.
    output : "tip" or array_like
        Output weights the trial was run with (required).
    feedback : Feedback, optional
        The feedback law, default ``Feedback()``.
    reference : callable or array_like (K, 3, m)
        y_d and derivatives the trial was run with (required).

    Notes
    -----
    This is the closed-loop sample of the simulator (``kernels.closed_loop_sample``),
    evaluated at the recorded states with the measured positions equal to them: with the
    trial's own output, reference, feedback and nominal model and no measurement noise it
    gives ``trial.u_fb``, exactly but for the rounding of the feedforward ``u - u_fb``. It is
    the function whose q-derivative :func:`stiffness_change` takes.
    """
    _check_arm(plant, "plant")
    nominal = plant if nominal is None else _check_arm(nominal, "nominal")
    trial = _check_trial("trial", trial, plant)
    fb = _check_feedback(feedback)
    C = _output(plant, output)
    loop = _loop(plant, nominal, C, fb, trial)
    Z, YD = _law_inputs(loop, trial, _trial_reference(trial, reference, plant.m))
    _, ufb, _, status = loop.feedback_along(trial.q, trial.qd, Z, trial.u - trial.u_fb, YD)
    _check_status(status, trial.t)
    return ufb


def _check_feedback(feedback) -> Feedback:
    fb = Feedback() if feedback is None else feedback
    if not isinstance(fb, Feedback):
        raise ValueError(f"feedback must be a Feedback, got {type(fb).__name__}")
    return fb


def _trial_reference(trial: Trial, reference, m: int) -> np.ndarray:
    K = trial.q.shape[0]
    if reference is None:
        raise ValueError("reference is required: the reference y_d (callable or (K, 3, m)) the trial was run with")
    if callable(reference):
        yd = reference(trial.t, 2)
    else:
        yd = reference
    yd = np.asarray(yd, dtype=float)
    if yd.ndim == 2 and m == 1:
        yd = yd[:, :, None]
    if yd.ndim != 3 or yd.shape[0] < K or yd.shape[1] < 3 or yd.shape[2] != m:
        raise ValueError(f"reference must give shape ({K}, 3, {m}), got {yd.shape}")
    return np.ascontiguousarray(yd[:K, :3])


def stiffness_change(
    plant: ArmParams,
    trials,
    *,
    nominal: ArmParams | None = None,
    output=None,
    feedback: Feedback | None = None,
    beta: float = 2.0,
    reference=None,
    max_samples: int = 500,
    step: float = 1e-4,
) -> StiffnessCheck:
    """Stiffness change ``|S d tau_fb / dq|`` of the feedback along recorded trials (Proposition 1).

    Parameters
    ----------
    plant : ArmParams
        The arm the trials were run on.
    trials : Trial or sequence of Trial
        Recorded trials; the statistics pool all their samples.
    nominal : ArmParams, optional
        The controller's model (for Gamma = D_nom^{-1}); default the plant.
    output : "tip" or array_like
        Output weights the trials were run with (required).
    feedback : Feedback, optional
        The feedback law, default ``Feedback()`` (Theorem 2, Ups = (200, 40, 1)).
    beta : float
        Bound of (5)-(6) [N m/rad] (Sec. IV: 2).
    reference : callable or array_like (K, 3, m)
        y_d and derivatives the trials were run with (required).
    max_samples : int
        At most this many samples per trial are evaluated (evenly strided).
    step : float
        Finite-difference step [rad].

    Returns
    -------
    StiffnessCheck

    Raises
    ------
    ValueError
        When ``output`` or ``reference`` is missing, or the feedback law cannot be evaluated
        at a recorded state.

    Notes
    -----
    ``d u_fb / dq`` is taken by central finite differences of the simulator's closed-loop
    sample at each recorded state (``SampledLoop.stiffness_along``), holding q', y_d and
    u_ff fixed. In "model" mode that law is the implicit one,
    ``u_fb = Gamma(q) (sum_i Ups_i (y_d^(i) - y^(i)))`` with y'' the acceleration under
    ``u_ff + u_fb`` itself (eqs. 33-34), so its q-derivative includes the gravity and spring
    terms through y'' and the variation of Gamma = D^{-1}(x) (eq. 35). In "measured" mode the
    position estimate moves with the output (the filter's gain at zero frequency is 1) and the
    derivative estimates are held. The input's torque equivalent is ``tau = u`` for torque
    input and ``sigma_a(q_a - u) u`` (to first order) for a motor-equilibrium input. Then
    ``|K' - K| = |S d tau_fb/dq|`` (eq. 5, infinity norm) and Prop. 1 asks it to stay below
    beta. At the equilibrium this agrees with the analytic :attr:`ClosedLoop.stiffness_norm`.
    """
    _check_arm(plant, "plant")
    nominal = plant if nominal is None else _check_arm(nominal, "nominal")
    if nominal.n != plant.n or nominal.actuated != plant.actuated or nominal.input != plant.input:
        raise ValueError("nominal must have the same joints, actuation and input kind as the plant")
    if isinstance(trials, Trial):
        trials = [trials]
    if not isinstance(trials, Sequence) or not trials:
        raise ValueError(f"trials must be a Trial or a non-empty sequence of Trial, got {trials!r}")
    fb = _check_feedback(feedback)
    beta = finite_float("beta", beta, nonnegative=True)
    max_samples = positive_int("max_samples", max_samples)
    h = finite_float("step", step, positive=True)
    C = _output(plant, output)
    n = plant.n
    S = plant.S
    coeff, kappa = plant.elastic_coefficients
    ts, idx, dtau, Kopen = [], [], [], []
    for j, tr in enumerate(trials):
        tr = _check_trial(f"trials[{j}]", tr, plant)
        loop = _loop(plant, nominal, C, fb, tr)
        Z, YD = _law_inputs(loop, tr, _trial_reference(tr, reference, plant.m))
        K = tr.q.shape[0]
        ks = np.arange(0, K, max(1, int(np.ceil(K / max_samples))))
        q, u = tr.q[ks], tr.u[ks]
        du, status = loop.stiffness_along(q, tr.qd[ks], Z[ks], u - tr.u_fb[ks], YD[ks], step=h)
        _check_status(status, tr.t[ks])
        defl = q - tr.applied[ks] @ S.T if plant.input == "equilibrium" else q
        Kd = _el.elastic_stiffness(defl, coeff[None], kappa[None])  # (Ns, n)
        ts.append(tr.t[ks])
        idx.append(np.full(ks.size, j))
        dtau.append(du)
        Kopen.append(np.einsum("ki,ij->kij", Kd, np.eye(n)))
    return StiffnessCheck(
        t=np.concatenate(ts),
        trial=np.concatenate(idx),
        dtau_dq=np.concatenate(dtau),
        open_loop_stiffness=np.concatenate(Kopen),
        selector=S,
        beta=beta,
    )
