"""Simulator benchmark: the compiled closed-loop trial against other ways to compute it.

Run ``python benchmarks/bench_simulator.py`` (``--quick`` for a fast smoke run). It prints one
table; every time is the best of several repeats, measured after a warm-up call that compiles
(or loads from numba's cache) everything involved.

Cases
-----
1. ``simulate``: a 5 s, 1 kHz RK4 closed-loop trial of the 2-DoF paper arm
   (``ArmParams.paper(2)``, output y = q1 + 0.5 q2, ``Feedback()`` with Gamma = D^{-1},
   reference ``MinimumJerk(tf=5)``, feedforward = the upright equilibrium torque shaped by the
   minimum-jerk profile), through the public :func:`compliant_ilc.simulate`.
2. A hand-written numba loop for that one case only (closed-form 2 x 2 inverse, scalar
   variables, no generality): the "hand-written compiled code" yardstick.
3. A plain Python/numpy loop of the same computation, built on the reference dynamics of
   :mod:`compliant_ilc.model.dynamics`; it is timed on fewer steps and extrapolated.
4. A batch of 50 such trials (perturbed plants, nominal = base arm) through
   ``simulate_batch`` against 50 sequential ``simulate`` calls.
5. Cost per step against the number of links, n = 2, 5, 10, 20 (``ArmParams.paper(n)``,
   open loop and closed loop).
6. MuJoCo's ``mj_step`` (RK4, same dt) on the same chains (the library's MJCF,
   ``ArmParams.to_mjcf``), when ``mujoco`` is importable.
7. The trial of case 1 as the learning loop runs it, on each engine: the prepared plants
   ``SimulatedArm.run`` and ``MujocoArm.run`` (MuJoCo integrates, the library's compiled
   controller computes the feedback at every sample), when ``mujoco`` is importable.
"""

from __future__ import annotations

import argparse
import datetime
import math
import time

import _figures
import numba as nb
import numpy as np

from compliant_ilc import ArmParams, Feedback, MinimumJerk, simulate, simulate_batch
from compliant_ilc.model import dynamics as dyn

DT = 1e-3
TF = 5.0
WEIGHTS = (1.0, 0.5)


# ---------------------------------------------------------------------------------------------
# the scenario


def scenario(tf=TF):
    """The 2-DoF case: arm, feedforward (K, 1), reference, feedback, output weights."""
    p = ArmParams.paper(2)
    ref = MinimumJerk(tf=tf)
    K = int(round(tf / DT)) + 1
    t = np.arange(K) * DT
    shape = ref(t, 0)[:, 0, 0] / np.pi  # minimum-jerk profile from 0 to 1
    uff = (p.equilibrium_input()[0] * shape)[:, None]
    return p, uff, ref, Feedback(), WEIGHTS


# ---------------------------------------------------------------------------------------------
# 2. the hand-written yardstick: 2 links, joint 1 torque-driven, linear springs, Gamma = D^{-1}


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _accel2(q1, q2, w1, w2, u, h00, h01, h11, g1, g2, F1, F2, K1, K2):
    """(qdd1, qdd2, Minv11, Minv21) of the 2-link arm, closed form."""
    c2 = math.cos(q2)
    s2 = math.sin(q2)
    M11 = h00 + h11 + 2.0 * h01 * c2
    M12 = h11 + h01 * c2
    M22 = h11
    W2 = w1 + w2  # absolute angular velocity of link 2
    cor1 = -h01 * s2 * W2 * W2
    cor2 = h01 * s2 * w1 * w1
    G1 = g1 * math.sin(q1)
    G2 = g2 * math.sin(q1 + q2)
    N2 = cor2 + G2 + F2 * w2 + K2 * q2
    N1 = cor1 + cor2 + G1 + G2 + F1 * w1 + K1 * q1
    idet = 1.0 / (M11 * M22 - M12 * M12)
    i11 = M22 * idet
    i12 = -M12 * idet
    i22 = M11 * idet
    f1 = u - N1
    f2 = -N2
    return i11 * f1 + i12 * f2, i12 * f1 + i22 * f2, i11, i12


