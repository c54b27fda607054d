"""TR9 tiltrotor model ("TR9-Johnson74-recon v1", shared/models/tiltrotor.md).

Units: the preset System is SI in physical time, so its eigenvalues are in 1/s; the spec quotes
eigenvalues and frequencies per rev (in units of Omega = 48 rad/s, spec §2.8), hence the
divisions by Omega below.  Speeds in m/s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flutterlab.errors import ParameterError
from flutterlab.linear import eigenvalues, linear_analysis
from flutterlab.models import get_model, list_presets
from flutterlab.models import tiltrotor as tr

OMEGA = tr.TABLE_C1["Omega"]


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(np.max(np.abs(b)), 1e-300)


def _participation(system, crossing):
    """Share of sum |x_i|^2 M*_ii per DoF (spec §4), normalised Lagrange-form M."""
    Ms, _, _ = tr.lagrange_matrices(crossing.V, **system.physical)
    x = crossing.eigenvector[system.n_dof:]
    w = np.abs(x) ** 2 * np.diag(Ms)
    return dict(zip(tr.DOFS, w / w.sum()))


@pytest.fixture(scope="module")
def tr9():
    return get_model("tr9")


@pytest.fixture(scope="module")
def baseline(tr9):
    return linear_analysis(tr9, 0.0, 400.0, dv=0.5)


# --------------------------------------------------------------------------- definitions
def test_preset_registered_with_dofs(tr9):
    assert "tr9" in list_presets()
    assert tr9.dofs == ("beta_1C", "beta_1S", "zeta_1C", "zeta_1S", "beta_0", "zeta_0", "q1", "q2", "p")
    assert tr9.nonlinear_dofs == ("beta_1C", "beta_1S", "beta_0")
    assert tr9.n_state == 18
    assert tr.VERSION == "TR9-Johnson74-recon v1"


def test_aero_coefficients_at_lambda_1():
    """Spec §2.5 reference values (200-point Gauss-Legendre)."""
    A = tr.aero_coefficients(1.0)
    ref = {"Mth": 0.210079, "Mbd": -0.076869, "Mmu": 0.133210, "Mzd": 0.097631, "Mlam": -0.097631,
           "Tth": 0.304738, "Tlam": -0.133210, "Qth": 0.304738, "Qzd": 0.133210, "Qmu": 0.207107,
           "Hth": 0.573897, "Hmu": 0.440687}
    for k, v in ref.items():
        assert A[k] == pytest.approx(v, abs=1e-6), k
    # identities of the table
    assert A["Tbd"] == A["Mlam"] and A["Tzd"] == A["Mmu"]
    assert A["Qbd"] == pytest.approx(-A["Mzd"], abs=1e-14)
    assert A["Qlam"] == pytest.approx(-A["Mmu"], abs=1e-14)
    assert A["Hbd"] == A["Qlam"] and A["Hzd"] == A["Qmu"]


def test_aero_integral_derivatives_match_finite_differences():
    for lam in (0.05, 0.7, 1.6):
        h = 1e-6
        Jp, Jm = tr.aero_integrals(lam + h), tr.aero_integrals(lam - h)
        dJ = tr.aero_integrals_dlam(lam)
        for k in dJ:
            assert dJ[k] == pytest.approx((Jp[k] - Jm[k]) / (2 * h), rel=1e-6, abs=1e-9), (lam, k)


def test_derived_parameters():
    """Spec §2.9 derived values."""
    d = tr.derived_parameters()
    assert d["gamma"] == pytest.approx(3.7276, abs=1e-4)
    assert d["yT"] == pytest.approx(1.3330, abs=1e-4)
    assert d["hbar"] == pytest.approx(0.34188, abs=1e-5)
    assert d["ref"] == pytest.approx(490752.0)
    assert d["OmegaR"] == pytest.approx(183.36)
    for k, v in {"Kq1s": 18.747, "Kq2s": 50.942, "Kps": 3.6067, "Cq1s": 0.88322, "Cq2s": 2.6702,
                 "Cps": 0.093408}.items():
        assert d[k] == pytest.approx(v, rel=1e-4), k
    assert d["c_b"] == pytest.approx(1.879e-4, rel=1e-3)
    assert d["c_b0"] == pytest.approx(6.062e-3, rel=1e-3)
    assert d["c_z"] == pytest.approx(4.639e-3, rel=1e-3) and d["c_z0"] == d["c_z"]


def test_hub_transformation_table():
    T = tr.hub_transformation(1.3, 0.3, 2.0)
    expect = np.array([[1.3, 0, 0.3], [0, -0.6, 0], [0, 1.3, 0], [0, 2.0, 0], [0, 0, 1], [-2.0, 0, 0]])
    np.testing.assert_array_equal(T, expect)


# --------------------------------------------------------------------------- two forms
VARIANTS = [
    {},
    {"K_P": 0.268, "eta": 1.5, "I_betaalpha": 0.9, "I_zeta0alpha": 0.67},
    {"wing_aero": 1.0, "C_pq": 0.667, "B": 0.97, "r0": 0.1, "rho": 1.0},
    {"eta": -2.0, "omit_D29": 1.0, "omit_M49": 1.0, "h_p": 1.5, "S_w": 1.0},
]


@pytest.mark.parametrize("params", VARIANTS)
def test_component_and_lagrange_forms_agree(params):
    """Assembly through T (spec §2.4) equals the directly coded 9x9 (spec §2.6) to 1e-12."""
    for V in (0.0, 80.0, 273.8, 400.0):
        A = tr.component_matrices(V, **params)
        B = tr.lagrange_matrices(V, **params)
        for a, b in zip(A, B):
            assert _rel(a, b) < 1e-12
        # same eigenvalues of the first-order form (per rev)
        ev = []
        for M, D, K in (A, B):
            Mi = np.linalg.inv(M)
            ev.append(np.sort_complex(np.linalg.eigvals(np.block([[-Mi @ D, -Mi @ K], [np.eye(9), np.zeros((9, 9))]]))))
        np.testing.assert_allclose(ev[0], ev[1], rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("params", VARIANTS)
def test_system_matrices_are_the_component_form_in_si(params):
    """The preset's fast evaluator, second-order form and Q(V) equal the SI component form."""
    sys_ = get_model("tr9", **params)
    S = tr.row_scaling(**params)
    for V in (0.0, 150.0, 320.0):
        M, D, K = tr.si_matrices(V, **params)
        Ms, Ds, Ks = tr.component_matrices(V, **params)
        assert _rel(M, S[:, None] * Ms) < 1e-15
        assert _rel(D, OMEGA * S[:, None] * Ds) < 1e-15
        assert _rel(K, OMEGA**2 * S[:, None] * Ks) < 1e-15
        m = sys_.second_order.matrices(V)
        assert _rel(m["D"] - m["B"], D) < 1e-12
        assert _rel(m["K"] - m["C"], K) < 1e-12
        assert not np.any(m["A"])
        assert _rel(sys_.Q(V), sys_._Q_general(V)[0]) < 1e-12
    if not params.get("omit_M49"):
        M = tr.si_matrices(0.0, **params)[0]
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())  # SI rows: M symmetric


