"""Honest posteriors (issue #14): exact symmetries, mirroring, every mode kept, ArviZ output,
"not converged" status.

The two-mode problem is closed form: a "branch" ``V(A; a, b) = 15 + g(a, b) + 40 A`` (m/s, A in m) with
``g = min(|theta - c1|^2 / r1^2, |theta - c2|^2 / r2^2)`` and noise-free data ``V = 15 + 40 A``; the
likelihood depends on theta through g only, ``exp(-N g^2 / 2 sigma^2)``, so each well carries mass in
proportion to its area, ``r_k^2`` (the integrand of well k is that of well 1 scaled by r_k / r1 in
both directions): masses 0.35^2 / (0.35^2 + 0.25^2) = 0.662 and 0.338, for any width sigma small
enough that the posterior stays inside the wells (here its radius is ~0.2 r_k, the wells 1.35 apart).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from flutterlab.execution import get_executor
from flutterlab.identify import Identification, IdentificationResult, Observations
from flutterlab.identify.modes import BoxUnion, allocate, find_modes
from flutterlab.identify.symmetry import find_symmetries, fundamental_box, mirror
from flutterlab.inference import Posterior

def _closed_form():
    # one definition of the two wells and their closed-form "branch", shared with the script that
    # recorded tests/data/identify_reference.json from them (bench/make_identify_reference.py)
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "bench" / "make_identify_reference.py"
    spec = importlib.util.spec_from_file_location("make_identify_reference", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_CF = _closed_form()
C1, R1, C2, R2 = _CF.C1, _CF.R1, _CF.C2, _CF.R2
MASS1 = R1 ** 2 / (R1 ** 2 + R2 ** 2)
two_well_branch = _CF.two_well_branch  # closed-form stand-in for an HBM run (the keys of identify.runs.hbm_branch)


def _two_mode_obs():
    A = np.array([0.01, 0.018, 0.026, 0.034, 0.042])
    return Observations(V=15.0 + 40.0 * A, amplitude=A, stable=np.ones(5, bool), dof="h")


@pytest.mark.parametrize("method", ["idb", "pidb"])
def test_two_modes_found_with_their_masses(method):
    ident = Identification("rig-cfg1", "h", ("Ka2", "Ka3"), {"Ka2": (-1, 1), "Ka3": (-1, 1)}, _two_mode_obs(),
                           method=method, sigma=0.05, seed=1, executor=get_executor("serial"),
                           run_function=two_well_branch, mirror=False, stability_weight=0.0, v_max=40.0,
                           n_increment=20, n_validation=20, max_train=120, max_iterations=4)
    res = ident.run()
    s = res.summary()
    modes = s["modes"]
    assert len(modes) == 2, modes
    m1 = next(m for m in modes if m["mean"]["Ka2"] > 0)
    m2 = next(m for m in modes if m["mean"]["Ka2"] < 0)
    assert abs(m1["mass"] - MASS1) < 0.05 and abs(m2["mass"] - (1 - MASS1)) < 0.05, (m1["mass"], m2["mass"])
    # each mode's mean lies in its own well (within 0.3 r of the centre)
    assert np.hypot(m1["mean"]["Ka2"] - C1[0], m1["mean"]["Ka3"] - C1[1]) < 0.3 * R1
    assert np.hypot(m2["mean"]["Ka2"] - C2[0], m2["mean"]["Ka3"] - C2[1]) < 0.3 * R2
    # the later iterations trained in a box per mode
    assert any(len(r.boxes) == 2 for r in res.records[1:])


def test_find_modes_separates_and_merges():
    g = np.random.default_rng(0)
    a = g.normal([0.0, 0.0], 0.05, (700, 2))
    b = g.normal([1.0, 1.0], 0.05, (300, 2))
    post = Posterior(samples=np.vstack([a, b]), names=("x", "y"))
    modes = find_modes(post, [-0.5, -0.5], [1.5, 1.5])
    assert [round(m.mass, 2) for m in modes] == [0.7, 0.3]
    # one curved ridge stays one mode
    t = g.uniform(0, np.pi, 2000)
    ridge = np.c_[np.cos(t), np.sin(t)] + g.normal(0, 0.02, (2000, 2))
    assert len(find_modes(Posterior(samples=ridge), [-1.2, -0.2], [1.2, 1.2])) == 1


def test_box_union_prior():
    u = BoxUnion([([0, 0], [1, 1]), ([0.5, 0.5], [2, 2])])
    assert u.volume() == pytest.approx(1 + 2.25 - 0.25)
    x = u.sample(20000, np.random.default_rng(1))
    assert np.all(u.contains(x))
    # uniform on the union: the overlap [0.5, 1]^2 holds 0.25 / 3 of the draws (binomial 4 sigma)
    f = np.mean(np.all((x >= 0.5) & (x <= 1), axis=1))
    assert abs(f - 0.25 / 3) < 4 * math.sqrt(0.25 / 3 * (1 - 0.25 / 3) / 20000)
    assert allocate(20, [0.7, 0.3], 2) == [14, 6]


def test_symmetries_of_presets():
    rep = find_symmetries("rig-cfg1", ("Ka2", "Ka3"))
    assert [s.to_dict()["map"] for s in rep.symmetries] == [{"Ka2": "-Ka2"}]
    # Ka2 fixed at a non-zero value: no symmetry of Ka3 alone
    assert not find_symmetries("rig-cfg1", ("Ka3",)).symmetries
    # a signed measure breaks it
    assert not find_symmetries("rig-cfg1", ("Ka2", "Ka3"), measure="max").symmetries
    # TR9: odd force (Kb2 beta^3 + Kb3 beta^5), no parameter map; found by the numerical check
    rep = find_symmetries("tr9", ("Kb2", "Kb3"))
    assert not rep.symmetries and "identifiable" in rep.notes[0]


def test_symmetry_of_a_user_nonlinearity_is_checked_on_an_lco():
    from flutterlab.models import UserNonlinearity, get_model

    base = get_model("rig-cfg1")
    user = UserNonlinearity(("alpha",), lambda x, c2, c3: c2 * x ** 2 + c3 * x ** 3,
                            lambda x, c2, c3: 2 * c2 * x + 3 * c3 * x ** 2, {"c2": 650.0, "c3": 3700.0}, 3)
    sysm = base.with_nonlinearities([user])
    rep = find_symmetries(sysm, ("c2", "c3"), lco_options={"harmonics": 3, "dof": "h"})
    assert [s.to_dict()["map"] for s in rep.symmetries] == [{"c2": "-c2"}]
    assert rep.symmetries[0].check == "numerical" and rep.symmetries[0].max_rel_difference < 1e-7


def test_mirror_counts_an_asymmetric_prior():
    sym = find_symmetries("rig-cfg1", ("Ka2", "Ka3")).symmetries[0]
    lo, hi, j0 = fundamental_box([-200, 0], [1000, 10], sym)
    assert j0 == 0 and lo[0] == 0 and hi[0] == 1000
    g = np.random.default_rng(2)
    x = np.c_[g.uniform(0, 1000, 4000), g.uniform(0, 10, 4000)]
    full, factor = mirror(Posterior(samples=x, names=("Ka2", "Ka3")), sym, [-200, 0], [1000, 10])
    # uniform likelihood: P(Ka2 < 0) = 200 / 1200 of the prior
    p_neg = full.weights @ (full.samples[:, 0] < 0)
    assert p_neg == pytest.approx(200 / 1200, abs=0.02)
    full, _ = mirror(Posterior(samples=x, names=("Ka2", "Ka3")), sym, [-1000, 0], [1000, 10])
    assert full.weights @ (full.samples[:, 0] < 0) == pytest.approx(0.5, abs=1e-12)


@pytest.fixture(scope="module")
def two_mode_result(tmp_path_factory):
    ident = Identification("rig-cfg1", "h", ("Ka2", "Ka3"), {"Ka2": (-1, 1), "Ka3": (-1, 1)}, _two_mode_obs(),
                           method="sdb", sigma=0.05, seed=1, executor=get_executor("serial"),
                           run_function=two_well_branch, stability_weight=0.0, v_max=40.0, n_increment=20,
                           n_validation=10, max_train=40, min_train=20, n_samples=600)
    res = ident.run()
    d = tmp_path_factory.mktemp("id")
    res.save(d)
    return res, d


def test_posterior_nc_opens_with_arviz(two_mode_result):
    az = pytest.importorskip("arviz")
    res, d = two_mode_result
    idata = az.from_netcdf(d / "posterior.nc")
    for g in ("posterior", "log_likelihood", "prior", "observed_data"):
        assert g in idata.groups()
    assert idata.posterior["Ka2"].dims == ("chain", "draw")
    assert idata.log_likelihood["V"].shape[-1] == 5
    assert idata.posterior.attrs["method"] == "sdb" and idata.posterior.attrs["model"] == "rig-cfg1"
    tab = az.summary(idata)
    assert set(tab.index) == {"Ka2", "Ka3"} and np.all(tab["ess_bulk"] > 100)
    # the file is written without arviz (issue #13); the InferenceData built in memory holds the same groups,
    # values and attributes (but the creation time)
    from flutterlab.identify.netcdf import to_inference_data

    mem = to_inference_data(res, seed=0 if res.seed is None else int(res.seed))
    assert mem.groups() == idata.groups()
    for g in mem.groups():
        a, b = getattr(mem, g), getattr(idata, g)
        assert a.equals(b), g
        assert {k: v for k, v in a.attrs.items() if k != "created_at"} == \
            {k: v for k, v in b.attrs.items() if k != "created_at"}, g


def test_symmetry_mirrored_in_outputs(two_mode_result):
    """The closed-form wells are not symmetric, but the model (rig-cfg1) declares Ka2 -> -Ka2: the
    scheme mirrors, posterior.csv holds both images and the summary reports |Ka2|."""
    res, d = two_mode_result
    s = json.loads((d / "summary.json").read_text())
    assert s["symmetries"][0]["map"] == {"Ka2": "-Ka2"}
    assert s["parameters"]["Ka2"]["sign_identifiable"] is False and s["parameters"]["Ka2"]["quantity"] == "|Ka2|"
    assert s["parameters"]["Ka3"]["sign_identifiable"] is True
    p = Posterior.from_csv(d / "posterior.csv")
    assert p.weights @ (p.samples[:, 0] < 0) == pytest.approx(0.5, abs=1e-9)
    assert s["parameters"]["Ka2"]["mean"] > 0
    back = IdentificationResult.load(d)
    assert back.symmetries == s["symmetries"]


def test_unconverged_result_is_reported_and_widened():
    """A surrogate too coarse for the data width: status "not converged", a warning, and intervals no
    narrower than the raw sampler's."""
    ident = Identification("rig-cfg1", "h", ("Ka2", "Ka3"), {"Ka2": (-1, 1), "Ka3": (-1, 1)}, _two_mode_obs(),
                           method="pidb", sigma=0.001, seed=1, executor=get_executor("serial"),
                           run_function=two_well_branch, mirror=False, stability_weight=0.0, v_max=40.0,
                           n_increment=10, n_validation=10, max_train=20, max_iterations=1)
    res = ident.run()
    assert res.status == "not converged"
    s = res.summary()
    assert s["status"] == "not converged" and s["converged"] is False
    assert any(w.startswith("NOT CONVERGED") for w in s["warnings"])
    rec = res.last
    raw_lo, raw_hi = rec.posterior.interval(0.95)
    assert np.all(rec.ci95_high - rec.ci95_low >= raw_hi - raw_lo)


