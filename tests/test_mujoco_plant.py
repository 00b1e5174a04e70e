"""MuJoCo as the plant: the MJCF the library writes, trials against the library's simulator, a swing-up.

Tolerance of the trial comparisons. Both engines integrate the same ODE with the classic RK4
tableau, the same step and the input held over the sample, and their right-hand sides agree to
a relative ``RHS_TOL`` (the bound ``tests/test_model_mujoco.py`` holds them to). A mismatch
``delta`` of the accelerations at every step adds at most ``dt * delta`` to the velocities per
step, which the dynamics carry forward with the trajectory's own sensitivity: so after a trial
of duration T the states differ by at most ``growth * T * RHS_TOL * max|qdd|``, where
``growth`` is the sensitivity of the final state to the state along the way, measured here on
the library's simulator by perturbing the initial state (the tests allow ten times that, see
:func:`_tolerance`; it comes to 1e-7 to 2e-6 here, and the engines differ by 1e-16 to 1e-14). A
wrongly held input (one sample off) or a missing force would give differences of order
``dt * max|qdd|``, far above it.
"""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from compliant_ilc import ArmParams
from compliant_ilc.cli import main
from compliant_ilc.ilc.phases import swing_up
from compliant_ilc.model.mjcf import MJ_MINVAL, to_mjcf
from compliant_ilc.simulate.mujoco_plant import MujocoArm
from compliant_ilc.simulate.plant import SimulatedArm
from compliant_ilc.simulate.trial import simulate
from compliant_ilc.system.feedback import Feedback, paper_feedback
from compliant_ilc.system.lab import Lab

mujoco = pytest.importorskip("mujoco")

RHS_TOL = 1e-9
DT = 1e-3
KINDS = [("linear", "torque"), ("linear", "equilibrium"), ("qbmove", "equilibrium"), ("qbmove", "torque")]


def _arm(rng, random_arm, n, elastic, input_kind, actuated=(0,)):
    return random_arm(rng, n, elastic=elastic, input=input_kind, actuated=actuated)


def _input(arm: ArmParams, K: int) -> np.ndarray:
    """A smooth input of a few tenths (N m or rad) per actuated joint."""
    t = np.arange(K) * DT
    return np.stack([0.3 * np.sin((3.0 + a) * t) + 0.1 * a for a in range(arm.m)], axis=1)


def _tolerance(arm, uff, ref, **kw) -> float:
    """``10 * growth * T * RHS_TOL * max|qdd|`` (module notes) for the states and the applied input
    (the servo's output with a laboratory).

    ``growth``: the largest change of any state or applied input along the trial per unit change
    of an initial state, by finite differences on the library's simulator (``ref`` is its trial
    from rest; ``kw`` its feedback and noise). The factor 10 covers mismatches that enter later
    in the trial, whose growth from there on is estimated by that from the start.
    """
    h = 1e-6
    growth = 1.0
    for j in range(2 * arm.n):
        x0 = np.zeros(2 * arm.n)
        x0[j] = h
        pert = simulate(arm, uff, dt=DT, q0=x0[: arm.n], qd0=x0[arm.n :], **kw)
        assert pert.ok
        dev = max(
            np.abs(pert.q - ref.q).max(), np.abs(pert.qd - ref.qd).max(), np.abs(pert.applied - ref.applied).max()
        )
        growth = max(growth, dev / h)
    T = (uff.shape[0] - 1) * DT
    return 10.0 * growth * T * RHS_TOL * float(np.abs(ref.qdd).max())


