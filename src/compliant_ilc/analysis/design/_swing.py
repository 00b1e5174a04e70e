"""The ``"swing"`` strategy of :func:`~compliant_ilc.analysis.design.feedback.design_feedback`.

A feedback designed for the loop that runs: sampled, filtered, along the whole swing, over a
model set. It chooses the gains ``Ups = (Ups_0, Ups_1, Ups_2)`` of the paper's
output feedback (eq. 7 with ``Gamma_fb = D^{-1}``, eq. 33; for a non-minimum-phase output the
opposite sign, ``Gamma_fb = -D^{-1}``) and, for ``output="auto"``, jointly the weight ``alpha``
of the output ``y = q_1 + alpha (q_2 + ... + q_n)``. Every candidate is judged on the sampled
closed loop of the trials (:func:`~compliant_ilc.simulate.kernels.closed_loop_sample`: RK4
plant, input held over a sample, the measured-mode filter and whatever else the sample holds),
for a set of design models (the nominal model, its qbMove twin when the nominal is the
linear-springs model of a qbMove arm, and draws of +-``uncertainty`` around each), along the
first trial of the run (the initial guess plus the feedback), and at the upright. For the
linear-springs model of a qbMove arm, Gamma inverts D(x) of its qbMove twin (``gamma_model``),
which carries the stiffening of the joints along the swing that Proposition 1 bounds.
The outputs and models it starts from (:func:`alpha_candidates`, :func:`design_models`,
:func:`qbmove_twin`) are public through :mod:`~compliant_ilc.analysis.design.feedback`.
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.linalg
import scipy.optimize

from ... import plots
from ..._checks import choice, finite_float, positive_int, real_array
from ..._limits import one_blas_thread
from ...model import elastic as _el
from ...model.params import ArmParams
from ...simulate._parallel import in_threads
from ...simulate.sensitivity import SampledLoop
from ...simulate.trial import filtered_reference, simulate_batch
from ...system.feedback import FEEDBACK_MODES, Feedback
from ...system.lab import as_lab
from .._results import _floats, _fmt_gains, _num
from ..linear import upright_zeros
from ._stabilizing import constant_form

#: Coarse grid of the search: Ups_0, Ups_1, Ups_2 (Gamma = D^{-1}; Ups_2 enters through P = 1 + Ups_2).
_GRID_UPS0 = (3.0, 6.0, 12.0, 24.0, 48.0, 96.0)
_GRID_UPS1 = (1.0, 4.0, 8.0)
_GRID_UPS2 = (0.05, 0.5)
#: Margin [1/s] beyond which the score prefers a smaller static gain to a larger margin.
_MARGIN_ENOUGH = 3.0
#: Offset of the upright [rad] that the noise held in the equilibrium input may cause (2 sigma).
_OFFSET_TOL = 0.02
#: Shifted states of the delay line from which the window products leave their zeros out.
_SHIFTED_MIN = 16
#: States from which the window products and their spectra run in two halves on two threads
#: (below, numpy's calls are too short to leave the GIL for long).
_THREADED_NX = 32
#: How many of the best screened candidates get the full evaluation before the local refinement.
_FULL = 3
#: Step of the forward differences of the growth's linearization along a first trial. Against
#: central differences (step 1e-6, truncation O(h^2)), the Jacobians of the testbed's first
#: trials differed by at most 3e-7 of each sample's largest entry (median over the samples 2e-9),
#: those of the laboratory-free 2-DoF qbMove design by 1.5e-7 (median 5e-8). Of the steps
#: compared (1e-6, 3e-7, 1e-7, 3e-8, 1e-8), 3e-8 had the smallest largest differences (9e-8 and
#: 5e-8) and 1e-7 the smallest median on the testbed (6e-9 at 3e-8, 1.5e-8 at 1e-8: round-off
#: grows as the step shrinks). Either is far below what the windows' spectral radii need.
_GROWTH_STEP = 1e-7


def qbmove_twin(nominal: ArmParams) -> ArmParams | None:
    """The qbMove arm a linear-springs model stands for, or None.

    For a nominal with linear springs and a motor-equilibrium input (the linear-springs model of
    a qbMove arm, Sec. IV-B): the same arm with qbMove joints at the presets whose
    zero-deflection stiffness is the nominal spring's, whose stiffness changes along the swing
    with the deflection as the hardware's does. None for any other nominal.
    """
    if nominal.elastic != "linear" or nominal.input != "equilibrium":
        return None
    assert nominal.stiffness is not None  # linear springs carry their stiffness
    floor = 2 * _el.QBMOVE_KAPPA * _el.QBMOVE_IOTA
    return nominal.replace(
        elastic="qbmove",
        stiffness=None,
        theta_s=tuple(_el.qbmove_preset(max(float(k), floor)) for k in nominal.stiffness),
    )


def design_models(nominal: ArmParams, *, uncertainty: float = 0.1, draws: int = 1, seed: int = 0) -> list:
    """The models a design is judged on: the nominal, its qbMove twin, and draws around each.

    The twin (:func:`qbmove_twin`) is added when the nominal is the linear-springs model of a
    qbMove arm. Each base model gets ``draws``
    copies with every parameter scaled in ``[1 - uncertainty, 1 + uncertainty]``
    (:meth:`ArmParams.perturbed`, seeded).
    """
    uncertainty = finite_float("uncertainty", uncertainty, nonnegative=True)
    if uncertainty >= 1.0:
        raise ValueError(f"uncertainty must be in [0, 1), got {uncertainty!r}")
    draws = positive_int("draws", draws, minimum=0)
    twin = qbmove_twin(nominal)
    base = [nominal] if twin is None else [nominal, twin]
    rng = np.random.default_rng(seed)
    out = list(base)
    if uncertainty > 0:
        for b in base:
            out += [b.perturbed(rng, uncertainty) for _ in range(draws)]
    return out


def alpha_weights(n: int, alpha: float) -> np.ndarray:
    """The weights ``(1, alpha, …, alpha)`` of ``y = q_1 + alpha (q_2 + … + q_n)``, shape (n,)."""
    w = np.full(n, float(alpha))
    w[0] = 1.0
    return w


def alpha_candidates(nominal: ArmParams) -> list:
    """The weights alpha of ``y = q_1 + alpha (q_2 + … + q_n)`` that ``output="auto"`` designs start from.

    Three quantiles (10%, 40%, 70%) of the alphas in [0, 1.5] whose upright zeros lie left of
    -0.5 1/s (Assumption A6 with margin); fewer when fewer qualify. ValueError when none does.
    """
    return _picks(_alpha_range(nominal))


def _picks(alphas: list) -> list:
    """:func:`alpha_candidates` of the admissible ``alphas``."""
    if not alphas:
        raise ValueError("output='auto': no alpha in [0, 1.5] gives a minimum-phase output at the upright")
    if len(alphas) <= 2:
        return [float(a) for a in alphas]
    return [float(a) for a in np.unique(np.round(np.quantile(alphas, [0.1, 0.4, 0.7]), 4))]


def _alpha_range(nominal: ArmParams, lo=0.0, hi=1.5, points=31, zero_margin=0.5):
    """Alphas of ``y = q_1 + alpha (q_2 + ...)`` with upright zeros left of ``-zero_margin`` (A6)."""
    good = []
    for a in np.linspace(lo, hi, points):
        try:
            z = upright_zeros(nominal, alpha_weights(nominal.n, a)[None, :])
        except (ValueError, np.linalg.LinAlgError):
            continue
        if z.size == 0 or float(np.max(z.real)) < -zero_margin:
            good.append(float(a))
    return good


class _Evaluator:
    """Cost of candidates on the design models, with a cache."""

    def __init__(self, nominal, models, yd, u0, dt, mode, bandwidth, sign, window, beta, noise, gamma, lab, model):
        self.noise, self.gamma, self.lab, self.model = noise, gamma, lab, model
        self.nominal, self.models, self.yd, self.u0 = nominal, models, yd, u0
        self.dt, self.mode, self.bandwidth, self.sign = dt, mode, bandwidth, sign
        self.nw = max(2, int(round(window / dt)))
        self.beta = beta
        self.cache: dict = {}
        self._jacobians: tuple | None = None  # the arrays the growth's linearizations reuse

    def feedback(self, ups, C) -> Feedback:
        fb = Feedback(
            gains=tuple(float(x) for x in ups),
            gamma="dinv",
            scale=self.sign,
            mode=self.mode,
            bandwidth=self.bandwidth,
            model=self.model,
        )
        return constant_form(fb, self.nominal, C) if self.gamma == "constant" else fb

    def __call__(self, alpha, ups, full):
        key = (round(float(alpha), 6), *np.round(np.log(ups), 6))
        hit = self.cache.get(key)
        if hit is not None and (hit["full"] or not full):
            return hit
        n = self.nominal.n
        w = alpha_weights(n, alpha)
        C = w[None, :]
        try:
            fb = self.feedback(ups, C)
        except ValueError:
            fb = None
        r = dict(alpha=float(alpha), ups=tuple(float(x) for x in ups), weights=w, fb=fb, full=full, ok=False)
        r.update(
            offset=math.inf,
            growth=math.inf,
            decay=-math.inf,
            abscissa=math.inf,
            static=math.inf,
            stiffness=math.inf,
            stiffness_max=math.inf,
        )
        r.update(window_t=np.zeros(0), window_growth=np.zeros(0), fail_t=0.0)
        if fb is None:
            self.cache[key] = r
            return r
        try:
            trials = simulate_batch(
                self.models,
                self.u0,
                dt=self.dt,
                output=C,
                reference=self.yd,
                feedback=fb,
                nominals=[self.nominal] * len(self.models),
                lab=self.lab,
            )
        except ValueError:
            self.cache[key] = r
            return r
        bad = [tr for tr in trials if tr.status != "ok"]
        if bad:
            r["fail_t"] = float(min(tr.t[-1] for tr in bad))
            self.cache[key] = r
            return r
        loops = [SampledLoop(p, self.nominal, C, fb, self.dt, lab=self.lab) for p in self.models]
        # Proposition 1 is a property of the law: its stiffness is taken without the laboratory
        # (whose delay would hide the law's dependence on the current angles)
        laws = loops if self.lab is None else [SampledLoop(p, self.nominal, C, fb, self.dt) for p in self.models]
        ab, st = -math.inf, 0.0
        for lp in loops:
            try:
                Q, QD, Z, U, YD = lp._equilibrium()
                F, G = lp.linearize(Q, QD, Z, U, YD)
                lam = np.linalg.eigvals(F[0])
                ab = max(ab, float(np.max(np.log(np.maximum(np.abs(lam), 1e-300)))) / self.dt)
                S = np.linalg.solve(np.eye(F.shape[1]) - F[0], G[0])
                st = max(st, float(np.max(np.abs(S[:n]))))
            except (ValueError, np.linalg.LinAlgError):
                ab, st = math.inf, math.inf
        r.update(abscissa=ab, static=st, offset=st * 2.0 * self._noise_input(loops[0]))
        # Proposition 1 over the nominal model's uncertainty: the worst mean along the first
        # trials of every design model (the nominal, its qbMove twin, whose stiffness grows with
        # the deflection as the hardware's, and the draws around them)
        smean, smax = 0.0, 0.0
        for lp, tr in zip(laws, trials, strict=True):
            ks = np.arange(0, tr.t.size, max(1, tr.t.size // 200))
            Z0, YD0 = self._law_inputs(lp, tr)
            try:
                D, status = lp.stiffness_along(tr.q[ks], tr.qd[ks], Z0[ks], (tr.u - tr.u_fb)[ks], YD0[ks])
            except ValueError:
                smean = smax = math.inf
                break
            if np.any(status != 0):
                smean = smax = math.inf
                break
            s = np.max(np.sum(np.abs(D), axis=2), axis=1)
            smean, smax = max(smean, float(np.mean(s))), max(smax, float(np.max(s)))
        r.update(stiffness=smean, stiffness_max=smax)
        if full:
            worst = None
            for lp, tr in zip(loops, trials, strict=True):
                g = self._growth(lp, tr)
                worst = g if worst is None else np.maximum(worst, g)
            assert worst is not None
            r.update(
                growth=float(np.max(worst)),
                decay=-float(np.mean(worst)),
                window_growth=worst,
                window_t=np.arange(worst.size) * self.nw * self.dt,
            )
        r["ok"] = True
        self.cache[key] = r
        return r

    def _noise_input(self, lp) -> float:
        """Standard deviation of u_fb at the upright from white noise on the measured positions.

        In measured mode the noise passes the derivative filter (its stationary covariance, a
        discrete Lyapunov equation) and the law's gradient with respect to the filter state;
        a trial's last input, noise included, is the equilibrium input the settle holds.
        """
        if self.noise == 0.0 or not lp.measured:
            return 0.0
        Q, QD, Z, U, YD = lp._equilibrium()
        h = 1e-6
        g = np.zeros(3)
        for i in range(3):
            zp, zm = Z.copy(), Z.copy()
            zp[:, i, 0] += h
            zm[:, i, 0] -= h
            up = lp.feedback_along(Q, QD, zp, U, YD)[1][0, 0]
            um = lp.feedback_along(Q, QD, zm, U, YD)[1][0, 0]
            g[i] = (up - um) / (2 * h)
        sy = self.noise * float(np.linalg.norm(lp.C))
        B = lp.Bd.reshape(3, 1)
        cov = scipy.linalg.solve_discrete_lyapunov(lp.Ad, sy**2 * (B @ B.T))
        return float(np.sqrt(max(g @ cov @ g, 0.0)))

    def _law_inputs(self, lp, tr):
        if lp.measured:
            Z = np.ascontiguousarray(tr.y_measured, dtype=float)
            return Z, filtered_reference(self.yd, lp.Ad, lp.Bd, Z[0])
        return np.zeros((tr.t.size, 3, lp.plant.m)), np.ascontiguousarray(self.yd, dtype=float)

    def _growth(self, lp, tr) -> np.ndarray:
        """ln rho(product of the sample Jacobians over each window) / window length, per window."""
        Z, YD = self._law_inputs(lp, tr)
        s0, s1 = lp.shift_block
        # a long delay line: its shift is not written into F (its zeros are most of F)
        compact = s1 - s0 >= _SHIFTED_MIN
        ns = s1 - s0
        shapes = lp.linearization_shapes(tr.q.shape[0], inputs=False, shift=not compact)
        if self._jacobians is None or tuple(a.shape for a in self._jacobians) != shapes:
            self._jacobians = (np.empty(shapes[0]), np.empty(shapes[1]))
        try:
            # forward differences: half the samples of central ones, precise far beyond what the
            # windows' spectral radii need (_GROWTH_STEP)
            F, V = lp.linearize(
                tr.q,
                tr.qd,
                Z,
                tr.u - tr.u_fb,
                YD,
                _GROWTH_STEP,
                W=tr.lab_state,
                inputs=False,
                shift=not compact,
                out=self._jacobians,
                differences="forward",
            )
        except ValueError:
            return np.full(1, math.inf)
        nw = self.nw
        nwin = F.shape[0] // nw
        if nwin == 0:
            return np.full(1, math.inf)
        Fw = F[: nwin * nw].reshape(nwin, nw, *F.shape[1:])
        Vw = V[: nwin * nw].reshape(nwin, nw, ns) if compact else None
        # each window's product and spectrum on its own: large ones in two halves on two threads
        # (numpy leaves the GIL in them; the same numbers for any split)
        cut = [0, nwin // 2, nwin] if lp.nx >= _THREADED_NX and nwin >= 2 else [0, nwin]
        halves = [(Fw[a:b], None if Vw is None else Vw[a:b]) for a, b in zip(cut[:-1], cut[1:], strict=True)]
        with one_blas_thread():  # in a pool worker (the same products on any number of threads)
            parts = in_threads(lambda Fh, Vh: window_products(Fh, (s0, s1), lp.plant.n, Vh), halves)
        P = [(Ph,) for Ph, _ in parts]
        logscale = np.concatenate([ls for _, ls in parts])
        rho = np.concatenate(in_threads(lambda Ph: np.max(np.abs(np.linalg.eigvals(Ph)), axis=1), P))
        with np.errstate(divide="ignore"):
            g = (np.log(rho) + logscale) / (nw * self.dt)
        return np.where(np.isfinite(g), g, np.where(rho > 1, math.inf, -1e3))


def window_products(
    Fw: np.ndarray, shift: tuple[int, int], n: int, V: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The products ``F_{W-1} ... F_0`` of each window of sample Jacobians, rescaled.

    ``Fw`` (windows, W, nx, nx); ``shift = (s0, s1)``: the states of
    :attr:`~compliant_ilc.simulate.sensitivity.SampledLoop.shift_block`, whose columns hold a
    single entry, at row ``j + n``. With ``V`` (windows, W, s1 - s0), the shifted states'
    entries, ``Fw`` holds only the other states' rows and columns (what
    :meth:`~compliant_ilc.simulate.sensitivity.SampledLoop.linearize` gives with
    ``shift=False``), the same numbers as the full matrices' without their zeros. Returns the
    products scaled every 50 samples so that long windows neither overflow nor underflow, and
    the log of the scale of each (windows,).

    The rows of the shifted states are their entry times a row of the product before; the other
    rows are the other rows' product with the other columns (the zeros left out). A product of
    matrices with every column is ``nx^3`` operations: with a delay line of 40 samples of two
    angles (``nx = 87``, 78 shifted states) the rows and columns left are 9. On the 2-core
    machine the two gave the same products, bit for bit, on the Jacobians of delays of 5, 10 and
    40 ms and of the testbed; on some other laboratory layouts (controller periods, servo or not)
    they differed in the last bits, by at most 2e-15 relative (the BLAS library sums a smaller
    product in another order). With fewer than :data:`_SHIFTED_MIN` shifted states (and the
    full matrices) the product with every column is the faster one and is taken.
    """
    nwin, nw = Fw.shape[:2]
    s0, s1 = shift
    nx = Fw.shape[2] + (0 if V is None else s1 - s0)
    P = np.broadcast_to(np.eye(nx), (nwin, nx, nx)).copy()
    logscale = np.zeros(nwin)
    shifted = V is not None or s1 - s0 >= _SHIFTED_MIN
    if shifted:
        cols = np.r_[0:s0, s1:nx]
        rows: slice | np.ndarray = slice(0, s0 + n) if s1 + n == nx else np.r_[0 : s0 + n, s1 + n : nx]
        if V is None:
            Fd = Fw[:, :, rows][:, :, :, cols]
            V = Fw[:, :, np.arange(s0, s1) + n, np.arange(s0, s1)]
        else:
            Fd = Fw
        Vs = V[..., None]  # the shifted states' entries
        Pn = np.empty_like(P)
    for i in range(nw):
        if shifted:
            Pn[:, rows] = Fd[:, i] @ P[:, cols]
            np.multiply(Vs[:, i], P[:, s0:s1], out=Pn[:, s0 + n : s1 + n])
            P, Pn = Pn, P
        else:
            P = Fw[:, i] @ P
        if i % 50 == 49:
            s = np.max(np.abs(P), axis=(1, 2))
            s = np.where(s > 0, s, 1.0)
            P /= s[:, None, None]
            logscale += np.log(s)
    return P, logscale


