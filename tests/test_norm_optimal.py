"""Norm-optimal ILC and the stabilizing feedback for the non-minimum-phase tip output."""

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
from scipy.interpolate import BSpline

from compliant_ilc import ArmParams, AssumptionWarning
from compliant_ilc.analysis import (
    closed_loop_upright_poles,
    design_feedback,
    scaled_feedback,
    stiffness_change,
    upright_zeros,
)
from compliant_ilc.ilc import Problem, get_method, lifted, method_options, norm_optimal
from compliant_ilc.ilc.phases import swing_up
from compliant_ilc.simulate.record import Record
from compliant_ilc.simulate.trial import simulate
from compliant_ilc.system.feedback import Feedback, paper_feedback
from compliant_ilc.system.reference import MinimumJerk

DT = 1e-3
TIP2 = np.ones((1, 2))


@pytest.fixture(scope="module")
def arm2():
    return ArmParams.paper(2)


@pytest.fixture(scope="module")
def tip_design(arm2):
    return design_feedback(arm2, strategy="stabilizing", output=TIP2)


def _reference(tf, hold):
    ref = MinimumJerk(tf=tf, hold=hold)
    t = np.arange(int(round((tf + hold) / DT)) + 1) * DT
    return t, ref(t, 2)


# ----------------------------------------------------------------------------- the lifted sensitivity
def test_lifted_sensitivity_predicts_a_small_change(arm2, tip_design):
    """S theta, from the linearization along a trial, matches the simulated response to a small change."""
    t, yd = _reference(1.0, 0.0)
    fb = tip_design.feedback
    u0 = (0.8 * np.sin(3 * t) ** 2)[:, None]
    opts = norm_optimal.NormOptimalOptions(warm_start=0, knot_spacing=0.1)
    lr = norm_optimal.NormOptimalLearner(arm2, TIP2, yd, DT, u0, 1.0, fb, opts)
    tr = simulate(arm2, u0, dt=DT, output=TIP2, reference=yd, feedback=fb)
    F, G = lr._loop.linearize(tr.q, tr.qd, np.zeros((t.size, 3, 1)), tr.u_ff, yd)
    nt = lr.n_coefficients
    S = np.empty((t.size, 4, nt))
    w = np.ones(t.size)
    z = np.zeros((t.size, 2))
    assert lifted._lifted(
        F,
        G,
        lr._bidx,
        lr._bval,
        lr.nbasis,
        TIP2,
        w,
        w,
        w,
        np.zeros((t.size, 1)),
        z,
        z,
        np.empty((nt, nt)),
        np.empty(nt),
        S,
    )
    theta = 1e-3 * np.random.default_rng(0).standard_normal(lr.n_coefficients)
    tr2 = simulate(arm2, u0 + lr._expand(theta), dt=DT, output=TIP2, reference=yd, feedback=fb)
    dx = np.hstack([tr2.q - tr.q, tr2.qd - tr.qd])
    pred = S @ theta
    assert np.max(np.abs(dx)) > 1e-5
    assert np.max(np.abs(pred - dx)) < 1e-2 * np.max(np.abs(dx))


