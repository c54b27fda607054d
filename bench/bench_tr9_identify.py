"""Benchmark: SDB / IDB / PIDB identification of the TR9 gimbal stiffness (Kb2, Kb3) from pseudo data
(issue #5, thesis §6.5-6.7, Tables 6.3-6.7), driven through the command line.

    OPENBLAS_NUM_THREADS=1 python bench/bench_tr9_identify.py [--budget small|full] [--datasets 1,2]
        [--methods sdb,idb,pidb] [--workers 1] [--seed 1] [--pseudo-seed 1] [--prior thesis|narrow]
        [--sigma-rule mean5|thesis] [--work DIR] [--out bench/results/tr9_identify.json] [--concurrent]

For each dataset D (1: beta_1C amplitude in rad, truth Kb2 = -31.32 N/rad^2, Kb3 = 590.6 N/rad^3;
2: wing-tip vertical deflection ``tip_deflection`` in m, truth -20.04, 379.0; thesis Table 6.2):

1. ``flutterlab pseudo tr9 --dataset D --seed S --out WORK/pseudo_dsD_seedS.csv`` (a subprocess, so the
   CLI is what is exercised): 6 points at stratified random arclengths of the whirl branch from the
   second flutter onset (296.2 m/s) over [150, 350] m/s, continued at H = 12, 5 % Gaussian noise on
   V and on the amplitude, stability labels; ``.json`` beside it holds the truth and noise-free values.
2. for each method, ``flutterlab identify tr9 --data ... --dof beta_1C|tip_deflection --params Kb2,Kb3
   --prior ... --method M --sigma SIGMA_V --harmonics 5 --seed SEED --workers N --store WORK/runs.sqlite
   --out WORK/BUDGET/dsD_M --setting features=auto,hopf_index=1,v_min=150,v_max=350,sigma_amp=SIGMA_A
   [budget settings]``, then ``summary.json`` and ``iterations.csv`` of each are read.

Collected per method: posterior mean, std, COV and 95 % interval per parameter, whether the interval
contains the truth, accuracy 1 - |mean - truth| / |truth| (thesis "K_beta accuracy"), HBM runs
(computed / reused from the store), iterations, wall time, fraction of the observations inside the
polymorphic band, the per-iteration table (thesis Tables 6.4, 6.7), next to the thesis' numbers.

Widths (``--sigma-rule``).  The thesis (§6.7.1) sets sigma_p to "5 % of the mean values for both
velocity and LCO amplitude" and quotes 6.19 m/s with 2.6e-3 rad (dataset 1) and 1e-3 m (dataset 2).
Those figures are not 5 % of the means of our reconstruction's pseudo data (mean V about 248 and
281 m/s, mean amplitudes about 0.17 rad and 0.25 m; 6.19 m/s would be 5 % of 124 m/s, below the
150-350 m/s range of the branch), so by default (``mean5``) the rule is applied to our data:
sigma_V = 0.05 mean(V_obs) (m/s), sigma_amp = 0.05 mean(amp_obs) (rad or m), which matches the 5 %
noise of the pseudo data.  ``--sigma-rule thesis`` uses the thesis' absolute numbers.

Priors (``--prior``).  ``thesis`` (default): dataset 1 Kb2 in [-100, 0], Kb3 in [0, 1000]; dataset 2
[-100, 100] x [-1000, 1000] (thesis Tables 6.3, 6.6).  Checked before writing this script with single
runs (H = 5, hopf_index = 1, v in [150, 350] m/s) on a 5 x 5 grid over each box, corners included: all
50 runs gave usable (finite) arclength features, 3-9 s each; but the branches change topology over
the boxes -- for Kb2 <= -50 the branch turns back to v_min = 150 m/s at small amplitude without a
stable part, for Kb2 >= 0 it leaves the Hopf speed upwards to v_max without a fold, and only a small
region around the truth (3 of the 25 grid points for dataset 1, none for dataset 2) has the folded
branch with a stable part that the data show.  The thesis boxes are therefore kept (no run fails),
and ``narrow`` (dataset 1 Kb2 [-50, -15], Kb3 [300, 900]; dataset 2 [-40, 0] x [100, 700], each
containing the truth with margin) is offered for a cheaper, better-conditioned study.

Budgets (``--budget``).  ``small``: 4 comparison runs and increments of 4 runs, at most 12 (SDB) or 8
(IDB / PIDB) training runs per iteration, three iterations at most, 300 TMCMC samples: a check that
the whole chain works (about 10 minutes on one worker: 68 runs of ~6 s), not a result.  ``full``: in the spirit of
thesis Table 6.3 -- increments of 10 runs, 20 comparison runs, accuracy A = 0.5 % (SDB) / 2 %
(IDB, PIDB), at most 500 (SDB) / 200 training runs per iteration, IDB L = 3, PIDB up to 6 iterations,
2000 TMCMC samples, 1000 band draws.  The thesis' SDB split its prior into four quadrants with four
surrogates (Fig. 6.14); ours fits one surrogate over the whole box.

All runs go to one SQLite run store (``WORK/runs.sqlite``), so re-running the script (or another
method or budget with the same designs) reuses every finished run.  The pseudo data are generated
at H = 12 (``tr9_pseudo_data``'s default, the multipliers near the Neimark-Sacker point being off
at low H) and identified at H = 5, so the identification sees some discretisation error.

``--concurrent`` runs as many identifications at a time as there are datasets (``--slots``): first each dataset's
first method (with its pseudo data), then its other methods, which find that method's first design in the store
(longest expected first: PIDB, IDB); each identification still has ``--workers`` worker processes.  An
identification alone leaves one core idle while its main process samples, fits surrogates and estimates the
evidence; concurrent ones fill those gaps with the others' runs.  ``--release sampling`` lets the other methods
start as soon as the first one samples (its first iteration's runs are then all in the store; the first method
then holds no slot): more identifications overlap, but measured on 2 cores the machine then spent more CPU
(426 s with 3 slots against 402 s with the default ``finish`` and 2 slots, 630 runs each), so it is not the default.
Nor is ``--slots 3`` with ``finish`` (2026-12-24, one pass each: 197 s wall and 384 s CPU against 177 s and 338 s with
2 slots).  Best and median of repeated passes: bench/bench_tr9_identify_repeat.py.
Each row records when its identification started and ended, and the result the CPU seconds the whole machine spent
(``machine_cpu_time_s``, from /proc/stat: the worker processes included) and a speed probe at the start and end
(``speed_probe_s``), which tell a slower machine from a worse schedule.

Writes ``bench/results/tr9_identify.json`` (``--out``) and prints the table.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_WORK = Path(os.environ.get("FLUTTERLAB_BENCH_WORK", "/tmp/flutterlab-bench-tr9-identify"))

#: dataset -> (observed quantity, unit, truth)
DATASETS = {1: ("beta_1C", "rad", {"Kb2": -31.32, "Kb3": 590.6}),
            2: ("tip_deflection", "m", {"Kb2": -20.04, "Kb3": 379.0})}

PRIORS = {
    "thesis": {1: {"Kb2": (-100.0, 0.0), "Kb3": (0.0, 1000.0)},
               2: {"Kb2": (-100.0, 100.0), "Kb3": (-1000.0, 1000.0)}},
    "narrow": {1: {"Kb2": (-50.0, -15.0), "Kb3": (300.0, 900.0)},
               2: {"Kb2": (-40.0, 0.0), "Kb3": (100.0, 700.0)}},
}

#: thesis sigma_p: 6.19 m/s; amplitude widths 2.6e-3 rad (dataset 1), 1e-3 m (dataset 2)
THESIS_SIGMA = {1: (6.19, 2.6e-3), 2: (6.19, 1e-3)}

COMMON_SETTINGS = {"features": "auto", "hopf_index": 1, "v_min": 150, "v_max": 350}

BUDGETS = {
    "small": {
        "all": {"n_increment": 4, "n_validation": 4, "n_samples": 300, "n_band_samples": 100, "max_extensions": 0},
        "sdb": {"max_train": 12, "min_train": 8},
        "idb": {"max_train": 8, "min_train": 4, "n_iterations": 3},
        "pidb": {"max_train": 8, "min_train": 4, "max_iterations": 3},
    },
    "medium": {  # what fits in about an hour on two workers: a fifth to a half of the thesis' runs
        "all": {"n_increment": 10, "n_validation": 20, "n_samples": 2000, "n_band_samples": 1000},
        "sdb": {"accuracy": 0.005, "max_train": 200, "min_train": 100},
        "idb": {"accuracy": 0.02, "max_train": 100, "n_iterations": 3},
        "pidb": {"accuracy": 0.02, "max_train": 100, "max_iterations": 5},
    },
    "full": {
        "all": {"n_increment": 10, "n_validation": 20, "n_samples": 2000, "n_band_samples": 1000},
        "sdb": {"accuracy": 0.005, "max_train": 500, "min_train": 300},
        "idb": {"accuracy": 0.02, "max_train": 200, "n_iterations": 3},
        "pidb": {"accuracy": 0.02, "max_train": 200, "max_iterations": 6},
    },
}

# Thesis Tables 6.3/6.4 (dataset 1) and 6.6/6.7 (dataset 2): final mean and std ("mean +- std" of the last
# iteration row), COV and K_beta accuracy as printed, "f runs" (distinct HBM training runs), iterations,
# and the iteration rows (training runs / held, f-hat accuracy, f-hat std, sigma_p^n, Kb2, Kb3 mean +- std).
THESIS = {
    1: {
        "sdb": {"Kb2": {"mean": -31.63, "std": 0.65, "cov": 0.0206, "accuracy": 0.990},
                "Kb3": {"mean": 643.8, "std": 21.7, "cov": 0.0337, "accuracy": 0.910},
                "runs": 500, "iterations": 1,
                "table": [[1, "450 / 0", 0.938, 0.1141, "5%", "-31.63 +- 0.65", "643.8 +- 21.7"]],
                "note": "Table 6.3 gives 500 runs (text: 'a total training dataset of 500 samples'), Table 6.4 "
                        "450 / 0; four quadrant surrogates (Fig. 6.14)"},
        "idb": {"Kb2": {"mean": -28.50, "std": 1.21, "cov": 0.0424, "accuracy": 0.910},
                "Kb3": {"mean": 526.8, "std": 42.2, "cov": 0.0800, "accuracy": 0.892},
                "runs": 234, "iterations": 3,
                "table": [[1, "120 / 0", 0.9185, 0.1402, "15%", "-25.54 +- 5.41", "550.6 +- 232.3"],
                          [2, "80 / 11", 0.9650, 0.0620, "10%", "-27.06 +- 4.65", "520.6 +- 178.7"],
                          [3, "90 / 45", 0.9751, 0.0360, "5%", "-28.49 +- 1.21", "526.8 +- 42.2"]]},
        "pidb": {"Kb2": {"mean": -28.06, "std": 0.44, "cov": 0.0158, "accuracy": 0.896},
                 "Kb3": {"mean": 493.4, "std": 13.4, "cov": 0.0271, "accuracy": 0.836},
                 "runs": 294, "iterations": 3,
                 "table": [[1, "120 / 0", 0.9185, 0.1402, "14.02%", "-25.41 +- 4.41", "517.3 +- 179.7"],
                           [2, "90 / 5", 0.962, 0.0502, "4.02%", "-28.06 +- 1.98", "520.4 +- 66.4"],
                           [3, "100 / 11", 0.9884, 0.02, "5%", "-28.06 +- 0.44", "493.5 +- 13.4"]],
                 "note": "Kb3 mean 493.4 in Table 6.3, 493.5 in Table 6.4"},
    },
    2: {
        "sdb": {"Kb2": {"mean": -15.31, "std": 0.85, "cov": 0.0558, "accuracy": 0.764},
                "Kb3": {"mean": 269.2, "std": 19.2, "cov": 0.0712, "accuracy": 0.710},
                "runs": 800, "iterations": 1,
                "table": [[1, "800 / 0", 0.9071, 0.1116, "5%", "-15.31 +- 0.85", "269.2 +- 19.2"]],
                "note": "Kb3 accuracy not printed (1 - 109.8/379 = 71.0 %); Table 6.6's COV 5.58 % of Kb2 is "
                        "0.85/15.31"},
        "idb": {"Kb2": {"mean": -18.42, "std": 1.20, "cov": 0.0653, "accuracy": 0.919},
                "Kb3": {"mean": 334.9, "std": 28.5, "cov": 0.0853, "accuracy": 0.884},
                "runs": 226, "iterations": 3,
                "table": [[1, "120 / 0", 0.7157, 0.3389, "15%", "-16.38 +- 2.83", "332.4 +- 66.0"],
                          [2, "80 / 4", 0.9585, 0.0875, "10%", "-17.68 +- 1.90", "325.6 +- 43.6"],
                          [3, "90 / 60", 0.9804, 0.0316, "5%", "-18.43 +- 1.20", "334.9 +- 28.5"]],
                "note": "Kb2 mean -18.42 in Table 6.6, -18.43 in Table 6.7"},
        "pidb": {"Kb2": {"mean": -19.80, "std": 1.22, "cov": 0.0616, "accuracy": 0.988},
                 "Kb3": {"mean": 359.2, "std": 27.9, "cov": 0.0779, "accuracy": 0.948},
                 "runs": 290, "iterations": 4,
                 "table": [[1, "120 / 0", 0.7157, 0.3389, "33.89%", "-16.53 +- 5.28", "351.9 +- 137.3"],
                           [2, "70 / 5", 0.9347, 0.1039, "10.39%", "-18.98 +- 3.43", "348.2 +- 99.2"],
                           [3, "100 / 15", 0.9698, 0.0545, "5.45%", "-19.51 +- 1.91", "353.4 +- 43.6"],
                           [4, "70 / 50", 0.9894, 0.0207, "5%", "-19.80 +- 1.22", "359.2 +- 27.9"]]},
    },
}
THESIS_NOTES = [
    "'f runs' of Tables 6.3/6.6 are distinct HBM training runs: the 'f runs / held' rows of Tables 6.4/6.7 "
    "count the held runs in each iteration's total (e.g. dataset 1 IDB 120 + (80 - 11) + (90 - 45) = 234).",
    "Kb accuracy = 1 - |mean - truth| / |truth|; std from the last iteration's 'mean +- std' in Tables 6.4/6.7.",
    "Thesis sigma_p = 6.19 m/s for both datasets with 2.6e-3 rad / 1e-3 m amplitude widths (Tables 6.3, 6.6).",
]


# ---------------------------------------------------------------------------------------------- helpers
def _env():
    env = dict(os.environ)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    src = HERE.parent / "src"
    if src.is_dir():  # the checkout's package, even when it is not installed
        env["PYTHONPATH"] = str(src) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _cli(args, log: Path, tag: str = "", on_line=None) -> tuple[int, float]:
    """Run ``flutterlab ARGS`` (``python -m flutterlab.cli``); stderr and stdout go to ``log`` and are echoed
    (each line after ``tag``, which tells concurrent chains apart) and passed to ``on_line`` if given."""
    cmd = [sys.executable, "-m", "flutterlab.cli", *map(str, args)]
    t0 = time.perf_counter()
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "w") as fh:
        fh.write("$ flutterlab " + " ".join(map(str, args)) + "\n")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_env())
        try:
            for line in proc.stdout:
                fh.write(line)
                fh.flush()
                print("    " + tag + line.rstrip(), flush=True)
                if on_line is not None:
                    on_line(line)
            rc = proc.wait()
        except KeyboardInterrupt:  # let the identification cancel, save and close its worker pool
            proc.send_signal(signal.SIGINT)
            proc.wait()
            raise
    return rc, time.perf_counter() - t0


def _settings_args(settings: dict) -> list[str]:
    return ["--setting", ",".join(f"{k}={v}" for k, v in settings.items())]


def method_settings(budget: str, method: str, sigma_amp: float) -> dict:
    b = BUDGETS[budget]
    return {**COMMON_SETTINGS, "sigma_amp": f"{sigma_amp:.6g}", **b["all"], **b[method]}


def run_budget_bound(budget: str, method: str) -> int:
    """Upper bound of the HBM runs of one identification under ``budget`` (no held runs, no extensions)."""
    b = {**BUDGETS[budget]["all"], **BUDGETS[budget][method]}
    per_iteration = b["n_validation"] + b["max_train"]
    iters = {"sdb": 1, "idb": b.get("n_iterations", 3), "pidb": b.get("max_iterations", 6)}[method]
    return int(iters * per_iteration)


def _read_iterations(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    keep = ("iteration", "runs_new", "runs_made", "runs_reused", "runs_held", "runs_failed", "n_train", "accuracy",
            "surrogate_std", "sigma_p", "sigma_likelihood", "Kb2_mean", "Kb2_std", "Kb3_mean", "Kb3_std",
            "Kb2_prior_lower", "Kb2_prior_upper", "Kb3_prior_lower", "Kb3_prior_upper", "fraction_in_band",
            "wall_time_s")
    out = []
    for r in rows:
        d = {}
        for k in keep:
            v = r.get(k, "")
            d[k] = None if v in ("", None) else (int(float(v)) if k in ("iteration", "runs_new", "runs_made",
                                                                        "runs_reused", "runs_held", "runs_failed",
                                                                        "n_train") else float(v))
        out.append(d)
    return out


def _store_times(store: Path, keys) -> dict:
    """Wall time and point count of the stored runs ``keys`` (the runs computed in this invocation)."""
    from flutterlab.execution import RunStore

    if not store.exists() or not keys:
        return {"n": 0}
    st = RunStore(store)
    t, npts, failed = [], [], 0
    for k in keys:
        rec = st.get(k)
        if rec is None:
            continue
        if not rec.ok or rec.result is None:
            failed += 1
            continue
        t.append(float(rec.result.get("wall_time_s", float("nan"))))
        npts.append(int(rec.result.get("n_points", 0)))
    st.close()
    if not t:
        return {"n": 0, "failed": failed}
    t = np.array(t)
    return {"n": int(t.size), "failed": failed, "mean_s": float(np.mean(t)), "median_s": float(np.median(t)),
            "min_s": float(np.min(t)), "max_s": float(np.max(t)), "mean_points": float(np.mean(npts))}


def _store_keys(store: Path) -> set:
    from flutterlab.execution import RunStore

    if not store.exists():
        return set()
    st = RunStore(store)
    try:
        return set(st.keys())
    finally:
        st.close()


def _provenance() -> dict:
    """The checkout the subprocesses ran: commit and the paths under src/ that differ from it."""
    root = HERE.parent
    out = {"root": str(root)}
    try:
        out["commit"] = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                       check=True).stdout.strip()
        st = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--", "src"], capture_output=True,
                            text=True, check=True).stdout
        out["modified_under_src"] = [line[3:] for line in st.splitlines() if line.strip()]
    except (OSError, subprocess.CalledProcessError):
        out["commit"] = None
    return out


# ---------------------------------------------------------------------------------------------- steps
def make_pseudo(dataset: int, seed: int, work: Path, harmonics: int = 12) -> dict:
    csv_path = work / f"pseudo_ds{dataset}_seed{seed}_H{harmonics}.csv"
    rc, wall = _cli(["pseudo", "tr9", "--dataset", dataset, "--seed", seed, "--harmonics", harmonics,
                     "--out", csv_path], work / "logs" / f"pseudo_ds{dataset}_seed{seed}_H{harmonics}.log",
                    tag=f"[ds{dataset}] ")
    if rc != 0:
        raise SystemExit(f"flutterlab pseudo failed (exit {rc}); see {work / 'logs'}")
    side = json.loads(csv_path.with_suffix(".json").read_text())
    return {**side, "csv": str(csv_path), "wall_time_s": wall}


_T0 = time.perf_counter()  # the benchmark's start (main resets it): rows record when each identification ran


def _cpu_seconds() -> float:
    """CPU seconds the whole machine has spent (user + system, every core; /proc/stat): the work of the
    identifications and of their worker processes, whichever process it ran in (NaN where unavailable)."""
    try:
        with open("/proc/stat") as fh:
            f = fh.readline().split()
        return (int(f[1]) + int(f[2]) + int(f[3])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")


def speed_probe(repeat: int = 5) -> float:
    """Best of ``repeat`` timings (s) of a fixed workload on one core: 20 eigenvalue problems of a seeded 198 x 198
    real matrix (the size of a TR9 H = 5 dense Hill solve).  Recorded at the start and the end of a pass, so that
    passes on a machine whose speed drifts can be compared."""
    A = np.random.default_rng(0).standard_normal((198, 198))
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(20):
            np.linalg.eigvals(A)
        best = min(best, time.perf_counter() - t)
    return best


def run_method(dataset: int, method: str, pseudo: dict, a, work: Path, on_line=None) -> dict:
    quantity, unit, truth = DATASETS[dataset]
    prior = PRIORS[a.prior][dataset]
    V = np.array(pseudo["observations"]["V"])
    A = np.array(pseudo["observations"]["amplitude"])
    if a.sigma_rule == "mean5":
        sigma_v, sigma_a = 0.05 * float(V.mean()), 0.05 * float(A.mean())
    else:
        sigma_v, sigma_a = THESIS_SIGMA[dataset]
    settings = method_settings(a.budget, method, sigma_a)
    out = work / a.budget / f"ds{dataset}_{method}"
    args = ["identify", "tr9", "--data", pseudo["csv"], "--dof", quantity, "--params", "Kb2,Kb3"]
    for n, (lo, hi) in prior.items():
        args += ["--prior", f"{n}={lo:g}:{hi:g}"]
    args += ["--method", method, "--sigma", f"{sigma_v:.6g}", "--harmonics", a.harmonics, "--seed", a.seed,
             "--workers", a.workers, "--store", work / "runs.sqlite", "--out", out, *_settings_args(settings)]
    started = time.perf_counter() - _T0
    rc, wall = _cli(args, work / "logs" / f"{a.budget}_ds{dataset}_{method}.log", tag=f"[ds{dataset} {method}] ",
                    on_line=on_line)
    row = {"dataset": dataset, "method": method, "quantity": quantity, "unit": unit, "exit_status": rc,
           "command": "flutterlab " + " ".join(map(str, args)), "wall_time_s": wall, "started_s": started,
           "ended_s": started + wall, "truth": truth,
           "prior": {k: list(v) for k, v in prior.items()}, "sigma_V_m_s": sigma_v, f"sigma_amp_{unit}": sigma_a,
           "settings": settings, "thesis": THESIS[dataset][method]}
    summ_path = out / "summary.json"
    if rc not in (0, 3) or not summ_path.exists():  # 3: a finished result that says "not converged"
        row["status"] = "failed"
        row["message"] = f"exit status {rc}; see {work / 'logs'}"
        return row
    s = json.loads(summ_path.read_text())
    params = {}
    for n, p in s["parameters"].items():
        t = truth[n]
        lo, hi = p["ci95"]
        params[n] = {"mean": p["mean"], "std": p["std"], "cov": p["cov"], "ci95": p["ci95"],
                     "ci95_contains_truth": bool(lo <= t <= hi), "accuracy": 1.0 - abs(p["mean"] - t) / abs(t)}
    row.update({
        "status": s["status"], "message": s["message"], "parameters": params,
        "hbm_runs": s["hbm_runs"], "runs_made": s["runs_made"], "runs_reused": s["runs_reused"],
        "iterations": s["iterations"], "identification_wall_time_s": s["wall_time_s"],
        "fraction_in_band": s["fraction_in_band"], "fraction_in_aleatory_band": s["fraction_in_aleatory_band"],
        "in_band": s["in_band"], "surrogate_accuracy": s["accuracy"], "surrogate_std_m_s": s["surrogate_std"],
        "log_evidence": s["log_evidence"], "features_used": s["settings"].get("features_used"),
        "table": _read_iterations(out / "iterations.csv"),
    })
    return row


def _fmt_param(p):
    if p is None:
        return f"{'failed':>27s}"
    cov = f"{100 * p['cov']:5.1f}" if abs(p["cov"]) < 9.995 else " >999"
    acc = f"{100 * p['accuracy']:6.1f}" if p["accuracy"] > -9.995 else "  <-999"
    return f"{p['mean']:8.2f} ({cov} %, {acc} %{'*' if p['ci95_contains_truth'] else ' '})"


def print_table(rows):
    print()
    print("ds method |  Kb2 mean (COV, accuracy)  |  Kb3 mean (COV, accuracy)  | runs made/reused | iters | wall s  | "
          "in band || thesis: Kb2, Kb3 (COV), runs, iters")
    for r in rows:
        t = r["thesis"]
        ps = r.get("parameters", {})
        runs = f"{r.get('runs_made', 0):4d} / {r.get('runs_reused', 0):<4d}" if "runs_made" in r else "   failed  "
        band = r.get("fraction_in_band")
        band = f"{band:5.2f}" if band is not None else "  n/a"
        print(f"{r['dataset']:>2} {r['method']:6s} | {_fmt_param(ps.get('Kb2'))} | "
              f"{_fmt_param(ps.get('Kb3'))} |   {runs}    | {r.get('iterations', 0):5d} | "
              f"{r['wall_time_s']:7.1f} | {band}   || {t['Kb2']['mean']:.2f}, {t['Kb3']['mean']:.1f} "
              f"({100 * t['Kb2']['cov']:.2f} %, {100 * t['Kb3']['cov']:.2f} %), {t['runs']}, {t['iterations']}")
    print("(* = the 95 % interval contains the truth; accuracy = 1 - |mean - truth| / |truth|)")
    for r in rows:
        if not r.get("table"):
            continue
        print(f"\ndataset {r['dataset']} {r['method'].upper()}: iteration, training runs / held, accuracy, surrogate "
              "std m/s, sigma_p^n m/s, Kb2, Kb3, box")
        for it in r["table"]:
            print(f"  {it['iteration']}  {it['n_train']:4d} / {it['runs_held']:<4d} {100 * it['accuracy']:7.2f} %  "
                  f"{it['surrogate_std']:8.3f}  {it['sigma_p']:7.3f}  {it['Kb2_mean']:8.2f} +- {it['Kb2_std']:6.2f}  "
                  f"{it['Kb3_mean']:8.1f} +- {it['Kb3_std']:6.1f}  [{it['Kb2_prior_lower']:.4g}, "
                  f"{it['Kb2_prior_upper']:.4g}] x [{it['Kb3_prior_lower']:.4g}, {it['Kb3_prior_upper']:.4g}]")
        print("  thesis: " + "; ".join(f"{row[0]}: {row[1]}, {100 * row[2]:.2f} %, sigma_p^n {row[4]}, "
                                       f"{row[5]}, {row[6]}" for row in r["thesis"]["table"]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget", choices=sorted(BUDGETS), default="small")
    ap.add_argument("--datasets", default="1,2")
    ap.add_argument("--methods", default="sdb,idb,pidb")
    ap.add_argument("--workers", type=int, default=1, help="local worker processes of each identification")
    ap.add_argument("--seed", type=int, default=1, help="seed of the identifications")
    ap.add_argument("--pseudo-seed", type=int, default=1, help="seed of the pseudo data")
    ap.add_argument("--harmonics", type=int, default=5, help="harmonics of the identification runs")
    ap.add_argument("--pseudo-harmonics", type=int, default=12,
                    help="harmonics of the branch the pseudo data are taken from (12: converged multipliers; "
                         "equal to --harmonics: data of the very model that is identified)")
    ap.add_argument("--prior", choices=sorted(PRIORS), default="thesis")
    ap.add_argument("--sigma-rule", choices=["mean5", "thesis"], default="mean5")
    ap.add_argument("--work", default=str(DEFAULT_WORK), help="pseudo data, logs, run store and identification output")
    ap.add_argument("--out", default=str(HERE / "results" / "tr9_identify.json"))
    ap.add_argument("--concurrent", action="store_true",
                    help="run as many identifications at a time as there are datasets (a dataset's later methods "
                         "after its first), each with --workers workers: one identification's serial steps "
                         "(sampling, evidence, surrogate fits) then overlap another's runs instead of leaving a "
                         "core idle")
    ap.add_argument("--release", choices=["sampling", "finish"], default="finish",
                    help="with --concurrent: a dataset's other methods start when its first method has finished "
                         "(default) or once it samples")
    ap.add_argument("--slots", type=int, default=0,
                    help="with --concurrent: identifications at a time, a first method that samples not counted "
                         "(default: the number of datasets)")
    a = ap.parse_args(argv)
    try:
        datasets = [int(d) for d in a.datasets.split(",") if d.strip()]
    except ValueError:
        ap.error(f"--datasets must be a comma-separated list of 1 and 2, got {a.datasets!r}")
    if not datasets or any(d not in DATASETS for d in datasets):
        ap.error(f"--datasets must be a comma-separated list of 1 and 2, got {a.datasets!r}")
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    if not methods or any(m not in ("sdb", "idb", "pidb") for m in methods):
        ap.error(f"--methods must be a comma-separated list of sdb, idb, pidb, got {a.methods!r}")
    if a.workers < 1:
        ap.error(f"--workers must be >= 1, got {a.workers}")
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    store = work / "runs.sqlite"
    keys0 = _store_keys(store)
    global _T0
    t0 = _T0 = time.perf_counter()
    cpu0 = _cpu_seconds()
    probe0 = speed_probe()
    rows, pseudo_docs = [], {}

    #: per dataset: set when its first method has finished (or, with ``--release sampling``, has started to sample:
    #: its first iteration's HBM runs are then all in the store), which is when the dataset's other methods may
    #: start (their first iterations are subsets of that design: starting them earlier would compute runs twice)
    design_ready = {d: threading.Event() for d in datasets}

    def first_job(d):  # the pseudo data, then the first method (its first design serves the others)
        print(f"dataset {d} ({DATASETS[d][0]}): pseudo data", flush=True)
        pseudo_docs[d] = make_pseudo(d, a.pseudo_seed, work, a.pseudo_harmonics)

        def on_line(line):
            if "iteration 1: TMCMC" in line or "iteration 1: MCMC" in line or "iteration 1: SMC" in line:
                design_ready[d].set()

        try:
            return method_job(d, methods[0], on_line if a.release == "sampling" else None)
        finally:
            design_ready[d].set()

    def method_job(d, m, on_line=None):
        print(f"dataset {d}, {m.upper()} ({a.budget} budget):", flush=True)
        return run_method(d, m, pseudo_docs[d], a, work, on_line=on_line)

    results = {}
    slots = 1
    if a.concurrent and len(datasets) > 1:
        from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

        # as many identifications at a time as datasets (--slots); a dataset's later methods start once its first
        # one is released (see design_ready; they reuse its first design from the store), the longest expected
        # first (PIDB, IDB); a first method released while still sampling holds no slot
        order = {"pidb": 0, "idb": 1, "sdb": 2}
        waiting = sorted(((d, m) for d in datasets for m in methods[1:]), key=lambda j: (order[j[1]], j[0]))
        slots = a.slots or len(datasets)
        with ThreadPoolExecutor(slots + len(waiting)) as ex:  # threads that wait on subprocesses
            running = {ex.submit(first_job, d): (d, methods[0]) for d in datasets}
            busy = set(running)  # the jobs that hold a slot (a first method released early gives its slot up)
            while running:
                done_now, _ = wait(running, return_when=FIRST_COMPLETED, timeout=0.5)
                for f in done_now:
                    job = running.pop(f)
                    busy.discard(f)
                    results[job] = f.result()
                for f in list(busy):  # its remaining steps are serial: they overlap the next job's runs
                    d, m = running[f]
                    if m == methods[0] and design_ready[d].is_set():
                        busy.discard(f)
                ready = [j for j in waiting if design_ready[j[0]].is_set()]
                for job in ready[: max(0, slots - len(busy))]:
                    waiting.remove(job)
                    f = ex.submit(method_job, *job)
                    running[f] = job
                    busy.add(f)
    else:
        for d in datasets:
            results[(d, methods[0])] = first_job(d)
            for m in methods[1:]:
                results[(d, m)] = method_job(d, m)
    rows.extend(results[(d, m)] for d in datasets for m in methods)
    total = time.perf_counter() - t0
    cpu_total = _cpu_seconds() - cpu0
    probe1 = speed_probe()
    new_keys = sorted(_store_keys(store) - keys0)
    run_times = _store_times(store, new_keys)
    print_table(rows)

    # estimate of the full budget from the measured run time
    mean_run = run_times.get("mean_s", float("nan"))
    bound = {m: run_budget_bound("full", m) for m in ("sdb", "idb", "pidb")}
    f = {**BUDGETS["full"]["all"]}
    # fewest runs: SDB stops at min_train, IDB's later two iterations at two increments, PIDB stops after its
    # first iteration (which is SDB's first design, found in the store)
    low = (f["n_validation"] + BUDGETS["full"]["sdb"]["min_train"]) + 2 * (f["n_validation"] + 2 * f["n_increment"])
    thesis_runs = {d: {m: THESIS[d][m]["runs"] for m in THESIS[d]} for d in THESIS}
    expect = sum(thesis_runs[d][m] + BUDGETS["full"]["all"]["n_validation"] * THESIS[d][m]["iterations"]
                 for d in (1, 2) for m in ("sdb", "idb", "pidb"))
    estimate = {
        "mean_run_time_s": mean_run,
        "upper_bound_runs_per_dataset": bound,
        "upper_bound_runs_total": 2 * sum(bound.values()),
        "lower_bound_runs_total": 2 * low,
        "wall_time_h_lower_bound_1_worker": 2 * low * mean_run / 3600,
        "thesis_like_runs_total": expect,
        "note": "upper bound: every iteration draws n_validation + max_train new runs (no held runs, no reuse between "
                "methods, no box extensions); thesis-like: the thesis' training runs plus 20 comparison runs per "
                "iteration. SDB, IDB and PIDB share their first design (same seed and box), so their first iterations "
                "reuse each other's runs from the store.",
        "wall_time_h_upper_bound_1_worker": 2 * sum(bound.values()) * mean_run / 3600,
        "wall_time_h_thesis_like_1_worker": expect * mean_run / 3600,
    }
    print(f"\nHBM runs computed in this invocation: {run_times.get('n', 0)} (failed {run_times.get('failed', 0)}), "
          f"mean {mean_run:.2f} s per run; total wall time {total:.0f} s, machine CPU time {cpu_total:.0f} s; "
          f"speed probe {probe0:.3f} s at the start, {probe1:.3f} s at the end")
    print(f"full budget: at least {estimate['lower_bound_runs_total']} runs "
          f"(~{estimate['wall_time_h_lower_bound_1_worker']:.1f} h on one worker), at most {estimate['upper_bound_runs_total']} runs "
          f"(~{estimate['wall_time_h_upper_bound_1_worker']:.1f} h on one worker), thesis-like ~{expect} runs "
          f"(~{estimate['wall_time_h_thesis_like_1_worker']:.1f} h on one worker)")

    cmd = ("OPENBLAS_NUM_THREADS=1 python bench/bench_tr9_identify.py " + " ".join(
        f"--{k.replace('_', '-')}" + ("" if isinstance(v, bool) else f" {v}") for k, v in vars(a).items()
        if k not in ("out", "work") and v is not False))
    doc = {
        "benchmark": "bench/bench_tr9_identify.py",
        "source": _provenance(),
        "command": cmd,
        "budget": a.budget,
        "budget_settings": BUDGETS[a.budget],
        "common_settings": COMMON_SETTINGS,
        "harmonics": a.harmonics,
        "pseudo_harmonics": a.pseudo_harmonics,
        "seed": a.seed,
        "pseudo_seed": a.pseudo_seed,
        "workers": a.workers,
        "concurrent": bool(a.concurrent and len(datasets) > 1),
        "prior_rule": a.prior,
        "priors": {str(d): {k: list(v) for k, v in PRIORS[a.prior][d].items()} for d in datasets},
        "prior_check": "5 x 5 grids of single runs (H = 5, hopf_index 1, v in [150, 350] m/s) over both thesis boxes, "
                       "corners included: 50 of 50 usable (finite arclength features), 3-9 s per run; only 3 of 25 "
                       "(dataset 1) and 0 of 25 (dataset 2) grid points have the folded branch with a stable part; "
                       "the thesis boxes are used as they are (see the module docstring)",
        "sigma_rule": a.sigma_rule,
        "sigma_note": "mean5: sigma_V = 5 % of the mean observed speed, sigma_amp = 5 % of the mean observed amplitude "
                      "(the thesis' rule applied to our pseudo data); thesis: 6.19 m/s and 2.6e-3 rad / 1e-3 m, "
                      "the thesis' absolute numbers, which are not 5 % of our data's means",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
                    "load_average_at_end": list(os.getloadavg())},
        "wall_time_s": total,
        "machine_cpu_time_s": cpu_total,
        "speed_probe_s": {"start": probe0, "end": probe1,
                          "what": "best of 5 timings of 20 eigvals of a seeded 198 x 198 matrix on one core"},
        "slots": slots,
        "release": a.release,
        "hbm_run_times": run_times,
        "full_budget_estimate": estimate,
        "pseudo_data": {str(d): {k: v for k, v in p.items() if k not in ("read_back",)} for d, p in pseudo_docs.items()},
        "results": rows,
        "thesis_notes": THESIS_NOTES,
    }
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o)))
    print(f"wrote {out}")
    return 0 if all(r.get("status") == "completed" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
