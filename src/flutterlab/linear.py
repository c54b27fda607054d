"""Linear stability of the aeroelastic system: eigenvalues of Q(V), root loci, flutter and divergence.

The linearised system about the equilibrium ``X = 0`` is ``X' = Q(V) X`` (thesis Eq 3.3 without
the nonlinear term).  With ``X = phi exp(psi t)`` this is the eigenproblem
``[Q(V) - I psi] phi = 0`` (thesis Eq 3.5), whose eigenvalues come in conjugate pairs
``psi = -zeta omega +- i omega sqrt(1 - zeta^2)`` (thesis Eq 3.6): ``omega = |psi|`` is the
undamped natural frequency (rad/s) and ``zeta = -Re(psi) / |psi|`` the damping ratio.

* **Flutter** (a Hopf point of the nonlinear system): a complex pair crosses ``Re psi = 0``.
  Crossings *into* ``Re psi > 0`` with increasing speed V are onsets (``direction = +1``);
  crossings back are restabilisations (``direction = -1``).
* **Divergence**: a real eigenvalue crosses zero.

Structural zero eigenvalues (for instance ``K_alpha = 0`` in a freeplay model, where the pitch
stiffness of Q vanishes for every V, or the lag state of the Wagner model at V = 0) sit at
``|psi| ~ 1e-14`` with a random sign.  They are never flutter and never divergence: any
eigenvalue with ``|psi| < zero_tol * max(1, ||Q(V)||_2)`` is treated as a structural zero
(aerofoil.md §3.5).

The speed range is scanned at a step ``dv`` (modes tracked by continuity), then every sign change
of a tracked eigenvalue's real part is refined with Brent's method to ``tol`` (m/s).

Units: V in m/s, eigenvalues in 1/s (rad/s for the imaginary part), ``dRe/dV`` in 1/m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy.optimize import brentq, linear_sum_assignment

from .errors import NoHopfError, ParameterError, check_finite

__all__ = [
    "Crossing",
    "RootLocus",
    "LinearAnalysis",
    "eigenvalues",
    "root_locus",
    "linear_analysis",
    "ZERO_TOL",
]

#: relative tolerance below which an eigenvalue is a structural zero: ``|psi| < ZERO_TOL * max(1, ||Q||_2)``
ZERO_TOL = 1e-9


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Crossing:
    """One flutter (Hopf) or divergence point of the linearised system.

    Attributes
    ----------
    kind
        ``"flutter"`` (a complex pair crosses Re = 0) or ``"divergence"`` (a real eigenvalue
        crosses zero).
    V
        Speed of the crossing in m/s, refined by Brent's method on the real part of the
        crossing eigenvalue (to the ``tol`` of :func:`linear_analysis`, 1e-8 m/s by default).
    omega
        Imaginary part of the crossing eigenvalue in rad/s (> 0 for flutter; 0 for divergence).
    eigenvalue
        The eigenvalue of Q(V) at the crossing (``Re ~ 0``), the member with ``Im >= 0``.
    eigenvector
        ``(2N,)`` complex right eigenvector of Q(V) for ``eigenvalue`` (state order
        ``X = [x'; x]``).  Normalisation: the displacement entry of the first nonlinear DoF
        (``system.nl_state_index[0]``) is exactly ``1 + 0j``; if the system has no nonlinear DoF,
        or that entry is negligible (< 1e-8 of the largest displacement entry), the largest
        displacement entry is set to 1 instead.  Then ``Re(a * eigenvector * exp(i omega t))`` is
        the linear flutter mode with amplitude ``a`` in that DoF and zero phase at t = 0.
    direction
        +1 if the eigenvalue crosses into ``Re > 0`` with increasing V (an onset), -1 if back
        into ``Re < 0`` (restabilisation).
    dRe_dV
        Transversality ``d Re(psi) / dV`` at the crossing in 1/m, from first-order eigenvalue
        perturbation ``dpsi/dV = (w^H Q'(V) v) / (w^H v)`` with left/right eigenvectors w, v.
    """

    kind: str
    V: float
    omega: float
    eigenvalue: complex
    eigenvector: np.ndarray
    direction: int
    dRe_dV: float

    @property
    def frequency_hz(self) -> float:
        """Crossing frequency ``omega / (2 pi)`` in Hz."""
        return self.omega / (2.0 * math.pi)

    def to_dict(self) -> dict:
        d = {"V": float(self.V), "direction": int(self.direction)}
        if self.kind == "flutter":
            d["omega"] = float(self.omega)
        return d


@dataclass(frozen=True)
class RootLocus:
    """Eigenvalues of Q(V) over a speed grid, columns tracked continuously by mode.

    Attributes
    ----------
    V
        ``(n,)`` speeds in m/s.
    eigenvalues
        ``(n, 2N)`` complex eigenvalues (1/s); column ``j`` follows one eigenvalue along V
        (matched by continuity with a linear predictor and an optimal assignment).
    frequency_hz
        ``(n, 2N)`` damped frequency ``|Im psi| / (2 pi)`` in Hz.
    damping_ratio
        ``(n, 2N)`` ``zeta = -Re psi / |psi|`` (thesis Eq 3.6); 0 for a structural zero
        eigenvalue (``|psi|`` below the structural-zero tolerance).
    """

    V: np.ndarray
    eigenvalues: np.ndarray
    frequency_hz: np.ndarray = field(init=False)
    damping_ratio: np.ndarray = field(init=False)
    zero_mask: np.ndarray | None = None

    def __post_init__(self):
        lam = np.asarray(self.eigenvalues, dtype=complex)
        object.__setattr__(self, "V", np.asarray(self.V, dtype=float))
        object.__setattr__(self, "eigenvalues", lam)
        mag = np.abs(lam)
        zero = self.zero_mask if self.zero_mask is not None else (mag == 0.0)
        object.__setattr__(self, "zero_mask", np.asarray(zero, dtype=bool))
        with np.errstate(invalid="ignore", divide="ignore"):
            zeta = np.where(zero, 0.0, -lam.real / np.where(mag > 0, mag, 1.0))
        object.__setattr__(self, "frequency_hz", np.abs(lam.imag) / (2.0 * math.pi))
        object.__setattr__(self, "damping_ratio", zeta)

    @property
    def natural_frequency_hz(self) -> np.ndarray:
        """``(n, 2N)`` undamped natural frequency ``|psi| / (2 pi)`` in Hz (thesis Eq 3.6)."""
        return np.abs(self.eigenvalues) / (2.0 * math.pi)

    def to_dict(self) -> dict:
        return {
            "V": self.V.tolist(),
            "real": self.eigenvalues.real.tolist(),
            "imag": self.eigenvalues.imag.tolist(),
        }


@dataclass(frozen=True)
class LinearAnalysis:
    """Flutter and divergence points of a system over a speed range, with the root locus."""

    flutter: list
    divergence: list
    locus: RootLocus

    @property
    def onsets(self) -> list:
        """Flutter onsets only (``direction == +1``), by increasing V."""
        return [c for c in self.flutter if c.direction > 0]

    def first_flutter(self) -> Crossing:
        """The lowest-speed flutter onset; raises :class:`NoHopfError` if there is none."""
        ons = self.onsets
        if not ons:
            v = self.locus.V
            raise NoHopfError(
                f"no flutter onset (complex pair crossing into Re > 0) between {v[0]:g} and {v[-1]:g} m/s"
            )
        return min(ons, key=lambda c: c.V)

    def to_dict(self) -> dict:
        """JSON-able summary ``{"flutter": [{"V", "omega", "direction"}], "divergence": [{"V", "direction"}]}``."""
        return {
            "flutter": [c.to_dict() for c in self.flutter],
            "divergence": [c.to_dict() for c in self.divergence],
        }


# --------------------------------------------------------------------------- helpers
def _check_speed(V) -> float:
    return check_finite("V", V)


def _zero_threshold(Q: np.ndarray, zero_tol: float) -> float:
    return zero_tol * max(1.0, float(np.linalg.norm(Q, 2)))


def eigenvalues(system, V) -> np.ndarray:
    """Eigenvalues of Q(V) (thesis Eq 3.5), shape ``(2N,)`` complex, in 1/s.

    Sorted by decreasing real part, then by decreasing imaginary part (a pair appears as
    ``+i omega`` then ``-i omega``).
    """
    V = _check_speed(V)
    lam = np.linalg.eigvals(system.Q(V))
    order = np.lexsort((-lam.imag, -np.round(lam.real, 12)))
    return lam[order]


def _track(prev: np.ndarray, pred: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Reorder ``new`` to match the predicted eigenvalues ``pred`` (optimal assignment)."""
    scale = max(1.0, float(np.max(np.abs(prev))))
    cost = np.abs(pred[:, None] - new[None, :]) / scale
    _, col = linear_sum_assignment(cost)
    return new[col]


def _Q_stack(system, Vs: np.ndarray) -> np.ndarray:
    """Q(V) at every speed of ``Vs``, shape (n, 2N, 2N)."""
    return np.array([system.Q(float(V)) for V in Vs])


def _tracked_eigenvalues(system, Vs: np.ndarray, Qs: np.ndarray | None = None) -> np.ndarray:
    n = len(Vs)
    Qs = _Q_stack(system, Vs) if Qs is None else Qs
    raw = np.linalg.eigvals(Qs)  # one batched call
    out = np.empty((n, system.n_state), dtype=complex)
    for i in range(n):
        lam = raw[i]
        if i == 0:
            out[i] = lam[np.lexsort((-lam.imag, -lam.real))]
            continue
        if i >= 2:
            h0 = Vs[i - 1] - Vs[i - 2]
            h1 = Vs[i] - Vs[i - 1]
            pred = out[i - 1] + (out[i - 1] - out[i - 2]) * (h1 / h0)
        else:
            pred = out[i - 1]
        out[i] = _track(out[i - 1], pred, lam)
    return out


def _zero_mask(system, Vs, lam, zero_tol, Qs: np.ndarray | None = None) -> np.ndarray:
    Qs = _Q_stack(system, Vs) if Qs is None else Qs
    thr = zero_tol * np.maximum(1.0, np.linalg.norm(Qs, 2, axis=(1, 2)))
    return np.abs(lam) < thr[:, None]


def root_locus(system, v_min: float, v_max: float, n: int = 201, *, zero_tol: float = ZERO_TOL) -> RootLocus:
    """Eigenvalues of Q(V) on ``n`` equally spaced speeds in ``[v_min, v_max]`` (m/s), tracked by mode.

    Raises :class:`ParameterError` for non-finite bounds, ``v_min >= v_max`` or ``n < 2``.
    """
    v_min, v_max = check_finite("v_min", v_min), check_finite("v_max", v_max)
    if not v_min < v_max:
        raise ParameterError(f"need v_min < v_max, got v_min={v_min:g}, v_max={v_max:g}")
    if int(n) != n or n < 2:
        raise ParameterError(f"parameter 'n' must be an integer >= 2, got {n!r}")
    Vs = np.linspace(v_min, v_max, int(n))
    Qs = _Q_stack(system, Vs)
    lam = _tracked_eigenvalues(system, Vs, Qs)
    return RootLocus(Vs, lam, _zero_mask(system, Vs, lam, zero_tol, Qs))


def _nearest(lam: np.ndarray, target: complex, upper: bool) -> complex:
    cand = lam[lam.imag > 0] if upper and np.any(lam.imag > 0) else lam
    return complex(cand[np.argmin(np.abs(cand - target))])


def _eig_at(system, V: float, target: complex, upper: bool):
    """Eigenvalue of Q(V) nearest ``target`` with its right and left eigenvectors."""
    Q = system.Q(V)
    w, vl, vr = scipy.linalg.eig(Q, left=True, right=True)
    cand = np.where(w.imag > 0)[0] if upper and np.any(w.imag > 0) else np.arange(len(w))
    k = cand[np.argmin(np.abs(w[cand] - target))]
    return complex(w[k]), vr[:, k], vl[:, k]


def _normalise(system, vec: np.ndarray) -> np.ndarray:
    n = system.n_dof
    disp = vec[n:]
    big = float(np.max(np.abs(disp))) if disp.size else 0.0
    if big == 0.0:
        return vec / vec[np.argmax(np.abs(vec))]
    k = None
    if system.n_nonlinear:
        j = int(system.nl_state_index[0])
        if abs(vec[j]) > 1e-8 * big:
            k = j
    if k is None:
        k = n + int(np.argmax(np.abs(disp)))
    out = vec / vec[k]
    out[k] = 1.0 + 0.0j
    return out


def _refine(system, kind, Va, Vb, la, lb, tol, direction) -> Crossing:
    upper = kind == "flutter"

    def lam_at(V):
        s = (V - Va) / (Vb - Va)
        target = la + s * (lb - la)
        return _nearest(np.linalg.eigvals(system.Q(V)), target, upper)

    fa, fb = la.real, lb.real
    if fa == 0.0:
        Vc = Va
    elif fb == 0.0:
        Vc = Vb
    else:
        # at the bracket ends the target is the scanned eigenvalue itself, so g changes sign
        Vc = brentq(lambda V: lam_at(V).real, Va, Vb, xtol=tol, rtol=4 * np.finfo(float).eps, maxiter=200)
    s = (Vc - Va) / (Vb - Va)
    lam, vr, vl = _eig_at(system, Vc, la + s * (lb - la), upper)
    dQ = system.dQ_dV(Vc)
    dlam = (vl.conj() @ dQ @ vr) / (vl.conj() @ vr)
    if kind == "divergence":
        lam = complex(lam.real, 0.0)
        vr = vr.real.astype(complex) if np.max(np.abs(vr.imag)) < 1e-8 * np.max(np.abs(vr)) else vr
    return Crossing(
        kind=kind,
        V=float(Vc),
        omega=float(lam.imag) if kind == "flutter" else 0.0,
        eigenvalue=lam,
        eigenvector=_normalise(system, np.asarray(vr, dtype=complex)),
        direction=int(direction),
        dRe_dV=float(np.real(dlam)),
    )


def _sign_changes(re: np.ndarray, zero: np.ndarray, max_gap: int = 2):
    """Index pairs (i, j), i < j, between which ``re`` changes sign, skipping structural zeros.

    A run of more than ``max_gap`` structural zeros separates the segments (an eigenvalue
    that is a structural zero over a range is never a crossing).
    """
    out = []
    last = None
    gap = 0
    for k in range(len(re)):
        if zero[k]:
            gap += 1
            if gap > max_gap:
                last = None
            continue
        if last is not None and np.sign(re[k]) != np.sign(re[last]) and re[k] != 0.0:
            out.append((last, k))
        last = k
        gap = 0
    return out


def linear_analysis(
    system,
    v_min: float = 0.0,
    v_max: float = 100.0,
    dv: float = 0.05,
    tol: float = 1e-8,
    *,
    zero_tol: float = ZERO_TOL,
) -> LinearAnalysis:
    """Flutter and divergence speeds of ``system`` in ``[v_min, v_max]`` (m/s).

    Scans Q(V) at steps ``dv`` (m/s; the last step may be shorter), tracks the eigenvalues by
    continuity, and refines every sign change of a tracked eigenvalue's real part with Brent's
    method to ``tol`` m/s.  A complex pair (``Im != 0`` at both ends of the bracket) gives a
    flutter crossing (only the ``+i omega`` member is reported), a real eigenvalue a divergence
    crossing.  Structural zeros (``|psi| < zero_tol * max(1, ||Q||_2)``) are skipped.

    The default ``v_max = 100`` m/s suits the aerofoil models; pass a larger one for faster
    systems (tiltrotor whirl flutter lies near 300 m/s).

    Raises :class:`ParameterError` for non-finite inputs, ``v_min >= v_max`` or ``dv <= 0``.
    """
    v_min, v_max = check_finite("v_min", v_min), check_finite("v_max", v_max)
    dv, tol = check_finite("dv", dv), check_finite("tol", tol)
    if not v_min < v_max:
        raise ParameterError(f"need v_min < v_max, got v_min={v_min:g}, v_max={v_max:g}")
    if not dv > 0:
        raise ParameterError(f"parameter 'dv' must be > 0, got {dv:g}")
    if not tol > 0:
        raise ParameterError(f"parameter 'tol' must be > 0, got {tol:g}")
    n = int(math.ceil((v_max - v_min) / dv - 1e-9)) + 1
    Vs = v_min + dv * np.arange(n)
    Vs[-1] = v_max
    if n >= 2 and Vs[-1] <= Vs[-2]:
        Vs = Vs[:-1]
        Vs[-1] = v_max
    Qs = _Q_stack(system, Vs)
    lam = _tracked_eigenvalues(system, Vs, Qs)
    zero = _zero_mask(system, Vs, lam, zero_tol, Qs)
    locus = RootLocus(Vs, lam, zero)

    flutter: list[Crossing] = []
    divergence: list[Crossing] = []
    for j in range(lam.shape[1]):
        col = lam[:, j]
        for a, b in _sign_changes(col.real, zero[:, j]):
            la, lb = col[a], col[b]
            complex_a, complex_b = la.imag != 0.0, lb.imag != 0.0
            direction = 1 if lb.real > la.real else -1
            if complex_a and complex_b:
                if la.imag < 0 and lb.imag < 0:
                    continue  # the conjugate member: reported through the +i omega one
                if (la.imag > 0) != (lb.imag > 0):
                    continue  # pathological: the column switched members; the other column reports it
                flutter.append(_refine(system, "flutter", Vs[a], Vs[b], la, lb, tol, direction))
            elif not complex_a and not complex_b:
                divergence.append(_refine(system, "divergence", Vs[a], Vs[b], la, lb, tol, direction))
            else:
                # a pair becoming real within the bracket: classify by the end nearer Re = 0
                kind = "flutter" if (complex_a if abs(la.real) < abs(lb.real) else complex_b) else "divergence"
                if kind == "flutter" and (la.imag < 0 or lb.imag < 0):
                    continue
                flutter_or_div = _refine(system, kind, Vs[a], Vs[b], la, lb, tol, direction)
                (flutter if kind == "flutter" else divergence).append(flutter_or_div)
    flutter.sort(key=lambda c: c.V)
    divergence.sort(key=lambda c: c.V)
    return LinearAnalysis(flutter=flutter, divergence=divergence, locus=locus)
