"""The paper's mixed feedforward/feedback ILC law (eqs. 7-8) with the gains of Theorem 2.

Trial j applies ``u_j(t) = u_ff,j(t) + u_fb,j(t)``. Between trials the feedforward is

    u_ff,j+1(t) = u_j(t) + Gamma_ff,j(t) e_j(t),      e_j = sum_i Ups_ff,i (y_d^(i) - y_j^(i)),

with ``Gamma_ff,j = (1 - epsilon) D^{-1}(x_j(t)) / Ups_ff,2`` (Theorem 2, eq. 32) from the
controller's nominal model along the recorded trial, and inside trial j+1 the feedback
``u_fb,j+1 = Gamma_fb e_j+1`` with ``Gamma_fb = D^{-1}(x_j+1)`` (the :class:`Feedback`).
The error of trial 0 is taken as zero, so the first trial applies the initial guess plus
the feedback. ``u_j`` is the record's command (``record.u``, what the controller sent), not
what a servo made of it (``record.u_applied``): the update builds on what the controller can
send again, and the decoupling D(x_j) is taken at the input that acted.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

# scipy.signal is imported where it is used: importing it (with scipy.stats) takes about
# a second, which a run whose law filters nothing would spend for nothing
from .._checks import choice, finite_float, float_tuple
from ..model.kernels import decoupling_many, pack
from ..model.params import ArmParams
from ..simulate.record import Record, as_record
from ..system.feedback import GAIN_RULES, paper_feedback
from . import _state
from .base import Problem, Setup, options_from, q_filter_corner, register
from .lifted import clip_input


def smoothed_derivatives(y: np.ndarray, dt: float, *, window: float = 0.05) -> np.ndarray:
    """Zero-phase estimate of y, y', y'' from noisy samples, shape (K, 3, m).

    A Savitzky-Golay fit (cubic, ``window`` seconds wide) applied offline to a whole recorded
    trial; usable between trials because the learning update is not causal in time.
    """
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    K = y.shape[0]
    w = max(5, int(round(window / dt)) | 1)
    if w >= K:
        w = K - 1 if (K - 1) % 2 == 1 else K - 2
    import scipy.signal  # where it is used (see the module's imports)

    out = np.empty((K, 3, y.shape[1]))
    for d in range(3):
        out[:, d, :] = scipy.signal.savgol_filter(y, w, 3, deriv=d, delta=dt, axis=0, mode="interp")
    return out


@dataclass(frozen=True)
class PaperOptions:
    """Options of the paper's law (``method="paper"``; keywords of :func:`compliant_ilc.swing_up`).

    Parameters
    ----------
    ff_gains : sequence of 3 floats
        ``(Ups_ff,0, Ups_ff,1, Ups_ff,2)`` (Table I, "Feedforward"); ``Ups_ff,2 > 0``.
    epsilon : float
        Theorem 2's epsilon in [0, 1): rho_ff = epsilon with a perfect model.
    gain_rule : {"theorem2", "remark4"}
        ``"theorem2"``: Gamma_ff,j(t) = (1 - epsilon) D^{-1}(x_j(t)) / Ups_ff,2 along the trial,
        and Gamma_fb = D^{-1}(x) in the trial. ``"remark4"``: constant Gamma_ff = (1 - epsilon) /
        (phi_2 Ups_ff,2) and Gamma_fb = 1 / phi_2, with phi_2 the largest ``|D|`` of the nominal
        model along the reference (signed like D): needs only the sign and a bound of the decoupling.
    derivatives : {"auto", "recorded", "smoothed"}
        Use the output derivatives the record holds (``record.y``: simulation, "model" feedback
        mode), or estimate them offline from the measured positions (hardware, "measured"
        mode). ``"auto"``: "smoothed" with the measured-mode feedback, else "recorded".
    q_filter : float or "auto" or None
        Cut-off [Hz] of a zero-phase low-pass Q filter applied to each new feedforward,
        ``u_ff,j+1 = Q(u_j + Gamma_ff,j e_j)``: the usual robustness filter of ILC practice, not
        part of the paper's law. It keeps learning from amplifying frequencies where the
        convergence condition (9) fails, e.g. around the corner of the measured-mode filter.
        ``None`` (or 0) is the paper's law; ``"auto"``: 2 Hz with the measured-mode feedback, else None.
    """

    ff_gains: tuple = (50.0, 5.0, 1.0)
    epsilon: float = 0.9
    gain_rule: str = "theorem2"
    derivatives: str = "auto"
    q_filter: float | str | None = "auto"

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("ff_gains", float_tuple("ff_gains", self.ff_gains, length=3, nonnegative=True))
        if self.ff_gains[2] <= 0.0:
            raise ValueError(f"ff_gains[2] (Ups_ff,r) must be positive, got {self.ff_gains!r}")
        set_("epsilon", finite_float("epsilon", self.epsilon))
        if not 0.0 <= self.epsilon < 1.0:
            raise ValueError(f"epsilon must be in [0, 1), got {self.epsilon!r}")
        choice("gain_rule", self.gain_rule, GAIN_RULES)
        choice("derivatives", self.derivatives, ("auto", "recorded", "smoothed"))
        if isinstance(self.q_filter, str):
            choice("q_filter", self.q_filter, ("auto",))
        else:
            set_("q_filter", q_filter_corner(self.q_filter))

    def resolved(self, mode: str) -> PaperOptions:
        """These options with ``"auto"`` replaced by the choice for the feedback ``mode``."""
        measured = mode == "measured"
        d = self.derivatives if self.derivatives != "auto" else ("smoothed" if measured else "recorded")
        qf = self.q_filter if self.q_filter != "auto" else (2.0 if measured else None)
        return dataclasses.replace(self, derivatives=d, q_filter=qf)


class PaperLearner:
    """Between-trial update of the paper's law (eqs. 7-8, Theorem 2 or Remark 4 gains).

    Holds the current feedforward; call :meth:`update` with the record of each trial. Usable
    with a simulator (:func:`compliant_ilc.swing_up`) or with a real robot (see the README).

    Parameters
    ----------
    nominal : ArmParams
        The controller's model (gains and D^{-1}).
    C : ndarray, shape (m, n)
        Output matrix.
    yd : ndarray, shape (K, 3, m)
        Reference and derivatives at the trial's samples.
    dt : float
        Sample time [s].
    u0 : ndarray, shape (K, m)
        Initial guess.
    options : PaperOptions, optional
        The law's settings; ``"auto"`` entries are taken as for the "model" feedback mode
        (recorded derivatives, no Q filter).
    input_limits : (float, float, float), optional
        ``(lo, hi, rate)``: range [u] and rate [u/s] of the input (a servo's); every feedforward
        is projected onto them (``lifted.clip_input``) and ``clipped`` lists, per
        update, the fraction of its samples that had to be moved.
    **kw
        Fields of :class:`PaperOptions` instead of ``options`` (an unknown name raises TypeError).
    """

    def __init__(
        self,
        nominal: ArmParams,
        C,
        yd,
        dt,
        u0,
        options: PaperOptions | None = None,
        *,
        input_limits: tuple[float, float, float] | None = None,
        **kw,
    ):
        if options is None:
            options = options_from(PaperOptions, "PaperLearner", kw)
        elif kw:
            raise TypeError("give the options either as a PaperOptions or as keywords, not both")
        if not isinstance(options, PaperOptions):
            raise TypeError(f"options must be a PaperOptions, got {type(options).__name__}")
        if not isinstance(nominal, ArmParams):
            raise ValueError(f"nominal must be an ArmParams, got {type(nominal).__name__}")
        self.options = options.resolved("model")
        self.nominal = nominal
        self.C = np.ascontiguousarray(np.asarray(C, dtype=float))
        self.yd = np.asarray(yd, dtype=float)
        self.dt = finite_float("dt", dt, positive=True)
        self.ff_gains = self.options.ff_gains
        self.epsilon = self.options.epsilon
        self.gain_rule = self.options.gain_rule
        self.derivatives = self.options.derivatives
        u0 = np.asarray(u0, dtype=float)
        if u0.shape != (self.yd.shape[0], nominal.m):
            raise ValueError(f"u0 must have shape ({self.yd.shape[0]}, {nominal.m}), got {u0.shape}")
        q_filter = self.options.q_filter
        assert not isinstance(q_filter, str)  # resolved() replaces "auto"
        self.q_filter = q_filter
        if self.q_filter is not None and self.q_filter >= 0.5 / self.dt:
            raise ValueError(
                f"q_filter must be below the Nyquist frequency {0.5 / self.dt:g} Hz, got {self.q_filter!r}"
            )
        # the Q filter's coefficients, designed once for the run
        self._q_ba = None
        if q_filter is not None:
            import scipy.signal  # where it is used (see the module's imports)

            self._q_ba = scipy.signal.butter(2, q_filter, fs=1.0 / self.dt)
        self.limits = input_limits
        self.u_ff, frac = clip_input(u0.copy(), self.limits, self.dt)
        self.clipped: list[float] = [frac] if self.limits is not None else []
        self.iteration = 0
        self._phi2: float | None = None

    # ------------------------------------------------------------------ gains
    def decoupling_along(self, q: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Nominal decoupling matrices D(x(t)), shape (K, m, m), along positions ``q`` (K, n), inputs ``u``."""
        K = q.shape[0]
        D = np.empty((K, self.C.shape[0], self.nominal.m))
        ok = decoupling_many(
            np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(u, dtype=float), self.C, pack(self.nominal), D
        )
        if not ok:
            raise ValueError("the nominal mass matrix is not positive definite along the trial")
        return D

    def phi2(self) -> float:
        """Signed bound of the nominal decoupling along the reference (Remark 4)."""
        if self._phi2 is None:
            a = list(self.nominal.actuated)
            qa = self.yd[:, 0, :] @ np.linalg.inv(self.C[:, a]).T
            q = np.zeros((self.yd.shape[0], self.nominal.n))
            q[:, a] = qa
            D = self.decoupling_along(q, self.u_ff)
            d = D.reshape(D.shape[0], -1)[:, 0] if D.shape[1] == 1 else np.linalg.det(D)
            k = int(np.argmax(np.abs(d)))
            self._phi2 = float(d[k])
        return self._phi2

    def gamma_ff(self, q: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Gamma_ff,j(t), shape (K, m, m), along the recorded positions ``q`` and inputs ``u``."""
        m = self.nominal.m
        scale = (1.0 - self.epsilon) / self.ff_gains[2]
        if self.gain_rule == "remark4":
            return np.broadcast_to(np.eye(m) * scale / self.phi2(), (q.shape[0], m, m)).copy()
        D = self.decoupling_along(q, u)
        det = np.abs(D[:, 0, 0]) if m == 1 else np.abs(np.linalg.det(D))
        bad = ~np.isfinite(det) | (det < 1e-12)
        if np.any(bad):
            k = int(np.argmax(bad))
            raise ValueError(f"the decoupling matrix D(x) is singular at t = {k * self.dt:.3f} s (Assumption A2 fails)")
        if m == 1:
            return scale / D
        return np.linalg.inv(D) * scale

    # ------------------------------------------------------------------ learning
    def error(self, ym: np.ndarray) -> np.ndarray:
        """e_j = sum_i Ups_ff,i (y_d^(i) - y^(i)), shape (K, m), from measured ``ym`` (K, 3, m) (eq. 8)."""
        g = np.asarray(self.ff_gains)
        return np.einsum("i,kim->km", g, self.yd - ym)

    def update(self, record: Record) -> None:
        """Compute the next feedforward from the record of the trial just run (eq. 7).

        Parameters
        ----------
        record : Record
            What the trial measured (a simulated :class:`~compliant_ilc.simulate.trial.Trial`
            gives its ``record``): the measured positions give D(x_j) and, with
            ``derivatives="smoothed"``, the output derivatives; ``"recorded"`` reads ``record.y``.
        """
        record = as_record(record)
        K = self.yd.shape[0]
        if record.steps != K:
            raise ValueError(f"the record has {record.steps} samples, expected {K}")
        q_measured = record.q
        if self.derivatives == "smoothed":
            ym = smoothed_derivatives(q_measured @ self.C.T, self.dt)
        else:
            if record.y is None:
                raise ValueError(
                    "derivatives='recorded' needs the record's output derivatives (record.y); "
                    "use derivatives='smoothed' to estimate them from the measured positions"
                )
            ym = record.y
        e = self.error(ym)
        # D(x_j) at the input that acted; the update builds on the command the controller sent
        # (with a servo the two differ: building on the servo's output restarts every trial from
        # the lagged input)
        G = self.gamma_ff(q_measured, record.applied)
        u_next = record.u + np.einsum("kij,kj->ki", G, e)
        if self.q_filter is not None and self._q_ba is not None:
            import scipy.signal  # where it is used (see the module's imports)

            b, a = self._q_ba
            u_next = scipy.signal.filtfilt(
                b, a, u_next, axis=0, padtype="odd", padlen=min(K - 1, 3 * int(1.0 / (self.q_filter * self.dt)))
            )
        self.u_ff, frac = clip_input(u_next, self.limits, self.dt)
        if self.limits is not None:
            self.clipped.append(frac)
        self.iteration += 1

    def feedforward(self) -> np.ndarray:
        """The feedforward input to apply in the next trial, shape (K, m)."""
        return self.u_ff.copy()

    # ------------------------------------------------------------------ checkpoint
    def state(self) -> tuple[dict, dict]:
        """The learned state (``Resumable``): the feedforward, the updates, phi_2."""
        return dict(iteration=self.iteration, clipped=list(self.clipped), phi2=self._phi2), dict(u_ff=self.u_ff)

    def restore(self, scalars: dict, arrays: dict) -> None:
        """Set the :meth:`state` of a learner built for the same problem back (ValueError when foreign)."""
        owner = "the paper learner's state"
        _state.keys(owner, scalars, ("iteration", "clipped", "phi2"))
        _state.keys(owner + " (arrays)", arrays, ("u_ff",))
        u_ff = _state.array(owner, arrays, "u_ff", self.u_ff.shape)
        iteration = _state.integer(f"{owner}: iteration", scalars["iteration"])
        clipped = _state.float_list(f"{owner}: clipped", scalars["clipped"])
        phi2 = _state.number(f"{owner}: phi2", scalars["phi2"], optional=True)
        self.u_ff, self.iteration, self.clipped, self._phi2 = u_ff.copy(), iteration, clipped, phi2


@register(
    "paper",
    options=PaperOptions,
    needs_minimum_phase=True,
    # Gamma_ff = (1 - epsilon) D^-1 / Ups_2: the default epsilon = 0.9 gives the gain 0.1
    learning_gain=lambda factor: dict(epsilon=max(0.0, 1.0 - 0.1 * factor)),
    summary="the paper's mixed law (eqs. 7-8): causal update u_j + Gamma_ff e_j, feedback Gamma_fb e_j+1 "
    "(Theorem 2 or Remark 4 gains)",
)
def build_paper(problem: Problem, options: PaperOptions) -> Setup:
    """The paper's learner and its in-trial feedback (Theorem 2's Gamma_fb = D^{-1}, or Remark 4's 1/phi_2)."""
    opts = options.resolved(problem.mode)
    learner = PaperLearner(
        problem.nominal, problem.C, problem.yd, problem.dt, problem.u0, opts, input_limits=problem.input_limits()
    )
    if problem.fb_scale == 0.0:
        return Setup(learner=learner, feedback=None, notes=("No in-trial feedback (fb_scale = 0).",))
    phi2 = learner.phi2() if opts.gain_rule == "remark4" else None
    fb = paper_feedback(
        problem.fb_gains,
        mode=problem.mode,
        scale=problem.fb_scale,
        gain_rule=opts.gain_rule,
        phi2=phi2,
        bandwidth=problem.bandwidth,
        model=problem.fb_model,
    )
    return Setup(learner=learner, feedback=fb)
