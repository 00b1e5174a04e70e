"""Analysis of the paper's assumptions and conditions as tools (Sec. III-A, III-C, III-D).

Linearization at an equilibrium (eqs. 27-28), open- and closed-loop spectra under the output
feedback (eq. 33), zero dynamics (eq. 30) and Assumption A6, the stiffness conditions of
Remark 3 (eq. 29), the convergence condition (9) and the stiffness bound of Proposition 1
along recorded trials, the design of outputs and feedback gains that satisfy them, and the
identification of the arm's parameters from recorded trials (:func:`identify`, with the
excitation design and expected information of :mod:`.excitation`).

Every result object follows one convention:

- ``to_dict()`` is JSON-ready (only str, float, int, bool, None, lists and dicts: arrays as
  nested lists, complex numbers as ``[re, im]`` pairs, NaN and +-inf as None), so
  ``json.dumps(result.to_dict(), allow_nan=False)`` works;
- ``summary()`` is the text (one sentence or item per line), and ``str(result)`` is that text;
- each yes/no answer is a bool property under the same key in ``to_dict()``: ``stable``
  (:class:`Linearization` open loop, :class:`ClosedLoop`, :class:`FeedbackDesign`),
  ``minimum_phase`` (:class:`ZeroDynamics`), ``holds`` (:class:`Assumption6`,
  :class:`Gershgorin`, :class:`ConvergenceCheck`), ``nonzero`` (:class:`DecouplingPath`),
  ``admissible`` (:class:`AlphaInterval`, :class:`OutputDesign`) and ``within_beta``
  (:class:`StiffnessCheck` and the designs, :class:`SwingFeedbackDesign` among them);
  :class:`AnalysisReport` gathers them
  (``minimum_phase``, ``a2_holds``, ``a6_holds``, ``closed_loop_stable``, ``within_beta``)
  and lists its :meth:`AnalysisReport.problems` as :class:`Finding` objects with stable codes;
- ``plot()``, where there is a picture, draws with a function of :mod:`compliant_ilc.plots`
  and returns the figure.
"""

from .assumptions import Assumption6, Gershgorin, check_assumption6, gershgorin
from .conditions import (
    ConvergenceCheck,
    StiffnessCheck,
    convergence_condition,
    decoupling_along,
    feedback_input,
    stiffness_change,
)
from .design import AlphaInterval, OutputDesign, design_output, straight_path
from .excitation import Excitation, Information, design_excitation, expected_information
from .feedback_design import FeedbackDesign, design_feedback, paper_form
from .identification import IdentificationResult, base_parameters, identify, prediction_error
from .internal import IdealTracking, ideal_tracking
from .linear import (
    ClosedLoop,
    Linearization,
    ZeroDynamics,
    closed_loop,
    equilibrium,
    feedback_gamma,
    linearize,
    relative_degree,
    torque_equivalent,
    zero_dynamics,
)
from .report import FINDING_CODES, AnalysisReport, DecouplingPath, Finding, analyze, decoupling_path, diagnose
from .swing_design import SwingFeedbackDesign, design_swing_feedback

__all__ = [
    "FINDING_CODES",
    "AlphaInterval",
    "AnalysisReport",
    "IdealTracking",
    "Assumption6",
    "ClosedLoop",
    "ConvergenceCheck",
    "DecouplingPath",
    "Excitation",
    "FeedbackDesign",
    "Finding",
    "Gershgorin",
    "IdentificationResult",
    "Information",
    "Linearization",
    "OutputDesign",
    "StiffnessCheck",
    "SwingFeedbackDesign",
    "ZeroDynamics",
    "analyze",
    "base_parameters",
    "check_assumption6",
    "closed_loop",
    "convergence_condition",
    "decoupling_along",
    "decoupling_path",
    "design_feedback",
    "design_excitation",
    "design_output",
    "design_swing_feedback",
    "diagnose",
    "equilibrium",
    "expected_information",
    "feedback_gamma",
    "feedback_input",
    "gershgorin",
    "ideal_tracking",
    "identify",
    "linearize",
    "paper_form",
    "prediction_error",
    "relative_degree",
    "stiffness_change",
    "straight_path",
    "torque_equivalent",
    "zero_dynamics",
]
