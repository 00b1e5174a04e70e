"""``REPRODUCTION.md`` from the results of :func:`reproduce`, with its figures drawn by :mod:`compliant_ilc.plots`."""

from __future__ import annotations

import math
import os
import platform
from collections import defaultdict

import numpy as np

from .. import analysis
from .._files import atomic_write
from ..model import ArmParams
from ..plots import (
    Panel,
    animate_swing_up,
    plot_reproduction_experiment,
    plot_reproduction_guesses,
    plot_reproduction_input,
    plot_reproduction_joints,
    plot_reproduction_rms,
    plot_reproduction_tracking,
)
from ..simulate.record import Record
from .identified_presets import identification_section
from .scenarios import CONFIGS, ENCODER_NOISE, PAPER_CLAIMS, SIM_NOISE, TABLE_I

LABEL = {
    "paper": "paper: tip output, paper's law",
    "ours-output": "ours: designed output, paper's law",
    "ours-tip": "ours: tip output, norm-optimal",
}
COLOR = {"paper": "tab:red", "ours-output": "tab:blue", "ours-tip": "tab:green"}


def _fmt(x, spec=".2e"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return format(x, spec)


def _group(results):
    g = defaultdict(list)
    for r in results:
        g[(r["figure"], r["case"], r["config"])].append(r)
    for v in g.values():
        v.sort(key=lambda r: r["draw"])
    return g


def _final(r):
    return r["rms"][-1] if r.get("rms") else None


def _status(r):
    if r.get("diverged"):
        return "diverged"
    return "swung up" if r.get("swung_up") else "not upright"


# ----------------------------------------------------------------------------- figures
#: The cases of Fig. 3, in the order of their colours.
FIG3_CASES = [
    "zero",
    "zero-noise",
    "r-like",
    "r-like-noise",
    "ct-like",
    "ct-like-noise",
    "ct-uncertain",
    "ct-uncertain-noise",
]


def _panels(g, figure, cases) -> list[Panel]:
    """One panel per configuration: the runs of each of ``cases`` of ``figure``."""
    return [Panel(LABEL[c], COLOR[c], {case: g.get((figure, case, c), []) for case in cases}) for c in CONFIGS]


def _fig2_figures(g):
    """Fig. 2's figures, (file name, figure), drawn one at a time."""
    zero = _panels(g, "fig2", ["zero"])
    yield "fig2_rms.png", plot_reproduction_rms(zero, title="Fig. 2(a): 3-DoF, error per iteration")
    title = "Fig. 2(b): 3-DoF, tracking at the last iteration"
    yield "fig2_tracking.png", plot_reproduction_tracking(zero, title=title)
    yield "fig2_joints.png", plot_reproduction_joints(zero, title="Fig. 2(c): 3-DoF, joints at the last iteration")


def _fig3_figures(g):
    """Fig. 3's figures, (file name, figure), drawn one at a time."""
    every = _panels(g, "fig3", FIG3_CASES)
    yield "fig3_rms.png", plot_reproduction_rms(every, title="Fig. 3(a): 2-DoF, error per iteration")
    without_uncertain = _panels(g, "fig3", FIG3_CASES[:6])
    title = "Fig. 3(b): 2-DoF, tracking at the last iteration"
    yield "fig3_tracking.png", plot_reproduction_tracking(without_uncertain, title=title)
    guesses = {case: g.get(("fig3", case, "ours-output"), []) for case in ("zero", "r-like", "ct-like", "ct-uncertain")}
    yield "fig3_guesses.png", plot_reproduction_guesses(guesses, title="Fig. 3(c): initial guesses (nominal model)")
    inputs = _panels(g, "fig3", ["zero", "ct-like"])
    yield "fig3_input.png", plot_reproduction_input(inputs, title="Fig. 3(d): input at the last iteration")
    zero = _panels(g, "fig3", ["zero"])
    yield "fig3_joints.png", plot_reproduction_joints(zero, title="2-DoF, zero guess: joints at the last iteration")


def _simulation_and_experiment_figures(g, figure, cases):
    """Fig. 4's or Fig. 5's figures, (file name, figure): the simulation and every emulated experiment."""
    tf = {"fig4": 5, "fig5": 3}[figure]
    panels = _panels(g, figure, cases)
    title = f"Fig. {figure[-1]}(a): t_f = {tf} s, simulation and emulated experiments"
    yield f"{figure}_rms.png", plot_reproduction_rms(panels, title=title)
    title = f"Fig. {figure[-1]}(b): t_f = {tf} s, tracking at the last iteration"
    yield f"{figure}_tracking.png", plot_reproduction_tracking(panels, title=title)


def _draw_figures(outdir, g, scs) -> list[str]:
    """Write the figures of Fig. 2-5 that have runs into ``outdir``; return their file names."""
    have = {k[0] for k in g}
    made = []
    groups = [("fig2", _fig2_figures(g)), ("fig3", _fig3_figures(g))]
    for f in ("fig4", "fig5"):
        cases = ["simulation"] + sorted({s.case for s in scs if s.figure == f and s.case != "simulation"})
        groups.append((f, _simulation_and_experiment_figures(g, f, cases)))
    for figure, figures in groups:
        if figure not in have:
            continue
        for name, fig in figures:
            fig.savefig(os.path.join(outdir, name), dpi=110)
            made.append(name)
    return made


def _animation(g, outdir):
    """GIFs of the last iteration: the 3-DoF designed-output run and the 2-DoF tip run."""
    made = []
    for key, dofs, fname in (
        (("fig2", "zero", "ours-output"), 3, "swingup_3dof.gif"),
        (("fig3", "zero", "ours-tip"), 2, "swingup_2dof_tip.gif"),
        (("fig3", "zero", "ours-output"), 2, "swingup_2dof.gif"),
    ):
        runs = g.get(key, [])
        if not runs or "anim" not in runs[0] or not runs[0].get("swung_up"):
            continue
        q = np.asarray(runs[0]["anim"]["q"])
        dt = runs[0]["anim"]["dt"]
        K = q.shape[0]
        tr = Record(t=np.arange(K) * dt, q=q, u=np.zeros((K, 1)), u_fb=np.zeros((K, 1)))
        path = os.path.join(outdir, fname)
        try:
            animate_swing_up(ArmParams.paper(dofs), tr, path, fps=25)
            made.append(fname)
        except (ValueError, TypeError, OSError):
            pass
    return made


def write_report(outdir, scs, results, *, elapsed, quick, jobs, resumed=0):
    """Write the figures and ``REPRODUCTION.md``; return the report's path."""
    g = _group(results)
    figs = _draw_figures(outdir, g, scs)
    gifs = _animation(g, outdir)
    L = _header(results, elapsed=elapsed, quick=quick, jobs=jobs, resumed=resumed)
    L += _summary_section(results)
    L += _eigenvalues_section()
    L += _table_i_section()
    L += _figure_sections(g, figs)
    L += experiments_section(outdir, results)
    L += beyond_section(results)
    L += _animation_section(gifs)
    L += _differences_section(results)
    fits = _identified(results)
    if fits:
        L.append(identification_section(fits))
    path = os.path.join(outdir, "REPRODUCTION.md")
    atomic_write(path, "\n".join(L) + "\n")
    return path


# ----------------------------------------------------------------------------- the report's sections
def _header(results, *, elapsed, quick, jobs, resumed) -> list[str]:
    """The title, the paper, where and how the reproduction ran, and the three configurations."""
    L = ["# Reproduction of Sec. IV\n"]
    L.append(
        "Pierallini, Angelini, Bicchi, Garabini, *Swing-Up of Underactuated Compliant Arms via Iterative "
        "Learning Control*: every simulation and emulated experiment of Sec. IV, in the paper's "
        "configuration and in ours.\n"
    )
    where = platform.node() or "this machine"
    L.append(
        f"Generated by `compliant-ilc reproduce{' --quick' if quick else ''}` on {where} "
        f"({os.cpu_count()} cores, {platform.processor() or platform.machine()}, Python "
        f"{platform.python_version()}), "
        + (
            f"{jobs} worker processes, {elapsed:.0f} s in all."
            if not resumed
            else f"resumed: {resumed} of the {len(results)} runs come from an earlier invocation, "
            f"whose time is not counted; the other {len(results) - resumed} took {elapsed:.0f} s here."
        )
        + (" **Quick run: fewer iterations and uncertainty draws than the paper.**" if quick else "")
        + "\n"
    )
    L.append("Three configurations are run for every scenario:\n")
    for c in CONFIGS:
        L.append(f"- **{c}** — {LABEL[c]}.")
    L.append("")
    return L


def _average(rs, key) -> tuple[float | None, int]:
    """The mean of ``key(r)`` over the runs where it is finite, and how many they are."""
    vals = [key(r) for r in rs]
    vals = [v for v in vals if v is not None and math.isfinite(v)]
    return (float(np.mean(vals)), len(vals)) if vals else (None, 0)


def _summary_cell(rs, key, spec) -> str:
    """A summary cell: the average over the runs that did not diverge, and how many did."""
    if not rs:
        return "–"
    good = [r for r in rs if not r.get("diverged")]
    if not good:
        return f"all {len(rs)} runs diverged"
    v, _ = _average(good, key)
    note = "" if len(good) == len(rs) else f" ({len(rs) - len(good)} of {len(rs)} runs diverged)"
    return f"{_fmt(v, spec)}{note}"


def _summary_row(claim, paper, rs, key, spec=".2e") -> str:
    """A row of the summary: the claim, the paper's number, and ours per configuration."""
    cells = " | ".join(_summary_cell([r for r in rs if r["config"] == c], key, spec) for c in CONFIGS)
    return f"| {claim} | {paper} | " + cells + " |"


def _summary_section(results) -> list[str]:
    """The paper's claims beside ours, averaged over the simulations and over the emulated experiments."""
    sim = [r for r in results if r["figure"] in ("fig2", "fig3") or r["case"] == "simulation"]
    exp = [r for r in results if r["figure"] in ("fig4", "fig5") and r["case"] != "simulation"]
    L = ["## Summary: the paper's claims beside ours\n"]
    L.append("| claim | the paper says | " + " | ".join(f"{c}" for c in CONFIGS) + " |")
    L.append("|---|---|" + "---|" * len(CONFIGS))
    L.append(_summary_row("final RMS in simulation, averaged [rad]", f"~{PAPER_CLAIMS['sim_rms']}", sim, _final))
    L.append(
        _summary_row(
            "final RMS in the (emulated) experiments, averaged [rad]", f"~{PAPER_CLAIMS['exp_rms']}", exp, _final
        )
    )
    L.append(
        _summary_row(
            "iterations to reach 1e-3 rad in simulation",
            f"~{PAPER_CLAIMS['sim_iterations']} to converge",
            sim,
            lambda r: r.get("iterations_to_1e3"),
            ".1f",
        )
    )
    L.append(
        _summary_row(
            "stiffness variation (Prop. 1), mean over the last trial, averaged over experiments [N m/rad]",
            f"~{PAPER_CLAIMS['stiffness_variation']}",
            exp,
            lambda r: (r.get("stiffness") or [None])[0],
            ".3g",
        )
    )
    L.append("")
    L.append(
        "Averages are over the runs that did not diverge; a diverged run stops at the trial where it blew "
        "up or where its error grew tenfold. Iterations to 1e-3 rad average the runs that reached it.\n"
    )
    return L


def _eigenvalues_section() -> list[str]:
    """Sec. IV-A's eigenvalues beside ours, and why they differ."""
    L = ["## Eigenvalues of Sec. IV-A\n"]
    L += _eigen_table()
    L.append("")
    L.append(
        "The paper's lists do not follow from its stated parameters: our linearization (eqs. 27-28) is "
        "cross-checked against python-control and finite differences of the dynamics in the tests, and no "
        "2-DoF arm of this form matches both of the paper's open- and closed-loop lists. What matters for "
        "the method is the zero dynamics: with the tip output the upright has a zero in the right half "
        "plane (Assumption A6 fails), so the feedback Γ_fb = D⁻¹ of Theorem 2 cannot stabilize it and the "
        "paper's causal update follows the sign of D, which is opposite to the low-frequency gain.\n"
    )
    return L


def _eigen_table() -> list[str]:
    """Sec. IV-A's eigenvalues beside ours (tip output, Table I feedback), a markdown table."""
    lines = []

    def fmt(ev):
        ev = sorted(ev, key=lambda z: (round(z[0], 6), z[1]))
        return ", ".join(
            f"{a:.3g}{'+' if b >= 0 else '-'}{abs(b):.3g}i" if abs(b) > 1e-9 else f"{a:.3g}" for a, b in ev
        )

    lines.append("| arm | quantity | paper (Sec. IV-A) | ours |")
    lines.append("|---|---|---|---|")
    for n in (2, 3):
        try:
            rep = analysis.analyze(ArmParams.paper(n), output="tip", fb_gains=(200, 40, 1)).to_dict()
        except Exception as exc:  # noqa: BLE001 - the report must not die on one analysis
            lines.append(f"| {n}-DoF | – | – | analysis failed: {exc} |")
            continue
        lines.append(
            f"| {n}-DoF | open loop | {PAPER_CLAIMS[f'eig_open_{n}dof']} | {fmt(rep['open_loop_eigenvalues'])} |"
        )
        lines.append(
            f"| {n}-DoF | closed loop, tip output, Υ_fb = [200, 40, 1], Γ = D⁻¹ | "
            f"{PAPER_CLAIMS[f'eig_closed_{n}dof']} | {fmt(rep['closed_loop_eigenvalues'])} |"
        )
        lines.append(f"| {n}-DoF | zero dynamics, tip output | (not given) | {fmt(rep['zero_dynamics_eigenvalues'])} |")
    return lines


def _table_i_section() -> list[str]:
    """How Table I was read, row by row, and how its experiments are emulated."""
    L = ["## Table I, as read\n"]
    L.append(
        "The table is garbled in the reference text (merged header cells). Each line of numbers was read "
        "as one row, in order:\n"
    )
    L.append("| row | reads | taken as |")
    L.append("|---|---|---|")
    for i, r in enumerate(TABLE_I):
        what = (
            f"{r.kind}, {r.dofs}-DoF, t_f = {', '.join(f'{x:g} s' for x in r.tf)}"
            + (f", m_2 = {r.payload} kg, θ_s = {r.theta_s_deg:g}° (qbMove, θ_e input)" if r.payload else "")
            + f", Υ_fb = {list(r.fb_gains)}, Υ_ff = {list(r.ff_gains)}"
        )
        L.append(f"| {i + 1} | `{r.raw}` | {what} |")
    L.append("")
    L.append(
        f"The emulated experiments run the 2-DoF arm with qbMove Advanced joints (θ_e input at joint 1, a "
        f"passive qbMove at joint 2) as the plant, while the controller's model has linear springs of the "
        f"zero-deflection stiffness (20° → 1.58 N m/rad, 16° → 1.00 N m/rad) in the paper's configuration "
        f"and ours with the designed output; ours with the tip output learns on the arm identified from "
        f"three recordings on it (below, *The stiffness presets, identified*). The feedback runs in "
        f"`measured` mode: Gaussian encoder noise of {ENCODER_NOISE} rad on the joint positions, output "
        f"derivatives from a causal filter with one sample of delay, the update's derivatives from "
        f"zero-phase smoothing of the recorded positions, and a 2 Hz zero-phase Q filter on each learned "
        f"input. The paper does not say which initial guess its experiments used; we use the model-free "
        f"reference-like guess θ_e = y_d(t), which keeps the first trial gentle. The noisy simulations of "
        f"Fig. 3 use σ = "
        f"{SIM_NOISE} rad, as the paper.\n"
    )
    return L


def _case_cell(runs) -> str:
    """A case's cell in a figure's table: one run's outcome, or a summary of its draws."""
    if not runs:
        return "–"
    if len(runs) == 1:
        r = runs[0]
        its = r.get("iterations_to_1e3")
        return (
            f"{_status(r)}, final RMS {_fmt(_final(r))} rad"
            + (f", ≤1e-3 at it. {its}" if its else "")
            + (f" — {r['stop_reason']}" if r.get("diverged") else "")
        )
    fin = [_final(r) for r in runs if _final(r) is not None]
    ok = sum(1 for r in runs if not r.get("diverged"))
    hit2 = sum(1 for r in runs if (_final(r) or 1) <= 1e-2)
    return (
        f"{len(runs)} draws: {ok} did not diverge, {hit2} ≤ 1e-2 rad, median final RMS "
        f"{_fmt(float(np.median(fin)) if fin else None)} rad"
    )


def _figure_sections(g, figs) -> list[str]:
    """One section per figure of Sec. IV that has runs: its figures and a table of every case."""
    L = []
    for f, title in (
        ("fig2", "Fig. 2: 3-DoF simulation, t_f = 5 s"),
        ("fig3", "Fig. 3: 2-DoF simulations, t_f = 5 s"),
        ("fig4", "Fig. 4: t_f = 5 s, simulation and emulated experiments"),
        ("fig5", "Fig. 5: t_f = 3 s, simulation and emulated experiments"),
    ):
        if not any(k[0] == f for k in g):
            continue
        L.append(f"## {title}\n")
        for p in figs:
            if p.startswith(f):
                L.append(f"![{p}]({p})\n")
        L.append("| case | " + " | ".join(CONFIGS) + " |")
        L.append("|---|" + "---|" * len(CONFIGS))
        cases = sorted({k[1] for k in g if k[0] == f}, key=lambda c: (c != "simulation", c))
        for case in cases:
            cells = [_case_cell(g.get((f, case, c), [])) for c in CONFIGS]
            L.append(f"| {case} | " + " | ".join(cells) + " |")
        L.append("")
    return L


def _animation_section(gifs) -> list[str]:
    """The GIFs of the swing-ups, if any were made."""
    if not gifs:
        return []
    L = ["## Animation\n"]
    for gname in gifs:
        L.append(f"![{gname}]({gname})\n")
    return L


def _differences_section(results) -> list[str]:
    """Why our numbers differ from the paper's, point by point."""
    L = ["## Why our numbers differ from the paper's\n"]
    L.append(
        "- **The paper's configuration diverges.** With the tip output the arm is non-minimum phase at the "
        "upright. Theorem 2's feedback Γ_fb = D⁻¹ (D < 0) has the wrong sign for the low-frequency gain, so "
        "the first trial already blows up or the error grows trial after trial. The paper reports "
        "convergence; its assumption A6 does not hold for its own model, so we cannot reproduce that."
    )
    L.append(
        "- **With a minimum-phase output the paper's law works better than reported.** In noise-free "
        "simulation the final RMS is far below the paper's ~0.003 rad and reached in a few iterations; the "
        "residual is the O(dt) mismatch between the sampled error and the held input."
    )
    L.append(
        "- **The tip angle can still be learned** with a stabilizing low-gain feedback of the opposite sign "
        "and a non-causal, model-based (norm-optimal) update on the linearization along the last trial. "
        "That method first optimizes the input on simulated trials of the nominal model (a model-based "
        "initial guess), so it often meets 1e-3 rad in its first trial on the plant; the initial-guess "
        "cases of Fig. 3 therefore look alike for it. On the 3-DoF arm its feedback needs more than β = 2 "
        "to stabilize the tip output."
    )
    L.append(
        "- **Experiments are emulated, not run.** The gap to hardware is modelled by a nonlinear qbMove "
        "plant under a linear-spring (or identified) nominal model, encoder noise, filtered derivatives and "
        "the testbed's effects (servo lag, rate and range, delay, controller period, encoder rounding, dry friction; "
        "values above); backlash and unpublished motor details of the real testbed are absent, so our "
        "experimental errors need not match the paper's ~0.03 rad. Table I's gain rows make the feedback "
        "unstable on the nonlinear plant in the first trial; they are reported as they are. The records "
        "keep the controller's command apart from the servo's position (``u`` and ``u_applied``), and "
        "eq. 7 builds the next input on the command: built on the servo's position, every trial would "
        "start again from the lagged input and the learning would stall near 0.02 rad."
    )
    soft = _soft_preset_text(results)
    if soft:
        L.append(soft)
    L.append(
        "- **Noise.** σ = 0.03 rad on positions is large for an arm of 9 cm links; with it the error converges "
        "to a bounded value (Theorem 1) rather than to zero, as in the paper."
    )
    L.append("")
    return L


# ----------------------------------------------------------------------------- the six experiments
def _soft_preset_text(results) -> str:
    """Why the soft preset's rows miss beta: the open-loop upright per experiment plant, and the design's verdict."""
    rows = _experiments(results)
    if not rows:
        return ""
    unstable: list[tuple[str, float]] = []
    stable: list[tuple[str, float]] = []
    for row in TABLE_I[2:]:
        assert row.payload is not None and row.theta_s_deg is not None  # experiment rows set both
        arm = ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(row.theta_s_deg), payload=row.payload)
        lam = float(np.max(np.linalg.eigvals(analysis.linearize(arm, arm.upright()).A).real))
        key = f"θ_s = {row.theta_s_deg:g}°, m_2 = {row.payload:g} kg"
        (unstable if lam > 0 else stable).append((key, lam))
    unstable, stable = sorted(set(unstable)), sorted(set(stable))
    tag = "No gains found meet all requirements: these miss "
    infeasible = sorted(
        f"{case}, t_f = {5 if fig == 'fig4' else 3} s ({config}: {d[len(tag) :].rstrip('.')})"
        for (fig, case), runs in rows.items()
        for config, r in runs.items()
        if config != "paper"
        for d in r.get("diagnostics") or []
        if d.startswith(tag)
    )
    if not unstable:
        return ""
    text = (
        "- **The soft preset needs a stiffening feedback.** With θ_e held at its equilibrium the upright is "
        "open-loop unstable for "
        + ", ".join(f"{k} (eigenvalue {v:+.3g} 1/s)" for k, v in unstable)
        + (", stable for " + ", ".join(k for k, _ in stable) if stable else "")
        + ": there the in-trial feedback must add stiffness to hold the arm up, which is what Proposition 1 bounds."
    )
    text += (
        " The feedback's Γ follows the qbMove's stiffening with the deflection along the swing, which keeps the "
        "stiffness change within β: with the designed output Γ = D⁻¹(x) of the qbMove twin of the linear-springs "
        "model (whose own D⁻¹ would multiply the feedback torque by the stiffening, by up to four times "
        "mid-swing), with the tip output Γ = −D⁻¹(x) of the identified arm."
    )
    if infeasible:
        text += (
            " The feedback design finds no gains of the paper's form that meet every requirement for "
            + "; ".join(infeasible)
            + ", and says so; the best it finds is run."
        )
    return text


