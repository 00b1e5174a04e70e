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

from compliant_ilc.analysis.design.feedback import design_feedback  # noqa: E402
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
    d = design_feedback(
        arm, strategy="swing", yd=yd, u0=u0, output=[1.0], mode="model", models=[arm], refine=10, beta=2.0
    )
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
    d = design_feedback(
        arm,
        strategy="swing",
        yd=yd,
        u0=arm.stiffness[0] * yd[:, 0, :],
        output=[1.0],
        mode="model",
        models=[arm],
        refine=5,
        beta=0.1,
    )
    assert not d.meets
    assert not (d.stable and d.within_beta)
    assert "No gains found meet all requirements" in d.summary()


def test_refuses_bad_arguments():
    arm = _pendulum()
    yd = _task()
    u0 = np.zeros((yd.shape[0], 1))
    with pytest.raises(ValueError, match="u0"):
        design_feedback(arm, strategy="swing", yd=yd, u0=u0[:-1], output=[1.0])
    with pytest.raises(ValueError, match="sign"):
        design_feedback(arm, strategy="swing", yd=yd, u0=u0, output=[1.0], sign=0.5)
    with pytest.raises(ValueError, match="window"):
        design_feedback(arm, strategy="swing", yd=yd, u0=u0, output=[1.0], window=10.0)
    with pytest.raises(ValueError, match="fb_gains"):
        import compliant_ilc as ci

        ci.swing_up(arm, fb_gains="designed")


@pytest.mark.slow
def test_experiment_row_swings_up_with_designed_gains():
    # the 16 deg, 5 s row without the testbed's servo, delay and friction (with them it tracks to
    # 7.3e-3 rad but drifts 0.19 rad in the settle)
    sc = next(s for s in scenarios() if s.name == "fig4/exp-0.35kg-16deg/ours-output")
    assert sc.spec().resolved().feedback.gains == "design" and sc.kwargs["lab"] == "testbed"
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
    argv = [
        "swingup",
        "--method",
        "paper",
        "--fb-gains",
        "design",
        "--iterations",
        "2",
        "--tf",
        "2",
        "--out",
        str(tmp_path / "o"),
    ]
    code = main(argv + ["--no-plots", "--json", str(js)], out=out, err=err)
    text = out.getvalue()
    assert code in (0, 1), err.getvalue()
    assert text.index("Feedback designed on the sampled closed loop") < text.index("iter ")
    summary = json.loads(js.read_text())
    cfg, design = summary["config"], summary["design"]
    assert cfg["feedback"]["gains"] == "design"
    assert design["fb_design"]["feedback"]["gains"] == design["feedback"]["gains"]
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
    auto = design_feedback(arm, strategy="swing", yd=yd, u0=u0, gamma="auto", **kw)
    held = design_feedback(arm, strategy="swing", yd=yd, u0=u0, gamma="constant", **kw)
    assert auto.feedback.gamma == "dinv" and auto.feedback.scale == -1.0
    assert not isinstance(held.feedback.gamma, str)
    assert auto.stiffness < held.stiffness
    assert auto.stiffness <= auto.beta


def _qbmove_16():
    arm = ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(16.0), payload=0.35)
    return arm, arm.linearized_springs()


