"""The norm-optimal step: the least-squares residual without the normal matrix, and the refined trust-region step."""

import numpy as np
import pytest

from compliant_ilc import ArmParams
from compliant_ilc.analysis import design_feedback
from compliant_ilc.ilc import lifted, norm_optimal
from compliant_ilc.simulate.trial import simulate
from compliant_ilc.system.reference import MinimumJerk

DT = 1e-3
TIP2 = np.ones((1, 2))


@pytest.fixture(scope="module")
def case():
    arm = ArmParams.paper(2)
    fb = design_feedback(arm, strategy="stabilizing", output=TIP2).feedback
    tf, hold = 0.6, 0.3
    t = np.arange(int(round((tf + hold) / DT)) + 1) * DT
    yd = MinimumJerk(tf=tf, hold=hold)(t, 2)
    u0 = (0.8 * np.sin(3 * t) ** 2)[:, None]
    return arm, fb, t, yd, u0, tf


def _learner(case, **options):
    arm, fb, t, yd, u0, tf = case
    opts = norm_optimal.NormOptimalOptions(warm_start=0, knot_spacing=0.1, **options)
    lr = norm_optimal.NormOptimalLearner(arm, TIP2, yd, DT, u0, tf, fb, opts)
    tr = simulate(arm, u0, dt=DT, output=TIP2, reference=yd, feedback=fb)
    return lr, tr


def test_gradient_kernel_is_the_least_squares_residual_times_the_stored_jacobian(case):
    """J^T (r + J theta) and ||r + J theta||^2 from the two passes equal those of the stored sensitivity."""
    lr, tr = _learner(case)
    lin = lr._linearization(tr)
    nt, K = lr.n_coefficients, tr.q.shape[0]
    H, g, S = np.empty((nt, nt)), np.empty(nt), np.empty((K, 4, nt))
    assert lifted._lifted(lin.F, lin.G, lr._bidx, lr._bval, lr.nbasis, TIP2, *lin[2:], H, g, S)
    rows = [
        -np.sqrt(lin.wq)[:, None] * np.einsum("ri,kic->kc", TIP2, S[:, :2]),
        *(np.sqrt(lin.ws)[:, None] * S[:, i] for i in range(2)),
        *(np.sqrt(lin.wv)[:, None] * S[:, 2 + i] for i in range(2)),
    ]
    r = [np.sqrt(lin.wq) * lin.e[:, 0], *(np.sqrt(lin.ws) * lin.dq[:, i] for i in range(2))]
    r += [np.sqrt(lin.wv) * lin.qd[:, i] for i in range(2)]
    J, r = np.vstack(rows), np.concatenate(r)
    theta = np.random.default_rng(1).standard_normal(nt)
    grad = np.empty(nt)
    cost = lifted._lifted_gradient(lin.F, lin.G, lr._bidx, lr._bval, lr.nbasis, TIP2, *lin[2:], theta, grad)
    res = r + J @ theta
    np.testing.assert_allclose(grad, J.T @ res, rtol=0, atol=1e-10 * np.abs(J.T @ res).max())
    assert cost == pytest.approx(res @ res, rel=1e-10)
    np.testing.assert_allclose(g, J.T @ r, rtol=0, atol=1e-10 * np.abs(g).max())


@pytest.mark.parametrize("effort", [0.0, 0.3])
def test_model_gradient_is_that_of_the_quadratic_model(case, effort):
    """g + Hobj theta without the normal matrix, hold rate and effort included."""
    lr, tr = _learner(case, effort_weight=effort, hold_rate_weight=2.0)
    base = lr._linear_model(tr)
    theta = 1e-2 * np.random.default_rng(2).standard_normal(lr.n_coefficients)
    direct = base.g + base.Hobj @ theta
    np.testing.assert_allclose(lr._model_gradient(base, theta), direct, rtol=0, atol=1e-9 * np.abs(direct).max())


@pytest.mark.parametrize("radius", [1e-3, 1e-1, 1e3])
def test_step_solves_the_trust_region_problem(case, radius):
    """Inside: H theta = -g; on the boundary: ||B theta||_rms = radius and (H + mu M) theta = -g with mu > 0."""
    lr, tr = _learner(case)
    base = lr._linear_model(tr)
    theta, pred, step = lr._solve(base, radius)
    M, H, g = lr._gram_m, base.H, base.g
    assert step == pytest.approx(np.sqrt(theta @ M @ theta), rel=1e-12)
    assert pred == pytest.approx(-(2.0 * g @ theta + theta @ base.Hobj @ theta), rel=1e-12)
    free = np.linalg.lstsq(H, -g, rcond=None)[0]
    if np.sqrt(free @ M @ free) <= radius:
        np.testing.assert_allclose(theta, free, rtol=0, atol=1e-6 * np.abs(free).max())
        return
    assert step == pytest.approx(radius, rel=1e-6)
    Mt = M @ theta
    resid = H @ theta + g
    mu = -(Mt @ resid) / (Mt @ Mt)
    assert mu > 0.0
    np.testing.assert_allclose(resid, -mu * Mt, rtol=0, atol=1e-6 * np.abs(g).max())
    assert pred > 0.0


def test_refinement_lowers_the_least_squares_gradient_at_the_step(case):
    """The refined step's gradient of the model, formed from J and r, is smaller than the unrefined one's."""
    lr, tr = _learner(case)
    base = lr._linear_model(tr)
    nt = lr.n_coefficients
    theta0, mu = np.empty(nt), np.zeros(1)
    assert lifted._trust_step(base.H, base.g, lr._gram_m, 1e3, theta0, mu) == 0
    assert mu[0] == 0.0

    def kkt(theta):
        return np.abs(lr._model_gradient(base, theta) + lr.options.input_weight * (lr._gram_m @ theta)).max()

    theta1 = lr._refined(base, theta0, 0.0)
    assert kkt(theta1) <= kkt(theta0)
    assert kkt(theta1) < 1e-10 * np.abs(base.g).max()
