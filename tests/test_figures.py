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
    # a boundary folder as the #12 boundary commands write it (curve.csv + summary.json with kind/param)
    b = d / "bnd"
    b.mkdir()
    ka3 = np.linspace(1000, 8000, 8)
    (b / "curve.csv").write_text("Ka3,V,omega,kind\n" + "".join(f"{k!r},{14 + k / 4000!r},15.0,fold\n" for k in ka3))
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
