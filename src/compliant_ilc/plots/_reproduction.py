"""Figures of the Sec. IV reproduction (``REPRODUCTION.md``), drawn from its result dicts.

A run is one entry of a reproduction's results: a dict with ``rms`` (list of float, RMS of
y_d - y per trial [rad]), ``diverged`` (bool) and, for the first draw of a scenario, ``trace``:
the last trial sampled at times ``t`` (K,) [s] with the output ``y`` and reference ``yd`` (K,)
[rad], the joint angles ``q`` (K, n) [rad], the input ``u`` and its feedback part ``u_fb`` (K,)
[N m or rad], the first trial's feedforward ``u0`` at times ``t0``, ``complete`` (bool: the
trial ran to its end) and, when the arm was held after it, the continuation's ``cont_t`` and
``cont_q``. Missing entries are left out of a figure rather than raising.

The figures are :class:`matplotlib.figure.Figure` objects outside pyplot: nothing to close,
and the caller's backend is left alone.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

#: A run of the reproduction: one result dict (see the module's docstring).
Run = Mapping

#: Width [in] of one configuration's panel and the figures' height [in].
_PANEL_WIDTH, _HEIGHT = 4.2, 3.4


class Panel(NamedTuple):
    """One configuration's panel of a reproduction figure.

    Attributes
    ----------
    title : str
        The panel's title (the configuration's label).
    color : str
        The configuration's colour (the panel's note when no trial completed).
    runs : Mapping of str to sequence of Run
        The runs of each case (several: uncertainty draws, the first one with the trace), in the
        order of the figure's cases; case ``i`` is drawn in colour ``i`` of ``tab10``. A case
        without runs is skipped, and the cases after it keep their colours.
    """

    title: str
    color: str
    runs: Mapping[str, Sequence[Run]]


def _legend(ax: Axes, **kw) -> None:
    """A legend of every labelled entry (these figures' panels hold few), none when there is none."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def _case_color(i: int) -> tuple[float, float, float, float]:
    """The colour of the figure's case ``i`` (RGBA)."""
    return mpl.colormaps["tab10"](i % 10)


def _first_trace(runs: Sequence[Run]) -> Mapping | None:
    """The trace of the first run (the first draw), or None."""
    return runs[0].get("trace") if runs else None


def _panels_figure(panels: Sequence[Panel]) -> tuple[Figure, np.ndarray]:
    """A figure with one panel per configuration, side by side, sharing the y axis."""
    if not panels:
        raise ValueError("panels must hold at least one Panel, got none")
    fig = Figure(figsize=(_PANEL_WIDTH * len(panels), _HEIGHT))
    axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)[0]
    return fig, axes


def _finish(fig: Figure, axes: np.ndarray, ylabel: str, title: str) -> Figure:
    axes[0].set_ylabel(ylabel)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def _draw_case_rms(ax: Axes, runs: Sequence[Run], label: str, color, *, band: bool = False) -> None:
    """RMS per iteration of a case on a log axis: its one run, or the median and min-max of its draws.

    A single run that diverged ends in a cross. ``band`` takes effect with more than one run
    that completed a trial; without any, the case only gets a legend entry.
    """
    rms = [r["rms"] for r in runs if r.get("rms")]
    if not rms:
        ax.plot([], [], color=color, label=f"{label} (no complete trial)")
        return
    if band and len(rms) > 1:
        L = max(len(x) for x in rms)
        A = np.full((len(rms), L), np.nan)
        for i, x in enumerate(rms):
            A[i, : len(x)] = x
        it = np.arange(1, L + 1)
        ax.fill_between(it, np.nanmin(A, 0), np.nanmax(A, 0), color=color, alpha=0.2)
        ax.semilogy(it, np.nanmedian(A, 0), "o-", ms=3, color=color, label=f"{label} (median, {len(rms)} draws)")
    else:
        x = rms[0]
        ax.semilogy(np.arange(1, len(x) + 1), x, "o-", ms=3, color=color, label=label)
        if runs[0].get("diverged"):
            ax.semilogy([len(x)], [x[-1]], "x", ms=9, color=color)


