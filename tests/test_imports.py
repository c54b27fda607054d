"""What the command line and the engine import (issue #13, target 2; design: the engine never imports
the app's libraries).

Each check runs in a fresh interpreter (``subprocess``) and reads ``sys.modules`` there, so that the
test process's own imports (pytest plugins, other tests) cannot hide or fake a dependency.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: libraries of the app and of other commands: ``flutterlab continue`` needs none of them
HEAVY = ("panel", "bokeh", "holoviews", "param", "sklearn", "dask", "distributed", "matplotlib")
#: what no engine module may import (design.md: the engine never imports the app's libraries)
APP_ONLY = ("panel", "bokeh", "holoviews", "param", "matplotlib")


def _run(code: str, cwd) -> dict:
    env = dict(os.environ, PYTHONPATH=str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


_CONTINUE = """
import contextlib, io, json, sys
from flutterlab.cli import main
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    rc = main(["continue", "rig-cfg1-lee", "--harmonics", "4", "--v-max", "22", "--out", "out"])
print(json.dumps({"rc": rc, "stdout": buf.getvalue(), "modules": sorted(sys.modules)}))
"""


def test_continue_imports_no_app_or_ml_library(tmp_path):
    """A whole ``flutterlab continue`` run on the default rig diagram loads none of HEAVY."""
    res = _run(_CONTINUE, tmp_path)
    assert res["rc"] == 0, res["stdout"]
    assert "fold" in res["stdout"]  # it really continued (the rig branch has a fold near 14.7 m/s)
    assert (tmp_path / "out" / "branch.csv").exists()
    tops = {m.split(".")[0] for m in res["modules"]}
    loaded = sorted(tops & set(HEAVY))
    assert not loaded, f"`flutterlab continue` imported {loaded}"
    assert "flutterlab.ui" not in res["modules"] and "flutterlab.identify" not in res["modules"]
    # nor scipy.linalg / scipy.optimize: their imports alone cost 0.19 s and 0.18 s of the 0.35 s target
    # (small dense LAPACK goes through numpy, the Hopf root and the mode assignment are flutterlab's own)
    scipy_loaded = sorted(m for m in res["modules"] if m in ("scipy.linalg", "scipy.optimize", "scipy.integrate"))
    assert not scipy_loaded, f"`flutterlab continue` imported {scipy_loaded}"
    # the criticality of the Hopf point needs only boundaries.lyapunov, not the curve continuations
    curves = sorted(m for m in res["modules"] if m in ("flutterlab.boundaries.fold", "flutterlab.boundaries.hopf"))
    assert not curves, f"`flutterlab continue` imported {curves}"
    assert "flutterlab.boundaries.lyapunov" in res["modules"]  # it did annotate the Hopf point


def test_cli_help_imports_no_app_library(tmp_path):
    """Building the parser (``--help``) loads none of HEAVY either."""
    code = """
import contextlib, io, json, sys
from flutterlab.cli import main
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    try:
        main(["--help"])
    except SystemExit:
        pass
print(json.dumps({"modules": sorted(sys.modules), "stdout": buf.getvalue()}))
"""
    res = _run(code, tmp_path)
    assert "continue" in res["stdout"]
    tops = {m.split(".")[0] for m in res["modules"]}
    assert not (tops & set(HEAVY)), sorted(tops & set(HEAVY))


def _engine_modules() -> list[str]:
    root = SRC / "flutterlab"
    mods = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(SRC).with_suffix("")
        parts = rel.parts
        if parts[1] in ("ui", "figures"):  # the app's side (design.md)
            continue
        if parts[-1] == "__main__":
            continue
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods.append(".".join(parts))
    return mods


def test_engine_module_list_is_complete():
    """The walk below really covers the engine (guards against an empty or wrong list)."""
    mods = _engine_modules()
    for must in ("flutterlab.continuation.solver", "flutterlab.hbm.residual", "flutterlab.stability.hill_tracking",
                 "flutterlab.linear", "flutterlab.identify.scheme", "flutterlab.cli"):
        assert must in mods
    assert not any(m.startswith(("flutterlab.ui", "flutterlab.figures")) for m in mods)


@pytest.mark.parametrize("chunk", [0, 1])
def test_engine_modules_import_no_app_library(tmp_path, chunk):
    """Importing every engine module (two interpreters, half each) loads no panel/bokeh/holoviews/param
    (nor matplotlib): the engine runs on a machine without the app's libraries."""
    mods = _engine_modules()[chunk::2]
    code = f"""
import importlib, json, sys
bad = {{}}
for name in {mods!r}:
    before = set(sys.modules)
    importlib.import_module(name)
    new = {{m.split(".")[0] for m in set(sys.modules) - before}} & set({APP_ONLY!r})
    if new:
        bad[name] = sorted(new)
print(json.dumps({{"bad": bad, "modules": sorted(sys.modules)}}))
"""
    res = _run(code, tmp_path)
    assert not res["bad"], f"engine modules importing app libraries (first importer named): {res['bad']}"
    tops = {m.split(".")[0] for m in res["modules"]}
    assert not (tops & set(APP_ONLY))


