"""The internal motion of perfect tracking (analysis/internal.py), checked against the compiled simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compliant_ilc import ArmParams
from compliant_ilc.analysis import ideal_tracking
from compliant_ilc.simulate.trial import simulate, time_grid
from compliant_ilc.system.feedback import paper_feedback
from compliant_ilc.system.reference import MinimumJerk


def _task(arm, C, tf):
    t = time_grid(tf, 1e-3)
    return MinimumJerk(y_i=(0.0,), y_f=(float((C @ arm.upright())[0]),), tf=tf, hold=0.0)(t, 2)


def _qbmove(payload=0.25):
    return ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(20.0), payload=payload)


@pytest.mark.parametrize(
    "arm, w, tf",
    [
        (ArmParams.paper(1), [1.0], 1.0),
        (ArmParams.paper(2), [1.0, 0.3], 2.0),
        (ArmParams.paper(3), [1.0, 0.3, 0.3], 3.0),
        (_qbmove(), [1.0, 0.1], 3.0),
    ],
    ids=["1-link", "2-link", "3-link", "2-link qbmove theta_e"],
)
def test_the_ideal_input_tracks_on_the_compiled_simulator(arm, w, tf):
    """The input ideal_tracking returns, fed forward to the compiled simulator with Theorem 2's
    feedback on, tracks the reference up to the O(dt) of holding it over a sample, the feedback
    barely acts, and the joints follow the computed internal motion."""
    C = np.array([w])
    yd = _task(arm, C, tf)
    r = ideal_tracking(arm, C, yd, dt=1e-3)
    assert r.ok and r.q.shape == (yd.shape[0], arm.n)
    np.testing.assert_allclose(r.q @ C[0], yd[:, 0, 0], atol=2e-6)  # the constraint holds
    tr = simulate(arm, r.u, dt=1e-3, output=C[0], reference=yd, feedback=paper_feedback((200.0, 40.0, 1.0)))
    assert tr.ok
    assert np.max(np.abs(tr.y[:, 0, 0] - yd[:, 0, 0])) < 3e-3
    assert np.max(np.abs(tr.q - r.q)) < 3e-3
    assert np.max(np.abs(tr.u_fb)) < 0.01 * np.max(np.abs(r.u))


@pytest.mark.slow
def test_a_fully_actuated_arm_ends_at_rest_and_a_fast_swing_leaves_the_passive_joint_moving():
    """One link: the output is the arm, so perfect tracking ends where the reference ends, at rest.
    Two links on a 2 s swing: the passive joint keeps moving whatever the output weight."""
    one = ArmParams.paper(1)
    r = ideal_tracking(one, [[1.0]], _task(one, np.array([[1.0]]), 1.0), dt=1e-3)
    assert r.end_q < 1e-6 and r.end_qd < 1e-4
    arm = _qbmove(0.35)
    ends = []
    for a in (0.0, 0.3, 0.6):
        C = np.array([[1.0, a]])
        ends.append(ideal_tracking(arm, C, _task(arm, C, 2.0), dt=1e-3).end_qd)
    assert min(ends) > 0.1, ends
    slow = ideal_tracking(arm, [[1.0, 0.3]], _task(arm, np.array([[1.0, 0.3]]), 7.0), dt=1e-3)
    assert slow.end_qd < 0.5 * min(ends)
    d = slow.to_dict()
    assert d["ok"] and d["end_qd"] == pytest.approx(slow.end_qd) and len(d["qd_end"]) == 2
    assert "error to zero ends there" in slow.summary()


def test_the_tip_of_a_non_minimum_phase_arm_cannot_be_tracked_and_bad_input_is_refused():
    arm = ArmParams.paper(2)
    tip = np.array([[1.0, 1.0]])
    r = ideal_tracking(arm, tip, _task(arm, tip, 2.0), dt=1e-3)
    assert not r.ok and "left the bounds" in r.message and math.isnan(r.end_qd)
    assert "cannot be followed" in r.summary()
    yd = _task(arm, tip, 1.0)
    with pytest.raises(ValueError, match="C S is singular"):
        ideal_tracking(arm, [[0.0, 1.0]], yd, dt=1e-3)
    with pytest.raises(ValueError, match="yd"):
        ideal_tracking(arm, tip, yd[:, :2], dt=1e-3)
    with pytest.raises(ValueError, match="dt"):
        ideal_tracking(arm, tip, yd, dt=0.0)
    with pytest.raises(ValueError, match="C"):
        ideal_tracking(arm, [[1.0, 1.0, 1.0]], yd, dt=1e-3)
