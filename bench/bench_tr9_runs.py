"""Benchmark: the cost of TR9 identification runs (issue #13, target 3b), one process, one core.

    OPENBLAS_NUM_THREADS=1 python bench/bench_tr9_runs.py [--runs 16] [--dataset 1] [--seed 0] [--repeat 3]
        [--profile]

``--runs`` parameter vectors drawn uniformly (``numpy.random.default_rng(seed)``) from the narrow prior box of
``bench/bench_tr9_identify.py``'s dataset (1: Kb2 in [-50, -15] N/rad^2, Kb3 in [300, 900] N/rad^3; 2: [-40, 0] x
[100, 700]), each run as an identification makes it (:func:`flutterlab.identify.runs.hbm_branch`: H = 5, Hill at
every point, the second flutter onset, 150-350 m/s, max_step 0.1, at most 150 points, stopped at 1.02 x the
medium budget's amplitude grid top of that dataset's pseudo data).  One warm-up run first (the onset analysis,
which a worker process does once).  Prints and writes (``bench/results/tr9_runs.json``): process CPU time
(best and median of ``--repeat`` passes), points, CPU per point, the Hill tracker's rejected steps by reason
and its dense fallbacks (load-independent counts), the load average and a speed probe (the one of
bench_tr9_identify).  ``--profile`` prints the cProfile table of one more pass (the 25 largest own times).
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
from bench_tr9_identify import speed_probe  # noqa: E402  (bench/ is the script's folder: on sys.path)

HERE = Path(__file__).resolve().parent
#: narrow prior boxes and amplitude stops (1.02 x 1.15 x the largest pseudo amplitude, seed 1, H = 5) by dataset
BOXES = {1: ((-50.0, -15.0), (300.0, 900.0), "beta_1C", 0.2853),
         2: ((-40.0, 0.0), (100.0, 700.0), "tip_deflection", 0.5417)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--dataset", type=int, choices=sorted(BOXES), default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--out", default=str(HERE / "results" / "tr9_runs.json"))
    a = ap.parse_args(argv)

    import flutterlab.continuation as continuation
    from flutterlab.identify.runs import RunSpec, hbm_branch

    kb2, kb3, dof, stop = BOXES[a.dataset]
    spec = RunSpec("tr9", ("Kb2", "Kb3"), dof, harmonics=5,
                   options=dict(hopf_index=1, v_min=150.0, v_max=350.0, max_step=0.1, max_points=150,
                                amplitude_stop=stop, measure="amp"))
    rng = np.random.default_rng(a.seed)
    thetas = np.column_stack([rng.uniform(*kb2, a.runs), rng.uniform(*kb3, a.runs)])
    made = []  # the continuations of a pass (their trackers' counts)
    init = continuation.Continuation.__init__

    def recording(self, *args, **kw):
        init(self, *args, **kw)
        made.append(self)

    continuation.Continuation.__init__ = recording
    probe0, load0 = speed_probe(), os.getloadavg()[0]
    hbm_branch(spec.item(thetas[0]))  # warm-up: the onset analysis of this process
    cpus, counts = [], None
    for _ in range(a.repeat):
        made.clear()
        c0 = time.process_time()
        points = sum(hbm_branch(spec.item(t))["n_points"] for t in thetas)
        cpus.append(time.process_time() - c0)
        failures, dense = {}, 0
        for c in made:
            tr = c._tracker
            if tr is None:
                continue
            dense += tr.n_dense
            for k, v in tr.failures.items():
                failures[k] = failures.get(k, 0) + v
        counts = {"points": points, "dense_fallbacks": dense, "rejected_steps": dict(sorted(failures.items()))}
    if a.profile:
        import cProfile
        import pstats

        pr = cProfile.Profile()
        pr.enable()
        for t in thetas:
            hbm_branch(spec.item(t))
        pr.disable()
        pstats.Stats(pr).sort_stats("tottime").print_stats(25)
    continuation.Continuation.__init__ = init
    res = {"dataset": a.dataset, "runs": a.runs, "seed": a.seed, "repeat": a.repeat, "options": spec.options,
           "cpu_best_s": min(cpus), "cpu_median_s": float(np.median(cpus)), **counts,
           "cpu_per_point_ms": 1e3 * min(cpus) / counts["points"],
           "speed_probe_s": {"start": probe0, "end": speed_probe()},
           "load_average_1min": [load0, os.getloadavg()[0]],
           "machine": platform.processor() or platform.machine(), "python": platform.python_version()}
    print(f"{a.runs} runs (dataset {a.dataset}): {counts['points']} points, CPU best {res['cpu_best_s']:.2f} s, "
          f"median {res['cpu_median_s']:.2f} s, {res['cpu_per_point_ms']:.2f} ms per point; dense fallbacks "
          f"{counts['dense_fallbacks']}, rejected steps {counts['rejected_steps']}; speed probe "
          f"{res['speed_probe_s']['start']:.3f} / {res['speed_probe_s']['end']:.3f} s")
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
