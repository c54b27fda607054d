"""Benchmark: the whole ``flutterlab continue`` process on the default rig diagram (issue #13, target 2).

    python bench/bench_cli_startup.py [--repeat 10]

Runs ``python -m flutterlab.cli continue rig-cfg1-lee -H 8 --v-max 22 --out TMP`` ``--repeat`` times
as a fresh process (the console script of an installed flutterlab does the same import; a pyenv
shim in front of it adds its own bash start-up, which is not ours, so the interpreter is called
directly).  Reports wall time (best, median) and the child's CPU time (user + sys, best, median: less
sensitive to a shared machine's load than wall time), next to the same figures for the bare
interpreter and for the imports alone (numpy, scipy.linalg, scipy.optimize, flutterlab.cli), so that
the share of each import is visible; the modules of the app and of other commands (panel, bokeh,
holoviews, param, scikit-learn, dask, matplotlib) that the run loaded (tests/test_imports.py checks
that there are none); the load average.  Target: <= 0.35 s wall.  Writes bench/results/cli_startup.json.

The source tree's bytecode is compiled first (``python -m compileall src``), as ``pip install`` does
for an installed package and the first import does for an editable one.  A shell with
``PYTHONDONTWRITEBYTECODE=1`` set (this sandbox sets it) never writes ``__pycache__``, so without
that step every run compiled flutterlab's modules from source again: 45-65 ms of the whole process,
measured with ``python -X importtime``.
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("panel", "bokeh", "holoviews", "param", "sklearn", "dask", "distributed", "matplotlib")


def _env():
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def timed(argv, repeat, cwd):
    """(wall best, wall median, cpu best, cpu median) of ``repeat`` runs of ``argv`` (s)."""
    walls, cpus = [], []
    for _ in range(repeat):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(argv, cwd=cwd, env=_env(), check=True, stdout=subprocess.DEVNULL)
        walls.append(time.perf_counter() - t0)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime))
    return {"wall_best_s": min(walls), "wall_median_s": float(np.median(walls)),
            "cpu_best_s": min(cpus), "cpu_median_s": float(np.median(cpus))}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=10)
    args = ap.parse_args()
    py = sys.executable
    load0 = os.getloadavg()[0]
    # the bytecode an installed flutterlab has (compileall writes it whatever PYTHONDONTWRITEBYTECODE says)
    compiled = compileall.compile_dir(str(ROOT / "src" / "flutterlab"), quiet=1)
    with tempfile.TemporaryDirectory() as tmp:
        cont = [py, "-m", "flutterlab.cli", "continue", "rig-cfg1-lee", "-H", "8", "--v-max", "22", "--out", "out"]
        res = {"command": " ".join(["python"] + cont[1:]), "repeat": args.repeat,
               "bytecode": "compiled beforehand (compileall)" if compiled else "compileall failed: runs compile from source"}
        res["continue"] = timed(cont, args.repeat, tmp)
        for name, code in [("bare_interpreter", "pass"), ("import_numpy", "import numpy"),
                           ("import_scipy_linalg", "import scipy.linalg"),
                           ("import_scipy_optimize", "import scipy.optimize"),
                           ("import_flutterlab_cli", "import flutterlab.cli")]:
            res[name] = timed([py, "-c", code], args.repeat, tmp)
        probe = ("import sys, json, contextlib, io\nfrom flutterlab.cli import main\n"
                 "with contextlib.redirect_stdout(io.StringIO()):\n"
                 "    main(['continue', 'rig-cfg1-lee', '-H', '8', '--v-max', '22', '--out', 'out2'])\n"
                 "print(json.dumps(sorted(sys.modules)))")
        out = subprocess.run([py, "-c", probe], cwd=tmp, env=_env(), check=True, capture_output=True, text=True)
        mods = json.loads(out.stdout.strip().splitlines()[-1])
    tops = {m.split(".")[0] for m in mods}
    res["heavy_modules_loaded"] = sorted(tops & set(HEAVY))
    res["scipy_subpackages_loaded"] = sorted({".".join(m.split(".")[:2]) for m in mods
                                              if m.startswith("scipy.") and not m.split(".")[1].startswith("_")})
    res["modules_loaded"] = len(mods)
    res["target_s"] = 0.35
    res["meets_target"] = res["continue"]["wall_best_s"] <= 0.35
    res["load_average_1min_start"] = load0
    res["load_average_1min_end"] = os.getloadavg()[0]
    res["machine"] = platform.processor() or platform.machine()
    res["python"] = platform.python_version()
    for k, v in res.items():
        if isinstance(v, dict):
            print(f"{k:24s} " + "  ".join(f"{a} {b:.3f}" for a, b in v.items()))
        else:
            print(f"{k:24s} {v}")
    dest = ROOT / "bench" / "results" / "cli_startup.json"
    dest.write_text(json.dumps(res, indent=2))
    print(f"wrote {dest}")


if __name__ == "__main__":
    main()
