"""A reduced run of the Sec. IV reproduction: scenarios as data, runner, figures and report."""

import json
import math

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402

from compliant_ilc.experiments import TABLE_I, reproduce, run_scenario, scenarios  # noqa: E402


def test_table_i_rows_and_scenarios():
    assert len(TABLE_I) == 8
    assert sum(r.kind == "experiment" for r in TABLE_I) == 6
    scs = scenarios()
    names = [s.name for s in scs]
    assert len(names) == len(set(names))
    for config in ("paper", "ours-output", "ours-tip"):
        assert f"fig2/zero/{config}" in names
        assert (
            sum(1 for s in scs if s.config == config and s.figure in ("fig4", "fig5") and s.case != "simulation") == 6
        )
    unc = [s for s in scs if s.case == "ct-uncertain" and s.config == "ours-output"][0]
    assert unc.draws == 50 and unc.kwargs["uncertainty"] == 0.25
    exp = [s for s in scs if s.figure == "fig4" and s.case.startswith("exp")][0]
    assert exp.nominal == "linear-springs" and exp.spec().feedback.mode == "measured"


def test_paper_configuration_diverges_and_ours_converges():
    scs = {s.name: s for s in scenarios(quick=True)}
    paper = run_scenario(scs["fig3/zero/paper"])
    ours = run_scenario(scs["fig3/zero/ours-output"])
    assert paper["diverged"] and "trial 1" in paper["stop_reason"]
    assert not ours["diverged"] and ours["rms"][-1] < 1e-3 and ours["swung_up"]
    assert ours["stiffness"] is not None and ours["stiffness"][0] > 0


@pytest.mark.slow
def test_reduced_reproduce_writes_report(tmp_path):
    path = reproduce(str(tmp_path), only="fig3/zero/", quick=True, jobs=1, stream=open(tmp_path / "log", "w"))
    text = open(path).read()
    for heading in ("Summary", "Eigenvalues of Sec. IV-A", "Table I, as read", "Fig. 3", "Why our numbers differ"):
        assert heading in text
    data = json.loads((tmp_path / "results.json").read_text())
    res = {r["config"]: r for r in data["results"]}
    assert set(res) == {"paper", "ours-output", "ours-tip"}
    # the report quotes the measured final RMS of our run
    fin = res["ours-output"]["rms"][-1]
    assert f"{fin:.2e}" in text
    assert (tmp_path / "fig3_rms.png").stat().st_size > 1000
    assert math.isfinite(data["elapsed_s"])


def test_reproduce_rejects_unknown_selection(tmp_path):
    with pytest.raises(ValueError, match="only"):
        reproduce(str(tmp_path), only="no-such-scenario", quick=True, jobs=1)


@pytest.mark.slow
def test_tip_experiment_learns_on_the_identified_arm_and_the_report_says_so(tmp_path):
    """Ours with the tip output identifies the arm under the testbed first, then swings it up."""
    from compliant_ilc.experiments.identified_presets import identification_section
    from compliant_ilc.experiments.report import beyond_section, experiments_section

    scs = {s.name: s for s in scenarios(quick=True)}
    sc = scs["fig5/exp-0.25kg-20deg/ours-tip"]
    assert sc.nominal == "linear-springs" and sc.kwargs["lab"] == "testbed" and sc.spec().resolved().identify == 3
    assert scs["fig5/exp-0.25kg-20deg/ours-output"].nominal == "linear-springs"
    r = run_scenario(sc)
    fit = r["identified"]
    assert fit["payload"] == 0.25 and fit["recordings"] == 3
    # the testbed's delay and friction bias the fit a little; the preset is still found to a degree
    assert all(abs(d - 20.0) < 1.0 for d in fit["fitted_deg"]), fit["fitted_deg"]
    assert r["swung_up"] and r["rms"][-1] < 1e-2 and r["stiffness"][0] <= 2.0
    exp = "\n".join(experiments_section(str(tmp_path), [r]))
    assert "| ours-tip |" in exp and "| yes" in exp and "ours-tip 1 of 1" in exp
    ident = identification_section([dict(fit, theta_s_deg=fit["theta_s_deg"])])
    assert f"{fit['fitted_deg'][0]:.2f}" in ident and "under the testbed" in ident
    beyond = "\n".join(beyond_section([dict(r, figure="beyond", case="m2=0.25kg theta_s=20deg t_f=3s")]))
    assert "## Beyond Table I" in beyond and "ours-tip 1 of 1" in beyond
    assert not [s for s in scs.values() if s.figure == "beyond"]  # full runs only
    assert len([s for s in scenarios() if s.figure == "beyond"]) == 20