@pytest.mark.parametrize("mode", ["model", "measured"])
def test_lifted_normal_equations_are_the_sum_over_samples(arm2, tip_design, mode):
    """H = sum_k S_k^T W_k S_k and g = sum_k S_k^T w_k, from the stored S (the adjoint sums them otherwise)."""
    t, yd = _reference(0.6, 0.2)
    fb = dataclasses.replace(tip_design.feedback, mode=mode)
    u0 = (0.8 * np.sin(3 * t) ** 2)[:, None]
    lr = norm_optimal.NormOptimalLearner(
        arm2, TIP2, yd, DT, u0, 0.6, fb, norm_optimal.NormOptimalOptions(warm_start=0, knot_spacing=0.1)
    )
    tr = simulate(arm2, u0, dt=DT, output=TIP2, reference=yd, feedback=fb)
    q, qd, Z = lr._measured(tr)
    F, G = lr._loop.linearize(q, qd, Z, tr.u_ff, lr._yd_fb)
    nt, K = lr.n_coefficients, t.size
    rng = np.random.default_rng(2)
    wq, ws, wv = rng.uniform(0.5, 2.0, (3, K)) * (rng.uniform(size=(3, K)) > 0.3)  # some samples unweighted
    e, dq, v = rng.standard_normal((K, 1)), rng.standard_normal((K, 2)), rng.standard_normal((K, 2))
    H, g, S = np.empty((nt, nt)), np.empty(nt), np.empty((K, 4, nt))
    assert lifted._lifted(F, G, lr._bidx, lr._bval, lr.nbasis, TIP2, wq, ws, wv, e, dq, v, H, g, S)
    Sq, Sv = S[:, :2], S[:, 2:]
    CS = np.einsum("ri,kic->krc", TIP2, Sq)
    H_sum = (
        np.einsum("k,krc,krd->cd", wq, CS, CS)
        + np.einsum("k,kic,kid->cd", ws, Sq, Sq)
        + np.einsum("k,kic,kid->cd", wv, Sv, Sv)
    )
    g_sum = (
        -np.einsum("k,krc,kr->c", wq, CS, e)
        + np.einsum("k,kic,ki->c", ws, Sq, dq)
        + np.einsum("k,kic,ki->c", wv, Sv, v)
    )
    assert np.abs(H_sum).max() > 1e-6
    np.testing.assert_allclose(H, H_sum, rtol=0, atol=1e-12 * np.abs(H_sum).max())
    np.testing.assert_allclose(g, g_sum, rtol=0, atol=1e-12 * np.abs(g_sum).max())
    np.testing.assert_array_equal(H, H.T)


def test_hold_rate_term_is_exact_in_the_quadratic_model(arm2, tip_design):
    """The hold's input-rate term of the objective: its quadratic model in theta is exact."""
    t, yd = _reference(0.6, 0.4)
    u0 = (0.8 * np.sin(3 * t) ** 2)[:, None]
    opts = norm_optimal.NormOptimalOptions(warm_start=0, knot_spacing=0.1, hold_rate_weight=2.0)
    lr = norm_optimal.NormOptimalLearner(arm2, TIP2, yd, DT, u0, 0.6, tip_design.feedback, opts)
    off = norm_optimal.NormOptimalLearner(
        arm2, TIP2, yd, DT, u0, 0.6, tip_design.feedback, dataclasses.replace(opts, hold_rate_weight=0.0)
    )
    tr = simulate(arm2, u0, dt=DT, output=TIP2, reference=yd, feedback=tip_design.feedback)
    base, base0 = lr._linear_model(tr), off._linear_model(tr)
    theta = np.random.default_rng(3).standard_normal(lr.n_coefficients)
    dH, dg = base.Hobj - base0.Hobj, base.g - base0.g
    u1 = u0 + lr._expand(theta)
    rate = lambda u: np.diff(u[:, 0]) / DT  # noqa: E731
    ramp = np.where(t > 0.6 + 1e-12, (t - 0.6) / 0.4, 0.0)[:-1]
    direct = lambda u: 2.0 * np.sum(ramp * rate(u) ** 2) / t.size  # noqa: E731
    assert direct(u1) > 1e-3
    assert lr._effort(u0) == pytest.approx(direct(u0), rel=1e-12)
    assert direct(u1) - direct(u0) == pytest.approx(2.0 * dg @ theta + theta @ dH @ theta, rel=1e-9)
    # before the hold the term is silent: a change confined to [0, t_f - 0.2] leaves it alone
    early = u0 + (t < 0.4)[:, None] * 0.1 * np.sin(20 * t)[:, None]
    assert lr._effort(early) == pytest.approx(lr._effort(u0), rel=1e-12)


