"""Identification of the arm's physical parameters from recorded trials (eq. 1).

:func:`identify` fits the parameters of an :class:`~compliant_ilc.model.params.ArmParams` to
logs ``(t, q, u)`` (sample times, measured joint angles, applied input; no derivatives) by
output error with multiple shooting on the compiled simulator: each record is cut into
segments of ``segment`` seconds, each segment is simulated open loop from its own initial
state under the recorded input, and ``scipy.optimize.least_squares`` minimizes the
simulated-minus-measured joint angles over the physical parameters and every segment's
initial state together. Short segments keep the simulation of a closed-loop swing-up record
bounded where an open-loop simulation of the whole trial would diverge near the unstable
upright; the free initial states mean no velocity is ever taken from the noisy positions.

What the data determine (eq. 1's structure)
-------------------------------------------
In absolute link angles phi = cumsum(q) the inertia matrix is
``H_ks = h_ks cos(phi_k - phi_s)`` and the gravity potential ``U = -g sum_k mu_k cos(phi_k)``
(:attr:`ArmParams.inertia_coefficients`), so the dynamics are linear in the *base
parameters*

    h_kk = J_k + m_k a_k^2 + l_k^2 sum_{i>k} m_i,   mu_k = m_k a_k + l_k sum_{i>k} m_i,
    h_ks = l_k mu_s (k < s),   F_kk,   K_kk (or the qbMove presets theta_s),

and on nothing else: the masses, centres of mass and inertias are not identifiable apart,
only through h_kk and mu_k (2 per link), and the length of the last link does not enter the
dynamics at all. The fit therefore keeps the masses (and l_n) of the nominal model and frees
the centre-of-mass distances a_k, the inertias J_k, the lengths l_1..l_{n-1}, the damping and
the stiffness: with the masses fixed, (a_k, J_k) map one to one onto (mu_k, h_kk), so these
5n - 1 numbers are exactly the identifiable set, and any arm with the fitted base parameters
(:func:`base_parameters`) has the same motion. Near hanging (small angles) the data determine
only the linearization M(0), F and K + g d^2U/dq^2: the springs and the gravity moments
separate through the nonlinearity of large swings (the information of an input is
:func:`~compliant_ilc.analysis.design.excitation.expected_information`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from scipy.optimize import least_squares

from ... import plots
from ..._checks import finite_float, positive_int
from ...model.params import THETA_S_RANGE, ArmParams
from ...simulate.record import Record
from ...simulate.trial import simulate
from .._results import Summarized, _floats, _num
from ._jacobian import _jacobian, covariance
from ._shooting import _BLOWN, _initial_states, _residuals, _residuals_many, _Segment, _segments, _states_only

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "PARAMETER_GROUPS",
    "IdentificationResult",
    "as_logs",
    "base_parameters",
    "identify",
    "parameter_names",
    "prediction_error",
]

#: The largest joint angle [rad] a log may hold: the bound at which a simulated trial stops as blown up.
MAX_ANGLE = 100.0

#: The parameter groups :func:`identify` can fit; ``"stiffness"`` is theta_s for a qbMove arm.
PARAMETER_GROUPS = ("com", "inertias", "lengths", "damping", "stiffness")
_UNITS = dict(com="m", inertias="kg m^2", lengths="m", damping="N m s/rad", stiffness="N m/rad", theta_s="rad")
_FLOOR = dict(com=0.01, inertias=1e-3, lengths=0.05, damping=0.01, stiffness=0.1, theta_s=0.1)


# ---------------------------------------------------------------------------------------------
# records


def as_logs(records, nominal: ArmParams, *, names: Sequence[str] | None = None) -> list[Record]:
    """Checked records from robot logs: each a :class:`Record`, a simulated trial, ``(t, q, u)`` or a dict.

    Parameters
    ----------
    records : sequence
        Each entry a :class:`~compliant_ilc.simulate.record.Record` (or a simulated ``Trial``), a
        tuple ``(t, q, u)`` of arrays of shapes (K,), (K, n), (K, m), or a mapping with keys
        ``"t"``, ``"q"``, ``"u"`` (optionally ``"u_fb"``).
    nominal : ArmParams
        The model the records must match (n joints, m inputs).
    names : sequence of str, optional
        How errors name each record (default ``"record 0"``, ``"record 1"``, ...).

    Raises
    ------
    ValueError
        Naming the record and the field: a shape that does not match the model, a value that
        is not finite, sample times not increasing and equally spaced, or a trial that did not
        complete.
    TypeError
        When an entry is none of the accepted kinds.
    """
    if isinstance(records, (Record, tuple, Mapping)) or hasattr(records, "record"):
        records = [records]
    records = list(records)
    if not records:
        raise ValueError("records must hold at least one record, got none")
    if names is not None and len(names) != len(records):
        raise ValueError(f"names must have one entry per record ({len(records)}), got {len(names)}")
    out = []
    for i, r in enumerate(records):
        name = names[i] if names is not None else f"record {i}"
        rec = getattr(r, "record", None) if not isinstance(r, (Record, tuple, list, Mapping)) else None
        if isinstance(rec, Record):
            r = rec
        if isinstance(r, Record):
            if not r.ok:
                raise ValueError(f"{name}: the trial did not complete ({r.message or r.status})")
            r = Record.from_arrays(r.t, r.q, r.u, u_fb=r.u_fb, u_applied=r.u_applied, name=name)
        elif isinstance(r, Mapping):
            missing = [k for k in ("t", "q", "u") if k not in r]
            if missing:
                raise ValueError(f"{name}: missing field {missing[0]!r} (a record needs 't', 'q' and 'u')")
            r = Record.from_arrays(r["t"], r["q"], r["u"], u_fb=r.get("u_fb"), name=name)
        elif isinstance(r, (tuple, list)):
            if len(r) != 3:
                raise ValueError(f"{name}: a record tuple must be (t, q, u), got {len(r)} items")
            r = Record.from_arrays(*r, name=name)
        else:
            raise TypeError(f"{name} must be a Record, a (t, q, u) tuple or a dict, got {type(r).__name__}")
        if r.n != nominal.n:
            raise ValueError(f"{name}: q has {r.n} columns, the model has {nominal.n} joints")
        if r.m != nominal.m:
            raise ValueError(f"{name}: u has {r.m} columns, the model has {nominal.m} inputs")
        big = float(np.max(np.abs(r.q)))
        if big > MAX_ANGLE:
            raise ValueError(
                f"{name}: q reaches {big:.3g} rad, beyond the {MAX_ANGLE:g} rad of any trial the model runs "
                "(a log in other units, or one that blew up)"
            )
        if np.ptp(r.q, axis=0).max() == 0.0 and np.ptp(r.applied, axis=0).max() == 0.0:
            raise ValueError(f"{name}: q and u are constant: the log carries no information about the arm")
        out.append(r)
    return out


# ---------------------------------------------------------------------------------------------
# parameters


def _groups(nominal: ArmParams, params) -> tuple[str, ...]:
    if params is None:
        # a motor-equilibrium input measures no torque: eq. 1 can be scaled as a whole, so one
        # scale is not identifiable; the centres of mass (with the masses, the gravity moments
        # mu_k) are kept to fix it
        return tuple(g for g in PARAMETER_GROUPS if not (nominal.input == "equilibrium" and g == "com"))
    if isinstance(params, str):
        params = (params,)
    if isinstance(params, str):
        params = (params,)
    out = []
    for p in params:
        g = "stiffness" if p == "theta_s" else p
        if g not in PARAMETER_GROUPS:
            raise ValueError(f"params must name groups among {', '.join(map(repr, PARAMETER_GROUPS))}; got {p!r}")
        if g not in out:
            out.append(g)
    if not out:
        raise ValueError("params must name at least one parameter group")
    return tuple(out)


def _field(nominal: ArmParams, group: str) -> str:
    if group == "stiffness" and nominal.elastic == "qbmove":
        return "theta_s"
    return group


def parameter_names(nominal: ArmParams, params=None) -> list[str]:
    """Names ``"field[i]"`` of the parameters :func:`identify` fits for ``params`` (default: all identifiable).

    ``lengths`` contributes l_1..l_{n-1} only (the last link's length does not enter eq. 1);
    ``stiffness`` is ``theta_s`` for a qbMove arm.
    """
    names = []
    for g in _groups(nominal, params):
        f = _field(nominal, g)
        count = nominal.n - 1 if g == "lengths" else nominal.n
        names += [f"{f}[{i}]" for i in range(count)]
    return names


class _Map:
    """Scaled parameter vector <-> ArmParams (masses and l_n kept from the nominal)."""

    def __init__(self, nominal: ArmParams, params):
        self.nominal = nominal
        self.names = parameter_names(nominal, params)
        self.slots = []  # (field, index)
        scale, lo, hi = [], [], []
        for name in self.names:
            f, idx = name[:-1].split("[")
            i = int(idx)
            v = float(getattr(nominal, f)[i])
            s = max(abs(v), _FLOOR[f])
            self.slots.append((f, i))
            scale.append(s)
            if f == "theta_s":
                lo.append(THETA_S_RANGE[0] / s)
                hi.append(THETA_S_RANGE[1] / s)
            elif f in ("inertias", "lengths"):
                lo.append(0.05 * v / s)
                hi.append(np.inf)
            else:
                lo.append(0.0)
                hi.append(np.inf)
        self.scale = np.asarray(scale)
        self.lower = np.asarray(lo)
        self.upper = np.asarray(hi)

    def vector(self, arm: ArmParams) -> np.ndarray:
        return np.array([float(getattr(arm, f)[i]) for f, i in self.slots]) / self.scale

    def arm(self, p: np.ndarray) -> ArmParams:
        fields: dict[str, list[float]] = {}
        for (f, i), v in zip(self.slots, np.asarray(p) * self.scale, strict=True):
            fields.setdefault(f, list(getattr(self.nominal, f)))[i] = float(v)
        return self.nominal.replace(**{f: tuple(v) for f, v in fields.items()})


def base_parameters(arm: ArmParams) -> dict[str, list[float]]:
    """The identifiable combinations of eq. 1 (see the module notes), as lists per link.

    Returns
    -------
    dict
        ``h_diag`` (h_kk [kg m^2]), ``mu`` (mu_k [kg m]), ``l_mu`` (h_ks = l_k mu_s for k < s,
        row-major upper triangle [kg m^2]), ``damping`` [N m s/rad] and ``stiffness`` (zero-
        deflection joint stiffness [N m/rad]).
    """
    h = arm.inertia_coefficients
    n = arm.n
    return dict(
        h_diag=[float(h[k, k]) for k in range(n)],
        mu=[float(x) for x in arm.gravity_coefficients],
        l_mu=[float(h[k, s]) for k in range(n) for s in range(k + 1, n)],
        damping=[float(x) for x in arm.damping],
        stiffness=[float(x) for x in arm.zero_stiffness],
    )


# ---------------------------------------------------------------------------------------------
# result


@dataclass
class IdentificationResult(Summarized):
    """Fitted physical parameters of an arm, with their covariance and the fit's residual.

    Attributes
    ----------
    arm : ArmParams
        The nominal model with the fitted parameters (masses and l_n kept: see the module notes).
    nominal : ArmParams
        The model the fit started from.
    names : list of str
        The fitted parameters, ``"field[i]"`` (fields of :class:`ArmParams`).
    values, initial : ndarray, shape (p,)
        Fitted and starting values (SI units of each field).
    covariance : ndarray, shape (p, p)
        Parameter covariance sigma^2 (J^T J)^-1 at the solution, the segments' initial states
        eliminated (Schur complement); sigma^2 from the residual (RSS / (N - p_total)).
    std : ndarray, shape (p,)
        Standard deviations, the square roots of the covariance's diagonal.
    residual_rms : float
        RMS of the simulated-minus-measured joint angles at the solution [rad] (about the
        encoder noise when the model is right).
    initial_rms : float
        The same for the starting model, its segment states fitted alone [rad].
    record_rms : list of float
        The residual RMS per record [rad].
    samples : int
        Number of residuals (samples times joints).
    segments : int
        Number of shooting segments.
    nfev : int
        Residual evaluations of the optimizer.
    success : bool
        The optimizer's convergence flag.
    message : str
        The optimizer's message.
    states : list of ndarray
        Per record, its segments' initial states (S_r, 2n) at the solution.
    start_states : list of ndarray
        Per record, its segments' initial states fitted for the starting model (the states
        ``initial_rms`` is taken at).
    """

    arm: ArmParams
    nominal: ArmParams = field(repr=False)
    names: list[str]
    values: np.ndarray
    initial: np.ndarray
    covariance: np.ndarray = field(repr=False)
    residual_rms: float
    initial_rms: float
    record_rms: list[float]
    samples: int
    segments: int
    nfev: int
    success: bool
    message: str = ""
    states: list[np.ndarray] = field(default_factory=list, repr=False)
    start_states: list[np.ndarray] = field(default_factory=list, repr=False)

    @property
    def std(self) -> np.ndarray:
        """Standard deviations of ``values`` (same units)."""
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    @property
    def relative(self) -> np.ndarray:
        """Fitted values relative to the starting values, shape (p,)."""
        return self.values / np.where(self.initial != 0.0, self.initial, 1.0)

    @property
    def improved(self) -> bool:
        """True when the fitted model explains the records better than the starting one."""
        return self.residual_rms < self.initial_rms

    def estimates(self) -> dict[str, tuple[float, float]]:
        """``{name: (value, std)}``."""
        return {k: (float(v), float(s)) for k, v, s in zip(self.names, self.values, self.std, strict=True)}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the parameters with their standard deviations, the base parameters, the fit."""
        arm = self.arm
        return dict(
            parameters={
                k: dict(value=_num(v), std=_num(s), initial=_num(v0), unit=_UNITS[k.split("[")[0]])
                for k, v, s, v0 in zip(self.names, self.values, self.std, self.initial, strict=True)
            },
            arm=arm.to_dict(),
            base_parameters=base_parameters(arm),
            covariance=_floats(self.covariance),
            residual_rms=_num(self.residual_rms),
            initial_rms=_num(self.initial_rms),
            record_rms=[_num(x) for x in self.record_rms],
            improved=bool(self.improved),
            samples=int(self.samples),
            segments=int(self.segments),
            nfev=int(self.nfev),
            success=bool(self.success),
            message=self.message,
        )

    def summary(self) -> str:
        """The table of fitted parameters (value, +- std, ratio to the start) and the residuals."""
        lines = [
            f"Identification: {len(self.names)} parameters from {self.samples} residuals "
            f"({self.segments} segments); residual RMS {self.residual_rms:.3g} rad "
            f"(starting model {self.initial_rms:.3g} rad).",
            f"{'parameter':<14}{'value':>12}{'std':>11}{'/ start':>9}  unit",
        ]
        for k, v, s, r in zip(self.names, self.values, self.std, self.relative, strict=True):
            lines.append(f"{k:<14}{v:>12.5g}{s:>11.2g}{r:>9.3f}  {_UNITS[k.split('[')[0]]}")
        return "\n".join(lines)

    def plot(self, **kw) -> Figure:
        """Fitted values relative to the start with 2-sigma bars (:func:`compliant_ilc.plots.plot_identification`)."""
        return plots.plot_identification(self, **kw)


