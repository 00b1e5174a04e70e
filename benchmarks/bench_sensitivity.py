"""Cost of one norm-optimal update against one compiled closed-loop trial of the same horizon.

Usage::

    python benchmarks/bench_sensitivity.py            # 2-DoF and 3-DoF, best of 7
    python benchmarks/bench_sensitivity.py --quick    # 2-DoF, best of 3
    python benchmarks/bench_sensitivity.py --repeats 15 --dofs 2

The setup is that of ``bench_methods.py``'s timing table: the paper arm
(``ArmParams.paper(n)``), tip output, ``MinimumJerk(tf=5, hold=2)`` at 1 kHz (7001 samples),
the registered ``"norm-optimal"`` law with ``warm_start=0`` and its designed stabilizing feedback. Timed in the
same process, each the best of ``--repeats`` after a warm-up call (the first run on a machine
also compiles the kernels, or loads them from numba's cache):

1. one compiled trial: ``compliant_ilc.simulate.kernels.run_trial`` alone, without the
   Python-side preparation of ``simulate`` (and ``simulate`` itself, for reference);
2. one linearization of the sampled closed loop along the trial (``SampledLoop.linearize``:
   central differences of the closed-loop sample, F_k and G_k for every k), on numba's threads
   and on one thread;
3. the lifted normal equations (``ilc.lifted._lifted``: H = J^T J and g = J^T r);
4. the trust-region step (``ilc.lifted._trust_step`` through ``NormOptimalLearner._solve``, refined
   by the least-squares residual), and the refinement alone (``NormOptimalLearner._refined``);
5. one whole ``NormOptimalLearner.update`` (objective, linearization, normal equations, step).

Every time is also printed as a multiple of the compiled trial.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import sys
import time
import warnings

# The matrices are small; on a loaded 2-core machine OpenBLAS's threads slow them down many
# times over, so BLAS runs single-threaded unless the caller says otherwise.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import _figures  # noqa: E402
import numba as nb  # noqa: E402
import numpy as np  # noqa: E402

from compliant_ilc import ArmParams, Problem, get_method, method_options  # noqa: E402
from compliant_ilc.ilc.lifted import _lifted  # noqa: E402
from compliant_ilc.model.kernels import pack  # noqa: E402
from compliant_ilc.simulate import kernels as _k  # noqa: E402
from compliant_ilc.simulate.trial import kernel_arguments, simulate, trial_setup  # noqa: E402
from compliant_ilc.system.reference import MinimumJerk  # noqa: E402

TF, HOLD, DT = 5.0, 2.0, 1e-3
FB_GAINS = (200.0, 40.0, 1.0)


def best_time(fn, repeats: int) -> float:
    fn()  # warm-up: compiles or loads the cache
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def machine() -> list[str]:
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    try:
        layer = nb.threading_layer()
    except ValueError:  # no parallel function has run yet
        layer = "not yet chosen"
    return [
        f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} logical CPUs ({usable} usable)",
        f"python {platform.python_version()}, numpy {np.__version__}, numba {nb.__version__} "
        f"({nb.get_num_threads()} threads, layer {layer}), OPENBLAS_NUM_THREADS="
        f"{os.environ.get('OPENBLAS_NUM_THREADS')}",
    ]


def case(dofs: int, repeats: int) -> list[tuple[str, float]]:
    arm = ArmParams.paper(dofs)
    C = np.ones((1, dofs))
    t = np.arange(int(round((TF + HOLD) / DT)) + 1) * DT
    yd = MinimumJerk(tf=TF, hold=HOLD)(t, 2)
    setup = get_method("norm-optimal").build(
        Problem(nominal=arm, C=C, yd=yd, dt=DT, tf=TF, u0=np.zeros((t.size, 1)), fb_gains=FB_GAINS),
        method_options("norm-optimal", warm_start=0, refine=False),
    )
    lr, fb = setup.learner, setup.feedback
    uff = lr.feedforward()
    tr = simulate(arm, uff, dt=DT, output=C, reference=yd, feedback=fb)
    if not tr.ok:
        raise RuntimeError(f"the benchmark's trial did not complete: {tr.message}")
    # the compiled trial alone
    K, n, m = uff.shape[0], arm.n, arm.m
    ts = trial_setup(arm, K, dt=DT, output=C, reference=yd, feedback=fb, q0=None, qd0=None, qmax=100.0, qdmax=1000.0)
    uff_c = np.ascontiguousarray(uff, dtype=float)
    args = kernel_arguments(pack(arm), pack(arm), ts, uff_c, np.zeros((K, n)), np.zeros((K, m)))
    rows = [
        ("compiled trial (run_trial)", best_time(lambda: _k.run_trial(*args), repeats)),
        (
            "simulate (with its Python-side preparation)",
            best_time(lambda: simulate(arm, uff, dt=DT, output=C, reference=yd, feedback=fb), repeats),
        ),
    ]
    q, qd, Z = lr._measured(tr.record)
    lin = lambda: lr._loop.linearize(q, qd, Z, tr.u_ff, lr._yd_fb, h=lr.options.fd_step)  # noqa: E731
    threads = nb.get_num_threads()
    rows.append((f"linearization, {threads} threads", best_time(lin, repeats)))
    nb.set_num_threads(1)
    try:
        rows.append(("linearization, 1 thread", best_time(lin, repeats)))
    finally:
        nb.set_num_threads(threads)
    F, G = lin()
    nt = lr.n_coefficients
    _, (wq, ws, wv) = lr._residual(q, qd)
    e = np.ascontiguousarray(lr.yd[:, 0, :] - q @ lr.C.T)
    dq = np.ascontiguousarray(q - arm.upright()[None, :])
    qdc = np.ascontiguousarray(qd)
    H, g, store = np.empty((nt, nt)), np.empty(nt), np.empty((0, 2 * n, nt))
    rows.append(
        (
            f"lifted normal equations ({nt} coefficients)",
            best_time(
                lambda: _lifted(F, G, lr._bidx, lr._bval, lr.nbasis, lr.C, wq, ws, wv, e, dq, qdc, H, g, store), repeats
            ),
        )
    )
    base = lr._linear_model(tr)
    rows.append(("trust-region step, refined", best_time(lambda: lr._solve(base, lr.options.radius), repeats)))
    theta = lr._solve(base, lr.options.radius)[0]
    rows.append(("the refinement alone (two steps)", best_time(lambda: lr._refined(base, theta, 0.0), repeats)))

    def update():
        lr._restart_steps()  # every call is a first update: objective, linear model, step
        lr.update(tr)

    rows.append(("whole update (NormOptimalLearner.update, refine=False)", best_time(update, repeats)))
    # with a model refit before the update (refine=True; "auto" refits after a trial above 1e-3 rad)
    lr = (
        get_method("norm-optimal")
        .build(
            Problem(nominal=arm, C=C, yd=yd, dt=DT, tf=TF, u0=np.zeros((t.size, 1)), fb_gains=FB_GAINS),
            method_options("norm-optimal", warm_start=0, refine=True),
        )
        .learner
    )
    rows.append(("whole update with a model refit (refine=True)", best_time(update, repeats)))
    return rows


def main(argv=None):
    warnings.filterwarnings("ignore", message=".*non-minimum phase.*")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="2-DoF only, best of 3")
    ap.add_argument("--repeats", type=int, default=None, help="repeats per timing (default 7, 3 with --quick)")
    ap.add_argument("--dofs", type=int, nargs="+", default=None, help="arms to time (default 2 3)")
    _figures.add_option(ap)
    a = ap.parse_args(argv)
    repeats = a.repeats or (3 if a.quick else 7)
    dofs = a.dofs or ([2] if a.quick else [2, 3])
    print(f"# compliant-ilc: norm-optimal update against one compiled trial ({datetime.date.today()})")
    print()
    figs = []
    for d in dofs:
        rows = case(d, repeats)
        trial = rows[0][1]
        against = f"one compiled trial of the same horizon ({d}-DoF)"
        for name, sec in rows[-2:]:  # the whole update without and with a model refit
            what = f"one norm-optimal update, {d}-DoF tip, {TF:g} s + {HOLD:g} s hold: {name}"
            figs.append(_figures.figure(what, sec, against, trial))
        print(
            f"## {d}-DoF paper arm, tip output, t_f = {TF:g} s + {HOLD:g} s hold at {1 / DT:g} Hz (best of {repeats})"
        )
        print()
        print("| step | time [ms] | x compiled trial |")
        print("|---|---|---|")
        for name, sec in rows:
            print(f"| {name} | {sec * 1e3:.3f} | {sec / trial:.1f} |")
        print(flush=True)
    print("\n".join(machine()))
    _figures.write(a.json, "bench_sensitivity.py", figs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
