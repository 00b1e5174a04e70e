"""Closed-loop trials: fixed-step RK4 with the input held over each sample."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import finite_float
from ..control.feedback import Feedback, derivative_filter
from ..control.output import output_matrix
from ..model.kernels import pack, pack_batch
from ..model.params import ArmParams
from . import kernels as _k


@dataclass(frozen=True)
class Trial:
    """One simulated (or recorded) trial. Time runs along axis 0; K samples t_k = k dt.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Sample times [s].
    q, qd, qdd : ndarray, shape (K, n)
        Joint angles [rad], velocities [rad/s] and accelerations [rad/s^2] of the plant.
    y : ndarray, shape (K, 3, m)
        True output y = C q and its first two derivatives [rad, rad/s, rad/s^2].
    y_measured : ndarray, shape (K, 3, m)
        What the controller saw: noisy y, and y', y'' exact ("model" mode) or filtered
        estimates ("measured" mode).
    u : ndarray, shape (K, m)
        Applied input (N m for torque input, rad for motor-equilibrium input); u[k] acts on
        [t_k, t_k+1).
    u_fb : ndarray, shape (K, m)
        Feedback part of ``u``; ``u - u_fb`` is the feedforward.
    status : str
        ``"ok"`` or a short code (``"nonfinite"``, ``"blowup"``, ``"singular"``, ``"mass"``,
        ``"loop"``) when the trial was stopped early.
    message : str
        Human-readable reason when ``status != "ok"``.
    steps : int
        Number of valid samples (== K when ``status == "ok"``); arrays are truncated to it.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    y: np.ndarray
    y_measured: np.ndarray
    u: np.ndarray
    u_fb: np.ndarray
    status: str = "ok"
    message: str = ""
    meta: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        """True when the trial ran to the end."""
        return self.status == "ok"

    @property
    def steps(self) -> int:
        return self.t.shape[0]

    @property
    def u_ff(self) -> np.ndarray:
        """Feedforward part of the input, shape (K, m)."""
        return self.u - self.u_fb

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else float("nan")


_STATUS = {0: "ok", 1: "nonfinite", 2: "blowup", 3: "singular", 4: "mass", 5: "loop"}


def time_grid(duration: float, dt: float) -> np.ndarray:
    """Sample times 0, dt, ..., duration (K = duration/dt + 1 samples); duration must be a multiple of dt."""
    duration = finite_float("duration", duration, positive=True)
    dt = finite_float("dt", dt, positive=True)
    steps = duration / dt
    k = int(round(steps))
    if k < 1 or abs(steps - k) > 1e-6 * max(1.0, steps):
        raise ValueError(f"duration {duration!r} s must be a positive multiple of dt={dt!r} s")
    return np.arange(k + 1) * dt


def _prepare(plant, *, uff, dt, output, reference, feedback, nominal, q0, qd0, qmax, qdmax):
    if not isinstance(plant, ArmParams):
        raise ValueError(f"plant must be an ArmParams, got {type(plant).__name__}")
    dt = finite_float("dt", dt, positive=True)
    C = np.ascontiguousarray(output_matrix(plant, output))
    uff = np.asarray(uff, dtype=float)
    if uff.ndim == 1 and plant.m == 1:
        uff = uff[:, None]
    if uff.ndim != 2 or uff.shape[1] != plant.m or uff.shape[0] < 2:
        raise ValueError(f"uff must have shape (K, {plant.m}) with K >= 2, got {np.shape(uff)}")
    if not np.all(np.isfinite(uff)):
        raise ValueError("uff contains non-finite values")
    K = uff.shape[0]
    t = np.arange(K) * dt
    if reference is None:
        yd = np.zeros((K, 3, plant.m))
        if feedback is not None:
            raise ValueError("a feedback needs a reference")
    elif callable(reference):
        yd = np.asarray(reference(t, 2), dtype=float)
    else:
        yd = np.asarray(reference, dtype=float)
    if yd.shape != (K, 3, plant.m):
        raise ValueError(f"reference must give shape ({K}, 3, {plant.m}), got {yd.shape}")
    nominal = plant if nominal is None else nominal
    if not isinstance(nominal, ArmParams) or nominal.n != plant.n or nominal.actuated != plant.actuated:
        raise ValueError("nominal must be an ArmParams with the same joints and actuation as the plant")
    if nominal.input != plant.input:
        raise ValueError(f"nominal input kind {nominal.input!r} differs from the plant's {plant.input!r}")
    q0 = np.zeros(plant.n) if q0 is None else np.asarray(q0, dtype=float).copy()
    qd0 = np.zeros(plant.n) if qd0 is None else np.asarray(qd0, dtype=float).copy()
    if q0.shape != (plant.n,) or qd0.shape != (plant.n,):
        raise ValueError(f"q0 and qd0 must have shape ({plant.n},)")
    if feedback is None:
        fb_mode, gconst, scale, ups, meas = _k.FB_NONE, np.zeros((plant.m, plant.m)), 1.0, np.zeros(3), 0
        Ad, Bd = np.eye(3), np.zeros(3)
    else:
        if not isinstance(feedback, Feedback):
            raise ValueError(f"feedback must be a Feedback, got {type(feedback).__name__}")
        fb_mode = _k.FB_DINV if isinstance(feedback.gamma, str) else _k.FB_CONST
        gconst = feedback.gamma_matrix(plant.m)
        scale = feedback.scale
        ups = np.asarray(feedback.gains, dtype=float)
        meas = _k.MODE_MEASURED if feedback.mode == "measured" else _k.MODE_MODEL
        Ad, Bd = derivative_filter(feedback.bandwidth, dt)
    z0 = np.zeros((3, plant.m))
    z0[0] = C @ q0
    z0[1] = C @ qd0
    yd_fb = yd
    if meas == _k.MODE_MEASURED:
        # The controller compares filtered measurements with the reference passed through the
        # same causal filter (same delay), so the feedback acts on the filtered error F(y_d - y)
        # and vanishes when the output tracks; comparing a lagged estimate with the raw
        # reference would leave a bias that the learning update accumulates trial after trial.
        yd_fb = filtered_reference(yd, Ad, Bd, z0)
    return dict(C=C, uff=np.ascontiguousarray(uff), t=t, yd=np.ascontiguousarray(yd_fb), yd_true=yd,
                nominal=nominal,
                q0=q0, qd0=qd0, fb_mode=fb_mode, gconst=np.ascontiguousarray(gconst), scale=float(scale),
                ups=ups, meas=meas, Ad=Ad, Bd=Bd, z0=z0, dt=dt,
                qmax=finite_float("qmax", qmax, positive=True), qdmax=finite_float("qdmax", qdmax, positive=True))


