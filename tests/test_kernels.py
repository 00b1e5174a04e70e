"""The compiled kernels against the numpy reference dynamics (one formulation, two codes)."""

from __future__ import annotations

import itertools
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from compliant_ilc import ArmParams
from compliant_ilc.model import kernels

TOL = 1e-12
NS = [1, 2, 3, 4, 5, 6]
KINDS = list(itertools.product(["linear", "qbmove"], ["torque", "equilibrium"]))


def cases(n, elastic, input_kind, random_arm, random_state, seed, count=4, moderate=False):
    """Paper and random arms with one and several actuated joints, and random states.

    With a qbMove driven by its motor equilibrium (or when ``moderate``) the angles stay
    within 1 rad: further out qbMove torques reach 1e8 N m (the motor-equilibrium case far
    from zero has its own test, ``test_motor_equilibrium_far_from_zero``).
    """
    rng = np.random.default_rng(seed)
    actuations = [(0,)] + ([(0, n - 1)] if n >= 2 else [])
    for act in actuations:
        for p in (
            ArmParams.paper(n, elastic=elastic, input=input_kind, actuated=act),
            random_arm(rng, n, elastic=elastic, input=input_kind, actuated=act),
        ):
            for _ in range(count):
                q, qd, u = random_state(rng, p)
                if elastic == "qbmove" and (moderate or input_kind == "equilibrium"):
                    a = list(p.actuated)
                    shift = rng.uniform(-1.0, 1.0, n) - q
                    q = q + shift
                    if input_kind == "equilibrium":
                        u = u + shift[a]
                yield p, q, qd, u


def seed_of(n, elastic, input_kind):
    return 7000 + 10 * n + 2 * (elastic == "qbmove") + (input_kind == "torque")


def reference_rk4(p, q, qd, u, dt):
    f = lambda q_, v_: p.forward_dynamics(q_, v_, u)  # noqa: E731
    a1 = f(q, qd)
    v2 = qd + 0.5 * dt * a1
    a2 = f(q + 0.5 * dt * qd, v2)
    v3 = qd + 0.5 * dt * a2
    a3 = f(q + 0.5 * dt * v2, v3)
    v4 = qd + dt * a3
    a4 = f(q + dt * v3, v4)
    return (q + dt / 6 * (qd + 2 * v2 + 2 * v3 + v4), qd + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4))


@pytest.mark.parametrize("elastic, input_kind", KINDS)
@pytest.mark.parametrize("n", NS)
def test_accel(random_arm, random_state, rel_err, n, elastic, input_kind):
    for p, q, qd, u in cases(n, elastic, input_kind, random_arm, random_state, seed_of(n, elastic, input_kind)):
        out = np.full(n, np.nan)
        assert kernels.accel(q, qd, u, kernels.pack(p), out)
        expected = p.forward_dynamics(q, qd, u)
        assert rel_err(out, expected) <= TOL
        assert rel_err(kernels.forward_dynamics(p, q, qd, u), expected) <= TOL


@pytest.mark.parametrize("elastic", ["linear", "qbmove"])
@pytest.mark.parametrize("n", NS)
def test_mass_and_bias(random_arm, random_state, rel_err, n, elastic):
    for p, q, qd, _ in cases(n, elastic, "torque", random_arm, random_state, seed_of(n, elastic, "torque")):
        M = np.full((n, n), np.nan)
        N = np.full(n, np.nan)
        kernels.mass_and_bias(q, qd, kernels.pack(p), M, N)
        assert rel_err(M, p.mass_matrix(q)) <= TOL
        np.testing.assert_array_equal(M, M.T)
        assert rel_err(N, p.bias(q, qd)) <= TOL
        assert rel_err(kernels.mass_matrix(p, q), p.mass_matrix(q)) <= TOL
        assert rel_err(kernels.bias(p, q, qd), p.bias(q, qd)) <= TOL


