"""Pseudo data: LCO observations from a model with known parameters (thesis §6.5).

:func:`pseudo_data` continues the branch of ``system`` from its Hopf point, picks ``k`` LCOs on it
(about half on the unstable part below the fold amplitude and half on the stable part above it,
each at a random amplitude inside its own stratum, emulating CBC data as in thesis Fig. 6.12),
reads their speed, amplitude, stability and frequency from the continued branch, and adds
Gaussian noise of standard deviation ``noise`` times the value to the speed and to the amplitude
(thesis: 5 % "to both the velocity and amplitude measurements").  Seeded by ``rng``.

Along the arclength (thesis §6.5, :func:`arclength_pseudo_data`, :func:`tr9_pseudo_data`): ``k = 6``
points at random (stratified) arclengths of a branch, 5 % Gaussian noise on V and on the amplitude,
stability labels (:class:`PseudoData`); TR9 dataset 1 observes the beta_1C amplitude, dataset 2 the
wing-tip vertical deflection (:data:`TR9_DATASETS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..sampling import as_generator
from ..surrogate import arclength_features, monotone_prefix
from ..surrogate.arclength import TIP_DEFLECTION, branch_arrays, resample_branch
from .observations import Observations
from ..defaults import HARMONICS

__all__ = ["pseudo_data", "PseudoData", "arclength_pseudo_data", "tr9_pseudo_data", "TR9_DATASETS"]

#: thesis Table 6.2: dataset -> (observed quantity, Kb2, Kb3)
TR9_DATASETS = {1: ("beta_1C", -31.32, 590.6), 2: (TIP_DEFLECTION, -20.04, 379.0)}


def pseudo_data(system, k: int = 8, noise: float = 0.05, rng=None, dof: str = "h", harmonics: int = HARMONICS,
                unstable_range=(0.3, 0.9), stable_range=(1.1, 1.9), measure: str = "amp", v_max=None,
                **continuation_options) -> Observations:
    """``k`` noisy LCO observations of ``dof`` on the branch of ``system`` (see the module docstring).

    Parameters
    ----------
    system : System or model name
    k : int
        Number of points (>= 2): ``ceil(k / 2)`` unstable, the rest stable.
    noise : float
        Relative std of the Gaussian noise on V and amplitude (0.05 = 5 %).
    rng : Generator or int seed
    dof : str
        DoF whose amplitude is observed.
    unstable_range, stable_range : (low, high)
        Amplitude ranges relative to the amplitude at the stability change (the fold of the
        subcritical branch) from which the unstable and stable points are drawn.
    measure : "amp" or "a1"
    v_max : float, optional
        Speed at which the continuation stops (default 1.5 x the Hopf speed).
    continuation_options
        Passed to :class:`~flutterlab.continuation.Continuation` (e.g. ``max_step``).
    """
    from .. import get_model
    from ..continuation import Continuation
    from ..linear import linear_analysis

    sysm = get_model(system) if isinstance(system, str) else system
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 2:
        raise ParameterError(f"parameter 'k' must be an integer >= 2, got {k!r}")
    if not (math.isfinite(noise) and 0 <= noise < 0.5):
        raise ParameterError(f"parameter 'noise' (relative std of the noise) must be in [0, 0.5), got {noise!r}: at "
                             f"50 % and more, noisy speeds and amplitudes turn negative")
    if dof not in sysm.dofs:
        raise ParameterError(f"model {sysm.name!r} has no DoF {dof!r}; DoFs are {', '.join(sysm.dofs)}")
    gen = as_generator(rng)
    if v_max is None:
        la = linear_analysis(sysm, 0.0, 100.0)
        onsets = [c.V for c in la.onsets]
        if not onsets:
            raise ParameterError(f"model {sysm.name!r} has no flutter onset below 100 m/s")
        v_max = 1.5 * onsets[0]
    opts = {"max_step": 0.05, "max_points": 300, **continuation_options}
    cont = Continuation(sysm, harmonics, "hill", v_max=v_max, **opts)
    br = cont.run()
    amp = br.measure(measure, dof)
    kk = monotone_prefix(amp)
    # only points whose stability was computed: a point without multipliers is no label (Branch.stable says False);
    # nor a refined fold or stability change: it sits on the unit circle (mu_max = 1 to the refinement's tolerance),
    # so rounding picks its verdict (seen on the rig at H = 5: 1 + 7.7e-10 against 1 - 3.7e-10 after a change of the
    # AFT's summation order), which would move the stability change the data are drawn about
    decided = np.array([p.kind not in ("fold", "stability-change") for p in br.points], dtype=bool)
    keep = np.flatnonzero(br.stable_known[:kk] & decided[:kk])
    if keep.size < 2:
        raise ParameterError(f"the stability of the branch of {sysm.name!r} was computed at {keep.size} of its first "
                             f"{kk} points: pseudo data need stability labels")
    V, amp, stable, om = br.V[keep], amp[keep], br.stable[keep], br.omega[keep]
    kk = keep.size
    change = np.flatnonzero(stable[1:] != stable[:-1])
    if change.size == 0:
        raise ParameterError(f"the branch of {sysm.name!r} has no stability change up to V = {v_max:g} m/s; "
                             "pseudo data need an unstable and a stable part")
    j = int(change[0])
    a_c = 0.5 * (amp[j] + amp[j + 1])
    n_u = int(math.ceil(k / 2))
    n_s = k - n_u

    def draw(n, lo, hi):
        edges = np.linspace(lo * a_c, min(hi * a_c, amp[-1]), n + 1)
        return edges[:-1] + (edges[1:] - edges[:-1]) * gen.random(n)

    targets = np.concatenate([draw(n_u, *unstable_range), draw(n_s, *stable_range)])
    if targets.max() > amp[-1]:
        raise ParameterError("the branch does not reach the requested stable amplitudes; raise v_max")
    Vt = np.interp(targets, amp, V)
    ft = np.interp(targets, amp, om) / (2 * np.pi)
    st = np.array([stable[min(int(np.searchsorted(amp, a)), kk - 1)] for a in targets], dtype=bool)
    Vn = Vt * (1.0 + noise * gen.standard_normal(k))
    an = targets * (1.0 + noise * gen.standard_normal(k))
    truth = dict(sysm.nonlinear_parameters)
    return Observations(V=Vn, amplitude=np.abs(an), stable=st, frequency_hz=np.where(st, np.nan, ft), dof=dof,
                        source=f"pseudo data of {sysm.name} ({', '.join(f'{k_}={v:g}' for k_, v in truth.items())}), "
                               f"{k} points, {100 * noise:g} % noise",
                        meta={"truth": truth, "V_true": Vt, "amplitude_true": targets})


@dataclass
class PseudoData:
    """Pseudo LCO observations along a branch (thesis §6.5).

    ``V`` (k,) m/s and ``amplitude`` (k,) with noise; ``stable`` (k,) labels; ``s`` the normalised
    arclengths they were taken at; ``V_true``, ``amplitude_true`` the noise-free values;
    ``frequency_hz`` (k,) the LCO frequencies (noise-free); ``dof`` the observed quantity.
    The fields ``V, amplitude, stable, frequency_hz, dof, source, meta`` are those of
    :class:`flutterlab.identify.Observations` (``Observations(**pd.observation_fields())``).
    """

    V: np.ndarray
    amplitude: np.ndarray
    stable: np.ndarray
    s: np.ndarray
    V_true: np.ndarray
    amplitude_true: np.ndarray
    frequency_hz: np.ndarray
    dof: str
    noise: float
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.V.size)

    def observation_fields(self) -> dict:
        """The fields of :class:`flutterlab.identify.observations.Observations` (copies)."""
        return {"V": self.V.copy(), "amplitude": self.amplitude.copy(), "stable": self.stable.copy(),
                "frequency_hz": self.frequency_hz.copy(), "dof": self.dof, "source": self.source, "meta": dict(self.meta)}

    def to_dict(self) -> dict:
        """JSON-able dict of every field (arrays as lists)."""
        d = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}
        return d


def arclength_pseudo_data(branch, k: int = 6, noise: float = 0.05, rng=None, quantity: str = "beta_1C", *,
                          measure: str = "amp", s_range=(0.05, 0.95), v_range=None, system=None,
                          n_dense: int = 2001) -> PseudoData:
    """``k`` noisy observations at stratified random arclengths of a continued branch (thesis §6.5).

    The branch (with stability) is resampled densely on its normalised arclength (``n_dense``
    points, :func:`resample_branch`); ``[s_range[0], s_range[1]]`` (restricted to the part inside
    ``v_range`` when given) is cut into ``k`` equal strata and one arclength is drawn uniformly in
    each (seeded by ``rng``), so the points spread along the whole curve, folds included.  V and the
    amplitude of ``quantity`` are read there, the label is ``mu_max < 1``, and Gaussian noise of
    standard deviation ``noise`` times the value is added to V and to the amplitude independently.
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ParameterError(f"parameter 'k' must be a positive integer, got {k!r}")
    if not (math.isfinite(noise) and noise >= 0):
        raise ParameterError(f"parameter 'noise' must be >= 0, got {noise!r}")
    lo, hi = (float(x) for x in s_range)
    if not (0.0 <= lo < hi <= 1.0):
        raise ParameterError(f"parameter 's_range' must satisfy 0 <= low < high <= 1, got {s_range!r}")
    gen = as_generator(rng)
    rb = resample_branch(branch, n_dense, quantity, measure=measure, kind="linear", system=system)
    if not np.all(np.isfinite(rb.mu_max)):
        raise ParameterError("pseudo data need stability labels: continue the branch with stability")
    grid = rb.s
    ok = (grid >= lo) & (grid <= hi)
    if v_range is not None:
        ok &= (rb.V >= v_range[0]) & (rb.V <= v_range[1])
    if not ok.any():
        raise ParameterError("no part of the branch lies inside s_range/v_range")
    a, b = grid[ok][0], grid[ok][-1]
    edges = np.linspace(a, b, int(k) + 1)
    s = edges[:-1] + gen.random(int(k)) * np.diff(edges)
    Vt = np.interp(s, grid, rb.V)
    At = np.interp(s, grid, rb.amp)
    mu = np.interp(s, grid, rb.mu_max)
    # frequency along the same arclength (from the raw branch when it has omega)
    if hasattr(branch, "omega"):
        Vr, Ar, _ = branch_arrays(branch, quantity, measure, system)
        fr = arclength_features(Vr, Ar, np.asarray(branch.omega, float) / (2 * np.pi), n_dense,
                                V_scale=rb.V_scale, amp_scale=rb.amp_scale, kind="linear")[2]
        f = np.interp(s, grid, fr)
    else:
        f = np.full(s.size, np.nan)
    eV, eA = gen.standard_normal(int(k)), gen.standard_normal(int(k))
    V = Vt * (1.0 + noise * eV)
    A = At * (1.0 + noise * eA)
    params = dict(getattr(branch, "parameters", {}) or {})
    meta = {"noise": noise, "k": int(k), "s_range": [lo, hi], "quantity": quantity, "measure": measure,
            "truth": {key: params[key] for key in ("Kb2", "Kb3") if key in params}}
    src = f"pseudo data: {k} points on {getattr(branch, 'model', 'branch')} ({quantity}), {100 * noise:g} % noise"
    return PseudoData(V, np.abs(A), mu < 1.0, s, Vt, At, f, quantity, float(noise), src, meta)


