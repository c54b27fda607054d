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

Neutral modes.  An undamped mode (``|Re psi| <= max(neutral_tol |psi|, 100 eps ||Q||)``, e.g. every structural
mode at V = 0 when the structural damping is zero) is *neutral*, neither stable nor unstable.  A
neutral sample never makes a crossing: flutter is reported only where the real part really changes
sign between two non-neutral samples.  Neutral stretches are reported in
:attr:`LinearAnalysis.neutral` and :attr:`LinearAnalysis.message` (a model that is neutrally stable
over the whole range is said to be so).

The speed range is scanned at a step ``dv`` (modes tracked by continuity), then every sign change
of a tracked eigenvalue's real part is refined by the Illinois method (:mod:`flutterlab._roots`) to rounding, at least to ``tol`` (m/s).

Large models (``n_state > LARGE_STATE``) are scanned adaptively instead: eigenvalues at a few speeds
(never a stack of matrices), intervals bisected wherever a mode near the imaginary axis is tracked
ambiguously or its real part could change sign between samples (a quadratic through neighbouring
samples), and every crossing refined by Newton's method on that single eigenvalue (inverse iteration
on one LU factorisation per speed, left and right vectors, ``dRe psi/dV`` from eigenvalue
perturbation).  Cost: a dozen dense eigenvalue solves and a few LU factorisations, memory a few
copies of Q.

