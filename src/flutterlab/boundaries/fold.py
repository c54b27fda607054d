"""Continuation of an LCO fold (limit point of cycles) in two parameters (p, V), in the frequency domain.

Unknowns ``u = [a (M nonlinear-DoF Fourier coefficients), omega, V, p]`` (M + 3).  Equations:

* the condensed harmonic-balance residual ``R(a, omega, V; p) = 0`` (M; thesis Eqs 3.9-3.12),
* the integral phase condition against the previous point (thesis Eq 3.13),
* the fold condition ``g(u) = 0`` of the minimally augmented system (Govaerts 2000, §4.3):
  with ``J_x = [[dR/da, dR/domega], [phase row, 0]]`` ((M+1) x (M+1), singular at a fold in V),
  ``[[J_x, b], [c^T, 0]] [v; g] = [0; 1]``; its gradient ``dg/du = -w^T d(J_x v)/du`` with the
  adjoint ``[[J_x^T, c], [b^T, 0]] [w; g] = [0; 1]``, from the analytic second derivatives of
  :mod:`flutterlab.boundaries.condensation`.  ``b, c`` are the adjoint and null vectors of the
  previous point,
* the pseudo-arclength condition in scaled variables.

The curve starts at fold K of the one-parameter branch at ``p = A`` and runs towards B, through
turning points of the curve in p (cusps: two folds of one branch merge; sign change of the
tangent's p component, refined), and ends with a reason: B reached (the last point is corrected
onto p = B exactly), the fold amplitude going to zero (a Bautin point: the fold curve meets the
Hopf curve; located by extrapolation of p and V in a1^2 to zero, see :func:`bautin_from_fold_curve`),
the speed range left, the point budget, or a corrector failure.

Units: V in m/s, omega in rad/s, p in its own units, amplitudes in the DoFs' units.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .._cancel import is_cancelled
from .._lagrange import lagrange_extrapolate
from .._roots import IllinoisBracket
from ..continuation.branch import signal_measures
from ..continuation.solver import Continuation, solve_dense
from ..defaults import HARMONICS
from ..errors import ConvergenceError, ParameterError, check_finite
from .condensation import fold_gradient_terms, second_derivatives
from .parameter import ParameterHandle

__all__ = ["CurvePoint", "BoundaryCurve", "FoldCurveContinuation", "fold_curve", "fold_start_from_branch"]


def curve_fraction(p: float, p_from: float, p_to: float) -> float:
    """The part of ``[p_from, p_to]`` a curve has covered at parameter value ``p`` (in [0, 1]): the
    ``fraction`` of the ``progress(fraction, message)`` callbacks of the boundary continuations."""
    f = (float(p) - p_from) / (p_to - p_from)
    return min(max(f, 0.0), 1.0) if math.isfinite(f) else 0.0


@dataclass
class CurvePoint:
    """One point of a two-parameter curve: parameter value p, V [m/s], omega [rad/s]; for folds the
    nonlinear-DoF coefficients (2H+1, m) and the full-state coefficients (2H+1, 2N); for Hopf
    points ``l1`` and ``criticality``; ``kind`` ``"regular"``, ``"start"``, ``"end"``, ``"cusp"``."""

    p: float
    V: float
    omega: float
    coefficients: np.ndarray | None = None
    states: np.ndarray | None = None
    l1: float = float("nan")
    criticality: str = ""
    kind: str = "regular"
    s: float = 0.0


@dataclass
class BoundaryCurve:
    """A fold or Hopf curve in (p, V): points in continuation order, special points, status."""

    kind: str
    param: str
    model: str
    dofs: tuple
    harmonics: int | None
    points: list = field(default_factory=list)
    special_points: list = field(default_factory=list)
    status: str = "running"
    message: str = ""
    wall_time_s: float = 0.0
    parameters: dict = field(default_factory=dict)

    def __len__(self):
        return len(self.points)

    @property
    def p(self):
        return np.array([q.p for q in self.points], dtype=float)

    @property
    def V(self):
        return np.array([q.V for q in self.points], dtype=float)

    @property
    def omega(self):
        return np.array([q.omega for q in self.points], dtype=float)

    @property
    def l1(self):
        return np.array([q.l1 for q in self.points], dtype=float)

    def measure(self, name: str, dof: str) -> np.ndarray:
        j = self.dofs.index(dof)
        return np.array([signal_measures(q.states, len(self.dofs))[name][j] if q.states is not None else np.nan
                         for q in self.points])

    def to_table(self) -> dict:
        """Columns of ``curve.csv``: NAME, V, omega; folds: a1_<dof>, amp_<dof>; Hopf: l1, criticality."""
        cols = {self.param: self.p, "V": self.V, "omega": self.omega}
        if self.kind == "fold":
            meas = [signal_measures(q.states, len(self.dofs)) for q in self.points]
            for j, d in enumerate(self.dofs):
                cols[f"a1_{d}"] = np.array([mm["a1"][j] for mm in meas])
                cols[f"amp_{d}"] = np.array([mm["amp"][j] for mm in meas])
        else:
            cols["l1"] = self.l1
            cols["criticality"] = np.array([q.criticality for q in self.points], dtype=object)
        cols["kind"] = np.array([q.kind for q in self.points], dtype=object)
        return cols

    def summary(self) -> dict:
        return {"kind": self.kind, "param": self.param, "model": self.model, "status": self.status,
                "message": self.message, "n_points": len(self.points), "wall_time_s": self.wall_time_s,
                "harmonics": self.harmonics, "special_points": self.special_points,
                "parameters": self.parameters}

    def save(self, directory):
        """Write ``curve.csv``, ``summary.json`` and ``curve.npz`` (coefficients) into ``directory``."""
        from pathlib import Path

        from ..serialize import dumps, write_csv

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        table = self.to_table()
        keys = list(table)
        tmp = d / "curve.csv.tmp"
        write_csv(tmp, keys, ([table[k][i] for k in keys] for i in range(len(self.points))))
        tmp.replace(d / "curve.csv")
        tmp = d / "summary.json.tmp"
        tmp.write_text(dumps(self.summary(), indent=2))
        tmp.replace(d / "summary.json")
        if self.kind == "fold" and self.points:
            np.savez_compressed(d / "curve.npz", p=self.p, V=self.V, omega=self.omega,
                                coefficients=np.array([q.coefficients for q in self.points]),
                                states=np.array([q.states for q in self.points]))
        return d


@dataclass
class _FState:
    u: np.ndarray  # [a, omega, V, p]
    t: np.ndarray  # unit tangent (scaled)
    s: float
    iters: int
    v: np.ndarray  # null vector of J_x
    w: np.ndarray  # adjoint null vector


def fold_start_from_branch(system, harmonics: int, param: str, value: float, fold_index: int = 0,
                           n_time=None, branch=None, **options):
    """``(a (2H+1, m), omega, V)`` of fold ``fold_index`` of the one-parameter branch at ``param = value``.

    Uses the saved ``branch`` (a :class:`flutterlab.continuation.Branch`) when given, else continues
    one (``stability="none"``).  Raises :class:`ParameterError` when the branch has no such fold.
    """
    if branch is None:
        sysp = system.with_parameters(**{param: value})
        opts = {"max_points": 400, **options}
        branch = Continuation(sysp, harmonics, "none", n_time=n_time, **opts).run()
    folds = [pt for pt in branch.points if pt.kind == "fold"]
    if not folds:
        raise ParameterError(f"the branch of {system.name!r} at {param} = {value:g} has no fold (status: "
                             f"{branch.status}: {branch.message})")
    if not 0 <= fold_index < len(folds):
        raise ParameterError(f"fold index {fold_index} out of range: the branch at {param} = {value:g} has "
                             f"{len(folds)} fold(s)")
    f = folds[fold_index]
    return np.asarray(f.coefficients, dtype=float), float(f.omega), float(f.V)


class FoldCurveContinuation:
    """Pseudo-arclength continuation of a fold curve; iterate for :class:`CurvePoint` or :meth:`run`.

    Parameters
    ----------
    system, param
        The model and the name of the parameter p continued with V.
    p_from, p_to
        The curve starts at ``p_from`` and runs towards ``p_to``.
    harmonics, n_time
        Harmonic-balance settings (the start fold and the curve use the same).
    start
        ``(a, omega, V)`` of a fold at ``p_from``; default the ``fold_index``-th fold of the branch.
    step, max_step, min_step
        Arclength steps in scaled variables (p scaled by ``max(|p_from|, |p_to - p_from|)``,
        V by the start V, omega by the start omega, coefficients by the start amplitude).
    max_points, v_min, v_max
        Point budget; speed range (m/s) outside which the curve stops (also the range of the start
        branch, default [0, 100]).
    bautin_ratio
        Stop when the fold's first-harmonic amplitude falls below this fraction of the start one
        (the fold curve runs into a Bautin point).
    """

    def __init__(self, system, param: str, p_from: float, p_to: float, harmonics: int = HARMONICS, n_time=None,
                 start=None, fold_index: int = 0, step: float = 0.02, max_step: float = 0.1, min_step: float = 1e-8,
                 max_points: int = 500, v_min: float = 0.0, v_max: float = 100.0, newton_tol: float = 1e-10,
                 max_newton: int = 12, max_angle_deg: float = 10.0, bautin_ratio: float = 0.03, branch=None,
                 progress=None, cancel=None):
        self.p_from, self.p_to = check_finite("from", p_from), check_finite("to", p_to)
        if self.p_from == self.p_to:
            raise ParameterError(f"--from and --to must differ (both {p_from:g})")
        for name, v in (("step", step), ("max_step", max_step), ("min_step", min_step)):
            if not check_finite(name, v) > 0:
                raise ParameterError(f"{name} must be > 0, got {v:g}")
        if int(max_points) < 2:
            raise ParameterError(f"max_points must be >= 2, got {max_points}")
        self.system = system
        self.param = param
        self.handle = ParameterHandle(system, param, harmonics, n_time)
        self.opts = dict(step=step, max_step=max_step, min_step=min_step, max_points=int(max_points), v_min=v_min,
                         v_max=v_max, newton_tol=newton_tol, max_newton=max_newton,
                         cos_max=math.cos(math.radians(max_angle_deg)), bautin_ratio=bautin_ratio)
        if start is None:
            bopts = {"v_min": float(v_min), "v_max": float(v_max) if math.isfinite(v_max) else 100.0}
            start = fold_start_from_branch(system, self.handle.harmonics, param, self.p_from, fold_index,
                                           self.handle.n_time, branch=branch, **bopts)
        self._start_guess = start
        self.progress = progress  # progress(fraction, message) after every point (flutterlab.progress)
        self._cancel = False
        self._cancel_cb = cancel  # cancel() -> bool (or an Event), asked before every step
        self.curve = BoundaryCurve("fold", param, system.name, tuple(system.dofs), self.handle.harmonics,
                                   parameters=dict(system.parameters))
        self._states: list[_FState] = []

    def cancel(self):
        """Stop the running continuation before its next step (from another thread)."""
        self._cancel = True

    # ------------------------------------------------------------------ pieces
    def _setup_scales(self, a, omega, V):
        prob = self.handle.problem
        M = prob.size
        a1 = float(np.max(np.hypot(a[1], a[2])))
        self.a_start = a1
        pscale = max(abs(self.p_from), abs(self.p_to - self.p_from), 1e-12)
        self._sc = np.concatenate([np.full(M, max(a1, 1e-8)), [omega, V, pscale]])
        cond = prob.condense(omega, V)
        wk = np.linalg.norm(cond.W, axis=(1, 2))
        wk = np.maximum(wk, 1e-3 * wk.max()) * max(a1, 1e-8)
        H = prob.harmonics
        rows_k = np.concatenate([[0], np.repeat(np.arange(1, H + 1), 2)])
        self._rfac = 1.0 / np.repeat(wk[rows_k], prob.m)

    def _phase_row(self, a_ref):
        """Integral phase condition row (M,) in unscaled a, unit length (as the one-parameter solver)."""
        prob = self.handle.problem
        a_ref = prob.split(a_ref)
        row = np.zeros_like(a_ref)
        k = np.arange(1, prob.harmonics + 1)[:, None]
        row[1::2] = k * a_ref[2::2]
        row[2::2] = -k * a_ref[1::2]
        return (row / np.linalg.norm(row)).ravel()

    def _system(self, u, ph, b, c):
        """Residual (M+2,) [R scaled; phase; g] and Jacobian (M+2, M+3) in scaled variables; v, w."""
        handle = self.handle
        M = handle.problem.size
        a, omega, V, p = u[:M], u[M], u[M + 1], u[M + 2]
        prob = handle.at(p)
        R, J, cond, dF = prob.residual(a, omega, V)  # J: (M, M+2) [a, omega, V]
        dFp, dFp_jac = handle.force_derivatives(p, a)
        dmat = handle.matrix_derivatives(p, V)
        derivs = second_derivatives(prob, omega, V, dmat)
        if dmat is not None:
            Rp = prob._apply_real(derivs["W_p"], prob.split(a)).ravel()
        else:
            Rp = -dFp
        Jx = np.zeros((M + 1, M + 1))
        Jx[:M] = J[:, : M + 1]
        Jx[M, :M] = ph
        Bd = np.zeros((M + 2, M + 2))
        Bd[: M + 1, : M + 1] = Jx
        Bd[: M + 1, M + 1] = b
        Bd[M + 1, : M + 1] = c
        rhs = np.zeros(M + 2)
        rhs[-1] = 1.0
        vg = solve_dense(Bd, rhs.copy())
        wg = solve_dense(np.ascontiguousarray(Bd.T), rhs.copy())
        v, g = vg[: M + 1], vg[M + 1]
        w = wg[: M + 1]
        terms = fold_gradient_terms(prob, a, omega, V, v, derivs, None if dmat is not None else dFp_jac)
        dg = -(w[:M] @ terms)  # (M+3,)
        F = np.empty(M + 2)
        F[:M] = R * self._rfac
        F[M] = ph @ (a - self._aref)
        F[M + 1] = g
        Jf = np.zeros((M + 2, M + 3))
        Jf[:M, : M + 2] = J
        Jf[:M, M + 2] = Rp
        Jf[:M] *= self._rfac[:, None]
        Jf[M, :M] = ph
        Jf[M + 1] = dg
        Jf *= self._sc[None, :]
        return F, Jf, v, w, prob, cond

    def _newton(self, u0, ph, b, c, last_row, last_rhs):
        """Newton on [R; phase; g; last_row . zeta - last_rhs] = 0 (zeta = u / scale)."""
        M = self.handle.problem.size
        u = u0.copy()
        tol = self.opts["newton_tol"]
        prev = math.inf
        A = np.empty((M + 3, M + 3))
        for it in range(1, self.opts["max_newton"] + 1):
            F, Jf, v, w, prob, cond = self._system(u, ph, b, c)
            A[: M + 2] = Jf
            A[M + 2] = last_row
            rhs = np.concatenate([F, [last_row @ (u / self._sc) - last_rhs]])
            if not np.all(np.isfinite(rhs)):
                raise ConvergenceError("non-finite residual on the fold curve")
            dz = solve_dense(A.copy(), -rhs)
            nrm = float(np.max(np.abs(dz)))
            if it > 1 and nrm < tol:
                # the next step is below tol: this point is converged, and Jf, v, w are its own
                return u, it - 1, Jf, v, w
            u = u + dz * self._sc
            if not math.isfinite(nrm) or (it > 2 and nrm > 2 * prev) or u[M] <= 0:
                raise ConvergenceError(f"Newton diverged on the fold curve (step {nrm:.3g} after {it} iterations)")
            if nrm < tol:
                F, Jf, v, w, prob, cond = self._system(u, ph, b, c)
                return u, it, Jf, v, w
            prev = nrm
        raise ConvergenceError(f"Newton did not converge on the fold curve in {self.opts['max_newton']} iterations "
                               f"(last step {prev:.3g})")

    def _tangent(self, Jf, t_prev):
        M3 = Jf.shape[1]
        A = np.vstack([Jf, t_prev[None, :]])
        rhs = np.zeros(M3)
        rhs[-1] = 1.0
        t = solve_dense(A, rhs)
        return t / np.linalg.norm(t)

    def _make_point(self, st: _FState, kind="regular") -> CurvePoint:
        prob = self.handle.at(st.u[-1])
        M = prob.size
        a = prob.split(st.u[:M]).copy()
        cond = prob.condense(st.u[M], st.u[M + 1])
        states = prob.full_state(a, cond)
        return CurvePoint(p=float(st.u[M + 2]), V=float(st.u[M + 1]), omega=float(st.u[M]), coefficients=a,
                          states=states, kind=kind, s=st.s)

    def _correct(self, prev: _FState, sigma: float, fix_p: float | None = None) -> _FState:
        M = self.handle.problem.size
        zeta_prev = prev.u / self._sc
        u_pred = (zeta_prev + sigma * prev.t) * self._sc
        hist = self._states[-4:]
        if fix_p is None and len(hist) == 4 and hist[-1] is prev:
            # cubic predictor through the last four points (as the one-parameter solver's)
            ext = lagrange_extrapolate([h.s for h in hist], [h.u for h in hist], prev.s + sigma)
            if ext is not None and np.max(np.abs((ext - u_pred) / self._sc)) < 0.1 * sigma:
                u_pred = ext
        self._aref = prev.u[:M]
        ph = self._phase_row(prev.u[:M])
        b = prev.w / np.linalg.norm(prev.w)
        c = prev.v / np.linalg.norm(prev.v)
        if fix_p is None:
            row, rhs = prev.t, float(prev.t @ zeta_prev) + sigma
        else:
            row = np.zeros(M + 3)
            row[M + 2] = 1.0
            rhs = fix_p / self._sc[M + 2]
            u_pred[M + 2] = fix_p
        u, it, Jf, v, w = self._newton(u_pred, ph, b, c, row, rhs)
        if fix_p is None and sigma > 0:
            # a corrector that moved far from its predictor may have jumped to another fold sheet
            # passing close by (seen next to the rig's cusp in Ka2): reject, the step is halved
            jump = float(np.max(np.abs((u - u_pred) / self._sc)))
            if jump > 0.25 * sigma + 1e-9:
                raise ConvergenceError(f"corrector moved {jump:.3g} from its predictor for a step of {sigma:.3g}")
        t = self._tangent(Jf, prev.t)
        return _FState(u, t, prev.s + sigma, it, v, w)

    def _start(self) -> _FState:
        a, omega, V = self._start_guess
        prob = self.handle.at(self.p_from)
        M = prob.size
        a = np.asarray(a, dtype=float).reshape(-1)
        if a.size != M:
            raise ParameterError(f"start coefficients have {a.size} entries, the problem at H = {prob.harmonics} needs {M}")
        self._setup_scales(prob.split(a), omega, V)
        u0 = np.concatenate([a, [omega, V, self.p_from]])
        # null vectors of J_x at the start fold from its SVD
        R, J, cond, dF = prob.residual(a, omega, V)
        ph = self._phase_row(a)
        Jx = np.zeros((M + 1, M + 1))
        Jx[:M] = J[:, : M + 1]
        Jx[M, :M] = ph
        U, S, Vt = np.linalg.svd(Jx)
        b, c = U[:, -1], Vt[-1]
        self._aref = a.copy()
        row = np.zeros(M + 3)
        row[M + 2] = 1.0
        u, it, Jf, v, w = self._newton(u0, ph, b, c, row, self.p_from / self._sc[M + 2])
        # initial tangent: the null vector of Jf, oriented towards p_to
        _, _, Vt2 = np.linalg.svd(Jf)
        t = Vt2[-1]
        if np.sign(t[M + 2]) != np.sign(self.p_to - self.p_from):
            t = -t
        t = self._tangent(Jf, t)
        return _FState(u, t, 0.0, it, v, w)

    # ------------------------------------------------------------------- run
    def run(self) -> BoundaryCurve:
        for _ in self:
            pass
        return self.curve

    def __iter__(self):
        t0 = time.perf_counter()
        try:
            yield from self._iterate()
        finally:
            self.curve.wall_time_s = time.perf_counter() - t0

    def _emit(self, pt, st=None):
        if st is not None:
            self._states.append(st)
        self.curve.points.append(pt)
        if self.progress is not None:
            self.progress(curve_fraction(pt.p, self.p_from, self.p_to),
                          f"fold curve: {len(self.curve.points)} points, {self.param} = {pt.p:.6g}, V = {pt.V:.6g} m/s")
        return pt

    def _a1(self, st):
        M = self.handle.problem.size
        a = self.handle.problem.split(st.u[:M])
        return float(np.max(np.hypot(a[1], a[2])))

    def _iterate(self):
        o = self.opts
        cv = self.curve
        M = self.handle.problem.size
        try:
            st = self._start()
        except ConvergenceError as exc:
            cv.status, cv.message = "failed", f"no fold converged at {self.param} = {self.p_from:g}: {exc}"
            return
        yield self._emit(self._make_point(st, "start"), st)
        ds = o["step"]
        direction = np.sign(self.p_to - self.p_from)
        while True:
            if self._cancel or is_cancelled(self._cancel_cb):
                cv.status, cv.message = "cancelled", f"cancelled after {len(cv.points)} points"
                return
            if len(cv.points) >= o["max_points"]:
                cv.status, cv.message = "max points", f"point budget of {o['max_points']} reached"
                return
            try:
                new = self._correct(st, ds)
                ok = float(new.t @ st.t) >= o["cos_max"] or ds <= o["min_step"] * 1.0000001
            except (ConvergenceError, ParameterError):  # no convergence, or a trial value outside the parameter's domain
                new, ok = None, False
                if (st.u[M + 2] + ds * st.t[M + 2] * self._sc[M + 2] - self.p_to) * direction >= 0:
                    try:  # the step ends beyond p_to, where the model may not exist (a stiffness below 0): land on p_to
                        end = self._correct(st, ds, fix_p=self.p_to)
                    except (ConvergenceError, ParameterError):
                        end = None
                    if end is not None:
                        yield self._emit(self._make_point(end, "end"), end)
                        cv.status, cv.message = "to reached", f"reached {self.param} = {self.p_to:g}"
                        return
            if not ok:
                ds *= 0.5
                if ds < o["min_step"]:
                    cv.status = "failed"
                    cv.message = (f"corrector failed with the smallest step {o['min_step']:g} at {self.param} = "
                                  f"{st.u[M + 2]:.8g}, V = {st.u[M + 1]:.8g} m/s after {len(cv.points)} points")
                    return
                continue
            ds_next = ds * (1.6 if new.iters <= 2 else 1.2 if new.iters <= 3 else 0.6 if new.iters >= 5 else 1.0)
            ds_next = min(max(ds_next, o["min_step"]), o["max_step"])
            p_old, p_new = st.u[M + 2], new.u[M + 2]
            # the end of the parameter interval inside the step: land on p_to exactly
            if (p_new - self.p_to) * direction >= 0 and (p_old - self.p_to) * direction < 0:
                try:
                    end = self._correct(st, ds, fix_p=self.p_to)
                    yield self._emit(self._make_point(end, "end"), end)
                    cv.status, cv.message = "to reached", f"reached {self.param} = {self.p_to:g}"
                except (ConvergenceError, ParameterError) as exc:
                    cv.status, cv.message = "failed", f"could not land on {self.param} = {self.p_to:g}: {exc}"
                return
            # a turning point of the curve in p: two folds of one branch merge (a cusp)
            if np.sign(st.t[M + 2]) != np.sign(new.t[M + 2]) and st.t[M + 2] != 0:
                cusp = self._refine(st, ds, lambda s_: s_.t[M + 2], st.t[M + 2], new.t[M + 2])
                if cusp is not None:
                    cpt = self._make_point(cusp, "cusp")
                    cv.special_points.append(self._special("cusp", cpt))
                    yield self._emit(cpt)
            pt = self._make_point(new)
            yield self._emit(pt, new)
            if (p_new - self.p_from) * direction < 0 and (p_old - self.p_from) * direction >= 0 and len(cv.points) > 2:
                cv.status, cv.message = "from reached", (f"the curve turned back and left the interval at "
                                                         f"{self.param} = {self.p_from:g}")
                return
            if not (o["v_min"] <= pt.V <= o["v_max"]):
                cv.status, cv.message = "speed range left", f"V = {pt.V:.6g} m/s left [{o['v_min']:g}, {o['v_max']:g}]"
                return
            if self._a1(new) < o["bautin_ratio"] * self.a_start:
                bt = bautin_from_fold_curve(cv)
                if bt is not None:
                    cv.special_points.append({"kind": "bautin", self.param: bt[0], "V": bt[1], "omega": bt[2],
                                              "method": "fold-curve extrapolation a1^2 -> 0"})
                cv.status = "bautin"
                cv.message = (f"the fold amplitude fell to {self._a1(new):.3g} ({o['bautin_ratio']:g} of the start): "
                              f"the fold curve meets the Hopf curve at a Bautin point near {self.param} = "
                              f"{(bt[0] if bt else p_new):.8g}")
                return
            st, ds = new, ds_next

    def _special(self, kind, pt):
        d = {"kind": kind, self.param: pt.p, "V": pt.V, "omega": pt.omega}
        meas = signal_measures(pt.states, len(self.system.dofs))
        for j, dof in enumerate(self.system.dofs):
            d[f"a1_{dof}"] = float(meas["a1"][j])
        return d

    def _refine(self, st, ds, g, g0, g1, tol=1e-10):
        br = IllinoisBracket(0.0, ds, g0, g1)
        best = None
        for _ in range(60):
            sigma = br.trial()
            try:
                cand = self._correct(st, sigma)
            except (ConvergenceError, ParameterError):
                break
            gv = g(cand)
            best = cand
            if abs(gv) < tol or br.width < 1e-14:
                break
            br.update(sigma, gv)
        return best


def bautin_from_fold_curve(curve: BoundaryCurve, n_fit: int = 4):
    """``(p, V, omega)`` of the Bautin point the fold curve runs into, or None.

    Near a Bautin point the fold's first-harmonic amplitude obeys ``a1^2 ~ (p - p_B)`` and
    ``V - V_B ~ a1^2`` (normal form ``dr/dt = r (beta + l1 r^2 + l2 r^4)``: fold at
    ``r^2 = -l1 / (2 l2)``); p, V and omega of the last ``n_fit`` points are fitted as
    polynomials of degree ``n_fit - 1`` in ``a1^2`` and evaluated at ``a1^2 = 0``.
    """
    pts = [q for q in curve.points if q.coefficients is not None][-n_fit:]
    if len(pts) < 3:
        return None
    x = np.array([float(np.max(np.hypot(q.coefficients[1], q.coefficients[2]))) ** 2 for q in pts])
    deg = len(pts) - 1
    out = []
    for vals in ([q.p for q in pts], [q.V for q in pts], [q.omega for q in pts]):
        c = np.polyfit(x / x.max(), np.asarray(vals), deg)
        out.append(float(np.polyval(c, 0.0)))
    return tuple(out)


def fold_curve(system, param: str, p_from: float, p_to: float, harmonics: int = HARMONICS, **options) -> BoundaryCurve:
    """Continue fold ``fold_index`` (option, default 0) of the branch at ``param = p_from`` towards ``p_to``."""
    return FoldCurveContinuation(system, param, p_from, p_to, harmonics, **options).run()
