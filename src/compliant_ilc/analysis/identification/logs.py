"""Robot logs: reading and writing one trial's ``(t, q, u, u_fb)``, and arms from JSON.

File formats (one trial per file):

- ``.npz``: arrays ``t`` (K,) [s], ``q`` (K, n) [rad], ``u`` (K, m) (N m, or rad of motor
  equilibrium), optionally ``u_fb`` (K, m), the feedback part of ``u``.
- ``.csv``: a header line naming the columns, then one row per sample: ``t``, ``q1`` .. ``qn``,
  ``u1`` .. ``um`` and optionally ``u_fb1`` .. ``u_fbm`` (any order; other columns are ignored).
  Lines starting with ``#`` are comments.
- a ROS 2 bag (a directory with ``metadata.yaml``, sqlite3 or MCAP storage; read and written with
  the optional ``rosbags``): ``sensor_msgs/msg/JointState`` messages on :data:`TOPICS`' topics,
  ``position`` the joint angles on ``/joint_states``; on ``/ilc/command`` the command in
  ``effort`` for a torque input or ``position`` for a motor-equilibrium input; optionally its
  feedback part on ``/ilc/feedback``. Sample times are the header stamps; the command is held
  from its stamp to the next (the controller's zero-order hold) at the joint states' times.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
import zipfile
from dataclasses import dataclass

import numpy as np

from ..._files import atomic_write
from ...model.params import ArmParams
from ...simulate.record import Record

__all__ = [
    "BAG_SUFFIX",
    "LOG_SUFFIXES",
    "TOPICS",
    "LogArrays",
    "is_bag",
    "read_arm",
    "read_log",
    "read_log_arrays",
    "read_logs",
    "write_log",
]

LOG_SUFFIXES = (".npz", ".csv")
#: The topics of a ROS 2 bag log, by what they hold (each can be renamed: ``topics=`` of the readers).
TOPICS = {"joints": "/joint_states", "command": "/ilc/command", "feedback": "/ilc/feedback"}
#: The suffix of a ROS 2 bag directory that :func:`write_log` writes.
BAG_SUFFIX = ".bag"


@dataclass(frozen=True, eq=False)
class LogArrays:
    """One trial's log as its arrays, before any check of its sampling (a robot's times may jitter).

    Attributes
    ----------
    t : ndarray, shape (K,)
        Sample times [s] as logged.
    q : ndarray, shape (K, n)
        Measured joint angles [rad].
    u : ndarray, shape (K, m)
        The command.
    u_fb : ndarray, shape (K, m) or None
        Its feedback part, when logged.
    name : str
        The file's name (what errors name).
    """

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray
    u_fb: np.ndarray | None
    name: str

    def record(self) -> Record:
        """The checked :class:`Record` of these arrays (equally spaced times required)."""
        return Record.from_arrays(self.t, self.q, self.u, u_fb=self.u_fb, name=self.name)


def read_log(path: str | os.PathLike) -> Record:
    """One trial's log as a checked :class:`Record`; errors name the file and the field.

    Raises
    ------
    ValueError
        A missing or malformed field, non-finite values, times not increasing and equally
        spaced, or a file that cannot be parsed.
    """
    return read_log_arrays(path).record()


def read_log_arrays(path: str | os.PathLike, *, input_kind: str = "torque", topics: dict | None = None) -> LogArrays:
    """One trial's log as its arrays (:class:`LogArrays`), its times as logged.

    ``input_kind`` (the arm's ``input``) and ``topics`` (over :data:`TOPICS`) are read for a ROS 2
    bag only. ValueError naming the file and the field for a file that cannot be parsed or lacks a
    field.
    """
    path = os.fspath(path)
    name = os.path.basename(os.path.normpath(path))
    if is_bag(path):
        return _read_bag(path, name, input_kind, {**TOPICS, **(topics or {})})
    if path.endswith(".npz"):
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: np.asarray(z[k]) for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ValueError(f"{name}: not a readable .npz archive of arrays ({_npz_reason(exc)})") from None
        for k in ("t", "q", "u"):
            if k not in data:
                raise ValueError(f"{name}: missing field {k!r} (a log needs arrays 't', 'q' and 'u')")
        return LogArrays(data["t"], data["q"], data["u"], data.get("u_fb"), name)
    if path.endswith(".csv"):
        return _read_csv(path, name)
    raise ValueError(f"{name}: unknown log format (expected one of {', '.join(LOG_SUFFIXES)})")


def _npz_reason(exc: Exception) -> str:
    """Why an .npz did not load, without numpy's advice to load pickled data (never done here)."""
    text = str(exc)
    return "not a zip archive of .npy arrays" if "pickle" in text else (text or type(exc).__name__)


def _read_csv(path: str, name: str) -> LogArrays:
    try:
        with open(path, encoding="utf-8") as fh:
            lines = [ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{name}: not a readable text file ({exc})") from None
    if not lines:
        raise ValueError(f"{name}: empty file")
    header = [h.strip() for h in lines[0].split(",")]
    try:
        rows = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]], dtype=float)
    except ValueError:
        raise ValueError(f"{name}: every row after the header must hold numbers separated by commas") from None
    if rows.ndim != 2 or rows.shape[0] == 0 or rows.shape[1] != len(header):
        raise ValueError(f"{name}: every row must have {len(header)} values (one per header column)")
    col = {h: i for i, h in enumerate(header)}
    if "t" not in col:
        raise ValueError(f"{name}: missing column 't'")

    def numbered(prefix: str) -> list[int]:
        idx = sorted((int(m.group(1)), i) for h, i in col.items() if (m := re.fullmatch(prefix + r"(\d+)", h)))
        if [k for k, _ in idx] != list(range(1, len(idx) + 1)):
            raise ValueError(f"{name}: columns {prefix}1, {prefix}2, ... must be numbered from 1 without gaps")
        return [i for _, i in idx]

    qi, ui, fi = numbered("q"), numbered("u"), numbered("u_fb")
    if not qi:
        raise ValueError(f"{name}: missing columns 'q1' .. 'qn'")
    if not ui:
        raise ValueError(f"{name}: missing columns 'u1' .. 'um'")
    if fi and len(fi) != len(ui):
        raise ValueError(f"{name}: u_fb has {len(fi)} columns, u has {len(ui)}")
    return LogArrays(rows[:, col["t"]], rows[:, qi], rows[:, ui], rows[:, fi] if fi else None, name)


