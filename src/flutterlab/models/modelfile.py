"""TOML model files: user systems given as matrices (data only, nothing executed).

First-order form::

    name = "my-aerofoil"
    dofs = ["h", "alpha"]            # second-order DoF names, in order
    [first_order]                     # X = [velocities..., displacements...]
    Q = [Q0, Q1, Q2]                  # Q(V) = Q0 + V Q1 + V^2 Q2 (+ ...), each 2N x 2N
    q_n = [0.55, -75.8, 0.0, 0.0]     # column(s) multiplying the nonlinear force(s)
    [[nonlinearity]]
    dof = "alpha"
    kind = "polynomial"               # or "freeplay" with gap = ..., stiffness = ...
    powers = [2, 3]
    coefficients = [250.0, 7500.0]
    names = ["Ka2", "Ka3"]           # optional parameter names (default k2_alpha, k3_alpha)

Second-order form: a ``[second_order]`` table with ``M``, ``D``, ``K`` (N x N) and
lists ``A``, ``B``, ``C`` of N x N coefficient matrices of powers of V, optionally
``E`` (N x m) placing the nonlinear forces (default: each on its own DoF).
``M`` and ``K`` must be symmetric.  Every error names the offending key.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from ..errors import FlutterlabError, ModelFileError
from .nonlinearity import Freeplay, Polynomial
from .system import System

_TOP_KEYS = {"name", "dofs", "description", "first_order", "second_order", "nonlinearity", "units"}


def load_model(path: str | Path) -> System:
    """Load a :class:`System` from a TOML model file (see module docstring)."""
    path = Path(path)
    if not path.exists():
        raise ModelFileError(f"model file {str(path)!r} not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelFileError(f"model file {str(path)!r} cannot be read: {exc}") from exc
    return loads_model(text, source=str(path))


def loads_model(text: str, source: str = "<string>") -> System:
    """Parse TOML text into a :class:`System`; :class:`ModelFileError` names the key on error."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(f"{source}: not valid TOML: {exc}") from exc
    try:
        return _build(doc, source)
    except ModelFileError:
        raise
    except FlutterlabError as exc:
        raise ModelFileError(f"{source}: {exc}") from exc


