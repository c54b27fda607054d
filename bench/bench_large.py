"""Large linear parts (#13 item 4, #16): time and memory of `flutterlab flutter` on random physical
second-order model files from 10 to 500 DoFs, and of an LCO branch at H = 8.

The linear analysis (`flutter`) is timed ``--flutter-repeat`` times (10) in one process: best and median.  Each
case runs in its own process (peak RSS = ru_maxrss of that process, imports included; the
baseline of an empty run is reported too).  The models are
:func:`random_model.random_second_order` (bench/random_model.py) (seed 0, one cubic DoF),
written as version-2 model files.

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/bench_large.py            # all sizes
    OPENBLAS_NUM_THREADS=1 python bench/bench_large.py --sizes 10,200 --branches 10:hill,200:hill

Writes bench/results/large.json, large.md (table) and large.png (log-log plot).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent
RESULTS = HERE / "results"

CHILD = r"""
import json, sys, time


def hwm_MB():
    # VmHWM: peak resident set of this process image (ru_maxrss would include the parent's across exec)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


t0 = time.perf_counter()
from flutterlab.models import load_model
from flutterlab.linear import linear_analysis
t_import = time.perf_counter() - t0
path, what, H, npts, stab = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
rss0 = hwm_MB()
t = time.perf_counter(); s = load_model(path); t_load = time.perf_counter() - t
out = {"n_dof": s.n_dof, "t_import": t_import, "t_load": t_load, "rss_after_import_MB": rss0}
if what == "flutter":
    times = []
    for _ in range(int(sys.argv[6])):
        t = time.perf_counter(); la = linear_analysis(s); times.append(time.perf_counter() - t)
    times.sort()
    out.update(t_flutter=times[0], t_flutter_median=times[len(times) // 2] if len(times) % 2 else
               0.5 * (times[len(times) // 2 - 1] + times[len(times) // 2]), flutter_repeat=len(times),
               flutter=[[c.V, c.omega, c.direction] for c in la.flutter], n_speeds=int(la.locus.V.size))
else:
    from flutterlab.continuation import Continuation
    t = time.perf_counter()
    c = Continuation(s, H, stab, max_points=npts)
    b = c.run()
    out.update(t_branch=time.perf_counter() - t, n_points=len(b), status=b.status, stability=stab,
               hopf=b.hopf[0]["V"] if b.hopf else None, V_end=float(b.V[-1]))
out["peak_rss_MB"] = hwm_MB()
print(json.dumps(out))
"""


def _run(path, what, H=8, npts=40, stab="hill", repeat=10):
    env = dict(os.environ, OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "1"))
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", CHILD, str(path), what, str(H), str(npts), stab, str(repeat)],
                       capture_output=True, text=True, env=env, timeout=3600)
    wall = time.perf_counter() - t
    if r.returncode:
        return {"error": r.stderr.strip().splitlines()[-1] if r.stderr else f"exit {r.returncode}", "wall": wall}
    rec = json.loads(r.stdout.strip().splitlines()[-1])
    rec["wall_process"] = wall
    return rec


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="10,20,50,100,200,300,500")
    ap.add_argument("--branches", default=("10:hill,20:hill,50:hill,100:hill,200:hill,300:hill,500:hill,"
                                           "10:none,50:none,100:none,200:none,500:none"),
                    help="comma-separated DOFS:STABILITY cases of an LCO branch at H = 8")
    ap.add_argument("--branch-points", type=int, default=40)
    ap.add_argument("--flutter-repeat", type=int, default=10, help="linear analyses per size (best and median)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from random_model import random_second_order, second_order_text

    sizes = [int(x) for x in args.sizes.split(",") if x]
    cases = [(int(c.split(":")[0]), c.split(":")[1]) for c in args.branches.split(",") if c]
    bsizes = sorted({n for n, _ in cases})
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sorted(set(sizes) | set(bsizes)):
            path = Path(tmp) / f"random-{n}.toml"
            path.write_text(second_order_text(random_second_order(n, seed=0)))
            size_MB = path.stat().st_size / 2 ** 20
            row = {"n_dof": n, "file_MB": size_MB}
            if n in sizes:
                row["flutter"] = _run(path, "flutter", repeat=args.flutter_repeat)
            for m, stab in cases:
                if m == n:
                    row[f"branch_{stab}"] = _run(path, "branch", 8, args.branch_points, stab)
            rows.append(row)
            print(json.dumps(row), flush=True)
    load = os.getloadavg()
    RESULTS.mkdir(exist_ok=True)
    meta = {"load_average": load, "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
            "flutter_repeat": args.flutter_repeat,
            "branch": {"H": 8, "points": args.branch_points, "cases": args.branches}}
    (RESULTS / "large.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    lines = ["# Large linear parts: `flutter` and an LCO branch on random second-order model files", "",
             f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; OPENBLAS_NUM_THREADS="
             f"{meta['OPENBLAS_NUM_THREADS']}; flutter: best (median) of {args.flutter_repeat} in one process; "
             "peak RSS of the process", "",
             "| DoFs | file MB | load s | flutter s (median) | speeds | peak MB | flutter V (m/s) | branch s (H=8, "
             f"{args.branch_points} pts, Hill) | branch s (no stability) | branch peak MB |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        f, b, bn = r.get("flutter", {}), r.get("branch_hill", {}), r.get("branch_none", {})
        fv = ", ".join(f"{v[0]:.4f}" for v in f.get("flutter", [])) if "flutter" in f else f.get("error", "")
        lines.append(f"| {r['n_dof']} | {r['file_MB']:.2f} | {f.get('t_load', float('nan')):.3f} | "
                     f"{f.get('t_flutter', float('nan')):.3f} ({f.get('t_flutter_median', float('nan')):.3f}) | "
                     f"{f.get('n_speeds', '')} | "
                     f"{f.get('peak_rss_MB', float('nan')):.0f} | {fv} | "
                     f"{b.get('t_branch', float('nan')):.2f} ({b.get('n_points', b.get('error', ''))}) | "
                     f"{bn.get('t_branch', float('nan')):.2f} ({bn.get('n_points', bn.get('error', ''))}) | "
                     f"{max(b.get('peak_rss_MB', 0), bn.get('peak_rss_MB', 0)):.0f} |")
    (RESULTS / "large.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
        ns = [r["n_dof"] for r in rows if "t_flutter" in r.get("flutter", {})]
        ax[0].loglog(ns, [r["flutter"]["t_flutter"] for r in rows if "t_flutter" in r.get("flutter", {})], "o-",
                     label="flutter (linear analysis)")
        ax[0].loglog(ns, [r["flutter"]["t_load"] for r in rows if "t_flutter" in r.get("flutter", {})], "s--",
                     label="model-file load")
        for stab, mk in (("hill", "^-"), ("none", "v-")):
            key = f"branch_{stab}"
            bn = [r["n_dof"] for r in rows if "t_branch" in r.get(key, {})]
            if bn:
                ax[0].loglog(bn, [r[key]["t_branch"] for r in rows if "t_branch" in r.get(key, {})], mk,
                             label=f"LCO branch H=8, {args.branch_points} pts ({stab})")
        ax[0].set_xlabel("DoFs")
        ax[0].set_ylabel("time [s]")
        ax[0].legend(fontsize=7)
        ax[1].loglog(ns, [r["flutter"]["peak_rss_MB"] for r in rows if "t_flutter" in r.get("flutter", {})], "o-",
                     label="flutter")
        bn = [r["n_dof"] for r in rows if "t_branch" in r.get("branch_hill", {})]
        if bn:
            ax[1].loglog(bn, [r["branch_hill"]["peak_rss_MB"] for r in rows if "t_branch" in r.get("branch_hill", {})],
                         "^-", label="LCO branch (hill)")
        ax[1].set_xlabel("DoFs")
        ax[1].set_ylabel("peak RSS of the process [MB]")
        ax[1].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(RESULTS / "large.png", dpi=110)
    except ImportError:
        pass


if __name__ == "__main__":
    main()
