"""Run the benchmarks and write their headline figures as the speed table of the docs.

Usage::

    python benchmarks/speed_table.py              # run them, print the table, rewrite the pages
    python benchmarks/speed_table.py --print      # run them and print the table only
    python benchmarks/speed_table.py --from DIR   # the table of figures written before (DIR/*.json)

Each benchmark of :data:`RUNS` (with the arguments there: short forms where a full run takes long)
runs as its own process with ``--json``; the figures it writes (``_figures.py``) become the rows
of one table: what was timed, its time, what it is compared with, and the ratio.
The table goes between the ``<!-- speed-table -->`` and ``<!-- /speed-table -->`` lines of
``README.md`` and ``docs/guide/speed.md``, headed by the date, the machine and its load while the
benchmarks ran, so every figure there says where it comes from. Not a test: the times depend
on the machine and on what else runs on it.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
PAGES = (os.path.join(ROOT, "README.md"), os.path.join(ROOT, "docs", "guide", "speed.md"))
START, END = "<!-- speed-table -->", "<!-- /speed-table -->"

#: The benchmarks and the arguments of their quick forms, in the order of the table.
RUNS = (
    ("bench_simulator.py", ["--repeats", "5"]),
    ("bench_learning.py", []),
    ("bench_sensitivity.py", ["--quick"]),
    ("bench_design.py", ["--repeats", "3"]),
    ("bench_startup.py", ["--runs", "5", "--swingup", "2"]),
    ("bench_campaign.py", ["--methods", "paper,p-type", "--draws", "2", "--cases", "8"]),
)


def run_all(directory: str) -> list[dict]:
    """Run every benchmark of :data:`RUNS` with ``--json`` into ``directory``; their documents."""
    docs = []
    for script, args in RUNS:
        path = os.path.join(directory, script.replace(".py", ".json"))
        print(f"running {script} {' '.join(args)}", file=sys.stderr, flush=True)
        subprocess.run(
            [sys.executable, os.path.join(HERE, script), *args, "--json", path], check=True, stdout=subprocess.DEVNULL
        )
        with open(path) as fh:
            docs.append(json.load(fh))
    return docs


def _time(seconds: float) -> str:
    if seconds >= 1.0:
        return f"{seconds:.1f} s"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.1f} ms"
    return f"{seconds * 1e6:.0f} µs"


def table(docs: list[dict]) -> str:
    """The markdown table of the benchmarks' figures, with a line naming date, machine and load."""
    m = docs[0]["machine"]
    dates = sorted({d["date"] for d in docs})
    loads = [d["machine"]["load"] for d in docs if d["machine"].get("load") is not None]
    span = f"{min(loads):.1f}" if loads and f"{min(loads):.1f}" == f"{max(loads):.1f}" else None
    load = (f", load average {span or f'{min(loads):.1f} to {max(loads):.1f}'} while they ran") if loads else ""
    lines = [
        f"Measured {' to '.join(dates[:: max(len(dates) - 1, 1)])} by `python benchmarks/speed_table.py` on "
        f"{m['cpu']} ({m['cores']} logical CPUs, {m['usable']} usable; {m['system']}), Python {m['python']}, "
        f"numpy {m['numpy']}, numba {m['numba']}{load}. Each time is the best of a few repeats after a "
        "warm-up (the design phase and the campaign: one timed run; the commands: medians of whole "
        "processes, as their rows say); the ratio is to the floor it is compared with, timed in the "
        "same run of the benchmark.",
        "",
        "| what | time | compared with | its time | ratio |",
        "|---|---|---|---|---|",
    ]
    for d in docs:
        for f in d["figures"]:
            if f["against"] is None:
                lines.append(f"| {f['what']} | {_time(f['seconds'])} | | | |")
            else:
                ratio = f["seconds"] / f["against_seconds"]
                if ratio < 0.1:  # far faster than its floor: say how many times
                    r = f"1/{1 / ratio:.0f}x"
                else:
                    r = f"{ratio:.2f}x" if ratio < 10 else f"{ratio:.0f}x"
                lines.append(
                    f"| {f['what']} | {_time(f['seconds'])} | {f['against']} | {_time(f['against_seconds'])} | {r} |"
                )
    return "\n".join(lines) + "\n"


def rewrite(path: str, text: str) -> None:
    """Replace what is between the markers of ``path`` with ``text`` (an error without both markers)."""
    with open(path) as fh:
        page = fh.read()
    head, start, rest = page.partition(START)
    _, end, tail = rest.partition(END)
    if not start or not end:
        raise SystemExit(f"{path}: no {START} ... {END} lines to write the table between")
    with open(path, "w") as fh:
        fh.write(f"{head}{START}\n{text}{END}{tail}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--print", action="store_true", help="print the table, do not rewrite the pages")
    ap.add_argument("--from", dest="source", metavar="DIR", help="the figures in DIR/*.json instead of new runs")
    args = ap.parse_args(argv)
    if args.source:
        order = {script.replace(".py", ".json"): i for i, (script, _) in enumerate(RUNS)}
        paths = sorted(glob.glob(os.path.join(args.source, "*.json")), key=lambda p: order.get(os.path.basename(p), 99))
        docs = []
        for p in paths:
            with open(p) as fh:
                docs.append(json.load(fh))
        if not docs:
            raise SystemExit(f"{args.source}: no benchmark figures (*.json)")
    else:
        with tempfile.TemporaryDirectory() as d:
            docs = run_all(d)
    text = table(docs)
    print(text)
    if not args.print:
        for page in PAGES:
            rewrite(page, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
