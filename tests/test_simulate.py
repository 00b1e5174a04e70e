"""The closed-loop RK4 simulator: analytic cases, convergence order, batches, noise, blow-ups."""

from __future__ import annotations

import numpy as np
import pytest

from compliant_ilc import ArmParams
from compliant_ilc.simulate import Trial, simulate, simulate_batch
from compliant_ilc.simulate.trial import filtered_reference
from compliant_ilc.system.feedback import Feedback, derivative_filter
from compliant_ilc.system.reference import MinimumJerk


def numpy_rk4(p, q0, qd0, uff, dt):
    """Classical RK4 of the reference dynamics with the input held over each step."""
    q, v = np.array(q0, float), np.array(qd0, float)
    Q, V = [q], [v]
    for u in uff[:-1]:
        f = lambda q_, v_: p.forward_dynamics(q_, v_, u)  # noqa: E731
        a1 = f(q, v)
        v2 = v + 0.5 * dt * a1
        a2 = f(q + 0.5 * dt * v, v2)
        v3 = v + 0.5 * dt * a2
        a3 = f(q + 0.5 * dt * v2, v3)
        v4 = v + dt * a3
        a4 = f(q + dt * v3, v4)
        q, v = q + dt / 6 * (v + 2 * v2 + 2 * v3 + v4), v + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        Q.append(q)
        V.append(v)
    return np.array(Q), np.array(V)


def total_energy(p, trial):
    return np.array([p.kinetic_energy(q, v) + p.potential_energy(q) for q, v in zip(trial.q, trial.qd)])


# ---------------------------------------------------------------- analytic and reference cases


def test_small_oscillation_period_of_a_linear_pendulum():
    p = ArmParams.paper(1, damping=[0.0])
    dt = 1e-3
    trial = simulate(p, np.zeros((3501, 1)), dt=dt, q0=np.array([1e-3]))
    assert trial.ok
    x, t = trial.q[:, 0], trial.t
    i = np.nonzero((x[:-1] < 0.0) & (x[1:] >= 0.0))[0]
    crossings = t[i] - x[i] * dt / (x[i + 1] - x[i])
    assert crossings.size >= 4
    period = (crossings[-1] - crossings[0]) / (crossings.size - 1)
    inertia = 0.01 + 0.55 * 0.085**2  # J + m a^2 about the joint
    expected = 2 * np.pi * np.sqrt(inertia / (1.0 + 0.55 * 9.81 * 0.085))
    assert period == pytest.approx(expected, rel=1e-4)


@pytest.mark.parametrize(
    "p, q0",
    [
        (ArmParams.paper(2, damping=[0.0, 0.0]), [2.0, -1.0]),
        (ArmParams.paper(3, damping=[0.0, 0.0, 0.0]), [2.0, -1.0, 0.5]),
        (ArmParams.paper(2, elastic="qbmove", damping=[0.0, 0.0]), [0.4, -0.3]),
    ],
    ids=["linear-2", "linear-3", "qbmove-2"],
)
def test_energy_error_is_fourth_order(p, q0):
    # qbMove springs stiffen with deflection: its asymptotic range starts at a smaller dt
    dts = np.array([4e-3, 2e-3, 1e-3, 5e-4]) if p.elastic == "linear" else np.array([2e-3, 1e-3, 5e-4, 2.5e-4])
    errors = []
    for dt in dts:
        K = int(round(1.0 / dt)) + 1
        trial = simulate(p, np.zeros((K, p.m)), dt=dt, q0=np.array(q0))
        assert trial.ok
        E = total_energy(p, trial)
        errors.append(np.abs(E - E[0]).max())
    errors = np.array(errors)
    assert np.all(errors > 0.0) and np.all(np.diff(errors) < 0.0)
    slope = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    assert 3.5 <= slope <= 4.5, (slope, errors)


@pytest.mark.parametrize(
    "p",
    [
        ArmParams.paper(3),
        ArmParams.paper(2, elastic="qbmove"),
        ArmParams.paper(2, elastic="qbmove", input="torque"),
        ArmParams.paper(3, input="equilibrium", actuated=(0, 2)),
    ],
    ids=["linear-torque", "qbmove-equilibrium", "qbmove-torque", "linear-equilibrium-2in"],
)
def test_open_loop_trial_equals_numpy_rk4(p, rel_err):
    dt, K = 1e-3, 301
    t = np.arange(K) * dt
    uff = 0.3 * np.sin(5 * t)[:, None] * np.ones(p.m)
    if p.input == "equilibrium":
        uff = uff + 0.2
    q0 = np.linspace(0.3, -0.2, p.n)
    qd0 = np.linspace(-0.5, 0.5, p.n)
    output = "tip" if p.m == 1 else np.eye(p.n)[list(p.actuated)]
    trial = simulate(p, uff, dt=dt, output=output, q0=q0, qd0=qd0)
    assert trial.ok and trial.steps == K
    Q, V = numpy_rk4(p, q0, qd0, uff, dt)
    assert rel_err(trial.q, Q) <= 1e-12
    assert rel_err(trial.qd, V) <= 1e-12
    np.testing.assert_array_equal(trial.t, t)
    np.testing.assert_array_equal(trial.u, uff)
    np.testing.assert_array_equal(trial.u_fb, 0.0)


