"""Lab sessions on files: rehearsed trials learn the inputs of swing_up; bad logs leave the session as it was."""

from __future__ import annotations

import dataclasses
import json
import math
import warnings

import numpy as np
import pytest
from conftest import run_cli

import compliant_ilc as ci
from compliant_ilc.analysis.identification import LogArrays, write_log
from compliant_ilc.experiments.session import LabSession


def _spec(**kw):
    arm = ci.ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(20.0), payload=0.25)
    base = dict(
        nominal="linear-springs",
        lab="testbed",
        fb_gains=(20.0, 5.0, 0.1),
        ff_gains=(50.0, 20.0, 0.5),
        initial_guess="reference",
        noise=0.002,
        tf=2.0,
        iterations=3,
        settle=0.0,
    )
    return ci.SwingUpSpec.from_keywords(arm, **{**base, **kw})


def _files(d):
    return {p.name: p.read_bytes() for p in d.rglob("*") if p.is_file() and p.name != ".lock"}


def test_rehearsed_trials_learn_the_inputs_of_swing_up_bit_for_bit(tmp_path):
    spec = _spec()
    session = LabSession.create(tmp_path / "s", spec)
    for j in range(spec.run.iterations):
        log = tmp_path / f"trial{j + 1}.{'csv' if j % 2 == 0 else 'npz'}"
        session.rehearse(log)
        row = session.add_trial(log)
        assert row.trial == j + 1 and row.status == "ok" and np.isfinite(row.rms)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = ci.swing_up(spec)
    for j, trial in enumerate(ref.trials):
        rec = session.record(j + 1)
        np.testing.assert_array_equal(rec.u - rec.u_fb, trial.record.u - trial.record.u_fb)
        np.testing.assert_array_equal(rec.q, trial.record.q)  # the measured angles, noise included
    # the session's RMS is of the measured output (the run's table: of the true one)
    track = ref.t <= ref.tf + 1e-12
    measured = [np.sqrt(np.mean((ref.yd[:, 0] - tr.record.output(ref.C))[track] ** 2)) for tr in ref.trials]
    assert [t.rms for t in session.trials] == pytest.approx(measured, rel=1e-12)
    # a session object made afresh from the directory reads the same table
    again = LabSession(tmp_path / "s")
    assert again.trials == session.trials and again.spec == spec.replace(identify="off").resolved()
    with pytest.raises(ValueError, match="has run its 3 trials"):
        again.add_trial(tmp_path / "trial1.csv")


def _logged(session, tmp_path):
    path = tmp_path / "log.csv"
    session.rehearse(path)
    return path


