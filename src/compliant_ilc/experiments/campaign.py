"""Campaigns: method x case x draw runs of a study on a local process pool or a Dask cluster.

:func:`run_campaign` runs every (method, case, draw) of a :class:`~.studies.Study` as one
:func:`~compliant_ilc.swing_up` (:func:`run_one`), streams one row per finished run to
``runs.csv`` (written and flushed at once, so an interrupt keeps the finished rows and
``resume=True`` skips them), then writes ``scores.json`` (per method the fraction of runs swung
up, i.e. final RMS <= 1e-2 rad with the whole state at the upright; also per case category)
and figures. A run that diverges is a row with ``swung_up`` false; a run that raises is a row
with its error in the ``error`` column. The seeds of a run are fixed by its case and draw, so
the local pool and a Dask cluster give the same numbers.

The engine is :func:`~.pool.run_pool` (local processes), or, with ``scheduler=ADDRESS``, a
``distributed.Client`` on a running Dask scheduler: each run is a task with ``retries`` (a lost
worker costs only its runs, which are rerun elsewhere) and the ``worker`` column names the Dask
worker of each row. Dask is an optional extra (``pip install 'compliant-ilc[cluster]'``).
"""

from __future__ import annotations

import contextlib
import csv
import functools
import json
import math
import os
import time
import warnings
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._files import DirectoryLock, atomic_json, check_directory
from .._progress import ProgressLine
from ..ilc import AssumptionWarning, SwingUpSpec, get_method, swing_up
from ..ilc.designed import clear_design_store, design_store
from ..model import ArmParams
from ..simulate.disturbance import InputDisturbance
from .pool import cap_jobs, run_pool
from .reproduce import _stiffness
from .studies import Case, Study, get_study

__all__ = [
    "COLUMNS",
    "CampaignInterrupted",
    "CampaignResult",
    "CampaignRun",
    "SchedulerLost",
    "run_campaign",
    "run_one",
    "scores",
]

#: The folder of a campaign's directory where its local workers keep the feedback designs
#: (:func:`~compliant_ilc.ilc.designed.design_store`).
DESIGNS = "designs"

#: Columns of ``runs.csv``, in order.
COLUMNS = (
    "method",
    "case",
    "category",
    "draw",
    "final_rms",
    "iterations_to_1e-3",
    "swung_up",
    "stiffness",
    "max_u",
    "elapsed",
    "worker",
    "error",
)

#: Tolerance of a swing-up in the scores [rad] (final RMS over [0, t_f]).
SCORE_RMS = 1e-2

#: The most runs one campaign plans (its list of runs is built before the first one starts).
MAX_RUNS = 1_000_000

#: Times a Dask task is retried after its worker was lost.
RETRIES = 2

#: Seconds to reach a Dask scheduler (connection, handshake, first answer) and, once connected,
#: to reconnect to it after the connection was lost before the campaign stops.
CONNECT_TIMEOUT = 10.0


class CampaignInterrupted(KeyboardInterrupt):
    """Ctrl-C during a campaign; the finished rows are in ``runs.csv``. ``done`` of ``total`` runs."""

    def __init__(self, done: int, total: int, out: str):
        super().__init__(f"interrupted after {done} of {total} runs")
        self.done, self.total, self.out = done, total, out


class SchedulerLost(RuntimeError):
    """The Dask scheduler went away during a campaign; the finished rows are in ``runs.csv``.

    Attributes ``done``, ``total`` and ``out`` as :class:`CampaignInterrupted`; ``reason`` is what
    distributed said.
    """

    def __init__(self, reason: str, done: int = 0, total: int = 0, out: str = ""):
        super().__init__(f"lost the Dask scheduler after {done} of {total} runs ({reason})")
        self.reason, self.done, self.total, self.out = reason, done, total, out


def _lab_class():
    """The laboratory effects' class when the simulator has them (``swing_up(lab=...)``), else None."""
    try:
        from ..system import lab
    except ImportError:
        return None
    return getattr(lab, "Lab", None)


