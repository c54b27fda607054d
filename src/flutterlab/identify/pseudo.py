"""Pseudo data: LCO observations from a model with known parameters (thesis §6.5).

:func:`pseudo_data` continues the branch of ``system`` from its Hopf point, picks ``k`` LCOs on it
(about half on the unstable part below the fold amplitude and half on the stable part above it,
each at a random amplitude inside its own stratum, emulating CBC data as in thesis Fig. 6.12),
reads their speed, amplitude, stability and frequency from the continued branch, and adds
Gaussian noise of standard deviation ``noise`` times the value to the speed and to the amplitude
(thesis: 5 % "to both the velocity and amplitude measurements").  Seeded by ``rng``.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError
from ..sampling import as_generator
from ..surrogate import monotone_prefix
from .observations import Observations

__all__ = ["pseudo_data"]


def pseudo_data(system, k: int = 8, noise: float = 0.05, rng=None, dof: str = "h", harmonics: int = 5,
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
    if not (math.isfinite(noise) and noise >= 0):
        raise ParameterError(f"parameter 'noise' must be >= 0, got {noise!r}")
    if dof not in sysm.dofs:
        raise ParameterError(f"model {sysm.name!r} has no DoF {dof!r}; DoFs are {', '.join(sysm.dofs)}")
    gen = as_generator(rng)
    if v_max is None:
        la = linear_analysis(sysm, 0.0, 100.0)
        onsets = [c.V for c in la.flutter if c.direction > 0]
        if not onsets:
            raise ParameterError(f"model {sysm.name!r} has no flutter onset below 100 m/s")
        v_max = 1.5 * onsets[0]
    opts = {"max_step": 0.05, "max_points": 300, **continuation_options}
    cont = Continuation(sysm, harmonics, "hill", v_max=v_max, **opts)
    br = cont.run()
    amp = br.measure(measure, dof)
    kk = monotone_prefix(amp)
    V, amp, stable, om = br.V[:kk], amp[:kk], br.stable[:kk], br.omega[:kk]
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