def test_a_jittered_log_is_resampled_onto_the_grid(tmp_path):
    session = LabSession.create(tmp_path / "s", _spec())
    rec = ci.analysis.identification.read_log(_logged(session, tmp_path))
    rng = np.random.default_rng(1)
    t = rec.t + rng.uniform(-2e-4, 2e-4, rec.t.size) * (np.arange(rec.t.size) > 0)
    t[-1] = rec.t[-1]

    def at(a):
        return np.stack([np.interp(t, rec.t, a[:, i]) for i in range(a.shape[1])], axis=1)

    # what is linear in t comes back exactly on the grid
    ramp = LogArrays(t=t, q=np.column_stack([t, -2 * t]), u=0.1 * t[:, None], u_fb=None, name="ramp.csv")
    back = session.resample(ramp)
    np.testing.assert_array_equal(back.t, session.grid)
    np.testing.assert_allclose(back.q, np.column_stack([back.t, -2 * back.t]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.u[:, 0], 0.1 * back.t, rtol=0, atol=1e-12)
    # a real trial logged at jittered times: within its measurement noise (2 mrad) of the original
    jittered = LogArrays(t=t, q=at(rec.q), u=at(rec.u), u_fb=at(rec.u_fb), name="jittered.csv")
    back = session.resample(jittered)
    assert np.max(np.abs(back.q - rec.q)) < 5 * session.spec.noise
    assert session.add_trial(jittered).status == "ok"


def _without(a: LogArrays, rows) -> LogArrays:
    return LogArrays(*(np.delete(x, rows, 0) for x in (a.t, a.q, a.u, a.u_fb)), a.name)


@pytest.mark.parametrize(
    "change, word",
    [
        (lambda a: dataclasses.replace(a, q=a.q[:, :1]), "q has 1 joints"),
        (lambda a: _without(a, range(a.t.size - 100, a.t.size)), "lasts"),
        (lambda a: _without(a, range(50, 54)), "gap"),
        (lambda a: dataclasses.replace(a, q=a.q * np.nan), "q is not finite"),
        (lambda a: dataclasses.replace(a, t=a.t[::-1]), "increasing"),
    ],
)
def test_a_log_that_does_not_fit_is_refused_and_the_session_left_as_it_was(tmp_path, change, word):
    session = LabSession.create(tmp_path / "s", _spec())
    rec = ci.analysis.identification.read_log(_logged(session, tmp_path))
    before = _files(tmp_path / "s")
    with pytest.raises(ValueError, match=word):
        session.add_trial(change(LogArrays(rec.t, rec.q, rec.u, rec.u_fb, "bad.csv")))
    assert _files(tmp_path / "s") == before and session.trials == []


def test_inputs_outside_the_laboratory_are_not_written(tmp_path):
    session = LabSession.create(tmp_path / "s", _spec())
    lo, hi = session.spec.lab.input_range("equilibrium")
    u = session.next_input()
    with pytest.raises(ValueError, match="input range"):
        session._check_input(np.full_like(u, hi + 0.1))
    ramp = np.zeros_like(u)
    ramp[1:] = 0.5  # a step of 0.5 rad in one sample
    with pytest.raises(ValueError, match="servo_rate"):
        session._check_input(ramp)
    with pytest.raises(ValueError, match="already holds a lab session"):
        LabSession.create(tmp_path / "s", _spec())


def test_write_log_writes_full_precision(tmp_path):
    rec = ci.Record.from_arrays(np.arange(3) * 0.1, np.array([[1 / 3, 2 / 3]] * 3), np.array([[np.pi]] * 3))
    write_log(tmp_path / "a.csv", rec)
    back = ci.analysis.identification.read_log(tmp_path / "a.csv")
    np.testing.assert_array_equal(back.q, rec.q)
    np.testing.assert_array_equal(back.u, rec.u)
    assert (tmp_path / "a.csv").read_text().splitlines()[0] == "t,q1,q2,u1,u_fb1"


def test_cli_session_init_rehearse_next_status(tmp_path):
    d = str(tmp_path / "s")
    init = ["lab", "init", d, "--plant", "qbmove", "--theta-s", "20", "--lab", "testbed", "--tf", "2"]
    init += [
        "--nominal",
        "linear-springs",
        "--fb-gains",
        "20,5,0.1",
        "--iterations",
        "2",
        "--initial-guess",
        "reference",
    ]
    code, out, err = run_cli(init)
    assert code == 0 and "next.csv" in out, err
    code, out, err = run_cli(["lab", "init", d, "--tf", "2"])
    assert code == 2 and "already holds" in err and err.count("\n") == 1
    log = str(tmp_path / "t1.csv")
    code, out, err = run_cli(["lab", "rehearse", d, "--out", log])
    assert code == 0, err
    code, out, err = run_cli(["lab", "next", d, log])
    assert code == 0 and "trial 1 of 2: RMS" in out and "ok" in out, err
    (tmp_path / "short.csv").write_text("t,q1,q2,u1\n0,0,0,0\n0.001,0,0,0\n")
    code, out, err = run_cli(["lab", "next", d, str(tmp_path / "short.csv")])
    assert code == 2 and "short.csv: t lasts" in err and err.count("\n") == 1
    code, out, err = run_cli(["lab", "status", d, "--json", "-"])
    assert code == 0 and json.loads(out)["trials"][0]["trial"] == 1 and "l" in err
    code, out, err = run_cli(["lab", "status", str(tmp_path / "nothing")])
    assert code == 2 and "not a lab session" in err
    code, out, err = run_cli(["lab", "init", str(tmp_path / "x"), "--resume", d])
    assert code == 2 and "--resume" in err


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_ros2_bags_are_read_and_written(tmp_path, storage):
    pytest.importorskip("rosbags")
    session = LabSession.create(tmp_path / "s", _spec())
    session.rehearse(tmp_path / "t1.bag", storage=storage)
    other = LabSession.create(tmp_path / "o", _spec())
    other.rehearse(tmp_path / "t1.csv")
    bag = ci.analysis.identification.read_log_arrays(tmp_path / "t1.bag", input_kind="equilibrium")
    csv = ci.analysis.identification.read_log(tmp_path / "t1.csv")
    np.testing.assert_allclose(bag.t, csv.t, rtol=0, atol=1e-9)  # stamps in whole nanoseconds
    np.testing.assert_array_equal(bag.q, csv.q)
    np.testing.assert_array_equal(bag.u, csv.u)
    np.testing.assert_array_equal(bag.u_fb, csv.u_fb)
    assert session.add_trial(tmp_path / "t1.bag").status == "ok"
    assert other.add_trial(tmp_path / "t1.csv").rms == session.trials[0].rms
    np.testing.assert_array_equal(session.next_input(), other.next_input())
    with pytest.raises(ValueError, match="no topic '/robot/joints'"):
        session.add_trial(tmp_path / "t1.bag", topics={"joints": "/robot/joints"})
    with pytest.raises(ValueError, match="exists already"):
        session.rehearse(tmp_path / "t1.bag")


def test_a_bags_command_is_held_between_its_stamps(tmp_path):
    pytest.importorskip("rosbags")
    from compliant_ilc.analysis.identification import read_log_arrays

    rec = ci.Record.from_arrays(np.arange(5) * 0.1, np.zeros((5, 1)), np.arange(5.0)[:, None])
    write_log(tmp_path / "a.bag", rec, topics={"command": "/cmd"})
    back = read_log_arrays(tmp_path / "a.bag", topics={"command": "/cmd"})
    np.testing.assert_array_equal(back.u, rec.u) and np.testing.assert_array_equal(back.u_fb, np.zeros((5, 1)))
    with pytest.raises(ValueError, match="no topic '/ilc/command'"):
        read_log_arrays(tmp_path / "a.bag")


def test_identify_reads_a_run_directory_and_a_session(tmp_path):
    from compliant_ilc.analysis.identification import read_logs

    code, out, err = run_cli(
        [
            "swingup",
            "--method",
            "paper",
            "--tf",
            "1",
            "--iterations",
            "2",
            "--quiet",
            "--no-plots",
            "--out",
            str(tmp_path / "r"),
        ]
    )
    assert code in (0, 1), err
    recs, names = read_logs(tmp_path / "r")
    assert names == ["data.npz[1]", "data.npz[2]"] and all(r.steps == 1001 for r in recs)
    session = LabSession.create(tmp_path / "s", _spec())
    session.rehearse(tmp_path / "t1.npz")
    session.add_trial(tmp_path / "t1.npz")
    recs, names = read_logs(tmp_path / "s")
    assert names == ["trial_0001.npz"]
    np.testing.assert_array_equal(recs[0].q, session.record(1).q)
    code, out, err = run_cli(["identify", "--records", str(tmp_path / "r"), "--out", str(tmp_path / "fit.json")])
    assert code == 0, err
