"""``flutterlab identify`` and ``flutterlab select`` (argument parsing lives in :mod:`flutterlab.cli`).

``flutterlab identify MODEL --data FILE --dof h --params Ka2,Ka3 --prior Ka2=-1000:1000 --prior
Ka3=-10000:10000 --method pidb --sigma 0.6 --seed 1 --out DIR`` writes ``DIR/posterior.csv``,
``DIR/iterations.csv``, ``DIR/bands.csv`` and ``DIR/summary.json``; progress goes to stderr.

``--setting NAME=VALUE`` (repeatable) sets any :class:`~flutterlab.identify.IdentificationSettings`
field (``n_increment``, ``n_validation``, ``accuracy``, ``max_train``, ``max_runs``, ``n_iterations``,
``n_samples``, ``amplitude_range=LO:HI`` ...), e.g. for a branch on which V is not a function of the
amplitude (TR9's whirl branch from its second flutter onset): ``--setting
features=arclength,hopf_index=1,v_min=150,v_max=350`` (``features=auto`` picks arclength for tr9).

``flutterlab select MODEL --data FILE --dof h [--candidates ka2ka3,ka2neg,ka3ka5] --out DIR`` writes
``DIR/ranking.csv``, ``DIR/ranking.json`` and one identification directory per candidate.

``--workers N`` (identify, select) sets the number of local worker processes (default: cores - 1);
``--scheduler serial`` runs every HBM run in the calling process, ``--scheduler tcp://...`` on Dask.

``flutterlab pseudo MODEL --out FILE.csv [--dataset 1|2] [--k N] [--noise FRAC] [--seed S] [--harmonics H]
[--dof DOF] [--set NAME=VALUE ...]`` writes pseudo LCO observations of a model with known parameters
(thesis §6.5) in the observation format that ``identify --data`` reads, and ``FILE.json`` beside it
with the truth, the noise-free values and the settings (:func:`run_pseudo`).

Exit status 0 on success, 2 on bad input (the message names it), 1 on a failed or cancelled run, 3 when
``identify`` finished but its surrogate has not converged (status "not converged", results written
with widened intervals and a warning).
"""

from __future__ import annotations

import sys

from ..errors import FlutterlabError, ParameterError
from ..progress import Progress
from ..outputs import Terminate as _Terminate
from ..outputs import UNFINISHED, check_out_dir, save_atomic
from ..outputs import stop_on_signals as _stop_on_signals
from ..namevalue import parse_pairs
from .observations import read_observations

__all__ = ["run_identify", "run_select", "run_pseudo", "parse_priors", "parse_settings"]


def _value(text: str):
    t = text.strip()
    low = t.lower()
    if low in ("none", "null", ""):
        return None
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if ":" in t:  # a range, e.g. amplitude_range=0.002:0.05
        return tuple(_value(p) for p in t.split(":"))
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        return t


def parse_settings(items) -> dict:
    """``["n_increment=10", "accuracy=0.01", "amplitude_range=0.002:0.05"]`` -> typed settings dict."""
    from dataclasses import fields

    from .settings import IdentificationSettings

    types = {f.name: str(f.type) for f in fields(IdentificationSettings)}
    out = {}
    for k, v in parse_pairs(list(items or []), "--setting").items():
        if k not in types:
            raise ParameterError(f"--setting: unknown setting {k!r}; known: {', '.join(sorted(types))}")
        out[k] = _typed_value(k, v, types[k])
    return out


def _typed_value(name: str, text: str, kind: str):
    """The value of ``--setting name=text`` as the setting's type (``kind``, the field's annotation): integers
    (also written ``1e4``), reals, true/false, LOW:HIGH ranges, names; ``none`` where the setting may be None.
    The ranges are checked by :meth:`IdentificationSettings.validate`."""
    v = _value(text)
    if v is None:
        if "None" in kind:
            return None
        raise ParameterError(f"--setting {name}: needs a value, got {text!r}")
    base = kind.split("|")[0].strip()
    if base == "int":
        if isinstance(v, float) and v.is_integer() and abs(v) < 2 ** 53:
            return int(v)
        if isinstance(v, int) and not isinstance(v, bool):
            return v
        raise ParameterError(f"--setting {name}: expected an integer, got {text!r}")
    if base == "float":
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
        raise ParameterError(f"--setting {name}: expected a number, got {text!r}")
    if base == "bool":
        if isinstance(v, bool):
            return v
        if v in (0, 1):
            return bool(v)
        raise ParameterError(f"--setting {name}: expected true or false, got {text!r}")
    if base == "tuple":
        if isinstance(v, tuple) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return tuple(float(x) for x in v)
        raise ParameterError(f"--setting {name}: expected LOW:HIGH, got {text!r}")
    if base == "dict":
        raise ParameterError(f"--setting {name}: is a mapping of sampler keywords, set through the Python API")
    return text.strip()


