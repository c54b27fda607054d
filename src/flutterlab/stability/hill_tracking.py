"""Hill's method along a branch by root tracking of the Hill characteristic polynomial.

The 2N Floquet exponents picked by the dense Hill method (:func:`hill_stability`, central-
harmonic sorting) move continuously along a branch.  Between consecutive points they are
re-converged as roots of ``p(s) = det(s I - Hill)`` with the Aberth-Ehrlich iteration, without
forming or factorising the 2N(2H+1) Hill matrix:

    p(s) = prod_k det((s + i k omega) I - Q) * det(I - T_G D_R(s))            (determinant lemma)

in the complex exponential basis ``k = -H..H``, where ``T_G`` is the block-Toeplitz matrix of
the Fourier coefficients ``G_l`` of ``df_nl/dx_n(t)`` on the LCO (size m(2H+1)) and
``D_R(s) = blockdiag_k R(s + i k omega)`` with the receptance ``R(s) = E_v (s I - Q)^-1 q_n``.
Its logarithmic derivative, ``sum_{k,i} 1/(s + i k omega - nu_i) - tr((I - T_G D_R)^-1 T_G D_R')``
(``nu_i`` the eigenvalues of Q), costs one m(2H+1) complex solve.  Each tracked root is
updated by ``s_i <- s_i - 1 / (p'/p(s_i) - sum_{j != i} 1/(s_i - s_j))``, which keeps the roots
apart (important near folds, where a critical exponent meets the trivial one).

This is the same truncated Hill eigenproblem as the dense method (the Galerkin matrix of the AFT
equals ``T_G`` built from the same time samples), so the exponents agree to rounding; the
tracker falls back to the dense method, and re-seeds from it, at the first point, every
``verify_every`` points, and whenever a root fails to converge, two roots merge or a root moves
by more than ``max_move * omega`` (a jump to a shifted copy).
"""

from __future__ import annotations

import numpy as np

from .floquet import Floquet, from_exponents
from .hill import CLASS_TOL_IM, CLASS_TOL_RE, hill_stability

__all__ = ["HillTracker"]


