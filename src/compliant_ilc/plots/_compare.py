"""Several learning runs on one axis: initial guesses, noise and uncertainty cases (Fig. 3)."""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.ticker import MaxNLocator

from .._checks import choice
from . import _common as cm
from ._kinds import COMPARE_KINDS

if TYPE_CHECKING:
    from matplotlib.figure import Figure, SubFigure

    from ..ilc.loop import LearningResult

_SIZES = {"rms": (6.5, 4.2), "tracking": (7.5, 5.2), "input": (7.5, 4.2), "guesses": (7.5, 4.2)}

_TITLES = {
    "rms": "tracking error per iteration",
    "tracking": "last iteration of each run",
    "input": "input of the last iteration of each run",
    "guesses": "initial guess of each run",
}

#: With more runs than this in one group, runs are drawn thinner and translucent.
_MANY = 10


def _groups(results, band: bool) -> list[tuple[str, list[LearningResult]]]:
    if not isinstance(results, Mapping) or not results:
        raise ValueError(
            "results must be a non-empty dict of name to LearningResult (or to a sequence of LearningResult)"
        )
    groups = []
    for name, v in results.items():
        runs = [v] if cm.is_run(v) else (list(v) if isinstance(v, Sequence) else None)
        if not runs or not all(cm.is_run(r) for r in runs):
            raise ValueError(
                f"results[{name!r}] must be a LearningResult or a non-empty sequence of them, got {type(v).__name__}"
            )
        if any(not r.trials for r in runs):
            raise ValueError(f"results[{name!r}] holds a run without trials")
        groups.append((str(name), runs))
    if band and len(groups) > 1 and all(len(r) == 1 for _, r in groups):
        groups = [(f"{len(groups)} runs", [r[0] for _, r in groups])]
    return groups


def _series(r: LearningResult, kind: str, c: int):
    """x, y (and the tracking error) of one run for ``kind``."""
    if kind == "rms":
        return np.arange(1, r.rms.size + 1, dtype=float), np.asarray(r.rms, dtype=float), None
    if kind == "guesses":
        tr = r.trials[0]
        return tr.t, tr.u_ff[:, c], None
    tr = r.trials[-1]
    if kind == "input":
        return tr.t, tr.u[:, c], None
    y = cm.output_of(tr, r.C)[:, c]
    return tr.t, y, r.yd[: tr.t.size, 0, c] - y


def _on_grid(x, y, grid, kind):
    if kind == "rms":
        out = np.full(grid.size, np.nan)
        out[: y.size] = y
        return out
    return np.interp(grid, x, y, left=np.nan, right=np.nan)


def _band(ax: Axes, grid, stack, col, label, log: bool):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns where every run stopped early
        med = np.nanmedian(stack, axis=0)
        lo, hi = np.nanmin(stack, axis=0), np.nanmax(stack, axis=0)
    style = "o-" if log else "-"
    line = ax.plot(grid, med, style, color=col, lw=1.6, ms=4, label=f"{label}: median of {stack.shape[0]}")
    fill = ax.fill_between(grid, lo, hi, color=col, alpha=0.25, lw=0, label=f"{label}: min-max")
    return line, fill


