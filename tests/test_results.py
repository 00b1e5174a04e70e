"""The result convention of the analysis: to_dict() is JSON, summary() is text, plot() draws the data.

Also the structured findings of the analysis report, which callers test by code instead of
matching the diagnostic sentences.
"""

from __future__ import annotations

import dataclasses
import inspect
import json

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from compliant_ilc import ArmParams  # noqa: E402
from compliant_ilc.analysis import (  # noqa: E402
    FINDING_CODES,
    AnalysisReport,
    Finding,
    analyze,
    assumptions,
    conditions,
    convergence_condition,
    decoupling_path,
    design_feedback,
    design_output,
    diagnose,
    findings,
    linear,
    stiffness_change,
)
from compliant_ilc.analysis.design import feedback, output
from compliant_ilc.simulate import simulate  # noqa: E402
from compliant_ilc.system.feedback import Feedback  # noqa: E402
from compliant_ilc.system.reference import MinimumJerk  # noqa: E402

RESULT_MODULES = (linear, assumptions, output, feedback, findings, conditions)

#: The yes/no answers of the convention; each one a result has is a bool property and a to_dict key.
VERDICTS = (
    "holds",
    "stable",
    "minimum_phase",
    "admissible",
    "within_beta",
    "nonzero",
    "a2_holds",
    "a6_holds",
    "closed_loop_stable",
    "remark3",
    "theorem2_ok",
)


def result_classes() -> set[type]:
    """Every public dataclass defined in the analysis modules: the named results (not the strategies' options)."""
    out = set()
    for mod in RESULT_MODULES:
        for name, obj in vars(mod).items():
            if (
                inspect.isclass(obj)
                and obj.__module__ == mod.__name__
                and not name.startswith("_")
                and not name.endswith("Options")
                and dataclasses.is_dataclass(obj)
            ):
                out.add(obj)
    return out


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def tip_report() -> AnalysisReport:
    """The paper's 2-DoF arm with the tip output and Theorem 2's feedback, designs included."""
    return analyze(ArmParams.paper(2), output="tip", fb_gains=(200, 40, 1), design=True, beta=2.0)


@pytest.fixture(scope="module")
def swing():
    """A swing-up trial of the 2-DoF arm under Theorem 2's feedback (y = q1 + 0.5 q2, t_f = 2 s)."""
    arm = ArmParams.paper(2)
    ref = MinimumJerk(tf=2.0)
    t = np.arange(2001) * 1e-3
    fb = Feedback(gains=(200.0, 40.0, 1.0))
    tr = simulate(arm, arm.stiffness[0] * ref(t, 0)[:, 0, :], dt=1e-3, output=[1.0, 0.5], reference=ref, feedback=fb)
    assert tr.ok
    return arm, tr, fb


@pytest.fixture(scope="module")
def results(tip_report, swing) -> list:
    """One instance of every result class (and a few more: no admissible alpha, a vanishing D)."""
    arm, tr, fb = swing
    rep = tip_report
    b = np.linalg.solve(arm.mass_matrix(arm.upright()), arm.S)[:, 0]
    singular = analyze(arm, output=[1.0, -b[0] / b[1]])
    nothing = design_output(arm, bounds=(1.0, 3.0))
    out = [
        rep,
        rep.linearization,
        rep.zero_dynamics,
        rep.closed_loop,
        rep.assumption6,
        rep.gershgorin,
        rep.path,
        rep.output_design,
        rep.output_design.alpha,
        rep.feedback_design,
        *rep.problems(),
        singular,
        *singular.problems(),
        nothing,
        nothing.alpha,
        convergence_condition(arm, tr, output=[1.0, 0.5], feedback=fb),
        stiffness_change(arm, [tr, tr], output=[1.0, 0.5], reference=MinimumJerk(tf=2.0), feedback=fb, max_samples=40),
        design_feedback(arm, strategy="stabilizing", output=[[1.0, 1.0]], draws=2),
        _pendulum_design(),
    ]
    return out


def _pendulum_design():
    """The swing design of a 1-DoF arm with a weak spring (a short task, one design model)."""
    arm = ArmParams.paper(1, stiffness=[0.2])
    yd = MinimumJerk(tf=1.0)(np.arange(1001) * 1e-3, 2)
    u0 = 0.2 * yd[:, 0, :]
    return design_feedback(arm, strategy="swing", yd=yd, u0=u0, output=[1.0], mode="model", models=[arm], refine=4)


