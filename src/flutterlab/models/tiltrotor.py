"""TR9: 9-DoF gimballed proprotor on a cantilever wing (Johnson 1974 type), reconstructed.

Implements the flutterlab test case **"TR9-Johnson74-recon v1"** of
``shared/models/tiltrotor.md`` (the "spec"; the thesis App. C is not implementable as
printed, spec §2.7), with the companion listings ``tiltrotor-hub-form.txt`` (component form)
and ``tiltrotor-matrices.txt`` (Lagrange form).

Degrees of freedom (spec §2.1, thesis Eq. 6.4 order)::

    x = [beta_1C, beta_1S, zeta_1C, zeta_1S, beta_0, zeta_0, q1, q2, p]

* ``beta_1C``, ``beta_1S``: gimbal (tip-path-plane) tilts relative to the shaft, rad;
* ``zeta_1C``, ``zeta_1S``: cyclic lag bending, rad;
* ``beta_0``, ``zeta_0``: collective flap (coning) and collective lag, rad;
* ``q1``, ``q2``: wing beamwise / chordwise bending, tip displacement divided by the wing
  semispan y_Tw (m/m, "rad"); ``p``: wing tip torsion, rad.

Normalised ("starred") equations (spec §2.2, §2.6), in rotor azimuth ``psi = Omega t``::

    M* x'' + D*(lambda) x' + K*(lambda) x + f*(x) = 0,     lambda = V / (Omega R)

with the cyclic-rotor and wing rows divided by ``(N/2) I_b Omega^2`` and the collective rows
(beta_0, zeta_0) by ``N I_b Omega^2``.  Two independent codings of ``M*, D*, K*`` are kept:

* :func:`component_matrices`: the rotor + hub-load 12x12 matrices of spec §2.4
  (:func:`hub_form_matrices`) assembled with the hub kinematics ``h = T q`` of spec §2.3
  (:func:`hub_transformation`) and the wing/pylon matrices (:func:`wing_matrices`);
* :func:`lagrange_matrices`: the 9x9 Lagrange-form entries of spec §2.6 coded directly.

The :class:`~flutterlab.models.System` of the preset ``tr9`` is in **SI units and physical
time** (seconds): row ``i`` of the normalised equation is multiplied by its normalising
moment and time is rescaled (``d/dpsi = Omega^-1 d/dt``)::

    M = S M*,   D = Omega S D*,   K = Omega^2 S K*,   f_nl = Omega^2 S f*,
    S = diag(N/2, N/2, N/2, N/2, N, N, N/2, N/2, N/2) * I_b

so that ``M`` is in kg m^2, ``D`` in N m s, ``K`` in N m (per rad of the generalised
coordinates), the generalised forces in N m, V in m/s and the eigenvalues of ``Q(V)`` in 1/s:
**divide by Omega (48 rad/s) to obtain the per-rev eigenvalues quoted in the spec** (spec §2.8).
The row scaling makes ``M`` symmetric (the factor-2 pairs of the starred form cancel).

The rotor aerodynamic coefficients (spec §2.5) are not polynomial in V, so the preset's
``Q(V)`` is evaluated from the matrices at each V (``Q_coeffs`` is None); ``q_n`` is constant.

Nonlinearity (spec §3, thesis Eq. C.8, averaged/autonomous form): :class:`AveragedFlapSpring`
on rows beta_1C, beta_1S, beta_0 with the dimensionless per-blade coefficients ``Kb2``,
``Kb3`` (relative to ``I_b Omega^2``, spec [A13]).

Options (spec §2.7, §4, §6), each a named physical parameter of the preset, off by default
unless the spec's baseline includes it:

================  =========================  ======================================================
name              default                    meaning / spec regression value of the first onset
================  =========================  ======================================================
``K_P``           tan(-15 deg) = -0.2679     pitch-flap coupling [A8] (baseline); 0 -> 331.7 m/s
``rho``           1.225 kg/m^3               air density [A3] (baseline); 1.0 -> 292.4 m/s
``wing_aero``     0 (off)                    quasi-steady strip wing aero [A7]; 1 -> 274.1 m/s
``C_pq``          0 (off)                    thesis C_pq* in K97 [T8]; 0.667 -> 273.9 m/s
``B``, ``r0``     1, 0 (off)                 tip loss / root cut-out; 0.97, 0.1 -> 276.9 m/s
``omit_D29``      0 (off)                    thesis-literal [T2] (D29 = 0): 250.66 m/s, 1.051/rev
                                             (p-dominated; the spec quotes 244 m/s, 1.07/rev)
``omit_M49``      0 (off)                    thesis-literal [T3] (M49 = 0); with omit_D29: 5.75 m/s
================  =========================  ======================================================

The wing-aero lift slope ``a_w`` is not given in the spec; ``a_w = 2 pi`` (default) reproduces
its wing-aero numbers (274.1 m/s, third onset 347 m/s, det K = 0 at 632 m/s), 5.7 does not
(350.1, 663 m/s).  ``x_A`` is in fractions of the wing chord c_w.

Beware the thesis' double use of "K_p" ([T7]): here ``K_P`` (capital P) is the pitch-flap
coupling tan(delta_3) and ``K_p`` (lower-case p) the wing torsion stiffness of Table C.1 in
N m/rad.  Names are case-sensitive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Callable

import numpy as np

from ..errors import ParameterError, check_finite
from .nonlinearity import Nonlinearity
from .system import SecondOrder, System

__all__ = [
    "VERSION",
    "DOFS",
    "HUB_MOTIONS",
    "TABLE_C1",
    "ASSUMED",
    "OPTIONS",
    "DEFAULTS",
    "NONLINEAR_SETS",
    "derived_parameters",
    "aero_integrals",
    "aero_integrals_dlam",
    "aero_coefficients",
    "hub_transformation",
    "hub_form_matrices",
    "wing_matrices",
    "component_matrices",
    "lagrange_matrices",
    "johnson_form",
    "row_scaling",
    "si_matrices",
    "AveragedFlapSpring",
    "TR9System",
    "build_tr9",
    "tr9_preset",
]

VERSION = "TR9-Johnson74-recon v1"

#: second-order DoF names (spec §2.1)
DOFS = ("beta_1C", "beta_1S", "zeta_1C", "zeta_1S", "beta_0", "zeta_0", "q1", "q2", "p")
#: hub motions h = [x_p, y_p, z_p, alpha_x, alpha_y, alpha_z] (spec §2.3), lengths / R, angles in rad
HUB_MOTIONS = ("x_p", "y_p", "z_p", "alpha_x", "alpha_y", "alpha_z")

#: Thesis Table C.1 (spec §2.9).  Dimensional entries in SI; starred quantities dimensionless.
TABLE_C1 = {
    "R": 3.82,  # rotor radius, m
    "Omega": 48.0,  # rotor speed, rad/s
    "N": 3.0,  # number of blades
    "c": 0.356,  # blade chord, m
    "a": 5.7,  # blade lift-curve slope, 1/rad
    "I_b": 142.0,  # blade flap inertia (normalising inertia), kg m^2
    "h_p": 1.306,  # mast height (wing e.a. to hub), m
    "I_beta": 1.0,  # I_beta*  (gimbal flap inertia / I_b)
    "I_beta0": 0.779,  # I_beta0* (coning inertia / I_b)
    "I_zeta": 0.670,  # I_zeta*
    "I_zeta0": 0.670,  # I_zeta0*
    "S_zeta": 1.035,  # S_zeta*  (lag first moment R / I_b)
    "S_beta0": 1.212,  # S_beta0*
    "M_b": 6.16,  # M_b* (blade + hub share) mass R^2 / I_b
    "nu_beta": 1.0175,  # gimbal flap frequency, /rev
    "nu_beta0": 1.85,  # coning frequency, /rev
    "nu_zeta": 1.3847,  # cyclic lag frequency, /rev
    "nu_zeta0": 1.3847,  # collective lag frequency, /rev
    "g_beta": 0.001,  # structural loss factors
    "g_beta0": 0.005,
    "g_zeta": 0.005,
    "g_zeta0": 0.005,
    "y_Tw": 5.092,  # wing semispan, m
    "c_w": 1.578,  # wing chord, m (optional wing aero only)
    "K_q1": 9.2e6,  # wing beam bending stiffness, N m/rad
    "K_q2": 2.5e7,  # wing chord bending stiffness, N m/rad
    "K_p": 1.77e6,  # wing torsion stiffness, N m/rad (NOT the pitch-flap coupling, [T7])
    "C_q1": 9030.0,  # wing damping, N m s/rad
    "C_q2": 2.73e4,
    "C_p": 955.0,
    "I_qw": 4.03,  # wing bending inertia*
    "I_pw": 0.0141,  # wing torsion inertia*
    "S_w": 2.88,  # wing static moment*
    "m_P": 76.9,  # pylon mass* (mass R^2 / ((N/2) I_b))
    "I_Px": 1.086,  # pylon yaw inertia*
    "I_Py": 1.206,  # pylon pitch inertia*
}

#: Assumptions of the spec (§2.9, [A3], [A8]-[A11]) - the baseline, not "options"
ASSUMED = {
    "K_P": math.tan(math.radians(-15.0)),  # pitch-flap coupling tan(delta_3) [A8]
    "rho": 1.225,  # air density, kg/m^3 [A3]
    "I_betaalpha": 1.0,  # I_beta_alpha* [A9]
    "I_zeta0alpha": 0.80,  # I_zeta0_alpha* [A10]
    "eta": 2.0,  # wing tip slope factor [A11]
}

#: Optional features (spec §2.5, §2.7, §6), all off by default
OPTIONS = {
    "wing_aero": 0.0,  # 1: quasi-steady strip-theory wing aero [A7]
    "a_w": 2.0 * math.pi,  # wing lift-curve slope, 1/rad (used when wing_aero = 1)
    "x_A": 0.25,  # wing a.c. ahead of the e.a., fraction of c_w (used when wing_aero = 1)
    "C_pq": 0.0,  # thesis C_pq* added to K97 [T8]; thesis value 0.667
    "B": 1.0,  # tip-loss factor: rotor aero integrals end at r = B
    "r0": 0.0,  # root cut-out: rotor aero integrals start at r = r0
    "omit_D29": 0.0,  # 1: thesis-literal D29 = 0 [T2]
    "omit_M49": 0.0,  # 1: thesis-literal M49 = 0 [T3]
}

#: thesis C_pq* value (Table C.1), for C_pq=C_PQ_THESIS
C_PQ_THESIS = 0.667

DEFAULTS = {**TABLE_C1, **ASSUMED, **OPTIONS}

#: the thesis' nonlinear parameter sets (Kb2, Kb3), dimensionless per blade (spec §3, [A13])
NONLINEAR_SETS = {"set1": (-31.32, 590.6), "set2": (-20.04, 379.0)}

#: number of Gauss-Legendre points of the radial aero integrals (spec §2.5)
N_GAUSS = 200

UNITS = {
    "R": "m", "Omega": "rad/s", "N": "-", "c": "m", "a": "1/rad", "I_b": "kg m^2", "h_p": "m",
    "y_Tw": "m", "c_w": "m", "K_q1": "N m/rad", "K_q2": "N m/rad", "K_p": "N m/rad",
    "C_q1": "N m s/rad", "C_q2": "N m s/rad", "C_p": "N m s/rad", "nu_beta": "/rev", "nu_beta0": "/rev",
    "nu_zeta": "/rev", "nu_zeta0": "/rev", "rho": "kg/m^3", "a_w": "1/rad", "x_A": "c_w",
    "K_P": "-", "Kb2": "I_b Omega^2 / rad^3 (per blade)", "Kb3": "I_b Omega^2 / rad^5 (per blade)",
    "beta_1C": "rad", "beta_1S": "rad", "zeta_1C": "rad", "zeta_1S": "rad", "beta_0": "rad",
    "zeta_0": "rad", "q1": "m/m (tip displacement / y_Tw)", "q2": "m/m (tip displacement / y_Tw)", "p": "rad",
}


# --------------------------------------------------------------------------- parameters
def _params(params: dict) -> dict:
    """Defaults completed with ``params``; validated (finite, admissible)."""
    unknown = [k for k in params if k not in DEFAULTS]
    if unknown:
        raise ParameterError(
            f"unknown tiltrotor parameter(s) {', '.join(map(repr, unknown))}; known: {', '.join(sorted(DEFAULTS))}"
        )
    p = dict(DEFAULTS)
    for k, v in params.items():
        p[k] = check_finite(k, v)
    for k in ("R", "Omega", "c", "a", "I_b", "y_Tw", "c_w", "I_beta", "I_beta0", "I_zeta", "I_zeta0"):
        if not p[k] > 0:
            raise ParameterError(f"tiltrotor parameter {k!r} must be > 0, got {p[k]:g}")
    for k in ("g_beta", "g_beta0", "g_zeta", "g_zeta0", "C_q1", "C_q2", "C_p", "M_b", "m_P", "I_qw", "I_pw",
              "I_Px", "I_Py", "a_w", "h_p", "r0", "rho"):
        if p[k] < 0:
            raise ParameterError(f"tiltrotor parameter {k!r} must be >= 0, got {p[k]:g}")
    if p["N"] != int(p["N"]) or p["N"] < 3:
        raise ParameterError(f"tiltrotor parameter 'N' (blades) must be an integer >= 3, got {p['N']:g}")
    if not 0 <= p["r0"] < p["B"] <= 1:
        raise ParameterError(f"need 0 <= r0 < B <= 1, got r0={p['r0']:g}, B={p['B']:g}")
    if p["nu_beta"] < 1:
        raise ParameterError(f"tiltrotor parameter 'nu_beta' must be >= 1 /rev, got {p['nu_beta']:g}")
    if p["nu_beta0"] < 1:
        raise ParameterError(f"tiltrotor parameter 'nu_beta0' must be >= 1 /rev, got {p['nu_beta0']:g}")
    for k in ("wing_aero", "omit_D29", "omit_M49"):
        if p[k] not in (0.0, 1.0):
            raise ParameterError(f"tiltrotor flag {k!r} must be 0 or 1, got {p[k]:g}")
    return p


def derived_parameters(**params) -> dict:
    """Derived quantities of spec §2.2 / §2.9 (starred = dimensionless).

    ``gamma`` (Lock number rho a c R^4 / I_b), ``yT = y_Tw / R``, ``hbar = h_p / R``,
    ``ref = (N/2) I_b Omega^2`` (N m), ``Kq1s, Kq2s, Kps`` (K / ref), ``Cq1s, Cq2s, Cps``
    (C / ((N/2) I_b Omega)), ``c_b, c_b0, c_z, c_z0`` (rotating-frame structural damping,
    g as a loss factor [A4]), ``OmegaR`` (m/s).
    """
    p = _params(params)
    half = p["N"] / 2.0
    ref = half * p["I_b"] * p["Omega"] ** 2
    refd = half * p["I_b"] * p["Omega"]
    return {
        "gamma": p["rho"] * p["a"] * p["c"] * p["R"] ** 4 / p["I_b"],
        "yT": p["y_Tw"] / p["R"],
        "hbar": p["h_p"] / p["R"],
        "ref": ref,
        "OmegaR": p["Omega"] * p["R"],
        "Kq1s": p["K_q1"] / ref,
        "Kq2s": p["K_q2"] / ref,
        "Kps": p["K_p"] / ref,
        "Cq1s": p["C_q1"] / refd,
        "Cq2s": p["C_q2"] / refd,
        "Cps": p["C_p"] / refd,
        "c_b": p["I_beta"] * p["g_beta"] * math.sqrt(p["nu_beta"] ** 2 - 1.0),
        "c_b0": p["I_beta0"] * p["g_beta0"] * math.sqrt(p["nu_beta0"] ** 2 - 1.0),
        "c_z": p["I_zeta"] * p["g_zeta"] * p["nu_zeta"],
        "c_z0": p["I_zeta0"] * p["g_zeta0"] * p["nu_zeta0"],
    }


# --------------------------------------------------------------------------- rotor aero
@lru_cache(maxsize=16)
def _gauss(r0: float, B: float, n: int = N_GAUSS):
    x, w = np.polynomial.legendre.leggauss(n)
    r = 0.5 * (B - r0) * x + 0.5 * (B + r0)
    w = 0.5 * (B - r0) * w
    return r, w, np.stack([w, w * r, w * r * r], axis=1)  # (n, 3): weights times r^k


_F_NAMES = ("Fzth", "FzP", "FzT", "Fxth", "FxP", "FxT")


def _integrate(F: np.ndarray, Wk: np.ndarray) -> dict:
    J = F @ Wk  # (6, 3)
    return {f"J_{name}_{k}": float(J[i, k]) for i, name in enumerate(_F_NAMES) for k in (0, 1, 2)}


def aero_integrals(lam: float, B: float = 1.0, r0: float = 0.0, n: int = N_GAUSS) -> dict:
    """Radial integrals ``J_<F>_<k> = int_r0^B r^k F dr`` of the section-load derivatives (spec §2.5).

    Zero-load trim [A5]: ``u_T = r``, ``u_P = lambda``, ``U = sqrt(r^2 + lambda^2)``; loads per
    unit length normalised by ``rho a c (Omega R)^2``; rigid mode shapes [A6]::

        FzTh = U r / 2      FzP = -r^2 / (2U)      FzT = r lambda / (2U)
        FxTh = U lambda / 2 FxP = -r lambda / (2U) FxT = lambda^2 / (2U)

    ``n``-point Gauss-Legendre quadrature on [r0, B] (200 points on [0, 1] as in the spec;
    ``B < 1`` is tip loss, ``r0 > 0`` a root cut-out).  Keys as in ``tiltrotor-matrices.txt``:
    ``J_FzP_1`` etc., for all six loads and k = 0, 1, 2.
    """
    return _integrate(_loads(float(lam), float(r0), float(B), int(n)), _gauss(float(r0), float(B), int(n))[2])


def _loads(lam, r0, B, n):
    r = _gauss(r0, B, n)[0]
    U = np.sqrt(r * r + lam * lam)
    return np.stack([0.5 * U * r, -0.5 * r * r / U, 0.5 * r * lam / U,
                     0.5 * U * lam, -0.5 * r * lam / U, 0.5 * lam * lam / U])


def _loads_dlam(lam, r0, B, n):
    r = _gauss(r0, B, n)[0]
    U = np.sqrt(r * r + lam * lam)
    U3 = U**3
    return np.stack([0.5 * r * lam / U, 0.5 * r * r * lam / U3, 0.5 * r**3 / U3,
                     0.5 * U + 0.5 * lam * lam / U, -0.5 * r**3 / U3, lam / U - 0.5 * lam**3 / U3])


_J_KEYS = tuple(f"J_{n}_{k}" for n in ("Fzth", "FzP", "FzT", "Fxth", "FxP", "FxT") for k in (0, 1, 2))


def aero_integrals_dlam(lam: float, B: float = 1.0, r0: float = 0.0, n: int = N_GAUSS) -> dict:
    """Derivatives ``d J / d lambda`` of :func:`aero_integrals` (analytic integrands, same quadrature)."""
    return _integrate(_loads_dlam(float(lam), float(r0), float(B), int(n)), _gauss(float(r0), float(B), int(n))[2])


def aero_coefficients(lam: float, B: float = 1.0, r0: float = 0.0, n: int = N_GAUSS) -> dict:
    """Johnson-letter rotor aero coefficients of spec §2.5 at inflow ratio ``lam = V/(Omega R)``.

    Keys: Mth, Mbd, Mmu, Mzd, Mlam, Tth, Tbd, Tlam, Tzd, Qth, Qbd, Qzd, Qlam, Qmu, Hth, Hbd, Hmu,
    Hzd, Rmu (= 0 in the zero-load trim).  All dimensionless (loads / rho a c (Omega R)^2).
    """
    J = aero_integrals(lam, B, r0, n)
    return {
        "Mth": J["J_Fzth_1"], "Mbd": J["J_FzP_2"], "Mmu": J["J_FzT_1"], "Mzd": J["J_FzT_2"], "Mlam": J["J_FzP_1"],
        "Tth": J["J_Fzth_0"], "Tbd": J["J_FzP_1"], "Tlam": J["J_FzP_0"], "Tzd": J["J_FzT_1"],
        "Qth": J["J_Fxth_1"], "Qbd": J["J_FxP_2"], "Qzd": J["J_FxT_2"], "Qlam": J["J_FxP_1"], "Qmu": J["J_FxT_1"],
        "Hth": J["J_Fxth_0"], "Hbd": J["J_FxP_1"], "Hmu": J["J_FxT_0"], "Hzd": J["J_FxT_1"],
        "Rmu": 0.0,
    }


# --------------------------------------------------------------------------- component form
def hub_transformation(yT: float, hbar: float, eta: float) -> np.ndarray:
    """Hub kinematics ``h = T q`` of spec §2.3 (unswept wing [A2]), shape (6, 3).

    Rows ``[x_p, y_p, z_p, alpha_x, alpha_y, alpha_z]`` (lengths / R, angles rad), columns
    ``[q1, q2, p]``.
    """
    T = np.zeros((6, 3))
    T[0, 0], T[0, 2] = yT, hbar  # x_p = yT q1 + hbar p
    T[1, 1] = -eta * hbar  # y_p = -eta hbar q2
    T[2, 1] = yT  # z_p = yT q2
    T[3, 1] = eta  # alpha_x = eta q2
    T[4, 2] = 1.0  # alpha_y = p
    T[5, 0] = -eta  # alpha_z = -eta q1
    return T


def hub_form_matrices(V: float, **params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotor + hub-load matrices ``(M_h, D_h, K_h)``, each 12x12, normalised (spec §2.4).

    Coordinates ``[beta_1C, beta_1S, zeta_1C, zeta_1S, beta_0, zeta_0, x_p, y_p, z_p, alpha_x,
    alpha_y, alpha_z]``; rows 1-6 the rotor equations, rows 7-12 the generalised rotor loads
    conjugate to the hub motions (``tiltrotor-hub-form.txt``).  Time is rotor azimuth psi.
    """
    p = _params(params)
    d = derived_parameters(**params)
    lam = float(V) / d["OmegaR"]
    return _hub_form(aero_integrals(lam, p["B"], p["r0"]), lam, p, d)