@pytest.mark.parametrize("params", VARIANTS)
def test_fast_Q_and_dQ_equal_the_second_order_matrices(params):
    """Q(V) and dQ/dV, which the evaluator maps from 18 moments of U = sqrt(r^2 + lambda^2), equal the
    first-order form built from its D(V), K(V) and their analytic derivatives (radial integrals of the
    section loads, aero_integrals / aero_integrals_dlam) to 1e-12: one product each, same numbers."""
    sys_ = get_model("tr9", **params)
    ev = sys_.evaluator
    n = ev.n
    for V in (0.0, 37.0, 150.0, 296.2, 450.0, 800.0):
        D, K = ev.DK(V)
        dD, dK = ev.dDK(V)
        Q = np.block([[-ev.Minv @ D, -ev.Minv @ K], [np.eye(n), np.zeros((n, n))]])
        dQ = np.block([[-ev.Minv @ dD, -ev.Minv @ dK], [np.zeros((n, n)), np.zeros((n, n))]])
        assert _rel(sys_.Q(V), Q) < 1e-12
        assert _rel(sys_.dQ_dV(V), dQ) < 1e-12
        assert _rel(sys_.Q(V), Q) < 1e-12  # the cached speed gives the same


@pytest.mark.parametrize("params", VARIANTS)
def test_Q_many_equals_Q_at_each_speed(params):
    """The linear analysis' batched Q(V) (thousands of scan speeds at once) equals Q(V) speed by speed to 1e-12;
    a non-finite speed is refused."""
    sys_ = get_model("tr9", **params)
    Vs = np.linspace(0.0, 800.0, 97)
    Qm = sys_.Q_many(Vs)
    assert Qm.shape == (97, 18, 18)
    for V, Q in zip(Vs, Qm):
        assert _rel(Q, sys_.Q(V)) < 1e-12
    with pytest.raises(ParameterError, match="finite"):
        sys_.Q_many([100.0, float("nan")])


