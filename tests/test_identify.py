"""Identification from recorded trials, excitation design, and the model-refining norm-optimal learner."""

from __future__ import annotations

import io
import json
import math
import os

import matplotlib
import numpy as np
import pytest

import compliant_ilc as ci
from compliant_ilc.analysis.design.excitation import design_excitation, expected_information
from compliant_ilc.analysis.identification import (
    IdentificationResult,
    as_logs,
    base_parameters,
    identify,
    parameter_names,
    prediction_error,
)
from compliant_ilc.cli import main
from compliant_ilc.ilc import refine as refine_mod
from compliant_ilc.ilc.norm_optimal import NormOptimalOptions

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

NOISE = 0.002


def _recordings(plant, nominal, seeds=(0, 1, 2), max_angle=0.8, duration=6.0):
    out = []
    for s in seeds:
        ex = design_excitation(nominal, duration=duration, max_angle=max_angle, seed=s)
        out.append(ci.simulate(plant, ex.u, dt=1e-3, noise=NOISE, seed=100 + s).record)
    return out


# ------------------------------------------------------------------------- the shootings


@pytest.mark.parametrize(
    "arm",
    [ci.ArmParams.paper(2), ci.ArmParams.paper(2, elastic="qbmove"), ci.ArmParams.paper(3)],
    ids=["2-DoF torque", "2-DoF qbMove, motor equilibrium", "3-DoF"],
)
def test_shootings_are_the_closed_loop_trials_without_feedback(arm):
    """The open-loop kernel of the fits gives the closed-loop batch's trials bit for bit, blow-ups included."""
    from compliant_ilc.analysis.identification._shooting import _members, _shoot, _shoot_closed_loop

    rng = np.random.default_rng(3)
    B, L = 7, 400
    U = rng.normal(0.0, 2.0 if arm.input == "torque" else 0.05, (B, L, arm.m))
    U[-1] = 300.0 if arm.input == "torque" else 3.0  # a trial that blows up
    X0 = rng.normal(0.0, 0.3, (B, 2 * arm.n))
    arms = [arm.replace(damping=tuple(d * (1.0 + 0.1 * b) for d in arm.damping)) for b in range(B)]
    Q, done = _shoot(arm, U, X0, 1e-3, _members(arms, 1))
    Qr, doner, status = _shoot_closed_loop(arm, U, X0, 1e-3, _members(arms, 1))
    assert done.tolist() == doner.tolist()
    assert status[-1] in (1, 2) and done[-1] < L and done.max() == L  # blown up and completed trials
    for b in range(B):
        assert Q[b, : done[b]].tobytes() == Qr[b, : done[b]].tobytes()
    # one model for every trial (the default)
    Q1, done1 = _shoot(arm, U[:3], X0[:3], 1e-3)
    Qr1, doner1, _ = _shoot_closed_loop(arm, U[:3], X0[:3], 1e-3)
    assert done1.tolist() == doner1.tolist() and Q1.tobytes() == Qr1.tobytes()


# ------------------------------------------------------------------------- what is identifiable


def test_base_parameters_match_their_definition():
    arm = ci.ArmParams(
        masses=[0.5, 0.3, 0.2],
        inertias=[0.01, 0.005, 0.002],
        lengths=[0.1, 0.12, 0.08],
        com=[0.05, 0.06, 0.03],
        damping=[0.1, 0.05, 0.02],
        stiffness=[1.5, 0.8, 0.4],
    )
    b = base_parameters(arm)
    m, J, l, a = map(np.asarray, (arm.masses, arm.inertias, arm.lengths, arm.com))
    tail = [m[1] + m[2], m[2], 0.0]
    assert b["mu"] == pytest.approx([m[k] * a[k] + l[k] * tail[k] for k in range(3)], rel=1e-14)
    assert b["h_diag"] == pytest.approx([J[k] + m[k] * a[k] ** 2 + l[k] ** 2 * tail[k] for k in range(3)], rel=1e-14)
    mu = b["mu"]
    assert b["l_mu"] == pytest.approx([l[0] * mu[1], l[0] * mu[2], l[1] * mu[2]], rel=1e-14)


