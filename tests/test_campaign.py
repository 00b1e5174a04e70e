"""Campaigns: studies as data, rows streamed to runs.csv, scores, resume, Ctrl-C, Dask, the CLI."""

import contextlib
import csv
import dataclasses
import io
import json
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import compliant_ilc as ci
from compliant_ilc.cli import main
from compliant_ilc.experiments import campaign as cp
from compliant_ilc.experiments.studies import Case, Study, get_study, load_study

SETTINGS = dict(iterations=4, tf=2.0, hold=0.5, settle=0.5)


def _study(**kw):
    cases = (
        Case("nominal"),
        Case("noisy", "noise", options=dict(noise=0.01)),
        Case("heavy", "parameters", scale=dict(masses=1.25)),
        Case("pulses", "perturbation", perturbation=0.1),
    )
    return Study("small", cases, methods=("paper",), draws=2, settings=SETTINGS, **kw)


def _csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_robustness_study_has_the_benchmark_cases():
    st = get_study("robustness")
    names = {c.name for c in st.cases}
    for p in ("masses", "inertias", "lengths", "com", "damping", "stiffness"):
        assert {f"{p}-{f:g}x" for f in (0.75, 0.9, 1.1, 1.25)} <= names
    assert {"delay-40ms", "uncertainty-0.25", "perturbation-0.2"} <= names
    assert {"noise", "uncertainty", "perturbation", "delay", "responsiveness", "input-noise"} <= set(st.categories)
    specs, skipped = cp.plan(st, ["paper"], 3)
    runnable = [c for c in st.cases if not (c.lab and skipped)]
    assert len(specs) == sum(3 if c.stochastic else 1 for c in runnable)
    assert len(skipped) == (sum(1 for c in st.cases if c.lab) if skipped else 0)
    assert len({s.key for s in specs}) == len(specs)
    assert len(get_study("gains").cases) == 20


