"""The figures a benchmark hands to ``speed_table.py``: what was timed, against what, where and when.

A benchmark run with ``--json FILE`` writes its headline figures there, besides the table it
prints: a list of ``{"what", "seconds", "against", "against_seconds"}`` (the floor it is compared
with, or None) under ``"machine"``, the machine and versions it ran on, and ``"date"``.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
from typing import Any


def machine() -> dict[str, Any]:
    """The CPU, core counts and library versions of this process."""
    import numba
    import numpy

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return dict(
        cpu=cpu,
        cores=os.cpu_count(),
        usable=usable,
        system=f"{platform.system()} {platform.machine()}",
        python=platform.python_version(),
        numpy=numpy.__version__,
        numba=numba.__version__,
        load=os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    )


def figure(what: str, seconds: float, against: str | None = None, against_seconds: float | None = None) -> dict:
    """One headline figure: ``what`` took ``seconds``; ``against`` is the floor it is compared with."""
    return dict(what=what, seconds=float(seconds), against=against, against_seconds=against_seconds)


def add_option(ap) -> None:
    """The ``--json FILE`` option of a benchmark's argument parser."""
    ap.add_argument("--json", metavar="FILE", default=None, help="also write the headline figures to FILE (JSON)")


def write(path: str | None, script: str, figures: list[dict]) -> None:
    """Write ``figures`` of ``script`` to ``path`` (nothing without a path)."""
    if path is None:
        return
    doc = dict(script=script, date=datetime.date.today().isoformat(), machine=machine(), figures=figures)
    with open(path, "w") as fh:
        json.dump(doc, fh, indent=1)