def parse_priors(items) -> dict:
    """``["Ka2=-1000:1000", ...]`` (or comma-joined) -> ``{"Ka2": (-1000.0, 1000.0)}``."""
    out = {}
    for it in items or []:
        for part in str(it).split(","):
            part = part.strip()
            if not part:
                continue
            if "=" not in part or ":" not in part.split("=", 1)[1]:
                raise ParameterError(f"--prior expects NAME=LOW:HIGH, got {part!r}")
            name, rng = part.split("=", 1)
            lo, hi = rng.split(":", 1)
            try:
                lo_f, hi_f = float(lo), float(hi)
            except ValueError:
                raise ParameterError(f"--prior {name}: bounds {rng!r} are not numbers") from None
            if not lo_f < hi_f:
                raise ParameterError(f"--prior {name}: need LOW < HIGH, got {lo_f:g} >= {hi_f:g}")
            out[name.strip()] = (lo_f, hi_f)
    return out


def _plot(path, enabled):
    """The ``--plot`` hook (:func:`flutterlab.figures.draw_plots`)."""
    from ..figures import draw_plots

    draw_plots(path, enabled)


def _output_units(summ: dict, dof: str) -> dict:
    """Units of the columns of the identification's CSV files (SI; parameters as in the model's units table)."""
    from ..models import get_model

    try:
        units = getattr(get_model(summ.get("model", "")), "units", None) or {}
    except FlutterlabError:
        units = {}
    amp = units.get(dof, "")
    params = {n: units.get(n, "") for n in summ.get("parameters", {}) or summ.get("prior", {})}
    return {"posterior.csv": {**params, "weight": "1 (normalised importance weight)"},
            "bands.csv": {"amplitude": amp, "s": "1 (normalised arclength)", "stability_probability": "1",
                          "V": "m/s (columns mean, *_lo, *_hi and V_*)", "amp": f"{amp} (columns amp_*)"},
            "observations.csv": {"V": "m/s", "amplitude": amp, "stability": "stable/unstable", "frequency_Hz": "Hz"},
            "iterations.csv": {"surrogate_std": "m/s", "sigma_p": "m/s", "sigma_likelihood": "m/s",
                               "validation_rmse": "m/s", "accuracy": "1", "wall_time_s": "s",
                               **{f"{n}_{k}": u for n, u in params.items() for k in ("mean", "std", "ci95_low",
                                                                                     "ci95_high")}}}


def _record_data(out, obs, args):
    """Keep the observations beside the result (``observations.csv``) and name them in ``summary.json``
    (``data``, and ``truth`` when they are pseudo data with a sidecar), so that the figure can show them."""
    import json
    from pathlib import Path

    obs.to_csv(Path(out) / "observations.csv")
    summ_path = Path(out) / "summary.json"
    summ = json.loads(summ_path.read_text())
    summ["data"] = str(args.data)
    summ["observations_source"] = obs.source
    summ["units"] = _output_units(summ, obs.dof)
    side = Path(str(args.data)).with_suffix(".json")
    if side.is_file():
        try:
            truth = json.loads(side.read_text()).get("truth")
        except (OSError, ValueError):
            truth = None
        if isinstance(truth, dict):
            summ["truth"] = truth
    summ_path.write_text(json.dumps(summ, indent=2))


def _observations(args):
    from pathlib import Path

    from .. import datasets, limits

    p = Path(args.data)
    if datasets.is_dataset(args.data) and not p.exists():  # --data bristol-cfg1 (a shipped dataset)
        obs = datasets.load(args.data, dof=args.dof, columns=args.columns or None, where=args.where or None)
    else:
        if p.is_dir():
            raise ParameterError(f"--data {p}: is a folder, expected an observation file (CSV)")
        obs = read_observations(args.data, dof=args.dof, columns=args.columns or None, where=args.where or None)
    limits.check("observations", len(obs), f"--data {p}: observations")
    limits.check("speed", float(max(abs(obs.V.max()), abs(obs.V.min()))), f"--data {p}: largest speed V")
    return obs


