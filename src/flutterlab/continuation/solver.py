"""Pseudo-arclength continuation of LCOs from the Hopf point (thesis §3.2.3, App. A).

Unknowns ``z = [a (nonlinear DoFs' real Fourier coefficients), omega, V]`` of the condensed
harmonic-balance residual (:class:`flutterlab.hbm.HBMProblem`).  Two more equations close the
system (thesis Eqs 3.13-3.14):

* the integral phase condition ``int x_n . x_n,ref' dt = 0`` against the previous point,
  i.e. ``sum_k k (c_k s_k^ref - s_k c_k^ref) = 0`` over all nonlinear DoFs;
* the pseudo-arclength condition ``t_prev . S (z - z_prev) = ds`` with the unit tangent
  ``t_prev`` in scaled variables ``S z = [a / a_ref, omega / omega_H, V / V_H]``.

Start.  At the first flutter (Hopf) speed V_H of the linear analysis, the first harmonic is
set to ``eps * phi_n`` (the flutter eigenvector on the nonlinear DoFs, scaled so that its
largest entry is ``eps``), omega = omega_H; Newton on the residual with the amplitude and
phase of that DoF fixed converges to the small LCO.  No random guesses: the same inputs give
the same branch.

Predictor-corrector.  The tangent solves ``[dR/dz; phase row; t_prev^T] t = [0; 0; 1]``, so its
orientation carries through folds in either direction.  The step length adapts to the Newton
iteration count and to the angle between successive tangents; a failed corrector halves it.

Special points.  A fold (turning point in V) is a sign change of the tangent's V component;
a stability change a sign change of ``log mu_max``.  Both are refined on the arclength inside
the step by safeguarded secant steps (:class:`flutterlab._roots.SecantBracket`: the secant
through the two latest trials while it stays in the bracket and halves ``|g|``, else Illinois),
each trial point converged by Newton: a fold until the tangent's V component is below 1e-9, a
stability change until the speed changes by less than ``rel_tol_special * V`` (1e-8 by
default) or the secant puts the latest trial within ``PREDICT_TOL`` of that of the root.

Units: V in m/s, omega in rad/s, coefficients in the DoFs' units (m, rad).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ConvergenceError, NoHopfError, ParameterError, check_finite
from ..hbm.compiled import corrector_for
from ..hbm.fourier import row_harmonics
from ..hbm.residual import Condensation, HBMProblem
from ..linear import linear_analysis
from ..stability import StabilityMethod, resolve_stability
from ..stability.floquet import classify_crossing
from ..stability.hill import SYMMETRY_TOL
from ..stability.methods import HILL_SORTINGS
from .._lagrange import lagrange_extrapolate
from .._roots import SecantBracket
from .branch import Branch, BranchPoint, LazyMeasures
from ..defaults import HARMONICS

__all__ = ["ContinuationOptions", "Continuation", "continue_lco"]


@dataclass
class ContinuationOptions:
    """Settings of a continuation run.

    v_min, v_max
        Speed range in m/s; the run stops when the branch leaves it.  The Hopf point is the
        first flutter onset inside it (``hopf_index``).
    hopf_index
        Which flutter onset in ``[v_min, v_max]`` the branch starts from, in order of speed: 0 the first
        (the default), 1 the second (the TR9 whirl mode above its beta_0 mode), ...  Unused when the
        caller gives the Hopf point itself (``hopf=``).
    max_points
        Point budget (including the start point and refined special points).
    amplitude_max
        Stop when the first-harmonic amplitude of any nonlinear DoF exceeds this (DoF units).
    amplitude_scale
        ``a_ref``: scale of the coefficients in the arclength norm (DoF units).
    start_amplitude
        First-harmonic amplitude of the start point, relative to ``a_ref``.
    step, min_step, max_step
        Initial, smallest and largest arclength step (scaled units).
    max_angle_deg
        Largest angle between successive tangents before a step is rejected and halved.
    newton_tol
        Convergence of the corrector: scaled step norm below this.
    max_newton
        Iterations per corrector before the step is declared failed.
    rel_tol_special
        Relative speed tolerance of fold and stability-change refinement.
    target_newton
        Newton iterations the step-length control aims at.
    locate_folds, locate_stability_changes
        Refine and record folds / stability changes.
    check_stability_changes
        Check every located stability change (not the folds) at a higher harmonic order: the two bracketing
        points are re-converged and their multipliers computed by the dense Hill method there
        (:mod:`flutterlab.continuation.resolution`); the change's record gets ``check`` and the branch's message
        names the changes whose verdicts the higher order does not repeat.  Not for the time-domain method
        (its multipliers are those of the exact orbit).
    check_truncation
        Say in the branch's message when the two highest harmonics of the nonlinear DoFs reach
        ``TRUNCATION_NOTE`` of the first anywhere on the branch (and always at H = 1, the describing-function
        approximation): the truncation may then move folds and amplitudes (rig to 22 m/s: H = 3 reaches 13 %, its
        fold 0.02 m/s off; H = 5 1 %, fold converged to 1e-4 m/s).
    """

    v_min: float | None = None
    v_max: float | None = None
    hopf_index: int = 0
    max_points: int = 400
    amplitude_max: float = math.inf
    amplitude_scale: float = 0.1
    start_amplitude: float = 1e-3
    step: float = 0.01
    min_step: float = 1e-7
    max_step: float = 0.05
    max_angle_deg: float = 15.0
    newton_tol: float = 1e-10
    max_newton: int = 10
    target_newton: int = 3
    rel_tol_special: float = 1e-8
    locate_folds: bool = True
    locate_stability_changes: bool = True
    check_stability_changes: bool = True
    check_truncation: bool = True

    def validate(self):
        """Raise :class:`~flutterlab.errors.ParameterError` naming the first out-of-range option."""
        for name in ("amplitude_scale", "start_amplitude", "step", "min_step", "max_step", "newton_tol",
                     "rel_tol_special", "max_angle_deg"):
            v = check_finite(name, getattr(self, name))
            if v <= 0:
                raise ParameterError(f"option {name!r} must be > 0, got {v:g}")
        if self.min_step > self.max_step:
            raise ParameterError(f"min_step ({self.min_step:g}) must be <= max_step ({self.max_step:g})")
        self.step = min(max(self.step, self.min_step), self.max_step)  # the first step lies within the bounds
        k = self.hopf_index
        if (isinstance(k, bool) or not isinstance(k, (int, float, np.integer, np.floating)) or not math.isfinite(k)
                or int(k) != k or k < 0):
            raise ParameterError(f"hopf_index must be an integer >= 0 (0: the first flutter onset), got {k!r}")
        self.hopf_index = int(self.hopf_index)
        if int(self.max_points) < 2:
            raise ParameterError(f"max_points must be >= 2, got {self.max_points}")
        if not (self.amplitude_max > 0):
            raise ParameterError(f"amplitude_max must be > 0, got {self.amplitude_max}")
        for name in ("v_min", "v_max"):
            v = getattr(self, name)
            if v is not None:
                check_finite(name, v)
        if self.v_min is not None and self.v_max is not None and self.v_min >= self.v_max:
            raise ParameterError(f"need v_min < v_max, got {self.v_min:g} >= {self.v_max:g}")


#: the two highest harmonics of a branch's nonlinear DoFs above this fraction of the first: the branch's message says
#: the truncation may matter (option ``check_truncation``).  Measured on the rig to 22 m/s: H = 3 reaches 13 % (its fold
#: 0.13 % off), H = 4 5.3 %, H = 5 1 % (fold converged to 1e-5 relative), H = 8 below 1e-4
TRUNCATION_NOTE = 0.02

#: a converged orbit whose even harmonics (the mean included) are at most SYMMETRIC_SNAP of its largest coefficient,
#: and more than the Hill split's SYMMETRY_TOL, is replaced by its projection onto the odd harmonics when that
#: projection's residual is no larger (:meth:`Continuation._snap_symmetric`).  With an odd nonlinearity (TR9's gimbal
#: springs, cubic stiffness) the orbits from the Hopf point are symmetric, ``x(t + T/2) = -x(t)``, but next to a
#: symmetry-breaking branch point the corrector's Jacobian is near-singular in the even harmonics and amplifies
#: rounding there: measured on the TR9 whirl branch at H = 8, even content up to 7e-7 of the orbit at the refined
#: branch point 310.234 m/s (and 3e-8 at 305.438), from 1e-15 elsewhere.  That noise couples the even and odd Hill
#: families (the whole 51-row tracker matrix instead of two blocks: 15 tracks there), although the exact orbit does
#: not.  Below SYMMETRIC_SNAP the content is far from what a non-odd force gives an orbit (a quadratic term: 1e-2)
SYMMETRIC_SNAP = 1e-5


#: the refinements of stability changes (:meth:`Continuation._refine`) stop when the secant's estimate of the latest
#: trial's distance from the root, in speed, is below PREDICT_TOL times their speed tolerance (``rel_tol_special |V|``,
#: so 1e-11 relative by default): with a superlinear secant the next trial would only confirm it.  Measured on TR9 at
#: H = 8: the refinements took 19 trials on the whirl branch and 11 on beta_0, against 23 and 13 with Illinois and the
#: speed test alone, and end at |log mu_max| <= 2.5e-12 (Illinois: up to 2.9e-8, i.e. the Neimark-Sacker point at
#: 347.857 m/s 4.8e-9 relative from its root); the recorded branches of tests/test_branch_reference.py keep their
#: refined speeds to 6.4e-12
PREDICT_TOL = 1e-3


def phase_condition_row(a_ref: np.ndarray, harmonics: int, n_extra: int = 0) -> np.ndarray:
    """Row of the integral phase condition (thesis Eq 3.29) against reference coefficients ``a_ref`` (2H+1, m),
    over the coefficients followed by ``n_extra`` zeros (omega, V: unknowns it does not involve); unit length."""
    out = np.zeros(a_ref.size + n_extra)
    row = out[: a_ref.size].reshape(a_ref.shape)
    k = np.arange(1, harmonics + 1)[:, None]
    np.multiply(k, a_ref[2::2], out=row[1::2])
    np.multiply(-k, a_ref[1::2], out=row[2::2])
    nrm = math.sqrt(out @ out)
    if nrm > 0:
        out /= nrm
    return out


def solve_dense(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A x = b`` (LAPACK gesv through numpy: scipy.linalg is not imported on the continuation's path,
    its import alone costs 0.19 s of a 0.35 s command); ConvergenceError when A is singular or not finite."""
    if not math.isfinite(A.sum()):
        raise ConvergenceError("singular Newton matrix: non-finite entries")
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        raise ConvergenceError("singular Newton matrix") from None


