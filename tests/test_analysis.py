"""Tests of the analysis package: linearization, spectra, zero dynamics, conditions and design.

Layers: analytic cases (elastic pendulum, fully actuated arm), independent formulations
(central differences of the dynamics, python-control, transfer-function numerators, the
quadratic eigenvalue problem), and the designs verified by closed-loop simulation.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import scipy.signal

from compliant_ilc import ArmParams
from compliant_ilc.analysis import (
    AnalysisReport,
    analyze,
    check_assumption6,
    closed_loop,
    convergence_condition,
    decoupling_path,
    design_feedback,
    design_output,
    diagnose,
    feedback_input,
    gershgorin,
    linearize,
    paper_form,
    relative_degree,
    stiffness_change,
    zero_dynamics,
)
from compliant_ilc.model import dynamics
from compliant_ilc.simulate import simulate
from compliant_ilc.system.feedback import Feedback
from compliant_ilc.system.reference import MinimumJerk

# Sec. IV-A prints these for the arm of its stated parameters (sign convention: eigenvalues).
PAPER_OPEN_LOOP = {2: [-7 + 6.5j, -7 - 6.5j, -3.4, 2.1], 3: [-2.4, -3.0, 3.2, -5.2, -31.0, -83.0]}
PAPER_CLOSED_LOOP = {
    2: [-49.0, -9.0, -0.22 + 3j, -0.22 - 3j],
    3: [-2.0 + 0.67j, -2.0 - 0.67j, -3.0, -9.7, -27 + 65j, -27 - 65j],
}
# What eqs. (27)-(28) give for those parameters (linear springs, torque input, tip output).
OURS_OPEN_LOOP = {
    2: [2.572501, -4.637272, -10.398136 - 6.420403j, -10.398136 + 6.420403j],
    3: [4.282996, -5.193797, -5.609665 - 3.715297j, -5.609665 + 3.715297j, -10.349075, -17.266254],
}
OURS_TIP_ZEROS = {2: [31.632138, -7.598009], 3: [9.691974, -5.47779, -10.136907, -45.50965]}
OURS_CLOSED_LOOP_TIP = {2: [20.52413, -5.614514, -8.31743, -26.005643]}


def _match(a, b, rtol=1e-6):
    """Max relative distance between two multisets of complex numbers (optimal pairing)."""
    a = np.asarray(a, dtype=complex).ravel()
    b = np.asarray(b, dtype=complex).ravel()
    assert a.size == b.size, f"{a} vs {b}"
    if a.size == 0:
        return 0.0
    cost = np.abs(a[:, None] - b[None, :]) / np.maximum(1.0, np.abs(b[None, :]))
    r, c = scipy.optimize.linear_sum_assignment(cost)
    return float(cost[r, c].max())


def pendulum(K):
    return ArmParams(masses=[0.5], inertias=[0.01], lengths=[0.3], com=[0.2], damping=[0.05], stiffness=[K])


def passive_equilibrium(arm, q1):
    """(q1, q2, ..., qn) with every passive joint balanced (gravity against its spring)."""

    def torque(qp):
        q = np.r_[q1, qp]
        return (arm.gravity_torque(q) + arm.elastic_torque(q))[1:]

    qp, _, ok, msg = scipy.optimize.fsolve(torque, np.zeros(arm.n - 1), xtol=1e-13, full_output=True)
    assert ok == 1, msg
    return np.r_[q1, qp]


def hold_reference(tf):
    """The constant reference pi of :func:`hold`."""
    return MinimumJerk(y_i=np.pi, y_f=np.pi, tf=tf)


def hold(arm, output, feedback, dq, tf=5.0, dt=1e-3):
    """Hold the upright from an offset with the equilibrium input and a constant reference pi."""
    K = int(round(tf / dt)) + 1
    u = np.tile(arm.equilibrium_input(), (K, 1))
    return simulate(
        arm, u, dt=dt, output=output, reference=hold_reference(tf), feedback=feedback, q0=arm.upright() + dq
    )


# ---------------------------------------------------------------------------- analytic cases
@pytest.mark.parametrize("K", [0.5, 3.0])
def test_pendulum_upright_and_hanging_eigenvalues(K):
    arm = pendulum(K)
    m, J, a, F, g = 0.5, 0.01, 0.2, 0.05, arm.gravity
    inertia = J + m * a**2
    for q, sgn in ((np.pi, -1.0), (0.0, 1.0)):
        lin = linearize(arm, [q], output="tip")
        expected = np.roots([inertia, F, K + sgn * m * g * a])
        assert _match(lin.eigenvalues, expected, 1e-9) < 1e-9
        assert np.allclose(lin.decoupling, 1.0 / inertia)
        zd = zero_dynamics(lin)
        assert zd.eigenvalues.size == 0 and zd.relative_degree == 2 and zd.minimum_phase
    a6 = check_assumption6(linearize(arm))
    assert len(a6.unstable_eigenvalues) == (1 if K < m * g * a else 0) and a6.allowed == 2 and a6.holds


def test_pendulum_closed_loop_characteristic_polynomial():
    """Theorem 2's feedback on y = q: (1 + U2) s^2 + (U1 + F/I) s + U0 + (K - m g a)/I = 0."""
    arm = pendulum(0.5)
    inertia = 0.01 + 0.5 * 0.2**2
    U = (30.0, 8.0, 0.5)
    cl = closed_loop(linearize(arm), Feedback(gains=U))
    expected = np.roots([1 + U[2], U[1] + 0.05 / inertia, U[0] + (0.5 - 0.5 * arm.gravity * 0.2) / inertia])
    assert _match(cl.eigenvalues, expected, 1e-9) < 1e-9
    assert cl.stable and np.isclose(cl.rho_fb, 1 / (1 + U[2]))


