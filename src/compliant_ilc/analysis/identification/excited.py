"""The nominal model identified from excitation trials on the arm, before learning.

The identification phase of a swing-up (``SwingUpSpec(identify=N)``) and of the emulated
experiments: ``N`` bounded multisines designed on the nominal model
(:func:`~compliant_ilc.analysis.design.excitation.design_excitation`) are recorded on the arm
under its laboratory and with its measurement noise, and :func:`~.fit.identify` fits the arm's
identifiable parameters to them, starting from the nominal model with the arm's kind of joints.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from ...model.params import ArmParams
from ...simulate.trial import simulate
from ..design.excitation import design_excitation
from .fit import IdentificationResult, identify

__all__ = ["EXCITATION", "ExcitedFit", "identify_by_excitation", "identification_start"]

#: The excitation trials: length [s], the largest joint angle on the nominal model [rad], the
#: qbMove preset the fit starts from when the nominal model has linear springs [deg], and the
#: noise seed of the first recording (the next ones count up).
EXCITATION: dict[str, Any] = dict(duration=6.0, max_angle=0.6, guess_deg=18.0, seed=100)


@dataclass(frozen=True, eq=False)
class ExcitedFit:
    """An identification from excitation trials (:func:`identify_by_excitation`).

    Attributes
    ----------
    arm : ArmParams
        The identified model.
    fit : IdentificationResult
        The fit, with the parameters' standard deviations and the residual.
    recordings : int
        Number of excitation trials.
    duration : float
        Length of each [s].
    seconds : float
        Wall time of the recordings and the fit [s].
    """

    arm: ArmParams
    fit: IdentificationResult
    recordings: int
    duration: float
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready digest: the recordings, the fitted parameters with their std, the residual."""
        est = self.fit.estimates()
        return dict(
            recordings=self.recordings,
            duration=self.duration,
            parameters={k: dict(value=v, std=s) for k, (v, s) in est.items()},
            residual_rms=float(self.fit.residual_rms),
            initial_rms=float(self.fit.initial_rms),
            seconds=float(self.seconds),
        )

    def sentence(self) -> str:
        """What the identification found, in one sentence (the run's diagnostics)."""
        theta = [k for k in self.fit.names if k.startswith("theta_s")]
        est = self.fit.estimates()
        presets = [f"{math.degrees(est[k][0]):.2f} +- {math.degrees(est[k][1]):.2g} deg" for k in theta]
        found = ", presets " + ", ".join(presets) if presets else ""
        return (
            f"Nominal model identified from {self.recordings} excitation trials of {self.duration:g} s on the arm"
            f"{found}; residual {self.fit.residual_rms:.3g} rad (the nominal's {self.fit.initial_rms:.3g} rad)."
        )


def identification_start(nominal: ArmParams, plant: ArmParams, *, guess_deg: float = EXCITATION["guess_deg"]):
    """The model the fit starts from: the nominal, with qbMove joints of preset ``guess_deg`` where the
    arm has qbMoves and the nominal linear springs (the learner knows its joints, not their preset)."""
    if plant.elastic == "qbmove" and nominal.elastic != "qbmove":
        return nominal.replace(elastic="qbmove", stiffness=None, theta_s=(math.radians(guess_deg),) * plant.n)
    return nominal


def identify_by_excitation(
    plant: ArmParams,
    nominal: ArmParams,
    *,
    recordings: int = 3,
    lab=None,
    noise: float = 0.002,
    dt: float = 1e-3,
    duration: float = EXCITATION["duration"],
    max_angle: float = EXCITATION["max_angle"],
    guess_deg: float = EXCITATION["guess_deg"],
    seed: int = EXCITATION["seed"],
) -> ExcitedFit:
    """Record excitation trials on ``plant`` and identify it, starting from ``nominal``.

    Parameters
    ----------
    plant : ArmParams
        The arm the trials run on (simulated).
    nominal : ArmParams
        The controller's model: the excitations are designed on it (phase seeds 0, 1, ...) to
        keep every joint within ``max_angle`` [rad], and the fit starts from it
        (:func:`identification_start`).
    recordings : int
        Number of excitation trials, each ``duration`` seconds at ``dt``.
    lab : Lab or str, optional
        The laboratory of the trials. The fit takes the input that acted (the servo's
        position); the delay, the rounding and the friction stay in the residual.
    noise : float
        Measurement noise of the recordings [rad]; recording ``s`` is seeded ``seed + s``.

    Returns
    -------
    ExcitedFit
    """
    if int(recordings) != recordings or recordings < 1:
        raise ValueError(f"recordings must be a whole number >= 1, got {recordings!r}")
    t0 = time.perf_counter()
    recs = []
    for s in range(int(recordings)):
        u = design_excitation(nominal, duration=duration, dt=dt, max_angle=max_angle, seed=s).u
        recs.append(simulate(plant, u, dt=dt, noise=noise, seed=seed + s, lab=lab).record)
    res = identify(identification_start(nominal, plant, guess_deg=guess_deg), recs)
    return ExcitedFit(
        arm=res.arm, fit=res, recordings=int(recordings), duration=float(duration), seconds=time.perf_counter() - t0
    )
