"""The one switch that turns every compiled kernel off, for comparisons with the pure-Python paths (which stay the
reference): ``FLUTTERLAB_PURE_PYTHON=1`` (or ``true``, ``yes``) in the environment before flutterlab is imported."""

from __future__ import annotations

import os

__all__ = ["PURE_PYTHON"]

#: whether the compiled kernels are turned off (read once, at import)
PURE_PYTHON = os.environ.get("FLUTTERLAB_PURE_PYTHON", "") in ("1", "true", "yes")
