"""The analysis report, its structured findings and the diagnostic sentences printed before a learning run."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import plots
from .._checks import finite_float, float_tuple
from .._limits import MAX_DOFS, analysis_bytes, require_memory
from ..model.params import ArmParams
from ..system.feedback import Feedback
from ..system.output import output_matrix
from ..system.reference import MinimumJerk
from ._results import (
    Summarized,
    _floats,
    _fmt_ev,
    _fmt_evs,
    _fmt_gains,
    _fmt_stiffness,
    _fmt_within,
    _num,
    _pairs,
    within_beta,
)
from .assumptions import Assumption6, Gershgorin, check_assumption6, gershgorin
from .conditions import decoupling_along
from .design.feedback import FeedbackDesign, design_feedback
from .design.output import OutputDesign, design_output, straight_path
from .linear import (
    STABILITY_TOL,
    ClosedLoop,
    Linearization,
    ZeroDynamics,
    _as_feedback,
    _check_arm,
    _gamma_text,
    closed_loop,
    linearize,
    relative_degree,
    zero_dynamics,
)


# ---------------------------------------------------------------------------- A2 along the reference
@dataclass(frozen=True, eq=False)
class DecouplingPath(Summarized):
    """The decoupling matrix along the reference with the passive joints at 0 (Assumption A2).

    Attributes
    ----------
    y : ndarray, shape (K, m)
        Reference samples [rad].
    q : ndarray, shape (K, n)
        The straight-path configurations (passive joints 0) producing them.
    D : ndarray, shape (K, m, m)
        D(x) = C M^{-1}(q) dF/du there (eq. 38); for a motor-equilibrium input the actuated
        springs are taken at zero deflection (a positive column scaling).
    scale : float
        Typical size of D, ``|C| |M^{-1} dF/du|`` at the first sample, for the zero test.
    nonzero : bool
        Property: det D never vanishes and keeps one sign along the path (Assumption A2 there).
    """

    y: np.ndarray
    q: np.ndarray
    D: np.ndarray
    scale: float = 1.0

    @property
    def determinant(self) -> np.ndarray:
        """det D along the path, shape (K,) (D itself for m = 1)."""
        return np.linalg.det(self.D)

    @property
    def nonzero(self) -> bool:
        """det D never vanishes and keeps one sign along the path."""
        d = self.determinant
        tol = 1e-9 * self.scale ** self.D.shape[1]
        return bool(d.size and (np.all(d > tol) or np.all(d < -tol)))

    @property
    def sign(self) -> int:
        """+1 or -1 if det D keeps that sign, 0 if it vanishes or changes sign."""
        if not self.nonzero:
            return 0
        return int(np.sign(self.determinant[0]))

    @property
    def range(self) -> tuple[float, float]:
        """(min, max) of det D along the path."""
        d = self.determinant
        return float(np.min(d)), float(np.max(d))

    def summary(self) -> str:
        """Assumption A2's verdict along the reference, one sentence.

        Returns
        -------
        str
        """
        lo, hi = self.range
        name = "D" if self.D.shape[1] == 1 else "det D"
        if self.nonzero:
            where = f"= {lo:.4g}" if np.isclose(lo, hi, rtol=1e-9, atol=0) else f"in [{lo:.4g}, {hi:.4g}]"
            return (
                f"A2: along the reference (passive joints at 0) {name} {where}, never zero, "
                f"{'positive' if self.sign > 0 else 'negative'} sign (Assumption A2 holds there)."
            )
        return (
            f"A2 fails: {name} ranges over [{lo:.4g}, {hi:.4g}] along the reference (passive joints at 0) "
            f"and vanishes or changes sign; Gamma = D^-1 does not exist everywhere."
        )

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the path, D along it and the verdict.

        Returns
        -------
        dict
            ``y`` (K, m), ``q`` (K, n), ``D`` (K, m, m) and ``determinant`` (K,) as nested lists,
            ``min`` and ``max`` of det D, ``sign`` (int), ``scale`` and ``nonzero`` (bool).
        """
        lo, hi = self.range
        return dict(
            nonzero=self.nonzero,
            sign=self.sign,
            min=_num(lo),
            max=_num(hi),
            scale=_num(self.scale),
            y=_floats(self.y),
            q=_floats(self.q),
            D=_floats(self.D),
            determinant=_floats(self.determinant),
        )

    def plot(self, *, ax=None, **kw):
        """Draw D (det D for several outputs) along the reference.

        Parameters
        ----------
        ax : Axes, optional
            Draw into these axes instead of a new figure.
        **kw
            Passed to :func:`compliant_ilc.plots.plot_decoupling_path`.

        Returns
        -------
        Figure
        """
        kw.setdefault("title", "Decoupling matrix along the reference (Assumption A2)")
        return plots.plot_decoupling_path(self, ax=ax, **kw)


