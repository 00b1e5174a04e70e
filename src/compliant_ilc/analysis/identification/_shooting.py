"""The multiple-shooting residuals of the fit: segments of the records, their compiled shootings, state fits.

Each record is cut into segments; a segment is simulated open loop from its own initial state
under the recorded input (:func:`_shoot`, the open-loop batch kernel), and its residual is the
simulated minus the measured joint angles at every ``stride``-th sample.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ...model.kernels import PackedArm, pack_batch
from ...model.params import ArmParams
from ...simulate import kernels as _k
from ...simulate._open_loop import run_open_loop
from ...simulate.record import Record

_BLOWN = 10.0  # residual [rad] of a sample after a segment's simulation left its bounds
_QMAX, _QDMAX = 50.0, 500.0  # the bounds [rad, rad/s] beyond which a segment's simulation stops


@dataclass
class _Segment:
    rec: int
    k0: int
    k1: int  # inclusive end sample
    dt: float
    u: np.ndarray
    q: np.ndarray  # the measured angles at the residual's samples (every stride-th)
    stride: int


def _segments(logs: list[Record], segment: float, names: Sequence[str], stride: int = 1) -> list[_Segment]:
    segs = []
    for r, rec in enumerate(logs):
        L = max(int(round(segment / rec.dt)), 2)
        K = rec.steps
        if K < L + 1:
            raise ValueError(
                f"{names[r]}: t spans {K} samples ({rec.t[-1] - rec.t[0]:.3g} s); at least one segment of "
                f"{segment:g} s ({L + 1} samples) is needed"
            )
        starts = list(range(0, K - L, L))
        for j, k0 in enumerate(starts):
            k1 = K - 1 if j == len(starts) - 1 else k0 + L
            u = np.ascontiguousarray(rec.applied[k0 : k1 + 1])  # the input that acted on the joints
            segs.append(_Segment(r, k0, k1, rec.dt, u, rec.q[k0 : k1 + 1 : stride], stride))
    return segs


def _initial_states(logs: list[Record], segs: list[_Segment], skip=()) -> np.ndarray:
    """Segment start states (q, qd) from a Savitzky-Golay fit of the measured angles, shape (S, 2n).

    The records numbered in ``skip`` are not smoothed: their segments' rows are left zero.
    """
    from scipy.signal import savgol_filter  # imported here: scipy.signal takes about a second

    smooth = {}
    for r, rec in enumerate(logs):
        if r in skip:
            continue
        w = min(31, rec.steps - (1 - rec.steps % 2))
        if w < 5:
            qs, qds = rec.q, np.gradient(rec.q, rec.dt, axis=0)
        else:
            qs = savgol_filter(rec.q, w, 3, axis=0)
            qds = savgol_filter(rec.q, w, 3, deriv=1, delta=rec.dt, axis=0)
        smooth[r] = (qs, qds)
    n2 = 2 * logs[0].n
    return np.array(
        [np.r_[smooth[s.rec][0][s.k0], smooth[s.rec][1][s.k0]] if s.rec in smooth else np.zeros(n2) for s in segs]
    )


def _shoot(
    arm: ArmParams, U: np.ndarray, X0: np.ndarray, dt: float, models: PackedArm | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop trials of ``arm`` under ``U`` (B, L, m) from the states ``X0`` (B, 2n), in one compiled batch.

    The trials of :func:`~compliant_ilc.simulate.trial.simulate` without feedback (RK4, the
    input held over each sample, stopped beyond 50 rad or 500 rad/s), run by the open-loop
    kernel (:func:`compliant_ilc.simulate._open_loop.run_open_loop`, numba's threads; the same
    numbers as the closed-loop batch without feedback) without a Python-side call per trial.
    ``models``: one packed model per trial (stacked as
    :func:`~compliant_ilc.model.kernels.pack_batch` stacks them) of arms like ``arm`` (default
    ``arm`` for every trial). Returns the joint angles (B, L, n) and the samples each trial
    completed (B,).
    """
    B, L, m = U.shape
    n = arm.n
    q0 = np.ascontiguousarray(X0[:, :n], dtype=float)
    qd0 = np.ascontiguousarray(X0[:, n:], dtype=float)
    Q = np.zeros((B, L, n))
    last = np.zeros(B, dtype=np.int64)
    stacked = _stacked(arm, B) if models is None else models
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        run_open_loop(stacked, np.ascontiguousarray(U, dtype=float), q0, qd0, dt, _QMAX, _QDMAX, Q, last)
    return Q, last + 1


