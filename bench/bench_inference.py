"""Benchmark of the samplers in flutterlab.inference on 2-D problems with known answers.

For every problem of :mod:`flutterlab.inference.benchmarks` and every sampler configuration, runs
``--seeds`` seeds and reports

* log-evidence bias (mean error, nats) and spread (sd over seeds), the mean *reported* standard
  error (calibration: it should match the spread),
* likelihood evaluations (rows) per run, mean and max, and wall time per run,
* posterior-mean error in true posterior sds (seed-averaged, and the worst single seed), and the
  ratio of estimated to true posterior sd.

Anchor: PyMC's SMC reaches about +-0.03 nats with 30k-100k evaluations; the bar for the default
TMCMC is bias and spread < 0.03 nats with <= 30k evaluations.

Usage::

    PYTHONPATH=src python bench/bench_inference.py [--seeds 20] [--quick]

Writes ``bench/results/inference.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from flutterlab.inference import mcmc, smc, tmcmc  # noqa: E402
from flutterlab.inference import benchmarks as B  # noqa: E402

CONFIGS = {
    "tmcmc (default)": (tmcmc, {}),
    "tmcmc tempering-only N=500": (tmcmc, {"evidence": "tempering"}),
    "tmcmc tempering-only N=1000 n_moves=2": (tmcmc, {"evidence": "tempering", "n_samples": 1000, "n_moves": 2.0}),
    "tmcmc tempering-only N=1000 islands=10": (tmcmc, {"evidence": "tempering", "n_samples": 1000, "n_islands": 10}),
    "smc (default)": (smc, {}),
    "smc n_steps=2": (smc, {"n_steps": 2}),
    "smc + importance": (smc, {"evidence": "importance"}),
    "mcmc (default)": (mcmc, {}),
    "mcmc + importance evidence": (mcmc, {"evidence": True}),
}
QUICK = ["tmcmc (default)", "tmcmc tempering-only N=500", "smc (default)", "mcmc (default)"]


def run_config(problem, fn, kwargs, seeds):
    errs, ses, evals, times, zs, sds = [], [], [], [], [], []
    for s in seeds:
        t0 = time.perf_counter()
        r = fn(problem.log_likelihood, problem.prior, rng=s, **kwargs)
        times.append(time.perf_counter() - t0)
        evals.append(r.n_evaluations)
        if r.log_evidence is not None:
            errs.append(r.log_evidence - problem.log_evidence)
        if r.log_evidence_error is not None:
            ses.append(r.log_evidence_error)
        zs.append((r.mean() - problem.mean) / problem.std)
        sds.append(r.std() / problem.std)
    zs, sds = np.array(zs), np.array(sds)
    out = {
        "n_seeds": len(seeds),
        "evaluations_mean": float(np.mean(evals)),
        "evaluations_max": int(np.max(evals)),
        "time_mean_s": float(np.mean(times)),
        "mean_error_sd_avg": np.abs(zs.mean(axis=0)).tolist(),
        "mean_error_sd_worst_seed": float(np.abs(zs).max()),
        "mean_error_sd_rms": float(np.sqrt(np.mean(zs ** 2))),
        "sd_ratio": sds.mean(axis=0).tolist(),
    }
    if errs:
        e = np.array(errs)
        out.update({"log_evidence_bias": float(e.mean()), "log_evidence_spread": float(e.std(ddof=1)),
                    "log_evidence_max_abs_error": float(np.abs(e).max()),
                    "reported_error_mean": float(np.mean(ses)) if ses else None})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--quick", action="store_true", help="only the main configurations")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "inference.json"))
    args = ap.parse_args(argv)
    seeds = list(range(args.seeds))
    names = QUICK if args.quick else list(CONFIGS)
    results = {"problems": {}, "meta": {"seeds": args.seeds, "python": platform.python_version(),
                                        "numpy": np.__version__, "machine": platform.machine(),
                                        "date": time.strftime("%Y-%m-%d %H:%M:%S")}}
    hdr = (f"{'problem':18s} {'config':40s} {'bias':>8s} {'spread':>7s} {'rep.se':>7s} {'evals':>7s} "
           f"{'max':>6s} {'t[s]':>6s} {'mean err/sd':>11s} {'worst':>6s} {'sd ratio':>13s}")
    print(hdr)
    print("-" * len(hdr))
    for pname in B.PROBLEMS:
        prob = B.problem(pname)
        results["problems"][pname] = {"exact_log_evidence": prob.log_evidence, "exact_mean": prob.mean.tolist(),
                                      "exact_std": prob.std.tolist(), "how": prob.how, "configs": {}}
        for cname in names:
            fn, kw = CONFIGS[cname]
            if fn is mcmc and pname == "bimodal":
                note = "random-walk chains do not cross between the modes"
            else:
                note = ""
            r = run_config(prob, fn, kw, seeds)
            r["note"] = note
            results["problems"][pname]["configs"][cname] = r
            b = r.get("log_evidence_bias")
            fmt = lambda v, f="+.4f": "     -" if v is None else format(v, f)
            print(f"{pname:18s} {cname:40s} {fmt(b):>8s} {fmt(r.get('log_evidence_spread'), '.4f'):>7s} "
                  f"{fmt(r.get('reported_error_mean'), '.4f'):>7s} {r['evaluations_mean']:7.0f} "
                  f"{r['evaluations_max']:6d} {r['time_mean_s']:6.2f} {max(r['mean_error_sd_avg']):11.3f} "
                  f"{r['mean_error_sd_worst_seed']:6.3f} {np.round(r['sd_ratio'], 3)!s:>13s}"
                  + (f"  ({note})" if note else ""))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(f"\nwrote {out}")
    bar = [(p, v["configs"]["tmcmc (default)"]) for p, v in results["problems"].items()]
    ok = all(abs(c["log_evidence_bias"]) < 0.03 and c["log_evidence_spread"] < 0.03 and c["evaluations_max"] <= 30000
             and max(c["mean_error_sd_avg"]) < 0.05 for _, c in bar)
    print("TMCMC default meets the bar (|bias|, spread < 0.03 nats, <= 30k evaluations, mean error < 0.05 sd):",
          "yes" if ok else "NO")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
