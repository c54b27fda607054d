"""Harmonic balance: Fourier basis, AFT exactness, condensation and the analytic Jacobian."""

import numpy as np
import pytest

from flutterlab import get_model
from flutterlab.errors import ParameterError, ShapeError
from flutterlab.hbm import HBMProblem, evaluate, fourier_basis, to_complex, to_real
from flutterlab.models import Polynomial, System


def test_projection_and_derivative_are_exact():
    b = fourier_basis(6, 40)
    # P E = I: analysis of a synthesised signal returns its coefficients (to rounding)
    assert np.allclose(b.P @ b.E, np.eye(13), atol=1e-13)
    rng = np.random.default_rng(1)
    a = rng.normal(size=13)
    theta = 2 * np.pi * np.arange(40) / 40
    # derivative d/dtheta of the synthesised signal equals the signal of D a
    h = 1e-6
    num = (evaluate(a, theta + h) - evaluate(a, theta - h)) / (2 * h)
    assert np.allclose(num, b.E @ (b.D @ a), atol=1e-7)
    assert np.allclose(to_real(to_complex(a)), a)


def test_aft_of_cubic_is_exact_at_default_samples():
    """cos^3 = 3/4 cos + 1/4 cos 3: the default (p+1)H+1 samples give it to rounding."""
    sys_ = get_model("rig-cfg1-lee", Ka2=0.0, Ka3=1.0)
    p = HBMProblem(sys_, 3)
    a = np.zeros((7, 1))
    a[1] = 1.0
    F, _ = p.aft(a)
    expected = np.zeros(7)
    expected[1], expected[5] = 0.75, 0.25
    assert np.allclose(F[:, 0], expected, atol=1e-14)


def _fd_jacobian(p, z, h=1e-6):
    M = p.size
    J = np.zeros((M, M + 2))
    for i in range(M + 2):
        dz = np.zeros_like(z)
        dz[i] = h * max(1.0, abs(z[i]))
        rp = p.residual(z[:M] + dz[:M], z[M] + dz[M], z[M + 1] + dz[M + 1], jacobian=False)[0]
        rm = p.residual(z[:M] - dz[:M], z[M] - dz[M], z[M + 1] - dz[M + 1], jacobian=False)[0]
        J[:, i] = (rp - rm) / (2 * dz[i])
    return J


@pytest.mark.parametrize("name,extra", [
    ("rig-cfg1-lee", {}),
    ("rig-cfg1-lee-2dof", {}),
    ("aerofoil-r1", {"K_alpha": 37.547}),
])
def test_analytic_jacobian_matches_finite_differences(name, extra):
    """Eqs 3.15-3.17: analytic dR/d(a, omega, V) against central differences (truncation ~1e-10 rel)."""
    sys_ = get_model(name, **extra)
    p = HBMProblem(sys_, 5)
    rng = np.random.default_rng(3)
    z = np.concatenate([0.05 * rng.normal(size=p.size), [15.0, 16.0]])
    _, J, _, _ = p.residual(z[: p.size], z[-2], z[-1])
    Jfd = _fd_jacobian(p, z)
    assert np.abs(J - Jfd).max() <= 1e-7 * np.abs(J).max()


def test_jacobian_with_two_nonlinear_dofs():
    """Coupled nonlinear DoFs (m = 2) exercise the off-diagonal AFT blocks."""
    base = get_model("rig-cfg1-lee")
    so = base.second_order
    Minv = np.linalg.inv(so.M - so.A[0])
    N = base.n_dof
    qn = np.zeros((2 * N, 2))
    qn[:N, 0] = -Minv[:, base.dofs.index("alpha")]
    qn[:N, 1] = -Minv[:, base.dofs.index("h")]
    sys_ = System.from_first_order("two-nl", base.dofs, base.Q_coeffs, qn,
                                   list(base.nonlinearities) + [Polynomial("h", (3,), (2.0e6,))])
    p = HBMProblem(sys_, 4)
    assert p.m == 2
    rng = np.random.default_rng(5)
    z = np.concatenate([0.02 * rng.normal(size=p.size), [15.0, 16.0]])
    _, J, _, _ = p.residual(z[: p.size], z[-2], z[-1])
    assert np.abs(J - _fd_jacobian(p, z)).max() <= 1e-7 * np.abs(J).max()


