"""Guards of the engine's structure (issue #11, item 5).

* Importing every module of the engine (all of ``src/flutterlab`` except ``ui/``) loads none of the app's
  libraries (panel, bokeh, holoviews, param), checked in a fresh interpreter.
* The import graph follows the README's "Layers" table: every import (module-level or inside a
  function) goes from a module to one of the same or a lower layer.  The imports that still point
  upward are listed in :data:`KNOWN_UPWARD` with their file and line; a new one fails the test, and so
  does a listed one that has gone (remove it from the list).
"""

from __future__ import annotations

import ast
import json
import os
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
PKG = SRC / "flutterlab"

#: the app's libraries: no engine module may load them on import
APP_LIBRARIES = ("panel", "bokeh", "holoviews", "param")

#: imports that go to a higher layer today, as (importing module, imported module): where they are and
#: what the move is.  Remove an entry when its import is moved.
KNOWN_UPWARD: set[tuple[str, str]] = set()  # none left (issue #11)


# --------------------------------------------------------------------------- the engine's modules
def engine_modules() -> list[str]:
    """Every module of the engine (``flutterlab`` and its subpackages except ``flutterlab.ui``), found
    with :mod:`pkgutil` without importing anything."""
    out = ["flutterlab"]

    def walk(path: Path, prefix: str):
        for info in pkgutil.iter_modules([str(path)], prefix):
            if info.name == "flutterlab.ui" or info.name.endswith(".__main__"):
                continue
            out.append(info.name)
            if info.ispkg:
                walk(path / info.name.rsplit(".", 1)[-1], info.name + ".")

    walk(PKG, "flutterlab.")
    return sorted(out)


def module_file(name: str) -> Path:
    """The source of a module: its ``.py``, or the ``.pyx`` of a compiled one (flutterlab.hbm._corrector)."""
    rel = Path(*name.split("."))
    pkg = SRC / rel / "__init__.py"
    if pkg.exists():
        return pkg
    py = (SRC / rel).with_suffix(".py")
    pyx = (SRC / rel).with_suffix(".pyx")
    return pyx if not py.exists() and pyx.exists() else py


def _compiled_sources() -> set[Path]:
    """The ``.pyx`` sources whose extension module is built next to them (pkgutil lists only those)."""
    return {p for p in PKG.rglob("*.pyx") if any(p.parent.glob(p.stem + ".*.so")) or any(p.parent.glob(p.stem + ".*.pyd"))}


def _parse(path: Path) -> ast.Module:
    """The import statements of a source file as a Python AST (a ``.pyx`` file: its top-level Python imports)."""
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".pyx":
        text = "\n".join(line if re.match(r"(from \S+ import [^(]*$|import \S+$)", line) and "cimport" not in line
                         else "" for line in text.splitlines())
    return ast.parse(text, filename=str(path))


def test_engine_module_walk_is_complete():
    mods = engine_modules()
    for must in ("flutterlab.continuation.solver", "flutterlab.hbm.residual", "flutterlab.stability.hill_tracking",
                 "flutterlab.linear", "flutterlab.identify.scheme", "flutterlab.cli", "flutterlab.figures.web",
                 "flutterlab.models.examples", "flutterlab.serialize"):
        assert must in mods
    assert not any(m == "flutterlab.ui" or m.startswith("flutterlab.ui.") for m in mods)
    files = {module_file(m) for m in mods}
    on_disk = {p for p in PKG.rglob("*.py") if "ui" not in p.relative_to(PKG).parts[:1]} | _compiled_sources()
    assert files == on_disk, sorted(str(p) for p in files ^ on_disk)


