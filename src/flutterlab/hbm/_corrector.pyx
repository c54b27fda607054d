# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled Newton corrector of the condensed harmonic balance (issue #13: the point loop's Python overhead).

One call runs the whole bordered Newton iteration of :meth:`flutterlab.continuation.solver.Continuation._newton`:
at every iterate the bordered condensation of each harmonic (thesis Eqs 3.10-3.12, :mod:`flutterlab.hbm.residual`),
the AFT (Eq 3.8; the force and its derivative at the samples come from the model's own Python function, so every
nonlinearity works), the analytic Jacobian (Eqs 3.15-3.17), and the scaled Newton solve.  It is the same
arithmetic as the Python path (:meth:`HBMProblem.residual`), written as loops over small dense matrices: the
condensation's ``(2N+m)``-square complex matrices are factorised by an LU with partial pivoting (pivots chosen by
``|Re| + |Im|`` as LAPACK's ``zgetrf``), the real Newton matrix likewise (``|x|`` as ``dgetrf``).  Results agree with
the Python path to rounding (tests/test_compiled.py).

Only the models whose condensation the Python path does by the full bordered inverse are handled here (``n + m <=
LARGE_STATE``, ``n < HESSENBERG_STATE``); the larger ones keep their LU and Hessenberg paths in Python.

