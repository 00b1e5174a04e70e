"""The classic ILC laws: zero-phase Q filter, the lifted loop against the simulator, convergence."""

import warnings

import numpy as np
import pytest
import scipy.signal

import compliant_ilc as ci
from compliant_ilc.ilc.classic import LiftedLoop, zero_phase_lowpass
from compliant_ilc.simulate.sensitivity import SampledLoop


def _linear_arm():
    """One link, linear spring, no gravity: J q'' + F q' + K q = u, an exactly linear plant."""
    return ci.ArmParams(
        masses=[0.55], inertias=[0.01], lengths=[0.089], com=[0.085], damping=[0.1], stiffness=[1.0], gravity=0.0
    )


def _run(arm, method, iterations, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ci.AssumptionWarning)
        return ci.swing_up(arm, method=method, iterations=iterations, **kw)


def test_q_filter_is_zero_phase():
    dt = 1e-3
    t = np.arange(0, 4.0, dt)
    x = np.sin(2 * np.pi * 1.0 * t)[:, None]
    y = zero_phase_lowpass(x, 5.0, dt)
    b, a = scipy.signal.butter(2, 5.0, fs=1 / dt)
    causal = scipy.signal.lfilter(b, a, x, axis=0)

    def lag(z):  # samples by which z trails x, from the cross-correlation over the middle
        mid = slice(1000, 3000)
        lags = np.arange(-100, 101)
        c = [np.dot(x[mid, 0], np.roll(z[:, 0], -k)[mid]) for k in lags]
        return lags[int(np.argmax(c))]

    assert lag(y) == 0
    assert lag(causal) > 10  # the same filter run once delays: the check can fail
    # magnitude |H|^2 of the Butterworth at 1 Hz
    _, h = scipy.signal.freqz(b, a, worN=[1.0], fs=1 / dt)
    assert np.max(np.abs(y[1000:3000])) == pytest.approx(abs(h[0]) ** 2, rel=2e-3)
    assert zero_phase_lowpass(x, None, dt) is not x


def _lifted_along_trial(arm, C, fb, dt, uff, yd):
    tr = ci.simulate(arm, uff, dt=dt, output=C, reference=yd, feedback=fb, nominal=arm)
    loop = SampledLoop(arm, arm, C, fb, dt)
    K = uff.shape[0]
    F, G = loop.linearize(tr.q, tr.qd, np.zeros((K, 3, arm.m)), uff, yd)
    return tr, LiftedLoop(F, G, C)


def test_lifted_loop_matches_the_simulator_and_its_adjoint():
    arm = ci.ArmParams.paper(2)
    dt, tf = 1e-3, 1.0
    C = ci.output_matrix(arm, [1.0, 0.4])
    t = ci.time_grid(tf, dt)
    ref = ci.MinimumJerk(y_f=(0.3,), tf=tf)
    yd = ref(t, 2)
    fb = ci.paper_feedback((200, 40, 1))
    uff = 0.5 * np.sin(np.pi * t)[:, None]
    tr, lifted = _lifted_along_trial(arm, C, fb, dt, uff, yd)
    rng = np.random.default_rng(1)
    du = scipy.signal.savgol_filter(rng.standard_normal((t.size, 1)), 101, 3, axis=0)
    e = rng.standard_normal((t.size, 1))
    # adjoint: <G du, e> = <du, G^T e>
    lhs = float(np.sum(lifted.apply(du) * e))
    rhs = float(np.sum(du * lifted.adjoint(e)))
    assert lhs == pytest.approx(rhs, rel=1e-10)
    # forward: the nonlinear closed loop's output change, by central differences of whole trials
    h = 1e-5
    yp = ci.simulate(arm, uff + h * du, dt=dt, output=C, reference=yd, feedback=fb, nominal=arm).y[:, 0]
    ym = ci.simulate(arm, uff - h * du, dt=dt, output=C, reference=yd, feedback=fb, nominal=arm).y[:, 0]
    fd = (yp - ym) / (2 * h)
    np.testing.assert_allclose(lifted.apply(du), fd, atol=1e-6 * np.max(np.abs(fd)))
    # ||G|| from ARPACK against power iteration by hand
    v = rng.standard_normal((t.size, 1))
    for _ in range(200):
        v = lifted.adjoint(lifted.apply(v))
        v /= np.linalg.norm(v)
    assert lifted.norm() == pytest.approx(np.linalg.norm(lifted.apply(v)), rel=1e-2)


