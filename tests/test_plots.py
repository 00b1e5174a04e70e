"""Figures and animation: the data behind each figure equals the run's arrays (no pixel checks)."""

from __future__ import annotations

import dataclasses

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from PIL import Image  # noqa: E402

from compliant_ilc import ArmParams  # noqa: E402
from compliant_ilc.ilc.phases import swing_up  # noqa: E402
from compliant_ilc.plots import COMPARE_KINDS, KINDS, animate_swing_up, compare_runs, plot_learning, save_figures  # noqa: E402


@pytest.fixture(scope="module")
def res():
    """A short converging run of the paper's 2-DoF arm (3 trials, t_f = 2 s)."""
    return swing_up(2, output=[1, 0.5], iterations=3, tf=2.0)


@pytest.fixture(scope="module")
def res_hold():
    """The same run with a 0.5 s hold at pi after the transition."""
    return swing_up(2, output=[1, 0.5], iterations=3, tf=2.0, hold=0.5)


@pytest.fixture(autouse=True)
def _close_figures(monkeypatch):
    def no_show(*args, **kwargs):
        raise AssertionError("plots must not call plt.show")

    monkeypatch.setattr(plt, "show", no_show)
    yield
    plt.close("all")


def scaled(r, factor: float):
    """A copy of run ``r`` whose RMS and outputs are scaled: cheap stand-ins for other runs."""
    trials = [dataclasses.replace(tr, y=tr.y * factor, u=tr.u * factor) for tr in r.trials]
    return dataclasses.replace(r, rms=r.rms * factor, trials=trials)


def data_lines(ax):
    """Lines of ``ax`` that carry data (axhline/axvline excluded)."""
    return [ln for ln in ax.get_lines() if np.asarray(ln.get_xdata()).size > 2]


def by_label(ax, label):
    hits = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(hits) == 1, [ln.get_label() for ln in ax.get_lines()]
    return hits[0]


def assert_line(line, x, y):
    np.testing.assert_array_equal(np.asarray(line.get_xdata(), dtype=float), np.asarray(x, dtype=float))
    np.testing.assert_array_equal(np.asarray(line.get_ydata(), dtype=float), np.asarray(y, dtype=float))


def test_rms_is_log_with_markers(res):
    fig = plot_learning(res, "rms")
    assert isinstance(fig, Figure)
    (ax,) = fig.axes
    assert ax.get_yscale() == "log"
    (line,) = ax.get_lines()
    assert_line(line, [1, 2, 3], res.rms)
    assert line.get_marker() not in (None, "", "None")
    assert "rad" in ax.get_ylabel()


def test_rms_shows_the_hold(res_hold):
    (ax,) = plot_learning(res_hold, "rms").axes
    lines = ax.get_lines()
    assert len(lines) == 2
    assert_line(lines[0], [1, 2, 3], res_hold.rms)
    assert_line(lines[1], [1, 2, 3], res_hold.rms_hold)


def test_tracking_last_first_and_error(res):
    fig = plot_learning(res, "tracking")
    ax_y, ax_e = fig.axes
    last, first = res.trials[-1], res.trials[0]
    assert_line(by_label(ax_y, "$y_d$"), res.t, res.yd[:, 0, 0])
    assert_line(by_label(ax_y, "$y$, iteration 3"), last.t, last.y[:, 0, 0])
    dashed = by_label(ax_y, "$y$, iteration 1")
    assert_line(dashed, first.t, first.y[:, 0, 0])
    assert dashed.get_linestyle() == "--"
    (err,) = data_lines(ax_e)
    assert_line(err, last.t, res.yd[:, 0, 0] - last.y[:, 0, 0])
    assert "rad" in ax_y.get_ylabel() and "rad" in ax_e.get_ylabel()
    assert "s" in ax_e.get_xlabel()


def test_tracking_on_one_axes_uses_a_twin(res):
    fig, ax = plt.subplots()
    out = plot_learning(res, "tracking", ax=ax)
    assert out is fig
    assert len(fig.axes) == 2
    (err,) = data_lines(fig.axes[1])
    assert_line(err, res.last.t, res.yd[:, 0, 0] - res.last.y[:, 0, 0])


