"""The settings of an identification (keyword ``**settings`` of :class:`~flutterlab.identify.Identification`).

:class:`IdentificationSettings` is validated once, at construction (:meth:`~IdentificationSettings.from_kwargs`);
the training budget defaults that depend on the scheme (``max_train``, ``min_train``) come from the
width schedule (:class:`~flutterlab.identify.schedules.SDB`: one surrogate over the whole prior, 400 / 300
runs; IDB / PIDB 160 / 60, calibrated on the rig: bench/results/calibration_budget.json), through
:meth:`IdentificationSettings.budget`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from ..errors import ParameterError
from .presets import arclength_models, identification_defaults

__all__ = ["IdentificationSettings", "FEATURES", "ARCLENGTH_MODELS", "default_v_max", "prior_box"]

FEATURES = ("amplitude", "arclength", "auto")
#: models whose branches are identified on the arclength with ``features="auto"`` (flutterlab.identify.presets)
ARCLENGTH_MODELS = arclength_models()


@dataclass
class IdentificationSettings:
    """Tuning of an identification (keyword ``**settings`` of :class:`Identification`).

    n_increment      N0, HBM runs added per step of Algorithm 1 (default 20).
    n_validation     comparison runs drawn once per iteration (default 20).
    accuracy         A: stop Algorithm 1 when the validation RRMS changes by <= A (fraction; default
                     0.005; the thesis' Table 5.1 uses 0.02 for IDB / PIDB, which the calibration study
                     found overconfident on the rig, bench/results/calibration.json).
    max_train        cap on training runs per iteration, held ones included (default 400 SDB, 160 else).
    min_train        new training runs an iteration draws before the accuracy test may stop it
                     (default 300 for SDB, whose one surrogate must cover the whole prior; 60 for IDB /
                     PIDB, calibrated by bench/bench_calibration.py: bench/results/calibration_budget.json;
                     both capped at max_train).
    patience         consecutive accuracy tests that must pass (default 1, as in Algorithm 1).
    max_runs         cap on the new HBM runs of the whole identification (None: no cap).
    n_iterations     L of IDB (default 3).
    max_iterations   safety cap of PIDB iterations (default 6).
    n_grid           amplitudes in the surrogate's grid (default 40).
    amplitude_range  (low, high) of the grid in the observed DoF's units (default 0.25 x the smallest
                     to 1.15 x the largest observed amplitude).
    v_max            speed at which runs stop; also the censoring speed (default 1.5 x the larger of
                     the Hopf speed and the largest observed speed).
    max_step, max_points   continuation step cap and point budget per run.
    measure          amplitude measure compared with the data: "amp" (half peak-to-peak) or "a1".
    stability_weight, stability_floor   the stability term of the likelihood (see LCOLikelihood).
    n_samples        sampler population / kept draws (default 1000; 4000 for mcmc).
    sampler_options  extra keywords for the sampler.
    n_band_samples   posterior draws for the p-box bands (default 1000).
    box_rule         "3sigma" (default) or "support"; box_sigmas (default 3).
    pbox_width       c of the p-box: bands of y -+ c sigma (default 1, Eq 5.6).
    form             nonlinear form imposed on the model (None, "quadratic-cubic", "cubic-quintic").
    nu               Matern smoothness of the Kriging models (default 2.5).
    surrogate_variance  widen the likelihood to sqrt(sigma_p^n^2 + sigma_i^2), sigma_i the (calibrated)
                     surrogate std, except where sigma_p^n already is sigma_i (PIDB before its last
                     iteration).  Default True; False: the thesis' likelihood (Eq 4.3 with sigma_p^n).
    max_extensions   when the last iteration's posterior presses against an edge of its box (inside the
                     initial prior), run one more iteration in a box reaching half a width beyond that
                     edge, at most this many times (IDB and PIDB; default 4: the Bristol cfg 1 data need 3, their
                     first iteration's unconverged surrogate putting the box 20 % above the posterior in Ka2; 0
                     switches extending off).  A posterior that still presses against an edge after the last
                     extension makes the result "not converged", with a warning (the box truncates it).
    calibrate_std    scale the Kriging std so that it matches the errors on the comparison runs
                     (default True; see LCOSurrogate.calibrate).  It sets surrogate_std (PIDB's
                     sigma_p^n) and the p-box width.  False: the raw Kriging std, as in the thesis.
    features         surrogate features (issue #5): "amplitude" (default; V on a fixed amplitude grid,
                     thesis §4.4), "arclength" (V, amplitude and mu_max at n_arclength values of
                     normalised arclength, ArclengthSurrogate, likelihood CurveLikelihood: for branches
                     on which V is not a function of the amplitude, thesis §6.4) or "auto" (arclength
                     for the tr9 model, or when a run of the first batch is not monotone in amplitude).
    hopf_index       flutter onset each run starts from (0: the first, default; 1: the second, e.g. the
                     TR9 wing-chord whirl at 296.2 m/s).  Onsets are counted in [v_min (or 0),
                     max(v_max, 450)] m/s.  Part of the run-store key when not 0.
    v_min            lower speed limit of the runs (None: none); part of the store key when set.
    n_arclength      arclength grid points of the arclength features (default 50).
    sigma_amp        arclength features: amplitude width of the likelihood at sigma_p (observed
                     units; None: 5 % of each observed amplitude).  It is scaled with sigma_p^n / sigma_p.
    mirror           exact sign symmetries (:mod:`flutterlab.identify.symmetry`): sample in the fundamental
                     domain and mirror the posterior onto the whole prior box (default True); False runs the
                     raw sampler over the whole box (the symmetries are still reported).
    min_mode_mass    separated posterior modes with at least this mass each get their own box in the
                     next IDB / PIDB iteration (runs shared out by mass) and are listed in the summary
                     (default 0.05; :func:`flutterlab.identify.modes.find_modes`).
    max_modes        at most this many mode boxes (the heaviest; default 4).
    """

    n_increment: int = 20
    n_validation: int = 20
    accuracy: float | None = None
    max_train: int | None = None
    min_train: int | None = None
    patience: int = 1
    max_runs: int | None = None
    n_iterations: int = 3
    max_iterations: int = 6
    n_grid: int = 40
    amplitude_range: tuple | None = None
    v_max: float | None = None
    max_step: float = 0.1
    max_points: int = 150
    measure: str = "amp"
    stability_weight: float = 1.0
    stability_floor: float = 0.05
    n_samples: int | None = None
    sampler_options: dict = field(default_factory=dict)
    n_band_samples: int = 1000
    box_rule: str = "3sigma"
    box_sigmas: float = 3.0
    pbox_width: float = 1.0
    form: str | None = None
    nu: float = 2.5
    calibrate_std: bool = True
    max_extensions: int = 4
    surrogate_variance: bool = True
    features: str = "amplitude"
    hopf_index: int = 0
    v_min: float | None = None
    n_arclength: int = 50
    sigma_amp: float | None = None
    mirror: bool = True
    min_mode_mass: float = 0.05
    max_modes: int = 4

    @classmethod
    def from_kwargs(cls, **settings) -> "IdentificationSettings":
        """The settings from keywords (unknown names refused), validated once."""
        unknown = set(settings) - {f.name for f in fields(cls)}
        if unknown:
            raise ParameterError(f"unknown identification setting(s): {', '.join(sorted(unknown))}")
        st = cls(**settings)
        st._normalise()
        st.validate()
        return st

    def _normalise(self) -> None:
        """Library spellings of the same values: integral reals for integer settings (``max_points=150.0``), 0/1 for
        true/false, an array or list for ``amplitude_range``."""
        for name in (*_INT_SETTINGS, *_OPTIONAL_INT_SETTINGS):
            v = getattr(self, name)
            if isinstance(v, (float, np.floating)) and math.isfinite(v) and float(v).is_integer() and abs(v) < 2 ** 53:
                setattr(self, name, int(v))
        for name in ("calibrate_std", "surrogate_variance", "mirror"):
            v = getattr(self, name)
            if _is_int(v) and v in (0, 1):
                setattr(self, name, bool(v))
        if self.amplitude_range is not None and not isinstance(self.amplitude_range, (str, bytes)):
            try:
                self.amplitude_range = tuple(np.asarray(self.amplitude_range, dtype=float).ravel().tolist())
            except (TypeError, ValueError):
                pass  # validate() names it

    def validate(self) -> None:
        """Raise :class:`~flutterlab.errors.ParameterError` for a setting of the wrong type or out of its range, and
        :class:`~flutterlab.limits.LimitError` for one whose cost exceeds a limit (:mod:`flutterlab.limits`:
        ``posterior_samples``, ``training_runs``, ``continuation_points``, ``grid_points``), before any work."""
        from .. import limits

        for name, low in _INT_SETTINGS.items():
            _check_int(name, getattr(self, name), low)
        for name, low in _OPTIONAL_INT_SETTINGS.items():
            if getattr(self, name) is not None:
                _check_int(name, getattr(self, name), low)
        for name, (low, high, closed) in _FLOAT_SETTINGS.items():
            _check_float(name, getattr(self, name), low, high, closed)
        for name, (low, high, closed) in _OPTIONAL_FLOAT_SETTINGS.items():
            if getattr(self, name) is not None:
                _check_float(name, getattr(self, name), low, high, closed)
        for name in ("calibrate_std", "surrogate_variance", "mirror"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ParameterError(f"setting {name!r} must be true or false, got {getattr(self, name)!r}")
        if self.amplitude_range is not None:
            ar = self.amplitude_range
            if (not isinstance(ar, (tuple, list)) or len(ar) != 2
                    or not all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
                               and math.isfinite(float(v)) for v in ar)
                    or not 0 < float(ar[0]) < float(ar[1])):
                raise ParameterError(f"setting 'amplitude_range' must be LOW:HIGH with 0 < LOW < HIGH (finite), "
                                     f"got {ar!r}")
        if not isinstance(self.sampler_options, dict):
            raise ParameterError(f"setting 'sampler_options' must be a mapping, got {self.sampler_options!r}")
        if self.form is not None and not isinstance(self.form, str):
            raise ParameterError(f"setting 'form' must be a name, got {self.form!r}")
        for name in ("n_samples", "n_band_samples"):
            if getattr(self, name) is not None:
                limits.check("posterior_samples", getattr(self, name), f"setting {name}")
        for name in ("n_increment", "n_validation", "max_train", "min_train"):  # max_runs is a cap: any value
            if getattr(self, name) is not None:
                limits.check("training_runs", getattr(self, name), f"setting {name}")
        limits.check("training_runs", self.max_iterations * self.n_increment, "setting max_iterations x n_increment")
        limits.check("continuation_points", self.max_points, "setting max_points")
        for name in ("n_grid", "n_arclength"):
            limits.check("grid_points", getattr(self, name), f"setting {name}")
        for name in ("v_min", "v_max"):
            if getattr(self, name) is not None:
                limits.check("speed", getattr(self, name), f"setting {name}")
        if self.measure not in ("amp", "a1"):
            raise ParameterError(f"setting 'measure' must be 'amp' or 'a1', got {self.measure!r}")
        if self.features not in FEATURES:
            raise ParameterError(f"setting 'features' must be one of {', '.join(FEATURES)}, got {self.features!r}")
        if self.box_rule not in ("3sigma", "support"):
            raise ParameterError(f"setting 'box_rule' must be '3sigma' or 'support', got {self.box_rule!r}")

    def budget(self, schedule) -> tuple[float, int, int]:
        """``(accuracy, max_train, min_train)`` with the defaults of the width ``schedule``
        (:mod:`flutterlab.identify.schedules`) where a setting is None."""
        accuracy = self.accuracy if self.accuracy is not None else 0.005
        max_train = self.max_train if self.max_train is not None else schedule.default_max_train
        min_train = self.min_train if self.min_train is not None else min(schedule.default_min_train, max_train)
        if max_train < self.n_increment:
            raise ParameterError(f"setting 'max_train' ({max_train}) must be >= n_increment ({self.n_increment})")
        return accuracy, max_train, min_train

    def iteration_max_train(self, max_train: int, n_held: int, runs_so_far: int) -> int:
        """The training cap of one iteration: ``max_train``, within what is left of ``max_runs`` (never
        below the held runs plus one increment)."""
        if self.max_runs is not None:
            remaining = int(self.max_runs) - runs_so_far
            max_train = min(max_train, n_held + max(remaining - self.n_validation, 2 * self.n_increment))
        return max(max_train, n_held + self.n_increment)

    def run_options(self, v_max: float, amp_high: float) -> dict:
        """The continuation options of every run (:class:`~flutterlab.identify.runs.RunSpec`): speeds up to
        ``v_max`` (m/s), amplitudes up to 1.02 x the grid's ``amp_high``."""
        opts = {"v_max": v_max, "max_step": float(self.max_step), "max_points": int(self.max_points),
                "amplitude_stop": float(1.02 * amp_high), "measure": self.measure}
        if self.hopf_index:
            opts["hopf_index"] = int(self.hopf_index)
        if self.v_min is not None:
            opts["v_min"] = float(self.v_min)
            if not float(self.v_min) < v_max:
                raise ParameterError(f"setting 'v_min' ({self.v_min}) must be below v_max ({v_max})")
        return opts

    def arclength_metric(self, observations, amp_high: float, v_max: float) -> dict:
        """The arclength metric and cut of every run (fixed, so that all runs line up): ``n, V_scale``
        (the observed speed range, at least 5 % of the mean speed), ``amp_scale``, ``v_range``, ``amp_max``."""
        Vo = observations.V
        return {"n": int(self.n_arclength), "V_scale": max(float(np.ptp(Vo)), 0.05 * float(np.mean(Vo))),
                "amp_scale": float(amp_high),
                "v_range": (-math.inf if self.v_min is None else float(self.v_min), v_max), "amp_max": float(amp_high)}

    def feature_name(self, model: str) -> str | None:
        """The feature mode by name: ``features``, or for ``"auto"`` "arclength" for the models of
        :data:`ARCLENGTH_MODELS` and None (decided on the first batch of runs) otherwise."""
        if self.features != "auto":
            return self.features
        return "arclength" if identification_defaults(model).arclength else None


