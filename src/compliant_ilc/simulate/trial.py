"""Closed-loop trials: fixed-step RK4 with the input held over each sample."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numba as nb
import numpy as np

from .. import plots
from .._checks import finite_float, real_array
from .._jit import cache_kernels
from ..model.kernels import PackedArm, pack, pack_batch
from ..model.params import ArmParams
from ..system.feedback import Feedback
from ..system.lab import Lab, as_lab
from ..system.output import output_matrix
from . import _groups as _g
from . import _lab
from . import kernels as _k
from .record import Record

if TYPE_CHECKING:
    from matplotlib.figure import Figure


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
        The controller's command (N m for torque input, rad for motor-equilibrium input):
        feedforward plus the commanded feedback, after the zero-order hold, before the
        laboratory's servo, range and input noise; u[k] is sent on [t_k, t_k+1). Running ``u``
        as the feedforward with the feedback off sends the same command again.
    u_fb : ndarray, shape (K, m)
        Feedback part of ``u``; ``u - u_fb`` is the feedforward.
    status : str
        ``"ok"`` or a short code (``"nonfinite"``, ``"blowup"``, ``"singular"``, ``"mass"``,
        ``"loop"``; see :data:`~compliant_ilc.simulate.record.STATUSES`) when the trial was
        stopped early.
    message : str
        Human-readable reason when ``status != "ok"``.
    q_measured : ndarray, shape (K, n)
        The joint angles the controller measured: ``q`` plus the encoder noise (``q`` itself
        without noise).
    velocities_measured : bool
        True when the controller measured the joint velocities (``"model"`` feedback mode and
        open loop), False when it estimated them from positions (``"measured"`` mode).
    lab_state : ndarray, shape (K, nw) or None
        With a laboratory (``lab=``), its memory before each sample: servo positions, the delay
        line, the held command and the tick counter (``compliant_ilc.simulate._lab``).
    u_applied : ndarray, shape (K, m) or None
        The input that acted on the arm, when it differs from ``u``: the servo's output, in
        range, with the input noise (``compliant_ilc.system.lab``). None when it equals
        ``u`` (always without a laboratory); :attr:`applied` gives either.

    The simulation knows the true state; what a learner may use is :attr:`record`.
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
    q_measured: np.ndarray | None = field(default=None, repr=False)
    velocities_measured: bool = True
    lab_state: np.ndarray | None = field(default=None, repr=False)
    u_applied: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.q_measured is None:
            object.__setattr__(self, "q_measured", self.q)

    @property
    def record(self) -> Record:
        """What the controller measured in this trial, the only part a learner reads."""
        q = self.q if self.q_measured is None else self.q_measured  # set in __post_init__
        return Record(
            t=self.t,
            q=q,
            u=self.u,
            u_fb=self.u_fb,
            y=self.y_measured,
            qd=self.qd if self.velocities_measured else None,
            status=self.status,
            message=self.message,
            u_applied=self.u_applied,
        )

    @property
    def ok(self) -> bool:
        """True when the trial ran to the end."""
        return self.status == "ok"

    @property
    def steps(self) -> int:
        """Number of samples K."""
        return self.t.shape[0]

    @property
    def u_ff(self) -> np.ndarray:
        """Feedforward part of the input, shape (K, m)."""
        return self.u - self.u_fb

    @property
    def applied(self) -> np.ndarray:
        """The input that acted on the arm, shape (K, m): ``u_applied``, or ``u`` when None."""
        return self.u if self.u_applied is None else self.u_applied

    @property
    def dt(self) -> float:
        """Sample time [s] (NaN with a single sample)."""
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else float("nan")

    def summary(self) -> str:
        """One line: samples, duration, status, final state."""
        s = f"Trial: {self.steps} samples over {self.t[-1]:.3f} s, status {self.status}" + (
            f" ({self.message})" if self.message else ""
        )
        return s + f"; final q = {np.array2string(self.q[-1], precision=4)} rad"

    def to_dict(self) -> dict:
        """JSON-ready summary (sizes, status, final state and input range; not the arrays)."""
        return dict(
            samples=int(self.steps),
            duration=float(self.t[-1]),
            status=self.status,
            message=self.message,
            final_q=[float(x) for x in self.q[-1]],
            final_qd=[float(x) for x in self.qd[-1]],
            max_u=float(np.max(np.abs(self.u))),
            max_u_fb=float(np.max(np.abs(self.u_fb))),
            max_u_applied=float(np.max(np.abs(self.applied))),
        )

    def plot(self, **kw) -> Figure:
        """Joint angles and input over time (:func:`compliant_ilc.plots.plot_record`); returns the figure."""
        return plots.plot_record(self, **kw)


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


def _check_plant(plant):
    if not isinstance(plant, ArmParams):
        raise ValueError(f"plant must be an ArmParams, got {type(plant).__name__}")


def _check_uff(uff, m):
    """``uff`` as a C-contiguous float array (K, m), K >= 2, finite; shape (K,) when m == 1."""
    if np.iscomplexobj(uff):
        raise ValueError("uff must be real, got complex values")
    uff = np.asarray(uff, dtype=float)
    if uff.ndim == 1 and m == 1:
        uff = uff[:, None]
    if uff.ndim != 2 or uff.shape[1] != m or uff.shape[0] < 2:
        raise ValueError(f"uff must have shape (K, {m}) with K >= 2, got {np.shape(uff)}")
    if not np.all(np.isfinite(uff)):
        raise ValueError("uff contains non-finite values")
    return np.ascontiguousarray(uff)


def _check_nominal(plant, nominal):
    nominal = plant if nominal is None else nominal
    if not isinstance(nominal, ArmParams) or nominal.n != plant.n or nominal.actuated != plant.actuated:
        raise ValueError("nominal must be an ArmParams with the same joints and actuation as the plant")
    if nominal.input != plant.input:
        raise ValueError(f"nominal input kind {nominal.input!r} differs from the plant's {plant.input!r}")
    return nominal


def law_model(feedback, nominal: ArmParams) -> ArmParams:
    """The model the in-trial law evaluates: the feedback's own (:attr:`Feedback.model`) or the nominal."""
    return nominal if feedback is None else feedback.law_model(nominal)