@pytest.mark.slow
def test_tip_swing_up_under_the_testbed_ends_at_the_equilibrium_input():
    """Under a servo lag the last samples of the input barely reach the joints within the trial; the
    hold's rate term brings the learned input to rest at the equilibrium, so the arm stays up."""
    arm = ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(20.0), payload=0.35)
    res = swing_up(
        arm,
        output="tip",
        method="norm-optimal",
        iterations=3,
        hold=2.0,
        fb_gains="design",
        initial_guess="reference",
        noise=0.002,
        lab="testbed",
    )
    u_end = res.trials[-1].u_ff[-200:, 0]
    assert np.max(np.abs(u_end - arm.equilibrium_input(arm.upright())[0])) < 0.05
    assert res.rms[-1] < 1e-2
    assert res.settle_error < 0.05


# ----------------------------------------------------------------------------- the step on a linear plant
# One link without gravity, I q'' + F q' + K q = u: a linear plant whose lifted response y = G u
# (zero-order hold, exact discretization) gives the optimum of the norm-optimal step in closed form.
LIN_T = 0.5
LIN_K = int(round(LIN_T / DT)) + 1
LIN_OPTIONS = norm_optimal.NormOptimalOptions(
    warm_start=0,
    refine=False,
    state_weight=0.0,
    velocity_weight=0.0,
    hold_rate_weight=0.0,
    knot_spacing=0.02,
    input_weight=1e-4,
    radius=1e3,
    max_radius=1e3,
)


@pytest.fixture(scope="module")
def linear_plant():
    """The arm, its lifted response G (K, K) from u to y = q, the sample times, a start u0 and yd."""
    arm = ArmParams(
        masses=[0.55], inertias=[0.01], lengths=[0.089], com=[0.085], damping=[0.1], stiffness=[1.0], gravity=0.0
    )
    inertia = 0.01 + 0.55 * 0.085**2
    A = np.array([[0.0, 1.0], [-1.0 / inertia, -0.1 / inertia]])
    aug = np.zeros((3, 3))
    aug[:2, :2] = A * DT
    aug[1, 2] = DT / inertia
    E = scipy.linalg.expm(aug)
    Ad, Bd = E[:2, :2], E[:2, 2]
    markov = np.zeros(LIN_K)  # y_k = sum_{l<k} markov[k - l] u_l
    x = Bd.copy()
    for i in range(1, LIN_K):
        markov[i] = x[0]
        x = Ad @ x
    G = np.zeros((LIN_K, LIN_K))
    for col in range(LIN_K):
        G[col + 1 :, col] = markov[1 : LIN_K - col]
    t = np.arange(LIN_K) * DT
    u0 = 0.2 * np.sin(7.0 * t)
    yd = np.zeros((LIN_K, 3, 1))
    yd[:, 0, 0] = 0.5 * np.sin(np.pi * t / LIN_T) ** 2
    return arm, G, t, u0, yd


def _spline_basis(t, spacing):
    """Clamped cubic B-splines with knots every ``spacing`` seconds over the trial, shape (K, nbasis)."""
    n_int = max(1, int(round(t[-1] / spacing)))
    knots = np.r_[[0.0] * 3, np.linspace(0.0, t[-1], n_int + 1), [t[-1]] * 3]
    return BSpline.design_matrix(t, knots, 3).toarray()


def _linear_step(linear_plant, options, limits=None):
    """The learner's next feedforward after one trial of u0 on the linear plant (the record built here)."""
    arm, G, t, u0, yd = linear_plant
    lr = norm_optimal.NormOptimalLearner(arm, [[1.0]], yd, DT, u0[:, None], LIN_T, None, options, input_limits=limits)
    lr.update(Record.from_arrays(t, G @ u0, u0))
    return lr.feedforward()[:, 0]


