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
from flutterlab.ui._worker import Dispatcher, Job, Worker, after_updates, page_update, run_after_updates  # noqa: E402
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


def test_exports_are_the_cli_figures():
    """The app's PNG/HTML exports are flutterlab.figures' (the CLI's) figures of the selected branch."""
    import struct

    from flutterlab.figures import branch_output
    from flutterlab.figures.web import build_layout

    ex = Explorer(threaded=False)
    png = ex.png()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", png[16:24])  # IHDR
    assert width >= 1600 and height > 0
    html = ex.html()
    assert "<!doctype html" in html[:200].lower() and ex.branches[0].model in html
    # the CLI's layout of the same branch: the same figure titles in the page
    out = branch_output(ex.branches[0], "x")
    titles = [m.title.text for m in build_layout(out).select({"type": __import__("bokeh").models.Plot})
              if m.title is not None and m.title.text]
    assert len(titles) >= 3 and all(t.split(" (")[0] in html for t in titles)  # (">" is escaped in the JSON)
    ex2 = Explorer(threaded=False, run=False)
    assert ex2._export_or_note("png") == b"" and "nothing to export" in ex2.error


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


def test_after_update_checks_run_until_they_are_done():
    # a placeholder's check: run at the end of each page update of its document until it reports done
    doc = _FakeDoc()
    calls = []
    after_updates(lambda: calls.append("a") or calls.count("a") >= 2, doc=doc)  # done at its second run
    after_updates(lambda: calls.append("b") or True, doc=doc)
    d = Dispatcher(doc)
    d.call(lambda: calls.append("update"))
    doc.run()
    assert calls == ["update", "a", "b"]
    run_after_updates(doc)  # "b" is done; "a" runs once more, then is done too
    run_after_updates(doc)
    assert calls == ["update", "a", "b", "a"]
    after_updates(lambda: calls.append("no document"))  # no server session: nothing is registered
    assert calls[-1] == "a"


def test_page_update_without_a_server_just_calls():
    @page_update
    def draw(x, y=1):
        """draws"""
        return x + y

    assert draw(2, y=3) == 5 and draw.__name__ == "draw" and draw.__doc__ == "draws"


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
    # completed, "not converged" (this tiny budget; said in the status and the findings), or an engine
    # failure shown in the page with the finished iterations kept
    assert (iv.result.status == "completed" and iv.error == "") or (
        iv.result.status == "not converged" and iv.status.startswith("not converged")
        and "Not converged" in iv.findings) or (
        iv.error.startswith("identification failed") and iv.status.startswith("stopped by an error"))
    # the exact sign symmetry of Ka2 is shown
    assert "Exact symmetry" in iv.findings and "Ka2" in iv.findings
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
    # the first box is the prior's fundamental domain of the Ka2 -> -Ka2 symmetry (Ka2 >= 0)
    assert itv.src["box"].data["left"] == [0.0] and itv.src["box"].data["top"] == [10000.0]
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
    assert table[0].startswith("iteration,training,new,held,validation,computed,from store,accuracy %,f^ std (m/s),"
                               "sigma_p^n (m/s)")
    for row in table[1:]:  # the counts add up: training = new + held; new + validation = computed + from store
        it, train, new, held, val, made, reused = (int(x) for x in row.split(",")[:7])
        assert train == new + held and new + val == made + reused, row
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
    iv = IdentifyViewer(threaded=False, use_store=False, budget="demo")
    iv.harmonics = 3
    iv.settings = {"n_samples": 200, "n_band_samples": 100, "n_grid": 15, "max_points": 60}
    sv = SelectionViewer(source=iv, threaded=False)
    assert set(sv.candidates) == {"ka2ka3", "ka2neg", "ka3ka5"}
    # rig candidates on the tr9 model: an error at once, no run started
    sv2 = SelectionViewer(source=iv, threaded=False)
    sv2.candidates = ["ka2ka3"]
    assert sv2.run(model="tr9") is None and "pitch" in sv2.error and not sv2.running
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
    assert "by evidence" in sv.status and "sigma_p" in sv.status and "rig-cfg1" in sv.status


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


