"""Shipped example model files (``get_model("example:NAME")``, ``flutterlab flutter example:NAME``).

* ``lpw-airfoil``: the textbook 8-state pitch-plunge aerofoil (Lee, Price & Wong 1999), nondimensional.
* ``bristol-rig``: the Bristol flutter rig, configuration 1 with Lee's identified stiffness (SI).
* ``goland-modal``: a 50-mode Goland-type wing with GAFs tabulated at 8 reduced frequencies (SI).

Regenerate them with ``python -m flutterlab.models.examples.generate``.
"""

from __future__ import annotations

from pathlib import Path

from ...errors import ParameterError

HERE = Path(__file__).parent
EXAMPLES = ("lpw-airfoil", "bristol-rig", "goland-modal")

__all__ = ["EXAMPLES", "example_path", "list_examples"]


def list_examples() -> list[str]:
    return list(EXAMPLES)


def example_path(name: str) -> Path:
    """Path of the shipped model file ``name`` (one of :data:`EXAMPLES`)."""
    if name not in EXAMPLES:
        raise ParameterError(f"unknown example model {name!r}; examples: {', '.join(EXAMPLES)}")
    return HERE / f"{name}.toml"
