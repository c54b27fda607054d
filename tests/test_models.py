"""Models: presets, nonlinearities, TOML model files and their errors (DEVELOPERS.md "Errors")."""

import re

import numpy as np
import pytest

from flutterlab import get_model, list_presets, load_model
from flutterlab.errors import ModelFileError, ParameterError, ShapeError
from flutterlab.models import Freeplay, Polynomial, System, UserNonlinearity, dumps_model, loads_model

ISSUE_FILE = """
name = "my-aerofoil"
dofs = ["h", "alpha"]
[first_order]
Q = [{Q0}, {Q1}, {Q2}]
q_n = [0.55, -75.8, 0.0, 0.0]
[[nonlinearity]]
dof = "alpha"
kind = "polynomial"
powers = [2, 3]
coefficients = [250.0, 7500.0]
"""


def _issue_text():
    s = get_model("aerofoil-r1", K_alpha=37.547)
    Q = s.Q_coeffs
    fmt = lambda a: "[" + ", ".join("[" + ", ".join(repr(float(x)) for x in row) + "]" for row in a) + "]"
    return ISSUE_FILE.format(Q0=fmt(Q[0]), Q1=fmt(Q[1]), Q2=fmt(Q[2]) if len(Q) > 2 else fmt(0 * Q[0]))


def test_presets_exist_with_dof_names():
    names = list_presets()
    for n in ["rig-cfg1", "rig-cfg2", "rig-cfg1-lee", "rig-cfg2-lee", "rig-cfg1-2dof", "rig-cfg2-lee-2dof", "aerofoil-r1"]:
        assert n in names
    assert get_model("rig-cfg1").dofs == ("h", "alpha", "w")
    assert get_model("rig-cfg1-2dof").dofs == ("h", "alpha")
    lee = get_model("rig-cfg1-lee")
    assert lee.nonlinear_parameters == {"Ka2": 750.67, "Ka3": 5007.38}
    assert get_model("rig-cfg1-lee", Ka3=1.0).nonlinear_parameters["Ka3"] == 1.0


def test_issue_first_order_file_loads_and_matches(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text(_issue_text())
    m = load_model(p)
    assert m.dofs == ("h", "alpha") and m.nonlinear_dofs == ("alpha",)
    ref = get_model("aerofoil-r1", K_alpha=37.547)
    assert np.allclose(m.Q(30.0), ref.Q(30.0))
    assert get_model(str(p)).name == "my-aerofoil"
    # round trip through dumps_model
    again = loads_model(dumps_model(m))
    assert np.allclose(again.Q(12.0), m.Q(12.0)) and again.nonlinear_parameters == m.nonlinear_parameters


def test_second_order_file_matches_preset():
    ref = get_model("rig-cfg1-lee-2dof")
    text = dumps_model(ref)
    m = loads_model(text)
    for V in (0.0, 10.0, 20.0):
        assert np.allclose(m.Q(V), ref.Q(V), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("text,key", [
    ("name = 'x'\ndofs = ['h']\n[first_order]\nQ = [[[0, 1], [1]]]\nq_n = [1, 0]", "Q[0]"),
    ("name = ", "TOML"),
    ("name = 'x'\ndofs = ['a']", "first_order"),
    ("name = 'x'\ndofs = ['h']\n[first_order]\nQ = [[[0, 1], [1, 0]]]\nq_n = [1, 0, 0]\n"
     "[[nonlinearity]]\ndof='h'\nkind='polynomial'\npowers=[3]\ncoefficients=[1.0]", "q_n"),
    ("name = 'x'\ndofs = ['h']\n[first_order]\nQ = [[[0, 1], [1, 0]]]\nq_n = [1, 0]\n"
     "[[nonlinearity]]\ndof='q'\nkind='polynomial'\npowers=[3]\ncoefficients=[1.0]", "dof"),
    ("name = 'x'\ndofs = ['h']\n[first_order]\nQ = [[[0, 1], [1, 0]]]\nq_n = [1, 0]\n"
     "[[nonlinearity]]\ndof='h'\nkind='magic'", "kind"),
    ("name = 'x'\ndofs = ['h', 'a']\n[second_order]\nM = [[1, 2], [0.5, 1]]\nD = [[0, 0], [0, 0]]\n"
     "K = [[1, 0], [0, 1]]\nA = []\nB = []\nC = []", "M"),
])
def test_malformed_model_files_name_the_key(text, key):
    with pytest.raises(ModelFileError, match=re.escape(key)):
        loads_model(text)


def test_missing_model_file():
    with pytest.raises(ModelFileError, match="not found"):
        load_model("/nonexistent/model.toml")


def test_nonlinearity_derivatives_against_finite_differences():
    x = np.linspace(-0.3, 0.3, 61)[None]
    h = 1e-7
    for nl in [Polynomial("alpha", (2, 3, 5), (750.0, -5000.0, 2e4)),
               Freeplay("alpha", 0.0175, 37.34),
               UserNonlinearity(("alpha",), lambda x: np.sinh(x), lambda x: np.cosh(x)[None], {}, None, "sinh")]:
        num = (nl.force(x + h) - nl.force(x - h)) / (2 * h)
        mask = np.abs(np.abs(x) - 0.0175) > 1e-5  # away from the freeplay kinks
        assert np.allclose(nl.jacobian(x)[0][mask], num[mask], rtol=1e-6, atol=1e-6)


def test_bad_parameters_raise():
    rig = get_model("rig-cfg1-lee")
    with pytest.raises(ParameterError, match="finite"):
        rig.with_parameters(Ka3=float("nan"))
    with pytest.raises(ParameterError, match="unknown parameter"):
        rig.with_parameters(Kb9=1.0)
    with pytest.raises(ParameterError, match="gap"):
        Freeplay("alpha", -0.1, 10.0)
    with pytest.raises(ShapeError):
        System.from_first_order("bad", ("h",), [np.zeros((3, 3))], np.zeros(2))
    with pytest.raises(ParameterError):
        System.from_first_order("bad", ("h",), [np.array([[0, 1], [np.inf, 0]])], np.zeros(2))


@pytest.mark.parametrize("name", ["rig-cfg1-lee", "rig-cfg1-lee-2dof", "aerofoil-r1"])
def test_q_many_is_q_speed_by_speed(name):
    """System.Q_many (the linear analysis's stack of Q(V): Horner's rule on all speeds at once for polynomial Q)
    equals Q at each speed bit for bit, so the speed scan's eigenvalues are those of Q(V)."""
    s = get_model(name)
    assert s.Q_coeffs is not None  # the polynomial path is the one under test
    Vs = np.linspace(1.0, 30.0, 17)
    many = s.Q_many(Vs)
    assert many.shape == (Vs.size, s.n_state, s.n_state)
    assert np.array_equal(many, np.array([s.Q(float(V)) for V in Vs]))