def is_bag(path: str | os.PathLike) -> bool:
    """A ROS 2 bag: a directory holding ``metadata.yaml``, or a ``.mcap`` / ``.db3`` file of one."""
    path = os.fspath(path)
    return os.path.isfile(os.path.join(path, "metadata.yaml")) or (
        path.endswith((".mcap", ".db3")) and os.path.isfile(os.path.join(os.path.dirname(path), "metadata.yaml"))
    )


def _rosbags():
    try:
        from rosbags.rosbag2 import Reader, StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ValueError("ROS 2 bags are read with rosbags, which is not installed: pip install rosbags") from None
    return Reader, Writer, StoragePlugin, get_typestore(Stores.ROS2_HUMBLE)


def _read_bag(path: str, name: str, input_kind: str, topics: dict) -> LogArrays:
    from pathlib import Path

    Reader, _, _, typestore = _rosbags()
    bag = Path(path if os.path.isdir(path) else os.path.dirname(path))
    series: dict[str, tuple[list, list]] = {k: ([], []) for k in topics}
    field = {"joints": "position", "command": "effort" if input_kind == "torque" else "position"}
    field["feedback"] = field["command"]
    try:
        with Reader(bag) as reader:
            by_topic = {c.topic: c for c in reader.connections}
            for what in ("joints", "command"):
                if topics[what] not in by_topic:
                    known = ", ".join(sorted(by_topic))
                    raise ValueError(f"{name}: no topic {topics[what]!r} ({what}; its topics: {known})")
            wanted = [by_topic[topics[k]] for k in topics if topics[k] in by_topic]
            which = {topics[k]: k for k in topics}
            for conn, _, raw in reader.messages(connections=wanted):
                if conn.msgtype != "sensor_msgs/msg/JointState":
                    raise ValueError(f"{name}: {conn.topic} holds {conn.msgtype}, not sensor_msgs/msg/JointState")
                msg = typestore.deserialize_cdr(raw, conn.msgtype)
                what = which[conn.topic]
                series[what][0].append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
                series[what][1].append(np.asarray(getattr(msg, field[what]), dtype=float))
    except ValueError:
        raise
    except Exception as exc:  # the reader's own errors: a damaged or foreign bag
        raise ValueError(f"{name}: not a readable ROS 2 bag ({type(exc).__name__}: {exc})") from None

    def stacked(what: str) -> tuple[np.ndarray, np.ndarray]:
        t, rows = series[what]
        if not t:
            raise ValueError(f"{name}: no messages on {topics[what]!r}")
        widths = {r.size for r in rows}
        if len(widths) != 1 or 0 in widths:
            raise ValueError(
                f"{name}: the {field[what]} fields on {topics[what]!r} must all hold the same number of values"
            )
        order = np.argsort(np.asarray(t), kind="stable")
        return np.asarray(t)[order], np.stack(rows)[order]

    t, q = stacked("joints")

    def held(what: str) -> np.ndarray:  # the command held from its stamp to the next, at the joints' times
        tc, uc = stacked(what)
        k = np.clip(np.searchsorted(tc, t + 1e-12, side="right") - 1, 0, tc.size - 1)
        return uc[k]

    u_fb = held("feedback") if series["feedback"][0] else None
    return LogArrays(t, q, held("command"), u_fb, name)


