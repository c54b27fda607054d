"""Time-domain reference: simulation, monodromy, Floquet multipliers, shooting, settling on LCOs.

Reference amplitudes (half peak-to-peak) come from aerofoil.md §6.1 (Bristol rig cfg 1, Lee's set,
verified there against Lee's continuation to 0.3 %) and §6.2 (R1 reconstruction, readings given to
2-3 significant figures).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from flutterlab import ConvergenceError, ParameterError, ShapeError, get_model
from flutterlab.timedomain import (
    PeriodicOrbit,
    TimeHistory,
    find_periodic_orbit,
    floquet,
    monodromy,
    rhs_function,
    settle_to_lco,
    simulate,
)


def pitch_start(sys, alpha0):
    """State at rest with pitch alpha0 (rad)."""
    X0 = np.zeros(sys.n_state)
    X0[sys.n_dof + sys.dofs.index("alpha")] = alpha0
    return X0


@pytest.fixture(scope="module")
def rig():
    return get_model("rig-cfg1-lee")  # Ka2 = 750.67, Ka3 = 5007.38 (defaults)


@pytest.fixture(scope="module")
def rig_lco16(rig):
    return settle_to_lco(rig, 16.0, pitch_start(rig, 0.15))


def assert_stable_orbit(orbit: PeriodicOrbit):
    # a stable LCO: the trivial multiplier is 1 (to 1e-6: the shooting residual is ~1e-12 and the
    # monodromy is integrated at rtol 1e-11) and every other one lies inside the unit circle
    assert orbit.converged
    assert abs(orbit.trivial_multiplier - 1.0) < 1e-6
    assert np.all(np.abs(orbit.nontrivial_multipliers) < 1.0)
    assert orbit.stable and orbit.mu_max < 1.0


# ----------------------------------------------------------------------------- rig LCOs (§6.1)
def test_rig_v16_settles_to_reference_lco(rig, rig_lco16):
    # aerofoil.md §6.1: alpha0 = 0.15 at V = 16 -> |h| = 0.02703 m, |alpha| = 0.08134 rad.  0.1 %:
    # the readings carry 4 significant figures (rounding <= 0.02 %), our orbit is exact to ~1e-8.
    o = rig_lco16
    assert o.amplitude("h") == pytest.approx(0.02703, rel=1e-3)
    assert o.amplitude("alpha") == pytest.approx(0.08134, rel=1e-3)
    assert_stable_orbit(o)
    assert o.omega == pytest.approx(2 * np.pi / o.period)
    assert 2.0 < o.frequency_hz < 2.6  # near the 2.46 Hz flutter frequency


def test_rig_v17_settles_to_reference_lco(rig):
    o = settle_to_lco(rig, 17.0, pitch_start(rig, 0.15))
    assert o.amplitude("h") == pytest.approx(0.03088, rel=1e-3)
    assert o.amplitude("alpha") == pytest.approx(0.08762, rel=1e-3)
    assert_stable_orbit(o)


@pytest.mark.slow
def test_rig_v16_plain_simulation_tail_amplitude(rig, rig_lco16):
    # the spec's own procedure: a 120 s run, half peak-to-peak over the last 15 %
    h = simulate(rig, 16.0, pitch_start(rig, 0.15), 120.0, rtol=1e-9, atol=1e-11)
    assert h.status == "ok"
    assert h.amplitude("h") == pytest.approx(0.02703, rel=1e-3)
    assert h.amplitude("alpha") == pytest.approx(0.08134, rel=1e-3)
    # and the settled run agrees with the shooting orbit far better than the reference rounding
    assert h.amplitude("alpha") == pytest.approx(rig_lco16.amplitude("alpha"), rel=1e-5)


def test_rig_v16_small_start_decays(rig):
    # aerofoil.md §6.1: alpha0 = 0.005 decays (the Hopf at 17.957 is subcritical; V = 16 is below it)
    with pytest.raises(ConvergenceError, match="V = 16"):
        settle_to_lco(rig, 16.0, pitch_start(rig, 0.005))


def test_rig_unstable_lco_by_shooting(rig, rig_lco16):
    # between the fold (14.66) and the Hopf (17.957) an unstable LCO separates decay from the stable
    # LCO.  Shooting finds it from the linear flutter mode scaled to alpha = 0.03; it has a multiplier
    # outside the unit circle.  (Amplitude 0.0351 rad is this module's reading, not a spec value.)
    V = 16.0
    lam, vec = np.linalg.eig(rig.Q(V))
    k = np.argmax(np.where(lam.imag > 1.0, lam.real, -np.inf))
    v = vec[:, k] / vec[rig.nl_state_index[0], k]
    o = find_periodic_orbit(rig, V, np.real(0.03 * v), 2 * np.pi / lam[k].imag)
    assert o.converged and abs(o.trivial_multiplier - 1.0) < 1e-6
    assert not o.stable and o.mu_max > 1.0
    assert 0.005 < o.amplitude("alpha") < rig_lco16.amplitude("alpha")
    assert o.amplitude("alpha") == pytest.approx(0.035101, rel=1e-4)


def test_orbit_is_periodic_and_phase_conditions_agree(rig, rig_lco16):
    o = rig_lco16
    f, _ = rhs_function(rig, 16.0)
    sol = solve_ivp(f, (0, o.period), o.X0, method="DOP853", rtol=1e-12, atol=1e-13)
    assert np.linalg.norm(sol.y[:, -1] - o.X0) < 1e-8 * np.linalg.norm(o.X0)
    # anchor phase condition (pitch displacement fixed) from a perturbed guess: same orbit
    k = rig.n_dof + rig.dofs.index("alpha")
    o2 = find_periodic_orbit(rig, 16.0, o.X0 * 1.02, o.period * 1.01, phase=k)
    assert o2.period == pytest.approx(o.period, rel=1e-9)
    assert o2.amplitude("alpha") == pytest.approx(o.amplitude("alpha"), rel=1e-7)
    assert o2.X0[k] == pytest.approx(1.02 * o.X0[k], rel=1e-12)


def test_shooting_failure_names_speed(rig, rig_lco16):
    with pytest.raises(ConvergenceError, match="V = 16"):
        find_periodic_orbit(rig, 16.0, rig_lco16.X0 * 1.5, rig_lco16.period * 1.1, max_iter=1)


# ----------------------------------------------------------------------------- R1 reconstruction (§6.2)
@pytest.mark.parametrize("V, alpha0, amp_ref", [(31.6, 0.01, 0.0069), (32.0, 0.02, 0.0131), (33.0, 0.03, 0.0220)])
def test_r1_supercritical_lco_amplitudes(V, alpha0, amp_ref):
    # aerofoil.md §6.2: supercritical Hopf at 31.45; readings to 2-3 significant figures (rounding up
    # to 0.7 % for 0.0069), so 2 %.
    sys = get_model("aerofoil-r1", K_alpha=37.547)
    o = settle_to_lco(sys, V, pitch_start(sys, alpha0))
    assert o.amplitude("alpha") == pytest.approx(amp_ref, rel=2e-2)
    assert_stable_orbit(o)


@pytest.mark.parametrize("V, alpha0", [(24.0, 0.01), (24.0, 0.3), (30.0, 0.3)])
def test_r1_no_subcritical_lco(V, alpha0):
    # aerofoil.md §6.2: below V_f both small and large starts decay (no subcritical branch in R1)
    sys = get_model("aerofoil-r1", K_alpha=37.547)
    with pytest.raises(ConvergenceError, match="decays"):
        settle_to_lco(sys, V, pitch_start(sys, alpha0))


@pytest.mark.parametrize("V, amp_ref", [(20.0, 0.055), (25.0, 0.096), (29.0, 0.255)])
def test_r1_freeplay_lco_amplitudes(V, amp_ref):
    # aerofoil.md §6.2, reading (i): K_alpha = 0 in Q, Knl = 37.34 outside delta = 0.0175.  Readings to
    # 2-3 significant figures (rounding <= 0.9 % for 0.055), so 2 %.
    sys = get_model("aerofoil-r1-freeplay")
    o = settle_to_lco(sys, V, pitch_start(sys, 0.1))
    assert o.amplitude("alpha") == pytest.approx(amp_ref, rel=2e-2)
    assert o.amplitude("alpha") > sys.parameters["delta"]  # the orbit leaves the gap
    # non-smooth field: trivial multiplier still 1 to 1e-6 (continuous f, identity saltation)
    assert_stable_orbit(o)


def test_freeplay_above_stiff_flutter_speed_diverges():
    # outside the gap the pitch spring is Knl = 37.34, whose flutter speed (~31.3 m/s) is exceeded
    sys = get_model("aerofoil-r1-freeplay")
    with pytest.raises(ConvergenceError, match="diverges"):
        settle_to_lco(sys, 35.0, pitch_start(sys, 0.1))
    h = simulate(sys, 35.0, pitch_start(sys, 0.1), 20.0, blowup=10.0)
    assert h.status == "diverged" and h.diverged and h.t[-1] < 20.0


# ----------------------------------------------------------------------------- monodromy
def test_monodromy_linear_system_equals_expm(rig):
    # with the nonlinear coefficients zero the flow is exp(Q T): monodromy to 1e-8 relative
    lin = rig.with_parameters(Ka2=0.0, Ka3=0.0)
    V, T = 16.0, 0.41
    X0 = pitch_start(lin, 0.1)
    XT, Phi = monodromy(lin, V, X0, T)
    E = scipy.linalg.expm(lin.Q(V) * T)
    assert np.max(np.abs(Phi - E)) < 1e-8 * np.max(np.abs(E))
    assert np.max(np.abs(XT - E @ X0)) < 1e-8 * np.max(np.abs(X0))


def test_monodromy_matches_finite_differences_of_the_flow(rig, rig_lco16):
    # the variational equations against central differences of the nonlinear flow (eps = 1e-5
    # relative: truncation ~eps^2, integration noise ~1e-12/eps, both far below 1e-6)
    o = rig_lco16
    f, _ = rhs_function(rig, 16.0)
    XT, Phi = monodromy(rig, 16.0, o.X0, o.period)
    n = rig.n_state
    fd = np.empty((n, n))
    scale = np.maximum(np.abs(o.X0), 1e-2)
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1e-5 * scale[j]
        ends = [solve_ivp(f, (0, o.period), o.X0 + s * e, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1] for s in (1, -1)]
        fd[:, j] = (ends[0] - ends[1]) / (2 * e[j])
    assert np.max(np.abs(Phi - fd)) < 1e-6 * np.max(np.abs(Phi))
    assert np.allclose(XT, o.X0, atol=1e-9)


def test_monodromy_lsoda_agrees(rig, rig_lco16):
    o = rig_lco16
    _, P1 = monodromy(rig, 16.0, o.X0, o.period)
    _, P2 = monodromy(rig, 16.0, o.X0, o.period, method="LSODA")
    assert np.max(np.abs(P1 - P2)) < 1e-6 * np.max(np.abs(P1))


def test_monodromy_bad_input(rig):
    X0 = pitch_start(rig, 0.1)
    with pytest.raises(ShapeError):
        monodromy(rig, 16.0, X0[:4], 0.4)
    with pytest.raises(ParameterError):
        monodromy(rig, 16.0, X0, -0.4)
    with pytest.raises(ParameterError):
        monodromy(rig, float("nan"), X0, 0.4)


# ----------------------------------------------------------------------------- floquet
def test_floquet_sorting_and_trivial_index():
    rng = np.random.default_rng(0)
    S = rng.normal(size=(4, 4))
    D = np.diag([0.3, 1.0, -0.9, 0.05])
    Phi = S @ D @ np.linalg.inv(S)
    mult, k = floquet(Phi)
    assert np.all(np.diff(np.abs(mult)) <= 1e-12)
    assert mult[k] == pytest.approx(1.0)
    # with f0 along the eigenvector of 0.3 the "trivial" one is that (alignment wins over closeness to 1)
    mult2, k2 = floquet(Phi, f0=S[:, 0])
    assert mult2[k2] == pytest.approx(0.3)
    with pytest.raises(ShapeError):
        floquet(np.ones((3, 2)))


def test_floquet_on_orbit_uses_phase_direction(rig, rig_lco16):
    o = rig_lco16
    f, _ = rhs_function(rig, 16.0)
    mult, k = floquet(o.monodromy, f(0.0, o.X0))
    assert k == o.trivial_index
    assert abs(mult[k] - 1.0) < 1e-6


def test_periodic_orbit_to_dict_is_json(rig_lco16):
    d = rig_lco16.to_dict()
    s = json.dumps(d)
    back = json.loads(s)
    assert back["stable"] is True
    assert back["period"] == pytest.approx(rig_lco16.period)
    assert len(back["multipliers_real"]) == 6
    assert back["amp"]["alpha"] == pytest.approx(0.08134, rel=1e-3)


# ----------------------------------------------------------------------------- simulate and TimeHistory
def test_fast_rhs_matches_system(rig):
    rng = np.random.default_rng(1)
    for sys in (rig, get_model("aerofoil-r1-freeplay")):
        f, jac = rhs_function(sys, 20.0)
        for _ in range(5):
            X = rng.normal(scale=0.05, size=sys.n_state)
            assert np.allclose(f(0.0, X), sys.rhs(0.0, X, 20.0), rtol=1e-13, atol=1e-13)
            assert np.allclose(jac(0.0, X), sys.jacobian(X, 20.0), rtol=1e-13, atol=1e-13)


def test_simulate_linear_matches_expm(rig):
    lin = rig.with_parameters(Ka2=0.0, Ka3=0.0)
    X0 = pitch_start(lin, 0.05)
    h = simulate(lin, 10.0, X0, 2.0, dt_out=0.01)
    assert h.t.shape == (201,) and h.X.shape == (201, 6)
    E = scipy.linalg.expm(lin.Q(10.0) * 2.0)
    assert np.allclose(h.X[-1], E @ X0, atol=1e-9)
    assert np.allclose(h.displacement("alpha"), h.X[:, 4]) and np.allclose(h.velocity(0), h.X[:, 0])


def test_simulate_validation(rig):
    X0 = pitch_start(rig, 0.1)
    with pytest.raises(ShapeError, match=r"\(6,\)"):
        simulate(rig, 16.0, X0[:4], 1.0)
    with pytest.raises(ParameterError):
        simulate(rig, 16.0, np.full(6, np.nan), 1.0)
    with pytest.raises(ParameterError):
        simulate(rig, float("inf"), X0, 1.0)
    with pytest.raises(ParameterError):
        simulate(rig, 16.0, X0, 0.0)
    with pytest.raises(ParameterError):
        simulate(rig, 16.0, X0, 1.0, dt_out=-0.1)
    with pytest.raises(ParameterError, match="method"):
        simulate(rig, 16.0, X0, 1.0, method="Euler")
    with pytest.raises(ParameterError):
        settle_to_lco(rig, 16.0, X0, n_periods_transient=0)


def test_time_history_amplitude_and_files(tmp_path):
    t = np.linspace(0.0, 10.0, 2001)
    X = np.zeros((t.size, 4))
    X[:, 2] = 0.3 * np.sin(2 * np.pi * 1.3 * t) + 0.1
    X[:, 3] = np.exp(-t) * np.cos(5 * t)
    h = TimeHistory(t, X, 12.5, ("h", "alpha"))
    assert h.amplitude("h") == pytest.approx(0.3, rel=1e-6)  # parabolic peak refinement
    assert h.amplitude("alpha", tail=0.15) < 2e-3
    assert set(h.amplitudes()) == {"h", "alpha"}
    d = h.to_dict()
    assert d["V"] == 12.5 and list(d)[-4:] == ["h_dot", "alpha_dot", "h", "alpha"]
    path = h.to_csv(tmp_path / "run.csv")
    back = TimeHistory.from_csv(path)
    assert back.V == 12.5 and back.dofs == ("h", "alpha")
    assert np.array_equal(back.X, h.X) and np.array_equal(back.t, h.t)
    with pytest.raises(ParameterError):
        h.amplitude("theta")
    with pytest.raises(ParameterError):
        h.amplitude("h", tail=0.0)
    with pytest.raises(ShapeError):
        TimeHistory(t, X[:, :3], 1.0, ("h", "alpha"))


def test_settle_progress_and_cancel(rig):
    seen = []
    with pytest.raises(ConvergenceError, match="cancelled"):
        settle_to_lco(rig, 16.0, pitch_start(rig, 0.15), progress=lambda f, msg: seen.append((f, msg)),
                      cancel=lambda: bool(seen))
    # progress(fraction, message) after the first chunk, then cancel() -> True stops
    assert len(seen) == 1 and 0 < seen[0][0] <= 1 and "t = " in seen[0][1] and "amplitude" in seen[0][1]
    amp = float(seen[0][1].rsplit(" ", 1)[-1])
    assert amp > 0.05