# ------------------------------------------------------------------ the rig data (done-when of #14)
RIG = Path(__file__).parent / "data" / "bristol_cbc_lco_data.csv"  # copy; MIT licence, see its SOURCE.md


@pytest.mark.parametrize("method", [pytest.param("sdb", marks=pytest.mark.slow), pytest.param("idb", marks=pytest.mark.slow),
                                    "pidb"])
def test_rig_sign_of_ka2_is_unidentifiable(method, tmp_path):
    """Rig CBC data, configuration 1, prior Ka2 = -1000:1000, Ka3 = -10000:10000 (a small budget at H = 3:
    the property is exact, whatever the surrogate): P(Ka2 < 0) = 0.5 in posterior.csv, |Ka2| reported with
    sign_identifiable false, and the posterior is the mirror image of itself."""
    from flutterlab.identify import read_observations

    obs = read_observations(RIG, dof="h", columns={"V": "wind_speed_m_s", "amplitude": "heave_amp_m"},
                            where={"config": "1", "in_8_11_subset": "1"})
    ident = Identification("rig-cfg1", "h", ("Ka2", "Ka3"), {"Ka2": (-1000, 1000), "Ka3": (-10000, 10000)}, obs,
                           method=method, sigma=0.6, harmonics=3, seed=1, executor=get_executor("serial"),
                           n_increment=8, n_validation=8, max_train=16, min_train=8, n_samples=300,
                           n_band_samples=100, n_grid=15, max_points=60, n_iterations=2, max_iterations=2)
    res = ident.run()
    res.save(tmp_path)
    p = Posterior.from_csv(tmp_path / "posterior.csv")
    p_neg = p.weights @ (p.samples[:, 0] < 0)
    assert abs(p_neg - 0.5) < 1e-9  # (the issue allows 0.05; the mirroring makes it exact)
    s = json.loads((tmp_path / "summary.json").read_text())
    k = s["parameters"]["Ka2"]
    assert k["sign_identifiable"] is False and k["quantity"] == "|Ka2|" and k["mean"] > 0 and k["ci95"][0] >= 0
    assert s["symmetries"][0]["map"] == {"Ka2": "-Ka2"}
    # the mirrored samples: Ka3 has the same weighted distribution on both sides
    neg = p.samples[:, 0] < 0
    m_neg = p.weights[neg] @ p.samples[neg, 1] / p.weights[neg].sum()
    m_pos = p.weights[~neg] @ p.samples[~neg, 1] / p.weights[~neg].sum()
    assert m_neg == pytest.approx(m_pos, rel=1e-9)


