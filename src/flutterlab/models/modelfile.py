"""TOML model files: user systems given as matrices (data only, nothing executed).

Every key is listed in the reference below; every error names the offending key.

Format version 2 (``format_version = 2``; files without the key are version 1, which is the
subset without ``aero_states``, speed tables, ``[parameters]``, ``[units]`` system keys and
``[tabulated]``, and load unchanged)::

    format_version = 2
    name = "my-aerofoil"
    description = "..."
    dofs = ["h", "alpha"]            # structural DoF names, in order
    aero_states = ["w1", "w2"]       # optional aerodynamic (lag) states, after the displacements
    speed_range = [0.5, 10.0]        # optional: default speed range of the analyses (model units)
    [units]                          # optional; SI by default (see flutterlab.models.units)
    system = "nondimensional"        # or "SI"
    speed = "U* = U / (b omega_alpha)"
    time = "tau = U t / b"
    h = "m"                          # per-DoF / per-state units
    [parameters]                     # optional named scalars, overridable with --set NAME=VALUE
    density = 1.225                  # used by the speed function "q" (dynamic pressure 0.5 rho V^2)

State ``X = [x'; x; w]`` (structural velocities, displacements, aerodynamic states).

Matrices.  Every matrix key takes either a matrix (constant in V) or a *speed table*: a TOML
table mapping speed functions to matrices, the sum of ``f(V) * matrix``.  Speed functions:
``"1"``, ``"V"``, ``"V^k"`` (any integer k, negative included), ``"1/V"``, ``"1/V^k"``, ``"q"``
(dynamic pressure ``0.5 density V^2``), ``"q*V^k"``, ``"q/V"``, ``"q/V^k"``.  Example::

    [second_order.K]
    "V^-2" = [[0.04, 0.0], [0.0, 1.0]]

``[first_order]``: ``Q`` (n x n, n = 2N + n_aero; a list ``[Q0, Q1, ...]`` of coefficients of
powers 0, 1, ... of V, or a speed table) and ``q_n`` (n x m column(s) multiplying the nonlinear
force(s), one per nonlinear DoF; a matrix or a speed table).

``[second_order]``: the equations

    M x'' + (D - B) x' + (K - C) x - A x'' + aero_force w + E f_nl(x_n) = 0
    w' = aero_lag w + aero_velocity x' + aero_displacement x

with ``M`` (N x N, constant; symmetric ones must be positive definite, any must be
non-singular), ``D``, ``K`` (N x N, required), ``A``, ``B``, ``C`` (optional; lists of
coefficients of powers of V as in version 1, or matrices, or speed tables; ``A`` constant
unless the file is version-1 style), ``E`` (N x m, default: each force on its own DoF's
equation), and with ``aero_states``: ``aero_force`` (N x n_aero), ``aero_lag``
(n_aero x n_aero, required), ``aero_velocity`` and ``aero_displacement`` (n_aero x N).
Matrices need not be symmetric (aerodynamic and apparent-mass terms seldom are).

``[tabulated]``: structural ``M``, ``D``, ``K`` and generalised aerodynamic forces tabulated at
reduced frequencies, converted to state space by rational-function approximation (see
:mod:`flutterlab.models.tabulated` for its keys).

``[[nonlinearity]]``: ``dof``, ``kind = "polynomial"`` (``powers``, ``coefficients``, optional
``names``) or ``"freeplay"`` (``gap``, ``stiffness``, optional ``names``).  Parameter names
(nonlinear ones and ``[parameters]``) must be unique.

Hostile input: the text is bounded (:data:`MAX_BYTES`) and its bracket nesting
(:data:`MAX_DEPTH`) is checked before the TOML parser runs; booleans, strings or ragged lists
where numbers are expected are rejected naming the key.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np

from ..errors import FlutterlabError, ModelFileError
from .nonlinearity import Freeplay, Polynomial
from .system import System

#: largest model file accepted (bytes of text)
MAX_BYTES = 32 * 1024 * 1024
#: deepest bracket nesting accepted (a list of matrices needs 3)
MAX_DEPTH = 6
#: supported format versions
FORMAT_VERSIONS = (1, 2)

_TOP_KEYS = {"format_version", "name", "dofs", "aero_states", "description", "first_order", "second_order",
             "tabulated", "nonlinearity", "units", "parameters", "speed_range"}


def load_model(path: str | Path) -> System:
    """Load a :class:`System` from a TOML model file (see module docstring)."""
    path = Path(path)
    if not path.exists():
        raise ModelFileError(f"model file {str(path)!r} not found")
    if path.is_dir():
        raise ModelFileError(f"model file {str(path)!r} is a directory")
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise ModelFileError(f"model file {str(path)!r} has {size} bytes, more than the limit of {MAX_BYTES}")
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelFileError(f"model file {str(path)!r} cannot be read: {exc}") from exc
    return loads_model(text, source=str(path), base_dir=path.parent)


_TOKENS = re.compile(r'"""|\'\'\'|["\'#\[\]{}\n]')