@dataclass
class ContinuationState:
    z: np.ndarray  # unknowns [a, omega, V]
    t: np.ndarray  # unit tangent in scaled variables
    s: float
    iters: int
    dF: np.ndarray
    cond: object
    states: np.ndarray | None = None  # full-state coefficients (2H+1, 2N), when the compiled corrector gave them


class Continuation:
    """A continuation run as an iterator of :class:`BranchPoint` (the app streams it).

    ``Continuation(system, harmonics=5, stability="hill", **options)``; iterate over it, or
    call :meth:`run`.  :attr:`branch` holds everything found so far at any moment;
    :meth:`cancel` stops the run after the current point (status ``"cancelled"``).

    Parameters
    ----------
    system : flutterlab.models.System
        The aeroelastic model (from :func:`flutterlab.get_model` or :func:`flutterlab.load_model`).
    harmonics : int, default 5
        Number of harmonics H of the Fourier series of the nonlinear DoFs (thesis Eq. 3.9).
    stability : {"hill", "koopman", "time", "none", "hill-tracked"} or StabilityMethod, default "hill"
        How the Floquet multipliers of every point are computed: Hill's method (thesis §3.2.4),
        the Koopman-lift monodromy, time-domain monodromy (the reference), or not at all; any name
        of :func:`flutterlab.stability.stability_method_names`, or a
        :class:`flutterlab.stability.StabilityMethod` instance (a user's own method; ``hill_tracking``
        and ``hill_sorting`` then do not apply).  The branch records the name, or the object's ``name``.
    n_time : int, optional
        Time samples of the AFT; default ``(p + 1) H + 1`` for polynomial forces of degree p
        (exact), ``16 (2H + 1)`` for freeplay.
    hopf : flutterlab.linear.Crossing, optional
        The flutter onset to start from; default the first onset with increasing V inside
        ``[v_min, v_max]`` (0 to 100 m/s when not given) of :func:`flutterlab.linear.linear_analysis`.
    progress : callable, optional
        Called as ``progress(n, point)`` after every point, with the number of points so far.
    hill_tracking : bool, default True
        With ``stability="hill"``: track the Hill exponents from point to point as roots of the
        Hill determinant (:class:`flutterlab.stability.hill_tracking.HillTracker`), with the dense
        eigensolver as fallback; False solves the dense problem at every point.
    hill_sorting : {"imag", "weight", "hybrid"}, default "imag"
        Selection of one Hill exponent per class: smallest ``|Im|``, largest eigenvector weight on
        the central harmonic, or the hybrid of the two.

    Other Parameters
    ----------------
    v_min, v_max : float, optional
        Speed range in m/s; the run stops when the branch leaves it.
    max_points : int, default 400
        Point budget, including the start point and refined special points (>= 2).
    amplitude_max : float, default inf
        Stop when the first-harmonic amplitude of any nonlinear DoF exceeds this (DoF units).
    amplitude_scale : float, default 0.1
        ``a_ref``, the scale of the Fourier coefficients in the arclength norm (DoF units).
    start_amplitude : float, default 1e-3
        First-harmonic amplitude of the start point, relative to ``amplitude_scale``.
    step : float, default 0.01
        Initial arclength step (scaled units).
    min_step : float, default 1e-7
        Smallest arclength step; a corrector failing at this step ends the run (status ``"failed"``).
    max_step : float, default 0.05
        Largest arclength step.
    max_angle_deg : float, default 15.0
        Largest angle between successive tangents (degrees) before a step is rejected and halved.
    newton_tol : float, default 1e-10
        Corrector convergence: the norm of the next scaled Newton step below this.
    max_newton : int, default 10
        Newton iterations per corrector before the step is declared failed.
    target_newton : int, default 3
        Newton iterations the step-length control aims at: fewer grow the next step (x1.6 or
        x1.2), two or more above it shrink it (x0.6).
    rel_tol_special : float, default 1e-8
        Relative speed tolerance of the fold and stability-change refinement.
    locate_folds : bool, default True
        Refine folds (sign changes of the tangent's V component) and record them.
    locate_stability_changes : bool, default True
        Refine and record stability changes (sign changes of ``log |mu_max|``).

    The other parameters are the fields of :class:`ContinuationOptions`; any other keyword
    raises :class:`flutterlab.errors.ParameterError`, as does an out-of-range value.
    """

    def __init__(self, system, harmonics: int = HARMONICS, stability="hill", n_time: int | None = None,
                 hopf=None, progress=None, hill_tracking: bool = True, hill_sorting: str = "imag", **options):
        self.system = system
        from ..models.nonlinearity import is_linear

        if system.nonlinearities and is_linear(system.nonlinearities):  # no LCO to follow: say so instead of tracing spurious folds
            raise ParameterError(f"model {system.name!r}: no nonlinearity (the nonlinear forces are linear: all "
                                 "nonlinear coefficients 0, or a freeplay without gap): the branch is a vertical line at "
                                 "the flutter speed (see the linear flutter analysis)")
        self.problem = HBMProblem(system, harmonics, n_time)
        self._corrector = corrector_for(self.problem)  # the compiled Newton corrector, or None (Python loop)
        # the even harmonics' rows of the coefficients (2H+1, m), the mean included (SYMMETRIC_SNAP)
        self._even_rows = row_harmonics(harmonics) % 2 == 0
        self._snap = True
        #: converged orbits replaced by their symmetric projection (:meth:`_snap_symmetric`)
        self.n_snapped = 0
        if hill_sorting not in HILL_SORTINGS:
            raise ParameterError(f"hill_sorting must be imag, weight or hybrid, got {hill_sorting!r}")
        if isinstance(stability, str) and stability == "hill" and hill_tracking:
            method = resolve_stability("hill-tracked", hill_sorting)  # "hill" along a branch: tracked
        elif isinstance(stability, (str, StabilityMethod)) or (isinstance(stability, type)
                                                              and issubclass(stability, StabilityMethod)):
            method = resolve_stability(stability, hill_sorting)
        else:
            raise ParameterError(f"stability must be hill, koopman, time, none, another registered name or a "
                                 f"StabilityMethod, got {type(stability).__name__}")
        #: the method's label on the branch (the string given, or the method object's ``name``)
        self.stability = (stability if isinstance(stability, str)
                          else str(getattr(method, "name", None) or type(method).__name__))
        #: the :class:`flutterlab.stability.StabilityMethod` and its evaluator for this branch
        self.stability_method = method
        unknown = set(options) - set(ContinuationOptions.__dataclass_fields__)
        if unknown:
            raise ParameterError(f"unknown continuation option(s): {', '.join(sorted(unknown))}")
        sr = getattr(system, "speed_range", None)
        if sr is not None:  # a model file's own speed range bounds the branch unless the caller says otherwise
            options.setdefault("v_min", sr[0])
            options.setdefault("v_max", sr[1])
        self.options = ContinuationOptions(**options)
        self.options.validate()
        self.progress = progress
        self._cancel = False
        self._hopf = hopf
        p = self.problem
        self.branch = Branch(
            model=system.name, dofs=tuple(system.dofs), nonlinear_dofs=tuple(system.nonlinear_dofs),
            harmonics=p.harmonics, n_time=p.n_time, stability=self.stability, parameters=dict(system.parameters),
            units=_units_of(system),
        )
        self._t_cont = 0.0
        self._t_stab = 0.0
        self._notes: list[str] = []  # for the branch message at the end (unconfirmed stability changes, a restart)
        self._checks: list = []  # (record, ChangeCheck, before, after) of the checked stability changes (_finish_checks)
        self.hill_sorting = hill_sorting
        self._stability_eval = method.along_branch(self.problem)
        #: the Hill root tracker of a tracked Hill method (None otherwise)
        self._tracker = getattr(self._stability_eval, "tracker", None)
        self._states: list[ContinuationState] = []  # converged states of the regular points (for points_at_speed)
        self._ring = None  # (arclengths (4,), states (4, M+2)) of the last four of them: the compiled predictor's nodes

    # ------------------------------------------------------------------ api
    def cancel(self):
        """Stop after the current point; the branch keeps the points found (status ``"cancelled"``)."""
        self._cancel = True

    def run(self) -> Branch:
        """Run to the end and return :attr:`branch`."""
        for _ in self:
            pass
        return self.branch

    def __iter__(self):
        t0 = time.perf_counter()
        # the matrices are small: BLAS threads only cost (and oversubscribe a busy machine)
        limiter = _blas_single_thread()
        complete = False
        try:
            yield from self._iterate()
            complete = self.branch.status != "cancelled"
        finally:
            self._finish_checks(widen=complete)
            if limiter is not None:
                limiter.restore_original_limits()
            if self.options.check_truncation:
                self._truncation_note()
            for note in list(getattr(self._tracker, "notes", lambda: [])()) + self._notes:
                if note not in self.branch.message:
                    self.branch.message = f"{self.branch.message}; {note}" if self.branch.message else note
            self.branch.wall_time_s = time.perf_counter() - t0
            self.branch.timings = {"continuation_s": self._t_cont, "stability_s": self._t_stab}
            if self.progress is not None and self.branch.status not in ("running", ""):
                self.progress(1.0, f"{len(self.branch.points)} points: {self.branch.status}")

    # -------------------------------------------------------------- helpers
    def _phase_row(self, a_ref: np.ndarray) -> np.ndarray:
        """Row (M+2,) of the integral phase condition against reference coefficients (2H+1, m): zero on omega and V
        (:func:`phase_condition_row`)."""
        return phase_condition_row(a_ref, self.problem.harmonics, 2)

    def _newton(self, z0, extra_rows, zeta_prev, offset, max_iter=None):
        """Newton on [R(z); extra(z)] = 0 in scaled variables; the extra equations are linear in z:
        ``extra_rows @ (z / scale - zeta_prev) - offset = 0`` (``extra_rows`` (2, M+2) in scaled variables).

        Converged when the scaled residual is below ``0.1 newton_tol`` or the next Newton step
        (solved with this point's own Jacobian) is below ``newton_tol``; that step is not taken,
        so the returned point is the one whose Jacobian is returned (never one iterate old).
        Returns (z, iterations, R-Jacobian, dF, cond) at the converged point, or raises
        ConvergenceError.  Runs compiled (:mod:`flutterlab.hbm.compiled`) where it can.
        """
        p, sc = self.problem, self._scale
        M = p.size
        max_iter = max_iter or self.options.max_newton
        if self._corrector is not None:
            z, it, J, dF, (Y, W, dWo, dWV), df, _ = self._corrector.newton(
                z0, extra_rows, zeta_prev, offset, sc, self._jfac, self._rfac, self.options.newton_tol, max_iter)
            self._keep_aft(z, df)
            return z, it, J, dF, Condensation(float(z[M]), float(z[M + 1]), Y, W, dWo, dWV)
        z = z0.copy()
        prev_norm = math.inf
        A = np.empty((M + 2, M + 2))
        b = np.empty(M + 2)
        A[M:] = extra_rows
        jfac, rfac = self._jfac, self._rfac
        for it in range(1, max_iter + 1):
            R, J, cond, dF = p.residual(z[:M], z[M], z[M + 1])
            if not math.isfinite(R.sum()):
                raise ConvergenceError("non-finite residual in Newton corrector")
            np.multiply(J, jfac, out=A[:M])
            np.multiply(R, rfac, out=b[:M])
            b[M:] = extra_rows @ (z / sc - zeta_prev) - offset
            np.negative(b, out=b)
            if it > 1 and float(abs(b).max()) < 0.1 * self.options.newton_tol:
                # converged on the residual: R, J and dF are those of this very point
                return z, it - 1, J, dF, cond
            dzeta = solve_dense(A, b)
            nrm = float(abs(dzeta).max())
            if it > 1 and nrm < self.options.newton_tol:
                # the next step is below tol: this point is converged, and R, J, dF are its own
                return z, it - 1, J, dF, cond
            z = z + dzeta * sc
            if not math.isfinite(nrm) or (it > 2 and nrm > 2 * prev_norm) or z[M] <= 0:
                raise ConvergenceError(f"Newton diverged (step norm {nrm:.3g} after {it} iterations)")
            prev_norm = nrm
            if nrm < self.options.newton_tol:
                R, J, cond, dF = p.residual(z[:M], z[M], z[M + 1])
                return z, it, J, dF, cond
        raise ConvergenceError(f"Newton did not converge in {max_iter} iterations (last step {prev_norm:.3g})")

    def _keep_aft(self, z, df):
        """Hand the compiled corrector's last AFT samples and Q(V) to the problem's caches (the Hill tracker asks for
        them at the converged point)."""
        p = self.problem
        p.remember_aft(z[: p.size], df)
        mats = self._corrector.last_matrices()
        if mats is not None and mats[0] == z[p.size + 1]:
            p.remember_matrices(*mats)

    def _tangent(self, J, phase_row, t_prev):
        if self._corrector is not None:
            return self._corrector.tangent(J, self._jfac, phase_row, t_prev)
        M = J.shape[0]
        A = np.empty((M + 2, M + 2))
        np.multiply(J, self._jfac, out=A[:M])
        A[M] = phase_row
        A[M + 1] = t_prev
        b = np.zeros(M + 2)
        b[-1] = 1.0
        t = solve_dense(A, b)
        return t / math.sqrt(t @ t)

    def _make_point(self, st: ContinuationState, kind="regular", trial: bool = False) -> BranchPoint:
        """The branch point of a converged state; ``trial`` for the trial points of a refinement.

        Refined special points and trial points are not the next point of the branch: the Hill
        tracker evaluates them from its state without moving it.
        """
        p = self.problem
        M = p.size
        a = st.z[:M].reshape(2 * p.harmonics + 1, p.m).copy()
        states = st.states if st.states is not None else p.full_state(a, st.cond)
        meas = LazyMeasures(states, self.system.n_dof)
        t0 = time.perf_counter()
        transient = trial or kind in ("fold", "stability-change")
        if kind == "fold" and self._tracker is not None and hasattr(self._tracker, "mark_fold"):
            self._tracker.mark_fold()  # its critical exponent sits at the trivial one (HillTracker FOLD_NEAR)
        fl = self._stability_eval(a, st.z[M], st.z[M + 1], dF=st.dF, states=states, s=st.s, transient=transient)
        self._t_stab += time.perf_counter() - t0
        return BranchPoint(s=st.s, V=float(st.z[M + 1]), omega=float(st.z[M]), coefficients=a, states=states,
                           measures=meas, floquet=fl, newton_iterations=st.iters, kind=kind,
                           tangent_V=float(st.t[M + 1]))

    def _extrapolate(self, prev: ContinuationState, sigma: float, z_tan: np.ndarray):
        """Cubic predictor: the Lagrange polynomial in arclength through the last four points.

        Its error is O(sigma^4) against O(sigma^2) for the tangent, so that one Newton step
        usually converges (measured on the rig at H = 8: median error 1e-6 against 1e-4 in scaled
        variables).  None (use the tangent) without four increasing points ending at ``prev``, or
        when it leaves the tangent predictor by more than a tenth of the step.
        """
        hist = self._states[-4:]
        if len(hist) < 4 or hist[-1] is not prev:
            return None
        pred = lagrange_extrapolate([h.s for h in hist], [h.z for h in hist], prev.s + sigma)
        if pred is None:
            return None
        dev = float(abs((pred - z_tan) / self._scale).max())
        if not math.isfinite(dev) or dev > 0.1 * sigma:
            return None
        return pred

    def _correct(self, prev: ContinuationState, sigma: float, t_dir=None) -> ContinuationState:
        """Predict ``sigma`` along ``prev.t`` and correct onto the branch (arclength from prev)."""
        p, sc = self.problem, self._scale
        M = p.size
        along_branch = t_dir is None
        t_dir = prev.t if t_dir is None else t_dir
        if self._corrector is not None and along_branch:  # the same step, compiled (predictor included)
            use = len(self._states) >= 4 and self._states[-1] is prev
            nodes, values = self._ring if use else (None, None)  # the last four states (_emit)
            z, it, J, dF, (Y, W, dWo, dWV), df, states, t = self._corrector.correct(
                prev.z, t_dir, sigma, nodes, values, sc, self._jfac, self._rfac, self.options.newton_tol,
                self.options.max_newton)
            self._keep_aft(z, df)
            cond = Condensation(float(z[M]), float(z[M + 1]), Y, W, dWo, dWV)
            return self._snap_symmetric(ContinuationState(z, t, prev.s + sigma, it, dF, cond, states))
        zeta_prev = prev.z / sc
        z_tan = (zeta_prev + sigma * t_dir) * sc
        z_pred = self._extrapolate(prev, sigma, z_tan) if along_branch else None
        phase = self._phase_row(prev.z[:M].reshape(-1, p.m))
        rows = np.vstack([phase, t_dir])
        offset = np.array([0.0, sigma])  # the phase condition against prev, and the arclength sigma from it
        if z_pred is not None:
            try:
                z, it, J, dF, cond = self._newton(z_pred, rows, zeta_prev, offset)
                t = self._tangent(J, rows[0], t_dir)
                return self._snap_symmetric(ContinuationState(z, t, prev.s + sigma, it, dF, cond))
            except ConvergenceError:
                pass  # the tangent predictor below
        z, it, J, dF, cond = self._newton(z_tan, rows, zeta_prev, offset)
        t = self._tangent(J, rows[0], t_dir)
        return self._snap_symmetric(ContinuationState(z, t, prev.s + sigma, it, dF, cond))

    def _snap_symmetric(self, st: ContinuationState) -> ContinuationState:
        """The converged state ``st``, or its symmetric projection (even harmonics and mean set to zero, the tangent's
        too) when its even harmonics are noise (see SYMMETRIC_SNAP).

        The projection is kept only when its scaled residual is at most the orbit's own (or Newton's residual test,
        0.1 ``newton_tol``): for an odd nonlinearity the even residual of a symmetric orbit vanishes and the odd one
        changes at second order in the even content; for any other force the even residual of the projection is
        about the dropped content times the stiffness, far above both, and snapping is then switched off for the
        run (no more residuals spent on it), as it is at the first orbit whose even harmonics exceed SYMMETRIC_SNAP
        (the rig's quadratic stiffness: from the first point on; the test costs 24 us a point here, 2 % of a rig
        point).  Counted in ``n_snapped``.
        """
        if not self._snap:
            return st
        p = self.problem
        M = p.size
        a = st.z[:M].reshape(2 * p.harmonics + 1, p.m)
        big = float(np.max(np.abs(a)))
        e = float(np.max(np.abs(a[self._even_rows])))
        if e <= 0.1 * SYMMETRY_TOL * big:  # the Hill split's test is on df_nl/dx_n, about twice the orbit's content
            return st
        if e > SYMMETRIC_SNAP * big:  # an orbit that is not symmetric (a force that is not odd): no more checks
            self._snap = False
            return st
        z2 = st.z.copy()
        z2[:M].reshape(a.shape)[self._even_rows] = 0.0
        omega, V = float(st.z[M]), float(st.z[M + 1])
        if self._corrector is not None:  # the same residuals, compiled (tests/test_compiled.py)
            r0 = float(np.max(np.abs(self._corrector.residual(st.z)[0] * self._rfac)))
            R2, _, (Y, W, dWo, dWV), dF = self._corrector.residual(z2)
            cond = Condensation(omega, V, Y, W, dWo, dWV)
        else:
            r0 = float(np.max(np.abs(p.residual(st.z[:M], omega, V, jacobian=False)[0] * self._rfac)))
            R2, _, cond, dF = p.residual(z2[:M], omega, V)  # dF of the projection, for its stability
        r2 = float(np.max(np.abs(R2 * self._rfac)))
        if not math.isfinite(r2) or r2 > max(r0, 0.1 * self.options.newton_tol):
            self._snap = False
            return st
        t2 = st.t.copy()
        t2[:M].reshape(a.shape)[self._even_rows] = 0.0
        t2 /= math.sqrt(float(t2 @ t2))
        self.n_snapped += 1
        return ContinuationState(z2, t2, st.s, st.iters, dF, cond)

    # ------------------------------------------------------------- the run
    def _hopf_point(self):
        if self._hopf is not None:
            return self._hopf
        o = self.options
        sr = getattr(self.system, "speed_range", None) or (0.0, 100.0)  # the model's own range, if it names one
        v_min = sr[0] if o.v_min is None else o.v_min
        v_max = sr[1] if o.v_max is None else o.v_max
        dv = max(0.25, (v_max - v_min) / 400) if sr == (0.0, 100.0) else (v_max - v_min) / 400
        la = linear_analysis(self.system, v_min, v_max, dv=dv)
        onsets = la.onsets
        if not onsets:
            raise NoHopfError(f"no flutter (Hopf) point of {self.system.name!r} in [{v_min:g}, {v_max:g}]"
                              f"{self._speed_unit}")
        k = o.hopf_index
        if k >= len(onsets):
            found = ", ".join(self._v(c.V) for c in onsets)
            raise NoHopfError(f"no flutter onset number {k + 1} of {self.system.name!r} in [{v_min:g}, {v_max:g}]"
                              f"{self._speed_unit}: it has {len(onsets)} there ({found})")
        return onsets[k]

    def _start(self) -> ContinuationState:
        p, o = self.problem, self.options
        M, m, H = p.size, p.m, p.harmonics
        hopf = self._hopf_point()
        phi = np.asarray(hopf.eigenvector)[self.system.nl_state_index]
        j = int(np.argmax(np.abs(phi)))
        phi = phi / phi[j]
        eps = o.start_amplitude * o.amplitude_scale
        dead = max([getattr(nl, "dead_zone", 0.0) for nl in self.system.nonlinearities] + [0.0])
        if dead > 0:
            # freeplay: below the gap every amplitude is an LCO of the linear system at V_H (a
            # vertical segment of the diagram); start where the force acts
            eps = max(eps, 1.2 * dead)
        a0 = np.zeros((2 * H + 1, m))
        a0[1] = eps * phi.real
        a0[2] = -eps * phi.imag
        self._scale = np.concatenate([np.full(M, o.amplitude_scale), [hopf.omega, hopf.V]])
        cond = p.condense(hopf.omega, hopf.V)
        # row scaling of the residual: each harmonic's rows by the size of its dynamic stiffness
        # (W_1 is near-singular at the Hopf point, so it is floored at 1e-3 of the largest)
        wk = np.linalg.norm(cond.W, axis=(1, 2))
        wk = np.maximum(wk, 1e-3 * wk.max()) * o.amplitude_scale
        rows_k = np.concatenate([[0], np.repeat(np.arange(1, H + 1), 2)])
        self._rscale = np.repeat(wk[rows_k], m)[:, None]
        self._jfac = self._scale[None, :] / self._rscale  # scaled Jacobian = J * jfac
        self._rfac = 1.0 / self._rscale[:, 0]
        z0 = np.concatenate([a0.ravel(), [hopf.omega, hopf.V]])
        rows = np.zeros((2, M + 2))
        rows[0, 1 * m + j] = 1.0  # c_1 of DoF j fixed at eps
        rows[1, 2 * m + j] = 1.0  # s_1 of DoF j = 0 (phase)
        eps_s = eps / o.amplitude_scale  # c_1 of DoF j at eps, s_1 at 0
        try:
            z, it, J, dF, cond = self._newton(z0, rows, np.zeros(M + 2), np.array([eps_s, 0.0]),
                                              max_iter=2 * o.max_newton)
        except ConvergenceError as exc:
            raise ConvergenceError(f"no LCO found next to the Hopf point at {self._v(hopf.V)}: {exc}") from None
        t = self._tangent(J, self._phase_row(z[:M].reshape(-1, m)), rows[0])
        if t[1 * m + j] < 0:
            t = -t
        self.branch.hopf = [{"V": float(hopf.V), "omega": float(hopf.omega)}]
        self._eps = eps
        self._dead = dead > 0
        return ContinuationState(z, t, 0.0, it, dF, cond)

    def _v(self, V: float, fmt: str = ".6g") -> str:
        """``V`` in words of the model's units (``V = 17.96 m/s``, or ``U* = 6.285`` for a nondimensional model)."""
        return self.system.unit_table.speed_text(V, fmt)

    @property
    def _speed_unit(self) -> str:
        u = self.system.unit_table
        return "" if u.nondimensional else f" {u.speed}"

    def _stop_reason(self, pt: BranchPoint):
        o = self.options
        if o.v_max is not None and pt.V > o.v_max:
            return "v_max reached", f"branch left the speed range at {self._v(pt.V)} > v_max = {o.v_max:g}"
        if o.v_min is not None and pt.V < o.v_min:
            return "v_min reached", f"branch left the speed range at {self._v(pt.V)} < v_min = {o.v_min:g}"
        c = pt.coefficients
        a1 = max(map(math.hypot, c[1].tolist(), c[2].tolist()))  # the largest first-harmonic amplitude (one per DoF)
        if a1 > o.amplitude_max:
            return "amplitude limit", f"first-harmonic amplitude {a1:.6g} exceeds amplitude_max = {o.amplitude_max:g}"
        if len(self.branch.points) > 3 and a1 < 0.5 * self._eps and not self._dead:
            return "returned to equilibrium", f"amplitude fell to {a1:.3g} at {self._v(pt.V)}"
        if len(self.branch.points) >= o.max_points:
            return "max points", f"point budget of {o.max_points} reached"
        return None

    def points_at_speed(self, V: float) -> list:
        """LCOs of the continued branch at speed ``V`` (m/s), converged to solver tolerance.

        Every step of the branch that brackets ``V`` is refined (secant steps on the arclength,
        Newton at each trial), so coexisting LCOs (unstable and stable) are all returned.
        """
        V = check_finite("V", V)
        M = self.problem.size
        out = []
        for k in range(len(self._states) - 1):
            a, b = self._states[k], self._states[k + 1]
            ga, gb = a.z[M + 1] - V, b.z[M + 1] - V
            if ga == 0:
                out.append(self._make_point(a))
                continue
            if np.sign(ga) == np.sign(gb):
                continue
            ds = b.s - a.s
            st, _ = self._refine(a, ds, lambda s_, pt_: s_.z[M + 1] - V, ga, gb, tol=1e-13)
            if st is not None:
                out.append(self._make_point(st))
        return out

    def _emit(self, pt: BranchPoint, state=None):
        if state is not None:
            self._states.append(state)
            if self._ring is None:
                self._ring = (np.zeros(4), np.zeros((4, state.z.size)))
            nodes, values = self._ring
            nodes[:-1], values[:-1] = nodes[1:], values[1:]  # (numpy buffers an overlapping assignment)
            nodes[-1], values[-1] = state.s, state.z
        self.branch.points.append(pt)
        if self.progress is not None:  # the engine's convention: progress(fraction, message)
            n = len(self.branch.points)
            self.progress(min(n / self.options.max_points, 1.0), f"{n} points, {self._v(pt.V, '.4f')}")
        return pt

    def _iterate(self):
        o = self.options
        p = self.problem
        M = p.size
        br = self.branch
        t0 = time.perf_counter()
        st = self._start()
        self._t_cont += time.perf_counter() - t0
        pt = self._emit(self._make_point(st, "hopf-start"), st)
        yield pt
        ds = o.step
        cos_max = math.cos(math.radians(o.max_angle_deg))
        while True:
            if self._cancel:
                br.status, br.message = "cancelled", f"cancelled after {len(br.points)} points"
                return
            reason = self._stop_reason(br.points[-1])
            if reason:
                br.status, br.message = reason
                return
            t0 = time.perf_counter()
            try:
                new = self._correct(st, ds)
                ok = float(new.t @ st.t) >= cos_max or ds <= o.min_step * 1.0000001
            except ConvergenceError:
                new, ok = None, False
            if not ok:
                self._t_cont += time.perf_counter() - t0
                ds *= 0.5
                if ds < o.min_step:
                    br.status = "failed"
                    br.message = (f"corrector failed with the smallest step {o.min_step:g} at V = "
                                  f"{st.z[M + 1]:.6g} m/s after {len(br.points)} points")
                    return
                continue
            # adapt the step to the corrector's effort
            if new.iters <= o.target_newton - 1:
                ds_next = ds * 1.6
            elif new.iters <= o.target_newton:
                ds_next = ds * 1.2
            elif new.iters >= o.target_newton + 2:
                ds_next = ds * 0.6
            else:
                ds_next = ds
            ds_next = min(max(ds_next, o.min_step), o.max_step)
            self._t_cont += time.perf_counter() - t0
            prev_pt = br.points[-1]
            new_pt = self._make_point(new)
            # special points inside the step (refined points are inserted before the new one)
            specials = []
            tv0, tv1 = float(st.t[M + 1]), float(new.t[M + 1])
            if o.locate_folds and (tv0 > 0.0) - (tv0 < 0.0) != (tv1 > 0.0) - (tv1 < 0.0) and tv0 != 0:  # np.sign's
                fold, _ = self._refine(st, ds, lambda s_, pt_: s_.t[M + 1], st.t[M + 1], new.t[M + 1], g_tol=1e-9)
                if fold is not None:
                    fpt = self._make_point(fold, "fold")
                    br.folds.append(br.special_point(fpt))
                    specials.append(fpt)
                else:
                    self._notes.append(f"a fold between {self._v(prev_pt.V)} and {self._v(new_pt.V)} could not be "
                                       f"refined (its corrector failed): it is not among the folds")
            changed = (o.locate_stability_changes and self.stability != "none" and prev_pt.floquet is not None
                       and new_pt.floquet is not None and prev_pt.stable != new_pt.stable)
            if changed and specials and specials[0].kind == "fold" and _real_positive(prev_pt, new_pt):
                # a saddle-node of cycles: the multiplier +1 crosses exactly at the refined fold
                fpt = specials[0]
                rec = br.special_point(fpt)
                rec.update({"kind": "fold", "multiplier": [1.0, 0.0],
                            "from_stable": bool(prev_pt.stable), "to_stable": bool(new_pt.stable)})
                br.stability_changes.append(rec)
                changed = False
            if changed:
                g0, g1 = math.log(max(prev_pt.mu_max, 1e-300)), math.log(max(new_pt.mu_max, 1e-300))
                sc, trial = self._refine(st, ds, lambda s_, pt_: math.log(max(pt_.mu_max, 1e-300)), g0, g1,
                                         need_point=True)
                if sc is not None:
                    # the refinement's last trial point is this state's point (a trial is evaluated from the tracker's
                    # state without moving it, as the special point is): not evaluated twice
                    spt = replace(trial, kind="stability-change")
                    rec = br.special_point(spt)
                    crit = spt.floquet.critical
                    kind = classify_crossing(crit)
                    if kind == "fold":
                        # multiplier +1 without a turning point: a branch point of LCOs
                        # (symmetry-breaking pitchfork or transcritical)
                        kind = "branch-point"
                    rec.update({"kind": kind, "multiplier": [crit.real, crit.imag],
                                "from_stable": bool(prev_pt.stable), "to_stable": bool(new_pt.stable)})
                    if o.check_stability_changes and self.stability not in ("time", "none"):
                        self._check_change(rec, prev_pt, new_pt)
                    br.stability_changes.append(rec)
                    specials.append(spt)
                else:
                    self._notes.append(f"a change of stability between {self._v(prev_pt.V)} and {self._v(new_pt.V)} "
                                       f"could not be refined (its corrector failed): it is not among the stability "
                                       f"changes")
            for spt in sorted(specials, key=lambda q: q.s):
                yield self._emit(spt)
            yield self._emit(new_pt, new)
            st, ds = new, ds_next

    def _truncation_note(self) -> None:
        """A note when the branch's highest harmonics are not small (option ``check_truncation``)."""
        H = self.problem.harmonics
        worst, at = 0.0, None
        pts = [pt for pt in self.branch.points if pt.kind != "hopf-start"]
        if pts:  # every point at once: (points, 2H+1, m)
            A = np.array([pt.coefficients for pt in pts], dtype=float)
            a1 = np.sqrt((A[:, 1:3] ** 2).sum(axis=(1, 2)))
            top = np.sqrt((A[:, max(3, 2 * H - 3):] ** 2).sum(axis=(1, 2)))  # harmonics H-1 and H, never the first
            ratio = np.where(a1 > 0, top / np.where(a1 > 0, a1, 1.0), 0.0)
            k = int(np.argmax(ratio))
            if ratio[k] > 0:
                worst, at = float(ratio[k]), pts[k].V
        if H == 1:
            self._notes.append("H = 1 is the single-harmonic (describing-function) approximation: check folds and "
                               "amplitudes at higher H (flutterlab convergence)")
        elif worst > TRUNCATION_NOTE:
            self._notes.append(f"the {'two highest harmonics reach' if H > 2 else 'second harmonic reaches'} "
                               f"{100 * worst:.3g} % of the first (at "
                               f"{self._v(at)}): the truncation at H = {H} may move folds and amplitudes; check at "
                               f"higher H (flutterlab convergence)")

    def _check_change(self, rec: dict, before: BranchPoint, after: BranchPoint) -> None:
        """The check of a stability change at a higher order (option ``check_stability_changes``): ``rec["check"]``.
        One that is not confirmed is widened when the branch is complete (:meth:`_finish_checks`)."""
        from .resolution import check_stability_change

        t0 = time.perf_counter()
        chk = check_stability_change(self.system, self.problem.harmonics, before, after, sorting=self.hill_sorting)
        self._t_stab += time.perf_counter() - t0
        rec["check"] = chk.to_dict()
        self._checks.append((rec, chk, before, after))

    def _finish_checks(self, widen: bool) -> None:
        """Widen the checks that were not confirmed (``widen``: the branch ran to its end, so the points beyond each
        change exist; :func:`~flutterlab.continuation.resolution.widen_check`), then the notes of those still not
        confirmed or not checked."""
        from .resolution import widen_check

        br = self.branch
        bounds = sorted(float(c["s"]) for c in br.stability_changes)
        usable = [q for q in br.points if q.kind not in ("fold", "stability-change") and q.floquet is not None]
        for rec, chk, before, after in self._checks:
            if widen and chk.confirmed is not True:
                s_c = float(rec["s"])
                lo = max((b for b in bounds if b < s_c), default=-math.inf)
                hi = min((b for b in bounds if b > s_c), default=math.inf)
                out_before = [q for q in reversed(usable) if lo < q.s < before.s and q.stable == before.stable]
                out_after = [q for q in usable if after.s < q.s < hi and q.stable == after.stable]
                t0 = time.perf_counter()
                chk = widen_check(self.system, self.problem.harmonics, chk, before, after, out_before, out_after,
                                  rec["V"], sorting=self.hill_sorting)
                self._t_stab += time.perf_counter() - t0
                rec["check"] = chk.to_dict()
            self._change_note(rec, chk)
        self._checks = []

    def _change_note(self, rec: dict, chk) -> None:
        """A note for the branch's message when the change is not confirmed or could not be checked."""
        H, H2, u = self.problem.harmonics, chk.harmonics, self._speed_unit
        where = f"the {rec['kind']} at V = {rec['V']:.6g}{u}"
        if chk.confirmed is False:
            from .resolution import WIDEN_REL

            widest = f" (the widest bracket tried: up to {100 * WIDEN_REL:g} % of its speed)" if chk.widened else ""
            words = ["stable" if s_ else "unstable" for s_ in chk.stable]
            self._notes.append(
                f"{where} is not confirmed at H = {H2}: there Hill's method finds the LCOs at {chk.V[0]:.6g} and "
                f"{chk.V[1]:.6g}{u} {words[0]} and {words[1]} (mu_max {chk.mu_max[0]:.4g}, {chk.mu_max[1]:.4g}): "
                f"the change moves with H beyond these points{widest} or is an artefact of the truncation, so the "
                f"stability near it is not resolved at H = {H}: raise the harmonics (flutterlab convergence) or use the "
                f"time-domain stability")
        elif chk.confirmed and chk.widened:
            self._notes.append(f"{where} moves a little with H: at H = {H2} it lies between {chk.V[0]:.6g} and "
                               f"{chk.V[1]:.6g}{u} (the same verdicts there as at H = {H})")
        elif chk.confirmed is None:
            self._notes.append(f"{where} could not be checked at H = {H2}: {chk.reason}")

    def _refine(self, st: ContinuationState, ds: float, g, g0: float, g1: float, need_point=False, tol=None, g_tol=None):
        """Root of g along the step from ``st`` (sigma in (0, ds)): ``(state, point)``, the converged
        ContinuationState or None and, with ``need_point``, its trial point (else None).

        Safeguarded secant steps on the arclength (:class:`~flutterlab._roots.SecantBracket`), each trial a corrected
        branch state.  Stops at ``|g| < g_tol`` when given; otherwise when the speed moved by less than ``tol |V|``
        between two trials, or when the secant's estimate of the latest trial's distance from the root, in speed, is
        below ``PREDICT_TOL tol |V|`` (the trial that would confirm it is not computed).
        """
        tol = self.options.rel_tol_special if tol is None else tol
        M = self.problem.size
        br = SecantBracket(0.0, ds, g0, g1)
        best = best_pt = None
        V_last = g_last = None
        t0, stab0 = time.perf_counter(), self._t_stab
        for _ in range(60):
            sigma = br.trial()
            try:
                cand = self._correct(st, sigma)
            except ConvergenceError:
                break
            pt = self._make_point(cand, trial=True) if need_point else None
            gv = g(cand, pt)
            best, best_pt = cand, pt
            V = cand.z[M + 1]
            if g_tol is not None:
                converged = abs(gv) < g_tol
            else:
                converged = V_last is not None and (
                    abs(V - V_last) < tol * abs(V)
                    or SecantBracket.predicted_change(g_last, gv, V_last, V) < PREDICT_TOL * tol * abs(V))
            if gv == 0 or converged or br.width < 1e-14:
                break
            V_last, g_last = V, gv
            br.update(sigma, gv)
        # trial points' stability is already counted in _t_stab
        self._t_cont += time.perf_counter() - t0 - (self._t_stab - stab0)
        return best, best_pt