# ------------------------------------------------------------------------------------ the MJCF
@pytest.mark.parametrize("elastic,input_kind", KINDS)
@pytest.mark.parametrize("n", [1, 3])
def test_mjcf_round_trip(random_arm, n, elastic, input_kind):
    rng = np.random.default_rng(10 * n + KINDS.index((elastic, input_kind)))
    act = (0, n - 1) if n > 1 else (0,)
    p = _arm(rng, random_arm, n, elastic, input_kind, act)
    m = mujoco.MjModel.from_xml_string(p.to_mjcf(dt=2.5e-4))
    assert (m.nq, m.nv, m.nu, m.nbody) == (n, n, p.m, n + 1)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and m.opt.timestep == 2.5e-4
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -p.gravity])
    np.testing.assert_array_equal(m.body_mass[1:], p.masses)
    np.testing.assert_array_equal(m.body_inertia[1:], np.repeat(np.asarray(p.inertias)[:, None], 3, axis=1))
    np.testing.assert_array_equal(m.body_ipos[1:, 2], -np.asarray(p.com))
    np.testing.assert_array_equal(m.body_pos[2:, 2], -np.asarray(p.lengths[:-1]))
    np.testing.assert_array_equal(m.site_pos[m.site("tip").id], [0.0, 0.0, -p.lengths[-1]])
    np.testing.assert_array_equal(m.dof_damping, p.damping)
    coeff, kappa = p.elastic_coefficients
    spring = np.asarray(p.stiffness) if elastic == "linear" else np.zeros(n)
    driven = list(p.actuated)
    if elastic == "linear" and input_kind == "equilibrium":
        spring[driven] = 0.0  # the driven joints' springs are their position actuators
    np.testing.assert_array_equal(m.jnt_stiffness, spring)
    # the actuators: one per driven joint, in order
    np.testing.assert_array_equal(m.actuator_trnid[:, 0], driven)
    gain = m.actuator_gainprm[:, 0]
    if input_kind == "torque":
        np.testing.assert_array_equal(gain, 1.0)
        np.testing.assert_array_equal(m.actuator_gear[:, 0], 1.0)
    elif elastic == "linear":
        np.testing.assert_array_equal(gain, coeff[driven])
        np.testing.assert_array_equal(m.actuator_biasprm[:, 1], -coeff[driven])
    else:
        np.testing.assert_array_equal(gain, 0.0)
    if elastic == "qbmove":
        np.testing.assert_array_equal(m.numeric("qbmove_A").data, coeff)
        np.testing.assert_array_equal(m.numeric("qbmove_kappa").data, kappa)
        assert "mjcb_passive" in p.to_mjcf()
    else:
        assert m.nnumeric == 0


def test_mjcf_shows_the_arm():
    """The scene MuJoCo's viewer draws: the base, one capsule per link at its middle, the tip site."""
    p = ArmParams.paper(3)
    m = mujoco.MjModel.from_xml_string(p.to_mjcf())
    d = mujoco.MjData(m)
    d.qpos[:] = [2.0, 0.5, -0.3]
    mujoco.mj_forward(m, d)
    scene, cam = mujoco.MjvScene(m, maxgeom=100), mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(m, cam)
    mujoco.mjv_updateScene(m, d, mujoco.MjvOption(), mujoco.MjvPerturb(), cam, mujoco.mjtCatBit.mjCAT_ALL, scene)
    geoms = scene.geoms[: scene.ngeom]
    joints = p.tip_position(d.qpos)  # (n + 1, 2): joints and tip in the plane
    links = [g for g in geoms if g.type == mujoco.mjtGeom.mjGEOM_CAPSULE]
    assert len(links) == p.n
    for g, a, b in zip(links, joints[:-1], joints[1:]):
        np.testing.assert_allclose(g.pos[[0, 2]], 0.5 * (a + b), atol=1e-6)
    tip = [g for g in geoms if g.objtype == mujoco.mjtObj.mjOBJ_SITE]
    assert len(tip) == 1
    np.testing.assert_allclose(tip[0].pos[[0, 2]], joints[-1], atol=1e-6)


def test_mjcf_needs_no_mujoco_and_refuses_what_mujoco_cannot_express(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "mujoco", None)  # writing the text imports nothing of MuJoCo
    p = ArmParams.paper(2)
    assert to_mjcf(p) == p.to_mjcf()
    with pytest.raises(ValueError, match=r"masses\[1\] = 1e-16 kg"):
        ArmParams.paper(2, masses=[0.5, 1e-16]).to_mjcf()
    with pytest.raises(ValueError, match=r"inertias\[0\]"):
        ArmParams.paper(2, inertias=[MJ_MINVAL / 2, 0.01]).to_mjcf()
    with pytest.raises(ValueError, match="dt"):
        p.to_mjcf(dt=0.0)
    monkeypatch.undo()
    # and MuJoCo indeed refuses them, while it accepts the smallest value written
    with pytest.raises(ValueError, match="mjMINVAL"):
        text = ArmParams.paper(2).to_mjcf().replace('mass="0.55"', 'mass="1e-16"', 1)
        mujoco.MjModel.from_xml_string(text)
    mujoco.MjModel.from_xml_string(ArmParams.paper(2, masses=[MJ_MINVAL, 0.5]).to_mjcf())