def test_fully_actuated_arm_has_no_zero_dynamics():
    arm = ArmParams.paper(2, actuated=(0, 1))
    lin = linearize(arm, output=np.eye(2))
    for method in ("normal_form", "pencil"):
        assert zero_dynamics(lin, method=method).eigenvalues.size == 0
    assert relative_degree(lin) == 2
    assert np.allclose(lin.decoupling, np.linalg.inv(lin.mass_matrix))
    # Theorem 2 on y = q: (1 + U2) q'' + U1 q' + U0 q = -A21 q - A22 q', a quadratic eigenproblem
    U = (200.0, 40.0, 1.0)
    cl = closed_loop(lin, Feedback(gains=U))
    n = 2
    comp = np.block(
        [
            [np.zeros((n, n)), np.eye(n)],
            [-(U[0] * np.eye(n) + lin.A21) / (1 + U[2]), -(U[1] * np.eye(n) + lin.A22) / (1 + U[2])],
        ]
    )
    assert _match(cl.eigenvalues, np.linalg.eigvals(comp)) < 1e-9
    assert cl.stable
    report = analyze(arm, output=np.eye(2))
    assert report.minimum_phase and report.to_dict()["zero_dynamics_eigenvalues"] == []


# ---------------------------------------------------------------------------- linearization
ARMS = {
    "linear-torque": lambda: ArmParams.paper(2),
    "linear-equilibrium": lambda: ArmParams.paper(2, input="equilibrium"),
    "qbmove-equilibrium": lambda: ArmParams.paper(2, elastic="qbmove", theta_s=np.radians(20)),
    "qbmove-torque": lambda: ArmParams.paper(2, elastic="qbmove", input="torque"),
    "linear-3dof": lambda: ArmParams.paper(3, payload=0.35),
}


@pytest.mark.parametrize("kind", sorted(ARMS))
@pytest.mark.parametrize("where", ["upright", "tilted"])
def test_analytic_linearization_matches_central_differences(kind, where):
    arm = ARMS[kind]()
    q_bar = arm.upright() if where == "upright" else passive_equilibrium(arm, 2.5)
    la = linearize(arm, q_bar, output=np.r_[1.0, 0.5 * np.ones(arm.n - 1)])
    ln = linearize(arm, q_bar, output=np.r_[1.0, 0.5 * np.ones(arm.n - 1)], method="numeric")
    assert np.abs(la.A - ln.A).max() <= 1e-6 * np.abs(la.A).max()
    assert np.abs(la.B - ln.B).max() <= 1e-6 * np.abs(la.B).max()
    # eq. (28): the blocks
    n = arm.n
    assert np.allclose(la.A[:n, n:], np.eye(n)) and np.allclose(la.A[:n, :n], 0)
    assert np.allclose(la.mass_matrix @ la.A21, la.gravity_jacobian + la.stiffness)
    assert np.allclose(la.mass_matrix @ la.A22, np.diag(arm.damping))
    assert np.allclose(la.C @ la.A @ la.B, la.C1 @ la.B2)


def test_equilibrium_input_jacobian_is_spring_stiffness():
    """For a motor-equilibrium input, dF/du = S sigma_a(q_a - u_bar) (here at a tilted equilibrium)."""
    arm = ArmParams.paper(2, elastic="qbmove", theta_s=np.radians(20))
    q_bar = passive_equilibrium(arm, 2.0)
    lin = linearize(arm, q_bar)
    sigma = arm.elastic_stiffness(q_bar, arm.S @ lin.u_bar)[0, 0]
    assert np.allclose(lin.input_matrix, arm.S * sigma)
    assert np.allclose(lin.B2, np.linalg.solve(lin.mass_matrix, arm.S) * sigma)


def test_not_an_equilibrium_raises_naming_the_parameter():
    arm = ArmParams.paper(2)
    with pytest.raises(ValueError, match="q_bar"):
        linearize(arm, [1.0, 0.3])
    with pytest.raises(ValueError, match="q_bar"):
        linearize(arm, [np.pi, 0.0, 0.0])
    with pytest.raises(ValueError, match="u_bar"):
        linearize(arm, arm.upright(), u_bar=[1.0])
    lin = linearize(arm, arm.upright(), u_bar=[np.pi])  # K_11 pi holds the upright
    assert np.allclose(lin.u_bar, np.pi)