class TrialSetup(NamedTuple):
    """Everything of a trial that depends on the plant only through n and m (shared by a batch).

    Built only by :func:`trial_setup`; what the compiled loop reads of it goes into
    :func:`._groups.loop_params` and :func:`._groups.trial_inputs`.
    """

    t: np.ndarray
    """(K,): sample times [s]."""
    yd: np.ndarray
    """(K, 3, m): the reference as the controller compares it (filtered in measured mode)."""
    yd_true: np.ndarray
    """(K, 3, m): the reference y_d, y_d', y_d''."""
    q0: np.ndarray
    """(n,): initial joint angles [rad]."""
    qd0: np.ndarray
    """(n,): initial joint velocities [rad/s]."""
    z0: np.ndarray
    """(3, m): the filter's initial state (the output and its velocity at the initial state)."""
    dt: float
    """Sample time [s]."""
    measured: bool
    """The feedback estimates the output's derivatives from the positions (measured mode)."""
    qmax: float
    """State bound on ``|q_i|`` [rad]."""
    qdmax: float
    """State bound on ``|qd_i|`` [rad/s]."""
    lab: Lab | None
    """The laboratory (None: ideal)."""
    lab_params: _lab.LabParams
    """The laboratory as the compiled sample reads it."""
    law: _g.LawParams
    """The controller's law, with the output matrix."""

    @property
    def C(self) -> np.ndarray:
        """The output matrix (m, n)."""
        return self.law.C


