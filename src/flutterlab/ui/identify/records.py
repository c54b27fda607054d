"""Pure data of identification records for the viewers: plot columns, tables, ``records.json``, findings.

Nothing here draws or holds state: every function maps :class:`flutterlab.identify.IterationRecord`
lists (or a result summary) to columns, a DataFrame, JSON or Markdown.
"""

from __future__ import annotations

import json
import math

import numpy as np

from .. import _escape as _esc

__all__ = ["iteration_columns", "arclength_columns", "records_json", "findings_markdown", "records_table"]


def iteration_columns(records, index: int) -> dict:
    """Summary columns over iterations (for the convergence plot); ``current`` marks ``index``."""
    it = [int(r.index) for r in records]
    return {
        "iteration": it,
        "sigma_p": [float(r.sigma_p) for r in records],
        "surrogate_std": [float(r.surrogate_std) for r in records],
        "accuracy": [float(1.0 - r.rrms) for r in records],
        "current": [k == index for k in range(len(records))],
    }


def _finite_runs(mask):
    """``(start, stop)`` of the runs of True in ``mask``."""
    runs, start = [], None
    for k, ok in enumerate(list(mask) + [False]):
        if ok and start is None:
            start = k
        elif not ok and start is not None:
            runs.append((start, k))
            start = None
    return runs


def _ellipse_outlines(s, V, A, hV, hA, p, n: int = 48):
    """Outlines of the ellipses with centres (V, A) and semi-axes (hV, hA) (finite ones only), by
    :meth:`flutterlab.surrogate.Ellipse.polygon`; columns for a Bokeh ``patches`` glyph."""
    from ...surrogate import Ellipse

    out = {"xs": [], "ys": [], "s": [], "V": [], "amp": [], "V_half": [], "amp_half": [], "p_stable": []}
    for j in range(len(s)):
        vals = (V[j], A[j], hV[j], hA[j])
        if not all(math.isfinite(float(x)) for x in vals):
            continue
        e = Ellipse(float(s[j]), float(V[j]), float(A[j]), max(float(hV[j]), 0.0), max(float(hA[j]), 0.0),
                    float("nan"), float(p[j]))
        x, y = e.polygon(1.0, n)
        out["xs"].append(x.tolist())
        out["ys"].append(y.tolist())
        for key, v in (("s", e.s), ("V", e.V), ("amp", e.amp), ("V_half", e.V_std), ("amp_half", e.amp_std),
                       ("p_stable", e.p_stable)):
            out[key].append(float(v) if math.isfinite(v) else float("nan"))
    return out


def arclength_columns(bands: dict) -> dict:
    """Plot columns of the bands of an arclength record (keys ``ARCLENGTH_BAND_KEYS``).

    ``mean_stable`` / ``mean_unstable``: ``{"xs", "ys"}`` pieces of the mean curve (V, amplitude)
    where P(stable) >= 0.5 / < 0.5 (pieces of one stability share their end points; the curve is cut
    where a value is not finite, so no line joins separate pieces); ``ellipses``: the polymorphic
    envelope ellipses (outlines ``xs, ys`` and ``s, V, amp, V_half, amp_half, p_stable`` per ellipse);
    ``aleatory``: the ellipses of the aleatory percentile boxes; ``stability``: ``{"x": s, "p"}``.
    """
    from ..plots import segments

    g = {k: np.asarray(bands[k], dtype=float) for k in bands}
    s, V, A, P = g["s"], g["V_mean"], g["amp_mean"], g["stability_probability"]
    ok = np.isfinite(V) & np.isfinite(A)
    mean = {"stable": {"xs": [], "ys": []}, "unstable": {"xs": [], "ys": []}}
    for a, b in _finite_runs(ok):
        word = ["stable" if (math.isfinite(x) and x >= 0.5) else "unstable" for x in P[a:b]]
        seg = segments(V[a:b], A[a:b], word)
        for k in mean:
            mean[k]["xs"] += seg[k]["xs"]
            mean[k]["ys"] += seg[k]["ys"]
    ell = _ellipse_outlines(s, g["ellipse_V"], g["ellipse_amp"], g["ellipse_V_half"], g["ellipse_amp_half"], P)
    al = _ellipse_outlines(s, 0.5 * (g["V_aleatory_lo"] + g["V_aleatory_hi"]),
                           0.5 * (g["amp_aleatory_lo"] + g["amp_aleatory_hi"]),
                           0.5 * (g["V_aleatory_hi"] - g["V_aleatory_lo"]),
                           0.5 * (g["amp_aleatory_hi"] - g["amp_aleatory_lo"]), P)
    return {"mean_stable": mean["stable"], "mean_unstable": mean["unstable"], "ellipses": ell,
            "aleatory": {"xs": al["xs"], "ys": al["ys"]},
            "stability": {"x": s.tolist(), "p": [float(x) if math.isfinite(x) else float("nan") for x in P]}}


