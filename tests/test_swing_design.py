"""The feedback designed on the sampled closed loop along the swing (fb_gains="design")."""

from __future__ import annotations

import dataclasses
import json
import math

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from compliant_ilc.analysis.swing_design import design_swing_feedback  # noqa: E402
from compliant_ilc.experiments.reproduce import run_scenario  # noqa: E402
from compliant_ilc.experiments.scenarios import scenarios  # noqa: E402
from compliant_ilc.model.params import ArmParams  # noqa: E402
from compliant_ilc.simulate.trial import time_grid  # noqa: E402
from compliant_ilc.system.reference import MinimumJerk  # noqa: E402


def _pendulum(stiffness=0.2):
    """A 1-DoF arm whose spring is too weak to hold the upright alone (K < m g a)."""
    return ArmParams.paper(1, stiffness=[stiffness])


def _task(tf=1.0, dt=1e-3):
    t = time_grid(tf, dt)
    yd = MinimumJerk(y_i=(0.0,), y_f=(math.pi,), tf=tf, hold=0.0)(t, 2)
    return yd


def test_pendulum_design_matches_closed_form():
    arm = _pendulum()
    yd = _task()
    u0 = arm.stiffness[0] * yd[:, 0, :]  # the reference-like guess K y_d
    d = design_swing_feedback(arm, yd, u0, output=[1.0], mode="model", models=[arm], refine=10, beta=2.0)
    M = arm.inertias[0] + arm.masses[0] * arm.com[0] ** 2
    mga = arm.masses[0] * arm.gravity * arm.com[0]
    K, F = arm.stiffness[0], arm.damping[0]
    u0_, u1_, u2_ = d.feedback.gains
    # upright, continuous: (1 + Ups_2) M s^2 + (F + M Ups_1) s + (K - m g a + M Ups_0) = 0
    s = np.roots([(1 + u2_) * M, F + M * u1_, K - mga + M * u0_])
    assert d.abscissa == pytest.approx(float(np.max(s.real)), rel=2e-2, abs=2e-2)
    assert d.stable and d.margin >= d.min_margin
    # the mean decay along the trial is never below the worst window's, nor the margin
    assert d.decay == pytest.approx(-float(np.mean(d.window_growth)))
    assert d.decay >= -d.growth >= d.margin
    # Proposition 1 along the first trial: d u_fb / dq = (-M Ups_0 + Ups_2 (K + m g a cos q)) / (1 + Ups_2)
    from compliant_ilc.simulate.trial import simulate

    tr = simulate(arm, u0, output=[1.0], reference=yd, feedback=d.feedback)
    ks = np.arange(0, tr.t.size, max(1, tr.t.size // 200))
    q = tr.q[ks, 0]
    expect = np.abs((-M * u0_ + u2_ * (K + mga * np.cos(q))) / (1 + u2_))
    assert d.stiffness == pytest.approx(float(np.mean(expect)), rel=1e-3)
    assert d.stiffness_max == pytest.approx(float(np.max(expect)), rel=1e-3)
    assert d.within_beta and d.meets
    assert json.loads(json.dumps(d.to_dict(), allow_nan=False))["decay"] == pytest.approx(d.decay)
    fig = d.plot()
    line = fig.axes[0].get_lines()[1]  # after the zero line
    assert np.allclose(line.get_ydata()[: d.window_growth.size], d.window_growth)
    plt.close(fig)


def test_pendulum_no_gains_meet_both():
    # holding the upright needs M Ups_0 > m g a - K (about 0.26 N m/rad); beta = 0.1 forbids it
    arm = _pendulum()
    yd = _task()
    d = design_swing_feedback(
        arm, yd, arm.stiffness[0] * yd[:, 0, :], output=[1.0], mode="model", models=[arm], refine=5, beta=0.1
    )
    assert not d.meets
    assert not (d.stable and d.within_beta)
    assert "No gains found meet all requirements" in d.summary()


def test_refuses_bad_arguments():
    arm = _pendulum()
    yd = _task()
    u0 = np.zeros((yd.shape[0], 1))
    with pytest.raises(ValueError, match="u0"):
        design_swing_feedback(arm, yd, u0[:-1], output=[1.0])
    with pytest.raises(ValueError, match="sign"):
        design_swing_feedback(arm, yd, u0, output=[1.0], sign=0.5)
    with pytest.raises(ValueError, match="window"):
        design_swing_feedback(arm, yd, u0, output=[1.0], window=10.0)
    with pytest.raises(ValueError, match="fb_gains"):
        import compliant_ilc as ci

        ci.swing_up(arm, fb_gains="designed")


def test_experiment_row_swings_up_with_designed_gains():
    # the 16 deg, 5 s row without the testbed's servo, delay and friction (with them it tracks to
    # 7.3e-3 rad but drifts 0.19 rad in the settle)
    sc = next(s for s in scenarios() if s.name == "fig4/exp-0.35kg-16deg/ours-output")
    assert sc.kwargs["fb_gains"] == "design" and sc.kwargs["lab"] == "testbed"
    sc = dataclasses.replace(sc, kwargs={k: v for k, v in sc.kwargs.items() if k != "lab"})
    r = run_scenario(sc)
    assert r["swung_up"], r["stop_reason"]
    assert r["rms"][-1] <= 1e-2
    assert r["stiffness"][0] <= 2.0
    assert any("Feedback designed on the sampled closed loop" in x for x in r["diagnostics"])


def test_cli_prints_the_design_before_learning(tmp_path):
    import io

    from compliant_ilc.cli import main

    out, err = io.StringIO(), io.StringIO()
    js = tmp_path / "s.json"
    argv = ["swingup", "--fb-gains", "design", "--iterations", "2", "--tf", "2", "--out", str(tmp_path / "o")]
    code = main(argv + ["--no-plots", "--json", str(js)], out=out, err=err)
    text = out.getvalue()
    assert code in (0, 1), err.getvalue()
    assert text.index("Feedback designed on the sampled closed loop") < text.index("iter ")
    cfg = json.loads(js.read_text())["config"]
    assert cfg["fb_gains"] == "design" and cfg["fb_design"]["feedback"]["gains"] == cfg["feedback"]["gains"]
    code = main(["swingup", "--fb-gains", "designed"], out=io.StringIO(), err=err)
    assert code == 2


def test_tip_design_on_qbmove_joints_prefers_the_gamma_that_follows_their_stiffening():
    """For the tip (sign -1) both Gamma forms are searched: on qbMove joints, whose stiffness grows with
    the deflection mid-swing, Gamma = -D^-1(x) keeps Proposition 1's stiffness change lower than a
    Gamma held at its upright value, and the design picks it."""
    arm = ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(16.0), payload=0.35)
    tf, hold, dt = 3.0, 1.0, 1e-3
    t = time_grid(tf + hold, dt)
    yd = MinimumJerk(y_i=(0.0,), y_f=(math.pi,), tf=tf, hold=hold)(t, 2)
    u0 = yd[:, 0, :].copy()  # the reference-like guess theta_e = y_d
    kw = dict(output=np.ones(2), dt=dt, mode="measured", sign=-1.0, noise=0.002, refine=4)
    auto = design_swing_feedback(arm, yd, u0, gamma="auto", **kw)
    held = design_swing_feedback(arm, yd, u0, gamma="constant", **kw)
    assert auto.feedback.gamma == "dinv" and auto.feedback.scale == -1.0
    assert not isinstance(held.feedback.gamma, str)
    assert auto.stiffness < held.stiffness
    assert auto.stiffness <= auto.beta
