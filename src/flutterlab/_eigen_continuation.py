"""The eigen-decomposition of Q(V) continued from speed to speed (large models): Newton's iteration for all
eigenpairs at once, in BLAS-3 products, instead of LAPACK's QR algorithm at every point.

The Hill root tracker needs, at every point of a branch, every eigenvalue ``nu_i`` of the first-order matrix
Q(V) (n x n, real) and the modal pieces of the receptance of the nonlinear DoFs, ``E_v Phi`` and ``Phi^-1 q_n``.
LAPACK's geev computes them from scratch: about 25 n^3 flops, 0.2 s at n = 400.  Between two points of a
branch Q(V) moves little, and the previous point's eigenvectors ``X`` are an excellent start for Newton's
method on the whole decomposition (the matrix form of the eigenvector correction; e.g. Dongarra, Moler and
Wilkinson, SIAM J. Numer. Anal. 20 (1983) 23-45, "Improving the accuracy of computed eigenvalues and
eigenvectors"):

* ``B = X^-1 Q X = D + E`` with ``D = diag(B)``;
* ``X <- X (I + F)``, ``F_ij = E_ij / (d_j - d_i)`` (i != j), ``F_ii = 0``;
* the eigenvalues ``nu_i = d_i + sum_j E_ij F_ji`` (second-order perturbation theory).

The iteration converges quadratically while the eigenvalues are distinct: the error after a step is of the
order of ``max|F|^2`` (relative).  Each step costs one product ``Q X``, one LU of ``X`` with its solve and one
product ``X F``, about 7 n^3 flops at BLAS-3 speed (53 against 209 ms at n = 400, measured).

Q is real, so its eigenpairs are real or come in conjugate pairs, and the iteration runs in the real form
``Xr = [x_R, Re v, Im v]`` (the real eigenvectors, then the real and imaginary parts of one vector of each
pair): ``Xc = Xr T`` with ``T`` the block matrix ``[[I, 0, 0], [0, I, I], [0, iI, -iI]]``, and every n^3
product is real.  The complex blocks of ``Bc = T^-1 Br T`` and of ``Fr = T Fc T^-1`` are written out below
(:func:`_correction`); they cost O(n^2).

The continued decomposition is declined (None: the caller takes LAPACK's) whenever it is not certain:

* no previous decomposition, or a previous one whose conjugate pairs were not exact (LAPACK's are);
* a correction ``max|F| > F_MAX`` (the start is too far, or two eigenvalues are close: a pair about to meet
  on the real axis, a double root), a non-finite one, one that does not shrink by ``CONTRACTION`` per step,
  or more than ``MAX_ITER`` steps;
* an eigenvector matrix whose reciprocal condition number is below ``RCOND_MIN``;
* the DECLINE_PAUSE speeds after DECLINE_LIMIT declines in a row (repeated eigenvalues would decline at every one).

Accepted when the last correction is at most ``TOL`` (1e-7): the update then leaves an error of the order of
``TOL^2`` relative, below the 1e-10 to which the tracker converges the Floquet exponents (measured on the
200-DoF bench model: eigenvalues within 1.1e-14 of LAPACK's relative to the largest, receptance residues within
1.4e-13).

The start of each speed is extrapolated from the last three continued speeds (a polynomial in V through them;
X is a smooth function of V between points where no eigenvalues meet), so that one step usually suffices.
"""

from __future__ import annotations

import numpy as np

from ._lagrange import lagrange_value

__all__ = ["EigenContinuation", "real_form"]

#: accepted when the last Newton correction max|F_ij| is at most this (the error left is of order TOL^2)
TOL = 1e-7
#: a first correction above this declines: the start is outside the region of quadratic convergence
F_MAX = 0.05
#: each further correction must be at most this fraction of the one before
CONTRACTION = 0.1
#: Newton steps per speed at most
MAX_ITER = 4
#: eigenvector matrices with a smaller reciprocal 1-norm condition number decline (the modal form loses digits)
RCOND_MIN = 1e-10
#: decompositions kept for the extrapolation of the start (a polynomial of degree HISTORY - 1 in V)
HISTORY = 3
#: after this many declines in a row (a model with repeated eigenvalues declines at every speed, each try costing up
#: to MAX_ITER Newton steps on top of LAPACK's decomposition), the next DECLINE_PAUSE speeds go to LAPACK directly
DECLINE_LIMIT = 3
DECLINE_PAUSE = 10


