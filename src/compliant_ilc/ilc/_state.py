"""A checkpoint's pieces of state: JSON scalars and named arrays, checked when they are read back.

Whatever a run directory's checkpoint holds of a learner, a plant or a trial is a pair
``(scalars, arrays)``: ``scalars`` a dict of JSON data (numbers, strings, booleans, None, lists
and dicts of them), ``arrays`` a dict of numeric numpy arrays. Nothing in either is code: the
arrays are read with ``allow_pickle=False`` and the scalars with :mod:`json`. The readers below
check what they are given and raise ValueError naming the owner and the entry for anything
damaged or foreign, so a ``restore`` method can trust what it assigns.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..simulate.record import STATUSES, Record
from ..simulate.trial import Trial

__all__ = [
    "Arrays",
    "Scalars",
    "array",
    "flag",
    "float_list",
    "integer",
    "keys",
    "number",
    "prefixed",
    "record_from_state",
    "record_state",
    "scalar_dicts",
    "strings",
    "sub",
]

Scalars = dict[str, Any]
Arrays = dict[str, np.ndarray]


def keys(owner: str, scalars, expected) -> dict:
    """``scalars`` when it is a dict with exactly the keys ``expected``; ValueError naming the difference."""
    if not isinstance(scalars, dict):
        raise ValueError(f"{owner}: expected a JSON object, got {type(scalars).__name__}")
    missing = sorted(set(expected) - set(scalars))
    extra = sorted(set(scalars) - set(expected))
    if missing or extra:
        what = f"missing {missing[0]!r}" if missing else f"unexpected {extra[0]!r}"
        raise ValueError(f"{owner}: {what} (it holds {', '.join(map(repr, sorted(scalars))) or 'nothing'})")
    return scalars


def number(owner: str, value, *, optional: bool = False) -> float | None:
    """A JSON number as a float (NaN and infinities allowed); None only when ``optional``."""
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{owner} must be a number, got {value!r}")
    return float(value)


def integer(owner: str, value, *, minimum: int = 0) -> int:
    """A JSON integer of at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{owner} must be an integer >= {minimum}, got {value!r}")
    return value


def flag(owner: str, value) -> bool:
    """A JSON boolean."""
    if not isinstance(value, bool):
        raise ValueError(f"{owner} must be true or false, got {value!r}")
    return value


def float_list(owner: str, value) -> list[float]:
    """A JSON list of numbers as floats."""
    if not isinstance(value, list):
        raise ValueError(f"{owner} must be a list of numbers, got {type(value).__name__}")
    return [number(f"{owner}[{i}]", v) for i, v in enumerate(value)]  # type: ignore[misc]


def strings(owner: str, value) -> list[str]:
    """A JSON list of strings."""
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{owner} must be a list of strings")
    return list(value)


def scalar_dicts(owner: str, value) -> list[dict]:
    """A JSON list of objects with string keys (records such as a learner's history)."""
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ValueError(f"{owner} must be a list of objects")
    return [dict(v) for v in value]


def array(owner: str, arrays: Arrays, name: str, shape: tuple, *, kind: str = "f") -> np.ndarray:
    """``arrays[name]`` checked: present, of numeric kind ``kind`` (``"f"``, ``"i"``, ``"b"``), of ``shape``.

    ``None`` in ``shape`` is any length. Integer arrays are accepted where floats are expected
    (and returned as floats).
    """
    if name not in arrays:
        raise ValueError(f"{owner}: the array {name!r} is missing")
    a = arrays[name]
    if not isinstance(a, np.ndarray):
        raise ValueError(f"{owner}: {name!r} is not an array")
    kinds = {"f": "fiu", "i": "iu", "b": "b"}[kind]
    if a.dtype.kind not in kinds:
        raise ValueError(f"{owner}: {name!r} has dtype {a.dtype}, expected {'float' if kind == 'f' else kind}")
    if a.ndim != len(shape) or any(s is not None and a.shape[i] != s for i, s in enumerate(shape)):
        want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{owner}: {name!r} has shape {a.shape}, expected {want}")
    if kind == "f" and a.dtype.kind != "f":
        a = a.astype(float)
    return a


