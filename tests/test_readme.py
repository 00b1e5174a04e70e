"""The README's Python examples run as written."""

import pathlib
import re

import matplotlib
import pytest

matplotlib.use("Agg")

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


@pytest.mark.slow
def test_readme_python_blocks_run():
    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "no python examples found"
    ns: dict = {}
    for code in blocks:
        exec(compile(code, str(README), "exec"), ns)
    learner = ns.get("learner")
    assert learner is not None and learner.iteration == 3 + 4  # by hand, then run_learning's updates
    res = ns["res"]
    assert res.method == "" and not res.diverged
    assert res.rms[-1] < 0.03  # measured angles with 0.01 rad encoder noise