def _reference_values(arm: ArmParams, yd) -> np.ndarray:
    """Reference positions (K, m) from samples (K, 3, m), (K, m), (K,) or a reference object."""
    if yd is None:
        yd = MinimumJerk(y_i=tuple(np.zeros(arm.m)), y_f=tuple(np.full(arm.m, np.pi)), tf=5.0)
    if callable(yd):
        t = np.linspace(0.0, float(getattr(yd, "duration", getattr(yd, "tf", 5.0))), 201)
        v = np.asarray(yd(t, 0), dtype=float)[:, 0, :]
    else:
        v = np.asarray(yd, dtype=float)
        if v.ndim == 3:
            v = v[:, 0, :]
        elif v.ndim == 1:
            v = v[:, None]
    if v.ndim != 2 or v.shape[1] != arm.m or v.shape[0] < 1 or not np.all(np.isfinite(v)):
        raise ValueError(
            f"yd must be reference samples of shape (K, 3, {arm.m}) or (K, {arm.m}), or a reference "
            f"object; got shape {np.shape(yd)}"
        )
    return v


def decoupling_path(arm: ArmParams, *, output="tip", yd=None) -> DecouplingPath:
    """D(x) along the reference with the passive joints at 0 (Assumption A2, eq. 38).

    Parameters
    ----------
    arm : ArmParams
    output : "tip" or array_like
    yd : array_like or reference, optional
        Reference samples (K, 3, m) or (K, m), or a reference object; default the minimum-jerk
        swing-up 0 -> pi in 5 s (eq. 39).
    """
    _check_arm(arm)
    C = output_matrix(arm, output)
    y = _reference_values(arm, yd)
    if y.shape[0] > 400:  # D is smooth in q: a few hundred samples resolve it
        y = y[np.linspace(0, y.shape[0] - 1, 400).astype(int)]
    q = straight_path(arm, C, y)
    u = q[:, list(arm.actuated)]
    W = (
        np.linalg.solve(arm.mass_matrix(q[0]), arm.S) * arm.zero_stiffness[list(arm.actuated)][None, :]
        if arm.input == "equilibrium"
        else np.linalg.solve(arm.mass_matrix(q[0]), arm.S)
    )
    return DecouplingPath(
        y=y, q=q, D=decoupling_along(arm, C, q, u), scale=float(np.linalg.norm(C) * np.linalg.norm(W))
    )


# ---------------------------------------------------------------------------- sentences
def _zero_sentence(desc: str, zd: ZeroDynamics, where: str) -> str:
    ev = zd.eigenvalues
    if ev.size == 0:
        return f"The output {desc} has no zero dynamics at {where} (r m = 2n); Assumption A6 reduces to r m >= 2n."
    worst = ev[0]
    if zd.minimum_phase:
        return (
            f"The output {desc} is minimum phase at {where}: zero-dynamics eigenvalues have real parts "
            f"<= {worst.real:.3g} (Assumption A6 holds for the zero dynamics)."
        )
    rel = "> 0" if worst.real > STABILITY_TOL else "= 0"
    return (
        f"The output {desc} is non-minimum phase at {where}: zero-dynamics eigenvalue {_fmt_ev(worst)} {rel} "
        f"(Assumption A6 fails); the paper's law will diverge."
    )


def _open_loop_sentence(a6: Assumption6, where: str) -> str:
    u = a6.unstable_eigenvalues
    if u.size == 0:
        return f"{where[0].upper() + where[1:]} is open-loop asymptotically stable (no eigenvalue with Re >= 0)."
    lst = ", ".join(_fmt_ev(z) for z in u)
    s = (
        f"{where[0].upper() + where[1:]} is open-loop unstable: {u.size} eigenvalue{'s' if u.size > 1 else ''} "
        f"with Re >= 0 ({lst}); "
    )
    if u.size <= a6.allowed:
        return s + f"at most r m = {a6.allowed} are allowed by Assumption A6."
    return s + f"more than the r m = {a6.allowed} the output feedback can move (Assumption A6 fails)."


