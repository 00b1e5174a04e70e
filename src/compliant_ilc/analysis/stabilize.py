"""Upright poles and zeros of the sampled closed loop, and a stabilizing feedback for non-minimum-phase outputs.

The paper's feedback ``Gamma_fb = D^{-1}`` destabilizes the upright when the output's zero
dynamics there are unstable (the tip angle of the paper's arm). :func:`stabilizing_feedback`
finds a low-gain output feedback of the paper's form with the opposite sign, ``Gamma = s D^{-1}``
with ``s < 0``, from the eigenvalues of the sampled closed loop linearized at the upright (the
nominal arm and perturbed copies of it), within Proposition 1's stiffness bound when it can.
By default Gamma is frozen at its upright value: along a swing of the 3-DoF arm the tip
output's D(x) crosses zero, where ``s D^{-1}(x)`` explodes.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from .._checks import choice, finite_float, float_tuple, positive_int
from ..model.kernels import decoupling, pack
from ..model.params import ArmParams
from ..simulate.sensitivity import SampledLoop
from ..system.feedback import Feedback
from ._results import Summarized
from .feedback_design import design_feedback
from .linear import linearize, zero_dynamics

__all__ = ["StabilizingDesign", "stabilizing_feedback", "upright_zeros", "closed_loop_upright_poles", "scaled_feedback"]


def _upright_poles(loop: SampledLoop) -> np.ndarray:
    """Continuous-equivalent closed-loop poles ln(lambda)/dt of the sampled loop at the upright."""
    lam = np.linalg.eigvals(loop.equilibrium_step_matrix())
    with np.errstate(divide="ignore"):
        return np.log(lam.astype(complex)) / loop.dt


def closed_loop_upright_poles(
    plant: ArmParams, C, feedback: Feedback | None, *, nominal: ArmParams | None = None, dt: float = 1e-3
) -> np.ndarray:
    """Poles [1/s] of the sampled closed loop linearized at the upright, ``ln(lambda) / dt``.

    Parameters
    ----------
    plant : ArmParams
        The arm whose dynamics close the loop.
    C : array_like, shape (m, n)
        Output matrix.
    feedback : Feedback or None
        The in-trial feedback (None: open loop).
    nominal : ArmParams, optional
        The controller's model for ``Gamma = D^{-1}`` (default: the plant).
    dt : float
        Sample time [s].

    Returns
    -------
    ndarray, shape (nx,)
        Complex poles; the loop is stable when every real part is negative. In measured mode
        the three filter states per output are included.
    """
    nominal = plant if nominal is None else nominal
    return _upright_poles(SampledLoop(plant, nominal, np.atleast_2d(np.asarray(C, float)), feedback, dt))


def upright_zeros(arm: ArmParams, C) -> np.ndarray:
    """Transmission zeros [1/s] of y = C q linearized at the upright (open loop), largest real part first.

    The finite generalized eigenvalues of the Rosenbrock pencil of the analytic linearization
    (:func:`~compliant_ilc.analysis.linear.zero_dynamics` with ``method="pencil"``). A zero with
    positive real part makes the output non-minimum phase (Assumption A6 fails).
    """
    z = zero_dynamics(linearize(arm, output=np.atleast_2d(np.asarray(C, dtype=float))), method="pencil").eigenvalues
    return z[np.argsort(-z.real)]


# ---------------------------------------------------------------------------------------------
# stabilizing feedback design


@dataclass(frozen=True)
class StabilizingDesign(Summarized):
    """Outcome of :func:`stabilizing_feedback`.

    Attributes
    ----------
    feedback : Feedback
        The designed feedback: ``gamma="dinv"`` with ``scale < 0``, or its constant form
        ``gamma = s D^{-1}(x_up)``.
    effective_gains : ndarray, shape (3,)
        ``k_i = s Ups_i / (1 + s Ups_2)``, through which alone the gains act (eq. 33).
    abscissa : float
        Largest real part [1/s] of the closed-loop poles at the upright with the nominal arm as plant.
    robust_abscissa : float
        The same, maximized over the nominal arm and its perturbed copies (the design's plants).
    stiffness : float
        Proposition 1's ``max |S d tau_fb / dq|`` at the nominal upright [N m/rad].
    beta : float
        The stiffness bound the design aimed at [N m/rad].
    zeros : ndarray
        Transmission zeros [1/s] of the output at the upright (open loop).
    stable : bool
        Property: the closed loop at the nominal upright is asymptotically stable.
    within_beta : bool
        Property: the stiffness change at the upright is within beta.
    """

    feedback: Feedback
    effective_gains: np.ndarray
    abscissa: float
    robust_abscissa: float
    stiffness: float
    beta: float
    zeros: np.ndarray

    @property
    def within_beta(self) -> bool:
        """The stiffness change at the upright is within beta (Proposition 1)."""
        return bool(self.stiffness <= self.beta * (1.0 + 1e-4))

    @property
    def stable(self) -> bool:
        """The designed feedback makes the nominal arm's upright asymptotically stable (abscissa < 0)."""
        return bool(self.abscissa < 0.0)

    def summary(self) -> str:
        """The design in one sentence: the feedback, its abscissas and its stiffness change.

        Returns
        -------
        str
        """
        fb = self.feedback
        g = ", ".join(f"{x:.4g}" for x in fb.gains)
        k = ", ".join(f"{x:.3g}" for x in self.effective_gains)
        if isinstance(fb.gamma, str):
            gam = f"Gamma = {fb.scale:.4g} D^-1(x)"
        else:
            g0 = np.atleast_2d(np.asarray(fb.gamma, dtype=float))[0, 0]
            gam = f"Gamma = {g0:.4g} (s D^-1 at the upright, held constant)"
        s = (
            f"Stabilizing output feedback of the paper's form with the opposite sign: {gam}, "
            f"Ups = [{g}] (effective gains [{k}]); closed-loop abscissa at the upright {self.abscissa:.3g} 1/s, "
            f"worst over the design's perturbed models {self.robust_abscissa:.3g} 1/s; "
            f"|S d tau_fb/dq| = {self.stiffness:.3g} N m/rad at the upright"
        )
        return s + (
            f" <= beta = {self.beta:g}."
            if self.within_beta
            else f" > beta = {self.beta:g}: no robustly stabilizing gains within beta were found."
        )

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the design and its verdicts.

        Returns
        -------
        dict
            ``feedback`` as ``{gains, gamma, scale, mode, bandwidth}`` (gamma ``"dinv"`` or a
            nested list), ``effective_gains``, ``abscissa`` and ``robust_abscissa`` [1/s] (None
            if infinite), ``stiffness`` and ``beta`` [N m/rad], ``zeros`` as ``[[re, im], ...]``,
            ``stable`` and ``within_beta`` (bool).
        """

        def floats(a):
            a = np.asarray(a, dtype=float)
            return np.where(np.isfinite(a), a, None).tolist()

        fb = self.feedback
        z = np.asarray(self.zeros, dtype=complex).ravel()
        return dict(
            stable=self.stable,
            within_beta=self.within_beta,
            feedback=dict(
                gains=floats(fb.gains),
                gamma=fb.gamma if isinstance(fb.gamma, str) else floats(fb.gamma),
                scale=floats(fb.scale),
                mode=str(fb.mode),
                bandwidth=floats(fb.bandwidth),
            ),
            effective_gains=floats(self.effective_gains),
            abscissa=floats(self.abscissa),
            robust_abscissa=floats(self.robust_abscissa),
            stiffness=floats(self.stiffness),
            beta=floats(self.beta),
            zeros=floats(np.stack([z.real, z.imag], axis=-1)),
        )


def _paper_form(k, ups0, mode, bandwidth) -> Feedback:
    """Feedback(Ups, "dinv", s) with effective gains k (all <= 0, k_0 < 0) and Ups_0 = ups0."""
    rho = k[0] / ups0
    return Feedback(
        gains=(ups0, k[1] / rho, k[2] / rho), gamma="dinv", scale=rho / (1.0 - k[2]), mode=mode, bandwidth=bandwidth
    )


def _constant_form(fb: Feedback, nominal: ArmParams, C) -> Feedback:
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


def stabilizing_feedback(
    nominal: ArmParams,
    C,
    *,
    gains=(200.0, 40.0, 1.0),
    mode: str = "model",
    bandwidth: float = 40.0,
    dt: float = 1e-3,
    beta: float = 2.0,
    uncertainty: float = 0.25,
    draws: int = 12,
    seed: int = 0,
    margin: float = 0.5,
    gamma: str = "constant",
    candidates=(),
) -> StabilizingDesign:
    """A low-gain output feedback of the paper's form with the opposite sign that holds the upright.

    Parameters
    ----------
    nominal : ArmParams
        The controller's model (the design never sees the plant).
    C : array_like, shape (m, n)
        Output matrix.
    gains : sequence of 3 floats
        ``(Ups_0, Ups_1, Ups_2)``; their scale is scanned first, and ``Ups_0`` normalizes the result.
    mode : {"model", "measured"}
        Feedback evaluation (see :class:`Feedback`); the measured-mode filter is part of the loop.
    bandwidth : float
        Measured-mode filter corner [rad/s].
    dt : float
        Sample time [s]: the loop is designed as sampled, as it runs.
    beta : float
        Bound on Proposition 1's stiffness change ``|S d tau_fb/dq|`` at the upright [N m/rad].
    uncertainty : float
        The design's plants are the nominal arm and ``draws`` copies with every parameter
        scaled by a factor in [1 - uncertainty, 1 + uncertainty] (Gamma from the nominal).
    draws : int
        Number of perturbed plants.
    seed : int
        Seed of the perturbed plants.
    margin : float
        Required worst-case stability margin [1/s] over the design's plants.
    gamma : {"constant", "dinv"}
        Form of the result: ``Gamma = s D^{-1}(x)`` along the motion ("dinv", Theorem 2's form
        with the opposite sign) or the constant ``Gamma = s D^{-1}(x_up)`` of the upright
        ("constant", Remark 4's form). Both have the same poles at the upright; they differ
        away from it, where D(x) of a non-minimum-phase output may cross zero during a
        swing (the tip angle of the 3-DoF arm does) and ``s D^{-1}(x)`` then explodes.
    candidates : sequence of Feedback
        Further candidates to consider (e.g. another design), in the "dinv" form.

    Returns
    -------
    StabilizingDesign

    Raises
    ------
    ValueError
        When no feedback of this form stabilizes the nominal arm's upright.

    Notes
    -----
    ``u_fb = s D^{-1}(x) sum_i Ups_i (y_d^(i) - y^(i))`` with ``s < 0`` and y'' resolved through
    ``P = 1 + s Ups_2`` (eqs. 33-34) acts through the effective gains
    ``k_i = s Ups_i / (1 + s Ups_2)``. The poles are those of the sampled loop (RK4 plant, input
    held over a sample), ``ln(lambda) / dt``. Among the scale scan of ``gains``, the
    ``candidates`` and Nelder-Mead searches over ``log |k|``, the choice is: the largest
    worst-case margin with the stiffness change within beta; if none is robustly stable within
    beta, the smallest stiffness change among the robustly stable ones; else the most stable.
    """
    C = np.atleast_2d(np.asarray(C, dtype=float))
    gains = float_tuple("gains", gains, length=3, nonnegative=True)
    if gains[0] <= 0.0:
        raise ValueError(f"gains[0] (Ups_0) must be positive, got {gains!r}")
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
        ok = [e for e in ev if e[0] < -margin and e[2] <= beta * (1.0 + 1e-4)]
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
            "of the nominal arm for this output"
        )
    worst, nom_a, st, fb, k = best
    if gamma == "constant":
        fb = _constant_form(fb, nominal, C)
    return StabilizingDesign(
        feedback=fb,
        effective_gains=k,
        abscissa=float(nom_a),
        robust_abscissa=float(worst),
        stiffness=float(st),
        beta=beta,
        zeros=zeros,
    )


def analysis_candidate(nominal, C, gains, mode, bandwidth, beta):
    """The analysis package's feedback design (a candidate for ours) when it is available, else None."""
    try:
        d = design_feedback(nominal, output=C, fb_gains=gains, beta=beta)
    except (ValueError, TypeError):
        return None
    fb = d if isinstance(d, Feedback) else getattr(d, "feedback", None)
    if not isinstance(fb, Feedback):
        return None
    if fb.mode != mode or fb.bandwidth != bandwidth:
        fb = dataclasses.replace(fb, mode=mode, bandwidth=bandwidth)
    return fb
