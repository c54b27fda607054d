"""First Lyapunov coefficient l1 of a Hopf (flutter) point: sub- or supercritical.

The first-order system ``X' = Q(V) X + q_n f_nl(E_v X)`` (thesis Eq 3.3) about the equilibrium
``X = 0`` has the Taylor expansion ``X' = A X + B(X, X)/2 + C(X, X, X)/6 + O(|X|^4)`` with

    A = Q(V) + q_n Df(0) E_v,
    B(x, y) = q_n D^2 f(0)[E_v x, E_v y],      C(x, y, z) = q_n D^3 f(0)[E_v x, E_v y, E_v z].

At a Hopf point ``A q = i omega q``, ``A^T p = -i omega p``, ``<p, q> = p^H q = 1``, Kuznetsov's
projection formula (Elements of Applied Bifurcation Theory, 3rd ed., Eq. 3.20) gives

    l1 = 1/(2 omega) Re[ <p, C(q, q, qbar)> - 2 <p, B(q, A^-1 B(q, qbar))>
                         + <p, B(qbar, (2 i omega I - A)^-1 B(q, q))> ].

Normalisation: the critical eigenvector ``q`` has the displacement entry of the first nonlinear
DoF equal to 1 (the :class:`flutterlab.linear.Crossing` convention; when the flutter mode does not
move that DoF, the nonlinear DoF moving most, reported as ``dof``), so ``l1`` is in
1/(s * unit^2) of that DoF (1/(s rad^2) for pitch) and the normal form
``dz/dt = lambda(V) z + c1 z|z|^2``, ``Re c1 = omega l1``, predicts the LCO born at the Hopf point
with first-harmonic amplitude in that DoF (``x_n = 2 Re(z q_n e^{i omega t})``)

    a1^2 = -4 Re(dlambda/dV) (V - V_H) / (omega l1)     (leading order in V - V_H).

``l1 > 0``: subcritical (unstable LCOs coexist with the stable equilibrium below an onset);
``l1 < 0``: supercritical; ``|l1|`` below ``rel_tol`` of the size of its terms: degenerate
(a Bautin point, or a nonlinearity without quadratic and cubic terms at 0 such as freeplay).

Derivatives of f: exact for :class:`flutterlab.models.nonlinearity.Polynomial` (``2 c_2``,
``6 c_3``); for any other nonlinearity a numerical fallback from central differences of its
analytic Jacobian with Richardson extrapolation (step ``fd_step`` in the DoF's units).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import ParameterError, check_finite
from ..linear import eig_left_right
from ..models.nonlinearity import Polynomial

__all__ = ["HopfCriticality", "lyapunov_coefficient", "hopf_criticality", "criticality_label",
           "nonlinear_derivatives", "normal_form_amplitude"]

#: relative size of l1 against its terms below which the Hopf point is called degenerate
DEGENERATE_TOL = 1e-8


@dataclass(frozen=True)
class HopfCriticality:
    """Criticality of one Hopf point.

    ``V`` (m/s) and ``omega`` (rad/s) of the crossing, ``l1`` the first Lyapunov coefficient
    (1/(s unit^2), eigenvector normalised to 1 on the first nonlinear DoF), ``criticality``
    ``"subcritical" | "supercritical" | "degenerate"``, ``dRe_dV`` the eigenvalue's crossing
    speed (1/m), ``direction`` +1 onset / -1 restabilisation, ``method`` ``"exact"`` (polynomial
    terms) or ``"numerical"`` (finite-difference fallback), ``amplitude_coefficient`` the
    normal-form ``a1^2 / (V - V_H) = -4 dRe_dV / (omega l1)`` (unit^2 s/m; nan if degenerate).
    """

    V: float
    omega: float
    l1: float
    criticality: str
    dRe_dV: float
    direction: int
    method: str
    amplitude_coefficient: float
    dof: str

    def to_dict(self) -> dict:
        return {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in asdict(self).items()}

    def normal_form_a1(self, V) -> np.ndarray:
        """Leading-order first-harmonic amplitude of the nonlinear DoF at speed(s) V (nan on the side without LCOs)."""
        x = self.amplitude_coefficient * (np.asarray(V, dtype=float) - self.V)
        with np.errstate(invalid="ignore"):
            return np.where(x >= 0, np.sqrt(np.abs(x)), np.nan)


def criticality_label(l1: float, scale: float, rel_tol: float = DEGENERATE_TOL) -> str:
    if not math.isfinite(l1) or abs(l1) <= rel_tol * scale:
        return "degenerate"
    return "subcritical" if l1 > 0 else "supercritical"


# ------------------------------------------------------------------ derivatives of f at 0
def nonlinear_derivatives(system, fd_step: float = 1e-3):
    """``(D1, D2, D3, method)``: derivatives of ``f_nl`` at ``x_n = 0``.

    ``D1[i, j] = df_i/dx_j``, ``D2[i, j, k]``, ``D3[i, j, k, l]`` (units of force per DoF unit^k).
    Exact for polynomial nonlinearities; otherwise central differences of the analytic Jacobian
    (two steps ``h`` and ``h/2`` combined by Richardson extrapolation, error O(h^4)).
    """
    m = system.n_nonlinear
    nd = system.nonlinear_dofs
    D1 = np.zeros((m, m))
    D2 = np.zeros((m, m, m))
    D3 = np.zeros((m, m, m, m))
    method = "exact"
    for nl in system.nonlinearities:
        idx = [nd.index(d) for d in nl.dofs]
        if isinstance(nl, Polynomial):
            c = dict(zip(nl.powers, nl.coefficients))
            i = idx[0]
            D1[i, i] += c.get(1, 0.0)
            D2[i, i, i] += 2.0 * c.get(2, 0.0)
            D3[i, i, i, i] += 6.0 * c.get(3, 0.0)
            continue
        method = "numerical"
        k = len(idx)
        d1, d2, d3 = _fd_derivatives(nl.jacobian, k, fd_step)
        D1[np.ix_(idx, idx)] += d1
        D2[np.ix_(idx, idx, idx)] += d2
        D3[np.ix_(idx, idx, idx, idx)] += d3
    return D1, D2, D3, method


def _fd_derivatives(jac, k: int, h: float):
    """Derivatives at 0 of a force from its Jacobian ``jac(x)`` (k, k): J(0), dJ/dx, d2J/dx2."""
    def J(x):
        return np.asarray(jac(np.asarray(x, dtype=float)), dtype=float).reshape(k, k)

    J0 = J(np.zeros(k))

    def d2(hh):
        out = np.zeros((k, k, k))
        for c in range(k):
            e = np.zeros(k)
            e[c] = hh
            out[:, :, c] = (J(e) - J(-e)) / (2 * hh)
        return out

    def d3(hh):
        out = np.zeros((k, k, k, k))
        for c in range(k):
            for d in range(k):
                ec = np.zeros(k)
                ed = np.zeros(k)
                ec[c] = hh
                ed[d] = hh
                out[:, :, c, d] = (J(ec + ed) - J(ec - ed) - J(-ec + ed) + J(-ec - ed)) / (4 * hh * hh)
        return out

    D2 = (4 * d2(h / 2) - d2(h)) / 3
    D3 = (4 * d3(h / 2) - d3(h)) / 3
    return J0, D2, D3


# --------------------------------------------------------------------------------- l1
def _multilinear(system, V, D2, D3):
    qn = system.q_n(V)
    iv = system.nl_state_index

    def B(x, y):
        return qn @ np.einsum("ijk,j,k->i", D2, x[iv], y[iv])

    def C(x, y, z):
        return qn @ np.einsum("ijkl,j,k,l->i", D3, x[iv], y[iv], z[iv])

    return B, C


def lyapunov_coefficient(system, V: float, omega: float, fd_step: float = 1e-3):
    """``(l1, scale, q, p, method, dof)`` at a Hopf point (V [m/s], omega [rad/s]) of ``system``.

    ``q`` is the critical right eigenvector (displacement of nonlinear DoF ``dof`` = 1: the first
    nonlinear DoF, or the one moving most when the first does not move), ``p`` the left one
    with ``p^H q = 1``; ``scale`` the sum of the magnitudes of the three terms of Kuznetsov's
    formula (for the degeneracy test).  Raises :class:`ParameterError` if the model has no
    nonlinear DoF or ``i omega`` is not (close to) an eigenvalue of A.
    """
    V, omega = check_finite("V", V), check_finite("omega", omega)
    if system.n_nonlinear == 0:
        raise ParameterError(f"model {system.name!r} has no nonlinear DoF: the Lyapunov coefficient is undefined")
    if omega <= 0:
        raise ParameterError(f"a Hopf point needs omega > 0, got {omega:g}")
    D1, D2, D3, method = nonlinear_derivatives(system, fd_step)
    iv = system.nl_state_index
    A = np.array(system.Q(V), dtype=float)
    A[:, iv] += system.q_n(V) @ D1
    w, vl, vr = eig_left_right(A)
    k = int(np.argmin(np.abs(w - 1j * omega)))
    if abs(w[k] - 1j * omega) > 1e-5 * max(1.0, omega):
        raise ParameterError(f"i*omega = {omega:.6g}i is not an eigenvalue of the linearisation at V = {V:.6g} m/s "
                             f"(nearest {w[k]:.6g})")
    q = vr[:, k]
    qn_abs = np.abs(q[iv])
    if qn_abs.max() < 1e-10 * np.max(np.abs(q)):
        raise ParameterError("the flutter mode does not move the nonlinear DoFs: l1 is zero by decoupling")
    # normalise on the first nonlinear DoF, or the largest one when the first does not move
    jj = 0 if qn_abs[0] > 1e-8 * qn_abs.max() else int(np.argmax(qn_abs))
    j = int(iv[jj])
    q = q / q[j]
    p = vl[:, k]
    p = p / np.conj(np.vdot(p, q))  # p^H q = 1
    B, C = _multilinear(system, V, D2, D3)
    I = np.eye(A.shape[0])
    qb = q.conj()
    t1 = np.vdot(p, C(q, q, qb))
    # the quadratic terms; without them (odd forces, freeplay) both are zero whatever A is, and a
    # structural zero of A (freeplay: no stiffness inside the gap) makes A singular
    bqqb, bqq = B(q, qb), B(q, q)
    try:
        t2 = np.vdot(p, B(q, np.linalg.solve(A, bqqb))) if np.any(bqqb) else 0.0
        t3 = np.vdot(p, B(qb, np.linalg.solve(2j * omega * I - A, bqq))) if np.any(bqq) else 0.0
    except np.linalg.LinAlgError:
        raise ParameterError(f"the linearisation at the Hopf point V = {V:.6g} m/s is singular (an eigenvalue 0 or "
                             f"2i omega beside i omega): the first Lyapunov coefficient is not defined") from None
    l1 = float(np.real(t1 - 2 * t2 + t3) / (2 * omega))
    scale = float((abs(t1) + 2 * abs(t2) + abs(t3)) / (2 * omega))
    return l1, scale, q, p, method, system.nonlinear_dofs[jj]


def hopf_criticality(system, crossing, fd_step: float = 1e-3) -> HopfCriticality:
    """:class:`HopfCriticality` of a flutter :class:`flutterlab.linear.Crossing` of ``system``."""
    if getattr(crossing, "kind", "flutter") != "flutter":
        raise ParameterError("criticality is defined for flutter (Hopf) crossings only")
    l1, scale, _, _, method, dof = lyapunov_coefficient(system, crossing.V, crossing.omega, fd_step)
    crit = criticality_label(l1, scale)
    amp = -4.0 * crossing.dRe_dV / (crossing.omega * l1) if crit != "degenerate" else float("nan")
    return HopfCriticality(V=float(crossing.V), omega=float(crossing.omega), l1=l1, criticality=crit,
                           dRe_dV=float(crossing.dRe_dV), direction=int(crossing.direction), method=method,
                           amplitude_coefficient=float(amp), dof=dof)


def normal_form_amplitude(system, crossing, V) -> np.ndarray:
    """Normal-form first-harmonic amplitude (nonlinear DoF's units) at speed(s) V near the crossing."""
    return hopf_criticality(system, crossing).normal_form_a1(V)


def flutter_criticality(system, v_min: float = 0.0, v_max: float = 100.0, dv: float | None = None):
    """``[(Crossing, HopfCriticality | None)]`` for every flutter crossing in [v_min, v_max] m/s.

    The criticality is None for a model without nonlinear DoF.
    """
    from ..linear import linear_analysis

    kw = {} if dv is None else {"dv": dv}
    la = linear_analysis(system, v_min, v_max, **kw)
    out = []
    for c in la.flutter:
        hc = hopf_criticality(system, c) if system.n_nonlinear else None
        out.append((c, hc))
    return out