# -------------------------------------------------------------------- TR9 on the arclength (issue #5)
def _arc_checks(itv, rec):
    """The arclength diagram of ``rec`` as drawn: finite ellipses centred on the record's envelope, mean
    curve pieces that are contiguous slices of the record's mean curve, P(stable) along s."""
    from flutterlab.identify.pbox import ARCLENGTH_BAND_KEYS

    b = rec.bands
    assert set(b) == set(ARCLENGTH_BAND_KEYS) and itv.diagram == "arclength"
    ell = itv.src["arc_ellipses"].data
    finite = (np.isfinite(b["ellipse_V"]) & np.isfinite(b["ellipse_amp"]) & np.isfinite(b["ellipse_V_half"])
              & np.isfinite(b["ellipse_amp_half"]))
    n_finite = int(finite.sum())
    assert n_finite == len(b["s"]) and len(ell["xs"]) == n_finite
    np.testing.assert_allclose(ell["V"], np.asarray(b["ellipse_V"])[finite])
    np.testing.assert_allclose(ell["amp_half"], np.asarray(b["ellipse_amp_half"])[finite])
    for xs, ys, V, A, hV, hA in zip(ell["xs"], ell["ys"], ell["V"], ell["amp"], ell["V_half"], ell["amp_half"]):
        xs, ys = np.asarray(xs), np.asarray(ys)
        assert np.all(np.isfinite(xs)) and np.all(np.isfinite(ys)) and len(xs) > 20
        assert np.ptp(xs) == pytest.approx(2 * hV, rel=1e-6, abs=1e-9) and np.mean(xs[:-1]) == pytest.approx(V)
        assert np.ptp(ys) == pytest.approx(2 * hA, rel=1e-6, abs=1e-12) and np.mean(ys[:-1]) == pytest.approx(A)
    p = np.asarray(ell["p_stable"])
    assert np.all((p >= 0) & (p <= 1))
    assert len(itv.src["arc_aleatory"].data["xs"]) == n_finite
    # the mean curve: pieces are contiguous runs of the curve (no line jumps between pieces)
    V, A = np.asarray(b["V_mean"]), np.asarray(b["amp_mean"])
    pieces = itv.src["arc_mean_stable"].data["xs"] + itv.src["arc_mean_unstable"].data["xs"]
    ypieces = itv.src["arc_mean_stable"].data["ys"] + itv.src["arc_mean_unstable"].data["ys"]
    assert pieces and sum(len(x) for x in pieces) >= len(V)
    for xs, ys in zip(pieces, ypieces):
        assert np.all(np.isfinite(xs)) and np.all(np.isfinite(ys)) and len(xs) >= 2
        k = int(np.argmin(np.abs(V - xs[0]) + np.abs(A - ys[0])))
        np.testing.assert_allclose(xs, V[k:k + len(xs)])
        np.testing.assert_allclose(ys, A[k:k + len(ys)])
    st = itv.src["stab"].data
    np.testing.assert_allclose(st["x"], b["s"])
    # the renderers of the arclength diagram are the ones shown
    fig = itv.fig_pbd
    shown = {r.name for r in fig.renderers if r.visible and r.name}
    assert {"pbd_ellipses", "pbd_aleatory", "pbd_mean_stable", "pbd_mean_unstable"} <= shown
    assert "ellipses" in fig.title.text


@pytest.fixture(scope="module")
def tr9_idb():
    """TR9 pseudo data 1 chosen in the Identify viewer, a PIDB run of the demo budget with one LHS
    increment per iteration (7 HBM runs each at H = 5)."""
    pytest.importorskip("flutterlab.identify")
    from flutterlab.ui.identify import IdentifyViewer

    iv = IdentifyViewer(threaded=False, use_store=False)
    iv.model = "tr9"  # offers the pseudo data and generates data set 1 (seed 1) inline
    assert iv.error == ""
    assert iv.harmonics == 8  # the tr9 default (issue #14); the demo here keeps H = 5 for speed
    iv.param.update(budget="demo", method="pidb", harmonics=5)
    iv.settings = {"max_train": 4, "n_band_samples": 60, "max_extensions": 0}
    t0 = time.perf_counter()
    iv.run()
    iv.wall = time.perf_counter() - t0
    return iv


