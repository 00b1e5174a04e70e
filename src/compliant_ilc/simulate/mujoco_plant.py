"""MuJoCo as the plant: the trials integrated by a second, independent engine.

:class:`MujocoArm` runs the trials of an arm in MuJoCo from the MJCF the library writes for it
(``to_mjcf``), while the learner and the in-trial controller keep
the library's model. Per sample t_k:

1. the controller is the library's compiled closed-loop sample
   (:func:`.kernels.closed_loop_sample` with ``advance=False``), given MuJoCo's state, the
   measured positions (noise added), the feedforward and the reference: it returns the applied
   input u_k and its feedback part, and updates the measured-mode filter;
2. MuJoCo holds ``ctrl = u_k`` over the sample and integrates it with its RK4 integrator
   (``mj_forward`` for the accelerations at t_k, which the record keeps, then
   ``mj_RungeKutta``), in ``substeps`` steps of ``dt / substeps``.

The qbMove Advanced law (Sec. IV-B) has no MuJoCo element: its torque is added to MuJoCo's
passive forces through the ``mjcb_passive`` callback, which MuJoCo calls at every RK4 stage
(a torque set once per sample in ``qfrc_applied`` would be held over the step and lose the
integrator's order). MuJoCo's callbacks are global: a trial installs it and restores the
previous one when it ends, so two qbMove arms cannot run in MuJoCo on two threads at once.

A laboratory (``lab=``, :mod:`compliant_ilc.system.lab`) acts as on the library's simulator:
encoder rounding and noise, delay, controller period, servo, input range and input noise are
the compiled sample's (the input MuJoCo holds is the servo's output), and the joint friction,
which acts inside every RK4 stage, is added through the same callback. The MJCF describes the
arm only, not the laboratory.

Model-mode feedback (eqs. 33-34) needs the plant's output acceleration under the input it is
choosing, an algebraic loop. It is resolved with the library's dynamics of the arm that MuJoCo
simulates, at MuJoCo's state: the MJCF is written from that same :class:`ArmParams`, the two
agree to round-off (``tests/test_model_mujoco.py``), and the plant test checks that MuJoCo's own
accelerations under the applied input satisfy the loop. Measured-mode feedback uses only the
measured positions and needs nothing of the sort.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._checks import positive_int
from ..model.kernels import Friction, PackedArm, apply_friction, net_force, read_only
from ..model.mjcf import to_mjcf
from ..model.params import ArmParams
from ..system.feedback import Feedback
from ..system.lab import Lab
from . import _groups as _g
from . import _lab
from . import kernels as _k
from .plant import SimulatedArm
from .trial import _STATUS, Trial, TrialSetup, _lab_noise, _noise

__all__ = ["ENGINES", "MujocoArm", "import_mujoco"]

#: The engines that can run the trials: the library's compiled RK4 simulator and MuJoCo.
ENGINES = ("ours", "mujoco")

#: What to install when MuJoCo is missing.
MUJOCO_HINT = "MuJoCo is not installed: pip install -e '.[mujoco]' (or pip install mujoco)"


def import_mujoco() -> Any:
    """The ``mujoco`` module; ImportError with the installation hint when it is not installed."""
    try:
        import mujoco
    except ImportError:
        raise ImportError(MUJOCO_HINT) from None
    return mujoco


class _Passive:
    """The forces MuJoCo has no element for, as its passive-force callback (see the module notes).

    Adds to ``qfrc_passive`` the qbMove spring torques ``-tau_e(q - theta_e)`` (Sec. IV-B;
    ``theta_e`` is the actuator's ``ctrl`` at a joint driven by its motor equilibrium, else zero)
    and the laboratory's joint friction, both by the library's compiled laws
    (:func:`compliant_ilc.model.kernels.net_force` without the bias,
    :func:`compliant_ilc.model.kernels.apply_friction`). Acts only on its own model (MuJoCo's
    callbacks are global).
    """

    def __init__(self, model, arm: ArmParams, packed: PackedArm, fric: Friction):
        self.address = model._address
        self.packed = packed
        self.eq = packed.eq
        self.springs = arm.elastic == "qbmove"
        self.fric = fric if fric.coulomb.shape[0] > 0 else None
        self.zero_n, self.zero_m, self.f = np.zeros(arm.n), np.zeros(arm.m), np.zeros(arm.n)

    def __call__(self, m, d) -> None:
        if m._address != self.address:
            return
        f = self.f
        if self.springs:
            u = d.ctrl if self.eq else self.zero_m  # a torque input is MuJoCo's motor
            net_force(d.qpos, u, self.zero_n, self.packed, f)
        else:
            f[:] = 0.0
        if self.fric is not None:
            apply_friction(d.qvel, self.fric, f)
        d.qfrc_passive[:] += f


class MujocoArm(SimulatedArm):
    """An arm simulated by MuJoCo as the plant, under the library's in-trial feedback.

    The constructor takes the arguments of :class:`~compliant_ilc.simulate.plant.SimulatedArm`
    and ``substeps``; ``run`` and ``continuation`` return :class:`Trial` objects whose
    states and accelerations are MuJoCo's. See the module notes for how a sample is split between
    the controller and MuJoCo.

    Parameters
    ----------
    arm : ArmParams
        The simulated arm; MuJoCo's model is ``arm.to_mjcf(dt=dt / substeps)`` (``mjcf``).
    reference : array_like, shape (K, 3, m)
        y_d and its first two derivatives at the samples; fixes K.
    dt : float
        Sample time [s]: the input is held over each sample.
    output : "tip" or array_like
        Output weights (see :func:`~compliant_ilc.system.output.output_matrix`).
    feedback : Feedback, optional
        In-trial feedback (eq. 7); ``None`` runs open loop.
    nominal : ArmParams, optional
        The controller's model for ``Gamma = D^{-1}`` (default the arm itself).
    noise : float
        Standard deviation [rad] of Gaussian noise on each measured joint position.
    seed : int or numpy.random.Generator
        Noise of successive trials, drawn as by :class:`SimulatedArm` (the same noise for the same seed).
    q0, qd0 : array_like, shape (n,), optional
        Initial state of every trial (default hanging at rest).
    qmax, qdmax : float
        A trial stops with status ``"blowup"`` when any ``|q_i|`` [rad] or ``|qd_i|`` [rad/s] exceeds these.
    lab : Lab or {"ideal", "testbed"}, optional
        Laboratory effects of every trial (:class:`~compliant_ilc.system.lab.Lab`), as in
        :class:`SimulatedArm`: the sensing, controller and servo effects are the compiled
        sample's, the joint friction is added to MuJoCo's passive forces in every RK4 stage (it
        is not part of the MJCF). ``None``: an ideal laboratory.
    substeps : int
        MuJoCo RK4 steps per sample (step ``dt / substeps``); 1 takes the steps of the library's simulator.

    Raises
    ------
    ImportError
        When MuJoCo is not installed (with the installation hint).
    ValueError
        For the arguments :class:`SimulatedArm` refuses, a ``substeps`` that is not a positive
        integer, and an arm the MJCF cannot express (``to_mjcf``).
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
        substeps: int = 1,
    ):
        self.substeps = positive_int("substeps", substeps)
        import_mujoco()
        super().__init__(
            arm,
            reference=reference,
            dt=dt,
            output=output,
            feedback=feedback,
            nominal=nominal,
            noise=noise,
            seed=seed,
            q0=q0,
            qd0=qd0,
            qmax=qmax,
            qdmax=qdmax,
            lab=lab,
        )
        self.mjcf = to_mjcf(arm, dt=self.dt / self.substeps)
        self._mj: tuple | None = None

    # MuJoCo's model and data are rebuilt from the MJCF after unpickling (a checkpointed run)
    def __getstate__(self):
        state = dict(self.__dict__)
        state["_mj"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        # unpickled arrays are writable; read-only, as pack() makes them, they keep the compiled
        # sample's signature (a writable one would be compiled once more)
        self._packs = tuple(read_only(packed) for packed in self._packs)

    def _engine(self):
        if self._mj is None:
            mujoco = import_mujoco()
            model = mujoco.MjModel.from_xml_string(self.mjcf)
            data = mujoco.MjData(model)
            fric = self._setup.lab_params.friction
            needed = self.arm.elastic == "qbmove" or fric.coulomb.shape[0] > 0
            passive = _Passive(model, self.arm, self._packs[0], fric) if needed else None
            self._mj = (mujoco, model, data, passive)
        return self._mj

    @property
    def model(self):
        """MuJoCo's ``MjModel`` of the arm (built from ``mjcf`` on first use)."""
        return self._engine()[1]

    def _trial(self, setup: TrialSetup, uff: np.ndarray, *, rng=None) -> Trial:
        """The trial loop: the compiled controller per sample, MuJoCo's RK4 over it (module notes)."""
        mujoco, model, data, passive = self._engine()
        K, m = uff.shape
        n = self.arm.n
        rng = self._rng if rng is None else rng
        W = _noise(rng, self._noise, K, n)  # the encoder noise, then the input noise (as SimulatedArm)
        V = _lab_noise(rng, setup.lab, K, m)
        w = _lab.lab_initial(setup.lab_params, setup.q0, uff[0])
        nw = w.shape[0]
        Q, QD, QDD, QM = np.empty((K, n)), np.empty((K, n)), np.empty((K, n)), np.empty((K, n))
        YM, U, UFB, WR = np.empty((K, 3, m)), np.empty((K, m)), np.empty((K, m)), np.empty((K, nw))
        UA = np.empty((K, m))
        loop = _g.loop_params(*self._packs, setup.law, setup.lab_params, setup.dt)
        yd, qmax, qdmax = setup.yd, setup.qmax, setup.qdmax
        q, qd, z = setup.q0.copy(), setup.qd0.copy(), setup.z0.copy()
        qn, qdn, zn, wn = np.empty(n), np.empty(n), np.empty((3, m)), np.empty(nw)
        qm, qdd, qc = np.empty(n), np.empty(n), np.empty(n)
        uk, ydk, vk, ym = np.empty(m), np.empty((3, m)), np.empty(m), np.empty((3, m))
        u, ufb = np.empty(m), np.empty(m)
        # the argument groups of the sample, built once: the loop refills their arrays
        state, nxt = _g.LoopState(q, qd, z, w), _g.LoopState(qn, qdn, zn, wn)
        inputs, outs = _g.SampleInputs(qm, uk, ydk, vk), _g.SampleOutputs(u, ufb, qdd, ym, qc)
        work = _g.sample_work(n, m)
        shaped = bool(setup.lab_params.shaped)
        ucmd = work.command  # the command before the servo, written by the sample when the laboratory shapes it
        sample = _k.closed_loop_sample
        pins = ((), ())  # the general sample (sizes not pinned)
        forward, rk4 = mujoco.mj_forward, mujoco.mj_RungeKutta
        qbound, qdbound = qmax * qmax, qdmax * qdmax
        mujoco.mj_resetData(model, data)
        data.qpos[:] = q
        data.qvel[:] = qd
        previous = mujoco.get_mjcb_passive() if passive is not None else None
        if passive is not None:
            mujoco.set_mjcb_passive(passive)
        status, last = 0, -1
        try:
            for k in range(K):
                np.add(q, W[k], out=qm)
                uk[:] = uff[k]
                ydk[:] = yd[k]
                vk[:] = V[k]
                WR[k] = w
                st = sample(loop, state, inputs, nxt, outs, work, False, pins)
                if st > 0:
                    status = st
                    break
                data.ctrl[:] = u
                forward(model, data)
                Q[k], QD[k], QDD[k], QM[k], YM[k] = q, qd, data.qacc, qc, ym
                UA[k] = u
                if shaped:
                    U[k] = ucmd
                    np.subtract(ucmd, uk, out=UFB[k])
                else:
                    U[k], UFB[k] = u, ufb
                last = k
                z[:] = zn
                w[:] = wn
                if k == K - 1:
                    break
                rk4(model, data, 4)
                for _ in range(self.substeps - 1):
                    forward(model, data)
                    rk4(model, data, 4)
                q[:] = data.qpos
                qd[:] = data.qvel
                # one dot product each: within the bounds (and finite) unless the sum of squares says otherwise
                if not (q @ q <= qbound and qd @ qd <= qdbound):
                    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
                        status = 1
                        break
                    if np.max(np.abs(q)) > qmax or np.max(np.abs(qd)) > qdmax:
                        status = 2
                        break
        finally:
            if passive is not None:
                mujoco.set_mjcb_passive(previous)
        return _mujoco_trial(setup, (Q, QD, QDD, QM, YM, U, UFB, WR, UA), status, last)


def _mujoco_trial(setup: TrialSetup, records, status, last) -> Trial:
    """The :class:`Trial` of a MuJoCo run, cut at the last valid sample (as the simulator's)."""
    Q, QD, QDD, QM, YM, U, UFB, WR, UA = (a[: last + 1] for a in records)
    C, t = setup.C, setup.t
    code = _STATUS.get(int(status), "error")
    msg = "" if status == 0 else f"stopped at t = {t[max(last, 0)]:.3f} s: {_k.STATUS_MESSAGES[int(status)]}"
    Y = np.stack([Q @ C.T, QD @ C.T, QDD @ C.T], axis=1)
    return Trial(
        t=t[: last + 1].copy() if last + 1 < t.shape[0] else t,
        q=Q,
        qd=QD,
        qdd=QDD,
        y=Y,
        y_measured=YM,
        u=U,
        u_fb=UFB,
        status=code,
        message=msg,
        q_measured=QM,
        velocities_measured=not setup.measured,
        lab_state=WR if setup.lab is not None else None,
        u_applied=None if setup.lab is None or np.array_equal(UA, U) else UA,
    )
