"""Time a whole learning run: ``swing_up`` against a hand-written compiled loop doing the same work.

The run is the README's main job on the 2-DoF paper arm: output y = q1 + 0.5 q2, t_f = 5 s at
1 kHz, 15 iterations of the paper's law (Theorem 2 gains, Table I's Ups), each trial an RK4
closed-loop simulation with the implicit feedback of eq. 7, each update Gamma_ff = (1 - eps)
D^{-1}(x_j) / Ups_2 along the recorded trial.

The yardstick is a single numba function written for this one case only (2x2 mass matrix
inverted in closed form, scalar input, no generality, no checks, no records but what the
update needs). A plain Python/numpy loop of the same computation (the reference dynamics of
:mod:`compliant_ilc.model.dynamics`) is timed on one trial and scaled to the run.

Where the library's time goes: the run's trials are run again alone, one after the other, by
the plant the run calls (``SimulatedArm.run``), with their records kept and dropped (taken in
turns); the rest of the run is its set-up, its updates, the Python around the trials, and the
trials' slowdown between the updates.

Run: ``python benchmarks/bench_learning.py`` (``--quick`` for fewer repeats). Not a test.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import _figures
import numba as nb
import numpy as np

import compliant_ilc as ci
from compliant_ilc.model import dynamics


# ----------------------------------------------------------------------------- hand-written loop
@nb.njit(cache=True, fastmath=False)
def _acc2(q1, q2, w1, w2, u, h11, h12, h22, g1, g2, f1, f2, k1, k2):
    """qdd of the 2-link arm with torque u at joint 1 (closed form), plus M^{-1} S."""
    c2 = math.cos(q2)
    s2 = math.sin(q2)
    # M = T^T H T with H = [[h11, h12 c], [h12 c, h22]]
    m11 = h11 + 2.0 * h12 * c2 + h22
    m12 = h12 * c2 + h22
    m22 = h22
    p1 = q1
    p2 = q1 + q2
    om1 = w1
    om2 = w1 + w2
    # absolute-coordinate Coriolis: c1 = h12 sin(p1 - p2) om2^2, c2 = h12 sin(p2 - p1) om1^2
    ca1 = -h12 * s2 * om2 * om2
    ca2 = h12 * s2 * om1 * om1
    ga1 = g1 * math.sin(p1)
    ga2 = g2 * math.sin(p2)
    n1 = ca1 + ga1 + ca2 + ga2 + f1 * w1 + k1 * q1
    n2 = ca2 + ga2 + f2 * w2 + k2 * q2
    det = m11 * m22 - m12 * m12
    i11 = m22 / det
    i12 = -m12 / det
    i22 = m11 / det
    a1 = i11 * (u - n1) + i12 * (-n2)
    a2 = i12 * (u - n1) + i22 * (-n2)
    return a1, a2, i11, i12


@nb.njit(cache=True)
def handwritten_learning(uff, yd, c1, c2, dt, J, ups, upsf, eps, h11, h12, h22, g1, g2, f1, f2, k1, k2, rms_out):
    """15 trials + updates of the paper's law for the 2-DoF arm, written for this case only."""
    K = uff.shape[0]
    u_ff = uff.copy()
    u_app = np.empty(K)
    qs1 = np.empty(K)
    qs2 = np.empty(K)
    ys = np.empty((K, 3))
    for j in range(J):
        q1 = 0.0
        q2 = 0.0
        w1 = 0.0
        w2 = 0.0
        acc = 0.0
        n_track = 0
        for k in range(K):
            a1, a2, i11, i12 = _acc2(q1, q2, w1, w2, 0.0, h11, h12, h22, g1, g2, f1, f2, k1, k2)
            D = c1 * i11 + c2 * i12
            b = c1 * a1 + c2 * a2
            y = c1 * q1 + c2 * q2
            yv = c1 * w1 + c2 * w2
            E = ups[0] * (yd[k, 0] - y) + ups[1] * (yd[k, 1] - yv) + ups[2] * yd[k, 2]
            G = 1.0 / D
            # (1 + G ups2 D) ufb = G (E - ups2 (b + D uff))
            ufb = G * (E - ups[2] * (b + D * u_ff[k])) / (1.0 + G * ups[2] * D)
            u = u_ff[k] + ufb
            u_app[k] = u
            qs1[k] = q1
            qs2[k] = q2
            ys[k, 0] = y
            ys[k, 1] = yv
            ys[k, 2] = b + D * u
            if k * dt <= 5.0 + 1e-12:
                acc += (yd[k, 0] - y) ** 2
                n_track += 1
            if k == K - 1:
                break
            # RK4 with u held
            k1q1, k1q2 = w1, w2
            k1w1, k1w2, _, _ = _acc2(q1, q2, w1, w2, u, h11, h12, h22, g1, g2, f1, f2, k1, k2)
            k2q1, k2q2 = w1 + 0.5 * dt * k1w1, w2 + 0.5 * dt * k1w2
            k2w1, k2w2, _, _ = _acc2(
                q1 + 0.5 * dt * k1q1, q2 + 0.5 * dt * k1q2, k2q1, k2q2, u, h11, h12, h22, g1, g2, f1, f2, k1, k2
            )
            k3q1, k3q2 = w1 + 0.5 * dt * k2w1, w2 + 0.5 * dt * k2w2
            k3w1, k3w2, _, _ = _acc2(
                q1 + 0.5 * dt * k2q1, q2 + 0.5 * dt * k2q2, k3q1, k3q2, u, h11, h12, h22, g1, g2, f1, f2, k1, k2
            )
            k4q1, k4q2 = w1 + dt * k3w1, w2 + dt * k3w2
            k4w1, k4w2, _, _ = _acc2(
                q1 + dt * k3q1, q2 + dt * k3q2, k4q1, k4q2, u, h11, h12, h22, g1, g2, f1, f2, k1, k2
            )
            q1 += dt / 6.0 * (k1q1 + 2 * k2q1 + 2 * k3q1 + k4q1)
            q2 += dt / 6.0 * (k1q2 + 2 * k2q2 + 2 * k3q2 + k4q2)
            w1 += dt / 6.0 * (k1w1 + 2 * k2w1 + 2 * k3w1 + k4w1)
            w2 += dt / 6.0 * (k1w2 + 2 * k2w2 + 2 * k3w2 + k4w2)
        rms_out[j] = math.sqrt(acc / n_track)
        # update: u_ff <- u + (1 - eps) D^{-1}(x_j) / upsf2 * e_j
        for k in range(K):
            _, _, i11, i12 = _acc2(qs1[k], qs2[k], 0.0, 0.0, 0.0, h11, h12, h22, g1, g2, f1, f2, k1, k2)
            D = c1 * i11 + c2 * i12
            e = upsf[0] * (yd[k, 0] - ys[k, 0]) + upsf[1] * (yd[k, 1] - ys[k, 1]) + upsf[2] * (yd[k, 2] - ys[k, 2])
            u_ff[k] = u_app[k] + (1.0 - eps) / (D * upsf[2]) * e
    return u_ff


