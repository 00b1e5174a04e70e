"""Start-up of the command line against importing numpy, measured as subprocesses.

Run ``python benchmarks/bench_startup.py [--runs N]``. Each command is a fresh interpreter
(``sys.executable``) with this tree's ``src`` first on ``PYTHONPATH``:

- ``python -c pass``: the interpreter alone (the floor);
- ``python -c "import numpy"``: the yardstick (the issue's target is at most 4 times it);
- ``python -m compliant_ilc --help``, ``--version`` and ``swingup --help``.

The commands take turns, one run of each per round after a warm-up round (so that a change in
the machine's load falls on all of them alike); printed per command: the median and the fastest
wall time over the rounds, and the median's ratio to numpy's.

With ``--swingup N`` it also times the README's main job, ``compliant-ilc swingup`` (the default
run, its figures written to a temporary directory), N times on an empty compile cache (a new
``NUMBA_CACHE_DIR`` each time: numba compiles every kernel the run uses) and N times warm (the
kernels loaded from this tree's cache), in turns after one warm run; printed: the medians and
the first run's ratio to the warm one. Each empty-cache run takes about half a minute.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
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
    p = subprocess.run([sys.executable, *args], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    t = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"python {' '.join(args)} failed (exit status {p.returncode}):\n{p.stderr}")
    return t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15, help="timed rounds (default 15)")
    ap.add_argument(
        "--swingup", type=int, default=0, metavar="N", help="also time `swingup` N times cold and N times warm"
    )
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
    if args.swingup > 0:
        figs.append(_swingup(args.swingup, env))
    _figures.write(args.json, "bench_startup.py", figs)


def _swingup(rounds: int, env: dict[str, str]) -> dict:
    """Time the default ``swingup`` on an empty compile cache and warm, ``rounds`` of each in turns."""
    cold: list[float] = []
    warm: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "run")
        cmd = ["-m", "compliant_ilc", "swingup", "--out", out]
        _time(cmd, env)  # this tree's cache filled, the files read once
        for r in range(rounds):
            empty = dict(env, NUMBA_CACHE_DIR=os.path.join(tmp, f"cache{r}"))
            cold.append(_time(cmd, empty))
            warm.append(_time(cmd, env))
    c, w = statistics.median(cold), statistics.median(warm)
    print(f"\n`compliant-ilc swingup`, {rounds} runs of each in turns:")
    print(f"  on an empty compile cache: median {c:.2f} s ({', '.join(f'{t:.2f}' for t in cold)})")
    print(f"  warm:                      median {w:.2f} s ({', '.join(f'{t:.2f}' for t in warm)})")
    print(f"  first run / warm run: {c / w:.1f}")
    return _figures.figure(
        f"first `compliant-ilc swingup`, empty compile cache (median of {rounds})",
        c,
        f"the same command, kernels cached (median of {rounds})",
        w,
    )


if __name__ == "__main__":
    main()