def filtered_reference(yd: np.ndarray, Ad: np.ndarray, Bd: np.ndarray, z0: np.ndarray) -> np.ndarray:
    """The reference as the measured-mode filter sees it: shape (K, 3, m), one sample of delay.

    Row k holds the filter state after the samples 0..k-1 of ``yd[:, 0]``, starting from ``z0`` (3, m).
    """
    K, _, m = yd.shape
    out = np.empty((K, 3, m))
    z = z0.copy()
    for k in range(K):
        out[k] = z
        z = Ad @ z + Bd[:, None] * yd[k, 0][None, :]
    return out


def _noise(rng, noise, K, n):
    noise = finite_float("noise", noise, nonnegative=True)
    if noise == 0.0:
        return np.zeros((K, n))
    return noise * rng.standard_normal((K, n))


def _wrap(t, Q, QD, QDD, Y, YM, U, UFB, status, last, meta):
    s = int(status)
    n_ok = int(last) + 1
    code = _STATUS.get(s, "error")
    msg = "" if s == 0 else f"stopped at t = {t[max(n_ok - 1, 0)]:.3f} s: {_k.STATUS_MESSAGES.get(s, 'error')}"
    return Trial(t=t[:n_ok].copy(), q=Q[:n_ok].copy(), qd=QD[:n_ok].copy(), qdd=QDD[:n_ok].copy(),
                 y=Y[:n_ok].copy(), y_measured=YM[:n_ok].copy(), u=U[:n_ok].copy(), u_fb=UFB[:n_ok].copy(),
                 status=code, message=msg, meta=meta)


def simulate(plant: ArmParams, uff, *, dt: float = 1e-3, output="tip", reference=None,
             feedback: Feedback | None = None, nominal: ArmParams | None = None, noise: float = 0.0,
             seed: int | np.random.Generator | None = 0, q0=None, qd0=None,
             qmax: float = 100.0, qdmax: float = 1000.0) -> Trial:
    """Simulate one trial of ``plant`` under feedforward ``uff`` plus an optional output feedback.

    Parameters
    ----------
    plant : ArmParams
        The simulated arm.
    uff : array_like, shape (K, m)
        Feedforward input at every sample (held over [t_k, t_k+1)); K - 1 RK4 steps are taken.
    dt : float
        Sample time and RK4 step [s].
    output : "tip" or array_like
        Output weights (see :func:`~compliant_ilc.control.output.output_matrix`).
    reference : callable or array_like (K, 3, m), optional
        y_d and derivatives; required with a feedback.
    feedback : Feedback, optional
        In-trial feedback (eq. 7); ``None`` runs open loop.
    nominal : ArmParams, optional
        The controller's model for ``Gamma = D^{-1}``; defaults to the plant.
    noise : float
        Standard deviation [rad] of Gaussian noise on each measured joint position.
    seed : int or numpy.random.Generator
        Seed of the noise (``numpy.random.default_rng``).
    q0, qd0 : array_like, shape (n,), optional
        Initial state (default hanging at rest).
    qmax, qdmax : float
        A trial stops with status ``"blowup"`` when any |q_i| [rad] or |qd_i| [rad/s] exceeds these.

    Returns
    -------
    Trial
    """
    c = _prepare(plant, uff=uff, dt=dt, output=output, reference=reference, feedback=feedback, nominal=nominal,
                 q0=q0, qd0=qd0, qmax=qmax, qdmax=qdmax)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    K, n, m = c["uff"].shape[0], plant.n, plant.m
    W = _noise(rng, noise, K, n)
    Q, QD, QDD = np.zeros((K, n)), np.zeros((K, n)), np.zeros((K, n))
    Y, YM = np.zeros((K, 3, m)), np.zeros((K, 3, m))
    U, UFB = np.zeros((K, m)), np.zeros((K, m))
    status, last = _k.run_trial(*pack(plant), *pack(c["nominal"]), c["C"], c["q0"], c["qd0"], c["dt"], c["uff"],
                                c["yd"], c["fb_mode"], c["gconst"], c["scale"], c["ups"], c["meas"], W,
                                c["Ad"], c["Bd"], c["z0"], c["qmax"], c["qdmax"], Q, QD, QDD, Y, YM, U, UFB)
    return _wrap(c["t"], Q, QD, QDD, Y, YM, U, UFB, status, last,
                 meta=dict(C=c["C"], yd=c["yd_true"], noise=W))