# ---------------------------------------------------------------------------------------------
# the fit


def model_rms(arm: ArmParams, records, *, segment: float = 0.5, max_nfev: int = 20) -> float:
    """RMS [rad] of the multiple-shooting residual of ``arm`` on ``records``, its segment states fitted.

    The measure :func:`identify` minimizes, for comparing models on the same data.
    """
    logs = as_logs(records, arm)
    segs = _segments(logs, finite_float("segment", segment, positive=True), [f"record {i}" for i in range(len(logs))])
    sq = _states_only(arm, segs, _initial_states(logs, segs), max_nfev)[1]
    return math.sqrt(float(sq.sum()) / sum(s.q.size for s in segs))


class _Start(NamedTuple):
    """The segments' initial states fitted for the starting model, and each segment's sum of squares."""

    states: np.ndarray  # (S, 2n)
    sq: np.ndarray  # (S,)


def _start_states(start: ArmParams, logs: list[Record], segs: list[_Segment], states) -> _Start:
    """The segment states for ``start``: those of ``states`` as given, the others fitted (:func:`_states_only`)."""
    if states is not None and len(states) != len(logs):
        raise ValueError(f"states must have one entry per record ({len(logs)}), got {len(states)}")
    X = _initial_states(logs, segs, skip={r for r, x in enumerate(states or ()) if x is not None})
    given = np.zeros(len(segs), dtype=bool)
    if states is not None:
        for r, x in enumerate(states):
            if x is None:
                continue
            idx = [j for j, s in enumerate(segs) if s.rec == r]
            x = np.asarray(x, dtype=float)
            if x.shape != (len(idx), X.shape[1]) or not np.all(np.isfinite(x)):
                raise ValueError(f"states[{r}] must be finite, of shape ({len(idx)}, {X.shape[1]}), got {x.shape}")
            X[idx], given[idx] = x, True
    sq = np.zeros(len(segs))
    free, kept = np.flatnonzero(~given), np.flatnonzero(given)
    if free.size:
        X[free], sq[free] = _states_only(start, [segs[j] for j in free], X[free], 15)
    if kept.size:
        sq[kept] = _segment_squares(_residuals(start, [segs[j] for j in kept], X[kept]), [segs[j] for j in kept])
    return _Start(X, sq)


