"""A learning run as an object: its state between trials, so that it can be checkpointed and resumed.

:class:`LearningRun` holds everything a run of :func:`~compliant_ilc.ilc.loop.run_learning`
carries from one trial to the next: the plant (with its noise generator), the learner (with
its whole state), the per-iteration records and the trials kept. Its progress is
:meth:`LearningRun.state` (JSON data and arrays); with the learner's and the plant's state
(:class:`~compliant_ilc.ilc.base.Resumable`) it is what a run directory's checkpoint holds, and a
run rebuilt from its spec (``LearningRun.origin``) with that state set back continues to the
same numbers as the run that was not stopped. Ctrl-C during :meth:`LearningRun.run` raises
:class:`LearningInterrupted`, which carries the result of the finished iterations.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .._checks import choice, positive_int
from .._limits import TRIAL_BUDGET, require_memory
from ..model.params import ArmParams
from ..simulate.plant import Plant, SimulatedArm
from ..simulate.record import as_record
from ..simulate.trial import Trial
from ..system.feedback import Feedback
from . import _state
from .base import Learner
from .result import LearningResult

__all__ = ["KEEP_TRIALS", "LearningInterrupted", "LearningRun"]

#: What a run keeps of its trials' arrays: ``"all"``; ``"ends"``: the first and the last;
#: ``"auto"``: all when ``iterations`` trials of the first one's size fit in
#: :data:`~compliant_ilc._limits.TRIAL_BUDGET` (256 MiB), else the ends.
KEEP_TRIALS = ("auto", "all", "ends")

#: The records a run keeps per iteration (lists of floats).
_PER_ITERATION = ("rms", "rms_hold", "max_u", "share", "saturation")


class LearningInterrupted(KeyboardInterrupt):
    """An interrupt (Ctrl-C) stopped a learning run; ``result`` holds its finished iterations.

    A ``KeyboardInterrupt``, so a script still stops; ``result.interrupted`` is True.
    """

    def __init__(self, result: LearningResult):
        super().__init__(f"learning interrupted after {result.iterations} iterations")
        self.result = result


def _rms(err):
    return float(np.sqrt(np.mean(err**2))) if err.size else math.nan


def _final_velocity(rec, dt: float) -> np.ndarray:
    """The joint velocities at the end of a record: measured, or the backward difference of the last two samples."""
    if rec.qd is not None:
        return rec.qd[-1].copy()
    return (rec.q[-1] - rec.q[-2]) / dt


def _nbytes(trial) -> int:
    return int(sum(v.nbytes for v in vars(trial).values() if isinstance(v, np.ndarray)))


class LearningRun:
    """The state of a learning run between trials.

    Built by :func:`~compliant_ilc.ilc.loop.run_learning` (whose parameters it takes, checked
    there); :meth:`run` runs the remaining trials and returns the
    :class:`~compliant_ilc.ilc.result.LearningResult`.

    Attributes
    ----------
    done : int
        Trials finished (recorded, and learned from when another trial follows).
    finished : bool
        No trial is left: all were run, or the run stopped (diverged).
    keep : {"auto", "all", "ends"}
        What is kept of the trials' arrays (``KEEP_TRIALS``).
    elapsed : float
        Wall time spent so far [s], over every resumption.
    report : AnalysisReport or None
        The pre-run analysis, used to explain a divergence.
    origin : dict or None
        The spec the run was built from (:meth:`SwingUpSpec.to_dict`, at its first length), from
        which a checkpoint rebuilds it; None for a run built by hand (:func:`run_learning`).
    """

    def __init__(
        self,
        plant: Plant,
        learner: Learner,
        *,
        C: np.ndarray,
        yd: np.ndarray,
        tf: float,
        iterations: int,
        nominal: ArmParams,
        feedback: Feedback | None,
        arm: ArmParams,
        settle: float,
        divergence_factor: float,
        diagnostics: list,
        config: dict,
        method: str,
        keep: str = "all",
        design: dict | None = None,
        origin: dict | None = None,
    ):
        self.plant = plant
        self.learner = learner
        self.C, self.yd, self.tf, self.iterations = C, yd, float(tf), int(iterations)
        self.nominal, self.feedback, self.arm = nominal, feedback, arm
        self.settle, self.divergence_factor = float(settle), float(divergence_factor)
        self.diagnostics, self.config, self.method = list(diagnostics), dict(config), method
        self.design = dict(design or {})
        self.origin = None if origin is None else copy.deepcopy(origin)
        self.keep = choice("keep_trials", keep, KEEP_TRIALS)
        self._keep_asked = self.keep  # "auto" is resolved at the first trial, and again by extend()
        self._learned = 0  # the last trial the learner has learned from
        self._extended = False
        self.done = 0
        self.finished = False
        self.rms: list[float] = []
        self.rms_hold: list[float] = []
        self.max_u: list[float] = []
        self.share: list[float] = []
        #: per trial, the fraction of samples whose applied input sat at the laboratory's range
        self.saturation: list[float] = []
        self.final_q: list[np.ndarray] = []
        self.final_qd: list[np.ndarray] = []
        self.trials: list = []
        self.trial_iterations: list[int] = []
        self.t: np.ndarray | None = None
        self.dt = math.nan
        self._in_track = np.zeros(0, dtype=bool)
        self.status, self.reason = "ok", f"completed {self.iterations} iterations"
        self.continuation: Trial | None = None
        self._continued = False
        self.elapsed = 0.0
        self.report: Any = None  # the AnalysisReport of the pre-run checks

    # ------------------------------------------------------------------ one trial
    def _keep_trial(self, out, j: int) -> None:
        if self.keep == "auto" and not self.trials:
            self.keep = "all" if _nbytes(out) * self.iterations <= TRIAL_BUDGET else "ends"
        if self.keep == "ends" and len(self.trials) == 2:
            self.trials[1], self.trial_iterations[1] = out, j
        else:
            self.trials.append(out)
            self.trial_iterations.append(j)

    def step(self, progress: Callable[[int, int, float], None] | None = None) -> None:
        """Run the next trial, record it, check for divergence and learn from it."""
        if self.finished:
            return
        j = self.done
        K = self.yd.shape[0]
        out = self.plant.run(self.learner.feedforward())
        rec = as_record(out, "the plant's trial")
        truth = out if isinstance(out, Trial) else None
        self._keep_trial(out, j + 1)
        if self.t is None:
            self.t = rec.t if rec.steps == K else np.arange(K) * rec.dt
            self.dt = rec.dt
            self._in_track = self.t <= self.tf + 1e-12
        if not rec.ok:
            self._stop("diverged", f"trial {j + 1} {rec.message}")
            return
        if rec.steps != K:
            raise ValueError(f"the plant's trial {j + 1} has {rec.steps} samples, the reference {K}")
        y = truth.y[:, 0, :] if truth is not None else rec.output(self.C)
        err = self.yd[:, 0, :] - y
        r = _rms(err[self._in_track])
        self.rms.append(r)
        self.rms_hold.append(_rms(err[~self._in_track]))
        self.max_u.append(float(np.max(np.abs(rec.applied))))
        nu = float(np.linalg.norm(rec.u))
        self.share.append(float(np.linalg.norm(rec.u_fb)) / nu if nu > 0 else 0.0)
        lab = getattr(self.plant, "lab", None)
        if lab is not None:
            lo, hi = lab.input_range(self.arm.input)
            self.saturation.append(float(np.mean(np.any((rec.applied <= lo) | (rec.applied >= hi), axis=1))))
        self.final_q.append(truth.q[-1].copy() if truth is not None else rec.q[-1].copy())
        self.final_qd.append(truth.qd[-1].copy() if truth is not None else _final_velocity(rec, self.dt))
        if progress is not None:
            progress(j + 1, self.iterations, r)
        if not math.isfinite(r):
            self._stop("diverged", f"trial {j + 1}: the tracking error is not finite")
            return
        if j >= 1 and r > self.divergence_factor * self.rms[0] and r > 0.05:
            self._stop(
                "diverged",
                f"the tracking error grew from {self.rms[0]:.3g} rad (trial 1) to {r:.3g} rad "
                f"(trial {j + 1}): learning diverges",
            )
            return
        if j < self.iterations - 1:
            try:
                self.learner.update(rec)
            except ValueError as exc:
                self._stop("diverged", f"update after trial {j + 1} failed: {exc}")
                return
            self._learned = j + 1
        self.done = j + 1
        self.finished = self.done >= self.iterations

    def extend(self, iterations: int) -> None:
        """Set the run's number of iterations to ``iterations``: :meth:`run` then continues to it.

        A run that completed its iterations learns from its last trial first (a run does not
        update after its last trial), so the next trial is the one the longer run would have
        made; the continuation after the last trial is run again at the new end. With
        ``keep_trials="auto"`` the choice of the trials kept is made again for the new length
        (the first and the last only, once all of them would pass the budget). :meth:`run`
        checkpoints the extended run (``on_trial``) before its next trial, so an interrupt
        during that trial leaves a run that resumes. What was decided before the first trial
        stays as it was, e.g. the designed feedback of ``fb_gains="design"`` and the trials
        of its learning check (``min(iterations, 15)`` of the first length).

        Raises
        ------
        ValueError
            When ``iterations`` is below the trials already run, when the run stopped (diverged)
            instead of completing, when its last trial is not kept (it is, with every
            ``keep_trials`` choice, unless the run was changed by hand), when the update after
            the last trial fails, or when the trials kept would not fit in the memory available.
        """
        iterations = positive_int("iterations", iterations)
        if iterations < self.done:
            raise ValueError(f"iterations must be at least the {self.done} trials already run, got {iterations}")
        if self.status != "ok":
            raise ValueError(f"the run stopped ({self.reason}): it cannot be extended")
        if iterations == self.iterations:
            return
        keep = self.keep
        if self._keep_asked == "auto" and self.trials:
            keep = "all" if _nbytes(self.trials[0]) * iterations <= TRIAL_BUDGET else "ends"
        if keep == "all" and self.trials:
            require_memory(
                f"extending the run to {iterations} iterations",
                _nbytes(self.trials[0]) * iterations,
                detail="every trial kept",
                hint="keep fewer trials (keep_trials='ends')",
            )
        # the learner has learned from every trial but the last of a completed run (and from
        # that one too if the run was completed at a longer length and shortened since)
        learned = self._learned
        if self.done > learned:
            if not self.trial_iterations or self.trial_iterations[-1] != self.done:
                raise ValueError("the run's last trial is not kept: it cannot be extended")
            try:
                self.learner.update(as_record(self.trials[-1], "the run's last trial"))
            except ValueError as exc:
                raise ValueError(f"the update after trial {self.done} failed: {exc}") from None
            self._learned = self.done
        if keep == "ends" and len(self.trials) > 2:
            self.trials = [self.trials[0], self.trials[-1]]
            self.trial_iterations = [self.trial_iterations[0], self.trial_iterations[-1]]
        self.keep = keep
        self.iterations = iterations
        self.finished = self.done >= iterations
        self.reason = f"completed {iterations} iterations"
        if isinstance(self.config.get("run"), dict):  # a spec's dict (SwingUpSpec.to_dict)
            self.config["run"] = dict(self.config["run"], iterations=iterations)
        else:
            self.config["iterations"] = iterations
        self.continuation = None
        self._continued = False
        self._extended = True

    def _stop(self, status: str, reason: str) -> None:
        self.status, self.reason = status, reason
        self.done += 1
        self.finished = True

    def _continue(self) -> None:
        """The continuation after the last trial (a simulated plant only)."""
        self._continued = True
        last = self.trials[-1] if self.trials else None
        if (
            self.status == "ok"
            and self.rms
            and self.settle > 0
            and isinstance(self.plant, SimulatedArm)
            and isinstance(last, Trial)
        ):
            self.continuation = self.plant.continuation(last.u[-1], self.settle, q0=last.q[-1], qd0=last.qd[-1])

    # ------------------------------------------------------------------ checkpoint
    def state(self) -> tuple[dict, dict]:
        """The run's progress as JSON data and arrays: its records per iteration, status and counters.

        Not the learner, the plant, the kept trials or the continuation (each has its own state),
        nor what the run was built with (rebuilt from ``origin``).
        """
        scalars = dict(
            iterations=self.iterations,
            keep=self.keep,
            keep_asked=self._keep_asked,
            learned=self._learned,
            extended=self._extended,
            done=self.done,
            finished=self.finished,
            status=self.status,
            reason=self.reason,
            continued=self._continued,
            elapsed=self.elapsed,
            dt=self.dt,
            trial_iterations=list(self.trial_iterations),
            diagnostics=list(self.diagnostics),
        )
        n = self.nominal.n
        arrays = {k: np.asarray(getattr(self, k), dtype=float) for k in _PER_ITERATION}
        arrays.update(
            final_q=np.asarray(self.final_q, dtype=float).reshape(-1, n),
            final_qd=np.asarray(self.final_qd, dtype=float).reshape(-1, n),
        )
        if self.t is not None:
            arrays.update(t=self.t, in_track=self._in_track)
        return scalars, arrays

    def restore(self, scalars: dict, arrays: dict, *, trials: list, continuation: Trial | None) -> None:
        """Set the :meth:`state` of a run built alike back, with its kept ``trials`` and ``continuation``.

        Raises
        ------
        ValueError
            When the state is damaged or not one of such a run (keys, types, lengths, shapes).
        """
        owner = "the run's state"
        _state.keys(owner, scalars, self.state()[0].keys())
        S = dict(scalars)
        iterations = _state.integer(f"{owner}: iterations", S["iterations"], minimum=1)
        done = _state.integer(f"{owner}: done", S["done"])
        learned = _state.integer(f"{owner}: learned", S["learned"])
        if done > iterations + 1 or learned > done:
            raise ValueError(
                f"{owner}: {done} trials done and {learned} learned from do not fit {iterations} iterations"
            )
        keep, asked = S["keep"], S["keep_asked"]
        if keep not in KEEP_TRIALS or asked not in KEEP_TRIALS:
            raise ValueError(f"{owner}: keep must be one of {', '.join(KEEP_TRIALS)}, got {keep!r}")
        if S["status"] not in ("ok", "diverged") or not isinstance(S["reason"], str):
            raise ValueError(f"{owner}: status {S['status']!r} is not ok or diverged")
        kept = S["trial_iterations"]
        if not isinstance(kept, list) or len(kept) != len(trials):
            raise ValueError(f"{owner}: trial_iterations must list the {len(trials)} trials kept")
        kept = [_state.integer(f"{owner}: trial_iterations", j, minimum=1) for j in kept]
        n = self.nominal.n
        per = {k: _state.array(owner, arrays, k, (None,)) for k in _PER_ITERATION if k != "saturation"}
        J = per["rms"].shape[0]
        if any(a.shape[0] != J for a in per.values()):
            raise ValueError(f"{owner}: the per-iteration records have different lengths")
        saturation = _state.array(owner, arrays, "saturation", (None,))
        if saturation.shape[0] not in (0, J):
            raise ValueError(f"{owner}: 'saturation' has {saturation.shape[0]} entries, the run {J} iterations")
        final_q = _state.array(owner, arrays, "final_q", (J, n))
        final_qd = _state.array(owner, arrays, "final_qd", (J, n))
        t = in_track = None
        if "t" in arrays:
            t = _state.array(owner, arrays, "t", (self.yd.shape[0],))
            in_track = _state.array(owner, arrays, "in_track", t.shape, kind="b")
        extra = sorted(set(arrays) - {*_PER_ITERATION, "final_q", "final_qd", "t", "in_track"})
        if extra:
            raise ValueError(f"{owner}: unexpected array {extra[0]!r}")
        self.iterations, self.done, self._learned = iterations, done, learned
        self.keep, self._keep_asked = keep, asked
        self._extended = _state.flag(f"{owner}: extended", S["extended"])
        self.finished = _state.flag(f"{owner}: finished", S["finished"])
        self._continued = _state.flag(f"{owner}: continued", S["continued"])
        self.status, self.reason = S["status"], S["reason"]
        self.elapsed = float(_state.number(f"{owner}: elapsed", S["elapsed"]))  # type: ignore[arg-type]
        self.dt = float(_state.number(f"{owner}: dt", S["dt"]))  # type: ignore[arg-type]
        self.diagnostics = _state.strings(f"{owner}: diagnostics", S["diagnostics"])
        for k, a in per.items():
            setattr(self, k, [float(x) for x in a])
        self.saturation = [float(x) for x in saturation]
        self.final_q, self.final_qd = [r.copy() for r in final_q], [r.copy() for r in final_qd]
        if t is not None:
            self.t, self._in_track = t.copy(), in_track.copy()  # type: ignore[union-attr]
        self.trials, self.trial_iterations = list(trials), kept
        self.continuation = continuation

    # ------------------------------------------------------------------ the run
    def run(
        self,
        *,
        progress: Callable[[int, int, float], None] | None = None,
        on_trial: Callable[[LearningRun], None] | None = None,
    ) -> LearningResult:
        """Run the remaining trials and the continuation; return the result.

        Parameters
        ----------
        progress : callable, optional
            ``progress(j, J, rms)`` after every trial.
        on_trial : callable, optional
            ``on_trial(run)`` before the first trial, after every trial once the learner has
            learned from it (the moments a checkpoint of the run is consistent), and once more
            after the continuation.

        Raises
        ------
        LearningInterrupted
            On Ctrl-C (KeyboardInterrupt), with the result of the finished iterations.
        """
        t0 = time.perf_counter()
        try:
            if on_trial is not None and ((self.done == 0 and not self.trials) or self._extended):
                on_trial(self)  # before the first trial, or of a run just extended (its new length)
            self._extended = False
            while not self.finished:
                self.step(progress)
                if on_trial is not None:
                    self.elapsed += time.perf_counter() - t0
                    t0 = time.perf_counter()
                    on_trial(self)
            if not self._continued:
                self._continue()
                if on_trial is not None:
                    on_trial(self)
        except KeyboardInterrupt:
            self.elapsed += time.perf_counter() - t0
            raise LearningInterrupted(self.result(interrupted=True)) from None
        self.elapsed += time.perf_counter() - t0
        return self.result()

    def result(self, *, interrupted: bool = False) -> LearningResult:
        """The result of the iterations recorded so far."""
        n = self.nominal.n
        J = len(self.rms)
        status, reason = self.status, self.reason
        if interrupted:
            reason = f"interrupted after {J} of {self.iterations} iterations"
        diag = list(self.diagnostics)
        cont = self.continuation
        if status == "diverged":
            diag.append(f"Learning stopped: {reason}.")
        elif cont is not None and not cont.ok:
            diag.append(f"The continuation with the learned equilibrium input failed: {cont.message}.")
        clipped = getattr(self.learner, "clipped", None)
        if clipped and max(clipped) > 0.0:
            diag.append(
                f"The learner projected its feedforward onto the input range and rate at up to "
                f"{100 * max(clipped):.3g}% of the samples of a trial ({sum(c > 0 for c in clipped)} of "
                f"{len(clipped)} inputs)."
            )
        sat = getattr(self, "saturation", [])
        t = self.t if self.t is not None else np.arange(self.yd.shape[0]) * float(getattr(self.plant, "dt", math.nan))
        hold = float(t[-1] - self.tf) if t.size and t[-1] > self.tf + 1e-12 else 0.0
        res = LearningResult(
            rms=np.asarray(self.rms),
            rms_hold=np.asarray(self.rms_hold),
            max_u=np.asarray(self.max_u),
            fb_share=np.asarray(self.share),
            final_q=np.asarray(self.final_q).reshape(-1, n),
            final_qd=np.asarray(self.final_qd).reshape(-1, n),
            trials=list(self.trials),
            status=status,
            stop_reason=reason,
            diagnostics=diag,
            continuation=cont,
            t=t,
            yd=self.yd,
            C=self.C,
            tf=self.tf,
            hold=hold,
            config=dict(self.config),
            design=dict(getattr(self, "design", {})),
            plant=self.arm,
            nominal=self.nominal,
            feedback=self.feedback,
            method=self.method,
            interrupted=interrupted,
            trial_iterations=list(self.trial_iterations),
            model_estimates=list(getattr(self.learner, "model_estimates", None) or []),
            saturation=np.asarray(sat[:J]) if sat else None,
        )
        res.elapsed = self.elapsed
        return res