def test_package_import_loads_no_numpy_and_cli_keeps_a_users_blas_setting(tmp_path):
    """``import flutterlab`` loads no numpy (its model names come on first use), so that the command line
    can set OPENBLAS_NUM_THREADS=1 before numpy starts its threads; a user's own value is kept."""
    code = """
import json, os, sys
import flutterlab
first = "numpy" in sys.modules
from flutterlab import get_model  # the lazy name works
import flutterlab.cli
print(json.dumps({"numpy_at_import": first, "blas": os.environ.get("OPENBLAS_NUM_THREADS"),
                  "model": get_model("rig-cfg1-lee").name}))
"""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    env["PYTHONPATH"] = str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")
    for preset, expected in ((None, "1"), ("2", "2")):
        e = dict(env) if preset is None else dict(env, OPENBLAS_NUM_THREADS=preset)
        out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=e, capture_output=True, text=True,
                             timeout=300)
        assert out.returncode == 0, out.stderr[-2000:]
        res = json.loads(out.stdout.strip().splitlines()[-1])
        assert res["numpy_at_import"] is False
        assert res["blas"] == expected
        assert res["model"] == "rig-cfg1-lee"
    import flutterlab

    with pytest.raises(AttributeError, match="no attribute"):
        flutterlab.not_a_name  # noqa: B018


_WORKER_RUN = """
import json, sys
from flutterlab.identify.runs import hbm_branch
res = hbm_branch({"model": "rig-cfg1-lee", "form": None, "params": {}, "dof": "h", "harmonics": 3,
                  "stability": "none", "options": {"v_max": 22.0, "max_points": 8}})
print(json.dumps({"n": res["n_points"], "modules": sorted(sys.modules)}))
"""


def test_a_runs_worker_does_not_import_the_surrogates(tmp_path):
    """A training run in a fresh worker process (what the executor's workers do: import ``identify.runs``, call
    ``hbm_branch``) loads neither the surrogates nor scikit-learn and scipy.stats: ``flutterlab.identify``
    imports its names on first use (issue #13; a TR9 worker's start fell from 1.66 s to 0.18 s)."""
    res = _run(_WORKER_RUN, tmp_path)
    assert res["n"] >= 2  # it really continued
    mods = set(res["modules"])
    loaded = sorted(m for m in ("sklearn", "scipy.stats", "flutterlab.surrogate", "flutterlab.identify.model",
                                "flutterlab.identify.scheme", "flutterlab.inference") if m in mods)
    assert not loaded, f"a run's worker imported {loaded}"
    # the package's names still resolve, each importing its submodule on first use
    code = ("import json, flutterlab.identify as I; "
            "print(json.dumps({n: getattr(I, n).__module__ if hasattr(getattr(I, n), '__module__') else None "
            "for n in I.__all__}))")
    names = _run(code, tmp_path)
    assert names["Identification"] == "flutterlab.identify.scheme" and names["hbm_branch"] == "flutterlab.identify.runs"
    assert len(names) == 25 and all(names[n] is None or names[n].startswith("flutterlab.identify.") for n in names)
