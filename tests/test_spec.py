"""The run spec: checked once when built, its dict and TOML forms, and swing_up run from it."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib

import numpy as np
import pytest
from conftest import run_cli

import compliant_ilc as ci
from compliant_ilc.ilc.spec import GROUP_KEYWORDS, SPEC_KEYWORDS


def _qbmove():
    return ci.ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(20.0), payload=0.25)


SPECS = {
    "default": lambda: ci.SwingUpSpec(ci.ArmParams.paper(2)),
    "tip": lambda: ci.SwingUpSpec.from_keywords(3, output="tip", method="norm-optimal", hold=1.0, refine=False),
    "weights": lambda: ci.SwingUpSpec.from_keywords(2, output=[1.0, 0.4], noise=0.01, uncertainty=0.25, seed=4),
    "testbed": lambda: ci.SwingUpSpec.from_keywords(
        _qbmove(),
        nominal="linear-springs",
        lab="testbed",
        fb_gains="design",
        ff_gains=[(50, 5, 0.1), (100, 10, 0.1)],
        initial_guess="reference",
        tf=3.0,
    ),
    "given-nominal": lambda: ci.SwingUpSpec.from_keywords(
        2, nominal=ci.ArmParams.paper(2).replace(masses=(0.6, 0.5)), method="p-type", kp=10.0, q_filter=2.0
    ),
    "disturbed": lambda: ci.SwingUpSpec.from_keywords(
        2, disturbance=ci.InputDisturbance(amplitude=0.05, seed=3), lab=ci.Lab(delay=0.002), iterations=3
    ),
}


@pytest.mark.parametrize("name", sorted(SPECS))
def test_dict_json_and_toml_give_the_spec_back(name):
    spec = SPECS[name]()
    d = spec.to_dict()
    assert ci.SwingUpSpec.from_dict(d) == spec
    assert ci.SwingUpSpec.from_dict(json.loads(json.dumps(d, allow_nan=False))) == spec
    assert ci.SwingUpSpec.from_dict(tomllib.loads(spec.to_toml())) == spec


def test_files_of_either_form_are_read(tmp_path):
    spec = SPECS["testbed"]()
    (tmp_path / "run.toml").write_text(spec.to_toml())
    (tmp_path / "config.json").write_text(json.dumps(spec.to_dict()))
    assert ci.SwingUpSpec.from_file(tmp_path / "run.toml") == spec
    assert ci.SwingUpSpec.from_file(tmp_path / "config.json") == spec
    (tmp_path / "bad.toml").write_text("[arm\n")
    with pytest.raises(ValueError, match="bad.toml: not a readable TOML"):
        ci.SwingUpSpec.from_file(tmp_path / "bad.toml")
    with pytest.raises(ValueError, match="missing.toml: cannot be read"):
        ci.SwingUpSpec.from_file(tmp_path / "missing.toml")


def test_the_spec_resolves_the_feedback_mode_and_normalizes_values():
    assert ci.SwingUpSpec.from_keywords(2).feedback.mode == "model"
    assert ci.SwingUpSpec.from_keywords(_qbmove(), lab="testbed").feedback.mode == "measured"
    assert ci.SwingUpSpec.from_keywords(_qbmove(), lab="ideal").feedback.mode == "model"
    s = ci.SwingUpSpec.from_keywords(2, output=np.array([1, 0.5]), ff_gains=[50, 5, 1], fb_gains=[1, 2, 3])
    assert s.output == (1.0, 0.5) and s.learning.options["ff_gains"] == (50.0, 5.0, 1.0)
    assert s.feedback.gains == (1.0, 2.0, 3.0) and s.learning.ff_candidates is None
    assert s.resolved().task.samples == 5001 and s.nominal_model() is s.arm


@pytest.mark.parametrize(
    "keywords, word",
    [
        (dict(tf=-1.0), "tf"),
        (dict(tf="1"), "tf"),
        (dict(hold=math.inf), "hold"),
        (dict(tf=1e308), "samples"),
        (dict(dt=1e-320), "samples"),
        (dict(settle=1e308), "settle"),
        (dict(iterations=0), "iterations"),
        (dict(seed=-1), "seed"),
        (dict(uncertainty=1.0), "uncertainty"),
        (dict(noise=-0.1), "noise"),
        (dict(output=[1.0, 2.0, 3.0]), "weights"),
        (dict(output="elbow"), "output"),
        (dict(method="q-learning"), "method"),
        (dict(epsilon=1.5), "epsilon"),
        (dict(fb_gains="designed"), "fb_gains"),
        (dict(mode="guessed"), "mode"),
        (dict(keep_trials="some"), "keep_trials"),
        (dict(engine="bullet"), "engine"),
        (dict(nominal="springs"), "nominal"),
        (dict(nominal=ci.ArmParams.paper(3)), "nominal"),
        (dict(ff_gains=[(1, 2, 3), (4, 5, 6)]), "several triples"),
        (dict(lab=ci.Lab(delay=0.0015)), "whole number"),
        (dict(disturbance="pulses"), "disturbance"),
    ],
)
def test_bad_values_are_refused_when_the_spec_is_built(keywords, word):
    with pytest.raises(ValueError, match=word):
        ci.SwingUpSpec.from_keywords(2, **keywords)


def test_unknown_keywords_and_options_are_type_errors():
    with pytest.raises(TypeError, match="'gain' is not an option of any learning method.*keywords of swing_up itself"):
        ci.SwingUpSpec.from_keywords(2, gain=2.0)
    with pytest.raises(TypeError, match="kp"):
        ci.SwingUpSpec.from_keywords(2, method="paper", kp=1.0)
    with pytest.raises(TypeError, match="with a SwingUpSpec, give no keywords"):
        ci.swing_up(ci.SwingUpSpec(ci.ArmParams.paper(2)), tf=2.0)
    with pytest.raises(TypeError, match="'tff' is not a keyword"):
        ci.SwingUpSpec(ci.ArmParams.paper(2)).replace(tff=2.0)
    with pytest.raises(ValueError, match="limited to 40"):
        ci.SwingUpSpec.from_keywords(100_000_000)  # refused before the arm is built


def test_a_file_with_an_unknown_or_bad_key_is_refused_naming_it():
    d = ci.SwingUpSpec(ci.ArmParams.paper(2)).to_dict()
    with pytest.raises(ValueError, match="unknown key 'bogus'"):
        ci.SwingUpSpec.from_dict(dict(d, bogus=1))
    with pytest.raises(ValueError, match="task: unknown key 'tff'"):
        ci.SwingUpSpec.from_dict(dict(d, task={"tff": 2.0}))
    with pytest.raises(ValueError, match="spec: task: tf must be positive"):
        ci.SwingUpSpec.from_dict(dict(d, task={"tf": -2.0}))
    with pytest.raises(ValueError, match="needs an arm"):
        ci.SwingUpSpec.from_dict({"task": {"tf": 2.0}})
    with pytest.raises(ValueError, match="version 7"):
        ci.SwingUpSpec.from_dict(dict(d, version=7))
    # a key left out takes its default
    assert ci.SwingUpSpec.from_dict({"arm": d["arm"], "task": {"tf": 2.0}}).task == ci.TaskSpec(tf=2.0)


def test_replace_changes_fields_by_their_flat_keywords_and_checks_again():
    s = ci.SwingUpSpec(ci.ArmParams.paper(2))
    r = s.replace(tf=2.0, method="p-type", iterations=3)
    assert (r.task.tf, r.learning.method, r.run.iterations) == (2.0, "p-type", 3) and s.task.tf == 5.0
    with pytest.raises(ValueError, match="tf"):
        s.replace(tf=0.0)


def test_every_flat_keyword_of_swing_up_sets_a_field():
    spec_fields = {f.name for f in dataclasses.fields(ci.SwingUpSpec)}
    assert set(SPEC_KEYWORDS) <= spec_fields
    spec = ci.SwingUpSpec(ci.ArmParams.paper(1))
    for group, name in GROUP_KEYWORDS.values():
        assert name in {f.name for f in dataclasses.fields(type(getattr(spec, group)))}


def test_a_run_is_reproducible_from_its_config_json_alone(tmp_path):
    """swing_up(spec) and swing_up(keywords) give the same numbers, and the run's config.json gives them again."""
    kw = dict(
        tf=2.0, iterations=3, noise=0.01, uncertainty=0.2, seed=5, initial_guess="computed-torque", method="paper"
    )
    a = ci.swing_up(2, **kw)
    spec = ci.SwingUpSpec.from_dict(json.loads(json.dumps(a.config)))
    assert spec == ci.SwingUpSpec.from_keywords(2, **kw).resolved()
    b = ci.swing_up(spec)
    np.testing.assert_array_equal(a.rms, b.rms)
    np.testing.assert_array_equal(a.trials[-1].u, b.trials[-1].u)
    assert a.design["weights"] == b.design["weights"] and a.design["method_options"] == b.design["method_options"]


