"""Laboratory effects of a testbed as one frozen parameter object: servo, sensing, friction, sampling.

A simulated trial is ideal by default: the input is applied exactly and at once, the controller
reads every joint angle without delay or rounding, it runs at every simulation step, and the
joints have no friction but the model's damping. :class:`Lab` lists what a real testbed adds,
each effect switchable (:meth:`Lab.without`) and scalable (:meth:`Lab.scaled`); the closed-loop
sample (:func:`compliant_ilc.simulate.kernels.closed_loop_sample`) applies them.

What each effect does in a sample, in this order:

1. **Measurement.** The joint angles plus the encoder noise (``encoder_noise``, Gaussian) are
   rounded to the encoder's resolution (``encoder_resolution``) and reach the controller
   ``delay`` later (a whole number of samples).
2. **Controller rate.** The controller (its feedback and its measured-mode filter) runs every
   ``controller_period`` (a whole number of samples); between its ticks its command is held
   (zero-order hold), feedforward included.
3. **Servo.** The command is the set point of the motor's position servo, a first-order lag
   ``theta' = omega_s (theta_cmd - theta)`` of bandwidth ``servo_bandwidth``, discretized
   exactly over a sample, whose speed is limited to ``servo_rate`` and whose position stays in
   ``servo_range``. For torque input the servo is the drive's torque loop and the range is
   ``+-torque_limit``.
4. **Input noise.** Gaussian noise (``input_noise``) on the applied input, which stays in range.
5. **Friction.** Every joint has Coulomb (``coulomb_friction``, smoothed over
   ``friction_velocity``) and viscous (``viscous_friction``) friction inside every RK4 stage.

A record keeps both inputs (:class:`~compliant_ilc.simulate.record.Record`): ``u`` is the
controller's command (the feedforward plus the commanded feedback, after the zero-order hold of
step 2, before steps 3 and 4) with ``u_fb`` its feedback part, what the controller can send
again; ``u_applied`` is the input that acted, the servo's output in range with the input noise
(None when it equals ``u``). The learners build on the command. The
delay, the rounding and the encoder noise act on the joint angles: the ``"model"`` feedback mode
still reads the velocities exactly, the ``"measured"`` mode (what ``swing_up`` uses with a
laboratory unless told otherwise) reads angles only.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._checks import choice, finite_float

__all__ = ["EFFECTS", "LABS", "SCALABLE", "Lab", "as_lab"]

#: Effects that :meth:`Lab.without` switches off, and the fields each one sets.
EFFECTS: dict[str, tuple[str, ...]] = {
    "servo": ("servo_bandwidth", "servo_rate"),
    "range": ("servo_range", "torque_limit"),
    "delay": ("delay",),
    "quantization": ("encoder_resolution",),
    "encoder_noise": ("encoder_noise",),
    "friction": ("coulomb_friction", "viscous_friction"),
    "controller_period": ("controller_period",),
    "input_noise": ("input_noise",),
}

#: Fields that :meth:`Lab.scaled` multiplies (the range scales about its centre).
SCALABLE = (
    "servo_bandwidth",
    "servo_rate",
    "servo_range",
    "torque_limit",
    "delay",
    "encoder_resolution",
    "encoder_noise",
    "coulomb_friction",
    "viscous_friction",
    "friction_velocity",
    "controller_period",
    "input_noise",
)

_INF = math.inf


def _joint_values(name: str, value) -> float | tuple[float, ...]:
    """A friction coefficient: one non-negative number for every joint, or one per joint."""
    if np.isscalar(value) and not isinstance(value, (str, bytes)):
        return finite_float(name, value, nonnegative=True)
    try:
        items = [float(v) for v in value]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a non-negative number or a sequence of them, got {value!r}") from None
    return tuple(finite_float(f"{name}[{i}]", v, nonnegative=True) for i, v in enumerate(items))


def _limit(name: str, value, *, zero: bool = False) -> float:
    """A positive limit [unit/s or unit] that may be ``inf`` (no limit); 0 allowed with ``zero``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if math.isnan(v) or v < 0.0 or (v == 0.0 and not zero):
        raise ValueError(f"{name} must be {'non-negative' if zero else 'positive'} (inf: no limit), got {value!r}")
    return v