def _segment_squares(r: np.ndarray, segs: list[_Segment]) -> np.ndarray:
    """Each segment's sum of squared residuals from the flattened residual ``r``."""
    starts = np.cumsum([0] + [s.q.size for s in segs[:-1]])
    return np.add.reduceat(r**2, starts) if segs else np.zeros(0)


def _by_record(values: np.ndarray, segs: list[_Segment], records: int) -> list[np.ndarray]:
    """Rows of ``values`` (one per segment) grouped by record."""
    rec = np.array([s.rec for s in segs])
    return [values[rec == r].copy() for r in range(records)]


def identify(
    nominal: ArmParams,
    records,
    *,
    params=None,
    segment: float = 0.5,
    start: ArmParams | None = None,
    stride: int | None = None,
    max_nfev: int = 60,
    ftol: float = 1e-5,
    names: Sequence[str] | None = None,
    states: Sequence[np.ndarray | None] | None = None,
    stop_rms: float = 0.0,
) -> IdentificationResult:
    """Fit the arm's identifiable physical parameters to recorded trials (output error, multiple shooting).

    Parameters
    ----------
    nominal : ArmParams
        The model: its joints, actuation, elastic law, input kind, gravity, masses and last
        length are kept; the parameters named by ``params`` are fitted.
    records : sequence
        The logs: :class:`~compliant_ilc.simulate.record.Record` objects (or simulated trials),
        tuples ``(t, q, u)`` or dicts with those keys (see :func:`as_logs`). Only the sample
        times, the measured joint angles and the applied input are read.
    params : sequence of str, optional
        Parameter groups to fit among :data:`PARAMETER_GROUPS` (``"theta_s"`` is an alias of
        ``"stiffness"`` for a qbMove arm); default all of them, the identifiable set of the
        module notes.
    segment : float
        Length of a shooting segment [s]. Shorter segments tolerate a worse starting model
        and an unstable motion (a swing-up near the upright); longer ones average more noise
        into each free initial state.
    start : ArmParams, optional
        Starting values (a previous estimate; default ``nominal``).
    stride : int, optional
        Every ``stride``-th sample of a segment enters the residual (the simulation takes
        every sample); default: samples about 5 ms apart (5 at 1 kHz). White encoder noise
        makes the neglected samples worth little, and the fit's linear algebra scales with them.
    max_nfev : int
        Most residual evaluations of the joint fit, the Jacobian's not counted
        (``scipy.optimize.least_squares``).
    ftol : float
        The fit stops when an iteration lowers the cost by less than this fraction
        (``scipy.optimize.least_squares``): with noisy data the cost is flat long before the
        parameters stop moving along poorly determined directions, whose spread the covariance
        states anyway.
    names : sequence of str, optional
        How errors name the records (e.g. file names).
    states : sequence, optional
        One entry per record: None, or the initial states (S_r, 2n) of its segments already
        fitted for ``start`` (a previous fit's ``IdentificationResult.start_states``, or its
        ``states`` when ``start`` is that fit's model), used as they are instead of being
        fitted again. Default: every record's segment states fitted for ``start``.
    stop_rms : float
        When the starting model, its segment states fitted, explains the records to this RMS
        [rad] or better, the joint fit is skipped: the result holds the starting values,
        ``nfev`` 0 and a NaN covariance (not computed). Default 0: always fit.

    Returns
    -------
    IdentificationResult

    Raises
    ------
    ValueError
        A record that does not match the model, is not finite or is shorter than a segment
        (naming the record and the field); fewer residuals than unknowns.

    Notes
    -----
    With the segments s, each from sample k_s with free initial state x_s, and
    q_sim(k; p, x_s) the RK4 simulation of eq. (1) under the recorded input (held over each
    sample, as in a trial), the fit minimizes ``sum_s sum_k |q_sim(k; p, x_s) - q_meas(k)|^2``
    over the scaled parameters p and all x_s (trust-region reflective, the Jacobian by finite
    differences grouped by its block sparsity). Gaussian encoder noise makes this the maximum
    likelihood estimate; the covariance is ``sigma^2 (J^T J)^-1`` restricted to p.
    """
    segment = finite_float("segment", segment, positive=True)
    max_nfev = positive_int("max_nfev", max_nfev)
    ftol = finite_float("ftol", ftol, positive=True)
    stop_rms = finite_float("stop_rms", stop_rms, nonnegative=True)
    if not isinstance(nominal, ArmParams):
        raise ValueError(f"nominal must be an ArmParams, got {type(nominal).__name__}")
    logs = as_logs(records, nominal, names=names)
    labels = list(names) if names is not None else [f"record {i}" for i in range(len(logs))]
    pmap = _Map(nominal, params)
    start = nominal if start is None else start
    if not isinstance(start, ArmParams) or start.n != nominal.n or start.elastic != nominal.elastic:
        raise ValueError("start must be an ArmParams with the nominal's joints and elastic law")
    if stride is None:
        stride = max(1, int(round(0.005 / logs[0].dt)))
    stride = positive_int("stride", stride)
    segs = _segments(logs, segment, labels, stride)
    n = nominal.n
    npar = len(pmap.names)
    N = sum(s.q.size for s in segs)
    unknowns = npar + 2 * n * len(segs)
    if N <= unknowns:
        raise ValueError(f"records: {N} residuals are too few for {unknowns} unknowns; record longer trials")
    st = _start_states(start, logs, segs, states)
    p0 = np.clip(pmap.vector(start), pmap.lower, pmap.upper)
    summary = _Summary(pmap, nominal, start, segs, len(logs), st)
    if math.sqrt(float(st.sq.sum()) / N) <= stop_rms:
        message = f"the starting model explains the records to {stop_rms:g} rad: not fitted"
        return summary.result(p0, st.states, st.sq, np.full((npar, npar), np.nan), 0, True, message)
    sol, Jb = _joint_fit(pmap, segs, _Fit(p0, st.states, N, max_nfev, ftol))
    X = sol.x[npar:].reshape(st.states.shape)
    dof = max(N - unknowns, 1)
    cov = float(sol.fun @ sol.fun) / dof * covariance(Jb.reduced()) * np.outer(pmap.scale, pmap.scale)
    sq = _segment_squares(sol.fun, segs)
    return summary.result(sol.x[:npar], X, sq, cov, int(sol.nfev), bool(sol.success), str(sol.message))


