"""Identification and model-refining norm-optimal ILC, measured.

Run ``python benchmarks/bench_identify.py --part PART`` with PART one of:

- ``ident``: the paper's arm (``--dofs``, default 2) is the plant; the nominal model is a +-25%
  draw (``ArmParams.perturbed``, seed s); three 6 s recordings of designed multisines
  (``design_excitation`` on the nominal, max angle 0.8 rad, phase seeds 0, 1, 2) with encoder
  noise sigma = 0.002 rad; ``identify`` from the nominal. Printed per seed: the prediction error
  (RMS of the open-loop simulation against the plant's noise-free angles) on a held-out
  multisine (phase seed 10) of the identified model and of the nominal, their ratio, the time.
- ``study3``: 3-DoF paper arm, tip output, norm-optimal, +-25% nominal
  (``swing_up(..., uncertainty=0.25, seed=s)``), 15 iterations, t_f = 5 s + 2 s hold: per seed
  whether the RMS reaches 1e-2 rad and the run ends upright (``swung_up()``), with
  ``--refine`` auto (default), on or off.
- ``study2``: the same on the 2-DoF arm: iterations to 1e-3 rad with and without refinement.
- ``shoot``: the fits' shootings, 468 segments of 501 samples of the 2-DoF paper arm (a
  Jacobian's batch of a refit with 36 segments), random held inputs and initial states, on one
  thread: the open-loop kernel (``simulate._open_loop.run_open_loop``, what the fits run) side by
  side with the closed-loop batch without feedback (``run_batch``, what they ran before, with its
  records and set-up); the cost per sample of each, their ratio, and whether the angles are the
  same bit for bit.
- ``qbmove``: the emulated experiments' plants (qbMove Advanced, presets 16 and 20 degrees,
  payloads 0.25 and 0.35 kg): three designed 6 s recordings with encoder noise 0.002 rad,
  ``identify`` from a qbMove model with the paper's masses and a preset of 18 degrees; the
  fitted presets.

Each line is printed as soon as it is measured (``--seeds a:b`` picks the seeds).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import compliant_ilc as ci  # noqa: E402
from compliant_ilc.analysis.design.excitation import design_excitation  # noqa: E402
from compliant_ilc.analysis.identification import identify, prediction_error  # noqa: E402

NOISE = 0.002


def _recordings(plant, nominal, seeds=(0, 1, 2), max_angle=0.8, noise=NOISE):
    out = []
    for s in seeds:
        ex = design_excitation(nominal, duration=6.0, max_angle=max_angle, seed=s)
        out.append(ci.simulate(plant, ex.u, dt=1e-3, noise=noise, seed=100 + s).record)
    return out


def part_ident(seeds, dofs):
    print("| seed | nominal error [rad] | identified error [rad] | ratio | residual [rad] | time [s] |")
    print("|---|---|---|---|---|---|")
    plant = ci.ArmParams.paper(dofs)
    ratios = []
    for s in seeds:
        nominal = plant.perturbed(np.random.default_rng(s), 0.25)
        recs = _recordings(plant, nominal)
        t0 = time.perf_counter()
        res = identify(nominal, recs)
        wall = time.perf_counter() - t0
        ho = ci.simulate(plant, design_excitation(nominal, duration=6.0, max_angle=0.8, seed=10).u, dt=1e-3)
        e0 = prediction_error(nominal, ho.record, truth=ho.q)
        e1 = prediction_error(res.arm, ho.record, truth=ho.q)
        ratios.append(e1 / e0)
        print(f"| {s} | {e0:.3g} | {e1:.3g} | {e1 / e0:.2%} | {res.residual_rms:.3g} | {wall:.1f} |", flush=True)
    print(f"\nlargest ratio {max(ratios):.2%} over {len(ratios)} seeds")


def _swing(dofs, seed, refine):
    t0 = time.perf_counter()
    try:
        res = ci.swing_up(
            dofs,
            output="tip",
            method="norm-optimal",
            iterations=15,
            uncertainty=0.25,
            seed=seed,
            hold=2.0,
            refine=refine,
        )
    except ValueError as exc:
        return None, str(exc), time.perf_counter() - t0
    return res, "", time.perf_counter() - t0


def part_study(seeds, dofs, refine):
    ok = 0
    n = 0
    its = []
    print("| seed | refine | iters to 1e-2 | iters to 1e-3 | final RMS [rad] | swung up | refits kept | time [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for s in seeds:
        res, err, wall = _swing(dofs, s, refine)
        n += 1
        if res is None:
            print(f"| {s} | {refine} | error: {err} | | | no | | {wall:.1f} |", flush=True)
            continue
        i2, i3 = res.iterations_to(1e-2), res.iterations_to(1e-3)
        good = i2 is not None and res.swung_up()
        ok += good
        if i3 is not None:
            its.append(i3)
        kept = sum(bool(e["accepted"]) for e in res.model_estimates)
        print(
            f"| {s} | {refine} | {i2 or '-'} | {i3 or '-'} | {res.rms[-1]:.3g} | {'yes' if good else 'no'} | "
            f"{kept}/{len(res.model_estimates)} | {wall:.1f} |",
            flush=True,
        )
    med = f", median {np.median(its):g} iterations to 1e-3 rad ({len(its)} reached it)" if its else ""
    print(f"\n{ok}/{n} reach 1e-2 rad and end upright{med}")


def part_qbmove():
    from compliant_ilc.experiments.identified_presets import identification_section, preset_fits

    # recorded without a laboratory, then under the testbed (the reproduction's, its report section)
    for f in preset_fits(lab=None):
        deg = "/".join(f"{v:.2f}" for v in f["fitted_deg"])
        std = "/".join(f"{v:.2g}" for v in f["std_deg"])
        print(
            f"no laboratory: {f['payload']:g} kg, {f['theta_s_deg']:g} deg -> {deg} deg (std {std}), "
            f"residual {f['residual_rms']:.3g} rad, {f['seconds']:.1f} s"
        )
    fits = preset_fits(lab="testbed")
    print(identification_section(fits))
    print("fit times [s]: " + ", ".join(f"{f['seconds']:.1f}" for f in fits))


def part_shoot(repeats=5):
    import numba

    from compliant_ilc.analysis.identification._shooting import _shoot, _shoot_closed_loop

    numba.set_num_threads(1)
    arm = ci.ArmParams.paper(2)
    rng = np.random.default_rng(0)
    B, L, dt = 468, 501, 1e-3
    U = rng.normal(0.0, 1.0, (B, L, 1))
    X0 = rng.normal(0.0, 0.3, (B, 4))
    times = {}
    results = {}
    for name, fn in (("open-loop kernel", _shoot), ("closed-loop batch", _shoot_closed_loop)):
        results[name] = fn(arm, U, X0, dt)  # warm-up (compiles on an empty cache)
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn(arm, U, X0, dt)
            best = min(best, time.perf_counter() - t0)
        times[name] = best
    (Qa, da), (Qb, db, _) = results.values()
    same = bool(np.array_equal(da, db) and all(Qa[b, : da[b]].tobytes() == Qb[b, : db[b]].tobytes() for b in range(B)))
    print(f"{B} segments of {L} samples, 2-DoF paper arm, 1 thread, best of {repeats}:")
    for name, t in times.items():
        print(f"  {name:18s} {1e3 * t:8.1f} ms  {1e6 * t / (B * L):.3f} us/sample")
    ratio = times["closed-loop batch"] / times["open-loop kernel"]
    print(f"  closed-loop batch / open-loop kernel: {ratio:.2f}x; the same angles bit for bit: {same}")


def main(argv=None):
    warnings.filterwarnings("ignore")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=("ident", "study3", "study2", "qbmove", "shoot"), required=True)
    ap.add_argument("--seeds", default="0:5", help="a:b, the seeds a .. b-1")
    ap.add_argument("--dofs", type=int, default=2, help="links of the ident part")
    ap.add_argument("--refine", choices=("auto", "on", "off"), default="auto")
    args = ap.parse_args(argv)
    a, b = (int(x) for x in args.seeds.split(":"))
    seeds = range(a, b)
    refine = {"auto": "auto", "on": True, "off": False}[args.refine]
    print(
        f"# bench_identify --part {args.part} --seeds {args.seeds} ({time.strftime('%Y-%m-%d %H:%M')}, "
        f"{os.cpu_count()} cores)",
        file=sys.stderr,
    )
    if args.part == "ident":
        part_ident(seeds, args.dofs)
    elif args.part == "study3":
        part_study(seeds, 3, refine)
    elif args.part == "study2":
        part_study(seeds, 2, refine)
    elif args.part == "shoot":
        part_shoot()
    else:
        part_qbmove()


if __name__ == "__main__":
    main()
