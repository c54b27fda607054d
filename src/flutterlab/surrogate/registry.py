"""Surrogate plug-ins: a name or an estimator wherever a surrogate is chosen.

A *surrogate* is a scikit-learn regressor (``get_params`` / ``set_params``, ``fit(X, Y)``
returning self, ``predict(X, return_std=False)`` returning the mean, and ``(mean, std)`` with
``return_std=True``) of ``(n, d)`` inputs to ``(n, p)`` outputs, e.g.
:class:`~flutterlab.surrogate.kriging.MultiOutputKriging`.  The registry maps names to estimator
classes: :func:`register_surrogate`, :func:`get_surrogate` (a registered name with parameters,
an estimator instance, returned as it is, or an estimator class), :func:`surrogate_names`; the
way ``scipy.integrate.solve_ivp`` accepts a method's name or its class.

Every registered surrogate passes the contract tests in ``tests/contracts/test_surrogates.py``
(scikit-learn's estimator checks where they apply).
"""

from __future__ import annotations

from ..errors import ParameterError
from ..registry import Registry
from .kriging import MultiOutputKriging, StabilitySurrogate

__all__ = ["register_surrogate", "get_surrogate", "surrogate_names", "is_surrogate"]

_REGISTRY = Registry("surrogate", "parameter 'surrogate'")


def is_surrogate(obj) -> bool:
    """True when ``obj`` (an instance or a class) has the estimator interface a surrogate needs."""
    return all(callable(getattr(obj, attr, None)) for attr in ("fit", "predict", "get_params", "set_params"))


def register_surrogate(name: str, cls: type, replace: bool = False) -> type:
    """Register the estimator class ``cls`` under ``name`` (lower case); ``replace`` allows overwriting."""
    if not (isinstance(cls, type) and is_surrogate(cls)):
        raise ParameterError(f"surrogate {str(name).strip().lower()!r} must be an estimator class with fit, "
                             f"predict, get_params and set_params, got {cls!r}")
    return _REGISTRY.add(name, cls, replace)


def surrogate_names() -> tuple[str, ...]:
    """The registered names, in registration order."""
    return _REGISTRY.names()


def get_surrogate(surrogate, **params):
    """An (unfitted) estimator from a registered name or a class (constructed with ``params``), or an
    estimator instance (returned as it is; with ``params``, a clone with them set)."""
    if isinstance(surrogate, str):
        return _REGISTRY.get(surrogate, "an estimator")(**params)
    if isinstance(surrogate, type):
        if not is_surrogate(surrogate):
            raise ParameterError(f"parameter 'surrogate': {surrogate.__name__} is not an estimator class")
        return surrogate(**params)
    if is_surrogate(surrogate):
        if params:
            from sklearn.base import clone

            return clone(surrogate).set_params(**params)
        return surrogate
    raise ParameterError(f"parameter 'surrogate' must be a name or an estimator, got {type(surrogate).__name__}")


register_surrogate("kriging", MultiOutputKriging)
register_surrogate("stability-kriging", StabilitySurrogate)
