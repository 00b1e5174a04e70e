"""The ``"upright"`` strategy of :func:`~compliant_ilc.analysis.design.feedback.design_feedback` (Sec. III-D as a tool).

An output feedback of the paper's form for the upright of a given output, designed on the
linearization there (eq. 33), with Theorem 2's choice checked. The search is a vectorized grid
over the effective gains followed by a local refinement; every candidate costs one small
eigenvalue problem, evaluated as stacked ``numpy.linalg.eigvals`` calls. :func:`summary`,
:func:`to_dict` and :func:`plot` are those of its :class:`FeedbackDesign`.
"""

from __future__ import annotations

import numpy as np
import scipy.optimize

from ... import plots
from ..._checks import finite_float, float_tuple
from ...model.params import ArmParams
from ...system.feedback import Feedback
from .._results import _floats, _fmt_ev, _fmt_gains, _num, _pairs
from ..linear import STABILITY_TOL, _check_arm, closed_loop, linearize
from .output import _max_real


def paper_form(k, *, ups0: float = 200.0) -> Feedback:
    """The Feedback of the paper's form with effective gains ``k = (k_0, k_1, k_2)``.

    Keeps ``Ups_0 = ups0`` and solves ``k_i = s Ups_i / (1 + s Ups_2)`` for the scale s of
    Gamma = s D^{-1} and Ups_1, Ups_2: with ``rho = k_0 / Ups_0``, ``Ups_i = k_i / rho`` and
    ``s = rho / (1 - k_2)``. The k_i must share one sign (Ups_i >= 0), k_0 != 0 and k_2 != 1.
    """
    k = np.asarray(float_tuple("k", k, length=3), dtype=float)
    ups0 = finite_float("ups0", ups0, positive=True)
    if k[0] == 0.0 or k[2] == 1.0 or np.any(k * np.sign(k[0]) < 0.0):
        raise ValueError(f"k must share one sign with k_0 != 0 and k_2 != 1, got {k.tolist()!r}")
    rho = k[0] / ups0
    return Feedback(gains=(ups0, abs(k[1] / rho), abs(k[2] / rho)), gamma="dinv", scale=rho / (1.0 - k[2]))


