"""The app's viewers without a browser: set parameters, check derived state and plot data.

Viewers are built with ``threaded=False`` (work runs inline) unless a test is about the worker
thread; the plot data checked is exactly what the Bokeh sources send to the page.
"""

import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("panel")

from flutterlab import get_model  # noqa: E402
from flutterlab.models import dumps_model  # noqa: E402
from flutterlab.ui import Explorer, ModelPicker  # noqa: E402
from flutterlab.ui._worker import Dispatcher, Job, Worker  # noqa: E402
from flutterlab.ui.plots import segments  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def explorer():
    """The default explorer (rig-cfg1-lee, H = 5), run once; tests that change it restore it."""
    ex = Explorer(threaded=False)
    assert ex.error == ""
    return ex


def _pts(ex):
    return ex.figs.points.data


# ------------------------------------------------------------------ default diagram
def test_default_is_rig_cfg1_lee_at_h5(explorer):
    ex = explorer
    assert ex.picker.model == "rig-cfg1-lee"
    assert ex.harmonics == 5 and ex.stability == "hill"
    assert ex.nonlinear == {"Ka2": 750.67, "Ka3": 5007.38}
    assert ex.branch is not None and ex.branch.status == "v_max reached"
    assert ex.generation >= 1 and not ex.running
    assert ex.flutter_speed == pytest.approx(17.957, abs=2e-3)


def test_diagram_data_has_branch_hopf_and_fold(explorer):
    ex = explorer
    d = _pts(ex)
    n = len(d["V"])
    assert n == len(ex.branch.points) > 15
    assert np.all(np.asarray(d["y"]) >= 0)
    # the plotted values are the branch's own measure (no recomputation in the view)
    assert np.allclose(d["y"], ex.branch.measure("amp", "h"))
    sp = ex.figs.special.data
    kinds = sp["kind"]
    assert "hopf" in kinds and "fold" in kinds
    hopf = sp["V"][kinds.index("hopf")]
    fold = sp["V"][kinds.index("fold")]
    assert hopf == pytest.approx(17.957, abs=2e-3)
    assert fold == pytest.approx(14.685, abs=2e-3)
    assert any("fold 14.68" in lb for lb in sp["label"])
    # stable solid and unstable dashed: both present, unstable next to the Hopf point (subcritical)
    st, un = ex.figs.stable.data, ex.figs.unstable.data
    assert st["xs"] and un["xs"]
    assert d["stability"][0] == "unstable"
    assert d["stability"][-1] == "stable"
    # segments together cover every point once (plus shared boundary points)
    n_seg = sum(len(x) for x in st["xs"] + un["xs"] + ex.figs.unknown.data["xs"])
    assert n <= n_seg <= n + 2 * (len(st["xs"]) + len(un["xs"]))


def test_segments_share_boundaries():
    V = np.arange(6.0)
    y = V**2
    seg = segments(V, y, ["unstable", "unstable", "unstable", "stable", "stable", "stable"])
    assert seg["unstable"]["xs"] == [[0.0, 1.0, 2.0, 3.0]]
    assert seg["stable"]["xs"] == [[3.0, 4.0, 5.0]]
    assert seg["unknown"]["xs"] == []


def test_selection_updates_floquet_and_time_history(explorer):
    ex = explorer
    i = len(ex.points) // 2
    ex.selected = i
    pt = ex.points[i]
    m = ex.figs.mult.data
    assert len(m["re"]) == 2 * len(ex.branch.dofs)
    assert m["which"].count("trivial") == 1
    mu = np.array(m["re"]) + 1j * np.array(m["im"])
    assert np.allclose(np.sort(np.abs(mu)), np.sort(np.abs(pt.floquet.multipliers)))
    th = ex.figs.th_rec.data
    assert th["t"][-1] == pytest.approx(2 * pt.period, rel=1e-9)
    x = np.array(th["x"])
    assert 0.5 * (x.max() - x.min()) == pytest.approx(pt.measures["amp"][0], rel=1e-3)
    assert list(ex.figs.points.selected.indices) == [i]
    # a selection made in the page (Bokeh source) reaches the viewer
    ex._on_bokeh_selection("indices", [i], [i + 1])
    assert ex.selected == i + 1


