"""Options of the norm-optimal learner (:class:`~compliant_ilc.ilc.norm_optimal.NormOptimalLearner`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import choice, finite_float, positive_int
from ..analysis.identification import PARAMETER_GROUPS
from ..system.feedback import Feedback
from .refine import REFINE_CHOICES

__all__ = ["FEEDBACK_CHOICES", "NormOptimalOptions"]

FEEDBACK_CHOICES = ("auto", "stabilizing", "paper", "none")


@dataclass(frozen=True)
class NormOptimalOptions:
    """Options of the norm-optimal learner (``method="norm-optimal"``; keywords of :func:`compliant_ilc.swing_up`).

    Parameters
    ----------
    track_weight : float
        Q: weight of the mean-square output error y_d - y over the whole trial [1/rad^2].
    state_weight : float
        Weight of the mean-square deviation of every joint from the upright over the hold
        (t > t_f) [1/rad^2].
    velocity_weight : float
        Weight of the mean-square joint velocities over the hold [s^2/rad^2].
    end_weight : float
        Weight of the final state deviation (``state_weight |q - q_up|^2 + velocity_weight |qd|^2``,
        averaged over the last ``end_window`` seconds) relative to the mean-square terms.
    end_window : float
        The end of the trial over which the final state deviation is averaged [s] (at least one
        sample). With measured angles one sample's deviation, and its smoothed velocity, are
        mostly noise; over 0.1 s at 1 kHz the noise averages down tenfold.
    state_ramp : bool
        Let the state weights rise linearly from 0 at t_f to their value at the end of the hold
        (True), or apply them uniformly over the hold.
    input_weight : float
        R: weight of the mean-square change of the feedforward ``u_{j+1} - u_j`` [1/input^2].
    effort_weight : float
        S: weight of the mean-square feedforward itself [1/input^2] (0: none).
    hold_rate_weight : float
        Weight of the mean-square rate of the feedforward over the hold [s^2/input^2], rising
        like the state weights (``state_ramp``): the input comes to rest with the arm. Without
        it the last samples of the input are free wherever their effect on the joints falls
        after the end of the trial (a motor servo's lag, the arm's inertia), and the learned
        input can whip away from the equilibrium input just before the trial ends.
    knot_spacing : float
        Spacing of the cubic B-spline knots of the feedforward correction [s].
    radius : float
        Initial trust radius: the RMS of the feedforward change per trial [input units].
    max_radius : float
        Largest trust radius [input units].
    min_radius : float
        Smallest trust radius. When rejected steps shrink the radius below it, learning has
        gone as far as the nominal model allows: if the best trial's tracking RMS is at most
        ``converged_rms`` the learner holds the best input from then on, otherwise the update
        raises ValueError (the run stops and says why).
    converged_rms : float
        See ``min_radius`` [rad].
    accept_ratio : float
        A trial's step is kept when (actual decrease) / (predicted decrease) exceeds this;
        otherwise the next trial starts again from the best feedforward with a smaller radius.
    stall_tol : float
        A step whose predicted decrease is below this fraction of the objective is judged by
        the objective alone (kept if it did not increase it) and leaves the radius unchanged:
        the learner has converged as far as the model resolves, and the ratio is noise.
    warm_start : int
        Before the first trial, up to this many updates on simulated trials of the nominal
        model itself (no plant trial is used); 0 starts from ``u0``.
    warm_rtol : float
        The warm start stops when a model trial improves the objective by less than this
        fraction.
    fd_step : float
        Central-difference step of the linearization.
    feedback : {"auto", "stabilizing", "paper", "none"} or Feedback
        In-trial feedback. ``"auto"``: the designed stabilizing feedback (``strategy="stabilizing"`` of
        :func:`~compliant_ilc.analysis.design.feedback.design_feedback`) when the output is non-minimum
        phase at the nominal upright, else the paper's (Theorem 2). ``fb_scale`` multiplies the chosen scale.
    fb_gamma : {"constant", "dinv"}
        Form of the designed stabilizing feedback (the ``gamma`` of
        :class:`~compliant_ilc.analysis.design.feedback.StabilizingOptions`).
    design_beta : float
        Proposition 1's bound on the designed feedback's stiffness change at the upright [N m/rad].
    design_uncertainty : float
        Parameter spread of the perturbed models the feedback design must also stabilize.
    design_draws : int
        Number of those perturbed models.
    refine : {"auto", True, False}
        Model refinement: before an update, refit the learner's nominal model on the last
        ``refine_records`` plant trials (:func:`compliant_ilc.analysis.identification.identify`,
        warm-started from the current estimate), keep the fit only when it explains those
        trials better than the current model, and linearize with it from then on. ``"auto"``
        refits after every trial whose tracking RMS exceeds ``refine_rms`` (a trial that
        already tracks well leaves the model alone), and never under a laboratory with effects
        (``lab``): the fit models the arm, not the servo, the delay or the friction, and would
        explain them by wrong arm parameters. True after every trial; False never.
        The estimates per trial are the learner's ``model_estimates``.
    refine_rms : float
        See ``refine`` [rad].
    refine_records : int
        Number of the most recent plant trials each refit uses.
    refine_segment : float
        Length of the refit's multiple-shooting segments [s].
    refine_params : tuple of str or None
        Parameter groups the refit frees (:data:`~compliant_ilc.analysis.identification.PARAMETER_GROUPS`;
        None: all identifiable ones).
    refine_warm : bool
        After a refit that halves the residual of the model the feedforward was planned on,
        run the warm start again on the refined model (up to ``warm_start`` model trials, from
        the best feedforward) before the next plant trial; that trial is kept only if it
        lowers the objective.
    """

    track_weight: float = 1.0
    state_weight: float = 1.0
    velocity_weight: float = 0.1
    end_weight: float = 1.0
    end_window: float = 0.1
    state_ramp: bool = True
    input_weight: float = 1e-6
    effort_weight: float = 0.0
    hold_rate_weight: float = 1.0
    knot_spacing: float = 0.05
    radius: float = 1.0
    max_radius: float = 20.0
    min_radius: float = 1e-6
    converged_rms: float = 1e-2
    accept_ratio: float = 0.0
    stall_tol: float = 1e-3
    warm_start: int = 30
    warm_rtol: float = 1e-2
    fd_step: float = 1e-6
    feedback: object = "auto"
    fb_gamma: str = "constant"
    design_beta: float = 2.0
    design_uncertainty: float = 0.25
    design_draws: int = 12
    refine: object = "auto"
    refine_rms: float = 1e-3
    refine_records: int = 3
    refine_segment: float = 0.5
    refine_params: tuple | None = None
    refine_warm: bool = True

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        for name in (
            "track_weight",
            "state_weight",
            "velocity_weight",
            "end_weight",
            "end_window",
            "effort_weight",
            "hold_rate_weight",
        ):
            set_(name, finite_float(name, getattr(self, name), nonnegative=True))
        for name in (
            "input_weight",
            "knot_spacing",
            "radius",
            "max_radius",
            "min_radius",
            "fd_step",
            "warm_rtol",
            "stall_tol",
            "converged_rms",
        ):
            set_(name, finite_float(name, getattr(self, name), positive=True))
        if not isinstance(self.state_ramp, (bool, np.bool_)):
            raise ValueError(f"state_ramp must be True or False, got {self.state_ramp!r}")
        set_("state_ramp", bool(self.state_ramp))
        if self.track_weight == 0.0:
            raise ValueError(f"track_weight must be positive, got {self.track_weight!r}")
        if self.max_radius < self.radius:
            raise ValueError(f"max_radius must be >= radius ({self.radius!r}), got {self.max_radius!r}")
        if self.min_radius >= self.radius:
            raise ValueError(f"min_radius must be < radius ({self.radius!r}), got {self.min_radius!r}")
        set_("accept_ratio", finite_float("accept_ratio", self.accept_ratio))
        if not 0.0 <= self.accept_ratio < 1.0:
            raise ValueError(f"accept_ratio must be in [0, 1), got {self.accept_ratio!r}")
        set_("warm_start", positive_int("warm_start", self.warm_start, minimum=0))
        if not isinstance(self.feedback, Feedback):
            choice("feedback", self.feedback, FEEDBACK_CHOICES)
        choice("fb_gamma", self.fb_gamma, ("constant", "dinv"))
        set_("design_beta", finite_float("design_beta", self.design_beta, positive=True))
        set_("design_uncertainty", finite_float("design_uncertainty", self.design_uncertainty, nonnegative=True))
        if self.design_uncertainty >= 1.0:
            raise ValueError(f"design_uncertainty must be in [0, 1), got {self.design_uncertainty!r}")
        set_("design_draws", positive_int("design_draws", self.design_draws, minimum=0))
        if isinstance(self.refine, np.bool_):
            set_("refine", bool(self.refine))
        if not any(self.refine is c or (isinstance(c, str) and self.refine == c) for c in REFINE_CHOICES):
            raise ValueError(f"refine must be 'auto', True or False, got {self.refine!r}")
        set_("refine_rms", finite_float("refine_rms", self.refine_rms, positive=True))
        set_("refine_records", positive_int("refine_records", self.refine_records))
        set_("refine_segment", finite_float("refine_segment", self.refine_segment, positive=True))
        if not isinstance(self.refine_warm, (bool, np.bool_)):
            raise ValueError(f"refine_warm must be True or False, got {self.refine_warm!r}")
        set_("refine_warm", bool(self.refine_warm))
        if self.refine_params is not None:
            groups = (self.refine_params,) if isinstance(self.refine_params, str) else tuple(self.refine_params)
            for g in groups:
                if g not in PARAMETER_GROUPS + ("theta_s",):
                    raise ValueError(f"refine_params must name groups among {PARAMETER_GROUPS}, got {g!r}")
            set_("refine_params", groups)
