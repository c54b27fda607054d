"""Fixed-length features of a bifurcation branch, for training surrogates.

A continuation run gives a branch of ``N`` points whose length depends on the
step control; a surrogate needs the same ``p`` outputs from every run.  Two
resamplings are offered, both over plain arrays (a ``Branch`` exposes them as
``branch.V``, ``branch.amp[:, dof]``, ``branch.mu_max``):

:func:`amplitude_grid_features` (thesis §4.4, ``V = f(h, theta)``)
    the speed and largest multiplier modulus at fixed LCO amplitudes.  Valid for
    branches whose amplitude grows monotonically from the Hopf point (the
    subcritical rig: V falls to the fold, then rises, while the amplitude keeps
    growing).
:func:`arclength_features` (thesis §6.4)
    speed, amplitude and multiplier at ``n`` equally spaced values of the
    arclength measured in normalised coordinates ``(V / V_scale, amp / amp_scale)``
    and divided by its total, so that runs of one model with different step
    sizes or initial guesses give the same features.

Shapes and units: inputs are 1-D arrays of length N in branch order, point 0 at
the Hopf point; ``V`` in m/s (or the model's speed unit), ``amp`` in the unit of
the chosen DoF (m or rad), ``mu_max`` the dimensionless modulus of the largest
non-trivial Floquet multiplier (> 1 unstable).  Outputs are float arrays of the
grid length; NaN marks a grid value the branch does not reach.
Branch points after the first non-finite value (a failed step) are ignored.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from ..errors import ParameterError, ShapeError

__all__ = ["amplitude_grid_features", "arclength_features", "monotone_prefix"]


def _branch_arrays(V, amp, mu_max, dof=None):
    V = np.asarray(V, dtype=float)
    amp = np.asarray(amp, dtype=float)
    if dof is not None:
        if amp.ndim != 2:
            raise ShapeError(f"with 'dof' given, amp must be 2-D (N, n_dof), got shape {amp.shape}")
        if not (-amp.shape[1] <= int(dof) < amp.shape[1]):
            raise ParameterError(f"parameter 'dof' must index one of the {amp.shape[1]} amplitude columns, got {dof!r}")
        amp = amp[:, int(dof)]
    mu = np.asarray(mu_max, dtype=float)
    for name, a in (("V", V), ("amp", amp), ("mu_max", mu)):
        if a.ndim != 1:
            raise ShapeError(
                f"{name} must be a 1-D array along the branch, got shape {a.shape}"
                + (" (select one DoF column of the amplitude, or pass dof=)" if name == "amp" and a.ndim == 2 else "")
            )
    if not (V.size == amp.size == mu.size):
        raise ShapeError(f"V, amp and mu_max must have the same length, got {V.size}, {amp.size}, {mu.size}")
    # Truncate at the first failed point (non-finite V or amp; mu may be NaN if
    # stability was not computed, it then stays NaN in the features).
    bad = np.flatnonzero(~(np.isfinite(V) & np.isfinite(amp)))
    if bad.size:
        k = int(bad[0])
        V, amp, mu = V[:k], amp[:k], mu[:k]
    return V, amp, mu


def monotone_prefix(amp) -> int:
    """Length of the leading part of ``amp`` that is strictly increasing."""
    a = np.asarray(amp, dtype=float)
    if a.size == 0:
        return 0
    dec = np.flatnonzero(~(np.diff(a) > 0))
    return int(dec[0]) + 1 if dec.size else int(a.size)


def amplitude_grid_features(V, amp, mu_max, grid, *, dof=None):
    """Speed and largest multiplier modulus at fixed amplitudes.

    Parameters
    ----------
    V, amp, mu_max : array (N,)
        Branch speed, amplitude of one DoF, largest multiplier modulus; point 0
        is the Hopf point.
    grid : array (g,)
        Amplitudes at which to read the branch, same unit as ``amp``.
    dof : int, optional
        If given, ``amp`` is (N, n_dof) and column ``dof`` is used.

    Returns
    -------
    V_grid, mu_grid : arrays (g,)
        Linear interpolation in amplitude along the leading part of the branch
        on which the amplitude strictly increases (the rest, after an amplitude
        turning point, is not used).  Grid amplitudes outside
        ``[amp[0], max amp of that part]`` give NaN.
    """
    V, amp, mu = _branch_arrays(V, amp, mu_max, dof)
    g = np.asarray(grid, dtype=float)
    if g.ndim != 1:
        raise ShapeError(f"grid must be 1-D, got shape {g.shape}")
    if not np.all(np.isfinite(g)):
        raise ParameterError("parameter 'grid' must be finite")
    out_V = np.full(g.shape, np.nan)
    out_mu = np.full(g.shape, np.nan)
    k = monotone_prefix(amp)
    if k == 0:
        return out_V, out_mu
    a, v, m = amp[:k], V[:k], mu[:k]
    inside = (g >= a[0]) & (g <= a[-1])
    if k == 1:
        inside &= g == a[0]
    if np.any(inside):
        out_V[inside] = np.interp(g[inside], a, v)
        out_mu[inside] = np.interp(g[inside], a, m)
    return out_V, out_mu


def arclength_features(
    V, amp, mu_max, n: int = 50, *, V_scale=None, amp_scale=None, kind: str = "cubic", dof=None
):
    """Resample a branch at ``n`` equally spaced values of normalised arclength.

    The arclength is the cumulative chord length of the polyline
    ``(V / V_scale, amp / amp_scale)``, divided by its total, so ``s`` runs
    from 0 (Hopf point) to 1 (last branch point).  Each of ``V``, ``amp`` and
    ``mu_max`` is then interpolated over ``s`` with a not-a-knot cubic spline
    (``kind="cubic"``, as in the thesis) or linearly (``kind="linear"``) and read
    at ``s = linspace(0, 1, n)``.

    Parameters
    ----------
    V, amp, mu_max : array (N,)
    n : int
        Number of output points, >= 2.
    V_scale, amp_scale : float or None
        Normalising scales; ``None`` -> the range (max - min) of the branch's
        own ``V`` / ``amp`` (1 if the range is zero).  Pass fixed values (e.g. the
        prior's typical flutter speed and the amplitude of interest) to compare
        branches of different parameters on one scale.
    kind : {"cubic", "linear"}
    dof : int, optional
        If given, ``amp`` is (N, n_dof) and column ``dof`` is used.

    Returns
    -------
    V_s, amp_s, mu_s : arrays (n,)
        All NaN if the branch has fewer than 2 distinct points.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ParameterError(f"parameter 'n' must be an integer >= 2, got {n!r}")
    if kind not in ("cubic", "linear"):
        raise ParameterError(f"parameter 'kind' must be 'cubic' or 'linear', got {kind!r}")
    V, amp, mu = _branch_arrays(V, amp, mu_max, dof)
    nan = np.full(int(n), np.nan)
    if V.size < 2:
        return nan.copy(), nan.copy(), nan.copy()

    def _scale(x, given, name):
        if given is None:
            r = float(np.ptp(x))
            return r if r > 0 else 1.0
        val = float(given)
        if not (np.isfinite(val) and val > 0):
            raise ParameterError(f"parameter {name!r} must be positive and finite, got {given!r}")
        return val

    sv = _scale(V, V_scale, "V_scale")
    sa = _scale(amp, amp_scale, "amp_scale")
    seg = np.hypot(np.diff(V) / sv, np.diff(amp) / sa)
    keep = np.concatenate(([True], seg > 1e-14 * max(1.0, seg.max(initial=0.0))))
    s = np.concatenate(([0.0], np.cumsum(seg)))[keep]
    V, amp, mu = V[keep], amp[keep], mu[keep]
    if s.size < 2 or s[-1] <= 0:
        return nan.copy(), nan.copy(), nan.copy()
    s = s / s[-1]
    t = np.linspace(0.0, 1.0, int(n))

    def _resample(y):
        ok = np.isfinite(y)
        if ok.sum() < 2:
            return np.full(t.shape, np.nan)
        ss, yy = s[ok], y[ok]
        if kind == "linear" or ss.size < 4:
            out = np.interp(t, ss, yy, left=np.nan, right=np.nan)
        else:
            out = CubicSpline(ss, yy, bc_type="not-a-knot", extrapolate=False)(t)
        return np.asarray(out, dtype=float)

    return _resample(V), _resample(amp), _resample(mu)