def _lifted_problem(linear_plant, options):
    """The stacked least squares of the step: ``min |a - A theta|^2``, du = B theta, and the cost of an input."""
    arm, G, t, u0, yd = linear_plant
    B = _spline_basis(t, options.knot_spacing)
    Q, R = options.track_weight / LIN_K, options.input_weight / LIN_K
    e0 = yd[:, 0, 0] - G @ u0
    A = np.vstack([math.sqrt(Q) * G @ B, math.sqrt(R) * B])
    a = np.r_[math.sqrt(Q) * e0, np.zeros(LIN_K)]

    def cost(u):
        e = yd[:, 0, 0] - G @ u
        return Q * e @ e + R * np.sum((u - u0) ** 2)

    return A, a, B, cost


def test_norm_optimal_step_is_the_lifted_least_squares_optimum(linear_plant):
    """du = B theta, theta = argmin ||e_j - G B theta||_Q^2 + ||B theta||_R^2, by numpy's lstsq."""
    u0 = linear_plant[3]
    A, a, B, _ = _lifted_problem(linear_plant, LIN_OPTIONS)
    du = B @ np.linalg.lstsq(A, a, rcond=None)[0]
    assert np.sqrt(np.mean(du**2)) < 0.1 * LIN_OPTIONS.radius  # the trust region is not active
    step = _linear_step(linear_plant, LIN_OPTIONS) - u0
    np.testing.assert_allclose(step, du, rtol=0, atol=1e-6 * np.abs(du).max())


def test_norm_optimal_step_on_the_trust_region_boundary(linear_plant):
    """A radius below the free step: the optimum of the step term R + mu / K with RMS(du) = radius."""
    u0 = linear_plant[3]
    A, a, B, _ = _lifted_problem(linear_plant, LIN_OPTIONS)
    free = np.sqrt(np.mean((B @ np.linalg.lstsq(A, a, rcond=None)[0]) ** 2))
    radius = 0.3 * free

    def du(mu):
        extra = math.sqrt(mu / LIN_K) * B
        return B @ np.linalg.lstsq(np.vstack([A, extra]), np.r_[a, np.zeros(LIN_K)], rcond=None)[0]

    mu = scipy.optimize.brentq(lambda mu: np.sqrt(np.mean(du(mu) ** 2)) - radius, 0.0, 1e6, xtol=1e-14, rtol=1e-14)
    expected = du(mu)
    options = dataclasses.replace(LIN_OPTIONS, radius=radius, min_radius=1e-9)
    step = _linear_step(linear_plant, options) - u0
    assert np.sqrt(np.mean(step**2)) == pytest.approx(radius, rel=1e-6)
    np.testing.assert_allclose(step, expected, rtol=0, atol=1e-6 * np.abs(expected).max())


def _constrained_optimum(linear_plant, A, a, B, limits):
    """The spline step of least cost with ``u0 + du`` in range and rate at every sample (SLSQP)."""
    u0 = linear_plant[3]
    lo, hi, rate = limits
    D = np.diff(B, axis=0)
    rows, rhs = [B, -B], [hi - u0, u0 - lo]
    if math.isfinite(rate):
        rows += [D, -D]
        rhs += [rate * DT - np.diff(u0), rate * DT + np.diff(u0)]
    C, c = np.vstack(rows), np.concatenate(rhs)
    keep = np.isfinite(c)
    C, c = C[keep], c[keep]
    H, g = A.T @ A, A.T @ a
    scale = 1.0 / (a @ a)  # the objective of order one: SLSQP's tolerance is absolute
    sol = scipy.optimize.minimize(
        lambda x: scale * (x @ H @ x - 2.0 * g @ x),
        np.zeros(B.shape[1]),
        jac=lambda x: scale * (2.0 * H @ x - 2.0 * g),
        constraints=[dict(type="ineq", fun=lambda x: c - C @ x, jac=lambda x: -C)],
        method="SLSQP",
        options=dict(ftol=1e-15, maxiter=500),
    )
    assert sol.success, sol.message
    assert np.all(C @ sol.x <= c + 1e-9 * np.abs(c).max()), "SLSQP's step is not feasible"
    return u0 + B @ sol.x


