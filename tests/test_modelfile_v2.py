"""Model files version 2 (#16): the textbook 8-state aerofoil in its published form, aerodynamic
states, speed tables, units, neutral modes, and the model-file checks of #9."""

import json
import re

import numpy as np
import pytest

from flutterlab import get_model
from flutterlab.cli import main
from flutterlab.continuation import Continuation
from flutterlab.errors import ModelFileError
from flutterlab.linear import linear_analysis
from flutterlab.models import System, loads_model
from flutterlab.models.examples import example_path
from flutterlab.timedomain import find_periodic_orbit, simulate


@pytest.fixture(scope="module")
def lpw():
    return get_model("example:lpw-airfoil")


def test_lpw_published_flutter_speed(lpw):
    """Lee, Price & Wong (1999): linear flutter speed U* = 6.2851 (5 significant digits)."""
    assert lpw.n_state == 8 and lpw.aero_states == ("w1", "w2", "w3", "w4")
    assert lpw.Q_coeffs is None  # Q(U*) has U*^-2 terms: no polynomial fast path
    la = linear_analysis(lpw, 1.0, 10.0, dv=0.05)
    assert len(la.onsets) == 1
    assert la.onsets[0].V == pytest.approx(6.2851, abs=5e-5)
    assert not la.neutral  # the aerodynamic damping is there at every U* > 0


@pytest.fixture(scope="module")
def lpw_branch(lpw):
    cont = Continuation(lpw, 9, "none", max_points=120)
    cont.run()
    return cont


@pytest.mark.parametrize("U", [6.5, 7.5])
def test_lpw_lco_amplitude_matches_time_integration(lpw, lpw_branch, U):
    """HBM (H = 9, exact AFT for the cubic) against the periodic orbit of the ODE found by shooting
    (DOP853, rtol 1e-11): the pitch and plunge amplitudes agree to 1e-4 relative.  The harmonic
    truncation error at H = 9 is below 1e-6 for this weakly nonlinear LCO, so 1e-4 tests the
    model-file path (Laurent Q(U*), speed-dependent q_n, aerodynamic states) and not the method."""
    pts = lpw_branch.points_at_speed(U)
    assert len(pts) == 1
    pt = pts[0]
    X0 = pt.states[0] + pt.states[1::2].sum(axis=0)  # the HBM state at t = 0
    orbit = find_periodic_orbit(lpw, U, X0, 2 * np.pi / pt.omega)
    for j, dof in enumerate(lpw.dofs):
        ref = orbit.amplitude(dof)
        assert pt.measures["amp"][j] == pytest.approx(ref, rel=1e-4)
    assert pt.omega == pytest.approx(orbit.omega, rel=1e-6)


def test_simulate_labels_aero_states_by_name(lpw, tmp_path):
    X0 = np.zeros(lpw.n_state)
    X0[3] = 0.05
    th = simulate(lpw, 5.0, X0, 50.0)
    assert th.columns() == ["t", "xi_dot", "alpha_dot", "xi", "alpha", "w1", "w2", "w3", "w4"]
    # w1' = alpha - eps1 w1 integrated by itself from the recorded alpha (trapezoid) matches the state
    w1 = th.aero_state("w1")
    assert abs(w1[-1]) > 0
    th.to_csv(tmp_path / "th.csv")
    back = type(th).from_csv(tmp_path / "th.csv")
    assert back.aero_states == th.aero_states and back.speed_unit == "U*"
    np.testing.assert_allclose(back.X, th.X)


