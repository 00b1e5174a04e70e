"""The named groups of arguments of the compiled closed loop (:mod:`.kernels`), and their builders.

numba compiles a named tuple like a plain one, so the kernels read every field by name at no
cost. Each group is built in one function: :func:`law_params` (the controller's law),
:func:`loop_params` (what stays fixed over a trial: models, law, laboratory, sample time; the
laboratory's :class:`._lab.LabParams` comes from :func:`._lab.lab_params`), :func:`trial_inputs`
(a trial's inputs) and :func:`sample_work` (the sample's scratch); the drivers of :mod:`.kernels`
make the per-sample groups (:class:`LoopState`, :class:`SampleInputs`, :class:`SampleOutputs`)
from their workspace. :func:`load_state`, :func:`perturb_state` and :func:`state_component` map
a :class:`LoopState` to the sensitivities' state vector and back.

The compiled functions here are compiled into the drivers of :mod:`.kernels` (an edit here drops
the cached kernels: :func:`compliant_ilc._jit.drop_stale_kernels`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numba as nb
import numpy as np

from .._jit import kernel_options
from ..model.kernels import PackedArm, read_only
from ..system.feedback import Feedback, derivative_filter
from ._lab import LabParams

# leaves inlined by LLVM into the drivers, called only from compiled code (compliant_ilc.model.kernels)
_JIT, _, _LEAF, _ = kernel_options()

FB_NONE = 0
FB_DINV = 1
FB_CONST = 2
MODE_MODEL = 0
MODE_MEASURED = 1


# ---------------------------------------------------------------------------------------------
# the groups


class LawParams(NamedTuple):
    """The controller's law as the closed-loop sample reads it (built by :func:`law_params`)."""

    C: np.ndarray
    """(m, n): the output matrix, y = C q."""
    feedback: int
    """The gain: :data:`FB_NONE` (open loop), :data:`FB_DINV` (scale D^{-1}) or :data:`FB_CONST`."""
    gamma: np.ndarray
    """(m, m): the constant gain (with :data:`FB_CONST`)."""
    scale: float
    """The factor of D^{-1} (with :data:`FB_DINV`)."""
    gains: np.ndarray
    """(3,): Upsilon_0, Upsilon_1, Upsilon_2 of the error."""
    mode: int
    """:data:`MODE_MODEL` (y' exact, y'' implicit) or :data:`MODE_MEASURED` (filtered positions)."""
    Ad: np.ndarray
    """(3, 3): the measured-mode filter's state matrix at the controller's period."""
    Bd: np.ndarray
    """(3,): its input vector."""


class LoopParams(NamedTuple):
    """What stays fixed over a trial: models, law, laboratory, sample time (built by :func:`loop_params`)."""

    plant: PackedArm
    """The packed plant, whose dynamics close the loop."""
    nominal: PackedArm
    """The packed model the law evaluates (D^{-1} at the measured state)."""
    same: bool
    """True when the two models are equal (:func:`same_model`): the plant's factor serves the law."""
    law: LawParams
    """The controller's law."""
    lab: LabParams
    """The laboratory's effects."""
    dt: float
    """Sample time and RK4 step [s]."""


class LoopState(NamedTuple):
    """The state of the loop at one sample."""

    q: np.ndarray
    """(n,): joint angles [rad]."""
    qd: np.ndarray
    """(n,): joint velocities [rad/s]."""
    z: np.ndarray
    """(3, m): the filter's estimate of y, y', y'' from the measurements up to the last sample
    (read in measured mode only)."""
    w: np.ndarray
    """(nw,): the laboratory's memory (:func:`._lab.lab_size`)."""


class SampleInputs(NamedTuple):
    """What one sample is given."""

    qm: np.ndarray
    """(n,): the joint angles as the encoder reads them [rad] (before rounding and delay)."""
    uff: np.ndarray
    """(m,): the feedforward."""
    yd: np.ndarray
    """(3, m): the reference y_d, y_d', y_d'' (in measured mode, the filtered reference)."""
    v: np.ndarray
    """(m,): the input noise."""


