"""High-fidelity runs of an identification: one HBM continuation per parameter vector.

A run is described by a plain dict (an *item*, JSON-able, so it travels to process pools and Dask
workers and keys the run store)::

    {"model": "rig-cfg1", "form": "quadratic-cubic" | "cubic-quintic" | None,
     "params": {"Ka2": 506.1, "Ka3": 2428.2}, "dof": "h", "harmonics": 5,
     "stability": "hill", "options": {"v_max": 22.4, "max_step": 0.1, "max_points": 150,
     "amplitude_stop": 0.052, "measure": "amp"}}

Options ``hopf_index`` (flutter onset to start from, 0 = the first; only present when not 0, so
that keys of first-onset runs are unchanged) and ``v_min`` (lower speed limit) are optional.

:func:`hbm_branch` (top level, picklable) builds the system, continues the LCO branch from the Hopf
point with Hill stability and stops when the observed DoF's amplitude passes ``amplitude_stop`` or
the speed passes ``v_max``.  It returns the branch as arrays (``V``, ``amp`` of the observed DoF,
``mu_max``, ``stable``, ``omega``) with ``status`` and ``message``; a run that finds no Hopf point
or no LCO raises, and the executor stores it as a failure with that message.

:class:`RunSpec` turns parameter vectors into items and store keys (model name, a fingerprint of
the model's fixed parameters and nonlinear form, the identified parameters and every solver
setting), and branch results into the fixed-length features of the surrogate (thesis §4.4,
``V = f(h, theta)`` on a fixed amplitude grid; see :func:`branch_features`).
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..execution import run_key
from ..defaults import HARMONICS

__all__ = ["RunSpec", "hbm_branch", "build_system", "branch_features", "arclength_branch_features", "is_monotone",
           "FORMS", "RUN_FORMAT"]

#: bump when the worker's output changes, so old store entries are not reused
RUN_FORMAT = "flutterlab.identify.hbm_branch/1"

#: nonlinear forms a run can impose on the pitch DoF (None: the model's own nonlinearity)
FORMS = {
    "quadratic-cubic": ((2, 3), ("Ka2", "Ka3")),
    "cubic-quintic": ((3, 5), ("Ka3", "Ka5")),
}


def build_system(model, form=None, params=None, nl_dof: str = "alpha"):
    """The :class:`~flutterlab.models.System` of a run: ``model`` with ``params`` and nonlinear ``form``."""
    from ..models import Polynomial, get_model

    params = dict(params or {})
    base = get_model(model)
    if form is None:
        return base.with_parameters(**params)
    if form not in FORMS:
        raise ParameterError(f"unknown nonlinear form {form!r}; known: {', '.join(FORMS)}")
    powers, names = FORMS[form]
    if nl_dof not in base.dofs:
        raise ParameterError(f"model {base.name!r} has no DoF {nl_dof!r} for the {form} nonlinearity")
    coeffs = tuple(float(params.pop(n, 0.0)) for n in names)
    if params:  # other (e.g. physical) parameters first: rebuilding a preset restores its own nonlinearity
        base = base.with_parameters(**params)
    return base.with_nonlinearities([Polynomial(nl_dof, powers, coeffs, names=names)])


def hbm_branch(item: dict) -> dict:
    """Run one continuation described by ``item`` (see the module docstring); return its arrays."""
    from ..continuation import Continuation

    t0 = time.perf_counter()
    opts = dict(item.get("options", {}))
    dof = item["dof"]
    measure = opts.pop("measure", "amp")
    a_stop = float(opts.pop("amplitude_stop", math.inf))
    sysm = build_system(item["model"], item.get("form"), item["params"], item.get("nl_dof", "alpha"))
    factor = 1.0
    if dof == TIP_DEFLECTION:  # wing-tip vertical deflection y_Tw * q1 (thesis Eq 6.1, TR9 dataset 2)
        factor = _tip_factor(sysm)
        j = sysm.dofs.index("q1")
    elif dof not in sysm.dofs:
        raise ParameterError(f"model {sysm.name!r} has no DoF {dof!r}; DoFs are {', '.join(sysm.dofs)}")
    else:
        j = sysm.dofs.index(dof)
    opts.setdefault("locate_folds", False)
    opts.setdefault("locate_stability_changes", False)
    opts.setdefault("check_truncation", False)  # the identification's harmonics are its own setting
    hopf_index = int(opts.pop("hopf_index", 0))
    hopf = None
    if hopf_index:
        hopf = _onset(sysm, opts.get("v_min"), opts.get("v_max"), hopf_index)
    cont = Continuation(sysm, int(item.get("harmonics", 5)), item.get("stability", "hill"), hopf=hopf, **opts)
    stopped = False
    for pt in cont:
        if factor * pt.measures[measure][j] > a_stop:
            stopped = True
            break
    br = cont.branch
    status, message = br.status, br.message
    if stopped:
        status = "amplitude reached"
        message = f"{measure} of {dof} passed {a_stop:.6g} at V = {br.points[-1].V:.6g} m/s"
    return {
        "V": br.V,
        "amp": factor * br.measure(measure, sysm.dofs[j]),
        "mu_max": br.mu_max,
        "stable": br.stable,
        "omega": br.omega,
        "status": status,
        "message": message,
        "n_points": len(br),
        "hopf_V": float(br.hopf[0]["V"]) if br.hopf else float("nan"),
        "wall_time_s": time.perf_counter() - t0,
    }


TIP_DEFLECTION = "tip_deflection"


def _tip_factor(sysm) -> float:
    """``y_Tw`` of a model with a wing bending DoF ``q1`` (the tip deflection is ``y_Tw * q1``)."""
    if "q1" not in sysm.dofs:
        raise ParameterError(f"{TIP_DEFLECTION!r} needs a DoF 'q1' (wing beamwise bending); model "
                             f"{sysm.name!r} has {', '.join(sysm.dofs)}")
    for src in (getattr(sysm, "physical", None), getattr(sysm, "parameters", None)):
        if src and "y_Tw" in src:
            return float(src["y_Tw"])
    raise ParameterError(f"{TIP_DEFLECTION!r} needs the wing semispan 'y_Tw' of model {sysm.name!r}")


_ONSETS: dict = {}  # (linear model, range) -> its flutter onsets (see _onset)


def _onset(sysm, v_min, v_max, index: int):
    """Flutter onset number ``index`` (0: the first) of ``sysm`` in ``[v_min, max(v_max, 450)]`` m/s.

    The range is that of :func:`~flutterlab.identify.pseudo.tr9_pseudo_data` (``v_min`` None: 0),
    so that index 1 of the TR9 model is its second onset, the wing-chord whirl at 296.2 m/s."""
    from ..errors import NoHopfError
    from ..linear import linear_analysis

    lo = 0.0 if v_min is None else float(v_min)
    hi = max(450.0, float(v_max) if v_max is not None else 0.0)
    # the linear analysis sees Q(V) only, which the nonlinear coefficients an identification varies do not
    # change: one analysis per linear model and range serves every run of a process (on TR9 it was 1.1 s of
    # a 1.7 s run, 6000 scan speeds); the key holds the physical parameters and Q at both ends of the range
    key = (sysm.name, tuple(sorted((k, float(v)) for k, v in dict(getattr(sysm, "physical", {}) or {}).items())),
           lo, hi, sysm.Q(max(lo, 1e-9)).tobytes(), sysm.Q(hi).tobytes())
    onsets = _ONSETS.get(key)
    if onsets is None:
        onsets = linear_analysis(sysm, lo, hi).onsets
        if len(_ONSETS) >= 64:
            _ONSETS.pop(next(iter(_ONSETS)))
        _ONSETS[key] = onsets
    if not 0 <= index < len(onsets):
        raise NoHopfError(f"flutter onset {index} of {sysm.name!r} does not exist ({len(onsets)} onsets in "
                          f"[{lo:g}, {hi:g}] m/s)")
    return onsets[index]


def is_monotone(result: dict | None, tol: float = 0.02) -> bool:
    """True when the observed amplitude of a run never falls back by more than ``tol`` of its range
    (``V = f(amp)`` is then a function on the branch); failed runs count as monotone."""
    if result is None:
        return True
    a = np.asarray(result["amp"], dtype=float)
    a = a[np.isfinite(a)]
    if a.size < 3:
        return True
    drop = np.maximum.accumulate(a) - a
    return bool(drop.max() <= tol * max(float(np.ptp(a)), 1e-300))


def arclength_branch_features(result: dict | None, n: int, V_scale: float, amp_scale: float, v_range=None,
                              amp_max=None):
    """Arclength features of one run: ``(V, amp, mu_max)`` each ``(n,)`` at ``n`` equally spaced values of
    normalised arclength (:func:`~flutterlab.surrogate.arclength.resample_branch` on the fixed metric
    ``(V_scale, amp_scale)``, the branch cut exactly at ``v_range`` / ``amp_max``); NaN for a failed run."""
    from ..surrogate.arclength import resample_branch

    nan = np.full(int(n), np.nan)
    if result is None:
        return nan, nan.copy(), nan.copy()
    V, amp, mu = (np.asarray(result[k], dtype=float) for k in ("V", "amp", "mu_max"))
    ok = np.isfinite(V) & np.isfinite(amp) & np.isfinite(mu)
    bad = np.flatnonzero(~ok)
    k = int(bad[0]) if bad.size else V.size
    if k < 4:
        return nan, nan.copy(), nan.copy()
    try:
        rb = resample_branch((V[:k], amp[:k], mu[:k]), int(n), V_scale=V_scale, amp_scale=amp_scale,
                             v_range=v_range, amp_max=amp_max)
    except Exception:  # noqa: BLE001 - a degenerate branch is a failed run for the surrogate
        return nan, nan.copy(), nan.copy()
    return rb.V, rb.amp, rb.mu_max


def _envelope(V, amp, mu):
    """Points of the branch where the amplitude exceeds every earlier amplitude (first crossings)."""
    ok = np.isfinite(V) & np.isfinite(amp)
    bad = np.flatnonzero(~ok)
    k = int(bad[0]) if bad.size else V.size
    V, amp, mu = V[:k], amp[:k], mu[:k]
    if V.size == 0:
        return V, amp, mu
    prev = np.concatenate([[-np.inf], np.maximum.accumulate(amp)[:-1]])
    keep = amp > prev
    return V[keep], amp[keep], mu[keep]


def branch_features(result: dict | None, grid: np.ndarray, v_cap: float):
    """Surrogate features of one run: ``(V_grid, logmu_grid)``, each ``(g,)``.

    * ``V_grid``: the branch speed where the amplitude of the observed DoF *first* reaches each grid
      amplitude, i.e. linear interpolation over the points whose amplitude exceeds every earlier one
      (for the usual subcritical branch, whose amplitude grows monotonically from the Hopf point,
      this is plain interpolation along the branch, thesis §4.4; a branch whose amplitude turns back
      for a while, an S-shaped diagram with several folds, is read on its first passage).
      Grid amplitudes the branch never reaches because it left the speed range first (status
      ``"v_max reached"``) are filled by extending the branch's last segment linearly in amplitude,
      clipped to ``[v_cap, 2 v_cap]`` (the true speed there is beyond ``v_cap``; the extension keeps
      the features smooth across parameters, a constant would put a kink in them).  Any other
      unreached amplitude (failed run) gives NaN, and the surrogates leave such runs out.
    * ``logmu_grid``: ``log(mu_max)`` clipped to ``[-1, 1]`` (stability only depends on its sign, the
      clip keeps very unstable branches from dominating the scale), read the same way; amplitudes
      beyond the branch take its last multiplier.
    """
    g = np.asarray(grid, dtype=float)
    nan = np.full(g.shape, np.nan)
    if result is None:
        return nan, nan.copy()
    V, amp, mu = _envelope(np.asarray(result["V"], dtype=float), np.asarray(result["amp"], dtype=float),
                           np.asarray(result["mu_max"], dtype=float))
    if V.size < 2:
        return nan, nan.copy()
    Vg, mug = nan.copy(), nan.copy()
    inside = (g >= amp[0]) & (g <= amp[-1])
    Vg[inside] = np.interp(g[inside], amp, V)
    mug[inside] = np.interp(g[inside], amp, mu)
    above = g > amp[-1]
    if above.any() and result.get("status") == "v_max reached":
        slope = max((V[-1] - V[-2]) / (amp[-1] - amp[-2]), 0.0)
        ext = V[-1] + slope * (g[above] - amp[-1])
        Vg[above] = np.clip(ext, float(v_cap), 2.0 * float(v_cap))
    mu_fin = mu[np.isfinite(mu) & (mu > 0)]
    if mu_fin.size:
        mug[above] = mu_fin[-1]  # beyond the branch: its last multiplier
    with np.errstate(divide="ignore", invalid="ignore"):
        lm = np.clip(np.log(np.where(mug > 0, mug, np.nan)), -1.0, 1.0)
    fin = np.flatnonzero(np.isfinite(lm))
    if fin.size:
        lm[fin.max() + 1:] = lm[fin.max()]
        lm[: fin.min()] = lm[fin.min()]
    return Vg, lm


def _fingerprint_model(model, names) -> dict:
    """What identifies the fixed part of the model: its other parameters (and file content)."""
    from ..models import System, get_model

    sysm = model if isinstance(model, System) else get_model(model)
    fixed = {k: v for k, v in sysm.parameters.items() if k not in names}
    fp = {"name": sysm.name, "fixed": fixed, "dofs": list(sysm.dofs)}
    p = Path(str(model))
    if not isinstance(model, System) and p.suffix.lower() == ".toml" and p.exists():
        fp["file_sha256"] = hashlib.sha256(p.read_bytes()).hexdigest()
    return fp


@dataclass
class RunSpec:
    """How parameter vectors become HBM runs, store keys and features.

    ``model`` a preset name or TOML path (a string, so that it travels to workers); ``form`` an
    optional nonlinear form from :data:`FORMS`; ``names`` the identified parameters in order.
    """

    model: str
    names: tuple
    dof: str
    harmonics: int = HARMONICS
    form: str | None = None
    stability: str = "hill"
    options: dict = field(default_factory=dict)
    nl_dof: str = "alpha"

    def __post_init__(self):
        self.names = tuple(self.names)
        self.model = str(self.model)
        self._fp = _fingerprint_model(self.model, self.names) if self.form is None else {
            **_fingerprint_model(self.model, ()), "form": self.form, "nl_dof": self.nl_dof}
        if self.form is None:
            sysm = build_system(self.model)
            unknown = [n for n in self.names if n not in sysm.parameters]
            if unknown:
                raise ParameterError(f"model {self.model!r} has no parameter(s) {unknown}; known: "
                                     f"{', '.join(sorted(sysm.parameters))}")
            if self.dof == TIP_DEFLECTION:
                _tip_factor(sysm)
            elif self.dof not in sysm.dofs:
                raise ParameterError(f"model {self.model!r} has no DoF {self.dof!r}; DoFs are {', '.join(sysm.dofs)}")
        else:
            allowed = FORMS[self.form][1] if self.form in FORMS else ()
            if self.form not in FORMS:
                raise ParameterError(f"unknown nonlinear form {self.form!r}; known: {', '.join(FORMS)}")
            bad = [n for n in self.names if n not in allowed]
            if bad:
                raise ParameterError(f"the {self.form} form has parameters {allowed}, not {bad}")

    def item(self, theta) -> dict:
        theta = np.asarray(theta, dtype=float).ravel()
        return {"model": self.model, "form": self.form, "nl_dof": self.nl_dof,
                "params": {n: float(v) for n, v in zip(self.names, theta)}, "dof": self.dof,
                "harmonics": int(self.harmonics), "stability": self.stability, "options": dict(self.options)}

    def key(self, item: dict) -> str:
        from .. import __version__
        from ..continuation import SOLVER_VERSION

        settings = {"format": RUN_FORMAT, "flutterlab": __version__, "solver": SOLVER_VERSION,
                    "dof": item["dof"], "harmonics": item["harmonics"],
                    "stability": item["stability"], "options": item["options"]}
        return run_key(self.model, self._fp, item["params"], settings)