def _score(r, beta, min_margin, max_static):
    """Larger is better: penalties for the requirements not met, then the decay and the static gain.

    The decay is the mean of the worst-case margin and the mean decay along the swing (a loop
    that damps the whole swing, not only its worst window, leaves the learning less to
    correct); it counts up to :data:`_MARGIN_ENOUGH`; beyond, a smaller static gain (a smaller
    offset of the upright for an offset of the input) is worth more than a faster decay.
    """
    if not r["ok"]:
        return -1e6 + 1e3 * r["fail_t"]
    margin = -max(r["growth"] if r["full"] else -math.inf, r["abscissa"])
    if not math.isfinite(margin):
        return -1e5
    decay = 0.5 * (margin + r["decay"]) if r["full"] else margin
    pen = 10.0 * max(0.0, r["stiffness"] / beta - 1.0) if beta > 0 else 10.0 * r["stiffness"]
    pen += 10.0 * max(0.0, r["static"] / max_static - 1.0)
    pen += 10.0 * max(0.0, min_margin - margin)
    pen += 10.0 * max(0.0, r["offset"] / _OFFSET_TOL - 1.0)
    return min(decay, _MARGIN_ENOUGH) - r["static"] / max_static - r["offset"] / _OFFSET_TOL - pen


def design(nominal: ArmParams, output, beta: float, options) -> dict:
    """The fields of the swing design (:class:`~compliant_ilc.analysis.design.feedback.FeedbackDesign`).

    The output feedback (and the output weight) designed on the sampled closed loop along the swing.

    Parameters
    ----------
    nominal : ArmParams
        The controller's model (Gamma = D_nom^{-1}); the design never sees the plant.
    output : "auto", "tip" or array_like (n,)
        ``"auto"`` designs ``alpha`` of ``y = q_1 + alpha (q_2 + ... + q_n)`` jointly with the
        gains; weights (``"tip"``: all ones) fix the output.
    beta : float
        Bound on the mean stiffness change along the first trial (Proposition 1) [N m/rad].
    options : SwingOptions

    Returns
    -------
    dict
        The fields of the :class:`FeedbackDesign`, also when no gains meet every requirement
        (then ``meets`` is False and the summary says so).

    Raises
    ------
    ValueError
        For a bad argument, or when no candidate keeps the first trial of every design model
        within the state bounds.

    Notes
    -----
    With ``u_fb = sign D^{-1}(x) sum_i Ups_i (y_d^(i) - y^(i))`` (eqs. 7, 33) a candidate is
    scored on the design models by (i) the first trial of each (``u0`` plus the feedback), which
    must stay within the state bounds; (ii) the growth of perturbations along it: the sample's
    Jacobians ``F_k = d x_{k+1} / d x_k`` (:meth:`SampledLoop.linearize`, filter states
    included) multiplied over windows, ``ln rho(F_{k+W-1} ... F_k) / (W dt)``: the frozen-time
    spectrum would miss the growth of a loop that changes along the swing; (iii) the sampled
    loop at the upright, ``max Re ln(lambda) / dt`` and the static gain ``(I - F)^{-1} G``;
    (iv) Proposition 1's ``|S d tau_fb/dq|`` along the first trial, its mean the largest over the
    models. The margin is ``-max`` of (ii) and (iii) over the models. The search screens a grid of
    ``(alpha, Ups)`` on (i), (iii) and (iv), evaluates the best few in full, and refines the best
    with Nelder-Mead (:func:`scipy.optimize.minimize`) on the margin with penalties for the
    stiffness bound, the static gain and the required margin; the objective counts the mean of
    the margin and of the mean decay along the trial (minus the mean window growth), so that of
    two loops with the same worst window the one that damps the rest of the swing wins.
    """
    t_start = time.perf_counter()
    o = options
    yd, u0, dt, mode, bandwidth, sign, noise, lab = o.yd, o.u0, o.dt, o.mode, o.bandwidth, o.sign, o.noise, o.lab
    min_margin, max_static_gain, window, refine = o.min_margin, o.max_static_gain, o.window, o.refine
    uncertainty, draws, seed, models, gamma, gamma_model = (
        o.uncertainty,
        o.draws,
        o.seed,
        o.models,
        o.gamma,
        o.gamma_model,
    )
    if yd is None or u0 is None:
        raise ValueError("the swing strategy needs the first trial's reference yd and feedforward u0")
    if not isinstance(nominal, ArmParams):
        raise ValueError(f"nominal must be an ArmParams, got {nominal!r}")
    if nominal.m != 1:
        raise ValueError(f"the swing design needs one input (m = 1), got m = {nominal.m}")
    yd = real_array("yd", yd)
    if yd.ndim != 3 or yd.shape[1:] != (3, 1) or yd.shape[0] < 2:
        raise ValueError(f"yd must have shape (K, 3, 1) with K >= 2, got {yd.shape}")
    u0 = real_array("u0", u0)
    if u0.shape != (yd.shape[0], 1):
        raise ValueError(f"u0 must have shape ({yd.shape[0]}, 1), got {u0.shape}")
    dt = finite_float("dt", dt, positive=True)
    choice("mode", mode, FEEDBACK_MODES)
    bandwidth = finite_float("bandwidth", bandwidth, positive=True)
    sign = finite_float("sign", sign)
    if sign not in (1.0, -1.0):
        raise ValueError(f"sign must be 1 or -1, got {sign!r}")
    beta = finite_float("beta", beta, nonnegative=True)
    min_margin = finite_float("min_margin", min_margin)
    max_static_gain = finite_float("max_static_gain", max_static_gain, positive=True)
    window = finite_float("window", window, positive=True)
    noise = finite_float("noise", noise, nonnegative=True)
    choice("gamma", gamma, ("auto", "dinv", "constant"))
    lab = as_lab(lab)
    if lab is not None:
        noise = math.hypot(noise, lab.encoder_noise)
    forms = (gamma,) if gamma != "auto" else ("dinv",) if sign > 0 else ("constant", "dinv")
    refine = positive_int("refine", refine, minimum=0)
    if window > (yd.shape[0] - 1) * dt:
        raise ValueError(f"window must not exceed the trial ({(yd.shape[0] - 1) * dt:g} s), got {window!r}")
    if isinstance(gamma_model, str):
        choice("gamma_model", gamma_model, ("auto",))
        gamma_model = qbmove_twin(nominal)
    elif gamma_model is not None:
        if not isinstance(gamma_model, ArmParams):
            raise ValueError(f"gamma_model must be 'auto', an ArmParams or None, got {gamma_model!r}")
        Feedback(model=gamma_model).law_model(nominal)  # the nominal's joints, actuation and input kind
    if models is None:
        models = design_models(nominal, uncertainty=uncertainty, draws=draws, seed=seed)
    else:
        models = list(models)
        if not models or not all(isinstance(p, ArmParams) for p in models):
            raise ValueError(f"models must be a non-empty sequence of ArmParams, got {models!r}")
        if any(p.n != nominal.n or p.actuated != nominal.actuated or p.input != nominal.input for p in models):
            raise ValueError("models must have the joints, actuation and input kind of the nominal")
    if isinstance(output, str) and output == "tip":
        output = np.ones(nominal.n)
    if isinstance(output, str):
        choice("output", output, ("auto", "tip"))
        alphas = _alpha_range(nominal)
        pick = np.array(_picks(alphas))
        a_lo, a_hi = min(alphas), max(alphas)
        fixed_alpha = None
    else:
        w = real_array("output", np.ravel(output), shape=(nominal.n,))
        if w[0] != 1.0 or (nominal.n > 2 and not np.allclose(w[1:], w[1])):
            raise ValueError(f"output weights must be (1, alpha, ..., alpha), got {w.tolist()!r}")
        fixed_alpha = float(w[1]) if nominal.n > 1 else 0.0
        pick = np.array([fixed_alpha])
        a_lo = a_hi = fixed_alpha

    def search(form):
        ev = _Evaluator(nominal, models, yd, u0, dt, mode, bandwidth, sign, window, beta, noise, form, lab, gamma_model)
        screened = []
        for a in pick:
            for g0 in _GRID_UPS0:
                for g1 in _GRID_UPS1:
                    for g2 in _GRID_UPS2:
                        r = ev(a, np.array([g0, g1, g2]), False)
                        screened.append((_score(r, beta, min_margin, max_static_gain), r))
        screened.sort(key=lambda e: -e[0])
        if not screened[0][1]["ok"]:
            raise ValueError(
                "no feedback of the searched form keeps the first trial of every design model within the state "
                f"bounds (the longest reached t = {screened[0][1]['fail_t']:.3g} s)"
            )
        # the screen sees the upright only: the best few, and the best of each velocity gain (whose
        # damping along the swing the screen cannot see), get the full evaluation
        firsts = [r for _, r in screened[:_FULL]]
        for g1 in _GRID_UPS1:
            firsts.append(next(r for _, r in screened if r["ups"][1] == g1))
        full = [ev(r["alpha"], np.array(r["ups"]), True) for r in firsts if r["ok"]]
        best = max(full, key=lambda r: _score(r, beta, min_margin, max_static_gain))

        if refine > 0:
            span = max(a_hi - a_lo, 1e-9)

            def cost(v):
                a = a_lo + span * (0.5 + 0.5 * math.tanh(v[0])) if fixed_alpha is None else fixed_alpha
                ups = np.exp(np.clip(v[1:], math.log(1e-3), math.log(1e3)))
                return -_score(ev(a, ups, True), beta, min_margin, max_static_gain)

            frac = min(max((best["alpha"] - a_lo) / span, 1e-3), 1 - 1e-3) if fixed_alpha is None else 0.5
            v0 = np.concatenate([[math.atanh(2 * frac - 1)], np.log(best["ups"])])
            scipy.optimize.minimize(
                cost,
                v0,
                method="Nelder-Mead",
                options=dict(maxfev=refine, xatol=1e-2, fatol=1e-3, initial_simplex=None),
            )
            fulls = [r for r in ev.cache.values() if r["full"] and r["ok"]]
            best = max(fulls, key=lambda r: _score(r, beta, min_margin, max_static_gain))
        return best, len(ev.cache)

    # the constant form where D(x) may cross zero along the swing; D^-1(x) follows the stiffness of
    # qbMove joints along it: with both, the better design is kept
    found, errors = [], []
    for form in forms:
        try:
            found.append(search(form))
        except ValueError as exc:  # this form cannot keep the first trials bounded; the other may
            errors.append(exc)
    if not found:
        raise errors[0]
    best = max((b for b, _ in found), key=lambda r: _score(r, beta, min_margin, max_static_gain))
    evaluated = sum(n for _, n in found)
    margin = -max(best["growth"], best["abscissa"])
    return dict(
        feedback=best["fb"],
        stable=bool(margin >= min_margin),
        within_beta=bool(best["stiffness"] <= beta * (1.0 + 1e-9)),
        margin=float(margin),
        stiffness=float(best["stiffness"]),
        beta=beta,
        evaluated=evaluated,
        weights=best["weights"],
        growth=float(best["growth"]),
        decay=float(best["decay"]),
        abscissa=float(best["abscissa"]),
        static_gain=float(best["static"]),
        offset=float(best["offset"]),
        stiffness_max=float(best["stiffness_max"]),
        min_margin=min_margin,
        max_static_gain=max_static_gain,
        window_t=np.asarray(best["window_t"], dtype=float),
        window_growth=np.asarray(best["window_growth"], dtype=float),
        models=len(models),
        elapsed=time.perf_counter() - t_start,
    )


