"""Hill's method and the Koopman-Hill monodromy approximation (thesis §3.2.4, Eqs 3.19-3.29).

Perturbing an LCO ``X(t)`` by ``y(t) = exp(lambda t) p(t)`` with p periodic gives, in the real
Fourier basis of :mod:`flutterlab.hbm.fourier` (harmonic-major, 2N states per harmonic),
the truncated Hill eigenproblem ``Hill p = lambda p`` with

    Hill = I (x) Q(V) - omega (D (x) I_2N) + (I (x) q_n) dF/da (I (x) E_v),

``dF/da`` being the AFT Galerkin matrix of ``df_nl/dx_n`` at the *converged* LCO (the same
matrix as in the Newton Jacobian, re-evaluated at the solution, never one iterate old).

Sorting (Hill).  Of the 2N(2H+1) eigenvalues, the 2N Floquet exponents are those whose
eigenvectors carry the largest weight on the central (k = 0) harmonic of the complex
exponential basis ``p(t) = sum_k P_k exp(i k omega t)``, ``P_0 = a_0``, ``P_{+-k} = (c_k -+ i s_k)/2``.
Sorting by the smallest imaginary part alone fails where exponents approach omega/2.

Koopman-Hill projection (Bayer & Leine 2023; thesis Eq 3.29).  The monodromy matrix is
approximated by ``Phi_T ~ C exp(Hill T) W`` with ``W`` placing the initial state on the
constant harmonic and ``C`` evaluating the Fourier series at t = 0 (``a_0 + sum_k c_k``);
only 2N eigenvalues (of Phi) are needed.

Units: omega in rad/s, exponents in 1/s, multipliers dimensionless.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..hbm.fourier import row_harmonics
from .floquet import Floquet, from_exponents, from_multipliers

__all__ = ["select_exponents", "hill_matrix", "hill_stability", "koopman_stability", "koopman_monodromy", "central_weights",
           "harmonic_families", "hill_exponents"]

#: the even and odd harmonics decouple when df_nl/dx_n couples them by at most SYMMETRY_TOL of its largest entry (see
#: harmonic_families); dropping a coupling that small moves an exponent by about that relative amount, far below the
#: Hill root tracker's 1e-10 (measured on TR9 at H = 8: 1e-16 to 4e-16 along both branches)
SYMMETRY_TOL = 1e-13


def harmonic_families(dF: np.ndarray, harmonics: int, m: int):
    """The even- and odd-harmonic indices of the real Fourier basis, ``(even, odd)``, when ``dF`` does not couple them.

    An orbit with the half-period symmetry ``x(t + T/2) = -x(t)`` (odd harmonics only) under an odd nonlinearity
    (``f(-x) = -f(x)``: TR9's gimbal springs, cubic stiffness) has ``df_nl/dx_n`` with even harmonics only, and its
    Galerkin matrix ``dF`` (``(2H+1) m`` square, harmonic-major; index 0 the mean, ``2h-1, 2h`` the cosine and sine
    of harmonic h) couples harmonic k with harmonic j only when ``k - j`` is even.  The linear part of the Hill
    matrix couples only the cosine and sine of one harmonic, so the Hill matrix then splits into an even block and an
    odd block (the Floquet problem of the half-period map and its shift by ``i omega``): their eigenvalues together
    are its eigenvalues, for a quarter of the cost.  None when some coupling exceeds ``SYMMETRY_TOL`` of the largest
    entry of ``dF``.
    """
    R = 2 * harmonics + 1
    h = row_harmonics(harmonics)
    even, odd = np.flatnonzero(h % 2 == 0), np.flatnonzero(h % 2 == 1)
    dF4 = np.asarray(dF).reshape(R, m, R, m)
    big = float(np.max(np.abs(dF4))) if dF4.size else 0.0
    cross = max(float(np.max(np.abs(dF4[even][:, :, odd]))), float(np.max(np.abs(dF4[odd][:, :, even]))))
    return (even, odd) if cross <= SYMMETRY_TOL * big else None


def block_rows(blocks: np.ndarray, size: int) -> np.ndarray:
    """The rows of the blocks ``blocks`` (indices) of a block-major matrix with blocks of ``size`` rows: the rows of a
    harmonic family in the Hill matrix (size 2N) or in the tracker's ``I - T_G D_R`` (size m)."""
    return (np.asarray(blocks)[:, None] * size + np.arange(size)[None, :]).ravel()


def hill_matrix(problem, dF: np.ndarray, omega: float, V: float) -> np.ndarray:
    """Real Hill matrix ``(2N(2H+1), 2N(2H+1))`` of the LCO whose AFT Jacobian is ``dF``.

    ``problem`` is the :class:`flutterlab.hbm.HBMProblem`; ``dF`` its ``aft(a)[1]`` at the
    converged coefficients ``a``, omega in rad/s, V in m/s.
    """
    sys = problem.system
    n, m, R = problem.n, problem.m, 2 * problem.harmonics + 1
    Q, qn = sys.Q(V), sys.q_n(V)
    Hm = np.zeros((R, n, R, n))
    idx = np.arange(R)
    Hm[idx, :, idx, :] = Q
    D = problem.basis.D
    for r in range(1, R):
        c = r + 1 if r % 2 == 1 else r - 1
        Hm[r, :, c, :] -= omega * D[r, c] * np.eye(n)
    dF4 = dF.reshape(R, m, R, m)
    # (I x q_n) dF (I x E_v): only the nonlinear displacement columns are non-zero
    Hm[:, :, :, sys.nl_state_index] += np.einsum("pi,ricj->rpcj", qn, dF4)
    return Hm.reshape(R * n, R * n)


def central_weights(vectors: np.ndarray, harmonics: int, n_state: int) -> np.ndarray:
    """Fraction of each eigenvector's norm on the central harmonic of the exponential basis."""
    R = 2 * harmonics + 1
    v = vectors.reshape(R, n_state, -1)
    p0 = np.sum(np.abs(v[0]) ** 2, axis=0)
    c, s = v[1::2], v[2::2]
    side = 0.5 * np.sum(np.abs(c - 1j * s) ** 2 + np.abs(c + 1j * s) ** 2, axis=(0, 1)) / 2.0
    return p0 / (p0 + side)


def hill_stability(problem, dF: np.ndarray, omega: float, V: float, hill: np.ndarray | None = None,
                   sorting: str = "imag") -> Floquet:
    """Floquet exponents and multipliers by Hill's method (thesis Eqs 3.19-3.20).

    The 2N exponents are chosen one per class modulo ``i omega`` (copies ``lambda + i k omega``
    of one exponent give the same multiplier), ranked by

    * ``sorting="imag"`` (default): smallest ``|Im lambda|``, the classical rule; no eigenvectors;
    * ``"weight"``: eigenvector weight on the central harmonic (exponential basis);
    * ``"hybrid"``: classes by weight, each reported by its copy with the smallest ``|Im|``.

    Measured against time-domain monodromy (tests/test_stability.py, bench/bench_tr9.py): on the rig
    all three pick the right classes, "imag"/"hybrid" reporting better-converged copies (1e-8 against
    1e-6 at H = 8); on the TR9 whirl branch near its Neimark-Sacker point "weight" and "hybrid" pick
    poorly converged classes below H = 16 (mu_max 0.91 against 0.89), "imag" stays within 3e-3.
    Hence the default.
    """
    lam, _ = hill_exponents(problem, dF, omega, V, hill, sorting)
    return from_exponents(lam, 2.0 * np.pi / omega, "hill")


def hill_exponents(problem, dF: np.ndarray, omega: float, V: float, hill: np.ndarray | None = None,
                   sorting: str = "imag"):
    """The 2N exponents (1/s) that :func:`hill_stability` reports, in the order of its selection, and the harmonic
    family of each: 0 when its eigenvector lies on the even harmonics, 1 on the odd ones (a symmetric orbit, see
    :func:`harmonic_families`), or None when the families are coupled.  The Hill root tracker iterates each exponent
    on its own family's determinant (:class:`flutterlab.stability.hill_tracking.HillTracker`)."""
    if hill is None:
        hill = hill_matrix(problem, dF, omega, V)
    families = harmonic_families(dF, problem.harmonics, problem.m)
    # the rows of each harmonic family (all of them when the families are coupled)
    blocks = [np.arange(hill.shape[0])] if families is None else [block_rows(idx, problem.n) for idx in families]
    if sorting in ("weight", "hybrid"):
        lam, vec = _eig_blocks(hill, blocks)
        score = central_weights(vec, problem.harmonics, problem.n)
        pick = select_exponents(lam, score, omega, problem.n)
        if sorting == "hybrid":
            pick = central_copies(lam, pick, omega)
    elif sorting == "imag":
        lam = np.concatenate([np.linalg.eigvals(hill[np.ix_(b, b)]) for b in blocks]) if len(blocks) > 1 \
            else np.linalg.eigvals(hill)
        pick = select_exponents(lam, -np.abs(lam.imag), omega, problem.n)
        pick = _edge_classes(lam, pick, omega, problem.n, float(np.trace(hill)) / (2 * problem.harmonics + 1))
    else:
        raise ParameterError(f"Hill sorting must be 'hybrid', 'weight' or 'imag', got {sorting!r}")
    if families is None:
        return lam[pick], None
    family = np.repeat(np.arange(len(blocks)), [b.size for b in blocks])
    return lam[pick], family[pick]


def _eig_blocks(hill: np.ndarray, blocks: list):
    """Eigenvalues and right eigenvectors of ``hill``, block by block over the decoupled row sets ``blocks`` (LAPACK
    geev through numpy: no scipy.linalg import on a branch's path); each eigenvector is zero outside its block."""
    if len(blocks) == 1:
        return np.linalg.eig(hill)
    N = hill.shape[0]
    lam = np.empty(N, dtype=complex)
    vec = np.zeros((N, N), dtype=complex)
    col = 0
    for b in blocks:
        lb, vb = np.linalg.eig(hill[np.ix_(b, b)])
        lam[col:col + b.size] = lb
        vec[b, col:col + b.size] = vb
        col += b.size
    return lam, vec


#: two exponents are copies of one class (lambda + i k omega, k != 0) when, relative to omega, their
#: real parts agree to CLASS_TOL_RE and their imaginary parts differ by an integer to CLASS_TOL_IM.
#: The tolerances are loose because at low H the copies differ by the truncation error (measured
#: 2e-4 at H = 5 on the rig); two genuine exponents that close have nearly equal multipliers.
CLASS_TOL_RE = 1e-3
CLASS_TOL_IM = 1e-2
#: an eigenvalue is the conjugate of another (the Hill spectrum of a real system is closed under conjugation) when
#: they agree to CONJUGATE_TOL relative to omega: LAPACK's eigenvalues of a conjugate pair agree to about 1e-12 of
#: the matrix norm, a copy of the conjugate's class differs from it by the truncation error (1e-4 and more of omega
#: at the strip's edge, measured on TR9 at H = 5).  The Hill root tracker's class test keeps exact conjugates
#: apart too (HillTracker._class_pairs, to 1e-9 max(omega, 1): its mirrored iterates are conjugate to rounding, and
#: a tracked set has no spectrum to tell a self-conjugate class by; see _pair_member)
CONJUGATE_TOL = 1e-7
#: the copy of a chosen exponent's own class next to its conjugate at the strip's edge (see _pair_member) agrees with
#: the conjugate to PAIR_COPY_TOL relative to omega in the real and in the imaginary part (the edge's copies are the
#: least converged: measured up to 6.5e-3 in the real part and 2.1e-3 in the imaginary part on TR9 at H = 5)
PAIR_COPY_TOL = 1e-2


def central_copies(lam: np.ndarray, pick: np.ndarray, omega: float) -> np.ndarray:
    """For each chosen exponent, the copy ``lambda + i k omega`` of its class with the smallest ``|Im|``.

    The classes are chosen by eigenvector weight; within a class the copy nearest the real axis
    is the best converged (measured against time-domain monodromy on the rig: 1e-8 instead of
    1e-6 at H = 8).
    """
    out = []
    for i in pick:
        d = (lam - lam[i]) / omega
        k = np.round(d.imag)
        same = (np.abs(d.real) < CLASS_TOL_RE) & (np.abs(d.imag - k) < CLASS_TOL_IM)
        members = np.flatnonzero(same)
        members = [j for j in members if j not in out]
        out.append(int(members[np.argmin(np.abs(lam[members].imag))]) if members else int(i))
    return np.array(out, dtype=int)


def _pair_member(lam: np.ndarray, i: int, j: int, scale: float) -> bool:
    """Whether ``lam[i]``, the conjugate of ``lam[j]``, is the other member of a conjugate pair ``a +- i b`` and not a
    copy of ``lam[j]``'s class, where the two pass the loose copy test (``2 b`` within ``CLASS_TOL_IM omega`` of an odd
    multiple of omega: a pair at the strip's edge |Im| = omega / 2).

    A class closed under conjugation (a real multiplier below zero, ``b = omega / 2`` up to the truncation error) has
    its conjugate as the copy ``lam[j] - i k omega``, and no other eigenvalue there.  A pair of two classes has both:
    the conjugate, and the copy of ``lam[j]``'s own class next to it, apart by the truncation error (TR9 at H = 5:
    up to 6.5e-3 omega in the real part, 2.1e-3 omega in the imaginary part).  Without this the selection took a
    pair's first member, counted its conjugate as a copy, and took the edge's next eigenvalue in its place: a less
    converged copy of the conjugate's class (mu_max off by up to 4e-3 on TR9 at H = 5).  The copies +-i omega of a
    real exponent (2 b = 2 omega, an even multiple) stay copies."""
    k = round(2.0 * lam[j].imag / scale)
    if k % 2 == 0:
        return False
    d = (lam - (lam[j] - 1j * k * scale)) / scale
    near = (np.abs(d.real) < PAIR_COPY_TOL) & (np.abs(d.imag) < PAIR_COPY_TOL)
    near[i] = False
    return bool(near.any())


def select_exponents(lam: np.ndarray, weights: np.ndarray, omega: float, n: int,
                     edge_tol_re: float | None = None, conjugate_members: bool = False) -> np.ndarray:
    """Indices of the n Floquet exponents: largest central weight first, one per class mod i omega.

    Eigenvalues ``lambda + i k omega`` of the truncated Hill matrix are copies of one exponent.
    The trivial exponent's eigenvector (the LCO's time derivative) has *no* constant harmonic,
    so its copies at ``+- i omega`` outweigh it; taking one representative per class keeps a
    copy from displacing a genuine exponent (the multiplier ``exp(lambda T)`` is the same).
    ``edge_tol_re`` (relative to omega): the class test's tolerance on the real part for two eigenvalues that both lie
    within CLASS_TOL_IM omega of the strip's edge |Im| = omega / 2 (CLASS_TOL_RE elsewhere; see _edge_classes).
    ``conjugate_members``: the exact conjugate of a chosen eigenvalue is always the other member of a pair, never a
    copy of its class (the last of _edge_classes' selections).
    """
    order = np.argsort(-weights, kind="stable")
    chosen: list[int] = []
    scale = max(omega, 1e-300)
    for i in order:
        li = lam[i]
        dup = False
        for j in chosen:
            d = (li - lam[j]) / scale
            tol_re = CLASS_TOL_RE
            if edge_tol_re is not None and max(abs(abs(li.imag) / scale - 0.5), abs(abs(lam[j].imag) / scale - 0.5)) \
                    < CLASS_TOL_IM:
                tol_re = edge_tol_re
            if abs(d.real) < tol_re and abs(d.imag - round(d.imag)) < CLASS_TOL_IM and round(d.imag) != 0:
                if abs(li - np.conj(lam[j])) <= CONJUGATE_TOL * scale and (conjugate_members
                                                                          or _pair_member(lam, i, j, scale)):
                    continue
                dup = True
                break
        if not dup:
            chosen.append(int(i))
            if len(chosen) == n:
                break
    return np.array(chosen, dtype=int)


#: the dense "imag" selection is checked against Liouville's formula (the 2N exponents sum to the mean trace of the
#: periodic Jacobian, which is the Hill matrix's trace over 2H+1): when its sum misses it by more than LIOUVILLE_SELECT
#: relative to ``sum |Re| + omega``, the selection with the strip edge's looser class test (_edge_classes) is taken if
#: it misses by less than a tenth as much.  The truncation error of the sum is 1e-4 to 7e-4 of that scale on TR9's
#: whirl branch at H = 8; a class taken twice and one dropped misses by their distance (0.3 there)
LIOUVILLE_SELECT = 1e-2


def _edge_classes(lam: np.ndarray, pick: np.ndarray, omega: float, n: int, trace: float) -> np.ndarray:
    """``pick``, or the "imag" selection with the strip edge's class test when that one keeps Liouville's formula and
    ``pick`` does not (see LIOUVILLE_SELECT).

    At the strip's edge (|Im| near omega / 2) the copies ``lambda + i k omega`` of one class are the least converged of
    the truncated spectrum: on TR9's whirl branch at H = 8 (345.3 m/s) a deep conjugate pair (|mu| = 1.5e-6) and the
    copies of its conjugate differ by 1.6e-3 omega in the real part, beyond CLASS_TOL_RE, so the selection took that
    class twice (two pairs at -50.95 and -50.99 1/s) and dropped the pair at -5.0 +- 12.3i (|mu| = 0.27) whose |Im| is
    larger: its sum then missed the mean trace by 92 1/s.  The second selection counts two eigenvalues near the edge as
    copies when their real parts agree to PAIR_COPY_TOL (the edge's measured truncation error, as _pair_member).
    When that one misses too, the third counts the exact conjugate of a chosen eigenvalue as the other member of its
    pair (never a copy of its class): at 347.86 m/s on the same branch the pair -5.08 +- 12.01i lies within 0.009 omega
    of its conjugate's copies (a pair about to meet on the negative real axis) with no copy of its own class next to
    its conjugate (what _pair_member looks for), so both selections took it as one self-conjugate class and a deep
    class thrice (its edge copies 0.04 1/s apart): a miss of 46.5 1/s.  A class that is closed under conjugation (a
    negative real multiplier) taken twice misses by its real part, so this selection is taken only when it keeps the
    sum."""
    scale = max(omega, 1e-300)

    def miss(p):
        return abs(float(np.sum(lam[p].real)) - trace) / (float(np.sum(np.abs(lam[p].real))) + scale)

    m0 = miss(pick)
    if not m0 > LIOUVILLE_SELECT:
        return pick
    for members in (False, True):
        alt = select_exponents(lam, -np.abs(lam.imag), omega, n, edge_tol_re=PAIR_COPY_TOL, conjugate_members=members)
        if len(alt) == len(pick) and miss(alt) < 0.1 * m0:
            return alt
    return pick


def koopman_monodromy(problem, dF: np.ndarray, omega: float, V: float, hill: np.ndarray | None = None) -> np.ndarray:
    """Koopman-Hill approximation of the monodromy matrix, ``C expm(Hill T) W`` (2N x 2N)."""
    if hill is None:
        hill = hill_matrix(problem, dF, omega, V)
    import scipy.linalg  # lazy: Koopman only (its import costs 0.19 s)

    n, H = problem.n, problem.harmonics
    T = 2.0 * np.pi / omega
    # exp(Hill T) W: only the constant-harmonic block columns are needed
    E = scipy.linalg.expm(hill * T)
    EW = E[:, :n].reshape(2 * H + 1, n, n)
    return EW[0] + EW[1::2].sum(axis=0)


def koopman_stability(problem, dF: np.ndarray, omega: float, V: float, hill: np.ndarray | None = None) -> Floquet:
    """Floquet multipliers as the eigenvalues of the Koopman-Hill monodromy approximation."""
    Phi = koopman_monodromy(problem, dF, omega, V, hill)
    return from_multipliers(np.linalg.eigvals(Phi), "koopman")
