"""Hopf curves (the flutter boundary V_F(p)) from the linear eigenproblem, with l1 and Bautin points.

Unknowns ``(V, p)``; equation ``Re psi(V, p) = 0`` for the critical eigenvalue ``psi`` of the
linearisation ``A(V; p) = Q(V; p) + q_n Df(0) E_v`` (thesis Eq 3.5), tracked by continuity.
Gradient by first-order eigenvalue perturbation ``dpsi/dtheta = w^H (dA/dtheta) v / (w^H v)``
(``dA/dV`` from the model; ``dA/dp`` a central difference of the rebuilt model).  Pseudo-arclength
in ``(V / V_0, p / p_scale)``, so the curve is followed through turning points in p.

At every point the first Lyapunov coefficient ``l1`` (:mod:`flutterlab.boundaries.lyapunov`) gives
the criticality; a sign change of ``l1`` between two points is a Bautin (generalised Hopf) point,
refined by the Illinois method on the arclength to ``|dp| < 1e-12 p_scale``.

Ends with a reason: ``to reached`` (last point corrected onto p = B), ``frequency to zero`` (the
pair meets the real axis: a Bogdanov-Takens-like end), ``max points`` or ``failed``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .._cancel import is_cancelled
from .._roots import IllinoisBracket
from ..errors import ConvergenceError, NoHopfError, ParameterError, check_finite
from ..linear import eig_left_right, linear_analysis
from .fold import BoundaryCurve, CurvePoint, curve_fraction
from .lyapunov import criticality_label, lyapunov_coefficient, nonlinear_derivatives

__all__ = ["HopfCurveContinuation", "hopf_curve", "bautin_on_hopf_curve"]


class HopfCurveContinuation:
    """Continuation of the flutter (Hopf) point ``hopf_index`` of ``system`` at ``p_from`` towards ``p_to``."""

    def __init__(self, system, param: str, p_from: float, p_to: float, hopf_index: int = 0,
                 v_min: float = 0.0, v_max: float = 100.0, step: float = 0.02, max_step: float = 0.05,
                 min_step: float = 1e-9, max_points: int = 500, progress=None, start=None, cancel=None):
        self.p_from, self.p_to = check_finite("from", p_from), check_finite("to", p_to)
        if self.p_from == self.p_to:
            raise ParameterError(f"--from and --to must differ (both {p_from:g})")
        if param not in system.parameters:
            raise ParameterError(f"unknown parameter {param!r} for model {system.name!r}; known: "
                                 f"{', '.join(sorted(system.parameters))}")
        self.system, self.param = system, param
        self.v_min, self.v_max = check_finite("v_min", v_min), check_finite("v_max", v_max)
        self.step, self.max_step, self.min_step = step, max_step, min_step
        self.max_points = int(max_points)
        self.hopf_index = int(hopf_index)
        self.progress = progress  # progress(fraction, message) after every point (flutterlab.progress)
        self._cancel = cancel  # cancel() -> bool (or an Event), asked before every step
        self._start_guess = start
        self._cache = {}
        self.curve = BoundaryCurve("hopf", param, system.name, tuple(system.dofs), None,
                                   parameters=dict(system.parameters))
        self._has_nl = system.n_nonlinear > 0

    # ---------------------------------------------------------------- model at p
    def _sys(self, p):
        p = float(p)
        s = self._cache.get(p)
        if s is None:
            if len(self._cache) > 16:
                self._cache.clear()
            s = self.system if p == self.system.parameters[self.param] else self.system.with_parameters(**{self.param: p})
            self._cache[p] = s
        return s

    def _A(self, V, p):
        s = self._sys(p)
        A = np.array(s.Q(V), dtype=float)
        if self._has_nl:
            D1 = nonlinear_derivatives(s)[0]
            if np.any(D1):
                A[:, s.nl_state_index] += s.q_n(V) @ D1
        return A

    def _eig(self, V, p, target):
        w, vl, vr = eig_left_right(self._A(V, p))
        k = int(np.argmin(np.abs(w - target)))
        return complex(w[k]), vr[:, k], vl[:, k]

    def _grad(self, V, p, target):
        lam, vr, vl = self._eig(V, p, target)
        den = np.vdot(vl, vr)
        hV = 1e-6 * max(1.0, abs(V))
        hp = 1e-6 * max(1.0, abs(p))
        dAV = (self._A(V + hV, p) - self._A(V - hV, p)) / (2 * hV)
        try:
            dAp = (self._A(V, p + hp) - self._A(V, p - hp)) / (2 * hp)
        except ParameterError:  # p within hp of the end of its domain (a stiffness at 0): one-sided
            try:
                dAp = (self._A(V, p + hp) - self._A(V, p)) / hp
            except ParameterError:
                dAp = (self._A(V, p) - self._A(V, p - hp)) / hp
        dV = np.vdot(vl, dAV @ vr) / den
        dp = np.vdot(vl, dAp @ vr) / den
        return lam, np.array([dV.real, dp.real])

    # ---------------------------------------------------------------- Newton
    def _correct(self, zprev, t, sigma, target, fix_p=None):
        sc = self._sc
        z = (zprev / sc + sigma * t) * sc
        if fix_p is not None:
            z[1] = fix_p
        for it in range(30):
            lam, g = self._grad(z[0], z[1], target)
            if fix_p is None:
                F = np.array([lam.real, t @ (z / sc - zprev / sc) - sigma])
                J = np.array([g * sc, t])
            else:
                F = np.array([lam.real, z[1] - fix_p])
                J = np.array([g * sc, [0.0, sc[1]]])
            try:
                dz = np.linalg.solve(J, -F)
            except np.linalg.LinAlgError:
                raise ConvergenceError("singular Hopf-curve Newton matrix") from None
            z = z + dz * sc
            target = complex(0.0, lam.imag)
            if np.max(np.abs(dz)) < 1e-13:
                lam, g = self._grad(z[0], z[1], target)
                tg = np.array([-g[1] * sc[1], g[0] * sc[0]])
                tg /= np.linalg.norm(tg)
                if tg @ t < 0:
                    tg = -tg
                return z, lam, tg
        raise ConvergenceError(f"Hopf-curve Newton did not converge at {self.param} = {z[1]:.8g}")

    def _point(self, z, lam, kind="regular", s=0.0):
        sysp = self._sys(z[1])
        l1, crit = float("nan"), ""
        if self._has_nl and lam.imag > 0:
            try:
                l1, scale, *_ = lyapunov_coefficient(sysp, z[0], lam.imag)
                crit = criticality_label(l1, scale)
            except ParameterError:
                crit = "degenerate"
        return CurvePoint(p=float(z[1]), V=float(z[0]), omega=float(lam.imag), l1=l1, criticality=crit, kind=kind, s=s)

    def run(self) -> BoundaryCurve:
        t0 = time.perf_counter()
        try:
            self._run()
        finally:
            self.curve.wall_time_s = time.perf_counter() - t0
        return self.curve

    def __iter__(self):  # the app iterates curves; a Hopf curve is cheap enough to compute at once
        self.run()
        yield from self.curve.points

    def _run(self):
        cv = self.curve
        s0 = self._sys(self.p_from)
        if self._start_guess is None:
            la = linear_analysis(s0, self.v_min, self.v_max)
            fl = la.flutter
            if not fl:
                raise NoHopfError(f"no flutter (Hopf) point of {s0.name!r} in [{self.v_min:g}, {self.v_max:g}] m/s "
                                  f"at {self.param} = {self.p_from:g}")
            if not 0 <= self.hopf_index < len(fl):
                raise ParameterError(f"Hopf index {self.hopf_index} out of range: {len(fl)} flutter point(s)")
            V0, w0 = fl[self.hopf_index].V, fl[self.hopf_index].omega
        else:
            V0, w0 = self._start_guess
        pscale = max(abs(self.p_from), abs(self.p_to - self.p_from), 1e-12)
        self._sc = np.array([max(abs(V0), 1e-6), pscale])
        target = complex(0.0, w0)
        lam, g = self._grad(V0, self.p_from, target)
        t = np.array([-g[1] * self._sc[1], g[0] * self._sc[0]])
        t /= np.linalg.norm(t)
        if np.sign(t[1]) != np.sign(self.p_to - self.p_from):
            t = -t
        z, lam, t = self._correct(np.array([V0, self.p_from]), t, 0.0, target, fix_p=self.p_from)
        if np.sign(t[1]) != np.sign(self.p_to - self.p_from) and t[1] != 0:
            t = -t
        pt = self._point(z, lam, "start")
        cv.points.append(pt)
        direction = np.sign(self.p_to - self.p_from)
        ds, s = self.step, 0.0
        while True:
            if is_cancelled(self._cancel):
                cv.status, cv.message = "cancelled", f"cancelled after {len(cv.points)} points"
                return
            if len(cv.points) >= self.max_points:
                cv.status, cv.message = "max points", f"point budget of {self.max_points} reached"
                return
            try:
                zn, lamn, tn = self._correct(z, t, ds, complex(0.0, lam.imag))
                ok = tn @ t > math.cos(math.radians(20)) and abs(lamn.imag - lam.imag) < 0.2 * max(lam.imag, 1e-9)
            except (ConvergenceError, ParameterError):  # no convergence, or a trial value outside the parameter's domain
                ok = False
                if (z[1] + ds * t[1] * self._sc[1] - self.p_to) * direction >= 0:
                    try:  # the step ends beyond p_to, where the model may not exist (a stiffness below 0): land on p_to
                        zn, lamn, tn = self._correct(z, t, ds, complex(0.0, lam.imag), fix_p=self.p_to)
                        ok = abs(lamn.imag - lam.imag) < 0.2 * max(lam.imag, 1e-9)
                    except (ConvergenceError, ParameterError):
                        pass
            if not ok:
                ds *= 0.5
                if ds < self.min_step:
                    cv.status, cv.message = "failed", (f"Hopf-curve corrector failed at {self.param} = {z[1]:.8g}, "
                                                       f"V = {z[0]:.8g} m/s")
                    return
                continue
            if (zn[1] - self.p_to) * direction >= 0:
                try:
                    zn, lamn, tn = self._correct(z, t, ds, complex(0.0, lam.imag), fix_p=self.p_to)
                except (ConvergenceError, ParameterError) as exc:
                    cv.status, cv.message = "failed", f"could not land on {self.param} = {self.p_to:g}: {exc}"
                    return
                end = True
            else:
                end = False
            s += ds
            ptn = self._point(zn, lamn, "end" if end else "regular", s)
            if pt.criticality in ("subcritical", "supercritical") and ptn.criticality in ("subcritical", "supercritical") \
                    and pt.criticality != ptn.criticality:
                bt = self._refine_bautin(z, t, ds if not end else None, lam, pt.l1, ptn.l1, zn)
                if bt is not None:
                    cv.points.append(bt)
                    cv.special_points.append({"kind": "bautin", self.param: bt.p, "V": bt.V, "omega": bt.omega,
                                              "l1": bt.l1, "method": "zero of l1 along the Hopf curve"})
            cv.points.append(ptn)
            if self.progress is not None:
                self.progress(curve_fraction(ptn.p, self.p_from, self.p_to),
                              f"Hopf curve: {len(cv.points)} points, {self.param} = {ptn.p:.6g}, V = {ptn.V:.6g} m/s")
            if end:
                cv.status, cv.message = "to reached", f"reached {self.param} = {self.p_to:g}"
                return
            if lamn.imag < 1e-6 * max(1.0, w0):
                cv.status, cv.message = "frequency to zero", f"the flutter frequency fell to zero at {self.param} = {zn[1]:.8g}"
                return
            if not (self.v_min <= zn[0] <= self.v_max):
                cv.status, cv.message = "speed range left", f"V = {zn[0]:.6g} m/s left [{self.v_min:g}, {self.v_max:g}]"
                return
            z, lam, t, pt = zn, lamn, tn, ptn
            ds = min(ds * 1.5, self.max_step)

    def _refine_bautin(self, z, t, ds, lam, l1a, l1b, zb):
        """Illinois on the arclength (or on p when the step landed on p_to) for l1 = 0."""
        def at(sig):
            if ds is None:
                pz = z[1] + sig * (zb[1] - z[1])
                zz, ll, _ = self._correct(z, t, 0.0, complex(0.0, lam.imag), fix_p=pz)
            else:
                zz, ll, _ = self._correct(z, t, sig, complex(0.0, lam.imag))
            l1, *_ = lyapunov_coefficient(self._sys(zz[1]), zz[0], ll.imag)
            return zz, ll, l1

        br = IllinoisBracket(0.0, (1.0 if ds is None else ds), l1a, l1b)
        best = None
        for _ in range(80):
            sig = br.trial()
            try:
                zz, ll, g = at(sig)
            except (ConvergenceError, ParameterError):
                return None
            best = (zz, ll, g)
            if g == 0 or abs(br.width) < 1e-13 * max(1.0, br.hi):
                break
            br.update(sig, g)
            if abs(g) < 1e-12 * max(abs(l1a), abs(l1b)):
                break
        zz, ll, g = best
        pt = CurvePoint(p=float(zz[1]), V=float(zz[0]), omega=float(ll.imag), l1=float(g), criticality="degenerate",
                        kind="bautin")
        return pt


def hopf_curve(system, param: str, p_from: float, p_to: float, **options) -> BoundaryCurve:
    """The flutter boundary V_F(param) from ``p_from`` to ``p_to`` with l1 and Bautin points."""
    return HopfCurveContinuation(system, param, p_from, p_to, **options).run()


def bautin_on_hopf_curve(system, param: str, p_from: float, p_to: float, **options):
    """The Bautin special points (dicts) of the Hopf curve between ``p_from`` and ``p_to``."""
    return [sp for sp in hopf_curve(system, param, p_from, p_to, **options).special_points if sp["kind"] == "bautin"]


def refine_bautin(system, param: str, p_guess: float, V_guess: float, omega_guess: float, width: float = 0.05,
                  v_min: float = 0.0, v_max: float = 100.0):
    """The Bautin point (zero of l1 on the Hopf curve) nearest ``p_guess``, or None.

    Follows the Hopf curve through ``(V_guess, omega_guess)`` over ``p_guess +- width * max(|p_guess|, 1)``
    and returns its Bautin special point (dict) closest to ``p_guess``.
    """
    h = width * max(abs(p_guess), 1.0)
    best = None
    for a, b in ((p_guess - h, p_guess + h),):
        try:
            sysa = system.with_parameters(**{param: p_guess})
            hc = HopfCurveContinuation(sysa, param, p_guess, a, v_min=v_min, v_max=v_max, start=(V_guess, omega_guess))
            lo = hc.run()
            start = (lo.points[-1].V, lo.points[-1].omega)
            sysb = system.with_parameters(**{param: lo.points[-1].p})
            cv = HopfCurveContinuation(sysb, param, lo.points[-1].p, b, v_min=v_min, v_max=v_max, start=start).run()
        except (ConvergenceError, ParameterError, NoHopfError):
            return None
        for sp in cv.special_points:
            if sp["kind"] == "bautin" and (best is None or abs(sp[param] - p_guess) < abs(best[param] - p_guess)):
                best = sp
    return best
