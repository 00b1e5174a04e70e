"""Plants: anything that runs one trial from a feedforward and returns what was measured.

The learning loop (:func:`compliant_ilc.run_learning`) talks to a plant only through
:class:`Plant`: ``run(u_ff)`` applies the feedforward ``u_ff`` (K, m) for one trial, with
whatever in-trial feedback the plant was set up with, and returns a
:class:`~compliant_ilc.simulate.record.Record` of what was measured (or a simulated
:class:`~compliant_ilc.simulate.trial.Trial`, whose ``record`` is that). The simulated arm
is :class:`SimulatedArm`; a robot is a user's class with the same method.
"""

from __future__ import annotations

import copy
from typing import Protocol, runtime_checkable

import numpy as np

from .._checks import finite_float, real_array
from ..model.kernels import pack
from ..model.params import ArmParams
from ..system.feedback import Feedback
from ..system.lab import Lab
from .record import Record
from .trial import (
    Trial,
    TrialSetup,
    _check_nominal,
    _check_plant,
    _check_uff,
    _rng,
    _total_noise,
    law_model,
    run_prepared,
    setup_loop,
    trial_setup,
)

__all__ = ["Plant", "SimulatedArm", "check_input", "check_state"]


def check_state(name: str, value, n: int) -> np.ndarray:
    """A joint vector (initial angles [rad] or velocities [rad/s]): real, finite, shape (n,)."""
    return real_array(name, value, shape=(n,))


def check_input(u_ff, m: int) -> np.ndarray:
    """A feedforward input: real, finite, shape (K, m) with K >= 2 (shape (K,) accepted when m = 1)."""
    arr = real_array("u_ff", u_ff, min_rows=2)
    if arr.ndim == 1 and m == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != m:
        raise ValueError(f"u_ff must have shape (K, {m}) with K >= 2, got {arr.shape}")
    return arr


def _initial_state(arm: ArmParams, q0, qd0):
    q0 = None if q0 is None else check_state("q0", q0, arm.n)
    qd0 = None if qd0 is None else check_state("qd0", qd0, arm.n)
    return q0, qd0


@runtime_checkable
class Plant(Protocol):
    """A plant of the learning loop: runs one trial and returns its record.

    ``run(u_ff)`` takes the feedforward input of the trial, shape (K, m), one row per sample
    (held over [t_k, t_k+1)), applies it together with the plant's own in-trial feedback, and
    returns the :class:`~compliant_ilc.simulate.record.Record` of what was measured (a
    :class:`~compliant_ilc.simulate.trial.Trial` is accepted too: the loop reads its
    ``record`` and, being a simulation, reports the true error beside it).
    """

    def run(self, u_ff: np.ndarray) -> Record | Trial:
        """Run one trial with feedforward ``u_ff`` (K, m) and return its record."""
        ...


