"""The qbMove presets of the emulated experiments, identified; the reproduction report's section on it.

The experiments' use of the model fit (:func:`~compliant_ilc.analysis.identification.identify`):
the identification itself is in :mod:`compliant_ilc.analysis.identification`.

In the emulated experiments of Sec. IV-B the plant is a 2-DoF arm of qbMove Advanced joints
(presets theta_s of 16 or 20 degrees, payloads m_2 of 0.25 or 0.35 kg, Table I) and the learner
knows only a linear-spring model. :func:`preset_fits` records designed excitations on each
plant with the emulated encoder noise and fits a qbMove model to them, starting from a preset
the learner does not know; :func:`identification_section` writes the result as a section of
``REPRODUCTION.md``.
"""

from __future__ import annotations

import math

from ..analysis.identification.excited import identify_by_excitation
from ..model.params import ArmParams
from .scenarios import ENCODER_NOISE, TABLE_I

__all__ = ["identification_section", "identified_arm", "preset_digest", "preset_fits"]


def identified_arm(
    plant: ArmParams,
    *,
    lab=None,
    guess_deg: float = 18.0,
    recordings: int = 3,
    duration: float = 6.0,
    max_angle: float = 0.6,
) -> tuple[ArmParams, dict]:
    """The learner's model of an emulated experiment's plant, identified from recordings on it.

    Parameters
    ----------
    plant : ArmParams
        The plant: a 2-DoF arm of qbMove joints (Table I's experiments).
    lab : Lab or str, optional
        The laboratory the recordings run in (``"testbed"`` for the experiments). The fit takes
        the input that acted (the servo's position, :attr:`Record.applied`) and leaves the
        delay, the rounding and the friction to the residual.
    guess_deg : float
        The starting preset of the fitted model [deg]: the learner's links (the plant's
        linear-spring model, payload included), a qbMove at every joint. With the
        motor-equilibrium input the centres of mass are kept (one overall scale of eq. 1 is not
        identifiable without a measured torque); the inertias, the length of link 1, the damping
        and the presets are fitted.
    recordings, duration, max_angle
        Number of recordings: multisines designed on the linear-spring model (phase seeds 0, 1,
        ...), each ``duration`` seconds, bounded by ``max_angle`` [rad] on that model, recorded
        with the emulated encoder noise (0.002 rad).

    Returns
    -------
    (ArmParams, dict)
        The identified arm, and a digest: ``theta_s_deg`` (true), ``fitted_deg`` and ``std_deg``
        (per joint), ``residual_rms`` [rad], ``seconds`` (the recordings' and the fit's), ``recordings``,
        ``duration`` [s].
    """
    found = identify_by_excitation(
        plant,
        plant.linearized_springs(),
        recordings=recordings,
        lab=lab,
        noise=ENCODER_NOISE,
        duration=duration,
        max_angle=max_angle,
        guess_deg=guess_deg,
    )
    digest = preset_digest(plant, found.to_dict())
    return found.arm, digest


def preset_digest(plant: ArmParams, identification: dict, **extra) -> dict:
    """The report's digest of an identification of a qbMove arm (:meth:`ExcitedFit.to_dict`, a run's
    ``design["identification"]``): ``theta_s_deg`` (true), ``fitted_deg`` and ``std_deg`` per joint,
    ``residual_rms`` [rad], ``seconds``, ``recordings``, ``duration`` [s], and ``extra``."""
    par = identification["parameters"]
    return dict(
        theta_s_deg=[math.degrees(v) for v in plant.theta_s] if plant.theta_s is not None else None,
        fitted_deg=[math.degrees(par[f"theta_s[{i}]"]["value"]) for i in range(plant.n)],
        std_deg=[math.degrees(par[f"theta_s[{i}]"]["std"]) for i in range(plant.n)],
        residual_rms=identification["residual_rms"],
        seconds=identification.get("seconds", 0.0),
        recordings=identification["recordings"],
        duration=identification["duration"],
        **extra,
    )


def preset_fits(*, guess_deg: float = 18.0, lab="testbed", **kw) -> list[dict]:
    """Fit the qbMove preset of each emulated experiment's plant from noisy recordings under ``lab``.

    See :func:`identified_arm` for the keywords. Returns, per distinct (payload, preset) of
    Table I, its digest with ``payload`` [kg] and ``theta_s_deg`` (true, the row's).
    """
    seen: list[tuple[float | None, float]] = []
    for row in TABLE_I:
        if row.kind == "experiment" and row.theta_s_deg is not None and (row.payload, row.theta_s_deg) not in seen:
            seen.append((row.payload, row.theta_s_deg))
    out = []
    for payload, deg in seen:
        plant = ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(deg), payload=payload)
        _, digest = identified_arm(plant, lab=lab, guess_deg=guess_deg, **kw)
        out.append(dict(digest, payload=payload, theta_s_deg=deg))
    return out


def identification_section(fits: list[dict] | None = None, *, guess_deg: float = 18.0) -> str:
    """The report's section on the identified presets (markdown); runs :func:`preset_fits` unless given."""
    fits = preset_fits(guess_deg=guess_deg) if fits is None else fits
    rec = fits[0] if fits else {}
    lines = [
        "## The stiffness presets, identified",
        "",
        "Ours with the tip output learns on a model identified from the arm itself. "
        f"{rec.get('recordings', 3)} multisine recordings of {rec.get('duration', 6.0):g} s on each plant, "
        "under the testbed (designed on the linear-spring model to stay within 0.6 rad, encoder noise "
        f"{ENCODER_NOISE} rad), and `compliant_ilc.identify`, started from the learner's links (payload "
        f"included) with qbMove joints of preset {guess_deg:g} degrees, give the table below. The fit "
        "takes the servo's position as the input that acted; the delay, the encoder rounding and the "
        "friction are not modelled and stay in the residual, which is why the presets come out a few "
        "tenths of a degree low and the standard deviations (from the fit's covariance, white noise "
        "assumed) are smaller than the error. The centres of mass are kept: with the motor-equilibrium "
        "input no torque is measured, so one overall scale of the equation of motion is not identifiable.",
        "",
        "| payload m_2 [kg] | true preset [deg] | fitted preset, joint 1 [deg] | joint 2 [deg] | residual [rad] "
        "| fit [s] |",
        "|---|---|---|---|---|---|",
    ]
    for f in fits:
        j1, j2 = (f"{v:.2f} +- {s:.2g}" for v, s in zip(f["fitted_deg"], f["std_deg"], strict=True))
        true = f["theta_s_deg"]
        true = true[0] if isinstance(true, (list, tuple)) else true
        lines.append(
            f"| {f['payload']:g} | {true:g} | {j1} | {j2} | {f['residual_rms']:.3g} | {f.get('seconds', 0.0):.1f} |"
        )
    lines += ["", "(+- one standard deviation from the fit's covariance.)"]
    return "\n".join(lines) + "\n"
