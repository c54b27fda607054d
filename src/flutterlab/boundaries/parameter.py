"""A named model parameter p as a continuation unknown: the HBM problem at p and its p-derivatives.

Two kinds of parameters (:attr:`flutterlab.models.System.parameters`):

* nonlinear coefficients (``Ka2``, ``Ka3``, ``Knl``, ...): Q(V) does not depend on p; the AFT
  force and its Jacobian do.  For a polynomial coefficient ``c_k`` of ``x^k`` they are exact,
  ``dF/dp = P x(t)^k`` and ``d(dF/da)/dp = P diag(k x(t)^(k-1)) E``; for any other nonlinearity
  central differences in p of the analytic AFT quantities.
* physical parameters of presets (stiffnesses, air density, ...): the model is rebuilt at p;
  ``dQ/dp`` and ``dq_n/dp`` are central differences of the rebuilt first-order matrices
  (the model gives no derivative in p), and enter the condensation analytically
  (``dW/dp = -(B^-1 dB/dp B^-1)[n:, n:]``, see :mod:`flutterlab.boundaries.condensation`).

Units: those of the parameter (N m/rad^k for ``Ka_k``, SI for physical ones).
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError, check_finite
from ..hbm.residual import HBMProblem

__all__ = ["ParameterHandle"]


class ParameterHandle:
    """``HBMProblem`` of ``system`` with parameter ``name`` set to any value, and derivatives in it."""

    def __init__(self, system, name: str, harmonics: int, n_time: int | None = None):
        known = system.parameters
        if name not in known:
            raise ParameterError(f"unknown parameter {name!r} for model {system.name!r}; known: {', '.join(sorted(known))}")
        self.base = system
        self.name = name
        self.kind = "physical" if name in system.physical else "nonlinear"
        self.problem = HBMProblem(system, harmonics, n_time)
        self.harmonics = self.problem.harmonics
        self.n_time = self.problem.n_time
        self.p0 = float(known[name])
        self._p = self.p0
        self._dmat = None
        self._unit_polynomial = None
        if self.kind == "nonlinear":
            from ..models.nonlinearity import Polynomial

            for nl in system.nonlinearities:
                if name in nl.parameters and isinstance(nl, Polynomial):
                    power = nl.powers[nl.names.index(name)]
                    self._unit_polynomial = (system.nonlinear_dofs.index(nl.dof), int(power))

    def fd_step(self, p: float) -> float:
        return 1e-5 * max(1.0, abs(p)) if self.kind == "physical" else 1e-3 * max(1.0, abs(p))

    def fd_systems(self, p: float):
        """``(system at p + h, system at p - h, 2h)`` for a central difference in the parameter; one-sided
        (``p + h, p, h`` or ``p, p - h, h``) where one side leaves the parameter's domain (a stiffness at 0)."""
        h = self.fd_step(p)
        try:
            sm = self.system_at(p - h)
        except ParameterError:
            return self.system_at(p + h), self.system_at(p), h
        try:
            return self.system_at(p + h), sm, 2 * h
        except ParameterError:
            return self.system_at(p), sm, h

    def system_at(self, p: float):
        p = check_finite(self.name, p)
        return self.base if p == self.p0 else self.base.with_parameters(**{self.name: p})

    def at(self, p: float) -> HBMProblem:
        """The HBM problem at parameter value p (cached for the last value)."""
        p = float(p)
        if p == self._p:
            return self.problem
        sysp = self.system_at(p)
        if self.kind == "nonlinear":
            self.problem.system = sysp  # Q, q_n unchanged: only the force changes
        else:
            self.problem = HBMProblem(sysp, self.harmonics, self.n_time)
        self._p = p
        self._dmat = None
        return self.problem

    # ---------------------------------------------------------------- derivatives
    def force_derivatives(self, p: float, a: np.ndarray):
        """``(dF/dp (M,), d(dF/da)/dp (M, M))`` for a nonlinear coefficient (zeros for physical ones)."""
        prob = self.at(p)
        M = prob.size
        a = prob.split(a)
        if self.kind != "nonlinear":
            return np.zeros(M), np.zeros((M, M))
        unit = self._unit_polynomial
        if unit is not None:  # exact: a polynomial is linear in its coefficients
            i, k = unit
            x = prob.basis.E @ a[:, i]
            F = np.zeros_like(a)
            F[:, i] = prob.basis.P @ x ** k
            m = prob.m
            J4 = np.zeros((a.shape[0], m, a.shape[0], m))
            J4[:, i, :, i] = prob.basis.P @ ((k * x ** (k - 1))[:, None] * prob.basis.E)
            return F.ravel(), J4.reshape(M, M)
        sp, sm, span = self.fd_systems(p)
        keep = prob.system
        try:
            prob.system = sp
            Fp, Jp = prob.aft(a)
            prob.system = sm
            Fm, Jm = prob.aft(a)
        finally:
            prob.system = keep
        return ((Fp - Fm) / span).ravel(), (Jp - Jm) / span

    def matrix_derivatives(self, p: float, V: float):
        """``(dQ/dp, dq_n/dp)`` at (p, V) for a physical parameter (None for a nonlinear one)."""
        if self.kind != "physical":
            return None
        if self._dmat is not None and self._dmat[0] == V:
            return self._dmat[1]
        self.at(p)
        sp, sm, span = self.fd_systems(p)
        dQ = (sp.Q(V) - sm.Q(V)) / span
        dqn = (sp.q_n(V) - sm.q_n(V)) / span
        self._dmat = (V, (dQ, dqn))
        return dQ, dqn