@pytest.mark.parametrize(
    "output, match",
    [
        ([1.0, 0.5, 0.5], "entries"),
        ([0.0, 0.0], "all zero"),
        ([[1.0, 0.0], [0.0, 1.0]], "square"),
        ([np.nan, 1.0], "finite"),
    ],
)
def test_bad_output_raises(output, match):
    arm = ArmParams.paper(2)
    with pytest.raises(ValueError, match=match):
        linearize(arm, output=output)
    with pytest.raises(ValueError, match=match):
        analyze(arm, output=output)


def test_bad_options_raise():
    arm = ArmParams.paper(2)
    with pytest.raises(ValueError, match="fb_gains"):
        analyze(arm, fb_gains=(1.0, 2.0))
    with pytest.raises(ValueError, match="beta"):
        analyze(arm, beta=-1.0)
    with pytest.raises(ValueError, match="method"):
        linearize(arm, method="exact")
    with pytest.raises(ValueError, match="arm"):
        design_output(ArmParams.paper(2, actuated=(0, 1)))
    with pytest.raises(ValueError, match="arm"):
        analyze("paper")
    with pytest.raises(ValueError, match="tip"):
        linearize(ArmParams.paper(2, actuated=(0, 1)), output="tip")
    with pytest.raises(ValueError, match="epsilon"):
        trial = hold(arm, [1, 0.5], Feedback(), [0.0, 0.0], tf=0.1)
        convergence_condition(arm, trial, output=[1, 0.5], epsilon=1.0)


# ---------------------------------------------------------------------------- spectra, cross-checked
def _ss2tf_zeros(lin):
    """Zeros of a SISO linearization as roots of its transfer-function numerator (scipy.signal)."""
    num, _ = scipy.signal.ss2tf(lin.A, lin.B, lin.C, np.zeros((1, 1)))
    num = np.trim_zeros(num[0], "f")
    num = num[np.argmax(np.abs(num) > 1e-9 * np.abs(num).max()) :]
    return np.roots(num)


CASES = [(2, "tip"), (2, [1.0, 0.5]), (3, "tip"), (3, [1.0, 0.5, 0.5]), (2, [1.0, -0.3])]


@pytest.mark.parametrize("n, output", CASES)
def test_spectra_match_python_control_and_transfer_function(n, output):
    control = pytest.importorskip("control")
    for arm in (ArmParams.paper(n), ArmParams.paper(n, elastic="qbmove")):
        lin = linearize(arm, output=output)
        sys = control.ss(lin.A, lin.B, lin.C, np.zeros((1, 1)))
        assert _match(lin.eigenvalues, control.poles(sys)) < 1e-8
        zc = np.asarray(control.zeros(sys))
        zc = zc[np.abs(zc) < 1e6]  # python-control leaves the double infinite zero as ~1e8 values
        for method in ("normal_form", "pencil"):
            assert _match(zero_dynamics(lin, method=method).eigenvalues, zc) < 1e-6
        assert _match(zero_dynamics(lin).eigenvalues, _ss2tf_zeros(lin)) < 1e-6


def test_closed_loop_matches_python_control_feedback():
    """eq. (33) is a static state feedback: control.feedback of the open loop with -K gives the same poles."""
    control = pytest.importorskip("control")
    lin = linearize(ArmParams.paper(3), output=[1.0, 0.5, 0.5])
    cl = closed_loop(lin, Feedback(gains=(50.0, 5.0, 1.0)))
    plant = control.ss(lin.A, lin.B, np.eye(6), np.zeros((6, 1)))
    closed = control.feedback(plant, control.ss([], [], [], -cl.K), sign=-1)
    assert _match(cl.eigenvalues, control.poles(closed)) < 1e-8


@pytest.mark.parametrize("n", [2, 3])
def test_paper_open_loop_eigenvalues_do_not_match_sec_IV_A(n):
    """Record: Sec. IV-A's eigenvalue lists do not follow from its stated parameters (DESIGN finding 5).

    2-DoF: ours +2.573, -4.637, -10.40 +- 6.420i; the paper prints -7 +- 6.5i, -3.4, +2.1.
    3-DoF: ours +4.283, -5.194, -5.610 +- 3.715i, -10.35, -17.27; the paper prints
    -2.4, -3, +3.2, -5.2, -31, -83. Both agree on one unstable real eigenvalue.
    """
    control = pytest.importorskip("control")
    lin = linearize(ArmParams.paper(n))
    assert _match(lin.eigenvalues, OURS_OPEN_LOOP[n], 1e-6) < 1e-6
    assert _match(lin.eigenvalues, control.poles(control.ss(lin.A, lin.B, lin.C, 0))) < 1e-8
    assert _match(lin.eigenvalues, PAPER_OPEN_LOOP[n]) > 0.1
    assert np.sum(lin.eigenvalues.real > 0) == 1 == np.sum(np.real(PAPER_OPEN_LOOP[n]) > 0)
    # and with Table I's feedback the tip closed loop is unstable here, stable in the paper
    cl = closed_loop(lin, Feedback(gains=(200.0, 40.0, 1.0)))
    assert not cl.stable and all(np.real(PAPER_CLOSED_LOOP[n]) < 0)
    if n in OURS_CLOSED_LOOP_TIP:
        assert _match(cl.eigenvalues, OURS_CLOSED_LOOP_TIP[n]) < 1e-6


