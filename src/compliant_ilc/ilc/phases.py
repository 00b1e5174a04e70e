"""``swing_up``: a :class:`~compliant_ilc.ilc.spec.SwingUpSpec` run through its phases.

1. :func:`design_run`: the controller's nominal model, the designed feedback (``fb_gains="design"``),
   the output, the reference and the first input (:class:`Design`);
2. :func:`build_controller`: the learning law built for that design, with its in-trial feedback,
   and the assumption checks before the first trial (:class:`Controller`);
3. :func:`build_plant`: the engine's plant that runs the trials;
4. :func:`run_phase`: the trials and the learner's updates (:class:`~compliant_ilc.ilc.run.LearningRun`).

Each phase is a pure function of the spec and of what the phases before it gave, so a caller can
run them one by one (a lab session stops after the second and runs the trials on its robot).
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._limits import TRIAL_BUDGET, format_bytes, require_memory, swing_up_bytes, trial_bytes
from ..analysis import AnalysisReport
from ..analysis.design.feedback import FeedbackDesign
from ..analysis.identification.excited import ExcitedFit, identify_by_excitation
from ..model.params import ArmParams
from ..simulate.engines import get_engine
from ..simulate.plant import Plant
from ..simulate.trial import simulate, time_grid
from ..system.feedback import paper_feedback
from ..system.output import describe_output, output_matrix
from ..system.reference import MinimumJerk
from .base import Problem, Setup, feedback_dict, options_dict
from .designed import designed_feedback
from .guesses import initial_guess as make_initial_guess
from .loop import AssumptionWarning, default_output, pre_run_analysis, resume_learning
from .result import LearningResult
from .run import LearningRun
from .spec import SwingUpSpec

__all__ = [
    "Callbacks",
    "Controller",
    "Design",
    "build_controller",
    "build_plant",
    "check_run_size",
    "design_run",
    "learning_run",
    "run_phase",
    "swing_up",
]


@dataclass(frozen=True)
class Callbacks:
    """What a run tells its caller while it runs (each optional).

    Attributes
    ----------
    progress : callable
        ``progress(j, J, rms)`` after every trial.
    on_start : callable
        ``on_start(diagnostics)`` with the pre-run assumption checks, before the first trial.
    on_trial : callable
        ``on_trial(run)`` after every trial (see :func:`~compliant_ilc.ilc.loop.run_learning`): the
        moment to checkpoint the :class:`~compliant_ilc.ilc.run.LearningRun`, which
        :func:`~compliant_ilc.ilc.loop.resume_learning` continues.
    on_phase : callable
        ``on_phase(text)`` when a phase before the trials starts (output design, loading or
        compiling the kernels, assumption checks, the learner's set-up and warm start).
    """

    progress: Callable[[int, int, float], None] | None = None
    on_start: Callable[[list], None] | None = None
    on_trial: Callable[[LearningRun], None] | None = None
    on_phase: Callable[[str], None] | None = None

    def __post_init__(self):
        for f in dataclasses.fields(self):
            fn = getattr(self, f.name)
            if fn is not None and not callable(fn):
                raise TypeError(f"{f.name} must be callable, got {fn!r}")

    def phase(self, text: str) -> None:
        """Announce a phase (nothing without ``on_phase``)."""
        if self.on_phase is not None:
            self.on_phase(text)


@dataclass(frozen=True, eq=False)
class Design:
    """What the design phase gives a run (:func:`design_run`).

    Attributes
    ----------
    nominal : ArmParams
        The controller's model: the spec's nominal, drawn within its uncertainty.
    C : ndarray, shape (m, n)
        Output matrix of the tracked output.
    yd : ndarray, shape (K, 3, m)
        The reference and its first two derivatives at the samples of a trial.
    u0 : ndarray, shape (K, m)
        The first trial's input (the initial guess).
    fb_gains : tuple of 3 floats
        Ups_fb of the in-trial feedback (the spec's, or the design's).
    fb_scale : float
        The feedback's scale (the spec's, times the design's).
    options : dataclass
        The learning law's options (with the design's choices: the feedforward gains the
        learning check chose, the norm-optimal method's designed feedback).
    output_label : str or list of float
        The output as the spec names it (``"auto"`` stays ``"auto"``).
    fb_design : FeedbackDesign or None
        The feedback design of ``fb_gains="design"`` (its ``"swing"`` strategy).
    identification : ExcitedFit or None
        The identification phase's fit (``identify``), whose model is ``nominal`` (before
        the uncertainty's draw).
    diagnostics : tuple of str
        The sentences of the design: the output, the engine, the laboratory, the design's summary.
    noise_seed : numpy.random.SeedSequence
        The seed of the plant's measurement noise.
    """

    nominal: ArmParams
    C: np.ndarray
    yd: np.ndarray
    u0: np.ndarray
    fb_gains: tuple
    fb_scale: float
    options: Any
    output_label: str | list
    fb_design: FeedbackDesign | None
    diagnostics: tuple[str, ...]
    noise_seed: np.random.SeedSequence = field(repr=False)
    identification: ExcitedFit | None = None

    def to_dict(self) -> dict[str, Any]:
        """What the design chose, JSON-ready (a run's ``design`` in ``summary.json``)."""
        out: dict[str, Any] = dict(
            output=self.output_label,
            weights=[[float(x) for x in r] for r in self.C],
            fb_gains=[float(g) for g in self.fb_gains],
            fb_scale=float(self.fb_scale),
            method_options=options_dict(self.options),
        )
        if self.fb_design is not None:
            out["fb_design"] = self.fb_design.to_dict()
        if self.identification is not None:
            out["identification"] = self.identification.to_dict()
        return out


@dataclass(frozen=True, eq=False)
class Controller:
    """The learning law built for a design, and the checks before the first trial (:func:`build_controller`).

    Attributes
    ----------
    setup : Setup
        The learner, its in-trial feedback and the law's notes.
    report : AnalysisReport or None
        The assumption checks at the upright (None when they could not be made).
    diagnostics : tuple of str
        Every sentence a run reports before its first trial (the design's, the law's, the checks').
    """

    setup: Setup
    report: AnalysisReport | None
    diagnostics: tuple[str, ...]


def check_run_size(spec: SwingUpSpec) -> None:
    """Refuse (ValueError, with the numbers) a swing-up too large for this machine, before allocating.

    The run's estimated memory (``swing_up_bytes``: samples per trial,
    links, iterations, the trials kept, the learner's working arrays, the continuation) must fit
    in 80% of the memory available now. (The number of links is the spec's own check.)
    """
    spec = spec.resolved()
    arm, task, run = spec.arm, spec.task, spec.run
    K = task.samples
    Kc = int(round(task.settle / task.dt)) + 1 if task.settle > 0 else 0
    options = spec.learning.law_options()
    knot = getattr(options, "knot_spacing", 0.0) or 0.0
    nbasis = int(round(task.duration / knot)) + 3 if knot > 0 else 0
    noise = spec.noise > 0
    keep = run.keep_trials
    if keep == "auto":
        keep = "all" if trial_bytes(arm.n, arm.m, K, noise=noise) * run.iterations <= TRIAL_BUDGET else "ends"
    need = swing_up_bytes(
        arm.n,
        arm.m,
        K,
        run.iterations,
        keep=keep,
        linearized=spec.law.linearizes_trial,
        continuation=Kc,
        noise=noise,
        measured=spec.feedback.mode == "measured",
        nbasis=nbasis,
    )
    kept = run.iterations if keep == "all" else min(run.iterations, 2)
    require_memory(
        "this run",
        need,
        detail=f"{K} samples per trial of {format_bytes(trial_bytes(arm.n, arm.m, K, noise=noise))}, "
        f"{kept} trial{'s' if kept != 1 else ''} kept" + (f", {Kc} samples of continuation" if Kc else ""),
        hint="shorten tf, hold or settle, use a larger dt, or keep fewer trials",
    )


def design_run(spec: SwingUpSpec, callbacks: Callbacks | None = None) -> Design:
    """Phase 1: the nominal model (identified first with ``identify``), the feedback design, the output,
    the reference and u_0."""
    cb = callbacks if callbacks is not None else Callbacks()
    spec = spec.resolved()
    arm, task, fb = spec.arm, spec.task, spec.feedback
    s_model, s_noise = np.random.SeedSequence(spec.run.seed).spawn(2)
    base = spec.nominal_model()
    fit: ExcitedFit | None = None
    if spec.identify != "off":
        cb.phase(f"identifying the nominal model: {spec.identify} excitation trials on the arm, then the fit")
        fit = identify_by_excitation(
            arm, base, recordings=int(spec.identify), lab=spec.lab, noise=spec.noise, dt=task.dt
        )
        base = fit.arm
    nom = base.perturbed(np.random.default_rng(s_model), spec.uncertainty) if spec.uncertainty > 0 else base
    fb_gains = (200.0, 40.0, 1.0) if fb.designed else fb.gains  # until the design replaces them
    _load_simulator(arm, nom, fb_gains, spec, cb)
    options, fb_scale, output = spec.learning.law_options(), fb.scale, spec.output
    fb_design: FeedbackDesign | None = None
    if fb.designed:
        cb.phase("designing the feedback on the sampled closed loop along the swing")
        fb_design, fb_gains, fb_scale, output, options = designed_feedback(
            nom,
            arm,
            output,
            tf=task.tf,
            hold=task.hold_seconds,
            dt=task.dt,
            mode=fb.mode,
            bandwidth=fb.bandwidth,
            fb_scale=fb_scale,
            initial_guess=spec.learning.initial_guess,
            method=spec.learning.method,
            options=options,
            seed=spec.run.seed,
            noise=spec.noise,
            lab=spec.lab,
            iterations=spec.run.iterations,
            ff_choices=spec.learning.ff_candidates,
            phase=cb.phase,
            beta=fb.beta,
        )
    engine = get_engine(spec.engine)
    if engine.warm_up is not None:
        cb.phase(engine.warm_up_text)
        engine.warm_up(arm, task.dt, paper_feedback(fb_gains, mode=fb.mode), nom)
    if isinstance(output, str) and output == "auto":
        cb.phase("designing a minimum-phase output")
        C = output_matrix(arm, default_output(nom, fb_gains=fb_gains))
    else:
        C = output_matrix(arm, output)
    label = output if isinstance(output, str) else [float(x) for x in np.ravel(output)]
    reference = MinimumJerk(
        y_i=tuple(C @ np.zeros(arm.n)), y_f=tuple(C @ arm.upright()), tf=task.tf, hold=task.hold_seconds
    )
    yd = reference(time_grid(task.duration, task.dt), 2)
    return Design(
        nominal=nom,
        C=C,
        yd=yd,
        u0=make_initial_guess(spec.learning.initial_guess, nom, C, yd),
        fb_gains=tuple(fb_gains),
        fb_scale=fb_scale,
        options=options,
        output_label=label,
        fb_design=fb_design,
        diagnostics=tuple(_design_sentences(spec, C, fb_design, fit)),
        noise_seed=s_noise,
        identification=fit,
    )


def _load_simulator(arm, nom, fb_gains, spec: SwingUpSpec, cb: Callbacks) -> None:
    """Two samples of a trial: compiles the simulator's kernels, or loads them from the cache."""
    cb.phase("loading the compiled simulator (compiled on the first run, up to a minute)")
    t_load = time.perf_counter()
    simulate(
        arm,
        np.zeros((2, arm.m)),
        dt=spec.task.dt,
        output="tip",
        reference=np.zeros((2, 3, arm.m)),
        feedback=paper_feedback(fb_gains, mode=spec.feedback.mode),
        nominal=nom,
    )
    if time.perf_counter() - t_load > 2.0:
        cb.phase(f"compiled the simulator in {time.perf_counter() - t_load:.0f} s (cached for the next runs)")


def _design_sentences(spec: SwingUpSpec, C, fb_design, fit: ExcitedFit | None) -> list[str]:
    out = [*spec.notes, f"Output: {describe_output(C)}."]
    if fit is not None:
        out.append(fit.sentence())
    engine_note = get_engine(spec.engine).describe(spec.task.dt)
    if engine_note:
        out.append(engine_note)
    if spec.lab is not None:
        out.append(f"{spec.lab.summary(spec.arm.input)} (the trials' laboratory; {spec.feedback.mode}-mode feedback).")
    if fb_design is not None:
        out += [line.strip() for line in fb_design.summary().split("\n")]
    return out


#: Findings of the pre-run analysis that make a law needing a minimum-phase output warn.
_WARN_CODES = ("A6", "closed-loop-unstable")


def build_controller(spec: SwingUpSpec, design: Design, callbacks: Callbacks | None = None) -> Controller:
    """Phase 2: the learning law for the design, its in-trial feedback, and the checks at the upright.

    Warns (:class:`~compliant_ilc.ilc.loop.AssumptionWarning`) when a law that needs them finds a
    non-minimum-phase output or an unstabilized upright, and for any law when the sampled closed
    loop at the upright is unstable at ``dt``.
    """
    cb = callbacks if callbacks is not None else Callbacks()
    spec = spec.resolved()
    law, fb, task = spec.law, spec.feedback, spec.task
    assert fb.mode is not None  # chosen when the spec was built
    cb.phase(f"setting up the {law.name} learner" + (f" ({law.setup_text})" if law.setup_text else ""))
    problem = Problem(
        nominal=design.nominal,
        C=design.C,
        yd=design.yd,
        dt=task.dt,
        tf=task.tf,
        u0=design.u0,
        fb_gains=design.fb_gains,
        fb_scale=design.fb_scale,
        mode=fb.mode,
        bandwidth=fb.bandwidth,
        on_phase=cb.on_phase,
        lab=spec.lab,
        fb_model=None if design.fb_design is None else design.fb_design.feedback.model,
    )
    setup = law.build(problem, design.options)
    cb.phase("checking the assumptions at the upright (continuous and sampled closed loop)")
    checks = pre_run_analysis(
        design.nominal, design.C, design.yd, design.fb_gains, setup.feedback, dt=task.dt, plant=spec.arm
    )
    bad = []
    if law.needs_minimum_phase and checks.report is not None:
        bad = [f.message for f in checks.report.problems() if f.code in _WARN_CODES]
    if checks.sampled is not None:
        bad.append(checks.sampled)
    if bad:
        warnings.warn(" ".join(bad), AssumptionWarning, stacklevel=3)
    diagnostics = (*design.diagnostics, *setup.notes, *checks.sentences)
    return Controller(setup=setup, report=checks.report, diagnostics=diagnostics)


def build_plant(
    spec: SwingUpSpec, design: Design, controller: Controller, *, rng: np.random.Generator | None = None
) -> Plant:
    """Phase 3: the engine's plant that runs the trials under the controller's in-trial feedback.

    ``rng`` is the generator of the trials' noise (default: a new one from the design's
    ``noise_seed``, as a run starts with); a caller that runs trials one process at a time passes
    the generator it continues.
    """
    spec = spec.resolved()
    return get_engine(spec.engine).plant(
        spec.arm,
        reference=design.yd,
        dt=spec.task.dt,
        output=design.C,
        feedback=controller.setup.feedback,
        nominal=design.nominal,
        noise=spec.noise,
        seed=np.random.default_rng(design.noise_seed) if rng is None else rng,
        lab=spec.lab,
        disturbance=spec.disturbance,
    )


def run_phase(
    spec: SwingUpSpec,
    design: Design,
    controller: Controller,
    plant: Plant,
    callbacks: Callbacks | None = None,
    *,
    elapsed: float = 0.0,
) -> LearningResult:
    """Phase 4: the trials of ``plant`` and the learner's updates; the result (``elapsed``: the set-up's seconds)."""
    cb = callbacks if callbacks is not None else Callbacks()
    run = learning_run(spec, design, controller, plant)
    run.elapsed = elapsed
    return resume_learning(run, progress=cb.progress, on_trial=cb.on_trial)


def learning_run(spec: SwingUpSpec, design: Design, controller: Controller, plant: Plant) -> LearningRun:
    """The :class:`~compliant_ilc.ilc.run.LearningRun` of the phases before any trial (what :func:`run_phase` runs).

    Its ``origin`` is the spec's dict (resolved: no ``"auto"`` but the output's), from which a run
    directory's checkpoint rebuilds it.
    """
    spec = spec.resolved()
    config = spec.to_dict()
    setup = controller.setup
    run = LearningRun(
        plant,
        setup.learner,
        C=design.C,
        yd=design.yd,
        tf=spec.task.tf,
        iterations=spec.run.iterations,
        nominal=design.nominal,
        feedback=setup.feedback,
        arm=spec.arm,
        settle=spec.task.settle,
        divergence_factor=spec.run.divergence_factor,
        diagnostics=list(controller.diagnostics),
        config=config,
        design=dict(design.to_dict(), feedback=feedback_dict(setup.feedback)),
        method=spec.learning.method,
        keep=spec.run.keep_trials,
        origin=config,
    )
    run.report = controller.report
    return run


def swing_up(
    spec: SwingUpSpec | ArmParams | int = 2,
    /,
    *,
    progress: Callable[[int, int, float], None] | None = None,
    on_start: Callable[[list], None] | None = None,
    on_trial: Callable[[LearningRun], None] | None = None,
    on_phase: Callable[[str], None] | None = None,
    **keywords,
) -> LearningResult:
    """Learn the swing-up of an arm from hanging (q = 0) to the upright by iterative learning.

    Parameters
    ----------
    spec : SwingUpSpec, ArmParams or int
        The run (:class:`~compliant_ilc.ilc.spec.SwingUpSpec`); or the simulated plant, or a number
        of links for :meth:`ArmParams.paper`, with the run's settings as ``keywords``.
    progress, on_start, on_trial, on_phase : callable, optional
        What the run tells its caller while it runs (:class:`Callbacks`).
    **keywords
        With an arm: the flat keywords of :meth:`SwingUpSpec.from_keywords` (``output``,
        ``iterations``, ``tf``, ``hold``, ``dt``, ``fb_gains``, ``initial_guess``, ``noise``,
        ``uncertainty``, ``seed``, ``method``, ``mode``, ``fb_scale``, ``nominal``, ``settle``,
        ``divergence_factor``, ``bandwidth``, ``keep_trials``, ``engine``, ``lab``,
        ``disturbance``; documented on the spec's groups) and the learning law's options
        (``ff_gains``, ``epsilon``, ...). Not with a spec.

    Returns
    -------
    LearningResult
        Its ``config`` is the spec's dict (``spec.to_dict()``), its ``design`` what the design chose.

    Raises
    ------
    TypeError
        For a keyword that is neither one of the above nor an option of the method, or keywords
        given with a spec.
    ValueError
        For a value that is not acceptable, before any trial is run (the spec's checks), and a
        run whose estimated memory exceeds what the machine has available (:func:`check_run_size`).
    LearningInterrupted
        On Ctrl-C during the trials, with the result of the finished iterations.

    Warns
    -----
    AssumptionWarning
        See :func:`build_controller`.
    """
    t_start = time.perf_counter()
    callbacks = Callbacks(progress=progress, on_start=on_start, on_trial=on_trial, on_phase=on_phase)
    if isinstance(spec, SwingUpSpec):
        if keywords:
            raise TypeError(f"swing_up: with a SwingUpSpec, give no keywords (got {', '.join(sorted(keywords))})")
    else:
        spec = SwingUpSpec.from_keywords(spec, **keywords)
    spec = spec.resolved()
    check_run_size(spec)
    design = design_run(spec, callbacks)
    controller = build_controller(spec, design, callbacks)
    if on_start is not None:
        on_start(list(controller.diagnostics))
    plant = build_plant(spec, design, controller)
    return run_phase(spec, design, controller, plant, callbacks, elapsed=time.perf_counter() - t_start)
