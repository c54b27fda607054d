"""Structural nonlinearities f_nl with analytic derivatives.

A nonlinearity acts on the *displacements* of one or more named DoFs and returns
the restoring force (or moment) added on the left-hand side of the equation of
motion, ``(M - A) x'' + (D - B) x' + (K - C) x + E f_nl(x_n) = 0`` (thesis Eq 3.1;
aerofoil.md §4).  Units follow the DoF: N for a translation in m, N*m for a
rotation in rad.

Every class is vectorised over trailing axes: ``force(x)`` takes ``x`` of shape
``(k, ...)`` (k = number of DoFs the nonlinearity depends on) and returns the
same shape; ``jacobian(x)`` returns ``(k, k, ...)`` with
``J[i, j] = d f_i / d x_j``.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from ..errors import ParameterError, check_finite


class Nonlinearity:
    """Base class. Subclasses set ``dofs`` and ``parameters`` and implement
    :meth:`force` and :meth:`jacobian`."""

    dofs: tuple[str, ...] = ()
    #: polynomial degree (for an exact AFT), or None when not a polynomial
    degree: int | None = None

    @property
    def parameters(self) -> dict[str, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    def force(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def jacobian(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def force_and_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(force(x), jacobian(x))`` in one call (the AFT needs both at the same samples); a subclass whose two
        share terms may override it, with results equal to the two calls bit for bit."""
        return self.force(x), self.jacobian(x)

    def with_parameters(self, **values: float) -> "Nonlinearity":  # pragma: no cover
        raise NotImplementedError

    def describe(self) -> str:
        return f"{type(self).__name__} on {', '.join(self.dofs)}"

    @property
    def dead_zone(self) -> float:
        """Half-width (DoF units) of a region about 0 where the force vanishes identically.

        Inside it the system is linear and the LCO amplitude at the Hopf point undetermined,
        so the continuation starts just outside it.  0 for smooth nonlinearities.
        """
        return 0.0