@dataclass(frozen=True)
class Lab:
    """The effects of a testbed on a trial (SI units); the defaults are an ideal laboratory (no effect).

    Parameters
    ----------
    servo_bandwidth : float
        Bandwidth omega_s [rad/s] of the first-order position servo of each actuated motor (the
        input's responsiveness); ``inf``: the input follows the command at once.
    servo_rate : float
        Largest speed [rad/s] of the servo (for torque input: slew rate [N m/s]); ``inf``: none.
    servo_range : (float, float)
        Range ``(lo, hi)`` [rad] of the motor equilibrium theta_e; the servo's position and the
        applied input stay in it. Must contain 0 (the arm hangs at theta_e = 0); ``swing_up``
        also checks that it contains the input that holds the upright.
    torque_limit : float
        Largest torque [N m] of a torque input (``|u| <= torque_limit``); ``inf``: none.
    delay : float
        Measurement delay [s]: the controller sees the joint angles of ``delay`` ago. A whole
        number of samples.
    encoder_resolution : float
        Step [rad] to which the measured joint angles are rounded; 0: exact.
    encoder_noise : float
        Standard deviation [rad] of Gaussian noise on each measured joint angle (added to a
        trial's own ``noise`` in quadrature).
    coulomb_friction : float or sequence of float
        Coulomb friction torque Fc [N m] of every joint (or one value per joint).
    viscous_friction : float or sequence of float
        Viscous friction Fv [N m s/rad] of every joint, on top of the model's damping F.
    friction_velocity : float
        Velocity scale v0 [rad/s] of the smoothed Coulomb law ``Fc tanh(qd / v0)``.
    controller_period : float
        Period [s] of the controller; 0: every sample. A whole number of samples.
    input_noise : float
        Standard deviation of Gaussian noise on the applied input [rad for theta_e, N m for torque].

    Notes
    -----
    :meth:`testbed` gives the values of the paper's testbed (qbMove Advanced arm, Sec. IV-B,
    input theta_e), each documented with its source there. Build a variant with
    :meth:`scaled`, :meth:`without` or ``dataclasses.replace``.
    """

    servo_bandwidth: float = _INF
    servo_rate: float = _INF
    servo_range: tuple[float, float] = (-_INF, _INF)
    torque_limit: float = _INF
    delay: float = 0.0
    encoder_resolution: float = 0.0
    encoder_noise: float = 0.0
    coulomb_friction: float | tuple[float, ...] = 0.0
    viscous_friction: float | tuple[float, ...] = 0.0
    friction_velocity: float = 0.01
    controller_period: float = 0.0
    input_noise: float = 0.0

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("servo_bandwidth", _limit("servo_bandwidth", self.servo_bandwidth))
        set_("servo_rate", _limit("servo_rate", self.servo_rate))
        set_("torque_limit", _limit("torque_limit", self.torque_limit))
        r = self.servo_range
        try:
            lo, hi = (float(v) for v in r)
        except (TypeError, ValueError):
            raise ValueError(f"servo_range must be a pair (lo, hi) of numbers [rad], got {r!r}") from None
        if math.isnan(lo) or math.isnan(hi) or not lo < hi:
            raise ValueError(f"servo_range must be a pair lo < hi [rad], got {r!r}")
        if not lo <= 0.0 <= hi:
            raise ValueError(f"servo_range must contain 0 (the arm hangs at theta_e = 0), got {r!r}")
        set_("servo_range", (lo, hi))
        set_("delay", finite_float("delay", self.delay, nonnegative=True))
        set_("encoder_resolution", finite_float("encoder_resolution", self.encoder_resolution, nonnegative=True))
        set_("encoder_noise", finite_float("encoder_noise", self.encoder_noise, nonnegative=True))
        set_("coulomb_friction", _joint_values("coulomb_friction", self.coulomb_friction))
        set_("viscous_friction", _joint_values("viscous_friction", self.viscous_friction))
        set_("friction_velocity", finite_float("friction_velocity", self.friction_velocity, positive=True))
        set_("controller_period", finite_float("controller_period", self.controller_period, nonnegative=True))
        set_("input_noise", finite_float("input_noise", self.input_noise, nonnegative=True))

    # ------------------------------------------------------------------ named laboratories
    @classmethod
    def testbed(cls) -> Lab:
        """The paper's testbed: two qbMove Advanced joints, theta_e driven at joint 1 (Sec. IV-B).

        Where each value comes from:

        * ``encoder_resolution = 2 pi / 2**15`` rad: the qbMove reports positions in ticks of
          pi / 2**14 rad (the position scale factor of qbrobotics' device interface, qb_move
          ROS driver).
        * ``servo_bandwidth = 60`` rad/s (about 10 Hz), ``servo_rate = 8`` rad/s: our
          assumption, as the paper publishes neither and assumes negligible motor dynamics. A
          geared DC motor under a position loop of that order follows the swing-up's theta_e,
          whose minimum-jerk profile moves about pi in 3 s (a peak speed near 2 rad/s).
        * ``servo_range = (-4, 4)`` rad: our assumption, wide enough for the upright (theta_e
          near pi plus the deflection that holds the links) and narrower than a free turn.
        * ``delay = 2`` ms and ``controller_period = 2`` ms: our assumption of a PC loop over the
          device's serial bus, one sample each way at 1 kHz.
        * ``encoder_noise = 3e-4`` rad: our assumption, about one and a half ticks of the encoder.
        * ``coulomb_friction = 0.005`` N m, ``viscous_friction = 0``: our assumption of the
          bearings' dry friction (the model's damping F = 0.1 N m s/rad already holds the
          viscous part identified in Sec. IV-A); ``friction_velocity = 0.01`` rad/s.
        * ``input_noise = 0``: no published figure; a robustness study scales it up.
        * ``torque_limit = inf``: the testbed's input is theta_e, not a torque.
        """
        return cls(
            servo_bandwidth=60.0,
            servo_rate=8.0,
            servo_range=(-4.0, 4.0),
            delay=2e-3,
            encoder_resolution=2.0 * math.pi / 2**15,
            encoder_noise=3e-4,
            coulomb_friction=0.005,
            controller_period=2e-3,
        )

    @property
    def ideal(self) -> bool:
        """True when no effect is on (a trial then equals one without a lab, bit for bit)."""
        return self == Lab(friction_velocity=self.friction_velocity)

    # ------------------------------------------------------------------ variants
    def without(self, *effects: str) -> Lab:
        """This lab with the named effects off (names in :data:`EFFECTS`)."""
        changes: dict[str, Any] = {}
        ideal = Lab()
        for e in effects:
            choice("effect", e, tuple(EFFECTS))
            for f in EFFECTS[e]:
                changes[f] = getattr(ideal, f)
        return dataclasses.replace(self, **changes)

    def scaled(self, **factors: float) -> Lab:
        """This lab with fields multiplied by factors, e.g. ``lab.scaled(delay=2, input_noise=3)``.

        A factor is a non-negative number; 0 switches a noise, a delay or a friction off. The
        servo's bandwidth and rate scale the input's responsiveness (a factor below 1 is a slower
        servo); ``servo_range`` scales about its centre. Unknown names are a TypeError.
        """
        changes: dict[str, Any] = {}
        for name, factor in factors.items():
            if name not in SCALABLE:
                raise TypeError(f"scaled() got an unexpected effect {name!r}; choose from {', '.join(SCALABLE)}")
            k = finite_float(name, factor, nonnegative=True)
            v = getattr(self, name)
            if name == "servo_range":
                c, w = 0.5 * (v[0] + v[1]), 0.5 * (v[1] - v[0])
                changes[name] = (c - k * w, c + k * w)
            elif isinstance(v, tuple):
                changes[name] = tuple(k * x for x in v)
            else:
                changes[name] = k * v if math.isfinite(v) else v
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ sizes at a sample time
    def samples(self, name: str, dt: float) -> int:
        """``delay`` or ``controller_period`` in samples of ``dt`` [s]; ValueError unless a whole number."""
        v = getattr(self, choice("name", name, ("delay", "controller_period")))
        k = v / dt
        r = int(round(k))
        if abs(k - r) > 1e-6 * max(1.0, k):
            raise ValueError(f"{name}={v!r} s must be a whole number of samples of dt={dt!r} s")
        return max(r, 1) if name == "controller_period" else r

    def friction(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(Fc, Fv)`` as arrays (n,) [N m, N m s/rad]; ValueError when a per-joint value has another length."""
        out = []
        for name in ("coulomb_friction", "viscous_friction"):
            v = getattr(self, name)
            a = np.full(n, v, dtype=float) if not isinstance(v, tuple) else np.asarray(v, dtype=float)
            if a.shape != (n,):
                raise ValueError(f"{name} must have one value per joint ({n}), got {v!r}")
            out.append(a)
        return out[0], out[1]

    def input_range(self, input_kind: str) -> tuple[float, float]:
        """The range of the applied input: ``servo_range`` for theta_e, ``+-torque_limit`` for a torque."""
        if input_kind == "equilibrium":
            return self.servo_range
        return (-self.torque_limit, self.torque_limit)

    def check_input(self, name: str, u, input_kind: str) -> None:
        """ValueError naming the range when the input values ``u`` [rad or N m] fall outside it."""
        lo, hi = self.input_range(input_kind)
        u = np.asarray(u, dtype=float)
        if u.size and (u.min() < lo or u.max() > hi):
            field = "servo_range" if input_kind == "equilibrium" else "torque_limit"
            raise ValueError(
                f"{field} ({lo:.4g}, {hi:.4g}) does not contain the {name} "
                f"(from {u.min():.4g} to {u.max():.4g}); widen it"
            )

    def to_dict(self) -> dict:
        """The fields as JSON-ready values (``inf`` as the string ``"inf"``)."""

        def js(v):
            if isinstance(v, tuple):
                return [js(x) for x in v]
            return v if math.isfinite(v) else ("inf" if v > 0 else "-inf")

        return {f.name: js(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d, name: str = "lab") -> Lab:
        """A laboratory from the fields of :meth:`to_dict` (``"inf"``/``"-inf"`` strings or floats;
        a field left out keeps its ideal value). ValueError naming ``name`` and the field otherwise."""
        if not isinstance(d, dict):
            raise ValueError(f"{name}: expected a table of the fields of Lab, got {d!r}")
        known = [f.name for f in dataclasses.fields(cls)]
        bad = sorted(set(d) - set(known))
        if bad:
            raise ValueError(f"{name}: unknown field {bad[0]!r} (fields: {', '.join(known)})")

        def value(v):
            if isinstance(v, list):
                return tuple(value(x) for x in v)
            return {"inf": _INF, "-inf": -_INF}.get(v, v) if isinstance(v, str) else v

        try:
            return cls(**{k: value(v) for k, v in d.items()})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name}: {exc}") from None

    def summary(self, input_kind: str | None = None) -> str:
        """One line: the effects that are on, with their values.

        With ``input_kind`` (``"torque"`` or ``"equilibrium"``), the range that does not act on
        that input is left out: ``servo_range`` bounds a motor equilibrium theta_e, ``torque_limit``
        a torque (:meth:`input_range`).
        """
        ideal = Lab()
        idle = {"torque": "servo_range", "equilibrium": "torque_limit"}.get(input_kind or "")

        def fmt(v):
            return "(" + ", ".join(fmt(x) for x in v) + ")" if isinstance(v, tuple) else f"{v:.4g}"

        on = [
            f"{f.name}={fmt(getattr(self, f.name))}"
            for f in dataclasses.fields(self)
            if f.name not in ("friction_velocity", idle) and getattr(self, f.name) != getattr(ideal, f.name)
        ]
        return "Lab: " + (", ".join(on) if on else "ideal (no effect)")


#: Named laboratories for ``lab=`` and ``--lab``.
LABS = {"ideal": Lab(), "testbed": Lab.testbed()}


def as_lab(lab) -> Lab | None:
    """``None``, a :class:`Lab`, or the name of one in :data:`LABS` ("ideal", "testbed")."""
    if lab is None or isinstance(lab, Lab):
        return lab
    if isinstance(lab, str):
        return LABS[choice("lab", lab, tuple(LABS))]
    raise ValueError(f"lab must be None, a Lab or one of {', '.join(map(repr, LABS))}; got {lab!r}")