@dataclass(frozen=True)
class CampaignRun:
    """One run of a campaign: a method on a case with a draw (picklable; the unit of work).

    Attributes
    ----------
    method : str
        Registered learning law.
    output : str or tuple
        The output it tracks.
    case : Case
    draw : int
        Seeds the run (``run.seed`` of its spec: model draw, noise) and the perturbation pulses.
    settings : dict
        The study's shared swing_up keywords (``dofs`` picks the paper arm, default 2).
    """

    method: str
    output: Any
    case: Case
    draw: int
    settings: dict = field(default_factory=dict)

    @property
    def key(self) -> tuple[str, str, int]:
        """``(method, case, draw)``, the identity of a row."""
        return (self.method, self.case.name, self.draw)

    def spec(self) -> SwingUpSpec:
        """The run's :class:`~compliant_ilc.SwingUpSpec`: the paper arm of ``dofs`` links with the
        case's parameters scaled, the unscaled arm as the controller's model, the study's settings,
        the case's options and laboratory, the draw as the seed."""
        settings = dict(self.settings)
        dofs = int(settings.pop("dofs", 2))
        nominal = ArmParams.paper(dofs)
        arm = nominal
        c = self.case
        if c.scale:
            arm = arm.replace(**{p: tuple(float(v) * f for v in getattr(arm, p)) for p, f in c.scale.items()})
        kw = {**settings, **c.options}
        kw.update(method=self.method, output=self.output, seed=self.draw, nominal=nominal)
        if c.gain != 1.0:
            kw.update(get_method(self.method).learning_gain(c.gain))
        if c.perturbation > 0:
            seed = zlib.crc32(f"{c.name}:{self.draw}".encode())
            kw["disturbance"] = InputDisturbance(amplitude=c.perturbation, seed=seed)
        if c.lab:
            lab = _lab_class()
            if lab is None:
                raise ValueError(f"case {c.name!r} needs laboratory effects, which this simulator does not have")
            kw["lab"] = lab(**c.lab)
        return SwingUpSpec.from_keywords(arm, **kw)


def _worker_name() -> str:
    import sys

    if "distributed" in sys.modules:
        try:
            from distributed import get_worker

            w = get_worker()
            return str(w.name if w.name is not None else w.address)
        except (ValueError, ImportError, AttributeError):
            pass
    return f"local:{os.getpid()}"


def run_one(run: CampaignRun, designs: str | None = None) -> dict:
    """Run one (method, case, draw) and return its row (``COLUMNS``); never raises for a failed run.

    ``designs``: a directory where the feedback designs are kept for the other runs, and taken
    from (:func:`~compliant_ilc.ilc.designed.design_store`; the same numbers as designing anew).
    """
    t0 = time.perf_counter()
    row: dict[str, Any] = dict(method=run.method, case=run.case.name, category=run.case.category, draw=run.draw)
    try:
        spec = run.spec()
        with warnings.catch_warnings(), design_store(designs):
            warnings.simplefilter("ignore", AssumptionWarning)
            warnings.simplefilter("ignore", RuntimeWarning)
            res = swing_up(spec)
        rms = float(res.rms[-1]) if res.rms.size else math.nan
        st = _stiffness(res)
        row.update(
            final_rms=rms,
            **{"iterations_to_1e-3": res.iterations_to(1e-3)},
            swung_up=bool(res.swung_up(rms_tol=SCORE_RMS)),
            stiffness=None if st is None else float(st[1]),
            max_u=float(np.max(res.max_u)) if res.max_u.size else math.nan,
            error="" if not res.diverged else f"diverged: {res.stop_reason}",
        )
    except (ValueError, TypeError, ArithmeticError, np.linalg.LinAlgError) as exc:
        row.update(
            final_rms=math.nan,
            **{"iterations_to_1e-3": None},
            swung_up=False,
            stiffness=None,
            max_u=math.nan,
            error=f"{type(exc).__name__}: {exc}",
        )
    row.update(elapsed=time.perf_counter() - t0, worker=_worker_name())
    return row


