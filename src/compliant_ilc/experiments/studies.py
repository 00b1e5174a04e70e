"""Campaign studies as data: which methods, which cases, how many draws, the run's settings.

A :class:`Study` is a list of :class:`Case` objects (one perturbation of the task each) and the
:func:`~compliant_ilc.swing_up` settings every run shares. The built-in studies:

``robustness``
    The double-pendulum benchmark's robustness set on the paper's 2-DoF arm: every model
    parameter of the plant (masses, inertias, lengths, centre-of-mass distances, damping,
    stiffness) at 0.75, 0.9, 1.1 and 1.25 times its value while the controller keeps the
    nominal model; measurement noise; the +-25 % nominal-model draws of Sec. IV-A;
    unmeasured input perturbations; and, when the simulator has laboratory effects
    (``swing_up(lab=...)``), input noise, input responsiveness (servo bandwidth) and
    measurement delay up to 40 ms. The laboratory cases run with the measured-mode feedback
    (filtered derivatives, as ``swing_up`` chooses with a laboratory); the ``measured-mode``
    case is their baseline without any effect.
``gains``
    A grid of in-trial feedback scale (``fb_scale``) by learning-gain factor (each method's
    own learning gain, registered with the law: :class:`~compliant_ilc.ilc.base.Method`).

User studies come from a TOML file (:func:`load_study`), e.g.::

    name = "heavy-payload"
    methods = ["paper", "p-type"]
    draws = 3
    [settings]          # swing_up keywords shared by every run
    iterations = 10
    [[cases]]
    name = "heavy"
    category = "parameters"
    scale = { masses = 1.2 }
    [[cases]]
    name = "noisy"
    category = "noise"
    noise = 0.01        # any other key is a swing_up keyword of this case
"""

from __future__ import annotations

import collections
import dataclasses
import tomllib
from dataclasses import dataclass, field
from typing import Any

from .._checks import choice, finite_float, positive_int
from ..ilc.base import get_method

__all__ = ["Case", "SCALED_PARAMETERS", "STUDIES", "Study", "get_study", "load_study", "study_names"]

#: Plant parameters a case may scale (fields of :class:`~compliant_ilc.model.params.ArmParams`).
SCALED_PARAMETERS = ("masses", "inertias", "lengths", "com", "damping", "stiffness")

#: Settings of every run unless a study overrides them (:func:`compliant_ilc.swing_up` keywords).
DEFAULT_SETTINGS: dict[str, Any] = dict(iterations=10, tf=5.0, hold=1.0, dt=1e-3, settle=1.0)

#: Keywords a case or a study's settings may not set (the campaign sets them).
_RESERVED = ("method", "seed", "progress", "on_start", "on_trial", "on_phase", "arm", "nominal", "disturbance", "lab")


