"""The learning loop: a plant's trials, a learner's updates, divergence detection; ``swing_up``."""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from .._checks import choice, finite_float, float_tuple, positive_int, real_array
from .._limits import MAX_DOFS, TRIAL_BUDGET, format_bytes, require_memory, swing_up_bytes, trial_bytes
from ..analysis import AnalysisReport, analyze, design_output
from ..analysis.design.feedback import FeedbackDesign as SwingFeedbackDesign
from ..analysis.linear import closed_loop_upright_poles
from ..model.arm_json import arm_to_dict
from ..model.params import ArmParams
from ..simulate.disturbance import DisturbedArm, InputDisturbance
from ..simulate.mujoco_plant import ENGINES, MujocoArm, import_mujoco
from ..simulate.plant import Plant, SimulatedArm
from ..simulate.trial import simulate, time_grid
from ..system.feedback import FEEDBACK_MODES, Feedback, paper_feedback
from ..system.lab import Lab, as_lab
from ..system.output import describe_output, output_matrix
from ..system.reference import MinimumJerk
from .base import Learner, Problem, feedback_dict, get_method, method_options, options_dict
from .designed import designed_feedback
from .guesses import INITIAL_GUESSES
from .guesses import initial_guess as make_initial_guess
from .result import LearningResult
from .run import KEEP_TRIALS, LearningInterrupted, LearningRun

__all__ = [
    "AssumptionWarning",
    "LearningInterrupted",
    "check_run_size",
    "default_output",
    "pre_run_analysis",
    "resume_learning",
    "run_learning",
    "sampled_loop_check",
    "swing_up",
]


class AssumptionWarning(UserWarning):
    """An assumption of the paper (A6, a stabilizing feedback) fails for a law that needs it."""


def default_output(arm: ArmParams, fb_gains=(200.0, 40.0, 1.0)) -> np.ndarray:
    """The weights used by ``output="auto"``: the analysis's designed minimum-phase output.

    :func:`~compliant_ilc.analysis.design_output` picks c = (1, alpha, ..., alpha) with stable
    zero dynamics at the upright and the largest closed-loop margin under Theorem 2's feedback.
    Falls back to ``(1, 0.5, ..., 0.5)`` when no admissible output is found or the design does
    not cover the arm (it needs a single input at joint 1).
    """
    try:
        d = design_output(arm, fb_gains=fb_gains)
        if d.admissible:
            return np.asarray(d.weights, dtype=float).ravel()
    except ValueError:
        pass
    w = np.full(arm.n, 0.5)
    w[0] = 1.0
    return w


def pre_run_analysis(
    nominal: ArmParams,
    C: np.ndarray,
    yd: np.ndarray,
    fb_gains,
    feedback: Feedback | None = None,
    *,
    dt: float | None = None,
    plant: ArmParams | None = None,
) -> tuple[AnalysisReport | None, list[str]]:
    """The analysis reported before learning: A2 along the reference, A6 and the closed loop at the upright.

    Computed on the controller's nominal model by :func:`compliant_ilc.analysis.analyze`. With
    ``dt`` (and a feedback), also the loop that runs: the sampled closed loop at the upright
    (RK4 plant ``plant``, default the nominal, input held over a sample, the measured-mode
    filter included; :func:`sampled_loop_check`), when the continuous analysis finds it stable.
    Returns the report (None when it could not be made) and its sentences.
    """
    try:
        rep = analyze(nominal, output=C, fb_gains=fb_gains, feedback=feedback, yd=yd)
    except ValueError as exc:
        return None, [f"The assumption checks could not be made: {exc}"]
    sentences = list(rep.diagnostics)
    if dt is not None and feedback is not None and rep.closed_loop_stable is not False:
        note = sampled_loop_check(plant if plant is not None else nominal, C, feedback, dt, nominal=nominal)
        if note is not None:
            sentences.append(note)
    return rep, sentences


#: Halvings of dt tried to find a sample time at which the sampled closed loop is stable.
_DT_HALVINGS = 8
#: How the sentence of an unstable sampled loop begins.
_SAMPLED_PREFIX = "At the sample time"


