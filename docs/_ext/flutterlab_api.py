"""Sphinx extension: one API page per public module of flutterlab, generated when the build starts.

Every module under ``src/flutterlab`` whose dotted name has no part starting with ``_`` gets
``docs/api/<module>.rst`` (``automodule`` with its public members) and a line in
``docs/api/index.rst``, so a new module is documented without editing the docs.
"""

from __future__ import annotations

import pkgutil
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1]
API = DOCS / "api"


def public_modules() -> list[str]:
    import flutterlab

    names = ["flutterlab"]
    for m in pkgutil.walk_packages(flutterlab.__path__, "flutterlab."):
        if not any(p.startswith("_") for p in m.name.split(".")[1:]):
            names.append(m.name)
    return sorted(names)


def generate(app=None):
    API.mkdir(exist_ok=True)
    mods = public_modules()
    wanted = {f"{m}.rst" for m in mods} | {"index.rst"}
    for old in API.glob("*.rst"):
        if old.name not in wanted:
            old.unlink()
    import importlib

    for m in mods:
        title = f"``{m}``"
        # a package page documents what the package itself defines; what it re-exports from its
        # modules is documented on their pages (once, so cross-references are unambiguous)
        is_package = hasattr(importlib.import_module(m), "__path__")
        text = (f"{title}\n{'=' * len(title)}\n\n.. automodule:: {m}\n   :members:\n"
                + ("   :ignore-module-all:\n" if is_package else "") + "\n")
        path = API / f"{m}.rst"
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
    groups: dict[str, list[str]] = {}
    for m in mods:
        top = ".".join(m.split(".")[:2])
        groups.setdefault(top, []).append(m)
    lines = ["API reference", "=============", "",
             "Generated from the docstrings of every public module (a module or name starting with ``_``",
             "is private).  The engine (everything but ``flutterlab.ui``) never imports Panel, Bokeh,",
             "HoloViews or matplotlib; the app layer ``flutterlab.ui`` uses only the engine's public API.",
             "Units are SI throughout.", ""]
    for top, members in groups.items():
        lines += [f".. toctree::", f"   :maxdepth: 1", f"   :caption: {top}", ""]
        lines += [f"   {m}" for m in members]
        lines.append("")
    text = "\n".join(lines)
    index = API / "index.rst"
    if not index.exists() or index.read_text(encoding="utf-8") != text:
        index.write_text(text, encoding="utf-8")


def setup(app):
    app.connect("builder-inited", generate)
    return {"version": "1", "parallel_read_safe": True}