@nb.njit(cache=True, nogil=True, error_model="numpy")
def handwritten_2dof(
    h00, h01, h11, g1, g2, F1, F2, K1, K2, c1, c2, ups0, ups1, ups2, dt, uff, yd, Q, QD, QDD, Y, U, UFB
):
    """The closed-loop trial of case 1 for this arm only; fills the outputs like ``run_trial``."""
    q1 = 0.0
    q2 = 0.0
    w1 = 0.0
    w2 = 0.0
    K = uff.shape[0]
    for k in range(K):
        a1, a2, i11, i21 = _accel2(q1, q2, w1, w2, uff[k], h00, h01, h11, g1, g2, F1, F2, K1, K2)
        y = c1 * q1 + c2 * q2
        yv = c1 * w1 + c2 * w2
        D = c1 * i11 + c2 * i21  # C M^{-1} S
        G = 1.0 / D
        E = ups0 * (yd[k, 0] - y) + ups1 * (yd[k, 1] - yv) + ups2 * yd[k, 2]
        # implicit feedback: ufb = G (E - ups2 (C a0 + D ufb))
        ufb = G * (E - ups2 * (c1 * a1 + c2 * a2)) / (1.0 + G * ups2 * D)
        u = uff[k] + ufb
        a1 += i11 * ufb
        a2 += i21 * ufb
        Q[k, 0] = q1
        Q[k, 1] = q2
        QD[k, 0] = w1
        QD[k, 1] = w2
        QDD[k, 0] = a1
        QDD[k, 1] = a2
        Y[k, 0] = y
        Y[k, 1] = yv
        Y[k, 2] = c1 * a1 + c2 * a2
        U[k] = u
        UFB[k] = ufb
        if k == K - 1:
            break
        h = 0.5 * dt
        p1 = q1 + h * w1
        p2 = q2 + h * w2
        v21 = w1 + h * a1
        v22 = w2 + h * a2
        b1, b2, _, _ = _accel2(p1, p2, v21, v22, u, h00, h01, h11, g1, g2, F1, F2, K1, K2)
        p1 = q1 + h * v21
        p2 = q2 + h * v22
        v31 = w1 + h * b1
        v32 = w2 + h * b2
        d1, d2, _, _ = _accel2(p1, p2, v31, v32, u, h00, h01, h11, g1, g2, F1, F2, K1, K2)
        p1 = q1 + dt * v31
        p2 = q2 + dt * v32
        v41 = w1 + dt * d1
        v42 = w2 + dt * d2
        e1, e2, _, _ = _accel2(p1, p2, v41, v42, u, h00, h01, h11, g1, g2, F1, F2, K1, K2)
        q1 += dt / 6.0 * (w1 + 2.0 * v21 + 2.0 * v31 + v41)
        q2 += dt / 6.0 * (w2 + 2.0 * v22 + 2.0 * v32 + v42)
        w1 += dt / 6.0 * (a1 + 2.0 * b1 + 2.0 * d1 + e1)
        w2 += dt / 6.0 * (a2 + 2.0 * b2 + 2.0 * d2 + e2)


def run_handwritten(p, uff, ref, fb, weights):
    K = uff.shape[0]
    yd = np.ascontiguousarray(ref(np.arange(K) * DT, 2)[:, :, 0])
    h = p.inertia_coefficients
    gmu = p.gravity * p.gravity_coefficients
    Q, QD, QDD = np.zeros((K, 2)), np.zeros((K, 2)), np.zeros((K, 2))
    Y, U, UFB = np.zeros((K, 3)), np.zeros(K), np.zeros(K)
    handwritten_2dof(
        h[0, 0],
        h[0, 1],
        h[1, 1],
        gmu[0],
        gmu[1],
        p.damping[0],
        p.damping[1],
        p.stiffness[0],
        p.stiffness[1],
        weights[0],
        weights[1],
        *fb.gains,
        DT,
        np.ascontiguousarray(uff[:, 0]),
        yd,
        Q,
        QD,
        QDD,
        Y,
        U,
        UFB,
    )
    return Q, U


