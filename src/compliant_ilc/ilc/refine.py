"""Model refinement between trials: refit the learner's nominal model on the trials recorded so far.

:class:`ModelRefiner` keeps the most recent plant records, refits the identifiable parameters
(:func:`compliant_ilc.analysis.identification.identify`, warm-started from the current estimate and
from the segment states the previous fit left for the records it shared) and keeps a fit only
when it explains those records better than the current model does; otherwise the previous
model stays. A fit stops before its joint optimization when the current model already explains
the records to round-off (:data:`EXACT_RMS`). The norm-optimal learner (``refine`` of
:class:`~compliant_ilc.ilc.norm_optimal.NormOptimalOptions`) linearizes along its trials with
whatever model this holds.
"""

from __future__ import annotations

import copy
import math
import time
from collections import deque

import numpy as np

from ..analysis.identification import identify, parameter_names
from ..model.params import ArmParams
from ..simulate.record import Record, as_record
from ..simulate.sensitivity import SampledLoop
from . import _state

__all__ = ["EXACT_RMS", "REFINE_CHOICES", "ModelRefiner", "refine_model", "replan", "use_model"]

#: Below this residual RMS [rad] a model explains noise-free records to round-off: it is kept.
EXACT_RMS = 1e-9

#: Values of the ``refine`` option: ``"auto"`` refits after a trial whose tracking RMS exceeds
#: ``refine_rms``; True after every trial; False never.
REFINE_CHOICES = ("auto", True, False)


class ModelRefiner:
    """Refits a model on the last few records and logs every estimate.

    Parameters
    ----------
    nominal : ArmParams
        The starting model (its masses, last length, elastic law and actuation are kept).
    records : int
        How many of the most recent records each fit uses.
    segment : float
        Shooting segment of the fits [s].
    params : sequence of str or None
        Parameter groups to fit (default all identifiable ones).
    max_nfev : int
        Residual evaluations per fit.

    Attributes
    ----------
    arm : ArmParams
        The current estimate.
    estimates : list of dict
        One entry per fit: ``trial``, ``names``, ``start`` (the starting model's values),
        ``values`` and ``std`` (of the model in use after the fit), ``accepted``,
        ``residual_rms`` (the fit's) and ``previous_rms`` (the previous model's on the same
        records) [rad], ``records``, ``nfev``, ``seconds`` and ``reason`` when rejected.
    """

    def __init__(self, nominal: ArmParams, *, records: int = 3, segment: float = 0.5, params=None, max_nfev: int = 30):
        self.nominal = nominal
        self.arm = nominal
        self.params = params
        self.segment = float(segment)
        self.max_nfev = int(max_nfev)
        self.names = parameter_names(nominal, params)
        self._start = self._values(nominal)
        self._std = np.full(len(self.names), np.nan)
        self._records: deque[Record] = deque(maxlen=int(records))
        # per kept record, its segment states fitted for the current estimate (None: not yet)
        self._states: deque[np.ndarray | None] = deque(maxlen=int(records))
        self.estimates: list[dict] = []

    def _values(self, arm: ArmParams) -> list[float]:
        out = []
        for k in self.names:
            f, i = k[:-1].split("[")
            out.append(float(getattr(arm, f)[int(i)]))
        return out

    def add(self, record: Record) -> None:
        """Keep ``record`` (a completed trial) for the next fits."""
        self._records.append(record)
        self._states.append(None)

    def refit(self, trial: int) -> bool:
        """Refit on the kept records from the current estimate; True when the model changed."""
        t0 = time.perf_counter()
        entry: dict = dict(
            trial=int(trial), names=list(self.names), start=list(self._start), records=len(self._records)
        )
        try:
            fit = identify(
                self.nominal,
                list(self._records),
                params=self.params,
                segment=self.segment,
                start=self.arm,
                max_nfev=self.max_nfev,
                states=list(self._states),
                stop_rms=EXACT_RMS,
            )
        except (ValueError, np.linalg.LinAlgError) as exc:
            fit, reason = None, f"the fit failed: {exc}"
        if fit is not None:
            reason = ""
            if fit.initial_rms <= EXACT_RMS:
                reason = f"the current model already explains the records ({fit.initial_rms:.3g} rad)"
            elif not (math.isfinite(fit.residual_rms) and fit.residual_rms < (1.0 - 1e-3) * fit.initial_rms):
                reason = (
                    f"the fit ({fit.residual_rms:.3g} rad) does not explain the records better than the "
                    f"current model ({fit.initial_rms:.3g} rad)"
                )
        accepted = fit is not None and not reason
        if fit is not None and accepted:
            self.arm = fit.arm
            self._std = fit.std
        if fit is not None:
            # the states that fit the model now in use: the solution's, or the start's when it stays
            self._states = deque(fit.states if accepted else fit.start_states, maxlen=self._states.maxlen)
        entry.update(
            values=self._values(self.arm),
            std=[float(x) for x in self._std],
            accepted=bool(accepted),
            residual_rms=float(fit.residual_rms) if fit is not None else math.nan,
            previous_rms=float(fit.initial_rms) if fit is not None else math.nan,
            nfev=int(fit.nfev) if fit is not None else 0,
            seconds=time.perf_counter() - t0,
            reason=reason,
        )
        self.estimates.append(entry)
        return accepted

    # ------------------------------------------------------------------ checkpoint
    def state(self) -> tuple[dict, dict]:
        """What the fits changed (:class:`~compliant_ilc.ilc.base.Resumable`): estimate, records kept, log."""
        records = [_state.record_state(r) for r in self._records]
        scalars = dict(
            arm=None if self.arm is self.nominal else self.arm.to_dict(),
            estimates=copy.deepcopy(self.estimates),
            records=[sc for sc, _ in records],
        )
        arrays = dict(std=self._std)
        for i, (_, arr) in enumerate(records):
            arrays.update(_state.prefixed(arr, f"record{i}"))
        arrays.update({f"states{i}": x for i, x in enumerate(self._states) if x is not None})
        return scalars, arrays

    def restore(self, scalars: dict, arrays: dict) -> None:
        """Set the :meth:`state` of a refiner built from the same model back (ValueError when foreign)."""
        owner = "the model refiner's state"
        _state.keys(owner, scalars, ("arm", "estimates", "records"))
        arm = self.nominal if scalars["arm"] is None else ArmParams.from_dict(scalars["arm"], f"{owner}: arm")
        if (arm.n, arm.m) != (self.nominal.n, self.nominal.m):
            raise ValueError(f"{owner}: its model has {arm.n} links and {arm.m} inputs, the learner's {self.nominal.n}")
        std = _state.array(owner, arrays, "std", (len(self.names),))
        records = scalars["records"]
        if not isinstance(records, list) or len(records) > (self._records.maxlen or 0):
            raise ValueError(f"{owner}: records must be a list of at most {self._records.maxlen} trials")
        prefixes = tuple(f"record{i}." for i in range(len(records)))
        known = {"std"} | {f"states{i}" for i in range(len(records))}
        extra = sorted(k for k in arrays if k not in known and not k.startswith(prefixes))
        if extra:
            raise ValueError(f"{owner}: unexpected array {extra[0]!r}")
        kept = [
            as_record(
                _state.record_from_state(
                    f"{owner}: record {i}", sc, _state.sub(arrays, f"record{i}"), n=self.nominal.n, m=self.nominal.m
                )
            )
            for i, sc in enumerate(records)
        ]
        n2 = 2 * self.nominal.n
        states = [
            _state.array(owner, arrays, f"states{i}", (None, n2)).copy() if f"states{i}" in arrays else None
            for i in range(len(kept))
        ]
        self.arm, self._std = arm, std.copy()
        self._records.clear()
        self._records.extend(kept)
        self._states.clear()
        self._states.extend(states)
        self.estimates = _state.scalar_dicts(f"{owner}: estimates", scalars["estimates"])