def sampled_loop_check(
    plant: ArmParams, C, feedback: Feedback, dt: float, *, nominal: ArmParams | None = None
) -> str | None:
    """A sentence when the sampled closed loop at the upright is unstable at ``dt``, else None.

    The poles are those of :func:`~compliant_ilc.analysis.stabilize.closed_loop_upright_poles`
    (``ln(lambda) / dt`` of the one-sample map linearized at the upright, measured-mode filter
    included). When they are unstable, ``dt`` is halved up to 8 times to name the sample time
    the loop needs; a continuous loop that is stable can still be unstable once sampled when
    the feedback's gains are high for the sample time.
    """

    def abscissa(h):
        try:
            poles = closed_loop_upright_poles(plant, C, feedback, nominal=nominal, dt=h)
        except (ValueError, np.linalg.LinAlgError):
            return math.nan
        return float(np.max(poles.real)) if poles.size and np.all(np.isfinite(poles)) else math.inf

    a = abscissa(dt)
    if not a >= 0.0:  # stable, or the check could not be made (NaN)
        return None
    text = (
        f"{_SAMPLED_PREFIX} dt = {dt:g} s the sampled closed loop at the upright (the arm under "
        "this feedback; RK4, input held over a sample"
        + (", measured-mode filter included" if feedback.mode == "measured" else "")
        + f") is unstable: largest ln(lambda)/dt real part {a:+.3g} 1/s, so the trials will blow up near the "
        "upright."
    )
    h = dt
    for _ in range(_DT_HALVINGS):
        h /= 2.0
        if abscissa(h) < 0.0:
            return text + f" It is stable at dt = {h:g} s (halving dt): use that sample time, or lower feedback gains."
    differs = nominal is not None and nominal != plant
    return text + (
        f" It is still unstable at dt = {h:g} s, so the sampling is not the cause: the loop itself is "
        "unstable with this arm"
        + (" (the feedback comes from a nominal model that differs from it)" if differs else "")
        + "."
    )


def explain_stop(nominal: ArmParams, C: np.ndarray, rep: AnalysisReport | None) -> list[str]:
    """Why learning can fail for this output and feedback, from the analysis at the upright."""
    out: list[str] = []
    if rep is None:
        return out
    if not rep.minimum_phase:
        worst = max(rep.zero_dynamics.eigenvalues, key=lambda z: z.real)
        out.append(
            f"Why: {describe_output(C)} is non-minimum phase at the upright (zero-dynamics eigenvalue "
            f"{worst.real:+.3g}, Assumption A6 fails). The paper's causal update follows the sign of D, "
            "opposite to the low-frequency gain, and cannot converge."
        )
    if rep.closed_loop_stable is False and rep.closed_loop is not None:
        worst = max(rep.closed_loop.eigenvalues, key=lambda z: z.real)
        out.append(f"The in-trial feedback does not stabilize the upright (closed-loop eigenvalue {worst.real:+.3g}).")
    if out and C.shape[0] == 1:
        try:
            d = design_output(nominal)
            if d.admissible:
                out.append(
                    f"What works: a minimum-phase output such as {d.description} (output='auto'), or the "
                    "tip output with method='norm-optimal'."
                )
        except ValueError:
            pass
    return out


#: Findings of the pre-run analysis that make a law needing a minimum-phase output warn.
_WARN_CODES = ("A6", "closed-loop-unstable")


