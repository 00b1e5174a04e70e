"""Throughput of a campaign on the local pool: wall time against the sum of its single-run times.

Runs a campaign (default: the robustness study's deterministic and stochastic cases, two
methods, two draws) on ``--jobs`` worker processes and prints

    ratio = wall time / (sum of the single-run times / workers)

where a single-run time is the ``elapsed`` of its row (measured in the worker around its one
``swing_up``). A ratio near 1 means the pool adds no overhead beyond the runs themselves; the
target is <= 1.3. The first run of each worker loads the compiled kernels from the cache (run
any swing-up once before, so that nothing compiles inside the timed campaign).

Run: ``python benchmarks/bench_campaign.py [--methods paper,p-type] [--draws 2] [--jobs 2] [--cases N]``.
Not a test.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time

import _figures

import compliant_ilc as ci
from compliant_ilc.experiments.studies import Study


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default="paper,p-type")
    ap.add_argument("--draws", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--study", default="robustness")
    ap.add_argument("--cases", type=int, default=None, help="only the study's first N cases (default all)")
    _figures.add_option(ap)
    args = ap.parse_args()
    methods = args.methods.split(",")
    base = ci.get_study(args.study)
    cases = base.cases if args.cases is None else base.cases[: args.cases]
    study = Study(base.name, cases, methods=tuple(methods), draws=args.draws, settings=base.settings)
    # compile or load the kernels in this process first (the workers then load them from the cache)
    ci.swing_up(2, iterations=1, tf=0.5, settle=0.0)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        res = ci.run_campaign(study, out=out, jobs=args.jobs, quiet=True, plots=False)
        wall = time.perf_counter() - t0
    single = sum(r["elapsed"] for r in res.rows)
    workers = max(1, res.workers)
    ideal = single / workers
    machine = platform.processor() or platform.machine()
    print(f"machine: {machine}, {os.cpu_count()} cores, Python {platform.python_version()}")
    what = f"{args.study} ({len(cases)} cases), methods {', '.join(methods)}, {args.draws} draws"
    print(f"campaign: {what}: {len(res.rows)} runs, {workers} workers")
    print(f"sum of single-run times {single:.1f} s; / workers {ideal:.1f} s; wall {wall:.1f} s")
    print(f"ratio wall / (sum / workers) = {wall / ideal:.3f}  (target <= 1.3)")
    fig = _figures.figure(
        f"campaign, {what}: {len(res.rows)} runs on {workers} workers", wall, "its runs' time / workers", ideal
    )
    _figures.write(args.json, "bench_campaign.py", [fig])


if __name__ == "__main__":
    main()