def check_json_types(x, where="to_dict()"):
    """Only str, float, int, bool, None, lists and dicts with str keys (no numpy scalars, no tuples)."""
    if isinstance(x, dict):
        for k, v in x.items():
            assert type(k) is str, f"{where}: key {k!r}"
            check_json_types(v, f"{where}[{k!r}]")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            check_json_types(v, f"{where}[{i}]")
    else:
        assert x is None or type(x) in (str, float, int, bool), f"{where} is a {type(x).__name__}"
        if type(x) is float:
            assert np.isfinite(x), where


# ---------------------------------------------------------------------------- the convention
def test_every_result_class_has_to_dict_summary_and_str():
    classes = result_classes()
    assert {"AnalysisReport", "ClosedLoop", "ConvergenceCheck", "Finding", "FeedbackDesign"} <= {
        c.__name__ for c in classes
    }
    for cls in classes:
        for name in ("to_dict", "summary"):
            assert callable(getattr(cls, name, None)), f"{cls.__name__} has no {name}()"
            assert inspect.getdoc(getattr(cls, name)), f"{cls.__name__}.{name} has no docstring"
        assert cls.__str__ is not object.__str__, f"str({cls.__name__}) is not its summary"
        for old in ("sentences", "sentence", "describe", "format", "table", "text"):
            assert not hasattr(cls, old), f"{cls.__name__}.{old}: the text summary is summary()"


def test_the_instances_cover_every_result_class(results):
    assert {type(r) for r in results} == result_classes()


def test_to_dict_is_json_and_round_trips(results):
    for r in results:
        d = r.to_dict()
        check_json_types(d, f"{type(r).__name__}.to_dict()")
        assert json.loads(json.dumps(d, allow_nan=False)) == d


def test_summary_is_text_and_str(results):
    for r in results:
        text = r.summary()
        assert isinstance(text, str) and text.strip(), type(r).__name__
        assert str(r) == text
        assert all(line.strip() for line in text.splitlines()), f"{type(r).__name__}: blank line in summary"


def test_verdicts_are_bool_properties_and_dict_keys(results):
    for r in results:
        d = r.to_dict()
        for name in VERDICTS:
            if not hasattr(r, name):
                continue
            value = getattr(r, name)
            assert value is None or isinstance(value, bool), f"{type(r).__name__}.{name} = {value!r}"
            assert name in d and d[name] == value, f"{type(r).__name__}.to_dict() lacks {name}"


def test_nan_and_infinity_become_none():
    od = design_output(ArmParams.paper(2), bounds=(1.0, 3.0))
    assert not od.admissible and not od.alpha.admissible and np.isnan(od.alpha.best_alpha)
    d = od.to_dict()
    assert d["margin"] is None and d["alpha"]["best_alpha"] is None and d["alpha"]["best_margin"] is None
    assert d["alpha"]["intervals"] == [] and len(d["alpha"]["alphas"]) == od.alpha.alphas.size
    # the grid's margin is -inf where D vanishes
    gap = dataclasses.replace(od.alpha, margins=np.r_[-np.inf, od.alpha.margins[1:]])
    assert gap.to_dict()["margins"][0] is None and gap.to_dict()["margins"][1] == od.alpha.margins[1]
    zd = analyze(ArmParams.paper(1, stiffness=(5.0,)), output=[1.0]).zero_dynamics
    assert zd.to_dict()["eigenvalues"] == [] and zd.to_dict()["margin"] is None and zd.minimum_phase


def test_complex_values_are_pairs(tip_report):
    d = tip_report.closed_loop.to_dict()
    ev = tip_report.closed_loop.eigenvalues
    assert d["eigenvalues"] == [[z.real, z.imag] for z in ev]
    lin = tip_report.linearization.to_dict()
    assert np.allclose(np.array(lin["A"]), tip_report.linearization.A) and lin["stable"] is False
    assert lin["eigenvalues"][0][0] > 0