@dataclass(frozen=True)
class Case:
    """One perturbation of the task.

    Parameters
    ----------
    name : str
        Unique within the study (a row of ``runs.csv``).
    category : str
        Group of the scores (``parameters``, ``noise``, ``uncertainty``, ...).
    scale : dict
        Plant parameter -> factor (``SCALED_PARAMETERS``): the simulated arm has that
        parameter of every link multiplied, the controller keeps the unscaled nominal model.
    options : dict
        :func:`~compliant_ilc.swing_up` keywords of this case (``noise``, ``uncertainty``,
        ``fb_scale``, a method's options, ...); they override the study's settings.
    perturbation : float
        Peak [input units] of the unmeasured input pulses
        (:class:`~compliant_ilc.simulate.disturbance.InputDisturbance`, two per trial,
        50 ms wide, drawn anew each trial); 0: none.
    lab : dict
        Fields of the laboratory effects (``swing_up(lab=Lab(**lab))``): ``delay``,
        ``servo_bandwidth``, ``input_noise``, ...; runs only when the simulator has them.
    gain : float
        Factor on each method's learning gain (its registered ``learning_gain``,
        :class:`~compliant_ilc.ilc.base.Method`); 1: its defaults.
    stochastic : bool or None
        Whether draws differ (a noise, a model draw or a perturbation is drawn from the seed);
        a deterministic case runs draw 0 only. None: decided from the case.
    """

    name: str
    category: str = "nominal"
    scale: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    perturbation: float = 0.0
    lab: dict = field(default_factory=dict)
    gain: float = 1.0
    stochastic: bool | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name or "," in self.name:
            raise ValueError(f"a case's name must be a non-empty string without commas, got {self.name!r}")
        if not isinstance(self.category, str) or not self.category:
            raise ValueError(f"case {self.name!r}: category must be a non-empty string, got {self.category!r}")
        if not isinstance(self.scale, dict):
            raise ValueError(f"case {self.name!r}: scale must be a table of parameter = factor, got {self.scale!r}")
        for k, v in self.scale.items():
            choice(f"case {self.name!r}: scale parameter", k, SCALED_PARAMETERS)
            finite_float(f"case {self.name!r}: scale of {k}", v, positive=True)
        if not isinstance(self.options, dict):
            raise ValueError(f"case {self.name!r}: options must be a table, got {self.options!r}")
        bad = sorted(set(self.options) & set(_RESERVED))
        if bad:
            raise ValueError(f"case {self.name!r}: {', '.join(bad)} cannot be set by a case (the campaign sets it)")
        object.__setattr__(
            self, "perturbation", finite_float(f"case {self.name!r}: perturbation", self.perturbation, nonnegative=True)
        )
        if not isinstance(self.lab, dict):
            raise ValueError(f"case {self.name!r}: lab must be a table of laboratory effects, got {self.lab!r}")
        object.__setattr__(self, "gain", finite_float(f"case {self.name!r}: gain", self.gain, positive=True))
        if self.stochastic is None:
            o = self.options
            drawn = (
                o.get("noise", 0.0) > 0
                or o.get("uncertainty", 0.0) > 0
                or self.perturbation > 0
                or any(self.lab.get(k, 0.0) > 0 for k in ("encoder_noise", "input_noise"))
            )
            object.__setattr__(self, "stochastic", bool(drawn))

    def to_dict(self) -> dict:
        """The case as JSON-ready data."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Study:
    """A campaign's cases, default methods and draws, and the settings every run shares.

    Parameters
    ----------
    name : str
    cases : tuple of Case
    methods : tuple of str
        Registered method names run by default (``--methods`` overrides them).
    draws : int
        Draws of each stochastic case (``--draws`` overrides it).
    settings : dict
        :func:`~compliant_ilc.swing_up` keywords shared by every run (over ``DEFAULT_SETTINGS``).
    outputs : dict
        Method -> output (``"auto"``, ``"tip"`` or weights) over each law's registered
        ``default_output`` (:class:`~compliant_ilc.ilc.base.Method`).
    description : str
    """

    name: str
    cases: tuple
    methods: tuple = ("paper", "norm-optimal", "p-type", "pd-type", "gradient", "inversion")
    draws: int = 4
    settings: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)
    description: str = ""

    def __post_init__(self):
        object.__setattr__(self, "cases", tuple(self.cases))
        if not self.cases or not all(isinstance(c, Case) for c in self.cases):
            raise ValueError(f"study {self.name!r} must have at least one case (Case objects)")
        counts = collections.Counter(c.name for c in self.cases)
        dup = sorted(n for n, k in counts.items() if k > 1)
        if dup:
            raise ValueError(f"study {self.name!r}: case names must be unique, repeated: {', '.join(dup)}")
        object.__setattr__(self, "methods", tuple(self.methods))
        object.__setattr__(self, "draws", positive_int("draws", self.draws))
        bad = sorted(set(self.settings) & set(_RESERVED))
        if bad:
            raise ValueError(f"study {self.name!r}: {', '.join(bad)} cannot be set in settings (the campaign sets it)")

    def run_settings(self) -> dict:
        """The shared swing_up keywords: ``DEFAULT_SETTINGS`` updated by the study's."""
        return {**DEFAULT_SETTINGS, **self.settings}

    def output_of(self, method: str):
        """The output ``method`` tracks in this study."""
        return self.outputs.get(method, get_method(method).default_output)

    @property
    def categories(self) -> tuple[str, ...]:
        """The case categories, in order of first appearance."""
        return tuple(dict.fromkeys(c.category for c in self.cases))

    def to_dict(self) -> dict:
        """The study as JSON-ready data."""
        return dict(
            name=self.name,
            description=self.description,
            methods=list(self.methods),
            draws=self.draws,
            settings=dict(self.settings),
            outputs=dict(self.outputs),
            cases=[c.to_dict() for c in self.cases],
        )


# ---------------------------------------------------------------------------------------------
# built-in studies

FACTORS = (0.75, 0.9, 1.1, 1.25)
NOISE_LEVELS = (1e-3, 3e-3, 1e-2, 3e-2)
PERTURBATIONS = (0.05, 0.1, 0.2)
DELAYS = (0.005, 0.01, 0.02, 0.04)
SERVO_BANDWIDTHS = (100.0, 50.0, 25.0)
INPUT_NOISE = (0.005, 0.02)


def _factor(f: float) -> str:
    return f"{f:g}x"