class SampleOutputs(NamedTuple):
    """What one sample returns."""

    u: np.ndarray
    """(m,): the applied input."""
    ufb: np.ndarray
    """(m,): its feedback part."""
    qdd: np.ndarray
    """(n,): the accelerations under it [rad/s^2]."""
    ym: np.ndarray
    """(3, m): what the controller used for y, y', y''."""
    qc: np.ndarray
    """(n,): the joint angles the controller measured [rad]."""


class SampleWork(NamedTuple):
    """The scratch of one sample (:func:`sample_work`): blocks whose rows the sample names."""

    n_vectors: np.ndarray
    """(9, n)."""
    n_matrices: np.ndarray
    """(3, n, n)."""
    stages: np.ndarray
    """(2, 3, n): RK4 stage velocities and accelerations."""
    m_vectors: np.ndarray
    """(9, m)."""
    m_matrices: np.ndarray
    """(5, m, m)."""
    command: np.ndarray
    """(m,): the controller's command of the sample when the laboratory shapes the input (see
    :func:`closed_loop_sample`)."""


class TrialInputs(NamedTuple):
    """One trial's inputs (built by :func:`trial_inputs`); a batch's have a leading axis B but ``yd``."""

    q0: np.ndarray
    """(n,): initial joint angles [rad]."""
    qd0: np.ndarray
    """(n,): initial joint velocities [rad/s]."""
    z0: np.ndarray
    """(3, m): initial filter state."""
    w0: np.ndarray
    """(nw,): initial laboratory memory (:func:`._lab.lab_initial`)."""
    uff: np.ndarray
    """(K, m): the feedforward."""
    yd: np.ndarray
    """(K, 3, m): the reference as the controller compares it (filtered in measured mode)."""
    encoder_noise: np.ndarray
    """(K, n): noise added to the joint angles the encoder reads [rad]."""
    input_noise: np.ndarray
    """(K, m): noise added to the applied input."""
    qmax: float
    """The trial stops (status 2) when any ``|q_i|`` exceeds this [rad]."""
    qdmax: float
    """... or any ``|qd_i|`` exceeds this [rad/s]."""


class TrialRecords(NamedTuple):
    """The arrays a trial fills, one row per sample (a batch's have a leading axis B)."""

    q: np.ndarray
    """(K, n): joint angles [rad]."""
    qd: np.ndarray
    """(K, n): joint velocities [rad/s]."""
    qdd: np.ndarray
    """(K, n): joint accelerations [rad/s^2]."""
    y: np.ndarray
    """(K, 3, m): the true output and its derivatives."""
    y_measured: np.ndarray
    """(K, 3, m): what the controller used for them."""
    u: np.ndarray
    """(K, m): the controller's command."""
    u_fb: np.ndarray
    """(K, m): its feedback part."""
    q_measured: np.ndarray
    """(K, n): the angles the controller measured."""
    lab_state: np.ndarray
    """(K, nw): the laboratory's memory before each sample."""
    u_applied: np.ndarray
    """(K, m): the input that acted, the servo's output (equal to ``u`` without a servo, range or
    input noise)."""


class Trajectory(NamedTuple):
    """Recorded states along which the sensitivity drivers evaluate the sample (K samples)."""

    q: np.ndarray
    """(K, n): joint angles [rad]; the measured positions equal them (no noise)."""
    qd: np.ndarray
    """(K, n): joint velocities [rad/s]."""
    z: np.ndarray
    """(K, 3, m): filter states."""
    w: np.ndarray
    """(K, nw): the laboratory's memory."""
    uff: np.ndarray
    """(K, m): the feedforward."""
    yd: np.ndarray
    """(K, 3, m): the reference as the controller compares it."""


