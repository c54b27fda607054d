"""Large linear parts with Hill stability (#13 item 4): an LCO branch at H = 8 with Hill's method at every
point on a random 200-DoF second-order model (bench/random_model.py, seed 0, one cubic DoF), timed, and
checked against the dense Hill eigenproblem (6800 x 6800) at a few of its points.

The tracked Hill method on a model this size runs without its dense fallback (Hill matrix above
``DENSE_HILL_MAX``); exponents deep inside the unit circle may be left approximate there
(``APPROXIMATE_ABOVE``, stability/hill_tracking.py).  The check reports, at each checked point, the
relative difference of mu_max and whether the verdict agrees, against the dense method at the same orbit
(the independent solution of the same truncated Hill problem; about 100 s and 1.2 GB per point here).

    OPENBLAS_NUM_THREADS=1 python bench/bench_large_hill.py [--dofs 200] [--points 40] [--repeat 3] [--check 2]

Writes bench/results/large_hill.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from random_model import random_second_order  # noqa: E402

from flutterlab.continuation import Continuation  # noqa: E402
from flutterlab.stability.hill import hill_stability  # noqa: E402


def hwm_MB() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dofs", type=int, default=200)
    ap.add_argument("--points", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--check", type=int, default=2, help="points checked against the dense Hill method")
    args = ap.parse_args(argv)
    system = random_second_order(args.dofs, seed=0)
    walls, cpus = [], []
    for _ in range(args.repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        cont = Continuation(system, 8, "hill", max_points=args.points)
        br = cont.run()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    tr = cont._tracker
    rss_branch = hwm_MB()
    computed = [i for i, p in enumerate(br.points) if p.floquet is not None]
    picks = sorted({computed[len(computed) * (j + 1) // (args.check + 1)] for j in range(args.check)}) if computed else []
    checks = []
    for i in picks:
        pt = br.points[i]
        t0 = time.perf_counter()
        fl = hill_stability(cont.problem, cont.problem.aft(pt.coefficients)[1], pt.omega, pt.V)
        checks.append({"point": i, "V": pt.V, "mu_max_tracked": pt.mu_max, "mu_max_dense": fl.mu_max,
                       "rel_diff": abs(pt.mu_max - fl.mu_max) / fl.mu_max,
                       "same_verdict": bool(fl.stable == pt.floquet.stable), "dense_s": time.perf_counter() - t0})
        print(json.dumps(checks[-1]), flush=True)
    res = {"dofs": args.dofs, "n_state": cont.problem.n, "harmonics": 8, "points": len(br.points),
           "status": br.status, "message": br.message, "wall_best_s": min(walls),
           "wall_median_s": float(np.median(walls)), "cpu_best_s": min(cpus), "cpu_median_s": float(np.median(cpus)),
           "timings_last": br.timings, "tracked": tr.n_tracked, "dense": tr.n_dense, "not_computed": tr.n_skipped,
           "approximate_points": tr.n_approximate, "peak_rss_branch_MB": rss_branch, "peak_rss_MB": hwm_MB(),
           "checks": checks, "load_average": os.getloadavg(), "target_s": 10.0,
           "meets_target": min(walls) <= 10.0}
    for k, v in res.items():
        print(f"{k:22s} {v}")
    out = HERE / "results" / "large_hill.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