def test_inversion_converges_in_one_trial_on_an_exact_linear_plant():
    res = _run(_linear_arm(), "inversion", 3, tf=2.0, hold=0.5, settle=0.0, q_filter=None)
    assert res.rms[1] < 1e-4 * res.rms[0]
    # the default Q filter (5 Hz) trades the exactness for noise rejection: still within 1e-3 of trial 1
    filtered = _run(_linear_arm(), "inversion", 2, tf=2.0, hold=0.5, settle=0.0)
    assert filtered.rms[1] < 1e-3 * filtered.rms[0]


def test_gradient_decreases_the_lifted_cost_monotonically_on_the_linear_plant():
    res = _run(
        _linear_arm(), "gradient", 6, tf=2.0, hold=0.5, settle=0.0, base="feedforward", q_filter=None, keep_trials="all"
    )
    cost = [float(np.sum((res.yd[:, 0, 0] - tr.y[:, 0, 0]) ** 2)) for tr in res.trials]
    assert all(b < a for a, b in zip(cost, cost[1:], strict=False)), cost
    assert cost[-1] < 1e-2 * cost[0]


@pytest.mark.parametrize("method", ["p-type", "pd-type"])
def test_arimoto_laws_converge_on_the_linear_plant(method):
    res = _run(_linear_arm(), method, 8, tf=2.0, hold=0.5, settle=0.0)
    assert res.rms[-1] < 1e-3 < res.rms[0]
    assert np.all(np.diff(res.rms[:5]) < 0)


@pytest.mark.parametrize("method", ["p-type", "pd-type", "gradient", "inversion"])
def test_classic_laws_swing_up_the_designed_output(method):
    res = _run(2, method, 10, hold=1.0, settle=1.0)
    assert res.swung_up(), (method, res.rms)
    assert res.rms[-1] < 1e-3
    assert res.config["learning"]["method"] == method


def test_classic_options_are_checked():
    with pytest.raises(ValueError, match="step"):
        ci.GradientOptions(step=2.5)
    with pytest.raises(ValueError, match="q_filter"):
        ci.PTypeOptions(q_filter=-1.0)
    with pytest.raises(ValueError, match="regularization"):
        ci.InversionOptions(regularization=0.0)
    with pytest.raises(ValueError, match="base"):
        ci.PDTypeOptions(base="both")
    with pytest.raises(TypeError, match="kd"):
        ci.swing_up(2, method="p-type", kd=1.0)
    with pytest.raises(ValueError, match="Nyquist"):
        ci.swing_up(2, method="p-type", q_filter=600.0, iterations=1)


def test_a_lead_longer_than_the_trial_is_refused_by_the_learner():
    """Shifting by more samples than the trial has made an array as long as the lead (1e9 samples
    for a lead of 1e6 s): refused when the learner is built."""
    from compliant_ilc.ilc.classic import ClassicLearner

    K, dt = 11, 0.01
    args = (_linear_arm(), [[1.0]], np.zeros((K, 3, 1)), dt, np.zeros((K, 1)))
    with pytest.raises(ValueError, match="lead = 1e\\+06 s is longer than the trial"):
        ClassicLearner(*args, ci.PTypeOptions(lead=1e6))
    learner = ClassicLearner(*args, ci.PTypeOptions(lead=(K - 1) * dt))
    x = np.arange(K, dtype=float)[:, None]
    assert np.array_equal(learner._shifted(x), np.full((K, 1), K - 1.0))
