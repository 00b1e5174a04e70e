"""The ``analyze``, ``reproduce``, ``campaign`` and ``identify`` commands."""

from __future__ import annotations

import argparse
import os

from ._common import (
    EPILOG,
    PROG,
    UsageError,
    _add_arm_options,
    _arm,
    _check_json,
    _check_json_flag,
    _float,
    _floats,
    _int,
    _output,
    _write_json_out,
)


def _analyze_parser(sub):
    p = sub.add_parser(
        "analyze",
        help="stability, zero dynamics and condition checks at the upright",
        description="Linearize at the upright and check the paper's assumptions (Sec. III).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_arm_options(p)
    p.add_argument("--output", type=_output, default="tip", help="tip, auto or comma-separated weights")
    p.add_argument("--fb-gains", type=_floats("--fb-gains", 3), default=(200.0, 40.0, 1.0))
    p.add_argument("--beta", type=_float("--beta"), default=2.0, help="stiffness-variation bound (Prop. 1)")
    p.add_argument("--design", action="store_true", help="also design an output and a feedback")
    p.add_argument("--json", default=None, help="write the JSON report here ('-': to stdout, the only output there)")
    p.set_defaults(func=_cmd_analyze)


def _cmd_analyze(args, out, err):
    from .. import analysis
    from .._limits import MAX_DOFS
    from ..ilc.loop import default_output

    json_path = _check_json(args.json)
    text = err if json_path == "-" else out
    if args.dofs > MAX_DOFS:
        raise UsageError(f"--dofs {args.dofs}: the analysis at the upright is limited to {MAX_DOFS} links")
    arm = _arm(args)
    output = args.output
    if not isinstance(output, str) and len(output) != arm.n:
        raise UsageError(f"--output needs {arm.n} weights (one per joint), got {len(output)}")
    if output == "auto":
        output = default_output(arm, fb_gains=args.fb_gains)
    rep = analysis.analyze(arm, output=output, fb_gains=args.fb_gains, design=args.design, beta=args.beta)
    text.write(rep.summary() + "\n")
    if json_path is not None:
        _write_json_out(json_path, rep.to_dict(), out)
        if json_path != "-":
            text.write(f"wrote {json_path}\n")
    return 0


# ----------------------------------------------------------------------------- reproduce
def _reproduce_parser(sub):
    p = sub.add_parser(
        "reproduce",
        help="re-run the simulations and emulated experiments of Sec. IV",
        description="Re-run Sec. IV of the paper and write REPRODUCTION.md with figures. Every "
        "finished scenario run is kept in DIR/runs/ at once; --resume reuses them.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", default=os.path.join("out", "reproduce"), help="output directory (locked while in use)")
    p.add_argument("--only", default=None, help="run only the scenarios whose name contains this")
    p.add_argument(
        "--jobs", type=_int("--jobs", 1), default=None, help="worker processes (default and at most: the usable cores)"
    )
    p.add_argument("--quick", action="store_true", help="a reduced version (fewer iterations and draws)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the scenario runs already finished in --out (same --quick and --only) and run the rest",
    )
    p.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    p.set_defaults(func=_cmd_reproduce)


def _cmd_reproduce(args, out, err):
    from .._files import check_directory
    from ..experiments import reproduce

    check_directory(args.out, "--out")
    from ..experiments.reproduce import ReproductionInterrupted

    try:
        rep = reproduce(
            args.out, only=args.only, jobs=args.jobs, quick=args.quick, stream=err, resume=args.resume, quiet=args.quiet
        )
    except ReproductionInterrupted as exc:
        err.write(
            f"{PROG}: interrupted; {exc.done} of {exc.total} scenario runs are kept in {args.out} "
            f"(continue with: {PROG} reproduce --resume --out {args.out}"
            + (" --quick" if args.quick else "")
            + (f" --only {args.only}" if args.only else "")
            + ")\n"
        )
        return 130
    out.write(f"wrote {rep}\n")
    return 0


# ----------------------------------------------------------------------------- campaign
def _campaign_parser(sub):
    p = sub.add_parser(
        "campaign",
        help="run methods x cases x draws of a robustness or gain study, locally or on a Dask cluster",
        description="Run every learning method on every case of a study (draws of the stochastic cases), "
        "one swing-up each. One row per finished run is written to OUT/runs.csv at once; "
        "OUT/scores.json holds the fraction swung up (final RMS <= 1e-2 rad, the whole state at the "
        "upright) per method and case category; figures beside them. Studies: robustness, gains, or a "
        "TOML file.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--study", default="robustness", help="robustness (default), gains, or a .toml study file")
    p.add_argument(
        "--methods", default=None, help="comma-separated registered methods (default: the study's; see swingup --help)"
    )
    p.add_argument("--draws", type=_int("--draws", 1), default=None, help="draws of each stochastic case")
    p.add_argument(
        "--jobs", type=_int("--jobs", 1), default=None, help="local worker processes (default and at most: the cores)"
    )
    p.add_argument("--out", default=os.path.join("out", "campaign"), help="output directory (locked while in use)")
    p.add_argument("--resume", action="store_true", help="keep the rows already in OUT/runs.csv and run the rest")
    p.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="run on the Dask scheduler at ADDRESS (tcp://host:8786)"
    )
    p.add_argument("--no-plots", action="store_true", help="do not write figures")
    p.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    p.set_defaults(func=_cmd_campaign)