@pytest.mark.slow
def test_tr9_identification_from_the_viewer_on_the_arclength(tr9_idb):
    iv = tr9_idb
    assert iv.data_source == "TR9 pseudo data 1 (beta_1C)" and iv.dof == "beta_1C"
    obs = iv.observations
    assert len(obs) == 6 and obs.dof == "beta_1C" and obs.meta["truth"] == {"Kb2": -31.32, "Kb3": 590.6}
    # the demo budget does not converge on TR9: said in the status and the findings (issue #14)
    assert iv.error == "" and iv.result.status in ("completed", "not converged"), (iv.error, iv.status)
    if iv.result.status == "not converged":
        assert iv.status.startswith("not converged") and "Not converged" in iv.findings
    itv = iv.iterations
    assert itv.n_records == 2 and itv.index == 1  # PIDB stops at the demo's max_iterations
    rec = itv.record
    assert rec.settings["features"] == "arclength" and np.all(np.isfinite(rec.mean))
    assert np.all(rec.prior_lower >= [-40.0, 300.0]) and np.all(rec.prior_upper <= [-15.0, 800.0])
    assert iv.result.settings["hopf_index"] == 1 and iv.result.settings["v_min"] == 150.0
    assert iv.result.settings["v_max"] == 350.0
    _arc_checks(itv, rec)
    # the observations and the truth are drawn
    np.testing.assert_allclose(itv.src["obs"].data["V"], obs.V)
    np.testing.assert_allclose(itv.src["obs"].data["amplitude"], obs.amplitude)
    assert itv.src["obs"].data["inside"] == ["yes" if x else "no" for x in rec.in_band]
    assert itv.src["truth"].data == {"x": [-31.32], "y": [590.6]}
    assert itv.fig_pbd.yaxis.axis_label == "beta_1C amplitude (rad)"
    assert "arclength" in itv.fig_stab.xaxis.axis_label
    # stepping: previous, next and the slider of the pane redraw the diagram of that iteration
    last = {k: list(v) for k, v in itv.src["arc_ellipses"].data.items() if k != "xs" and k != "ys"}
    itv.previous()
    assert itv.index == 0 and itv.record is iv.result.records[0]
    _arc_checks(itv, itv.record)
    first = {k: list(v) for k, v in itv.src["arc_ellipses"].data.items() if k != "xs" and k != "ys"}
    assert first != last
    itv.next()
    assert itv.src["arc_ellipses"].data["V"] == last["V"]
    import panel as pn

    layout = pn.panel(itv)
    player = [w for w in layout.select(pn.widgets.Player) if "it-player" in (w.css_classes or [])][0]
    player.value = 1  # the player (and its slider) count iterations from 1
    assert itv.index == 0 and itv.src["arc_ellipses"].data["V"] == first["V"]
    player.value = 2
    assert itv.index == 1 and itv.src["arc_ellipses"].data["V"] == last["V"]
    from flutterlab.ui.stepper import step_index

    keys = [o for o in layout.select(lambda o: hasattr(o, "key") and hasattr(o, "hint"))][0]
    keys.key = "Home:1"
    assert itv.index == 0 and player.value == 1
    keys.key = "End:2"
    assert itv.index == 1 and player.value == 2
    assert [step_index(1, 3, k) for k in ("ArrowLeft", "ArrowRight", "Home", "End", "x")] == [0, 2, 0, 2, 1]
    assert step_index(2, 3, "ArrowRight") == 2 and step_index(0, 3, "ArrowLeft") == 0
    print(f"TR9 identification from the viewer: {iv.wall:.1f} s, {iv.status}")