def real_form(nu: np.ndarray, Phi: np.ndarray):
    """The real form of an eigen-decomposition of a real matrix: ``(Xr, r, p)`` with ``Xr = [x_R, Re v, Im v]``
    (n x n real; ``r`` real eigenvalues, then ``p`` pairs, each represented by its member of positive imaginary
    part) and the order ``nu[idx]`` of the eigenvalues it represents, ``[nu_R, nu_V, conj(nu_V)]``.

    Returns None when the decomposition is not closed under conjugation exactly (a pair whose members are not
    each other's conjugate to the bit, or a real eigenvalue with a complex eigenvector): LAPACK's geev returns the
    pairs of a real matrix as exact conjugates, one after the other."""
    nu = np.asarray(nu)
    n = nu.shape[0]
    real, first = [], []
    j = 0
    while j < n:
        if nu[j].imag == 0.0:
            if np.any(Phi[:, j].imag != 0.0):
                return None
            real.append(j)
            j += 1
            continue
        if j + 1 >= n or nu[j + 1] != nu[j].conjugate() or np.any(Phi[:, j + 1] != Phi[:, j].conjugate()):
            return None
        first.append(j if nu[j].imag > 0 else j + 1)
        j += 2
    real, first = np.array(real, dtype=int), np.array(first, dtype=int)
    Xr = np.empty((n, n))
    r, p = len(real), len(first)
    Xr[:, :r] = Phi[:, real].real
    Xr[:, r:r + p] = Phi[:, first].real
    Xr[:, r + p:] = Phi[:, first].imag
    return Xr, r, p