def _matrix(doc, key, shape, source, allow_vector=False):
    val = doc.get(key.split(".")[-1]) if isinstance(doc, dict) else doc
    try:
        arr = np.asarray(val, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"{source}: key {key!r} must be a numeric (nested) list") from exc
    if allow_vector and arr.ndim == 1:
        arr = arr[:, None]
    if shape is not None and arr.shape != shape:
        raise ModelFileError(f"{source}: key {key!r} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelFileError(f"{source}: key {key!r} contains non-finite values")
    return arr


def _coeff_list(table, key, n, source):
    if key not in table:
        return None
    val = table[key]
    if not isinstance(val, list) or not val:
        raise ModelFileError(f"{source}: key {key!r} must be a non-empty list of {n}x{n} matrices")
    # a single matrix given without the outer list
    if isinstance(val[0], list) and val and not isinstance(val[0][0], list):
        val = [val]
    return [_matrix(m, f"{key}[{k}]", (n, n), source) for k, m in enumerate(val)]


def _build(doc: dict, source: str) -> System:
    unknown = set(doc) - _TOP_KEYS
    if unknown:
        raise ModelFileError(f"{source}: unknown top-level key(s) {sorted(unknown)}")
    name = doc.get("name")
    if not isinstance(name, str) or not name:
        raise ModelFileError(f"{source}: key 'name' must be a non-empty string")
    dofs = doc.get("dofs")
    if not isinstance(dofs, list) or not dofs or not all(isinstance(d, str) for d in dofs):
        raise ModelFileError(f"{source}: key 'dofs' must be a non-empty list of strings")
    if len(set(dofs)) != len(dofs):
        raise ModelFileError(f"{source}: key 'dofs' has repeated names")
    n = len(dofs)
    nls = []
    raw = doc.get("nonlinearity", [])
    if isinstance(raw, dict):
        raw = [raw]
    for i, entry in enumerate(raw):
        where = f"nonlinearity[{i}]"
        if not isinstance(entry, dict):
            raise ModelFileError(f"{source}: {where} must be a table")
        dof = entry.get("dof")
        if dof not in dofs:
            raise ModelFileError(f"{source}: {where}.dof must be one of {dofs}, got {dof!r}")
        kind = entry.get("kind")
        if kind == "polynomial":
            powers = entry.get("powers")
            coeffs = entry.get("coefficients")
            if not isinstance(powers, list) or not all(isinstance(p, int) and not isinstance(p, bool) and p >= 1 for p in powers):
                raise ModelFileError(f"{source}: {where}.powers must be a list of integers >= 1")
            if not isinstance(coeffs, list) or len(coeffs) != len(powers):
                raise ModelFileError(f"{source}: {where}.coefficients must be a list as long as powers")
            for c in coeffs:
                if not isinstance(c, (int, float)) or isinstance(c, bool) or not math.isfinite(c):
                    raise ModelFileError(f"{source}: {where}.coefficients must be finite numbers")
            names = entry.get("names")
            if names is not None and (not isinstance(names, list) or len(names) != len(powers)):
                raise ModelFileError(f"{source}: {where}.names must be a list as long as powers")
            nls.append(Polynomial(dof, tuple(powers), tuple(float(c) for c in coeffs), tuple(names) if names else None))
        elif kind == "freeplay":
            for key in ("gap", "stiffness"):
                v = entry.get(key)
                if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                    raise ModelFileError(f"{source}: {where}.{key} must be a finite number")
            if entry["gap"] < 0:
                raise ModelFileError(f"{source}: {where}.gap must be >= 0")
            names = entry.get("names", ["delta", "Knl"])
            nls.append(Freeplay(dof, float(entry["gap"]), float(entry["stiffness"]), tuple(names)))
        else:
            raise ModelFileError(f"{source}: {where}.kind must be 'polynomial' or 'freeplay', got {kind!r}")
    description = str(doc.get("description", ""))
    units = doc.get("units", {})
    has1, has2 = "first_order" in doc, "second_order" in doc
    if has1 == has2:
        raise ModelFileError(f"{source}: give exactly one of the tables [first_order] or [second_order]")
    if has1:
        t = doc["first_order"]
        if "Q" not in t:
            raise ModelFileError(f"{source}: key 'first_order.Q' is missing")
        Q = _coeff_list(t, "Q", 2 * n, source)
        Q = [_matrix(m, f"first_order.Q[{k}]", (2 * n, 2 * n), source) for k, m in enumerate(Q)]
        if "q_n" not in t:
            raise ModelFileError(f"{source}: key 'first_order.q_n' is missing")
        qn = _matrix(t, "first_order.q_n", None, source, allow_vector=True)
        if qn.shape[0] != 2 * n:
            raise ModelFileError(f"{source}: key 'first_order.q_n' must have {2 * n} rows, got shape {qn.shape}")
        m = len({nl.dof for nl in nls})
        if m and qn.shape[1] != m:
            raise ModelFileError(f"{source}: key 'first_order.q_n' must have {m} column(s), one per nonlinear DoF")
        return System.from_first_order(name, dofs, Q, qn, nls, description=description, units=units)
    t = doc["second_order"]
    mats = {}
    for key in ("M", "D", "K"):
        if key not in t:
            raise ModelFileError(f"{source}: key 'second_order.{key}' is missing")
        mats[key] = _matrix(t, f"second_order.{key}", (n, n), source)
    for key in ("M", "K"):
        a = mats[key]
        if not np.allclose(a, a.T, rtol=1e-10, atol=1e-12 * max(1.0, float(np.abs(a).max()))):
            raise ModelFileError(f"{source}: key 'second_order.{key}' must be symmetric")
    coeffs = {key: _coeff_list(t, key, n, source) for key in ("A", "B", "C")}
    E = None
    if "E" in t:
        E = _matrix(t, "second_order.E", None, source, allow_vector=True)
    try:
        return System.from_second_order(name, dofs, mats["M"], mats["D"], mats["K"], coeffs["A"], coeffs["B"],
                                        coeffs["C"], nls, E=E, description=description, units=units)
    except FlutterlabError as exc:
        raise ModelFileError(f"{source}: [second_order]: {exc}") from exc


def _fmt(a) -> str:
    a = np.asarray(a, dtype=float)
    if a.ndim == 0:
        return repr(float(a))
    return "[" + ", ".join(_fmt(x) for x in a) + "]"


def dumps_model(system: System) -> str:
    """TOML text of ``system`` in first-order form (loadable with :func:`loads_model`).

    Only polynomial and freeplay nonlinearities can be written; Q must be polynomial in V.
    """
    if system.Q_coeffs is None:
        raise ModelFileError("only systems with Q polynomial in V can be written as model files")
    lines = [f"name = {system.name!r}".replace("'", '"'), "dofs = [" + ", ".join(f'"{d}"' for d in system.dofs) + "]"]
    if system.description:
        lines.append("description = " + '"' + system.description.replace('"', "'") + '"')
    lines += ["", "[first_order]", "Q = [" + ",\n     ".join(_fmt(q) for q in system.Q_coeffs) + "]"]
    qn = system.q_n()
    lines.append("q_n = " + (_fmt(qn[:, 0]) if qn.shape[1] == 1 else _fmt(qn)))
    for nl in system.nonlinearities:
        lines += ["", "[[nonlinearity]]"]
        if isinstance(nl, Polynomial):
            lines += [f'dof = "{nl.dof}"', 'kind = "polynomial"', f"powers = {list(nl.powers)}",
                      f"coefficients = {_fmt(nl.coefficients)}", "names = [" + ", ".join(f'"{x}"' for x in nl.names) + "]"]
        elif isinstance(nl, Freeplay):
            lines += [f'dof = "{nl.dof}"', 'kind = "freeplay"', f"gap = {nl.gap!r}", f"stiffness = {nl.stiffness!r}",
                      "names = [" + ", ".join(f'"{x}"' for x in nl.names) + "]"]
        else:
            raise ModelFileError(f"cannot write {nl.describe()} to a model file")
    return "\n".join(lines) + "\n"
