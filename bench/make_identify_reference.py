"""Record small seeded identifications as the "results unchanged" reference of issue #11.

Run with the code *before* a refactoring of :mod:`flutterlab.identify`; it writes
``tests/data/identify_reference.json``, which ``tests/test_identify_reference.py`` compares the
refactored code against (same seeds, same numbers).  The cases use demo-size budgets (seconds each):

- ``sdb``, ``idb``, ``pidb``: rig-cfg1-lee pseudo data (k = 8, 2 % noise, seed 1), HBM runs at H = 5;
- ``idb_two_modes``: the closed-form two-well "branch" of tests/test_posteriors.py (mode boxes);
- ``pidb_mirror``: the shipped dataset bristol-cfg1 on rig-cfg1 with a sign-symmetric prior (mirroring);
- ``arclength``: arclength features on the rig pseudo data (CurveLikelihood, arclength bands);
- ``tr9_auto``: TR9 pseudo data on the second onset's folded branch (H = 5), ``features="auto"``,
  ``hopf_index=1``, ``v_min`` (about 100 s).

Usage: ``PYTHONPATH=src python bench/make_identify_reference.py [output.json [case ...]]``; with case
names only those are recomputed and merged into the existing file.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from flutterlab import get_model
from flutterlab.datasets import dataset_path
from flutterlab.execution import SerialExecutor
from flutterlab.identify import Identification, Observations, pseudo_data, read_observations
from flutterlab.serialize import dumps

PRIOR = {"Ka2": (300.0, 1200.0), "Ka3": (1000.0, 9000.0)}
TINY = dict(n_increment=8, n_validation=8, max_train=16, min_train=8, accuracy=0.01, n_samples=300,
            n_band_samples=100, n_grid=15, max_points=80, n_iterations=2, max_iterations=2)
ARC = dict(n_increment=6, n_validation=4, max_train=12, min_train=6, n_samples=200, n_band_samples=100,
           n_arclength=16)
C1, R1 = np.array([0.5, 0.45]), 0.35
C2, R2 = np.array([-0.5, -0.45]), 0.25

#: record fields that are timings (not compared)
TIMING = ("wall_time_s",)


def two_well_branch(item):
    """Closed-form stand-in for an HBM run (the keys of flutterlab.identify.runs.hbm_branch); the two
    wells of tests/test_posteriors.py, which uses this definition."""
    t = np.array([item["params"]["Ka2"], item["params"]["Ka3"]])
    g = min(np.sum((t - C1) ** 2) / R1 ** 2, np.sum((t - C2) ** 2) / R2 ** 2)
    A = np.linspace(0.001, 0.06, 40)
    V = 15.0 + g + 40.0 * A
    return {"V": V, "amp": A, "mu_max": np.full(A.size, 0.5), "stable": np.ones(A.size, bool),
            "omega": np.full(A.size, 20.0), "status": "amplitude reached", "message": "closed form",
            "n_points": A.size, "hopf_V": 15.0, "wall_time_s": 0.0}


def rig_obs():
    return pseudo_data(get_model("rig-cfg1-lee"), k=8, noise=0.02, rng=1, dof="h", harmonics=5)


def cases():
    """name -> zero-argument function building the :class:`Identification` of that case."""
    ser = SerialExecutor

    def rig(method, **kw):
        return lambda: Identification("rig-cfg1-lee", "h", ("Ka2", "Ka3"), PRIOR, rig_obs(), method=method,
                                      sigma=0.5, seed=2, executor=ser(), **{**TINY, **kw})

    def two_modes():
        A = np.array([0.01, 0.018, 0.026, 0.034, 0.042])
        obs = Observations(V=15.0 + 40.0 * A, amplitude=A, stable=np.ones(5, bool), dof="h")
        return Identification("rig-cfg1", "h", ("Ka2", "Ka3"), {"Ka2": (-1, 1), "Ka3": (-1, 1)}, obs, method="idb",
                              sigma=0.05, seed=1, executor=ser(), run_function=two_well_branch, mirror=False,
                              stability_weight=0.0, v_max=40.0, n_increment=20, n_validation=20, max_train=60,
                              max_iterations=3, n_iterations=3, n_samples=400, n_band_samples=200)

    def mirror():
        obs = read_observations(dataset_path("bristol-cfg1"), dof="h",
                                columns={"V": "wind_speed_m_s", "amplitude": "heave_amp_m"},
                                where={"config": "1", "in_8_11_subset": "1"})
        return Identification("rig-cfg1", "h", ("Ka2", "Ka3"), {"Ka2": (-1000, 1000), "Ka3": (-10000, 10000)}, obs,
                              method="pidb", sigma=0.6, harmonics=3, seed=1, executor=ser(), n_increment=8,
                              n_validation=8, max_train=16, min_train=8, n_samples=300, n_band_samples=100,
                              n_grid=15, max_points=60, n_iterations=2, max_iterations=2)

    def arclength():
        return Identification("rig-cfg1-lee", "h", ("Ka2", "Ka3"), PRIOR, rig_obs(), method="sdb", sigma=0.5, seed=2,
                              executor=ser(), features="arclength", **ARC)

    def tr9_auto():
        from flutterlab.continuation import Continuation
        from flutterlab.linear import linear_analysis

        try:
            from flutterlab.identify.pseudo import arclength_pseudo_data
        except ImportError:  # (the code before issue #11)
            from flutterlab.surrogate.arclength import arclength_pseudo_data

        m = get_model("tr9", Kb2=-31.32, Kb3=590.6)
        hopf = [c for c in linear_analysis(m, 150, 450).flutter if c.direction > 0][1]
        br = Continuation(m, 5, "hill", hopf=hopf, v_min=150.0, v_max=350.0, amplitude_max=1.0, max_step=0.1,
                          max_points=150, locate_folds=False, locate_stability_changes=False).run()
        pd = arclength_pseudo_data(br, k=6, noise=0.05, rng=1, quantity="beta_1C", system=m)
        return Identification("tr9", "beta_1C", ("Kb2", "Kb3"), {"Kb2": (-40.0, -20.0), "Kb3": (400.0, 800.0)},
                              Observations(**pd.observation_fields()), method="sdb", sigma=5.0, seed=1, harmonics=5,
                              executor=ser(), features="auto", hopf_index=1, v_min=150.0, v_max=350.0, n_increment=4,
                              n_validation=3, max_train=8, min_train=4, n_samples=200, n_band_samples=50,
                              n_arclength=20)

    return {"sdb": rig("sdb"), "idb": rig("idb"), "pidb": rig("pidb"), "idb_two_modes": two_modes,
            "pidb_mirror": mirror, "arclength": arclength, "tr9_auto": tr9_auto}


def _post(p):
    if p is None:
        return None
    lo, hi = p.interval(0.95)
    return {"n": len(p), "mean": p.mean(), "std": p.std(), "ci95_low": lo, "ci95_high": hi,
            "log_evidence": p.log_evidence, "samples_sum": np.sum(p.samples, axis=0),
            "weights_sum2": None if p.weights is None else float(np.sum(np.asarray(p.weights) ** 2))}


def record(ident) -> dict:
    """What a refactoring must not change: iteration tables, posteriors, bands, summary."""
    res = ident.run()
    recs = []
    for r in res.records:
        row = {k: v for k, v in r.to_row().items() if k not in TIMING}
        recs.append({"row": row, "posterior": _post(r.posterior), "full_posterior": _post(r.full_posterior),
                     "widened_posterior": _post(r.widened_posterior),
                     "bands": {k: np.asarray(v, dtype=float) for k, v in r.bands.items()},
                     "in_band": [bool(b) for b in r.in_band], "message": r.message,
                     "training_history": r.training_history, "modes": r.modes,
                     "boxes": [[b[0], b[1]] for b in r.boxes], "sigma_p": r.sigma_p,
                     "sigma_likelihood": r.sigma_likelihood, "settings": r.settings})
    s = res.summary()
    summ = {k: s[k] for k in ("method", "parameters", "log_evidence", "runs_made", "runs_reused", "iterations",
                              "fraction_in_band", "converged", "warnings", "status", "hbm_runs", "runs_held",
                              "in_band", "accuracy", "surrogate_std", "mirrored", "boxes", "modes")}
    summ["settings"] = {k: v for k, v in s["settings"].items()}
    return {"records": recs, "summary": summ}


def main(out=None, *only):
    import json
    import time

    out = Path(out) if out else Path(__file__).resolve().parents[1] / "tests" / "data" / "identify_reference.json"
    doc = json.loads(out.read_text()) if only and out.exists() else {}
    for name, make in cases().items():
        if only and name not in only:
            continue
        t0 = time.perf_counter()
        doc[name] = record(make())
        print(f"{name}: {len(doc[name]['records'])} iteration(s), {time.perf_counter() - t0:.1f} s", flush=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(dumps(doc, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main(*sys.argv[1:])
