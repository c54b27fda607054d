"""Tabulated aerodynamics: generalised aerodynamic forces Q(ik) at reduced frequencies -> state space.

A reduced-order (modal) model brings structural ``M, D, K`` (N x N) and the generalised aerodynamic
force (GAF) matrices ``Q(i k_j)`` (complex N x N) at reduced frequencies ``k_j = omega b / V``
(``b`` the reference length, typically the reference semi-chord), as a doublet-lattice code writes
them.  The aerodynamic forces of harmonic motion are ``f = q Q(ik) x`` with ``q = rho V^2 / 2``.

Rational-function approximation in the Laplace variable ``p = s b / V`` (``p = ik`` on the axis):

* Roger (1977), with chosen reduced lag roots ``gamma_l > 0``::

      Q(p) ~ A0 + A1 p + A2 p^2 + sum_l A_(l+3) p / (p + gamma_l)

  (one least-squares problem shared by all entries; N x N aerodynamic states per lag).
* Karpel's minimum-state method (Karpel 1982, J. Aircraft 19:221; Tiffany & Adams 1988, NASA TP-2776)::

      Q(p) ~ A0 + A1 p + A2 p^2 + Dm (p I - R)^-1 Em p,      R = -diag(gamma)

  with ``Dm`` (N x n_lag) and ``Em`` (n_lag x N) found by alternating least squares (the
  polynomial part projected out exactly at every step); only ``n_lag`` aerodynamic states.

The fit error is reported per matrix entry (:attr:`RFA.error`: the largest error over the tabulated
frequencies divided by the entry's largest magnitude, with a floor of 1e-3 of the largest
entry of all so that near-zero entries do not dominate).

State space (the second-order form with aerodynamic states of :mod:`flutterlab.models.modelfile`,
V in m/s, t in s)::

    (M - q b^2/V^2 A2) x'' + (D - q b/V A1) x' + (K - q A0) x - q sum_l A_l w_l = 0    (Roger)
    w_l' = -(V/b) gamma_l w_l + x'
    ... - q Dm w = 0,   w' = (V/b) R w + Em x'                                       (minimum state)

so every matrix is a monomial in V (``q b^2/V^2`` is constant) and Q(V) is a polynomial in V.

Classical p-k flutter (:func:`pk_flutter`, Hassig 1971 in the "complex Q" form): at each speed
and for each tracked structural mode, the eigenvalue ``s`` of ``M s^2 + D s + K - q Q(ik)`` is
iterated to ``k = Im(s) b / V``, with Q interpolated in k (cubic spline of every entry); the
damping ``Re(s)`` crosses zero at flutter, where the p-k condition is exact.  This is an
independent cross-check of the state-space flutter speed on the same tables.

``[tabulated]`` table of a model file (keys)::

    M, D, K              N x N matrices, or (all three) in the NPZ file of `structure`
    structure = "s.npz"  optional NPZ with arrays M, D, K
    gaf = "gaf.npz"      NPZ with k (n_k,) and Q (n_k, N, N) complex (or Q_real and Q_imag)
    gaf_csv = [...]      or one CSV per frequency: N rows of 2N numbers [Re Q | Im Q] ...
    Q_real, Q_imag       or the tables inline, (n_k, N, N) nested lists (a self-contained file) ...
    reduced_frequencies = [...]   ... at these k (with gaf_csv or inline tables)
    reference_length = 0.9144     b in m (the k = omega b / V of the tables)
    density = 1.225               rho in kg/m^3 (or parameters.density; --set density=...)
    method = "minimum_state"      or "roger"
    lags = [0.1, 0.3, 0.6, 1.0]   reduced lag roots gamma (> 0)
    iterations = 500              minimum-state alternating iterations (at most)
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ModelFileError, ParameterError

__all__ = ["TabulatedGAF", "RFA", "roger_fit", "minimum_state_fit", "pk_flutter", "PKResult", "read_gaf",
           "rfa_terms", "build_tabulated"]

#: largest number of tabulated frequencies and of modes accepted from a file
MAX_FREQUENCIES = 200
MAX_MODES = 1000


@dataclass(frozen=True)
class TabulatedGAF:
    """GAF matrices ``Q`` (n_k, N, N) complex at reduced frequencies ``k`` (n_k,), ``b`` in m."""

    k: np.ndarray
    Q: np.ndarray
    reference_length: float

    def __post_init__(self):
        k = np.asarray(self.k, dtype=float)
        Q = np.asarray(self.Q, dtype=complex)
        if k.ndim != 1 or k.size < 2:
            raise ParameterError(f"need at least 2 reduced frequencies, got shape {k.shape}")
        if Q.ndim != 3 or Q.shape[0] != k.size or Q.shape[1] != Q.shape[2]:
            raise ParameterError(f"GAF tables must have shape (n_k, N, N) = ({k.size}, N, N), got {Q.shape}")
        if not (np.all(np.isfinite(k)) and np.all(np.isfinite(Q))):
            raise ParameterError("GAF tables contain non-finite values")
        if np.any(k < 0) or np.any(np.diff(k) <= 0):
            raise ParameterError("reduced frequencies must be >= 0 and strictly increasing")
        if not (math.isfinite(self.reference_length) and self.reference_length > 0):
            raise ParameterError(f"reference_length must be > 0, got {self.reference_length!r}")
        object.__setattr__(self, "k", k)
        object.__setattr__(self, "Q", Q)

    @property
    def n_modes(self) -> int:
        return self.Q.shape[1]

    def interpolate(self, k: float) -> np.ndarray:
        """``Q(ik)`` by a cubic spline of every entry in k (natural ends; linear beyond the table)."""
        from scipy.interpolate import CubicSpline

        if not hasattr(self, "_spline"):
            object.__setattr__(self, "_spline", CubicSpline(self.k, self.Q, axis=0, bc_type="natural"))
        k = float(k)
        if k < self.k[0] or k > self.k[-1]:  # linear extrapolation from the end slope
            k0 = self.k[0] if k < self.k[0] else self.k[-1]
            return self._spline(k0) + (k - k0) * self._spline(k0, 1)
        return self._spline(k)


@dataclass(frozen=True)
class RFA:
    """A rational-function approximation of tabulated GAFs.

    ``method`` is ``"roger"`` or ``"minimum_state"``; ``A`` (3, N, N) the polynomial part
    ``A0 + A1 p + A2 p^2``; ``lags`` the reduced lag roots; Roger: ``lag_matrices`` (n_lag, N, N);
    minimum state: ``Dm`` (N, n_lag), ``Em`` (n_lag, N).  ``error`` (N, N) the relative fit error
    per entry, ``abs_error`` (N, N) the absolute one (module docstring).
    """

    method: str
    A: np.ndarray
    lags: np.ndarray
    lag_matrices: np.ndarray | None
    Dm: np.ndarray | None
    Em: np.ndarray | None
    error: np.ndarray
    abs_error: np.ndarray

    @property
    def n_aero(self) -> int:
        n = self.A.shape[1]
        return len(self.lags) * n if self.method == "roger" else len(self.lags)

    def evaluate(self, k) -> np.ndarray:
        """``Q_RFA(ik)`` at reduced frequencies ``k`` (array), shape (n_k, N, N)."""
        k = np.atleast_1d(np.asarray(k, dtype=float))
        p = 1j * k
        out = self.A[0][None] + p[:, None, None] * self.A[1][None] + (p ** 2)[:, None, None] * self.A[2][None]
        if self.method == "roger":
            for g, Al in zip(self.lags, self.lag_matrices):
                out = out + (p / (p + g))[:, None, None] * Al[None]
        else:
            G = p[:, None] / (p[:, None] + self.lags[None, :])  # (n_k, n_lag)
            out = out + np.einsum("il,kl,lj->kij", self.Dm, G, self.Em)
        return out

    def summary(self) -> dict:
        """Fit report: method, lags, worst / median relative entry error and where the worst is."""
        i, j = np.unravel_index(int(np.argmax(self.error)), self.error.shape)
        return {"method": self.method, "lags": self.lags.tolist(), "n_aero_states": self.n_aero,
                "max_rel_error": float(self.error.max()), "median_rel_error": float(np.median(self.error)),
                "worst_entry": [int(i), int(j)]}


def _poly_design(k):
    """Real design rows [Re; Im] of A0 + A1 ik + A2 (ik)^2, shape (2 n_k, 3)."""
    z = np.zeros_like(k)
    re = np.stack([np.ones_like(k), z, -k ** 2], axis=1)
    im = np.stack([z, k, z], axis=1)
    return np.vstack([re, im])


def _lag_design(k, lags):
    p = 1j * k[:, None]
    g = p / (p + np.asarray(lags)[None, :])  # (n_k, n_lag)
    return np.vstack([g.real, g.imag])


def _errors(gaf: TabulatedGAF, fit: np.ndarray):
    absmax = np.max(np.abs(gaf.Q), axis=0)
    floor = 1e-3 * float(absmax.max())
    abs_err = np.max(np.abs(fit - gaf.Q), axis=0)
    return abs_err / np.maximum(absmax, floor), abs_err


def _check_lags(lags):
    lags = np.asarray(lags, dtype=float)
    if lags.ndim != 1 or lags.size < 1 or not np.all(np.isfinite(lags)) or np.any(lags <= 0):
        raise ParameterError(f"lags must be a non-empty list of positive reduced lag roots, got {lags!r}")
    if lags.size != np.unique(lags).size:
        raise ParameterError("lags must be distinct")
    return lags


def roger_fit(gaf: TabulatedGAF, lags) -> RFA:
    """Roger's approximation with the given reduced lag roots (least squares over all tabulated k)."""
    lags = _check_lags(lags)
    n = gaf.n_modes
    X = np.hstack([_poly_design(gaf.k), _lag_design(gaf.k, lags)])  # (2 n_k, 3 + n_lag)
    if X.shape[0] < X.shape[1]:
        raise ParameterError(f"{gaf.k.size} frequencies cannot fit {X.shape[1]} real coefficients per entry; "
                             "use fewer lags or more frequencies")
    Y = np.vstack([gaf.Q.real.reshape(gaf.k.size, -1), gaf.Q.imag.reshape(gaf.k.size, -1)])
    coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
    coef = coef.reshape(-1, n, n)
    rfa = RFA("roger", coef[:3], lags, coef[3:], None, None, np.zeros((n, n)), np.zeros((n, n)))
    err, abs_err = _errors(gaf, rfa.evaluate(gaf.k))
    return RFA("roger", coef[:3], lags, coef[3:], None, None, err, abs_err)


