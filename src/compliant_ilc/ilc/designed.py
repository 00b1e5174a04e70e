"""The feedback that ``fb_gains="design"`` gives a run, and the learning check that chooses its output.

:func:`designed_feedback` designs the in-trial feedback on the sampled closed loop
(:func:`~compliant_ilc.analysis.design.feedback.design_feedback` with ``strategy="swing"``); with ``output="auto"``
every candidate output gets its own design, with several ``ff_gains`` of the paper's law every
design is paired with each, and :func:`learning_check` runs the run's own learner on the model
for each candidate, keeping the one whose swing-up came out best.
"""

from __future__ import annotations

import contextlib
import contextvars
import copy
import dataclasses
import functools
import hashlib
import math
import os
import pickle
import threading
import time
from collections import OrderedDict

import numpy as np

from .._files import atomic_write
from .._jit import sources_digest
from ..analysis.design.feedback import alpha_candidates, alpha_weights, design_feedback, qbmove_twin, scaled_feedback
from ..analysis.linear import upright_zeros
from ..simulate._parallel import in_threads
from ..simulate.plant import SimulatedArm
from ..simulate.trial import time_grid
from ..system.output import describe_output, output_matrix
from ..system.reference import MinimumJerk
from .base import Problem, get_method
from .guesses import initial_guess as make_initial_guess
from .run import LearningRun

__all__ = [
    "DESIGN_CACHE_SIZE",
    "DESIGN_MARGIN",
    "clear_design_cache",
    "clear_design_store",
    "design_store",
    "designed_feedback",
    "learning_check",
]

#: The share of beta that the designed feedback's mean stiffness change keeps on the design's models.
#: On the emulated qbMove arms the plant's trial changed the stiffness by up to 3% more than the
#: design's models did (the 30 deg, 0.35 kg row beyond Table I: 2.06 N m/rad for a design at
#: beta = 2); at 0.9 beta it changed it by 1.86.
DESIGN_MARGIN = 0.9


#: Designs that :func:`designed_feedback` keeps in the process, the most recently used first out
#: last: this many of its results, and as many of the designs of one output that they are made of.
DESIGN_CACHE_SIZE = 8
_designs_lock = threading.Lock()  # runs on several threads (a Dask worker's) share the kept designs
#: The directory where designs are kept for other processes too (:func:`design_store`), or None.
_store: contextvars.ContextVar[str | None] = contextvars.ContextVar("compliant_ilc_design_store", default=None)


class _Kept:
    """Results by key (pickled bytes): the last few in this process, and in the :func:`design_store`
    directory when one is set; a copy goes in and a copy comes out."""

    def __init__(self, kind: str):
        self.kind = kind
        self.items: OrderedDict[bytes, object] = OrderedDict()

    def get(self, key: bytes | None):
        if key is None:
            return None
        with _designs_lock:
            found = self.items.get(key)
            if found is not None:
                self.items.move_to_end(key)
        if found is None:
            found = self._load(key)
            if found is None:
                return None
            self._remember(key, found)
        return copy.deepcopy(found)

    def put(self, key: bytes | None, value) -> None:
        if key is None:
            return
        value = copy.deepcopy(value)
        self._remember(key, value)
        path = self._path(key)
        if path is not None:
            # a cache: a store that cannot be written leaves the run as it is
            with contextlib.suppress(OSError, pickle.PicklingError, TypeError, AttributeError):
                atomic_write(path, pickle.dumps((_check(key), value), protocol=pickle.HIGHEST_PROTOCOL))

    def clear(self) -> None:
        with _designs_lock:
            self.items.clear()

    def _remember(self, key: bytes, value) -> None:
        with _designs_lock:
            self.items[key] = value
            while len(self.items) > DESIGN_CACHE_SIZE:
                self.items.popitem(last=False)

    def _path(self, key: bytes) -> str | None:
        store = _store.get()
        if store is None:
            return None
        return os.path.join(store, f"{self.kind}-{hashlib.sha256(key).hexdigest()[:40]}.pickle")

    def _load(self, key: bytes):
        path = self._path(key)
        if path is None or not os.path.exists(path):
            return None
        try:
            with open(path, "rb") as f:
                check, value = pickle.load(f)
        except (OSError, EOFError, ValueError, TypeError, AttributeError, ImportError, pickle.UnpicklingError):
            return None  # unreadable: designed again (and written anew)
        return value if check == _check(key) else None


def _check(key: bytes) -> str:
    """A second digest of a key, kept in its file (the name is the first): the file is that key's
    (the key itself, with the reference and the first input, is most of a file's size)."""
    return hashlib.sha512(key).hexdigest()


_designs = _Kept("run")  # designed_feedback's results
_output_designs = _Kept("output")  # design_feedback's, one output each


