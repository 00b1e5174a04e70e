"""The README's Python examples run as written."""

import pathlib
import re

import matplotlib

matplotlib.use("Agg")

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_blocks_run():
    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "no python examples found"
    ns: dict = {}
    for code in blocks:
        exec(compile(code, str(README), "exec"), ns)
    learner = ns.get("learner")
    assert learner is not None and learner.iteration == 10
    trial, yd = ns["trial"], ns["yd"]
    rms = float(((trial.y[:, 0, 0] - yd[:, 0, 0]) ** 2).mean() ** 0.5)
    assert rms < 0.03
