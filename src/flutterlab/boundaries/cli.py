"""``flutterlab boundary``: two-parameter fold and Hopf curves on the command line (issue #12).

``flutterlab boundary MODEL --kind fold|hopf --param NAME --from A --to B [--harmonics H]
[--set NAME=VALUE ...] [--fold-index K] [--max-step S] [--branch DIR --label LPk] --out DIR``

writes ``DIR/curve.csv`` (columns ``NAME, V, omega``; folds add ``a1_<dof>, amp_<dof>`` for every
DoF, Hopf curves ``l1, criticality``; a ``kind`` column marks start, end, cusp and Bautin rows; one
row per point in continuation order) and ``DIR/summary.json`` (``kind, param, status, message,
n_points, wall_time_s, harmonics, special_points: [{"kind": "bautin"|"cusp", NAME: value, "V":
value, ...}]``).  A fold curve starts at fold K (default the first, 0-based) of the branch at
``NAME = A`` (or at the labelled fold ``--label`` of a saved branch ``--branch DIR``) and runs
towards B.  Exit status 0 when the curve ended regularly (B reached, a Bautin point, a cusp
that turned the curve back out of the interval, the speed range left), 1 when it failed.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from ..defaults import HARMONICS

__all__ = ["add_boundary_parser", "cmd_boundary", "hopf_records", "annotate_branch_hopf"]

_OK = {"to reached", "bautin", "from reached", "speed range left", "frequency to zero", "max points"}


def add_boundary_parser(sub, set_type=None):
    """Register the ``boundary`` subcommand on an argparse subparsers object."""
    s = sub.add_parser("boundary", help="two-parameter fold or Hopf curve in (NAME, V)",
                       description=__doc__.split("\n\n", 1)[1].replace("``", "") if __doc__ else None)
    s.add_argument("model", help="preset name or TOML model file")
    s.add_argument("--kind", choices=["fold", "hopf"], required=True, help="fold (LCO limit points) or hopf (flutter boundary)")
    s.add_argument("--param", required=True, help="name of the model parameter continued with V (e.g. Ka3, K_alpha)")
    s.add_argument("--from", dest="p_from", type=float, required=True, help="start value of the parameter")
    s.add_argument("--to", dest="p_to", type=float, required=True, help="the curve runs towards this value")
    s.add_argument("--harmonics", "-H", type=int, default=HARMONICS, help=f"harmonics of the fold curve (default {HARMONICS})")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", help="other model parameter, NAME=VALUE in SI units; repeatable (default: the preset's values)")
    s.add_argument("--fold-index", type=int, default=0, help="which fold of the start branch (0-based, default 0)")
    s.add_argument("--hopf-index", type=int, default=0, help="which flutter point (hopf kind; 0-based, default 0)")
    s.add_argument("--max-step", type=float, help="largest arclength step (scaled, default 0.1 fold / 0.05 hopf)")
    s.add_argument("--max-points", type=int, default=500, help="point budget (default 500)")
    s.add_argument("--v-min", type=float, default=0.0, help="lowest speed, m/s (default 0)")
    s.add_argument("--v-max", type=float, default=100.0, help="highest speed, m/s (default 100)")
    s.add_argument("--branch", help="saved branch folder (continue --out) to start from, with --label (default: compute the start branch at NAME = A)")
    s.add_argument("--label", help="label of the start point on --branch: LP1, LP2, ... for folds, HB1 for hopf (default: none)")
    s.add_argument("--out", required=True, help="output folder (curve.csv, summary.json)")
    s.add_argument("--plot", action="store_true", help="also draw the curve: figure.png and figure.html in the output folder")
    s.set_defaults(func=cmd_boundary)
    return s


def _parse_sets(items):
    from ..cli import parse_sets

    return parse_sets(items)


def cmd_boundary(args) -> int:
    from ..continuation.branch import Branch
    from ..errors import ParameterError
    from ..models import get_model
    from .fold import FoldCurveContinuation
    from .hopf import HopfCurveContinuation, refine_bautin

    sysm = get_model(args.model, **_parse_sets(args.set))
    for name in ("p_from", "p_to", "v_min", "v_max"):
        v = getattr(args, name)
        if not math.isfinite(v):
            raise ParameterError(f"--{name.replace('p_', '').replace('_', '-')} must be finite, got {v!r}")
    if args.param not in sysm.parameters:
        raise ParameterError(f"unknown parameter {args.param!r} for model {sysm.name!r}; known: "
                             f"{', '.join(sorted(sysm.parameters))}")
    if not 2 <= args.max_points <= 20000:
        raise ParameterError(f"--max-points must be in [2, 20000], got {args.max_points}")
    if not 1 <= args.harmonics <= 100:
        raise ParameterError(f"--harmonics must be in [1, 100], got {args.harmonics}")
    if args.max_step is not None and not (math.isfinite(args.max_step) and args.max_step > 0):
        raise ParameterError(f"--max-step must be a finite number > 0, got {args.max_step!r}")
    if not args.v_min < args.v_max:
        raise ParameterError(f"need --v-min < --v-max, got {args.v_min:g} >= {args.v_max:g}")
    if (args.branch is None) != (args.label is None):
        raise ParameterError("--branch and --label go together")
    sys0 = sysm.with_parameters(**{args.param: args.p_from})
    start = None
    if args.branch is not None:
        br = Branch.load(args.branch)
        if br.model != sysm.name:
            raise ParameterError(f"--branch {args.branch}: the saved branch is of model {br.model!r}, not {sysm.name!r}")
        pt = br.point_by_label(args.label)
        if abs(float(br.parameters.get(args.param, args.p_from)) - args.p_from) > 1e-12 * max(1.0, abs(args.p_from)):
            raise ParameterError(f"the saved branch has {args.param} = {br.parameters.get(args.param)!r}, not --from "
                                 f"{args.p_from:g}")
        if args.kind == "fold":
            if pt.kind != "fold":
                raise ParameterError(f"label {args.label} is a {pt.kind} point, not a fold (LPk)")
            from ..continuation.restart import resize_coefficients

            start = (resize_coefficients(pt.coefficients, args.harmonics), pt.omega, pt.V)
        else:
            start = (pt.V, pt.omega)
    opts = {"max_points": args.max_points, "v_min": args.v_min, "v_max": args.v_max}
    if args.max_step is not None:
        opts["max_step"] = args.max_step
    if args.kind == "fold":
        cont = FoldCurveContinuation(sys0, args.param, args.p_from, args.p_to, args.harmonics, start=start,
                                     fold_index=args.fold_index, **opts)
        curve = cont.run()
        for sp in curve.special_points:
            if sp["kind"] == "bautin":
                ref = refine_bautin(sys0, args.param, sp[args.param], sp["V"], sp["omega"], v_min=args.v_min,
                                    v_max=args.v_max)
                sp["from_fold_curve"] = {args.param: sp[args.param], "V": sp["V"], "omega": sp["omega"]}
                if ref is not None:
                    sp.update({args.param: ref[args.param], "V": ref["V"], "omega": ref["omega"],
                               "method": "zero of l1 on the Hopf curve, from the fold curve's extrapolation"})
    else:
        cont = HopfCurveContinuation(sys0, args.param, args.p_from, args.p_to, hopf_index=args.hopf_index,
                                     start=start, **opts)
        curve = cont.run()
        curve.harmonics = None
    out = Path(args.out)
    if curve.status not in _OK and len(curve) == 0:  # nothing to keep: say why, write no empty curve
        print(f"flutterlab boundary: failed: {curve.message}", file=sys.stderr)
        return 1
    curve.save(out)
    _stamp_summary(out)
    print(f"{curve.status}: {curve.message}", file=sys.stdout if curve.status in _OK else sys.stderr)
    print(f"{len(curve)} points in {curve.wall_time_s:.3f} s -> {out / 'curve.csv'}, {out / 'summary.json'}")
    for sp in curve.special_points:
        print(f"  {sp['kind']}: {args.param} = {sp[args.param]:.10g}, V = {sp['V']:.10g} m/s")
    _plot(out, args.plot)
    return 0 if curve.status in _OK else 1


def _stamp_summary(out: Path) -> None:
    """Add the provenance keys (version, command, time) to ``out/summary.json``."""
    from ..provenance import stamp
    from ..serialize import dumps

    f = out / "summary.json"
    f.write_text(dumps(stamp(json.loads(f.read_text())), indent=2))


def _plot(out: Path, enabled: bool) -> None:
    from ..figures import draw_plots

    draw_plots(out, enabled)


# ----------------------------------------------------------- criticality in flutter / continue
def hopf_records(system, crossings) -> list[dict]:
    """``{V, omega, l1, criticality}`` (plus ``dRe_dV``, ``direction``, ``method``) of flutter crossings."""
    from .lyapunov import hopf_criticality

    out = []
    for c in crossings:
        rec = {"V": c.V, "omega": c.omega, "frequency_Hz": c.omega / (2 * math.pi), "direction": c.direction}
        if system.n_nonlinear:
            hc = hopf_criticality(system, c)
            rec.update({"l1": hc.l1, "criticality": hc.criticality, "dRe_dV": hc.dRe_dV,
                        "l1_method": hc.method, "l1_normalisation": f"eigenvector displacement of {hc.dof} = 1"})
        out.append(rec)
    return out


def annotate_branch_hopf(branch, system) -> None:
    """Add ``l1`` and ``criticality`` to every entry of ``branch.hopf`` (in place)."""
    from ..errors import ParameterError
    from .lyapunov import criticality_label, lyapunov_coefficient

    for h in branch.hopf:
        try:
            l1, scale, *_ = lyapunov_coefficient(system, h["V"], h["omega"])
            h["l1"], h["criticality"] = l1, criticality_label(l1, scale)
        except ParameterError as exc:
            h["l1"], h["criticality"] = None, "undefined"
            h["note"] = str(exc)


# ------------------------------------------------------------------------------- onset
def add_onset_parser(sub):
    """Register ``flutterlab onset IDENT_DIR --out DIR`` (probabilistic LCO onset after an identification)."""
    s = sub.add_parser("onset", help="distribution of the LCO onset and flutter speeds over an identification's posterior",
                       description="Reads IDENT_DIR/posterior.csv and summary.json (flutterlab identify --out), writes "
                                   "DIR/onset.csv (V, cdf_onset, cdf_onset_lower, cdf_onset_upper, cdf_flutter), "
                                   "DIR/draws.csv and DIR/summary.json (onset_speed, flutter_speed: {mean, std, ci95}, "
                                   "p_subcritical, surrogate validation).")
    s.add_argument("identification", help="output folder of flutterlab identify")
    s.add_argument("--model", help="model (default: the identification's)")
    s.add_argument("--harmonics", "-H", type=int, help="harmonics (default: the identification's)")
    s.add_argument("--n-draws", type=int, default=2000, help="posterior draws (default 2000)")
    s.add_argument("--n-design", type=int, default=12, help="first harmonic-balance design size (default 12)")
    s.add_argument("--max-design", type=int, default=40, help="largest number of harmonic-balance runs (default 40)")
    s.add_argument("--accuracy", type=float, default=2e-3, help="relative RMS validation error to stop at (default 2e-3)")
    s.add_argument("--seed", type=int, default=1, help="seed of the draws and the design (default 1)")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--plot", action="store_true", help="also draw the CDFs: figure.png and figure.html in the output folder")
    s.set_defaults(func=cmd_onset)
    return s


def cmd_onset(args) -> int:
    from ..errors import ParameterError
    from ..identify.onset import onset_from_identification

    for name in ("n_draws", "n_design", "max_design"):
        v = getattr(args, name)
        if not 2 <= v <= 100000:
            raise ParameterError(f"--{name.replace('_', '-')} must be in [2, 100000], got {v}")
    if not (math.isfinite(args.accuracy) and args.accuracy > 0):
        raise ParameterError(f"--accuracy must be > 0, got {args.accuracy!r}")
    if args.n_design > args.max_design:
        raise ParameterError(f"--n-design ({args.n_design}) must be <= --max-design ({args.max_design})")
    if args.harmonics is not None:
        from .. import limits

        if args.harmonics < 1:
            raise ParameterError(f"--harmonics must be >= 1, got {args.harmonics}")
        limits.check("harmonics", args.harmonics, "--harmonics")
    if args.seed < 0:
        raise ParameterError(f"--seed must be >= 0, got {args.seed}")
    od = onset_from_identification(args.identification, model=args.model, harmonics=args.harmonics,
                                   n_draws=args.n_draws, n_design=args.n_design, max_design=args.max_design,
                                   accuracy=args.accuracy, rng=args.seed)
    out = Path(args.out)
    od.save(out)
    _stamp_summary(out)
    s = od.summary()
    print(f"{od.status}: {od.message}")
    on, fl = s["onset_speed"], s["flutter_speed"]
    if on["mean"] is not None:
        print(f"  onset speed: mean {on['mean']:.5g} m/s, std {on['std']:.3g}, 95 % [{on['ci95'][0]:.5g}, {on['ci95'][1]:.5g}]")
    if fl["mean"] is not None:
        print(f"  flutter speed: mean {fl['mean']:.5g} m/s, std {fl['std']:.3g}")
    print(f"  P(subcritical) = {s['p_subcritical']:.4g}")
    for n in od.notes:
        print(f"  note: {n}")
    print(f"-> {out / 'onset.csv'}, {out / 'summary.json'}")
    _plot(out, args.plot)
    return 0 if od.status != "failed" else 1