# ---------------------------------------------------------------------------------------------
# rows on disk


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    return str(v).replace("\n", " ")


def _parse(row: dict) -> dict:
    def num(s):
        return math.nan if s in ("", "nan") else float(s)

    return dict(
        method=row["method"],
        case=row["case"],
        category=row["category"],
        draw=int(row["draw"]),
        final_rms=num(row["final_rms"]),
        **{"iterations_to_1e-3": int(row["iterations_to_1e-3"]) if row["iterations_to_1e-3"] else None},
        swung_up=row["swung_up"] == "true",
        stiffness=None if row["stiffness"] == "" else num(row["stiffness"]),
        max_u=num(row["max_u"]),
        elapsed=num(row["elapsed"]),
        worker=row["worker"],
        error=row.get("error") or "",
    )


def read_rows(path: str) -> list[dict]:
    """The complete rows of a ``runs.csv`` (a last line cut off by an interrupt is dropped)."""
    if not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        text = f.read()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(text.splitlines())
    if reader.fieldnames is None:
        return []
    if tuple(reader.fieldnames) != COLUMNS:
        raise ValueError(f"{path!r} is not a campaign's runs.csv (columns {reader.fieldnames})")
    rows: dict[tuple, dict] = {}  # a run written twice counts once (the later row)
    for line, r in enumerate(reader, start=2):
        try:
            if None in r or any(v is None for v in r.values()):
                raise ValueError("it does not have one value per column")
            row = _parse(r)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path!r}: line {line} is damaged ({exc}); remove it to resume") from None
        rows[(row["method"], row["case"], row["draw"])] = row
    return list(rows.values())


class _RowWriter:
    """Appends rows to ``runs.csv``, each flushed and synced to disk before the next."""

    def __init__(self, path: str, fresh: bool):
        if fresh or not os.path.exists(path):
            with open(path, "w", newline="") as f:
                csv.writer(f).writerow(COLUMNS)
        else:  # drop a line cut off by an interrupt
            with open(path, "rb+") as f:
                data = f.read()
                if data and not data.endswith(b"\n"):
                    f.truncate(data.rfind(b"\n") + 1)
        self._f = open(path, "a", newline="")  # noqa: SIM115 - closed in close()
        self._w = csv.writer(self._f)

    def write(self, row: dict) -> None:
        self._w.writerow([_cell(row.get(c)) for c in COLUMNS])
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


# ---------------------------------------------------------------------------------------------
# scores


def _score(rows: list[dict]) -> dict:
    n = len(rows)
    ok = sum(1 for r in rows if r["swung_up"])
    errors = sum(1 for r in rows if r["error"] and not r["error"].startswith("diverged"))
    rms = [r["final_rms"] for r in rows if r["swung_up"]]
    return dict(
        runs=n,
        swung_up=ok,
        score=ok / n if n else math.nan,
        errors=errors,
        median_rms_swung_up=float(np.median(rms)) if rms else None,
    )


def scores(rows: list[dict]) -> dict:
    """Per method: the fraction of runs swung up (and per case category), from campaign rows."""
    out: dict[str, dict] = {}
    for m in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == m]
        cats = {c: _score([r for r in mine if r["category"] == c]) for c in dict.fromkeys(r["category"] for r in mine)}
        out[m] = {**_score(mine), "categories": cats}
    return out


