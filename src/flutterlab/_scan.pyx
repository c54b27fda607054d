# cython: boundscheck=False, wraparound=False, initializedcheck=False, cdivision=True
"""The eigenvalue tracking of the linear analysis' speed scan, compiled (:func:`flutterlab.linear._track_list`).

At each speed of the scan the eigenvalues of Q(V) are put in the order of the prediction through the last two speeds
(linear extrapolation in V) by nearest distance; where that is not a permutation the Python side takes the optimal
assignment (:func:`flutterlab.linear._track`).  The arithmetic is numpy's, value by value: the prediction
``p + (p - q) * (h1 / h0)`` (a complex times a real: numpy's complex product with a zero imaginary part gives the same
two products), the distance ``|p - x|`` (``cabs``, numpy's too) and the first of equal distances, so the two paths give
the same ordering bit for bit (tests/test_linear.py).  Measured on the rig's 89 speeds: 3.8 ms in numpy, 0.1 ms here.
"""

from libc.math cimport isfinite
from libc.stdlib cimport free, malloc

cdef extern from "complex.h" nogil:
    double cabs(double complex z)


def track_rows(const double[::1] Vs, const double complex[:, ::1] raw, double complex[:, ::1] out, int start):
    """Order ``raw[i]`` (the eigenvalues at speed ``Vs[i]``, m/s) into ``out[i]`` for ``i = start, start + 1, ...``
    from the rows of ``out`` before (``start >= 1``; the prediction uses ``out[i - 1]`` and, from ``i = 2``,
    ``out[i - 2]``).  Returns the first ``i`` whose nearest eigenvalues are not a permutation or whose distances are
    not all finite (``out[i]`` is then not written), or ``len(Vs)`` when every row is done."""
    cdef int N = raw.shape[0], n = raw.shape[1], i, a, b, best
    cdef double r = 0.0, d, dbest
    cdef double complex p
    cdef bint ok
    if start < 1 or out.shape[0] != N or out.shape[1] != n or Vs.shape[0] != N:
        raise ValueError("track_rows: shapes do not match or start < 1")
    cdef int* near = <int*> malloc(n * sizeof(int))
    cdef unsigned char* used = <unsigned char*> malloc(n)
    if not (near and used):
        free(near); free(used)
        raise MemoryError()
    cdef int stop = N
    try:
        with nogil:
            for i in range(start, N):
                if i >= 2:
                    r = (Vs[i] - Vs[i - 1]) / (Vs[i - 1] - Vs[i - 2])
                ok = True
                for b in range(n):
                    used[b] = 0
                for a in range(n):
                    if i >= 2:
                        p = out[i - 1, a] + (out[i - 1, a] - out[i - 2, a]) * r
                    else:
                        p = out[i - 1, a]
                    best = 0
                    dbest = 0.0
                    for b in range(n):
                        d = cabs(p - raw[i, b])
                        if not isfinite(d):
                            ok = False
                            break
                        if b == 0 or d < dbest:
                            best = b
                            dbest = d
                    if not ok or used[best]:
                        ok = False
                        break
                    used[best] = 1
                    near[a] = best
                if not ok:
                    stop = i
                    break
                for a in range(n):
                    out[i, a] = raw[i, near[a]]
    finally:
        free(near); free(used)
    return stop


def sign_changes(const double[::1] re, const unsigned char[::1] zero, int max_gap, const unsigned char[::1] neutral):
    """:func:`flutterlab.linear._sign_changes` compiled (the same loop and tests): index pairs ``(i, j)``, ``i < j``,
    between which ``re`` (one eigenvalue's real parts over the scan, 1/s) changes sign, structural zeros (``zero``)
    skipped, more than ``max_gap`` of them in a row separating the segments, neutral samples (``neutral``; an empty
    array for none) skipped without separating them."""
    cdef Py_ssize_t n = re.shape[0], k
    cdef Py_ssize_t last = -1
    cdef int gap = 0, sk, sl = 0
    cdef bint has_neutral = neutral.shape[0] > 0
    if zero.shape[0] != n or (has_neutral and neutral.shape[0] != n):
        raise ValueError("sign_changes: re, zero and neutral must have one entry a speed")
    out = []
    for k in range(n):
        if zero[k]:
            gap += 1
            if gap > max_gap:
                last = -1
            continue
        gap = 0
        if has_neutral and neutral[k]:
            continue
        sk = (re[k] > 0.0) - (re[k] < 0.0)
        if last >= 0 and sk != sl and re[k] != 0.0:
            out.append((last, k))
        last = k
        sl = sk
    return out


# ------------------------------------------------------------------ eigenvalues without the GIL (large models' scan)
ctypedef void (*_dgeev_t)(char*, char*, int*, double*, int*, double*, double*, double*, int*, double*, int*,
                          double*, int*, int*) noexcept nogil
cdef _dgeev_t _dgeev = NULL


def set_dgeev(size_t address):
    """Hand LAPACK's dgeev (its address, :func:`flutterlab._lapack.pointers`) to :func:`eigvals`."""
    global _dgeev
    _dgeev = <_dgeev_t> address


def eigvals(const double[:, ::1] Q):
    """The eigenvalues (complex, n) of the real square matrix ``Q`` by LAPACK's dgeev (balanced, no eigenvectors:
    the routine numpy's ``eigvals`` calls), with the GIL released, so that the linear analysis' scan can compute
    several speeds on several threads (numpy's own call holds it: measured, two threads gave no gain).  None when
    dgeev was not handed over, ``Q`` has a non-finite entry, or dgeev fails (the caller then takes numpy's)."""
    cdef int n = Q.shape[0], lda, lwork = -1, info = 0, i, j, ldv = 1
    if _dgeev == NULL or Q.shape[1] != n or n < 1:
        return None
    cdef double* a = <double*> malloc(<size_t> n * n * sizeof(double))
    cdef double* wr = <double*> malloc(n * sizeof(double))
    cdef double* wi = <double*> malloc(n * sizeof(double))
    cdef double* work = NULL
    cdef double query = 0.0, dummy = 0.0
    cdef char N = b'N'
    cdef bint ok = True
    if a == NULL or wr == NULL or wi == NULL:
        free(a)
        free(wr)
        free(wi)
        raise MemoryError()
    lda = n
    try:
        with nogil:
            for i in range(n):  # column-major: a[i + j n] = Q[i, j]
                for j in range(n):
                    if not isfinite(Q[i, j]):
                        ok = False
                    a[i + j * n] = Q[i, j]
            if ok:
                _dgeev(&N, &N, &n, a, &lda, wr, wi, &dummy, &ldv, &dummy, &ldv, &query, &lwork, &info)
                ok = info == 0
            if ok:
                lwork = <int> query
                if lwork < 4 * n:
                    lwork = 4 * n
                work = <double*> malloc(<size_t> lwork * sizeof(double))
                ok = work != NULL
            if ok:
                _dgeev(&N, &N, &n, a, &lda, wr, wi, &dummy, &ldv, &dummy, &ldv, work, &lwork, &info)
                ok = info == 0
        if not ok:
            return None
        import numpy as np

        out = np.empty(n, dtype=complex)
        for i in range(n):
            out[i] = complex(wr[i], wi[i])
        return out
    finally:
        free(a)
        free(wr)
        free(wi)
        free(work)