@dataclass(frozen=True)
class Polynomial(Nonlinearity):
    """Polynomial restoring force ``f(x) = sum_j c_j x^{p_j}`` on one DoF.

    ``Ka2 a^2 + Ka3 a^3`` (thesis Eq 3.32) is ``Polynomial("alpha", (2, 3),
    (Ka2, Ka3), names=("Ka2", "Ka3"))``; coefficients are signed (aerofoil.md §4.3).
    Derivative: ``sum_j p_j c_j x^{p_j - 1}`` (thesis Eq 3.34).
    """

    dof: str
    powers: tuple[int, ...]
    coefficients: tuple[float, ...]
    names: tuple[str, ...] | None = None

    def __post_init__(self):
        for p in self.powers:  # booleans and non-integral floats are not powers
            if isinstance(p, (bool, np.bool_)) or not isinstance(p, (int, np.integer, float, np.floating)) \
                    or not float(p).is_integer():
                raise ParameterError(f"polynomial on {self.dof!r}: powers must be integers >= 1, got {p!r}")
        powers = tuple(int(p) for p in self.powers)
        from .. import limits  # the cost of the AFT grows with the power: bounded before any work

        for p in powers:
            limits.check("polynomial_degree", p, f"polynomial on {self.dof!r}: power")
        coeffs = tuple(check_finite(f"coefficient of x^{p}", c) for p, c in zip(powers, self.coefficients))
        if len(powers) != len(tuple(self.coefficients)):
            raise ParameterError(
                f"polynomial on {self.dof!r}: {len(powers)} powers but {len(tuple(self.coefficients))} coefficients"
            )
        if not powers:
            raise ParameterError(f"polynomial on {self.dof!r}: no powers given")
        if any(p < 1 for p in powers):
            raise ParameterError(f"polynomial on {self.dof!r}: powers must be integers >= 1, got {powers}")
        if len(set(powers)) != len(powers):
            raise ParameterError(f"polynomial on {self.dof!r}: repeated power in {powers}")
        names = self.names
        if names is None:
            names = tuple(f"k{p}_{self.dof}" for p in powers)
        names = tuple(str(n) for n in names)
        if len(names) != len(powers):
            raise ParameterError(f"polynomial on {self.dof!r}: {len(names)} names for {len(powers)} powers")
        object.__setattr__(self, "powers", powers)
        object.__setattr__(self, "coefficients", coeffs)
        object.__setattr__(self, "names", names)

    @property
    def dofs(self) -> tuple[str, ...]:  # type: ignore[override]
        return (self.dof,)

    @property
    def degree(self) -> int:  # type: ignore[override]
        return max(self.powers)

    @property
    def parameters(self) -> dict[str, float]:
        return dict(zip(self.names, self.coefficients))

    @functools.cached_property
    def _dense_coefficients(self) -> tuple[float, ...]:
        """Coefficients of x^0 .. x^degree (Horner's scheme; x**3 is a slow generic power)."""
        c = [0.0] * (max(self.powers) + 1)
        for p, v in zip(self.powers, self.coefficients):
            c[p] += v
        return tuple(c)

    def force(self, x):
        x = np.asarray(x, dtype=float)
        c = self._dense_coefficients
        f = np.full_like(x, c[-1])
        for v in c[-2::-1]:
            f *= x
            if v != 0.0:
                f += v
        return f

    def jacobian(self, x):
        x = np.asarray(x, dtype=float)
        c = self._dense_coefficients
        dc = [k * v for k, v in enumerate(c)][1:] or [0.0]
        d = np.full_like(x, dc[-1])
        for v in dc[-2::-1]:
            d *= x
            if v != 0.0:
                d += v
        return d[np.newaxis]  # (1, 1, ...)

    def with_parameters(self, **values):
        coeffs = list(self.coefficients)
        for key, val in values.items():
            coeffs[self.names.index(key)] = check_finite(key, val)
        return Polynomial(self.dof, self.powers, tuple(coeffs), self.names)

    def describe(self) -> str:
        terms = " + ".join(f"{n} {self.dof}^{p}" for n, p in zip(self.names, self.powers))
        return f"polynomial on {self.dof}: {terms}"


@dataclass(frozen=True)
class Freeplay(Nonlinearity):
    """Freeplay: zero stiffness inside ``|x| < gap``, ``stiffness`` outside (thesis Eq 3.33).

    ``f = K (x + gap)`` for ``x <= -gap``, ``0`` inside, ``K (x - gap)`` for
    ``x >= gap``; ``df/dx = K`` outside and ``0`` inside (Eq 3.35).  ``gap`` in
    the DoF's unit (rad for pitch), ``stiffness`` in N*m/rad (or N/m).
    The force is not smooth: the AFT of it has Gibbs error, reduced but never
    removed by more harmonics and time samples (thesis §3.4).
    """

    dof: str
    gap: float
    stiffness: float
    names: tuple[str, str] = ("delta", "Knl")

    def __post_init__(self):
        gap = check_finite(self.names[0], self.gap)
        k = check_finite(self.names[1], self.stiffness)
        if gap < 0:
            raise ParameterError(f"freeplay gap {self.names[0]!r} must be >= 0, got {gap}")
        object.__setattr__(self, "gap", gap)
        object.__setattr__(self, "stiffness", k)
        object.__setattr__(self, "names", tuple(self.names))

    @property
    def dofs(self) -> tuple[str, ...]:  # type: ignore[override]
        return (self.dof,)

    @property
    def parameters(self) -> dict[str, float]:
        return {self.names[0]: self.gap, self.names[1]: self.stiffness}

    def force(self, x):
        x = np.asarray(x, dtype=float)
        return self.stiffness * (x - np.clip(x, -self.gap, self.gap))

    def jacobian(self, x):
        x = np.asarray(x, dtype=float)
        return (self.stiffness * (np.abs(x) > self.gap))[np.newaxis].astype(float)

    @property
    def dead_zone(self) -> float:
        return self.gap

    def with_parameters(self, **values):
        gap, k = self.gap, self.stiffness
        for key, val in values.items():
            if key == self.names[0]:
                gap = val
            elif key == self.names[1]:
                k = val
        return Freeplay(self.dof, gap, k, self.names)

    def describe(self) -> str:
        return f"freeplay on {self.dof}: gap {self.names[0]}={self.gap:g}, stiffness {self.names[1]}={self.stiffness:g}"


