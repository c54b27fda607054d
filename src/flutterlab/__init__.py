"""flutterlab: limit-cycle oscillations of nonlinear aeroelastic systems in the frequency domain.

Public API (engine; never imports Panel):

- :mod:`flutterlab.models`: :class:`System`, nonlinearities, presets, TOML model files.
- :mod:`flutterlab.linear`: eigen-analysis of Q(V), flutter and divergence speeds.
- :mod:`flutterlab.timedomain`: simulation, shooting, monodromy (the reference).
- :mod:`flutterlab.hbm`: Fourier basis, AFT, condensed harmonic-balance residual.
- :mod:`flutterlab.continuation`: pseudo-arclength continuation from the Hopf point.
- :mod:`flutterlab.stability`: Hill, Koopman-lift and time-domain Floquet multipliers.
"""

from .errors import (
    ConvergenceError,
    DataFileError,
    FlutterlabError,
    ModelFileError,
    NoHopfError,
    ParameterError,
    ShapeError,
)

__version__ = "0.1.0"

#: the names of :mod:`flutterlab.models` offered here, imported on first use (PEP 562): importing the package
#: itself loads no numpy, so that the command line can choose the BLAS threads before numpy starts them
_FROM_MODELS = ("System", "get_model", "list_presets", "load_model")


def __getattr__(name):
    if name in _FROM_MODELS:
        from . import models

        return getattr(models, name)
    raise AttributeError(f"module 'flutterlab' has no attribute {name!r}")

__all__ = [
    "ConvergenceError",
    "DataFileError",
    "FlutterlabError",
    "ModelFileError",
    "NoHopfError",
    "ParameterError",
    "ShapeError",
    "System",
    "get_model",
    "list_presets",
    "load_model",
    "__version__",
]
