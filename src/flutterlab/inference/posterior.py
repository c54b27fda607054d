"""The result of every sampler: a (weighted) sample of the posterior with its evidence and diagnostics."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataFileError, ParameterError, ShapeError
from ..serialize import jsonable
from ._common import as_rng, kish_ess, systematic_resample

__all__ = ["Posterior"]


@dataclass
class Posterior:
    """A posterior sample.

    Attributes
    ----------
    samples
        ``(n, d)`` array of parameter vectors.
    weights
        ``(n,)`` normalised importance weights, or ``None`` for an equally weighted sample.
    log_evidence
        Estimate of ``log P(z)`` (nats), or ``None`` where the method does not provide one.
    log_evidence_error
        Standard error of ``log_evidence`` (nats), or ``None`` where undefined.
    n_evaluations
        Rows of the likelihood evaluated (proposals outside the prior support are not evaluated).
    acceptance_rates
        Metropolis acceptance rate per stage (TMCMC, SMC) or per chain (MCMC).
    diagnostics
        Method-specific details: ``status`` (``"completed"`` or ``"cancelled"``), ``message``,
        ``wall_time`` (s), ``ess``, and e.g. ``betas`` (tempering schedule), ``proposal_scales``,
        ``n_steps`` (MH steps per stage), ``log_evidence_tempering`` ...
    method
        ``"mcmc"``, ``"tmcmc"`` or ``"smc"``.
    names
        Parameter names (length ``d``).
    """

    samples: np.ndarray
    weights: np.ndarray | None = None
    log_evidence: float | None = None
    log_evidence_error: float | None = None
    n_evaluations: int = 0
    acceptance_rates: list = field(default_factory=list)
    diagnostics: dict = field(default_factory=dict)
    method: str = ""
    names: tuple = ()

    def __post_init__(self):
        self.samples = np.asarray(self.samples, dtype=float)
        if self.samples.ndim != 2:
            raise ShapeError(f"samples must have shape (n, d), got {self.samples.shape}")
        n, d = self.samples.shape
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=float)
            if w.shape != (n,):
                raise ShapeError(f"weights must have shape ({n},), got {w.shape}")
            if not np.all(np.isfinite(w)) or np.any(w < 0) or (n and w.sum() <= 0):
                raise ParameterError("weights must be finite, non-negative and not all zero")
            self.weights = w / w.sum() if n else w
        if not self.names:
            self.names = tuple(f"theta{i}" for i in range(d))
        self.names = tuple(self.names)
        if len(self.names) != d:
            raise ShapeError(f"names must have {d} entries, got {len(self.names)}")

    # ------------------------------------------------------------------ basic moments
    @property
    def dim(self) -> int:
        return self.samples.shape[1]

    def __len__(self) -> int:
        return self.samples.shape[0]

    def _w(self) -> np.ndarray:
        n = self.samples.shape[0]
        if n == 0:
            raise ParameterError("the posterior holds no samples")
        return np.full(n, 1.0 / n) if self.weights is None else self.weights

    def mean(self) -> np.ndarray:
        """Weighted mean, shape ``(d,)``."""
        return self._w() @ self.samples

    def cov(self) -> np.ndarray:
        """Weighted covariance, shape ``(d, d)`` (unbiased for equal weights)."""
        w = self._w()
        xc = self.samples - w @ self.samples
        c = (xc * w[:, None]).T @ xc
        denom = 1.0 - np.sum(w * w)
        return c / denom if denom > 1e-12 else c

    def std(self) -> np.ndarray:
        """Weighted standard deviation, shape ``(d,)``."""
        return np.sqrt(np.diag(self.cov()))

    def quantile(self, q) -> np.ndarray:
        """Weighted quantiles per parameter: shape ``(d,)`` for scalar ``q``, ``(len(q), d)`` otherwise.

        The weighted empirical CDF is interpolated linearly between the midpoints of the sample
        weights (for equal weights this is Hazen's rule)."""
        qa = np.asarray(q, dtype=float)
        if not np.all((qa >= 0) & (qa <= 1)):
            raise ParameterError(f"quantile levels must lie in [0, 1], got {q!r}")
        w = self._w()
        out = np.empty((qa.size, self.dim))
        for j in range(self.dim):
            order = np.argsort(self.samples[:, j], kind="stable")
            x = self.samples[order, j]
            c = np.cumsum(w[order]) - 0.5 * w[order]
            out[:, j] = np.interp(qa.ravel(), c, x)
        return out[0] if qa.ndim == 0 else out

    def interval(self, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """Equal-tailed credible interval ``(lower, upper)``, each of shape ``(d,)``."""
        if not (0 < level < 1):
            raise ParameterError(f"interval level must lie in (0, 1), got {level!r}")
        a = 0.5 * (1.0 - level)
        qs = self.quantile([a, 1.0 - a])
        return qs[0], qs[1]

    def ess(self) -> float:
        """Effective sample size.

        For MCMC the autocorrelation-based ESS (smallest over parameters, ``diagnostics["ess"]``);
        for weighted samples the Kish ESS ``(sum w)^2 / sum w^2`` of the weights (``n`` if unweighted)."""
        e = self.diagnostics.get("ess")
        if self.method == "mcmc" and e is not None:
            return float(np.min(np.atleast_1d(e)))
        if self.weights is None:
            return float(self.samples.shape[0])
        return kish_ess(self.weights)

    def resample(self, n: int | None = None, rng=None) -> np.ndarray:
        """``n`` equally weighted draws (systematic resampling of the weights), shape ``(n, d)``."""
        rng = as_rng(rng)
        n = self.samples.shape[0] if n is None else int(n)
        if n < 0:
            raise ParameterError(f"parameter 'n' must be non-negative, got {n!r}")
        idx = systematic_resample(self._w(), n, rng)
        return self.samples[rng.permutation(idx)]

    # ------------------------------------------------------------------ I/O
    def summary(self) -> dict:
        """Mean, std and 95 % interval per parameter plus evidence and cost (a small dict)."""
        lo, hi = self.interval(0.95)
        return {
            "method": self.method,
            "parameters": {nm: {"mean": float(m), "std": float(s), "q2.5": float(a), "q97.5": float(b)}
                           for nm, m, s, a, b in zip(self.names, self.mean(), self.std(), lo, hi)},
            "log_evidence": self.log_evidence,
            "log_evidence_error": self.log_evidence_error,
            "n_evaluations": self.n_evaluations,
            "ess": self.ess(),
        }

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (arrays as nested lists, infinities as strings)."""
        return jsonable({
            "method": self.method,
            "names": list(self.names),
            "samples": self.samples,
            "weights": self.weights,
            "log_evidence": self.log_evidence,
            "log_evidence_error": self.log_evidence_error,
            "n_evaluations": self.n_evaluations,
            "acceptance_rates": self.acceptance_rates,
            "diagnostics": self.diagnostics,
        })

    @classmethod
    def from_dict(cls, d: dict) -> "Posterior":
        """Inverse of :meth:`to_dict`."""
        try:
            samples = np.asarray(d["samples"], dtype=float)
        except KeyError as exc:
            raise ParameterError("posterior dict lacks key 'samples'") from exc
        if samples.ndim == 1 and samples.size == 0:
            samples = samples.reshape(0, len(d.get("names", [])))
        w = d.get("weights")
        return cls(samples=samples, weights=None if w is None else np.asarray(w, dtype=float),
                   log_evidence=d.get("log_evidence"), log_evidence_error=d.get("log_evidence_error"),
                   n_evaluations=int(d.get("n_evaluations", 0)), acceptance_rates=list(d.get("acceptance_rates", [])),
                   diagnostics=dict(d.get("diagnostics", {})), method=d.get("method", ""),
                   names=tuple(d.get("names", ())))

    def to_json(self, path) -> None:
        Path(path).write_text(json.dumps(self.to_dict()))

    @classmethod
    def from_json(cls, path) -> "Posterior":
        return cls.from_dict(json.loads(Path(path).read_text()))

    def to_csv(self, path) -> None:
        """Write one row per sample: columns ``names..., weight`` (weight ``1/n`` when unweighted)."""
        w = self._w() if self.samples.shape[0] else np.empty(0)
        with open(path, "w", newline="") as fh:
            wr = csv.writer(fh)
            wr.writerow(list(self.names) + ["weight"])
            for row, wi in zip(self.samples, w):
                wr.writerow([repr(float(v)) for v in row] + [repr(float(wi))])

    @classmethod
    def from_csv(cls, path, method: str = "") -> "Posterior":
        """Read a file written by :meth:`to_csv` (evidence and diagnostics are not in the CSV)."""
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        if not rows or rows[0][-1:] != ["weight"]:
            raise DataFileError(f"{path}: line 1 must be a header ending with 'weight'")
        names = tuple(rows[0][:-1])
        data = []
        for i, r in enumerate(rows[1:], start=2):
            if len(r) != len(names) + 1:
                raise DataFileError(f"{path}: line {i} has {len(r)} fields, expected {len(names) + 1}")
            try:
                data.append([float(v) for v in r])
            except ValueError as exc:
                raise DataFileError(f"{path}: line {i} has a non-numeric field") from exc
        arr = np.asarray(data, dtype=float).reshape(-1, len(names) + 1)
        return cls(samples=arr[:, :-1], weights=arr[:, -1] if arr.shape[0] else None, method=method, names=names)

    def __repr__(self) -> str:
        ev = "None" if self.log_evidence is None else f"{self.log_evidence:.4f}"
        return (f"Posterior(method={self.method!r}, n={self.samples.shape[0]}, d={self.dim}, "
                f"log_evidence={ev}, n_evaluations={self.n_evaluations})")
