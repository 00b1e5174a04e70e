"""Compiled functions that release the GIL, run on a pool of threads."""

from __future__ import annotations

import concurrent.futures
import os

import numba as nb

from .._limits import cores_shared


class _Pool:
    """The thread pool, the process that made it and its number of threads."""

    executor: concurrent.futures.ThreadPoolExecutor | None = None
    pid = -1
    threads = 0


def in_parallel(fn, tasks) -> list:
    """``[fn(*args) for args in tasks]``, run on ``numba.get_num_threads()`` threads.

    ``fn`` is a compiled function that releases the GIL (``nogil``), so the tasks run
    concurrently. Threads rather than ``prange``: a parallel loop cannot take the tuples of
    arrays that the closed-loop sample is called with. The pool is made again in a forked
    process, where the parent's threads do not exist.
    """
    threads = nb.get_num_threads()
    if threads <= 1 or len(tasks) <= 1:
        return [fn(*args) for args in tasks]
    pool = _Pool.executor
    if pool is None or _Pool.pid != os.getpid() or _Pool.threads != threads:
        if pool is not None and _Pool.pid == os.getpid():
            pool.shutdown(wait=False)
        pool = concurrent.futures.ThreadPoolExecutor(max_workers=threads, thread_name_prefix="compliant_ilc")
        _Pool.executor, _Pool.pid, _Pool.threads = pool, os.getpid(), threads
    return list(pool.map(lambda args: fn(*args), tasks))


def in_threads(fn, tasks, on_done=None) -> list:
    """``[fn(*args) for args in tasks]`` for a Python function whose work is mostly compiled (it
    releases the GIL there), on ``numba.get_num_threads()`` threads of their own.

    Not the pool of :func:`in_parallel`, which ``fn`` may call itself: a task waiting for its own
    pool's threads would wait for ever. The results come in the order of ``tasks``;
    ``on_done(count)`` is called in the caller's thread as each task ends. The first error is
    raised once the running tasks end (those not started are cancelled), and so is an interrupt
    of the caller. In a worker of a local pool (:func:`compliant_ilc._limits.share_cores`), whose
    cores the other workers keep busy, the tasks run one after the other.
    """
    threads = 1 if cores_shared() else min(nb.get_num_threads(), len(tasks))
    if threads <= 1:
        out = []
        for args in tasks:
            out.append(fn(*args))
            if on_done is not None:
                on_done(len(out))
        return out
    ex = concurrent.futures.ThreadPoolExecutor(max_workers=threads, thread_name_prefix="compliant_ilc-task")
    try:
        futures = [ex.submit(fn, *args) for args in tasks]
        for count, f in enumerate(concurrent.futures.as_completed(futures), start=1):
            f.result()
            if on_done is not None:
                on_done(count)
        return [f.result() for f in futures]
    finally:
        ex.shutdown(wait=True, cancel_futures=True)