class Jacobians(NamedTuple):
    """The linearization of the sampled loop (filled by the linearization driver).

    Without the delay line's shift (``V`` with rows): ``F`` holds the rows and columns of the
    states that are not shifted (:func:`shift_states`: rows ``[0, s0 + n)`` and ``[s1 + n, nx)``,
    columns ``[0, s0)`` and ``[s1, nx)``, in order) and ``V`` the shifted states' single entries,
    row ``j + n`` of column ``j``; the rest of the full ``F`` is zero.
    """

    F: np.ndarray
    """(K - 1, nx, nx): d x_{k+1} / d x_k; without the shift (K - 1, nx - ns, nx - ns)."""
    G: np.ndarray
    """(K - 1, nx, m): d x_{k+1} / d uff_k; without the shift (K - 1, nx, 0)."""
    V: np.ndarray
    """(K - 1, ns): the shifted states' entries ``d x_{j+n} / d x_j``; (0, 0) with the full F."""


class LawRecords(NamedTuple):
    """The feedback law at recorded states (filled by the feedback driver)."""

    u: np.ndarray
    """(K, m): the applied input."""
    u_fb: np.ndarray
    """(K, m): its feedback part."""
    du_fb_dq: np.ndarray
    """(K, m, n) or (0, m, n): d u_fb / d q."""
    status: np.ndarray
    """(K,) int64: 0, or the status code of the sample that failed."""


# ---------------------------------------------------------------------------------------------
# building the groups


@functools.lru_cache(maxsize=64)
def _filter(bandwidth: float, dt: float):
    return derivative_filter(bandwidth, dt)


def law_params(feedback: Feedback | None, C: np.ndarray, dt: float, period: int = 1) -> LawParams:
    """The :class:`LawParams` of ``feedback`` (None: open loop) on the output ``C`` (m, n).

    ``dt``: sample time [s]; ``period``: the controller's period in samples
    (:attr:`._lab.LabParams.period`), at which the measured-mode filter is discretized.
    """
    C = c_float(C)
    m = C.shape[0]
    if feedback is None:
        return LawParams(
            C=C,
            feedback=FB_NONE,
            gamma=np.zeros((m, m)),
            scale=1.0,
            gains=np.zeros(3),
            mode=MODE_MODEL,
            Ad=np.eye(3),
            Bd=np.zeros(3),
        )
    if not isinstance(feedback, Feedback):
        raise ValueError(f"feedback must be a Feedback, got {type(feedback).__name__}")
    measured = feedback.mode == "measured"
    Ad, Bd = _filter(float(feedback.bandwidth), float(dt) * period) if measured else (np.eye(3), np.zeros(3))
    return LawParams(
        C=C,
        feedback=FB_DINV if isinstance(feedback.gamma, str) else FB_CONST,
        gamma=np.ascontiguousarray(feedback.gamma_matrix(m), dtype=float),
        scale=float(feedback.scale),
        gains=np.ascontiguousarray(feedback.gains, dtype=float),
        mode=MODE_MEASURED if measured else MODE_MODEL,
        Ad=Ad,
        Bd=Bd,
    )


@nb.njit(**_JIT)
def same_model(plant, nominal):
    """True when the nominal packed model equals the plant's (the controller knows the plant).

    Compiled: :func:`loop_params` calls it from Python, the batch loop of :mod:`.kernels` per trial.
    The arrays are compared element by element (``np.array_equal`` compiled one implementation
    per array type, 1.1 of the 1.4 s this function took to compile on an empty cache).
    """
    return (
        plant.eq == nominal.eq
        and _same_values(plant.gmu, nominal.gmu)
        and _same_values(plant.damp, nominal.damp)
        and _same_values(plant.coeff, nominal.coeff)
        and _same_values(plant.kappa, nominal.kappa)
        and _same_values(plant.h, nominal.h)
    )


@nb.njit(**_LEAF)
def _same_values(a, b):
    """The arrays have the same shape and the same elements (NaN equals nothing)."""
    if a.shape != b.shape:
        return False
    for x, y in zip(a.flat, b.flat):  # noqa: B905 (numba takes no strict=; the shapes are equal)
        if x != y:
            return False
    return True


def loop_params(plant: PackedArm, nominal: PackedArm, law: LawParams, lab: LabParams, dt: float) -> LoopParams:
    """The :class:`LoopParams` of a trial: packed plant and nominal models
    (:func:`compliant_ilc.model.kernels.pack`), the law (:func:`law_params`), the laboratory
    (:func:`._lab.lab_params`) and the sample time ``dt`` [s]."""
    plant, nominal = read_only(plant), read_only(nominal)
    return LoopParams(plant, nominal, bool(same_model(plant, nominal)), law, lab, float(dt))