def test_structural_part_has_no_air():
    sys_ = get_model("tr9")
    _, D0, K0 = tr.si_matrices(0.0, rho=0.0)
    np.testing.assert_array_equal(sys_.second_order.D, D0)
    np.testing.assert_array_equal(sys_.second_order.K, K0)


def test_dQ_dV_matches_finite_differences(tr9):
    sys_w = get_model("tr9", wing_aero=1.0)
    for s in (tr9, sys_w):
        for V in (10.0, 273.8, 390.0):
            h = 1e-3
            fd = (s.Q(V + h) - s.Q(V - h)) / (2 * h)
            assert _rel(s.dQ_dV(V), fd) < 1e-6


def test_johnson_form_same_eigenvalues_and_entries():
    """Spec §2.7: row operation (to_johnson) + q2 flip; with I_ba = I_beta the wing rows carry the
    gimbal spring and the rotor inertia drops out of M88, M99."""
    p = tr._params({})
    d = tr.derived_parameters()
    V = 250.0
    M, D, K = tr.lagrange_matrices(V)
    Mj, Dj, Kj, R = tr.johnson_form(M, D, K)

    def eig(M, D, K):
        Mi = np.linalg.inv(M)
        return np.sort_complex(np.linalg.eigvals(np.block([[-Mi @ D, -Mi @ K], [np.eye(9), np.zeros((9, 9))]])))

    np.testing.assert_allclose(eig(Mj, Dj, Kj), eig(M, D, K), rtol=1e-12, atol=1e-13)
    assert Mj[8, 0] == 0.0 and Mj[7, 1] == 0.0
    A = tr.aero_coefficients(V / d["OmegaR"])
    g, h, eta, yT = d["gamma"], d["hbar"], p["eta"], d["yT"]
    k_spring = p["I_beta"] * (p["nu_beta"] ** 2 - 1)
    assert Kj[8, 0] == pytest.approx(k_spring + g * A["Hbd"] * h, rel=1e-12)  # K91
    assert Mj[8, 8] == pytest.approx(p["I_Py"] + p["I_pw"] + 2 * p["M_b"] * h**2, rel=1e-12)  # M99 without Ib
    M88 = p["I_Px"] * eta**2 + p["I_qw"] + 2 * p["M_b"] * eta**2 * h**2 + 2 * p["M_b"] * yT**2 + p["m_P"] * yT**2
    assert Mj[7, 7] == pytest.approx(M88, rel=1e-12)
    assert Mj[7, 4] == pytest.approx(-2 * p["S_beta0"] * yT, rel=1e-12)  # M85 (q2 flipped)
    assert Dj[0, 7] == pytest.approx(-eta * (2 * p["I_betaalpha"] + A["Mmu"] * g * h), rel=1e-12)  # D18