def test_joints_with_continuation_and_upright(res):
    (ax,) = plot_learning(res, "joints").axes
    tr, cont = res.last, res.continuation
    assert cont is not None
    n = res.plant.n
    for i in range(n):
        assert_line(by_label(ax, f"$q_{{{i + 1}}}$"), tr.t, tr.q[:, i])
    unlabelled = [ln for ln in data_lines(ax) if ln.get_label().startswith("_")]
    assert len(unlabelled) == n
    for i, ln in enumerate(unlabelled):
        assert_line(ln, tr.t[-1] + cont.t, cont.q[:, i])
    flat = [
        ln
        for ln in ax.get_lines()
        if np.ptp(np.asarray(ln.get_ydata(), dtype=float)) == 0 and np.asarray(ln.get_xdata()).size == 2
    ]
    np.testing.assert_allclose(sorted(ln.get_ydata()[0] for ln in flat), sorted(res.plant.upright()))
    assert len(ax.patches) >= 1  # the shaded continuation
    assert ax.get_xlim()[1] == pytest.approx(tr.t[-1] + cont.t[-1])


def test_input_split_and_units(res):
    (ax,) = plot_learning(res, "input").axes
    tr = res.last
    assert_line(by_label(ax, "$u$ (total)"), tr.t, tr.u[:, 0])
    assert_line(by_label(ax, r"feedforward $u_{\mathrm{ff}}$"), tr.t, tr.u_ff[:, 0])
    assert_line(by_label(ax, r"feedback $u_{\mathrm{fb}}$"), tr.t, tr.u_fb[:, 0])
    assert "N m" in ax.get_ylabel()


def test_equilibrium_input_is_in_rad(res):
    qb = dataclasses.replace(res, plant=ArmParams.paper(2, elastic="qbmove"))
    for kind in ("input", "guesses"):
        (ax,) = plot_learning(qb, kind).axes
        assert "[rad]" in ax.get_ylabel() and "N m" not in ax.get_ylabel()


def test_guesses_is_the_first_feedforward(res):
    (ax,) = plot_learning(res, "guesses").axes
    first = res.trials[0]
    (line,) = data_lines(ax)
    assert_line(line, first.t, first.u_ff[:, 0])


def test_summary_grid_and_artists(res):
    fig, artists = plot_learning(res, "summary", return_artists=True)
    assert len(fig.axes) == 5  # rms, tracking (y and error), joints, input
    assert fig.axes[0].get_yscale() == "log"
    assert set(artists) == {"rms", "tracking", "joints", "input"}
    assert_line(artists["rms"][0], [1, 2, 3], res.rms)
    assert matplotlib.get_backend().lower() == "agg"


def test_result_plot_delegates(res):
    fig = res.plot("rms")
    assert_line(fig.axes[0].get_lines()[0], [1, 2, 3], res.rms)
    assert set(KINDS) >= {"summary", "rms", "tracking", "joints", "input", "guesses"}


def test_bad_arguments(res):
    with pytest.raises(ValueError, match="kind"):
        plot_learning(res, "bogus")
    with pytest.raises(ValueError, match="iteration"):
        plot_learning(res, "joints", iteration=5)
    _, ax = plt.subplots()
    with pytest.raises(ValueError, match="ax"):
        plot_learning(res, "summary", ax=ax)
    with pytest.raises(ValueError, match="kind"):
        compare_runs({"a": res}, "joints")
    with pytest.raises(ValueError, match="results"):
        compare_runs({})
    qb = dataclasses.replace(res, plant=ArmParams.paper(2, elastic="qbmove"))
    with pytest.raises(ValueError, match="mix"):
        compare_runs({"a": res, "b": qb}, "input")


def test_compare_overlays_one_line_per_run(res):
    runs = {"a": res, "b": scaled(res, 2.0), "c": scaled(res, 0.5)}
    (ax,) = compare_runs(runs, "rms").axes
    assert ax.get_yscale() == "log"
    for name, r in runs.items():
        assert_line(by_label(ax, name), [1, 2, 3], r.rms)
    (ax,) = compare_runs(runs, "input").axes
    for name, r in runs.items():
        assert_line(by_label(ax, name), r.last.t, r.last.u[:, 0])
    (ax,) = compare_runs(runs, "guesses").axes
    for name, r in runs.items():
        assert_line(by_label(ax, name), r.trials[0].t, r.trials[0].u_ff[:, 0])
    ax_y, ax_e = compare_runs(runs, "tracking").axes
    for name, r in runs.items():
        assert_line(by_label(ax_y, name), r.last.t, r.last.y[:, 0, 0])
    assert len(data_lines(ax_e)) == len(runs)


