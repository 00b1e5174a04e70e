"""Lab sessions on files: a swing-up learned trial by trial on a robot whose controller is another program.

A session is one run of :func:`~compliant_ilc.swing_up` with the trials taken out of the
process: the robot's real-time controller plays the feedforward of ``next.csv``, logs the trial,
and :meth:`LabSession.add_trial` learns from the log and writes the next feedforward. The
session directory holds:

- ``config.json``: the run's :class:`~compliant_ilc.SwingUpSpec` (its laboratory describes the
  robot's input range and rate, which every input written is checked against);
- ``session.json``: the per-trial table (log name, RMS, status), rewritten atomically;
- ``trials/trial_NNNN.npz``: each trial's measurements on the session's time grid (``t``, ``q``,
  ``u``, ``u_fb``; arrays only, read with ``allow_pickle=False``);
- ``next.csv``: the next trial's feedforward, columns ``t,u1..um``, floats at full precision.

The learner is rebuilt from the spec and replays the stored trials in order, so a session holds
no state but its data and resumes after anything; the directory is locked while a command works
in it, and a log that is refused (a duration, joint count or gap that does not fit) leaves it as
it was. :meth:`LabSession.rehearse` plays ``next.csv`` on the simulated arm and writes the log a
robot would: ten rehearsed trials learn the inputs of ``swing_up`` with ``iterations=10`` and the
same spec, bit for bit.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._files import DirectoryLock, atomic_json, atomic_write, check_directory
from ..analysis.identification import BAG_SUFFIX, LogArrays, read_log_arrays, write_log
from ..ilc import SwingUpSpec, build_controller, build_plant, design_run
from ..ilc.phases import Controller, Design
from ..simulate.record import Record, as_record

__all__ = ["LOG_FORMATS", "LabSession", "SessionTrial"]

#: The log formats :meth:`LabSession.rehearse` writes and :meth:`LabSession.add_trial` reads: CSV,
#: npz, and ROS 2 bag directories (:func:`~compliant_ilc.analysis.identification.write_log`).
LOG_FORMATS = (".csv", ".npz", BAG_SUFFIX)
#: A gap in a log's sample times longer than this many samples of the session's grid is refused.
MAX_GAP_SAMPLES = 2.0
_VERSION = 1


@dataclass(frozen=True)
class SessionTrial:
    """One trial of a session: its number, its log, the RMS of its measured output error, its status.

    Attributes
    ----------
    trial : int
        1-based.
    log : str
        The log's file name.
    rms : float
        RMS of y_d - C q over [0, t_f] with the measured joint angles [rad].
    status : {"ok", "diverged"}
        ``"diverged"`` when the RMS grew past the run's divergence factor times the first trial's
        (and 0.05 rad): the session then stops learning.
    """

    trial: int
    log: str
    rms: float
    status: str


class LabSession:
    """A session directory (see the module's description); :meth:`LabSession.create` starts one.

    Parameters
    ----------
    directory : str or path-like
        A directory that :meth:`create` made.
    """

    def __init__(self, directory: str | os.PathLike):
        self.directory = os.fspath(directory)
        try:
            with open(self._file("config.json"), encoding="utf-8") as fh:
                config = json.load(fh)
            with open(self._file("session.json"), encoding="utf-8") as fh:
                state = json.load(fh)
        except (OSError, ValueError) as exc:
            raise ValueError(
                f"{self.directory!r} is not a lab session (no readable config.json and session.json: {exc})"
            ) from None
        if not isinstance(state, dict) or state.get("version") != _VERSION or not isinstance(state.get("trials"), list):
            raise ValueError(f"{self._file('session.json')!r} is not a session's table of this version")
        self.spec = SwingUpSpec.from_dict(config, self._file("config.json"))
        self.trials = [SessionTrial(**t) for t in state["trials"]]
        self._rehearsal = state.get("rehearsal")
        self._built: tuple[Design, Controller] | None = None
        self._learner: Any = None  # a learner built from the spec, and how many stored trials it learned from
        self._learned = 0

    # ------------------------------------------------------------------ files
    def _file(self, *parts: str) -> str:
        return os.path.join(self.directory, *parts)

    def _trial_file(self, j: int) -> str:
        return self._file("trials", f"trial_{j:04d}.npz")

    def _save_state(self) -> None:
        atomic_json(
            self._file("session.json"),
            dict(version=_VERSION, trials=[vars(t) for t in self.trials], rehearsal=self._rehearsal),
        )

    @classmethod
    def create(cls, directory: str | os.PathLike, spec: SwingUpSpec) -> LabSession:
        """Start a session in ``directory`` (created; refused when it already holds one): writes the
        spec, an empty table and the first feedforward (the initial guess) to ``next.csv``."""
        if not isinstance(spec, SwingUpSpec):
            raise ValueError(f"spec must be a SwingUpSpec, got {type(spec).__name__}")
        if spec.identify == "auto":  # the robot's own recordings identify it: compliant-ilc identify
            spec = spec.replace(identify="off")
        if spec.identify != "off":
            raise ValueError(
                f"identify = {spec.identify!r}: a lab session does not record excitation trials itself; fit "
                "the model to the robot's logs (compliant-ilc identify) and give it as the nominal model"
            )
        if spec.learning.method == "auto" and isinstance(spec.output, str) and spec.output == "auto":
            # the paper's law learns from the logged angles alone (see below)
            spec = dataclasses.replace(spec, learning=dataclasses.replace(spec.learning, method="paper"))
        spec = spec.resolved()
        if spec.law.linearizes_trial and spec.feedback.mode == "measured":
            raise ValueError(
                f"method {spec.law.name!r} with measured-mode feedback linearizes the loop along the controller's "
                "filtered output estimates, which a session's logs do not carry: use method paper, or mode model"
            )
        directory = check_directory(directory, "session directory")
        if os.path.exists(os.path.join(directory, "session.json")):
            raise ValueError(f"{directory!r} already holds a lab session: continue it, or start one elsewhere")
        with DirectoryLock(directory):
            os.makedirs(os.path.join(directory, "trials"), exist_ok=True)
            atomic_json(os.path.join(directory, "config.json"), spec.to_dict())
            atomic_json(os.path.join(directory, "session.json"), dict(version=_VERSION, trials=[], rehearsal=None))
            session = cls(directory)
            session._write_next(session._learner_input())
        return session

    # ------------------------------------------------------------------ learning
    def _build(self) -> tuple[Design, Controller]:
        if self._built is None:
            design = design_run(self.spec)
            self._built = (design, build_controller(self.spec, design))
        return self._built

    @property
    def design(self) -> Design:
        """The run's design (:func:`~compliant_ilc.ilc.phases.design_run`): the output, reference, u_0."""
        return self._build()[0]

    @property
    def grid(self) -> np.ndarray:
        """The session's sample times [s], shape (K,)."""
        task = self.spec.task
        return np.arange(task.samples) * task.dt

    def record(self, j: int) -> Record:
        """The stored measurements of trial ``j`` (1-based)."""
        with np.load(self._trial_file(j), allow_pickle=False) as z:
            return Record.from_arrays(z["t"], z["q"], z["u"], u_fb=z["u_fb"], name=f"trial {j}")

    def _learner_input(self, extra: Record | None = None) -> np.ndarray:
        """The next feedforward: the spec's learner, updated with every stored trial in order (and ``extra``,
        the trial about to be stored). A failed update leaves no learner behind (the next call rebuilds it)."""
        if self._learner is None:
            design = self.design
            self._learner, self._learned = build_controller(self.spec, design).setup.learner, 0
        learner = self._learner
        try:
            while self._learned < len(self.trials):
                self._learned += 1
                learner.update(self.record(self._learned))
            if extra is not None:
                self._learned += 1
                learner.update(extra)
        except ValueError as exc:
            self._learner = None
            raise ValueError(f"the update after trial {self._learned} failed: {exc}") from None
        return np.asarray(learner.feedforward(), dtype=float)

    def next_input(self) -> np.ndarray:
        """The feedforward of the next trial as written in ``next.csv``, shape (K, m)."""
        rows = np.loadtxt(self._file("next.csv"), delimiter=",", skiprows=1, ndmin=2)
        return rows[:, 1:]

    def _check_input(self, u: np.ndarray) -> None:
        """Refuse an input outside the laboratory's range or rate (ValueError, before it is written)."""
        lab, arm = self.spec.lab, self.spec.arm
        if not np.all(np.isfinite(u)):
            raise ValueError("the next input is not finite: the learning diverged")
        if lab is None:
            return
        lo, hi = lab.input_range(arm.input)
        tol = 1e-9 * max(1.0, float(np.max(np.abs(u))))
        if np.any(u < lo - tol) or np.any(u > hi + tol):
            raise ValueError(
                f"the next input leaves the input range ({lo:.4g}, {hi:.4g}) of the laboratory "
                f"(from {u.min():.4g} to {u.max():.4g}); not written"
            )
        rate = float(np.max(np.abs(np.diff(u, axis=0)))) / self.spec.task.dt if u.shape[0] > 1 else 0.0
        if math.isfinite(lab.servo_rate) and rate > lab.servo_rate * (1 + 1e-6) + tol:
            raise ValueError(
                f"the next input changes at up to {rate:.4g} per second, faster than the laboratory's servo_rate "
                f"{lab.servo_rate:.4g}; not written"
            )

    def _write_next(self, u: np.ndarray) -> None:
        self._check_input(u)
        t = self.grid
        m = u.shape[1]
        lines = ["t," + ",".join(f"u{i + 1}" for i in range(m))]
        lines += [",".join(repr(float(x)) for x in (t[k], *u[k])) for k in range(t.size)]
        atomic_write(self._file("next.csv"), "\n".join(lines) + "\n")

    # ------------------------------------------------------------------ one trial
    def resample(self, log: LogArrays) -> Record:
        """A log's measurements on the session's grid (jittered times interpolated linearly).

        ValueError naming the log and the field for a joint or input count, a duration, or a gap
        of more than two samples that does not fit the session.
        """
        arm, task = self.spec.arm, self.spec.task
        name = log.name
        t = np.asarray(log.t, dtype=float).ravel()
        q = np.asarray(log.q, dtype=float).reshape(t.size, -1) if t.size else np.zeros((0, arm.n))
        u = np.asarray(log.u, dtype=float).reshape(t.size, -1) if t.size else np.zeros((0, arm.m))
        u_fb = None if log.u_fb is None else np.asarray(log.u_fb, dtype=float).reshape(t.size, -1)
        if q.shape[1] != arm.n:
            raise ValueError(f"{name}: q has {q.shape[1]} joints, the session's arm {arm.n}")
        if u.shape[1] != arm.m or (u_fb is not None and u_fb.shape[1] != arm.m):
            raise ValueError(f"{name}: u has {u.shape[1]} inputs, the session's arm {arm.m}")
        arrays = [("t", t[:, None]), ("q", q), ("u", u)] + ([("u_fb", u_fb)] if u_fb is not None else [])
        for field, a in arrays:
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name}: {field} is not finite")
        if t.size < 2 or not np.all(np.diff(t) > 0):
            raise ValueError(f"{name}: t must have at least 2 increasing sample times")
        t = t - t[0]
        grid = self.grid
        duration = grid[-1]
        if abs(t[-1] - duration) > task.dt:
            raise ValueError(
                f"{name}: t lasts {t[-1]:.6g} s, the session's trial {duration:.6g} s (tf + hold at dt = {task.dt:g} s)"
            )
        gap = float(np.max(np.diff(t)))
        if gap > MAX_GAP_SAMPLES * task.dt * (1 + 1e-9):
            k = int(np.argmax(np.diff(t)))
            raise ValueError(f"{name}: t has a gap of {gap:.6g} s after {t[k]:.6g} s (more than two samples)")
        if t.size == grid.size and np.allclose(t, grid, rtol=0, atol=1e-9 * max(1.0, duration)):
            qs, us, fs = q, u, u_fb
        else:

            def on_grid(a):
                return np.stack([np.interp(grid, t, a[:, i]) for i in range(a.shape[1])], axis=1)

            qs, us, fs = on_grid(q), on_grid(u), None if u_fb is None else on_grid(u_fb)
        return Record.from_arrays(grid, qs, us, u_fb=fs, name=name)

    def _rms(self, rec: Record) -> float:
        design = self.design
        err = design.yd[:, 0, :] - rec.output(design.C)
        track = self.grid <= self.spec.task.tf + 1e-12
        return float(np.sqrt(np.mean(err[track] ** 2)))

    def add_trial(self, log: str | os.PathLike | LogArrays, *, topics: dict | None = None) -> SessionTrial:
        """Learn from one trial's log (a file of :data:`LOG_FORMATS`, any ROS 2 bag, or :class:`LogArrays`)
        and write the next feedforward; the trial's row of the table. ``topics`` renames a bag's topics
        (:data:`~compliant_ilc.analysis.identification.TOPICS`).

        The directory is locked meanwhile; when the log is refused (ValueError naming it and the
        field) or the learning fails, the session is left as it was. A trial that diverges (see
        :class:`SessionTrial`) is recorded and no further input is written.
        """
        if isinstance(log, LogArrays):
            arrays = log
        else:
            arrays = read_log_arrays(log, input_kind=self.spec.arm.input, topics=topics)
        with DirectoryLock(self.directory):
            if self.trials and self.trials[-1].status != "ok":
                raise ValueError(f"the session stopped after trial {self.trials[-1].trial}: its learning diverged")
            if len(self.trials) >= self.spec.run.iterations:
                raise ValueError(
                    f"the session has run its {self.spec.run.iterations} trials (run.iterations of its spec)"
                )
            rec = self.resample(arrays)
            j = len(self.trials) + 1
            rms = self._rms(rec)
            first = self.trials[0].rms if self.trials else rms
            factor = self.spec.run.divergence_factor
            diverged = not math.isfinite(rms) or (j > 1 and rms > factor * first and rms > 0.05)
            try:
                u_next = None if diverged or j == self.spec.run.iterations else self._learner_input(rec)
                if u_next is not None:
                    self._check_input(u_next)
            except ValueError:
                self._learner = None  # it learned from a trial that is not stored
                raise
            row = SessionTrial(trial=j, log=arrays.name, rms=rms, status="diverged" if diverged else "ok")
            np.savez(self._trial_file(j), t=rec.t, q=rec.q, u=rec.u, u_fb=rec.u_fb)
            if u_next is not None:
                self._write_next(u_next)
            self.trials.append(row)
            self._save_state()
        return row

    # ------------------------------------------------------------------ rehearsal
    def rehearse(self, out: str | os.PathLike, *, storage: str = "mcap", topics: dict | None = None) -> str:
        """Play ``next.csv`` on the simulated arm (the spec's arm, laboratory and noise) and write its log to ``out``
        (its suffix one of :data:`LOG_FORMATS`; a bag in ``storage`` "mcap" or "sqlite3").

        The noise of successive rehearsals continues one generator, as the trials of a run do.
        Returns the path written.
        """
        out = os.fspath(out)
        if not out.endswith(LOG_FORMATS):
            raise ValueError(f"{os.path.basename(out)}: a log is one of {', '.join(LOG_FORMATS)}")
        if out.endswith(BAG_SUFFIX) and os.path.exists(out):
            raise ValueError(f"{os.path.basename(out)}: exists already (a bag is written once)")
        design, controller = self._build()
        rng = np.random.default_rng(design.noise_seed)
        if self._rehearsal is not None:
            rng.bit_generator.state = self._rehearsal
        plant = build_plant(self.spec, design, controller, rng=rng)
        rec = as_record(plant.run(self.next_input()), "the rehearsed trial")
        with DirectoryLock(self.directory):
            write_log(out, rec, storage=storage, topics=topics)
            self._rehearsal = rng.bit_generator.state
            self._save_state()
        return out

    # ------------------------------------------------------------------ the table
    def to_dict(self) -> dict:
        """The session as JSON-ready data: its directory, spec and trials."""
        return dict(
            directory=self.directory,
            config=self.spec.to_dict(),
            trials=[vars(t) for t in self.trials],
            iterations=self.spec.run.iterations,
        )

    def summary(self) -> str:
        """The per-trial table."""
        lines = [f"lab session {self.directory}: {len(self.trials)} of {self.spec.run.iterations} trials"]
        lines.append("trial  RMS [0,tf] rad  status    log")
        for t in self.trials:
            lines.append(f"{t.trial:5d}  {t.rms:14.3e}  {t.status:8s}  {t.log}")
        return "\n".join(lines)
