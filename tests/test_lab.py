"""Laboratory effects in the closed-loop sample, each against an analytic or independent case."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from compliant_ilc import ArmParams
from compliant_ilc.simulate.sensitivity import SampledLoop
from compliant_ilc.simulate.trial import simulate, simulate_batch
from compliant_ilc.system.feedback import Feedback
from compliant_ilc.system.lab import EFFECTS, LABS, Lab, as_lab
from compliant_ilc.system.output import output_matrix
from compliant_ilc.system.reference import MinimumJerk

DT = 1e-3


def _closed_loop(K=301, mode="measured", arm=None, **kw):
    """A short closed-loop trial of the paper's arm; ``kw`` go to ``simulate``."""
    arm = ArmParams.paper(2) if arm is None else arm
    t = np.arange(K) * DT
    yd = MinimumJerk(y_i=0.0, y_f=0.5, tf=(K - 1) * DT)(t, 2)
    uff = (0.5 + 0.2 * np.sin(7 * t))[:, None]
    fb = Feedback(gains=(200.0, 40.0, 0.5), mode=mode)
    return simulate(arm, uff, dt=DT, output=[1.0, 0.5], reference=yd, feedback=fb, **kw)


@pytest.mark.parametrize("mode", ["model", "measured"])
def test_a_lab_without_effects_is_no_lab_bit_for_bit(mode):
    """lab=None, "ideal" and every effect switched off give the same trial, bit for bit."""
    a = _closed_loop(mode=mode, noise=1e-3, seed=4)
    off = Lab.testbed().without(*EFFECTS)
    assert off.ideal and not Lab.testbed().ideal
    for lab in ("ideal", off):
        b = _closed_loop(mode=mode, noise=1e-3, seed=4, lab=lab)
        for f in ("q", "qd", "u", "u_fb", "y_measured", "q_measured"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    # a batch too
    arm = ArmParams.paper(2)
    u = np.full((201, 1), 0.4)
    one = simulate_batch([arm, arm], u, dt=DT, noise=1e-3, seed=2)
    two = simulate_batch([arm, arm], u, dt=DT, noise=1e-3, seed=2, lab=off)
    for x, y in zip(one, two):
        np.testing.assert_array_equal(x.q, y.q)
        np.testing.assert_array_equal(x.q_measured, y.q_measured)


def test_servo_step_response_is_the_first_order_solution():
    """The applied input after a command step at t_1 is 1 - exp(-omega (t - t_0)), and the arm receives it."""
    arm = ArmParams.paper(2)
    w = 40.0
    uff = np.ones((201, 1))
    uff[0] = 0.0
    tr = simulate(arm, uff, dt=DT, lab=Lab(servo_bandwidth=w))
    k = np.arange(201)
    np.testing.assert_allclose(tr.u_applied[:, 0], np.where(k > 0, 1.0 - np.exp(-w * k * DT), 0.0), rtol=0, atol=1e-14)
    np.testing.assert_array_equal(tr.u, uff)  # the record's input is the command
    np.testing.assert_array_equal(tr.u_ff, uff)
    # the plant ran on the servo's output: the same trial as that input without a laboratory
    np.testing.assert_array_equal(simulate(arm, tr.u_applied, dt=DT).q, tr.q)


def test_servo_rate_and_range_limit_the_applied_input():
    """A step of 1 rad at a rate limit of 5 rad/s ramps by 5 dt per sample; the range clips it."""
    arm = ArmParams.paper(2, elastic="qbmove")
    uff = np.ones((301, 1))
    uff[0] = 0.0
    tr = simulate(arm, uff, dt=DT, lab=Lab(servo_rate=5.0, servo_range=(-0.5, 0.8)))
    k = np.arange(301)
    np.testing.assert_allclose(tr.applied[:, 0], np.minimum(5.0 * DT * k, 0.8), atol=1e-12)
    # torque input: the range is +-torque_limit
    tr = simulate(ArmParams.paper(2), 2.0 * uff, dt=DT, lab=Lab(torque_limit=0.7))
    assert tr.applied.max() == 0.7 and tr.u.max() == 2.0 and tr.u_ff.max() == 2.0


def test_delay_shifts_the_measured_angles_by_whole_samples():
    """With a delay of d samples the controller sees q[k - d] (q[0] before the trial's start)."""
    tr = _closed_loop(lab=Lab(delay=3e-3))
    d = 3
    np.testing.assert_array_equal(tr.q_measured[d:], tr.q[:-d])
    np.testing.assert_array_equal(tr.q_measured[:d], np.broadcast_to(tr.q[0], (d, 2)))
    # and the feedback acts on it: it differs from the undelayed trial
    assert np.abs(tr.u - _closed_loop().u).max() > 1e-6


def test_quantization_error_is_at_most_half_a_step():
    step = 2 * math.pi / 2**12
    tr = _closed_loop(lab=Lab(encoder_resolution=step))
    err = tr.q_measured - tr.q
    assert np.abs(err).max() <= step / 2 + 1e-15
    np.testing.assert_allclose(tr.q_measured / step, np.round(tr.q_measured / step), atol=1e-9)
    assert np.abs(err).max() > step / 4  # it did round


def test_encoder_noise_has_its_standard_deviation():
    tr = _closed_loop(K=2001, lab=Lab(encoder_noise=2e-3), seed=1)
    s = np.std(tr.q_measured - tr.q)
    assert abs(s - 2e-3) < 0.1 * 2e-3
    # in quadrature with the trial's own noise
    tr = _closed_loop(K=2001, lab=Lab(encoder_noise=2e-3), noise=1.5e-3, seed=1)
    assert abs(np.std(tr.q_measured - tr.q) - 2.5e-3) < 0.1 * 2.5e-3


def test_input_noise_is_added_to_the_applied_input_and_kept_in_range():
    arm = ArmParams.paper(2, elastic="qbmove")
    uff = np.full((3001, 1), 0.3)
    lab = Lab(input_noise=0.05, servo_range=(-1.0, 0.35))
    tr = simulate(arm, uff, dt=DT, lab=lab, seed=5)
    assert tr.applied.max() == 0.35 and tr.applied.min() < 0.3 - 0.1
    np.testing.assert_array_equal(tr.u, uff)  # the command has no noise
    np.testing.assert_array_equal(simulate(arm, uff, dt=DT, lab=lab, seed=5).applied, tr.applied)  # seeded
    tr = simulate(arm, uff, dt=DT, lab=dataclasses.replace(lab, servo_range=(-4.0, 4.0)), seed=5)
    ua = tr.applied
    assert abs(np.std(ua - 0.3) - 0.05) < 0.05 * 0.05 and abs(np.mean(ua - 0.3)) < 0.005


def test_controller_period_holds_the_command_between_ticks():
    """With a period of 4 samples the applied input is constant over each block of 4 samples."""
    P = 4
    tr = _closed_loop(lab=Lab(controller_period=P * DT))
    U = tr.u[: (tr.steps // P) * P, 0].reshape(-1, P)
    np.testing.assert_array_equal(U, np.broadcast_to(U[:, :1], U.shape))
    assert np.ptp(U[:, 0]) > 1e-3
    # the feedforward is the command at the ticks: u - u_fb is uff at every sample
    np.testing.assert_allclose(tr.u_ff[:, 0], 0.5 + 0.2 * np.sin(7 * tr.t), atol=1e-15)
    with pytest.raises(ValueError, match="controller_period"):
        _closed_loop(lab=Lab(controller_period=2.5e-3))


def _oscillator(fc, fv=0.0):
    """One link on a linear spring without gravity and damping: J_eff q'' = -k q - friction."""
    arm = ArmParams(
        masses=(0.55,), inertias=(0.01,), lengths=(0.089,), com=(0.085,), damping=(0.0,), stiffness=(1.0,), gravity=0.0
    )
    return arm, 0.01 + 0.55 * 0.085**2, 1.0


def test_coulomb_friction_stops_a_free_swing_where_the_energy_bound_says():
    """Each half swing loses 2 Fc / k of amplitude (energy balance), and the swing ends inside |q| <= Fc / k."""
    fc = 0.02
    arm, J, k = _oscillator(fc)
    q0 = 0.3
    tr = simulate(arm, np.zeros((6001, 1)), dt=DT, q0=[q0], lab=Lab(coulomb_friction=fc, friction_velocity=0.01))
    q = tr.q[:, 0]
    turns = [i for i in range(1, q.size - 1) if abs(q[i]) > 2 * fc / k and (q[i] - q[i - 1]) * (q[i + 1] - q[i]) <= 0]
    amps = np.abs(q[[0, *turns]])
    expected = q0 - 2 * fc / k * np.arange(amps.size)
    assert amps.size >= 5
    np.testing.assert_allclose(amps, expected, atol=0.03 * 2 * fc / k)
    # it ends at rest inside the band where the spring cannot overcome the friction
    assert abs(q[-1]) <= fc / k * 1.05 and abs(tr.qd[-1, 0]) < 0.02
    assert expected[-1] - 2 * fc / k < fc / k  # the last analytic swing would have stopped in the band


def test_friction_agrees_with_an_independent_integration():
    """Coulomb and viscous friction against scipy's solve_ivp of the same smoothed law."""
    fc, fv, v0 = 0.01, 0.03, 0.02
    arm, J, k = _oscillator(fc)
    tr = simulate(
        arm,
        np.zeros((2001, 1)),
        dt=DT,
        q0=[0.4],
        lab=Lab(coulomb_friction=fc, viscous_friction=fv, friction_velocity=v0),
    )
    sol = solve_ivp(
        lambda t, x: [x[1], -(k * x[0] + fc * np.tanh(x[1] / v0) + fv * x[1]) / J],
        (0, 2.0),
        [0.4, 0.0],
        t_eval=tr.t,
        rtol=1e-10,
        atol=1e-12,
    )
    np.testing.assert_allclose(tr.q[:, 0], sol.y[0], atol=2e-6)


def test_bad_lab_values_are_refused_by_name():
    for kw, name in [
        (dict(delay=-1e-3), "delay"),
        (dict(servo_bandwidth=0.0), "servo_bandwidth"),
        (dict(servo_rate=-1.0), "servo_rate"),
        (dict(servo_range=(0.2, 1.0)), "servo_range"),
        (dict(servo_range=(1.0, -1.0)), "servo_range"),
        (dict(encoder_resolution=float("nan")), "encoder_resolution"),
        (dict(coulomb_friction=(0.1, -0.1)), "coulomb_friction"),
        (dict(input_noise=-1.0), "input_noise"),
        (dict(controller_period=-1.0), "controller_period"),
    ]:
        with pytest.raises(ValueError, match=name):
            Lab(**kw)
    with pytest.raises(ValueError, match="delay"):
        _closed_loop(lab=Lab(delay=1.5e-3))
    with pytest.raises(ValueError, match="coulomb_friction"):
        _closed_loop(lab=Lab(coulomb_friction=(0.1, 0.1, 0.1)))
    with pytest.raises(TypeError, match="bandwith"):
        Lab().scaled(bandwith=2)
    with pytest.raises(ValueError, match="effect"):
        Lab().without("backlash")
    with pytest.raises(ValueError, match="lab"):
        as_lab("garage")


def test_scaling_and_switching_effects():
    tb = LABS["testbed"]
    assert tb.scaled(delay=2).delay == 2 * tb.delay
    assert tb.scaled(servo_bandwidth=0.5).servo_bandwidth == 0.5 * tb.servo_bandwidth
    assert tb.scaled(servo_range=0.5).servo_range == (-2.0, 2.0)
    assert tb.scaled(input_noise=3).input_noise == 0.0  # zero stays zero
    assert dataclasses.replace(tb, input_noise=0.01).scaled(input_noise=3).input_noise == pytest.approx(0.03)
    assert tb.without("friction").coulomb_friction == 0.0 and tb.without("servo").servo_bandwidth == math.inf
    assert "delay" in tb.summary() and tb.to_dict()["torque_limit"] == "inf"


def _lab_trial(du=None, lab=None):
    plant = ArmParams.paper(2)
    nominal = plant.replace(masses=(0.6, 0.5))
    fb = Feedback(gains=(200.0, 40.0, 0.5), mode="measured")
    if lab is None:
        lab = Lab(
            servo_bandwidth=80.0, delay=2e-3, controller_period=2e-3, coulomb_friction=0.01, viscous_friction=0.02
        )
    t = np.arange(301) * DT
    yd = MinimumJerk(y_i=0.0, y_f=0.5, tf=0.3)(t, 2)
    uff = (0.5 + 0.2 * np.sin(7 * t))[:, None] + (0.0 if du is None else du)
    tr = simulate(plant, uff, dt=DT, output=[1.0, 0.5], reference=yd, feedback=fb, nominal=nominal, lab=lab)
    assert tr.ok
    loop = SampledLoop(plant, nominal, output_matrix(plant, [1.0, 0.5]), fb, DT, lab=lab)
    return tr, loop, yd


def test_linearization_with_effects_predicts_a_perturbed_trial():
    """Servo, delay line and held command in the state: F, G propagate a feedforward change as trials do."""
    from compliant_ilc.simulate.trial import filtered_reference

    tr, loop, yd = _lab_trial()
    ydf = filtered_reference(yd, loop.Ad, loop.Bd, tr.y_measured[0], 2)
    # the servo, delay line, held command and counter rebuilt from the command are the recorded ones
    np.testing.assert_array_equal(loop.lab_history(tr.q, tr.u, start=tr.u_ff[0]), tr.lab_state)
    F, G = loop.linearize(tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf, W=tr.lab_state)
    nw = 1 + 2 * 2 + 1  # servo, two delayed angle pairs, held command (the counter is left out)
    assert F.shape == (tr.steps - 1, 7 + nw, 7 + nw)
    assert np.abs(G[1::2]).max() == 0.0  # between ticks the feedforward is not read
    # the newer delayed pair only moves into the older one: those columns are a shift (written
    # without running the sample), the central differences of a copy
    cols = 7 + 1 + np.arange(2)
    np.testing.assert_allclose(F[:, cols + 2, cols], 1.0, rtol=0, atol=1e-9)
    rest = np.ones(7 + nw, dtype=bool)
    rest[cols + 2] = False
    assert np.all(F[:, rest][:, :, cols] == 0.0)
    du = 1e-4 * np.sin(20 * tr.t)[:, None]
    tr2, _, _ = _lab_trial(du)
    dx = np.zeros(7 + nw)
    pred = [dx]
    for k in range(tr.steps - 1):
        dx = F[k] @ dx + G[k] @ du[k]
        pred.append(dx)
    pred = np.array(pred)[:, :7]
    actual = np.concatenate([tr2.q - tr.q, tr2.qd - tr.qd, (tr2.y_measured - tr.y_measured)[:, :, 0]], axis=1)
    assert np.abs(actual).max() > 1e-6
    assert np.abs(pred - actual).max() < 2e-3 * np.abs(actual).max()
    # the state's Jacobian alone (the design's window growth): the same F, no input columns
    F0, G0 = loop.linearize(tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf, W=tr.lab_state, inputs=False)
    np.testing.assert_array_equal(F0, F)
    assert G0.shape == (tr.steps - 1, 7 + nw, 0)
    # the shifted states the loop names are those columns; into arrays of the caller, the same F
    assert loop.shift_block == (int(cols[0]), int(cols[-1]) + 1)
    out = (np.full_like(F, np.nan), np.full_like(G0, np.nan))
    F1, _ = loop.linearize(tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf, W=tr.lab_state, inputs=False, out=out)
    assert F1 is out[0]
    np.testing.assert_array_equal(F1, F)
    with pytest.raises(ValueError, match="out: F must be a writable C-contiguous float array of shape"):
        loop.linearize(tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf, W=tr.lab_state, inputs=False, out=(F[1:], G0))
    frozen = F.copy()
    frozen.flags.writeable = False
    with pytest.raises(ValueError, match="out: F must be a writable"):
        loop.linearize(tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf, W=tr.lab_state, inputs=False, out=(frozen, G0))
    with pytest.raises(ValueError, match="out must be a pair of arrays"):
        loop.linearize(tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf, W=tr.lab_state, inputs=False, out=F)


def test_the_shifted_states_of_a_long_delay_line():
    """A delay of 12 samples: 11 delayed angle pairs only move one place on, each column a single entry."""
    tr, loop, yd = _lab_trial(lab=Lab.testbed().scaled(delay=6))
    from compliant_ilc.simulate.trial import filtered_reference

    ydf = filtered_reference(yd, loop.Ad, loop.Bd, tr.y_measured[0], 2)
    F, _ = loop.linearize(tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf, W=tr.lab_state, inputs=False)
    s0, s1 = loop.shift_block
    assert s1 - s0 == (round(loop.lab.delay / DT) - 1) * 2 and s1 - s0 >= 16
    ever = np.any(F != 0.0, axis=0)
    for j in range(s0, s1):
        assert np.flatnonzero(ever[:, j]).tolist() == [j + 2]  # only the next slot's row
        assert np.flatnonzero(ever[j + 2]).tolist() == [j]  # and that row only this entry
    # without the shift: the other rows and columns, and the shift's entries, bit for bit
    Fc, V = loop.linearize(tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf, W=tr.lab_state, inputs=False, shift=False)
    nx, n = loop.nx, 2
    rows = np.r_[0 : s0 + n, s1 + n : nx]
    cols = np.r_[0:s0, s1:nx]
    assert Fc.shape == (F.shape[0], nx - (s1 - s0), nx - (s1 - s0)) and V.shape == (F.shape[0], s1 - s0)
    assert Fc.tobytes() == np.ascontiguousarray(F[:, rows][:, :, cols]).tobytes()
    assert V.tobytes() == np.ascontiguousarray(F[:, np.arange(s0, s1) + n, np.arange(s0, s1)]).tobytes()
    # into given arrays; the pair is checked
    out = (np.full_like(Fc, np.nan), np.full_like(V, np.nan))
    got = loop.linearize(tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf, W=tr.lab_state, inputs=False, shift=False, out=out)
    assert got[0] is out[0] and got[0].tobytes() == Fc.tobytes() and got[1].tobytes() == V.tobytes()
    with pytest.raises(ValueError, match="out: V must be"):
        loop.linearize(
            tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf, W=tr.lab_state, inputs=False, shift=False, out=(Fc, Fc)
        )
    with pytest.raises(ValueError, match="give inputs=False"):
        loop.linearize(tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf, W=tr.lab_state, shift=False)


@pytest.mark.parametrize(
    "lab",
    [None, Lab.testbed().scaled(delay=6), Lab(delay=3e-3, controller_period=3e-3)],
    ids=["servo, delay 2, period 2", "testbed, delay 12", "delay 3, period 3"],
)
def test_columns_written_without_the_sample_are_the_samples_own(lab):
    """The columns the linearization writes without running the sample equal the sample's, bit for bit.

    Between ticks the sample reads neither the filter (held) nor the angles leaving the delay
    line, at a tick not the held command, and the rest of the delay line is a shift: those
    columns are written from the sample's arithmetic. Running the sample for every column
    (``every=True``) gives the same F.
    """
    from compliant_ilc.simulate import _groups, kernels
    from compliant_ilc.simulate.trial import filtered_reference

    tr, loop, yd = _lab_trial(lab=lab)
    ydf = filtered_reference(yd, loop.Ad, loop.Bd, tr.y_measured[0], 2)
    F, G = loop.linearize(tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf, W=tr.lab_state)
    path = loop._path(tr.q, tr.qd, tr.y_measured, tr.lab_state, tr.u_ff, ydf)
    F1, G1 = np.full_like(F, np.nan), np.full_like(G, np.nan)
    jac = _groups.Jacobians(F1, G1, np.empty((0, 0)))
    assert kernels.linearize_samples(loop.loop, path, 1e-6, jac, 0, F.shape[0], True) == -1
    assert F.tobytes() == F1.tobytes() and G.tobytes() == G1.tobytes()
    # and those columns are there: the filter held between ticks, its own entry 1
    z = slice(2 * loop.plant.n, 2 * loop.plant.n + 3)
    held = np.flatnonzero(tr.lab_state[:-1, -1] >= 0.5)
    assert held.size > 0.3 * F.shape[0]
    np.testing.assert_allclose(F[held][:, z, z], np.broadcast_to(np.eye(3), (held.size, 3, 3)), rtol=0, atol=1e-8)


@pytest.mark.parametrize(
    "lab",
    [None, Lab.testbed().scaled(delay=6), Lab(delay=3e-3, controller_period=3e-3)],
    ids=["servo, delay 2, period 2", "testbed, delay 12", "delay 3, period 3"],
)
def test_forward_differences(lab):
    """Forward differences: close to the central ones, the same columns written without the sample,
    the same compact arrays, and they predict a perturbed trial as well."""
    from compliant_ilc.simulate import _groups, kernels
    from compliant_ilc.simulate.trial import filtered_reference

    tr, loop, yd = _lab_trial(lab=lab)
    ydf = filtered_reference(yd, loop.Ad, loop.Bd, tr.y_measured[0], 2)
    args = (tr.q, tr.qd, tr.y_measured, tr.u_ff, ydf)
    F, G = loop.linearize(*args, W=tr.lab_state)
    Ff, Gf = loop.linearize(*args, 1e-7, W=tr.lab_state, differences="forward")
    assert Ff.shape == F.shape and Gf.shape == G.shape
    scale = np.abs(F).max(axis=(1, 2))[:, None, None]
    err = np.abs(Ff - F) / scale
    assert err.max() < 1e-5 and 0.0 < np.median(err.max(axis=(1, 2))) < 1e-7  # not the central numbers
    np.testing.assert_allclose(Gf, G, rtol=0, atol=1e-5 * np.abs(G).max())
    # running the sample for every column gives the same F, bit for bit
    path = loop._path(tr.q, tr.qd, tr.y_measured, tr.lab_state, tr.u_ff, ydf)
    F1, G1 = np.full_like(F, np.nan), np.full_like(G, np.nan)
    jac = _groups.Jacobians(F1, G1, np.empty((0, 0)))
    assert kernels.linearize_samples(loop.loop, path, 1e-7, jac, 0, F.shape[0], True, True) == -1
    assert Ff.tobytes() == F1.tobytes() and Gf.tobytes() == G1.tobytes()
    # the shifted states left out: the other rows and columns, and the shift's entries, bit for bit
    s0, s1 = loop.shift_block
    if s1 > s0:
        Fc, V = loop.linearize(*args, 1e-7, W=tr.lab_state, inputs=False, shift=False, differences="forward")
        nx, n = loop.nx, 2
        rows = np.r_[0 : s0 + n, s1 + n : nx]
        cols = np.r_[0:s0, s1:nx]
        assert Fc.tobytes() == np.ascontiguousarray(Ff[:, rows][:, :, cols]).tobytes()
        assert V.tobytes() == np.ascontiguousarray(Ff[:, np.arange(s0, s1) + n, np.arange(s0, s1)]).tobytes()
    if lab is None:
        # a feedforward change propagates through the forward Jacobians as through the trials
        # (no encoder rounding in this laboratory)
        du = 1e-4 * np.sin(20 * tr.t)[:, None]
        tr2, _, _ = _lab_trial(du)
        dx = np.zeros(loop.nx)
        pred = [dx]
        for k in range(tr.steps - 1):
            dx = Ff[k] @ dx + Gf[k] @ du[k]
            pred.append(dx)
        pred = np.array(pred)[:, :4]
        actual = np.concatenate([tr2.q - tr.q, tr2.qd - tr.qd], axis=1)
        assert np.abs(actual).max() > 1e-6
        assert np.abs(pred - actual).max() < 2e-3 * np.abs(actual).max()
    with pytest.raises(ValueError, match="differences"):
        loop.linearize(*args, W=tr.lab_state, differences="backward")


def test_forward_differences_in_model_mode():
    """Without a laboratory, in model mode (the implicit feedback): forward differences close to the
    central ones, not their numbers, and the same with the sample run for every column."""
    from compliant_ilc.simulate import _groups, kernels

    plant = ArmParams.paper(2)
    nominal = plant.replace(masses=(0.6, 0.5))
    fb = Feedback(gains=(200.0, 40.0, 0.5))
    t = np.arange(301) * DT
    yd = MinimumJerk(y_i=0.0, y_f=0.5, tf=0.3)(t, 2)
    uff = (0.5 + 0.2 * np.sin(7 * t))[:, None]
    tr = simulate(plant, uff, dt=DT, output=[1.0, 0.5], reference=yd, feedback=fb, nominal=nominal)
    assert tr.ok
    loop = SampledLoop(plant, nominal, output_matrix(plant, [1.0, 0.5]), fb, DT)
    assert not loop.measured and loop.nx == 4
    args = (tr.q, tr.qd, np.zeros((tr.steps, 3, 1)), tr.u_ff, yd)
    F, G = loop.linearize(*args)
    Ff, Gf = loop.linearize(*args, 1e-7, differences="forward")
    err = np.abs(Ff - F) / np.abs(F).max(axis=(1, 2))[:, None, None]
    assert err.max() < 1e-5 and 0.0 < np.median(err.max(axis=(1, 2))) < 1e-6
    np.testing.assert_allclose(Gf, G, rtol=0, atol=1e-5 * np.abs(G).max())
    path = loop._path(*args[:3], None, tr.u_ff, yd)
    F1, G1 = np.full_like(F, np.nan), np.full_like(G, np.nan)
    jac = _groups.Jacobians(F1, G1, np.empty((0, 0)))
    assert kernels.linearize_samples(loop.loop, path, 1e-7, jac, 0, F.shape[0], True, True) == -1
    assert Ff.tobytes() == F1.tobytes() and Gf.tobytes() == G1.tobytes()


def test_a_batch_on_the_testbed_is_a_loop_of_trials():
    """simulate_batch with a laboratory (noises included) equals simulate with the spawned generators."""
    arm = ArmParams.paper(2, elastic="qbmove")
    plants = [arm, arm.replace(masses=(0.6, 0.5))]
    t = np.arange(401) * DT
    yd = MinimumJerk(y_i=0.0, y_f=0.5, tf=0.4)(t, 2)
    uff = (0.3 + 0.2 * np.sin(7 * t))[:, None]
    fb = Feedback(gains=(20.0, 5.0, 0.1), mode="measured")
    lab = dataclasses.replace(Lab.testbed(), input_noise=0.01)
    kw = dict(dt=DT, output=[1.0, 0.5], reference=yd, feedback=fb, lab=lab)
    batch = simulate_batch(plants, uff, seed=7, **kw)
    gens = np.random.default_rng(7).spawn(2)
    for b, p in enumerate(plants):
        one = simulate(p, uff, seed=gens[b], **kw)
        for f in ("q", "u", "u_fb", "u_applied", "q_measured", "lab_state"):
            np.testing.assert_array_equal(getattr(batch[b], f), getattr(one, f))


def test_the_laboratory_line_of_a_run_lists_only_the_range_that_acts_on_its_input():
    """``servo_range`` bounds theta_e, ``torque_limit`` a torque: a run's "Lab:" line leaves out the other one.

    A torque-input run under the testbed listed servo_range=(-4, 4), which does not act on a torque.
    """
    from compliant_ilc import Lab

    lab = dataclasses.replace(Lab.testbed(), torque_limit=3.0)
    assert "servo_range" in lab.summary() and "torque_limit" in lab.summary()
    assert "servo_range" not in lab.summary("torque") and "torque_limit=3" in lab.summary("torque")
    assert "servo_range=(-4, 4)" in lab.summary("equilibrium") and "torque_limit" not in lab.summary("equilibrium")