class _Fit(NamedTuple):
    """Where the joint fit starts and when it stops."""

    p0: np.ndarray  # scaled parameters
    X0: np.ndarray  # segment states (S, 2n)
    N: int  # residuals
    max_nfev: int
    ftol: float


def _joint_fit(pmap: _Map, segs: list[_Segment], fit: _Fit):
    """``least_squares`` over the parameters and every segment's state; the solution and its block Jacobian."""
    npar, X0, N = len(pmap.names), fit.X0, fit.N
    n = X0.shape[1] // 2
    last: dict[str, np.ndarray] = {}
    funs = _Evaluate(pmap, segs, X0.shape, N)

    def fun(z):
        f = funs([z])[0]
        last["z"], last["f"] = z.copy(), f
        return f

    lower = np.r_[pmap.lower, np.full(X0.size, -np.inf)]
    upper = np.r_[pmap.upper, np.full(X0.size, np.inf)]
    jacs: dict[str, Any] = {}

    def block_jac(z):
        if "z" in jacs and np.array_equal(jacs["z"], z):
            return jacs["J"]
        f0 = last["f"] if "z" in last and np.array_equal(last["z"], z) else fun(z)
        jacs["z"], jacs["J"] = z.copy(), _jacobian(funs, z, f0, [s.q.size for s in segs], n, npar, upper)
        return jacs["J"]

    z0 = np.r_[np.clip(fit.p0, pmap.lower + 1e-9, pmap.upper - 1e-9), X0.ravel()]
    norms = block_jac(z0).column_norms()
    # lsmr on the block operator: the few physical columns and the many block-sparse state
    # columns, solved iteratively (a dense SVD of J costs seconds per iteration)
    sol = least_squares(
        fun,
        z0,
        jac=lambda z: block_jac(z).operator(),
        bounds=(lower, upper),
        method="trf",
        x_scale=1.0 / np.maximum(norms, 1e-12 * max(float(norms.max()), 1e-300)),
        tr_solver="lsmr",
        max_nfev=fit.max_nfev,
        ftol=fit.ftol,
    )
    return sol, block_jac(sol.x)


