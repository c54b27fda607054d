"""Tabulated aerodynamics (#16): RFA fits, p-k cross-check, the 50-mode Goland-type example."""

import json

import numpy as np
import pytest

from flutterlab import get_model
from flutterlab.cli import main
from flutterlab.errors import ModelFileError
from flutterlab.linear import linear_analysis
from flutterlab.models import loads_model
from flutterlab.models.examples import example_path
from flutterlab.models.examples.generate import goland_text
from flutterlab.models.tabulated import (TabulatedGAF, minimum_state_fit, pk_flutter, read_gaf, roger_fit)

K = np.array([0.0, 0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0])


def _rational(n, lags, rng):
    A = rng.standard_normal((3 + len(lags), n, n))
    p = 1j * K
    Q = A[0] + p[:, None, None] * A[1] + (p ** 2)[:, None, None] * A[2]
    for g, Al in zip(lags, A[3:]):
        Q = Q + (p / (p + g))[:, None, None] * Al
    return A, Q


def test_roger_recovers_an_exact_rational_function():
    """Tables generated from Roger's form with the same lags: coefficients back to rounding."""
    lags = [0.1, 0.4, 0.9]
    A, Q = _rational(5, lags, np.random.default_rng(3))
    fit = roger_fit(TabulatedGAF(K, Q, 1.0), lags)
    np.testing.assert_allclose(fit.A, A[:3], atol=1e-8)
    np.testing.assert_allclose(fit.lag_matrices, A[3:], atol=1e-8)
    assert fit.error.shape == (5, 5) and fit.error.max() < 1e-9


def test_minimum_state_recovers_a_low_rank_lag_term():
    """Tables from a minimum-state form (rank-2 lag part): the fit error per entry falls below 1e-6."""
    rng = np.random.default_rng(4)
    n, lags = 6, np.array([0.2, 0.7])
    A = rng.standard_normal((3, n, n))
    Dm, Em = rng.standard_normal((n, 2)), rng.standard_normal((2, n))
    p = 1j * K
    G = p[:, None] / (p[:, None] + lags[None])
    Q = A[0] + p[:, None, None] * A[1] + (p ** 2)[:, None, None] * A[2] + np.einsum("il,kl,lj->kij", Dm, G, Em)
    fit = minimum_state_fit(TabulatedGAF(K, Q, 1.0), lags, iterations=3000, tol=1e-15)
    assert fit.error.max() < 1e-6
    np.testing.assert_allclose(fit.evaluate(0.6), (A[0] + 0.6j * A[1] - 0.36 * A[2]
                                                   + Dm @ np.diag(0.6j / (0.6j + lags)) @ Em)[None], atol=1e-5)


@pytest.fixture(scope="module")
def goland_pk():
    """p-k on the shipped tables (the independent reference): flutter near Goland's 137 m/s."""
    z = np.load(example_path("goland-modal").with_suffix(".npz"))
    gaf = TabulatedGAF(z["k"], z["Q"], 0.9144)
    res = pk_flutter(z["M"], z["D"], z["K"], gaf, 1.225, 110.0, 170.0, n_speeds=7, n_modes=3)
    assert len(res.flutter) == 1
    return res.flutter[0]


@pytest.mark.parametrize("method", ["minimum_state", "roger"])
def test_50_mode_state_space_flutter_matches_pk(goland_pk, method):
    """Done-when of #16: the 50-mode model with GAFs at 8 reduced frequencies flutters within 0.5 % of
    p-k on the same tables (measured: 0.06 % for both fits).  p-k itself reproduces the published
    Goland wing (137 m/s, 70.7 rad/s; Theodorsen strip theory) to 0.2 % / 1 %."""
    assert goland_pk["V"] == pytest.approx(137.0, rel=0.01)
    assert goland_pk["omega"] == pytest.approx(70.7, rel=0.02)
    s = loads_model(goland_text(method), base_dir=example_path("goland-modal").parent)
    assert s.n_dof == 50 and s.n_state == 100 + (6 if method == "minimum_state" else 200)
    fit = s.metadata["tabulated"]["rfa"]
    assert fit.error.shape == (50, 50) and np.all(np.isfinite(fit.error))
    la = linear_analysis(s, 1.0, 250.0)
    assert len(la.onsets) == 1
    c = la.onsets[0]
    assert c.V == pytest.approx(goland_pk["V"], rel=5e-3)
    assert c.omega == pytest.approx(goland_pk["omega"], rel=5e-3)


