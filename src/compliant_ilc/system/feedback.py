"""Output feedback of the paper's form (feedback part of eq. 7) as a parameter object."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .._checks import choice, finite_float, float_tuple
from ..model.params import ArmParams

FEEDBACK_MODES = ("model", "measured")
GAIN_RULES = ("theorem2", "remark4")


@dataclass(frozen=True)
class Feedback:
    """In-trial output feedback ``u_fb = Gamma * sum_i Ups_i (y_d^(i) - y^(i))`` (eqs. 7-8).

    Parameters
    ----------
    gains : sequence of 3 floats
        ``(Ups_0, Ups_1, Ups_2)`` on the position, velocity and acceleration errors
        (Table I, "Feedback"). ``Ups_2 = 0`` gives a plain PD output feedback.
    gamma : "dinv" or float or array_like (m, m)
        ``"dinv"``: Theorem 2's ``Gamma_fb = D^{-1}(x)`` from the nominal model at the
        measured state, times ``scale``. A number or matrix: a constant Gamma (Remark 4's
        ``1/phi_2``, or a designed gain).
    scale : float
        Multiplies ``D^{-1}`` when ``gamma="dinv"`` (1 is Theorem 2; a negative value flips
        the sign, which is what the non-minimum-phase tip output needs). A constant Gamma takes
        no scale (ValueError): scale the constant itself
        (:func:`~compliant_ilc.analysis.design.feedback.scaled_feedback` does either).
    mode : {"model", "measured"}
        ``"model"``: y' exact and y'' resolved through the algebraic loop with
        ``P(x) = I + Gamma Ups_2 D(x)`` (eqs. 33-34). ``"measured"``: y, y', y'' estimated from
        noisy positions by a causal filter with one sample of delay, as on hardware.
    bandwidth : float
        Corner frequency omega_f [rad/s] of the measured-mode filter ``omega_f^3 / (s + omega_f)^3``.
    model : ArmParams, optional
        The model whose ``D(x)`` the law inverts (``gamma="dinv"``) and whose dynamics resolve
        the implicit y'' (model mode); None: the controller's nominal model, as in the paper.
        A designed feedback on the linear-springs model of a qbMove arm inverts the qbMove
        model's ``D(x)``, which carries the stiffening of the joints along the swing
        (:func:`~compliant_ilc.analysis.design.feedback.design_feedback` with ``strategy="swing"``).
    """

    gains: tuple = (200.0, 40.0, 1.0)
    gamma: object = "dinv"
    scale: float = 1.0
    mode: str = "model"
    bandwidth: float = 40.0
    model: ArmParams | None = None

    def __post_init__(self):
        object.__setattr__(self, "gains", float_tuple("fb_gains", self.gains, length=3, nonnegative=True))
        if isinstance(self.gamma, str):
            choice("gamma", self.gamma, ("dinv",))
        else:
            g = np.atleast_2d(np.asarray(self.gamma, dtype=float))
            if not np.all(np.isfinite(g)):
                raise ValueError(f"gamma must be finite, got {self.gamma!r}")
            object.__setattr__(self, "gamma", tuple(map(tuple, g)))
        object.__setattr__(self, "scale", finite_float("scale", self.scale))
        if not isinstance(self.gamma, str) and self.scale != 1.0:
            # the scale multiplies D^-1 only; on a constant Gamma it would be silently ignored
            raise ValueError(
                f"scale only applies to gamma='dinv'; multiply the constant gamma instead, got scale={self.scale!r}"
            )
        choice("mode", self.mode, FEEDBACK_MODES)
        object.__setattr__(self, "bandwidth", finite_float("bandwidth", self.bandwidth, positive=True))
        if self.model is not None and not isinstance(self.model, ArmParams):
            raise ValueError(f"model must be an ArmParams or None, got {self.model!r}")

    def to_dict(self) -> dict:
        """The feedback as JSON-ready keywords of :class:`Feedback` (read back by :meth:`from_dict`).

        Returns
        -------
        dict
            ``gains`` (list of 3 floats), ``gamma`` (``"dinv"`` or a nested list), ``scale``,
            ``mode``, ``bandwidth``, and ``model`` (the arm's fields,
            :meth:`ArmParams.to_dict`) when the law has its own model.
        """
        gamma = self.gamma if isinstance(self.gamma, str) else np.asarray(self.gamma, dtype=float).tolist()
        out: dict = dict(
            gains=[float(x) for x in self.gains],
            gamma=gamma,
            scale=float(self.scale),
            mode=str(self.mode),
            bandwidth=float(self.bandwidth),
        )
        if self.model is not None:
            out["model"] = self.model.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: dict) -> Feedback:
        """The feedback of a dict of :meth:`to_dict` (ValueError naming an unknown key)."""
        if not isinstance(d, dict):
            raise ValueError(f"a feedback must be a dict of its fields, got {d!r}")
        known = ("gains", "gamma", "scale", "mode", "bandwidth", "model")
        bad = sorted(set(d) - set(known))
        if bad:
            raise ValueError(f"unknown feedback field {bad[0]!r} (fields: {', '.join(known)})")
        kw = dict(d)
        if kw.get("model") is not None:
            kw["model"] = ArmParams.from_dict(kw["model"], "feedback model")
        return cls(**kw)

    def law_model(self, nominal: ArmParams) -> ArmParams:
        """The model the law evaluates: :attr:`model`, or the controller's ``nominal`` when None.

        A model must have the joints, actuation and input kind of the nominal (ValueError).
        """
        if self.model is None:
            return nominal
        m = self.model
        if m.n != nominal.n or m.actuated != nominal.actuated or m.input != nominal.input:
            raise ValueError("the feedback's model must have the joints, actuation and input kind of the nominal")
        return m

    def gamma_matrix(self, m: int) -> np.ndarray:
        """The constant Gamma as an (m, m) array (zeros when ``gamma="dinv"``)."""
        if isinstance(self.gamma, str):
            return np.zeros((m, m))
        g = np.asarray(self.gamma, dtype=float)
        if g.shape == (1, 1):
            return np.eye(m) * g[0, 0]
        if g.shape != (m, m):
            raise ValueError(f"gamma must be a scalar or ({m}, {m}), got shape {g.shape}")
        return g


def derivative_filter(bandwidth: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization ``(Ad (3, 3), Bd (3,))`` of the filter omega^3/(s+omega)^3.

    The state is the estimate of (y, y', y''); ``z_{k+1} = Ad z_k + Bd y_k``.
    """
    Ad, Bd = _derivative_filter(float(bandwidth), float(dt))
    return Ad.copy(), Bd.copy()