class _Evaluate(NamedTuple):
    """The fit's residuals at a list of points (scaled parameters, then the segment states), in one batch."""

    pmap: _Map
    segs: list[_Segment]
    shape: tuple[int, int]  # of the segment states (S, 2n)
    N: int  # residuals

    def __call__(self, points: list[np.ndarray]) -> list[np.ndarray]:
        npar = len(self.pmap.names)
        arms: list[ArmParams | None] = []
        for z in points:
            try:
                arms.append(self.pmap.arm(z[:npar]))
            except ValueError:  # outside the model's domain: every residual "blown"
                arms.append(None)
        good = [i for i, a in enumerate(arms) if a is not None]
        out = [np.full(self.N, _BLOWN) for _ in points]
        if good:
            states = [points[i][npar:].reshape(self.shape) for i in good]
            fs = _residuals_many([a for a in arms if a is not None], self.segs, states)
            for i, f in zip(good, fs, strict=True):
                out[i] = f
        return out


class _Summary(NamedTuple):
    """What the result of :func:`identify` states besides the solution."""

    pmap: _Map
    nominal: ArmParams
    start: ArmParams
    segs: list[_Segment]
    records: int
    st: _Start

    def result(self, p, X, sq, cov, nfev: int, success: bool, message: str) -> IdentificationResult:
        """The :class:`IdentificationResult` of scaled parameters ``p``, states ``X`` and segment squares ``sq``."""
        segs, R, pmap = self.segs, self.records, self.pmap
        size = np.array([s.q.size for s in segs], dtype=float)
        rec = np.array([s.rec for s in segs])
        per = [math.sqrt(float(sq[rec == r].sum() / size[rec == r].sum())) for r in range(R)]
        return IdentificationResult(
            arm=pmap.arm(p),
            nominal=self.nominal,
            names=list(pmap.names),
            values=np.asarray(p) * pmap.scale,
            initial=pmap.vector(self.start) * pmap.scale,
            covariance=cov,
            residual_rms=math.sqrt(float(sq.sum() / size.sum())),
            initial_rms=math.sqrt(float(self.st.sq.sum() / size.sum())),
            record_rms=per,
            samples=int(size.sum()),
            segments=len(segs),
            nfev=nfev,
            success=success,
            message=message,
            states=_by_record(X, segs, R),
            start_states=_by_record(self.st.states, segs, R),
        )