def tr9_pseudo_data(dataset: int = 1, rng=None, *, k: int = 6, noise: float = 0.05, Kb2=None, Kb3=None,
                    harmonics: int = 12, hopf: int = 1, v_min: float = 150.0, v_max: float = 350.0,
                    stability: str = "hill", return_branch: bool = False, **continuation_options):
    """Thesis §6.5 pseudo data for the TR9 model: dataset 1 on the beta_1C amplitude, 2 on the tip deflection.

    Parameters default to thesis Table 6.2 (dataset 1: Kb2 = -31.32, Kb3 = 590.6; dataset 2:
    -20.04, 379.0); the branch is continued at ``harmonics`` from flutter onset number ``hopf``
    (0: the collective-flap onset at 273.8 m/s, 1 (default): the wing-chord whirl onset at
    296.2 m/s, whose subcritical branch carries the wide stable part; onsets are counted in
    ``[v_min, 450]`` m/s) over ``[v_min, v_max]``.  ``harmonics = 12`` by default: at H = 8 Hill's
    multipliers on the whirl branch are off near its Neimark-Sacker point (set 2: 335.1 m/s at
    H = 8 against 345.8 at H = 12 and ~346.6 m/s from time-domain monodromy), which would mislabel
    the stability of points there.
    Returns a :class:`PseudoData` (and the Branch with ``return_branch``).
    """
    from ..continuation import Continuation
    from ..linear import linear_analysis
    from ..models import get_model

    if dataset not in TR9_DATASETS:
        raise ParameterError(f"parameter 'dataset' must be 1 or 2, got {dataset!r}")
    quantity, kb2, kb3 = TR9_DATASETS[dataset]
    kb2 = kb2 if Kb2 is None else float(Kb2)
    kb3 = kb3 if Kb3 is None else float(Kb3)
    system = get_model("tr9", Kb2=kb2, Kb3=kb3)
    onsets = linear_analysis(system, v_min, max(v_max, 450.0)).onsets
    if not 0 <= hopf < len(onsets):
        raise ParameterError(f"flutter onset {hopf} does not exist ({len(onsets)} onsets in range)")
    opts = dict(v_min=v_min, v_max=v_max, amplitude_max=1.0)
    opts.update(continuation_options)
    br = Continuation(system, harmonics, stability, hopf=onsets[hopf], **opts).run()
    pd = arclength_pseudo_data(br, k=k, noise=noise, rng=rng, quantity=quantity, system=system)
    pd.meta.update({"dataset": dataset, "harmonics": harmonics, "hopf_V": onsets[hopf].V})
    return (pd, br) if return_branch else pd
