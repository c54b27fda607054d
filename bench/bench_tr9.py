"""Benchmark: TR9 tiltrotor branches, stability cost against the time domain, harmonic convergence (issue #5).

Truth set 2 of thesis Table 6.2, (Kb2, Kb3) = (-20.04, 379.0); set 1 is summarised for comparison.
Two branches: the beta_0 branch from the first Hopf point (273.8 m/s, 150-400 m/s) and the
whirl branch from the second (296.2 m/s, 150-350 m/s).  One core (BLAS threads pinned to 1).

1. Performance at H = 8: each branch with Hill stability at every point (target < 10 s), with
   Koopman-Hill, without stability, and two time-domain alternatives for the ratio:
   * the same continuation with time-domain (shooting + monodromy) stability at every point;
   * brute-force time integration: a speed sweep over the whirl branch's stable part, each LCO
     settled by integration from the previous one (refine=False, settle_tol 1e-3): the time per
     LCO against the HBM time per branch point (thesis Fig. 6.8: HBM 30 % cheaper at H = 8).
2. Harmonic convergence (thesis Fig. 6.7) for H = 1..20 on both branches: fold speed, amplitude of
   the stable LCOs against the time domain (shooting-converged orbit), error of the largest
   multiplier and mean error of all 18 multipliers (Hill and Koopman) against time-domain
   monodromy, wall time per branch.
3. Robustness: the whirl branch with Hill stability at every point at H = 20, and the whirl
   branch's Neimark-Sacker point from time-domain monodromy (Hill at H = 8 misplaces it).

    python bench/bench_tr9.py [--repeat 3] [--skip-h20] [--quick]

Prints the figures and writes bench/results/tr9.json.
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
from scipy.optimize import linear_sum_assignment  # noqa: E402

from flutterlab import get_model  # noqa: E402
from flutterlab.continuation import Continuation  # noqa: E402
from flutterlab.linear import linear_analysis  # noqa: E402
from flutterlab.stability import compute_stability  # noqa: E402
from flutterlab.timedomain import find_periodic_orbit, settle_to_lco  # noqa: E402

try:
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover
    threadpool_limits = None

SETS = {"set1": (-31.32, 590.6), "set2": (-20.04, 379.0)}
TRUTH = "set2"
OMEGA = 48.0  # rad/s (per-rev unit)


def branch_specs(system):
    """name -> (hopf crossing, continuation options, probe speeds of the convergence study, LCO selector)."""
    onsets = linear_analysis(system, 150.0, 450.0).onsets
    return {
        "beta0": (onsets[0], dict(v_min=150.0, v_max=400.0, amplitude_max=0.6), (260.5, 263.5, 300.0), "beta_0"),
        "whirl": (onsets[1], dict(v_min=150.0, v_max=350.0, amplitude_max=1.0), (250.0, 280.0, 300.0, 320.0),
                  "beta_1C"),
    }


def largest(cont, V, dof):
    j = cont.system.dofs.index(dof)
    pts = cont.points_at_speed(V)
    return max(pts, key=lambda p: p.measures["amp"][j]) if pts else None


def set_errors(mu, ref):
    C = np.abs(np.asarray(mu)[:, None] - np.asarray(ref)[None, :])
    r, c = linear_sum_assignment(C)
    e = C[r, c]
    return float(e.max()), float(e.mean())


def summary(br, wall):
    return {
        "points": len(br), "wall_s": wall, "per_point_ms": 1e3 * wall / max(len(br), 1), "status": br.status,
        "folds_V": [f["V"] for f in br.folds],
        "stability_changes": [{"V": c["V"], "kind": c["kind"], "to_stable": c["to_stable"]} for c in br.stability_changes],
        "timings": br.timings,
    }


def run_best(system, H, stability, hopf, opts, repeat):
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        cont = Continuation(system, H, stability, hopf=hopf, **opts)
        br = cont.run()
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, br, cont)
    return best


def brute_force_sweep(system, V_start, up, down, X0):
    """Stable LCOs by time integration alone: V_start from X0, then each speed of ``up`` and then
    of ``down`` settled from the previous settled state (``down`` restarts from V_start's)."""
    out = []
    t_all = time.perf_counter()

    def settle(V, X):
        t0 = time.perf_counter()
        orb = settle_to_lco(system, V, X, refine=False, settle_tol=1e-3, rtol=1e-8, atol=1e-10)
        out.append({"V": V, "wall_s": time.perf_counter() - t0, "amp_beta_1C": orb.amplitude("beta_1C"),
                    "amp_beta_0": orb.amplitude("beta_0"), "period_s": orb.period})
        return orb.cycle.X[0]

    X = X_start = settle(V_start, X0)
    for V in up:
        X = settle(V, X)
    X = X_start
    for V in down:
        X = settle(V, X)
    out.sort(key=lambda r: r["V"])
    return out, time.perf_counter() - t_all


def convergence(system, name, hopf, opts, speeds, dof, harmonics, ref_H):
    """Fig. 6.7: per H, fold speed, stable-LCO amplitude error, Hill/Koopman multiplier errors."""
    cont = Continuation(system, ref_H, "none", hopf=hopf, **opts)
    cont.run()
    refs = {}
    for V in speeds:
        p = largest(cont, V, dof)
        orb = find_periodic_orbit(system, V, p.initial_state(), 2 * np.pi / p.omega, n_samples=1024)
        refs[V] = (orb, np.array([orb.amplitude(d) for d in system.dofs]))
    jd, j0 = system.dofs.index(dof), system.dofs.index("beta_0")
    rows = []
    for H in harmonics:
        t0 = time.perf_counter()
        c = Continuation(system, H, "none", hopf=hopf, **opts)
        br = c.run()
        wall = time.perf_counter() - t0
        row = {"H": H, "wall_none_s": wall, "points": len(br), "status": br.status,
               "fold_V": br.folds[0]["V"] if br.folds else None, "at": {}}
        for V in speeds:
            p = largest(c, V, dof)
            if p is None:
                continue
            orb, amp_td = refs[V]
            rec = {"amp_" + dof: float(p.measures["amp"][jd]), "amp_err_pct_" + dof: float(100 * abs(p.measures["amp"][jd] - amp_td[jd]) / amp_td[jd]),
                   "amp_err_pct_beta_0": float(100 * abs(p.measures["amp"][j0] - amp_td[j0]) / amp_td[j0]),
                   "amp_err_pct_max_dof": float(100 * np.max(np.abs(p.measures["amp"] - amp_td) / amp_td)),
                   "mu_max_time": orb.mu_max, "stable_time": bool(orb.stable)}
            for meth in ("hill", "koopman"):
                fl = compute_stability(meth, c.problem, p.coefficients, p.omega, p.V)
                emax, emean = set_errors(fl.multipliers, orb.multipliers)
                rec[f"mu_max_{meth}"] = fl.mu_max
                rec[f"mu_max_relerr_{meth}"] = abs(fl.mu_max - orb.mu_max) / orb.mu_max
                rec[f"mult_err_max_{meth}"] = emax
                rec[f"mult_err_mean_{meth}"] = emean
                rec[f"stable_agrees_{meth}"] = bool(fl.stable == orb.stable)
            row["at"][f"{V:g}"] = rec
        rows.append(row)
        first = row["at"].get(f"{speeds[0]:g}", {})
        print(f"  {name:5s} H={H:2d} fold {row['fold_V']:.5f}  {wall:5.2f}s  "
              + "  ".join(f"{v}: amp {r['amp_err_pct_' + dof]:.2g}% hill {r['mu_max_relerr_hill']:.1e} koop {r['mu_max_relerr_koopman']:.1e}"
                          for v, r in row["at"].items()), flush=True)
    ref_fold = rows[-1]["fold_V"]
    for r in rows:
        r["fold_dV"] = None if r["fold_V"] is None or ref_fold is None else r["fold_V"] - ref_fold
    return {"branch": name, "dof": dof, "speeds": list(speeds), "reference_H_for_guess": ref_H,
            "reference": {f"{V:g}": {"mu_max": refs[V][0].mu_max, "stable": bool(refs[V][0].stable),
                                      "amp": dict(zip(system.dofs, map(float, refs[V][1]))), "period_s": refs[V][0].period}
                          for V in speeds},
            "rows": rows}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-h20", action="store_true")
    ap.add_argument("--quick", action="store_true", help="fewer harmonic orders, no time-stability branch")
    args = ap.parse_args()
    ctx = threadpool_limits(1) if threadpool_limits else None
    if ctx:
        ctx.__enter__()
    t_start = time.perf_counter()
    res = {"model": "tr9", "truth": TRUTH, "Kb2": SETS[TRUTH][0], "Kb3": SETS[TRUTH][1], "harmonics": 8}
    sys2 = get_model("tr9", Kb2=SETS[TRUTH][0], Kb3=SETS[TRUTH][1])
    specs = branch_specs(sys2)
    res["hopf"] = {k: {"V": v[0].V, "omega_per_rev": v[0].omega / OMEGA} for k, v in specs.items()}

    # ---------------------------------------------------------------- 1. performance at H = 8
    perf = {}
    for name, (hopf, opts, _, dof) in specs.items():
        rec = {"options": opts}
        for st in ("none", "hill", "koopman"):
            wall, br, cont = run_best(sys2, 8, st, hopf, opts, args.repeat if st != "koopman" else max(1, args.repeat - 1))
            rec[st] = summary(br, wall)
            if st == "hill":
                rec["hill"]["tracker"] = {"dense": cont._tracker.n_dense, "tracked": cont._tracker.n_tracked} if cont._tracker else None
            print(f"{name:5s} H=8 {st:8s} {wall:6.2f} s  {len(br)} points  folds {[round(v, 4) for v in rec[st]['folds_V']]}"
                  f"  changes {[(round(c['V'], 3), c['kind']) for c in rec[st]['stability_changes']]}", flush=True)
        if not args.quick:
            wall, br, _ = run_best(sys2, 8, "time", hopf, opts, 1)
            rec["time"] = summary(br, wall)
            print(f"{name:5s} H=8 time     {wall:6.2f} s  {len(br)} points", flush=True)
            rec["ratio_time_stability_over_hill"] = wall / rec["hill"]["wall_s"]
        rec["meets_target_10s"] = rec["hill"]["wall_s"] < 10.0
        perf[name] = rec
    # brute-force time integration over the whirl branch's stable part
    hopf, opts, _, _ = specs["whirl"]
    cont = Continuation(sys2, 8, "none", hopf=hopf, **opts)
    cont.run()
    sweep_speeds = [240.0, 250.0, 260.0, 270.0, 280.0, 290.0, 300.0, 310.0, 320.0]
    n = sys2.n_dof
    X0 = np.zeros(2 * n)
    X0[n + sys2.dofs.index("beta_0")] = 0.3  # a generic start: at 260 m/s the response settles on the whirl LCO
    X0[n + sys2.dofs.index("beta_1C")] = 0.02
    sweep, sweep_wall = brute_force_sweep(sys2, 260.0, sweep_speeds[3:], sweep_speeds[1::-1], X0)
    for s in sweep:
        p = largest(cont, s["V"], "beta_1C")
        s["hbm_amp_beta_1C"] = float(p.measures["amp"][0])
        s["amp_rel_diff"] = abs(s["amp_beta_1C"] - s["hbm_amp_beta_1C"]) / s["hbm_amp_beta_1C"]
    per_lco_td = sweep_wall / len(sweep)
    per_pt_hill = perf["whirl"]["hill"]["wall_s"] / perf["whirl"]["hill"]["points"]
    bf = {"speeds": sweep_speeds, "lcos": sweep, "wall_s": sweep_wall, "per_lco_s": per_lco_td,
          "hbm_hill_per_point_s": per_pt_hill, "ratio_per_lco_time_over_hbm_hill": per_lco_td / per_pt_hill,
          "ratio_per_lco_time_over_hbm_none": per_lco_td / (perf["whirl"]["none"]["wall_s"] / perf["whirl"]["none"]["points"]),
          "estimated_branch_s": per_lco_td * perf["whirl"]["hill"]["points"],
          "note": "time integration finds only the stable LCOs; the HBM branch also holds the unstable ones and their multipliers"}
    perf["brute_force_time_integration"] = bf
    print(f"brute force: {per_lco_td:.2f} s per stable LCO vs HBM+Hill {1e3 * per_pt_hill:.1f} ms per point "
          f"-> ratio {bf['ratio_per_lco_time_over_hbm_hill']:.0f} (thesis: 1.4 at H = 8); max amp diff "
          f"{max(s['amp_rel_diff'] for s in sweep):.1e}", flush=True)
    res["performance_H8"] = perf

    # set 1 for comparison (which truth set)
    sys1 = get_model("tr9", Kb2=SETS["set1"][0], Kb3=SETS["set1"][1])
    res["set1"] = {}
    for name, (hopf, opts, _, _) in branch_specs(sys1).items():
        wall, br, _ = run_best(sys1, 8, "hill", hopf, opts, 1)
        res["set1"][name] = summary(br, wall)
        print(f"set1 {name:5s} H=8 hill {wall:6.2f} s folds {[round(v, 4) for v in res['set1'][name]['folds_V']]} "
              f"changes {[(round(c['V'], 3), c['kind']) for c in res['set1'][name]['stability_changes']]}", flush=True)

    # ---------------------------------------------------------------- 2. harmonic convergence
    harmonics = (1, 3, 5, 8, 12, 20) if args.quick else (1, 2, 3, 4, 5, 6, 8, 10, 12, 16, 20)
    res["harmonic_convergence"] = {}
    for name, (hopf, opts, speeds, dof) in specs.items():
        res["harmonic_convergence"][name] = convergence(sys2, name, hopf, opts, speeds, dof, harmonics, 20)

    # whirl branch: Neimark-Sacker point from time-domain monodromy (shooting from the H = 20 orbits)
    hopf, opts, _, _ = specs["whirl"]
    c20 = Continuation(sys2, 20, "none", hopf=hopf, **dict(opts, v_max=360.0))
    c20.run()
    ns_speeds = (340.0, 343.0, 345.0, 348.0, 350.0)
    mus = []
    for V in ns_speeds:
        p = largest(c20, V, "beta_1C")
        mus.append(find_periodic_orbit(sys2, V, p.initial_state(), 2 * np.pi / p.omega, n_samples=0).mu_max)
    mus = np.array(mus)
    k = int(np.flatnonzero((mus[:-1] < 1) & (mus[1:] >= 1))[0])
    V_ns = ns_speeds[k] + (1 - mus[k]) * (ns_speeds[k + 1] - ns_speeds[k]) / (mus[k + 1] - mus[k])
    res["whirl_neimark_sacker"] = {"time_domain_V": V_ns, "speeds": list(ns_speeds), "mu_max_time": mus.tolist(),
                                   "hill_H8_V": next((c["V"] for c in perf["whirl"]["hill"]["stability_changes"] if c["kind"] == "Neimark-Sacker"), None),
                                   "koopman_H8_V": next((c["V"] for c in perf["whirl"]["koopman"]["stability_changes"] if c["kind"] == "Neimark-Sacker"), None)}
    print(f"whirl Neimark-Sacker: time domain {V_ns:.2f} m/s; Hill H=8 {res['whirl_neimark_sacker']['hill_H8_V']:.2f}, "
          f"Koopman H=8 {res['whirl_neimark_sacker']['koopman_H8_V']:.2f}", flush=True)

    # ---------------------------------------------------------------- 3. robustness at H = 20
    if not args.skip_h20:
        hopf, opts, _, _ = specs["whirl"]
        wall, br, cont = run_best(sys2, 20, "hill", hopf, opts, 1)
        res["whirl_H20_hill"] = summary(br, wall)
        res["whirl_H20_hill"]["tracker"] = {"dense": cont._tracker.n_dense, "tracked": cont._tracker.n_tracked} if cont._tracker else None
        print(f"whirl H=20 hill {wall:6.2f} s {len(br)} points {br.status} folds {res['whirl_H20_hill']['folds_V']} "
              f"changes {[(round(c['V'], 4), c['kind']) for c in res['whirl_H20_hill']['stability_changes']]}", flush=True)

    res["total_wall_s"] = time.perf_counter() - t_start
    res["machine"] = platform.processor() or platform.machine()
    res["python"] = platform.python_version()
    res["load_average"] = os.getloadavg()
    print_tables(res)
    out = Path(__file__).parent / "results" / "tr9.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(res, indent=2, default=float))
    print(f"wrote {out}")


def print_tables(res):
    print("\n== performance, H = 8 (best of repeats, one core) ==")
    for name in ("beta0", "whirl"):
        r = res["performance_H8"][name]
        line = f"{name:5s} points {r['hill']['points']:4d}  none {r['none']['wall_s']:.2f} s  hill {r['hill']['wall_s']:.2f} s  koopman {r['koopman']['wall_s']:.2f} s"
        if "time" in r:
            line += f"  time-domain stability {r['time']['wall_s']:.1f} s (x{r['ratio_time_stability_over_hill']:.1f})"
        print(line)
    bf = res["performance_H8"]["brute_force_time_integration"]
    print(f"brute-force time integration {bf['per_lco_s']:.2f} s per stable LCO = x{bf['ratio_per_lco_time_over_hbm_hill']:.0f} "
          f"the HBM + Hill cost per point (x{bf['ratio_per_lco_time_over_hbm_none']:.0f} without stability)")
    for name, study in res["harmonic_convergence"].items():
        dof = study["dof"]
        print(f"\n== harmonic convergence (thesis Fig. 6.7), {name} branch, amplitude of {dof}, errors against the time domain ==")
        hdr = f"{'H':>3} {'fold V':>11} {'dV':>9} {'t [s]':>6}"
        for V in study["speeds"]:
            hdr += f" | {V:g}: {'amp%':>7} {'hill mu':>8} {'koop mu':>8} {'hill 18':>8} {'koop 18':>8}"
        print(hdr)
        for r in study["rows"]:
            line = f"{r['H']:3d} {r['fold_V'] or float('nan'):11.5f} {r['fold_dV'] if r['fold_dV'] is not None else float('nan'):9.2e} {r['wall_none_s']:6.2f}"
            for V in study["speeds"]:
                a = r["at"].get(f"{V:g}")
                if a is None:
                    line += " | " + " " * 50
                    continue
                line += (f" | {V:g}: {a['amp_err_pct_' + dof]:7.2g} {a['mu_max_relerr_hill']:8.1e} {a['mu_max_relerr_koopman']:8.1e}"
                         f" {a['mult_err_mean_hill']:8.1e} {a['mult_err_mean_koopman']:8.1e}")
            print(line)
    print(f"\ntotal {res['total_wall_s']:.0f} s")


if __name__ == "__main__":
    main()