def test_motor_equilibrium_trial_at_the_upright(rel_err):
    """Near the upright a qbMove's T(q) is ~1e8 N m: the springs must be evaluated at q - S u."""
    p = ArmParams.paper(2, elastic="qbmove")
    dt, K = 1e-3, 301
    uff = (np.pi + 0.1 * np.sin(5 * np.arange(K) * dt))[:, None]
    q0, qd0 = np.array([np.pi - 0.05, 0.05]), np.zeros(2)
    trial = simulate(p, uff, dt=dt, q0=q0, qd0=qd0)
    assert trial.ok
    qdd = np.array([p.forward_dynamics(q, v, u) for q, v, u in zip(trial.q, trial.qd, trial.u)])
    assert rel_err(trial.qdd, qdd) <= 1e-12
    Q, V = numpy_rk4(p, q0, qd0, uff, dt)
    assert rel_err(trial.qd, V) <= 1e-12


def test_trial_records_are_consistent(rel_err):
    """qdd is the model's acceleration under the applied input; y = C q and its derivatives."""
    p = ArmParams.paper(2)
    hold = MinimumJerk(y_i=0.0, y_f=0.3, tf=0.5)
    fb = Feedback(gains=(200.0, 40.0, 1.0), gamma=0.01)
    c = np.array([1.0, 0.5])
    trial = simulate(p, np.zeros((501, 1)), reference=hold, feedback=fb, output=c, q0=np.array([0.1, -0.1]))
    assert trial.ok
    assert np.abs(trial.u_fb).max() > 1e-3
    qdd = np.array([p.forward_dynamics(q, v, u) for q, v, u in zip(trial.q, trial.qd, trial.u)])
    assert rel_err(trial.qdd, qdd) <= 1e-12
    assert rel_err(trial.y[:, 0, 0], trial.q @ c) <= 1e-14
    assert rel_err(trial.y[:, 1, 0], trial.qd @ c) <= 1e-14
    assert rel_err(trial.y[:, 2, 0], trial.qdd @ c) <= 1e-14
    # implicit feedback (eq. 7): u_fb = Gamma (Ups0 e + Ups1 e' + Ups2 e'') with this sample's y''
    yd = hold(trial.t, 2)[:, :, 0]
    e = yd - trial.y[:, :, 0]
    assert rel_err(trial.u_fb[:, 0], 0.01 * (200.0 * e[:, 0] + 40.0 * e[:, 1] + 1.0 * e[:, 2])) <= 1e-10


def _motor_equilibrium_gain_check(p, trial, uff, ref, gains, c):
    """Relative error of u_fb against Gamma (Ups0 e + Ups1 e' + Ups2 e''), Gamma = D^-1(q_k, uff_k)."""
    C = np.asarray(c, dtype=float)[None, :]
    e = ref(trial.t, 2)[:, :, 0] - trial.y[:, :, 0]
    E = gains[0] * e[:, 0] + gains[1] * e[:, 1] + gains[2] * e[:, 2]
    D = np.array(
        [
            (C @ np.linalg.solve(p.mass_matrix(q), p.elastic_stiffness(q, p.S @ u) @ p.S))[0, 0]
            for q, u in zip(trial.q, uff)
        ]
    )
    want = E / D
    return np.linalg.norm(trial.u_fb[:, 0] - want) / np.linalg.norm(want)


def test_motor_equilibrium_gain_uses_the_feedforward(rel_err):
    """Gamma_fb = D^-1 at the measured state and the feedforward input (not the previous input)."""
    p = ArmParams.paper(2, elastic="qbmove")
    K, dt = 2001, 1e-3
    ref = MinimumJerk(y_i=0.0, y_f=1.0, tf=2.0)
    uff = (0.4 * np.sin(3 * np.arange(K) * dt))[:, None]
    trial = simulate(p, uff, dt=dt, output=[1.0, 0.5], reference=ref, feedback=Feedback())
    assert trial.ok
    assert np.abs(trial.u_fb).max() > 0.1
    assert _motor_equilibrium_gain_check(p, trial, uff, ref, (200.0, 40.0, 1.0), [1.0, 0.5]) <= 1e-10
    qdd = np.array([p.forward_dynamics(q, v, u) for q, v, u in zip(trial.q, trial.qd, trial.u)])
    assert rel_err(trial.qdd, qdd) <= 1e-12