def trial_setup(plant, K, *, dt, output, reference, feedback, q0, qd0, qmax, qdmax, lab=None) -> TrialSetup:
    """The checked :class:`TrialSetup` of K samples (see :func:`simulate` for the parameters)."""
    dt = finite_float("dt", dt, positive=True)
    lab = as_lab(lab)
    lab_params = _lab.lab_params(lab, plant, dt)
    C = np.ascontiguousarray(output_matrix(plant, output))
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
    q0 = np.zeros(plant.n) if q0 is None else real_array("q0", q0, shape=(plant.n,))
    qd0 = np.zeros(plant.n) if qd0 is None else real_array("qd0", qd0, shape=(plant.n,))
    law = _g.law_params(feedback, C, dt, lab_params.period)
    measured = feedback is not None and feedback.mode == "measured"
    z0 = np.zeros((3, plant.m))
    z0[0] = C @ q0
    z0[1] = C @ qd0
    yd_fb = yd
    if measured:
        # The controller compares filtered measurements with the reference passed through the
        # same causal filter (same delay), so the feedback acts on the filtered error F(y_d - y)
        # and vanishes when the output tracks; comparing a lagged estimate with the raw
        # reference would leave a bias that the learning update accumulates trial after trial.
        yd_fb = filtered_reference(yd, law.Ad, law.Bd, z0, lab_params.period)
    return TrialSetup(
        t=t,
        yd=np.ascontiguousarray(yd_fb),
        yd_true=yd,
        q0=q0,
        qd0=qd0,
        z0=z0,
        dt=dt,
        measured=measured,
        qmax=finite_float("qmax", qmax, positive=True),
        qdmax=finite_float("qdmax", qdmax, positive=True),
        lab=lab,
        lab_params=lab_params,
        law=law,
    )


def filtered_reference(yd: np.ndarray, Ad: np.ndarray, Bd: np.ndarray, z0: np.ndarray, period: int = 1) -> np.ndarray:
    """The reference as the measured-mode filter sees it: shape (K, 3, m), one sample of delay.

    Row k holds the filter state after the samples 0..k-1 of ``yd[:, 0]``, starting from ``z0`` (3, m),
    the filter running every ``period`` samples (the controller's ticks). The arithmetic is that
    of the filter in the trial loop (:func:`_filter_reference`).
    """
    yd = np.ascontiguousarray(yd, dtype=float)
    out = np.empty(yd.shape)
    _filter_reference(
        yd,
        np.ascontiguousarray(Ad, dtype=float),
        np.ascontiguousarray(Bd, dtype=float),
        np.ascontiguousarray(z0, dtype=float),
        out,
        int(period),
    )
    return out


@nb.njit(cache=cache_kernels(), nogil=True, error_model="numpy")
def _filter_reference(yd, Ad, Bd, z0, out, period):
    """The reference through the measured-mode filter: ``out`` (K, 3, m) from ``yd`` (K, 3, m).

    Row k is the filter state after the samples 0..k-1 of ``yd[:, 0]``, from ``z0`` (3, m);
    ``z <- Ad z + Bd y`` with the arithmetic of the filter update in :func:`.kernels.closed_loop_sample`,
    so that an output equal to the reference gives a filtered error of exactly zero. The
    filter runs at the controller's ticks, every ``period`` samples.
    """
    K = yd.shape[0]
    m = yd.shape[2]
    z = z0.copy()
    zn = np.empty(3)
    for k in range(K):
        for r in range(m):
            for i in range(3):
                out[k, i, r] = z[i, r]
            if k % period != 0:
                continue
            for i in range(3):
                v = Bd[i] * yd[k, 0, r]
                for j in range(3):
                    v += Ad[i, j] * z[j, r]
                zn[i] = v
            for i in range(3):
                z[i, r] = zn[i]


def _rng(seed, noise):
    """The noise generator; none is made for noise-free trials unless ``seed`` needs checking."""
    if isinstance(seed, np.random.Generator):
        return seed
    plain = seed is None or (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0)
    if noise == 0.0 and plain:
        return None  # default_rng would accept this seed, and no number is drawn
    if not plain and not isinstance(seed, (np.random.SeedSequence, np.random.BitGenerator)):
        raise ValueError(f"seed must be a non-negative integer, a numpy Generator or None, got {seed!r}")
    return np.random.default_rng(seed)


def _noise(rng, noise, K, n):
    noise = finite_float("noise", noise, nonnegative=True)
    if noise == 0.0:
        return np.zeros((K, n))
    return noise * rng.standard_normal((K, n))


