"""Design-of-experiments sampling (thesis Eq. 4.12).

:func:`latin_hypercube` draws a Latin hypercube over a box prior: for each
parameter ``j`` the ``n`` samples fall one in each of ``n`` equal strata, in a
random order, at a uniform random position inside the stratum,
``theta_ij = lower_j + (upper_j - lower_j) * (pi_ij - U_ij) / n``.

The permutations and offsets come from :class:`scipy.stats.qmc.LatinHypercube`
seeded from the caller's :class:`numpy.random.Generator`, so the same generator
state always yields the same design.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import qmc

from .errors import ParameterError

__all__ = ["as_generator", "latin_hypercube", "check_box"]


def as_generator(rng) -> np.random.Generator:
    """Return ``rng`` as a :class:`numpy.random.Generator` (``None`` / int seeds accepted)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise ParameterError(f"parameter 'rng' must be a numpy Generator, an int seed or None, got {rng!r}")


def check_box(lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """Validate a box ``lower < upper`` (1-D, finite, same length); return float arrays."""
    lo = np.atleast_1d(np.asarray(lower, dtype=float))
    hi = np.atleast_1d(np.asarray(upper, dtype=float))
    if lo.ndim != 1 or hi.ndim != 1:
        raise ParameterError("parameters 'lower' and 'upper' must be 1-D sequences")
    if lo.shape != hi.shape:
        raise ParameterError(
            f"parameters 'lower' and 'upper' must have the same length, got {lo.size} and {hi.size}"
        )
    if lo.size == 0:
        raise ParameterError("parameters 'lower' and 'upper' must not be empty")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ParameterError("parameters 'lower' and 'upper' must be finite")
    bad = np.flatnonzero(~(hi > lo))
    if bad.size:
        j = int(bad[0])
        raise ParameterError(
            f"parameter 'upper' must exceed 'lower' in every dimension; dimension {j}: "
            f"lower={lo[j]!r}, upper={hi[j]!r}"
        )
    return lo, hi


def latin_hypercube(lower, upper, n: int, rng=None) -> np.ndarray:
    """Latin-hypercube sample of ``n`` points in the box ``[lower, upper]``.

    Parameters
    ----------
    lower, upper : sequence of float, length d
        Box bounds, ``lower < upper`` in every dimension.
    n : int
        Number of samples, ``n >= 1``.
    rng : numpy.random.Generator or int or None
        Source of randomness; scipy's sampler is seeded from it.

    Returns
    -------
    ndarray, shape (n, d)
    """
    lo, hi = check_box(lower, upper)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ParameterError(f"parameter 'n' must be an integer, got {n!r}")
    if n < 1:
        raise ParameterError(f"parameter 'n' must be >= 1, got {n}")
    gen = as_generator(rng)
    # Seed scipy's sampler with a child generator drawn from the caller's stream.
    seed = np.random.default_rng(gen.integers(0, 2**63 - 1, dtype=np.int64))
    kw = {"rng": seed} if _LHS_TAKES_RNG else {"seed": seed}
    sampler = qmc.LatinHypercube(d=lo.size, **kw)
    unit = sampler.random(int(n))
    return qmc.scale(unit, lo, hi)


def _lhs_takes_rng() -> bool:
    import inspect

    try:
        return "rng" in inspect.signature(qmc.LatinHypercube.__init__).parameters
    except (TypeError, ValueError):  # pragma: no cover
        return False


_LHS_TAKES_RNG = _lhs_takes_rng()  # scipy >= 1.15 renamed ``seed`` to ``rng``