def _is_int(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, np.integer))


#: integer settings and their smallest value (IdentificationSettings.validate)
_INT_SETTINGS = {"n_increment": 1, "n_validation": 1, "patience": 1, "n_iterations": 1, "max_iterations": 1,
                 "n_grid": 2, "max_points": 2, "n_band_samples": 1, "max_extensions": 0, "hopf_index": 0,
                 "n_arclength": 4, "max_modes": 1}
#: integer settings that may be None (the scheme's default)
_OPTIONAL_INT_SETTINGS = {"max_train": 1, "min_train": 0, "max_runs": 1, "n_samples": 2}
#: real settings: (low, high, whether low itself is allowed); every value must be finite
_FLOAT_SETTINGS = {"max_step": (0.0, math.inf, False), "stability_weight": (0.0, math.inf, True),
                   "stability_floor": (0.0, 1.0, True), "box_sigmas": (0.0, math.inf, False),
                   "pbox_width": (0.0, math.inf, True), "nu": (0.0, math.inf, False),
                   "min_mode_mass": (0.0, 1.0, True)}
_OPTIONAL_FLOAT_SETTINGS = {"accuracy": (0.0, math.inf, False), "v_max": (0.0, math.inf, False),
                            "v_min": (0.0, math.inf, True), "sigma_amp": (0.0, math.inf, False)}