def plot_reproduction_rms(panels: Sequence[Panel], *, title: str) -> Figure:
    """RMS of y_d - y [rad] per iteration, one panel per configuration, one curve per case.

    A case with several runs (uncertainty draws) shows their median and min-max band; a panel
    where no run completed a trial says so.

    Parameters
    ----------
    panels : sequence of Panel
        The configurations, left to right.
    title : str
        The figure's title.

    Returns
    -------
    Figure

    Raises
    ------
    ValueError
        If ``panels`` is empty.
    """
    fig, axes = _panels_figure(panels)
    for ax, panel in zip(axes, panels, strict=True):
        for i, (case, runs) in enumerate(panel.runs.items()):
            if runs:
                _draw_case_rms(ax, runs, case, _case_color(i), band=len(runs) > 1)
        if not any(r.get("rms") for runs in panel.runs.values() for r in runs):
            ax.text(
                0.5,
                0.5,
                "no trial completed:\nevery run stopped in trial 1",
                transform=ax.transAxes,
                ha="center",
                va="center",
                fontsize=9,
                color=panel.color,
            )
            ax.set_xlim(0.5, 15.5)
        ax.set_title(panel.title, fontsize=9)
        ax.set_xlabel("iteration")
        ax.grid(True, which="both", alpha=0.3)
        _legend(ax, fontsize=6, loc="upper right")
    return _finish(fig, axes, "RMS of y_d - y over [0, t_f] [rad]", title)


def plot_reproduction_tracking(panels: Sequence[Panel], *, title: str) -> Figure:
    """The output y [rad] of each case's last trial against t [s], with y_d dashed, per configuration.

    Drawn from the trace of each case's first run; a trial that stopped early is marked in the
    legend. Cases without a trace are skipped.

    Parameters
    ----------
    panels : sequence of Panel
        The configurations, left to right.
    title : str
        The figure's title.

    Returns
    -------
    Figure

    Raises
    ------
    ValueError
        If ``panels`` is empty.
    """
    fig, axes = _panels_figure(panels)
    for ax, panel in zip(axes, panels, strict=True):
        drew_ref = False
        for i, (case, runs) in enumerate(panel.runs.items()):
            tr = _first_trace(runs)
            if not tr:
                continue
            if not drew_ref:
                ax.plot(tr["t"], tr["yd"], "k--", lw=1, label="y_d")
                drew_ref = True
            ax.plot(
                tr["t"], tr["y"], color=_case_color(i), lw=1.2, label=case + ("" if tr["complete"] else " (stopped)")
            )
        ax.set_title(panel.title, fontsize=9)
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
        _legend(ax, fontsize=6, loc="lower right")
    return _finish(fig, axes, "output y at the last iteration [rad]", title)


def plot_reproduction_joints(panels: Sequence[Panel], *, title: str) -> Figure:
    """Every joint angle q_i [rad] of the last trial against t [s], per configuration, of one case.

    The continuation after the trial (the arm held) is drawn fainter over a shaded span; 0 and
    pi are dotted.

    Parameters
    ----------
    panels : sequence of Panel
        The configurations, left to right, each with the runs of one case.
    title : str
        The figure's title.

    Returns
    -------
    Figure

    Raises
    ------
    ValueError
        If ``panels`` is empty or a panel holds more than one case.
    """
    for panel in panels:
        if len(panel.runs) > 1:
            raise ValueError(f"panels must hold one case each, got {list(panel.runs)} in {panel.title!r}")
    fig, axes = _panels_figure(panels)
    for ax, panel in zip(axes, panels, strict=True):
        tr = next((_first_trace(runs) for runs in panel.runs.values()), None)
        if tr:
            q = np.asarray(tr["q"])
            for i in range(q.shape[1]):
                ax.plot(tr["t"], q[:, i], label=f"q{i + 1}")
            if "cont_t" in tr:
                cq = np.asarray(tr["cont_q"])
                for i in range(cq.shape[1]):
                    ax.plot(tr["cont_t"], cq[:, i], color=f"C{i}", lw=1, alpha=0.6)
                ax.axvspan(tr["cont_t"][0], tr["cont_t"][-1], color="0.9", label="continuation")
        ax.axhline(np.pi, color="k", lw=0.6, ls=":")
        ax.axhline(0.0, color="k", lw=0.6, ls=":")
        ax.set_title(panel.title, fontsize=9)
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
        _legend(ax, fontsize=6)
    return _finish(fig, axes, "joint angle at the last iteration [rad]", title)


def plot_reproduction_input(panels: Sequence[Panel], *, title: str) -> Figure:
    """The last trial's input split into feedforward u - u_fb (solid) and feedback u_fb (dashed), per configuration.

    Parameters
    ----------
    panels : sequence of Panel
        The configurations, left to right.
    title : str
        The figure's title.

    Returns
    -------
    Figure

    Raises
    ------
    ValueError
        If ``panels`` is empty.
    """
    fig, axes = _panels_figure(panels)
    for ax, panel in zip(axes, panels, strict=True):
        for i, (case, runs) in enumerate(panel.runs.items()):
            tr = _first_trace(runs)
            if not tr:
                continue
            u = np.asarray(tr["u"])
            ufb = np.asarray(tr["u_fb"])
            ax.plot(tr["t"], u - ufb, color=_case_color(i), lw=1.2, label=f"{case}: feedforward")
            ax.plot(tr["t"], ufb, color=_case_color(i), lw=0.8, ls="--", label=f"{case}: feedback")
        ax.set_title(panel.title, fontsize=9)
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
        _legend(ax, fontsize=5, ncol=2)
    return _finish(fig, axes, "input at the last iteration [N m]", title)