def minimum_state_fit(gaf: TabulatedGAF, lags, iterations: int = 500, seed: int = 0, tol: float = 1e-9,
                      weights=None) -> RFA:
    """Karpel's minimum-state approximation (module docstring) by alternating least squares.

    Each half step solves for ``Em`` given ``Dm`` (then ``Dm`` given ``Em``) with the per-entry
    polynomial part projected out exactly.  ``weights`` (N x N) weight each entry's error (Karpel's
    weighted formulation; ``"relative"`` divides each entry by its own size, None is uniform);
    :func:`build_tabulated` uses ``1 / sqrt(K_ii K_jj)``, the aerodynamic force relative to the
    modal stiffness, so that the entries that move the low modes are fitted best; the iteration stops when the total squared error stalls
    (relative change < ``tol``) or after ``iterations``.  Starts from the dominant directions of a
    Roger fit with the same lags; ``seed`` only breaks ties in a degenerate start.
    """
    lags = _check_lags(lags)
    it = int(iterations)
    if it < 1:
        raise ParameterError(f"iterations must be >= 1, got {iterations!r}")
    nk, n = gaf.k.size, gaf.n_modes
    nl = lags.size
    P = _poly_design(gaf.k)
    if 2 * nk < 3 + nl:
        raise ParameterError(f"{nk} frequencies are too few for {nl} lags")
    Pi = np.eye(2 * nk) - P @ np.linalg.pinv(P)  # projector onto the complement of the polynomial part
    p = 1j * gaf.k
    G = p[:, None] / (p[:, None] + lags[None, :])  # (nk, nl)
    Qr = np.concatenate([gaf.Q.real, gaf.Q.imag], axis=0)  # (2nk, n, n)
    Qp = np.einsum("ab,bij->aij", Pi, Qr)  # projected data
    # start: Roger fit with the same lags, each lag matrix's dominant column space
    rog = roger_fit(gaf, lags)
    rng = np.random.default_rng(seed)
    Dm = np.stack([np.linalg.svd(Al)[0][:, 0] * np.linalg.svd(Al)[1][0] for Al in rog.lag_matrices], axis=1)
    Dm = Dm + 1e-8 * np.abs(Dm).max() * rng.standard_normal(Dm.shape)
    Gr = np.concatenate([G.real, G.imag], axis=0)  # (2nk, nl)
    PG = Pi @ Gr
    GtG = PG.T @ PG  # (nl, nl)
    T = np.einsum("al,aic->lic", PG, Qp)  # (nl, n, n)
    if weights is None:  # uniform: the absolute error, dominated by the large (low-mode) entries
        w2 = np.ones((n, n))
    elif isinstance(weights, str) and weights == "relative":  # each entry relative to its own size
        absmax = np.max(np.abs(gaf.Q), axis=0)
        w2 = 1.0 / np.maximum(absmax, 1e-3 * absmax.max()) ** 2
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != (n, n) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ParameterError(f"weights must be 'relative', None or a non-negative ({n}, {n}) array")
        w2 = w ** 2
    ridge = 1e-13 * np.trace(GtG)
    eye = np.eye(nl)

    def objective(Dm, Em):
        r = Qp - np.einsum("al,il,lc->aic", PG, Dm, Em)
        return float(np.sum(w2[None] * r * r))

    last = np.inf
    for _ in range(it):
        # Em given Dm, column by column (normal equations: GtG o Dm^T diag(w_c^2) Dm)
        A = np.einsum("lm,ic,il,im->clm", GtG, w2, Dm, Dm) + ridge * eye
        B = np.einsum("ic,il,lic->cl", w2, Dm, T)
        Em = np.linalg.solve(A, B[..., None])[..., 0].T  # (nl, n)
        # Dm given Em, row by row
        A = np.einsum("lm,ic,lc,mc->ilm", GtG, w2, Em, Em) + ridge * eye
        B = np.einsum("ic,lc,lic->il", w2, Em, T)
        Dm = np.linalg.solve(A, B[..., None])[..., 0]  # (n, nl)
        s = np.sqrt(np.linalg.norm(Em, axis=1) / np.maximum(np.linalg.norm(Dm, axis=0), 1e-300))
        Dm, Em = Dm * s[None, :], Em / s[:, None]
        tot = objective(Dm, Em)
        if abs(last - tot) <= tol * max(tot, 1e-300):
            break
        last = tot
    lagpart = np.einsum("il,kl,lj->kij", Dm, G, Em)
    R = np.concatenate([(gaf.Q - lagpart).real, (gaf.Q - lagpart).imag], axis=0).reshape(2 * nk, -1)
    A, *_ = np.linalg.lstsq(P, R, rcond=None)
    A = A.reshape(3, n, n)
    rfa = RFA("minimum_state", A, lags, None, Dm, Em, np.zeros((n, n)), np.zeros((n, n)))
    err, abs_err = _errors(gaf, rfa.evaluate(gaf.k))
    return RFA("minimum_state", A, lags, None, Dm, Em, err, abs_err)


