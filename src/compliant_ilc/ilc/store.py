"""The output directory of a learning run: one run at a time, atomic records, a checkpoint to resume from.

A :class:`RunDirectory` holds the lock of its directory for as long as it is open (a second
run there is refused with the holder's pid and command), and writes

- ``config.json``: the run's configuration;
- ``summary.json``: :meth:`LearningResult.to_dict` plus ``run_id``;
- ``data.npz``: the sample times, the reference, the per-iteration RMS, the output matrix and
  the arrays of the kept trials (``trial_iterations`` says which), plus ``run_id``;
- ``checkpoint.pkl`` and ``trials/``: the :class:`~compliant_ilc.ilc.run.LearningRun` after the
  last finished trial, its kept trials one file each (Python pickles: load only runs you wrote);
- the figures (``rms.png``, ``tracking.png``, ``joints.png``, ``input.png``).

Every file goes to a temporary name in the directory and is renamed over the old one, so
each is always complete. During a run the checkpoint and ``summary.json`` are rewritten after
every trial; ``data.npz``, which grows with the kept trials, after a trial when the time since
its last writing is at least ten times what that writing took (so it costs at most about a
tenth of the run), and always at the end and on an interrupt. Both carry the run's ``run_id``
and iteration count (``iterations``), so a reader can tell which run and trial they are of.
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import pickle
import shutil
import tempfile
import time
import uuid

import numpy as np

from .. import plots as _plots
from .._files import (
    DirectoryLock,
    atomic_json,
    atomic_savez,
    atomic_write,
    check_directory,
    deferred_interrupt,
    json_text,
)
from .._version import __version__
from .result import LearningResult
from .run import LearningRun

__all__ = ["CHECKPOINT", "RunDirectory"]

#: File name of the checkpoint in a run directory, and the folder of its trials.
CHECKPOINT = "checkpoint.pkl"
TRIALS = "trials"
_FORMAT = 1
#: ``data.npz`` is rewritten after a trial once this many times its last writing time has passed.
_DATA_SPACING = 10.0
_RECORD_FILES = ("config.json", "summary.json", "data.npz", CHECKPOINT)


class RunDirectory:
    """A run's output directory, locked while open.

    Parameters
    ----------
    path : str or path-like
        The directory (created; must be writable).
    resume : bool
        Open the directory of an earlier run to continue it (:meth:`load`); otherwise the
        record files of an earlier run there are removed once the lock is held.
    name : str
        How the directory is named in messages (the command-line option, e.g. ``"--out"``).

    Raises
    ------
    ValueError
        When the path is not a writable directory; :class:`~compliant_ilc._files.LockedError`
        (a ValueError) when another process holds it.
    """

    def __init__(self, path: str | os.PathLike, *, resume: bool = False, name: str = "out"):
        self.path = check_directory(path, name)
        self.name = name
        self.resume = bool(resume)
        self._lock = DirectoryLock(self.path).acquire()
        self.run_id = uuid.uuid4().hex
        self._trial_files: set[str] = set()
        self._data_at = -1e9
        self._data_cost = 0.0
        self._config_text: str | None = None  # config.json as last written (a resumed run may extend it)
        if not self.resume:
            self._clear()

    # ------------------------------------------------------------------ files
    def file(self, name: str) -> str:
        """Path of ``name`` in the directory."""
        return os.path.join(self.path, name)

    def _clear(self) -> None:
        for f in _RECORD_FILES + tuple(f"{k}.png" for k in _plots.SAVED_KINDS):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.file(f))
        shutil.rmtree(self.file(TRIALS), ignore_errors=True)

    def close(self) -> None:
        """Release the lock."""
        self._lock.release()

    def __enter__(self) -> RunDirectory:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ records
    def checkpoint(self, run: LearningRun) -> None:
        """Write the checkpoint of ``run`` and its record so far (the ``on_trial`` of a run).

        Each kept trial is written once (``trials/trial-NNNNN.pkl``); the checkpoint holds the
        rest of the run's state and the names of its trial files.

        Raises
        ------
        TypeError
            When the run cannot be pickled (a plant or learner of the user's that holds, e.g.,
            an open connection).
        """
        with deferred_interrupt():
            tdir = self.file(TRIALS)
            os.makedirs(tdir, exist_ok=True)
            names = []
            for j, tr in zip(run.trial_iterations, run.trials, strict=True):
                name = f"trial-{j:05d}.pkl"
                if name not in self._trial_files:
                    atomic_write(os.path.join(tdir, name), _dumps(tr))
                    self._trial_files.add(name)
                names.append(name)
            state = copy.copy(run)
            state.trials = []
            blob = _dumps(
                dict(
                    format=_FORMAT,
                    version=__version__,
                    run_id=self.run_id,
                    config=run.config,
                    run=state,
                    trial_files=names,
                )
            )
            atomic_write(self.file(CHECKPOINT), blob)
            for name in self._trial_files - set(names):  # trials no longer kept ("ends")
                with contextlib.suppress(OSError):
                    os.unlink(os.path.join(tdir, name))
            self._trial_files &= set(names)
            due = time.perf_counter() - self._data_at >= _DATA_SPACING * self._data_cost
            self._write(run.result(), plots=False, data=due or run.finished)

    def write(self, res: LearningResult, *, plots: bool = True) -> list[str]:
        """Write the record of ``res`` (and its figures); returns the names of the files written."""
        with deferred_interrupt():
            return self._write(res, plots=plots)

    def _write(self, res: LearningResult, *, plots: bool, data: bool = True) -> list[str]:
        written = []
        text = json_text(res.config)
        if text != self._config_text or not os.path.exists(self.file("config.json")):
            atomic_write(self.file("config.json"), text)
            self._config_text = text
        written.append("config.json")
        if data:
            t0 = time.perf_counter()
            self._write_data(res)
            self._data_at = time.perf_counter()
            self._data_cost = self._data_at - t0
            written.append("data.npz")
        summary = res.to_dict()
        summary["run_id"] = self.run_id
        atomic_json(self.file("summary.json"), summary)
        written.append("summary.json")
        if plots and res.trials:
            written += self._figures(res)
        return written

    def _write_data(self, res: LearningResult) -> None:
        full = [(j, tr) for j, tr in zip(res.trial_iterations, res.trials, strict=True) if tr.t.size == res.t.size]
        data = dict(
            t=res.t,
            yd=res.yd,
            rms=res.rms,
            rms_hold=res.rms_hold,
            C=res.C,
            run_id=np.array(self.run_id),
            iterations=np.array(res.iterations),
            trial_iterations=np.array([j for j, _ in full], dtype=int),
        )
        if full:
            trs = [tr for _, tr in full]
            data.update(
                q=np.stack([tr.q for tr in trs]),
                u=np.stack([tr.u for tr in trs]),
                u_fb=np.stack([tr.u_fb for tr in trs]),
            )
            if all(getattr(tr, "u_applied", None) is not None for tr in trs):
                data["u_applied"] = np.stack([np.asarray(tr.u_applied) for tr in trs])
            if all(getattr(tr, "qd", None) is not None for tr in trs):
                data["qd"] = np.stack([np.asarray(tr.qd) for tr in trs])
            if all(getattr(tr, "y", None) is not None for tr in trs):
                data["y"] = np.stack([np.asarray(tr.y)[:, 0, :] for tr in trs])
        if res.continuation is not None:
            data.update(continuation_t=res.continuation.t, continuation_q=res.continuation.q)
        atomic_savez(self.file("data.npz"), **data)

    def _figures(self, res: LearningResult) -> list[str]:
        tmp = tempfile.mkdtemp(dir=self.path, prefix=".figures.")
        try:
            paths = _plots.save_figures(res, tmp)
            names = []
            for p in paths:
                os.replace(p, self.file(os.path.basename(p)))
                names.append(os.path.basename(p))
            return names
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    # ------------------------------------------------------------------ resume
    def load(self) -> LearningRun:
        """The run checkpointed in this directory, to continue with :func:`~compliant_ilc.ilc.loop.resume_learning`.

        Raises
        ------
        ValueError
            When there is no checkpoint, it cannot be read, it was written by another version of
            the package, or the directory's ``config.json`` is not the checkpoint's configuration.
        """
        path = self.file(CHECKPOINT)
        where = f"{self.name} {self.path!r}"
        if not os.path.exists(path):
            raise ValueError(f"{where} has no checkpoint ({CHECKPOINT}): there is no run to resume there")
        try:
            with open(path, "rb") as f:
                state = pickle.load(f)
        except Exception as exc:  # a damaged pickle raises anything
            raise ValueError(f"the checkpoint {path!r} cannot be read ({type(exc).__name__}): it is damaged") from None
        if (
            not isinstance(state, dict)
            or state.get("format") != _FORMAT
            or not isinstance(state.get("run"), LearningRun)
        ):
            raise ValueError(f"{path!r} is not a checkpoint of this package")
        if state.get("version") != __version__:
            raise ValueError(
                f"the checkpoint {path!r} was written by compliant-ilc {state.get('version')}, this is "
                f"{__version__}: it cannot be resumed"
            )
        try:
            with open(self.file("config.json")) as f:
                config = json.load(f)
        except (OSError, ValueError):
            raise ValueError(
                f"{where} has no readable config.json: the checkpoint cannot be checked against it"
            ) from None
        if _jsonable(state["config"]) != config:
            raise ValueError(
                f"the configuration in {self.file('config.json')!r} does not match its checkpoint "
                "(edited, or written by another run): refusing to resume"
            )
        run = state["run"]
        trials = []
        for name in state.get("trial_files", []):
            try:
                with open(os.path.join(self.file(TRIALS), name), "rb") as f:
                    trials.append(pickle.load(f))
            except Exception as exc:  # a missing or damaged trial file
                raise ValueError(
                    f"the checkpoint in {where} is incomplete: its trial file {name} cannot be read "
                    f"({type(exc).__name__})"
                ) from None
        run.trials = trials
        self._trial_files = set(state.get("trial_files", []))
        self.run_id = state.get("run_id") or self.run_id
        return run


def _dumps(obj) -> bytes:
    try:
        return pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, AttributeError, TypeError) as exc:
        raise TypeError(f"the run cannot be checkpointed ({exc}): its plant and learner must be picklable") from None


def _jsonable(obj):
    """``obj`` as it reads back from its JSON file (tuples become lists, NaN null)."""
    return json.loads(json_text(obj))