def test_records_round_trip_keeps_modes_boxes_and_mirror(two_mode_result):
    from flutterlab.identify import IterationRecord

    res, _ = two_mode_result
    rec = res.last
    back = IterationRecord.from_dict(json.loads(json.dumps(rec.to_dict())))
    assert back.modes == json.loads(json.dumps(rec.modes)) and back.converged == rec.converged
    assert len(back.boxes) == len(rec.boxes) and np.allclose(back.boxes[0][0], rec.boxes[0][0])
    assert back.full_posterior is not None and len(back.full_posterior) == len(rec.full_posterior)
    np.testing.assert_allclose(back.reported_posterior.mean(), rec.reported_posterior.mean(), atol=1e-9)


def test_selection_refuses_candidates_that_do_not_fit_the_model():
    from flutterlab.errors import ParameterError
    from flutterlab.identify.select import DEFAULT_CANDIDATES, select_models

    obs = Observations(V=np.array([300.0, 310.0]), amplitude=np.array([0.01, 0.02]), stable=np.array([False, True]),
                       dof="beta_1C")
    with pytest.raises(ParameterError, match="pitch"):
        select_models("tr9", obs, dof="beta_1C", candidates=["ka2ka3"], sigma=10.0)
    with pytest.raises(ParameterError, match="tr9"):
        select_models("rig-cfg1", _two_mode_obs(), dof="h", candidates=["kb2kb3"])
    assert DEFAULT_CANDIDATES["tr9"] == ("kb2kb3", "kb3")