def rfa_terms(rfa: RFA, b: float, rho: float, dofs) -> tuple[dict, tuple[str, ...]]:
    """Second-order speed terms (``{key: {power: matrix}}``) of the RFA state space, and the names
    of its aerodynamic states (module docstring)."""
    n = rfa.A.shape[1]
    h = 0.5 * rho
    so = {"A": {0: h * b * b * rfa.A[2]}, "B": {1: h * b * rfa.A[1]}, "C": {2: h * rfa.A[0]}}
    if rfa.method == "roger":
        nl = len(rfa.lags)
        names = tuple(f"w{l + 1}_{d}" for l in range(nl) for d in dofs)
        so["aero_force"] = {2: -h * np.hstack(list(rfa.lag_matrices))}
        so["aero_lag"] = {1: -np.kron(np.diag(rfa.lags), np.eye(n)) / b}
        so["aero_velocity"] = {0: np.tile(np.eye(n), (nl, 1))}
    else:
        names = tuple(f"w{l + 1}" for l in range(len(rfa.lags)))
        so["aero_force"] = {2: -h * rfa.Dm}
        so["aero_lag"] = {1: -np.diag(rfa.lags) / b}
        so["aero_velocity"] = {0: rfa.Em}
    return so, names


# ----------------------------------------------------------------------------- p-k
@dataclass(frozen=True)
class PKResult:
    """p-k flutter analysis: damping ``g = Re(s)`` (1/s) and frequency ``omega`` (rad/s) of each
    tracked mode at the speeds ``V`` (m/s), and the refined flutter onsets (dicts V, omega, k, mode)."""

    V: np.ndarray
    damping: np.ndarray
    omega: np.ndarray
    flutter: list


