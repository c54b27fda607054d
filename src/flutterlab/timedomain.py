"""Time-domain truth: simulation, periodic orbits by shooting, monodromy and Floquet multipliers.

Everything here integrates the first-order equations of motion directly (thesis Eq 3.3)::

    X' = Q(V) X + q_n f_nl(x_n),      X = [x'; x]

with scipy's ``solve_ivp`` and is independent of the harmonic-balance code, so it serves as the
reference that the frequency-domain methods are checked against.

* :func:`simulate` marches the state from ``X0`` for ``t_end`` seconds -> :class:`TimeHistory`.
* :func:`monodromy` integrates the state together with the variational equations
  ``Phi' = J(X(t)) Phi``, ``Phi(0) = I``, over one period T; ``Phi(T)`` is the monodromy matrix
  Phi_T of thesis Eq 3.18 (``x_T = Phi_T x_0`` for small perturbations of the orbit).
* :func:`floquet` returns its eigenvalues, the Floquet multipliers, and identifies the trivial one
  (the phase direction ``f(X0)``, multiplier 1 on an exact periodic orbit).  An LCO is stable when
  every other multiplier lies inside the unit circle (thesis §3.2.4).
* :func:`find_periodic_orbit` solves the two-point boundary-value problem ``X(T; X0) = X0`` by
  single shooting (Newton with the monodromy) -> :class:`PeriodicOrbit`; it finds stable and
  unstable LCOs alike.
* :func:`settle_to_lco` integrates until the response settles on a stable LCO and then refines it
  by shooting; this is how a physical (stable) LCO is measured in the time domain.

For a freeplay nonlinearity the vector field is continuous with a discontinuous Jacobian; the
saltation matrix at the switching surfaces is then the identity, so the variational equations
integrated through the kinks give the correct monodromy (the adaptive step control resolves the
kinks; accuracy is somewhat lower than for smooth nonlinearities).

Units: SI throughout. V in m/s, t and T in s, omega in rad/s, displacements in the DoF's unit
(m for heave, rad for pitch, s for the lag state w), velocities in that unit per second.
Amplitude ``amp`` means half peak-to-peak (design notes, Conventions).
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from ._cancel import is_cancelled
from .errors import ConvergenceError, ParameterError, ShapeError, check_finite

__all__ = [
    "TimeHistory",
    "PeriodicOrbit",
    "simulate",
    "monodromy",
    "floquet",
    "find_periodic_orbit",
    "settle_to_lco",
    "rhs_function",
]

_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")


# --------------------------------------------------------------------------- fast right-hand sides
class _Field:
    """The vector field of ``system`` at a fixed speed V, with matrices evaluated once.

    ``f(t, X)`` is thesis Eq 3.3; ``jac(X)`` is ``Q + q_n (df/dx_n) E_v``; ``variational(t, Y)`` is the
    combined state + variational right-hand side.  The combined state is stored as the row-major
    ``(2N, 2N + 1)`` matrix ``Y = [X | Phi]`` so that one product ``Q @ Y`` serves both the state and
    the variational equations; the nonlinear part adds ``q_n [f, (df/dx_n) Phi_v]`` (a rank-m update).
    """

    def __init__(self, system, V: float):
        self.system = system
        self.V = float(V)
        self.n = int(system.n_state)
        self.aero_states = tuple(getattr(system, "aero_states", ()))
        self.Q = np.ascontiguousarray(system.Q(self.V), dtype=float)
        self.idx = np.asarray(system.nl_state_index, dtype=int)
        self.m = len(self.idx)
        self.qn = np.ascontiguousarray(system.q_n(self.V), dtype=float) if self.m else np.zeros((self.n, 0))
        nd = list(system.nonlinear_dofs)
        # (nonlinearity, positions of its DoFs among the nonlinear DoFs)
        self._parts = [(nl, np.array([nd.index(d) for d in nl.dofs], dtype=int)) for nl in system.nonlinearities]
        self._scalar = None
        if self.m == 1 and len(self._parts) == 1:
            self._scalar = _scalar_law(self._parts[0][0])
            self._v = int(self.idx[0])
            self._qcol = self.qn[:, 0].copy()
            self._qcol2 = self._qcol[:, None].copy()

    # ---------------------------------------------------------------- pieces
    def force(self, xn: np.ndarray) -> np.ndarray:
        out = np.zeros_like(xn)
        for nl, pos in self._parts:
            out[pos] += nl.force(xn[pos])
        return out

    def dforce(self, xn: np.ndarray) -> np.ndarray:
        out = np.zeros((self.m, self.m) + xn.shape[1:])
        for nl, pos in self._parts:
            out[np.ix_(pos, pos)] += nl.jacobian(xn[pos])
        return out

    # ---------------------------------------------------------------- fields
    def f(self, t, X):
        out = self.Q @ X
        if self._scalar is not None:
            out += self._qcol * self._scalar[0](float(X[self._v]))
        elif self.m:
            out += self.qn @ self.force(X[self.idx])
        return out

    def jac(self, X) -> np.ndarray:
        J = self.Q.copy()
        if self._scalar is not None:
            J[:, self._v] += self._qcol * self._scalar[1](float(X[self._v]))
        elif self.m:
            J[:, self.idx] += self.qn @ self.dforce(X[self.idx])
        return J

    def jac_t(self, t, X):
        return self.jac(X)

    def variational(self, t, Y):
        n = self.n
        Yr = Y.reshape(n, n + 1)
        out = self.Q @ Yr
        if self._scalar is not None:
            x = float(Yr[self._v, 0])
            row = self._scalar[1](x) * Yr[self._v]
            row[0] = self._scalar[0](x)
            out += self._qcol2 * row
        elif self.m:
            xn = Yr[self.idx, 0]
            rows = self.dforce(xn) @ Yr[self.idx]
            rows[:, 0] = self.force(xn)
            out += self.qn @ rows
        return out.ravel()


def _scalar_law(nl):
    """``(f, df)`` as plain-float functions for a one-DoF nonlinearity (fast inside the integrator)."""
    from .models.nonlinearity import Freeplay, Polynomial

    if isinstance(nl, Polynomial):
        deg = max(nl.powers)
        dense = [0.0] * (deg + 1)  # dense[p] = coefficient of x^p
        for p, c in zip(nl.powers, nl.coefficients):
            dense[int(p)] += float(c)
        fc = tuple(reversed(dense))  # Horner order, highest power first
        dc = tuple(reversed([p * dense[p] for p in range(1, deg + 1)]))

        def f(x):
            r = 0.0
            for c in fc:
                r = r * x + c
            return r

        def df(x):
            r = 0.0
            for c in dc:
                r = r * x + c
            return r

        return f, df
    if isinstance(nl, Freeplay):
        g, k = float(nl.gap), float(nl.stiffness)

        def f(x):
            return k * (x - g) if x > g else (k * (x + g) if x < -g else 0.0)

        def df(x):
            return k if abs(x) > g else 0.0

        return f, df

    def f(x):
        return float(np.asarray(nl.force(np.array([x]))).ravel()[0])

    def df(x):
        return float(np.asarray(nl.jacobian(np.array([x]))).ravel()[0])

    return f, df


def rhs_function(system, V: float):
    """``(f, jac)`` of the first-order system at speed V (thesis Eq 3.3), matrices evaluated once.

    ``f(t, X)`` returns ``X'`` (shape ``(2N,)``) and ``jac(t, X)`` the ``(2N, 2N)`` Jacobian; both are
    faster than :meth:`System.rhs` for repeated calls inside an integrator.
    """
    fld = _Field(system, _check_V(V))
    return fld.f, fld.jac_t


# --------------------------------------------------------------------------- validation helpers
def _check_V(V) -> float:
    return check_finite("V", V)


def _check_state(system, X, name: str = "X0") -> np.ndarray:
    try:
        arr = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be an array of numbers, got {X!r}") from exc
    n = system.n_state
    if arr.shape != (n,):
        raise ShapeError(
            f"{name} must have shape ({n},) = [velocities; displacements; aerodynamic states] of DoFs "
            f"{tuple(system.dofs)} and aerodynamic states {tuple(getattr(system, 'aero_states', ()))}, got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} contains non-finite entries: {arr}")
    return arr.copy()


def _check_positive(name: str, value) -> float:
    v = check_finite(name, value)
    if not v > 0:
        raise ParameterError(f"parameter {name!r} must be > 0, got {v:g}")
    return v


def _check_method(method: str) -> str:
    if method not in _METHODS:
        raise ParameterError(f"unknown integration method {method!r}; use one of {', '.join(_METHODS)}")
    return method


def _dof_index(dofs, dof) -> int:
    if isinstance(dof, (int, np.integer)):
        k = int(dof)
        if not 0 <= k < len(dofs):
            raise ParameterError(f"DoF index {k} out of range for DoFs {tuple(dofs)}")
        return k
    if dof not in dofs:
        raise ParameterError(f"unknown DoF {dof!r}; DoFs are {tuple(dofs)}")
    return list(dofs).index(dof)


def _half_peak_to_peak(y: np.ndarray, periodic: bool = False) -> float:
    """Half peak-to-peak of samples ``y``, extremes refined by a parabola through the 3 nearest samples.

    With ``periodic=True`` the samples cover exactly one period (``y[-1]`` repeats ``y[0]``) and the
    neighbours wrap around, so an extreme at the record's ends is refined too.
    """
    y = np.asarray(y, dtype=float)
    if y.size == 0:
        return float("nan")
    if periodic and y.size > 3:
        y = y[:-1]

    def extreme(sign: float) -> float:
        z = sign * y
        k = int(np.argmax(z))
        best = z[k]
        if periodic and z.size >= 3:
            a, b, c = z[k - 1], z[k], z[(k + 1) % z.size]
        elif 0 < k < len(z) - 1:
            a, b, c = z[k - 1], z[k], z[k + 1]
        else:
            return sign * best
        den = a - 2 * b + c
        if den < 0:
            best = b - 0.125 * (a - c) ** 2 / den
        return sign * best

    return 0.5 * (extreme(1.0) - extreme(-1.0))


def _oscillation_frequency(fld: _Field, X0: np.ndarray) -> float:
    """Largest damped frequency (rad/s) of Q(V) and of the Jacobian at X0, for output sampling."""
    w = 0.0
    for A in (fld.Q, fld.jac(X0)):
        lam = np.linalg.eigvals(A)
        if lam.size:
            w = max(w, float(np.max(np.abs(lam.imag))))
    return w


# --------------------------------------------------------------------------- time history
@dataclass
class TimeHistory:
    """A simulated response.

    Attributes
    ----------
    t
        ``(n,)`` times in s.
    X
        ``(n, 2N)`` states ``[x'; x]`` (thesis Eq 3.3 ordering) at the times ``t``.
    V
        Speed in m/s.
    dofs
        DoF names (the displacement of ``dofs[k]`` is column ``N + k``).
    status
        ``"ok"``, or ``"diverged"`` when the run stopped because ``max |X|`` exceeded the blow-up
        bound of :func:`simulate` (the record then ends at that time).
    message
        The integrator's message.
    """

    t: np.ndarray
    X: np.ndarray
    V: float
    dofs: tuple
    status: str = "ok"
    message: str = ""
    aero_states: tuple = ()
    speed_unit: str = "m/s"

    def __post_init__(self):
        self.t = np.asarray(self.t, dtype=float)
        self.X = np.asarray(self.X, dtype=float)
        self.dofs = tuple(self.dofs)
        self.aero_states = tuple(self.aero_states)
        ns = 2 * len(self.dofs) + len(self.aero_states)
        if self.X.ndim != 2 or self.X.shape != (self.t.size, ns):
            raise ShapeError(
                f"X must have shape ({self.t.size}, {ns}) for {self.t.size} times, DoFs {self.dofs} and "
                f"aerodynamic states {self.aero_states}, got {self.X.shape}"
            )

    @property
    def n_dof(self) -> int:
        return len(self.dofs)

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"

    def displacement(self, dof) -> np.ndarray:
        """``(n,)`` displacement of ``dof`` (name or index), in the DoF's unit."""
        return self.X[:, self.n_dof + _dof_index(self.dofs, dof)]

    def velocity(self, dof) -> np.ndarray:
        """``(n,)`` velocity of ``dof`` (name or index), in the DoF's unit per second."""
        return self.X[:, _dof_index(self.dofs, dof)]

    def tail_mask(self, tail: float = 0.15) -> np.ndarray:
        tail = check_finite("tail", tail)
        if not 0 < tail <= 1:
            raise ParameterError(f"parameter 'tail' must be in (0, 1], got {tail:g}")
        t0 = self.t[-1] - tail * (self.t[-1] - self.t[0])
        return self.t >= t0

    def amplitude(self, dof, tail: float = 0.15) -> float:
        """Half peak-to-peak of the displacement of ``dof`` over the last ``tail`` fraction of the record.

        This is the amplitude definition of the reference LCO readings (aerofoil.md §6.1: the last
        15 % of a 100-120 s run).  The extremes are refined by a parabola through the three nearest
        samples, so a few tens of samples per period suffice for 1e-4 relative accuracy.
        """
        return _half_peak_to_peak(self.displacement(dof)[self.tail_mask(tail)])

    def amplitudes(self, tail: float = 0.15) -> dict:
        """``{dof: amplitude}`` for every DoF (see :meth:`amplitude`)."""
        return {d: self.amplitude(d, tail) for d in self.dofs}

    def columns(self) -> list[str]:
        """Column names: ``t``, velocities ``<dof>_dot``, displacements ``<dof>``, aerodynamic states by name."""
        return ["t"] + [f"{d}_dot" for d in self.dofs] + list(self.dofs) + list(self.aero_states)

    def aero_state(self, name) -> np.ndarray:
        """``(n,)`` history of the aerodynamic state ``name``."""
        if name not in self.aero_states:
            raise ParameterError(f"unknown aerodynamic state {name!r}; the model has {list(self.aero_states)}")
        return self.X[:, 2 * self.n_dof + self.aero_states.index(name)]

    def to_dict(self) -> dict:
        """JSON-able ``{"V", "dofs", "status", "t", "<dof>_dot"..., "<dof>"...}`` (lists of floats)."""
        out = {"V": float(self.V), "dofs": list(self.dofs), "status": self.status, "t": self.t.tolist()}
        if self.aero_states:
            out["aero_states"] = list(self.aero_states)
        for j, name in enumerate(self.columns()[1:]):
            out[name] = self.X[:, j].tolist()
        return out

    def to_csv(self, path, meta: dict | None = None) -> Path:
        """Write the record as a plain CSV (the :meth:`columns` header, one row per sample: ``t`` in s,
        velocities in DoF units per s, displacements in DoF units) and ``path.json`` beside it: ``V``
        (m/s), ``status``, ``dofs``, ``columns``, the provenance (:mod:`flutterlab.provenance`) and
        ``meta``.  ``pandas.read_csv`` and ``numpy.loadtxt(..., skiprows=1)`` read the CSV as it is (a NaN
        sample, blank by :func:`flutterlab.serialize.write_csv`, needs ``numpy.genfromtxt``)."""
        from .provenance import stamp
        from .serialize import dumps, write_csv

        path = Path(path)
        write_csv(path, self.columns(), ([float(ti)] + [float(v) for v in row] for ti, row in zip(self.t, self.X)))
        dt = np.diff(self.t)
        uniform = bool(dt.size and np.allclose(dt, dt[0], rtol=1e-9, atol=0.0))
        side = {"kind": "time_history", "csv": path.name, "V": float(self.V), "speed_unit": self.speed_unit,
                "status": self.status, "message": self.message, "dofs": list(self.dofs),
                "aero_states": list(self.aero_states), "columns": self.columns(),
                "n_samples": int(self.t.size), "dt": float(dt[0]) if uniform else None}
        side.update(meta or {})
        path.with_suffix(".json").write_text(dumps(stamp(side), indent=2))
        return path

    @classmethod
    def from_csv(cls, path) -> "TimeHistory":
        """Read a file written by :meth:`to_csv` (V and status from the JSON sidecar when present;
        files of older versions with a leading ``# ... V = ... m/s`` line are read too)."""
        from .serialize import float_from_json

        path = Path(path)
        V, status, speed_unit = float("nan"), "ok", "m/s"
        side = path.with_suffix(".json")
        if side.exists():
            try:
                doc = json.loads(side.read_text())
                V, status = float_from_json(doc.get("V", V)), str(doc.get("status", status))
                speed_unit = str(doc.get("speed_unit", speed_unit))
            except (ValueError, TypeError):
                pass
        with path.open() as fh:
            first = fh.readline()
            unit = speed_unit
            if first.startswith("#"):  # files of older versions: V (and its unit) on a comment line
                if "V =" in first:
                    rest = first.split("V =")[1].split(",")[0].split()
                    V = float(rest[0])
                    unit = " ".join(rest[1:]) or unit
                first = fh.readline()
            header = first.strip().split(",")
            body = fh.read()
        try:
            data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
        except ValueError:  # a blank field: NaN (flutterlab.serialize.csv_value)
            data = np.genfromtxt(io.StringIO(body), delimiter=",", ndmin=2)
        n = sum(1 for h in header[1:] if h.endswith("_dot"))
        dofs = tuple(header[1 + n:1 + 2 * n])
        return cls(data[:, 0], data[:, 1:], V, dofs, status=status, aero_states=tuple(header[1 + 2 * n:]),
                   speed_unit=unit)


# --------------------------------------------------------------------------- simulate
class _Stopped(Exception):
    """Raised inside the right-hand side when the caller cancels a :func:`simulate` run."""

    def __init__(self, t):
        super().__init__(t)
        self.t = float(t)


def simulate(
    system,
    V: float,
    X0,
    t_end: float,
    *,
    dt_out: float | None = None,
    method: str = "DOP853",
    rtol: float = 1e-10,
    atol: float = 1e-12,
    t_start: float = 0.0,
    blowup: float = 1e6,
    samples_per_period: int = 64,
    cancel=None,
) -> TimeHistory:
    """Integrate ``X' = Q(V) X + q_n f_nl(x_n)`` (thesis Eq 3.3) from ``X0`` over ``[t_start, t_end]`` s.

    Parameters
    ----------
    system
        A :class:`flutterlab.models.System`.
    V
        Free-stream speed in m/s.
    X0
        ``(2N,)`` initial state ``[x'; x]`` (e.g. ``alpha0 = 0.15`` rad: ``X0[N + dofs.index("alpha")] = 0.15``).
    t_end
        Final time in s (> ``t_start``).
    dt_out
        Output sampling interval in s.  By default ``2 pi / omega_max / samples_per_period``, with
        ``omega_max`` the largest damped frequency of Q(V) and of the Jacobian at X0 (falls back to
        the integrator's own steps when the system has no oscillatory mode).
    method, rtol, atol
        ``solve_ivp`` method and tolerances (implicit methods get the analytic Jacobian).
    blowup
        The run stops (``status = "diverged"``) once ``max |X|`` exceeds this bound.
    cancel
        ``cancel() -> bool`` (or an Event), asked at every step of the integrator: when it is set the run stops
        and raises :class:`ConvergenceError` (the app's Stop).

    Raises
    ------
    ShapeError
        ``X0`` has the wrong shape.
    ParameterError
        Non-finite inputs, ``t_end <= t_start``, ``dt_out <= 0``, an unknown method.
    ConvergenceError
        The integrator failed (step size too small, non-finite state).
    """
    V = _check_V(V)
    X0 = _check_state(system, X0)
    t_start = check_finite("t_start", t_start)
    t_end = check_finite("t_end", t_end)
    if not t_end > t_start:
        raise ParameterError(f"need t_end > t_start, got t_end={t_end:g}, t_start={t_start:g}")
    rtol, atol = _check_positive("rtol", rtol), _check_positive("atol", atol)
    blowup = _check_positive("blowup", blowup)
    method = _check_method(method)
    fld = _Field(system, V)
    what = "dt_out"
    if dt_out is None:
        w = _oscillation_frequency(fld, X0)
        if w > 0:
            dt_out = 2 * math.pi / w / max(8, int(samples_per_period))
            what = (f"the default output step ({samples_per_period} samples per period of the fastest oscillation "
                    f"of Q(V) and of the Jacobian at X0, {w / (2 * math.pi):.3g} Hz)")
    if dt_out is not None:
        dt_out = _check_positive("dt_out", dt_out)
        from . import limits

        # the output array is allocated before the integration: its size is bounded first
        limits.check("simulation_samples", (t_end - t_start) / dt_out,
                     f"output samples over {t_end - t_start:g} s at {what} = {dt_out:.3g} s")
        n_out = int(math.floor((t_end - t_start) / dt_out + 1e-9)) + 1
        t_eval = t_start + dt_out * np.arange(n_out)
        if t_eval[-1] < t_end - 1e-12 * max(1.0, abs(t_end)):
            t_eval = np.append(t_eval, t_end)
        t_eval[-1] = min(t_eval[-1], t_end)
    else:
        t_eval = None

    def blow(t, X):
        return blowup - np.max(np.abs(X))

    blow.terminal = True
    if is_cancelled(cancel):
        raise ConvergenceError(f"time integration at V = {V:g} m/s cancelled before it started")
    rhs = fld.f
    if cancel is not None:  # asked at every evaluation of the right-hand side (an event cannot: it is a step function)
        def rhs(t, X):
            if is_cancelled(cancel):
                raise _Stopped(t)
            return fld.f(t, X)
    kw = {"jac": fld.jac_t} if method in ("Radau", "BDF", "LSODA") else {}
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            sol = solve_ivp(rhs, (t_start, t_end), X0, method=method, t_eval=t_eval, rtol=rtol, atol=atol,
                            events=blow, **kw)
    except _Stopped as stop:
        raise ConvergenceError(f"time integration at V = {V:g} m/s cancelled at t = {stop.t:.4g} s") from None
    if sol.status < 0 or not np.all(np.isfinite(sol.y)):
        raise ConvergenceError(f"time integration failed at V = {V:g} m/s ({method}): {sol.message}")
    status = "diverged" if sol.status == 1 else "ok"
    return TimeHistory(sol.t, sol.y.T, V, tuple(system.dofs), status=status, message=str(sol.message),
                       aero_states=tuple(getattr(system, "aero_states", ())), speed_unit=_speed_unit(system))


def _speed_unit(system) -> str:
    try:
        return system.unit_table.speed_symbol
    except Exception:  # noqa: BLE001 - user systems without a units table
        return "m/s"


# --------------------------------------------------------------------------- monodromy and Floquet
def monodromy(system, V: float, X0, period: float, rtol: float = 1e-11, atol: float = 1e-12,
              *, method: str = "DOP853") -> tuple[np.ndarray, np.ndarray]:
    """State after one period and the monodromy matrix (thesis Eq 3.18).

    Integrates ``X' = f(X)`` together with the variational equations ``Phi' = J(X(t)) Phi``,
    ``Phi(0) = I`` over ``[0, period]`` in one ``solve_ivp`` call with ``2N + (2N)^2`` states.

    Returns
    -------
    XT
        ``(2N,)`` state at ``t = period``.
    Phi
        ``(2N, 2N)`` monodromy matrix ``dX(T)/dX0``; on a periodic orbit ``X(T) = X0`` its eigenvalues
        are the Floquet multipliers.

    Raises :class:`ParameterError`/:class:`ShapeError` for bad inputs and :class:`ConvergenceError`
    when the integration fails.
    """
    V = _check_V(V)
    X0 = _check_state(system, X0)
    period = _check_positive("period", period)
    rtol, atol = _check_positive("rtol", rtol), _check_positive("atol", atol)
    method = _check_method(method)
    fld = _Field(system, V)
    return _monodromy(fld, X0, period, rtol, atol, method)


def _monodromy(fld: _Field, X0, period, rtol, atol, method="DOP853"):
    n = fld.n
    Y0 = np.hstack([X0[:, None], np.eye(n)]).ravel()
    kw = {}
    if method in ("Radau", "BDF", "LSODA"):
        def jac_var(t, Y):  # block-diagonal part only (the d(J P)/dX coupling is dropped: a quasi-Newton matrix)
            return _var_jac(fld.jac(Y.reshape(n, n + 1)[:, 0]), n)
        kw["jac"] = jac_var
    with np.errstate(over="ignore", invalid="ignore"):
        sol = solve_ivp(fld.variational, (0.0, period), Y0, method=method, rtol=rtol, atol=atol, **kw)
    if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
        raise ConvergenceError(f"monodromy integration failed at V = {fld.V:g} m/s ({method}): {sol.message}")
    Y = sol.y[:, -1].reshape(n, n + 1)
    return Y[:, 0].copy(), Y[:, 1:].copy()


def _var_jac(J: np.ndarray, n: int) -> np.ndarray:
    """Approximate Jacobian of the combined system ``Y = [X | Phi]`` (row-major): ``J (x) I_(n+1)``.

    The coupling ``d(J(X) Phi)/dX`` is dropped; implicit solvers only need an approximation.
    """
    return np.kron(J, np.eye(n + 1))


def floquet(Phi, f0=None) -> tuple[np.ndarray, int]:
    """Floquet multipliers of a monodromy matrix and the index of the trivial one.

    Parameters
    ----------
    Phi
        ``(n, n)`` monodromy matrix (thesis Eq 3.18).
    f0
        Optional ``(n,)`` vector field at the orbit's start ``f(X0)``: the trivial multiplier is then the
        one whose eigenvector is best aligned with ``f0`` (the phase direction, robust when another
        multiplier is also near 1, e.g. at a fold).  Without it, the multiplier closest to 1.

    Returns
    -------
    multipliers
        ``(n,)`` complex, sorted by decreasing modulus.
    trivial_index
        Index into ``multipliers`` of the trivial multiplier.
    """
    P = np.asarray(Phi, dtype=float)
    if P.ndim != 2 or P.shape[0] != P.shape[1]:
        raise ShapeError(f"Phi must be a square matrix, got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ParameterError("Phi contains non-finite entries")
    lam, vec = np.linalg.eig(P)
    order = np.lexsort((-lam.imag, -np.abs(lam)))
    lam, vec = lam[order], vec[:, order]
    if f0 is not None:
        f = np.asarray(f0, dtype=float).ravel()
        if f.shape != (P.shape[0],):
            raise ShapeError(f"f0 must have shape ({P.shape[0]},), got {f.shape}")
        nf = np.linalg.norm(f)
        if nf > 0 and np.all(np.isfinite(f)):
            cos = np.abs(vec.conj().T @ f) / (np.linalg.norm(vec, axis=0) * nf)
            # the trivial multiplier is real: prefer real candidates, then the best-aligned eigenvector
            real = np.abs(lam.imag) <= 1e-8 * np.maximum(1.0, np.abs(lam))
            cand = np.where(real)[0] if np.any(real) else np.arange(lam.size)
            return lam.astype(complex), int(cand[np.argmax(cos[cand])])
    return lam.astype(complex), int(np.argmin(np.abs(lam - 1.0)))


# --------------------------------------------------------------------------- periodic orbits
@dataclass
class PeriodicOrbit:
    """A periodic orbit (LCO) of the system at speed V, with its Floquet multipliers.

    Attributes
    ----------
    V
        Speed in m/s.
    period
        Period T in s.
    X0
        ``(2N,)`` state on the orbit at ``t = 0``.
    monodromy
        ``(2N, 2N)`` monodromy matrix Phi_T (thesis Eq 3.18) at X0.
    multipliers
        ``(2N,)`` complex Floquet multipliers, sorted by decreasing modulus.
    trivial_index
        Index of the trivial multiplier (phase direction; 1 on an exact orbit).
    converged
        Whether the shooting Newton iteration met its tolerance.
    residual
        Final relative periodicity residual ``||X(T) - X0|| / ||X0||``.
    dofs
        DoF names (for the amplitude helpers).
    cycle
        One period sampled (a :class:`TimeHistory` over ``[0, T]``), when computed.
    iterations
        Newton iterations used.
    """

    V: float
    period: float
    X0: np.ndarray
    monodromy: np.ndarray
    multipliers: np.ndarray
    trivial_index: int
    converged: bool
    residual: float
    dofs: tuple = ()
    cycle: TimeHistory | None = field(default=None, repr=False)
    iterations: int = 0

    @property
    def omega(self) -> float:
        """Angular frequency ``2 pi / T`` in rad/s."""
        return 2.0 * math.pi / self.period

    @property
    def frequency_hz(self) -> float:
        return 1.0 / self.period

    @property
    def nontrivial_multipliers(self) -> np.ndarray:
        """The multipliers without the trivial one (still sorted by decreasing modulus)."""
        return np.delete(np.asarray(self.multipliers), self.trivial_index)

    @property
    def trivial_multiplier(self) -> complex:
        return complex(self.multipliers[self.trivial_index])

    @property
    def mu_max(self) -> float:
        """Largest modulus of the non-trivial Floquet multipliers."""
        rest = self.nontrivial_multipliers
        return float(np.max(np.abs(rest))) if rest.size else 0.0

    @property
    def stable(self) -> bool:
        """True when every non-trivial multiplier lies inside the unit circle (thesis §3.2.4)."""
        return self.mu_max < 1.0

    def amplitude(self, dof) -> float:
        """Half peak-to-peak of the displacement of ``dof`` over one period (needs :attr:`cycle`)."""
        if self.cycle is None:
            raise ParameterError("this PeriodicOrbit has no sampled cycle; call find_periodic_orbit(..., n_samples>0)")
        return _half_peak_to_peak(self.cycle.displacement(dof), periodic=True)

    def amplitudes(self) -> dict:
        return {d: self.amplitude(d) for d in self.dofs} if self.cycle is not None else {}

    def to_dict(self) -> dict:
        """JSON-able summary (multipliers as real/imag lists)."""
        mult = np.asarray(self.multipliers, dtype=complex)
        d = {
            "V": float(self.V),
            "period": float(self.period),
            "omega": float(self.omega),
            "X0": np.asarray(self.X0, dtype=float).tolist(),
            "multipliers_real": mult.real.tolist(),
            "multipliers_imag": mult.imag.tolist(),
            "trivial_index": int(self.trivial_index),
            "mu_max": self.mu_max,
            "stable": bool(self.stable),
            "converged": bool(self.converged),
            "residual": float(self.residual),
            "iterations": int(self.iterations),
            "dofs": list(self.dofs),
        }
        if self.cycle is not None:
            d["amp"] = {k: float(v) for k, v in self.amplitudes().items()}
        return d


def _sample_cycle(fld: _Field, X0, period, n_samples, rtol, atol, dofs) -> TimeHistory:
    t_eval = np.linspace(0.0, period, int(n_samples) + 1)
    sol = solve_ivp(fld.f, (0.0, period), X0, method="DOP853", t_eval=t_eval, rtol=rtol, atol=atol)
    if sol.status != 0:
        raise ConvergenceError(f"sampling the orbit failed at V = {fld.V:g} m/s: {sol.message}")
    return TimeHistory(sol.t, sol.y.T, fld.V, dofs, aero_states=fld.aero_states)


def find_periodic_orbit(
    system,
    V: float,
    X0_guess,
    period_guess: float,
    *,
    tol: float = 1e-10,
    max_iter: int = 30,
    phase: "str | int" = "poincare",
    rtol: float = 1e-11,
    atol: float = 1e-12,
    n_samples: int = 1024,
    min_norm: float = 1e-9,
) -> PeriodicOrbit:
    """Periodic orbit through single shooting: solve ``X(T; X0) - X0 = 0`` for ``(X0, T)``.

    Newton's method on the ``2N + 1`` unknowns ``(X0, T)`` uses the monodromy matrix (thesis
    Eq 3.18)::

        [ Phi - I    f(X(T)) ] [dX0]     [ X(T) - X0 ]
        [   c^T         0    ] [dT ] = - [     g     ]

    with the phase condition ``g = c . (X0 - X_ref) = 0``:

    * ``phase="poincare"`` (default): ``c = f(X0_guess)``, ``X_ref = X0_guess`` (the orbit starts on
      the hyperplane through the guess normal to the flow there);
    * ``phase=k`` (int): anchor, component ``k`` of X0 stays at its guessed value (``c = e_k``).

    Converged when the relative residual ``||X(T) - X0|| / ||X0||`` is below ``tol``.  The period step is
    limited to 20 % of T per iteration.  Stable and unstable orbits are found alike; the returned
    multipliers tell which.  ``n_samples > 0`` also samples one period for amplitudes.

    Raises
    ------
    ConvergenceError
        No convergence within ``max_iter`` (message names the speed), or the iteration collapsed onto
        the equilibrium (``||X0|| < min_norm``).
    """
    V = _check_V(V)
    X = _check_state(system, X0_guess, "X0_guess")
    T = _check_positive("period_guess", period_guess)
    tol = _check_positive("tol", tol)
    if int(max_iter) != max_iter or max_iter < 1:
        raise ParameterError(f"parameter 'max_iter' must be an integer >= 1, got {max_iter!r}")
    fld = _Field(system, V)
    n = fld.n
    if np.linalg.norm(X) < min_norm:
        raise ParameterError(f"X0_guess is (numerically) the equilibrium at V = {V:g} m/s; give a point on the orbit")
    if isinstance(phase, str):
        if phase != "poincare":
            raise ParameterError(f"parameter 'phase' must be 'poincare' or a state index, got {phase!r}")
        c = fld.f(0.0, X)
        if not np.linalg.norm(c) > 0:
            raise ParameterError(f"the vector field vanishes at X0_guess (V = {V:g} m/s): an equilibrium, not an orbit")
        c = c / np.linalg.norm(c)
    else:
        k = int(phase)
        if not 0 <= k < n:
            raise ParameterError(f"phase anchor index {k} out of range 0..{n - 1}")
        c = np.zeros(n)
        c[k] = 1.0
    X_ref = X.copy()

    residual = math.inf
    XT, Phi = None, None
    it = 0
    converged = False
    for it in range(1, int(max_iter) + 1):
        XT, Phi = _monodromy(fld, X, T, rtol, atol)
        r = XT - X
        scale = max(np.linalg.norm(X), min_norm)
        residual = float(np.linalg.norm(r) / scale)
        if residual < tol:
            converged = True
            break
        fT = fld.f(0.0, XT)
        A = np.zeros((n + 1, n + 1))
        A[:n, :n] = Phi - np.eye(n)
        A[:n, n] = fT
        A[n, :n] = c
        rhs = -np.concatenate([r, [c @ (X - X_ref)]])
        try:
            d = np.linalg.solve(A, rhs)
        except np.linalg.LinAlgError:
            d = np.linalg.lstsq(A, rhs, rcond=None)[0]
        dX, dT = d[:n], float(d[n])
        lim = 0.2 * T
        if abs(dT) > lim:
            s = lim / abs(dT)
            dX, dT = dX * s, dT * s
        X = X + dX
        T = T + dT
        if not np.all(np.isfinite(X)) or not T > 0:
            raise ConvergenceError(f"shooting diverged at V = {V:g} m/s (period {T:g} s)")
        if np.linalg.norm(X) < min_norm:
            raise ConvergenceError(f"shooting collapsed onto the equilibrium at V = {V:g} m/s")
        if np.linalg.norm(dX) <= 1e-3 * tol * scale and abs(dT) <= 1e-3 * tol * T:
            # the update stalled at the integration noise floor: accept if the residual is close
            XT, Phi = _monodromy(fld, X, T, rtol, atol)
            residual = float(np.linalg.norm(XT - X) / max(np.linalg.norm(X), min_norm))
            converged = residual < 100 * tol
            break
    if not converged:
        raise ConvergenceError(
            f"shooting did not converge at V = {V:g} m/s after {it} iterations "
            f"(relative residual {residual:.3g}, tol {tol:g}, period {T:.6g} s)"
        )
    mult, triv = floquet(Phi, fld.f(0.0, X))
    cycle = _sample_cycle(fld, X, T, n_samples, rtol, atol, tuple(system.dofs)) if n_samples else None
    return PeriodicOrbit(V, float(T), X.copy(), Phi, mult, triv, converged, residual, tuple(system.dofs), cycle, it)


# --------------------------------------------------------------------------- settle on a stable LCO
def _upward_crossings(t: np.ndarray, y: np.ndarray, level: float) -> np.ndarray:
    """Times of upward crossings of ``level`` (linear interpolation)."""
    z = y - level
    k = np.where((z[:-1] < 0) & (z[1:] >= 0))[0]
    if k.size == 0:
        return np.empty(0)
    return t[k] - z[k] * (t[k + 1] - t[k]) / (z[k + 1] - z[k])


def settle_to_lco(
    system,
    V: float,
    X0,
    *,
    n_periods_transient: int = 60,
    n_periods_chunk: int = 20,
    max_periods: int = 3000,
    settle_tol: float = 2e-3,
    decay_tol: float = 1e-6,
    decay_rel: float = 1e-3,
    dof=None,
    tol: float = 1e-10,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    blowup: float = 1e3,
    refine: bool = True,
    progress=None,
    cancel=None,
) -> PeriodicOrbit:
    """Integrate from ``X0`` until the response settles on a stable LCO, then refine it by shooting.

    The response is integrated for ``n_periods_transient`` periods (period estimated from the largest
    damped frequency of Q(V) and of the Jacobian at X0), then chunk by chunk (``n_periods_chunk``
    periods) until the amplitude of the monitored displacement (``dof``, default the first nonlinear
    DoF) changes by less than ``settle_tol`` (relative) between chunks.  The period is then estimated
    from the upward crossings of the chunk's mean level, and the state at the last crossing and that
    period start :func:`find_periodic_orbit` (Poincaré phase condition).

    ``refine=False`` skips the shooting and returns the settled cycle as it is (``converged = False``,
    NaN multipliers; amplitudes still available).  ``progress(fraction, message)`` (the
    :mod:`flutterlab.progress` convention), when given, is called after every chunk with the part of
    ``max_periods`` integrated and the simulated time (s) and amplitude; ``cancel() -> bool`` (or a
    ``threading.Event``), asked after every chunk, stops the settling (raises :class:`ConvergenceError`).

    Raises
    ------
    ConvergenceError
        The response decays to the equilibrium (amplitude below ``decay_tol`` in the DoF's unit, or
        below ``decay_rel`` times the largest amplitude seen so far), diverges (``max |X| > blowup``),
        does not settle within ``max_periods`` periods, or the shooting refinement fails.  Messages name V.
    """
    V = _check_V(V)
    X0 = _check_state(system, X0)
    for name, val in (("n_periods_transient", n_periods_transient), ("n_periods_chunk", n_periods_chunk),
                      ("max_periods", max_periods)):
        if int(val) != val or val < 1:
            raise ParameterError(f"parameter {name!r} must be an integer >= 1, got {val!r}")
    settle_tol = _check_positive("settle_tol", settle_tol)
    decay_tol = _check_positive("decay_tol", decay_tol)
    decay_rel = _check_positive("decay_rel", decay_rel)
    fld = _Field(system, V)
    dofs = tuple(system.dofs)
    if dof is None:
        k_dof = (int(fld.idx[0]) - system.n_dof) if fld.m else int(np.argmax(np.abs(X0[system.n_dof:])))
    else:
        k_dof = _dof_index(dofs, dof)
    w = _oscillation_frequency(fld, X0)
    if not w > 0:
        raise ConvergenceError(f"no oscillatory mode at V = {V:g} m/s: cannot settle on an LCO")
    T_est = 2 * math.pi / w
    spp = 64
    t = 0.0
    X = X0
    periods_done = 0
    last_amp = None
    amp_seen = 0.0
    n_chunk = int(n_periods_transient)
    while True:
        hist = simulate(system, V, X, t + n_chunk * T_est, t_start=t, dt_out=T_est / spp, rtol=rtol, atol=atol,
                        blowup=blowup)
        if hist.diverged:
            raise ConvergenceError(f"the response diverges at V = {V:g} m/s (max |X| > {blowup:g} at t = {hist.t[-1]:.4g} s)")
        periods_done += n_chunk
        y = hist.displacement(k_dof)
        half = hist.t >= hist.t[0] + 0.5 * (hist.t[-1] - hist.t[0])
        amp = _half_peak_to_peak(y[half])
        amp_seen = max(amp_seen, _half_peak_to_peak(y))
        if amp < decay_tol or amp < decay_rel * amp_seen:
            raise ConvergenceError(
                f"the response decays to the equilibrium at V = {V:g} m/s (amplitude of {dofs[k_dof]!r} {amp:.3g} "
                f"after {hist.t[-1]:.4g} s); start from a larger X0 or a higher V"
            )
        level = float(np.mean(y[half]))
        tc = _upward_crossings(hist.t[half], y[half], level)
        if tc.size >= 3:
            T_est = float(np.mean(np.diff(tc)))
        t, X = float(hist.t[-1]), hist.X[-1].copy()
        if progress is not None:
            progress(min(periods_done / max_periods, 1.0),
                     f"settling at V = {V:g} m/s: t = {t:.4g} s, amplitude of {dofs[k_dof]} {amp:.4g}")
        if is_cancelled(cancel):
            raise ConvergenceError(f"settling at V = {V:g} m/s cancelled at t = {t:.4g} s")
        if last_amp is not None and abs(amp - last_amp) <= settle_tol * amp and tc.size >= 3:
            break
        if periods_done >= max_periods:
            trend = "shrinking" if last_amp is not None and amp < last_amp else "changing"
            raise ConvergenceError(
                f"the response did not settle on an LCO at V = {V:g} m/s within {periods_done} periods "
                f"(amplitude of {dofs[k_dof]!r} still {trend}: {amp:.4g})"
            )
        last_amp = amp
        n_chunk = int(n_periods_chunk)
    # start the shooting at the last upward crossing of the mean level
    y = hist.displacement(k_dof)
    k = np.where((y[:-1] - level < 0) & (y[1:] - level >= 0))[0]
    Xg = hist.X[k[-1] + 1].copy() if k.size else hist.X[-1].copy()
    if not refine:
        PhiT = np.full((fld.n, fld.n), np.nan)
        cycle = simulate(system, V, Xg, T_est, dt_out=T_est / 256, rtol=rtol, atol=atol)
        return PeriodicOrbit(V, T_est, Xg, PhiT, np.full(fld.n, np.nan + 0j), 0, False, float("nan"), dofs, cycle, 0)
    try:
        return find_periodic_orbit(system, V, Xg, T_est, tol=tol, rtol=min(rtol, 1e-11), atol=atol)
    except ConvergenceError as exc:
        raise ConvergenceError(f"settled response at V = {V:g} m/s but shooting failed: {exc}") from exc
