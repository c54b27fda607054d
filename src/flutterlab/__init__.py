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
from .models import System, get_model, list_presets, load_model

__version__ = "0.1.0"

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
