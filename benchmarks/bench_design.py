"""Cost of the output design (``design_output``) for the paper arms, and of a testbed row's design phase.

Usage::

    python benchmarks/bench_design.py            # best of 5
    python benchmarks/bench_design.py --repeats 3
    python benchmarks/bench_design.py --no-row   # the output design only
    python benchmarks/bench_design.py --no-row --delay-row   # and the 40 ms delay run's design phase

Each time is the best of ``--repeats`` calls after a warm-up call (the first run on a machine
also compiles the kernels, or loads them from numba's cache). The design searches the output
weights of ``ArmParams.paper(n)`` with its default grid (601 points of alpha for n = 2, a
60 x 60 grid and Nelder-Mead for n = 3); it is meant to take well under 2 s.

``--delay-row`` adds the design phase of the robustness campaign's run at a 40 ms measurement
delay (the paper's law, draw 0), whose linearization holds 87 states, most of them the delay line.

The row is the design phase (``compliant_ilc.ilc.phases.design_run``) of Table I's first
emulated experiment (qbMove at 20 deg, 0.25 kg, t_f = 5 s, the testbed laboratory, the
linear-spring nominal model) in the configuration with the designed output and the paper's law:
the feedback designed for each output weight and the learning check among them and the row's
feedforward gains 50,20,0.5 with their position and velocity weights scaled (``ff_choices``), as
the reproduction runs it. It is timed once, after one untimed call, each designing anew (the
designs a process keeps are forgotten before each call).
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

import _figures  # noqa: E402
import numpy as np  # noqa: E402

from compliant_ilc import ArmParams, SwingUpSpec  # noqa: E402
from compliant_ilc.analysis import design_output  # noqa: E402
from compliant_ilc.ilc.defaults import ff_choices  # noqa: E402
from compliant_ilc.ilc.designed import clear_design_cache  # noqa: E402
from compliant_ilc.ilc.phases import design_run  # noqa: E402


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
    ap.add_argument("--no-row", action="store_true", help="leave out the testbed row's design phase")
    ap.add_argument(
        "--delay-row",
        action="store_true",
        help="also the design phase of the robustness campaign's 40 ms delay run (paper's law), about a minute",
    )
    _figures.add_option(ap)
    args = ap.parse_args(argv)
    figs = []
    print("| arm | design_output [s] | weights | margin [1/s] |")
    print("|---|---|---|---|")
    for n in (2, 3):
        arm = ArmParams.paper(n)
        t = best_time(lambda arm=arm: design_output(arm), args.repeats)
        od = design_output(arm)
        w = ", ".join(f"{c:.4g}" for c in od.weights)
        print(f"| paper({n}) | {t:.3f} | ({w}) | {od.margin:.3g} |")
        figs.append(_figures.figure(f"output design, {n}-DoF paper arm (`design_output`)", t))
    if not args.no_row:
        spec = SwingUpSpec.from_keywords(
            ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(20.0), payload=0.25),
            nominal="linear-springs",
            lab="testbed",
            noise=0.002,
            tf=5.0,
            initial_guess="reference",
            output="auto",
            method="paper",
            ff_gains=ff_choices((50, 20, 0.5)),
        )

        def fresh_design():
            clear_design_cache()  # a design kept from the warm-up call would be returned at once
            return design_run(spec)

        t = best_time(fresh_design, 1)
        print(f"\ndesign phase of the testbed row (designed feedback per output weight, learning check): {t:.1f} s")
        figs.append(_figures.figure("design phase of a testbed row: feedback design and learning check", t))
    if args.delay_row:
        from compliant_ilc.experiments.campaign import CampaignRun
        from compliant_ilc.experiments.studies import robustness

        study = robustness()
        case = next(c for c in study.cases if c.name == "delay-40ms")
        delayed = CampaignRun("paper", study.output_of("paper"), case, 0, study.run_settings()).spec()

        def fresh_delay_design():
            clear_design_cache()
            return design_run(delayed)

        t = best_time(fresh_delay_design, 1)
        print(f"design phase of the campaign's 40 ms delay run (87 states in the linearization): {t:.1f} s")
        figs.append(_figures.figure("design phase of the robustness campaign's 40 ms delay run", t))
    print()
    print(f"machine: {platform.platform()}, {os.cpu_count()} logical CPUs")
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}"
    )
    _figures.write(args.json, "bench_design.py", figs)


if __name__ == "__main__":
    main()