# --------------------------------------------------------------------------- linear regression
def test_v0_eigenvalues_per_rev(tr9):
    """Spec §6: V = 0 eigenvalues (per rev) include the wing beam mode and the coning mode."""
    lam = eigenvalues(tr9, 0.0) / OMEGA
    for target in (-0.00252 + 0.32768j, -0.29274 + 1.82042j):
        for t in (target, np.conj(target)):
            assert np.min(np.abs(lam - t)) < 6e-6, t


def test_first_flutter_onset_is_collective_flap(tr9, baseline):
    """Spec §4: first onset 273.8 m/s, beta_0-dominated at 1.819/rev; then 296.2 (chord whirl,
    0.503/rev) and 378.2 m/s (0.836/rev); no static divergence."""
    first = baseline.first_flutter()
    assert first.V == pytest.approx(273.8, abs=0.05)  # measured 273.805
    assert first.omega / OMEGA == pytest.approx(1.819, abs=5e-4)  # measured 1.8193
    part = _participation(tr9, first)
    assert max(part, key=part.get) == "beta_0"
    assert part["beta_0"] == pytest.approx(0.69, abs=0.01)
    assert part["zeta_0"] == pytest.approx(0.19, abs=0.01)
    assert part["q2"] == pytest.approx(0.07, abs=0.01)
    ons = baseline.onsets
    assert [round(c.V, 1) for c in ons] == [273.8, 296.2, 378.2]
    assert [round(c.omega / OMEGA, 3) for c in ons] == [1.819, 0.503, 0.836]
    part2 = _participation(tr9, ons[1])
    assert max(part2, key=part2.get) == "q2"
    assert baseline.divergence == []
    assert all(c.dRe_dV > 0 for c in ons)


def test_no_static_divergence_below_600(tr9):
    for V in np.linspace(0.0, 600.0, 61):
        _, _, K = tr.si_matrices(V)
        assert np.linalg.det(K) > 0


def _onsets(v_min=150.0, v_max=400.0, dv=1.0, **params):
    return linear_analysis(get_model("tr9", **params), v_min, v_max, dv=dv).onsets


@pytest.mark.parametrize(
    "params, first_V, first_rev, first_dof",
    [
        ({"rho": 1.0}, 292.4, 1.826, "beta_0"),  # spec §4 sensitivity: 292.4 (beta_0)
        ({"K_P": -0.35}, 238.8, 1.801, "beta_0"),  # 238.8 (beta_0)
        ({"K_P": -0.20}, 307.7, 0.505, "q2"),  # 307.7 (chord whirl; beta_0 at 318)
        ({"K_P": 0.0}, 331.7, 0.511, "q2"),  # 331.7 (chord whirl), no beta_0 flutter
        ({"K_P": math.tan(math.radians(15.0))}, 188.8, 0.116, None),  # +0.268: 188.8 (regressing flap / wing)
        ({"B": 0.97, "r0": 0.1}, 276.9, 1.823, "beta_0"),  # tip loss with cut-out: 276.9
        ({"wing_aero": 1.0}, 274.1, 1.820, "beta_0"),  # wing aero x_A = 0.25 c: 274.1
        ({"C_pq": tr.C_PQ_THESIS}, 273.9, 1.819, "beta_0"),  # C_pq = 0.667: 273.9
        ({"I_zeta0alpha": 0.67}, 275.7, 1.818, "beta_0"),  # 275.7
        ({"eta": 1.5}, 275.3, 1.819, "beta_0"),  # 275.3
        ({"eta": -2.0}, 273.8, 1.819, "beta_0"),  # mirrored wing side: identical
    ],
)
def test_option_regressions(params, first_V, first_rev, first_dof):
    ons = _onsets(**params)
    first = ons[0]
    assert first.V == pytest.approx(first_V, abs=0.06)
    assert first.omega / OMEGA == pytest.approx(first_rev, abs=1e-3)
    if first_dof is not None:
        part = _participation(get_model("tr9", **params), first)
        assert max(part, key=part.get) == first_dof