def write_log(path: str | os.PathLike, rec: Record, *, storage: str = "mcap", topics: dict | None = None) -> None:
    """Write a record as a robot's log: ``.csv`` (columns ``t``, ``q1..qn``, ``u1..um``,
    ``u_fb1..u_fbm``, floats at full precision) or ``.npz`` (arrays ``t``, ``q``, ``u``, ``u_fb``),
    atomically; or a ROS 2 bag directory (a path ending in :data:`BAG_SUFFIX`, written whole and then
    renamed; ``storage`` "mcap" or "sqlite3"), whose command messages hold the command in both
    ``effort`` and ``position``, so that it reads back for either input kind."""
    path = os.fspath(path)
    if path.endswith(".npz"):
        tmp = path + ".part.npz"
        try:
            np.savez(tmp, t=rec.t, q=rec.q, u=rec.u, u_fb=rec.u_fb)
            os.replace(tmp, path)
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        return
    if path.endswith(".csv"):
        n, m = rec.n, rec.m
        header = ["t"] + [f"q{i + 1}" for i in range(n)] + [f"u{i + 1}" for i in range(m)]
        header += [f"u_fb{i + 1}" for i in range(m)]
        cols = np.column_stack([rec.t, rec.q, rec.u, rec.u_fb])
        lines = [",".join(header)] + [",".join(repr(float(x)) for x in row) for row in cols]
        atomic_write(path, "\n".join(lines) + "\n")
        return
    if path.endswith(BAG_SUFFIX):
        _write_bag(path, rec, storage, {**TOPICS, **(topics or {})})
        return
    raise ValueError(f"{os.path.basename(path)}: a log is .csv, .npz or a ROS 2 bag directory ending in {BAG_SUFFIX}")