def test_integration_and_recheck_of_selected_point(explorer):
    ex = explorer
    # a stable point on the upper branch: time integration stays on the LCO
    k = len(ex.points) - 3
    ex.selected = k
    pt = ex.points[k]
    assert pt.stable
    ex.integrate_periods = 4
    ex.integrate_selected()
    ti = ex.figs.th_int.data
    assert len(ti["t"]) > 100
    assert ti["t"][-1] == pytest.approx(4 * pt.period, rel=1e-6)
    x = np.array(ti["x"])
    assert 0.5 * (x.max() - x.min()) == pytest.approx(pt.measures["amp"][0], rel=2e-2)
    ex.recheck_method = "time"
    ex.recheck_selected()
    other = ex.figs.mult_other.data
    assert len(other["re"]) == len(ex.figs.mult.data["re"])
    mu_time = max(a for a, w in zip(other["mod"], other["which"]) if w != "trivial")
    # same verdict; the values differ by the H = 5 truncation at this large amplitude
    assert mu_time < 1.0 and pt.mu_max < 1.0
    assert mu_time == pytest.approx(pt.mu_max, abs=0.1)
    assert "time multipliers" in ex.status


def test_view_change_redraws_without_recomputing(explorer):
    ex = explorer
    gen, branch = ex.generation, ex.branch
    y_amp = list(_pts(ex)["y"])
    ex.measure = "a1"
    assert ex.generation == gen and ex.branch is branch
    assert np.allclose(_pts(ex)["y"], branch.measure("a1", "h"))
    assert not np.allclose(_pts(ex)["y"], y_amp)
    ex.dof = "alpha"
    assert np.allclose(_pts(ex)["y"], branch.measure("a1", "alpha"))
    assert "alpha" in ex.figs.bifurcation.yaxis.axis_label and "rad" in ex.figs.bifurcation.yaxis.axis_label
    ex.param.update(measure="amp", dof="h")
    assert np.allclose(_pts(ex)["y"], y_amp)


def test_observations_overlay_for_the_rig(explorer):
    obs = explorer.figs.observations.data
    from flutterlab.ui.explorer import rig_data_path

    assert len(obs["V"]) >= 8 or rig_data_path() is None


# --------------------------------------------------------------- parameter changes
def test_parameter_change_reruns_and_changes_plot():
    ex = Explorer(threaded=False)
    y0 = np.array(_pts(ex)["y"])
    fold0 = ex.branch.folds[0]["V"]
    gen = ex.generation
    ex.nonlinear = {**ex.nonlinear, "Ka3": 7000.0}
    assert ex.generation == gen + 1
    assert ex.branch.parameters["Ka3"] == 7000.0
    assert "Ka3=7000" in ex.branch_label
    assert ex.branch.folds[0]["V"] != pytest.approx(fold0, abs=1e-3)
    y1 = np.array(_pts(ex)["y"])
    assert y1.shape != y0.shape or not np.allclose(y1, y0)
    # harmonic order and stability method are inputs too
    ex.param.update(harmonics=3, stability="koopman")
    assert ex.branch.harmonics == 3 and ex.branch.stability == "koopman"


def test_bad_input_shows_error_and_keeps_result():
    ex = Explorer(threaded=False)
    branch, n = ex.branch, len(_pts(ex)["V"])
    ex.v_min = 40.0  # v_min >= v_max
    assert "v_min < v_max" in ex.error
    assert ex.branch is branch and len(_pts(ex)["V"]) == n
    ex.param.update(v_min=0.0, v_max=10.0)  # no Hopf point below 10 m/s
    assert "NoHopfError" in ex.error
    assert ex.branch is branch and len(_pts(ex)["V"]) == n
    ex.v_max = 22.0
    assert ex.error == "" and len(_pts(ex)["V"]) > 10
    with pytest.raises(ValueError):
        ex.harmonics = 0  # bounded parameter: the widget cannot send it either


def test_failed_continuation_keeps_points_and_says_why():
    ex = Explorer(threaded=False, run=False)
    ex.param.update(auto_run=False, max_points=4)
    ex.run()
    assert ex.branch.status == "max points"
    assert len(_pts(ex)["V"]) == 4
    assert "max points" in ex.status


# ------------------------------------------------------------------------ models
def test_upload_valid_model_file_is_selected_and_run():
    ex = Explorer(threaded=False)
    text = (ROOT / "assets" / "example_model.toml").read_bytes()
    assert ex.picker.load_bytes(text, "example_model.toml")
    assert ex.picker.model == "upload: my-aerofoil"
    assert ex.picker.error == ""
    assert ex.branch.model == "my-aerofoil"
    assert ex.v_max > 31.3  # speed range follows the model's flutter speed
    assert ex.flutter_speed == pytest.approx(31.306, abs=1e-2)
    assert ex.dof in ("h", "alpha")


