"""Figures of one learning run: RMS per iteration, tracking, joints, input, initial guess."""

from __future__ import annotations

import os
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure
from matplotlib.ticker import MaxNLocator

from .._checks import choice, finite_float
from ..system.output import describe_output
from . import _common as cm
from ._kinds import KINDS, SAVED_KINDS

if TYPE_CHECKING:
    from ..ilc.loop import LearningResult

_SIZES = {
    "summary": (11.0, 7.5),
    "rms": (6.0, 4.0),
    "tracking": (7.0, 5.0),
    "joints": (7.0, 4.0),
    "input": (7.0, 4.0),
    "guesses": (7.0, 4.0),
}


def heading(result: LearningResult) -> str:
    """One line naming the arm, the output and how the run ended."""
    j = result.iterations
    text = f"{result.plant.n}-DoF arm, {describe_output(result.C)}, {j} iteration{'' if j == 1 else 's'}"
    if result.diverged:
        text += " (diverged)"
    return text


def _trial_index(result: LearningResult, iteration) -> int:
    n = len(result.trials)
    if n == 0:
        raise ValueError("result has no trials to plot")
    if isinstance(iteration, bool) or not isinstance(iteration, (int, np.integer)) or not -n <= iteration < n:
        raise ValueError(f"iteration must be an integer index into the {n} trials, got {iteration!r}")
    return int(iteration) % n


def _iteration_of(result: LearningResult, j: int) -> int:
    """The iteration (1-based) of ``result.trials[j]`` (a lean run keeps only some trials)."""
    kept = getattr(result, "trial_iterations", None)
    return int(kept[j]) if kept is not None and len(kept) == len(result.trials) else j + 1


def draw_rms(result: LearningResult, ax: Axes) -> list:
    """RMS of y_d - y per iteration on a log axis (and over the hold when there is one)."""
    it = np.arange(1, result.rms.size + 1)
    if result.rms.size == 0:
        ax.set_yscale("log")
        ax.set_xlim(0.5, 1.5)
        ax.set_xticks([1])
        why = textwrap.fill(result.stop_reason, 48)
        ax.text(
            0.5, 0.5, f"no completed trial:\n{why}", transform=ax.transAxes, ha="center", va="center", fontsize="small"
        )
        lines = []
    else:
        lines = ax.semilogy(it, result.rms, "o-", color=cm.color(0), label=r"RMS over $[0, t_f]$")
    hold = np.asarray(result.rms_hold, dtype=float)
    if result.hold > 0 and np.any(np.isfinite(hold)):
        lines += ax.semilogy(it, hold, "s--", color=cm.color(1), label=r"RMS over the hold")
    ax.set_xlabel("iteration $j$")
    ax.set_ylabel(r"RMS of $y_d - y$ [rad]")
    if result.rms.size:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlim(0.6, result.rms.size + 0.4)
    ax.grid(True, which="major", alpha=0.3)
    ax.grid(True, which="minor", alpha=0.1)
    cm.legend(ax)
    return lines