def test_gershgorin_holds_for_every_joint():
    g = analyze(ArmParams.paper(2)).gershgorin
    assert g.joint_holds.tolist() == [False, True] and g.holds is False
    d = g.to_dict()
    assert d["joint_holds"] == [False, True] and d["holds"] is False and d["remark3"] is False


# ---------------------------------------------------------------------------- findings
def codes(rep: AnalysisReport) -> list[str]:
    return [f.code for f in rep.problems()]


def test_findings_of_the_tip_output(tip_report):
    rep = tip_report
    assert codes(rep) == ["A6", "closed-loop-unstable", "prop1"]
    assert rep.minimum_phase is False and rep.a6_holds is False and rep.a2_holds is True
    assert rep.closed_loop_stable is False and rep.within_beta is False
    a6 = rep.problems()[0]
    assert isinstance(a6, Finding) and "non-minimum phase" in a6.message and a6.message in rep.diagnostics
    assert a6.summary() == f"A6: {a6.message}"
    d = rep.to_dict()
    assert [p["code"] for p in d["problems"]] == codes(rep)
    assert d["closed_loop_stable"] is False and d["a2_holds"] is True and d["within_beta"] is False


def test_findings_of_a_minimum_phase_output():
    arm = ArmParams.paper(2)
    assert codes(analyze(arm, output=[1.0, 0.5], beta=2.0)) == ["prop1"]
    rep = analyze(arm, output=[1.0, 0.5], beta=10.0)
    assert rep.problems() == [] and rep.to_dict()["problems"] == []
    assert rep.closed_loop_stable is True and rep.within_beta is True and rep.a6_holds is True


def test_findings_when_the_feedback_cannot_be_formed():
    arm = ArmParams.paper(2)
    b = np.linalg.solve(arm.mass_matrix(arm.upright()), arm.S)[:, 0]
    rep = analyze(arm, output=[1.0, -b[0] / b[1]])
    assert rep.closed_loop is None and rep.closed_loop_stable is None and rep.within_beta is None
    assert "A2" in codes(rep) and "closed-loop-unavailable" in codes(rep)
    assert "singular" in rep.closed_loop_error
    unavailable = next(f for f in rep.problems() if f.code == "closed-loop-unavailable")
    assert "cannot be formed" in unavailable.message
    assert rep.to_dict()["closed_loop_stable"] is None


@pytest.mark.parametrize("output", ["tip", [1.0, 0.5]])
def test_codes_replace_the_text_match_of_the_learning_loop(output):
    """The pre-run warning of the paper's method: A6 or an unstable closed loop, by code, as by text."""
    arm = ArmParams.paper(2)
    yd = MinimumJerk(tf=5.0)(np.linspace(0.0, 5.0, 501), 2)
    sentences = diagnose(arm, output=output, yd=yd, suggest=False)
    rep = analyze(arm, output=output, yd=yd)
    assert tuple(sentences) == rep.diagnostics
    by_text = [c for c in sentences if "non-minimum phase" in c or "is unstable" in c]
    by_code = [f.message for f in rep.problems() if f.code in ("A6", "closed-loop-unstable")]
    assert by_code == by_text
    assert set(codes(rep)) <= set(FINDING_CODES)


# ---------------------------------------------------------------------------- plots
def line(ax, label):
    hits = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(hits) == 1, [ln.get_label() for ln in ax.get_lines()]
    return hits[0]


def test_eigenvalue_plots_draw_the_spectra(tip_report):
    rep = tip_report
    fig = rep.plot()
    assert isinstance(fig, Figure)
    (ax,) = fig.axes
    for label, ev in (
        ("open loop", rep.linearization.eigenvalues),
        ("closed loop", rep.closed_loop.eigenvalues),
        ("transmission zeros", rep.zero_dynamics.eigenvalues),
    ):
        ln = line(ax, label)
        assert np.allclose(ln.get_xdata(), ev.real) and np.allclose(ln.get_ydata(), ev.imag)
    assert line(ax, "open loop").get_marker() == "x" and line(ax, "transmission zeros").get_marker() == "o"
    for r, label in (
        (rep.linearization, "open loop"),
        (rep.closed_loop, "closed loop"),
        (rep.zero_dynamics, "transmission zeros"),
    ):
        (ax,) = r.plot().axes
        assert np.allclose(line(ax, label).get_xdata(), r.eigenvalues.real)
    (ax,) = rep.feedback_design.plot().axes
    assert np.allclose(line(ax, "designed feedback").get_xdata(), rep.feedback_design.closed_loop.eigenvalues.real)
    assert np.allclose(line(ax, "Theorem 2's feedback").get_ydata(), rep.feedback_design.theorem2.eigenvalues.imag)


