"""Runs that survive: interrupts and resume, concurrent writers, bad paths, absurd sizes, exit codes."""

import io
import json
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from conftest import one_error_line, run_cli

import compliant_ilc as ci
from compliant_ilc import cli
from compliant_ilc._files import LOCK_NAME, DirectoryLock, LockedError, atomic_json, atomic_savez, check_directory
from compliant_ilc._progress import ProgressLine
from compliant_ilc.ilc.store import CHECKPOINT, RunDirectory

SRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")
ENV = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")


def interrupt_at(j):
    def progress(i, J, rms):
        if i == j:
            raise KeyboardInterrupt

    return progress


# ----------------------------------------------------------------------------- interrupt and resume (API)
PAPER = dict(output=[1.0, 0.5], noise=0.005, tf=2.0, iterations=6)
NORM_OPTIMAL = dict(output="tip", tf=2.0, hold=0.5, iterations=4, warm_start=2)


@pytest.mark.parametrize(
    "method, kw, j", [("paper", PAPER, None), ("paper", PAPER, 1), ("norm-optimal", NORM_OPTIMAL, None)]
)
def test_interrupt_at_a_random_trial_then_resume_gives_the_same_numbers(tmp_path, method, kw, j):
    if j is None:  # a seeded draw of any trial before the last
        j = int(np.random.default_rng(sum(map(ord, method))).integers(1, kw["iterations"]))
    ref = ci.swing_up(2, method=method, seed=3, **kw)
    with RunDirectory(tmp_path / "run") as rd:
        with pytest.raises(ci.LearningInterrupted) as info:
            ci.swing_up(2, method=method, seed=3, on_trial=rd.checkpoint, progress=interrupt_at(j), **kw)
        part = info.value.result
        rd.write(part, plots=False)
    assert isinstance(info.value, KeyboardInterrupt)
    assert part.interrupted and part.iterations == j and not part.swung_up()
    np.testing.assert_allclose(part.rms, ref.rms[:j], rtol=0, atol=1e-12)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["iterations"] == j
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        run_ = rd.load()
        assert run_.done == j - 1  # the interrupt came before the learner had learned from trial j
        res = ci.resume_learning(run_, on_trial=rd.checkpoint)
        rd.write(res, plots=False)
    assert not res.interrupted and res.iterations == ref.iterations
    np.testing.assert_allclose(res.rms, ref.rms, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.trials[-1].u, ref.trials[-1].u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.continuation.q, ref.continuation.q, rtol=0, atol=1e-9)
    assert res.swung_up() == ref.swung_up()
    data = np.load(tmp_path / "run" / "data.npz")
    assert str(data["run_id"]) == json.loads((tmp_path / "run" / "summary.json").read_text())["run_id"]
    assert int(data["iterations"]) == ref.iterations


@pytest.mark.parametrize("method, kw", [("paper", PAPER), ("norm-optimal", NORM_OPTIMAL)])
@pytest.mark.parametrize("keep", ["all", "ends"])
def test_a_finished_run_extended_gives_the_numbers_of_the_longer_run(tmp_path, method, kw, keep):
    """resume_learning(run, iterations=N): a run that completed J trials learns from its last one
    and goes on to N, with the numbers of a run started with N (and its continuation at the end)."""
    J, N = 2, kw["iterations"]
    ref = ci.swing_up(2, method=method, seed=3, keep_trials=keep, **kw)
    with RunDirectory(tmp_path / "run") as rd:
        short = ci.swing_up(
            2, method=method, seed=3, keep_trials=keep, on_trial=rd.checkpoint, **dict(kw, iterations=J)
        )
        rd.write(short, plots=False)
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        run_ = rd.load()
        assert run_.done == J and run_.finished
        res = ci.resume_learning(run_, iterations=N, on_trial=rd.checkpoint)
        rd.write(res, plots=False)
    assert res.iterations == N and res.stop_reason == f"completed {N} iterations"
    np.testing.assert_allclose(res.rms, ref.rms, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.trials[-1].u, ref.trials[-1].u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.continuation.q, ref.continuation.q, rtol=0, atol=1e-9)
    assert res.trial_iterations == ref.trial_iterations
    # the record says the new length, and can be resumed again
    assert json.loads((tmp_path / "run" / "config.json").read_text())["run"]["iterations"] == N
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        again = ci.resume_learning(rd.load())
    np.testing.assert_allclose(again.rms, ref.rms, rtol=0, atol=1e-9)


