"""Second derivatives of the condensed harmonic-balance residual (for the fold condition's gradient).

The condensed residual (:mod:`flutterlab.hbm.residual`) is ``R(a, omega, V; p) = W(omega, V; p) a - F(a; p)``
with ``W_k`` the ``[n:, n:]`` block of ``G_k = B_k^-1``, ``B_k = [[i k omega I - Q, -q_n], [E_v, 0]]``.
With ``D_theta = dB/dtheta`` (``D_omega = diag(i k I, 0)``, ``D_V = [[-Q', -q_n'], [0, 0]]``,
``D_p = [[-dQ/dp, -dq_n/dp], [0, 0]]``), all constant in the other variables,

    dW/dtheta        = -(G D_theta G)[n:, n:]
    d2W/dtheta dphi  =  (G D_theta G D_phi G + G D_phi G D_theta G)[n:, n:].

The AFT part: ``d(dF/da . v)/da = P diag(d^2 f_nl/dx_n^2 (t_j) . E v) E`` (exact for polynomials
with the exact sample count, like the first derivative).

``fold_gradient_terms`` returns ``d(J v)/d[a, omega, V, p]`` for ``J = [dR/da, dR/domega]`` and a
direction ``v = [v_a, v_omega]``: the gradient of the minimally augmented fold function
``g`` is ``-w^T d(J v)/du`` (Govaerts, Numerical Methods for Bifurcations of Dynamical
Equilibria, SIAM 2000, §4.3; MATCONT's limit-point-of-cycles test function).
"""

from __future__ import annotations

import numpy as np

from ..models.nonlinearity import Polynomial

__all__ = ["second_derivatives", "d2f_samples", "fold_gradient_terms"]


def d2f_samples(system, x: np.ndarray) -> np.ndarray:
    """``d^2 f_i / dx_j dx_k`` at samples ``x`` (m, nt): shape (m, m, m, nt).

    Exact for :class:`Polynomial` nonlinearities; central differences of the analytic Jacobian
    (step 1e-6 of the signal's range, at least 1e-9) for any other.
    """
    m, nt = x.shape
    out = np.zeros((m, m, m, nt))
    nd = system.nonlinear_dofs
    for nl in system.nonlinearities:
        idx = [nd.index(d) for d in nl.dofs]
        xs = x[idx]
        if isinstance(nl, Polynomial):
            i = idx[0]
            c = nl._dense_coefficients
            d2 = np.zeros(nt)
            for k in range(len(c) - 1, 1, -1):
                d2 = d2 * xs[0] + k * (k - 1) * c[k]
            # Horner above evaluates sum_k k(k-1) c_k x^(k-2)
            out[i, i, i] += d2
            continue
        h = max(1e-6 * float(np.ptp(xs)) if xs.size else 0.0, 1e-9)
        for c_ in range(len(idx)):
            e = np.zeros_like(xs)
            e[c_] = h
            dJ = (nl.jacobian(xs + e) - nl.jacobian(xs - e)) / (2 * h)  # (k, k, nt)
            for a_, ia in enumerate(idx):
                for b_, ib in enumerate(idx):
                    out[ia, ib, idx[c_]] += dJ[a_, b_]
    return out


def second_derivatives(problem, omega: float, V: float, dmat_p=None):
    """Condensation with first and second derivatives at (omega [rad/s], V [m/s]).

    Returns a dict of complex arrays (H+1, m, m): ``W, W_w, W_V, W_ww, W_wV`` and, when
    ``dmat_p = (dQ/dp, dq_n/dp)`` is given, ``W_p, W_wp``; plus ``Y`` (H+1, n, m).
    """
    n = problem.n
    Q, dQ, qn, dqn = problem.matrices(V)
    H = problem.harmonics
    k = np.arange(H + 1)
    B = np.zeros((H + 1, n + problem.m, n + problem.m), dtype=complex)
    B[:, n:, :n] = problem._Ev
    B[:, :n, :n] = omega * problem._ikI - Q
    B[:, :n, n:] = -qn
    G = np.linalg.inv(B)
    r = G[:, n:, :]  # (H+1, m, n+m)
    c = G[:, :, n:]  # (H+1, n+m, m)
    ik = (1j * k)[:, None, None]
    out = {"W": G[:, n:, n:], "Y": G[:, :n, n:]}
    rn, cn = r[:, :, :n], c[:, :n, :]
    Gnn = G[:, :n, :n]
    out["W_w"] = -ik * (rn @ cn)
    Pv = np.concatenate([-dQ, -(dqn if dqn is not None else np.zeros_like(qn))], axis=1)  # (n, n+m)
    DVc = Pv @ c  # (H+1, n, m): top block of D_V c
    out["W_V"] = -(rn @ DVc)
    out["W_ww"] = 2.0 * (ik ** 2) * (rn @ Gnn @ cn)
    rDV = rn @ Pv  # (H+1, m, n+m)
    out["W_wV"] = ik * (rn @ (Gnn @ DVc)) + ik * (rDV @ (G[:, :, :n] @ cn))
    if dmat_p is not None:
        dQp, dqnp = dmat_p
        Pp = np.concatenate([-dQp, -dqnp], axis=1)
        Dpc = Pp @ c
        out["W_p"] = -(rn @ Dpc)
        rDp = rn @ Pp
        out["W_wp"] = ik * (rn @ (Gnn @ Dpc)) + ik * (rDp @ (G[:, :, :n] @ cn))
    return out


def apply_real(problem, Wc: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Real form of ``W_k ahat_k`` for coefficients a (M,), flattened (M,)."""
    return problem._apply_real(Wc, problem.split(a)).ravel()


def fold_gradient_terms(problem, a, omega, V, v, derivs, dF_p_jac=None):
    """``d(J v)/d[a, omega, V, p]`` (M, M+3) with ``J = [dR/da, dR/domega]`` and v = [v_a, v_omega].

    ``derivs`` from :func:`second_derivatives`; ``dF_p_jac`` = d(dF/da)/dp (M, M) for a nonlinear
    parameter (None otherwise).
    """
    M = problem.size
    va, vw = v[:M], float(v[M])
    aa = problem.split(a)
    basis = problem.basis
    x = basis.E @ aa  # (nt, m)
    ev = basis.E @ problem.split(va)  # (nt, m)
    d2 = d2f_samples(problem.system, x.T)  # (m, m, m, nt)
    T = np.einsum("ijkt,tj->ikt", d2, ev)  # (m, m, nt)
    if problem.m == 1:
        dJva_da = basis.P @ (T[0, 0][:, None] * basis.E)
    else:
        dJva_da = np.einsum("rt,ikt,tc->rick", basis.P, T, basis.E, optimize=True).reshape(M, M)
    out = np.zeros((M, M + 3))
    out[:, :M] = -dJva_da + vw * problem._real_operator(derivs["W_w"])
    out[:, M] = apply_real(problem, derivs["W_w"], va) + vw * apply_real(problem, derivs["W_ww"], a)
    out[:, M + 1] = apply_real(problem, derivs["W_V"], va) + vw * apply_real(problem, derivs["W_wV"], a)
    if "W_p" in derivs:
        out[:, M + 2] = apply_real(problem, derivs["W_p"], va) + vw * apply_real(problem, derivs["W_wp"], a)
    elif dF_p_jac is not None:
        out[:, M + 2] = -dF_p_jac @ va
    return out
