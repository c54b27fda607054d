"""Separated posterior modes and the union-of-boxes prior of IDB / PIDB (issue #14).

:func:`find_modes` splits a (weighted) posterior sample into separated modes: the distinct samples,
scaled by the width of the box they were drawn in, are linked when closer than ``link`` times the
median distance to their ``k``-th nearest neighbour (single linkage, so a curved ridge of roughly
constant density stays one mode while a valley whose density falls below about ``1 / link^d`` of
the typical one separates two).  Clusters with at least ``min_mass`` of the weight are modes;
smaller ones (tails, stragglers) join the nearest mode.  Each :class:`Mode` has its mass, mean,
std and 95 % equal-tailed interval.

:class:`BoxUnion` is the uniform prior on a union of boxes (one per mode), the prior of an
iteration that trains around every mode; its volume is exact (inclusion-exclusion).
:func:`allocate` shares runs out by mass.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial import cKDTree

from ..errors import ParameterError
from ..inference import Posterior

__all__ = ["Mode", "find_modes", "BoxUnion", "allocate", "mode_posterior", "name_mirror_images"]


@dataclass
class Mode:
    """One separated mode: ``mass`` (fraction of the posterior weight), ``mean``, ``std``, ``ci95_low``,
    ``ci95_high`` (d,) in the parameters' units; ``members`` the sample indices (not serialised)."""

    mass: float
    mean: np.ndarray
    std: np.ndarray
    ci95_low: np.ndarray
    ci95_high: np.ndarray
    members: np.ndarray

    def to_dict(self, names) -> dict:
        return {"mass": float(self.mass),
                "mean": {n: float(v) for n, v in zip(names, self.mean)},
                "std": {n: float(v) for n, v in zip(names, self.std)},
                "ci95": {n: [float(a), float(b)] for n, a, b in zip(names, self.ci95_low, self.ci95_high)}}


def mode_posterior(post: Posterior, members) -> Posterior:
    """The posterior restricted to the samples ``members`` (weights renormalised)."""
    members = np.asarray(members, dtype=int)
    w = post._w()[members]
    return Posterior(samples=post.samples[members], weights=w / w.sum(), method=post.method, names=post.names)


def find_modes(post: Posterior, lower, upper, min_mass: float = 0.05, k: int = 10, link: float = 3.0,
               max_points: int = 3000, rng=0) -> list[Mode]:
    """Separated modes of ``post`` (see the module docstring), heaviest first.

    ``lower, upper`` (d,) the box the samples come from (distances are in box widths); ``max_points``
    distinct samples at most (a seeded weighted subsample beyond that; every sample is then assigned
    to the mode of its nearest kept sample)."""
    x = np.asarray(post.samples, dtype=float)
    w = post._w()
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    scale = np.where(hi > lo, hi - lo, 1.0)
    z = (x - lo) / scale
    # distinct samples with their total weight
    uz, inv = np.unique(np.round(z, 12), axis=0, return_inverse=True)
    inv = inv.ravel()
    uw = np.bincount(inv, weights=w, minlength=uz.shape[0])
    if uz.shape[0] > max_points:
        gen = np.random.default_rng(rng)
        keep = gen.choice(uz.shape[0], size=max_points, replace=False, p=uw / uw.sum())
        kz = uz[keep]
    else:
        kz = uz
    if kz.shape[0] < 2 * k:
        labels_k = np.zeros(kz.shape[0], dtype=int)
    else:
        tree = cKDTree(kz)
        dk = tree.query(kz, k=k + 1)[0][:, -1]
        r = link * float(np.median(dk))
        Z = linkage(kz, method="single")
        labels_k = fcluster(Z, t=r, criterion="distance") - 1
    # every distinct sample -> label of its nearest kept sample
    if kz is uz:
        lab_u = labels_k
    else:
        lab_u = labels_k[cKDTree(kz).query(uz)[1]]
    mass = np.bincount(lab_u, weights=uw) / uw.sum()
    big = np.flatnonzero(mass >= min_mass)
    if big.size == 0:
        big = np.array([int(np.argmax(mass))])
    if big.size < mass.size:  # small clusters join the nearest big one
        bigset = set(big.tolist())
        centres = {}
        for b in big:
            centres[b] = cKDTree(uz[lab_u == b])
        for c in range(mass.size):
            if c in bigset:
                continue
            sel = lab_u == c
            if not sel.any():
                continue
            dists = [centres[b].query(uz[sel])[0].min() for b in big]
            lab_u[sel] = big[int(np.argmin(dists))]
    lab = lab_u[inv]
    modes = []
    for b in big:
        members = np.flatnonzero(lab == b)
        mp = mode_posterior(post, members)
        lo95, hi95 = mp.interval(0.95)
        modes.append(Mode(float(w[members].sum() / w.sum()), mp.mean(), mp.std() if members.size > 1 else
                          np.zeros(x.shape[1]), lo95, hi95, members))
    # heaviest first; masses equal to 1e-6 (mirror images under a symmetry: 0.5 and 0.5 up to rounding) are
    # ordered by their means, largest first, so that rounding-level changes cannot swap them
    modes.sort(key=lambda m: (-round(m.mass, 6), [-float(v) for v in np.ravel(m.mean)]))
    return modes