def prediction_error(arm: ArmParams, record, *, truth=None) -> float:
    """RMS [rad] of the open-loop simulation of ``arm`` under a record's input, from rest, against its angles.

    Parameters
    ----------
    arm : ArmParams
        The model to test.
    record : Record, simulated trial, (t, q, u) or dict
        A held-out log that starts at rest (hanging, or at its first measured angles with zero
        velocity).
    truth : array_like, shape (K, n), optional
        Noise-free angles to compare with instead of the measured ones (in simulation studies).
    """
    rec = as_logs([record], arm, names=["record"])[0]
    q0 = np.zeros(arm.n) if np.max(np.abs(rec.q[0])) < 0.05 else rec.q[0]
    tr = simulate(arm, rec.applied, dt=rec.dt, output="tip", q0=q0)
    ref = rec.q if truth is None else np.asarray(truth, dtype=float)
    if not tr.ok:
        return math.inf
    return float(np.sqrt(np.mean((tr.q - ref) ** 2)))


def _fisher(
    nominal: ArmParams, logs: list[Record], params, segment: float, stride: int, states: np.ndarray | None = None
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Names, values and the Fisher information J^T J (per unit noise variance) of the parameters.

    The Jacobian is taken at ``nominal`` along the records' segments (each started from
    ``states`` (S, 2n) when given, else from a fit of the states to the records); the
    segments' initial states are eliminated (Schur complement), so the information is that
    of the physical parameters alone, in their own units.
    """
    pmap = _Map(nominal, params)
    labels = [f"record {i}" for i in range(len(logs))]
    segs = _segments(logs, segment, labels, stride)
    X0 = _initial_states(logs, segs) if states is None else np.asarray(states, dtype=float)
    if states is None:
        X0 = _states_only(nominal, segs, X0, 15)[0]
    npar = len(pmap.names)

    funs = _Evaluate(pmap, segs, X0.shape, sum(s.q.size for s in segs))
    z = np.r_[pmap.vector(nominal), X0.ravel()]
    upper = np.r_[pmap.upper, np.full(X0.size, np.inf)]
    J = _jacobian(funs, z, funs([z])[0], [s.q.size for s in segs], nominal.n, npar, upper)
    info = J.reduced() / np.outer(pmap.scale, pmap.scale)
    return list(pmap.names), pmap.vector(nominal) * pmap.scale, info