def test_the_phases_one_by_one_give_the_run_of_swing_up():
    spec = ci.SwingUpSpec.from_keywords(2, tf=2.0, iterations=2, method="paper")
    design = ci.ilc.design_run(spec)
    controller = ci.ilc.build_controller(spec, design)
    plant = ci.ilc.build_plant(spec, design, controller)
    res = ci.ilc.run_phase(spec, design, controller, plant)
    ref = ci.swing_up(spec)
    np.testing.assert_array_equal(res.rms, ref.rms)
    assert res.diagnostics == ref.diagnostics and res.config == spec.resolved().to_dict()
    assert design.C.shape == (1, 2) and design.yd.shape == (2001, 3, 1) and controller.setup.feedback is not None


def test_cli_print_config_and_config_round_trip(tmp_path):
    code, out, err = run_cli(["swingup", "--tf", "2", "--iterations", "2", "--output", "tip", "--print-config"])
    assert code == 0 and err == ""
    spec = ci.SwingUpSpec.from_dict(tomllib.loads(out))
    assert spec == ci.SwingUpSpec.from_keywords(2, tf=2.0, iterations=2, output="tip")
    (tmp_path / "run.toml").write_text(out)
    # flags given besides --config change it, the rest is the file's
    code, out2, err = run_cli(["swingup", "--config", str(tmp_path / "run.toml"), "--seed", "3", "--print-config"])
    assert code == 0 and ci.SwingUpSpec.from_dict(tomllib.loads(out2)) == spec.replace(seed=3)
    code, out3, err = run_cli(["swingup", "--config", str(tmp_path / "run.toml"), "--dofs", "3", "--print-config"])
    assert code == 0 and ci.SwingUpSpec.from_dict(tomllib.loads(out3)).arm.n == 3
    code, out4, err = run_cli(
        ["swingup", "--config", str(tmp_path / "run.toml"), "--method", "p-type", "--kp", "5", "--print-config"]
    )
    assert code == 0 and tomllib.loads(out4)["learning"] == {
        "method": "p-type",
        "initial_guess": "auto",
        "options": {"kp": 5.0},
    }


