"""End-to-end learning runs of the paper's law (eqs. 7-8, Theorem 2) and its building blocks."""

import math

import numpy as np
import pytest

from compliant_ilc import ArmParams, MinimumJerk, PaperLearner, initial_guess, output_matrix, swing_up
from compliant_ilc.ilc.loop import AssumptionWarning
from compliant_ilc.ilc.paper import smoothed_derivatives


# ----------------------------------------------------------------------------- references
def test_minimum_jerk_matches_eq39_and_derivatives():
    ref = MinimumJerk(tf=5.0, hold=1.0)
    t = np.linspace(0, 6, 6001)
    y = ref(t, 3)
    s = np.clip(t / 5.0, 0, 1)
    np.testing.assert_allclose(y[:, 0, 0], np.pi * (10 * s**3 - 15 * s**4 + 6 * s**5), atol=1e-14)
    # derivatives against finite differences of the previous order
    for i in range(1, 4):
        fd = np.gradient(y[:, i - 1, 0], t)
        assert np.max(np.abs(fd[5:4990] - y[5:4990, i, 0])) < 1e-3 * max(1.0, np.max(np.abs(y[:, i, 0])))
    assert np.all(y[t > 5.0, 0, 0] == pytest.approx(np.pi))
    assert np.all(y[t > 5.0, 1:, 0] == 0.0)
    assert y[0, 1, 0] == 0 and y[0, 2, 0] == 0


@pytest.mark.parametrize("bad", [dict(tf=0.0), dict(tf=-1.0), dict(hold=-0.5), dict(tf=float("nan"))])
def test_minimum_jerk_rejects_bad_times(bad):
    with pytest.raises(ValueError, match="tf|hold"):
        MinimumJerk(**bad)


# ----------------------------------------------------------------------------- outputs
def test_output_matrix_and_errors():
    arm = ArmParams.paper(3)
    np.testing.assert_array_equal(output_matrix(arm, "tip"), np.ones((1, 3)))
    np.testing.assert_array_equal(output_matrix(arm, [1, 0.5, 0.5]), [[1, 0.5, 0.5]])
    with pytest.raises(ValueError, match="3 entries"):
        output_matrix(arm, [1, 0.5])
    with pytest.raises(ValueError, match="all zero"):
        output_matrix(arm, [0, 0, 0])
    with pytest.raises(ValueError, match="finite"):
        output_matrix(arm, [1, np.nan, 0])


# ----------------------------------------------------------------------------- initial guesses
def test_computed_torque_guess_eq40_by_hand():
    arm = ArmParams.paper(2)
    C = output_matrix(arm, [1, 0.5])
    ref = MinimumJerk(tf=5.0)
    t = np.linspace(0, 5, 11)
    yd = ref(t, 2)
    u0 = initial_guess("computed-torque", arm, C, yd)
    for k in (0, 3, 7, 10):
        q = np.array([yd[k, 0, 0], 0.0])
        qd = np.array([yd[k, 1, 0], 0.0])
        M = arm.mass_matrix(q)
        N = arm.bias(q, qd)
        want = (M[0, 0] - M[0, 1] * M[1, 0] / M[1, 1]) * yd[k, 2, 0] + N[0] - M[0, 1] / M[1, 1] * N[1]
        assert u0[k, 0] == pytest.approx(want, rel=1e-12)
    # with the passive joint held, the guess ends at the equilibrium input K11 pi
    assert u0[-1, 0] == pytest.approx(arm.equilibrium_input()[0], rel=1e-9)
    ur = initial_guess("reference", arm, C, yd)
    np.testing.assert_allclose(ur[:, 0], 1.0 * yd[:, 0, 0])
    np.testing.assert_array_equal(initial_guess("zero", arm, C, yd), 0.0)
    with pytest.raises(ValueError, match="initial_guess"):
        initial_guess("magic", arm, C, yd)


def test_reference_guess_for_motor_equilibrium_input_is_the_reference():
    arm = ArmParams.paper(2, elastic="qbmove")
    C = output_matrix(arm, [1, 0.5])
    yd = MinimumJerk(tf=2.0)(np.linspace(0, 2, 5), 2)
    np.testing.assert_allclose(initial_guess("reference", arm, C, yd)[:, 0], yd[:, 0, 0])


# ----------------------------------------------------------------------------- the update law
def test_gamma_ff_is_theorem2_and_rho_ff_is_epsilon():
    """With the exact model, I - Gamma_ff Ups_2 D = epsilon (condition (9), Theorem 2)."""
    arm = ArmParams.paper(2)
    C = output_matrix(arm, [1, 0.5])
    K = 7
    yd = np.zeros((K, 3, 1))
    lr = PaperLearner(arm, C, yd, 1e-3, np.zeros((K, 1)), ff_gains=(50, 5, 2.0), epsilon=0.9)
    rng = np.random.default_rng(1)
    q = rng.normal(size=(K, 2))
    G = lr.gamma_ff(q, np.zeros((K, 1)))
    for k in range(K):
        D = C @ np.linalg.solve(arm.mass_matrix(q[k]), arm.S)
        assert float(1 - G[k, 0, 0] * 2.0 * D[0, 0]) == pytest.approx(0.9, abs=1e-12)


def test_learner_rejects_bad_options():
    arm = ArmParams.paper(2)
    C = output_matrix(arm, [1, 0.5])
    yd = np.zeros((5, 3, 1))
    u0 = np.zeros((5, 1))
    with pytest.raises(ValueError, match="epsilon"):
        PaperLearner(arm, C, yd, 1e-3, u0, epsilon=1.0)
    with pytest.raises(ValueError, match="ff_gains"):
        PaperLearner(arm, C, yd, 1e-3, u0, ff_gains=(1, 2, 0))
    with pytest.raises(ValueError, match="u0"):
        PaperLearner(arm, C, yd, 1e-3, np.zeros((4, 1)))


