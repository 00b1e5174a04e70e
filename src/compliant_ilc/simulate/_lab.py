"""The laboratory (:class:`~compliant_ilc.system.lab.Lab`) as the closed-loop sample reads it.

:func:`lab_params` gives the :class:`LabParams` of :func:`.kernels.closed_loop_sample`: the
controller period and delay in samples, the servo's exact one-sample decay, the input range,
the servo's largest change per sample, flags, the encoder step and the joint friction. The
laboratory's memory ``w`` (:func:`lab_size`) holds,
in order, the servo positions (m, with a servo lag or rate limit), the delay line of measured
joint angles (delay x n, newest first), the held command (m) and the tick counter (1), the
last two with a controller period of more than one sample. Everything but the counter is part
of the state vector of the sensitivities (:func:`lab_exposed`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..model.kernels import Friction
from ..model.params import ArmParams
from ..system.lab import Lab


class LabParams(NamedTuple):
    """The laboratory's effects as the closed-loop sample applies them (:func:`lab_params`)."""

    period: int
    """Controller period [samples]: the law runs at every ``period``-th sample (1: every sample)."""
    servo_decay: float
    """The servo's exact decay over one sample, ``exp(-omega_s dt)`` (0: no lag)."""
    lo: np.ndarray
    """(m,): lower end of the input range [N m or rad] (-inf: none)."""
    hi: np.ndarray
    """(m,): upper end of the input range (inf: none)."""
    rate_step: float
    """The servo's largest change of the input in one sample (inf: no rate limit)."""
    shaped: bool
    """The applied input differs from the command: a servo, an input range or input noise."""
    servo: bool
    """A servo lag or rate limit, whose positions are part of the memory ``w``."""
    delay: int
    """Measurement delay [samples]."""
    encoder_step: float
    """Encoder resolution [rad] the measured angles are rounded to (0: exact)."""
    friction: Friction
    """The joint friction (empty arrays: none)."""
    noisy: bool
    """Noise is added to the applied input."""


def lab_params(lab: Lab | None, arm: ArmParams, dt: float) -> LabParams:
    """The :class:`LabParams` of ``lab`` on ``arm`` at sample time ``dt`` [s]; None: no effect."""
    m, n = arm.m, arm.n
    if lab is None:
        lab = Lab()  # every field at its default: no effect
    period = lab.samples("controller_period", dt) if lab.controller_period > 0.0 else 1
    delay = lab.samples("delay", dt)
    lo, hi = lab.input_range(arm.input)
    servo = math.isfinite(lab.servo_bandwidth) or math.isfinite(lab.servo_rate)
    limited = math.isfinite(lo) or math.isfinite(hi)
    noisy = lab.input_noise > 0.0
    fc, fv = lab.friction(n)
    frictionless = not (np.any(fc) or np.any(fv))
    if frictionless:
        fc, fv = np.empty(0), np.empty(0)  # empty arrays: no friction term in the RK4 stages
    friction = Friction(fc, fv, 1.0 if frictionless else float(lab.friction_velocity))
    return LabParams(
        period=int(period),
        servo_decay=float(math.exp(-lab.servo_bandwidth * dt)),
        lo=np.full(m, lo),
        hi=np.full(m, hi),
        rate_step=float(lab.servo_rate * dt),
        shaped=bool(servo or limited or noisy),
        servo=bool(servo),
        delay=int(delay),
        encoder_step=float(lab.encoder_resolution),
        friction=friction,
        noisy=bool(noisy),
    )


def lab_size(lab: LabParams, n: int, m: int) -> int:
    """Length nw of the laboratory's memory ``w`` (:func:`lab_params`)."""
    return (m if lab.servo else 0) + lab.delay * n + (m + 1 if lab.period > 1 else 0)


def lab_exposed(lab: LabParams, n: int, m: int) -> int:
    """Components of ``w`` in the sensitivities' state vector: all but the tick counter."""
    return lab_size(lab, n, m) - (1 if lab.period > 1 else 0)


def lab_initial(lab: LabParams, q0: np.ndarray, u0: np.ndarray) -> np.ndarray:
    """The memory at the start of a trial: servo at the first input ``u0`` (m,) in range, the delay
    line full of the encoder's reading of ``q0`` (n,), the command ``u0`` held, the counter at 0."""
    period, lo, hi, servo, delay, qstep = lab.period, lab.lo, lab.hi, lab.servo, lab.delay, lab.encoder_step
    n, m = q0.shape[0], u0.shape[0]
    w = np.zeros(lab_size(lab, n, m))
    ns = m if servo else 0
    if servo:
        w[:m] = np.clip(u0, lo, hi)
    if delay:
        qr = qstep * np.floor(q0 / qstep + 0.5) if qstep > 0.0 else q0
        w[ns : ns + delay * n] = np.tile(qr, delay)
    if period > 1:
        w[ns + delay * n : ns + delay * n + m] = u0
    return w


def lab_history(
    lab: LabParams, Q: np.ndarray, U: np.ndarray, QM: np.ndarray | None = None, *, start: np.ndarray | None = None
) -> np.ndarray:
    """The memory along a recorded trial (K, nw), rebuilt from its angles and commands.

    ``Q`` (K, n) joint angles, ``U`` (K, m) the controller's commands (a record's ``u``),
    ``QM`` the angles as the encoder read them (default ``Q`` rounded to the encoder's step),
    ``start`` (m,) the input the servo started at (:func:`lab_initial`: the first feedforward
    sample; default ``U[0]``). Exact: the servo is run over the commands with the sample's
    arithmetic (exact lag, rate limit, range), the delay line holds the encoder's readings and
    the held command is the command of the last tick.
    """
    period, a_servo, lo, hi, rate_step = lab.period, lab.servo_decay, lab.lo, lab.hi, lab.rate_step
    servo, delay, qstep = lab.servo, lab.delay, lab.encoder_step
    Q = np.asarray(Q, dtype=float)
    U = np.asarray(U, dtype=float)
    K, n = Q.shape
    m = U.shape[1]
    u0 = U[0] if start is None else np.asarray(start, dtype=float)
    W = np.zeros((K, lab_size(lab, n, m)))
    ns = m if servo else 0
    if servo:
        for r in range(m):
            lo_r, hi_r, a = float(lo[r]), float(hi[r]), float(a_servo)
            col = U[:, r].tolist()
            out = [0.0] * K
            prev = min(max(float(u0[r]), lo_r), hi_r)
            for k in range(K):
                out[k] = prev
                c = col[k]
                v = c + (prev - c) * a
                if v - prev > rate_step:
                    v = prev + rate_step
                elif v - prev < -rate_step:
                    v = prev - rate_step
                prev = min(max(v, lo_r), hi_r)
            W[:, r] = out
    if delay:
        if QM is None:
            QM = qstep * np.floor(Q / qstep + 0.5) if qstep > 0.0 else Q
        for j in range(delay):
            rows = np.arange(K) - 1 - j
            W[:, ns + j * n : ns + (j + 1) * n] = QM[np.maximum(rows, 0)]
    if period > 1:
        oh = ns + delay * n
        ks = np.arange(K)
        W[:, oh : oh + m] = U[np.maximum((ks - 1) // period * period, 0)]
        W[0, oh : oh + m] = u0
        W[:, oh + m] = ks % period
    return W