# ------------------------------------------------------------------------------------ trials
@pytest.mark.parametrize("elastic,input_kind", KINDS)
def test_open_loop_trials_agree(random_arm, rel_err, elastic, input_kind):
    rng = np.random.default_rng(100 + KINDS.index((elastic, input_kind)))
    p = _arm(rng, random_arm, 3, elastic, input_kind, (0, 2))
    K = 1001
    uff = _input(p, K)
    if input_kind == "equilibrium":
        uff -= uff[0]  # start at rest: theta_e(0) = 0
    C = np.eye(3)[[0, 2]]  # one output per input: the driven joints
    ref = simulate(p, uff, dt=DT, output=C)
    tr = MujocoArm(p, reference=np.zeros((K, 3, p.m)), dt=DT, output=C).run(uff)
    assert tr.ok and ref.ok
    tol = _tolerance(p, uff, ref, output=C)
    assert tol < 1e-5  # (a meaningful bound: far below dt * max|qdd|)
    assert np.abs(tr.q - ref.q).max() <= tol
    assert np.abs(tr.qd - ref.qd).max() <= tol
    # the recorded accelerations are MuJoCo's: eq. (1) at its states and inputs
    for k in range(0, K, 100):
        assert rel_err(tr.qdd[k], p.forward_dynamics(tr.q[k], tr.qd[k], tr.u[k])) <= RHS_TOL
    np.testing.assert_array_equal(tr.u, uff)
    if elastic == "qbmove":
        assert mujoco.get_mjcb_passive() is None  # the callback is restored after the trial


def test_substeps_integrate_the_same_ode_at_the_shorter_step(random_arm):
    rng = np.random.default_rng(7)
    p = _arm(rng, random_arm, 2, "qbmove", "equilibrium")
    K = 401
    uff = _input(p, K) - _input(p, 1)
    tr = MujocoArm(p, reference=np.zeros((K, 3, 1)), dt=DT, substeps=4).run(uff)
    fine = simulate(p, np.repeat(uff, 4, axis=0)[: 4 * (K - 1) + 1], dt=DT / 4)
    assert np.abs(tr.q - fine.q[::4]).max() <= 1e-12
    coarse = simulate(p, uff, dt=DT)
    assert np.abs(tr.q - coarse.q).max() > 1e-12  # the substeps are taken


@pytest.mark.parametrize("mode", ["model", "measured"])
def test_closed_loop_trials_agree(mode):
    p = ArmParams.paper(2)
    nominal = p.perturbed(np.random.default_rng(3), 0.2)
    C = np.array([[1.0, 0.4]])
    K = 1501
    t = np.arange(K) * DT
    yd = np.zeros((K, 3, 1))
    yd[:, 0, 0], yd[:, 1, 0], yd[:, 2, 0] = 0.5 * t**2, t, 1.0
    fb = paper_feedback((200.0, 40.0, 1.0), mode=mode)
    kw = dict(reference=yd, output=C, feedback=fb, nominal=nominal, noise=1e-3, seed=5)
    uff = _input(p, K)
    ours = SimulatedArm(p, dt=DT, **kw).run(uff)
    tr = MujocoArm(p, dt=DT, **kw).run(uff)
    assert tr.ok and ours.ok
    assert np.abs(ours.u_fb).max() > 0.1  # the feedback acts
    tol = _tolerance(p, uff, ours, **kw)  # the closed loop's own growth (module notes)
    assert tol < 1e-5
    assert np.abs(tr.q - ours.q).max() <= tol
    assert np.abs(tr.qd - ours.qd).max() <= tol
    assert np.abs(tr.u - ours.u).max() <= tol
    np.testing.assert_allclose(tr.q_measured - tr.q, ours.q_measured - ours.q, rtol=0, atol=1e-15)  # the same noise
    assert tr.velocities_measured == (mode == "model") and (tr.record.qd is None) == (mode == "measured")