def _identified(results) -> list[dict]:
    """The identified models of the runs that learned on one, one per (payload, preset)."""
    out: dict = {}
    for r in results:
        d = r.get("identified")
        if d and r["draw"] == 0:
            out.setdefault((d.get("payload"), tuple(d["theta_s_deg"] or ())), d)
    return list(out.values())


def _experiments(results):
    """The emulated experiment runs (first draw), by Table I row, then configuration."""
    rows: dict = defaultdict(dict)
    for r in results:
        if r["figure"] in ("fig4", "fig5") and r["case"] != "simulation" and r["draw"] == 0:
            rows[(r["figure"], r["case"])][r["config"]] = r
    return rows


def _gains(r) -> str:
    fb = r.get("feedback") or {}
    g = fb.get("gains")
    if not g:
        return "–"
    s = fb.get("scale") or 1.0
    gam = fb.get("gamma")
    tail = "" if s == 1.0 else f", Γ = {s:g} D⁻¹"
    if not isinstance(gam, str) and gam:
        tail = f", Γ = {gam[0][0]:.3g} (constant)"
    return "[" + ", ".join(f"{x:.3g}" for x in g) + "]" + tail


def _testbed_text() -> str:
    """The testbed's effects with their values (``Lab.testbed()``, the experiments' laboratory)."""
    from ..system.lab import Lab

    lab = Lab.testbed()
    lo, hi = lab.servo_range
    return (
        f'The testbed (`lab="testbed"`, every configuration): a position servo on θ_e of bandwidth '
        f"{lab.servo_bandwidth:g} rad/s, speed ≤ {lab.servo_rate:g} rad/s and range ({lo:g}, {hi:g}) rad; "
        f"a measurement delay of {lab.delay * 1e3:g} ms; encoder rounding to {lab.encoder_resolution:.3g} rad "
        f"(2π/2¹⁵) and a further encoder noise of {lab.encoder_noise:g} rad; Coulomb friction of "
        f"{_first(lab.coulomb_friction):g} N m at every joint (smoothed over {lab.friction_velocity:g} rad/s); "
        f"the controller running every {lab.controller_period * 1e3:g} ms with its command held between "
        "ticks. The records carry the controller's command and the servo's output; the learners build on "
        "the command. Only the encoder tick is a published number; the other values are our assumptions "
        "(README, *An emulated testbed*)."
    )