def test_motor_equilibrium_feedback_does_not_chatter():
    """The swing-up's first trial (uff = 0) on a qbMove: the input is smooth, not a 4-sample cycle.

    With D evaluated at the previous sample's input the input jumped by about 1 rad from one
    sample to the next (0.25 -> 0.38 -> 0.79 -> 1.67 -> 0.25 ...).
    """
    p = ArmParams.paper(2, elastic="qbmove", theta_s=np.radians(20))
    ref = MinimumJerk(tf=5.0)
    trial = simulate(p, np.zeros((5001, 1)), output=[1.0, 0.5], reference=ref, feedback=Feedback())
    assert trial.ok
    assert np.abs(trial.u).max() > 0.5
    assert np.abs(np.diff(trial.u[:, 0], 2)).max() < 1e-4


@pytest.mark.parametrize(
    "theta_s, gains, y_f",
    [
        (16.0, (200.0, 40.0, 1.0), 1.0),
        (16.0, (2000.0, 100.0, 1.0), 3.0),
        (16.0, (20000.0, 300.0, 1.0), 3.0),
        (45.0, (2000.0, 100.0, 1.0), 3.0),
    ],
)
def test_implicit_feedback_through_a_stiffening_spring_converges(theta_s, gains, y_f):
    """A step reference: the implicit loop needs a large theta_e where the qbMove torque grows
    exponentially; plain Newton overshoots to non-finite torques, the damped iteration does not."""
    p = ArmParams.paper(2, elastic="qbmove", theta_s=np.radians(theta_s))
    K = 301
    hold = MinimumJerk(y_i=y_f, y_f=y_f, tf=1.0)
    uff = np.zeros((K, 1))
    trial = simulate(p, uff, output=[1.0, 0.5], reference=hold, feedback=Feedback(gains=gains))
    assert trial.ok, trial.message
    assert np.abs(trial.u_fb[0, 0]) > 0.5
    assert _motor_equilibrium_gain_check(p, trial, uff, hold, gains, [1.0, 0.5]) <= 1e-9


# ---------------------------------------------------------------- batches, seeds, noise


def _batch_setup():
    rng = np.random.default_rng(5)
    base = ArmParams.paper(2)
    plants = [base.perturbed(rng, 0.25) for _ in range(3)]
    K = 801
    uff = np.stack([0.2 * np.sin(np.arange(K) * 1e-3 * (3 + b))[:, None] for b in range(3)])
    hold = MinimumJerk(y_i=0.0, y_f=0.2, tf=0.8)
    return base, plants, uff, hold


