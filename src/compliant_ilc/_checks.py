"""Small validation helpers shared by the public API (internal)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def finite_float(name: str, value, *, positive: bool = False, nonnegative: bool = False) -> float:
    """Return ``value`` as a float, raising ValueError naming ``name`` if it is not acceptable.

    A number only: a string (``"1"``) or a bool is refused rather than converted.
    """
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and v <= 0.0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if nonnegative and v < 0.0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    return v


def float_tuple(
    name: str, value, *, length: int | None = None, positive: bool = False, nonnegative: bool = False
) -> tuple[float, ...]:
    """Return ``value`` as a tuple of finite floats, checking length and sign."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be a sequence of numbers, got {value!r}")
    try:
        items = np.asarray(value, dtype=float).ravel().tolist() if not np.isscalar(value) else None
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of numbers, got {value!r}") from None
    if items is None:
        raise ValueError(f"{name} must be a sequence of numbers, got {value!r}")
    if length is not None and len(items) != length:
        raise ValueError(f"{name} must have {length} entries, got {len(items)}: {value!r}")
    out = []
    for i, x in enumerate(items):
        out.append(finite_float(f"{name}[{i}]", x, positive=positive, nonnegative=nonnegative))
    return tuple(out)


def options_from(cls: type, owner: str, options: dict):
    """``cls(**options)`` for the frozen options dataclass of ``owner``; TypeError naming unknown keywords."""
    import dataclasses

    known = [f.name for f in dataclasses.fields(cls)]
    bad = sorted(set(options) - set(known))
    if bad:
        raise TypeError(
            f"{', '.join(map(repr, bad))} {'is not an option' if len(bad) == 1 else 'are not options'} "
            f"of {owner}; its options: {', '.join(known)}"
        )
    return cls(**options)


def positive_int(name: str, value, *, minimum: int = 1) -> int:
    """Return ``value`` as an int no smaller than ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)


def choice(name: str, value, options: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``options``."""
    if value not in options:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, options))}; got {value!r}")
    return value


def real_array(
    name: str, value, *, shape: tuple | None = None, ndim: int | None = None, min_rows: int = 0
) -> np.ndarray:
    """``value`` as a new float array, refusing complex, non-numeric, non-finite values and a wrong shape.

    Parameters
    ----------
    name : str
        The argument's name in the messages.
    shape : tuple, optional
        The required shape (``None`` entries match any length).
    ndim : int, optional
        The required number of dimensions (when ``shape`` is not given).
    min_rows : int
        Smallest length of axis 0.
    """
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be an array of real numbers, got {value!r}")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of real numbers") from None
    if np.iscomplexobj(raw):
        raise ValueError(f"{name} must be real, got complex values")
    if raw.dtype.kind not in "biuf":
        try:
            raw = raw.astype(float)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be an array of real numbers, got dtype {raw.dtype}") from None
        if np.iscomplexobj(raw):
            raise ValueError(f"{name} must be real, got complex values")
    arr = np.array(raw, dtype=float)
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape, strict=False))
        if not ok:
            want = "(" + ", ".join("K" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
            raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    elif ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension{'s' if ndim != 1 else ''}, got shape {arr.shape}")
    if min_rows and (arr.ndim == 0 or arr.shape[0] < min_rows):
        raise ValueError(f"{name} must have at least {min_rows} samples, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        where = f" at index {tuple(int(i) for i in bad)}" if arr.ndim else ""
        raise ValueError(f"{name} must be finite, got {float(arr[tuple(bad)])!r}{where}")
    return arr