def test_cli_runs_a_config_json_again_to_the_same_numbers(tmp_path):
    argv = ["swingup", "--method", "paper", "--tf", "2", "--iterations", "2", "--quiet", "--no-plots"]
    code, out, err = run_cli(argv + ["--out", str(tmp_path / "a")])
    assert code in (0, 1), err
    cfg = tmp_path / "a" / "config.json"
    code, out, err = run_cli(["swingup", "--config", str(cfg), "--quiet", "--no-plots", "--out", str(tmp_path / "b")])
    assert code in (0, 1), err
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert a["rms"] == b["rms"] and a["config"] == b["config"] == json.loads(cfg.read_text())


@pytest.mark.parametrize(
    "argv, word",
    [
        (["--config", "nowhere.toml"], "--config: nowhere.toml: cannot be read"),
        (["--tf", "-1"], "--tf"),
        (["--epsilon", "1"], "--epsilon"),
        (["--uncertainty", "1.2"], "--uncertainty"),
    ],
)
def test_cli_spec_errors_are_one_line_naming_the_flag(argv, word):
    code, out, err = run_cli(["swingup", *argv, "--print-config"])
    assert code == 2 and out == "" and err.count("\n") == 1 and word in err, err


def test_a_run_reports_the_stiffness_change_of_the_feedback_that_ran(tmp_path):
    res = ci.swing_up(2, tf=2.0, iterations=2, method="paper")
    sc = ci.stiffness_change(
        res.plant,
        res.trials[-1],
        nominal=res.nominal,
        output=res.C,
        feedback=res.feedback,
        reference=res.yd,
        max_samples=200,
    )
    assert res.stiffness_change == {"mean": float(sc.mean), "max": float(sc.max)}
    assert 0 < res.stiffness_change["mean"] <= res.stiffness_change["max"]
    code, out, err = run_cli(
        [
            "swingup",
            "--method",
            "paper",
            "--tf",
            "2",
            "--iterations",
            "2",
            "--quiet",
            "--no-plots",
            "--out",
            str(tmp_path),
        ]
    )
    assert json.loads((tmp_path / "summary.json").read_text())["stiffness_change"].keys() == {"mean", "max"}
    assert ci.swing_up(2, tf=2.0, iterations=1, fb_scale=0.0).stiffness_change is None  # no feedback


