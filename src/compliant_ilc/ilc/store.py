"""The output directory of a learning run: one run at a time, atomic records, a checkpoint to resume from.

A :class:`RunDirectory` holds the lock of its directory for as long as it is open (a second
run there is refused with the holder's pid and command), and writes

- ``config.json``: the run's configuration;
- ``summary.json``: :meth:`LearningResult.to_dict` plus ``run_id``;
- ``data.npz``: the sample times, the reference, the per-iteration RMS, the output matrix and
  the arrays of the kept trials (``trial_iterations`` says which), plus ``run_id``;
- ``checkpoint.npz`` and ``trials/``: the state of the :class:`~compliant_ilc.ilc.run.LearningRun`
  after the last finished trial (its progress, the learner's and the plant's state), its kept
  trials one file each. Arrays and JSON only, no pickles: :meth:`RunDirectory.load` rebuilds the
  run from its spec and sets that state back, and runs no code from the files, whoever wrote them;
- ``trials.jsonl``: the run's trials, appended one line each as it finishes (flushed and synced
  to disk): its ``iteration``, ``rms``, ``rms_hold``, ``max_u``, ``fb_share``, ``saturation``,
  the ``run_id`` and a CRC-32 of the line (``crc``); :func:`read_trial_log` reads it;
- the figures (``rms.png``, ``tracking.png``, ``joints.png``, ``input.png``).

Every other file goes to a temporary name in the directory and is renamed over the old one, so
each is always complete. During a run the checkpoint is rewritten after every trial;
``summary.json`` and ``data.npz``, which grow with the iterations and the kept trials, after a
trial when the time since their last writing is at least ten times what that writing took (so
each costs at most about a tenth of the run; with fast trials that is every trial for the first
few hundred), and always at the end and on an interrupt. Both carry the run's ``run_id`` and
iteration count (``iterations``), so a reader can tell which run and trial they are of; the log
has every finished trial at once. A line that a crash cut off (the log's last, without its end
of line, or not matching its CRC) is not read; a damaged line before the last is refused.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import tempfile
import time
import uuid
import warnings
import zlib
from collections.abc import Callable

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
from . import _state
from .base import Resumable
from .result import LearningResult
from .run import LearningRun

__all__ = ["CHECKPOINT", "TRIAL_LOG", "RunDirectory", "read_trial_log"]

#: File name of the checkpoint in a run directory, and the folder of its trials.
CHECKPOINT = "checkpoint.npz"
TRIALS = "trials"
#: The checkpoint of earlier versions (a pickle): never loaded; a new run removes it.
_PICKLED = "checkpoint.pkl"
_FORMAT = 2
#: ``data.npz`` is rewritten after a trial once this many times its last writing time has passed.
_DATA_SPACING = 10.0
#: The append-only log of a run's trials, one JSON line per finished trial.
TRIAL_LOG = "trials.jsonl"
_RECORD_FILES = ("config.json", "summary.json", "data.npz", TRIAL_LOG, CHECKPOINT, _PICKLED)


class RunDirectory:
    """A run's output directory, locked while open.

    Parameters
    ----------
    path : str or path-like
        The directory (created; must be writable).
    resume : bool
        Open the directory of an earlier run to continue it (:meth:`load`). Otherwise the
        directory is for a new run: the record files of an earlier run there are removed when
        this run writes its first record (:meth:`checkpoint` or :meth:`write`), and not before,
        so that a run refused or interrupted before its first trial leaves them as they were.
    name : str
        How the directory is named in messages (the command-line option, e.g. ``"--out"``).

    Raises
    ------
    ValueError
        When the path is not a writable directory; ``LockedError``
        (a ValueError) when another process holds it.
    """

    def __init__(self, path: str | os.PathLike, *, resume: bool = False, name: str = "out"):
        if resume and not os.path.isdir(path):
            raise ValueError(f"{name} {os.fspath(path)!r}: no such directory, so there is no run to resume there")
        self.path = check_directory(path, name)
        self.name = name
        self.resume = bool(resume)
        self._lock = DirectoryLock(self.path).acquire()
        self.run_id = uuid.uuid4().hex
        self._trial_files: set[str] = set()
        self._data_at = -1e9
        self._data_cost = 0.0
        self._summary_at = -1e9
        self._summary_cost = 0.0
        self._logged = 0  # trials in the log
        self._config_text: str | None = None  # config.json as last written (a resumed run may extend it)
        self._pending_clear = not self.resume  # an earlier run's record, removed at the first write

    # ------------------------------------------------------------------ files
    def file(self, name: str) -> str:
        """Path of ``name`` in the directory."""
        return os.path.join(self.path, name)

    @property
    def recorded(self) -> bool:
        """True when the directory holds a checkpoint of this run (a resumed run's included)."""
        return not self._pending_clear and os.path.exists(self.file(CHECKPOINT))

    def _begin(self) -> None:
        """Before this run's first record: remove an earlier run's record (a new run only)."""
        if self._pending_clear:
            self._clear()
            self._pending_clear = False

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

        Each kept trial is written once (``trials/trial-NNNNN.npz``); ``checkpoint.npz`` holds the
        rest of the run's state (its progress, the learner's and the plant's state) and the names
        of its trial files. Nothing is pickled.

        Raises
        ------
        TypeError
            When the run is built from a spec but its learner or plant cannot give its state
            (``Resumable``: a law or plant of the user's without
            ``state()`` and ``restore()``), or its trials are neither Trials nor Records.
        """
        with deferred_interrupt():
            doc, arrays = _run_state(run, self.run_id)
            self._begin()
            tdir = self.file(TRIALS)
            os.makedirs(tdir, exist_ok=True)
            names = []
            for j, tr in zip(run.trial_iterations, run.trials, strict=True):
                name = f"trial-{j:05d}.npz"
                if name not in self._trial_files:
                    scalars, rec = _state.record_state(tr)
                    _savez(os.path.join(tdir, name), scalars, rec)
                    self._trial_files.add(name)
                names.append(name)
            doc["trial_files"] = names
            _savez(self.file(CHECKPOINT), doc, arrays)
            for name in self._trial_files - set(names):  # trials no longer kept ("ends")
                with contextlib.suppress(OSError):
                    os.unlink(os.path.join(tdir, name))
            self._trial_files &= set(names)
            self._append_log(run)
            now = time.perf_counter()
            data = run.finished or now - self._data_at >= _DATA_SPACING * self._data_cost
            summary = run.finished or now - self._summary_at >= _DATA_SPACING * self._summary_cost
            if data or summary:
                self._write(run.result(), plots=False, data=data, summary=summary)

    def _append_log(self, run: LearningRun) -> None:
        """Append the trials finished since the last call to ``trials.jsonl``, synced to disk."""
        n = len(run.rms)
        if n < self._logged:  # a run that started again: the log restarts with it
            self._logged = 0
        if n == self._logged:
            return
        mode = "a" if self._logged else "w"
        with open(self.file(TRIAL_LOG), mode, encoding="utf-8") as f:
            for i in range(self._logged, n):
                f.write(_log_line(run, i, self.run_id))
            f.flush()
            os.fsync(f.fileno())
        self._logged = n

    def _rewrite_log(self, run: LearningRun) -> None:
        """``trials.jsonl`` of ``run`` as a whole, written atomically (a resumed run's log)."""
        atomic_write(self.file(TRIAL_LOG), "".join(_log_line(run, i, self.run_id) for i in range(len(run.rms))))
        self._logged = len(run.rms)

    def write(self, res: LearningResult, *, plots: bool = True) -> list[str]:
        """Write the record of ``res`` (and its figures); returns the names of the files written."""
        with deferred_interrupt():
            return self._write(res, plots=plots)

    def _write(self, res: LearningResult, *, plots: bool, data: bool = True, summary: bool = True) -> list[str]:
        self._begin()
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
        if summary:
            t0 = time.perf_counter()
            doc = res.to_dict()
            doc["run_id"] = self.run_id
            atomic_json(self.file("summary.json"), doc)
            self._summary_at = time.perf_counter()
            self._summary_cost = self._summary_at - t0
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
    def load(self, *, on_phase: Callable[[str], None] | None = None) -> LearningRun:
        """The run checkpointed in this directory, to continue with :func:`~compliant_ilc.ilc.loop.resume_learning`.

        The run is built again from its spec (``config.json``, at the length it was started
        with) through the phases of :func:`~compliant_ilc.ilc.phases.swing_up`, which are
        deterministic: the design, the learner's set-up (a warm start runs again) and the plant.
        Then the checkpoint's state replaces what they built: the run's progress, the learner's
        and the plant's state (``Resumable``) and the kept trials.
        The files are read as arrays (``allow_pickle=False``) and JSON only: loading a run
        directory, whoever wrote it, runs no code from it.

        Parameters
        ----------
        on_phase : callable, optional
            ``on_phase(text)`` as each phase of the rebuilding starts.

        Raises
        ------
        ValueError
            When the directory was opened for a new run (not ``resume=True``) that has not
            recorded yet (what is there is an earlier run's), there is no checkpoint, it
            cannot be read or holds anything but a checkpoint's state (a damaged or foreign file,
            pickled data, objects), it was written by another version of the package, the
            directory's ``config.json`` is not the checkpoint's configuration, or the run was built
            by hand (:func:`~compliant_ilc.ilc.loop.run_learning`) and cannot be rebuilt.
        """
        where = f"{self.name} {self.path!r}"
        if self._pending_clear:
            raise ValueError(
                f"{where} is open for a new run, which would replace the record there: open it with "
                "RunDirectory(path, resume=True) to load the run it holds"
            )
        doc, arrays, config = self._read_checkpoint(where)
        run = _rebuild(doc, config, f"the checkpoint in {where}", on_phase)
        trials = [self._read_trial(name, run, where) for name in doc["trial_files"]]
        cont = None
        if doc["continuation"] is not None:
            cont = _state.record_from_state(
                "the checkpoint's continuation",
                doc["continuation"],
                _state.sub(arrays, "continuation"),
                n=run.arm.n,
                m=run.arm.m,
            )
        run.restore(doc["run"], _state.sub(arrays, "run"), trials=trials, continuation=cont)  # type: ignore[arg-type]
        for what, obj in (("learner", run.learner), ("plant", run.plant)):
            if not isinstance(obj, Resumable):
                raise ValueError(f"the {what} of the run in {where} ({type(obj).__name__}) cannot restore its state")
            obj.restore(doc[what], _state.sub(arrays, what))
        if isinstance(run.config.get("run"), dict):
            run.config["run"] = dict(run.config["run"], iterations=run.iterations)
        if _jsonable(run.config) != config:
            raise ValueError(
                f"the configuration in {self.file('config.json')!r} is not that of the run its checkpoint "
                "rebuilds: refusing to resume"
            )
        self._trial_files = set(doc["trial_files"])
        self.run_id = doc["run_id"]
        self._rewrite_log(run)  # the checkpoint's trials: a line cut off by a crash, or after it, goes
        return run

    def _read_checkpoint(self, where: str) -> tuple[dict, dict, dict]:
        """The checkpoint's document and arrays and ``config.json``, checked against each other."""
        path = self.file(CHECKPOINT)
        if not os.path.exists(path):
            if os.path.exists(self.file(_PICKLED)):
                raise ValueError(
                    f"{where} holds a checkpoint of an earlier version ({_PICKLED}, a Python pickle): it is "
                    "not loaded, since loading a pickle can run code; run it again"
                )
            raise ValueError(f"{where} has no checkpoint ({CHECKPOINT}): there is no run to resume there")
        doc, arrays = _loadz(path, "the checkpoint")
        if doc.get("format") != _FORMAT or set(doc) != set(_DOC_KEYS):
            raise ValueError(f"{path!r} is not a checkpoint of this package")
        if doc["version"] != __version__:
            raise ValueError(
                f"the checkpoint {path!r} was written by compliant-ilc {doc['version']}, this is "
                f"{__version__}: it cannot be resumed"
            )
        names = doc["trial_files"]
        if not isinstance(doc["run_id"], str) or not (
            isinstance(names, list) and all(isinstance(n, str) and _TRIAL_NAME.fullmatch(n) for n in names)
        ):
            raise ValueError(f"{path!r} is not a checkpoint of this package (its run id or trial files)")
        try:
            with open(self.file("config.json")) as f:
                config = json.load(f)
        except (OSError, ValueError):
            raise ValueError(
                f"{where} has no readable config.json: the checkpoint cannot be checked against it"
            ) from None
        if _jsonable(doc["config"]) != config:
            raise ValueError(
                f"the configuration in {self.file('config.json')!r} does not match its checkpoint "
                "(edited, or written by another run): refusing to resume"
            )
        return doc, arrays, config

    def _read_trial(self, name: str, run: LearningRun, where: str):
        path = os.path.join(self.file(TRIALS), name)
        if not os.path.exists(path):
            raise ValueError(f"the checkpoint in {where} is incomplete: its trial file {name} is missing")
        scalars, arrays = _loadz(path, f"the trial file {name}")
        return _state.record_from_state(f"the trial file {name}", scalars, arrays, n=run.arm.n, m=run.arm.m)


#: The entries of a checkpoint's document (the JSON in ``checkpoint.npz``).
_DOC_KEYS = (
    "format",
    "version",
    "run_id",
    "config",
    "origin",
    "run",
    "learner",
    "plant",
    "continuation",
    "trial_files",
)
_TRIAL_NAME = re.compile(r"trial-\d{5,}\.npz")


def _crc(fields: dict) -> str:
    return f"{zlib.crc32(json.dumps(fields, sort_keys=True, separators=(',', ':')).encode()):08x}"


def _log_line(run: LearningRun, i: int, run_id: str) -> str:
    """The log line of the run's trial ``i + 1`` (its per-iteration records), ending with its CRC-32."""

    def num(values, i):
        if i >= len(values):
            return None
        v = float(values[i])
        return v if math.isfinite(v) else None

    fields = dict(
        run_id=run_id,
        iteration=i + 1,
        rms=num(run.rms, i),
        rms_hold=num(run.rms_hold, i),
        max_u=num(run.max_u, i),
        fb_share=num(run.share, i),
        saturation=num(run.saturation, i),
    )
    return json.dumps(dict(fields, crc=_crc(fields)), separators=(",", ":")) + "\n"


def read_trial_log(path: str | os.PathLike) -> list[dict]:
    """The trials of a run directory's ``trials.jsonl``, one dict per finished trial, in order.

    A last line that a crash cut off (no end of line, not JSON, or its CRC-32 does not match) is
    left out; the ``crc`` field is removed from the lines returned.

    Parameters
    ----------
    path : str or path-like
        The log file, or the run directory that holds it.

    Returns
    -------
    list of dict
        ``run_id``, ``iteration``, ``rms``, ``rms_hold``, ``max_u``, ``fb_share`` and
        ``saturation`` of each trial (None where a value is not finite or not recorded).

    Raises
    ------
    ValueError
        When a line before the last is damaged (naming it), or the iterations are not 1, 2, ...
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, TRIAL_LOG)
    with open(path, "rb") as f:
        data = f.read()
    lines = data.split(b"\n")
    complete, rest = lines[:-1], lines[-1]  # rest: a last line without its end of line
    out: list[dict] = []
    for number, raw in enumerate(complete, start=1):
        entry = _log_entry(raw)
        if entry is None:
            if number == len(complete) and not rest:
                break  # the last line, torn by a crash
            raise ValueError(f"{path!r}: line {number} is damaged (not a trial record of this package)")
        if entry["iteration"] != len(out) + 1:
            raise ValueError(f"{path!r}: line {number} is of iteration {entry['iteration']}, expected {len(out) + 1}")
        out.append(entry)
    return out


def _log_entry(raw: bytes) -> dict | None:
    try:
        entry = json.loads(raw)
    except ValueError:
        return None
    if not isinstance(entry, dict) or not isinstance(entry.get("crc"), str):
        return None
    crc = entry.pop("crc")
    if crc != _crc(entry) or not isinstance(entry.get("iteration"), int):
        return None
    return entry


def _resumable(obj, what: str) -> tuple[dict, dict]:
    """``obj.state()`` checked to be JSON data and numeric arrays; TypeError when it has none."""
    if not (callable(getattr(obj, "state", None)) and callable(getattr(obj, "restore", None))):
        raise TypeError(
            f"the run cannot be checkpointed: its {what} ({type(obj).__name__}) has no state() and restore() "
            "(compliant_ilc.ilc.base.Resumable), so it could not be resumed"
        )
    scalars, arrays = obj.state()
    if not isinstance(scalars, dict) or not isinstance(arrays, dict):
        raise TypeError(f"the {what}'s state() must return (dict, dict), got {type(scalars).__name__}")
    return scalars, arrays


def _run_state(run: LearningRun, run_id: str) -> tuple[dict, dict]:
    """The checkpoint's document and arrays for ``run`` (without the trial files' names)."""
    scalars, arrays = run.state()
    doc: dict = dict(
        format=_FORMAT,
        version=__version__,
        run_id=run_id,
        config=run.config,
        origin=run.origin,
        run=scalars,
        learner=None,
        plant=None,
        continuation=None,
        trial_files=[],
    )
    out = _state.prefixed(arrays, "run")
    if run.origin is not None:  # a run built by hand is not rebuilt: its learner's state is of no use
        for what, obj in (("learner", run.learner), ("plant", run.plant)):
            doc[what], arr = _resumable(obj, what)
            out.update(_state.prefixed(arr, what))
    if run.continuation is not None:
        doc["continuation"], arr = _state.record_state(run.continuation)
        out.update(_state.prefixed(arr, "continuation"))
    return doc, out


def _rebuild(doc: dict, config: dict, owner: str, on_phase) -> LearningRun:
    """The run of the checkpoint's spec before its first trial, through the phases of ``swing_up``."""
    from .loop import AssumptionWarning
    from .phases import Callbacks, build_controller, build_plant, design_run, learning_run
    from .spec import SwingUpSpec

    origin = doc["origin"]
    if origin is None:
        raise ValueError(
            f"{owner} is of a run built by hand (run_learning), not from a spec (SwingUpSpec): it cannot be "
            "rebuilt from its config.json to be resumed"
        )
    if (
        not isinstance(origin, dict)
        or not isinstance(origin.get("run"), dict)
        or not isinstance(config.get("run"), dict)
    ):
        raise ValueError(f"{owner} holds no spec of its run")
    if _jsonable(dict(origin, run=dict(origin["run"], iterations=config["run"].get("iterations")))) != config:
        raise ValueError(f"{owner}: the spec it was built from is not its configuration's")
    spec = SwingUpSpec.from_dict(origin, f"{owner}: spec")
    callbacks = Callbacks(on_phase=on_phase)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AssumptionWarning)  # reported when the run started
        design = design_run(spec, callbacks)
        controller = build_controller(spec, design, callbacks)
    return learning_run(spec, design, controller, build_plant(spec, design, controller))