@pytest.mark.slow
def test_tr9_records_download_and_open_again(tr9_idb):
    from flutterlab.ui.identify import IdentifyViewer

    text = tr9_idb.records_json()
    other = IdentifyViewer(threaded=False, use_store=False)
    assert other.load_records(text.encode(), "records.json"), other.error
    itv = other.iterations
    assert itv.n_records == 2 and itv.index == 1 and "opened records.json: 2 iteration(s) (arclength" in other.status
    _arc_checks(itv, itv.record)
    assert itv.src["arc_ellipses"].data["V"] == tr9_idb.iterations.src["arc_ellipses"].data["V"]
    assert itv.src["truth"].data == {"x": [-31.32], "y": [590.6]}  # the observations' truth travels along
    assert len(itv.src["obs"].data["V"]) == 6


def test_tr9_setup_offers_the_pseudo_data_and_the_arclength_settings():
    pytest.importorskip("flutterlab.identify")
    from flutterlab.ui.identify import ARCLENGTH_BUDGETS, IdentifyViewer

    iv = IdentifyViewer(threaded=False, use_store=False, model="tr9", data_source="upload")  # nothing generated
    assert iv.param.data_source.objects == ["TR9 pseudo data 1 (beta_1C)", "TR9 pseudo data 2 (tip deflection)",
                                            "upload"]
    assert "tip_deflection" in iv.param.dof.objects and "beta_1C" in iv.param.dof.objects
    assert iv.params == ["Kb2", "Kb3"] and iv.sigma == 12.4 and iv.harmonics == 8
    (l2, h2), (l3, h3) = iv.prior["Kb2"], iv.prior["Kb3"]
    for kb2, kb3 in ((-31.32, 590.6), (-20.04, 379.0)):  # both truth sets of thesis Table 6.2
        assert l2 < kb2 < h2 and l3 < kb3 < h3
    st = iv._settings()
    assert iv.arclength and st["features"] == "auto"
    assert (st["hopf_index"], st["v_min"], st["v_max"]) == (1, 150.0, 350.0)
    assert all(st[k] == v for k, v in ARCLENGTH_BUDGETS[iv.budget].items())  # the default budget (issue #14)
    assert 2 * (ARCLENGTH_BUDGETS["demo"]["max_train"] + ARCLENGTH_BUDGETS["demo"]["n_validation"]) <= 22
    iv.features = "amplitude"
    assert not iv.arclength and "n_arclength" not in iv._settings()  # the amplitude budget
    # back to the rig: its sources, DoFs and sigma_p
    iv.model = "rig-cfg1-lee"
    assert "upload" in iv.param.data_source.objects and not any("TR9" in s for s in iv.param.data_source.objects)
    assert iv.param.dof.objects == ["h", "alpha", "w"] and iv.sigma == 0.6 and iv.harmonics == 5
    assert "hopf_index" not in iv._settings()


def test_arclength_columns_cut_the_curve_at_gaps_and_split_by_stability():
    from flutterlab.identify.pbox import ARCLENGTH_BAND_KEYS
    from flutterlab.ui.identify import arclength_columns

    s = np.linspace(0, 1, 9)
    V = 300 - 60 * np.sin(np.pi * s)
    A = 0.3 * s
    V[4] = np.nan  # a gap: the two sides must not be joined
    P = np.array([0.0, 0.1, 0.2, 0.9, 0.9, 0.9, 0.8, 0.2, 0.1])
    b = {k: np.zeros(9) for k in ARCLENGTH_BAND_KEYS}
    b.update({"s": s, "V_mean": V, "amp_mean": A, "ellipse_V": V, "ellipse_amp": A, "ellipse_V_half": np.full(9, 3.0),
              "ellipse_amp_half": np.full(9, 0.01), "stability_probability": P,
              "V_aleatory_lo": V - 1, "V_aleatory_hi": V + 1, "amp_aleatory_lo": A - 0.001, "amp_aleatory_hi": A + 0.001})
    c = arclength_columns(b)
    # runs of one stability end on the next run's first point; nothing crosses the gap at s[4]
    assert c["mean_unstable"]["xs"] == [list(V[0:4]), list(V[7:9])]
    assert c["mean_stable"]["xs"] == [list(V[5:8])] and c["mean_stable"]["ys"] == [list(A[5:8])]
    assert len(c["ellipses"]["xs"]) == 8 and 4 not in [round(x * 8) for x in c["ellipses"]["s"]]
    assert c["stability"]["x"] == list(s)