@pytest.mark.parametrize("data, needle", [
    (b"name = 'x'\ndofs = ['h']\n[first_order]\nQ = 1\n", "Q"),
    (b"this is not = = toml", "not valid TOML"),
    (b"\xff\xfe\x00bad", "UTF-8"),
    (b"x" * (300 * 1024), "larger than the limit"),
])
def test_upload_bad_model_file_names_the_problem(data, needle):
    picker = ModelPicker()
    before = picker.system
    assert not picker.load_bytes(data, "bad.toml")
    assert needle in picker.error
    assert "bad.toml" in picker.error
    assert picker.system is before and picker.model == "rig-cfg1-lee"


def test_upload_with_missing_key_names_it():
    s = dumps_model(get_model("aerofoil-r1")).replace("q_n", "qq_n")
    picker = ModelPicker()
    assert not picker.load_bytes(s.encode(), "m.toml")
    assert "q_n" in picker.error


# --------------------------------------------------------------- compare / export
def test_keep_branches_and_export():
    ex = Explorer(threaded=False)
    ex.keep()
    ex.nonlinear = {**ex.nonlinear, "Ka3": 6500.0}
    ex.keep()
    ks = ex.figs.kept_stable.data
    assert len(set(ks["color"])) == 2
    assert any("Ka3=6500" in lb for lb in ks["label"])
    csv_text = ex.branches_csv()
    lines = csv_text.strip().splitlines()
    assert lines[0].startswith("branch,s,V,omega,stable,mu_max")
    labels = {ln.split('",')[0] for ln in lines[1:]}
    assert len(labels) == 2  # the current branch equals the last kept one's label
    assert len(lines) - 1 == len(ex.points) + sum(len(k["points"]) for k in ex.kept)
    html = ex.html()
    assert html.lstrip().lower().startswith("<!doctype html")
    import re

    # resources inlined: no script or stylesheet is fetched from elsewhere (works offline)
    assert not re.search(r"<script[^>]*\bsrc=[\"']?https?:", html)
    assert not re.search(r"<link[^>]*\bhref=[\"']?https?:", html)
    ex.clear_kept()
    assert ex.figs.kept_stable.data["xs"] == []


def test_panel_layout_builds():
    pn = pytest.importorskip("panel")
    ex = Explorer(threaded=False)
    layout = pn.panel(ex)
    from bokeh.document import Document

    root = layout.get_root(Document())
    names = {m.name for m in root.references() if getattr(m, "name", None)}
    assert {"bifurcation", "floquet", "mu_max", "time_history", "src_points"} <= names


# ------------------------------------------------------------------- worker thread
def test_threaded_run_streams_and_stop_keeps_points():
    ex = Explorer(threaded=True, run=False, auto_run=False, harmonics=8, stability="time", max_points=400)
    seen = []
    ex.param.watch(lambda e: seen.append(e.new), "n_points")
    job = ex.run()
    t0 = time.perf_counter()
    while ex.n_points < 3 and time.perf_counter() - t0 < 30:
        time.sleep(0.02)
    ex.stop()
    assert ex.wait(30)
    assert job.finished.is_set()
    assert ex.branch.status == "cancelled"
    assert 3 <= len(ex.points) < 400
    assert len(_pts(ex)["V"]) == len(ex.points)
    assert not ex.running
    ex.close()


def test_latest_change_wins():
    ex = Explorer(threaded=True, run=False)
    for k3 in (5500.0, 6000.0, 6500.0):
        ex.nonlinear = {**ex.nonlinear, "Ka3": k3}
    assert ex.wait(60)
    assert ex.branch.parameters["Ka3"] == 6500.0
    assert ex.error == ""
    ex.close()


class _FakeDoc:
    """Stands in for a session document: callbacks run when the test says so."""

    def __init__(self):
        self.callbacks = []

    def add_next_tick_callback(self, fn):
        self.callbacks.append(fn)

    def add_timeout_callback(self, fn, ms):
        self.callbacks.append(fn)

    def run(self):
        cbs, self.callbacks = self.callbacks, []
        for c in cbs:
            c()
        return len(cbs)


