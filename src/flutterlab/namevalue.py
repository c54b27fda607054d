"""The one NAME=VALUE parser of flutterlab (command line, app and readers alike).

``--columns V=wind_speed_m_s,amplitude=heave_amp_m``, ``--where config=1``, ``--setting
n_increment=10``, ``--set Ka3=6000`` and the app's "Column mapping" / "Row filters" inputs are all
read here.  :func:`parse_pairs` gives the text of every value; :func:`parse_numbers` reads model
parameters (SI floats, one pair per item, as ``--set``).
"""

from __future__ import annotations

from .errors import ParameterError

__all__ = ["parse_pairs", "parse_numbers"]


def parse_pairs(items, what: str, separators: str = ",") -> dict[str, str]:
    """``{"A": "b"}``, ``"A=b,C=d"`` or ``["A=b", "C=d", ...]`` (command-line form) -> ``{"A": "b", "C": "d"}``.

    Each item is split at every character of ``separators`` (the app also takes ``;``); names and
    values are stripped, empty parts skipped, a later name wins.  None gives ``{}``.  A part without
    ``=`` raises :class:`~flutterlab.errors.ParameterError` ("``what`` expects NAME=VALUE, got ...").
    """
    if items is None:
        return {}
    if isinstance(items, dict):
        return {str(k).strip(): str(v).strip() for k, v in items.items()}
    if isinstance(items, str):
        items = [items]
    out = {}
    for it in items:
        text = str(it)
        for sep in separators[1:]:
            text = text.replace(sep, separators[0])
        for part in text.split(separators[0]) if separators else [text]:
            part = part.strip()
            if not part:
                continue
            if "=" not in part:
                raise ParameterError(f"{what} expects NAME=VALUE, got {part!r}")
            k, v = part.split("=", 1)
            out[k.strip()] = v.strip()
    return out


def parse_numbers(items, what: str = "--set") -> dict[str, float]:
    """``["Ka3=6000", "Ka2=-1e3"]`` -> ``{"Ka3": 6000.0, "Ka2": -1000.0}`` (one pair per item, values
    in SI units).  A pair without ``=`` or a value that is not a number raises
    :class:`~flutterlab.errors.ParameterError`."""
    out = {}
    for it in items or []:
        if "=" not in it:
            raise ParameterError(f"{what} expects NAME=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise ParameterError(f"{what} {k}: value {v!r} is not a number") from None
    return out