def sub(arrays: Arrays, prefix: str) -> Arrays:
    """The entries of ``arrays`` under ``prefix + "."``, without it."""
    p = prefix + "."
    return {k[len(p) :]: v for k, v in arrays.items() if k.startswith(p)}


def prefixed(arrays: Arrays, prefix: str) -> Arrays:
    """``arrays`` with ``prefix + "."`` before every name."""
    return {f"{prefix}.{k}": v for k, v in arrays.items()}


# ----------------------------------------------------------------------------- trials and records
#: The array fields of a Trial and of a Record, with their shapes (K samples, n joints, m inputs; "w" any).
_TRIAL_ARRAYS = dict(
    t=("K",),
    q=("K", "n"),
    qd=("K", "n"),
    qdd=("K", "n"),
    y=("K", 3, "m"),
    y_measured=("K", 3, "m"),
    u=("K", "m"),
    u_fb=("K", "m"),
    q_measured=("K", "n"),
    lab_state=("K", "w"),
    u_applied=("K", "m"),
)
_RECORD_ARRAYS = dict(
    t=("K",), q=("K", "n"), u=("K", "m"), u_fb=("K", "m"), y=("K", 3, "m"), qd=("K", "n"), u_applied=("K", "m")
)
_OPTIONAL = {"Trial": ("q_measured", "lab_state", "u_applied"), "Record": ("y", "qd", "u_applied")}


def record_state(rec: Trial | Record) -> tuple[Scalars, Arrays]:
    """A simulated :class:`Trial` or a :class:`Record` as scalars and arrays (:func:`record_from_state`)."""
    kind = "Trial" if isinstance(rec, Trial) else "Record"
    if kind == "Record" and not isinstance(rec, Record):
        raise TypeError(f"a kept trial must be a Trial or a Record to be checkpointed, got {type(rec).__name__}")
    fields = _TRIAL_ARRAYS if kind == "Trial" else _RECORD_ARRAYS
    arrays = {}
    for name in fields:
        v = getattr(rec, name)
        if v is None or (name == "q_measured" and v is rec.q):  # a Trial's default: the true angles
            continue
        arrays[name] = np.asarray(v)
    scalars: Scalars = dict(kind=kind, status=rec.status, message=rec.message)
    if isinstance(rec, Trial):
        scalars["velocities_measured"] = bool(rec.velocities_measured)
    return scalars, arrays


def record_from_state(owner: str, scalars, arrays: Arrays, *, n: int, m: int) -> Trial | Record:
    """The Trial or Record of :func:`record_state`, checked for ``n`` joints and ``m`` inputs."""
    if not isinstance(scalars, dict) or scalars.get("kind") not in ("Trial", "Record"):
        raise ValueError(f"{owner}: not a trial")
    kind = scalars["kind"]
    keys(owner, scalars, ("kind", "status", "message") + (("velocities_measured",) if kind == "Trial" else ()))
    status, message = scalars["status"], scalars["message"]
    if status not in STATUSES or not isinstance(message, str):
        raise ValueError(f"{owner}: status {status!r} is not one of {', '.join(STATUSES)}")
    fields = _TRIAL_ARRAYS if kind == "Trial" else _RECORD_ARRAYS
    extra = sorted(set(arrays) - set(fields))
    if extra:
        raise ValueError(f"{owner}: unexpected array {extra[0]!r}")
    t = array(owner, arrays, "t", (None,))
    sizes: dict[str, int | None] = dict(K=t.shape[0], n=n, m=m, w=None)
    kw: dict[str, Any] = dict(status=status, message=message)
    for name, shape in fields.items():
        if name not in arrays and name in _OPTIONAL[kind]:
            continue
        kw[name] = array(owner, arrays, name, tuple(sizes[s] if isinstance(s, str) else s for s in shape))
    if kind == "Trial":
        kw["velocities_measured"] = flag(f"{owner}: velocities_measured", scalars["velocities_measured"])
        return Trial(**kw)
    return Record(**kw)