class SimulatedArm:
    """The simulated arm as a plant: RK4 trials of ``arm`` under the in-trial ``feedback``.

    Everything that does not change from trial to trial (packed models, output matrix,
    reference and its filtered copy, filter matrices) is prepared once, so a learning run pays
    only for the compiled trial loop.

    Parameters
    ----------
    arm : ArmParams
        The simulated arm.
    reference : array_like, shape (K, 3, m)
        y_d and its first two derivatives at the samples; fixes K.
    dt : float
        Sample time and RK4 step [s].
    output : "tip" or array_like
        Output weights (see :func:`~compliant_ilc.system.output.output_matrix`).
    feedback : Feedback, optional
        In-trial feedback (eq. 7); ``None`` runs open loop.
    nominal : ArmParams, optional
        The controller's model for ``Gamma = D^{-1}`` (default the arm itself).
    noise : float
        Standard deviation [rad] of Gaussian noise on each measured joint position.
    seed : int or numpy.random.Generator
        Noise of successive trials: one generator (``numpy.random.default_rng(seed)``) draws
        the noise of every trial in turn.
    q0, qd0 : array_like, shape (n,), optional
        Initial state of every trial (default hanging at rest).
    qmax, qdmax : float
        A trial stops with status ``"blowup"`` when any ``|q_i|`` [rad] or ``|qd_i|`` [rad/s] exceeds these.
    lab : Lab or {"ideal", "testbed"}, optional
        Laboratory effects of every trial (:class:`~compliant_ilc.system.lab.Lab`); the record's
        ``u`` is the controller's command and ``u_applied`` what the servo applied. ``None``:
        an ideal laboratory.
    """

    def __init__(
        self,
        arm: ArmParams,
        *,
        reference,
        dt: float = 1e-3,
        output="tip",
        feedback: Feedback | None = None,
        nominal: ArmParams | None = None,
        noise: float = 0.0,
        seed: int | np.random.Generator | None = 0,
        q0=None,
        qd0=None,
        qmax: float = 100.0,
        qdmax: float = 1000.0,
        lab: Lab | str | None = None,
    ):
        _check_plant(arm)
        self.arm = arm
        self.nominal = _check_nominal(arm, nominal)
        self.feedback = feedback
        self.noise = finite_float("noise", noise, nonnegative=True)
        yd = real_array("reference", reference, shape=(None, 3, arm.m), min_rows=2)
        q0, qd0 = _initial_state(arm, q0, qd0)
        self._setup = trial_setup(
            arm,
            yd.shape[0],
            dt=dt,
            output=output,
            reference=yd,
            feedback=feedback,
            q0=q0,
            qd0=qd0,
            qmax=qmax,
            qdmax=qdmax,
            lab=lab,
        )
        self.lab: Lab | None = self._setup.lab
        self._noise = _total_noise(self.noise, self.lab)
        self._packs = (pack(arm), pack(law_model(feedback, self.nominal)))
        self._loop = setup_loop(*self._packs, self._setup)  # the trials' loop parameters, made once
        self._rng = _rng(seed, self._noise + (0.0 if self.lab is None else self.lab.input_noise))
        self._bounds = dict(qmax=qmax, qdmax=qdmax, lab=self.lab)

    @property
    def dt(self) -> float:
        """Sample time [s]."""
        return float(self._setup.dt)

    @property
    def samples(self) -> int:
        """Samples per trial K."""
        return int(self._setup.t.shape[0])

    @property
    def C(self) -> np.ndarray:
        """Output matrix (m, n)."""
        return self._setup.C

    def run(self, u_ff) -> Trial:
        """Simulate one trial with feedforward ``u_ff`` (K, m); returns the :class:`Trial` (``.record``)."""
        uff = _check_uff(check_input(u_ff, self.arm.m), self.arm.m)
        if uff.shape[0] != self.samples:
            raise ValueError(f"u_ff must have {self.samples} samples (the reference's), got {uff.shape[0]}")
        return self._trial(self._setup, uff)

    def state(self) -> tuple[dict, dict]:
        """What changes from trial to trial, as JSON data and arrays (a checkpoint's; :meth:`restore`).

        The state of the trials' noise generator (``numpy.random.Generator.bit_generator.state``,
        None when the trials draw no noise); no arrays.
        """
        return dict(noise=None if self._rng is None else copy.deepcopy(self._rng.bit_generator.state)), {}

    def restore(self, scalars: dict, arrays: dict) -> None:
        """Continue from the :meth:`state` of a plant built alike: the noise goes on where it was.

        Raises
        ------
        ValueError
            When ``scalars`` is not such a state (another generator, a damaged one).
        """
        if not isinstance(scalars, dict) or set(scalars) != {"noise"} or arrays:
            raise ValueError("the plant's state must hold its noise generator's state only")
        noise = scalars["noise"]
        if (noise is None) != (self._rng is None):
            raise ValueError("the plant's state does not match its noise (a generator where none is drawn, or none)")
        if noise is None:
            return
        rng = copy.deepcopy(self._rng)
        try:
            rng.bit_generator.state = noise
        except (TypeError, ValueError, KeyError, OverflowError) as exc:
            raise ValueError(f"the plant's noise generator state cannot be restored ({exc})") from None
        self._rng = rng

    def continuation(self, u, duration: float, *, q0, qd0) -> Trial:
        """``duration`` seconds more with the input ``u`` (m,) held and the feedback on, from (q0, qd0).

        The reference stays at its final value; the noise continues from a copy of the trials'
        generator, so trials run after it (a run extended with more iterations) draw the noise
        they would have drawn without it. This is how a run checks that the arm stays at the
        upright with the learned equilibrium input.
        """
        duration = finite_float("duration", duration, positive=True)
        m = self.arm.m
        u = real_array("u", np.ravel(u), shape=(m,)).reshape(1, m)
        q0, qd0 = _initial_state(self.arm, q0, qd0)
        K = int(round(duration / self.dt)) + 1
        yd = np.zeros((K, 3, m))
        yd[:, 0, :] = self._setup.yd_true[-1, 0, :]
        setup = trial_setup(
            self.arm, K, dt=self.dt, output=self.C, reference=yd, feedback=self.feedback, q0=q0, qd0=qd0, **self._bounds
        )
        return self._trial(setup, np.repeat(u, K, axis=0), rng=copy.deepcopy(self._rng))

    def _trial(self, setup: TrialSetup, uff: np.ndarray, *, rng=None) -> Trial:
        """One trial of the prepared ``setup`` with feedforward ``uff``: the engine's part of a plant
        (noise from ``rng``, by default the trials' generator). The trials' setup runs with the
        loop parameters made once by the constructor."""
        loop = self._loop if setup is self._setup else None
        return run_prepared(*self._packs, setup, uff, self._rng if rng is None else rng, self._noise, loop=loop)
