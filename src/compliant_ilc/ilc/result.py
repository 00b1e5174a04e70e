"""The outcome of a learning run: per-iteration records, the trials, the verdict."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .. import plots
from ..model.params import ArmParams
from ..simulate.record import Record
from ..simulate.trial import Trial
from ..system.feedback import Feedback
from ..system.output import describe_output

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["LearningResult"]


@dataclass
class LearningResult:
    """Outcome of a learning run; one entry per iteration (trial) along axis 0.

    Attributes
    ----------
    rms : ndarray, shape (J,)
        RMS of y_d - y over [0, t_f] [rad], per iteration.
    rms_hold : ndarray, shape (J,)
        RMS of y_d - y over the hold (t_f, t_f + hold] [rad] (NaN without a hold).
    max_u : ndarray, shape (J,)
        max ``|u|`` of the input that acted over the trial (N m, or rad for a motor-equilibrium
        input): the record's ``applied`` (the servo's output with a laboratory).
    fb_share : ndarray, shape (J,)
        ||u_fb||_2 / ||u||_2 of the command over the trial: how much of it is feedback.
    final_q, final_qd : ndarray, shape (J, n)
        State at the end of each trial [rad, rad/s].
    trials : list of Trial or Record
        The trials kept, in order (``trials[j].u_ff``, ``trials[j].u_fb`` split the input): the
        simulated :class:`~compliant_ilc.simulate.trial.Trial` (true state) for a simulated
        plant, the measured :class:`~compliant_ilc.simulate.record.Record` otherwise. Every
        trial, unless the run kept only the first and the last (``keep_trials`` of
        :func:`~compliant_ilc.ilc.loop.run_learning`); ``trial_iterations`` says which.
    status : str
        ``"ok"`` when the run completed its iterations, ``"diverged"`` when it was stopped
        (:data:`~compliant_ilc.simulate.record.STATUSES`).
    stop_reason : str
        Why the loop ended (completed, or the divergence reason).
    diagnostics : list of str
        Assumption checks before the run and explanations after it.
    continuation : Trial or None
        ``settle`` seconds after the last trial with the learned equilibrium input held
        constant and the feedback on, from the final state (None if the run diverged).
    t : ndarray, shape (K,)
        Sample times [s]. ``yd`` (K, 3, m) the reference. ``C`` (m, n) the output matrix.
    tf, hold : float
        Tracking and hold durations [s].
    config : dict
        The run's configuration (JSON-ready): for :func:`~compliant_ilc.swing_up`, the dict of its
        :class:`~compliant_ilc.ilc.spec.SwingUpSpec` (``SwingUpSpec.from_dict(config)`` gives the run back).
    stiffness_change : dict or None
        Proposition 1 along the last trial: ``{"mean", "max"}`` of the in-trial feedback's
        stiffness change ``|S d tau_fb / d q|`` [N m/rad]
        (``compliant_ilc.ilc.loop.last_trial_stiffness``); None without a feedback, for a
        robot's records, or before the run ended.
    design : dict
        What the run's design chose (JSON-ready): the output's weights, the feedback's gains
        and scale, the law's options, the in-trial feedback, the feedback design
        (:meth:`~compliant_ilc.ilc.phases.Design.to_dict`); empty for a loop run by hand.
    elapsed : float
        Wall time of the run [s].
    feedback : Feedback or None
        The in-trial feedback used in every trial.
    method : str
        Name of the learning law (:func:`compliant_ilc.ilc.base.method_names`).
    plant, nominal : ArmParams
        The simulated arm (for a robot: the nominal model, whose upright is the target) and
        the controller's model.
    interrupted : bool
        True when the run was stopped by an interrupt (Ctrl-C) before it finished: the
        per-iteration records cover the finished trials only (see
        :class:`~compliant_ilc.ilc.run.LearningInterrupted`).
    trial_iterations : list of int
        The iteration (1-based) of each entry of ``trials``.
    model_estimates : list of dict
        The learner's model refits (norm-optimal method with ``refine``), one dict per refit
        with ``trial``, ``names``, ``start``, ``values``, ``std``, ``accepted``,
        ``residual_rms``, ``previous_rms`` (see ``ModelRefiner``);
        empty without refinement. :func:`compliant_ilc.plots.plot_estimates` draws them.
    saturation : ndarray, shape (J,), or None
        With a laboratory (``lab=``): the fraction of each trial's samples whose applied input
        sat at a limit of the input range (column "sat" of the table); None without one.
    """

    rms: np.ndarray
    rms_hold: np.ndarray
    max_u: np.ndarray
    fb_share: np.ndarray
    final_q: np.ndarray
    final_qd: np.ndarray
    trials: list[Trial | Record]
    status: str
    stop_reason: str
    diagnostics: list
    continuation: Trial | None
    t: np.ndarray
    yd: np.ndarray
    C: np.ndarray
    tf: float
    hold: float
    config: dict
    plant: ArmParams = field(repr=False)
    nominal: ArmParams = field(repr=False)
    elapsed: float = 0.0
    feedback: Feedback | None = field(default=None, repr=False)
    method: str = "paper"
    interrupted: bool = False
    trial_iterations: list[int] = field(default_factory=list)
    model_estimates: list[dict] = field(default_factory=list)
    saturation: np.ndarray | None = None
    design: dict = field(default_factory=dict)
    stiffness_change: dict | None = None

    def __post_init__(self):
        if not self.trial_iterations:
            self.trial_iterations = list(range(1, len(self.trials) + 1))
        if len(self.trial_iterations) != len(self.trials):
            raise ValueError(
                f"trial_iterations must have one entry per trial ({len(self.trials)}), got {len(self.trial_iterations)}"
            )

    @property
    def diverged(self) -> bool:
        """True when learning stopped early because it diverged."""
        return self.status == "diverged"

    @property
    def iterations(self) -> int:
        """Number of trials run."""
        return int(self.rms.size)

    @property
    def last(self) -> Trial | Record:
        """The last trial."""
        return self.trials[-1]

    @property
    def upright_error(self) -> float:
        """max_i ``|q_i - q_bar_i|`` [rad] at the end of the last trial (q_bar the upright)."""
        return float(np.max(np.abs(self.final_q[-1] - self.plant.upright()))) if self.rms.size else math.nan

    @property
    def velocity_error(self) -> float:
        """max_i ``|qd_i|`` [rad/s] at the end of the last trial."""
        return float(np.max(np.abs(self.final_qd[-1]))) if self.rms.size else math.nan

    @property
    def settle_error(self) -> float:
        """max ``|q - q_bar|`` [rad] over the last second of the continuation (NaN if none)."""
        c = self.continuation
        if c is None or not c.ok:
            return math.nan
        k = max(0, c.t.size - int(round(1.0 / c.dt)))
        return float(np.max(np.abs(c.q[k:] - self.plant.upright()[None, :])))

    def iterations_to(self, tol: float) -> int | None:
        """First iteration (1-based) whose RMS is <= ``tol`` [rad], or None."""
        hit = np.nonzero(self.rms <= tol)[0]
        return int(hit[0]) + 1 if hit.size else None

    def swung_up(self, *, rms_tol: float = 1e-2, q_tol: float = 0.05, qd_tol: float = 0.1) -> bool:
        """True when the last trial tracked within ``rms_tol``, ended near the upright at rest and stayed.

        An interrupted run has not swung up (it did not finish).
        """
        if self.diverged or self.interrupted or not self.rms.size:
            return False
        ok = self.rms[-1] <= rms_tol and self.upright_error <= q_tol and self.velocity_error <= qd_tol
        if self.continuation is not None:
            ok = ok and self.settle_error <= q_tol
        return bool(ok)

    def _table(self) -> str:
        """The per-iteration table as text (the body of :meth:`summary`)."""
        hold = self.hold > 0
        head = (
            f"{'iter':>4}  {'RMS [0,tf] rad':>14}"
            + (f"  {'RMS hold rad':>12}" if hold else "")
            + f"  {'max|u|':>9}  {'fb share':>8}  {'max|q-q_up|':>11}  {'max|qd|':>8}"
            + (f"  {'sat':>6}" if self.saturation is not None else "")
        )
        lines = [head, "-" * len(head)]
        up = self.plant.upright()
        for j in range(self.iterations):
            row = f"{j + 1:>4}  {self.rms[j]:>14.3e}"
            if hold:
                row += f"  {self.rms_hold[j]:>12.3e}"
            row += (
                f"  {self.max_u[j]:>9.3f}  {self.fb_share[j]:>8.3f}  "
                f"{np.max(np.abs(self.final_q[j] - up)):>11.3e}  {np.max(np.abs(self.final_qd[j])):>8.3e}"
            )
            if self.saturation is not None and j < self.saturation.size:
                row += f"  {100 * self.saturation[j]:>5.1f}%"
            lines.append(row)
        return "\n".join(lines)

    def summary(self) -> str:
        """The learning table and the verdict: final RMS, end state, continuation, swung up or why not."""
        lines = [self._table(), ""]
        if self.interrupted:
            lines.append(f"INTERRUPTED: {self.stop_reason}")
        elif self.diverged:
            lines.append(f"DIVERGED: {self.stop_reason}")
        else:
            s = (
                f"final RMS {self.rms[-1]:.3e} rad; at the end max|q - q_up| = {self.upright_error:.2e} rad, "
                f"max|qd| = {self.velocity_error:.2e} rad/s"
            )
            c = self.continuation
            if c is not None:
                s += (
                    f"; after {c.t[-1]:g} s more with the learned equilibrium input: "
                    f"max|q - q_up| = {self.settle_error:.2e} rad"
                )
            lines.append(s)
            lines.append(f"swung up: {'yes' if self.swung_up() else 'no'}  ({self.elapsed:.1f} s)")
        if self.model_estimates:
            kept = sum(bool(e["accepted"]) for e in self.model_estimates)
            last = self.model_estimates[-1]
            fits = f"last fit's residual {last['residual_rms']:.3g} rad against {last['previous_rms']:.3g} rad before"
            if kept:
                lines.append(f"model refined after {len(self.model_estimates)} trials ({kept} fits kept); {fits}")
            else:
                lines.append(f"model kept as it was: {len(self.model_estimates)} refits, none accepted; {fits}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-ready summary: rms, final_q, status, diagnostics and more."""
        f = lambda a: [float(x) for x in np.asarray(a).ravel()]  # noqa: E731
        nan = lambda x: None if (x is None or (isinstance(x, float) and math.isnan(x))) else float(x)  # noqa
        return {
            "rms": f(self.rms),
            "rms_hold": [nan(x) for x in self.rms_hold],
            "max_u": f(self.max_u),
            "fb_share": f(self.fb_share),
            "saturation": None if self.saturation is None else f(self.saturation),
            "final_q": f(self.final_q[-1]) if self.rms.size else [],
            "final_qd": f(self.final_qd[-1]) if self.rms.size else [],
            "upright_error": nan(self.upright_error),
            "velocity_error": nan(self.velocity_error),
            "settle_error": nan(self.settle_error),
            "swung_up": self.swung_up(),
            "iterations": self.iterations,
            "status": self.status,
            "diverged": bool(self.diverged),
            "interrupted": bool(self.interrupted),
            "trials_kept": [int(j) for j in self.trial_iterations],
            "method": self.method,
            "stop_reason": self.stop_reason,
            "diagnostics": list(self.diagnostics),
            "output": describe_output(self.C),
            "output_weights": [f(r) for r in self.C],
            "elapsed_s": float(self.elapsed),
            "config": self.config,
            "design": self.design,
            "stiffness_change": self.stiffness_change,
            "model_estimates": [_estimate_dict(e) for e in self.model_estimates],
        }

    def plot(self, kind: str = "summary", **kw) -> Figure:
        """Draw a figure of this run; see :func:`compliant_ilc.plots.plot_learning` (returns the figure)."""
        return plots.plot_learning(self, kind=kind, **kw)


def _estimate_dict(e: dict) -> dict:
    """One model refit as JSON (NaN as None)."""

    def num(x):
        x = float(x)
        return x if math.isfinite(x) else None

    out = {}
    for k, v in e.items():
        if isinstance(v, (list, tuple)):
            out[k] = [num(x) if isinstance(x, (float, int)) and not isinstance(x, bool) else x for x in v]
        elif isinstance(v, float):
            out[k] = num(v)
        else:
            out[k] = v
    return out
