"""What ``"auto"`` in a swing-up spec resolves to: the configuration that works for the arm given.

A :class:`~compliant_ilc.ilc.spec.SwingUpSpec` left at its defaults says ``"auto"`` for the
learning law, the in-trial feedback and the identification; :func:`resolve` turns them into the
configuration of the emulated experiments, from the spec alone and before any trial:

- the law and the output (``method="auto"``): the paper's law (eqs. 7-8) for an output that is
  minimum phase at the upright of the nominal model, as Assumption A6 asks, the norm-optimal
  method for a non-minimum-phase one (the tip angle of eq. 37), where the paper's causal update
  diverges. With ``output="auto"`` too: the designed minimum-phase output and the paper's law
  when the trials are the nominal model's (the plant is the model, the laboratory ideal: the
  paper's simulations); otherwise the tip with the norm-optimal method, the configuration that
  passes the emulated experiments of Sec. IV-B and the rows beyond Table I, where the designed
  output with the paper's law passes Table I's rows and few of the others (the reproduction's
  report, ``docs/reproduction``);
- the hold (``hold="auto"``): the law's (``Method.default_hold``:
  2 s for the norm-optimal method, which learns to stop there, else 0);
- the first input (``initial_guess="auto"``): zero in the paper's simulations, the reference
  in its experiments (a laboratory or a nominal model that is not the plant);
- the in-trial feedback (``fb_gains="auto"``): Table I's simulation gains when the model is the
  plant and the laboratory is ideal (the paper's simulations); otherwise the feedback designed on
  the sampled closed loop (``"design"``), and for the paper's law a learning check among Table I's
  feedforward gains and the same with their position and velocity weights doubled and
  quadrupled (:func:`ff_choices`, unless ``ff_gains`` is given);
- the identification (``identify="auto"``): for a model-based law (the norm-optimal method's
  update is the model's linearization) whose nominal model is not the plant, three excitation
  trials on the arm and a fit of the model to them before learning
  (:func:`~compliant_ilc.analysis.identification.excited.identify_by_excitation`); otherwise off.

Each choice that ``"auto"`` made is one sentence of the run's report (``Resolution.notes``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .base import get_method, method_options

if TYPE_CHECKING:
    from .spec import SwingUpSpec

__all__ = [
    "AUTO",
    "FF_WEIGHTS",
    "IDENTIFY_RECORDINGS",
    "TABLE_FB_GAINS",
    "Resolution",
    "ff_choices",
    "is_auto",
    "resolve",
]

AUTO = "auto"
#: Ups_fb of Table I's simulations (Sec. IV-A): the feedback's gains on the plant in an ideal laboratory.
TABLE_FB_GAINS = (200.0, 40.0, 1.0)
#: Multipliers of Ups_ff,0 and Ups_ff,1 in the candidates of the learning check (:func:`ff_choices`).
FF_WEIGHTS = (1.0, 2.0, 4.0)
#: Excitation trials of ``identify="auto"``.
IDENTIFY_RECORDINGS = 3


def ff_choices(gains) -> tuple:
    """The feedforward gains a learning check chooses from: ``gains`` and the same with the position
    and velocity weights ``Ups_ff,0``, ``Ups_ff,1`` scaled by :data:`FF_WEIGHTS` (faster learning
    of the slow error components; ``Ups_ff,2`` and epsilon, which set the Theorem 2 rate, unchanged)."""
    g0, g1, g2 = (float(x) for x in gains)
    return tuple((k * g0, k * g1, g2) for k in FF_WEIGHTS)


@dataclass(frozen=True)
class Resolution:
    """A spec's ``"auto"`` fields resolved (:func:`resolve`).

    Attributes
    ----------
    method : str
        The learning law.
    output : "auto", "tip" or tuple
        The output (``"auto"``: designed by the run).
    hold : float
        The hold at the upright [s].
    initial_guess : str
        The first input.
    fb_gains : tuple of 3 floats or "design"
        The in-trial feedback's gains.
    options : dict
        The law's options as given, with the learning check's ``ff_gains`` candidates where
        ``"auto"`` chose them.
    identify : int
        Excitation trials of the identification phase (0: none).
    notes : tuple of str
        One sentence per choice ``"auto"`` made, and why.
    """

    method: str
    output: str | tuple
    hold: float
    initial_guess: str
    fb_gains: tuple | str
    options: dict
    identify: int
    notes: tuple[str, ...] = ()


def _differs(spec: SwingUpSpec) -> str:
    """Why the plant's trials differ from the nominal model's ideal ones ("" when they do not)."""
    why = []
    if spec.nominal_model() != spec.arm:  # "linear-springs" of an arm with linear springs is the plant
        why.append("the nominal model is not the plant")
    if spec.lab is not None and not spec.lab.ideal:
        why.append("the laboratory has effects")
    return " and ".join(why)


#: The sample time of the ideal-tracking check of :func:`_moving_end` [s] (its end state agrees with
#: 1 ms to 1e-4 on the paper's arm) and the end state it calls at rest (:meth:`LearningResult.swung_up`'s).
_REST_DT, _REST_Q, _REST_QD = 0.01, 0.05, 0.1
#: Transitions longer than this [s] are not checked: the reference's accelerations fall as 1/t_f^2,
#: and on the paper's arm perfect tracking already ends at 0.022 rad/s for t_f = 5 s (0.1 is the bound).
_REST_TF = 10.0


def _moving_end(spec: SwingUpSpec) -> str:
    """Why perfect tracking of the designed output leaves the nominal arm off the upright or moving at
    t_f ("" when it ends at rest): :func:`~compliant_ilc.analysis.internal.ideal_tracking`."""
    from ..analysis.internal import ideal_tracking
    from ..simulate.trial import time_grid
    from ..system.output import describe_output, output_matrix
    from ..system.reference import MinimumJerk
    from .loop import default_output

    nom, tf = spec.nominal_model(), spec.task.tf
    if tf > _REST_TF:
        return ""  # slower than any swing-up whose internal motion is left moving; and a bounded check
    dt = max(spec.task.dt, _REST_DT)
    C = output_matrix(nom, default_output(nom, fb_gains=TABLE_FB_GAINS))
    yd = MinimumJerk(y_i=tuple(C @ np.zeros(nom.n)), y_f=tuple(C @ nom.upright()), tf=tf, hold=0.0)(
        time_grid(tf, dt), 2
    )
    try:
        it = ideal_tracking(nom, C, yd, dt=dt, tf=tf)
    except ValueError:
        return ""
    if it.ok and it.end_q <= _REST_Q and it.end_qd <= _REST_QD:
        return ""
    state = (
        "cannot be followed to the end"
        if not it.ok
        else f"ends {it.end_q:.2g} rad off the upright, moving at {it.end_qd:.2g} rad/s"
    )
    return f"perfect tracking of the designed output {describe_output(C)} over t_f = {tf:g} s {state}"


def _method(spec: SwingUpSpec, differs: str, notes: list[str], check_rest: bool) -> tuple[str, str | tuple]:
    """The law and the output (``differs``: :func:`_differs`; ``check_rest``: the ideal-tracking check)."""
    if spec.learning.method != AUTO:
        return spec.learning.method, spec.output
    if is_auto(spec.output):
        given = set(spec.learning.options)
        papers = sorted(given - get_method("norm-optimal").option_names)
        tips = sorted(given - get_method("paper").option_names)
        if papers:
            notes.append(
                f"Method paper (method auto): the options given ({', '.join(papers)}) are not the norm-optimal "
                "method's; the designed output is minimum phase at the upright, as the paper's law needs (A6)."
            )
            return "paper", spec.output
        if tips:
            notes.append(
                f"Output tip, method norm-optimal (method and output auto): the options given ({', '.join(tips)}) "
                "are the norm-optimal method's."
            )
            return "norm-optimal", "tip"
        if differs:
            notes.append(
                f"Output tip, method norm-optimal (method and output auto), since {differs}: the tip learned by "
                "the model-based, non-causal update is the configuration that passes the emulated experiments "
                "(give method paper for the designed output with the paper's law)."
            )
            return "norm-optimal", "tip"
        moving = _moving_end(spec) if check_rest else ""
        if moving:
            notes.append(
                f"Output tip, method norm-optimal (method and output auto): {moving}, which no learning of that "
                "output changes; the tip learned by the norm-optimal method ends at rest."
            )
            return "norm-optimal", "tip"
        notes.append(
            "Method paper (method auto): the designed output is minimum phase at the upright, as the paper's "
            "law needs (A6)."
        )
        return "paper", spec.output
    from ..analysis.linear import upright_zeros
    from ..system.output import describe_output, output_matrix

    C = output_matrix(spec.arm, spec.output)
    z = upright_zeros(spec.nominal_model(), C)
    rhp = z[z.real > 1e-9]
    if rhp.size:
        notes.append(
            f"Method norm-optimal (method auto): the output {describe_output(C)} has a zero at "
            f"{_fmt_zero(rhp[0])} 1/s, in the right half plane, at the upright of the nominal model (non-minimum "
            "phase, A6 fails), where the paper's causal update diverges; the norm-optimal update is non-causal."
        )
        return "norm-optimal", spec.output
    notes.append(
        f"Method paper (method auto): the output {describe_output(C)} is minimum phase at the upright of the "
        "nominal model, as the paper's law needs (A6)."
    )
    return "paper", spec.output


def _fmt_zero(z: complex) -> str:
    return f"{z.real:+.3g}" if abs(z.imag) < 1e-9 else f"{z.real:+.3g} {'+' if z.imag > 0 else '-'} {abs(z.imag):.3g}i"


def resolve(spec: SwingUpSpec, *, check_rest: bool = False) -> Resolution:
    """The law, the feedback's gains, the options and the identification that ``spec``'s ``"auto"`` fields stand for.

    A field that is not ``"auto"`` is kept as it is. TypeError names an option that the chosen
    law does not have (ValueError a bad value), saying which law ``"auto"`` chose.
    ``check_rest``: with ``method`` and ``output`` auto on the plant in an ideal laboratory, check
    first that perfect tracking of the designed output ends the arm at rest at the upright
    (:func:`~compliant_ilc.analysis.internal.ideal_tracking` on the nominal model, about a second),
    and take the tip with the norm-optimal method when it does not (short transitions).
    """
    notes: list[str] = []
    learning, fb = spec.learning, spec.feedback
    differs = _differs(spec)
    method, output = _method(spec, differs, notes, check_rest)
    law = get_method(method)
    options = dict(learning.options)
    hold = spec.task.hold
    if is_auto(hold):
        hold = law.default_hold
        if hold:
            notes.append(
                f"Hold {hold:g} s at the upright in every trial (hold auto: the {method} update learns to stop)."
            )
    guess = learning.initial_guess
    if is_auto(guess):
        guess = "reference" if differs else "zero"
        if differs:
            notes.append("First input: the reference (initial_guess auto), as in the paper's experiments.")
    gains: tuple | str = fb.gains
    if isinstance(gains, str) and gains == AUTO:
        if differs:
            gains = "design"
            text = f"Feedback designed on the sampled closed loop (fb_gains auto), since {differs}"
            if "ff_gains" in law.option_names and "ff_gains" not in options:
                default = law.options().ff_gains
                options["ff_gains"] = ff_choices(default)
                text += "; a learning check chooses the feedforward gains among " + ", ".join(
                    "(" + ", ".join(f"{x:g}" for x in g) + ")" for g in options["ff_gains"]
                )
            notes.append(text + ".")
        else:
            gains = TABLE_FB_GAINS
    if learning.method == AUTO:
        _check_options(method, options)
    identify = spec.identify
    if identify == AUTO:
        identify = IDENTIFY_RECORDINGS if law.model_based and spec.nominal != "plant" else 0
        if identify:
            notes.append(
                f"Nominal model identified from {identify} excitation trials on the arm before learning "
                f"(identify auto): the {method} update is model-based and the nominal model is not the plant."
            )
    elif identify == "off":
        identify = 0
    return Resolution(
        method=method,
        output=output,
        hold=float(hold),
        initial_guess=str(guess),
        fb_gains=gains,
        options=options,
        identify=int(identify),
        notes=tuple(notes),
    )


def _check_options(method: str, options: dict[str, Any]) -> None:
    """The options given with ``method="auto"`` against the law it chose (the first of several ff_gains)."""
    known = get_method(method).option_names
    for k in options:
        if k not in known:
            raise TypeError(
                f"{k} is not an option of method {method!r}, which method='auto' chose for this output "
                f"(its options: {', '.join(sorted(known))}); give the method that has it"
            )
    g = options.get("ff_gains")
    first = dict(options, ff_gains=g[0]) if isinstance(g, tuple) and g and isinstance(g[0], tuple) else options
    method_options(method, **first)


def is_auto(value) -> bool:
    """``value`` is the word ``"auto"`` (not an array or a sequence of weights)."""
    return isinstance(value, str) and value == AUTO
