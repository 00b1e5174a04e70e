"""Analysis of the arm, what is designed for it, and what identifies it (Sec. III-A, III-C, III-D).

The layout follows the three concerns:

- what analyses the system, in this package: the linearization at an equilibrium (eqs. 27-28),
  open- and closed-loop spectra under the output feedback (eq. 33) and of the sampled loop at
  the upright, zero dynamics (eq. 30) (``linear``); Assumption A6 and the stiffness
  conditions of Remark 3, eq. 29 (``assumptions``); the convergence condition (9) and the
  stiffness bound of Proposition 1 along recorded trials (``conditions``); the motion ideal
  tracking leaves (``internal``); and the report that gathers them before a run, with its
  findings (``findings``: :func:`analyze`, :func:`diagnose`);
- what designs for it (:mod:`.design`): output weights (``design.output``), the in-trial
  feedback, one entry with three strategies (``design.feedback``: :func:`design_feedback`,
  :class:`FeedbackDesign`), and identification inputs (``design.excitation``);
- what identifies it from data (:mod:`.identification`): the model fit to recorded trials
  (:func:`identify`) and the readers of robot logs.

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
  (:class:`StiffnessCheck` and the designs, :class:`FeedbackDesign` among them);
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
from .design import (
    AlphaInterval,
    Excitation,
    FeedbackDesign,
    Information,
    OutputDesign,
    design_excitation,
    design_feedback,
    design_output,
    expected_information,
    paper_form,
    scaled_feedback,
    straight_path,
)
from .findings import FINDING_CODES, AnalysisReport, DecouplingPath, Finding, analyze, decoupling_path, diagnose
from .identification import IdentificationResult, base_parameters, identify, prediction_error
from .internal import IdealTracking, ideal_tracking
from .linear import (
    ClosedLoop,
    Linearization,
    ZeroDynamics,
    closed_loop,
    closed_loop_upright_poles,
    equilibrium,
    feedback_gamma,
    linearize,
    relative_degree,
    torque_equivalent,
    upright_zeros,
    zero_dynamics,
)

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
    "ZeroDynamics",
    "analyze",
    "base_parameters",
    "check_assumption6",
    "closed_loop",
    "closed_loop_upright_poles",
    "convergence_condition",
    "decoupling_along",
    "decoupling_path",
    "design_feedback",
    "design_excitation",
    "design_output",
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
    "scaled_feedback",
    "stiffness_change",
    "straight_path",
    "torque_equivalent",
    "upright_zeros",
    "zero_dynamics",
]