def test_feedback_model_is_the_model_the_law_evaluates():
    """Feedback(model=M) with nominal N runs the trial that nominal M runs, in every engine entry point."""
    from compliant_ilc.analysis.design.feedback import design_models
    from compliant_ilc.simulate.plant import SimulatedArm
    from compliant_ilc.simulate.sensitivity import SampledLoop
    from compliant_ilc.simulate.trial import simulate, simulate_batch
    from compliant_ilc.system.feedback import Feedback

    arm, lin = _qbmove_16()
    twin = design_models(lin, uncertainty=0.0)[1]
    assert twin.elastic == "qbmove" and twin.theta_s == pytest.approx((math.radians(16.0),) * 2, abs=1e-9)
    yd = _task(tf=1.5)
    u0 = yd[:, 0, :].copy()
    fb = Feedback(gains=(30.0, 5.0, 0.1), mode="measured")
    own = dataclasses.replace(fb, model=twin)
    kw = dict(output=[1.0, 0.1], reference=yd, lab="testbed")
    ref = simulate(arm, u0, feedback=fb, nominal=twin, **kw)
    assert np.array_equal(simulate(arm, u0, feedback=own, nominal=lin, **kw).q, ref.q)
    assert not np.allclose(simulate(arm, u0, feedback=fb, nominal=lin, **kw).q, ref.q)  # the model matters
    plant = SimulatedArm(arm, reference=yd, output=[1.0, 0.1], feedback=own, nominal=lin, lab="testbed")
    assert np.array_equal(plant.run(u0).q, ref.q)
    C = np.array([[1.0, 0.1]])
    b_own = simulate_batch([arm], u0, output=C, reference=yd, feedback=own, nominals=[lin], lab="testbed")
    b_ref = simulate_batch([arm], u0, output=C, reference=yd, feedback=fb, nominals=[twin], lab="testbed")
    assert np.array_equal(b_own[0].q, b_ref[0].q)
    loop_own, loop_ref = SampledLoop(arm, lin, C, own, 1e-3), SampledLoop(arm, twin, C, fb, 1e-3)
    eq = loop_ref._equilibrium()
    assert np.array_equal(loop_own.linearize(*eq)[0], loop_ref.linearize(*eq)[0])
    with pytest.raises(ValueError, match="model"):
        Feedback(model="qbmove")
    with pytest.raises(ValueError, match="joints, actuation and input kind"):
        own.law_model(ArmParams.paper(3))


def test_gamma_of_the_qbmove_twin_keeps_the_stiffness_change_lower():
    """On qbMove joints the linear springs' D^-1 multiplies the feedback torque by the stiffening
    along the swing; the twin's D^-1(x) divides it out (same gains, same trial)."""
    from compliant_ilc.analysis.conditions import stiffness_change
    from compliant_ilc.analysis.design.feedback import design_models
    from compliant_ilc.simulate.trial import simulate
    from compliant_ilc.system.feedback import Feedback

    arm, lin = _qbmove_16()
    twin = design_models(lin, uncertainty=0.0)[1]
    yd = _task(tf=3.0)
    u0 = yd[:, 0, :].copy()
    out = []
    for model in (None, twin):
        fb = Feedback(gains=(60.0, 8.0, 0.05), mode="model", model=model)
        tr = simulate(arm, u0, output=[1.0, 0.08], reference=yd, feedback=fb, nominal=lin)
        assert tr.ok
        sc = stiffness_change(arm, tr, nominal=lin, output=[1.0, 0.08], feedback=fb, reference=yd)
        out.append(sc.mean)
    assert out[1] < 0.7 * out[0]


def test_design_inverts_the_twin_for_a_linear_springs_qbmove_nominal():
    arm, lin = _qbmove_16()
    yd = _task(tf=3.0)
    u0 = yd[:, 0, :].copy()
    kw = dict(output=[1.0, 0.08], mode="measured", noise=0.002, refine=0)
    d = design_feedback(lin, strategy="swing", yd=yd, u0=u0, **kw)
    assert d.feedback.model is not None and d.feedback.model.elastic == "qbmove"
    assert "of the qbmove model" in d.summary()
    assert d.to_dict()["feedback"]["model"]["elastic"] == "qbmove"
    assert design_feedback(lin, strategy="swing", yd=yd, u0=u0, gamma_model=None, **kw).feedback.model is None
    # a torque-input arm has no twin: the nominal's D
    p = _pendulum()
    assert (
        design_feedback(
            p, strategy="swing", yd=yd, u0=p.stiffness[0] * yd[:, 0, :], output=[1.0], refine=0
        ).feedback.model
        is None
    )
    with pytest.raises(ValueError, match="gamma_model"):
        design_feedback(lin, strategy="swing", yd=yd, u0=u0, gamma_model="twin", **kw)


