"""An unmeasured input disturbance: torque pulses that differ from trial to trial.

:class:`InputDisturbance` describes perturbations of the kind the double-pendulum benchmark's
robustness study applies (smooth pulses of random sign and time added to the input), as a
frozen parameter object whose pulses are a pure function of ``(seed, trial)``.
:class:`DisturbedArm` is the simulated arm with that disturbance added to the input of every
trial; its records hold the commanded input (feedforward plus feedback), not the disturbance,
which the controller does not see.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .._checks import finite_float, positive_int
from .plant import SimulatedArm
from .trial import Trial

__all__ = ["DisturbedArm", "InputDisturbance"]


@dataclass(frozen=True)
class InputDisturbance:
    """Gaussian-shaped input pulses, ``pulses`` per trial at uniformly drawn times, random sign.

    Parameters
    ----------
    amplitude : float
        Peak of a pulse [input units: N m for torque input, rad for a motor-equilibrium input].
    pulses : int
        Pulses per trial.
    width : float
        Standard deviation of a pulse's Gaussian shape [s].
    seed : int
        With the trial's index, fixes the pulses: the same seed gives the same disturbance.

    Notes
    -----
    Trial j's disturbance is ``d_j(t) = sum_i s_i A exp(-(t - t_i)^2 / (2 w^2))`` on every
    actuated input, with ``t_i`` uniform over the trial and ``s_i = +-1``, drawn from
    ``numpy.random.default_rng([seed, j])``: a non-repeating disturbance, which learning cannot
    cancel and the in-trial feedback must reject.
    """

    amplitude: float = 0.1
    pulses: int = 2
    width: float = 0.05
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "amplitude", finite_float("amplitude", self.amplitude, nonnegative=True))
        object.__setattr__(self, "pulses", positive_int("pulses", self.pulses, minimum=0))
        object.__setattr__(self, "width", finite_float("width", self.width, positive=True))
        object.__setattr__(self, "seed", positive_int("seed", self.seed, minimum=0))

    def __call__(self, trial: int, t: np.ndarray, m: int) -> np.ndarray:
        """The disturbance of trial ``trial`` (0-based) at the sample times ``t`` (K,), shape (K, m)."""
        t = np.asarray(t, dtype=float)
        rng = np.random.default_rng([self.seed, int(trial)])
        d = np.zeros((t.size, m))
        if self.pulses == 0 or self.amplitude == 0.0 or t.size == 0:
            return d
        times = rng.uniform(t[0], t[-1], self.pulses)
        signs = rng.choice((-1.0, 1.0), self.pulses)
        for ti, s in zip(times, signs, strict=True):
            d += (s * self.amplitude * np.exp(-0.5 * ((t - ti) / self.width) ** 2))[:, None]
        return d


class DisturbedArm(SimulatedArm):
    """The simulated arm with an unmeasured input disturbance added in every trial.

    Parameters
    ----------
    disturbance : InputDisturbance
        The pulses; trial j (counted by this plant from 0) gets ``disturbance(j, t, m)``.
    **kw
        The arguments of :class:`SimulatedArm` (``arm`` first).

    Notes
    -----
    The disturbance enters as part of the feedforward the compiled sample applies; the returned
    trial's ``u`` is the commanded input ``u_ff + u_fb`` (the disturbance taken out again), so a
    learner sees what the controller commanded, as on a robot. The continuation after learning
    runs undisturbed.
    """

    def __init__(self, arm, *, disturbance: InputDisturbance, **kw):
        if not isinstance(disturbance, InputDisturbance):
            raise ValueError(f"disturbance must be an InputDisturbance, got {type(disturbance).__name__}")
        super().__init__(arm, **kw)
        self.disturbance = disturbance
        self.trials = 0

    def state(self) -> tuple[dict, dict]:
        """The simulated arm's state and the number of trials run (which picks each trial's disturbance)."""
        scalars, arrays = super().state()
        return dict(scalars, trials=self.trials), arrays

    def restore(self, scalars: dict, arrays: dict) -> None:
        """Continue from :meth:`state` (ValueError for a state that is not one)."""
        scalars = dict(scalars) if isinstance(scalars, dict) else {}
        trials = scalars.pop("trials", None)
        if isinstance(trials, bool) or not isinstance(trials, int) or trials < 0:
            raise ValueError(f"the disturbed plant's state must count its trials, got {trials!r}")
        super().restore(scalars, arrays)
        self.trials = trials

    def run(self, u_ff) -> Trial:
        """One trial of feedforward ``u_ff`` (K, m) with this trial's disturbance added to the input."""
        uff = np.asarray(u_ff, dtype=float)
        if uff.ndim == 1:
            uff = uff[:, None]
        d = self.disturbance(self.trials, self._setup.t[: uff.shape[0]], self.arm.m)
        self.trials += 1
        tr = super().run(uff + d)
        return dataclasses.replace(tr, u=tr.u - d[: tr.u.shape[0]])