def _first(v: float | tuple[float, ...]) -> float:
    """A per-joint value's first joint (one number serves every joint)."""
    return float(v) if isinstance(v, (int, float)) else float(v[0])


def _misses(r) -> list[str]:
    """The pass criteria an experiment run misses (``swung_up()``'s, then Proposition 1's), in words."""
    if r.get("diverged"):
        return [r.get("stop_reason") or "diverged"]
    out = []
    fin, up, settle, st = _final(r), r.get("upright_error"), r.get("settle_error"), r.get("stiffness")
    if fin is None or not fin <= 1e-2:
        out.append("RMS above 0.01 rad")
    if up is not None and up > 0.05:
        out.append("off the upright at the end")
    vel = r.get("velocity_error")
    if vel is not None and vel > 0.1:
        out.append(f"moving at the end ({vel:.2g} rad/s)")
    if settle is not None and not settle <= 0.05:
        out.append("drifts in the settle")
    if not r.get("swung_up") and not out:  # the one criterion left: |qd| <= 0.1 rad/s at the end
        out.append("moving at the end (|qd| > 0.1 rad/s)")
    if st is None or st[0] > 2.0:
        out.append("stiffness change above β")
    return out


def _passing(r) -> tuple[bool, str]:
    """Whether an experiment run passes (swung up, mean stiffness change <= beta), and its table cells."""
    st = r.get("stiffness")
    misses = _misses(r)
    ok = not misses
    ff = r.get("ff_gains")
    ff_cell = "–" if not ff else "[" + ", ".join(f"{x:.3g}" for x in ff) + "]"
    cells = (
        f"{_gains(r)} | {ff_cell} | {_fmt(_final(r))} | {r.get('iterations_to_1e2') or '–'} | "
        f"{_fmt(r.get('settle_error'), '.3f')} | "
        + (f"{st[0]:.3g} / {st[1]:.3g}" if st else "–")
        + (" | yes" if ok else f" | no ({'; '.join(misses)})")
    )
    return ok, cells