def _closed_loop_sentences(cl: ClosedLoop | None, error: str, beta: float, where: str) -> list[str]:
    if cl is None:
        return [f"The feedback cannot be formed at {where}: {error.removeprefix('feedback: ')}."]
    head = f"With the feedback Ups = {_fmt_gains(cl.feedback.gains)}, {_gamma_text(cl)} (eq. 33)"
    if cl.stable:
        out = [f"{head}, {where} is stable: closed-loop eigenvalues have real parts <= {cl.eigenvalues[0].real:.3g}."]
    else:
        out = [f"{head}, {where} is unstable: closed-loop eigenvalue {_fmt_ev(cl.eigenvalues[0])}."]
    s = cl.stiffness_norm
    if within_beta(s, beta):
        out.append(
            f"It changes the joint stiffness by |S d tau_fb/dq| = {_fmt_stiffness(s, beta)} N m/rad at {where}, "
            f"{_fmt_within(s, beta, 'within')} (Proposition 1)."
        )
    else:
        out.append(
            f"It changes the joint stiffness by |S d tau_fb/dq| = {_fmt_stiffness(s, beta)} N m/rad at {where}, "
            f"above beta = {beta:g} (Proposition 1 not met)."
        )
    return out


def _eligible_for_design(arm: ArmParams) -> bool:
    return arm.m == 1 and arm.actuated == (0,) and arm.n >= 2


def _safe_closed_loop(lin, fb, nominal):
    try:
        return closed_loop(lin, fb, nominal=nominal), ""
    except ValueError as exc:
        return None, str(exc)


def _sentences(arm, lin, zd, a6, cl, cl_err, path, beta, od, fd, where="the upright") -> list[str]:
    desc = lin.output_description
    out = []
    D = lin.decoupling
    dtxt = f"{D[0, 0]:.4g}" if D.shape == (1, 1) else np.array2string(D, precision=4)
    out.append(f"Decoupling matrix D = C M^-1 S at {where}: {dtxt}.")
    if path is not None:
        out.append(path.summary())
    out.append(_open_loop_sentence(a6, where))
    out.append(_zero_sentence(desc, zd, where))
    out.extend(_closed_loop_sentences(cl, cl_err, beta, where))
    if od is not None:
        out.extend(od.summary().splitlines())
    if fd is not None:
        out.extend(fd.summary().splitlines())
    return out


def _where(arm: ArmParams, q_bar: np.ndarray) -> str:
    """``"the upright"`` or ``"the equilibrium q_bar = [...]"``, as the sentences name the equilibrium."""
    if np.allclose(q_bar, arm.upright()):
        return "the upright"
    return f"the equilibrium q_bar = {np.array2string(q_bar, precision=3)}"


