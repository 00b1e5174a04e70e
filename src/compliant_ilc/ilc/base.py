"""The learner contract and the registry of learning laws.

Every learning law implements :class:`Learner`: ``feedforward()`` gives the input of the next
trial, ``update(record)`` learns from the record of the trial just run, and ``options`` is a
frozen dataclass of its settings; a learner whose runs can be resumed from a run directory also
implements :class:`Resumable` (``state()`` and ``restore(scalars, arrays)``). A law registers
under a name with :func:`register`, together with the function that builds it (and its
in-trial feedback) for a :class:`Problem`; :func:`compliant_ilc.swing_up`, the command line,
the reproduction and campaigns pick laws by that name. A new law is one new module that calls :func:`register`
(imported by :mod:`compliant_ilc.ilc`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._checks import finite_float, options_from
from ..model.params import ArmParams
from ..simulate.record import Record
from ..system.feedback import Feedback
from ..system.lab import Lab

__all__ = [
    "Learner",
    "Method",
    "Resumable",
    "Problem",
    "Setup",
    "get_method",
    "method_names",
    "method_options",
    "register",
    "options_dict",
    "feedback_dict",
]


@runtime_checkable
class Learner(Protocol):
    """A learning law between trials.

    Attributes
    ----------
    options : frozen dataclass
        The law's settings.
    """

    options: Any

    def feedforward(self) -> np.ndarray:
        """The feedforward input of the next trial, shape (K, m)."""
        ...

    def update(self, record: Record) -> None:
        """Learn from the record of the trial just run (measured positions, the command sent, ...)."""
        ...


@runtime_checkable
class Resumable(Protocol):
    """A learner (or plant) whose state between trials a checkpoint can hold without pickling it.

    ``state()`` gives what changed since the object was built, as ``(scalars, arrays)``: a dict
    of JSON data and a dict of numeric numpy arrays (no objects, no code). ``restore(scalars,
    arrays)``, on an object built again for the same problem (the same spec's phases), sets
    that state back, so the next trials give the numbers of a run that was not stopped; it
    raises ValueError for a state that is damaged or not one of its own. The package's
    learners and simulated plants implement it; a learner without it runs as before, but the
    run directory cannot checkpoint its runs (:meth:`~compliant_ilc.ilc.store.RunDirectory.checkpoint`).
    """

    def state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """``(scalars, arrays)``: the state since construction (JSON data; named numeric arrays)."""
        ...

    def restore(self, scalars: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        """Set the state of :meth:`state` back (ValueError when it is damaged or foreign)."""
        ...


@dataclass(frozen=True, eq=False)
class Problem:
    """What a learning law is built from: the controller's view of the task.

    Attributes
    ----------
    nominal : ArmParams
        The controller's model of the arm (gains, D^{-1}, linearizations, designs).
    C : ndarray, shape (m, n)
        Output matrix of y = C q.
    yd : ndarray, shape (K, 3, m)
        Reference and its first two derivatives at the samples of a trial.
    dt : float
        Sample time [s].
    tf : float
        End of the transition [s]; later samples are the hold at the upright.
    u0 : ndarray, shape (K, m)
        Input of the first trial (the initial guess).
    fb_gains : tuple of 3 floats
        ``(Ups_0, Ups_1, Ups_2)`` of the in-trial feedback (Table I, "Feedback").
    fb_scale : float
        Multiplies the feedback's Gamma (0 switches the feedback off).
    mode : {"model", "measured"}
        How the in-trial feedback obtains the output derivatives (see :class:`Feedback`).
    bandwidth : float
        Corner of the measured-mode derivative filter [rad/s].
    on_phase : callable, optional
        ``on_phase(text)`` for progress messages of a long set-up (a warm start); not kept by
        the learner.
    lab : Lab, optional
        The laboratory of the plant's trials: its input range and rate
        (:meth:`~compliant_ilc.system.lab.Lab.input_range`, ``servo_rate``) bound the
        feedforward a learner gives.
    fb_model : ArmParams, optional
        The model the in-trial feedback evaluates (``Feedback.model``; None: ``nominal``).
    """

    nominal: ArmParams
    C: np.ndarray
    yd: np.ndarray
    dt: float
    tf: float
    u0: np.ndarray
    fb_gains: tuple = (200.0, 40.0, 1.0)
    fb_scale: float = 1.0
    mode: str = "model"
    bandwidth: float = 40.0
    on_phase: Callable[[str], None] | None = dataclasses.field(default=None, repr=False)
    lab: Lab | None = None
    fb_model: ArmParams | None = None

    def input_limits(self) -> tuple[float, float, float] | None:
        """``(lo, hi, rate)`` of the feedforward [u, u, u/s] under ``lab``; None without limits."""
        if self.lab is None:
            return None
        lo, hi = self.lab.input_range(self.nominal.input)
        rate = self.lab.servo_rate
        if not (math.isfinite(lo) or math.isfinite(hi) or math.isfinite(rate)):
            return None
        return (lo, hi, rate)


@dataclass(frozen=True, eq=False)
class Setup:
    """A learning law built for a problem: the learner, its in-trial feedback and notes about the choice."""

    learner: Learner
    feedback: Feedback | None
    notes: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class Method:
    """A registered learning law.

    Attributes
    ----------
    name : str
        The name it is picked by (``method=`` of :func:`compliant_ilc.swing_up`, ``--method``).
    options : type
        Its frozen options dataclass; ``options()`` gives the defaults.
    build : callable
        ``build(problem, options) -> Setup``.
    summary : str
        One line: the update law and what it needs.
    needs_minimum_phase : bool
        The law is causal and model-free enough that it needs Assumption A6 (a minimum-phase
        output) and a stabilizing in-trial feedback: a run warns before it starts when these fail.
    default_output : str
        The output a campaign gives the law unless a study says otherwise: ``"auto"`` (the
        designed minimum-phase output) or ``"tip"`` (eq. 37, for a law that handles a
        non-minimum-phase output).
    learning_gain : callable
        ``learning_gain(factor)``: the law's options with its learning gain multiplied by
        ``factor`` (the ``gains`` study's axis); ``{}`` for a law without one.
    linearizes_trial : bool
        The law keeps the closed loop linearized along a trial (K (nx + m) nx floats) and its
        normal matrices: counted in a run's memory estimate.
    setup_text : str
        What its set-up does beyond building the learner, for the progress line (e.g. a warm start).
    default_hold : float
        The hold at the upright [s] of a trial whose spec leaves it ``"auto"`` (the norm-optimal
        method learns to stop there: 2 s).
    model_based : bool
        The update is computed from the nominal model (the norm-optimal method's linearization
        along a trial): with a nominal model that is not the plant, ``identify="auto"`` fits the
        model to excitation trials on the arm first (:mod:`~compliant_ilc.ilc.defaults`).
    feedback_option : str or None
        The option that holds the law's in-trial feedback, when the law takes it as an option
        (the norm-optimal method's ``feedback``) rather than building it from the problem's gains
        (the paper's law): with ``fb_gains="design"``, its ``"auto"`` becomes the designed feedback,
        and for a non-minimum-phase output the design searches both forms of Gamma for it.
    """

    name: str
    options: type
    build: Callable[[Problem, Any], Setup]
    summary: str
    needs_minimum_phase: bool = False
    default_output: str = "auto"
    learning_gain: Callable[[float], dict] = lambda factor: {}
    linearizes_trial: bool = False
    setup_text: str = ""
    feedback_option: str | None = None
    model_based: bool = False
    default_hold: float = 0.0

    @property
    def option_names(self) -> frozenset[str]:
        """The names of its options (the fields of its ``options`` class)."""
        return frozenset(f.name for f in dataclasses.fields(self.options))


_REGISTRY: dict[str, Method] = {}


def register(
    name: str,
    *,
    options: type,
    summary: str,
    needs_minimum_phase: bool = False,
    default_output: str = "auto",
    learning_gain: Callable[[float], dict] | None = None,
    linearizes_trial: bool = False,
    setup_text: str = "",
    feedback_option: str | None = None,
    model_based: bool = False,
    default_hold: float = 0.0,
):
    """Decorator registering ``build(problem, options) -> Setup`` as the learning law ``name``.

    The keywords are the attributes of :class:`Method`.
    """
    if not dataclasses.is_dataclass(options) or not options.__dataclass_params__.frozen:  # type: ignore[attr-defined]
        raise TypeError(f"the options of method {name!r} must be a frozen dataclass")
    if default_output not in ("auto", "tip"):
        raise ValueError(f"default_output of method {name!r} must be 'auto' or 'tip', got {default_output!r}")

    def deco(build):
        if name in _REGISTRY:
            raise ValueError(f"a learning method named {name!r} is already registered")
        _REGISTRY[name] = Method(
            name=name,
            options=options,
            build=build,
            summary=summary,
            needs_minimum_phase=needs_minimum_phase,
            default_output=default_output,
            learning_gain=learning_gain if learning_gain is not None else (lambda factor: {}),
            linearizes_trial=linearizes_trial,
            setup_text=setup_text,
            feedback_option=feedback_option,
            model_based=model_based,
            default_hold=default_hold,
        )
        return build

    return deco


def method_names() -> tuple[str, ...]:
    """Names of the registered learning laws, in registration order."""
    return tuple(_REGISTRY)


def get_method(name: str) -> Method:
    """The registered law ``name``; ValueError naming the known ones otherwise."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise ValueError(f"method must be one of {', '.join(map(repr, _REGISTRY))}; got {name!r}")
    return _REGISTRY[name]


def method_options(name: str, **options) -> Any:
    """The options object of law ``name`` from keywords.

    Raises
    ------
    TypeError
        For a keyword that is not an option of that law (naming it and the known options).
    ValueError
        For an option value that is not acceptable.
    """
    return options_from(get_method(name).options, f"method {name!r}", options)


#: Options whose off (None) a TOML spec writes as 0, TOML having no null: ``q_filter = 0`` is no Q filter.
ZERO_IS_NONE = ("q_filter",)


def q_filter_corner(value) -> float | None:
    """A law's Q-filter corner [Hz]: a positive number, or None or 0 for no filter (ValueError otherwise)."""
    if value is None:
        return None
    v = finite_float("q_filter", value, nonnegative=True)
    return None if v == 0.0 else v


def feedback_dict(fb: Feedback | None) -> dict | None:
    """A feedback as JSON-ready keywords of :class:`Feedback` (None for none)."""
    return None if fb is None else fb.to_dict()


def _jsonable(v):
    if isinstance(v, Feedback):
        return feedback_dict(v)
    if isinstance(v, (tuple, list)):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    return v


def options_dict(options) -> dict:
    """A learner's options as a JSON-ready dict."""
    return {f.name: _jsonable(getattr(options, f.name)) for f in dataclasses.fields(options)}
