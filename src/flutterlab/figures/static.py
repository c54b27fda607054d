"""Static figures (PNG, matplotlib with the Agg canvas: no display, no browser) of an :class:`Output`.

:func:`render_png` draws the figure of any output kind at ``width_px`` pixels (1800 by default,
print resolution: 9 in at 200 dpi).  Conventions shared with :mod:`flutterlab.figures.web`:
stable LCOs solid, unstable dashed (the legend says so), special points labelled with their speed,
axes labelled with their unit.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse

from .data import Output

__all__ = ["render_png", "build_figure", "DPI"]

DPI = 200
STABLE, UNSTABLE, UNKNOWN = "#1f77b4", "#d62728", "#7f7f7f"
_SPECIAL = {"hopf": ("#2ca02c", "D"), "fold": ("#9467bd", "s"), "change": ("#ff7f0e", "^")}


def runs(flags):
    """``[(start, stop, flag)]``: maximal runs of equal stability flags (NaN: not computed); each run
    includes the first point of the next so that the drawn curve is continuous."""
    flags = np.asarray(flags, dtype=float)
    out, i, n = [], 0, len(flags)
    while i < n:
        j = i
        f = flags[i]
        while j + 1 < n and (flags[j + 1] == f or (np.isnan(f) and np.isnan(flags[j + 1]))):
            j += 1
        out.append((i, min(j + 2, n), f))
        i = j + 1
    return out


def unit_label(name: str, unit: str) -> str:
    """``name (unit)``; a long unit goes on a second line."""
    if not unit:
        return name
    return f"{name} ({unit})" if len(unit) <= 12 else f"{name}\n({unit})"


def _legend_handles(has_unknown=False, observations=False, specials=(), flags=None):
    """Legend entries; with ``flags`` (the stability flags drawn) only the line styles that occur."""
    f = None if flags is None else np.asarray(flags, dtype=float)
    h = []
    if f is None or np.any(f == 1):
        h.append(Line2D([], [], color=STABLE, lw=2, ls="-", label="stable LCO (solid)"))
    if f is None or np.any(f == 0):
        h.append(Line2D([], [], color=UNSTABLE, lw=2, ls="--", label="unstable LCO (dashed)"))
    if f is not None and np.any(np.isnan(f)):
        has_unknown = True
    if has_unknown:
        h.append(Line2D([], [], color=UNKNOWN, lw=1.5, ls=":", label="stability not computed (dotted)"))
    if observations:
        h += [Line2D([], [], color="k", marker="o", ls="", label="measured, stable (filled)"),
              Line2D([], [], color="k", marker="o", mfc="none", ls="", label="measured, unstable (open)")]
    for name in specials:
        c, m = _SPECIAL[name]
        h.append(Line2D([], [], color=c, marker=m, ls="", label={"hopf": "Hopf point", "fold": "fold",
                                                                 "change": "stability change"}[name]))
    return h


def _observations(ax, obs, x="V", y="amplitude"):
    if not obs:
        return
    st = np.asarray(obs["stable"], dtype=bool)
    ax.plot(np.asarray(obs[x])[st], np.asarray(obs[y])[st], "o", color="k", ms=6, zorder=5)
    ax.plot(np.asarray(obs[x])[~st], np.asarray(obs[y])[~st], "o", mfc="none", color="k", ms=6, zorder=5)


def _annotate(ax, x, y, text, color):
    ax.annotate(text, (x, y), xytext=(6, 6), textcoords="offset points", fontsize=7, color=color,
                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": color, "lw": 0.5, "alpha": 0.85})


def special_amp(sp, dof):
    return sp.get(f"amp_{dof}", sp.get(f"a1_{dof}", 0.0))


def _diagram(ax, d, diag):
    V, amp, st = d["V"], diag["amp"], d["stable"]
    unknown = False
    for a, b, f in runs(st):
        if np.isnan(f):
            unknown = True
            ax.plot(V[a:b], amp[a:b], ls=":", color=UNKNOWN, lw=1.5)
        else:
            ax.plot(V[a:b], amp[a:b], ls="-" if f else "--", color=STABLE if f else UNSTABLE, lw=2)
    specials = []
    dof = diag["dof"]
    for h in d["hopf"]:
        c, m = _SPECIAL["hopf"]
        ax.plot(h["V"], 0.0, m, color=c, ms=7, zorder=6)
        _annotate(ax, h["V"], 0.0, f"Hopf {h['V']:.3f} m/s", c)
        specials.append("hopf")
    for f in d["folds"]:
        c, m = _SPECIAL["fold"]
        y = special_amp(f, dof)
        ax.plot(f["V"], y, m, color=c, ms=7, zorder=6)
        _annotate(ax, f["V"], y, f"fold {f['V']:.3f} m/s", c)
        specials.append("fold")
    for s in d["stability_changes"]:
        if s.get("kind") == "fold":
            continue  # drawn as a fold
        c, m = _SPECIAL["change"]
        y = special_amp(s, dof)
        ax.plot(s["V"], y, m, color=c, ms=7, zorder=6)
        _annotate(ax, s["V"], y, f"{s.get('kind', 'change')} {s['V']:.3f} m/s", c)
        specials.append("change")
    _observations(ax, diag["observations"])
    ax.set_xlabel("wind speed V (m/s)")
    ax.set_ylabel(unit_label(f"{dof} amplitude, half peak-to-peak", diag["unit"]))
    ax.set_title(f"bifurcation diagram: {dof}", fontsize=9)
    ax.legend(handles=_legend_handles(unknown, diag["observations"] is not None, dict.fromkeys(specials), st),
              fontsize=6.5, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.grid(alpha=0.3)


def _continuation(fig, out: Output):
    d = out.data
    axes = fig.subplots(2, 2)
    diags = d["diagrams"]
    _diagram(axes[0, 0], d, diags[0])
    if len(diags) > 1:
        _diagram(axes[0, 1], d, diags[1])
    else:
        ax = axes[0, 1]
        for a, b, f in runs(d["stable"]):
            ax.plot(d["V"][a:b], d["omega"][a:b] / (2 * math.pi), ls="-" if f == 1 else (":" if np.isnan(f) else "--"),
                    color=STABLE if f == 1 else (UNKNOWN if np.isnan(f) else UNSTABLE), lw=2)
        ax.set_xlabel("wind speed V (m/s)")
        ax.set_ylabel("LCO frequency (Hz)")
        ax.set_title("frequency", fontsize=9)
        ax.legend(handles=_legend_handles(flags=d["stable"]), fontsize=7)
        ax.grid(alpha=0.3)
    ax = axes[1, 0]
    mu = d["multipliers"]
    ok = np.isfinite(mu)
    if ok.any():
        Vs = np.repeat(d["V"][:, None], mu.shape[1], axis=1)
        sc = ax.scatter(mu.real[ok], mu.imag[ok], c=Vs[ok], s=6, cmap="viridis")
        fig.colorbar(sc, ax=ax, label="wind speed V (m/s)")
        th = np.linspace(0, 2 * math.pi, 361)
        ax.plot(np.cos(th), np.sin(th), "k--", lw=0.8, label="unit circle |mu| = 1")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7, loc="upper left")
    else:
        ax.text(0.5, 0.5, "no multipliers (stability 'none')", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("Re mu (1)")
    ax.set_ylabel("Im mu (1)")
    ax.set_title("Floquet multipliers (trivial one left out)", fontsize=9)
    ax.grid(alpha=0.3)
    ax = axes[1, 1]
    if not np.isfinite(d["mu_max"]).any():
        ax.text(0.5, 0.5, "stability not computed", ha="center", va="center", transform=ax.transAxes)
    for a, b, f in runs(d["stable"]):
        ax.plot(d["V"][a:b], d["mu_max"][a:b], ls="-" if f == 1 else (":" if np.isnan(f) else "--"),
                color=STABLE if f == 1 else (UNKNOWN if np.isnan(f) else UNSTABLE), lw=2)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel("wind speed V (m/s)")
    ax.set_ylabel("largest |mu| (1)")
    ax.set_title("largest non-trivial multiplier modulus (> 1: unstable)", fontsize=9)
    if np.isfinite(d["mu_max"]).any():
        ax.legend(handles=_legend_handles(flags=d["stable"]), fontsize=7)
    ax.grid(alpha=0.3)


def _convergence(fig, out: Output):
    d = out.data
    axes = fig.subplots(1, 3)
    H = d["H"]
    ax = axes[0]
    if d["fold_V"] is not None:
        ax.plot(H, d["fold_V"], "o-")
    ax.set_xlabel("harmonic order H (1)")
    ax.set_ylabel("first fold speed (m/s)")
    ax.set_title("fold speed", fontsize=9)
    ax.grid(alpha=0.3)
    ax = axes[1]
    if d["fold_dV"] is not None:
        dv = np.abs(d["fold_dV"])
        keep = dv > 0
        ax.semilogy(H[keep], dv[keep], "o-")
    ax.set_xlabel("harmonic order H (1)")
    ax.set_ylabel("|fold speed - fold speed at largest H| (m/s)")
    ax.set_title("convergence of the fold speed", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax = axes[2]
    for k, v in d["amplitudes"].items():
        ax.plot(H, v, "o-", label=k)
    ax.set_xlabel("harmonic order H (1)")
    ax.set_ylabel(unit_label(f"amplitude of {d['dof']}", d["unit"]))
    ax.set_title("LCO amplitudes at the given speeds", fontsize=9)
    if d["amplitudes"]:
        ax.legend(fontsize=6)
    else:
        ax.text(0.5, 0.5, "no --speeds given", ha="center", va="center", transform=ax.transAxes)
    ax.grid(alpha=0.3)


def _time_history(fig, out: Output):
    d = out.data
    dofs = d["dofs"] or list(d["x"])
    axes = np.atleast_1d(fig.subplots(len(dofs), 1, sharex=True))
    for ax, dof in zip(axes, dofs):
        ax.plot(d["t"], d["x"][dof], lw=0.8)
        ax.set_ylabel(unit_label(dof, d["units"].get(dof, "")))
        ax.grid(alpha=0.3)
    axes[0].set_title("displacements", fontsize=9)
    axes[-1].set_xlabel("time t (s)")


def _pseudo(fig, out: Output):
    d = out.data
    ax = fig.subplots(1, 1)
    st = d["stable"]
    ax.plot(d["V"][st], d["amplitude"][st], "o", color=STABLE, ms=7, label="stable (noisy)")
    ax.plot(d["V"][~st], d["amplitude"][~st], "o", mfc="none", color=UNSTABLE, ms=7, label="unstable (noisy)")
    if d["V_true"].size == d["V"].size:
        ax.plot(d["V_true"], d["amplitude_true"], "x", color="k", ms=6, label="noise-free point")
        for a, b, c, e in zip(d["V"], d["amplitude"], d["V_true"], d["amplitude_true"]):
            ax.plot([a, c], [b, e], color="0.6", lw=0.6)
    ax.set_xlabel("wind speed V (m/s)")
    ax.set_ylabel(unit_label(f"amplitude of {d['dof']}", d["unit"]))
    noise = d.get("noise")
    ax.set_title("pseudo observations" + (f", {100 * noise:g} % noise" if noise is not None else ""), fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)


def _weighted_hist(ax, x, w, truth=None):
    ax.hist(x, bins=40, weights=w, density=True, color=STABLE, alpha=0.6)
    if truth is not None:
        ax.axvline(truth, color="k", ls="--", lw=1.2)


def _bands(ax, axp, d):
    b = d["bands"]
    unit = d["unit"]
    if "amplitude" in b and b["amplitude"].size:
        a = b["amplitude"]
        ax.fill_betweenx(a, b["polymorphic_lo"], b["polymorphic_hi"], color="#aec7e8", alpha=0.6,
                         label="polymorphic (p-box) 95 % band")
        ax.fill_betweenx(a, b["aleatory_lo"], b["aleatory_hi"], color="#1f77b4", alpha=0.5, label="aleatory 95 % band")
        ax.plot(b["mean"], a, color="k", lw=1.5, label="mean")
        axp.plot(b["stability_probability"], a, color="k", lw=1.5)
        axp.set_ylabel(unit_label(f"amplitude of {d['dof']}", unit))
    elif "s" in b and b["s"].size:
        for i in range(b["s"].size):
            for kind, col, al in (("polymorphic", "#aec7e8", 0.25), ("aleatory", "#1f77b4", 0.35)):
                lo_v, hi_v = b[f"V_{kind}_lo"][i], b[f"V_{kind}_hi"][i]
                lo_a, hi_a = b[f"amp_{kind}_lo"][i], b[f"amp_{kind}_hi"][i]
                if np.all(np.isfinite([lo_v, hi_v, lo_a, hi_a])):
                    ax.add_patch(Ellipse((0.5 * (lo_v + hi_v), 0.5 * (lo_a + hi_a)), hi_v - lo_v, hi_a - lo_a,
                                         color=col, alpha=al, lw=0))
        ax.plot(b["V_mean"], b["amp_mean"], color="k", lw=1.5, label="mean")
        ax.plot([], [], color="#aec7e8", lw=6, label="polymorphic (p-box) 95 % ellipses")
        ax.plot([], [], color="#1f77b4", lw=6, label="aleatory 95 % ellipses")
        axp.plot(b["stability_probability"], b["s"], color="k", lw=1.5)
        axp.set_ylabel("normalised arclength s (1)")
    else:
        ax.text(0.5, 0.5, "no bands (identification did not finish an iteration)", ha="center", va="center",
                transform=ax.transAxes)
    _observations(ax, d["observations"])
    if d["observations"] is not None:
        ax.plot([], [], "o", color="k", label="observed, stable (filled)")
        ax.plot([], [], "o", mfc="none", color="k", label="observed, unstable (open)")
    ax.set_xlabel("wind speed V (m/s)")
    ax.set_ylabel(unit_label(f"amplitude of {d['dof']}", unit))
    ax.set_title("probabilistic bifurcation diagram", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    axp.set_xlim(-0.02, 1.02)
    axp.set_xlabel("P(stable) (1)")
    axp.set_title("probability of a stable LCO", fontsize=9)
    axp.grid(alpha=0.3)


def _pairs(sub, d):
    names, x, w = d["names"], d["samples"], d["weights"]
    k = len(names)
    if k == 0 or x.shape[0] == 0:
        ax = sub.subplots(1, 1)
        ax.text(0.5, 0.5, "no posterior samples", ha="center", va="center", transform=ax.transAxes)
        return
    w = np.full(x.shape[0], 1.0 / x.shape[0]) if w is None or not np.all(np.isfinite(w)) else w / w.sum()
    rng = np.random.default_rng(0)  # a fixed thinning: the same picture every time
    idx = rng.choice(x.shape[0], size=min(2000, x.shape[0]), replace=True, p=w)
    axes = np.atleast_2d(sub.subplots(k, k, squeeze=False))
    truth = d["truth"]
    units = d["param_units"]
    for i in range(k):
        for j in range(k):
            ax = axes[i, j]
            if i == j:
                _weighted_hist(ax, x[:, i], w, truth.get(names[i]))
            elif i > j:
                ax.plot(x[idx, j], x[idx, i], ".", ms=2, color=STABLE, alpha=0.3)
                if names[j] in truth and names[i] in truth:
                    ax.plot(truth[names[j]], truth[names[i]], "*", color="k", ms=12, mfc="#ffdd00", label="truth")
            else:
                ax.axis("off")
                continue
            if i == k - 1:
                ax.set_xlabel(unit_label(names[j], units.get(names[j], "")), fontsize=8)
            if j == 0 and i > 0:
                ax.set_ylabel(unit_label(names[i], units.get(names[i], "")), fontsize=8)
            if i == j:
                ax.set_ylabel("density", fontsize=8) if j == 0 else None
            ax.tick_params(labelsize=7)
    title = "posterior (weighted draws)" + (": truth dashed / star" if truth else ": truth unknown")
    sub.suptitle(title, fontsize=9)


ITERATION_COLUMNS = ("iteration", "runs_new", "n_train", "accuracy", "surrogate_std", "sigma_p", "log_evidence",
                     "fraction_in_band")


def iteration_rows(d):
    """(header, rows) of the iteration table: the columns of thesis Table 5.2 and each parameter's mean +- std."""
    it = d["iterations"]
    if not it or "iteration" not in it:
        return [], []
    header = [c for c in ITERATION_COLUMNS if c in it] + [f"{n} mean +- std" for n in d["names"]]
    rows = []
    for r in range(len(it["iteration"])):
        row = []
        for c in ITERATION_COLUMNS:
            if c not in it:
                continue
            v = it[c][r]
            row.append(_fmt(v, integer=c in ("iteration", "runs_new", "n_train")))
        for n in d["names"]:
            m, s = it.get(f"{n}_mean"), it.get(f"{n}_std")
            row.append("" if m is None else f"{m[r]:.5g} +- {s[r]:.3g}")
        rows.append(row)
    return header, rows


