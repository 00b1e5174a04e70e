"""Arm parameters: one frozen dataclass in SI units."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._checks import choice, finite_float, float_tuple
from . import elastic as _el

ELASTIC_LAWS = ("linear", "qbmove")
INPUT_KINDS = ("torque", "equilibrium")
#: Range of the qbMove Advanced stiffness preset theta_s [rad]: 0 to 45 degrees (see :class:`ArmParams`).
THETA_S_RANGE = (0.0, math.radians(45.0))
#: The fields of :class:`ArmParams`, in order (what :meth:`ArmParams.to_dict` writes).
ARM_FIELDS = (
    "masses",
    "inertias",
    "lengths",
    "com",
    "damping",
    "stiffness",
    "elastic",
    "theta_s",
    "actuated",
    "input",
    "gravity",
)


@dataclass(frozen=True)
class ArmParams:
    """Planar n-link arm with an elastic joint at every joint (eq. 1).

    Joint angles ``q`` are relative, ``q = 0`` hangs straight down, positive is
    counterclockwise. Link ``i`` hangs from joint ``i``.

    Parameters
    ----------
    masses : sequence of float, shape (n,)
        Link masses m_i [kg].
    inertias : sequence of float, shape (n,)
        Link inertias J_i about the centre of mass [kg m^2].
    lengths : sequence of float, shape (n,)
        Link lengths l_i [m] (joint i to joint i+1).
    com : sequence of float, shape (n,)
        Distance a_i of the centre of mass of link i from joint i along the link [m].
    damping : sequence of float, shape (n,)
        Viscous joint damping F_ii [N m s/rad].
    stiffness : sequence of float, shape (n,), optional
        Linear joint stiffness K_ii [N m/rad]; required when ``elastic="linear"``.
    elastic : {"linear", "qbmove"}
        Elastic law: ``T(q) = K q`` or the qbMove Advanced law of Sec. IV-B.
    theta_s : sequence of float, shape (n,), optional
        qbMove stiffness presets [rad]; required when ``elastic="qbmove"``. Each must lie in
        :data:`THETA_S_RANGE`, [0, 45] degrees: the preset is half the angle between the
        device's two motors, so it is not negative (the law is even in theta_s), and 0 is its
        softest setting (sigma(0) = 2 kappa iota = 0.30 N m/rad). The upper end is where this
        model of the device stops being credible: kappa and iota were identified around the
        paper's presets (16 and 20 degrees, sigma(0) = 1.0 and 1.57 N m/rad), and the law grows
        as cosh(kappa theta_s), so 45 degrees already gives sigma(0) = 29.6 N m/rad, 19 times the
        stiff preset, and larger values leave any physical range (1000 degrees gives D ~ 1e51).
    actuated : sequence of int, shape (m,)
        Zero-based indices of the actuated joints (the columns of S). Default ``(0,)``.
    input : {"torque", "equilibrium"}
        What the input ``u`` [m] is: a joint torque [N m] added as ``S u`` (eq. 1), or the
        motor equilibrium theta_e [rad] of the actuated springs, whose torque is then
        ``-tau_e(q - S theta_e)`` (an actuated qbMove).
    gravity : float
        Gravitational acceleration g [m/s^2], acting along -y.
    """

    masses: tuple[float, ...]
    inertias: tuple[float, ...]
    lengths: tuple[float, ...]
    com: tuple[float, ...]
    damping: tuple[float, ...]
    stiffness: tuple[float, ...] | None = None
    elastic: str = "linear"
    theta_s: tuple[float, ...] | None = None
    actuated: tuple[int, ...] = (0,)
    input: str = "torque"
    gravity: float = 9.81
    _derived: dict[str, Any] | None = field(default=None, init=False, repr=False, compare=False, hash=False)

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        masses = self.masses
        if np.isscalar(masses) or isinstance(masses, (str, bytes)):
            raise ValueError(f"masses must be a sequence with one entry per link, got {masses!r}")
        n = len(masses)
        if n < 1:
            raise ValueError(f"masses must have at least one entry (dofs >= 1), got {masses!r}")
        set_("masses", float_tuple("masses", masses, positive=True))
        set_("inertias", float_tuple("inertias", self.inertias, length=n, positive=True))
        set_("lengths", float_tuple("lengths", self.lengths, length=n, positive=True))
        set_("com", float_tuple("com", self.com, length=n, nonnegative=True))
        set_("damping", float_tuple("damping", self.damping, length=n, nonnegative=True))
        choice("elastic", self.elastic, ELASTIC_LAWS)
        choice("input", self.input, INPUT_KINDS)
        if self.elastic == "linear":
            if self.stiffness is None:
                raise ValueError("stiffness is required when elastic='linear'")
            set_("stiffness", float_tuple("stiffness", self.stiffness, length=n, nonnegative=True))
            if self.theta_s is not None:
                raise ValueError(f"theta_s is only used with elastic='qbmove', got {self.theta_s!r}")
        else:
            if self.theta_s is None:
                raise ValueError("theta_s is required when elastic='qbmove'")
            set_("theta_s", float_tuple("theta_s", self.theta_s, length=n))
            lo, hi = THETA_S_RANGE
            for i, ts in enumerate(self.theta_s):
                if not lo <= ts <= hi + 1e-12:
                    raise ValueError(
                        f"theta_s[{i}] must be a qbMove preset in [0, 45] degrees, got {ts!r} rad "
                        f"({math.degrees(ts):.4g} degrees)"
                    )
            if self.stiffness is not None:
                raise ValueError(
                    f"stiffness is only used with elastic='linear' (qbMove stiffness comes from "
                    f"theta_s), got {self.stiffness!r}"
                )
        act = self.actuated
        if np.isscalar(act):
            act = (act,)
        act = tuple(act)
        if len(act) < 1:
            raise ValueError(f"actuated must name at least one joint, got {self.actuated!r}")
        for a in act:
            if isinstance(a, bool) or not isinstance(a, (int, np.integer)) or not 0 <= a < n:
                raise ValueError(f"actuated indices must be integers in [0, {n - 1}], got {self.actuated!r}")
        if len(set(act)) != len(act):
            raise ValueError(f"actuated indices must be distinct, got {self.actuated!r}")
        set_("actuated", tuple(sorted(int(a) for a in act)))
        if self.input == "equilibrium":
            coeff = self._elastic_coefficients()[0]
            for a in self.actuated:
                if coeff[a] <= 0.0:
                    raise ValueError(
                        f"input='equilibrium' needs a spring at every actuated joint; joint {a} "
                        f"has stiffness {coeff[a]!r}"
                    )
        set_("gravity", finite_float("gravity", self.gravity, nonnegative=True))
        set_("_derived", {})

    # ------------------------------------------------------------------ constructors
    @classmethod
    def paper(
        cls,
        dofs: int = 2,
        *,
        elastic: str = "linear",
        theta_s: float | None = None,
        payload: float | None = None,
        input: str | None = None,
        **overrides,
    ) -> ArmParams:
        """The arm of Sec. IV-A with ``dofs`` links and joint 1 actuated.

        m = 0.55 kg, J = 0.01 kg m^2, l = 0.089 m, a = 0.085 m, F = 0.1 N m s/rad,
        K = 1 N m/rad, g = 9.81 m/s^2 for every link and joint.

        Parameters
        ----------
        dofs : int
            Number of links n >= 1.
        elastic : {"linear", "qbmove"}
            With ``"qbmove"`` every joint is a qbMove Advanced with preset ``theta_s``
            (default 16 deg, about 1 N m/rad) and the input defaults to the motor
            equilibrium theta_e (Sec. IV-B).
        theta_s : float, optional
            qbMove preset [rad] for every joint.
        payload : float, optional
            Mass of the last link [kg] (the m_2 of Table I's experiments).
        input : {"torque", "equilibrium"}, optional
            Input kind; default ``"torque"`` for linear springs, ``"equilibrium"`` for qbMove.
        **overrides
            Any other field of :class:`ArmParams`.
        """
        if isinstance(dofs, bool) or not isinstance(dofs, (int, np.integer)) or dofs < 1:
            raise ValueError(f"dofs must be an integer >= 1, got {dofs!r}")
        choice("elastic", elastic, ELASTIC_LAWS)
        n = int(dofs)
        masses = [0.55] * n
        if payload is not None:
            masses[-1] = finite_float("payload", payload, positive=True)
        kw: dict[str, Any]  # keywords of ArmParams
        kw = dict(
            masses=masses,
            inertias=[0.01] * n,
            lengths=[0.089] * n,
            com=[0.085] * n,
            damping=[0.1] * n,
            gravity=9.81,
            actuated=(0,),
        )
        if elastic == "linear":
            if theta_s is not None:
                raise ValueError(f"theta_s is only used with elastic='qbmove', got {theta_s!r}")
            kw.update(stiffness=[1.0] * n, elastic="linear", input=input or "torque")
        else:
            ts = math.radians(16.0) if theta_s is None else finite_float("theta_s", theta_s)
            kw.update(theta_s=[ts] * n, elastic="qbmove", input=input or "equilibrium")
        kw.update(overrides)
        return cls(**kw)

    def replace(self, **changes) -> ArmParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The fields as JSON-ready values (tuples as lists), read back by :meth:`from_dict`."""
        out: dict[str, Any] = {}
        for f in ARM_FIELDS:
            v = getattr(self, f)
            out[f] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, d, name: str = "arm") -> ArmParams:
        """An arm from a dict of its fields (:meth:`to_dict`; missing optional fields take their defaults).

        A dict that holds the fields under ``"arm"`` (as ``identify`` writes its fit) is read too.
        ``name`` is what an error names (a file, a key). Raises ValueError for an unknown field or
        an unacceptable value.
        """
        if isinstance(d, dict) and isinstance(d.get("arm"), dict):
            d = d["arm"]
        if not isinstance(d, dict):
            raise ValueError(f"{name}: expected a JSON object with the fields of ArmParams, got {type(d).__name__}")
        bad = sorted(set(d) - set(ARM_FIELDS))
        if bad:
            raise ValueError(f"{name}: unknown field {bad[0]!r} (fields: {', '.join(ARM_FIELDS)})")
        kw: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
        try:
            return cls(**kw)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name}: {exc}") from None

    def perturbed(self, rng: np.random.Generator, delta: float) -> ArmParams:
        """A copy with every physical parameter multiplied by a factor drawn in [1-delta, 1+delta].

        Masses, inertias, lengths, centre-of-mass distances, damping and stiffness (or the
        qbMove torque constant, through theta_s) are perturbed independently per link.
        Gravity, the elastic law and the actuation are kept. Used for the nominal model of
        the controller (Sec. IV-A: delta = 0.25). A perturbed qbMove preset is kept within
        :data:`THETA_S_RANGE`.
        """
        delta = finite_float("uncertainty", delta, nonnegative=True)
        if delta >= 1.0:
            raise ValueError(f"uncertainty must be in [0, 1), got {delta!r}")
        n = self.n

        def draw(values):
            return tuple(float(v) * f for v, f in zip(values, rng.uniform(1 - delta, 1 + delta, n), strict=True))

        kw = dict(
            masses=draw(self.masses),
            inertias=draw(self.inertias),
            lengths=draw(self.lengths),
            com=draw(self.com),
            damping=draw(self.damping),
        )
        if self.elastic == "linear":
            assert self.stiffness is not None  # validated in __post_init__
            kw["stiffness"] = draw(self.stiffness)
        else:
            assert self.theta_s is not None  # validated in __post_init__
            # perturb the stiffness at zero deflection and map back to a preset (within the range)
            k0 = [_el.qbmove_stiffness(t) for t in self.theta_s]
            kw["theta_s"] = tuple(
                min(_el.qbmove_preset(max(k, 2 * _el.QBMOVE_KAPPA * _el.QBMOVE_IOTA)), THETA_S_RANGE[1])
                for k in draw(k0)
            )
        return self.replace(**kw)

    def linearized_springs(self) -> ArmParams:
        """The same arm with each qbMove replaced by a linear spring of its zero-deflection stiffness.

        This is the nominal model of the paper's experiments (``nominal="linear-springs"`` of
        :func:`compliant_ilc.swing_up`): joint i gets ``K_ii = sigma_i(0) = 2 kappa iota
        cosh(kappa theta_s,i)`` (Sec. IV-B, the stiffness of tau_e at zero deflection), so
        theta_s = 20 deg is modelled as K = 1.57 N m/rad and 16 deg as 1.0 N m/rad. The input
        kind is kept: a motor equilibrium theta_e then acts through ``K (q - theta_e)``. An arm
        with linear springs is returned unchanged.
        """
        if self.elastic == "linear":
            return self
        assert self.theta_s is not None  # validated in __post_init__
        return self.replace(
            elastic="linear", theta_s=None, stiffness=tuple(_el.qbmove_stiffness(t) for t in self.theta_s)
        )

    # ------------------------------------------------------------------ sizes and matrices
    @property
    def n(self) -> int:
        """Number of joints (degrees of freedom)."""
        return len(self.masses)

    @property
    def dofs(self) -> int:
        """Alias of :attr:`n`."""
        return len(self.masses)

    @property
    def m(self) -> int:
        """Number of inputs (actuated joints)."""
        return len(self.actuated)

    @property
    def S(self) -> np.ndarray:
        """Underactuation matrix S, shape (n, m), with ones at the actuated joints."""
        S = np.zeros((self.n, self.m))
        S[list(self.actuated), range(self.m)] = 1.0
        return S

    def _elastic_coefficients(self):
        n = len(self.masses)
        if self.elastic == "linear":
            coeff = np.asarray(self.stiffness, dtype=float)
            kappa = np.zeros(n)
        else:
            ts = np.asarray(self.theta_s, dtype=float)
            coeff = 2.0 * _el.QBMOVE_IOTA * np.cosh(_el.QBMOVE_KAPPA * ts)
            kappa = np.full(n, _el.QBMOVE_KAPPA)
        return coeff, kappa

    @property
    def elastic_coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint ``(A, kappa)`` of the elastic law, each shape (n,); see ``elastic``."""
        c, k = self._elastic_coefficients()
        return c.copy(), k.copy()

    @property
    def zero_stiffness(self) -> np.ndarray:
        """Joint stiffness at zero deflection [N m/rad], shape (n,) (K for linear springs)."""
        c, k = self._elastic_coefficients()
        return np.where(k == 0.0, c, c * k)

    @property
    def inertia_coefficients(self) -> np.ndarray:
        """Constant coefficients h_ks [kg m^2], shape (n, n), of the absolute-angle inertia matrix.

        ``H(phi)_ks = h_ks cos(phi_k - phi_s)`` with absolute link angles ``phi = cumsum(q)``.
        ``h_kk = J_k + m_k a_k^2 + l_k^2 sum_{i>k} m_i`` and, for ``k < s``,
        ``h_ks = l_k (m_s a_s + l_s sum_{i>s} m_i)``.
        """
        d = self._derived
        assert d is not None  # set in __post_init__
        if "h" not in d:
            m = np.asarray(self.masses)
            J = np.asarray(self.inertias)
            l = np.asarray(self.lengths)
            a = np.asarray(self.com)
            n = self.n
            tail = np.concatenate([np.cumsum(m[::-1])[::-1][1:], [0.0]])  # sum_{i>k} m_i
            mu = m * a + l * tail
            h = np.empty((n, n))
            for k in range(n):
                h[k, k] = J[k] + m[k] * a[k] ** 2 + l[k] ** 2 * tail[k]
                for s in range(k + 1, n):
                    h[k, s] = h[s, k] = l[k] * mu[s]
            d["h"] = h
            d["mu"] = mu
        return d["h"].copy()

    @property
    def gravity_coefficients(self) -> np.ndarray:
        """``mu_k = m_k a_k + l_k sum_{i>k} m_i`` [kg m], shape (n,): U = -g sum mu_k cos(phi_k)."""
        _ = self.inertia_coefficients  # computes and caches both coefficient sets
        assert self._derived is not None  # set in __post_init__
        return self._derived["mu"].copy()

    # ------------------------------------------------------------------ dynamics (reference)
    def mass_matrix(self, q):
        """Inertia matrix M(q) [kg m^2], shape (n, n); see ``dynamics.mass_matrix``."""
        from . import dynamics

        return dynamics.mass_matrix(self, q)

    def coriolis(self, q, qd):
        """Coriolis and centrifugal torques C(q, qd) qd [N m], shape (n,)."""
        from . import dynamics

        return dynamics.coriolis(self, q, qd)

    def gravity_torque(self, q):
        """Gravity torques G(q) = dU_g/dq [N m], shape (n,)."""
        from . import dynamics

        return dynamics.gravity_torque(self, q)

    def gravity_jacobian(self, q):
        """dG/dq [N m/rad], shape (n, n) (symmetric)."""
        from . import dynamics

        return dynamics.gravity_jacobian(self, q)

    def elastic_torque(self, q, theta_e=None):
        """Spring torques T(q - theta_e) [N m], shape (n,); ``theta_e`` defaults to zero."""
        from . import dynamics

        return dynamics.elastic_torque(self, q, theta_e)

    def elastic_stiffness(self, q, theta_e=None):
        """dT/dq [N m/rad], shape (n, n) (diagonal)."""
        from . import dynamics

        return dynamics.elastic_stiffness(self, q, theta_e)

    def bias(self, q, qd):
        """N(q, qd) = C(q, qd) qd + G(q) + F qd + T(q) [N m], shape (n,) (eq. 4, theta_e = 0)."""
        from . import dynamics

        return dynamics.bias(self, q, qd)

    def input_torque(self, q, u):
        """Generalized torque [N m], shape (n,), that the input ``u`` (m,) adds at ``q``."""
        from . import dynamics

        return dynamics.input_torque(self, q, u)

    def input_for_torque(self, q, tau):
        """Input (m,) whose generalized torque on the actuated joints at ``q`` is ``tau`` (m,) [N m]."""
        from . import dynamics

        return dynamics.input_for_torque(self, q, tau)

    def forward_dynamics(self, q, qd, u):
        """Joint accelerations qdd [rad/s^2], shape (n,), from eq. (1)."""
        from . import dynamics

        return dynamics.forward_dynamics(self, q, qd, u)

    def kinetic_energy(self, q, qd):
        """Kinetic energy 0.5 qd^T M(q) qd [J]."""
        from . import dynamics

        return dynamics.kinetic_energy(self, q, qd)

    def potential_energy(self, q, theta_e=None):
        """Gravity plus elastic potential energy [J] (zero hanging at rest with theta_e = 0)."""
        from . import dynamics

        return dynamics.potential_energy(self, q, theta_e)

    def equilibrium_input(self, q=None, *, atol: float = 1e-8):
        """Input (m,) that holds the arm at rest at ``q`` (default the upright (pi, 0, ..., 0)).

        Raises ValueError if ``q`` cannot be held with the actuated joints alone (the passive
        joints' gravity and spring torques do not balance).
        """
        from . import dynamics

        return dynamics.equilibrium_input(self, q, atol=atol)

    def upright(self) -> np.ndarray:
        """The upright configuration q = (pi, 0, ..., 0) [rad], shape (n,)."""
        q = np.zeros(self.n)
        q[0] = np.pi
        return q

    def to_mjcf(self, *, dt: float = 1e-3) -> str:
        """MJCF text of this arm for MuJoCo (RK4 step ``dt`` [s]); see ``mjcf.to_mjcf``."""
        from . import mjcf

        return mjcf.to_mjcf(self, dt=dt)

    def tip_position(self, q):
        """Cartesian positions [m] of every joint and the tip, shape (n + 1, 2); joint 1 at the origin."""
        from . import dynamics

        return dynamics.joint_positions(self, q)
