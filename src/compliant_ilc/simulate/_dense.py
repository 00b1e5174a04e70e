"""Small dense linear algebra (m x m, the inputs of an arm) without allocation, for the compiled loop.

These are leaves inlined into the closed-loop sample of :mod:`.kernels` (an edit here drops the
cached kernels: :func:`compliant_ilc._jit.drop_stale_kernels`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .._jit import kernel_options

# allocation-free, inlined by LLVM into their callers, called only from compiled code
_LEAF = kernel_options().leaf


@nb.njit(**_LEAF)
def solve_small_ws(A, b, x, W, r):
    """Solve the small dense system A x = b by Gaussian elimination with partial pivoting.

    ``W`` (m, m) and ``r`` (m,) are scratch; ``A`` and ``b`` are not modified.
    """
    m = A.shape[0]
    if m == 1:  # the usual single-input arm: the same arithmetic without the loops
        a = A[0, 0]
        if abs(a) == 0.0 or not np.isfinite(abs(a)):
            return False
        x[0] = b[0] / a
        return True
    for i in range(m):
        r[i] = b[i]
        for j in range(m):
            W[i, j] = A[i, j]
    for c in range(m):
        piv = c
        best = abs(W[c, c])
        for i in range(c + 1, m):
            if abs(W[i, c]) > best:
                best = abs(W[i, c])
                piv = i
        if best == 0.0 or not np.isfinite(best):
            return False
        if piv != c:
            for j in range(m):
                t = W[c, j]
                W[c, j] = W[piv, j]
                W[piv, j] = t
            t = r[c]
            r[c] = r[piv]
            r[piv] = t
        for i in range(c + 1, m):
            f = W[i, c] / W[c, c]
            for j in range(c, m):
                W[i, j] -= f * W[c, j]
            r[i] -= f * r[c]
    for i in range(m - 1, -1, -1):
        v = r[i]
        for j in range(i + 1, m):
            v -= W[i, j] * x[j]
        x[i] = v / W[i, i]
    return True


@nb.njit(**_LEAF)
def _invert_small_ws(A, Ainv, W, e, x, r):
    """Inverse of the small matrix ``A`` into ``Ainv``; scratch ``W`` (m, m), ``e, x, r`` (m,)."""
    m = A.shape[0]
    if m == 1:
        a = A[0, 0]
        if abs(a) == 0.0 or not np.isfinite(abs(a)):
            return False
        Ainv[0, 0] = 1.0 / a
        return True
    for j in range(m):
        for i in range(m):
            e[i] = 0.0
        e[j] = 1.0
        if not solve_small_ws(A, e, x, W, r):
            return False
        for i in range(m):
            Ainv[i, j] = x[i]
    return True


@nb.njit(**_LEAF)
def dinv_gain(D, scale, G, W, e, x, r):
    """Gamma = scale * D^{-1} into ``G`` (m, m); False if D is singular. Scratch as :func:`_invert_small_ws`."""
    if not _invert_small_ws(D, G, W, e, x, r):
        return False
    m = D.shape[0]
    for i in range(m):
        for j in range(m):
            G[i, j] *= scale
    return True
