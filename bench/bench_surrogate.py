"""Benchmark of the multi-output Kriging surrogate.

Fits 400 runs x 50 outputs (d = 2), then predicts 1000 samples with std, and
prints and writes ``bench/results/surrogate.json``.  Targets: fit < 5 s,
predict (mean + std) < 50 ms on the 2-core development machine.

The synthetic outputs mimic amplitude-grid features: speed-like values that
vary smoothly with both parameters and along the grid.

Run:  PYTHONPATH=src python bench/bench_surrogate.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from flutterlab.sampling import latin_hypercube
from flutterlab.surrogate import MultiOutputKriging, rrms

FIT_TARGET_S = 5.0
PREDICT_TARGET_S = 0.050


def synthetic_features(theta, p=50):
    """(n, 2) parameters in [0, 1500] x [0, 10000] -> (n, p) speed-like outputs."""
    a = np.linspace(0.0, 1.0, p)[None, :]  # amplitude grid
    k2 = theta[:, [0]] / 1500.0
    k3 = theta[:, [1]] / 10000.0
    return 12.0 - 3.0 * a * (1 - k2) + 6.0 * a**2 * (0.3 + k3) + 0.5 * np.sin(3 * k2 + 2 * a) * np.cos(2 * k3)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-train", type=int, default=400)
    ap.add_argument("--n-outputs", type=int, default=50)
    ap.add_argument("--n-predict", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=5, help="repeats of fit and predict (the median is reported)")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "surrogate.json"))
    args = ap.parse_args(argv)

    lo, hi = [0.0, 0.0], [1500.0, 10000.0]
    rng = np.random.default_rng(2024)
    X = latin_hypercube(lo, hi, args.n_train, rng)
    Y = synthetic_features(X, args.n_outputs)
    Xp = latin_hypercube(lo, hi, args.n_predict, rng)
    Yp = synthetic_features(Xp, args.n_outputs)

    fit_times, predict_times, predict_mean_times = [], [], []
    model = None
    for r in range(args.repeat):
        m = MultiOutputKriging(bounds=[lo, hi], random_state=r)
        t0 = time.perf_counter()
        m.fit(X, Y)
        fit_times.append(time.perf_counter() - t0)
        model = m
    model.predict(Xp, return_std=True)  # warm-up
    for _ in range(max(args.repeat, 10)):
        t0 = time.perf_counter()
        mean, std = model.predict(Xp, return_std=True)
        predict_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        model.predict(Xp)
        predict_mean_times.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    for i in range(200):
        model.predict(Xp[i : i + 1], return_std=True)
    single = (time.perf_counter() - t0) / 200

    fit_s = float(np.median(fit_times))
    pred_s = float(np.median(predict_times))
    z = np.abs(mean - Yp) / np.where(std > 0, std, np.inf)
    res = {
        "benchmark": "MultiOutputKriging fit/predict",
        "n_train": args.n_train,
        "n_outputs": args.n_outputs,
        "n_inputs": 2,
        "n_predict": args.n_predict,
        "fit_s_median": fit_s,
        "fit_s_all": fit_times,
        "predict_with_std_s_median": pred_s,
        "predict_with_std_s_min": float(np.min(predict_times)),
        "predict_mean_only_s_median": float(np.median(predict_mean_times)),
        "predict_single_sample_s": single,
        "fit_target_s": FIT_TARGET_S,
        "predict_target_s": PREDICT_TARGET_S,
        "fit_ok": fit_s < FIT_TARGET_S,
        "predict_ok": pred_s < PREDICT_TARGET_S,
        "rrms_held_out": rrms(Yp, mean),
        "coverage95_held_out": float(np.mean(z < 1.96)),
        "length_scale": model.length_scale_.tolist(),
        "noise_level": model.noise_level_,
        "machine": {
            "cpu_count": os.cpu_count(),
            "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
            "python": platform.python_version(),
            "platform": platform.platform(),
        },
    }
    print(f"fit {args.n_train} runs x {args.n_outputs} outputs: median {fit_s:.2f} s (target < {FIT_TARGET_S} s)"
          f" [{', '.join(f'{t:.2f}' for t in fit_times)}]")
    print(f"predict {args.n_predict} samples with std: median {pred_s * 1e3:.1f} ms, min "
          f"{min(predict_times) * 1e3:.1f} ms (target < {PREDICT_TARGET_S * 1e3:.0f} ms); mean only "
          f"{res['predict_mean_only_s_median'] * 1e3:.1f} ms; one sample {single * 1e3:.2f} ms")
    print(f"held-out RRMS {res['rrms_held_out']:.2e}, 95% coverage {res['coverage95_held_out']:.2f}, "
          f"load avg {res['machine']['load_avg_1min']}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")
    return res


if __name__ == "__main__":
    main()
