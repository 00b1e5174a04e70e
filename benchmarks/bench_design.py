"""Cost of the output design (``design_output``) for the 2-DoF and 3-DoF paper arms.

Usage::

    python benchmarks/bench_design.py            # best of 5
    python benchmarks/bench_design.py --repeats 3

Each time is the best of ``--repeats`` calls after a warm-up call (the first run on a machine
also compiles the kernels, or loads them from numba's cache). The design searches the output
weights of ``ArmParams.paper(n)`` with its default grid (601 points of alpha for n = 2, a
60 x 60 grid and Nelder-Mead for n = 3); it is meant to take well under 2 s.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

# The matrices are small; on a loaded 2-core machine OpenBLAS's threads slow them down many
# times over, so BLAS runs single-threaded unless the caller says otherwise.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from compliant_ilc import ArmParams  # noqa: E402
from compliant_ilc.analysis import design_output  # noqa: E402


def best_time(fn, repeats: int) -> float:
    fn()  # warm-up: compiles or loads the cache
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    print("| arm | design_output [s] | weights | margin [1/s] |")
    print("|---|---|---|---|")
    for n in (2, 3):
        arm = ArmParams.paper(n)
        t = best_time(lambda arm=arm: design_output(arm), args.repeats)
        od = design_output(arm)
        w = ", ".join(f"{c:.4g}" for c in od.weights)
        print(f"| paper({n}) | {t:.3f} | ({w}) | {od.margin:.3g} |")
    print()
    print(f"machine: {platform.platform()}, {os.cpu_count()} logical CPUs")
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}"
    )


if __name__ == "__main__":
    main()
