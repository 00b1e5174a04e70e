"""Design of the output weights (Sec. III-C as a tool); the feedback design is in :mod:`.feedback`.

The search is a vectorized grid followed by a local refinement: every candidate costs one
small eigenvalue problem, so the grids are evaluated as stacked ``numpy.linalg.eigvals`` calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ... import plots
from ..._checks import finite_float, float_tuple, positive_int
from ...model.params import ArmParams
from ...system.feedback import Feedback
from ...system.output import describe_output
from ...system.reference import MinimumJerk
from .._results import Summarized, _floats, _fmt_gains, _fmt_spans, _num, _pairs, _spans
from ..conditions import decoupling_along
from ..linear import STABILITY_TOL, Linearization, _check_arm, closed_loop, linearize, zero_dynamics


def _max_real(mats: np.ndarray) -> np.ndarray:
    """max Re(eig) of each matrix of a stack (N, k, k); -inf for k = 0."""
    if mats.shape[-1] == 0:
        return np.full(mats.shape[0], -np.inf)
    return np.max(np.linalg.eigvals(mats).real, axis=-1)


def straight_path(arm: ArmParams, C, y) -> np.ndarray:
    """Configurations with the passive joints at 0 whose output is ``y``: shape (K, n).

    ``q_p = 0`` and ``C[:, actuated] q_a = y`` (for the tip output of an arm driven at joint 1,
    ``q = (y, 0, ..., 0)``), the path along which Sec. IV's reference is meant.

    Parameters
    ----------
    arm : ArmParams
    C : array_like, shape (m, n)
        Output weights.
    y : array_like, shape (K, m) or (K,)
        Output values [rad].
    """
    C = np.atleast_2d(np.asarray(C, dtype=float))
    y = np.asarray(y, dtype=float).reshape(-1, arm.m)
    Ca = C[:, list(arm.actuated)]
    if np.linalg.matrix_rank(Ca) < arm.m:
        raise ValueError(
            "output: its weights on the actuated joints are singular, so no configuration with the "
            "passive joints at 0 produces the reference"
        )
    q = np.zeros((y.shape[0], arm.n))
    q[:, list(arm.actuated)] = np.linalg.solve(Ca, y.T).T
    return q


def _path_matrix(arm: ArmParams, yd: np.ndarray) -> np.ndarray:
    """``M^{-1}(q) dF/du`` along the straight path of an output with c_1 = 1 (joint 1 actuated), (K, n, m).

    The actuated springs are taken at zero deflection: their stiffness only scales D's columns
    by a positive factor, so neither the sign nor the invertibility of D depends on it.
    """
    q = np.zeros((yd.shape[0], arm.n))
    q[:, 0] = yd
    out = np.empty((yd.shape[0], arm.n, arm.m))
    for k in range(arm.n):  # D for the unit output e_k gives row k of M^{-1} dF/du
        e = np.zeros((1, arm.n))
        e[0, k] = 1.0
        out[:, k, :] = decoupling_along(arm, e, q, q[:, list(arm.actuated)])[:, 0, :]
    return out


# ---------------------------------------------------------------------------- output design
@dataclass(frozen=True, eq=False)
class AlphaInterval(Summarized):
    """Admissible alpha for the output y = q_1 + alpha (q_2 + ... + q_n).

    Attributes
    ----------
    intervals : tuple of (float, float)
        Maximal alpha intervals (within the searched range) where D != 0 along the reference, the
        zero dynamics at the upright are stable and Theorem 2's feedback stabilizes the upright.
    beta_intervals : tuple of (float, float)
        The sub-intervals where that feedback also keeps ``|S d tau_fb/dq|`` <= beta at the upright.
    best_alpha : float
        The alpha with the largest margin (NaN if none is admissible).
    best_margin : float
        That margin [1/s]: min of the closed-loop and zero-dynamics margins.
    search_range : (float, float)
        The alpha range searched.
    alphas, margins, stiffness : ndarray, shape (G,)
        The grid, its margins (-inf where D vanishes or changes sign) and Theorem 2's
        stiffness change [N m/rad] (for plots).
    admissible : bool
        Property: some alpha in the searched range is admissible.
    within_beta : bool
        Property: some admissible alpha also keeps the stiffness change within beta.
    """

    intervals: tuple
    beta_intervals: tuple
    best_alpha: float
    best_margin: float
    search_range: tuple
    alphas: np.ndarray
    margins: np.ndarray
    stiffness: np.ndarray

    @property
    def admissible(self) -> bool:
        """True when some alpha in ``search_range`` is admissible (``intervals`` is not empty)."""
        return bool(self.intervals)

    @property
    def within_beta(self) -> bool:
        """True when some admissible alpha also keeps ``|S d tau_fb/dq|`` <= beta (``beta_intervals`` not empty)."""
        return bool(self.beta_intervals)

    def contains(self, alpha: float) -> bool:
        """True when ``alpha`` lies in one of ``intervals``."""
        return any(lo <= alpha <= hi for lo, hi in self.intervals)

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the intervals, the best alpha, the grid and the verdict.

        Returns
        -------
        dict
            ``intervals`` and ``beta_intervals`` as ``[[low, high], ...]``; ``best_alpha`` and
            ``best_margin`` None when no alpha is admissible; the grid ``alphas``, ``margins``
            (None where D vanishes or changes sign) and ``stiffness`` as lists; ``admissible``
            and ``within_beta`` (bool).
        """
        return dict(
            admissible=self.admissible,
            intervals=_spans(self.intervals),
            within_beta=self.within_beta,
            beta_intervals=_spans(self.beta_intervals),
            best_alpha=_num(self.best_alpha),
            best_margin=_num(self.best_margin),
            search_range=_floats(self.search_range),
            alphas=_floats(self.alphas),
            margins=_floats(self.margins),
            stiffness=_floats(self.stiffness),
        )

    def summary(self) -> str:
        """The admissible intervals, those within beta and the best alpha, one per line.

        Returns
        -------
        str
        """
        lo, hi = self.search_range
        if not self.admissible:
            return f"No admissible alpha in [{lo:g}, {hi:g}]."
        return "\n".join(
            [
                f"admissible alpha (searched [{lo:g}, {hi:g}]): {_fmt_spans(self.intervals)}",
                f"within beta: {_fmt_spans(self.beta_intervals) if self.within_beta else '(none)'}",
                f"best alpha = {self.best_alpha:.4g} (margin {self.best_margin:.3g} 1/s)",
            ]
        )

    def plot(self, *, beta: float | None = None, ax=None, **kw):
        """Draw the margin and the stiffness change against alpha with the admissible intervals.

        Parameters
        ----------
        beta : float, optional
            Stiffness bound [N m/rad] to draw.
        ax : Axes or (Axes, Axes), optional
            Draw into existing axes instead of a new figure.
        **kw
            Passed to :func:`compliant_ilc.plots.plot_alpha_interval`.

        Returns
        -------
        Figure
        """
        return plots.plot_alpha_interval(self, beta=beta, ax=ax, **kw)