def _outputs(lead, K, n, m, nw=0) -> _g.TrialRecords:
    """Uninitialized records of ``lead`` trials of K samples (:class:`._groups.TrialRecords`).

    The loop writes every valid sample, and the rest is cut off by :func:`_wrap`.
    """
    e = np.empty
    return _g.TrialRecords(
        q=e(lead + (K, n)),
        qd=e(lead + (K, n)),
        qdd=e(lead + (K, n)),
        y=e(lead + (K, 3, m)),
        y_measured=e(lead + (K, 3, m)),
        u=e(lead + (K, m)),
        u_fb=e(lead + (K, m)),
        q_measured=e(lead + (K, n)),
        lab_state=e(lead + (K, nw)),
        u_applied=e(lead + (K, m)),
    )


def _lab_noise(rng, lab: Lab | None, K, m):
    """The input noise (K, m) of a laboratory (zeros without one), drawn after the encoder noise."""
    if lab is None or lab.input_noise == 0.0:
        return np.zeros((K, m))
    return lab.input_noise * rng.standard_normal((K, m))


def _total_noise(noise, lab: Lab | None) -> float:
    """The encoder noise [rad]: the trial's ``noise`` and the laboratory's in quadrature."""
    noise = finite_float("noise", noise, nonnegative=True)
    return noise if lab is None or lab.encoder_noise == 0.0 else float(np.hypot(noise, lab.encoder_noise))


def _wrap(t, rec: _g.TrialRecords, status, last, noise, velocities, lab) -> Trial:
    """The :class:`Trial` of a finished run; the arrays are the caller's own, not copied, when it completed.

    Without a laboratory the measured angles are ``rec.q + noise`` (``rec.q_measured`` unused),
    with one ``rec.q_measured``; the applied input is kept when it differs from the command.
    """
    Q, UA, U = rec.q, rec.u_applied, rec.u
    s = int(status)
    n_ok = int(last) + 1
    ua = None if lab is None or np.array_equal(UA[:n_ok], U[:n_ok]) else UA
    code = _STATUS.get(s, "error")
    msg = "" if s == 0 else f"stopped at t = {t[max(n_ok - 1, 0)]:.3f} s: {_k.STATUS_MESSAGES.get(s, 'error')}"
    if n_ok == t.shape[0]:
        qm = rec.q_measured if lab is not None else Q if noise is None else Q + noise
        return Trial(
            t=t,
            q=Q,
            qd=rec.qd,
            qdd=rec.qdd,
            y=rec.y,
            y_measured=rec.y_measured,
            u=U,
            u_fb=rec.u_fb,
            status=code,
            message=msg,
            q_measured=qm,
            velocities_measured=velocities,
            lab_state=rec.lab_state if lab is not None else None,
            u_applied=ua,
        )
    # stopped early: copies, so that the unused rest of the records is freed
    q = Q[:n_ok].copy()
    return Trial(
        t=t[:n_ok].copy(),
        q=q,
        qd=rec.qd[:n_ok].copy(),
        qdd=rec.qdd[:n_ok].copy(),
        y=rec.y[:n_ok].copy(),
        y_measured=rec.y_measured[:n_ok].copy(),
        u=U[:n_ok].copy(),
        u_fb=rec.u_fb[:n_ok].copy(),
        status=code,
        message=msg,
        q_measured=rec.q_measured[:n_ok].copy() if lab is not None else q if noise is None else q + noise[:n_ok],
        velocities_measured=velocities,
        lab_state=rec.lab_state[:n_ok].copy() if lab is not None else None,
        u_applied=None if ua is None else ua[:n_ok].copy(),
    )


