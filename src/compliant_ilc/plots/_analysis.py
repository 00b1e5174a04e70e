"""Figures of the analysis results: spectra in the complex plane, conditions along a trial or a parameter.

The functions read the results by their attributes (they are drawn by the results' ``plot()``
methods) and return the figure; each draws into ``ax`` when it is given.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure

from . import _common as cm

if TYPE_CHECKING:
    from ..analysis.conditions import ConvergenceCheck, StiffnessCheck
    from ..analysis.design import AlphaInterval
    from ..analysis.findings import DecouplingPath

#: Markers of the complex-plane plots: poles as crosses, zeros as open circles (as in a pole-zero map).
POLE_MARKER, ZERO_MARKER = "x", "o"


def _figure_axes(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure | SubFigure, Axes]:
    if ax is None:
        fig = plt.figure(figsize=figsize, layout="constrained")
        return fig, fig.add_subplot()
    return ax.figure, ax


def plot_eigenvalues(
    poles: Mapping[str, np.ndarray] | None = None,
    zeros: Mapping[str, np.ndarray] | None = None,
    *,
    ax: Axes | None = None,
    title: str | None = None,
    figsize: tuple[float, float] = (5.5, 4.5),
) -> Figure | SubFigure:
    """Eigenvalues and transmission zeros in the complex plane (a pole-zero map).

    Parameters
    ----------
    poles : mapping of str to array_like, optional
        Label to eigenvalues [1/s] (complex, any shape), each set drawn as crosses in its own
        colour; the line's x data are the real parts, its y data the imaginary parts.
    zeros : mapping of str to array_like, optional
        Label to zeros [1/s], drawn as open circles.
    ax : Axes, optional
        Draw into these axes instead of a new figure.
    title : str, optional
        Axes title.
    figsize : (float, float)
        Size of a new figure [in].

    Returns
    -------
    Figure
        The figure (not shown; the caller saves or closes it). The imaginary axis, the boundary
        of asymptotic stability, is drawn as a vertical line at Re = 0. NaN values are not drawn.
    """
    fig, ax = _figure_axes(ax, figsize)
    ax.axvline(0.0, color="0.5", lw=0.8)
    ax.axhline(0.0, color="0.8", lw=0.6)
    i = 0
    for group, marker in ((poles, POLE_MARKER), (zeros, ZERO_MARKER)):
        for label, values in (group or {}).items():
            z = np.asarray(values, dtype=complex).ravel()
            col = cm.color(i)
            ax.plot(
                z.real,
                z.imag,
                ls="none",
                marker=marker,
                ms=8,
                mew=1.6,
                color=col,
                mfc="none" if marker == ZERO_MARKER else col,
                label=label,
            )
            i += 1
    ax.set_xlabel(r"real part $\mathrm{Re}\,\lambda$ [1/s]")
    ax.set_ylabel(r"imaginary part $\mathrm{Im}\,\lambda$ [1/s]")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title, fontsize="medium")
    cm.legend(ax)
    return fig


def plot_convergence_check(
    check: ConvergenceCheck,
    *,
    ax: Axes | None = None,
    title: str | None = None,
    figsize: tuple[float, float] = (7.0, 4.0),
) -> Figure | SubFigure:
    """The two parts of the convergence condition (9) along a trial against their bound 1.

    Parameters
    ----------
    check : ConvergenceCheck
        From :func:`~compliant_ilc.analysis.convergence_condition`: ``t`` (K,) [s],
        ``rho_fb`` and ``rho_ff`` (K,) [-].
    ax : Axes, optional
        Draw into these axes instead of a new figure.
    title : str, optional
        Axes title.
    figsize : (float, float)
        Size of a new figure [in].

    Returns
    -------
    Figure
        Lines labelled ``"feedback part"`` (rho_fb against t) and ``"feedforward part"``
        (rho_ff), the bound 1 dashed, and the intervals where a part fails shaded.
    """
    fig, ax = _figure_axes(ax, figsize)
    t = np.asarray(check.t, dtype=float)
    first = True
    for a, b in list(check.fb_violations) + list(check.ff_violations):
        cm.shade(ax, a, max(b, a + 1e-9), r"$\rho \geq 1$" if first else None, color="#f6dcdc")
        first = False
    ax.plot(t, check.rho_fb, color=cm.color(0), lw=1.5, label="feedback part")
    ax.plot(t, check.rho_ff, color=cm.color(1), lw=1.5, label="feedforward part")
    ax.axhline(1.0, color="k", ls="--", lw=1.0, label="bound 1")
    ax.set_ylabel(r"contraction $\rho$ of eq. (9)")
    cm.finish_time_axis(ax, float(t[-1]) if t.size else 0.0)
    if title:
        ax.set_title(title, fontsize="medium")
    cm.legend(ax)
    return fig


def plot_stiffness_check(
    check: StiffnessCheck,
    *,
    ax: Axes | None = None,
    title: str | None = None,
    figsize: tuple[float, float] = (7.0, 4.0),
) -> Figure | SubFigure:
    """The feedback's stiffness change ``|S d tau_fb/dq|`` along the trials against beta (Proposition 1).

    Parameters
    ----------
    check : StiffnessCheck
        From :func:`~compliant_ilc.analysis.stiffness_change`: ``t`` (S,) [s], ``trial`` (S,),
        ``distance`` (S,) [N m/rad] and ``beta`` [N m/rad].
    ax : Axes, optional
        Draw into these axes instead of a new figure.
    title : str, optional
        Axes title.
    figsize : (float, float)
        Size of a new figure [in].

    Returns
    -------
    Figure
        One line per trial, labelled ``"trial j"`` (1-based), distance against time, and the
        bound beta dashed.
    """
    fig, ax = _figure_axes(ax, figsize)
    t = np.asarray(check.t, dtype=float)
    trial = np.asarray(check.trial)
    dist = np.asarray(check.distance, dtype=float)
    for i, j in enumerate(np.unique(trial)):
        sel = trial == j
        ax.plot(t[sel], dist[sel], color=cm.color(i), lw=1.5, label=f"trial {int(j) + 1}")
    ax.axhline(check.beta, color="k", ls="--", lw=1.0, label=rf"$\beta$ = {check.beta:g}")
    ax.set_ylabel(r"$|S\,\partial\tau_\mathrm{fb}/\partial q|$ [N m/rad]")
    cm.finish_time_axis(ax, float(t.max()) if t.size else 0.0)
    if title:
        ax.set_title(title, fontsize="medium")
    cm.legend(ax)
    return fig


def plot_decoupling_path(
    path: DecouplingPath, *, ax: Axes | None = None, title: str | None = None, figsize: tuple[float, float] = (6.0, 4.0)
) -> Figure | SubFigure:
    """The decoupling matrix along the reference (Assumption A2): D, or det D for several outputs.

    Parameters
    ----------
    path : DecouplingPath
        From :func:`~compliant_ilc.analysis.decoupling_path`: ``y`` (K, m) [rad] and
        ``determinant`` (K,) (1/(kg m^2) for a torque input, 1/s^2 for a motor-equilibrium input).
    ax : Axes, optional
        Draw into these axes instead of a new figure.
    title : str, optional
        Axes title.
    figsize : (float, float)
        Size of a new figure [in].

    Returns
    -------
    Figure
        One line labelled ``"D"`` (``"det D"`` for m > 1) against the reference output y_d [rad]
        (against the sample index for m > 1), and the zero line A2 forbids.
    """
    fig, ax = _figure_axes(ax, figsize)
    m = path.D.shape[1]
    det = np.asarray(path.determinant, dtype=float)
    x = np.asarray(path.y, dtype=float)[:, 0] if m == 1 else np.arange(det.size)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.plot(x, det, color=cm.color(0), lw=1.6, label="D" if m == 1 else "det D")
    ax.set_xlabel("reference output $y_d$ [rad]" if m == 1 else "reference sample")
    ax.set_ylabel(r"decoupling $D = C M^{-1} \partial F/\partial u$" if m == 1 else r"$\det D$")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title, fontsize="medium")
    cm.legend(ax)
    return fig


def plot_alpha_interval(
    interval: AlphaInterval,
    *,
    beta: float | None = None,
    ax: Axes | tuple[Axes, Axes] | None = None,
    title: str | None = None,
    figsize: tuple[float, float] = (6.5, 5.0),
) -> Figure | SubFigure:
    """Margin and stiffness change of the outputs y = q_1 + alpha (q_2 + ... + q_n) against alpha.

    Parameters
    ----------
    interval : AlphaInterval
        From :func:`~compliant_ilc.analysis.design_output` (its ``alpha``): the grid ``alphas``
        (G,), ``margins`` (G,) [1/s] (-inf where D vanishes or changes sign; not drawn there),
        ``stiffness`` (G,) [N m/rad], ``intervals``, ``beta_intervals`` and ``best_alpha``.
    beta : float, optional
        Stiffness bound [N m/rad] drawn on the stiffness panel.
    ax : Axes or (Axes, Axes), optional
        Draw into existing axes: a pair ``(ax_margin, ax_stiffness)``, or one axes that then
        carries the stiffness on a twin right axis.
    title : str, optional
        Title of the margin panel.
    figsize : (float, float)
        Size of a new figure [in].

    Returns
    -------
    Figure
        The margin line ``"margin"`` (its y axis limited to the informative range near the
        admissible alpha) with the admissible intervals shaded (those within beta darker) and
        the best alpha marked; the stiffness line (labelled ``|S d tau_fb/dq|`` in mathtext) with
        beta dashed.
    """
    fig: Figure | SubFigure  # the subfigure holding ``ax`` when one is given there
    if ax is None:
        fig = plt.figure(figsize=figsize, layout="constrained")
        a_m, a_s = fig.subplots(2, 1, sharex=True)
    elif isinstance(ax, Axes):
        fig, a_m, a_s = ax.figure, ax, ax.twinx()
    else:
        a_m, a_s = ax
        fig = a_m.figure
    alphas = np.asarray(interval.alphas, dtype=float)
    margins = np.asarray(interval.margins, dtype=float)
    for k, (lo, hi) in enumerate(interval.intervals):
        cm.shade(a_m, lo, hi, "admissible" if k == 0 else None, color="#dcebdc")
    for k, (lo, hi) in enumerate(interval.beta_intervals):
        cm.shade(a_m, lo, hi, r"admissible, within $\beta$" if k == 0 else None, color="#b5d6b5")
    a_m.plot(alphas, np.where(np.isfinite(margins), margins, np.nan), color=cm.color(0), lw=1.5, label="margin")
    a_m.axhline(0.0, color="k", lw=0.8)
    if np.isfinite(interval.best_alpha):
        a_m.axvline(
            interval.best_alpha, color=cm.color(3), ls=":", lw=1.2, label=rf"best $\alpha$ = {interval.best_alpha:.3g}"
        )
    a_m.set_ylabel("margin [1/s]")
    # near D = 0 the margin and the stiffness change blow up; limit the axes to the informative range
    finite = margins[np.isfinite(margins)]
    if finite.size:
        top = max(float(finite.max()), 1.0)
        a_m.set_ylim(max(float(finite.min()), -3.0 * top) - 0.05 * top, 1.15 * top)
    col = cm.color(1)
    stiffness = np.asarray(interval.stiffness, dtype=float)
    a_s.plot(alphas, stiffness, color=col, lw=1.3, label=r"$|S\,\partial\tau_\mathrm{fb}/\partial q|$")
    if np.any(np.isfinite(stiffness)):
        typical = max(float(np.nanmedian(stiffness)), beta or 0.0, 1e-12)
        a_s.set_ylim(0.0, min(float(np.nanmax(stiffness)), 5.0 * typical) * 1.05)
    if beta is not None:
        a_s.axhline(beta, color=col, ls="--", lw=1.0, label=rf"$\beta$ = {beta:g}")
    a_s.set_ylabel(r"$|S\,\partial\tau_\mathrm{fb}/\partial q|$ [N m/rad]")
    a_s.set_xlabel(r"$\alpha$")
    if not isinstance(ax, Axes):
        a_m.grid(True, alpha=0.3)
        a_s.grid(True, alpha=0.3)
        cm.legend(a_s)
        cm.legend(a_m)
    else:
        a_m.set_xlabel(r"$\alpha$")
        cm.legend(a_m, a_s)
    lo, hi = interval.search_range
    a_m.set_xlim(lo, hi)
    if title:
        a_m.set_title(title, fontsize="medium")
    return fig


def plot_growth(
    t,
    growth,
    *,
    bound: float | None = None,
    upright: float | None = None,
    ax: Axes | None = None,
    title: str | None = None,
    figsize: tuple[float, float] = (6.0, 4.0),
) -> Figure | SubFigure:
    """Growth rate of perturbations along a trial, window by window, against the margin required.

    Parameters
    ----------
    t : array_like, shape (W,)
        Start time of each window [s].
    growth : array_like, shape (W,)
        ``ln rho`` of the product of the sample Jacobians over the window, per second [1/s].
    bound : float, optional
        The largest growth rate allowed (minus the required margin) [1/s], drawn as a dashed line.
    upright : float, optional
        The sampled loop's abscissa at the upright [1/s], drawn as a dotted line.
    ax : Axes, optional
        Draw into these axes instead of a new figure.
    title : str, optional
        Axes title.
    figsize : (float, float)
        Size of a new figure [in].

    Returns
    -------
    Figure
        A step line labelled ``"along the trial"`` and, when given, lines ``"allowed"`` and
        ``"at the upright"``.
    """
    fig, ax = _figure_axes(ax, figsize)
    t = np.asarray(t, dtype=float)
    g = np.asarray(growth, dtype=float)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.step(t, g, where="post", color=cm.color(0), lw=1.6, label="along the trial")
    if bound is not None:
        ax.axhline(bound, color=cm.color(1), ls="--", lw=1.2, label="allowed")
    if upright is not None and np.isfinite(upright):
        ax.axhline(upright, color=cm.color(2), ls=":", lw=1.2, label="at the upright")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("growth rate [1/s]")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title, fontsize="medium")
    cm.legend(ax)
    return fig
