"""Stability methods as plug-ins: a name or an object wherever a stability method is chosen.

A *stability method* turns one converged LCO of an :class:`flutterlab.hbm.HBMProblem` into its
Floquet multipliers (thesis §3.2.4).  :class:`StabilityMethod` is the base class: override
:meth:`StabilityMethod.floquet`::

    floquet(problem, a, omega, V, dF=None, states=None) -> Floquet | None

with ``a`` the Fourier coefficients ``(2H+1, m)`` (or the flat vector), omega in rad/s, V in m/s,
``dF`` the AFT Jacobian at exactly ``a`` when the caller has it (otherwise rebuild it from ``a``:
never reuse another point's), ``states`` the full harmonic state of the point when known.
A method that keeps state from point to point along a branch (the Hill root tracker) overrides
:meth:`StabilityMethod.along_branch`, which returns the per-branch evaluator the continuation
calls as ``evaluate(a, omega, V, dF=, states=, s=, transient=)``.

The registry maps names to factories (a class or any callable returning a method):
:func:`register_stability_method`, :func:`get_stability_method` (a registered name, a
:class:`StabilityMethod` instance or subclass), :func:`stability_method_names`; the way
``scipy.integrate.solve_ivp`` accepts a method's name or an ``OdeSolver`` class.

Built-ins: ``"hill"`` (dense Hill, :class:`DenseHill`), ``"hill-tracked"`` (Hill exponents
tracked as roots of the Hill determinant, :class:`TrackedHill`; what
``Continuation(..., "hill")`` uses by default), ``"koopman"`` (:class:`Koopman`), ``"time"``
(time-domain monodromy by shooting, :class:`TimeDomain`), ``"none"`` (:class:`NoStability`).
"""

from __future__ import annotations

import inspect
from typing import Callable

import numpy as np

from ..errors import ParameterError
from ..registry import Registry
from .floquet import Floquet

__all__ = ["StabilityMethod", "DenseHill", "TrackedHill", "Koopman", "TimeDomain", "NoStability",
           "register_stability_method", "get_stability_method", "stability_method_names", "HILL_SORTINGS"]

HILL_SORTINGS = ("imag", "weight", "hybrid")


class StabilityMethod:
    """Base class of a stability method (override :meth:`floquet`; see the module docstring)."""

    #: label recorded on the branch (``Branch.stability``) and in messages
    name: str = "stability"

    def floquet(self, problem, a, omega: float, V: float, dF=None, states=None) -> Floquet | None:
        """Floquet multipliers of the LCO ``a`` at omega (rad/s), V (m/s); None for no stability."""
        raise NotImplementedError  # pragma: no cover - interface

    def __call__(self, problem, a, omega: float, V: float, dF=None, states=None) -> Floquet | None:
        return self.floquet(problem, a, omega, V, dF=dF, states=states)

    def along_branch(self, problem) -> Callable:
        """The evaluator of one branch: ``evaluate(a, omega, V, dF=None, states=None, s=None, transient=False)``.

        ``s`` is the point's arclength, ``transient`` True for points that are not the next point of
        the branch (trial points of a refinement, refined special points).  The default evaluates
        every point on its own with :meth:`floquet`.
        """
        return _PointByPoint(self, problem)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class _PointByPoint:
    """Evaluator of a stateless method: :meth:`StabilityMethod.floquet` at every point."""

    tracker = None

    def __init__(self, method: StabilityMethod, problem):
        self.method, self.problem = method, problem

    def __call__(self, a, omega, V, dF=None, states=None, s=None, transient=False):
        return self.method.floquet(self.problem, a, omega, V, dF=dF, states=states)


def _check_sorting(sorting):
    if sorting not in HILL_SORTINGS:
        raise ParameterError(f"hill_sorting must be imag, weight or hybrid, got {sorting!r}")
    return sorting


class DenseHill(StabilityMethod):
    """Hill's method with the dense eigensolver at every point (thesis Eqs 3.19-3.20).

    ``sorting``: the selection of one exponent per class, ``"imag"``, ``"weight"`` or ``"hybrid"``
    (see :func:`flutterlab.stability.hill.hill_stability`).
    """

    name = "hill"

    def __init__(self, sorting: str = "imag"):
        self.sorting = _check_sorting(sorting)

    def floquet(self, problem, a, omega, V, dF=None, states=None):
        from .hill import hill_stability

        a = problem.split(a)
        if dF is None:
            dF = problem.aft(a)[1]
        return hill_stability(problem, dF, omega, V, sorting=self.sorting)

    def __repr__(self):
        return f"{type(self).__name__}(sorting={self.sorting!r})"