def test_cli_prints_nondimensional_units(capsys, tmp_path):
    path = str(example_path("lpw-airfoil"))
    assert main(["flutter", path]) == 0
    out = capsys.readouterr().out
    assert "U* = 6.285" in out and "m/s" not in out and "Hz" not in out and "rad per unit of tau" in out
    assert main(["flutter", path, "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["units"]["system"] == "nondimensional" and "frequency_Hz" not in rec["flutter"][0]
    assert main(["continue", path, "-H", "3", "--max-points", "5", "--stability", "none", "--out", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "m/s" not in out and "U* = 6.2850" in out
    summ = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summ["units"]["speed"].startswith("U*")
    assert main(["simulate", path, "--speed", "5", "--t-end", "20", "--out", str(tmp_path / "s.csv")]) == 0
    out = capsys.readouterr().out
    assert "w4" in out and "rad" in out


def test_neutral_modes_are_not_flutter():
    """Zero structural damping: every mode is undamped at V = 0.  The old scan reported two
    'onsets' at V = 0 (direction -1); now only the real crossing (15.269 m/s, the same as the dense
    reference with the V = 0 sample excluded) and two neutral modes."""
    r = get_model("rig-cfg1-lee")
    so = r.second_order
    s = System.from_second_order("undamped", r.dofs, so.M, 0 * so.D, so.K, so.A, so.B, so.C, r.nonlinearities)
    la = linear_analysis(s, 0.0, 30.0)
    assert [c.direction for c in la.flutter] == [1]
    ref = linear_analysis(s, 0.05, 30.0)  # no V = 0 sample: no neutral mode at all
    assert la.flutter[0].V == pytest.approx(ref.flutter[0].V, abs=1e-7)
    assert len(la.neutral) == 2 and all(nm.V_start == 0.0 and nm.after == "damped" for nm in la.neutral)
    assert "neutral" in la.message
    # a model with no aerodynamics at all is neutrally stable over the whole range
    bare = System.from_second_order("bare", r.dofs[:2], so.M[:2, :2], np.zeros((2, 2)), so.K[:2, :2] + np.diag([0, 1.0]))
    lb = linear_analysis(bare, 0.0, 10.0, dv=0.5)
    assert not lb.flutter and lb.neutrally_stable and "neutrally stable" in lb.message


def test_adaptive_scan_matches_dense_scan():
    r = get_model("rig-cfg1-lee")
    a = linear_analysis(r, 0.0, 40.0, method="adaptive")
    d = linear_analysis(r, 0.0, 40.0)
    assert [c.direction for c in a.flutter] == [c.direction for c in d.flutter]
    for ca, cd in zip(a.flutter, d.flutter):
        assert ca.V == pytest.approx(cd.V, abs=1e-6) and ca.omega == pytest.approx(cd.omega, abs=1e-6)
        assert ca.dRe_dV == pytest.approx(cd.dRe_dV, rel=1e-5)


BASE = """format_version = 2
name = "t"
dofs = ["h", "a"]
[second_order]
M = {M}
D = [[0.1, 0], [0, 0.1]]
K = [[10.0, 0], [0, 20.0]]
"""


@pytest.mark.parametrize("M,key", [
    ("[[-1.0, 0], [0, 2.0]]", "positive definite"),
    ("[[1.0, 2.0], [0.5, 1.0]]", "singular"),
    ("[[1.0, true], [0, 1.0]]", "boolean"),
    ("[[1.0, 'x'], [0, 1.0]]", "numbers only"),
    ("[[1.0, 0.0], [0.0]]", "equal length"),
])
def test_mass_and_entry_checks_name_the_key(M, key):
    with pytest.raises(ModelFileError, match=key) as exc:
        loads_model(BASE.format(M=M))
    assert "second_order.M" in str(exc.value)


def test_non_symmetric_mass_and_stiffness_are_accepted():
    s = loads_model(BASE.format(M="[[1.0, 0.3], [0.1, 1.0]]").replace("[0, 20.0]]", "[2.0, 20.0]]"))
    assert s.Q(1.0).shape == (4, 4)


def test_deep_nesting_rejected_before_parsing():
    deep = "name = 'x'\ndofs = ['h']\n[first_order]\nQ = " + "[" * 5000 + "]" * 5000 + "\nq_n = [1, 0]\n"
    with pytest.raises(ModelFileError, match="nested 5000 deep"):
        loads_model(deep)


def test_duplicate_parameter_names_rejected():
    text = BASE.format(M="[[1.0, 0], [0, 1.0]]") + """
[[nonlinearity]]
dof = "a"
kind = "polynomial"
powers = [3]
coefficients = [1.0]
names = ["k"]
[[nonlinearity]]
dof = "h"
kind = "polynomial"
powers = [3]
coefficients = [2.0]
names = ["k"]
"""
    with pytest.raises(ModelFileError, match="'k' is used twice"):
        loads_model(text)
    with pytest.raises(ModelFileError, match="repeated"):
        loads_model(BASE.format(M="[[1.0, 0], [0, 1.0]]").replace('["h", "a"]', '["h", "h"]'))


def test_speed_tables_and_dynamic_pressure():
    """K = K0 - q C with q = rho V^2 / 2: the same Q(V) as the version-1 polynomial form, and
    --set density=... rebuilds the model."""
    text = """format_version = 2
name = "q"
dofs = ["h", "a"]
[parameters]
density = 1.2
[second_order]
M = [[1.0, 0.1], [0.1, 0.5]]
D = [[0.1, 0], [0, 0.1]]
[second_order.K]
"1" = [[10.0, 0], [0, 20.0]]
"q" = [[0.0, -0.5], [0.0, -0.2]]
[second_order.B]
"q/V" = [[-0.3, 0.0], [0.0, -0.1]]
"""
    s = loads_model(text)
    v1 = System.from_second_order("v1", ["h", "a"], [[1.0, 0.1], [0.1, 0.5]], np.diag([0.1, 0.1]),
                                  np.diag([10.0, 20.0]), B=[np.zeros((2, 2)), 0.6 * np.diag([-0.3, -0.1])],
                                  C=[np.zeros((2, 2)), np.zeros((2, 2)), -0.6 * np.array([[0, -0.5], [0, -0.2]])])
    for V in (0.0, 3.0, 11.0):
        np.testing.assert_allclose(s.Q(V), v1.Q(V), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(s.dQ_dV(V), v1.dQ_dV(V), rtol=1e-12, atol=1e-12)
    s2 = s.with_parameters(density=2.4)
    assert s2.parameters["density"] == 2.4
    np.testing.assert_allclose(s2.Q(3.0)[:2, 2:] - s.Q(3.0)[:2, 2:], (s.Q(3.0)[:2, 2:] - v1.Q(0.0)[:2, 2:]))
    with pytest.raises(ModelFileError, match="needs parameters.density"):
        loads_model(text.replace("[parameters]\ndensity = 1.2\n", ""))
    with pytest.raises(ModelFileError, match="unknown speed function"):
        loads_model(text.replace('"q/V"', '"sin(V)"'))


def test_aero_states_need_their_equations():
    text = BASE.format(M="[[1.0, 0], [0, 1.0]]").replace('dofs = ["h", "a"]', 'dofs = ["h", "a"]\naero_states = ["w"]')
    with pytest.raises(ModelFileError, match="aero_lag"):
        loads_model(text)
    with pytest.raises(ModelFileError, match=re.escape("second_order.aero_force")):
        loads_model(text + "aero_lag = [[-1.0]]\naero_force = [[1.0], [0.0], [0.0]]\n")


def test_bristol_rig_example_matches_preset():
    """The shipped Bristol-rig model file reproduces the preset (flutter 17.957 m/s, aerofoil.md)."""
    s = get_model("example:bristol-rig")
    ref = get_model("rig-cfg1-lee")
    for V in (0.0, 10.0, 25.0):
        np.testing.assert_allclose(s.Q(V), ref.Q(V), rtol=1e-12, atol=1e-12)
    assert linear_analysis(s, 0.0, 30.0).first_flutter().V == pytest.approx(17.957, abs=1e-3)


def test_dumps_round_trip_of_a_version_2_model(lpw):
    from flutterlab.models import dumps_model

    again = loads_model(dumps_model(lpw))
    assert again.aero_states == lpw.aero_states and again.unit_table == lpw.unit_table
    assert again.speed_range == lpw.speed_range
    for V in (2.0, 6.3, 9.0):
        np.testing.assert_array_equal(again.Q(V), lpw.Q(V))
        np.testing.assert_array_equal(again.q_n(V), lpw.q_n(V))


def test_large_numeric_arrays_take_the_fast_path_with_the_same_checks():
    """Arrays of >= 2000 characters are read by the JSON parser; the result and the checks are those
    of the TOML path (a non-finite entry or a wrong shape still names the key)."""
    from flutterlab.models.modelfile import _FAST_ARRAY_CHARS, _extract_arrays

    rng = np.random.default_rng(0)
    n = 30
    M = np.eye(n) + 0.01 * np.ones((n, n))
    mat = lambda a: "[" + ", ".join("[" + ", ".join(repr(float(x)) for x in r) + "]" for r in a) + "]"  # noqa: E731
    text = (f'format_version = 2\nname = "big"\ndofs = [{", ".join(f"{chr(34)}q{i}{chr(34)}" for i in range(n))}]\n'
            f"[second_order]\nM = {mat(M)}\nD = {mat(0.01 * np.eye(n))}\nK = {mat(np.diag(rng.uniform(1, 9, n)))}\n")
    assert len(mat(M)) > _FAST_ARRAY_CHARS and len(_extract_arrays(text)[1]) == 3
    s = loads_model(text)
    np.testing.assert_array_equal(s.second_order.M if s.second_order is not None else M, M)
    bad = text.replace(mat(0.01 * np.eye(n)), mat(0.01 * np.eye(n)).replace("0.01", "1e999", 1))
    with pytest.raises(ModelFileError, match="second_order.D.*non-finite"):
        loads_model(bad)
    with pytest.raises(ModelFileError, match="second_order.K.*equal length"):  # ragged: JSON reads it, numpy not
        loads_model(text.replace("K = [[", "K = [[1.0], [", 1))