def test_compare_band_median_and_min_max(res):
    group = [scaled(res, f) for f in (0.5, 1.0, 3.0)]
    short = dataclasses.replace(scaled(res, 10.0), rms=10.0 * res.rms[:2])  # stopped after 2 trials
    fig, artists = compare_runs({"uncertain": group + [short]}, "rms", band=True, return_artists=True)
    (ax,) = fig.axes
    median = by_label(ax, "uncertain: median of 4")
    expect = np.array([np.median([0.5, 1.0, 3.0, 10.0]), np.median([0.5, 1.0, 3.0, 10.0]), 1.0]) * res.rms
    assert_line(median, [1, 2, 3], expect)
    bands = [a for a in artists["uncertain"] if isinstance(a, PolyCollection)]
    assert len(bands) == 1
    ys = bands[0].get_paths()[0].vertices[:, 1]
    assert ys.max() == pytest.approx(10.0 * res.rms.max())
    assert ys.min() == pytest.approx(0.5 * res.rms.min())


def test_compare_band_of_single_runs_and_tracking(res):
    runs = {f"draw {k}": scaled(res, f) for k, f in enumerate((0.9, 1.0, 1.2))}
    ax_y, ax_e = compare_runs(runs, "tracking", band=True).axes
    med = by_label(ax_y, "3 runs: median of 3")
    assert_line(med, res.last.t, res.last.y[:, 0, 0])
    assert len(ax_y.collections) == 1 and len(ax_e.collections) == 1


def test_compare_many_runs_drops_the_legend(res):
    runs = {f"run {k}": scaled(res, 1.0 + 0.01 * k) for k in range(20)}
    (ax,) = compare_runs(runs, "rms").axes
    assert len(ax.get_lines()) == 20
    assert ax.get_legend() is None


def test_save_figures_writes_and_closes(res, tmp_path):
    before = set(plt.get_fignums())
    paths = save_figures(res, tmp_path / "figs", prefix="run_")
    assert [p.name for p in paths] == ["run_rms.png", "run_tracking.png", "run_joints.png", "run_input.png"]
    for p in paths:
        assert p.is_file() and p.stat().st_size > 0
        with Image.open(p) as im:
            assert im.format == "PNG"
    assert set(plt.get_fignums()) == before


def test_animation_gif(res, tmp_path):
    stride = 250  # 9 frames of the trial, 8 of the continuation
    out = animate_swing_up(res.plant, res.last, tmp_path / "swing.gif", stride=stride, continuation=res.continuation)
    assert out.is_file()
    K = res.last.t.size + res.continuation.t.size - 1  # the continuation starts at the last sample
    frames = np.unique(np.append(np.arange(0, K, stride), K - 1))
    with Image.open(out) as im:
        assert im.format == "GIF"
        assert im.n_frames == frames.size > 1
        assert im.size == (320, 320)
    assert plt.get_fignums() == []
    with pytest.raises(ValueError, match="gif"):
        animate_swing_up(res.plant, res.last, tmp_path / "swing.mp4")
    with pytest.raises(ValueError, match="stride"):
        animate_swing_up(res.plant, res.last, tmp_path / "x.gif", stride=0)


def test_every_compare_kind_draws(res):
    for kind in COMPARE_KINDS:
        fig = compare_runs({"a": res, "b": scaled(res, 1.5)}, kind)
        assert isinstance(fig, Figure)


# ----------------------------------------------------------------------------- the reproduction's figures
def _trace(K=50, n=2, scale=1.0, complete=True, continuation=False):
    """A reproduction run's trace (plain lists, as in its results) with distinct, known numbers."""
    t = np.linspace(0.0, 5.0, K)
    q = scale * np.column_stack([np.sin(t + i) for i in range(n)])
    tr = dict(
        t=t.tolist(),
        y=(scale * np.sin(t)).tolist(),
        yd=np.pi * t / 5.0,
        q=q.tolist(),
        u=(scale * np.cos(t)).tolist(),
        u_fb=(0.1 * scale * t).tolist(),
        t0=t.tolist(),
        u0=(scale * t**2).tolist(),
        complete=complete,
    )
    tr["yd"] = tr["yd"].tolist()
    if continuation:
        tr["cont_t"] = (5.0 + t[:10]).tolist()
        tr["cont_q"] = q[-10:].tolist()
    return tr