def _pk_modes(M, D, K, gaf, V, rho, targets, iters=30, ktol=1e-10):
    """p-k eigenvalues at V for each target eigenvalue (k-iteration per mode)."""
    b = gaf.reference_length
    q = 0.5 * rho * V * V
    n = M.shape[0]
    Mi = np.linalg.inv(M)
    out = []
    for s0 in targets:
        s_prev = s0
        k = abs(s0.imag) * b / V if V > 0 else 0.0
        for _ in range(iters):
            Qk = gaf.interpolate(k)
            Z = np.zeros((n, n))
            A = np.block([[Z, np.eye(n)], [-Mi @ (K - q * Qk), -Mi @ D]])
            lam = np.linalg.eigvals(A)
            s = lam[np.argmin(np.abs(lam - s_prev))]
            k_new = abs(s.imag) * b / V
            if abs(k_new - k) < ktol * max(1.0, k):
                k = k_new
                break
            k, s_prev = k_new, s
        out.append(s)
    return np.array(out)


def pk_flutter(M, D, K, gaf: TabulatedGAF, rho: float, v_min: float, v_max: float, n_speeds: int = 40,
               n_modes: int = 10, tol: float = 1e-6) -> PKResult:
    """Classical p-k flutter on the tables (module docstring): the ``n_modes`` lowest structural modes
    tracked over ``n_speeds`` speeds in ``[v_min, v_max]`` (m/s, v_min > 0), onsets refined by the
    secant/bisection method on the damping to ``tol`` m/s."""
    M, D, K = (np.asarray(a, dtype=float) for a in (M, D, K))
    if not 0 < v_min < v_max:
        raise ParameterError(f"p-k needs 0 < v_min < v_max, got {v_min:g}, {v_max:g}")
    n = M.shape[0]
    if gaf.n_modes != n:
        raise ParameterError(f"GAF tables have {gaf.n_modes} modes, the structure {n}")
    Z = np.zeros((n, n))
    lam0 = np.linalg.eigvals(np.block([[Z, np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, D)]]))
    lam0 = lam0[lam0.imag > 0]
    lam0 = lam0[np.argsort(lam0.imag)][: int(n_modes)]
    Vs = np.linspace(v_min, v_max, int(n_speeds))
    S = np.empty((Vs.size, lam0.size), dtype=complex)
    prev = lam0
    for i, V in enumerate(Vs):
        S[i] = _pk_modes(M, D, K, gaf, V, rho, prev)
        prev = S[i]
    flutter = []
    for j in range(lam0.size):
        g = S[:, j].real
        for i in range(Vs.size - 1):
            if g[i] < 0 <= g[i + 1]:
                a, b_ = Vs[i], Vs[i + 1]
                sa, sb = S[i, j], S[i + 1, j]
                ga, gb = sa.real, sb.real
                for _ in range(100):
                    Vc = a - ga * (b_ - a) / (gb - ga)
                    Vc = min(max(Vc, a + 1e-3 * (b_ - a)), b_ - 1e-3 * (b_ - a)) if b_ - a > 10 * tol else 0.5 * (a + b_)
                    sc = _pk_modes(M, D, K, gaf, Vc, rho, [sa + (Vc - a) / (b_ - a) * (sb - sa)])[0]
                    if sc.real < 0:
                        a, sa, ga = Vc, sc, sc.real
                    else:
                        b_, sb, gb = Vc, sc, sc.real
                    if b_ - a < tol or abs(sc.real) < 1e-12:
                        break
                flutter.append({"V": float(Vc), "omega": float(abs(sc.imag)),
                                "k": float(abs(sc.imag) * gaf.reference_length / Vc), "mode": j})
    flutter.sort(key=lambda d: d["V"])
    return PKResult(Vs, S.real, np.abs(S.imag), flutter)