def test_plot_into_given_axes(tip_report):
    fig, ax = plt.subplots()
    assert tip_report.closed_loop.plot(ax=ax) is fig and len(fig.axes) == 1
    assert tip_report.closed_loop.plot(ax=ax, title="mine") is fig and ax.get_title() == "mine"


def test_convergence_check_plot(swing):
    arm, tr, fb = swing
    cc = convergence_condition(arm, tr, output=[1.0, 0.5], feedback=Feedback(gains=fb.gains, scale=-0.5))
    (ax,) = cc.plot().axes
    assert np.allclose(line(ax, "feedback part").get_xdata(), cc.t)
    assert np.allclose(line(ax, "feedback part").get_ydata(), cc.rho_fb)
    assert np.allclose(line(ax, "feedforward part").get_ydata(), cc.rho_ff)
    assert np.allclose(line(ax, "bound 1").get_ydata(), 1.0)
    assert not cc.holds and len(ax.patches) >= 1  # the violation is shaded


def test_stiffness_check_plot(swing):
    arm, tr, fb = swing
    sc = stiffness_change(arm, [tr, tr], output=[1.0, 0.5], reference=MinimumJerk(tf=2.0), feedback=fb, max_samples=40)
    (ax,) = sc.plot().axes
    for j in (0, 1):
        ln = line(ax, f"trial {j + 1}")
        assert np.allclose(ln.get_xdata(), sc.t[sc.trial == j])
        assert np.allclose(ln.get_ydata(), sc.distance[sc.trial == j])
    assert np.allclose(line(ax, r"$\beta$ = 2").get_ydata(), sc.beta)


def test_decoupling_path_plot():
    path = decoupling_path(ArmParams.paper(2, elastic="qbmove"), output="tip")
    (ax,) = path.plot().axes
    ln = line(ax, "D")
    assert np.allclose(ln.get_xdata(), path.y[:, 0]) and np.allclose(ln.get_ydata(), path.determinant)


def test_alpha_plot(tip_report):
    od = tip_report.output_design
    fig = od.plot()
    a_m, a_s = fig.axes
    al = od.alpha
    ln = line(a_m, "margin")
    assert np.allclose(ln.get_xdata(), al.alphas)
    y = np.asarray(ln.get_ydata(), dtype=float)
    finite = np.isfinite(al.margins)
    assert np.allclose(y[finite], al.margins[finite]) and np.all(np.isnan(y[~finite]))
    assert np.allclose(line(a_s, r"$|S\,\partial\tau_\mathrm{fb}/\partial q|$").get_ydata(), al.stiffness)
    assert np.allclose(line(a_s, r"$\beta$ = 2").get_ydata(), od.beta)
    assert np.allclose(line(a_m, rf"best $\alpha$ = {al.best_alpha:.3g}").get_xdata(), al.best_alpha)
    # one axes: the stiffness goes on a twin axis
    fig, ax = plt.subplots()
    assert al.plot(ax=ax) is fig and len(fig.axes) == 2


def test_a_refit_that_changed_nothing_is_not_called_a_refinement():
    """The summary's refit line says the model was kept when no fit was accepted ("refined ... 0 fits kept" before)."""
    import compliant_ilc as ci

    res = ci.swing_up(2, output=[1.0, 0.5], iterations=2, tf=1.0)
    e = dict(trial=1, accepted=False, residual_rms=1.78e-11, previous_rms=1.78e-11)
    kept = dataclasses.replace(res, model_estimates=[e, dict(e, trial=2)]).summary().splitlines()[-1]
    assert kept.startswith("model kept as it was: 2 refits, none accepted"), kept
    moved = dataclasses.replace(res, model_estimates=[dict(e, accepted=True), dict(e, trial=2)]).summary()
    assert "model refined after 2 trials (1 fits kept)" in moved
