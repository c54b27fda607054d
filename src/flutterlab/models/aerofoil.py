"""Pitch-plunge aerofoil with Wagner (Jones) lag state: the Bristol flutter rig and R1.

Implements ``../shared/models/aerofoil.md`` §3 exactly (thesis Eqs 3.30-3.31 with
the errata of aerofoil.md §7): DoFs ``h`` (heave of the elastic axis, m, positive
down), ``alpha`` (pitch, rad, nose up) and, for the 3x3 model, the aerodynamic lag
state ``w`` (s).  Loads are per unit span with lumped masses (an effective span of
1 m), as in the rig authors' code.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError, check_finite
from .nonlinearity import Freeplay, Polynomial
from .system import System

#: Jones constants of the Wagner function phi(s) = 1 - c1 exp(-c2 s) - c3 exp(-c4 s)
JONES = {"c1": 0.165, "c2": 0.0455, "c3": 0.335, "c4": 0.3}

UNITS = {
    "b": "m", "a": "-", "m_w": "kg", "m_T": "kg", "x_alpha": "-", "I_alpha": "kg m^2",
    "K_h": "N/m", "K_alpha": "N m/rad", "c_h": "N s/m", "c_alpha": "N m s/rad",
    "zeta_h": "-", "zeta_alpha": "-", "rho": "kg/m^3", "c1": "-", "c2": "-", "c3": "-", "c4": "-",
    "Ck": "-", "Ka2": "N m/rad^2", "Ka3": "N m/rad^3", "Ka5": "N m/rad^5", "Knl": "N m/rad", "delta": "rad",
}


def aerofoil_matrices(*, b, a, m_w, m_T, x_alpha, I_alpha, K_h, K_alpha, c_h, c_alpha, rho,
                      c1=JONES["c1"], c2=JONES["c2"], c3=JONES["c3"], c4=JONES["c4"], Ck=None, lag=True):
    """M, D, K and coefficient lists A, B, C (powers of V) of aerofoil.md §3.1-3.3.

    ``Ck`` overrides the circulatory factor phi0 = 1 - c1 - c3 (= 0.5 for Jones).
    With ``lag=False`` the lag row and column are deleted (the 2x2 model, §3.3).
    """
    phi0 = (1.0 - c1 - c3) if Ck is None else Ck
    e = 0.5 - a
    g = a + 0.5
    pi = math.pi
    cc = c1 * c2 + c3 * c4
    cw = c2 * c4 * (c1 + c3)
    M = np.array([[m_T, m_w * x_alpha * b, 0.0], [m_w * x_alpha * b, I_alpha, 0.0], [0.0, 0.0, 1.0]])
    D = np.diag([c_h, c_alpha, 0.0])
    K = np.diag([K_h, K_alpha, 0.0])
    A0 = rho * np.array([[-pi * b**2, a * pi * b**3, 0.0], [a * pi * b**3, -pi * (0.125 + a**2) * b**4, 0.0], [0, 0, 0]])
    B0 = np.zeros((3, 3))
    B1 = np.zeros((3, 3))
    B2 = np.zeros((3, 3))
    B1[0, 0] = -2 * pi * rho * b * phi0
    B1[0, 1] = -pi * rho * b**2 * (1 + 2 * phi0 * e)
    B2[0, 2] = -2 * pi * rho * b * cc
    B1[1, 0] = 2 * pi * rho * b**2 * g * phi0
    B1[1, 1] = -pi * rho * b**3 * e * (1 - 2 * phi0 * g)
    B2[1, 2] = 2 * pi * rho * b**2 * g * cc
    B0[2, 0] = 1.0 / b
    B0[2, 1] = e
    B1[2, 2] = -(c2 + c4) / b
    C0 = np.zeros((3, 3))
    C1 = np.zeros((3, 3))
    C2 = np.zeros((3, 3))
    C3 = np.zeros((3, 3))
    C2[0, 1] = -2 * pi * rho * b * phi0
    C3[0, 2] = -2 * pi * rho * cw
    C2[1, 1] = 2 * pi * rho * b**2 * g * phi0
    C3[1, 2] = 2 * pi * rho * b * g * cw
    C1[2, 1] = 1.0 / b
    C2[2, 2] = -c2 * c4 / b**2
    A, B, C = [A0], [B0, B1, B2], [C0, C1, C2, C3]
    if not lag:
        sl = np.ix_([0, 1], [0, 1])
        M, D, K = M[sl], D[sl], K[sl]
        A = [A0[sl]]
        B = [B0[sl], B1[sl]]
        C = [C0[sl], C1[sl], C2[sl]]
    return M, D, K, A, B, C


_POSITIVE = ("b", "m_w", "m_T", "I_alpha", "rho")
_NONNEG = ("K_h", "K_alpha", "c_h", "c_alpha", "zeta_h", "zeta_alpha")


def build_aerofoil(name: str, *, lag: bool, nonlinearity: str, description: str = "", **params) -> System:
    """Build a preset aerofoil :class:`System` from physical parameters (SI).

    ``nonlinearity`` is ``"quadratic-cubic"`` (Ka2 a^2 + Ka3 a^3), ``"cubic-quintic"``
    (Ka3 a^3 + Ka5 a^5) or ``"freeplay"`` (delta, Knl).  Damping may be given as
    ``c_h``/``c_alpha`` or as ratios ``zeta_h``/``zeta_alpha`` (c = 2 zeta sqrt(k m)).
    """
    p = {k: check_finite(k, v) if v is not None else None for k, v in params.items()}
    for key in _POSITIVE:
        if key in p and not p[key] > 0:
            raise ParameterError(f"parameter {key!r} must be > 0, got {p[key]}")
    for key in _NONNEG:
        if key in p and p[key] is not None and p[key] < 0:
            raise ParameterError(f"parameter {key!r} must be >= 0, got {p[key]}")
    geo = dict(p)
    nl_keys = ("Ka2", "Ka3", "Ka5", "Knl", "delta")
    nlp = {k: geo.pop(k) for k in nl_keys if k in geo}
    if "zeta_h" in geo:
        geo["c_h"] = 2 * geo.pop("zeta_h") * math.sqrt(geo["K_h"] * geo["m_w"])
    if "zeta_alpha" in geo:
        geo["c_alpha"] = 2 * geo.pop("zeta_alpha") * math.sqrt(geo["K_alpha"] * geo["I_alpha"])
    M, D, K, A, B, C = aerofoil_matrices(lag=lag, **geo)
    if M[0, 0] * M[1, 1] - M[0, 1] ** 2 <= 0:
        raise ParameterError("mass matrix is not positive definite: need I_alpha > m_w^2 (x_alpha b)^2 / m_T")
    if nonlinearity == "quadratic-cubic":
        nls = [Polynomial("alpha", (2, 3), (nlp["Ka2"], nlp["Ka3"]), ("Ka2", "Ka3"))]
    elif nonlinearity == "cubic-quintic":
        nls = [Polynomial("alpha", (3, 5), (nlp["Ka3"], nlp["Ka5"]), ("Ka3", "Ka5"))]
    elif nonlinearity == "freeplay":
        nls = [Freeplay("alpha", nlp["delta"], nlp["Knl"], ("delta", "Knl"))]
    else:
        raise ParameterError(f"unknown aerofoil nonlinearity {nonlinearity!r}")
    dofs = ("h", "alpha", "w") if lag else ("h", "alpha")
    physical = {k: v for k, v in p.items() if k not in nl_keys and v is not None}

    def rebuild(**kw):
        args = {**physical, **{k: v for k, v in kw.items()}}
        args.update({k: v for k, v in nlp.items() if k not in args})
        return build_aerofoil(name, lag=lag, nonlinearity=nonlinearity, description=description, **args)

    return System.from_second_order(
        name, dofs, M, D, K, A, B, C, nls, description=description, physical=physical, rebuild=rebuild,
        units={**{k: UNITS.get(k, "") for k in p}, "h": "m", "alpha": "rad", "w": "s"},
    )


# --------------------------------------------------------------------------- presets
_RIG_COMMON = dict(b=0.15, a=-0.5, m_w=5.3, m_T=16.9, x_alpha=0.24, I_alpha=0.1724, rho=1.204, **JONES)

RIG_SETS = {
    # aerofoil.md §5.1; nonlinear pairs from the same source (§5.1 notes)
    "rig-cfg1": dict(K_h=3529.4, K_alpha=54.11, c_h=14.58, c_alpha=0.56, Ka2=751.6, Ka3=5006.7,
                     _doc="Bristol rig configuration 1, thesis Table B.1 with m_T = 16.9 kg, rho = 1.204 (V_f 17.946 m/s); "
                          "Ka2, Ka3: thesis deterministic estimate"),
    "rig-cfg1-lee": dict(K_h=3529.4, K_alpha=54.1162, c_h=14.5756, c_alpha=0.5628, Ka2=750.67, Ka3=5007.38,
                         _doc="Bristol rig configuration 1, the rig authors' identified set (Lee, set_params_1; V_f 17.957 m/s)"),
    "rig-cfg2": dict(K_h=3318.3, K_alpha=65.6, c_h=14.58, c_alpha=1.03, Ka2=774.7, Ka3=3490.7,
                     _doc="Bristol rig configuration 2, thesis Table B.1 with m_T = 16.9 kg, rho = 1.204 (V_f 25.966 m/s); "
                          "Ka2, Ka3: thesis deterministic estimate"),
    "rig-cfg2-lee": dict(K_h=3318.3, K_alpha=61.3039, c_h=14.5756, c_alpha=0.9426, Ka2=711.88, Ka3=3222.52,
                         _doc="Bristol rig configuration 2, the rig authors' identified set (Lee, set_params_2; V_f 23.695 m/s)"),
}

R1 = dict(b=0.127, a=-0.5, m_w=1.56, m_T=3.39298, x_alpha=0.434, I_alpha=0.01347, K_h=2818.8, K_alpha=37.34,
          zeta_h=0.0113, zeta_alpha=0.01626, rho=1.225, **JONES)


def rig_preset(name: str, lag: bool = True, **overrides) -> System:
    base = dict(RIG_SETS[name])
    doc = base.pop("_doc")
    args = {**_RIG_COMMON, **base, **overrides}
    full = name if lag else f"{name}-2dof"
    if not lag:
        doc += "; 2x2 variant (lag state w dropped)"
    return build_aerofoil(full, lag=lag, nonlinearity="quadratic-cubic", description=doc, **args)


def r1_preset(**overrides) -> System:
    args = {**R1, "Ka2": 250.0, "Ka3": 7500.0, **overrides}
    return build_aerofoil(
        "aerofoil-r1", lag=False, nonlinearity="quadratic-cubic",
        description="RECONSTRUCTION R1 of the thesis' numerical section (Conner et al. 1997 typical section without "
                    "flap, aerofoil.md §5.2): assumed m_T, K_alpha, damping ratios and rho; 2x2 with phi0 = 0.5. "
                    "V_f = 31.306 m/s (K_alpha = 37.34), 31.450 with K_alpha = 37.547.",
        **args,
    )


def r1_freeplay_preset(**overrides) -> System:
    base = {k: v for k, v in R1.items() if k != "zeta_alpha"}
    # pitch damping kept at R1's dimensional value (zeta_alpha = 0.01626 at K_alpha = 37.34)
    c_alpha = 2 * R1["zeta_alpha"] * math.sqrt(R1["K_alpha"] * R1["I_alpha"])
    args = {**base, "K_alpha": 0.0, "c_alpha": c_alpha, "delta": 0.0175, "Knl": 37.34, **overrides}
    return build_aerofoil(
        "aerofoil-r1-freeplay", lag=False, nonlinearity="freeplay",
        description="RECONSTRUCTION R1 with true freeplay (aerofoil.md §4.2 reading (i), §6.2): K_alpha = 0 in Q, "
                    "Knl outside the gap delta = 0.0175 rad.",
        **args,
    )
