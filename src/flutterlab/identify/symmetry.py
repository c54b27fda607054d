"""Exact parameter symmetries of an identification (issue #14).

The linear part of every model, ``(M - A) x'' + (D - B) x' + (K - C) x + E f_nl(x_n) = 0`` (thesis
Eq 3.1), is odd in the state: ``x -> -x`` maps its solutions onto solutions.  With the nonlinearity
it stays a symmetry when the parameters are mapped too, ``theta -> S theta``, such that
``f_nl(-x; S theta) = -f_nl(x; theta)`` for every nonlinear force.  Then every LCO of the model with
``theta`` is the negated LCO of the model with ``S theta``: same speed, frequency, Floquet
multipliers and stability, and the same *sign-symmetric* amplitude measures -- half peak-to-peak
(``amp``) and the first-harmonic amplitude (``a1``); not the signed maximum or minimum.  The
identification compares exactly these, so its likelihood obeys ``L(S theta) = L(theta)``.

* :class:`~flutterlab.models.Polynomial` ``sum c_p x^p``: ``S`` negates the even-power coefficients
  (``(-x)^p = (-1)^p x^p``), analytic.
* :class:`~flutterlab.models.Freeplay` (symmetric gap) and any force found odd: no parameter changes.
* other nonlinearities (e.g. :class:`~flutterlab.models.tiltrotor.AveragedFlapSpring`, user
  functions): each sign pattern of their parameters is tried on the force at random states
  (relative tolerance 1e-9), and a pattern that changes an identified parameter is confirmed by one
  LCO computed at ``theta`` and at ``S theta`` (:func:`check_lco`).

Because the flip is of the *whole* state, the even coefficients of every nonlinear DoF flip together:
a per-DoF flip is not a symmetry when the DoFs are coupled.  The map is a symmetry *of the
identification* only when every parameter it changes is identified (a fixed non-zero coefficient
that would have to flip breaks it); an odd model without identified even coefficients (TR9's
averaged flap spring ``Kb2 beta^3 + Kb3 beta^5``: both odd-degree) has no parameter symmetry, so its
signs are identifiable.

:func:`find_symmetries` returns :class:`Symmetry` objects (``to_dict`` gives the
``summary.json`` entry ``{"map": {"Ka2": "-Ka2"}, "reason": "..."}``); :func:`mirror` completes a
fundamental-domain posterior with its mirror image.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..defaults import HARMONICS

__all__ = ["Symmetry", "SymmetryReport", "find_symmetries", "check_lco", "mirror", "mirrored_report", "fundamental_box",
           "SIGN_SYMMETRIC_MEASURES"]

#: amplitude measures unchanged by x -> -x
SIGN_SYMMETRIC_MEASURES = ("amp", "a1", "frequency", "stability")


@dataclass
class Symmetry:
    """A parameter map ``theta -> signs * theta`` that leaves every observation unchanged.

    ``signs`` (d,) is +1/-1 per identified parameter (names ``names``); ``reason`` says why it holds;
    ``check`` is ``"analytic"`` or ``"numerical"`` (with ``max_rel_difference`` of the LCO check)."""

    names: tuple
    signs: np.ndarray
    reason: str
    check: str = "analytic"
    max_rel_difference: float | None = None

    @property
    def flipped(self) -> tuple:
        return tuple(n for n, s in zip(self.names, self.signs) if s < 0)

    def apply(self, theta) -> np.ndarray:
        return np.asarray(theta, dtype=float) * self.signs

    def to_dict(self) -> dict:
        return {"map": {n: f"-{n}" for n in self.flipped}, "reason": self.reason, "check": self.check,
                **({"max_rel_difference": self.max_rel_difference} if self.max_rel_difference is not None else {})}


@dataclass
class SymmetryReport:
    """What :func:`find_symmetries` found: the symmetries and notes on what does not hold and why."""

    symmetries: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"symmetries": [s.to_dict() for s in self.symmetries], "notes": list(self.notes)}


def _odd_pattern(nl, rng, tol=1e-9):
    """Sign pattern ``s`` (dict name -> +-1) over ``nl``'s parameters with f(-x; s p) = -f(x; p), or None."""
    from ..models import Freeplay, Polynomial

    params = dict(nl.parameters)
    if isinstance(nl, Polynomial):
        return {n: (-1.0 if p % 2 == 0 else 1.0) for n, p in zip(nl.names, nl.powers)}, "analytic"
    if isinstance(nl, Freeplay):
        return {n: 1.0 for n in params}, "analytic"
    k = len(nl.dofs)
    names = list(params)
    if len(names) > 8:
        return None, "numerical"
    # states on the scale of 0.01 .. 1 (DoF units): enough to separate the powers of a polynomial
    x = rng.uniform(-1.0, 1.0, size=(k, 16)) * np.logspace(-2, 0, 16)
    f0 = np.asarray(nl.force(x), dtype=float)
    scale = float(np.max(np.abs(f0))) or 1.0
    for combo in itertools.product((1.0, -1.0), repeat=len(names)):
        s = dict(zip(names, combo))
        try:
            nl2 = nl.with_parameters(**{n: s[n] * params[n] for n in names}) if names else nl
            f1 = np.asarray(nl2.force(-x), dtype=float)
        except Exception:  # noqa: BLE001 - a user function that refuses a sign: not this pattern
            continue
        if np.all(np.isfinite(f1)) and np.max(np.abs(f1 + f0)) <= tol * scale:
            return s, "numerical"
    return None, "numerical"