TWO_NL_DOFS = """
name = "two-nonlinear-dofs"
dofs = ["h", "alpha"]
[second_order]
M = [[1.0, 0.1], [0.1, 0.2]]
D = [[0.05, 0.0], [0.0, 0.01]]
K = [[100.0, 0.0], [0.0, 60.0]]
A = [[[0.0, 0.0], [0.0, 0.0]]]
B = [[[0.0, 0.0], [0.0, 0.0]], [[0.0, -0.1], [0.0, 0.02]]]
C = [[[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]], [[0.0, -0.3], [0.0, 0.06]]]
[[nonlinearity]]
dof = "alpha"
kind = "polynomial"
powers = [2, 3]
coefficients = [50.0, 800.0]
names = ["Ka2", "Ka3"]
[[nonlinearity]]
dof = "h"
kind = "polynomial"
powers = [2, 3]
coefficients = [30.0, 900.0]
names = ["Kh2", "Kh3"]
"""


def test_symmetry_with_two_nonlinear_dofs_flips_both_even_coefficients(tmp_path):
    """x -> -x flips the whole state, so the even coefficients of both nonlinear DoFs change sign together;
    a per-DoF flip is not a symmetry (the DoFs are coupled), and with Kh2 fixed non-zero none holds."""
    from flutterlab.models import load_model

    p = tmp_path / "two.toml"
    p.write_text(TWO_NL_DOFS)
    sysm = load_model(p)
    rep = find_symmetries(sysm, ("Ka2", "Ka3", "Kh2", "Kh3"))
    assert [s.to_dict()["map"] for s in rep.symmetries] == [{"Ka2": "-Ka2", "Kh2": "-Kh2"}]
    assert not find_symmetries(sysm, ("Ka2", "Ka3")).symmetries  # Kh2 = 30 fixed would have to flip
    # one LCO at theta and at the mapped theta agree; flipping Ka2 alone does not
    from flutterlab.identify.symmetry import check_lco

    names = ("Ka2", "Ka3", "Kh2", "Kh3")
    theta = {"Ka2": 50.0, "Ka3": 800.0, "Kh2": 30.0, "Kh3": 900.0}
    assert check_lco(sysm, names, theta, np.array([-1, 1, -1, 1.0]), harmonics=3, dof="alpha") < 1e-6
    assert check_lco(sysm, names, theta, np.array([-1, 1, 1, 1.0]), harmonics=3, dof="alpha") > 1e-6