# ----------------------------------------------------------------------------- files
def _resolve(base_dir, name, key, source):
    if not isinstance(name, str) or not name:
        raise ModelFileError(f"{source}: key {key!r} must be a file name")
    p = Path(name)
    if not p.is_absolute():
        if base_dir is None:
            raise ModelFileError(f"{source}: key {key!r}: a relative file needs the model file's folder")
        p = Path(base_dir) / p
    if not p.is_file():
        raise ModelFileError(f"{source}: key {key!r}: file {name!r} not found")
    return p


def _npz(path, key, source):
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise ModelFileError(f"{source}: key {key!r}: cannot read {path.name!r} as NPZ: {exc}") from None


def read_gaf(path=None, *, csv_files=None, reduced_frequencies=None, reference_length: float,
             key: str = "gaf", source: str = "<tables>") -> TabulatedGAF:
    """Tables from an NPZ (``k``, ``Q`` or ``Q_real`` + ``Q_imag``) or from one CSV per frequency
    (N rows of 2N numbers: the real parts then the imaginary parts of a row of Q)."""
    if path is not None:
        z = _npz(Path(path), key, source)
        if "k" not in z or not ("Q" in z or ("Q_real" in z and "Q_imag" in z)):
            raise ModelFileError(f"{source}: key {key!r}: the NPZ needs arrays k and Q (or Q_real and Q_imag)")
        Q = z["Q"] if "Q" in z else z["Q_real"] + 1j * z["Q_imag"]
        k = z["k"]
    else:
        if reduced_frequencies is None or len(csv_files) != len(reduced_frequencies):
            raise ModelFileError(f"{source}: key 'gaf_csv' needs 'reduced_frequencies' of the same length")
        mats = []
        for j, p in enumerate(csv_files):
            try:
                with open(p, newline="") as fh:
                    rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
                a = np.array([[float(x) for x in r] for r in rows], dtype=float)
            except (OSError, ValueError) as exc:
                raise ModelFileError(f"{source}: key 'gaf_csv[{j}]': {Path(p).name!r} is not a numeric CSV: {exc}") from None
            if a.ndim != 2 or a.shape[1] != 2 * a.shape[0]:
                raise ModelFileError(f"{source}: key 'gaf_csv[{j}]': need N rows of 2N numbers, got shape {a.shape}")
            n = a.shape[0]
            if mats and n != mats[0].shape[0]:
                raise ModelFileError(f"{source}: key 'gaf_csv[{j}]': {n} x {n} matrix, the first one is "
                                     f"{mats[0].shape[0]} x {mats[0].shape[0]}")
            mats.append(a[:, :n] + 1j * a[:, n:])
        try:
            Q = np.array(mats)
        except ValueError:
            raise ModelFileError(f"{source}: key 'gaf_csv': the matrices differ in size") from None
        k = np.asarray(reduced_frequencies, dtype=float)
    if np.ndim(Q) != 3 or Q.shape[0] > MAX_FREQUENCIES or Q.shape[1] > MAX_MODES:
        raise ModelFileError(f"{source}: key {key!r}: tables of shape {np.shape(Q)} (at most {MAX_FREQUENCIES} "
                             f"frequencies of {MAX_MODES} modes)")
    try:
        return TabulatedGAF(k, Q, float(reference_length))
    except ParameterError as exc:
        raise ModelFileError(f"{source}: key {key!r}: {exc}") from None