@np.errstate(divide="ignore", invalid="ignore", over="ignore")  # a zero gap gives inf or NaN: the caller declines
def _correction(Br: np.ndarray, r: int, p: int):
    """Newton's correction of the real form from ``Br = Xr^-1 Q Xr``: ``(Fr, nu, fmax)``.

    ``Fr`` (real n x n) is ``T Fc T^-1`` and ``nu`` the eigenvalues ``[nu_R, nu_V, conj(nu_V)]`` to second order;
    ``fmax = max|Fc|``.  The blocks of ``Bc = T^-1 Br T`` (rows and columns: real, V, conj V; A and B the columns
    of Re v and Im v) are ``[[RR, RV, conj RV], [VR, P, S], [conj VR, conj S, conj P]]`` with ``RV = Br_RA + i
    Br_RB``, ``VR = (Br_AR - i Br_BR) / 2``, ``P = ((Br_AA + Br_BB) + i (Br_AB - Br_BA)) / 2`` and ``S = ((Br_AA
    - Br_BB) - i (Br_AB + Br_BA)) / 2``; ``Fc`` has the same conjugate structure, and ``Fr``'s rows are
    ``[F_RR, Re F_RV, Im F_RV]``, ``[2 Re F_VR, Re(F_VV + F_VC), Im(F_VV - F_VC)]`` and ``[-2 Im F_VR,
    -Im(F_VV + F_VC), Re(F_VV - F_VC)]``."""
    n = Br.shape[0]
    R, A, Bs = slice(0, r), slice(r, r + p), slice(r + p, n)
    RR = Br[R, R]
    RV = Br[R, A] + 1j * Br[R, Bs]
    VR = 0.5 * (Br[A, R] - 1j * Br[Bs, R])
    P = 0.5 * ((Br[A, A] + Br[Bs, Bs]) + 1j * (Br[A, Bs] - Br[Bs, A]))
    S = 0.5 * ((Br[A, A] - Br[Bs, Bs]) - 1j * (Br[A, Bs] + Br[Bs, A]))
    dr = RR.diagonal().copy()
    dv = P.diagonal().copy()
    gap = dr[None, :] - dr[:, None]
    np.fill_diagonal(gap, 1.0)
    F_RR = RR / gap
    np.fill_diagonal(F_RR, 0.0)
    F_RV = RV / (dv[None, :] - dr[:, None])
    F_VR = VR / (dr[None, :] - dv[:, None])
    gap = dv[None, :] - dv[:, None]
    np.fill_diagonal(gap, 1.0)
    F_VV = P / gap
    np.fill_diagonal(F_VV, 0.0)
    F_VC = S / (dv.conjugate()[None, :] - dv[:, None])  # its diagonal couples each v with conj(v)
    # the largest correction; NaN when any is not a number (numpy's max keeps a NaN, Python's max would drop it)
    fmax = float(np.max([np.abs(F).max() for F in (F_RR, F_RV, F_VR, F_VV, F_VC) if F.size] or [0.0]))
    # second order: nu_i = d_i + sum_j E_ij F_ji (the diagonals of RR, P are not in E; F_RR, F_VV's are zero)
    nu_R = dr + np.sum(RR * F_RR.T, axis=1) + 2.0 * np.sum(RV * F_VR.T, axis=1).real
    nu_V = dv + np.sum(VR * F_RV.T, axis=1) + np.sum(P * F_VV.T, axis=1) + np.sum(S * F_VC.conjugate().T, axis=1)
    nu_R = nu_R.real
    Fr = np.empty((n, n))
    Fr[R, R] = F_RR.real
    Fr[R, A] = F_RV.real
    Fr[R, Bs] = F_RV.imag
    Fr[A, R] = 2.0 * F_VR.real
    Fr[Bs, R] = -2.0 * F_VR.imag
    plus, minus = F_VV + F_VC, F_VV - F_VC
    Fr[A, A] = plus.real
    Fr[A, Bs] = minus.imag
    Fr[Bs, A] = -plus.imag
    Fr[Bs, Bs] = minus.real
    nu = np.concatenate([nu_R.astype(complex), nu_V, nu_V.conjugate()])
    return Fr, nu, fmax


