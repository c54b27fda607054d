"""The run pool of an identification and Algorithm 1's designs (thesis §5.2, Algorithm 1).

:class:`RunPool` keeps every run made (or found in the store) by an identification, with both feature
sets (amplitude grid and arclength, :mod:`flutterlab.identify.features`), in the order the runs were
drawn; :meth:`RunPool.held` gives the runs inside the next boxes (Algorithm 2: runs are held).
:func:`lhs_in_boxes` draws Latin-hypercube designs in one box or in a box per posterior mode, and
:func:`train_in_boxes` is Algorithm 1: increments of ``n_increment`` runs (plus one fixed set of
``n_validation`` comparison runs) added to the held runs until the validation RRMS of the V surrogate
changes by at most ``accuracy``.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from scipy.stats import chi2

from ..errors import ConvergenceError
from ..sampling import latin_hypercube
from ..surrogate import MultiOutputKriging, rrms
from .modes import allocate
from .runs import arclength_branch_features, branch_features

__all__ = ["RunPool", "lhs_in_boxes", "train_in_boxes", "std_upper_bound"]


class RunPool:
    """theta -> ``(theta, (V, logmu) on the amplitude grid, (V, amp, mu_max) along the arclength)``.

    ``grid`` the amplitude grid, ``v_max`` the censoring speed (m/s), ``arc`` the arclength metric
    and cut (``n, V_scale, amp_scale, v_range, amp_max``)."""

    def __init__(self, grid, v_max: float, arc: dict):
        self.grid, self.v_max, self.arc = grid, float(v_max), arc
        self.clear()

    def clear(self):
        self._pool: dict[bytes, tuple] = {}
        self._order: list[bytes] = []

    def add(self, X, results):
        """Pool the branch dicts ``results`` of the runs ``X`` (both feature sets)."""
        a = self.arc
        for x, res in zip(X, results):
            Vg, lm = branch_features(res, self.grid, self.v_max)
            arc = arclength_branch_features(res, a["n"], a["V_scale"], a["amp_scale"], a["v_range"], a["amp_max"])
            k = x.tobytes()
            if k not in self._pool:
                self._order.append(k)
            self._pool[k] = (x.copy(), (Vg, lm), arc)

    def features(self, x, mode) -> tuple:
        """The feature arrays of a pooled run in feature ``mode`` (NaN when not pooled)."""
        e = self._pool.get(np.asarray(x, dtype=float).tobytes())
        return mode.missing() if e is None else mode.select(e)

    def held(self, boxes, mode, d: int):
        """Pooled runs inside any of ``boxes`` with finite features: ``(X (n, d), V (n, g))`` (none while
        the feature ``mode`` is None, i.e. "auto" before the first batch)."""
        if mode is None:
            return np.empty((0, d)), np.empty((0, 0))
        X, V = [], []
        for k in self._order:
            x = self._pool[k][0]
            f = self.features(x, mode)
            inside = any(np.all(x >= lo) and np.all(x <= hi) for lo, hi in boxes)
            if inside and all(np.all(np.isfinite(a)) for a in f):
                X.append(x)
                V.append(f[0])
        if not X:
            return np.empty((0, d)), np.empty((0, mode.n_features))
        return np.array(X), np.array(V)


def lhs_in_boxes(boxes, masses, n_runs: int, gen) -> np.ndarray:
    """Latin-hypercube designs in every box, ``n_runs`` shared out by mass (at least 2 per box)."""
    if len(boxes) == 1:
        return latin_hypercube(boxes[0][0], boxes[0][1], n_runs, gen)
    parts = [latin_hypercube(lo, hi, k, gen) for (lo, hi), k in zip(boxes, allocate(n_runs, masses, 2))]
    return np.vstack(parts)


def train_in_boxes(n, boxes, masses, Xh, Vh, run_batch, gen, settings, accuracy, min_train, max_train,
                   report=None, check_cancel=None, failures=()):
    """Algorithm 1 in the boxes: LHS increments until the validation RRMS settles.

    ``run_batch(X) -> V features (m, g)`` runs (or fetches) a design; ``Xh, Vh`` the held runs.
    Stops when ``|A_i - A_{i-1}| <= accuracy`` has held ``patience`` times in a row and at least
    ``min_train`` new training runs were drawn, or when another increment would exceed
    ``max_train`` training runs (held ones included).  Returns a namespace ``X_train, Y_train, X_val,
    Y_val, surrogate`` (the V Kriging model), ``mean_std`` (per output, over the comparison runs),
    ``history`` and ``status`` ("converged" or "max_train")."""
    st = settings
    d = Xh.shape[1] if Xh.ndim == 2 else len(boxes[0][0])
    N0, nv = int(st.n_increment), int(st.n_validation)
    lo, hi = np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
    Xv = lhs_in_boxes(boxes, masses, nv, gen)
    new = lhs_in_boxes(boxes, masses, N0, gen)
    both = run_batch(np.vstack([Xv, new]))
    Yv, Yn = both[:Xv.shape[0]], both[Xv.shape[0]:]
    Xt = np.vstack([Xh.reshape(-1, d), new])
    Yt = np.vstack([Vh.reshape(-1, Yn.shape[1]), Yn])
    n_new = N0
    seed = int(gen.integers(0, 2**31 - 1))
    prev, streak, history = None, 0, []
    status = "running"
    while True:
        ok = int(np.all(np.isfinite(Yt), axis=1).sum())
        if ok < 2:
            first = failures[0] if failures else "features not finite"
            raise ConvergenceError(f"iteration {n}: only {ok} of {Yt.shape[0]} HBM runs in the box "
                                   f"{lo.tolist()} - {hi.tolist()} gave a usable branch; first failure: {first}")
        model = MultiOutputKriging(bounds=np.vstack([lo, hi]), random_state=seed, nu=st.nu).fit(Xt, Yt)
        mean, std = model.predict(Xv, return_std=True)
        A = rrms(Yv, mean)
        conv = abs(A - prev) if prev is not None else float("nan")
        streak = streak + 1 if (prev is not None and conv <= accuracy) else 0
        with np.errstate(invalid="ignore"):
            mstd = np.nanmean(np.where(np.isfinite(Yv), std, np.nan), axis=0)
        prev = A
        history.append({"n_train": int(Xt.shape[0]), "n_new": int(n_new), "rrms": float(A), "conv": float(conv),
                        "mean_std": float(np.nanmean(mstd))})
        if report is not None:
            report(1.0, f"iteration {n}: surrogate of {Xt.shape[0]} runs, RRMS {A:.4f}")
        if streak >= int(st.patience) and n_new >= min_train:
            status = "converged"
        elif Xt.shape[0] + N0 > max_train:
            status = "max_train"
        if status != "running":
            break
        if check_cancel is not None:
            check_cancel()
        new = lhs_in_boxes(boxes, masses, N0, gen)
        Yn = run_batch(new)
        Xt, Yt = np.vstack([Xt, new]), np.vstack([Yt, Yn])
        n_new += N0
    return SimpleNamespace(X_train=Xt, Y_train=Yt, X_val=Xv, Y_val=Yv, surrogate=model, mean_std=mstd,
                           history=history, status=status)


def std_upper_bound(sigma_i: float, m: int) -> float:
    """95 % upper bound of a std ``sigma_i`` estimated from ``m`` comparison runs (chi-square:
    ``sigma_i sqrt(m / chi2_0.05(m))``; m = 20 gives a factor 1.36, m = 3 a factor 2.92; inf for m = 0)."""
    return sigma_i * math.sqrt(m / chi2.ppf(0.05, m)) if m > 0 else math.inf