def test_importing_every_engine_module_loads_no_app_library(tmp_path):
    """One fresh interpreter imports every engine module; none of panel/bokeh/holoviews/param is loaded."""
    code = f"""
import importlib, json, sys
bad = {{}}
for name in {engine_modules()!r}:
    before = set(sys.modules)
    importlib.import_module(name)
    new = sorted({{m.split(".")[0] for m in set(sys.modules) - before}} & set({APP_LIBRARIES!r}))
    if new:
        bad[name] = new
print(json.dumps({{"bad": bad, "loaded": sorted({{m.split(".")[0] for m in sys.modules}} & set({APP_LIBRARIES!r}))}}))
"""
    env = dict(os.environ, PYTHONPATH=str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert not res["bad"], f"engine modules loading app libraries (first importer named): {res['bad']}"
    assert not res["loaded"], res["loaded"]


# --------------------------------------------------------------------------- the README's layers
def readme_layers() -> dict[str, int]:
    """``{module or package name: layer}`` from the README's "Layers" table."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(r"^### Layers\n(.*?)(?=^#{1,3} )", text, flags=re.S | re.M)
    assert m, "README.md has no '### Layers' section"
    layers = {}
    for line in m.group(1).splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 3 or not cells[0].isdigit():
            continue
        for name in re.findall(r"`(flutterlab[\w.]*)`", cells[1]):
            assert name not in layers, f"{name} is in two rows of the Layers table"
            layers[name] = int(cells[0])
    assert layers, "the Layers table has no rows"
    return layers


def layer_of(module: str, layers: dict[str, int]):
    """The layer of the table's longest entry that is ``module`` or a package containing it."""
    best = None
    for name in layers:
        if module == name or module.startswith(name + "."):
            if best is None or len(name) > len(best):
                best = name
    return None if best is None else layers[best]


def _resolve(module: str, is_pkg: bool, node) -> list[str]:
    """The flutterlab modules an import statement of ``module`` names."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "flutterlab"]
    if node.level:
        base = module.split(".") if is_pkg else module.split(".")[:-1]
        base = base[:len(base) - (node.level - 1)]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    if target.split(".")[0] != "flutterlab":
        return []
    out = []
    for a in node.names:  # `from .x import y`: y may be a submodule
        sub = f"{target}.{a.name}"
        out.append(sub if module_file(sub).exists() else target)
    return out


def import_edges() -> list[tuple[str, str, str]]:
    """``(importing module, imported module, file:line)`` of every flutterlab import of the engine."""
    edges = []
    for mod in engine_modules():
        path = module_file(mod)
        tree = _parse(path)
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for target in _resolve(mod, path.name == "__init__.py", node):
                    edges.append((mod, target, f"{path.relative_to(ROOT)}:{node.lineno}"))
    return edges


def test_every_engine_module_has_a_layer():
    layers = readme_layers()
    missing = [m for m in engine_modules() if m != "flutterlab" and layer_of(m, layers) is None]
    assert not missing, f"modules in no row of the README's Layers table: {missing}"
    for name in layers:  # and the table names only modules that exist
        assert name == "flutterlab.ui" or module_file(name).exists(), f"the Layers table names {name}, not a module"


def test_imports_go_to_the_same_or_a_lower_layer():
    """The README's layers match the import graph (the package root, which re-exports and holds
    ``__version__``, is left out)."""
    layers = readme_layers()
    upward = {}
    for src, dst, where in import_edges():
        if "flutterlab" in (src, dst):
            continue
        ls, ld = layer_of(src, layers), layer_of(dst, layers)
        if ld is not None and ls is not None and ld > ls:
            upward.setdefault((src, dst), []).append(f"{where} (layer {ls} -> {ld})")
    new = {k: v for k, v in upward.items() if k not in KNOWN_UPWARD}
    assert not new, "imports to a higher layer (README 'Layers'): " + "; ".join(
        f"{s} -> {d} at {', '.join(w)}" for (s, d), w in sorted(new.items()))
    gone = sorted(KNOWN_UPWARD - set(upward))
    assert not gone, f"no longer upward, remove from KNOWN_UPWARD: {gone}"


def test_the_continuation_calls_stability_and_execution_is_below_identify():
    """The two relations issue #11 names, read from the table."""
    layers = readme_layers()
    assert layer_of("flutterlab.stability", layers) < layer_of("flutterlab.continuation", layers)
    assert layer_of("flutterlab.execution", layers) < layer_of("flutterlab.identify", layers)
    assert any(s.startswith("flutterlab.continuation") and d.startswith("flutterlab.stability")
               for s, d, _ in import_edges())
