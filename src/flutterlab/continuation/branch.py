"""A branch of LCOs as a result value: arrays per point, special points, status; CSV/JSON I/O.

Amplitude words (design conventions): ``a1`` first-harmonic amplitude ``sqrt(c_1^2 + s_1^2)``,
``amp`` half peak-to-peak of the reconstructed signal, ``max``/``min`` its extremes; all per
second-order DoF, in the DoF's units (m, rad).  V in m/s, omega in rad/s, s the scaled
pseudo-arclength (dimensionless).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..hbm.fourier import evaluate
from ..serialize import dumps, float_from_json, write_csv

__all__ = ["BranchPoint", "Branch", "LazyMeasures", "signal_measures"]


@lru_cache(maxsize=32)
def _synthesis(harmonics: int, n_samples: int) -> np.ndarray:
    theta = 2.0 * np.pi * np.arange(n_samples) / n_samples
    E = evaluate(np.eye(2 * harmonics + 1), theta)  # (n_samples, 2H+1)
    E.setflags(write=False)
    return E


def signal_measures(X: np.ndarray, n_dof: int, n_samples: int = 256) -> dict[str, np.ndarray]:
    """a1, amp, max, min of every displacement DoF from full-state real coefficients (2H+1, 2N).

    The extremes are found on ``n_samples`` phases and refined by a parabola through the
    sampled extreme and its neighbours (relative error ~ (2 pi H / n)^4 / 100 for smooth signals,
    below 1e-7 for H = 8 at the default 256 samples).
    """
    disp = X[:, n_dof:2 * n_dof]  # aerodynamic states (after the displacements) are not DoFs
    H = (X.shape[0] - 1) // 2
    a1 = np.hypot(disp[1], disp[2]) if H >= 1 else np.zeros(n_dof)
    x = _synthesis(H, n_samples) @ disp  # (ns, N)
    ext = _refine_extremes(np.concatenate([x, -x], axis=1))  # maxima and minima in one pass
    out_max, out_min = ext[:n_dof], -ext[n_dof:]
    return {"a1": a1, "amp": 0.5 * (out_max - out_min), "max": out_max, "min": out_min}


class LazyMeasures(Mapping):
    """The :func:`signal_measures` of a point's full state, computed on first access (a read-only
    mapping; continuation runs that never look at the extremes do not pay for them)."""

    __slots__ = ("_states", "_n_dof", "_values")

    def __init__(self, states: np.ndarray, n_dof: int):
        self._states, self._n_dof, self._values = states, int(n_dof), None

    def _get(self) -> dict:
        if self._values is None:
            self._values = signal_measures(self._states, self._n_dof)
        return self._values

    def __getitem__(self, key):
        return self._get()[key]

    def __iter__(self):
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())


def _refine_extremes(x: np.ndarray) -> np.ndarray:
    """Parabolic refinement of the column maxima of periodic samples x (ns, N)."""
    ns = x.shape[0]
    i = np.argmax(x, axis=0)
    cols = np.arange(x.shape[1])
    ym, y0, yp = x[(i - 1) % ns, cols], x[i, cols], x[(i + 1) % ns, cols]
    den = ym - 2 * y0 + yp
    safe = np.where(den == 0, 1.0, den)
    d = np.where(den == 0, 0.0, 0.5 * (ym - yp) / safe)
    return y0 - 0.25 * (ym - yp) * d


@dataclass
class BranchPoint:
    """One converged LCO.

    ``coefficients`` (2H+1, m) of the nonlinear DoFs, ``states`` (2H+1, 2N) of the full state
    (real Fourier coefficients, harmonic-major), ``floquet`` a
    :class:`flutterlab.stability.Floquet` or None, ``kind`` ``"regular"``, ``"hopf-start"``,
    ``"fold"`` or ``"stability-change"``.
    """

    s: float
    V: float
    omega: float
    coefficients: np.ndarray
    states: np.ndarray
    measures: dict
    floquet: object = None
    newton_iterations: int = 0
    kind: str = "regular"
    tangent_V: float = float("nan")

    @property
    def frequency_hz(self) -> float:
        return self.omega / (2 * np.pi)

    @property
    def period(self) -> float:
        return 2 * np.pi / self.omega

    @property
    def mu_max(self) -> float:
        return self.floquet.mu_max if self.floquet is not None else float("nan")

    @property
    def stable(self):
        return self.floquet.stable if self.floquet is not None else None

    def initial_state(self) -> np.ndarray:
        """Full state X(t=0) (2N,) of the reconstructed orbit."""
        return evaluate(self.states, np.array([0.0]))[0]


@dataclass
class Branch:
    """A continued branch of LCOs with its special points and how the run ended.

    ``status`` is one of ``"v_max reached"``, ``"v_min reached"``, ``"amplitude limit"``,
    ``"max points"``, ``"returned to equilibrium"``, ``"cancelled"``, ``"failed"``; ``message``
    says why in words.  ``hopf`` holds the linear flutter point the branch started from,
    ``folds`` and ``stability_changes`` the refined special points (dicts with V, omega, s,
    a1_<dof>, and for stability changes the kind and crossing multiplier).
    """

    model: str
    dofs: tuple
    nonlinear_dofs: tuple
    harmonics: int
    n_time: int
    stability: str
    parameters: dict
    points: list = field(default_factory=list)
    hopf: list = field(default_factory=list)
    folds: list = field(default_factory=list)
    stability_changes: list = field(default_factory=list)
    status: str = "running"
    message: str = ""
    wall_time_s: float = 0.0
    timings: dict = field(default_factory=dict)
    units: dict = field(default_factory=dict)  # the model's units table (flutterlab.models.units.Units.to_dict)

    # ---------------------------------------------------------------- arrays
    def __len__(self) -> int:
        return len(self.points)

    def _arr(self, name):
        return np.array([getattr(p, name) for p in self.points], dtype=float)

    @property
    def s(self):
        return self._arr("s")

    @property
    def V(self):
        return self._arr("V")

    @property
    def omega(self):
        return self._arr("omega")

    @property
    def mu_max(self):
        return self._arr("mu_max")

    @property
    def stable(self) -> np.ndarray:
        """Boolean array (False where stability was not computed: see :attr:`stable_known`)."""
        return np.array([bool(p.stable) for p in self.points], dtype=bool)

    @property
    def stable_known(self) -> np.ndarray:
        """Boolean array: True where the point's stability was computed (its multipliers exist)."""
        return np.array([p.stable is not None for p in self.points], dtype=bool)

    @property
    def kinds(self) -> list:
        return [p.kind for p in self.points]

    def measure(self, name: str, dof: str) -> np.ndarray:
        """``a1``, ``amp``, ``max`` or ``min`` of DoF ``dof`` along the branch."""
        if name not in ("a1", "amp", "max", "min"):
            raise KeyError(f"unknown measure {name!r}; use a1, amp, max or min")
        j = self.dofs.index(dof)
        return np.array([p.measures[name][j] for p in self.points], dtype=float)

    def multipliers(self) -> np.ndarray:
        """``(P, 2N)`` complex Floquet multipliers (NaN where not computed)."""
        sizes = [len(p.floquet.multipliers) for p in self.points if p.floquet is not None]
        n = sizes[0] if sizes else 2 * len(self.dofs)  # the state size (aerodynamic states included)
        out = np.full((len(self.points), n), np.nan + 0j)
        for i, p in enumerate(self.points):
            if p.floquet is not None:
                out[i] = p.floquet.multipliers
        return out

    @property
    def coefficients(self) -> np.ndarray:
        return np.array([p.coefficients for p in self.points])

    # ---------------------------------------------------------------- tables
    def to_table(self) -> dict[str, np.ndarray]:
        """Columns of ``branch.csv``: s, V, omega, stable, mu_max, a1_/amp_/max_/min_<dof>, kind."""
        cols = {"s": self.s, "V": self.V, "omega": self.omega,
                "stable": np.array([("" if p.stable is None else int(p.stable)) for p in self.points], dtype=object),
                "mu_max": self.mu_max}
        for d in self.dofs:
            for name in ("a1", "amp", "max", "min"):
                cols[f"{name}_{d}"] = self.measure(name, d)
        cols["kind"] = np.array(self.kinds, dtype=object)
        return cols

    def to_csv(self, path) -> Path:
        """Write :meth:`to_table` as ``branch.csv`` (:func:`flutterlab.serialize.write_csv`: NaN blank)."""
        table = self.to_table()
        keys = list(table)
        return write_csv(path, keys, ([table[k][i] for k in keys] for i in range(len(self.points))))

    # ---------------------------------------------------------------- labels
    def labels(self) -> list[dict]:
        """AUTO-style labels of the branch's special points, in continuation order.

        ``HB1`` the Hopf start, ``LP<k>`` folds (limit points of cycles), ``PD<k>`` period
        doublings, ``TR<k>`` Neimark-Sacker (torus) points, ``BP<k>`` branch points; each a dict
        ``{"label", "index" (into points), "kind", "V", "omega"}``.  A fold that is also the
        stability change of a saddle-node keeps its ``LP`` label.
        """
        prefix = {"period-doubling": "PD", "Neimark-Sacker": "TR", "branch-point": "BP", "fold": "LP"}
        sc = {round(float(r["V"]), 10): r.get("kind", "") for r in self.stability_changes}
        count: dict[str, int] = {}
        out = []
        for i, p in enumerate(self.points):
            if p.kind == "hopf-start":
                code = "HB"
            elif p.kind == "fold":
                code = "LP"
            elif p.kind == "stability-change":
                code = prefix.get(sc.get(round(float(p.V), 10), ""), "SC")
            else:
                continue
            count[code] = count.get(code, 0) + 1
            out.append({"label": f"{code}{count[code]}", "index": i, "kind": p.kind, "V": float(p.V),
                        "omega": float(p.omega)})
        return out

    def point_by_label(self, label: str) -> BranchPoint:
        """The point labelled ``label`` (see :meth:`labels`); ParameterError naming the known labels."""
        from ..errors import ParameterError

        lab = str(label).strip().upper()
        for rec in self.labels():
            if rec["label"] == lab:
                return self.points[rec["index"]]
        known = ", ".join(r["label"] for r in self.labels()) or "none"
        raise ParameterError(f"no point labelled {str(label)[:40]!r} on the branch; labels: {known}")

    def special_point(self, p: BranchPoint) -> dict:
        d = {"V": p.V, "omega": p.omega, "s": p.s}
        for j, dof in enumerate(self.dofs):
            d[f"a1_{dof}"] = float(p.measures["a1"][j])
            d[f"amp_{dof}"] = float(p.measures["amp"][j])
        return d

    def summary(self) -> dict:
        """The ``summary.json`` record."""
        return {
            "model": self.model,
            "dofs": list(self.dofs),
            "nonlinear_dofs": list(self.nonlinear_dofs),
            "status": self.status,
            "message": self.message,
            "hopf": self.hopf,
            "folds": self.folds,
            "stability_changes": self.stability_changes,
            "labels": self.labels(),
            "n_points": len(self.points),
            "harmonics": self.harmonics,
            "n_time": self.n_time,
            "stability": self.stability,
            "parameters": self.parameters,
            "wall_time_s": self.wall_time_s,
            "timings": self.timings,
            "units": self.units or {"system": "SI", "speed": "m/s", "time": "s", "angular_frequency": "rad/s"},
        }

    def column_units(self, units: dict | None = None) -> dict:
        """Unit of every ``branch.csv`` column; ``units`` maps DoF names to their units (e.g. ``System.units``)."""
        units = units or {}
        out = {"s": "1 (scaled arclength)", "V": "m/s", "omega": "rad/s",
               "stable": "1 stable, 0 unstable, blank not computed", "mu_max": "1 (largest non-trivial |multiplier|)"}
        for d in self.dofs:
            for name in ("a1", "amp", "max", "min"):
                out[f"{name}_{d}"] = units.get(d, "")
        out["kind"] = "point kind (regular, hopf, fold, ...)"
        return out

    def save(self, directory, units: dict | None = None) -> Path:
        """Write ``branch.csv``, ``summary.json`` (with the ``columns`` units of the CSV, ``units`` mapping
        DoF names to units, and the provenance) and ``branch.npz`` (all coefficients and multipliers)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        self.to_csv(d / "branch.csv")
        from ..provenance import stamp

        summ = stamp(self.summary())
        summ["columns"] = self.column_units(units)
        (d / "summary.json").write_text(dumps(summ, indent=2))
        np.savez_compressed(
            d / "branch.npz",
            s=self.s, V=self.V, omega=self.omega,
            coefficients=self.coefficients if self.points else np.zeros((0,)),
            states=np.array([p.states for p in self.points]) if self.points else np.zeros((0,)),
            multipliers=self.multipliers(),
            trivial=np.array([p.floquet.trivial_index if p.floquet is not None else -1 for p in self.points]),
            iterations=np.array([p.newton_iterations for p in self.points]),
            tangent_V=np.array([p.tangent_V for p in self.points]),
            kinds=np.array(self.kinds, dtype=str),
            labels=_point_labels(self),
        )
        return d

    @classmethod
    def load(cls, directory) -> "Branch":
        """Read a branch written by :meth:`save` (summary.json + branch.npz)."""
        import zipfile

        from ..errors import DataFileError
        from ..stability.floquet import Floquet

        d = Path(directory)
        try:
            summ = json.loads((d / "summary.json").read_text())
            data = dict(np.load(d / "branch.npz", allow_pickle=False))
            for key in ("V", "s", "omega", "states", "multipliers", "trivial", "coefficients", "iterations", "kinds",
                        "tangent_V"):
                if key not in data:
                    raise KeyError(key)
        except ValueError as exc:  # numpy's advice on pickled objects is not for a user: the file is not ours
            raise DataFileError(f"cannot read a branch from {str(d)!r}: branch.npz is damaged or not a flutterlab "
                                f"branch file ({str(exc).split(';')[0].split('.')[0]})") from None
        except (OSError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            what = f"no array {exc}" if isinstance(exc, KeyError) else str(exc)
            raise DataFileError(f"cannot read a branch from {str(d)!r}: branch.npz is damaged or not a flutterlab "
                                f"branch file ({type(exc).__name__}: {what})") from None
        if not isinstance(summ, dict) or not {"model", "status", "harmonics"} <= set(summ):
            raise DataFileError(f"cannot read a branch from {str(d)!r}: summary.json is not that of a branch")
        dofs = tuple(summ.get("dofs", ()))
        br = cls(model=summ["model"], dofs=dofs, nonlinear_dofs=tuple(summ.get("nonlinear_dofs", ())),
                 harmonics=int(summ["harmonics"]), n_time=int(summ.get("n_time", 0)),
                 stability=summ.get("stability", "none"), parameters=_floats(summ.get("parameters", {})),
                 hopf=_numbers(summ.get("hopf", [])), folds=_numbers(summ.get("folds", [])),
                 stability_changes=_numbers(summ.get("stability_changes", [])), status=summ["status"],
                 message=str(summ.get("message", "")), wall_time_s=float_from_json(summ.get("wall_time_s", 0.0)),
                 timings=_floats(summ.get("timings", {})),
                 units=summ.get("units", {}))
        n_dof = len(dofs)
        method = summ.get("stability", "none")
        for i in range(len(data["V"])):
            states = data["states"][i]
            mu = data["multipliers"][i]
            fl = None
            if method != "none" and np.all(np.isfinite(mu)):
                fl = Floquet(mu, int(data["trivial"][i]), method)
            br.points.append(BranchPoint(
                s=float(data["s"][i]), V=float(data["V"][i]), omega=float(data["omega"][i]),
                coefficients=data["coefficients"][i], states=states, measures=LazyMeasures(states, n_dof),
                floquet=fl, newton_iterations=int(data["iterations"][i]), kind=str(data["kinds"][i]),
                tangent_V=float(data["tangent_V"][i])))
        return br


def _point_labels(branch) -> np.ndarray:
    """Per-point label strings ('' for unlabelled points) for ``branch.npz``."""
    out = [""] * len(branch.points)
    for rec in branch.labels():
        out[rec["index"]] = rec["label"]
    return np.array(out, dtype=str)


def _numbers(value):
    """Special-point records read from ``summary.json`` with the infinities
    :func:`~flutterlab.serialize.jsonable` wrote as ``"inf"`` / ``"-inf"`` made floats again (``null``
    stays None: a record's None, e.g. the ``l1`` of an undefined criticality, is written as ``null`` too)."""
    if isinstance(value, dict):
        return {k: _numbers(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_numbers(v) for v in value]
    if isinstance(value, str) and value in ("inf", "-inf"):
        return float_from_json(value)
    return value


def _floats(values: dict) -> dict:
    """A ``{name: number}`` map of ``summary.json`` (parameters, timings) as floats (``null`` -> NaN)."""
    return {k: float_from_json(v) if v is None or (isinstance(v, str) and v in ("inf", "-inf")) else v
            for k, v in values.items()}