def run_learning(
    plant: Plant,
    learner: Learner,
    *,
    C,
    yd,
    tf: float,
    iterations: int,
    nominal: ArmParams,
    feedback: Feedback | None = None,
    arm: ArmParams | None = None,
    settle: float = 2.0,
    divergence_factor: float = 10.0,
    diagnostics: list | None = None,
    config: dict | None = None,
    method: str = "",
    progress: Callable[[int, int, float], None] | None = None,
    on_trial: Callable[[LearningRun], None] | None = None,
    keep_trials: str = "all",
) -> LearningResult:
    """Run ``iterations`` trials of ``plant``, updating ``learner`` between them.

    Parameters
    ----------
    plant : Plant
        Runs one trial from a feedforward and returns its record
        (:class:`~compliant_ilc.simulate.plant.SimulatedArm`, or a robot).
    learner : Learner
        Gives each trial's feedforward and learns from its record (:mod:`compliant_ilc.ilc.base`).
    C : array_like, shape (m, n)
        Output matrix of the tracked output.
    yd : ndarray, shape (K, 3, m)
        Reference and derivatives at the samples of a trial.
    tf : float
        End of the transition [s]; the RMS per iteration is over [0, tf], later samples are the hold.
    iterations : int
        Number of trials J >= 1.
    nominal : ArmParams
        The controller's model (its upright is the target of the end-state checks).
    feedback : Feedback, optional
        The in-trial feedback the plant applies (recorded in the result for the analysis).
    arm : ArmParams, optional
        The simulated arm when it is known (default: ``plant.arm`` of a simulated plant, else ``nominal``).
    settle : float
        Seconds of continuation after the last trial with the learned equilibrium input held and
        the feedback on (a simulated plant only; 0 to skip).
    divergence_factor : float
        Stop when the RMS exceeds this multiple of the first trial's (and 0.05 rad).
    diagnostics : list of str, optional
        Sentences to start the result's diagnostics with.
    config : dict, optional
        The run's configuration (JSON-ready), kept in the result.
    method : str
        Name of the learning law, kept in the result.
    progress : callable, optional
        ``progress(j, J, rms)`` after every trial.
    on_trial : callable, optional
        ``on_trial(run)`` with the :class:`~compliant_ilc.ilc.run.LearningRun` after every
        trial, once the learner has learned from it: the moment to checkpoint the run
        (:class:`~compliant_ilc.ilc.store.RunDirectory`); :func:`resume_learning` continues it.
    keep_trials : {"all", "ends", "auto"}
        Keep every trial's arrays, only the first and the last, or every trial while
        ``iterations`` trials fit in 256 MiB (:data:`~compliant_ilc.ilc.run.KEEP_TRIALS`).

    Returns
    -------
    LearningResult
        The errors are the true ones when the plant is simulated (its trials know the true
        output), the measured ones otherwise.

    Raises
    ------
    LearningInterrupted
        On Ctrl-C, with the result of the finished iterations (a ``KeyboardInterrupt``).
    """
    iterations = positive_int("iterations", iterations)
    tf = finite_float("tf", tf, positive=True)
    settle = finite_float("settle", settle, nonnegative=True)
    divergence_factor = finite_float("divergence_factor", divergence_factor, positive=True)
    choice("keep_trials", keep_trials, KEEP_TRIALS)
    if not hasattr(plant, "run"):
        raise TypeError(f"plant must have a run(u_ff) method (a Plant), got {type(plant).__name__}")
    if not hasattr(learner, "feedforward") or not hasattr(learner, "update"):
        raise TypeError(f"learner must have feedforward() and update(record) (a Learner), got {type(learner).__name__}")
    for name, fn in (("progress", progress), ("on_trial", on_trial)):
        if fn is not None and not callable(fn):
            raise TypeError(f"{name} must be callable, got {fn!r}")
    if arm is None:
        arm = plant.arm if isinstance(plant, SimulatedArm) else nominal
    C = np.atleast_2d(real_array("C", C))
    yd = real_array("yd", yd, shape=(None, 3, C.shape[0]), min_rows=2)
    run = LearningRun(
        plant,
        learner,
        C=C,
        yd=yd,
        tf=tf,
        iterations=iterations,
        nominal=nominal,
        feedback=feedback,
        arm=arm,
        settle=settle,
        divergence_factor=divergence_factor,
        diagnostics=list(diagnostics or []),
        config=dict(config or {}),
        method=method,
        keep=keep_trials,
    )
    return resume_learning(run, progress=progress, on_trial=on_trial)


def resume_learning(
    run: LearningRun,
    *,
    iterations: int | None = None,
    progress: Callable[[int, int, float], None] | None = None,
    on_trial: Callable[[LearningRun], None] | None = None,
) -> LearningResult:
    """Continue a learning run (from :func:`run_learning`'s ``on_trial``, or a checkpoint) to its end.

    A run restored from a checkpoint taken after a trial gives the numbers of the run that
    was not stopped. ``iterations`` sets a new number of iterations, e.g. more trials for a run
    that completed (:meth:`LearningRun.extend`); the trials then are those of a run started
    with that number. Other parameters and errors as in :func:`run_learning`.
    """
    if not isinstance(run, LearningRun):
        raise TypeError(f"run must be a LearningRun, got {type(run).__name__}")
    if iterations is not None:
        run.extend(iterations)
    res = run.run(progress=progress, on_trial=on_trial)
    if res.diverged and run.report is not None:
        res.diagnostics.extend(explain_stop(run.nominal, run.C, run.report))
    return res


_SWING_UP_KEYWORDS = (
    "output",
    "iterations",
    "tf",
    "hold",
    "dt",
    "fb_gains",
    "initial_guess",
    "noise",
    "uncertainty",
    "seed",
    "method",
    "mode",
    "fb_scale",
    "nominal",
    "settle",
    "divergence_factor",
    "bandwidth",
    "progress",
    "on_start",
    "on_trial",
    "on_phase",
    "keep_trials",
    "engine",
    "lab",
    "disturbance",
)

