"""What identifies the arm from data: the model fit to recorded trials, and the readers of the logs.

- ``fit``: :func:`identify` fits the arm's identifiable parameters (eq. 1) to records by
  output error with multiple shooting; :func:`base_parameters`, :func:`prediction_error`;
- ``logs``: robot logs (``.npz``, ``.csv``) as records, and arms from JSON files.

The inputs to record for it are designed in ``compliant_ilc.analysis.design.excitation``, and
``excited`` records them on an arm and fits it (the identification phase of a run);
the emulated experiments' use of it is ``compliant_ilc.experiments.identified_presets``.
"""

from .fit import (
    PARAMETER_GROUPS,
    IdentificationResult,
    as_logs,
    base_parameters,
    identify,
    model_rms,
    parameter_names,
    prediction_error,
)
from .logs import (
    BAG_SUFFIX,
    LOG_SUFFIXES,
    TOPICS,
    LogArrays,
    is_bag,
    read_arm,
    read_log,
    read_log_arrays,
    read_logs,
    write_log,
)

__all__ = [
    "BAG_SUFFIX",
    "LOG_SUFFIXES",
    "TOPICS",
    "PARAMETER_GROUPS",
    "IdentificationResult",
    "LogArrays",
    "as_logs",
    "is_bag",
    "base_parameters",
    "identify",
    "model_rms",
    "parameter_names",
    "prediction_error",
    "read_arm",
    "read_log",
    "read_log_arrays",
    "read_logs",
    "write_log",
]
