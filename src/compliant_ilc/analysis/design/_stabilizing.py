"""The ``"stabilizing"`` strategy of :func:`~compliant_ilc.analysis.design.feedback.design_feedback`.

The paper's feedback ``Gamma_fb = D^{-1}`` destabilizes the upright when the output's zero
dynamics there are unstable (the tip angle of the paper's arm). This strategy finds a low-gain
output feedback of the paper's form with the opposite sign, ``Gamma = s D^{-1}`` with ``s < 0``,
from the eigenvalues of the sampled closed loop linearized at the upright (the nominal arm and
perturbed copies of it), within Proposition 1's stiffness bound when it can.
By default Gamma is frozen at its upright value: along a swing of the 3-DoF arm the tip
output's D(x) crosses zero, where ``s D^{-1}(x)`` explodes. The forms of the paper's feedback
the strategies share (:func:`scaled_feedback`, :func:`constant_form`) are here too.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.optimize

from ..._checks import choice, finite_float, float_tuple, positive_int
from ...model.kernels import decoupling, pack
from ...model.params import ArmParams
from ...simulate.sensitivity import SampledLoop
from ...system.feedback import Feedback
from ...system.output import describe_output, output_matrix
from .._results import _fmt_stiffness, _fmt_within, within_beta
from ..linear import _upright_poles, upright_zeros


def _paper_form(k, ups0, mode, bandwidth) -> Feedback:
    """Feedback(Ups, "dinv", s) with effective gains k (all <= 0, k_0 < 0) and Ups_0 = ups0."""
    rho = k[0] / ups0
    return Feedback(
        gains=(ups0, k[1] / rho, k[2] / rho), gamma="dinv", scale=rho / (1.0 - k[2]), mode=mode, bandwidth=bandwidth
    )


def constant_form(fb: Feedback, nominal: ArmParams, C) -> Feedback:
    """``fb`` (gamma="dinv") with Gamma frozen at its upright value ``s D^{-1}(x_up, u_eq)``."""
    nominal = fb.law_model(nominal)  # the model whose D the law inverts
    q_up = nominal.upright()
    u_eq = nominal.equilibrium_input(q_up)
    m = nominal.m
    D = np.empty((m, m))
    if not decoupling(q_up, np.asarray(u_eq, float), np.ascontiguousarray(C, dtype=float), pack(nominal), D):
        raise ValueError("the nominal mass matrix is not positive definite at the upright")
    return Feedback(
        gains=fb.gains,
        gamma=fb.scale * np.linalg.inv(D),
        scale=1.0,
        mode=fb.mode,
        bandwidth=fb.bandwidth,
        model=fb.model,
    )


def scaled_feedback(fb: Feedback, c: float) -> Feedback:
    """``fb`` with its Gamma multiplied by ``c``."""
    if isinstance(fb.gamma, str):
        return dataclasses.replace(fb, scale=fb.scale * c)
    return dataclasses.replace(fb, gamma=np.asarray(fb.gamma, dtype=float) * c)


def _effective(fb: Feedback) -> np.ndarray:
    s = fb.scale
    return np.array([s * g for g in fb.gains]) / (1.0 + s * fb.gains[2])


def design(nominal: ArmParams, output, beta: float, options) -> dict:
    """The fields of the stabilizing design (:class:`~compliant_ilc.analysis.design.feedback.FeedbackDesign`).

    A low-gain output feedback of the paper's form with the opposite sign that holds the upright.

    Parameters
    ----------
    nominal : ArmParams
        The controller's model (the design never sees the plant).
    output : "tip" or array_like, shape (m, n)
        Output weights or matrix.
    beta : float
        Bound on Proposition 1's stiffness change ``|S d tau_fb/dq|`` at the upright [N m/rad].
    options : StabilizingOptions

    Returns
    -------
    dict
        The fields of the :class:`FeedbackDesign`.

    Raises
    ------
    ValueError
        When no feedback of this form stabilizes the nominal arm's upright.

    Notes
    -----
    ``u_fb = s D^{-1}(x) sum_i Ups_i (y_d^(i) - y^(i))`` with ``s < 0`` and y'' resolved through
    ``P = 1 + s Ups_2`` (eqs. 33-34) acts through the effective gains
    ``k_i = s Ups_i / (1 + s Ups_2)``. The poles are those of the sampled loop (RK4 plant, input
    held over a sample), ``ln(lambda) / dt``. Among the scale scan of ``fb_gains``, the
    ``candidates`` and Nelder-Mead searches over ``log |k|``, the choice is: the largest
    worst-case margin with the stiffness change within beta; if none is robustly stable within
    beta, the smallest stiffness change among the robustly stable ones; else the most stable.
    """
    o = options
    gains, mode, bandwidth, dt, uncertainty = o.fb_gains, o.mode, o.bandwidth, o.dt, o.uncertainty
    draws, seed, margin, gamma, candidates = o.draws, o.seed, o.margin, o.gamma, o.candidates
    C = output_matrix(nominal, output) if isinstance(output, str) else np.atleast_2d(np.asarray(output, dtype=float))
    gains = float_tuple("fb_gains", gains, length=3, nonnegative=True)
    if gains[0] <= 0.0:
        raise ValueError(f"fb_gains[0] (Ups_0) must be positive, got {gains!r}")
    choice("mode", mode, ("model", "measured"))
    beta = finite_float("beta", beta, nonnegative=True)
    uncertainty = finite_float("uncertainty", uncertainty, nonnegative=True)
    if uncertainty >= 1.0:
        raise ValueError(f"uncertainty must be in [0, 1), got {uncertainty!r}")
    draws = positive_int("draws", draws, minimum=0)
    margin = finite_float("margin", margin, nonnegative=True)
    choice("gamma", gamma, ("constant", "dinv"))
    rng = np.random.default_rng(seed)
    plants = [nominal] + ([nominal.perturbed(rng, uncertainty) for _ in range(draws)] if uncertainty > 0 else [])
    loops = [SampledLoop(p, nominal, C, None, dt) for p in plants]
    zeros = upright_zeros(nominal, C)
    seen: dict = {}

    def evaluate(k):
        key = tuple(np.round(np.log(np.abs(k) + 1e-300), 10))
        if key in seen:
            return seen[key]
        fb = _paper_form(k, gains[0], mode, bandwidth)
        worst, nom_a = -math.inf, math.inf
        for i, lp in enumerate(loops):
            lp.set_feedback(fb)
            try:
                a = float(np.max(_upright_poles(lp).real))
            except (ValueError, np.linalg.LinAlgError):
                a = math.inf
            a = a if math.isfinite(a) else math.inf
            worst = max(worst, a)
            if i == 0:
                nom_a = a
                if not math.isfinite(a):
                    worst = math.inf
                    break
        st = loops[0].upright_stiffness() if math.isfinite(nom_a) else math.inf
        seen[key] = (worst, nom_a, st, fb, np.asarray(k, float))
        return seen[key]

    def pick():
        ev = list(seen.values())
        ok = [e for e in ev if e[0] < -margin and within_beta(e[2], beta)]
        if ok:
            return min(ok, key=lambda e: e[0]), True
        ok = [e for e in ev if e[0] < -margin]
        if ok:
            return min(ok, key=lambda e: e[2]), False
        ok = [e for e in ev if e[1] < 0.0]
        return (min(ok, key=lambda e: e[0]), False) if ok else (None, False)

    smax = 0.6 / gains[2] if gains[2] > 0 else 10.0
    for sc in -np.geomspace(1e-3 * smax, smax, 40):
        evaluate(np.array(gains) * sc / (1.0 + sc * gains[2]))
    for fb in candidates:
        if isinstance(fb, Feedback) and isinstance(fb.gamma, str) and fb.scale < 0 and fb.gains[0] > 0:
            evaluate(_effective(fb))
    best, within = pick()

    lo, hi = math.log(1e-4), math.log(1e3)

    def search(cost, start):
        def f(v):
            if np.any(v < lo) or np.any(v > hi):
                return 1e6
            e = evaluate(-np.exp(v))
            val = cost(e)
            return val if math.isfinite(val) else 1e6

        v0 = np.clip(np.log(np.maximum(np.abs(start), 1e-4)), lo, hi)
        r = scipy.optimize.minimize(f, v0, method="Nelder-Mead", options=dict(maxiter=300, xatol=1e-3, fatol=1e-5))
        return r

    starts = [best[4]] if best is not None else []
    if not within:
        # a coarse grid of effective gains, screened on the nominal arm alone; the most stable
        # ones start the searches
        screened = []
        lp = loops[0]
        for k0 in np.geomspace(0.3, 100.0, 11):
            for k1 in np.concatenate([[1e-3], np.geomspace(0.1, 30.0, 6)]):
                for k2 in (1e-3, 0.1, 0.3, 0.6, 1.0, 2.0):
                    k = -np.array([k0, k1, k2])
                    lp.set_feedback(_paper_form(k, gains[0], mode, bandwidth))
                    try:
                        a = float(np.max(_upright_poles(lp).real))
                    except (ValueError, np.linalg.LinAlgError):
                        continue
                    if math.isfinite(a):
                        screened.append((a, k))
        screened.sort(key=lambda e: e[0])
        for _, k in screened[:4]:
            evaluate(k)
            starts.append(k)
    for k0 in starts:
        search(lambda e: e[0] + 10.0 * max(0.0, e[2] - beta), k0)
    best, within = pick()
    if not within and best is not None:
        search(lambda e: e[2] + 100.0 * max(0.0, e[0] + margin), best[4])
        best, within = pick()
    if best is None or not best[1] < 0.0:
        raise ValueError(
            "no output feedback of the form s D^-1 sum Ups_i e^(i) with s < 0 stabilizes the upright "
            f"of the nominal {nominal.n}-link arm for the output {describe_output(C)}: choose another "
            "output (output=...) or another learning law (method=...)"
        )
    worst, nom_a, st, fb, k = best
    if gamma == "constant":
        fb = constant_form(fb, nominal, C)
    return dict(
        feedback=fb,
        stable=bool(nom_a < 0.0),
        within_beta=within_beta(st, beta),
        margin=-float(worst),
        stiffness=float(st),
        beta=beta,
        evaluated=len(seen),
        effective_gains=k,
        abscissa=float(nom_a),
        robust_abscissa=float(worst),
        zeros=zeros,
    )


def summary(d) -> str:
    """The design in one sentence: the feedback, its abscissas and its stiffness change."""
    fb = d.feedback
    g = ", ".join(f"{x:.4g}" for x in fb.gains)
    k = ", ".join(f"{x:.3g}" for x in d.effective_gains)
    if isinstance(fb.gamma, str):
        gam = f"Gamma = {fb.scale:.4g} D^-1(x)"
    else:
        g0 = np.atleast_2d(np.asarray(fb.gamma, dtype=float))[0, 0]
        gam = f"Gamma = {g0:.4g} (s D^-1 at the upright, held constant)"
    s = (
        f"Stabilizing output feedback of the paper's form with the opposite sign: {gam}, "
        f"Ups = [{g}] (effective gains [{k}]); closed-loop abscissa at the upright {d.abscissa:.3g} 1/s, "
        f"worst over the design's perturbed models {d.robust_abscissa:.3g} 1/s; "
        f"|S d tau_fb/dq| = {_fmt_stiffness(d.stiffness, d.beta)} N m/rad at the upright"
    )
    return s + (
        f" {_fmt_within(d.stiffness, d.beta)}."
        if d.within_beta
        else f" > beta = {d.beta:g}: no robustly stabilizing gains within beta were found."
    )


def to_dict(d) -> dict:
    """``feedback`` as ``{gains, gamma, scale, mode, bandwidth}`` (gamma ``"dinv"`` or a nested
    list), ``effective_gains``, ``abscissa`` and ``robust_abscissa`` [1/s] (None if infinite),
    ``stiffness`` and ``beta`` [N m/rad], ``zeros`` as ``[[re, im], ...]``, ``stable`` and
    ``within_beta`` (bool)."""

    def floats(a):
        a = np.asarray(a, dtype=float)
        return np.where(np.isfinite(a), a, None).tolist()

    fb = d.feedback
    z = np.asarray(d.zeros, dtype=complex).ravel()
    return dict(
        stable=d.stable,
        within_beta=d.within_beta,
        feedback=dict(
            gains=floats(fb.gains),
            gamma=fb.gamma if isinstance(fb.gamma, str) else floats(fb.gamma),
            scale=floats(fb.scale),
            mode=str(fb.mode),
            bandwidth=floats(fb.bandwidth),
        ),
        effective_gains=floats(d.effective_gains),
        abscissa=floats(d.abscissa),
        robust_abscissa=floats(d.robust_abscissa),
        stiffness=floats(d.stiffness),
        beta=floats(d.beta),
        zeros=floats(np.stack([z.real, z.imag], axis=-1)),
    )