#: The choices of ``nominal=`` by name: the plant itself, or the paper's experimental model.
NOMINALS = ("plant", "linear-springs")


def _ff_choices(method_opts: dict, method: str, fb_gains) -> tuple | None:
    """Several ``ff_gains`` triples: the candidates of the learning check of ``fb_gains="design"``.

    Takes them out of ``method_opts`` (the law's options get the first until the check
    chooses); ``None`` for a single triple or none.
    """
    g = method_opts.get("ff_gains")
    seq = (list, tuple, np.ndarray)
    if not isinstance(g, seq) or not any(isinstance(c, seq) for c in g):
        return None
    choices = tuple(float_tuple(f"ff_gains[{i}]", c, length=3, nonnegative=True) for i, c in enumerate(g))
    method_opts["ff_gains"] = choices[0]
    if len(choices) == 1:
        return None
    if method != "paper" or not (isinstance(fb_gains, str) and fb_gains == "design"):
        raise ValueError(
            f"ff_gains: several triples (candidates of the learning check) need method='paper' and "
            f"fb_gains='design', got method={method!r}, fb_gains={fb_gains!r}"
        )
    return choices


def swing_up(
    arm: ArmParams | int = 2,
    *,
    output="auto",
    iterations: int = 15,
    tf: float = 5.0,
    hold: float = 0.0,
    dt: float = 1e-3,
    fb_gains=(200.0, 40.0, 1.0),
    initial_guess: str = "zero",
    noise: float = 0.0,
    uncertainty: float = 0.0,
    seed: int = 0,
    method: str = "paper",
    mode: str | None = None,
    fb_scale: float = 1.0,
    nominal: ArmParams | str | None = None,
    settle: float = 2.0,
    divergence_factor: float = 10.0,
    bandwidth: float = 40.0,
    progress: Callable[[int, int, float], None] | None = None,
    on_start: Callable[[list], None] | None = None,
    on_trial: Callable[[LearningRun], None] | None = None,
    on_phase: Callable[[str], None] | None = None,
    keep_trials: str = "auto",
    engine: str = "ours",
    lab: Lab | str | None = None,
    disturbance: InputDisturbance | None = None,
    **method_opts,
) -> LearningResult:
    """Learn the swing-up of ``arm`` from hanging (q = 0) to the upright by iterative learning.

    Parameters
    ----------
    arm : ArmParams or int
        The simulated plant, or a number of links for :meth:`ArmParams.paper`.
    output : "auto", "tip" or sequence of float
        The output y = c q that follows the minimum-jerk reference from 0 to pi (eq. 39).
        ``"tip"`` is the paper's tip angle (eq. 37), non-minimum phase at the upright of the
        paper's arm; ``"auto"`` is the analysis's designed minimum-phase output.
    iterations : int
        Number of trials J >= 1.
    tf, hold : float
        Duration of the transition and of the hold at pi after it [s].
    dt : float
        Sample time and RK4 step [s].
    fb_gains : sequence of 3 floats or "design"
        Ups_fb (Table I, "Feedback"): weights of the position, velocity and acceleration errors
        of the in-trial feedback. ``"design"`` chooses them (and, with ``output="auto"``, the
        output's weight alpha) on the sampled closed loop of the trials along the swing, over
        the nominal model, its qbMove twin and draws around them
        (:func:`~compliant_ilc.analysis.swing_design.design_swing_feedback`); for an output
        that is non-minimum phase at the nominal upright, with Gamma = -D^-1; for the
        linear-springs model of a qbMove arm, Gamma inverts the qbMove twin's D(x). With
        ``output="auto"`` each candidate alpha gets its own design and a learning check (the
        run's learner on the twin or the nominal, :func:`~compliant_ilc.ilc.designed.learning_check`)
        chooses among them. The design's summary is among the diagnostics before learning, and
        ``config["fb_design"]`` holds it.
    initial_guess : {"zero", "reference", "computed-torque"}
        u_0 (Sec. IV-A, eq. 40), computed from the nominal model.
    noise : float
        Standard deviation of the measurement noise on each joint position [rad] (paper: 0.03).
    uncertainty : float
        delta in [0, 1): every nominal parameter is the plant's times a factor drawn in
        [1 - delta, 1 + delta] (paper: 0.25); changes the gains and u_0, not the plant.
    seed : int
        Seeds the model draw and the noise; the same seed gives the same numbers.
    method : str
        The learning law by its registered name (:func:`compliant_ilc.ilc.base.method_names`):
        ``"paper"`` (eqs. 7-8), ``"norm-optimal"``, or the classic laws ``"p-type"``,
        ``"pd-type"``, ``"gradient"``, ``"inversion"`` (:mod:`compliant_ilc.ilc.classic`).
    mode : {"model", "measured"}, optional
        Feedback evaluation (see :class:`Feedback`); "measured" also estimates the output
        derivatives for the update offline from the measured positions. Default "measured"
        with a laboratory that has any effect (``lab=``), else "model".
    fb_scale : float
        Multiplies Gamma_fb (1 = Theorem 2; 0 switches the feedback off).
    nominal : ArmParams or {"plant", "linear-springs"}, optional
        The controller's model before uncertainty: the plant (default, ``"plant"``), the paper's
        experimental model ``"linear-springs"`` (each qbMove a linear spring of its
        zero-deflection stiffness, :meth:`ArmParams.linearized_springs`), or an arm of the
        plant's joints, actuation and input kind.
    settle : float
        Seconds of continuation after the last trial with the learned equilibrium input and the
        feedback, to check the arm stays upright (0 to skip).
    divergence_factor : float
        Stop when the RMS exceeds this multiple of the first trial's (and 0.05 rad).
    bandwidth : float
        Measured-mode derivative filter corner [rad/s].
    progress : callable, optional
        ``progress(j, J, rms)`` after every trial.
    on_start : callable, optional
        ``on_start(diagnostics)`` with the pre-run assumption checks, before the first trial.
    on_trial : callable, optional
        ``on_trial(run)`` after every trial (see :func:`run_learning`): the moment to checkpoint
        the :class:`~compliant_ilc.ilc.run.LearningRun`, which :func:`resume_learning` continues.
    on_phase : callable, optional
        ``on_phase(text)`` when a phase before the trials starts (output design, loading or
        compiling the kernels, assumption checks, the learner's set-up and warm start).
    keep_trials : {"auto", "all", "ends"}
        The trials whose arrays the result keeps: every one while ``iterations`` trials fit in
        256 MiB (``"auto"``), every one, or the first and the last.
    engine : {"ours", "mujoco"}
        What integrates the trials: the library's compiled RK4 simulator
        (:class:`~compliant_ilc.simulate.plant.SimulatedArm`), or MuJoCo from the arm's MJCF
        (:class:`~compliant_ilc.simulate.mujoco_plant.MujocoArm`, the optional extra ``mujoco``).
        The learner, the in-trial controller and the analysis keep the library's model either way;
        a ``lab`` acts on both engines.
    lab : Lab or {"ideal", "testbed"}, optional
        Laboratory effects of the plant's trials (:class:`~compliant_ilc.system.lab.Lab`;
        ``"testbed"`` is the paper's testbed, :meth:`Lab.testbed`). Its input range must hold
        the input that keeps the plant upright; the learners keep their feedforward inside
        the range and rate (and report how much of it they had to clip). ``None``: ideal.
    disturbance : InputDisturbance, optional
        An unmeasured input disturbance in every trial (pulses that differ from trial to trial;
        :class:`~compliant_ilc.simulate.disturbance.InputDisturbance`); the continuation runs without it.
    **method_opts
        Options of the learning law: the fields of its options dataclass
        (:class:`~compliant_ilc.ilc.paper.PaperOptions`: ``ff_gains``, ``epsilon``, ``gain_rule``,
        ``derivatives``, ``q_filter``; with ``fb_gains="design"``, ``ff_gains`` may be several
        triples, and the learning check chooses one of them with the output;
        :class:`~compliant_ilc.ilc.norm_optimal.NormOptimalOptions`;
        the classic laws' :class:`~compliant_ilc.ilc.classic.PTypeOptions`, ``PDTypeOptions``,
        ``GradientOptions``, ``InversionOptions``).

    Returns
    -------
    LearningResult

    Raises
    ------
    TypeError
        For a keyword that is neither one of the above nor an option of ``method``.
    ValueError
        For a value that is not acceptable, before any trial is run: among them a run whose
        estimated memory (samples, links, iterations, trials kept) exceeds what the machine
        has available, and an arm of more than 40 links (the analysis at the upright).
    LearningInterrupted
        On Ctrl-C during the trials, with the result of the finished iterations.

    Warns
    -----
    AssumptionWarning
        With a law that needs a minimum-phase output and a stabilizing feedback (the paper's),
        when the output is non-minimum phase at the upright or the feedback does not stabilize
        it (the run then usually stops early, and says why); with any law, when the sampled
        closed loop at the upright is unstable at ``dt`` (:func:`sampled_loop_check`).
    """
    t_start = time.perf_counter()
    if isinstance(arm, (int, np.integer)) and not isinstance(arm, bool):
        arm = ArmParams.paper(int(arm))
    if not isinstance(arm, ArmParams):
        raise ValueError(f"arm must be an ArmParams or a number of links, got {arm!r}")
    law = get_method(method)
    ff_choices = _ff_choices(method_opts, method, fb_gains)
    try:
        options = method_options(method, **method_opts)
    except TypeError as exc:
        raise TypeError(f"swing_up: {exc} (the keywords of swing_up itself: {', '.join(_SWING_UP_KEYWORDS)})") from None
    iterations = positive_int("iterations", iterations)
    tf = finite_float("tf", tf, positive=True)
    hold = finite_float("hold", hold, nonnegative=True)
    dt = finite_float("dt", dt, positive=True)
    design_fb = isinstance(fb_gains, str)
    if design_fb:
        choice("fb_gains", fb_gains, ("design",))
        fb_gains = (200.0, 40.0, 1.0)  # until the design replaces them
    else:
        fb_gains = float_tuple("fb_gains", fb_gains, length=3, nonnegative=True)
    choice("initial_guess", initial_guess, INITIAL_GUESSES)
    noise = finite_float("noise", noise, nonnegative=True)
    uncertainty = finite_float("uncertainty", uncertainty, nonnegative=True)
    if uncertainty >= 1.0:
        raise ValueError(f"uncertainty must be in [0, 1), got {uncertainty!r}")
    lab = as_lab(lab)
    if mode is None:
        mode = "measured" if lab is not None and not lab.ideal else "model"
    choice("mode", mode, FEEDBACK_MODES)
    fb_scale = finite_float("fb_scale", fb_scale)
    seed = positive_int("seed", seed, minimum=0)
    settle = finite_float("settle", settle, nonnegative=True)
    divergence_factor = finite_float("divergence_factor", divergence_factor, positive=True)
    bandwidth = finite_float("bandwidth", bandwidth, positive=True)
    choice("keep_trials", keep_trials, KEEP_TRIALS)
    choice("engine", engine, ENGINES)
    if engine == "mujoco":
        try:
            import_mujoco()
        except ImportError:
            raise ValueError(
                "engine='mujoco' needs MuJoCo, which is not installed: pip install -e '.[mujoco]'"
            ) from None
        arm.to_mjcf(dt=dt)  # refuses, naming the field, an arm MuJoCo cannot express
    if disturbance is not None and not isinstance(disturbance, InputDisturbance):
        raise ValueError(f"disturbance must be an InputDisturbance or None, got {disturbance!r}")
    if engine == "mujoco" and disturbance is not None:
        raise ValueError("disturbance is applied by the library's simulator only: use engine='ours'")
    for name, fn in (("progress", progress), ("on_start", on_start), ("on_trial", on_trial), ("on_phase", on_phase)):
        if fn is not None and not callable(fn):
            raise TypeError(f"{name} must be callable, got {fn!r}")
    nominal_label = "plant" if nominal is None else nominal if isinstance(nominal, str) else "given"
    if isinstance(nominal, str):
        choice("nominal", nominal, NOMINALS)
        nominal = arm.linearized_springs() if nominal == "linear-springs" else None
    if nominal is not None:
        if not isinstance(nominal, ArmParams):
            raise ValueError(f"nominal must be an ArmParams, 'plant' or 'linear-springs', got {nominal!r}")
        if nominal.n != arm.n or nominal.actuated != arm.actuated or nominal.input != arm.input:
            raise ValueError("nominal must be an ArmParams with the joints, actuation and input kind of the arm")
    if lab is not None:
        lab.samples("delay", dt)  # whole samples of dt, else ValueError naming the field
        lab.samples("controller_period", dt)
        lab.friction(arm.n)
        lab.check_input("input that holds the plant upright", arm.equilibrium_input(arm.upright()), arm.input)
    check_run_size(
        arm,
        tf=tf,
        hold=hold,
        dt=dt,
        iterations=iterations,
        settle=settle,
        method=method,
        options=options,
        noise=noise,
        mode=mode,
        keep_trials=keep_trials,
    )
    phase = on_phase if on_phase is not None else (lambda text: None)

    ss = np.random.SeedSequence(seed)
    s_model, s_noise = ss.spawn(2)
    base = arm if nominal is None else nominal
    nom = base.perturbed(np.random.default_rng(s_model), uncertainty) if uncertainty > 0 else base
    out_label: str | list[float]
    phase("loading the compiled simulator (compiled on the first run, up to a minute)")
    t_load = time.perf_counter()
    simulate(
        arm,
        np.zeros((2, arm.m)),
        dt=dt,
        output="tip",
        reference=np.zeros((2, 3, arm.m)),
        feedback=paper_feedback(fb_gains, mode=mode),
        nominal=nom,
    )  # two samples: compiles or loads the kernels
    if time.perf_counter() - t_load > 2.0:
        phase(f"compiled the simulator in {time.perf_counter() - t_load:.0f} s (cached for the next runs)")
    fb_design: SwingFeedbackDesign | None = None
    if design_fb:
        phase("designing the feedback on the sampled closed loop along the swing")
        fb_design, fb_gains, fb_scale, output, options = designed_feedback(
            nom,
            arm,
            output,
            tf=tf,
            hold=hold,
            dt=dt,
            mode=mode,
            bandwidth=bandwidth,
            fb_scale=fb_scale,
            initial_guess=initial_guess,
            method=method,
            options=options,
            seed=seed,
            noise=noise,
            lab=lab,
            iterations=iterations,
            ff_choices=ff_choices,
            phase=phase,
        )
    if engine == "mujoco":
        phase("loading MuJoCo and the compiled controller of its trials (compiled on the first run)")
        MujocoArm(
            arm, reference=np.zeros((2, 3, arm.m)), dt=dt, feedback=paper_feedback(fb_gains, mode=mode), nominal=nom
        ).run(np.zeros((2, arm.m)))
    if isinstance(output, str) and output == "auto":
        phase("designing a minimum-phase output")
        w = default_output(nom, fb_gains=fb_gains)
        C = output_matrix(arm, w)
        out_label = "auto"
    else:
        C = output_matrix(arm, output)
        out_label = output if isinstance(output, str) else [float(x) for x in np.ravel(output)]
    y_up = C @ arm.upright()
    reference = MinimumJerk(y_i=tuple(C @ np.zeros(arm.n)), y_f=tuple(y_up), tf=tf, hold=hold)
    t = time_grid(tf + hold, dt)
    yd = reference(t, 2)
    config: dict[str, Any]  # JSON-ready; the feedback is added below
    config = dict(
        dofs=arm.n,
        output=out_label,
        weights=[list(map(float, r)) for r in C],
        iterations=iterations,
        tf=tf,
        hold=hold,
        dt=dt,
        fb_gains="design" if design_fb else list(fb_gains),
        initial_guess=initial_guess,
        noise=noise,
        uncertainty=uncertainty,
        seed=seed,
        method=method,
        mode=mode,
        fb_scale=fb_scale,
        bandwidth=bandwidth,
        elastic=arm.elastic,
        input=arm.input,
        settle=settle,
        method_options=options_dict(options),
        engine=engine,
        nominal=nominal_label,
        lab=None if lab is None else lab.to_dict(),
    )
    if nominal_label == "given":  # the controller's model, readable by --nominal FILE.json
        config["nominal_arm"] = arm_to_dict(nom)
    if disturbance is not None:
        config["disturbance"] = dataclasses.asdict(disturbance)
    diagnostics = [f"Output: {describe_output(C)}."]
    if engine == "mujoco":
        diagnostics.append(
            f"Engine: MuJoCo {import_mujoco().__version__} integrates the trials (RK4, step {dt:g} s, the arm's MJCF); "
            "the learner and the in-trial controller use the library's model."
        )
    if lab is not None:
        diagnostics.append(f"{lab.summary()} (the trials' laboratory; {mode}-mode feedback).")
    if fb_design is not None:
        config["fb_design"] = fb_design.to_dict()
        diagnostics += [line.strip() for line in fb_design.summary().split("\n")]
    u0 = make_initial_guess(initial_guess, nom, C, yd)
    phase(
        f"setting up the {method} learner"
        + (" (feedback design and warm start on the nominal model)" if method == "norm-optimal" else "")
    )
    problem = Problem(
        nominal=nom,
        C=C,
        yd=yd,
        dt=dt,
        tf=tf,
        u0=u0,
        fb_gains=fb_gains,
        fb_scale=fb_scale,
        mode=mode,
        bandwidth=bandwidth,
        on_phase=on_phase,
        lab=lab,
        fb_model=None if fb_design is None else fb_design.feedback.model,
    )
    setup = law.build(problem, options)
    feedback = setup.feedback
    config["feedback"] = feedback_dict(feedback)
    diagnostics.extend(setup.notes)
    phase("checking the assumptions at the upright (continuous and sampled closed loop)")
    rep, sentences = pre_run_analysis(nom, C, yd, fb_gains, feedback, dt=dt, plant=arm)
    diagnostics += sentences
    bad = []
    if law.needs_minimum_phase and rep is not None:
        bad = [f.message for f in rep.problems() if f.code in _WARN_CODES]
    bad += [x for x in sentences if x.startswith(_SAMPLED_PREFIX)]
    if bad:
        warnings.warn(" ".join(bad), AssumptionWarning, stacklevel=2)
    if on_start is not None:
        on_start(list(diagnostics))
    if engine == "mujoco":
        make: Any = MujocoArm
    elif disturbance is not None:
        make = functools.partial(DisturbedArm, disturbance=disturbance)
    else:
        make = SimulatedArm
    plant = make(
        arm,
        reference=yd,
        dt=dt,
        output=C,
        feedback=feedback,
        nominal=nom,
        noise=noise,
        seed=np.random.default_rng(s_noise),
        lab=lab,
    )
    run = LearningRun(
        plant,
        setup.learner,
        C=C,
        yd=yd,
        tf=tf,
        iterations=iterations,
        nominal=nom,
        feedback=feedback,
        arm=arm,
        settle=settle,
        divergence_factor=divergence_factor,
        diagnostics=diagnostics,
        config=config,
        method=method,
        keep=keep_trials,
    )
    run.report = rep
    run.elapsed = time.perf_counter() - t_start  # the design and any warm start count
    return resume_learning(run, progress=progress, on_trial=on_trial)