def plot_reproduction_guesses(runs: Mapping[str, Sequence[Run]], *, title: str) -> Figure:
    """The initial guess u_0 [N m] of each case against t [s] (the first trial's feedforward).

    Parameters
    ----------
    runs : Mapping of str to sequence of Run
        The runs of each case in one configuration; the first run's trace is drawn.
    title : str
        The figure's title.

    Returns
    -------
    Figure
    """
    fig = Figure(figsize=(5.5, _HEIGHT))
    ax = fig.add_subplot()
    for case, case_runs in runs.items():
        tr = _first_trace(case_runs)
        if tr:
            ax.plot(tr["t0"], tr["u0"], label=case)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("initial guess u_0 [N m]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    _legend(ax, fontsize=7)
    fig.tight_layout()
    return fig


def _experiment_panels(trace: Mapping) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The data of an experiment's trace panels: y - y_d, theta_e and both deflections (q1 - theta_e, then q2)."""
    u = np.asarray(trace["u"])
    q = np.asarray(trace["q"])
    return np.asarray(trace["y"]) - np.asarray(trace["yd"]), u, np.r_[q[:, 0] - u, q[:, 1]]


def _fit_limits(axes: Sequence[Axes], traces: Sequence[Mapping]) -> None:
    """Fit the y-limits of the trace panels to ``traces`` (10% margin)."""
    data = [_experiment_panels(tr) for tr in traces]
    for k, ax in enumerate(axes):
        v = np.concatenate([d[k] for d in data])
        lo, hi = float(np.min(v)), float(np.max(v))
        pad = 0.1 * max(hi - lo, 1e-6)
        ax.set_ylim(lo - pad, hi + pad)


def plot_reproduction_experiment(
    runs: Mapping[str, Run],
    *,
    colors: Mapping[str, str],
    title: str,
    limits_from: Sequence[str] = (),
    rms_bound: float = 1e-2,
) -> Figure:
    """One emulated experiment of the 2-DoF qbMove arm in every configuration, in four panels.

    RMS of y_d - y [rad] per trial on a log axis with the pass bound dotted; the tracking error
    y - y_d [rad], the input theta_e [rad], and the deflections q1 - theta_e (solid) and q2
    (dashed) [rad] of the last trial against t [s].

    Parameters
    ----------
    runs : Mapping of str to Run
        The run of each configuration (first draw, with its trace).
    colors : Mapping of str to str
        The colour of each configuration, in drawing and legend order; a configuration without
        a run is skipped.
    title : str
        The figure's title.
    limits_from : sequence of str
        The configurations whose traces set the y-limits of the three trace panels (a diverged
        run would set the scale and flatten the others; it runs off the panels). Default: none,
        matplotlib's own limits over every line.
    rms_bound : float
        The pass bound on the final RMS [rad], dotted in the first panel.

    Returns
    -------
    Figure
    """
    fig = Figure(figsize=(16.0, _HEIGHT))
    axes = fig.subplots(1, 4)
    for config, color in colors.items():
        r = runs.get(config)
        if r is None:
            continue
        kw = dict(color=color, label=config, lw=1.2)
        if r.get("rms"):
            axes[0].semilogy(np.arange(1, len(r["rms"]) + 1), r["rms"], marker="o", ms=3, **kw)
        tr = r.get("trace")
        if not tr:
            continue
        err, u, _ = _experiment_panels(tr)
        t = np.asarray(tr["t"])
        axes[1].plot(t, err, **kw)
        axes[2].plot(t, u, **kw)
        q = np.asarray(tr["q"])
        axes[3].plot(t, q[:, 0] - u, ls="-", **kw)
        axes[3].plot(t, q[:, 1], ls="--", color=color, lw=1.0)
    scaled = [runs[c]["trace"] for c in colors if c in limits_from and runs.get(c) and runs[c].get("trace")]
    if scaled:
        _fit_limits(axes[1:], scaled)
    axes[0].axhline(rms_bound, color="k", lw=0.8, ls=":")
    axes[0].set(xlabel="trial", ylabel="RMS of y_d - y [rad]", title="error per trial")
    axes[1].set(xlabel="t [s]", ylabel="y - y_d [rad]", title="tracking, last trial")
    axes[2].set(xlabel="t [s]", ylabel="θ_e [rad]", title="input θ_e, last trial")
    axes[3].set(xlabel="t [s]", ylabel="deflection [rad]", title="q1 - θ_e (solid), q2 (dashed)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    _legend(axes[0], fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
