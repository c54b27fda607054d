"""The general aeroelastic system and its first-order form.

Second-order form (thesis Eqs 3.1-3.2, aerofoil.md §3)::

    (M - A(V)) x'' + (D - B(V)) x' + (K - C(V)) x + E f_nl(x_n) = 0

with ``A(V) = sum_k A_k V^k`` (likewise B, C), V the free-stream speed in m/s.
First-order form (thesis Eqs 3.3-3.4 with the corrected lower block, aerofoil.md
§3.4)::

    X = [x'; x],   X' = Q(V) X + q_n f_nl(x_n)
    Q   = [[(M-A)^-1 (B-D), (M-A)^-1 (C-K)], [I, 0]]
    q_n = [-(M-A)^-1 E; 0]

A system may also be given directly in first-order form as polynomial
coefficients ``Q(V) = sum_k Q_k V^k`` and a constant ``q_n`` (the TOML
``[first_order]`` table).  Nonlinear forces act on the displacements of the
*nonlinear DoFs* ``x_n`` (the DoFs named by the nonlinearities, in order of first
appearance); ``q_n`` has one column per nonlinear DoF.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from ..errors import ParameterError, ShapeError, check_finite
from .nonlinearity import Nonlinearity


def _as_coeffs(name: str, mats, n: int) -> tuple[np.ndarray, ...]:
    """Validate a list of (n, n) coefficient matrices of powers of V."""
    if mats is None:
        return (np.zeros((n, n)),)
    arr = [np.asarray(m, dtype=float) for m in (mats if isinstance(mats, (list, tuple)) else [mats])]
    if len(arr) == 0:
        return (np.zeros((n, n)),)
    out = []
    for k, m in enumerate(arr):
        if m.shape != (n, n):
            raise ShapeError(f"{name}[{k}] must have shape ({n}, {n}), got {m.shape}")
        if not np.all(np.isfinite(m)):
            raise ParameterError(f"{name}[{k}] contains non-finite entries")
        out.append(m)
    return tuple(out)


def _polyval(coeffs: Sequence[np.ndarray], V: float) -> np.ndarray:
    out = np.array(coeffs[-1], dtype=float, copy=True)
    for c in reversed(coeffs[:-1]):
        out = out * V + c
    return out


def _polyder(coeffs: Sequence[np.ndarray]) -> tuple[np.ndarray, ...]:
    if len(coeffs) <= 1:
        return (np.zeros_like(coeffs[0]),)
    return tuple(k * c for k, c in enumerate(coeffs) if k >= 1)


@dataclass(frozen=True)
class SecondOrder:
    """Structural and aerodynamic matrices of the second-order form (SI units).

    ``A``, ``B``, ``C`` are tuples of coefficient matrices of powers of V
    (``A[k]`` multiplies ``V**k``); ``E`` (N x m) places each nonlinear force.
    """

    M: np.ndarray
    D: np.ndarray
    K: np.ndarray
    A: tuple[np.ndarray, ...]
    B: tuple[np.ndarray, ...]
    C: tuple[np.ndarray, ...]
    E: np.ndarray

    def matrices(self, V: float) -> dict[str, np.ndarray]:
        return {
            "M": self.M,
            "D": self.D,
            "K": self.K,
            "A": _polyval(self.A, V),
            "B": _polyval(self.B, V),
            "C": _polyval(self.C, V),
        }


@dataclass(frozen=True)
class System:
    """A linear aeroelastic system with structural nonlinearities.

    Build one with :meth:`from_second_order` or :meth:`from_first_order`, or take a
    preset from :func:`flutterlab.models.get_model`.

    Attributes
    ----------
    name, dofs
        Model name and the second-order DoF names (state ``X = [x'; x]``).
    Q_coeffs
        Coefficients of ``Q(V) = sum_k Q_k V^k`` (each ``(2N, 2N)``), or None when Q
        is not polynomial in V (a V-dependent ``A``); then ``second_order`` is used.
    q_n_const
        ``(2N, m)`` nonlinear-force input matrix when constant in V.
    nonlinearities
        Tuple of :class:`Nonlinearity`.
    parameters
        Named scalar parameters of the model (physical ones for presets and all
        nonlinear coefficients), overridable with :meth:`with_parameters`.
    aero_states
        Names of the aerodynamic (lag) states appended to the state after the
        structural displacements: ``X = [x'; x; w]``, ``n_state = 2N + len(aero_states)``.
    Q_terms, q_n_terms
        ``Q(V) = sum_k V**k Q_k`` over integer powers k (negative ones included) as a
        tuple of ``(k, Q_k)`` pairs (likewise ``q_n``); set by :meth:`from_terms`.
        ``Q_coeffs`` is also set when every power is >= 0.
    speed_range
        ``(v_min, v_max)``: the model's own speed range (model files), the default of
        the linear analysis and the continuation; None for the 0-100 default.
    units
        ``{dof or aero state: unit}`` plus the reserved keys of
        :mod:`flutterlab.models.units` (``system``, ``speed``, ``time``, ...).
    """

    name: str
    dofs: tuple[str, ...]
    Q_coeffs: tuple[np.ndarray, ...] | None
    q_n_const: np.ndarray | None
    nonlinearities: tuple[Nonlinearity, ...] = ()
    second_order: SecondOrder | None = None
    description: str = ""
    physical: dict = field(default_factory=dict)
    rebuild: Callable[..., "System"] | None = field(default=None, repr=False, compare=False)
    units: dict = field(default_factory=dict)
    aero_states: tuple[str, ...] = ()
    Q_terms: tuple | None = field(default=None, repr=False)
    q_n_terms: tuple | None = field(default=None, repr=False)
    speed_range: tuple | None = None
    metadata: dict = field(default_factory=dict, repr=False, compare=False)

    # ------------------------------------------------------------------ build
    @classmethod
    def from_second_order(
        cls,
        name: str,
        dofs: Sequence[str],
        M,
        D,
        K,
        A=None,
        B=None,
        C=None,
        nonlinearities: Sequence[Nonlinearity] = (),
        E=None,
        description: str = "",
        physical: dict | None = None,
        rebuild=None,
        check_symmetry: bool = True,
        units: dict | None = None,
    ) -> "System":
        """System from ``M, D, K`` and coefficient lists ``A, B, C`` of powers of V.

        ``E`` (N x m) maps nonlinear forces to equations; by default each nonlinear
        force acts on its own DoF's equation (unit column).  ``M`` and ``K`` must be
        symmetric (structural matrices); ``M - A`` must be invertible.
        """
        dofs = tuple(str(d) for d in dofs)
        n = len(dofs)
        if n == 0:
            raise ShapeError("a system needs at least one DoF")
        if len(set(dofs)) != n:
            raise ParameterError(f"DoF names must be unique, got {dofs}")
        mats = {}
        for key, val in (("M", M), ("D", D), ("K", K)):
            a = np.asarray(val, dtype=float)
            if a.shape != (n, n):
                raise ShapeError(f"{key} must have shape ({n}, {n}) for DoFs {dofs}, got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"{key} contains non-finite entries")
            mats[key] = a
        if check_symmetry:
            for key in ("M", "K"):
                a = mats[key]
                if not np.allclose(a, a.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(a).max())):
                    raise ParameterError(f"{key} must be symmetric")
        Ac, Bc, Cc = _as_coeffs("A", A, n), _as_coeffs("B", B, n), _as_coeffs("C", C, n)
        nl = tuple(nonlinearities)
        nl_dofs = _nonlinear_dofs(dofs, nl)
        m = len(nl_dofs)
        if E is None:
            E = np.zeros((n, m))
            for j, d in enumerate(nl_dofs):
                E[dofs.index(d), j] = 1.0
        E = np.asarray(E, dtype=float).reshape(n, m) if m else np.zeros((n, 0))
        so = SecondOrder(mats["M"], mats["D"], mats["K"], Ac, Bc, Cc, E)
        if len(Ac) == 1:
            Minv = _inv_checked(mats["M"] - Ac[0], "M - A")
            deg = max(len(Bc), len(Cc))
            Qc = []
            for k in range(deg):
                Bk = Bc[k] if k < len(Bc) else np.zeros((n, n))
                Ck = Cc[k] if k < len(Cc) else np.zeros((n, n))
                top = np.hstack([Minv @ (Bk - (mats["D"] if k == 0 else 0.0)), Minv @ (Ck - (mats["K"] if k == 0 else 0.0))])
                bottom = np.hstack([np.eye(n), np.zeros((n, n))]) if k == 0 else np.zeros((n, 2 * n))
                Qc.append(np.vstack([top, bottom]))
            qn = np.vstack([-Minv @ E, np.zeros((n, m))])
            return cls(name, dofs, tuple(Qc), qn, nl, so, description, dict(physical or {}), rebuild, dict(units or {}))
        return cls(name, dofs, None, None, nl, so, description, dict(physical or {}), rebuild, dict(units or {}))

    @classmethod
    def from_first_order(
        cls,
        name: str,
        dofs: Sequence[str],
        Q,
        q_n,
        nonlinearities: Sequence[Nonlinearity] = (),
        description: str = "",
        units: dict | None = None,
    ) -> "System":
        """System from ``Q(V) = sum_k Q[k] V^k`` and ``q_n`` ((2N,) or (2N, m))."""
        dofs = tuple(str(d) for d in dofs)
        n = len(dofs)
        if n == 0:
            raise ShapeError("a system needs at least one DoF")
        Qc = _as_coeffs("Q", Q, 2 * n)
        nl = tuple(nonlinearities)
        m = len(_nonlinear_dofs(dofs, nl))
        qn = np.asarray(q_n, dtype=float)
        if qn.ndim == 1:
            qn = qn[:, None]
        if qn.shape[0] != 2 * n:
            raise ShapeError(f"q_n must have {2 * n} rows (2 x {n} DoFs), got shape {qn.shape}")
        if m and qn.shape[1] != m:
            raise ShapeError(f"q_n must have one column per nonlinear DoF ({m}), got shape {qn.shape}")
        if not np.all(np.isfinite(qn)):
            raise ParameterError("q_n contains non-finite entries")
        if m == 0:
            qn = np.zeros((2 * n, 0))
        return cls(name, dofs, Qc, qn, nl, None, description, {}, None, dict(units or {}))

    @classmethod
    def from_terms(
        cls,
        name: str,
        dofs: Sequence[str],
        Q_terms: dict,
        q_n_terms: dict,
        nonlinearities: Sequence[Nonlinearity] = (),
        *,
        aero_states: Sequence[str] = (),
        description: str = "",
        units: dict | None = None,
        physical: dict | None = None,
        rebuild=None,
        speed_range=None,
        metadata: dict | None = None,
    ) -> "System":
        """System from ``Q(V) = sum_k V**k Q_terms[k]`` over integer powers k (negative allowed)
        and ``q_n(V) = sum_k V**k q_n_terms[k]``; state ``X = [x'; x; w]`` with the named
        aerodynamic states ``w`` after the displacements.

        With only non-negative powers the polynomial fast path (``Q_coeffs``) is used too;
        a constant ``q_n`` becomes ``q_n_const``.  Units of V are the model's speed unit.
        """
        dofs = tuple(str(d) for d in dofs)
        aero = tuple(str(a) for a in aero_states)
        n = len(dofs)
        if n == 0:
            raise ShapeError("a system needs at least one DoF")
        names = dofs + aero
        if len(set(names)) != len(names):
            raise ParameterError(f"DoF and aerodynamic-state names must be unique, got {names}")
        ns = 2 * n + len(aero)
        nl = tuple(nonlinearities)
        m = len(_nonlinear_dofs(dofs, nl))
        Qt = _check_terms("Q", Q_terms, (ns, ns))
        qt = _check_terms("q_n", q_n_terms, (ns, m)) if m else {0: np.zeros((ns, 0))}
        if not qt:
            qt = {0: np.zeros((ns, m))}
        Qc = None
        if min(Qt) >= 0:
            Qc = tuple(Qt.get(k, np.zeros((ns, ns))) for k in range(max(Qt) + 1))
        qconst = qt[0] if set(qt) == {0} else None
        return cls(name, dofs, Qc, qconst, nl, None, description, dict(physical or {}), rebuild, dict(units or {}),
                   aero, tuple(sorted(Qt.items())), tuple(sorted(qt.items())),
                   None if speed_range is None else (float(speed_range[0]), float(speed_range[1])),
                   dict(metadata or {}))

    # ------------------------------------------------------------- properties
    @property
    def n_dof(self) -> int:
        return len(self.dofs)

    @property
    def n_state(self) -> int:
        """State size ``2N + n_aero`` (``X = [x'; x; w]``)."""
        return 2 * len(self.dofs) + len(self.aero_states)

    @property
    def n_aero(self) -> int:
        return len(self.aero_states)

    @property
    def state_labels(self) -> tuple[str, ...]:
        """Names of the state components: ``<dof>_dot``..., ``<dof>``..., aero states."""
        return tuple(f"{d}_dot" for d in self.dofs) + tuple(self.dofs) + tuple(self.aero_states)

    @property
    def unit_table(self):
        """The model's :class:`~flutterlab.models.units.Units` (SI unless the model file says otherwise)."""
        from .units import Units

        return Units.from_mapping(self.units)

    @property
    def nonlinear_dofs(self) -> tuple[str, ...]:
        return _nonlinear_dofs(self.dofs, self.nonlinearities)

    @property
    def n_nonlinear(self) -> int:
        return len(self.nonlinear_dofs)

    @property
    def nl_state_index(self) -> np.ndarray:
        """Indices in X of the nonlinear DoFs' displacements (the 'v' rows of Eq 3.11)."""
        return np.array([self.n_dof + self.dofs.index(d) for d in self.nonlinear_dofs], dtype=int)

    @property
    def parameters(self) -> dict[str, float]:
        """All named parameters: physical ones (presets) and nonlinear coefficients."""
        p = dict(self.physical)
        for nl in self.nonlinearities:
            p.update(nl.parameters)
        return p

    @property
    def nonlinear_parameters(self) -> dict[str, float]:
        p = {}
        for nl in self.nonlinearities:
            p.update(nl.parameters)
        return p

    @property
    def polynomial_degree(self) -> int | None:
        """Largest polynomial degree of the nonlinearities, None if any is not a polynomial."""
        degs = [nl.degree for nl in self.nonlinearities]
        if not degs:
            return 1
        if any(d is None for d in degs):
            return None
        return max(degs)

    # ---------------------------------------------------------------- matrices
    def Q(self, V: float) -> np.ndarray:
        """First-order system matrix Q(V), shape (2N, 2N), V in m/s (thesis Eq 3.4)."""
        if self.Q_coeffs is not None:
            return _polyval(self.Q_coeffs, V)
        if self.Q_terms is not None:
            return _laurent(self.Q_terms, V, "Q")
        return self._Q_general(V)[0]

    def Q_many(self, Vs) -> np.ndarray:
        """Q(V) at every speed of ``Vs`` (m/s), shape (len(Vs), 2N, 2N): for polynomial coefficients Horner's rule on
        all speeds at once, the same products and sums as :meth:`Q` at each speed (equal bit for bit); otherwise
        :meth:`Q` speed by speed."""
        Vs = np.asarray(Vs, dtype=float).ravel()
        if self.Q_coeffs is None:
            return np.array([self.Q(float(V)) for V in Vs])
        out = _polyval(self.Q_coeffs, Vs[:, None, None])  # (a constant Q: one matrix for every speed)
        return np.array(np.broadcast_to(out, (Vs.size,) + out.shape[-2:]))

    def dQ_dV(self, V: float) -> np.ndarray:
        """Derivative dQ/dV, shape (2N, 2N), in 1/m."""
        if self.Q_coeffs is not None:
            return _polyval(_polyder(self.Q_coeffs), V)
        if self.Q_terms is not None:
            return _laurent(self.Q_terms, V, "Q", derivative=True)
        h = 1e-6 * max(1.0, abs(V))
        return (self._Q_general(V + h)[0] - self._Q_general(V - h)[0]) / (2 * h)

    def q_n(self, V: float = 0.0) -> np.ndarray:
        """Nonlinear input matrix q_n(V), shape (2N, m) (thesis Eq 3.4)."""
        if self.q_n_const is not None:
            return self.q_n_const
        if self.q_n_terms is not None:
            return _laurent(self.q_n_terms, V, "q_n")
        return self._Q_general(V)[1]

    def dq_n_dV(self, V: float = 0.0) -> np.ndarray:
        if self.q_n_const is not None:
            return np.zeros_like(self.q_n_const)
        if self.q_n_terms is not None:
            return _laurent(self.q_n_terms, V, "q_n", derivative=True)
        h = 1e-6 * max(1.0, abs(V))
        return (self._Q_general(V + h)[1] - self._Q_general(V - h)[1]) / (2 * h)

    def _Q_general(self, V):
        so = self.second_order
        n = self.n_dof
        mats = so.matrices(V)
        Minv = _inv_checked(so.M - mats["A"], "M - A(V)")
        Q = np.block([[Minv @ (mats["B"] - so.D), Minv @ (mats["C"] - so.K)], [np.eye(n), np.zeros((n, n))]])
        qn = np.vstack([-Minv @ so.E, np.zeros((n, so.E.shape[1]))])
        return Q, qn

    # ------------------------------------------------------------ nonlinearity
    def f_nl(self, xn: np.ndarray) -> np.ndarray:
        """Nonlinear forces at nonlinear-DoF displacements ``xn`` of shape (m, ...)."""
        xn = np.asarray(xn, dtype=float)
        if self._single_nonlinearity:
            return self.nonlinearities[0].force(xn)
        out = np.zeros_like(xn)
        nd = self.nonlinear_dofs
        for nl in self.nonlinearities:
            idx = [nd.index(d) for d in nl.dofs]
            out[idx] += nl.force(xn[idx])
        return out

    def f_and_df_nl(self, xn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(f_nl(xn), df_nl(xn))`` in one call (the AFT needs both at the same samples)."""
        if self._single_nonlinearity:
            return self.nonlinearities[0].force_and_jacobian(np.asarray(xn, dtype=float))
        return self.f_nl(xn), self.df_nl(xn)

    @functools.cached_property
    def _single_nonlinearity(self) -> bool:
        """One nonlinearity acting on every nonlinear DoF, in order (its force needs no scatter)."""
        nls = self.nonlinearities
        return len(nls) == 1 and tuple(nls[0].dofs) == tuple(self.nonlinear_dofs)

    def df_nl(self, xn: np.ndarray) -> np.ndarray:
        """Jacobian d f_nl / d x_n, shape (m, m, ...)."""
        xn = np.asarray(xn, dtype=float)
        if self._single_nonlinearity:
            return self.nonlinearities[0].jacobian(xn)
        m = xn.shape[0]
        out = np.zeros((m, m) + xn.shape[1:])
        nd = self.nonlinear_dofs
        for nl in self.nonlinearities:
            idx = [nd.index(d) for d in nl.dofs]
            out[np.ix_(idx, idx)] += nl.jacobian(xn[idx])
        return out

    # ---------------------------------------------------------- time domain
    def rhs(self, t: float, X: np.ndarray, V: float) -> np.ndarray:
        """State derivative ``X' = Q(V) X + q_n f_nl(x_n)`` (thesis Eq 3.3), X of shape (2N,) or (2N, k)."""
        X = np.asarray(X, dtype=float)
        out = self.Q(V) @ X
        if self.n_nonlinear:
            out = out + self.q_n(V) @ self.f_nl(X[self.nl_state_index])
        return out

    def jacobian(self, X: np.ndarray, V: float) -> np.ndarray:
        """State Jacobian ``Q(V) + q_n df/dx_n E_v``, shape (2N, 2N)."""
        J = np.array(self.Q(V), copy=True)
        if self.n_nonlinear:
            dfx = self.df_nl(np.asarray(X, dtype=float)[self.nl_state_index])
            J[:, self.nl_state_index] += self.q_n(V) @ dfx
        return J

    # ---------------------------------------------------------- parameters
    def with_parameters(self, **values: float) -> "System":
        """A copy with named parameters replaced (nonlinear coefficients such as
        ``Ka2``, ``Ka3``, ``Ka5``, ``Knl``, ``delta``; physical ones for presets).

        Raises :class:`ParameterError` for an unknown name or a non-finite value.
        """
        if not values:
            return self
        for key, val in values.items():
            check_finite(key, val)
        known = self.parameters
        unknown = [k for k in values if k not in known]
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {', '.join(map(repr, unknown))} for model {self.name!r}; "
                f"known: {', '.join(sorted(known))}"
            )
        phys = {k: v for k, v in values.items() if k in self.physical}
        if phys:
            if self.rebuild is None:
                raise ParameterError(f"model {self.name!r} cannot change physical parameters {sorted(phys)}")
            nl_now = self.nonlinear_parameters
            args = {**self.physical, **phys}
            new = self.rebuild(**args)
            keep = {k: v for k, v in nl_now.items() if k in new.parameters}
            keep.update({k: v for k, v in values.items() if k not in self.physical})
            return new.with_parameters(**keep) if keep else new
        nls = []
        for nl in self.nonlinearities:
            mine = {k: float(v) for k, v in values.items() if k in nl.parameters}
            nls.append(nl.with_parameters(**mine) if mine else nl)
        return replace(self, nonlinearities=tuple(nls))

    def with_nonlinearities(self, nonlinearities: Sequence[Nonlinearity]) -> "System":
        """A copy with other nonlinearities acting on the same nonlinear DoFs."""
        nl = tuple(nonlinearities)
        if _nonlinear_dofs(self.dofs, nl) != self.nonlinear_dofs:
            raise ParameterError(
                f"new nonlinearities act on {_nonlinear_dofs(self.dofs, nl)}, the model's q_n on {self.nonlinear_dofs}"
            )
        return replace(self, nonlinearities=nl)

    def describe(self) -> str:
        lines = [f"model {self.name}: DoFs {', '.join(self.dofs)}"]
        if self.description:
            lines.append(self.description)
        for nl in self.nonlinearities:
            lines.append("  " + nl.describe())
        return "\n".join(lines)


def _check_terms(name: str, terms: dict, shape: tuple) -> dict:
    """Validate ``{power: matrix}`` (integer powers, finite matrices of ``shape``); zero terms dropped."""
    out = {}
    for k, mat in dict(terms).items():
        if isinstance(k, bool) or int(k) != k:
            raise ParameterError(f"{name}: powers of V must be integers, got {k!r}")
        a = np.asarray(mat, dtype=float)
        if a.ndim == 1 and len(shape) == 2 and shape[1] == 1:
            a = a[:, None]
        if a.shape != shape:
            raise ShapeError(f"{name} term V^{int(k)} must have shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ParameterError(f"{name} term V^{int(k)} contains non-finite entries")
        if int(k) in out:
            a = a + out[int(k)]
        out[int(k)] = a
    return {k: v for k, v in out.items() if np.any(v) or k == 0}


def _laurent(terms, V: float, name: str, derivative: bool = False) -> np.ndarray:
    """``sum_k V**k T_k`` (or its V-derivative) over ``terms`` = ((k, T_k), ...)."""
    V = float(V)
    if V == 0.0 and any(k < 0 for k, _ in terms):
        raise ParameterError(f"{name}(V) has negative powers of the speed: V = 0 is outside the model's range")
    out = None
    for k, T in terms:
        if derivative:
            if k == 0:
                continue
            c = k * V ** (k - 1)
        else:
            c = V ** k
        out = c * T if out is None else out + c * T
    if out is None:
        out = np.zeros_like(terms[0][1])
    return out


def _nonlinear_dofs(dofs: Sequence[str], nonlinearities: Sequence[Nonlinearity]) -> tuple[str, ...]:
    out: list[str] = []
    for nl in nonlinearities:
        for d in nl.dofs:
            if d not in dofs:
                raise ParameterError(f"nonlinearity acts on unknown DoF {d!r}; DoFs are {tuple(dofs)}")
            if d not in out:
                out.append(d)
    return tuple(out)


def _inv_checked(a: np.ndarray, name: str) -> np.ndarray:
    cond = np.linalg.cond(a)
    if not np.isfinite(cond) or cond > 1e14:
        raise ParameterError(f"{name} is singular (condition number {cond:.3g}); check the mass matrix")
    return np.linalg.inv(a)
