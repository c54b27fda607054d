"""flutterlab plot / --plot: every command's output gives a PNG of print size and a standalone HTML.

Checks: the PNG's IHDR width is the requested one (>= 1600 px) and its height positive; the HTML is
self-contained (Bokeh inline, no CDN or other remote script) and holds the axis labels (with their
units) and the legend words of the figure (stable solid / unstable dashed, special points).
"""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from flutterlab.cli import main

pytest.importorskip("matplotlib")
pytest.importorskip("bokeh")


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


def check_html(path: Path, labels):
    text = path.read_text(encoding="utf-8")
    tags = re.findall(r"<(?:script|link)\b[^>]*>", text)
    assert tags and not any("src=" in t or "href=" in t for t in tags), "the HTML must work offline (inline Bokeh)"
    assert "Bokeh" in text and len(text) > 100_000  # the BokehJS library itself is inside
    for lab in labels:
        assert lab in text, f"{lab!r} missing from {path.name}"


def check_png(path: Path, width=1800):
    w, h = png_size(path)
    assert w == width and w >= 1600 and 300 < h < 4000


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("plots")
    assert main(["continue", "rig-cfg1-lee", "-H", "3", "--v-max", "19", "--max-points", "60",
                 "--out", str(d / "b1"), "--plot"]) == 0
    assert main(["convergence", "rig-cfg1-lee", "--harmonics", "1,3", "--speeds", "16", "--v-max", "18.5",
                 "--out", str(d / "conv"), "--plot"]) == 0
    assert main(["simulate", "rig-cfg1-lee", "--speed", "16", "--t-end", "4", "--dt", "0.01",
                 "--out", str(d / "th.csv"), "--plot"]) == 0
    assert main(["pseudo", "rig-cfg1-lee", "--k", "6", "--harmonics", "3", "--out", str(d / "ps.csv"),
                 "--plot"]) == 0
    assert main(["identify", "rig-cfg1-lee", "--data", str(d / "ps.csv"), "--dof", "h", "--params", "Ka3",
                 "--prior", "Ka3=2000:8000", "--method", "sdb", "--harmonics", "3", "--scheduler", "serial",
                 "--setting", "n_increment=6,n_validation=4,min_train=6,max_train=12,n_samples=200,n_band_samples=100",
                 "--out", str(d / "id"), "--plot"]) in (0, 1)
    assert main(["continue", "rig-cfg1-lee", "-H", "2", "--stability", "none", "--v-max", "18.5", "--max-points", "30",
                 "--out", str(d / "b0")]) == 0
    # an arclength identification (TR9-like bands along the normalised arclength), written by hand
    a = d / "arc"
    a.mkdir()
    rng = np.random.default_rng(0)
    x = rng.normal([-30.0, 600.0], [2.0, 30.0], size=(300, 2))
    (a / "posterior.csv").write_text("Kb2,Kb3,weight\n" + "".join(f"{float(u)!r},{float(v)!r},{1 / 300!r}\n" for u, v in x))
    s_ = np.linspace(0, 1, 20)
    cols = {"s": s_, "V_mean": 300 + 40 * s_, "amp_mean": 0.01 + 0.05 * s_ * (1 - s_),
            "stability_probability": (s_ > 0.5).astype(float)}
    for kind, w in (("aleatory", 1.0), ("polymorphic", 2.0)):
        cols[f"V_{kind}_lo"], cols[f"V_{kind}_hi"] = cols["V_mean"] - w, cols["V_mean"] + w
        cols[f"amp_{kind}_lo"], cols[f"amp_{kind}_hi"] = cols["amp_mean"] - 1e-3 * w, cols["amp_mean"] + 1e-3 * w
    keys = list(cols)
    (a / "bands.csv").write_text(",".join(keys) + "\n" + "".join(",".join(repr(float(cols[k][i])) for k in keys) + "\n"
                                                                 for i in range(20)))
    (a / "iterations.csv").write_text("iteration,runs_new,n_train,accuracy,Kb2_mean,Kb2_std,Kb3_mean,Kb3_std\n"
                                      "1,40,40,0.99,-30.1,2.0,601.0,30.0\n")
    (a / "summary.json").write_text(json.dumps({"method": "pidb", "model": "tr9", "dof": "beta_1C", "status": "completed",
                                                "parameters": {"Kb2": {}, "Kb3": {}}, "truth": {"Kb2": -31.32, "Kb3": 590.6}}))
    assert main(["flutter", "rig-cfg1-lee", "--v-max", "30", "--out", str(d / "fl"), "--plot"]) == 0
    sel = d / "sel"  # a model-selection folder (ranking.csv as SelectionResult.to_csv writes it)
    sel.mkdir()
    (sel / "ranking.csv").write_text("rank_evidence,rank_quality,candidate,label,log_evidence,log_evidence_error,quality\n"
                                     "1,1,ka2ka3,quadratic-cubic,-8.5,0.01,0.05\n2,2,ka3ka5,cubic-quintic,-9.7,0.02,0.08\n")
    on = d / "onset"  # an onset folder as `flutterlab onset` (#12) writes it
    on.mkdir()
    V = np.linspace(13, 17, 41)
    cdf = 1 / (1 + np.exp(-(V - 15) / 0.3))
    (on / "onset.csv").write_text("V,cdf_onset,cdf_onset_lower,cdf_onset_upper,cdf_flutter\n" + "".join(
        f"{float(v)!r},{float(c)!r},{float(max(c - 0.05, 0))!r},{float(min(c + 0.05, 1))!r},{float(c ** 2)!r}\n"
        for v, c in zip(V, cdf)))
    (on / "summary.json").write_text(json.dumps({"model": "rig-cfg1-lee", "p_subcritical": 0.98,
                                                 "onset_speed": {"mean": 15.0, "std": 0.5, "ci95": [14.0, 16.0]},
                                                 "flutter_speed": {"mean": 15.5, "std": 0.4, "ci95": [14.7, 16.3]}}))
    # a boundary folder as the #12 boundary commands write it (curve.csv + summary.json with kind/param)
    b = d / "bnd"
    b.mkdir()
    ka3 = np.linspace(1000, 8000, 8)
    (b / "curve.csv").write_text("Ka3,V,omega,kind\n" + "".join(f"{float(k)!r},{14 + float(k) / 4000!r},15.0,fold\n" for k in ka3))
    (b / "summary.json").write_text(json.dumps({"kind": "fold", "param": "Ka3", "model": "rig-cfg1-lee",
                                                "special_points": [{"kind": "cusp", "Ka3": 1000.0, "V": 14.25}]}))
    return d


