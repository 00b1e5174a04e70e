"""A local pool of worker processes that end with their parent.

:func:`run_pool` maps a function over work items in worker processes and hands each result to
a callback as it arrives. The workers ignore Ctrl-C (the parent handles it and terminates
them) and end on SIGTERM without a word, whatever handler the parent had; on Linux each asks
the kernel to send it SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``), so a parent
killed outright leaves no orphans. An interrupt, an error in a worker or in the callback
terminates the pool before it is raised again.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterable

from .._limits import share_cores, usable_cores

__all__ = ["cap_jobs", "run_pool"]

_PR_SET_PDEATHSIG = 1


def cap_jobs(jobs: int | None, work: int) -> tuple[int, str | None]:
    """Worker processes for ``work`` items: ``jobs`` (default the usable cores) capped at the usable cores.

    Returns the number and a note when it was capped (None otherwise).
    """
    cores = usable_cores()
    if jobs is None:
        return max(1, min(cores, work)), None
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    if jobs > cores:
        return (
            max(1, min(cores, work)),
            f"{jobs} jobs asked, {cores} usable core{'s' if cores != 1 else ''}: "
            f"using {min(cores, max(work, 1))} worker processes",
        )
    return max(1, min(jobs, work)), None


def _parent_death_signal() -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _worker_init(parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # a forked worker inherits the parent's handlers: the command line's SIGTERM handler raises
    # KeyboardInterrupt, which would end the worker that terminate() stops with a traceback
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    share_cores()
    _parent_death_signal()
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)


def run_pool(func: Callable, items: Iterable, jobs: int, on_result: Callable[[object], None]) -> None:
    """Call ``on_result(func(item))`` for every item, in ``jobs`` worker processes (in order of completion).

    With ``jobs == 1`` everything runs in this process, in order. ``func`` and the items must
    be picklable (a module-level function). The workers share the cores
    (:func:`compliant_ilc._limits.share_cores`): the products that do not depend on the BLAS
    library's thread count run on one thread there (:func:`compliant_ilc._limits.one_blas_thread`).
    """
    items = list(items)
    if jobs <= 1:
        for it in items:
            on_result(func(it))
        return
    pool = multiprocessing.Pool(jobs, initializer=_worker_init, initargs=(os.getpid(),))
    try:
        for r in pool.imap_unordered(func, items):
            on_result(r)
    except BaseException:
        pool.terminate()
        pool.join()
        raise
    pool.close()
    pool.join()
