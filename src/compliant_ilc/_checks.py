"""Small validation helpers shared by the public API (internal)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def finite_float(name: str, value, *, positive: bool = False, nonnegative: bool = False) -> float:
    """Return ``value`` as a float, raising ValueError naming ``name`` if it is not acceptable."""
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


def float_tuple(name: str, value, *, length: int | None = None, positive: bool = False,
                nonnegative: bool = False) -> tuple[float, ...]:
    """Return ``value`` as a tuple of finite floats, checking length and sign."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be a sequence of numbers, got {value!r}")
    try:
        items = list(np.asarray(value, dtype=float).ravel()) if not np.isscalar(value) else None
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