@pytest.mark.slow
def test_designed_output_is_chosen_by_a_learning_check():
    """output="auto" with fb_gains="design": each candidate alpha gets its own design, the run's
    learner runs on the model, and the output whose swing-up came out best is kept."""
    import compliant_ilc as ci
    from compliant_ilc.analysis.design.feedback import alpha_candidates

    phases = []
    r = ci.swing_up(2, fb_gains="design", tf=2.0, iterations=3, method="paper", on_phase=phases.append)
    d = r.design["fb_design"]
    alphas = alpha_candidates(ArmParams.paper(2))
    assert [c["alpha"] for c in d["check"]] == pytest.approx(alphas) and len(alphas) == 3
    # each output's design is announced before it runs
    said = [p for p in phases if p.startswith("designing the feedback for output")]
    assert said == [f"designing the feedback for output {i + 1} of 3: y = q1 + {a:g} q2" for i, a in enumerate(alphas)]
    assert d["check_trials"] == 3
    best = min(d["check"], key=lambda c: c["score"])
    assert d["within_beta"] and d["weights"][1] == pytest.approx(best["alpha"])
    for c in d["check"]:  # the score is the worst criterion over its tolerance
        assert c["score"] == pytest.approx(max(c["rms"] / 1e-2, c["end_q"] / 0.05, c["end_qd"] / 0.1))
    assert r.design["weights"][0][1] == pytest.approx(best["alpha"])
    assert any(x.startswith("Output chosen by a learning check") for x in r.diagnostics)
    # a fixed output has no check
    fixed = ci.swing_up(2, fb_gains="design", output=[1.0, 0.3], tf=2.0, iterations=1, method="paper")
    assert fixed.design["fb_design"]["check"] == [] and fixed.design["weights"][0][1] == pytest.approx(0.3)


def test_learning_check_chooses_among_several_feedforward_gains():
    """Several ff_gains with fb_gains="design": each is checked with the design, the run learns with
    the one whose check came out best, and its record says which."""
    import compliant_ilc as ci

    cands = [(50.0, 5.0, 1.0), (200.0, 40.0, 1.0), (12.5, 1.25, 1.0)]
    r = ci.swing_up(2, fb_gains="design", output=[1.0, 0.3], tf=2.0, iterations=3, ff_gains=cands)
    d = r.design["fb_design"]
    assert [tuple(c["ff_gains"]) for c in d["check"]] == cands
    assert all(c["alpha"] == pytest.approx(0.3) for c in d["check"])
    scores = [c["score"] for c in d["check"]]
    assert len(set(scores)) == 3  # the gains make a difference the check sees
    best = cands[int(np.argmin(scores))]
    assert tuple(d["ff_gains"]) == best and tuple(r.design["method_options"]["ff_gains"]) == best
    assert any(x.startswith("Feedforward gains chosen") and "Chosen: Ups_ff" in x for x in r.diagnostics)
    # one triple in a list is just the gains; several need the design and the paper's law
    one = ci.swing_up(2, output=[1.0, 0.3], tf=2.0, iterations=1, ff_gains=[cands[1]])
    assert tuple(one.design["method_options"]["ff_gains"]) == cands[1]
    with pytest.raises(ValueError, match="ff_gains: several triples"):
        ci.swing_up(2, tf=2.0, iterations=1, ff_gains=cands)
    with pytest.raises(ValueError, match=r"ff_gains\[1\]"):
        ci.swing_up(2, fb_gains="design", tf=2.0, iterations=1, ff_gains=[cands[0], (1.0, 2.0)])