def _state_derivative(arm, x, u):
    """(qd, qdd) of eq. (1) by the reference numpy dynamics, shape (2n,)."""
    n = arm.n
    return np.r_[x[n:], dynamics.forward_dynamics(arm, x[:n], x[n:], np.atleast_1d(u))]


def _central_jacobian(f, x0, h=1e-6):
    """d f / d x at x0 by central differences, shape (f.size, x0.size)."""
    cols = []
    for i in range(x0.size):
        dx = np.zeros(x0.size)
        dx[i] = h
        cols.append((f(x0 + dx) - f(x0 - dx)) / (2 * h))
    return np.array(cols).T


def _theorem2_closed_loop(arm, c, gains):
    """State derivative of the arm under Theorem 2's feedback about the upright, y_d = c q_up held.

    u = u_bar + D^-1 (Ups_0 (y_d - y) - Ups_1 y' - Ups_2 y''), with y'' = a(x) + D(x) u itself
    depending on u (the implicit loop of eqs. 33-34): solved here for u at every state.
    """
    n, u_bar, yd = arm.n, float(arm.equilibrium_input()[0]), float(c @ arm.upright())
    U0, U1, U2 = gains

    def f(x):
        q, qd = x[:n], x[n:]
        a = c @ dynamics.forward_dynamics(arm, q, qd, [0.0])
        D = c @ dynamics.forward_dynamics(arm, q, qd, [1.0]) - a  # qdd is affine in a torque
        u = (u_bar + (U0 * (yd - c @ q) - U1 * (c @ qd) - U2 * a) / D) / (1.0 + U2)
        return _state_derivative(arm, x, u)

    return f


@pytest.mark.parametrize("n", [2, 3])
def test_tip_closed_loop_eigenvalues_from_the_reference_dynamics(n):
    """Theorem 2's feedback on the tip output: the spectrum of the closed loop linearized independently.

    Central differences of the reference numpy dynamics with the implicit feedback law solved
    at each state, against ``closed_loop`` (eq. 33) and, for 2-DoF, the recorded numbers.
    """
    arm = ArmParams.paper(n)
    gains = (200.0, 40.0, 1.0)
    x_up = np.r_[arm.upright(), np.zeros(n)]
    A_cl = _central_jacobian(_theorem2_closed_loop(arm, np.ones(n), gains), x_up)
    ev = np.linalg.eigvals(A_cl)
    cl = closed_loop(linearize(arm), Feedback(gains=gains))
    assert _match(cl.eigenvalues, ev) < 1e-6
    if n in OURS_CLOSED_LOOP_TIP:
        assert _match(OURS_CLOSED_LOOP_TIP[n], ev) < 1e-6
    assert np.max(ev.real) > 0  # the feedback destabilizes the tip output's upright (DESIGN finding 2)


def _rosenbrock_zeros(A, B, C):
    """Transmission zeros: the finite generalized eigenvalues of [[A, B], [C, 0]] - s [[I, 0], [0, 0]]."""
    nx, m = B.shape
    M = np.block([[A, B], [C, np.zeros((C.shape[0], m))]])
    N = np.zeros_like(M)
    N[:nx, :nx] = np.eye(nx)
    w = scipy.linalg.eig(M, N, right=False)
    return w[np.isfinite(w) & (np.abs(w) < 1e8)]


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("gravity", [0.0, 9.81, 20.0])
def test_tip_zeros_from_the_rosenbrock_matrix_of_the_reference_dynamics(n, gravity):
    """The tip output's zeros at the upright, without python-control: a right-half-plane zero for any gravity."""
    arm = ArmParams.paper(n).replace(gravity=gravity)
    x_up = np.r_[arm.upright(), np.zeros(n)]
    u_bar = arm.equilibrium_input()
    A = _central_jacobian(lambda x: _state_derivative(arm, x, u_bar), x_up)
    B = _central_jacobian(lambda u: _state_derivative(arm, x_up, u), u_bar)
    z = _rosenbrock_zeros(A, B, np.r_[np.ones(n), np.zeros(n)][None, :])
    assert z.size == 2 * n - 2  # relative degree 2: two infinite zeros
    assert _match(zero_dynamics(linearize(arm)).eigenvalues, z) < 1e-6
    if gravity == 9.81:
        assert _match(OURS_TIP_ZEROS[n], z) < 1e-6
    assert np.max(z.real) > 1.0  # non-minimum phase (DESIGN finding 1)


@pytest.mark.parametrize("n, output", CASES)
def test_zero_dynamics_match_the_rosenbrock_pencil(n, output):
    for arm in (ArmParams.paper(n), ArmParams.paper(n, elastic="qbmove")):
        lin = linearize(arm, output=output)
        z = _rosenbrock_zeros(lin.A, lin.B, lin.C)
        for method in ("normal_form", "pencil"):
            assert _match(zero_dynamics(lin, method=method).eigenvalues, z) < 1e-6


