"""The record's command: what the controller sent (before the servo), kept apart from what the servo applied."""

import math

import numpy as np
import pytest

from compliant_ilc import ArmParams, Lab, swing_up
from compliant_ilc.experiments.scenarios import TABLE_I
from compliant_ilc.simulate.record import Record
from compliant_ilc.simulate.sensitivity import SampledLoop
from compliant_ilc.simulate.trial import simulate, simulate_batch
from compliant_ilc.system.feedback import Feedback
from compliant_ilc.system.output import output_matrix
from compliant_ilc.system.reference import MinimumJerk

DT = 1e-3
ROW = TABLE_I[2]  # the first emulated experiment: 5 s, 0.25 kg, theta_s = 20 deg


def _trial(lab=None, feedback=True, uff=None, **kw):
    arm = ArmParams.paper(2, elastic="qbmove")
    t = np.arange(401) * DT
    yd = MinimumJerk(y_i=0.0, y_f=0.5, tf=0.4)(t, 2)
    uff = (0.3 + 0.2 * np.sin(7 * t))[:, None] if uff is None else uff
    fb = Feedback(gains=(20.0, 5.0, 0.1), mode="measured") if feedback else None
    return simulate(arm, uff, dt=DT, output=[1.0, 0.5], reference=yd, feedback=fb, lab=lab, **kw)


def test_without_a_laboratory_the_command_is_the_applied_input():
    """No laboratory (or an ideal one): u_applied is None and the trial is the same, bit for bit."""
    a = _trial()
    b = _trial(lab="ideal")
    assert a.u_applied is None and b.u_applied is None and a.record.u_applied is None
    np.testing.assert_array_equal(a.applied, a.u)
    for f in ("q", "qd", "u", "u_fb", "y_measured"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    # the command is the feedforward plus the feedback, as the applied input was
    np.testing.assert_allclose(a.u - a.u_fb, a.u_ff, rtol=0, atol=0)
    assert a.to_dict()["max_u_applied"] == a.to_dict()["max_u"]


def test_the_command_is_recorded_before_the_servo_and_replays():
    """Servo, range, delay, controller period: ``u`` is the held command, ``u_applied`` the servo's output,
    and the command sent again as feedforward with the feedback off reproduces the trial exactly."""
    lab = Lab(servo_bandwidth=30.0, servo_rate=6.0, servo_range=(-4.0, 1.0), delay=2e-3, controller_period=2e-3)
    tr = _trial(lab=lab)
    assert tr.ok and tr.u_applied is not None
    rec = tr.record
    assert rec.u_applied is tr.u_applied and rec.applied is tr.u_applied
    # the command is held over each controller period; the servo's output lags behind it
    np.testing.assert_array_equal(tr.u[1::2], tr.u[0:-1:2])
    assert np.abs(tr.u - tr.u_applied).max() > 0.05
    # the servo's output, from the command by the exact first-order step, rate and range limited
    a = math.exp(-30.0 * DT)
    prev = min(max(tr.u_ff[0, 0], -4.0), 1.0)
    ua = np.empty(tr.steps)
    for k in range(tr.steps):
        v = tr.u[k, 0] + (prev - tr.u[k, 0]) * a
        v = prev + float(np.clip(v - prev, -6.0 * DT, 6.0 * DT))
        ua[k] = prev = min(max(v, -4.0), 1.0)
    np.testing.assert_allclose(tr.u_applied[:, 0], ua, rtol=0, atol=1e-14)
    # replay: the command as feedforward, feedback off
    again = _trial(lab=lab, feedback=False, uff=tr.u)
    np.testing.assert_array_equal(again.q, tr.q)
    np.testing.assert_array_equal(again.u, tr.u)
    np.testing.assert_array_equal(again.u_applied, tr.u_applied)
    # the laboratory's memory rebuilt from the command is the recorded one
    arm = ArmParams.paper(2, elastic="qbmove")
    loop = SampledLoop(arm, arm, output_matrix(arm, [1.0, 0.5]), None, DT, lab=lab)
    np.testing.assert_array_equal(loop.lab_history(tr.q, tr.u, start=tr.u_ff[0]), tr.lab_state)
    # a batch records the same
    (b,) = simulate_batch([arm], tr.u_ff, dt=DT, output=[1.0, 0.5], reference=_yd(), feedback=_fb(), lab=lab)
    np.testing.assert_array_equal(b.u, tr.u)
    np.testing.assert_array_equal(b.u_applied, tr.u_applied)


def _yd():
    return MinimumJerk(y_i=0.0, y_f=0.5, tf=0.4)(np.arange(401) * DT, 2)


def _fb():
    return Feedback(gains=(20.0, 5.0, 0.1), mode="measured")


def test_input_noise_is_in_the_applied_input_only():
    lab = Lab(input_noise=0.02)
    tr = _trial(lab=lab, feedback=False, seed=3)
    np.testing.assert_array_equal(tr.u, tr.u_ff)
    assert 0.015 < np.std(tr.u_applied - tr.u) < 0.025


def test_record_from_arrays_takes_the_applied_input():
    t = np.arange(5) * 0.01
    rec = Record.from_arrays(t, np.zeros((5, 2)), np.ones(5), u_applied=np.full(5, 0.5))
    assert rec.u_applied.shape == (5, 1) and rec.applied[0, 0] == 0.5 and rec.u[0, 0] == 1.0
    assert rec.to_dict()["max_u_applied"] == 0.5
    assert Record.from_arrays(t, np.zeros((5, 2)), np.ones(5)).u_applied is None
    with pytest.raises(ValueError, match="u_applied"):
        Record.from_arrays(t, np.zeros((5, 2)), np.ones(5), u_applied=np.ones(4))
    with pytest.raises(ValueError, match="u_applied"):
        Record.from_arrays(t, np.zeros((5, 2)), np.ones(5), u_applied=[0.0, 1.0, np.nan, 0.0, 0.0])


def test_the_paper_law_learns_under_a_servo_lag_as_without_it():
    """A servo lag alone (60 rad/s, no noise) leaves the paper's law its accuracy: within a factor 2 of the
    ideal laboratory after 15 trials. Built on the servo's output, learning stalled near 4e-2 rad."""
    arm = ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(ROW.theta_s_deg), payload=ROW.payload)
    kw = dict(
        tf=ROW.tf[0],
        iterations=15,
        fb_gains=ROW.fb_gains,
        ff_gains=ROW.ff_gains,
        mode="measured",
        settle=0.0,
        initial_guess="zero",
    )
    ideal = swing_up(arm, **kw)
    lagged = swing_up(arm, lab=Lab(servo_bandwidth=60.0), **kw)
    assert ideal.rms[-1] < 5e-3
    assert lagged.rms[-1] < 2.0 * ideal.rms[-1]
    assert lagged.rms[-1] < 0.01 * lagged.rms[0]
    # the learned feedforward is the command; the servo's output lags it
    last = lagged.trials[-1]
    assert last.u_applied is not None and np.abs(last.u_applied - last.u).max() > 1e-3