@functools.lru_cache(maxsize=64)
def _derivative_filter(bandwidth: float, dt: float):
    w = bandwidth
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-(w**3), -3 * w**2, -3 * w]])
    B = np.array([0.0, 0.0, w**3])
    aug = np.zeros((4, 4))
    aug[:3, :3] = A * dt
    aug[:3, 3] = B * dt
    E = scipy.linalg.expm(aug)
    return np.ascontiguousarray(E[:3, :3]), np.ascontiguousarray(E[:3, 3])


def paper_feedback(
    fb_gains=(200.0, 40.0, 1.0),
    *,
    mode="model",
    scale=1.0,
    gain_rule="theorem2",
    phi2: float | None = None,
    bandwidth=40.0,
    model: ArmParams | None = None,
) -> Feedback:
    """The in-trial feedback of eq. (7): Gamma_fb = D^{-1}(x) (Theorem 2) or 1/phi_2 (Remark 4).

    Parameters
    ----------
    fb_gains : sequence of 3 floats
        ``(Ups_0, Ups_1, Ups_2)`` (Table I, "Feedback").
    mode : {"model", "measured"}
        See :class:`Feedback`.
    scale : float
        Multiplies Gamma.
    gain_rule : {"theorem2", "remark4"}
        Theorem 2's ``Gamma_fb = D^{-1}(x)`` or Remark 4's constant ``1 / phi_2``.
    phi2 : float, optional
        Remark 4's signed bound of the decoupling (required with ``gain_rule="remark4"``).
    bandwidth : float
        Measured-mode filter corner [rad/s].
    model : ArmParams, optional
        The model whose D(x) Gamma inverts (``Feedback.model``; None: the nominal).
    """
    choice("gain_rule", gain_rule, GAIN_RULES)
    if gain_rule == "remark4":
        if phi2 is None or phi2 == 0.0:
            raise ValueError("Remark 4 gains need a nonzero bound phi2 of the decoupling")
        return Feedback(gains=fb_gains, gamma=scale / phi2, mode=mode, bandwidth=bandwidth, model=model)
    return Feedback(gains=fb_gains, gamma="dinv", scale=scale, mode=mode, bandwidth=bandwidth, model=model)
