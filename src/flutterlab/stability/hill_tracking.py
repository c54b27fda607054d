"""Hill's method along a branch by root tracking of the Hill characteristic polynomial.

The 2N Floquet exponents picked by the dense Hill method (:func:`hill_stability`, central-
harmonic sorting) move continuously along a branch.  Between consecutive points they are
re-converged as roots of ``p(s) = det(s I - Hill)`` with the Aberth-Ehrlich iteration, without
forming or factorising the 2N(2H+1) Hill matrix:

    p(s) = prod_k det((s + i k omega) I - Q) * det(I - T_G D_R(s))            (determinant lemma)

in the complex exponential basis ``k = -H..H``, where ``T_G`` is the block-Toeplitz matrix of
the Fourier coefficients ``G_l`` of ``df_nl/dx_n(t)`` on the LCO (size m(2H+1)) and
``D_R(s) = blockdiag_k R(s + i k omega)`` with the receptance ``R(s) = E_v (s I - Q)^-1 q_n``.
Its logarithmic derivative, ``sum_{k,i} 1/(s + i k omega - nu_i) - tr((I - T_G D_R)^-1 T_G D_R')``
(``nu_i`` the eigenvalues of Q), costs one m(2H+1) complex solve.  Each tracked root is
updated by ``s_i <- s_i - 1 / (p'/p(s_i) - sum_{j != i} 1/(s_i - s_j))``, which keeps the roots
apart (important near folds, where a critical exponent meets the trivial one).

Three properties of the problem make a step cheap (bench/bench_continuation.py):

* the trivial exponent is exactly 0 (mod i omega) when the AFT is exact (polynomial forces with
  the default ``(p+1)H+1`` samples): the Galerkin residual is then equivariant under time shifts,
  so the derivative of the orbit is an exact eigenvector.  It is held fixed and only enters the
  separation sum (deflation) instead of being iterated;
* ``p`` has real coefficients up to the shift ``s -> s + i omega``, so the tracked set is closed
  under conjugation: ``p'/p`` is evaluated at the real exponents and at one member of each
  conjugate pair, the other member is its mirror image;
* the iteration of the tracked roots (only 2N of the 2N(2H+1) roots of ``p``) converges
  quadratically, ``e' ~ e (e + e_j) / d`` with ``d`` the distance to the nearest other root: a
  correction whose square is below the tolerance is accepted without a confirming iteration.

This is the same truncated Hill eigenproblem as the dense method (the Galerkin matrix of the AFT
equals ``T_G`` built from the same time samples), so the exponents agree to rounding.  The
tracker falls back to the dense method, and re-seeds from it, at the first point, every
``verify_every`` points, and whenever a root fails to converge, two roots merge, a root moves by
more than ``max_move * omega`` (a jump to a shifted copy) or the exponents stop satisfying
Liouville's formula (the sum of the exponents equals the mean trace of the periodic Jacobian;
the truncation error of that sum drifts slowly along the branch, so a change from the previous
point of more than ``liouville_tol`` relative means a root was lost).  That premise fails on some branches at
low H (TR9 at H = 5: the sum's truncation error jumps by up to 1.5 1/s between neighbouring points, carried by
exponents deep inside the unit circle): when the dense fallback twice in a row finds the very exponents that only
the Liouville test had rejected, the test is suspended on that branch, and every ``LIOUVILLE_VERIFY``-th point
is solved densely as well and compared with the tracked exponents; a disagreement arms the test again.

The symmetric iteration keeps real roots real and pairs conjugate, so by itself it cannot follow a pair that meets
on the real axis and splits into two real exponents, nor two real ones that meet and leave it as a pair.  It
repairs both on the way (:meth:`HillTracker._split_pairs`, :meth:`HillTracker._merge_reals`): a leader that steps
across the axis from close to it becomes two real roots, two real roots that step past each other become a pair.
A track that would fail (stalled or unconverged) is accepted when every exponent not yet converged is certainly
deep inside the unit circle (``RESCUE_MU``), and the branch's message says at how many points exponents were
left approximate.  On small Hill matrices (``ASYM_SKIP_ROWS``) a failed symmetric track goes to the dense method
at once instead of the asymmetric retry.

At a symmetric orbit (odd harmonics only, odd nonlinearity: TR9) the Fourier coefficients ``G_l`` vanish for odd l,
``I - T_G D_R`` is block diagonal in the even and the odd harmonics, and p'/p is computed block by block
(:meth:`HillTracker._families_of`; :func:`flutterlab.stability.hill.harmonic_families` for the dense method).
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace

import numpy as np

from .._assignment import min_cost_assignment
from .._eigen_continuation import EigenContinuation
from .._lagrange import lagrange_extrapolate, lagrange_interpolate
from ..linear import _eig_real
from .floquet import Floquet, from_exponents, multiplier_order
from .hill import (
    CLASS_TOL_IM,
    CLASS_TOL_RE,
    PAIR_COPY_TOL,
    SYMMETRY_TOL,
    block_rows,
    hill_exponents,
    hill_stability,
)

try:  # built by `pip install` (setup.py); optional, see flutterlab.hbm.compiled
    from ._hill_track import MAX_BLOCK as _COMPILED_MAX_BLOCK
    from ._hill_track import MAX_NONLINEAR as _COMPILED_MAX_NONLINEAR
    from ._hill_track import configure as _compiled_configure
    from ._hill_track import eig_continue as _compiled_eig_continue
    from ._hill_track import from_exponents as _compiled_from_exponents
    from ._hill_track import setup as _compiled_setup
    from ._hill_track import track as _compiled_track
except ImportError:  # pragma: no cover - an install without a C compiler
    _compiled_track = _compiled_setup = _compiled_from_exponents = _compiled_configure = _compiled_eig_continue = None
    _COMPILED_MAX_BLOCK = _COMPILED_MAX_NONLINEAR = 0

__all__ = ["HillTracker"]


def _compiled_enabled() -> bool:
    from ..hbm.compiled import AVAILABLE

    return AVAILABLE

#: what a failed tracking step raises (it then falls back to the dense method)
_TRACK_ERRORS = (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError)

#: largest Hill matrix (2N(2H+1)) the dense fallback may eigen-solve: 1700 took 1.8 s here (a 50-DoF model
#: at H = 8); 6800 (200 DoFs) would take minutes and 1.5 GB.  Above it a point the tracker cannot follow
#: gets no multipliers ("not computed"), and the branch says at how many points.
DENSE_HILL_MAX = 2000

#: multipliers of at most this modulus may be left approximate on large models (_deep)
DEEP_MU = 0.5
#: models of any size: a track that would fail (stalled, or unconverged at max_iter) is accepted when every exponent
#: not yet converged is certainly deep, |mu| <= RESCUE_MU with the tenfold margin of _deep.  Below exp(-1) = 0.37,
#: so that also the identification features (log mu_max clipped to [-1, 1]) cannot change.  Measured on TR9 at
#: H = 5 (16 identification runs per dataset): the wandering roots of most stalled tracks sit at Re ~ -30 1/s
#: (|mu| ~ 1e-3)
RESCUE_MU = 0.3
#: the asymmetric retry of a failed symmetric track may take ASYM_ITER times max_iter iterations (it starts off the
#: branch of roots it had)
ASYM_ITER = 3
#: Hill matrices of at most this many rows go from a failed symmetric track straight to the dense method, without
#: the asymmetric retry.  Measured on TR9 (16 identification runs per dataset, H = 5, 198 rows): a retry cost 9 ms on
#: average and succeeded half the time, the dense eigenvalues 13 ms; skipping it cut the tracker's work by 5-10 %
#: with the same multipliers (to 5e-9).  At H = 8 (306 rows, dense 40 ms) the retry pays (whirl branch 1.55 s with it,
#: 1.60 s without)
ASYM_SKIP_ROWS = 256
#: Hill matrix size (2N(2H+1)) above which deep exponents may be left approximate instead of calling the dense
#: fallback (0.35 s at 1000 rows): measured on a 30-DoF random model (1020 rows), 25 points: mu_max equal to
#: the dense method's to 1.1e-12, multipliers above DEEP_MU to 3.8e-10, the deep ones to 0.045, every
#: verdict the same; 0.18 s against 12.4 s for the dense method at every point
APPROXIMATE_ABOVE = 1000

#: dense fallbacks in a row that confirm exponents the Liouville test had rejected (a false alarm each) before the
#: test is suspended on a branch; while it is suspended every LIOUVILLE_VERIFY-th point is solved densely as well
#: and compared with the tracked exponents (a disagreement re-arms the test).  Measured on TR9 at H = 5 (8 random
#: identification runs, 753 points): the truncation error of the exponent sum jumps by up to 1.5 1/s between
#: neighbouring points there, with the dense method giving the very exponents the test had rejected; with the test
#: off the 203 dense fallbacks fell to 39 and every multiplier stayed that of the dense method (to 1.2e-10)
LIOUVILLE_FALSE_ALARMS = 2
LIOUVILLE_VERIFY = 10

#: Liouville's test allows each exponent near the strip's edge (|Im| within EDGE_REACH omega of an odd multiple of
#: omega / 2, where the conjugate's copy lambda* + i k omega comes within 2 EDGE_REACH omega of it) an error of
#: PAIR_COPY_TOL omega in its real part (:func:`edge_allowance`): such a root and its conjugate's copy are two roots of
#: the truncated Hill determinant, equal in exact arithmetic, that the truncation splits, and the track may follow
#: either.  Measured on TR9's whirl branch at H = 8 (issue #13, 2026-12-25): the three dense fallbacks left were
#: Liouville rejections at 345.3, 347.0 and 348.75 m/s of tracks that had followed the other copy of an edge pair
#: (0.011-0.021 omega from the edge), real parts 7e-4 to 1.7e-3 omega from the dense method's, sums 0.026-0.080 1/s off
#: against a tolerance of 0.03; at every other point the tracked exponents within 0.01-0.02 omega of the edge were
#: within 1e-3 omega of the dense ones, those further out within 1.1e-7.  PAIR_COPY_TOL is the dense selection's own
#: bound of the edge's truncation error (6.5e-3 omega measured at H = 5).  A lost root moves the sum by the distance
#: between two classes (1 to 50 1/s there), and the class test (one exponent per class) stays
EDGE_REACH = 0.03


def edge_allowance(lam, omega: float) -> float:
    """Liouville's allowance (1/s) for the exponents ``lam`` (1/s) near the strip's edge: PAIR_COPY_TOL omega for each
    one whose ``|Im|`` is within EDGE_REACH omega of an odd multiple of ``omega / 2`` (see EDGE_REACH)."""
    scale = max(float(omega), 1e-300)
    n = 0
    for z in lam:
        f = abs(z.imag) / scale
        if abs(f - math.floor(f) - 0.5) < EDGE_REACH:
            n += 1
    return n * PAIR_COPY_TOL * scale


#: a track from the exponents of another harmonic order (:meth:`HillTracker.track_from` without ``offset``: the first
#: orbit of a stability change's check at H', continuation/resolution.py) keeps the seeds' sum of exponents to
#: ``liouville_tol`` plus ORDER_LIOUVILLE_TOL, both relative to ``sum |Re| + max(omega, 1)``.  The truncation error of
#: the sum is not the same at H and H': on TR9's whirl branch (H = 8 -> 10, 300-350 m/s, where the orbit's top
#: harmonics reach 8 % of the first and the exponents near the strip's edge are not resolved) it moves from about
#: 0.01 to -0.1..-0.2 1/s, 3.6e-4 to 6.9e-4 of that scale, and the tracks there, without the test, gave the dense
#: method's multipliers to 7e-12 at all three of its first orbits.  A lost root changes the sum by the distance
#: between two classes (1 to 50 1/s there); a jump by less than the tolerance (0.6 1/s there) is left to the class
#: test (one exponent per class modulo i omega)
ORDER_LIOUVILLE_TOL = 2e-3

#: the symmetric iteration stalls from its STALL_AFTER-th iteration on when a root not yet converged took a step larger
#: than STALL_RATIO times its step two iterations before: converging roots shrink their steps quadratically (linearly, by
#: 1/4 per two steps, at a double root).  At a stall the two rescues are tried (see STALL_GIVES_UP for the rest).
#: Measured on TR9 at H = 5 (16 identification runs, 1193 points): the 125 symmetric tracks that ran into max_iter
#: had wandered with steps of ~1 1/s from their third iteration on (roots deep inside the unit circle); the test catches
#: all of them at the fifth, and 11 of the 1030 that converged (between their 6th and 10th iteration)
STALL_AFTER = 5
STALL_RATIO = 0.5
#: what a stall that neither rescue (RESCUE_MU, FOLD_NEAR) applies to does: False, the default, iterates on to max_iter
#: (then "unconverged", or the deep rescue); True gives the track up at once ("stalled": the asymmetric retry or the
#: dense method next).  Giving up paid while the dense selection dropped a member of a conjugate pair at the strip's
#: edge; since it keeps both (hill.CONJUGATE_TOL) it costs dense solves.  Measured (issue #13, 2026-12-24), iterating on
#: against giving up: twelve random TR9 runs at H = 5 (Kb2 in -40..-20, Kb3 in 300..900, seed 0) 16.74 G against
#: 17.18 G instructions (callgrind, -2.5 %), 79 against 86 dense solves; TR9 at H = 8, beta_0 2102 against 2205 p'/p
#: evaluations and 1 dense solve against 2, whirl 3667 against 3757; the same verdicts, mu_max to 1e-6.  The stall test
#: still decides when the rescues are tried (from STALL_AFTER on), so the fold rescue of a refined fold's double root
#: and the deep rescue keep their early exits
STALL_GIVES_UP = False

#: the convergence test of a tracked exponent asks for its multiplier to the accuracy it asks of a multiplier on the
#: unit circle: the tolerance ``tol max(omega, 1)`` on the exponent is scaled by ``1 / |mu|`` (up to DEEP_TOL) for
#: ``|mu| < 1``, since an exponent error d moves the multiplier by ``|mu| T d``.  Measured on TR9 at H = 8 (issue #13,
#: 2026-12-25): p'/p evaluations 3046 -> 2760 on the whirl branch, 2033 -> 1974 on beta_0; every multiplier against
#: the dense method's and mu_max the same as with DEEP_TOL = 1 to 1e-10
DEEP_TOL = 1e4


def deep_factor(re_lam: float, T: float) -> float:
    """``min(DEEP_TOL, max(1, 1 / |mu|))`` with ``|mu| = exp(Re lambda T)`` (see DEEP_TOL)."""
    x = -re_lam * T
    if x <= 0.0:
        return 1.0
    return DEEP_TOL if x >= math.log(DEEP_TOL) else math.exp(x)


#: the compiled track (flutterlab.stability._hill_track) runs on Hill problems with m (2H+1) <= its MAX_BLOCK, at most its
#: MAX_NONLINEAR nonlinear DoFs and at most this many states: its small dense LU of the eigenvectors (unblocked C) would cost more than LAPACK's on large models
COMPILED_MAX_STATE = 60

#: at a refined fold the critical exponent meets the fixed trivial one in a double root of the Hill determinant, whose
#: iterates wander at the rounding floor (about 1e-8 1/s on the rig at H = 8) and stall: a stalled track of the fold point
#: is accepted when every exponent not converged lies within FOLD_NEAR * omega of the trivial one (a multiplier 1 to
#: about 1e-7; the dense method gives 1 + 2e-9 there), instead of solving the dense Hill matrix
FOLD_NEAR = 1e-6

#: the compiled setup continues the eigenpairs of Q(V) by Newton from the last speed's (flutterlab.stability._hill_track.
#: eig_continue; LAPACK where that fails): the same eigenvalues to rounding.  Its cost grows as n^4 (a bordered LU per
#: pair and iteration), so only up to EIG_CONTINUE_MAX_STATE states: on the rig (6) 143 000 instructions per point
#: against numpy eig's 30 us; at TR9's 18 states it would take about 1.5 ms against LAPACK's 0.07 ms
EIG_CONTINUATION = True
EIG_CONTINUE_MAX_STATE = 8

#: from this many states on, the eigen-decomposition of Q(V) is continued from point to point by Newton's method on
#: all eigenpairs at once, in BLAS-3 products (flutterlab._eigen_continuation; LAPACK's geev at the first point and
#: wherever the continuation declines).  Measured with one Newton step against geev with the solve for Phi^-1 q_n:
#: 0.54 against 1.43 ms at 48 states, 2.3 against 9.9 at 100, 53 against 209 at 400 (at 30 states 0.37 against 0.50,
#: too close to be worth the change of path).  The eigenvalues agree with LAPACK's to rounding (about 1e-14 of the
#: largest), not to the bit.
EIG_NEWTON_MIN_STATE = 48

#: the separation sum of the Aberth step includes the copies s_j + i k omega, |k| <= SEPARATION_COPIES (and <= H), of
#: every tracked root: they are roots of p too (to the truncation error), and an iterate that is not kept from them can
#: slide onto the copy of another class.  The fixed points stay the exact roots of p whatever the set; it only shapes
#: the convergence.  Measured with 2 (the copies at +-2 i omega as well; against the dense method at every point of TR9
#: at H = 5 and 8, the rig at H = 5 and 8, the quasi-steady file and aerofoil R1: the same verdicts, mu_max within
#: 8.7e-7 as with 1): TR9's whirl branch at H = 8 (omega = 24 rad/s, modes up to 50 rad/s) needs 6 dense fallbacks
#: instead of 14 and 8 % fewer p'/p evaluations (tests/test_tiltrotor_continuation.py); but at H = 5 (identification
#: runs) the stall rule then saves nothing on the run it was measured on, and at one point of another run the deep
#: exponents left approximate are no longer closed under conjugation (|mu| ~ 3e-4, 1e-4 off).  Not adopted until the
#: stall rule and the rescue are measured again with it (4 was worse: one whirl stability change at H = 5 moved by
#: 0.2 m/s from the dense method's)
SEPARATION_COPIES = 1
#: at a symmetric orbit (``_families``) iterate each exponent on the factor of p of its own harmonic family:
#: ``p = p_0 p_1``, ``p_f(s) = prod_{k in f} det((s + i k omega) I - Q) det(A_f(s))`` with ``A_f`` the even (f = 0) or
#: odd (1) harmonics' block of ``I - T_G D_R``.  Every exponent is a root of one factor (its Hill eigenvector lies on
#: one family), so Aberth's iteration on that factor alone, separated only from that factor's roots (the tracked ones
#: of the family, the other family's at +-i omega), converges to the same exponent for half the work per step: one
#: block of p'/p instead of two.  The family of an exponent is that of its dense eigenvector (hill_exponents), or,
#: for the linear seeds at the Hopf point, that of the harmonic k of ``nu + i k omega``; a shift by an odd multiple
#: of i omega into the central strip moves it to the other family.  False: the whole p'/p at every root (as before)
FAMILY_ITERATION = True

#: more tracked exponents than this: the O(n^2) bookkeeping of a step runs on arrays instead of in Python
#: (bit-identical results are kept for the small models, whose tests record them)
VECTOR_N = 24


def structure_changed(hist, pred):
    """Keep the last tracked value, in place of the extrapolation ``pred``, of every root that is real at some points of
    the history ``hist`` ((s, exponents) pairs) and complex at others: a conjugate pair that has just split into two real
    exponents, or two real ones that have just merged into a pair.  Such a root moves as a square root of the distance
    to the collision, which a polynomial in arclength does not follow: measured on TR9's whirl branch at H = 8, the
    extrapolation of two real exponents 1.8 1/s apart (a pair split two points before) came out as two complex values
    off the axis and not each other's conjugates, both iterates then converged onto the same real root, the other one
    was pushed away by the separation (to -133 1/s) and the track failed ("moved") at 3 of the branch's 6 dense
    fallbacks.  Returns the number of roots kept.

    Up to VECTOR_N roots the test runs on Python complex numbers (the same comparisons: ``abs`` of a complex is
    ``hypot`` in both; numpy's calls on arrays this small cost more than the work).  The compiled track makes the same
    test in its prediction (flutterlab.stability._hill_track.predict); this one serves the Python path and the
    transient points' interpolated starts."""
    n = len(pred)
    if n <= VECTOR_N:
        masks = [[abs(z.imag) <= 1e-8 * max(abs(z), 1.0) for z in np.asarray(h[1], dtype=complex).tolist()]
                 for h in hist]
        kept = 0
        for i, flags in enumerate(zip(*masks)):
            if any(flags) and not all(flags):
                pred[i] = complex(hist[-1][1][i])
                kept += 1
        return kept
    ex = np.array([h[1] for h in hist])
    real = np.abs(ex.imag) <= 1e-8 * np.maximum(np.abs(ex), 1.0)
    changed = real.any(axis=0) & ~real.all(axis=0)
    if changed.any():
        pred[changed] = ex[-1][changed]
    return int(changed.sum())


class HillTracker:
    """Floquet exponents by Hill's method, tracked from point to point (see module docstring)."""

    def __init__(self, problem, verify_every: int = 200, tol: float = 1e-10, max_iter: int = 10,
                 max_move: float = 0.2, sorting: str = "imag", liouville_tol: float = 1e-4,
                 dense_max: int = DENSE_HILL_MAX, approximate_above: int = APPROXIMATE_ABOVE,
                 split_pairs: bool = True, merge_reals: bool = True):
        self.sorting = sorting
        #: whether the symmetric iteration splits a conjugate pair that meets on the real axis (see _split_pairs)
        self.split_pairs = bool(split_pairs)
        #: whether it also merges two real roots that cross into a conjugate pair (see _merge_reals)
        self.merge_reals = bool(merge_reals)
        #: Hill matrix size above which deep exponents may stay approximate (see _deep)
        self.approximate_above = int(approximate_above)
        #: the dense fallback runs only when the Hill matrix has at most this many rows
        self.dense_max = int(dense_max)
        #: points left without multipliers because the dense fallback was too large
        self.n_skipped = 0
        #: points whose deep exponents were left approximate (|mu| <= DEEP_MU on large models, RESCUE_MU where a track
        #: would otherwise have failed)
        self.n_approximate = 0
        self._approximate_next = 0
        self._liou_err = 0.0  # error bound of the previous point's Liouville sum from approximate exponents
        self._liou_err_next = 0.0
        self._setup_last = None
        self._eig_last = None  # (eigenvalues, eigenvectors) of the last Q(V) (the compiled setup continues them)
        #: the eigen-decomposition of Q(V) continued by Newton's method on large models (EIG_NEWTON_MIN_STATE), or None
        self.eigen_continuation = EigenContinuation() if EIG_CONTINUATION and problem.n >= EIG_NEWTON_MIN_STATE \
            else None
        self.problem = problem
        self.verify_every = int(verify_every)
        self.tol = tol
        self.max_iter = max_iter
        self.max_move = max_move
        self.liouville_tol = liouville_tol
        self._lam = None
        #: the harmonic family of each tracked exponent (0 even, 1 odd: see FAMILY_ITERATION), or None (unknown)
        self._fam = None
        self._fam_next = None
        #: the Liouville offset (1/s) of the exponents of the last successful :meth:`track_from`
        self.last_offset = None
        self._lam_prev = None
        self._hist = []
        self._s = None
        self._since_dense = 0
        self._itriv = None
        self._liou_offset = 0.0
        self._liou_rejected = None  # exponents of this point that only the Liouville test rejected
        self._liou_false = 0  # dense fallbacks in a row that confirmed such exponents
        #: whether the Liouville test is suspended on this branch (see LIOUVILLE_FALSE_ALARMS)
        self.liouville_suspended = False
        #: Liouville rejections that the dense method confirmed (false alarms), and re-armings of the test
        self.n_liouville_false = 0
        self.n_liouville_rearmed = 0
        self._flags = None
        self._flags_next = None
        self._shift = None
        self.n_dense = 0
        self.n_tracked = 0
        #: rejected tracking steps by reason, load-independent counts for benchmarks: "unconverged" (max_iter
        #: reached), "moved" (non-finite or moved by more than max_move omega), "liouville" (the sum of the
        #: exponents left its drift), "merged" (two exponents met), "class" (a new pair in one class mod i omega),
        #: "stalled" (a root of the symmetric iteration stopped converging, see STALL_AFTER)
        self.failures = {}
        self._last_failure = None  # the reason of the last rejected step
        self.iterations = 0
        #: evaluations of p'/p (one per root and iteration; a load-independent count for benchmarks)
        self.n_logderiv = 0
        #: load-independent counts of the symmetric iteration's repairs: conjugate pairs split into two real roots
        #: (_split_pairs), real roots merged into a pair (_merge_reals), and tracks whose iteration ended with only
        #: deep exponents unconverged (RESCUE_MU; the track's later checks may still reject it)
        self.n_split = self.n_merged = self.n_rescued = 0
        #: refined folds whose stalled track was accepted (FOLD_NEAR), and the flag that the next point is one
        self.n_fold_rescued = 0
        self._fold_next = False
        H, m = problem.harmonics, problem.m
        deg = problem.system.polynomial_degree
        #: the trivial exponent is exact (see module docstring): deflate it instead of tracking it
        self.exact_trivial = deg is not None and problem.n_time >= (deg + 1) * H + 1
        self._kc = np.arange(-H, H + 1)  # complex harmonic indices
        nt = problem.n_time
        theta = 2 * np.pi * np.arange(nt) / nt
        self._l = np.arange(-2 * H, 2 * H + 1)
        self._fourier = np.exp(-1j * np.outer(self._l, theta)) / nt  # (4H+1, nt)
        kk = self._kc[:, None] - self._kc[None, :]  # k - j
        self._toep_idx = kk + 2 * H
        self._eye = np.eye(m * (2 * H + 1))
        # the rows of I - T_G D_R (harmonic k = -H..H major, m DoFs each) and the harmonic positions of the even and
        # the odd harmonics, for symmetric orbits (_families_of); _families is that of the last setup (None: coupled)
        self._family_rows = tuple((block_rows(ks, m), ks)
                                  for ks in (np.flatnonzero(self._kc % 2 == 0), np.flatnonzero(self._kc % 2 != 0)))
        self._families = None
        #: the copies i k omega, |k| <= min(SEPARATION_COPIES, H), of every tracked root in the separation sum
        self.n_copies = min(SEPARATION_COPIES, H)
        self._copies = 1j * np.arange(-self.n_copies, self.n_copies + 1, dtype=float)
        sys_ = problem.system
        self._nl_rows = np.asarray(sys_.nl_state_index)
        #: the root iteration runs compiled (flutterlab.stability._hill_track) on small Hill problems: always when
        #: m(2H+1) <= its MAX_BLOCK, and at the symmetric orbits (_families_of) of models whose larger Hill problems
        #: split into two blocks of at most m(H+1) <= MAX_BLOCK rows (TR9 at H = 8: 27 and 24 of 51); the others
        #: take numpy's batched LAPACK (with the compiled setup)
        self._compiled = (_compiled_track is not None and _compiled_enabled() and m <= _COMPILED_MAX_NONLINEAR
                          and m * (H + 1) <= _COMPILED_MAX_BLOCK and problem.n <= COMPILED_MAX_STATE)
        self._compiled_full = self._compiled and m * (2 * H + 1) <= _COMPILED_MAX_BLOCK
        #: the compiled p'/p inverts its blocks of 20 rows and more by LAPACK (flutterlab.hbm.compiled.use_lapack)
        self._lapack = False
        if self._compiled:
            from .._lapack import pointers
            from ..hbm.compiled import use_lapack
            from . import _hill_track

            self._lapack = use_lapack(problem)
            if self._lapack:
                _hill_track.set_lapack(pointers())

    def reset(self):
        """Forget the tracked exponents: the next point is solved densely and seeds the tracking again."""
        self._lam = None
        self._fam = None
        self._lam_prev = None
        self._hist = []

    # ------------------------------------------------------------------ pieces
    def _setup(self, a, omega, V):
        """The pieces of p'/p at the orbit ``a`` (omega, V); the last one is kept, since the asymmetric
        retry of a failed step asks for the same point (its eigen-decomposition of Q(V) is the cost of a
        large model's step: 0.09 s at 400 states)."""
        key = (float(omega), float(V))
        last = self._setup_last
        if last is not None and last[0] == key and last[1].shape == np.shape(a) and last[1].tobytes() == \
                np.asarray(a, dtype=float).tobytes():  # the same orbit, bit for bit
            return last[2]
        out = self._setup_new(a, omega, V)
        self._setup_last = (key, np.array(a, copy=True), out)
        return out

    def _setup_new(self, a, omega, V):
        p = self.problem
        H, m = p.harmonics, p.m
        df = p.df_samples(a)  # (m, m, nt): Newton's last AFT at this very orbit, when it is one
        Q, _, qn, _ = p.matrices(V)
        if self._compiled:  # the same pieces, compiled (flutterlab.stability._hill_track.setup)
            # the eigenpairs of Q(V) continued by Newton from the last speed's (LAPACK when that fails)
            last = self._eig_last if EIG_CONTINUATION and p.n <= EIG_CONTINUE_MAX_STATE else None
            eig = None if last is None else _compiled_eig_continue(Q, *last)
            if eig is None:
                nu, Phi, Xr = self._eigen_decomposition(Q, V)
                eig = (nu, Phi) if Xr is None else (nu, EigenContinuation.complex_vectors(
                    Xr, *self.eigen_continuation.structure))
            self._eig_last = eig
            TG, base, Cm, Bm, liou, split = _compiled_setup(df, Q, qn, eig[0], eig[1], self._nl_rows, self._fourier,
                                                            float(omega), H, SYMMETRY_TOL)
            self._families = self._family_rows if split else None
            return TG, base, Cm, Bm, liou
        if m == 1:
            G = self._fourier @ df[0, 0]  # (4H+1,)
            G = self._families_of(G)
            TG = G[self._toep_idx]
            G0 = G[2 * H].reshape(1, 1)
        else:
            G = np.einsum("lt,ijt->lij", self._fourier, df)  # (4H+1, m, m)
            G = self._families_of(G)
            TG = G[self._toep_idx]  # (2H+1, 2H+1, m, m): block (k, j) = G_{k-j}
            TG = TG.transpose(0, 2, 1, 3).reshape((2 * H + 1) * m, (2 * H + 1) * m)
            G0 = G[2 * H]
        nu, Phi, Xr = self._eigen_decomposition(Q, V)
        if Xr is not None:  # continued (EIG_NEWTON_MIN_STATE): the modal pieces from its real form
            Cm, Bm = EigenContinuation.modal(Xr, *self.eigen_continuation.structure, self._nl_rows, qn)
        else:
            Cm = Phi[self._nl_rows]  # E_v Phi (m, n)
            try:
                Bm = np.linalg.solve(Phi, qn.astype(complex))  # Phi^-1 q_n (n, m)
            except np.linalg.LinAlgError:
                raise np.linalg.LinAlgError("Q(V) is not diagonalisable") from None
        liou = self._liouville(Q, qn, G0)
        base = 1j * omega * self._kc[:, None] - nu[None, :]  # (K, n): 1/(s + base) is the resolvent
        return TG, base, Cm, Bm, liou

    def _eigen_decomposition(self, Q, V):
        """``(nu, Phi, Xr)``: the eigenvalues of Q(V) with either their eigenvectors ``Phi`` (LAPACK's geev; ``Xr``
        None) or the real form ``Xr`` of the decomposition continued from the last speed (``Phi`` None; large
        models, EIG_NEWTON_MIN_STATE; its structure is :attr:`eigen_continuation`'s)."""
        ec = self.eigen_continuation
        if ec is not None:
            out = ec(Q, V)
            if out is not None:
                return out[0], None, out[1]
        nu, Phi = _eig_real(Q)
        if ec is not None:
            ec.start(V, nu, Phi)
        return nu, Phi, None

    def _families_of(self, G):
        """The Fourier coefficients ``G_l`` (l = -2H..2H) with the odd ones set to zero when they are at most
        ``SYMMETRY_TOL`` of the largest (a symmetric orbit, see :func:`flutterlab.stability.hill.harmonic_families`):
        ``I - T_G D_R`` then splits into the even and the odd harmonics, and :attr:`_families` holds the rows of each
        (None when they are coupled).  p'/p is the sum over the two blocks, each a quarter of the work of the whole."""
        odd = (self._l % 2) != 0
        big = float(np.max(np.abs(G)))
        if float(np.max(np.abs(G[odd]))) > SYMMETRY_TOL * big:
            self._families = None
            return G
        self._families = self._family_rows
        G = G.copy()
        G[odd] = 0.0
        return G

    def _mean_jacobian(self, a):
        """``G_0`` (m, m): the mean of ``df_nl/dx_n`` over the orbit ``a`` (AFT samples)."""
        p = self.problem
        return p.df_samples(a).mean(axis=-1)

    def _liouville(self, Q, qn, G0):
        """Liouville's sum of the Floquet exponents (1/s): the mean trace of the periodic Jacobian,
        ``tr Q + tr(q_n G_0 E_v)``, ``G_0`` the mean of ``df_nl/dx_n`` over the orbit."""
        return float(np.trace(Q).real + np.sum(np.real(G0) * qn[self._nl_rows].T))

    @staticmethod
    def _inverse_diagonals(A, m):
        """Diagonal (m = 1) or diagonal m x m blocks of the inverse of each matrix of ``A`` (r, M, M):
        one batched LAPACK inverse through numpy."""
        r, M, _ = A.shape
        inv = np.linalg.inv(A)
        if m == 1:
            return inv.diagonal(axis1=1, axis2=2)
        blocks = np.arange(M // m)
        return inv.reshape(r, M // m, m, M // m, m)[:, blocks, :, blocks, :].transpose(1, 0, 2, 3)

    def _inverse_diagonals_split(self, A, m):
        """:meth:`_inverse_diagonals` of ``A`` (r, M, M), family by family when the harmonics decouple
        (:attr:`_families`: A is then block diagonal in them, and so is its inverse)."""
        fam = self._families
        if fam is None:
            return self._inverse_diagonals(A, m)
        r, M, _ = A.shape
        out = np.empty((r, M // m) if m == 1 else (r, M // m, m, m), dtype=complex)
        for rows, ks in fam:
            out[:, ks] = self._inverse_diagonals(A[:, rows[:, None], rows[None, :]], m)
        return out

    def _logderiv(self, svals, omega, TG, base, Cm, Bm, fams=None):
        """p'(s)/p(s) of the Hill characteristic polynomial at each of ``svals``.

        With ``A = I - T_G D_R`` the second term is ``tr(A^-1 T_G D_R') = tr((A^-1 - I) D_R^-1 D_R')``
        (since ``A^-1 T_G D_R = A^-1 - I``): only the diagonal (blocks) of ``A^-1`` are needed.

        ``fams`` (one family per value, at a symmetric orbit, :attr:`_families`): ``p_f'/p_f`` of the factor of
        ``p = p_0 p_1`` of each value's harmonic family instead, ``p_f(s) = prod_{k in f} det((s + i k omega) I - Q)
        det(A_f(s))`` with ``A_f`` the family's block of ``A`` (see FAMILY_ITERATION): half the work.
        """
        svals = np.asarray(svals, dtype=complex)
        if fams is None or self._families is None:
            return self._logderiv_block(svals, TG, base, Cm, Bm, self._families)
        fams = np.asarray(fams)
        out = np.empty(len(svals), dtype=complex)
        for f, (rows, ks) in enumerate(self._families):
            sel = np.flatnonzero(fams == f)
            if sel.size:
                out[sel] = self._logderiv_block(svals[sel], TG[np.ix_(rows, rows)], base[ks], Cm, Bm, None)
        return out

    def _logderiv_block(self, svals, TG, base, Cm, Bm, families):
        """:meth:`_logderiv` of the harmonics of ``base`` (K, n) with their block ``TG`` of ``T_G``; ``families``
        as :attr:`_families` (the block's inverse taken family by family) or None."""
        inv = 1.0 / (svals[:, None, None] + base)  # (r, K, n): 1 / (s + i k omega - nu_i)
        m = Cm.shape[0]
        M = TG.shape[0]
        r_ = len(svals)
        eye = self._eye if M == self._eye.shape[0] else np.eye(M)
        invert = self._inverse_diagonals if families is None else self._inverse_diagonals_split
        if m == 1:
            res = Cm[0] * Bm[:, 0]  # residues of the scalar receptance
            R = inv @ res  # (r, K)
            dlogR = -((inv * inv) @ res) / R
            A = eye[None] - TG[None] * R[:, None, :]
            d = invert(A, 1)
            return inv.sum(axis=(1, 2)) - np.sum((d - 1.0) * dlogR, axis=1)
        K = base.shape[0]
        CB = Cm[None, None] * inv[:, :, None, :]  # (r, K, m, n)
        R = CB @ Bm  # (r, K, m, m)
        dR = -(CB * inv[:, :, None, :]) @ Bm
        # T_G D_R: block (k, j) = G_{k-j} R_j, one batched product over j
        TGt = TG.reshape(K, m, K, m).transpose(2, 0, 1, 3).reshape(K, M, m)  # (j, (k, a), b)
        TDR = (TGt[None] @ R).transpose(0, 2, 1, 3).reshape(r_, M, M)  # (r, (k, a), (j, c))
        d = invert(eye[None] - TDR, m)  # (r, K, m, m)
        d = d - np.eye(m)
        RdR = np.linalg.solve(R, dR)  # R_k^-1 R_k'
        return inv.sum(axis=(1, 2)) - np.einsum("rkab,rkba->r", d, RdR)

    def mark_fold(self):
        """The next (transient) point is a refined fold: its critical exponent sits at the trivial one (FOLD_NEAR)."""
        self._fold_next = True

    def _try_track(self, a, omega, V, **kw):
        """:meth:`_track`, with a numerical failure (singular matrix, 1/0) reported as None."""
        try:
            return self._track(a, omega, V, **kw)
        except _TRACK_ERRORS:
            return None

    # -------------------------------------------------------------------- api
    def __call__(self, a, omega: float, V: float, dF=None, s: float | None = None,
                 transient: bool = False) -> Floquet:
        """Multipliers at the LCO ``a`` (omega rad/s, V m/s); ``s`` its arclength (for the predictor).

        ``transient=True`` for points that are not the next point of the branch (trial points of a
        refinement, refined special points): they are tracked from the current state, which they
        do not change.
        """
        at_fold, self._fold_next = self._fold_next, False
        if transient:
            lam = None
            if self._lam is not None:
                lam = self._try_track(a, omega, V, predict=False, at_fold=at_fold,
                                       interpolated=self._interpolate(s))
            if lam is None:
                if not self.dense_allowed:
                    self.n_skipped += 1
                    return None
                if dF is None:
                    dF = self.problem.aft(self.problem.split(a))[1]
                self.n_dense += 1
                return hill_stability(self.problem, dF, omega, V, sorting=self.sorting)
            self.n_tracked += 1
            if self._approximate_next:
                self.n_approximate += 1
            return self._floquet(lam, omega, self._fam_next)
        self._s = s
        if self._lam is None and self.exact_trivial:
            fl = self._seed_linear(a, omega, V)
            if fl is not None:
                return fl
        if self._lam is None or (self._since_dense >= self.verify_every and self.dense_allowed):
            return self._dense(a, omega, V, dF)
        self._liou_rejected = None
        # conjugate pairs that split into two real exponents need the asymmetric iteration
        self._last_failure = None
        lam = self._try_track(a, omega, V, symmetric=True)
        # a symmetric track that converged to exponents the Liouville test rejects: the asymmetric one converges
        # to the same (TR9 at H = 5, 16 runs: 35 of 37 times), so the dense method decides at once
        # a small Hill matrix: its dense eigenvalues cost less than the asymmetric retry (see ASYM_SKIP_ROWS)
        if lam is None and not ((self._last_failure == "liouville" or self.hill_rows <= ASYM_SKIP_ROWS)
                                and self.dense_allowed):
            lam = self._try_track(a, omega, V, symmetric=False)
        if lam is None:
            return self._dense(a, omega, V, dF)
        if self.liouville_suspended and self._since_dense + 1 >= LIOUVILLE_VERIFY and self.dense_allowed:
            tracked = lam  # the periodic check while the Liouville test is suspended: the dense method decides
            fl = self._dense(a, omega, V, dF)
            if not self._same_exponents(tracked, np.asarray(fl.exponents, dtype=complex), omega):
                self.liouville_suspended, self._liou_false = False, 0
                self.n_liouville_rearmed += 1
            return fl
        if self._shift is not None:  # the history in the shifted copies, so that it stays smooth
            self._hist = [(h[0], h[1] - self._shift) for h in self._hist]
            self._lam = self._lam - self._shift
        self._lam_prev, self._lam = self._lam, lam
        self._fam = self._fam_next
        if self._approximate_next:
            self.n_approximate += 1
        self._liou_offset = self._liou_next
        self._liou_err = self._liou_err_next
        self._flags = self._flags_next
        self._hist.append((self._s, lam))
        self._hist = self._hist[-4:]
        self._since_dense += 1
        self.n_tracked += 1
        return self._floquet(lam, omega, self._fam)

    def track_from(self, a, omega: float, V: float, exponents, offset: float | None = None,
                   families=None) -> Floquet | None:
        """The multipliers at the orbit ``a`` (omega rad/s, V m/s) by one track from ``exponents`` (1/s), the 2N
        Floquet exponents of a nearby orbit: the same LCO at a lower harmonic order, or a neighbouring orbit at this
        order (the checks of a stability change at H', continuation/resolution.py).  None when the track fails any of
        its tests; the caller then solves densely.  The tracked exponents are roots of this problem's Hill determinant
        to ``tol``, as at any tracked point of a branch.

        Liouville's test has no previous point here.  With ``offset`` (1/s: the truncation error of the seeds' sum,
        ``sum Re(exponents)`` minus the mean trace of their orbit, when that orbit is at this order) the sum must
        keep it, as from point to point along a branch; without it the sum must stay that of ``exponents``, to
        ``liouville_tol`` (when the seeds come from a lower order that resolves the orbit, the change of the mean
        trace and of the truncation error is far below it; a false alarm costs only the dense solve), widened by
        ORDER_LIOUVILLE_TOL (the truncation error of the sum does change with the order where some exponents are not
        resolved).
        :attr:`last_offset` is then this orbit's own offset.  The tracker forgets any state it had: it is meant for
        one-shot use.

        ``families`` (the seeds' :attr:`Floquet.families`, in their order): each exponent is then iterated on its own
        family's factor of the Hill determinant, as along a branch (FAMILY_ITERATION; where this orbit's Hill matrix
        splits), half the work of an evaluation of p'/p.  A family does not change with the harmonic order: it is the
        parity of the harmonics the Hill eigenvector lies on.
        """
        seeds = np.asarray(exponents, dtype=complex).ravel().copy()
        if seeds.shape != (self.problem.n,) or not np.all(np.isfinite(seeds)):
            return None
        T = 2 * np.pi / omega
        itriv = int(np.argmin(np.abs(np.exp(seeds * T) - 1.0)))
        if self.exact_trivial:  # the trivial exponent exactly 0 modulo i omega (see the module docstring)
            seeds[itriv] = 1j * omega * np.round(seeds[itriv].imag / omega)
        self.reset()
        self._lam, self._itriv, self._s = seeds, itriv, None
        if families is not None and np.shape(families) == seeds.shape:
            self._fam = np.asarray(families, dtype=np.int8).copy()
        self._flags = self._shift = None
        self._liou_err, self._liou_rejected = 0.0, None
        try:
            liou = self._setup(a, omega, V)[4]
        except _TRACK_ERRORS:
            return None
        self._liou_offset = float(np.sum(seeds.real)) - liou if offset is None else float(offset)
        self._liou_err = edge_allowance(seeds, omega)  # the seeds may be the edge's other copies (EDGE_REACH)
        if offset is None:  # seeds from another order: its truncation error of the sum may differ (ORDER_LIOUVILLE_TOL)
            self._liou_err += ORDER_LIOUVILLE_TOL * (float(np.sum(np.abs(seeds.real))) + max(omega, 1.0))
        lam = self._try_track(a, omega, V, predict=False)
        self.reset()
        if lam is None:
            return None
        self.last_offset = self._liou_next
        self.n_tracked += 1
        return self._floquet(lam, omega, self._fam_next)

    def liouville_offset(self, a, omega: float, V: float, exponents) -> float:
        """The truncation error of the sum of ``exponents`` (1/s) at the orbit ``a``: ``sum Re(exponents)`` minus
        Liouville's mean trace (the offset :meth:`track_from` takes)."""
        return float(np.sum(np.asarray(exponents, dtype=complex).real)) - self._setup(a, omega, V)[4]

    def _floquet(self, lam, omega, fam=None):
        """The Floquet record of tracked exponents (from_exponents; compiled, with its mu_max, on small problems), with
        the harmonic family of each (``fam``, in the order of ``lam``) when this orbit's Hill matrix splits into the
        two families (:attr:`Floquet.families`)."""
        T = 2 * np.pi / omega
        split = fam is not None and self._families is not None and len(fam) == len(lam)

        def families(ex):  # the record's exponents are lam reordered (by decreasing |mu|): each one's index in lam
            where = np.argmax(ex[:, None] == np.asarray(lam, dtype=complex)[None, :], axis=1)
            return np.asarray(fam, dtype=np.int8)[where]

        if not self._compiled:
            fl = from_exponents(lam, T, "hill")
            return replace(fl, families=families(fl.exponents)) if split else fl
        mu, trivial, ex, mu_max = _compiled_from_exponents(lam, T)
        fl = Floquet(mu, trivial, "hill", ex, families(ex) if split else None)
        fl.__dict__["mu_max"] = mu_max  # the cached property, computed on the way
        return fl

    @property
    def hill_rows(self) -> int:
        """Rows of the dense Hill matrix, 2N(2H+1)."""
        return self.problem.n * (2 * self.problem.harmonics + 1)

    @property
    def dense_allowed(self) -> bool:
        """Whether the dense Hill matrix is small enough for the fallback (``dense_max``)."""
        return self.hill_rows <= self.dense_max

    def notes(self) -> list[str]:
        """What the branch should say about points without multipliers or with approximate deep exponents."""
        out = []
        if self.n_skipped:
            out.append(f"stability not computed at {self.n_skipped} point(s): the Hill root tracker lost the "
                       f"exponents there and the dense Hill matrix ({self.hill_rows} rows) is above the "
                       f"fallback's limit of {self.dense_max}; those points have no multipliers (blank 'stable'), and "
                       f"changes of stability next to them are not located")
        if self.n_approximate:
            mu = DEEP_MU if self.hill_rows > self.approximate_above else RESCUE_MU
            out.append(f"at {self.n_approximate} point(s) some Floquet exponents deep inside the unit circle "
                       f"(|mu| <= {mu:g}, bounded with a tenfold margin on their last step) were left "
                       f"approximate by the Hill root tracker; mu_max above {mu:g} and every stability "
                       f"verdict are unaffected")
        return out

    def _dense(self, a, omega, V, dF):
        """The dense Hill method at this point, re-seeding the tracker; None (no multipliers, the tracker
        keeps its last roots) when the Hill matrix is larger than ``dense_max``."""
        p = self.problem
        if not self.dense_allowed:
            self.n_skipped += 1
            return None
        if dF is None:
            dF = p.aft(p.split(a))[1]
        T = 2 * np.pi / omega
        lam, fam = hill_exponents(p, dF, omega, V, sorting=self.sorting)
        fl = from_exponents(lam, T, "hill")
        if fam is not None:  # in the Floquet record's order
            fam = fam[multiplier_order(np.exp(lam * T))]
        lam = np.asarray(fl.exponents, dtype=complex).copy()
        rejected, self._liou_rejected = self._liou_rejected, None
        if rejected is not None:  # did the Liouville test reject the right exponents?
            if self._same_exponents(rejected, lam, omega):
                self.n_liouville_false += 1
                self._liou_false += 1
                if self._liou_false >= LIOUVILLE_FALSE_ALARMS:
                    self.liouville_suspended = True
            else:
                self._liou_false = 0
        Q, _, qn, _ = p.matrices(V)
        liou = self._liouville(Q, qn, self._mean_jacobian(a))
        kept = self._continue_history(lam, omega)
        if kept is not None:
            kept, order = kept
            fam = None if fam is None else fam[order]
        if kept is None:
            self._itriv = int(np.argmin(np.abs(np.exp(lam * T) - 1.0)))
            self._lam_prev = None
            self._hist = [(self._s, lam)]
        else:
            lam = kept
            self._lam_prev = self._lam
            self._hist = (self._hist + [(self._s, lam)])[-4:]
        if self.exact_trivial:  # snap it to its exact value (the copy the sorting reported)
            lam[self._itriv] = 1j * omega * np.round(lam[self._itriv].imag / omega)
        self._liou_offset = float(np.sum(lam.real)) - liou
        self._liou_err = edge_allowance(lam, omega)  # the next track may follow the edge's other copies
        self._lam = lam
        self._fam = fam
        self._flags = None
        self._since_dense = 0
        self.n_dense += 1
        return fl

    def _seed_linear(self, a, omega, V):
        """The first point without the dense eigensolver, when its orbit is small (the Hopf start).

        The Hill matrix of a small orbit is that of the averaged linear system ``Q + q_n G_0 E_v``
        (block diagonal, eigenvalues ``nu + i k omega``) plus a coupling of the order of the
        amplitude: its eigenvalues shifted into the central strip are accurate seeds.  The critical
        pair +-i omega_H lands on 0 twice: one is the trivial exponent (held at 0), the other the
        critical one (seeded at 1e-6 omega).  Accepted only if every exponent moves by less than
        1e-2 omega from its seed (the orbit really is small); else None (dense method).
        """
        p = self.problem
        G0 = self._mean_jacobian(a)  # (m, m)
        Q, _, qn, _ = p.matrices(V)
        J0 = Q.copy()
        J0[:, self._nl_rows] += qn @ G0
        nu = np.linalg.eigvals(J0)
        k = np.round(nu.imag / omega)
        nu = nu - 1j * omega * k
        fam = (k.astype(int) % 2).astype(np.int8)  # the eigenvalue nu + i k omega lies on harmonic k's family
        order = np.argsort(np.abs(nu))
        itriv, icrit = int(order[0]), int(order[1])
        if abs(nu[icrit]) > 1e-2 * omega:  # no double root at 0: not a Hopf start
            return None
        seeds = nu.copy()
        seeds[itriv] = 0.0
        seeds[icrit] = 1e-6 * omega
        for i in range(len(seeds)):  # real seeds exactly real (the conjugate iteration keeps them so)
            if abs(seeds[i].imag) < 1e-8 * max(omega, 1.0):
                seeds[i] = seeds[i].real
        self._lam, self._itriv, self._lam_prev, self._hist = seeds, itriv, None, []
        self._fam = fam
        self._liou_offset, self._flags = 0.0, None  # Liouville: sum(seeds) = mean trace exactly
        self._liou_err = 0.0
        lam = self._try_track(a, omega, V, predict=False)
        moved = seeds if self._shift is None else seeds - self._shift
        if lam is None or np.max(np.abs(lam - moved)) > 1e-2 * omega:
            self._lam = self._fam = None
            return None
        self._lam = lam
        self._fam = self._fam_next
        self._liou_offset = self._liou_next
        self._liou_err = self._liou_err_next
        self._flags = self._flags_next
        self._hist = [(self._s, lam)]
        self._since_dense = 0
        self.n_tracked += 1
        return self._floquet(lam, omega, self._fam)

    def _continue_history(self, lam, omega):
        """The dense exponents ordered (``(lam[order], order)``) and the history shifted (by multiples of i omega) to
        continue it with them, so that the predictor survives a fallback; None when they do not match it.

        Each exponent is assigned to the predicted one nearest modulo i omega (optimal assignment);
        the history of that root is moved to the dense copy.  The trivial one keeps its place.
        """
        if self._lam is None or self._s is None or len(self._lam) != len(lam) or self._itriv is None:
            return None
        pred = self._predict()
        pred = self._lam if pred is None else pred
        diff = pred[:, None] - lam[None, :]
        k = np.round(diff.imag / omega)
        wrapped = diff - 1j * omega * k
        cost = np.abs(wrapped)
        rows = np.arange(len(lam))
        cols = min_cost_assignment(cost)
        if np.max(cost[rows, cols]) > self.max_move * omega:
            return None
        out = np.empty_like(lam)
        out[rows] = lam[cols]
        shift = 1j * omega * k[rows, cols]  # history copy = dense copy + shift
        shift_full = np.zeros(len(lam), dtype=complex)
        shift_full[rows] = shift
        self._hist = [(h[0], h[1] - shift_full) for h in self._hist]
        self._lam = self._lam - shift_full
        return out, cols

    def _interpolate(self, s):
        """The start of a transient point at arclength ``s`` inside the tracked history (a refinement's trial point
        or refined special point, between the last branch points): the Lagrange polynomial through the last (up to 4)
        tracked points, evaluated inside them, or None (then the track starts from the last point's exponents, as
        it did before).  Measured on TR9 at H = 8: 18.6 p'/p evaluations a transient point on the whirl branch (17 of
        them) and 18.7 on beta_0 (9), against 33.4 and 25.4 from the last point's exponents; a regular point takes
        19.7."""
        hist = self._hist
        if s is None or len(hist) < 2 or any(h[0] is None for h in hist):
            return None
        pred = lagrange_interpolate([h[0] for h in hist], [h[1] for h in hist], s)
        if pred is not None:
            structure_changed(hist, pred)
        return pred

    def _predict(self):
        """Lagrange extrapolation in arclength from the last (up to 4) tracked points (cubic: measured
        7.0 root evaluations per point on the rig against 9.2 with 3 points)."""
        hist = self._hist
        if self._s is None or len(hist) < 2 or any(h[0] is None for h in hist):
            if self._lam_prev is not None and self._s is None:
                return 2 * self._lam - self._lam_prev
            return None
        pred = lagrange_extrapolate([h[0] for h in hist], [h[1] for h in hist], self._s)
        if pred is not None:
            structure_changed(hist, pred)
        return pred

    @staticmethod
    def _conjugate_structure(lam, active, scale):
        """Split the active roots into real ones, pair leaders (Im > 0) with their mirror, and others.

        ``lam`` is a list of complex, symmetrised in place.  Returns ``(evaluate, real, mirror)``:
        the indices at which p'/p is evaluated, the set of real roots, and pairs
        ``(leader, follower)``.
        """
        small, close = 1e-8 * scale, 1e-6 * scale
        real = set()
        upper, lower = [], []
        for i in active:
            im = lam[i].imag
            if abs(im) < small:
                real.add(i)
                lam[i] = complex(lam[i].real, 0.0)
            elif im > 0:
                upper.append(i)
            else:
                lower.append(i)
        mirror = []
        if len(upper) > VECTOR_N:  # nearest free lower root of each upper one's mirror, on arrays
            low = np.array(lower)
            free = np.ones(low.size, dtype=bool)
            lz = np.array([lam[q] for q in lower])
            for i in upper:
                if not free.any():
                    break
                dist = np.where(free, np.abs(lz - lam[i].conjugate()), np.inf)
                k = int(np.argmin(dist))
                if dist[k] < close:
                    j = int(low[k])
                    lam[j] = lam[i].conjugate()
                    mirror.append((i, j))
                    free[k] = False
        else:
            for i in upper:
                if not lower:
                    break
                c = lam[i].conjugate()
                j = min(lower, key=lambda q: abs(lam[q] - c))
                if abs(lam[j] - c) < close:
                    lam[j] = c
                    mirror.append((i, j))
                    lower.remove(j)
        followers = {j for _, j in mirror}
        evaluate = [i for i in active if i not in followers]
        return evaluate, real, mirror

    @staticmethod
    def _split_pairs(lam, before, mirror, real, evaluate, done, last, last1, last2, near):
        """Turn each conjugate pair whose leader has just stepped across the real axis into two real roots.

        Where a complex pair of exponents meets on the real axis and splits into two real ones (seen on TR9 at
        H = 5, exponents near -9 1/s, multipliers near 0.1), the symmetric iteration cannot follow: the pair's
        members are each other's mirror images, so they can only wander about the double root (the "stalled"
        tracks, 18 % of the points of 16 identification runs).  A leader whose step takes it across the axis
        (``Im <= 0``) from within ``near`` of it (0.1 omega), moving more across than along it, marks that place
        (a wild step from further away does not: it would put real roots where there are none): the pair is
        replaced by the two real roots ``Re z +- |Im z_before|``
        (the distance to the axis before the step as their half separation), each then iterated on the real
        axis like any real root, and their step history restarted (the stall rule does not fire on them for
        two iterations).  If no two real roots are there the pair does not converge and the track fails as
        before (the asymmetric iteration, then the dense method, decide).  Modifies its arguments in place;
        returns the number of pairs split."""
        split = [(i, j) for i, j in mirror if i in before and lam[i].imag <= 0.0
                 and 0.0 < before[i].imag <= near and abs(lam[i].real - before[i].real) <= before[i].imag - lam[i].imag]
        for i, j in split:
            x, h = lam[i].real, abs(before[i].imag)
            lam[i], lam[j] = complex(x + h, 0.0), complex(x - h, 0.0)
            mirror.remove((i, j))
            real.update((i, j))
            if j not in evaluate:
                evaluate.append(j)
            HillTracker._restart((i, j), h, done, last, last1, last2)
        return len(split)

    @staticmethod
    def _merge_reals(lam, before, mirror, real, evaluate, done, last, last1, last2, near, fam=None):
        """Turn two real roots whose steps have just carried them past each other into a conjugate pair.

        The reverse of :meth:`_split_pairs`: where two real exponents meet and leave the real axis as a complex
        pair, their real iterates cannot follow and cross each other instead (from within ``2 near`` of each
        other: 0.2 omega).  The two are replaced by the pair
        ``c +- i h`` (``c`` the midpoint and ``h`` half the distance of the two before the step), the first as
        the leader, the second its mirror.  Two real roots of different harmonic families (``fam``, when the
        iteration runs family by family) are roots of different factors of p: they pass each other.  Modifies its
        arguments in place; returns the number of pairs made."""
        reals = [i for i in evaluate if i in real]
        merged = set()
        pairs = []
        for a in range(len(reals)):
            i = reals[a]
            for b in range(a + 1, len(reals)):
                j = reals[b]
                if i in merged or j in merged or (i not in before and j not in before):
                    continue
                if fam is not None and fam[i] != fam[j]:
                    continue
                bi, bj = before.get(i, lam[i]), before.get(j, lam[j])
                if (bi.real - bj.real) * (lam[i].real - lam[j].real) < 0.0 and abs(bi.real - bj.real) <= 2.0 * near:
                    pairs.append((i, j, bi, bj))
                    merged.update((i, j))
        for i, j, bi, bj in pairs:
            c, h = 0.5 * (bi.real + bj.real), 0.5 * abs(bi.real - bj.real)
            lam[i], lam[j] = complex(c, h), complex(c, -h)
            real.difference_update((i, j))
            mirror.append((i, j))
            evaluate.remove(j)
            HillTracker._restart((i, j), h, done, last, last1, last2)
        return len(pairs)

    @staticmethod
    def _restart(roots, h, done, last, last1, last2):
        """A repaired root's iteration starts afresh: not converged, its last step ``h`` (its uncertainty), and no
        step history for the stall rule (which then cannot fire on it for two iterations).  ``last1, last2`` are
        the current iteration's history lists, changed in place (the stall rule rotates them at the next one)."""
        for i in roots:
            done[i] = False
            last[i] = h
            last1[i] = last2[i] = math.inf

    @staticmethod
    def _deep(lam, done, last, omega, deep_mu: float = DEEP_MU) -> bool:
        """Whether every exponent not yet converged is certainly deep inside the unit circle: its multiplier
        bounded by ``exp((Re lambda + 10 |last step|) T) <= DEEP_MU`` (ten times the Newton-type step as
        the error bound of a slowly converging root).  Seen on large models: a conjugate pair of strongly
        damped exponents at Im = +-omega / 2 (multipliers near the negative real axis, |mu| ~ 0.12) sits
        next to its own copies and converges only linearly.  Such a root cannot change the verdict or a
        mu_max above DEEP_MU; its multiplier is reported as it stands, and the point is counted."""
        if not deep_mu > 0.0:
            return False
        T = 2 * math.pi / omega
        for i, d in enumerate(done):
            if not d and not ((lam[i].real + 10.0 * last[i]) * T <= math.log(deep_mu)):
                return False
        return True

    @staticmethod
    def _converged_arrays(idx, lam, last, done, half, tol_abs, T):
        """The convergence test of :meth:`_track` for many roots at once (marks ``done`` in place)."""
        Z = np.array(lam)
        L = np.array(last)
        ii = np.array(idx)
        D = np.abs(Z[ii][:, None] - Z[None, :])
        D[np.arange(len(ii)), ii] = np.inf
        d = np.minimum(half, D.min(axis=1))
        cross = (L[None, :] / (D * D)).sum(axis=1)
        a_st = L[ii]
        tol = tol_abs * np.exp(np.clip(-Z[ii].real * T, 0.0, math.log(DEEP_TOL)))  # deep_factor
        ok = (a_st < tol) | (a_st * a_st * (1.0 / d + cross) < 0.1 * tol)
        for i in ii[ok].tolist():
            done[i] = True

    def _track(self, a, omega, V, symmetric: bool = True, predict: bool = True, at_fold: bool = False, interpolated=None):
        # the same track, compiled (flutterlab.stability._hill_track.track), where its blocks are small: always, or at
        # the symmetric orbits (the setup says which; it is cached, and the track asks for the same pieces)
        if self._compiled:
            if not self._compiled_full:
                self._setup(a, omega, V)
            if self._compiled_full or self._families is not None:
                return _compiled_track(self, a, omega, V, symmetric, predict, at_fold, interpolated)
        TG, base, Cm, Bm, liou = self._setup(a, omega, V)
        start = self._lam
        pred = self._predict() if predict else interpolated  # a transient point's start (_interpolate), or None
        if pred is not None:  # root by root: an extrapolation that moves a root far is not trusted
            lam = [complex(q if abs(q - z) < 0.1 * omega else z) for q, z in zip(pred, start)]
        else:
            lam = [complex(z) for z in start]
        n = len(lam)
        fixed = self._itriv if self.exact_trivial else None
        active = [i for i in range(n) if i != fixed]
        if fixed is not None:
            lam[fixed] = complex(start[fixed])
        # the harmonic family of each root (FAMILY_ITERATION), carried through the shifts below even where this orbit's
        # families are coupled
        fam = None if self._fam is None else [int(f) for f in self._fam]
        # keep every exponent in the central strip |Im| <= omega / 2: a root that drifts out of it is
        # moved to the copy of its class nearest the real axis (the best converged one, the copy the
        # dense "imag" rule reports), far from the truncation's spurious roots at large |Im|
        shift = np.zeros(n, dtype=complex)
        shifted = False
        for i in active:
            k = round(lam[i].imag / omega)
            if k != 0:
                shift[i] = 1j * k * omega
                lam[i] -= shift[i]
                shifted = True
                if fam is not None:
                    fam[i] ^= k & 1  # a copy i k omega away lies on the other family when k is odd
        if shifted:
            start = start - shift
        scale = max(omega, 1.0)
        if symmetric:
            evaluate, real, mirror = self._conjugate_structure(lam, active, scale)
            if fam is not None and any(fam[i] != fam[j] for i, j in mirror):
                fam = None  # a conjugate pair lies on one family: these labels are wrong, forget them
        else:
            # every root on its own, nudged by 1e-4 omega in distinct directions: the conjugate
            # iteration keeps a symmetric start symmetric, so two real roots that have met could not
            # leave the real axis, nor a complex pair that meets on it split into two real roots
            evaluate, real, mirror = list(active), set(), []
            for q, i in enumerate(active):
                lam[i] += 1e-4 * scale * complex(np.exp(1j * (0.7 + 2.1 * q)))
        # large models: exponents deep inside the unit circle may stay approximate (see _deep)
        loose = self.hill_rows > self.approximate_above
        stall = symmetric and not loose
        split_pairs = symmetric and self.split_pairs
        tol_abs = self.tol * scale
        T_period = 2 * math.pi / omega
        fold_near = FOLD_NEAR * omega if at_fold and fixed is not None else 0.0
        fold_rescued = False
        done = [i == fixed for i in range(n)]
        last = [0.0] * n  # size of each root's last step
        last1 = last2 = [0.0] * n  # with stall: the step sizes one and two iterations before
        # a conjugate pair whose leader steps across the real axis turns into two real roots (see _split_pairs)
        copies = self._copies * omega
        half = 0.5 * omega
        by_family = FAMILY_ITERATION and fam is not None and self._families is not None
        if by_family:
            F = np.array(fam)
            # the family of each copy Z_j + i k omega: a root of p_f only where it is the iterated root's f
            copy_fam = (F[None, :] + np.arange(-self.n_copies, self.n_copies + 1)[:, None]) & 1  # (copies, n)
        self.iterations = 0
        with np.errstate(divide="raise", invalid="raise", over="raise"):
            # the asymmetric retry starts off the branch of roots it had: more iterations
            for _ in range(self.max_iter if symmetric else ASYM_ITER * self.max_iter):
                self.iterations += 1
                idx = [i for i in evaluate if not done[i]]
                self.n_logderiv += len(idx)
                gs = self._logderiv(np.array([lam[i] for i in idx]), omega, TG, base, Cm, Bm,
                                    F[idx] if by_family else None)
                # separation from the other tracked roots and from the copies +-i k omega (|k| <= n_copies) of all of
                # them: copies are roots of p too, and without them an iterate can slide onto the
                # copy of another class.  The fixed points stay the exact roots of p (a step is
                # zero only where p'/p is infinite), the copies only shape the convergence.
                Z = np.array(lam)
                Zc = Z[None, :] + copies[:, None]  # (2 n_copies + 1, n)
                Si = Z[idx]
                diff = Si[:, None, None] - Zc[None, :, :]  # (r, 3, n)
                diff[np.arange(len(idx)), len(copies) // 2, idx] = np.inf  # not the root itself
                if by_family:  # iterating on p_f: only the roots of p_f separate
                    diff[copy_fam[None, :, :] != F[idx][:, None, None]] = np.inf
                sep = (1.0 / diff).sum(axis=(1, 2))
                st_arr = 1.0 / (gs - sep)
                steps = {}
                for i, st in zip(idx, st_arr.tolist()):
                    steps[i] = complex(st.real, 0.0) if i in real else st
                for i, j in mirror:
                    if i in steps:
                        steps[j] = steps[i].conjugate()
                if stall:
                    last2, last1 = last1, last[:]
                for i, st in steps.items():
                    last[i] = abs(st)
                # converged: a step below tol, or one whose remaining error is estimated below it.
                # Only the tracked roots are iterated together (the others are exact in p'/p), so
                # the convergence is Newton's, quadratic: e_i' ~ e_i^2 / d_i + e_i^2 sum_j e_j / d_ij^2,
                # d_i the distance to the nearest other root (copies of a root sit i omega away:
                # capped at omega / 2).  The fixed trivial root counts: it is exact only to the
                # orbit's Newton tolerance, and near the Hopf point and at folds the critical root
                # is close enough to it for that to matter (measured on TR9: trivial exponent
                # 9e-9 1/s, critical 3e-5 1/s)
                if n > VECTOR_N:  # the same test on arrays (large models: n^2 Python steps otherwise)
                    self._converged_arrays(idx, lam, last, done, half, tol_abs, T_period)
                else:
                    for i in idx:
                        a_st = last[i]
                        li = lam[i]
                        tol_i = tol_abs * deep_factor(li.real, T_period)
                        if a_st < tol_i:
                            done[i] = True
                            continue
                        d_i, cross = half, 0.0
                        for j in range(n):
                            if j != i:
                                dz = abs(li - lam[j])
                                d_i = min(d_i, dz)
                                cross += last[j] / (dz * dz)
                        if a_st * a_st * (1.0 / d_i + cross) < 0.1 * tol_i:
                            done[i] = True
                rescued = False
                if stall and self.iterations >= STALL_AFTER and any(
                        not done[i] and last[i] > STALL_RATIO * last2[i] for i in idx):
                    if self._deep(lam, done, last, omega, RESCUE_MU):
                        self.n_rescued += 1  # only exponents that cannot matter stalled: accept them as approximate
                        rescued = True
                    elif fold_near > 0 and all(done[i] or abs(lam[i] - lam[fixed]) <= fold_near for i in range(n)):
                        self.n_fold_rescued += 1  # a refined fold's critical exponent at the double root
                        fold_rescued = rescued = True
                    elif STALL_GIVES_UP:
                        return self._fail("stalled")
                    # otherwise iterate on (STALL_GIVES_UP): the root may still converge, and max_iter bounds it
                before = {i: lam[i] for i in steps} if split_pairs else None
                for i, st in steps.items():
                    lam[i] = lam[i] - st
                for i, j in mirror:
                    lam[j] = lam[i].conjugate()
                    done[j] = done[i]
                if rescued:  # the steps applied (the converged roots' last corrections), no repairs: done
                    break
                if split_pairs:
                    self.n_split += self._split_pairs(lam, before, mirror, real, evaluate, done, last, last1, last2,
                                                      0.1 * omega)
                    if self.merge_reals:
                        self.n_merged += self._merge_reals(lam, before, mirror, real, evaluate, done, last, last1,
                                                           last2, 0.1 * omega, fam if by_family else None)
                if all(done):
                    break
                if loose and self.iterations >= 3 and self._deep(lam, done, last, omega):
                    break  # what is left cannot change the verdict (see _deep): accept it as approximate
            else:
                if not self._deep(lam, done, last, omega, DEEP_MU if loose else RESCUE_MU):
                    return self._fail("unconverged")
                if not loose:
                    self.n_rescued += 1
        loose_idx = {i for i, d in enumerate(done) if not d}  # the deep exponents left approximate
        approximate = 0 if fold_rescued else len(loose_idx)  # (a fold's critical exponent is not a deep one)
        loose_err = sum(10.0 * last[i] for i in loose_idx)  # their error bound (see _deep), 1/s
        # sanity (plain Python: these lists are short): finite, none jumped to a shifted copy,
        # Liouville's sum kept, roots distinct, one exponent per class modulo i omega (a conjugate
        # pair whose members sit at +-i omega / 2 and meet is one multiplier counted twice)
        self._shift = shift if shifted else None
        start_l = start.tolist()
        lim = self.max_move * omega
        s_re = abs_re = 0.0
        for z, z0 in zip(lam, start_l):
            if not (math.isfinite(z.real) and math.isfinite(z.imag)) or abs(z - z0) > lim:
                return self._fail("moved")
            s_re += z.real
            abs_re += abs(z.real)
        loose_err += edge_allowance(lam, omega)  # the strip edge's split copies (EDGE_REACH)
        if (not self.liouville_suspended
                and abs(s_re - (liou + self._liou_offset)) > self.liouville_tol * (abs_re + scale) + loose_err + self._liou_err):
            if predict:  # kept for the dense fallback to judge (a false alarm when it finds the same exponents)
                self._liou_rejected = np.array(lam)
            return self._fail("liouville")
        self._liou_next = s_re - liou
        self._liou_err_next = loose_err
        # at a refined fold (a transient point) the critical exponent meets the trivial one
        flags = self._class_pairs(lam, omega, skip=fixed if not predict else None)
        if flags is None:
            return self._fail("merged")
        if loose_idx:  # an approximate deep exponent may sit within the class tolerance of another's copy
            flags = frozenset(q for q in flags if q[0] not in loose_idx and q[1] not in loose_idx)
        if loose:  # large models: two deep pairs can be near copies of each other by chance (seen at 200 DoFs:
            # two pairs at Re = -11.178 and -11.180 1/s, Im = +-omega/2, |mu| = 0.003); only a pair with a member
            # outside DEEP_MU could change the verdict
            deep = math.log(DEEP_MU) / (2 * math.pi / omega)
            flags = frozenset(q for q in flags if max(lam[q[0]].real, lam[q[1]].real) > deep)
        if self._flags is None or self._shift is not None:
            self._flags = self._class_pairs(start_l, omega, distinct=False)
        if flags - self._flags:
            return self._fail("class")
        self._flags_next = flags
        self._approximate_next = approximate
        self._fam_next = None if fam is None else np.array(fam, dtype=np.int8)
        return np.array(lam)

    @staticmethod
    def _same_exponents(a, b, omega, rel: float = 1e-6) -> bool:
        """Whether the exponents ``a`` and ``b`` (1/s) are the same set modulo ``i omega``, to ``rel * max(omega, 1)``."""
        a, b = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
        if a.shape != b.shape:
            return False
        d = a[:, None] - b[None, :]
        d = np.abs(d - 1j * omega * np.round(d.imag / omega))
        tol = rel * max(omega, 1.0)
        return bool(np.all(d.min(axis=1) < tol) and np.all(d.min(axis=0) < tol))

    def _fail(self, reason: str):
        """Count a rejected tracking step by its reason (:attr:`failures`) and return None."""
        self.failures[reason] = self.failures.get(reason, 0) + 1
        self._last_failure = reason
        return None

    @staticmethod
    def _class_pairs(lam, omega, distinct: bool = True, skip=None):
        """The pairs ``(i, j)`` of exponents (a list of complex) in one class modulo i omega.

        None when two exponents coincide (``distinct``; pairs with ``skip`` may).  The dense Hill
        selection may report two exponents of one class at low H (a pair near +-i omega / 2 that
        the truncation has split): only a pair that was not flagged at the previous point means a
        root jumped to a copy.  A conjugate pair near +-i omega / 2 (a complex pair of multipliers
        next to the negative real axis) is two multipliers as long as it has not met.
        """
        n = len(lam)
        tiny = 1e-7 * max(omega, 1.0) / omega
        conj_tol = 1e-9 * max(omega, 1.0)
        if n > VECTOR_N:
            return HillTracker._class_pairs_arrays(lam, omega, distinct, skip, tiny, conj_tol)
        out = set()
        for i in range(n):
            li = lam[i]
            for j in range(i + 1, n):
                d = (li - lam[j]) / omega
                if distinct and abs(d) < tiny and skip not in (i, j):
                    return None
                if abs(d.imag) > 0.5:  # only then can the difference be a multiple of i omega
                    k = round(d.imag)
                    if (abs(d.real) < CLASS_TOL_RE and abs(d.imag - k) < CLASS_TOL_IM
                            and abs(li - lam[j].conjugate()) >= conj_tol):
                        out.add((i, j))
        return frozenset(out)

    @staticmethod
    def _class_pairs_arrays(lam, omega, distinct, skip, tiny, conj_tol):
        """:meth:`_class_pairs` on arrays (large models)."""
        Z = np.asarray(lam, dtype=complex)
        n = Z.size
        iu, ju = np.triu_indices(n, 1)
        d = (Z[iu] - Z[ju]) / omega
        if distinct:
            close = np.abs(d) < tiny
            if skip is not None:
                close &= (iu != skip) & (ju != skip)
            if close.any():
                return None
        k = np.round(d.imag)
        same = ((np.abs(d.imag) > 0.5) & (np.abs(d.real) < CLASS_TOL_RE) & (np.abs(d.imag - k) < CLASS_TOL_IM)
                & (np.abs(Z[iu] - np.conj(Z[ju])) >= conj_tol))
        return frozenset(zip(iu[same].tolist(), ju[same].tolist()))


if _compiled_configure is not None:  # the compiled track reads this module's constants (at every track)
    _compiled_configure(sys.modules[__name__])