# ---------------------------------------------------------------------------------------------
# 3. plain Python/numpy on the reference dynamics


def run_python(p, uff, ref, fb, weights, steps):
    """The same closed loop for the first ``steps`` samples, one numpy call at a time."""
    C = np.asarray(weights, dtype=float)[None, :]
    S = p.S
    ups0, ups1, ups2 = fb.gains
    yd = ref(np.arange(steps) * DT, 2)
    q = np.zeros(p.n)
    qd = np.zeros(p.n)
    Q = np.zeros((steps, p.n))
    U = np.zeros(steps)
    f = lambda q, qd, u: dyn.forward_dynamics(p, q, qd, u)  # noqa: E731
    for k in range(steps):
        M = dyn.mass_matrix(p, q)
        Minv_S = np.linalg.solve(M, S)
        D = C @ Minv_S
        G = np.linalg.inv(D)
        a0 = f(q, qd, uff[k])
        E = ups0 * (yd[k, 0] - C @ q) + ups1 * (yd[k, 1] - C @ qd) + ups2 * yd[k, 2]
        ufb = np.linalg.solve(np.eye(p.m) + ups2 * G @ D, G @ (E - ups2 * (C @ a0)))
        u = uff[k] + ufb
        Q[k] = q
        U[k] = u[0]
        k1v = f(q, qd, u)
        k2q, k2v = qd + 0.5 * DT * k1v, f(q + 0.5 * DT * qd, qd + 0.5 * DT * k1v, u)
        k3q, k3v = qd + 0.5 * DT * k2v, f(q + 0.5 * DT * k2q, qd + 0.5 * DT * k2v, u)
        k4q, k4v = qd + DT * k3v, f(q + DT * k3q, qd + DT * k3v, u)
        q = q + DT / 6.0 * (qd + 2.0 * k2q + 2.0 * k3q + k4q)
        qd = qd + DT / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return Q, U


# ---------------------------------------------------------------------------------------------
# 6. MuJoCo


def mujoco_step_times(mujoco, n, steps, repeats):
    """Seconds per step of mj_step from Python, and of mujoco.rollout (one C loop), or None."""
    p = ArmParams.paper(n)
    model = mujoco.MjModel.from_xml_string(p.to_mjcf(dt=DT))
    data = mujoco.MjData(model)
    q0 = np.full(n, 0.3)

    def python_loop():
        mujoco.mj_resetData(model, data)
        data.qpos[:] = q0
        for _ in range(steps):
            mujoco.mj_step(model, data)

    per_py = best_time(python_loop, repeats) / steps
    per_roll = None
    try:
        from mujoco import rollout

        mujoco.mj_resetData(model, data)
        data.qpos[:] = q0
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state = np.empty(mujoco.mj_stateSize(model, spec))
        mujoco.mj_getState(model, data, state, spec)
        run = lambda: rollout.rollout(model, data, state[None, :], nstep=steps)  # noqa: E731
        per_roll = best_time(run, repeats) / steps
    except Exception:  # rollout is optional (older MuJoCo)
        pass
    return per_py, per_roll


# ---------------------------------------------------------------------------------------------
# timing and reporting


def kernel_only(p, uff, ref, fb, w):
    """A callable running just the compiled trial of case 1 (no Python-side preparation), or None."""
    try:
        from compliant_ilc.model.kernels import pack
        from compliant_ilc.simulate import kernels as k
        from compliant_ilc.simulate.trial import kernel_arguments, law_model, trial_setup
    except ImportError:
        return None
    K, n, m = uff.shape[0], p.n, p.m
    setup = trial_setup(p, K, dt=DT, output=w, reference=ref, feedback=fb, q0=None, qd0=None, qmax=100.0, qdmax=1000.0)
    uff = np.ascontiguousarray(uff.reshape(K, m))
    args = kernel_arguments(pack(p), pack(law_model(fb, p)), setup, uff, np.zeros((K, n)), np.zeros((K, m)))
    return lambda: k.run_trial(*args)