Layout (as in :mod:`flutterlab.hbm.residual`): coefficients harmonic-major, ``a[r, j]`` with rows
``[a_0, c_1, s_1, ..., c_H, s_H]``; the unknowns ``z = [a.ravel(), omega, V]``.
"""

import math

import numpy as np

from libc.math cimport fabs, hypot, isfinite, sqrt
from libc.stdlib cimport free, malloc

from ..errors import ConvergenceError


include "../_dense.pxi"


cdef double* _dalloc(Py_ssize_t k) except NULL:
    cdef double* p = <double*> malloc(max(k, 1) * sizeof(double))
    if p == NULL:
        raise MemoryError()
    return p


cdef double complex* _zalloc(Py_ssize_t k) except NULL:
    cdef double complex* p = <double complex*> malloc(max(k, 1) * sizeof(double complex))
    if p == NULL:
        raise MemoryError()
    return p


cdef void _dcopy(arr, double* dst) except *:
    """Copy a C-contiguous float64 array into a buffer."""
    cdef const double[::1] v = arr.reshape(-1)
    cdef Py_ssize_t i
    for i in range(v.shape[0]):
        dst[i] = v[i]


cdef inline void _dcopy_out(const double* src, arr) except *:
    """Copy a buffer into a new C-contiguous float64 array (of the buffer's size)."""
    _copy_out(src, arr)


cdef inline void _zcopy_out(const double complex* src, arr) except *:
    """Copy a buffer into a new C-contiguous complex128 array (of the buffer's size)."""
    _copy_out(src, arr)


cdef inline double complex _ahat(const double* z, int k, int j, int m) noexcept nogil:
    """The complex amplitude ``ahat_k = c_k - i s_k`` of nonlinear DoF j (``a_0`` at k = 0) in ``z = [a.ravel(), ...]``
    (harmonic-major real coefficients, :mod:`flutterlab.hbm.fourier`)."""
    if k == 0:
        return z[j]
    return z[(2 * k - 1) * m + j] - 1j * z[(2 * k) * m + j]


cdef inline double _project(const double* P, const double* f, int row, int i, int nt) noexcept nogil:
    """Fourier coefficient ``row`` of the force samples of nonlinear DoF i: ``(P f_i)[row]`` (the AFT's analysis)."""
    cdef double s = 0.0
    cdef int t
    for t in range(nt):
        s += P[row * nt + t] * f[i * nt + t]
    return s


#: models with at least this many states condense through Q's Hessenberg form (Corrector._condense_hessenberg)
HESSENBERG_MIN = 12
#: the Hessenberg condensation of a harmonic gives way to the bordered LU when ``|A_k^-1 U^T q_n| |Hs|`` exceeds this
#: times ``|U^T q_n|`` (its relative error grows as that ratio times the rounding unit: <= 1e-10 here)
cdef double HESSENBERG_COND = 1e6
cdef enum:
    MAXM = 8  # most nonlinear DoFs of the Hessenberg condensation's fixed-size work arrays (more: the bordered LU)


cdef inline void _reflect_row(double* row, const double* v, int lo, int n, double beta) noexcept nogil:
    """``row <- row (I - beta v v^T)`` for a Householder vector ``v`` that is zero below index ``lo``."""
    cdef int j
    cdef double dot = 0.0
    for j in range(lo, n):
        dot += row[j] * v[j]
    dot *= beta
    for j in range(lo, n):
        row[j] -= dot * v[j]


cdef void _galerkin_block(const double* g, const double* cs, int nt, int H, double* cq, double* dF, int M, int m,
                          int i, int j) noexcept nogil:
    """Block (i, j) of the AFT Jacobian ``dF = P diag(g) E`` (real harmonic-major layout, row ``r * m + i``, column
    ``c * m + j``) from the discrete Fourier coefficients of the samples ``g`` (nt,) of ``df_i/dx_j``:
    ``C_q = sum_t g_t cos(q theta_t) / nt`` and ``S_q = sum_t g_t sin(q theta_t) / nt`` for q = 0..2H, ``cs`` the table
    ``[cos(q theta_t) / nt, sin(q theta_t) / nt]`` (2 (2H+1), nt).  With the product rules of cosines and sines the
    discrete sums of ``P diag(g) E`` are exactly (``C_-q = C_q``, ``S_-q = -S_q``)

        mean row:   C_0, C_l, S_l                          (columns 1, cos l, sin l)
        cos k row:  2 C_k, C_(k-l) + C_(k+l), S_(k+l) - S_(k-l)
        sin k row:  2 S_k, S_(k+l) + S_(k-l), C_(k-l) - C_(k+l)

    (no aliasing assumption: the identities hold for the discrete sums at any nt).  ``cq`` is work space of
    2 (2H+1)."""
    cdef int Q2 = 2 * H + 1, q, t, k, l, d, sg
    cdef double sc_, ss_, cd, sd
    for q in range(Q2):
        sc_ = 0.0
        ss_ = 0.0
        for t in range(nt):
            sc_ += cs[q * nt + t] * g[t]
            ss_ += cs[(Q2 + q) * nt + t] * g[t]
        cq[q] = sc_
        cq[Q2 + q] = ss_
    cdef const double* C = cq
    cdef const double* S = &cq[Q2]
    dF[i * M + j] = C[0]
    for l in range(1, H + 1):
        dF[i * M + (2 * l - 1) * m + j] = C[l]
        dF[i * M + (2 * l) * m + j] = S[l]
    for k in range(1, H + 1):
        dF[((2 * k - 1) * m + i) * M + j] = 2.0 * C[k]
        dF[((2 * k) * m + i) * M + j] = 2.0 * S[k]
        for l in range(1, H + 1):
            d = k - l
            sg = 1
            if d < 0:
                d = -d
                sg = -1
            cd = C[d]
            sd = sg * S[d]  # S_(k-l)
            dF[((2 * k - 1) * m + i) * M + (2 * l - 1) * m + j] = cd + C[k + l]
            dF[((2 * k - 1) * m + i) * M + (2 * l) * m + j] = S[k + l] - sd
            dF[((2 * k) * m + i) * M + (2 * l - 1) * m + j] = S[k + l] + sd
            dF[((2 * k) * m + i) * M + (2 * l) * m + j] = cd - C[k + l]


cdef class _Held1:
    """A 1-D float64 view of an argument that is the same array at every call (the continuation's scales, weights and
    predictor ring): converted on the first call, then an identity test.  A conversion that copied (the argument was not
    C-contiguous float64) is made again at each call, as the copy would not see the array change."""
    cdef object obj
    cdef const double[::1] v

    cdef const double[::1] of(self, x) except *:
        if x is not self.obj:
            arr = np.ascontiguousarray(x, dtype=float)
            self.v = arr
            self.obj = x if arr is x else None
        return self.v


cdef class _Held2:
    """:class:`_Held1` for a 2-D argument."""
    cdef object obj
    cdef const double[:, ::1] v

    cdef const double[:, ::1] of(self, x) except *:
        if x is not self.obj:
            arr = np.ascontiguousarray(x, dtype=float)
            self.v = arr
            self.obj = x if arr is x else None
        return self.v


cdef class Corrector:
    """The compiled Newton corrector of one :class:`~flutterlab.hbm.residual.HBMProblem` (small models only).

    ``Corrector(problem)``; :meth:`correct` and :meth:`newton` are called by the continuation in place of its Python
    loop.  Holds the Fourier basis and its work arrays (C buffers sized once; numpy arrays are made only for what a
    converged point hands back), and no state between calls but the last speed's Q(V)."""

    cdef object problem
    cdef object fdf
    cdef public int n, m, H, R, M, nt
    #: load-independent counts for benchmarks: residual evaluations (condensation + AFT) and Newton/tangent solves
    cdef public long residual_evaluations, newton_solves
    cdef double* E        # (nt, R) synthesis
    cdef double* P        # (R, nt) analysis
    cdef int* nl_rows     # (m,)
    # Q(V), dQ/dV, q_n, dq_n/dV of the speed qV
    cdef double* Q
    cdef double* dQ
    cdef double* qn
    cdef double* dqn
    cdef bint has_dqn
    cdef double qV
    cdef bint q_valid
    cdef object q_arrays  # the model's own arrays (callback path) of the speed qV
    # correct()'s arguments that are the same arrays at every step, viewed once (_Held1, _Held2); and its work rows
    cdef _Held1 _sc, _rf, _nd
    cdef _Held2 _jf, _vals
    cdef double[::1] _zeta_w, _off_w
    cdef double[:, ::1] _rows_w
    cdef bint _work_ready
    # condensation, per harmonic k = 0..H
    cdef double complex* Y    # (K, n, m); at the harmonics condensed through Q's Hessenberg form (hess_k) in its basis
    cdef double complex* Yo   # (K, n, m) Y in the model's state basis (_state_Y)
    cdef bint use_hess        # n >= HESSENBERG_MIN: condense through Q = U Hs U^T (_condense_hessenberg)
    cdef public bint use_lapack  # the Newton matrix by LAPACK (set_lapack, flutterlab.hbm.compiled.LAPACK_STATE)
    cdef int* hess_k          # (K,) 1 where harmonic k was condensed through the Hessenberg form
    cdef double* Hs           # (n, n) Hessenberg form of Q(qV)
    cdef double* U            # (n, n) its orthogonal basis, Q = U Hs U^T
    cdef double* Uq           # (n, m) U^T q_n
    cdef double* EU           # (m, n) E_v U
    cdef double* dQh          # (n, n) U^T dQ/dV U
    cdef double* dqnh         # (n, m) U^T dq_n/dV
    cdef double* hw           # (n,) Householder vector / work
    cdef double hscale        # max row sum of |Hs|
    cdef double complex* hA   # (n, n) LU of i k omega I - Hs
    cdef double complex* hl   # (n,) its multipliers
    cdef int* hsw             # (n,) its row swaps
    cdef double complex* hz   # (n, m)
    cdef double complex* hx   # (n, m)
    cdef double complex* hy   # (n, m)
    cdef double complex* W    # (K, m, m)
    cdef double complex* dWo  # (K, m, m)
    cdef double complex* dWV  # (K, m, m)
    cdef double complex* B    # (nb, nb) bordered matrix / its LU
    cdef double complex* col  # (nb,)
    cdef double complex* Bn   # (m, n)
    cdef double complex* rhs  # (n, m)
    cdef int* piv             # (max(nb, M + 2),)
    # AFT
    cdef double* x            # (m, nt)
    cdef double* f            # (m, nt)
    cdef double* df           # (m, m, nt)
    cdef double* cs_table     # (2 (2H+1), nt) cos(q theta_t) / nt, sin(q theta_t) / nt, q = 0..2H (_galerkin_block)
    cdef double* cq           # (2 (2H+1),) the Fourier coefficients of one block's df samples
    cdef double* dF           # (M, M)
    cdef double* Rv           # (M,)
    cdef double* J            # (M, M + 2)
    # Newton
    cdef double* A            # (M + 2, M + 2)
    cdef double* bv           # (M + 2,)
    cdef object df_cb         # the callback's df samples of the last AFT (callback path)
    # polynomial forces evaluated here (every nonlinearity a Polynomial on one DoF): dense coefficients (m, deg+1)
    cdef bint poly
    cdef public bint flap     # TR9's AveragedFlapSpring, evaluated here (_flap_spring)
    cdef double flap_k2, flap_k3
    cdef double flap_scale[3]
    cdef int deg
    cdef double* pc
    # Q(V) = sum_j V^j Qc[j] evaluated here when the model gives its coefficients and q_n is constant
    cdef bint qpoly
    cdef int nQc, ndQc
    cdef double* Qc           # (nQc, n, n)
    cdef double* dQc          # (ndQc, n, n)
    cdef object qn_const
    cdef object mats  # (V, (Q, dQ, q_n, None)) of the last converged point (qpoly, tr9q)
    # TR9's Q(V) evaluated here (models/tiltrotor.py, _Evaluator._Q_dQ): the 18 radial moments of U = sqrt(r^2 +
    # lambda^2) at the Gauss points, mapped onto the coefficients of a fixed basis of Q and dQ/dV
    cdef public bint tr9q
    cdef int t_ng, t_nk, t_nb
    cdef double t_OR
    cdef double* t_r2         # (ng,) r^2 at the Gauss points
    cdef double* t_rpow       # (ng, 6) w r^j
    cdef double* t_W          # (5 4 nk, 18) the moment map
    cdef double* t_basis      # (2 nk + 2, n n)
    cdef double* t_QdQ0       # (2, n n)
    cdef double* t_c          # (2, 2 nk + 2) the coefficients at one speed
    cdef double* t_u          # (4 nk,)

    def __cinit__(self):
        self.E = self.P = self.Q = self.dQ = self.qn = self.dqn = NULL
        self.nl_rows = self.piv = NULL
        self.Y = self.W = self.dWo = self.dWV = self.B = self.col = self.Bn = self.rhs = NULL
        self.Yo = self.hA = self.hl = self.hz = self.hx = self.hy = NULL
        self.Hs = self.U = self.Uq = self.EU = self.dQh = self.dqnh = self.hw = NULL
        self.hess_k = self.hsw = NULL
        self.t_r2 = self.t_rpow = self.t_W = self.t_basis = self.t_QdQ0 = self.t_c = self.t_u = NULL
        self.x = self.f = self.df = self.cs_table = self.cq = self.dF = self.Rv = self.J = self.A = self.bv = NULL
        self.pc = self.Qc = self.dQc = NULL

    def __dealloc__(self):
        free(self.E); free(self.P); free(self.Q); free(self.dQ); free(self.qn); free(self.dqn)
        free(self.nl_rows); free(self.piv)
        free(self.Y); free(self.W); free(self.dWo); free(self.dWV); free(self.B); free(self.col); free(self.Bn)
        free(self.rhs)
        free(self.Yo); free(self.hA); free(self.hl); free(self.hz); free(self.hx); free(self.hy)
        free(self.Hs); free(self.U); free(self.Uq); free(self.EU); free(self.dQh); free(self.dqnh); free(self.hw)
        free(self.hess_k); free(self.hsw)
        free(self.x); free(self.f); free(self.df); free(self.cs_table); free(self.cq); free(self.dF); free(self.Rv); free(self.J)
        free(self.A); free(self.bv)
        free(self.pc); free(self.Qc); free(self.dQc)
        free(self.t_r2); free(self.t_rpow); free(self.t_W); free(self.t_basis); free(self.t_QdQ0); free(self.t_c)
        free(self.t_u)

    def __init__(self, problem, bint lapack=False):
        self._sc, self._rf, self._nd = _Held1(), _Held1(), _Held1()
        self._jf, self._vals = _Held2(), _Held2()
        self.problem = problem
        self.use_lapack = lapack
        sys_ = problem.system
        self.fdf = sys_.f_and_df_nl
        cdef int n = problem.n, m = problem.m, H = problem.harmonics, j
        self.n, self.m, self.H = n, m, H
        self.R = 2 * H + 1
        self.M = m * self.R
        E = np.ascontiguousarray(problem.basis.E, dtype=float)
        P = np.ascontiguousarray(problem.basis.P, dtype=float)
        self.nt = E.shape[0]
        cdef int nt = self.nt, R = self.R, M = self.M, K = H + 1, nb = n + m
        self.E = _dalloc(nt * R)
        self.P = _dalloc(R * nt)
        _dcopy(E, self.E)
        _dcopy(P, self.P)
        self.nl_rows = <int*> malloc(m * sizeof(int))
        self.piv = <int*> malloc(max(nb, M + 2) * sizeof(int))
        if self.nl_rows == NULL or self.piv == NULL:
            raise MemoryError()
        for j, r in enumerate(sys_.nl_state_index):
            self.nl_rows[j] = int(r)
        self.Q, self.dQ = _dalloc(n * n), _dalloc(n * n)
        self.qn, self.dqn = _dalloc(n * m), _dalloc(n * m)
        self.Y, self.W = _zalloc(K * n * m), _zalloc(K * m * m)
        self.Yo = _zalloc(K * n * m)
        self.use_hess = n >= HESSENBERG_MIN
        self.hess_k = <int*> malloc(K * sizeof(int))
        self.hsw = <int*> malloc(n * sizeof(int))
        if self.hess_k == NULL or self.hsw == NULL:
            raise MemoryError()
        for j in range(K):
            self.hess_k[j] = 0
        self.Hs, self.U, self.dQh = _dalloc(n * n), _dalloc(n * n), _dalloc(n * n)
        self.Uq, self.EU, self.dqnh, self.hw = _dalloc(n * m), _dalloc(m * n), _dalloc(n * m), _dalloc(n)
        self.hA, self.hl, self.hz, self.hx = _zalloc(n * n), _zalloc(n), _zalloc(n * m), _zalloc(n * m)
        self.hy = _zalloc(n * m)
        self.dWo, self.dWV = _zalloc(K * m * m), _zalloc(K * m * m)
        self.B, self.col, self.Bn, self.rhs = _zalloc(nb * nb), _zalloc(nb), _zalloc(m * n), _zalloc(n * m)
        self.x, self.f, self.df = _dalloc(m * nt), _dalloc(m * nt), _dalloc(m * m * nt)
        theta = 2.0 * np.pi * np.arange(nt) / nt
        if not np.allclose(E[:, 1:2], np.cos(theta)[:, None], atol=1e-12):  # the tables below assume the uniform grid
            raise ValueError("the compiled corrector needs the uniform time grid of fourier_basis")
        qs = np.arange(2 * H + 1)[:, None]
        self.cs_table, self.cq = _dalloc(2 * (2 * H + 1) * nt), _dalloc(2 * (2 * H + 1))
        _dcopy(np.concatenate([np.cos(qs * theta), np.sin(qs * theta)]) / nt, self.cs_table)
        self.dF, self.Rv, self.J = _dalloc(M * M), _dalloc(M), _dalloc(M * (M + 2))
        self.A, self.bv = _dalloc((M + 2) * (M + 2)), _dalloc(M + 2)
        self.q_valid = False
        from ..models.nonlinearity import Polynomial

        nls = list(sys_.nonlinearities)
        self.poly = bool(nls) and all(type(nl) is Polynomial for nl in nls)
        from ..models.tiltrotor import AveragedFlapSpring

        # TR9's averaged flap spring (one nonlinearity on the three multiblade flap DoFs, in order): its force and
        # Jacobian at the samples in C (_flap_spring) instead of the Python callback (numpy on 3 x nt arrays: 0.1 ms a
        # residual here, a tenth of the corrector's time on TR9)
        self.flap = (not self.poly and m == 3 and len(nls) == 1 and type(nls[0]) is AveragedFlapSpring
                     and bool(sys_._single_nonlinearity))
        if self.flap:
            self.flap_k2, self.flap_k3 = float(nls[0].Kb2), float(nls[0].Kb3)
            for j in range(3):
                self.flap_scale[j] = float(nls[0].row_scale[j])
        if self.poly:
            deg = max(nl.degree for nl in nls)
            pc = np.zeros((m, deg + 1))
            nd = list(sys_.nonlinear_dofs)
            for nl in nls:
                c = nl._dense_coefficients
                pc[nd.index(nl.dof), : len(c)] += c
            self.deg = deg
            self.pc = _dalloc(m * (deg + 1))
            _dcopy(pc, self.pc)
        Qc = getattr(problem, "_Qc", None)
        self.qpoly = Qc is not None and problem._qn_const
        if self.qpoly:
            Qc = np.ascontiguousarray(Qc, dtype=float)
            dQc = np.ascontiguousarray(problem._dQc, dtype=float)
            self.nQc, self.ndQc = Qc.shape[0], dQc.shape[0]
            self.Qc, self.dQc = _dalloc(Qc.size), _dalloc(dQc.size)
            _dcopy(Qc, self.Qc)
            _dcopy(dQc, self.dQc)
        from ..models.tiltrotor import TR9System

        ev = getattr(sys_, "evaluator", None)
        # (_tr9_matrices assumes _Evaluator's layout: 18 moments of 3 kinds and 6 powers, 5 powers of lambda)
        self.tr9q = (not self.qpoly and type(sys_) is TR9System and ev is not None and problem._qn_const
                     and ev._Qbasis.shape[1] == n * n and ev._rpow.shape[1] == 6
                     and ev._W.shape == (20 * ev._nk, 18) and ev._Qbasis.shape[0] == 2 * ev._nk + 2)
        if self.tr9q:
            self.t_ng, self.t_nk, self.t_OR = ev._r2.size, ev._nk, ev._OR
            self.t_nb = ev._Qbasis.shape[0]
            self.t_r2, self.t_rpow, self.t_W = _dalloc(self.t_ng), _dalloc(6 * self.t_ng), _dalloc(ev._W.size)
            self.t_basis, self.t_QdQ0 = _dalloc(ev._Qbasis.size), _dalloc(2 * n * n)
            self.t_c, self.t_u = _dalloc(2 * self.t_nb), _dalloc(4 * self.t_nk)
            _dcopy(np.ascontiguousarray(ev._r2, dtype=float), self.t_r2)
            _dcopy(np.ascontiguousarray(ev._rpow, dtype=float), self.t_rpow)
            _dcopy(np.ascontiguousarray(ev._W, dtype=float), self.t_W)
            _dcopy(np.ascontiguousarray(ev._Qbasis, dtype=float), self.t_basis)
            _dcopy(np.ascontiguousarray(ev._QdQ0, dtype=float), self.t_QdQ0)
        if self.qpoly or self.tr9q:  # Q(V) evaluated here: q_n is constant
            self.qn_const = np.ascontiguousarray(sys_.q_n_const, dtype=float)
            _dcopy(self.qn_const, self.qn)
            self.has_dqn = False
        self.mats = None

    cdef void _tr9_matrices(self, double V) noexcept nogil:
        """TR9's ``Q(V)`` and ``dQ/dV`` into the buffers: the arithmetic of ``_Evaluator._Q_dQ`` (models/tiltrotor.py)
        in loops, without its dozen numpy calls (58 us a speed here against about 4 us)."""
        cdef int ng = self.t_ng, nk = self.t_nk, nb = self.t_nb, nn = self.n * self.n, g, j, p, q, b, i
        cdef double lam = V / self.t_OR, u, iu, iu3, w, acc, x, lp, c0, c1
        cdef double mom[18]
        cdef double* row
        for j in range(18):
            mom[j] = 0.0
        for g in range(ng):
            u = sqrt(self.t_r2[g] + lam * lam)
            iu = 1.0 / u
            iu3 = iu * iu * iu
            for j in range(6):
                w = self.t_rpow[g * 6 + j]
                mom[j] += u * w
                mom[6 + j] += iu * w
                mom[12 + j] += iu3 * w
        for q in range(4 * nk):
            acc = 0.0
            lp = 1.0
            for p in range(5):
                row = &self.t_W[(p * 4 * nk + q) * 18]
                x = 0.0
                for j in range(18):
                    x += row[j] * mom[j]
                acc += lp * x
                lp *= lam
            self.t_u[q] = acc
        for q in range(2 * nk):
            self.t_c[q] = self.t_u[q]
            self.t_c[nb + q] = self.t_u[2 * nk + q]
        self.t_c[2 * nk] = V
        self.t_c[2 * nk + 1] = V * V
        self.t_c[nb + 2 * nk] = 1.0
        self.t_c[nb + 2 * nk + 1] = 2.0 * V
        for i in range(nn):
            self.Q[i] = self.t_QdQ0[i]
            self.dQ[i] = self.t_QdQ0[nn + i]
        for b in range(nb):
            c0 = self.t_c[b]
            c1 = self.t_c[nb + b]
            row = &self.t_basis[b * nn]
            for i in range(nn):
                self.Q[i] += c0 * row[i]
                self.dQ[i] += c1 * row[i]

    cdef int _matrices(self, double V) except -1:
        """Q(V), dQ/dV, q_n, dq_n/dV into the buffers (HBMProblem.matrices; from the coefficients of Q(V) when the
        model gives them, else from the model's own function)."""
        if self.q_valid and self.qV == V:
            return 0
        cdef int n = self.n, i, q
        cdef double pw = 1.0
        if self.qpoly:
            for i in range(n * n):
                self.Q[i] = 0.0
                self.dQ[i] = 0.0
            for q in range(self.nQc):
                for i in range(n * n):
                    self.Q[i] += self.Qc[q * n * n + i] * pw
                    if q < self.ndQc:
                        self.dQ[i] += self.dQc[q * n * n + i] * pw
                pw *= V
            self.q_arrays = None
        elif self.tr9q:
            self._tr9_matrices(V)
            self.q_arrays = None
        else:
            Qa, dQa, qna, dqna = self.problem.matrices(V)
            _dcopy(np.ascontiguousarray(Qa, dtype=float), self.Q)
            _dcopy(np.ascontiguousarray(dQa, dtype=float), self.dQ)
            _dcopy(np.ascontiguousarray(qna, dtype=float), self.qn)
            self.has_dqn = dqna is not None
            if self.has_dqn:
                _dcopy(np.ascontiguousarray(dqna, dtype=float), self.dqn)
            self.q_arrays = (Qa, dQa, qna, dqna)
        self.qV = V
        self.q_valid = True
        if self.use_hess:
            self._hessenberg()
        return 0

    cdef void _hessenberg(self) noexcept nogil:
        """``Q = U Hs U^T`` by Householder reflections (Golub & Van Loan, Algorithm 7.4.2), and the condensation's
        pieces in its basis: ``U^T q_n``, ``E_v U``, ``U^T dQ/dV U``, ``U^T dq_n/dV``.  About 14/3 n^3 operations a
        speed, against 2/3 (n + m)^3 a harmonic for the bordered LUs."""
        cdef int n = self.n, m = self.m, i, j, k, q
        cdef double* A = self.Hs
        cdef double* U = self.U
        cdef double* v = self.hw
        cdef double nrm, alpha, dot, beta
        for i in range(n * n):
            A[i] = self.Q[i]
            U[i] = 0.0
        for i in range(n):
            U[i * n + i] = 1.0
        for k in range(n - 2):
            nrm = 0.0
            for i in range(k + 1, n):
                nrm += A[i * n + k] * A[i * n + k]
            nrm = sqrt(nrm)
            if nrm == 0.0:
                continue
            alpha = -nrm if A[(k + 1) * n + k] >= 0.0 else nrm
            for i in range(k + 1, n):
                v[i] = A[i * n + k]
            v[k + 1] -= alpha
            beta = 0.0
            for i in range(k + 1, n):
                beta += v[i] * v[i]
            if beta == 0.0:
                continue
            beta = 2.0 / beta
            # A <- P A P with P = I - beta v v^T (v zero above k + 1)
            for j in range(k, n):
                dot = 0.0
                for i in range(k + 1, n):
                    dot += v[i] * A[i * n + j]
                dot *= beta
                for i in range(k + 1, n):
                    A[i * n + j] -= dot * v[i]
            for i in range(n):  # A <- A P and U <- U P, row by row
                _reflect_row(&A[i * n], v, k + 1, n, beta)
                _reflect_row(&U[i * n], v, k + 1, n, beta)
            for i in range(k + 2, n):
                A[i * n + k] = 0.0
        self.hscale = 0.0
        for i in range(n):
            dot = 0.0
            for j in range(n):
                dot += fabs(A[i * n + j])
            if dot > self.hscale:
                self.hscale = dot
        if self.hscale == 0.0:
            self.hscale = 1.0
        for i in range(n):
            for j in range(m):
                dot = 0.0
                beta = 0.0
                for q in range(n):
                    dot += U[q * n + i] * self.qn[q * m + j]
                    if self.has_dqn:
                        beta += U[q * n + i] * self.dqn[q * m + j]
                self.Uq[i * m + j] = dot
                self.dqnh[i * m + j] = beta
        for j in range(m):
            for i in range(n):
                self.EU[j * n + i] = U[self.nl_rows[j] * n + i]
        # U^T dQ U, through hA's memory as a real (n, n) work array (dQ U)
        cdef double* T = <double*> self.hA
        for i in range(n):
            for j in range(n):
                dot = 0.0
                for q in range(n):
                    dot += self.dQ[i * n + q] * U[q * n + j]
                T[i * n + j] = dot
        for i in range(n):
            for j in range(n):
                dot = 0.0
                for q in range(n):
                    dot += U[q * n + i] * T[q * n + j]
                self.dQh[i * n + j] = dot

    cdef int _condense_hessenberg(self, int k, double omega) noexcept nogil:
        """Harmonic k's ``W_k``, ``Y_k`` (in the Hessenberg basis), dW/domega and dW/dV through ``A_k = i k omega I -
        Q = U (i k omega I - Hs) U^T`` (the Schur complement of the bordered matrix on ``A_k``, as
        HBMProblem._condense_hessenberg): ``R_k = E_v A_k^-1 q_n``, ``W_k = R_k^-1``, ``Y_k = A_k^-1 q_n W_k``,
        ``B_k^-1[n:, :n] = -W_k E_v A_k^-1``.  The shifted Hessenberg matrix has one subdiagonal, so its LU (partial
        pivoting between neighbouring rows, ``|Re| + |Im|`` pivots) and its two solves cost O(n^2).  Returns 1 (the
        caller then factorises the bordered matrix) at a zero pivot, or when ``|A_k^-1 U^T q_n|`` exceeds
        HESSENBERG_COND times ``|U^T q_n| / |Hs|``: a nearly singular shift (at k = 1 next to the Hopf point, where
        ``i omega`` is almost an eigenvalue of Q; at k = 0 with a structural zero), where the bordered form stays
        regular and this one would lose digits.  Work arrays hold one right-hand side per row (``z[a n + i]``)."""
        cdef int n = self.n, m = self.m, i, j, q, a
        cdef double complex* A = self.hA
        cdef double complex* L = self.hl
        cdef int* sw = self.hsw
        cdef double complex* z = self.hz      # (m, n): (s I - Hs)^-1 U^T q_n, then Y_h^T
        cdef double complex* x = self.hx      # (m, n): (s I - Hs)^-T (E_v U)^T
        cdef double complex* Bnh = self.Bn    # (m, n)
        cdef double complex* rhs = self.rhs   # (m, n)
        cdef double complex* yt               # (m, n) Y_h^T
        cdef double complex t, l, acc, prod, xi
        cdef double complex s = 1j * (k * omega)
        cdef double zmax = 0.0, qmax = 0.0, d, ar, ai
        cdef double complex Rk[MAXM * MAXM]
        cdef double complex Wl[MAXM * MAXM]
        cdef double complex Wk[MAXM * MAXM]
        cdef int piv[MAXM]
        cdef double* Hs = self.Hs
        cdef double* zd
        cdef double* yd
        if m > MAXM:
            return 1
        yt = self.hy
        for i in range(n):
            for j in range(n):
                A[i * n + j] = 0.0
            for j in range(i - 1 if i > 0 else 0, n):
                A[i * n + j] = -Hs[i * n + j]
            A[i * n + i] += s
        # LU: at column j only rows j and j + 1 are nonzero below the diagonal
        for j in range(n):
            if j + 1 < n and cabs1(A[(j + 1) * n + j]) > cabs1(A[j * n + j]):
                sw[j] = 1
                for q in range(j, n):
                    t = A[j * n + q]
                    A[j * n + q] = A[(j + 1) * n + q]
                    A[(j + 1) * n + q] = t
            else:
                sw[j] = 0
            if A[j * n + j] == 0:
                return 1
            if j + 1 < n:
                l = A[(j + 1) * n + j] / A[j * n + j]
                L[j] = l
                if l != 0:
                    for q in range(j + 1, n):
                        A[(j + 1) * n + q] -= l * A[j * n + q]
        # z = (s I - Hs)^-1 U^T q_n: the eliminations, then the back substitution (rows of A contiguous)
        for a in range(m):
            for i in range(n):
                z[a * n + i] = self.Uq[i * m + a]
                if fabs(self.Uq[i * m + a]) > qmax:
                    qmax = fabs(self.Uq[i * m + a])
            for j in range(n - 1):
                if sw[j]:
                    t = z[a * n + j]
                    z[a * n + j] = z[a * n + j + 1]
                    z[a * n + j + 1] = t
                z[a * n + j + 1] -= L[j] * z[a * n + j]
            for i in range(n - 1, -1, -1):
                t = z[a * n + i]
                for q in range(i + 1, n):
                    t -= A[i * n + q] * z[a * n + q]
                t = t / A[i * n + i]
                z[a * n + i] = t
                if cabs1(t) > zmax:
                    zmax = cabs1(t)
        if not isfinite(zmax) or zmax * self.hscale > HESSENBERG_COND * (qmax if qmax > 0 else 1.0):
            return 1
        # x = (s I - Hs)^-T (E_v U)^T: U_f^T y = e column-oriented (rows of A contiguous), then the eliminations
        # transposed in reverse order
        for a in range(m):
            for i in range(n):
                x[a * n + i] = self.EU[a * n + i]
            for i in range(n):
                xi = x[a * n + i] / A[i * n + i]
                x[a * n + i] = xi
                for q in range(i + 1, n):
                    x[a * n + q] -= A[i * n + q] * xi
            for j in range(n - 2, -1, -1):
                x[a * n + j] -= L[j] * x[a * n + j + 1]
                if sw[j]:
                    t = x[a * n + j]
                    x[a * n + j] = x[a * n + j + 1]
                    x[a * n + j + 1] = t
        # R_k = E_v U z (real times complex), W_k = R_k^-1
        for i in range(m):
            for j in range(m):
                zd = <double*> &z[j * n]
                ar = 0.0
                ai = 0.0
                for q in range(n):
                    d = self.EU[i * n + q]
                    ar += d * zd[2 * q]
                    ai += d * zd[2 * q + 1]
                Rk[i * m + j] = ar + 1j * ai
        if lu_complex(Rk, m, piv):
            return 1
        for j in range(m):
            for i in range(m):
                Wl[i] = 1.0 if i == j else 0.0
            lu_solve_complex(Rk, m, piv, Wl)
            for i in range(m):
                Wk[i * m + j] = Wl[i]
                self.W[(k * m + i) * m + j] = Wl[i]
        # Y_h^T (m, n) = (z^T W)^T, Bn_h = -W x
        for j in range(m):
            for q in range(n):
                acc = 0
                for a in range(m):
                    acc += z[a * n + q] * Wk[a * m + j]
                yt[j * n + q] = acc
                self.Y[(k * n + q) * m + j] = acc
        for i in range(m):
            for q in range(n):
                acc = 0
                for a in range(m):
                    acc += Wk[i * m + a] * x[a * n + q]
                Bnh[i * n + q] = -acc
        # dW/domega = -i k Bn_h Y_h ; dW/dV = Bn_h (dQ_h Y_h + dq_n,h W)  (dQ_h real: two real dot products)
        for j in range(m):
            yd = <double*> &yt[j * n]
            for i in range(n):
                ar = 0.0
                ai = 0.0
                for q in range(n):
                    d = self.dQh[i * n + q]
                    ar += d * yd[2 * q]
                    ai += d * yd[2 * q + 1]
                acc = ar + 1j * ai
                if self.has_dqn:
                    for q in range(m):
                        acc += self.dqnh[i * m + q] * Wk[q * m + j]
                rhs[j * n + i] = acc
        for i in range(m):
            for j in range(m):
                acc = 0
                prod = 0
                for q in range(n):
                    acc += Bnh[i * n + q] * yt[j * n + q]
                    prod += Bnh[i * n + q] * rhs[j * n + q]
                self.dWo[(k * m + i) * m + j] = (-1j * k) * acc
                self.dWV[(k * m + i) * m + j] = prod
        return 0

    cdef void _flap_spring(self) noexcept nogil:
        """``f`` (3, nt) and ``df`` (3, 3, nt) of flutterlab.models.tiltrotor.AveragedFlapSpring at the samples ``x``
        (its _terms, _force and _jacobian: the same formulas, term by term)."""
        cdef int nt = self.nt, t, i, j
        cdef double c, s_, b, s2, b2, P, f0, dP_ds2, dP_db, df0_ds2, df0_db, sc
        cdef double k2 = self.flap_k2, k3 = self.flap_k3
        cdef double J[3][3]
        for t in range(nt):
            c = self.x[t]
            s_ = self.x[nt + t]
            b = self.x[2 * nt + t]
            s2 = c * c + s_ * s_
            b2 = b * b
            P = k2 * (3.0 * b2 + 0.75 * s2) + k3 * (5.0 * b2 * b2 + 7.5 * b2 * s2 + 0.625 * s2 * s2)
            f0 = k2 * (b2 * b + 1.5 * b * s2) + k3 * (b2 * b2 * b + 5.0 * b2 * b * s2 + 1.875 * b * s2 * s2)
            self.f[t] = self.flap_scale[0] * (c * P)
            self.f[nt + t] = self.flap_scale[1] * (s_ * P)
            self.f[2 * nt + t] = self.flap_scale[2] * f0
            dP_ds2 = 0.75 * k2 + k3 * (7.5 * b2 + 1.25 * s2)
            dP_db = k2 * 6.0 * b + k3 * (20.0 * b2 * b + 15.0 * b * s2)
            df0_ds2 = 1.5 * k2 * b + k3 * (5.0 * b2 * b + 3.75 * b * s2)
            df0_db = k2 * (3.0 * b2 + 1.5 * s2) + k3 * (5.0 * b2 * b2 + 15.0 * b2 * s2 + 1.875 * s2 * s2)
            J[0][0] = P + 2.0 * c * c * dP_ds2
            J[0][1] = 2.0 * c * s_ * dP_ds2
            J[0][2] = c * dP_db
            J[1][0] = J[0][1]
            J[1][1] = P + 2.0 * s_ * s_ * dP_ds2
            J[1][2] = s_ * dP_db
            J[2][0] = 2.0 * c * df0_ds2
            J[2][1] = 2.0 * s_ * df0_ds2
            J[2][2] = df0_db
            for i in range(3):
                sc = self.flap_scale[i]
                for j in range(3):
                    self.df[(i * 3 + j) * nt + t] = sc * J[i][j]

    cdef void _state_Y(self) noexcept nogil:
        """``Yo``: Y in the model's state basis (``U Y_k`` at the harmonics condensed through the Hessenberg form)."""
        cdef int n = self.n, m = self.m, K = self.H + 1, k, i, j, q
        cdef double complex acc
        for k in range(K):
            for i in range(n):
                for j in range(m):
                    if self.hess_k[k]:
                        acc = 0
                        for q in range(n):
                            acc += self.U[i * n + q] * self.Y[(k * n + q) * m + j]
                        self.Yo[(k * n + i) * m + j] = acc
                    else:
                        self.Yo[(k * n + i) * m + j] = self.Y[(k * n + i) * m + j]

    def hessenberg_harmonics(self):
        """The harmonics the last residual condensed through Q's Hessenberg form (the others by the bordered LU)."""
        return [k for k in range(self.H + 1) if self.use_hess and self.hess_k[k]]

    def last_matrices(self):
        """``(V, (Q, dQ/dV, q_n, None))`` of the last converged point when Q(V) is evaluated here (HBMProblem's cache
        takes them), else None."""
        return self.mats

    cdef int _residual(self, const double* z) except -1:
        """Residual ``Rv`` (M,) and Jacobian ``J`` (M, M+2) at ``z`` into the buffers; also Y, W, dW/domega, dW/dV,
        the AFT Jacobian ``dF`` and the force derivative samples ``df``."""
        cdef int n = self.n, m = self.m, H = self.H, R = self.R, M = self.M, nt = self.nt
        cdef int nb = n + m, W2 = M + 2
        cdef double omega = z[M], V = z[M + 1]
        cdef int i, j, k, c, r, t, q, info, p
        cdef double complex acc, ahat, prod
        cdef double sx, fv, dv, xv, s
        self.residual_evaluations += 1
        self._matrices(V)
        cdef double* Q = self.Q
        cdef double* dQ = self.dQ
        cdef double* qn = self.qn
        cdef double* dqn = self.dqn
        cdef double complex* B = self.B
        cdef double complex* col = self.col
        cdef double complex* Bn = self.Bn
        cdef double complex* rhs = self.rhs
        cdef double complex* Y = self.Y
        cdef double complex* Wk = self.W
        cdef double complex* dWo = self.dWo
        cdef double complex* dWV = self.dWV
        # ---- the bordered condensation of every harmonic: B_k = [[i k omega I - Q, -q_n], [E_v, 0]]
        for k in range(H + 1):
            if self.use_hess and self._condense_hessenberg(k, omega) == 0:
                self.hess_k[k] = 1
                continue
            self.hess_k[k] = 0
            for i in range(nb * nb):
                B[i] = 0
            for i in range(n):
                for j in range(n):
                    B[i * nb + j] = -Q[i * n + j]
                B[i * nb + i] += 1j * (k * omega)
                for j in range(m):
                    B[i * nb + n + j] = -qn[i * m + j]
            for j in range(m):
                B[(n + j) * nb + self.nl_rows[j]] = 1.0
            info = lu_complex(B, nb, self.piv)
            if info != 0:
                raise np.linalg.LinAlgError("Singular matrix")
            for j in range(m):  # the last m columns of B_k^-1: [Y_k; W_k]
                for i in range(nb):
                    col[i] = 0
                col[n + j] = 1.0
                lu_solve_complex(B, nb, self.piv, col)
                for i in range(n):
                    Y[(k * n + i) * m + j] = col[i]
                for i in range(m):
                    Wk[(k * m + i) * m + j] = col[n + i]
            for j in range(m):  # the last m rows of B_k^-1 (first n columns): B_k^T x = e_(n+j)
                for i in range(nb):
                    col[i] = 0
                col[n + j] = 1.0
                lu_solve_complex_t(B, nb, self.piv, col)
                for i in range(n):
                    Bn[j * n + i] = col[i]
            # dW/domega = -i k Bn Y ; dW/dV = Bn (Q' Y + q_n' W)
            for i in range(n):
                for j in range(m):
                    acc = 0
                    for q in range(n):
                        acc += dQ[i * n + q] * Y[(k * n + q) * m + j]
                    if self.has_dqn:
                        for q in range(m):
                            acc += dqn[i * m + q] * Wk[(k * m + q) * m + j]
                    rhs[i * m + j] = acc
            for i in range(m):
                for j in range(m):
                    acc = 0
                    prod = 0
                    for q in range(n):
                        acc += Bn[i * n + q] * Y[(k * n + q) * m + j]
                        prod += Bn[i * n + q] * rhs[q * m + j]
                    dWo[(k * m + i) * m + j] = (-1j * k) * acc
                    dWV[(k * m + i) * m + j] = prod

        # ---- the AFT: x_n(t) = E a, f and df/dx at the samples, F = P f, dF = P diag(df) E
        cdef double* E = self.E
        cdef double* P = self.P
        cdef double* x = self.x
        cdef double* f = self.f
        cdef double* df = self.df
        for j in range(m):
            for t in range(nt):
                sx = 0.0
                for r in range(R):
                    sx += E[t * R + r] * z[r * m + j]
                x[j * nt + t] = sx
        cdef int deg = self.deg
        if self.flap:
            self._flap_spring()
        elif self.poly:  # Horner on each DoF's dense coefficients (Polynomial.force and .jacobian)
            for i in range(m * m * nt):
                df[i] = 0.0
            for j in range(m):
                for t in range(nt):
                    xv = x[j * nt + t]
                    fv = self.pc[j * (deg + 1) + deg]
                    dv = deg * self.pc[j * (deg + 1) + deg] if deg >= 1 else 0.0
                    for p in range(deg - 1, -1, -1):
                        fv = fv * xv + self.pc[j * (deg + 1) + p]
                        if p >= 1:
                            dv = dv * xv + p * self.pc[j * (deg + 1) + p]
                    f[j * nt + t] = fv
                    df[(j * m + j) * nt + t] = dv
        else:
            x_ = np.empty((m, nt))
            _dcopy_out(x, x_)
            f_, df_ = self.fdf(x_)
            _dcopy(np.ascontiguousarray(f_, dtype=float), f)
            _dcopy(np.ascontiguousarray(df_, dtype=float), df)
            self.df_cb = df_
        # dF = P diag(df_ij) E block by block, from the discrete Fourier coefficients C_q, S_q (q = 0..2H) of the samples
        # of df_ij (_galerkin_block): the same sums as the matrix product, in 2 (2H+1) nt + (2H+1)^2 operations against
        # (2H+1)^2 nt; a block whose samples are all zero (the uncoupled DoFs of a diagonal force) is zero
        cdef double* dF = self.dF
        cdef bint nonzero
        for i in range(m):
            for j in range(m):
                nonzero = False
                for t in range(nt):
                    if df[(i * m + j) * nt + t] != 0.0:
                        nonzero = True
                        break
                if nonzero:
                    _galerkin_block(&df[(i * m + j) * nt], self.cs_table, nt, H, self.cq, dF, M, m, i, j)
                else:
                    for r in range(R):
                        for c in range(R):
                            dF[(r * m + i) * M + c * m + j] = 0.0

        # ---- residual R = W ahat - F and Jacobian [W - dF, dW/domega ahat, dW/dV ahat] in real form
        cdef double* Rv = self.Rv
        cdef double* J = self.J
        for i in range(M):
            for c in range(M):
                J[i * W2 + c] = -dF[i * M + c]
        cdef double complex dwv
        for k in range(H + 1):
            for i in range(m):
                acc = 0  # W_k ahat_k, dW_k/domega ahat_k, dW_k/dV ahat_k
                prod = 0
                dwv = 0
                for j in range(m):
                    ahat = _ahat(z, k, j, m)
                    acc += Wk[(k * m + i) * m + j] * ahat
                    prod += dWo[(k * m + i) * m + j] * ahat
                    dwv += dWV[(k * m + i) * m + j] * ahat
                if k == 0:
                    Rv[i] = acc.real - _project(P, f, 0, i, nt)
                    J[i * W2 + M] = prod.real
                    J[i * W2 + M + 1] = dwv.real
                else:
                    r = (2 * k - 1) * m + i
                    Rv[r] = acc.real - _project(P, f, 2 * k - 1, i, nt)
                    Rv[r + m] = -acc.imag - _project(P, f, 2 * k, i, nt)
                    J[r * W2 + M] = prod.real
                    J[(r + m) * W2 + M] = -prod.imag
                    J[r * W2 + M + 1] = dwv.real
                    J[(r + m) * W2 + M + 1] = -dwv.imag
                # the real operator of W_k: [[Wr, Wi], [-Wi, Wr]] on [c_k; s_k]
                for j in range(m):
                    acc = Wk[(k * m + i) * m + j]
                    if k == 0:
                        J[i * W2 + j] += acc.real
                    else:
                        r = (2 * k - 1) * m
                        J[(r + i) * W2 + r + j] += acc.real
                        J[(r + i) * W2 + r + m + j] += acc.imag
                        J[(r + m + i) * W2 + r + j] -= acc.imag
                        J[(r + m + i) * W2 + r + m + j] += acc.real
        return 0

    cdef tuple _arrays(self):
        """Numpy copies of the last residual's J, dF, Y, W, dW/domega, dW/dV and R."""
        cdef int n = self.n, m = self.m, K = self.H + 1, M = self.M
        J_ = np.empty((M, M + 2))
        dF_ = np.empty((M, M))
        R_ = np.empty(M)
        Y_ = np.empty((K, n, m), dtype=complex)
        W_ = np.empty((K, m, m), dtype=complex)
        dWo_ = np.empty((K, m, m), dtype=complex)
        dWV_ = np.empty((K, m, m), dtype=complex)
        _dcopy_out(self.J, J_)
        _dcopy_out(self.dF, dF_)
        _dcopy_out(self.Rv, R_)
        self._state_Y()
        _zcopy_out(self.Yo, Y_)
        _zcopy_out(self.W, W_)
        _zcopy_out(self.dWo, dWo_)
        _zcopy_out(self.dWV, dWV_)
        return R_, J_, dF_, Y_, W_, dWo_, dWV_

    def residual(self, z):
        """``(R, J, (Y, W, dW/domega, dW/dV), dF)`` at ``z = [a.ravel(), omega, V]`` (HBMProblem.residual with its
        Jacobian; the orbits at a fixed speed of continuation/resolution.py, the symmetric snap, the tests)."""
        zz = np.ascontiguousarray(z, dtype=float)
        cdef const double[::1] zv = zz
        self._residual(&zv[0])
        R_, J_, dF_, Y_, W_, dWo_, dWV_ = self._arrays()
        return R_, J_, (Y_, W_, dWo_, dWV_), dF_

    def newton(self, z0, rows, zeta_prev, offset, sc, jfac, rfac, double tol, int max_iter):
        """Newton on ``[R(z); rows (z/sc - zeta_prev) - offset] = 0`` in scaled variables, as
        :meth:`Continuation._newton` (the same tests of convergence and divergence, the same messages).

        Returns ``(z, iterations, J, dF, (Y, W, dW/domega, dW/dV), df_samples, states)`` at the converged point
        (``states``: the full-state coefficients, see :meth:`_result`)."""
        return self._newton_c(np.array(z0, dtype=float), np.ascontiguousarray(rows, dtype=float),
                              np.ascontiguousarray(zeta_prev, dtype=float), np.ascontiguousarray(offset, dtype=float),
                              np.ascontiguousarray(sc, dtype=float), np.ascontiguousarray(jfac, dtype=float),
                              np.ascontiguousarray(rfac, dtype=float), tol, max_iter)

    cdef _newton_c(self, z_, const double[:, ::1] rw, const double[::1] zp, const double[::1] off,
                   const double[::1] scv, const double[:, ::1] jf, const double[::1] rf, double tol, int max_iter):
        """:meth:`newton` on typed arguments (``z_`` a new float64 array, changed in place and returned): what
        :meth:`correct` calls, without converting its arrays again."""
        cdef int M = self.M, N2 = self.M + 2
        cdef int i, j, it, info
        cdef double nrm, prev_norm = math.inf, bmax, s, tot
        cdef double[::1] zv = z_
        cdef double* z = &zv[0]
        cdef double* A = self.A
        cdef double* b = self.bv
        cdef double* J = self.J
        cdef double* Rv = self.Rv
        for it in range(1, max_iter + 1):
            self._residual(z)
            tot = 0.0
            for i in range(M):
                tot += Rv[i]
            if not isfinite(tot):
                raise ConvergenceError("non-finite residual in Newton corrector")
            tot = 0.0
            for i in range(M):
                for j in range(N2):
                    A[i * N2 + j] = J[i * N2 + j] * jf[i, j]
                    tot += A[i * N2 + j]
                b[i] = -(Rv[i] * rf[i])
            for i in range(2):
                s = 0.0
                for j in range(N2):
                    A[(M + i) * N2 + j] = rw[i, j]
                    tot += rw[i, j]
                    s += rw[i, j] * (z[j] / scv[j] - zp[j])
                b[M + i] = -(s - off[i])
            bmax = 0.0
            for i in range(N2):
                bmax = nanmax(bmax, fabs(b[i]))
            if it > 1 and bmax < 0.1 * tol:
                return self._result(z_, it - 1)
            if not isfinite(tot):
                raise ConvergenceError("singular Newton matrix: non-finite entries")
            info = solve_real_lapack(A, N2, b, self.piv, self.use_lapack)
            self.newton_solves += 1
            if info != 0:
                raise ConvergenceError("singular Newton matrix")
            nrm = 0.0
            for i in range(N2):
                nrm = nanmax(nrm, fabs(b[i]))
            if it > 1 and nrm < tol:
                return self._result(z_, it - 1)
            for i in range(N2):
                z[i] = z[i] + b[i] * scv[i]
            if not isfinite(nrm) or (it > 2 and nrm > 2 * prev_norm) or z[M] <= 0:
                raise ConvergenceError(f"Newton diverged (step norm {nrm:.3g} after {it} iterations)")
            prev_norm = nrm
            if nrm < tol:
                self._residual(z)
                return self._result(z_, it)
        raise ConvergenceError(f"Newton did not converge in {max_iter} iterations (last step {prev_norm:.3g})")

    def correct(self, prev_z, t_dir, double sigma, nodes, values, sc, jfac, rfac, double tol, int max_iter):
        """The corrector step of :meth:`Continuation._correct` along the branch: the predictor (the Lagrange
        polynomial in arclength through ``nodes`` (4,) and ``values`` (4, M+2), when given and within a tenth of the
        step of the tangent, else the tangent), the phase condition against ``prev_z`` and the arclength ``sigma``
        from it, Newton (from the tangent predictor if it fails from the polynomial one) and the new unit tangent.

        Returns ``(z, iterations, J, dF, (Y, W, dW/domega, dW/dV), df_samples, states, t)``; raises
        ConvergenceError."""
        cdef int M = self.M, N2 = self.M + 2, H = self.H, m = self.m, i, j, k, q, nn
        cdef const double[::1] zp = view_d1(prev_z)
        cdef const double[::1] td = view_d1(t_dir)
        cdef const double[::1] scv = self._sc.of(sc)
        cdef const double[:, ::1] jf = self._jf.of(jfac)
        cdef const double[::1] rf = self._rf.of(rfac)
        if not self._work_ready:
            self._work_ready = True
            self._zeta_w = np.empty(N2)
            self._rows_w = np.empty((2, N2))
            self._off_w = np.empty(2)
        z_tan_ = np.empty(N2)
        cdef double[::1] zeta_prev = self._zeta_w, z_tan = z_tan_
        for i in range(N2):
            zeta_prev[i] = zp[i] / scv[i]
            z_tan[i] = (zeta_prev[i] + sigma * td[i]) * scv[i]
        z_pred_ = None
        cdef const double[::1] nd
        cdef const double[:, ::1] vals
        cdef double x, wgt, dev, v
        cdef double[::1] zpred
        if nodes is not None:  # lagrange_extrapolate(nodes, values, s_prev + sigma), then the deviation test
            nd = self._nd.of(nodes)
            vals = self._vals.of(values)
            nn = nd.shape[0]
            x = nd[nn - 1] + sigma
            ok = nn >= 2 and x > nd[nn - 1]
            for j in range(nn - 1):
                if not nd[j + 1] > nd[j]:
                    ok = False
            if ok:
                z_pred_ = np.zeros(N2)
                zpred = z_pred_
                for j in range(nn):
                    wgt = 1.0
                    for k in range(nn):
                        if k != j:
                            wgt *= (x - nd[k]) / (nd[j] - nd[k])
                    for i in range(N2):
                        zpred[i] = zpred[i] + wgt * vals[j, i]
                dev = 0.0
                for i in range(N2):
                    v = fabs((zpred[i] - z_tan[i]) / scv[i])
                    if not isfinite(v):
                        dev = math.inf
                        break
                    if v > dev:
                        dev = v
                if dev > 0.1 * sigma:
                    z_pred_ = None
        # the phase condition row against prev (phase_condition_row: unit length) and the tangent row
        cdef double[:, ::1] rows = self._rows_w
        for i in range(N2):
            rows[0, i] = 0.0
        cdef double nrm = 0.0
        for k in range(1, H + 1):
            for q in range(m):
                rows[0, (2 * k - 1) * m + q] = k * zp[(2 * k) * m + q]
                rows[0, (2 * k) * m + q] = -k * zp[(2 * k - 1) * m + q]
        for i in range(M):
            nrm += rows[0, i] * rows[0, i]
        nrm = math.sqrt(nrm)
        if nrm > 0:
            for i in range(M):
                rows[0, i] /= nrm
        for i in range(N2):
            rows[1, i] = td[i]
        cdef double[::1] off = self._off_w
        off[0] = 0.0
        off[1] = sigma
        if z_pred_ is not None:
            try:
                out = self._newton_c(z_pred_, rows, zeta_prev, off, scv, jf, rf, tol, max_iter)
                return out + (self._tangent_c(self.J, jf, &rows[0, 0], &td[0]),)
            except ConvergenceError:
                pass
        out = self._newton_c(z_tan_, rows, zeta_prev, off, scv, jf, rf, tol, max_iter)
        return out + (self._tangent_c(self.J, jf, &rows[0, 0], &td[0]),)

    cdef _result(self, z_, int it):
        """The converged point's record (numpy copies of the buffers), with its full-state coefficients
        ``Xhat_k = Y_k ahat_k`` in real form (2H+1, n) (HBMProblem.full_state)."""
        _, J_, dF_, Y_, W_, dWo_, dWV_ = self._arrays()
        cdef int n = self.n, m = self.m, H = self.H, k, i, j
        cdef const double[::1] z = z_
        cdef double complex acc
        X_ = np.empty((2 * H + 1, n))
        cdef double[:, ::1] X = X_
        for k in range(H + 1):
            for i in range(n):
                acc = 0
                for j in range(m):
                    acc += self.Yo[(k * n + i) * m + j] * _ahat(&z[0], k, j, m)  # (_arrays made Yo)
                if k == 0:
                    X[0, i] = acc.real
                else:
                    X[2 * k - 1, i] = acc.real
                    X[2 * k, i] = -acc.imag
        if self.poly or self.flap:
            df_ = np.empty((m, m, self.nt))
            _dcopy_out(self.df, df_)
        else:
            df_ = self.df_cb
        if self.qpoly or self.tr9q:  # HBMProblem.matrices at this speed, for its cache
            Qn = np.empty((n, n))
            dQn = np.empty((n, n))
            _dcopy_out(self.Q, Qn)
            _dcopy_out(self.dQ, dQn)
            self.mats = (self.qV, (Qn, dQn, self.qn_const, None))
        else:
            self.mats = None
        return z_, it, J_, dF_, (Y_, W_, dWo_, dWV_), df_, X_

    def tangent(self, J, jfac, phase_row, t_prev):
        """Unit tangent: ``[J jfac; phase_row; t_prev] t = e_last``, normalised (as :meth:`Continuation._tangent`)."""
        cdef const double[:, ::1] Jv = np.ascontiguousarray(J, dtype=float)
        cdef const double[::1] ph = np.ascontiguousarray(phase_row, dtype=float)
        cdef const double[::1] tp = np.ascontiguousarray(t_prev, dtype=float)
        if Jv.shape[0] != self.M or Jv.shape[1] != self.M + 2 or ph.shape[0] != self.M + 2 or tp.shape[0] != self.M + 2:
            raise ValueError("tangent: J must be (M, M + 2), phase_row and t_prev (M + 2,)")
        return self._tangent_c(&Jv[0, 0], np.ascontiguousarray(jfac, dtype=float), &ph[0], &tp[0])

    cdef _tangent_c(self, const double* Jv, const double[:, ::1] jf, const double* ph, const double* tp):
        """:meth:`tangent` on C arrays (``Jv`` M x (M + 2) row-major; ``ph``, ``tp`` M + 2): :meth:`correct` passes
        the converged residual's own Jacobian buffer, of which the point's ``J`` is the copy."""
        cdef int M = self.M, N2 = self.M + 2, i, j, info
        cdef double* A = self.A
        t_ = np.zeros(N2)
        cdef double[::1] t = t_
        cdef double tot = 0.0, nrm = 0.0
        for i in range(M):
            for j in range(N2):
                A[i * N2 + j] = Jv[i * N2 + j] * jf[i, j]
                tot += A[i * N2 + j]
        for j in range(N2):
            A[M * N2 + j] = ph[j]
            A[(M + 1) * N2 + j] = tp[j]
            tot += ph[j] + tp[j]
        if not isfinite(tot):
            raise ConvergenceError("singular Newton matrix: non-finite entries")
        t[N2 - 1] = 1.0
        info = solve_real_lapack(A, N2, &t[0], self.piv, self.use_lapack)
        self.newton_solves += 1
        if info != 0:
            raise ConvergenceError("singular Newton matrix")
        for i in range(N2):
            nrm += t[i] * t[i]
        nrm = math.sqrt(nrm)
        for i in range(N2):
            t[i] /= nrm
        return t_
