"""The refit's shortcuts: batched state Jacobian, given segment states, the stop at round-off, warm starts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

import compliant_ilc as ci
from compliant_ilc.analysis.design.excitation import design_excitation
from compliant_ilc.analysis.identification import _shooting, identify
from compliant_ilc.analysis.identification import fit as fit_mod
from compliant_ilc.ilc.refine import EXACT_RMS, ModelRefiner

PLANT = ci.ArmParams.paper(1)
START = PLANT.replace(damping=(0.2,))


def _record(seed: int = 0, noise: float = 0.0, duration: float = 2.0):
    ex = design_excitation(PLANT, duration=duration, max_angle=0.8, seed=seed)
    return ci.simulate(PLANT, ex.u, dt=1e-3, noise=noise, seed=100 + seed).record


def _segments(rec, arm=START):
    logs = fit_mod.as_logs([rec], arm)
    segs = fit_mod._segments(logs, 0.5, ["record 0"], 5)
    return segs, fit_mod._initial_states(logs, segs)


def test_batched_state_jacobian_matches_a_central_difference():
    """The 2n state columns shot as one batch against a central difference, to 1e-5 of the largest entry."""
    segs, X0 = _segments(_record(noise=1e-3))
    shot = _shooting._SegmentShot(START, segs[1])
    x = X0[1]
    J = shot.jacobian(x)
    h = 1e-6 * np.maximum(1.0, np.abs(x))
    steps = h[:, None] * np.eye(x.size)
    central = np.stack([(shot.residual(x + d) - shot.residual(x - d)) / (2 * d.max()) for d in steps], axis=1)
    assert J.shape == (segs[1].q.size, x.size)
    assert np.max(np.abs(J - central)) < 1e-5 * np.max(np.abs(central))


def test_batched_state_jacobian_keeps_the_fit_to_the_bit():
    """The batched columns are scipy's own 2-point differences: the state fit ends at the same states."""
    segs, X0 = _segments(_record(noise=1e-3))
    for s, x0 in zip(segs, X0, strict=True):
        shot = _shooting._SegmentShot(START, s)
        ours = least_squares(shot.residual, x0, jac=shot.jacobian, method="trf", max_nfev=15)
        scipys = least_squares(shot.residual, x0, method="trf", max_nfev=15)
        np.testing.assert_array_equal(ours.x, scipys.x)


def test_given_states_are_used_as_fitted():
    recs = [_record(0, 1e-3), _record(1, 1e-3)]
    cold = identify(START, recs, max_nfev=5)
    assert [x.shape for x in cold.start_states] == [(4, 2), (4, 2)]
    assert [x.shape for x in cold.states] == [(4, 2), (4, 2)]
    warm = identify(START, recs, max_nfev=5, states=[cold.start_states[0], None])
    assert warm.initial_rms == pytest.approx(cold.initial_rms, rel=1e-12)
    np.testing.assert_allclose(warm.values, cold.values, rtol=1e-9)
    with pytest.raises(ValueError, match=r"states\[0\] must be finite, of shape \(4, 2\)"):
        identify(START, recs, states=[np.zeros((3, 2)), None])
    with pytest.raises(ValueError, match="one entry per record"):
        identify(START, recs, states=[None])


def test_stop_rms_skips_the_joint_fit_of_a_model_that_explains_the_records():
    rec = _record()
    res = identify(PLANT, [rec], stop_rms=EXACT_RMS)
    assert res.nfev == 0 and res.success and "not fitted" in res.message
    assert res.residual_rms == res.initial_rms <= EXACT_RMS
    assert np.all(np.isnan(res.covariance))
    np.testing.assert_array_equal(res.values, res.initial)
    assert identify(PLANT, [rec]).nfev > 0  # the default always fits


def test_refiner_fits_only_the_new_records_states_and_checkpoints_them(monkeypatch):
    rf = ModelRefiner(START, records=2)
    rf.add(_record(0))
    assert rf.refit(1) is True
    fitted: list[int] = []
    real = fit_mod._states_only

    def counting(arm, segs, X0, max_nfev):
        fitted.append(len(segs))
        return real(arm, segs, X0, max_nfev)

    monkeypatch.setattr(fit_mod, "_states_only", counting)
    rf.add(_record(1))
    rf.refit(2)
    assert fitted == [4]  # the second record's segments only; the first's came from the last fit
    assert rf.estimates[-1]["previous_rms"] < 1e-6  # the refined model explains the first record
    scalars, arrays = rf.state()
    assert {"states0", "states1"} <= set(arrays)
    back = ModelRefiner(START, records=2)
    back.restore(scalars, arrays)
    assert [x.shape for x in back._states] == [(4, 2), (4, 2)]
    del arrays["states1"]  # a checkpoint without them: those states are fitted again
    back.restore(scalars, arrays)
    assert back._states[1] is None and math.isfinite(back.estimates[-1]["residual_rms"])


def _one_segment_error(s, Q, done):
    """One segment's simulated minus measured angles at its residual's samples, one at a time."""
    e = np.full(s.q.shape, _shooting._BLOWN)
    qs = Q[: done : s.stride]
    k = qs.shape[0]
    e[:k] = qs - s.q[:k]
    e[~np.isfinite(e)] = _shooting._BLOWN
    return e.ravel()


def test_the_residuals_of_a_batch_are_each_segments_own_differences():
    """The residuals of several models' segments in one pass equal one segment and model at a time,
    bit for bit, a blown-up trial (its samples after the blow-up, and non-finite ones) included."""
    segs, X0 = _segments(_record())
    same = [s for s in segs if s.u.shape[0] == segs[0].u.shape[0]]
    assert len(same) >= 3
    models = [START, START.replace(masses=(0.9,)), START.replace(damping=(0.05,))]
    Q, done = _shooting._shoot(
        START,
        np.concatenate([np.stack([s.u for s in same])] * 3),
        np.concatenate([X0[: len(same)]] * 3),
        same[0].dt,
        _shooting._members(models, len(same)),
    )
    done = done.copy()
    done[1] = 7  # stopped after 7 samples: the rest of its residual is "blown"
    Q[2, 5] = np.nan  # a non-finite angle
    E = _shooting._errors(same, Q, done)
    for b in range(Q.shape[0]):
        one = _one_segment_error(same[b % len(same)], Q[b], done[b])
        assert E[b].ravel().tobytes() == one.tobytes()
    assert np.all(E[1, 2:] == _shooting._BLOWN) and np.all(E[1, :2] != _shooting._BLOWN)
    assert np.all(E[2, 1] == _shooting._BLOWN)  # sample 5 is the second of the stride of 5
    # and the fit's residuals, which take that pass, are those of each model alone
    many = _shooting._residuals_many(models, same, [X0[: len(same)]] * 3)
    for a, arm in enumerate(models):
        assert many[a].tobytes() == _shooting._residuals(arm, same, X0[: len(same)]).tobytes()