# ----------------------------------------------------------------------------- plain python
def python_trial(arm, C, yd, uff, dt, ups):
    """One trial of the same computation with the numpy reference dynamics (no compilation)."""
    K = uff.shape[0]
    q = np.zeros(arm.n)
    qd = np.zeros(arm.n)
    S = arm.S
    for k in range(K):
        M = dynamics.mass_matrix(arm, q)
        N = dynamics.bias(arm, q, qd)
        Minv_S = np.linalg.solve(M, S)
        a0 = np.linalg.solve(M, -N)
        D = float((C @ Minv_S)[0, 0])
        b = float((C @ a0)[0])
        E = ups[0] * (yd[k, 0, 0] - (C @ q)[0]) + ups[1] * (yd[k, 1, 0] - (C @ qd)[0]) + ups[2] * yd[k, 2, 0]
        G = 1.0 / D
        ufb = float(G * (E - ups[2] * (b + D * uff[k, 0])) / (1.0 + G * ups[2] * D))
        u = np.array([uff[k, 0] + ufb])

        def f(qq, vv, u=u):
            return vv, dynamics.forward_dynamics(arm, qq, vv, u)

        k1 = f(q, qd)
        k2 = f(q + 0.5 * dt * k1[0], qd + 0.5 * dt * k1[1])
        k3 = f(q + 0.5 * dt * k2[0], qd + 0.5 * dt * k2[1])
        k4 = f(q + dt * k3[0], qd + dt * k3[1])
        q = q + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        qd = qd + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return q


def trials_alone(res, J, repeats):
    """Best times of the run's ``J`` trials on the run's kind of plant: records dropped, records kept.

    The trials are the learning run's own feedforwards (``res.trials``), run by a
    :class:`~compliant_ilc.SimulatedArm` with the run's reference and feedback, the object the
    learning run calls; the two ways are taken in turns. With the records dropped, each trial's
    arrays are freed before the next trial allocates its own, which then come from memory already
    mapped and in cache; kept, every trial's arrays are new memory (the operating system maps and
    zeroes each page on its first write), as in the learning run, which keeps its trials.
    """
    uffs = [np.ascontiguousarray(tr.u - tr.u_fb) for tr in res.trials[:J]]
    plant = ci.SimulatedArm(res.plant, reference=res.yd, dt=res.t[1] - res.t[0], output=res.C[0], feedback=res.feedback)
    # u - u_fb is the feedforward to its last bit or so: the same trial to round-off
    if np.max(np.abs(plant.run(uffs[-1]).y - res.trials[J - 1].y)) > 1e-9:
        raise SystemExit("the plant does not repeat the run's last trial: the breakdown would time other trials")

    def dropped():
        for u in uffs:
            plant.run(u)

    def kept():
        return [plant.run(u) for u in uffs]

    dropped()
    return best_of_pair(dropped, kept, repeats)[:2]