def _shoot_closed_loop(
    arm: ArmParams, U: np.ndarray, X0: np.ndarray, dt: float, models: PackedArm | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_shoot` by the closed-loop batch without feedback or laboratory: the reference it is held to.

    The trials of :func:`compliant_ilc.simulate.kernels.run_batch` (what the fits ran before the
    open-loop kernel), with its controller, filter and records; the test of the shootings and
    ``benchmarks/bench_identify.py --part shoot`` compare :func:`_shoot` with it. Returns the
    joint angles (B, L, n), the samples each trial completed (B,) and its status (B,).
    """
    from ...simulate import _groups, _lab
    from ...simulate.trial import _outputs, trial_setup

    B, L, m = U.shape
    n = arm.n
    setup = trial_setup(
        arm, L, dt=dt, output="tip", reference=None, feedback=None, q0=None, qd0=None, qmax=_QMAX, qdmax=_QDMAX
    )
    q0, qd0 = np.ascontiguousarray(X0[:, :n], dtype=float), np.ascontiguousarray(X0[:, n:], dtype=float)
    z0 = np.zeros((B, 3, m))
    z0[:, 0], z0[:, 1] = q0 @ setup.C.T, qd0 @ setup.C.T
    w0 = np.stack([_lab.lab_initial(setup.lab_params, q0[b], U[b, 0]) for b in range(B)])
    outs = _outputs((B,), L, n, m, w0.shape[1])
    status, last = np.zeros(B, dtype=np.int64), np.zeros(B, dtype=np.int64)
    zeros = np.zeros((B, L, n)), np.zeros((B, L, m))
    inputs = _groups.trial_inputs(
        q0, qd0, z0, w0, np.ascontiguousarray(U, dtype=float), setup.yd, *zeros, _QMAX, _QDMAX
    )
    stacked = _stacked(arm, B) if models is None else models
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        _k.run_batch(stacked, stacked, setup.law, setup.lab_params, setup.dt, inputs, outs, status, last)
    return outs.q, last + 1, status


_STACKED: list[tuple[ArmParams, int, PackedArm]] = []


def _stacked(arm: ArmParams, B: int) -> PackedArm:
    """B copies of ``arm`` packed and stacked as :func:`~compliant_ilc.model.kernels.pack_batch` stacks arms.

    The last one is kept: a fit for fixed parameters (the segment states alone) shoots one
    model many times.
    """
    hit = _STACKED[0] if _STACKED else None  # one read: another thread may replace it
    if hit is not None and hit[1] == B and hit[0] == arm:
        return hit[2]
    stacked = _members([arm], B)
    _STACKED[:] = [(arm, B, stacked)]
    return stacked


def _residuals(arm: ArmParams, segs: list[_Segment], X0: np.ndarray) -> np.ndarray:
    """Simulated minus measured joint angles over every segment [rad], flattened.

    The segments of one length and sample time run as one batch (:func:`_shoot`).
    """
    return _residuals_many([arm], segs, [X0])[0]


def _residuals_many(arms: list[ArmParams], segs: list[_Segment], states: list[np.ndarray]) -> list[np.ndarray]:
    """:func:`_residuals` of every model ``arms[i]`` from its segment states ``states[i]`` (S, 2n), in one batch.

    The segments of one length and sample time of all the models run as one batch of
    :func:`_shoot` (a finite-difference Jacobian's columns in one call of the kernel).
    """
    groups: dict[tuple[int, float], list[int]] = {}
    for j, s in enumerate(segs):
        groups.setdefault((s.u.shape[0], s.dt), []).append(j)
    out = [[np.empty(0)] * len(segs) for _ in arms]
    X = [np.asarray(x, dtype=float) for x in states]
    for (_, dt), idx in groups.items():
        U = np.stack([segs[j].u for j in idx])
        models = None if len(arms) == 1 else _members(arms, len(idx))
        Q, done = _shoot(arms[0], np.concatenate([U] * len(arms)), np.concatenate([x[idx] for x in X]), dt, models)
        E = _errors([segs[j] for j in idx], Q, done)
        for a in range(len(arms)):
            for b, j in enumerate(idx):
                out[a][j] = E[a * len(idx) + b].ravel()
    return [np.concatenate(o) for o in out]


def _errors(segs: list[_Segment], Q: np.ndarray, done: np.ndarray) -> np.ndarray:
    """Simulated minus measured angles at the residual's samples of the segments ``segs`` (of one
    length; one stride, that of their fit), for each model in turn; ``_BLOWN`` once blown up.

    ``Q`` (B, L, n) holds the trials of every model's segments in order, ``done`` (B,) the samples
    each completed. Returns (B, rows, n).
    """
    stride = segs[0].stride
    ref = np.stack([s.q for s in segs])
    Qs = Q[:, ::stride]
    with np.errstate(all="ignore"):  # the samples after a blow-up hold what the kernel left there
        E = Qs - np.concatenate([ref] * (Q.shape[0] // len(segs)))
    valid = -(-done // stride)  # the residual's samples within the completed ones
    E[np.arange(E.shape[1])[None, :] >= valid[:, None]] = _BLOWN
    E[~np.isfinite(E)] = _BLOWN
    return E


def _members(arms: list[ArmParams], per: int) -> PackedArm:
    """The packed models of ``arms`` stacked, each repeated ``per`` times (read-only, as :func:`_shoot` takes them)."""
    out = [np.ascontiguousarray(np.repeat(a, per, axis=0)) for a in pack_batch(arms)]
    for a in out[:6]:
        a.flags.writeable = False
    return PackedArm._make(out)


def _states_only(arm: ArmParams, segs: list[_Segment], X0: np.ndarray, max_nfev: int) -> tuple[np.ndarray, np.ndarray]:
    """Best segment initial states for a fixed model (one small fit per segment), and each segment's sum of squares."""
    out = np.empty_like(X0)
    sq = np.zeros(len(segs))
    for j, (s, x0) in enumerate(zip(segs, X0, strict=True)):
        shot = _SegmentShot(arm, s)
        sol = least_squares(shot.residual, x0, jac=shot.jacobian, method="trf", max_nfev=max_nfev)
        out[j] = sol.x
        sq[j] = float(sol.fun @ sol.fun)
    return out, sq


class _SegmentShot:
    """One segment's residual as a function of its initial state, and its forward-difference Jacobian.

    The Jacobian takes the steps of scipy's 2-point rule (``least_squares``' default, so the
    fit is the same) and shoots the 2n perturbed states as one batch (:func:`_shoot`) instead
    of one trial after another.
    """

    def __init__(self, arm: ArmParams, seg: _Segment):
        self.arm, self.seg = arm, seg
        self.last: tuple[np.ndarray, np.ndarray] | None = None

    def residual(self, x: np.ndarray) -> np.ndarray:
        f = _residuals(self.arm, [self.seg], x[None, :])
        self.last = (x.copy(), f)
        return f

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        f0 = self.last[1] if self.last is not None and np.array_equal(self.last[0], x) else self.residual(x)
        h = math.sqrt(np.finfo(float).eps) * np.where(x >= 0, 1.0, -1.0) * np.maximum(1.0, np.abs(x))
        Xp = np.repeat(x[None, :], x.size, axis=0)
        Xp[np.diag_indices(x.size)] += h
        dx = np.diag(Xp) - x
        F = _residuals(self.arm, [self.seg] * x.size, Xp).reshape(x.size, -1)
        return ((F - f0) / dx[:, None]).T