def simulate(
    plant: ArmParams,
    uff,
    *,
    dt: float = 1e-3,
    output="tip",
    reference=None,
    feedback: Feedback | None = None,
    nominal: ArmParams | None = None,
    noise: float = 0.0,
    seed: int | np.random.Generator | None = 0,
    q0=None,
    qd0=None,
    qmax: float = 100.0,
    qdmax: float = 1000.0,
    lab: Lab | str | None = None,
) -> Trial:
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
        Output weights (see :func:`~compliant_ilc.system.output.output_matrix`).
    reference : callable or array_like (K, 3, m), optional
        y_d and derivatives; required with a feedback.
    feedback : Feedback, optional
        In-trial feedback (eq. 7); ``None`` runs open loop.
    nominal : ArmParams, optional
        The controller's model for ``Gamma = D^{-1}``; defaults to the plant. Gamma_fb = D^{-1}
        at the measured state and the feedforward input ``uff[k]`` (for a motor-equilibrium
        input D depends on the input; see ``kernels``).
    noise : float
        Standard deviation [rad] of Gaussian noise on each measured joint position.
    seed : int or numpy.random.Generator
        Seed of the noise (``numpy.random.default_rng``).
    q0, qd0 : array_like, shape (n,), optional
        Initial state (default hanging at rest).
    qmax, qdmax : float
        A trial stops with status ``"blowup"`` when any ``|q_i|`` [rad] or ``|qd_i|`` [rad/s] exceeds these.
    lab : Lab or {"ideal", "testbed"}, optional
        Laboratory effects (:class:`~compliant_ilc.system.lab.Lab`): servo, input range, delay,
        encoder rounding and noise, friction, controller period, input noise. ``None`` (the
        default) and ``"ideal"`` give the same trial, bit for bit. The encoder noise draws before
        the input noise, both from ``seed``; the record's ``u`` is the controller's command and
        ``u_applied`` what the servo applied (None when the two are equal).

    Returns
    -------
    Trial
    """
    _check_plant(plant)
    uff = _check_uff(uff, plant.m)
    setup = trial_setup(
        plant,
        uff.shape[0],
        dt=dt,
        output=output,
        reference=reference,
        feedback=feedback,
        q0=q0,
        qd0=qd0,
        qmax=qmax,
        qdmax=qdmax,
        lab=lab,
    )
    nominal = law_model(feedback, _check_nominal(plant, nominal))
    total = _total_noise(noise, setup.lab)
    rng = _rng(seed, total + (0.0 if setup.lab is None else setup.lab.input_noise))
    return run_prepared(pack(plant), pack(nominal), setup, uff, rng, total)


def run_prepared(
    plant_pack: PackedArm,
    nominal_pack: PackedArm,
    setup: TrialSetup,
    uff: np.ndarray,
    rng: np.random.Generator | None,
    noise: float,
    *,
    loop: _g.LoopParams | None = None,
) -> Trial:
    """One trial on checked arguments: ``setup`` from :func:`trial_setup`, ``uff`` from :func:`_check_uff`.

    The one place where a single trial calls the compiled loop; :func:`simulate` and the
    simulated plant (:class:`~compliant_ilc.simulate.plant.SimulatedArm`) both come here.
    ``loop``: the loop's parameters of these packs and ``setup`` (:func:`setup_loop`), made
    once by a caller that runs many trials of them; by default made here.
    """
    K, n, m = uff.shape[0], setup.q0.shape[0], uff.shape[1]
    W = _noise(rng, noise, K, n)
    V = _lab_noise(rng, setup.lab, K, m)
    loop, inputs, outs = kernel_arguments(plant_pack, nominal_pack, setup, uff, W, V, loop=loop)
    status, last = _k.run_trial(loop, inputs, outs)
    return _wrap(setup.t, outs, status, last, None if noise == 0.0 else W, not setup.measured, setup.lab)


def setup_loop(plant_pack: PackedArm, nominal_pack: PackedArm, setup: TrialSetup) -> _g.LoopParams:
    """The loop's parameters (:func:`._groups.loop_params`) of the trials of ``setup``: the same for every trial."""
    return _g.loop_params(plant_pack, nominal_pack, setup.law, setup.lab_params, setup.dt)