def c_float(a) -> np.ndarray:
    """``a`` as a writable C-contiguous float64 array, the one array type the drivers are compiled for."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=np.float64, order="C")


def trial_inputs(q0, qd0, z0, w0, uff, yd, encoder_noise, input_noise, qmax: float, qdmax: float) -> TrialInputs:
    """The :class:`TrialInputs` of one trial (or of a batch, every array but ``yd`` with a leading
    axis B), in the one array type the drivers are compiled for."""
    f = c_float
    return TrialInputs(
        f(q0), f(qd0), f(z0), f(w0), f(uff), f(yd), f(encoder_noise), f(input_noise), float(qmax), float(qdmax)
    )


def sample_work(n, m, count: int | None = None):
    """The :class:`SampleWork` of a sample of n joints and m inputs.

    With ``count``, the scratch of ``count`` samples at once: every block with a leading axis of
    that length (the trials of a batch, each on its own slices).
    """
    lead = () if count is None else (int(count),)
    return SampleWork(
        np.empty(lead + (9, n)),
        np.empty(lead + (3, n, n)),
        np.empty(lead + (2, 3, n)),
        np.zeros(lead + (9, m)),
        np.empty(lead + (5, m, m)),
        np.zeros(lead + (m,)),
    )


# ---------------------------------------------------------------------------------------------
# the state vector of the sensitivities: x = (q, qd, z row by row (measured mode), w)


@nb.njit(**_LEAF)
def load_state(Q, QD, Z, W, k, q, qd, z, w):
    """Sample k of a recorded trajectory into the state arrays ``q``, ``qd`` (n,), ``z`` (3, m), ``w`` (nw,)."""
    for i in range(q.shape[0]):
        q[i] = Q[k, i]
        qd[i] = QD[k, i]
    for a in range(3):
        for r in range(z.shape[1]):
            z[a, r] = Z[k, a, r]
    for i in range(w.shape[0]):
        w[i] = W[k, i]


def shift_states(lab, n, m, nz):
    """The states ``[s0, s1)`` of ``x = (q, qd, z (nz), w)`` that only move one place on per sample.

    The delay line's angles but the oldest ones (the sample copies entry ``j - n`` to ``j``):
    column ``j`` of a sample's Jacobian has its single entry at row ``j + n``. ``s0 == s1``
    without a delay of two or more samples. Plain Python for
    :attr:`.sensitivity.SampledLoop.shift_block`; the linearization's kernel calls its compiled
    copy, :func:`shift_states_leaf`.
    """
    s0 = 2 * n + nz + (m if lab.servo else 0)
    return s0, s0 + (lab.delay - 1) * n if lab.delay > 1 else s0


#: :func:`shift_states` compiled, for the kernels (no Python wrapper: not callable from Python).
shift_states_leaf = nb.njit(**_LEAF)(shift_states)


@nb.njit(**_LEAF)
def perturb_state(q, qd, z, w, nz, j, d):
    """Add ``d`` to component j of the state vector ``x = (q, qd, z row by row (nz), w)``.

    ``nz``: 3 m in measured mode, else 0 (the filter is not part of the state).
    """
    n = q.shape[0]
    m = z.shape[1]
    if j < n:
        q[j] += d
    elif j < 2 * n:
        qd[j - n] += d
    elif j < 2 * n + nz:
        jj = j - 2 * n
        z[jj // m, jj % m] += d
    else:
        w[j - 2 * n - nz] += d


@nb.njit(**_LEAF)
def state_component(qn, qdn, zn, wn, nz, i):
    """Component i of the state vector ``x = (q, qd, z row by row (nz), w)``."""
    n = qn.shape[0]
    m = zn.shape[1]
    if i < n:
        return qn[i]
    if i < 2 * n:
        return qdn[i - n]
    if i < 2 * n + nz:
        ii = i - 2 * n
        return zn[ii // m, ii % m]
    return wn[i - 2 * n - nz]