def test_an_extended_run_interrupted_in_its_next_trial_resumes(tmp_path):
    """The extended run is checkpointed before its next trial: Ctrl-C there leaves a record that
    resumes (config.json and the checkpoint agree) to the numbers of the longer run."""
    kw = dict(PAPER, iterations=5)
    ref = ci.swing_up(2, seed=3, **kw)
    with RunDirectory(tmp_path / "run") as rd:
        rd.write(ci.swing_up(2, seed=3, on_trial=rd.checkpoint, **dict(kw, iterations=2)), plots=False)
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        with pytest.raises(ci.LearningInterrupted) as info:
            ci.resume_learning(rd.load(), iterations=5, on_trial=rd.checkpoint, progress=interrupt_at(3))
        rd.write(info.value.result, plots=False)
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        run_ = rd.load()
        assert run_.iterations == 5 and run_.done == 2
        res = ci.resume_learning(run_, on_trial=rd.checkpoint)
    np.testing.assert_allclose(res.rms, ref.rms, rtol=0, atol=1e-9)


def test_a_run_shortened_then_lengthened_learns_once_from_each_trial():
    """Stopped after trial 2 of 4, shortened to 2 and extended to 4 again: the norm-optimal
    learner (whose update depends on its state) gives the numbers of the 4-iteration run."""
    ref = ci.swing_up(2, method="norm-optimal", seed=3, **NORM_OPTIMAL)
    seen = []

    def stop_after_two(run_):
        seen.append(run_)
        if run_.done == 2 and not run_.finished:
            raise KeyboardInterrupt

    with pytest.raises(ci.LearningInterrupted):
        ci.swing_up(2, method="norm-optimal", seed=3, on_trial=stop_after_two, **NORM_OPTIMAL)
    run_ = seen[-1]
    run_.extend(2)
    short = ci.resume_learning(run_)
    assert short.iterations == 2
    res = ci.resume_learning(run_, iterations=4)
    np.testing.assert_allclose(res.rms, ref.rms, rtol=0, atol=1e-9)


def test_extending_refuses_a_diverged_run_and_fewer_iterations():
    seen = []
    ci.swing_up(2, output=[1.0, 0.5], tf=2.0, iterations=3, on_trial=seen.append)
    run_ = seen[-1]
    with pytest.raises(ValueError, match="at least the 3 trials"):
        run_.extend(2)
    with pytest.raises(ValueError, match="iterations"):
        run_.extend(0)
    bad = []
    res = ci.swing_up(2, output="tip", method="paper", tf=2.0, iterations=6, on_trial=bad.append)  # diverges
    assert res.diverged
    with pytest.raises(ValueError, match="cannot be extended"):
        bad[-1].extend(10)


def test_lean_runs_keep_the_first_and_the_last_trial(tmp_path):
    res = ci.swing_up(2, output=[1.0, 0.5], tf=2.0, iterations=5, keep_trials="ends", settle=0.0)
    assert res.trial_iterations == [1, 5] and len(res.trials) == 2
    assert res.trials[-1] is res.last and res.to_dict()["trials_kept"] == [1, 5]
    every = ci.swing_up(2, output=[1.0, 0.5], tf=2.0, iterations=5, settle=0.0)  # "auto": 5 small trials fit
    assert every.trial_iterations == [1, 2, 3, 4, 5]
    np.testing.assert_array_equal(res.trials[-1].u, every.trials[-1].u)
    import matplotlib.pyplot as plt

    fig = res.plot("tracking")
    labels = [ln.get_label() for ax in fig.axes for ln in ax.get_lines()]
    plt.close(fig)
    assert any("iteration 5" in lb for lb in labels) and any("iteration 1" in lb for lb in labels)
    with RunDirectory(tmp_path / "r") as rd:
        rd.write(res, plots=True)
    data = np.load(tmp_path / "r" / "data.npz")
    assert data["q"].shape[0] == 2 and list(data["trial_iterations"]) == [1, 5]
    assert (tmp_path / "r" / "joints.png").stat().st_size > 1000


