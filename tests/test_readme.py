"""The Python examples of the README and of the user guide run on their own, as written.

Each ```python block runs in a fresh namespace, in a temporary working directory, and prints what
the text around it says.
"""

import pathlib
import re

import matplotlib
import pytest

matplotlib.use("Agg")

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
GUIDE = sorted((ROOT / "docs" / "guide").glob("*.md"))


def _blocks(path: pathlib.Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


BLOCKS = [
    pytest.param(path, k, code, id=f"{path.relative_to(ROOT)}-{k}")
    for path in (README, *GUIDE)
    for k, code in enumerate(_blocks(path))
]


def _run(path: pathlib.Path, code: str) -> dict:
    ns: dict = {"__name__": "__main__"}
    exec(compile(code, str(path), "exec"), ns)
    return ns


def test_there_are_examples():
    assert _blocks(README), "the README shows no Python example"
    assert any(_blocks(p) for p in GUIDE), "the user guide shows no Python example"


@pytest.mark.slow
@pytest.mark.parametrize("path, k, code", BLOCKS)
def test_python_block_runs_on_its_own(path, k, code, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    ns = _run(path, code)
    out = capsys.readouterr().out
    if path == README:
        # the README: "it prints the learning table, then final RMS 2.2e-04 rad; swung up: yes"
        assert "final RMS 2.2e-04 rad; swung up: yes" in out
        assert ns["res"].swung_up()
    if "learner" in ns:  # the guide's own-robot example
        learner, res = ns["learner"], ns["res"]
        assert learner.iteration == 3 + 4  # by hand, then run_learning's updates
        assert res.method == "" and not res.diverged
        assert res.rms[-1] < 0.03  # the measured output, with 0.01 rad of encoder noise
        assert out.rstrip().splitlines()[-1].startswith("swung up: no")  # as the guide says, and why


def _speed_table(path: pathlib.Path) -> str:
    text = path.read_text()
    start, end = "<!-- speed-table -->\n", "<!-- /speed-table -->"
    assert start in text and end in text, f"{path.name} has no speed table block"
    return text.split(start, 1)[1].split(end, 1)[0]


def test_the_speed_tables_are_one_benchmark_run_with_its_date_and_machine():
    """The README's and the speed guide's tables are what ``benchmarks/speed_table.py`` wrote, together."""
    readme, guide = _speed_table(README), _speed_table(ROOT / "docs" / "guide" / "speed.md")
    assert readme == guide, "the README's speed table and the speed guide's differ: run benchmarks/speed_table.py"
    head = readme.splitlines()[0]
    assert re.match(r"Measured \d{4}-\d\d-\d\d", head) and "logical CPUs" in head and "numba" in head, head
    rows = [ln for ln in readme.splitlines() if ln.startswith("| ") and not ln.startswith("| what")]
    assert len(rows) >= 8, readme
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert re.fullmatch(r"[\d.]+ (s|ms|µs)", cells[1]), row
        if cells[2]:  # compared with a floor: its time and the ratio
            assert re.fullmatch(r"[\d.]+ (s|ms|µs)", cells[3]) and re.fullmatch(r"(1/)?[\d.]+x", cells[4]), row
