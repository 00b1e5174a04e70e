"""The multiple-shooting fit's Jacobian: its block form, its finite differences, the covariance."""

from __future__ import annotations

import numpy as np
from scipy.sparse.linalg import LinearOperator


class _Jac:
    """The fit's Jacobian in its block form: dense physical columns, one (rows_s, 2n) block per segment.

    Products are formed with :func:`numpy.einsum` (its own loops, not a threaded BLAS call:
    on a loaded machine a threaded matrix-vector product of this size costs tens of times
    more than the loop), and the segments' states are eliminated by their small blocks.
    """

    def __init__(self, P: np.ndarray, X: np.ndarray, sizes: list[int]):
        self.P, self.X = P, X
        self.starts = np.cumsum([0] + sizes[:-1]).astype(np.intp)
        self.sizes = np.asarray(sizes, dtype=np.intp)
        self.S = len(sizes)
        self.p = P.shape[1]
        self.shape = (P.shape[0], self.p + X.shape[1] * self.S)

    def matvec(self, v):
        v = np.ravel(v)
        V = v[self.p :].reshape(self.S, -1)
        rows = np.repeat(V, self.sizes, axis=0)  # each row's segment state, copied in blocks
        return np.einsum("ij,j->i", self.P, v[: self.p]) + np.einsum("ij,ij->i", self.X, rows)

    def rmatvec(self, w):
        w = np.ravel(w)
        top = np.einsum("ij,i->j", self.P, w)
        blocks = np.add.reduceat(self.X * w[:, None], self.starts, axis=0)
        return np.concatenate((top, blocks.ravel()))

    def operator(self) -> LinearOperator:
        return LinearOperator(self.shape, matvec=self.matvec, rmatvec=self.rmatvec, dtype=float)

    def column_norms(self) -> np.ndarray:
        top = np.sqrt(np.einsum("ij,ij->j", self.P, self.P))
        blocks = np.sqrt(np.add.reduceat(self.X**2, self.starts, axis=0))
        return np.r_[top, blocks.ravel()]

    def reduced(self) -> np.ndarray:
        """J^T J of the physical columns with the segments' states eliminated (Schur complement), (p, p)."""
        A = np.einsum("ki,kj->ij", self.P, self.P)
        ends = self.starts + self.sizes
        for a, b in zip(self.starts, ends, strict=True):
            Xs, Ps = self.X[a:b], self.P[a:b]
            Axx = np.einsum("ki,kj->ij", Xs, Xs)
            Axp = np.einsum("ki,kj->ij", Xs, Ps)
            A -= Axp.T @ np.linalg.lstsq(Axx, Axp, rcond=1e-12)[0]
        return 0.5 * (A + A.T)


def covariance(info: np.ndarray) -> np.ndarray:
    """The inverse of an information matrix, with infinite variance where a direction is not determined.

    Directions whose eigenvalue is below 1e-10 of the largest are unidentifiable from the data:
    every parameter with a share in one gets an infinite variance (and its covariances NaN),
    rather than the misleadingly small spread of a pseudo-inverse.
    """
    info = 0.5 * (info + info.T)
    w, V = np.linalg.eigh(info)
    top = max(float(w.max()), 1e-300) if w.size else 1.0
    good = w > 1e-10 * top
    cov = (V[:, good] / w[good]) @ V[:, good].T
    bad = np.any(np.abs(V[:, ~good]) > 1e-3, axis=1) if (~good).any() else np.zeros(len(w), dtype=bool)
    if bad.any():
        cov[bad, :] = np.nan
        cov[:, bad] = np.nan
        cov[bad, bad] = np.inf
    return cov


def _jacobian(funs, z: np.ndarray, f0: np.ndarray, sizes: list[int], n: int, npar: int, upper) -> _Jac:
    """Forward-difference Jacobian; the segments' state columns are perturbed together (block sparsity).

    ``funs`` maps a list of points to the list of their residuals (all the perturbed points
    are evaluated in one call, one batch of shootings); ``sizes`` holds the residuals of each
    segment, in order; ``z`` is the parameters (npar) followed by every segment's initial
    state (2n).
    """
    rows = np.cumsum([0] + sizes)
    points, steps = [], []
    for c in range(npar):
        h = 1.5e-8 * max(1.0, abs(z[c]))
        if z[c] + h > upper[c]:
            h = -h
        zz = z.copy()
        zz[c] += h
        points.append(zz)
        steps.append(h)
    for i in range(2 * n):
        cols = npar + 2 * n * np.arange(len(sizes)) + i
        h = 1.5e-8 * np.maximum(1.0, np.abs(z[cols]))
        zz = z.copy()
        zz[cols] += h
        points.append(zz)
        steps.append(np.repeat(h, np.diff(rows)))
    D = np.stack([(f - f0) / h for f, h in zip(funs(points), steps, strict=True)], axis=1)
    return _Jac(np.ascontiguousarray(D[:, :npar]), np.ascontiguousarray(D[:, npar:]), sizes)