def _check_inputs(args, settings) -> None:
    """Model size, harmonics and surrogate grid against :mod:`flutterlab.limits`, before any work."""
    from .. import limits
    from ..models import get_model

    if args.harmonics is not None and args.harmonics < 1:
        raise ParameterError(f"--harmonics must be >= 1, got {args.harmonics}")
    if getattr(args, "seed", None) is not None and args.seed < 0:
        raise ParameterError(f"--seed must be >= 0, got {args.seed}")
    limits.check_system(get_model(args.model), args.harmonics)
    from .settings import IdentificationSettings

    IdentificationSettings.from_kwargs(**settings)  # types, ranges and cost limits of every --setting


def _store(args):
    """Open ``--store`` (an SQLite run store) now, so that a bad path fails before any work."""
    import sqlite3
    from pathlib import Path

    from ..execution import RunStore

    if not args.store:
        if getattr(args, "shipped_runs", False):
            raise ParameterError("--shipped-runs needs --store FILE.sqlite (the runs are copied into it)")
        return None
    p = Path(args.store)
    if p.is_dir():
        raise ParameterError(f"--store {p}: is a folder, expected a run-store file (SQLite)")
    try:
        store = RunStore(p)
        store.count()
    except sqlite3.DatabaseError as exc:
        raise ParameterError(f"--store {p}: not a flutterlab run store (SQLite): {exc}") from None
    except (sqlite3.Error, OSError) as exc:
        raise ParameterError(f"--store {p}: cannot open it: {exc}") from None
    if getattr(args, "shipped_runs", False):
        from .shipped_runs import seed_store, shipped_runs_info

        info = shipped_runs_info()
        n = seed_store(store)
        print(f"shipped runs: {n} of {info.n_runs} copied into {p}" + (
            "" if info.usable else f" (computed by engine {info.engine}, not this engine's {_engine()}: not used)"),
            file=sys.stderr)
    return store


def _engine():
    from ..execution import engine_version

    return engine_version()


def _executor(args):
    from ..execution import get_executor

    workers = getattr(args, "workers", None)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ParameterError(f"--workers must be a positive integer, got {workers!r}")
    if workers is not None and args.scheduler and args.scheduler.strip().lower() not in ("local", "processes"):
        raise ParameterError(f"--workers sets local worker processes; it does not apply to --scheduler {args.scheduler}")
    opts = {k: getattr(args, k) for k in ("connect_timeout", "worker_timeout") if getattr(args, k, None) is not None}
    for k, v in opts.items():
        if not v > 0:
            raise ParameterError(f"--{k.replace('_', '-')} must be a positive number of seconds, got {v!r}")
    # always our own executor, so that a cancelled run can end its workers at once
    ex = get_executor(args.scheduler or None, max_workers=workers, **opts)
    if type(ex).__name__ == "DaskExecutor" and not getattr(args, "debug", False):
        import logging  # distributed logs its own tracebacks of a lost connection; ours is one line

        for name in ["distributed"] + [n for n in logging.root.manager.loggerDict if n.startswith("distributed.")]:
            logging.getLogger(name).setLevel(logging.CRITICAL)
    return ex


def _stop_executor(ex, cancelled: bool) -> None:
    """Close the executor; after a cancel, terminate local workers instead of waiting for their runs."""
    if ex is None:
        return
    if cancelled and hasattr(ex, "terminate"):
        ex.terminate()
    else:
        ex.close()


def _with_default_priors(model: str, params, prior: dict, imposed_form=None) -> dict:
    """``prior`` completed with the model's default box (:func:`flutterlab.identify.presets.default_prior`) for each
    nonlinear parameter of ``params`` without ``--prior``; a physical parameter needs its ``--prior``, and a name that
    is not a parameter of the model is refused (unless a nonlinear ``form`` imposed by ``--setting form=...`` brings
    its own names)."""
    from ..models import get_model
    from .presets import identification_defaults

    system = get_model(model)
    nonlinear = dict(getattr(system, "nonlinear_parameters", {}) or {})
    physical = dict(system.parameters)
    out = dict(prior)
    for name in params:
        if name in out:
            continue
        if name in nonlinear:  # the app's default box too (a box around zero: thesis Table 5.1)
            out[name] = tuple(identification_defaults(model).prior(name, float(nonlinear[name])))
        elif name in physical:  # a radius or a density has no box around zero: the user gives it
            raise ParameterError(f"--params {name}: a physical parameter of model {system.name!r} has no default "
                                 f"prior; give --prior {name}=LOW:HIGH")
        elif imposed_form is None:
            raise ParameterError(f"--params {name}: not a parameter of model {system.name!r}; its nonlinear "
                                 f"parameters: {', '.join(sorted(nonlinear))}")
    return out