@pytest.mark.parametrize("elastic, input_kind", KINDS)
@pytest.mark.parametrize("n", [1, 2, 4, 6])
def test_input_force_and_decoupling(random_arm, random_state, rel_err, n, elastic, input_kind):
    for p, q, _, u in cases(
        n, elastic, input_kind, random_arm, random_state, seed_of(n, elastic, input_kind) + 1, count=2
    ):
        pk = kernels.pack(p)
        f = np.full(n, np.nan)
        kernels.input_force(q, u, pk, f)
        assert rel_err(f, p.input_torque(q, u)) <= TOL
        # D = C M^-1 d(input torque)/du; for a motor equilibrium dT(q - theta)/dtheta = T'(q - theta)
        if input_kind == "torque":
            B = p.S
        else:
            B = p.elastic_stiffness(q, p.S @ u) @ p.S
        C = np.random.default_rng(n).uniform(-1.0, 1.0, (p.m, n))
        D = np.full((p.m, p.m), np.nan)
        assert kernels.decoupling(q, u, C, pk, D)
        # D = C x sums terms of either sign: its error is round-off of the terms, not of D
        # (at one q of these cases D is 1e-4 of their sizes' sum)
        x = np.linalg.solve(p.mass_matrix(q), B)
        assert np.all(np.abs(D - C @ x) <= TOL * (np.abs(C) @ np.abs(x)))


@pytest.mark.parametrize("elastic, input_kind", KINDS)
@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_rk4_step(random_arm, random_state, rel_err, n, elastic, input_kind):
    for p, q, qd, u in cases(
        n, elastic, input_kind, random_arm, random_state, seed_of(n, elastic, input_kind) + 2, count=2, moderate=True
    ):
        qn = np.full(n, np.nan)
        qdn = np.full(n, np.nan)
        assert kernels.rk4_step(q, qd, u, 1e-3, kernels.pack(p), qn, qdn)
        q_ref, qd_ref = reference_rk4(p, q, qd, u, 1e-3)
        assert rel_err(qn, q_ref) <= TOL
        assert rel_err(qdn, qd_ref) <= TOL


def test_accel_many_equals_a_loop(random_arm):
    rng = np.random.default_rng(11)
    p = random_arm(rng, 3, elastic="qbmove", input="torque", actuated=(0, 2))
    Q = rng.uniform(-np.pi, np.pi, (5, 3))
    QD = rng.uniform(-3.0, 3.0, (5, 3))
    U = rng.uniform(-1.0, 1.0, (5, 2))
    out = np.full((5, 3), np.nan)
    assert kernels.accel_many(Q, QD, U, kernels.pack(p), out)
    loop = np.array([kernels.forward_dynamics(p, Q[k], QD[k], U[k]) for k in range(5)])
    np.testing.assert_array_equal(out, loop)


def test_pack_batch_stacks_the_packs(random_arm):
    rng = np.random.default_rng(12)
    arms = [random_arm(rng, 3) for _ in range(4)]
    batch = kernels.pack_batch(arms)
    for b, p in enumerate(arms):
        for stacked, single in zip(batch, kernels.pack(p)):
            np.testing.assert_array_equal(stacked[b], single)


def test_pack_is_cached_and_read_only():
    p = ArmParams.paper(3, elastic="qbmove")
    pk = kernels.pack(p)
    assert kernels.pack(p) is pk
    for a in (pk.h, pk.gmu, pk.damp, pk.coeff, pk.kappa, pk.act):
        assert not a.flags.writeable
    with pytest.raises(ValueError):
        pk.damp[0] = 0.0
    # an equal arm packs to the same numbers; a changed one gets its own pack
    for a, b in zip(kernels.pack(ArmParams.paper(3, elastic="qbmove")), pk):
        np.testing.assert_array_equal(a, b)
    q = p.replace(damping=(0.2, 0.1, 0.1))
    assert kernels.pack(q).damp[0] == 0.2 and pk.damp[0] == 0.1