def _hub_form(J: dict, lam: float, p: dict, d: dict):
    """:func:`hub_form_matrices` from given radial integrals ``J`` and inflow ratio ``lam``
    (affine in J at fixed lam, and every lam term carries a J: used for the fast evaluator)."""
    g = d["gamma"]
    KP = p["K_P"]
    Ib, Iba, Iz0a = 1.0, p["I_betaalpha"], p["I_zeta0alpha"]
    Ibe, Ib0, Iz, Iz0 = p["I_beta"], p["I_beta0"], p["I_zeta"], p["I_zeta0"]
    Sz, Sb0, Mb = p["S_zeta"], p["S_beta0"], p["M_b"]
    cb, cb0, cz, cz0 = d["c_b"], d["c_b0"], d["c_z"], d["c_z0"]
    nub, nub0, nuz, nuz0 = p["nu_beta"], p["nu_beta0"], p["nu_zeta"], p["nu_zeta0"]
    FzP0, FzP1, FzP2 = J["J_FzP_0"], J["J_FzP_1"], J["J_FzP_2"]
    FzT1, FzT2 = J["J_FzT_1"], J["J_FzT_2"]
    Fzth0, Fzth1 = J["J_Fzth_0"], J["J_Fzth_1"]
    FxP1, FxP2 = J["J_FxP_1"], J["J_FxP_2"]
    FxT0, FxT1, FxT2 = J["J_FxT_0"], J["J_FxT_1"], J["J_FxT_2"]
    Fxth0, Fxth1 = J["J_Fxth_0"], J["J_Fxth_1"]

    b1c, b1s, z1c, z1s, b0, z0, xp, yp, zp, ax, ay, az = range(12)
    M = np.zeros((12, 12))
    D = np.zeros((12, 12))
    K = np.zeros((12, 12))
    # ---- M
    M[b1c, b1c], M[b1c, ay] = Ibe, -Iba
    M[b1s, b1s], M[b1s, ax] = Ibe, Iba
    M[z1c, z1c], M[z1c, yp] = Iz, -Sz
    M[z1s, z1s], M[z1s, xp] = Iz, Sz
    M[b0, b0], M[b0, zp] = Ib0, Sb0
    M[z0, z0], M[z0, az] = Iz0, -Iz0a
    M[xp, z1s], M[xp, xp] = Sz, 2 * Mb
    M[yp, z1c], M[yp, yp] = -Sz, 2 * Mb
    M[zp, b0], M[zp, zp] = 2 * Sb0, 2 * Mb
    M[ax, b1s], M[ax, ax] = Iba, Ib
    M[ay, b1c], M[ay, ay] = -Iba, Ib
    M[az, z0], M[az, az] = -2 * Iz0a, 2 * Ib
    # ---- D
    D[b1c, b1c] = -FzP2 * g + cb
    D[b1c, b1s] = 2 * Ibe
    D[b1c, z1c] = FzT2 * g
    D[b1c, yp] = -FzT1 * g
    D[b1c, ax] = 2 * Iba
    D[b1c, ay] = FzP2 * g
    D[b1s, b1c] = -2 * Ibe
    D[b1s, b1s] = -FzP2 * g + cb
    D[b1s, z1s] = FzT2 * g
    D[b1s, xp] = FzT1 * g
    D[b1s, ax] = -FzP2 * g
    D[b1s, ay] = 2 * Iba
    D[z1c, b1c] = -FxP2 * g
    D[z1c, z1c] = FxT2 * g + cz
    D[z1c, z1s] = 2 * Iz
    D[z1c, yp] = -FxT1 * g
    D[z1c, ay] = FxP2 * g
    D[z1s, b1s] = -FxP2 * g
    D[z1s, z1c] = -2 * Iz
    D[z1s, z1s] = FxT2 * g + cz
    D[z1s, xp] = FxT1 * g
    D[z1s, ax] = -FxP2 * g
    D[b0, b0] = -FzP2 * g + cb0
    D[b0, z0] = FzT2 * g
    D[b0, zp] = -FzP1 * g
    D[b0, az] = -FzT2 * g
    D[z0, b0] = -FxP2 * g
    D[z0, z0] = FxT2 * g + cz0
    D[z0, zp] = -FxP1 * g
    D[z0, az] = -FxT2 * g
    D[xp, b1s] = -FxP1 * g
    D[xp, z1s] = FxT1 * g
    D[xp, xp] = FxT0 * g
    D[xp, ax] = -FxP1 * g
    D[yp, b1c] = FxP1 * g
    D[yp, z1c] = -FxT1 * g
    D[yp, yp] = FxT0 * g
    D[yp, ay] = -FxP1 * g
    D[zp, b0] = -2 * FzP1 * g
    D[zp, z0] = 2 * FzT1 * g
    D[zp, zp] = -2 * FzP0 * g
    D[zp, az] = -2 * FzT1 * g
    D[ax, b1c] = -2 * Iba
    D[ax, b1s] = -FzP2 * g
    D[ax, z1s] = FzT2 * g
    D[ax, xp] = FzT1 * g
    D[ax, ax] = -FzP2 * g
    D[ax, ay] = 2 * Ib
    D[ay, b1c] = FzP2 * g
    D[ay, b1s] = -2 * Iba
    D[ay, z1c] = -FzT2 * g
    D[ay, yp] = FzT1 * g
    D[ay, ax] = -2 * Ib
    D[ay, ay] = -FzP2 * g
    D[az, b0] = 2 * FxP2 * g
    D[az, z0] = -2 * FxT2 * g
    D[az, zp] = 2 * FxP1 * g
    D[az, az] = 2 * FxT2 * g
    # ---- K
    K[b1c, b1c] = Ibe * nub**2 - Ibe + Fzth1 * KP * g
    K[b1c, b1s] = -FzP2 * g + cb
    K[b1c, z1s] = FzT2 * g
    K[b1c, ax] = -FzT1 * g * lam
    K[b1s, b1c] = FzP2 * g - cb
    K[b1s, b1s] = Ibe * nub**2 - Ibe + Fzth1 * KP * g
    K[b1s, z1c] = -FzT2 * g
    K[b1s, ay] = -FzT1 * g * lam
    K[z1c, b1c] = Fxth1 * KP * g
    K[z1c, b1s] = -FxP2 * g
    K[z1c, z1c] = Iz * (nuz**2 - 1)
    K[z1c, z1s] = FxT2 * g + cz
    K[z1c, ax] = -FxT1 * g * lam
    K[z1s, b1c] = FxP2 * g
    K[z1s, b1s] = Fxth1 * KP * g
    K[z1s, z1c] = -FxT2 * g - cz
    K[z1s, z1s] = Iz * (nuz**2 - 1)
    K[z1s, ay] = -FxT1 * g * lam
    K[b0, b0] = Ib0 * nub0**2 + Fzth1 * KP * g
    K[z0, b0] = Fxth1 * KP * g
    K[z0, z0] = Iz0 * nuz0**2
    K[xp, b1c] = FxP1 * g
    K[xp, b1s] = Fxth0 * KP * g
    K[xp, z1c] = -FxT1 * g
    K[xp, ay] = -FxT0 * g * lam
    K[yp, b1c] = -Fxth0 * KP * g
    K[yp, b1s] = FxP1 * g
    K[yp, z1s] = -FxT1 * g
    K[yp, ax] = FxT0 * g * lam
    K[zp, b0] = 2 * Fzth0 * KP * g
    K[ax, b1c] = FzP2 * g
    K[ax, b1s] = Fzth1 * KP * g
    K[ax, z1c] = -FzT2 * g
    K[ax, ay] = -FzT1 * g * lam
    K[ay, b1c] = -Fzth1 * KP * g
    K[ay, b1s] = FzP2 * g
    K[ay, z1s] = -FzT2 * g
    K[ay, ax] = FzT1 * g * lam
    K[az, b0] = -2 * Fxth1 * KP * g
    return M, D, K


