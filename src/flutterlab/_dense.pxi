# Small dense linear algebra shared by the compiled kernels (included by flutterlab/hbm/_corrector.pyx and
# flutterlab/stability/_hill_track.pyx): row-major matrices, LU with partial pivoting as LAPACK's getrf chooses its
# pivots (|Re| + |Im| for complex matrices, |x| for real ones), and the solves from its factors.  Unblocked loops: for
# the small matrices of the rig-size models they cost less than a call into LAPACK through numpy.
#
# Needs from libc.math: fabs, hypot, isfinite.


cdef inline double cabs(double complex x) noexcept nogil:
    return hypot(x.real, x.imag)


cdef inline bint cfinite(double complex x) noexcept nogil:
    return isfinite(x.real) and isfinite(x.imag)


cdef inline double cabs1(double complex x) noexcept nogil:
    return fabs(x.real) + fabs(x.imag)


cdef inline double nanmax(double a, double b) noexcept nogil:
    """``max(a, b)`` that keeps a NaN (as numpy's ``max`` does)."""
    if a != a or b != b:
        return a + b
    return a if a >= b else b


cdef int lu_complex(double complex* A, int n, int* piv) noexcept nogil:
    """LU with partial pivoting of the row-major ``n x n`` matrix ``A`` in place (``PA = LU``, unit L).

    ``piv[k]`` is the row swapped with row k at step k.  Returns 0, or k + 1 at an exactly zero pivot."""
    cdef int i, j, k, p
    cdef double best, v
    cdef double complex t, piv_inv, l
    for k in range(n):
        p = k
        best = cabs1(A[k * n + k])
        for i in range(k + 1, n):
            v = cabs1(A[i * n + k])
            if v > best:
                best, p = v, i
        piv[k] = p
        if best == 0.0:
            return k + 1
        if p != k:
            for j in range(n):
                t = A[k * n + j]
                A[k * n + j] = A[p * n + j]
                A[p * n + j] = t
        piv_inv = 1.0 / A[k * n + k]
        for i in range(k + 1, n):
            l = A[i * n + k] * piv_inv
            A[i * n + k] = l
            if l != 0:
                for j in range(k + 1, n):
                    A[i * n + j] -= l * A[k * n + j]
    return 0


cdef void lu_solve_complex(const double complex* LU, int n, const int* piv, double complex* x) noexcept nogil:
    """``A x = b`` in place (``x`` holds b) from :func:`lu_complex`'s factors."""
    cdef int i, j
    cdef double complex t
    for i in range(n):
        if piv[i] != i:
            t = x[i]
            x[i] = x[piv[i]]
            x[piv[i]] = t
    for i in range(n):
        t = x[i]
        for j in range(i):
            t -= LU[i * n + j] * x[j]
        x[i] = t
    for i in range(n - 1, -1, -1):
        t = x[i]
        for j in range(i + 1, n):
            t -= LU[i * n + j] * x[j]
        x[i] = t / LU[i * n + i]


cdef void lu_solve_complex_t(const double complex* LU, int n, const int* piv, double complex* x) noexcept nogil:
    """``A^T x = b`` in place from :func:`lu_complex`'s factors (``A^T = U^T L^T P``)."""
    cdef int i, j
    cdef double complex t
    for i in range(n):  # U^T y = b
        t = x[i]
        for j in range(i):
            t -= LU[j * n + i] * x[j]
        x[i] = t / LU[i * n + i]
    for i in range(n - 1, -1, -1):  # L^T w = y
        t = x[i]
        for j in range(i + 1, n):
            t -= LU[j * n + i] * x[j]
        x[i] = t
    for i in range(n - 1, -1, -1):  # x = P^T w
        if piv[i] != i:
            t = x[i]
            x[i] = x[piv[i]]
            x[piv[i]] = t


cdef int solve_real(double* A, int n, double* b, int* piv) noexcept nogil:
    """``A x = b`` in place (``b`` becomes x; ``A`` its LU), partial pivoting by ``|x|``.  Returns 0, or k + 1 at an
    exactly zero pivot (a singular matrix, as LAPACK's ``dgesv`` reports it)."""
    cdef int i, j, k, p
    cdef double best, v, t, l
    for k in range(n):
        p = k
        best = fabs(A[k * n + k])
        for i in range(k + 1, n):
            v = fabs(A[i * n + k])
            if v > best:
                best, p = v, i
        piv[k] = p
        if best == 0.0:
            return k + 1
        if p != k:
            for j in range(n):
                t = A[k * n + j]
                A[k * n + j] = A[p * n + j]
                A[p * n + j] = t
            t = b[k]
            b[k] = b[p]
            b[p] = t
        for i in range(k + 1, n):
            l = A[i * n + k] / A[k * n + k]
            A[i * n + k] = l
            if l != 0:
                for j in range(k + 1, n):
                    A[i * n + j] -= l * A[k * n + j]
            b[i] -= l * b[k]
    for i in range(n - 1, -1, -1):
        t = b[i]
        for j in range(i + 1, n):
            t -= A[i * n + j] * b[j]
        b[i] = t / A[i * n + i]
    return 0