def test_saved_tr9_iterations_open_and_step():
    """The precomputed TR9 iterations of the browser test (tests/data/make_tr9_records.py) open and step."""
    pytest.importorskip("flutterlab.identify")
    from flutterlab.ui.identify import IdentifyViewer

    iv = IdentifyViewer(threaded=False, use_store=False)
    assert iv.load_records((ROOT / "tests" / "data" / "tr9_pseudo1_records.json").read_bytes(), "tr9.json"), iv.error
    itv = iv.iterations
    assert itv.n_records == 2 and itv.index == 1 and iv.observations is not None
    assert itv.observations.dof == "beta_1C" and len(itv.src["obs"].data["V"]) == 6
    _arc_checks(itv, itv.record)
    last = list(itv.src["arc_ellipses"].data["V"])
    itv.previous()
    _arc_checks(itv, itv.record)
    assert itv.index == 0 and itv.src["arc_ellipses"].data["V"] != last
    assert itv.src["box"].data == {"left": [-40.0], "right": [-15.0], "bottom": [300.0], "top": [800.0]}
    assert itv.src["truth"].data == {"x": [-31.32], "y": [590.6]} and itv.fig_post.legend[0].visible
    # the CSV exports work on opened records
    assert iv.iterations_csv().count("\n") == 3 and iv.posterior_csv().startswith("Kb2,Kb3,weight")


def test_opening_bad_records_is_refused_and_keeps_the_iterations(small_idb):
    from flutterlab.ui.identify import MAX_RECORDS_BYTES, IdentifyViewer

    iv = IdentifyViewer(threaded=False, use_store=False)
    assert not iv.load_records(b"{not json", "broken.json") and iv.error.startswith("broken.json: not saved iterations")
    assert not iv.load_records(b'{"records": [{"index": 1}]}', "partial.json") and "partial.json" in iv.error
    assert not iv.load_records(b'{"records": []}', "empty.json") and "holds no iterations" in iv.error
    assert not iv.load_records(b" " * (MAX_RECORDS_BYTES + 1), "big.json") and "larger than the limit" in iv.error
    assert iv.iterations.n_records == 0
    # amplitude records: the bands are drawn, the arclength glyphs hidden and empty
    itv = small_idb.iterations
    assert itv.diagram == "amplitude" and len(itv.src["bands"].data["amplitude"]) > 0
    assert all(len(itv.src[k].data["xs"]) == 0 for k in ("arc_ellipses", "arc_mean_stable", "arc_aleatory"))
    assert not any(r.visible for r in itv.fig_pbd.renderers if r.name and r.name.startswith("pbd_"))
    labels = [getattr(it.label, "value", None) or getattr(it.label, "field", None) for it in itv.fig_pbd.legend[0].items]
    assert labels == ["polymorphic 95 %", "aleatory 95 %", "mean", "stability"]
    assert itv.src["stab"].data["x"] == itv.src["bands"].data["amplitude"]
    assert itv.src["truth"].data == {"x": [], "y": []} and not itv.fig_post.legend[0].visible