def _savez(path: str, scalars: dict, arrays: dict) -> None:
    """``arrays`` and the JSON of ``scalars`` (the array ``state``) in one .npz, written atomically."""
    for k, a in arrays.items():
        if not isinstance(a, np.ndarray) or a.dtype.kind not in "biuf":
            raise TypeError(f"the state's entry {k!r} must be a numeric array, got {type(a).__name__}")
    try:
        text = json_text(scalars, indent=None, strict=False)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"the run's state is not JSON data ({exc}): it cannot be checkpointed") from None
    atomic_savez(path, state=np.array(text), **arrays)


def _loadz(path: str, what: str) -> tuple[dict, dict]:
    """The JSON document and the arrays of a file of :func:`_savez`; ValueError for anything else.

    ``allow_pickle=False``: an object array or a pickle in the file is refused, never loaded.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise ValueError("not an .npz")
            arrays = {k: z[k] for k in z.files}
    except ValueError as exc:
        if "pickle" in str(exc):
            raise ValueError(f"{what} {path!r} is not a checkpoint of this package: it holds pickled data") from None
        raise ValueError(f"{what} {path!r} cannot be read ({exc}): it is damaged") from None
    except Exception as exc:  # a damaged zip raises anything (BadZipFile, EOFError, OSError, ...)
        raise ValueError(f"{what} {path!r} cannot be read ({type(exc).__name__}): it is damaged") from None
    text = arrays.pop("state", None)
    if text is None or text.dtype.kind != "U" or text.ndim != 0:
        raise ValueError(f"{what} {path!r} is not a checkpoint of this package")
    try:
        doc = json.loads(str(text))
    except ValueError:
        raise ValueError(f"{what} {path!r} is damaged: its state is not JSON") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{what} {path!r} is not a checkpoint of this package")
    return doc, arrays


def _jsonable(obj):
    """``obj`` as it reads back from its JSON file (tuples become lists, NaN null)."""
    return json.loads(json_text(obj))