def test_arms_with_equal_base_parameters_move_alike():
    """Masses apart from the base parameters are not identifiable: another mass, same motion."""
    arm = ci.ArmParams.paper(2)
    m2 = [0.7, 0.4]  # other masses; a and J chosen so that mu_k and h_kk are the same
    b = base_parameters(arm)
    l = arm.lengths
    tail = [m2[1], 0.0]
    a = [(b["mu"][k] - l[k] * tail[k]) / m2[k] for k in range(2)]
    J = [b["h_diag"][k] - m2[k] * a[k] ** 2 - l[k] ** 2 * tail[k] for k in range(2)]
    other = arm.replace(masses=tuple(m2), com=tuple(a), inertias=tuple(J))
    assert base_parameters(other)["l_mu"] == pytest.approx(b["l_mu"], rel=1e-12)
    u = design_excitation(arm, duration=3.0, max_angle=1.0).u
    q1 = ci.simulate(arm, u).q
    q2 = ci.simulate(other, u).q
    assert np.max(np.abs(q1 - q2)) < 1e-10
    # while a change of a base parameter shows
    q3 = ci.simulate(arm.replace(com=(0.086, 0.085)), u).q
    assert np.max(np.abs(q1 - q3)) > 1e-4


def test_parameter_names():
    arm = ci.ArmParams.paper(3)
    names = parameter_names(arm)
    assert len(names) == 5 * 3 - 1 and "lengths[2]" not in names
    q = ci.ArmParams.paper(2, elastic="qbmove")
    assert parameter_names(q, ("theta_s",)) == ["theta_s[0]", "theta_s[1]"]
    with pytest.raises(ValueError, match="params"):
        parameter_names(arm, ("masses",))


# ------------------------------------------------------------------------- the fit


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 3])
def test_identified_model_predicts_held_out_input(seed):
    """Three 6 s noisy recordings, +-25% nominal: the held-out prediction error drops below 5% of the nominal's."""
    plant = ci.ArmParams.paper(2)
    nominal = plant.perturbed(np.random.default_rng(seed), 0.25)
    res = identify(nominal, _recordings(plant, nominal))
    ho = ci.simulate(plant, design_excitation(nominal, duration=6.0, max_angle=0.8, seed=10).u)
    e0 = prediction_error(nominal, ho.record, truth=ho.q)
    e1 = prediction_error(res.arm, ho.record, truth=ho.q)
    assert e1 <= 0.05 * e0
    # the residual is the encoder noise; the damping (a base parameter itself) lies within 4
    # sigma of the plant's, and so do the base parameters of the last link (the masses are the
    # nominal's, so J_2 and a_2 are not the plant's, only their combinations)
    assert res.residual_rms == pytest.approx(NOISE, rel=0.05)
    assert res.improved and res.success
    for k, (v, sd) in res.estimates().items():
        if k.startswith("damping"):
            assert abs(v - plant.damping[int(k[-2])]) < 4 * sd, k
    b_fit, b_true = base_parameters(res.arm), base_parameters(plant)
    assert b_fit["h_diag"][1] == pytest.approx(b_true["h_diag"][1], rel=5e-3)
    assert b_fit["mu"][1] == pytest.approx(b_true["mu"][1], rel=5e-3)
    d = res.to_dict()
    json.dumps(d, allow_nan=False)
    assert set(d["parameters"]) == set(res.names)
    assert "residual RMS" in res.summary()
    fig = res.plot(truth=plant)
    plt.close(fig)


