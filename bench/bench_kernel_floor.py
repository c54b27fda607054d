"""Benchmark: where a branch point's time goes, arithmetic kernels against Python bookkeeping (issue #13, targets 1, 3a, 5).

    python bench/bench_kernel_floor.py [--repeat 5]

For the diagrams of targets 1 and 3a (rig ``rig-cfg1-lee`` at H = 8 with ``--max-step 0.013``, ~105 points; the
quasi-steady model file at H = 9; the two TR9 branches at H = 8, truth set 2), all with Hill stability at every point,
it times every call of the arithmetic kernels of a point while the branch runs:

* ``residual``: the condensed HBM residual and its Jacobian (bordered condensation of every harmonic + one AFT);
* ``newton solve``: the bordered Newton and tangent solves (LAPACK gesv);
* ``hill setup``: the Hill tracker's pieces of p'/p at a point (eigen-decomposition of Q(V), Fourier coefficients
  of the periodic Jacobian);
* ``p'/p``: the tracker's evaluations of the log-derivative of the Hill characteristic polynomial, of which
  ``p'/p LAPACK`` is the batched inverse of the m(2H+1) matrices ``I - T_G D_R(s)`` alone;
* ``dense Hill``: the dense fallbacks (a full Hill eigenproblem of 2N(2H+1) rows).

Everything else is the branch's Python bookkeeping (predictor, step control, Newton's and the tracker's loops,
result objects).  Each kernel is timed by a wrapper whose own cost (measured on an empty call, below 1 us) is
subtracted.  The point of the split: a compiled kernel can only remove time inside the kernels' numpy calls, so when
the bookkeeping alone is above a target, the target needs the whole point loop compiled; and LAPACK's own time
(``p'/p LAPACK``, ``dense Hill``) is a floor for the current algorithm that no compiled code lowers.  One core (BLAS
threads pinned to 1).  Runs the pure-Python path (FLUTTERLAB_PURE_PYTHON=1): the analysis that led to the compiled
kernels.  Prints a table and writes bench/results/kernel_floor.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# the split it measures is the pure-Python path's (the compiled kernels of flutterlab.hbm._corrector and
# flutterlab.stability._hill_track run the same arithmetic in one call per point: nothing to wrap)
os.environ["FLUTTERLAB_PURE_PYTHON"] = "1"
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from flutterlab import get_model  # noqa: E402
from flutterlab.continuation import Continuation  # noqa: E402
from flutterlab.continuation import solver as solver_mod  # noqa: E402
from flutterlab.hbm.residual import HBMProblem  # noqa: E402
from flutterlab.linear import linear_analysis  # noqa: E402
from flutterlab.stability import hill_tracking as tracking_mod  # noqa: E402

EXAMPLE_MODEL = Path(__file__).resolve().parents[1] / "assets" / "example_model.toml"
KERNELS = ("residual", "newton solve", "hill setup", "p'/p", "p'/p LAPACK", "dense Hill")


class KernelClock:
    """Wraps the kernels (module attributes and methods) with timers; ``restore()`` puts the originals back."""

    def __init__(self):
        self.t = dict.fromkeys(KERNELS, 0.0)
        self.n = dict.fromkeys(KERNELS, 0)
        self._saved = []
        self.overhead = 0.0

    def _wrap(self, owner, name, key):
        f = getattr(owner, name)
        clock = self
        perf = time.perf_counter

        def timed(*a, **k):
            t0 = perf()
            try:
                return f(*a, **k)
            finally:
                clock.t[key] += perf() - t0
                clock.n[key] += 1

        raw = vars(owner).get(name, f)  # the descriptor itself (a staticmethod stays one)
        self._saved.append((owner, name, raw))
        setattr(owner, name, staticmethod(timed) if isinstance(raw, staticmethod) else timed)

    def install(self):
        self._wrap(HBMProblem, "residual", "residual")
        self._wrap(solver_mod, "solve_dense", "newton solve")
        self._wrap(tracking_mod.HillTracker, "_setup_new", "hill setup")
        self._wrap(tracking_mod.HillTracker, "_logderiv", "p'/p")
        self._wrap(tracking_mod.HillTracker, "_inverse_diagonals", "p'/p LAPACK")
        self._wrap(tracking_mod, "hill_stability", "dense Hill")
        # the wrapper's own cost, from an empty call
        probe = KernelClock()
        holder = type("Holder", (), {"f": staticmethod(lambda: None)})
        probe._wrap(holder, "f", "residual")
        t0 = time.perf_counter()
        for _ in range(20000):
            holder.f()
        self.overhead = (time.perf_counter() - t0) / 20000
        return self

    def restore(self):
        for owner, name, raw in reversed(self._saved):
            setattr(owner, name, raw)
        self._saved = []


def cases():
    tr9 = get_model("tr9", Kb2=-20.04, Kb3=379.0)
    onsets = linear_analysis(tr9, 150.0, 450.0).onsets
    from flutterlab.models.modelfile import load_model

    return {
        "rig H=8": (get_model("rig-cfg1-lee"), 8, dict(max_step=0.013, v_max=22.0), 0.4e-3),
        "quasi-steady H=9": (load_model(EXAMPLE_MODEL), 9, dict(max_step=0.013, v_max=60.0), 0.4e-3),
        "TR9 beta0 H=8": (tr9, 8, dict(hopf=onsets[0], v_min=150.0, v_max=400.0, amplitude_max=0.6), None),
        "TR9 whirl H=8": (tr9, 8, dict(hopf=onsets[1], v_min=150.0, v_max=350.0, amplitude_max=1.0), None),
    }


def measure(system, H, opts, repeat):
    """Best of ``repeat`` timed runs: (points, wall s, {kernel: s}, {kernel: calls}, wrapper cost s)."""
    Continuation(system, H, "hill", **opts).run()  # warm caches
    best = None
    for _ in range(repeat):
        clock = KernelClock().install()
        try:
            t0 = time.perf_counter()
            br = Continuation(system, H, "hill", **opts).run()
            wall = time.perf_counter() - t0
        finally:
            clock.restore()
        calls = sum(clock.n.values()) - clock.n["p'/p LAPACK"]  # nested in p'/p
        wall_net = wall - calls * clock.overhead
        t = {k: v - clock.n[k] * clock.overhead for k, v in clock.t.items()}
        if best is None or wall_net < best[1]:
            best = (len(br.points), wall_net, t, dict(clock.n), clock.overhead)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per case; the best is reported (default 5)")
    args = ap.parse_args()
    try:
        from threadpoolctl import threadpool_limits

        ctx = threadpool_limits(1)
    except ImportError:  # pragma: no cover
        ctx = None
    load0 = os.getloadavg()[0]
    out = {"repeat": args.repeat, "cases": {}}
    for name, (system, H, opts, target_pt) in cases().items():
        pts, wall, t, n, ovh = measure(system, H, opts, args.repeat)
        kern = sum(v for k, v in t.items() if k != "p'/p LAPACK")
        book = wall - kern
        lapack = t["p'/p LAPACK"] + t["dense Hill"]
        row = {"points": pts, "wall_s": wall, "per_point_ms": 1e3 * wall / pts,
               "kernels_s": {k: t[k] for k in KERNELS}, "calls": {k: n[k] for k in KERNELS},
               "kernels_total_s": kern, "bookkeeping_s": book, "bookkeeping_per_point_ms": 1e3 * book / pts,
               "lapack_floor_s": lapack, "wrapper_cost_us": 1e6 * ovh,
               "options": {k: (v if not hasattr(v, "V") else f"onset at {v.V:.2f} m/s") for k, v in opts.items()}}
        if target_pt is not None:
            row["target_per_point_ms"] = 1e3 * target_pt
            row["bookkeeping_alone_above_target"] = bool(book / pts > target_pt)
        else:
            row["target_branch_s"] = 0.3
            row["lapack_floor_above_target"] = bool(lapack > 0.3)
        out["cases"][name] = row
        print(f"\n{name}: {pts} points, {wall:.3f} s ({1e3 * wall / pts:.3f} ms/point)")
        for k in KERNELS:
            print(f"  {k:13s} {t[k]:8.4f} s  {n[k]:6d} calls  {1e3 * t[k] / pts:7.3f} ms/point")
        print(f"  {'bookkeeping':13s} {book:8.4f} s  {'':12s}  {1e3 * book / pts:7.3f} ms/point")
        print(f"  LAPACK alone (p'/p inverses + dense Hill): {lapack:.3f} s")
    out["load_avg_1min"] = [load0, os.getloadavg()[0]]
    out["machine"] = platform.platform()
    out["numpy"] = np.__version__
    if ctx:
        ctx.__exit__(None, None, None)
    res = Path(__file__).resolve().parent / "results" / "kernel_floor.json"
    res.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nload average {out['load_avg_1min'][0]:.2f} -> {out['load_avg_1min'][1]:.2f}; wrote {res}")


if __name__ == "__main__":
    main()
