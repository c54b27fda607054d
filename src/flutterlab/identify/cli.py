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

Exit status 0 on success, 2 on bad input (the message names it), 1 on a failed or cancelled run.
"""

from __future__ import annotations

import sys
import time

from ..errors import FlutterlabError, ParameterError
from .observations import _parse_mapping, read_observations

__all__ = ["run_identify", "run_select", "parse_priors", "parse_settings"]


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

    from .scheme import IdentificationSettings

    known = {f.name for f in fields(IdentificationSettings)}
    out = {}
    for k, v in _parse_mapping(list(items or []), "--setting").items():
        if k not in known:
            raise ParameterError(f"--setting: unknown setting {k!r}; known: {', '.join(sorted(known))}")
        out[k] = _value(v)
    return out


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


class _StderrProgress:
    """One updating line on stderr (a plain line per message when stderr is not a terminal)."""

    def __init__(self):
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self._last = ""
        self._last_t = 0.0

    def __call__(self, fraction, message):
        t = time.perf_counter() - self.t0
        head = ":".join(message.split(":")[:2])  # "iteration n: stage" changes -> a new line
        if self.tty:
            sys.stderr.write(f"\r[{t:7.1f} s] {message[:110]:110s} {100 * fraction:5.1f} %")
            sys.stderr.flush()
        elif head != self._last or t - self._last_t > 5.0 or fraction >= 1.0:
            sys.stderr.write(f"[{t:7.1f} s] {message} ({100 * fraction:.0f} %)\n")
            self._last, self._last_t = head, t

    def done(self):
        if self.tty:
            sys.stderr.write("\n")


def _observations(args):
    return read_observations(args.data, dof=args.dof, columns=args.columns or None, where=args.where or None)


def _executor(args):
    from ..execution import get_executor

    return get_executor(args.scheduler) if args.scheduler else None


def run_identify(args) -> int:
    from .scheme import Identification

    obs = _observations(args)
    params = [p.strip() for p in (args.params or "").split(",") if p.strip()]
    if not params:
        raise ParameterError("--params must name the parameters to identify, e.g. --params Ka2,Ka3")
    prior = parse_priors(args.prior)
    prog = _StderrProgress()
    ident = Identification(args.model, args.dof, params, prior, obs, method=args.method, sampler=args.sampler,
                           sigma=args.sigma, harmonics=args.harmonics, seed=args.seed, store=args.store,
                           executor=_executor(args), progress=prog, **parse_settings(getattr(args, "setting", [])))
    try:
        for rec in ident.iterate():
            prog.done()
            ps = ", ".join(f"{n} = {m:.6g} +- {s:.3g}" for n, m, s in zip(rec.names, rec.mean, rec.std))
            sys.stderr.write(f"iteration {rec.index}: {rec.runs_new} new runs ({rec.runs_made} computed), "
                             f"{rec.runs_held} held, accuracy {100 * rec.accuracy:.2f} %, surrogate std "
                             f"{rec.surrogate_std:.3g} m/s, sigma_p {rec.sigma_p:.3g} m/s: {ps}\n")
    except KeyboardInterrupt:
        ident.cancel()
    res = ident.result
    out = res.save(args.out)
    s = res.summary()
    print(f"{res.method.upper()} {res.status}: {s['iterations']} iteration(s), {res.hbm_runs} HBM runs "
          f"({res.runs_made} computed, {res.runs_reused} from the store), {res.wall_time_s:.1f} s")
    for name, p in s["parameters"].items():
        print(f"  {name}: mean {p['mean']:.6g}, std {p['std']:.4g}, COV {100 * p['cov']:.2f} %, "
              f"95 % [{p['ci95'][0]:.6g}, {p['ci95'][1]:.6g}]")
    if s["log_evidence"] is not None:
        print(f"  log evidence {s['log_evidence']:.4f}; observations in the polymorphic 95 % band: "
              f"{s['fraction_in_band']:.3f}")
    print(f"wrote {out / 'posterior.csv'}, {out / 'iterations.csv'}, {out / 'bands.csv'}, {out / 'summary.json'}")
    return 0 if res.status == "completed" else 1


def run_select(args) -> int:
    from .select import CANDIDATES, select_models

    obs = _observations(args)
    names = [c.strip() for c in (args.candidates or "").split(",") if c.strip()]
    unknown = [c for c in names if c not in CANDIDATES]
    if unknown:
        raise ParameterError(f"unknown candidate(s) {unknown}; known: {', '.join(CANDIDATES)}")
    over = parse_priors(args.prior)
    priors = {}
    for c in names:  # a --prior applies to every candidate that has that parameter
        mine = {k: v for k, v in over.items() if k in CANDIDATES[c]["params"]}
        if mine:
            priors[c] = mine
    prog = _StderrProgress()
    ex = _executor(args)
    sel = select_models(args.model, obs, dof=args.dof, candidates=names, sigma=args.sigma, method=args.method,
                        sampler=args.sampler, harmonics=args.harmonics, seed=args.seed, store=args.store,
                        executor=ex, progress=prog, priors=priors, **parse_settings(getattr(args, "setting", [])))
    prog.done()
    if ex is not None:
        ex.close()
    out = sel.save(args.out)
    print("rank  candidate  log evidence   quality %   in band   parameters")
    for e in sel.entries:
        lz = "n/a" if e["log_evidence"] is None else f"{e['log_evidence']:.3f}"
        ps = ", ".join(f"{n}={m:.5g} ({100 * c:.1f} %)" for n, m, c in zip(e["params"], e["mean"], e["cov"]))
        print(f"{e['rank_evidence']:4d}  {e['candidate']:9s} {lz:>12s}  {100 * (e['quality'] or float('nan')):9.2f}  "
              f"{e['fraction_in_band'] if e['fraction_in_band'] is not None else float('nan'):7.3f}   {ps}")
    print(f"by evidence: {', '.join(sel.by_evidence)}; by quality: {', '.join(sel.by_quality)}")
    print(f"wrote {out / 'ranking.csv'}, {out / 'ranking.json'}")
    return 0 if all(e["status"] == "completed" for e in sel.entries) else 1