def test_records_as_tuples_dicts_and_records_agree():
    plant = ci.ArmParams.paper(1)
    tr = ci.simulate(plant, design_excitation(plant, duration=2.0, max_angle=0.5).u, noise=NOISE)
    r = tr.record
    logs = as_logs([r, (r.t, r.q, r.u), dict(t=r.t, q=r.q, u=r.u), tr], plant)
    for x in logs[1:]:
        assert np.array_equal(x.q, logs[0].q) and np.array_equal(x.u, logs[0].u)


@pytest.mark.parametrize(
    "bad, match",
    [
        (lambda r: (r.t[:100], r.q[:100], r.u[:100]), r"run 1: t spans 100 samples"),
        (
            lambda r: (r.t, np.where(np.arange(r.q.size).reshape(r.q.shape) == 7, np.nan, r.q), r.u),
            r"run 1: q is not finite",
        ),
        (lambda r: (r.t, r.q[:, :1], r.u), r"run 1: q has 1 columns, the model has 2 joints"),
        (lambda r: dict(t=r.t, q=r.q), r"run 1: missing field 'u'"),
    ],
)
def test_bad_records_are_refused_naming_record_and_field(bad, match):
    plant = ci.ArmParams.paper(2)
    r = ci.simulate(plant, 0.1 * np.sin(np.linspace(0.0, 6.0, 1001))[:, None]).record
    with pytest.raises(ValueError, match=match):
        identify(plant, [r, bad(r)], names=["run 0", "run 1"])


# ------------------------------------------------------------------------- excitation


def test_excitation_stays_within_its_bound_and_larger_swings_inform_more():
    arm = ci.ArmParams.paper(2)
    small = design_excitation(arm, duration=4.0, max_angle=0.3)
    large = design_excitation(arm, duration=4.0, max_angle=1.0)
    for ex in (small, large):
        q = ci.simulate(arm, ex.u).q
        assert np.max(np.abs(q)) <= ex.max_angle + 1e-12
        assert ex.reached >= 0.9 * ex.max_angle
        assert ex.u[0, 0] == 0.0 and abs(ex.u[-1, 0]) < 1e-12
    # near hanging the spring of joint 1 and the gravity moment of link 1 are hard to tell apart
    k = small.information.names.index("stiffness[0]")
    assert large.information.std[k] < 0.25 * small.information.std[k]
    json.dumps(large.to_dict(), allow_nan=False)
    assert "predicted standard deviations" in large.summary()


def test_information_predicts_the_spread_of_fits():
    """The Cramer-Rao spread from the sensitivities matches the spread the fits report."""
    plant = ci.ArmParams.paper(1)
    recs = _recordings(plant, plant, seeds=(0,), duration=3.0, max_angle=1.0)
    info = expected_information(plant, recs, noise=NOISE)
    fit = identify(plant, recs)
    assert fit.std == pytest.approx(info.std, rel=0.2)


def test_reported_std_matches_the_spread_of_fits_over_noise_seeds():
    """The same input recorded with 30 draws of the encoder noise: the fits' spread is what they report."""
    plant = ci.ArmParams.paper(1)
    start = plant.replace(com=(0.08,), inertias=(0.011,), damping=(0.11,), stiffness=(1.05,))
    u = design_excitation(plant, duration=2.0, max_angle=1.0, seed=0).u
    fits = [identify(start, [ci.simulate(plant, u, noise=NOISE, seed=1000 + s).record]) for s in range(30)]
    values = np.array([f.values for f in fits])
    reported = np.array([f.std for f in fits])
    spread = values.std(axis=0, ddof=1)
    # the sample std of 30 draws is within about 13 % of the true spread (one sigma)
    assert np.all((0.65 * spread < reported.mean(axis=0)) & (reported.mean(axis=0) < 1.5 * spread)), (
        fits[0].names,
        reported.mean(axis=0) / spread,
    )
    # and the fits scatter about the plant's values
    truth = [plant.com[0], plant.inertias[0], plant.damping[0], plant.stiffness[0]]
    assert fits[0].names == ["com[0]", "inertias[0]", "damping[0]", "stiffness[0]"]
    assert np.all(np.abs(values.mean(axis=0) - truth) < 4 * spread / np.sqrt(len(fits)))


