"""Restart a continuation from a labelled point of a saved branch (as AUTO's ``IRS``).

``restart_continuation(system, branch, "LP1", harmonics=8)`` converges the labelled LCO of
``branch`` (its coefficients padded or truncated to the new harmonic order; the model may have
other parameter values, for example after ``--set``) with the first-harmonic amplitude and phase
of its largest nonlinear DoF fixed (regular at a fold in V, unlike fixing V), then continues the
branch in V from there with the usual predictor-corrector, in the direction of growing amplitude
(``direction=+1``) or shrinking amplitude (``-1``).  ``HB1`` restarts from the Hopf point itself.
"""

from __future__ import annotations

import math

import numpy as np

from ..defaults import HARMONICS
from ..errors import ConvergenceError, ParameterError
from .solver import Continuation, ContinuationState

__all__ = ["RestartedContinuation", "restart_continuation", "resize_coefficients"]


def resize_coefficients(a: np.ndarray, harmonics: int) -> np.ndarray:
    """Real Fourier coefficients (2H'+1, m) padded with zeros or truncated to (2H+1, m)."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    out = np.zeros((2 * int(harmonics) + 1, a.shape[1]))
    k = min(out.shape[0], a.shape[0])
    out[:k] = a[:k]
    return out


class RestartedContinuation(Continuation):
    """A :class:`Continuation` that starts from a labelled point of ``branch`` instead of the Hopf point.

    ``label`` may also be an ``int``: the index of any point of ``branch`` (a point a user picked).
    """

    def __init__(self, system, branch, label: str | int, harmonics: int = HARMONICS, stability: str = "hill",
                 direction: int = 1, **kwargs):
        if isinstance(label, (int, np.integer)) and not isinstance(label, bool):
            if not 0 <= int(label) < len(branch.points):
                raise ParameterError(f"point index {int(label)} outside the branch's {len(branch.points)} points")
            self.source_point = branch.points[int(label)]
            label = f"point {int(label) + 1}"
        else:
            self.source_point = branch.point_by_label(label)
        self.source_label = str(label).strip().upper()
        if list(branch.nonlinear_dofs) != list(system.nonlinear_dofs):
            raise ParameterError(f"the saved branch's nonlinear DoFs {tuple(branch.nonlinear_dofs)} differ from the "
                                 f"model's {tuple(system.nonlinear_dofs)}")
        if direction not in (1, -1):
            raise ParameterError(f"direction must be +1 or -1, got {direction!r}")
        self.direction = direction
        super().__init__(system, harmonics, stability, **kwargs)
        self.branch.message = f"restarted from {self.source_label}"
        # a point of a branch at other parameter values is a start guess, re-converged here: say so
        mine = dict(system.parameters)
        other = {k: v for k, v in dict(branch.parameters).items()
                 if k in mine and not math.isclose(float(v), float(mine[k]), rel_tol=1e-12, abs_tol=0.0)}
        if other:
            self._notes.append(f"restarted from {self.source_label} of a branch at "
                               + ", ".join(f"{k} = {v:g}" for k, v in other.items())
                               + " (here " + ", ".join(f"{k} = {mine[k]:g}" for k in other)
                               + "): the point was re-converged at this model's parameters")

    def _emit(self, pt, state=None):
        if not self.branch.points and pt.kind == "hopf-start" and not self.source_label.startswith("HB"):
            pt.kind = "restart"
        return super()._emit(pt, state)

    def _start(self) -> ContinuationState:
        if self.source_label.startswith("HB"):
            return super()._start()
        p, o = self.problem, self.options
        M, m, H = p.size, p.m, p.harmonics
        pt = self.source_point
        a0 = resize_coefficients(pt.coefficients, H)
        omega, V = float(pt.omega), float(pt.V)
        a1 = np.hypot(a0[1], a0[2])
        j = int(np.argmax(a1))
        amp = float(a1[j])
        if not amp > 0:
            raise ParameterError(f"the point {self.source_label} has zero amplitude: restart from HB1 instead")
        # rotate the phase so that s_1 of DoF j is zero (the reference phase of the start)
        theta = np.arctan2(a0[2, j], a0[1, j])
        ahat = a0[1::2] - 1j * a0[2::2]
        k = np.arange(1, H + 1)[:, None]
        ahat = ahat * np.exp(1j * k * theta)
        a0[1::2], a0[2::2] = ahat.real, -ahat.imag
        self._scale = np.concatenate([np.full(M, o.amplitude_scale), [omega, V]])
        cond = p.condense(omega, V)
        wk = np.linalg.norm(cond.W, axis=(1, 2))
        wk = np.maximum(wk, 1e-3 * wk.max()) * o.amplitude_scale
        rows_k = np.concatenate([[0], np.repeat(np.arange(1, H + 1), 2)])
        self._rscale = np.repeat(wk[rows_k], m)[:, None]
        self._jfac = self._scale[None, :] / self._rscale
        self._rfac = 1.0 / self._rscale[:, 0]
        z0 = np.concatenate([a0.ravel(), [omega, V]])
        rows = np.zeros((2, M + 2))
        rows[0, 1 * m + j] = 1.0
        rows[1, 2 * m + j] = 1.0
        amp_s = amp / o.amplitude_scale  # c_1 of DoF j at the point's amplitude, s_1 at 0
        try:
            z, it, J, dF, cond = self._newton(z0, rows, np.zeros(M + 2), np.array([amp_s, 0.0]),
                                              max_iter=2 * o.max_newton)
        except ConvergenceError as exc:
            raise ConvergenceError(f"the labelled point {self.source_label} (V = {V:.6g} m/s) does not converge "
                                   f"for this model at H = {H}: {exc}") from None
        t = self._tangent(J, self._phase_row(z[:M].reshape(-1, m)), rows[0])
        if t[1 * m + j] * self.direction < 0:
            t = -t
        self.branch.hopf = []
        self._eps = 0.02 * amp  # stop ("returned to equilibrium") below 1 % of the restart amplitude
        self._dead = False
        return ContinuationState(z, t, 0.0, it, dF, cond)


def restart_continuation(system, branch, label: str, harmonics: int = HARMONICS, stability: str = "hill", **kwargs):
    """Continue from point ``label`` of ``branch``; returns the new :class:`Branch`."""
    return RestartedContinuation(system, branch, label, harmonics, stability, **kwargs).run()