def run_identify(args) -> int:
    from .scheme import Identification

    obs = _observations(args)
    params = [p.strip() for p in (args.params or "").split(",") if p.strip()]
    if not params:
        raise ParameterError("--params must name the parameters to identify, e.g. --params Ka2,Ka3")
    prior = parse_priors(args.prior)
    settings = parse_settings(getattr(args, "setting", []))
    prior = _with_default_priors(args.model, params, prior, imposed_form=settings.get("form"))
    prog = Progress(f"{args.method.upper()} {args.model}")
    _check_inputs(args, settings)
    check_out_dir(args.out)
    store = _store(args)
    interrupted = None
    with _stop_on_signals() as signals:
        ex = _executor(args)
        try:
            ident = Identification(args.model, args.dof, params, prior, obs, method=args.method,
                                   sampler=args.sampler, sigma=args.sigma, harmonics=args.harmonics, seed=args.seed,
                                   store=store, executor=ex, progress=prog, **settings)
            signals.callbacks.append(ident.cancel)  # stops at the next check even if the interrupt is lost
            try:
                for rec in ident.iterate():
                    ps = ", ".join(f"{n} = {m:.6g} +- {s:.3g}" for n, m, s in zip(rec.names, rec.mean, rec.std))
                    prog.write(f"iteration {rec.index}: {rec.runs_new} new runs ({rec.runs_made} computed), "
                               f"{rec.runs_held} held, accuracy {100 * rec.accuracy:.2f} %, surrogate std "
                               f"{rec.surrogate_std:.3g} m/s, sigma_p {rec.sigma_p:.3g} m/s: {ps}")
            except KeyboardInterrupt as exc:
                interrupted = "SIGTERM" if isinstance(exc, _Terminate) else "Ctrl-C"
                ident.cancel()
            if interrupted is None and signals.received is not None and ident.cancelled:
                interrupted = signals.received  # the exception was lost; the cancel flag stopped the scheme
        finally:  # an executor given to Identification is not closed by it
            prog.close()
            _stop_executor(ex, cancelled=interrupted is not None)
        res = ident.result
        if interrupted is not None:
            res.status = "cancelled"
            res.message = (f"cancelled by {interrupted} after {len(res.records)} complete iteration(s); rerun with "
                           "the same --store to resume" if store is not None else
                           f"cancelled by {interrupted} after {len(res.records)} complete iteration(s)")

        def save(folder):
            res.save(folder)
            _record_data(folder, obs, args)

        # a finished result, converged or not, replaces an earlier one; an unfinished one never replaces a finished
        # result and goes to OUT.cancelled (a "not converged" rerun went there too, as if interrupted)
        out = save_atomic(save, args.out, cancelled=res.status in UNFINISHED)
    if interrupted is not None:
        sys.stderr.write(f"flutterlab identify: {res.message}; partial results in {out}\n")
    s = res.summary()
    print(f"{res.method.upper()} {res.status}: {s['iterations']} iteration(s), {res.hbm_runs} HBM runs "
          f"({res.runs_made} computed, {res.runs_reused} from the store), {res.wall_time_s:.1f} s")
    for sym in s.get("symmetries", []):
        print(f"  symmetry: {', '.join(f'{k} -> {v}' for k, v in sym['map'].items())} ({sym['check']}): {sym['reason']}")
    for note in s.get("symmetry_notes", []):
        print(f"  symmetry note: {note}")
    for name, p in s["parameters"].items():
        label = p.get("quantity", name)
        extra = "" if p.get("sign_identifiable", True) else (
            f"; sign not identifiable, P({name} < 0) = {p['p_negative']:.3f}")
        print(f"  {label}: mean {p['mean']:.6g}, std {p['std']:.4g}, COV {100 * p['cov']:.2f} %, "
              f"95 % [{p['ci95'][0]:.6g}, {p['ci95'][1]:.6g}]{extra}")
    if len(s.get("modes", [])) > 1:
        for i, md in enumerate(s["modes"], 1):
            ps = ", ".join(f"{n} {md['mean'][n]:.5g} +- {md['std'][n]:.3g} [{md['ci95'][n][0]:.5g}, {md['ci95'][n][1]:.5g}]"
                           for n in md["mean"])
            mir = f" (mirror image of mode {md['mirror_image_of']})" if "mirror_image_of" in md else ""
            print(f"  mode {i}: mass {md['mass']:.3f}: {ps}{mir}")
    for w in s.get("warnings", []):  # with the numbers they qualify (stdout)
        print(f"WARNING: {w}")
    if s["log_evidence"] is not None:
        print(f"  log evidence {s['log_evidence']:.4f}; observations in the polymorphic 95 % band: "
              f"{s['fraction_in_band']:.3f}")
    print(f"wrote {out / 'posterior.csv'}, {out / 'posterior.nc'}, {out / 'iterations.csv'}, {out / 'bands.csv'}, "
          f"{out / 'summary.json'}, {out / 'observations.csv'}")
    _plot(out, getattr(args, "plot", False))
    return 0 if res.status == "completed" else (3 if res.status == "not converged" else 1)


