"""Load-independent cost of a diagram: instructions per point under valgrind's callgrind (issue #13).

    python bench/callgrind_continuation.py [--models rig,qs,tr9-beta0,tr9-whirl] [--src DIR]

Wall time on a shared 2-core machine varies several-fold with the other users' load; the number of
instructions executed does not (to about 0.1 %).  Each model's diagram with Hill stability at every
point is run once to warm up (caches, first-call costs), then once more with callgrind's
instrumentation switched on (``callgrind_control -i on/off`` around the run, so that interpreter
start-up and imports are not counted).  Models: ``rig`` (rig-cfg1-lee, H = 8, v_max 22 m/s,
max_step 0.013: 105 points), ``qs`` (assets/example_model.toml, H = 9, v_max 60 m/s, max_step 0.013:
109 points), ``tr9-beta0`` and ``tr9-whirl`` (TR9 set 2, H = 8, as bench/bench_tr9_branches.py).
``--src`` runs another source tree (e.g. an older commit exported with ``git archive``) for a
before/after comparison.  Needs ``valgrind`` (Debian package); about 1-3 min per model.
Writes bench/results/continuation_instructions.json (merged with what is there, keyed by tree).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r'''
import os, subprocess, sys
os.environ["OPENBLAS_NUM_THREADS"] = "1"
from flutterlab import get_model
from flutterlab.continuation import Continuation
model = sys.argv[1]
if model == "rig":
    s, H, kw = get_model("rig-cfg1-lee"), 8, dict(v_max=22.0, max_step=0.013)
elif model == "qs":
    from flutterlab.models.modelfile import load_model
    s, H, kw = load_model(sys.argv[2]), 9, dict(v_max=60.0, max_step=0.013)
else:
    from flutterlab.linear import linear_analysis
    s, H = get_model("tr9", Kb2=-20.04, Kb3=379.0), 8
    on = linear_analysis(s, 150.0, 450.0).onsets
    kw = (dict(hopf=on[0], v_min=150.0, v_max=400.0, amplitude_max=0.6) if model == "tr9-beta0"
          else dict(hopf=on[1], v_min=150.0, v_max=350.0, amplitude_max=1.0))
Continuation(s, H, "hill", **kw).run()
ctl = lambda on: subprocess.run(["callgrind_control", "-i", "on" if on else "off", str(os.getpid())],
                                capture_output=True)
ctl(True)
br = Continuation(s, H, "hill", **kw).run()
ctl(False)
print("POINTS", len(br))
'''


def measure(model: str, src: Path) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        child = Path(tmp) / "child.py"
        child.write_text(_CHILD)
        out = Path(tmp) / "cg.out"
        env = dict(os.environ, PYTHONPATH=str(src), OPENBLAS_NUM_THREADS="1")
        run = subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
                              sys.executable, str(child), model, str(ROOT / "assets" / "example_model.toml")],
                             env=env, capture_output=True, text=True, check=True)
        points = int(run.stdout.split("POINTS")[-1].split()[0])
        total = 0
        for f in Path(tmp).glob("cg.out*"):
            for line in f.read_text().splitlines():
                if line.startswith("totals:"):
                    total += int(line.split()[1])
    return {"points": points, "instructions": total, "instructions_per_point": total / points}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", default="rig,qs,tr9-beta0,tr9-whirl")
    ap.add_argument("--src", default=str(ROOT / "src"), help="source tree to measure (default: this one)")
    ap.add_argument("--label", default=None, help="name of the tree in the results (default: git HEAD or --src)")
    args = ap.parse_args()
    if shutil.which("valgrind") is None:
        sys.exit("valgrind not found (apt-get install valgrind)")
    label = args.label
    if label is None:
        try:
            label = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                   text=True, check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            label = args.src
    res = {}
    for model in args.models.split(","):
        r = measure(model, Path(args.src))
        res[model] = r
        print(f"{label} {model:10s} {r['points']:4d} points  {r['instructions'] / 1e6:9.1f} M instructions"
              f"  {r['instructions_per_point'] / 1e6:6.3f} M per point", flush=True)
    dest = ROOT / "bench" / "results" / "continuation_instructions.json"
    old = json.loads(dest.read_text()) if dest.exists() else {}
    old.setdefault(label, {}).update(res)
    dest.write_text(json.dumps(old, indent=2))
    print(f"wrote {dest}")


if __name__ == "__main__":
    main()
