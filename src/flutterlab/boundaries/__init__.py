"""Two-parameter stability boundaries: criticality of Hopf points (l1), fold curves and Hopf curves
in (p, V), Bautin and cusp points (over hbm / continuation / linear; design.md layers)."""

from .fold import BoundaryCurve, CurvePoint, FoldCurveContinuation, bautin_from_fold_curve, fold_curve
from .hopf import HopfCurveContinuation, bautin_on_hopf_curve, hopf_curve
from .lyapunov import HopfCriticality, flutter_criticality, hopf_criticality, lyapunov_coefficient

__all__ = ["BoundaryCurve", "CurvePoint", "FoldCurveContinuation", "fold_curve", "bautin_from_fold_curve",
           "HopfCurveContinuation", "hopf_curve", "bautin_on_hopf_curve",
           "HopfCriticality", "flutter_criticality", "hopf_criticality", "lyapunov_coefficient"]
