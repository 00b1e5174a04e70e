"""The run spec: one frozen, validated description of a swing-up, with its dict and TOML forms.

A :class:`SwingUpSpec` holds everything a run depends on: the arm, the controller's nominal
model, the task (reference, t_f, dt, hold, settle), the output, the learning law and its
options, the in-trial feedback, the laboratory, the engine and the run settings (iterations,
seed). It is checked once, when it is built: a spec that exists can run. Its
:meth:`~SwingUpSpec.to_dict` is a run's ``config.json``, and :meth:`~SwingUpSpec.from_dict`
(or :meth:`~SwingUpSpec.from_file`, which also reads TOML) gives the same spec back, so a run is
reproducible from its ``config.json`` alone. :func:`~compliant_ilc.ilc.phases.swing_up` runs a
spec; the command line, campaigns, the reproduction and lab sessions build specs.

The groups, each its own frozen dataclass with its own checks: :class:`TaskSpec`,
:class:`LearningSpec`, :class:`FeedbackSpec`, :class:`RunSettings`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _toml
from .._checks import choice, finite_float, float_tuple, positive_int
from .._limits import MAX_DOFS
from ..model.params import ArmParams
from ..simulate.disturbance import InputDisturbance
from ..simulate.engines import get_engine
from ..system.feedback import FEEDBACK_MODES, Feedback
from ..system.lab import Lab, as_lab
from ..system.output import output_matrix
from .base import ZERO_IS_NONE, Method, _jsonable, get_method, method_names, method_options
from .defaults import Resolution, is_auto, resolve
from .guesses import INITIAL_GUESSES
from .run import KEEP_TRIALS

__all__ = [
    "NOMINALS",
    "REFERENCES",
    "SPEC_VERSION",
    "FeedbackSpec",
    "LearningSpec",
    "RunSettings",
    "SwingUpSpec",
    "TaskSpec",
]

#: The version of the dict form (``config.json``); :meth:`SwingUpSpec.from_dict` reads this one.
SPEC_VERSION = 2
#: The references a task can follow: the minimum-jerk transition of eq. 39.
REFERENCES = ("minimum-jerk",)
#: The controller's model by name: the plant itself, or the paper's experimental model.
NOMINALS = ("plant", "linear-springs")
#: The most samples a trial may have (tf + hold over dt): far beyond any run this machine can hold,
#: and it keeps sample counts finite integers before any estimate uses them.
MAX_SAMPLES = 10**12
#: The most excitation trials the identification phase records.
MAX_IDENTIFY = 100


@dataclass(frozen=True)
class TaskSpec:
    """The swing-up task: the reference and its timing.

    Parameters
    ----------
    tf : float
        Duration of the transition from hanging to the upright [s].
    hold : float or "auto"
        Hold at the upright after ``tf`` [s] (part of every trial). ``"auto"``: the learning
        law's (2 s for the norm-optimal method, which learns to stop there; 0 for the others),
        resolved by the :class:`SwingUpSpec`.
    dt : float
        Sample time and RK4 step [s].
    settle : float
        Seconds of continuation after the last trial with the learned equilibrium input held
        and the feedback on, to check the arm stays upright (0 to skip).
    reference : {"minimum-jerk"}
        The output's reference from its hanging to its upright value (eq. 39).
    """

    tf: float = 5.0
    hold: float | str = "auto"
    dt: float = 1e-3
    settle: float = 2.0
    reference: str = "minimum-jerk"

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("tf", finite_float("tf", self.tf, positive=True))
        if isinstance(self.hold, str):
            choice("hold", self.hold, ("auto",))
        else:
            set_("hold", finite_float("hold", self.hold, nonnegative=True))
        set_("dt", finite_float("dt", self.dt, positive=True))
        set_("settle", finite_float("settle", self.settle, nonnegative=True))
        choice("reference", self.reference, REFERENCES)
        for what, seconds in (("tf + hold", self.tf + self.hold_or(0.0)), ("settle", self.settle)):
            samples = seconds / self.dt
            if not samples <= MAX_SAMPLES:
                raise ValueError(
                    f"{what} = {seconds:g} s at dt = {self.dt:g} s is {samples:.3g} samples; at most "
                    f"{MAX_SAMPLES:.0e}: shorten it or use a larger dt"
                )

    def hold_or(self, default: float) -> float:
        """The hold [s], or ``default`` while it is ``"auto"``."""
        return default if isinstance(self.hold, str) else float(self.hold)

    @property
    def hold_seconds(self) -> float:
        """The hold [s] (ValueError while it is ``"auto"``: the resolved spec's task has it)."""
        if isinstance(self.hold, str):
            raise ValueError("hold 'auto' is chosen by the spec: use SwingUpSpec.resolved().task")
        return float(self.hold)

    @property
    def duration(self) -> float:
        """A trial's length tf + hold [s] (the hold resolved)."""
        return self.tf + self.hold_seconds

    @property
    def samples(self) -> int:
        """Samples K of a trial (the transition and the hold, both ends included; the hold resolved)."""
        return int(round(self.duration / self.dt)) + 1


@dataclass(frozen=True)
class FeedbackSpec:
    """The in-trial feedback (Table I, "Feedback"; eq. 8).

    Parameters
    ----------
    gains : sequence of 3 floats, "design" or "auto"
        Ups_fb: weights of the position, velocity and acceleration errors. ``"auto"``: Table I's
        simulation gains (200, 40, 1) on the plant in an ideal laboratory, else ``"design"``
        (:mod:`~compliant_ilc.ilc.defaults`). ``"design"`` chooses
        them (and, with ``output="auto"``, the output's weight alpha) on the sampled closed loop
        of the trials along the swing, over the nominal model, its qbMove twin and draws around
        them (:func:`~compliant_ilc.analysis.design.feedback.design_feedback`, strategy ``"swing"``); with several
        candidates a learning check (``learning_check``) chooses.
    scale : float
        Multiplies Gamma_fb (1 = Theorem 2; 0 switches the feedback off).
    mode : {"model", "measured"} or None
        Feedback evaluation (see :class:`~compliant_ilc.system.feedback.Feedback`); "measured"
        also estimates the output derivatives for the update offline from the measured
        positions. None: chosen when the :class:`SwingUpSpec` is built, "measured" with a
        laboratory that has any effect, else "model".
    bandwidth : float
        Measured-mode derivative filter corner [rad/s].
    beta : float
        Proposition 1's bound on the stiffness change ``|S d tau_fb / d q|`` [N m/rad] that the
        design keeps (``gains="design"``; the paper's 2).
    """

    gains: tuple | str = "auto"
    scale: float = 1.0
    mode: str | None = None
    bandwidth: float = 40.0
    beta: float = 2.0

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        if isinstance(self.gains, str):
            choice("fb_gains", self.gains, ("design", "auto"))
        else:
            set_("gains", float_tuple("fb_gains", self.gains, length=3, nonnegative=True))
        set_("scale", finite_float("fb_scale", self.scale))
        if self.mode is not None:
            choice("mode", self.mode, FEEDBACK_MODES)
        set_("bandwidth", finite_float("bandwidth", self.bandwidth, positive=True))
        set_("beta", finite_float("beta", self.beta, positive=True))

    @property
    def designed(self) -> bool:
        """The gains are chosen by the design (``gains="design"``; ``"auto"`` is resolved by the spec)."""
        return isinstance(self.gains, str) and self.gains == "design"


@dataclass(frozen=True)
class LearningSpec:
    """The learning law, its options and its first input.

    Parameters
    ----------
    method : str
        The law by its registered name (:func:`compliant_ilc.ilc.base.method_names`), or
        ``"auto"``: the paper's law for an output that is minimum phase at the upright, the
        norm-optimal method for one that is not (:mod:`~compliant_ilc.ilc.defaults`; the
        :class:`SwingUpSpec` resolves it). The laws: ``"paper"`` (eqs. 7-8), ``"norm-optimal"``,
        or the classic laws ``"p-type"``,
        ``"pd-type"``, ``"gradient"``, ``"inversion"`` (``compliant_ilc.ilc.classic``).
    options : dict
        Options of the law given by name: fields of its options dataclass
        (:class:`~compliant_ilc.ilc.paper.PaperOptions`,
        :class:`~compliant_ilc.ilc.norm_optimal.NormOptimalOptions`, the classic laws'
        :class:`~compliant_ilc.ilc.classic.PTypeOptions` and the like); the others keep their
        defaults. With ``FeedbackSpec(gains="design")``, ``ff_gains`` may be several triples:
        the candidates among which the learning check chooses one with the output.
    initial_guess : {"auto", "zero", "reference", "computed-torque"}
        u_0 (Sec. IV-A, eq. 40), computed from the nominal model. ``"auto"``: zero on the plant
        in an ideal laboratory (the paper's simulations), the reference otherwise (its
        experiments), resolved by the :class:`SwingUpSpec`.
    """

    method: str = "auto"
    options: dict = field(default_factory=dict)
    initial_guess: str = "auto"

    def __post_init__(self):
        law = None if self.method == "auto" else get_method(self.method)
        if not isinstance(self.options, dict):
            raise ValueError(f"options must be a dict of the options of method {self.method!r}, got {self.options!r}")
        options = {k: _tuples(v) for k, v in self.options.items()}
        g = options.get("ff_gains")
        if isinstance(g, tuple) and len(g) == 1 and isinstance(g[0], tuple):
            options["ff_gains"] = g[0]  # one triple in a list is just the gains
        object.__setattr__(self, "options", options)
        candidates = self.ff_candidates
        if law is None:  # the spec checks the options against the law "auto" chooses
            known = frozenset().union(*(get_method(m).option_names for m in method_names()))
            for k in options:
                if k not in known:
                    raise TypeError(f"{k!r} is not an option of any learning method (method 'auto')")
            if candidates:
                object.__setattr__(self, "options", dict(options, ff_gains=candidates))
            choice("initial_guess", self.initial_guess, ("auto", *INITIAL_GUESSES))
            return
        first = dict(self.options, ff_gains=candidates[0]) if candidates else self.options
        built = method_options(law.name, **first)  # TypeError for an unknown option, ValueError for a bad value
        # the given options as the law's options object holds them (numbers as floats, lists as tuples)
        given = {k: candidates if k == "ff_gains" and candidates else getattr(built, k) for k in self.options}
        object.__setattr__(self, "options", given)
        choice("initial_guess", self.initial_guess, ("auto", *INITIAL_GUESSES))

    @property
    def law(self) -> Method:
        """The registered law (ValueError for ``"auto"``, which :meth:`SwingUpSpec.resolved` resolves)."""
        if self.method == "auto":
            raise ValueError("method 'auto' is chosen by the spec: use SwingUpSpec.law or SwingUpSpec.resolved()")
        return get_method(self.method)

    @property
    def ff_candidates(self) -> tuple | None:
        """Several ``ff_gains`` triples (the learning check's candidates), or None for one or none."""
        g = self.options.get("ff_gains")
        if not isinstance(g, tuple) or not g or not all(isinstance(c, tuple) for c in g):
            return None
        return tuple(float_tuple(f"ff_gains[{i}]", c, length=3, nonnegative=True) for i, c in enumerate(g))

    def law_options(self) -> Any:
        """The law's options object (with the first of several ``ff_gains`` until the check chooses)."""
        candidates = self.ff_candidates
        options = dict(self.options, ff_gains=candidates[0]) if candidates else self.options
        return method_options(self.method, **options)


@dataclass(frozen=True)
class RunSettings:
    """How the run is carried out.

    Parameters
    ----------
    iterations : int
        Number of trials J >= 1.
    seed : int
        Seeds the nominal model's draw and the noise; the same seed gives the same numbers.
    divergence_factor : float
        Stop when the RMS exceeds this multiple of the first trial's (and 0.05 rad).
    keep_trials : {"auto", "all", "ends"}
        The trials whose arrays the result keeps: every one while ``iterations`` trials fit in
        256 MiB (``"auto"``), every one, or the first and the last.
    """

    iterations: int = 15
    seed: int = 0
    divergence_factor: float = 10.0
    keep_trials: str = "auto"

    def __post_init__(self):
        object.__setattr__(self, "iterations", positive_int("iterations", self.iterations))
        object.__setattr__(self, "seed", positive_int("seed", self.seed, minimum=0))
        object.__setattr__(
            self, "divergence_factor", finite_float("divergence_factor", self.divergence_factor, positive=True)
        )
        choice("keep_trials", self.keep_trials, KEEP_TRIALS)


#: Flat keywords of :meth:`SwingUpSpec.from_keywords` (and :func:`~compliant_ilc.swing_up`) that
#: set a field of a group: keyword -> (group, field).
GROUP_KEYWORDS: dict[str, tuple[str, str]] = {
    "tf": ("task", "tf"),
    "hold": ("task", "hold"),
    "dt": ("task", "dt"),
    "settle": ("task", "settle"),
    "reference": ("task", "reference"),
    "method": ("learning", "method"),
    "initial_guess": ("learning", "initial_guess"),
    "fb_gains": ("feedback", "gains"),
    "fb_scale": ("feedback", "scale"),
    "mode": ("feedback", "mode"),
    "bandwidth": ("feedback", "bandwidth"),
    "beta": ("feedback", "beta"),
    "iterations": ("run", "iterations"),
    "seed": ("run", "seed"),
    "divergence_factor": ("run", "divergence_factor"),
    "keep_trials": ("run", "keep_trials"),
}
#: Flat keywords that are fields of the spec itself.
SPEC_KEYWORDS = ("output", "nominal", "uncertainty", "lab", "noise", "disturbance", "identify", "engine")
_GROUPS = {"task": TaskSpec, "learning": LearningSpec, "feedback": FeedbackSpec, "run": RunSettings}


@dataclass(frozen=True)
class SwingUpSpec:
    """One swing-up run, checked when built: arm, nominal, task, output, law, feedback, laboratory, engine.

    Parameters
    ----------
    arm : ArmParams or int
        The simulated plant (the robot), or a number of links for :meth:`ArmParams.paper`.
    nominal : ArmParams or {"plant", "linear-springs"}
        The controller's model before uncertainty: the plant (``"plant"``), the paper's
        experimental model ``"linear-springs"`` (each qbMove a linear spring of its
        zero-deflection stiffness, :meth:`ArmParams.linearized_springs`), or an arm of the
        plant's joints, actuation and input kind (e.g. one identified from recordings).
    uncertainty : float
        delta in [0, 1): every nominal parameter is multiplied by a factor drawn in
        [1 - delta, 1 + delta] (paper: 0.25), seeded by ``run.seed``; changes the gains and
        u_0, not the plant.
    output : "auto", "tip" or sequence of float
        The output y = c q that follows the reference (eq. 39). ``"tip"`` is the paper's tip
        angle (eq. 37), non-minimum phase at the upright of the paper's arm; ``"auto"`` is the
        analysis's designed minimum-phase output, except with ``method="auto"`` on a plant that
        differs from the nominal model's ideal trials (a laboratory, a nominal model that is not
        the plant), where it is the tip learned by the norm-optimal method
        (:mod:`~compliant_ilc.ilc.defaults`).
    task : TaskSpec
    learning : LearningSpec
    feedback : FeedbackSpec
    lab : Lab, {"ideal", "testbed"} or None
        Laboratory effects of the plant's trials (:class:`~compliant_ilc.system.lab.Lab`;
        ``"testbed"`` is the paper's testbed, :meth:`Lab.testbed`). Its input range must hold
        the input that keeps the plant upright. None: ideal.
    noise : float
        Standard deviation of the measurement noise on each joint position [rad] (paper: 0.03).
    disturbance : InputDisturbance or None
        An unmeasured input disturbance in every trial
        (:class:`~compliant_ilc.simulate.disturbance.InputDisturbance`); the continuation runs
        without it.
    identify : "auto", "off" or int
        The identification phase: this many excitation trials on the arm, and the nominal model
        fitted to them before learning
        (:func:`~compliant_ilc.analysis.identification.excited.identify_by_excitation`);
        ``"auto"``: 3 for a model-based law (the norm-optimal method) whose nominal model is
        not the plant, else off.
    engine : str
        What integrates the trials, by name (:data:`~compliant_ilc.simulate.engines.ENGINES`):
        ``"ours"`` (the library's compiled RK4 simulator) or ``"mujoco"`` (MuJoCo from the
        arm's MJCF, the optional extra ``mujoco``).
    run : RunSettings

    Raises
    ------
    ValueError
        For any value a run cannot take, naming it: among them a nominal model of other joints,
        an output of the wrong shape, a laboratory whose delay is not a whole number of samples
        or whose input range does not hold the upright, an engine that cannot run this arm, an
        arm of more than 40 links.
    TypeError
        For an option that the learning law does not have.
    """

    arm: ArmParams
    nominal: ArmParams | str = "plant"
    uncertainty: float = 0.0
    output: str | tuple = "auto"
    task: TaskSpec = field(default_factory=TaskSpec)
    learning: LearningSpec = field(default_factory=LearningSpec)
    feedback: FeedbackSpec = field(default_factory=FeedbackSpec)
    lab: Lab | None = None
    noise: float = 0.0
    disturbance: InputDisturbance | None = None
    identify: str | int = "auto"
    engine: str = "ours"
    run: RunSettings = field(default_factory=RunSettings)
    #: What the "auto" fields stand for (set when the spec is built; not a field of its dict).
    _resolution: Resolution = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        arm = _as_arm(self.arm)
        if arm.n > MAX_DOFS:
            raise ValueError(
                f"the arm has {arm.n} links; the analysis at the upright is limited to {MAX_DOFS} "
                "(its 2n x 2n linearization loses accuracy beyond)"
            )
        set_("arm", arm)
        for name, cls in _GROUPS.items():
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}, got {getattr(self, name)!r}")
        self._check_nominal()
        set_("uncertainty", finite_float("uncertainty", self.uncertainty, nonnegative=True))
        if self.uncertainty >= 1.0:
            raise ValueError(f"uncertainty must be in [0, 1), got {self.uncertainty!r}")
        self._check_output()
        set_("noise", finite_float("noise", self.noise, nonnegative=True))
        set_("lab", as_lab(self.lab))
        self._check_lab()
        if self.feedback.mode is None:
            mode = "measured" if self.lab is not None and not self.lab.ideal else "model"
            set_("feedback", dataclasses.replace(self.feedback, mode=mode))
        if self.disturbance is not None and not isinstance(self.disturbance, InputDisturbance):
            raise ValueError(f"disturbance must be an InputDisturbance or None, got {self.disturbance!r}")
        get_engine(self.engine).check(arm, self.task.dt, self.disturbance)
        self._check_identify()
        resolution = resolve(self)  # what "auto" stands for (TypeError for an option the chosen law lacks)
        object.__setattr__(self, "_resolution", resolution)
        self._check_lead(resolution)
        if self.learning.ff_candidates is not None and resolution.fb_gains != "design":
            raise ValueError(
                f"ff_gains: several triples (candidates of the learning check) need fb_gains='design', "
                f"got fb_gains={self.feedback.gains!r}"
            )

    def _check_identify(self) -> None:
        v = self.identify
        if isinstance(v, str):
            choice("identify", v, ("auto", "off"))
            return
        n = positive_int("identify", v)
        if n > MAX_IDENTIFY:
            raise ValueError(f"identify must be 'auto', 'off' or 1 to {MAX_IDENTIFY} excitation trials, got {v!r}")
        object.__setattr__(self, "identify", n)

    def _check_nominal(self) -> None:
        nominal, arm = self.nominal, self.arm
        if isinstance(nominal, str):
            choice("nominal", nominal, NOMINALS)
            return
        if not isinstance(nominal, ArmParams):
            raise ValueError(f"nominal must be an ArmParams, 'plant' or 'linear-springs', got {nominal!r}")
        if nominal.n != arm.n or nominal.actuated != arm.actuated or nominal.input != arm.input:
            raise ValueError("nominal must be an ArmParams with the joints, actuation and input kind of the arm")

    def _check_output(self) -> None:
        out = self.output
        if isinstance(out, str):
            if out == "auto":
                return
            output_matrix(self.arm, out)  # "tip" for one input, else ValueError naming it
            return
        C = output_matrix(self.arm, out)  # ValueError for the wrong shape, a zero row, non-numbers
        if np.linalg.matrix_rank(C[:, list(self.arm.actuated)]) < self.arm.m:
            # as the analysis refuses it (straight_path): the reference has no path with the passive
            # joints at 0, and an output without weight on the driven joint may not even move
            raise ValueError(
                f"output {out!r}: its weights on the actuated joints are singular, so no configuration "
                "with the passive joints at 0 produces the reference (give the driven joints a weight)"
            )
        w = np.asarray(out, dtype=float)
        object.__setattr__(
            self, "output", tuple(float(x) for x in w) if w.ndim == 1 else tuple(tuple(map(float, r)) for r in w)
        )

    def _check_lead(self, r: Resolution) -> None:
        """A learning-step lead (p-type, pd-type) no longer than the trial it shifts the error within
        (the law and the hold as ``"auto"`` resolves them)."""
        lead = r.options.get("lead")  # given (checked by the law's options); the default is 0.01 s
        duration = self.task.tf + r.hold
        if isinstance(lead, float) and lead > duration:
            raise ValueError(f"lead = {lead:g} s is longer than the trial (tf + hold = {duration:g} s)")

    def _check_lab(self) -> None:
        lab, arm, dt = self.lab, self.arm, self.task.dt
        if lab is None:
            return
        duration = self.task.tf + self.task.hold_or(0.0)
        for name in ("delay", "controller_period"):
            lab.samples(name, dt)  # whole samples of dt, else ValueError naming the field
            if getattr(lab, name) > duration:
                raise ValueError(
                    f"lab {name} = {getattr(lab, name):g} s is longer than the trial (tf + hold = {duration:g} s)"
                )
        lab.friction(arm.n)
        lab.check_input("input that holds the plant upright", arm.equilibrium_input(arm.upright()), arm.input)

    # ------------------------------------------------------------------ what the run derives
    def nominal_model(self) -> ArmParams:
        """The controller's model before uncertainty (the plant, its linear springs, or the given arm)."""
        if isinstance(self.nominal, ArmParams):
            return self.nominal
        return self.arm.linearized_springs() if self.nominal == "linear-springs" else self.arm

    @property
    def law(self) -> Method:
        """The registered learning law (the one ``method="auto"`` chose: :meth:`resolved`)."""
        return get_method(self.resolved()._resolution.method)

    @property
    def notes(self) -> tuple[str, ...]:
        """One sentence per choice that an ``"auto"`` field made, and why (:mod:`~compliant_ilc.ilc.defaults`)."""
        return self.resolved()._resolution.notes

    @property
    def is_resolved(self) -> bool:
        """No field says ``"auto"`` (the output's ``"auto"`` is designed by the run, and stays)."""
        return (
            self.learning.method != "auto"
            and self.learning.initial_guess != "auto"
            and not is_auto(self.task.hold)
            and not is_auto(self.feedback.gains)
            and self.identify != "auto"
        )

    def resolved(self) -> SwingUpSpec:
        """The spec with its ``"auto"`` fields resolved (:func:`~compliant_ilc.ilc.defaults.resolve`).

        What a run records as its ``config.json``: running it again gives the same run. Its
        :attr:`notes` are those of this spec.
        """
        if self.is_resolved:
            return self
        done = self.__dict__.get("_resolved_spec")
        if done is not None:
            return done
        r = resolve(self, check_rest=True)  # the ideal-tracking check where it decides the output
        out = dataclasses.replace(
            self,
            output=r.output,
            task=dataclasses.replace(self.task, hold=r.hold),
            learning=LearningSpec(method=r.method, options=r.options, initial_guess=r.initial_guess),
            feedback=dataclasses.replace(self.feedback, gains=r.fb_gains),
            identify=r.identify if r.identify else "off",
        )
        object.__setattr__(out, "_resolution", dataclasses.replace(out._resolution, notes=r.notes))
        object.__setattr__(self, "_resolved_spec", out)
        return out

    def replace(self, **keywords) -> SwingUpSpec:
        """A copy with some fields changed, by the flat keywords of :meth:`from_keywords` (checked again)."""
        top, groups, rest = _split_keywords(keywords, extra=("arm", *_GROUPS))
        if rest:
            raise TypeError(f"{next(iter(rest))!r} is not a keyword of a swing-up spec; its keywords: {_KNOWN}")
        for g, changes in groups.items():
            top[g] = dataclasses.replace(top.get(g, getattr(self, g)), **changes)
        return dataclasses.replace(self, **top)

    @classmethod
    def from_keywords(cls, arm: ArmParams | int = 2, **keywords) -> SwingUpSpec:
        """A spec from the flat keywords of :func:`~compliant_ilc.swing_up` (``tf=``, ``fb_gains=``, ...).

        Every keyword that is not one of ``GROUP_KEYWORDS`` or ``SPEC_KEYWORDS`` is an
        option of the learning law (``ff_gains=``, ``epsilon=``, ...); TypeError names a keyword
        that is neither.
        """
        top, groups, options = _split_keywords(keywords)
        if "nominal" in top and top["nominal"] is None:
            top["nominal"] = "plant"
        try:
            learning = LearningSpec(**groups.pop("learning", {}), options=options)
        except TypeError as exc:
            raise TypeError(f"swing_up: {exc} (the keywords of swing_up itself: {_KNOWN})") from None
        built = {g: _GROUPS[g](**kw) for g, kw in groups.items()}
        return cls(_as_arm(arm), learning=learning, **built, **top)

    # ------------------------------------------------------------------ dict, JSON and TOML
    def to_dict(self) -> dict[str, Any]:
        """The spec as JSON-ready data (a run's ``config.json``), read back by :meth:`from_dict`."""
        nominal = self.nominal if isinstance(self.nominal, str) else self.nominal.to_dict()
        output = self.output if isinstance(self.output, str) else _lists(self.output)
        fb = dataclasses.asdict(self.feedback)
        fb["gains"] = _lists(self.feedback.gains)
        return {
            "version": SPEC_VERSION,
            "arm": self.arm.to_dict(),
            "nominal": nominal,
            "uncertainty": self.uncertainty,
            "output": output,
            "task": dataclasses.asdict(self.task),
            "learning": {
                "method": self.learning.method,
                "initial_guess": self.learning.initial_guess,
                "options": {k: _jsonable(v) for k, v in self.learning.options.items()},
            },
            "feedback": fb,
            "lab": None if self.lab is None else self.lab.to_dict(),
            "noise": self.noise,
            "disturbance": None if self.disturbance is None else dataclasses.asdict(self.disturbance),
            "identify": self.identify,
            "engine": self.engine,
            "run": dataclasses.asdict(self.run),
        }

    @classmethod
    def from_dict(cls, d, name: str = "spec") -> SwingUpSpec:
        """The spec of :meth:`to_dict` (a ``config.json``, or a TOML file's tables).

        Every key but ``arm`` may be left out and takes its default. ``name`` is what errors
        name (a file). ValueError for an unknown key or a bad value, naming both.
        """
        if not isinstance(d, dict):
            raise ValueError(f"{name}: expected a table of the spec's fields, got {type(d).__name__}")
        d = dict(d)
        version = d.pop("version", SPEC_VERSION)
        if version not in (1, SPEC_VERSION):
            raise ValueError(
                f"{name}: version {version!r} of the spec; this library reads versions 1 and {SPEC_VERSION}"
            )
        if version == 1:  # written before "auto" and the identification phase: every field was explicit
            d.setdefault("identify", "off")
        known = [f.name for f in dataclasses.fields(cls) if f.init]
        bad = sorted(set(d) - set(known))
        if bad:
            raise ValueError(f"{name}: unknown key {bad[0]!r} (keys: version, {', '.join(known)})")
        if "arm" not in d:
            raise ValueError(f"{name}: the spec needs an arm (a table of the fields of ArmParams)")
        kw: dict[str, Any] = {"arm": ArmParams.from_dict(d.pop("arm"), f"{name}: arm")}
        nominal = d.pop("nominal", "plant")
        kw["nominal"] = nominal if isinstance(nominal, str) else ArmParams.from_dict(nominal, f"{name}: nominal")
        if d.get("lab") is not None:
            lab = d.pop("lab")
            kw["lab"] = lab if isinstance(lab, str) else Lab.from_dict(lab, f"{name}: lab")
        if d.get("disturbance") is not None:
            kw["disturbance"] = _build(InputDisturbance, d.pop("disturbance"), f"{name}: disturbance")
        for g, group in _GROUPS.items():
            if g in d:
                values = d.pop(g)
                if g == "learning" and isinstance(values, dict):
                    opts = values.get("options", {})
                    if isinstance(opts, dict):
                        values = dict(values, options={k: _option_from_json(v) for k, v in opts.items()})
                kw[g] = _build(group, values, f"{name}: {g}")
        for k, v in d.items():
            if v is not None:
                kw[k] = _tuples(v)
        try:
            return cls(**kw)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name}: {exc}") from None

    def to_toml(self) -> str:
        """The spec as TOML (:meth:`from_file` reads it back; None values are left out as defaults)."""
        d = self.to_dict()
        for k in [k for k, v in d["learning"]["options"].items() if v is None]:
            default = getattr(self.law.options(), k)
            if default is not None and k in ZERO_IS_NONE:
                d["learning"]["options"][k] = 0.0  # the option's own spelling of none
            elif default is not None:
                raise ValueError(
                    f"learning.options.{k} is None, which TOML cannot hold (left out it means its default "
                    f"{default!r}): write the spec as JSON"
                )
        return _toml.dumps(d, header="compliant-ilc swing-up spec (compliant-ilc swingup --config FILE)")

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> SwingUpSpec:
        """The spec in a ``.toml`` file, or a ``.json`` file (a run's ``config.json``)."""
        path = os.fspath(path)
        name = os.path.basename(path)
        try:
            with open(path, "rb") as fh:
                raw = fh.read()
        except OSError as exc:
            raise ValueError(f"{name}: cannot be read ({exc.strerror or exc})") from None
        try:
            if path.endswith(".json"):
                d = json.loads(raw.decode("utf-8"))
            else:
                d = tomllib.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            raise ValueError(
                f"{name}: not a readable {'JSON' if path.endswith('.json') else 'TOML'} file ({exc})"
            ) from None
        return cls.from_dict(d, name)


