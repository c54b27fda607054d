"""Benchmark: issue #13 target 3b, best and median of repeated passes of bench/bench_tr9_identify.py.

    OPENBLAS_NUM_THREADS=1 python bench/bench_tr9_identify_repeat.py [--repeat 10] [--work DIR]
        [--out bench/results/tr9_identify_repeat.json] [--best-out bench/results/tr9_identify_concurrent.json]

Runs the TR9 medium identification of both datasets with all three schemes (``--budget medium --datasets 1,2
--methods sdb,idb,pidb --workers 2 --seed 1 --pseudo-seed 1 --harmonics 5 --pseudo-harmonics 5 --prior narrow
--sigma-rule mean5 --concurrent``) ``--repeat`` times, one pass after another, each in a fresh work directory
(``DIR/passK``: its own pseudo data and an empty run store, so every pass computes all its HBM runs).  The
target is 3 min wall on 2 cores on the best pass; this machine's speed drifts by 20 % within an hour, so the
median, the worst pass, each pass's machine CPU time (from /proc/stat, worker processes included), its load
averages and speed probe are recorded as well, and whether every 95 % interval contained the truth and the
accuracies (1 - |mean - truth| / |truth|) were the same in every pass.  Writes the summary (``--out``) and the
best pass's own record (``--best-out``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ARGS = ["--budget", "medium", "--datasets", "1,2", "--methods", "sdb,idb,pidb", "--workers", "2", "--seed", "1",
        "--pseudo-seed", "1", "--harmonics", "5", "--pseudo-harmonics", "5", "--prior", "narrow",
        "--sigma-rule", "mean5", "--concurrent"]
TARGET_S = 180.0


def summarise(records: list[dict]) -> dict:
    """Best, median and worst wall time, CPU, coverage and accuracies of the passes' records."""
    walls = np.array([r["wall_time_s"] for r in records])
    cpus = np.array([r["machine_cpu_time_s"] for r in records])
    acc = [{f"ds{x['dataset']}_{x['method']}": {k: round(p["accuracy"], 4) for k, p in x["parameters"].items()}
            for x in r["results"]} for r in records]
    cover = [all(p["ci95_contains_truth"] for x in r["results"] for p in x["parameters"].values()) for r in records]
    passes = [{"wall_time_s": r["wall_time_s"], "machine_cpu_time_s": r["machine_cpu_time_s"],
               "hbm_runs": r["hbm_run_times"]["n"], "load_average_at_end": r["machine"]["load_average_at_end"],
               "speed_probe_s": {k: v for k, v in r["speed_probe_s"].items() if k != "what"},
               "all_intervals_contain_truth": c} for r, c in zip(records, cover)]
    return {"passes": passes, "n": len(records), "wall_best_s": float(walls.min()),
            "wall_median_s": float(np.median(walls)), "wall_worst_s": float(walls.max()),
            "machine_cpu_best_s": float(cpus.min()), "machine_cpu_median_s": float(np.median(cpus)),
            "target_s": TARGET_S, "meets_target_best": bool(walls.min() <= TARGET_S),
            "meets_target_median": bool(np.median(walls) <= TARGET_S),
            "all_intervals_contain_truth_in_every_pass": all(cover),
            "same_accuracies_in_every_pass": all(a == acc[0] for a in acc), "accuracies": acc[0],
            "best_pass": int(np.argmin(walls)) + 1}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="best, median and worst wall time (s) of repeated TR9 medium "
                                 "identifications (issue #13 target 3b: 180 s)")
    ap.add_argument("--repeat", type=int, default=10, help="passes, one after another (default 10)")
    ap.add_argument("--work", default="/tmp/flutterlab-bench-tr9-identify-repeat",
                    help="folder of the passes' work directories passK (default %(default)s)")
    ap.add_argument("--out", default=str(HERE / "results" / "tr9_identify_repeat.json"),
                    help="summary JSON (default bench/results/tr9_identify_repeat.json)")
    ap.add_argument("--best-out", default=str(HERE / "results" / "tr9_identify_concurrent.json"),
                    help="the fastest pass's own record (default bench/results/tr9_identify_concurrent.json)")
    a = ap.parse_args(argv)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    work, records, outs = Path(a.work), [], []
    for k in range(1, a.repeat + 1):
        d = work / f"pass{k}"
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        out = d / "result.json"
        with open(d / "log.txt", "w") as log:
            subprocess.run([sys.executable, str(HERE / "bench_tr9_identify.py"), *ARGS, "--work", str(d),
                            "--out", str(out)], env=env, stdout=log, stderr=subprocess.STDOUT, check=False)
        if not out.exists():
            print(f"pass {k}: no result (see {d / 'log.txt'})")
            return 1
        records.append(json.loads(out.read_text()))
        outs.append(out)
        for f in d.glob("runs.sqlite*"):  # the store of a pass is not needed again (tens of MB)
            f.unlink()
        r = records[-1]
        print(f"pass {k}: {r['wall_time_s']:.1f} s wall, {r['machine_cpu_time_s']:.1f} s machine CPU", flush=True)
    summary = {"benchmark": "bench/bench_tr9_identify_repeat.py",
               "command": "OPENBLAS_NUM_THREADS=1 python bench/bench_tr9_identify.py " + " ".join(ARGS) + " --work DIR",
               "source": records[0].get("source"), **summarise(records)}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(summary, indent=2) + "\n")
    shutil.copyfile(outs[summary["best_pass"] - 1], a.best_out)
    print(f"{summary['n']} passes: best {summary['wall_best_s']:.1f} s, median {summary['wall_median_s']:.1f} s, worst "
          f"{summary['wall_worst_s']:.1f} s (target {TARGET_S:.0f} s); machine CPU best {summary['machine_cpu_best_s']:.0f} s, "
          f"median {summary['machine_cpu_median_s']:.0f} s; every interval contains the truth in every pass: "
          f"{summary['all_intervals_contain_truth_in_every_pass']}; wrote {a.out} and {a.best_out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
