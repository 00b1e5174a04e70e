"""The names of the figures, without matplotlib: what a run directory lists and the CLI offers."""

#: The figures :func:`~compliant_ilc.plots.plot_learning` draws.
KINDS = ("summary", "rms", "tracking", "joints", "input", "guesses")

#: The figures :func:`~compliant_ilc.plots.save_figures` writes by default.
SAVED_KINDS = ("rms", "tracking", "joints", "input")

#: The figures :func:`~compliant_ilc.plots.compare_runs` draws.
COMPARE_KINDS = ("rms", "tracking", "input", "guesses")