def draw_tracking(result: LearningResult, ax_y: Axes, ax_e: Axes, *, iteration: int = -1, twin: bool = False) -> list:
    """y_d and y of the chosen (default last) and first trials on ``ax_y``, y_d - y on ``ax_e``.

    ``twin=True`` when ``ax_e`` is a twin (right-hand) axis of ``ax_y`` rather than a panel below.
    """
    j = _trial_index(result, iteration)
    tr, first = result.trials[j], result.trials[0]
    it, it0 = _iteration_of(result, j), _iteration_of(result, 0)
    m = result.yd.shape[2]
    y_tr = cm.output_of(tr, result.C)
    lines = []
    cm.shade(ax_y, result.tf, result.t[-1], "hold")
    if not twin:
        cm.shade(ax_e, result.tf, result.t[-1], None)
    for c in range(m):
        y = cm.sub("y", c, m)
        yd = "$y_d$" if m == 1 else f"$y_{{d,{c + 1}}}$"
        err = "$y_d - y$" if m == 1 else f"$y_{{d,{c + 1}}} - y_{{{c + 1}}}$"
        lines += ax_y.plot(result.t, result.yd[:, 0, c], color="k" if c == 0 else "0.45", lw=1.0, label=yd)
        lines += ax_y.plot(tr.t, y_tr[:, c], color=cm.color(3 * c), lw=1.6, label=f"{y}, iteration {it}")
        if j != 0:
            lines += ax_y.plot(
                first.t,
                cm.output_of(first, result.C)[:, c],
                "--",
                color=cm.color(3 * c + 1),
                lw=1.2,
                label=f"{y}, iteration {it0}",
            )
        k = tr.t.size
        lines += ax_e.plot(
            tr.t, result.yd[:k, 0, c] - y_tr[:, c], color=cm.color(3 * c + 2), lw=1.0, label=f"{err}, iteration {it}"
        )
    ax_y.set_ylabel("output $y$ [rad]")
    ax_e.set_ylabel(r"error $y_d - y$ [rad]")
    ax_e.axhline(0.0, color="0.5", lw=0.6)
    ax_e.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
    cm.finish_time_axis(ax_y if twin else ax_e, result.t[-1])
    if not twin:
        ax_y.grid(True, alpha=0.3)
        if ax_e.get_shared_x_axes().joined(ax_y, ax_e):
            ax_y.tick_params(labelbottom=False)
            ax_y.set_xlabel("")
        cm.legend(ax_e, loc="upper right")
    cm.pi_ticks(ax_y)
    cm.legend(ax_y, ax_e if twin else None, loc="upper left")
    return lines


def draw_joints(result: LearningResult, ax: Axes, *, iteration: int = -1) -> list:
    """Every joint angle of a trial, its upright value dotted, and the continuation shaded."""
    j = _trial_index(result, iteration)
    tr = result.trials[j]
    up = result.plant.upright()
    n = result.plant.n
    lines = []
    t_end = tr.t[-1]
    cont = result.continuation if j == len(result.trials) - 1 else None
    cm.shade(ax, result.tf, min(t_end, result.t[-1]), "hold")
    if cont is not None and cont.t.size > 1:
        cm.shade(ax, t_end, t_end + cont.t[-1], r"continuation, $u$ held", color=cm.CONTINUATION_COLOR)
    for i in range(n):
        col = cm.color(i)
        lines += ax.plot(tr.t, tr.q[:, i], color=col, lw=1.5, label=f"$q_{{{i + 1}}}$")
        if cont is not None:
            lines += ax.plot(t_end + cont.t, cont.q[:, i], color=col, lw=1.5)
    for i in range(n):
        ax.axhline(up[i], color=cm.color(i), ls=":", lw=1.0, label=r"upright $\bar q_i$" if i == 0 else None)
    ax.set_ylabel("joint angle $q_i$ [rad]")
    cm.finish_time_axis(ax, max(result.t[-1], t_end + (cont.t[-1] if cont is not None else 0.0)))
    cm.pi_ticks(ax)
    cm.legend(ax, loc="best")
    return lines


def draw_input(result: LearningResult, ax: Axes, *, iteration: int = -1) -> list:
    """The input of a trial and its split into feedforward and feedback."""
    j = _trial_index(result, iteration)
    tr = result.trials[j]
    p = result.plant
    lines = []
    cm.shade(ax, result.tf, result.t[-1], "hold")
    for c in range(p.m):
        lines += ax.plot(tr.t, tr.u[:, c], color=cm.color(3 * c), lw=1.8, label=f"{cm.input_name(p, c)} (total)")
        lines += ax.plot(
            tr.t,
            tr.u_ff[:, c],
            "--",
            color=cm.color(3 * c + 1),
            lw=1.3,
            label=f"feedforward {cm.input_name(p, c, 'ff')}",
        )
        lines += ax.plot(
            tr.t, tr.u_fb[:, c], color=cm.color(3 * c + 2), lw=1.0, label=f"feedback {cm.input_name(p, c, 'fb')}"
        )
    _upright_lines(ax, p)
    ax.set_ylabel(cm.input_label(p))
    ax.axhline(0.0, color="0.5", lw=0.6)
    cm.finish_time_axis(ax, result.t[-1])
    cm.legend(ax, loc="best")
    return lines


