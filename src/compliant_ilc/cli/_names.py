"""The names ``--help`` lists, held here so that building the parser imports nothing heavy.

The tables they come from are the source of truth and check a value when a run is built: the
registry of learning laws (:func:`compliant_ilc.ilc.method_names`), the engines
(:data:`compliant_ilc.simulate.engines.ENGINES`) and the laboratories
(:data:`compliant_ilc.system.lab.LABS`, ``EFFECTS``, ``SCALABLE``). Importing those takes
about a second (numba, scipy), so the parser takes any string for these options and
leaves the refusal to them; the copies below only write the names into the help, and a test
(``tests/test_cli.py``) holds them equal to the tables.
"""

from __future__ import annotations

#: The registered learning laws, in registration order (``--method``).
METHODS = ("paper", "norm-optimal", "p-type", "pd-type", "gradient", "inversion")

#: The engines (``--engine``).
ENGINES = ("ours", "mujoco")

#: The named laboratories (``--lab``).
LABS = ("ideal", "testbed")

#: The effects a laboratory switches off (``--lab-without``).
LAB_EFFECTS = (
    "servo",
    "range",
    "delay",
    "quantization",
    "encoder_noise",
    "friction",
    "controller_period",
    "input_noise",
)

#: The fields a laboratory scales (``--lab-scale``).
LAB_SCALABLE = (
    "servo_bandwidth",
    "servo_rate",
    "servo_range",
    "torque_limit",
    "delay",
    "encoder_resolution",
    "encoder_noise",
    "coulomb_friction",
    "viscous_friction",
    "friction_velocity",
    "controller_period",
    "input_noise",
)


def braces(names: tuple[str, ...]) -> str:
    """``{a,b,c}``: the names as argparse shows a choice in the usage line."""
    return "{" + ",".join(names) + "}"
