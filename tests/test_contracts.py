"""The plant, record and learner contracts: what a robot user and a new learning law rely on."""

import dataclasses
import json
import warnings

import numpy as np
import pytest

import compliant_ilc as ci
from compliant_ilc.ilc import base


@pytest.fixture(scope="module")
def setup2():
    arm = ci.ArmParams.paper(2)
    C = ci.output_matrix(arm, [1.0, 0.5])
    ref = ci.MinimumJerk(y_f=tuple(C @ arm.upright()), tf=2.0)
    t = ci.time_grid(ref.duration, 1e-3)
    return arm, C, t, ref(t, 2)


# ----------------------------------------------------------------------------- records
def test_record_from_arrays_accepts_a_log_and_names_bad_fields():
    K = 101
    t = np.arange(K) * 1e-2
    rec = ci.Record.from_arrays(t, np.zeros(K), np.ones(K), name="log1.csv")
    assert (rec.n, rec.m, rec.steps) == (1, 1, K) and rec.dt == pytest.approx(1e-2) and rec.ok
    np.testing.assert_array_equal(rec.u_fb, 0.0)
    np.testing.assert_array_equal(rec.u_ff, 1.0)
    json.dumps(rec.to_dict(), allow_nan=False)
    assert "101 samples" in rec.summary()
    bad = [
        (dict(t=t[::-1]), "increasing"),
        (dict(t=np.r_[t[:50], t[50:] * 1.01]), "equally spaced"),
        (dict(q=np.zeros((K - 1, 2))), "q must have shape"),
        (dict(u=np.full(K, np.nan)), "u is not finite"),
        (dict(u=np.zeros(K) + 1j), "u must be real"),
        (dict(t=t[:1], q=np.zeros(1), u=np.zeros(1)), "at least 2"),
        (dict(u_fb=np.zeros((K, 2))), "u_fb must have shape"),
        (dict(status="weird"), "status"),
    ]
    for change, words in bad:
        kw = dict(t=t, q=np.zeros((K, 2)), u=np.zeros(K))
        kw.update(change)
        t_, q_, u_ = kw.pop("t"), kw.pop("q"), kw.pop("u")
        with pytest.raises(ValueError, match=words) as exc:
            ci.Record.from_arrays(t_, q_, u_, name="log1.csv", **kw)
        assert "log1.csv" in str(exc.value)


def test_as_record_refuses_what_is_not_a_record():
    with pytest.raises(TypeError, match="Record"):
        ci.PaperLearner(ci.ArmParams.paper(2), np.ones((1, 2)), np.zeros((11, 3, 1)), 1e-3, np.zeros((11, 1))).update(
            np.zeros((11, 2))
        )


def test_trial_record_holds_only_what_was_measured(setup2):
    arm, C, t, yd = setup2
    fbm = ci.paper_feedback((30, 20, 0.5), mode="measured")
    tr = ci.simulate(arm, np.zeros((t.size, 1)), reference=yd, output=C, feedback=fbm, noise=1e-3, seed=3)
    rec = tr.record
    assert rec.qd is None  # measured mode: velocities are estimated, not measured
    np.testing.assert_array_equal(rec.q, tr.q_measured)
    assert not np.array_equal(rec.q, tr.q)
    np.testing.assert_array_equal(rec.y, tr.y_measured)
    tr2 = ci.simulate(arm, np.zeros((t.size, 1)), reference=yd, output=C, feedback=ci.paper_feedback())
    np.testing.assert_array_equal(tr2.record.qd, tr2.qd)  # model mode: the controller measures velocities
    assert tr2.record.q is tr2.q  # no noise, no copy


