"""An arm's fields as JSON-ready values and back: the form of an arm in configurations, logs and files."""

from __future__ import annotations

from typing import Any

from .params import ArmParams

__all__ = ["arm_from_dict", "arm_to_dict"]

_ARM_FIELDS = (
    "masses",
    "inertias",
    "lengths",
    "com",
    "damping",
    "stiffness",
    "elastic",
    "theta_s",
    "actuated",
    "input",
    "gravity",
)


def arm_to_dict(arm: ArmParams) -> dict[str, Any]:
    """The fields of an :class:`ArmParams` as JSON-ready values (read back by :func:`arm_from_dict`)."""
    out: dict[str, Any] = {}
    for f in _ARM_FIELDS:
        v = getattr(arm, f)
        out[f] = list(v) if isinstance(v, tuple) else v
    return out


def arm_from_dict(d: dict, name: str = "arm") -> ArmParams:
    """An :class:`ArmParams` from a dict of its fields (or one holding it under ``"arm"``, as ``identify`` writes)."""
    if isinstance(d, dict) and isinstance(d.get("arm"), dict):
        d = d["arm"]
    if not isinstance(d, dict):
        raise ValueError(f"{name}: expected a JSON object with the fields of ArmParams")
    bad = sorted(set(d) - set(_ARM_FIELDS))
    if bad:
        raise ValueError(f"{name}: unknown field {bad[0]!r} (fields: {', '.join(_ARM_FIELDS)})")
    kw: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
    try:
        return ArmParams(**kw)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: {exc}") from None