_TAB_KEYS = {"M", "D", "K", "structure", "gaf", "gaf_csv", "reduced_frequencies", "reference_length", "density",
             "method", "lags", "iterations", "Q_real", "Q_imag"}


def load_tables(t: dict, dofs, source: str, base_dir, params: dict):
    """``(M, D, K, gaf, rho)`` of a ``[tabulated]`` table (keys in the module docstring)."""
    from .modelfile import read_matrix, read_number, read_numeric

    unknown = set(t) - _TAB_KEYS
    if unknown:
        raise ModelFileError(f"{source}: unknown key(s) {sorted('tabulated.' + k for k in unknown)}")
    n = len(dofs)
    if "structure" in t:
        z = _npz(_resolve(base_dir, t["structure"], "tabulated.structure", source), "tabulated.structure", source)
        mats = {}
        for key in ("M", "D", "K"):
            if key not in z:
                raise ModelFileError(f"{source}: key 'tabulated.structure': the NPZ has no array {key}")
            mats[key] = read_matrix(np.asarray(z[key], dtype=float).tolist(), f"tabulated.structure:{key}", (n, n), source)
    else:
        mats = {}
        for key in ("M", "D", "K"):
            if key not in t:
                raise ModelFileError(f"{source}: key 'tabulated.{key}' is missing")
            mats[key] = read_matrix(t, f"tabulated.{key}", (n, n), source)
    if "reference_length" not in t:
        raise ModelFileError(f"{source}: key 'tabulated.reference_length' is missing (b of k = omega b / V)")
    b = read_number(t["reference_length"], "tabulated.reference_length", source)
    if "density" in params:
        rho = params["density"]
    elif "density" in t:
        rho = read_number(t["density"], "tabulated.density", source)
    else:
        raise ModelFileError(f"{source}: key 'tabulated.density' (or parameters.density) is missing")
    if not rho > 0 or not b > 0:
        raise ModelFileError(f"{source}: tabulated.density and tabulated.reference_length must be > 0")
    given = [k for k in ("gaf", "gaf_csv", "Q_real") if k in t]
    if len(given) != 1:
        raise ModelFileError(f"{source}: give exactly one of 'tabulated.gaf' (NPZ), 'tabulated.gaf_csv' or the "
                             "inline tables 'tabulated.Q_real' + 'tabulated.Q_imag'")
    if "Q_real" in t:  # inline tables (a self-contained file, e.g. for an upload)
        if "Q_imag" not in t or "reduced_frequencies" not in t:
            raise ModelFileError(f"{source}: inline tables need 'tabulated.Q_real', 'tabulated.Q_imag' and "
                                 "'tabulated.reduced_frequencies'")
        kf = read_numeric(t["reduced_frequencies"], "tabulated.reduced_frequencies", source, max_depth=1)
        shape = (kf.size, n, n)
        Qr = read_matrix(t, "tabulated.Q_real", shape, source)
        Qi = read_matrix(t, "tabulated.Q_imag", shape, source)
        try:
            gaf = TabulatedGAF(kf, Qr + 1j * Qi, b)
        except ParameterError as exc:
            raise ModelFileError(f"{source}: [tabulated]: {exc}") from None
    elif "gaf" in t:
        gaf = read_gaf(_resolve(base_dir, t["gaf"], "tabulated.gaf", source), reference_length=b,
                       key="tabulated.gaf", source=source)
    else:
        files = t["gaf_csv"]
        if not isinstance(files, list) or not files:
            raise ModelFileError(f"{source}: key 'tabulated.gaf_csv' must be a list of CSV file names")
        paths = [_resolve(base_dir, f, f"tabulated.gaf_csv[{j}]", source) for j, f in enumerate(files)]
        kf = read_numeric(t.get("reduced_frequencies"), "tabulated.reduced_frequencies", source, max_depth=1) \
            if "reduced_frequencies" in t else None
        gaf = read_gaf(csv_files=paths, reduced_frequencies=kf, reference_length=b, key="tabulated.gaf_csv",
                       source=source)
    if gaf.n_modes != n:
        raise ModelFileError(f"{source}: GAF tables have {gaf.n_modes} modes but 'dofs' names {n}")
    return mats, gaf, rho