@dataclass(frozen=True)
class UserNonlinearity(Nonlinearity):
    """A user function with its derivative, over one or more DoFs.

    ``force(x, **parameters)`` maps ``(k, ...)`` to ``(k, ...)`` and
    ``jacobian(x, **parameters)`` to ``(k, k, ...)``; for one DoF a jacobian
    returning ``(1, ...)`` or ``(...)`` is accepted.  ``degree`` may be given when
    the function is a polynomial, so that the AFT can be made exact.
    """

    dofs_: tuple[str, ...]
    force_fn: Callable
    jacobian_fn: Callable
    params: Mapping[str, float] = field(default_factory=dict)
    degree_: int | None = None
    label: str = "user nonlinearity"

    @property
    def dofs(self) -> tuple[str, ...]:  # type: ignore[override]
        return tuple(self.dofs_)

    @property
    def degree(self):  # type: ignore[override]
        return self.degree_

    @property
    def parameters(self) -> dict[str, float]:
        return dict(self.params)

    def force(self, x):
        x = np.asarray(x, dtype=float)
        return np.asarray(self.force_fn(x, **self.params), dtype=float).reshape(x.shape)

    def jacobian(self, x):
        x = np.asarray(x, dtype=float)
        k = x.shape[0]
        j = np.asarray(self.jacobian_fn(x, **self.params), dtype=float)
        return j.reshape((k, k) + x.shape[1:])

    def with_parameters(self, **values):
        p = dict(self.params)
        for key, val in values.items():
            p[key] = check_finite(key, val)
        return UserNonlinearity(self.dofs_, self.force_fn, self.jacobian_fn, p, self.degree_, self.label)

    def describe(self) -> str:
        return f"{self.label} on {', '.join(self.dofs)}"


def is_linear(nonlinearities) -> bool:
    """True when the nonlinear forces are identically linear in the displacements (or absent).

    Polynomials: every coefficient of a power >= 2 is zero; freeplay: zero stiffness or no gap (then the force is
    the linear spring ``stiffness * x``); any other
    nonlinearity: ``f(x) = J(0) x`` at amplitudes 1e-3 .. 1 of each sign (relative 1e-12).
    Such a model has no LCO: the "branch" from the Hopf point is a vertical line at the
    flutter speed (any amplitude), so continuing it only produces spurious folds.
    """
    for nl in nonlinearities:
        if isinstance(nl, Polynomial):
            if any(c != 0.0 for p, c in zip(nl.powers, nl.coefficients) if p >= 2):
                return False
        elif isinstance(nl, Freeplay):
            if nl.stiffness != 0.0 and nl.gap != 0.0:  # no gap: the linear spring stiffness * x
                return False
        else:
            k = len(nl.dofs)
            try:
                j0 = np.asarray(nl.jacobian(np.zeros((k, 1))), dtype=float).reshape(k, k)
                for s in (1e-3, 1e-2, 0.1, 1.0):
                    for sign in (1.0, -1.0):
                        x = np.full((k, 1), sign * s)
                        f = np.asarray(nl.force(x), dtype=float).reshape(k)
                        lin = (j0 @ x).reshape(k)
                        if not np.allclose(f, lin, rtol=1e-12, atol=1e-12 * max(1.0, float(np.max(np.abs(lin))))):
                            return False
            except Exception:  # cannot tell: treat as nonlinear
                return False
    return True
