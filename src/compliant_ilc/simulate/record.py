"""What a trial measured: the record that learners, identification and analysis read.

A :class:`Record` holds what a controller sees of one trial and nothing else: the sample
times, the measured joint positions, the command it sent and its feedback part, and where the
robot measures them, the input that reached the joints (a servo's output), joint velocities
and the output with the derivatives its controller used.

The command ``u`` is what a robot log calls the command: the feedforward plus the commanded
feedback, after the controller's zero-order hold, before the servo, its range and any input
noise. It is what the controller can send again: a learner builds the next feedforward on it
(:mod:`compliant_ilc.ilc.paper`, eq. 7). ``u_applied`` is what acted on the arm, when it
differs from the command. A robot user fills one from a log with :meth:`Record.from_arrays`; the simulator's
:class:`~compliant_ilc.simulate.trial.Trial` carries one as ``trial.record``.

Every result of the package reports its outcome in one vocabulary, :data:`STATUSES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import plots

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: The status codes of trials, records and learning runs, with their meaning.
STATUSES: dict[str, str] = {
    "ok": "ran to the end",
    "nonfinite": "the state became non-finite",
    "blowup": "the state left the allowed bounds (|q| or |qd| too large): the trial blew up",
    "singular": "the decoupling matrix D(x) became singular (Assumption A2 fails)",
    "mass": "the mass matrix is not positive definite",
    "loop": "the implicit feedback (algebraic loop of eq. 7) did not converge",
    "error": "the trial stopped for another reason",
    "diverged": "learning diverged and was stopped",
}


def check_status(name: str, status: str) -> str:
    """``status`` if it is one of :data:`STATUSES`, else ValueError naming ``name``."""
    if status not in STATUSES:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, STATUSES))}; got {status!r}")
    return status


def _array(name: str, value, shape: tuple, *, finite: bool) -> np.ndarray:
    """``value`` as a read-only float array of ``shape`` (None in a shape: any length)."""
    if np.iscomplexobj(value):
        raise ValueError(f"{name} must be real, got complex values")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of real numbers, got {type(value).__name__}") from None
    if a.ndim != len(shape) or any(s is not None and a.shape[i] != s for i, s in enumerate(shape)):
        want = "(" + ", ".join("K" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        k = int(np.argmax(~np.isfinite(a).reshape(a.shape[0], -1).all(axis=1)))
        raise ValueError(f"{name} is not finite at sample {k}")
    return a


@dataclass(frozen=True, eq=False)
class Record:
    """The measurements of one trial. Time runs along axis 0; K samples.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Sample times [s], increasing and equally spaced.
    q : ndarray, shape (K, n)
        Measured joint angles [rad] (encoder readings: noise included).
    u : ndarray, shape (K, m)
        The controller's command (N m for torque input, rad for a motor-equilibrium input),
        sent on [t_k, t_k+1): feedforward plus the commanded feedback, after the zero-order
        hold, before servo, range and input noise.
    u_fb : ndarray, shape (K, m)
        Feedback part of ``u``; ``u - u_fb`` is the feedforward. Zeros when the trial ran open loop.
    y : ndarray, shape (K, 3, m) or None
        The output and its first two derivatives as the in-trial controller measured or
        estimated them [rad, rad/s, rad/s^2], when it recorded them.
    qd : ndarray, shape (K, n) or None
        Measured joint velocities [rad/s], when the robot measures them.
    status : str
        ``"ok"`` or why the trial stopped early (:data:`STATUSES`); the arrays hold the samples
        up to the stop.
    message : str
        Human-readable reason when ``status != "ok"``.
    u_applied : ndarray, shape (K, m) or None
        The input that acted on the arm (a servo's output, in its range, with its noise), when
        the robot measures it and it differs from ``u``; None: it equals ``u``. :attr:`applied`
        gives either.
    """

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray
    u_fb: np.ndarray
    y: np.ndarray | None = None
    qd: np.ndarray | None = None
    status: str = "ok"
    message: str = ""
    u_applied: np.ndarray | None = None

    @classmethod
    def from_arrays(
        cls,
        t,
        q,
        u,
        *,
        u_fb=None,
        y=None,
        qd=None,
        status: str = "ok",
        message: str = "",
        name: str = "record",
        u_applied=None,
    ) -> Record:
        """A checked record from a robot's log.

        Parameters
        ----------
        t : array_like, shape (K,)
            Sample times [s]: K >= 2, increasing, equally spaced (relative spread below 1e-6).
        q : array_like, shape (K, n) or (K,) for one joint
            Measured joint angles [rad].
        u : array_like, shape (K, m) or (K,) for one input
            The controller's command (what the log calls the command, before the servo).
        u_fb : array_like, shape (K, m), optional
            Feedback part of ``u`` (default zeros: the whole input was feedforward).
        u_applied : array_like, shape (K, m) or (K,) for one input, optional
            The input that reached the joints (e.g. the servo's measured position); default:
            the command.
        y : array_like, shape (K, 3, m), optional
            Measured or estimated output and derivatives used by the in-trial controller.
        qd : array_like, shape (K, n), optional
            Measured joint velocities [rad/s].
        status, message : str
            Outcome of the trial (:data:`STATUSES`).
        name : str
            How errors refer to this record (e.g. a file name).

        Raises
        ------
        ValueError
            Naming ``name`` and the field when a shape does not match, a value is not finite or
            complex, or the sample times are not increasing and equally spaced.
        """
        t = _array(f"{name}: t", t, (None,), finite=True)
        K = t.shape[0]
        if K < 2:
            raise ValueError(f"{name}: t must have at least 2 samples, got {K}")
        step = np.diff(t)
        if not np.all(step > 0.0):
            raise ValueError(f"{name}: t must be increasing")
        if np.ptp(step) > 1e-6 * step.mean():
            raise ValueError(f"{name}: t must be equally spaced (steps from {step.min():.6g} to {step.max():.6g} s)")
        q = np.asarray(q) if np.ndim(q) != 1 else np.asarray(q)[:, None]
        q = _array(f"{name}: q", q, (K, None), finite=True)
        u = np.asarray(u) if np.ndim(u) != 1 else np.asarray(u)[:, None]
        u = _array(f"{name}: u", u, (K, None), finite=True)
        m = u.shape[1]
        u_fb = np.zeros_like(u) if u_fb is None else _array(f"{name}: u_fb", u_fb, (K, m), finite=True)
        if y is not None:
            y = _array(f"{name}: y", y, (K, 3, m), finite=True)
        if qd is not None:
            qd = _array(f"{name}: qd", qd, (K, q.shape[1]), finite=True)
        if u_applied is not None:
            ua = np.asarray(u_applied) if np.ndim(u_applied) != 1 else np.asarray(u_applied)[:, None]
            u_applied = _array(f"{name}: u_applied", ua, (K, m), finite=True)
        check_status(f"{name}: status", status)
        return cls(t=t, q=q, u=u, u_fb=u_fb, y=y, qd=qd, status=status, message=str(message), u_applied=u_applied)

    @property
    def ok(self) -> bool:
        """True when the trial ran to the end."""
        return self.status == "ok"

    @property
    def steps(self) -> int:
        """Number of samples K."""
        return int(self.t.shape[0])

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.q.shape[1])

    @property
    def m(self) -> int:
        """Number of inputs."""
        return int(self.u.shape[1])

    @property
    def dt(self) -> float:
        """Sample time [s] (NaN with a single sample)."""
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else float("nan")

    @property
    def u_ff(self) -> np.ndarray:
        """Feedforward part of the input, shape (K, m)."""
        return self.u - self.u_fb

    @property
    def applied(self) -> np.ndarray:
        """The input that acted on the arm, shape (K, m): ``u_applied``, or ``u`` when None."""
        return self.u if self.u_applied is None else self.u_applied

    def output(self, C: np.ndarray) -> np.ndarray:
        """The measured output ``C q``, shape (K, m), for the output matrix ``C`` (m, n)."""
        return self.q @ np.asarray(C, dtype=float).T

    def summary(self) -> str:
        """One line: samples, duration, sizes, status."""
        s = (
            f"Record: {self.steps} samples over {self.t[-1] - self.t[0]:.3f} s (dt = {self.dt:.3g} s), "
            f"n = {self.n} joints, m = {self.m} inputs, status {self.status}"
        )
        return s + (f" ({self.message})" if self.message else "")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (sizes, span, status and the input range; not the arrays)."""
        return dict(
            samples=self.steps,
            duration=float(self.t[-1] - self.t[0]),
            dt=self.dt,
            n=self.n,
            m=self.m,
            status=self.status,
            message=self.message,
            max_u=float(np.max(np.abs(self.u))),
            max_u_fb=float(np.max(np.abs(self.u_fb))),
            max_u_applied=float(np.max(np.abs(self.applied))),
            has_velocities=self.qd is not None,
            has_outputs=self.y is not None,
        )

    def plot(self, **kw) -> Figure:
        """Joint angles and input over time (:func:`compliant_ilc.plots.plot_record`); returns the figure."""
        return plots.plot_record(self, **kw)


def as_record(obj: Any, name: str = "record") -> Record:
    """The :class:`Record` of a plant's trial: a record itself, or the ``record`` of a simulated trial.

    Raises
    ------
    TypeError
        When ``obj`` is neither.
    """
    if isinstance(obj, Record):
        return obj
    rec = getattr(obj, "record", None)
    if isinstance(rec, Record):
        return rec
    raise TypeError(f"{name} must be a Record (or a simulated Trial), got {type(obj).__name__}")
