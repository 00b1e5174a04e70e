"""Inputs for identification and the information a record carries about each parameter.

:func:`design_excitation` designs a safe identification input around hanging: a multisine
over a frequency band, tapered so the arm starts and ends at rest, with its amplitude set so
that the nominal model's simulated joint angles stay within ``max_angle``. :func:`expected_information`
gives, for any records (a designed input's predicted response, or swing-up trials themselves),
the Fisher information of the parameters :func:`~compliant_ilc.analysis.identification.identify`
fits and the standard deviation it predicts for each, from the sensitivity of the simulated
joint angles to the parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ... import plots
from ..._checks import finite_float, positive_int
from ...model.params import ArmParams
from ...simulate.record import Record
from ...simulate.trial import Trial, simulate, time_grid
from .._results import Summarized, _floats, _num
from ..identification.fit import _fisher, as_logs, covariance

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Excitation", "Information", "design_excitation", "expected_information", "multisine"]


@dataclass
class Information(Summarized):
    """Fisher information of the identifiable parameters in some records, and the spread it predicts.

    Attributes
    ----------
    names : list of str
        The parameters (``"field[i]"`` of :class:`ArmParams`), as fitted by ``identify``.
    values : ndarray, shape (p,)
        Their values in the model the sensitivities were taken at.
    fisher : ndarray, shape (p, p)
        ``J^T J / noise^2`` with the segments' initial states eliminated [1/unit^2].
    noise : float
        Standard deviation of the encoder noise it assumes [rad].
    per_record : list of ndarray, shape (p,)
        The predicted standard deviation from each record alone (NaN where a record does not
        determine a parameter).
    """

    names: list[str]
    values: np.ndarray
    fisher: np.ndarray = field(repr=False)
    noise: float
    per_record: list[np.ndarray] = field(default_factory=list, repr=False)

    @property
    def std(self) -> np.ndarray:
        """Predicted standard deviation of each parameter from all the records, shape (p,)."""
        return _std(self.fisher)

    @property
    def relative_std(self) -> np.ndarray:
        """``std / |value|``, shape (p,)."""
        return self.std / np.maximum(np.abs(self.values), 1e-300)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the predicted spread per parameter, overall and per record."""
        return dict(
            noise=_num(self.noise),
            parameters={
                k: dict(value=_num(v), std=_num(s), relative_std=_num(r))
                for k, v, s, r in zip(self.names, self.values, self.std, self.relative_std, strict=True)
            },
            per_record_std=[_floats(s) for s in self.per_record],
            fisher=_floats(self.fisher),
        )

    def summary(self) -> str:
        """One line per parameter: value, predicted standard deviation, relative spread."""
        lines = [f"Expected information at noise {self.noise:g} rad (predicted standard deviations):"]
        for k, v, s, r in zip(self.names, self.values, self.std, self.relative_std, strict=True):
            lines.append(f"  {k:<14}{v:>11.4g} +- {s:<10.2g} ({100 * r:.2g}%)")
        return "\n".join(lines)


def _std(F: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(np.diag(covariance(F)), 0.0))


