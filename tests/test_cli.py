"""The command line: a thin layer over the API; bad input exits 2 with one line on stderr."""

import json
import os
import subprocess
import sys

import pytest
from conftest import run_cli

from compliant_ilc.cli._names import ENGINES, LAB_EFFECTS, LAB_SCALABLE, LABS, METHODS

SRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")
ENV = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))


def test_swingup_writes_outputs_and_json(tmp_path):
    js = tmp_path / "s.json"
    code, out, err = run_cli(
        [
            "swingup",
            "--iterations",
            "4",
            "--tf",
            "3",
            "--out",
            str(tmp_path / "run"),
            "--json",
            str(js),
            "--quiet",
            "--no-plots",
        ]
    )
    assert code == 0, err
    assert "iter" in out and "RMS" in out
    d = json.loads(js.read_text())
    for key in ("rms", "final_q", "diverged", "diagnostics"):
        assert key in d
    assert len(d["rms"]) == 4 and d["diverged"] is False and len(d["final_q"]) == 2
    assert d["rms"][-1] < d["rms"][0]
    files = set(os.listdir(tmp_path / "run"))
    assert {"config.json", "summary.json", "data.npz"} <= files
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["rms"] == d["rms"]


def test_tip_output_reports_divergence(tmp_path):
    """The paper's law on the tip (non-minimum phase, A6 fails) diverges, and says so."""
    code, out, err = run_cli(
        [
            "swingup",
            "--method",
            "paper",
            "--output",
            "tip",
            "--iterations",
            "3",
            "--out",
            str(tmp_path),
            "--quiet",
            "--no-plots",
            "--json",
            str(tmp_path / "t.json"),
        ]
    )
    assert code == 1  # did not swing up
    assert "DIVERGED" in out
    assert json.loads((tmp_path / "t.json").read_text())["diverged"] is True


@pytest.mark.parametrize(
    "argv",
    [
        ["swingup", "--dofs", "0"],
        ["swingup", "--tf", "0"],
        ["swingup", "--tf", "-2"],
        ["swingup", "--output", "1,2,3"],
        ["swingup", "--output", "0,0"],
        ["swingup", "--output", "1,nan"],
        ["swingup", "--noise", "nan"],
        ["swingup", "--iterations", "-1"],
        ["swingup", "--fb-gains", "1,2"],
        ["swingup", "--ff-gains", "1,2,3,4"],
        ["swingup", "--ff-gains", "50,5,1", "100,10,1"],  # candidates need --fb-gains design
        ["swingup", "--fb-gains", "design", "--ff-gains", "50,5,1", "100,10"],
        ["swingup", "--fb-gains", "design", "--method", "norm-optimal", "--ff-gains", "50,5,1", "100,10,1"],
        ["swingup", "--epsilon", "1"],
        ["swingup", "--epsilon", "-0.1"],
        ["swingup", "--noise", "-0.1"],
        ["swingup", "--uncertainty", "1.2"],
        ["swingup", "--dt", "0"],
        ["swingup", "--plant", "steel"],
        ["swingup", "--theta-s", "20"],
        ["nonsense"],
    ],
)
def test_bad_input_exits_2_with_one_line(argv):
    code, out, err = run_cli(argv)
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("compliant-ilc: error:"), err
    assert "Traceback" not in err


def test_console_script_bad_input_no_traceback():
    p = subprocess.run(
        [sys.executable, "-m", "compliant_ilc.cli", "swingup", "--tf", "-1"], capture_output=True, text=True
    )
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "--tf" in p.stderr


def test_nominal_from_a_json_file(tmp_path):
    """--nominal FILE.json: the controller learns on that arm (e.g. the output of 'identify')."""
    from compliant_ilc import ArmParams

    heavier = ArmParams.paper(2).replace(masses=(0.6, 0.6))
    (tmp_path / "fit.json").write_text(json.dumps({"arm": heavier.to_dict(), "residual_rms": 0.0}))
    js = tmp_path / "s.json"
    argv = ["swingup", "--iterations", "2", "--tf", "3", "--quiet", "--no-plots", "--json", str(js)]
    code, out, err = run_cli(argv + ["--out", str(tmp_path / "a"), "--nominal", str(tmp_path / "fit.json")])
    assert code in (0, 1), err
    d = json.loads(js.read_text())
    assert d["config"]["nominal"]["masses"] == [0.6, 0.6]
    code, out, err = run_cli(argv + ["--out", str(tmp_path / "b"), "--nominal", str(tmp_path / "missing.json")])
    assert code == 2 and "--nominal" in err and err.count("\n") == 1
    (tmp_path / "bad.json").write_text('{"arm": {"masses": [1.0]}}')
    code, out, err = run_cli(argv + ["--out", str(tmp_path / "c"), "--nominal", str(tmp_path / "bad.json")])
    assert code == 2 and "--nominal" in err and err.count("\n") == 1


