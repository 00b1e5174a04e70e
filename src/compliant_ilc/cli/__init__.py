"""Command-line interface: argument parsing only; the work is done by the public API.

The commands live in ``_swingup`` (``swingup``), ``_commands`` (``analyze``, ``reproduce``,
``campaign``, ``identify``) and ``_lab`` (``lab``); their shared parsing helpers in ``_common``.

Bad input prints one line on stderr and exits with status 2; see :data:`EXIT_CODES`. Nothing
heavy is imported before :func:`main` runs, so that Ctrl-C during the imports is handled too.
"""

from __future__ import annotations

import argparse
import importlib
import re
import signal
import sys
import threading

from ._commands import _analyze_parser, _campaign_parser, _identify_parser, _reproduce_parser
from ._common import EPILOG, PROG, UsageError, _Parser
from ._common import EXIT_CODES as EXIT_CODES
from ._common import _Progress as _Progress
from ._lab import _lab_parser
from ._swingup import _swingup_parser

__all__ = ["EXIT_CODES", "PROG", "UsageError", "build_parser", "console", "main"]


# ----------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``compliant-ilc``."""
    from .._version import __version__

    p = _Parser(
        prog=PROG,
        description="Iterative learning control for the swing-up of underactuated compliant arms.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    _swingup_parser(sub)
    _analyze_parser(sub)
    _reproduce_parser(sub)
    _campaign_parser(sub)
    _identify_parser(sub)
    _lab_parser(sub)
    return p


def _terminated(signum, frame):
    """SIGTERM ends a command as Ctrl-C does: what finished is kept, one line, status 130."""
    raise KeyboardInterrupt


def main(argv=None, *, out=None, err=None) -> int:
    """Entry point: parse ``argv``, run the command, return the exit status (:data:`EXIT_CODES`).

    In the main thread, SIGTERM is handled as Ctrl-C while the command runs.
    """
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        return _main(argv, out, err)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


#: The library's parts the commands use, imported by :func:`_load_libraries` before a command runs.
#: The plots package imports matplotlib on first use, which every command's figures make: pyplot
#: is named here so that it, too, loads inside the hold. scipy.signal is not: only a run that
#: filters or smooths imports it (about a second), later, outside the hold.
_LIBRARIES = (
    "compliant_ilc.ilc",
    "compliant_ilc.simulate",
    "compliant_ilc.analysis",
    "compliant_ilc.experiments",
    "compliant_ilc.plots",
    "matplotlib.pyplot",
)


def _load_libraries() -> None:
    """Import :data:`_LIBRARIES` with Ctrl-C and SIGTERM held back until the imports are done.

    A signal that arrives inside Python's import machinery can be lost (a callback of the
    module locks swallows the KeyboardInterrupt, and the run goes on) or leave a C extension
    half initialized (scipy's then fails with "ImportError: initialization failed"). Held back,
    it ends the command as an interrupt once the imports are complete. In another thread than
    the main one, or when SIGINT is ignored, the imports run as they are.
    """
    held: list[int] = []
    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in signals:
            handler = signal.getsignal(sig)
            if handler is not signal.SIG_IGN and handler is not None:
                previous[sig] = signal.signal(sig, lambda signum, frame: held.append(signum))
    try:
        for name in _LIBRARIES:
            importlib.import_module(name)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if held:
        raise KeyboardInterrupt


#: A comma-separated list of numbers whose first is negative (``-1,-0.4``): argparse takes a token
#: that starts with "-" for an option unless it is one negative number.
_NEGATIVE_LIST = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(,[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?)+$")


def _negative_lists(argv: list[str]) -> list[str]:
    """``--opt -1,-0.4`` written as ``--opt=-1,-0.4``, which argparse takes as the option's value."""
    out: list[str] = []
    for a in argv:
        if out and _NEGATIVE_LIST.match(a) and out[-1].startswith("--") and "=" not in out[-1]:
            out[-1] = f"{out[-1]}={a}"
        else:
            out.append(a)
    return out


def _main(argv, out, err) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(_negative_lists(list(sys.argv[1:] if argv is None else argv)))
        if args.command is None:
            parser.print_help(out)
            return 0
        _load_libraries()
        return int(args.func(args, out, err) or 0)
    except UsageError as exc:
        err.write(f"{PROG}: error: {exc}\n")
        return 2
    except ValueError as exc:
        err.write(f"{PROG}: error: {exc}\n")
        return 2
    except OSError as exc:
        err.write(f"{PROG}: error: {exc.strerror or exc}" + (f": {exc.filename}" if exc.filename else "") + "\n")
        return 2
    except KeyboardInterrupt:
        err.write(f"\n{PROG}: interrupted\n" if getattr(err, "isatty", lambda: False)() else f"{PROG}: interrupted\n")
        return 130


def console() -> None:  # pragma: no cover - the console script
    """The ``compliant-ilc`` command: :func:`main` on ``sys.argv``, then exit with its status."""
    try:
        code = main()
    except KeyboardInterrupt:
        sys.stderr.write(f"{PROG}: interrupted\n")
        code = 130
    sys.exit(code)
