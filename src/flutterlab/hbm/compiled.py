"""Which Newton corrector runs: the compiled one (:mod:`flutterlab.hbm._corrector`, built by ``pip install``) or the
pure-Python loop of :meth:`flutterlab.continuation.solver.Continuation._newton`.  Both give the same points to
rounding (tests/test_compiled.py).

The compiled corrector handles the small models, whose condensation the Python path does by the full bordered
inverse (``n + m <= LARGE_STATE`` and ``n < HESSENBERG_STATE``: the rig, the aerofoils, the tiltrotor); larger
models keep the LU and Hessenberg condensations of :mod:`flutterlab.hbm.residual`.  Setting the environment
variable ``FLUTTERLAB_PURE_PYTHON=1`` before the import turns the compiled path off (for comparisons).
"""

from __future__ import annotations

from .._pure_python import PURE_PYTHON
from .residual import HESSENBERG_STATE, LARGE_STATE

try:  # built by `pip install` from _corrector.pyx (setup.py); optional
    from ._corrector import Corrector as _Corrector
except ImportError:  # pragma: no cover - an install without a C compiler
    _Corrector = None

__all__ = ["AVAILABLE", "LAPACK_STATE", "corrector_for", "use_lapack"]

#: models with at least this many states let the compiled kernels factorise their matrices of 20 rows and more with
#: LAPACK (flutterlab._lapack: 50 ms once per process to load it; TR9, 18 states, and larger).  The rig and the
#: aerofoils keep the loops whatever ran before in the process, so that their results do not depend on it
LAPACK_STATE = 12

#: the compiled corrector is importable and not turned off
AVAILABLE = _Corrector is not None and not PURE_PYTHON


def corrector_for(problem):
    """The compiled corrector of an :class:`~flutterlab.hbm.residual.HBMProblem`, or None (Python path) when it is
    not built, turned off, or the model is too large for it."""
    if not AVAILABLE:
        return None
    n, m = problem.n, problem.m
    if n + m > LARGE_STATE or n >= HESSENBERG_STATE:
        return None
    return _Corrector(problem, use_lapack(problem))


def use_lapack(problem) -> bool:
    """Whether the compiled kernels of ``problem`` take LAPACK (models of at least LAPACK_STATE states, when its routines
    can be had, see flutterlab._lapack); loads it and hands it to the corrector on the first such model (the Hill
    tracker hands it to its own kernel, flutterlab.stability.hill_tracking)."""
    if not AVAILABLE or problem.n < LAPACK_STATE:
        return False
    from .. import _lapack

    ptrs = _lapack.pointers()
    if ptrs is None:
        return False
    from . import _corrector

    _corrector.set_lapack(ptrs)
    return True