Units: V in m/s, eigenvalues in 1/s (rad/s for the imaginary part), ``dRe/dV`` in 1/m.
"""

from __future__ import annotations

import cmath
import math
import os
from dataclasses import dataclass, field

import numpy as np

from ._assignment import min_cost_assignment
from ._pure_python import PURE_PYTHON
from ._roots import illinois_root
from .errors import NoHopfError, ParameterError, check_finite

try:  # built by `pip install` (setup.py); optional, see flutterlab.hbm.compiled (FLUTTERLAB_PURE_PYTHON=1 turns it off)
    from ._scan import sign_changes as _sign_changes_c
    from ._scan import track_rows as _track_rows
except ImportError:  # pragma: no cover - an install without a C compiler
    _track_rows = _sign_changes_c = None
if PURE_PYTHON:
    _track_rows = _sign_changes_c = None

__all__ = [
    "Crossing",
    "RootLocus",
    "LinearAnalysis",
    "eigenvalues",
    "root_locus",
    "linear_analysis",
    "ZERO_TOL",
    "NEUTRAL_TOL",
    "NeutralMode",
    "eig_left_right",
]

#: relative tolerance below which an eigenvalue is a structural zero: ``|psi| < ZERO_TOL * max(1, ||Q||_2)``
ZERO_TOL = 1e-9
#: relative tolerance below which an eigenvalue's real part is neutral: ``|Re psi| <= NEUTRAL_TOL * |psi|``
NEUTRAL_TOL = 1e-9
#: state size above which :func:`linear_analysis` scans adaptively (large reduced-order models)
LARGE_STATE = 24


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
        Speed of the crossing in m/s, refined by the Illinois method on the real part of the
        crossing eigenvalue to rounding (at least the ``tol`` of :func:`linear_analysis`, 1e-8 m/s by default).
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
class NeutralMode:
    """A stretch of speeds over which one mode is undamped (``Re psi ~ 0``): neutral, not flutter.

    ``V_start``, ``V_end`` bound the neutral samples (model speed unit), ``omega`` is the mode's
    mean ``|Im psi|`` there, ``after`` what the mode does past the stretch: ``"damped"``,
    ``"unstable"`` or ``"neutral"`` (to the end of the range); ``before`` likewise before it
    (``"neutral"`` when the stretch starts the range).
    """

    V_start: float
    V_end: float
    omega: float
    before: str
    after: str

    def to_dict(self) -> dict:
        return {"V_start": self.V_start, "V_end": self.V_end, "omega": self.omega, "before": self.before,
                "after": self.after}


@dataclass(frozen=True)
class LinearAnalysis:
    """Flutter and divergence points of a system over a speed range, with the root locus.

    ``neutral`` lists undamped stretches of modes (never reported as flutter), ``unstable_at_start``
    counts eigenvalues with ``Re > 0`` already at the first speed (an instability with no onset in
    range).
    """

    flutter: list
    divergence: list
    locus: RootLocus
    neutral: list = field(default_factory=list)
    unstable_at_start: int = 0
    speed_unit: str = "m/s"

    @property
    def neutrally_stable(self) -> bool:
        """No eigenvalue with ``Re > 0`` anywhere in the scan, but some undamped (neutral) mode."""
        lam = self.locus.eigenvalues
        ok = ~self.locus.zero_mask
        thr = np.maximum(NEUTRAL_TOL * np.abs(lam), 1e-12)
        return bool(self.neutral) and not np.any((lam.real > thr) & ok)

    @property
    def message(self) -> str:
        """What the scan found beyond the crossings (neutral modes, instability at the first speed)."""
        u = self.speed_unit
        out = []
        if self.unstable_at_start:
            out.append(f"{self.unstable_at_start} eigenvalue(s) already unstable (Re > 0) at the first speed "
                       f"{self.locus.V[0]:g} {u}: no onset in range")
        if self.neutral:
            if self.neutrally_stable:
                out.append("the model is neutrally stable: undamped modes and no unstable one in range")
            groups: dict = {}
            for nm in self.neutral:
                groups.setdefault((nm.V_start, nm.V_end, nm.after), []).append(nm)
            many = [g for g in groups.values() if len(g) > 3]
            for g in many:
                nm = g[0]
                span = (f"at V = {nm.V_start:g} {u}" if nm.V_start == nm.V_end
                        else f"for V in [{nm.V_start:g}, {nm.V_end:g}] {u}")
                out.append(f"{len(g)} neutral (undamped) modes (omega {min(x.omega for x in g):.6g} to "
                           f"{max(x.omega for x in g):.6g}) {span}, then {nm.after}")
            for nm in (x for g in groups.values() if len(g) <= 3 for x in g):
                span = (f"at V = {nm.V_start:g} {u}" if nm.V_start == nm.V_end
                        else f"for V in [{nm.V_start:g}, {nm.V_end:g}] {u}")
                tail = {"damped": "then damped", "unstable": "then unstable (no sign change: not a flutter onset)",
                        "neutral": "to the end of the range"}[nm.after]
                out.append(f"neutral (undamped) mode omega = {nm.omega:.6g} {span}, {tail}")
        return "; ".join(out)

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
                f"no flutter onset (complex pair crossing into Re > 0) between {v[0]:g} and {v[-1]:g} {self.speed_unit}"
                + (f" ({self.message})" if self.message else "")
            )
        return min(ons, key=lambda c: c.V)

    def to_dict(self) -> dict:
        """JSON-able summary ``{"flutter": [{"V", "omega", "direction"}], "divergence": [{"V", "direction"}]}``."""
        d = {
            "flutter": [c.to_dict() for c in self.flutter],
            "divergence": [c.to_dict() for c in self.divergence],
        }
        if self.neutral:  # only when there is something to say (the two-key record is a contract)
            d["neutral"] = [nm.to_dict() for nm in self.neutral]
        return d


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
    """Reorder ``new`` to match the predicted eigenvalues ``pred`` (optimal assignment).

    The common case first, as min_cost_assignment has it but without its copies and checks (this runs at every speed
    of a scan: measured on the rig, 60 -> 30 us a speed): when the nearest eigenvalue of every predicted one is a
    different one, that permutation is the optimal assignment (the distances' scale does not change it)."""
    dist = np.abs(pred[:, None] - new[None, :])
    nearest = dist.argmin(axis=1)
    if len(set(nearest.tolist())) == new.size and math.isfinite(dist.sum()):
        return new[nearest]
    scale = max(1.0, float(np.max(np.abs(prev))))
    return new[min_cost_assignment(dist / scale)]


def _Q_stack(system, Vs: np.ndarray) -> np.ndarray:
    """Q(V) at every speed of ``Vs``, shape (n, 2N, 2N) (a model's own ``Q_many`` where it has one)."""
    many = getattr(system, "Q_many", None)
    if many is not None:
        return many(Vs)
    return np.array([system.Q(float(V)) for V in Vs])


def _tracked_eigenvalues(system, Vs: np.ndarray, Qs: np.ndarray | None = None) -> np.ndarray:
    Qs = _Q_stack(system, Vs) if Qs is None else Qs
    raw = np.linalg.eigvals(Qs)  # one batched call
    return _track_list(np.asarray(Vs, dtype=float).tolist(), raw)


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


def eig_left_right(A: np.ndarray):
    """Eigenvalues ``w``, left eigenvectors ``vl`` and right eigenvectors ``vr`` of a square matrix, as
    ``scipy.linalg.eig(A, left=True, right=True)`` returns them (``vl[:, k]^H A = w_k vl[:, k]^H``), from
    numpy's eig: the left ones are the conjugated rows of ``vr^-1``, scaled to unit length.  Meant for
    simple eigenvalues (Hopf and divergence points), where ``vr`` is well conditioned."""
    w, vr = np.linalg.eig(A)
    vl = np.linalg.inv(vr).conj().T
    vl /= np.linalg.norm(vl, axis=0)
    return w, vl, vr.astype(complex, copy=False)


try:  # numpy's own geev kernels, the gufuncs np.linalg.eig and np.linalg.eigvals call after their checks
    from numpy.linalg._umath_linalg import eig as _geev_eig
    from numpy.linalg._umath_linalg import eigvals as _geev_eigvals
except ImportError:  # pragma: no cover - another numpy layout: np.linalg's wrappers
    _geev_eig = _geev_eigvals = None


def _finite_real(Q: np.ndarray) -> bool:
    """Whether ``Q`` may go straight to a geev kernel: a finite float64 matrix (its sum is finite)."""
    return _geev_eig is not None and Q.dtype == np.float64 and Q.ndim == 2 and math.isfinite(float(Q.sum()))


def _eig_real(Q: np.ndarray):
    """Eigenvalues and right eigenvectors (complex) of a real matrix, as ``np.linalg.eig`` computes them (LAPACK geev;
    scipy.linalg is not imported on a branch's path, its import alone costs 0.19 s).

    A finite float64 Q goes straight to numpy's geev kernel: the same results bit for bit, without the wrapper's type
    checks and conversions (measured interleaved at TR9's 18 states: 153 against 189 us; the Hill tracker asks at
    every point of a large model).  A matrix with a non-finite entry, or a result that is not finite (geev did not
    converge), goes through ``np.linalg.eig``, which raises ``LinAlgError`` where it should."""
    if _finite_real(Q):
        nu, Phi = _geev_eig(Q, signature="d->DD")
        if cmath.isfinite(complex(nu.sum())):
            return nu, Phi
    nu, Phi = np.linalg.eig(Q)
    return nu.astype(complex, copy=False), Phi.astype(complex, copy=False)


def _eigvals(Q: np.ndarray) -> np.ndarray:
    """Eigenvalues (complex) of a real matrix, as ``np.linalg.eigvals`` computes them, by :func:`_eig_real`'s rule
    (the refinement of a crossing asks at every trial: 33 against 52 us at the rig's 6 states)."""
    if _finite_real(Q):
        lam = _geev_eigvals(Q, signature="d->D")
        if cmath.isfinite(complex(lam.sum())):
            return lam
    return np.linalg.eigvals(Q).astype(complex, copy=False)


def _nearest(lam: np.ndarray, target: complex, upper: bool) -> complex:
    cand = lam[lam.imag > 0] if upper and np.any(lam.imag > 0) else lam
    return complex(cand[np.argmin(np.abs(cand - target))])


def _eig_at(system, V: float, target: complex, upper: bool):
    """Eigenvalue of Q(V) nearest ``target`` with its right and left eigenvectors."""
    Q = system.Q(V)
    w, vl, vr = eig_left_right(Q)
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
        return _nearest(_eigvals(system.Q(V)), target, upper)

    fa, fb = la.real, lb.real
    if fa == 0.0:
        Vc = Va
    elif fb == 0.0:
        Vc = Vb
    else:
        # at the bracket ends the target is the scanned eigenvalue itself, so g changes sign
        Vc = illinois_root(lambda V: lam_at(V).real, Va, Vb, fa, fb)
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


def _sign_changes(re: np.ndarray, zero: np.ndarray, max_gap: int = 2, neutral: np.ndarray | None = None):
    """Index pairs (i, j), i < j, between which ``re`` changes sign, skipping structural zeros.

    A run of more than ``max_gap`` structural zeros separates the segments (an eigenvalue
    that is a structural zero over a range is never a crossing).  Neutral samples
    (``Re ~ 0``) are skipped without separating segments: a crossing needs a non-neutral
    sample of each sign.
    """
    if _sign_changes_c is not None:  # the same loop, compiled (flutterlab._scan.sign_changes)
        return _sign_changes_c(np.ascontiguousarray(re, dtype=float), np.ascontiguousarray(zero, dtype=np.uint8),
                               int(max_gap), np.ascontiguousarray(neutral, dtype=np.uint8) if neutral is not None
                               else np.zeros(0, dtype=np.uint8))
    out = []
    last = None
    gap = 0
    re_l = np.asarray(re, dtype=float).tolist()  # plain floats: this loop runs over every speed of every mode
    zero_l = np.asarray(zero, dtype=bool).tolist()
    neutral_l = None if neutral is None else np.asarray(neutral, dtype=bool).tolist()
    sign = [(x > 0.0) - (x < 0.0) for x in re_l]  # np.sign of the (finite) real parts
    for k in range(len(re_l)):
        if zero_l[k]:
            gap += 1
            if gap > max_gap:
                last = None
            continue
        gap = 0
        if neutral_l is not None and neutral_l[k]:
            continue
        if last is not None and sign[k] != sign[last] and re_l[k] != 0.0:
            out.append((last, k))
        last = k
    return out


def _two_norms_where_needed(Qs, lam, zero_tol, neutral_tol):
    """``||Q(V)||_2`` (1/s) of the stack ``Qs`` at the speeds where the structural-zero or the neutral threshold could
    depend on it, and the Frobenius norm, an upper bound, elsewhere: there every eigenvalue ``lam`` is above both
    thresholds even with the bound (raised by 1e-12 for its rounding), so it is above them with the 2-norm as well, and
    the masks built from these norms are those built from the 2-norms at every speed.  The 2-norm is an SVD a speed
    (0.7 ms of the rig's 6.5 ms scan), the bound one pass over the matrices."""
    fro = np.sqrt(np.einsum("vij,vij->v", Qs, Qs))
    bound = fro * (1.0 + 1e-12)
    zero = np.abs(lam) < zero_tol * np.maximum(1.0, bound)[:, None]  # the masks of linear_analysis, with the bound
    could = zero | _neutral_mask(None, lam, zero, bound, neutral_tol)
    need = np.flatnonzero(could.any(axis=1) | ~np.isfinite(fro))
    norms = fro
    if need.size:
        norms[need] = np.linalg.norm(Qs[need], 2, axis=(1, 2))
    return norms


def _neutral_mask(Vs, lam, zero, norms, neutral_tol):
    """Undamped samples: ``|Re psi| <= max(neutral_tol |psi|, 100 eps ||Q||)`` (relative to the mode's own
    size, with the eigensolver's backward error as a floor), structural zeros excluded."""
    floor = 100 * np.finfo(float).eps * np.maximum(1.0, norms)[:, None]
    return (np.abs(lam.real) <= np.maximum(neutral_tol * np.abs(lam), floor)) & ~zero


def _neutral_modes(Vs, lam, zero, neutral) -> list:
    """Stretches of neutral samples of each tracked column (+i omega members only)."""
    out = []
    n = len(Vs)
    for j in range(lam.shape[1]):
        col, nz = lam[:, j], neutral[:, j]
        if not nz.any():
            continue
        k = 0
        while k < n:
            if not nz[k]:
                k += 1
                continue
            e = k
            while e + 1 < n and (nz[e + 1] or zero[e + 1, j]):
                e += 1
            seg = col[k:e + 1][nz[k:e + 1]]
            if np.mean(seg.imag) >= 0:  # report each pair once (a real neutral eigenvalue too)

                def state(idx):
                    r = col[idx].real
                    return "damped" if r < 0 else "unstable"
                before = "neutral"
                for b in range(k - 1, -1, -1):
                    if not zero[b, j]:
                        before = state(b)
                        break
                after = "neutral"
                for b in range(e + 1, n):
                    if not zero[b, j]:
                        after = state(b)
                        break
                out.append(NeutralMode(float(Vs[k]), float(Vs[e]), float(np.mean(np.abs(seg.imag))), before, after))
            k = e + 1
    out.sort(key=lambda nm: (nm.V_start, nm.omega))
    return out


# --------------------------------------------------------------------------- large models
def _fro(Q: np.ndarray) -> float:
    return float(np.sqrt(np.einsum("ij,ij->", Q, Q)))


def _eig_near(system, V: float, mu: complex, iters: int = 3):
    """Eigenvalue of Q(V) nearest ``mu`` by inverse iteration on one LU factorisation, with its
    right and left eigenvectors (two-sided Rayleigh quotient)."""
    import scipy.linalg  # lazy: large models only (its import costs 0.19 s, a small model's whole analysis)

    Q = system.Q(V)
    n = Q.shape[0]
    A = Q.astype(complex)
    A[np.diag_indices(n)] -= mu
    lu = scipy.linalg.lu_factor(A, check_finite=False)
    rng = np.random.default_rng(0)
    x = rng.standard_normal(n) + 0j
    y = rng.standard_normal(n) + 0j
    for _ in range(iters):
        x = scipy.linalg.lu_solve(lu, x, check_finite=False)
        x /= np.linalg.norm(x)
        y = scipy.linalg.lu_solve(lu, y, trans=2, check_finite=False)
        y /= np.linalg.norm(y)
    lam = complex((y.conj() @ (Q @ x)) / (y.conj() @ x))
    return lam, x, y


def _refine_newton(system, kind, Va, Vb, la, lb, tol, direction) -> Crossing:
    """The crossing of one eigenvalue between the scan speeds Va, Vb: safeguarded Newton on
    ``Re psi(V)`` with ``dpsi/dV = w^H Q' v / w^H v`` (bisection if a step leaves the bracket)."""
    upper = kind == "flutter"
    lo, hi = (Va, la), (Vb, lb)
    fa = la.real
    # secant start, then Newton
    V = Va - fa * (Vb - Va) / (lb.real - fa) if lb.real != fa else 0.5 * (Va + Vb)
    mu = la + (V - Va) / (Vb - Va) * (lb - la)
    lam, vr, vl = _eig_near(system, V, mu)
    for _ in range(60):
        dQ = system.dQ_dV(V)
        dlam = (vl.conj() @ (dQ @ vr)) / (vl.conj() @ vr)
        f = lam.real
        if (f < 0) == (lo[1].real < 0):
            lo = (V, lam)
        else:
            hi = (V, lam)
        step = -f / dlam.real if dlam.real != 0 else np.inf
        Vn = V + step
        a_, b_ = min(lo[0], hi[0]), max(lo[0], hi[0])
        if not (a_ < Vn < b_):
            Vn = 0.5 * (lo[0] + hi[0])
        done = abs(Vn - V) < tol
        mu = lam + (Vn - V) * dlam
        V = Vn
        lam, vr, vl = _eig_near(system, V, mu)
        if done or abs(hi[0] - lo[0]) < tol:
            break
    if upper and lam.imag < 0:
        lam, vr, vl = lam.conjugate(), vr.conj(), vl.conj()
    dQ = system.dQ_dV(V)
    dlam = (vl.conj() @ (dQ @ vr)) / (vl.conj() @ vr)
    if kind == "divergence":
        lam = complex(lam.real, 0.0)
        if np.max(np.abs(vr.imag)) < 1e-8 * np.max(np.abs(vr)):
            vr = vr.real.astype(complex)
        else:
            vr = vr * np.exp(-1j * np.angle(vr[np.argmax(np.abs(vr))]))
    return Crossing(kind=kind, V=float(V), omega=float(lam.imag) if kind == "flutter" else 0.0, eigenvalue=lam,
                    eigenvector=_normalise(system, np.asarray(vr, dtype=complex)), direction=int(direction),
                    dRe_dV=float(np.real(dlam)))


#: the adaptive scan of a model with at least SCAN_THREADS_MIN_STATE states computes the eigenvalues of its speeds on
#: up to SCAN_THREADS threads at once: LAPACK's dgeev (scipy's, flutterlab._scan.eigvals) with the GIL released, as
#: numpy's eigvals does not release it (measured: two threads of numpy's eigvals at 400 states no faster than one).
#: The eigenvalues are dgeev's, as numpy's are, to rounding (another build of the same routine).  Measured on the
#: 200-DoF bench model (400 states, 7 scan speeds), interleaved, best of 5: linear_analysis 0.627 against 0.955 s.
SCAN_THREADS = 2
SCAN_THREADS_MIN_STATE = 128
_NOGIL = None


def _nogil_eigvals():
    """:func:`flutterlab._scan.eigvals` with LAPACK's dgeev handed over (flutterlab._lapack), or None (not built, no
    LAPACK pointers, or FLUTTERLAB_PURE_PYTHON=1)."""
    global _NOGIL
    if _NOGIL is None:
        _NOGIL = False
        if _track_rows is not None:
            from . import _lapack, _scan

            ptrs = _lapack.pointers()
            if ptrs is not None:
                _scan.set_dgeev(ptrs["dgeev"])
                _NOGIL = _scan.eigvals
    return _NOGIL or None


def _cpus() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _adaptive_scan(system, v_min, v_max, zero_tol, n_start=7, max_depth=6):
    """Tracked eigenvalues of a large model at adaptively chosen speeds (module docstring).

    Returns ``(Vs, lam, norms)`` with ``lam`` tracked by continuity and ``norms`` the Frobenius norms
    of Q (an upper bound of the 2-norm, used for the zero and neutral thresholds).
    """
    cache: dict[float, tuple[np.ndarray, float]] = {}
    # a model of at least SCAN_THREADS_MIN_STATE states: flutterlab._scan.eigvals at every speed, on SCAN_THREADS threads
    # (one when the process has one CPU: the same routine, so the same eigenvalues); smaller ones, or no kernel: numpy's
    ev = _nogil_eigvals() if system.n_state >= SCAN_THREADS_MIN_STATE else None

    def eigvals(Q):
        lam_ = None if ev is None else ev(np.ascontiguousarray(Q, dtype=float))
        return np.linalg.eigvals(Q) if lam_ is None else lam_

    def fill(speeds):
        """The eigenvalues and the norm of Q(V) at every new speed of ``speeds``; Q(V) is formed here, one speed after
        the other, so that a model's own Q need not be thread-safe."""
        todo = [V for V in dict.fromkeys(speeds) if V not in cache]
        if not todo:
            return
        Qs = [system.Q(float(V)) for V in todo]
        workers = 1 if ev is None else min(SCAN_THREADS, len(todo), _cpus())
        if workers < 2:
            lams = [eigvals(Q) for Q in Qs]
        else:
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(max_workers=workers) as pool:
                lams = list(pool.map(eigvals, Qs))
        for V, Q, lam_ in zip(todo, Qs, lams):
            cache[V] = (lam_, _fro(Q))

    def at(V):
        fill([V])
        return cache[V]

    Vs = list(np.linspace(v_min, v_max, n_start))
    min_h = (v_max - v_min) / (n_start - 1) / 2 ** max_depth
    fill(Vs)
    lam = _track_list(Vs, [at(V)[0] for V in Vs])
    for _ in range(max_depth + 1):
        norms = np.array([at(V)[1] for V in Vs])
        bad = set()
        re = lam.real
        thr = zero_tol * np.maximum(1.0, norms)
        for i in range(len(Vs) - 1):
            h = Vs[i + 1] - Vs[i]
            if h < 2 * min_h:
                continue
            ok = (np.abs(lam[i]) > thr[i]) & (np.abs(lam[i + 1]) > thr[i + 1])
            # a column whose real part changes sign: its tracking must be unambiguous (the bracket
            # ends are then one mode, which the Newton refinement follows)
            cross = ok & (np.sign(re[i]) != np.sign(re[i + 1]))
            if cross.any():
                move = np.abs(lam[i + 1][cross] - lam[i][cross])
                others = np.sort(np.abs(lam[i + 1][cross][:, None] - lam[i + 1][None, :]), axis=1)[:, 1]
                if np.any(move > 0.3 * others):
                    bad.add(i)
                    continue
            # two sign changes hidden inside the interval: the vertex of the parabola through three
            # samples lies inside it, on the other side of the axis than both ends
            for i0 in (i - 1, i):
                if i0 < 0 or i0 + 2 >= len(Vs):
                    continue
                x = np.array(Vs[i0:i0 + 3])
                y = re[i0:i0 + 3][:, ok & ~cross]
                d1 = (y[1] - y[0]) / (x[1] - x[0])
                d2 = (y[2] - y[1]) / (x[2] - x[1])
                c2 = (d2 - d1) / (x[2] - x[0])
                with np.errstate(divide="ignore", invalid="ignore"):
                    xs = 0.5 * (x[0] + x[1]) - d1 / (2 * c2)
                    ys = y[0] + d1 * (xs - x[0]) + c2 * (xs - x[0]) * (xs - x[1])
                j = 1 if i0 == i - 1 else 0  # index of Vs[i] within the three samples
                inside = (xs > Vs[i]) & (xs < Vs[i + 1]) & np.isfinite(ys)
                if np.any(inside & (np.sign(ys) != np.sign(y[j]))):
                    bad.add(i)
        if not bad:
            break
        Vs = sorted(Vs + [0.5 * (Vs[i] + Vs[i + 1]) for i in bad])
        fill(Vs)
        lam = _track_list(Vs, [at(V)[0] for V in Vs])
    norms = np.array([at(V)[1] for V in Vs])
    return np.array(Vs), lam, norms


def _track_list(Vs, raws) -> np.ndarray:
    """The eigenvalues ``raws`` (one array per speed of ``Vs``, m/s) in the order of continuity, shape (speeds, 2N): the
    first speed's sorted by decreasing real, then imaginary part; then at every speed the assignment to the prediction
    through the last two speeds that is nearest in sum (:func:`_track`).  The common case (each prediction's nearest
    eigenvalue a different one) runs compiled where it is built (:mod:`flutterlab._scan`, the same bits), the rest
    here."""
    out = np.empty((len(Vs), raws[0].size), dtype=complex)
    if _track_rows is not None and len(Vs) > 1:
        raw = np.ascontiguousarray(np.asarray(raws, dtype=complex))
        V = np.ascontiguousarray(Vs, dtype=float)
        lam = raw[0]
        out[0] = lam[np.lexsort((-lam.imag, -lam.real))]
        i = 1
        while i < len(V):
            i = _track_rows(V, raw, out, i)
            if i < len(V):  # a row the nearest distances do not order: the optimal assignment
                pred = out[i - 1] + (out[i - 1] - out[i - 2]) * ((V[i] - V[i - 1]) / (V[i - 1] - V[i - 2])) \
                    if i >= 2 else out[i - 1]
                out[i] = _track(out[i - 1], pred, raw[i])
                i += 1
        return out
    for i, lam in enumerate(raws):
        if i == 0:
            out[i] = lam[np.lexsort((-lam.imag, -lam.real))]
            continue
        if i >= 2:
            h0, h1 = Vs[i - 1] - Vs[i - 2], Vs[i] - Vs[i - 1]
            pred = out[i - 1] + (out[i - 1] - out[i - 2]) * (h1 / h0)
        else:
            pred = out[i - 1]
        out[i] = _track(out[i - 1], pred, lam)
    return out


def linear_analysis(
    system,
    v_min: float | None = 0.0,
    v_max: float | None = 100.0,
    dv: float = 0.05,
    tol: float = 1e-8,
    *,
    zero_tol: float = ZERO_TOL,
    neutral_tol: float = NEUTRAL_TOL,
    method: str = "auto",
) -> LinearAnalysis:
    """Flutter and divergence speeds of ``system`` in ``[v_min, v_max]`` (the model's speed unit, m/s in SI).

    Scans Q(V) at steps ``dv`` (m/s; the last step may be shorter), tracks the eigenvalues by
    continuity, and refines every sign change of a tracked eigenvalue's real part with the Illinois
    method to rounding (at least ``tol`` m/s; ``tol`` bounds the large models' Newton refinement).  A complex pair (``Im != 0`` at both ends of the bracket) gives a
    flutter crossing (only the ``+i omega`` member is reported), a real eigenvalue a divergence
    crossing.  Structural zeros (``|psi| < zero_tol * max(1, ||Q||_2)``) are skipped, neutral
    samples (``|Re psi| < neutral_tol * max(1, ||Q||_2)``) never make a crossing (module docstring).

    ``v_min`` / ``v_max`` None take the model's ``speed_range`` (0 and 100 without one).
    ``method``: ``"dense"`` (the fixed ``dv`` grid), ``"adaptive"`` (large models: ``dv`` is not
    used) or ``"auto"`` (adaptive when ``system.n_state > LARGE_STATE``).

    The default ``v_max = 100`` m/s suits the aerofoil models; pass a larger one for faster
    systems (tiltrotor whirl flutter lies near 300 m/s).

    Raises :class:`ParameterError` for non-finite inputs, ``v_min >= v_max`` or ``dv <= 0``.
    """
    sr = getattr(system, "speed_range", None) or (0.0, 100.0)
    v_min = sr[0] if v_min is None else v_min
    v_max = sr[1] if v_max is None else v_max
    v_min, v_max = check_finite("v_min", v_min), check_finite("v_max", v_max)
    dv, tol = check_finite("dv", dv), check_finite("tol", tol)
    if not v_min < v_max:
        raise ParameterError(f"need v_min < v_max, got v_min={v_min:g}, v_max={v_max:g}")
    if not dv > 0:
        raise ParameterError(f"parameter 'dv' must be > 0, got {dv:g}")
    if not tol > 0:
        raise ParameterError(f"parameter 'tol' must be > 0, got {tol:g}")
    if method not in ("auto", "dense", "adaptive"):
        raise ParameterError(f"parameter 'method' must be auto, dense or adaptive, got {method!r}")
    terms = getattr(system, "Q_terms", None)
    if terms is not None and any(k < 0 for k, _ in terms) and v_min <= 0:
        raise ParameterError(f"model {system.name!r} has negative powers of the speed in Q(V): "
                             f"v_min must be > 0 (got {v_min:g}); its speed range is {sr}")
    adaptive = method == "adaptive" or (method == "auto" and system.n_state > LARGE_STATE)
    if adaptive:
        Vs, lam, norms = _adaptive_scan(system, v_min, v_max, zero_tol)
        zero = np.abs(lam) < zero_tol * np.maximum(1.0, norms)[:, None]
        refine = _refine_newton
    else:
        n = int(math.ceil((v_max - v_min) / dv - 1e-9)) + 1
        if n > 1_000_000:
            raise ParameterError(f"dv = {dv:g} gives {n} scan speeds; use a larger dv (at most 1e6 speeds)")
        Vs = v_min + dv * np.arange(n)
        Vs[-1] = v_max
        if n >= 2 and Vs[-1] <= Vs[-2]:
            Vs = Vs[:-1]
            Vs[-1] = v_max
        Qs = _Q_stack(system, Vs)
        lam = _tracked_eigenvalues(system, Vs, Qs)
        norms = _two_norms_where_needed(Qs, lam, zero_tol, neutral_tol)
        zero = np.abs(lam) < zero_tol * np.maximum(1.0, norms)[:, None]
        del Qs
        refine = _refine
    neutral = _neutral_mask(Vs, lam, zero, norms, neutral_tol)
    locus = RootLocus(Vs, lam, zero)

    flutter: list[Crossing] = []
    divergence: list[Crossing] = []
    for j in range(lam.shape[1]):
        col = lam[:, j]
        for a, b in _sign_changes(col.real, zero[:, j], neutral=neutral[:, j]):
            la, lb = col[a], col[b]
            complex_a, complex_b = la.imag != 0.0, lb.imag != 0.0
            direction = 1 if lb.real > la.real else -1
            if complex_a and complex_b:
                if la.imag < 0 and lb.imag < 0:
                    continue  # the conjugate member: reported through the +i omega one
                if (la.imag > 0) != (lb.imag > 0):
                    continue  # pathological: the column switched members; the other column reports it
                flutter.append(refine(system, "flutter", Vs[a], Vs[b], la, lb, tol, direction))
            elif not complex_a and not complex_b:
                divergence.append(refine(system, "divergence", Vs[a], Vs[b], la, lb, tol, direction))
            else:
                # a pair becoming real within the bracket: classify by the end nearer Re = 0
                kind = "flutter" if (complex_a if abs(la.real) < abs(lb.real) else complex_b) else "divergence"
                if kind == "flutter" and (la.imag < 0 or lb.imag < 0):
                    continue
                flutter_or_div = refine(system, kind, Vs[a], Vs[b], la, lb, tol, direction)
                (flutter if kind == "flutter" else divergence).append(flutter_or_div)
    flutter.sort(key=lambda c: c.V)
    divergence.sort(key=lambda c: c.V)
    ok0 = ~zero[0] & ~neutral[0]
    unstable0 = int(np.sum((lam[0].real > 0) & ok0))
    unit = "m/s"
    try:
        unit = system.unit_table.speed_symbol
    except Exception:  # noqa: BLE001 - systems without a units table (user classes)
        pass
    return LinearAnalysis(flutter=flutter, divergence=divergence, locus=locus,
                          neutral=_neutral_modes(Vs, lam, zero, neutral), unstable_at_start=unstable0,
                          speed_unit=unit)
