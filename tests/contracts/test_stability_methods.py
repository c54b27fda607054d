"""The stability-method contract: every registered method and a user-written one pass it.

Points: stored LCOs of the rig (rig-cfg1-lee, H = 8: the stable and the unstable LCO at 14.8,
16.0 and 17.5 m/s, as tests/test_stability.py) and of the quasi-steady aerofoil model file
(assets/example_model.toml, H = 9 as bench/bench_continuation.py: stable LCOs at 35, 45 and
55 m/s), continued once without stability.  Truth: the multipliers of the time-domain
monodromy matrix of the orbit converged by shooting (:func:`flutterlab.stability.time_stability`).

Clauses, for every method:

* its multipliers match the truth within ``TOL[method][model]`` and give the same verdict;
* exactly one multiplier is the trivial one, within ``TRIVIAL_TOL[method]`` of 1;
* trap 1 (stale Jacobian): the multipliers a continuation stores with the method equal a fresh
  computation from the point's own coefficients, and coefficients one Newton step off (1e-3
  relative) change them by more than 1e-6, so the check can fail (not for the time-domain
  method: shooting re-converges the orbit from any nearby guess, so it has no matrix to go stale);
* trap 2 (cached Jacobian of another point): one method object on one problem gives point a,
  then point b, then point a again: the two results for a are identical, b's differ;
* ``Continuation(..., stability=method)`` (name and instance) gives the same stability changes
  and the same stable/unstable verdicts as the built-in dense Hill method.

Tolerances (measured on these points; the margin is >= 10x except where the truncation sets it):

============  =============  =============  =====================================================
method        rig (H = 8)    QS (H = 9)     trivial multiplier
============  =============  =============  =====================================================
hill          1e-6 (8e-9)    1e-5 (9e-7)    1e-8 (9e-12)
hill-tracked  as hill (at a single point it is the dense method)
koopman       1e-2 (3.8e-3)  2e-2 (8.2e-3)  2e-2 (5.8e-3): Koopman-Hill converges slowly in H
time          1e-9 (6e-15)   1e-9 (6e-15)   1e-9 (5e-12)
user-hill     as hill (it wraps Hill's method)
============  =============  =============  =====================================================
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flutterlab.continuation import Continuation
from flutterlab.errors import ParameterError
from flutterlab.models.modelfile import load_model
from flutterlab.stability import (StabilityMethod, compute_stability, get_stability_method, hill_stability,
                                  point_stability, stability_method_names, time_stability)

ROOT = Path(__file__).resolve().parents[2]
HILL_TOL = {"rig": 1e-6, "qs": 1e-5}
TOL = {"hill": HILL_TOL, "hill-tracked": HILL_TOL, "koopman": {"rig": 1e-2, "qs": 2e-2},
       "time": {"rig": 1e-9, "qs": 1e-9}, "user-hill": HILL_TOL}
TRIVIAL_TOL = {"hill": 1e-8, "hill-tracked": 1e-8, "koopman": 2e-2, "time": 1e-9, "user-hill": 1e-8}
#: a stored multiplier against a fresh one from the same coefficients: rounding, or for the tracked
#: Hill method another copy lambda + i k omega of an exponent (1e-6 at H = 8, tests/test_stability.py)
STORED_TOL = 1e-5


class UserHill(StabilityMethod):
    """A user-written method: Hill's method on the AFT Jacobian rebuilt from the point's coefficients."""

    name = "user-hill"

    def floquet(self, problem, a, omega, V, dF=None, states=None):
        a = problem.split(a)
        return hill_stability(problem, problem.aft(a)[1] if dF is None else dF, omega, V)


METHODS = [n for n in stability_method_names() if n != "none"] + [UserHill()]
IDS = [m if isinstance(m, str) else m.name for m in METHODS]


def _name(method):
    return method if isinstance(method, str) else method.name


def _match_error(mu, ref):
    """Largest distance from a reference multiplier to the nearest computed one (|mu| > 1e-6)."""
    return max(np.min(np.abs(mu - r)) for r in ref if abs(r) > 1e-6)


@pytest.fixture(scope="module")
def stored(rig):
    """Per model: the continuation (no stability), its stored points and their time-domain truth."""
    out = {}
    qs = load_model(ROOT / "assets" / "example_model.toml")
    for key, system, H, v_max, speeds in (("rig", rig, 8, 18.0, (14.8, 16.0, 17.5)),
                                          ("qs", qs, 9, 60.0, (35.0, 45.0, 55.0))):
        cont = Continuation(system, H, "none", v_max=v_max)
        cont.run()
        pts = [p for V in speeds for p in cont.points_at_speed(V)]
        refs = [time_stability(system, p.V, p.initial_state(), p.period) for p in pts]
        out[key] = (cont, pts, refs)
    return out


@pytest.fixture(scope="module", params=METHODS, ids=IDS)
def method(request):
    return request.param


@pytest.fixture(scope="module")
def branch_run(rig, method):
    """The rig continued at H = 8 with the method (as in tests/test_stability.py)."""
    cont = Continuation(rig, 8, method, v_max=18.0, max_step=0.1)
    cont.run()
    return cont


@pytest.fixture(scope="module")
def dense_hill_branch(rig):
    cont = Continuation(rig, 8, "hill", hill_tracking=False, v_max=18.0, max_step=0.1)
    cont.run()
    return cont


def test_every_registered_method_has_tolerances():
    for name in stability_method_names():
        assert name == "none" or name in TOL, f"add the contract tolerances of the stability method {name!r}"
    assert set(stability_method_names()) >= {"hill", "hill-tracked", "koopman", "time", "none"}


@pytest.mark.parametrize("model", ["rig", "qs"])
def test_multipliers_against_time_domain_monodromy(stored, method, model):
    cont, pts, refs = stored[model]
    m = get_stability_method(method)
    assert len(pts) == (6 if model == "rig" else 3)
    for pt, ref in zip(pts, refs):
        fl = m.floquet(cont.problem, pt.coefficients, pt.omega, pt.V, states=pt.states)
        assert fl.multipliers.shape == ref.multipliers.shape
        assert _match_error(fl.multipliers, ref.multipliers) < TOL[_name(method)][model]
        assert fl.stable == ref.stable


@pytest.mark.parametrize("model", ["rig", "qs"])
def test_one_trivial_multiplier(stored, method, model):
    cont, pts, _ = stored[model]
    tol = TRIVIAL_TOL[_name(method)]
    for pt in pts:
        fl = compute_stability(method, cont.problem, pt.coefficients, pt.omega, pt.V, states=pt.states)
        assert fl.trivial_error < tol
        assert np.sum(np.abs(fl.multipliers - 1.0) < tol) == 1  # regular points: +1 is simple
        assert abs(fl.multipliers[fl.trivial_index] - 1.0) == np.min(np.abs(fl.multipliers - 1.0))


def test_trap_stale_jacobian(branch_run, method):
    """Stored multipliers are those of the converged point, not of one Newton iterate before it."""
    cont = branch_run
    m = get_stability_method(method)
    p = cont.problem
    pts = [pt for pt in cont.branch.points[3:] if pt.kind == "regular"][::4]
    assert len(pts) >= 3
    for pt in pts:
        fresh = m.floquet(p, pt.coefficients, pt.omega, pt.V)
        assert _match_error(pt.floquet.multipliers, fresh.multipliers) < STORED_TOL
        if _name(method) == "time":
            continue  # shooting re-converges the orbit: a nearby guess gives the same multipliers
        stale = m.floquet(p, pt.coefficients * (1 + 1e-3), pt.omega, pt.V)
        assert np.max(np.abs(np.sort_complex(stale.multipliers) - np.sort_complex(fresh.multipliers))) > 1e-6


def test_trap_cached_jacobian_of_another_point(stored, method, rig):
    cont, pts, _ = stored["rig"]
    m = get_stability_method(method)
    a, b = pts[0], pts[-1]
    fa1 = m.floquet(cont.problem, a.coefficients, a.omega, a.V, states=a.states)
    fb = m.floquet(cont.problem, b.coefficients, b.omega, b.V, states=b.states)
    fa2 = m.floquet(cont.problem, a.coefficients, a.omega, a.V, states=a.states)
    assert np.array_equal(fa1.multipliers, fa2.multipliers)
    assert fa1.mu_max != pytest.approx(fb.mu_max, rel=1e-3)
    # and through point_stability (a new problem per call), against the same point's own result
    fa3 = point_stability(rig, a, 8, m)
    assert _match_error(fa3.multipliers, fa1.multipliers) < 1e-9


def test_continuation_verdicts_match_the_builtin(branch_run, dense_hill_branch, method):
    br, ref = branch_run.branch, dense_hill_branch.branch
    assert br.stability == _name(method)
    assert len(br.points) == len(ref.points)
    assert [c["kind"] for c in br.stability_changes] == [c["kind"] for c in ref.stability_changes] == ["fold"]
    for c, r in zip(br.stability_changes, ref.stability_changes):
        assert c["V"] == pytest.approx(r["V"], rel=1e-6)
    seen = set()
    for p, q in zip(br.points, ref.points):
        assert p.V == pytest.approx(q.V, rel=1e-12)
        if abs(q.floquet.mu_max - 1.0) > 1e-3:  # away from the marginal points (Hopf start, fold)
            assert p.stable == q.stable
            seen.add(q.stable)
    assert seen == {True, False}


def test_user_method_runs_from_continuation_by_instance(rig, dense_hill_branch):
    br = Continuation(rig, 8, stability=UserHill(), v_max=18.0, max_step=0.1).run()
    assert br.stability == "user-hill"
    assert all(p.floquet is not None and p.floquet.method == "hill" for p in br.points)
    assert [p.stable for p in br.points] == [q.stable for q in dense_hill_branch.branch.points]


def test_none_computes_nothing(stored, rig):
    cont, pts, _ = stored["rig"]
    assert all(p.floquet is None for p in cont.branch.points)
    assert compute_stability("none", cont.problem, pts[0].coefficients, pts[0].omega, pts[0].V) is None
    assert get_stability_method("none").floquet(cont.problem, pts[0].coefficients, pts[0].omega, pts[0].V) is None


def test_registry_resolution_and_errors(rig):
    from flutterlab.stability import DenseHill, TrackedHill, register_stability_method

    assert isinstance(get_stability_method("hill"), DenseHill)
    assert get_stability_method("hill", sorting="hybrid").sorting == "hybrid"
    assert isinstance(get_stability_method(TrackedHill), TrackedHill)
    user = UserHill()
    assert get_stability_method(user) is user
    with pytest.raises(ParameterError, match="stability must be one of"):
        get_stability_method("floquet")
    with pytest.raises(ParameterError, match="StabilityMethod"):
        get_stability_method(42)
    with pytest.raises(ParameterError, match="already registered"):
        register_stability_method("hill", DenseHill)
    with pytest.raises(ParameterError, match="stability"):
        Continuation(rig, 5, stability="floquet")
    with pytest.raises(ParameterError, match="stability"):
        Continuation(rig, 5, stability=object())


@pytest.mark.parametrize("name", ["hill", "koopman"])
def test_a_name_and_its_instance_give_identical_branches(rig, name):
    """``stability="hill"`` along a branch is the tracked Hill method; ``"koopman"`` is :class:`Koopman`."""
    from flutterlab.stability import Koopman, TrackedHill

    inst = {"hill": TrackedHill(), "koopman": Koopman()}[name]
    a = Continuation(rig, 6, name, v_max=18.0, max_step=0.1).run()
    b = Continuation(rig, 6, inst, v_max=18.0, max_step=0.1).run()
    assert len(a.points) == len(b.points)
    for p, q in zip(a.points, b.points):
        assert np.array_equal(p.floquet.multipliers, q.floquet.multipliers)


def test_a_registered_user_method_runs_by_name(rig, monkeypatch):
    from flutterlab.stability import methods, register_stability_method

    monkeypatch.setattr(methods, "_REGISTRY", methods._REGISTRY.copy())  # leave the registry as it was
    register_stability_method("user-hill", UserHill)
    assert "user-hill" in stability_method_names()
    br = Continuation(rig, 6, "user-hill", v_max=18.0, max_step=0.1, max_points=8).run()
    assert br.stability == "user-hill" and all(p.floquet is not None for p in br.points)
