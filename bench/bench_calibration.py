"""Calibration study (simulation-based calibration) of PIDB on the rig, configuration 1 (issue #14).

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src nice -n 10 python bench/bench_calibration.py \
        [--n-truths 30] [--workers 2] [--seed 1] [--setting NAME=VALUE ...] [--out bench/results]

1. Truths ``(Ka2, Ka3)`` are drawn uniformly from the prior of rig configuration 1, ``Ka2`` in
   [0, 1500], ``Ka3`` in [0, 10000] (seeded), and kept when their branch is subcritical (an unstable
   part below the fold and a stable part above it: :func:`flutterlab.identify.pseudo_data` raises
   otherwise), until ``--n-truths`` are kept.  The rejected draws are counted.
2. Each kept truth gives 8-point pseudo data with 5 % noise on V and amplitude
   (:func:`~flutterlab.identify.pseudo_data`, the function behind ``flutterlab pseudo``; H = 5).
3. Each data set is identified with PIDB (TMCMC, H = 5, sigma_p = 5 % of the mean observed speed,
   the prior box above, a fresh run store), settings ``--setting`` on top of the defaults.
4. Per parameter: the coverage of the central 50 % and 95 % intervals (fraction of truths inside),
   with the binomial 95 % band of the nominal value for ``n`` truths, and the SBC rank of the truth
   among ``L = 99`` equal-weight posterior draws (rank histogram in 10 bins; uniform when calibrated,
   Talts et al. 2018).  Runs and wall time per identification.

A caveat stated in the output: the truths are the prior *conditioned on a subcritical branch* while
the identification's prior is the whole box; parameters that give no subcritical branch cannot
produce the data (no unstable points), so their likelihood is negligible and the two agree closely.

Writes ``calibration.json`` (every truth, its result, the table), ``calibration.csv`` (the table)
and ``calibration.png`` (coverage with the binomial band and rank histograms) into ``--out``;
``calibration_progress.jsonl`` holds one line per finished identification so that an interrupted
study keeps what it finished (``--resume`` continues it).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import stats

from flutterlab.execution import LocalExecutor
from flutterlab.identify import Identification, pseudo_data
from flutterlab.identify.cli import parse_settings
from flutterlab.models import get_model

PRIOR = {"Ka2": (0.0, 1500.0), "Ka3": (0.0, 10000.0)}
NAMES = ("Ka2", "Ka3")
L_DRAWS = 99


def draw_truths(n, seed, log=print):
    """``n`` subcritical truths and their pseudo data; returns (list of dicts, n_rejected)."""
    gen = np.random.default_rng([seed, 0])
    kept, rejected = [], 0
    base = get_model("rig-cfg1")
    while len(kept) < n:
        th = {nm: float(gen.uniform(*PRIOR[nm])) for nm in NAMES}
        try:
            obs = pseudo_data(base.with_parameters(**th), k=8, noise=0.05, rng=np.random.default_rng([seed, 1, len(kept)]),
                              dof="h", harmonics=5)
        except Exception as exc:  # no subcritical branch (or no LCO): not a truth of the study
            rejected += 1
            log(f"  rejected {th}: {type(exc).__name__}: {str(exc)[:100]}")
            continue
        kept.append({"truth": th, "obs": obs})
    return kept, rejected


def identify_one(obs, seed, workers, settings, sigma_frac=0.05):
    sigma = sigma_frac * float(np.mean(obs.V))
    with tempfile.TemporaryDirectory() as tmp:
        ex = LocalExecutor(max_workers=workers)
        t0 = time.perf_counter()
        try:
            ident = Identification("rig-cfg1", "h", NAMES, PRIOR, obs, method="pidb", sampler="tmcmc", sigma=sigma,
                                   harmonics=5, seed=seed, store=Path(tmp) / "runs.sqlite", executor=ex, **settings)
            res = ident.run()
        finally:
            ex.close()
        wall = time.perf_counter() - t0
    return res, sigma, wall


def _summarise(rows, n_rejected, args, wall_total):
    n = len(rows)
    table = []
    for j, nm in enumerate(NAMES):
        for level in (0.5, 0.95):
            key = f"in{int(level * 100)}"
            hits = int(sum(r["params"][nm][key] for r in rows))
            lo, hi = stats.binom.ppf([0.025, 0.975], n, level) / max(n, 1)
            table.append({"parameter": nm, "nominal": level, "n": n, "covered": hits, "coverage": hits / max(n, 1),
                          "binomial_band_lo": float(lo), "binomial_band_hi": float(hi),
                          "within_band": bool(lo <= hits / max(n, 1) <= hi)})
    ranks = {nm: [r["params"][nm]["rank"] for r in rows] for nm in NAMES}
    hist = {nm: np.histogram(ranks[nm], bins=10, range=(0, L_DRAWS + 1))[0].tolist() for nm in NAMES}
    chi2 = {}
    for nm in NAMES:
        h = np.asarray(hist[nm], dtype=float)
        if n:
            e = np.full(10, n / 10)
            c = float(((h - e) ** 2 / e).sum())
            chi2[nm] = {"chi2": c, "dof": 9, "p_value": float(stats.chi2.sf(c, 9))}
    statuses = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    return {
        "benchmark": "bench/bench_calibration.py",
        "command": "OPENBLAS_NUM_THREADS=1 PYTHONPATH=src nice -n 10 python " + " ".join(sys.argv),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
                    "load_average_at_end": list(os.getloadavg())},
        "workers": args.workers, "prior": PRIOR, "n_truths": n, "n_rejected_not_subcritical": n_rejected,
        "settings": parse_settings(args.setting), "sigma_frac": args.sigma_frac, "rank_draws": L_DRAWS,
        "coverage": table, "rank_histograms": hist, "rank_uniformity_chi2": chi2, "statuses": statuses,
        "hbm_runs_total": int(sum(r["hbm_runs"] for r in rows)),
        "hbm_runs_per_identification": {"mean": float(np.mean([r["hbm_runs"] for r in rows])) if rows else None,
                                        "min": min((r["hbm_runs"] for r in rows), default=None),
                                        "max": max((r["hbm_runs"] for r in rows), default=None)},
        "wall_time_per_identification_s": {"mean": float(np.mean([r["wall_time_s"] for r in rows])) if rows else None,
                                           "max": max((r["wall_time_s"] for r in rows), default=None)},
        "wall_time_total_s": wall_total,
        "caveat": "truths are the prior conditioned on a subcritical branch; the identification's prior is the whole box",
        "results": rows,
    }


def _figure(summary, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    ax = axes[0]
    tab = summary["coverage"]
    xs = np.arange(len(tab))
    ax.bar(xs, [t["coverage"] for t in tab], color=["C0" if t["within_band"] else "C3" for t in tab])
    for x, t in zip(xs, tab):
        ax.plot([x - 0.4, x + 0.4], [t["nominal"]] * 2, "k-")
        ax.fill_between([x - 0.4, x + 0.4], t["binomial_band_lo"], t["binomial_band_hi"], color="k", alpha=0.15)
    ax.set_xticks(xs, [f"{t['parameter']} {int(100 * t['nominal'])} %" for t in tab])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("coverage")
    ax.set_title(f"interval coverage, n = {summary['n_truths']} (band: binomial 95 %)")
    for ax, nm in zip(axes[1:], NAMES):
        h = summary["rank_histograms"][nm]
        n = summary["n_truths"]
        ax.bar(np.arange(10), h, width=0.9)
        lo, hi = stats.binom.ppf([0.005, 0.995], n, 0.1)
        ax.axhspan(lo, hi, color="k", alpha=0.15)
        ax.axhline(n / 10, color="k")
        ax.set_xlabel(f"rank of the truth among {L_DRAWS} draws (10 bins)")
        ax.set_title(f"SBC rank histogram, {nm}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n-truths", type=int, default=30)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--setting", action="append", default=[])
    ap.add_argument("--out", default="bench/results")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--sigma-frac", type=float, default=0.05,
                    help="sigma_p as a fraction of the mean observed speed (default 0.05, the V noise)")
    ap.add_argument("--tag", default="", help="suffix of the output files (calibration{tag}.json ...)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    settings = parse_settings(args.setting)
    tag = args.tag
    prog_path = out / f"calibration{tag}_progress.jsonl"
    done = []
    if args.resume and prog_path.exists():
        done = [json.loads(line) for line in prog_path.read_text().splitlines() if line.strip()]
    elif prog_path.exists():
        prog_path.unlink()
    t_all = time.perf_counter()
    truths, n_rej = draw_truths(args.n_truths, args.seed)
    print(f"{len(truths)} subcritical truths ({n_rej} rejected draws), {time.perf_counter() - t_all:.1f} s", flush=True)
    rows = list(done)
    for i, t in enumerate(truths):
        if i < len(done):
            continue
        res, sigma, wall = identify_one(t["obs"], args.seed + i, args.workers, settings, args.sigma_frac)
        post = res.posterior
        draws = post.resample(L_DRAWS, np.random.default_rng([args.seed, 2, i]))
        s = res.summary()
        row = {"index": i, "truth": t["truth"], "sigma_p": sigma, "status": res.status, "message": res.message,
               "hbm_runs": res.hbm_runs, "iterations": len(res.records), "wall_time_s": wall,
               "observations": {"V": t["obs"].V.tolist(), "amplitude": t["obs"].amplitude.tolist(),
                                "stable": t["obs"].stable.tolist()}, "params": {}}
        for j, nm in enumerate(NAMES):
            q = post.quantile([0.025, 0.25, 0.75, 0.975])[:, j]
            # intervals as reported (summary.json; widened when not converged)
            ci = s["parameters"][nm]["ci95"] if nm in s["parameters"] else [q[0], q[3]]
            ci50 = s["parameters"][nm].get("ci50", [q[1], q[2]])
            tv = t["truth"][nm]
            row["params"][nm] = {"mean": float(post.mean()[j]), "std": float(post.std()[j]), "ci95": list(map(float, ci)),
                                 "ci50": list(map(float, ci50)), "in95": bool(ci[0] <= tv <= ci[1]),
                                 "in50": bool(ci50[0] <= tv <= ci50[1]), "rank": int(np.sum(draws[:, j] < tv))}
        rows.append(row)
        with open(prog_path, "a") as fh:
            fh.write(json.dumps(row) + "\n")
        print(f"[{i + 1}/{len(truths)}] truth Ka2 {t['truth']['Ka2']:.0f} Ka3 {t['truth']['Ka3']:.0f}: {res.status}, "
              f"{res.hbm_runs} runs, {wall:.0f} s; " + ", ".join(
                  f"{nm} {row['params'][nm]['mean']:.0f} 95 % [{row['params'][nm]['ci95'][0]:.0f}, "
                  f"{row['params'][nm]['ci95'][1]:.0f}] {'in' if row['params'][nm]['in95'] else 'OUT'}" for nm in NAMES),
              flush=True)
        summ = _summarise(rows, n_rej, args, time.perf_counter() - t_all)
        (out / f"calibration{tag}.json").write_text(json.dumps(summ, indent=1))
    summ = _summarise(rows, n_rej, args, time.perf_counter() - t_all)
    (out / f"calibration{tag}.json").write_text(json.dumps(summ, indent=1))
    with open(out / f"calibration{tag}.csv", "w") as fh:
        keys = list(summ["coverage"][0])
        fh.write(",".join(keys) + "\n")
        for r in summ["coverage"]:
            fh.write(",".join(str(r[k]) for k in keys) + "\n")
    _figure(summ, out / f"calibration{tag}.png")
    for r in summ["coverage"]:
        print(f"{r['parameter']} {int(100 * r['nominal'])} %: {r['covered']}/{r['n']} = {r['coverage']:.2f} "
              f"(binomial band {r['binomial_band_lo']:.2f}-{r['binomial_band_hi']:.2f})"
              f"{'' if r['within_band'] else '  OUTSIDE'}")
    print(f"rank histograms {summ['rank_histograms']}; {summ['hbm_runs_total']} HBM runs, "
          f"{summ['wall_time_total_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