def check_run_size(
    arm: ArmParams,
    *,
    tf: float,
    hold: float,
    dt: float,
    iterations: int,
    settle: float = 0.0,
    method: str = "paper",
    options=None,
    noise: float = 0.0,
    mode: str = "model",
    keep_trials: str = "auto",
) -> None:
    """Refuse (ValueError, with the numbers) a swing-up too large for this machine, before allocating.

    The arm may have at most :data:`~compliant_ilc._limits.MAX_DOFS` links (the analysis at the
    upright), and the run's estimated memory (:func:`~compliant_ilc._limits.swing_up_bytes`:
    samples per trial, links, iterations, the trials kept, the learner's working arrays, the
    continuation) must fit in 80% of the memory available now.
    """
    if arm.n > MAX_DOFS:
        raise ValueError(
            f"the arm has {arm.n} links; the analysis at the upright is limited to {MAX_DOFS} "
            "(its 2n x 2n linearization loses accuracy beyond)"
        )
    K = int(round((tf + hold) / dt)) + 1
    Kc = int(round(settle / dt)) + 1 if settle > 0 else 0
    knot = getattr(options, "knot_spacing", 0.0) or 0.0
    nbasis = int(round((tf + hold) / knot)) + 3 if knot > 0 else 0
    keep = keep_trials
    if keep == "auto":
        keep = "all" if trial_bytes(arm.n, arm.m, K, noise=noise > 0) * iterations <= TRIAL_BUDGET else "ends"
    need = swing_up_bytes(
        arm.n,
        arm.m,
        K,
        iterations,
        keep=keep,
        method=method,
        continuation=Kc,
        noise=noise > 0,
        measured=mode == "measured",
        nbasis=nbasis,
    )
    kept = iterations if keep == "all" else min(iterations, 2)
    require_memory(
        "this run",
        need,
        detail=f"{K} samples per trial of {format_bytes(trial_bytes(arm.n, arm.m, K, noise=noise > 0))}, "
        f"{kept} trial{'s' if kept != 1 else ''} kept" + (f", {Kc} samples of continuation" if Kc else ""),
        hint="shorten tf, hold or settle, use a larger dt, or keep fewer trials",
    )