def run_select(args) -> int:
    from .select import CANDIDATES, select_models

    obs = _observations(args)
    names = [c.strip() for c in (args.candidates or "").split(",") if c.strip()]
    if args.candidates is not None and not names:
        raise ParameterError("--candidates: no candidate named (leave the option out for the default set)")
    unknown = [c for c in names if c not in CANDIDATES]
    if unknown:
        raise ParameterError(f"unknown candidate(s) {unknown}; known: {', '.join(CANDIDATES)}")
    over = parse_priors(args.prior)
    priors = {}
    for c in names:  # a --prior applies to every candidate that has that parameter
        mine = {k: v for k, v in over.items() if k in CANDIDATES[c]["params"]}
        if mine:
            priors[c] = mine
    prog = Progress(f"select {args.model}")
    settings = parse_settings(getattr(args, "setting", []))
    _check_inputs(args, settings)
    check_out_dir(args.out)
    store = _store(args)
    with _stop_on_signals():
        ex = _executor(args)
        ok = False
        try:
            sel = select_models(args.model, obs, dof=args.dof, candidates=names, sigma=args.sigma, method=args.method,
                                sampler=args.sampler, harmonics=args.harmonics, seed=args.seed, store=store,
                                executor=ex, progress=prog, priors=priors, **settings)
            ok = True
        finally:
            prog.close()
            _stop_executor(ex, cancelled=not ok)
        out = save_atomic(sel.save, args.out)
    print(sel.describe())
    print("rank  candidate  log evidence   quality %   in band   parameters")
    for e in sel.entries:
        lz = "n/a" if e["log_evidence"] is None else f"{e['log_evidence']:.3f}"
        ps = ", ".join(f"{n}={m:.5g} ({100 * c:.1f} %)" for n, m, c in zip(e["params"], e["mean"], e["cov"]))
        print(f"{e['rank_evidence']:4d}  {e['candidate']:9s} {lz:>12s}  {100 * (e['quality'] or float('nan')):9.2f}  "
              f"{e['fraction_in_band'] if e['fraction_in_band'] is not None else float('nan'):7.3f}   {ps}")
    print(f"by evidence: {', '.join(sel.by_evidence)}; by quality: {', '.join(sel.by_quality)}")
    for note in sel.notes:
        print(f"NOTE: {note}")
    print(f"wrote {out / 'ranking.csv'}, {out / 'ranking.json'}")
    if getattr(args, "plot", False):
        _plot(out, True)
        for name in sel.results:
            _plot(out / name, True)
    statuses = [e["status"] for e in sel.entries]
    if all(st == "completed" for st in statuses):
        return 0
    bad = [f"{e['candidate']} ({e['status']})" for e in sel.entries if e["status"] != "completed"]
    if all(st in ("completed", "not converged") for st in statuses):  # as identify: results written, exit 3
        print(f"flutterlab select: warning: the identifications of {', '.join(bad)} have not converged (an unconverged "
              f"surrogate, or a box that truncates the posterior: their summary.json warnings say which): their evidence "
              f"and intervals are not to be trusted yet; the ranking is written", file=sys.stderr)
        return 3
    print(f"flutterlab select: failed: {', '.join(bad)}; the ranking of the others is written", file=sys.stderr)
    return 1


