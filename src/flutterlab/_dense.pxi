# Small dense linear algebra shared by the compiled kernels (included by flutterlab/hbm/_corrector.pyx and
# flutterlab/stability/_hill_track.pyx): row-major matrices, LU with partial pivoting as LAPACK's getrf chooses its
# pivots (|Re| + |Im| for complex matrices, |x| for real ones), and the solves from its factors.  Unblocked loops: for
# the small matrices of the rig-size models they cost less than a call into LAPACK through numpy.
#
# Needs from libc.math: fabs, hypot, isfinite.

from libc.string cimport memcpy
from cpython.buffer cimport PyBUF_C_CONTIGUOUS, PyBUF_WRITABLE, PyBuffer_Release, PyObject_GetBuffer

#: matrices of at least this many rows are factorised by LAPACK when it is set (set_lapack): measured under callgrind,
#: a 27-row complex inverse 215 000 instructions against 363 000 for the loops, a 53-row real solve 231 000 against
#: 682 000; the rig's 17-row blocks keep the loops (the call's fixed cost)
cdef enum:
    LAPACK_MIN_ROWS = 20


cdef void _copy_out(const void* src, arr) except *:
    """Copy a buffer into ``arr``, a new C-contiguous numpy array (of the buffer's size in bytes): through the buffer
    protocol, without a memoryview (measured: 0.44 against 1.57 us a 64-double array with np.empty, a difference that
    the dozen arrays of each converged point repeat)."""
    cdef Py_buffer view
    PyObject_GetBuffer(arr, &view, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS)
    try:
        memcpy(view.buf, src, view.len)
    finally:
        PyBuffer_Release(&view)


# Views of array arguments: the array itself when it is already C-contiguous of the type (no numpy call), else
# np.ascontiguousarray's copy (the including module imports numpy as np)
cdef const double[::1] view_d1(obj) except *:
    cdef const double[::1] v
    try:
        v = obj
    except (ValueError, TypeError):
        v = np.ascontiguousarray(obj, dtype=float)
    return v


cdef const double[:, ::1] view_d2(obj) except *:
    cdef const double[:, ::1] v
    try:
        v = obj
    except (ValueError, TypeError):
        v = np.ascontiguousarray(obj, dtype=float)
    return v


cdef const double[:, :, ::1] view_d3(obj) except *:
    cdef const double[:, :, ::1] v
    try:
        v = obj
    except (ValueError, TypeError):
        v = np.ascontiguousarray(obj, dtype=float)
    return v


cdef const double complex[::1] view_z1(obj) except *:
    cdef const double complex[::1] v
    try:
        v = obj
    except (ValueError, TypeError):
        v = np.ascontiguousarray(obj, dtype=complex)
    return v


cdef const double complex[:, ::1] view_z2(obj) except *:
    cdef const double complex[:, ::1] v
    try:
        v = obj
    except (ValueError, TypeError):
        v = np.ascontiguousarray(obj, dtype=complex)
    return v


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


# LAPACK through function pointers (flutterlab._lapack: read from scipy's cython_lapack capsules, without importing
# scipy.linalg), set by set_lapack; NULL: the loops above.  Row-major buffers are the transposes of LAPACK's
# column-major ones: getrf/getri of a row-major A leave A^-1 row-major, getrs with 'T' solves A x = b.
ctypedef void (*_zgetrf_t)(int*, int*, double complex*, int*, int*, int*) noexcept nogil
ctypedef void (*_zgetri_t)(int*, double complex*, int*, int*, double complex*, int*, int*) noexcept nogil
ctypedef void (*_dgetrf_t)(int*, int*, double*, int*, int*, int*) noexcept nogil
ctypedef void (*_dgetrs_t)(char*, int*, int*, double*, int*, int*, double*, int*, int*) noexcept nogil
cdef _zgetrf_t _zgetrf = NULL
cdef _zgetri_t _zgetri = NULL
cdef _dgetrf_t _dgetrf = NULL
cdef _dgetrs_t _dgetrs = NULL


def set_lapack(ptrs):
    """Take LAPACK's ``zgetrf``, ``zgetri``, ``dgetrf``, ``dgetrs`` (a dict of addresses, flutterlab._lapack.pointers)
    for the matrices of at least LAPACK_MIN_ROWS rows of the callers that ask for it (their ``use`` flag: the models
    of flutterlab.hbm.compiled.LAPACK_STATE states and more, so that a model's results do not depend on what ran
    before in the process); None: the loops everywhere."""
    global _zgetrf, _zgetri, _dgetrf, _dgetrs
    if ptrs is None:
        _zgetrf, _zgetri, _dgetrf, _dgetrs = NULL, NULL, NULL, NULL
        return
    _zgetrf = <_zgetrf_t> <size_t> ptrs["zgetrf"]
    _zgetri = <_zgetri_t> <size_t> ptrs["zgetri"]
    _dgetrf = <_dgetrf_t> <size_t> ptrs["dgetrf"]
    _dgetrs = <_dgetrs_t> <size_t> ptrs["dgetrs"]


cdef int solve_real_lapack(double* A, int n, double* b, int* piv, bint use) noexcept nogil:
    """:func:`solve_real` by LAPACK's dgetrf/dgetrs (same return convention) when ``use``, LAPACK is set and
    ``n >= LAPACK_MIN_ROWS``, else by the loops."""
    cdef int info = 0, nn = n, one = 1
    cdef char tr = b'T'
    if not use or _dgetrf == NULL or n < LAPACK_MIN_ROWS:
        return solve_real(A, n, b, piv)
    _dgetrf(&nn, &nn, A, &nn, piv, &info)
    if info != 0:
        return info if info > 0 else 1
    _dgetrs(&tr, &nn, &one, A, &nn, piv, b, &nn, &info)
    return 0 if info == 0 else 1


cdef int inverse_lapack(double complex* A, int n, int* piv, double complex* work, int lwork) noexcept nogil:
    """``A`` (row-major n x n) replaced by ``A^-1`` by LAPACK's zgetrf/zgetri (LAPACK set, see set_lapack).  Returns 0,
    or 1 when A is singular."""
    cdef int info = 0, nn = n, lw = lwork
    _zgetrf(&nn, &nn, A, &nn, piv, &info)
    if info != 0:
        return 1
    _zgetri(&nn, A, &nn, piv, work, &lw, &info)
    return 0 if info == 0 else 1