def _assert_same_trial(a: Trial, b: Trial):
    assert a.status == b.status and a.message == b.message
    for name in ("t", "q", "qd", "qdd", "y", "y_measured", "u", "u_fb"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("mode", ["model", "measured"])
def test_batch_equals_a_loop(mode):
    base, plants, uff, hold = _batch_setup()
    fb = Feedback(gains=(200.0, 40.0, 1.0 if mode == "model" else 0.0), gamma=0.01, mode=mode)
    kw = dict(reference=hold, feedback=fb, output=[1.0, 0.0], noise=1e-3, q0=np.array([0.05, 0.0]))
    batch = simulate_batch(plants, uff, nominals=[base] * 3, seed=42, **kw)
    rngs = np.random.default_rng(42).spawn(3)
    assert len(batch) == 3
    for b, p in enumerate(plants):
        single = simulate(p, uff[b], nominal=base, seed=rngs[b], **kw)
        assert single.ok
        _assert_same_trial(batch[b], single)
    # the noise reached the controller
    assert not np.array_equal(batch[0].y_measured[:, 0], batch[0].y[:, 0])
    if mode == "model":
        dev = batch[0].y_measured[:, 0, 0] - batch[0].y[:, 0, 0]
        assert np.std(dev) == pytest.approx(1e-3, rel=0.15)


def test_batch_with_shared_feedforward_and_no_noise():
    _, plants, uff, _ = _batch_setup()
    batch = simulate_batch(plants, uff[0])
    for p, trial in zip(plants, batch):
        _assert_same_trial(trial, simulate(p, uff[0]))


def test_same_seed_same_numbers_different_seed_different_numbers():
    base, plants, uff, hold = _batch_setup()
    fb = Feedback(gains=(200.0, 40.0, 1.0), gamma=0.01)
    run = lambda seed: simulate(
        base,
        uff[0],
        reference=hold,
        feedback=fb,
        output=[1.0, 0.0],  # noqa: E731
        noise=1e-3,
        seed=seed,
    )
    a, b, c = run(7), run(7), run(8)
    _assert_same_trial(a, b)
    assert not np.array_equal(a.u, c.u)
    assert not np.array_equal(a.q, c.q)
    runb = lambda seed: simulate_batch(
        plants,
        uff,
        reference=hold,
        feedback=fb,  # noqa: E731
        output=[1.0, 0.0],
        noise=1e-3,
        seed=seed,
    )
    A, B, C = runb(3), runb(3), runb(4)
    for x, y, z in zip(A, B, C):
        _assert_same_trial(x, y)
        assert not np.array_equal(x.u, z.u)
    # distinct trials of one batch see distinct noise
    assert not np.array_equal(A[0].q_measured - A[0].q, A[1].q_measured - A[1].q)


def test_noise_is_gaussian_with_the_given_deviation():
    p = ArmParams.paper(2)
    trial = simulate(p, np.zeros((4001, 1)), noise=0.01, seed=1)
    W = trial.q_measured - trial.q
    assert W.shape == (4001, 2)
    np.testing.assert_array_equal(trial.record.q, trial.q_measured)  # the record holds what was measured
    assert np.std(W) == pytest.approx(0.01, rel=0.05)
    assert abs(np.mean(W)) < 1e-3
    # open loop: noise changes what is measured, never the plant
    clean = simulate(p, np.zeros((4001, 1)), noise=0.0)
    np.testing.assert_array_equal(trial.q, clean.q)
    np.testing.assert_allclose(trial.y_measured[:, 0, 0] - trial.y[:, 0, 0], W.sum(axis=1), atol=1e-15)


class CountingReference:
    """A minimum-jerk reference that counts its evaluations."""

    def __init__(self, **kw):
        self.ref = MinimumJerk(**kw)
        self.calls = 0

    def __call__(self, t, order=2):
        self.calls += 1
        return self.ref(t, order)


def test_the_reference_is_evaluated_once_per_call_and_per_batch():
    _, plants, uff, _ = _batch_setup()
    fb = Feedback(gains=(200.0, 40.0, 0.0), gamma=0.01, mode="measured")
    ref = CountingReference(y_i=0.0, y_f=0.2, tf=0.8)
    single = simulate(plants[0], uff[0], reference=ref, feedback=fb, output=[1.0, 0.0])
    assert ref.calls == 1
    batch = simulate_batch(plants, uff, reference=ref, feedback=fb, output=[1.0, 0.0])
    assert ref.calls == 2
    _assert_same_trial(batch[0], single)
    # the trials of a batch do not share their arrays
    assert not np.shares_memory(batch[0].t, batch[1].t)
    assert not np.shares_memory(batch[0].q, batch[1].q)


def test_filtered_reference_is_the_filter_recursion(rel_err):
    rng = np.random.default_rng(4)
    Ad, Bd = derivative_filter(40.0, 1e-3)
    yd = rng.standard_normal((400, 3, 2)).cumsum(axis=0)
    z0 = rng.standard_normal((3, 2))
    want = np.empty_like(yd)
    z = z0.copy()
    for k in range(yd.shape[0]):
        want[k] = z
        z = Ad @ z + Bd[:, None] * yd[k, 0][None, :]
    got = filtered_reference(yd, Ad, Bd, z0)
    assert rel_err(got, want) <= 1e-13
    np.testing.assert_array_equal(got[0], z0)


def test_a_bad_seed_is_rejected_without_noise_too():
    p = ArmParams.paper(2)
    with pytest.raises(ValueError):
        simulate(p, np.zeros((10, 1)), seed=-1)
    a = simulate(p, np.zeros((10, 1)), seed=None)
    b = simulate(p, np.zeros((10, 1)), seed=np.random.default_rng(1))
    _assert_same_trial(a, b)


# ---------------------------------------------------------------- blow-ups


def _blowup_case():
    p = ArmParams.paper(2)
    ub = p.equilibrium_input()
    hold = MinimumJerk(y_i=np.pi, y_f=np.pi, tf=5.0)
    return (
        p,
        np.full((5001, 1), ub[0]),
        dict(reference=hold, feedback=Feedback(), output="tip", q0=np.array([np.pi + 0.01, 0.0])),
    )


def _assert_finite_truncated(trial: Trial, K: int):
    assert trial.status == "blowup"
    assert not trial.ok
    assert "blew up" in trial.message and "t = " in trial.message
    k = trial.steps
    assert 1 <= k < K
    for name in ("q", "qd", "qdd", "u", "u_fb"):
        arr = getattr(trial, name)
        assert arr.shape[0] == k, name
        assert np.all(np.isfinite(arr)), name
    assert trial.y.shape == (k, 3, 1) and np.all(np.isfinite(trial.y))
    np.testing.assert_allclose(trial.t, np.arange(k) * 1e-3)
    # the last sample is still within the bounds; the run stopped on the step that left them
    assert np.abs(trial.q).max() <= 100.0 and np.abs(trial.qd).max() <= 1000.0


def test_blowup_returns_finite_truncated_arrays():
    p, uff, kw = _blowup_case()
    trial = simulate(p, uff, **kw)
    _assert_finite_truncated(trial, uff.shape[0])
    # it really diverged from the upright rather than stopping at once
    assert np.abs(trial.q[-1] - p.upright()).max() > 1.0


def test_blowup_in_a_batch_leaves_the_other_trials_alone():
    p, uff, kw = _blowup_case()
    stable = dict(kw, q0=p.upright(), feedback=None, reference=None)
    held = simulate(p, uff, **stable)
    assert held.ok and np.abs(held.q - p.upright()).max() < 1e-9
    batch = simulate_batch([p, p], uff, **kw)
    for trial in batch:
        _assert_finite_truncated(trial, uff.shape[0])
    _assert_same_trial(batch[0], simulate(p, uff, **kw))


def test_nonfinite_input_is_rejected():
    p = ArmParams.paper(2)
    uff = np.zeros((10, 1))
    uff[3] = np.nan
    with pytest.raises(ValueError, match="uff"):
        simulate(p, uff)
    with pytest.raises(ValueError, match="uff"):
        simulate(p, np.zeros((10, 2)))
    with pytest.raises(ValueError, match="dt"):
        simulate(p, np.zeros((10, 1)), dt=0.0)


def test_tasks_on_threads_keep_their_order_and_raise_the_first_error(monkeypatch):
    """in_threads: results in the order of the tasks, on_done counts every end, an error is raised
    (a task may itself use the compiled functions' pool without waiting for ever)."""
    import threading
    import time

    import numba

    from compliant_ilc.simulate import _parallel

    monkeypatch.setattr(numba, "get_num_threads", lambda: 2)
    names = set()
    done = []

    def task(i, pause):
        names.add(threading.current_thread().name)
        time.sleep(pause)
        # the compiled functions' pool from inside a task (the linearization does so)
        return i, _parallel.in_parallel(lambda a: a * a, [(1,), (2,), (3,)])

    out = _parallel.in_threads(task, [(0, 0.05), (1, 0.0), (2, 0.01)], done.append)
    assert out == [(0, [1, 4, 9]), (1, [1, 4, 9]), (2, [1, 4, 9])]
    assert done == [1, 2, 3] and len(names) == 2

    def failing(i):
        if i == 1:
            raise ValueError("task 1 failed")
        return i

    with pytest.raises(ValueError, match="task 1 failed"):
        _parallel.in_threads(failing, [(0,), (1,), (2,)])
    # a pool worker, whose cores the other workers keep busy: in the caller's thread
    monkeypatch.setattr(_parallel, "cores_shared", lambda: True)
    names.clear()
    assert [i for i, _ in _parallel.in_threads(task, [(0, 0.0), (1, 0.0)])] == [0, 1]
    assert names == {threading.current_thread().name}
    monkeypatch.setattr(_parallel, "cores_shared", lambda: False)
    # one thread: a plain loop
    monkeypatch.setattr(numba, "get_num_threads", lambda: 1)
    assert _parallel.in_threads(lambda i: -i, [(1,), (2,)], done.append) == [-1, -2] and done[-2:] == [1, 2]


def test_a_seed_that_is_not_one_is_refused_naming_seed():
    """A string, a negative number or a bool as the noise seed: ValueError naming ``seed``, not numpy's message."""
    arm = ArmParams.paper(2)
    for bad in ("a", -1, True):
        with pytest.raises(ValueError, match="seed must be a non-negative integer"):
            simulate(arm, np.zeros((3, 1)), noise=0.1, seed=bad)
    simulate(arm, np.zeros((3, 1)), noise=0.1, seed=np.random.default_rng(1))
