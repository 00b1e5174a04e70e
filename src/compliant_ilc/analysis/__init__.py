"""Analysis of the paper's assumptions and conditions as tools (Sec. III-A, III-C, III-D).

Linearization at an equilibrium (eqs. 27-28), open- and closed-loop spectra under the output
feedback (eq. 33), zero dynamics (eq. 30) and Assumption A6, the stiffness conditions of
Remark 3 (eq. 29), the convergence condition (9) and the stiffness bound of Proposition 1
along recorded trials, and the design of outputs and feedback gains that satisfy them.
"""

from .conditions import ConvergenceCheck, StiffnessCheck, convergence_condition, decoupling_along, \
    feedback_input, stiffness_change
from .design import AlphaInterval, FeedbackDesign, OutputDesign, design_feedback, design_output, paper_form, \
    straight_path
from .linear import Assumption6, ClosedLoop, Gershgorin, Linearization, ZeroDynamics, check_assumption6, \
    closed_loop, equilibrium, feedback_gamma, gershgorin, linearize, relative_degree, torque_equivalent, \
    zero_dynamics
from .report import AnalysisReport, DecouplingPath, analyze, decoupling_path, diagnose

__all__ = [
    "AlphaInterval", "AnalysisReport", "Assumption6", "ClosedLoop", "ConvergenceCheck", "DecouplingPath",
    "FeedbackDesign", "Gershgorin", "Linearization", "OutputDesign", "StiffnessCheck", "ZeroDynamics",
    "analyze", "check_assumption6", "closed_loop", "convergence_condition", "decoupling_along", "decoupling_path",
    "design_feedback", "design_output", "diagnose", "equilibrium", "feedback_gamma", "feedback_input",
    "gershgorin", "linearize", "paper_form", "relative_degree", "stiffness_change", "straight_path",
    "torque_equivalent", "zero_dynamics",
]