def diagnose(
    arm: ArmParams,
    *,
    output="tip",
    fb_gains=(200.0, 40.0, 1.0),
    feedback: Feedback | None = None,
    yd=None,
    nominal: ArmParams | None = None,
    beta: float = 2.0,
    suggest: bool = True,
) -> list[str]:
    """Diagnostic sentences on Assumptions A2 and A6 and the feedback, to print before a run.

    Parameters
    ----------
    arm : ArmParams
        The model the controller uses (the nominal model).
    output : "tip" or array_like
        Output weights.
    fb_gains : sequence of 3 floats
        Feedback ``Ups``; the feedback is Theorem 2's (Gamma = D^{-1}) unless ``feedback`` is given.
    feedback : Feedback, optional
        The in-trial feedback to check; supersedes ``fb_gains``.
    yd : array_like or reference, optional
        The reference (samples (K, 3, m) or (K, m), or a reference object); default 0 -> pi in 5 s.
    nominal : ArmParams, optional
        Model for Gamma = D^{-1} when ``arm`` is the plant; default ``arm``.
    beta : float
        Stiffness bound of Proposition 1 [N m/rad].
    suggest : bool
        When A6 fails or the feedback does not stabilize the upright, add what works: the
        admissible alpha of y = q_1 + alpha (q_2 + ... + q_n) and a stabilizing feedback of the
        paper's form (arms with one input at joint 1; about 0.1 s).

    Returns
    -------
    list of str
        One sentence per item. With ``suggest=False`` they equal ``analyze(...).diagnostics``
        for the same arguments; a caller that decides on the verdicts reads the booleans and
        :meth:`AnalysisReport.problems` of :func:`analyze` instead of matching this text.

    Raises
    ------
    ValueError
        For a malformed output or reference, or an upright that is not an equilibrium.
    """
    _check_arm(arm)
    beta = finite_float("beta", beta, nonnegative=True)
    fb = _as_feedback(feedback, float_tuple("fb_gains", fb_gains, length=3, nonnegative=True))
    lin = linearize(arm, output=output)
    zd = zero_dynamics(lin, method="normal_form" if relative_degree(lin) else "pencil")
    a6 = check_assumption6(lin, zd)
    cl, err = _safe_closed_loop(lin, fb, nominal)
    path = decoupling_path(arm, output=output, yd=yd)
    od = fd = None
    if suggest and _eligible_for_design(arm) and (not a6.holds or cl is None or not cl.stable):
        od = design_output(arm, fb_gains=fb.gains, beta=beta)
        fd = design_feedback(arm, output=output, fb_gains=fb.gains, beta=beta)
    return _sentences(arm, lin, zd, a6, cl, err, path, beta, od, fd)


# ---------------------------------------------------------------------------- the report
#: The codes of :class:`Finding`, in the order :meth:`AnalysisReport.problems` lists them.
FINDING_CODES = ("A2", "A6", "closed-loop-unavailable", "closed-loop-unstable", "prop1")


@dataclass(frozen=True)
class Finding(Summarized):
    """One problem found by :func:`analyze`: a stable code to decide on and the sentence to print.

    Attributes
    ----------
    code : str
        One of :data:`FINDING_CODES`: ``"A2"`` (D vanishes or changes sign along the reference),
        ``"A6"`` (non-minimum-phase output, or more open-loop unstable eigenvalues than the
        output feedback can move), ``"closed-loop-unavailable"`` (the feedback of eq. 33 cannot
        be formed: D or P singular), ``"closed-loop-unstable"`` (it does not stabilize the
        equilibrium), ``"prop1"`` (its stiffness change exceeds beta, Proposition 1).
    message : str
        The diagnostic sentence(s) explaining it.
    """

    code: str
    message: str

    def to_dict(self) -> dict:
        """JSON-ready dictionary ``{"code": ..., "message": ...}``.

        Returns
        -------
        dict
        """
        return dict(code=self.code, message=self.message)

    def summary(self) -> str:
        """``"code: message"``.

        Returns
        -------
        str
        """
        return f"{self.code}: {self.message}"


