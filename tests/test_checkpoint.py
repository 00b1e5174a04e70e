"""Checkpoints hold state, not code: what a run directory's checkpoint restores, and what it refuses."""

import collections
import copy
import json
import math
import os
import pickle

import numpy as np
import pytest
import scipy.sparse
from conftest import one_error_line, run_cli

import compliant_ilc as ci
from compliant_ilc._files import atomic_savez
from compliant_ilc.ilc.store import CHECKPOINT, TRIALS, RunDirectory

NORM_OPTIMAL = dict(method="norm-optimal", output="tip", tf=2.0, hold=0.5, iterations=4, warm_start=2)


def assert_same(a, b, path="learner"):
    """``a`` and ``b`` hold the same data, attribute by attribute (NaN equal to NaN)."""
    if isinstance(a, ci.ArmParams):  # its derived quantities are a cache
        assert isinstance(b, ci.ArmParams) and a.to_dict() == b.to_dict(), path
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=path)
    elif scipy.sparse.issparse(a):
        assert scipy.sparse.issparse(b) and (a != b).nnz == 0, path
    elif isinstance(a, float) and isinstance(b, float):
        assert a == b or (math.isnan(a) and math.isnan(b)), f"{path}: {a!r} != {b!r}"
    elif isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            assert_same(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(a, (list, tuple, collections.deque)):
        assert type(a) is type(b) and len(a) == len(b), f"{path}: {a!r} != {b!r}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif hasattr(a, "__dict__") and not callable(a):
        assert type(a) is type(b), f"{path}: {type(a).__name__} != {type(b).__name__}"
        assert_same(vars(a), vars(b), path)
    elif callable(a):
        assert type(a) is type(b), path
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def interrupted(tmp_path, j, **kw):
    """Run ``kw`` checkpointed to ``tmp_path / "run"``, interrupted in trial ``j``; the learner after trial j - 1."""
    seen = {}

    def stop(i, J, rms):
        if i == j:
            raise KeyboardInterrupt

    with RunDirectory(tmp_path / "run") as rd:

        def on_trial(run):
            rd.checkpoint(run)
            if run.done == j - 1:
                seen["learner"] = copy.deepcopy(run.learner)
                seen["noise"] = copy.deepcopy(run.plant._rng)

        with pytest.raises(ci.LearningInterrupted):
            ci.swing_up(2, seed=3, on_trial=on_trial, progress=stop, **kw)
    return seen


# ----------------------------------------------------------------------------- what a checkpoint restores
@pytest.mark.parametrize(
    "kw",
    [
        dict(output=[1.0, 0.5], noise=0.005, tf=2.0, iterations=4),
        dict(NORM_OPTIMAL, uncertainty=0.2, noise=0.002),  # refits the model along the way
        dict(method="gradient", output=[1.0, 0.5], tf=1.5, iterations=3),
    ],
    ids=["paper", "norm-optimal", "gradient"],
)
def test_the_restored_learner_and_noise_are_those_of_the_run_that_went_on(tmp_path, kw):
    j = kw["iterations"] - 1
    seen = interrupted(tmp_path, j, **kw)
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        run = rd.load()
    assert run.done == j - 1 and run.origin is not None
    assert_same(seen["learner"], run.learner)
    assert seen["noise"].bit_generator.state == run.plant._rng.bit_generator.state
    if kw.get("method") == "norm-optimal":
        assert run.learner.model_estimates, "the scenario should refit the model"


def test_a_disturbed_run_resumes_with_the_disturbance_of_each_trial(tmp_path):
    kw = dict(output=[1.0, 0.5], tf=1.5, iterations=4, disturbance=ci.InputDisturbance(amplitude=0.05, seed=3))
    ref = ci.swing_up(2, seed=3, **kw)
    interrupted(tmp_path, 3, **kw)
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        run = rd.load()
        assert run.plant.trials == 2
        res = ci.resume_learning(run, on_trial=rd.checkpoint)
    np.testing.assert_allclose(res.rms, ref.rms, rtol=0, atol=1e-9)


def test_the_checkpoint_is_arrays_and_json(tmp_path):
    interrupted(tmp_path, 3, output=[1.0, 0.5], noise=0.005, tf=1.5, iterations=4)
    d = tmp_path / "run"
    assert not (d / "checkpoint.pkl").exists()
    for path in [d / CHECKPOINT, *sorted((d / TRIALS).iterdir())]:
        assert path.suffix == ".npz"
        with np.load(path, allow_pickle=False) as z:  # would raise for an object array
            doc = json.loads(str(z["state"]))
            assert all(z[k].dtype.kind in "biuf" for k in z.files if k != "state")
        assert isinstance(doc, dict)
    with np.load(d / CHECKPOINT, allow_pickle=False) as z:
        doc = json.loads(str(z["state"]))
        assert doc["origin"]["run"]["iterations"] == 4 and doc["trial_files"] == ["trial-00001.npz", "trial-00002.npz"]
        assert {"learner.u_ff", "run.rms"} <= set(z.files)


# ----------------------------------------------------------------------------- what it refuses
class Payload:
    """Pickled, it creates a file when it is loaded."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _finished_run(tmp_path):
    d = tmp_path / "run"
    code, _, err = run_cli(
        ["swingup", "--method", "paper", "--tf", "1", "--iterations", "2", "--out", str(d), "--quiet", "--no-plots"]
    )
    assert code in (0, 1), err
    return d


def _refused(d, *words):
    code, _, err = run_cli(["swingup", "--resume", str(d), "--quiet", "--no-plots"])
    line = one_error_line(err)
    assert code == 2 and all(w in line for w in words), line
    return line


def test_a_checkpoint_with_a_pickled_payload_is_refused_and_runs_nothing(tmp_path):
    d = _finished_run(tmp_path)
    marker = tmp_path / "payload-ran"
    with np.load(d / CHECKPOINT, allow_pickle=False) as z:
        good = {k: z[k] for k in z.files}
    # an object array in the checkpoint (what np.save pickles)
    evil = np.empty(1, dtype=object)
    evil[0] = Payload(marker)
    np.savez(d / CHECKPOINT, **dict(good, **{"learner.u_ff": evil}))
    _refused(d, "pickled data")
    assert not marker.exists()
    # the whole checkpoint a pickle
    (d / CHECKPOINT).write_bytes(pickle.dumps(Payload(marker)))
    _refused(d, "pickled data")
    assert not marker.exists()
    # a trial file a pickle
    atomic_savez(d / CHECKPOINT, **good)
    trial = sorted((d / TRIALS).iterdir())[0]
    trial.write_bytes(pickle.dumps(Payload(marker)))
    _refused(d, "trial file", "pickled data")
    assert not marker.exists()
    # the checkpoint of an earlier version (a pickle) is never loaded
    (d / CHECKPOINT).unlink()
    (d / "checkpoint.pkl").write_bytes(pickle.dumps(Payload(marker)))
    _refused(d, "earlier version", "not loaded")
    assert not marker.exists()


def _with_state(d, change):
    """Rewrite the checkpoint of ``d`` with ``change(doc, arrays)`` applied."""
    with np.load(d / CHECKPOINT, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    doc = json.loads(str(arrays.pop("state")))
    change(doc, arrays)
    atomic_savez(d / CHECKPOINT, state=np.array(json.dumps(doc)), **arrays)


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda doc, a: doc["learner"].update(code="__import__('os').system('true')"), ["unexpected 'code'"]),
        (lambda doc, a: doc["learner"].pop("iteration"), ["missing 'iteration'"]),
        (lambda doc, a: doc["learner"].update(iteration="2"), ["iteration must be an integer"]),
        (lambda doc, a: a.update({"learner.u_ff": a["learner.u_ff"][:-1]}), ["'u_ff' has shape"]),
        (lambda doc, a: a.update({"run.rms": a["run.rms"][:1]}), ["different lengths"]),
        (lambda doc, a: doc["plant"].update(noise={"bit_generator": "MT19937"}), ["noise generator"]),
        (lambda doc, a: doc["run"].update(status="exec"), ["status"]),
        (lambda doc, a: doc.update(trial_files=["../../config.json"]), ["not a checkpoint"]),
        (lambda doc, a: doc.update(format=1), ["not a checkpoint"]),
        (lambda doc, a: doc.update(origin=None), ["built by hand"]),
        (lambda doc, a: doc.update(learner=[1, 2]), ["expected a JSON object"]),
    ],
    ids=[
        "extra-key",
        "missing-key",
        "string-number",
        "shape",
        "lengths",
        "rng",
        "status",
        "path",
        "format",
        "origin",
        "structure",
    ],
)
def test_a_damaged_or_foreign_state_is_refused(tmp_path, change, words):
    d = _finished_run(tmp_path)
    _with_state(d, change)
    _refused(d, *words)


def test_runs_that_cannot_be_resumed_say_why(tmp_path):
    # built by hand: the record is written, the checkpoint says it cannot be rebuilt
    arm = ci.ArmParams.paper(2)
    ref = ci.swing_up(arm, output=[1.0, 0.5], tf=1.0, iterations=2)
    seen = []
    ci.swing_up(arm, output=[1.0, 0.5], tf=1.0, iterations=2, on_trial=seen.append)
    run = seen[-1]
    run.origin = None
    with RunDirectory(tmp_path / "hand") as rd:
        rd.checkpoint(run)
    assert (tmp_path / "hand" / "summary.json").exists()
    with RunDirectory(tmp_path / "hand", resume=True) as rd, pytest.raises(ValueError, match="built by hand"):
        rd.load()
    # a learner without state() and restore(): checkpointing says the run cannot be resumed
    run.origin = ref.config

    class Plain:
        options = None

        def __init__(self, inner):
            self.inner = inner

        def feedforward(self):
            return self.inner.feedforward()

        def update(self, record):
            self.inner.update(record)

    run.learner = Plain(run.learner)
    with RunDirectory(tmp_path / "plain") as rd, pytest.raises(TypeError, match=r"learner \(Plain\) has no state"):
        rd.checkpoint(run)
    assert not os.path.exists(tmp_path / "plain" / CHECKPOINT)


def test_a_designed_run_extended_is_rebuilt_with_the_design_of_its_first_length(tmp_path):
    """fb_gains="design" depends on the iterations (its learning check): the checkpoint rebuilds the
    run from the spec it was started with, not from the extended config.json."""
    kw = dict(output=[1.0, 0.5], tf=1.0, fb_gains="design", noise=0.002)
    with RunDirectory(tmp_path / "run") as rd:
        short = ci.swing_up(2, seed=3, iterations=2, on_trial=rd.checkpoint, **kw)
        rd.write(short, plots=False)
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        longer = ci.resume_learning(rd.load(), iterations=3, on_trial=rd.checkpoint)
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        run = rd.load()
    assert run.origin["run"]["iterations"] == 2 and run.config["run"]["iterations"] == 3
    # the rebuilt run designs as the first did (in this process it reuses that design: the same one)
    assert longer.design["fb_design"]["reused"] is True
    untimed = [
        dict(d, fb_design=dict(d["fb_design"], elapsed=0, reused=None))
        for d in (run.design, short.design, longer.design)
    ]
    assert untimed[0] == untimed[1] == untimed[2]
    np.testing.assert_allclose(longer.rms[:2], short.rms, rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.result().rms, longer.rms, rtol=0, atol=0)


def test_a_new_run_replaces_an_earlier_record_only_when_it_records_and_load_needs_resume(tmp_path):
    """Opening a run directory for a new run leaves an earlier run's record until the new run writes.

    ``RunDirectory(path).load()`` is refused with a message naming ``resume=True``, and the record
    is still there afterwards: opening a directory to read it must not delete it.
    """
    interrupted(tmp_path, 3, output=[1.0, 0.5], tf=1.0, iterations=4)
    before = sorted(p.name for p in (tmp_path / "run").iterdir())
    assert "checkpoint.npz" in before and "summary.json" in before
    with RunDirectory(tmp_path / "run") as rd:
        assert not rd.recorded
        with pytest.raises(ValueError, match=r"resume=True"):
            rd.load()
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == before
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        assert rd.recorded
        assert rd.load().done == 2
    with RunDirectory(tmp_path / "run") as rd:  # a new run: its first checkpoint replaces the record
        res = ci.swing_up(2, output=[1.0, 0.5], tf=1.0, iterations=1, on_trial=rd.checkpoint)
        assert rd.recorded
    with RunDirectory(tmp_path / "run", resume=True) as rd:
        run = rd.load()
    assert run.done == 1 and run.rms == res.rms