def _nesting_depth(text: str) -> int:
    """Deepest ``[``/``{`` nesting of TOML values, outside strings and comments.

    A scan over the structural characters only (found by one regular expression, so numbers cost
    nothing): linear in the text, bounded before the TOML parser (whose recursion the depth drives)
    sees the text.
    """
    depth = best = 0
    n = len(text)
    pos = 0
    line_start = True  # only whitespace since the last newline
    last_nl = -1
    while True:
        m = _TOKENS.search(text, pos)
        if m is None:
            return best
        tok, i = m.group(), m.start()
        if tok == "\n":
            last_nl, pos = i, i + 1
            continue
        line_start = text[last_nl + 1:i].strip() == ""
        if tok in ('"""', "\'\'\'"):
            j = text.find(tok, i + 3)
            pos = n if j < 0 else j + 3
        elif tok in "\"'":
            j = i + 1
            while j < n and text[j] != tok and text[j] != "\n":
                j += 2 if (tok == '"' and text[j] == "\\") else 1
            pos = j + 1
        elif tok == "#":
            j = text.find("\n", i)
            pos = n if j < 0 else j
        elif tok in "[{":
            if line_start and depth == 0 and tok == "[":  # a table header [x] / [[x]] (no '=' on its line)
                j = text.find("\n", i)
                if "=" not in text[i: n if j < 0 else j]:
                    pos = n if j < 0 else j
                    continue
            depth += 1
            best = max(best, depth)
            pos = i + 1
        else:  # ] or }
            depth = max(0, depth - 1)
            pos = i + 1


#: numeric arrays of at least this many characters are read by the JSON parser (C), not by tomllib
_FAST_ARRAY_CHARS = 2000
_NUMERIC_ARRAY = re.compile(r"=[ \t]*(\[[0-9eE+\-.,\s\[\]]*\])[ \t]*(?=\n|$)")


def _extract_arrays(text: str):
    """Replace large purely numeric arrays by placeholder strings; returns (text, {placeholder: array}).

    Only arrays made of digits, signs, dots, exponents, commas, brackets and whitespace qualify (no
    booleans, strings or comments can hide in them); anything JSON cannot read stays for tomllib.
    """
    import json

    arrays = {}
    out, last = [], 0
    for m in _NUMERIC_ARRAY.finditer(text):
        body = m.group(1)
        if len(body) < _FAST_ARRAY_CHARS:
            continue
        try:
            val = np.asarray(json.loads(body), dtype=float)
        except (ValueError, TypeError):
            continue  # ragged, trailing commas, '+1': left to tomllib and the checks
        key = f"__flutterlab_array_{len(arrays)}__"
        arrays[key] = val
        out += [text[last:m.start(1)], f'"{key}"']
        last = m.end(1)
    if not arrays:
        return text, arrays
    out.append(text[last:])
    return "".join(out), arrays


