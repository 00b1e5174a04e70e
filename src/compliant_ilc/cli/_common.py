"""Command-line interface: argument parsing only; the work is done by the public API.

Bad input prints one line on stderr and exits with status 2; see :data:`EXIT_CODES`. Nothing
heavy is imported before :func:`main` runs, so that Ctrl-C during the imports is handled too.
"""

from __future__ import annotations

import argparse
import math
import textwrap
import time

PROG = "compliant-ilc"

#: Exit statuses of every command.
EXIT_CODES = {
    0: "done: the arm swung up (swingup), the command completed (analyze, reproduce, campaign, identify)",
    1: "the run ended but the arm did not swing up (learning diverged, or the arm is not upright at the end); "
    "campaign: the Dask scheduler was lost mid-campaign (the finished rows are kept, resume with --resume)",
    2: "bad input or refused, before any work: a bad value, an output path that cannot be written, a "
    "directory in use by another run, a run too large for this machine, nothing to resume, a Dask "
    "scheduler that cannot be reached or is not one",
    130: "interrupted (Ctrl-C): swingup keeps the finished iterations (resume with --resume DIR), reproduce the "
    "finished scenarios (resume with --resume), campaign the finished rows (resume with --resume)",
}

EPILOG = "exit status:\n" + "\n".join(
    textwrap.fill(text, 96, initial_indent=f"  {code:<4} ", subsequent_indent=" " * 7)
    for code, text in EXIT_CODES.items()
)


class UsageError(Exception):
    """A command-line argument is not acceptable."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, status 2, no usage dump
        raise UsageError(message)


# ----------------------------------------------------------------------------- value parsers
def _float(name):
    def parse(s):
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {s!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {s!r}")
        return v

    return parse


def _floats(name, length=None):
    def parse(s):
        parts = [p for p in s.replace(";", ",").split(",") if p.strip() != ""]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be comma-separated numbers, got {s!r}") from None
        if not vals:
            raise argparse.ArgumentTypeError(f"{name} must not be empty")
        if not all(math.isfinite(v) for v in vals):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {s!r}")
        if length is not None and len(vals) != length:
            raise argparse.ArgumentTypeError(f"{name} must have {length} comma-separated values, got {s!r}")
        return tuple(vals)

    return parse


def _gains_or_design(name):
    numbers = _floats(name, 3)

    def parse(s):
        return s.strip() if s.strip() in ("design", "auto") else numbers(s)

    return parse


def _int(name, minimum):
    def parse(s):
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {s!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be >= {minimum}, got {s!r}")
        return v

    return parse


def _output(s):
    if s in ("auto", "tip"):
        return s
    return _floats("--output")(s)


# ----------------------------------------------------------------------------- arm options
def _add_arm_options(p, *, defaults: bool = True):
    """The arm's flags; ``defaults=False`` leaves them None when not given (``swingup --config``
    keeps the spec's arm unless one is given)."""
    p.add_argument(
        "--dofs",
        type=_int("--dofs", 1),
        default=2 if defaults else None,
        help="number of links (default 2, at most 40)",
    )
    p.add_argument(
        "--plant",
        choices=("linear", "qbmove"),
        default="linear" if defaults else None,
        help="elastic law of the simulated arm: linear springs K = 1 N m/rad (torque input; the default) or "
        "qbMove Advanced (motor-equilibrium input theta_e)",
    )
    p.add_argument(
        "--theta-s",
        type=_float("--theta-s"),
        default=None,
        help="qbMove stiffness preset [deg] (default 16, about 1 N m/rad; 20 gives 1.57)",
    )
    p.add_argument("--payload", type=_float("--payload"), default=None, help="mass of the last link [kg]")


def _arm(args):
    from .._limits import MAX_DOFS
    from ..model import ArmParams

    dofs = 2 if args.dofs is None else args.dofs
    if dofs > MAX_DOFS:
        raise UsageError(
            f"--dofs {dofs}: the analysis at the upright is limited to {MAX_DOFS} links "
            "(its 2n x 2n linearization loses accuracy beyond)"
        )
    if args.plant in (None, "linear"):
        if args.theta_s is not None:
            raise UsageError("--theta-s is only used with --plant qbmove")
        return ArmParams.paper(dofs, payload=args.payload)
    ts = None if args.theta_s is None else math.radians(args.theta_s)
    return ArmParams.paper(dofs, elastic="qbmove", theta_s=ts, payload=args.payload)


# ----------------------------------------------------------------------------- swingup
class _Progress:
    """Progress of a swing-up on stderr: phases, then one message per trial (silent with --quiet)."""

    def __init__(self, err, quiet: bool):
        from .._jit import compile_watch
        from .._progress import ProgressLine

        self.line = ProgressLine(err, enabled=not quiet)
        self.start: float | None = None
        self.last_phase = ""
        self.watch = compile_watch()
        self._compiled = (self.watch.seconds, self.watch.count)
        self.expect_compile("")

    def expect_compile(self, text: str) -> None:
        """Say so when the step that ``text`` names starts compiling kernels (a cold numba cache)."""
        lead = f"{text}: " if text and self.line.tty else ""
        self.watch.announce(
            lambda: self.line(f"{lead}compiling kernels for this machine (once: numba caches them for later runs)")
        )

    def phase(self, text: str) -> None:
        self.last_phase = text
        self.line(text, transient=text.startswith("warm start"))
        self.expect_compile(text)

    def trial(self, j: int, J: int, rms: float) -> None:
        if self.start is None:
            self.start = time.perf_counter()
        el = time.perf_counter() - self.start
        if self.line.tty:
            width = 24
            filled = int(round(width * j / J))
            self.line(f"[{'#' * filled}{'.' * (width - filled)}] {j}/{J}  RMS {rms:.3e} rad  {el:5.1f} s")
        else:
            self.line(f"iteration {j}/{J}: RMS {rms:.3e} rad ({el:.1f} s)")

    def clear(self) -> None:
        self.line.clear()

    def done(self) -> None:
        seconds = self.watch.seconds - self._compiled[0]
        count = self.watch.count - self._compiled[1]
        if count:
            self.line(
                f"compiling took {seconds:.0f} s of this run ({count} kernel{'s' if count > 1 else ''}; "
                "later runs load them from numba's cache)"
            )
        self.line.done()


def _check_json(path):
    """The --json target checked before any work (``-`` is stdout)."""
    from .._files import check_file

    if path is None:
        return None
    try:
        return check_file(path, "--json")
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _write_json_out(path, data, out):
    """Write ``data`` as JSON to ``path`` atomically, or to ``out`` for ``-``."""
    from .._files import atomic_json, json_text

    if path == "-":
        out.write(json_text(data))
        out.flush()
    else:
        atomic_json(path, data)


def _check_json_flag(path, flag):
    """A JSON output path checked before any work (``-`` is stdout)."""
    from .._files import check_file

    try:
        return check_file(path, flag)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