def test_tr9_pseudo_data_load_in_the_background_and_a_run_waits_for_them(monkeypatch):
    """Threaded: choosing tr9 starts the pseudo data in the data worker (the page is not blocked); a run
    started meanwhile waits for the same data (generated once), then identifies; Stop cancels it.
    The pseudo data function is replaced by one that returns the saved data set 1 when released."""
    import json

    import flutterlab.identify.pseudo as pseudo
    import flutterlab.ui.identify as U
    from flutterlab.identify import PseudoData

    saved = json.loads((ROOT / "tests" / "data" / "tr9_pseudo1_records.json").read_text())["observations"]
    gate, calls = threading.Event(), []

    def fake(dataset, rng=None, **kw):
        calls.append((dataset, rng))
        assert gate.wait(60)
        V, A = np.asarray(saved["V"]), np.asarray(saved["amplitude"])
        return PseudoData(V, A, np.asarray(saved["stable"]), np.linspace(0.1, 0.9, V.size), V, A,
                          np.full(V.size, np.nan), "beta_1C", 0.05, "saved pseudo data",
                          {"truth": {"Kb2": -31.32, "Kb3": 590.6}, "dataset": dataset})

    monkeypatch.setattr(pseudo, "tr9_pseudo_data", fake)
    monkeypatch.setattr(U.tr9data, "_PSEUDO_CACHE", {})
    monkeypatch.setattr(U.tr9data, "_PSEUDO_LOCKS", {})
    iv = U.IdentifyViewer(threaded=True, use_store=False)
    try:
        iv.param.update(executor="thread", data_seed=7)
        iv.model = "tr9"
        # the choice answers at once: the (gated) pseudo data are still being generated
        assert iv.loading and iv.observations is None and iv.status.startswith("generating TR9 pseudo data 1 (seed 7)")
        iv.run()
        t_end = time.time() + 10
        while "waiting for TR9 pseudo data 1 (seed 7)" not in iv.status and time.time() < t_end:
            time.sleep(0.05)
        assert "waiting for TR9 pseudo data 1 (seed 7)" in iv.status
        gate.set()
        t_end = time.time() + 60
        while "HBM runs" not in iv.status and time.time() < t_end:
            time.sleep(0.05)
        assert "HBM runs" in iv.status, iv.status
        assert calls == [(1, 7)]  # generated once, for the data worker and the run
        assert iv.observations is not None and len(iv.observations) == 6 and not iv.loading
        assert iv.identification is not None and iv.identification.features == "arclength"
        iv.stop()
        assert iv.wait(60)
        assert iv.result is not None and iv.result.status == "cancelled" and not iv.running
    finally:
        gate.set()
        iv.close()


def test_link_state_reads_valid_values_and_names_bad_ones():
    """A link's query string is hostile input: valid values become Explorer arguments, the rest is named."""
    from flutterlab.ui.app import link_state

    kw, model, problems = link_state({"model": [b"tr9"], "H": [b"4"], "method": [b"koopman"], "vmin": [b"0"],
                                      "vmax": [b"350"], "nl": [b'{"Kb2": -30, "Kb3": 600}'], "dof": [b"q1"],
                                      "branches": [b"lowest onset"], "tab": [b"identify"]})
    assert model == "tr9" and problems == []
    assert kw == {"harmonics": 4, "stability": "koopman", "v_min": 0.0, "v_max": 350.0, "follow": "lowest onset",
                  "dof": "q1", "nonlinear": {"Kb2": -30.0, "Kb3": 600.0}}
    kw, model, problems = link_state({"model": [b"../../etc/passwd"], "H": [b"99999"], "method": [b"<script>"],
                                      "vmin": [b"nan"], "vmax": [b"10"], "nl": [b'{"Ka3": 1e400}'],
                                      "points": [b"x" * 5000], "tab": [b"admin"]})
    assert model is None and kw == {}
    text = "; ".join(problems)
    for word in ("model", "H", "method", "vmin", "nl", "tab"):
        assert word in text, (word, text)
    kw, _, problems = link_state({"model": [b"rig-cfg1-lee"], "vmin": [b"30"], "vmax": [b"20"], "dof": [b"beta_1C"]})
    assert kw == {} and any("vmin < vmax" in p for p in problems) and any("dof" in p for p in problems)


