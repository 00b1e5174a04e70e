"""The ``swingup`` command: its options, the laboratory and method flags, the run."""

from __future__ import annotations

import argparse
import math
import os
import re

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
from ._names import ENGINES, LAB_EFFECTS, LAB_SCALABLE, LABS, METHODS, braces


def _swingup_parser(sub):
    p = sub.add_parser(
        "swingup",
        help="learn a swing-up and report the learning table",
        description="Learn the swing-up of a compliant arm by iterative learning control. The run "
        "directory (--out) is locked while the run writes there; every finished trial is appended "
        "to trials.jsonl and the checkpoint is updated after it, so an interrupted run can be "
        "continued with --resume DIR; the record (summary.json, data.npz) is rewritten as often "
        "as costs at most a tenth of the run, and always at the end.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        default=None,
        help="the run's spec from a TOML file (--print-config writes one) or a run's config.json; the options "
        "given besides it change it",
    )
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print the run's spec as TOML (the defaults, --config and the options given) and exit",
    )
    _add_arm_options(p, defaults=False)
    p.add_argument(
        "--output",
        type=_output,
        default=None,
        help="auto (designed minimum-phase output; the default), tip (q1+...+qn, eq. 37) or comma-separated weights",
    )
    p.add_argument(
        "--method",
        metavar=braces(("auto", *METHODS)),
        default=None,
        help="learning law: a registered name, or auto (the default): the paper's law for a minimum-phase "
        "output, norm-optimal for a non-minimum-phase one such as the tip; the report says which and why",
    )
    p.add_argument(
        "--iterations",
        type=_int("--iterations", 1),
        default=None,
        help="number of trials (default 15); with --resume, a new total, e.g. more trials for a finished run",
    )
    p.add_argument("--tf", type=_float("--tf"), default=None, help="transition time [s] (default 5)")
    p.add_argument(
        "--hold",
        type=_float("--hold"),
        default=None,
        help="hold at the upright after tf [s]; default: 2 for the norm-optimal method, 0 for the others",
    )
    p.add_argument("--dt", type=_float("--dt"), default=None, help="sample time [s] (default 0.001)")
    p.add_argument(
        "--fb-gains",
        type=_gains_or_design("--fb-gains"),
        default=None,
        help="feedback Ups_0,Ups_1,Ups_2 (Table I), 'design': chosen on the sampled closed loop along "
        "the swing (with --output auto, one design per output weight and a learning check on the model "
        "chooses among them), printed before learning; or auto (the default): 200,40,1 on the plant in an "
        "ideal laboratory, else design (and, for the paper's law without --ff-gains, the learning check "
        "among the feedforward gains 50,5,1 100,10,1 200,20,1)",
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
    p.add_argument(
        "--initial-guess",
        choices=("auto", "zero", "reference", "computed-torque"),
        default=None,
        help="the first trial's input; auto (the default): zero on the plant in an ideal laboratory, the "
        "reference otherwise",
    )
    p.add_argument("--noise", type=_float("--noise"), default=None, help="position noise std [rad] (default 0)")
    p.add_argument(
        "--uncertainty",
        type=_float("--uncertainty"),
        default=None,
        help="nominal-model uncertainty delta in [0, 1) (default 0)",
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
        metavar=braces(LABS),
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
        "(repeatable; fields: " + ", ".join(LAB_SCALABLE) + ")",
    )
    p.add_argument(
        "--lab-without",
        action="append",
        default=None,
        metavar="EFFECT",
        help="switch an effect of the --lab off (repeatable): " + ", ".join(LAB_EFFECTS),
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
    p.add_argument(
        "--seed", type=_int("--seed", 0), default=None, help="seeds the model draw and the noise (default 0)"
    )
    p.add_argument(
        "--settle",
        type=_float("--settle"),
        default=None,
        help="seconds of continuation after the last trial (0 to skip; default 2)",
    )
    p.add_argument(
        "--keep-trials",
        choices=("auto", "all", "ends"),
        default=None,
        help="trials whose arrays are kept in memory and in data.npz: auto (every trial while all of "
        "them fit in 256 MiB, else the first and the last), all, or ends (the first and the last)",
    )
    p.add_argument(
        "--beta",
        type=_float("--beta"),
        default=None,
        help="Proposition 1's bound on the stiffness change [N m/rad] that the designed feedback keeps (default 2)",
    )
    p.add_argument(
        "--identify",
        type=_identify,
        default=None,
        metavar="auto|off|N",
        help="identification phase: N excitation trials on the arm and the nominal model fitted to them "
        "before learning; auto (the default): 3 for the model-based norm-optimal method when --nominal is "
        "not the plant, else off",
    )
    p.add_argument(
        "--engine",
        metavar=braces(ENGINES),
        default=None,
        help="what integrates the trials: ours (the library's compiled simulator; the default), or mujoco "
        "(MuJoCo from the arm's MJCF, written to the output directory as arm.xml; needs the mujoco extra)",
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


def _lab(args, dt: float | None):
    """The Lab of --lab, --lab-scale, --lab-without and --lab-input-noise (None without --lab)."""
    import dataclasses

    from ..system.lab import as_lab

    extra = args.lab_scale or args.lab_without or args.lab_input_noise is not None
    if args.lab is None:
        if extra:
            raise UsageError("--lab-scale, --lab-without and --lab-input-noise need --lab (ideal or testbed)")
        return None
    try:
        lab = as_lab(args.lab)  # the laboratories' table refuses an unknown name
    except ValueError as exc:
        raise UsageError(f"--lab: {exc}") from None
    assert lab is not None  # args.lab is a string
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
            try:
                lab = lab.without(*args.lab_without)  # refuses an unknown effect
            except ValueError as exc:
                raise UsageError(f"--lab-without: {exc}") from None
        if dt is not None:
            lab.samples("delay", dt)
            lab.samples("controller_period", dt)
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


def _identify(s: str):
    s = s.strip()
    if s in ("auto", "off"):
        return s
    try:
        return int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--identify must be auto, off or a number of trials, got {s!r}") from None


def _method_options(args, method: str) -> dict:
    """The options of ``method`` given on the command line; a flag of another law is refused
    (with ``--method auto`` the spec refuses one that the law it chooses does not have)."""
    opts = {}
    for attr, (owner, name) in _METHOD_FLAGS.items():
        v = getattr(args, attr)
        if v is None:
            continue
        owners = owner if isinstance(owner, tuple) else (owner,)
        if method != "auto" and method not in owners:
            raise UsageError(
                f"--{attr.replace('_', '-')} is an option of --method {' or '.join(owners)}, not of {method}"
            )
        if name == "refine":
            v = {"on": True, "off": False}.get(v, v)
        if name == "ff_gains":
            v = v[0] if len(v) == 1 else tuple(v)
        opts[name] = v
    return opts


#: swingup flags that set a field of the run's spec, by their destination (the keywords of
#: :meth:`SwingUpSpec.from_keywords`); the arm's, the laboratory's, the nominal's and the law's
#: options are read apart.
_SPEC_FLAGS = (
    "output",
    "method",
    "iterations",
    "tf",
    "hold",
    "dt",
    "fb_gains",
    "initial_guess",
    "noise",
    "uncertainty",
    "mode",
    "seed",
    "settle",
    "keep_trials",
    "identify",
    "beta",
    "engine",
)
_ARM_FLAGS = ("dofs", "plant", "theta_s", "payload")


def _flag_error(exc: Exception) -> UsageError:
    """A spec's error as the command line says it: its leading parameter name as the flag."""
    text = str(exc)
    m = re.match(r"(\w+)", text)
    if m and (m.group(1) in _SPEC_FLAGS or m.group(1) in _METHOD_FLAGS or m.group(1) in ("fb_gains", "nominal")):
        rest = re.sub(r"^='([^']*)'", r" \1", text[m.end() :])  # "engine='mujoco' ..." -> "--engine mujoco ..."
        text = "--" + m.group(1).replace("_", "-") + rest
    return UsageError(text)


def _spec(args):
    """The run's :class:`~compliant_ilc.ilc.spec.SwingUpSpec`: --config's (or the defaults), changed by the flags."""
    import dataclasses

    from ..ilc import get_method
    from ..ilc.spec import SwingUpSpec

    given = {k: getattr(args, k) for k in _SPEC_FLAGS if getattr(args, k) is not None}
    base = None
    if args.config is not None:
        try:
            base = SwingUpSpec.from_file(args.config)
        except ValueError as exc:
            raise UsageError(f"--config: {exc}") from None
    method = given.get("method", base.learning.method if base is not None else "auto")
    try:
        if method != "auto":
            get_method(method)  # the registry refuses an unknown law, before its flags are read
    except ValueError as exc:
        raise _flag_error(exc) from None
    options = _method_options(args, method)
    dt = given.get("dt", base.task.dt if base is not None else None)
    lab = _lab(args, dt)
    if lab is not None:
        given["lab"] = lab
    if args.nominal is not None:
        given["nominal"] = _nominal(args.nominal)
    try:
        if base is None:
            return SwingUpSpec.from_keywords(_arm(args), **given, **options)
        if any(getattr(args, k) is not None for k in _ARM_FLAGS):
            given["arm"] = _arm(args)
        spec = base.replace(**given)
        if options or spec.learning.method != base.learning.method:
            kept = base.learning.options if spec.learning.method == base.learning.method else {}
            spec = dataclasses.replace(spec, learning=dataclasses.replace(spec.learning, options={**kept, **options}))
        return spec
    except (TypeError, ValueError) as exc:
        raise _flag_error(exc) from None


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


def _header(arm, method: str, tf: float, hold: float, engine: str) -> str:
    from ..simulate.engines import get_engine

    extra = get_engine(engine).header
    return (
        f"compliant-ilc swing-up: {arm.n}-DoF arm ({arm.elastic} springs, {arm.input} input), "
        f"method {method}, t_f = {tf:g} s"
        + (f" + {hold:g} s hold" if hold else "")
        + (f", {extra}" if extra else "")
        + "\n"
    )


def _write_engine_files(rd, spec) -> list[str]:
    """Write the files of the run's engine (MuJoCo's ``arm.xml``) to the run directory, remove other engines'."""
    import contextlib

    from .._files import atomic_write
    from ..simulate.engines import ENGINES, get_engine

    files = get_engine(spec.engine).files(spec.arm, spec.task.dt)
    for engine in ENGINES.values():
        for name in engine.file_names:
            if name not in files:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(rd.file(name))
    for name, text in files.items():
        atomic_write(rd.file(name), text)
    return list(files)


def _cmd_swingup(args, out, err):
    import warnings

    from ..ilc import AssumptionWarning, LearningInterrupted, check_run_size, resume_learning, swing_up
    from ..ilc.store import CHECKPOINT, RunDirectory

    if args.resume is not None:
        _refuse_options_with_resume(args)
        spec = None
    else:
        spec = _spec(args)
        if args.print_config:
            try:
                out.write(spec.to_toml())
            except ValueError as exc:
                raise UsageError(f"--print-config: {exc}") from None
            return 0
    text = err if args.json == "-" else out
    json_path = _check_json(args.json)
    progress = _Progress(err, args.quiet)
    if spec is not None:
        check_run_size(spec)
    directory = args.out if args.resume is None else args.resume
    rd = RunDirectory(directory, resume=args.resume is not None, name="--out" if args.resume is None else "--resume")
    seen: list = []
    engine_files: list[str] = []
    with rd:
        if spec is None:
            run = rd.load()
            planned = run.iterations
            if args.iterations is not None:
                run.extend(args.iterations)  # refused (exit 2) before anything is written
            cfg = run.config
            task = cfg.get("task", {})
            text.write(_header(run.arm, run.method, run.tf, float(task.get("hold", 0.0)), cfg.get("engine", "ours")))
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
            shown = spec.resolved()
            text.write(_header(shown.arm, shown.law.name, shown.task.tf, shown.task.hold_seconds, shown.engine))
            engine_files = _write_engine_files(rd, spec)
        text.flush()

        def before(diags):
            progress.clear()
            seen.extend(diags)
            text.write("Before learning:\n")
            for d in diags:
                text.write(f"  - {d}\n")
            text.flush()
            progress.expect_compile("the first trial")

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", AssumptionWarning)  # printed above instead
                if spec is None:
                    res = resume_learning(run, progress=progress.trial, on_trial=rd.checkpoint)
                else:
                    res = swing_up(
                        spec, progress=progress.trial, on_start=before, on_trial=rd.checkpoint, on_phase=progress.phase
                    )
        except LearningInterrupted as exc:
            progress.done()
            res = exc.result
            rd.write(res, plots=False)
            text.write("\n" + res.summary() + "\n")
            if json_path is not None:
                _write_json_out(json_path, res.to_dict(), out)
            err.write(
                f"{PROG}: interrupted after {res.iterations} of {_planned(res.config)} "
                f"iterations; the record is in {directory} (continue with: {PROG} swingup --resume "
                f"{directory})\n"
            )
            return 130
        except KeyboardInterrupt:
            # outside the trials: before the first (nothing recorded), or after the last one
            # while the result is put together (the checkpoint holds the run)
            progress.done()
            if spec is None or rd.recorded:
                err.write(
                    f"{PROG}: interrupted; the record is in {directory} (continue with: {PROG} swingup "
                    f"--resume {directory})\n"
                )
                return 130
            during = f" ({progress.last_phase})" if progress.last_phase else ""
            earlier = " (an earlier run's record there is as it was)" if os.path.exists(rd.file(CHECKPOINT)) else ""
            err.write(
                f"{PROG}: interrupted before the first trial{during}; no trial was recorded in {directory}, "
                f"so there is nothing to resume: run the command again{earlier}\n"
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
        files = rd.write(res, plots=not args.no_plots) + engine_files
        text.write(f"wrote {', '.join(files)} to {directory}\n")
        if json_path is not None:
            _write_json_out(json_path, res.to_dict(), out)
    return 0 if res.swung_up() else 1


def _planned(config: dict):
    """The iterations a run's configuration plans (a spec's ``run.iterations``)."""
    run = config.get("run")
    return run.get("iterations", "?") if isinstance(run, dict) else config.get("iterations", "?")
