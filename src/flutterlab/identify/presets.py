"""What an identification of a preset model needs to know about that model (one place for the app and CLI).

:func:`identification_defaults` answers for one model: its sigma_p (m/s), harmonic order H, the
flutter onset and speed range it is identified from, whether ``features="auto"`` identifies it on
the arclength, where its observations come from (shipped datasets or pseudo data) and its default
prior box (:meth:`IdentificationDefaults.prior`).  Models without their own entry get the generic
defaults: sigma_p from the observations' dataset (the rig: 0.6 m/s for configuration 1, 0.85 m/s
for configuration 2, thesis §4.3), H = :data:`flutterlab.defaults.HARMONICS`, the first onset and
the speed range the identification finds, the Bristol rig data.

TR9 (thesis §6.5): identified on the whirl branch from its second flutter onset (296.2 m/s) over
[150, 350] m/s at H = 8 (its whirl branch at H = 5 is off the H = 12 pseudo data), sigma_p 12.4 m/s
(5 % of the pseudo data's mean speed of about 248 m/s, the thesis' rule of §6.7.1, which is also
the data's noise; at 10 m/s the app's default budget did not converge in five PIDB iterations),
on arclength features; its observations are the thesis' pseudo data sets 1 (beta_1C amplitude)
and 2 (wing-tip deflection) of :func:`flutterlab.identify.pseudo.tr9_pseudo_data`.

Example::

    from flutterlab.identify.presets import identification_defaults
    d = identification_defaults("tr9")
    d.sigma, d.harmonics, d.settings()      # 12.4, 8, {"hopf_index": 1, "v_min": 150.0, "v_max": 350.0}
    d.prior("Kb2", -31.32)                  # (-40.0, -15.0)
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from ..defaults import HARMONICS

__all__ = ["IdentificationDefaults", "identification_defaults", "default_prior", "default_values", "uses_arclength",
           "DEFAULT_SIGMA", "PRIOR_TABLE"]

#: sigma_p (m/s) when neither the model nor the dataset has its own (the rig's configuration 1, thesis §4.3)
DEFAULT_SIGMA = 0.6

#: default uniform prior boxes {name: (low, high)}: thesis Table 5.1 for the rig's pitch stiffnesses;
#: TR9's a box around both truth sets of thesis Table 6.2, (-31.32, 590.6) and (-20.04, 379.0), in
#: which every run from the second flutter onset gives a branch
PRIOR_TABLE = {"Ka2": (-1000.0, 1000.0), "Ka3": (-10000.0, 10000.0), "Kb2": (-40.0, -15.0), "Kb3": (300.0, 800.0)}


def default_prior(name: str, value: float) -> tuple:
    """Default prior box of parameter ``name`` whose preset value is ``value``: :data:`PRIOR_TABLE`,
    else +-3 |value| around zero (+-1 for a zero value)."""
    if name in PRIOR_TABLE:
        return PRIOR_TABLE[name]
    span = 3 * abs(value) if value else 1.0
    return (-span, span)


@dataclass(frozen=True)
class IdentificationDefaults:
    """The identification defaults of one model (see the module docstring).

    ``sigma`` is sigma_p (m/s), None when it comes from the observations' dataset
    (:attr:`flutterlab.datasets.Dataset.sigma`; :data:`DEFAULT_SIGMA` otherwise); ``harmonics`` the
    harmonic order H; ``hopf_index`` / ``v_min`` / ``v_max`` (m/s) the settings every identification
    of the model needs (None: the engine's own choice); ``arclength`` whether ``features="auto"``
    identifies it on the arclength at once; ``datasets`` the shipped datasets of its observations,
    ``pseudo_data`` {dataset number: observed quantity} of its pseudo data; ``candidates`` the
    candidate nonlinearities model selection ranks by default (:data:`flutterlab.identify.select.CANDIDATES`:
    pitch forms for the rig and aerofoil models, flap-spring forms for tr9).
    """

    model: str
    sigma: float | None = None
    harmonics: int = HARMONICS
    hopf_index: int | None = None
    v_min: float | None = None
    v_max: float | None = None
    arclength: bool = False
    datasets: tuple = ("bristol-cfg1", "bristol-cfg2")
    pseudo_data: dict = field(default_factory=dict)
    candidates: tuple = ("ka2ka3", "ka2neg", "ka3ka5")

    def settings(self) -> dict:
        """The :class:`~flutterlab.identify.IdentificationSettings` every identification of the model
        needs (user settings override them): those of hopf_index, v_min, v_max that are set."""
        return {k: getattr(self, k) for k in ("hopf_index", "v_min", "v_max") if getattr(self, k) is not None}

    def prior(self, name: str, value: float) -> tuple:
        """Default prior box of parameter ``name`` (preset value ``value``): :func:`default_prior`."""
        return default_prior(name, value)

    def speed_range(self) -> tuple | None:
        """``(v_min, v_max)`` in m/s when both are set, else None."""
        return (self.v_min, self.v_max) if self.v_min is not None and self.v_max is not None else None


_MODELS = {
    "tr9": IdentificationDefaults(model="tr9", sigma=12.4, harmonics=8, hopf_index=1, v_min=150.0, v_max=350.0,
                                  arclength=True, datasets=(), pseudo_data={1: "beta_1C", 2: "tip_deflection"},
                                  candidates=("kb2kb3", "kb3")),
}


def model_stem(model: str) -> str:
    """The preset name of ``model``: the name itself, or a model file's stem (lower case)."""
    m = str(model).strip()
    return Path(m).stem.lower() if m.lower().endswith(".toml") else m.lower()


def identification_defaults(model: str) -> IdentificationDefaults:
    """The :class:`IdentificationDefaults` of ``model`` (a preset name; a model file by its stem)."""
    d = _MODELS.get(model_stem(model))
    return replace(d, model=str(model)) if d is not None else IdentificationDefaults(model=str(model))


def uses_arclength(model: str, features: str = "auto") -> bool:
    """Whether an identification of ``model`` with ``features`` runs on the arclength from the start
    ("auto" decides for the models that have arclength defaults at once, for the others on the first runs)."""
    return features == "arclength" or (features == "auto" and identification_defaults(model).arclength)


def arclength_models() -> tuple:
    """The models that ``features="auto"`` identifies on the arclength at once."""
    return tuple(m for m, d in _MODELS.items() if d.arclength)


def candidate_settings(model: str) -> dict:
    """The identification settings a model-selection candidate of ``model`` needs (the user's
    settings win): the model's :meth:`IdentificationDefaults.settings`, with ``features="auto"``
    for the arclength models."""
    d = identification_defaults(model)
    return {**({"features": "auto"} if d.arclength else {}), **d.settings()}


def default_values(name: str) -> set:
    """Every value the defaults give to ``name`` ("sigma" or "harmonics") over the models (and the
    shipped datasets' sigma_p): a choice of one of them is a default, not the user's own."""
    if name == "sigma":
        from ..datasets import DATASETS

        return {DEFAULT_SIGMA, *(ds.sigma for ds in DATASETS.values()),
                *(d.sigma for d in _MODELS.values() if d.sigma is not None)}
    if name == "harmonics":
        return {HARMONICS, *(d.harmonics for d in _MODELS.values())}
    raise KeyError(f"no default values of {name!r}; known: sigma, harmonics")
