"""Sphinx extension: the validation page's figures and tables, drawn from bench/results/*.json.

When the build starts (``builder-inited``) this writes ``docs/_generated/*.png`` (matplotlib, Agg)
and ``docs/_generated/*.md`` (Markdown tables) from the committed benchmark results, so the page
always shows the figures the benchmarks last measured.  ``validation.md`` includes them.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1]
RESULTS = DOCS.parent / "bench" / "results"
OUT = DOCS / "_generated"


def _load(name):
    path = RESULTS / name
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else None


def _fmt(x, nd=4):
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int,)):
        return str(x)
    if isinstance(x, float):
        if x != 0 and (abs(x) < 1e-3 or abs(x) >= 1e5):
            return f"{x:.{nd - 1}e}"
        return f"{x:.{nd}g}"
    return str(x)


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _write(name, text):
    (OUT / name).write_text(text, encoding="utf-8")


def _fig():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ------------------------------------------------------------------ pieces
def tr9_harmonic_convergence(tr9):
    """Fold speed and amplitude / multiplier errors against the time domain, against H (TR9)."""
    plt = _fig()
    hc = tr9["harmonic_convergence"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    rows = []
    for branch, data in hc.items():
        H = [r["H"] for r in data["rows"]]
        fold = [r.get("fold_V") for r in data["rows"]]
        speeds = sorted(data["reference"], key=float)
        amp_err = [max(r["at"][s]["amp_err_pct_max_dof"] for s in speeds if s in r["at"]) for r in data["rows"]]
        mu_err_h = [max(r["at"][s].get("mu_max_relerr_hill", math.nan) for s in speeds if s in r["at"]) for r in data["rows"]]
        mu_err_k = [max(r["at"][s].get("mu_max_relerr_koopman", math.nan) for s in speeds if s in r["at"]) for r in data["rows"]]
        axes[0].plot(H, fold, "o-", label=f"{branch} branch")
        axes[1].semilogy(H, amp_err, "o-", label=f"{branch}")
        axes[2].semilogy(H, mu_err_h, "o-", label=f"{branch}, Hill")
        axes[2].semilogy(H, mu_err_k, "s--", label=f"{branch}, Koopman-Hill")
        for r, a, mh, mk in zip(data["rows"], amp_err, mu_err_h, mu_err_k):
            rows.append((branch, r["H"], r.get("fold_V"), a, mh, mk))
    axes[0].set(xlabel="harmonics H", ylabel="fold speed (m/s)", title="TR9 fold speed against H")
    axes[1].set(xlabel="harmonics H", ylabel="max amplitude error (%)", title="LCO amplitude vs time domain")
    axes[2].set(xlabel="harmonics H", ylabel="relative error of |mu_max|", title="Floquet multiplier vs time domain")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "tr9_harmonic_convergence.png", dpi=100)
    plt.close(fig)
    refs = ", ".join(f"{b}: {', '.join(sorted(d['reference'], key=float))} m/s" for b, d in hc.items())
    _write("tr9_harmonic_convergence.md",
           f"Reference LCOs by time integration at {refs}; worst DoF and worst speed per row.\n\n"
           + _table(["branch", "H", "fold V (m/s)", "amplitude error (%)", "mu_max rel. error, Hill",
                     "mu_max rel. error, Koopman-Hill"], rows))


def tr9_neimark_sacker(tr9):
    ns = tr9.get("whirl_neimark_sacker")
    if not ns:
        return
    _write("tr9_ns.md", _table(["method", "Neimark-Sacker speed (m/s)", "difference from time domain (m/s)"], [
        ("time domain (reference)", ns["time_domain_V"], 0.0),
        ("Hill, H = 8", ns["hill_H8_V"], ns["hill_H8_V"] - ns["time_domain_V"]),
        ("Koopman-Hill, H = 8", ns["koopman_H8_V"], ns["koopman_H8_V"] - ns["time_domain_V"]),
    ]))


def continuation_timings(cont, tr9):
    rows = [("rig-cfg1-lee, H = 8", cont["points"], cont["wall_continuation_only_s"], cont["wall_hill_s"],
             cont["wall_koopman_s"], cont["wall_time_domain_s"], cont["ratio_time_domain_over_hill"])]
    if tr9:
        for b in ("beta0", "whirl"):
            p = tr9["performance_H8"][b]
            rows.append((f"tr9 {b}, H = 8", p["hill"]["points"], p["none"]["wall_s"], p["hill"]["wall_s"],
                         p["koopman"]["wall_s"], p["time"]["wall_s"], p["ratio_time_stability_over_hill"]))
    _write("continuation_timings.md", _table(
        ["diagram", "points", "no stability (s)", "Hill (s)", "Koopman-Hill (s)", "time domain (s)",
         "time domain / Hill"], rows))


def sampler_evidence(inf):
    plt = _fig()
    problems = inf["problems"]
    rows = []
    names = list(problems)
    configs = [c for c in next(iter(problems.values()))["configs"]]
    fig, ax = plt.subplots(figsize=(11, 4))
    width = 0.8 / len(names)
    for j, prob in enumerate(names):
        vals = []
        for c in configs:
            r = problems[prob]["configs"].get(c, {})
            err = r.get("log_evidence_max_abs_error")
            vals.append(err if err is not None else math.nan)
            rows.append((prob, c, r.get("log_evidence_bias"), r.get("log_evidence_spread"), err,
                         r.get("mean_error_sd_rms"), r.get("evaluations_mean")))
        ax.bar([i + j * width for i in range(len(configs))], vals, width, label=prob)
    ax.set_yscale("log")
    ax.set_xticks([i + 0.4 - width / 2 for i in range(len(configs))])
    ax.set_xticklabels(configs, rotation=25, ha="right", fontsize=8)
    ax.set_ylabel("max |log Z error| over seeds")
    ax.set_title(f"Evidence error against the exact value ({inf['meta']['seeds']} seeds per configuration)")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "sampler_evidence.png", dpi=100)
    plt.close(fig)
    exact = "; ".join(f"{p}: {problems[p]['exact_log_evidence']:.6g} ({problems[p]['how']})" for p in names)
    _write("sampler_evidence.md", f"Exact log evidences: {exact}.\n\n" + _table(
        ["problem", "sampler", "log Z bias", "log Z spread (std)", "max abs log Z error",
         "posterior mean error (rms, in sd)", "likelihood evaluations"], rows))


def identification(ident, tr9id):
    rows = []
    if ident:
        for r in ident.get("results", []):
            for name, p in r["parameters"].items():
                rows.append((f"rig cfg {r['config']}", r["method"].upper(), name, p["mean"], p["std"],
                             f"[{_fmt(p['ci95'][0])}, {_fmt(p['ci95'][1])}]", r["hbm_runs"], r["wall_time_s"]))
    _write("identification.md", _table(["data", "method", "parameter", "mean", "std", "95 % interval",
                                        "HBM runs", "wall time (s)"], rows))
    rows = []
    for label, d in tr9id:
        if not d:
            continue
        for r in d.get("results", []):
            for name, p in r.get("parameters", {}).items():
                th = r.get("thesis", {}).get(name, {})
                rows.append((f"TR9 dataset {r['dataset']} ({label})", r["method"].upper(), name, r["truth"].get(name),
                             p["mean"], p["std"], f"[{_fmt(p['ci95'][0])}, {_fmt(p['ci95'][1])}]",
                             p.get("ci95_contains_truth"), th.get("mean"), r.get("hbm_runs")))
    _write("identification_tr9.md", _table(["data", "method", "parameter", "truth", "mean", "std", "95 % interval",
                                            "interval holds the truth", "thesis mean", "HBM runs"], rows))


def generate(app=None):
    OUT.mkdir(exist_ok=True)
    cont, tr9, inf = _load("continuation.json"), _load("tr9.json"), _load("inference.json")
    ident = _load("identify.json")
    tr9id = [("H = 5", _load("tr9_identify.json")), ("H = 8 runs on H = 12 data", _load("tr9_identify_pidb_h8.json"))]
    if tr9:
        tr9_harmonic_convergence(tr9)
        tr9_neimark_sacker(tr9)
    if cont:
        continuation_timings(cont, tr9)
    if inf:
        sampler_evidence(inf)
    identification(ident, tr9id)


def setup(app):
    app.connect("builder-inited", generate)
    return {"version": "1", "parallel_read_safe": True}
