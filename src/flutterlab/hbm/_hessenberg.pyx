# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Shifted Hessenberg solves of the large-model condensation (issue #13, target 4).

:meth:`flutterlab.hbm.residual.HBMProblem._condense_hessenberg` reduces Q(V) once per speed to Hessenberg form
``Q = U Hs U^T`` and then needs, for every harmonic k = 0..K-1, the solutions of

    (i k omega I - Hs) z_k = b        and        (i k omega I - Hs)^T x_k = c

(``b = U^T q_n``, ``c = (E_v U)^T``; the receptance is ``R_k = E_v U z_k``).  The shifted matrix has one
subdiagonal, so Gaussian elimination with partial pivoting (between a row and the one below: the only candidate)
costs n^2 / 2 complex products and each solve as much: O(n^2) per harmonic against LAPACK's banded zgbtrf, whose
band storage of an n - 1 superdiagonal matrix had to be filled and copied for every shift (measured at 400 states:
3.1 ms a harmonic with the copies and the two zgbtrs, this kernel 0.6 ms).  The pivot is chosen by ``|Re| + |Im|``
as LAPACK's izamax does, so the row interchanges are those of zgbtrf.
"""

import numpy as np

from libc.math cimport fabs, hypot, isfinite
from libc.stdlib cimport free, malloc


include "../_dense.pxi"


cdef int _solve_shift(const double* Hs, int n, int m, double complex shift, const double* b, const double* c,
                      double complex* W, unsigned char* piv, double complex* z, double complex* x) noexcept nogil:
    """LU of ``shift I - Hs`` into W (n x n, row-major: its upper triangle and the multipliers on the
    subdiagonal) and the two solves for the m columns of b and of c (n x m, row-major), into z and x (n x m).
    Returns 0, or 1 at a zero pivot (a singular shifted matrix)."""
    cdef int i, j, col, a
    cdef double complex l, t
    cdef double complex* rj
    cdef double complex* rj1
    for i in range(n):
        for j in range(n):
            W[i * n + j] = -Hs[i * n + j] if j >= i - 1 else 0.0
        W[i * n + i] += shift
    for i in range(n * m):
        z[i] = b[i]
    # elimination, the right-hand sides b carried along
    for j in range(n - 1):
        rj = W + j * n
        rj1 = W + (j + 1) * n
        if cabs1(rj1[j]) > cabs1(rj[j]):
            piv[j] = 1
            for col in range(j, n):
                t = rj[col]
                rj[col] = rj1[col]
                rj1[col] = t
            for a in range(m):
                t = z[j * m + a]
                z[j * m + a] = z[(j + 1) * m + a]
                z[(j + 1) * m + a] = t
        else:
            piv[j] = 0
        if rj[j] == 0:
            return 1
        l = rj1[j] / rj[j]
        rj1[j] = l
        for col in range(j + 1, n):
            rj1[col] = rj1[col] - l * rj[col]
        for a in range(m):
            z[(j + 1) * m + a] = z[(j + 1) * m + a] - l * z[j * m + a]
    if W[(n - 1) * n + n - 1] == 0:
        return 1
    # back substitution U z = (L^-1 P) b
    for i in range(n - 1, -1, -1):
        rj = W + i * n
        for a in range(m):
            t = z[i * m + a]
            for col in range(i + 1, n):
                t = t - rj[col] * z[col * m + a]
            z[i * m + a] = t / rj[i]
    # transposed: U^T y = c (row by row of U), then x = P_0 M_0^T ... P_{n-2} M_{n-2}^T y
    for i in range(n * m):
        x[i] = c[i]
    for i in range(n):
        rj = W + i * n
        for a in range(m):
            t = x[i * m + a] / rj[i]
            x[i * m + a] = t
            for col in range(i + 1, n):
                x[col * m + a] = x[col * m + a] - rj[col] * t
    for j in range(n - 2, -1, -1):
        l = W[(j + 1) * n + j]
        for a in range(m):
            x[j * m + a] = x[j * m + a] - l * x[(j + 1) * m + a]
            if piv[j]:
                t = x[j * m + a]
                x[j * m + a] = x[(j + 1) * m + a]
                x[(j + 1) * m + a] = t
    return 0


def shifted_solves(Hs_, double omega, int K, b_, c_):
    """``(z, x)`` (K, n, m) complex: the solutions of ``(i k omega I - Hs) z_k = b`` and ``(i k omega I - Hs)^T x_k
    = c`` for k = 0..K-1 (``Hs`` n x n upper Hessenberg, entries below its subdiagonal ignored; ``b, c`` n x m
    real), or None when a shifted matrix has a zero pivot."""
    cdef const double[:, ::1] Hs = view_d2(Hs_)
    cdef const double[:, ::1] b = view_d2(b_)
    cdef const double[:, ::1] c = view_d2(c_)
    cdef int n = Hs.shape[0], m = b.shape[1], k
    if Hs.shape[1] != n or b.shape[0] != n or c.shape[0] != n or c.shape[1] != m or K < 1 or n < 1:
        raise ValueError("shifted_solves: Hs must be n x n and b, c n x m")
    z_ = np.empty((K, n, m), dtype=complex)
    x_ = np.empty((K, n, m), dtype=complex)
    cdef double complex[:, :, ::1] z = z_
    cdef double complex[:, :, ::1] x = x_
    cdef double complex* W = <double complex*> malloc(<size_t> n * n * sizeof(double complex))
    cdef unsigned char* piv = <unsigned char*> malloc(n)
    cdef int bad = 0
    if W == NULL or piv == NULL:
        free(W)
        free(piv)
        raise MemoryError()
    try:
        with nogil:
            for k in range(K):
                if _solve_shift(&Hs[0, 0], n, m, 1j * k * omega, &b[0, 0], &c[0, 0], W, piv, &z[k, 0, 0],
                                &x[k, 0, 0]):
                    bad = 1
                    break
    finally:
        free(W)
        free(piv)
    if bad:
        return None
    return z_, x_
