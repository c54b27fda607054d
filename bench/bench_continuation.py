"""Benchmark: one full rig diagram (issue #2 performance target; issue #13 target 1).

rig-cfg1-lee, H = 8, >= 100 points from the Hopf point through the fold to 22 m/s, with Hill
stability at every point; the same diagram with Koopman and with time-domain (shooting)
stability for the ratio.  Also the quasi-steady aerofoil model file (assets/example_model.toml)
at H = 9 to 60 m/s with the same ``--max-step`` (109 points), Hill at every point.

Issue #13 target: <= 0.4 ms per point (continuation + stability) on both.  The machine is often
shared, so besides wall time (best and median of ``--repeat``) the process CPU time
(``time.process_time``, best and median) and load-independent counts per point are reported:
residual evaluations (each one bordered condensation + one AFT), Newton solves, and Hill-tracker
evaluations of p'/p; the load average (1 min) before and after.  Instruction counts under callgrind:
bench/callgrind_continuation.py.  One core (BLAS threads pinned to 1).  Best and median of ``--repeat``
runs (this VM's speed varies by up to 50 % from run to run, and halves when the other core is
busy: measure on an idle machine); the split between corrector and stability is that of the best
Hill run (``Branch.timings``; the Hill exponents come from the root tracker, the dense Hill and
Koopman figures per point are for one standalone evaluation).  Prints the figures and writes
bench/results/continuation.json.

    python bench/bench_continuation.py [--repeat 10]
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


EXAMPLE_MODEL = Path(__file__).resolve().parents[1] / "assets" / "example_model.toml"


def run(stability, max_step, repeat, model="rig"):
    """Best of ``repeat`` runs (wall, branch, continuation) and the median wall time.

    Also returns the CPU times of the runs (list, s).
    """
    if model == "rig":
        sys_, H, kw = get_model("rig-cfg1-lee"), 8, dict(v_max=22.0)
    else:
        from flutterlab.models.modelfile import load_model

        sys_, H, kw = load_model(EXAMPLE_MODEL), 9, dict(v_max=60.0)
    best = None
    walls, cpus = [], []
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        cont = Continuation(sys_, H, stability, max_step=max_step, **kw)
        br = cont.run()
        wall = time.perf_counter() - t0
        cpus.append(time.process_time() - c0)
        walls.append(wall)
        if best is None or wall < best[0]:
            best = (wall, br, cont)
    return (*best, float(np.median(walls)), cpus)


def counts_per_point(model, max_step):
    """Load-independent work per point of one Hill run: residual evaluations (condensation + AFT), Newton/tangent
    solves and evaluations of the Hill tracker's p'/p (one per root and iteration: an LU of the m(2H+1) matrix
    I - T_G D_R each), on the compiled path (counters of flutterlab.hbm._corrector and HillTracker.n_logderiv) or the
    Python one (FLUTTERLAB_PURE_PYTHON=1)."""
    from flutterlab.continuation import solver as solver_mod
    from flutterlab.hbm.residual import HBMProblem

    n = {"residual": 0, "solve": 0}
    orig = (HBMProblem.residual, solver_mod.solve_dense)

    def residual(self, *a, **k):
        n["residual"] += 1
        return orig[0](self, *a, **k)

    def solve(*a):
        n["solve"] += 1
        return orig[1](*a)

    HBMProblem.residual, solver_mod.solve_dense = residual, solve
    try:
        _, br, cont, _, _ = run("hill", max_step, 1, model)
    finally:
        HBMProblem.residual, solver_mod.solve_dense = orig
    c = cont._corrector
    if c is not None:
        n["residual"] += c.residual_evaluations
        n["solve"] += c.newton_solves
    n["logderiv_roots"] = cont._tracker.n_logderiv
    return ({k: v / len(br) for k, v in n.items()}
            | {"points": len(br), "dense_hill_points": cont._tracker.n_dense, "compiled": c is not None})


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
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--max-step", type=float, default=0.013)
    args = ap.parse_args()
    ctx = threadpool_limits(1) if threadpool_limits else None
    if ctx:
        ctx.__enter__()
    load0 = os.getloadavg()[0]
    wall_none, br_none, _, med_none, _ = run("none", args.max_step, args.repeat)
    wall_hill, br_hill, cont, med_hill, cpu_hill = run("hill", args.max_step, args.repeat)
    wall_qs, br_qs, _, med_qs, cpu_qs = run("hill", args.max_step, args.repeat, model="qs")
    counts = {"rig": counts_per_point("rig", args.max_step), "qs": counts_per_point("qs", args.max_step)}
    wall_koop, br_koop, _, _, _ = run("koopman", args.max_step, max(1, args.repeat // 2))
    wall_time, br_time, _, _, _ = run("time", args.max_step, 1)
    n = len(br_hill)
    dense_pp = time_stability_per_point(cont, "hill")
    koop_pp = time_stability_per_point(cont, "koopman")
    tm = br_hill.timings  # split of the best Hill run: corrector (with start) and stability (tracked Hill)
    res = {
        "model": "rig-cfg1-lee", "harmonics": 8, "v_max": 22.0, "max_step": args.max_step, "repeat": args.repeat,
        "points": n, "status": br_hill.status, "fold_V": br_hill.folds[0]["V"] if br_hill.folds else None,
        "wall_hill_s": wall_hill, "wall_hill_median_s": med_hill, "per_point_hill_ms": 1e3 * wall_hill / n,
        "hill_run_continuation_s": tm["continuation_s"], "hill_run_stability_s": tm["stability_s"],
        "hill_run_continuation_per_point_ms": 1e3 * tm["continuation_s"] / n,
        "hill_run_stability_per_point_ms": 1e3 * tm["stability_s"] / n,
        "hill_dense_points": cont._tracker.n_dense if cont._tracker else None,
        "hill_tracked_points": cont._tracker.n_tracked if cont._tracker else None,
        "wall_continuation_only_s": wall_none, "wall_continuation_only_median_s": med_none,
        "per_point_continuation_ms": 1e3 * wall_none / len(br_none),
        "dense_hill_per_point_ms": 1e3 * dense_pp, "koopman_per_point_ms": 1e3 * koop_pp,
        "wall_koopman_s": wall_koop, "wall_time_domain_s": wall_time, "points_time_domain": len(br_time),
        "ratio_time_domain_over_hill": wall_time / wall_hill,
        "target_s": 0.15, "meets_target": wall_hill < 0.15,
        "cpu_hill_best_s": min(cpu_hill), "cpu_hill_median_s": float(np.median(cpu_hill)),
        "cpu_per_point_hill_ms": 1e3 * min(cpu_hill) / n,
        "per_point_hill_median_ms": 1e3 * med_hill / n,
        "target13_per_point_ms": 0.4, "meets_target13_rig": 1e3 * wall_hill / n <= 0.4,
        "qs_model": "assets/example_model.toml", "qs_harmonics": 9, "qs_v_max": 60.0, "qs_points": len(br_qs),
        "qs_status": br_qs.status, "qs_wall_s": wall_qs, "qs_wall_median_s": med_qs,
        "qs_per_point_ms": 1e3 * wall_qs / len(br_qs), "qs_per_point_median_ms": 1e3 * med_qs / len(br_qs),
        "qs_cpu_best_s": min(cpu_qs), "qs_cpu_median_s": float(np.median(cpu_qs)),
        "qs_cpu_per_point_ms": 1e3 * min(cpu_qs) / len(br_qs),
        "meets_target13_qs": 1e3 * wall_qs / len(br_qs) <= 0.4,
        "counts_per_point": counts,
        "stability_cheaper_than_continuation": tm["stability_s"] < tm["continuation_s"],
        "machine": platform.processor() or platform.machine(), "python": platform.python_version(),
        "load_average_1min": os.getloadavg()[0], "load_average_1min_start": load0,
    }
    for k, v in res.items():
        print(f"{k:36s} {v:.4g}" if isinstance(v, float) else f"{k:36s} {v}")
    out = Path(__file__).parent / "results" / "continuation.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