#: Every flat keyword of a spec, for the errors that name them.
_KNOWN = ", ".join(("arm", *SPEC_KEYWORDS, *GROUP_KEYWORDS))


def _split_keywords(keywords: dict, extra: tuple = ()) -> tuple[dict, dict, dict]:
    """Flat keywords as (the spec's own fields, group -> field changes, the rest); ``extra`` counts as own."""
    top: dict[str, Any] = {}
    groups: dict[str, dict] = {}
    rest: dict[str, Any] = {}
    for k, v in keywords.items():
        if k in GROUP_KEYWORDS:
            g, f = GROUP_KEYWORDS[k]
            groups.setdefault(g, {})[f] = v
        elif k in SPEC_KEYWORDS or k in extra:
            top[k] = v
        else:
            rest[k] = v
    return top, groups, rest


def _as_arm(arm) -> ArmParams:
    """An arm, or a number of links for :meth:`ArmParams.paper` (checked before the arm is built)."""
    if isinstance(arm, (int, np.integer)) and not isinstance(arm, bool):
        if not 1 <= arm <= MAX_DOFS:
            raise ValueError(
                f"arm: the analysis at the upright is limited to {MAX_DOFS} links (from 1), got {int(arm)}"
            )
        return ArmParams.paper(int(arm))
    if not isinstance(arm, ArmParams):
        raise ValueError(f"arm must be an ArmParams or a number of links, got {arm!r}")
    return arm


def _build(cls, values, name: str):
    """``cls(**values)`` for a group or a parameter object read from a file; ValueError naming ``name``."""
    if not isinstance(values, dict):
        raise ValueError(f"{name}: expected a table, got {values!r}")
    known = [f.name for f in dataclasses.fields(cls)]
    bad = sorted(set(values) - set(known))
    if bad:
        raise ValueError(f"{name}: unknown key {bad[0]!r} (keys: {', '.join(known)})")
    try:
        return cls(**{k: _tuples(v) for k, v in values.items()})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: {exc}") from None


def _tuples(v):
    """Lists (from JSON or TOML) as tuples, recursively, and numpy arrays as tuples of floats."""
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return tuple(_tuples(x) for x in v)
    return v


def _lists(v):
    """Tuples as lists, recursively (JSON-ready)."""
    if isinstance(v, (list, tuple)):
        return [_lists(x) for x in v]
    return v


def _option_from_json(v):
    """An option's value read from JSON or TOML: a table is a :class:`Feedback` (the only object an option
    takes, written by :func:`~compliant_ilc.ilc.base.feedback_dict`), lists are tuples."""
    if isinstance(v, dict):
        return Feedback.from_dict(v)
    return _tuples(v)