def test_continue_plot(outputs):
    d = outputs / "b1"
    check_png(d / "figure.png")
    check_html(d / "figure.html", ["wind speed V (m/s)", "stable LCO (solid)", "unstable LCO (dashed)", "Hopf point",
                                   "fold", "Re mu (1)", "largest |mu| (1)", "measured, stable (filled)",
                                   "alpha amplitude, half peak-to-peak (rad)"])


def test_convergence_plot(outputs):
    d = outputs / "conv"
    check_png(d / "figure.png")
    check_html(d / "figure.html", ["harmonic order H (1)", "first fold speed (m/s)", "amp_alpha_rad_at_16_m_s_lco1"])


def test_simulate_plot(outputs):
    check_png(outputs / "th.png")
    check_html(outputs / "th.html", ["time t (s)", "alpha (rad)", "h (m)"])


def test_pseudo_plot(outputs):
    check_png(outputs / "ps.png")
    check_html(outputs / "ps.html", ["wind speed V (m/s)", "noise-free point", "amplitude of h (m)"])


def test_identify_plot(outputs):
    d = outputs / "id"
    check_png(d / "figure.png")
    check_html(d / "figure.html", ["probabilistic bifurcation diagram", "P(stable) (1)", "aleatory 95 % band",
                                   "Ka3 (N m/rad^3)", "truth", "iterations", "measured, stable (filled)"])
    summ = json.loads((d / "summary.json").read_text())
    assert summ["truth"]["Ka3"] > 0 and summ["flutterlab_version"] and summ["command"].startswith("flutterlab identify")


def test_boundary_plot_and_width(outputs):
    d = outputs / "bnd"
    assert main(["plot", str(d), "--width", "1600"]) == 0
    check_png(d / "figure.png", width=1600)
    check_html(d / "figure.html", ["Ka3 (N m/rad^3)", "wind speed V (m/s)", "fold curve", "special point"])


def test_plot_rejects_what_is_not_an_output(tmp_path):
    assert main(["plot", str(tmp_path)]) == 2
    assert main(["plot", str(tmp_path / "nothing")]) == 2


def test_plot_without_stability_and_of_an_arclength_identification(outputs):
    assert main(["plot", str(outputs / "b0")]) == 0
    check_png(outputs / "b0" / "figure.png")
    check_html(outputs / "b0" / "figure.html", ["stability not computed (dotted)", "Hopf point"])
    assert main(["plot", str(outputs / "arc")]) == 0
    check_png(outputs / "arc" / "figure.png")
    check_html(outputs / "arc" / "figure.html", ["polymorphic 95 % ellipses", "normalised arclength s (1)",
                                                 "beta_1C (rad)", "truth", "Kb2 mean +- std"])


def test_flutter_and_selection_plots(outputs):
    check_png(outputs / "fl" / "figure.png")
    check_html(outputs / "fl" / "figure.html", ["damping ratio zeta (1; negative: unstable)", "damped frequency (Hz)",
                                                "flutter onset"])
    summ = json.loads((outputs / "fl" / "summary.json").read_text())
    assert summ["flutter"][0]["V"] == pytest.approx(17.957, abs=1e-3) and summ["columns"]["V_m_s"] == "m/s"
    assert main(["plot", str(outputs / "sel")]) == 0
    check_png(outputs / "sel" / "figure.png")
    check_html(outputs / "sel" / "figure.html", ["log evidence ln Z (1)", "ka3ka5"])


def test_onset_plot(outputs):
    assert main(["plot", str(outputs / "onset")]) == 0
    check_png(outputs / "onset" / "figure.png")
    check_html(outputs / "onset" / "figure.html", ["cumulative probability (1)", "LCO onset: p-box of the CDF",
                                                   "flutter speed CDF"])
