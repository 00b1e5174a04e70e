"""What "auto" in a spec resolves to (compliant_ilc.ilc.defaults), and that it is what runs."""

from __future__ import annotations

import json
import math
import tomllib

import pytest
from conftest import run_cli

import compliant_ilc as ci
from compliant_ilc.experiments.scenarios import scenarios
from compliant_ilc.ilc.defaults import TABLE_FB_GAINS, ff_choices


def _qbmove(deg=20.0, payload=0.25):
    return ci.ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(deg), payload=payload)


def test_on_the_plant_in_an_ideal_lab_the_defaults_are_the_papers_simulations():
    spec = ci.SwingUpSpec.from_keywords(2)
    r = spec.resolved()
    assert not spec.is_resolved and r.is_resolved and r.resolved() is r
    assert (r.learning.method, r.output, r.task.hold, r.learning.initial_guess) == ("paper", "auto", 0.0, "zero")
    assert r.feedback.gains == TABLE_FB_GAINS and r.identify == "off" and r.learning.options == {}
    assert any("minimum phase" in n for n in r.notes)


def test_under_the_testbed_on_linear_springs_the_defaults_are_the_tip_configuration():
    spec = ci.SwingUpSpec.from_keywords(_qbmove(), lab="testbed", nominal="linear-springs")
    r = spec.resolved()
    assert (r.learning.method, r.output, r.task.hold, r.learning.initial_guess) == (
        "norm-optimal",
        "tip",
        2.0,
        "reference",
    )
    assert r.feedback.gains == "design" and r.identify == 3 and r.feedback.mode == "measured"
    text = " ".join(r.notes)
    assert "(method and output auto)" in text and "(identify auto)" in text and "(fb_gains auto)" in text


def test_with_the_paper_law_under_the_testbed_the_learning_check_chooses_the_feedforward_gains():
    r = ci.SwingUpSpec.from_keywords(_qbmove(), lab="testbed", nominal="linear-springs", method="paper").resolved()
    assert r.output == "auto" and r.feedback.gains == "design" and r.identify == "off"
    assert r.learning.options["ff_gains"] == ff_choices((50.0, 5.0, 1.0))
    # an option of the paper's law given: its law on the designed output, the gains as given
    g = ci.SwingUpSpec.from_keywords(_qbmove(), lab="testbed", nominal="linear-springs", ff_gains=(50, 20, 0.5))
    g = g.resolved()
    assert g.learning.method == "paper" and g.output == "auto" and g.learning.options["ff_gains"] == (50, 20, 0.5)
    assert any("not the norm-optimal method's" in n for n in g.notes)


def test_method_auto_follows_the_outputs_zeros_at_the_upright():
    tip = ci.SwingUpSpec.from_keywords(2, output="tip").resolved()
    assert tip.learning.method == "norm-optimal" and tip.task.hold == 2.0
    zero = ci.analysis.linear.upright_zeros(tip.arm, ci.output_matrix(tip.arm, "tip"))
    assert zero.real.max() > 0 and f"{zero.real.max():+.3g}" in " ".join(tip.notes)
    assert ci.SwingUpSpec.from_keywords(2, output=[1.0, 0.4]).resolved().learning.method == "paper"


def test_given_fields_are_kept_and_a_wrong_option_names_the_chosen_law():
    r = ci.SwingUpSpec.from_keywords(
        _qbmove(), lab="testbed", nominal="linear-springs", method="paper", fb_gains=(20, 5, 0.1), hold=0.5
    ).resolved()
    assert r.feedback.gains == (20.0, 5.0, 0.1) and r.task.hold == 0.5 and r.learning.method == "paper"
    with pytest.raises(TypeError, match="epsilon is not an option of method 'norm-optimal'.*method='auto' chose"):
        ci.SwingUpSpec.from_keywords(2, output="tip", epsilon=0.5)
    with pytest.raises(TypeError, match="'gain' is not an option of any learning method"):
        ci.SwingUpSpec.from_keywords(2, gain=1.0)
    with pytest.raises(ValueError, match="identify"):
        ci.SwingUpSpec.from_keywords(2, identify=0)
    with pytest.raises(ValueError, match="beta"):
        ci.SwingUpSpec.from_keywords(2, beta=-1.0)