def _fmt(v, integer=False):
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(f):
        return ""
    return f"{int(round(f))}" if integer else f"{f:.4g}"


def _identification(fig, out: Output):
    d = out.data
    header, rows = iteration_rows(d)
    top, bottom = fig.subfigures(2, 1, height_ratios=[2.6, 0.3 + 0.12 * max(1, len(rows))])
    left, right = top.subfigures(1, 2, width_ratios=[1.5, 1.0])
    ax, axp = left.subplots(1, 2, width_ratios=[3, 1])
    _bands(ax, axp, d)
    _pairs(right, d)
    axt = bottom.subplots(1, 1)
    axt.axis("off")
    if rows:
        tab = axt.table(cellText=rows, colLabels=header, loc="upper center", cellLoc="center")
        tab.auto_set_font_size(False)
        tab.set_fontsize(7)
        tab.scale(1.0, 1.3)
    axt.set_title("iterations (accuracy: fraction; surrogate std, sigma_p: m/s)", fontsize=9)


def _boundary(fig, out: Output):
    d = out.data
    ax = fig.subplots(1, 1)
    cols, param = d["columns"], d["param"]
    x, y = cols.get(param), cols.get("V")
    if x is not None and y is not None:
        ax.plot(x, y, "-", color=STABLE, lw=2, label=f"{d['kind']} curve")
    for sp in d["special_points"]:
        if param in sp and "V" in sp:
            ax.plot(sp[param], sp["V"], "D", color="#ff7f0e", ms=7)
            _annotate(ax, sp[param], sp["V"], f"{sp.get('kind', '')} {param} = {sp[param]:.4g}, V = {sp['V']:.3f} m/s",
                      "#ff7f0e")
    if d["special_points"]:
        ax.plot([], [], "D", color="#ff7f0e", label="special point (Bautin, cusp ...)")
    ax.set_xlabel(unit_label(param, d["param_unit"]))
    ax.set_ylabel("wind speed V (m/s)")
    ax.set_title(f"two-parameter {d['kind']} curve", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)


