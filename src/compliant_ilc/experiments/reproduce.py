"""Re-run Sec. IV: every scenario in the paper's configuration and in ours, figures and a report.

The output directory is locked while a reproduction runs there. Every finished scenario run
is written at once to ``runs/`` (one JSON file each, atomically), so an interrupt keeps them
and ``reproduce(..., resume=True)`` runs only the rest; ``reproduce.json`` records the selection
(``quick``, ``only``) a resumption must match.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import time
import warnings
from dataclasses import asdict
from typing import Any

from .._files import DirectoryLock, atomic_json, check_directory
from .._progress import ProgressLine
from .._version import __version__
from ..analysis import ideal_tracking
from ..ilc import AssumptionWarning, swing_up
from ..model import ArmParams
from .identified_presets import preset_digest
from .pool import cap_jobs, run_pool
from .report import write_report
from .scenarios import Scenario, scenarios

__all__ = ["ReproductionInterrupted", "reproduce", "run_scenario"]

CONFIG_LABELS = {
    "paper": "paper (tip output, paper's law)",
    "ours-output": "ours (designed output, paper's law)",
    "ours-tip": "ours (tip output, norm-optimal)",
}


def _arm(spec: dict):
    spec = dict(spec)
    return ArmParams.paper(spec.pop("dofs"), **spec)


def run_scenario(sc: Scenario, draw: int = 0) -> dict:
    """Run one draw of a scenario and return a compact, picklable summary (arrays as lists)."""
    arm = _arm(sc.arm)
    t0 = time.perf_counter()
    err = None
    try:
        spec = sc.spec(draw)
        with warnings.catch_warnings():
            # the paper's configuration fails its assumptions on purpose; the report says so
            warnings.simplefilter("ignore", AssumptionWarning)
            res = swing_up(spec)
    except ValueError as exc:  # a configuration that cannot even start is a result too
        res, err = None, str(exc)
    out: dict[str, Any]  # JSON-ready
    out = dict(
        name=sc.name, figure=sc.figure, case=sc.case, config=sc.config, draw=draw, elapsed=time.perf_counter() - t0
    )
    if res is not None and res.design.get("identification") is not None:
        out["identified"] = preset_digest(arm, res.design["identification"], payload=sc.arm.get("payload"))
    if res is None:
        out.update(rms=[], diverged=True, stop_reason=err, diagnostics=[err], swung_up=False)
        return out
    d = res.to_dict()
    out.update(
        rms=d["rms"],
        rms_hold=d["rms_hold"],
        diverged=d["diverged"],
        stop_reason=d["stop_reason"],
        diagnostics=d["diagnostics"],
        swung_up=d["swung_up"],
        upright_error=d["upright_error"],
        velocity_error=res.velocity_error,
        settle_error=d["settle_error"],
        fb_share=d["fb_share"],
        max_u=d["max_u"],
        output=d["output"],
        iterations_to_1e3=res.iterations_to(1e-3),
        iterations_to_1e2=res.iterations_to(1e-2),
        stiffness=_stiffness(res),
        fb_design=_design_digest(d["design"].get("fb_design")),
        feedback=d["design"].get("feedback"),
        ff_gains=(d["design"].get("method_options") or {}).get("ff_gains"),
    )
    if sc.config == "ours-output" and sc.figure in ("fig4", "fig5", "beyond") and draw == 0 and res.t.size > 1:
        # where perfect tracking of the chosen output would leave the plant's arm (without the
        # laboratory): what no learning that drives the output's error to zero changes
        try:
            ideal = ideal_tracking(arm, res.C, res.yd, dt=float(res.t[1] - res.t[0]), tf=res.tf)
            out["ideal"] = ideal.to_dict()
        except ValueError as exc:
            out["ideal"] = dict(ok=False, message=str(exc))
    if draw == 0 and res.trials:
        last = res.trials[-1]
        first = res.trials[0]
        step = max(1, last.t.size // 1000)
        assert last.y is not None  # a simulated trial holds its output
        out["trace"] = dict(
            t=last.t[::step].tolist(),
            y=last.y[::step, 0, 0].tolist(),
            yd=res.yd[: last.t.size : step, 0, 0].tolist(),
            q=last.q[::step].tolist(),
            u=last.u[::step, 0].tolist(),
            u_fb=last.u_fb[::step, 0].tolist(),
            u0=first.u_ff[::step, 0].tolist(),
            t0=first.t[::step].tolist(),
            complete=bool(last.t.size == res.t.size),
        )
        if res.continuation is not None and res.continuation.ok:
            c = res.continuation
            out["trace"]["cont_t"] = (c.t[::step] + last.t[-1]).tolist()
            out["trace"]["cont_q"] = c.q[::step].tolist()
        out["anim"] = dict(q=last.q[:: max(1, int(0.04 / last.dt))].tolist(), dt=0.04 if last.t.size > 1 else 0.0)
    return out


def _design_digest(design):
    """The designed feedback's numbers for the report (without the per-window arrays), or None."""
    if not isinstance(design, dict):
        return None
    return {k: v for k, v in design.items() if k not in ("window_t", "window_growth")}


def _stiffness(res):
    """Proposition 1 along the last trial: (mean, max) of ``|S d tau_fb / d q|`` [N m/rad], or None
    (the run's own :attr:`~compliant_ilc.ilc.result.LearningResult.stiffness_change`)."""
    sc = res.stiffness_change
    return None if sc is None else [sc["mean"], sc["max"]]


class ReproductionInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a reproduction; ``done`` of ``total`` scenario runs are kept in ``runs/``."""

    def __init__(self, done: int, total: int):
        super().__init__(f"reproduction interrupted: {done} of {total} scenario runs kept")
        self.done, self.total = done, total


def _work(scs):
    for sc in scs:
        for d in range(sc.draws):
            yield sc, d


def _run_item(item):
    sc, d = item
    return run_scenario(sc, d)


def _key(sc: Scenario, draw: int) -> str:
    return hashlib.sha1(f"{sc.name}#{draw}".encode()).hexdigest()[:16] + f"-{draw}"


def _spec(sc: Scenario) -> dict:
    return json.loads(json.dumps(asdict(sc)))


def _finished(runs: str, work) -> dict:
    """Scenario runs already in ``runs/`` whose scenario is unchanged, by key."""
    done = {}
    for sc, d in work:
        path = os.path.join(runs, _key(sc, d) + ".json")
        try:
            with open(path) as f:
                rec = json.load(f)
        except (OSError, ValueError):
            continue
        if rec.get("scenario") == _spec(sc) and rec.get("draw") == d and isinstance(rec.get("result"), dict):
            done[_key(sc, d)] = rec["result"]
    return done


def reproduce(
    outdir: str,
    *,
    only: str | None = None,
    jobs: int | None = None,
    quick: bool = False,
    stream=None,
    resume: bool = False,
    quiet: bool = False,
) -> str:
    """Run the scenarios of Sec. IV and write figures and ``REPRODUCTION.md`` to ``outdir``.

    Parameters
    ----------
    outdir : str
        Output directory (created; locked while the reproduction runs).
    only : str, optional
        Run only scenarios whose name contains this string.
    jobs : int, optional
        Worker processes; default, and at most, the usable cores (a larger number is capped,
        with a note on ``stream``). The workers end with this process.
    quick : bool
        Fewer iterations and uncertainty draws (a smoke run).
    stream : file, optional
        Where progress and notes go (default stderr).
    resume : bool
        Keep the scenario runs already finished in ``outdir/runs`` and run the rest; the
        selection (``quick``, ``only``) must be that of the interrupted reproduction.
    quiet : bool
        No progress messages.

    Returns
    -------
    str
        Path of the report.

    Raises
    ------
    ValueError
        For a bad argument, an output directory that cannot be written or is in use by another
        reproduction (``LockedError``), or nothing to resume.
    ReproductionInterrupted
        On Ctrl-C; the finished scenario runs stay in ``outdir/runs``.
    """
    stream = sys.stderr if stream is None else stream
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    scs = scenarios(quick=quick)
    if only:
        scs = [s for s in scs if only in s.name]
        if not scs:
            raise ValueError(f"only={only!r} matches no scenario")
    check_directory(outdir, "out")
    with DirectoryLock(outdir):
        return _reproduce(outdir, scs, only=only, jobs=jobs, quick=quick, stream=stream, resume=resume, quiet=quiet)


def _reproduce(outdir, scs, *, only, jobs, quick, stream, resume, quiet):
    runs = os.path.join(outdir, "runs")
    manifest_path = os.path.join(outdir, "reproduce.json")
    manifest = dict(version=__version__, quick=bool(quick), only=only)
    if resume:
        try:
            with open(manifest_path) as f:
                old = json.load(f)
        except (OSError, ValueError):
            raise ValueError(f"{outdir!r} holds no reproduction to resume (no readable reproduce.json)") from None
        if old != manifest:
            raise ValueError(f"the reproduction in {outdir!r} was run with {old}, not {manifest}: refusing to resume")
    else:
        if os.path.isdir(runs):
            for f in os.listdir(runs):
                if f.endswith(".json"):
                    with contextlib.suppress(OSError):
                        os.unlink(os.path.join(runs, f))
        atomic_json(manifest_path, manifest)
    os.makedirs(runs, exist_ok=True)
    work = list(_work(scs))
    # long jobs first for a better packing
    work.sort(key=lambda w: (w[0].config != "ours-tip", w[0].figure != "fig2"))
    order = {(sc.name, d): i for i, (sc, d) in enumerate(_work(scs))}
    done = _finished(runs, work) if resume else {}
    todo = [w for w in work if _key(*w) not in done]
    results: list[dict] = list(done.values())
    total = len(work)
    n_jobs, note = cap_jobs(jobs, len(todo))
    line = ProgressLine(stream, enabled=not quiet)
    if note and not quiet:
        stream.write(f"note: {note}\n")
    if done and not quiet:
        stream.write(f"resuming: {len(done)} of {total} scenario runs already finished\n")
    t0 = time.perf_counter()

    def keep(r):
        sc = next(s for s in scs if s.name == r["name"])
        atomic_json(
            os.path.join(runs, _key(sc, r["draw"]) + ".json"),
            dict(scenario=_spec(sc), draw=r["draw"], result=r),
            indent=None,
            strict=False,
        )
        results.append(r)
        line(f"[{len(results)}/{total}] {time.perf_counter() - t0:6.1f} s  {r['name']}", transient=True)

    try:
        run_pool(_run_item, todo, n_jobs, keep)
    except KeyboardInterrupt:
        line.done()
        raise ReproductionInterrupted(len(results), total) from None
    line.done()
    results.sort(key=lambda r: order.get((r["name"], r["draw"]), 0))
    elapsed = time.perf_counter() - t0
    atomic_json(
        os.path.join(outdir, "results.json"),
        dict(
            results=[{k: v for k, v in r.items() if k not in ("trace", "anim")} for r in results],
            scenarios=[asdict(s) for s in scs],
            elapsed_s=elapsed,
            quick=quick,
            resumed=len(done),
        ),
        indent=1,
        strict=False,
    )
    return write_report(outdir, scs, results, elapsed=elapsed, quick=quick, jobs=n_jobs, resumed=len(done))