# ------------------------------------------------------------------------- the CLI


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    return main(argv, out=out, err=err), out.getvalue(), err.getvalue()


def test_cli_identify_reads_npz_and_csv(tmp_path):
    plant = ci.ArmParams.paper(1)
    logs = tmp_path / "logs"
    logs.mkdir()
    for s in range(2):
        ex = design_excitation(plant.replace(damping=(0.12,)), duration=2.0, max_angle=0.8, seed=s)
        r = ci.simulate(plant, ex.u, noise=NOISE, seed=s).record
        if s == 0:
            np.savez(logs / "a.npz", t=r.t, q=r.q, u=r.u)
        else:
            data = np.column_stack([r.t, r.q, r.u])
            np.savetxt(logs / "b.csv", data, delimiter=",", header="t,q1,u1", comments="")
    nominal = tmp_path / "nominal.json"
    nominal.write_text(json.dumps(dict(plant.to_dict(), damping=[0.12])))
    code, out, err = _run(
        ["identify", "--records", str(logs), "--nominal", str(nominal), "--out", str(tmp_path / "fit.json")]
    )
    assert code == 0, err
    d = json.loads((tmp_path / "fit.json").read_text())
    assert d["parameters"]["damping[0]"]["value"] == pytest.approx(0.1, rel=0.02)
    # the written file is a nominal for the next run
    code, out, err = _run(
        ["identify", "--records", str(logs / "a.npz"), "--nominal", str(tmp_path / "fit.json"), "--out", "-"]
    )
    assert code == 0 and json.loads(out)["arm"]["damping"][0] == pytest.approx(0.1, rel=0.02)


def test_cli_identify_bad_log_exits_2_naming_the_file(tmp_path):
    (tmp_path / "short.csv").write_text("t,q1,q2,u1\n0,0,0,0\n0.001,0.01,0,0\n0.002,0.02,0,0\n")
    code, out, err = _run(["identify", "--records", str(tmp_path), "--out", str(tmp_path / "x.json")])
    assert code == 2
    assert err.count("\n") == 1 and "short.csv" in err and "t spans 3 samples" in err
    (tmp_path / "short.csv").write_text("t,q1,u1\n0,0,0\n0.001,nan,0\n")
    code, out, err = _run(["identify", "--records", str(tmp_path), "--dofs", "1", "--out", str(tmp_path / "x.json")])
    assert code == 2 and "short.csv: q is not finite" in err
    assert not os.path.exists(tmp_path / "x.json")


# ------------------------------------------------------------------------- model-refining learning


def test_refine_option_is_checked():
    with pytest.raises(ValueError, match="refine must be"):
        NormOptimalOptions(refine="sometimes")
    with pytest.raises(ValueError, match="refine_params"):
        NormOptimalOptions(refine_params=("masses",))
    assert NormOptimalOptions().refine == "auto"


@pytest.mark.slow
def test_refined_learning_logs_estimates_and_finds_the_plant():
    res = ci.swing_up(
        2, output="tip", method="norm-optimal", iterations=4, uncertainty=0.25, seed=0, hold=2.0, refine=True
    )
    est = res.model_estimates
    assert [e["trial"] for e in est] == [1, 2, 3]
    assert est[0]["accepted"] and est[0]["residual_rms"] < 1e-2 * est[0]["previous_rms"]
    # the last estimate's base parameters are the plant's (noise-free trials)
    final = res.nominal.replace(
        **{
            f: tuple(v for k, v in zip(est[-1]["names"], est[-1]["values"]) if k.startswith(f + "["))
            or getattr(res.nominal, f)
            for f in ("com", "inertias", "damping", "stiffness")
        },
        lengths=(est[-1]["values"][est[-1]["names"].index("lengths[0]")], res.nominal.lengths[1]),
    )
    b_fit, b_true = base_parameters(final), base_parameters(res.plant)
    for k in ("h_diag", "mu", "l_mu", "damping", "stiffness"):
        assert b_fit[k] == pytest.approx(b_true[k], rel=1e-3), k
    assert res.iterations_to(1e-3) is not None
    d = res.to_dict()
    json.dumps(d, allow_nan=False)
    assert len(d["model_estimates"]) == 3
    assert "model refined" in res.summary()
    fig = ci.plots.plot_estimates(res, truth=res.plant)
    plt.close(fig)