def _run(rms, *, diverged=False, trace=None):
    r = dict(rms=list(rms), diverged=diverged)
    if trace is not None:
        r["trace"] = trace
    return r


def _tab10(i):
    return matplotlib.colormaps["tab10"](i)


def test_reproduction_rms_single_banded_diverged_and_empty():
    from compliant_ilc.plots import Panel, plot_reproduction_rms

    draws = [_run([1.0, 0.1, 0.01]), _run([2.0, 0.2]), _run([4.0, 0.4, 0.04])]
    panels = [
        Panel("one", "tab:red", {"a": [_run([1.0, 0.5], diverged=True)], "b": draws, "c": []}),
        Panel("none", "tab:blue", {"a": [_run([])], "b": [], "c": []}),
    ]
    before = plt.get_fignums()
    fig = plot_reproduction_rms(panels, title="rms")
    assert isinstance(fig, Figure) and plt.get_fignums() == before  # outside pyplot: nothing to close
    ax, ax_none = fig.axes
    assert ax.get_title() == "one" and ax.get_yscale() == "log" and fig.get_suptitle() == "rms"
    single = by_label(ax, "a")
    assert_line(single, [1, 2], [1.0, 0.5])
    assert single.get_color() == _tab10(0)
    (cross,) = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
    assert_line(cross, [2], [0.5])  # the diverged run ends in a cross
    median = by_label(ax, "b (median, 3 draws)")
    assert_line(median, [1, 2, 3], [2.0, 0.2, np.median([0.01, 0.04])])
    assert median.get_color() == _tab10(1)
    (band,) = ax.collections
    ys = band.get_paths()[0].vertices[:, 1]
    assert ys.max() == 4.0 and ys.min() == 0.01
    assert not any(ln.get_label().startswith("c") for ln in ax.get_lines())  # no runs: not drawn
    assert by_label(ax_none, "a (no complete trial)").get_xydata().size == 0
    (note,) = ax_none.texts
    assert "no trial completed" in note.get_text() and note.get_color() == "tab:blue"
    assert ax_none.get_xlim() == (0.5, 15.5)


def test_reproduction_tracking_and_input_draw_the_first_draws_trace():
    from compliant_ilc.plots import Panel, plot_reproduction_input, plot_reproduction_tracking

    tr_a, tr_b = _trace(), _trace(scale=2.0, complete=False)
    runs = {"a": [_run([1.0], trace=tr_a), _run([1.0], trace=_trace(scale=9.0))], "b": [_run([1.0], trace=tr_b)]}
    panels = [Panel("p", "tab:red", runs), Panel("q", "tab:blue", {"a": [_run([1.0])], "b": []})]
    ax, ax_q = plot_reproduction_tracking(panels, title="tracking").axes
    assert_line(by_label(ax, "y_d"), tr_a["t"], tr_a["yd"])
    assert_line(by_label(ax, "a"), tr_a["t"], tr_a["y"])
    stopped = by_label(ax, "b (stopped)")
    assert_line(stopped, tr_b["t"], tr_b["y"])
    assert stopped.get_color() == _tab10(1)
    assert ax_q.get_lines() == []  # no traces: an empty panel
    ax, _ = plot_reproduction_input(panels, title="input").axes
    for case, tr in (("a", tr_a), ("b", tr_b)):
        assert_line(by_label(ax, f"{case}: feedforward"), tr["t"], np.subtract(tr["u"], tr["u_fb"]))
        fb = by_label(ax, f"{case}: feedback")
        assert_line(fb, tr["t"], tr["u_fb"])
        assert fb.get_linestyle() == "--"
    assert "N m" in ax.get_ylabel()