def expected_information(
    nominal: ArmParams,
    records,
    *,
    params=None,
    noise: float = 0.002,
    segment: float = 0.5,
    stride: int | None = None,
    states=None,
) -> Information:
    """Fisher information of the identifiable parameters in ``records``, and the spread it predicts.

    Parameters
    ----------
    nominal : ArmParams
        The model at which the sensitivities are taken.
    records : sequence
        Records as :func:`~compliant_ilc.analysis.identification.identify` takes them: swing-up
        trials, or the predicted response of a designed input.
    params, segment, stride
        As in :func:`~compliant_ilc.analysis.identification.identify`.
    noise : float
        Standard deviation of the encoder noise [rad].
    states : list of array_like, optional
        Per record, its true states at the segment starts (S_r, 2n), when known (a simulated
        response); otherwise they are fitted to the records.

    Notes
    -----
    With r(p) the multiple-shooting residual of ``identify`` and J = dr/d(p, x_s), the Fisher
    information of Gaussian noise of standard deviation sigma is ``J^T J / sigma^2``; the
    Cramer-Rao bound on the parameters is the p-block of its inverse.
    """
    noise = finite_float("noise", noise, positive=True)
    segment = finite_float("segment", segment, positive=True)
    logs = as_logs(records, nominal)
    if stride is None:
        stride = max(1, int(round(0.005 / logs[0].dt)))
    stride = positive_int("stride", stride)
    total = None
    per = []
    names: list[str] = []
    values = np.zeros(0)
    for i, rec in enumerate(logs):
        X = None if states is None else states[i]
        names, values, F = _fisher(nominal, [rec], params, segment, stride, X)
        F = F / noise**2
        per.append(_std(F))
        total = F if total is None else total + F
    assert total is not None  # as_logs refuses no records
    return Information(names=names, values=values, fisher=total, noise=noise, per_record=per)


def multisine(t: np.ndarray, *, band=(0.2, 3.0), lines: int = 24, seed: int = 0, m: int = 1) -> np.ndarray:
    """A random-phase multisine of unit RMS per input, shape (K, m), ``lines`` frequencies over ``band`` [Hz].

    The phases are drawn from ``numpy.random.default_rng(seed)``; the frequencies are spaced
    logarithmically, so the band's low end (where the hanging arm's modes are) gets as many
    lines as its high end.
    """
    t = np.asarray(t, dtype=float)
    lo, hi = (finite_float("band[0]", band[0], positive=True), finite_float("band[1]", band[1], positive=True))
    if hi <= lo:
        raise ValueError(f"band must be (low, high) with low < high [Hz], got {band!r}")
    lines = positive_int("lines", lines)
    rng = np.random.default_rng(seed)
    f = np.geomspace(lo, hi, lines)
    out = np.empty((t.size, m))
    for j in range(m):
        ph = rng.uniform(0.0, 2.0 * np.pi, lines)
        s = np.sin(2.0 * np.pi * f[None, :] * t[:, None] + ph[None, :]).sum(axis=1)
        out[:, j] = s / max(float(np.sqrt(np.mean(s**2))), 1e-300)
    return out


