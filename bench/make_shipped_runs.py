"""Compute the HBM runs of the app's default TR9 identification once and ship them with the package.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src nice -n 10 python bench/make_shipped_runs.py [--workers 2]
        [--store /tmp/tr9_shipped.sqlite] [--out src/flutterlab/identify/data/shipped_runs.json.gz]

The identification is the one the Identify pane starts with its defaults on the ``tr9`` model: TR9
pseudo dataset 1 (beta_1C, seed 1, generated at H = 12 by ``flutterlab.identify.tr9_pseudo_data``),
PIDB on Kb2, Kb3 over the pane's prior box, sigma_p = 10 m/s, H = 8, the ``default`` budget of
``flutterlab.ui.identify.ARCLENGTH_BUDGETS`` and the model settings (second flutter onset, 150-350 m/s).
Its settings are taken from an ``IdentifyViewer`` so that the run keys are exactly those the app
computes (the runs depend only on the seed, the data and the settings, not on the executor).  The
finished runs go to a fresh run store, which is exported with
:func:`flutterlab.identify.shipped_runs.export_runs` (every record of that store, i.e. only this
identification's runs).  Rerun it whenever ``flutterlab.execution.engine_version()`` changes: runs of
another engine version are never served.  Writes ``bench/results/shipped_runs.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--store", default="/tmp/tr9_shipped.sqlite")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "src/flutterlab/identify/data/shipped_runs.json.gz"))
    ap.add_argument("--result", default=str(Path(__file__).resolve().parent / "results/shipped_runs.json"))
    a = ap.parse_args()
    # a fresh store: one left by an earlier run of this script holds that engine's runs, which the identification would
    # reuse and export again (the engine revision names the engine, not every change of a session's work)
    for suffix in ("", "-wal", "-shm"):
        old = Path(a.store + suffix)
        if old.exists():
            old.unlink()
            print(f"removed the old store {old}", flush=True)

    from flutterlab.execution import LocalExecutor, RunStore, engine_version
    from flutterlab.identify import Identification
    from flutterlab.identify.shipped_runs import export_runs
    from flutterlab.ui.identify import IdentifyViewer

    iv = IdentifyViewer(threaded=False, use_store=False)
    iv.model = "tr9"  # the pane's TR9 defaults: pseudo data 1 (seed 1), its prior, sigma_p, harmonics
    assert iv.error == "", iv.error
    kw = dict(model=iv.model, dof=iv.dof, params=tuple(iv.params), prior={n: tuple(iv.prior[n]) for n in iv.params},
              observations=iv.observations, method=iv.method, sampler=iv.sampler, sigma=float(iv.sigma),
              harmonics=int(iv.harmonics), seed=int(iv.seed), **iv._settings())
    print({k: v for k, v in kw.items() if k != "observations"}, flush=True)
    t0 = time.perf_counter()
    ex = LocalExecutor(max_workers=a.workers)
    try:
        res = Identification(store=a.store, executor=ex,
                             progress=lambda f, m: print(f"{time.perf_counter() - t0:7.1f} s {100 * f:3.0f} % {m}",
                                                         flush=True), **kw).run()
    finally:
        ex.close()
    wall = time.perf_counter() - t0
    n = export_runs(RunStore(a.store), a.out, description=(
        "HBM runs of the app's default TR9 identification: pseudo dataset 1 (seed 1), PIDB on Kb2, Kb3, "
        f"H = {kw['harmonics']}, sigma_p = {kw['sigma']} m/s, prior {kw['prior']} (bench/make_shipped_runs.py)"))
    out = {"benchmark": "bench/make_shipped_runs.py",
           "command": f"OPENBLAS_NUM_THREADS=1 PYTHONPATH=src nice -n 10 python bench/make_shipped_runs.py --workers {a.workers}",
           "engine": engine_version(), "workers": a.workers,
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "load_average_at_end": list(os.getloadavg())},
           "settings": {k: v for k, v in kw.items() if k not in ("observations",)}}
    summ = res.summary()
    out.update({"status": summ["status"], "message": res.message, "runs_made": res.runs_made,
                "runs_reused": res.runs_reused, "iterations": len(res.records), "wall_time_s": wall,
                "runs_shipped": n, "shipped_file_bytes": Path(a.out).stat().st_size,
                "truth": iv.observations.meta.get("truth"),
                "parameters": {p: {k: summ["parameters"][p][k] for k in ("mean", "std", "ci95")}
                               for p in kw["params"]}})
    Path(a.result).write_text(json.dumps(out, indent=1, default=str))
    print(json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