def build_tabulated(t: dict, dofs, source: str, base_dir, params: dict):
    """Second-order speed terms, aerodynamic-state names and ``{"rfa", "gaf", "structure", "density"}``
    of a ``[tabulated]`` table (the RFA fit and the tables it came from, kept in ``System.metadata``)."""
    from .modelfile import read_numeric

    mats, gaf, rho = load_tables(t, dofs, source, base_dir, params)
    method = t.get("method", "minimum_state")
    if method not in ("roger", "minimum_state"):
        raise ModelFileError(f"{source}: key 'tabulated.method' must be 'roger' or 'minimum_state', got {method!r}")
    if "lags" not in t:
        raise ModelFileError(f"{source}: key 'tabulated.lags' is missing (reduced lag roots, e.g. [0.1, 0.3, 0.6, 1.0])")
    lags = read_numeric(t["lags"], "tabulated.lags", source, max_depth=1)
    if lags.ndim != 1 or lags.size > 32:
        raise ModelFileError(f"{source}: key 'tabulated.lags' must be a list of at most 32 numbers")
    iters = t.get("iterations", 500)
    if isinstance(iters, bool) or not isinstance(iters, int) or not 1 <= iters <= 10000:
        raise ModelFileError(f"{source}: key 'tabulated.iterations' must be an integer in [1, 10000]")
    try:
        if method == "roger":
            rfa = roger_fit(gaf, lags)
        else:
            kd = np.abs(np.diag(mats["K"]))
            kd = np.maximum(kd, 1e-12 * max(kd.max(), 1e-300))
            rfa = minimum_state_fit(gaf, lags, iterations=iters, weights=1.0 / np.sqrt(np.outer(kd, kd)))
    except ParameterError as exc:
        raise ModelFileError(f"{source}: [tabulated]: {exc}") from None
    so, names = rfa_terms(rfa, gaf.reference_length, rho, dofs)
    so.update({"M": {0: mats["M"]}, "D": {0: mats["D"]}, "K": {0: mats["K"]}})
    return so, names, {"rfa": rfa, "gaf": gaf, "structure": mats, "density": rho}