def design(arm: ArmParams, output, beta: float, options) -> dict:
    """The fields of the upright design (:class:`~compliant_ilc.analysis.design.feedback.FeedbackDesign`).

    An output feedback of the paper's form that stabilizes the equilibrium within beta, designed
    on the linearization there (eq. 33).

    Parameters
    ----------
    arm : ArmParams
    output : "tip" or array_like
        Output weights.
    beta : float
        Bound on ``|S d tau_fb/dq|`` at the equilibrium [N m/rad] (Proposition 1, eq. 6).
    options : UprightOptions
        ``fb_gains`` (Theorem 2's, checked; their Ups_0 normalizes the result) and ``q_bar``.

    Returns
    -------
    dict
        The fields of the :class:`FeedbackDesign`.

    Notes
    -----
    With Gamma = s D^{-1} and P = I + s Ups_2 I, eq. (33) reads
    ``omega = -D^{-1} (k_0 C + k_1 C A + k_2 C A^2) xi`` with ``k_i = s Ups_i / (1 + s Ups_2)``,
    so the search runs over k: a grid over both signs (k_0 in [1e-3, 1e3], k_1 in {0} and
    [1e-3, 1e2], k_2 in [0, 0.9] for positive and [-3, 0] for negative gains), keeping the
    candidates with ``|S d tau_fb/dq| <= beta`` at the equilibrium, maximizing the margin
    -max Re(eig(A + B K)), then Nelder-Mead in log-gains from the best one (the beta bound as
    a penalty). The result is expressed in the paper's form by :func:`paper_form`.
    """
    _check_arm(arm)
    fb_gains, q_bar = options.fb_gains, options.q_bar
    fbg = float_tuple("fb_gains", fb_gains, length=3, nonnegative=True)
    beta = finite_float("beta", beta, nonnegative=True)
    lin = linearize(arm, q_bar, output=output)
    theorem2 = closed_loop(lin, Feedback(gains=fbg))
    A, B, C = lin.A, lin.B, lin.C
    n = lin.n
    D = lin.decoupling
    Dinv = np.linalg.inv(D)
    X = np.stack([-Dinv @ C @ np.linalg.matrix_power(A, i) for i in range(3)])  # (3, m, 2n)
    sig = np.sum(lin.input_matrix, axis=0)

    def evaluate(k):
        k = np.atleast_2d(k)
        K = np.einsum("ki,irc->krc", k, X)  # (N, m, 2n)
        mr = _max_real(A[None] + B[None] @ K)
        st = np.max(np.sum(np.abs(sig[None, :, None] * K[:, :, :n]), axis=2), axis=1)
        return -mr, st

    k0 = np.logspace(-3, 3, 31)
    k1 = np.concatenate([[0.0], np.logspace(-3, 2, 16)])
    blocks = []
    for sgn, k2 in (
        (1.0, np.array([0.0, 0.01, 0.03, 0.1, 0.3, 0.6, 0.9])),
        (-1.0, np.array([0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0])),
    ):
        g = np.stack(np.meshgrid(k0, k1, k2, indexing="ij"), axis=-1).reshape(-1, 3)
        blocks.append(sgn * g)
    cands = np.vstack(blocks)
    margin, stiff = evaluate(cands)
    evaluated = cands.shape[0]
    stabilizing = margin > STABILITY_TOL
    min_stab = float(np.min(stiff[stabilizing])) if np.any(stabilizing) else float("nan")
    feasible = stiff <= beta
    if np.any(feasible):
        i = int(np.argmax(np.where(feasible, margin, -np.inf)))
    else:
        i = int(np.argmin(stiff))
    best_k, best_m = cands[i], float(margin[i])
    sgn = 1.0 if best_k[0] > 0 else -1.0
    # search box of the refinement (log |k_i|); k_2 < 0.95 for positive gains keeps P > 0
    lo = np.log([1e-3, 1e-4, 1e-4])
    hi = np.log([1e3, 1e2, 0.95 if sgn > 0 else 3.0])

    def unpack(x, free):
        k = np.zeros(3)
        k[list(free)] = sgn * np.exp(x)
        return k

    def refine(free, cost):
        x0 = np.clip(np.log(np.maximum(np.abs(best_k[list(free)]), 1e-4)), lo[list(free)], hi[list(free)])

        def f(x):
            if np.any(x < lo[list(free)]) or np.any(x > hi[list(free)]):
                return np.inf
            return cost(unpack(x, free))

        res = scipy.optimize.minimize(
            f, x0, method="Nelder-Mead", options=dict(xatol=1e-4, fatol=1e-7, maxiter=300 * len(free))
        )
        return unpack(res.x, free), res.nfev

    def widest(k):
        mr_, st_ = evaluate(k)
        return -mr_[0] + 1e3 * max(0.0, st_[0] - beta)

    # candidates: the grid's best and refinements with (k0), (k0, k1), (k0, k1, k2) free; the simplest
    # within 0.1% of the best margin wins (tiny gains are round-off of the refinement)
    found = [(best_m, int(np.count_nonzero(best_k)), best_k)] if stiff[i] <= beta else []
    for free in ((0,), (0, 1), (0, 1, 2)):
        k, nfev = refine(free, widest)
        evaluated += nfev
        mr, st = evaluate(k)
        if st[0] <= beta and np.isfinite(mr[0]):
            found.append((float(mr[0]), len(free), k))
    if found:
        top = max(f[0] for f in found)
        tol = 1e-3 * max(1.0, abs(top))
        best_m, _, best_k = min((f for f in found if f[0] >= top - tol), key=lambda f: (f[1], -f[0]))
    if not best_m > STABILITY_TOL and np.any(stabilizing):
        # how much stiffness change a stabilizing feedback needs: refine the least one found
        j = int(np.argmin(np.where(stabilizing, stiff, np.inf)))
        keep_k, keep_s = best_k, sgn
        best_k, sgn = cands[j], (1.0 if cands[j][0] > 0 else -1.0)
        hi[2] = np.log(0.95 if sgn > 0 else 3.0)

        def need(k):
            mr_, st_ = evaluate(k)
            return st_[0] + 1e3 * max(0.0, 1e-3 - mr_[0])

        k, nfev = refine((0, 1, 2), need)
        evaluated += nfev
        mr, st = evaluate(k)
        if mr[0] > 0 and st[0] < min_stab:
            min_stab = float(st[0])
        best_k, sgn = keep_k, keep_s
    fb = paper_form(best_k, ups0=fbg[0] if fbg[0] > 0 else 1.0)
    cl = closed_loop(lin, fb)
    return dict(
        feedback=fb,
        stable=cl.stable,
        within_beta=bool(cl.stiffness_norm <= beta * (1 + 1e-9)),
        margin=cl.margin,
        stiffness=cl.stiffness_norm,
        beta=beta,
        evaluated=evaluated,
        effective_gains=np.asarray(best_k, dtype=float),
        closed_loop=cl,
        theorem2=theorem2,
        min_stabilizing_stiffness=min_stab,
        output_description=lin.output_description,
    )