@dataclass(frozen=True, eq=False)
class AnalysisReport(Summarized):
    """Everything :func:`analyze` found about an arm, an output and a feedback at the upright.

    Attributes
    ----------
    arm : ArmParams
    linearization : Linearization
        Eqs. (27)-(28) at the equilibrium.
    zero_dynamics : ZeroDynamics
    assumption6 : Assumption6
    closed_loop : ClosedLoop or None
        Under the feedback (eq. 33); None if it cannot be formed (D or P singular).
    gershgorin : Gershgorin
        Eq. (29) and Remark 3.
    path : DecouplingPath
        D along the reference (Assumption A2).
    beta : float
        Stiffness bound [N m/rad].
    output_design, feedback_design : OutputDesign or FeedbackDesign or None
        With ``design=True``.
    diagnostics : tuple of str
        The sentences.
    closed_loop_error : str
        Why the closed loop could not be formed ("" when it was).
    minimum_phase, a2_holds, a6_holds : bool
        Properties: the zero dynamics are stable; D keeps one sign along the reference
        (Assumption A2); Assumption A6 holds.
    closed_loop_stable, within_beta : bool or None
        Properties: the feedback stabilizes the equilibrium; its stiffness change is within
        beta (Proposition 1). None when the closed loop cannot be formed.
    """

    arm: ArmParams
    linearization: Linearization
    zero_dynamics: ZeroDynamics
    assumption6: Assumption6
    closed_loop: ClosedLoop | None
    gershgorin: Gershgorin
    path: DecouplingPath
    beta: float
    output_design: OutputDesign | None
    feedback_design: FeedbackDesign | None
    diagnostics: tuple
    closed_loop_error: str = ""

    @property
    def minimum_phase(self) -> bool:
        """The zero dynamics at the equilibrium are asymptotically stable."""
        return self.zero_dynamics.minimum_phase

    @property
    def a2_holds(self) -> bool:
        """D is nonzero with one sign along the reference, passive joints at 0 (Assumption A2 there)."""
        return self.path.nonzero

    @property
    def a6_holds(self) -> bool:
        """Assumption A6 holds at the equilibrium."""
        return self.assumption6.holds

    @property
    def closed_loop_stable(self) -> bool | None:
        """The feedback makes the equilibrium asymptotically stable; None when it cannot be formed."""
        return None if self.closed_loop is None else self.closed_loop.stable

    @property
    def within_beta(self) -> bool | None:
        """The feedback's stiffness change at the equilibrium is within beta; None without a closed loop."""
        return None if self.closed_loop is None else within_beta(self.closed_loop.stiffness_norm, self.beta)

    def problems(self) -> list[Finding]:
        """The problems found, as findings with stable codes (empty when every check passes).

        Returns
        -------
        list of Finding
            In the order of :data:`FINDING_CODES`, at most one per code: ``"A2"`` when
            :attr:`a2_holds` is False, ``"A6"`` when :attr:`a6_holds` is False,
            ``"closed-loop-unavailable"`` or ``"closed-loop-unstable"`` when
            :attr:`closed_loop_stable` is None or False, ``"prop1"`` when :attr:`within_beta`
            is False. The messages are the diagnostic sentences.
        """
        where = _where(self.arm, self.linearization.q_bar)
        out = []
        if not self.a2_holds:
            out.append(Finding("A2", self.path.summary()))
        if not self.a6_holds:
            a6 = self.assumption6
            parts = [] if a6.unstable_eigenvalues.size <= a6.allowed else [_open_loop_sentence(a6, where)]
            if not self.minimum_phase:
                parts.append(_zero_sentence(self.linearization.output_description, self.zero_dynamics, where))
            out.append(Finding("A6", " ".join(parts)))
        cl_text = _closed_loop_sentences(self.closed_loop, self.closed_loop_error, self.beta, where)
        if self.closed_loop is None:
            out.append(Finding("closed-loop-unavailable", cl_text[0]))
        else:
            if not self.closed_loop_stable:
                out.append(Finding("closed-loop-unstable", cl_text[0]))
            if not self.within_beta:
                out.append(Finding("prop1", cl_text[1]))
        return out

    @property
    def open_loop_eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A [1/s]."""
        return self.linearization.eigenvalues

    def to_dict(self) -> dict:
        """JSON-ready dictionary; eigenvalue lists are ``[[re, im], ...]``, matrices nested lists.

        Returns
        -------
        dict
            Besides the spectra, D and the per-joint Gershgorin terms: the verdicts
            ``minimum_phase``, ``a2_holds``, ``a6_holds``, ``closed_loop_stable`` and
            ``within_beta`` (bool, the last two None without a closed loop), ``problems`` as
            ``[{"code": ..., "message": ...}, ...]`` and the ``diagnostics`` sentences.
        """
        lin, cl, g = self.linearization, self.closed_loop, self.gershgorin
        arm = self.arm
        d = dict(
            n=arm.n,
            m=arm.m,
            elastic=arm.elastic,
            input=arm.input,
            output=lin.C1.tolist(),
            output_description=lin.output_description,
            q_bar=lin.q_bar.tolist(),
            u_bar=lin.u_bar.tolist(),
            open_loop_eigenvalues=_pairs(lin.eigenvalues),
            closed_loop_eigenvalues=_pairs(cl.eigenvalues) if cl is not None else None,
            zero_dynamics_eigenvalues=_pairs(self.zero_dynamics.eigenvalues),
            relative_degree=self.zero_dynamics.relative_degree,
            minimum_phase=self.minimum_phase,
            assumption6=dict(
                holds=self.assumption6.holds,
                unstable_open_loop=len(self.assumption6.unstable_eigenvalues),
                allowed=self.assumption6.allowed,
                minimum_phase=self.minimum_phase,
            ),
            decoupling=lin.decoupling.tolist(),
            decoupling_path=dict(
                min=self.path.range[0], max=self.path.range[1], nonzero=self.path.nonzero, sign=self.path.sign
            ),
            gershgorin=[
                dict(
                    joint=i + 1,
                    diagonal=float(g.diagonal[i]),
                    off_diagonal=float(g.off_diagonal[i]),
                    margin=float(g.margin[i]),
                    holds=bool(g.joint_holds[i]),
                )
                for i in range(arm.n)
            ],
            remark3=dict(positive_definite=g.remark3, stiffness_eigenvalues=g.stiffness_eigenvalues.tolist()),
            closed_loop=None
            if cl is None
            else dict(
                gains=list(cl.feedback.gains),
                gamma="dinv" if isinstance(cl.feedback.gamma, str) else np.asarray(cl.feedback.gamma).tolist(),
                scale=cl.feedback.scale,
                stable=cl.stable,
                margin=_num(cl.margin),
                stiffness=cl.stiffness_norm,
                within_beta=within_beta(cl.stiffness_norm, self.beta),
                rho_fb=cl.rho_fb,
            ),
            beta=self.beta,
            a2_holds=self.a2_holds,
            a6_holds=self.a6_holds,
            closed_loop_stable=self.closed_loop_stable,
            within_beta=self.within_beta,
            problems=[f.to_dict() for f in self.problems()],
            diagnostics=list(self.diagnostics),
        )
        if self.output_design is not None:
            d["output_design"] = self.output_design.to_dict()
        if self.feedback_design is not None:
            d["feedback_design"] = self.feedback_design.to_dict()
        return d

    def summary(self) -> str:
        """A readable multi-line report: spectra, D, eq. (29), Remark 3, then the diagnostic sentences.

        Returns
        -------
        str
        """
        lin, cl, g, zd = self.linearization, self.closed_loop, self.gershgorin, self.zero_dynamics
        arm = self.arm
        lines = [
            f"Analysis of a {arm.n}-DoF arm ({arm.elastic} springs, {arm.input} input, actuated joints "
            f"{', '.join(str(a + 1) for a in arm.actuated)}), output {lin.output_description}",
            f"  equilibrium q_bar = {np.array2string(lin.q_bar, precision=4)}, u_bar = "
            f"{np.array2string(lin.u_bar, precision=4)}",
            f"  open-loop eigenvalues (eqs. 27-28):  {_fmt_evs(lin.eigenvalues)}",
            f"  zero dynamics (r = {zd.relative_degree}, eq. 30):     {_fmt_evs(zd.eigenvalues)}"
            f"  -> {'minimum phase' if zd.minimum_phase else 'NON-minimum phase'}",
        ]
        if cl is None:
            lines.append("  closed loop (eq. 33): cannot be formed (see below)")
        else:
            lines.append(
                f"  closed loop (eq. 33, Ups = {_fmt_gains(cl.feedback.gains)}, scale {cl.feedback.scale:g}): "
                f"{_fmt_evs(cl.eigenvalues)}  -> {'stable' if cl.stable else 'UNSTABLE'}"
            )
            lines.append(
                f"  stiffness change |S d tau_fb/dq| = {cl.stiffness_norm:.3g} N m/rad "
                f"(beta = {self.beta:g}); |P^-1| = {cl.rho_fb:.3g}"
            )
        D = lin.decoupling
        lines.append(
            f"  decoupling D at the equilibrium: {np.array2string(D, precision=4)}; along the reference: "
            f"[{self.path.range[0]:.4g}, {self.path.range[1]:.4g}]"
        )
        lines.extend(f"  {s}" for s in g.summary().splitlines())
        lines.append("Diagnostics:")
        lines.extend(f"  - {s}" for s in self.diagnostics)
        return "\n".join(lines)

    def plot(self, *, ax=None, **kw):
        """Draw the open- and closed-loop eigenvalues and the transmission zeros (a pole-zero map).

        Parameters
        ----------
        ax : Axes, optional
            Draw into these axes instead of a new figure.
        **kw
            Passed to :func:`compliant_ilc.plots.plot_eigenvalues`.

        Returns
        -------
        Figure
        """
        poles = {"open loop": self.linearization.eigenvalues}
        if self.closed_loop is not None:
            poles["closed loop"] = self.closed_loop.eigenvalues
        kw.setdefault("title", f"{self.arm.n}-DoF arm, {self.linearization.output_description}")
        return plots.plot_eigenvalues(poles, {"transmission zeros": self.zero_dynamics.eigenvalues}, ax=ax, **kw)


def analyze(
    arm: ArmParams,
    *,
    output="tip",
    fb_gains=(200.0, 40.0, 1.0),
    feedback: Feedback | None = None,
    nominal: ArmParams | None = None,
    q_bar=None,
    yd=None,
    design: bool = False,
    beta: float = 2.0,
) -> AnalysisReport:
    """Analyse an arm, an output and a feedback at an equilibrium (Sec. III-A, III-C, III-D).

    Parameters
    ----------
    arm : ArmParams
    output : "tip" or array_like
        Output weights y = C q.
    fb_gains : sequence of 3 floats
        ``(Ups_0, Ups_1, Ups_2)`` of Theorem 2's feedback (Gamma = D^{-1}).
    feedback : Feedback, optional
        Any feedback of the paper's form to analyse instead of Theorem 2's.
    nominal : ArmParams, optional
        The controller's model for Gamma = D^{-1}; default ``arm``.
    q_bar : array_like, shape (n,), optional
        Equilibrium (default the upright); its input comes from the model.
    yd : array_like or reference, optional
        The reference for the A2 check (default 0 -> pi in 5 s).
    design : bool
        Also design, for the upright, an output (:func:`design_output`, arms with one input at
        joint 1) and a feedback for ``output`` (:func:`design_feedback`).
    beta : float
        Stiffness bound of Proposition 1 [N m/rad].

    Returns
    -------
    AnalysisReport
        Its booleans (``minimum_phase``, ``a2_holds``, ``a6_holds``, ``closed_loop_stable``,
        ``within_beta``) and :meth:`AnalysisReport.problems` are the verdicts to decide on;
        ``diagnostics`` holds the sentences (with ``design=False`` those of :func:`diagnose`
        with ``suggest=False``).

    Raises
    ------
    ValueError
        For an unacceptable argument, before any computation: among them an arm of more than
        40 links (``MAX_DOFS``: from about 45 links on the powers of
        the 2n x 2n linearization overflow, and at 90 its SVD fails) or one whose dense matrices
        would not fit in the memory available.
    """
    _check_arm(arm)
    if arm.n > MAX_DOFS:
        raise ValueError(
            f"the arm has {arm.n} links; the analysis at the upright is limited to {MAX_DOFS} "
            "(its 2n x 2n linearization loses accuracy beyond)"
        )
    require_memory("the analysis", analysis_bytes(arm.n), detail=f"dense matrices of size {2 * arm.n}")
    beta = finite_float("beta", beta, nonnegative=True)
    fb = _as_feedback(feedback, float_tuple("fb_gains", fb_gains, length=3, nonnegative=True))
    lin = linearize(arm, q_bar, output=output)
    zd = zero_dynamics(lin, method="normal_form" if relative_degree(lin) else "pencil")
    a6 = check_assumption6(lin, zd)
    cl, err = _safe_closed_loop(lin, fb, nominal)
    path = decoupling_path(arm, output=output, yd=yd)
    od = fd = None
    if design:
        if _eligible_for_design(arm):
            od = design_output(arm, fb_gains=fb.gains, beta=beta)
        fd = design_feedback(arm, output=output, fb_gains=fb.gains, beta=beta)
    sentences = _sentences(arm, lin, zd, a6, cl, err, path, beta, od, fd, _where(arm, lin.q_bar))
    return AnalysisReport(
        arm=arm,
        linearization=lin,
        zero_dynamics=zd,
        assumption6=a6,
        closed_loop=cl,
        gershgorin=gershgorin(lin),
        path=path,
        beta=beta,
        output_design=od,
        feedback_design=fd,
        diagnostics=tuple(sentences),
        closed_loop_error=err,
    )
