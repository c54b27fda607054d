"""The ``flutterlab`` command line: a contract that scripts rely on (see README).

Commands
--------
``flutterlab models``                         list the built-in presets
``flutterlab flutter MODEL [--v-min A --v-max B] [--json]``
``flutterlab continue MODEL --harmonics H [--stability hill|koopman|time|none] [--v-max B]
                       [--max-points N] [--set NAME=VALUE ...] --out DIR``
``flutterlab simulate MODEL --speed V [--t-end T] [--alpha0 A | --x0 ...] [--out FILE.csv]``
``flutterlab serve [--port P] [--address A]``
``flutterlab identify ...`` and ``flutterlab select ...`` (identification engine)
``flutterlab pseudo MODEL --out FILE.csv [--dataset 1|2] [--k N] [--noise FRAC] [--seed S] [--harmonics H]
                     [--dof DOF] [--set NAME=VALUE ...]``   pseudo LCO observations (+ FILE.json)

MODEL is a preset name or the path of a TOML model file.  Exit status 0 on success, 2 on bad
input (the message names the problem), 1 on a failed computation.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .errors import ConvergenceError, FlutterlabError

__all__ = ["main", "build_parser"]


def _parse_sets(items) -> dict[str, float]:
    out = {}
    for it in items or []:
        if "=" not in it:
            raise FlutterlabError(f"--set expects NAME=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise FlutterlabError(f"--set {k}: value {v!r} is not a number") from None
    return out


def _model(name, sets=None):
    from .models import get_model

    return get_model(name, **(sets or {}))


class _Progress:
    """A one-line progress indicator on stderr (silent when not a terminal unless forced)."""

    def __init__(self, label: str, enabled: bool | None = None):
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.t0 = time.perf_counter()

    def __call__(self, n, point=None):
        if not self.enabled:
            return
        extra = f" V = {point.V:.4f} m/s" if point is not None and hasattr(point, "V") else ""
        sys.stderr.write(f"\r{self.label}: {n} points{extra}  ({time.perf_counter() - self.t0:.1f} s)   ")
        sys.stderr.flush()

    def done(self):
        if self.enabled:
            sys.stderr.write("\n")


# ---------------------------------------------------------------------- commands
def cmd_models(args):
    from .models import get_model, list_presets

    for name in list_presets():
        sysm = get_model(name)
        print(f"{name:24s} dofs={','.join(sysm.dofs):14s} nonlinear={','.join(sysm.nonlinear_dofs)}  "
              f"params: {', '.join(f'{k}={v:g}' for k, v in sysm.nonlinear_parameters.items())}")
    from .models.examples import EXAMPLES

    print("shipped model files: " + ", ".join(f"example:{e}" for e in EXAMPLES))
    return 0


def cmd_flutter(args):
    from .linear import linear_analysis

    sysm = _model(args.model, _parse_sets(args.set))
    u = sysm.unit_table
    sr = sysm.speed_range or (0.0, 100.0)
    v_min = sr[0] if args.v_min is None else args.v_min
    v_max = sr[1] if args.v_max is None else args.v_max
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
    if args.json:
        rec = {
            "flutter": [{"V": c.V, "omega": c.omega, "direction": c.direction} for c in la.flutter],
            "divergence": [{"V": c.V, "direction": c.direction} for c in la.divergence],
            "neutral": [nm.to_dict() for nm in la.neutral],
            "message": la.message,
            "units": u.to_dict(),
        }
        if tab is not None:
            rec["rfa"] = tab["rfa"].summary()
            rec["rfa"]["entry_error"] = tab["rfa"].error.tolist()
        if pk is not None:
            rec["pk"] = pk.flutter
        if u.has_hz:  # a nondimensional model has no frequency in Hz
            for d, c in zip(rec["flutter"], la.flutter):
                d["frequency_Hz"] = c.omega / (2 * np.pi)
        print(json.dumps(rec, indent=2))
        return 0
    sp, om = u.speed_symbol, u.angular_frequency
    label = "V" if not u.nondimensional else u.speed_symbol
    print(f"model {sysm.name}: speed range [{v_min:g}, {v_max:g}] {sp}"
          + (f" (nondimensional: {u.speed}; time {u.time})" if u.nondimensional else ""))
    if not la.flutter:
        print("  no flutter speed in range")
    for c in la.flutter:
        kind = "onset" if c.direction > 0 else "restabilisation"
        hz = f" ({c.omega / (2 * np.pi):.5f} Hz)" if u.has_hz else ""
        print(f"  flutter ({kind}): {label} = {c.V:.6f}{'' if u.nondimensional else ' ' + sp}, "
              f"omega = {c.omega:.5f} {om}{hz}")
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
    return 0


def cmd_continue(args):
    from .continuation import Continuation

    sysm = _model(args.model, _parse_sets(args.set))
    opts = {}
    for k in ("v_min", "v_max", "max_points", "amplitude_max", "max_step", "step"):
        v = getattr(args, k, None)
        if v is not None:
            opts[k] = v
    prog = _Progress(f"continuation of {sysm.name} (H = {args.harmonics})", True if args.progress else None)
    cont = Continuation(sysm, args.harmonics, args.stability, n_time=args.n_time, progress=prog, **opts)
    branch = cont.run()
    prog.done()
    out = Path(args.out)
    branch.save(out)
    print(f"{branch.status}: {branch.message}")
    print(f"{len(branch)} points in {branch.wall_time_s:.3f} s -> {out / 'branch.csv'}, {out / 'summary.json'}")
    u = sysm.unit_table
    sp, om = ("" if u.nondimensional else " " + u.speed), u.angular_frequency
    vl = u.speed_symbol if u.nondimensional else "V"
    for h in branch.hopf:
        print(f"  Hopf: {vl} = {h['V']:.6f}{sp}, omega = {h['omega']:.5f} {om}")
    for f in branch.folds:
        print(f"  fold: {vl} = {f['V']:.7f}{sp}, omega = {f['omega']:.5f} {om}")
    for s in branch.stability_changes:
        print(f"  stability change ({s['kind']}): {vl} = {s['V']:.7f}{sp}")
    return 0 if branch.status != "failed" else 1


def cmd_convergence(args):
    from .continuation import harmonic_convergence

    sysm = _model(args.model, _parse_sets(args.set))
    Hs = [int(h) for h in args.harmonics.split(",")]
    speeds = [float(v) for v in args.speeds.split(",")] if args.speeds else []
    opts = {k: getattr(args, k) for k in ("v_min", "v_max") if getattr(args, k) is not None}
    study = harmonic_convergence(sysm, Hs, speeds, dof=args.dof, stability="none", **opts)
    table = study.table()
    keys = list(table)
    if args.json:
        print(json.dumps({"model": sysm.name, "dof": study.dof, "table": table}, indent=2))
        return 0
    print("  ".join(f"{k:>16s}" for k in keys))
    for i in range(len(table["H"])):
        print("  ".join(f"{table[k][i]:16.8g}" for k in keys))
    return 0


def cmd_simulate(args):
    from .timedomain import simulate

    sysm = _model(args.model, _parse_sets(args.set))
    n = sysm.n_state
    if args.x0:
        X0 = np.array([float(v) for v in args.x0.split(",")])
    else:
        X0 = np.zeros(n)
        dof = args.dof or (sysm.nonlinear_dofs[0] if sysm.nonlinear_dofs else sysm.dofs[-1])
        X0[sysm.n_dof + sysm.dofs.index(dof)] = args.initial
    th = simulate(sysm, args.speed, X0, args.t_end)
    if args.out:
        th.to_csv(args.out)
        print(f"wrote {len(th.t)} samples ({', '.join(th.columns())}) to {args.out}")
    u = sysm.unit_table
    for d in sysm.dofs:
        unit = f" {u.dof(d)}" if u.dof(d) else ""
        print(f"  {d}: half peak-to-peak over the last 15 % = {th.amplitude(d):.6g}{unit}")
    return 0


def cmd_serve(args):
    from .ui.serve import serve

    return serve(port=args.port, address=args.address, show=args.show)


def cmd_identify(args):
    from .identify.cli import run_identify

    return run_identify(args)


def cmd_select(args):
    from .identify.cli import run_select

    return run_select(args)


def cmd_pseudo(args):
    from .identify.cli import run_pseudo

    return run_pseudo(args, _parse_sets(args.set))


# ------------------------------------------------------------------------ parser
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flutterlab", description="LCO continuation and identification for nonlinear aeroelastic systems")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("models", help="list built-in presets")
    s.set_defaults(func=cmd_models)

    s = sub.add_parser("flutter", help="linear flutter and divergence speeds")
    s.add_argument("model")
    s.add_argument("--v-min", type=float)
    s.add_argument("--v-max", type=float)
    s.add_argument("--set", action="append", metavar="NAME=VALUE")
    s.add_argument("--json", action="store_true")
    s.add_argument("--pk", action="store_true", help="tabulated models: p-k flutter on the tables as a cross-check")
    s.add_argument("--pk-speeds", type=int, default=25, help="p-k scan speeds (default 25)")
    s.add_argument("--pk-modes", type=int, default=6, help="lowest structural modes tracked by p-k (default 6)")
    s.set_defaults(func=cmd_flutter)

    s = sub.add_parser("continue", help="continue the LCO branch from the Hopf point")
    s.add_argument("model")
    s.add_argument("--harmonics", "-H", type=int, required=True)
    s.add_argument("--stability", choices=["hill", "koopman", "time", "none"], default="hill")
    s.add_argument("--v-min", type=float)
    s.add_argument("--v-max", type=float)
    s.add_argument("--max-points", type=int)
    s.add_argument("--amplitude-max", type=float)
    s.add_argument("--max-step", type=float)
    s.add_argument("--step", type=float)
    s.add_argument("--n-time", type=int)
    s.add_argument("--set", action="append", metavar="NAME=VALUE")
    s.add_argument("--out", required=True)
    s.add_argument("--progress", action="store_true", help="show progress even when not on a terminal")
    s.set_defaults(func=cmd_continue)

    s = sub.add_parser("convergence", help="harmonic-convergence study: fold speeds and amplitudes against H")
    s.add_argument("model")
    s.add_argument("--harmonics", default="1,2,3,4,5,6,8,10,12", help="comma-separated harmonic orders")
    s.add_argument("--speeds", default="", help="comma-separated speeds (m/s) at which to report amplitudes")
    s.add_argument("--dof")
    s.add_argument("--v-min", type=float)
    s.add_argument("--v-max", type=float)
    s.add_argument("--set", action="append", metavar="NAME=VALUE")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_convergence)

    s = sub.add_parser("simulate", help="time-domain simulation")
    s.add_argument("model")
    s.add_argument("--speed", type=float, required=True)
    s.add_argument("--t-end", type=float, default=60.0)
    s.add_argument("--initial", type=float, default=0.1, help="initial displacement of --dof (default 0.1)")
    s.add_argument("--dof")
    s.add_argument("--x0", help="full initial state, comma separated [velocities..., displacements...]")
    s.add_argument("--set", action="append", metavar="NAME=VALUE")
    s.add_argument("--out")
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("serve", help="start the browser app")
    s.add_argument("--port", type=int, default=5006)
    s.add_argument("--address", default="localhost")
    s.add_argument("--show", action="store_true")
    s.set_defaults(func=cmd_serve)

    for name, fn in (("identify", cmd_identify), ("select", cmd_select)):
        s = sub.add_parser(name, help=f"{name} (identification engine)")
        _add_identify_args(s, select=name == "select")
        s.set_defaults(func=fn)

    s = sub.add_parser("pseudo", help="pseudo LCO observations of a model with known parameters (CSV + JSON sidecar)")
    s.add_argument("model")
    s.add_argument("--out", required=True, help="observation CSV to write; FILE.json (truth, noise-free values) beside it")
    s.add_argument("--dataset", type=int, help="tr9 only: 1 (beta_1C amplitude, rad) or 2 (wing-tip deflection, m)")
    s.add_argument("--k", type=int, help="number of observations (default 6 for tr9, 8 otherwise)")
    s.add_argument("--noise", type=float, help="relative std of the noise on V and amplitude (default 0.05)")
    s.add_argument("--seed", type=int, help="seed of the point positions and the noise (default 1)")
    s.add_argument("--harmonics", "-H", type=int, help="harmonics of the continuation (default 12 for tr9, 5 otherwise)")
    s.add_argument("--dof", help="observed DoF (default h; tr9: the dataset's quantity)")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", help="model parameter (tr9: Kb2, Kb3)")
    s.set_defaults(func=cmd_pseudo)
    return p


def _add_identify_args(s, select=False):
    s.add_argument("model")
    s.add_argument("--data", required=True)
    s.add_argument("--dof", required=True)
    s.add_argument("--columns", action="append", default=[])
    s.add_argument("--where", action="append", default=[])
    s.add_argument("--params", required=not select)
    s.add_argument("--prior", action="append", default=[])
    s.add_argument("--method", choices=["sdb", "idb", "pidb"], default="pidb")
    s.add_argument("--sampler", choices=["tmcmc", "mcmc", "smc"], default="tmcmc")
    s.add_argument("--sigma", type=float, default=0.6)
    s.add_argument("--harmonics", type=int, default=5)
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--scheduler", help="'local' (default), 'serial' or a Dask scheduler address tcp://host:port")
    s.add_argument("--workers", type=int, help="local worker processes (default: cores - 1)")
    s.add_argument("--store")
    s.add_argument("--out", required=True)
    s.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE",
                   help="identification setting (n_increment, n_validation, accuracy, max_train, max_runs, "
                        "n_iterations, max_iterations, n_samples, ...; see flutterlab.identify.IdentificationSettings)")
    if select:
        s.add_argument("--candidates", default="ka2ka3,ka2neg,ka3ka5")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConvergenceError as exc:
        print(f"flutterlab {args.command}: failed: {exc}", file=sys.stderr)
        return 1
    except FlutterlabError as exc:
        print(f"flutterlab {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"flutterlab {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