def compare_runs(
    results: Mapping[str, LearningResult | Sequence[LearningResult]],
    kind: str = "rms",
    *,
    band: bool = False,
    channel: int = 0,
    ax: Axes | tuple[Axes, Axes] | None = None,
    figsize: tuple[float, float] | None = None,
    title: str | None = None,
    return_artists: bool = False,
):
    """Overlay several learning runs on one axis (the panels of the paper's Fig. 3).

    Parameters
    ----------
    results : dict of str to LearningResult or to sequence of LearningResult
        Runs by legend label, e.g. one per initial guess, noise level or uncertainty draw. A
        sequence value is a group of runs drawn in one colour under one label.
    kind : {"rms", "tracking", "input", "guesses"}
        ``"rms"``: RMS of y_d - y [rad] per iteration on a log axis. ``"tracking"``: y [rad]
        of each run's last trial with y_d, above the error y_d - y [rad]. ``"input"``: the
        input of each run's last trial. ``"guesses"``: each run's initial guess u_0 (the
        first trial's feedforward). Inputs are in N m, or rad for a motor-equilibrium input.
    band : bool
        Draw each group as its median and a shaded min-max band instead of one line per run
        (for many runs, e.g. 50 uncertain draws). A dict of single runs then forms one group.
        Time series are compared on the time grid of the longest run; iterations missing
        from runs that stopped early are left out of the statistics.
    channel : int
        Which output / input to draw when there are several (zero-based).
    ax : Axes or (Axes, Axes), optional
        Draw into existing axes; for ``"tracking"`` a pair ``(ax_y, ax_error)`` (a single
        axes draws y only).
    figsize : (float, float), optional
        Size of a new figure [in].
    title : str, optional
        Title of the (top) axes; by default it says what is shown, ``""`` leaves it out.
    return_artists : bool
        Also return the drawn artists.

    Returns
    -------
    fig : Figure
        The figure (not shown; the caller saves or closes it).
    artists : dict of str to list
        Only with ``return_artists=True``: per group label, its lines (and band polygons).

    Raises
    ------
    ValueError
        If ``results`` is empty or holds something else than runs, ``kind`` or ``channel``
        is not acceptable, or ``"input"``/``"guesses"`` mixes torque and equilibrium inputs.
    """
    choice("kind", kind, COMPARE_KINDS)
    groups = _groups(results, band)
    runs = [r for _, g in groups for r in g]
    width = runs[0].yd.shape[2] if kind == "tracking" else runs[0].plant.m
    if (
        isinstance(channel, bool)
        or not isinstance(channel, (int, np.integer))
        or not 0 <= channel < min((r.yd.shape[2] if kind == "tracking" else r.plant.m) for r in runs)
    ):
        raise ValueError(f"channel must be an integer in [0, {width}), got {channel!r}")
    if kind in ("input", "guesses") and len({r.plant.input for r in runs}) > 1:
        raise ValueError("results mix torque and motor-equilibrium inputs; compare them separately")

    fig: Figure | SubFigure  # the subfigure holding ``ax`` when one is given there
    if ax is None:
        fig = plt.figure(figsize=_SIZES[kind] if figsize is None else figsize, layout="constrained")
        if kind == "tracking":
            a_main, a_err = fig.subplots(2, 1, sharex=True, height_ratios=(2, 1))
        else:
            a_main, a_err = fig.add_subplot(), None
    elif isinstance(ax, Axes):
        a_main, a_err = ax, None
        fig = ax.figure
    else:
        a_main, a_err = ax
        fig = a_main.figure

    log = kind == "rms"
    artists: dict[str, list] = {}
    drawn_refs: list[tuple[np.ndarray, np.ndarray]] = []
    for gi, (label, group) in enumerate(groups):
        col = cm.color(gi)
        drawn: list = []
        series = [_series(r, kind, channel) for r in group]
        if kind == "tracking":
            for r in group:
                ref = (r.t, r.yd[:, 0, channel])
                if not any(np.array_equal(ref[0], a) and np.array_equal(ref[1], b) for a, b in drawn_refs):
                    drawn_refs.append(ref)
                    a_main.plot(
                        ref[0],
                        ref[1],
                        color="k",
                        lw=1.0,
                        ls=(0, (4, 2)),
                        zorder=3,
                        label="$y_d$" if len(drawn_refs) == 1 else None,
                    )
        if band and len(group) > 1:
            longest = max(series, key=lambda s: s[0].size)[0]
            grid = np.asarray(longest, dtype=float)
            stack = np.array([_on_grid(x, y, grid, kind) for x, y, _ in series])
            line, fill = _band(a_main, grid, stack, col, label, log)
            drawn += line + [fill]
            if a_err is not None:
                estack = np.array([_on_grid(x, e, grid, kind) for x, _, e in series])
                line, fill = _band(a_err, grid, estack, col, label, False)
                drawn += line + [fill]
        else:
            many = len(group) > _MANY
            lw, alpha = (0.8, 0.5) if many else (1.5, 1.0)
            for k, (x, y, e) in enumerate(series):
                name = (label if len(group) == 1 else f"{label} ({len(group)} runs)") if k == 0 else None
                style = "o-" if log else "-"
                drawn += a_main.plot(x, y, style, color=col, lw=lw, alpha=alpha, ms=3 if many else 4, label=name)
                if a_err is not None:
                    drawn += a_err.plot(x, e, color=col, lw=lw * 0.8, alpha=alpha)
        artists[label] = drawn

    p = runs[0].plant
    if kind == "rms":
        a_main.set_yscale("log")
        a_main.set_xlabel("iteration $j$")
        a_main.set_ylabel(r"RMS of $y_d - y$ [rad]")
        a_main.xaxis.set_major_locator(MaxNLocator(integer=True))
        a_main.grid(True, which="major", alpha=0.3)
        a_main.grid(True, which="minor", alpha=0.1)
    else:
        t_end = max(float(r.t[-1]) for r in runs)
        if kind == "tracking":
            a_main.set_ylabel("output $y$ [rad]")
            a_main.grid(True, alpha=0.3)
            cm.pi_ticks(a_main)
            if a_err is not None:
                a_err.axhline(0.0, color="0.5", lw=0.6)
                a_err.set_ylabel(r"error $y_d - y$ [rad]")
                a_err.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
                cm.finish_time_axis(a_err, t_end)
                a_main.tick_params(labelbottom=False)
            else:
                cm.finish_time_axis(a_main, t_end)
        else:
            tag = "0" if kind == "guesses" else ""
            a_main.set_ylabel(cm.input_label(p, cm.input_name(p, channel, tag) if (tag or p.m > 1) else None))
            cm.finish_time_axis(a_main, t_end)
    title = _TITLES[kind] if title is None else title
    if title:
        a_main.set_title(title, fontsize="medium")
    labelled = len(a_main.get_legend_handles_labels()[1])
    if labelled > cm.MAX_LEGEND:
        a_main.text(0.99, 0.98, f"{len(runs)} runs", transform=a_main.transAxes, ha="right", va="top", fontsize="small")
    else:
        cm.legend(a_main, loc="best")
    return (fig, artists) if return_artists else fig
