"""Limits from the machine (internal): memory a run will need, memory available, usable cores,
and the BLAS threads of a process that shares the cores with others.

A run is refused before it allocates anything when its estimate exceeds
:data:`MEMORY_FRACTION` of the memory available now (``MemAvailable`` of ``/proc/meminfo``,
bounded by a cgroup limit). The estimates count the arrays of the trials kept, the running
trial, the reference, the learner's working arrays, the continuation and the dense matrices
of the model and its analysis; they are upper-side approximations (8-byte floats).
"""

from __future__ import annotations

import contextlib
import functools
import os

__all__ = [
    "MAX_DOFS",
    "MEMORY_FRACTION",
    "TRIAL_BUDGET",
    "analysis_bytes",
    "available_memory",
    "format_bytes",
    "one_blas_thread",
    "require_memory",
    "share_cores",
    "swing_up_bytes",
    "trial_bytes",
    "usable_cores",
]

#: Largest share of the available memory a run may plan to use.
MEMORY_FRACTION = 0.8
#: Bytes of trial arrays a run keeps in memory (and in ``data.npz``) by default: every trial
#: while they fit in this budget, else the first and the last (``keep_trials="auto"``).
TRIAL_BUDGET = 256 * 2**20
#: Largest number of links of the analysis at the upright (and so of ``swing_up``): from about
#: 45 links on the powers of its 2n x 2n linearization overflow (measured), and at 90 its SVD fails.
MAX_DOFS = 40


def format_bytes(b: float) -> str:
    """``b`` bytes as a short text in MiB or GiB."""
    return f"{b / 2**30:.1f} GiB" if b >= 2**30 else f"{b / 2**20:.0f} MiB"


def _cgroup_free() -> int | None:
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            limit = f.read().strip()
        if limit == "max":
            return None
        with open("/sys/fs/cgroup/memory.current") as f:
            used = int(f.read().strip())
        return max(0, int(limit) - used)
    except (OSError, ValueError):
        return None


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation now, or None when it cannot be told."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        avail = None
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    cg = _cgroup_free()
    if cg is not None:
        avail = cg if avail is None else min(avail, cg)
    return avail


def require_memory(what: str, need: float, *, detail: str = "", hint: str = "") -> None:
    """Raise ValueError when ``need`` bytes exceed :data:`MEMORY_FRACTION` of the available memory."""
    avail = available_memory()
    if avail is None or need <= MEMORY_FRACTION * avail:
        return
    msg = f"{what} needs about {format_bytes(need)} of memory"
    if detail:
        msg += f" ({detail})"
    msg += f", more than the {format_bytes(avail)} available"
    if hint:
        msg += f": {hint}"
    raise ValueError(msg)


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


_shared_cores = False


def share_cores() -> None:
    """Mark this process as one of several that share the cores (a worker of a local pool)."""
    global _shared_cores
    _shared_cores = True


def cores_shared() -> bool:
    """True in a process marked by :func:`share_cores`."""
    return _shared_cores


@functools.cache
def _blas_controller():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()  # the BLAS libraries loaded by now (numpy's, scipy's)


def one_blas_thread() -> contextlib.AbstractContextManager:
    """A context in which numpy's and scipy's BLAS run on one thread, in a process that shares the
    cores (:func:`share_cores`); elsewhere a context that changes nothing.

    For BLAS products only (``matmul``): OpenBLAS divides a product's result among its threads,
    each element summed by one thread in the same order, so the numbers do not depend on the
    thread count (checked byte for byte on chains of 87 x 87 products and a 3000 x 3000
    product). Its LAPACK factorizations do: a 3000 x 3000 ``solve`` differed in the last bits
    between one and two threads, so they are left as they are. Two pool workers with OpenBLAS's
    two threads each took 1.25 to 1.33 s for 500 products of 14 stacked 87 x 87 matrices,
    against 0.32 to 0.35 s on one thread each (the 2-core machine, 2026-12-25).
    """
    if not _shared_cores:
        return contextlib.nullcontext()
    return _blas_controller().limit(limits=1, user_api="blas")


def trial_bytes(n: int, m: int, samples: int, *, noise: bool = False) -> int:
    """Bytes of one trial's arrays: q, qd, qdd (K, n), y and its measurement (K, 3, m), u, u_fb (K, m)."""
    return 8 * samples * (3 * n + 6 * m + 2 * m + (2 * n if noise else 0))


def analysis_bytes(n: int) -> int:
    """Bytes of the dense matrices of the model and of its analysis at the upright (sizes n and 2n)."""
    return 8 * (40 * (2 * n) ** 2 + 20 * n * n)


def swing_up_bytes(
    n: int,
    m: int,
    samples: int,
    iterations: int,
    *,
    keep: str = "all",
    linearized: bool = False,
    continuation: int = 0,
    noise: bool = False,
    measured: bool = False,
    nbasis: int = 0,
) -> int:
    """Estimated peak memory [bytes] of a learning run.

    Parameters
    ----------
    n, m : int
        Joints and inputs.
    samples : int
        Samples per trial K.
    iterations : int
        Trials J.
    keep : {"all", "ends"}
        Keep every trial, or only the first and the last.
    linearized : bool
        The learning law keeps the closed loop linearized along a trial (K (nx + m) nx floats)
        and its normal matrices (the norm-optimal method: ``Method.linearizes_trial``); other
        laws need a few arrays of K samples.
    continuation : int
        Samples of the continuation after the last trial.
    noise, measured : bool
        Noisy measurements (a measured copy of q); measured-mode feedback (3 m filter states).
    nbasis : int
        Spline coefficients per input of the norm-optimal update.
    """
    trial = trial_bytes(n, m, samples, noise=noise)
    kept = iterations if keep == "all" else min(iterations, 2)
    # the kept trials, the running one, and their stacked copies when the record is written
    total = (2 * kept + 1) * trial + 8 * samples * n
    total += 8 * samples * (9 * m + 1)  # reference, its filtered copy, the time grid
    total += 8 * samples * (12 * m + 3 * m * m + 2 * n)  # the update's derivatives, gains, next input
    if linearized:
        nx = 2 * n + (3 * m if measured else 0)
        nt = m * max(nbasis, 1)
        total += 8 * samples * nx * (nx + m) + 8 * (4 * nt * nt + 2 * nx * nt) + 16 * 4 * samples * m
    if continuation:
        total += trial_bytes(n, m, continuation, noise=noise) + 8 * continuation * (9 * m + 1)
    return int(total + analysis_bytes(n))