@pytest.mark.parametrize("n", [2, 3])
def test_tip_output_is_non_minimum_phase(n):
    arm = ArmParams.paper(n)
    lin = linearize(arm)
    zd = zero_dynamics(lin)
    assert _match(zd.eigenvalues, OURS_TIP_ZEROS[n]) < 1e-6
    assert not zd.minimum_phase and not check_assumption6(lin, zd).holds
    assert lin.decoupling[0, 0] < 0
    assert zero_dynamics(linearize(arm, output=np.r_[1.0, 0.5 * np.ones(n - 1)])).minimum_phase
    # the right-half-plane zero does not come from gravity
    for g in (0.0, 20.0):
        assert not zero_dynamics(linearize(arm.replace(gravity=g))).minimum_phase


# ---------------------------------------------------------------------------- Remark 3, eq. (29)
def test_gershgorin_per_joint_and_remark3():
    arm = ArmParams.paper(2)
    lin = linearize(arm)
    g = gershgorin(lin)
    X = arm.gravity_jacobian(arm.upright()) + np.diag(arm.stiffness)
    assert np.allclose(g.diagonal, np.diag(X))
    assert np.allclose(g.off_diagonal, [abs(X[0, 1]), abs(X[1, 0])])
    assert list(g.joint_holds) == [False, True] and not g.holds and not g.remark3
    # hanging: (29) holds, dG/dq + K is positive definite and A is Hurwitz (Remark 3)
    down = linearize(arm, [0.0, 0.0])
    assert gershgorin(down).holds and gershgorin(down).remark3
    assert np.all(down.eigenvalues.real < 0)
    # stiff springs make the upright itself stable
    stiff = linearize(arm.replace(stiffness=(10.0, 10.0)))
    assert gershgorin(stiff).holds and np.all(stiff.eigenvalues.real < 0)


# ---------------------------------------------------------------------------- against simulation
def test_linear_closed_loop_matches_simulated_hold():
    arm = ArmParams.paper(2)
    dq = np.array([0.01, -0.01])
    fb = Feedback(gains=(200.0, 40.0, 1.0))
    tr = hold(arm, [1.0, 0.5], fb, dq, tf=2.0)
    cl = closed_loop(linearize(arm, output=[1.0, 0.5]), fb)
    x0 = np.r_[dq, 0.0, 0.0]
    X = np.array([scipy.linalg.expm(cl.A * t) @ x0 for t in tr.t[::100]])
    assert tr.ok
    assert np.abs(X[:, :2] - (tr.q[::100] - arm.upright())).max() < 2e-4
    assert np.abs(X @ cl.K.T - tr.u_fb[::100]).max() < 5e-4


def test_tip_with_theorem2_feedback_blows_up():
    arm = ArmParams.paper(2)
    tr = hold(arm, "tip", Feedback(), [0.02, -0.02])
    assert not tr.ok or np.abs(tr.q[-1] - arm.upright()).max() > 0.5


def test_designed_tip_feedback_holds_the_upright():
    arm = ArmParams.paper(2)
    fd = design_feedback(arm, output="tip", beta=2.0)
    assert fd.feedback.scale < 0 and fd.stable and fd.within_beta and not fd.theorem2.stable
    assert fd.margin > 3.0
    text = fd.summary()
    assert "does not stabilize" in text and "opposite sign" in text
    tr = hold(arm, "tip", fd.feedback, [0.02, -0.02])
    assert tr.ok
    err = np.abs(tr.q - arm.upright())
    assert err.max() < 0.03 and err[-1].max() < 1e-3 and np.abs(tr.qd[-1]).max() < 1e-2
    # the simulated feedback law has the stiffness the design promised (Prop. 1)
    sc = stiffness_change(arm, tr, output="tip", reference=hold_reference(5.0), feedback=fd.feedback)
    assert abs(sc.max - fd.stiffness) < 1e-2 * fd.stiffness


def test_paper_form_reproduces_effective_gains():
    lin = linearize(ArmParams.paper(2))
    for k in ([-17.0, -3.0, 0.0], [5.0, 1.0, 0.3], [-2.0, -0.5, -0.4]):
        cl = closed_loop(lin, paper_form(k, ups0=200.0))
        X = [lin.C @ np.linalg.matrix_power(lin.A, i) for i in range(3)]
        K = -np.linalg.solve(lin.decoupling, sum(ki * Xi for ki, Xi in zip(k, X)))
        assert np.allclose(cl.K, K)
    with pytest.raises(ValueError, match="k"):
        paper_form([1.0, -1.0, 0.0])


