"""TOML text of a JSON-ready dict (reading is :mod:`tomllib`'s).

Python reads TOML in the standard library but does not write it; a run's spec needs only
tables of strings, numbers, booleans and arrays of them, which this writes so that
``tomllib.loads(dumps(d))`` gives ``d`` back exactly (floats by their shortest repr). TOML has no
null: keys whose value is None are left out, and a reader takes their defaults.
"""

from __future__ import annotations

import json
import math
import re

__all__ = ["dumps"]

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE_KEY.match(k) else json.dumps(k)


def _value(v, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        if any(x is None for x in v):
            raise ValueError(f"{where}: an array with an empty (None) entry cannot be written as TOML")
        return "[" + ", ".join(_value(x, where) for x in v) + "]"
    if isinstance(v, dict):
        items = [f"{_key(k)} = {_value(x, f'{where}.{k}')}" for k, x in v.items() if x is not None]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    raise ValueError(f"{where}: {type(v).__name__} values cannot be written as TOML")


def dumps(d: dict, *, header: str = "") -> str:
    """``d`` as TOML: scalars and arrays first, then one table per nested dict (recursively).

    ``header`` is written first as comment lines. Raises ValueError for a value TOML cannot hold.
    """
    lines = [f"# {line}".rstrip() for line in header.splitlines()]

    def table(prefix: str, t: dict) -> None:
        nested = [(k, v) for k, v in t.items() if isinstance(v, dict)]
        plain = [(k, v) for k, v in t.items() if v is not None and not isinstance(v, dict)]
        if prefix and (plain or not nested):
            lines.append("")
            lines.append(f"[{prefix}]")
        for k, v in plain:
            lines.append(f"{_key(k)} = {_value(v, prefix + '.' + k if prefix else k)}")
        for k, v in nested:
            table(f"{prefix}.{_key(k)}" if prefix else _key(k), v)

    table("", d)
    return "\n".join(lines).lstrip("\n") + "\n"
