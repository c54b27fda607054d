"""One JSON/CSV convention, one progress signature, one default H, presets without an import cycle
(issue #11, item 4) in the files the commands write and the engine's own callbacks."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flutterlab
from flutterlab.continuation import Branch, Continuation
from flutterlab.defaults import HARMONICS

SRC = Path(__file__).resolve().parents[1] / "src"


def _strict(text: str):
    """json.loads that refuses the NaN / Infinity tokens (not JSON)."""
    def bad(tok):
        raise ValueError(f"non-JSON token {tok}")
    return json.loads(text, parse_constant=bad)


@pytest.fixture(scope="module")
def branch():
    return Continuation(flutterlab.get_model("rig-cfg1-lee"), 2, "none", v_max=18.5, max_points=30).run()


def test_branch_files_follow_the_convention_and_load_back(branch, tmp_path):
    branch.timings["never_measured_s"] = math.nan
    branch.hopf[0]["l1"] = None
    branch.save(tmp_path / "b")
    summ = _strict((tmp_path / "b" / "summary.json").read_text())
    assert summ["timings"]["never_measured_s"] is None
    rows = (tmp_path / "b" / "branch.csv").read_text().splitlines()
    header = rows[0].split(",")
    j = header.index("mu_max")  # stability "none": mu_max is NaN, a blank field
    assert all(r.split(",")[j] == "" for r in rows[1:])
    back = Branch.load(tmp_path / "b")
    assert math.isnan(back.timings["never_measured_s"])
    assert back.hopf[0]["l1"] is None and back.hopf[0]["V"] == branch.hopf[0]["V"]
    np.testing.assert_array_equal(back.V, branch.V)
    from flutterlab.figures.data import load_output

    out = load_output(tmp_path / "b")
    assert out.kind == "continuation" and np.isnan(out.data["mu_max"]).all()


def test_time_history_with_a_nan_sample_round_trips(tmp_path):
    from flutterlab.timedomain import TimeHistory

    t = np.linspace(0.0, 1.0, 5)
    X = np.column_stack([np.cos(t), np.sin(t)])
    X[2, 0] = np.nan
    X[3, 1] = np.inf
    th = TimeHistory(t, X, 12.5, ("alpha",))
    th.to_csv(tmp_path / "th.csv")
    assert _strict((tmp_path / "th.json").read_text())["V"] == 12.5
    back = TimeHistory.from_csv(tmp_path / "th.csv")
    np.testing.assert_array_equal(back.X, X)
    assert back.V == 12.5 and back.dofs == ("alpha",)


def test_settle_to_lco_reports_fraction_and_message_and_cancels():
    from flutterlab.errors import ConvergenceError
    from flutterlab.timedomain import settle_to_lco

    rig = flutterlab.get_model("rig-cfg1-lee")
    seen = []
    X0 = np.zeros(rig.n_state)
    X0[rig.n_dof + list(rig.dofs).index("alpha")] = 0.15
    with pytest.raises(ConvergenceError, match="cancelled"):
        settle_to_lco(rig, 16.0, X0, progress=lambda f, m: seen.append((f, m)), cancel=lambda: len(seen) >= 2)
    assert len(seen) == 2
    assert all(0.0 <= f <= 1.0 and isinstance(m, str) and "V = 16" in m for f, m in seen)


def test_hopf_curve_reports_fraction_and_message_and_cancels():
    from flutterlab.boundaries import HopfCurveContinuation

    rig = flutterlab.get_model("rig-cfg1-lee")
    seen = []
    cont = HopfCurveContinuation(rig, "K_alpha", 54.1162, 40.0, v_max=40.0, max_points=40,
                                 progress=lambda f, m: seen.append((f, m)), cancel=lambda: len(seen) >= 3)
    curve = cont.run()
    assert curve.status == "cancelled" and len(seen) == 3
    assert all(0.0 <= f <= 1.0 and m.startswith("Hopf curve:") for f, m in seen)


def test_default_harmonics_come_from_defaults():
    import inspect

    from flutterlab.boundaries import fold_curve
    from flutterlab.cli import build_parser
    from flutterlab.continuation.restart import restart_continuation

    assert inspect.signature(fold_curve).parameters["harmonics"].default == HARMONICS
    assert inspect.signature(restart_continuation).parameters["harmonics"].default == HARMONICS
    args = build_parser().parse_args(["boundary", "rig-cfg1-lee", "--kind", "fold", "--param", "Ka3", "--from", "1",
                                      "--to", "2", "--out", "x"])
    assert args.harmonics == HARMONICS


def test_presets_load_without_an_import_cycle():
    """``tr9`` is listed without importing the tiltrotor module; the tiltrotor module does not import presets."""
    code = ("import sys\nfrom flutterlab.models import list_presets, get_model\n"
            "names = list_presets()\nassert 'tr9' in names, names\n"
            "assert 'flutterlab.models.tiltrotor' not in sys.modules\n"
            "s = get_model('tr9', Kb3=400.0)\nassert s.parameters['Kb3'] == 400.0\nprint('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={"PYTHONPATH": str(SRC), "OPENBLAS_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
    text = (SRC / "flutterlab" / "models" / "tiltrotor.py").read_text()
    assert "presets" not in text.split('"""', 2)[-1].split("__all__")[0]
    assert "except ImportError" not in (SRC / "flutterlab" / "models" / "presets.py").read_text()
