"""The sampled closed loop along a trajectory: Jacobians of one sample, upright step matrix, Proposition 1.

:class:`SampledLoop` packs a plant, the controller's nominal model, the output and the feedback
for the compiled closed-loop sample (:func:`.kernels.closed_loop_sample`) and calls its drivers:
the Jacobians of one sample along a trajectory (the linearization of the sampled closed loop:
RK4 plant, input held over a sample, the feedback of eq. 7 evaluated as in a trial), the step
matrix at the upright, and the feedback law with its q-derivative at recorded states, from which
Proposition 1's stiffness change follows.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .._checks import choice
from ..model import elastic as _el
from ..model.kernels import pack
from ..model.params import ArmParams
from ..system.feedback import Feedback
from ..system.lab import Lab, as_lab
from . import _groups as _g
from . import _lab
from . import kernels as _sk
from ._parallel import in_parallel
from .trial import law_model

__all__ = ["SampledLoop"]


def _array(a, shape=None) -> np.ndarray:
    a = _g.c_float(a)  # one array type for the compiled drivers (see c_float)
    return a if shape is None else a.reshape(shape)


class SampledLoop:
    """Packed plant and controller models plus the feedback's parameters, for the compiled sample.

    Parameters
    ----------
    plant : ArmParams
        The arm whose dynamics close the loop.
    nominal : ArmParams
        The controller's model (``Gamma = D_nom^{-1}``).
    C : array_like, shape (m, n)
        Output matrix.
    feedback : Feedback or None
        The in-trial feedback (None: open loop).
    dt : float
        Sample time [s].
    lab : Lab or {"ideal", "testbed"}, optional
        Laboratory effects of the loop (:class:`~compliant_ilc.system.lab.Lab`). The state
        vector then includes the laboratory's memory (servo positions, delay line, held
        command); the encoder's rounding and the noises are left out (the rounding has a zero
        derivative almost everywhere).
    """

    def __init__(
        self,
        plant: ArmParams,
        nominal: ArmParams,
        C: np.ndarray,
        feedback: Feedback | None,
        dt: float,
        *,
        lab: Lab | str | None = None,
    ):
        self.plant, self.nominal = plant, nominal
        self.pp = pack(plant)
        self.C = _array(C)
        self.dt = float(dt)
        lab = as_lab(lab)
        self.lab = None if lab is None else lab.without("quantization", "encoder_noise", "input_noise")
        self.lab_params = _lab.lab_params(self.lab, plant, self.dt)
        self._eq = None
        self.set_feedback(feedback)

    def set_feedback(self, feedback: Feedback | None):
        """Use ``feedback`` (None: open loop) from now on."""
        self.feedback = feedback
        # the model the law evaluates (the feedback's own, else the controller's nominal), packed
        # again only when it changes (a search sets many feedbacks of one model)
        model = law_model(feedback, self.nominal)
        if getattr(self, "_law_model", None) is not model:
            self._law_model, self.pn = model, pack(model)
        self.law = _g.law_params(feedback, self.C, self.dt, self.lab_params.period)
        self.Ad, self.Bd = self.law.Ad, self.law.Bd
        self.loop = _g.loop_params(self.pp, self.pn, self.law, self.lab_params, self.dt)
        n, m = self.plant.n, self.plant.m
        self.nx = 2 * n + (3 * m if self.measured else 0) + _lab.lab_exposed(self.lab_params, n, m)

    def lab_history(self, Q, U, *, start=None) -> np.ndarray:
        """The laboratory's memory (K, nw) along recorded angles ``Q`` (K, n) and commands ``U`` (K, m).

        ``start`` (m,): the input the servo started at (the first feedforward sample; default
        ``U[0]``). See :func:`compliant_ilc.simulate._lab.lab_history`; (K, 0) without a laboratory.
        """
        return _lab.lab_history(self.lab_params, _array(Q), _array(U), start=None if start is None else _array(start))

    @property
    def shift_block(self) -> tuple[int, int]:
        """The states ``[s0, s1)`` of the delay line that only move one place on at each sample.

        Column ``j`` of such a state has a single entry in :meth:`linearize`'s ``F``, at row
        ``j + n`` (every delayed angle but the oldest is copied to the next slot), and row
        ``j + n`` only that one; ``s0 == s1`` without a delay of two or more samples
        (:func:`._groups.shift_states`, the linearization kernel's own).
        """
        return _g.shift_states(self.lab_params, self.plant.n, self.plant.m, 3 * self.plant.m if self.measured else 0)

    @property
    def measured(self) -> bool:
        """The feedback estimates the output's derivatives by its filter, whose state is then part of x."""
        return self.law.mode == _g.MODE_MEASURED

    def _path(self, Q, QD, Z, W, UFF, YD) -> _g.Trajectory:
        """The recorded states ``Q`` (K, n) and the rest as the compiled drivers take them."""
        K, n = Q.shape
        m = self.plant.m
        W = self.lab_history(Q, _array(UFF, (K, m))) if W is None else _array(W)
        return _g.Trajectory(Q, _array(QD), _array(Z, (K, 3, m)), W, _array(UFF, (K, m)), _array(YD, (K, 3, m)))

    def linearization_shapes(self, K: int, *, inputs: bool = True, shift: bool = True) -> tuple[tuple, tuple]:
        """The shapes of the two arrays :meth:`linearize` returns for K samples with these options
        (``F`` and ``G``, or ``F`` and ``V`` with ``shift=False``), e.g. for its ``out``."""
        if not shift and inputs:
            raise ValueError("shift=False linearizes the state alone: give inputs=False with it")
        if shift:
            return (K - 1, self.nx, self.nx), (K - 1, self.nx, self.plant.m if inputs else 0)
        ns = self.shift_block[1] - self.shift_block[0]
        return (K - 1, self.nx - ns, self.nx - ns), (K - 1, ns)

    def linearize(
        self,
        Q,
        QD,
        Z,
        UFF,
        YD,
        h=1e-6,
        *,
        W=None,
        inputs: bool = True,
        shift: bool = True,
        out=None,
        differences: str = "central",
    ):
        """Jacobians of the sampled closed loop along a trajectory, by finite differences of one sample.

        Parameters
        ----------
        Q, QD : array_like, shape (K, n)
            Joint angles [rad] and velocities [rad/s]; the measured positions equal Q (no noise).
        Z : array_like, shape (K, 3, m)
            Filter states (used in measured mode).
        UFF : array_like, shape (K, m)
            Feedforward.
        YD : array_like, shape (K, 3, m)
            Reference as the controller compares it (filtered in measured mode).
        h : float
            Difference step.
        W : array_like, shape (K, nw), optional
            The laboratory's memory along the trajectory (a trial's ``lab_state``); default
            :meth:`lab_history` of ``Q`` and ``UFF``.
        inputs : bool
            Also differentiate with respect to the feedforward (``G``); False skips those m
            columns (2 m of the 2 (nx + m) samples per sample with central differences, m of the
            1 + nx + m with forward ones) and returns ``G`` with no columns (``F`` is the same bit
            for bit).
        shift : bool
            Keep the rows and columns of the delay line's shifted states (:attr:`shift_block`)
            in ``F``. False (with ``inputs=False``): ``F`` holds only the other states' rows and
            columns, ``(K - 1, nx - ns, nx - ns)`` with ``ns`` the shifted states, and the second
            array returned is ``V`` (K - 1, ns), the shifted states' single entries (column
            ``j``'s at row ``j + n``); the same numbers as the full ``F``, whose other entries in
            those rows and columns are zeros, without its size (a 40 ms delay line at 1 kHz has
            87 states, of which 78 shifted: 6 MB instead of 303 MB for 5000 samples).
        out : (ndarray, ndarray), optional
            Arrays of the shapes of ``F`` and ``G`` (``F`` and ``V`` with ``shift=False``;
            float, C-contiguous) to write them into, as a caller that linearizes many trials of
            one length reuses them (a fresh array of a long trial with a delay line is hundreds
            of MB, whose pages the system hands out anew on every call).
        differences : {"central", "forward"}
            ``"central"``: ``(x_{k+1}(x_k + h e_j) - x_{k+1}(x_k - h e_j)) / (2 h)``, two samples
            per column, truncation error O(h^2). ``"forward"``: ``(x_{k+1}(x_k + h e_j) -
            x_{k+1}(x_k)) / h``, one sample per column and one unperturbed, so about half the
            cost, truncation error O(h). The swing design's growth along a trial takes it with
            h = 1e-7, within 3e-7 of each sample's largest entry of the central differences on
            the testbed (:func:`compliant_ilc.analysis.design.feedback.design_feedback`).

        Returns
        -------
        F : ndarray, shape (K - 1, nx, nx)
            ``d x_{k+1} / d x_k`` with ``x = (q, qd)``, plus the filter state row by row in
            measured mode (``nx = 2 n + 3 m``), plus the laboratory's memory but its tick counter.
        G : ndarray, shape (K - 1, nx, m), or (K - 1, nx, 0) with ``inputs=False``
            ``d x_{k+1} / d uff_k``; ``V`` with ``shift=False``.

        Raises
        ------
        ValueError
            When one sample cannot be evaluated (singular decoupling or mass matrix, or the
            implicit feedback does not converge).

        Notes
        -----
        The samples are independent and run in chunks on ``numba.get_num_threads()`` threads;
        the result does not depend on their number.
        """
        choice("differences", differences, ("central", "forward"))
        Q = _array(Q)
        K = Q.shape[0]
        names = ("F", "G") if shift else ("F", "V")
        shapes = self.linearization_shapes(K, inputs=inputs, shift=shift)
        if out is None:
            F, G = np.empty(shapes[0]), np.empty(shapes[1])
        else:
            if not (isinstance(out, tuple) and len(out) == 2):
                raise ValueError(f"out must be a pair of arrays ({', '.join(names)}), got {type(out).__name__}")
            F, G = out
            for name, a, shape in zip(names, (F, G), shapes, strict=True):
                if not (
                    isinstance(a, np.ndarray)
                    and a.shape == shape
                    and a.dtype == np.float64
                    and a.flags.c_contiguous
                    and a.flags.writeable
                ):
                    raise ValueError(f"out: {name} must be a writable C-contiguous float array of shape {shape}")
        # chunks of samples on the threads; a few per thread even out a thread that is slowed down
        steps = K - 1
        nchunk = max(1, min(steps, 4 * nb.get_num_threads()))
        jac = _g.Jacobians(F, G, np.empty((0, 0))) if shift else _g.Jacobians(F, np.empty((K - 1, self.nx, 0)), G)
        args = (self.loop, self._path(Q, QD, Z, W, UFF, YD), float(h), jac)
        forward = differences == "forward"
        chunks = [args + ((c * steps) // nchunk, ((c + 1) * steps) // nchunk, False, forward) for c in range(nchunk)]
        fail = np.array(in_parallel(_sk.linearize_samples, chunks))
        bad = fail[fail >= 0]
        if bad.size:
            raise ValueError(
                f"the nominal closed loop cannot be linearized at t = {int(bad.min()) * self.dt:.3f} s "
                "(singular decoupling or mass matrix along the recorded trial)"
            )
        return F, G

    def feedback_along(self, Q, QD, Z, UFF, YD, *, step: float = 0.0, W=None):
        """The feedback law of the trial at recorded states, and its derivative with respect to q.

        Parameters
        ----------
        Q, QD, Z, UFF, YD : array_like
            As in :meth:`linearize` (K samples); the measured positions are Q.
        step : float
            Central-difference step [rad] of ``d u_fb / d q``; 0 skips the derivative.
        W : array_like, shape (K, nw), optional
            The laboratory's memory, as in :meth:`linearize` (with a delay, the law reads the
            delayed angles of ``W``, so ``d u_fb / d q`` is zero).

        Returns
        -------
        u, u_fb : ndarray, shape (K, m)
            Applied input and its feedback part, as the trial's sample computes them.
        du_fb_dq : ndarray, shape (K, m, n) or (0, m, n)
            ``d u_fb / d q``: in measured mode the position estimate moves with the output
            (the filter's gain at zero frequency is 1); q', the derivative estimates, u_ff
            and y_d are held.
        status : ndarray of int, shape (K,)
            0, or the status code (:data:`.kernels.STATUS_MESSAGES`) of the sample that failed.
        """
        Q = _array(Q)
        K, n = Q.shape
        m = self.plant.m
        U, UFB = np.empty((K, m)), np.empty((K, m))
        DUDQ = np.empty((K if step > 0.0 else 0, m, n))
        status = np.empty(K, dtype=np.int64)
        law_out = _g.LawRecords(U, UFB, DUDQ, status)
        _sk.feedback_samples(self.loop, self._path(Q, QD, Z, W, UFF, YD), float(step), law_out)
        return U, UFB, DUDQ, status

    def stiffness_along(self, Q, QD, Z, UFF, YD, *, step: float = 1e-6):
        """Torque-equivalent ``d tau_fb / d q`` of the feedback law at recorded states (Proposition 1).

        Returns ``(dtau_dq (K, m, n) [N m/rad], status (K,))``, ``status`` as in
        :meth:`feedback_along`. For torque input ``tau = u``; for a motor-equilibrium input
        ``d tau = sigma_a(q_a - u) d u`` to first order, with ``u`` the applied input.
        """
        U, _, D, status = self.feedback_along(Q, QD, Z, UFF, YD, step=step)
        p = self.plant
        if p.input == "equilibrium":
            coeff, kappa = p.elastic_coefficients
            a = list(p.actuated)
            sig = _el.elastic_stiffness(_array(Q)[:, a] - U, coeff[a], kappa[a])
            with np.errstate(over="ignore"):  # inf far beyond the spring's range (elastic_stiffness)
                D = sig[:, :, None] * D
        return D, status

    def _equilibrium(self):
        """Two samples at rest at the plant's upright with its equilibrium input (cached)."""
        if self._eq is None:
            p = self.plant
            m = p.m
            q_up = p.upright()
            u_eq = p.equilibrium_input(q_up)
            y_up = self.C @ q_up
            yd = np.zeros((2, 3, m))
            yd[:, 0] = y_up
            Z = np.zeros((2, 3, m))
            Z[:, 0] = y_up
            self._eq = (np.vstack([q_up, q_up]), np.zeros((2, p.n)), Z, np.vstack([u_eq, u_eq]), yd)
        return self._eq

    def equilibrium_step_matrix(self, h=1e-6):
        """d x_{k+1} / d x_k of the sampled closed loop at the plant's upright (nx, nx)."""
        Q, QD, Z, U, yd = self._equilibrium()
        F, _ = self.linearize(Q, QD, Z, U, yd, h=h)
        return F[0]

    def feedback_stiffness(self, q, qd, z, uff, yd, h=1e-6) -> float:
        """Proposition 1 at one state: ``max_i sum_j |S d tau_fb,i / dq_j|`` [N m/rad], ``inf`` if not defined.

        ``q``, ``qd`` (n,), ``z`` (3, m), ``uff`` (m,), ``yd`` (3, m); see :meth:`stiffness_along`.
        """
        if self.feedback is None:
            return 0.0
        n, m = self.plant.n, self.plant.m
        D, status = self.stiffness_along(
            _array(q, (1, n)),
            _array(qd, (1, n)),
            _array(z, (1, 3, m)),
            _array(uff, (1, m)),
            _array(yd, (1, 3, m)),
            step=h,
        )
        if status[0] != 0:
            return math.inf
        return float(np.max(np.sum(np.abs(D[0]), axis=1)))

    def upright_stiffness(self, h=1e-6) -> float:
        """:meth:`feedback_stiffness` at rest at the plant's upright with its equilibrium input."""
        Q, QD, Z, U, yd = self._equilibrium()
        return self.feedback_stiffness(Q[0], QD[0], Z[0], U[0], yd[0], h=h)