def _write_bag(path: str, rec: Record, storage: str, topics: dict) -> None:
    _, Writer, StoragePlugin, typestore = _rosbags()
    plugins = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
    if storage not in plugins:
        raise ValueError(f"storage must be one of {', '.join(map(repr, plugins))}; got {storage!r}")
    if os.path.exists(path):
        raise ValueError(f"{os.path.basename(path)}: exists already (a bag is written once)")
    # written in a private directory beside it, then renamed whole: its files keep the bag's name
    scratch = tempfile.mkdtemp(prefix=".part-", dir=os.path.dirname(os.path.abspath(path)))
    tmp = os.path.join(scratch, os.path.basename(path))
    try:
        _write_bag_files(Writer, plugins[storage], typestore, tmp, rec, topics)
        os.replace(tmp, path)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _write_bag_files(Writer, plugin, typestore, tmp: str, rec: Record, topics: dict) -> None:
    JointState = typestore.types["sensor_msgs/msg/JointState"]
    Header = typestore.types["std_msgs/msg/Header"]
    Time = typestore.types["builtin_interfaces/msg/Time"]
    none = np.zeros(0)
    with Writer(tmp, version=8, storage_plugin=plugin) as writer:
        conns = {k: writer.add_connection(topics[k], JointState.__msgtype__, typestore=typestore) for k in topics}
        for k in range(rec.steps):
            ns = int(round(float(rec.t[k]) * 1e9))
            header = Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="")
            for what, pos, eff in (
                ("joints", rec.q[k], none),
                ("command", rec.u[k], rec.u[k]),
                ("feedback", rec.u_fb[k], rec.u_fb[k]),
            ):
                msg = JointState(header=header, name=[], position=pos, velocity=none, effort=eff)
                writer.write(conns[what], ns, typestore.serialize_cdr(msg, JointState.__msgtype__))


def read_logs(path: str | os.PathLike) -> tuple[list[Record], list[str]]:
    """Every log in a directory (sorted by name), or one file; returns (records, names).

    A directory's logs are its ``.npz`` and ``.csv`` files (a ``swingup`` run directory: its
    ``data.npz``; a lab session: its ``trials/``) and its ROS 2 bags. A ``swingup`` run's
    ``data.npz`` holds every kept trial, named ``data.npz[j]`` by its iteration j.
    """
    path = os.fspath(path)
    if os.path.isdir(path) and not is_bag(path):
        if os.path.isdir(os.path.join(path, "trials")) and os.path.isfile(os.path.join(path, "session.json")):
            path = os.path.join(path, "trials")  # a lab session's stored trials
        elif os.path.isfile(os.path.join(path, "data.npz")) and os.path.isfile(os.path.join(path, "config.json")):
            return read_logs(os.path.join(path, "data.npz"))  # a swingup run directory: its record
        entries = sorted(os.listdir(path))
        paths = [os.path.join(path, f) for f in entries if f.endswith(LOG_SUFFIXES) or is_bag(os.path.join(path, f))]
        if not paths:
            raise ValueError(f"{path}: no .npz or .csv logs or ROS 2 bags in this directory")
    elif os.path.exists(path):
        paths = [path]
    else:
        raise ValueError(f"{path}: no such file or directory")
    records: list[Record] = []
    names: list[str] = []
    for p in paths:
        run = _read_run_data(p)
        if run is not None:
            records += run[0]
            names += run[1]
        else:
            records.append(read_log(p))
            names.append(os.path.basename(os.path.normpath(p)))
    return records, names


def _read_run_data(path: str) -> tuple[list[Record], list[str]] | None:
    """The kept trials of a ``swingup`` run's ``data.npz`` (arrays ``q``, ``u``, ``u_fb`` stacked by
    trial, with ``trial_iterations``), or None for a file of one trial."""
    if not path.endswith(".npz"):
        return None
    name = os.path.basename(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            if "trial_iterations" not in z.files:
                return None
            data = {k: np.asarray(z[k]) for k in ("t", "q", "u", "u_fb", "trial_iterations") if k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{name}: not a readable .npz archive of arrays ({_npz_reason(exc)})") from None
    q, u = data.get("q"), data.get("u")
    if q is None or u is None or "t" not in data or q.ndim != 3 or u.ndim != 3:
        raise ValueError(f"{name}: a run's data needs arrays t (K,), q (J, K, n) and u (J, K, m)")
    records, names = [], []
    for i, j in enumerate(np.asarray(data["trial_iterations"]).ravel()):
        u_fb = data["u_fb"][i] if "u_fb" in data else None
        records.append(Record.from_arrays(data["t"], q[i], u[i], u_fb=u_fb, name=f"{name}[{int(j)}]"))
        names.append(f"{name}[{int(j)}]")
    return records, names


def read_arm(path: str | os.PathLike) -> ArmParams:
    """An arm from a JSON file (:meth:`ArmParams.from_dict`)."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            d = json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{os.path.basename(path)}: not a readable JSON file ({exc})") from None
    return ArmParams.from_dict(d, os.path.basename(path))
