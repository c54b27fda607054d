"""Results unchanged (issue #11): small seeded identifications against records made before the redesign.

``tests/data/identify_reference.json`` was written by ``bench/make_identify_reference.py`` with the
code before ``identify/scheme.py`` was split into settings, records, box, schedules and features.
The same seeds must give the same iteration tables, posteriors, bands and summaries: floats are
compared to 1e-12 relative (the same arithmetic in the same order gives the same bits on one
machine; the margin only absorbs a BLAS that sums in another order), everything else exactly.

Re-recorded once, for issue #13, which changed two numerical details on purpose (the flutter speed is
refined to rounding by an Illinois root instead of to 1e-8 m/s by Brent's method; the small LAPACK calls
go through numpy), and the order of mirrored modes of equal mass (largest mean first, so that rounding
cannot swap them).  The largest relative changes against the earlier record were: sdb 5.5e-9, idb 5.1e-9,
pidb 8.5e-9, idb_two_modes none, arclength 4.6e-9, tr9_auto 7.0e-8, all in the stability probabilities
of the bands (fractions of surrogate samples); pidb_mirror's two modes of mass 0.5 changed places.

tr9_auto re-recorded a second time (issue #13): the Hill tracker suspends its Liouville test on a branch
where the dense method has twice confirmed exponents the test rejected, so more TR9 points at H = 5 keep
their tracked exponents (equal to the dense ones to ~1e-11) instead of the dense ones.  Largest relative
change 8.4e-12 (337 floats, all in the stability probabilities of the bands); nothing else changed.

tr9_auto re-recorded a third time (issue #13): TR9's Q(V) and dQ/dV come from one product of 18 moments of
U = sqrt(r^2 + lambda^2) with a fixed basis (models/tiltrotor.py, _Evaluator._Q_dQ) instead of two n x n products
per matrix: equal to rounding (tests/test_tiltrotor_model.py, 1e-12), and the identification amplifies that.
320 of 440 floats changed: posterior, evidence and surrogate figures by at most 1.2e-10 relative, the ellipse
bands by 3.5e-9, the bands' stability probabilities (normal tails down to 1e-39) by up to 2.3e-6.

Then sdb, idb, pidb, pidb_mirror and tr9_auto re-recorded (issue #13): the Hill tracker gives a symmetric track up
when a root stops converging (STALL_AFTER) and goes to the dense method at once after a Liouville rejection, so a
few points get the dense exponents instead of tracked ones (equal to ~1e-10).  Largest relative changes outside
the bands' stability probabilities: sdb 1.6e-12, idb 1.6e-11, pidb 1.6e-11, pidb_mirror 8.7e-10 (leaving out its
full-posterior mean and sample sums, which are 1e-13 and 1e-8 by the mirror symmetry: rounding noise), tr9_auto
none; in the stability probabilities at most 9.9e-11.

All re-recorded once more (issue #13): the Hill tracker splits a conjugate pair that meets on the real axis into two
real roots and merges two real roots that cross into a pair, accepts a track whose only unconverged exponents are
deep (|mu| <= 0.3), and on Hill matrices of at most 256 rows goes from a failed symmetric track straight to the
dense method; so a few points get other (equal to ~1e-10) exponents.  Largest relative changes outside the bands'
stability probabilities: sdb 1.8e-12, idb 1.6e-11, pidb 1.4e-11, idb_two_modes none, pidb_mirror 9.2e-11 (again
leaving out the mirror-symmetric full-posterior mean and sample sums), arclength 2.2e-13, tr9_auto 3.8e-13; in the
stability probabilities at most 1.7e-10.

All re-recorded (2026-12-24, issue #13) for the compiled kernels (flutterlab.hbm._corrector, flutterlab.stability.
_hill_track): the same equations in loops over small matrices instead of numpy and LAPACK calls, so every float is the
same to rounding, which the identification amplifies.  The record is now the compiled path's (tests/test_compiled.py
checks that the install built it); the pure-Python fallback agrees with it as the last record did.  Largest relative
changes: sdb 5.6e-14, idb 6.1e-13, pidb 4.7e-13, idb_two_modes none, pidb_mirror 1.1e-9 (leaving out the
mirror-symmetric full-posterior means and sample sums, rounding noise about 0), arclength 1.8e-10, tr9_auto 7.2e-10
outside the bands and 3.4e-8 in the ellipse bands; in the bands' stability probabilities (normal tails) at most 4.7e-9,
and 3.4e-6 on tr9_auto.  Nothing but floats changed.  Then tr9_auto once more: TR9's 18 states get LAPACK's eigenpairs
of Q(V) instead of their Newton continuation (EIG_CONTINUE_MAX_STATE): at most 6.5e-14 relative outside the bands'
stability probabilities, 1.7e-11 in them.  Then tr9_auto again: TR9's symmetric orbits get their Hill problems split
into the even and the odd harmonics (flutterlab.stability.hill.harmonic_families; tests/test_symmetry.py): 296 of 440
floats changed, at most 1.5e-14 relative outside the bands, 7.1e-14 in the ellipse bands, 5.0e-12 in the bands'
stability probabilities.  Then tr9_auto again: the Hill root tracker iterates each exponent on its own harmonic
family's factor of the Hill determinant (hill_tracking.FAMILY_ITERATION).  Every training run keeps its points and
verdicts, and mu_max to 1e-10, except one (Kb2, Kb3) = (-26.886, 643.457) at V = 238.365 m/s: there the dense fallback
the tracker needed before picked, at the strip's edge |Im| = omega / 2 = 12.317 1/s, the exponents -0.7857 + 12.4975i
and -0.8156 + 12.2743i, which are not a conjugate pair (mu_max 0.8184); the tracker now converges there and reports the
pair -0.8156 +- 12.2743i (0.8122), the case tests/test_tiltrotor_continuation.py shows the time domain to side with.
Through that run's arclength features (mu_max among them) the posterior moved by at most 1.6e-5 relative (its std;
means 7e-8), the evidence by 2e-6, the bands by up to 4e-5 and their normal-tail stability probabilities (1e-39) by 7 %.
Then tr9_auto again: the dense Hill selection keeps both members of a conjugate pair at the strip's edge
(flutterlab.stability.hill.CONJUGATE_TOL, _pair_member; tests/test_stability.py, and the time-domain check in
tests/test_tiltrotor_continuation.py).  Before, it took one member and a less converged copy of the other's class in
place of its conjugate: 16 times in this identification with the whole-matrix tracker, still at some of the dense
fallbacks and checks now.  The posterior moved by at most 1.4e-5 relative (its std; means 3e-7), the log evidence by
1e-6 absolute, the ellipse bands by up to 4.2e-4 (their half-widths), the other bands by 5e-5, the bands' stability
probabilities above 1e-3 by 5.6e-4 and their normal tails (1e-39 to 1e-22) by up to 5 %.  The other six cases are
unchanged.
And tr9_auto once more: orbits whose even harmonics are rounding noise next to a branch point are snapped onto the
symmetric orbit (flutterlab.continuation.solver.SYMMETRIC_SNAP), and a stalled Hill track iterates on instead of giving
up (flutterlab.stability.hill_tracking.STALL_GIVES_UP).  The normal-tail stability probabilities (1e-39 to 1e-22)
moved by up to 3.3e-11 relative, everything else by at most 1e-13 (the log evidence 8e-14).  The stall change also
moves the rig cases at rounding level (their Hill tracks that were given up and solved densely now converge to the same
roots): sdb, idb, pidb and arclength by at most 3.3e-11 relative (the bands' stability probabilities; posteriors and
evidence 6e-13); pidb_mirror's full posterior, whose mirrored samples cancel, by 7e-8 absolute in its mean (about 0)
and 3e-5 in the samples' sum, 8e-10 relative in its intervals.  idb_two_modes is unchanged.

All re-recorded (2026-12-25, issue #13) for a change of the pseudo data: ``pseudo_data`` no longer takes the stability
label of a refined fold or stability change (it sits on the unit circle, so rounding picks its verdict: on the rig at
H = 5 the fold's mu_max went from 1 + 7.7e-10 to 1 - 3.7e-10 with this stop's AFT Jacobian, which moved the stability
change the data are drawn about and with it every observation by up to 0.35 m/s).  The rig cases' data therefore
changed.  The numerical changes of the stop (the AFT Jacobian from Fourier coefficients, the Hessenberg condensation,
LAPACK in the compiled kernels, the Hill predictor and the dense selection's Liouville check, the multiplier-relative
convergence test) were measured apart from it, with the new pseudo data in both trees (b775131 and this one): sdb, idb
and arclength by at most 8.3e-12 relative outside the bands and 9.8e-12 in them, idb_two_modes unchanged,
pidb_mirror rounding noise in its mirror-symmetric means, pidb's first iteration by 1e-12 but its second by 8e-4
(its SMC kept 3997 samples instead of 3998: one sample at a threshold) and tr9_auto by 3e-5 (posterior weights; its
training history to 2e-13).

pidb_mirror and tr9_auto re-recorded (2026-12-25, issue #13): Liouville's test of the Hill root tracker allows the
exponents at the strip's edge their split copies (hill_tracking.EDGE_REACH), and the dense selection has a third
candidate that keeps an edge pair about to meet on the negative real axis (hill._edge_classes); a few points keep
their tracked exponents instead of the dense ones (alone, this moved tr9_auto by at most 5.2e-13 relative outside the
bands' stability probabilities and 7.5e-10 in them, pidb_mirror by 7.2e-14).  Then the compiled p'/p's diagonal blocks
of A^-1 on split real and imaginary parts (_hill_track.diagonal_blocks_split) and its receptances term by term, and
TR9's Q(V) in the compiled corrector: the same equations in another order, rounding that the identification
amplifies.  Against the record before both: tr9_auto by at most 3.4e-8 relative (the ellipse bands; posterior and
evidence 1e-10) and 3.2e-6 in the bands' normal-tail stability probabilities, pidb_mirror by 2.1e-10 outside its
mirror-symmetric full-posterior means and sample sums (rounding noise about 0); the other five cases are unchanged.

All re-recorded for their summaries only (2026-12-24, before the above): the default ``max_extensions`` is 4 (was 2) and the summaries
carry new warnings (a parameter whose posterior sd is above 70 % of its prior's, the sampler's own warnings such as
importance and tempering evidence that disagree).  No number changed: the comparison with the earlier record differs in
``summary.settings.max_extensions`` and ``summary.warnings`` only (none of these small runs extends its box more than
twice).
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "tests" / "data" / "identify_reference.json"
RTOL = 1e-12


def _maker():
    spec = importlib.util.spec_from_file_location("make_identify_reference", ROOT / "bench" / "make_identify_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _compare(a, b, where="") -> list[str]:
    """Differences between two JSON trees (floats to RTOL relative, 1e-300 absolute)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{where}: keys {sorted(set(a) ^ set(b))}"] if set(a) != set(b) else []
        for k in set(a) & set(b):
            out += _compare(a[k], b[k], f"{where}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _compare(x, y, f"{where}[{i}]")]
    if isinstance(a, float) or isinstance(b, float):
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
            if a == b or (math.isnan(a) and math.isnan(b)) or abs(a - b) <= RTOL * max(abs(a), abs(b)) + 1e-300:
                return []
        return [f"{where}: {a!r} != {b!r}"]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


# (seconds each on the shared machine: sdb 3, idb 7, pidb 7, idb_two_modes 3, pidb_mirror 10, arclength 16,
# tr9_auto 95; tr9_auto was recorded with the code of commit c9f0571, before the split, like the others)
CASES = ["sdb", pytest.param("idb", marks=pytest.mark.slow), pytest.param("pidb", marks=pytest.mark.slow),
         "idb_two_modes", pytest.param("pidb_mirror", marks=pytest.mark.slow),
         pytest.param("arclength", marks=pytest.mark.slow), pytest.param("tr9_auto", marks=pytest.mark.slow)]


@pytest.mark.parametrize("name", CASES)
def test_same_seeds_give_the_reference_identification(name):
    from flutterlab.serialize import jsonable

    ref = json.loads(REF.read_text())[name]
    mod = _maker()
    got = json.loads(json.dumps(jsonable(mod.record(mod.cases()[name]()))))
    diffs = _compare(ref, got, name)
    assert not diffs, "\n".join(diffs[:20])
