"""Floquet multipliers as a result value, shared by every stability method (thesis §3.2.4).

A periodic orbit of period T is stable when every non-trivial Floquet multiplier lies inside
the unit circle.  One multiplier is always 1 (the phase direction along the orbit): it is
identified as the multiplier closest to 1 and reported apart (``trivial_index``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["Floquet", "from_multipliers", "from_exponents", "classify_crossing", "multiplier_order"]


@dataclass(frozen=True)
class Floquet:
    """Floquet multipliers of one LCO.

    Attributes
    ----------
    multipliers
        ``(2N,)`` complex multipliers, sorted by decreasing modulus.
    trivial_index
        Index in ``multipliers`` of the trivial multiplier (phase direction, ideally exactly 1).
    method
        ``"hill"``, ``"koopman"`` or ``"time"``.
    exponents
        Floquet exponents ``log(mu) / T`` in 1/s where the method gives them (Hill), else None.
    families
        ``(2N,)`` int8, the harmonic family of each exponent (0: its Hill eigenvector lies on the even harmonics, 1: on
        the odd ones) where the orbit is symmetric and the Hill root tracker iterated each exponent on its family's
        factor of the Hill determinant (:data:`flutterlab.stability.hill_tracking.FAMILY_ITERATION`), else None.  The
        checks of a stability change at a higher order track from them (continuation/resolution.py).
    """

    multipliers: np.ndarray
    trivial_index: int
    method: str
    exponents: np.ndarray | None = None
    families: np.ndarray | None = None

    @property
    def nontrivial(self) -> np.ndarray:
        """The multipliers without the trivial one (complex, dimensionless)."""
        return np.delete(self.multipliers, self.trivial_index)

    @cached_property  # asked for twice per point by the continuation (stability change?)
    def mu_max(self) -> float:
        """Largest modulus of the non-trivial multipliers (stable if < 1)."""
        nt = self.nontrivial
        return float(np.max(np.abs(nt))) if nt.size else 0.0

    @property
    def critical(self) -> complex:
        """The non-trivial multiplier of largest modulus."""
        nt = self.nontrivial
        return complex(nt[np.argmax(np.abs(nt))]) if nt.size else 0j

    @property
    def stable(self) -> bool:
        """True when every non-trivial multiplier lies inside the unit circle."""
        return self.mu_max < 1.0

    @property
    def trivial_error(self) -> float:
        """``|mu_trivial - 1|``: a free accuracy check of the method."""
        return float(abs(self.multipliers[self.trivial_index] - 1.0))

    def to_dict(self) -> dict:
        """JSON-able dict: method, multipliers (real and imaginary parts), trivial index, mu_max, stable."""
        return {
            "method": self.method,
            "multipliers_re": self.multipliers.real.tolist(),
            "multipliers_im": self.multipliers.imag.tolist(),
            "trivial_index": int(self.trivial_index),
            "mu_max": self.mu_max,
            "stable": self.stable,
        }


def multiplier_order(mu: np.ndarray) -> np.ndarray:
    """The order in which :func:`from_multipliers` reports the multipliers ``mu``: by decreasing modulus, stable."""
    return np.argsort(-np.abs(np.asarray(mu, dtype=complex)), kind="stable")


def from_multipliers(mu: np.ndarray, method: str, exponents: np.ndarray | None = None) -> Floquet:
    """Sort multipliers by decreasing modulus and mark the one closest to 1 as trivial."""
    mu = np.asarray(mu, dtype=complex)
    order = multiplier_order(mu)
    mu = mu[order]
    if exponents is not None:
        exponents = np.asarray(exponents, dtype=complex)[order]
    trivial = int(np.argmin(np.abs(mu - 1.0)))
    return Floquet(mu, trivial, method, exponents)


def from_exponents(lam: np.ndarray, period: float, method: str) -> Floquet:
    """Multipliers ``mu = exp(lambda T)`` from Floquet exponents (1/s) and period T (s)."""
    lam = np.asarray(lam, dtype=complex)
    return from_multipliers(np.exp(lam * period), method, exponents=lam)


def classify_crossing(mu: complex) -> str:
    """Kind of bifurcation from the multiplier that crosses the unit circle."""
    ang = abs(np.angle(mu))
    if ang < 0.1:
        return "fold"
    if ang > np.pi - 0.1:
        return "period-doubling"
    return "Neimark-Sacker"
