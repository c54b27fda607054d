"""Harmonic-convergence study: fold speeds and amplitudes against the harmonic order H (thesis §3.4).

For each H the branch is continued from the Hopf point and the quantities a user checks
convergence on are collected: the fold (turning-point) speeds, and at given speeds the
amplitudes of every LCO there (stable and unstable), plus the time per run.  The differences
to the largest H show at which order the diagram has converged.
"""

from __future__ import annotations

from dataclasses import dataclass, field


from .solver import Continuation

__all__ = ["ConvergenceStudy", "harmonic_convergence"]


@dataclass
class ConvergenceStudy:
    """Rows, one per harmonic order: ``harmonics``, ``folds`` (list of V in m/s), ``amplitudes``
    ``{V: [(amp per DoF..., stable), ...]}`` and ``wall_time_s``."""

    model: str
    dof: str
    speeds: list
    rows: list = field(default_factory=list)

    def table(self) -> dict[str, list]:
        """Columns: H, first fold V, its change to the finest H, amplitude of ``dof`` on each LCO at each speed."""
        ref = self.rows[-1]
        cols: dict[str, list] = {"H": [], "fold_V": [], "fold_dV": [], "wall_time_s": []}
        for r in self.rows:
            cols["H"].append(r["harmonics"])
            f = r["folds"][0] if r["folds"] else float("nan")
            fr = ref["folds"][0] if ref["folds"] else float("nan")
            cols["fold_V"].append(f)
            cols["fold_dV"].append(f - fr)
            cols["wall_time_s"].append(r["wall_time_s"])
            for V in self.speeds:
                for j, (amp, stable) in enumerate(r["amplitudes"][V]):
                    cols.setdefault(f"amp_{self.dof}@{V:g}#{j}", []).append(amp)
        width = len(cols["H"])
        return {k: v for k, v in cols.items() if len(v) == width}

    def readable_table(self, unit: str = "") -> tuple[dict, dict]:
        """``(columns, units)``: :meth:`table` with names that say their unit, for CSV files.

        ``H``; ``fold_V_m_s`` (first fold speed, m/s); ``fold_dV_m_s`` (its change to the largest H,
        m/s); ``wall_time_s``; ``amp_<dof>_<unit>_at_<V>_m_s_lco<j>`` (half peak-to-peak amplitude of
        the j-th LCO at speed V, counted from the smallest amplitude, in ``unit``, the DoF's unit).
        ``units`` maps each column to its unit."""
        u = unit or "1"
        out, units = {}, {}
        base = {"H": ("H", "1"), "fold_V": ("fold_V_m_s", "m/s"), "fold_dV": ("fold_dV_m_s", "m/s"),
                "wall_time_s": ("wall_time_s", "s")}
        for k, v in self.table().items():
            if k in base:
                name, un = base[k]
            else:  # amp_<dof>@<V>#<j>
                head, rest = k.split("@", 1)
                V, j = rest.split("#")
                name = f"{head}_{unit + '_' if unit else ''}at_{V.replace('.', 'p')}_m_s_lco{int(j) + 1}"
                un = u
            out[name], units[name] = v, un
        return out, units


def harmonic_convergence(system, harmonics=(1, 2, 3, 4, 5, 6, 8, 10, 12), speeds=(), dof=None,
                         stability="none", **options) -> ConvergenceStudy:
    """Continue ``system`` at each H in ``harmonics``; collect folds and amplitudes at ``speeds`` (m/s)."""
    dof = dof or system.nonlinear_dofs[0]
    j = system.dofs.index(dof)
    study = ConvergenceStudy(system.name, dof, list(speeds))
    for H in harmonics:
        cont = Continuation(system, H, stability, **options)
        br = cont.run()
        amps = {}
        for V in speeds:
            pts = sorted(cont.points_at_speed(V), key=lambda p: p.measures["amp"][j])
            amps[V] = [(float(p.measures["amp"][j]), p.stable) for p in pts]
        study.rows.append({"harmonics": H, "folds": [f["V"] for f in br.folds], "amplitudes": amps,
                           "wall_time_s": br.wall_time_s, "n_points": len(br), "status": br.status})
    return study
