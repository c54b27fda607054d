"""The width schedules of SDB, IDB and PIDB (thesis §5.2-5.3, Algorithm 2 lines 22-30): one interface.

A schedule gives each iteration ``n`` its width parameter ``sigma_p^n``, says whether it is the last
and why (:meth:`WidthSchedule.width`), whether the likelihood adds the surrogate's std to that width
(:meth:`WidthSchedule.adds_surrogate_std`), whether a last posterior pressing against its box earns
another iteration (:attr:`WidthSchedule.extends_box`) and its training budget defaults.

- :class:`SDB`: one iteration at ``sigma_p`` over the whole prior.
- :class:`IDB`: ``(L + 1 - n) sigma_p`` (Eq 5.2), L = ``n_iterations``.
- :class:`PIDB`: ``max(sigma_i, sigma_p)`` (Eq 5.4); the iteration whose 95 % upper bound of the
  surrogate std sigma_i is below ``sigma_p`` (or ``max_iterations``) is the last and uses ``sigma_p``.

:func:`get_schedule` resolves ``"sdb" | "idb" | "pidb"`` or a :class:`WidthSchedule` instance.
"""

from __future__ import annotations

from ..errors import ParameterError

__all__ = ["WidthSchedule", "SDB", "IDB", "PIDB", "SCHEDULES", "METHODS", "get_schedule"]


class WidthSchedule:
    """Base class of a width schedule (override :meth:`width`)."""

    #: the method's name (``summary.json``'s "method")
    name: str = "schedule"
    #: training runs per iteration (held ones included) when ``max_train`` is not set
    default_max_train: int = 160
    #: new training runs before Algorithm 1's accuracy test may stop (capped at max_train)
    default_min_train: int = 60
    #: a last iteration whose posterior presses against its box is followed by one in a wider box
    extends_box: bool = True

    def width(self, n: int, sigma_p: float, sigma_i: float, sigma_up: float, settings) -> tuple[float, bool, str]:
        """``(sigma_p^n, last, message)`` of iteration ``n`` (1-based), data width ``sigma_p``, surrogate
        std ``sigma_i`` and its 95 % upper bound ``sigma_up`` (m/s)."""
        raise NotImplementedError

    def adds_surrogate_std(self, last: bool) -> bool:
        """Whether the likelihood width is ``hypot(sigma_p^n, sigma_i)`` (with ``surrogate_variance``)."""
        return True

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class SDB(WidthSchedule):
    """Single-distribution based: one iteration at ``sigma_p``."""

    name = "sdb"
    default_max_train = 400
    default_min_train = 300  # its one surrogate must cover the whole prior
    extends_box = False

    def width(self, n, sigma_p, sigma_i, sigma_up, settings):
        return sigma_p, True, "single iteration"


class IDB(WidthSchedule):
    """Iterative distribution based: ``sigma_p^n = (L + 1 - n) sigma_p`` (Eq 5.2)."""

    name = "idb"

    def width(self, n, sigma_p, sigma_i, sigma_up, settings):
        L = int(settings.n_iterations)
        sig = max(L + 1 - n, 1) * sigma_p  # (extension iterations beyond L use sigma_p)
        return sig, n >= L, f"IDB iteration {n} of {L}"


class PIDB(WidthSchedule):
    """Prediction-based IDB: ``sigma_p^n = max(sigma_i, sigma_p)`` (Eq 5.4) until the surrogate std's
    95 % bound is below ``sigma_p``."""

    name = "pidb"

    def width(self, n, sigma_p, sigma_i, sigma_up, settings):
        if sigma_up < sigma_p:
            return sigma_p, True, (f"surrogate std {sigma_i:.4g} (95 % bound {sigma_up:.4g}) < "
                                   f"sigma_p {sigma_p:.4g}: converged")
        if n >= settings.max_iterations:
            return sigma_p, True, (f"max_iterations {settings.max_iterations} reached with surrogate "
                                   f"std {sigma_i:.4g} >= sigma_p {sigma_p:.4g}")
        # (never narrower than sigma_p: the std may be below it while its bound is not)
        return max(sigma_i, sigma_p), False, f"sigma_p^{n} = surrogate std {sigma_i:.4g}"

    def adds_surrogate_std(self, last):
        return bool(last)  # before the last iteration sigma_p^n already is sigma_i


SCHEDULES = {"sdb": SDB, "idb": IDB, "pidb": PIDB}
METHODS = tuple(SCHEDULES)


def get_schedule(method) -> WidthSchedule:
    """A :class:`WidthSchedule` from ``"sdb" | "idb" | "pidb"`` or an instance."""
    if isinstance(method, WidthSchedule):
        return method
    if isinstance(method, str) and method in SCHEDULES:
        return SCHEDULES[method]()
    raise ParameterError(f"parameter 'method' must be one of {', '.join(METHODS)}, got {method!r}")
