"""Small dense systems solved in a kernel with LAPACK's ``gesv`` arithmetic as numpy's OpenBLAS
runs it, so a compiled Gauss–Newton step equals the numpy formulation's bit for bit.

``np.linalg.solve`` of a k×k system (k ≤ 8) in OpenBLAS is the unblocked ``getf2`` — left-looking:
each column's entries reduced by one dot product over the factor computed so far (``dot``, and
``gemv``'s short-row tail: a sequential sum, fused multiply–adds), the first largest pivot, the
column below scaled by the pivot's reciprocal — then ``getrs`` as two triangular solves by
``axpy`` (fused multiply–adds; the upper one divides by the diagonal). The same order and the same
fused operations here (:func:`fma` is LLVM's, correctly rounded on any CPU). Measured equal on
every row of 20 000 random scaled normal systems and on the estimator's runs (this machine's
OpenBLAS Haswell kernels). Other OpenBLAS kernel sets order their sums differently
(``OPENBLAS_CORETYPE=Zen``, ``SandyBridge``, ``Prescott`` measured): then the two agree to
rounding, not bit for bit — on the estimator's near-singular scaled systems up to 1.3e-5
relative, their conditioning. tests/test_kernels_fit.py compares with ``np.linalg.solve``:
bit for bit where the order is the same, to the backward error elsewhere.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic


@intrinsic
def fma(typingctx, a, b, c):
    """a·b + c rounded once (LLVM's ``llvm.fma.f64``), in compiled code only."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@njit(cache=True, nogil=True, inline="always")
def solve_small(s, rhs, out, work, piv):
    """``out`` (k,) = s⁻¹·rhs for one system ``s`` (k, k) (not modified), as OpenBLAS's ``gesv``.

    ``work`` (k, k) float and ``piv`` (k,) int are scratch (allocated once by the caller). A zero
    pivot gives inf/NaN (LAPACK reports it; the callers' ridge keeps their systems regular).
    """
    n = s.shape[0]
    for i in range(n):
        for j in range(n):
            work[i, j] = s[i, j]
    a = work
    for j in range(n):
        for i in range(j):  # the earlier row swaps on this column
            ip = piv[i]
            if ip != i:
                a[i, j], a[ip, j] = a[ip, j], a[i, j]
        for i in range(1, n):  # U above the diagonal (dot), the column below (gemv's tail)
            kmax = i if i < j else j
            if kmax == 0:
                continue
            t = 0.0
            for k in range(kmax):
                t = fma(a[i, k], a[k, j], t)
            a[i, j] = a[i, j] - t
        p = j
        big = abs(a[j, j])
        for i in range(j + 1, n):
            if abs(a[i, j]) > big:
                big = abs(a[i, j])
                p = i
        piv[j] = p
        inv = 1.0 / a[p, j]
        if p != j:
            for k in range(j + 1):
                a[j, k], a[p, k] = a[p, k], a[j, k]
        for i in range(j + 1, n):
            a[i, j] = inv * a[i, j]
    for i in range(n):
        out[i] = rhs[i]
    for i in range(n):
        p = piv[i]
        if p != i:
            out[i], out[p] = out[p], out[i]
    for i in range(n):  # unit lower
        m = -out[i]
        for k in range(i + 1, n):
            out[k] = fma(m, a[k, i], out[k])
    for i in range(n - 1, -1, -1):  # upper
        out[i] /= a[i, i]
        m = -out[i]
        for k in range(i):
            out[k] = fma(m, a[k, i], out[k])


@njit(cache=True, nogil=True)
def solve_rows(s, rhs):
    """``np.linalg.solve(s, rhs[..., None])[..., 0]`` for ``s`` (m, k, k), ``rhs`` (m, k)."""
    m, k = rhs.shape
    out = np.empty((m, k))
    work = np.empty((k, k))
    piv = np.empty(k, dtype=np.int64)
    for i in range(m):
        solve_small(s[i], rhs[i], out[i], work, piv)
    return out