def test_learning_check_scores_a_diverging_output_as_inf():
    """A feedback of the wrong sign blows the check's trials up: the check says inf, not a number."""
    from compliant_ilc.ilc.base import method_options
    from compliant_ilc.ilc.designed import learning_check
    from compliant_ilc.system.feedback import Feedback

    arm = ArmParams.paper(2)
    C = np.array([[1.0, 0.3]])
    yd = _task(tf=2.0)
    u0 = np.zeros((yd.shape[0], 1))
    kw = dict(method="paper", options=method_options("paper"), tf=2.0, dt=1e-3, mode="model", bandwidth=40.0)
    kw.update(fb_scale=1.0, lab=None, noise=0.0, seed=0)
    good = learning_check(arm, C, yd, u0, Feedback(gains=(50.0, 8.0, 0.5)), trials=2, **kw)
    assert all(math.isfinite(x) for x in good)
    assert good[-1] == pytest.approx(max(good[0] / 1e-2, good[1] / 0.05, good[2] / 0.1))
    bad = learning_check(arm, C, yd, u0, Feedback(gains=(50.0, 8.0, 0.5), scale=-1.0), trials=2, **kw)
    assert bad == (math.inf,) * 4


def test_feedback_round_trips_through_its_dict():
    import json

    from compliant_ilc.ilc.base import feedback_dict
    from compliant_ilc.system.feedback import Feedback

    arm, lin = _qbmove_16()
    for fb in (
        Feedback(gains=(60.0, 8.0, 0.05), scale=-1.0, mode="measured", bandwidth=30.0, model=arm),
        Feedback(gains=(1.0, 2.0, 0.0), gamma=[[0.25]]),
    ):
        d = fb.to_dict()
        assert Feedback.from_dict(json.loads(json.dumps(d))) == fb
        assert feedback_dict(fb) == d  # what a run records of its feedback
    assert "model" not in Feedback().to_dict()
    with pytest.raises(ValueError, match="unknown feedback field 'gain'"):
        Feedback.from_dict(dict(gain=[1.0, 2.0, 0.0]))


def test_one_design_entry_for_every_strategy():
    from compliant_ilc.analysis.design.feedback import STRATEGIES, FeedbackDesign

    arm = _pendulum(stiffness=0.5)
    assert set(STRATEGIES) == {"upright", "stabilizing", "swing"}
    up = design_feedback(arm, output=[1.0])
    assert isinstance(up, FeedbackDesign) and up.strategy == "upright" and up.theorem2_ok is not None
    assert up.static_ok is None and up.to_dict()["strategy"] == "upright"
    with pytest.raises(TypeError, match="'window' is not an option of the 'upright' feedback design"):
        design_feedback(arm, window=0.1)
    with pytest.raises(ValueError, match="strategy"):
        design_feedback(arm, strategy="paper")
    with pytest.raises(ValueError, match="needs the first trial.s reference yd"):
        design_feedback(arm, strategy="swing", output=[1.0])


def test_a_design_is_reused_for_another_plant_with_the_same_nominal_and_settings():
    """The design depends on the nominal model and the settings, not on the plant: a second run
    on another plant reuses the first run's design (said in its record and its diagnostics) and
    learns exactly as with a design of its own; another seed designs anew."""
    import compliant_ilc as ci
    from compliant_ilc.ilc.designed import clear_design_cache

    nom = ArmParams.paper(2)
    heavy = nom.replace(masses=tuple(1.1 * v for v in nom.masses))
    light = nom.replace(masses=tuple(0.9 * v for v in nom.masses))
    kw = dict(nominal=nom, fb_gains="design", output=[1.0, 0.3], tf=2.0, iterations=2, method="paper")
    phases = []
    first = ci.swing_up(heavy, **kw)
    kept = ci.swing_up(light, **kw, on_phase=phases.append)
    assert first.design["fb_design"]["reused"] is False and kept.design["fb_design"]["reused"] is True
    assert any("reusing the design of an earlier run" in p for p in phases)
    assert any("an earlier run's design" in x for x in kept.diagnostics)
    clear_design_cache()
    fresh = ci.swing_up(light, **kw)
    assert fresh.design["fb_design"]["reused"] is False
    a, b = dict(kept.design["fb_design"]), dict(fresh.design["fb_design"])
    for d in (a, b):
        d.pop("reused")
        d.pop("elapsed")
    assert a == b
    np.testing.assert_array_equal(kept.rms, fresh.rms)
    np.testing.assert_array_equal(kept.trials[-1].u, fresh.trials[-1].u)
    other = ci.swing_up(light, **{**kw, "seed": 1})
    assert other.design["fb_design"]["reused"] is False


