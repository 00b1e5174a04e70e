"""The ``lab`` command: a swing-up learned trial by trial on a robot whose controller is another program."""

from __future__ import annotations

import argparse

from ._common import EPILOG, PROG, UsageError, _check_json, _write_json_out

_DESCRIPTION = """\
Learn a swing-up on a robot trial by trial through files (a lab session):

  compliant-ilc lab init DIR [swingup's run options, or --config spec.toml]
      writes the session's spec and the first feedforward to DIR/next.csv (columns t,u1..um)
  (the robot plays DIR/next.csv and logs the trial)
  compliant-ilc lab next DIR LOG
      learns from the trial's log (.csv with columns t,q1..qn,u1..um[,u_fb1..u_fbm], .npz with
      arrays t, q, u[, u_fb], or a ROS 2 bag directory: sensor_msgs/msg/JointState on
      /joint_states (position: q), /ilc/command (effort for a torque input, position for a
      motor-equilibrium input) and optionally /ilc/feedback, stamped by their headers) and
      rewrites DIR/next.csv; prints the trial's RMS and status
  compliant-ilc lab rehearse DIR --out LOG
      plays DIR/next.csv on the simulated arm and writes the log a robot would
  compliant-ilc lab status DIR [--json FILE]
      the per-trial table

Jittered sample times are resampled onto the session's grid; a log whose joints, inputs or duration
do not match the session, or with a gap of more than two samples, is refused (exit 2) and the
session is left as it was. Every input written is checked against the laboratory's input range and
rate. The directory is locked while a command works in it."""


def _lab_parser(sub):
    p = sub.add_parser(
        "lab",
        help="a swing-up learned trial by trial on a robot, through files",
        description=_DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    verbs = p.add_subparsers(dest="verb", metavar="{init,next,rehearse,status}")
    init = verbs.add_parser("init", help="start a session: its spec and the first feedforward")
    init.add_argument("dir", help="the session directory (created)")
    init.add_argument(
        "options",
        nargs=argparse.REMAINDER,
        help="swingup's run options (--plant, --tf, --lab, --config spec.toml, ...; see swingup --help)",
    )
    nxt = verbs.add_parser("next", help="learn from one trial's log and write the next feedforward")
    nxt.add_argument("dir", help="the session directory")
    nxt.add_argument("log", help="the trial's log (.csv, .npz, or a ROS 2 bag directory)")
    _add_topics(nxt)
    reh = verbs.add_parser("rehearse", help="play next.csv on the simulated arm and write its log")
    reh.add_argument("dir", help="the session directory")
    reh.add_argument(
        "--out", required=True, help="the log to write: .csv, .npz, or a ROS 2 bag directory ending in .bag"
    )
    reh.add_argument(
        "--storage", choices=("mcap", "sqlite3"), default="mcap", help="the storage of a bag (default mcap)"
    )
    _add_topics(reh)
    st = verbs.add_parser("status", help="the per-trial table")
    st.add_argument("dir", help="the session directory")
    st.add_argument("--json", default=None, help="also write the session as JSON here ('-': to stdout)")
    for q in (p, init, nxt, reh, st):
        q.set_defaults(func=_cmd_lab, _lab_parser=p)


def _add_topics(p):
    for what, topic in (("joints", "/joint_states"), ("command", "/ilc/command"), ("feedback", "/ilc/feedback")):
        p.add_argument(f"--{what}-topic", default=None, metavar="TOPIC", help=f"a bag's {what} topic (default {topic})")


def _topics(args) -> dict:
    return {w: getattr(args, f"{w}_topic") for w in ("joints", "command", "feedback") if getattr(args, f"{w}_topic")}


def _session(directory: str):
    from ..experiments.session import LabSession

    try:
        return LabSession(directory)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _cmd_lab(args, out, err):
    if args.verb is None:
        args._lab_parser.print_help(out)
        return 0
    return {"init": _init, "next": _next, "rehearse": _rehearse, "status": _status}[args.verb](args, out, err)


def _init(args, out, err):
    from ..experiments.session import LabSession
    from . import build_parser
    from ._swingup import _spec

    run = build_parser().parse_args(["swingup", *args.options])
    for flag, given in (("--resume", run.resume), ("--print-config", run.print_config)):
        if given:
            raise UsageError(f"lab init: {flag} is not an option of a session")
    spec = _spec(run)
    session = LabSession.create(args.dir, spec)
    K, m = session.next_input().shape
    out.write(
        f"lab session {args.dir}: {spec.arm.n}-DoF arm, method {spec.law.name}, "
        f"{spec.run.iterations} trials of {K} samples (dt = {spec.task.dt:g} s)\n"
        f"wrote the first feedforward ({m} input{'s' if m != 1 else ''}) to {args.dir}/next.csv\n"
    )
    return 0


def _next(args, out, err):
    session = _session(args.dir)
    row = session.add_trial(args.log, topics=_topics(args))
    out.write(f"trial {row.trial} of {session.spec.run.iterations}: RMS {row.rms:.3e} rad, {row.status}\n")
    if row.status != "ok":
        out.write("the learning diverged: the session stops here (no next input)\n")
        return 1
    if row.trial < session.spec.run.iterations:
        out.write(f"wrote the next feedforward to {args.dir}/next.csv\n")
    else:
        out.write("the session has run all its trials\n")
    return 0


def _rehearse(args, out, err):
    session = _session(args.dir)
    path = session.rehearse(args.out, storage=args.storage, topics=_topics(args))
    out.write(f"{PROG}: played next.csv on the simulated arm; wrote {path}\n")
    return 0


def _status(args, out, err):
    json_path = _check_json(args.json)
    session = _session(args.dir)
    text = err if json_path == "-" else out
    text.write(session.summary() + "\n")
    if json_path is not None:
        _write_json_out(json_path, session.to_dict(), out)
    return 0