def allocate(n: int, masses, minimum: int = 1) -> list[int]:
    """Share ``n`` runs out in proportion to ``masses`` (largest remainders), then raise any share below
    ``minimum`` to it, taking the runs from the largest shares (total ``max(n, minimum * len(masses))``)."""
    m = np.asarray(masses, dtype=float)
    m = m / m.sum()
    k = m.size
    n = max(int(n), minimum * k)
    share = m * n
    out = np.floor(share).astype(int)
    for j in np.argsort(-(share - out))[:n - int(out.sum())]:
        out[j] += 1
    while np.any(out < minimum):
        j = int(np.argmin(out))
        out[j] += 1
        out[int(np.argmax(out))] -= 1
    return out.tolist()


class BoxUnion:
    """Uniform prior on the union of boxes ``[(lower, upper), ...]`` (the prior interface of
    :mod:`flutterlab.inference.priors`: ``dim, names, sample, logpdf, contains, mean, cov``)."""

    def __init__(self, boxes, names=None):
        if not boxes:
            raise ParameterError("BoxUnion needs at least one box")
        self.boxes = [(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)) for lo, hi in boxes]
        d = self.boxes[0][0].size
        for lo, hi in self.boxes:
            if lo.shape != (d,) or hi.shape != (d,) or not np.all(hi > lo):
                raise ParameterError(f"BoxUnion: every box needs lower < upper of dimension {d}")
        self.dim = d
        self.names = tuple(names) if names is not None else tuple(f"theta{i}" for i in range(d))
        self.lower = np.min([b[0] for b in self.boxes], axis=0)
        self.upper = np.max([b[1] for b in self.boxes], axis=0)
        self._vols = np.array([np.prod(hi - lo) for lo, hi in self.boxes])
        self._logvol = math.log(self.volume())

    def volume(self) -> float:
        """Exact volume of the union (inclusion-exclusion over intersections; boxes <= 12)."""
        k = len(self.boxes)
        if k > 12:
            raise ParameterError("BoxUnion volume: at most 12 boxes")
        total = 0.0
        for r in range(1, k + 1):
            for combo in itertools.combinations(range(k), r):
                lo = np.max([self.boxes[i][0] for i in combo], axis=0)
                hi = np.min([self.boxes[i][1] for i in combo], axis=0)
                if np.all(hi > lo):
                    total += (-1) ** (r + 1) * float(np.prod(hi - lo))
        return total

    @property
    def log_volume(self) -> float:
        return self._logvol

    def _count(self, t):
        return sum(np.all((t >= lo) & (t <= hi), axis=1).astype(int) for lo, hi in self.boxes)

    def contains(self, theta):
        t = np.atleast_2d(np.asarray(theta, dtype=float))
        return self._count(t) > 0

    def logpdf(self, theta):
        t = np.atleast_2d(np.asarray(theta, dtype=float))
        return np.where(self.contains(t), -self._logvol, -np.inf)

    def sample(self, n: int, rng=None):
        """``n`` uniform draws on the union (box by volume, then accepted with 1 / boxes containing it)."""
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        out = np.empty((0, self.dim))
        p = self._vols / self._vols.sum()
        while out.shape[0] < n:
            m = max(2 * (n - out.shape[0]), 16)
            idx = gen.choice(len(self.boxes), size=m, p=p)
            lo = np.array([self.boxes[i][0] for i in idx])
            hi = np.array([self.boxes[i][1] for i in idx])
            t = lo + (hi - lo) * gen.random((m, self.dim))
            acc = gen.random(m) < 1.0 / self._count(t)
            out = np.vstack([out, t[acc]])
        return out[:n]

    def mean(self):
        return self.sample(4000, np.random.default_rng(0)).mean(axis=0)

    def cov(self):
        return np.atleast_2d(np.cov(self.sample(4000, np.random.default_rng(0)).T))


def name_mirror_images(mode_dicts: list, symmetry, names) -> list:
    """Mark each mode dict whose mean maps onto another's under ``symmetry`` (within 2 std) with
    ``mirror_image_of`` (1-based index of that mode); returns ``mode_dicts``."""
    if symmetry is None or len(mode_dicts) < 2:
        return mode_dicts
    for i, a_ in enumerate(mode_dicts):
        m_a = symmetry.apply([a_["mean"][nm] for nm in names])
        for j, b_ in enumerate(mode_dicts):
            m_b = np.array([b_["mean"][nm] for nm in names])
            sd = np.array([max(a_["std"][nm], b_["std"][nm], 1e-12) for nm in names])
            if i != j and np.all(np.abs(m_a - m_b) <= 2.0 * sd):
                a_["mirror_image_of"] = j + 1
    return mode_dicts