def test_cholesky_rejects_indefinite_matrices():
    L = np.zeros((2, 2))
    assert not kernels.cholesky(np.array([[1.0, 2.0], [2.0, 1.0]]), L)
    A = np.array([[4.0, 2.0], [2.0, 3.0]])
    assert kernels.cholesky(A, L)
    np.testing.assert_allclose(L @ L.T, A, rtol=1e-15)
    x = np.empty(2)
    kernels.cho_solve(L, np.array([1.0, 2.0]), x)
    np.testing.assert_allclose(A @ x, [1.0, 2.0], rtol=1e-14)


@given(
    st.floats(0.05, 20.0),
    st.floats(0.05, 20.0),
    st.floats(-0.99, 0.99),
    st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=2),
)
@settings(max_examples=200, deadline=None)
def test_the_mass_solve_of_two_joints_is_the_linear_solve(a, d, rho, b):
    """Two joints: Cramer's rule (mass_factor, mass_solve) solves M x = b to round-off, in place too.

    Against the exact solution of the rounded M and b (rational arithmetic): the error of a
    backward-stable solve, a few eps times the condition number, plus the absolute error of
    gradual underflow (a few units of the smallest subnormal, times ||M^-1||) where the terms
    of the solution are subnormal.
    """
    M = np.array([[a, rho * np.sqrt(a * d)], [rho * np.sqrt(a * d), d]])
    F = np.full((2, 2), np.nan)
    assert kernels.mass_factor(M, F)
    b = np.array(b)
    x = np.empty(2)
    kernels.mass_solve(F, b, x)
    m = [[Fraction(float(v)) for v in row] for row in M]
    r = [Fraction(float(v)) for v in b]
    det = m[0][0] * m[1][1] - m[0][1] * m[1][0]
    exact = np.array([float((m[1][1] * r[0] - m[0][1] * r[1]) / det), float((m[0][0] * r[1] - m[1][0] * r[0]) / det)])
    lo, hi = np.linalg.eigvalsh(M)
    bound = 8 * np.finfo(float).eps * (hi / lo) * (np.abs(exact).max() + np.abs(b).max() / hi)
    bound += 16 * np.finfo(float).smallest_subnormal * (1.0 + 1.0 / lo)
    assert np.abs(x - exact).max() <= bound
    kernels.mass_solve(F, b, b)  # x may be b
    np.testing.assert_array_equal(b, x)


def test_the_mass_factor_rejects_what_is_not_positive_definite():
    F = np.empty((2, 2))
    for M in (
        [[1.0, 2.0], [2.0, 1.0]],
        [[-1.0, 0.0], [0.0, 1.0]],
        [[1.0, 1.0], [1.0, 1.0]],
        [[np.nan, 0.0], [0.0, 1.0]],
    ):
        assert not kernels.mass_factor(np.array(M), F), M
        assert not kernels.cholesky(np.array(M), np.empty((2, 2))), M


@pytest.mark.parametrize("n", [1, 3, 5])
def test_the_mass_factor_of_other_sizes_is_the_cholesky_factor(n):
    rng = np.random.default_rng(n)
    A = rng.normal(size=(n, n))
    M = A @ A.T + n * np.eye(n)
    F, L = np.empty((n, n)), np.empty((n, n))
    assert kernels.mass_factor(M, F) and kernels.cholesky(M, L)
    np.testing.assert_array_equal(F, L)
    b, x, y = rng.normal(size=n), np.empty(n), np.empty(n)
    kernels.mass_solve(F, b, x)
    kernels.cho_solve(L, b, y)
    np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("q1", [np.pi, 2 * np.pi])
def test_motor_equilibrium_far_from_zero(rel_err, q1):
    """The springs are evaluated at q - S u: no cancellation of T(q) ~ 1e8 N m far from q = 0."""
    p = ArmParams.paper(2, elastic="qbmove")
    q = np.array([q1, 0.1])
    qd = np.array([0.5, -0.3])
    u = np.array([q1 - 0.2])
    assert rel_err(kernels.forward_dynamics(p, q, qd, u), p.forward_dynamics(q, qd, u)) <= TOL
