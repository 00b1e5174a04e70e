"""What the analysis results share: JSON-ready values and the text of numbers (internal).

Every named result of :mod:`compliant_ilc.analysis` follows one convention:

- ``to_dict()`` returns only str, float, int, bool, None, lists and dicts, so that
  ``json.dumps(result.to_dict(), allow_nan=False)`` works: arrays become nested lists, complex
  numbers ``[re, im]`` pairs, NaN and +-inf None;
- ``summary()`` returns the multi-line text (one sentence or one item per line) and ``str()``
  of a result is that text;
- a yes/no answer is a bool property (``holds``, ``stable``, ``minimum_phase``, ``admissible``,
  ``within_beta``) and appears under the same key in ``to_dict()``;
- ``plot()`` exists where the result has a picture and returns the figure of a function in
  :mod:`compliant_ilc.plots`.
"""

from __future__ import annotations

import numpy as np


def _num(x) -> float | None:
    """A float for JSON: +-inf and NaN become None."""
    x = float(x)
    return x if np.isfinite(x) else None


def _floats(a):
    """An array as nested lists of Python floats (a scalar as a float), NaN and +-inf as None."""
    a = np.asarray(a, dtype=float)
    out = a.astype(object)
    out[~np.isfinite(a)] = None
    return out.tolist()


def _ints(a) -> list:
    """An integer array as nested lists of Python ints."""
    return np.asarray(a).astype(int).tolist()


def _pairs(ev) -> list:
    """Complex values (any shape, flattened) as ``[[re, im], ...]``; NaN parts become None."""
    z = np.asarray(ev, dtype=complex).ravel()
    return _floats(np.stack([z.real, z.imag], axis=-1))


def _spans(spans) -> list:
    """Intervals ``((a, b), ...)`` as ``[[a, b], ...]``."""
    return [[_num(a), _num(b)] for a, b in spans]


def _fmt_ev(z) -> str:
    """``"+2.57"`` or ``"-10.4 + 6.42i"``."""
    z = complex(z)
    if abs(z.imag) < 1e-9:
        return f"{z.real:+.3g}"
    return f"{z.real:+.3g} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.3g}i"


def _fmt_evs(ev) -> str:
    """A list of eigenvalues, ``"(none)"`` when empty."""
    return ", ".join(_fmt_ev(z) for z in ev) if len(ev) else "(none)"


def _fmt_gains(g) -> str:
    """``"(200, 40, 1)"``."""
    return "(" + ", ".join(f"{x:.4g}" for x in g) + ")"


#: Relative tolerance of the stiffness bound of Proposition 1: a feedback whose stiffness change
#: |S d tau_fb/dq| exceeds beta by less than this share of beta counts as within it (the feedback
#: design's search stops at the bound, which it meets to about this accuracy).
BETA_RTOL = 1e-4


def within_beta(stiffness: float, beta: float) -> bool:
    """``stiffness <= beta`` to :data:`BETA_RTOL`: the verdict every report of Proposition 1 gives."""
    return bool(stiffness <= beta * (1.0 + BETA_RTOL))


def _fmt_stiffness(stiffness: float, beta: float) -> str:
    """The stiffness change with the digits that show its place against beta (``"2.00015"`` next to 2)."""
    close = abs(stiffness - beta) <= 0.01 * abs(beta)
    return f"{stiffness:.6g}" if close else f"{stiffness:.3g}"


def _fmt_within(stiffness: float, beta: float, relation: str = "<=") -> str:
    """``"<= beta = 2"`` (``relation``: its word); above beta by less than :data:`BETA_RTOL`, that it is within it."""
    if stiffness <= beta:
        return f"{relation} beta = {beta:g}"
    return f"within beta = {beta:g} to its tolerance ({BETA_RTOL:g} of beta)"


def _fmt_spans(spans) -> str:
    """``"[-0.672, 0.771] or [1.2, 1.5]"``."""
    return " or ".join(f"[{lo:.3g}, {hi:.3g}]" for lo, hi in spans)


class Summarized:
    """Base of the analysis results: ``str(result)`` is the text of ``result.summary()``."""

    def summary(self) -> str:
        """The result as text (each result class gives its own)."""
        raise NotImplementedError

    def __str__(self) -> str:
        """The text of :meth:`summary`."""
        return self.summary()