@dataclass
class Excitation(Summarized):
    """A designed identification input and the nominal model's predicted response.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Sample times [s].
    u : ndarray, shape (K, m)
        The input (the arm's input kind: N m, or rad of motor equilibrium), zero at both ends.
    amplitude : float
        Peak ``|u|`` [input units].
    max_angle : float
        The bound on every joint angle (relative, from hanging) it was designed for [rad].
    reached : float
        The largest ``|q_i|`` of the nominal model's response [rad] (at most ``max_angle``).
    trial : Trial
        The nominal model's response (noise-free).
    information : Information
        The expected information of one recording of it at the design's noise.
    """

    t: np.ndarray
    u: np.ndarray
    amplitude: float
    max_angle: float
    reached: float
    trial: Trial = field(repr=False)
    information: Information = field(repr=False)

    def record(self) -> Record:
        """The predicted response as a record (what :func:`identify` reads)."""
        return self.trial.record

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: amplitude, bound, the reached angle and the expected information."""
        return dict(
            duration=_num(self.t[-1]),
            samples=int(self.t.size),
            amplitude=_num(self.amplitude),
            max_angle=_num(self.max_angle),
            reached=_num(self.reached),
            information=self.information.to_dict(),
        )

    def summary(self) -> str:
        """The input's size, the response's bound and the expected spread per parameter."""
        return (
            f"Excitation: {self.t[-1]:.3g} s multisine, peak input {self.amplitude:.3g}; the nominal model "
            f"reaches {self.reached:.3g} rad (bound {self.max_angle:.3g} rad).\n" + self.information.summary()
        )

    def plot(self, **kw) -> Figure:
        """The nominal response and the input (:func:`compliant_ilc.plots.plot_record`)."""
        return plots.plot_record(self.trial, **kw)


def design_excitation(
    nominal: ArmParams,
    *,
    duration: float = 6.0,
    dt: float = 1e-3,
    max_angle: float = 0.5,
    band=(0.2, 3.0),
    lines: int = 24,
    taper: float = 0.5,
    noise: float = 0.002,
    seed: int = 0,
    params=None,
) -> Excitation:
    """A bounded multisine around hanging whose nominal response stays within ``max_angle``.

    Parameters
    ----------
    nominal : ArmParams
        The model the bound is checked on (by simulation).
    duration, dt : float
        Length and sample time of the input [s].
    max_angle : float
        Largest ``|q_i|`` [rad] the nominal model may reach (each joint, relative angles). Larger
        swings inform the springs and the gravity moments apart (see
        :mod:`~compliant_ilc.analysis.identification`); the arm's real response differs from the
        nominal's by the model error, so leave a margin.
    band : (float, float)
        Frequency band of the multisine [Hz].
    lines : int
        Number of frequencies.
    taper : float
        Length of the cosine ramps at both ends [s], so the input starts and ends at zero.
    noise : float
        Encoder noise [rad] for the expected information.
    seed : int
        Seed of the phases.
    params
        Parameter groups for the expected information (as in ``identify``).

    Returns
    -------
    Excitation

    Raises
    ------
    ValueError
        For a bad value, or when no amplitude keeps the nominal response within the bound.
    """
    duration = finite_float("duration", duration, positive=True)
    max_angle = finite_float("max_angle", max_angle, positive=True)
    if max_angle > math.pi / 2:
        raise ValueError(f"max_angle must be at most pi/2 (an excitation around hanging), got {max_angle!r}")
    taper = finite_float("taper", taper, nonnegative=True)
    if 2 * taper >= duration:
        raise ValueError(f"taper must be less than half the duration ({duration:g} s), got {taper!r}")
    t = time_grid(duration, dt)
    shape = multisine(t, band=band, lines=lines, seed=seed, m=nominal.m)
    w = np.ones(t.size)
    if taper > 0.0:
        ramp = t < taper
        w[ramp] = 0.5 - 0.5 * np.cos(np.pi * t[ramp] / taper)
        end = t > t[-1] - taper
        w[end] = 0.5 - 0.5 * np.cos(np.pi * (t[-1] - t[end]) / taper)
    shape = shape * w[:, None]
    shape /= np.max(np.abs(shape))
    scale = 0.1 * float(np.max(nominal.zero_stiffness)) if nominal.input == "torque" else 0.1

    def peak(a):
        tr = simulate(nominal, a * shape, dt=dt, output="tip", qmax=10.0)
        return (float(np.max(np.abs(tr.q))) if tr.ok else math.inf), tr

    # the response grows about linearly with the amplitude: a few secant steps onto the bound
    a, tr = scale, None
    for _ in range(12):
        p, tr = peak(a)
        if 0.97 * max_angle <= p <= max_angle:
            break
        a = a * (0.985 * max_angle / p if math.isfinite(p) and p > 0 else 0.5)
    p, tr = peak(a)
    if not p <= max_angle:
        raise ValueError(f"no amplitude keeps the nominal response within max_angle = {max_angle:g} rad")
    info = expected_information(nominal, [tr], params=params, noise=noise, states=[_segment_states(tr)])
    return Excitation(t=t, u=a * shape, amplitude=float(a), max_angle=max_angle, reached=p, trial=tr, information=info)


def _segment_states(tr: Trial, segment: float = 0.5) -> np.ndarray:
    """The simulated states at the starts of :func:`identify`'s segments of ``tr`` (S, 2n)."""
    L = max(int(round(segment / tr.dt)), 2)
    starts = list(range(0, tr.steps - L, L))
    return np.array([np.r_[tr.q[k], tr.qd[k]] for k in starts])
