# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled iteration of the Hill root tracker (issue #13: the point loop's Python overhead).

:func:`iterate` is the loop of :meth:`flutterlab.stability.hill_tracking.HillTracker._track`: the Aberth-Ehrlich
steps of the tracked Floquet exponents with the log-derivative ``p'/p`` of the Hill characteristic polynomial (the
determinant lemma of that module's docstring: ``sum 1/(s + i k omega - nu_i) - tr((A^-1 - I) D_R^-1 D_R')``,
``A = I - T_G D_R(s)``), the separation from the other roots and their copies ``+-i k omega`` (``|k| <= n_copies``), the convergence test,
the stall rule, the pair repairs (``_split_pairs``, ``_merge_reals``) and the rescue of deep exponents, in the
same order and with the same tests as the Python loop, which stays the reference (tests/test_compiled.py).  The
``m (2H+1)``-square matrices ``A`` are inverted by an LU with partial pivoting (``|Re| + |Im|`` pivots, as LAPACK's
``zgetrf``); a singular matrix, a division by zero or a non-finite value ends the track as a numerical failure, as
numpy's floating-point errors do in the Python loop.  For small Hill problems only (``m (2H+1) <= MAX_BLOCK``, or
``m (H+1) <= MAX_BLOCK`` at symmetric orbits, whose ``A`` splits into the even and the odd harmonics: ``split``).
"""

import math

import numpy as np

from libc.math cimport M_PI, exp, fabs, floor, hypot, isfinite, log, rint


cdef extern from "complex.h" nogil:
    double complex cexp(double complex)
from libc.stdlib cimport free, malloc

#: largest block m (2H+1) handled here (the rig at H = 8: 17); TR9 at H = 8 (51) only at its symmetric orbits, in blocks of
#: 27 and 24 rows (its other orbits keep numpy's batched LAPACK inverse)
MAX_BLOCK = 40
#: most nonlinear DoFs m handled here (the receptances R_k are inverted by a fixed-size Gauss-Jordan, _small_inverse)
MAX_NONLINEAR = 3

cdef enum:
    STATUS_OK = 0
    STATUS_STALLED = 1
    STATUS_UNCONVERGED = 2
    STATUS_ERROR = 3

_STATUS = {STATUS_OK: "ok", STATUS_STALLED: "stalled", STATUS_UNCONVERGED: "unconverged", STATUS_ERROR: "error"}


include "../_dense.pxi"


cdef int inverse_diagonal_blocks(double complex* A, int n, int m, double complex* D, double complex* Linv,
                                 int* piv, int* perm, bint use_lapack=False) noexcept nogil:
    """The diagonal m x m blocks of ``A^-1`` (row-major n x n, n a multiple of m): ``D[(k m + a) m + b] =
    (A^-1)[k m + a, k m + b]``.  ``A`` is overwritten by its LU (partial pivoting, ``|Re| + |Im|`` pivots as LAPACK's
    ``zgetrf``), then by ``U^-1`` in its upper triangle; ``Linv`` receives ``L^-1``.  With ``PA = LU``,
    ``A^-1 = U^-1 L^-1 P``: 2/3 n^3 operations against the full inverse's 4/3.  Returns 0, or 1 when A is singular."""
    cdef int i, j, k, q, r, a, b, c0
    cdef double complex t, l
    if use_lapack and _zgetrf != NULL and n >= LAPACK_MIN_ROWS:  # LAPACK's inverse (_dense.pxi), its diagonal blocks
        if inverse_lapack(A, n, piv, Linv, n * n):
            return 1
        for k in range(n // m):
            for a in range(m):
                for b in range(m):
                    D[(k * m + a) * m + b] = A[(k * m + a) * n + k * m + b]
        return 0
    if lu_complex(A, n, piv):
        return 1
    # perm[r] = the row of A that is row r of PA
    for r in range(n):
        perm[r] = r
    for k in range(n):
        if piv[k] != k:
            q = perm[k]
            perm[k] = perm[piv[k]]
            perm[piv[k]] = q
    # L^-1 (unit lower), column by column
    for j in range(n):
        for i in range(j):
            Linv[i * n + j] = 0
        Linv[j * n + j] = 1.0
        for i in range(j + 1, n):
            t = -A[i * n + j]
            for q in range(j + 1, i):
                t -= A[i * n + q] * Linv[q * n + j]
            Linv[i * n + j] = t
    # U^-1 in place (upper), column by column (as LAPACK's trtri): U^-1[i, j] = -sum_{q=i}^{j-1} U^-1[i, q] U[q, j] / U[j, j]
    # (the columns left of j already hold U^-1, column j still U; row i overwrites U[i, j], which rows below no
    # longer need)
    for j in range(n):
        l = 1.0 / A[j * n + j]
        A[j * n + j] = l
        for i in range(j):
            t = 0
            for q in range(i, j):
                t += A[i * n + q] * A[q * n + j]
            A[i * n + j] = -t * l
    # (A^-1)[i, c] = sum_q U^-1[i, q] L^-1[q, r], with perm[r] = c; only q >= max(i, r) contribute
    for r in range(n):
        c0 = perm[r]
        k = c0 // m
        b = c0 - k * m
        for a in range(m):
            i = k * m + a
            t = 0
            for q in range(i if i > r else r, n):
                t += A[i * n + q] * Linv[q * n + r]
            D[(k * m + a) * m + b] = t
    return 0


#: the diagonal blocks of A^-1 by diagonal_blocks_split (True) or by inverse_diagonal_blocks (loops, or LAPACK where set)
cdef bint _split_kernel = True


def use_split_kernel(bint on):
    """Select the kernel of the diagonal blocks of ``A^-1`` (benchmarks and tests): :func:`diagonal_blocks_split`
    (True, the default) or :func:`inverse_diagonal_blocks`.  Returns the previous setting."""
    global _split_kernel
    old = _split_kernel
    _split_kernel = on
    return old


cdef extern from "_hill_inverse.h" nogil:
    int fl_diagonal_blocks_split(const double complex* A, int n, int m, double complex* D, double* ar, double* ai,
                                 double* tr, double* ti, int* perm)


cdef inline int diagonal_blocks_split(const double complex* A, int n, int m, double complex* D, double* ar, double* ai,
                                      double* tr, double* ti, int* perm) noexcept nogil:
    """The diagonal m x m blocks of ``A^-1`` as :func:`inverse_diagonal_blocks` (the same algorithm: ``PA = LU`` with
    ``|Re| + |Im|`` pivots, ``L^-1`` and ``U^-1``, ``A^-1 = U^-1 L^-1 P``: 2/3 n^3 complex multiply-adds), on the real
    and imaginary parts held apart (``ar``, ``ai``: n x n each; ``tr``, ``ti``: n each), so that every inner loop runs
    over contiguous doubles and the compiler vectorises it (SSE2, 16-byte vectors).  Measured on TR9's whirl branch at
    H = 8 (family blocks of 27 and 24 rows, issue #13): 36 us an evaluation of p'/p against 41.5 us with LAPACK's
    zgetrf and zgetri (their level-2 kernels pay a call's fixed cost at every column of so small a matrix), the branch
    0.326 s of CPU against 0.343 s (best of 6, interleaved).  The kernel is C (_hill_inverse.h), for its
    restrict-qualified rows: the same operations as the Cython loops it replaced, without their overlap tests at
    every row (the rig's p'/p, 17 rows: 97.4 -> 88.3 k instructions an evaluation; 80.3 k with setup.py's
    -fno-wrapv).  ``A`` is left as it was.  Returns 0, or 1 when A is singular."""
    return fl_diagonal_blocks_split(A, n, m, D, ar, ai, tr, ti, perm)


cdef class _Work:
    """Work arrays of one log-derivative evaluation."""
    cdef double complex* R       # (K, m, m)
    cdef double complex* dR      # (K, m, m)
    cdef double complex* A       # (M, M)
    cdef double complex* Linv    # (M, M)
    cdef double complex* D       # (K, m, m) diagonal blocks of A^-1
    cdef int* piv                # (M,)
    cdef int* perm               # (M,)
    cdef int* fam                # (K,) harmonic positions of one family (all K, or the even / odd ones: split)
    cdef int* ks                 # (K,) harmonic positions of the terms of p'/p (all K, or one family's)
    cdef double complex* Df      # (K, m, m) diagonal blocks of one family's inverse
    cdef bint lapack             # invert A by LAPACK (set_lapack) where it is large enough
    cdef double complex* CB      # (nq, m, m) modal residues Cm[a, i] Bm[i, b] of the receptance
    cdef double* tv              # (2 M,) a row's real and imaginary parts (diagonal_blocks_split)
    cdef int nq, m

    def __cinit__(self, int K, const double complex[:, ::1] Cm, const double complex[:, ::1] Bm, bint lapack=False):
        cdef int nq = Cm.shape[1], m = Cm.shape[0]
        cdef int M = K * m, a, b, i
        self.lapack = lapack
        self.nq, self.m = nq, m
        # CB[i m m + a m + b] = Cm[a, i] Bm[i, b]: the receptance's residues, R(s) = sum_i CB_i / (s - nu_i)
        self.CB = <double complex*> malloc(m * m * nq * sizeof(double complex))
        if not self.CB:
            raise MemoryError()
        for a in range(m):
            for b in range(m):
                for i in range(nq):
                    self.CB[i * m * m + a * m + b] = Cm[a, i] * Bm[i, b]
        self.R = <double complex*> malloc(K * m * m * sizeof(double complex))
        self.dR = <double complex*> malloc(K * m * m * sizeof(double complex))
        self.A = <double complex*> malloc(M * M * sizeof(double complex))
        self.Linv = <double complex*> malloc(M * M * sizeof(double complex))
        self.D = <double complex*> malloc(K * m * m * sizeof(double complex))
        self.piv = <int*> malloc(M * sizeof(int))
        self.perm = <int*> malloc(M * sizeof(int))
        self.fam = <int*> malloc(K * sizeof(int))
        self.ks = <int*> malloc(K * sizeof(int))
        self.Df = <double complex*> malloc(K * m * m * sizeof(double complex))
        self.tv = <double*> malloc(2 * M * sizeof(double))
        if not (self.R and self.dR and self.A and self.Linv and self.D and self.piv and self.perm
                and self.fam and self.ks and self.Df and self.tv):
            raise MemoryError()

    def __dealloc__(self):
        free(self.CB)
        free(self.R); free(self.dR); free(self.A); free(self.Linv); free(self.D); free(self.piv)
        free(self.perm); free(self.fam); free(self.ks); free(self.Df); free(self.tv)


cdef inline int harmonic_parity(int k, int K) noexcept nogil:
    """The family of harmonic position k of K = 2H + 1 (harmonic k - H): 0 even, 1 odd."""
    return (k + (K - 1) // 2) & 1


cdef inline int _pole(double complex x, double complex* tot, double* yr, double* yi, double* y2r,
                      double* y2i) noexcept nogil:
    """One pole term of p'/p: ``y = 1 / x`` (x = s + i k omega - nu_i) added to ``tot``, with y and y^2 in real and
    imaginary parts for the receptance sums; 1 when x is zero."""
    if x == 0:
        return 1
    x = 1.0 / x
    tot[0] += x
    yr[0] = x.real
    yi[0] = x.imag
    y2r[0] = yr[0] * yr[0] - yi[0] * yi[0]
    y2i[0] = 2.0 * yr[0] * yi[0]
    return 0


cdef int logderiv(double complex s, const double complex[:, ::1] TG, const double complex[:, ::1] base, _Work w,
                  double complex* out, bint split=False, int family=-1) noexcept:
    """``p'(s)/p(s)`` (HillTracker._logderiv for one s).  Returns 0, or 1 on a numerical failure.  ``split``: the
    even and the odd harmonics are decoupled (a symmetric orbit, HillTracker._families_of), and ``A`` is inverted
    family by family (two LUs of about M / 2 rows instead of one of M).  ``family`` 0 or 1 (with ``split``):
    ``p_f'/p_f`` of that family's factor of p alone (hill_tracking.FAMILY_ITERATION), -1: the whole p'/p."""
    cdef int K = base.shape[0], nq = base.shape[1], m = w.m
    cdef int M = K * m
    cdef int k, i, a, b, c, j, q, par, nf, Mf, p, r, kk, nk
    cdef double complex tot = 0, x, acc, dacc
    cdef double complex RdR[3][3]
    cdef double complex ri[3][3]
    cdef const double complex* tgrow
    cdef const double complex* tgj
    cdef double complex* arow
    cdef double complex* rj
    cdef double complex g0, g1, g2
    if family >= 0 and not split:
        return 1
    # the harmonic positions k of the terms: all K, or those of the family (harmonic k - H of its parity)
    nk = 0
    for k in range(K):
        if family < 0 or harmonic_parity(k, K) == family:
            w.ks[nk] = k
            nk += 1
    # the resolvent's poles and the receptances R_k = E_v (s_k I - Q)^-1 q_n with their derivatives, from the modal
    # residues CB_i = Cm[:, i] Bm[i, :] (formed once a track, with the _Work): R_k = sum_i CB_i y_i, dR_k/ds =
    # -sum_i CB_i y_i^2, y_i = 1 / (s + base[k, i]); the m^2 entries of each term in one loop (real and imaginary parts
    # apart: no complex reduction in the inner loop)
    cdef int mm = m * m
    cdef double yr, yi, y2r, y2i, cr, ci
    cdef double Rr[9]
    cdef double Ri[9]
    cdef double dRr[9]
    cdef double dRi[9]
    cdef const double* cbd
    if mm > 9:
        return 1
    cdef double r0r, r0i, d0r, d0i
    for kk in range(nk):
        k = w.ks[kk]
        if mm == 1:  # one nonlinear DoF (the rig, the aerofoils): the same sums on scalars
            r0r = 0.0
            r0i = 0.0
            d0r = 0.0
            d0i = 0.0
            for i in range(nq):
                if _pole(s + base[k, i], &tot, &yr, &yi, &y2r, &y2i):
                    return 1
                cr = (<const double*> &w.CB[i])[0]
                ci = (<const double*> &w.CB[i])[1]
                r0r += cr * yr - ci * yi
                r0i += cr * yi + ci * yr
                d0r -= cr * y2r - ci * y2i
                d0i -= cr * y2i + ci * y2r
            w.R[k] = r0r + 1j * r0i
            w.dR[k] = d0r + 1j * d0i
            continue
        for a in range(mm):
            Rr[a] = 0.0
            Ri[a] = 0.0
            dRr[a] = 0.0
            dRi[a] = 0.0
        for i in range(nq):
            if _pole(s + base[k, i], &tot, &yr, &yi, &y2r, &y2i):
                return 1
            cbd = <const double*> &w.CB[i * mm]
            for a in range(mm):
                cr = cbd[2 * a]
                ci = cbd[2 * a + 1]
                Rr[a] += cr * yr - ci * yi
                Ri[a] += cr * yi + ci * yr
                dRr[a] -= cr * y2r - ci * y2i
                dRi[a] -= cr * y2i + ci * y2r
        for a in range(mm):
            w.R[k * mm + a] = Rr[a] + 1j * Ri[a]
            w.dR[k * mm + a] = dRr[a] + 1j * dRi[a]
    # A = I - T_G D_R: block (k, j) = delta_kj I - G_{k-j} R_j, assembled and inverted family by family: one family of
    # all K harmonics, or (split) the harmonics k - H even and odd, in which A is block diagonal
    for par in range(2 if split else 1):
        if family >= 0 and par != family:
            continue
        nf = 0
        for k in range(K):
            if not split or harmonic_parity(k, K) == par:
                w.fam[nf] = k
                nf += 1
        Mf = nf * m
        if m == 1:  # one nonlinear DoF: A[p, q] = delta_pq - G_{k_p - k_q} R_{k_q}, the general loop's arithmetic
            for p in range(nf):
                tgrow = &TG[w.fam[p], 0]
                arow = &w.A[p * Mf]
                for q in range(nf):
                    j = w.fam[q]
                    acc = 0
                    acc += tgrow[j] * w.R[j]
                    arow[q] = -acc
                arow[p] += 1.0
        for p in range(nf if m > 1 else 0):
            for a in range(m):
                i = w.fam[p] * m + a
                tgrow = &TG[i, 0]
                arow = &w.A[(p * m + a) * Mf]
                for q in range(nf):
                    j = w.fam[q]
                    rj = &w.R[j * m * m]
                    tgj = &tgrow[j * m]
                    if m == 3:  # TR9's three flap DoFs, unrolled
                        g0 = tgj[0]
                        g1 = tgj[1]
                        g2 = tgj[2]
                        arow[q * 3] = -(g0 * rj[0] + g1 * rj[3] + g2 * rj[6])
                        arow[q * 3 + 1] = -(g0 * rj[1] + g1 * rj[4] + g2 * rj[7])
                        arow[q * 3 + 2] = -(g0 * rj[2] + g1 * rj[5] + g2 * rj[8])
                    else:
                        for c in range(m):
                            acc = 0
                            for b in range(m):
                                acc += tgj[b] * rj[b * m + c]
                            arow[q * m + c] = -acc
                arow[p * m + a] += 1.0
        if _split_kernel:
            if diagonal_blocks_split(w.A, Mf, m, w.Df, <double*> w.Linv, (<double*> w.Linv) + Mf * Mf, w.tv,
                                     w.tv + Mf, w.perm):
                return 1
        elif inverse_diagonal_blocks(w.A, Mf, m, w.Df, w.Linv, w.piv, w.perm, w.lapack):
            return 1
        for p in range(nf):
            for r in range(m * m):
                w.D[w.fam[p] * m * m + r] = w.Df[p * m * m + r]
    # minus sum_k tr((A^-1_kk - I) R_k^-1 R_k')
    for kk in range(nk):
        k = w.ks[kk]
        # R_k^-1 by a small Gauss-Jordan (m <= MAX_NONLINEAR: the tracker checks it before it runs compiled)
        if m == 1:
            x = w.R[k]
            if x == 0:
                return 1
            tot -= (w.D[k] - 1.0) * (w.dR[k] / x)
            continue
        if _small_inverse(&w.R[k * m * m], m, ri):  # (m <= 3: checked with the receptances above)
            return 1
        for a in range(m):
            for b in range(m):
                acc = 0
                for q in range(m):
                    acc += ri[a][q] * w.dR[(k * m + q) * m + b]
                RdR[a][b] = acc
        for a in range(m):
            for b in range(m):
                x = w.D[(k * m + a) * m + b]
                if a == b:
                    x -= 1.0
                tot -= x * RdR[b][a]
    if not cfinite(tot):
        return 1
    out[0] = tot
    return 0


cdef int _small_inverse(const double complex* R, int m, double complex out[3][3]) noexcept nogil:
    """Inverse of an m x m (m <= 3) complex matrix by Gauss-Jordan with partial pivoting; 1 if singular."""
    cdef double complex a[3][6]
    cdef double complex t, f
    cdef int i, j, k, p
    cdef double best
    for i in range(m):
        for j in range(m):
            a[i][j] = R[i * m + j]
            a[i][m + j] = 1.0 if i == j else 0.0
    for k in range(m):
        p = k
        best = cabs1(a[k][k])
        for i in range(k + 1, m):
            if cabs1(a[i][k]) > best:
                best, p = cabs1(a[i][k]), i
        if best == 0.0:
            return 1
        if p != k:
            for j in range(2 * m):
                t = a[k][j]
                a[k][j] = a[p][j]
                a[p][j] = t
        f = 1.0 / a[k][k]
        for j in range(2 * m):
            a[k][j] *= f
        for i in range(m):
            if i != k:
                f = a[i][k]
                if f != 0:
                    for j in range(2 * m):
                        a[i][j] -= f * a[k][j]
    for i in range(m):
        for j in range(m):
            out[i][j] = a[i][m + j]
    return 0


def setup(df_, Q_, qn_, nu_, Phi_, nl_rows_, fourier_, double omega, int H, double sym_tol=-1.0):
    """The pieces of p'/p at one orbit (HillTracker._setup_new after the eigen-decomposition ``nu, Phi`` of Q(V)):
    ``(TG, base, Cm, Bm, liou, split)``.

    ``split``: the odd-l coefficients ``G_l`` are at most ``sym_tol`` of the largest (a symmetric orbit,
    HillTracker._families_of); they are then set to zero, and the even and odd harmonics decouple.

    ``G_l = sum_t fourier[l, t] df(t)`` (the Fourier coefficients of ``df_nl/dx_n`` on the orbit, l = -2H..2H),
    ``TG`` the block-Toeplitz matrix ``[G_{k-j}]`` (m(2H+1) square), ``Cm = E_v Phi``, ``Bm = Phi^-1 q_n`` (an LU of
    Phi; np.linalg.LinAlgError "Q(V) is not diagonalisable" when it is singular), ``base = i k omega - nu`` and
    Liouville's sum ``tr Q + sum Re(G_0) * q_n[nl_rows].T``."""
    cdef const double[:, :, ::1] df = view_d3(df_)
    cdef const double[:, ::1] Q = view_d2(Q_)
    cdef const double[:, ::1] qn = view_d2(qn_)
    cdef const double complex[::1] nu = view_z1(nu_)
    cdef const double complex[:, ::1] Phi = view_z2(Phi_)
    cdef const long[::1] rows
    try:  # the array itself when it is already C-contiguous of this type (no numpy call)
        rows = nl_rows_
    except (ValueError, TypeError):
        rows = np.ascontiguousarray(nl_rows_, dtype=np.int64)
    cdef const double complex[:, ::1] F = fourier_
    cdef int m = df.shape[0], nt = df.shape[2], n = Q.shape[0], K = 2 * H + 1, L = 4 * H + 1
    cdef int M = m * K, a, b, l, t, k, j, i
    cdef double complex acc
    # the pieces in C buffers, copied into their arrays at the end (_copy_out: no memoryview of a new array)
    cdef double complex* G = <double complex*> malloc(L * m * m * sizeof(double complex))  # (L, m, m)
    cdef double complex* TG = <double complex*> malloc(M * M * sizeof(double complex))
    cdef double complex* Cm = <double complex*> malloc(m * n * sizeof(double complex))
    cdef double complex* Bm = <double complex*> malloc(n * m * sizeof(double complex))
    cdef double complex* base = <double complex*> malloc(K * n * sizeof(double complex))
    cdef double complex* LU = <double complex*> malloc(n * n * sizeof(double complex))
    cdef double complex* x = <double complex*> malloc(n * sizeof(double complex))
    cdef int* piv = <int*> malloc(n * sizeof(int))
    cdef double big = 0.0, odd = 0.0, g, liou = 0.0
    cdef bint split = False, singular = False
    try:
        if not (G and TG and Cm and Bm and base and LU and x and piv):
            raise MemoryError()
        # l >= 0 by the sums; G_-l = conj(G_l) (df is real, and the tracker's fourier rows -l are the conjugates of
        # rows l to the bit: cos and sin are even and odd, exactly), so the other half costs no products
        for l in range(2 * H, L):
            for a in range(m):
                for b in range(m):
                    acc = 0
                    for t in range(nt):
                        acc += F[l, t] * df[a, b, t]
                    G[(l * m + a) * m + b] = acc
        for l in range(2 * H):
            for a in range(m):
                for b in range(m):
                    G[(l * m + a) * m + b] = G[((L - 1 - l) * m + a) * m + b].conjugate()
        for l in range(L):
            for a in range(m):
                for b in range(m):
                    g = cabs(G[(l * m + a) * m + b])
                    if g > big:
                        big = g
                    if (l & 1) and g > odd:  # l - 2H odd
                        odd = g
        split = sym_tol >= 0.0 and odd <= sym_tol * big
        if split:
            for l in range(1, L, 2):
                for a in range(m):
                    for b in range(m):
                        G[(l * m + a) * m + b] = 0
        for k in range(K):
            for j in range(K):
                for a in range(m):
                    for b in range(m):
                        TG[(k * m + a) * M + j * m + b] = G[((k - j + 2 * H) * m + a) * m + b]
        for a in range(m):
            for i in range(n):
                Cm[a * n + i] = Phi[rows[a], i]
        # Bm = Phi^-1 q_n: LU of Phi (partial pivoting), m solves
        for i in range(n):
            for j in range(n):
                LU[i * n + j] = Phi[i, j]
        singular = lu_complex(LU, n, piv) != 0
        if not singular:
            for b in range(m):
                for i in range(n):
                    x[i] = qn[i, b]
                lu_solve_complex(LU, n, piv, x)
                for i in range(n):
                    Bm[i * m + b] = x[i]
            for i in range(n):
                liou += Q[i, i]
            for a in range(m):
                for b in range(m):
                    liou += G[(2 * H * m + a) * m + b].real * qn[rows[b], a]
            for k in range(K):
                for i in range(n):
                    base[k * n + i] = 1j * omega * (k - H) - nu[i]
            TG_ = np.empty((M, M), dtype=complex)
            Cm_ = np.empty((m, n), dtype=complex)
            Bm_ = np.empty((n, m), dtype=complex)
            base_ = np.empty((K, n), dtype=complex)
            _copy_out(TG, TG_)
            _copy_out(Cm, Cm_)
            _copy_out(Bm, Bm_)
            _copy_out(base, base_)
    finally:
        free(G); free(TG); free(Cm); free(Bm); free(base); free(LU); free(x); free(piv)
    if singular:
        raise np.linalg.LinAlgError("Q(V) is not diagonalisable")
    return TG_, base_, Cm_, Bm_, liou, split


def logderivs(svals, TG, base, Cm, Bm, bint split=False, fams=None, bint lapack=False):
    """p'/p at each of ``svals`` (for the tests: HillTracker._logderiv's arguments; ``split`` as HillTracker._families
    is not None; ``fams`` the family of each value, as there); raises FloatingPointError where the Python version raises
    a numerical error."""
    cdef const double complex[:, ::1] tg = view_z2(TG)
    cdef const double complex[:, ::1] bs = view_z2(base)
    cdef const double complex[:, ::1] cm = view_z2(Cm)
    cdef const double complex[:, ::1] bm = view_z2(Bm)
    w = _Work(bs.shape[0], cm, bm, lapack)
    out = np.empty(len(svals), dtype=complex)
    cdef double complex g
    for q, s in enumerate(svals):
        if logderiv(complex(s), tg, bs, w, &g, split, -1 if fams is None else <int> fams[q]):
            raise FloatingPointError("numerical failure in p'/p")
        out[q] = g
    return out


cdef bint deep(list lam, const unsigned char* done, const double* last, int n, double omega, double deep_mu):
    """HillTracker._deep."""
    if not deep_mu > 0.0:
        return False
    cdef double T = 2 * M_PI / omega
    cdef int i
    for i in range(n):
        if not done[i] and not ((lam[i].real + 10.0 * last[i]) * T <= log(deep_mu)):
            return False
    return True


cdef tuple iterate(list lam, int fixed, list evaluate, set real, list mirror, TG, base, Cm, Bm, double omega,
            double tol_abs, int max_iter, bint stall, bint loose, bint split_pairs, bint merge_reals,
            int stall_after, double stall_ratio, double rescue_mu, double deep_mu, double fold_near=0.0,
            bint split=False, int n_copies=1, fam=None, bint give_up=True, double deep_tol=1.0, bint lapack=False):
    """The iteration of HillTracker._track from ``done = ...`` to the end of its loop.

    ``lam`` (list of complex), ``evaluate``, ``real`` and ``mirror`` are changed in place as there.  Returns
    ``(status, done, last, iterations, n_split, n_merged, n_rescued, n_eval, n_fold)`` (n_eval: evaluations of p'/p,
    one per root; n_fold: 1 when a stalled track was accepted at a refined fold, ``fold_near`` > 0: see
    hill_tracking.FOLD_NEAR); status "ok", "stalled", "unconverged"
    (the two reasons of HillTracker._fail) or "error" (a numerical failure: the Python loop raises then).
    ``fam`` (with ``split``): the harmonic family of each root, iterated on its own family's factor of p
    (hill_tracking.FAMILY_ITERATION), or None.  ``give_up``: a stall that neither rescue applies to ends the track
    ("stalled"); otherwise it iterates on (hill_tracking.STALL_GIVES_UP).
    """
    cdef const double complex[:, ::1] tg = view_z2(TG)
    cdef const double complex[:, ::1] bs = view_z2(base)
    cdef const double complex[:, ::1] cm = view_z2(Cm)
    cdef const double complex[:, ::1] bm = view_z2(Bm)
    cdef int n = len(lam)
    w = _Work(bs.shape[0], cm, bm, lapack)
    cdef unsigned char* done = <unsigned char*> malloc(n)
    cdef double* last = <double*> malloc(n * sizeof(double))
    cdef double* last1 = <double*> malloc(n * sizeof(double))
    cdef double* last2 = <double*> malloc(n * sizeof(double))
    cdef double complex* Z = <double complex*> malloc(n * sizeof(double complex))
    cdef double complex* steps = <double complex*> malloc(n * sizeof(double complex))
    cdef unsigned char* has_step = <unsigned char*> malloc(n)
    cdef double complex* before = <double complex*> malloc(n * sizeof(double complex))
    cdef int* F = <int*> malloc(n * sizeof(int))
    if not (done and last and last1 and last2 and Z and steps and has_step and before and F):
        free(done); free(last); free(last1); free(last2); free(Z); free(steps); free(has_step); free(before); free(F)
        raise MemoryError()
    cdef bint by_family = split and fam is not None
    cdef int i, j, c, it, iterations = 0, n_split = 0, n_merged = 0, n_rescued = 0, status = STATUS_OK, n_eval = 0
    cdef int n_fold = 0
    cdef bint at_trivial
    cdef double half = 0.5 * omega, a_st, d_i, cross, dz, near = 0.1 * omega, tol_i
    cdef double T = 2 * M_PI / omega, log_deep_tol = log(deep_tol) if deep_tol > 1.0 else 0.0
    cdef double complex g, sep, diff, st, li, cp
    cdef bint rescued, all_done, broke = False
    cdef list idx
    cdef int total = max_iter
    try:
        for i in range(n):
            done[i] = (i == fixed)
            last[i] = last1[i] = last2[i] = 0.0
            F[i] = <int> fam[i] if by_family else -1
        for it in range(total):
            iterations += 1
            idx = [i_ for i_ in evaluate if not done[i_]]
            for i in range(n):
                Z[i] = lam[i]
                has_step[i] = 0
            for i in idx:
                li = Z[i]
                n_eval += 1
                if logderiv(li, tg, bs, w, &g, split, F[i]):
                    status = STATUS_ERROR
                    broke = True
                    break
                sep = 0
                for c in range(2 * n_copies + 1):  # the copies i k omega, |k| <= n_copies (HillTracker.n_copies)
                    cp = 1j * omega * (c - n_copies)
                    for j in range(n):
                        if c == n_copies and j == i:
                            continue
                        if by_family and ((F[j] + c - n_copies) & 1) != F[i]:
                            continue  # iterating on p_f: only the roots of p_f separate
                        diff = li - (Z[j] + cp)
                        if diff == 0:
                            status = STATUS_ERROR
                            break
                        sep += 1.0 / diff
                    if status == STATUS_ERROR:
                        break
                if status == STATUS_ERROR or g - sep == 0:
                    status = STATUS_ERROR
                    broke = True
                    break
                st = 1.0 / (g - sep)
                if not cfinite(st):
                    status = STATUS_ERROR
                    broke = True
                    break
                steps[i] = complex(st.real, 0.0) if i in real else st
                has_step[i] = 1
            if broke:
                break
            for i, j in mirror:
                if has_step[i]:
                    steps[j] = steps[i].conjugate()
                    has_step[j] = 1
            if stall:
                for i in range(n):
                    last2[i] = last1[i]
                    last1[i] = last[i]
            for i in range(n):
                if has_step[i]:
                    last[i] = cabs(steps[i])
            # convergence (see HillTracker._track)
            for i in idx:
                a_st = last[i]
                li = Z[i]
                # hill_tracking.deep_factor: the multiplier's accuracy, not the exponent's
                tol_i = -li.real * T
                tol_i = tol_abs if tol_i <= 0.0 else (tol_abs * deep_tol if tol_i >= log_deep_tol
                                                       else tol_abs * exp(tol_i))
                if a_st < tol_i:
                    done[i] = 1
                    continue
                d_i, cross = half, 0.0
                for j in range(n):
                    if j != i:
                        dz = cabs(li - Z[j])
                        if dz == 0.0:
                            status = STATUS_ERROR
                            broke = True
                            break
                        d_i = min(d_i, dz)
                        cross += last[j] / (dz * dz)
                if broke:
                    break
                if a_st * a_st * (1.0 / d_i + cross) < 0.1 * tol_i:
                    done[i] = 1
            if broke:
                break
            rescued = False
            if stall and iterations >= stall_after:
                for i in idx:
                    if not done[i] and last[i] > stall_ratio * last2[i]:
                        if deep(lam, done, last, n, omega, rescue_mu):
                            rescued = True
                            n_rescued += 1
                        else:
                            at_trivial = fold_near > 0 and fixed >= 0
                            if at_trivial:
                                for j in range(n):
                                    if not done[j] and not cabs(<double complex> lam[j] - <double complex> lam[fixed]) <= fold_near:
                                        at_trivial = False
                                        break
                            if at_trivial:  # a refined fold's critical exponent at the double root
                                rescued = True
                                n_fold += 1
                            elif give_up:
                                status = STATUS_STALLED
                                broke = True
                        break
                if broke:
                    break
            if split_pairs:
                for i in range(n):
                    if has_step[i]:
                        before[i] = Z[i]
            for i in range(n):
                if has_step[i]:
                    Z[i] = Z[i] - steps[i]
            for i, j in mirror:
                Z[j] = Z[i].conjugate()
                done[j] = done[i]
            for i in range(n):
                lam[i] = Z[i]
            if rescued:
                break
            if split_pairs:
                n_split += _split_pairs(lam, before, has_step, mirror, real, evaluate, done, last, last1, last2, near)
                if merge_reals:
                    n_merged += _merge_reals(lam, before, has_step, mirror, real, evaluate, done, last, last1, last2,
                                             near, F if by_family else NULL)
            all_done = True
            for i in range(n):
                if not done[i]:
                    all_done = False
                    break
            if all_done:
                break
            if loose and iterations >= 3 and deep(lam, done, last, n, omega, deep_mu):
                break
        else:
            if not deep(lam, done, last, n, omega, deep_mu if loose else rescue_mu):
                status = STATUS_UNCONVERGED
            elif not loose:
                n_rescued += 1
        done_out = [bool(done[i]) for i in range(n)]
        last_out = [last[i] for i in range(n)]
    finally:
        free(done); free(last); free(last1); free(last2); free(Z); free(steps); free(has_step); free(before); free(F)
    return _STATUS[status], done_out, last_out, iterations, n_split, n_merged, n_rescued, n_eval, n_fold


cdef void _restart(int i, double h, unsigned char* done, double* last, double* last1, double* last2) noexcept:
    done[i] = 0
    last[i] = h
    last1[i] = last2[i] = math.inf


cdef int _split_pairs(list lam, const double complex* before, const unsigned char* has_step, list mirror, set real,
                      list evaluate, unsigned char* done, double* last, double* last1, double* last2, double near):
    """HillTracker._split_pairs (``before[i]`` is valid where ``has_step[i]``)."""
    cdef list split = []
    cdef double complex li, bi
    cdef double x, h
    for i, j in mirror:
        if has_step[i]:
            li, bi = lam[i], before[i]
            if li.imag <= 0.0 and 0.0 < bi.imag <= near and fabs(li.real - bi.real) <= bi.imag - li.imag:
                split.append((i, j))
    for i, j in split:
        x, h = lam[i].real, fabs(before[<int> i].imag)
        lam[i], lam[j] = complex(x + h, 0.0), complex(x - h, 0.0)
        mirror.remove((i, j))
        real.update((i, j))
        if j not in evaluate:
            evaluate.append(j)
        _restart(i, h, done, last, last1, last2)
        _restart(j, h, done, last, last1, last2)
    return len(split)


cdef int _merge_reals(list lam, const double complex* before, const unsigned char* has_step, list mirror, set real,
                      list evaluate, unsigned char* done, double* last, double* last1, double* last2, double near,
                      const int* fam):
    """HillTracker._merge_reals (``fam`` NULL, or the roots' families)."""
    cdef list reals = [i for i in evaluate if i in real]
    cdef set merged = set()
    cdef list pairs = []
    cdef int a, b, i, j
    cdef double complex bi, bj
    cdef double c, h
    for a in range(len(reals)):
        i = reals[a]
        for b in range(a + 1, len(reals)):
            j = reals[b]
            if i in merged or j in merged or (not has_step[i] and not has_step[j]):
                continue
            if fam != NULL and fam[i] != fam[j]:
                continue
            bi = before[i] if has_step[i] else lam[i]
            bj = before[j] if has_step[j] else lam[j]
            if (bi.real - bj.real) * (lam[i].real - lam[j].real) < 0.0 and fabs(bi.real - bj.real) <= 2.0 * near:
                pairs.append((i, j, bi, bj))
                merged.update((i, j))
    for i, j, bi, bj in pairs:
        c, h = 0.5 * (bi.real + bj.real), 0.5 * fabs(bi.real - bj.real)
        lam[i], lam[j] = complex(c, h), complex(c, -h)
        real.difference_update((i, j))
        mirror.append((i, j))
        evaluate.remove(j)
        _restart(i, h, done, last, last1, last2)
        _restart(j, h, done, last, last1, last2)
    return len(pairs)


# ---------------------------------------------------------------------------------------------- the whole track
#: the module that owns the tracker's constants (flutterlab.stability.hill_tracking, set at its import: configure);
#: they are read at every track, so that a changed constant takes effect on both paths
cdef object _M = None


def configure(module):
    """Read the tracker's constants (STALL_AFTER, STALL_RATIO, RESCUE_MU, DEEP_MU, ASYM_ITER, CLASS_TOL_RE,
    CLASS_TOL_IM) from ``module`` at every track."""
    global _M
    _M = module


def predict(tr):
    """HillTracker._predict: the Lagrange extrapolation in arclength of the tracked exponents (complex array), or
    None."""
    hist = tr._hist
    s = tr._s
    if s is None or len(hist) < 2 or any(h[0] is None for h in hist):
        if tr._lam_prev is not None and s is None:
            return 2 * tr._lam - tr._lam_prev
        return None
    cdef int nn = len(hist), j, k, i, n
    cdef double x = s, w, sj
    nodes = [float(h[0]) for h in hist]
    for j in range(nn - 1):
        if not nodes[j + 1] > nodes[j]:
            return None
    if not x > nodes[nn - 1]:
        return None
    n = len(hist[0][1])
    out_ = np.zeros(n, dtype=complex)
    cdef double complex[::1] out = out_
    cdef const double complex[::1] v
    # the real-root test of hill_tracking.structure_changed, entry by entry: any_real[i] / all_real[i] over the history
    cdef unsigned char* any_real = <unsigned char*> malloc(n)
    cdef unsigned char* all_real = <unsigned char*> malloc(n)
    cdef bint real_i
    cdef double complex z
    if not (any_real and all_real):
        free(any_real); free(all_real)
        raise MemoryError()
    try:
        for i in range(n):
            any_real[i] = 0
            all_real[i] = 1
        for j in range(nn):
            sj = nodes[j]
            w = 1.0
            for k in range(nn):
                if k != j:
                    w *= (x - <double> nodes[k]) / (sj - <double> nodes[k])
            v = view_z1(hist[j][1])
            for i in range(n):
                z = v[i]
                out[i] = out[i] + w * z
                real_i = fabs(z.imag) <= 1e-8 * max(cabs(z), 1.0)
                if real_i:
                    any_real[i] = 1
                else:
                    all_real[i] = 0
        # hill_tracking.structure_changed: a root real at some points of the history and complex at others keeps its
        # last tracked value (the same test, in C)
        v = view_z1(hist[nn - 1][1])
        for i in range(n):
            if any_real[i] and not all_real[i]:
                out[i] = v[i]
    finally:
        free(any_real); free(all_real)
    return out_


cdef tuple conjugate_structure(list lam, list active, double scale):
    """HillTracker._conjugate_structure (its loop form, any number of roots: the array form gives the same pairs)."""
    cdef double small = 1e-8 * scale, close = 1e-6 * scale, im, dist, bestd
    cdef set real = set()
    cdef list upper = [], lower = [], mirror = []
    cdef int i, j, q, bestq
    cdef double complex c
    for i in active:
        im = (<double complex> lam[i]).imag
        if fabs(im) < small:
            real.add(i)
            lam[i] = complex((<double complex> lam[i]).real, 0.0)
        elif im > 0:
            upper.append(i)
        else:
            lower.append(i)
    for i in upper:
        if not lower:
            break
        c = (<double complex> lam[i]).conjugate()
        bestq, bestd = -1, math.inf
        for q in range(len(lower)):  # min(lower, key=...): the first nearest
            dist = cabs(<double complex> lam[lower[q]] - c)
            if dist < bestd:
                bestd, bestq = dist, q
        j = lower[bestq]
        if bestd < close:
            lam[j] = c
            mirror.append((i, j))
            del lower[bestq]
    followers = {j_ for _, j_ in mirror}
    evaluate = [i_ for i_ in active if i_ not in followers]
    return evaluate, real, mirror


cdef double edge_allowance(list lam, double omega):
    """hill_tracking.edge_allowance, on the list of exponents (the same arithmetic: ``math.floor``'s integer is exact
    as a double here); EDGE_REACH and PAIR_COPY_TOL read from the module at each call, as there."""
    cdef double scale = max(omega, 1e-300), reach = _M.EDGE_REACH, f
    cdef int n = 0
    cdef double complex z
    for zz in lam:
        z = zz
        f = fabs(z.imag) / scale
        if fabs(f - floor(f) - 0.5) < reach:
            n += 1
    return n * <double> _M.PAIR_COPY_TOL * scale


def edge_allowance_of(lam, double omega):
    """:func:`edge_allowance` from Python (tests/test_compiled.py compares it with hill_tracking.edge_allowance)."""
    return edge_allowance([complex(z) for z in lam], omega)


cdef object class_pairs(list lam, double omega, bint distinct, object skip):
    """HillTracker._class_pairs (loop form): frozenset of pairs in one class mod i omega, or None if two coincide."""
    cdef int n = len(lam), i, j, sk = -1 if skip is None else <int> skip
    cdef double tiny = 1e-7 * max(omega, 1.0) / omega, conj_tol = 1e-9 * max(omega, 1.0), k
    cdef double tre = _M.CLASS_TOL_RE, tim = _M.CLASS_TOL_IM
    cdef double complex li, lj, d
    out = set()
    for i in range(n):
        li = lam[i]
        for j in range(i + 1, n):
            lj = lam[j]
            d = (li - lj) / omega
            if distinct and cabs(d) < tiny and sk != i and sk != j:
                return None
            if fabs(d.imag) > 0.5:
                k = rint(d.imag)
                if fabs(d.real) < tre and fabs(d.imag - k) < tim and cabs(li - lj.conjugate()) >= conj_tol:
                    out.add((i, j))
    return frozenset(out)


def track(tr, a, double omega, double V, bint symmetric=True, bint predict_=True, bint at_fold=False, interpolated=None):
    """HillTracker._track, compiled: the tracked exponents at this orbit (complex array), or None after
    ``tr._fail(reason)``; raises FloatingPointError on a numerical failure (as the Python one's numpy errors)."""
    TG, base, Cm, Bm, liou_ = tr._setup(a, omega, V)
    cdef double liou = liou_
    start = tr._lam
    pred = predict(tr) if predict_ else interpolated  # (HillTracker._interpolate for a transient point)
    cdef int n = len(start), i, q
    cdef const double complex[::1] st0 = view_z1(start)
    cdef const double complex[::1] pr
    cdef list lam
    if pred is not None:  # root by root: an extrapolation that moves a root far is not trusted
        pr = view_z1(pred)
        lam = [complex(pr[i] if cabs(pr[i] - st0[i]) < 0.1 * omega else st0[i]) for i in range(n)]
    else:
        lam = [complex(st0[i]) for i in range(n)]
    fixed = tr._itriv if tr.exact_trivial else None
    cdef int fx = -1 if fixed is None else <int> fixed
    cdef list active = [i_ for i_ in range(n) if i_ != fx]
    if fx >= 0:
        lam[fx] = complex(st0[fx])
    # the harmonic family of each root (HillTracker._track)
    fam = None if tr._fam is None else [int(f_) for f_ in tr._fam]
    shift_ = np.zeros(n, dtype=complex)
    cdef double complex[::1] shift = shift_
    cdef bint shifted = False
    cdef double kk
    for i in active:
        kk = rint((<double complex> lam[i]).imag / omega)  # Python's round: half to even
        if kk != 0:
            shift[i] = 1j * kk * omega
            lam[i] = <double complex> lam[i] - shift[i]
            shifted = True
            if fam is not None:
                fam[i] ^= (<int> kk) & 1
    if shifted:
        start = start - shift_
    cdef double scale = max(omega, 1.0)
    if symmetric:
        evaluate, real, mirror = conjugate_structure(lam, active, scale)
        if fam is not None and any(fam[i_] != fam[j_] for i_, j_ in mirror):
            fam = None
    else:
        evaluate, real, mirror = list(active), set(), []
        for q, i in enumerate(active):
            lam[i] = <double complex> lam[i] + 1e-4 * scale * complex(np.exp(1j * (0.7 + 2.1 * q)))
    cdef bint loose = tr.hill_rows > tr.approximate_above
    cdef bint stall = symmetric and not loose
    cdef bint split_pairs = symmetric and tr.split_pairs
    cdef double tol_abs = tr.tol * scale
    cdef double fold_near = _M.FOLD_NEAR * omega if at_fold and fx >= 0 else 0.0
    status, done, last, iterations, n_split, n_merged, n_rescued, n_eval, n_fold = iterate(
        lam, fx, evaluate, real, mirror, TG, base, Cm, Bm, omega, tol_abs,
        tr.max_iter if symmetric else _M.ASYM_ITER * tr.max_iter, stall, loose, split_pairs, tr.merge_reals,
        _M.STALL_AFTER, _M.STALL_RATIO, _M.RESCUE_MU, _M.DEEP_MU, fold_near, tr._families is not None, tr.n_copies,
        fam if _M.FAMILY_ITERATION else None, _M.STALL_GIVES_UP, _M.DEEP_TOL, tr._lapack)
    tr.iterations = iterations
    tr.n_fold_rescued += n_fold
    tr.n_logderiv += n_eval
    tr.n_split += n_split
    tr.n_merged += n_merged
    tr.n_rescued += n_rescued
    if status == "error":
        raise FloatingPointError("numerical failure in the Hill root iteration")
    if status != "ok":
        return tr._fail(status)
    loose_idx = {i_ for i_, d_ in enumerate(done) if not d_}  # the deep exponents left approximate
    cdef int approximate = 0 if n_fold else len(loose_idx)  # (a fold's critical exponent is not a deep one)
    cdef double loose_err = 0.0
    for i in loose_idx:
        loose_err += 10.0 * <double> last[i]
    tr._shift = shift_ if shifted else None
    start_l = start.tolist()
    cdef double lim = tr.max_move * omega, s_re = 0.0, abs_re = 0.0
    cdef double complex z, z0
    for i in range(n):
        z, z0 = lam[i], start_l[i]
        if not cfinite(z) or cabs(z - z0) > lim:
            return tr._fail("moved")
        s_re += z.real
        abs_re += fabs(z.real)
    loose_err += edge_allowance(lam, omega)  # the strip edge's split copies (hill_tracking.EDGE_REACH)
    if (not tr.liouville_suspended
            and fabs(s_re - (liou + tr._liou_offset)) > tr.liouville_tol * (abs_re + scale) + loose_err + tr._liou_err):
        if predict_:
            tr._liou_rejected = np.array(lam)
        return tr._fail("liouville")
    tr._liou_next = s_re - liou
    tr._liou_err_next = loose_err
    flags = class_pairs(lam, omega, True, fixed if not predict_ else None)
    if flags is None:
        return tr._fail("merged")
    if loose_idx:
        flags = frozenset(p_ for p_ in flags if p_[0] not in loose_idx and p_[1] not in loose_idx)
    cdef double deepv
    if loose:
        deepv = log(_M.DEEP_MU) / (2 * M_PI / omega)
        flags = frozenset(p_ for p_ in flags if max(lam[p_[0]].real, lam[p_[1]].real) > deepv)
    if tr._flags is None or tr._shift is not None:
        tr._flags = class_pairs(start_l, omega, False, None)
    if flags - tr._flags:
        return tr._fail("class")
    tr._flags_next = flags
    tr._approximate_next = approximate
    tr._fam_next = None if fam is None else np.array(fam, dtype=np.int8)
    return np.array(lam)


def from_exponents(lam_, double period):
    """flutterlab.stability.floquet.from_exponents(lam, period, "hill"), with mu_max computed on the way:
    ``(multipliers, trivial_index, exponents, mu_max)``, multipliers sorted by decreasing modulus (stable)."""
    cdef const double complex[::1] lam = view_z1(lam_)
    cdef int n = lam.shape[0], i, j, key
    mu_ = np.empty(n, dtype=complex)
    ex_ = np.empty(n, dtype=complex)
    cdef double complex[::1] mu = mu_, ex = ex_
    cdef double complex* raw = <double complex*> malloc(n * sizeof(double complex))
    cdef double* mod = <double*> malloc(n * sizeof(double))
    cdef int* order = <int*> malloc(n * sizeof(int))
    cdef double complex x
    cdef double best, dm, mu_max = 0.0
    cdef int trivial = 0
    try:
        for i in range(n):
            x = lam[i] * period
            raw[i] = cexp(x)
            mod[i] = cabs(raw[i])
            order[i] = i
        for i in range(1, n):  # insertion sort by decreasing modulus, stable
            key = order[i]
            j = i - 1
            while j >= 0 and mod[order[j]] < mod[key]:
                order[j + 1] = order[j]
                j -= 1
            order[j + 1] = key
        for i in range(n):
            mu[i] = raw[order[i]]
            ex[i] = lam[order[i]]
        best = math.inf
        for i in range(n):
            dm = cabs(mu[i] - 1.0)
            if dm < best:
                best, trivial = dm, i
        for i in range(n):
            if i != trivial and mod[order[i]] > mu_max:
                mu_max = mod[order[i]]
    finally:
        free(raw); free(mod); free(order)
    return mu_, trivial, ex_, mu_max


def eig_continue(Q_, nu_prev_, Phi_prev_):
    """The eigenpairs of the real matrix ``Q`` (n x n) continued by Newton from those of a nearby matrix
    (``nu_prev`` (n,), right eigenvectors ``Phi_prev`` (n, n) in columns): ``(nu, Phi)``, or None when a pair does not
    reach a residual ``|Q phi - nu phi| <= 1e-13 |Q|_1 |phi|`` (max norms, compared on their squares: no hypot) in 9
    iterations (one more step is then taken: Newton squares the error, so the pair is at rounding) or two eigenvalues
    come closer than 1e-8 of the spectrum's scale (the caller then asks LAPACK).

    Each pair solves ``(Q - nu I) phi = 0`` with ``w^T phi = 1``, ``w = conj(phi_prev) / |phi_prev|^2``, by Newton on the
    bordered (n+1)-square system; from the previous speed's pair it converges quadratically.  The Hill tracker needs
    the eigenvalues and the products ``E_v Phi`` and ``Phi^-1 q_n``, which do not depend on how each eigenvector is
    scaled.

    A pair whose start is the exact complex conjugate of an earlier pair's (as LAPACK gives them for a real matrix, and
    as this continuation keeps them) is that pair's conjugate: every operation of the iteration commutes with complex
    conjugation (products, quotients, |.|, the pivots by |Re| + |Im|), so iterating it would give those bits again.
    On the rig (two complex pairs and two real eigenvalues) this saves a third of the work."""
    cdef const double[:, ::1] Q = view_d2(Q_)
    cdef const double complex[::1] nu_prev = view_z1(nu_prev_)
    cdef const double complex[:, ::1] Pp = view_z2(Phi_prev_)
    cdef int n = Q.shape[0], nb = n + 1, e, it, i, j
    if nu_prev.shape[0] != n or Pp.shape[0] != n or Pp.shape[1] != n:
        return None
    # the pairs in C buffers, copied into their arrays when they all converged (_copy_out)
    cdef double complex* nu = <double complex*> malloc(n * sizeof(double complex))
    cdef double complex* Phi = <double complex*> malloc(n * n * sizeof(double complex))
    cdef double complex* A = <double complex*> malloc(nb * nb * sizeof(double complex))
    cdef double complex* b = <double complex*> malloc(nb * sizeof(double complex))
    cdef double complex* phi = <double complex*> malloc(n * sizeof(double complex))
    cdef double complex* w = <double complex*> malloc(n * sizeof(double complex))
    cdef int* piv = <int*> malloc(nb * sizeof(int))
    cdef int* mate = <int*> malloc(n * sizeof(int))
    cdef double qnorm = 0.0, colsum, pn, res, scale = 0.0, dmin
    cdef double complex lam, acc
    cdef bint ok = True, conv, same
    if not (A and b and phi and w and piv and mate and nu and Phi):
        free(A); free(b); free(phi); free(w); free(piv); free(mate); free(nu); free(Phi)
        raise MemoryError()
    try:
        # mate[e]: the earlier pair whose start is the exact conjugate of pair e's, or -1
        for e in range(n):
            mate[e] = -1
            if nu_prev[e].imag == 0.0:
                continue
            for j in range(e):
                if mate[j] < 0 and nu_prev[j] == nu_prev[e].conjugate():
                    same = True
                    for i in range(n):
                        if Pp[i, j] != Pp[i, e].conjugate():
                            same = False
                            break
                    if same:
                        mate[e] = j
                        break
        for j in range(n):
            colsum = 0.0
            for i in range(n):
                colsum += fabs(Q[i, j])
            if colsum > qnorm:
                qnorm = colsum
        for e in range(n):
            if mate[e] >= 0:  # the conjugate of an earlier pair, already continued
                nu[e] = nu[mate[e]].conjugate()
                for i in range(n):
                    Phi[i * n + e] = Phi[i * n + mate[e]].conjugate()
                continue
            lam = nu_prev[e]
            pn = 0.0
            for i in range(n):
                phi[i] = Pp[i, e]
                pn += Pp[i, e].real * Pp[i, e].real + Pp[i, e].imag * Pp[i, e].imag
            if pn == 0.0:
                ok = False
                break
            for i in range(n):
                w[i] = Pp[i, e].conjugate() / pn
            conv = False
            for it in range(10):
                # residual r = (Q - lam I) phi, w^T phi - 1
                res = 0.0
                for i in range(n):
                    acc = -lam * phi[i]
                    for j in range(n):
                        acc += Q[i, j] * phi[j]
                    b[i] = -acc
                    res = max(res, acc.real * acc.real + acc.imag * acc.imag)  # |.|^2: no hypot
                acc = -1.0
                for i in range(n):
                    acc += w[i] * phi[i]
                b[n] = -acc
                pn = 0.0
                for i in range(n):
                    pn = max(pn, phi[i].real * phi[i].real + phi[i].imag * phi[i].imag)
                if conv:  # the step after the residual fell below 1e-13: quadratic, so at rounding now
                    break
                # |r| <= 1e-13 |Q|_1 max|phi| and |w^T phi - 1| <= 1e-13, on the squares (res, pn and acc's)
                if res <= 1e-26 * qnorm * qnorm * pn and acc.real * acc.real + acc.imag * acc.imag <= 1e-26:
                    conv = True
                # bordered Jacobian [[Q - lam I, -phi], [w^T, 0]]
                for i in range(n):
                    for j in range(n):
                        A[i * nb + j] = Q[i, j]
                    A[i * nb + i] -= lam
                    A[i * nb + n] = -phi[i]
                for j in range(n):
                    A[n * nb + j] = w[j]
                A[n * nb + n] = 0
                # LU with partial pivoting and the solve
                if lu_complex(A, nb, piv):
                    ok = False
                    break
                lu_solve_complex(A, nb, piv, b)
                for i in range(n):
                    phi[i] += b[i]
                lam += b[n]
                if not cfinite(lam):
                    ok = False
                    break
            if not ok or not conv:
                ok = False
                break
            nu[e] = lam
            for i in range(n):
                Phi[i * n + e] = phi[i]
            scale = max(scale, cabs(lam))
        if ok:  # distinct eigenvalues: the n pairs are the whole spectrum
            dmin = 1e-8 * max(scale, qnorm, 1e-300)
            for i in range(n):
                for j in range(i + 1, n):
                    lam = nu[i] - nu[j]
                    if lam.real * lam.real + lam.imag * lam.imag <= dmin * dmin:
                        ok = False
        if ok:
            nu_ = np.empty(n, dtype=complex)
            Phi_ = np.empty((n, n), dtype=complex)
            _copy_out(nu, nu_)
            _copy_out(Phi, Phi_)
    finally:
        free(A); free(b); free(phi); free(w); free(piv); free(mate); free(nu); free(Phi)
    if not ok:
        return None
    return nu_, Phi_
