"""Benchmark: the two TR9 branches at H = 8 with Hill stability at every point (issue #13, target 3a).

    python bench/bench_tr9_branches.py [--repeat 10]

Truth set 2 (Kb2, Kb3) = (-20.04, 379.0); the beta_0 branch from the first Hopf point (150-400 m/s,
amplitude_max 0.6) and the whirl branch from the second (150-350 m/s, amplitude_max 1.0), as in
bench/bench_tr9.py (which also compares stability methods and the time domain; this script only times
the branches).  One core (BLAS threads pinned to 1).  Per branch: wall time best and median of
``--repeat`` runs, process CPU time best and median (``time.process_time``: less sensitive to a shared
machine's load), points, folds and stability changes (they must not move), the Hill tracker's dense
fallbacks (each one a full Hill eigenproblem of size 2N(2H+1) = 306: the dominant cost when there are
many) and tracked points, and the load average.  Target: <= 0.3 s per branch.  Each branch is timed as the
product runs it (its stability changes checked at H' = 10, continuation/resolution.py: two re-converged orbits and
dense Hill eigenproblems of 378 rows per change) and without that check (``*_unchecked_s``, comparable with the
records before it).
Writes bench/results/tr9_branches.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from flutterlab import get_model  # noqa: E402
from flutterlab.continuation import Continuation  # noqa: E402
from flutterlab.linear import linear_analysis  # noqa: E402

try:
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover
    threadpool_limits = None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=10)
    args = ap.parse_args()
    ctx = threadpool_limits(1) if threadpool_limits else None
    if ctx:
        ctx.__enter__()
    load0 = os.getloadavg()[0]
    system = get_model("tr9", Kb2=-20.04, Kb3=379.0)
    onsets = linear_analysis(system, 150.0, 450.0).onsets
    specs = {"beta0": (onsets[0], dict(v_min=150.0, v_max=400.0, amplitude_max=0.6)),
             "whirl": (onsets[1], dict(v_min=150.0, v_max=350.0, amplitude_max=1.0))}
    res = {"model": "tr9", "Kb2": -20.04, "Kb3": 379.0, "harmonics": 8, "stability": "hill",
           "repeat": args.repeat, "target_s": 0.3, "branches": {}}
    for name, (hopf, opts) in specs.items():
        walls, cpus, best = [], [], None
        for _ in range(args.repeat):
            c0, t0 = time.process_time(), time.perf_counter()
            cont = Continuation(system, 8, "hill", hopf=hopf, **opts)
            br = cont.run()
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            if best is None or walls[-1] < best[0]:
                best = (walls[-1], br, cont)
        _, br, cont = best
        # the same branch without the check of its stability changes at a higher order (option
        # check_stability_changes, continuation/resolution.py): the figure comparable with earlier records
        walls0, cpus0 = [], []
        for _ in range(args.repeat):
            c0, t0 = time.process_time(), time.perf_counter()
            Continuation(system, 8, "hill", hopf=hopf, check_stability_changes=False, **opts).run()
            walls0.append(time.perf_counter() - t0)
            cpus0.append(time.process_time() - c0)
        rec = {"options": opts, "points": len(br), "status": br.status,
               "wall_best_unchecked_s": min(walls0), "wall_median_unchecked_s": float(np.median(walls0)),
               "cpu_best_unchecked_s": min(cpus0),
               "checks": [c.get("check") for c in br.stability_changes if c.get("check")],
               "wall_best_s": min(walls), "wall_median_s": float(np.median(walls)),
               "cpu_best_s": min(cpus), "cpu_median_s": float(np.median(cpus)),
               "folds_V": [f["V"] for f in br.folds],
               "stability_changes": [{"V": c["V"], "kind": c["kind"]} for c in br.stability_changes],
               "tracker_dense": cont._tracker.n_dense, "tracker_tracked": cont._tracker.n_tracked,
               "tracker_failures": dict(cont._tracker.failures),
               "meets_target_wall": min(walls) <= 0.3, "meets_target_cpu": min(cpus) <= 0.3}
        res["branches"][name] = rec
        print(f"{name:5s} {len(br)} points  wall best {rec['wall_best_s']:.3f} s median {rec['wall_median_s']:.3f} s"
              f"  cpu best {rec['cpu_best_s']:.3f} s median {rec['cpu_median_s']:.3f} s"
              f"  (without the change checks: wall best {rec['wall_best_unchecked_s']:.3f} s)  dense {rec['tracker_dense']}"
              f"  folds {[round(v, 5) for v in rec['folds_V']]}"
              f"  changes {[(round(c['V'], 4), c['kind']) for c in rec['stability_changes']]}", flush=True)
    res["load_average_1min_start"] = load0
    res["load_average_1min_end"] = os.getloadavg()[0]
    res["machine"] = platform.processor() or platform.machine()
    res["python"] = platform.python_version()
    out = Path(__file__).parent / "results" / "tr9_branches.json"
    out.write_text(json.dumps(res, indent=2))
    print(f"load average {load0:.2f} -> {res['load_average_1min_end']:.2f}; wrote {out}")


if __name__ == "__main__":
    main()
