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

from libc.math cimport fabs, isfinite
from libc.stdlib cimport free, malloc

from ..errors import ConvergenceError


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


cdef class Corrector:
    """The compiled Newton corrector of one :class:`~flutterlab.hbm.residual.HBMProblem` (small models only).

    ``Corrector(problem)``; :meth:`newton` is called by the continuation in place of its Python loop.  Holds the
    Fourier basis and work arrays of the problem (no state between calls but the work arrays)."""

    cdef object problem
    cdef object fdf
    cdef public int n, m, H, R, M, nt
    #: load-independent counts for benchmarks: residual evaluations (condensation + AFT) and Newton/tangent solves
    cdef public long residual_evaluations, newton_solves
    cdef const double[:, ::1] E
    cdef const double[:, ::1] P
    cdef const long[::1] nl_rows
    # per-residual outputs (kept for the caller: the condensation and the AFT Jacobian of the last iterate)
    cdef double complex[:, :, ::1] Y
    cdef double complex[:, :, ::1] W
    cdef double complex[:, :, ::1] dWo
    cdef double complex[:, :, ::1] dWV
    cdef double[:, ::1] J
    cdef double[::1] Rv
    cdef object df_last
    cdef object last_arrays
    # polynomial forces evaluated here (every nonlinearity a Polynomial on one DoF): dense coefficients (m, deg+1)
    cdef bint poly
    cdef double[:, ::1] pc
    # Q(V) = sum_j V^j Qc[j] evaluated here when the model gives its coefficients and q_n is constant
    cdef bint qpoly
    cdef const double[:, :, ::1] Qc
    cdef const double[:, :, ::1] dQc
    cdef const double[:, ::1] qn_const
    cdef object mats  # (V, (Q, dQ, q_n, None)) of the last speed

    def __init__(self, problem):
        self.problem = problem
        self.fdf = problem.system.f_and_df_nl
        self.n, self.m, self.H = problem.n, problem.m, problem.harmonics
        self.R = 2 * self.H + 1
        self.M = self.m * self.R
        self.E = np.ascontiguousarray(problem.basis.E, dtype=float)
        self.P = np.ascontiguousarray(problem.basis.P, dtype=float)
        self.nt = self.E.shape[0]
        self.nl_rows = np.ascontiguousarray(problem.system.nl_state_index, dtype=np.int64)
        sys_ = problem.system
        from ..models.nonlinearity import Polynomial

        nls = list(sys_.nonlinearities)
        self.poly = bool(nls) and all(type(nl) is Polynomial for nl in nls)
        if self.poly:
            deg = max(nl.degree for nl in nls)
            pc = np.zeros((self.m, deg + 1))
            nd = list(sys_.nonlinear_dofs)
            for nl in nls:
                c = nl._dense_coefficients
                pc[nd.index(nl.dof), : len(c)] += c
            self.pc = pc
        Qc = getattr(problem, "_Qc", None)
        self.qpoly = Qc is not None and problem._qn_const
        if self.qpoly:
            self.Qc = np.ascontiguousarray(Qc, dtype=float)
            self.dQc = np.ascontiguousarray(problem._dQc, dtype=float)
            self.qn_const = np.ascontiguousarray(sys_.q_n_const, dtype=float)
        self.mats = None

    cdef matrices(self, double V):
        """``(Q, dQ/dV, q_n, dq_n/dV)`` at V (HBMProblem.matrices; here from the coefficients of Q(V) when it can)."""
        if not self.qpoly:
            return self.problem.matrices(V)
        if self.mats is not None and self.mats[0] == V:
            return self.mats[1]
        cdef int n = self.n, d = self.Qc.shape[0], dd = self.dQc.shape[0], i, j, q
        cdef double pw
        Q_ = np.zeros((n, n))
        dQ_ = np.zeros((n, n))
        cdef double[:, ::1] Q = Q_, dQ = dQ_
        pw = 1.0
        for q in range(d):
            for i in range(n):
                for j in range(n):
                    Q[i, j] += self.Qc[q, i, j] * pw
                    if q < dd:
                        dQ[i, j] += self.dQc[q, i, j] * pw
            pw *= V
        out = (Q_, dQ_, self.qn_const.base, None)
        self.mats = (V, out)
        return out

    def last_matrices(self):
        """The ``(V, matrices)`` of the last speed evaluated (HBMProblem's cache takes them)."""
        return self.mats

    cdef _residual(self, const double[::1] z):
        """Residual ``self.Rv`` (M,) and Jacobian ``self.J`` (M, M+2) at ``z``; also Y, W, dW/domega, dW/dV and the
        AFT Jacobian (returned, (M, M)) and the force derivative samples (``self.df_last``)."""
        cdef int n = self.n, m = self.m, H = self.H, R = self.R, M = self.M, nt = self.nt
        cdef int nb = n + m
        cdef double omega = z[M], V = z[M + 1]
        self.residual_evaluations += 1
        cdef int i, j, k, c, r, t, q, info
        cdef double complex acc, ahat, prod
        Qa, dQa, qna, dqna = self.matrices(V)
        cdef const double[:, ::1] Q = np.ascontiguousarray(Qa, dtype=float)
        cdef const double[:, ::1] dQ = np.ascontiguousarray(dQa, dtype=float)
        cdef const double[:, ::1] qn = np.ascontiguousarray(qna, dtype=float)
        cdef const double[:, ::1] dqn
        cdef bint has_dqn = dqna is not None
        if has_dqn:
            dqn = np.ascontiguousarray(dqna, dtype=float)
        Y_ = np.empty((H + 1, n, m), dtype=complex)
        W_ = np.empty((H + 1, m, m), dtype=complex)
        dWo_ = np.empty((H + 1, m, m), dtype=complex)
        dWV_ = np.empty((H + 1, m, m), dtype=complex)
        cdef double complex[:, :, ::1] Yv = Y_, Wv = W_, dWov = dWo_, dWVv = dWV_
        cdef double complex* B = <double complex*> malloc(nb * nb * sizeof(double complex))
        cdef double complex* col = <double complex*> malloc(nb * sizeof(double complex))
        cdef double complex* Bn = <double complex*> malloc(m * n * sizeof(double complex))
        cdef double complex* rhs = <double complex*> malloc(n * m * sizeof(double complex))
        cdef int* piv = <int*> malloc(nb * sizeof(int))
        if B == NULL or col == NULL or Bn == NULL or rhs == NULL or piv == NULL:
            free(B); free(col); free(Bn); free(rhs); free(piv)
            raise MemoryError()
        try:
            # ---- the bordered condensation of every harmonic: B_k = [[i k omega I - Q, -q_n], [E_v, 0]]
            for k in range(H + 1):
                for i in range(nb * nb):
                    B[i] = 0
                for i in range(n):
                    for j in range(n):
                        B[i * nb + j] = -Q[i, j]
                    B[i * nb + i] += 1j * (k * omega)
                    for j in range(m):
                        B[i * nb + n + j] = -qn[i, j]
                for j in range(m):
                    B[(n + j) * nb + self.nl_rows[j]] = 1.0
                info = lu_complex(B, nb, piv)
                if info != 0:
                    raise np.linalg.LinAlgError("Singular matrix")
                for j in range(m):  # the last m columns of B_k^-1: [Y_k; W_k]
                    for i in range(nb):
                        col[i] = 0
                    col[n + j] = 1.0
                    lu_solve_complex(B, nb, piv, col)
                    for i in range(n):
                        Yv[k, i, j] = col[i]
                    for i in range(m):
                        Wv[k, i, j] = col[n + i]
                for j in range(m):  # the last m rows of B_k^-1 (first n columns): B_k^T x = e_(n+j)
                    for i in range(nb):
                        col[i] = 0
                    col[n + j] = 1.0
                    lu_solve_complex_t(B, nb, piv, col)
                    for i in range(n):
                        Bn[j * n + i] = col[i]
                # dW/domega = -i k Bn Y ; dW/dV = Bn (Q' Y + q_n' W)
                for i in range(n):
                    for j in range(m):
                        acc = 0
                        for q in range(n):
                            acc += dQ[i, q] * Yv[k, q, j]
                        if has_dqn:
                            for q in range(m):
                                acc += dqn[i, q] * Wv[k, q, j]
                        rhs[i * m + j] = acc
                for i in range(m):
                    for j in range(m):
                        acc = 0
                        prod = 0
                        for q in range(n):
                            acc += Bn[i * n + q] * Yv[k, q, j]
                            prod += Bn[i * n + q] * rhs[q * m + j]
                        dWov[k, i, j] = (-1j * k) * acc
                        dWVv[k, i, j] = prod
        finally:
            free(B); free(col); free(Bn); free(rhs); free(piv)

        # ---- the AFT: x_n(t) = E a, f and df/dx at the samples (the model's function), F = P f, dF = P diag(df) E
        x_ = np.empty((m, nt))
        cdef double[:, ::1] x = x_
        cdef double sx
        for j in range(m):
            for t in range(nt):
                sx = 0.0
                for r in range(R):
                    sx += self.E[t, r] * z[r * m + j]
                x[j, t] = sx
        cdef int deg, p
        cdef double fv, dv, xv
        cdef double[:, ::1] fw
        cdef double[:, :, ::1] dfw
        if self.poly:  # Horner on each DoF's dense coefficients (Polynomial.force and .jacobian)
            deg = self.pc.shape[1] - 1
            f_ = np.empty((m, nt))
            df_ = np.zeros((m, m, nt))
            fw = f_
            dfw = df_
            for j in range(m):
                for t in range(nt):
                    xv = x[j, t]
                    fv = self.pc[j, deg]
                    dv = deg * self.pc[j, deg] if deg >= 1 else 0.0
                    for p in range(deg - 1, -1, -1):
                        fv = fv * xv + self.pc[j, p]
                        if p >= 1:
                            dv = dv * xv + p * self.pc[j, p]
                    fw[j, t] = fv
                    dfw[j, j, t] = dv
        else:
            f_, df_ = self.fdf(x_)
        cdef const double[:, ::1] f = np.ascontiguousarray(f_, dtype=float)
        cdef const double[:, :, ::1] df = np.ascontiguousarray(df_, dtype=float)
        self.df_last = df_
        dF_ = np.zeros((M, M))
        cdef double[:, ::1] dF = dF_
        cdef double s
        tmp_ = np.empty((nt, R))
        cdef double[:, ::1] tmp = tmp_
        for i in range(m):
            for j in range(m):
                for t in range(nt):
                    s = df[i, j, t]
                    for c in range(R):
                        tmp[t, c] = s * self.E[t, c]
                for r in range(R):
                    for c in range(R):
                        s = 0.0
                        for t in range(nt):
                            s += self.P[r, t] * tmp[t, c]
                        dF[r * m + i, c * m + j] = s

        # ---- residual R = W ahat - F and Jacobian [W - dF, dW/domega ahat, dW/dV ahat] in real form
        Rv_ = np.empty(M)
        J_ = np.empty((M, M + 2))
        cdef double[::1] Rv = Rv_
        cdef double[:, ::1] J = J_
        cdef double Fv
        for i in range(M):
            for c in range(M):
                J[i, c] = -dF[i, c]
        for k in range(H + 1):
            for i in range(m):
                acc = 0
                prod = 0
                ahat = 0
                for j in range(m):
                    if k == 0:
                        ahat = z[j]
                    else:
                        ahat = z[(2 * k - 1) * m + j] - 1j * z[(2 * k) * m + j]
                    acc += Wv[k, i, j] * ahat
                    prod += dWov[k, i, j] * ahat
                # residual rows
                if k == 0:
                    Fv = 0.0
                    for t in range(nt):
                        Fv += self.P[0, t] * f[i, t]
                    Rv[i] = acc.real - Fv
                    J[i, M] = prod.real
                else:
                    r = (2 * k - 1) * m + i
                    Fv = 0.0
                    for t in range(nt):
                        Fv += self.P[2 * k - 1, t] * f[i, t]
                    Rv[r] = acc.real - Fv
                    Fv = 0.0
                    for t in range(nt):
                        Fv += self.P[2 * k, t] * f[i, t]
                    Rv[r + m] = -acc.imag - Fv
                    J[r, M] = prod.real
                    J[r + m, M] = -prod.imag
                prod = 0
                for j in range(m):
                    if k == 0:
                        ahat = z[j]
                    else:
                        ahat = z[(2 * k - 1) * m + j] - 1j * z[(2 * k) * m + j]
                    prod += dWVv[k, i, j] * ahat
                if k == 0:
                    J[i, M + 1] = prod.real
                else:
                    r = (2 * k - 1) * m + i
                    J[r, M + 1] = prod.real
                    J[r + m, M + 1] = -prod.imag
                # the real operator of W_k: [[Wr, Wi], [-Wi, Wr]] on [c_k; s_k]
                for j in range(m):
                    if k == 0:
                        J[i, j] += Wv[0, i, j].real
                    else:
                        r = (2 * k - 1) * m
                        J[r + i, r + j] += Wv[k, i, j].real
                        J[r + i, r + m + j] += Wv[k, i, j].imag
                        J[r + m + i, r + j] -= Wv[k, i, j].imag
                        J[r + m + i, r + m + j] += Wv[k, i, j].real
        self.Rv = Rv
        self.J = J
        self.Y, self.W, self.dWo, self.dWV = Yv, Wv, dWov, dWVv
        self.last_arrays = (Rv_, J_, Y_, W_, dWo_, dWV_, dF_)

    def residual(self, z):
        """``(R, J, (Y, W, dW/domega, dW/dV), dF)`` at ``z = [a.ravel(), omega, V]`` (for the tests)."""
        cdef double[::1] zz = np.ascontiguousarray(z, dtype=float)
        self._residual(zz)
        Rv_, J_, Y_, W_, dWo_, dWV_, dF_ = self.last_arrays
        return Rv_, J_, (Y_, W_, dWo_, dWV_), dF_

    def newton(self, z0, rows, zeta_prev, offset, sc, jfac, rfac, double tol, int max_iter):
        """Newton on ``[R(z); rows (z/sc - zeta_prev) - offset] = 0`` in scaled variables, as
        :meth:`Continuation._newton` (the same tests of convergence and divergence, the same messages).

        Returns ``(z, iterations, J, dF, (Y, W, dW/domega, dW/dV), df_samples, states)`` at the converged point
        (``states``: the full-state coefficients, see :meth:`_result`)."""
        cdef int M = self.M, N2 = self.M + 2
        cdef int i, j, it, info
        cdef double nrm, prev_norm = math.inf, bmax, s, tot
        z_ = np.array(z0, dtype=float)
        cdef double[::1] z = z_
        cdef const double[:, ::1] rw = np.ascontiguousarray(rows, dtype=float)
        cdef const double[::1] zp = np.ascontiguousarray(zeta_prev, dtype=float)
        cdef const double[::1] off = np.ascontiguousarray(offset, dtype=float)
        cdef const double[::1] scv = np.ascontiguousarray(sc, dtype=float)
        cdef const double[:, ::1] jf = np.ascontiguousarray(jfac, dtype=float)
        cdef const double[::1] rf = np.ascontiguousarray(rfac, dtype=float)
        A_ = np.empty((N2, N2))
        b_ = np.empty(N2)
        cdef double[:, ::1] A = A_
        cdef double[::1] b = b_
        cdef int* piv = <int*> malloc(N2 * sizeof(int))
        if piv == NULL:
            raise MemoryError()
        try:
            for it in range(1, max_iter + 1):
                self._residual(z)
                tot = 0.0
                for i in range(M):
                    tot += self.Rv[i]
                if not isfinite(tot):
                    raise ConvergenceError("non-finite residual in Newton corrector")
                tot = 0.0
                for i in range(M):
                    for j in range(N2):
                        A[i, j] = self.J[i, j] * jf[i, j]
                        tot += A[i, j]
                    b[i] = -(self.Rv[i] * rf[i])
                for i in range(2):
                    s = 0.0
                    for j in range(N2):
                        A[M + i, j] = rw[i, j]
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
                info = solve_real(&A[0, 0], N2, &b[0], piv)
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
        finally:
            free(piv)
        raise ConvergenceError(f"Newton did not converge in {max_iter} iterations (last step {prev_norm:.3g})")

    def correct(self, prev_z, t_dir, double sigma, nodes, values, sc, jfac, rfac, double tol, int max_iter):
        """The corrector step of :meth:`Continuation._correct` along the branch: the predictor (the Lagrange
        polynomial in arclength through ``nodes`` (4,) and ``values`` (4, M+2), when given and within a tenth of the
        step of the tangent, else the tangent), the phase condition against ``prev_z`` and the arclength ``sigma``
        from it, Newton (from the tangent predictor if it fails from the polynomial one) and the new unit tangent.

        Returns ``(z, iterations, J, dF, (Y, W, dW/domega, dW/dV), df_samples, states, t)``; raises
        ConvergenceError."""
        cdef int M = self.M, N2 = self.M + 2, H = self.H, m = self.m, i, j, k, q, nn
        cdef const double[::1] zp = np.ascontiguousarray(prev_z, dtype=float)
        cdef const double[::1] td = np.ascontiguousarray(t_dir, dtype=float)
        cdef const double[::1] scv = np.ascontiguousarray(sc, dtype=float)
        zeta_prev_ = np.empty(N2)
        z_tan_ = np.empty(N2)
        cdef double[::1] zeta_prev = zeta_prev_, z_tan = z_tan_
        for i in range(N2):
            zeta_prev[i] = zp[i] / scv[i]
            z_tan[i] = (zeta_prev[i] + sigma * td[i]) * scv[i]
        z_pred_ = None
        cdef const double[::1] nd
        cdef const double[:, ::1] vals
        cdef double x, wgt, dev, v
        cdef double[::1] zpred
        if nodes is not None:  # lagrange_extrapolate(nodes, values, s_prev + sigma), then the deviation test
            nd = np.ascontiguousarray(nodes, dtype=float)
            vals = np.ascontiguousarray(values, dtype=float)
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
        rows_ = np.zeros((2, N2))
        cdef double[:, ::1] rows = rows_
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
        offset = np.array([0.0, sigma])
        if z_pred_ is not None:
            try:
                out = self.newton(z_pred_, rows_, zeta_prev_, offset, sc, jfac, rfac, tol, max_iter)
                return out + (self.tangent(out[2], jfac, rows_[0], t_dir),)
            except ConvergenceError:
                pass
        out = self.newton(z_tan_, rows_, zeta_prev_, offset, sc, jfac, rfac, tol, max_iter)
        return out + (self.tangent(out[2], jfac, rows_[0], t_dir),)

    cdef _result(self, z_, int it):
        """The converged point's record, with its full-state coefficients ``Xhat_k = Y_k ahat_k`` in real form
        (2H+1, n) (HBMProblem.full_state)."""
        Rv_, J_, Y_, W_, dWo_, dWV_, dF_ = self.last_arrays
        cdef int n = self.n, m = self.m, H = self.H, k, i, j
        cdef const double[::1] z = z_
        cdef double complex acc, ahat
        X_ = np.empty((2 * H + 1, n))
        cdef double[:, ::1] X = X_
        for k in range(H + 1):
            for i in range(n):
                acc = 0
                for j in range(m):
                    ahat = z[j] if k == 0 else z[(2 * k - 1) * m + j] - 1j * z[(2 * k) * m + j]
                    acc += self.Y[k, i, j] * ahat
                if k == 0:
                    X[0, i] = acc.real
                else:
                    X[2 * k - 1, i] = acc.real
                    X[2 * k, i] = -acc.imag
        return z_, it, J_, dF_, (Y_, W_, dWo_, dWV_), self.df_last, X_

    def tangent(self, J, jfac, phase_row, t_prev):
        """Unit tangent: ``[J jfac; phase_row; t_prev] t = e_last``, normalised (as :meth:`Continuation._tangent`)."""
        cdef int M = self.M, N2 = self.M + 2, i, j, info
        cdef const double[:, ::1] Jv = np.ascontiguousarray(J, dtype=float)
        cdef const double[:, ::1] jf = np.ascontiguousarray(jfac, dtype=float)
        cdef const double[::1] ph = np.ascontiguousarray(phase_row, dtype=float)
        cdef const double[::1] tp = np.ascontiguousarray(t_prev, dtype=float)
        A_ = np.empty((N2, N2))
        t_ = np.zeros(N2)
        cdef double[:, ::1] A = A_
        cdef double[::1] t = t_
        cdef double tot = 0.0, nrm = 0.0
        for i in range(M):
            for j in range(N2):
                A[i, j] = Jv[i, j] * jf[i, j]
                tot += A[i, j]
        for j in range(N2):
            A[M, j] = ph[j]
            A[M + 1, j] = tp[j]
            tot += ph[j] + tp[j]
        if not isfinite(tot):
            raise ConvergenceError("singular Newton matrix: non-finite entries")
        t[N2 - 1] = 1.0
        cdef int* piv = <int*> malloc(N2 * sizeof(int))
        if piv == NULL:
            raise MemoryError()
        info = solve_real(&A[0, 0], N2, &t[0], piv)
        self.newton_solves += 1
        free(piv)
        if info != 0:
            raise ConvergenceError("singular Newton matrix")
        for i in range(N2):
            nrm += t[i] * t[i]
        nrm = math.sqrt(nrm)
        for i in range(N2):
            t[i] /= nrm
        return t_
