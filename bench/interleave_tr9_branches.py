"""Benchmark: TR9's two H = 8 branches (Hill at every point, stability changes checked at H' = 10) of two source trees,
run interleaved so that both see the same load (issue #13, target 3a).

    git worktree add /tmp/wt_old <commit> && (cd /tmp/wt_old && python setup.py build_ext --inplace)
    python bench/interleave_tr9_branches.py --old /tmp/wt_old/src [--new src] [--rounds 5]

Each round runs, for each branch and each tree in turn, a fresh process that warms up once and then times ``--runs``
branches (best kept).  A shared 2-core machine's speed changes several-fold within hours (numpy's eigenvalues of a
200-square complex matrix took 14 to 172 ms on the same machine), so only runs side by side compare; the instruction
counts of bench/callgrind_continuation.py do not depend on the load.  Prints best and median per tree and branch and
the host's eigenvalue speed; writes bench/results/tr9_branches_interleaved.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r'''
import os, sys, time
os.environ["OPENBLAS_NUM_THREADS"] = "1"
from flutterlab import get_model
from flutterlab.continuation import Continuation
from flutterlab.linear import linear_analysis
s = get_model("tr9", Kb2=-20.04, Kb3=379.0)
on = linear_analysis(s, 150.0, 450.0).onsets
specs = {"beta0": (on[0], dict(v_min=150.0, v_max=400.0, amplitude_max=0.6)),
         "whirl": (on[1], dict(v_min=150.0, v_max=350.0, amplitude_max=1.0))}
hopf, kw = specs[sys.argv[1]]
Continuation(s, 8, "hill", hopf=hopf, **kw).run()
ts = []
for _ in range(int(sys.argv[2])):
    t = time.perf_counter()
    Continuation(s, 8, "hill", hopf=hopf, **kw).run()
    ts.append(time.perf_counter() - t)
print(min(ts))
'''


def eig_speed() -> float:
    import numpy as np

    rng = np.random.default_rng(0)
    A = rng.standard_normal((200, 200)) + 1j * rng.standard_normal((200, 200))
    ts = []
    for _ in range(5):
        t = time.perf_counter()
        np.linalg.eigvals(A)
        ts.append(time.perf_counter() - t)
    return min(ts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--old", required=True, help="source tree of the reference (its src/ folder, extensions built)")
    ap.add_argument("--new", default=str(ROOT / "src"))
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--runs", type=int, default=2)
    a = ap.parse_args()
    trees = {"old": a.old, "new": a.new}
    res = {k: {"beta0": [], "whirl": []} for k in trees}
    eig0 = eig_speed()
    for _ in range(a.rounds):
        for name in ("whirl", "beta0"):
            for k, src in trees.items():
                env = dict(os.environ, PYTHONPATH=src, OPENBLAS_NUM_THREADS="1")
                out = subprocess.run([sys.executable, "-c", _CHILD, name, str(a.runs)], env=env, capture_output=True,
                                     text=True, check=True).stdout
                res[k][name].append(float(out.strip().split()[-1]))
    summary = {k: {n: {"best_s": min(v), "median_s": sorted(v)[len(v) // 2]} for n, v in d.items()}
               for k, d in res.items()}
    doc = {"trees": trees, "rounds": a.rounds, "runs_per_process": a.runs, "runs": res, "summary": summary,
           "eigvals_200_ms_start": 1e3 * eig0, "eigvals_200_ms_end": 1e3 * eig_speed(),
           "load_average_1min_end": os.getloadavg()[0], "target_s": 0.3}
    for k, d in summary.items():
        print(k, {n: (round(v["best_s"], 3), round(v["median_s"], 3)) for n, v in d.items()})
    print(f"eigvals-200: {doc['eigvals_200_ms_start']:.0f} -> {doc['eigvals_200_ms_end']:.0f} ms")
    dest = ROOT / "bench" / "results" / "tr9_branches_interleaved.json"
    dest.write_text(json.dumps(doc, indent=1))
    print(f"wrote {dest}")


if __name__ == "__main__":
    main()
