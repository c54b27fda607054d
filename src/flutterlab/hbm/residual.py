"""Harmonic-balance residual with the linear DoFs condensed harmonic by harmonic (thesis §3.2.2-3.2.3).

The first-order system ``X' = Q(V) X + q_n f_nl(x_n)`` (thesis Eq 3.3) with the periodic
ansatz ``X(t) = Re sum_k Xhat_k exp(i k omega t)`` gives, harmonic by harmonic (Eq 3.9),

    (i k omega I - Q(V)) Xhat_k = q_n Fhat_k ,      k = 0..H,

where ``Fhat_k`` are the Fourier coefficients of the nonlinear force evaluated on the
nonlinear DoFs' displacements ``x_n = E_v X``.  Condensing the linear DoFs (Eqs 3.10-3.12)
leaves the nonlinear DoFs' coefficients ``ahat_k = E_v Xhat_k`` as the only unknowns
besides omega and V.  We condense through the *bordered* matrix

    B_k = [[i k omega I - Q,  -q_n],
           [E_v,               0  ]]      ((2N+m) x (2N+m)),

solving ``B_k [Y_k; W_k] = [0; I_m]``.  Then ``Xhat_k = Y_k ahat_k`` and the residual is

    R_k = W_k ahat_k - Fhat_k(ahat) = 0,

``W_k`` being the inverse of the receptance ``E_v (i k omega I - Q)^-1 q_n``.  The bordered
form stays regular when ``i k omega I - Q`` itself is singular (for example ``k = 0`` with a
structural zero, ``K_alpha = 0`` in the freeplay model), which a direct receptance would not.

Real form.  Coefficients are real, harmonic-major ``a`` of shape (2H+1, m) with rows
``[a_0, c_1, s_1, ..., c_H, s_H]`` (see :mod:`flutterlab.hbm.fourier`; ``ahat_k = c_k - i s_k``).
With ``W_k = Wr + i Wi`` the two real rows of harmonic k are
``[[Wr, Wi], [-Wi, Wr]] [c_k; s_k] - [Fc_k; Fs_k]``.

Derivatives (for the analytic Jacobian, Eqs 3.15-3.17):
``dW_k/domega = -i k B_k^-1[n:, :n] Y_k`` and
``dW_k/dV = B_k^-1[n:, :n] (Q'(V) Y_k + q_n'(V) W_k)``; the AFT part is
``dF/da = P diag(df_nl/dx_n(t_j)) E`` per pair of nonlinear DoFs.

Units: forces as in the model's second-order equations (N or N m per unit of E), omega in
rad/s, V in m/s, coefficients in the units of the DoFs (m, rad).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._pure_python import PURE_PYTHON
from ..errors import ParameterError, ShapeError
from .fourier import FourierBasis, default_time_samples, fourier_basis, to_complex, to_real

#: the compiled shifted Hessenberg solves (flutterlab.hbm._hessenberg, large models) run unless FLUTTERLAB_PURE_PYTHON=1
#: (as flutterlab.hbm.compiled's switch); LAPACK's banded LU otherwise (HBMProblem._shifted_solves_banded)
_COMPILED = not PURE_PYTHON

__all__ = ["HBMProblem", "Condensation"]

#: bordered size n + m above which the condensation uses LU solves instead of the full inverse
LARGE_STATE = 40
#: state size n from which Q(V) is reduced to Hessenberg form once per speed, so that every harmonic costs
#: O(n^2) instead of an O(n^3) LU (measured at H = 8: 34 against 61 ms at n = 400, 6.9 against 9.3 ms at n = 200, even at n = 80)
HESSENBERG_STATE = 120


@dataclass(frozen=True)
class Condensation:
    """Harmonic-wise condensation at one (omega, V): complex arrays over k = 0..H.

    ``Y`` (H+1, 2N, m) maps nonlinear-DoF coefficients to full-state coefficients,
    ``W`` (H+1, m, m) the dynamic stiffness seen by the nonlinear DoFs, ``dW_domega`` and
    ``dW_dV`` their derivatives (per rad/s and per m/s).
    """

    omega: float
    V: float
    Y: np.ndarray
    W: np.ndarray
    dW_domega: np.ndarray
    dW_dV: np.ndarray
    #: one nonlinear DoF: ``[W, dW/domega, dW/dV]`` as one (3, H+1) array (what the residual multiplies)
    w3: np.ndarray | None = None


@dataclass
class HBMProblem:
    """Harmonic-balance problem for ``system`` with ``harmonics`` harmonics.

    Parameters
    ----------
    system
        A :class:`flutterlab.models.System` with at least one nonlinear DoF.
    harmonics
        Number of harmonics H (>= 1).
    n_time
        AFT time samples per period; default exact for polynomial forces,
        ``(p+1)H+1`` (thesis §3.2.2), else ``16(2H+1)`` (freeplay: Gibbs error, see §3.4).
    """

    system: object
    harmonics: int
    n_time: int | None = None
    basis: FourierBasis = field(init=False)

    def __post_init__(self):
        H = int(self.harmonics)
        if H != self.harmonics or H < 1:
            raise ParameterError(f"harmonics must be an integer >= 1, got {self.harmonics!r}")
        self.harmonics = H
        if self.system.n_nonlinear == 0:
            raise ParameterError(f"model {self.system.name!r} has no nonlinear DoF: nothing to continue")
        if self.n_time is None:
            self.n_time = default_time_samples(H, self.system.polynomial_degree)
        self.n_time = int(self.n_time)
        self.basis = fourier_basis(H, self.n_time)
        self.m = self.system.n_nonlinear
        self.n = self.system.n_state
        self.size = self.m * (2 * H + 1)
        self._k = np.arange(H + 1)
        self._Ev = np.zeros((self.m, self.n))
        self._Ev[np.arange(self.m), self.system.nl_state_index] = 1.0
        self._qn_const = self.system.q_n_const is not None
        sys_ = self.system
        n, m = self.n, self.m
        # Q(V) as a stacked polynomial in V (Horner), when the model gives its coefficients
        self._Qc = None if sys_.Q_coeffs is None else np.array(sys_.Q_coeffs, dtype=float)
        if self._Qc is not None:
            d = self._Qc.shape[0]
            self._dQc = (np.arange(1, d)[:, None, None] * self._Qc[1:]) if d > 1 else np.zeros_like(self._Qc[:1])
        self._mat_V = None
        if self._Qc is not None:  # Q(V) = sum_j V^j Q_j as one product with the powers of V
            self._Qflat = self._Qc.reshape(self._Qc.shape[0], -1).T.copy()
            self._dQflat = self._dQc.reshape(self._dQc.shape[0], -1).T.copy()
            self._pow = np.arange(self._Qc.shape[0], dtype=float)
        # bordered matrices: the V- and omega-independent parts are filled once
        self._B = np.zeros((H + 1, n + m, n + m), dtype=complex)
        self._B[:, n:, :n] = self._Ev
        if self._qn_const:
            self._B[:, :n, n:] = -sys_.q_n_const
        self._ikI = 1j * self._k[:, None, None] * np.eye(n)  # (H+1, n, n)
        R_ = 2 * H + 1  # flat positions of the 2 x 2 harmonic blocks of the real operator (m = 1)
        c_ = np.arange(1, R_, 2)
        self._cc, self._ss = c_ * R_ + c_, (c_ + 1) * R_ + c_ + 1
        self._cs, self._sc = c_ * R_ + c_ + 1, (c_ + 1) * R_ + c_
        self._ik3 = -1j * self._k[:, None, None]
        # m = 1: flat positions of the harmonic blocks in the (M, M+2) Jacobian itself, so that the
        # real operator is written straight into it (one fancy assignment instead of a matrix)
        W_ = self.size + 2
        self._jpos = np.concatenate([[0], c_ * W_ + c_, (c_ + 1) * W_ + c_ + 1, c_ * W_ + c_ + 1, (c_ + 1) * W_ + c_])
        self._ik1 = -1j * self._k
        self._df_last = None  # (coefficients, df_nl samples) of the last AFT (reused by the Hill tracker)
        self._band = None  # Hessenberg entry positions of the large-model condensation

    def matrices(self, V: float):
        """``(Q, dQ/dV, q_n, dq_n/dV)`` at V [m/s]; the last speed's are cached (Newton, Hill and the
        reconstruction of one point all ask for the same V)."""
        if self._mat_V is not None and self._mat_V[0] == V:
            return self._mat_V[1]
        sys_ = self.system
        if self._Qc is not None:
            Q = (self._Qflat @ V ** self._pow).reshape(self.n, self.n)
            dQ = (self._dQflat @ V ** self._pow[: self._dQflat.shape[1]]).reshape(self.n, self.n)
        else:
            Q, dQ = sys_.Q(V), sys_.dQ_dV(V)
        if self._qn_const:
            qn, dqn = sys_.q_n_const, None
        else:
            qn, dqn = sys_.q_n(V), sys_.dq_n_dV(V)
        out = (Q, dQ, qn, dqn)
        self._mat_V = (float(V), out)
        return out

    # ------------------------------------------------------------ condensation
    def condense(self, omega: float, V: float) -> Condensation:
        """Bordered condensation of every harmonic at (omega [rad/s], V [m/s])."""
        n = self.n
        Q, dQ, qn, dqn = self.matrices(V)
        # large linear parts: one Hessenberg reduction per speed, O(n^2) per harmonic (None at a singular shift)
        hess = self._condense_hessenberg(omega, Q, qn) if n >= HESSENBERG_STATE else None
        if hess is not None:
            Y, W, Bn = hess
        else:  # the bordered matrices
            B = self._B
            np.subtract(omega * self._ikI, Q, out=B[:, :n, :n])
            if not self._qn_const:
                B[:, :n, n:] = -qn
            if n + self.m > LARGE_STATE:  # one LU per harmonic, m columns and m rows only
                Y, W, Bn = self._condense_lu(B)
            else:
                Binv = np.linalg.inv(B)
                Y = Binv[:, :n, n:]
                W = Binv[:, n:, n:]
                Bn = Binv[:, n:, :n]  # (H+1, m, n)
        if self.m == 1:  # the same products on vectors: (H+1, n) rows, one (3, H+1) array for residual()
            y, bn = Y[:, :, 0], Bn[:, 0, :]
            w3 = np.empty((3, self.harmonics + 1), dtype=complex)
            w3[0] = W[:, 0, 0]
            np.multiply(self._ik1, np.einsum("kn,kn->k", bn, y), out=w3[1])
            rhs = y @ dQ.T
            if not self._qn_const:
                rhs += W[:, 0, :] * dqn[:, 0]
            np.einsum("kn,kn->k", bn, rhs, out=w3[2])
            return Condensation(omega, V, Y, W, w3[1][:, None, None], w3[2][:, None, None], w3)
        dW_domega = self._ik3 * (Bn @ Y)
        rhs = dQ @ Y
        if not self._qn_const:
            rhs = rhs + dqn @ W
        dW_dV = Bn @ rhs
        return Condensation(omega, V, Y, W, dW_domega, dW_dV)

    def _condense_lu(self, B):
        """``Y, W`` (the last m columns of ``B_k^-1``) and ``B_k^-1[n:, :n]`` (its last m rows) from one
        LU factorisation of each bordered matrix: 2/3 (n+m)^3 per harmonic instead of the 2 (n+m)^3 of
        the full inverse (the full inverse is kept for small models, whose results it defines)."""
        import scipy.linalg  # lazy: large models only (its import costs 0.19 s, the small models' whole branch)

        n, m = self.n, self.m
        K = B.shape[0]
        e = np.zeros((n + m, m), dtype=complex)
        e[n:] = np.eye(m)
        Y = np.empty((K, n, m), dtype=complex)
        W = np.empty((K, m, m), dtype=complex)
        Bn = np.empty((K, m, n), dtype=complex)
        for k in range(K):
            lu = scipy.linalg.lu_factor(B[k], check_finite=False)
            col = scipy.linalg.lu_solve(lu, e, check_finite=False)
            row = scipy.linalg.lu_solve(lu, e, trans=1, check_finite=False)  # B^T z = e: z^T are the last rows
            Y[k], W[k] = col[:n], col[n:]
            Bn[k] = row[:n].T
        return Y, W, Bn

    def _condense_hessenberg(self, omega: float, Q: np.ndarray, qn: np.ndarray):
        """``Y, W, B_k^-1[n:, :n]`` of every harmonic from one Hessenberg reduction ``Q = U Hs U^T``.

        The bordered matrix is ``B_k = diag(U, I) Bh_k diag(U^T, I)`` with ``Bh_k = [[i k omega I - Hs, -U^T q_n],
        [E_v U, 0]]``, whose columns have their nonzeros on the diagonal, the subdiagonal and the m border rows: its
        LU with partial pivoting and the solves for the last m columns of ``Bh_k^-1`` and ``Bh_k^-T`` cost O(n^2)
        (compiled, :mod:`flutterlab.hbm._hessenberg`), and ``Y = U Bh^-1[:n, n:]``, ``W = Bh^-1[n:, n:]``,
        ``B_k^-1[n:, :n] = Bh^-1[n:, :n] U^T``.

        Without the kernel, the Schur complement on ``A_k = i k omega I - Q``: ``W_k = R_k^-1``, ``Y_k = A_k^-1 q_n
        W_k`` and ``B_k^-1[n:, :n] = -W_k E_v A_k^-1`` with the receptance ``R_k = E_v A_k^-1 q_n``, from LAPACK's
        banded LU of the shifted Hessenberg matrices (:meth:`_shifted_solves_banded`); that route returns None (the
        caller then uses the dense bordered LU) when a shifted matrix is singular or so nearly singular that it would
        lose digits the bordered form keeps (the Hopf point's k = 1, a structural zero at k = 0).  The compiled
        bordered route returns None only where the bordered matrix itself is singular.
        """
        import scipy.linalg  # lazy: large models only

        try:  # built by `pip install` (setup.py); optional
            from ._hessenberg import bordered_solves
        except ImportError:  # pragma: no cover - an install without a C compiler
            bordered_solves = None

        n, m, K = self.n, self.m, self.harmonics + 1
        Hs, U = scipy.linalg.hessenberg(Q, calc_q=True)
        Uq = U.T @ qn  # (n, m)
        EU = U[self.system.nl_state_index]  # E_v U (m, n)
        bordered = bordered_solves is not None and _COMPILED
        if bordered:
            out = bordered_solves(Hs, float(omega), K, Uq, np.ascontiguousarray(EU.T))
            if out is None:
                return None
            Yh, Xh = out  # (K, n + m, m): the last m columns of Bh^-1 and of Bh^-T
            if not (np.isfinite(Yh).all() and np.isfinite(Xh).all()):
                return None
            W = Yh[:, n:, :]
            Z, X = Yh[:, :n, :], Xh[:, :n, :]
        else:
            Z, X = self._shifted_solves_banded(Hs, omega, Uq, EU)
            if Z is None or not (np.isfinite(Z).all() and np.isfinite(X).all()):
                return None
            scale = float(np.abs(Hs).sum(axis=1).max()) or 1.0
            if float(np.abs(Z).max()) * scale > 1e10 * float(np.abs(Uq).max() or 1.0):
                return None  # nearly singular shift: the bordered form stays regular, this one does not
            try:
                W = np.linalg.inv(EU @ Z)  # the inverse receptances (K, m, m)
            except np.linalg.LinAlgError:
                return None
        # U z_k and U x_k of every harmonic in one real product: [Re Z, Im Z, Re X, Im X] as (n, 4 K m) columns
        km = K * m
        S = np.empty((n, 4 * km))
        Zt, Xt = Z.transpose(1, 0, 2).reshape(n, km), X.transpose(1, 0, 2).reshape(n, km)
        S[:, :km], S[:, km:2 * km], S[:, 2 * km:3 * km], S[:, 3 * km:] = Zt.real, Zt.imag, Xt.real, Xt.imag
        P = U @ S
        UZ = (P[:, :km] + 1j * P[:, km:2 * km]).reshape(n, K, m).transpose(1, 0, 2)  # (K, n, m)
        UX = (P[:, 2 * km:3 * km] + 1j * P[:, 3 * km:]).reshape(n, K, m).transpose(1, 0, 2)
        if bordered:
            return UZ, W, UX.transpose(0, 2, 1)
        return UZ @ W, W, -W @ UX.transpose(0, 2, 1)

    def _shifted_solves_banded(self, Hs, omega, Uq, EU):
        """``(Z, X)`` (K, n, m): the solutions of ``(i k omega I - Hs) z_k = U^T q_n`` and ``(i k omega I - Hs)^T x_k =
        (E_v U)^T`` by LAPACK's banded LU (zgbtrf, kl = 1, ku = n - 1; the path without the compiled kernel), or
        ``(None, None)`` at a singular shift."""
        from scipy.linalg.lapack import zgbtrf, zgbtrs

        n, m, K = self.n, self.m, self.harmonics + 1
        if self._band is None:  # positions of the Hessenberg entries (i <= j + 1), once per problem
            self._band = np.nonzero(np.triu(np.ones((n, n), dtype=bool), -1))
        i, j = self._band
        ab0 = np.zeros((n + 2, n), dtype=complex)  # LAPACK band storage
        ab0[n + i - j, j] = -Hs[i, j]
        Uqc, EUt = Uq.astype(complex), EU.T.astype(complex)
        Z = np.empty((K, n, m), dtype=complex)
        X = np.empty((K, n, m), dtype=complex)
        for k in range(K):
            ab = ab0.copy()
            ab[n] += 1j * k * omega
            lu, piv, info = zgbtrf(ab, 1, n - 1)
            if info != 0:
                return None, None
            Z[k], info1 = zgbtrs(lu, 1, n - 1, Uqc, piv)
            X[k], info2 = zgbtrs(lu, 1, n - 1, EUt, piv, trans=1)
            if info1 or info2:
                return None, None
        return Z, X

    def _real_operator(self, Wc: np.ndarray) -> np.ndarray:
        """Real (M x M) matrix of the complex harmonic blocks ``Wc`` (H+1, m, m).

        Block k >= 1 acting on ``[c_k; s_k]`` is ``[[Wr, Wi], [-Wi, Wr]]``; k = 0 is ``W_0`` (real).
        """
        m, H = self.m, self.harmonics
        R = 2 * H + 1
        if m == 1:
            L = np.zeros(R * R)
            w = Wc[:, 0, 0]
            L[0] = w[0].real
            L[self._cc] = w[1:].real
            L[self._ss] = w[1:].real
            L[self._cs] = w[1:].imag
            L[self._sc] = -w[1:].imag
            return L.reshape(R, R)
        L4 = np.zeros((R, m, R, m))
        L4[0, :, 0, :] = Wc[0].real
        c = np.arange(1, R, 2)
        sidx = c + 1
        Wr, Wi = Wc[1:].real, Wc[1:].imag
        L4[c, :, c, :] = Wr
        L4[c, :, sidx, :] = Wi
        L4[sidx, :, c, :] = -Wi
        L4[sidx, :, sidx, :] = Wr
        return L4.reshape(self.size, self.size)

    def _apply_real(self, Wc: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``_real_operator(Wc) @ a.ravel()`` without forming the matrix; a (2H+1, m).

        In complex form this is ``W_k ahat_k`` with ``ahat_k = c_k - i s_k``.
        """
        ahat = np.empty((self.harmonics + 1, self.m), dtype=complex)
        ahat[0] = a[0]
        ahat[1:] = a[1::2] - 1j * a[2::2]
        if self.m == 1:
            prod = Wc[:, 0, 0] * ahat[:, 0]
            prod = prod[:, None]
        else:
            prod = np.einsum("kij,kj->ki", Wc, ahat)
        out = np.empty_like(a)
        out[0] = prod[0].real
        out[1::2] = prod[1:].real
        out[2::2] = -prod[1:].imag
        return out

    # --------------------------------------------------------------------- AFT
    def aft(self, a: np.ndarray, jacobian: bool = True):
        """Fourier coefficients of the nonlinear force, ``F`` (2H+1, m), and ``dF/da`` (M, M).

        Alternating frequency-time scheme (thesis §3.2.2): synthesise ``x_n(t_j) = E a``,
        evaluate ``f_nl`` and ``df_nl/dx_n`` pointwise, project back with ``P``.  The Jacobian
        is harmonic-major: row ``r*m + i``, column ``c*m + j``.
        """
        E, P = self.basis.E, self.basis.P
        x = E @ a  # (nt, m)
        if not jacobian:
            return P @ self.system.f_nl(x.T).T, None
        f, df = self.system.f_and_df_nl(x.T)  # (m, nt), (m, m, nt)
        self._df_last = (a.copy(), df)
        F = P @ f.T
        if self.m == 1:
            J = P @ (df[0, 0][:, None] * E)
        else:
            # P diag(df_ij) E for every pair (i, j) as one batched product (einsum's path search
            # with optimize=True cost more than the product itself on these sizes)
            m, R = self.m, P.shape[0]
            J = ((P * df[:, :, None, :]) @ E).transpose(2, 0, 3, 1).reshape(R * m, R * m)
        return F, J

    def remember_aft(self, a: np.ndarray, df: np.ndarray) -> None:
        """Keep ``df_nl/dx_n`` samples (m, m, n_time) of the orbit ``a`` for :meth:`df_samples` (the compiled
        corrector evaluates the AFT itself and hands its last samples over)."""
        self._df_last = (self.split(a).copy(), df)

    def remember_matrices(self, V: float, matrices: tuple) -> None:
        """Keep ``(Q, dQ/dV, q_n, dq_n/dV)`` of speed V [m/s] for :meth:`matrices` (the compiled corrector evaluates
        Q(V) from its coefficients itself and hands the converged point's over)."""
        self._mat_V = (float(V), matrices)

    def df_samples(self, a: np.ndarray) -> np.ndarray:
        """``df_nl/dx_n`` (m, m, n_time) at the AFT samples of the orbit ``a`` (2H+1, m).

        The samples of the last :meth:`aft` with a Jacobian are reused when ``a`` is the same orbit
        (bit for bit): the Hill tracker asks for the converged point's, which Newton just evaluated.
        """
        a = self.split(a)
        last = self._df_last
        if last is not None and last[0].shape == a.shape and last[0].tobytes() == a.tobytes():  # bit for bit
            return last[1]
        return self.system.df_nl((self.basis.E @ a).T)

    # ---------------------------------------------------------------- residual
    def split(self, u: np.ndarray) -> np.ndarray:
        """Unknown vector (M,) -> coefficients (2H+1, m)."""
        return np.asarray(u, dtype=float).reshape(2 * self.harmonics + 1, self.m)

    def residual(self, a: np.ndarray, omega: float, V: float, jacobian: bool = True):
        """Condensed residual ``R`` (M,) and its Jacobian ``[dR/da, dR/domega, dR/dV]`` (M, M+2).

        ``a`` has shape (2H+1, m) or (M,).  Returns ``(R, J, cond, dF)`` where ``cond`` is the
        :class:`Condensation` and ``dF`` the AFT Jacobian (reused by the Hill matrix).
        """
        a = self.split(a)
        cond = self.condense(omega, V)
        F, dF = self.aft(a, jacobian)
        if self.m == 1 and jacobian:  # the three products W a, dW/domega a, dW/dV a at once
            W3 = cond.w3  # (3, H+1): W, dW/domega, dW/dV of the single nonlinear DoF
            a0 = a[:, 0]
            ahat = np.empty(self.harmonics + 1, dtype=complex)
            ahat[0] = a0[0]
            ahat.real[1:] = a0[1::2]
            ahat.imag[1:] = a0[2::2]
            ahat.imag[1:] *= -1.0
            P3 = W3 * ahat
            out = np.empty((3, self.size))
            out[:, 0] = P3[:, 0].real
            out[:, 1::2] = P3[:, 1:].real
            out[:, 2::2] = P3[:, 1:].imag
            out[:, 2::2] *= -1.0
            M = self.size
            J = np.empty((M, M + 2))
            np.negative(dF, out=J[:, :M])
            w = W3[0]
            J.reshape(-1)[self._jpos] += np.concatenate([w[:1].real, w[1:].real, w[1:].real, w[1:].imag, -w[1:].imag])
            J[:, M:] = out[1:].T
            return out[0] - F[:, 0], J, cond, dF
        R = (self._apply_real(cond.W, a) - F).ravel()
        if not jacobian:
            return R, None, cond, None
        J = np.empty((self.size, self.size + 2))
        J[:, : self.size] = self._real_operator(cond.W) - dF
        J[:, self.size] = self._apply_real(cond.dW_domega, a).ravel()
        J[:, self.size + 1] = self._apply_real(cond.dW_dV, a).ravel()
        return R, J, cond, dF

    # --------------------------------------------------------- reconstruction
    def full_state(self, a: np.ndarray, cond: Condensation) -> np.ndarray:
        """Full-state real coefficients (2H+1, 2N) from the nonlinear DoFs' ones: ``Xhat_k = Y_k ahat_k``."""
        ahat = to_complex(self.split(a))  # (H+1, m)
        if self.m == 1:
            Xhat = cond.Y[:, :, 0] * ahat
        else:
            Xhat = np.einsum("knm,km->kn", cond.Y, ahat)
        return to_real(Xhat)

    def full_state_residual(self, Xr: np.ndarray, omega: float, V: float) -> np.ndarray:
        """Uncondensed residual ``i k omega Xhat_k - Q Xhat_k - q_n Fhat_k`` in real form (2H+1, 2N).

        A cross-check of the condensation (thesis Eq 3.9 on all states).
        """
        Xr = np.asarray(Xr, dtype=float)
        if Xr.shape != (2 * self.harmonics + 1, self.n):
            raise ShapeError(f"full-state coefficients must have shape {(2 * self.harmonics + 1, self.n)}, got {Xr.shape}")
        sys = self.system
        Q, qn = sys.Q(V), sys.q_n(V)
        F, _ = self.aft(Xr[:, sys.nl_state_index], jacobian=False)
        Xd = omega * (self.basis.D @ Xr)  # coefficients of X'
        return Xd - Xr @ Q.T - F @ qn.T