@pytest.mark.parametrize("elastic", ["linear", "qbmove"])
def test_laboratory_trials_agree(elastic):
    """The testbed's effects on MuJoCo: the controller's in the compiled sample, friction in the callback."""
    p = ArmParams.paper(2, elastic=elastic)
    K = 1001
    t = np.arange(K) * DT
    yd = np.zeros((K, 3, 1))
    yd[:, 0, 0], yd[:, 1, 0], yd[:, 2, 0] = 0.5 * t**2, t, 1.0
    kw = dict(reference=yd, output=[1.0, 0.4], feedback=paper_feedback(mode="model"), noise=1e-3, seed=2)
    uff = _input(p, K)
    ours = SimulatedArm(p, dt=DT, lab="testbed", **kw).run(uff)
    tr = MujocoArm(p, dt=DT, lab="testbed", **kw).run(uff)
    assert tr.ok and ours.ok and ours.lab_state.shape == tr.lab_state.shape
    tol = _tolerance(p, uff, ours, lab="testbed", **kw)
    assert tol < 1e-5
    assert np.abs(tr.q - ours.q).max() <= tol and np.abs(tr.applied - ours.applied).max() <= tol
    assert tr.u_applied is not None and np.abs(tr.u - ours.u).max() <= tol  # the command, before the servo
    assert np.abs(tr.lab_state - ours.lab_state).max() <= tol
    np.testing.assert_array_equal(tr.q_measured, ours.q_measured)  # the same rounded, delayed readings
    # friction is in MuJoCo's trial: without it the arm moves differently
    free = MujocoArm(p, dt=DT, lab=Lab.testbed().without("friction"), **kw).run(uff)
    assert np.abs(free.q - tr.q).max() > 1e3 * tol


def test_model_mode_loop_holds_under_mujocos_own_accelerations():
    """u_fb = Gamma (E - Ups2 C qdd) with qdd from MuJoCo and Gamma = D^{-1} from the numpy dynamics."""
    p = ArmParams.paper(2)
    C = np.array([[1.0, 0.4]])
    K = 801
    t = np.arange(K) * DT
    yd = np.zeros((K, 3, 1))
    yd[:, 0, 0], yd[:, 1, 0], yd[:, 2, 0] = np.sin(t), np.cos(t), -np.sin(t)
    ups = (200.0, 40.0, 1.0)
    tr = MujocoArm(p, reference=yd, dt=DT, output=C, feedback=Feedback(gains=ups)).run(_input(p, K))
    assert tr.ok
    for k in range(0, K, 50):
        q, qd = tr.q[k], tr.qd[k]
        D = C @ np.linalg.solve(p.mass_matrix(q), p.S)
        E = ups[0] * (yd[k, 0] - C @ q) + ups[1] * (yd[k, 1] - C @ qd) + ups[2] * yd[k, 2]
        ufb = np.linalg.solve(D, E - ups[2] * (C @ tr.qdd[k]))
        assert abs(ufb[0] - tr.u_fb[k, 0]) <= 1e-8 * max(1.0, abs(ufb[0]))


def test_pickled_plant_continues_with_the_same_numbers():
    p = ArmParams.paper(2, elastic="qbmove")
    K = 301
    plant = MujocoArm(p, reference=np.zeros((K, 3, 1)), dt=DT, noise=1e-3, seed=1)
    copy = pickle.loads(pickle.dumps(plant))
    uff = _input(p, K) - _input(p, 1)
    a, b = plant.run(uff), copy.run(uff)
    np.testing.assert_array_equal(a.q_measured, b.q_measured)
    c = plant.continuation(a.u[-1], 0.2, q0=a.q[-1], qd0=a.qd[-1])
    d = simulate(p, np.repeat(a.u[-1:], c.steps, axis=0), dt=DT, q0=a.q[-1], qd0=a.qd[-1])
    assert c.ok and np.abs(c.q - d.q).max() <= 1e-12