def test_option_regressions_secondary_onsets():
    # K_P = -0.20: beta_0 flutter follows at 318 m/s
    ons = _onsets(**{"K_P": -0.20})
    assert ons[1].V == pytest.approx(318.2, abs=0.1) and ons[1].omega / OMEGA == pytest.approx(1.836, abs=1e-3)
    # K_P = 0: no collective-flap (~1.8/rev) flutter at all up to 400 m/s
    assert not any(abs(c.omega / OMEGA - 1.82) < 0.1 for c in _onsets(v_min=0.0, **{"K_P": 0.0}))
    # C_pq moves the chord-whirl onset 296 -> 288 m/s ([T8])
    ons = _onsets(**{"C_pq": tr.C_PQ_THESIS})
    assert ons[1].V == pytest.approx(287.8, abs=0.1) and ons[1].omega / OMEGA == pytest.approx(0.504, abs=1e-3)
    # wing aero: third onset 347 m/s; static divergence (det K = 0) only at ~632 m/s
    la = linear_analysis(get_model("tr9", wing_aero=1.0), 150.0, 700.0, dv=1.0)
    assert la.onsets[2].V == pytest.approx(347.4, abs=0.1)
    assert [round(c.V) for c in la.divergence] == [632]


def test_thesis_literal_entries():
    """[T3]+[T2]: without D29 and M49 the model is unstable at ~5 m/s (spec §2.7).  [T2] alone
    (D29 = 0): the spec quotes 244 m/s at 1.07/rev in a pylon-pitch mode; this implementation
    gives 250.66 m/s at 1.051/rev in a p-dominated mode (pinned here as its own regression)."""
    ons = _onsets(v_min=0.0, v_max=50.0, dv=0.25, omit_D29=1.0, omit_M49=1.0)
    assert ons[0].V == pytest.approx(5.75, abs=0.05)
    sys_ = get_model("tr9", omit_D29=1.0)
    first = linear_analysis(sys_, 150.0, 300.0, dv=1.0).first_flutter()
    assert first.V == pytest.approx(250.66, abs=0.05)
    assert first.omega / OMEGA == pytest.approx(1.051, abs=1e-3)
    part = _participation(sys_, first)
    assert max(part, key=part.get) == "p"


# --------------------------------------------------------------------------- nonlinearity
def _eq_c8(c, s, b, k2, k3):
    """Thesis Eq. C.8 as printed in spec §3 (normalised rows)."""
    s2 = c**2 + s**2
    br = k2 * (3 * b**2 + 0.75 * s2) + k3 * (5 * b**4 + 7.5 * b**2 * s2 + 0.625 * s2**2)
    f0 = k2 * (b**3 + 1.5 * b * s2) + k3 * (b**5 + 5 * b**3 * s2 + 1.875 * b * s2**2)
    return np.array([c * br, s * br, f0])


def test_averaged_flap_spring_is_eq_c8_and_the_azimuth_average():
    nl = tr.AveragedFlapSpring(-31.32, 590.6)
    rng = np.random.default_rng(1)
    x = rng.normal(scale=0.2, size=(3, 7))
    f = nl.force(x)
    np.testing.assert_allclose(f, _eq_c8(*x, -31.32, 590.6), rtol=1e-13)
    # the multiblade projection of the per-blade moment Kb2 beta^3 + Kb3 beta^5, averaged over azimuth
    psi = 2 * np.pi * np.arange(64) / 64
    for j in range(x.shape[1]):
        c, s, b = x[:, j]
        beta = b + c * np.cos(psi) + s * np.sin(psi)
        m = -31.32 * beta**3 + 590.6 * beta**5
        avg = np.array([2 * np.mean(m * np.cos(psi)), 2 * np.mean(m * np.sin(psi)), np.mean(m)])
        np.testing.assert_allclose(f[:, j], avg, rtol=1e-12, atol=1e-15)


