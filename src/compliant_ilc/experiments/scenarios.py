"""The paper's scenarios (Sec. IV) and Table I as data.

Table I of the reference text is garbled (its header cells are shifted and merged). It is read
here as eight rows, one per line of numbers, in the order they appear: two simulation rows
(3-DoF at t_f = 5 s; 2-DoF at t_f = 3 s and 5 s) with the gains of Sec. IV-A, then the six
experiments of Sec. IV-B, each with its t_f, payload m_2, stiffness preset theta_s, and its own
feedback and feedforward gains ``[Ups_0, Ups_1, Ups_2]``. The experimental rows have theta_e as
input (the header's "theta_e" cells).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..ilc import SwingUpSpec
from ..ilc.defaults import ff_choices
from ..model import ArmParams


@dataclass(frozen=True)
class TableRow:
    """One row of Table I.

    Attributes
    ----------
    kind : {"simulation", "experiment"}
    dofs : int
    tf : tuple of float
        Transition time(s) [s].
    payload : float or None
        m_2 [kg] (experiments; None keeps 0.55 kg).
    theta_s_deg : float or None
        qbMove stiffness preset [deg] (experiments).
    fb_gains, ff_gains : tuple of 3 floats
        Ups_fb and Ups_ff.
    raw : str
        The row as it reads in the reference text.
    """

    kind: str
    dofs: int
    tf: tuple
    payload: float | None
    theta_s_deg: float | None
    fb_gains: tuple
    ff_gains: tuple
    raw: str


TABLE_I = (
    TableRow("simulation", 3, (5.0,), None, None, (200, 40, 1), (50, 5, 1), "3 | 5s | [200, 40, 1] | [50, 5, 1]"),
    TableRow(
        "simulation", 2, (3.0, 5.0), None, None, (200, 40, 1), (50, 5, 1), "2 | 3s, 5s | [200, 40, 1] | [50, 5, 1]"
    ),
    TableRow(
        "experiment",
        2,
        (5.0,),
        0.25,
        20.0,
        (20, 5, 0.1),
        (50, 20, 0.5),
        "2 | 5s | 0.25kg | 20° | [20, 5, 0.1] | [50, 20, 0.5]",
    ),
    TableRow(
        "experiment",
        2,
        (3.0,),
        0.25,
        20.0,
        (100, 30, 0.1),
        (50, 5, 0.1),
        "2 | 3s | 0.25kg | 20° | [100, 30, 0.1] | [50, 5, 0.1]",
    ),
    TableRow(
        "experiment",
        2,
        (5.0,),
        0.35,
        20.0,
        (30, 5, 0.1),
        (100, 30, 0.5),
        "2 | 5s | 0.35kg | 20° | [30, 5, 0.1] | [100, 30, 0.5]",
    ),
    TableRow(
        "experiment",
        2,
        (3.0,),
        0.35,
        20.0,
        (20, 5, 0.1),
        (30, 10, 0.1),
        "2 | 3s | 0.35kg | 20° | [20, 5, 0.1] | [30, 10, 0.1]",
    ),
    TableRow(
        "experiment",
        2,
        (5.0,),
        0.35,
        16.0,
        (30, 20, 0.5),
        (20, 20, 1),
        "2 | 5s | 0.35kg | 16° | [30, 20, 0.5] | [20, 20, 1]",
    ),
    TableRow(
        "experiment",
        2,
        (3.0,),
        0.35,
        16.0,
        (20, 10, 0.1),
        (20, 10, 0.1),
        "2 | 3s | 0.35kg | 16° | [20, 10, 0.1] | [20, 10, 0.1]",
    ),
)

#: What the paper states (Sec. IV), for the report.
PAPER_CLAIMS = {
    "sim_rms": 0.003,  # final averaged RMS in simulation [rad]
    "exp_rms": 0.03,  # final averaged RMS in the experiments [rad]
    "sim_iterations": 10,  # iterations to converge in simulation
    "stiffness_variation": 0.65,  # averaged over the experiments [N m/rad]
    "eig_open_2dof": "-{7 ± 6.5i, 3.4, -2.1}",
    "eig_open_3dof": "-{2.4, 3, -3.2, 5.2, 31, 83}",
    "eig_closed_2dof": "-{49, 9, 0.22 ± 3i}",
    "eig_closed_3dof": "-{2.0 ± 0.67i, 3, 9.7, 27 ± 65i}",
}

#: Emulated experiments beyond Table I: (payload m_2 [kg], preset theta_s [deg], t_f [s]) within
#: the qbMove's range, run like Table I's rows in our two configurations (full runs only).
BEYOND_TABLE_I = (
    (0.15, 20.0, 5.0),
    (0.45, 20.0, 5.0),
    (0.55, 20.0, 5.0),
    (0.35, 14.0, 5.0),
    (0.35, 24.0, 5.0),
    (0.35, 30.0, 5.0),
    (0.25, 16.0, 4.0),
    (0.25, 20.0, 2.0),
    (0.35, 20.0, 2.0),
    (0.35, 20.0, 7.0),
)

#: Noise of the emulated encoders [rad] (a 14-bit encoder has a step of 3.8e-4 rad; we use a
#: few steps of white noise) and of the paper's noisy simulations.
ENCODER_NOISE = 0.002
SIM_NOISE = 0.03


@dataclass(frozen=True)
class Scenario:
    """One learning run of Sec. IV in one configuration.

    Attributes
    ----------
    name : str
        Unique name, e.g. ``"fig3/ct-noise/ours-output"``.
    figure : str
        ``"fig2"``, ``"fig3"``, ``"fig4"`` (t_f = 5 s) or ``"fig5"`` (t_f = 3 s).
    case : str
        The panel's case, e.g. ``"zero"``, ``"ct-uncertain-noise"``, ``"exp 0.25kg 20deg"``.
    config : {"paper", "ours-output", "ours-tip"}
        The paper's configuration (tip output, the paper's law), ours with the designed output
        and the paper's law, or ours with the tip output and the norm-optimal method.
    arm : dict
        Keyword arguments of :meth:`ArmParams.paper`.
    nominal : str
        ``"plant"`` or ``"linear-springs"`` (the paper's model of its experiments: linear
        springs; ours with the tip identifies the arm from three excitation trials on it first,
        ``identify="auto"``).
    kwargs : dict
        Keyword arguments of :func:`compliant_ilc.swing_up`.
    draws : int
        Number of seeded repetitions (uncertainty studies).
    """

    name: str
    figure: str
    case: str
    config: str
    arm: dict
    nominal: str
    kwargs: dict
    draws: int = 1
    row: int | None = None
    extra: dict = field(default_factory=dict)

    def spec(self, draw: int = 0) -> SwingUpSpec:
        """The :class:`~compliant_ilc.SwingUpSpec` of draw ``draw`` (its seed)."""
        arm = dict(self.arm)
        plant = ArmParams.paper(arm.pop("dofs"), **arm)
        return SwingUpSpec.from_keywords(plant, nominal=self.nominal, seed=draw, **self.kwargs)


CONFIGS = ("paper", "ours-output", "ours-tip")

#: What each configuration gives ``swing_up``, and whether Table I's feedforward gains apply (the
#: paper's law has them). Ours leave the feedback (where the row does not set it) and the
#: identification to ``"auto"``, and ours with the tip the law too (:mod:`compliant_ilc.ilc.defaults`:
#: the norm-optimal method for the non-minimum-phase tip).
_CONFIGS: dict[str, tuple[dict, bool]] = {
    "paper": (dict(output="tip", method="paper"), True),
    "ours-output": (dict(output="auto", method="paper"), True),
    "ours-tip": (dict(output="tip", hold=2.0), False),
}


def _config_kwargs(config: str) -> dict:
    return dict(_CONFIGS[config][0], config=config)


def _kwargs(ck: dict, **kw) -> dict:
    """``swing_up`` keywords of a run: the configuration's plus ``kw``, with the feedforward gains of Table I
    only for a configuration whose law has them (the paper's; the norm-optimal law has no such option)."""
    out = dict(ck, **kw)
    if not _CONFIGS[out.pop("config")][1]:
        out.pop("ff_gains", None)
    return out


def scenarios(*, quick: bool = False) -> list[Scenario]:
    """Every scenario of Sec. IV in the three configurations.

    ``quick`` reduces iterations and uncertainty draws for a smoke run.
    """
    its = 5 if quick else 15
    draws = 3 if quick else 50
    out: list[Scenario] = []
    r1, r2 = TABLE_I[0], TABLE_I[1]
    for config in CONFIGS:
        ck = _config_kwargs(config)
        # Fig. 2: 3-DoF, zero initial guess
        out.append(
            Scenario(
                f"fig2/zero/{config}",
                "fig2",
                "zero",
                config,
                dict(dofs=3),
                "plant",
                _kwargs(ck, iterations=its, tf=5.0, fb_gains=r1.fb_gains, ff_gains=r1.ff_gains, initial_guess="zero"),
                row=0,
            )
        )
        # Fig. 3: 2-DoF, three initial guesses with and without noise, and the uncertainty study
        for guess, tag in (("zero", "zero"), ("reference", "r-like"), ("computed-torque", "ct-like")):
            for noise in (0.0, SIM_NOISE):
                case = tag + ("-noise" if noise else "")
                out.append(
                    Scenario(
                        f"fig3/{case}/{config}",
                        "fig3",
                        case,
                        config,
                        dict(dofs=2),
                        "plant",
                        _kwargs(
                            ck,
                            iterations=its,
                            tf=5.0,
                            fb_gains=r2.fb_gains,
                            ff_gains=r2.ff_gains,
                            initial_guess=guess,
                            noise=noise,
                        ),
                        row=1,
                    )
                )
        for noise in (0.0, SIM_NOISE):
            case = "ct-uncertain" + ("-noise" if noise else "")
            n_draws = draws if config != "ours-tip" else max(1, draws // 5)
            out.append(
                Scenario(
                    f"fig3/{case}/{config}",
                    "fig3",
                    case,
                    config,
                    dict(dofs=2),
                    "plant",
                    _kwargs(
                        ck,
                        iterations=its,
                        tf=5.0,
                        fb_gains=r2.fb_gains,
                        ff_gains=r2.ff_gains,
                        initial_guess="computed-torque",
                        noise=noise,
                        uncertainty=0.25,
                    ),
                    draws=n_draws,
                    row=1,
                )
            )
        # Figs. 4-5: matching simulations, then the six emulated experiments
        for tf in (5.0, 3.0):
            fig = "fig4" if tf == 5.0 else "fig5"
            out.append(
                Scenario(
                    f"{fig}/simulation/{config}",
                    fig,
                    "simulation",
                    config,
                    dict(dofs=2),
                    "plant",
                    _kwargs(
                        ck, iterations=its, tf=tf, fb_gains=r2.fb_gains, ff_gains=r2.ff_gains, initial_guess="zero"
                    ),
                    row=1,
                )
            )
        for i, row in enumerate(TABLE_I[2:], start=2):
            assert row.theta_s_deg is not None and row.payload is not None  # every experiment row sets them
            tf = row.tf[0]
            fig = "fig4" if tf == 5.0 else "fig5"
            case = f"exp m2={row.payload:g}kg theta_s={row.theta_s_deg:g}deg"
            name = f"{fig}/exp-{row.payload:g}kg-{row.theta_s_deg:g}deg/{config}"
            out.append(_experiment(name, fig, case, config, ck, its, row.payload, row.theta_s_deg, tf, row, i))
    if not quick:
        for config in CONFIGS[1:]:  # the paper's configuration fails every Table I row already
            ck = _config_kwargs(config)
            for payload, deg, tf in BEYOND_TABLE_I:
                row = TABLE_I[2] if tf >= 4.0 else TABLE_I[3]  # the feedforward gains of a 5 s or 3 s row
                case = f"m2={payload:g}kg theta_s={deg:g}deg t_f={tf:g}s"
                name = f"beyond/{payload:g}kg-{deg:g}deg-{tf:g}s/{config}"
                out.append(_experiment(name, "beyond", case, config, ck, its, payload, deg, tf, row, None))
    return out


def _experiment(name, fig, case, config, ck, its, payload, deg, tf, row, index) -> Scenario:
    """An emulated experiment: the qbMove arm under the testbed, with ``row``'s gains."""
    arm = dict(dofs=2, elastic="qbmove", theta_s=math.radians(deg), payload=payload)
    return Scenario(
        name,
        fig,
        case,
        config,
        arm,
        # the paper's model of its experiments; ours with the tip (the model-based norm-optimal
        # update) first identifies the arm from three excitation trials on it ("auto")
        "linear-springs",
        _kwargs(
            ck,
            iterations=its,
            tf=tf,
            initial_guess="reference",
            noise=ENCODER_NOISE,
            lab="testbed",
            # the paper: Table I's feedback; ours: "auto", the feedback designed for the loop that
            # runs, and for the paper's law a learning check among the row's feedforward gains
            **(dict(fb_gains=row.fb_gains, ff_gains=row.ff_gains) if config == "paper" else {}),
            **(dict(ff_gains=ff_choices(row.ff_gains)) if config == "ours-output" else {}),
        ),
        row=index,
    )
