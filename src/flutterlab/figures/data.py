"""Read what a ``flutterlab`` command wrote into plain arrays for the figures (no plotting here).

:func:`load_output` recognises the output by its files:

=====================  ================================================================  ==============
kind                   files                                                             from
=====================  ================================================================  ==============
``continuation``       ``DIR/branch.npz`` + ``DIR/summary.json`` (+ ``branch.csv``)       ``continue``
``convergence``        ``DIR/convergence.csv`` + ``DIR/summary.json``                     ``convergence``
``identification``     ``DIR/posterior.csv``, ``bands.csv``, ``iterations.csv``, summary  ``identify``
``boundary``           ``DIR/curve.csv`` + ``DIR/summary.json`` (``kind``, ``param``)     boundary curves
``time_history``       ``FILE.csv`` + ``FILE.json`` (``kind: time_history``)               ``simulate``
``pseudo``             ``FILE.csv`` + ``FILE.json`` (``kind: pseudo_observations``)        ``pseudo``
=====================  ================================================================  ==============
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataFileError
from ..serialize import float_from_json

__all__ = ["Output", "load_output", "branch_output", "dof_unit"]

_DEFAULT_UNITS = {"h": "m", "alpha": "rad", "beta_1C": "rad", "beta_1S": "rad", "beta_0": "rad", "zeta_0": "rad",
                  "zeta_1C": "rad", "zeta_1S": "rad", "p": "rad", "tip_deflection": "m"}


@dataclass
class Output:
    """One command's output: ``kind`` (see the module table), ``path`` it was read from, ``stem``
    (figure files are ``stem.png`` and ``stem.html``), ``title`` and the arrays in ``data``."""

    kind: str
    path: Path
    stem: Path
    title: str
    data: dict = field(default_factory=dict)


def dof_unit(model: str, dof: str) -> str:
    """SI unit of DoF ``dof`` of ``model`` (from the model's units table, else the usual ones)."""
    try:
        from ..models import get_model

        u = (getattr(get_model(model), "units", None) or {}).get(dof)
        if u and len(u) <= 8:
            return u
    except Exception:  # noqa: BLE001 - a model file that is gone, an unknown name: fall back
        pass
    return _DEFAULT_UNITS.get(dof, "")


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DataFileError(f"{path}: cannot read JSON ({exc})") from None


def _read_csv(path: Path) -> dict:
    """Columns of a plain CSV: floats where every non-blank entry is a number (blank -> NaN), else strings."""
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise DataFileError(f"{path}: cannot read ({exc})") from None
    if not rows:
        raise DataFileError(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    cols = {}
    for j, name in enumerate(header):
        raw = [r[j].strip() if j < len(r) else "" for r in rows[1:]]
        try:
            cols[name] = np.array([float(v) if v != "" else math.nan for v in raw], dtype=float)
        except ValueError:
            cols[name] = np.array(raw, dtype=object)
    return cols


def load_output(path) -> Output:
    """Recognise and read the output at ``path`` (a folder, or a simulate/pseudo CSV file)."""
    p = Path(path)
    if not p.exists():
        raise DataFileError(f"{p}: no such output folder or file")
    if p.is_dir():
        if (p / "branch.npz").exists() and (p / "summary.json").exists():
            return _continuation(p)
        if (p / "convergence.csv").exists():
            return _convergence(p)
        if (p / "posterior.csv").exists() and (p / "summary.json").exists():
            return _identification(p)
        if (p / "curve.csv").exists() and (p / "summary.json").exists():
            return _boundary(p)
        if (p / "onset.csv").exists() and (p / "summary.json").exists():
            return _onset(p)
        if (p / "rootlocus.csv").exists():
            return _flutter(p)
        if (p / "ranking.csv").exists():
            return _selection(p)
        raise DataFileError(f"{p}: not a flutterlab output folder (expected branch.npz, convergence.csv, "
                            f"posterior.csv, curve.csv, rootlocus.csv or ranking.csv)")
    side = p.with_suffix(".json")
    if p.suffix.lower() == ".json":
        side, p = p, p.with_suffix(".csv")
    if not side.exists():
        raise DataFileError(f"{p}: no JSON sidecar {side.name} beside it (simulate and pseudo write one)")
    doc = _read_json(side)
    kind = doc.get("kind") or ("pseudo_observations" if "truth" in doc and "observations" in doc else "")
    stem = p.with_suffix("")
    if kind == "time_history":
        return _time_history(p, doc, stem)
    if kind == "pseudo_observations":
        return _pseudo(p, doc, stem)
    raise DataFileError(f"{side}: unknown output kind {kind!r} (expected time_history or pseudo_observations)")


# --------------------------------------------------------------------------- readers
def _observations_of(model: str, dof: str):
    """The shipped rig measurements of ``model``'s configuration for ``dof`` (None if there are none)."""
    if not str(model).startswith("rig-cfg"):
        return None
    from ..datasets import is_dataset, points

    name = f"bristol-cfg{str(model)[len('rig-cfg'):][:1]}-all"
    pts = points(name, dof) if is_dataset(name) else None
    if not pts or not pts["V"]:
        return None
    return {"V": np.array(pts["V"]), "amplitude": np.array(pts["amplitude"]), "stable": np.array(pts["stable"]),
            "label": "Bristol rig CBC data"}


def _continuation(d: Path) -> Output:
    from ..continuation import Branch

    return branch_output(Branch.load(d), d / "figure", _read_json(d / "summary.json"))


def branch_output(br, stem="figure", summary: dict | None = None) -> Output:
    """The figure data of an in-memory :class:`~flutterlab.continuation.Branch` (e.g. for an app's
    export: ``render_png(branch_output(branch, "diagram"))`` writes ``diagram.png``)."""
    d = Path(stem).parent
    summ = summary if summary is not None else br.summary()
    dofs = list(br.dofs)
    shown = list(br.nonlinear_dofs[:1] or dofs[:1])
    if "h" in dofs and "h" not in shown:
        shown.append("h")
    stable = np.array([np.nan if p.stable is None else float(bool(p.stable)) for p in br.points])
    mu = br.multipliers()
    trivial = np.array([p.floquet.trivial_index if p.floquet is not None else -1 for p in br.points])
    mu_nt = mu.copy()
    for i, t in enumerate(trivial):
        if t >= 0:
            mu_nt[i, t] = np.nan
    data = {"model": br.model, "harmonics": br.harmonics, "stability": br.stability, "status": br.status,
            "V": br.V, "omega": br.omega, "stable": stable, "mu_max": br.mu_max, "multipliers": mu_nt,
            "hopf": br.hopf, "folds": br.folds, "stability_changes": br.stability_changes,
            "diagrams": [{"dof": dof, "unit": dof_unit(br.model, dof), "amp": br.measure("amp", dof),
                          "observations": _observations_of(br.model, dof)} for dof in shown],
            "summary": summ}
    how = "stability not computed" if br.stability == "none" else f"{br.stability} stability"
    return Output("continuation", d, Path(stem), f"{br.model}: LCO branch, H = {br.harmonics}, {how} "
                  f"({br.status})", data)


def _convergence(d: Path) -> Output:
    cols = _read_csv(d / "convergence.csv")
    summ = _read_json(d / "summary.json") if (d / "summary.json").exists() else {}
    model, dof = summ.get("model", ""), summ.get("dof", "")
    unit = summ.get("dof_unit") or dof_unit(model, dof)
    amps = {k: v for k, v in cols.items() if k.startswith("amp_")}
    return Output("convergence", d, d / "figure", f"{model}: harmonic convergence",
                  {"H": cols["H"], "fold_V": cols.get("fold_V_m_s"), "fold_dV": cols.get("fold_dV_m_s"),
                   "wall_time_s": cols.get("wall_time_s"), "amplitudes": amps, "dof": dof, "unit": unit,
                   "model": model})


def _identification(d: Path) -> Output:
    summ = _read_json(d / "summary.json")
    post = _read_csv(d / "posterior.csv")
    names = [k for k in post if k != "weight"]
    w = post.get("weight")
    samples = np.column_stack([post[n] for n in names]) if names and len(post[names[0]]) else np.zeros((0, len(names)))
    bands = _read_csv(d / "bands.csv") if (d / "bands.csv").exists() else {}
    iters = _read_csv(d / "iterations.csv") if (d / "iterations.csv").exists() else {}
    obs = None
    if (d / "observations.csv").exists():
        oc = _read_csv(d / "observations.csv")
        st = np.array([str(s).strip().lower() == "stable" for s in oc["stability"]])
        obs = {"V": oc["V"], "amplitude": oc["amplitude"], "stable": st, "label": "observations"}
    model, dof = summ.get("model", ""), summ.get("dof", "")
    truth = summ.get("truth") or {}
    units = {}
    try:
        from ..models import get_model

        units = {n: get_model(model).units.get(n, "").split(" (")[0] for n in names}
    except Exception:  # noqa: BLE001
        pass
    return Output("identification", d, d / "figure",
                  f"{model}: {str(summ.get('method', '')).upper()} identification of {', '.join(names)} "
                  f"({summ.get('status', '')})",
                  {"names": names, "samples": samples, "weights": w, "bands": bands, "iterations": iters,
                   "observations": obs, "truth": {k: float_from_json(v) for k, v in truth.items() if k in names},
                   "dof": dof, "unit": dof_unit(model, dof), "param_units": units, "summary": summ})


def _boundary(d: Path) -> Output:
    summ = _read_json(d / "summary.json")
    cols = _read_csv(d / "curve.csv")
    param = summ.get("param") or next(iter(cols))
    kind = summ.get("kind", "")
    units = {}
    try:
        from ..models import get_model

        units = get_model(summ.get("model", "")).units
    except Exception:  # noqa: BLE001
        pass
    return Output("boundary", d, d / "figure", f"{summ.get('model', '')}: {kind} curve in ({param}, V)",
                  {"param": param, "param_unit": units.get(param, ""), "kind": kind, "columns": cols,
                   "special_points": summ.get("special_points", []), "summary": summ})


def _time_history(p: Path, doc: dict, stem: Path) -> Output:
    cols = _read_csv(p)
    dofs = list(doc.get("dofs") or [])
    units = doc.get("units") or {}
    model = doc.get("model", "")
    V = float_from_json(doc.get("V"))
    return Output("time_history", p, stem, f"{model}: time history at V = {V:g} m/s "
                  f"({doc.get('status', '')})",
                  {"t": cols["t"], "dofs": dofs, "x": {dof: cols[dof] for dof in dofs if dof in cols},
                   "units": {dof: units.get(dof) or dof_unit(model, dof) for dof in dofs}, "V": V})


def _pseudo(p: Path, doc: dict, stem: Path) -> Output:
    cols = _read_csv(p)
    st = np.array([str(s).strip().lower() == "stable" for s in cols["stability"]])
    nf = doc.get("noise_free") or {}
    model, dof = doc.get("model", ""), doc.get("dof", "")
    truth = doc.get("truth") or {}
    return Output("pseudo", p, stem, f"{model}: pseudo observations of {dof} "
                  f"({', '.join(f'{k} = {v:g}' for k, v in truth.items())})",
                  {"V": cols["V"], "amplitude": cols["amplitude"], "stable": st,
                   "V_true": np.asarray(nf.get("V_true", []), dtype=float),
                   "amplitude_true": np.asarray(nf.get("amplitude_true", []), dtype=float),
                   "dof": dof, "unit": dof_unit(model, dof), "truth": truth,
                   "noise": (doc.get("settings") or {}).get("noise")})


def _flutter(d: Path) -> Output:
    cols = _read_csv(d / "rootlocus.csv")
    summ = _read_json(d / "summary.json") if (d / "summary.json").exists() else {}
    n = int(summ.get("n_modes") or sum(1 for k in cols if k.endswith("_damping_ratio")))
    modes = [{"frequency_hz": cols[f"mode{k}_frequency_Hz"], "damping_ratio": cols[f"mode{k}_damping_ratio"],
              "real": cols[f"mode{k}_real_1_s"]} for k in range(1, n + 1) if f"mode{k}_damping_ratio" in cols]
    div = summ.get("divergence", [])
    shown = [m for m in modes if div or np.nanmax(m["frequency_hz"]) > 1e-9]  # oscillatory modes (all with divergence)
    left = len(modes) - len(shown)
    note = f" ({left} non-oscillatory mode{'s' if left > 1 else ''} left out)" if left else ""
    return Output("flutter", d, d / "figure", f"{summ.get('model', '')}: linear flutter analysis{note}",
                  {"V": cols["V_m_s"], "modes": shown, "flutter": summ.get("flutter", []),
                   "divergence": summ.get("divergence", [])})


def _selection(d: Path) -> Output:
    cols = _read_csv(d / "ranking.csv")
    doc = _read_json(d / "ranking.json") if (d / "ranking.json").exists() else {}
    return Output("selection", d, d / "figure", "model selection: evidence and quality of each candidate",
                  {"columns": cols, "by_evidence": doc.get("by_evidence", []), "sigma": doc.get("sigma")})


def _onset(d: Path) -> Output:
    cols = _read_csv(d / "onset.csv")
    summ = _read_json(d / "summary.json")
    return Output("onset", d, d / "figure", f"{summ.get('model', '')}: LCO onset and flutter speed over the posterior",
                  {"columns": cols, "summary": summ})
