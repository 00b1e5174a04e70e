"""Start-up of the command line against importing numpy, measured as subprocesses.

Run ``python benchmarks/bench_startup.py [--runs N]``. Each command is a fresh interpreter
(``sys.executable``) with this tree's ``src`` first on ``PYTHONPATH``:

- ``python -c pass``: the interpreter alone (the floor);
- ``python -c "import numpy"``: the yardstick (the issue's target is at most 4 times it);
- ``python -m compliant_ilc --help``, ``--version`` and ``swingup --help``.

The commands take turns, one run of each per round after a warm-up round (so that a change in
the machine's load falls on all of them alike); printed per command: the median and the fastest
wall time over the rounds, and the median's ratio to numpy's.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

import _figures

SRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")

COMMANDS = {
    "python -c pass": ["-c", "pass"],
    'python -c "import numpy"': ["-c", "import numpy"],
    "compliant-ilc --help": ["-m", "compliant_ilc", "--help"],
    "compliant-ilc --version": ["-m", "compliant_ilc", "--version"],
    "compliant-ilc swingup --help": ["-m", "compliant_ilc", "swingup", "--help"],
}
YARDSTICK = 'python -c "import numpy"'


def _time(args: list[str], env: dict[str, str]) -> float:
    """Wall time [s] of one run of ``python ARGS``; its output is discarded, a failure is an error."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15, help="timed rounds (default 15)")
    _figures.add_option(ap)
    args = ap.parse_args()
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    times: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for round_ in range(args.runs + 1):
        for name, cmd in COMMANDS.items():
            t = _time(cmd, env)
            if round_:  # the first round warms the file cache and Python's bytecode cache
                times[name].append(t)
    numpy_median = statistics.median(times[YARDSTICK])
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores, {args.runs} rounds")
    print("| command | median [s] | fastest [s] | median / numpy's |")
    print("|---|---|---|---|")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"| `{name}` | {med:.3f} | {min(ts):.3f} | {med / numpy_median:.2f} |")
    figs = [
        _figures.figure(f"`{name}` (median of {args.runs})", statistics.median(times[name]), YARDSTICK, numpy_median)
        for name in ("compliant-ilc --help", "compliant-ilc swingup --help")
    ]
    _figures.write(args.json, "bench_startup.py", figs)


if __name__ == "__main__":
    main()