_THREADPOOLS = []  # one threadpoolctl controller per process: its scan of the loaded libraries costs 1.4 ms


def _blas_single_thread():
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        return None
    if not _THREADPOOLS:
        _THREADPOOLS.append(ThreadpoolController())
    return _THREADPOOLS[0].limit(limits=1, user_api="blas")


def _real_positive(*points) -> bool:
    """Whether the critical multiplier on both sides of a step is real and positive (a fold crossing)."""
    for pt in points:
        c = pt.floquet.critical
        if not (c.real > 0 and abs(np.angle(c)) < 0.1):  # the test of classify_crossing
            return False
    return True


def continue_lco(system, harmonics: int = HARMONICS, stability: str = "hill", **options) -> Branch:
    """Continue the LCO branch of ``system`` from its first Hopf point; returns the :class:`Branch`.

    ``options`` are those of :class:`ContinuationOptions` plus ``n_time``, ``hopf`` (a
    :class:`flutterlab.linear.Crossing` to start from) and ``progress`` (callable ``(fraction, message)``, :mod:`flutterlab.progress`; the
    fraction is the share of the ``max_points`` budget used, 1 when the branch ends).
    Raises :class:`NoHopfError` if no flutter onset lies in the speed range and
    :class:`ConvergenceError` if no LCO can be found next to it; a failure later returns the
    points found so far with ``status = "failed"``.
    """
    return Continuation(system, harmonics, stability, **options).run()


def _units_of(system) -> dict:
    """The model's units table as a record (SI for systems without one)."""
    try:
        return system.unit_table.to_dict(system.dofs)
    except Exception:  # noqa: BLE001 - user systems without a units table
        return {}