def test_smoothed_derivatives_of_a_polynomial():
    t = np.arange(0, 2, 1e-3)
    y = 0.3 * t**3 - t
    est = smoothed_derivatives(y, 1e-3)
    np.testing.assert_allclose(est[:, 0, 0], y, atol=1e-9)
    np.testing.assert_allclose(est[:, 1, 0], 0.9 * t**2 - 1, atol=1e-6)
    np.testing.assert_allclose(est[:, 2, 0], 1.8 * t, atol=1e-4)


# ----------------------------------------------------------------------------- end to end
def _assert_swung_up(res, q_tol=0.02):
    assert not res.diverged, res.stop_reason
    assert res.upright_error < q_tol
    assert res.continuation is not None and res.continuation.ok
    assert res.settle_error < q_tol


def test_two_dof_minimum_phase_output_converges_and_holds():
    res = swing_up(2, output=[1, 0.5], iterations=10, hold=1.0, seed=0)
    assert res.rms.size == 10
    assert res.iterations_to(1e-3) is not None and res.iterations_to(1e-3) <= 10
    assert res.rms[-1] < 1e-3
    # decreasing over the first iterations
    assert np.all(np.diff(res.rms[:5]) < 0)
    # the hold keeps it there
    assert res.rms_hold[-1] < 1e-3
    _assert_swung_up(res, q_tol=0.01)
    assert np.max(np.abs(res.final_qd[-1])) < 0.01
    # mostly feedforward at the end (Fig. 3(d))
    assert res.fb_share[-1] < 0.01 < res.fb_share[0]
    assert res.swung_up()


def test_three_dof_minimum_phase_output_converges():
    res = swing_up(3, output=[1, 0.5, 0.5], iterations=10, seed=0)
    assert res.rms[-1] < 1e-3
    assert res.iterations_to(1e-3) <= 10
    _assert_swung_up(res, q_tol=0.05)


def test_tip_output_stops_cleanly_with_diagnostics():
    with pytest.warns(AssumptionWarning, match="non-minimum phase"):
        res = swing_up(2, output="tip", method="paper", iterations=5)
    assert res.diverged
    assert "trial 1" in res.stop_reason
    text = " ".join(res.diagnostics).lower()
    assert "stopped" in text
    # before: the zero dynamics named; after: why and what works
    assert "zero-dynamics eigenvalue +31.6" in text
    assert "why:" in text and "norm-optimal" in text
    for tr in res.trials:
        assert np.all(np.isfinite(tr.q)) and np.all(np.isfinite(tr.u))
    d = res.to_dict()
    assert d["diverged"] is True and d["swung_up"] is False


@pytest.mark.slow
def test_same_seed_same_numbers_with_noise_and_uncertainty():
    kw = dict(output=[1, 0.5], iterations=3, noise=0.03, uncertainty=0.25, initial_guess="computed-torque")
    a = swing_up(2, seed=4, **kw)
    b = swing_up(2, seed=4, **kw)
    c = swing_up(2, seed=5, **kw)
    np.testing.assert_array_equal(a.rms, b.rms)
    assert not np.array_equal(a.rms, c.rms)


def test_uncertainty_and_initial_guesses_converge():
    for guess in ("reference", "computed-torque"):
        res = swing_up(2, output=[1, 0.5], iterations=8, initial_guess=guess, uncertainty=0.25, seed=2)
        assert res.rms[-1] < 1e-3, guess
        assert res.rms[0] < 0.26  # better than the zero guess's first trial


def test_model_mode_noise_converges_to_a_bounded_error():
    res = swing_up(2, output=[1, 0.5], iterations=10, noise=0.03, seed=1)
    assert not res.diverged
    assert np.all(res.rms[4:] < 1e-2)
    assert res.rms[-1] < 0.05 * res.rms[0]


def test_measured_mode_with_noise_converges_to_a_bounded_error():
    res = swing_up(2, output=[1, 0.5], iterations=10, noise=0.03, mode="measured", seed=1)
    assert not res.diverged, res.stop_reason
    assert np.all(res.rms[3:] < 0.05)
    clean = swing_up(2, output=[1, 0.5], iterations=8, mode="measured", seed=1)
    assert clean.rms[-1] < 1e-3


def test_remark4_gains_converge():
    res = swing_up(2, output=[1, 0.5], iterations=8, gain_rule="remark4")
    assert res.rms[-1] < 1e-3


def test_qbmove_plant_with_linear_nominal_runs():
    plant = ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(20), payload=0.25)
    res = swing_up(
        plant,
        output=[1, 0.5],
        iterations=4,
        nominal=plant.linearized_springs(),
        fb_gains=(20, 5, 0.1),
        ff_gains=(50, 20, 0.5),
        settle=0.0,
    )
    assert res.trials and res.config["arm"]["input"] == "equilibrium"
    assert np.all(np.isfinite(res.rms))
    assert res.rms[-1] < res.rms[0]


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(iterations=0), "iterations"),
        (dict(tf=0.0), "tf"),
        (dict(epsilon=1.0), "epsilon"),
        (dict(noise=-1.0), "noise"),
        (dict(fb_gains=(1, 2)), "fb_gains"),
        (dict(uncertainty=1.5), "uncertainty"),
        (dict(output=[1, 2, 3]), "output"),
        (dict(initial_guess="x"), "initial_guess"),
        (dict(method="x"), "method"),
        (dict(dt=float("nan")), "dt"),
    ],
)
def test_swing_up_rejects_bad_input(kw, name):
    with pytest.raises(ValueError, match=name.replace("_", ".")):
        swing_up(2, **kw)