def test_averaged_flap_spring_jacobian_matches_finite_differences():
    nl = tr.AveragedFlapSpring(-20.04, 379.0, row_scale=(2.0, 2.0, 3.0))
    rng = np.random.default_rng(2)
    x = rng.normal(scale=0.25, size=(3, 4, 5))
    J = nl.jacobian(x)
    assert J.shape == (3, 3, 4, 5)
    h = 1e-6
    for j in range(3):
        e = np.zeros((3, 1, 1))
        e[j] = h
        fd = (nl.force(x + e) - nl.force(x - e)) / (2 * h)
        np.testing.assert_allclose(J[:, j], fd, rtol=1e-7, atol=1e-8)
    # a single point (k,) works too
    assert nl.force(x[:, 0, 0]).shape == (3,) and nl.jacobian(x[:, 0, 0]).shape == (3, 3)
    assert nl.degree == 5 and nl.dofs == ("beta_1C", "beta_1S", "beta_0")
    np.testing.assert_array_equal(nl.force(np.zeros(3)), np.zeros(3))


def test_si_flap_spring_is_conservative(tr9):
    """With the SI row scaling the generalised forces derive from a potential: symmetric jacobian."""
    nl = tr9.nonlinearities[0]
    S = tr.row_scaling()
    np.testing.assert_allclose(nl.row_scale, OMEGA**2 * S[[0, 1, 4]])
    x = np.array([0.1, -0.07, 0.05])
    J = nl.jacobian(x)
    np.testing.assert_allclose(J, J.T, rtol=1e-12)
    # the preset applies f_nl on rows beta_1C, beta_1S, beta_0 only (Lagrange form, spec §3)
    np.testing.assert_array_equal(np.nonzero(tr9.second_order.E)[0], [0, 1, 4])
    np.testing.assert_allclose(tr9.q_n(), np.vstack([-np.linalg.inv(tr9.second_order.M) @ tr9.second_order.E,
                                                     np.zeros((9, 3))]), rtol=1e-12)


def test_override_nonlinear_parameters_by_name():
    base = get_model("tr9")
    assert base.nonlinear_parameters == {"Kb2": -31.32, "Kb3": 590.6}
    s2 = get_model("tr9", Kb2=-20.04, Kb3=379.0)
    assert s2.nonlinear_parameters == {"Kb2": -20.04, "Kb3": 379.0}
    x = np.array([0.0, 0.0, 0.1])
    f1 = base.f_nl(x)
    f2 = s2.f_nl(x)
    expect = lambda k2, k3: (k2 * 0.1**3 + k3 * 0.1**5) * OMEGA**2 * 3 * 142.0
    assert f1[2] == pytest.approx(expect(-31.32, 590.6), rel=1e-13)
    assert f2[2] == pytest.approx(expect(-20.04, 379.0), rel=1e-13)
    # a physical override keeps the nonlinear parameters, and vice versa
    s3 = s2.with_parameters(K_P=0.0)
    assert s3.nonlinear_parameters == {"Kb2": -20.04, "Kb3": 379.0} and s3.physical["K_P"] == 0.0
    s4 = get_model("tr9", K_P=0.0, Kb3=100.0)
    assert s4.nonlinear_parameters == {"Kb2": -31.32, "Kb3": 100.0}
    assert _rel(s4.Q(200.0), s3.Q(200.0)) < 1e-15
    assert _rel(base.Q(200.0), s2.Q(200.0)) < 1e-15  # Kb2, Kb3 do not touch the linear part
    with pytest.raises(ParameterError):
        get_model("tr9", Kb4=1.0)
    with pytest.raises(ParameterError):
        get_model("tr9", wing_aero=0.5)
    with pytest.raises(ParameterError):
        get_model("tr9", N=2.0)