def refine_model(learner, record: Record) -> bool:
    """The norm-optimal learner's refit after a plant trial; True when its model changed.

    Keeps ``record``; with ``refine="auto"`` refits only when the trial's tracking RMS exceeds
    ``refine_rms``. On a kept fit the learner's nominal and its sampled-loop linearization
    switch to the refined model (the feedback's Gamma keeps the controller's model, which the
    plant's feedback uses), and a replanning is due when the fit halved the residual.
    """
    refiner = learner.refiner
    if refiner is None or learner._warming:
        return False
    refiner.add(record)
    o = learner.options
    if o.refine == "auto":
        track = learner.t <= learner.tf + 1e-12
        e = learner.yd[:, 0, :] - np.asarray(record.q) @ learner.C.T
        if float(np.sqrt(np.mean(e[track] ** 2))) <= o.refine_rms:
            return False
    if not refiner.refit(learner.iteration + 1):
        return False
    last = refiner.estimates[-1]
    # a model that explains the trials much better than the one the feedforward was planned on:
    # plan again on it (the warm start's model trials) before the next plant trial
    learner._rewarm_due = o.refine_warm and last["residual_rms"] < 0.5 * last["previous_rms"]
    use_model(learner, refiner.arm)
    return True


def use_model(learner, arm: ArmParams) -> None:
    """Make ``arm`` the norm-optimal learner's nominal and linearize its sampled loop with it.

    The feedback's Gamma keeps the controller's model, which the plant's feedback uses.
    """
    learner.nominal = arm
    old = learner._loop
    learner._loop = SampledLoop(arm, learner._gamma_model, learner.C, old.feedback, learner.dt, **_loop_extras(old))


def _loop_extras(loop) -> dict:
    """Keywords of the sampled loop beyond the models that a rebuilt loop keeps (a laboratory)."""
    lab = getattr(loop, "lab", None)
    return {} if lab is None else dict(lab=lab)


def replan(learner) -> None:
    """The warm start again on the learner's refined model, from its best feedforward.

    The plant's step control (history, best trial, trust radius) is kept; the next plant
    trial's feedforward is the model trials' best, and that trial is kept only if it lowers the
    plant objective (judged by the objective alone, as a converged step).
    """
    if learner._best is None or learner.options.warm_start == 0:
        return
    keep = ("history", "iteration", "_best", "_best_record", "radius", "warm_history", "warm_trials", "clipped")
    saved = {k: getattr(learner, k) for k in keep if hasattr(learner, k)}
    notes = list(learner.notes)
    learner.u_ff = learner._best.u_ff.copy()
    used = learner.warm_start()
    note = learner.notes[-1].removeprefix("Norm-optimal warm start: ") if len(learner.notes) > len(notes) else ""
    u_new = learner.u_ff.copy()
    for k, v in saved.items():
        setattr(learner, k, v)
    learner.notes = notes
    if note:
        learner.notes.append(
            f"After the refit of trial {learner.iteration}, planned again on the refined model: {note}"
        )
    learner.rewarm_trials += used
    learner.u_ff = u_new
    learner._pending = dict(pred=0.0, step=0.0)
    learner._stalled = False
    if learner.refiner is not None and learner.refiner.estimates:
        learner.refiner.estimates[-1]["replanned"] = used
