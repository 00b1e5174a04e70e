"""Learning laws behind one contract, their registry, the run spec, and the learning run in its phases.

Each law is a module that registers itself (:func:`~compliant_ilc.ilc.base.register`); the
imports below make the registry complete before the loop picks laws by name.
"""

from . import classic, norm_optimal, paper  # noqa: F401  (registration)
from .base import Learner, Method, Problem, Setup, get_method, method_names, method_options, register
from .classic import ClassicLearner, GradientOptions, InversionOptions, PDTypeOptions, PTypeOptions
from .loop import (
    AssumptionWarning,
    LearningInterrupted,
    PreRunChecks,
    default_output,
    pre_run_analysis,
    resume_learning,
    run_learning,
    sampled_loop_check,
)
from .norm_optimal import NormOptimalLearner, NormOptimalOptions
from .paper import PaperLearner, PaperOptions
from .phases import (
    Callbacks,
    Controller,
    Design,
    build_controller,
    build_plant,
    check_run_size,
    design_run,
    run_phase,
    swing_up,
)
from .result import LearningResult
from .run import LearningRun
from .spec import FeedbackSpec, LearningSpec, RunSettings, SwingUpSpec, TaskSpec
from .store import RunDirectory

__all__ = [
    "AssumptionWarning",
    "Callbacks",
    "Controller",
    "Design",
    "FeedbackSpec",
    "LearningSpec",
    "PreRunChecks",
    "RunSettings",
    "SwingUpSpec",
    "TaskSpec",
    "build_controller",
    "build_plant",
    "design_run",
    "run_phase",
    "ClassicLearner",
    "GradientOptions",
    "InversionOptions",
    "LearningInterrupted",
    "LearningResult",
    "LearningRun",
    "Learner",
    "Method",
    "NormOptimalLearner",
    "NormOptimalOptions",
    "PDTypeOptions",
    "PTypeOptions",
    "PaperLearner",
    "PaperOptions",
    "Problem",
    "RunDirectory",
    "Setup",
    "check_run_size",
    "default_output",
    "pre_run_analysis",
    "get_method",
    "method_names",
    "method_options",
    "register",
    "resume_learning",
    "run_learning",
    "sampled_loop_check",
    "swing_up",
]
