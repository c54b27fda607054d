"""Benchmark: one full rig diagram (issue #2 performance target).

rig-cfg1-lee, H = 8, >= 100 points from the Hopf point through the fold to 22 m/s, with Hill
stability at every point; the same diagram with Koopman and with time-domain (shooting)
stability for the ratio.  One core (BLAS threads pinned to 1).  Prints the figures and writes
bench/results/continuation.json.

    python bench/bench_continuation.py [--repeat 5]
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
from flutterlab.stability import compute_stability  # noqa: E402

try:
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover
    threadpool_limits = None


def run(stability, max_step, repeat):
    sys_ = get_model("rig-cfg1-lee")
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        cont = Continuation(sys_, 8, stability, v_max=22.0, max_step=max_step)
        br = cont.run()
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, br, cont)
    return best


def time_stability_per_point(cont, method, repeat=3):
    p = cont.problem
    pts = cont.branch.points
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for pt in pts:
            compute_stability(method, p, pt.coefficients, pt.omega, pt.V)
        best = min(best, (time.perf_counter() - t0) / len(pts))
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--max-step", type=float, default=0.013)
    args = ap.parse_args()
    ctx = threadpool_limits(1) if threadpool_limits else None
    if ctx:
        ctx.__enter__()
    wall_none, br_none, _ = run("none", args.max_step, args.repeat)
    wall_hill, br_hill, cont = run("hill", args.max_step, args.repeat)
    wall_koop, br_koop, _ = run("koopman", args.max_step, max(1, args.repeat // 2))
    wall_time, br_time, _ = run("time", args.max_step, 1)
    n = len(br_hill)
    hill_pp = time_stability_per_point(cont, "hill")
    koop_pp = time_stability_per_point(cont, "koopman")
    res = {
        "model": "rig-cfg1-lee", "harmonics": 8, "v_max": 22.0, "max_step": args.max_step,
        "points": n, "status": br_hill.status, "fold_V": br_hill.folds[0]["V"] if br_hill.folds else None,
        "wall_hill_s": wall_hill, "per_point_hill_ms": 1e3 * wall_hill / n,
        "wall_continuation_only_s": wall_none, "per_point_continuation_ms": 1e3 * wall_none / len(br_none),
        "hill_per_point_ms": 1e3 * hill_pp, "koopman_per_point_ms": 1e3 * koop_pp,
        "wall_koopman_s": wall_koop, "wall_time_domain_s": wall_time, "points_time_domain": len(br_time),
        "ratio_time_domain_over_hill": wall_time / wall_hill,
        "target_s": 0.15, "meets_target": wall_hill < 0.15,
        "machine": platform.processor() or platform.machine(), "python": platform.python_version(),
    }
    for k, v in res.items():
        print(f"{k:32s} {v:.4g}" if isinstance(v, float) else f"{k:32s} {v}")
    out = Path(__file__).parent / "results" / "continuation.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