@pytest.mark.parametrize("n", [2, 3])
def test_output_design_maximizes_the_margin_and_is_verified_by_simulation(n):
    arm = ArmParams.paper(n)
    od = design_output(arm)
    np.testing.assert_array_equal(design_output(arm).weights, od.weights)  # seeded: the same pick
    assert od.weights[0] == 1.0 and od.admissible
    assert od.alpha.contains(0.5) and not od.alpha.contains(1.0)
    # the designed weights: stable zero dynamics and Theorem 2 closed loop, by an independent route
    lin = linearize(arm, output=od.weights)
    assert zero_dynamics(lin, method="pencil").minimum_phase and closed_loop(lin).stable
    margin = min(closed_loop(lin).margin, zero_dynamics(lin).margin)
    assert np.isclose(od.margin, margin, rtol=1e-6)
    # the search maximizes the margin: the pick beats the hand-chosen y = q1 + 0.5 (q2 + ...)
    hand = linearize(arm, output=np.r_[1.0, 0.5 * np.ones(n - 1)])
    assert margin > min(closed_loop(hand).margin, zero_dynamics(hand).margin)
    tr = hold(arm, od.weights, Feedback(), 0.02 * np.r_[1.0, -np.ones(n - 1)])
    assert tr.ok and np.abs(tr.q[-1] - arm.upright()).max() < 1e-3


def test_alpha_interval_of_the_paper_arm():
    """2-DoF: alpha in about [-0.672, 0.771]; the upper end is where D = c M^-1 S crosses 0."""
    arm = ArmParams.paper(2)
    od = design_output(arm)
    ((lo, hi),) = od.alpha.intervals
    b = np.linalg.solve(arm.mass_matrix(arm.upright()), arm.S)[:, 0]
    assert np.isclose(hi, -b[0] / b[1], atol=1e-8)
    assert -0.70 < lo < -0.65
    # just inside and outside the lower end: the closed loop loses stability there
    assert closed_loop(linearize(arm, output=[1.0, lo + 1e-3])).stable
    assert not closed_loop(linearize(arm, output=[1.0, lo - 1e-3])).stable
    d = od.to_dict()
    json.dumps(d)
    assert d["alpha"]["intervals"][0] == [lo, hi]


def test_three_dof_tip_feedback_needs_more_than_beta():
    arm = ArmParams.paper(3)
    fd = design_feedback(arm, beta=2.0)
    assert not fd.stable and fd.min_stabilizing_stiffness > 2.0
    assert "No feedback" in fd.summary()
    loose = design_feedback(arm, beta=fd.min_stabilizing_stiffness * 1.5)
    assert loose.stable and loose.feedback.scale < 0
    assert closed_loop(linearize(arm), loose.feedback).stable


# ---------------------------------------------------------------------------- eq. (9), Prop. 1
@pytest.fixture(scope="module")
def swing_trial():
    arm = ArmParams.paper(2)
    ref = MinimumJerk(tf=3.0)
    t = np.arange(3001) * 1e-3
    uff = arm.stiffness[0] * ref(t, 0)[:, 0, :]  # the R-like initial guess of Sec. IV-A
    fb = Feedback(gains=(200.0, 40.0, 1.0))
    tr = simulate(arm, uff, dt=1e-3, output=[1.0, 0.5], reference=ref, feedback=fb)
    assert tr.ok
    return arm, tr, fb


def test_convergence_condition_perfect_model(swing_trial):
    arm, tr, fb = swing_trial
    cc = convergence_condition(arm, tr, output=[1.0, 0.5], feedback=fb, ff_gains=(50.0, 5.0, 1.0), epsilon=0.9)
    assert np.allclose(cc.rho_fb, 1.0 / (1.0 + fb.gains[2]))
    assert np.allclose(cc.rho_ff, 0.9)
    assert cc.holds and cc.fb_violations == [] and "fails" not in cc.summary()
    json.dumps(cc.to_dict())


def test_convergence_condition_with_a_perturbed_model(swing_trial):
    arm, tr, fb = swing_trial
    nominal = arm.perturbed(np.random.default_rng(3), 0.25)
    cc = convergence_condition(arm, tr, nominal=nominal, output=[1.0, 0.5], feedback=fb, epsilon=0.5)
    C = np.array([[1.0, 0.5]])
    for k in (0, 1234, 2999):
        q = tr.q[k]
        Dp = (C @ np.linalg.solve(arm.mass_matrix(q), arm.S))[0, 0]
        Dn = (C @ np.linalg.solve(nominal.mass_matrix(q), nominal.S))[0, 0]
        assert np.isclose(cc.rho_fb[k], 1.0 / abs(1.0 + Dp / Dn))
        assert np.isclose(cc.rho_ff[k], abs(1.0 - 0.5 * Dp / Dn))
    # Gamma_fb of the wrong sign: P = 1 - 0.5 Ups_2 and rho_fb = 2 everywhere
    flipped = Feedback(gains=fb.gains, scale=-0.5)
    bad = convergence_condition(arm, tr, output=[1.0, 0.5], feedback=flipped)
    assert not bad.holds and np.allclose(bad.rho_fb, 2.0) and bad.fb_violations == [(0.0, 3.0)]
    assert "fails" in bad.summary().splitlines()[0]