@pytest.mark.parametrize(
    "limits",
    [
        pytest.param((-1.0, 0.65, math.inf), id="range"),
        pytest.param((-math.inf, math.inf, 5.0), id="rate"),
        pytest.param((-0.1, 0.6, 6.0), id="range-and-rate"),
        pytest.param((-1.0, 0.5, math.inf), id="range-active-over-a-long-interval"),
    ],
)
def test_bounded_step_is_the_constrained_optimum_and_beats_clipping(linear_plant, limits):
    """With input limits the step is the least-cost feasible one; clipping the free step costs more."""
    u0 = linear_plant[3]
    A, a, B, cost = _lifted_problem(linear_plant, LIN_OPTIONS)
    lo, hi, rate = limits
    free = u0 + B @ np.linalg.lstsq(A, a, rcond=None)[0]
    clipped, _ = lifted.clip_input(free[:, None], limits, DT)
    best = _constrained_optimum(linear_plant, A, a, B, limits)
    u1 = _linear_step(linear_plant, LIN_OPTIONS, limits)
    assert lo <= u1.min() and u1.max() <= hi and np.abs(np.diff(u1)).max() <= rate * DT * (1 + 1e-12)
    assert cost(clipped[:, 0]) > 1.2 * cost(best)  # the limits matter: clipping afterwards is not the answer
    assert cost(u1) == pytest.approx(cost(best), rel=1e-5)


# ----------------------------------------------------------------------------- analysis at the upright
def test_tip_output_is_non_minimum_phase_and_the_designed_feedback_holds_the_upright(arm2, tip_design):
    z = upright_zeros(arm2, TIP2)
    assert np.max(z.real) > 1.0  # the right-half-plane zero of the tip angle
    assert np.all(upright_zeros(arm2, [[1.0, 0.5]]).real < 0)
    # Theorem 2's feedback destabilizes the tip output's upright; the design's holds it
    assert np.max(closed_loop_upright_poles(arm2, TIP2, paper_feedback()).real) > 0
    poles = closed_loop_upright_poles(arm2, TIP2, tip_design.feedback)
    assert np.max(poles.real) == pytest.approx(tip_design.abscissa)
    assert tip_design.abscissa < 0 and tip_design.robust_abscissa < 0
    assert np.all(tip_design.effective_gains <= 0) and tip_design.effective_gains[0] < 0  # the opposite sign
    assert tip_design.within_beta  # Proposition 1 with beta = 2
    # the two forms of Gamma have the same poles at the upright
    dinv = design_feedback(arm2, strategy="stabilizing", output=TIP2, gamma="dinv")
    assert dinv.feedback.gamma == "dinv" and dinv.feedback.scale < 0
    np.testing.assert_allclose(
        np.sort(closed_loop_upright_poles(arm2, TIP2, dinv.feedback).real),
        np.sort(closed_loop_upright_poles(arm2, TIP2, tip_design.feedback).real),
        rtol=1e-6,
        atol=1e-6,
    )


def test_stiffness_change_along_a_trial_near_the_hanging(arm2, tip_design):
    """Proposition 1 along a trial that stays near the hanging: the design's stiffness at the upright."""
    t, yd = _reference(0.5, 0.0)
    tr = simulate(arm2, np.zeros((t.size, 1)), dt=DT, output=TIP2, reference=yd, feedback=tip_design.feedback)
    sc = stiffness_change(arm2, tr, output=TIP2, reference=yd, feedback=tip_design.feedback)
    assert sc.max == pytest.approx(tip_design.stiffness, rel=1e-3)  # near the hanging the gain is that of the upright
    for missing in ("output", "reference"):
        with pytest.raises(ValueError, match=missing):
            stiffness_change(arm2, tr, **{k: v for k, v in dict(output=TIP2, reference=yd).items() if k != missing})


# ----------------------------------------------------------------------------- acceptance: the tip swing-up
def _swung_up(res, rms_tol):
    assert not res.diverged, res.stop_reason
    assert res.iterations_to(rms_tol) is not None, res.summary()
    assert res.upright_error <= 0.02 and res.velocity_error <= 0.05, res.summary()
    assert res.settle_error <= 0.02