def find_symmetries(model, names, form=None, measure: str = "amp", params=None, lco_check: bool = True,
                    lco_options=None, rng=0) -> SymmetryReport:
    """Exact symmetries ``theta -> S theta`` of identifying ``names`` of ``model`` (see the module docstring).

    Parameters
    ----------
    model : str or System
    names : sequence of str
        Identified parameters.
    form : str, optional
        Nonlinear form imposed on the model (:data:`flutterlab.identify.runs.FORMS`).
    measure : str
        Observed amplitude measure; ``"amp"``/``"a1"`` are sign-symmetric, ``"max"``/``"min"`` are not.
    params : dict, optional
        A parameter point for the numerical LCO check of non-polynomial forces (default: the model's
        own values).
    lco_check : bool
        Confirm a numerically found map of a non-polynomial force with one LCO at ``theta`` and
        ``S theta`` (:func:`check_lco`); a mismatch rejects it.
    """
    from ..models import System
    from .runs import build_system

    names = tuple(names)
    rep = SymmetryReport()
    if measure not in ("amp", "a1"):
        rep.notes.append(f"measure {measure!r} is signed (x -> -x swaps max and min): no sign symmetry")
        return rep
    sysm = model if isinstance(model, System) else build_system(model, form, {})
    gen = np.random.default_rng(rng)
    flips, how, why = {}, set(), []
    for nl in sysm.nonlinearities:
        pat, method = _odd_pattern(nl, gen)
        if pat is None:
            rep.notes.append(f"{nl.describe()}: no sign pattern of its parameters makes it odd "
                             "(f(-x; S theta) = -f(x; theta)); x -> -x is not a symmetry")
            return rep
        flips.update(pat)
        how.add(method)
        even = [n for n, s in pat.items() if s < 0]
        why.append(f"{nl.describe()}: " + (f"even-degree coefficient(s) {', '.join(even)} change sign under x -> -x"
                                          if even else "odd in its DoFs (f(-x) = -f(x))"))
    vals = dict(sysm.nonlinear_parameters)
    blocking = [n for n, s in flips.items() if s < 0 and n not in names and vals.get(n, 0.0) != 0.0]
    changed = [n for n in names if flips.get(n, 1.0) < 0]
    if blocking:
        rep.notes.append(f"x -> -x would flip the fixed non-zero coefficient(s) {', '.join(blocking)}: "
                         f"no sign symmetry of {', '.join(names)}")
        return rep
    if not changed:
        rep.notes.append("the model is odd under x -> -x (" + "; ".join(why) + ") but no identified parameter "
                         f"changes sign, so the signs of {', '.join(names)} are identifiable")
        return rep
    signs = np.array([flips.get(n, 1.0) for n in names])
    reason = ("x -> -x maps every LCO of theta onto the negated LCO of the mapped theta (the linear part is odd; "
              + "; ".join(why) + "): speed, frequency, stability and the half peak-to-peak / first-harmonic "
              "amplitudes are identical, so the data cannot tell the sign of " + ", ".join(changed))
    sym = Symmetry(names, signs, reason, check="analytic" if how == {"analytic"} else "numerical")
    if "numerical" in how and lco_check:
        p = dict(params or {n: vals.get(n, 0.0) for n in names})
        d = check_lco(sysm, names, p, signs, **(lco_options or {}))
        sym.max_rel_difference = d
        if not (d <= 1e-7):  # an exact map agrees to round-off (~1e-13); a wrong one differs by >= 1e-5 here
            rep.notes.append(f"the force check found {sym.to_dict()['map']} but one LCO at theta and at the mapped "
                             f"theta differ by {d:.3g} (relative): rejected")
            return rep
    rep.symmetries.append(sym)
    return rep