@pytest.mark.parametrize(
    "argv, flag, known",
    [
        (["swingup", "--method", "bogus"], "--method", METHODS),
        (["swingup", "--method", "bogus", "--kp", "1"], "--method", METHODS),
        (["swingup", "--engine", "bogus"], "--engine", ENGINES),
        (["swingup", "--lab", "bogus"], "--lab", LABS),
        (["swingup", "--lab", "testbed", "--lab-without", "bogus"], "--lab-without", LAB_EFFECTS),
        (["campaign", "--methods", "paper,bogus"], "--methods", METHODS),
    ],
)
def test_an_unknown_name_is_refused_naming_the_known_ones(argv, flag, known, tmp_path):
    """The parser takes any name; the registry or the table behind the option refuses it, in one line."""
    extra = ["--print-config"] if argv[0] == "swingup" else []
    code, out, err = run_cli(argv + extra + ["--out", str(tmp_path / "out")])
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert err.startswith(f"compliant-ilc: error: {flag}") and "bogus" in err
    assert all(repr(name) in err or name in err for name in known), err
    assert not (tmp_path / "out").exists()


def test_the_names_in_the_help_are_the_tables():
    """The names --help lists (held apart so that the parser imports no numerics) are the tables' own."""
    from compliant_ilc.ilc import method_names
    from compliant_ilc.simulate import engines
    from compliant_ilc.system import lab

    assert METHODS == method_names()
    assert ENGINES == tuple(engines.ENGINES)
    assert LABS == tuple(lab.LABS)
    assert LAB_EFFECTS == tuple(lab.EFFECTS)
    assert LAB_SCALABLE == tuple(lab.SCALABLE)


def test_help_and_version_import_no_numerics():
    """--help, --version and every command's --help build the parser without numpy, numba, scipy or matplotlib."""
    code = """
import contextlib, io, sys
from compliant_ilc.cli import build_parser
for argv in (["--help"], ["--version"], ["swingup", "--help"], ["analyze", "--help"], ["reproduce", "--help"],
             ["campaign", "--help"], ["identify", "--help"]):
    text = io.StringIO()
    with contextlib.redirect_stdout(text), contextlib.suppress(SystemExit):
        build_parser().parse_args(argv)
    assert text.getvalue().strip(), argv
print(sorted({m.partition(".")[0] for m in sys.modules} & {"numpy", "numba", "scipy", "matplotlib"}))
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV)
    assert p.returncode == 0 and p.stdout.strip() == "[]", p.stdout + p.stderr
    p = subprocess.run(
        [sys.executable, "-m", "compliant_ilc", "swingup", "--help"], capture_output=True, text=True, env=ENV
    )
    names = "--method {" + ",".join(("auto", *METHODS)) + "}"
    assert p.returncode == 0 and names in p.stdout and "exit status" in p.stdout


def test_a_run_that_draws_nothing_imports_neither_matplotlib_nor_scipy_signal(tmp_path):
    """``swing_up`` from Python imports matplotlib and scipy.signal only when a figure or a filter needs them.

    Importing them took 1.3 s of the 3.5 s of a default run from a fresh interpreter (the speed
    guide); a figure drawn afterwards still imports matplotlib, and a smoothing or filter scipy.signal.
    """
    code = """
import sys
import compliant_ilc as ci
r = ci.swing_up(ci.ArmParams.paper(2), output=[1.0, 0.5], iterations=2, tf=1.0)
ci.RunDirectory(sys.argv[1])  # lists the figures' files by name
print(sorted(m for m in ("matplotlib", "scipy.signal", "scipy.stats") if m in sys.modules))
r.plot("rms")
from compliant_ilc.ilc.paper import smoothed_derivatives
smoothed_derivatives(r.trials[-1].y[:, 0, :], 1e-3)
print(sorted(m for m in ("matplotlib", "scipy.signal") if m in sys.modules))
"""
    p = subprocess.run([sys.executable, "-c", code, str(tmp_path / "run")], capture_output=True, text=True, env=ENV)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split("\n")[:2] == ["[]", "['matplotlib', 'scipy.signal']"], p.stdout + p.stderr


def test_a_list_of_numbers_that_starts_negative_is_a_value():
    """``--output -1,-0.4`` is the option's value, as ``--output=-1,-0.4`` (argparse took it for an option)."""
    code, out, err = run_cli(["swingup", "--output", "-1,-0.4", "--print-config"])
    assert code == 0 and "output = [-1.0, -0.4]" in out, err
    code, out, err = run_cli(["swingup", "--fb-gains", "-1e2,4e1,1", "--print-config"])
    assert code == 2 and "fb-gains" in err and "expected one argument" not in err, err
