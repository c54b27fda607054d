"""One JSON convention and one CSV writer for every file the product writes.

JSON has no infinity or NaN: :func:`jsonable` writes NaN as ``null`` and +-infinity as the
strings ``"inf"`` / ``"-inf"`` (lossless; :func:`float_from_json` reads all three back);
NumPy scalars and arrays become Python numbers and lists, complex numbers ``[re, im]``.

CSV (:func:`write_csv`): one header row, floats as ``repr`` (round-trip exact), NaN as an
empty field (pandas and numpy read it as NaN), +-infinity as ``inf`` / ``-inf``; metadata, if
any, goes to a JSON file beside the table, never into the table (a ``#`` line is misread by
``pandas.read_csv``).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

__all__ = ["jsonable", "float_from_json", "dumps", "csv_value", "csv_text", "write_csv"]


def jsonable(value):
    """``value`` with every NumPy type, tuple, complex and non-finite float made JSON-safe."""
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        x = float(value)
        if math.isfinite(x):
            return x
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(value, (complex, np.complexfloating)):
        return [jsonable(float(value.real)), jsonable(float(value.imag))]
    return value


def float_from_json(value) -> float:
    """A float written by :func:`jsonable` (``null`` -> NaN, ``"inf"`` / ``"-inf"`` -> +-infinity)."""
    if value is None:
        return math.nan
    if isinstance(value, str):
        if value in ("inf", "-inf"):
            return math.inf if value == "inf" else -math.inf
        raise ValueError(f"not a number: {value[:40]!r}")
    return float(value)


def dumps(obj, **kw) -> str:
    """``json.dumps`` of :func:`jsonable(obj) <jsonable>` (strict JSON: no NaN or Infinity tokens)."""
    return json.dumps(jsonable(obj), allow_nan=False, **kw)


def csv_value(v) -> str:
    """One CSV field: floats round-trip exactly, NaN is empty, infinities are ``inf`` / ``-inf``."""
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return str(int(bool(v)))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        x = float(v)
        if math.isfinite(x):
            return repr(x)
        return "" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return str(v)


def csv_text(header, rows) -> str:
    """The CSV text of ``rows`` (sequences in the order of ``header``, or dicts keyed by it)."""
    buf = io.StringIO(newline="")
    w = csv.writer(buf, lineterminator="\n")
    header = list(header)
    w.writerow(header)
    for r in rows:
        vals = [r.get(k) for k in header] if isinstance(r, dict) else list(r)
        if len(vals) != len(header):
            raise ValueError(f"a CSV row has {len(vals)} fields for a header of {len(header)}")
        w.writerow([csv_value(v) for v in vals])
    return buf.getvalue()


def write_csv(path, header, rows) -> Path:
    """Write :func:`csv_text` to ``path`` (UTF-8); returns the path."""
    path = Path(path)
    path.write_text(csv_text(header, rows), encoding="utf-8")
    return path
