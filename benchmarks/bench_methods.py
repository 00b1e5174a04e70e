"""Learning laws compared: the paper's (eqs. 7-8, Theorem 2) and norm-optimal ILC, on two outputs.

Run ``python benchmarks/bench_methods.py`` (``--quick`` for a short run). It prints markdown
tables:

1. Both methods on the 2-DoF paper arm (``ArmParams.paper(2)``, exact model, zero initial
   guess, t_f = 5 s plus a 2 s hold, dt = 1 ms) with the tip output y = q1 + q2 (eq. 37,
   non-minimum phase at the upright) and the minimum-phase output y = q1 + 0.5 q2. Columns:
   iterations to an RMS of 1e-3 rad over [0, t_f], final RMS, the largest |u|, the feedback's
   share of the input in the last trial (``LearningResult.fb_share``), Proposition 1's
   stiffness change (max over the last trial of |S d tau_fb/dq|, central differences of the
   feedback law at the recorded states), the state error at the end, the continuation's
   settle error, the setup time (feedback design and the warm start on the model) and the
   time per iteration (a trial plus an update). The norm-optimal method is also run without
   its warm start, learning from u = 0 on the plant's trials alone. A first table gives the
   best-of-3 cost of one trial and of one norm-optimal update, 2-DoF and 3-DoF.
2. The tip output of the 3-DoF arm (``ArmParams.paper(3)``) with the norm-optimal method.
3. The uncertainty study: the tip swing-up of the 2-DoF arm with every nominal parameter
   perturbed by up to +-25% (``uncertainty=0.25``, seeds 0..49), 15 iterations each: the
   fraction that reaches 1e-2 rad (and 1e-3 rad), iterations needed, final errors, failures.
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

# The matrices here are small; on a loaded 2-core machine OpenBLAS's threads slow them down
# many times over, so BLAS runs single-threaded unless the caller says otherwise.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from compliant_ilc.analysis import stiffness_change  # noqa: E402
from compliant_ilc.ilc.phases import swing_up  # noqa: E402
from compliant_ilc.system.feedback import (
    Feedback,  # noqa: E402
    paper_feedback,  # noqa: E402
)

TF, HOLD = 5.0, 2.0
FB_GAINS = (200.0, 40.0, 1.0)
MP = (1.0, 0.5)


def _feedback(res) -> Feedback | None:
    """The feedback a run used, rebuilt from its configuration."""
    cfg = res.config
    if cfg.get("method") == "norm-optimal":
        d = cfg["norm_optimal"]["feedback"]
        return None if d is None else Feedback(**d)
    return paper_feedback(tuple(cfg["fb_gains"]), mode=cfg["mode"], scale=cfg["fb_scale"])


def _stiffness(res) -> float:
    """Proposition 1 along the last trial [N m/rad]."""
    if not res.rms.size or not res.last.ok:
        return math.nan
    fb = _feedback(res)
    if fb is None:
        return 0.0
    return float(
        stiffness_change(
            res.plant,
            [res.last],
            nominal=res.nominal,
            output=res.C,
            reference=res.yd[: res.last.t.size],
            feedback=fb,
            max_samples=700,
        ).max
    )


def _fmt(x, spec=".2e"):
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "-"
    return format(x, spec)


def run_case(dofs, output, method, iterations, **kw):
    """One learning run; returns (result or the ValueError it raised, wall time [s])."""
    t0 = time.perf_counter()
    try:
        res = swing_up(
            dofs, output=output, method=method, tf=TF, hold=HOLD, iterations=iterations, fb_gains=FB_GAINS, **kw
        )
    except ValueError as exc:
        res = exc
    return res, time.perf_counter() - t0


def row(label, res, wall):
    if isinstance(res, Exception):
        return "| " + " | ".join([label, "error"] + ["-"] * 8 + [_fmt(wall, ".2f"), "-"]) + " |"
    it = res.iterations_to(1e-3)
    setup = wall - res.elapsed
    n = max(res.iterations, 1)
    if res.rms.size:
        cells = [
            label,
            str(it) if it else f"> {res.iterations}" if not res.diverged else "diverged",
            _fmt(float(res.rms[-1])),
            _fmt(float(np.max(res.max_u)), ".3g"),
            _fmt(float(res.fb_share[-1]), ".3f"),
            _fmt(_stiffness(res), ".3g"),
            _fmt(res.upright_error),
            _fmt(res.velocity_error),
            _fmt(res.settle_error),
            _fmt(setup, ".2f"),
            _fmt(res.elapsed / n, ".3f"),
        ]
    else:
        cells = [label, "diverged", "-", "-", "-", "-", "-", "-", "-", _fmt(setup, ".2f"), "-"]
    return "| " + " | ".join(cells) + " |"


HEAD = (
    "| run | iters to 1e-3 | final RMS [rad] | max abs u [N m] | fb share | stiffness change [N m/rad] | "
    "end abs(q - q_up) | end abs(qd) | settle error | setup [s] | s / iteration |"
)
RULE = "|" + "|".join(["---"] * (HEAD.count("|") - 1)) + "|"


def comparison(iterations: int) -> list[str]:
    lines = ["## 2-DoF paper arm, exact model, zero initial guess", "", HEAD, RULE]
    notes = []
    cases = [
        ("paper, tip", 2, "tip", "paper", {}),
        ("norm-optimal, tip", 2, "tip", "norm-optimal", {}),
        ("norm-optimal, tip, no warm start", 2, "tip", "norm-optimal", dict(warm_start=0)),
        ("paper, y = q1 + 0.5 q2", 2, MP, "paper", {}),
        ("norm-optimal, y = q1 + 0.5 q2", 2, MP, "norm-optimal", {}),
        ("norm-optimal, y = q1 + 0.5 q2, no warm start", 2, MP, "norm-optimal", dict(warm_start=0)),
    ]
    for label, dofs, out, method, kw in cases:
        res, wall = run_case(dofs, out, method, iterations, **kw)
        lines.append(row(label, res, wall))
        if isinstance(res, Exception):
            notes.append(f"- {label}: {res}.")
        elif res.diverged:
            notes.append(f"- {label}: {res.stop_reason}.")
        print(f"  done: {label}", file=sys.stderr, flush=True)
    return lines + ([""] + notes if notes else [])


def three_dof(iterations: int, seeds=(1, 2, 3)) -> list[str]:
    lines = ["## 3-DoF paper arm, tip output", "", HEAD, RULE]
    notes = []
    cases = [
        ("paper, exact model", "paper", {}, iterations),
        ("norm-optimal, exact model", "norm-optimal", {}, iterations),
        ("norm-optimal, exact model, no warm start", "norm-optimal", dict(warm_start=0), 30),
    ]
    cases += [
        (f"norm-optimal, +-25% model, seed {s}", "norm-optimal", dict(uncertainty=0.25, seed=s), iterations)
        for s in seeds
    ]
    for label, method, kw, its in cases:
        res, wall = run_case(3, "tip", method, its, **kw)
        lines.append(row(label, res, wall))
        if isinstance(res, Exception):
            notes.append(f"- {label}: {res}.")
        elif res.diverged:
            notes.append(f"- {label}: {res.stop_reason}.")
        elif method == "norm-optimal" and not kw:
            notes += [f"- {label}: {d}" for d in res.diagnostics if d.startswith(("Stabilizing", "Norm-optimal"))]
        print(f"  done: 3-DoF {label}", file=sys.stderr, flush=True)
    return lines + [""] + notes


def uncertainty_study(draws: int, iterations: int) -> list[str]:
    reach2, reach3, its, its3, final, up, vel, settle, walls, fails = [], [], [], [], [], [], [], [], [], []
    for s in range(draws):
        res, wall = run_case(2, "tip", "norm-optimal", iterations, uncertainty=0.25, seed=s)
        walls.append(wall)
        if isinstance(res, Exception):
            reach2.append(False)
            reach3.append(False)
            fails.append(f"- seed {s}: {res}")
            continue
        i2 = res.iterations_to(1e-2)
        reach2.append(i2 is not None)
        reach3.append(res.iterations_to(1e-3) is not None)
        if i2 is not None:
            its.append(i2)
        i3 = res.iterations_to(1e-3)
        if i3 is not None:
            its3.append(i3)
        if res.rms.size:
            final.append(float(res.rms[-1]))
            up.append(res.upright_error)
            vel.append(res.velocity_error)
            settle.append(res.settle_error)
        if res.diverged or i2 is None:
            fails.append(
                f"- seed {s}: {res.stop_reason}; RMS per iteration "
                f"{np.array2string(res.rms, precision=2, max_line_width=200)}"
            )
        print(
            f"  seed {s}: to 1e-2 in {i2}, final RMS {_fmt(final[-1] if final else math.nan)}, {wall:.1f} s",
            file=sys.stderr,
            flush=True,
        )
    f = np.asarray(final)
    st = [x for x in settle if math.isfinite(x)]
    q = lambda a, p: _fmt(float(np.percentile(a, p))) if len(a) else "-"  # noqa: E731
    lines = [
        f"## Uncertainty study: 2-DoF tip output, +-25% nominal model, {draws} seeded draws, {iterations} iterations",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| reach RMS <= 1e-2 rad within {iterations} | {sum(reach2)}/{draws} ({100 * np.mean(reach2):.0f}%) |",
        f"| reach RMS <= 1e-3 rad within {iterations} | {sum(reach3)}/{draws} ({100 * np.mean(reach3):.0f}%) |",
        f"| iterations to 1e-2: median / max | {np.median(its) if its else '-'} / {max(its) if its else '-'} |",
        f"| iterations to 1e-3: median / max | {np.median(its3) if its3 else '-'} / {max(its3) if its3 else '-'} |",
        f"| final RMS [rad]: median / 90th pct / max | {q(f, 50)} / {q(f, 90)} / {q(f, 100)} |",
        f"| end max abs(q - q_up) [rad]: median / max | {q(up, 50)} / {q(up, 100)} |",
        f"| end max abs(qd) [rad/s]: median / max | {q(vel, 50)} / {q(vel, 100)} |",
        f"| settle error [rad]: median / max | {q(st, 50)} / {q(st, 100)}"
        + (f" ({len(settle) - len(st)} runs without a continuation)" if len(st) < len(settle) else "")
        + " |",
        f"| wall time per run [s]: median | {np.median(walls):.1f} |",
    ]
    return lines + ([""] + fails if fails else [])


def timing(repeats: int = 3) -> list[str]:
    """Best-of-``repeats`` cost of one trial and of one norm-optimal update (tip output, exact model)."""
    from compliant_ilc import ArmParams, Problem, get_method, method_options
    from compliant_ilc.simulate.trial import simulate
    from compliant_ilc.system.reference import MinimumJerk

    lines = [
        f"## Time per iteration (best of {repeats}; t_f = 5 s + 2 s hold at 1 kHz)",
        "",
        "| arm | spline coefficients | trial [s] | update [s] | of which linearization [s] |",
        "|---|---|---|---|---|",
    ]
    for dofs in (2, 3):
        arm = ArmParams.paper(dofs)
        C = np.ones((1, dofs))
        ref = MinimumJerk(tf=TF, hold=HOLD)
        t = np.arange(int(round((TF + HOLD) * 1000)) + 1) * 1e-3
        yd = ref(t, 2)
        setup = get_method("norm-optimal").build(
            Problem(nominal=arm, C=C, yd=yd, dt=1e-3, tf=TF, u0=np.zeros((t.size, 1)), fb_gains=FB_GAINS),
            method_options("norm-optimal", warm_start=0),
        )
        lr, fb = setup.learner, setup.feedback
        best = dict(trial=math.inf, update=math.inf, lin=math.inf)
        for _ in range(repeats):
            t0 = time.perf_counter()
            tr = simulate(arm, lr.feedforward(), dt=1e-3, output=C, reference=yd, feedback=fb)
            best["trial"] = min(best["trial"], time.perf_counter() - t0)
            lr._restart_steps()
            t0 = time.perf_counter()
            lr.update(tr)
            best["update"] = min(best["update"], time.perf_counter() - t0)
            q, qd, Z = lr._measured(tr.record)
            t0 = time.perf_counter()
            lr._loop.linearize(q, qd, Z, tr.u_ff, lr._yd_fb)
            best["lin"] = min(best["lin"], time.perf_counter() - t0)
        lines.append(
            f"| {dofs}-DoF | {lr.n_coefficients} | {best['trial']:.3f} | {best['update']:.3f} | {best['lin']:.3f} |"
        )
    return lines


def main(argv=None):
    # the paper's law on the tip output is run on purpose; its assumption warning is the table's row
    warnings.filterwarnings("ignore", message=".*non-minimum phase.*")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer iterations and draws (smoke run)")
    ap.add_argument("--draws", type=int, default=None, help="number of seeded draws of the uncertainty study")
    ap.add_argument("--skip-3dof", action="store_true", help="leave out the 3-DoF runs")
    args = ap.parse_args(argv)
    quick = args.quick
    iters = 6 if quick else 15
    draws = args.draws if args.draws is not None else (3 if quick else 50)
    print(
        f"# Learning laws compared ({datetime.date.today()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores{', --quick' if quick else ''})"
    )
    print()
    print("\n".join(timing()), flush=True)
    print()
    out = comparison(iters)
    print("\n".join(out), flush=True)
    print()
    if not args.skip_3dof and not quick:
        print("\n".join(three_dof(15)), flush=True)
        print()
    if draws > 0:
        print("\n".join(uncertainty_study(draws, 8 if quick else 15)), flush=True)


if __name__ == "__main__":
    main()