def _flutter(fig, out: Output):
    d = out.data
    axes = fig.subplots(1, 2)
    for k, m in enumerate(d["modes"], start=1):
        axes[0].plot(d["V"], m["damping_ratio"], lw=1.5, label=f"mode {k}")
        axes[1].plot(d["V"], m["frequency_hz"], lw=1.5, label=f"mode {k}")
    axes[0].axhline(0.0, color="k", lw=0.8, ls="--")
    for c in d["flutter"]:
        kind = "flutter onset" if c.get("direction", 1) > 0 else "restabilisation"
        for ax, y in ((axes[0], 0.0), (axes[1], c.get("frequency_hz", c.get("omega", 0.0) / (2 * math.pi)))):
            ax.plot(c["V"], y, "D", color="#2ca02c", ms=7, zorder=6)
            _annotate(ax, c["V"], y, f"{kind} {c['V']:.3f} m/s", "#2ca02c")
    for c in d["divergence"]:
        axes[0].plot(c["V"], 0.0, "s", color="#9467bd", ms=7, zorder=6)
        _annotate(axes[0], c["V"], 0.0, f"divergence {c['V']:.3f} m/s", "#9467bd")
    axes[0].set_ylabel("damping ratio zeta (1; negative: unstable)")
    axes[1].set_ylabel("damped frequency (Hz)")
    axes[0].set_title("V-g: damping ratio of each mode", fontsize=9)
    axes[1].set_title("V-f: frequency of each mode", fontsize=9)
    for ax in axes:
        ax.set_xlabel("wind speed V (m/s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)


def _selection(fig, out: Output):
    d = out.data
    cols = d["columns"]
    names = [str(c) for c in cols.get("candidate", [])]
    axes = fig.subplots(1, 2)
    x = np.arange(len(names))
    lz = np.asarray(cols.get("log_evidence", np.full(len(names), np.nan)), dtype=float)
    err = np.asarray(cols.get("log_evidence_error", np.zeros(len(names))), dtype=float)
    axes[0].bar(x, lz, yerr=np.nan_to_num(err), color=STABLE)
    axes[0].set_ylabel("log evidence ln Z (1)")
    axes[0].set_title("evidence (higher is better)", fontsize=9)
    q = 100 * np.asarray(cols.get("quality", np.full(len(names), np.nan)), dtype=float)
    axes[1].bar(x, q, color="#ff7f0e")
    axes[1].set_ylabel("quality (%; lower is better)")
    axes[1].set_title("quality of the identification", fontsize=9)
    for ax in axes:
        ax.set_xticks(x, names)
        ax.set_xlabel("candidate nonlinear form")
        ax.grid(alpha=0.3, axis="y")


def stat_text(summ, key):
    st = summ.get(key) or {}
    if not isinstance(st, dict) or "mean" not in st:
        return ""
    ci = st.get("ci95") or [math.nan, math.nan]
    return f"mean {st['mean']:.3f} m/s, 95 % [{ci[0]:.3f}, {ci[1]:.3f}]"


def _onset(fig, out: Output):
    d = out.data
    cols, summ = d["columns"], d["summary"]
    ax = fig.subplots(1, 1)
    V = cols.get("V")
    if V is not None and "cdf_onset_lower" in cols and "cdf_onset_upper" in cols:
        ax.fill_between(V, cols["cdf_onset_lower"], cols["cdf_onset_upper"], color="#aec7e8", alpha=0.7,
                        label="LCO onset: p-box of the CDF")
    if V is not None and "cdf_onset" in cols:
        ax.plot(V, cols["cdf_onset"], color=STABLE, lw=2, label=f"LCO onset speed CDF ({stat_text(summ, 'onset_speed')})")
    if V is not None and "cdf_flutter" in cols:
        ax.plot(V, cols["cdf_flutter"], color=UNSTABLE, lw=2, ls="--",
                label=f"flutter speed CDF ({stat_text(summ, 'flutter_speed')})")
    p_sub = summ.get("p_subcritical")
    ax.set_title("onset speeds" + (f"; P(subcritical) = {p_sub:.3f}" if isinstance(p_sub, (int, float)) else ""),
                 fontsize=9)
    ax.set_xlabel("wind speed V (m/s)")
    ax.set_ylabel("cumulative probability (1)")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)


