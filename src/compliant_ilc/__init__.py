"""compliant-ilc: iterative learning control for the swing-up of underactuated compliant arms.

The public API is re-exported here; submodules not listed are internal. Subpackages import in
one direction: model -> system -> plots -> simulate -> analysis -> ilc -> experiments (-> cli).

The names are imported on first use (``import compliant_ilc`` itself is quick, and the
command line can handle Ctrl-C during the heavy imports of numpy, numba and scipy);
``compliant_ilc.simulate`` is the function :func:`~compliant_ilc.simulate.trial.simulate`,
like every public name, not the subpackage of the same name.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING

from ._version import __version__ as __version__

#: Public name -> the subpackage it is re-exported from.
_EXPORTS = {
    **dict.fromkeys(
        (
            "analyze",
            "check_assumption6",
            "closed_loop",
            "convergence_condition",
            "design_excitation",
            "design_feedback",
            "design_output",
            "diagnose",
            "expected_information",
            "gershgorin",
            "identify",
            "IdentificationResult",
            "linearize",
            "stiffness_change",
            "zero_dynamics",
        ),
        ".analysis",
    ),
    **dict.fromkeys(
        (
            "AssumptionWarning",
            "Learner",
            "LearningInterrupted",
            "LearningResult",
            "NormOptimalLearner",
            "NormOptimalOptions",
            "PaperLearner",
            "PaperOptions",
            "Problem",
            "Setup",
            "default_output",
            "get_method",
            "method_names",
            "method_options",
            "register",
            "resume_learning",
            "run_learning",
            "swing_up",
        ),
        ".ilc",
    ),
    "RunDirectory": ".ilc.store",
    "MujocoArm": ".simulate.mujoco_plant",
    **dict.fromkeys(
        ("ClassicLearner", "GradientOptions", "InversionOptions", "PDTypeOptions", "PTypeOptions"), ".ilc.classic"
    ),
    "InputDisturbance": ".simulate.disturbance",
    **dict.fromkeys(("CampaignResult", "run_campaign"), ".experiments.campaign"),
    **dict.fromkeys(("Case", "Study", "get_study"), ".experiments.studies"),
    "LearningRun": ".ilc.run",
    **dict.fromkeys(("FeedbackSpec", "LearningSpec", "RunSettings", "SwingUpSpec", "TaskSpec"), ".ilc.spec"),
    "ENGINES": ".simulate.engines",
    "initial_guess": ".ilc.guesses",
    **dict.fromkeys(
        ("QBMOVE_IOTA", "QBMOVE_KAPPA", "THETA_S_RANGE", "ArmParams", "qbmove_preset", "qbmove_stiffness"), ".model"
    ),
    **dict.fromkeys(("animate_swing_up", "compare_runs", "plot_learning", "plot_record", "save_figures"), ".plots"),
    **dict.fromkeys(
        ("STATUSES", "Plant", "Record", "SimulatedArm", "Trial", "simulate", "simulate_batch", "time_grid"), ".simulate"
    ),
    **dict.fromkeys(
        ("Feedback", "MinimumJerk", "SampledReference", "describe_output", "output_matrix", "paper_feedback"), ".system"
    ),
    "Lab": ".system.lab",
}

_SUBPACKAGES = ("analysis", "cli", "experiments", "ilc", "model", "plots", "simulate", "system")

__all__ = [
    "ArmParams",
    "QBMOVE_IOTA",
    "QBMOVE_KAPPA",
    "THETA_S_RANGE",
    "qbmove_preset",
    "qbmove_stiffness",
    "Feedback",
    "MinimumJerk",
    "SampledReference",
    "output_matrix",
    "describe_output",
    "paper_feedback",
    "Lab",
    "STATUSES",
    "Plant",
    "Record",
    "SimulatedArm",
    "MujocoArm",
    "Trial",
    "simulate",
    "simulate_batch",
    "time_grid",
    "analyze",
    "check_assumption6",
    "closed_loop",
    "convergence_condition",
    "design_feedback",
    "design_output",
    "diagnose",
    "design_excitation",
    "expected_information",
    "gershgorin",
    "identify",
    "IdentificationResult",
    "linearize",
    "stiffness_change",
    "zero_dynamics",
    "Learner",
    "Problem",
    "Setup",
    "register",
    "get_method",
    "method_names",
    "method_options",
    "PaperLearner",
    "PaperOptions",
    "NormOptimalLearner",
    "NormOptimalOptions",
    "initial_guess",
    "LearningResult",
    "AssumptionWarning",
    "run_learning",
    "swing_up",
    "SwingUpSpec",
    "TaskSpec",
    "LearningSpec",
    "FeedbackSpec",
    "RunSettings",
    "ENGINES",
    "default_output",
    "LearningInterrupted",
    "LearningRun",
    "RunDirectory",
    "resume_learning",
    "animate_swing_up",
    "compare_runs",
    "plot_learning",
    "plot_record",
    "save_figures",
    "ClassicLearner",
    "PTypeOptions",
    "PDTypeOptions",
    "GradientOptions",
    "InversionOptions",
    "InputDisturbance",
    "run_campaign",
    "CampaignResult",
    "Case",
    "Study",
    "get_study",
]


class _Package(types.ModuleType):
    """The package module: public names are imported on first access."""

    def __getattr__(self, name: str):
        where = _EXPORTS.get(name)
        if where is None:
            if name in _SUBPACKAGES:
                return importlib.import_module(f"{__name__}.{name}")
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(where, __name__), name)
        self.__dict__[name] = value
        return value

    def __setattr__(self, name: str, value) -> None:
        # importing the subpackage compliant_ilc.simulate binds it here; the public name is the function
        if name in _EXPORTS and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)

    def __dir__(self):
        return sorted(set(super().__dir__()) | set(__all__))


sys.modules[__name__].__class__ = _Package

if TYPE_CHECKING:  # the names as type checkers see them
    from .analysis import (
        IdentificationResult,
        analyze,
        check_assumption6,
        closed_loop,
        convergence_condition,
        design_excitation,
        design_feedback,
        design_output,
        diagnose,
        expected_information,
        gershgorin,
        identify,
        linearize,
        stiffness_change,
        zero_dynamics,
    )
    from .experiments.campaign import CampaignResult, run_campaign
    from .experiments.studies import Case, Study, get_study
    from .ilc import (
        AssumptionWarning,
        Learner,
        LearningInterrupted,
        LearningResult,
        NormOptimalLearner,
        NormOptimalOptions,
        PaperLearner,
        PaperOptions,
        Problem,
        Setup,
        default_output,
        get_method,
        method_names,
        method_options,
        register,
        resume_learning,
        run_learning,
        swing_up,
    )
    from .ilc.classic import ClassicLearner, GradientOptions, InversionOptions, PDTypeOptions, PTypeOptions
    from .ilc.guesses import initial_guess
    from .ilc.run import LearningRun
    from .ilc.spec import FeedbackSpec, LearningSpec, RunSettings, SwingUpSpec, TaskSpec
    from .ilc.store import RunDirectory
    from .model import QBMOVE_IOTA, QBMOVE_KAPPA, THETA_S_RANGE, ArmParams, qbmove_preset, qbmove_stiffness
    from .plots import animate_swing_up, compare_runs, plot_learning, plot_record, save_figures
    from .simulate import STATUSES, Plant, Record, SimulatedArm, Trial, simulate, simulate_batch, time_grid
    from .simulate.disturbance import InputDisturbance
    from .simulate.engines import ENGINES
    from .simulate.mujoco_plant import MujocoArm
    from .system import Feedback, MinimumJerk, SampledReference, describe_output, output_matrix, paper_feedback
    from .system.lab import Lab