def simulate_batch(plants, uff, *, dt: float = 1e-3, output="tip", reference=None,
                   feedback: Feedback | None = None, nominals=None, noise: float = 0.0,
                   seed: int | None = 0, q0=None, qd0=None, qmax: float = 100.0,
                   qdmax: float = 1000.0) -> list[Trial]:
    """Simulate B independent trials in parallel (numba threads); equals a loop of :func:`simulate`.

    Parameters
    ----------
    plants : sequence of ArmParams, length B
        Arms of equal n and actuation.
    uff : array_like, shape (K, m) or (B, K, m)
        Feedforward, shared or per plant.
    nominals : sequence of ArmParams, optional
        One nominal model per plant (default: each plant itself).
    seed : int
        Trial b draws its noise from ``default_rng(seed).spawn(B)[b]``, so it equals
        ``simulate(..., seed=numpy.random.default_rng(seed).spawn(B)[b])``.

    Other parameters are as in :func:`simulate` (shared by all trials).

    Returns
    -------
    list of Trial, length B
    """
    plants = list(plants)
    if not plants:
        raise ValueError("plants must not be empty")
    B = len(plants)
    nominals = plants if nominals is None else list(nominals)
    if len(nominals) != B:
        raise ValueError(f"nominals must have {B} entries, got {len(nominals)}")
    uff = np.asarray(uff, dtype=float)
    if uff.ndim == 2 or (uff.ndim == 1):
        uff = np.broadcast_to(uff if uff.ndim == 2 else uff[:, None], (B,) + (uff.shape if uff.ndim == 2
                                                                             else (uff.shape[0], 1)))
    if uff.ndim != 3 or uff.shape[0] != B:
        raise ValueError(f"uff must have shape (K, m) or ({B}, K, m), got {np.shape(uff)}")
    preps = [_prepare(p, uff=uff[b], dt=dt, output=output, reference=reference, feedback=feedback,
                      nominal=nominals[b], q0=q0, qd0=qd0, qmax=qmax, qdmax=qdmax) for b, p in enumerate(plants)]
    c0 = preps[0]
    n, m, K = plants[0].n, plants[0].m, c0["uff"].shape[0]
    if any(p.n != n or p.actuated != plants[0].actuated for p in plants):
        raise ValueError("all plants in a batch must have the same joints and actuation")
    rngs = np.random.default_rng(seed).spawn(B)
    W = np.stack([_noise(r, noise, K, n) for r in rngs])
    Q, QD, QDD = np.zeros((B, K, n)), np.zeros((B, K, n)), np.zeros((B, K, n))
    Y, YM = np.zeros((B, K, 3, m)), np.zeros((B, K, 3, m))
    U, UFB = np.zeros((B, K, m)), np.zeros((B, K, m))
    status = np.zeros(B, dtype=np.int64)
    last = np.zeros(B, dtype=np.int64)
    pp = pack_batch(plants)
    pn = pack_batch([c["nominal"] for c in preps])
    stack = lambda key: np.ascontiguousarray(np.stack([c[key] for c in preps]))  # noqa: E731
    _k.run_batch(*pp, *pn, c0["C"], stack("q0"), stack("qd0"), c0["dt"], stack("uff"), c0["yd"], c0["fb_mode"],
                 stack("gconst"), c0["scale"], c0["ups"], c0["meas"], W, c0["Ad"], c0["Bd"], stack("z0"),
                 c0["qmax"], c0["qdmax"], Q, QD, QDD, Y, YM, U, UFB, status, last)
    return [_wrap(c0["t"], Q[b], QD[b], QDD[b], Y[b], YM[b], U[b], UFB[b], status[b], last[b],
                  meta=dict(C=c0["C"], yd=c0["yd_true"], noise=W[b])) for b in range(B)]