def _check_int(name, v, low) -> None:
    if not _is_int(v) or v < low:
        raise ParameterError(f"setting {name!r} must be an integer >= {low}, got {v!r}")


def _check_float(name, v, low, high, closed) -> None:
    ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
    x = float(v) if ok else math.nan
    if name == "nu" and x == math.inf:  # the Matern limit: a squared-exponential kernel
        return
    if not (ok and math.isfinite(x) and (x >= low if closed else x > low) and x <= high):
        rng = f"{'>=' if closed else '>'} {low:g}" + (f" and <= {high:g}" if math.isfinite(high) else "")
        raise ParameterError(f"setting {name!r} must be a finite number {rng}, got {v!r}")


def prior_box(params, prior) -> tuple[tuple, np.ndarray, np.ndarray]:
    """``(names, lower, upper)`` of the parameters ``params`` (names or "Ka2,Ka3") and the prior
    ``{name: (low, high)}`` (every parameter needs a range, no range without a parameter)."""
    from ..inference import Uniform

    if isinstance(params, str):
        params = [p.strip() for p in params.split(",") if p.strip()]
    names = tuple(params)
    if not names:
        raise ParameterError("parameter 'params' must name at least one parameter")
    prior = dict(prior or {})
    missing = [n for n in names if n not in prior]
    if missing:
        raise ParameterError(f"no prior range for parameter(s) {missing}; give --prior NAME=LO:HI")
    extra = [n for n in prior if n not in names]
    if extra:
        raise ParameterError(f"prior given for {extra}, which are not among the identified parameters {names}")
    lower = np.array([float(prior[n][0]) for n in names])
    upper = np.array([float(prior[n][1]) for n in names])
    Uniform(lower, upper, names)  # validates the box
    return names, lower, upper


def default_v_max(model, form, names, lower, upper, observations, v_min=None, hopf_index: int = 0) -> float:
    """The speed at which runs stop when ``v_max`` is not set: 1.5 x the larger of the flutter onset
    number ``hopf_index`` (of the model at the prior box's centre, counted from ``v_min``) and the largest
    observed speed (m/s)."""
    from ..linear import linear_analysis
    from .runs import build_system

    base = build_system(model, form, {n: 0.5 * (l + h) for n, l, h in zip(names, lower, upper)})
    v_lo = 0.0 if v_min is None else float(v_min)
    la = linear_analysis(base, v_lo, max(100.0, 3 * float(observations.V.max()), 450.0 if hopf_index else 0.0))
    onsets = [c.V for c in la.onsets]
    k = int(hopf_index)
    vh = onsets[k] if len(onsets) > k else float(observations.V.max())
    return 1.5 * max(vh, float(observations.V.max()))
