"""A Goland-type cantilever wing as a 50-mode modal model with tabulated GAFs (an example generator).

Structure: a uniform cantilever beam (Euler-Bernoulli bending + St-Venant torsion, Hermite cubic
bending and linear torsion finite elements, consistent mass with the bending-torsion inertial
coupling ``S_alpha = m x_alpha b``), with the Goland wing's properties (Goland 1945, J. Appl. Mech.
12:A197; as tabulated by Patil, Hodges & Cesnik 2001): semi-span 6.096 m, chord 1.8288 m (b = 0.9144 m),
elastic axis at 33 % chord (a = -0.34), centre of gravity at 43 % chord, m = 35.71 kg/m,
I_alpha = 8.64 kg m, EI = 9.77e6 N m^2, GJ = 0.987e6 N m^2, no structural damping.

Aerodynamics: Theodorsen's unsteady strip theory (Theodorsen 1935, NACA Report 496) of every
section, integrated over the span with the element shape functions and projected on the
``n_modes`` lowest mass-normalised modes: ``Q(ik)`` (N x N complex) with ``f = q Q(ik) eta``,
``q = rho V^2 / 2``, tabulated at reduced frequencies ``k = omega b / V``.  Theodorsen's C(k) is
not rational, so the rational approximations of :mod:`flutterlab.models.tabulated` have a real fit
error to report.  Units SI; heave positive down, pitch positive nose up (Theodorsen's signs).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import eigh
from scipy.special import hankel2

__all__ = ["GOLAND", "theodorsen", "goland_modal"]

GOLAND = dict(span=6.096, b=0.9144, a=-0.34, x_alpha=0.2, m=35.71, I_alpha=8.64, EI=9.77e6, GJ=0.987e6)

#: reduced frequencies of the shipped tables (8, denser at low k where C(k) varies most)
K_TABLE = (0.0, 0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0)


def theodorsen(k):
    """Theodorsen's function C(k) = H1(k) / (H1(k) + i H0(k)) (second-kind Hankel), C(0) = 1."""
    k = np.asarray(k, dtype=float)
    out = np.ones(k.shape, dtype=complex)
    nz = k > 0
    h1, h0 = hankel2(1, k[nz]), hankel2(0, k[nz])
    out[nz] = h1 / (h1 + 1j * h0)
    return out


def section_gaf(k, b, a):
    """Section matrix ``S(k)`` (2 x 2): ``[F_h; M_alpha] = q S(k) [h; alpha]`` per unit span
    (h in m positive down, alpha in rad nose up; F_h = -lift)."""
    C = complex(theodorsen(np.array([k]))[0])
    ik = 1j * k
    pi = np.pi
    # Theodorsen per unit span: L = rho V^2 (L_h h + L_a alpha), M_alpha = rho V^2 (M_h h + M_a alpha)
    # with h'' = -(k V / b)^2 h etc. for harmonic motion (h in m, alpha in rad)
    L_h = -pi * k ** 2 + 2 * pi * C * ik
    L_a = pi * b * (ik + a * k ** 2) + 2 * pi * C * b * (1 + (0.5 - a) * ik)
    M_h = -pi * b * a * k ** 2 + 2 * pi * b * (a + 0.5) * C * ik
    M_a = (-pi * b ** 2 * (0.5 - a) * ik + pi * b ** 2 * (0.125 + a ** 2) * k ** 2
           + 2 * pi * b ** 2 * (a + 0.5) * C * (1 + (0.5 - a) * ik))
    return 2.0 * np.array([[-L_h, -L_a], [M_h, M_a]])  # F = q S x, q = rho V^2 / 2


def _assemble(n_el, p):
    L = p["span"] / n_el
    n_nodes = n_el + 1
    ndof = 3 * n_nodes  # w, w', theta per node
    K = np.zeros((ndof, ndof))
    M = np.zeros((ndof, ndof))
    gp, gw = np.polynomial.legendre.leggauss(4)
    S = p["m"] * p["x_alpha"] * p["b"]
    shapes = []
    for e in range(n_el):
        idx = np.r_[3 * e: 3 * e + 6]
        ke = np.zeros((6, 6))
        me = np.zeros((6, 6))
        sh = []
        for xi, wq in zip(gp, gw):
            s = 0.5 * (xi + 1)
            jac = 0.5 * L
            Nw = np.array([1 - 3 * s ** 2 + 2 * s ** 3, L * (s - 2 * s ** 2 + s ** 3), 0,
                           3 * s ** 2 - 2 * s ** 3, L * (-s ** 2 + s ** 3), 0])
            Nw2 = np.array([(-6 + 12 * s), L * (-4 + 6 * s), 0, (6 - 12 * s), L * (-2 + 6 * s), 0]) / L ** 2
            Nt = np.array([0, 0, 1 - s, 0, 0, s])
            Nt1 = np.array([0, 0, -1, 0, 0, 1]) / L
            ke += wq * jac * (p["EI"] * np.outer(Nw2, Nw2) + p["GJ"] * np.outer(Nt1, Nt1))
            me += wq * jac * (p["m"] * np.outer(Nw, Nw) + S * (np.outer(Nw, Nt) + np.outer(Nt, Nw))
                              + p["I_alpha"] * np.outer(Nt, Nt))
            sh.append((idx, wq * jac, Nw, Nt))
        K[np.ix_(idx, idx)] += ke
        M[np.ix_(idx, idx)] += me
        shapes += sh
    free = np.arange(3, ndof)  # clamped root
    return K[np.ix_(free, free)], M[np.ix_(free, free)], shapes, free


def goland_modal(n_modes: int = 50, k_table=K_TABLE, n_el: int = 40, params: dict | None = None):
    """``(M, D, K, k, Q, omega)`` of the modal model: M = I, K = diag(omega^2), D = 0 (N x N) and
    the GAF tables Q (n_k, N, N) at ``k_table``; ``omega`` the natural frequencies in rad/s."""
    p = dict(GOLAND, **(params or {}))
    K, M, shapes, free = _assemble(n_el, p)
    if n_modes > K.shape[0]:
        raise ValueError(f"{n_el} elements give {K.shape[0]} DoFs < {n_modes} modes")
    w2, Phi = eigh(K, M, subset_by_index=[0, n_modes - 1])
    full = np.zeros((3 * (n_el + 1), n_modes))
    full[free] = Phi
    Q = []
    for k in k_table:
        Sk = section_gaf(k, p["b"], p["a"])
        A = np.zeros((n_modes, n_modes), dtype=complex)
        for idx, w, Nw, Nt in shapes:
            H = np.vstack([Nw @ full[idx], Nt @ full[idx]])  # (2, n_modes): h and alpha of each mode
            A += w * (H.T @ Sk @ H)
        Q.append(A)
    omega = np.sqrt(w2)
    return np.eye(n_modes), np.zeros((n_modes, n_modes)), np.diag(w2), np.array(k_table), np.array(Q), omega