def records_json(records, observations=None) -> str:
    """``records.json`` of :meth:`flutterlab.identify.IdentificationResult.save` (``full=True``) for
    ``records`` (and their observations): what :meth:`IdentifyViewer.load_records` opens."""
    obs = observations
    if obs is None and records:
        obs = getattr(records[0], "observations", None)
    od = None
    if obs is not None:
        od = obs.to_dict()
        try:  # the pseudo data's truth and settings (JSON-able); Observations.from_dict ignores the key
            od["meta"] = json.loads(json.dumps(obs.meta or {}))
        except (TypeError, ValueError):
            pass
    return json.dumps({"records": [r.to_dict() for r in records], "observations": od})


def findings_markdown(summary: dict) -> str:
    """Markdown of what a reader must know about a result: status, symmetries, modes, warnings (escaped)."""
    e = _esc.markdown_text
    lines = []
    if summary.get("status") == "not converged":
        if summary.get("converged") is False:
            lines.append("**Not converged**: the intervals are widened for the surrogate's error; raise the budget.")
        else:
            lines.append("**Not converged**: see the warnings below; raise the budget.")
    for sym in summary.get("symmetries", []):
        mp = ", ".join(f"{e(k)} &rarr; {e(v)}" for k, v in sym["map"].items())
        lines.append(f"**Exact symmetry** {mp}: {e(sym['reason'])}")
    for note in summary.get("symmetry_notes", []):
        lines.append(f"Symmetry: {e(note)}")
    for n, p in summary.get("parameters", {}).items():
        if not p.get("sign_identifiable", True):
            lines.append(f"{e(p.get('quantity', n))} = {p['mean']:.5g} &plusmn; {p['std']:.3g}, 95 % "
                         f"[{p['ci95'][0]:.5g}, {p['ci95'][1]:.5g}]; sign not identifiable "
                         f"(P({e(n)} &lt; 0) = {p['p_negative']:.2f})")
    modes = summary.get("modes", [])
    if len(modes) > 1:
        lines.append(f"**{len(modes)} modes**:")
        for i, m in enumerate(modes, 1):
            ps = ", ".join(f"{e(n)} {m['mean'][n]:.5g} &plusmn; {m['std'][n]:.3g}" for n in m["mean"])
            mir = f" (mirror image of mode {m['mirror_image_of']})" if "mirror_image_of" in m else ""
            lines.append(f"- mode {i}: mass {m['mass']:.2f}: {ps}{mir}")
    for w_ in summary.get("warnings", []):
        if not w_.startswith("NOT CONVERGED") and "not identifiable" not in w_ and "separated modes" not in w_:
            lines.append(e(w_))
    return "\n\n".join(lines)


def records_table(records):
    """A pandas DataFrame of all iterations with the columns of thesis Table 5.2."""
    import pandas as pd

    rows = []
    for r in records:
        n_new = int(np.asarray(r.is_new, dtype=bool).sum())
        n_val = int(np.asarray(r.theta_validation).reshape(-1, max(len(r.names), 1)).shape[0])
        row = {"iteration": int(r.index), "training": n_new + int(r.runs_held), "new": n_new, "held": int(r.runs_held),
               "validation": n_val, "computed": int(r.runs_made), "from store": int(r.runs_reused),
               "accuracy %": round(100 * (1 - r.rrms), 2),
               "f^ std (m/s)": round(float(r.surrogate_std), 4), "sigma_p^n (m/s)": round(float(r.sigma_p), 4)}
        for j, nm in enumerate(r.names):
            row[f"{nm} mean"] = float(r.mean[j])
            row[f"{nm} std"] = float(r.std[j])
            row[f"{nm} COV %"] = round(100 * float(r.cov[j]), 2)
        row["log evidence"] = None if r.log_evidence is None else round(float(r.log_evidence), 3)
        row["in band %"] = round(100 * float(r.fraction_in_band), 1)
        row["wall s"] = round(float(r.wall_time_s), 2)
        rows.append(row)
    return pd.DataFrame(rows)