def test_a_laboratory_delay_longer_than_the_trial_is_refused():
    with pytest.raises(ValueError, match="delay = 1e\\+09 s is longer than the trial"):
        ci.SwingUpSpec.from_keywords(2, lab=ci.Lab(delay=1e9), tf=2.0)
    code, out, err = run_cli(["swingup", "--lab", "testbed", "--lab-scale", "delay=1e12", "--print-config"])
    assert code == 2 and err.count("\n") == 1 and "longer than the trial" in err


def test_a_learning_lead_longer_than_the_trial_is_refused_before_any_work(tmp_path):
    for method in ("p-type", "pd-type"):
        with pytest.raises(ValueError, match="lead = 1e\\+06 s is longer than the trial \\(tf \\+ hold = 2.5 s\\)"):
            ci.SwingUpSpec.from_keywords(2, method=method, lead=1e6, tf=2.0, hold=0.5)
    ci.SwingUpSpec.from_keywords(2, method="p-type", lead=2.5, tf=2.0, hold=0.5)  # the whole trial is a lead
    code, out, err = run_cli(["swingup", "--method", "p-type", "--lead", "1e6", "--out", str(tmp_path / "o")])
    assert code == 2 and err.count("\n") == 1 and err.startswith("compliant-ilc: error: --lead = 1e+06 s"), err
    assert not (tmp_path / "o").exists()


def test_no_q_filter_is_0_or_none_and_survives_toml(tmp_path):
    """A classic law's Q filter switched off: None or 0 in Python, 0 on the command line and in TOML.

    TOML has no null: the spec once refused to be written as TOML with the filter off, and the
    command line took a negative corner as "off" where Python refused it.
    """
    from compliant_ilc.ilc.spec import SwingUpSpec

    assert ci.PTypeOptions(q_filter=0).q_filter is None and ci.PTypeOptions(q_filter=None).q_filter is None
    spec = SwingUpSpec.from_keywords(2, method="p-type", q_filter=0)
    assert spec.learning.options == {"q_filter": None}
    path = tmp_path / "spec.toml"
    path.write_text(spec.to_toml())
    assert "q_filter = 0.0" in path.read_text()
    assert SwingUpSpec.from_file(path).learning.options == {"q_filter": None}
    with pytest.raises(ValueError, match="q_filter must be non-negative"):
        SwingUpSpec.from_keywords(2, method="p-type", q_filter=-1.0)
    code, _, err = run_cli(["swingup", "--method", "p-type", "--q-filter", "-1", "--print-config"])
    assert code == 2 and "--q-filter must be non-negative" in err


def test_an_output_without_weight_on_the_driven_joint_is_refused_before_any_work():
    """``output=(0, 1)`` on the paper's arm (joint 1 driven): refused by the spec as the analysis refuses it.

    It ran 15 trials that did nothing: its reference is 0 hanging and upright (q2 = 0 both), so
    every RMS was 0 while the arm hung.
    """
    from compliant_ilc.ilc.spec import SwingUpSpec

    with pytest.raises(ValueError, match="weights on the actuated joints are singular"):
        SwingUpSpec.from_keywords(2, output=[0.0, 1.0])
    with pytest.raises(ValueError, match="weights on the actuated joints are singular"):
        ci.analyze(ci.ArmParams.paper(2), output=[0.0, 1.0])
    SwingUpSpec.from_keywords(2, output=[1.0, 0.0])  # the driven joint alone is an output