def _pass_table(first: str, labelled, prefix: str) -> list[str]:
    """The pass table of experiment runs ``labelled`` ((label, run) pairs) and its count per configuration."""
    L = [
        f"| {first} | configuration | Υ_fb | Υ_ff | final RMS [rad] | trials to ≤ 0.01 | settle max\\|q − q̄\\| [rad] "
        "| stiffness change mean / max [N m/rad] | pass |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    npass: dict = defaultdict(int)
    total: dict = defaultdict(int)
    for label, r in labelled:
        ok, cells = _passing(r)
        npass[r["config"]] += ok
        total[r["config"]] += 1
        L.append(f"| {label} | {r['config']} | {cells} |")
    L.append("")
    L.append(prefix + ", ".join(f"{c} {npass[c]} of {total[c]}" for c in CONFIGS if c in total) + ".\n")
    return L


def beyond_section(results) -> list[str]:
    """Emulated experiments beyond Table I (other payloads, presets, transition times), markdown lines."""
    runs = sorted(
        (r for r in results if r["figure"] == "beyond" and r["draw"] == 0), key=lambda r: (r["case"], r["config"])
    )
    if not runs:
        return []
    L = ["## Beyond Table I\n"]
    L.append(
        "Other payloads, presets and transition times within the qbMove's range, run exactly as Table I's "
        "rows (the testbed, the designed feedback, 15 trials, seed 0), with the feedforward gains of the "
        "first 5 s row (t_f ≥ 4 s) or the first 3 s row (shorter; the designed output's check chooses among "
        "them and their doubled and quadrupled variants, as for Table I); the same pass criteria.\n"
    )
    labelled = [(r["case"], r) for r in runs]
    return L + _pass_table("case", labelled, "Passing: ") + _ideal_lines(labelled)


def _ideal_lines(labelled) -> list[str]:
    """What perfect tracking of each designed output would leave on the plant (markdown lines)."""
    items = []
    for label, r in labelled:
        ideal = r.get("ideal")
        if r["config"] != "ours-output" or not ideal:
            continue
        out = r.get("output") or "its output"
        if ideal.get("ok"):
            items.append(f"{label} ({out}): {ideal['end_qd']:.2g} rad/s, {ideal['end_q']:.2g} rad off")
        else:
            items.append(f"{label} ({out}): cannot be tracked to the end ({ideal.get('message')})")
    if not items:
        return []
    return [
        "Perfect tracking of the designed output on the plant's arm, without the laboratory's friction, servo "
        "and sampling (`analysis.ideal_tracking`: the internal motion that the output's reference leaves, "
        "where any learning that drives the output's error to zero ends) would end the trial "
        "moving at, and off the upright by (max over the joints): " + "; ".join(items) + ". Above 0.1 rad/s "
        "no such learning of that output can end at rest; below it, a row that ends moving does so from the "
        "tracking error its learning leaves (not converged, or the noise and the testbed).\n"
    ]


def experiments_section(outdir, results) -> list[str]:
    """The six emulated experiments beside the paper's numbers, with one figure each (markdown lines)."""
    rows = _experiments(results)
    if not rows:
        return []
    L = ["## The six emulated experiments, beside the paper's\n"]
    L.append(
        "Emulated effects and their values: the plant's joints are qbMove Advanced (τ_e = 2ι cosh(κθ_s) "
        f"sinh(κ(q − θ_e)), κ = {6.7328} rad⁻¹, ι = {0.0222} N m, presets θ_s of Table I; θ_e input at joint 1, "
        "passive qbMove at joint 2); the controller's model has linear springs of the zero-deflection "
        "stiffness (paper, ours-output) or is the arm identified from three recordings (ours-tip); "
        f"Gaussian encoder noise of {ENCODER_NOISE} rad on every joint position; measured-mode "
        "feedback: y, y', y'' from a causal third-order filter ω³/(s + ω)³ with ω = 40 rad/s and one sample "
        "of delay; sample time 1 ms (input held over a sample). "
        + _testbed_text()
        + " The paper's configuration runs Table I's feedback gains; ours run the feedback "
        'designed for this loop (`fb_gains="design"`): with the designed output, Γ = D⁻¹(x) of the qbMove twin of '
        "the linear-springs model (the same arm with qbMove joints at the presets of its springs), and the output "
        "weight and the feedforward gains chosen by a learning check: each candidate weight gets its own design, "
        "is paired with Table I's Υ_ff and with the same Υ_ff with Υ_ff,0 and Υ_ff,1 doubled and quadrupled, and "
        "the paper's law runs 15 trials with each pair on the twin and on a ±10% draw around it. "
        "Pass: final RMS ≤ 0.01 rad within 15 trials, "
        "at the upright and at rest at the end of the last trial (max |q − q̄| ≤ 0.05 rad, max |q̇| ≤ 0.1 "
        "rad/s), upright after the 2 s settle (max |q − q̄| ≤ 0.05 rad over its last second), mean stiffness "
        "change ≤ β = 2 N m/rad; a row that fails says which criteria it misses. "
        f"The paper reports ~{PAPER_CLAIMS['exp_rms']} rad and "
        f"~{PAPER_CLAIMS['stiffness_variation']} N m/rad.\n"
    )
    names = []
    labelled = []
    for (fig, case), runs in sorted(rows.items()):
        name = f"{fig}_{case.replace(' ', '_').replace('=', '')}.png"
        names.append(name)
        plot_reproduction_experiment(
            runs,
            colors={c: COLOR[c] for c in CONFIGS},
            title=f"{case}, t_f = {5 if fig == 'fig4' else 3} s",
            limits_from=[c for c in CONFIGS if c != "paper"],  # the paper's runs diverge: they would set the scale
        ).savefig(os.path.join(outdir, name), dpi=100)
        labelled += [(f"{case}, t_f = {5 if fig == 'fig4' else 3} s", runs[c]) for c in CONFIGS if c in runs]
    L += _pass_table("experiment", labelled, "Rows passing: ")
    L += _ideal_lines(labelled)
    L.append("Per experiment, every configuration: RMS per trial, tracking error, θ_e and the deflections.\n")
    L += [f"![{name}]({name})\n" for name in names]
    return L