def batch_kernel_only(plants, nominal, uff, ref, fb, w):
    """A callable running just the compiled batch of case 4 (``run_batch``), or None."""
    try:
        from compliant_ilc.model.kernels import pack_batch
        from compliant_ilc.simulate import kernels as k
        from compliant_ilc.simulate._groups import trial_inputs
        from compliant_ilc.simulate.trial import _outputs, trial_setup

        B = len(plants)
        K, n, m = uff.shape[0], plants[0].n, plants[0].m
        setup = trial_setup(
            plants[0], K, dt=DT, output=w, reference=ref, feedback=fb, q0=None, qd0=None, qmax=100.0, qdmax=1000.0
        )
        each = lambda a: np.ascontiguousarray(np.broadcast_to(a, (B,) + a.shape))  # noqa: E731
        inputs = trial_inputs(
            each(setup.q0),
            each(setup.qd0),
            each(setup.z0),
            np.zeros((B, 0)),
            each(np.reshape(uff, (K, m))),
            setup.yd,
            np.zeros((B, K, n)),
            np.zeros((B, K, m)),
            setup.qmax,
            setup.qdmax,
        )
        args = (
            pack_batch(plants),
            pack_batch([nominal] * B),
            setup.law,
            setup.lab_params,
            setup.dt,
            inputs,
            _outputs((B,), K, n, m),
            np.zeros(B, dtype=np.int64),
            np.zeros(B, dtype=np.int64),
        )
        run = lambda: k.run_batch(*args)  # noqa: E731
        run()
        return run
    except Exception:  # private helpers changed: skip this line of the table
        return None