def summary(d) -> str:
    """The design: output, gains, margin, stiffness change, and whether it meets the requirements."""
    fb = d.feedback
    w = " ".join(f"{x:+.4g} q{i + 1}" for i, x in enumerate(d.weights)).lstrip("+")
    if isinstance(fb.gamma, str):
        gam = f"Gamma = {'' if fb.scale > 0 else f'{fb.scale:g} '}D^-1"
        if fb.model is not None:
            gam += f" of the {fb.model.elastic} model" + (
                f" (presets {', '.join(f'{math.degrees(x):.3g}' for x in fb.model.theta_s)} deg)"
                if fb.model.theta_s is not None
                else ""
            )
    else:
        g0 = np.atleast_2d(np.asarray(fb.gamma, dtype=float))[0, 0]
        gam = f"Gamma = {g0:.4g} (sign D^-1 held at its upright value)"
    reused = "; an earlier run's design, same model and settings" if d.reused else ""
    lines = [
        f"Feedback designed on the sampled closed loop ({fb.mode} mode, {d.models} design models, "
        f"{d.evaluated} candidates, {d.elapsed:.1f} s{reused}): y = {w}, Ups = {_fmt_gains(fb.gains)}, "
        f"{gam}.",
        f"  Worst-case margin {d.margin:.3g} 1/s (growth along the first trial {d.growth:.3g} 1/s, "
        f"upright {d.abscissa:.3g} 1/s; required {d.min_margin:g}), mean decay along it "
        f"{d.decay:.3g} 1/s; static gain at the upright "
        f"{d.static_gain:.3g} (allowed {d.max_static_gain:g}), offset from the noise held in the input "
        f"{d.offset:.2g} rad.",
        "  Stiffness change |S d tau_fb/dq| along the first trial, worst over the models: "
        f"mean {d.stiffness:.3g}, "
        f"max {d.stiffness_max:.3g} N m/rad (beta = {d.beta:g} on the mean).",
    ]
    if d.check:

        def label(a, ff) -> str:
            parts = ([f"alpha {a:.3g}"] if math.isfinite(a) else []) + (
                [] if ff is None else [f"Ups_ff {_fmt_gains(ff)}"]
            )
            return ", ".join(parts)

        runs = "; ".join(
            f"{label(a, ff)}: RMS {r:.2g} rad, end {q:.2g} rad, {qd:.2g} rad/s" for a, ff, r, q, qd, _ in d.check
        )
        alphas = {a for a, *_ in d.check}
        gains = any(ff is not None for _, ff, *_ in d.check)
        what = ("Output and feedforward gains" if len(alphas) > 1 else "Feedforward gains") if gains else "Output"
        each = ", each alpha with its own design," if len(alphas) > 1 else ""
        lines.append(
            f"  {what} chosen by a learning check ({d.check_trials} trials of the run's learner{each} "
            f"on {'the qbMove twin' if d.feedback.model is not None else 'the nominal'}"
            f" and a +-10% draw around it; the worse last trial): {runs}."
            + ("" if d.ff_gains is None else f" Chosen: Ups_ff = {_fmt_gains(d.ff_gains)}.")
        )
    if d.meets:
        lines.append("  These gains meet the margin, the static gain and the stiffness bound.")
    else:
        miss = [
            name
            for name, ok in (
                ("the margin", d.stable),
                ("the stiffness bound", d.within_beta),
                ("the static gain", d.static_ok),
            )
            if not ok
        ]
        lines.append(f"  No gains found meet all requirements: these miss {' and '.join(miss)}.")
    return "\n".join(lines)


