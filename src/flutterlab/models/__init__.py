"""Models: the general :class:`System`, nonlinearities, presets and model files."""

from .nonlinearity import Freeplay, Nonlinearity, Polynomial, UserNonlinearity
from .presets import get_model, list_presets, register_preset
from .system import System
from .modelfile import load_model, loads_model, dumps_model

__all__ = [
    "Freeplay", "Nonlinearity", "Polynomial", "UserNonlinearity", "System",
    "get_model", "list_presets", "register_preset", "load_model", "loads_model", "dumps_model",
]
