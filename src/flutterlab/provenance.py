"""Provenance of the files flutterlab writes: version, command and creation time.

Every ``summary.json`` (and every JSON sidecar of a CSV) carries :func:`provenance`:
``flutterlab_version``, ``command`` (the ``flutterlab ...`` command line that made it, or
``"python: <script>"`` when it came from the library) and ``created`` (UTC, ISO 8601).
"""

from __future__ import annotations

import shlex
import sys
from datetime import datetime, timezone

__all__ = ["provenance", "set_command", "current_command", "stamp"]

_COMMAND: str | None = None


def set_command(argv) -> None:
    """Record the command line of this process (``argv`` without the program name)."""
    global _COMMAND
    _COMMAND = "flutterlab " + shlex.join(str(a) for a in argv) if argv is not None else None


def current_command() -> str:
    """The recorded ``flutterlab ...`` command line, else ``python: <script>``."""
    if _COMMAND is not None:
        return _COMMAND
    return "python: " + (sys.argv[0] if sys.argv and sys.argv[0] else "<interactive>")


def provenance(command: str | None = None) -> dict:
    """``{"flutterlab_version", "command", "created"}`` for a file written now."""
    from . import __version__

    return {"flutterlab_version": __version__, "command": command or current_command(),
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def stamp(record: dict, command: str | None = None) -> dict:
    """``record`` with the provenance keys first (existing keys of ``record`` win)."""
    out = provenance(command)
    out.update(record)
    return out