def test_freeplay_condensation_is_regular_with_zero_pitch_stiffness():
    """K_alpha = 0 makes Q singular; the bordered condensation still gives finite W_0."""
    sys_ = get_model("aerofoil-r1-freeplay")
    assert np.linalg.matrix_rank(sys_.Q(20.0)) < sys_.n_state
    cond = HBMProblem(sys_, 4).condense(20.0, 20.0)
    assert np.all(np.isfinite(cond.W)) and abs(cond.W[0, 0, 0]) < 1e-9  # zero static pitch stiffness


def test_single_dof_condensation_matches_the_general_products():
    """The m = 1 fast path of the condensation (vector products) gives the general batched products:
    dW/domega = -i k B^-1[n:, :n] Y and dW/dV = B^-1[n:, :n] (Q' Y + q_n' W), to rounding."""
    for name, omega, V in (("rig-cfg1-lee", 15.3, 16.0), ("aerofoil-r1-freeplay", 20.0, 20.0)):
        p = HBMProblem(get_model(name), 5)
        cond = p.condense(omega, V)
        Q, dQ, qn, dqn = p.matrices(V)
        n = p.n
        B = np.zeros((p.harmonics + 1, n + 1, n + 1), dtype=complex)
        B[:, :n, :n] = 1j * omega * np.arange(p.harmonics + 1)[:, None, None] * np.eye(n) - Q
        B[:, :n, n:] = -qn
        B[:, n:, :n] = p._Ev
        Binv = np.linalg.inv(B)
        Y, W, Bn = Binv[:, :n, n:], Binv[:, n:, n:], Binv[:, n:, :n]
        dWo = -1j * np.arange(p.harmonics + 1)[:, None, None] * (Bn @ Y)
        rhs = dQ @ Y + (0 if dqn is None else dqn @ W)
        for got, ref in ((cond.W, W), (cond.dW_domega, dWo), (cond.dW_dV, Bn @ rhs)):
            assert got.shape == ref.shape
            assert np.allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
        assert np.allclose(cond.w3, np.stack([W[:, 0, 0], dWo[:, 0, 0], (Bn @ rhs)[:, 0, 0]]), rtol=1e-12,
                           atol=1e-12 * np.abs(cond.w3).max())


def test_df_samples_are_those_of_the_orbit_asked_for():
    """The Hill tracker reuses the AFT's df_nl samples only for the very orbit the AFT evaluated: a
    different orbit gets its own samples (no Jacobian of another point leaks into stability)."""
    sys_ = get_model("rig-cfg1-lee")
    p = HBMProblem(sys_, 6)
    rng = np.random.default_rng(3)
    a1, a2 = (0.02 * rng.standard_normal((2 * 6 + 1, 1)) for _ in range(2))
    p.aft(a1)
    fresh = lambda a: sys_.df_nl((p.basis.E @ a).T)  # noqa: E731
    assert np.array_equal(p.df_samples(a1), fresh(a1))
    assert np.array_equal(p.df_samples(a2), fresh(a2))
    assert not np.allclose(fresh(a1), fresh(a2))
    a3 = a1.copy()
    a3[3, 0] += 1e-12  # one coefficient off by a rounding-sized amount: not the same orbit
    assert np.array_equal(p.df_samples(a3), fresh(a3))


def test_full_state_residual_vanishes_on_a_converged_lco(rig_h8):
    """Cross-check: the condensed solution satisfies the uncondensed Eq 3.9 on all 2N states."""
    pt = rig_h8.points_at_speed(16.0)[-1]
    p = rig_h8.problem
    res = p.full_state_residual(pt.states, pt.omega, pt.V)
    scale = np.abs(pt.omega * (p.basis.D @ pt.states)).max()
    assert np.abs(res).max() < 1e-9 * scale


def test_bad_inputs():
    sys_ = get_model("rig-cfg1-lee")
    with pytest.raises(ParameterError, match="harmonics"):
        HBMProblem(sys_, 0)
    with pytest.raises(ParameterError, match="n_time"):
        fourier_basis(5, 4)
    with pytest.raises(ShapeError, match="shape"):
        HBMProblem(sys_, 3).full_state_residual(np.zeros((3, 6)), 15.0, 16.0)
    linear = System.from_first_order("lin", sys_.dofs, sys_.Q_coeffs, np.zeros(sys_.n_state))
    with pytest.raises(ParameterError, match="no nonlinear"):
        HBMProblem(linear, 3)