def summary(d) -> str:
    """Theorem 2's verdict and the designed feedback, one sentence per line."""
    t2 = d.theorem2
    g = _fmt_gains(t2.feedback.gains)
    out = []
    if t2.stable:
        s = (
            f"Theorem 2's feedback (Gamma = D^-1, Ups = {g}) stabilizes the upright of {d.output_description} "
            f"(margin {t2.margin:.3g} 1/s)"
        )
        if t2.stiffness_norm <= d.beta:
            out.append(s + f" within beta = {d.beta:g} (|S d tau_fb/dq| = {t2.stiffness_norm:.3g} N m/rad).")
        else:
            out.append(
                s + f" but changes the stiffness by |S d tau_fb/dq| = {t2.stiffness_norm:.3g} N m/rad "
                f"> beta = {d.beta:g} (Proposition 1)."
            )
    else:
        out.append(
            f"Theorem 2's feedback (Gamma = D^-1, Ups = {g}) does not stabilize the upright of "
            f"{d.output_description}: closed-loop eigenvalue {_fmt_ev(t2.eigenvalues[0])} "
            f"(claim C1 fails)."
        )
    fb = d.feedback
    desc = (
        f"Ups = {_fmt_gains(fb.gains)} with Gamma = {fb.scale:.4g} D^-1 "
        f"(effective gains k = {_fmt_gains(d.effective_gains)})"
    )
    if d.stable and d.within_beta:
        sign = " of the opposite sign" if fb.scale < 0 else ""
        out.append(
            f"A feedback of the paper's form{sign} stabilizes it instead: {desc}; margin "
            f"{d.margin:.3g} 1/s, |S d tau_fb/dq| = {d.stiffness:.3g} <= beta = {d.beta:g} "
            f"N m/rad."
        )
        rho = d.closed_loop.rho_fb
        if rho >= 1.0:
            out.append(
                f"With it the feedback part of condition (9) is not met at the upright (|P^-1| = "
                f"{rho:.3g} >= 1); (9) is sufficient, not necessary, for convergence."
            )
    else:
        need = (
            f"; stabilizing gains found need |S d tau_fb/dq| >= {d.min_stabilizing_stiffness:.3g} N m/rad"
            if np.isfinite(d.min_stabilizing_stiffness)
            else "; none of the gains searched stabilizes it"
        )
        out.append(
            f"No feedback of the paper's form within beta = {d.beta:g} stabilizes the upright of "
            f"{d.output_description}; the best found is {desc} with closed-loop eigenvalue "
            f"{_fmt_ev(d.closed_loop.eigenvalues[0])}{need}."
        )
    return "\n".join(out)


def to_dict(d) -> dict:
    """``gains``, ``gamma`` (``"dinv"``), ``scale`` and ``feedback`` (every field of it); eigenvalues
    as ``[[re, im], ...]``; ``theorem2`` with its own ``stable`` and ``within_beta``; ``stable``,
    ``within_beta`` and ``theorem2_ok`` (bool)."""
    cl, t2 = d.closed_loop, d.theorem2
    return dict(
        gains=_floats(d.feedback.gains),
        gamma="dinv",
        scale=_num(d.feedback.scale),
        feedback=d.feedback.to_dict(),
        output_description=d.output_description,
        effective_gains=_floats(d.effective_gains),
        stable=d.stable,
        margin=_num(d.margin),
        stiffness=_num(d.stiffness),
        beta=_num(d.beta),
        within_beta=d.within_beta,
        rho_fb=_num(cl.rho_fb),
        closed_loop_eigenvalues=_pairs(cl.eigenvalues),
        theorem2=dict(
            gains=_floats(t2.feedback.gains),
            stable=t2.stable,
            margin=_num(t2.margin),
            stiffness=_num(t2.stiffness_norm),
            within_beta=bool(t2.stiffness_norm <= d.beta),
            closed_loop_eigenvalues=_pairs(t2.eigenvalues),
        ),
        theorem2_ok=d.theorem2_ok,
        min_stabilizing_stiffness=_num(d.min_stabilizing_stiffness),
        evaluated=int(d.evaluated),
    )


def plot(d, *, ax=None, **kw):
    """The closed-loop eigenvalues under the designed feedback and under Theorem 2's
    (:func:`compliant_ilc.plots.plot_eigenvalues`)."""
    kw.setdefault("title", f"Closed loop at the upright, {d.output_description}")
    return plots.plot_eigenvalues(
        {"designed feedback": d.closed_loop.eigenvalues, "Theorem 2's feedback": d.theorem2.eigenvalues}, ax=ax, **kw
    )