def _cmd_campaign(args, out, err):
    from .._files import check_directory
    from ..experiments.campaign import CampaignInterrupted, SchedulerLost, run_campaign
    from ..ilc import method_names

    methods = None
    if args.methods is not None:
        names = [m.strip() for m in args.methods.split(",")]
        if "" in names and any(names):
            raise UsageError(f"--methods: an empty name in {args.methods!r} (comma-separated names, no empty ones)")
        methods = [m for m in names if m]
        known = method_names()
        bad = [m for m in methods if m not in known]
        if bad or not methods:
            raise UsageError(
                f"--methods: unknown method {', '.join(map(repr, bad)) or '(none)'}; known: {', '.join(known)}"
            )
    check_directory(args.out, "--out")
    try:
        res = run_campaign(
            args.study,
            out=args.out,
            methods=methods,
            draws=args.draws,
            jobs=args.jobs,
            resume=args.resume,
            scheduler=args.scheduler,
            stream=err,
            quiet=args.quiet,
            plots=not args.no_plots,
        )
    except CampaignInterrupted as exc:
        err.write(
            f"{PROG}: interrupted; {exc.done} of {exc.total} runs are kept in {exc.out}/runs.csv "
            f"(continue with: {PROG} campaign --resume --out {exc.out} and the same --study, --methods, --draws)\n"
        )
        return 130
    except SchedulerLost as exc:
        err.write(
            f"{PROG}: {exc}; the finished runs are kept in {exc.out}/runs.csv (continue with: {PROG} campaign "
            f"--resume --out {exc.out} and the same --study, --methods, --draws, --scheduler)\n"
        )
        return 1
    out.write(res.summary() + "\n")
    out.write(f"wrote {os.path.join(res.out, 'runs.csv')}, scores.json ({res.elapsed:.1f} s)\n")
    return 0


# ----------------------------------------------------------------------------- identify
def _identify_parser(sub):
    p = sub.add_parser(
        "identify",
        help="fit the arm's physical parameters to recorded trials",
        description="Fit the identifiable parameters of the arm (centres of mass, inertias, lengths but "
        "the last, damping, stiffness or qbMove presets; the masses are kept) to robot logs by output "
        "error with multiple shooting, and write them with their standard deviations as JSON. Logs: "
        "one trial per file, .npz with arrays t (K,) [s], q (K, n) [rad], u (K, m) and optionally "
        "u_fb; or .csv with a header naming the columns t, q1..qn, u1..um (optionally u_fb1..u_fbm).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--records", required=True, help="a directory of .npz/.csv logs, or one log file")
    p.add_argument(
        "--nominal",
        default="paper",
        help="the starting model: 'paper' (the paper's arm with --dofs, --plant, --theta-s, --payload) or a "
        "JSON file of ArmParams fields (such as a previous --out)",
    )
    _add_arm_options(p)
    p.add_argument(
        "--params",
        default=None,
        help="comma-separated parameter groups to fit (com, inertias, lengths, damping, stiffness or theta_s; "
        "default all, but com with a motor-equilibrium input)",
    )
    p.add_argument("--segment", type=_float("--segment"), default=0.5, help="shooting segment [s] (default 0.5)")
    p.add_argument("--out", required=True, help="JSON file for the fitted parameters ('-': stdout)")
    p.set_defaults(func=_cmd_identify)


def _cmd_identify(args, out, err):
    from ..analysis.identification import identify, read_arm, read_logs

    json_path = _check_json_flag(args.out, "--out")
    text = err if json_path == "-" else out
    if args.segment <= 0:
        raise UsageError(f"--segment must be positive, got {args.segment}")
    if args.nominal == "paper":
        nominal = _arm(args)
    else:
        nominal = read_arm(args.nominal)
    params = None if args.params is None else tuple(x.strip() for x in args.params.split(",") if x.strip())
    records, names = read_logs(args.records)
    res = identify(nominal, records, params=params, segment=args.segment, names=names)
    text.write(res.summary() + "\n")
    _write_json_out(json_path, res.to_dict(), out)
    if json_path != "-":
        text.write(f"wrote {json_path}\n")
    return 0