def _dof_unit(model, dof) -> str:
    if dof == "tip_deflection":
        return "m"
    try:
        from ..models import get_model

        return (getattr(get_model(model), "units", None) or {}).get(dof, "")
    except FlutterlabError:
        return ""


def _pseudo_sidecar_path(out):
    from pathlib import Path

    out = Path(out)
    if out.suffix.lower() == ".json":
        raise ParameterError(f"--out {out}: the observations are a CSV file (FILE.csv); FILE.json is written beside it")
    return out, out.with_suffix(".json")


def run_pseudo(args, sets=None) -> int:
    """``flutterlab pseudo``: pseudo LCO observations of a model with known parameters (thesis §6.5).

    ``args`` carries ``model``, ``out`` (the CSV path), ``dataset``, ``k``, ``noise``, ``seed``,
    ``harmonics``, ``dof``; ``sets`` the ``--set NAME=VALUE`` overrides (parsed by the caller).

    * ``tr9``: :func:`flutterlab.identify.pseudo.tr9_pseudo_data` -- dataset 1 observes the beta_1C amplitude
      (rad; truth Kb2 = -31.32, Kb3 = 590.6), dataset 2 the wing-tip deflection ``tip_deflection`` (m;
      -20.04, 379.0); ``k`` (default 6) points at stratified random arclengths of the branch from the
      second flutter onset over [150, 350] m/s, continued at ``harmonics`` (default 12).  ``--set``
      takes ``Kb2`` and ``Kb3`` only; ``--dof`` (optional) must be the dataset's quantity, or picks the
      dataset when ``--dataset`` is not given.
    * any other model: :func:`flutterlab.identify.pseudo_data` on ``get_model(MODEL, **sets)`` --
      ``k`` (default 8) points on the unstable and stable parts of the branch from the first Hopf
      point, amplitude of ``dof`` (default ``h``), ``harmonics`` default 5.

    ``noise`` (default 0.05) is the relative std of the Gaussian noise on V and on the amplitude; the
    noise and the point positions are seeded by ``seed`` (default 1).  Writes the documented
    observation CSV (``V, amplitude, stability, frequency_Hz``; :meth:`Observations.to_csv`) and
    ``FILE.json`` with the model, observed quantity, truth, settings, the observations and their
    noise-free values (``V_true`` m/s, ``amplitude_true`` in the observed unit).  Returns 0.
    """
    import json
    import math

    import numpy as np

    from ..provenance import stamp
    from .observations import Observations

    out, side = _pseudo_sidecar_path(args.out)
    sets = dict(sets or {})
    k, noise, seed, H = args.k, args.noise, args.seed, args.harmonics
    if k is not None and k < 2:
        raise ParameterError(f"--k must be an integer >= 2 (observations), got {k}")
    if seed is not None and seed < 0:
        raise ParameterError(f"--seed must be >= 0, got {seed}")
    if noise is not None and not (math.isfinite(noise) and 0 <= noise < 0.5):
        raise ParameterError(f"--noise must be a fraction in [0, 0.5) (0.05 = 5 %), got {noise!r}: at 50 % and more, "
                             f"noisy speeds and amplitudes turn negative")
    if H is not None and H < 1:
        raise ParameterError(f"--harmonics must be >= 1, got {H}")
    from .. import limits

    if k is not None:
        limits.check("observations", k, "--k")
    if H is not None:
        limits.check("harmonics", H, "--harmonics")
    if out.is_dir():
        raise ParameterError(f"--out {out}: is a folder, expected a file name FILE.csv")
    check_out_dir(out.parent, replaces=False)
    noise = 0.05 if noise is None else float(noise)
    seed = 1 if seed is None else int(seed)
    is_tr9 = str(args.model).strip().lower() == "tr9"
    settings = {"k": k, "noise": noise, "seed": seed, "harmonics": H}
    prog = Progress(f"pseudo data of {args.model}: continuation",
                    enabled=bool(getattr(args, "progress", False)) or sys.stderr.isatty())
    if is_tr9:
        from .pseudo import TR9_DATASETS, tr9_pseudo_data

        dataset = args.dataset
        if dataset is None and args.dof is not None:
            by_dof = {q: d for d, (q, _, _) in TR9_DATASETS.items()}
            if args.dof not in by_dof:
                raise ParameterError(f"--dof {args.dof!r}: the tr9 pseudo data observe "
                                     + " or ".join(f"{q!r} (dataset {d})" for q, d in by_dof.items()))
            dataset = by_dof[args.dof]
        dataset = 1 if dataset is None else dataset
        if dataset not in TR9_DATASETS:
            raise ParameterError(f"--dataset must be 1 (beta_1C) or 2 (tip_deflection), got {dataset!r}")
        quantity = TR9_DATASETS[dataset][0]
        if args.dof is not None and args.dof != quantity:
            raise ParameterError(f"--dof {args.dof!r}: dataset {dataset} observes {quantity!r}")
        bad = sorted(set(sets) - {"Kb2", "Kb3"})
        if bad:
            raise ParameterError(f"--set {', '.join(bad)}: the tr9 pseudo data take Kb2 and Kb3 only")
        kw = {"k": 6 if k is None else int(k), "noise": noise}
        if H is not None:
            kw["harmonics"] = int(H)
        with prog:
            pd = tr9_pseudo_data(dataset, rng=seed, progress=prog, **kw, **sets)
        obs = Observations(**pd.observation_fields())
        _, kb2, kb3 = TR9_DATASETS[dataset]
        truth = {"Kb2": float(sets.get("Kb2", kb2)), "Kb3": float(sets.get("Kb3", kb3))}
        truth.update({n: float(v) for n, v in pd.meta.get("truth", {}).items()})
        settings.update({"dataset": dataset, "k": len(pd), "harmonics": int(pd.meta["harmonics"]),
                         "hopf_V": float(pd.meta["hopf_V"]), "hopf_index": 1, "v_range": [150.0, 350.0]})
        noise_free = {"V_true": pd.V_true.tolist(), "amplitude_true": pd.amplitude_true.tolist(), "s": pd.s.tolist()}
        function = "flutterlab.identify.pseudo.tr9_pseudo_data"
    else:
        from ..models import get_model
        from .pseudo import pseudo_data

        if args.dataset is not None:
            raise ParameterError(f"--dataset applies to the tr9 model only (thesis §6.5), not to {args.model!r}")
        sysm = get_model(args.model, **sets)
        dof = args.dof or "h"
        kw = {"dof": dof, "noise": noise, "harmonics": 5 if H is None else int(H)}
        if k is not None:
            kw["k"] = int(k)
        with prog:
            obs = pseudo_data(sysm, rng=seed, progress=prog, **kw)
        truth = {n: float(v) for n, v in obs.meta["truth"].items()}
        settings.update({"k": len(obs), "harmonics": kw["harmonics"]})
        noise_free = {"V_true": np.asarray(obs.meta["V_true"]).tolist(),
                      "amplitude_true": np.asarray(obs.meta["amplitude_true"]).tolist()}
        function = "flutterlab.identify.pseudo_data"
    out.parent.mkdir(parents=True, exist_ok=True)
    obs.to_csv(out)
    doc = {"kind": "pseudo_observations", "model": str(args.model), "dof": obs.dof,
           "units": {"V": "m/s", "amplitude": _dof_unit(args.model, obs.dof), "frequency_Hz": "Hz"}, "csv": out.name, "source": obs.source, "function": function,
           "truth": truth, "settings": settings, "observations": obs.to_dict(), "noise_free": noise_free,
           "read_back": f"flutterlab identify {args.model} --data {out} --dof {obs.dof} ..."}
    side.write_text(json.dumps(stamp(doc), indent=2))
    print(f"{len(obs)} pseudo observations of {obs.dof} ({obs.n_unstable} unstable, {obs.n_stable} stable) from "
          f"{args.model} with {', '.join(f'{n} = {v:g}' for n, v in truth.items())}, {100 * noise:g} % noise, seed {seed}")
    print("         V m/s    amplitude   stability")
    for v, a, st in zip(obs.V, obs.amplitude, obs.stable):
        print(f"  {v:12.6g} {a:12.6g}   {'stable' if st else 'unstable'}")
    print(f"wrote {out}, {side}")
    _plot(out, getattr(args, "plot", False))
    return 0
