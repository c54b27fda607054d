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
    return 0


def cmd_flutter(args):
    from .linear import linear_analysis

    sysm = _model(args.model, _parse_sets(args.set))
    v_min = 0.0 if args.v_min is None else args.v_min
    v_max = 100.0 if args.v_max is None else args.v_max
    from . import limits

    limits.check_speed_range(v_min, v_max, step=0.05)
    la = linear_analysis(sysm, v_min, v_max)
    if args.json:
        print(json.dumps({
            "flutter": [{"V": c.V, "omega": c.omega, "frequency_Hz": c.omega / (2 * np.pi), "direction": c.direction}
                        for c in la.flutter],
            "divergence": [{"V": c.V, "direction": c.direction} for c in la.divergence],
        }, indent=2))
        return 0
    print(f"model {sysm.name}: speed range [{v_min:g}, {v_max:g}] m/s")
    if not la.flutter:
        print("  no flutter speed in range")
    for c in la.flutter:
        kind = "onset" if c.direction > 0 else "restabilisation"
        print(f"  flutter ({kind}): V = {c.V:.6f} m/s, omega = {c.omega:.5f} rad/s ({c.omega / (2 * np.pi):.5f} Hz)")
    if not la.divergence:
        print("  no divergence speed in range")
    for c in la.divergence:
        print(f"  divergence: V = {c.V:.6f} m/s")
    return 0


def cmd_continue(args):
    from .continuation import Continuation

    sysm = _model(args.model, _parse_sets(args.set))
    opts = {}
    for k in ("v_min", "v_max", "max_points", "amplitude_max", "max_step", "step"):
        v = getattr(args, k, None)
        if v is not None:
            opts[k] = v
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
        fl = [c.V for c in linear_analysis(sysm, lo, hi).flutter if c.direction > 0]
        at = f"V = {fl[0]:.6g} m/s" if fl else f"no flutter speed in [{lo:g}, {hi:g}] m/s"
        raise FlutterlabError(f"model {sysm.name!r}: no nonlinearity: the branch is a vertical line at the flutter "
                              f"speed ({at}); there is no LCO amplitude to continue")
    prog = _Progress(f"continuation of {sysm.name} (H = {args.harmonics})", True if args.progress else None)
    from .identify.cli import _stop_on_signals, save_atomic

    cont = Continuation(sysm, args.harmonics, args.stability, n_time=args.n_time, progress=prog, **opts)
    interrupted = False
    with _stop_on_signals():
        try:
            branch = cont.run()
        except KeyboardInterrupt:  # Ctrl-C, SIGTERM: keep the points found so far
            interrupted = True
            branch = cont.branch
            branch.status = "cancelled"
            branch.message = f"interrupted after {len(branch)} points"
        prog.done()
        out = save_atomic(branch.save, args.out, cancelled=branch.status in ("cancelled", "failed"))
    print(f"{branch.status}: {branch.message}")
    print(f"{len(branch)} points in {branch.wall_time_s:.3f} s -> {out / 'branch.csv'}, {out / 'summary.json'}")
    for h in branch.hopf:
        print(f"  Hopf: V = {h['V']:.6f} m/s, omega = {h['omega']:.5f} rad/s")
    for f in branch.folds:
        print(f"  fold: V = {f['V']:.7f} m/s, omega = {f['omega']:.5f} rad/s")
    for s in branch.stability_changes:
        print(f"  stability change ({s['kind']}): V = {s['V']:.7f} m/s")
    return 1 if branch.status == "failed" or interrupted else 0


def cmd_convergence(args):
    from .continuation import harmonic_convergence

    sysm = _model(args.model, _parse_sets(args.set))
    from . import limits

    Hs = _int_list(args.harmonics, "--harmonics")
    if min(Hs) < 1:
        raise FlutterlabError(f"--harmonics must be >= 1, got {min(Hs)}")
    for H in Hs:
        limits.check_system(sysm, H)
    speeds = _float_list(args.speeds, "--speeds") if args.speeds else []
    for v in speeds:
        limits.check("speed", v, "--speeds")
    limits.check_speed_range(args.v_min, args.v_max)
    _dof(sysm, args.dof)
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

    from . import limits

    sysm = _model(args.model, _parse_sets(args.set))
    n = sysm.n_state
    if args.x0:
        X0 = np.array(_float_list(args.x0, "--x0"))
        if X0.shape != (n,):
            raise FlutterlabError(f"--x0 needs {n} values [velocities of {', '.join(sysm.dofs)}, then their "
                                  f"displacements], got {X0.size}")
    else:
        X0 = np.zeros(n)
        dof = _dof(sysm, args.dof) or (sysm.nonlinear_dofs[0] if sysm.nonlinear_dofs else sysm.dofs[-1])
        X0[sysm.n_dof + sysm.dofs.index(dof)] = args.initial
    limits.check("speed", args.speed, "--speed")
    _check_simulation_length(sysm, args.speed, args.t_end)
    if args.out:
        _check_out_file(args.out)
    th = simulate(sysm, args.speed, X0, args.t_end)
    if args.out:
        th.to_csv(args.out)
        print(f"wrote {len(th.t)} samples to {args.out}")
    for d in sysm.dofs:
        print(f"  {d}: half peak-to-peak over the last 15 % = {th.amplitude(d):.6g}")
    if th.status != "ok":
        print(f"flutterlab simulate: {th.status}: the response left the bound at t = {th.t[-1]:.6g} s "
              f"of {args.t_end:g} s ({th.message}); the amplitudes above are not those of an LCO", file=sys.stderr)
        return 1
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


def _check_out_dir(out) -> Path:
    """``--out`` must be a directory that can be created and written; checked before any computation."""
    from .identify.cli import check_out_dir

    return check_out_dir(out)


def _check_out_file(out) -> Path:
    """An output file: its folder must exist or be creatable and writable, and it must not be a folder."""
    import os

    p = Path(out)
    if p.is_dir():
        raise FlutterlabError(f"--out {p}: is a folder, expected a file name")
    _check_out_dir(p.parent if str(p.parent) else ".")
    if p.exists() and not os.access(p, os.W_OK):
        raise FlutterlabError(f"--out {p}: file is not writable")
    return p


def cmd_serve(args):
    from .ui.serve import serve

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
    s.add_argument("--address", default="localhost",
                   help="interface to listen on (default localhost; a non-local address needs --allow-websocket-origin)")
    s.add_argument("--allow-websocket-origin", action="append", metavar="HOST[:PORT]",
                   help="host name (and port) the app's pages are served under, as the browser sees it; repeatable. "
                        "Required with a non-local --address; sessions are then signed (secret from "
                        "$BOKEH_SECRET_KEY, else generated)")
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
    s.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the Dask scheduler to answer (default 10)")
    s.add_argument("--worker-timeout", type=float, default=180.0, metavar="S",
                   help="seconds a Dask scheduler may have no worker before the run stops (default 180)")
    s.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE",
                   help="identification setting (n_increment, n_validation, accuracy, max_train, max_runs, "
                        "n_iterations, max_iterations, n_samples, ...; see flutterlab.identify.IdentificationSettings)")
    if select:
        s.add_argument("--candidates", default="ka2ka3,ka2neg,ka3ka5")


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
    try:
        limits.set_active(limits.parse_limit_options(getattr(args, "limit", []), getattr(args, "allow_large", False)))
        return int(args.func(args) or 0)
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