def test_stiffness_along_trial_matches_linearization_at_the_upright():
    arm = ArmParams.paper(2)
    fb = Feedback()
    tr = hold(arm, [1.0, 0.5], fb, [1e-4, -1e-4], tf=1.0)
    cl = closed_loop(linearize(arm, output=[1.0, 0.5]), fb)
    ref = hold_reference(1.0)
    sc = stiffness_change(arm, tr, output=[1.0, 0.5], reference=ref, feedback=fb, beta=2.0, max_samples=50)
    assert np.allclose(sc.dtau_dq, cl.stiffness[None], rtol=2e-3)
    assert np.isclose(sc.mean, cl.stiffness_norm, rtol=2e-3) and not sc.within_beta
    assert np.allclose(sc.closed_loop_stiffness - sc.open_loop_stiffness, -arm.S[None] @ sc.dtau_dq)
    # the simulator's own closed-loop sample at the recorded states: the same numbers, but for the
    # rounding of the feedforward u - u_fb
    np.testing.assert_allclose(
        feedback_input(arm, tr, output=[1.0, 0.5], reference=ref, feedback=fb), tr.u_fb, rtol=0, atol=1e-14
    )
    json.dumps(sc.to_dict())


@pytest.mark.parametrize("elastic", ["linear", "qbmove"])
def test_stiffness_of_a_motor_equilibrium_input_is_torque_equivalent(elastic):
    """d tau_fb/dq = sigma_a d u_fb/dq for a motor-equilibrium input, along a trial and at the upright."""
    if elastic == "linear":
        arm = ArmParams.paper(2, input="equilibrium", stiffness=(1.57, 1.57))
    else:
        arm = ArmParams.paper(2, elastic="qbmove", theta_s=np.radians(20))
    lin = linearize(arm, output=[1.0, 0.5])
    sigma = lin.input_matrix[0, 0]
    assert np.isclose(sigma, 1.57 if elastic == "linear" else arm.zero_stiffness[0])
    # the trial is run with Ups_2 = 0: the simulator's implicit loop stalls on the qbMove's round-off at q = pi
    fb0 = Feedback(gains=(50.0, 5.0, 0.0))
    tr = hold(arm, [1.0, 0.5], fb0, [1e-4, -1e-4], tf=0.5)
    assert tr.ok
    ref = hold_reference(0.5)
    np.testing.assert_allclose(
        feedback_input(arm, tr, output=[1.0, 0.5], reference=ref, feedback=fb0), tr.u_fb, rtol=0, atol=1e-14
    )
    for fb, rtol in ((fb0, 1e-6), (Feedback(gains=(50.0, 5.0, 1.0)), 1e-3)):
        cl = closed_loop(lin, fb)
        assert cl.stable and np.allclose(cl.stiffness, sigma * cl.K[:, :2])
        sc = stiffness_change(arm, tr, output=[1.0, 0.5], reference=ref, feedback=fb, max_samples=20)
        assert np.allclose(sc.dtau_dq, cl.stiffness[None], rtol=rtol)


@pytest.mark.parametrize("mode", ["model", "measured"])
@pytest.mark.parametrize("kind", ["torque", "equilibrium"])
def test_stiffness_change_of_a_constant_gain_pd_law_is_analytic(mode, kind):
    """u_fb = g (Ups_0 (y_d - C q) + Ups_1 (y_d' - y')): d tau_fb / dq = -sigma g Ups_0 C at every sample.

    In measured mode the position estimate moves with C q (the filter passes constants).
    """
    if kind == "torque":
        arm, sigma = ArmParams.paper(2), 1.0
    else:
        arm, sigma = ArmParams.paper(2, input="equilibrium", stiffness=(1.57, 1.57)), 1.57
    fb = Feedback(gains=(30.0, 4.0, 0.0), gamma=0.2, mode=mode)
    ref = MinimumJerk(tf=1.0)
    t = np.arange(1001) * 1e-3
    tr = simulate(arm, (0.3 * np.sin(3 * t))[:, None], output=[1.0, 0.5], reference=ref, feedback=fb)
    assert tr.ok and np.abs(tr.u_fb).max() > 0.1
    sc = stiffness_change(arm, tr, output=[1.0, 0.5], reference=ref, feedback=fb, max_samples=50)
    expected = -sigma * 0.2 * 30.0 * np.array([[1.0, 0.5]])
    np.testing.assert_allclose(sc.dtau_dq, np.broadcast_to(expected, sc.dtau_dq.shape), rtol=1e-6)
    assert sc.max == pytest.approx(sigma * 0.2 * 30.0 * 1.5, rel=1e-6)


def test_recorded_trials_need_their_output_and_reference(swing_trial):
    """A record carries no output matrix or reference: the checks ask for them by name."""
    arm, tr, fb = swing_trial
    ref = MinimumJerk(tf=3.0)
    with pytest.raises(ValueError, match="output is required"):
        convergence_condition(arm, tr, feedback=fb)
    with pytest.raises(ValueError, match="output is required"):
        feedback_input(arm, tr, reference=ref, feedback=fb)
    with pytest.raises(ValueError, match="reference is required"):
        feedback_input(arm, tr, output=[1.0, 0.5], feedback=fb)
    with pytest.raises(ValueError, match="reference is required"):
        stiffness_change(arm, tr, output=[1.0, 0.5], feedback=fb)


