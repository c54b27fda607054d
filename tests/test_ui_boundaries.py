"""Boundaries pane (issue #12): curves computed through the engine, special points labelled, the
current parameter marked, a clicked curve point shown as a branch in the Explore pane.  Headless
(no server: the viewers run inline)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("panel")

from flutterlab.ui.boundaries import BoundariesViewer  # noqa: E402
from flutterlab.ui.explorer import Explorer  # noqa: E402


@pytest.fixture()
def panes():
    ex = Explorer(model="rig-cfg1-lee", threaded=False, run=False, stability="none", harmonics=4, v_max=22.0)
    shown = []
    bv = BoundariesViewer(ex, threaded=False, on_show=lambda: shown.append(True))
    yield ex, bv, shown
    bv.close()
    ex.close()


def test_curves_special_points_and_marker(panes):
    ex, bv, _ = panes
    bv.param.update(parameter="Ka3", p_from=5007.38, p_to=20000.0, harmonics=4)
    assert bv.run()
    assert bv.wait(120)
    assert bv.error == "", bv.error
    assert bv.hopf is not None and bv.fold is not None and bv.fold.status == "bautin"
    kinds = [sp["kind"] for sp in bv.special_points()]
    assert kinds.count("bautin") == 2  # one from each curve, at the same point
    data = bv._spec.data
    assert len(data["p"]) == 2 and all("bautin" in lab for lab in data["label"])
    assert abs(data["p"][0] - data["p"][1]) / data["p"][0] < 1e-4
    assert len(bv._sources["fold"].data["p"]) == len(bv.fold)
    assert len(bv._sources["hopf_sub"].data["p"]) > 0 and len(bv._sources["hopf_super"].data["p"]) > 0
    assert bv._marker.location == pytest.approx(5007.38)
    bv.__panel__()  # the layout builds


def test_click_shows_branch_in_explore(panes):
    ex, bv, shown = panes
    bv.param.update(parameter="Ka3", p_from=5007.38, p_to=8000.0, harmonics=4)
    bv.run()
    bv.wait(120)
    i = len(bv.fold) // 2
    q = bv.fold.points[i]
    bv._sources["fold"].selected.indices = [i]  # what a tap does
    assert shown == [True]
    assert ex.nonlinear["Ka3"] == pytest.approx(q.p)
    assert ex.wait(120)
    assert ex.branch is not None and ex.branch_system.parameters["Ka3"] == pytest.approx(q.p)
    # the branch shown has its fold where the fold curve says (H = 4 on both)
    fV = np.array([f["V"] for f in ex.branch.folds])
    assert fV.size and np.min(np.abs(fV - q.V)) / q.V < 1e-6
    assert bv._marker.location == pytest.approx(q.p)


def test_bad_input_is_reported(panes):
    ex, bv, _ = panes
    bv.param.update(parameter="Ka3", p_from=1.0, p_to=1.0)
    assert bv.run() is None
    assert "differ" in bv.error
    bv.param.update(p_from=20000.0, p_to=30000.0)  # supercritical: no fold, the Hopf curve still drawn
    bv.run()
    bv.wait(120)
    assert bv.fold is None and bv.hopf is not None and "no fold" in bv.status


def test_onset_from_an_identification_result(panes):
    from types import SimpleNamespace

    from flutterlab.inference.posterior import Posterior

    ex, bv, _ = panes
    assert bv.run_onset() is None and "no identification" in bv.error
    rng = np.random.default_rng(4)
    post = Posterior(np.column_stack([rng.normal(750.0, 10.0, 300), rng.normal(5000.0, 100.0, 300)]), None,
                     names=("Ka2", "Ka3"))
    res = SimpleNamespace(posterior=post, model="rig-cfg1-lee", names=("Ka2", "Ka3"),
                          settings={"harmonics": 3, "v_max": 40.0})
    bv.identification = lambda: SimpleNamespace(result=res)
    assert bv.run_onset(n_draws=200, max_design=10)
    assert bv.wait(120)
    assert bv.onset is not None and bv.onset.p_subcritical == 1.0
    assert len(bv._onset_src.data["V"]) == bv.onset.V.size
    assert "P(subcritical) = 1" in bv.onset_status


def test_click_on_a_physical_parameter_curve(panes):
    """A stiffness: the Explore pane gets the rebuilt model; the pane keeps its range."""
    ex, bv, shown = panes
    bv.param.update(parameter="K_alpha", p_from=54.1162, p_to=50.0, harmonics=4)
    bv.run()
    assert bv.wait(120) and bv.fold is not None and bv.fold.status == "to reached"
    i = len(bv.fold) // 2
    q = bv.fold.points[i]
    bv.show_point("fold", i)
    assert ex.wait(120)
    assert ex.branch_system.parameters["K_alpha"] == pytest.approx(q.p)
    fV = np.array([f["V"] for f in ex.branch.folds])
    assert fV.size and np.min(np.abs(fV - q.V)) / q.V < 1e-6
    assert (bv.parameter, bv.p_from, bv.p_to) == ("K_alpha", 54.1162, 50.0)


def test_stop_keeps_the_curves_drawn_before():
    """Stop while the curves are recomputed: the cut-off Hopf curve replaced the finished one and the fold curve was
    dropped (status 'Hopf curve: 3 points, cancelled').  The curves drawn before stay, and the status says stopped."""
    import time

    from flutterlab.ui.boundaries import BoundariesViewer
    from flutterlab.ui.explorer import Explorer

    ex = Explorer(threaded=False, run=False, auto_run=False)
    bv = BoundariesViewer(ex, threaded=True)
    try:
        assert bv.run() and bv.wait(300)
        first_hopf, first_fold = bv.hopf, bv.fold
        assert first_hopf is not None and len(first_hopf) > 3
        bv.run()
        time.sleep(0.05)
        bv.stop()
        assert bv.wait(300)
        time.sleep(0.3)
        assert bv.hopf is first_hopf and bv.fold is first_fold
        assert "stopped" in bv.status and not bv.running
    finally:
        bv.close()
        ex.close()