class _Tracked:
    """Evaluator of :class:`TrackedHill`: one :class:`HillTracker` per branch."""

    def __init__(self, tracker):
        self.tracker = tracker

    def __call__(self, a, omega, V, dF=None, states=None, s=None, transient=False):
        return self.tracker(a, omega, V, dF=dF, s=s, transient=transient)


class TrackedHill(DenseHill):
    """Hill's method tracked from point to point along a branch (:class:`~.hill_tracking.HillTracker`).

    At a single point (:meth:`floquet`) it is the dense method; along a branch the exponents are
    re-converged as roots of the Hill determinant, with the dense method as fallback.  ``options``
    go to :class:`~.hill_tracking.HillTracker` (``verify_every``, ``tol``, ``max_iter``,
    ``max_move``, ``liouville_tol``, ``dense_max``: the largest Hill matrix the dense fallback may solve,
    ``approximate_above``: the Hill matrix size above which exponents deep inside the unit circle may be
    left approximate).
    """

    name = "hill-tracked"

    def __init__(self, sorting: str = "imag", **options):
        super().__init__(sorting)
        from .hill_tracking import HillTracker

        # (the signature is read only when there are options to check: 0.4 ms, 1 % of a rig diagram)
        unknown = set(options) - (set(inspect.signature(HillTracker).parameters) - {"problem", "sorting"}) \
            if options else set()
        if unknown:
            raise ParameterError(f"unknown Hill tracking option(s): {', '.join(sorted(unknown))}")
        self.options = dict(options)

    def along_branch(self, problem):
        from .hill_tracking import HillTracker

        return _Tracked(HillTracker(problem, sorting=self.sorting, **self.options))


class Koopman(StabilityMethod):
    """Eigenvalues of the Koopman-Hill monodromy approximation (Bayer & Leine 2023; thesis Eq 3.29)."""

    name = "koopman"

    def floquet(self, problem, a, omega, V, dF=None, states=None):
        from .hill import koopman_stability

        a = problem.split(a)
        if dF is None:
            dF = problem.aft(a)[1]
        return koopman_stability(problem, dF, omega, V)


class TimeDomain(StabilityMethod):
    """Multipliers of the time-domain monodromy matrix (thesis Eq 3.18), the reference.

    With ``shooting`` (default) the orbit is first converged by single shooting from the
    harmonic-balance guess (see :func:`flutterlab.stability.time_stability`).
    """

    name = "time"

    def __init__(self, shooting: bool = True):
        self.shooting = bool(shooting)

    def floquet(self, problem, a, omega, V, dF=None, states=None):
        from . import time_stability

        a = problem.split(a)
        if states is None:
            states = problem.full_state(a, problem.condense(omega, V))
        X0 = states[0] + states[1::2].sum(axis=0)
        return time_stability(problem.system, V, X0, 2 * np.pi / omega, shooting=self.shooting)

    def __repr__(self):
        return f"{type(self).__name__}(shooting={self.shooting!r})"


class NoStability(StabilityMethod):
    """No stability: every point's ``floquet`` is None."""

    name = "none"

    def floquet(self, problem, a, omega, V, dF=None, states=None):
        return None


# ---------------------------------------------------------------- registry
_REGISTRY = Registry("stability method", "stability", fold_case=False)


def register_stability_method(name: str, factory: Callable[..., StabilityMethod], replace: bool = False):
    """Register ``factory`` (a :class:`StabilityMethod` subclass or a callable returning one) under ``name``.

    The name is stored and looked up exactly as given; ``replace`` allows overwriting a registered name.
    """
    if not callable(factory):
        raise ParameterError(f"stability method {str(name).strip()!r}: the factory is not callable "
                             f"({type(factory).__name__})")
    return _REGISTRY.add(name, factory, replace)


def stability_method_names() -> tuple[str, ...]:
    """The registered names, in registration order."""
    return _REGISTRY.names()


def get_stability_method(method, **options) -> StabilityMethod:
    """A :class:`StabilityMethod` from a registered name (``options`` go to its factory), an instance
    (returned as it is; no options allowed) or a :class:`StabilityMethod` subclass (instantiated
    with ``options``)."""
    if isinstance(method, str):
        return _REGISTRY.get(method, "a StabilityMethod")(**options)
    if isinstance(method, type) and issubclass(method, StabilityMethod):
        return method(**options)
    if isinstance(method, StabilityMethod):
        if options:
            raise ParameterError(f"options {sorted(options)} given with the stability method instance {method!r}")
        return method
    raise ParameterError(f"stability must be a name ({', '.join(_REGISTRY.names())}) or a StabilityMethod, "
                         f"got {type(method).__name__}")


register_stability_method("hill", DenseHill)
register_stability_method("hill-tracked", TrackedHill)
register_stability_method("koopman", Koopman)
register_stability_method("time", TimeDomain)
register_stability_method("none", NoStability)