def clear_design_cache() -> None:
    """Forget the designs :func:`designed_feedback` keeps in the process (the next run with
    ``fb_gains="design"`` designs anew, unless a :func:`design_store` holds its design)."""
    _designs.clear()
    _output_designs.clear()


@contextlib.contextmanager
def design_store(path: str | os.PathLike | None):
    """Keep the designs of the runs in this context in the directory ``path`` as well, and take them from there.

    Processes that share the directory share their designs: a campaign's workers design a case's
    feedback once for every law that designs it with the same arguments (the paper's law, the P-
    and PD-type laws on the designed output), and once for all the parameter cases of a law. A
    design is a deterministic function of its arguments, so a run gets the same numbers from a
    kept design as from its own. The files (``run-*.pickle``, ``output-*.pickle``, written
    atomically) are named by the sha256 of the arguments and of the package's sources, so a
    design of other code is not taken, and hold their sha512, checked when read; a file that
    cannot be read, or holds another key's design, is designed again. ``path``
    None: the process's own designs only. The directory is made when missing.
    """
    if path is None:
        yield
        return
    path = os.fspath(path)
    os.makedirs(path, exist_ok=True)
    token = _store.set(path)
    try:
        yield
    finally:
        _store.reset(token)


def clear_design_store(path: str | os.PathLike) -> None:
    """Delete the designs a :func:`design_store` kept in ``path`` (its ``run-*.pickle`` and
    ``output-*.pickle`` files; other files stay); nothing when ``path`` is not a directory."""
    path = os.fspath(path)
    if not os.path.isdir(path):
        return
    for name in os.listdir(path):
        if name.endswith(".pickle") and name.startswith((f"{_designs.kind}-", f"{_output_designs.kind}-")):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(os.path.join(path, name))


@functools.lru_cache(maxsize=1)
def _code() -> str:
    """The package's sources, as a design depends on them (:func:`compliant_ilc._jit.sources_digest`)."""
    return sources_digest(compiled_only=False)