@dataclass(frozen=True, eq=False)
class OutputDesign(Summarized):
    """Designed output weights y = c q with c_1 = 1 (y_f = pi still means the upright).

    Attributes
    ----------
    weights : ndarray, shape (n,)
        The weights c with the largest margin.
    margin : float
        min(closed-loop margin, zero-dynamics margin) [1/s] at the upright.
    closed_loop_eigenvalues : ndarray, shape (2n,)
        Under Theorem 2's feedback (Gamma = D^{-1}, ``fb_gains``).
    zero_dynamics_eigenvalues : ndarray, shape (2n - 2,)
    decoupling : float
        D at the upright.
    decoupling_range : (float, float)
        min and max of D along the reference with the passive joints at 0.
    stiffness : float
        ``|S d tau_fb/dq|`` of Theorem 2's feedback at the upright [N m/rad].
    fb_gains : tuple
    beta : float
    alpha : AlphaInterval
        The admissible interval of alpha for c = (1, alpha, ..., alpha).
    evaluated : int
        Number of candidate weight vectors evaluated.
    admissible : bool
        Property: the weights have D != 0, stable zero dynamics and a stable closed loop.
    within_beta : bool
        Property: Theorem 2's feedback for these weights keeps ``|S d tau_fb/dq|`` <= beta at the upright.
    """

    weights: np.ndarray
    margin: float
    closed_loop_eigenvalues: np.ndarray
    zero_dynamics_eigenvalues: np.ndarray
    decoupling: float
    decoupling_range: tuple
    stiffness: float
    fb_gains: tuple
    beta: float
    alpha: AlphaInterval
    evaluated: int

    @property
    def admissible(self) -> bool:
        """The designed output has D != 0, stable zero dynamics and a stable closed loop."""
        return bool(self.margin > STABILITY_TOL)

    @property
    def within_beta(self) -> bool:
        """Theorem 2's feedback for these weights keeps ``|S d tau_fb/dq|`` <= beta at the upright (Prop. 1)."""
        return bool(self.stiffness <= self.beta)

    @property
    def description(self) -> str:
        """``"y = q1 + 0.5 q2"``."""
        return describe_output(np.round(self.weights, 4)[None, :])

    def summary(self) -> str:
        """The admissible alpha, the part within beta and the best weights, one sentence per line.

        Returns
        -------
        str
        """
        n = self.weights.size
        sym = "alpha q2" if n == 2 else f"alpha (q2 + ... + q{n})"
        out = []
        if self.alpha.intervals:
            spans = _fmt_spans(self.alpha.intervals)
            out.append(
                f"Outputs y = q1 + {sym} with alpha in {spans} have D != 0 along the reference, stable "
                f"zero dynamics at the upright and are stabilized by Theorem 2's feedback "
                f"(Ups = {_fmt_gains(self.fb_gains)}); the best is alpha = {self.alpha.best_alpha:.3g} "
                f"(margin {self.alpha.best_margin:.3g} 1/s)."
            )
            if self.alpha.within_beta:
                spans = _fmt_spans(self.alpha.beta_intervals)
                out.append(
                    f"Within that, alpha in {spans} also keeps |S d tau_fb/dq| <= beta = {self.beta:g} at the upright."
                )
            else:
                out.append(
                    f"For none of them does Theorem 2's feedback with these gains keep |S d tau_fb/dq| "
                    f"<= beta = {self.beta:g} at the upright (Proposition 1); lower the gains."
                )
        else:
            out.append(
                f"No output y = q1 + {sym} with alpha in [{self.alpha.search_range[0]:g}, "
                f"{self.alpha.search_range[1]:g}] is both minimum phase and stabilized by Theorem 2's "
                f"feedback (Ups = {_fmt_gains(self.fb_gains)})."
            )
        if self.admissible:
            out.append(
                f"Best weights found: {self.description} (margin {self.margin:.3g} 1/s, D = "
                f"{self.decoupling:.4g} at the upright, |S d tau_fb/dq| = {self.stiffness:.3g} N m/rad)."
            )
        else:
            out.append("No admissible output weights were found.")
        return "\n".join(out)

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the design and its verdicts.

        Returns
        -------
        dict
            ``weights`` and ``description``; eigenvalues as ``[[re, im], ...]`` (None parts where
            the closed loop could not be formed); ``margin`` None when nothing is admissible;
            ``alpha`` as :meth:`AlphaInterval.to_dict`; ``admissible`` and ``within_beta`` (bool).
        """
        return dict(
            weights=_floats(self.weights),
            description=self.description,
            margin=_num(self.margin),
            admissible=self.admissible,
            within_beta=self.within_beta,
            closed_loop_eigenvalues=_pairs(self.closed_loop_eigenvalues),
            zero_dynamics_eigenvalues=_pairs(self.zero_dynamics_eigenvalues),
            decoupling=_num(self.decoupling),
            decoupling_range=_floats(self.decoupling_range),
            stiffness=_num(self.stiffness),
            fb_gains=_floats(self.fb_gains),
            beta=_num(self.beta),
            alpha=self.alpha.to_dict(),
            evaluated=int(self.evaluated),
        )

    def plot(self, *, ax=None, **kw):
        """Draw the margin and stiffness change of y = q_1 + alpha (q_2 + ... + q_n) against alpha, with beta.

        Parameters
        ----------
        ax : Axes or (Axes, Axes), optional
            Draw into existing axes instead of a new figure.
        **kw
            Passed to :func:`compliant_ilc.plots.plot_alpha_interval`.

        Returns
        -------
        Figure
        """
        n = self.weights.size
        sym = "alpha q2" if n == 2 else f"alpha (q2 + ... + q{n})"
        kw.setdefault("title", f"Outputs y = q1 + {sym}, Theorem 2's feedback Ups = {_fmt_gains(self.fb_gains)}")
        return plots.plot_alpha_interval(self.alpha, beta=self.beta, ax=ax, **kw)


class _OutputProblem:
    """Vectorized evaluation of output weights c (N, n) for an arm with one input at joint 1."""

    def __init__(self, arm: ArmParams, lin: Linearization, fb_gains, yd: np.ndarray, min_decoupling: float = 0.0):
        self.n = arm.n
        self.min_decoupling = float(min_decoupling)
        self.A = lin.A
        self.B = lin.B
        self.A21, self.A22, self.b = lin.A21, lin.A22, lin.B2[:, 0]
        self.sig = float(lin.input_matrix.sum())
        U0, U1, U2 = fb_gains
        self.k = np.array([U0, U1, U2]) / (1.0 + U2)  # Theorem 2: P^{-1} Gamma = D^{-1} / (1 + Ups_2)
        self.W = _path_matrix(arm, yd)[:, :, 0]  # (K, n)
        self.count = 0

    def evaluate(self, c: np.ndarray):
        """``(score, cl_margin, zd_margin, D, Dmin, Dmax, stiffness)`` per candidate, each shape (N,)."""
        c = np.atleast_2d(c)
        N, n = c.shape
        self.count += N
        D = c @ self.b
        Dp = c @ self.W.T  # (N, K)
        Dmin, Dmax = Dp.min(axis=1), Dp.max(axis=1)
        scale = np.abs(c) @ np.abs(self.b) + 1e-300
        okD = (np.abs(D) > 1e-9 * scale) & (np.sign(Dmin) == np.sign(D)) & (np.sign(Dmax) == np.sign(D))
        Ds = np.where(okD, D, 1.0)
        k0, k1, k2 = self.k
        cA21, cA22 = c @ self.A21, c @ self.A22
        Kq = -(k0 * c - k2 * cA21) / Ds[:, None]
        Kv = -(k1 * c - k2 * cA22) / Ds[:, None]
        K = np.concatenate([Kq, Kv], axis=1)  # (N, 2n)
        Acl = self.A[None] + self.B[None] * K[:, None, :]
        cl = -_max_real(Acl)
        # zero dynamics: q = N z with c N = 0; input keeping c q'' = 0
        _, _, Vh = np.linalg.svd(c[:, None, :])
        Nb = np.transpose(Vh[:, 1:, :], (0, 2, 1))  # (N, n, n-1)
        Pi = np.eye(n)[None] - self.b[None, :, None] * c[:, None, :] / Ds[:, None, None]
        Z21 = -np.transpose(Nb, (0, 2, 1)) @ Pi @ self.A21 @ Nb
        Z22 = -np.transpose(Nb, (0, 2, 1)) @ Pi @ self.A22 @ Nb
        r = n - 1
        Z = np.zeros((N, 2 * r, 2 * r))
        Z[:, :r, r:] = np.eye(r)
        Z[:, r:, :r] = Z21
        Z[:, r:, r:] = Z22
        zd = -_max_real(Z)
        score = np.where(okD, np.minimum(cl, zd), -np.inf)
        stiff = self.sig * np.abs(Kq).sum(axis=1)
        return score, cl, zd, D, Dmin, Dmax, stiff

    def robust(self, Dmin, Dmax) -> np.ndarray:
        """True where ``|D|`` along the path stays >= ``min_decoupling`` ``|D of y = q_1|`` (away from A2's edge)."""
        ref = abs(float(self.b[0]))
        return np.minimum(np.abs(Dmin), np.abs(Dmax)) >= self.min_decoupling * ref

    def selection_score(self, c):
        """The margin used to pick the best output: -inf where D comes close to zero."""
        score, _, _, _, Dmin, Dmax, _ = self.evaluate(c)
        return np.where(self.robust(Dmin, Dmax), score, -np.inf)


def _reference_samples(reference, samples: int = 101) -> np.ndarray:
    ref = MinimumJerk() if reference is None else reference
    if not callable(ref):
        raise ValueError(f"reference must be a reference object such as MinimumJerk, got {reference!r}")
    t = np.linspace(0.0, getattr(ref, "tf", 5.0), samples)
    yd = np.asarray(ref(t, 0), dtype=float)[:, 0, :]
    if yd.shape[1] != 1:
        raise ValueError("reference must have a single output (m = 1) for output design")
    return yd[:, 0]


def _check_design_arm(arm: ArmParams, what: str):
    _check_arm(arm)
    if arm.m != 1 or arm.actuated != (0,):
        raise ValueError(
            f"arm: {what} is for arms with a single input at joint 1 (m = 1, actuated=(0,)), got "
            f"actuated={arm.actuated}"
        )
    if arm.n < 2:
        raise ValueError(f"arm: {what} needs at least one passive joint (n >= 2), got n={arm.n}")


def _alpha_interval(prob: _OutputProblem, lo: float, hi: float, points: int, beta: float) -> AlphaInterval:
    n = prob.n
    alphas = np.linspace(lo, hi, points)

    def weights(a):
        a = np.atleast_1d(a)
        c = np.repeat(a[:, None], n, axis=1)
        c[:, 0] = 1.0
        return c

    score, _, _, _, Dmin, Dmax, stiff = prob.evaluate(weights(alphas))
    ok = score > STABILITY_TOL
    pick = ok & prob.robust(Dmin, Dmax)
    if not np.any(pick):
        pick = ok
    okb = ok & (stiff <= beta)

    def edges(mask, test):
        spans = []
        k = 0
        while k < points:
            if not mask[k]:
                k += 1
                continue
            j = k
            while j + 1 < points and mask[j + 1]:
                j += 1
            a, b = alphas[k], alphas[j]
            if k > 0:
                a = _bisect(test, alphas[k - 1], alphas[k])
            if j < points - 1:
                b = _bisect(test, alphas[j + 1], alphas[j])
            spans.append((float(a), float(b)))
            k = j + 1
        return tuple(spans)

    def admissible(a):
        s, *_ = prob.evaluate(weights(a))
        return bool(s[0] > STABILITY_TOL)

    def admissible_beta(a):
        s, *_, st = prob.evaluate(weights(a))
        return bool(s[0] > STABILITY_TOL and st[0] <= beta)

    spans = edges(ok, admissible)
    spans_b = edges(okb, admissible_beta)
    if np.any(ok):
        i = int(np.argmax(np.where(pick, score, -np.inf)))
        a0, a1 = alphas[max(i - 1, 0)], alphas[min(i + 1, points - 1)]
        sel = prob.selection_score if pick is not ok else (lambda c: prob.evaluate(c)[0])
        res = scipy.optimize.minimize_scalar(
            lambda a: min(-sel(weights(a))[0], 1e300), bounds=(a0, a1), method="bounded", options=dict(xatol=1e-6)
        )
        best_a, best = (float(res.x), float(-res.fun)) if -res.fun > score[i] else (float(alphas[i]), float(score[i]))
    else:
        best_a, best = float("nan"), float("-inf")
    return AlphaInterval(
        intervals=spans,
        beta_intervals=spans_b,
        best_alpha=best_a,
        best_margin=best,
        search_range=(float(lo), float(hi)),
        alphas=alphas,
        margins=score,
        stiffness=stiff,
    )


def _bisect(test, outside: float, inside: float, iterations: int = 40) -> float:
    """Boundary between a point where ``test`` fails and one where it holds."""
    for _ in range(iterations):
        mid = 0.5 * (outside + inside)
        if test(mid):
            inside = mid
        else:
            outside = mid
    return inside


def design_output(
    arm: ArmParams,
    *,
    fb_gains=(200.0, 40.0, 1.0),
    beta: float = 2.0,
    reference=None,
    bounds=(-3.0, 3.0),
    points: int = 601,
    samples: int = 2000,
    seed: int | np.random.Generator | None = 0,
    min_decoupling: float = 0.25,
) -> OutputDesign:
    """Design output weights c (c_1 = 1) that make the paper's law applicable at the upright.

    Parameters
    ----------
    arm : ArmParams
        An arm with one input at joint 1 (m = 1) and n >= 2.
    fb_gains : sequence of 3 floats
        ``(Ups_0, Ups_1, Ups_2)`` of Theorem 2's feedback (Gamma_fb = D^{-1}).
    beta : float
        Bound of Proposition 1 [N m/rad], used to report where the feedback also preserves the
        stiffness (not a constraint of the search).
    reference : MinimumJerk, optional
        The reference along which D must not vanish (default 0 -> pi in 5 s); the check uses
        the straight path q = (y_d(t), 0, ..., 0).
    bounds : (float, float)
        Search range of each free weight c_2, ..., c_n and of alpha.
    points : int
        Grid points per free weight for alpha and n = 2 (the n = 3 grid uses ``points // 10``
        per axis; n >= 4 uses ``samples`` random candidates).
    samples : int
        Number of random candidates for n >= 4.
    seed : int or numpy.random.Generator
        Seed of those candidates (``numpy.random.default_rng``).
    min_decoupling : float
        The chosen output keeps ``|D|`` along the reference at least this fraction of the
        decoupling of y = q_1 alone. Near the edge of A2 (D -> 0) the linear margin keeps
        growing while Gamma = D^{-1} and the stiffness change blow up, and a model error or a
        measurement delay then destabilizes the loop; this keeps the pick away from it. The
        admissible interval reported in ``alpha`` is not restricted by it.

    Returns
    -------
    OutputDesign

    Notes
    -----
    A candidate c is admissible when (i) D = c M^{-1} S (eq. 38) is nonzero with one sign along
    the reference (Assumption A2; for torque input M does not depend on q_1, so D is constant
    on the straight path), (ii) the zero dynamics at the upright are asymptotically stable
    (Assumption A6, eq. 30) and (iii) Theorem 2's feedback (eq. 33 with Gamma = D^{-1})
    makes the upright asymptotically stable. Its margin is min(-max Re(closed loop),
    -max Re(zeros)); the search maximizes it: a grid (1-D for n = 2, 2-D for n = 3, random for
    n >= 4), then a bounded scalar search (n = 2) or Nelder-Mead (n >= 3) from the best point.
    """
    _check_design_arm(arm, "output design")
    fbg = float_tuple("fb_gains", fb_gains, length=3, nonnegative=True)
    beta = finite_float("beta", beta, nonnegative=True)
    lo, hi = float_tuple("bounds", bounds, length=2)
    if not lo < hi:
        raise ValueError(f"bounds must be (low, high) with low < high, got {bounds!r}")
    points = positive_int("points", points, minimum=11)
    samples = positive_int("samples", samples, minimum=10)
    lin = linearize(arm, output=np.ones(arm.n))
    min_decoupling = finite_float("min_decoupling", min_decoupling, nonnegative=True)
    prob = _OutputProblem(arm, lin, fbg, _reference_samples(reference), min_decoupling)
    alpha = _alpha_interval(prob, lo, hi, points, beta)
    n = arm.n
    if n == 2:
        best = np.array([1.0, alpha.best_alpha]) if np.isfinite(alpha.best_margin) else np.array([1.0, 0.5])
        best_score = alpha.best_margin
    else:
        if n == 3:
            g = np.linspace(lo, hi, max(11, points // 10))
            free = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
        else:
            rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
            free = rng.uniform(lo, hi, (samples, n - 1))
        # alpha's optimum is a candidate too
        if np.isfinite(alpha.best_margin):
            free = np.vstack([free, np.full((1, n - 1), alpha.best_alpha)])
        cands = np.hstack([np.ones((free.shape[0], 1)), free])
        score = prob.selection_score(cands)
        i = int(np.argmax(score))
        best, best_score = cands[i], float(score[i])
        if np.isfinite(best_score):

            def f(x):
                if np.any(x < lo) or np.any(x > hi):
                    return np.inf
                s = prob.selection_score(np.concatenate([[1.0], x]))[0]
                return -s if np.isfinite(s) else np.inf

            res = scipy.optimize.minimize(
                f, best[1:], method="Nelder-Mead", options=dict(xatol=1e-5, fatol=1e-6, maxiter=400 * (n - 1))
            )
            if np.isfinite(res.fun) and -res.fun > best_score:
                best, best_score = np.concatenate([[1.0], res.x]), float(-res.fun)
    _, cl, zd, D, Dmin, Dmax, stiff = prob.evaluate(best)
    linb = lin.with_output(best)
    try:
        cle = closed_loop(linb, Feedback(gains=fbg)).eigenvalues
    except ValueError:
        cle = np.full(2 * n, np.nan + 0j)
    zde = zero_dynamics(linb, method="normal_form" if abs(D[0]) > 0 else "pencil").eigenvalues
    return OutputDesign(
        weights=np.asarray(best, dtype=float),
        margin=float(best_score),
        closed_loop_eigenvalues=cle,
        zero_dynamics_eigenvalues=zde,
        decoupling=float(D[0]),
        decoupling_range=(float(Dmin[0]), float(Dmax[0])),
        stiffness=float(stiff[0]),
        fb_gains=fbg,
        beta=beta,
        alpha=alpha,
        evaluated=prob.count,
    )
