"""What the analysis designs for the arm: outputs, the in-trial feedback and identification inputs.

- ``output``: output weights ``y = c q`` that make the paper's law applicable at the upright
  (Sec. III-C as a tool): :func:`design_output`;
- ``feedback``: the feedback of the paper's form, one entry with three strategies
  (``"upright"``, ``"stabilizing"``, ``"swing"``): :func:`design_feedback`, :class:`FeedbackDesign`;
- ``excitation``: safe identification inputs and the information records carry:
  :func:`design_excitation`, :func:`expected_information`.
"""

from .excitation import Excitation, Information, design_excitation, expected_information, multisine
from .feedback import (
    STRATEGIES,
    FeedbackDesign,
    StabilizingOptions,
    SwingOptions,
    UprightOptions,
    alpha_candidates,
    alpha_weights,
    constant_form,
    design_feedback,
    design_models,
    paper_form,
    qbmove_twin,
    scaled_feedback,
)
from .output import AlphaInterval, OutputDesign, design_output, straight_path

__all__ = [
    "STRATEGIES",
    "AlphaInterval",
    "Excitation",
    "FeedbackDesign",
    "Information",
    "OutputDesign",
    "StabilizingOptions",
    "SwingOptions",
    "UprightOptions",
    "alpha_candidates",
    "alpha_weights",
    "constant_form",
    "design_excitation",
    "design_feedback",
    "design_models",
    "design_output",
    "expected_information",
    "multisine",
    "paper_form",
    "qbmove_twin",
    "scaled_feedback",
    "straight_path",
]