def designed_feedback(
    nom,
    arm,
    output,
    *,
    tf,
    hold,
    dt,
    mode,
    bandwidth,
    fb_scale,
    initial_guess,
    method,
    options,
    seed,
    noise,
    lab,
    iterations,
    ff_choices=None,
    phase=None,
    beta=2.0,
):
    """``fb_gains="design"``: the design, and the gains, scale, output and options of the run it gives.

    With ``output="auto"`` each candidate weight alpha of ``y = q_1 + alpha (q_2 + ...)``
    (:func:`~compliant_ilc.analysis.design.feedback.alpha_candidates`) gets its own design; with
    ``ff_choices`` (several ``ff_gains`` triples of the paper's law) each design is paired with
    each triple. A learning check chooses among the pairs (:func:`learning_check`), and the
    returned options carry the chosen ``ff_gains``; the design's ``check`` lists it. ``beta``
    [N m/rad] is Proposition 1's bound on the stiffness change: the design keeps
    :data:`DESIGN_MARGIN` of it on its models, a margin for the plant it does not know.

    The design sees the arm only through the nominal model ``nom`` (and the plant's sizes and
    upright, for the output and the reference): every run of a campaign's parameter cases
    designs the same feedback. The process keeps the last :data:`DESIGN_CACHE_SIZE` designs,
    keyed by all of the arguments above but ``phase`` (compared as their pickled bytes), and
    returns a copy of a kept one with ``reused=True`` (:func:`clear_design_cache` forgets them).
    It keeps as many designs of one output, keyed by the arguments of
    :func:`~compliant_ilc.analysis.design.feedback.design_feedback`, which do not name the law:
    laws that design an output with the same arguments share its design, and run only their own
    learning check. :func:`design_store` keeps both kinds for other processes too.
    """
    key = _design_key(
        nom,
        (arm.n, arm.m),
        arm.upright(),
        output,
        (tf, hold, dt, mode, bandwidth, fb_scale, initial_guess, seed, noise, lab, iterations, ff_choices, beta),
        method,
        options,
    )
    kept = _designs.get(key)
    if kept is not None:
        if phase is not None:
            phase("reusing the design of an earlier run (same nominal model and settings)")
        d, *rest = kept
        return (dataclasses.replace(d, reused=True), *rest)
    if isinstance(output, str) and output == "auto":
        outputs = []
        for a in alpha_candidates(nom):  # distinct weights only (one link has a single output)
            w = alpha_weights(arm.n, a)
            if not any(np.array_equal(w, o) for o in outputs):
                outputs.append(w)
    else:
        C0 = output_matrix(arm, output)
        if C0.shape[0] != 1:
            raise ValueError(f"fb_gains='design' needs a single output, got {C0.shape[0]}")
        outputs = [C0[0]]
    t_start = time.perf_counter()
    t = time_grid(tf + hold, dt)
    found = []
    for i, w in enumerate(outputs):
        C = w[None, :]
        if phase is not None and len(outputs) > 1:
            phase(f"designing the feedback for output {i + 1} of {len(outputs)}: {describe_output(C)}")
        zeros = upright_zeros(nom, C)
        sign = -1.0 if zeros.size and float(np.max(zeros.real)) > 1e-9 else 1.0
        yd = MinimumJerk(y_i=tuple(C @ np.zeros(arm.n)), y_f=tuple(C @ arm.upright()), tf=tf, hold=hold)(t, 2)
        u0 = make_initial_guess(initial_guess, nom, C, yd)
        arguments = dict(
            strategy="swing",
            yd=yd,
            u0=u0,
            output=w,
            dt=dt,
            mode=mode,
            bandwidth=bandwidth,
            sign=sign,
            seed=seed,
            noise=noise,
            gamma="auto" if sign < 0 and get_method(method).feedback_option else "dinv",
            lab=lab,
            beta=beta * DESIGN_MARGIN,
        )
        # the design of one output does not depend on the law but through these arguments: laws
        # that design with the same ones share it
        okey = _pickled((nom, sorted(arguments.items())))
        d = _output_designs.get(okey)
        if d is None:
            d = design_feedback(nom, **arguments)
            _output_designs.put(okey, d)
        else:
            d = dataclasses.replace(d, reused=True)
            if phase is not None:
                phase(f"reusing an earlier run's design for output {describe_output(C)} (same model and arguments)")
        found.append((d, C, yd, u0))
    ffs = (None,) if ff_choices is None else tuple(tuple(float(x) for x in g) for g in ff_choices)
    pairs = [(i, ff) for i in range(len(found)) for ff in ffs]
    if len(pairs) > 1:
        trials = min(iterations, _CHECK_TRIALS)

        def one_check(i, ff):
            d, C, yd, u0 = found[i]
            return learning_check(
                nom,
                C,
                yd,
                u0,
                d.feedback,
                trials=trials,
                method=method,
                options=options if ff is None else dataclasses.replace(options, ff_gains=ff),
                tf=tf,
                dt=dt,
                mode=mode,
                bandwidth=bandwidth,
                fb_scale=fb_scale,
                lab=lab,
                noise=noise,
                seed=seed,
            )

        what = "outputs" if ffs == (None,) else ("feedforward gains" if len(found) == 1 else "outputs and gains")
        if phase is not None:
            phase(f"learning checks of {len(pairs)} {what}: {trials} trials each on two models")

        def done(count):
            if phase is not None and count < len(pairs):
                phase(f"learning checks: {count} of {len(pairs)} done")

        # the checks are independent, seeded runs: on threads, each the same numbers as alone
        check = in_threads(one_check, pairs, done)
        # Proposition 1 first, then what the learning made of the swing-up
        k = min(range(len(pairs)), key=lambda c: (not found[pairs[c][0]][0].within_beta, check[c][-1]))
        ff = pairs[k][1]
        if ff is not None:
            options = dataclasses.replace(options, ff_gains=ff)
        d = dataclasses.replace(
            found[pairs[k][0]][0],
            check=tuple((_alpha(found[i][0].weights), g, *c) for (i, g), c in zip(pairs, check, strict=True)),
            check_trials=trials,
            ff_gains=ff,
            evaluated=sum(f[0].evaluated for f in found),
            elapsed=time.perf_counter() - t_start,
            reused=all(f[0].reused for f in found),
        )
    else:
        d = found[0][0]
    fb = d.feedback
    out = [float(x) for x in d.weights] if isinstance(output, str) and output == "auto" else output
    result = (d, fb.gains, fb_scale * fb.scale, out, _with_feedback(options, method, fb, fb_scale))
    _designs.put(key, result)
    return result


def _design_key(nom, sizes, upright, output, settings, method, options) -> bytes | None:
    """The pickled bytes of what a design depends on; None when one of them cannot be pickled
    (that run is designed, not kept). The law enters by its registered object, so a law
    registered anew under the same name is another key; in a :func:`design_store` by its name."""
    law = get_method(method)
    build = law.build
    who = (method, getattr(build, "__module__", ""), getattr(build, "__qualname__", "")) if _store.get() else id(law)
    return _pickled((nom, sizes, np.asarray(upright, dtype=float), output, settings, who, options))


def _pickled(parts) -> bytes | None:
    """``parts`` and the package's sources as pickled bytes (None when ``parts`` cannot be pickled)."""
    try:
        return pickle.dumps((_code(), parts), protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, TypeError, AttributeError):
        return None