# ----------------------------------------------------------------------------- plants
def test_simulated_arm_equals_simulate_trial_by_trial(setup2):
    arm, C, t, yd = setup2
    fb = ci.paper_feedback()
    nominal = arm.replace(masses=(0.6, 0.5))
    plant = ci.SimulatedArm(
        arm, reference=yd, output=C, feedback=fb, nominal=nominal, noise=1e-3, seed=np.random.default_rng(5)
    )
    assert isinstance(plant, ci.Plant)
    rng = np.random.default_rng(5)
    for j in range(2):
        u = np.full((t.size, 1), 0.1 * j)
        a = plant.run(u)
        b = ci.simulate(arm, u, reference=yd, output=C, feedback=fb, nominal=nominal, noise=1e-3, seed=rng)
        for f in ("q", "qd", "u", "u_fb", "y_measured", "q_measured"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    with pytest.raises(ValueError, match="samples"):
        plant.run(np.zeros((10, 1)))


def test_a_users_plant_runs_through_the_loop(setup2):
    arm, C, t, yd = setup2
    fb = ci.paper_feedback()
    sim = ci.SimulatedArm(arm, reference=yd, output=C, feedback=fb)

    class Robot:
        """Returns plain records, as a robot's log would give."""

        def run(self, u_ff):
            r = sim.run(u_ff).record
            return ci.Record.from_arrays(r.t, r.q, r.u, u_fb=r.u_fb, y=r.y)

    learner = ci.PaperLearner(arm, C, yd, 1e-3, np.zeros((t.size, 1)))
    res = ci.run_learning(Robot(), learner, C=C, yd=yd, tf=2.0, iterations=4, nominal=arm, feedback=fb)
    assert all(type(tr) is ci.Record for tr in res.trials)
    assert res.rms[-1] < 0.1 * res.rms[0] and res.status == "ok"
    # the same learning on the simulated plant: identical numbers (no noise: measured = true)
    learner2 = ci.PaperLearner(arm, C, yd, 1e-3, np.zeros((t.size, 1)))
    res2 = ci.run_learning(
        ci.SimulatedArm(arm, reference=yd, output=C, feedback=fb),
        learner2,
        C=C,
        yd=yd,
        tf=2.0,
        iterations=4,
        nominal=arm,
        feedback=fb,
        settle=0.0,
    )
    np.testing.assert_allclose(res.rms, res2.rms, rtol=1e-12)


# ----------------------------------------------------------------------------- learners
def test_registered_laws_and_their_options():
    assert {"paper", "norm-optimal"} <= set(ci.method_names())
    for name in ci.method_names():
        m = ci.get_method(name)
        assert dataclasses.is_dataclass(m.options) and m.options.__dataclass_params__.frozen
        json.dumps(base.options_dict(m.options()), allow_nan=False)
    with pytest.raises(TypeError, match="'ff_gain'.*'paper'"):
        ci.method_options("paper", ff_gain=(1, 2, 3))
    with pytest.raises(ValueError, match="method must be one of"):
        ci.get_method("p-typo")
    with pytest.raises(ValueError, match="epsilon"):
        ci.method_options("paper", epsilon=2.0)


def test_swing_up_refuses_unknown_keywords_before_any_work():
    with pytest.raises(TypeError, match="'fb_gain'"):
        ci.swing_up(2, fb_gain=(0, 0, 0))
    with pytest.raises(TypeError, match="'ff_gains'.*'norm-optimal'"):
        ci.swing_up(2, output="tip", method="norm-optimal", ff_gains=(50, 5, 1))


def test_a_new_law_is_one_registration(setup2):
    """A toy P-type law registered from outside the package runs through swing_up by name."""

    @dataclasses.dataclass(frozen=True)
    class PTypeOptions:
        gain: float = 0.5

    class PType:
        def __init__(self, problem, options):
            self.options, self.C, self.yd = options, problem.C, problem.yd
            self.u = problem.u0.copy()

        def feedforward(self):
            return self.u.copy()

        def update(self, record):
            self.u = record.u_ff + self.options.gain * (self.yd[:, 0, :] - record.output(self.C))

    name = "test-p-type"

    @ci.register(name, options=PTypeOptions, summary="u <- u + k e")
    def build(problem, options):
        return ci.Setup(learner=PType(problem, options), feedback=ci.paper_feedback(problem.fb_gains))

    try:
        assert isinstance(
            PType(
                ci.Problem(ci.ArmParams.paper(2), np.ones((1, 2)), np.zeros((3, 3, 1)), 1e-3, 1.0, np.zeros((3, 1))),
                PTypeOptions(),
            ),
            ci.Learner,
        )
        res = ci.swing_up(2, output=[1.0, 0.5], method=name, iterations=3, tf=2.0, gain=2.0)
        assert res.method == name and res.design["method_options"] == {"gain": 2.0}
        assert res.rms.size == 3
        with pytest.raises(TypeError, match="'epsilon'"):
            ci.swing_up(2, method=name, epsilon=0.5)
    finally:
        base._REGISTRY.pop(name, None)


def test_assumption_warning_comes_from_the_structured_check():
    arm = ci.ArmParams.paper(2)
    C = ci.output_matrix(arm, "tip")
    checks = ci.ilc.pre_run_analysis(arm, C, np.zeros((11, 3, 1)), (200, 40, 1), ci.paper_feedback())
    rep, sentences = checks.report, checks.sentences
    assert rep.minimum_phase is False and rep.closed_loop_stable is False
    assert {f.code for f in rep.problems()} >= {"A6", "closed-loop-unstable"}
    assert sentences == list(rep.diagnostics)
    with pytest.warns(ci.AssumptionWarning, match="non-minimum phase"):
        ci.swing_up(arm, output="tip", method="paper", iterations=1, tf=1.0, settle=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ci.AssumptionWarning)  # the norm-optimal law does not need A6
        ci.swing_up(arm, output="tip", method="norm-optimal", iterations=1, tf=1.0, settle=0.0, warm_start=0)


def test_simulate_refuses_bad_initial_states_and_inputs():
    arm = ci.ArmParams.paper(2)
    u = np.zeros((10, 1))
    for kw, words in (
        (dict(q0=[np.nan, 0.0]), "q0 must be finite"),
        (dict(q0=[0.0, 0.0, 0.0]), "q0 must have shape"),
        (dict(qd0=[1j, 0.0]), "qd0 must be real"),
    ):
        with pytest.raises(ValueError, match=words):
            ci.simulate(arm, u, **kw)
    with pytest.raises(ValueError, match="uff must be real"):
        ci.simulate(arm, u + 0j)
