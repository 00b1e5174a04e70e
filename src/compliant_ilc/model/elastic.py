"""Elastic joint laws: linear springs and the qbMove Advanced law (Sec. IV-B).

Every law is written as ``tau_e(delta) = A * phi(kappa * delta) / kappa`` per joint,
with ``delta = q - theta_e`` the spring deflection [rad]:

* linear spring: ``kappa = 0`` and ``tau_e = A * delta`` (``A`` is the stiffness K [N m/rad]);
* qbMove Advanced: ``tau_e = 2 iota cosh(kappa theta_s) sinh(kappa delta)`` [N m], so
  ``A = 2 iota cosh(kappa theta_s)`` [N m] and the stiffness is
  ``sigma = 2 kappa iota cosh(kappa theta_s) cosh(kappa delta)`` [N m/rad].

The pair ``(A, kappa)`` per joint is what the compiled kernels consume.
"""

from __future__ import annotations

import numpy as np

from .._checks import finite_float

#: qbMove Advanced shape constant kappa [1/rad] (Sec. IV-B).
QBMOVE_KAPPA = 6.7328
#: qbMove Advanced torque constant iota [N m] (Sec. IV-B).
QBMOVE_IOTA = 0.0222


def qbmove_stiffness(theta_s: float) -> float:
    """Stiffness at zero deflection [N m/rad] of a qbMove Advanced with preset ``theta_s``.

    Parameters
    ----------
    theta_s : float
        Stiffness preset [rad] (20 deg gives about 1.57 N m/rad, 16 deg about 1.0 N m/rad).

    Notes
    -----
    ``sigma(0) = 2 kappa iota cosh(kappa theta_s)`` (Sec. IV-B).
    """
    theta_s = finite_float("theta_s", theta_s)
    return 2.0 * QBMOVE_KAPPA * QBMOVE_IOTA * float(np.cosh(QBMOVE_KAPPA * theta_s))


def qbmove_preset(stiffness: float) -> float:
    """Preset ``theta_s`` [rad] >= 0 that gives ``stiffness`` [N m/rad] at zero deflection.

    The inverse of :func:`qbmove_stiffness`; the smallest reachable stiffness is
    ``2 kappa iota`` (about 0.299 N m/rad, at ``theta_s = 0``).
    """
    stiffness = finite_float("stiffness", stiffness, positive=True)
    smin = 2.0 * QBMOVE_KAPPA * QBMOVE_IOTA
    if stiffness < smin:
        raise ValueError(f"stiffness must be at least {smin:.4f} N m/rad for a qbMove Advanced, got {stiffness!r}")
    return float(np.arccosh(stiffness / smin) / QBMOVE_KAPPA)


def elastic_torque(delta, coeff, kappa):
    """Elastic torque [N m] at deflection ``delta`` [rad] for per-joint ``(coeff, kappa)``."""
    delta = np.asarray(delta, dtype=float)
    lin = kappa == 0.0
    safe = np.where(lin, 1.0, kappa)
    with np.errstate(over="ignore"):  # a deflection far beyond the spring's range: inf, as IEEE says
        return np.where(lin, coeff * delta, coeff * np.sinh(safe * delta))


def elastic_stiffness(delta, coeff, kappa):
    """Elastic stiffness d tau_e / d delta [N m/rad] at deflection ``delta`` [rad]."""
    delta = np.asarray(delta, dtype=float)
    lin = kappa == 0.0
    with np.errstate(over="ignore"):  # a deflection far beyond the spring's range: inf, as IEEE says
        return np.where(lin, coeff, coeff * kappa * np.cosh(kappa * delta))


def elastic_energy(delta, coeff, kappa):
    """Elastic potential energy [J] per joint, zero at zero deflection."""
    delta = np.asarray(delta, dtype=float)
    lin = kappa == 0.0
    safe = np.where(lin, 1.0, kappa)
    return np.where(lin, 0.5 * coeff * delta**2, coeff * (np.cosh(safe * delta) - 1.0) / safe)


def elastic_deflection(tau, coeff, kappa):
    """Deflection [rad] at which the spring exerts ``tau`` [N m] (inverse of :func:`elastic_torque`)."""
    tau = np.asarray(tau, dtype=float)
    lin = kappa == 0.0
    safe = np.where(lin, 1.0, kappa)
    return np.where(lin, tau / coeff, np.arcsinh(tau / coeff) / safe)