def test_a_version_1_config_reads_as_it_ran():
    """Written before "auto": every field explicit, no identification."""
    d = ci.SwingUpSpec.from_keywords(_qbmove(), nominal="linear-springs", output="tip").resolved().to_dict()
    d["version"] = 1
    d.pop("identify")
    assert ci.SwingUpSpec.from_dict(d).identify == "off"
    with pytest.raises(ValueError, match="version 7"):
        ci.SwingUpSpec.from_dict(dict(d, version=7))


@pytest.mark.parametrize("config", ["ours-output", "ours-tip", "paper"])
def test_a_reproduction_row_is_swingup_with_that_rows_flags(config):
    """The reproduction's emulated experiment is the command with Table I's data as flags, nothing more."""
    sc = {s.name: s for s in scenarios()}[f"fig5/exp-0.25kg-20deg/{config}"]
    argv = ["swingup", "--plant", "qbmove", "--theta-s", "20", "--payload", "0.25", "--tf", "3"]
    argv += ["--lab", "testbed", "--nominal", "linear-springs", "--noise", "0.002", "--initial-guess", "reference"]
    if config == "ours-output":
        argv += ["--method", "paper", "--ff-gains", "50,5,0.1", "100,10,0.1", "200,20,0.1"]
    elif config == "ours-tip":
        argv += ["--output", "tip", "--hold", "2"]
    else:
        argv += ["--output", "tip", "--method", "paper", "--fb-gains", "100,30,0.1", "--ff-gains", "50,5,0.1"]
    code, out, err = run_cli([*argv, "--print-config"])
    assert code == 0, err
    given = ci.SwingUpSpec.from_dict(tomllib.loads(out))
    assert given.resolved().to_dict() == sc.spec().resolved().to_dict()


def test_the_run_records_the_resolved_spec_and_the_cli_says_what_auto_chose(tmp_path):
    code, out, err = run_cli(
        ["swingup", "--tf", "3", "--iterations", "1", "--settle", "0", "--out", str(tmp_path), "--no-plots"]
    )
    assert code in (0, 1), err
    assert "Method paper (method auto)" in out
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["learning"]["method"] == "paper" and config["feedback"]["gains"] == list(TABLE_FB_GAINS)
    assert config["task"]["hold"] == 0.0 and config["identify"] == "off"


def test_a_transition_too_short_for_the_designed_output_to_end_at_rest_takes_the_tip():
    """At t_f = 2 s perfect tracking of the designed output leaves the paper's arm moving (ideal_tracking):
    the defaults take the tip with the norm-optimal method, which ends at rest; at 5 s the designed output."""
    short = ci.SwingUpSpec.from_keywords(2, tf=2.0).resolved()
    assert (short.learning.method, short.output, short.task.hold) == ("norm-optimal", "tip", 2.0)
    assert "moving at 0.21 rad/s" in short.notes[0]
    assert ci.SwingUpSpec.from_keywords(2, tf=5.0).resolved().learning.method == "paper"
    # given a law, or an option of one, the check does not decide
    assert ci.SwingUpSpec.from_keywords(2, tf=2.0, method="paper").resolved().output == "auto"
    assert ci.SwingUpSpec.from_keywords(2, tf=2.0, epsilon=0.8).resolved().learning.method == "paper"
    assert ci.SwingUpSpec.from_keywords(2, warm_start=1).resolved().learning.method == "norm-optimal"


def test_linear_springs_of_an_arm_with_linear_springs_is_the_plant():
    """``nominal="linear-springs"`` on the paper's linear-spring arm is the plant, and resolves as the plant does.

    The defaults once called it "not the plant" and chose the norm-optimal law on the tip output,
    three identification trials and a designed feedback for it.
    """
    from compliant_ilc.ilc.spec import SwingUpSpec

    arm = ci.ArmParams.paper(2)
    assert arm.linearized_springs() == arm
    a = SwingUpSpec.from_keywords(arm, nominal="linear-springs").resolved()
    b = SwingUpSpec.from_keywords(arm).resolved()
    assert (a.learning.method, a.output, a.identify) == (b.learning.method, b.output, b.identify)