def test_tip_swing_up_2dof_reaches_1e3_in_8_iterations():
    res = swing_up(2, output="tip", method="norm-optimal", hold=2.0, iterations=8)
    _swung_up(res, 1e-3)
    assert res.rms[-1] <= 1e-3
    assert res.fb_share[-1] < 0.05  # the learned input is feedforward
    assert any("non-minimum phase" in d for d in res.diagnostics)
    assert any("warm start" in d for d in res.diagnostics)
    assert res.design["method_options"]["warm_start"] > 0
    fb = Feedback(**res.design["feedback"])  # the run's feedback, rebuilt from its JSON-ready configuration
    assert fb.gains[0] == 200.0 and fb.gamma_matrix(1)[0, 0] > 0  # s < 0 and D(x_up) < 0


@pytest.mark.slow
def test_tip_swing_up_2dof_learns_from_zero_on_the_plant():
    """Without the warm start on the model, the plant's own trials learn the swing-up from u = 0."""
    res = swing_up(2, output="tip", method="norm-optimal", hold=2.0, iterations=8, warm_start=0)
    _swung_up(res, 1e-3)
    assert res.rms[0] > 1.0  # trial 1 applies feedback only


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_tip_swing_up_with_25_percent_model_error(seed):
    res = swing_up(2, output="tip", method="norm-optimal", hold=2.0, iterations=6, uncertainty=0.25, seed=seed)
    _swung_up(res, 1e-2)


# ----------------------------------------------------------------------------- step control
def test_rejected_step_shrinks_the_trust_region_and_returns_to_the_best(arm2, tip_design):
    t, yd = _reference(1.0, 0.5)
    opts = norm_optimal.NormOptimalOptions(warm_start=0, radius=0.5, min_radius=0.01)
    lr = norm_optimal.NormOptimalLearner(arm2, TIP2, yd, DT, np.zeros((t.size, 1)), 1.0, tip_design.feedback, opts)
    tr = simulate(arm2, lr.feedforward(), dt=DT, output=TIP2, reference=yd, feedback=tip_design.feedback)
    lr.update(tr)
    u1 = lr.feedforward()
    step1 = np.sqrt(np.mean((u1 - tr.u_ff) ** 2))
    assert step1 == pytest.approx(0.5, rel=1e-6)  # the first step is limited by the radius
    # report the old trial as the outcome of the step: no decrease, the step is rejected
    lr.update(tr)
    u2 = lr.feedforward()
    h = lr.history[-1]
    assert not h["accepted"] and h["ratio"] <= 0.0
    assert lr.radius == pytest.approx(0.25 * step1)
    assert np.sqrt(np.mean((u2 - tr.u_ff) ** 2)) <= lr.radius * (1 + 1e-6)
    with pytest.raises(ValueError, match="trust region collapsed"):
        for _ in range(10):
            lr.update(tr)
    np.testing.assert_array_equal(lr.feedforward(), tr.u_ff)  # back at the best input
    # below converged_rms the same collapse means convergence: the best input is held, no error
    opts = norm_optimal.NormOptimalOptions(warm_start=0, radius=0.5, min_radius=0.01, converged_rms=10.0)
    lr = norm_optimal.NormOptimalLearner(arm2, TIP2, yd, DT, np.zeros((t.size, 1)), 1.0, tip_design.feedback, opts)
    for _ in range(6):
        lr.update(tr)
    np.testing.assert_array_equal(lr.feedforward(), tr.u_ff)
    assert not lr.history[-1]["accepted"] and any("converged" in note for note in lr.notes)