# ------------------------------------------------------------------------------------ swing-up
@pytest.mark.slow
def test_default_swing_up_on_mujoco(tmp_path):
    """compliant-ilc swingup --engine mujoco: the default run converges and records the engine."""
    out = tmp_path / "run"
    summary = tmp_path / "summary.json"
    code = main(["swingup", "--engine", "mujoco", "--out", str(out), "--no-plots", "--quiet", "--json", str(summary)])
    d = json.loads(summary.read_text())
    assert code == 0 and d["swung_up"]
    assert d["config"]["engine"] == "mujoco"
    assert d["rms"][-1] <= 1e-3
    assert any(x.startswith("Engine: MuJoCo") for x in d["diagnostics"])
    m = mujoco.MjModel.from_xml_path(str(out / "arm.xml"))
    np.testing.assert_array_equal(m.body_mass[1:], ArmParams.paper(2).masses)


def test_swing_up_engines_learn_the_same_numbers(monkeypatch):
    kw = dict(iterations=2, tf=1.0, settle=0.5, method="paper")
    a = swing_up(2, engine="ours", **kw)
    calls = []
    continuation = MujocoArm.continuation
    monkeypatch.setattr(MujocoArm, "continuation", lambda self, *x, **y: calls.append(1) or continuation(self, *x, **y))
    b = swing_up(2, engine="mujoco", **kw)
    assert a.config["engine"] == "ours" and b.config["engine"] == "mujoco"
    assert calls == [1] and b.continuation.ok  # the settle check ran in MuJoCo too
    np.testing.assert_allclose(b.rms, a.rms, rtol=1e-6)
    assert abs(b.settle_error - a.settle_error) <= 1e-9


def test_interrupted_mujoco_run_resumes_to_the_same_numbers(tmp_path):
    from compliant_ilc import LearningInterrupted, resume_learning
    from compliant_ilc.ilc.store import RunDirectory

    kw = dict(output=[1.0, 0.5], noise=0.005, tf=1.0, iterations=3, settle=0.5, engine="mujoco")
    ref = swing_up(2, **kw)

    def stop(j, J, rms):
        if j == 2:
            raise KeyboardInterrupt

    with RunDirectory(tmp_path / "run") as rd:
        with pytest.raises(LearningInterrupted):
            swing_up(2, on_trial=rd.checkpoint, progress=stop, **kw)
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        run = rd.load()
        assert isinstance(run.plant, MujocoArm)
        res = resume_learning(run)
    np.testing.assert_allclose(res.rms, ref.rms, rtol=0, atol=1e-12)
    assert res.config["engine"] == "mujoco"


# ------------------------------------------------------------------------------------ bad input
def test_bad_engine_input(monkeypatch, tmp_path, capsys):
    with pytest.raises(ValueError, match="engine must be one of"):
        swing_up(2, engine="bullet")
    with pytest.raises(ValueError, match=r"masses\[1\]"):
        swing_up(ArmParams.paper(2, masses=[0.5, 1e-16]), engine="mujoco")
    with pytest.raises(ValueError, match="substeps"):
        MujocoArm(ArmParams.paper(2), reference=np.zeros((3, 3, 1)), substeps=0)
    assert main(["swingup", "--engine", "bullet", "--out", str(tmp_path / "a")]) == 2
    assert "--engine" in capsys.readouterr().err
    assert main(["swingup", "--engine", "mujoco", "--payload", "1e-16", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--engine mujoco: masses[1] = 1e-16 kg" in err[0]
    # MuJoCo not installed: one line naming the engine and the extra, before any work
    import sys

    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ValueError, match=r"engine='mujoco' needs MuJoCo.*\.\[mujoco\]"):
        swing_up(2, engine="mujoco")
    with pytest.raises(ImportError, match="pip install"):
        MujocoArm(ArmParams.paper(2), reference=np.zeros((3, 3, 1)))
    assert main(["swingup", "--engine", "mujoco", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    hint = "--engine mujoco needs MuJoCo, which is not installed: pip install -e '.[mujoco]'"
    assert err == [f"compliant-ilc: error: {hint}"]
    assert not (tmp_path / "c").exists()