@pytest.mark.slow
def test_app_default_identification_converges_on_the_rig():
    """The Identify pane's defaults (rig data configuration 1, rig-cfg1-lee, PIDB, H = 5, budget "default"
    = the engine's calibrated defaults) converge (status "completed", not "not converged"), say that the
    sign of Ka2 is unidentifiable, and their 95 % intervals overlap the full-budget CLI result on the same
    data (issue #14 done-when): SDB with 320 HBM runs, ``bench/results/identify_symmetry.json``
    (|Ka2| in [572.9, 698.9], Ka3 in [3036.4, 3986.9]).  (The thesis' Table 5.1 PIDB, Ka2 506.1 +- 20.2,
    Ka3 2428.2 +- 169.1, lies below our converged SDB, IDB and PIDB intervals; it is printed, not asserted.)
    Serial executor: about 3 min on an idle core."""
    from flutterlab.ui.explorer import rig_data_path
    from flutterlab.ui.identify import IdentifyViewer

    if rig_data_path() is None:
        pytest.skip("rig data not present")
    iv = IdentifyViewer(threaded=False, use_store=False)
    assert (iv.budget, iv.method, iv.model) == ("default", "pidb", "rig-cfg1-lee")
    iv.run()
    s = iv.result.summary()
    assert s["status"] == "completed" and s["converged"] is True
    assert "Exact symmetry" in iv.findings
    assert s["parameters"]["Ka2"]["sign_identifiable"] is False
    for name, (l0, h0) in {"Ka2": (572.9, 698.9), "Ka3": (3036.4, 3986.9)}.items():
        lo, hi = s["parameters"][name]["ci95"]
        assert lo <= h0 and hi >= l0, (name, lo, hi)
        print(f"{name}: app default 95 % [{lo:.1f}, {hi:.1f}], full-budget SDB [{l0}, {h0}]")