@pytest.mark.slow
def test_a_nominal_far_outside_25_percent_is_refitted_and_swings_up(arm2):
    """Masses +60 %, springs +50 %: the first trial misses, the refit on it (noise-free) recovers the
    plant's base parameters, and the learner then converges as on an exact model."""
    bad = arm2.replace(masses=(0.88, 0.88), stiffness=(1.5, 1.5))
    res = swing_up(
        arm2,
        output="tip",
        method="norm-optimal",
        hold=2.0,
        iterations=4,
        nominal=bad,
        warm_start=10,
        fb_gains=(200.0, 40.0, 1.0),
        identify="off",  # the refit, not the identification phase, finds the arm
    )
    assert not res.diverged and all(tr.ok for tr in res.trials), res.stop_reason
    assert res.swung_up(rms_tol=1e-3), res.summary()
    assert res.rms[0] > 0.1 and res.model_estimates[0]["accepted"]


def test_a_nominal_whose_feedback_destabilizes_the_plant_stops_at_the_first_trial(arm2):
    """A nominal so wrong that the feedback designed on it makes the plant's sampled loop unstable:
    the run says so before the first trial, that trial blows up and learning stops with the reason."""
    worse = arm2.replace(masses=(1.5, 0.2), lengths=(0.15, 0.05), com=(0.14, 0.02), stiffness=(3.0, 0.3))
    with pytest.warns(AssumptionWarning, match="sampled closed loop at the upright .* is unstable"):
        res = swing_up(
            arm2,
            output="tip",
            method="norm-optimal",
            hold=1.0,
            iterations=3,
            nominal=worse,
            warm_start=3,
            fb_gains=(200.0, 40.0, 1.0),
            identify="off",  # the wrong model as given, not identified first
        )
    assert res.diverged and res.iterations == 0 and "blew up" in res.stop_reason
    assert res.continuation is None and any(d.startswith("Learning stopped") for d in res.diagnostics)
    # why: the feedback holds the nominal's upright, not the plant's
    assert np.max(closed_loop_upright_poles(worse, TIP2, res.feedback).real) < 0
    assert np.max(closed_loop_upright_poles(arm2, TIP2, res.feedback).real) > 0


# ----------------------------------------------------------------------------- determinism and options
@pytest.mark.slow
def test_same_seed_same_numbers():
    kw = dict(output="tip", method="norm-optimal", hold=1.0, tf=3.0, iterations=3, uncertainty=0.25, warm_start=2)
    a = swing_up(2, seed=4, **kw)
    b = swing_up(2, seed=4, **kw)
    c = swing_up(2, seed=5, **kw)
    np.testing.assert_array_equal(a.rms, b.rms)
    np.testing.assert_array_equal(a.last.u, b.last.u)
    assert not np.array_equal(a.rms, c.rms)


@pytest.mark.parametrize(
    "name, value",
    [
        ("knot_spacing", -0.1),
        ("radius", 0.0),
        ("max_radius", 0.5),
        ("min_radius", 2.0),
        ("accept_ratio", 1.5),
        ("warm_start", -1),
        ("input_weight", 0.0),
        ("track_weight", 0.0),
        ("feedback", "bogus"),
        ("fb_gamma", "x"),
        ("design_uncertainty", 1.0),
        ("state_weight", float("nan")),
        ("stall_tol", -1.0),
        ("converged_rms", 0.0),
        ("state_ramp", "yes"),
    ],
)
def test_bad_option_raises_naming_it(name, value):
    with pytest.raises(ValueError, match=name):
        norm_optimal.NormOptimalOptions(**{name: value})


def test_bad_options_through_swing_up():
    with pytest.raises(ValueError, match="knot_spacing"):
        swing_up(2, output="tip", method="norm-optimal", iterations=1, knot_spacing=0.0)
    with pytest.raises(TypeError, match="'foo'"):
        swing_up(2, output="tip", method="norm-optimal", iterations=1, foo=1.0)


def test_update_rejects_a_mismatched_trial(arm2, tip_design):
    t, yd = _reference(1.0, 0.0)
    lr = norm_optimal.NormOptimalLearner(
        arm2,
        TIP2,
        yd,
        DT,
        np.zeros((t.size, 1)),
        1.0,
        tip_design.feedback,
        norm_optimal.NormOptimalOptions(warm_start=0),
    )
    short = simulate(arm2, np.zeros((500, 1)), dt=DT, output=TIP2, reference=yd[:500], feedback=tip_design.feedback)
    with pytest.raises(ValueError, match="samples"):
        lr.update(short)
    assert math.isfinite(lr.radius)


