"""The ``flutterlab`` command line: a contract that scripts rely on (see README).

Commands
--------
``flutterlab models``                         list the built-in presets
``flutterlab flutter MODEL [--v-min A --v-max B] [--json]``
``flutterlab continue MODEL --harmonics H [--stability hill|koopman|time|none] [--v-max B]
                       [--max-points N] [--set NAME=VALUE ...] --out DIR``
``flutterlab simulate MODEL --speed V [--t-end T] [--alpha0 A | --x0 ...] [--out FILE.csv]``
``flutterlab serve [--port P] [--address A]``
``flutterlab datasets [--source NAME]``       the shipped datasets (``--data NAME``)
``flutterlab plot DIR|FILE.csv``              figure.png + figure.html of any command's output
``flutterlab identify ...`` and ``flutterlab select ...`` (identification engine)
``flutterlab pseudo MODEL --out FILE.csv [--dataset 1|2] [--k N] [--noise FRAC] [--seed S] [--harmonics H]
                     [--dof DOF] [--set NAME=VALUE ...]``   pseudo LCO observations (+ FILE.json)

MODEL is a preset name or the path of a TOML model file.  Exit status 0 on success, 2 on bad
input (the message names the problem), 1 on a failed computation.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# every command works on small dense matrices or in worker processes: BLAS threads only cost there (starting
# them adds 0.03-0.06 s to a 0.3 s `continue`, and they oversubscribe a busy machine).  A user's own setting is
# kept; this runs before numpy is first imported (importing the flutterlab package does not import it).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from .defaults import HARMONICS
from .errors import ConvergenceError, FlutterlabError, ParameterError
from .progress import Progress
from .serialize import dumps, write_csv

__all__ = ["main", "build_parser", "parse_sets", "draw_plots"]


def parse_sets(items) -> dict[str, float]:
    """``--set NAME=VALUE`` items -> SI floats (:func:`flutterlab.namevalue.parse_numbers`)."""
    from .namevalue import parse_numbers

    return parse_numbers(items, "--set")


def _model(name, sets=None):
    from . import limits
    from .models import get_model

    sysm = get_model(name, **(sets or {}))
    limits.check_system(sysm)
    return sysm


def _int_list(text: str, option: str) -> list[int]:
    try:
        out = [int(h) for h in str(text).split(",") if h.strip()]
    except ValueError:
        raise FlutterlabError(f"{option} expects comma-separated integers, got {text!r}") from None
    if not out:
        raise FlutterlabError(f"{option} is empty")
    return out


def _float_list(text: str, option: str) -> list[float]:
    try:
        return [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise FlutterlabError(f"{option} expects comma-separated numbers, got {text!r}") from None


def _dof(sysm, dof: str | None, option: str = "--dof"):
    if dof is not None and dof not in sysm.dofs:
        raise FlutterlabError(f"{option} {dof!r}: model {sysm.name!r} has the DoFs {', '.join(sysm.dofs)}")
    return dof


def draw_plots(path, enabled=True):
    """The ``--plot`` hook (:func:`flutterlab.figures.draw_plots`)."""
    from .figures import draw_plots as _draw

    _draw(path, enabled)


# ---------------------------------------------------------------------- commands
def cmd_models(args):
    from .models import get_model, list_presets

    rows = []
    for name in list_presets():
        sysm = get_model(name)
        rows.append((name, "dofs=" + ",".join(sysm.dofs), "nonlinear=" + ",".join(sysm.nonlinear_dofs),
                     "params: " + ", ".join(f"{k}={v:g}" for k, v in sysm.nonlinear_parameters.items())))
    widths = [max(len(r[j]) for r in rows) for j in range(3)]  # columns as wide as their longest entry (tr9's DoFs)
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r[:3], widths)) + "  " + r[3])
    from .models.examples import EXAMPLES

    print("shipped model files: " + ", ".join(f"example:{e}" for e in EXAMPLES))
    return 0


def cmd_flutter(args):
    from .linear import linear_analysis

    sysm = _model(args.model, parse_sets(args.set))
    u = sysm.unit_table
    sr = sysm.speed_range or (0.0, 100.0)
    v_min = sr[0] if args.v_min is None else args.v_min
    v_max = sr[1] if args.v_max is None else args.v_max
    from . import limits

    limits.check_speed_range(v_min, v_max, step=0.05)
    if args.plot and not args.out:
        raise ParameterError("--plot needs --out DIR (the figure is written into the output folder)")
    la = linear_analysis(sysm, v_min, v_max)
    tab = sysm.metadata.get("tabulated") if getattr(sysm, "metadata", None) else None
    pk = None
    if args.pk:
        if tab is None:
            raise FlutterlabError("--pk needs a model with tabulated aerodynamics ([tabulated] table)")
        from .models.tabulated import pk_flutter

        st = tab["structure"]
        pk = pk_flutter(st["M"], st["D"], st["K"], tab["gaf"], tab["density"], max(v_min, 1e-3 * v_max), v_max,
                        n_speeds=args.pk_speeds, n_modes=min(args.pk_modes, sysm.n_dof))
    if args.out:
        _write_flutter(la, sysm, v_min, v_max, Path(args.out))
    if args.json:
        from .boundaries.cli import hopf_records

        rec = {
            "flutter": hopf_records(sysm, la.flutter),
            "divergence": [{"V": c.V, "direction": c.direction} for c in la.divergence],
            "neutral": [nm.to_dict() for nm in la.neutral],
            "message": la.message,
            "units": u.to_dict(sysm.dofs),
        }
        if tab is not None:
            rec["rfa"] = tab["rfa"].summary()
            rec["rfa"]["entry_error"] = tab["rfa"].error.tolist()
        if pk is not None:
            rec["pk"] = pk.flutter
        for d, c in zip(rec["flutter"], la.flutter):  # a nondimensional model has no frequency in Hz
            d.pop("frequency_Hz", None)
            if u.has_hz:
                d["frequency_Hz"] = c.omega / (2 * np.pi)
        print(dumps(rec, indent=2))
        if args.out:
            draw_plots(args.out, args.plot)
        return 0
    sp, om = u.speed_symbol, u.angular_frequency
    label = "V" if not u.nondimensional else u.speed_symbol
    print(f"model {sysm.name}: speed range [{v_min:g}, {v_max:g}] {sp}"
          + (f" (nondimensional: {u.speed}; time {u.time})" if u.nondimensional else ""))
    if not la.flutter:
        print("  no flutter speed in range")
    from .boundaries.cli import hopf_records

    for c, rec in zip(la.flutter, hopf_records(sysm, la.flutter)):
        kind = "onset" if c.direction > 0 else "restabilisation"
        crit = f", l1 = {rec['l1']:.6g} ({rec['criticality']})" if "l1" in rec else ""
        hz = f" ({c.omega / (2 * np.pi):.5f} Hz)" if u.has_hz else ""
        print(f"  flutter ({kind}): {label} = {c.V:.6f}{'' if u.nondimensional else ' ' + sp}, "
              f"omega = {c.omega:.5f} {om}{hz}{crit}")
    if not la.divergence:
        print("  no divergence speed in range")
    for c in la.divergence:
        print(f"  divergence: {label} = {c.V:.6f}{'' if u.nondimensional else ' ' + sp}")
    if tab is not None:
        r = tab["rfa"].summary()
        i, j = r["worst_entry"]
        print(f"  aerodynamics: {r['method']} RFA of tables at {tab['gaf'].k.size} reduced frequencies, "
              f"{r['n_aero_states']} aerodynamic states; fit error per entry: median {100 * r['median_rel_error']:.2g} %, "
              f"largest {100 * r['max_rel_error']:.2g} % (Q[{sysm.dofs[i]}, {sysm.dofs[j]}]); --json lists every entry")
    if pk is not None:
        if not pk.flutter:
            print(f"  p-k on the tables ({len(pk.V)} speeds, {pk.damping.shape[1]} lowest modes): no flutter in range")
        for f in pk.flutter:
            print(f"  p-k on the tables: V = {f['V']:.6f} {sp}, omega = {f['omega']:.5f} {om}, k = {f['k']:.5f}")
    if la.message:
        print(f"  note: {la.message}")
    if args.out:
        print(f"wrote {Path(args.out) / 'rootlocus.csv'}, {Path(args.out) / 'summary.json'}")
        draw_plots(args.out, args.plot)
    return 0


def _write_flutter(la, sysm, v_min, v_max, out: Path):
    """``rootlocus.csv`` (V, then per mode: real part 1/s, frequency Hz, damping ratio) and ``summary.json``."""
    from .provenance import stamp

    loc = la.locus
    lam = loc.eigenvalues
    modes = [j for j in range(lam.shape[1]) if np.median(lam[:, j].imag) >= 0]  # one of each conjugate pair
    cols = {"V_m_s": loc.V}
    units = {"V_m_s": "m/s"}
    for k, j in enumerate(modes, start=1):
        cols[f"mode{k}_real_1_s"], units[f"mode{k}_real_1_s"] = lam[:, j].real, "1/s"
        cols[f"mode{k}_frequency_Hz"], units[f"mode{k}_frequency_Hz"] = loc.frequency_hz[:, j], "Hz"
        cols[f"mode{k}_damping_ratio"], units[f"mode{k}_damping_ratio"] = loc.damping_ratio[:, j], "1"
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "rootlocus.csv", cols, ([float(cols[k][i]) for k in cols] for i in range(loc.V.size)))
    summary = {"kind": "flutter", "model": sysm.name, "v_min": v_min, "v_max": v_max, "columns": units,
               "n_modes": len(modes), **la.to_dict()}
    (out / "summary.json").write_text(dumps(stamp(summary), indent=2))


def cmd_continue(args):
    from .continuation import Continuation

    sysm = _model(args.model, parse_sets(args.set))
    opts = {}
    for k in ("v_min", "v_max", "max_points", "amplitude_max", "max_step", "step"):
        v = getattr(args, k, None)
        if v is not None:
            opts[k] = v
    from .continuation.solver import ContinuationOptions

    if args.hopf_index is not None:
        if args.hopf_index < 0:
            raise FlutterlabError(f"--hopf-index must be >= 0 (0: the first flutter onset), got {args.hopf_index}")
        if getattr(args, "restart", None):
            raise FlutterlabError("--hopf-index and --restart exclude each other: a restart starts from its --label")
        opts["hopf_index"] = args.hopf_index
    max_step = args.max_step if args.max_step is not None else ContinuationOptions.max_step
    if args.step is not None and args.step > max_step:
        raise ParameterError(f"--step {args.step:g} is above --max-step {max_step:g} (the largest arclength step)")
    from . import limits

    if args.harmonics < 1:
        raise FlutterlabError(f"--harmonics must be >= 1, got {args.harmonics}")
    limits.check_system(sysm, args.harmonics, args.n_time)
    limits.check_speed_range(args.v_min, args.v_max)
    if args.max_points is not None:
        limits.check("continuation_points", args.max_points, "--max-points")
    _check_out_dir(args.out)
    from .models.nonlinearity import is_linear

    if sysm.nonlinearities and is_linear(sysm.nonlinearities):
        from .linear import linear_analysis

        lo, hi = args.v_min or 0.0, args.v_max or 100.0
        fl = [c.V for c in linear_analysis(sysm, lo, hi).onsets]
        at = f"V = {fl[0]:.6g} m/s" if fl else f"no flutter speed in [{lo:g}, {hi:g}] m/s"
        from .models.nonlinearity import Freeplay

        gapless = [nl for nl in sysm.nonlinearities if isinstance(nl, Freeplay) and nl.gap == 0.0 and nl.stiffness != 0.0]
        if gapless:
            nl = gapless[0]
            raise FlutterlabError(f"model {sysm.name!r}: freeplay gap {nl.names[0]} = 0: the force is the linear spring "
                                  f"{nl.names[1]} x, so the model is linear and has no LCO to continue; give a gap > 0 "
                                  f"(or put the spring into K and use the linear flutter analysis)")
        raise FlutterlabError(f"model {sysm.name!r}: no nonlinearity: the branch is a vertical line at the flutter "
                              f"speed ({at}); there is no LCO amplitude to continue")
    from .outputs import save_atomic, stop_on_signals

    prog = Progress(f"continuation of {sysm.name} (H = {args.harmonics})", enabled=args.progress or sys.stderr.isatty())
    if getattr(args, "restart", None) or getattr(args, "label", None):  # restart from a label (#12)
        from .continuation.branch import Branch
        from .continuation.restart import RestartedContinuation

        if not (args.restart and args.label):
            raise FlutterlabError("--restart DIR and --label LABEL go together")
        src = Branch.load(args.restart)
        if src.model != sysm.name:  # the same DoFs would let another model's point through silently
            raise FlutterlabError(f"--restart {args.restart}: the saved branch is of model {src.model!r}, not "
                                  f"{sysm.name!r}")
        cont = RestartedContinuation(sysm, src, args.label, args.harmonics, args.stability,
                                     direction=args.direction, n_time=args.n_time, progress=prog, **opts)
    else:
        cont = Continuation(sysm, args.harmonics, args.stability, n_time=args.n_time, progress=prog, **opts)
    interrupted = False
    with stop_on_signals():
        with prog:
            try:
                branch = cont.run()
            except KeyboardInterrupt:  # Ctrl-C, SIGTERM: keep the points found so far
                interrupted = True
                branch = cont.branch
                branch.status = "cancelled"
                branch.message = f"interrupted after {len(branch)} points"
        from .boundaries.cli import annotate_branch_hopf

        annotate_branch_hopf(branch, sysm)
        units = {d: sysm.unit_table.dof(d) for d in sysm.dofs}
        out = save_atomic(lambda folder: branch.save(folder, units=units), args.out,
                          cancelled=branch.status in ("cancelled", "failed"))
    print(f"{branch.status}: {branch.message}")
    print(f"{len(branch)} points in {branch.wall_time_s:.3f} s -> {out / 'branch.csv'}, {out / 'summary.json'}")
    u = sysm.unit_table
    sp, om = ("" if u.nondimensional else " " + u.speed), u.angular_frequency
    vl = u.speed_symbol if u.nondimensional else "V"
    for h in branch.hopf:
        print(f"  Hopf: {vl} = {h['V']:.6f}{sp}, omega = {h['omega']:.5f} {om}, {h.get('criticality', '')}")
    for f in branch.folds:
        print(f"  fold: {vl} = {f['V']:.7f}{sp}, omega = {f['omega']:.5f} {om}")
    for s in branch.stability_changes:
        chk = s.get("check") or {}
        at = f" at {chk['V'][0]:.6g} and {chk['V'][1]:.6g}{sp}" if chk.get("widened") else ""
        said = {True: f" (the same verdicts at H = {chk.get('harmonics')}{at})",
                False: f" - NOT CONFIRMED at H = {chk.get('harmonics')}: not resolved at this H (see the message above)",
                None: f" (not checked at H = {chk.get('harmonics')}: {chk.get('reason')})"}
        print(f"  stability change ({s['kind']}): {vl} = {s['V']:.7f}{sp}{said[chk['confirmed']] if chk else ''}")
    if not interrupted:
        draw_plots(out, args.plot)
    return 1 if branch.status == "failed" or interrupted else 0


#: most harmonic orders ``convergence --harmonics`` compares (each is one whole continuation)
MAX_CONVERGENCE_ORDERS = 12


def cmd_convergence(args):
    from .continuation import harmonic_convergence

    sysm = _model(args.model, parse_sets(args.set))
    from . import limits

    Hs = _int_list(args.harmonics, "--harmonics")
    if min(Hs) < 1:
        raise FlutterlabError(f"--harmonics must be >= 1, got {min(Hs)}")
    if len(set(Hs)) != len(Hs):
        raise ParameterError(f"--harmonics: {sorted(h for h in set(Hs) if Hs.count(h) > 1)} given more than once")
    if len(Hs) > MAX_CONVERGENCE_ORDERS:  # one whole continuation each
        raise ParameterError(f"--harmonics: at most {MAX_CONVERGENCE_ORDERS} harmonic orders (one continuation "
                             f"each), got {len(Hs)}")
    for H in Hs:
        limits.check_system(sysm, H)
    speeds = _float_list(args.speeds, "--speeds") if args.speeds else []
    for v in speeds:
        limits.check("speed", v, "--speeds")
    limits.check_speed_range(args.v_min, args.v_max)
    lo, hi = (args.v_min if args.v_min is not None else 0.0), args.v_max
    bad = [v for v in speeds if not (v > lo and (hi is None or v <= hi))]
    if bad:
        raise ParameterError(f"--speeds {', '.join(f'{v:g}' for v in bad)} m/s: outside the branch's speed range "
                             f"({lo:g}, {'the model range' if hi is None else f'{hi:g}'}] m/s")
    _dof(sysm, args.dof)
    opts = {k: getattr(args, k) for k in ("v_min", "v_max") if getattr(args, k) is not None}
    if args.plot and not args.out:
        raise ParameterError("--plot needs --out DIR (the figure is written into the output folder)")
    study = harmonic_convergence(sysm, Hs, speeds, dof=args.dof, stability="none", **opts)
    table = study.table()
    keys = list(table)
    if args.out:
        _write_convergence(study, sysm, Path(args.out))
    if args.json:
        print(dumps({"model": sysm.name, "dof": study.dof, "table": table}, indent=2))
        return 0
    print("  ".join(f"{k:>16s}" for k in keys))
    for i in range(len(table["H"])):
        print("  ".join(f"{table[k][i]:16.8g}" for k in keys))
    unit = (getattr(sysm, "units", None) or {}).get(study.dof, "") or sysm.unit_table.dof(study.dof)
    print(f"units: fold_V, fold_dV (against the highest H) in {sysm.unit_table.speed}, wall_time_s in s, "
          f"amp_{study.dof}@V#k (half peak-to-peak of LCO k at speed V) in {unit}")
    if args.out:
        print(f"wrote {Path(args.out) / 'convergence.csv'}, {Path(args.out) / 'summary.json'}")
        draw_plots(args.out, args.plot)
    return 0


def _write_convergence(study, sysm, out: Path):
    """``convergence.csv`` (plain; names with units) and ``summary.json`` (units, folds, provenance)."""
    from .provenance import stamp

    unit = (getattr(sysm, "units", None) or {}).get(study.dof, "")
    safe = unit if unit.replace("_", "").isalnum() else ""
    cols, units = study.readable_table(safe)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "convergence.csv", cols, ([int(cols[k][i]) if k == "H" else float(cols[k][i]) for k in cols]
                                              for i in range(len(cols["H"]))))
    summary = {"kind": "convergence", "model": sysm.name, "dof": study.dof, "dof_unit": unit,
               "speeds": study.speeds, "columns": units,
               "rows": [{"harmonics": r["harmonics"], "folds": r["folds"], "n_points": r["n_points"],
                         "status": r["status"], "wall_time_s": r["wall_time_s"],
                         "amplitudes": {f"{V:g}": [{"amp": a, "stable": st} for a, st in r["amplitudes"][V]]
                                        for V in study.speeds}} for r in study.rows]}
    (out / "summary.json").write_text(dumps(stamp(summary), indent=2))


def cmd_simulate(args):
    from .timedomain import simulate

    from . import limits

    sysm = _model(args.model, parse_sets(args.set))
    n = sysm.n_state
    if args.out is not None and not str(args.out).strip():
        raise ParameterError("--out: empty file name")
    if args.x0 and (args.initial is not None or args.dof is not None):
        raise ParameterError("--x0 gives the whole initial state: --initial and --dof do not apply with it")
    if args.x0:
        X0 = np.array(_float_list(args.x0, "--x0"))
        if X0.shape != (n,):
            raise FlutterlabError(f"--x0 needs {n} values [velocities of {', '.join(sysm.dofs)}, then their "
                                  f"displacements], got {X0.size}")
    else:
        X0 = np.zeros(n)
        dof = _dof(sysm, args.dof) or (sysm.nonlinear_dofs[0] if sysm.nonlinear_dofs else sysm.dofs[-1])
        X0[sysm.n_dof + sysm.dofs.index(dof)] = 0.1 if args.initial is None else args.initial
    if args.plot and not args.out:
        raise ParameterError("--plot needs --out FILE.csv (the figure is written beside it)")
    limits.check("speed", args.speed, "--speed")
    if not np.isfinite(args.speed):
        raise ParameterError(f"--speed must be finite, got {args.speed!r}")
    if args.speed < 0:
        raise ParameterError(f"--speed {args.speed:g} m/s: a free-stream speed is >= 0")
    _check_simulation_length(sysm, args.speed, args.t_end)
    if args.out:
        _check_out_file(args.out)
    t_end = args.t_end
    if args.dt is not None:  # a uniform step: end on the last multiple of dt
        if not (np.isfinite(args.dt) and 0 < args.dt < args.t_end):
            raise ParameterError(f"--dt must be a time step in (0, --t-end) s, got {args.dt!r}")
        limits.check("simulation_samples", args.t_end / args.dt, f"--dt {args.dt:g} s: output samples "
                     f"(--t-end {args.t_end:g} s / --dt)")
        t_end = args.dt * np.floor(args.t_end / args.dt + 1e-9)
    th = simulate(sysm, args.speed, X0, t_end, dt_out=args.dt)
    if args.out:
        units = {d: sysm.unit_table.dof(d) for d in sysm.dofs}
        th.to_csv(args.out, meta={"model": sysm.name, "units": {"t": "s", **{f"{d}_dot": f"{u}/s" if u else ""
                                                                           for d, u in units.items()}, **units},
                                  "initial_state": [float(x) for x in X0]})
        print(f"wrote {len(th.t)} samples ({', '.join(th.columns())}) to {args.out} "
              f"(and {Path(args.out).with_suffix('.json')})")
    for d in sysm.dofs:
        unit = f" {sysm.unit_table.dof(d)}" if sysm.unit_table.dof(d) else ""
        print(f"  {d}: half peak-to-peak over the last 15 % = {th.amplitude(d):.6g}{unit}")
    if th.status != "ok":
        print(f"flutterlab simulate: {th.status}: the response left the bound at t = {th.t[-1]:.6g} s "
              f"of {args.t_end:g} s ({th.message}); the amplitudes above are not those of an LCO", file=sys.stderr)
        return 1
    if args.out:
        draw_plots(args.out, args.plot)
    return 0


def cmd_datasets(args):
    from . import datasets

    if args.source is not None and not args.source.strip():
        raise ParameterError("--source: empty dataset name; flutterlab datasets lists them")
    if args.source:
        ds = datasets.get_dataset(args.source)
        print(datasets.source(ds.name))
        print(datasets.licence(ds.name))
        return 0
    for name in datasets.list_datasets():
        ds = datasets.get_dataset(name)
        print(f"{name:18s} {ds.description}; model {ds.model}, sigma_p {ds.sigma:g} m/s")
    print("use as: flutterlab identify MODEL --data NAME --dof h ...; Python: flutterlab.datasets.load(NAME, dof)")
    return 0


#: widest figure ``plot --width`` draws (px; a 16:10 PNG of 8000 px is ~50 Mpixel, ~200 MB to draw)
MAX_FIGURE_WIDTH = 8000


def cmd_plot(args):
    from .figures import plot_output

    if not 400 <= args.width <= MAX_FIGURE_WIDTH:
        raise ParameterError(f"--width must be 400-{MAX_FIGURE_WIDTH} px, got {args.width} (the image's memory "
                             f"grows with the square of the width: 12000 px took 430 MB)")
    t0 = time.perf_counter()
    files = plot_output(args.path, width_px=args.width, html=not args.no_html)
    for f in files:
        print(f"wrote {f}")
    print(f"plotted in {time.perf_counter() - t0:.2f} s")
    return 0


def _check_simulation_length(sysm, V, t_end, limits_=None):
    """Output samples of ``simulate`` (64 per period of the fastest mode of Q(V)) against the limit."""
    from . import limits

    try:
        t = float(t_end)
    except (TypeError, ValueError):
        return
    if not np.isfinite(t) or t <= 0:
        return  # simulate reports it
    lam = np.linalg.eigvals(sysm.Q(float(V))) if np.isfinite(V) else np.array([0.0])
    w = float(np.max(np.abs(lam.imag))) if lam.size else 0.0
    w = w if np.isfinite(w) and w > 0 else 2 * np.pi  # no oscillatory mode: assume 1 Hz
    limits.check("simulation_samples", t * w / (2 * np.pi) * 64, f"--t-end {t:g} s: output samples "
                 f"(64 per period of the fastest mode, {w / (2 * np.pi):.3g} Hz)", limits=limits_)


def _check_out_dir(out, replaces: bool = True) -> Path:
    """``--out`` must be a directory that can be created and written (and, when the result replaces it, empty or a
    flutterlab result); checked before any computation."""
    from .outputs import check_out_dir

    return check_out_dir(out, replaces=replaces)


def _check_out_file(out) -> Path:
    """An output file: its folder must exist or be creatable and writable, and it must not be a folder."""
    import os

    p = Path(out)
    if p.is_dir():
        raise FlutterlabError(f"--out {p}: is a folder, expected a file name")
    _check_out_dir(p.parent if str(p.parent) else ".", replaces=False)
    if p.exists() and not os.access(p, os.W_OK):
        raise FlutterlabError(f"--out {p}: file is not writable")
    return p


def cmd_serve(args):
    from .ui.serve import serve

    if not 0 <= args.port <= 65535:
        raise ParameterError(f"--port must be a TCP port in 0-65535 (0: any free one), got {args.port}")
    return serve(port=args.port, address=args.address, show=args.show,
                 allow_websocket_origin=args.allow_websocket_origin or None)


def cmd_identify(args):
    from .identify.cli import run_identify

    return run_identify(args)


def cmd_select(args):
    from .identify.cli import run_select

    return run_select(args)


def cmd_pseudo(args):
    from .identify.cli import run_pseudo

    return run_pseudo(args, parse_sets(args.set))


# ------------------------------------------------------------------------ parser
class _HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Epilogs kept as written; every option's default appended to its help (unless the help names
    it already or there is none to show)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if ("default" in text or action.default in (None, False, [], argparse.SUPPRESS)
                or action.required or not action.option_strings):
            return text
        return text + " (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """Records the command line it parses (written as ``command`` into every summary.json)."""

    def parse_args(self, args=None, namespace=None):
        from .provenance import set_command

        set_command(sys.argv[1:] if args is None else list(args))
        return super().parse_args(args, namespace)


_MODEL_HELP = "preset name (see 'flutterlab models') or path of a TOML model file"
_SET_HELP = "override a model parameter by name, SI units (repeatable), e.g. --set Ka3=5000 (default: the preset's values)"
_PLOT_HELP = "also draw the output: figure.png (matplotlib, 1800 px wide) and figure.html (standalone Bokeh, offline)"


def _examples(*lines) -> str:
    return "example:\n" + "\n".join(f"  {ln}" for ln in lines)


def _version() -> str:
    from . import __version__

    return __version__


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="flutterlab", formatter_class=_HelpFormatter,
                description="LCO continuation and identification for nonlinear aeroelastic systems "
                            "(SI units: V in m/s, omega in rad/s, displacements in m or rad)",
                epilog="Exit status 0 on success, 2 on bad input (the message names it), 1 on a failed "
                       "computation.\n" + _examples("flutterlab continue rig-cfg1-lee -H 8 --out out/b1 --plot",
                                                   "flutterlab continue --help"))
    p.add_argument("--version", action="version", version=f"flutterlab {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    def command(name, help_, example, description=None):
        return sub.add_parser(name, help=help_, description=description or help_, formatter_class=_HelpFormatter,
                              epilog=_examples(*example) if isinstance(example, tuple) else _examples(example))

    s = command("models", "list the built-in presets with their DoFs and nonlinear parameters", "flutterlab models")
    s.set_defaults(func=cmd_models)

    s = command("datasets", "list the datasets shipped with flutterlab (usable as --data NAME)",
                ("flutterlab datasets", "flutterlab datasets --source bristol-cfg1"))
    s.add_argument("--source", metavar="NAME", help="print the source, licence and column meaning of dataset NAME (default: list all datasets)")
    s.set_defaults(func=cmd_datasets)

    s = command("flutter", "linear flutter and divergence speeds (eigenvalues of Q(V))",
                ("flutterlab flutter rig-cfg1-lee --v-max 40 --json",
                 "flutterlab flutter rig-cfg1-lee --v-max 40 --out out/fl --plot   # V-g and V-f diagrams"))
    s.add_argument("model", help=_MODEL_HELP)
    s.add_argument("--v-min", type=float, metavar="M/S", help="lowest speed searched, m/s (default: 0)")
    s.add_argument("--v-max", type=float, metavar="M/S", help="highest speed searched, m/s (default: 100)")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", help=_SET_HELP)
    s.add_argument("--json", action="store_true", help="print JSON (V in m/s, omega in rad/s, frequency in Hz) instead of text")
    s.add_argument("--out", metavar="DIR", help="also write DIR/rootlocus.csv (damping ratio and frequency of every "
                   "mode against V) and DIR/summary.json (default: print only)")
    s.add_argument("--plot", action="store_true", help=_PLOT_HELP + "; needs --out")
    s.add_argument("--pk", action="store_true", help="tabulated models: p-k flutter on the tables as a cross-check")
    s.add_argument("--pk-speeds", type=int, default=25, metavar="N", help="p-k scan speeds")
    s.add_argument("--pk-modes", type=int, default=6, metavar="N", help="lowest structural modes tracked by p-k")
    s.set_defaults(func=cmd_flutter)

    s = command("continue", "continue the LCO branch from the Hopf point (harmonic balance, pseudo-arclength)",
                ("flutterlab continue rig-cfg1-lee -H 8 --stability hill --v-max 22 --set Ka3=5000 --out out/b1 --plot",
                 "flutterlab plot out/b1   # the figure again, from the folder"),
                description="Continue the LCO branch of MODEL from its first Hopf point (or another: --hopf-index) with H "
                            "harmonics; writes "
                            "DIR/branch.csv (plain CSV; units in summary.json), DIR/summary.json and DIR/branch.npz.")
    s.add_argument("model", help=_MODEL_HELP)
    s.add_argument("--harmonics", "-H", type=int, required=True, metavar="H", help="harmonic order H (number of harmonics, >= 1)")
    s.add_argument("--stability", choices=["hill", "koopman", "time", "none"], default="hill",
                   help="Floquet stability method at each point")
    s.add_argument("--v-min", type=float, metavar="M/S", help="lowest speed of the branch, m/s (default: none)")
    s.add_argument("--v-max", type=float, metavar="M/S", help="highest speed of the branch, m/s (default: none; "
                   "the run then stops on the point budget or the amplitude limit)")
    s.add_argument("--hopf-index", type=int, metavar="N", help="start from flutter onset N in [--v-min, --v-max], "
                   "0-based in order of speed as in flutterlab boundary, e.g. --hopf-index 1 for the TR9 whirl mode "
                   "(default: 0, the first; flutterlab flutter MODEL lists the onsets)")
    s.add_argument("--max-points", type=int, metavar="N", help="point budget of the branch (default: 400)")
    s.add_argument("--amplitude-max", type=float, metavar="A", help="stop when a first-harmonic amplitude "
                   "exceeds A, in the DoF's unit (m or rad) (default: no limit)")
    s.add_argument("--max-step", type=float, metavar="DS", help="largest arclength step, scaled units (default: 0.05)")
    s.add_argument("--step", type=float, metavar="DS", help="initial arclength step, scaled units (default: 0.01)")
    s.add_argument("--n-time", type=int, metavar="N", help="time samples of the AFT per period (default: (p+1)H+1 "
                   "for polynomial forces of degree p, exact; 16(2H+1) for freeplay)")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", help=_SET_HELP)
    s.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    s.add_argument("--progress", action="store_true", help="show progress even when stderr is not a terminal "
                   "(default: only on a terminal)")
    s.add_argument("--restart", metavar="DIR", help="saved branch folder to restart from, with --label "
                   "(default: start at the first Hopf point)")
    s.add_argument("--label", help="label of the restart point on --restart: HB1, LP1, PD1, TR1, BP1, ... "
                   "(default: none)")
    s.add_argument("--direction", type=int, choices=[1, -1], default=1,
                   help="restart towards growing (+1) or shrinking (-1) amplitude")
    s.add_argument("--plot", action="store_true", help=_PLOT_HELP)
    s.set_defaults(func=cmd_continue)

    from .boundaries.cli import add_boundary_parser, add_onset_parser

    add_boundary_parser(sub)
    add_onset_parser(sub)

    s = command("convergence", "harmonic-convergence study: fold speeds and amplitudes against H (thesis §3.4)",
                ("flutterlab convergence rig-cfg1-lee --harmonics 1,3,5,8,12 --speeds 16 --v-max 18.5 --out out/conv --plot",))
    s.add_argument("model", help=_MODEL_HELP)
    s.add_argument("--harmonics", default="1,2,3,4,5,6,8,10,12", metavar="H,H,...", help="comma-separated harmonic orders")
    s.add_argument("--speeds", default="", metavar="V,V,...",
                   help="comma-separated speeds, m/s, at which to report the LCO amplitudes (default: none)")
    s.add_argument("--dof", help="DoF whose amplitudes are reported (default: the model's first nonlinear DoF)")
    s.add_argument("--v-min", type=float, metavar="M/S", help="lowest speed of each branch, m/s (default: none)")
    s.add_argument("--v-max", type=float, metavar="M/S", help="highest speed of each branch, m/s (default: none)")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", help=_SET_HELP)
    s.add_argument("--json", action="store_true", help="print the table as JSON instead of text")
    s.add_argument("--out", metavar="DIR", help="also write DIR/convergence.csv (column names carry their unit) "
                   "and DIR/summary.json (default: print only)")
    s.add_argument("--plot", action="store_true", help=_PLOT_HELP + "; needs --out")
    s.set_defaults(func=cmd_convergence)

    s = command("simulate", "time-domain simulation (the reference)",
                ("flutterlab simulate rig-cfg1-lee --speed 16 --t-end 60 --dt 0.005 --out out/th.csv --plot",),
                description="Integrate the model at one speed; writes FILE.csv (plain: t in s, velocities, "
                            "displacements) and FILE.json (V, units, provenance).")
    s.add_argument("model", help=_MODEL_HELP)
    s.add_argument("--speed", type=float, required=True, metavar="M/S", help="free-stream speed V, m/s")
    s.add_argument("--t-end", type=float, default=60.0, metavar="S", help="end time, s")
    s.add_argument("--dt", type=float, metavar="S", help="uniform output time step, s (the last sample is the last "
                   "multiple of DT not after --t-end) (default: 1/64 of the fastest oscillation period)")
    s.add_argument("--initial", type=float, default=None, metavar="X0",
                   help="initial displacement of --dof, in its unit (m or rad) (default 0.1)")
    s.add_argument("--dof", help="DoF displaced at t = 0 (default: the first nonlinear DoF)")
    s.add_argument("--x0", metavar="X,X,...", help="full initial state, comma separated [velocities..., "
                   "displacements...], SI (default: zero but --initial on --dof)")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", help=_SET_HELP)
    s.add_argument("--out", metavar="FILE.csv", help="write the samples to FILE.csv and FILE.json (default: "
                   "print the amplitudes only)")
    s.add_argument("--plot", action="store_true", help=_PLOT_HELP.replace("figure.", "FILE.") + "; needs --out")
    s.set_defaults(func=cmd_simulate)

    s = command("serve", "start the browser app (Panel server)",
                ("flutterlab serve --port 5006 --show",
                 "flutterlab serve --address 0.0.0.0 --allow-websocket-origin lab.example.org:5006"))
    s.add_argument("--port", type=int, default=5006, help="TCP port")
    s.add_argument("--address", default="localhost",
                   help="interface to listen on (a non-local address needs --allow-websocket-origin)")
    s.add_argument("--allow-websocket-origin", action="append", metavar="HOST[:PORT]",
                   help="host name (and port) the app's pages are served under, as the browser sees it; repeatable. "
                        "Required with a non-local --address; sessions are then signed (secret from "
                        "$BOKEH_SECRET_KEY, else generated) (default: local origins only)")
    s.add_argument("--show", action="store_true", help="open a browser tab")
    s.set_defaults(func=cmd_serve)

    for name, fn in (("identify", cmd_identify), ("select", cmd_select)):
        if name == "identify":
            s = command("identify", "Bayesian identification of nonlinear parameters from LCO observations "
                        "(SDB / IDB / PIDB)",
                        ("flutterlab identify rig-cfg1 --data bristol-cfg1 --dof h --params Ka2,Ka3 "
                         "--prior Ka2=-1000:1000 --prior Ka3=-10000:10000 --method pidb --sigma 0.6 --seed 1 "
                         "--out out/id1 --plot",),
                        description="Identify --params of MODEL from LCO observations; writes DIR/posterior.csv, "
                                    "DIR/iterations.csv, DIR/bands.csv and DIR/summary.json.")
        else:
            s = command("select", "rank candidate nonlinear forms by evidence and quality",
                        ("flutterlab select rig-cfg1 --data bristol-cfg1 --dof h --candidates ka2ka3,ka3ka5 "
                         "--sigma 0.6 --out out/sel",))
        _add_identify_args(s, select=name == "select")
        s.set_defaults(func=fn)

    s = command("pseudo", "pseudo LCO observations of a model with known parameters (CSV + JSON sidecar)",
                ("flutterlab pseudo tr9 --dataset 1 --seed 1 --out out/tr9_ds1.csv --plot",))
    s.add_argument("model", help=_MODEL_HELP)
    s.add_argument("--out", required=True, metavar="FILE.csv",
                   help="observation CSV to write; FILE.json (truth, noise-free values) beside it")
    s.add_argument("--dataset", type=int, help="tr9 only: 1 (beta_1C amplitude, rad) or 2 (wing-tip deflection, m) "
                   "(default: 1)")
    s.add_argument("--k", type=int, help="number of observations (default: 6 for tr9, 8 otherwise)")
    s.add_argument("--noise", type=float, metavar="FRAC",
                   help="relative std of the Gaussian noise on V and amplitude, a fraction (default: 0.05)")
    s.add_argument("--seed", type=int, help="seed of the point positions and the noise (default: 1)")
    s.add_argument("--harmonics", "-H", type=int, metavar="H",
                   help=f"harmonics of the continuation (default: 12 for tr9, {HARMONICS} otherwise)")
    s.add_argument("--dof", help="observed DoF (default: h; tr9: the dataset's quantity)")
    s.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="model parameter, SI (tr9: Kb2, Kb3) (default: the preset's values)")
    s.add_argument("--progress", action="store_true", help="show progress even when stderr is not a terminal "
                   "(default: only on a terminal)")
    s.add_argument("--plot", action="store_true", help=_PLOT_HELP.replace("figure.", "FILE."))
    s.set_defaults(func=cmd_pseudo)

    s = command("plot", "draw the output of any command: PNG (matplotlib) and standalone HTML (Bokeh)",
                ("flutterlab plot out/b1            # continue, identify, convergence, boundary folders",
                 "flutterlab plot out/th.csv        # simulate and pseudo files (with their .json)"),
                description="Draw the output folder of continue, convergence, identify or a boundary curve "
                            "(DIR/figure.png, DIR/figure.html), or the CSV file of simulate or pseudo "
                            "(FILE.png, FILE.html beside it). No browser and no network are needed.")
    s.add_argument("path", metavar="DIR_OR_FILE", help="output folder (or simulate/pseudo CSV file) to draw")
    s.add_argument("--width", type=int, default=1800, metavar="PX", help="PNG width, pixels (>= 1600 for print)")
    s.add_argument("--no-html", action="store_true", help="write the PNG only (default: PNG and HTML)")
    s.set_defaults(func=cmd_plot)
    _finish_subparsers(sub)
    return p


#: examples of subcommands registered by other modules (their epilogs, when they bring none)
_EXAMPLES = {
    "boundary": ("flutterlab boundary rig-cfg1-lee --kind fold --param Ka3 --from 5000 --to 20000 --out out/fold",
                 "flutterlab plot out/fold"),
    "onset": ("flutterlab onset out/id1 --out out/onset", "flutterlab plot out/onset"),
}


def _finish_subparsers(sub):
    """Every subcommand, wherever it is registered, formats its help alike (defaults shown, epilog kept)
    and has an example."""
    for name, sp in sub.choices.items():
        sp.formatter_class = _HelpFormatter
        if not sp.epilog and name in _EXAMPLES:
            sp.epilog = _examples(*_EXAMPLES[name])


def _add_identify_args(s, select=False):
    from .datasets import list_datasets

    s.add_argument("model", help=_MODEL_HELP)
    s.add_argument("--data", required=True, metavar="FILE|NAME",
                   help="observation CSV file, or a shipped dataset: " + ", ".join(list_datasets()))
    s.add_argument("--dof", required=True, help="DoF the observed amplitudes belong to (e.g. h, alpha, beta_1C)")
    s.add_argument("--columns", action="append", default=[], metavar="NAME=COL,...",
                   help="map the canonical columns V, amplitude, stability, frequency_Hz to the file's "
                        "(default: the names as they are, or the dataset's own map)")
    s.add_argument("--where", action="append", default=[], metavar="COL=VALUE",
                   help="keep the rows whose column equals the value (repeatable; default: all rows, or the "
                        "dataset's own selection)")
    s.add_argument("--params", required=not select, metavar="P,P,...",
                   help="nonlinear parameters to identify, e.g. Ka2,Ka3" + (" (default: each candidate's)" if select else ""))
    s.add_argument("--prior", action="append", default=[], metavar="NAME=LOW:HIGH",
                   help="uniform prior bounds in the parameter's SI unit (repeatable; default: the model's "
                        "default box)")
    s.add_argument("--method", choices=["sdb", "idb", "pidb"], default="pidb",
                   help="identification scheme (thesis §5.2: single, iterative, progressive iterative)")
    s.add_argument("--sampler", choices=["tmcmc", "mcmc", "smc"], default="tmcmc", help="posterior sampler")
    s.add_argument("--sigma", type=float, default=0.6, metavar="M/S", help="width parameter sigma_p of the "
                   "likelihood, m/s")
    s.add_argument("--harmonics", type=int, default=HARMONICS, metavar="H",
                   help=f"harmonic order of the HBM runs (default {HARMONICS})")
    s.add_argument("--seed", type=int, default=1, help="seed of every random step")
    s.add_argument("--scheduler", help="'local' (processes), 'serial' (in this process) or a Dask scheduler "
                   "address tcp://host:port (default: local, or $FLUTTERLAB_SCHEDULER)")
    s.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: cores - 1)")
    s.add_argument("--store", metavar="FILE.sqlite", help="run store: finished HBM runs are kept and reused "
                   "(default: none)")
    s.add_argument("--shipped-runs", action="store_true",
                   help="copy the HBM runs shipped with the package (the app's default TR9 identification) "
                        "into --store first, so that they are reused (needs --store; the shipped file is only read)")
    s.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    s.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the Dask scheduler to answer")
    s.add_argument("--worker-timeout", type=float, default=180.0, metavar="S",
                   help="seconds a Dask scheduler may have no worker before the run stops")
    s.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE",
                   help="identification setting (n_increment, n_validation, accuracy, max_train, max_runs, "
                        "n_iterations, max_iterations, n_samples, ...; see flutterlab.identify.IdentificationSettings; "
                        "default: the scheme's)")
    if select:
        s.add_argument("--candidates", default="ka2ka3,ka2neg,ka3ka5", metavar="C,C,...",
                       help="candidate nonlinear forms to rank")
    s.add_argument("--plot", action="store_true", help=_PLOT_HELP + ("; select: the ranking and each candidate's "
                                                                      "folder" if select else ""))


def _add_common_options(parser) -> None:
    """``--debug``, ``--allow-large`` and ``--limit`` on every command (after the command name)."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for s in sub.choices.values():
        g = s.add_argument_group("errors and limits")
        g.add_argument("--debug", action="store_true", help="show the traceback of an error")
        g.add_argument("--allow-large", action="store_true",
                       help="raise every cost limit 100-fold (see flutterlab.limits)")
        g.add_argument("--limit", action="append", default=[], metavar="NAME=VALUE",
                       help="raise one cost limit, e.g. --limit dofs=1000 (names: see flutterlab.limits)")