def test_dispatcher_batches_updates_and_keeps_the_last():
    doc = _FakeDoc()
    d = Dispatcher(doc)
    got = []
    for k in range(50):
        d.throttled("branch", lambda k=k: got.append(k), interval=10.0)
    assert len(doc.callbacks) == 1  # one scheduled flush for 50 updates
    doc.run()
    assert got == [49]
    d.flush_now("branch", lambda: got.append("final"))
    doc.run()
    assert got == [49, "final"]


def test_worker_survives_failing_jobs():
    w = Worker("test", threaded=True)
    errors = []

    def boom(job):
        raise RuntimeError("kaput")

    w.submit(Job(boom, on_error=errors.append))
    done = threading.Event()
    w.submit(Job(lambda job: done.set()), replace=False)
    assert done.wait(10)
    assert errors and "kaput" in errors[0]
    w.close()


# -------------------------------------------------------------------- identification
@pytest.fixture(scope="module")
def small_idb():
    pytest.importorskip("flutterlab.identify")
    from flutterlab.ui.explorer import rig_data_path
    from flutterlab.ui.identify import IdentifyViewer

    if rig_data_path() is None:
        pytest.skip("rig data not present")
    iv = IdentifyViewer(threaded=False, use_store=False)
    iv.param.update(method="idb", harmonics=3, budget="demo")
    iv.settings = {"n_samples": 200, "n_band_samples": 100, "n_grid": 15, "max_points": 60}
    iv.run()
    return iv


def test_identify_viewer_runs_a_small_idb(small_idb):
    iv = small_idb
    assert iv.result is not None
    # completed, or an engine failure shown in the page with the finished iterations kept
    assert (iv.result.status == "completed" and iv.error == "") or (
        iv.error.startswith("identification failed") and iv.status.startswith("stopped by an error"))
    itv = iv.iterations
    assert itv.n_records >= 2 and itv.index == itv.n_records - 1
    assert itv.record is iv.result.records[-1]
    assert iv.observations is not None and len(iv.observations) == 8
    assert len(itv.src["obs"].data["V"]) == 8
    b = itv.src["bands"].data
    assert len(b["amplitude"]) == 15 and np.all(np.asarray(b["polymorphic_lo"]) <= np.asarray(b["aleatory_lo"]) + 1e-9)
    assert f"{itv.n_records} iteration(s)" in iv.status


def test_iteration_viewer_steps_through_records(small_idb):
    itv = small_idb.iterations
    itv.index = 1
    rec2 = itv.record
    box2 = dict(itv.src["box"].data)
    itv.previous()
    assert itv.index == 0
    rec1 = itv.record
    assert itv.src["box"].data["left"] == [-1000.0] and itv.src["box"].data["top"] == [10000.0]
    assert box2 != dict(itv.src["box"].data)  # the second box comes from the first posterior
    assert len(itv.src["train_new"].data["x"]) == int(np.sum(rec1.is_new))
    n = itv.n_records
    assert itv.src["conv"].data["current"] == [True] + [False] * (n - 1)
    assert itv.src["conv"].data["sigma_p"][:2] == [pytest.approx(1.2), pytest.approx(0.6)]  # IDB: (L + 1 - n) sigma_p
    assert len(itv.src["post"].data["x"]) == itv.n_scatter
    itv.next()
    assert itv.record is rec2
    for _ in range(n + 1):
        itv.next()
    assert itv.index == n - 1  # stays at the last
    assert itv.param.x_param.objects == ["Ka2", "Ka3"] and (itv.x_param, itv.y_param) == ("Ka2", "Ka3")
    table = small_idb.iterations_csv().splitlines()
    assert table[0].startswith("iteration,f runs,held,made,accuracy %,f^ std (m/s),sigma_p^n (m/s)")
    assert len(table) == n + 1
    assert small_idb.posterior_csv().startswith("Ka2,Ka3,weight")


def test_identify_viewer_bad_upload_and_prior(tmp_path):
    pytest.importorskip("flutterlab.identify")
    from flutterlab.ui.identify import IdentifyViewer

    iv = IdentifyViewer(threaded=False, use_store=False)
    assert not iv.load_bytes(b"V,amplitude,stability\n15,0.01,stable\n16,abc,unstable\n", "obs.csv")
    assert "line 3" in iv.error
    assert not iv.load_bytes(b"x" * (2 * 1024 * 1024), "big.csv")
    assert "larger than the limit" in iv.error
    assert iv.load_bytes(b"V,amplitude,stability\n15,0.01,stable\n16,0.012,unstable\n", "ok.csv")
    assert iv.error == "" and len(iv.observations) == 2
    iv.prior = {"Ka2": (5.0, 1.0), "Ka3": (0.0, 1.0)}
    assert iv.run() is None
    assert "low < high" in iv.error


