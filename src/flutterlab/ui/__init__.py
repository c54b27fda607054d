"""Panel viewers over the flutterlab engine (the only layer that imports Panel).

- :class:`Explorer`: continuation explorer (bifurcation diagram, Floquet multipliers, time
  histories, root locus; several branches kept for comparison; CSV/PNG/HTML export).
- :class:`ModelPicker`: presets and uploaded TOML model files (validated, size-limited, data only).
- :class:`IdentifyViewer`, :class:`IterationViewer`, :class:`SelectionViewer`: identification
  set-up and run, the IDB/PIDB iteration pane, model selection.
- :func:`create_app`: one session's page; :func:`flutterlab.ui.serve.serve` serves it.

Every viewer is a ``param.Parameterized``: set its parameters from Python (tests, notebooks) or
through its widgets (``pn.panel(viewer)``).  Heavy work runs in a per-session worker thread and
reaches the page through the session's document.
"""

from .explorer import Explorer
from .picker import ModelPicker

__all__ = ["Explorer", "ModelPicker", "IdentifyViewer", "IterationViewer", "SelectionViewer", "create_app"]


def __getattr__(name):
    if name in ("IdentifyViewer", "IterationViewer", "SelectionViewer"):
        from . import identify

        return getattr(identify, name)
    if name == "create_app":
        from .app import create_app

        return create_app
    raise AttributeError(name)
