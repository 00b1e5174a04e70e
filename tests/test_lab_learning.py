"""Learning on an emulated testbed: input limits respected, saturation reported, the nominal as a choice."""

import json
import math

import numpy as np
import pytest
from conftest import run_cli

from compliant_ilc import ArmParams, Lab, swing_up
from compliant_ilc.experiments.scenarios import TABLE_I
from compliant_ilc.ilc.lifted import clip_input
from compliant_ilc.model.elastic import QBMOVE_IOTA, QBMOVE_KAPPA

ROW = TABLE_I[2]  # the first emulated experiment: qbMove joints, theta_e input


def _experiment_arm():
    return ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(ROW.theta_s_deg), payload=ROW.payload)


def _run(lab, iterations=5, **kw):
    kw.setdefault("initial_guess", "zero")  # the tests' first trial is the feedback's alone
    return swing_up(
        _experiment_arm(),
        tf=ROW.tf[0],
        iterations=iterations,
        fb_gains=ROW.fb_gains,
        ff_gains=ROW.ff_gains,
        nominal="linear-springs",
        lab=lab,
        settle=0.0,
        **kw,
    )


def test_clip_input_gives_a_feasible_input_and_leaves_a_feasible_one_alone():
    rng = np.random.default_rng(0)
    dt = 1e-3
    u = np.cumsum(rng.normal(0.0, 0.02, (500, 1)), axis=0) + 0.5 * np.sin(np.arange(500) * dt * 20)[:, None]
    v, frac = clip_input(u, (-0.3, 0.4, 5.0), dt)
    assert v.min() >= -0.3 and v.max() <= 0.4 and np.abs(np.diff(v, axis=0)).max() <= 5.0 * dt + 1e-15
    assert 0.0 < frac < 1.0 and frac == pytest.approx(np.mean(np.any(v != u, axis=1)))
    w, frac2 = clip_input(v, (-0.3, 0.4, 5.0), dt)
    np.testing.assert_array_equal(w, v)
    assert frac2 == 0.0


def test_clip_input_equals_the_sample_by_sample_projection():
    """The compiled rate limit against the projection written sample by sample with numpy, two inputs."""
    rng = np.random.default_rng(1)
    dt, limits = 1e-3, (-0.5, 0.7, 8.0)
    u = np.cumsum(rng.normal(0.0, 0.01, (3000, 2)), axis=0)
    ref = np.clip(u, limits[0], limits[1])
    for k in range(1, ref.shape[0]):
        ref[k] = np.clip(ref[k], ref[k - 1] - limits[2] * dt, ref[k - 1] + limits[2] * dt)
    given = u.copy()
    v, frac = clip_input(u, limits, dt)
    np.testing.assert_array_equal(v, ref)
    np.testing.assert_array_equal(u, given)  # the input given is left as it was
    assert 0.0 < frac < 1.0


def test_a_testbed_run_learns_within_the_servo_limits():
    """The testbed: measured-mode feedback, every feedforward in the servo's range and rate, a sat column."""
    lab = Lab.testbed().scaled(servo_rate=0.125)  # 1 rad/s: below the reference's peak speed
    res = _run(lab)
    assert res.config["feedback"]["mode"] == "measured" and res.config["nominal"] == "linear-springs"
    assert res.config["lab"]["servo_rate"] == 1.0
    lo, hi = lab.servo_range
    for tr in res.trials:
        u_ff = tr.u_ff
        assert u_ff.min() >= lo and u_ff.max() <= hi
        assert np.abs(np.diff(u_ff, axis=0)).max() <= lab.servo_rate * 1e-3 * (1 + 1e-9)
        # what the servo applied: in range, and never faster than its rate
        assert tr.applied.min() >= lo and tr.applied.max() <= hi
        assert np.abs(np.diff(tr.applied, axis=0)).max() <= lab.servo_rate * 1e-3 * (1 + 1e-9)
    assert res.saturation is not None and res.saturation.shape == (res.iterations,)
    assert "sat" in res.summary() and res.to_dict()["saturation"] is not None
    assert any("projected its feedforward" in d for d in res.diagnostics)
    assert res.rms[-1] < 0.1 * res.rms[0]


def test_a_range_that_cannot_hold_the_upright_is_refused_before_any_trial():
    with pytest.raises(ValueError, match="servo_range"):
        _run(Lab(servo_range=(-1.0, 3.0)), iterations=1)
    with pytest.raises(ValueError, match="delay"):
        _run(Lab(delay=1.5e-3), iterations=1)


