"""Two-parameter stability boundaries: criticality of Hopf points (l1), fold curves and Hopf curves
in (p, V), Bautin and cusp points (over hbm / continuation / linear; design.md layers).

The names below are imported on first use (PEP 562), so that a command which needs only the
criticality of a Hopf point (``flutterlab continue``: :mod:`.lyapunov`) does not load the fold and
Hopf curve continuations with it.
"""

from importlib import import_module

#: public name -> the submodule that defines it
_WHERE = {
    "BoundaryCurve": "fold", "CurvePoint": "fold", "FoldCurveContinuation": "fold", "fold_curve": "fold",
    "bautin_from_fold_curve": "fold",
    "HopfCurveContinuation": "hopf", "hopf_curve": "hopf", "bautin_on_hopf_curve": "hopf",
    "HopfCriticality": "lyapunov", "flutter_criticality": "lyapunov", "hopf_criticality": "lyapunov",
    "lyapunov_coefficient": "lyapunov",
}

__all__ = list(_WHERE)


def __getattr__(name):
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
