"""Reading robot logs for identification: ``.npz`` and ``.csv`` files of ``(t, q, u)``, and arms from JSON.

File formats (one trial per file):

- ``.npz``: arrays ``t`` (K,) [s], ``q`` (K, n) [rad], ``u`` (K, m) (N m, or rad of motor
  equilibrium), optionally ``u_fb`` (K, m), the feedback part of ``u``.
- ``.csv``: a header line naming the columns, then one row per sample: ``t``, ``q1`` .. ``qn``,
  ``u1`` .. ``um`` and optionally ``u_fb1`` .. ``u_fbm`` (any order; other columns are ignored).
  Lines starting with ``#`` are comments.
"""

from __future__ import annotations

import json
import os
import re
import zipfile
from dataclasses import dataclass

import numpy as np

from ...model.params import ArmParams
from ...simulate.record import Record

__all__ = ["LOG_SUFFIXES", "LogArrays", "read_arm", "read_log", "read_log_arrays", "read_logs"]

LOG_SUFFIXES = (".npz", ".csv")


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


def read_log_arrays(path: str | os.PathLike) -> LogArrays:
    """One trial's log as its arrays (:class:`LogArrays`), its times as logged.

    ValueError naming the file and the field for a file that cannot be parsed or lacks a field.
    """
    path = os.fspath(path)
    name = os.path.basename(path)
    if path.endswith(".npz"):
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: np.asarray(z[k]) for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ValueError(f"{name}: not a readable .npz file ({exc})") from None
        for k in ("t", "q", "u"):
            if k not in data:
                raise ValueError(f"{name}: missing field {k!r} (a log needs arrays 't', 'q' and 'u')")
        return LogArrays(data["t"], data["q"], data["u"], data.get("u_fb"), name)
    if path.endswith(".csv"):
        return _read_csv(path, name)
    raise ValueError(f"{name}: unknown log format (expected one of {', '.join(LOG_SUFFIXES)})")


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


def read_logs(path: str | os.PathLike) -> tuple[list[Record], list[str]]:
    """Every ``.npz`` and ``.csv`` log in a directory (sorted by name), or one file; returns (records, names)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        files = sorted(f for f in os.listdir(path) if f.endswith(LOG_SUFFIXES))
        if not files:
            raise ValueError(f"{path}: no .npz or .csv logs in this directory")
        paths = [os.path.join(path, f) for f in files]
    elif os.path.exists(path):
        paths = [path]
    else:
        raise ValueError(f"{path}: no such file or directory")
    return [read_log(p) for p in paths], [os.path.basename(p) for p in paths]


def read_arm(path: str | os.PathLike) -> ArmParams:
    """An arm from a JSON file (:meth:`ArmParams.from_dict`)."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            d = json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{os.path.basename(path)}: not a readable JSON file ({exc})") from None
    return ArmParams.from_dict(d, os.path.basename(path))