@dataclass
class CampaignResult:
    """A finished campaign.

    Attributes
    ----------
    study : Study
    rows : list of dict
        Every run's row (``COLUMNS``), those of a resumed campaign included.
    scores : dict
        ``scores`` of the rows.
    out : str
        The output directory.
    elapsed : float
        Wall time of this invocation [s].
    workers : int
        Local worker processes (0 on a Dask cluster).
    skipped : list of str
        Cases left out, with the reason (laboratory effects the simulator does not have).
    """

    study: Study
    rows: list
    scores: dict
    out: str
    elapsed: float
    workers: int = 0
    skipped: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """``scores.json``: the study, the scores per method and category, the run counts."""
        return dict(
            study=self.study.name,
            runs=len(self.rows),
            score_rms=SCORE_RMS,
            elapsed=self.elapsed,
            workers=self.workers,
            skipped=list(self.skipped),
            methods=self.scores,
        )

    def summary(self) -> str:
        """The scores as a table: methods by categories (fraction swung up, runs)."""
        cats = list(dict.fromkeys(c for s in self.scores.values() for c in s["categories"]))
        w = max([len("method")] + [len(m) for m in self.scores])
        head = f"{'method':<{w}}  {'all':>11}" + "".join(f"  {c[:14]:>14}" for c in cats)
        lines = [f"campaign {self.study.name}: {len(self.rows)} runs, score = fraction swung up (RMS <= 1e-2 rad)"]
        lines += [head, "-" * len(head)]
        for m, s in self.scores.items():
            cell = f"{s['score']:.2f} ({s['runs']})"
            row = f"{m:<{w}}  {cell:>11}"
            for c in cats:
                cs = s["categories"].get(c)
                cell = "" if cs is None else f"{cs['score']:.2f} ({cs['runs']})"
                row += f"  {cell:>14}"
            lines.append(row)
        for note in self.skipped:
            lines.append(f"not run: {note}")
        return "\n".join(lines)

    def plot(self):
        """Scores per method and category (:func:`~compliant_ilc.plots.plot_campaign_scores`)."""
        from ..plots import plot_campaign_scores

        return plot_campaign_scores(self.scores)

    def gain_grids(self) -> dict:
        """Per method of a gain-grid study: ``(grid, fb_scales, gains)`` of the fraction swung up."""
        by_name = {c.name: c for c in self.study.cases}
        fbs = sorted({float(c.options.get("fb_scale", 1.0)) for c in self.study.cases})
        gs = sorted({float(c.gain) for c in self.study.cases})
        out = {}
        for m in self.scores:
            grid = np.full((len(fbs), len(gs)), np.nan)
            cnt = np.zeros_like(grid)
            for r in self.rows:
                c = by_name.get(r["case"])
                if r["method"] != m or c is None:
                    continue
                i, j = fbs.index(float(c.options.get("fb_scale", 1.0))), gs.index(float(c.gain))
                grid[i, j] = (0.0 if cnt[i, j] == 0 else grid[i, j]) + float(r["swung_up"])
                cnt[i, j] += 1
            out[m] = (np.where(cnt > 0, grid / np.maximum(cnt, 1), np.nan), fbs, gs)
        return out


# ---------------------------------------------------------------------------------------------
# the campaign


def plan(study: Study, methods=None, draws: int | None = None) -> tuple[list[CampaignRun], list[str]]:
    """The runs of a campaign (method-major), and the cases left out with the reason.

    Each method's spec on each case is built once here (its first draw), so that a study whose
    settings or cases a run cannot take is refused (ValueError naming the case) before any run.
    """
    methods = tuple(study.methods if methods is None else methods)
    if not methods:
        raise ValueError("methods must name at least one learning method")
    for m in methods:
        get_method(m)  # ValueError naming the known ones
    draws = study.draws if draws is None else draws
    if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
        raise ValueError(f"draws must be a positive integer, got {draws!r}")
    have_lab = _lab_class() is not None
    skipped = []
    cases = []
    for c in study.cases:
        if c.lab and not have_lab:
            skipped.append(f"case {c.name} (laboratory effects {', '.join(c.lab)}: not in this simulator)")
            continue
        cases.append(c)
    if not cases:
        raise ValueError(f"study {study.name!r} has no case this simulator can run")
    settings = study.run_settings()
    total = len(methods) * sum(draws if c.stochastic else 1 for c in cases)
    if total > MAX_RUNS:
        raise ValueError(
            f"the campaign would make {total} runs ({len(methods)} methods, {len(cases)} cases, {draws} draws of "
            f"the stochastic ones); at most {MAX_RUNS}: fewer draws or cases"
        )
    runs = [
        CampaignRun(m, study.output_of(m), c, d, settings)
        for m in methods
        for c in cases
        for d in range(draws if c.stochastic else 1)
    ]
    for r in runs:
        if r.draw == 0:
            try:
                r.spec()
            except (TypeError, ValueError) as exc:
                raise ValueError(f"study {study.name!r}, case {r.case.name!r}, method {r.method!r}: {exc}") from None
    return runs, skipped