def test_continue_from_a_picked_point_retraces_the_branch():
    """A branch continued from a picked point of the diagram (RestartedContinuation) is the same LCO family.

    Truth: the branch continued from the Hopf point.  The restart re-converges the picked LCO
    (V and amplitude to 1e-9 relative: the same Newton problem) and its points lie on the
    original branch's upper (growing-amplitude) part: V(amplitude) by a cubic spline through the
    original points agrees to 1e-4 relative (the spline's error at this step is ~1e-6).
    """
    from scipy.interpolate import CubicSpline

    ex = Explorer(threaded=False)
    b = ex.branches[0]
    j = b.dofs.index(ex.dof)
    amp = lambda p: float(p.measures["amp"][j])  # noqa: E731
    fold = [q for q, p in enumerate(b.points) if p.kind == "fold"][0]
    ex.selected = (fold + len(b.points)) // 2
    pt = ex.selected_point
    ex.continue_selected(+1)
    assert ex.error == "" and len(ex.branches) == 2, ex.error
    nb = ex.branches[1]
    assert nb.points[0].kind == "restart" and nb.status == "v_max reached"
    assert nb.points[0].V == pytest.approx(pt.V, rel=1e-9) and amp(nb.points[0]) == pytest.approx(amp(pt), rel=1e-9)
    up = b.points[fold:]
    A, V = np.array([amp(p) for p in up]), np.array([p.V for p in up])
    assert np.all(np.diff(A) > 0)
    ra, rv = np.array([amp(p) for p in nb.points]), np.array([p.V for p in nb.points])
    m = (ra >= A[0]) & (ra <= A[-1])
    assert m.sum() >= 10
    assert np.max(np.abs(CubicSpline(A, V)(ra[m]) - rv[m]) / rv[m]) < 1e-4
    # drawn as a second branch in its own colour, the original kept
    assert set(ex.figs.points.data["branch"]) == {1, 2}
    # shrinking amplitude from the same point goes back towards the Hopf point
    ex.selected = (fold + len(b.points)) // 2
    ex.continue_selected(-1)
    assert len(ex.branches) == 3 and ex.error == ""
    assert amp(ex.branches[2].points[-1]) < amp(pt)
    # nothing picked: a message, no run
    ex2 = Explorer(threaded=False, run=False)
    assert ex2.continue_selected() is None and "pick a point" in ex2.error


def test_nondimensional_model_shows_its_own_units():
    """example:lpw-airfoil is nondimensional (U* = U / (b omega_alpha), tau = U t / b): no m/s, no Hz.

    Truth: the model's units table (System.unit_table).  Every speed label, hover text, title and
    onset shows U* and omega in rad per unit of tau; switching to an SI model restores V [m/s] and Hz.
    """
    import panel as pn

    ex = Explorer(model="example:lpw-airfoil", threaded=False)
    ut = ex.picker.system.unit_table
    assert ut.nondimensional and not ut.has_hz and ex.error == "", ex.error
    assert (ex.v_min, ex.v_max) == tuple(ex.picker.system.speed_range)  # the file's own range
    pn.panel(ex)
    f = ex.figs
    f.locus_figures()
    shown = [f.bifurcation.xaxis.axis_label, f.mu_max.xaxis.axis_label, f._locus_figs[0].xaxis.axis_label,
             f._locus_figs[1].yaxis.axis_label, f.time_history.title.text, f.floquet.title.text, ex.selection_info,
             ex._onsets_html(), *f.onsets.data["label"], *f.special_labels.data["label"],
             *f.points.data["branch_label"][:1], *[n + v for n, v in f.hover.tooltips + f.hover_mu.tooltips],
             *[w.name for w in ex._speed_inputs]]
    text = " | ".join(shown)
    assert "m/s" not in text and "Hz" not in text, text
    assert f.bifurcation.xaxis.axis_label == "U* (nondimensional)"
    assert "U* = " in ex.selection_info and "rad per unit of tau" in ex.selection_info
    assert f._locus_figs[1].yaxis.axis_label == f"\u03c9 [{ut.angular_frequency}]"
    assert "[h/b]" in f.bifurcation.yaxis.axis_label  # the DoF's unit from the table
    assert f.time_history.xaxis.axis_label == "tau (nondimensional)"
    # the root-locus frequency is the angular frequency in the model's time unit (2 pi f)
    la = ex.linear.locus
    lam = np.asarray(la.eigenvalues)
    k0 = [k for k in range(lam.shape[1]) if np.nanmedian(lam[:, k].imag) > 1e-9][0]
    assert np.allclose(f.locus.data["freq"][0], np.abs(lam[:, k0].imag), rtol=1e-9, atol=1e-12)
    ex.picker.model = "rig-cfg1-lee"
    assert f.bifurcation.xaxis.axis_label == "V [m/s]" and f._locus_figs[1].yaxis.axis_label == "f [Hz]"
    assert [w.name for w in ex._speed_inputs] == ["V min [m/s]", "V max [m/s]"]
    assert f.time_history.xaxis.axis_label == "t [s]"
    assert ("f", "@f_hz{0.0000} Hz") in f.hover.tooltips