def best_of_pair(fn_a, fn_b, repeats):
    """Best times of ``fn_a`` and ``fn_b`` run in turns (a, b, a, b, ...), and ``fn_a``'s last result.

    Taking them in turns puts both under the same conditions of a shared machine, whose speed
    drifts between runs of a few seconds.
    """
    ta, tb = [], []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn_a()
        ta.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        fn_b()
        tb.append(time.perf_counter() - t0)
    return min(ta), min(tb), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    _figures.add_option(ap)
    args = ap.parse_args(argv)
    reps = 2 if args.quick else 9
    arm = ci.ArmParams.paper(2)
    w = (1.0, 0.5)
    C = ci.output_matrix(arm, w)
    dt, tf, J = 1e-3, 5.0, 15
    ref = ci.MinimumJerk(tf=tf, y_f=tuple(C @ arm.upright()))
    t = ci.time_grid(tf, dt)
    yd = ref(t, 2)
    ups, upsf, eps = (200.0, 40.0, 1.0), (50.0, 5.0, 1.0), 0.9

    def lib():
        return ci.swing_up(arm, output=list(w), iterations=J, tf=tf, dt=dt, settle=0.0)

    h = arm.inertia_coefficients
    gmu = arm.gravity * arm.gravity_coefficients
    hand_args = (
        np.zeros(t.size),
        np.ascontiguousarray(yd[:, :, 0]),
        w[0],
        w[1],
        dt,
        J,
        np.array(ups),
        np.array(upsf),
        eps,
        h[0, 0],
        h[0, 1],
        h[1, 1],
        gmu[0],
        gmu[1],
        0.1,
        0.1,
        1.0,
        1.0,
    )
    rms_hand = np.empty(J)

    def hand():
        return handwritten_learning(*hand_args, rms_hand)

    lib()
    hand()  # compile
    t_lib, t_hand, res = best_of_pair(lib, hand, reps)
    t_dropped, t_kept = trials_alone(res, J, reps)
    steps = 500
    t0 = time.perf_counter()
    python_trial(arm, C, yd[:steps], np.zeros((steps, 1)), dt, ups)
    t_py_trial = (time.perf_counter() - t0) * t.size / steps
    t_py = t_py_trial * J  # updates ignored: a lower bound for the plain loop
    agree = float(np.max(np.abs(res.rms - rms_hand) / rms_hand))
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"numpy {np.__version__}, numba {nb.__version__}; best of {reps}, the two taken in turns"
    )
    print(f"2-DoF, y = q1 + 0.5 q2, t_f = {tf} s at {1 / dt:.0f} Hz, {J} iterations of the paper's law\n")
    print("| implementation | time [s] | ratio to hand-written |")
    print("|---|---|---|")
    print(f"| compliant_ilc.swing_up | {t_lib:.3f} | {t_lib / t_hand:.2f} |")
    print(f"| hand-written numba loop (this case only) | {t_hand:.3f} | 1.00 |")
    print(f"| plain Python/numpy loop (scaled from {steps} steps, trials only) | {t_py:.1f} | {t_py / t_hand:.0f} |")
    print(f"\nRMS per iteration, library vs hand-written: max relative difference {agree:.1e}")
    print(
        f"\nwhere the library's time goes: the run's {J} trials, run alone one after the other by "
        f"`SimulatedArm.run` (the plant the run calls), take {t_kept * 1e3:.1f} ms with their records kept, as the "
        f"run keeps them, and {t_dropped * 1e3:.1f} ms with each trial's records dropped before the next; the other "
        f"{(t_lib - t_kept) * 1e3:.1f} ms of the run are its set-up (spec, design, checks), the {J - 1} updates, the "
        "Python around the trials, and the trials' own slowdown between the updates (their arrays out of the cache)"
    )
    what = f"{J}-iteration swing-up, 2-DoF, paper's law (`swing_up`)"
    _figures.write(
        args.json,
        "bench_learning.py",
        [
            _figures.figure(what, t_lib, "hand-written numba loop for this case only", t_hand),
            _figures.figure(what, t_lib, "plain Python/numpy loop (trials only)", t_py),
        ],
    )


if __name__ == "__main__":
    main()
