"""Cost limits of every user input, checked before any work starts (one place, documented values).

A server (the app) and a command line must never be made to run for hours or to allocate
gigabytes by a small input: a polynomial power of 10^6 in a 714-byte model file, a speed of
1e12 m/s in an observation file, ``simulate --t-end 1e9``.  Each input whose size sets the cost
of the work has a limit here; :func:`check` raises :class:`LimitError` (a
:class:`~flutterlab.errors.ParameterError`) naming the input, its value, the limit and how to
raise it.

Two profiles:

``CLI``
    the command line and the library default.  A user who means it raises a limit with
    ``--limit NAME=VALUE`` (repeatable) or lifts them all by ``LARGE_FACTOR`` with
    ``--allow-large``; in Python, ``with limits.override(dofs=1000): ...`` or
    ``limits.set_active(...)``.
``APP``
    the browser app: stricter, because one session must not take the server from the
    others; it has no override (a session cannot raise its own limits).

The values and why (each is far above what the thesis, the shipped models and the measured data
need, and far below what takes a machine down):

===================  =========  =========  ================================================================
limit                CLI        app        why
===================  =========  =========  ================================================================
polynomial_degree    25         15         the thesis uses powers <= 5; an exact AFT needs (p+1)H+1 samples,
                                           so the cost grows linearly in p (10^9 asked for 22 GiB)
dofs                 400        200        reduced structural models have 2-200 DoFs; the linear analysis is
                                           O(N^3) per speed step and the HBM Jacobian O((2H+1)^2 N^2) memory
nonlinear_parameters 2000       50         coefficients of the nonlinear forces (the models here have 2); every
                                           AFT evaluates each term, and the app builds a slider for each (2500
                                           one-term nonlinearities in a 254 kB file froze the server for 60 s)
parameters           20000      1000       named model parameters (tr9 has 51), listed, selectable in the
                                           Boundaries pane and rebuilt from by every parameter change
harmonics            100        60         LCOs of the thesis converge by H = 12-20; H = 40 is a convergence
                                           study; beyond 100 the harmonics are below round-off
time_samples         8192       4096       AFT samples per period (default (p+1)H+1); 8192 x (2H+1) bases
hbm_unknowns         12000      4000       (2H+1) N; the dense Newton matrix is its square (12000: 1.2 GB,
                                           4000: 128 MB)
speed                2000 m/s   2000 m/s   every speed (observations, ranges, simulate): Mach 6 at sea level,
                                           far above flutter of wings and rotors (whirl flutter ~300 m/s); the
                                           linear scan of an identification steps 0.05 m/s up to 3 x the
                                           largest observed speed (1e12 asked 437 TiB; 2000 takes seconds)
speed_steps          1e6        1e5        (v_max - v_min) / step of a linear scan or continuation range
continuation_points  20000      5000       points of one continuation (the app's budget widget allows 5000)
observations         10000      2000       rows of an observation file (the Bristol rig file has ~100)
simulation_samples   5e6        1e6        output samples of a time integration (x 2N states x 8 bytes;
                                           --t-end 1e9 asked 3 TiB)
grid_points          2000       500        amplitude / arclength grid of an identification surrogate
posterior_samples    1e6        1e5        sampler population and posterior draws of an identification
                                           (n_samples, n_band_samples): memory grows linearly, 1e8 filled
                                           24 GB; the defaults are 1000-4000 (the app's budgets are fixed
                                           presets, far below both)
training_runs        1e5        5000       HBM runs an identification may ask for (n_increment, n_validation,
                                           max_train, min_train, max_iterations x n_increment; max_runs is a
                                           cap and any value of it is fine): 0.1-3 s each; the thesis' budgets
                                           are a few hundred
===================  =========  =========  ================================================================
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import threading
from dataclasses import dataclass

from .errors import ParameterError

__all__ = ["Limit", "LimitError", "LIMITS", "CLI", "APP", "LARGE_FACTOR", "check", "active", "set_active",
           "override", "check_system", "check_speed_range", "LIMITS_ENV", "APP_HOW", "parse_limit_options", "table"]


class LimitError(ParameterError):
    """An input exceeds a cost limit; the message names the limit and how to raise it."""


@dataclass(frozen=True)
class Limit:
    """One limit: its name, unit, CLI and app values and the reason."""

    name: str
    cli: float
    app: float
    unit: str
    why: str


LIMITS: dict[str, Limit] = {lim.name: lim for lim in (
    Limit("polynomial_degree", 25, 15, "", "the AFT cost grows linearly with the power; the thesis uses <= 5"),
    Limit("dofs", 400, 200, "DoFs", "linear analysis O(N^3) per speed, HBM memory O((2H+1)^2 N^2)"),
    Limit("nonlinear_parameters", 2000, 50, "parameters", "every AFT evaluates each term; the app builds a slider "
          "per parameter (2500 froze the server for a minute)"),
    Limit("parameters", 20000, 1000, "parameters", "named model parameters: listed, selectable and rebuilt from"),
    Limit("harmonics", 100, 60, "", "LCOs converge by H = 12-20"),
    Limit("time_samples", 8192, 4096, "samples", "AFT samples per period"),
    Limit("hbm_unknowns", 12000, 4000, "unknowns", "(2H+1) N; the dense Newton matrix is its square"),
    Limit("speed", 2000, 2000, "m/s", "Mach 6 at sea level; the linear scans step through the range"),
    Limit("speed_steps", 1e6, 1e5, "steps", "speed range / step of a scan"),
    Limit("continuation_points", 20000, 5000, "points", "points of one continuation"),
    Limit("observations", 10000, 2000, "rows", "rows of an observation file"),
    Limit("simulation_samples", 5e6, 1e6, "samples", "output samples of a time integration"),
    Limit("grid_points", 2000, 500, "points", "surrogate grid of an identification"),
    Limit("posterior_samples", 1e6, 1e5, "samples", "sampler population and posterior draws of an identification: "
          "memory grows linearly (1e8 filled 24 GB)"),
    Limit("training_runs", 1e5, 5000, "runs", "HBM continuation runs of an identification, 0.1-3 s each"),
)}

#: how to raise a limit, in the app's messages (a session cannot raise its own limits)
APP_HOW = "the command line (flutterlab COMMAND --limit NAME=VALUE); the app's limits are fixed"

#: factor by which ``--allow-large`` raises every CLI limit
LARGE_FACTOR = 100

CLI = {k: v.cli for k, v in LIMITS.items()}
APP = {k: v.app for k, v in LIMITS.items()}

#: environment variable carrying the active limits (JSON) to worker processes
LIMITS_ENV = "FLUTTERLAB_LIMITS"

_lock = threading.Lock()
_how = "--limit NAME=VALUE or --allow-large"


def _from_env() -> dict[str, float]:
    out = dict(CLI)
    text = os.environ.get(LIMITS_ENV)
    if text:
        try:
            from .serialize import float_from_json

            doc = json.loads(text)
            out.update({k: float_from_json(v) for k, v in doc.items() if k in LIMITS and float_from_json(v) > 0})
        except (ValueError, TypeError, AttributeError):
            pass  # a malformed variable leaves the defaults
    return out


_active: dict[str, float] = _from_env()


def active() -> dict[str, float]:
    """The limits now in force (a copy)."""
    return dict(_active)


def set_active(values: dict | None = None, how: str | None = None) -> None:
    """Make ``values`` (a full or partial mapping over the CLI defaults) the limits in force."""
    global _active, _how
    new = dict(CLI)
    for k, v in (values or {}).items():
        if k not in LIMITS:
            raise ParameterError(f"unknown limit {k!r}; known: {', '.join(LIMITS)}")
        new[k] = _positive(k, v)
    with _lock:
        _active = new
        if how is not None:
            _how = how
        if new == CLI:
            os.environ.pop(LIMITS_ENV, None)
        else:  # worker processes started from here inherit the limits
            from .serialize import dumps

            os.environ[LIMITS_ENV] = dumps(new)  # an unlimited input (inf) as "inf"


@contextlib.contextmanager
def override(**values):
    """``with override(dofs=1000): ...``: raise (or lower) limits inside the block."""
    old, old_how = dict(_active), _how
    set_active({**old, **values})
    try:
        yield
    finally:
        set_active(old, old_how)


def _positive(name, v) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"limit {name!r}: {v!r} is not a number") from None
    if not (x > 0) or math.isnan(x):
        raise ParameterError(f"limit {name!r} must be positive, got {v!r}")
    return x


def _fmt(x) -> str:
    import numbers

    if isinstance(x, numbers.Integral):
        return str(int(x))
    x = float(x)
    return f"{int(x)}" if x.is_integer() and abs(x) < 1e6 else f"{x:g}"


def check(name: str, value, what: str | None = None, limits: dict | None = None, how: str | None = None) -> None:
    """Raise :class:`LimitError` if ``value`` exceeds limit ``name`` (of ``limits``, default the active ones).

    ``what`` names the input in the message (default the limit's name); ``how`` says how to raise
    it (default the CLI options; the app passes its own words).
    """
    lim = (limits if limits is not None else _active)[name]
    try:
        v = float(value)
    except (TypeError, ValueError):
        return  # not a number: the caller's own validation reports it
    if math.isnan(v) or abs(v) <= lim:
        return
    info = LIMITS[name]
    unit = f" {info.unit}" if info.unit and info.unit not in ("", "DoFs") else ""
    hint = how if how is not None else _how
    raise LimitError(f"{what or name} = {_fmt(value)}{unit} exceeds the limit {name} = {_fmt(lim)}{unit} "
                     f"({info.why}); raise it with {hint}".replace("NAME", name))


def check_system(system, harmonics: int | None = None, n_time: int | None = None, limits: dict | None = None,
                 how: str | None = None) -> None:
    """Check a :class:`~flutterlab.models.System` (and an HBM order) against the limits before any work."""
    kw = {"limits": limits, "how": how}
    check("dofs", system.n_dof, f"model {system.name!r}: number of DoFs", **kw)
    check("nonlinear_parameters", len(getattr(system, "nonlinear_parameters", {}) or {}),
          f"model {system.name!r}: number of nonlinear parameters", **kw)
    check("parameters", len(getattr(system, "parameters", {}) or {}), f"model {system.name!r}: number of parameters",
          **kw)
    for nl in getattr(system, "nonlinearities", ()):
        deg = getattr(nl, "degree", None)
        if deg is not None:
            check("polynomial_degree", deg, f"model {system.name!r}: polynomial power on {', '.join(nl.dofs)}", **kw)
    if harmonics is not None:
        check("harmonics", harmonics, "harmonics H", **kw)
        check("hbm_unknowns", (2 * int(harmonics) + 1) * system.n_dof, "HBM unknowns (2H+1) N", **kw)
        if n_time is None:
            from .hbm.fourier import default_time_samples

            n_time = default_time_samples(int(harmonics), system.polynomial_degree)
        check("time_samples", n_time, "AFT time samples", **kw)


def check_speed_range(v_min, v_max, step=None, limits: dict | None = None, how: str | None = None) -> None:
    """Speeds and the number of scan steps of ``[v_min, v_max]`` (``step`` m/s; default 0.1 m/s or range/1000).

    Free-stream speeds are >= 0: a negative one raises :class:`~flutterlab.errors.ParameterError`."""
    kw = {"limits": limits, "how": how}
    for nm, v in (("v_min", v_min), ("v_max", v_max)):
        if v is not None:
            check("speed", v, nm, **kw)
            try:
                negative = float(v) < 0
            except (TypeError, ValueError):
                negative = False
            if negative:
                raise ParameterError(f"{nm} = {v:g} m/s: a free-stream speed is >= 0")
    if v_min is not None and v_max is not None and step:
        check("speed_steps", abs(float(v_max) - float(v_min)) / float(step), "speed steps (v_max - v_min) / step",
              **kw)


def parse_limit_options(items, allow_large: bool = False) -> dict[str, float]:
    """``--limit NAME=VALUE`` items (and ``--allow-large``) -> the limits to make active."""
    values = {k: v * LARGE_FACTOR for k, v in CLI.items()} if allow_large else dict(CLI)
    for it in items or []:
        for part in str(it).split(","):
            part = part.strip()
            if not part:
                continue
            if "=" not in part:
                raise ParameterError(f"--limit expects NAME=VALUE, got {part!r}; limits: {', '.join(LIMITS)}")
            k, v = (s.strip() for s in part.split("=", 1))
            if k not in LIMITS:
                raise ParameterError(f"--limit: unknown limit {k!r}; known: {', '.join(LIMITS)}")
            values[k] = _positive(k, v)
    return values


def table() -> list[dict]:
    """The limits as rows (name, cli, app, unit, why), e.g. for the README or ``--help``."""
    return [{"name": v.name, "cli": v.cli, "app": v.app, "unit": v.unit, "why": v.why} for v in LIMITS.values()]
