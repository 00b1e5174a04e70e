"""The learning loop: a plant's trials, a learner's updates, divergence detection; ``swing_up``."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._checks import choice, finite_float, positive_int, real_array
from ..analysis import AnalysisReport, analyze, design_output, stiffness_change
from ..analysis.linear import closed_loop_upright_poles
from ..model.params import ArmParams
from ..simulate.plant import Plant, SimulatedArm
from ..simulate.trial import Trial
from ..system.feedback import Feedback
from ..system.output import describe_output
from .base import Learner
from .result import LearningResult
from .run import KEEP_TRIALS, LearningInterrupted, LearningRun

__all__ = [
    "AssumptionWarning",
    "LearningInterrupted",
    "PreRunChecks",
    "default_output",
    "pre_run_analysis",
    "resume_learning",
    "run_learning",
    "sampled_loop_check",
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


@dataclass(frozen=True, eq=False)
class PreRunChecks:
    """The analysis reported before learning (:func:`pre_run_analysis`).

    Attributes
    ----------
    report : AnalysisReport or None
        The checks at the upright on the nominal model (None when they could not be made).
    sentences : list of str
        What they found, as the run reports it.
    sampled : str or None
        The sentence of an unstable sampled closed loop at the upright (:func:`sampled_loop_check`,
        also among ``sentences``), None when it is stable or was not checked.
    """

    report: AnalysisReport | None
    sentences: list[str]
    sampled: str | None = None


def pre_run_analysis(
    nominal: ArmParams,
    C: np.ndarray,
    yd: np.ndarray,
    fb_gains,
    feedback: Feedback | None = None,
    *,
    dt: float | None = None,
    plant: ArmParams | None = None,
) -> PreRunChecks:
    """The analysis reported before learning: A2 along the reference, A6 and the closed loop at the upright.

    Computed on the controller's nominal model by :func:`compliant_ilc.analysis.analyze`. With
    ``dt`` (and a feedback), also the loop that runs: the sampled closed loop at the upright
    (RK4 plant ``plant``, default the nominal, input held over a sample, the measured-mode
    filter included; :func:`sampled_loop_check`), when the continuous analysis finds it stable.
    """
    try:
        rep = analyze(nominal, output=C, fb_gains=fb_gains, feedback=feedback, yd=yd)
    except ValueError as exc:
        return PreRunChecks(None, [f"The assumption checks could not be made: {exc}"])
    sentences = list(rep.diagnostics)
    note = None
    if dt is not None and feedback is not None and rep.closed_loop_stable is not False:
        note = sampled_loop_check(plant if plant is not None else nominal, C, feedback, dt, nominal=nominal)
        if note is not None:
            sentences.append(note)
    return PreRunChecks(rep, sentences, note)


#: Halvings of dt tried to find a sample time at which the sampled closed loop is stable.
_DT_HALVINGS = 8


def sampled_loop_check(
    plant: ArmParams, C, feedback: Feedback, dt: float, *, nominal: ArmParams | None = None
) -> str | None:
    """A sentence when the sampled closed loop at the upright is unstable at ``dt``, else None.

    The poles are those of :func:`~compliant_ilc.analysis.linear.closed_loop_upright_poles`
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
        f"At the sample time dt = {dt:g} s the sampled closed loop at the upright (the arm under "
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
        Gives each trial's feedforward and learns from its record (``compliant_ilc.ilc.base``).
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
        ``iterations`` trials fit in 256 MiB (``KEEP_TRIALS``).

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
    res.stiffness_change = last_trial_stiffness(res)
    return res


def last_trial_stiffness(res: LearningResult) -> dict | None:
    """Proposition 1 along the last trial of a simulated run: the feedback's stiffness change.

    ``{"mean", "max"}`` of ``|S d tau_fb / d q|`` [N m/rad] over up to 200 evenly strided samples
    (:func:`~compliant_ilc.analysis.stiffness_change`); None without a feedback, for a robot's
    records (no true state) or a trial that stopped early.
    """
    last = res.trials[-1] if res.trials else None
    if res.feedback is None or not isinstance(last, Trial) or not last.ok:
        return None
    try:
        sc = stiffness_change(
            res.plant,
            last,
            nominal=res.nominal,
            output=res.C,
            feedback=res.feedback,
            reference=res.yd[: last.t.size],
            max_samples=200,
        )
    except (ValueError, TypeError):  # reported as missing, not fatal
        return None
    return {"mean": float(sc.mean), "max": float(sc.max)}