class EigenContinuation:
    """The eigen-decomposition of Q(V) (n x n real) continued along a branch (module docstring).

    :meth:`start` adopts a decomposition (LAPACK's, at the first point or after a decline); :meth:`__call__`
    continues it to a new speed, or returns None (the caller then takes LAPACK's and calls :meth:`start`).
    Load-independent counts for benchmarks: ``n_continued``, ``n_declined`` and ``n_steps`` (Newton steps)."""

    def __init__(self, tol: float = TOL, max_iter: int = MAX_ITER):
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self._hist = []  # [(V, Xr)], the latest last
        self._rp = None
        self._declines = 0  # declines in a row
        self._pause = 0  # speeds still to leave to LAPACK after DECLINE_LIMIT declines in a row
        self.n_continued = self.n_declined = self.n_steps = 0
        #: the last accepted step's correction max|F| (the error left is of its square's order)
        self.last_correction = float("nan")

    def reset(self):
        self._hist = []
        self._rp = None

    def start(self, V: float, nu: np.ndarray, Phi: np.ndarray) -> bool:
        """Adopt the decomposition ``nu, Phi`` (as np.linalg.eig returns it) of Q(V); False when it cannot be
        continued (no exact conjugate structure, see :func:`real_form`)."""
        rf = real_form(nu, Phi)
        if rf is None:
            self.reset()
            return False
        Xr, r, p = rf
        self._rp = (r, p)
        self._hist = [(float(V), Xr)]  # LAPACK's columns are scaled and ordered otherwise: no extrapolation across
        return True

    def _extrapolated(self, V: float):
        """The start at V extrapolated through the kept decompositions (their speeds are distinct: each new one
        replaces an old one of its speed), or None when there is one only or V lies more than twice their span away."""
        Vs = [h[0] for h in self._hist]
        if len(Vs) < 2 or abs(V - Vs[-1]) > 2.0 * (max(Vs) - min(Vs)):
            return None
        return lagrange_value(Vs, [h[1] for h in self._hist], V)

    def __call__(self, Q: np.ndarray, V: float):
        """``(nu, Xr)`` of Q (at speed V [m/s]) continued from the last decomposition, or None (declined).

        ``nu`` (n,) complex in the order ``[nu_R, nu_V, conj(nu_V)]`` of the real form ``Xr``."""
        if not self._hist:
            return None
        if self._pause > 0:  # declined DECLINE_LIMIT times in a row: LAPACK for the next few speeds
            self._pause -= 1
            return None
        import scipy.linalg  # lazy: large models only
        from scipy.linalg.lapack import dgecon

        r, p = self._rp
        # the extrapolated start, then the last decomposition itself (Newton makes new arrays: it stays as it is)
        starts = [X for X in (self._extrapolated(V), self._hist[-1][1]) if X is not None]
        for X in starts:
            out = self._newton(Q, X, r, p, scipy.linalg, dgecon)
            if out is not None:
                nu, X = out
                self._hist = [h for h in self._hist if h[0] != V][-(HISTORY - 1):] + [(float(V), X)]
                self.n_continued += 1
                self._declines = 0
                return nu, X
        self.n_declined += 1
        self._declines += 1
        if self._declines >= DECLINE_LIMIT:  # e.g. repeated eigenvalues: every try would cost Newton steps in vain
            self._declines = 0
            self._pause = DECLINE_PAUSE
        return None

    def _newton(self, Q, X, r, p, linalg, dgecon):
        last = None
        anorm = None
        for _ in range(self.max_iter):
            self.n_steps += 1
            G = Q @ X
            lu, piv = linalg.lu_factor(X, check_finite=False)
            if anorm is None:
                anorm = float(np.abs(X).sum(axis=0).max())
                rcond, info = dgecon(lu, anorm, norm="1")
                if info != 0 or not rcond >= RCOND_MIN:
                    return None
            Br = linalg.lu_solve((lu, piv), G, check_finite=False)
            Fr, nu, fmax = _correction(Br, r, p)
            if not np.isfinite(fmax) or fmax > F_MAX or (last is not None and fmax > CONTRACTION * last):
                return None
            X = X + X @ Fr
            if fmax <= self.tol:
                if not np.isfinite(nu).all():
                    return None
                self.last_correction = fmax
                return nu, X
            last = fmax
        return None

    @staticmethod
    def modal(Xr: np.ndarray, r: int, p: int, rows, qn: np.ndarray):
        """``(Cm, Bm)``: ``E_v Xc`` (m, n) and ``Xc^-1 q_n`` (n, m) of the complex eigenvectors ``Xc = Xr T``
        (``rows`` the state indices of the nonlinear DoFs, ``q_n`` (n, m) real)."""
        import scipy.linalg

        Cm = EigenContinuation.complex_vectors(Xr[rows], r, p)  # the same columns, of E_v Xr (m, n)
        w = scipy.linalg.solve(Xr, qn, check_finite=False)  # (n, m)
        A, Bs = slice(r, r + p), slice(r + p, r + 2 * p)
        Bm = np.concatenate([w[:r], 0.5 * (w[A] - 1j * w[Bs]), 0.5 * (w[A] + 1j * w[Bs])], axis=0)
        return Cm, Bm.astype(complex, copy=False)

    @staticmethod
    def complex_vectors(Xr: np.ndarray, r: int, p: int) -> np.ndarray:
        """The complex eigenvectors ``Xc = Xr T`` (n, n) in the order of the real form's eigenvalues (or the same
        columns of any rows of the real form, ``Xr`` (k, n))."""
        A, Bs = slice(r, r + p), slice(r + p, r + 2 * p)
        return np.concatenate([Xr[:, :r], Xr[:, A] + 1j * Xr[:, Bs], Xr[:, A] - 1j * Xr[:, Bs]], axis=1)

    @property
    def structure(self):
        """``(r, p)``: real eigenvalues and conjugate pairs of the decomposition continued, or None."""
        return self._rp