# ----------------------------------------------------------------------------- interrupt and resume (CLI)
def test_cli_interrupt_keeps_the_record_and_resume_finishes_it(tmp_path, monkeypatch):
    argv = ["swingup", "--tf", "3", "--iterations", "5", "--noise", "0.002", "--no-plots", "--quiet"]
    code, _, err = run_cli(argv + ["--out", str(tmp_path / "ref")])
    assert code == 0, err
    original = cli._Progress.trial

    def trial(self, j, J, rms):
        original(self, j, J, rms)
        if j == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(cli._Progress, "trial", trial)
    code, out, err = run_cli(argv + ["--out", str(tmp_path / "run")])
    assert code == 130
    lines = err.splitlines()
    assert len(lines) == 1 and "interrupted after 3 of 5 iterations" in lines[0] and "--resume" in lines[0]
    assert "INTERRUPTED" in out
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["interrupted"] is True and len(s["rms"]) == 3
    monkeypatch.setattr(cli._Progress, "trial", original)
    code, out, err = run_cli(["swingup", "--resume", str(tmp_path / "run"), "--quiet", "--no-plots"])
    assert code == 0, err
    assert "Resuming the run" in out and "extended" not in out
    a = json.loads((tmp_path / "ref" / "summary.json").read_text())
    b = json.loads((tmp_path / "run" / "summary.json").read_text())
    np.testing.assert_allclose(b["rms"], a["rms"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(b["final_q"], a["final_q"], rtol=0, atol=1e-9)
    assert b["interrupted"] is False and b["swung_up"] is True
    code, out, err = run_cli(
        ["swingup", "--resume", str(tmp_path / "run"), "--iterations", "7", "--quiet", "--no-plots"]
    )
    assert code == 0, err
    assert "after trial 5 of 5, extended to 7 iterations" in out
    c = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert len(c["rms"]) == 7 and c["rms"][:5] == pytest.approx(b["rms"], abs=1e-12)


def test_cli_interrupt_before_the_first_trial_says_there_is_nothing_to_resume(tmp_path, monkeypatch):
    """Ctrl-C in a phase before any trial (here the assumption checks): exit 130 and one line that
    names the phase and says the directory holds no trial; --resume there is refused."""
    original = cli._Progress.phase

    def phase(self, text):
        original(self, text)
        if text.startswith("checking the assumptions"):
            raise KeyboardInterrupt

    monkeypatch.setattr(cli._Progress, "phase", phase)
    d = tmp_path / "run"
    code, _, err = run_cli(["swingup", "--tf", "2", "--iterations", "2", "--no-plots", "--quiet", "--out", str(d)])
    assert code == 130
    lines = err.splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert "interrupted before the first trial (checking the assumptions" in line
    assert f"no trial was recorded in {d}" in line and "nothing to resume" in line
    assert not (d / "summary.json").exists() and not (d / "checkpoint.npz").exists()
    monkeypatch.setattr(cli._Progress, "phase", original)
    code, _, err = run_cli(["swingup", "--resume", str(d)])
    assert code == 2 and "no checkpoint" in one_error_line(err)


def test_cli_interrupt_after_the_last_trial_keeps_the_record_and_resume_finishes_it(tmp_path, monkeypatch):
    """Ctrl-C after the trials, while the result is put together (Proposition 1 along the last
    trial): the checkpoint holds the run, the line says so, and --resume ends it."""
    import compliant_ilc.ilc.loop as loop

    original = loop.last_trial_stiffness

    def interrupted(res):
        raise KeyboardInterrupt

    monkeypatch.setattr(loop, "last_trial_stiffness", interrupted)
    d = tmp_path / "run"
    code, _, err = run_cli(["swingup", "--tf", "2", "--iterations", "2", "--no-plots", "--quiet", "--out", str(d)])
    assert code == 130
    lines = err.splitlines()
    assert len(lines) == 1 and f"the record is in {d}" in lines[0] and "--resume" in lines[0], err
    assert (d / "checkpoint.npz").exists()
    monkeypatch.setattr(loop, "last_trial_stiffness", original)
    code, out, err = run_cli(["swingup", "--resume", str(d), "--quiet", "--no-plots"])
    assert code == 0, err
    assert json.loads((d / "summary.json").read_text())["interrupted"] is False


def test_resume_refuses_what_it_cannot_continue(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run_cli(["swingup", "--resume", str(empty)])
    assert code == 2 and "no checkpoint" in one_error_line(err)
    d = tmp_path / "run"
    code, _, err = run_cli(
        ["swingup", "--method", "paper", "--tf", "1", "--iterations", "2", "--out", str(d), "--quiet", "--no-plots"]
    )
    assert code in (0, 1), err
    code, _, err = run_cli(["swingup", "--resume", str(d), "--tf", "3"])
    assert code == 2 and "--tf" in one_error_line(err)
    code, _, err = run_cli(["swingup", "--resume", str(d), "--iterations", "1"])  # fewer than were run
    assert code == 2 and "at least the 2 trials" in one_error_line(err)
    cfg = json.loads((d / "config.json").read_text())
    (d / "config.json").write_text(json.dumps(dict(cfg, run=dict(cfg["run"], iterations=9))))
    code, _, err = run_cli(["swingup", "--resume", str(d)])
    assert code == 2 and "does not match" in one_error_line(err)
    (d / "config.json").write_text(json.dumps(cfg))
    blob = (d / CHECKPOINT).read_bytes()
    (d / CHECKPOINT).write_bytes(blob[: len(blob) // 2])
    code, _, err = run_cli(["swingup", "--resume", str(d)])
    assert code == 2 and "damaged" in one_error_line(err)
    (d / CHECKPOINT).write_bytes(pickle.dumps({"format": 2}))
    code, _, err = run_cli(["swingup", "--resume", str(d)])
    assert code == 2 and "not a checkpoint" in one_error_line(err) and "pickled" in one_error_line(err)
    atomic_savez(d / CHECKPOINT, state=np.array(json.dumps({"format": 2})))
    code, _, err = run_cli(["swingup", "--resume", str(d)])
    assert code == 2 and "not a checkpoint" in one_error_line(err)


# ----------------------------------------------------------------------------- one writer per directory
def test_a_second_writer_is_refused_and_told_who_holds_the_directory(tmp_path):
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            textwrap.dedent(f"""
        import sys, time
        from compliant_ilc._files import DirectoryLock
        with DirectoryLock({str(tmp_path)!r}):
            print("locked", flush=True)
            time.sleep(60)
        """),
        ],
        stdout=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(LockedError, match=f"pid {holder.pid}"):
            DirectoryLock(tmp_path).acquire()
        t0 = time.perf_counter()
        code, out, err = run_cli(["swingup", "--out", str(tmp_path), "--quiet"])
        assert code == 2 and f"in use by pid {holder.pid}" in one_error_line(err)
        assert out == "" and time.perf_counter() - t0 < 10.0  # refused before any work
    finally:
        holder.kill()
        holder.wait()
    with DirectoryLock(tmp_path) as lock:  # released with its holder, whatever way it ended
        assert lock.held


def _lock_holder(path) -> int | None:
    """The pid that a directory's lock file names, or None."""
    try:
        return json.loads(path.read_text() or "{}").get("pid")
    except (OSError, ValueError):
        return None


@pytest.mark.slow
def test_two_concurrent_runs_on_one_out(tmp_path):
    out = tmp_path / "shared"
    cmd = [
        sys.executable,
        "-m",
        "compliant_ilc.cli",
        "swingup",
        "--tf",
        "30",
        "--iterations",
        "4",
        "--out",
        str(out),
        "--no-plots",
        "--quiet",
    ]
    # the second run starts while the first holds the directory: the first is stopped (SIGSTOP)
    # once its lock file names it, so the overlap does not depend on how fast either one runs
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    deadline = time.monotonic() + 240
    while _lock_holder(out / LOCK_NAME) != first.pid:
        assert first.poll() is None and time.monotonic() < deadline, "the first run never held the directory"
        time.sleep(0.01)
    os.kill(first.pid, signal.SIGSTOP)
    try:
        second = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=300)
    finally:
        os.kill(first.pid, signal.SIGCONT)
    results = [(first.wait(timeout=300), first.stdout.read(), first.stderr.read())]
    results.append((second.returncode, second.stdout, second.stderr))
    codes = sorted(r[0] for r in results)
    assert codes == [0, 2], results
    refused = next(r for r in results if r[0] == 2)
    assert "in use by pid" in refused[2] and refused[2].count("\n") == 1
    data = np.load(out / "data.npz")
    summary = json.loads((out / "summary.json").read_text())
    assert str(data["run_id"]) == summary["run_id"] and data["q"].shape[0] == 4
    assert not [f for f in os.listdir(out) if f.endswith(".tmp")]


# ----------------------------------------------------------------------------- paths checked first
@pytest.mark.parametrize(
    "extra, words",
    [
        (["--out", "{file}/sub"], "cannot be created"),
        (["--out", "{file}"], "not a directory"),
        (["--json", "{dir}"], "is a directory"),
        (["--json", "{file}/x.json"], "not a directory"),
    ],
)
def test_output_paths_are_checked_before_any_work(tmp_path, extra, words):
    f = tmp_path / "a-file"
    f.write_text("x")
    extra = [a.format(file=f, dir=tmp_path) for a in extra]
    argv = ["swingup", "--out", str(tmp_path / "out"), "--quiet"] + extra
    t0 = time.perf_counter()
    code, out, err = run_cli(argv)
    assert code == 2 and words in one_error_line(err)
    assert out == "" and time.perf_counter() - t0 < 10.0


def test_check_directory_names_the_problem(tmp_path):
    f = tmp_path / "f"
    f.write_text("")
    with pytest.raises(ValueError, match="--out"):
        check_directory(f / "sub", "--out")
    assert check_directory(tmp_path / "new" / "deeper", "--out") == str(tmp_path / "new" / "deeper")


def test_json_dash_writes_only_the_json_to_stdout(tmp_path):
    code, out, err = run_cli(
        [
            "swingup",
            "--method",
            "paper",
            "--tf",
            "1",
            "--iterations",
            "2",
            "--out",
            str(tmp_path),
            "--json",
            "-",
            "--no-plots",
            "--quiet",
        ]
    )
    assert code in (0, 1), err
    d = json.loads(out)
    assert d["iterations"] == 2 and "iter" in err and not (tmp_path / "-").exists()
    code, out, err = run_cli(["analyze", "--json", "-"])
    assert code == 0 and json.loads(out)["n"] == 2 and err.strip()


# ----------------------------------------------------------------------------- limits
@pytest.mark.parametrize(
    "argv",
    [
        ["swingup", "--dofs", "100000"],
        ["swingup", "--tf", "1e6"],
        ["swingup", "--hold", "1e6"],
        ["swingup", "--dt", "1e-9"],
        ["swingup", "--settle", "1e6"],
        ["analyze", "--dofs", "5000"],
        ["swingup", "--plant", "qbmove", "--theta-s", "1000"],
    ],
)
def test_absurd_sizes_are_refused_fast_with_the_number(tmp_path, argv):
    t0 = time.perf_counter()
    code, out, err = run_cli(argv + (["--out", str(tmp_path / "o"), "--quiet"] if argv[0] == "swingup" else []))
    line = one_error_line(err)
    assert code == 2 and out == "" and time.perf_counter() - t0 < 10.0
    assert any(w in line for w in ("GiB", "limited to", "45] degrees")), line
    assert not (tmp_path / "o").exists()


def test_api_limits():
    with pytest.raises(ValueError, match="GiB"):
        ci.swing_up(2, tf=1e6)
    with pytest.raises(ValueError, match="limited to"):
        ci.analyze(ci.ArmParams.paper(5000))
    with pytest.raises(ValueError, match="limited to 40"):
        ci.swing_up(41)


def test_jobs_are_capped_at_the_usable_cores():
    from compliant_ilc._limits import usable_cores
    from compliant_ilc.experiments.pool import cap_jobs

    n, note = cap_jobs(100000, 50)
    assert n == min(usable_cores(), 50) and "100000 jobs" in note
    assert cap_jobs(None, 1) == (1, None)
    with pytest.raises(ValueError):
        cap_jobs(0, 3)


# ----------------------------------------------------------------------------- workers end with their parent
def _alive(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            return "\nState:\tZ" not in f.read()
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="parent-death signal and /proc are Linux")
@pytest.mark.parametrize("how", ["SIGKILL", "SIGINT"])
def test_workers_end_with_their_parent(tmp_path, how):
    import signal

    script = textwrap.dedent(f"""
        import os, sys, time
        from compliant_ilc.experiments.pool import run_pool

        def work(x):
            open(os.path.join({str(tmp_path)!r}, str(os.getpid())), "w").close()
            time.sleep(x)
            return x

        if __name__ == "__main__":
            try:
                run_pool(work, [60, 60, 60], 2, print)
            except KeyboardInterrupt:
                print("interrupted", flush=True)
        """)
    path = tmp_path / "pool_script.py"
    path.write_text(script)
    parent = subprocess.Popen(
        [sys.executable, str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV
    )
    try:
        deadline = time.time() + 60
        while len([f for f in os.listdir(tmp_path) if f.isdigit()]) < 2 and time.time() < deadline:
            time.sleep(0.1)
        workers = [int(f) for f in os.listdir(tmp_path) if f.isdigit()]
        assert len(workers) == 2
        parent.send_signal(signal.SIGKILL if how == "SIGKILL" else signal.SIGINT)
        parent.wait(timeout=30)
        deadline = time.time() + 20
        while any(_alive(w) for w in workers) and time.time() < deadline:
            time.sleep(0.1)
        assert not any(_alive(w) for w in workers)
        if how == "SIGINT":
            assert "interrupted" in parent.stdout.read() and "Traceback" not in parent.stderr.read()
    finally:
        if parent.poll() is None:
            parent.kill()


# ----------------------------------------------------------------------------- reproduce keeps and resumes
@pytest.mark.slow
def test_reproduce_interrupted_keeps_finished_runs_and_resumes(tmp_path, monkeypatch):
    import compliant_ilc.experiments.reproduce  # noqa: F401

    rep_mod = sys.modules["compliant_ilc.experiments.reproduce"]
    calls = []
    interrupt = [True]
    real = rep_mod.run_scenario

    def counted(sc, draw=0):
        calls.append(sc.name)
        if interrupt[0] and len(calls) == 2:
            raise KeyboardInterrupt
        return real(sc, draw)

    monkeypatch.setattr(rep_mod, "run_scenario", counted)
    log = io.StringIO()
    with pytest.raises(rep_mod.ReproductionInterrupted) as info:
        rep_mod.reproduce(str(tmp_path), only="fig3/zero/", quick=True, jobs=1, stream=log)
    assert isinstance(info.value, KeyboardInterrupt) and (info.value.done, info.value.total) == (1, 3)
    assert len(os.listdir(tmp_path / "runs")) == 1
    with pytest.raises(ValueError, match="refusing to resume"):
        rep_mod.reproduce(str(tmp_path), only="fig3/zero/", quick=False, jobs=1, stream=log, resume=True)
    calls.clear()
    interrupt[0] = False
    path = rep_mod.reproduce(str(tmp_path), only="fig3/zero/", quick=True, jobs=1, stream=log, resume=True)
    assert len(calls) == 2 and os.path.exists(path)  # the finished run was not repeated
    assert "resuming: 1 of 3" in log.getvalue()
    data = json.loads((tmp_path / "results.json").read_text())
    assert len(data["results"]) == 3 and data["resumed"] == 1


def test_reproduce_refuses_a_directory_in_use(tmp_path):
    with DirectoryLock(tmp_path):
        code, _, err = run_cli(
            ["reproduce", "--out", str(tmp_path), "--quick", "--only", "fig3/zero/paper", "--jobs", "1"]
        )
    assert code == 2 and "in use by pid" in one_error_line(err)


# ----------------------------------------------------------------------------- a strict API
def test_strict_swing_up_arguments():
    with pytest.raises(TypeError, match="fb_gain"):
        ci.swing_up(2, fb_gain=(0, 0, 0))
    for kw in (
        dict(settle=float("nan")),
        dict(settle=-1.0),
        dict(divergence_factor=-1.0),
        dict(dt=float("inf")),
        dict(iterations=0),
        dict(fb_gains=(1, 2)),
        dict(nominal=ci.ArmParams.paper(3)),
        dict(keep_trials="some"),
    ):
        with pytest.raises(ValueError):
            ci.swing_up(2, **kw)
    with pytest.raises(TypeError, match="progress"):
        ci.swing_up(2, progress=3)


def test_strict_states_and_inputs_of_the_simulated_arm():
    arm = ci.ArmParams.paper(2)
    yd = np.zeros((11, 3, 1))
    with pytest.raises(ValueError, match="q0 must be finite"):
        ci.SimulatedArm(arm, reference=yd, q0=[np.nan, 0.0])
    with pytest.raises(ValueError, match="qd0 must have shape"):
        ci.SimulatedArm(arm, reference=yd, qd0=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="real"):
        ci.SimulatedArm(arm, reference=yd, q0=[1j, 0.0])
    plant = ci.SimulatedArm(arm, reference=yd)
    with pytest.raises(ValueError, match="real"):
        plant.run(np.zeros((11, 1)) + 1j)
    with pytest.raises(ValueError, match="finite"):
        plant.run(np.full((11, 1), np.inf))
    with pytest.raises(ValueError, match="u_ff"):
        plant.run(np.zeros((11, 2)))
    assert plant.run(np.zeros(11)).ok  # shape (K,) for one input


def test_qbmove_preset_within_the_device_range():
    lo, hi = ci.THETA_S_RANGE
    assert lo == 0.0 and np.isclose(np.degrees(hi), 45.0)
    for bad in (np.radians(1000.0), -0.05, np.radians(46.0)):
        with pytest.raises(ValueError, match="theta_s"):
            ci.ArmParams.paper(2, elastic="qbmove", theta_s=bad)
    arm = ci.ArmParams.paper(2, elastic="qbmove", theta_s=np.radians(45.0))
    nom = arm.perturbed(np.random.default_rng(0), 0.25)
    assert all(lo <= t <= hi for t in nom.theta_s)


# ----------------------------------------------------------------------------- the sampled loop is diagnosed
def test_unstable_sampled_loop_is_named_with_the_dt_it_needs():
    arm = ci.ArmParams.paper(2)
    C = ci.output_matrix(arm, [1.0, 0.5])
    fb = ci.paper_feedback((1e6, 1e5, 1.0))
    checks = ci.ilc.pre_run_analysis(arm, C, np.zeros((11, 3, 1)), fb.gains, fb, dt=1e-3)
    assert checks.report.closed_loop_stable  # the continuous loop is stable ...
    note = [s for s in checks.sentences if "sampled closed loop" in s]
    assert note == [checks.sampled]
    assert note and "dt = 0.001 s" in note[0] and "It is stable at dt = " in note[0]  # ... the sampled one is not
    h = float(note[0].split("It is stable at dt = ")[1].split(" s")[0])
    assert h < 1e-3 and ci.ilc.sampled_loop_check(arm, C, fb, h) is None
    assert ci.ilc.sampled_loop_check(arm, C, ci.paper_feedback(), 1e-3) is None
    with pytest.warns(ci.AssumptionWarning, match="sampled closed loop"):
        res = ci.swing_up(arm, output=[1.0, 0.5], fb_gains=(1e6, 1e5, 1.0), iterations=1, tf=1.0, settle=0.0)
    assert res.diverged


# ----------------------------------------------------------------------------- files and progress
def test_atomic_writes_leave_the_old_file_when_they_fail(tmp_path, monkeypatch):
    p = tmp_path / "data.npz"
    atomic_savez(p, a=np.arange(3))
    atomic_json(tmp_path / "s.json", {"x": float("nan")})
    assert json.loads((tmp_path / "s.json").read_text()) == {"x": None}

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        atomic_savez(p, a=np.arange(5))
    monkeypatch.undo()
    assert list(np.load(p)["a"]) == [0, 1, 2]
    assert sorted(os.listdir(tmp_path)) == ["data.npz", "s.json"]


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_line_in_place_on_a_terminal_plain_lines_when_piped():
    tty = _Tty()
    line = ProgressLine(tty)
    line("first phase")
    line("second")
    line.done()
    assert tty.getvalue() == "\rfirst phase\rsecond     \n"
    pipe = io.StringIO()
    line = ProgressLine(pipe, interval=60.0)
    line("a")
    line("b", transient=True)  # within the interval: held back ...
    line.done()  # ... and written at the end
    assert pipe.getvalue() == "a\nb\n"
    quiet = io.StringIO()
    ProgressLine(quiet, enabled=False)("x")
    assert quiet.getvalue() == ""


def test_progress_of_every_phase_on_stderr_and_quiet_silences_it(tmp_path):
    code, out, err = run_cli(
        ["swingup", "--method", "paper", "--tf", "1", "--iterations", "2", "--out", str(tmp_path), "--no-plots"]
    )
    assert code in (0, 1)
    for words in (
        "designing a minimum-phase output",
        "compiled simulator",
        "checking the assumptions",
        "iteration 2/2",
    ):
        assert words in err
    code, out, err = run_cli(
        [
            "swingup",
            "--method",
            "paper",
            "--tf",
            "1",
            "--iterations",
            "2",
            "--out",
            str(tmp_path),
            "--no-plots",
            "--quiet",
        ]
    )
    assert code in (0, 1) and err == ""


def test_help_documents_the_exit_codes(capsys):
    for argv in (["--help"], ["swingup", "--help"], ["reproduce", "--help"]):
        with pytest.raises(SystemExit):
            cli.build_parser().parse_args(argv)
        text = capsys.readouterr().out
        assert "exit status" in text
        for code in ("0 ", "1 ", "2 ", "130"):
            assert f"  {code}" in text


def test_the_command_line_imports_nothing_heavy_before_main():
    code = "import sys, compliant_ilc.cli; print(sorted(m for m in ('numpy', 'numba', 'scipy') if m in sys.modules))"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV)
    assert p.returncode == 0 and p.stdout.strip() == "[]", p.stderr
    p = subprocess.run([sys.executable, "-m", "compliant_ilc", "--version"], capture_output=True, text=True, env=ENV)
    assert p.returncode == 0 and p.stdout.startswith("compliant-ilc ")


def test_lazy_package_names():
    from compliant_ilc.simulate.trial import simulate  # the subpackage is imported; the public name stays the function

    assert ci.simulate is simulate
    assert "swing_up" in dir(ci) and ci.ilc.pre_run_analysis is not None
    with pytest.raises(AttributeError):
        ci.no_such_name  # noqa: B018


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX signals")
def test_sigterm_ends_a_run_as_ctrl_c_does(tmp_path):
    """SIGTERM: the finished trials are kept with "interrupted": true, one line on stderr, status 130."""
    import signal

    out = tmp_path / "run"
    argv = [
        sys.executable,
        "-m",
        "compliant_ilc",
        "swingup",
        "--method",
        "paper",
        "--tf",
        "2",
        "--iterations",
        "5000",
        "--no-plots",
    ]
    proc = subprocess.Popen(argv + ["--out", str(out), "--quiet"], stderr=subprocess.PIPE, text=True, env=ENV)
    try:
        deadline = time.time() + 300  # the first run in a fresh tree compiles the kernels
        while not (out / "checkpoint.npz").exists() and time.time() < deadline and proc.poll() is None:
            time.sleep(0.1)
        time.sleep(0.5)  # a few trials
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("compliant-ilc: interrupted after"), err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and 0 < summary["iterations"] < 5000


def test_resume_of_a_directory_that_does_not_exist_creates_nothing(tmp_path):
    code, _, err = run_cli(["swingup", "--resume", str(tmp_path / "does" / "not" / "exist")])
    assert code == 2 and "no such directory" in one_error_line(err)
    assert not (tmp_path / "does").exists()


def test_a_json_name_too_long_for_its_temporary_file_is_refused_before_the_run(tmp_path):
    name = "s" * 250 + ".json"  # fits the usual 255-byte limit; its temporary file does not
    code, out, err = run_cli(
        [
            "swingup",
            "--method",
            "paper",
            "--tf",
            "1",
            "--iterations",
            "1",
            "--out",
            str(tmp_path / "o"),
            "--json",
            str(tmp_path / name),
        ]
    )
    assert code == 2 and "--json" in one_error_line(err) and not (tmp_path / "o").exists()


# ----------------------------------------------------------------------------- the trial log
def test_the_trial_log_grows_by_appending_and_the_summary_is_not_rewritten_every_trial(tmp_path, monkeypatch):
    from compliant_ilc.ilc import store

    monkeypatch.setattr(store, "_DATA_SPACING", 1e9)  # as for a long run, where a rewrite costs more than a trial
    summaries = []
    real = store.atomic_json
    monkeypatch.setattr(store, "atomic_json", lambda path, *a, **k: (summaries.append(path), real(path, *a, **k))[1])
    logs = []
    with RunDirectory(tmp_path / "run") as rd:

        def on_trial(run):
            rd.checkpoint(run)
            if run.done:
                logs.append((tmp_path / "run" / store.TRIAL_LOG).read_bytes())

        res = ci.swing_up(2, tf=1.0, iterations=8, settle=0.0, on_trial=on_trial)
        rd.write(res, plots=False)
    grown = [b[len(a) :].count(b"\n") for a, b in zip(logs, logs[1:]) if b.startswith(a)]
    assert len(grown) == len(logs) - 1 and sum(grown) == 7 and logs[0].count(b"\n") == 1  # appended, a line a trial
    # before the first trial, after the last and at the end; not after each of the 8
    assert len([p for p in summaries if p.endswith("summary.json")]) <= 4
    log = store.read_trial_log(tmp_path / "run")
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert [e["iteration"] for e in log] == list(range(1, 9)) and [e["rms"] for e in log] == summary["rms"]
    assert {e["run_id"] for e in log} == {summary["run_id"]}


def test_a_torn_last_log_line_is_not_read_and_a_damaged_one_before_it_is_refused(tmp_path):
    from compliant_ilc.ilc import store

    with RunDirectory(tmp_path / "run") as rd:
        with pytest.raises(ci.LearningInterrupted):
            ci.swing_up(2, tf=1.0, iterations=4, settle=0.0, on_trial=rd.checkpoint, progress=interrupt_at(4))
    path = tmp_path / "run" / store.TRIAL_LOG
    good = path.read_bytes()
    assert len(store.read_trial_log(path)) == 3
    line = good.splitlines(keepends=True)[-1]
    for torn in (line[: len(line) // 2], line[:-1], line.replace(b'"rms":', b'"rms":1')):  # cut; no end; changed
        path.write_bytes(good + torn)
        assert [e["iteration"] for e in store.read_trial_log(path)] == [1, 2, 3]
    path.write_bytes(good.replace(b'"iteration":2,', b'"iteration":2,"x":0,', 1))
    with pytest.raises(ValueError, match="line 2 is damaged"):
        store.read_trial_log(path)
    path.write_bytes(good + line[: len(line) // 2])  # a crash mid-append: resumed from the checkpoint's trials
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        run = rd.load()
        assert [e["iteration"] for e in store.read_trial_log(path)] == list(range(1, len(run.rms) + 1))
        res = ci.resume_learning(run, on_trial=rd.checkpoint)
    log = store.read_trial_log(path)
    assert [e["iteration"] for e in log] == [1, 2, 3, 4] and [e["rms"] for e in log] == [float(r) for r in res.rms]