def kernel_arguments(
    plant_pack: PackedArm,
    nominal_pack: PackedArm,
    setup: TrialSetup,
    uff: np.ndarray,
    W: np.ndarray,
    V: np.ndarray,
    *,
    loop: _g.LoopParams | None = None,
) -> tuple[_g.LoopParams, _g.TrialInputs, _g.TrialRecords]:
    """The arguments of :func:`.kernels.run_trial` for one trial of ``setup`` with feedforward
    ``uff`` (K, m), encoder noise ``W`` (K, n) and input noise ``V`` (K, m): the loop's
    parameters (``loop`` when given, from :func:`setup_loop`), the trial's inputs and fresh records."""
    K, n, m = uff.shape[0], setup.q0.shape[0], uff.shape[1]
    w0 = _lab.lab_initial(setup.lab_params, setup.q0, uff[0])
    if loop is None:
        loop = setup_loop(plant_pack, nominal_pack, setup)
    inputs = _g.trial_inputs(setup.q0, setup.qd0, setup.z0, w0, uff, setup.yd, W, V, setup.qmax, setup.qdmax)
    return loop, inputs, _outputs((), K, n, m, w0.shape[0])


def simulate_batch(
    plants,
    uff,
    *,
    dt: float = 1e-3,
    output="tip",
    reference=None,
    feedback: Feedback | None = None,
    nominals=None,
    noise: float = 0.0,
    seed: int | None = 0,
    q0=None,
    qd0=None,
    qmax: float = 100.0,
    qdmax: float = 1000.0,
    lab: Lab | str | None = None,
) -> list[Trial]:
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
    for p in plants:
        _check_plant(p)
    p0 = plants[0]
    n, m = p0.n, p0.m
    if any(p.n != n or p.actuated != p0.actuated for p in plants):
        raise ValueError("all plants in a batch must have the same joints and actuation")
    nominals = [None] * B if nominals is None else list(nominals)
    if len(nominals) != B:
        raise ValueError(f"nominals must have {B} entries, got {len(nominals)}")
    nominals = [law_model(feedback, _check_nominal(p, nom)) for p, nom in zip(plants, nominals, strict=True)]
    uff = np.asarray(uff, dtype=float)
    if uff.ndim in (1, 2):
        one = _check_uff(uff, m)
        uff = np.ascontiguousarray(np.broadcast_to(one, (B,) + one.shape))
    elif uff.ndim == 3 and uff.shape[0] == B:
        if uff.shape[2] != m or uff.shape[1] < 2:
            raise ValueError(f"uff must have shape ({B}, K, {m}) with K >= 2, got {uff.shape}")
        if not np.all(np.isfinite(uff)):
            raise ValueError("uff contains non-finite values")
        uff = np.ascontiguousarray(uff)
    else:
        raise ValueError(f"uff must have shape (K, m) or ({B}, K, m), got {np.shape(uff)}")
    K = uff.shape[1]
    # the reference, the output matrix and the feedback are the same for every trial: once per batch
    setup = trial_setup(
        p0,
        K,
        dt=dt,
        output=output,
        reference=reference,
        feedback=feedback,
        q0=q0,
        qd0=qd0,
        qmax=qmax,
        qdmax=qdmax,
        lab=lab,
    )
    noise = _total_noise(noise, setup.lab)
    rngs = np.random.default_rng(seed).spawn(B)
    W = np.stack([_noise(r, noise, K, n) for r in rngs])
    V = np.stack([_lab_noise(r, setup.lab, K, m) for r in rngs])
    w0 = np.stack([_lab.lab_initial(setup.lab_params, setup.q0, uff[b, 0]) for b in range(B)])
    outs = _outputs((B,), K, n, m, w0.shape[1])
    status = np.zeros(B, dtype=np.int64)
    last = np.zeros(B, dtype=np.int64)
    each = lambda a: np.ascontiguousarray(np.broadcast_to(a, (B,) + a.shape))  # noqa: E731
    inputs = _g.trial_inputs(
        each(setup.q0), each(setup.qd0), each(setup.z0), w0, uff, setup.yd, W, V, setup.qmax, setup.qdmax
    )
    _k.run_batch(
        pack_batch(plants), pack_batch(nominals), setup.law, setup.lab_params, setup.dt, inputs, outs, status, last
    )
    # each trial gets its own time vector (the records are views of the batch's arrays)
    return [
        _wrap(
            setup.t.copy() if b else setup.t,
            _g.TrialRecords(*(a[b] for a in outs)),
            status[b],
            last[b],
            None if noise == 0.0 else W[b],
            not setup.measured,
            setup.lab,
        )
        for b in range(B)
    ]