def test_plan_refuses_unknown_methods_and_bad_studies(tmp_path):
    with pytest.raises(ValueError, match="'nope'"):
        cp.plan(_study(), ["nope"])
    with pytest.raises(ValueError, match="study must be one of"):
        get_study("sturdiness")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[[cases]\n")
    with pytest.raises(ValueError, match="does not parse"):
        load_study(str(bad))
    bad.write_text("name = 'x'\n[[cases]]\nname = 'a'\nscale = { weight = 2.0 }\n")
    with pytest.raises(ValueError, match="scale parameter"):
        load_study(str(bad))
    with pytest.raises(ValueError, match="seed"):
        Case("a", options=dict(seed=3))


def test_toml_study(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text(
        'name = "mine"\nmethods = ["paper", "p-type"]\ndraws = 3\n[settings]\niterations = 5\n'
        '[[cases]]\nname = "heavy"\ncategory = "parameters"\nscale = { masses = 1.2 }\n'
        '[[cases]]\nname = "noisy"\ncategory = "noise"\nnoise = 0.01\n'
    )
    st = load_study(str(f))
    assert st.methods == ("paper", "p-type") and st.draws == 3
    assert st.run_settings()["iterations"] == 5
    heavy, noisy = st.cases
    assert heavy.scale == {"masses": 1.2} and not heavy.stochastic
    assert noisy.options == {"noise": 0.01} and noisy.stochastic
    specs, _ = cp.plan(st)
    assert len(specs) == 2 * (1 + 3)


def test_campaign_rows_scores_and_resume(tmp_path):
    out = str(tmp_path / "c")
    res = ci.run_campaign(_study(), out=out, jobs=1, quiet=True)
    rows = _csv(os.path.join(out, "runs.csv"))
    assert tuple(rows[0]) == cp.COLUMNS
    assert len(rows) == len(res.rows) == 1 + 2 + 1 + 2
    # the scores are the fractions of the rows, recomputed here from the file
    with open(os.path.join(out, "scores.json")) as f:
        sc = json.load(f)
    ok = [r["swung_up"] == "true" for r in rows]
    assert sc["methods"]["paper"]["score"] == pytest.approx(sum(ok) / len(ok))
    noise = [r["swung_up"] == "true" for r in rows if r["category"] == "noise"]
    assert sc["methods"]["paper"]["categories"]["noise"]["score"] == pytest.approx(sum(noise) / len(noise))
    for r in rows:
        # a small RMS is necessary, not sufficient (the end state is checked too: see below)
        assert r["swung_up"] != "true" or (float(r["final_rms"]) <= cp.SCORE_RMS and not r["error"])
        assert r["worker"].startswith("local:")
    # the same seeds give the same numbers: one row against its own swing_up
    heavy = next(r for r in rows if r["case"] == "heavy")
    arm = ci.ArmParams.paper(2)
    direct = ci.swing_up(
        arm.replace(masses=tuple(1.25 * m for m in arm.masses)), nominal=arm, method="paper", seed=0, **SETTINGS
    )
    assert float(heavy["final_rms"]) == direct.rms[-1]
    assert (heavy["swung_up"] == "true") == direct.swung_up(rms_tol=cp.SCORE_RMS)
    assert os.path.exists(os.path.join(out, "scores.png"))
    # resume: drop the last row and a half line; only that run is done again
    with open(os.path.join(out, "runs.csv")) as f:
        lines = f.readlines()
    with open(os.path.join(out, "runs.csv"), "w") as f:
        f.writelines(lines[:-1])
        f.write(lines[-1][:10])
    calls = []
    real = cp.run_one

    def counted(spec, **kw):
        calls.append(spec.key)
        return real(spec, **kw)

    cp.run_one = counted
    try:
        again = ci.run_campaign(_study(), out=out, jobs=1, quiet=True, resume=True)
    finally:
        cp.run_one = real
    assert len(calls) == 1
    rows2 = _csv(os.path.join(out, "runs.csv"))
    assert len(rows2) == len(rows) and len(again.rows) == len(rows)
    assert rows2[-1]["final_rms"] == rows[-1]["final_rms"]


def test_the_workers_share_their_designs_through_the_campaign_directory(tmp_path):
    """A case whose feedback is designed (a delay) for two laws that design it alike: the design
    is kept in ``out/designs`` and the second law's row is that of a run with a design of its own;
    a campaign that is not resumed starts the folder empty of designs, and leaves other files alone."""
    from compliant_ilc.ilc.designed import clear_design_cache

    st = Study(
        "designed",
        (Case("delay", "delay", lab=dict(delay=0.005)),),
        methods=("paper", "p-type"),
        draws=1,
        settings=dict(iterations=2, tf=2.0, hold=0.5, settle=0.5),
    )
    out = tmp_path / "c"
    res = ci.run_campaign(st, out=str(out), jobs=1, quiet=True, plots=False)
    kept = sorted(p.name for p in (out / cp.DESIGNS).iterdir())
    assert any(k.startswith("output-") for k in kept) and any(k.startswith("run-") for k in kept)
    clear_design_cache()
    row = next(r for r in res.rows if r["method"] == "p-type")
    alone = cp.run_one(next(r for r in cp.plan(st)[0] if r.method == "p-type"))  # no store: its own design
    assert alone["final_rms"] == row["final_rms"] and alone["max_u"] == row["max_u"]
    (out / cp.DESIGNS / "notes.txt").write_text("mine")
    cheap = Study("cheap", (Case("nominal"),), methods=("paper",), draws=1, settings=SETTINGS)
    ci.run_campaign(cheap, out=str(out), jobs=1, quiet=True, plots=False)
    assert sorted(p.name for p in (out / cp.DESIGNS).iterdir()) == ["notes.txt"]


@pytest.mark.parametrize("flaw", [None, "moving", "off the upright", "falls after the trials"])
def test_a_row_is_swung_up_only_at_rest_at_the_upright_and_staying(monkeypatch, flaw):
    """The row's swung_up is the run's whole criterion: a small RMS with a moving end state does not count."""
    real = cp.swing_up

    def run(spec):
        res = real(spec)
        assert res.rms[-1] <= cp.SCORE_RMS and res.swung_up(rms_tol=cp.SCORE_RMS)  # the run as it is swung up
        if flaw == "moving":
            res.final_qd = res.final_qd + 0.5  # rad/s at the end of every trial
        elif flaw == "off the upright":
            res.final_q = res.final_q + 0.1
        elif flaw == "falls after the trials":
            c = res.continuation
            res.continuation = dataclasses.replace(c, q=c.q + np.linspace(0.0, 0.2, c.q.shape[0])[:, None])
        return res

    monkeypatch.setattr(cp, "swing_up", run)
    runs, _ = cp.plan(_study(), ["paper"], 1)
    row = cp.run_one(next(r for r in runs if r.case.name == "nominal"))
    assert row["final_rms"] <= cp.SCORE_RMS and not row["error"]
    assert row["swung_up"] is (flaw is None)
    assert cp.scores([row])["paper"]["score"] == (1.0 if flaw is None else 0.0)


def test_a_study_a_run_cannot_take_is_refused_before_any_run(tmp_path):
    for bad, word in ((dict(kd=1.0), "kd"), (dict(tf=-1.0), "tf"), (dict(bogus=1), "bogus")):
        st = Study("bad", (Case("ok"), Case("wrong", options=bad)), methods=("paper",), settings=SETTINGS)
        with pytest.raises((ValueError, TypeError), match=f"case 'wrong'.*{word}"):
            ci.run_campaign(st, out=str(tmp_path / "a"), jobs=1, quiet=True, plots=False)
        assert not (tmp_path / "a" / "runs.csv").exists() or _csv(str(tmp_path / "a" / "runs.csv")) == []


def test_a_failing_run_is_a_row_and_interrupt_keeps_rows(tmp_path, monkeypatch):
    real_swing_up = cp.swing_up

    def failing(spec):
        if spec.noise > 0:  # the "wrong" case: a run that fails while it runs
            raise ArithmeticError("the trial blew up")
        return real_swing_up(spec)

    monkeypatch.setattr(cp, "swing_up", failing)
    st = Study("bad", (Case("ok"), Case("wrong", options=dict(noise=0.01))), methods=("paper",), settings=SETTINGS)
    res = ci.run_campaign(st, out=str(tmp_path / "a"), jobs=1, quiet=True, plots=False)
    wrong = [r for r in res.rows if r["case"] == "wrong"]
    assert wrong and all(not r["swung_up"] and "blew up" in r["error"] for r in wrong)
    assert res.scores["paper"]["errors"] == len(wrong)
    monkeypatch.setattr(cp, "swing_up", real_swing_up)

    real = cp.run_one
    seen = []

    def interrupted(spec, **kw):
        if seen:
            raise KeyboardInterrupt
        seen.append(spec)
        return real(spec, **kw)

    monkeypatch.setattr(cp, "run_one", interrupted)
    with pytest.raises(cp.CampaignInterrupted) as exc:
        ci.run_campaign(_study(), out=str(tmp_path / "b"), jobs=1, quiet=True)
    assert exc.value.done == 1 and exc.value.total == 6
    assert len(_csv(str(tmp_path / "b" / "runs.csv"))) == 1


def test_gain_grid_figure_data(tmp_path):
    cases = tuple(
        Case(f"fb{fb}-g{g}", f"fb{fb}", options=dict(fb_scale=fb), gain=g) for fb in (0.5, 1.0) for g in (1.0, 2.0)
    )
    st = Study("grid", cases, methods=("p-type",), settings=SETTINGS)
    res = ci.run_campaign(st, out=str(tmp_path / "g"), jobs=1, quiet=True)
    grid, fbs, gs = res.gain_grids()["p-type"]
    assert fbs == [0.5, 1.0] and gs == [1.0, 2.0]
    for r in res.rows:
        c = next(c for c in cases if c.name == r["case"])
        assert grid[fbs.index(c.options["fb_scale"]), gs.index(c.gain)] == float(r["swung_up"])
    assert os.path.exists(tmp_path / "g" / "gains_p-type.png")


def test_dask_cluster_gives_the_local_numbers(tmp_path):
    distributed = pytest.importorskip("distributed")
    st = _study()
    local = ci.run_campaign(st, out=str(tmp_path / "local"), jobs=1, quiet=True, plots=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cl:
        remote = ci.run_campaign(
            st, out=str(tmp_path / "dask"), scheduler=cl.scheduler_address, quiet=True, plots=False
        )
        names = {str(w["name"]) for w in cl.scheduler_info["workers"].values()}
    key = lambda r: (r["method"], r["case"], r["draw"])  # noqa: E731
    a = {key(r): r for r in local.rows}
    b = {key(r): r for r in remote.rows}
    assert a.keys() == b.keys()
    for k in a:
        assert a[k]["final_rms"] == b[k]["final_rms"] or (np.isnan(a[k]["final_rms"]) and np.isnan(b[k]["final_rms"]))
        assert b[k]["worker"] in names


def test_cli_campaign(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(
        'name = "cli"\nmethods = ["pd-type"]\n[settings]\niterations = 3\ntf = 2.0\nhold = 0.5\nsettle = 0.5\n'
        '[[cases]]\nname = "nominal"\n'
    )
    out, err = io.StringIO(), io.StringIO()
    code = main(
        ["campaign", "--study", str(f), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"], out=out, err=err
    )
    assert code == 0, err.getvalue()
    assert "pd-type" in out.getvalue() and len(_csv(tmp_path / "o" / "runs.csv")) == 1
    for argv, word in (
        (["campaign", "--methods", "paper,nope"], "'nope'"),
        (["campaign", "--methods", "paper,"], "empty name"),
        (["campaign", "--study", "sturdy"], "sturdy"),
        (["campaign", "--study", str(tmp_path / "missing.toml")], "missing.toml"),
        (["campaign", "--draws", "0"], "--draws"),
    ):
        err = io.StringIO()
        assert main(argv + ["--out", str(tmp_path / "x")], out=io.StringIO(), err=err) == 2
        assert word in err.getvalue() and len(err.getvalue().strip().splitlines()) == 1
    assert not (tmp_path / "x" / "runs.csv").exists()


def test_input_disturbance_is_unmeasured_and_seeded():
    arm = ci.ArmParams.paper(2)
    t = ci.time_grid(1.0, 1e-3)
    yd = ci.MinimumJerk(y_f=(0.3,), tf=1.0)(t, 2)
    fb = ci.paper_feedback((200, 40, 1))
    d = ci.InputDisturbance(amplitude=0.2, pulses=2, width=0.05, seed=7)
    np.testing.assert_array_equal(d(3, t, 1), d(3, t, 1))
    assert not np.array_equal(d(0, t, 1), d(1, t, 1))  # a new draw every trial
    assert np.max(np.abs(d(0, t, 1))) == pytest.approx(0.2, rel=0.2)
    from compliant_ilc.simulate.disturbance import DisturbedArm

    plant = DisturbedArm(arm, disturbance=d, reference=yd, output=[1, 0.4], feedback=fb)
    uff = np.zeros((t.size, 1))
    tr = plant.run(uff)
    # the same input with the pulses added as feedforward moves the arm the same way
    ref = ci.simulate(arm, uff + d(0, t, 1), output=[1, 0.4], reference=yd, feedback=fb, nominal=arm)
    np.testing.assert_allclose(tr.q, ref.q, atol=1e-12)
    # ... but the record holds what the controller commanded: its feedback only, not the pulses
    np.testing.assert_allclose(tr.u, ref.u - d(0, t, 1), atol=1e-12)
    np.testing.assert_allclose(tr.record.u_ff, uff, atol=1e-12)
    assert plant.trials == 1


def test_laboratory_and_perturbation_cases_map_onto_swing_up():
    st = get_study("robustness")
    cases = {c.name: c for c in st.cases}
    from compliant_ilc.system.lab import Lab

    def spec(method, case, draw):
        return cp.CampaignRun(method, "auto", cases[case], draw, st.run_settings()).spec()

    s = spec("paper", "delay-40ms", 0)
    assert s.lab == Lab(delay=0.04) and s.disturbance is None and s.feedback.mode == "measured"
    assert spec("paper", "servo-25", 0).lab == Lab(servo_bandwidth=25.0)
    s = spec("paper", "input-noise-0.02", 3)
    assert s.lab == Lab(input_noise=0.02) and s.run.seed == 3 and cases["input-noise-0.02"].stochastic
    s = spec("p-type", "perturbation-0.1", 2)
    d = s.disturbance
    assert d.amplitude == 0.1 and s.arm == s.nominal
    assert spec("paper", "perturbation-0.1", 2).disturbance == d  # the same pulses for every method
    s = spec("paper", "damping-0.75x", 0)
    assert s.arm.damping == tuple(0.75 * f for f in s.nominal.damping)


def test_runs_csv_damage_and_a_missing_campaign_json_are_refused_on_resume(tmp_path):
    path = tmp_path / "runs.csv"
    row = ["paper", "ok", "parameters", "0", "0.001", "3", "true", "", "1.0", "0.5", "local:1", ""]
    header = ",".join(cp.COLUMNS)
    path.write_text(header + "\n" + ",".join(row) + "\n" + ",".join(row) + "\n")
    assert len(cp.read_rows(str(path))) == 1  # a run written twice counts once
    path.write_text(header + "\n" + ",".join(row[:5]) + "\n" + ",".join(row) + "\n")
    with pytest.raises(ValueError, match="line 2 is damaged"):
        cp.read_rows(str(path))
    with pytest.raises(ValueError, match="no campaign.json"):
        ci.run_campaign(_study(), out=str(tmp_path), jobs=1, quiet=True, resume=True, plots=False)
    empty = tmp_path / "none"
    with pytest.raises(ValueError, match="holds no campaign to resume"):
        ci.run_campaign(_study(), out=str(empty), jobs=1, quiet=True, resume=True, plots=False)
    assert not empty.exists()  # refused before anything is made


def test_repeated_case_names_are_named():
    cases = tuple(Case(f"c{i}") for i in range(5))
    with pytest.raises(ValueError, match="repeated: c1, c3$"):
        Study("dup", (*cases, Case("c3"), Case("c1")), methods=("paper",))


def test_a_campaign_too_large_to_plan_is_refused_at_once():
    st = get_study("robustness")
    with pytest.raises(ValueError, match="would make .* runs"):
        cp.plan(st, draws=10_000_000)


# ---------------------------------------------------------------------------------------------
# a scheduler address that is not a Dask scheduler, and one that goes away


@contextlib.contextmanager
def _listener(answer: bytes | None):
    """A TCP listener on the loopback that accepts and then sends ``answer`` (or nothing, ever)."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    srv.settimeout(0.2)
    stop = threading.Event()
    held = []

    def serve():
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except (TimeoutError, OSError):
                continue
            held.append(conn)
            if answer:
                conn.sendall(answer)

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    finally:
        stop.set()
        t.join(5)
        for c in held:
            c.close()
        srv.close()


def _one_method_study(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(
        'name = "one"\nmethods = ["pd-type"]\n[settings]\niterations = 2\ntf = 2.0\nhold = 0.5\nsettle = 0.5\n'
        '[[cases]]\nname = "nominal"\n'
    )
    return str(f)


@pytest.mark.parametrize(
    "answer, word",
    [
        (None, "does not answer as a Dask scheduler within 1 s"),  # accepts, never answers
        (b"HTTP/1.1 400 Bad Request\r\n\r\n", "is not a Dask scheduler"),  # a frame of 3.5 EiB if believed
        (b"\xff" * 64, "is not a Dask scheduler"),
    ],
    ids=["silent", "http", "binary"],
)
def test_a_listener_that_is_not_a_dask_scheduler_is_refused_within_the_connect_timeout(
    tmp_path, monkeypatch, answer, word
):
    pytest.importorskip("distributed")
    monkeypatch.setattr(cp, "CONNECT_TIMEOUT", 1.0, raising=False)
    study = _one_method_study(tmp_path)
    with _listener(answer) as address:
        out, err = io.StringIO(), io.StringIO()
        t0 = time.perf_counter()
        argv = ["campaign", "--study", study, "--out", str(tmp_path / "o"), "--scheduler", address, "--quiet"]
        code = main(argv, out=out, err=err)
        waited = time.perf_counter() - t0
    assert code == 2, err.getvalue()
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and address in lines[0] and word in lines[0], err.getvalue()
    assert waited < 1.0 + 10.0  # the connect timeout, and the planning before it
    assert not (tmp_path / "o" / "runs.csv").exists()


def test_a_scheduler_address_that_is_not_an_address_is_named(tmp_path):
    pytest.importorskip("distributed")
    for address in ("nonsense://x", "localhost"):
        err = io.StringIO()
        argv = [
            "campaign",
            "--study",
            _one_method_study(tmp_path),
            "--out",
            str(tmp_path / "o"),
            "--scheduler",
            address,
        ]
        assert main(argv, out=io.StringIO(), err=err) == 2
        lines = err.getvalue().strip().splitlines()
        assert len(lines) == 1 and repr(address) in lines[0] and "tcp://host:8786" in lines[0]


_CLUSTER = """
import sys, time
from distributed import LocalCluster
cl = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                  dashboard_address=None)
print(cl.scheduler_address, flush=True)
time.sleep(300)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX signals")
def test_a_scheduler_killed_mid_campaign_keeps_the_rows_and_says_how_to_resume(tmp_path, monkeypatch):
    """The scheduler (and its worker) killed after the first rows: the rows stay, one line, status 1."""
    pytest.importorskip("distributed")
    monkeypatch.setattr(cp, "CONNECT_TIMEOUT", 2.0, raising=False)
    src = os.path.join(os.path.dirname(__file__), os.pardir, "src")
    env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cluster = subprocess.Popen([sys.executable, "-c", _CLUSTER], stdout=subprocess.PIPE, text=True, env=env)
    out_dir = tmp_path / "o"
    csv_path = out_dir / "runs.csv"
    try:
        address = cluster.stdout.readline().strip()
        assert address.startswith("tcp://"), address

        def kill_after_two_rows():
            deadline = time.time() + 300  # a fresh tree compiles the kernels first
            while time.time() < deadline and cluster.poll() is None:
                if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 3:
                    cluster.kill()
                    return
                time.sleep(0.02)

        killer = threading.Thread(target=kill_after_two_rows, daemon=True)
        killer.start()
        cases = "".join(f'[[cases]]\nname = "c{i}"\ncategory = "noise"\nnoise = {i + 1}e-4\n' for i in range(30))
        f = tmp_path / "s.toml"
        f.write_text(
            'name = "many"\nmethods = ["pd-type"]\ndraws = 1\n'
            "[settings]\niterations = 2\ntf = 2.0\nhold = 0.5\nsettle = 0.5\n" + cases
        )
        err = io.StringIO()
        t0 = time.perf_counter()
        argv = ["campaign", "--study", str(f), "--out", str(out_dir), "--scheduler", address, "--quiet", "--no-plots"]
        code = main(argv, out=io.StringIO(), err=err)
        waited = time.perf_counter() - t0
        killer.join(5)
    finally:
        if cluster.poll() is None:
            cluster.kill()
        cluster.wait()
    assert code == 1, err.getvalue()
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and "lost the Dask scheduler" in lines[0] and "--resume" in lines[0], err.getvalue()
    rows = _csv(csv_path)
    assert 2 <= len(rows) < 30 and f"after {len(rows)} of 30 runs" in lines[0]
    assert cp.read_rows(str(csv_path))  # the kept rows read back for --resume
    print(f"scheduler lost: ended {waited:.1f} s after the start")


def _blas_threads(_):
    """The BLAS threads inside and outside the design's product context, in the process that runs this."""
    from threadpoolctl import threadpool_info

    from compliant_ilc._limits import one_blas_thread

    def blas():
        return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

    with one_blas_thread():
        inside = blas()
    return inside, blas()


def test_pool_workers_run_the_design_products_on_one_blas_thread():
    """A pool worker shares the cores: the design's products run on one BLAS thread there (and
    BLAS gets its threads back after them); in a lone process the context changes nothing."""
    import numpy as np
    from threadpoolctl import threadpool_limits

    from compliant_ilc.experiments.pool import run_pool

    np.ones((2, 2)) @ np.ones((2, 2))  # numpy's BLAS loaded
    with threadpool_limits(limits=2, user_api="blas"):  # what OpenBLAS starts with on 2 cores
        alone = _blas_threads(None)
        out: list = []
        run_pool(_blas_threads, [0, 1], 2, out.append)
    assert alone == (2, 2)
    assert out == [(1, 2), (1, 2)]


def test_interrupted_local_workers_end_without_a_traceback():
    """Ctrl-C in a campaign terminates its local workers without a traceback from any of them.

    The command line's SIGTERM handler raises KeyboardInterrupt; a forked worker inherited it,
    so the SIGTERM of ``Pool.terminate`` ended each busy worker with a traceback on stderr.
    """
    code = """
import os, signal, threading, time
from compliant_ilc.experiments.pool import run_pool

def ended(signum, frame):
    raise KeyboardInterrupt  # the command line's SIGTERM handler

def slow(i):
    time.sleep(30)
    return i

signal.signal(signal.SIGTERM, ended)
threading.Timer(2.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
try:
    run_pool(slow, range(4), 2, lambda r: None)
except KeyboardInterrupt:
    print("interrupted")
"""
    src = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")
    env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert p.stdout.strip() == "interrupted", p.stdout + p.stderr
    assert "Traceback" not in p.stderr, p.stderr