def draw_guesses(result: LearningResult, ax: Axes) -> list:
    """The first trial's feedforward, i.e. the initial guess u_0."""
    tr = result.trials[0]
    p = result.plant
    name = (result.config.get("learning") or {}).get("initial_guess")
    how = f" ({name})" if name else ""
    lines = []
    for c in range(p.m):
        lines += ax.plot(
            tr.t, tr.u_ff[:, c], color=cm.color(c), lw=1.6, label=f"initial guess {cm.input_name(p, c, '0')}{how}"
        )
    _upright_lines(ax, p)
    ax.set_ylabel(cm.input_label(p))
    cm.finish_time_axis(ax, result.t[-1])
    cm.legend(ax, loc="best")
    return lines


def _upright_lines(ax: Axes, plant) -> None:
    u_eq = cm.upright_input(plant)
    if u_eq is None:
        return
    for c, v in enumerate(u_eq):
        ax.axhline(v, color="0.4", ls=":", lw=1.0, label="holds the upright" if c == 0 else None)


def _new(kind: str, figsize) -> Figure:
    return plt.figure(figsize=_SIZES[kind] if figsize is None else figsize, layout="constrained")


def plot_learning(
    result: LearningResult,
    kind: str = "summary",
    *,
    ax: Axes | tuple[Axes, Axes] | None = None,
    iteration: int = -1,
    figsize: tuple[float, float] | None = None,
    return_artists: bool = False,
):
    """Draw one figure of a learning run.

    Parameters
    ----------
    result : LearningResult
        The run, from :func:`~compliant_ilc.ilc.phases.swing_up` or
        :func:`~compliant_ilc.ilc.loop.run_learning`.
    kind : {"summary", "rms", "tracking", "joints", "input", "guesses"}
        ``"rms"``: RMS of y_d - y [rad] per iteration on a log axis, with the hold RMS when
        the run has a hold. ``"tracking"``: y_d and y [rad] of the last trial (and of the
        first, dashed) above the error y_d - y [rad] of the last trial. ``"joints"``: every
        joint angle q_i [rad] of the last trial against time, its upright value dotted, and
        the continuation with the held equilibrium input shaded. ``"input"``: the input of
        the last trial and its feedforward and feedback parts. ``"guesses"``: the first
        trial's feedforward, the initial guess u_0. ``"summary"``: rms, tracking, joints and
        input in a 2 x 2 grid. Inputs are in N m, or in rad when the input is the motor
        equilibrium (``result.plant.input == "equilibrium"``).
    ax : Axes or (Axes, Axes), optional
        Draw into existing axes instead of a new figure. For ``"tracking"`` a pair
        ``(ax_y, ax_error)``; a single axes then carries the error on a twin right axis.
        Not accepted for ``"summary"``.
    iteration : int
        Index of the trial shown as "last" by tracking, joints and input (default -1, the
        last trial; the continuation is drawn only with the last trial).
    figsize : (float, float), optional
        Size of a new figure [in].
    return_artists : bool
        Also return the drawn lines.

    Returns
    -------
    fig : Figure
        The figure (not shown; the caller saves or closes it).
    artists : dict of str to list of Line2D
        Only with ``return_artists=True``: the data lines of each panel (``"rms"``,
        ``"tracking"``, ``"joints"``, ``"input"``, ``"guesses"``), axis lines excluded.

    Raises
    ------
    ValueError
        If ``kind`` or ``iteration`` is not acceptable, or the run has no trials.
    """
    choice("kind", kind, KINDS)
    if not cm.is_run(result):
        raise ValueError(f"result must be a LearningResult, got {type(result).__name__}")
    _trial_index(result, iteration)
    if kind == "summary" and ax is not None:
        raise ValueError("ax is not accepted for kind='summary', which makes its own 2 x 2 figure")
    artists: dict[str, list] = {}
    fig: Figure | SubFigure  # the subfigure holding ``ax`` when one is given there
    if kind == "summary":
        fig = _new(kind, figsize)
        gs = fig.add_gridspec(2, 2)
        a_rms = fig.add_subplot(gs[0, 0])
        inner = gs[0, 1].subgridspec(2, 1, height_ratios=(2, 1))
        a_y = fig.add_subplot(inner[0])
        a_e = fig.add_subplot(inner[1], sharex=a_y)
        a_j = fig.add_subplot(gs[1, 0])
        a_u = fig.add_subplot(gs[1, 1])
        artists["rms"] = draw_rms(result, a_rms)
        artists["tracking"] = draw_tracking(result, a_y, a_e, iteration=iteration)
        artists["joints"] = draw_joints(result, a_j, iteration=iteration)
        artists["input"] = draw_input(result, a_u, iteration=iteration)
        fig.suptitle(heading(result))
    elif kind == "tracking":
        if ax is None:
            fig = _new(kind, figsize)
            a_y, a_e = fig.subplots(2, 1, sharex=True, height_ratios=(2, 1))
        elif isinstance(ax, Axes):
            a_y, a_e = ax, ax.twinx()
            fig = ax.figure
        else:
            a_y, a_e = ax
            fig = a_y.figure
        artists["tracking"] = draw_tracking(result, a_y, a_e, iteration=iteration, twin=isinstance(ax, Axes))
        if ax is None:
            a_y.set_title(heading(result), fontsize="medium")
    else:
        if ax is None:
            fig = _new(kind, figsize)
            ax = fig.add_subplot()
            ax.set_title(heading(result), fontsize="medium")
        elif isinstance(ax, Axes):
            fig = ax.figure
        else:
            raise ValueError(f"ax must be one Axes for kind={kind!r}, got {type(ax).__name__}")
        if kind == "rms":
            artists["rms"] = draw_rms(result, ax)
        elif kind == "joints":
            artists["joints"] = draw_joints(result, ax, iteration=iteration)
        elif kind == "input":
            artists["input"] = draw_input(result, ax, iteration=iteration)
        else:
            artists["guesses"] = draw_guesses(result, ax)
    return (fig, artists) if return_artists else fig


def save_figures(
    result: LearningResult, outdir: str | os.PathLike, prefix: str = "", *, dpi: float = 120, kinds=SAVED_KINDS
) -> list[Path]:
    """Write the figures of a run as PNG files and close them.

    Parameters
    ----------
    result : LearningResult
        The run.
    outdir : str or path-like
        Directory to write into (created if missing).
    prefix : str
        Prepended to every file name, e.g. ``"tip_"`` gives ``tip_rms.png``.
    dpi : float
        Resolution of the PNG files [dots per inch].
    kinds : sequence of str
        The figures to write (see :func:`plot_learning`); default rms, tracking, joints, input.

    Returns
    -------
    list of pathlib.Path
        The files written, in the order of ``kinds``.
    """
    dpi = finite_float("dpi", dpi, positive=True)
    kinds = tuple(kinds)
    for k in kinds:
        choice("kinds", k, KINDS)
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in kinds:
        fig = plot_learning(result, kind=k)
        try:
            path = out / f"{prefix}{k}.png"
            fig.savefig(path, dpi=dpi)
            paths.append(path)
        finally:
            plt.close(fig)
    return paths