def to_dict(d) -> dict:
    """``feedback`` (gains, gamma, scale, mode, bandwidth), ``weights``, ``margin``,
    ``growth``, ``decay``, ``abscissa`` [1/s], ``static_gain``, ``offset`` [rad], ``stiffness``,
    ``stiffness_max``, ``beta`` [N m/rad], ``min_margin``, ``max_static_gain``, ``window_t`` [s],
    ``window_growth`` [1/s], ``models``, ``evaluated``, ``elapsed`` [s], ``check`` (alpha,
    ff_gains, rms, end_q, end_qd, score per candidate), ``check_trials``, ``ff_gains`` (the
    check's choice, or None), ``reused`` and the verdicts
    ``stable``, ``within_beta``, ``static_ok``, ``meets``."""
    return dict(
        stable=d.stable,
        within_beta=d.within_beta,
        static_ok=d.static_ok,
        meets=d.meets,
        feedback=d.feedback.to_dict(),
        weights=_floats(d.weights),
        margin=_num(d.margin),
        growth=_num(d.growth),
        decay=_num(d.decay),
        abscissa=_num(d.abscissa),
        static_gain=_num(d.static_gain),
        offset=_num(d.offset),
        stiffness=_num(d.stiffness),
        stiffness_max=_num(d.stiffness_max),
        beta=_num(d.beta),
        min_margin=_num(d.min_margin),
        max_static_gain=_num(d.max_static_gain),
        window_t=_floats(d.window_t),
        window_growth=_floats(d.window_growth),
        models=int(d.models),
        evaluated=int(d.evaluated),
        elapsed=float(d.elapsed),
        check=[
            dict(
                alpha=_num(a),
                ff_gains=None if ff is None else _floats(ff),
                rms=_num(r),
                end_q=_num(q),
                end_qd=_num(qd),
                score=_num(sc),
            )
            for a, ff, r, q, qd, sc in d.check
        ],
        check_trials=int(d.check_trials),
        ff_gains=None if d.ff_gains is None else _floats(d.ff_gains),
        reused=bool(d.reused),
    )


def plot(d, *, ax=None, **kw):
    """The worst growth rate per window along the first trial against the required margin
    (:func:`compliant_ilc.plots.plot_growth`)."""
    return plots.plot_growth(d.window_t, d.window_growth, bound=-d.min_margin, upright=d.abscissa, ax=ax, **kw)