def wing_matrices(**params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wing/pylon matrices ``(M_w, D_w, K_w)`` on ``[q1, q2, p]``, normalised (spec §2.4, [A12])."""
    p = _params(params)
    d = derived_parameters(**params)
    yT, eta = d["yT"], p["eta"]
    Mw = np.zeros((3, 3))
    Mw[0, 0] = p["I_qw"] + p["m_P"] * yT**2
    Mw[1, 1] = p["I_qw"] + p["m_P"] * yT**2 + p["I_Px"] * eta**2
    Mw[2, 2] = p["I_Py"] + p["I_pw"]
    Mw[0, 2] = Mw[2, 0] = p["S_w"]
    Dw = np.diag([d["Cq1s"], d["Cq2s"], d["Cps"]])
    Kw = np.diag([d["Kq1s"], d["Kq2s"], d["Kps"]])
    return Mw, Dw, Kw


def _fixed_options(M, D, K, p):
    """Speed-independent options common to both codings (spec §2.7 [T2], [T3], [T8]), in place."""
    if p["omit_D29"]:
        D[1, 8] = 0.0
    if p["omit_M49"]:
        M[3, 8] = 0.0
    K[8, 6] += p["C_pq"]  # [T8]: C_pq* in K97 only
    return M, D, K


def _wing_aero_terms(p, d):
    """Optional wing aerodynamics [A7] as normalised ``(D1, K2)``: adds ``V D1`` to D*, ``V^2 K2`` to K*.

    Quasi-steady strip theory on the wing: lift per span ``L = 1/2 rho V^2 c_w a_w alpha`` with
    ``alpha = p (y/Y) - xdot_w / V``, ``x_w = Y (y/Y)^2 q1`` (Y = y_Tw), acting at ``x_A c_w``
    ahead of the elastic axis (nose-up moment).  Generalised forces (s = y/Y)::

        Q_q1 = Y^2 int_0^1 L s^2 ds,   Q_p = x_A c_w Y int_0^1 L s ds

    normalised by (N/2) I_b Omega^2 (stiffness) and (N/2) I_b Omega (damping, d/dpsi).
    Zero unless ``wing_aero = 1``.
    """
    D1 = np.zeros((9, 9))
    K2 = np.zeros((9, 9))
    if p["wing_aero"]:
        Y = p["y_Tw"]
        xa = p["x_A"] * p["c_w"]
        cla = 0.5 * p["rho"] * p["c_w"] * p["a_w"]
        ref = d["ref"]
        refd = ref / p["Omega"]
        K2[6, 8] = -cla * Y**2 / 4.0 / ref
        K2[8, 8] = -cla * xa * Y / 3.0 / ref
        D1[6, 6] = cla * Y**3 / 5.0 / refd
        D1[8, 6] = cla * xa * Y**2 / 4.0 / refd
    return D1, K2


def _options(M, D, K, V, p, d):
    """All options (fixed ones and the wing aero at speed V), in place."""
    _fixed_options(M, D, K, p)
    D1, K2 = _wing_aero_terms(p, d)
    D += float(V) * D1
    K += float(V) ** 2 * K2
    return M, D, K


def component_matrices(V: float, **params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised 9x9 ``(M*, D*, K*)`` at speed ``V`` (m/s) assembled from the component form.

    ``M = [[M_rr, M_rh T], [T^T M_hr, T^T M_hh T + M_w]]`` and likewise D, K (spec §2.4), with
    :func:`hub_form_matrices`, :func:`hub_transformation` and :func:`wing_matrices`; then the
    options (wing aero, C_pq, thesis-literal entries).  Time is rotor azimuth psi = Omega t.
    """
    p = _params(params)
    d = derived_parameters(**params)
    Mh, Dh, Kh = hub_form_matrices(V, **params)
    return _options(*_assemble(Mh, Dh, Kh, p, d), V, p, d)


def _assemble(Mh, Dh, Kh, p, d):
    """9x9 normalised matrices from the 12x12 component form, T and the wing matrices (spec §2.4)."""
    W = wing_matrices(**p)
    T = hub_transformation(d["yT"], d["hbar"], p["eta"])
    out = []
    for H, Xw in zip((Mh, Dh, Kh), W):
        X = np.zeros((9, 9))
        X[:6, :6] = H[:6, :6]
        X[:6, 6:] = H[:6, 6:] @ T
        X[6:, :6] = T.T @ H[6:, :6]
        X[6:, 6:] = T.T @ H[6:, 6:] @ T + Xw
        out.append(X)
    return out


def lagrange_matrices(V: float, **params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised 9x9 ``(M*, D*, K*)`` at speed ``V`` (m/s), coded directly from spec §2.6.

    The independent oracle of :func:`component_matrices` (same options applied).  Equation
    ``M* x'' + D* x' + K* x + f*(x) = 0`` in rotor azimuth psi.
    """
    p = _params(params)
    d = derived_parameters(**params)
    lam = float(V) / d["OmegaR"]
    A = aero_coefficients(lam, p["B"], p["r0"])
    g, h, yT, eta = d["gamma"], d["hbar"], d["yT"], p["eta"]
    KP, Ib = p["K_P"], 1.0
    I_beta, I_beta0, I_zeta, I_zeta0 = p["I_beta"], p["I_beta0"], p["I_zeta"], p["I_zeta0"]
    I_ba, I_z0a = p["I_betaalpha"], p["I_zeta0alpha"]
    S_zeta, S_beta0, Mb = p["S_zeta"], p["S_beta0"], p["M_b"]
    Iqw, Ipw, Sw, mP, IPx, IPy = p["I_qw"], p["I_pw"], p["S_w"], p["m_P"], p["I_Px"], p["I_Py"]
    c_b, c_b0, c_z, c_z0 = d["c_b"], d["c_b0"], d["c_z"], d["c_z0"]
    nu_b, nu_b0, nu_z, nu_z0 = p["nu_beta"], p["nu_beta0"], p["nu_zeta"], p["nu_zeta0"]
    Cq1, Cq2, Cp, Kq1, Kq2, Kp = d["Cq1s"], d["Cq2s"], d["Cps"], d["Kq1s"], d["Kq2s"], d["Kps"]
    Mth, Mbd, Mmu, Mzd, Mlam = A["Mth"], A["Mbd"], A["Mmu"], A["Mzd"], A["Mlam"]
    Tth, Tlam = A["Tth"], A["Tlam"]
    Qth, Qbd, Qzd, Qmu = A["Qth"], A["Qbd"], A["Qzd"], A["Qmu"]
    Hth, Hbd, Hmu = A["Hth"], A["Hbd"], A["Hmu"]

    M = np.zeros((10, 10))  # 1-based indices as in the spec
    D = np.zeros((10, 10))
    K = np.zeros((10, 10))
    M[1, 1] = I_beta
    M[1, 9] = -I_ba
    M[2, 2] = I_beta
    M[2, 8] = I_ba * eta
    M[3, 3] = I_zeta
    M[3, 8] = S_zeta * eta * h
    M[4, 4] = I_zeta
    M[4, 7] = S_zeta * yT
    M[4, 9] = S_zeta * h
    M[5, 5] = I_beta0
    M[5, 8] = S_beta0 * yT
    M[6, 6] = I_zeta0
    M[6, 7] = I_z0a * eta
    M[7, 4] = S_zeta * yT
    M[7, 6] = 2 * I_z0a * eta
    M[7, 7] = 2 * Ib * eta**2 + Iqw + 2 * Mb * yT**2 + mP * yT**2
    M[7, 9] = 2 * Mb * h * yT + Sw
    M[8, 2] = I_ba * eta
    M[8, 3] = S_zeta * eta * h
    M[8, 5] = 2 * S_beta0 * yT
    M[8, 8] = IPx * eta**2 + Ib * eta**2 + Iqw + 2 * Mb * eta**2 * h**2 + 2 * Mb * yT**2 + mP * yT**2
    M[9, 1] = -I_ba
    M[9, 4] = S_zeta * h
    M[9, 7] = 2 * Mb * h * yT + Sw
    M[9, 9] = IPy + Ib + Ipw + 2 * Mb * h**2

    D[1, 1] = -Mbd * g + c_b
    D[1, 2] = 2 * I_beta
    D[1, 3] = Mzd * g
    D[1, 8] = eta * (2 * I_ba + Mmu * g * h)
    D[1, 9] = Mbd * g
    D[2, 1] = -2 * I_beta
    D[2, 2] = -Mbd * g + c_b
    D[2, 4] = Mzd * g
    D[2, 7] = Mmu * g * yT
    D[2, 8] = -Mbd * eta * g
    D[2, 9] = 2 * I_ba + Mmu * g * h
    D[3, 1] = -Qbd * g
    D[3, 3] = Qzd * g + c_z
    D[3, 4] = 2 * I_zeta
    D[3, 8] = Qmu * eta * g * h
    D[3, 9] = Qbd * g
    D[4, 2] = -Qbd * g
    D[4, 3] = -2 * I_zeta
    D[4, 4] = Qzd * g + c_z
    D[4, 7] = Qmu * g * yT
    D[4, 8] = -Qbd * eta * g
    D[4, 9] = Qmu * g * h
    D[5, 5] = -Mbd * g + c_b0
    D[5, 6] = Mzd * g
    D[5, 7] = Mzd * eta * g
    D[5, 8] = -Mlam * g * yT
    D[6, 5] = -Qbd * g
    D[6, 6] = Qzd * g + c_z0
    D[6, 7] = Qzd * eta * g
    D[6, 8] = -Hbd * g * yT
    D[7, 2] = -Hbd * g * yT
    D[7, 4] = Qmu * g * yT
    D[7, 5] = -2 * Qbd * eta * g
    D[7, 6] = 2 * Qzd * eta * g
    D[7, 7] = Cq1 + Hmu * g * yT**2 + 2 * Qzd * eta**2 * g
    D[7, 8] = -3 * Hbd * eta * g * yT
    D[7, 9] = Hmu * g * h * yT
    D[8, 1] = -eta * (Hbd * g * h + 2 * I_ba)
    D[8, 2] = -Mbd * eta * g
    D[8, 3] = Qmu * eta * g * h
    D[8, 4] = Mzd * eta * g
    D[8, 5] = -2 * Mlam * g * yT
    D[8, 6] = 2 * Mmu * g * yT
    D[8, 7] = 3 * Mmu * eta * g * yT
    D[8, 8] = Cq2 + Hmu * eta**2 * g * h**2 - Mbd * eta**2 * g - 2 * Tlam * g * yT**2
    D[8, 9] = eta * (Hbd * g * h + 2 * Ib + Mmu * g * h)
    D[9, 1] = Mbd * g
    D[9, 2] = -Hbd * g * h - 2 * I_ba
    D[9, 3] = -Mzd * g
    D[9, 4] = Qmu * g * h
    D[9, 7] = Hmu * g * h * yT
    D[9, 8] = -eta * (Hbd * g * h + 2 * Ib + Mmu * g * h)
    D[9, 9] = Cp + Hmu * g * h**2 - Mbd * g

    K[1, 1] = I_beta * nu_b**2 - I_beta + KP * Mth * g
    K[1, 2] = -Mbd * g + c_b
    K[1, 4] = Mzd * g
    K[1, 8] = -Mmu * eta * g * lam
    K[2, 1] = Mbd * g - c_b
    K[2, 2] = I_beta * nu_b**2 - I_beta + KP * Mth * g
    K[2, 3] = -Mzd * g
    K[2, 9] = -Mmu * g * lam
    K[3, 1] = KP * Qth * g
    K[3, 2] = -Qbd * g
    K[3, 3] = I_zeta * (nu_z**2 - 1)
    K[3, 4] = Qzd * g + c_z
    K[3, 8] = -Qmu * eta * g * lam
    K[4, 1] = Qbd * g
    K[4, 2] = KP * Qth * g
    K[4, 3] = -Qzd * g - c_z
    K[4, 4] = I_zeta * (nu_z**2 - 1)
    K[4, 9] = -Qmu * g * lam
    K[5, 5] = I_beta0 * nu_b0**2 + KP * Mth * g
    K[6, 5] = KP * Qth * g
    K[6, 6] = I_zeta0 * nu_z0**2
    K[7, 1] = Hbd * g * yT
    K[7, 2] = Hth * KP * g * yT
    K[7, 3] = -Qmu * g * yT
    K[7, 5] = 2 * KP * Qth * eta * g
    K[7, 7] = Kq1
    K[7, 9] = -Hmu * g * lam * yT
    K[8, 1] = eta * g * (Hth * KP * h + Mbd)
    K[8, 2] = eta * g * (-Hbd * h + KP * Mth)
    K[8, 3] = -Mzd * eta * g
    K[8, 4] = Qmu * eta * g * h
    K[8, 5] = 2 * KP * Tth * g * yT
    K[8, 8] = -Hmu * eta**2 * g * h * lam + Kq2
    K[8, 9] = -Mmu * eta * g * lam
    K[9, 1] = g * (Hbd * h - KP * Mth)
    K[9, 2] = g * (Hth * KP * h + Mbd)
    K[9, 3] = -Qmu * g * h
    K[9, 4] = -Mzd * g
    K[9, 8] = Mmu * eta * g * lam
    K[9, 9] = -Hmu * g * h * lam + Kp
    return _options(M[1:, 1:].copy(), D[1:, 1:].copy(), K[1:, 1:].copy(), V, p, d)


def johnson_form(M, D, K, flip_q2: bool = True):
    """Johnson / thesis (hub-reaction) form of normalised Lagrange matrices (spec §2.7).

    Eliminates beta'' from the wing rows: ``row9 -= (M91/M11) row1``, ``row8 -= (M82/M22) row2``
    (``to_johnson``); with ``flip_q2`` the sign of q2 is reversed (thesis convention, positive
    aft).  Same eigenvalues as the Lagrange form.  The nonlinear forces of rows 1 and 2 follow the
    same row operation (spec §3).  Returns ``(M, D, K, R)`` with ``R`` the 9x9 row operation
    (Johnson = R @ Lagrange, including the q2 flip ``R = F L``, columns flipped as ``X F``).
    """
    M, D, K = (np.array(X, dtype=float, copy=True) for X in (M, D, K))
    L = np.eye(9)
    L[8, 0] = -M[8, 0] / M[0, 0]
    L[7, 1] = -M[7, 1] / M[1, 1]
    F = np.eye(9)
    if flip_q2:
        F[7, 7] = -1.0
    R = F @ L
    return R @ M @ F, R @ D @ F, R @ K @ F, R


def row_scaling(**params) -> np.ndarray:
    """Normalising inertias ``S_i`` (kg m^2) of the 9 rows: (N/2) I_b, collective rows N I_b (spec §2.2)."""
    p = _params(params)
    s = np.full(9, 0.5 * p["N"] * p["I_b"])
    s[4] = s[5] = p["N"] * p["I_b"]
    return s


def si_matrices(V: float, form: str = "component", **params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SI second-order matrices at ``V`` (m/s) in physical time (s): ``M = S M*``,
    ``D = Omega S D*``, ``K = Omega^2 S K*`` (kg m^2, N m s, N m per rad of the coordinates).

    ``form`` is ``"component"`` (:func:`component_matrices`) or ``"lagrange"``.
    """
    p = _params(params)
    if form == "component":
        Ms, Ds, Ks = component_matrices(V, **params)
    elif form == "lagrange":
        Ms, Ds, Ks = lagrange_matrices(V, **params)
    else:
        raise ParameterError(f"unknown form {form!r}: 'component' or 'lagrange'")
    S = row_scaling(**params)[:, None]
    W = p["Omega"]
    return S * Ms, W * S * Ds, W * W * S * Ks


# --------------------------------------------------------------------------- nonlinearity
@dataclass(frozen=True)
class AveragedFlapSpring(Nonlinearity):
    """Azimuth-averaged per-blade nonlinear flap spring (spec §3, thesis Eq. C.8).

    Per blade (rotating frame, normalised by ``I_b Omega^2``): ``Kb2 beta_m^3 + Kb3 beta_m^5``
    with ``beta_m = beta_0 + beta_1C cos psi_m + beta_1S sin psi_m``, projected on the multiblade
    rows and averaged over azimuth (the N = 3 3/rev terms dropped, giving an autonomous system).
    With ``s2 = beta_1C^2 + beta_1S^2``, the normalised row forces are::

        P     = Kb2 (3 b0^2 + 3/4 s2) + Kb3 (5 b0^4 + 15/2 b0^2 s2 + 5/8 s2^2)
        f_1C  = beta_1C P,     f_1S = beta_1S P
        f_0   = Kb2 (b0^3 + 3/2 b0 s2) + Kb3 (b0^5 + 5 b0^3 s2 + 15/8 b0 s2^2)

    and the returned forces are ``row_scale * f`` (``row_scale = (1, 1, 1)`` gives the
    normalised rows of spec §3; the ``tr9`` preset uses ``Omega^2 (N/2 I_b, N/2 I_b, N I_b)``,
    i.e. generalised moments in N m).  ``Kb2`` (per rad^3) and ``Kb3`` (per rad^5) are
    dimensionless relative to ``I_b Omega^2`` [A13].

    Acts on ``dof_names = (beta_1C, beta_1S, beta_0)`` (in that order).  ``force(x)`` takes
    ``x`` of shape ``(3, ...)`` and returns ``(3, ...)``; ``jacobian(x)`` returns ``(3, 3, ...)``
    (analytic).  Polynomial of degree 5.
    """

    Kb2: float
    Kb3: float
    row_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    dof_names: tuple[str, str, str] = ("beta_1C", "beta_1S", "beta_0")
    names: tuple[str, str] = ("Kb2", "Kb3")

    def __post_init__(self):
        object.__setattr__(self, "Kb2", check_finite(self.names[0], self.Kb2))
        object.__setattr__(self, "Kb3", check_finite(self.names[1], self.Kb3))
        rs = tuple(check_finite("row_scale", v) for v in self.row_scale)
        if len(rs) != 3:
            raise ParameterError(f"row_scale needs 3 entries, got {len(rs)}")
        object.__setattr__(self, "row_scale", rs)
        if len(tuple(self.dof_names)) != 3:
            raise ParameterError(f"AveragedFlapSpring acts on 3 DoFs, got {self.dof_names}")
        object.__setattr__(self, "dof_names", tuple(str(d) for d in self.dof_names))
        object.__setattr__(self, "names", tuple(str(n) for n in self.names))

    @property
    def dofs(self) -> tuple[str, ...]:  # type: ignore[override]
        return self.dof_names

    @property
    def degree(self) -> int:  # type: ignore[override]
        return 5

    @property
    def parameters(self) -> dict[str, float]:
        return {self.names[0]: self.Kb2, self.names[1]: self.Kb3}

    def _scale(self, ndim: int) -> np.ndarray:
        return np.asarray(self.row_scale, dtype=float).reshape((3,) + (1,) * ndim)

    def _terms(self, x, what: str):
        """The samples ``x`` (3, ...) as ``(beta_1C, beta_1S, beta_0, s2, beta_0^2, P)``, the terms that the force and
        its Jacobian share (class docstring)."""
        x = np.asarray(x, dtype=float)
        if x.shape[:1] != (3,):
            raise ParameterError(f"AveragedFlapSpring.{what} needs x of shape (3, ...), got {x.shape}")
        c, s, b = x[0], x[1], x[2]
        k2, k3 = self.Kb2, self.Kb3
        s2 = c * c + s * s
        b2 = b * b
        P = k2 * (3.0 * b2 + 0.75 * s2) + k3 * (5.0 * b2 * b2 + 7.5 * b2 * s2 + 0.625 * s2 * s2)
        return c, s, b, s2, b2, P

    def _force(self, c, s, b, s2, b2, P):
        k2, k3 = self.Kb2, self.Kb3
        f0 = k2 * (b2 * b + 1.5 * b * s2) + k3 * (b2 * b2 * b + 5.0 * b2 * b * s2 + 1.875 * b * s2 * s2)
        return self._scale(c.ndim) * np.stack([c * P, s * P, f0])

    def _jacobian(self, c, s, b, s2, b2, P):
        k2, k3 = self.Kb2, self.Kb3
        dP_ds2 = 0.75 * k2 + k3 * (7.5 * b2 + 1.25 * s2)  # dP/dc = 2c dP_ds2
        dP_db = k2 * 6.0 * b + k3 * (20.0 * b2 * b + 15.0 * b * s2)
        df0_ds2 = 1.5 * k2 * b + k3 * (5.0 * b2 * b + 3.75 * b * s2)
        df0_db = k2 * (3.0 * b2 + 1.5 * s2) + k3 * (5.0 * b2 * b2 + 15.0 * b2 * s2 + 1.875 * s2 * s2)
        J = np.empty((3, 3) + c.shape)
        J[0, 0] = P + 2.0 * c * c * dP_ds2
        J[0, 1] = 2.0 * c * s * dP_ds2
        J[0, 2] = c * dP_db
        J[1, 0] = J[0, 1]
        J[1, 1] = P + 2.0 * s * s * dP_ds2
        J[1, 2] = s * dP_db
        J[2, 0] = 2.0 * c * df0_ds2
        J[2, 1] = 2.0 * s * df0_ds2
        J[2, 2] = df0_db
        return self._scale(c.ndim)[:, None] * J

    def force(self, x):
        return self._force(*self._terms(x, "force"))

    def jacobian(self, x):
        return self._jacobian(*self._terms(x, "jacobian"))

    def force_and_jacobian(self, x):
        """``(force(x), jacobian(x))``, their shared terms computed once (the same bits as the two calls)."""
        t = self._terms(x, "force_and_jacobian")
        return self._force(*t), self._jacobian(*t)

    def with_parameters(self, **values):
        vals = {self.names[0]: self.Kb2, self.names[1]: self.Kb3}
        for key, val in values.items():
            if key not in vals:
                raise ParameterError(f"unknown parameter {key!r} of AveragedFlapSpring; known: {self.names}")
            vals[key] = check_finite(key, val)
        return replace(self, Kb2=vals[self.names[0]], Kb3=vals[self.names[1]])

    def describe(self) -> str:
        return (f"averaged per-blade flap spring on {', '.join(self.dofs)}: "
                f"{self.names[0]}={self.Kb2:g} beta^3 + {self.names[1]}={self.Kb3:g} beta^5 (x I_b Omega^2)")


# --------------------------------------------------------------------------- System
class _Evaluator:
    """Fast exact evaluation of the SI matrices D(V), K(V) and of Q(V), dQ/dV.

    The component form is affine in the radial integrals J at fixed lambda, and every lambda
    term carries a J, so ``D* = D0 + sum_k J_k D_k`` and ``K* = K0 + sum_k J_k (A_k + lambda B_k)``
    (plus the wing aero ``V D1``, ``V^2 K2``).  The basis is built once from the component form
    (:func:`_hub_form`, :func:`_assemble`, :func:`_fixed_options`); results equal
    :func:`si_matrices` to rounding.
    """

    def __init__(self, p: dict):
        d = derived_parameters(**p)
        self.p, self.d = p, d
        S = row_scaling(**p)[:, None]
        W = p["Omega"]
        zero = dict.fromkeys(_J_KEYS, 0.0)

        def mats(J, lam):
            return _fixed_options(*_assemble(*_hub_form(J, lam, p, d), p, d), p)

        M0, D0, K0 = mats(zero, 0.0)
        keys, Dk, Ak, Bk = [], [], [], []
        for key in _J_KEYS:
            e = dict(zero, **{key: 1.0})
            _, D_0, K_0 = mats(e, 0.0)
            _, D_1, K_1 = mats(e, 1.0)
            dD, dA, dB = D_0 - D0, K_0 - K0, K_1 - K_0
            if np.any(dD) or np.any(dA) or np.any(dB):
                keys.append(key)
                Dk.append(dD)
                Ak.append(dA)
                Bk.append(dB)
        D1, K2 = _wing_aero_terms(p, d)
        self.keys = tuple(keys)
        self.M = S * M0
        self.D0 = W * S * D0
        self.K0 = W * W * S * K0
        self.Dk = W * S[None] * np.array(Dk)
        self.Ak = W * W * S[None] * np.array(Ak)
        self.Bk = W * W * S[None] * np.array(Bk)
        self.D1 = W * S * D1
        self.K2 = W * W * S * K2
        self.Minv = np.linalg.inv(self.M)
        self.n = n = M0.shape[0]
        self._kidx = np.array([_J_KEYS.index(k) for k in keys], dtype=int)
        self._Dk = self.Dk.reshape(len(keys), n * n)
        self._Ak = self.Ak.reshape(len(keys), n * n)
        self._Bk = self.Bk.reshape(len(keys), n * n)
        # Q(V) and dQ/dV as one product each with a fixed basis (first-order form, thesis Eq 2.2):
        # Q = Q0 + sum_k J_k (Qd_k + Qa_k) + lam sum_k J_k Qb_k + V Q1 + V^2 Q2, the M^-1 already applied
        # (the per-speed cost is one (2 nk + 2) x (2n)^2 product instead of two n x n solves per matrix)
        nk = len(keys)
        Mi = self.Minv

        def first_order(D, K, eye):
            Q = np.zeros((2 * n, 2 * n))
            Q[:n, :n] = -Mi @ D
            Q[:n, n:] = -Mi @ K
            if eye:
                Q[n:, :n] = np.eye(n)
            return Q.reshape(-1)

        zero_n = np.zeros((n, n))
        basis = [first_order(self.Dk[k], self.Ak[k], False) for k in range(nk)]
        basis += [first_order(zero_n, self.Bk[k], False) for k in range(nk)]
        basis += [first_order(self.D1, zero_n, False), first_order(zero_n, self.K2, False)]
        self._Qbasis = np.array(basis)  # (2 nk + 2, (2n)^2)
        self._QdQ0 = np.stack([first_order(self.D0, self.K0, True), np.zeros(4 * n * n)])
        self._nk = nk
        self._OR = float(d["OmegaR"])
        r, w, _ = _gauss(float(p["r0"]), float(p["B"]), N_GAUSS)
        self._r2 = r * r
        self._rpow = (w[:, None] * r[:, None] ** np.arange(6)).copy()  # (n_gauss, 6): w r^j
        self._U = np.empty((3, r.size))  # U, 1/U, 1/U^3 at the Gauss points
        self._coef = np.zeros((2, 2 * nk + 2))
        self._coef[1, 2 * nk] = 1.0
        self._W = self._moment_map(nk)
        self._last = None  # (V, Q, dQ) of the last speed asked for

    #: the section loads (J) and their lambda derivatives (dJ) as sums of terms
    #: ``coef lambda^p r^(j + k) g(r)`` with g = U (0), 1/U (1) or 1/U^3 (2), integrated against r^k
    #: (k = 0, 1, 2): rows of :func:`_loads` and :func:`_loads_dlam`, term by term (coef, p, g, j)
    _J_TERMS = (((0.5, 0, 0, 1),), ((-0.5, 0, 1, 2),), ((0.5, 1, 1, 1),),
                ((0.5, 1, 0, 0),), ((-0.5, 1, 1, 1),), ((0.5, 2, 1, 0),))
    _DJ_TERMS = (((0.5, 1, 1, 1),), ((0.5, 1, 2, 2),), ((0.5, 0, 2, 3),),
                 ((0.5, 0, 0, 0), (0.5, 2, 1, 0)), ((-0.5, 0, 2, 3),), ((1.0, 1, 1, 0), (-0.5, 3, 2, 0)))

    def _moment_map(self, nk):
        """``W`` (5, 4 nk, 18): ``u = sum_p lambda^p W[p] @ moments`` gives the coefficients of the Q basis,
        ``u = [J, lambda J, dJ/dlam / OmegaR, (lambda dJ/dlam + J) / OmegaR]`` (the used keys only), from
        the 18 moments ``int w r^j g(r)`` (g = U, 1/U, 1/U^3; j = 0..5)."""
        W = np.zeros((5, 4 * nk, 18))
        OR = self._OR
        for q, key in enumerate(self._kidx):
            i, k = divmod(int(key), 3)
            for coef, pw, g, j in self._J_TERMS[i]:
                col = g * 6 + j + k
                W[pw, q, col] += coef  # J
                W[pw + 1, nk + q, col] += coef  # lambda J
                W[pw, 3 * nk + q, col] += coef / OR  # J / OR in the dQ coefficient of the B basis
            for coef, pw, g, j in self._DJ_TERMS[i]:
                col = g * 6 + j + k
                W[pw, 2 * nk + q, col] += coef / OR
                W[pw + 1, 3 * nk + q, col] += coef / OR
        return W.reshape(5 * 4 * nk, 18)

    def _Q_dQ(self, V: float):
        """``(Q(V), dQ/dV(V))`` of the first-order form (1/s and 1/m; V in m/s), computed together
        and kept for the last speed (Newton asks for both at each iterate): the radial integrals are
        18 moments of U = sqrt(r^2 + lambda^2) (one product with the quadrature), mapped linearly onto
        the coefficients of a fixed basis of Q (one more product), instead of two n x n solves per
        matrix; equal to :func:`si_matrices` to rounding (tests/test_tiltrotor_model.py)."""
        last = self._last
        if last is not None and last[0] == V:
            return last[1], last[2]
        lam = V / self._OR
        U = self._U
        np.add(self._r2, lam * lam, out=U[0])
        np.sqrt(U[0], out=U[0])
        np.divide(1.0, U[0], out=U[1])
        np.multiply(U[1], U[1], out=U[2])
        np.multiply(U[2], U[1], out=U[2])
        mom = (U @ self._rpow).reshape(18)
        nk = self._nk
        lp = np.array([1.0, lam, lam * lam, lam ** 3, lam ** 4])
        u = lp @ (self._W @ mom).reshape(5, 4 * nk)
        c = self._coef
        c[:, : 2 * nk] = u.reshape(2, 2 * nk)
        c[0, 2 * nk] = V
        c[0, 2 * nk + 1] = V * V
        c[1, 2 * nk + 1] = 2.0 * V
        out = c @ self._Qbasis
        out += self._QdQ0
        m2 = 2 * self.n
        Q, dQ = out[0].reshape(m2, m2), out[1].reshape(m2, m2)
        self._last = (V, Q, dQ)
        return Q, dQ

    def _J(self, lam, dlam=False):
        p = self.p
        f = _loads_dlam if dlam else _loads
        J = f(lam, float(p["r0"]), float(p["B"]), N_GAUSS) @ _gauss(float(p["r0"]), float(p["B"]), N_GAUSS)[2]
        return J.reshape(-1)[self._kidx]

    def DK(self, V: float):
        """SI ``(D(V), K(V))`` (N m s, N m)."""
        V = float(V)
        lam = V / self.d["OmegaR"]
        J = self._J(lam)
        D = self.D0 + (J @ self._Dk).reshape(self.n, self.n) + V * self.D1
        K = self.K0 + ((J @ self._Ak) + lam * (J @ self._Bk)).reshape(self.n, self.n) + V * V * self.K2
        return D, K

    def dDK(self, V: float):
        """SI ``(dD/dV, dK/dV)`` (analytic)."""
        V = float(V)
        OR = self.d["OmegaR"]
        lam = V / OR
        J = self._J(lam)
        dJ = self._J(lam, dlam=True)
        n = self.n
        dD = (dJ @ self._Dk).reshape(n, n) / OR + self.D1
        dK = ((dJ @ self._Ak) + lam * (dJ @ self._Bk) + J @ self._Bk).reshape(n, n) / OR + 2 * V * self.K2
        return dD, dK

    def Q_many(self, Vs) -> np.ndarray:
        """``Q(V)`` at every speed of ``Vs`` (m/s), shape (len(Vs), 2n, 2n): :meth:`_Q_dQ` on arrays (the
        linear analysis scans thousands of speeds)."""
        Vs = np.asarray(Vs, dtype=float).reshape(-1)
        lam = Vs / self._OR
        U = np.sqrt(self._r2[None, :] + (lam * lam)[:, None])  # (nV, n_gauss)
        iU = 1.0 / U
        nV = len(Vs)
        mom = np.empty((nV, 3, 6))
        mom[:, 0] = U @ self._rpow  # one matrix product per kind of moment
        mom[:, 1] = iU @ self._rpow
        mom[:, 2] = (iU * iU * iU) @ self._rpow
        nk = self._nk
        X = (mom.reshape(nV, 18) @ self._W.T).reshape(nV, 5, 4 * nk)
        u = X[:, 0].copy()
        lp = np.ones(nV)
        for p in range(1, 5):
            lp = lp * lam
            u += lp[:, None] * X[:, p]
        c = np.empty((len(Vs), 2 * nk + 2))
        c[:, : 2 * nk] = u[:, : 2 * nk]
        c[:, 2 * nk] = Vs
        c[:, 2 * nk + 1] = Vs * Vs
        m2 = 2 * self.n
        return (c @ self._Qbasis + self._QdQ0[0]).reshape(len(Vs), m2, m2)

    def Q(self, V: float) -> np.ndarray:
        """First-order ``Q(V)`` (1/s; V in m/s): ``[[-M^-1 D(V), -M^-1 K(V)], [I, 0]]``."""
        return self._Q_dQ(float(V))[0].copy()

    def dQ(self, V: float) -> np.ndarray:
        """``dQ/dV`` (1/m; V in m/s), analytic in the radial integrals (:func:`aero_integrals_dlam`)."""
        return self._Q_dQ(float(V))[1].copy()


@dataclass(frozen=True)
class _FunctionSecondOrder(SecondOrder):
    """Second-order form whose aerodynamic matrices are a function of V (not polynomial).

    ``A``, ``B``, ``C`` hold only ``A = (0,)``, ``B = C = ()``; use :meth:`matrices` (``aero(V)``
    returns ``(A, B, C)`` at V) - polynomial coefficient lists do not exist for this model.
    """

    aero: Callable | None = field(default=None, repr=False, compare=False)

    def matrices(self, V: float) -> dict[str, np.ndarray]:
        A, B, C = self.aero(float(V))
        return {"M": self.M, "D": self.D, "K": self.K, "A": A, "B": B, "C": C}


@dataclass(frozen=True)
class TR9System(System):
    """A :class:`System` whose ``Q(V)`` and ``dQ_dV(V)`` are evaluated exactly and fast.

    ``Q_coeffs`` is None (the rotor aerodynamics is not polynomial in V); ``second_order``
    gives ``M, D, K`` (structural, no air) and ``A = 0``, ``B(V)``, ``C(V)`` through
    ``second_order.matrices(V)``; ``q_n`` is constant.  ``dQ_dV`` is analytic.
    """

    evaluator: _Evaluator | None = field(default=None, repr=False, compare=False)

    def Q(self, V: float) -> np.ndarray:
        return self.evaluator.Q(check_finite("V", V))

    def dQ_dV(self, V: float) -> np.ndarray:
        return self.evaluator.dQ(check_finite("V", V))

    def Q_many(self, Vs) -> np.ndarray:
        Vs = np.asarray(Vs, dtype=float)
        if not np.all(np.isfinite(Vs)):
            raise ParameterError("parameter 'V' must be finite")
        return self.evaluator.Q_many(Vs)


def build_tr9(name: str = "tr9", Kb2: float = NONLINEAR_SETS["set1"][0], Kb3: float = NONLINEAR_SETS["set1"][1],
              description: str | None = None, **params) -> System:
    """The TR9 :class:`System` (SI, physical time) from physical parameters (spec §2.9 names).

    ``params`` override :data:`DEFAULTS` (Table C.1, assumptions, options; see the module
    docstring); ``Kb2``, ``Kb3`` are the nonlinear flap-spring coefficients (set 1 by default).
    Structural matrices ``M, D, K`` are those with ``rho = 0`` (no rotor or wing aero); the
    aerodynamic part is ``B(V) = D - D(V)``, ``C(V) = K - K(V)`` (``A = 0``), with ``D(V)``,
    ``K(V)`` of the component form (:func:`si_matrices`).  All physical parameters are
    overridable by name (``with_parameters``, ``get_model("tr9", K_P=0.0)``).
    """
    p = _params(params)
    physical = dict(p)
    ev = _Evaluator(p)
    S = row_scaling(**p)
    W = p["Omega"]
    # structural part: no air (gamma = 0, no wing aero); M has no aerodynamic part (A = 0)
    _, Ds, Ks = si_matrices(0.0, **dict(p, rho=0.0, wing_aero=0.0))
    n = len(DOFS)
    zeros = np.zeros((n, n))

    @lru_cache(maxsize=64)
    def aero(V: float):
        D, K = ev.DK(V)
        return zeros, Ds - D, Ks - K

    nl = AveragedFlapSpring(Kb2, Kb3, row_scale=tuple(W * W * S[[0, 1, 4]]))
    E = np.zeros((n, 3))
    for j, dname in enumerate(nl.dofs):
        E[DOFS.index(dname), j] = 1.0
    so = _FunctionSecondOrder(M=ev.M, D=Ds, K=Ks, A=(zeros,), B=(), C=(), E=E, aero=aero)
    qn = np.vstack([-ev.Minv @ E, np.zeros((n, 3))])

    def rebuild(**kw):
        args = {**physical, **kw}
        return build_tr9(name, Kb2=nl.Kb2, Kb3=nl.Kb3, description=description, **args)

    if description is None:
        description = (f"{VERSION}: 9-DoF gimballed proprotor on a cantilever wing (Johnson 1974 type), "
                       "reconstructed (shared/models/tiltrotor.md); SI units, time in s; eigenvalues / Omega "
                       "are per-rev. Baseline first flutter 273.8 m/s, beta_0 mode at 1.819/rev.")
    units = {**{k: UNITS.get(k, "-") for k in physical}, **{k: UNITS[k] for k in DOFS}, "Kb2": UNITS["Kb2"],
             "Kb3": UNITS["Kb3"]}
    return TR9System(name=name, dofs=DOFS, Q_coeffs=None, q_n_const=qn, nonlinearities=(nl,), second_order=so,
                     description=description, physical=physical, rebuild=rebuild, units=units, evaluator=ev)


def tr9_preset(**overrides) -> System:
    """Preset ``tr9``: baseline TR9 with the thesis nonlinear set 1 (Kb2, Kb3) = (-31.32, 590.6)."""
    nl = {k: overrides.pop(k) for k in ("Kb2", "Kb3") if k in overrides}
    return build_tr9("tr9", **nl, **overrides)

