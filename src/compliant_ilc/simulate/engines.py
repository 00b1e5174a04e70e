"""The engines that integrate a run's trials, by name: what each checks, warms up and builds.

A swing-up picks its engine by name (``engine=`` of :class:`~compliant_ilc.SwingUpSpec`,
``--engine``); everything engine-specific lives in its :class:`Engine` entry of :data:`ENGINES`,
so adding an engine touches this module only. Every engine builds a
:class:`~compliant_ilc.simulate.plant.Plant` from the keywords of
:class:`~compliant_ilc.simulate.plant.SimulatedArm`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..model.params import ArmParams
from ..system.feedback import Feedback
from .disturbance import DisturbedArm, InputDisturbance
from .mujoco_plant import MujocoArm, import_mujoco
from .plant import Plant, SimulatedArm

__all__ = ["ENGINES", "Engine", "get_engine"]


@dataclass(frozen=True, eq=False)
class Engine:
    """One engine of :data:`ENGINES`.

    Attributes
    ----------
    name : str
        What it is picked by.
    summary : str
        One line for ``--help`` and the docs.
    check : callable
        ``check(arm, dt, disturbance)``: ValueError naming what this engine cannot run
        (before any work is done).
    plant : callable
        ``plant(arm, *, disturbance, **keywords)`` -> :class:`Plant`, the keywords those of
        :class:`SimulatedArm` (``reference``, ``dt``, ``output``, ``feedback``, ``nominal``,
        ``noise``, ``seed``, ``lab``).
    warm_up : callable or None
        ``warm_up(arm, dt, feedback, nominal)``: loads or compiles what its trials run (a trial
        of two samples), announced as ``warm_up_text``; None when the library's simulator, which
        every run loads anyway for its design and checks, is all it needs.
    warm_up_text : str
        The progress line of the warm-up.
    describe : callable
        ``describe(dt)``: the sentence a run's report says about the engine, or None.
    header : str
        What a run's first line adds about the engine ("" for the library's own simulator).
    files : callable
        ``files(arm, dt)``: the files a run directory keeps of this engine, name -> text (the
        MJCF that MuJoCo integrated); ``file_names`` are their names.
    """

    name: str
    summary: str
    check: Callable[[ArmParams, float, InputDisturbance | None], None]
    plant: Callable[..., Plant]
    warm_up: Callable[[ArmParams, float, Feedback, ArmParams], None] | None = None
    warm_up_text: str = ""
    describe: Callable[[float], str | None] = lambda dt: None
    header: str = ""
    files: Callable[[ArmParams, float], dict[str, str]] = lambda arm, dt: {}
    file_names: tuple[str, ...] = ()


def _ours_check(arm: ArmParams, dt: float, disturbance: InputDisturbance | None) -> None:
    if disturbance is not None and not isinstance(disturbance, InputDisturbance):
        raise ValueError(f"disturbance must be an InputDisturbance or None, got {disturbance!r}")


def _ours_plant(arm: ArmParams, *, disturbance: InputDisturbance | None = None, **keywords) -> Plant:
    if disturbance is not None:
        return DisturbedArm(arm, disturbance=disturbance, **keywords)
    return SimulatedArm(arm, **keywords)


def _mujoco_check(arm: ArmParams, dt: float, disturbance: InputDisturbance | None) -> None:
    try:
        import_mujoco()
    except ImportError:
        raise ValueError("engine='mujoco' needs MuJoCo, which is not installed: pip install -e '.[mujoco]'") from None
    try:
        arm.to_mjcf(dt=dt)  # refuses, naming the field, an arm MuJoCo cannot express
    except ValueError as exc:
        raise ValueError(f"engine mujoco: {exc}") from None
    if disturbance is not None:
        raise ValueError("disturbance is applied by the library's simulator only: use engine='ours'")


def _mujoco_plant(arm: ArmParams, *, disturbance: InputDisturbance | None = None, **keywords) -> Plant:
    return MujocoArm(arm, **keywords)


def _mujoco_warm_up(arm: ArmParams, dt: float, feedback: Feedback, nominal: ArmParams) -> None:
    MujocoArm(arm, reference=np.zeros((2, 3, arm.m)), dt=dt, feedback=feedback, nominal=nominal).run(
        np.zeros((2, arm.m))
    )


def _mujoco_describe(dt: float) -> str:
    return (
        f"Engine: MuJoCo {import_mujoco().__version__} integrates the trials (RK4, step {dt:g} s, the arm's MJCF); "
        "the learner and the in-trial controller use the library's model."
    )


#: The engines by name: the library's compiled RK4 simulator, and MuJoCo from the arm's MJCF
#: (the optional extra ``mujoco``). The learner, the in-trial controller and the analysis keep the
#: library's model either way; a laboratory acts on both.
ENGINES: dict[str, Engine] = {
    "ours": Engine(name="ours", summary="the library's compiled RK4 simulator", check=_ours_check, plant=_ours_plant),
    "mujoco": Engine(
        name="mujoco",
        summary="MuJoCo from the arm's MJCF (the mujoco extra)",
        check=_mujoco_check,
        plant=_mujoco_plant,
        warm_up=_mujoco_warm_up,
        warm_up_text="loading MuJoCo and the compiled controller of its trials (compiled on the first run)",
        describe=_mujoco_describe,
        header="trials in MuJoCo",
        files=lambda arm, dt: {"arm.xml": arm.to_mjcf(dt=dt)},
        file_names=("arm.xml",),
    ),
}


def get_engine(name: str) -> Engine:
    """The engine ``name`` of :data:`ENGINES`; ValueError naming the known ones otherwise."""
    if not isinstance(name, str) or name not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(map(repr, ENGINES))}; got {name!r}")
    return ENGINES[name]