def test_csv_tables_equal_npz_tables(tmp_path):
    rng = np.random.default_rng(5)
    _, Q = _rational(3, [0.3], rng)
    files = []
    for j, q in enumerate(Q):
        f = tmp_path / f"q{j}.csv"
        np.savetxt(f, np.hstack([q.real, q.imag]), delimiter=",", header="Re | Im", fmt="%.17g")
        files.append(f)
    np.savez(tmp_path / "q.npz", k=K, Q=Q)
    a = read_gaf(tmp_path / "q.npz", reference_length=0.5)
    b = read_gaf(csv_files=files, reduced_frequencies=K, reference_length=0.5)
    np.testing.assert_array_equal(a.Q, b.Q)
    text = f"""format_version = 2
name = "csv"
dofs = ["a", "b", "c"]
[tabulated]
M = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]
D = [[0.0, 0, 0], [0, 0.0, 0], [0, 0, 0.0]]
K = [[100.0, 0, 0], [0, 400.0, 0], [0, 0, 900.0]]
gaf_csv = {json.dumps([f.name for f in files])}
reduced_frequencies = {K.tolist()}
reference_length = 0.5
density = 1.2
method = "roger"
lags = [0.3]
"""
    s = loads_model(text, base_dir=tmp_path)
    assert s.aero_states == ("w1_a", "w1_b", "w1_c")
    inline = text.replace(f"gaf_csv = {json.dumps([f.name for f in files])}\n",
                          f"Q_real = {Q.real.tolist()}\nQ_imag = {Q.imag.tolist()}\n")
    np.testing.assert_allclose(loads_model(inline).Q(20.0), s.Q(20.0))
    with pytest.raises(ModelFileError, match="gaf_csv"):
        loads_model(text)  # relative files need the model's folder
    (tmp_path / "q1.csv").write_text("1,2,3\n")
    with pytest.raises(ModelFileError, match=r"gaf_csv\[1\]"):
        loads_model(text, base_dir=tmp_path)


def test_goland_lco_branch_from_the_cli(tmp_path, capsys):
    """The 50-mode tabulated model's LCO branch (cubic stiffness on q2) runs from the CLI."""
    out = tmp_path / "g"
    assert main(["continue", "example:goland-modal", "-H", "3", "--stability", "none", "--max-points", "12",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Hopf: V = 136.86" in text and "m/s" in text
    summ = json.loads((out / "summary.json").read_text())
    assert summ["n_points"] == 12 and summ["units"]["system"] == "SI"


def test_example_models_list():
    s = get_model("example:goland-modal")
    assert s.nonlinear_dofs == ("q2",) and s.speed_range == (1.0, 250.0)


def test_flutter_cli_reports_fit_error_and_pk(capsys):
    assert main(["flutter", "example:goland-modal", "--v-min", "120", "--v-max", "150", "--pk", "--pk-speeds", "4",
                 "--pk-modes", "2", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["rfa"]["method"] == "minimum_state" and np.array(rec["rfa"]["entry_error"]).shape == (50, 50)
    assert rec["pk"][0]["V"] == pytest.approx(rec["flutter"][0]["V"], rel=5e-3)
    assert main(["flutter", "example:lpw-airfoil", "--pk"]) == 2  # no tables: a clear error


def test_tabulated_model_lco_matches_time_integration():
    """A 4-mode Goland-type model, Roger RFA (4 lags, 16 aerodynamic states), cubic stiffness on q2:
    the HBM LCO (H = 9) at 2 % above flutter against the periodic orbit of the state-space ODE
    found by shooting (DOP853): amplitudes of q1, q2 to 1e-4."""
    from flutterlab.continuation import Continuation
    from flutterlab.models.examples.goland import goland_modal
    from flutterlab.timedomain import find_periodic_orbit

    M, D, K, k, Q, _ = goland_modal(4, n_el=12)
    f = lambda a: json.dumps(np.asarray(a).tolist())  # noqa: E731
    text = f"""format_version = 2
name = "goland-4"
dofs = ["q1", "q2", "q3", "q4"]
speed_range = [100.0, 200.0]
[parameters]
density = 1.225
[tabulated]
M = {f(M)}
D = {f(D)}
K = {f(K)}
reduced_frequencies = {f(k)}
Q_real = {f(Q.real)}
Q_imag = {f(Q.imag)}
reference_length = 0.9144
method = "roger"
lags = [0.1, 0.3, 0.6, 1.0]
[[nonlinearity]]
dof = "q2"
kind = "polynomial"
powers = [3]
coefficients = [2.0e5]
"""
    s = loads_model(text)
    assert s.n_state == 8 + 16
    cont = Continuation(s, 9, "none", max_points=60)
    cont.run()
    Vf = cont.branch.hopf[0]["V"]
    pt = cont.points_at_speed(1.02 * Vf)[0]
    X0 = pt.states[0] + pt.states[1::2].sum(axis=0)
    orbit = find_periodic_orbit(s, 1.02 * Vf, X0, 2 * np.pi / pt.omega)
    for j, dof in enumerate(s.dofs[:2]):
        assert pt.measures["amp"][j] == pytest.approx(orbit.amplitude(dof), rel=1e-4)


def test_goland_lco_branch_with_two_nonlinear_dofs_from_the_cli(tmp_path, capsys):
    import shutil

    src = example_path("goland-modal")
    shutil.copy(src.with_suffix(".npz"), tmp_path / "goland-modal.npz")
    text = src.read_text() + '\n[[nonlinearity]]\ndof = "q1"\nkind = "polynomial"\npowers = [3]\ncoefficients = [5.0e4]\n'
    (tmp_path / "g2.toml").write_text(text)
    out = tmp_path / "b"
    assert main(["continue", str(tmp_path / "g2.toml"), "-H", "3", "--stability", "none", "--max-points", "8",
                 "--out", str(out)]) == 0
    summ = json.loads((out / "summary.json").read_text())
    assert summ["nonlinear_dofs"] == ["q2", "q1"] and summ["n_points"] == 8
