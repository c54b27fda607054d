"""Exceptions raised by flutterlab.

Every error a user can cause by bad input derives from :class:`FlutterlabError`
(itself a ``ValueError``), and its message names the offending parameter, key,
file or line, so that the command line and the app can show it as it is.
"""

from __future__ import annotations


class FlutterlabError(ValueError):
    """Base class of all user-facing flutterlab errors."""


class ParameterError(FlutterlabError):
    """A parameter is non-finite, out of its admissible range or unknown."""


class ShapeError(FlutterlabError):
    """An array has the wrong shape."""


class ModelFileError(FlutterlabError):
    """A model file (TOML) is malformed; the message names the key."""


class DataFileError(FlutterlabError):
    """An observation (CSV) file is malformed; the message names the line."""


class NoHopfError(FlutterlabError):
    """No Hopf (flutter) point was found in the requested speed range."""


class ConvergenceError(FlutterlabError):
    """A Newton iteration (harmonic balance, shooting) diverged or stalled."""


def check_finite(name: str, value) -> float:
    """Return ``value`` as float, raising :class:`ParameterError` naming it if not finite."""
    import math

    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"parameter {name!r} must be a number, got {value!r}") from exc
    if not math.isfinite(v):
        raise ParameterError(f"parameter {name!r} must be finite, got {v!r}")
    return v
