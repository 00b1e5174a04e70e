"""The feedback design: one entry, :func:`design_feedback`, one result, :class:`FeedbackDesign`.

Every strategy designs an output feedback of the paper's form, ``u_fb = Gamma sum_i Ups_i e^(i)``
with ``Gamma = s D^{-1}`` (eqs. 7, 33), and differs in the loop it judges the candidates on:

- ``"upright"``: the continuous linearization at the equilibrium (eq. 33), Theorem 2's gains
  checked, either sign of Gamma, within Proposition 1's beta (Sec. III-D as a tool);
- ``"stabilizing"``: the sampled closed loop at the upright over the nominal and perturbed
  models, Gamma of the opposite sign, low gain: the feedback a non-minimum-phase output needs;
- ``"swing"``: the sampled closed loop along the first trial of the run and at the upright over
  a set of design models, measured-mode filter and laboratory included (``fb_gains="design"``).

Each strategy's options are a frozen dataclass (:data:`STRATEGIES`); ``design_feedback`` takes
them as keywords. The strategies live in private modules (``_upright``, ``_stabilizing``,
``_swing``); the helpers others need (the forms of the feedback, the swing design's outputs and
models) are re-exported here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..._checks import choice, options_from
from ...model.params import ArmParams
from ...system.feedback import Feedback
from .._results import Summarized, _num
from ..linear import ClosedLoop
from . import _stabilizing, _swing, _upright
from ._stabilizing import constant_form, scaled_feedback
from ._swing import alpha_candidates, alpha_weights, design_models, qbmove_twin
from ._upright import paper_form

__all__ = [
    "STRATEGIES",
    "FeedbackDesign",
    "StabilizingOptions",
    "SwingOptions",
    "UprightOptions",
    "alpha_candidates",
    "alpha_weights",
    "constant_form",
    "design_feedback",
    "design_models",
    "paper_form",
    "qbmove_twin",
    "scaled_feedback",
]


@dataclass(frozen=True, eq=False)
class FeedbackDesign(Summarized):
    """A feedback of the paper's form designed for an output, and what the design found.

    The first group of attributes is every strategy's; the others are the evidence of the
    strategy named (None, NaN or empty for the others).

    Attributes
    ----------
    strategy : {"upright", "stabilizing", "swing"}
        The strategy that designed it (:func:`design_feedback`).
    feedback : Feedback
        The designed feedback (the best found, also when it misses a requirement).
    stable : bool
        The stability verdict of the strategy: the linearized closed loop at the equilibrium is
        asymptotically stable ("upright"), the nominal's sampled loop at the upright is
        ("stabilizing"), the worst-case margin reaches ``min_margin`` ("swing").
    within_beta : bool
        Proposition 1's stiffness change is within beta.
    margin : float
        Stability margin [1/s]: ``-max Re(eig)`` of the linearized closed loop ("upright"), of the
        sampled loop at the upright, worst over the design's plants ("stabilizing"), ``-max``
        of the growth along the first trial and the upright's abscissa, worst over the design
        models ("swing").
    stiffness : float
        Proposition 1's ``|S d tau_fb/dq|`` [N m/rad]: at the equilibrium ("upright", "stabilizing"),
        its mean along the first trial, worst over the design models ("swing").
    beta : float
        The bound on it [N m/rad].
    evaluated : int
        Number of candidates evaluated.
    effective_gains : ndarray, shape (3,) or None
        ``k_i = s Ups_i / (1 + s Ups_2)``, through which alone the gains act at the upright
        (eq. 33) ("upright", "stabilizing").
    closed_loop, theorem2 : ClosedLoop or None
        "upright": the designed closed loop at the equilibrium, and the one with Theorem 2's choice
        (scale 1, the given ``fb_gains``).
    min_stabilizing_stiffness : float
        "upright": smallest ``|S d tau_fb/dq|`` among the stabilizing candidates searched [N m/rad]
        (NaN if none).
    output_description : str
        "upright": the output, in words.
    abscissa : float
        Largest real part [1/s] of the sampled closed loop's poles at the upright: the nominal's
        ("stabilizing"), the largest over the design models ("swing").
    robust_abscissa : float
        "stabilizing": the same, maximized over the nominal arm and its perturbed copies.
    zeros : ndarray or None
        "stabilizing": transmission zeros [1/s] of the output at the upright (open loop).
    weights : ndarray, shape (n,) or None
        "swing": output weights c of ``y = c q`` (``c_1 = 1``).
    growth, decay : float
        "swing": largest growth rate [1/s] of perturbations along the first trial,
        ``ln rho(Phi_w) / T_w`` of the product ``Phi_w`` of the sample Jacobians over windows of
        ``T_w`` seconds, and the mean decay rate (minus the mean over the windows of their worst
        growth rate).
    static_gain : float
        "swing": largest ``|d q / d u|`` at the closed-loop upright [rad per unit of input]: how
        far an input offset (a learned equilibrium input that is slightly off, measurement noise
        held in it) moves the arm from the upright.
    offset : float
        "swing": offset of the upright [rad] that the measurement noise held in the equilibrium
        input causes: the static gain times two standard deviations of the noise part of u_fb.
    stiffness_max : float
        "swing": the maximum of Proposition 1's stiffness change along the first trial [N m/rad].
    min_margin, max_static_gain : float
        "swing": the margin required [1/s] and the static gain allowed.
    window_t, window_growth : ndarray, shape (W,) or None
        "swing": start times [s] of the windows and the worst growth rate in each [1/s].
    models : int
        "swing": number of design models.
    elapsed : float
        "swing": wall time of the design [s]; with a learning check, of every candidate output's
        design and the check.
    check : tuple of (float, tuple or None, float, float, float, float)
        "swing", when the output (or the paper's feedforward gains) was chosen by a learning check
        (``swing_up(..., fb_gains="design")`` with ``output="auto"`` or several ``ff_gains``): per
        candidate, ``(alpha, ff_gains, rms, end_q, end_qd, score)`` of the last of ``check_trials``
        trials of the run's learner on the arm the nominal stands for (its qbMove twin, or the
        nominal itself) and a +-10% draw around it, the worse of the two: RMS over the
        transition [rad], ``max |q - q_up|`` [rad] and ``max |qd|`` [rad/s] at its end, and the
        largest of the three over its tolerance (0.01 rad, 0.05 rad, 0.1 rad/s; below 1: swung
        up); ``ff_gains`` is None when they were not among the candidates. Empty otherwise.
    check_trials : int
        Trials of that check (0 without one).
    ff_gains : tuple of 3 floats or None
        The paper's feedforward gains the check chose (None when they were not among its candidates).
    reused : bool
        "swing", through ``swing_up(..., fb_gains="design")``: the design is an earlier run's, made
        for the same nominal model, output, reference, laboratory, noise, seed and law, or for
        another law that designs the output with the same arguments (``compliant_ilc.ilc.designed``
        keeps the last few in the process, and in a ``design_store`` directory for other
        processes); ``elapsed`` is then that run's design time, not this one's, or with a
        learning check among outputs whose designs were all reused, the time of this run's check.
    static_ok, theorem2_ok : bool or None
        Properties: the static gain is within its bound ("swing"); Theorem 2's choice stabilizes
        the upright within beta ("upright"); None where the strategy does not judge it.
    meets : bool
        Property: stable, within beta, and the static gain within its bound where there is one.
    """

    strategy: str
    feedback: Feedback
    stable: bool
    within_beta: bool
    margin: float
    stiffness: float
    beta: float
    evaluated: int = 0
    effective_gains: np.ndarray | None = None
    closed_loop: ClosedLoop | None = None
    theorem2: ClosedLoop | None = None
    min_stabilizing_stiffness: float = math.nan
    output_description: str = ""
    abscissa: float = math.nan
    robust_abscissa: float = math.nan
    zeros: np.ndarray | None = None
    weights: np.ndarray | None = None
    growth: float = math.nan
    decay: float = math.nan
    static_gain: float = math.nan
    offset: float = math.nan
    stiffness_max: float = math.nan
    min_margin: float = math.nan
    max_static_gain: float = math.nan
    window_t: np.ndarray | None = None
    window_growth: np.ndarray | None = None
    models: int = 0
    elapsed: float = 0.0
    check: tuple = ()
    check_trials: int = 0
    ff_gains: tuple | None = None
    reused: bool = False

    @property
    def static_ok(self) -> bool | None:
        """The static gain at the upright is within its bound ("swing"; None where the strategy sets none)."""
        if math.isnan(self.max_static_gain):
            return None
        return bool(self.static_gain <= self.max_static_gain)

    @property
    def theorem2_ok(self) -> bool | None:
        """Theorem 2's choice stabilizes the upright within beta ("upright"; None where it was not checked)."""
        t2 = self.theorem2
        if t2 is None:
            return None
        return bool(t2.stable and t2.stiffness_norm <= self.beta)

    @property
    def meets(self) -> bool:
        """Margin, stiffness change and (where bounded) static gain all meet their requirements."""
        return self.stable and self.within_beta and self.static_ok is not False

    def summary(self) -> str:
        """The design in words, one sentence or item per line (the strategy's own account).

        Returns
        -------
        str
        """
        return _MODULES[self.strategy].summary(self)

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the design: what every strategy gives, and the strategy's own fields.

        Returns
        -------
        dict
            ``strategy``, ``feedback``, the verdicts ``stable``, ``within_beta``, ``static_ok``,
            ``theorem2_ok`` (None where not judged) and ``meets``, ``margin`` [1/s], ``stiffness``
            and ``beta`` [N m/rad], ``evaluated``; and the strategy's numbers: "upright": ``gains``,
            ``gamma``, ``scale``, ``effective_gains``, ``rho_fb``, ``closed_loop_eigenvalues``,
            ``theorem2`` (its own ``stable`` and ``within_beta``), ``min_stabilizing_stiffness``;
            "stabilizing": ``effective_gains``,
            ``abscissa``, ``robust_abscissa`` [1/s], ``stiffness``, ``beta`` [N m/rad], ``zeros``
            as ``[[re, im], ...]`` (its ``feedback`` without a model); "swing": ``weights``,
            ``growth``, ``decay``, ``abscissa`` [1/s], ``static_gain``, ``offset`` [rad],
            ``stiffness_max`` [N m/rad], ``min_margin``, ``max_static_gain``, ``window_t`` [s],
            ``window_growth`` [1/s], ``models``, ``elapsed`` [s], ``check``, ``check_trials``,
            ``ff_gains`` and ``reused``.
        """
        common = dict(
            strategy=self.strategy,
            feedback=self.feedback.to_dict(),
            stable=bool(self.stable),
            within_beta=bool(self.within_beta),
            static_ok=self.static_ok,
            theorem2_ok=self.theorem2_ok,
            meets=self.meets,
            margin=_num(self.margin),
            stiffness=_num(self.stiffness),
            beta=_num(self.beta),
            evaluated=int(self.evaluated),
        )
        return {**common, **_MODULES[self.strategy].to_dict(self)}

    def plot(self, *, ax=None, **kw):
        """Draw the design's picture: the closed-loop eigenvalues under the designed feedback and
        Theorem 2's ("upright"), the growth rate per window along the first trial against the
        required margin ("swing").

        Parameters
        ----------
        ax : Axes, optional
            Draw into these axes instead of a new figure.
        **kw
            Passed to :func:`compliant_ilc.plots.plot_eigenvalues` or
            :func:`compliant_ilc.plots.plot_growth`.

        Returns
        -------
        Figure

        Raises
        ------
        ValueError
            For the "stabilizing" strategy, which keeps no picture.
        """
        draw = getattr(_MODULES[self.strategy], "plot", None)
        if draw is None:
            raise ValueError(f"the {self.strategy!r} feedback design has no picture")
        return draw(self, ax=ax, **kw)


_MODULES: dict[str, Any] = {"upright": _upright, "stabilizing": _stabilizing, "swing": _swing}


@dataclass(frozen=True)
class UprightOptions:
    """Options of the ``"upright"`` strategy: the linearization at the equilibrium (eq. 33).

    Parameters
    ----------
    fb_gains : sequence of 3 floats
        Theorem 2's ``(Ups_0, Ups_1, Ups_2)`` to check; the design keeps its Ups_0 (> 0) as the
        normalization of the result.
    q_bar : array_like, shape (n,), optional
        Equilibrium (default the upright).
    """

    fb_gains: Any = (200.0, 40.0, 1.0)
    q_bar: Any = None


@dataclass(frozen=True)
class StabilizingOptions:
    """Options of the ``"stabilizing"`` strategy: the sampled loop at the upright, opposite sign.

    Parameters
    ----------
    fb_gains : sequence of 3 floats
        ``(Ups_0, Ups_1, Ups_2)``; their scale is scanned first, and ``Ups_0`` (> 0) normalizes
        the result.
    mode : {"model", "measured"}
        Feedback evaluation (see :class:`Feedback`); the measured-mode filter is part of the loop.
    bandwidth : float
        Measured-mode filter corner [rad/s].
    dt : float
        Sample time [s]: the loop is designed as sampled, as it runs.
    uncertainty : float
        The design's plants are the nominal arm and ``draws`` copies with every parameter
        scaled by a factor in [1 - uncertainty, 1 + uncertainty] (Gamma from the nominal).
    draws : int
        Number of perturbed plants.
    seed : int
        Seed of the perturbed plants.
    margin : float
        Required worst-case stability margin [1/s] over the design's plants.
    gamma : {"constant", "dinv"}
        Form of the result: ``Gamma = s D^{-1}(x)`` along the motion ("dinv", Theorem 2's form
        with the opposite sign) or the constant ``Gamma = s D^{-1}(x_up)`` of the upright
        ("constant", Remark 4's form). Both have the same poles at the upright; they differ
        away from it, where D(x) of a non-minimum-phase output may cross zero during a
        swing (the tip angle of the 3-DoF arm does) and ``s D^{-1}(x)`` then explodes.
    candidates : sequence of Feedback
        Further candidates to consider (e.g. the "upright" design's), in the "dinv" form.
    """

    fb_gains: Any = (200.0, 40.0, 1.0)
    mode: str = "model"
    bandwidth: float = 40.0
    dt: float = 1e-3
    uncertainty: float = 0.25
    draws: int = 12
    seed: int = 0
    margin: float = 0.5
    gamma: str = "constant"
    candidates: Any = ()


@dataclass(frozen=True, eq=False)
class SwingOptions:
    """Options of the ``"swing"`` strategy: the sampled loop along the first trial and at the upright.

    Parameters
    ----------
    yd : array_like, shape (K, 3, 1)
        The reference and its two derivatives at the samples of a trial (eq. 39). Required.
    u0 : array_like, shape (K, 1)
        The feedforward of the first trial (the run's initial guess). Required.
    dt : float
        Sample time [s] of the trials.
    mode : {"model", "measured"}
        Feedback evaluation; in measured mode the derivative filter is part of the loop.
    bandwidth : float
        Measured-mode filter corner [rad/s].
    sign : {1, -1}
        ``Gamma = sign D^{-1}``: 1 is Theorem 2's; -1 the opposite sign that a non-minimum-phase
        output (the tip) needs at the upright.
    min_margin : float
        Required worst-case margin [1/s].
    max_static_gain : float
        Allowed ``max |d q / d u|`` at the closed-loop upright (rad per unit of input).
    uncertainty, draws, seed : float, int, int
        Draws around each base model (:func:`design_models`).
    models : sequence of ArmParams, optional
        The design models instead of :func:`design_models`'s.
    window : float
        Window [s] over which the sample Jacobians are multiplied.
    refine : int
        Function evaluations of the local refinement (Nelder-Mead on ``alpha`` and ``log Ups``).
    noise : float
        Standard deviation of the position measurement noise [rad]. In measured mode it
        passes the filter into the feedback; held in the equilibrium input after a trial, it
        offsets the upright by about the static gain times two of its standard deviations,
        which the design keeps below 0.02 rad.
    gamma : {"auto", "dinv", "constant"}
        ``Gamma = sign D^{-1}(x)`` along the motion, or held at its upright value (Remark 4's
        constant form; D(x) of a non-minimum-phase output may cross zero along a swing).
        ``"auto"``: "dinv" for ``sign = 1``; for ``sign = -1`` both forms are searched and the
        better design is kept (the constant form where D(x) nears zero along the swing, D^{-1}(x)
        where the joints stiffen with their deflection, as qbMove joints do: a constant Gamma
        then multiplies the feedback torque mid-swing by the stiffening, and with it Proposition
        1's stiffness change).
    lab : Lab or {"ideal", "testbed"}, optional
        Laboratory effects of the trials (:class:`~compliant_ilc.system.lab.Lab`): the design's
        trials and linearizations run with them (servo, delay, controller period, friction);
        its encoder noise adds to ``noise``.
    gamma_model : "auto" or ArmParams or None
        The model whose ``D(x)`` Gamma inverts (``Feedback.model``); None: the nominal.
        ``"auto"``: for the linear-springs model of a qbMove arm, its qbMove twin (see
        :func:`design_models`), else the nominal. On qbMove joints the torque of a radian of
        theta_e grows with the deflection, by up to four times mid-swing; the linear springs'
        ``D^{-1}`` does not know it and multiplies Proposition 1's stiffness change by as much,
        the twin's ``D^{-1}(x)`` divides it out.
    """

    yd: Any = None
    u0: Any = None
    dt: float = 1e-3
    mode: str = "measured"
    bandwidth: float = 40.0
    sign: float = 1.0
    min_margin: float = 1.0
    max_static_gain: float = 3.0
    uncertainty: float = 0.1
    draws: int = 1
    seed: int = 0
    models: Any = None
    window: float = 0.25
    refine: int = 24
    noise: float = 0.0
    gamma: str = "auto"
    lab: Any = None
    gamma_model: Any = "auto"


#: Strategy name -> its options (frozen dataclass).
STRATEGIES: dict[str, type] = {"upright": UprightOptions, "stabilizing": StabilizingOptions, "swing": SwingOptions}


def _options(strategy: str, options: dict):
    return options_from(STRATEGIES[strategy], f"the {strategy!r} feedback design", options)


def design_feedback(
    arm: ArmParams, *, strategy: str = "upright", output="tip", beta: float = 2.0, **options
) -> FeedbackDesign:
    """Design an output feedback of the paper's form for an output, by one of three strategies.

    Parameters
    ----------
    arm : ArmParams
        The model the design works on (the controller's nominal model; the design never sees
        the plant).
    strategy : {"upright", "stabilizing", "swing"}
        Where the candidates are judged (see ``compliant_ilc.analysis.design.feedback``):
        the linearization at the equilibrium, the sampled loop at the upright over perturbed
        models (opposite sign), or the sampled loop along the first trial over design models.
    output : "tip", array_like or "auto"
        Output weights (n,) or matrix (m, n); ``"tip"`` is ``y = q_1 + ... + q_n`` (eq. 37).
        ``"auto"`` ("swing" only) designs ``alpha`` of ``y = q_1 + alpha (q_2 + ... + q_n)``
        jointly with the gains, among the alphas whose upright zeros lie left of -0.5 1/s
        (Assumption A6); "swing" needs weights of that form and one input.
    beta : float
        Bound on Proposition 1's stiffness change ``|S d tau_fb/dq|`` [N m/rad]: at the
        equilibrium ("upright", "stabilizing"), its mean along the first trial ("swing").
    **options
        The strategy's options: :class:`UprightOptions`, :class:`StabilizingOptions` or
        :class:`SwingOptions` (``yd`` and ``u0`` required).

    Returns
    -------
    FeedbackDesign

    Raises
    ------
    ValueError
        For a bad argument; "stabilizing" when no feedback of its form stabilizes the nominal
        arm's upright; "swing" when no candidate keeps the first trial of every design model
        within the state bounds.
    TypeError
        For an option the strategy does not have.

    Notes
    -----
    ``u_fb = s D^{-1}(x) sum_i Ups_i (y_d^(i) - y^(i))`` (eqs. 7, 33) acts at the upright through
    the effective gains ``k_i = s Ups_i / (1 + s Ups_2)``. "upright" searches k on the
    linearization (a grid over both signs, then Nelder-Mead), keeping ``|S d tau_fb/dq| <= beta``
    and maximizing the margin -max Re(eig(A + B K)). "stabilizing" searches ``s < 0`` on the
    poles ``ln(lambda) / dt`` of the sampled loop (RK4 plant, input held over a sample) of the
    nominal and perturbed arms, for the largest worst-case margin within beta. "swing" scores
    ``(alpha, Ups)`` by the first trial of each design model (it must stay within the state
    bounds), the growth of perturbations along it (products of the sample Jacobians over
    windows), the sampled loop at the upright (abscissa and static gain) and Proposition 1 along
    the trial, screening a grid and refining with Nelder-Mead.
    """
    choice("strategy", strategy, tuple(STRATEGIES))
    fields = _MODULES[strategy].design(arm, output, beta, _options(strategy, options))
    return FeedbackDesign(strategy=strategy, **fields)
