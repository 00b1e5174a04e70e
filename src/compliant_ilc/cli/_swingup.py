"""The ``swingup`` command: its options, the laboratory and method flags, the run."""

from __future__ import annotations

import argparse
import math
import os

from ._common import (
    EPILOG,
    PROG,
    UsageError,
    _add_arm_options,
    _arm,
    _check_json,
    _float,
    _floats,
    _gains_or_design,
    _int,
    _output,
    _Progress,
    _write_json_out,
)


def _swingup_parser(sub):
    p = sub.add_parser(
        "swingup",
        help="learn a swing-up and report the learning table",
        description="Learn the swing-up of a compliant arm by iterative learning control. The run "
        "directory (--out) is locked while the run writes there; the record (summary.json, "
        "data.npz) and a checkpoint are updated after every trial, so an interrupted run "
        "can be continued with --resume DIR.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_arm_options(p)
    p.add_argument(
        "--output",
        type=_output,
        default="auto",
        help="auto (designed minimum-phase output), tip (q1+...+qn, eq. 37) or comma-separated weights",
    )
    p.add_argument("--method", choices=_method_names(), default="paper", help="learning law (registered name)")
    p.add_argument(
        "--iterations",
        type=_int("--iterations", 1),
        default=None,
        help="number of trials (default 15); with --resume, a new total, e.g. more trials for a finished run",
    )
    p.add_argument("--tf", type=_float("--tf"), default=5.0, help="transition time [s]")
    p.add_argument("--hold", type=_float("--hold"), default=0.0, help="hold at the upright after tf [s]")
    p.add_argument("--dt", type=_float("--dt"), default=1e-3, help="sample time [s]")
    p.add_argument(
        "--fb-gains",
        type=_gains_or_design("--fb-gains"),
        default=(200.0, 40.0, 1.0),
        help="feedback Ups_0,Ups_1,Ups_2 (Table I), or 'design': chosen on the sampled closed loop along "
        "the swing (with --output auto, one design per output weight and a learning check on the model "
        "chooses among them), printed before learning",
    )
    p.add_argument(
        "--ff-gains",
        type=_floats("--ff-gains", 3),
        nargs="+",
        default=None,
        help="feedforward Ups_0,Ups_1,Ups_2 (Table I; method paper, default 50,5,1); with --fb-gains design, "
        "several triples (space-separated) for the learning check to choose from",
    )
    p.add_argument(
        "--epsilon",
        type=_float("--epsilon"),
        default=None,
        help="Theorem 2 epsilon in [0, 1) (method paper, default 0.9)",
    )
    p.add_argument("--kp", type=_float("--kp"), default=None, help="learning gain on e [1/s^2] (p-type, pd-type)")
    p.add_argument("--kd", type=_float("--kd"), default=None, help="learning gain on e' [1/s] (pd-type)")
    p.add_argument("--lead", type=_float("--lead"), default=None, help="learning-step lead [s] (p-type, pd-type)")
    p.add_argument(
        "--q-filter",
        type=_float("--q-filter"),
        default=None,
        help="zero-phase Q filter corner [Hz], 0 for none (p-type, pd-type, gradient, inversion)",
    )
    p.add_argument(
        "--step", type=_float("--step"), default=None, help="gradient step in (0, 2), times 1/||G||^2 (gradient)"
    )
    p.add_argument(
        "--regularization",
        type=_float("--regularization"),
        default=None,
        help="Tikhonov weight relative to ||G||^2 (inversion)",
    )
    p.add_argument("--initial-guess", choices=("zero", "reference", "computed-torque"), default="zero")
    p.add_argument("--noise", type=_float("--noise"), default=0.0, help="position noise std [rad]")
    p.add_argument(
        "--uncertainty", type=_float("--uncertainty"), default=0.0, help="nominal-model uncertainty delta in [0, 1)"
    )
    p.add_argument(
        "--mode",
        choices=("model", "measured"),
        default=None,
        help="feedback from the model's algebraic loop, or from filtered measurements "
        "(default: measured with a --lab that has any effect, else model)",
    )
    p.add_argument(
        "--nominal",
        default=None,
        metavar="plant|linear-springs|FILE.json",
        help="the controller's model: the plant (default), the paper's experimental model (each qbMove a "
        "linear spring of its zero-deflection stiffness 2 kappa iota cosh(kappa theta_s), Sec. IV-B), or an "
        "arm from a JSON file (the output of 'compliant-ilc identify', or the fields of ArmParams)",
    )
    p.add_argument(
        "--lab",
        choices=("ideal", "testbed"),
        default=None,
        help="laboratory effects of the trials: testbed (the paper's qbMove testbed: servo lag, rate and range "
        "of theta_e, 2 ms delay, encoder ticks and noise, Coulomb friction, 2 ms controller period) or ideal",
    )
    p.add_argument(
        "--lab-scale",
        action="append",
        default=None,
        metavar="EFFECT=FACTOR",
        help="multiply a field of the --lab by a factor, e.g. delay=2, servo_bandwidth=0.5, input_noise=3 "
        "(repeatable; fields: " + ", ".join(_LAB_SCALABLE) + ")",
    )
    p.add_argument(
        "--lab-without",
        action="append",
        default=None,
        choices=_LAB_EFFECTS,
        metavar="EFFECT",
        help="switch an effect of the --lab off (repeatable): " + ", ".join(_LAB_EFFECTS),
    )
    p.add_argument(
        "--lab-input-noise",
        type=_float("--lab-input-noise"),
        default=None,
        help="standard deviation of Gaussian noise on the applied input (rad for theta_e, N m for torque)",
    )
    p.add_argument(
        "--gain-rule",
        choices=("theorem2", "remark4"),
        default=None,
        help="Gamma from D^-1(x) (Theorem 2) or a bound of D (Remark 4); method paper, default theorem2",
    )
    p.add_argument(
        "--refine",
        choices=("auto", "on", "off"),
        default=None,
        help="refit the model on the recent trials before each update (method norm-optimal, default auto: "
        "after trials whose RMS exceeds 1e-3 rad)",
    )
    p.add_argument("--seed", type=_int("--seed", 0), default=0)
    p.add_argument(
        "--settle",
        type=_float("--settle"),
        default=2.0,
        help="seconds of continuation after the last trial (0 to skip)",
    )
    p.add_argument(
        "--keep-trials",
        choices=("auto", "all", "ends"),
        default="auto",
        help="trials whose arrays are kept in memory and in data.npz: auto (every trial while all of "
        "them fit in 256 MiB, else the first and the last), all, or ends (the first and the last)",
    )
    p.add_argument(
        "--engine",
        choices=("ours", "mujoco"),
        default="ours",
        help="what integrates the trials: the library's compiled simulator, or MuJoCo from the arm's MJCF "
        "(written to the output directory as arm.xml; needs the mujoco extra)",
    )
    p.add_argument(
        "--out",
        default=os.path.join("out", "swingup"),
        help="output directory (default out/swingup); locked while the run writes there",
    )
    p.add_argument(
        "--resume",
        metavar="DIR",
        default=None,
        help="continue the interrupted run in DIR with its own configuration (no other run options)",
    )
    p.add_argument(
        "--json",
        default=None,
        help="also write the summary JSON here ('-': to stdout, the only output there; the report then goes to stderr)",
    )
    p.add_argument("--no-plots", action="store_true", help="do not write figures")
    p.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    p.set_defaults(func=_cmd_swingup, _parser=p)


#: The names of :data:`compliant_ilc.system.lab.EFFECTS` and the fields :meth:`Lab.scaled` takes
#: (kept here so that parsing imports no numerics; a test holds them equal).
_LAB_EFFECTS = (
    "servo",
    "range",
    "delay",
    "quantization",
    "encoder_noise",
    "friction",
    "controller_period",
    "input_noise",
)
_LAB_SCALABLE = (
    "servo_bandwidth",
    "servo_rate",
    "servo_range",
    "torque_limit",
    "delay",
    "encoder_resolution",
    "encoder_noise",
    "coulomb_friction",
    "viscous_friction",
    "friction_velocity",
    "controller_period",
    "input_noise",
)


def _lab(args):
    """The Lab of --lab, --lab-scale, --lab-without and --lab-input-noise (None without --lab)."""
    import dataclasses

    from ..system.lab import as_lab

    extra = args.lab_scale or args.lab_without or args.lab_input_noise is not None
    if args.lab is None:
        if extra:
            raise UsageError("--lab-scale, --lab-without and --lab-input-noise need --lab (ideal or testbed)")
        return None
    lab = as_lab(args.lab)
    try:
        if args.lab_input_noise is not None:
            lab = dataclasses.replace(lab, input_noise=args.lab_input_noise)
        for item in args.lab_scale or ():
            name, sep, value = item.partition("=")
            try:
                factor = float(value)
            except ValueError:
                factor = math.nan
            if not sep or not math.isfinite(factor):
                raise UsageError(f"--lab-scale must be EFFECT=FACTOR with a number, got {item!r}")
            lab = lab.scaled(**{name.strip(): factor})
        if args.lab_without:
            lab = lab.without(*args.lab_without)
        lab.samples("delay", args.dt)
        lab.samples("controller_period", args.dt)
    except (TypeError, ValueError) as exc:
        raise UsageError(f"--lab: {exc}") from None
    return lab


def _nominal(value):
    """--nominal: "plant", "linear-springs", or the ArmParams of a JSON file (UsageError naming it)."""
    if value is None or value in ("plant", "linear-springs"):
        return value
    from ..analysis.identification import read_arm

    if not os.path.isfile(value):
        raise UsageError(f"--nominal must be plant, linear-springs or a JSON file of an arm, got {value!r}")
    try:
        return read_arm(value)
    except (ValueError, TypeError) as exc:
        raise UsageError(f"--nominal: {exc}") from None


def _validate_swingup(args):
    if args.iterations is None:
        args.iterations = 15
    if args.tf <= 0:
        raise UsageError(f"--tf must be positive, got {args.tf}")
    if args.hold < 0:
        raise UsageError(f"--hold must be non-negative, got {args.hold}")
    if args.dt <= 0:
        raise UsageError(f"--dt must be positive, got {args.dt}")
    if args.epsilon is not None and not 0 <= args.epsilon < 1:
        raise UsageError(f"--epsilon must be in [0, 1), got {args.epsilon}")
    if args.noise < 0:
        raise UsageError(f"--noise must be non-negative, got {args.noise}")
    if not 0 <= args.uncertainty < 1:
        raise UsageError(f"--uncertainty must be in [0, 1), got {args.uncertainty}")
    if args.settle < 0:
        raise UsageError(f"--settle must be non-negative, got {args.settle}")
    if not isinstance(args.output, str):
        if len(args.output) != args.dofs:
            raise UsageError(f"--output needs {args.dofs} weights (one per joint), got {len(args.output)}")
        if all(w == 0 for w in args.output):
            raise UsageError("--output weights must not all be zero")


def _method_names():
    from ..ilc import method_names

    return method_names()


#: Command-line options that set a learning law's options: flag attribute -> (method, option name).
_METHOD_FLAGS = {
    "ff_gains": ("paper", "ff_gains"),
    "epsilon": ("paper", "epsilon"),
    "gain_rule": ("paper", "gain_rule"),
    "kp": (("p-type", "pd-type"), "kp"),
    "kd": ("pd-type", "kd"),
    "lead": (("p-type", "pd-type"), "lead"),
    "q_filter": (("p-type", "pd-type", "gradient", "inversion"), "q_filter"),
    "step": ("gradient", "step"),
    "regularization": ("inversion", "regularization"),
    "refine": ("norm-optimal", "refine"),
}


def _method_options(args) -> dict:
    """The options of ``args.method`` given on the command line; a flag of another law is refused."""
    opts = {}
    for attr, (method, name) in _METHOD_FLAGS.items():
        v = getattr(args, attr)
        if v is None:
            continue
        owners = method if isinstance(method, tuple) else (method,)
        if args.method not in owners:
            raise UsageError(
                f"--{attr.replace('_', '-')} is an option of --method {' or '.join(owners)}, not of {args.method}"
            )
        if attr == "q_filter" and v <= 0:
            v = None  # 0 switches the Q filter off
        if name == "refine":
            v = {"on": True, "off": False}.get(v, v)
        if name == "ff_gains" and len(v) > 1 and args.fb_gains != "design":
            raise UsageError(f"--ff-gains: {len(v)} triples (candidates of the learning check) need --fb-gains design")
        if name == "ff_gains":
            v = v[0] if len(v) == 1 else tuple(v)
        opts[name] = v
    return opts


def _first_ff_gains(opts: dict) -> dict:
    """``opts`` with the first of several ``ff_gains`` (the learning check's candidates; the
    run's size does not depend on which it chooses)."""
    g = opts.get("ff_gains")
    return {**opts, "ff_gains": g[0]} if g is not None and isinstance(g[0], tuple) else opts


#: Options of ``swingup`` that --resume may be combined with (they do not change the run, or
#: for --iterations, only its length).
_RESUME_OK = {"resume", "iterations", "json", "no_plots", "quiet", "func", "_parser", "command"}


def _refuse_options_with_resume(args):
    p = args._parser
    for action in p._actions:
        dest = action.dest
        if dest in _RESUME_OK or dest == "help" or not action.option_strings:
            continue
        if getattr(args, dest, None) != p.get_default(dest):
            raise UsageError(
                f"--resume continues the run in {args.resume} with its own configuration; "
                f"{action.option_strings[0]} cannot be combined with it"
            )


def _header(arm, method, tf, hold, engine="ours"):
    return (
        f"compliant-ilc swing-up: {arm.n}-DoF arm ({arm.elastic} springs, {arm.input} input), "
        f"method {method}, t_f = {tf:g} s"
        + (f" + {hold:g} s hold" if hold else "")
        + (", trials in MuJoCo" if engine == "mujoco" else "")
        + "\n"
    )


#: The MJCF of the arm that a swing-up with --engine mujoco writes to its output directory.
ENGINE_MODEL = "arm.xml"


def _engine_model(engine: str, arm, dt: float) -> str | None:
    """The MJCF text of ``arm`` for --engine mujoco (None for ours); refused before any work."""
    if engine != "mujoco":
        return None
    from ..simulate.mujoco_plant import import_mujoco

    try:
        import_mujoco()
    except ImportError:
        raise UsageError("--engine mujoco needs MuJoCo, which is not installed: pip install -e '.[mujoco]'") from None
    try:
        return arm.to_mjcf(dt=dt)
    except ValueError as exc:
        raise UsageError(f"--engine mujoco: {exc}") from None


def _write_engine_model(rd, mjcf: str | None) -> None:
    """Write the MJCF of a MuJoCo run (``arm.xml``) to the run directory; remove an earlier run's otherwise."""
    import contextlib

    from .._files import atomic_write

    path = rd.file(ENGINE_MODEL)
    if mjcf is None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
    else:
        atomic_write(path, mjcf)


def _cmd_swingup(args, out, err):
    import warnings

    from ..ilc.base import method_options
    from ..ilc.loop import AssumptionWarning, LearningInterrupted, check_run_size, resume_learning, swing_up
    from ..ilc.store import RunDirectory

    if args.resume is not None:
        _refuse_options_with_resume(args)
    else:
        _validate_swingup(args)
    text = err if args.json == "-" else out
    json_path = _check_json(args.json)
    progress = _Progress(err, args.quiet)
    if args.resume is None:
        arm = _arm(args)
        args.nominal = _nominal(args.nominal)
        opts = _method_options(args)
        lab = _lab(args)
        if args.mode is None:
            args.mode = "measured" if lab is not None and not lab.ideal else "model"
        mjcf = _engine_model(args.engine, arm, args.dt)
        check_run_size(
            arm,
            tf=args.tf,
            hold=args.hold,
            dt=args.dt,
            iterations=args.iterations,
            settle=args.settle,
            method=args.method,
            options=method_options(args.method, **_first_ff_gains(opts)),
            noise=args.noise,
            mode=args.mode,
            keep_trials=args.keep_trials,
        )
    directory = args.out if args.resume is None else args.resume
    rd = RunDirectory(directory, resume=args.resume is not None, name="--out" if args.resume is None else "--resume")
    seen: list = []
    with rd:
        if args.resume is not None:
            run = rd.load()
            planned = run.iterations
            if args.iterations is not None:
                run.extend(args.iterations)  # refused (exit 2) before anything is written
            text.write(
                _header(
                    run.arm, run.method, run.tf, float(run.config.get("hold", 0.0)), run.config.get("engine", "ours")
                )
            )
            text.write(
                f"Resuming the run in {directory} from its checkpoint after trial {run.done} of {planned}"
                + (
                    f", {'extended' if run.iterations > planned else 'shortened'} to {run.iterations} iterations.\n"
                    if run.iterations != planned
                    else ".\n"
                )
            )
            seen.extend(run.diagnostics)
        else:
            text.write(_header(arm, args.method, args.tf, args.hold, args.engine))
            _write_engine_model(rd, mjcf)
        text.flush()

        def before(diags):
            progress.clear()
            seen.extend(diags)
            text.write("Before learning:\n")
            for d in diags:
                text.write(f"  - {d}\n")
            text.flush()

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", AssumptionWarning)  # printed above instead
                if args.resume is not None:
                    res = resume_learning(run, progress=progress.trial, on_trial=rd.checkpoint)
                else:
                    res = swing_up(
                        arm,
                        output=args.output,
                        iterations=args.iterations,
                        tf=args.tf,
                        hold=args.hold,
                        dt=args.dt,
                        fb_gains=args.fb_gains,
                        initial_guess=args.initial_guess,
                        noise=args.noise,
                        uncertainty=args.uncertainty,
                        seed=args.seed,
                        method=args.method,
                        mode=args.mode,
                        nominal=args.nominal,
                        lab=lab,
                        settle=args.settle,
                        progress=progress.trial,
                        on_start=before,
                        on_trial=rd.checkpoint,
                        on_phase=progress.phase,
                        keep_trials=args.keep_trials,
                        engine=args.engine,
                        **opts,
                    )
        except LearningInterrupted as exc:
            progress.done()
            res = exc.result
            rd.write(res, plots=False)
            text.write("\n" + res.summary() + "\n")
            if json_path is not None:
                _write_json_out(json_path, res.to_dict(), out)
            err.write(
                f"{PROG}: interrupted after {res.iterations} of {res.config.get('iterations', '?')} "
                f"iterations; the record is in {directory} (continue with: {PROG} swingup --resume "
                f"{directory})\n"
            )
            return 130
        progress.done()
        table, _, verdict = res.summary().partition("\n\n")
        text.write("\n" + table + "\n\n")
        after = res.diagnostics[len(seen) :]
        if after:
            text.write("After learning:\n")
            for d in after:
                text.write(f"  - {d}\n")
        text.write(verdict + "\n")
        files = rd.write(res, plots=not args.no_plots)
        if res.config.get("engine") == "mujoco":
            files.append(ENGINE_MODEL)
        text.write(f"wrote {', '.join(files)} to {directory}\n")
        if json_path is not None:
            _write_json_out(json_path, res.to_dict(), out)
    return 0 if res.swung_up() else 1


# ----------------------------------------------------------------------------- analyze