def check_lco(system, names, params, signs, harmonics: int = HARMONICS, dof=None, v_max=None, n_points: int = 40) -> float:
    """Largest relative difference of speed and amplitude of one LCO branch at ``params`` and at the mapped
    parameters ``signs * params`` (the same continuation settings; compared at equal arclength index)."""
    from ..continuation import Continuation
    from ..linear import linear_analysis

    p1 = {n: float(params[n]) for n in names}
    p2 = {n: s * float(params[n]) for n, s in zip(names, signs)}
    dof = dof or system.nonlinear_dofs[0]
    if v_max is None:
        la = linear_analysis(system.with_parameters(**p1), 0.0, 500.0)
        onsets = [c.V for c in la.onsets]
        if not onsets:
            raise ParameterError("no flutter onset below 500 m/s for the symmetry check")
        v_max = 1.3 * onsets[0]
    out = []
    for p in (p1, p2):
        br = Continuation(system.with_parameters(**p), harmonics, "none", v_max=v_max, max_points=n_points).run()
        out.append((br.V, br.measure("amp", dof)))
    k = min(len(out[0][0]), len(out[1][0]))
    if k == 0:
        return math.inf
    dv = np.max(np.abs(out[0][0][:k] - out[1][0][:k]) / np.maximum(np.abs(out[0][0][:k]), 1e-12))
    da = np.max(np.abs(out[0][1][:k] - out[1][1][:k]) / np.maximum(np.max(np.abs(out[0][1][:k])), 1e-300))
    return float(max(dv, da))


def fundamental_box(lower, upper, sym: Symmetry):
    """Fundamental domain of ``sym`` over the box: the first flipped parameter ``>= 0`` and, for it and
    every other flipped parameter, the hull of the box and its mirror image.  Returns (lo, hi, j0)."""
    lo, hi = np.array(lower, dtype=float), np.array(upper, dtype=float)
    neg = sym.signs < 0
    j0 = int(np.flatnonzero(neg)[0])
    mlo, mhi = np.where(neg, -hi, lo), np.where(neg, -lo, hi)
    flo, fhi = np.minimum(lo, mlo), np.maximum(hi, mhi)
    flo[j0] = max(0.0, flo[j0])
    if not fhi[j0] > flo[j0]:
        raise ParameterError("the fundamental domain of the sign symmetry is empty")
    return flo, fhi, j0


def mirror(posterior, sym: Symmetry, lower, upper):
    """The full posterior over the box ``[lower, upper]`` from a fundamental-domain posterior.

    Every sample ``theta`` (weight ``w``) gives ``theta`` with weight ``w 1[theta in box]`` and ``S theta``
    with ``w 1[S theta in box]`` (the prior's own asymmetry); zero-weight samples are dropped.  With a
    box symmetric under ``S``, P(theta_j < 0) = 0.5 exactly for every flipped ``j``.  Returns
    ``(Posterior, factor)`` with ``factor = E[1[theta in box] + 1[S theta in box]]``, the evidence
    correction ``Z_box = Z_F vol(F) / vol(box) * factor``."""
    from ..inference import Posterior

    x = posterior.samples
    n = x.shape[0]
    w = np.full(n, 1.0 / n) if posterior.weights is None else np.asarray(posterior.weights, dtype=float)
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    xm = sym.apply(x)
    tol = 1e-12 * (hi - lo)
    in1 = np.all((x >= lo - tol) & (x <= hi + tol), axis=1)
    in2 = np.all((xm >= lo - tol) & (xm <= hi + tol), axis=1)
    X = np.vstack([x, xm])
    W = np.concatenate([w * in1, w * in2])
    factor = float(W.sum())
    keep = W > 0
    if not keep.any():
        raise ParameterError("no posterior sample of the fundamental domain lies in the prior box")
    diag = dict(posterior.diagnostics)
    diag["mirrored"] = {"map": sym.to_dict()["map"], "factor": factor}
    lz = posterior.log_evidence
    return Posterior(samples=X[keep], weights=W[keep] / W[keep].sum(), log_evidence=lz,
                     log_evidence_error=posterior.log_evidence_error, n_evaluations=posterior.n_evaluations,
                     acceptance_rates=list(posterior.acceptance_rates), diagnostics=diag,
                     method=posterior.method, names=posterior.names), factor


def mirrored_report(post, reported, symmetry, log_volume_box: float, lower, upper, on: bool = True):
    """``(full, log_volume)``: the reported posterior mirrored onto the whole box ``[lower, upper]``
    (None without a symmetry or with ``on`` False) and the log-evidence correction of a box prior of log
    volume ``log_volume_box`` to the whole box (``log(vol box / vol initial)``, plus the mirror factor of
    the sampler's own posterior ``post``)."""
    vol = float(log_volume_box - np.sum(np.log(np.asarray(upper, float) - np.asarray(lower, float))))
    if not on or symmetry is None:
        return None, vol
    full, _ = mirror(reported, symmetry, lower, upper)
    _, f_post = mirror(post, symmetry, lower, upper)
    return full, vol + math.log(f_post)
