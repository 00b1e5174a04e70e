"""The in-trial feedback of the laws that take it as an option (the norm-optimal method, the classic laws).

For a non-minimum-phase output Theorem 2's feedback Gamma = D^-1 destabilizes the upright; the
``"stabilizing"`` strategy of :func:`~compliant_ilc.analysis.design.feedback.design_feedback`
gives a low-gain feedback of the opposite sign, with the ``"upright"`` design as a candidate.
"""

from __future__ import annotations

import dataclasses

from ..analysis.design.feedback import design_feedback, scaled_feedback
from ..analysis.linear import upright_zeros
from ..system.feedback import Feedback, paper_feedback

__all__ = ["choose_feedback", "upright_candidate"]


def upright_candidate(nominal, C, gains, mode, bandwidth, beta) -> Feedback | None:
    """The "upright" design's feedback (a candidate for the stabilizing design), in this mode; None without one."""
    try:
        fb = design_feedback(nominal, output=C, fb_gains=gains, beta=beta).feedback
    except (ValueError, TypeError):
        return None
    if fb.mode != mode or fb.bandwidth != bandwidth:
        fb = dataclasses.replace(fb, mode=mode, bandwidth=bandwidth)
    return fb


def choose_feedback(
    nominal, C, *, option, fb_gains, fb_scale, mode, bandwidth, dt, options, notes, law: str = "norm-optimal"
):
    """The in-trial feedback of a law that takes it as an option (``option``: a :class:`Feedback`,
    ``"none"``, ``"paper"`` (Theorem 2), ``"stabilizing"`` or ``"auto"``: the stabilizing design for
    a non-minimum-phase output, Theorem 2's otherwise); the choice is added to ``notes``."""
    if isinstance(option, Feedback):
        # given in the law's options: by the caller, or by the run's own feedback design
        gains = ", ".join(f"{g:.4g}" for g in option.gains)
        gamma = f"Gamma = {option.scale:.4g} D^-1(x)" if isinstance(option.gamma, str) else "a constant Gamma"
        notes.append(f"{law} feedback: Ups = ({gains}), {gamma}, as given in its options")
        return option
    if fb_scale == 0.0 or option == "none":
        notes.append(f"{law}: no in-trial feedback")
        return None
    zeros = upright_zeros(nominal, C)
    rhp = zeros[zeros.real > 1e-9]
    if option == "auto":
        option = "stabilizing" if rhp.size else "paper"
        if rhp.size:
            notes.append(
                f"The output is non-minimum phase at the upright (zero at "
                f"{', '.join(f'{z.real:.3g}' for z in rhp)} 1/s): Theorem 2's feedback "
                "Gamma = D^-1 destabilizes it; using a designed low-gain feedback of the opposite sign."
            )
    if option == "paper":
        notes.append(f"{law} feedback: Theorem 2 (Gamma = D^-1)")
        return paper_feedback(fb_gains, mode=mode, scale=fb_scale, bandwidth=bandwidth)
    other = upright_candidate(nominal, C, fb_gains, mode, bandwidth, options.design_beta)
    d = design_feedback(
        nominal,
        strategy="stabilizing",
        output=C,
        fb_gains=fb_gains,
        mode=mode,
        bandwidth=bandwidth,
        dt=dt,
        beta=options.design_beta,
        uncertainty=options.design_uncertainty,
        draws=options.design_draws,
        gamma=options.fb_gamma,
        candidates=[other] if other is not None else [],
    )
    fb = d.feedback
    notes.append(d.summary())
    if fb_scale != 1.0:
        fb = scaled_feedback(fb, fb_scale)
    return fb