def _scheduler_identity(scheduler: str, timeout: float) -> dict:
    """What the Dask server at ``scheduler`` says it is (its ``identity``), within ``timeout`` seconds.

    ``distributed.comm.connect`` bounds the TCP connection by its timeout but not the handshake
    after it, which waits for as long as a listener that is not a Dask server stays silent; here the
    connection, the handshake and the question share one deadline. Raises ``TimeoutError`` when it
    is not met, ``OSError`` when nothing listens, and whatever the comm raises on bytes that are not
    Dask's (``MemoryError`` for a frame length read from garbage, ``ValueError``, ...).
    """
    import asyncio
    from concurrent.futures import ThreadPoolExecutor

    from distributed.comm import connect
    from distributed.security import Security

    async def ask() -> dict:
        comm = await connect(scheduler, timeout=timeout, **Security().get_connection_args("client"))
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded() -> dict:
        return await asyncio.wait_for(ask(), timeout)

    # a thread of its own: the caller may be running an event loop (a notebook)
    pool = ThreadPoolExecutor(1, thread_name_prefix="compliant-ilc-probe")
    try:
        return pool.submit(asyncio.run, bounded()).result(timeout + 5.0)
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _connect(scheduler: str, timeout: float | None = None):
    """A ``distributed.Client`` on ``scheduler``; ValueError naming it when Dask is missing, nothing
    answers there within ``timeout`` seconds (:data:`CONNECT_TIMEOUT`), or what answers is not a Dask
    scheduler."""
    timeout = CONNECT_TIMEOUT if timeout is None else timeout
    try:
        import dask
        from distributed import Client
    except ImportError:
        raise ValueError(
            "scheduler needs Dask distributed (install the extra: pip install 'compliant-ilc[cluster]')"
        ) from None
    from distributed.comm import get_address_host_port, parse_address
    from distributed.comm.registry import get_backend

    try:
        if not isinstance(scheduler, str) or not scheduler.strip():
            raise ValueError("it is empty")
        scheme = parse_address(scheduler)[0]
        get_backend(scheme)
        if scheme != "inproc":  # a scheduler in this process (a LocalCluster without processes)
            get_address_host_port(scheduler)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"scheduler must be an address such as tcp://host:8786, got {scheduler!r} ({exc})") from None
    try:
        ident = _scheduler_identity(scheduler, timeout)
    except TimeoutError:
        raise ValueError(f"scheduler {scheduler!r} does not answer as a Dask scheduler within {timeout:g} s") from None
    except OSError as exc:
        raise ValueError(f"scheduler {scheduler!r} is unreachable: {exc}") from None
    except Exception as exc:  # bytes that are not Dask's: MemoryError, ValueError, msgpack errors ...
        raise ValueError(
            f"scheduler {scheduler!r} is not a Dask scheduler (it answered with something else: {type(exc).__name__})"
        ) from None
    kind = ident.get("type") if isinstance(ident, dict) else None
    if kind != "Scheduler":
        raise ValueError(
            f"scheduler {scheduler!r} is not a Dask scheduler (it answered as {kind or 'something else'!s})"
        )
    try:
        with dask.config.set({"distributed.comm.timeouts.connect": f"{timeout}s"}):
            return Client(scheduler, timeout=f"{timeout}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise ValueError(f"scheduler {scheduler!r} is unreachable: {exc}") from None


def _on_dask(client, specs, on_row):
    """Run ``specs`` as tasks of ``client`` and hand each row to ``on_row`` as it finishes.

    Raises :class:`SchedulerLost` when the connection to the scheduler is lost (the client gives
    up after its timeout, cancelling the tasks not yet finished).
    """
    from concurrent.futures import CancelledError

    from distributed import as_completed

    futures = client.map(
        run_one, specs, retries=RETRIES, pure=False, key=[f"run-{m}-{c}-{d}" for (m, c, d) in (s.key for s in specs)]
    )
    try:
        for fut in as_completed(futures):
            on_row(fut.result())
    except (CancelledError, OSError) as exc:
        if client.status == "running":
            raise
        raise SchedulerLost(str(exc).splitlines()[0] if str(exc) else type(exc).__name__) from None
    except BaseException:
        if client.status == "running":
            client.cancel(futures)
        raise


def run_campaign(
    study: Study | str,
    *,
    out: str,
    methods=None,
    draws: int | None = None,
    jobs: int | None = None,
    resume: bool = False,
    scheduler: str | None = None,
    stream=None,
    quiet: bool = False,
    plots: bool = True,
) -> CampaignResult:
    """Run a campaign and write ``runs.csv``, ``scores.json``, ``campaign.json`` and figures in ``out``.

    The local workers keep their feedback designs in ``out/designs`` (``DESIGNS``), where the
    other workers find them: a design is made once for every run that needs it with the same
    arguments, with the numbers it would have anew. A campaign that is not resumed starts that
    folder empty.

    Parameters
    ----------
    study : Study or str
        A study, or the name of a built-in one (``"robustness"``, ``"gains"``) or a ``.toml`` file.
    out : str
        Output directory (created; locked while the campaign runs).
    methods : sequence of str, optional
        Registered methods to run (default: the study's).
    draws : int, optional
        Draws of each stochastic case (default: the study's); a deterministic case runs once.
    jobs : int, optional
        Local worker processes (default and at most: the usable cores; ``cap_jobs``).
    resume : bool
        Keep the rows already in ``out/runs.csv`` (same study) and run only the others.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``): run there instead of locally. One that
        does not answer as a Dask scheduler within ``CONNECT_TIMEOUT`` (10 s) is refused.
    stream : file, optional
        Progress lines (rows done / total, ETA); default none.
    quiet : bool
        No progress.
    plots : bool
        Write the figures.

    Raises
    ------
    ValueError
        Before any run: an unknown method or study, a study file that does not parse, an
        unreachable scheduler, a directory in use, ``resume`` of another study or of a directory
        that holds no campaign.
    CampaignInterrupted
        On Ctrl-C, after the finished rows were written.
    SchedulerLost
        When the Dask scheduler goes away mid-campaign and does not come back within
        ``CONNECT_TIMEOUT`` (10 s), after the finished rows were written.
    """
    t0 = time.perf_counter()
    if not isinstance(study, Study):
        study = get_study(study)
    specs, skipped = plan(study, methods, draws)
    if resume and not any(os.path.exists(os.path.join(out, f)) for f in ("campaign.json", "runs.csv")):
        raise ValueError(f"out {os.fspath(out)!r} holds no campaign to resume (no campaign.json or runs.csv there)")
    out = check_directory(out, "out")
    csv_path = os.path.join(out, "runs.csv")
    meta_path = os.path.join(out, "campaign.json")
    quiet_dask = _QuietDistributed() if scheduler is not None and _have_distributed() else contextlib.nullcontext()
    with quiet_dask:
        return _run(study, specs, skipped, out, csv_path, meta_path, t0, scheduler, jobs, resume, stream, quiet, plots)


def _have_distributed() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


class _QuietDistributed:
    """distributed's own log records (its reconnection attempts, the tracebacks of a lost
    scheduler) kept off stderr while a campaign runs; the campaign says in one line what happened."""

    def __enter__(self):
        import logging

        import distributed  # noqa: F401 - configures its loggers, each with a level of its own

        names = ["distributed"] + [n for n in logging.root.manager.loggerDict if n.startswith("distributed.")]
        self._levels = {n: logging.getLogger(n).level for n in names}
        for n in names:
            logging.getLogger(n).setLevel(logging.CRITICAL)
        return self

    def __exit__(self, *exc):
        import logging

        for n, level in self._levels.items():
            logging.getLogger(n).setLevel(level)
        return False


def _run(
    study: Study,
    specs: list[CampaignRun],
    skipped: list[str],
    out: str,
    csv_path: str,
    meta_path: str,
    t0: float,
    scheduler: str | None,
    jobs: int | None,
    resume: bool,
    stream,
    quiet: bool,
    plots: bool,
) -> CampaignResult:
    """The campaign after its plan: connect, lock ``out``, run what is not done yet, write the results."""
    client = _connect(scheduler) if scheduler is not None else None
    try:
        with DirectoryLock(out):
            done_rows: list[dict] = []
            if resume:
                if os.path.exists(csv_path) and not os.path.exists(meta_path):
                    raise ValueError(
                        f"{out!r} holds a runs.csv but no campaign.json: which study it is cannot be told, "
                        "so it is not resumed"
                    )
                if os.path.exists(meta_path):
                    try:
                        with open(meta_path) as f:
                            prev = json.load(f).get("study", {}).get("name")
                    except (OSError, ValueError, AttributeError):
                        raise ValueError(f"{meta_path!r} is not a readable campaign.json") from None
                    if prev != study.name:
                        raise ValueError(
                            f"out holds a campaign of study {prev!r}, not {study.name!r}: cannot resume it"
                        )
                done_rows = read_rows(csv_path)
            atomic_json(meta_path, dict(study=study.to_dict(), methods=sorted({s.method for s in specs})))
            have = {(r["method"], r["case"], r["draw"]) for r in done_rows}
            todo = [s for s in specs if s.key not in have]
            wanted = {s.key for s in specs}
            rows = [r for r in done_rows if (r["method"], r["case"], r["draw"]) in wanted]
            total = len(specs)
            workers = 0
            if client is None:
                workers, note = cap_jobs(jobs, len(todo))
                if note and stream is not None and not quiet:
                    stream.write(f"compliant-ilc campaign: {note}\n")
            line = ProgressLine(stream, enabled=not quiet)
            start = time.perf_counter()
            first = len(rows)
            writer = _RowWriter(csv_path, fresh=not resume)
            designs = os.path.join(out, DESIGNS)
            if not resume:
                clear_design_store(designs)

            def on_row(row):
                writer.write(row)
                rows.append(row)
                n = len(rows) - first
                eta = (time.perf_counter() - start) / n * (len(todo) - n)
                ok = sum(1 for r in rows if r["swung_up"])
                line(
                    f"campaign {study.name}: {len(rows)}/{total} runs, {ok} swung up, "
                    f"last {row['method']} {row['case']} #{row['draw']}, ETA {eta:.0f} s",
                    transient=n < len(todo),
                )

            try:
                if client is not None:
                    _on_dask(client, todo, on_row)
                else:
                    # the workers share their designs through the campaign's directory
                    run_pool(functools.partial(run_one, designs=designs), todo, workers, on_row)
            except KeyboardInterrupt:
                line.done()
                raise CampaignInterrupted(len(rows), total, out) from None
            except SchedulerLost as exc:
                line.done()
                raise SchedulerLost(exc.reason, len(rows), total, out) from None
            finally:
                writer.close()
            line.done()
            res = CampaignResult(
                study=study,
                rows=rows,
                scores=scores(rows),
                out=out,
                elapsed=time.perf_counter() - t0,
                workers=workers,
                skipped=skipped,
            )
            atomic_json(os.path.join(out, "scores.json"), res.to_dict(), strict=False)
            if plots:
                _write_figures(res)
            return res
    finally:
        if client is not None:
            client.close()


def _write_figures(res: CampaignResult) -> None:
    from ..plots import plot_gain_grid

    fig = res.plot()
    fig.savefig(os.path.join(res.out, "scores.png"), dpi=110)
    if any(c.gain != 1.0 for c in res.study.cases):
        for m, (grid, fbs, gs) in res.gain_grids().items():
            fig = plot_gain_grid(grid, fbs, gs, title=m)
            fig.savefig(os.path.join(res.out, f"gains_{m}.png"), dpi=110)
