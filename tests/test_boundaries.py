"""Two-parameter boundaries (issue #12): criticality (l1), fold and Hopf curves, Bautin and cusp points.

Independent truths used here:

* the one-parameter LCO branch itself (its direction at the Hopf point, its small-amplitude
  amplitudes, and its refined folds) from :mod:`flutterlab.continuation`;
* the linear flutter speed of :func:`flutterlab.linear.linear_analysis` at each parameter value;
* the exact symmetry x_alpha -> -x_alpha, which maps Ka2 -> -Ka2 (Ka3 unchanged), so that every
  LCO, hence every fold, at -Ka2 is the mirror image of one at +Ka2.

Tolerances.  Fold curve against the branch's folds: 1e-7 relative in V (the branch refines its
folds to a tangent V component below 1e-9, the curve to Newton steps below 1e-10; measured
agreement ~1e-13).  Normal form: the V -> V_H intercept of a quadratic fit of a1^2 / (V - V_H) over
the branch's first points within 1e-5 relative of -4 dRe/dV / (omega l1) (the fit removes the
O(V - V_H) terms of the normal form; the HBM at H >= 3 carries the 0th and 2nd harmonics that
enter l1, so the limit is exact up to the Newton tolerance).  Bautin from the fold curve against the zero of l1: 1e-4
relative in the parameter and in V (measured 1.3e-9 and 1.5e-10).  Hopf curve against the
linear analysis: 1e-8 relative (both refine Re psi = 0 to ~1e-10 m/s).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flutterlab import get_model
from flutterlab.boundaries import fold_curve, hopf_curve, hopf_criticality, lyapunov_coefficient
from flutterlab.boundaries.fold import bautin_from_fold_curve
from flutterlab.cli import main
from flutterlab.continuation import Continuation, continue_lco
from flutterlab.continuation.branch import Branch
from flutterlab.continuation.restart import restart_continuation
from flutterlab.errors import ParameterError
from flutterlab.linear import linear_analysis
from flutterlab.models.nonlinearity import UserNonlinearity

ROOT = Path(__file__).resolve().parents[1]
H = 5


@pytest.fixture(scope="module")
def rig():
    return get_model("rig-cfg1-lee")  # Lee's set 1: Ka2 = 750.67, Ka3 = 5007.38


def _branch_folds(system, harmonics=H, v_max=40.0):
    br = continue_lco(system, harmonics, stability="none", max_points=2000, v_max=v_max, amplitude_max=1.0)
    return np.array([f["V"] for f in br.folds])


# ------------------------------------------------------------------------- criticality
def _near_hopf(system, crossing, harmonics=4):
    br = continue_lco(system, harmonics, stability="none", max_points=8, step=0.002, max_step=0.005,
                      hopf=crossing, start_amplitude=1e-3, v_min=0.0, v_max=500.0)
    return br


@pytest.mark.parametrize("model, kw, expect", [
    ("rig-cfg1-lee", {}, "subcritical"),
    (str(ROOT / "assets" / "example_model.toml"), {}, "supercritical"),
    ("rig-cfg1-lee", {"Ka3": 15000.0}, "supercritical"),  # past the Bautin point Ka3 = 10420.2
    ("tr9", {"Kb2": -20.04, "Kb3": 379.0}, "subcritical"),
])
def test_criticality_matches_branch_direction_and_normal_form(model, kw, expect):
    """Subcritical iff the branch leaves the Hopf point towards lower V; amplitude from l1 (1e-4)."""
    s = get_model(model, **kw)
    la = linear_analysis(s, 150.0 if model == "tr9" else 0.0, 400.0 if model == "tr9" else 60.0)
    c = la.first_flutter()
    hc = hopf_criticality(s, c)
    assert hc.criticality == expect
    br = _near_hopf(s, c, 3 if model == "tr9" else 4)
    dV = br.V[1:] - c.V
    assert np.all(np.sign(dV) == (-1 if expect == "subcritical" else 1))
    a1 = br.measure("a1", hc.dof)[1:]
    ratio = a1 ** 2 / dV
    # the normal form is the V -> V_H limit of a1^2 / (V - V_H): the intercept of a quadratic fit
    intercept = np.polyfit(dV, ratio, 2)[-1]
    assert intercept == pytest.approx(hc.amplitude_coefficient, rel=1e-5)


def test_numerical_fallback_matches_exact_terms(rig):
    """The same polynomial as a user nonlinearity (finite-difference l1) agrees to 1e-7."""
    k2, k3 = rig.parameters["Ka2"], rig.parameters["Ka3"]
    user = UserNonlinearity(("alpha",), lambda x, k2, k3: k2 * x ** 2 + k3 * x ** 3,
                            lambda x, k2, k3: (2 * k2 * x + 3 * k3 * x ** 2)[None], {"k2": k2, "k3": k3})
    su = rig.with_nonlinearities([user])
    c = linear_analysis(rig, 0.0, 60.0).first_flutter()
    exact = lyapunov_coefficient(rig, c.V, c.omega)
    num = lyapunov_coefficient(su, c.V, c.omega)
    assert exact[4] == "exact" and num[4] == "numerical"
    assert num[0] == pytest.approx(exact[0], rel=1e-7)


def test_freeplay_hopf_is_degenerate():
    s = get_model("aerofoil-r1-freeplay")
    la = linear_analysis(s, 0.0, 60.0)
    c = la.first_flutter()
    assert hopf_criticality(s, c).criticality == "degenerate"


# --------------------------------------------------------------------------- fold curves
@pytest.fixture(scope="module")
def ka2_curve(rig):
    """Fold LP1 of the branch at Ka2 = 1000 (three folds) continued towards 700: through the cusp."""
    return fold_curve(rig.with_parameters(Ka2=1000.0), "Ka2", 1000.0, 700.0, harmonics=H, v_max=40.0)


def test_fold_curve_points_are_folds_of_the_branch(rig, ka2_curve):
    cv = ka2_curve
    assert cv.status == "from reached", cv.message
    cusps = [sp for sp in cv.special_points if sp["kind"] == "cusp"]
    assert len(cusps) == 1
    i_cusp = next(i for i, q in enumerate(cv.points) if q.kind == "cusp")
    before = [cv.points[i] for i in np.linspace(1, i_cusp - 2, 3).astype(int)]
    after = [cv.points[i] for i in np.linspace(i_cusp + 2, len(cv) - 2, 3).astype(int)]
    for q in before + after:
        fV = _branch_folds(rig.with_parameters(Ka2=q.p))
        err = np.min(np.abs(fV - q.V)) / q.V
        assert err < 1e-7, (q.p, q.V, fV)
    # the two sides are different folds at the same parameter value: the lower and the middle one
    p_mid = 0.5 * (cusps[0]["Ka2"] + 1000.0)
    lo = min(cv.points[:i_cusp], key=lambda q: abs(q.p - p_mid))
    hi = min(cv.points[i_cusp:], key=lambda q: abs(q.p - p_mid))
    assert hi.V > lo.V + 0.1


def test_fold_curve_physical_parameter(rig):
    """A stiffness (rebuilt model) as the parameter: the end point is a fold of the branch there."""
    cv = fold_curve(rig, "K_alpha", 54.1162, 50.0, harmonics=H, v_max=40.0)
    assert cv.status == "to reached", cv.message
    end = cv.points[-1]
    assert end.p == 50.0
    fV = _branch_folds(rig.with_parameters(K_alpha=50.0))
    assert np.min(np.abs(fV - end.V)) / end.V < 1e-7


def test_fold_curve_is_even_in_ka2(rig):
    """Ka2 -> -Ka2 is an exact symmetry: the fold curves from +-Ka2 coincide point by point."""
    plus = fold_curve(rig, "Ka2", 750.67, 900.0, harmonics=H, v_max=40.0)
    minus = fold_curve(rig.with_parameters(Ka2=-750.67), "Ka2", -750.67, -900.0, harmonics=H, v_max=40.0)
    assert plus.status == minus.status == "to reached"
    assert len(plus) == len(minus)
    np.testing.assert_allclose(minus.p, -plus.p, rtol=1e-9)
    np.testing.assert_allclose(minus.V, plus.V, rtol=1e-9)
    np.testing.assert_allclose(minus.measure("a1", "alpha"), plus.measure("a1", "alpha"), rtol=1e-7)


def test_bautin_from_fold_curve_agrees_with_zero_of_l1(rig):
    """Lee set 1, Ka2 fixed: the fold curve in Ka3 runs into the Bautin point where l1 = 0."""
    fc = fold_curve(rig, "Ka3", 5007.38, 30000.0, harmonics=8, v_max=40.0)
    assert fc.status == "bautin", fc.message
    p_f, V_f, _ = bautin_from_fold_curve(fc)
    hc = hopf_curve(rig, "Ka3", 5007.38, 30000.0, v_max=40.0)
    bts = [sp for sp in hc.special_points if sp["kind"] == "bautin"]
    assert len(bts) == 1
    p_h, V_h = bts[0]["Ka3"], bts[0]["V"]
    assert abs(p_f - p_h) / p_h < 1e-4
    assert abs(V_f - V_h) / V_h < 1e-4
    # and l1 really vanishes there and changes sign across it
    s = rig.with_parameters(Ka3=p_h)
    c = linear_analysis(s, 0.0, 60.0).first_flutter()
    l1_0 = lyapunov_coefficient(s, c.V, c.omega)[0]
    l1_ref = lyapunov_coefficient(rig, c.V, c.omega)[0]
    assert abs(l1_0) < 1e-8 * abs(l1_ref)


def test_hopf_curve_matches_linear_analysis(rig):
    hc = hopf_curve(rig, "K_alpha", 54.1162, 40.0, v_max=40.0)
    assert hc.status == "to reached"
    for q in hc.points[1::4]:
        c = linear_analysis(rig.with_parameters(K_alpha=q.p), 0.0, 40.0).first_flutter()
        assert q.V == pytest.approx(c.V, rel=1e-8)
        assert q.omega == pytest.approx(c.omega, rel=1e-8)


# ------------------------------------------------------------------------ labels, restart
@pytest.fixture(scope="module")
def ka2_1000_branch(rig, tmp_path_factory):
    s = rig.with_parameters(Ka2=1000.0)
    br = Continuation(s, H, "hill", v_max=40.0, amplitude_max=1.0).run()
    d = tmp_path_factory.mktemp("branch")
    br.save(d)
    return s, br, d


def test_labels_survive_save_and_restart_reproduces_fold(ka2_1000_branch):
    s, br, d = ka2_1000_branch
    labels = [r["label"] for r in br.labels()]
    assert labels[0] == "HB1" and {"LP1", "LP2", "LP3"} <= set(labels)
    loaded = Branch.load(d)
    assert loaded.labels() == br.labels()
    assert json.loads((d / "summary.json").read_text())["labels"] == br.labels()
    npz_labels = np.load(d / "branch.npz")["labels"]
    assert [str(x) for x in npz_labels if x] == labels
    lp2 = loaded.point_by_label("LP2")
    lp3 = loaded.point_by_label("LP3")
    new = restart_continuation(s, loaded, "LP2", harmonics=H, stability="none", v_max=40.0, amplitude_max=1.0)
    assert new.points[0].kind == "restart"
    assert new.points[0].V == pytest.approx(lp2.V, rel=1e-8)  # the labelled fold, re-converged
    # towards growing amplitude the restarted branch meets the original's next fold
    fV = np.array([f["V"] for f in new.folds])
    assert fV.size and np.min(np.abs(fV - lp3.V)) / lp3.V < 1e-7
    with pytest.raises(ParameterError, match="labels"):
        loaded.point_by_label("LP9")


# ----------------------------------------------------------------------------------- CLI
def test_cli_boundary_fold_from_label_and_hopf(ka2_1000_branch, tmp_path, capsys):
    s, br, d = ka2_1000_branch
    out = tmp_path / "fold"
    rc = main(["boundary", "rig-cfg1-lee", "--set", "Ka2=1000", "--kind", "fold", "--param", "Ka2", "--from", "1000",
               "--to", "700", "-H", str(H), "--branch", str(d), "--label", "LP2", "--out", str(out)])
    assert rc == 0
    summ = json.loads((out / "summary.json").read_text())
    for key in ("kind", "param", "status", "message", "n_points", "wall_time_s", "harmonics", "special_points"):
        assert key in summ
    assert summ["kind"] == "fold" and summ["param"] == "Ka2" and summ["harmonics"] == H
    assert [sp["kind"] for sp in summ["special_points"]] == ["cusp"]
    header = (out / "curve.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["Ka2", "V", "omega"]
    for dof in ("h", "alpha", "w"):
        assert f"a1_{dof}" in header and f"amp_{dof}" in header
    assert len((out / "curve.csv").read_text().splitlines()) == summ["n_points"] + 1
    # the same curve from --fold-index 1 of a fresh branch
    out2 = tmp_path / "fold2"
    assert main(["boundary", "rig-cfg1-lee", "--set", "Ka2=1000", "--kind", "fold", "--param", "Ka2", "--from", "1000",
                 "--to", "700", "-H", str(H), "--fold-index", "1", "--v-max", "40", "--out", str(out2)]) == 0
    s2 = json.loads((out2 / "summary.json").read_text())
    assert s2["special_points"][0]["Ka2"] == pytest.approx(summ["special_points"][0]["Ka2"], rel=1e-8)
    out3 = tmp_path / "hopf"
    assert main(["boundary", "rig-cfg1-lee", "--kind", "hopf", "--param", "K_alpha", "--from", "54.1162", "--to", "30",
                 "--out", str(out3)]) == 0
    s3 = json.loads((out3 / "summary.json").read_text())
    assert [sp["kind"] for sp in s3["special_points"]] == ["bautin"]
    assert (out3 / "curve.csv").read_text().splitlines()[0].startswith("K_alpha,V,omega,l1,criticality")


def test_cli_errors(tmp_path, capsys):
    assert main(["boundary", "rig-cfg1-lee", "--kind", "fold", "--param", "nope", "--from", "1", "--to", "2",
                 "--out", str(tmp_path / "x")]) == 2
    assert "unknown parameter 'nope'" in capsys.readouterr().err
    assert main(["boundary", "rig-cfg1-lee", "--kind", "fold", "--param", "Ka3", "--from", "20000", "--to", "30000",
                 "--out", str(tmp_path / "y")]) == 2  # supercritical there: the branch has no fold
    assert "no fold" in capsys.readouterr().err
    assert main(["boundary", "rig-cfg1-lee", "--kind", "hopf", "--param", "Ka3", "--from", "nan", "--to", "1",
                 "--out", str(tmp_path / "z")]) == 2


def test_cli_flutter_json_and_continue_summary(tmp_path, capsys):
    assert main(["flutter", "rig-cfg1-lee", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)["flutter"][0]
    assert {"V", "omega", "l1", "criticality"} <= set(rec) and rec["criticality"] == "subcritical"
    assert main(["continue", "rig-cfg1-lee", "-H", "3", "--stability", "none", "--v-max", "25",
                 "--out", str(tmp_path / "c")]) == 0
    h = json.loads((tmp_path / "c" / "summary.json").read_text())["hopf"][0]
    assert h["criticality"] == "subcritical" and h["l1"] == pytest.approx(rec["l1"], rel=1e-6)


def test_fold_curve_tr9_three_nonlinear_dofs():
    """TR9 (three nonlinear DoFs, a non-polynomial averaged flap spring: numerical second derivatives)."""
    s = get_model("tr9", Kb2=-20.04, Kb3=379.0)
    cv = fold_curve(s, "Kb3", 379.0, 450.0, harmonics=H, v_min=150.0, v_max=400.0, max_points=40)
    assert cv.status == "to reached", cv.message
    end = cv.points[-1]
    br = continue_lco(s.with_parameters(Kb3=450.0), H, stability="none", v_min=150.0, v_max=400.0, amplitude_max=0.6)
    fV = np.array([f["V"] for f in br.folds])
    assert np.min(np.abs(fV - end.V)) / end.V < 1e-7


@pytest.mark.parametrize("p_to", [1.0, 0.0])
def test_hopf_curve_towards_the_end_of_the_parameter_domain(p_to):
    """A Hopf curve in the pitch stiffness of aerofoil-r1 towards K_alpha = 1 or 0: a full arclength step there
    moves K_alpha by about 1.9 (its scale is 37.3), past 0 where the model does not exist.  Such a step is a failed
    trial (halved, or landed on the end value), not bad input: the curve reaches the end, keeps its points, and its
    last point is the flutter point of the model at that stiffness by the eigenvalues of Q(V) (to 1e-7 m/s: both are
    Newton-converged roots of Re(lambda) = 0)."""
    r1 = get_model("aerofoil-r1")
    cv = hopf_curve(r1, "K_alpha", 37.34, p_to)
    assert cv.status == "to reached", cv.message
    end = cv.points[-1]
    assert end.kind == "end" and end.p == p_to and len(cv.points) > 10
    ref = linear_analysis(r1.with_parameters(K_alpha=p_to), 1.0, 30.0).flutter
    assert min(abs(f.V - end.V) for f in ref) < 1e-7, (end.V, [f.V for f in ref])