def _alpha(w) -> float:
    """The weight alpha of ``y = q_1 + alpha (q_2 + ...)`` (NaN for one link)."""
    w = np.ravel(w)
    return float(w[1] / w[0]) if w.size > 1 else math.nan


def _with_feedback(options, method, fb, fb_scale):
    """The options of a law that takes its in-trial feedback as an option (``Method.feedback_option``,
    the norm-optimal method's ``feedback``), with its ``"auto"`` replaced by the designed feedback
    ``fb`` (scaled by ``fb_scale``, a constant Gamma too; ``"none"`` for 0); other options as they are
    (the paper's law builds its feedback from the gains, scale and model of the :class:`Problem`)."""
    name = get_method(method).feedback_option
    if name is None or getattr(options, name, None) != "auto":
        return options
    chosen = scaled_feedback(fb, fb_scale) if fb_scale != 1.0 else fb
    return dataclasses.replace(options, **{name: "none" if fb_scale == 0.0 else chosen})


#: At most this many trials in the learning check that chooses the designed output.
_CHECK_TRIALS = 15
#: Parameter spread of the check's second arm (the design's draws: ``design_models``).
_CHECK_UNCERTAINTY = 0.1
#: The check's tolerances, those of :meth:`LearningResult.swung_up`: RMS [rad], end |q - q_up| [rad], end |qd| [rad/s].
_CHECK_TOL = (1e-2, 0.05, 0.1)


def learning_check(
    nom, C, yd, u0, feedback, *, trials, method, options, tf, dt, mode, bandwidth, fb_scale, lab, noise, seed
) -> tuple:
    """The swing-up that ``trials`` trials of the run's own learner make on the arm the nominal stands for.

    The arm is the qbMove twin for the linear-springs model of a qbMove arm
    (:func:`~compliant_ilc.analysis.design.feedback.qbmove_twin`), else the nominal itself, and a
    draw of +-10% of its parameters around it (seeded by ``seed``); the trials run with the
    designed feedback, the laboratory and the noise of the run. Returns, for the worse of the two,
    ``(rms, end_q, end_qd, score)`` of the last trial: the RMS over the transition [rad], the largest
    ``|q - q_up|`` [rad] and ``|qd|`` [rad/s] at its end, and the largest of the three over its
    tolerance of :meth:`LearningResult.swung_up` (below 1: it swung up). inf when a trial leaves the
    bounds or the learning cannot be set up.

    The design judges the feedback on the first trial; this judges what the learning makes of it,
    which differs between outputs where the feedback's requirements do not: on the emulated qbMove
    experiments, outputs far from the actuated joint met every requirement of the design and then
    diverged after three to eight trials, or tracked and ended moving.
    """
    bad = (math.inf, math.inf, math.inf, math.inf)
    law = get_method(method)
    problem = Problem(
        nominal=nom,
        C=C,
        yd=yd,
        dt=dt,
        tf=tf,
        u0=u0,
        fb_gains=feedback.gains,
        fb_scale=fb_scale * feedback.scale,
        mode=mode,
        bandwidth=bandwidth,
        lab=lab,
        fb_model=feedback.model,
    )
    options = _with_feedback(options, method, feedback, fb_scale)
    twin = qbmove_twin(nom)
    arm = nom if twin is None else twin
    worst = (0.0, 0.0, 0.0, -math.inf)
    # the arm and a draw of +-10% around it (the design's uncertainty): the worst of the two
    for p in (arm, arm.perturbed(np.random.default_rng(seed), _CHECK_UNCERTAINTY)):
        try:
            setup = law.build(problem, options)
            plant = SimulatedArm(
                p, reference=yd, dt=dt, output=C, feedback=setup.feedback, nominal=nom, noise=noise, seed=seed, lab=lab
            )
            # the run's own loop, without its stop on growth (the score tells a diverging candidate)
            res = LearningRun(
                plant,
                setup.learner,
                C=C,
                yd=yd,
                tf=tf,
                iterations=trials,
                nominal=nom,
                feedback=setup.feedback,
                arm=p,
                settle=0.0,
                divergence_factor=math.inf,
                diagnostics=[],
                config={},
                method=method,
                keep="ends",
            ).run()
        except ValueError:
            return bad
        if res.diverged:  # a trial left the bounds, or an update failed
            return bad
        rms, end_q, end_qd = float(res.rms[-1]), res.upright_error, res.velocity_error
        score = max(rms / _CHECK_TOL[0], end_q / _CHECK_TOL[1], end_qd / _CHECK_TOL[2])
        if score > worst[-1]:
            worst = (rms, end_q, end_qd, score)
    return worst