def test_stiffness_along_a_swing_up(swing_trial):
    arm, tr, fb = swing_trial
    sc = stiffness_change(arm, [tr, tr], output=[1.0, 0.5], reference=MinimumJerk(tf=3.0), feedback=fb, max_samples=100)
    assert sc.t.size == 2 * len(range(0, tr.steps, int(np.ceil(tr.steps / 100))))
    assert np.all(sc.distance >= 0) and sc.max >= sc.mean > 0
    assert set(sc.trial.tolist()) == {0, 1}


# ---------------------------------------------------------------------------- report
def test_analyze_report_tip():
    arm = ArmParams.paper(2)
    rep = analyze(arm, output="tip", fb_gains=(200, 40, 1), design=True, beta=2.0)
    assert isinstance(rep, AnalysisReport)
    d = rep.to_dict()
    json.dumps(d)
    for key in (
        "open_loop_eigenvalues",
        "closed_loop_eigenvalues",
        "zero_dynamics_eigenvalues",
        "minimum_phase",
        "decoupling",
        "gershgorin",
        "output_design",
        "feedback_design",
    ):
        assert key in d
    assert d["minimum_phase"] is False
    assert all(len(p) == 2 for p in d["open_loop_eigenvalues"])
    assert np.isclose(d["decoupling"][0][0], linearize(arm).decoupling[0, 0])
    assert [g["holds"] for g in d["gershgorin"]] == [False, True]
    assert d["feedback_design"]["scale"] < 0 and d["feedback_design"]["stable"]
    assert d["output_design"]["alpha"]["intervals"]
    text = rep.summary()
    assert "y = q1 + q2 is non-minimum phase at the upright: zero-dynamics eigenvalue +31.6 > 0" in text
    assert "Assumption A6 fails" in text and "the paper's law will diverge" in text


def test_analyze_without_design_has_no_design_keys():
    d = analyze(ArmParams.paper(2), output=[1.0, 0.5]).to_dict()
    assert d["minimum_phase"] is True and "output_design" not in d and "feedback_design" not in d
    assert d["closed_loop"]["stable"] is True


def test_diagnose_sentences():
    arm = ArmParams.paper(2)
    yd = MinimumJerk(tf=5.0)(np.linspace(0, 5, 501))
    good = diagnose(arm, output=[1.0, 0.5], fb_gains=(200, 40, 1), yd=yd)
    assert all(isinstance(s, str) for s in good)
    assert any(s.startswith("A2:") and "positive sign" in s for s in good)
    assert any("is minimum phase" in s for s in good)
    bad = diagnose(arm, output="tip", yd=yd)
    assert any("negative sign" in s for s in bad)
    assert any("non-minimum phase" in s for s in bad)
    assert any("alpha in" in s for s in bad) and any("opposite sign" in s for s in bad)
    assert len(diagnose(arm, output="tip", suggest=False)) < len(bad)


def test_decoupling_path_for_qbmove_and_sign_change():
    arm = ArmParams.paper(2, elastic="qbmove")
    path = decoupling_path(arm, output="tip")
    assert path.nonzero and path.sign == -1
    # with torque input M does not depend on q_1: D is constant along the straight path
    lin_path = decoupling_path(ArmParams.paper(2), output=[1.0, 0.5])
    assert np.ptp(lin_path.D) < 1e-9 * abs(lin_path.D).max()


def test_output_with_vanishing_decoupling_is_reported():
    """At alpha = -b_1/b_2, D = c M^-1 S = 0: A2 fails, r = 3 and Gamma = D^-1 does not exist."""
    arm = ArmParams.paper(2)
    b = np.linalg.solve(arm.mass_matrix(arm.upright()), arm.S)[:, 0]
    rep = analyze(arm, output=[1.0, -b[0] / b[1]])
    assert rep.closed_loop is None and rep.to_dict()["closed_loop_eigenvalues"] is None
    assert rep.zero_dynamics.relative_degree == 3 and not rep.path.nonzero
    text = rep.summary()
    assert "A2 fails" in text and "cannot be formed" in text
    with pytest.raises(ValueError, match="singular"):
        closed_loop(rep.linearization)
    json.dumps(rep.to_dict())


def test_the_stiffness_bound_has_one_verdict_and_shows_its_digits():
    """Proposition 1's bound: one tolerance for every report, and the digits that place the value.

    A feedback design stops at the bound, which it meets to about 1e-4 of beta: its report and
    the run's analysis once said "2 N m/rad <= beta = 2" and "2 N m/rad, above beta = 2" of the
    same feedback (2.00015).
    """
    from compliant_ilc.analysis._results import BETA_RTOL, _fmt_stiffness, _fmt_within, within_beta

    assert within_beta(2.0, 2.0) and within_beta(2.00015, 2.0) and not within_beta(2.0 * (1 + 2 * BETA_RTOL), 2.0)
    assert _fmt_stiffness(2.00015, 2.0) == "2.00015" and _fmt_stiffness(5.394, 2.0) == "5.39"
    assert _fmt_within(1.5, 2.0) == "<= beta = 2" and "tolerance" in _fmt_within(2.00015, 2.0)