def engine_table(p, uff, ref, fb, w, trial, repeats):
    """Case 7: one trial of case 1 through the prepared plant of each engine."""
    from compliant_ilc.simulate import SimulatedArm

    try:
        import mujoco

        from compliant_ilc.simulate.mujoco_plant import MujocoArm
    except ImportError:
        print("7 engines: mujoco not importable, skipped\n")
        return None
    K = uff.shape[0]
    yd = ref(np.arange(K) * DT, 2)
    kw = dict(reference=yd, dt=DT, output=w, feedback=fb)
    ours, mj = SimulatedArm(p, **kw), MujocoArm(p, **kw)
    t_ours = best_time(lambda: ours.run(uff), repeats)
    t_mj = best_time(lambda: mj.run(uff), max(1, repeats // 2))
    dq = float(np.max(np.abs(mj.run(uff).q - trial.q)))
    steps = K - 1
    print(f"7 the trial of case 1 on each engine of the learning loop (MuJoCo {mujoco.__version__}, RK4, dt = {DT:g}):")
    print(f"  SimulatedArm.run (engine 'ours')   {fmt_ms(t_ours)} {t_ours / steps * 1e9:8.0f} ns per step")
    print(
        f"  MujocoArm.run (engine 'mujoco')    {fmt_ms(t_mj)} {t_mj / steps * 1e9:8.0f} ns per step  "
        f"max |dq| vs 1: {dq:.1e} rad"
    )
    print(f"  MujocoArm / SimulatedArm = {t_mj / t_ours:.0f}x (a Python loop over the samples: controller, MuJoCo)\n")
    return t_ours, t_mj


def best_time(fn, repeats):
    fn()  # warm-up: compiles or loads the cache
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def machine():
    m = _figures.machine()
    return (
        f"machine: {m['cores']} logical CPUs ({m['usable']} usable), {m['cpu']}; {m['system']}\n"
        f"python {m['python']}, numpy {m['numpy']}, numba {m['numba']} ({nb.get_num_threads()} threads)"
    )


def fmt_ms(sec):
    return f"{sec * 1e3:10.3f} ms"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="short trials and few repeats (smoke run)")
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats per case (best is kept)")
    _figures.add_option(ap)
    args = ap.parse_args(argv)
    quick = args.quick
    repeats = args.repeats or (2 if quick else 7)
    tf = 0.5 if quick else TF
    py_steps = 50 if quick else 500
    batch = 8 if quick else 50
    ns = (2, 5) if quick else (2, 5, 10, 20)

    print(f"compliant-ilc simulator benchmark ({datetime.date.today().isoformat()}{', --quick' if quick else ''})")
    print(machine())
    p, uff, ref, fb, w = scenario(tf)
    K = uff.shape[0]
    steps = K - 1
    print(
        f"scenario: 2-DoF paper arm, y = q1 + 0.5 q2, Feedback() (gains {fb.gains}, Gamma = D^-1), "
        f"MinimumJerk(tf={tf:g}), dt = {DT:g} s, {steps} RK4 steps; best of {repeats}\n"
    )

    rows = []

    def row(name, sec, per_step, note=""):
        rows.append((name, sec, per_step, note))

    # 1. the library
    run_lib = lambda: simulate(p, uff, output=w, reference=ref, feedback=fb)  # noqa: E731
    t_lib = best_time(run_lib, repeats)
    trial = run_lib()
    assert trial.ok, trial.message
    # 2. hand-written
    t_hand = best_time(lambda: run_handwritten(p, uff, ref, fb, w), repeats)
    Qh, Uh = run_handwritten(p, uff, ref, fb, w)
    dq_hand = float(np.max(np.abs(Qh - trial.q)))
    # 3. Python
    t_py_part = best_time(lambda: run_python(p, uff, ref, fb, w, py_steps), max(1, repeats // 3))
    Qp, _ = run_python(p, uff, ref, fb, w, py_steps)
    dq_py = float(np.max(np.abs(Qp - trial.q[:py_steps])))
    t_py = t_py_part * steps / py_steps

    row("1 simulate (library, one trial)", t_lib, t_lib / steps)
    run_kernel = kernel_only(p, uff, ref, fb, w)
    t_kernel = best_time(run_kernel, repeats) if run_kernel is not None else None
    if t_kernel is not None:
        row(
            "  1b its compiled loop alone (run_trial)",
            t_kernel,
            t_kernel / steps,
            "without simulate's Python-side preparation",
        )
    row("2 hand-written numba, 2-DoF only", t_hand, t_hand / steps, f"max |dq| vs 1: {dq_hand:.1e} rad")
    row(
        "3 plain Python/numpy loop",
        t_py,
        t_py / steps,
        f"timed {py_steps} steps, extrapolated; max |dq|: {dq_py:.1e} rad",
    )
    print(f"{'case':40s} {'time':>13s} {'per step':>11s}  note")
    for name, sec, per, note in rows:
        print(f"{name:40s} {fmt_ms(sec)} {per * 1e9:8.0f} ns  {note}")
    ratios = f"  simulate / hand-written = {t_lib / t_hand:.2f}x"
    if t_kernel is not None:
        ratios += f", run_trial / hand-written = {t_kernel / t_hand:.2f}x"
    print(ratios + f";  Python / simulate = {t_py / t_lib:.0f}x\n")

    # 7. the engines of the learning loop
    engines = engine_table(p, uff, ref, fb, w, trial, repeats)
    trial_name = f"one {tf:g} s, {1 / DT:.0f} Hz closed-loop trial, 2-DoF (`simulate`)"
    figs = [
        _figures.figure(trial_name, t_lib, "hand-written numba loop for this case only", t_hand),
        _figures.figure(trial_name, t_lib, "plain Python/numpy loop", t_py),
    ]
    if engines is not None:
        figs.append(_figures.figure('the same trial on MuJoCo (`engine="mujoco"`)', engines[1], "ours", engines[0]))
    _figures.write(args.json, "bench_simulator.py", figs)

    # 4. batch
    rng = np.random.default_rng(0)
    plants = [p.perturbed(rng, 0.1) for _ in range(batch)]
    kw = dict(output=w, reference=ref, feedback=fb, nominal=p)
    run_seq = lambda: [simulate(q, uff, **kw) for q in plants]  # noqa: E731
    run_bat = lambda: simulate_batch(
        plants,
        uff,
        output=w,
        reference=ref,
        feedback=fb,  # noqa: E731
        nominals=[p] * batch,
    )
    threads = nb.get_num_threads()
    t_seq = best_time(run_seq, max(1, repeats // 2))
    t_bat = best_time(run_bat, max(1, repeats // 2))
    c0, w0 = time.process_time(), time.perf_counter()
    run_bat()
    busy = (time.process_time() - c0) / (time.perf_counter() - w0)
    nb.set_num_threads(1)
    try:
        t_bat1 = best_time(run_bat, max(1, repeats // 2))
    finally:
        nb.set_num_threads(threads)
    print(f"4 batch of {batch} perturbed plants (nominal = paper arm), {threads} threads (numba.get_num_threads()):")
    print(f"  {batch} x simulate, sequential      {fmt_ms(t_seq)}  ({t_seq / batch * 1e3:.3f} ms per trial)")
    print(f"  simulate_batch, 1 thread         {fmt_ms(t_bat1)}")
    print(f"  simulate_batch, {threads} threads        {fmt_ms(t_bat)}  ({t_bat / batch * 1e3:.3f} ms per trial)")
    print(
        f"  speed-up {t_seq / t_bat:.2f}x over the loop, {t_bat1 / t_bat:.2f}x over 1 thread; CPU time / wall "
        f"time during the batch {busy:.2f} (cores kept busy)"
    )
    run_bk = batch_kernel_only(plants, p, uff, ref, fb, w)
    if run_bk is not None:
        t_bk = best_time(run_bk, max(1, repeats // 2))
        nb.set_num_threads(1)
        try:
            t_bk1 = best_time(run_bk, max(1, repeats // 2))
        finally:
            nb.set_num_threads(threads)
        print(
            f"  its compiled part alone (run_batch): {t_bk1 * 1e3:.3f} ms on 1 thread, {t_bk * 1e3:.3f} ms on "
            f"{threads} ({t_bk1 / t_bk:.2f}x); the rest of simulate_batch is Python-side preparation"
        )
    print()

    # 5. scaling in n, and 6. MuJoCo
    try:
        import mujoco
    except ImportError:
        mujoco = None
    sc_steps = int(round(tf / DT))
    print(
        f"5 cost per step against n ({sc_steps} steps; open loop from q = 0.3 rad at every joint; "
        f"closed loop with output q1 + 0.5 (q2 + ... + qn) and Feedback()):"
    )
    head = f"  {'n':>3s} {'open loop':>12s} {'ratio':>7s} {'closed loop':>12s} {'ratio':>7s} {'n^2/4':>7s}"
    if mujoco is not None:
        head += f" {'mj_step (py)':>13s} {'mj rollout':>11s}"
    print(head)
    base_open = base_closed = None
    for n in ns:
        pn = ArmParams.paper(n)
        u0 = np.zeros((sc_steps + 1, 1))
        q0 = np.full(n, 0.3)
        t_open = best_time(lambda: simulate(pn, u0, q0=q0), repeats) / sc_steps
        wn = [1.0] + [0.5] * (n - 1)
        closed = lambda: simulate(pn, u0, output=wn, reference=MinimumJerk(tf=tf), feedback=fb)  # noqa: E731
        tr = closed()
        t_closed = best_time(closed, repeats) / max(tr.steps - 1, 1)
        base_open = base_open or t_open
        base_closed = base_closed or t_closed
        line = (
            f"  {n:3d} {t_open * 1e9:9.0f} ns {t_open / base_open:7.2f} {t_closed * 1e9:9.0f} ns "
            f"{t_closed / base_closed:7.2f} {n * n / 4:7.1f}"
        )
        if not tr.ok:
            line += f"  (closed loop stopped after {tr.steps} samples: {tr.status})"
        if mujoco is not None:
            mj_py, mj_roll = mujoco_step_times(mujoco, n, sc_steps, repeats)
            line += f" {mj_py * 1e9:10.0f} ns"
            line += f" {mj_roll * 1e9:8.0f} ns" if mj_roll is not None else f" {'n/a':>11s}"
        print(line)
    if mujoco is not None:
        print(
            f"  (MuJoCo {mujoco.__version__}: RK4 integrator, dt = {DT:g} s, open loop; 'py' calls mj_step "
            "from Python once per step, 'rollout' runs the steps in one C call)"
        )
    else:
        print("  (mujoco not importable: case 6 skipped)")


if __name__ == "__main__":
    main()