def test_laws_that_design_an_output_with_the_same_arguments_share_its_design():
    """The paper's law and the P-type law design the same output with the same arguments: the
    second takes the first's design of it (marked reused) and learns exactly as with its own."""
    import compliant_ilc as ci
    from compliant_ilc.ilc.designed import clear_design_cache

    nom = ArmParams.paper(2)
    kw = dict(nominal=nom, fb_gains="design", output=[1.0, 0.3], tf=2.0, iterations=2)
    paper = ci.swing_up(nom, **kw, method="paper")
    phases = []
    shared = ci.swing_up(nom, **kw, method="p-type", on_phase=phases.append)
    assert paper.design["fb_design"]["reused"] is False and shared.design["fb_design"]["reused"] is True
    assert any("reusing an earlier run's design for output" in p for p in phases)
    clear_design_cache()
    own = ci.swing_up(nom, **kw, method="p-type")
    assert own.design["fb_design"]["reused"] is False
    assert shared.design["fb_gains"] == own.design["fb_gains"] == paper.design["fb_gains"]
    np.testing.assert_array_equal(shared.rms, own.rms)
    np.testing.assert_array_equal(shared.trials[-1].u, own.trials[-1].u)


def test_a_design_store_serves_other_processes_and_only_designs_of_the_same_code(tmp_path, monkeypatch):
    """Designs kept in a directory serve a process that has none of its own (the memory is
    cleared here), with the same numbers; a file that cannot be read, holds another key's design,
    or one of other sources, is not taken."""
    import compliant_ilc as ci
    from compliant_ilc.ilc import designed
    from compliant_ilc.ilc.designed import clear_design_cache, design_store

    nom = ArmParams.paper(2)
    kw = dict(nominal=nom, fb_gains="design", output=[1.0, 0.3], tf=2.0, iterations=2, method="paper")
    store = tmp_path / "designs"
    with design_store(store):
        first = ci.swing_up(nom, **kw)
    files = sorted(p.name for p in store.iterdir())
    assert [f.split("-")[0] for f in files] == ["output", "run"], files
    clear_design_cache()
    with design_store(store):
        kept = ci.swing_up(nom, **kw)
    assert first.design["fb_design"]["reused"] is False and kept.design["fb_design"]["reused"] is True
    np.testing.assert_array_equal(first.rms, kept.rms)
    np.testing.assert_array_equal(first.trials[-1].u, kept.trials[-1].u)
    # a file that holds another key's design (here: the two files' contents swapped) is not taken
    a, b = sorted(store.iterdir())
    ta, tb = a.read_bytes(), b.read_bytes()
    a.write_bytes(tb)
    b.write_bytes(ta)
    clear_design_cache()
    with design_store(store):
        swapped = ci.swing_up(nom, **kw)
    assert swapped.design["fb_design"]["reused"] is False
    np.testing.assert_array_equal(first.rms, swapped.rms)
    # an unreadable file is designed again, and written anew
    for p in store.iterdir():
        p.write_bytes(b"not a pickle")
    clear_design_cache()
    with design_store(store):
        again = ci.swing_up(nom, **kw)
    assert again.design["fb_design"]["reused"] is False
    np.testing.assert_array_equal(first.rms, again.rms)
    assert sorted(p.name for p in store.iterdir()) == files
    # the designs of other sources are other files
    clear_design_cache()
    monkeypatch.setattr(designed, "_code", lambda: "other sources")
    with design_store(store):
        other = ci.swing_up(nom, **kw)
    assert other.design["fb_design"]["reused"] is False
    assert len(list(store.iterdir())) == 2 * len(files)
    # without a store, the directory is neither read nor written
    clear_design_cache()
    before = sorted(p.name for p in store.iterdir())
    assert ci.swing_up(nom, **kw).design["fb_design"]["reused"] is False
    assert sorted(p.name for p in store.iterdir()) == before


