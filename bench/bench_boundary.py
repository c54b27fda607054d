"""Benchmark: a two-parameter fold curve on the rig (issue #12 target: >= 50 points at H = 8 under 1 s).

rig-cfg1-lee (Lee's set 1) with Ka2 = 1000: fold LP1 of the branch continued in (Ka2, V) towards
Ka2 = 700, through the cusp at Ka2 = 863.97 and back up the middle fold to Ka2 = 1000 (minimally
augmented harmonic balance, analytic Jacobians), H = 8, max_step 0.04 (so that the curve has
>= 50 points).  The start branch (one-parameter continuation to the fold, no stability) is timed
apart.  Also: the Ka3 fold curve from Lee's set into the Bautin point, and the Hopf curve
V_F(K_alpha) with l1 at every point.  One core (BLAS threads pinned to 1); best and median of
``--repeat`` runs.  Prints the figures and writes bench/results/boundary.json.

    python bench/bench_boundary.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from flutterlab import get_model  # noqa: E402
from flutterlab.boundaries import FoldCurveContinuation, hopf_curve  # noqa: E402
from flutterlab.boundaries.fold import bautin_from_fold_curve, fold_start_from_branch  # noqa: E402


def timed(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, min(times), float(np.median(times))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "boundary.json"))
    args = ap.parse_args()
    rig = get_model("rig-cfg1-lee")
    s1000 = rig.with_parameters(Ka2=1000.0)
    H = 8
    start, t_start, t_start_med = timed(lambda: fold_start_from_branch(s1000, H, "Ka2", 1000.0, 0), args.repeat)

    def ka2_curve():
        return FoldCurveContinuation(s1000, "Ka2", 1000.0, 700.0, H, start=start, max_step=0.04, v_max=40.0).run()

    cv, best, med = timed(ka2_curve, args.repeat)
    cusp = [sp for sp in cv.special_points if sp["kind"] == "cusp"]

    def ka3_curve():
        st = fold_start_from_branch(rig, H, "Ka3", 5007.38, 0)
        return FoldCurveContinuation(rig, "Ka3", 5007.38, 30000.0, H, start=st, v_max=40.0).run()

    cv3, best3, med3 = timed(ka3_curve, args.repeat)
    bt_fold = bautin_from_fold_curve(cv3)
    hc, best_h, med_h = timed(lambda: hopf_curve(rig, "Ka3", 5007.38, 30000.0, v_max=40.0), args.repeat)
    bt_h = [sp for sp in hc.special_points if sp["kind"] == "bautin"][0]
    hk, best_k, med_k = timed(lambda: hopf_curve(rig, "K_alpha", 54.1162, 30.0, v_max=40.0), args.repeat)
    res = {
        "machine": platform.platform(), "python": platform.python_version(), "load_average": os.getloadavg(),
        "repeat": args.repeat,
        "fold_curve_ka2": {"harmonics": H, "n_points": len(cv), "status": cv.status, "best_s": best, "median_s": med,
                           "ms_per_point": 1e3 * best / len(cv), "start_branch_best_s": t_start,
                           "start_branch_median_s": t_start_med,
                           "cusp": cusp[0] if cusp else None, "V_range": [float(cv.V.min()), float(cv.V.max())]},
        "fold_curve_ka3_to_bautin": {"harmonics": H, "n_points": len(cv3), "status": cv3.status,
                                     "best_s_including_start_branch": best3, "median_s": med3,
                                     "bautin_fold_curve": {"Ka3": bt_fold[0], "V": bt_fold[1]},
                                     "bautin_l1_zero": {"Ka3": bt_h["Ka3"], "V": bt_h["V"]},
                                     "relative_difference_Ka3": abs(bt_fold[0] - bt_h["Ka3"]) / bt_h["Ka3"],
                                     "relative_difference_V": abs(bt_fold[1] - bt_h["V"]) / bt_h["V"]},
        "hopf_curve_ka3": {"n_points": len(hc), "best_s": best_h, "median_s": med_h},
        "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "hopf_curve_kalpha": {"n_points": len(hk), "best_s": best_k, "median_s": med_k,
                              "bautin": [sp for sp in hk.special_points if sp["kind"] == "bautin"]},
    }
    print(json.dumps(res, indent=2))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