def test_upload_of_the_tabulated_goland_example_with_its_npz(tmp_path):
    """example:goland-modal (50 modes, GAF tables in an NPZ beside the TOML) is accepted as an upload
    of both files; the uploaded system equals the shipped one (same RFA state-space matrices, exactly:
    the same tables and fit).  Hostile variants are refused with a message before any table is read:
    a missing table, a server path or folder in the reference, a non-zip NPZ, a zip bomb."""
    import io
    import zipfile

    from flutterlab.models.examples import example_path

    toml_p = example_path("goland-modal")
    toml, npz = toml_p.read_bytes(), toml_p.with_suffix(".npz").read_bytes()
    p = ModelPicker()
    assert not p.load_files({"goland-modal.toml": toml}) and "not uploaded" in p.error
    assert p.load_upload([toml, npz], ["goland-modal.toml", "goland-modal.npz"]), p.error
    s, ref = p.system, get_model("example:goland-modal")
    assert p.model == "upload: goland-modal" and s.n_dof == 50 and p.error == ""
    assert len(s.Q_coeffs) == len(ref.Q_coeffs)
    assert all(np.array_equal(a, b) for a, b in zip(s.Q_coeffs, ref.Q_coeffs))
    for bad in (b'"/etc/passwd.npz"', b'"../goland-modal.npz"', b'"sub/goland-modal.npz"'):
        assert not p.load_files({"x.toml": toml.replace(b'"goland-modal.npz"', bad), "goland-modal.npz": npz})
        assert "plain .npz/.csv file name" in p.error
    assert not p.load_files({"goland-modal.toml": toml, "goland-modal.npz": b"not a zip"})
    assert "not an NPZ" in p.error
    bomb = io.BytesIO()
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("Q.npy", b"\0" * (65 * 1024 ** 2))  # 65 MB of zeros, ~65 kB compressed
    assert not p.load_files({"goland-modal.toml": toml, "goland-modal.npz": bomb.getvalue()})
    assert "uncompressed" in p.error
    assert not p.load_files({"a.toml": toml, "b.toml": toml}) and "one TOML" in p.error
    assert p.model == "upload: goland-modal"  # a refused upload keeps the model


def test_uploaded_goland_model_runs_an_lco_branch_in_the_explorer():
    """The 50-mode tabulated example, uploaded as TOML + NPZ, gives an LCO branch in the explorer.

    Truth: the CLI/library branch of the shipped model (``Continuation`` on ``example:goland-modal``):
    the explorer's Hopf speed equals it to 1e-9 relative (the same system and the same solver), and the
    branch starts at the state-space flutter speed 136.86 m/s, 0.07 % from p-k on the same tables
    (136.949 m/s, tests/test_tabulated.py)."""
    from flutterlab.continuation import Continuation
    from flutterlab.models.examples import example_path

    toml_p = example_path("goland-modal")
    ex = Explorer(threaded=False)
    ex.stability = "none"  # dense Hill on 106 states x (2H+1) is minutes per diagram; the app offers "none"
    ex.harmonics = 3
    ex.max_points = 25
    assert ex.picker.load_upload([toml_p.read_bytes(), toml_p.with_suffix(".npz").read_bytes()],
                                 ["goland-modal.toml", "goland-modal.npz"]), ex.picker.error
    ex.v_min, ex.v_max = 100.0, 200.0
    ex.run()
    assert ex.error == "", ex.error
    b = ex.branches[0]
    assert len(b.points) >= 10 and b.dofs[0] == ex.picker.system.dofs[0]
    ref = Continuation(get_model("example:goland-modal"), 3, "none", v_min=100.0, v_max=200.0, max_points=25).run()
    assert b.hopf[0]["V"] == pytest.approx(ref.hopf[0]["V"], rel=1e-9)
    assert b.hopf[0]["V"] == pytest.approx(136.949, rel=5e-3)