def test_minimum_phase_output_uses_theorem2_feedback(arm2):
    law = get_method("norm-optimal")
    opts = method_options("norm-optimal", warm_start=0)
    yd = _reference(1.0, 0.0)[1]
    setup = law.build(
        Problem(nominal=arm2, C=np.array([[1.0, 0.5]]), yd=yd, dt=DT, tf=1.0, u0=np.zeros((1001, 1))), opts
    )
    assert setup.feedback == paper_feedback((200.0, 40.0, 1.0))
    assert isinstance(setup.learner, norm_optimal.NormOptimalLearner)
    setup = law.build(Problem(nominal=arm2, C=TIP2, yd=yd, dt=DT, tf=1.0, u0=np.zeros((1001, 1)), fb_scale=0.0), opts)
    assert setup.feedback is None


def test_fb_scale_scales_a_designed_constant_gamma():
    """fb_scale multiplies the designed feedback's Gamma also in its constant form (the tip's)."""
    kw = dict(output="tip", method="norm-optimal", tf=1.0, hold=0.5, fb_gains="design", iterations=1, warm_start=0)
    full = swing_up(2, **kw)
    half = swing_up(2, fb_scale=0.5, **kw)
    g1, g2 = np.asarray(full.feedback.gamma), np.asarray(half.feedback.gamma)
    assert full.feedback.gains == half.feedback.gains and not isinstance(full.feedback.gamma, str)
    np.testing.assert_allclose(g2, 0.5 * g1, rtol=1e-12)


def test_end_state_weight_is_spread_over_the_end_window(arm2, tip_design):
    """The end-state term weighs the mean over the last end_window seconds, not one noisy sample."""
    t, yd = _reference(0.6, 0.4)
    u0 = np.zeros((t.size, 1))
    one = norm_optimal.NormOptimalLearner(
        arm2, TIP2, yd, DT, u0, 0.6, tip_design.feedback, norm_optimal.NormOptimalOptions(warm_start=0, end_window=0.0)
    )
    win = norm_optimal.NormOptimalLearner(
        arm2, TIP2, yd, DT, u0, 0.6, tip_design.feedback, norm_optimal.NormOptimalOptions(warm_start=0, end_window=0.1)
    )
    (_, ws1, wv1), (_, ws2, wv2) = one._weights(), win._weights()
    d = ws2 - ws1
    assert d[-1] < 0 and np.all(d[-100:-1] > 0) and np.all(d[:-100] == 0)
    np.testing.assert_allclose(d[-100:-1], d[-100], rtol=1e-12)
    assert ws2.sum() == pytest.approx(ws1.sum(), rel=1e-12) and wv2.sum() == pytest.approx(wv1.sum(), rel=1e-12)
    # a noisy last sample moves the objective 100 times less
    q = np.tile(arm2.upright(), (t.size, 1))
    noisy = q.copy()
    noisy[-1] += 0.01
    r1a, _ = one._residual(q, np.zeros_like(q))
    r1b, _ = one._residual(noisy, np.zeros_like(q))
    r2a, _ = win._residual(q, np.zeros_like(q))
    r2b, _ = win._residual(noisy, np.zeros_like(q))
    jump1, jump2 = r1b @ r1b - r1a @ r1a, r2b @ r2b - r2a @ r2a
    assert jump2 < jump1 / 20


def test_a_constant_gamma_refuses_a_scale_it_would_ignore():
    with pytest.raises(ValueError, match="scale"):
        Feedback(gains=(1.0, 1.0, 0.1), gamma=0.05, scale=0.5)
    fb = scaled_feedback(Feedback(gains=(1.0, 1.0, 0.1), gamma=0.05), 0.5)
    assert fb.scale == 1.0 and fb.gamma == ((0.025,),)