def test_refiner_keeps_the_previous_model_when_a_fit_is_worse(monkeypatch):
    plant = ci.ArmParams.paper(1)
    rec = ci.simulate(plant, design_excitation(plant, duration=2.0, max_angle=0.8).u).record
    rf = refine_mod.ModelRefiner(plant.replace(damping=(0.2,)))
    rf.add(rec)
    real = refine_mod.identify

    def worse(*args, **kw):
        fit = real(*args, **kw)
        return IdentificationResult(**{**fit.__dict__, "residual_rms": 2 * fit.initial_rms + 1.0})

    monkeypatch.setattr(refine_mod, "identify", worse)
    assert rf.refit(1) is False
    assert rf.arm.damping == (0.2,)
    assert rf.estimates[-1]["accepted"] is False and "does not explain" in rf.estimates[-1]["reason"]
    monkeypatch.setattr(refine_mod, "identify", real)
    assert rf.refit(2) is True
    assert rf.arm.damping[0] == pytest.approx(0.1, rel=1e-3)
    assert math.isfinite(rf.estimates[-1]["std"][0])


def test_equilibrium_input_fits_the_preset_and_flags_the_free_scale():
    """With a motor-equilibrium input eq. 1 scales as a whole: the default fit keeps the centres of mass."""
    plant = ci.ArmParams.paper(1, elastic="qbmove", theta_s=math.radians(20.0))
    recs = _recordings(plant, plant.linearized_springs(), seeds=(0,), duration=3.0, max_angle=0.6)
    start = plant.replace(theta_s=(math.radians(17.0),))
    res = identify(start, recs)
    assert "com[0]" not in res.names
    v, sd = res.estimates()["theta_s[0]"]
    assert abs(math.degrees(v) - 20.0) < max(4 * math.degrees(sd), 0.05)
    free = identify(start, recs, params=("com", "inertias", "damping", "theta_s"), max_nfev=5)
    assert np.all(np.isinf(free.std))
    json.dumps(free.to_dict(), allow_nan=False)


def test_cli_refine_flag_belongs_to_norm_optimal(tmp_path):
    code, out, err = _run(["swingup", "--refine", "on", "--method", "paper", "--out", str(tmp_path / "o")])
    assert code == 2 and "--refine is an option of --method norm-optimal" in err


def test_logs_that_carry_nothing_or_are_not_arrays_are_refused(tmp_path):
    t = np.arange(201) * 1e-3
    nominal = ci.ArmParams.paper(2)
    with pytest.raises(ValueError, match="zero: q and u are constant"):
        identify(nominal, [(t, np.zeros((201, 2)), np.zeros((201, 1)))], names=["zero"])
    with pytest.raises(ValueError, match="big: q reaches 1e\\+200 rad"):
        identify(nominal, [(t, np.full((201, 2), 1e200), np.zeros((201, 1)))], names=["big"])
    (tmp_path / "garbage.npz").write_bytes(b"not a zip archive" * 8)
    with pytest.raises(ValueError, match="garbage.npz: not a readable .npz archive of arrays") as exc:
        ci.analysis.identification.read_log(tmp_path / "garbage.npz")
    assert "allow_pickle" not in str(exc.value)