def test_norm_optimal_learns_under_a_torque_limit_below_its_unconstrained_peak():
    """End to end under a torque limit: every input within it, the upright still reached.

    The projection after each update keeps the input feasible whatever the step; that the step
    itself is the constrained optimum, better than clipping, is tested on a linear plant
    (``test_bounded_step_is_the_constrained_optimum_and_beats_clipping``).
    """
    arm = ArmParams.paper(2)
    res = swing_up(
        arm,
        output="tip",
        method="norm-optimal",
        tf=2.0,
        hold=1.0,
        iterations=3,
        lab=Lab(torque_limit=3.45),
        mode="model",
        settle=0.0,
        fb_gains=(200.0, 40.0, 1.0),
        initial_guess="zero",
    )
    for tr in res.trials:
        assert np.abs(tr.u_ff).max() <= 3.45 and np.abs(tr.applied).max() <= 3.45
    assert res.upright_error < 1e-3  # the limit costs tracking in the transition, not the upright
    assert res.saturation is not None and res.saturation.max() > 0.0


def test_linear_springs_nominal_is_the_zero_deflection_stiffness():
    arm = _experiment_arm()
    lin = arm.linearized_springs()
    k = 2 * QBMOVE_KAPPA * QBMOVE_IOTA * np.cosh(QBMOVE_KAPPA * np.asarray(arm.theta_s))
    np.testing.assert_allclose(lin.stiffness, k, rtol=1e-14)
    assert lin.input == arm.input and lin.elastic == "linear"
    # the stiffness of the law at zero deflection, by a central difference of tau_e
    h = 1e-6
    tau = arm.elastic_torque(np.array([h, h])) - arm.elastic_torque(np.array([-h, -h]))
    np.testing.assert_allclose(tau / (2 * h), k, rtol=1e-8)
    with pytest.raises(ValueError, match="nominal"):
        swing_up(_experiment_arm(), nominal="springs")


def test_cli_lab_flags(tmp_path):
    base = ["swingup", "--plant", "qbmove", "--theta-s", "20", "--tf", "3", "--quiet", "--no-plots"]
    js = tmp_path / "s.json"
    code, out, err = run_cli(
        base
        + ["--iterations", "2", "--lab", "testbed", "--lab-scale", "delay=2", "--lab-without", "friction"]
        + ["--nominal", "linear-springs", "--fb-gains", "20,5,0.1", "--ff-gains", "5,1,0.1"]
        + ["--out", str(tmp_path / "r"), "--json", str(js)]
    )
    assert code in (0, 1), err
    cfg = json.loads(js.read_text())["config"]
    assert cfg["feedback"]["mode"] == "measured" and cfg["lab"]["delay"] == pytest.approx(4e-3)
    assert cfg["lab"]["coulomb_friction"] == 0.0 and cfg["nominal"] == "linear-springs"
    for bad, word in [
        (["--lab-scale", "delay=2"], "need --lab"),
        (["--lab", "testbed", "--lab-scale", "delay=1.25"], "whole number"),
        (["--lab", "testbed", "--lab-scale", "bandwith=2"], "bandwith"),
        (["--lab", "testbed", "--lab-scale", "delay"], "EFFECT=FACTOR"),
        (["--lab", "testbed", "--lab-input-noise", "-1"], "input_noise"),
    ]:
        code, out, err = run_cli(base + bad + ["--out", str(tmp_path / "bad")])
        assert code == 2 and word in err and err.count("\n") == 1, (bad, err)


def test_norm_optimal_linearizes_through_the_laboratory():
    """The learner's model loop holds the servo, the delay line and the held command (not the range)."""
    lab = Lab(servo_bandwidth=60.0, delay=2e-3, controller_period=2e-3, torque_limit=5.0, coulomb_friction=0.005)
    res = swing_up(
        ArmParams.paper(2),
        output="tip",
        method="norm-optimal",
        tf=2.0,
        hold=0.5,
        iterations=2,
        lab=lab,
        settle=0.0,
        warm_start=1,
    )
    assert res.config["feedback"]["mode"] == "measured" and all(tr.ok for tr in res.trials)
    assert res.trials[0].lab_state.shape[1] == 1 + 2 * 2 + 1 + 1  # servo, delay line, command, counter
    assert res.rms[-1] < res.rms[0]
    assert res.model_estimates == []  # refine='auto' leaves the model alone under a laboratory


def test_a_long_delay_is_left_out_of_the_norm_optimal_model_with_a_note():
    from compliant_ilc.ilc.norm_optimal import MODEL_DELAY_SAMPLES, NormOptimalLearner
    from compliant_ilc.system.feedback import Feedback

    arm = ArmParams.paper(2)
    K = 501
    yd = np.zeros((K, 3, 1))
    fb = Feedback(mode="measured")
    short = NormOptimalLearner(arm, [[1.0, 1.0]], yd, 1e-3, np.zeros((K, 1)), 0.4, fb, lab=Lab(delay=2e-3))
    assert short._loop.nx == 2 * 2 + 3 + 2 * 2 and not short.notes
    d = (MODEL_DELAY_SAMPLES + 35) * 1e-3
    long = NormOptimalLearner(arm, [[1.0, 1.0]], yd, 1e-3, np.zeros((K, 1)), 0.4, fb, lab=Lab(delay=d))
    assert long._loop.nx == 2 * 2 + 3 and "leaves the delay out" in long.notes[0]