_DRAW = {"onset": (_onset, 0.5), "flutter": (_flutter, 0.42), "selection": (_selection, 0.42), "continuation": (_continuation, 0.62), "convergence": (_convergence, 0.36), "time_history": (None, 0.0),
         "pseudo": (_pseudo, 0.6), "identification": (_identification, 0.78), "boundary": (_boundary, 0.6)}


def build_figure(out: Output, width_px: int = 1800) -> Figure:
    """The matplotlib :class:`~matplotlib.figure.Figure` of ``out`` (not yet saved)."""
    width_in = width_px / DPI
    if out.kind == "time_history":
        n = max(1, len(out.data["dofs"] or out.data["x"]))
        height_in = min(2.0 + 1.6 * n, 16)
        draw = _time_history
    else:
        draw, ratio = _DRAW[out.kind]
        height_in = width_in * ratio
        if out.kind == "identification":
            n_rows = len(iteration_rows(out.data)[1])
            height_in = width_in * (0.58 + 0.03 * max(1, n_rows))
    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    draw(fig, out)
    fig.suptitle(out.title, fontsize=10)
    return fig


def render_png(out: Output, path=None, width_px: int = 1800) -> Path:
    """Draw ``out`` and write the PNG (default ``out.stem.png``) at ``width_px`` pixels wide."""
    path = Path(path) if path is not None else out.stem.with_suffix(".png")
    fig = build_figure(out, width_px)
    fig.savefig(path, dpi=DPI)
    return path
