# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Bordered Hessenberg solves of the large-model condensation (issue #13, target 4).

:meth:`flutterlab.hbm.residual.HBMProblem._condense_hessenberg` reduces Q(V) once per speed to Hessenberg form
``Q = U Hs U^T``.  The bordered matrix of harmonic k (thesis Eqs 3.10-3.12, :mod:`flutterlab.hbm.residual`) is then
``diag(U, I) Bh_k diag(U^T, I)`` with

    Bh_k = [[i k omega I - Hs, -U^T q_n], [E_v U, 0]]

and the condensation needs the last m columns of ``Bh_k^-1`` and of ``Bh_k^-T``.  Each column of Bh_k has its
nonzeros on the diagonal, on the subdiagonal and in the m border rows, so Gaussian elimination with partial
pivoting among those m + 2 candidates keeps the structure (a border row swapped up leaves a row that is full from
the pivot column on, as the border rows are) and costs (m + 1) n^2 / 2 complex products, O(n^2) per harmonic against
the (n + m)^3 of a dense LU.  Pivots are chosen by ``|Re| + |Im|`` as LAPACK's izamax does.

Unlike the Schur complement on ``i k omega I - Hs`` (the receptance route, LAPACK's banded zgbtrf, which stays the
fallback without this kernel), the bordered matrix stays regular where the shifted one is singular: at the Hopf
point itself (i omega_H an eigenvalue of Q) and at a structural zero of Q (freeplay), so no speed needs the dense
bordered LU.  Measured at 400 states and H = 8: 9 harmonics in 9 ms (the banded path: 28 ms; the dense bordered
LU, which the banded path needed at the first points of every branch: 137 ms).
"""

import numpy as np

from libc.math cimport fabs, hypot, isfinite
from libc.stdlib cimport free, malloc


include "../_dense.pxi"


cdef inline void _eliminate(double complex* pr, const double complex* pj, int j, int N) noexcept nogil:
    """Row ``pr`` minus l times the pivot row ``pj`` from column j + 1 on, ``l = pr[j] / pj[j]`` stored at pr[j]."""
    cdef double complex l = pr[j] / pj[j]
    cdef int col
    pr[j] = l
    for col in range(j + 1, N):
        pr[col] = pr[col] - l * pj[col]


cdef inline void _axpy_rows(double complex* v, int dst, int src, double complex l, int m) noexcept nogil:
    """Row ``dst`` of the N x m right-hand sides minus l times row ``src``."""
    cdef int a
    for a in range(m):
        v[dst * m + a] = v[dst * m + a] - l * v[src * m + a]


cdef int _solve_bordered(const double* Hs, int n, int m, double complex shift, const double* b, const double* c,
                         double complex* W, int* piv, double complex* y, double complex* x) noexcept nogil:
    """LU with partial pivoting of the bordered matrix ``[[shift I - Hs, -b], [c^T, 0]]`` (N = n + m square, into W
    row-major; the multipliers where they eliminated) and the two solves for its last m columns of the inverse,
    ``y`` (N x m: ``Bh y = [0; I]``) and ``x`` (N x m: ``Bh^T x = [0; I]``).  Column j has its nonzeros in rows j, j + 1
    (the subdiagonal) and the m border rows, so each step compares and eliminates at most m + 1 rows.  Returns 0,
    or 1 at a zero pivot (a singular bordered matrix)."""
    cdef int N = n + m, i, j, col, a, r, best, r0
    cdef double bv, v
    cdef double complex l, t
    cdef double complex* pj
    cdef double complex* pr
    for i in range(n):
        pr = W + i * N
        for j in range(i - 1 if i > 0 else 0, n):
            pr[j] = -Hs[i * n + j]
        pr[i] = pr[i] + shift
        for a in range(m):
            pr[n + a] = -b[i * m + a]
    for a in range(m):
        pr = W + (n + a) * N
        for j in range(n):
            pr[j] = c[j * m + a]
        for j in range(n, N):
            pr[j] = 0
    for j in range(N - 1):
        r0 = n if n > j + 1 else j + 1  # the border rows still below the diagonal (all rows below, once j >= n - 1)
        best = j
        bv = cabs1(W[j * N + j])
        if j + 1 < r0:
            v = cabs1(W[(j + 1) * N + j])
            if v > bv:
                best, bv = j + 1, v
        for r in range(r0, N):
            v = cabs1(W[r * N + j])
            if v > bv:
                best, bv = r, v
        piv[j] = best
        if bv == 0.0:
            return 1
        pj = W + j * N
        if best != j:
            pr = W + best * N
            for col in range(j, N):
                t = pj[col]
                pj[col] = pr[col]
                pr[col] = t
        if j + 1 < r0:
            _eliminate(W + (j + 1) * N, pj, j, N)
        for r in range(r0, N):
            _eliminate(W + r * N, pj, j, N)
    if W[(N - 1) * N + N - 1] == 0:
        return 1
    # Bh y = e_{n+a}: the elementary steps in order, then the back substitution with U
    for i in range(N * m):
        y[i] = 0
    for a in range(m):
        y[(n + a) * m + a] = 1
    for j in range(N - 1):
        r0 = n if n > j + 1 else j + 1
        if piv[j] != j:
            for a in range(m):
                t = y[j * m + a]
                y[j * m + a] = y[piv[j] * m + a]
                y[piv[j] * m + a] = t
        if j + 1 < r0:
            _axpy_rows(y, j + 1, j, W[(j + 1) * N + j], m)
        for r in range(r0, N):
            _axpy_rows(y, r, j, W[r * N + j], m)
    for i in range(N - 1, -1, -1):
        pr = W + i * N
        for a in range(m):
            t = y[i * m + a]
            for col in range(i + 1, N):
                t = t - pr[col] * y[col * m + a]
            y[i * m + a] = t / pr[i]
    # Bh^T x = e_{n+a}: U^T z = e (row by row of U), then the elementary steps transposed, in reverse
    for i in range(N * m):
        x[i] = 0
    for a in range(m):
        x[(n + a) * m + a] = 1
    for i in range(N):
        pr = W + i * N
        for a in range(m):
            t = x[i * m + a] / pr[i]
            x[i * m + a] = t
            for col in range(i + 1, N):
                x[col * m + a] = x[col * m + a] - pr[col] * t
    for j in range(N - 2, -1, -1):
        r0 = n if n > j + 1 else j + 1
        if j + 1 < r0:
            _axpy_rows(x, j, j + 1, W[(j + 1) * N + j], m)
        for r in range(r0, N):
            _axpy_rows(x, j, r, W[r * N + j], m)
        if piv[j] != j:
            for a in range(m):
                t = x[j * m + a]
                x[j * m + a] = x[piv[j] * m + a]
                x[piv[j] * m + a] = t
    return 0


def bordered_solves(Hs_, double omega, int K, b_, c_):
    """``(y, x)`` (K, n + m, m) complex: the last m columns of ``Bh_k^-1`` and of ``Bh_k^-T`` for the bordered
    matrices ``Bh_k = [[i k omega I - Hs, -b], [c^T, 0]]``, k = 0..K-1 (``Hs`` n x n upper Hessenberg, entries below
    its subdiagonal ignored; ``b, c`` n x m real), or None when one is singular (a zero pivot)."""
    cdef const double[:, ::1] Hs = view_d2(Hs_)
    cdef const double[:, ::1] b = view_d2(b_)
    cdef const double[:, ::1] c = view_d2(c_)
    cdef int n = Hs.shape[0], m = b.shape[1], k
    if Hs.shape[1] != n or b.shape[0] != n or c.shape[0] != n or c.shape[1] != m or K < 1 or n < 1 or m < 1:
        raise ValueError("bordered_solves: Hs must be n x n and b, c n x m")
    cdef int N = n + m
    y_ = np.empty((K, N, m), dtype=complex)
    x_ = np.empty((K, N, m), dtype=complex)
    cdef double complex[:, :, ::1] y = y_
    cdef double complex[:, :, ::1] x = x_
    cdef double complex* W = <double complex*> malloc(<size_t> N * N * sizeof(double complex))
    cdef int* piv = <int*> malloc(N * sizeof(int))
    cdef int bad = 0
    if W == NULL or piv == NULL:
        free(W)
        free(piv)
        raise MemoryError()
    try:
        with nogil:
            for k in range(K):
                if _solve_bordered(&Hs[0, 0], n, m, 1j * k * omega, &b[0, 0], &c[0, 0], W, piv, &y[k, 0, 0],
                                   &x[k, 0, 0]):
                    bad = 1
                    break
    finally:
        free(W)
        free(piv)
    if bad:
        return None
    return y_, x_