def test_window_growth_in_halves_on_threads_is_the_growth_of_the_whole(monkeypatch):
    """A long delay line (49 states): the windows' products and spectra taken in two halves on two
    threads give the growth of one pass, bit for bit, and so do one thread and any split."""
    import numba

    from compliant_ilc.analysis.design import _swing
    from compliant_ilc.simulate.sensitivity import SampledLoop
    from compliant_ilc.simulate.trial import simulate
    from compliant_ilc.system.lab import Lab

    arm = ArmParams.paper(2)
    dt, lab = 1e-3, Lab.testbed().scaled(delay=10)  # 20 ms: 20 pairs of delayed angles
    t = np.arange(801) * dt
    C = np.array([[1.0, 0.5]])
    yd = MinimumJerk(y_i=0.0, y_f=0.6, tf=0.8)(t, 2)
    u0 = (0.4 * np.sin(6 * t))[:, None]
    ev = _swing._Evaluator(arm, [arm], yd, u0, dt, "measured", 40.0, 1.0, 0.1, 2.0, 0.0, "dinv", lab, None)
    fb = ev.feedback(np.array([20.0, 5.0, 0.1]), C)
    tr = simulate(arm, u0, dt=dt, output=C, reference=yd, feedback=fb, lab=lab)
    assert tr.ok
    lp = SampledLoop(arm, arm, C, fb, dt, lab=lab)
    assert lp.nx == 49 >= _swing._THREADED_NX
    halves = ev._growth(lp, tr)
    assert halves.size == 8 and np.all(np.isfinite(halves))
    monkeypatch.setattr(_swing, "_THREADED_NX", 10**6)  # one pass
    assert ev._growth(lp, tr).tobytes() == halves.tobytes()
    monkeypatch.setattr(_swing, "_THREADED_NX", 0)
    monkeypatch.setattr(numba, "get_num_threads", lambda: 1)  # halves, one after the other
    assert ev._growth(lp, tr).tobytes() == halves.tobytes()


@pytest.mark.parametrize(("shifted", "after"), [(4, 1), (20, 1), (20, 0)])
def test_window_products_leave_out_the_zeros_of_the_delay_line(shifted, after):
    """The window products with the delay line's shift written as row copies equal the full
    products (the windows' growth), rescaling included: a delay line of ``shifted`` moved states
    (below 16 the full product is taken), two angles, a dense rest, with or without a state after
    the line (a held command)."""
    from compliant_ilc.analysis.design._swing import window_products

    rng = np.random.default_rng(5)
    n, s0 = 2, 7
    s1 = s0 + shifted
    nx = s1 + n + after  # the oldest pair, and a held command after the line
    nwin, nw = 3, 120
    F = rng.normal(scale=0.6, size=(nwin, nw, nx, nx))
    F[:, :, :, s0:s1] = 0.0
    F[:, :, s0 + n : s1 + n, :] = 0.0
    j = np.arange(s0, s1)
    F[:, :, j + n, j] = 1.0 + 1e-10 * rng.normal(size=(nwin, nw, shifted))
    P, logscale = window_products(F, (s0, s1), n)
    full = np.broadcast_to(np.eye(nx), (nwin, nx, nx)).copy()
    for i in range(nw):
        full = F[:, i] @ full
    assert np.all(logscale > 0)  # the products were rescaled on the way
    np.testing.assert_allclose(P * np.exp(logscale)[:, None, None], full, rtol=1e-10, atol=0)