def robustness() -> Study:
    """The double-pendulum-style robustness study (see the module)."""
    cases = [Case("nominal", "nominal")]
    for p in SCALED_PARAMETERS:
        for f in FACTORS:
            cases.append(Case(f"{p}-{_factor(f)}", "parameters", scale={p: f}))
    for s in NOISE_LEVELS:
        cases.append(Case(f"noise-{s:g}", "noise", options=dict(noise=s)))
    cases.append(Case("uncertainty-0.25", "uncertainty", options=dict(uncertainty=0.25)))
    for a in PERTURBATIONS:
        cases.append(Case(f"perturbation-{a:g}", "perturbation", perturbation=a))
    # the laboratory cases run with the measured-mode feedback (swing_up's choice with a laboratory):
    # this case is their baseline without any effect
    cases.append(Case("measured-mode", "measured-mode", options=dict(mode="measured")))
    for d in DELAYS:
        cases.append(Case(f"delay-{d * 1e3:g}ms", "delay", lab=dict(delay=d)))
    for w in SERVO_BANDWIDTHS:
        cases.append(Case(f"servo-{w:g}", "responsiveness", lab=dict(servo_bandwidth=w)))
    for s in INPUT_NOISE:
        cases.append(Case(f"input-noise-{s:g}", "input-noise", lab=dict(input_noise=s)))
    return Study(
        "robustness",
        tuple(cases),
        draws=4,
        description="each plant parameter at 0.75/0.9/1.1/1.25x, measurement noise, +-25% nominal-model "
        "draws, input perturbations, and (with laboratory effects) delay, servo bandwidth, input noise",
    )


FB_SCALES = (0.25, 0.5, 1.0, 2.0)
GAIN_FACTORS = (0.25, 0.5, 1.0, 2.0, 4.0)


def gains() -> Study:
    """The gain grid: feedback scale by learning-gain factor (see the module)."""
    cases = []
    for fb in FB_SCALES:
        for g in GAIN_FACTORS:
            cases.append(Case(f"fb{fb:g}-gain{g:g}", f"fb{fb:g}", options=dict(fb_scale=fb), gain=g))
    return Study(
        "gains", tuple(cases), draws=1, description="in-trial feedback scale x learning-gain factor on the nominal arm"
    )


STUDIES = {"robustness": robustness, "gains": gains}


def study_names() -> tuple[str, ...]:
    """Names of the built-in studies."""
    return tuple(STUDIES)


def get_study(name: str) -> Study:
    """A built-in study by name, or a user study from a TOML file path (ends in ``.toml``)."""
    if isinstance(name, str) and name.endswith(".toml"):
        return load_study(name)
    if name not in STUDIES:
        raise ValueError(f"study must be one of {', '.join(map(repr, STUDIES))} or a .toml file; got {name!r}")
    return STUDIES[name]()


_CASE_KEYS = {"name", "category", "scale", "perturbation", "lab", "gain", "stochastic"}
_STUDY_KEYS = {"name", "description", "methods", "draws", "settings", "outputs", "cases"}


def load_study(path: str) -> Study:
    """A study from a TOML file (format in the module docstring); ValueError naming the file on any problem."""
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise ValueError(f"study file {path!r} cannot be read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"study file {path!r} does not parse: {exc}") from None
    try:
        bad = sorted(set(data) - _STUDY_KEYS)
        if bad:
            raise ValueError(f"unknown key(s) {', '.join(bad)}; known: {', '.join(sorted(_STUDY_KEYS))}")
        raw = data.get("cases")
        if not isinstance(raw, list) or not raw:
            raise ValueError("it needs at least one [[cases]] table")
        cases = []
        for i, c in enumerate(raw):
            if not isinstance(c, dict) or "name" not in c:
                raise ValueError(f"case {i + 1} needs a name")
            known = {k: v for k, v in c.items() if k in _CASE_KEYS}
            options = {k: v for k, v in c.items() if k not in _CASE_KEYS}
            cases.append(Case(**known, options=options))
        methods = data.get("methods", Study.methods)
        if isinstance(methods, str) or not all(isinstance(m, str) for m in methods):
            raise ValueError(f"methods must be a list of names, got {methods!r}")
        settings = data.get("settings", {})
        outputs = data.get("outputs", {})
        if not isinstance(settings, dict) or not isinstance(outputs, dict):
            raise ValueError("settings and outputs must be tables")
        return Study(
            name=str(data.get("name", path)),
            cases=tuple(cases),
            methods=tuple(methods),
            draws=data.get("draws", 1),
            settings=settings,
            outputs=outputs,
            description=str(data.get("description", "")),
        )
    except (ValueError, TypeError) as exc:
        raise ValueError(f"study file {path!r}: {exc}") from None