def test_selection_viewer_ranks_candidates():
    pytest.importorskip("flutterlab.identify")
    from flutterlab.ui.explorer import rig_data_path
    from flutterlab.ui.identify import IdentifyViewer, SelectionViewer

    if rig_data_path() is None:
        pytest.skip("rig data not present")
    iv = IdentifyViewer(threaded=False, use_store=False)
    iv.harmonics = 3
    iv.settings = {"n_samples": 200, "n_band_samples": 100, "n_grid": 15, "max_points": 60}
    sv = SelectionViewer(source=iv, threaded=False)
    assert set(sv.candidates) == {"ka2ka3", "ka2neg", "ka3ka5"}
    sv.candidates = ["ka2ka3", "ka2neg"]
    sv.run()
    assert sv.error == "", sv.error
    ev = sv.src.data["log_evidence"]
    assert len(ev) == 2 and ev[0] >= ev[1]
    assert [r["rank_evidence"] for r in sv.rows] == [1, 2]
    assert sv.fig_ev.y_range.factors == sv.src.data["candidate"][::-1]
    best = sv.candidate
    assert best == sv.src.data["candidate"][0]
    assert sv.iterations.records == sv.result.results[best].records
    other = next(c for c in sv.param.candidate.objects if c != best)
    sv.candidate = other
    assert sv.iterations.records == sv.result.results[other].records
    assert "by evidence" in sv.status


def test_selection_viewer_needs_observations():
    pytest.importorskip("flutterlab.identify")
    from flutterlab.ui.identify import SelectionViewer

    sv = SelectionViewer(threaded=False)
    assert sv.run() is None
    assert "no observations" in sv.error
    sv.set_rows([{"candidate": "a", "log_evidence": -5.0, "quality": 0.1},
                 {"candidate": "b", "log_evidence": -2.0, "quality": 0.3}])
    assert sv.src.data["candidate"] == ["b", "a"]


def test_flutterlab_serve_reports_a_taken_port():
    import os
    import socket
    import subprocess
    import sys

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), OPENBLAS_NUM_THREADS="1")
        r = subprocess.run([sys.executable, "-m", "flutterlab.cli", "serve", "--port", str(port), "--address",
                            "127.0.0.1"], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 2
    assert "cannot listen" in r.stderr and str(port) in r.stderr


def test_switching_models_changes_dofs_and_parameters():
    ex = Explorer(threaded=False)
    ex.dof = "w"  # the rig's aerodynamic lag state; the next model has no such DoF
    ex.picker.model = "aerofoil-r1-freeplay"
    assert ex.error == ""
    assert ex.param.dof.objects == ["h", "alpha"] and ex.dof == "h"
    assert set(ex.nonlinear) == {"delta", "Knl"}
    assert ex.branch.model == "aerofoil-r1-freeplay"
    assert np.allclose(_pts(ex)["y"], ex.branch.measure("amp", "h"))
    # a linear model (no nonlinearity) is refused with a message, the last diagram stays
    text = (ROOT / "assets" / "example_model.toml").read_text()
    assert ex.picker.load_bytes(text[:text.index("[[nonlinearity]]")].encode(), "linear.toml")
    assert "no nonlinear DoF" in ex.error
    assert ex.branch.model == "aerofoil-r1-freeplay"


def test_engine_exception_mid_run_keeps_the_points_found(monkeypatch):
    import flutterlab.ui.explorer as explorer_mod
    from flutterlab.continuation import Continuation

    class Breaking(Continuation):
        def __iter__(self):
            for k, p in enumerate(super().__iter__()):
                if k == 5:
                    raise RuntimeError("numerical trouble")
                yield p

    ex = Explorer(threaded=False)
    monkeypatch.setattr(explorer_mod, "Continuation", Breaking)
    ex.nonlinear = {**ex.nonlinear, "Ka3": 6000.0}
    assert "RuntimeError: numerical trouble" in ex.error
    assert len(ex.points) == 6 and len(_pts(ex)["V"]) == 6  # what was computed is on the plot
    assert ex.status.startswith("stopped by an error")
    assert not ex.running
    monkeypatch.setattr(explorer_mod, "Continuation", Continuation)
    ex.nonlinear = {**ex.nonlinear, "Ka3": 6100.0}
    assert ex.error == "" and ex.branch.status == "v_max reached"
