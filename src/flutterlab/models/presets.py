"""Built-in models addressable by name, and :func:`get_model`."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from ..errors import ParameterError
from .aerofoil import r1_freeplay_preset, r1_preset, rig_preset
from .system import System

_PRESETS: dict[str, Callable[..., System]] = {}


def register_preset(name: str, factory: Callable[..., System]) -> None:
    """Register a model factory under ``name`` (factories take parameter overrides)."""
    _PRESETS[name] = factory


for _n in ("rig-cfg1", "rig-cfg2", "rig-cfg1-lee", "rig-cfg2-lee"):
    register_preset(_n, lambda _n=_n, **kw: rig_preset(_n, lag=True, **kw))
    register_preset(f"{_n}-2dof", lambda _n=_n, **kw: rig_preset(_n, lag=False, **kw))
register_preset("aerofoil-r1", r1_preset)
register_preset("aerofoil-r1-freeplay", r1_freeplay_preset)


def _tr9_preset(**overrides: float) -> System:
    """The TR9 tiltrotor (:func:`flutterlab.models.tiltrotor.tr9_preset`), imported when first built."""
    from .tiltrotor import tr9_preset

    return tr9_preset(**overrides)


register_preset("tr9", _tr9_preset)


def list_presets() -> list[str]:
    """Names of the built-in models."""
    return sorted(_PRESETS)


def get_model(model: "str | Path | System", **overrides: float) -> System:
    """A :class:`System` from a preset name, ``example:NAME`` (a shipped model file), a TOML
    model-file path or a System.

    ``overrides`` replace named parameters (``Ka2=..., Ka3=...``); an unknown name
    raises :class:`ParameterError`.
    """
    if isinstance(model, System):
        return model.with_parameters(**overrides)
    key = str(model)
    if key.startswith("example:"):
        from .examples import example_path
        from .modelfile import load_model

        return load_model(example_path(key[len("example:"):])).with_parameters(**overrides)
    if key in _PRESETS:
        base = _PRESETS[key]()
        return base.with_parameters(**overrides)
    path = Path(key)
    if path.suffix.lower() == ".toml" or path.exists():
        from .modelfile import load_model

        return load_model(path).with_parameters(**overrides)
    raise ParameterError(f"unknown model {key!r}: not a preset ({', '.join(list_presets())}) nor a model file")
