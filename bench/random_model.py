"""Random but physical large second-order models (benchmarks and scale tests).

``M``, ``K`` symmetric positive definite (a random congruence ``T^T diag T`` of modal mass and
stiffness with natural frequencies spread over a decade), light Rayleigh damping, aerodynamic
damping ``B(V) = V B1`` (negative semi-definite: it damps) and a non-symmetric circulatory
stiffness ``C(V) = V^2 C2`` coupling the two lowest modes strongly (bending-torsion-like) and all
modes weakly, scaled so that the model flutters near ``v_flutter``.  A cubic stiffness acts on
one or two DoFs.  Units SI (m/s, s); the DoFs are generalised coordinates ``q1 ... qN``.

(Formerly ``flutterlab.models.examples.random_model``: it calls the linear analysis to place the
flutter speed, so it lives beside the benchmarks that use it, not in the models layer.)
"""

from __future__ import annotations

import numpy as np

from flutterlab.linear import linear_analysis
from flutterlab.models.nonlinearity import Polynomial
from flutterlab.models.system import System

__all__ = ["random_second_order", "second_order_text"]


def _matrices(n, rng):
    omega = np.sort(2 * np.pi * rng.uniform(1.0, 10.0, n))
    omega[:2] = 2 * np.pi * np.array([1.5, 2.5])  # the flutter pair
    T = np.eye(n) + 0.3 * rng.standard_normal((n, n)) / np.sqrt(n)
    M = T.T @ T
    K = T.T @ np.diag(omega ** 2) @ T
    D = 1e-3 * M + 2e-4 * K
    B1 = -T.T @ np.diag(0.02 * omega) @ T
    C2m = 1e-4 * rng.standard_normal((n, n)) * np.outer(omega, omega) / omega.max()
    C2m[0, 1] += 0.08 * omega[0] * omega[1]
    C2m[1, 0] -= 0.02 * omega[0] * omega[1]
    C2 = T.T @ C2m @ T
    return M, D, K, B1, C2


def random_second_order(n_dof: int, n_nonlinear: int = 1, seed: int = 0, v_flutter: float = 40.0,
                        cubic: float = 1e3) -> System:
    """An ``n_dof``-DoF random physical model (module docstring), flutter near ``v_flutter`` m/s.

    ``n_nonlinear`` (1 or 2) cubic springs of coefficient ``cubic`` (N/m^3 per unit modal mass) act
    on ``q1`` (and ``q2``).  Reproducible: ``seed`` feeds ``numpy.random.default_rng``.
    """
    rng = np.random.default_rng(seed)
    M, D, K, B1, C2 = _matrices(int(n_dof), rng)
    dofs = [f"q{i + 1}" for i in range(n_dof)]
    nls = [Polynomial(dofs[i], (3,), (float(cubic),), (f"k3_{dofs[i]}",)) for i in range(n_nonlinear)]
    sysm = System.from_second_order(f"random-{n_dof}", dofs, M, D, K, None, [0 * B1, B1], [0 * C2, 0 * C2, C2],
                                    nls, check_symmetry=False)
    la = linear_analysis(sysm, 0.0, 400.0, method="adaptive")
    if la.onsets:  # rescale the circulatory stiffness so the first onset sits near v_flutter
        C2 = C2 * (la.first_flutter().V / v_flutter) ** 2
        sysm = System.from_second_order(f"random-{n_dof}", dofs, M, D, K, None, [0 * B1, B1], [0 * C2, 0 * C2, C2],
                                        nls, check_symmetry=False)
    return sysm


def _m(a) -> str:
    return "[" + ",\n  ".join("[" + ", ".join(repr(float(x)) for x in row) + "]" for row in a) + "]"


def second_order_text(sysm: System) -> str:
    """Version-2 model-file text of a :func:`random_second_order` system (second-order form)."""
    so = sysm.second_order
    lines = ["format_version = 2", f'name = "{sysm.name}"', "dofs = [" + ", ".join(f'"{d}"' for d in sysm.dofs) + "]",
             "speed_range = [0.0, 100.0]", "", "[second_order]", f"M = {_m(so.M)}", f"D = {_m(so.D)}",
             f"K = {_m(so.K)}", "", "[second_order.B]", f'"V" = {_m(so.B[1])}', "", "[second_order.C]",
             f'"V^2" = {_m(so.C[2])}']
    for nl in sysm.nonlinearities:
        lines += ["", "[[nonlinearity]]", f'dof = "{nl.dof}"', 'kind = "polynomial"', f"powers = {list(nl.powers)}",
                  f"coefficients = {[float(c) for c in nl.coefficients]}",
                  "names = [" + ", ".join(f'"{x}"' for x in nl.names) + "]"]
    return "\n".join(lines) + "\n"