def test_reproduction_joints_with_continuation():
    from compliant_ilc.plots import Panel, plot_reproduction_joints

    tr = _trace(n=3, continuation=True)
    panels = [Panel("p", "tab:red", {"zero": [_run([1.0], trace=tr)]}), Panel("q", "tab:blue", {"zero": []})]
    ax, ax_q = plot_reproduction_joints(panels, title="joints").axes
    q, cq = np.asarray(tr["q"]), np.asarray(tr["cont_q"])
    for i in range(3):
        assert_line(by_label(ax, f"q{i + 1}"), tr["t"], q[:, i])
    cont = [ln for ln in data_lines(ax) if ln.get_label().startswith("_")]
    assert len(cont) == 3
    for i, ln in enumerate(cont):
        assert_line(ln, tr["cont_t"], cq[:, i])
    (span,) = ax.patches
    assert span.get_label() == "continuation"
    x0, x1 = span.get_patch_transform().transform([(0, 0), (1, 0)])[:, 0]  # data x of its corners
    np.testing.assert_allclose([x0, x1], [tr["cont_t"][0], tr["cont_t"][-1]])
    for a in (ax, ax_q):  # 0 and pi dotted in every panel
        flat = sorted(ln.get_ydata()[0] for ln in a.get_lines() if len(ln.get_xdata()) == 2)
        assert flat == [0.0, np.pi]
    with pytest.raises(ValueError, match="panels"):
        plot_reproduction_joints([Panel("p", "tab:red", {"a": [], "b": []})], title="")
    with pytest.raises(ValueError, match="panels"):
        plot_reproduction_joints([], title="")


def test_reproduction_guesses_are_the_first_feedforward():
    from compliant_ilc.plots import plot_reproduction_guesses

    tr_a, tr_b = _trace(), _trace(scale=3.0)
    fig = plot_reproduction_guesses(
        {"zero": [_run([1.0], trace=tr_a)], "r-like": [_run([1.0], trace=tr_b)], "ct-like": []}, title="guesses"
    )
    (ax,) = fig.axes
    assert [ln.get_label() for ln in ax.get_lines()] == ["zero", "r-like"]
    assert_line(by_label(ax, "zero"), tr_a["t0"], tr_a["u0"])
    assert_line(by_label(ax, "r-like"), tr_b["t0"], tr_b["u0"])
    assert ax.get_title() == "guesses"


def test_reproduction_experiment_panels_and_limits():
    from compliant_ilc.plots import plot_reproduction_experiment

    ours, wild = _trace(), _trace(scale=1e3)
    runs = {"paper": _run([1.0, 10.0], diverged=True, trace=wild), "ours": _run([0.1, 0.001], trace=ours)}
    colors = {"paper": "tab:red", "ours": "tab:blue", "absent": "tab:green"}
    fig = plot_reproduction_experiment(runs, colors=colors, title="exp", limits_from=["ours"])
    a_rms, a_err, a_u, a_defl = fig.axes
    assert a_rms.get_yscale() == "log"
    assert_line(by_label(a_rms, "ours"), [1, 2], [0.1, 0.001])
    assert [ln.get_ydata()[0] for ln in a_rms.get_lines() if ln.get_label().startswith("_")] == [1e-2]
    t, u, q = np.asarray(ours["t"]), np.asarray(ours["u"]), np.asarray(ours["q"])
    err = np.subtract(ours["y"], ours["yd"])
    assert_line(by_label(a_err, "ours"), t, err)
    assert_line(by_label(a_u, "ours"), t, u)
    assert_line(by_label(a_defl, "ours"), t, q[:, 0] - u)
    (q2,) = [ln for ln in a_defl.get_lines() if ln.get_linestyle() == "--" and ln.get_color() == "tab:blue"]
    assert_line(q2, t, q[:, 1])
    assert by_label(a_err, "paper").get_color() == "tab:red"
    # the paper's diverged trace runs off the panels: the limits are ours with a 10% margin
    pad = 0.1 * np.ptp(err)
    np.testing.assert_allclose(a_err.get_ylim(), (err.min() - pad, err.max() + pad))
    defl = np.r_[q[:, 0] - u, q[:, 1]]
    np.testing.assert_allclose(a_defl.get_ylim(), (defl.min() - 0.1 * np.ptp(defl), defl.max() + 0.1 * np.ptp(defl)))
    free = plot_reproduction_experiment(runs, colors=colors, title="exp").axes[1]
    assert free.get_ylim()[1] > 100  # without limits_from, matplotlib's own limits over every line


def test_the_lazy_plots_package_offers_every_name_of_its_all():
    """Every name of ``compliant_ilc.plots.__all__`` is in its lazy map or its figure names, and resolves."""
    import compliant_ilc.plots as P

    assert set(P._WHERE) | {"KINDS", "SAVED_KINDS", "COMPARE_KINDS"} == set(P.__all__)
    for name in P.__all__:
        assert getattr(P, name) is not None, name