def _restore_arrays(obj, arrays):
    if isinstance(obj, dict):
        return {k: _restore_arrays(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_restore_arrays(v, arrays) for v in obj]
    if isinstance(obj, str) and obj in arrays:
        return arrays[obj]
    return obj


def loads_model(text: str, source: str = "<string>", base_dir: str | Path | None = None) -> System:
    """Parse TOML text into a :class:`System`; :class:`ModelFileError` names the key on error.

    ``base_dir`` resolves relative table files of ``[tabulated]`` (the model file's folder).
    """
    if len(text) > MAX_BYTES:
        raise ModelFileError(f"{source}: model text has {len(text)} characters, more than the limit of {MAX_BYTES}")
    if text.startswith("\ufeff"):  # a UTF-8 byte-order mark (some Windows editors write one): not part of the TOML
        text = text[1:]
    depth = _nesting_depth(text)
    if depth > MAX_DEPTH:
        raise ModelFileError(f"{source}: lists nested {depth} deep; a model file needs at most {MAX_DEPTH}")
    text, arrays = _extract_arrays(text)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(f"{source}: not valid TOML: {exc}") from exc
    except RecursionError:
        raise ModelFileError(f"{source}: lists nested too deep") from None
    if arrays:
        doc = _restore_arrays(doc, arrays)
    try:
        return _build(doc, source, None if base_dir is None else Path(base_dir))
    except ModelFileError:
        raise
    except FlutterlabError as exc:
        raise ModelFileError(f"{source}: {exc}") from exc


# ----------------------------------------------------------------------------- values
def read_numeric(val, key: str, source: str, max_depth: int = 4):
    """Nested list of finite numbers (no booleans, strings or ragged rows) -> float ndarray."""
    if isinstance(val, np.ndarray):  # a large array read by the fast path (numbers only by construction)
        if val.ndim > max_depth:
            raise ModelFileError(f"{source}: key {key!r} is nested deeper than {max_depth} levels")
        if not np.all(np.isfinite(val)):
            raise ModelFileError(f"{source}: key {key!r} contains non-finite values")
        return val

    def walk(v, d):
        if isinstance(v, bool):
            raise ModelFileError(f"{source}: key {key!r} contains a boolean where a number is expected")
        if isinstance(v, (int, float)):
            return
        if isinstance(v, list):
            if d >= max_depth:
                raise ModelFileError(f"{source}: key {key!r} is nested deeper than {max_depth} levels")
            for x in v:
                walk(x, d + 1)
            return
        raise ModelFileError(f"{source}: key {key!r} must contain numbers only, found {type(v).__name__}")

    walk(val, 0)
    try:
        arr = np.asarray(val, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"{source}: key {key!r} must be a numeric (nested) list with rows of equal length") from exc
    if not np.all(np.isfinite(arr)):
        raise ModelFileError(f"{source}: key {key!r} contains non-finite values")
    return arr


def read_matrix(doc, key, shape, source, allow_vector=False):
    """The finite matrix of ``shape`` at ``key`` of a model-file table ``doc`` (or ``doc`` itself); a
    vector is accepted where ``allow_vector``; :class:`ModelFileError` naming ``source`` and ``key``."""
    val = doc.get(key.split(".")[-1]) if isinstance(doc, dict) else doc
    arr = read_numeric(val, key, source)
    if allow_vector and arr.ndim == 1:
        arr = arr[:, None]
    if shape is not None and arr.shape != shape:
        raise ModelFileError(f"{source}: key {key!r} must have shape {shape}, got {arr.shape}")
    return arr


def _coeff_list(table, key, n, source):
    if key not in table:
        return None
    val = table[key]
    if isinstance(val, np.ndarray):
        val = list(val) if val.ndim == 3 else [val]
    if not isinstance(val, list) or not val:
        raise ModelFileError(f"{source}: key {key!r} must be a non-empty list of {n}x{n} matrices")
    # a single matrix given without the outer list
    if isinstance(val[0], list) and val and not isinstance(val[0][0], list):
        val = [val]
    return [read_matrix(m, f"{key}[{k}]", (n, n), source) for k, m in enumerate(val)]


_SPEED_FN = re.compile(r"^(?:(?P<q>q)(?:(?P<op>[*/])V(?:\^(?P<qk>-?\d+))?)?|(?P<one>1)(?:/V(?:\^(?P<ik>\d+))?)?"
                       r"|V(?:\^(?P<k>-?\d+))?)$")


def speed_function(name: str, density: float | None, key: str = "", source: str = "") -> tuple[int, float]:
    """``(power, factor)`` of a speed function name: ``f(V) = factor * V**power``.

    ``"1"``, ``"V"``, ``"V^k"``, ``"1/V"``, ``"1/V^k"``, ``"q"`` (``0.5 density V^2``), ``"q*V^k"``,
    ``"q/V"``, ``"q/V^k"``; k any integer (at most 8 in magnitude).
    """
    m = _SPEED_FN.match(str(name).replace(" ", ""))
    if m is None:
        raise ModelFileError(f"{source}: key {key!r}: unknown speed function {name!r} "
                             "(use 1, V, V^k, 1/V, 1/V^k, q, q*V^k, q/V^k)")
    g = m.groupdict()
    if g["q"]:
        if density is None:
            raise ModelFileError(f"{source}: key {key!r}: speed function {name!r} needs parameters.density")
        k = int(g["qk"]) if g["qk"] else 1
        k = 2 + (0 if not g["op"] else (k if g["op"] == "*" else -k))
        power, factor = k, 0.5 * density
    elif g["one"]:
        power, factor = (-(int(g["ik"]) if g["ik"] else 1) if "/" in name else 0), 1.0
    else:
        power, factor = (int(g["k"]) if g["k"] else 1), 1.0
    if abs(power) > 8:
        raise ModelFileError(f"{source}: key {key!r}: speed power {power} is outside [-8, 8]")
    return power, factor


def _terms(table, key, shape, source, density, allow_vector=False, powers_list=False) -> dict | None:
    """A matrix key as ``{power: matrix}``: a matrix, a speed table, or (``powers_list``) a v1 list of powers."""
    if key not in table:
        return None
    val = table[key]
    where = f"{source}"
    if isinstance(val, dict):
        out: dict[int, np.ndarray] = {}
        if not val:
            raise ModelFileError(f"{where}: key {key!r}: empty speed table")
        for fn, mat in val.items():
            k, fac = speed_function(fn, density, f"{key}.{fn}", source)
            a = read_matrix(mat, f"{key}.{fn}", shape, source, allow_vector=allow_vector)
            out[k] = out.get(k, 0.0) + fac * a
        return out
    if powers_list and isinstance(val, np.ndarray) and val.ndim == 3:
        return {k: read_matrix(m, f"{key}[{k}]", shape, source) for k, m in enumerate(val)}
    if powers_list and isinstance(val, list) and val and isinstance(val[0], (list, np.ndarray)) and len(val[0]) and \
            isinstance(val[0][0], (list, np.ndarray)):
        return {k: m for k, m in enumerate(_coeff_list(table, key, shape[0], source))}
    if powers_list and isinstance(val, list) and not val:
        return {}
    return {0: read_matrix(val, key, shape, source, allow_vector=allow_vector)}


def _check_mass(M, key, source):
    """Symmetric mass: positive definite; any mass: non-singular (#9)."""
    scale = max(1.0, float(np.abs(M).max()))
    if np.allclose(M, M.T, rtol=1e-10, atol=1e-12 * scale):
        try:
            np.linalg.cholesky(0.5 * (M + M.T))
        except np.linalg.LinAlgError:
            raise ModelFileError(f"{source}: key {key!r}: a symmetric mass matrix must be positive definite") from None
    cond = np.linalg.cond(M)
    if not np.isfinite(cond) or cond > 1e14:
        raise ModelFileError(f"{source}: key {key!r} is singular (condition number {cond:.3g})")


# ----------------------------------------------------------------------------- build
def _str_list(doc, key, source, required=True):
    v = doc.get(key)
    if v is None and not required:
        return ()
    if not isinstance(v, list) or (required and not v) or not all(isinstance(d, str) and d for d in v):
        raise ModelFileError(f"{source}: key {key!r} must be a {'non-empty ' if required else ''}list of names")
    if len(set(v)) != len(v):
        raise ModelFileError(f"{source}: key {key!r} has repeated names")
    return tuple(v)


def read_number(v, key, source):
    """``v`` as a finite float (no booleans); :class:`ModelFileError` naming ``source`` and ``key``."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ModelFileError(f"{source}: key {key!r} must be a finite number")
    return float(v)


def _nonlinearities(doc, dofs, source):
    nls = []
    raw = doc.get("nonlinearity", [])
    if isinstance(raw, list):  # long coefficient lists may have come through the fast array path
        raw = [{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in e.items()} if isinstance(e, dict)
               else e for e in raw]
    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, list):
        raise ModelFileError(f"{source}: key 'nonlinearity' must be an array of tables [[nonlinearity]]")
    for i, entry in enumerate(raw):
        where = f"nonlinearity[{i}]"
        if not isinstance(entry, dict):
            raise ModelFileError(f"{source}: {where} must be a table")
        dof = entry.get("dof")
        if dof not in dofs:
            raise ModelFileError(f"{source}: {where}.dof must be one of {list(dofs)}, got {dof!r}")
        kind = entry.get("kind")
        names = entry.get("names")
        if names is not None and (not isinstance(names, list) or not all(isinstance(x, str) and x for x in names)):
            raise ModelFileError(f"{source}: {where}.names must be a list of non-empty strings")
        if names is not None and len(set(names)) != len(names):
            dup = sorted({x for x in names if names.count(x) > 1})
            raise ModelFileError(f"{source}: {where}.names: parameter name {dup[0]!r} is used twice")
        if kind == "polynomial":
            powers = entry.get("powers")
            coeffs = entry.get("coefficients")
            if not isinstance(powers, list) or not all(isinstance(p, int) and not isinstance(p, bool) and p >= 1 for p in powers):
                raise ModelFileError(f"{source}: {where}.powers must be a list of integers >= 1")
            if not isinstance(coeffs, list) or len(coeffs) != len(powers):
                raise ModelFileError(f"{source}: {where}.coefficients must be a list as long as powers")
            coeffs = [read_number(c, f"{where}.coefficients", source) for c in coeffs]
            if names is not None and len(names) != len(powers):
                raise ModelFileError(f"{source}: {where}.names must be a list as long as powers")
            nls.append(Polynomial(dof, tuple(powers), tuple(coeffs), tuple(names) if names else None))
        elif kind == "freeplay":
            gap = read_number(entry.get("gap"), f"{where}.gap", source)
            stiff = read_number(entry.get("stiffness"), f"{where}.stiffness", source)
            if gap < 0:
                raise ModelFileError(f"{source}: {where}.gap must be >= 0")
            if names is not None and len(names) != 2:
                raise ModelFileError(f"{source}: {where}.names must name the gap and the stiffness")
            nls.append(Freeplay(dof, gap, stiff, tuple(names or ("delta", "Knl"))))
        else:
            raise ModelFileError(f"{source}: {where}.kind must be 'polynomial' or 'freeplay', got {kind!r}")
    seen: dict[str, str] = {}
    for i, nl in enumerate(nls):
        for pname in nl.parameters:
            if pname in seen:
                raise ModelFileError(f"{source}: nonlinearity[{i}]: parameter name {pname!r} is used twice")
            seen[pname] = f"nonlinearity[{i}]"
    return nls


def _build(doc: dict, source: str, base_dir: Path | None = None, overrides: dict | None = None) -> System:
    unknown = set(doc) - _TOP_KEYS
    if unknown:
        raise ModelFileError(f"{source}: unknown top-level key(s) {sorted(unknown)}")
    version = doc.get("format_version", 1)
    if isinstance(version, bool) or version not in FORMAT_VERSIONS:
        raise ModelFileError(f"{source}: key 'format_version' must be one of {list(FORMAT_VERSIONS)}, got {version!r}")
    name = doc.get("name")
    if not isinstance(name, str) or not name:
        raise ModelFileError(f"{source}: key 'name' must be a non-empty string")
    dofs = _str_list(doc, "dofs", source)
    aero = _str_list(doc, "aero_states", source, required=False)
    if set(aero) & set(dofs):
        raise ModelFileError(f"{source}: key 'aero_states' repeats DoF names {sorted(set(aero) & set(dofs))}")
    n, na = len(dofs), len(aero)
    nls = _nonlinearities(doc, dofs, source)
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise ModelFileError(f"{source}: key 'description' must be a string")
    units = doc.get("units", {})
    if not isinstance(units, dict) or not all(isinstance(v, str) for v in units.values()):
        raise ModelFileError(f"{source}: key 'units' must be a table of strings")
    from .units import Units

    try:
        Units.from_mapping(units)
    except FlutterlabError as exc:
        raise ModelFileError(f"{source}: key 'units': {exc}") from None
    params = doc.get("parameters", {})
    if not isinstance(params, dict):
        raise ModelFileError(f"{source}: key 'parameters' must be a table of numbers")
    params = {k: read_number(v, f"parameters.{k}", source) for k, v in params.items()}
    dup = set(params) & {p for nl in nls for p in nl.parameters}
    if dup:
        raise ModelFileError(f"{source}: parameter name(s) {sorted(dup)} used both in [parameters] and a nonlinearity")
    if overrides:
        params.update(overrides)
    density = params.get("density")
    if density is not None and not density > 0:
        raise ModelFileError(f"{source}: key 'parameters.density' must be > 0, got {density:g}")
    speed_range = doc.get("speed_range")
    if speed_range is not None:
        sr = read_numeric(speed_range, "speed_range", source)
        if sr.shape != (2,) or not 0 <= sr[0] < sr[1]:
            raise ModelFileError(f"{source}: key 'speed_range' must be [v_min, v_max] with 0 <= v_min < v_max")
        speed_range = (float(sr[0]), float(sr[1]))
    kinds = [k for k in ("first_order", "second_order", "tabulated") if k in doc]
    if len(kinds) != 1:
        raise ModelFileError(f"{source}: give exactly one of the tables [first_order], [second_order] or [tabulated]")
    kw = dict(description=description, units=units)
    if params:
        def rebuild(**values):
            return _build(doc, source, base_dir, overrides={k: v for k, v in values.items() if k in params})
        kw.update(physical=params, rebuild=rebuild)
    m = len({nl.dof for nl in nls})
    nl_dofs = []
    for nl in nls:
        for d in nl.dofs:
            if d not in nl_dofs:
                nl_dofs.append(d)
    if kinds[0] == "first_order":
        t = doc["first_order"]
        if not isinstance(t, dict):
            raise ModelFileError(f"{source}: [first_order] must be a table")
        ns = 2 * n + na
        if "Q" not in t:
            raise ModelFileError(f"{source}: key 'first_order.Q' is missing")
        Qt = _prefixed(lambda: _terms(t, "Q", (ns, ns), source, density, powers_list=True), "first_order.")
        if "q_n" not in t:
            raise ModelFileError(f"{source}: key 'first_order.q_n' is missing")
        qt = _prefixed(lambda: _terms(t, "q_n", None, source, density, allow_vector=True), "first_order.")
        for k, q in qt.items():
            if q.ndim == 1:
                q = qt[k] = q[:, None]
            if q.ndim != 2 or q.shape[0] != ns:
                raise ModelFileError(f"{source}: key 'first_order.q_n' must have {ns} rows, got shape {q.shape}")
            if m and q.shape[1] != m:
                raise ModelFileError(f"{source}: key 'first_order.q_n' must have {m} column(s), one per nonlinear DoF")
        if not m:
            qt = {}
        return System.from_terms(name, dofs, Qt, qt, nls, aero_states=aero, speed_range=speed_range, **kw)
    if kinds[0] == "tabulated":
        from .tabulated import build_tabulated

        t = doc["tabulated"]
        if not isinstance(t, dict):
            raise ModelFileError(f"{source}: [tabulated] must be a table")
        if aero:
            raise ModelFileError(f"{source}: [tabulated] names its own aerodynamic states; remove 'aero_states'")
        so, aero, info = build_tabulated(t, dofs, source, base_dir, params)
        kw["metadata"] = {"tabulated": info}
        return _second_order_terms(name, dofs, aero, so, nls, nl_dofs, speed_range, "tabulated", source, kw)
    t = doc["second_order"]
    if not isinstance(t, dict):
        raise ModelFileError(f"{source}: [second_order] must be a table")
    for key in ("M", "D", "K"):
        if key not in t:
            raise ModelFileError(f"{source}: key 'second_order.{key}' is missing")
    v1_style = not aero and all(not isinstance(t.get(k), dict) for k in ("D", "K", "A", "B", "C", "E"))
    if v1_style:
        mats = {key: read_matrix(t, f"second_order.{key}", (n, n), source) for key in ("M", "D", "K")}
        _check_mass(mats["M"], "second_order.M", source)
        coeffs = {key: _coeff_list(t, key, n, source) for key in ("A", "B", "C")}
        E = read_matrix(t, "second_order.E", None, source, allow_vector=True) if "E" in t else None
        try:
            sysm = System.from_second_order(name, dofs, mats["M"], mats["D"], mats["K"], coeffs["A"], coeffs["B"],
                                            coeffs["C"], nls, E=E, check_symmetry=False, **kw)
        except ModelFileError:
            raise
        except FlutterlabError as exc:
            raise ModelFileError(f"{source}: [second_order]: {exc}") from exc
        if speed_range is not None:
            from dataclasses import replace

            sysm = replace(sysm, speed_range=speed_range)
        return sysm
    so = {}
    shapes = {"M": (n, n), "D": (n, n), "K": (n, n), "A": (n, n), "B": (n, n), "C": (n, n), "E": None,
              "aero_force": (n, na), "aero_lag": (na, na), "aero_velocity": (na, n), "aero_displacement": (na, n)}
    for key in t:
        if key not in shapes:
            raise ModelFileError(f"{source}: unknown key 'second_order.{key}'")
        if key.startswith("aero_") and not na:
            raise ModelFileError(f"{source}: key 'second_order.{key}' needs 'aero_states'")
    if na and "aero_lag" not in t:
        raise ModelFileError(f"{source}: key 'second_order.aero_lag' is missing (the aerodynamic states' own equations)")
    for key, shape in shapes.items():
        val = _prefixed(lambda: _terms(t, key, shape, source, density, allow_vector=key == "E",
                                       powers_list=key in ("A", "B", "C")), "second_order.")
        if val is not None:
            so[key] = val
    return _second_order_terms(name, dofs, aero, so, nls, nl_dofs, speed_range, "second_order", source, kw)


def _prefixed(fn, prefix):
    """Run ``fn``; prefix the key named in its ModelFileError with the table name."""
    try:
        return fn()
    except ModelFileError as exc:
        msg = str(exc)
        msg = re.sub(r"key '(?!" + re.escape(prefix) + ")", "key '" + prefix, msg, count=1)
        raise ModelFileError(msg) from None


def _second_order_terms(name, dofs, aero, so, nls, nl_dofs, speed_range, table, source, kw) -> System:
    """First-order Laurent terms of the second-order form with aerodynamic states (module docstring):

    ``Q_k = [[Mi (B_k - D_k), Mi (C_k - K_k), -Mi F_k], [I d_k0, 0, 0], [Wv_k, Wx_k, Wl_k]]``,
    ``q_n,k = [-Mi E_k; 0; 0]`` with ``Mi = (M - A)^-1`` (A constant in V).
    """
    n, na = len(dofs), len(aero)
    m = len(nl_dofs)
    M = so["M"]
    if set(M) != {0}:
        raise ModelFileError(f"{source}: key '{table}.M' must not depend on the speed")
    M = M[0]
    A = so.get("A", {0: np.zeros((n, n))})
    if any(k != 0 and np.any(v) for k, v in A.items()):
        raise ModelFileError(f"{source}: key '{table}.A' (apparent mass) must be constant in V with aerodynamic "
                             "states or speed tables; move V-dependent inertia into the aerodynamic states")
    Meff = M - A.get(0, 0.0)
    _check_mass(M, f"{table}.M", source)
    _check_mass(Meff, f"{table}.M - A", source)
    Mi = np.linalg.inv(Meff)
    E = so.get("E")
    if E is None:
        E0 = np.zeros((n, m))
        for j, d in enumerate(nl_dofs):
            E0[dofs.index(d), j] = 1.0
        E = {0: E0}
    for k, e in E.items():
        if e.ndim == 1:
            E[k] = e = e[:, None]
        if e.shape != (n, m):
            raise ModelFileError(f"{source}: key '{table}.E' must have shape {(n, m)} (one column per nonlinear DoF)")
    powers = set()
    for key in ("D", "K", "B", "C", "aero_force", "aero_lag", "aero_velocity", "aero_displacement"):
        powers |= set(so.get(key, {}))
    powers.add(0)
    Q = {}
    Z = lambda r, c: np.zeros((r, c))  # noqa: E731
    for k in sorted(powers):
        g = lambda key, shape: so.get(key, {}).get(k, Z(*shape))  # noqa: E731
        top = np.hstack([Mi @ (g("B", (n, n)) - g("D", (n, n))), Mi @ (g("C", (n, n)) - g("K", (n, n))),
                         -Mi @ g("aero_force", (n, na))])
        mid = np.hstack([np.eye(n) if k == 0 else Z(n, n), Z(n, n + na)])
        bot = np.hstack([g("aero_velocity", (na, n)), g("aero_displacement", (na, n)), g("aero_lag", (na, na))])
        Q[k] = np.vstack([top, mid, bot])
    qn = {k: np.vstack([-Mi @ e, Z(n + na, m)]) for k, e in E.items()} if m else {}
    return System.from_terms(name, dofs, Q, qn, nls, aero_states=aero, speed_range=speed_range, **kw)


def _fmt(a) -> str:
    a = np.asarray(a, dtype=float)
    if a.ndim == 0:
        return repr(float(a))
    return "[" + ", ".join(_fmt(x) for x in a) + "]"


def _tstr(x) -> str:
    import json

    return json.dumps(str(x))  # a JSON string is a valid TOML basic string


def _speed_key(k: int) -> str:
    return "1" if k == 0 else ("V" if k == 1 else f"V^{k}")


def dumps_model(system: System) -> str:
    """TOML text of ``system`` in first-order form (loadable with :func:`loads_model`).

    Systems with aerodynamic states, negative powers of V, a units table or a speed range are
    written in format version 2 (``Q`` and ``q_n`` as speed tables); others in version 1.  Only
    polynomial and freeplay nonlinearities can be written; Q must be a sum of powers of V.
    """
    v2 = bool(system.aero_states or system.speed_range or system.units) and system.Q_terms is not None
    if system.Q_coeffs is None and not (system.Q_terms is not None):
        raise ModelFileError("only systems with Q a sum of powers of V can be written as model files")
    if system.Q_coeffs is None:
        v2 = True
    lines = ["format_version = 2"] if v2 else []
    lines += [f"name = {_tstr(system.name)}", "dofs = [" + ", ".join(_tstr(d) for d in system.dofs) + "]"]
    if system.description:
        lines.append("description = " + _tstr(system.description))
    if v2 and system.aero_states:
        lines.append("aero_states = [" + ", ".join(_tstr(d) for d in system.aero_states) + "]")
    if v2 and system.speed_range:
        lines.append(f"speed_range = [{system.speed_range[0]!r}, {system.speed_range[1]!r}]")
    if v2 and system.units:
        lines += ["", "[units]"] + [f"{_tstr(k)} = {_tstr(v)}" for k, v in system.units.items()]
    if not v2:
        lines += ["", "[first_order]", "Q = [" + ",\n     ".join(_fmt(q) for q in system.Q_coeffs) + "]"]
        qn = system.q_n()
        lines.append("q_n = " + (_fmt(qn[:, 0]) if qn.shape[1] == 1 else _fmt(qn)))
    else:
        lines += ["", "[first_order.Q]"] + [f'"{_speed_key(k)}" = {_fmt(q)}' for k, q in system.Q_terms]
        if system.n_nonlinear:
            terms = system.q_n_terms if system.q_n_terms is not None else ((0, system.q_n()),)
            lines += ["", "[first_order.q_n]"] + [f'"{_speed_key(k)}" = {_fmt(q)}' for k, q in terms]
        else:
            lines += ["", "[first_order]", f"q_n = {_fmt(np.zeros((system.n_state, 1)))}"]
    for nl in system.nonlinearities:
        lines += ["", "[[nonlinearity]]"]
        if isinstance(nl, Polynomial):
            lines += [f"dof = {_tstr(nl.dof)}", 'kind = "polynomial"', f"powers = {list(nl.powers)}",
                      f"coefficients = {_fmt(nl.coefficients)}", "names = [" + ", ".join(_tstr(x) for x in nl.names) + "]"]
        elif isinstance(nl, Freeplay):
            lines += [f"dof = {_tstr(nl.dof)}", 'kind = "freeplay"', f"gap = {nl.gap!r}", f"stiffness = {nl.stiffness!r}",
                      "names = [" + ", ".join(_tstr(x) for x in nl.names) + "]"]
        else:
            raise ModelFileError(f"cannot write {nl.describe()} to a model file")
    return "\n".join(lines) + "\n"