def _one_line(exc: BaseException) -> str:
    """A one-line message of an expected failure."""
    import sqlite3

    if isinstance(exc, RecursionError):
        return "input nested too deeply (a list or table inside thousands of others)"
    if isinstance(exc, MemoryError):
        return "out of memory (lower the size of the problem; see flutterlab.limits)"
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    if isinstance(exc, sqlite3.Error):
        return f"run store: {exc}"
    from .execution.executor import SchedulerError

    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if isinstance(exc, (FlutterlabError, OSError, SchedulerError)) else f"{type(exc).__name__}: {text}"


def _exit_code(exc: BaseException) -> int:
    """2: bad input (the message names it); 1: a failed computation or a lost resource (README)."""
    import sqlite3

    if isinstance(exc, ConvergenceError):
        return 1
    if isinstance(exc, (FlutterlabError, ValueError, RecursionError, sqlite3.Error)):
        return 2
    if isinstance(exc, OSError) and not isinstance(exc, (ConnectionError, TimeoutError)):
        return 2
    return 1


def main(argv=None) -> int:
    """Run a command; every failure becomes a one-line message and exit 1 or 2 (``--debug``: traceback)."""
    from . import limits

    parser = build_parser()
    _add_common_options(parser)
    args = parser.parse_args(argv)
    debug = getattr(args, "debug", False)
    import warnings

    try:
        limits.set_active(limits.parse_limit_options(getattr(args, "limit", []), getattr(args, "allow_large", False)))
        with warnings.catch_warnings():
            if not debug:  # numpy's overflow warnings name source lines, not inputs: the messages below do that
                warnings.simplefilter("ignore", RuntimeWarning)
            return int(args.func(args) or 0)
    except BrokenPipeError:  # the reader went away (flutterlab ... | head): nothing more to say to it
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except OSError:
            pass
        return 1
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"flutterlab {args.command}: interrupted", file=sys.stderr)
        return 1
    except Exception as exc:  # the one error boundary of the command line
        if debug:
            raise
        code = _exit_code(exc)
        kind = "failed" if code == 1 else "error"
        from .execution.executor import SchedulerError

        known = (FlutterlabError, SchedulerError, MemoryError, OSError)
        hint = "" if isinstance(exc, known) or code == 2 else " (--debug shows the traceback)"
        print(f"flutterlab {args.command}: {kind}: {_one_line(exc)}{hint}", file=sys.stderr)
        return code
    finally:
        limits.set_active(None)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
