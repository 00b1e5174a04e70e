"""Figures and animation of learning runs, and figures of the analysis results (matplotlib).

Every function returns its figure (or file) and leaves showing, saving and closing to the
caller; none of them changes matplotlib's backend.

- :func:`plot_learning`: one run (RMS per iteration, tracking, joints, input, initial guess,
  or a 2 x 2 summary); :meth:`LearningResult.plot` calls it.
- :func:`compare_runs`: several runs on one axis, optionally as a median and min-max band.
- :func:`animate_swing_up`: a GIF of the arm.
- :func:`plot_record`: one trial's record (joints and input); ``Trial.plot`` and ``Record.plot``.
- :func:`save_figures`: the standard PNG files of a run.
- :func:`plot_eigenvalues`: eigenvalues and zeros in the complex plane (the ``plot()`` of
  :class:`~compliant_ilc.analysis.Linearization`, ``ZeroDynamics``, ``ClosedLoop``,
  ``FeedbackDesign`` and ``AnalysisReport``).
- :func:`plot_convergence_check`, :func:`plot_stiffness_check`: condition (9) and the stiffness
  change of Proposition 1 along trials, against their bounds.
- :func:`plot_decoupling_path`: the decoupling matrix along the reference (Assumption A2).
- :func:`plot_alpha_interval`: margin and stiffness change of the designed outputs against alpha.
- :func:`plot_campaign_scores`, :func:`plot_gain_grid`: a campaign's scores per method and
  category, and a heat map of a gain grid.
- :func:`plot_identification`: fitted parameters with 2-sigma bars (``IdentificationResult.plot``);
  :func:`plot_estimates`: the model estimates per trial of a model-refining learning run.
- :func:`plot_growth`: growth rate of perturbations along a trial (the swing design's margin).
- :func:`plot_reproduction_rms`, :func:`plot_reproduction_tracking`, :func:`plot_reproduction_joints`,
  :func:`plot_reproduction_input`, :func:`plot_reproduction_guesses`: the figures of Sec. IV's
  reproduction, one :class:`Panel` per configuration; :func:`plot_reproduction_experiment`: one
  emulated experiment in every configuration. They draw the reproduction's result dicts.
"""

import importlib
from typing import TYPE_CHECKING

from ._kinds import COMPARE_KINDS, KINDS, SAVED_KINDS

# the functions are imported on first use: matplotlib takes about half a second to import, which
# a run that draws nothing would spend for nothing (the modules that draw import this package);
# the figures' names (_kinds) need no matplotlib
_WHERE = {
    "plot_alpha_interval": "._analysis",
    "plot_convergence_check": "._analysis",
    "plot_decoupling_path": "._analysis",
    "plot_eigenvalues": "._analysis",
    "plot_growth": "._analysis",
    "plot_stiffness_check": "._analysis",
    "animate_swing_up": "._animate",
    "plot_campaign_scores": "._campaign",
    "plot_gain_grid": "._campaign",
    "compare_runs": "._compare",
    "plot_estimates": "._identify",
    "plot_identification": "._identify",
    "plot_learning": "._learning",
    "save_figures": "._learning",
    "plot_record": "._record",
    "Panel": "._reproduction",
    "plot_reproduction_experiment": "._reproduction",
    "plot_reproduction_guesses": "._reproduction",
    "plot_reproduction_input": "._reproduction",
    "plot_reproduction_joints": "._reproduction",
    "plot_reproduction_rms": "._reproduction",
    "plot_reproduction_tracking": "._reproduction",
}


if not TYPE_CHECKING:  # hidden from type checkers, which then still refuse a misspelt name

    def __getattr__(name: str):
        where = _WHERE.get(name)
        if where is None:
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(where, __name__), name)
        globals()[name] = value
        return value

    def __dir__():
        return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # the names as type checkers see them
    from ._analysis import (
        plot_alpha_interval,
        plot_convergence_check,
        plot_decoupling_path,
        plot_eigenvalues,
        plot_growth,
        plot_stiffness_check,
    )
    from ._animate import animate_swing_up
    from ._campaign import plot_campaign_scores, plot_gain_grid
    from ._compare import compare_runs
    from ._identify import plot_estimates, plot_identification
    from ._learning import plot_learning, save_figures
    from ._record import plot_record
    from ._reproduction import (
        Panel,
        plot_reproduction_experiment,
        plot_reproduction_guesses,
        plot_reproduction_input,
        plot_reproduction_joints,
        plot_reproduction_rms,
        plot_reproduction_tracking,
    )

__all__ = [
    "COMPARE_KINDS",
    "KINDS",
    "Panel",
    "SAVED_KINDS",
    "animate_swing_up",
    "compare_runs",
    "plot_alpha_interval",
    "plot_campaign_scores",
    "plot_convergence_check",
    "plot_decoupling_path",
    "plot_eigenvalues",
    "plot_estimates",
    "plot_gain_grid",
    "plot_growth",
    "plot_identification",
    "plot_learning",
    "plot_record",
    "plot_reproduction_experiment",
    "plot_reproduction_guesses",
    "plot_reproduction_input",
    "plot_reproduction_joints",
    "plot_reproduction_rms",
    "plot_reproduction_tracking",
    "plot_stiffness_check",
    "save_figures",
]