class HillTracker:
    """Floquet exponents by Hill's method, tracked from point to point (see module docstring)."""

    def __init__(self, problem, verify_every: int = 50, tol: float = 1e-10, max_iter: int = 12,
                 max_move: float = 0.2, sorting: str = "imag"):
        self.sorting = sorting
        self.problem = problem
        self.verify_every = int(verify_every)
        self.tol = tol
        self.max_iter = max_iter
        self.max_move = max_move
        self._lam = None
        self._lam_prev = None
        self._hist = []
        self._s = None
        self._since_dense = 0
        self.n_dense = 0
        self.n_tracked = 0
        H, m = problem.harmonics, problem.m
        self._kc = np.arange(-H, H + 1)  # complex harmonic indices
        nt = problem.n_time
        theta = 2 * np.pi * np.arange(nt) / nt
        self._l = np.arange(-2 * H, 2 * H + 1)
        self._fourier = np.exp(-1j * np.outer(self._l, theta)) / nt  # (4H+1, nt)
        kk = self._kc[:, None] - self._kc[None, :]  # k - j
        self._toep_idx = kk + 2 * H

    def reset(self):
        self._lam = None
        self._lam_prev = None
        self._hist = []

    # ------------------------------------------------------------------ pieces
    def _setup(self, a, omega, V):
        p = self.problem
        sys = p.system
        H, m = p.harmonics, p.m
        x = p.basis.E @ p.split(a)  # (nt, m)
        df = sys.df_nl(x.T)  # (m, m, nt)
        G = np.einsum("lt,ijt->lij", self._fourier, df)  # (4H+1, m, m)
        TG = G[self._toep_idx]  # (2H+1, 2H+1, m, m): block (k, j) = G_{k-j}
        TG = TG.transpose(0, 2, 1, 3).reshape((2 * H + 1) * m, (2 * H + 1) * m)
        Q, qn = sys.Q(V), sys.q_n(V)
        nu, Phi = np.linalg.eig(Q)
        Cm = Phi[sys.nl_state_index]  # E_v Phi (m, n)
        Bm = np.linalg.solve(Phi, qn)  # Phi^-1 q_n (n, m)
        return TG, nu, Cm, Bm

    def _logderiv(self, s, omega, TG, nu, Cm, Bm):
        """p'(s)/p(s) for the Hill characteristic polynomial."""
        m = Cm.shape[0]
        inv = 1.0 / (s + 1j * omega * self._kc[:, None] - nu[None, :])  # (2H+1, n)
        M = TG.shape[0]
        if m == 1:
            r = Cm[0] * Bm[:, 0]  # residues of the scalar receptance
            R = inv @ r
            dR = -(inv * inv) @ r
            A = np.eye(M) - TG * R[None, :]
            X = np.linalg.solve(A, TG)
            return inv.sum() - np.dot(np.diagonal(X), dR)
        R = np.einsum("mi,ki,ij->kmj", Cm, inv, Bm)
        dR = -np.einsum("mi,ki,ij->kmj", Cm, inv * inv, Bm)
        K = len(self._kc)
        DR = np.zeros((M, M), dtype=complex)
        DdR = np.zeros((M, M), dtype=complex)
        for k in range(K):
            sl = slice(k * m, (k + 1) * m)
            DR[sl, sl] = R[k]
            DdR[sl, sl] = dR[k]
        A = np.eye(M) - TG @ DR
        X = np.linalg.solve(A, TG @ DdR)
        return inv.sum() - np.trace(X)

    def _logderiv_batch(self, svals, omega, TG, nu, Cm, Bm):
        """p'/p at several points at once (one batched solve; m = 1 only)."""
        inv = 1.0 / (svals[:, None, None] + 1j * omega * self._kc[None, :, None] - nu[None, None, :])  # (r, K, n)
        r = Cm[0] * Bm[:, 0]
        R = inv @ r  # (r, K)
        dR = -(inv * inv) @ r
        M = TG.shape[0]
        A = np.eye(M)[None] - TG[None] * R[:, None, :]
        X = np.linalg.solve(A, np.broadcast_to(TG, A.shape))
        diag = np.diagonal(X, axis1=1, axis2=2)
        return inv.sum(axis=(1, 2)) - np.sum(diag * dR, axis=1)

    # -------------------------------------------------------------------- api
    def __call__(self, a, omega: float, V: float, dF=None, s: float | None = None) -> Floquet:
        """Multipliers at the LCO ``a`` (omega rad/s, V m/s); ``s`` its arclength (for the predictor)."""
        self._s = s
        p = self.problem
        if self._lam is None or self._since_dense >= self.verify_every:
            return self._dense(a, omega, V, dF)
        try:
            lam = self._track(a, omega, V)
        except (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError):
            lam = None
        if lam is None:
            return self._dense(a, omega, V, dF)
        self._lam_prev, self._lam = self._lam, lam
        self._hist.append((self._s, lam))
        self._hist = self._hist[-3:]
        self._since_dense += 1
        self.n_tracked += 1
        return from_exponents(lam, 2 * np.pi / omega, "hill")

    def _dense(self, a, omega, V, dF):
        p = self.problem
        if dF is None:
            dF = p.aft(p.split(a))[1]
        fl = hill_stability(p, dF, omega, V, sorting=self.sorting)
        self._lam = np.asarray(fl.exponents, dtype=complex).copy()
        self._lam_prev = None
        self._hist = [(self._s, self._lam)]
        self._since_dense = 0
        self.n_dense += 1
        return fl

    def _predict(self):
        """Lagrange extrapolation in arclength from the last (up to 3) tracked points."""
        hist = [h for h in self._hist if h[0] is not None]
        if self._s is None or len(hist) < 2 or len(hist) != len(self._hist):
            if self._lam_prev is not None and self._s is None:
                return 2 * self._lam - self._lam_prev
            return None
        ss = np.array([h[0] for h in hist])
        if np.any(np.diff(ss) <= 0) or self._s <= ss[-1]:
            return None
        pred = np.zeros_like(self._lam)
        for j, (sj, lj) in enumerate(hist):
            w = 1.0
            for k, (sk, _) in enumerate(hist):
                if k != j:
                    w *= (self._s - sk) / (sj - sk)
            pred = pred + w * lj
        return pred

    def _track(self, a, omega, V):
        TG, nu, Cm, Bm = self._setup(a, omega, V)
        lam = self._lam.copy()
        start = lam.copy()
        pred = self._predict()
        if pred is not None and np.all(np.abs(pred - lam) < 0.05 * omega):
            lam = pred
        n = len(lam)
        scale = max(omega, 1.0)
        done = np.zeros(n, dtype=bool)
        last = np.full(n, np.inf)
        self.iterations = 0
        with np.errstate(divide="raise", invalid="raise", over="raise"):
            for _ in range(self.max_iter):
                self.iterations += 1
                new = lam.copy()
                idx = np.flatnonzero(~done)
                if Cm.shape[0] == 1:
                    gs = self._logderiv_batch(lam[idx], omega, TG, nu, Cm, Bm)
                else:
                    gs = np.array([self._logderiv(lam[i], omega, TG, nu, Cm, Bm) for i in idx])
                diff = lam[idx, None] - lam[None, :]
                diff[np.arange(len(idx)), idx] = np.inf  # exclude j = i
                sep = np.sum(1.0 / diff, axis=1)
                for g, sp, i in zip(gs, sep, idx):
                    step = 1.0 / (g - sp)
                    new[i] = lam[i] - step
                    a_step = abs(step)
                    # converged: a tiny step, or a small step that shrank superlinearly (Aberth is
                    # cubic: the remaining error is ~ step^3 / previous^2)
                    isolated = np.min(np.abs(diff[list(idx).index(i)])) > 1e-2 * scale
                    if a_step < self.tol * scale or (isolated and a_step < 1e-6 * scale and a_step < 1e-3 * last[i]):
                        done[i] = True
                    last[i] = a_step
                lam = new
                if done.all():
                    break
            else:
                return None
        # sanity: roots distinct, none jumped to a shifted copy
        if np.any(np.abs(lam - start) > self.max_move * omega):
            return None
        d = np.abs(lam[:, None] - lam[None, :]) + np.eye(n) * 1e300
        if d.min() < 1e-7 * scale:
            return None
        if not np.all(np.isfinite(lam)):
            return None
        # one exponent per class modulo i omega: a conjugate pair whose members sit at +-i omega
        # is one multiplier counted twice (a complex pair of multipliers has just become real)
        dd = (lam[:, None] - lam[None, :]) / omega
        kk = np.round(dd.imag)
        same = (np.abs(dd.real) < CLASS_TOL_RE) & (np.abs(dd.imag - kk) < CLASS_TOL_IM) & (kk != 0)
        if same.any():
            return None
        return lam
