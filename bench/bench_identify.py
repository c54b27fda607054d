"""Benchmark: SDB / IDB / PIDB identification of Ka2, Ka3 from the Bristol rig's CBC data.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src python bench/bench_identify.py [--configs 1,2] [--methods sdb,idb,pidb]
                                                                        [--workers 2] [--out bench/results/identify.json]

For each configuration (1: 8 points, sigma_p = 0.6 m/s, model rig-cfg1; 2: 11 points, sigma_p = 0.85 m/s,
model rig-cfg2) and method, an identification with the prior of thesis Table 5.1 (Ka2 in [-1e3, 1e3],
Ka3 in [-1e4, 1e4]), default settings, H = 5, TMCMC, seed 1, runs from scratch (a fresh run store)
on a local process pool.  Reported: posterior mean, std and COV per parameter, HBM runs, wall time,
observations inside the polymorphic (and aleatory) 95 % band, the final surrogate accuracy, the
per-iteration table (thesis Tables 5.2-5.3), and the thesis' own figures next to them.

The data file is read where it lies (never copied): /work/shared/data/bristol_cbc_lco_data.csv, or
$FLUTTERLAB_BRISTOL_DATA.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from flutterlab.execution import LocalExecutor
from flutterlab.identify import Identification, read_observations, sigma_sensitivity

DATA = Path(os.environ.get("FLUTTERLAB_BRISTOL_DATA", "/work/shared/data/bristol_cbc_lco_data.csv"))
PRIOR = {"Ka2": (-1000.0, 1000.0), "Ka3": (-10000.0, 10000.0)}
CONFIGS = {"1": {"model": "rig-cfg1", "sigma": 0.6, "n": 8}, "2": {"model": "rig-cfg2", "sigma": 0.85, "n": 11}}

# thesis Tables 5.1-5.3 (mean, std from "mean +- std" or COV), runs, accuracy, wall time, points in band
THESIS = {
    "1": {
        "sdb": {"Ka2": (508.6, 32.6), "Ka3": (2549.9, 298.3), "runs": 1200, "accuracy": 0.967, "wall_time_s": 2.17 * 3600,
                "in_band": "8/8 (polymorphic band, Fig. 5.6)"},
        "idb": {"Ka2": (499.9, 25.0), "Ka3": (2356.6, 195.1), "runs": 309, "accuracy": 0.998, "wall_time_s": 33.5 * 60,
                "iterations": 3, "in_band": "3/8"},
        "pidb": {"Ka2": (506.1, 20.2), "Ka3": (2428.2, 169.1), "runs": 290, "accuracy": 0.996, "wall_time_s": 31.4 * 60,
                 "iterations": 3, "in_band": "3/8"},
    },
    "2": {
        "sdb": {"Ka2": (720.9, 24.6), "Ka3": (3382.8, 183.8), "runs": 1200, "accuracy": 0.976},
        "idb": {"Ka2": (707.0, 24.7), "Ka3": (3173.9, 196.1), "runs": 274, "accuracy": 0.983, "iterations": 3},
        "pidb": {"Ka2": (709.4, 19.9), "Ka3": (3203.6, 153.3), "runs": 254, "accuracy": 0.988, "iterations": 3,
                 "in_band": "8/11 (three points outside)"},
    },
}


def _modes(post) -> dict:
    """Mean and std of the posterior on either side of Ka2 = 0 (the model is symmetric in the sign of
    Ka2: (h, alpha, w) -> -(h, alpha, w) maps the LCOs of Ka2 onto those of -Ka2, same amplitudes)."""
    x = post.samples
    w = np.full(x.shape[0], 1.0 / x.shape[0]) if post.weights is None else post.weights
    out = {}
    for name, sel in (("Ka2>0", x[:, 0] > 0), ("Ka2<0", x[:, 0] < 0)):
        m = float(w[sel].sum())
        if m > 1e-3:
            ww = w[sel] / m
            mu = ww @ x[sel]
            sd = np.sqrt(ww @ (x[sel] - mu) ** 2)
            out[name] = {"mass": m, "mean": mu.tolist(), "std": sd.tolist()}
    return out


def run_one(cfg: str, method: str, workers: int, seed: int = 1) -> dict:
    c = CONFIGS[cfg]
    obs = read_observations(DATA, dof="h", columns={"V": "wind_speed_m_s", "amplitude": "heave_amp_m"},
                            where={"config": cfg, "in_8_11_subset": "1"})
    assert len(obs) == c["n"]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        ex = LocalExecutor(max_workers=workers)
        try:
            ident = Identification(c["model"], "h", ("Ka2", "Ka3"), PRIOR, obs, method=method, sampler="tmcmc",
                                   sigma=c["sigma"], harmonics=5, seed=seed, store=Path(tmp) / "runs.sqlite",
                                   executor=ex)
            for rec in ident.iterate():
                print(f"  cfg {cfg} {method} iteration {rec.index}: {rec.runs_new} new / {rec.runs_held} held, "
                      f"accuracy {100 * rec.accuracy:.2f} %, std {rec.surrogate_std:.3f} m/s, sigma_p^n "
                      f"{rec.sigma_p:.3f}, Ka2 {rec.mean[0]:.1f} +- {rec.std[0]:.1f}, Ka3 {rec.mean[1]:.1f} +- "
                      f"{rec.std[1]:.1f}  ({time.perf_counter() - t0:.1f} s)", flush=True)
        finally:
            ex.close()
        wall = time.perf_counter() - t0
    res = ident.result
    s = res.summary()
    last = res.last
    sens = {}
    if method == "pidb":  # thesis §5.5: 95 % intervals against sigma_p with the first two surrogates
        for rec in res.records[:2]:
            ss = sigma_sensitivity(rec, [0.5 * c["sigma"], c["sigma"], 2.0, 3.5, 5.0], n_samples=1000, seed=1)
            sens[f"iteration_{rec.index}"] = {"sigma_p_used": rec.sigma_p, "prior_lower": rec.prior_lower.tolist(),
                                              "prior_upper": rec.prior_upper.tolist(), "rows": ss.to_rows()}
    stage = {}
    for r in res.records:
        for k, v in r.stage_times_s.items():
            stage[k] = stage.get(k, 0.0) + v
    return {
        "config": cfg, "method": method, "model": c["model"], "sigma_p": c["sigma"], "n_observations": len(obs),
        "status": res.status, "message": res.message,
        "parameters": s["parameters"],
        "hbm_runs": res.hbm_runs, "runs_made": res.runs_made, "iterations": len(res.records),
        "wall_time_s": wall, "stage_times_s": stage,
        "accuracy": last.accuracy, "surrogate_std": last.surrogate_std, "validation_rmse": last.validation_rmse,
        "posterior_mass_Ka2_negative": _modes(last.posterior).get("Ka2<0", {}).get("mass", 0.0),
        "modes": _modes(last.posterior),
        "log_evidence": last.log_evidence,
        "in_polymorphic_band": int(last.in_band.sum()), "in_aleatory_band":
            int(round(last.fraction_in_aleatory_band * len(obs))), "in_band_per_point": [bool(b) for b in last.in_band],
        "observations": {"V": obs.V.tolist(), "amplitude": obs.amplitude.tolist(), "stable": obs.stable.tolist()},
        "table": [{k: r.to_row()[k] for k in ("iteration", "runs_new", "runs_held", "accuracy", "surrogate_std",
                                               "sigma_p", "sigma_likelihood", "Ka2_mean", "Ka2_std", "Ka3_mean",
                                               "Ka3_std", "fraction_in_band", "wall_time_s")} for r in res.records],
        "bands_at_observations": {k: (last.surrogate.at(obs.amplitude) @ last.bands[k]).tolist()
                                  for k in ("mean", "aleatory_lo", "aleatory_hi", "polymorphic_lo", "polymorphic_hi",
                                            "stability_probability")},
        "settings": s["settings"],
        "sigma_sensitivity": sens,
        "thesis": THESIS[cfg][method],
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", default="1,2")
    ap.add_argument("--methods", default="sdb,idb,pidb")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "identify.json"))
    a = ap.parse_args(argv)
    if not DATA.exists():
        print(f"data file {DATA} not found", file=sys.stderr)
        return 2
    rows = []
    for cfg in a.configs.split(","):
        for m in a.methods.split(","):
            print(f"configuration {cfg}, {m.upper()}:", flush=True)
            rows.append(run_one(cfg, m, a.workers))
    print()
    print("cfg method  Ka2 mean (COV)        Ka3 mean (COV)        runs  iters  wall s   in p-box  in aleatory  accuracy"
          "   | thesis: Ka2, Ka3, runs")
    for r in rows:
        p = r["parameters"]
        t = r["thesis"]
        print(f"{r['config']:>3} {r['method']:6s}  {p['Ka2']['mean']:7.1f} ({100 * p['Ka2']['cov']:4.1f} %)  "
              f"{p['Ka3']['mean']:8.1f} ({100 * p['Ka3']['cov']:4.1f} %)   {r['hbm_runs']:4d}  {r['iterations']:5d}  "
              f"{r['wall_time_s']:6.1f}   {r['in_polymorphic_band']:2d}/{r['n_observations']:<2d}     "
              f"{r['in_aleatory_band']:2d}/{r['n_observations']:<2d}      {100 * r['accuracy']:6.2f} %"
              f"   | {t['Ka2'][0]}, {t['Ka3'][0]}, {t['runs']}")
    doc = {
        "benchmark": "bench/bench_identify.py",
        "command": "OPENBLAS_NUM_THREADS=1 PYTHONPATH=src python bench/bench_identify.py",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
                    "load_average_at_end": list(os.getloadavg())},
        "workers": a.workers,
        "prior": PRIOR,
        "target": "PIDB configuration 1 in < 120 s wall on 2 cores with <= 300 HBM runs",
        "target_met": any(r["config"] == "1" and r["method"] == "pidb" and r["wall_time_s"] < 120 and r["hbm_runs"] <= 300
                          for r in rows),
        "results": rows,
    }
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o)))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
